"""Which behavior to do next on an object, and when to stop.

Default plan (until a learned one is stored in the bundle): the behaviors in a fixed order
(the paper's: grasp, pick, hold, shake, lower, drop, push), each done once; stop when every
property's posterior maximum reaches ``threshold`` or no behavior is left.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ikt_ros.belief.object_belief import ObjectBelief
from ikt_ros.errors import ModelError
from ikt_ros.records import BEHAVIORS


@dataclass(frozen=True)
class PlanStep:
    """The suggested next behavior (``None``: stop) and its expected gain (unit of the plan's
    ``gain`` metric, e.g. expected accuracy points or bits)."""

    behavior: str | None
    expected_gain: float
    done: bool


@dataclass(frozen=True)
class ExplorationPlan:
    """An exploration policy over ``behaviors``.

    ``order``: behaviors in the order to try; ``durations_s``: typical robot seconds per
    behavior (from the data); ``threshold``: posterior maximum at which a property is settled;
    ``policy``: ``"fixed"``, ``"learned"`` or ``"active"``; ``statistics``: ``"target"`` or
    ``"source"`` (whose per-context estimates chose the order).
    """

    order: Sequence[str] = BEHAVIORS
    durations_s: Mapping[str, float] = field(default_factory=dict)
    threshold: float = 0.9
    policy: str = "fixed"
    statistics: str = "target"
    gain: str = "none"

    def __post_init__(self) -> None:
        if not 0.0 < self.threshold <= 1.0:
            raise ModelError(f"plan: threshold must be in (0, 1], got {self.threshold}")

    def settled(self, belief: ObjectBelief) -> bool:
        """Every property's posterior maximum is at least ``threshold``."""
        return bool(belief.evidence) and all(
            e.probability >= self.threshold for e in belief.estimates().values())

    def next_step(self, belief: ObjectBelief) -> PlanStep:
        """The next behavior to do on this object, or ``done`` (settled or nothing left)."""
        if self.settled(belief):
            return PlanStep(behavior=None, expected_gain=0.0, done=True)
        seen = set(belief.behaviors)
        for behavior in self.order:
            if behavior not in seen:
                return PlanStep(behavior=behavior, expected_gain=float("nan"), done=False)
        return PlanStep(behavior=None, expected_gain=0.0, done=True)

    @classmethod
    def from_bundle(cls, bundle: Any) -> ExplorationPlan:
        """The plan stored in ``bundle.manifest["belief"]["plan"]``, else the fixed order over
        the behaviors the bundle knows."""
        stored = bundle.manifest.get("belief")
        if isinstance(stored, dict) and "plan" in stored:
            return cls.from_dict(stored["plan"])
        known = {key.split("-", 1)[0] for key in bundle.contexts()}
        return cls(order=tuple(b for b in BEHAVIORS if b in known))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (inverse of :meth:`from_dict`)."""
        return {"order": list(self.order), "durations_s": dict(self.durations_s),
                "threshold": self.threshold, "policy": self.policy,
                "statistics": self.statistics, "gain": self.gain}

    @classmethod
    def from_dict(cls, doc: Mapping[str, Any]) -> ExplorationPlan:
        """Parse :meth:`to_dict` output; :class:`ModelError` if malformed."""
        try:
            return cls(order=tuple(str(b) for b in doc["order"]),
                       durations_s={str(k): float(v) for k, v in
                                    dict(doc.get("durations_s") or {}).items()},
                       threshold=float(doc.get("threshold", 0.9)),
                       policy=str(doc.get("policy", "fixed")),
                       statistics=str(doc.get("statistics", "target")),
                       gain=str(doc.get("gain", "none")))
        except (KeyError, TypeError, ValueError) as err:
            raise ModelError(f"belief plan: malformed parameters ({err!r})") from err
