"""Fused posteriors along an order of behaviors, and the learned (greedy) order.

The learned order adds, at each step, the behavior whose contexts most raise the fused
log-likelihood of the true classes of the fitting episodes (normalised by ``log n_classes``,
episode-weighted, summed over tasks); ties keep the paper's order. A step may also repeat a
behavior already done (another trial of it), where the data has several trials per object: on
the real UR5 data a second shake says more about weight than a first push.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import numpy.typing as npt

from ikt_ros.belief.fusion import TaskFusion, softmax_rows
from ikt_ros.belief.tables import EpisodeTable
from ikt_ros.records import F64Array


def repeat_rows(table: EpisodeTable, r: int) -> npt.NDArray[np.intp]:
    """``(n,)``: for each episode, the row of its object's ``r``-th next trial in ``table``
    (trials sorted, cyclic; ``r = 0`` or an object with one trial: the episode itself).

    A behavior done a second time on an object is another recorded trial of that object."""
    n = len(table)
    if n == 0:
        return np.zeros(0, dtype=np.intp)
    codes = np.asarray(np.unique(table.objects, return_inverse=True)[1], dtype=np.intp)
    sort = np.lexsort((table.trials, codes))
    sorted_codes = codes[sort]
    starts = np.searchsorted(sorted_codes, sorted_codes, side="left")
    sizes = np.bincount(codes)[sorted_codes]
    target = np.asarray(starts + (np.arange(n) - starts + r) % sizes, dtype=np.intp)
    rows = np.empty(n, dtype=np.intp)
    rows[sort] = sort[target]
    return rows


def has_repeats(table: EpisodeTable) -> bool:
    """Some object has more than one episode (so a behavior can be done again)."""
    return len(np.unique(table.objects)) < len(table)


def prefix_posteriors(table: EpisodeTable, fusion: TaskFusion,
                      order: Sequence[str]) -> F64Array:
    """Fused posteriors after the first 1..K steps of ``order`` ``(K, n, n_classes)``.

    A behavior listed again is a repeat: the object's next recorded trial
    (:func:`repeat_rows`), averaged with the earlier ones per context in log space, as
    :class:`~ikt_ros.belief.fusion.TaskFusion` fuses repeats."""
    out = []
    sums: dict[str, F64Array] = {}
    done: dict[str, int] = {}
    for behavior in order:
        c = done.get(behavior, 0)
        done[behavior] = c + 1
        rows = repeat_rows(table, c) if c else None
        for key in table.contexts_of([behavior]):
            if float(fusion.context_weights.get(key, 0.0)) > 0:
                lp = table.log_p[key] if rows is None else table.log_p[key][rows]
                sums[key] = sums[key] + lp if key in sums else lp
        z = np.zeros((len(table), len(table.classes)))
        for key, total in sums.items():
            z = z + float(fusion.context_weights[key]) * total / done[key.split("-", 1)[0]]
        repeats = sum(done.values()) - len(done)
        out.append(softmax_rows(z / fusion.temperature_after(len(done), repeats)))
    return np.stack(out) if out else np.zeros((0, len(table), len(table.classes)))


def order_score(table: EpisodeTable, fusion: TaskFusion, behaviors: Sequence[str]) -> float:
    """Normalised, episode-weighted log-likelihood of the true class after ``behaviors``."""
    valid = table.y >= 0
    post = prefix_posteriors(table.subset(valid), fusion, behaviors)
    if post.shape[0] == 0 or not np.any(valid):
        return -np.inf
    p = post[-1][np.arange(int(valid.sum())), table.y[valid]]
    ll = np.average(np.log(np.clip(p, 1e-12, None)), weights=table.weights()[valid])
    return float(ll / np.log(max(len(table.classes), 2)))


def learn_order(tables: Mapping[str, EpisodeTable], fusions: Mapping[str, TaskFusion],
                behaviors: Sequence[str], *, max_trials: int = 1) -> tuple[str, ...]:
    """Greedy order over ``behaviors`` (module docstring); ties keep the paper's order.

    ``max_trials`` > 1 lets a step repeat a behavior already done (up to that many trials of
    it, where the tables hold several trials per object); the order ends once every behavior
    is in it."""
    chosen: list[str] = []
    repeatable = max_trials > 1 and all(has_repeats(t) for t in tables.values())
    while any(b not in chosen for b in behaviors):
        candidates = [b for b in behaviors if b not in chosen]
        if repeatable:
            candidates += [b for b in behaviors if 0 < chosen.count(b) < max_trials]
        scores = [sum(order_score(tables[t], fusions[t], [*chosen, b]) for t in tables)
                  for b in candidates]
        chosen.append(candidates[int(np.argmax(scores))])
    return tuple(chosen)
