"""Object-level, anytime belief: fuse every trial done on one object, plan the next behavior.

Flow (one way): a trial's features -> per-context class probabilities (from a bundle,
:meth:`ikt_ros.bundle.Bundle.context_probabilities`) -> :class:`TrialEvidence` ->
:meth:`ObjectBelief.update` -> fused posterior per property (:mod:`.fusion`) ->
:class:`ExplorationPlan` (next behavior with its expected gain, and whether to stop).

Nothing here imports ROS: ``transfer_node``, ``ikt replay --beliefs`` and
``ikt evaluate --protocol anytime`` all use these classes.
"""

from ikt_ros.belief.evidence import TrialEvidence
from ikt_ros.belief.fusion import FusionModel, TaskFusion
from ikt_ros.belief.object_belief import ObjectBelief
from ikt_ros.belief.plan import ExplorationPlan, PlanStep

__all__ = [
    "ExplorationPlan",
    "FusionModel",
    "ObjectBelief",
    "PlanStep",
    "TaskFusion",
    "TrialEvidence",
]
