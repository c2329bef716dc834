"""Fused posteriors along an order of behaviors, and the learned (greedy) order.

The learned order adds, at each step, the behavior whose contexts most raise the fused
log-likelihood of the true classes of the fitting episodes (normalised by ``log n_classes``,
episode-weighted, summed over tasks); ties keep the paper's order.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from ikt_ros.belief.fusion import TaskFusion, softmax_rows
from ikt_ros.belief.tables import EpisodeTable
from ikt_ros.records import F64Array


def prefix_posteriors(table: EpisodeTable, fusion: TaskFusion,
                      order: Sequence[str]) -> F64Array:
    """Fused posteriors after the first 1..B behaviors of ``order`` ``(B, n, n_classes)``."""
    out = []
    z = np.zeros((len(table), len(table.classes)))
    for m, behavior in enumerate(order, start=1):
        for key in table.contexts_of([behavior]):
            w = float(fusion.context_weights.get(key, 0.0))
            if w > 0:
                z = z + w * table.log_p[key]
        out.append(softmax_rows(z / fusion.temperature_after(m)))
    return np.stack(out) if out else np.zeros((0, len(table), len(table.classes)))


def order_score(table: EpisodeTable, fusion: TaskFusion, behaviors: Sequence[str]) -> float:
    valid = table.y >= 0
    post = prefix_posteriors(table.subset(valid), fusion, behaviors)
    if post.shape[0] == 0 or not np.any(valid):
        return -np.inf
    p = post[-1][np.arange(int(valid.sum())), table.y[valid]]
    ll = np.average(np.log(np.clip(p, 1e-12, None)), weights=table.weights()[valid])
    return float(ll / np.log(max(len(table.classes), 2)))


def learn_order(tables: Mapping[str, EpisodeTable], fusions: Mapping[str, TaskFusion],
                behaviors: Sequence[str]) -> tuple[str, ...]:
    """Greedy order over ``behaviors`` (module docstring); ties keep the paper's order."""
    chosen: list[str] = []
    left = list(behaviors)
    while left:
        scores = [sum(order_score(tables[t], fusions[t], [*chosen, b]) for t in tables)
                  for b in left]
        best = left[int(np.argmax(scores))]
        chosen.append(best)
        left.remove(best)
    return tuple(chosen)
