"""Own, borrowed or blended context statistics, chosen by the target's own held-out evidence.

A target that explored few objects cannot tell well from them which contexts to trust; a
source robot can, but its ranking of behaviors is wrong where the bodies differ (the simulated
Baxter reads weight from drop and pick, the simulated UR5 from hold and lower). So the source's
episodes are a *prior* the target's own can overrule: the weights, order and thresholds are
fitted on the pooled episodes, the source's together weighing ``mass`` times the target's own
(:func:`ikt_ros.belief.tables.pooled`; ``mass`` 0: own only, ``inf``: the source's only), and
``mass`` is chosen per property among :data:`SOURCE_MASSES` by grouped cross-validation over
the *target's* objects:

    for each group of target objects: fit on the other target objects (plus the source's
    episodes at ``mass``), temperatures on those target objects alone; score the held-out
    group along the order learned on the fitting episodes: the log-likelihood of the true
    class after k = 1..B behaviors (normalised by log n_classes), averaged over k.

Each candidate is scored with the fusion the belief will deploy: its context weights come
from the same rule as the final fit (``weights_for``: :func:`ikt_ros.belief.learn.task_weights`,
which below 20 objects may keep the recognisers' weights instead of the fitted ones) and its
temperatures from the same prior, so the blend is compared with the "own" belief it would
replace, not with another one (measured neutral on the 10-object runs; docs/belief.md,
session 9).

Averaging over k scores the whole anytime curve, not only the last behavior. A candidate
replaces the target's own statistics only when it beats them on that score by at least
:data:`MIN_GAIN` *and* is not below them after any k (the borrowed plan must not be worse
than the target's own at any k); otherwise the target keeps its own.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ikt_ros.belief.fit import fit_temperatures, fit_weights
from ikt_ros.belief.fusion import TaskFusion
from ikt_ros.belief.order import learn_order, prefix_posteriors
from ikt_ros.belief.tables import EpisodeTable, pooled
from ikt_ros.records import F64Array

SOURCE_MASSES: tuple[float, ...] = (0.0, 0.25, 1.0, 4.0, math.inf)
"""Candidate weights of the source's episodes, relative to the target's own (0: own only)."""

GROUPS = 10
"""Groups of target objects in the cross-validation (fewer when it has fewer objects: one
object out up to 10). Each fit then sees nearly as many target objects as the deployed one;
with 5 groups it saw 8 of 10, where a source helps more than at 10, and the check borrowed
where the 10-object belief lost by it (sim Baxter -> UR5 weight, every fold seed; measured
in docs/belief.md, session 10)."""

MIN_GAIN = 0.005
"""Held-out score (normalised log-likelihood per episode and k) a candidate must gain over the
target's own statistics to replace them."""

MAX_STEP_LOSS = 0.0
"""... and what it may lose against them after any one number of steps k (none)."""

WeightsFor = Callable[[EpisodeTable], Mapping[str, float]]
"""The context weights a belief fitted on a table uses (the deployed rule, see module docs)."""


def fitting_table(own: EpisodeTable | None, source: EpisodeTable | None,
                  mass: float) -> EpisodeTable | None:
    """The episodes the weights, order and thresholds are fitted on, for ``mass``."""
    if source is None or mass <= 0:
        return own
    if own is None or not len(own) or math.isinf(mass):
        return source
    return pooled(own, source, mass)


def label(mass: float) -> str:
    """``"target"`` (0), ``"source"`` (inf) or ``"blend"``."""
    return "target" if mass <= 0 else "source" if math.isinf(mass) else "blend"


@dataclass(frozen=True)
class SourceMassChoice:
    """Which statistics one property uses, and why.

    ``scores[str(mass)]``: held-out score of each candidate (``None`` where it was not
    scored); ``groups``: target-object groups of the cross-validation (0: none was possible).
    """

    mass: float
    scores: dict[str, float | None] = field(default_factory=dict)
    groups: int = 0
    reason: str = ""

    @property
    def used(self) -> str:
        """``"target"``, ``"source"`` or ``"blend"``."""
        return label(self.mass)

    def to_dict(self) -> dict[str, object]:
        """JSON-ready (``manifest["belief"]["statistics_by_task"][task]``)."""
        return {"used": self.used, "source_mass": None if math.isinf(self.mass) else self.mass,
                "why": self.reason, "groups": self.groups,
                "heldout_score": dict(self.scores)}


def object_groups(objects: Sequence[str], n_groups: int) -> list[list[str]]:
    """Sorted distinct objects dealt round-robin into at most ``n_groups`` groups."""
    names = sorted(set(objects))
    k = max(1, min(n_groups, len(names)))
    return [names[i::k] for i in range(k)]


@dataclass(frozen=True)
class HeldoutGroup:
    """One group of the check's cross-validation: its held-out target ``objects``, the summed
    normalised log-likelihood of the true class after k = 1..B steps ``ll`` ``(B,)``, the right
    answers after k steps ``right`` ``(B,)``, and its ``episodes``."""

    objects: tuple[str, ...]
    ll: F64Array
    right: F64Array
    episodes: int


def heldout_groups(own: EpisodeTable, source: EpisodeTable | None, mass: float,
                   behaviors: Sequence[str], *, groups: int = GROUPS, seed: int = 0,
                   max_trials: int = 1, weights_for: WeightsFor | None = None,
                   temperature_prior: float | None = None) -> list[HeldoutGroup]:
    """The check's cross-validation of ``mass`` over the target's objects, group by group
    (arguments as :func:`heldout_curve`, which sums them)."""
    out: list[HeldoutGroup] = []
    log_c = math.log(max(len(own.classes), 2))
    for held in object_groups([str(o) for o in own.objects], groups):
        test_rows = np.isin(own.objects, held) & (own.y >= 0)
        train = own.subset(~np.isin(own.objects, held))
        test = own.subset(test_rows)
        fit_on = fitting_table(train if len(train) else None, source, mass)
        if fit_on is None or not len(test) or not np.any(fit_on.y >= 0):
            continue
        weights = (dict(weights_for(fit_on)) if weights_for is not None
                   else fit_weights(fit_on, seed=seed))
        calibrate = train if len(train) and np.any(train.y >= 0) else fit_on
        fusion = TaskFusion(classes=own.classes, context_weights=weights,
                            temperatures=fit_temperatures(calibrate, weights, seed=seed,
                                                          prior=temperature_prior))
        order = learn_order({"t": fit_on}, {"t": fusion}, behaviors, max_trials=max_trials)
        post = prefix_posteriors(test, fusion, order)  # (B, n, C)
        idx = np.arange(len(test))
        k = min(len(behaviors), post.shape[0])  # the first B steps (orders may repeat)
        p_true = post[:k, idx, test.y]
        out.append(HeldoutGroup(
            objects=tuple(held),
            ll=np.log(np.clip(p_true, 1e-12, None)).sum(axis=1) / log_c,
            right=(post[:k].argmax(axis=2) == test.y[None, :]).sum(axis=1).astype(float),
            episodes=len(test)))
    return out


def heldout_curve(own: EpisodeTable, source: EpisodeTable | None, mass: float,
                  behaviors: Sequence[str], *, groups: int = GROUPS, seed: int = 0,
                  max_trials: int = 1, weights_for: WeightsFor | None = None,
                  temperature_prior: float | None = None) -> tuple[list[float], list[float]]:
    """Cross-validated score of ``mass`` over the target's objects after k = 1..B steps
    (module docstring; its mean over k is the candidate's score), and the held-out accuracy
    (percent) after k = 1..B steps. ``weights_for``: the context weights of a belief fitted on
    a table (default: :func:`~ikt_ros.belief.fit.fit_weights`); ``temperature_prior``: as
    :func:`~ikt_ros.belief.fit.fit_temperatures`' ``prior``."""
    parts = heldout_groups(own, source, mass, behaviors, groups=groups, seed=seed,
                           max_trials=max_trials, weights_for=weights_for,
                           temperature_prior=temperature_prior)
    n_total = sum(g.episodes for g in parts)
    if n_total == 0:
        return [], []
    ll = np.sum([g.ll for g in parts], axis=0)
    right = np.sum([g.right for g in parts], axis=0)
    return ([float(v) / n_total for v in ll],
            [round(100.0 * float(r) / n_total, 2) for r in right])


def choose_source_mass(own: EpisodeTable | None, source: EpisodeTable | None,
                       behaviors: Sequence[str], *,
                       masses: Sequence[float] = SOURCE_MASSES, groups: int = GROUPS,
                       seed: int = 0, max_trials: int = 1, weights_for: WeightsFor | None = None,
                       temperature_prior: float | None = None) -> SourceMassChoice:
    """The candidate of ``masses`` with the best held-out score (module docstring;
    ``weights_for`` and ``temperature_prior`` as in :func:`heldout_curve`)."""
    if source is None or not len(source):
        return SourceMassChoice(0.0, reason="no source episodes")
    candidates = sorted(set(masses))
    if len(candidates) == 1:
        return SourceMassChoice(candidates[0], reason="forced")
    n_objects = 0 if own is None else len(set(own.objects[own.y >= 0].tolist()))
    if own is None or n_objects < 2:
        mass = max(candidates)
        return SourceMassChoice(mass, reason=f"the target has {n_objects} object(s) with "
                                "out-of-fold episodes: too few to check the source against")
    curves = {m: heldout_curve(own, source, m, behaviors, groups=groups, seed=seed,
                               max_trials=max_trials, weights_for=weights_for,
                               temperature_prior=temperature_prior)[0] for m in candidates}
    scores: dict[str, float | None] = {
        _key(m): round(float(np.mean(c)), 5) if c else None for m, c in curves.items()}
    base = curves.get(0.0) or []
    best, best_score = 0.0, scores.get(_key(0.0))
    for m in candidates:
        c, s = curves[m], scores[_key(m)]
        if m == 0.0 or s is None:
            continue
        if base:
            n = min(len(c), len(base))
            worst = min(c[i] - base[i] for i in range(n))
            # "never worse than its own at any k": every step's held-out score must hold
            if worst < -MAX_STEP_LOSS or s < float(np.mean(base)) + MIN_GAIN:
                continue
        if best_score is None or s > best_score or best == 0.0:
            best, best_score = m, s
    k = len(object_groups([str(o) for o in own.objects], groups))
    reason = (f"best held-out score over {k} groups of the target's {n_objects} objects, "
              f"not below its own after any k (own {scores.get(_key(0.0))}, chosen "
              f"{best_score})")
    return SourceMassChoice(best, scores, k, reason)


def _key(mass: float) -> str:
    return "inf" if math.isinf(mass) else f"{mass:g}"
