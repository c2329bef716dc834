"""What is published about one object after each trial: :class:`BeliefReport` and its JSON."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ikt_ros.records import PropertyEstimate

__all__ = ["BeliefReport"]


@dataclass(frozen=True)
class BeliefReport:
    """The fused belief of one object session after its latest trial.

    ``stamp_ns``: END stamp of that trial (sensor time); ``object_key``: the session key
    (:mod:`ikt_ros.belief.sessions`); ``object_label``: the label the events carried, if any;
    ``behaviors``: the behaviors fused so far, in order (a repeat is listed again);
    ``properties[task]``: the fused distribution (calibrated ``probability`` of ``label``);
    ``next_behavior``: the plan's suggestion (``None`` when ``done``) with ``expected_gain``
    (NaN when the plan does not estimate it).
    """

    stamp_ns: int
    robot: str
    object_key: str
    object_label: str
    behaviors: tuple[str, ...]
    properties: Mapping[str, PropertyEstimate]
    next_behavior: str | None
    expected_gain: float
    done: bool

    def to_dict(self) -> dict[str, Any]:
        """One line of ``ikt replay --beliefs``::

            {"stamp_ns", "object_key", "object" (label or null), "behaviors": [...],
             "beliefs": {"<property>": {"label", "probability", "classes", "probabilities"}},
             "next_behavior": name or null, "done": bool}

        plus ``robot`` and ``expected_gain`` (null when unknown).
        """
        gain = float(self.expected_gain)
        return {
            "stamp_ns": int(self.stamp_ns),
            "object_key": self.object_key,
            "object": self.object_label or None,
            "behaviors": list(self.behaviors),
            "beliefs": {
                task: {"label": est.label, "probability": round(float(est.probability), 6),
                       "classes": list(est.classes),
                       "probabilities": [round(float(p), 6) for p in est.probabilities]}
                for task, est in self.properties.items()
            },
            "next_behavior": self.next_behavior,
            "done": bool(self.done),
            "robot": self.robot,
            "expected_gain": round(gain, 6) if math.isfinite(gain) else None,
        }
