"""Object-level, anytime belief: fuse every trial done on one object, plan the next behavior.

Flow (one way): a trial's features -> per-context class probabilities (from a bundle,
:meth:`ikt_ros.bundle.Bundle.context_probabilities`) -> :class:`TrialEvidence` ->
:meth:`ObjectBelief.update` -> fused posterior per property (:mod:`.fusion`) ->
:class:`ExplorationPlan` (next behavior with its expected gain, and whether to stop).

:class:`SessionTable` keeps one belief per object session (keyed by the events' ``object_id``,
bounded by a cap and an idle timeout) and :class:`BeliefReport` is what is published about it.

Nothing here imports ROS: ``transfer_node``, ``ikt replay --beliefs`` and
``ikt evaluate --protocol anytime`` all use these classes.
"""

from ikt_ros.belief.evidence import TrialEvidence
from ikt_ros.belief.fusion import FusionModel, TaskFusion
from ikt_ros.belief.object_belief import ObjectBelief
from ikt_ros.belief.plan import ExplorationPlan, PlanStep
from ikt_ros.belief.report import BeliefReport
from ikt_ros.belief.sessions import ObjectSession, SessionTable, session_key

__all__ = [
    "BeliefReport",
    "ExplorationPlan",
    "FusionModel",
    "ObjectBelief",
    "ObjectSession",
    "PlanStep",
    "SessionTable",
    "TaskFusion",
    "TrialEvidence",
    "session_key",
]
