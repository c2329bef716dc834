"""Accuracy summaries and the mean accuracy delta (mDA) of the paper."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def summarize(values: Sequence[float]) -> dict[str, Any]:
    """``{"mean", "std", "per_fold"}`` of accuracies given as fractions, reported in percent."""
    arr = np.asarray(values, dtype=np.float64) * 100.0
    return {
        "mean": round(float(arr.mean()), 3) if arr.size else float("nan"),
        "std": round(float(arr.std()), 3) if arr.size else float("nan"),
        "per_fold": [round(float(v), 3) for v in arr],
    }


def mean_accuracy_delta(
    a_all: float, accuracy_by_count: Mapping[int, float], m: int = 10
) -> float:
    """mDA = (1/m) sum_j (A_all - A_j) over the ``m`` smallest counts (all percent).

    Lower is better; negative means the projected model beats the target trained on all of
    its own training objects.
    """
    counts = sorted(accuracy_by_count)[:m]
    if not counts:
        return float("nan")
    return float(np.mean([a_all - accuracy_by_count[c] for c in counts]))
