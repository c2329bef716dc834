"""What one trial tells about an object: per property, per context, a class distribution."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ikt_ros.errors import ModelError
from ikt_ros.records import F64Array


@dataclass(frozen=True)
class TrialEvidence:
    """Per-context class probabilities of one trial.

    ``probabilities[task][context_key]`` is a ``(n_classes,)`` distribution over that task's
    classes in the bundle's class order (``FusionModel.tasks[task].classes``); ``t_ns`` is the
    trial's END stamp (sensor time, ns); ``trial`` the trial index the events carried.
    """

    behavior: str
    t_ns: int
    probabilities: Mapping[str, Mapping[str, F64Array]]
    trial: int = 0

    def __post_init__(self) -> None:
        for task, per_context in self.probabilities.items():
            for key, p in per_context.items():
                arr = np.asarray(p, dtype=np.float64)
                if arr.ndim != 1 or not np.all(np.isfinite(arr)) or np.any(arr < 0):
                    raise ModelError(f"evidence {task}/{key}: expected a finite, non-negative "
                                     f"(n_classes,) distribution, got shape {arr.shape}")
