"""Fitted fusion weights or the recognisers' own: chosen on the target's held-out objects.

:func:`ikt_ros.belief.fit.fit_weights` fits one weight per context (21 in a full session) on the
target's out-of-fold episodes. With a handful of target objects that overfits: simulated
Baxter -> UR5, weight, 4 target objects (20 episodes), the fitted weights put 0.31 on one
context and 0 on 15 of the 21, and fusing every behavior is right on 67 % of the test objects,
where the recognisers' grouped-CV weights (what the property protocol's combined recogniser
uses) give 86 % (docs/belief.md, session 8). With 76 real UR5 objects the fitted weights are
the better ones (93.3 % against 92.0 %).

So, below :data:`CHOOSE_BELOW` objects, which weights a belief fuses with is decided by
object-grouped cross-validation on the same episodes: the episodes' objects are split into
:data:`FOLDS` seeded folds; on each, the weights are fitted on the other folds and both sets of
weights fuse the held-out objects' episodes (every context of the behavior subsets that
:func:`~ikt_ros.belief.fit.fit_weights` averages over, so the choice covers a belief after one
behavior as after all of them). The fitted weights are kept only when they are right on more
held-out episodes *by more than one held-out object's worth* (``100 / objects`` points, the
smallest difference the held-out objects resolve: an object's episodes share its recognisers'
errors); otherwise the recognisers' are kept (fewer parameters fitted on few objects).
Without that margin, at 4 objects (one object per fold, most of them of a class the other
three lack) both sets were right on 3-16 % of the held-out episodes, the fitted weights
"won" on 3 folds of 5 (by 12.7 and 13.4 points on two), and fused the test objects'
contents 17 points worse than the recognisers' on one of them (sim Baxter -> UR5, gated,
fold seed 1; docs/belief.md, session 9).
Accuracy, not likelihood, because the weights' overall scale is the temperature, which is
fitted afterwards for whichever weights are chosen. From :data:`CHOOSE_BELOW` objects on the
fitted weights are kept: on the real UR5 data (76 objects, 10 folds) the choice took the
recognisers' on some folds; every behavior fused stayed 93.3 %, the other anytime marks lost
0.3-1.1 points (every recorded trial 97.9 -> 96.8 %, the early stop 92.5 -> 92.1 %;
docs/belief.md, session 8).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from ikt_ros.belief.fit import _masks, _stack, behavior_subsets, fit_weights
from ikt_ros.belief.tables import EpisodeTable
from ikt_ros.records import F64Array

FOLDS = 5
"""Object folds of the choice (fewer when the episodes hold fewer objects)."""

CHOOSE_BELOW = 20
"""Choose only when the episodes hold fewer objects (the belief's
:data:`~ikt_ros.belief.learn.BORROW_BELOW` for the source's statistics is the same count)."""


@dataclass(frozen=True)
class WeightChoice:
    """``weights``: the chosen context weights; ``used``: ``"fitted"`` or ``"recognisers"``;
    ``accuracy``: percent of the held-out episodes (subset-averaged) each set gets right;
    ``objects``: the objects the choice was made on; ``why``: one line."""

    weights: dict[str, float]
    used: str
    accuracy: dict[str, float]
    objects: int
    why: str

    def to_dict(self) -> dict[str, Any]:
        """The manifest's record of the choice (without the weights themselves)."""
        return {"used": self.used, "held_out_accuracy": dict(self.accuracy),
                "objects": self.objects, "why": self.why}


def subset_accuracy(table: EpisodeTable, weights: Mapping[str, float],
                    subsets: F64Array, keys: list[str]) -> float:
    """Share of ``table``'s valid episodes whose fused argmax is the true class, averaged over
    the behavior ``subsets`` ``(S, K)`` masks of ``keys``; NaN without a valid episode."""
    valid = table.y >= 0
    if not np.any(valid):
        return float("nan")
    L = _stack(table.subset(valid), keys)  # (n, K, C)
    y = table.y[valid]
    ew = table.weights()[valid]
    ew = ew / ew.sum()
    w = np.asarray([float(weights.get(k, 0.0)) for k in keys])
    right = 0.0
    for m in subsets:
        z = np.einsum("nkc,k->nc", L, w * m)
        right += float(ew @ (z.argmax(axis=1) == y))
    return right / max(len(subsets), 1)


def choose_weights(table: EpisodeTable, recognisers: Mapping[str, float], *,
                   seed: int = 0, fitted: Mapping[str, float] | None = None) -> WeightChoice:
    """The fusion weights for ``table`` (a task's out-of-fold episodes): :func:`fit_weights`
    on every episode, or ``recognisers`` (the recognisers' own context weights), by held-out
    objects (module docstring). ``fitted``: the weights already fitted on all of ``table``."""
    keys = sorted(table.log_p)
    valid = table.y >= 0
    objects = np.unique(table.objects[valid].astype(str))
    full = dict(fitted) if fitted is not None else fit_weights(table, seed=seed)
    rec = {k: float(recognisers.get(k, 0.0)) for k in keys}
    if len(objects) < 2:
        return WeightChoice(full, "fitted", {}, len(objects), "fewer than 2 objects to hold out")
    if len(objects) >= CHOOSE_BELOW:
        return WeightChoice(full, "fitted", {}, len(objects), f"{len(objects)} objects (from "
                            f"{CHOOSE_BELOW} on the fitted weights are kept)")
    if not any(v > 0 for v in rec.values()):
        return WeightChoice(full, "fitted", {}, len(objects),
                            "the recognisers give no context weight")
    order = np.random.default_rng(seed).permutation(objects)
    n_folds = min(FOLDS, len(objects))
    fold_of = {str(o): i % n_folds for i, o in enumerate(order)}
    masks = _masks(table, keys, behavior_subsets(table.behaviors, seed=seed))
    right = {"fitted": 0.0, "recognisers": 0.0}
    total = 0.0
    for f in range(n_folds):
        held = np.asarray([fold_of.get(str(o), -1) == f for o in table.objects]) & valid
        if not np.any(held) or not np.any(valid & ~held):
            continue
        share = float(table.weights()[held].sum())
        train_w = fit_weights(table.subset(~held), seed=seed)
        test = table.subset(held)
        right["fitted"] += share * subset_accuracy(test, train_w, masks, keys)
        right["recognisers"] += share * subset_accuracy(test, rec, masks, keys)
        total += share
    accuracy = {k: round(100.0 * v / total, 2) if total > 0 else float("nan")
                for k, v in right.items()}
    margin = 1.0 / len(objects)  # one held-out object's worth of episodes
    if total > 0 and right["fitted"] > right["recognisers"] + margin * total + 1e-9:
        return WeightChoice(full, "fitted", accuracy, len(objects),
                            f"fitted weights right on more held-out episodes, by more than one "
                            f"object's worth ({100 * margin:.1f} points; {n_folds} object "
                            "folds)")
    return WeightChoice(rec, "recognisers", accuracy, len(objects),
                        f"the fitted weights not right on more held-out episodes by one object's "
                        f"worth ({100 * margin:.1f} points; {n_folds} object folds)")
