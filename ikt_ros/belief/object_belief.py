"""The belief about one object under exploration: every trial seen so far, fused."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ikt_ros.belief.evidence import TrialEvidence
from ikt_ros.belief.fusion import FusionModel
from ikt_ros.records import PropertyEstimate


@dataclass
class ObjectBelief:
    """Trials seen on one object (any subset and order of behaviors, repeats included).

    ``object_key``: the session key (an object-instance id, never the ground-truth label);
    ``label``: the label the events carried, if any (for evaluation only).
    """

    object_key: str
    fusion: FusionModel
    label: str = ""
    evidence: list[TrialEvidence] = field(default_factory=list)
    _memo: dict[str, tuple[FusionModel, tuple[TrialEvidence, ...], PropertyEstimate]] = field(
        default_factory=dict, repr=False, compare=False)

    def update(self, trial: TrialEvidence) -> None:
        """Add one trial's evidence."""
        self.evidence.append(trial)

    @property
    def behaviors(self) -> list[str]:
        """Behaviors fused so far, in the order done (repeats listed again)."""
        return [e.behavior for e in self.evidence]

    def posterior(self, task: str) -> PropertyEstimate:
        """The fused distribution of ``task`` (uniform before any evidence)."""
        # asked several times per trial (the plan's stop test, the report): fused once for
        # the same fusion model and the same evidence objects (TrialEvidence is frozen)
        memo = self._memo.get(task)
        evidence = self.evidence
        if (memo is not None and memo[0] is self.fusion and len(memo[1]) == len(evidence)
                and all(a is b for a, b in zip(memo[1], evidence, strict=True))):
            return memo[2]
        fusion = self.fusion.tasks[task]
        p = fusion.posterior(evidence, task)
        i = int(np.argmax(p))
        estimate = PropertyEstimate(label=fusion.classes[i], probability=float(p[i]),
                                    classes=fusion.classes,
                                    probabilities=tuple(float(v) for v in p))
        self._memo[task] = (self.fusion, tuple(evidence), estimate)
        return estimate

    def estimates(self) -> dict[str, PropertyEstimate]:
        """:meth:`posterior` of every task the fusion knows."""
        return {task: self.posterior(task) for task in self.fusion.tasks}
