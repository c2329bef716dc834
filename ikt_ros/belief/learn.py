"""Learn the whole belief (fusion, order, stopping thresholds, confusions) from episodes.

Everything is estimated on out-of-fold episodes of the training objects (:mod:`.tables`):

- fusion weights: :func:`ikt_ros.belief.fit.fit_weights`;
- learned order: greedy, each step adds the behavior whose contexts most raise the fused
  log-likelihood of the true classes (normalised by ``log n_classes`` and summed over tasks);
- per-task threshold: the smallest posterior maximum on a grid from which on (it and every
  larger one) stopping along the learned order keeps the out-of-fold accuracy within
  ``margin`` points of using every behavior (requiring every larger threshold too keeps a
  lucky dip of the noisy out-of-fold curve from choosing a threshold that stops too early);
- per-behavior confusions (for the information-gain policy): how often a behavior's own
  contexts, fused, say ``j`` when the truth is ``c`` (add-0.5 smoothing).

With the source robot's episodes (a target with too few objects; its context keys renamed to
the target's), weights, order, thresholds and confusions are fitted on the target's own
episodes pooled with the source's at a weight chosen per property by the target's own
held-out objects (:mod:`ikt_ros.belief.blend`: own, a blend, or the source's alone); the
temperatures (one per number of behaviors done) are always fitted on the target's own
episodes, when it has any: the target's recognisers, trained on fewer objects, are less sure.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ikt_ros.belief.blend import (
    SOURCE_MASSES,
    SourceMassChoice,
    WeightsFor,
    choose_source_mass,
    fitting_table,
)
from ikt_ros.belief.fit import (
    L1,
    TEMPERATURE_PRIOR,
    fit_repeat_gain,
    fit_temperatures,
    fit_weights,
)
from ikt_ros.belief.fusion import EPS, FusionModel, TaskFusion, softmax_rows
from ikt_ros.belief.order import learn_order, prefix_posteriors
from ikt_ros.belief.plan import ExplorationPlan
from ikt_ros.belief.tables import EpisodeTable, table_from_oof
from ikt_ros.belief.weight_choice import choose_weights
from ikt_ros.errors import ModelError
from ikt_ros.records import BEHAVIORS, F64Array

THRESHOLDS: tuple[float, ...] = (0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.93, 0.95, 0.97, 0.98, 0.99,
                                 0.995, 0.999, 1.0)
"""Candidate stopping thresholds (1.0: never stop early)."""

MARGIN = 0.5
"""Accuracy points an early stop may lose, out of fold, when learning a threshold."""

SETTLED_MIN = 0.8
"""Lowest threshold per number of behaviors (:func:`learn_thresholds_by_k`): below it a
posterior is not an answer. Lower ones look free out of fold and are not: on the real UR5
weight folds (a one-off experiment, no repeats), letting them go to 0.5 stopped after 1.6
behaviors losing 1.9 points on the test objects (0.5 out of fold); from 0.8, 2.2 behaviors
and 0.6 points (docs/belief.md). A property that is not learned that well has a lower floor
(:func:`settled_floor`)."""

STOPS: tuple[str, ...] = ("separate", "joint")
"""How the per-k stopping thresholds are learned (:func:`fit_belief`'s ``stop``)."""

STOP = "separate"
"""The default of :data:`STOPS`."""

WEIGHT_RULES: tuple[str, ...] = ("fitted", "chosen")
"""How the fusion's context weights are set (:func:`fit_belief`'s ``weight_rule``): fitted on the
episodes, or those or the recognisers' own, chosen on held-out objects
(:mod:`ikt_ros.belief.weight_choice`)."""

WEIGHTS = "chosen"
"""The default of :data:`WEIGHT_RULES`."""

MAX_TRIALS = 2
"""The learned order may do a behavior up to this many times (another recorded trial)."""

BORROW_BELOW = 20
"""``auto`` statistics: borrow the source's when the target explored fewer objects."""


@dataclass(frozen=True)
class TaskWeights:
    """The context weights a task's belief fuses with: ``weights``; ``fell_back``: the fit gave
    every context 0 and the recognisers' own are used; ``choice``: the record of
    :func:`~ikt_ros.belief.weight_choice.choose_weights` (rule ``"chosen"``), else None."""

    weights: dict[str, float]
    fell_back: bool = False
    choice: dict[str, Any] | None = None


def task_weights(table: EpisodeTable, recognisers: Mapping[str, float] | None,
                 weight_rule: str, *, seed: int = 0) -> TaskWeights:
    """The context weights of a belief fitted on ``table`` under ``weight_rule`` (one of
    :data:`WEIGHT_RULES`), ``recognisers``: the recognisers' own weights (or None).

    The one rule for the deployed fit and for every candidate the source-mass check scores
    (:func:`ikt_ros.belief.blend.choose_source_mass`), so the check compares what would be
    deployed."""
    weights = fit_weights(table, seed=seed)
    if not any(w > 0 for w in weights.values()) and recognisers:
        # no context beat the prior out of fold: keep the recognisers' own weights
        return TaskWeights(dict(recognisers), fell_back=True)
    if weight_rule == "chosen" and recognisers:
        choice = choose_weights(table, recognisers, seed=seed, fitted=weights)
        return TaskWeights(choice.weights, choice=choice.to_dict())
    return TaskWeights(weights)


def _weights_rule(recognisers: Mapping[str, float] | None, weight_rule: str,
                  seed: int) -> WeightsFor:
    def weights_for(table: EpisodeTable) -> Mapping[str, float]:
        return task_weights(table, recognisers, weight_rule, seed=seed).weights
    return weights_for


def stop_index(posteriors: Sequence[F64Array], thresholds: Sequence[float]) -> Any:
    """Per episode, the index of the first prefix at which every task is settled (else last).

    ``posteriors[t]`` ``(B, n, n_classes_t)``; returns ``(n,)`` ints in ``0..B-1``.
    """
    settled = np.ones(posteriors[0].shape[:2], dtype=bool)
    for post, tau in zip(posteriors, thresholds, strict=True):
        settled &= post.max(axis=2) >= tau
    settled[-1] = True
    return np.argmax(settled, axis=0)


def learn_threshold(table: EpisodeTable, fusion: TaskFusion, order: Sequence[str], *,
                    margin: float = MARGIN) -> float:
    """Smallest threshold of :data:`THRESHOLDS` from which on at most ``margin`` points are
    lost (module docstring)."""
    valid = table.y >= 0
    if not np.any(valid):
        return 1.0
    post = prefix_posteriors(table.subset(valid), fusion, order)
    y = table.y[valid]
    w = table.weights()[valid]
    right = post.argmax(axis=2) == y[None, :]  # (B, n)
    full = 100.0 * float(np.average(right[-1], weights=w))
    chosen = 1.0
    for tau in reversed(THRESHOLDS):
        k = stop_index([post], [tau])
        if 100.0 * float(np.average(right[k, np.arange(len(y))], weights=w)) < full - margin:
            break
        chosen = tau
    return chosen


LOW_THRESHOLDS: tuple[float, ...] = (0.3, 0.35, 0.4, 0.45)
"""Thresholds below :data:`THRESHOLDS`, open only to a property whose every-behavior belief is
itself unsure (:func:`settled_floor`)."""


def settled_floor(full_accuracy: float) -> float:
    """The lowest per-k threshold of a property whose every-behavior accuracy (out of fold,
    fraction) is ``full_accuracy``: :data:`SETTLED_MIN`, or that accuracy where it is lower.

    A calibrated posterior is right about as often as its maximum says; one as sure as the
    every-behavior belief is on average is as settled as the property gets. With 10 target
    objects a 7-class contents belief is right about half the time even after every behavior,
    so it would never reach 0.8 and the robot would never stop early. Where the property is
    learned well (every-behavior accuracy >= 0.8, as on the real UR5 with 76 objects) this is
    :data:`SETTLED_MIN` unchanged. The learners' grid starts at the first of
    :data:`LOW_THRESHOLDS` and :data:`THRESHOLDS` at or above this floor (a property right 76 %
    of the time may go no lower than 0.8); putting the floor itself on the grid was measured
    and not adopted (docs/belief.md, session 13)."""
    return min(SETTLED_MIN, max(full_accuracy, LOW_THRESHOLDS[0]))


def learn_thresholds_by_k(table: EpisodeTable, fusion: TaskFusion, order: Sequence[str], *,
                          margin: float = MARGIN) -> tuple[float, ...]:
    """Thresholds after k = 1..K-1 trials along ``order``, learned greedily on ``table``.

    Start from never stopping early (1.0 for every k); then, step by step, lower one k's
    threshold to the next smaller value of :data:`THRESHOLDS` (not below
    :data:`SETTLED_MIN`, or the property's every-behavior accuracy where that is lower,
    :func:`settled_floor`; then :data:`LOW_THRESHOLDS` too), taking the move that saves the
    most behaviors per accuracy point lost, as long as the (episode-weighted) accuracy at the
    stop stays within ``margin`` points of fusing every behavior once (the all-behaviors
    mark; an order with repeats may end above it, and stopping may give that extra back).
    Every state on the path met
    the margin, so (as with :func:`learn_threshold`) a lucky dip of the noisy out-of-fold curve
    cannot be jumped to. A confident object stops after one behavior, a doubtful one goes on.
    """
    valid = table.y >= 0
    if not np.any(valid) or len(order) < 2:
        return ()
    sub = table.subset(valid)
    w = sub.weights() / sub.weights().sum()
    right, conf, full, grid = _stop_curves(sub, fusion, order, w)
    B, n = right.shape

    def evaluate(idx: Sequence[int]) -> tuple[float, float]:
        settled = np.vstack([conf[:-1] >= np.asarray([grid[i] for i in idx])[:, None],
                             np.ones((1, n), dtype=bool)])
        k = np.argmax(settled, axis=0)
        return float(w @ (k + 1.0)), 100.0 * float(w @ right[k, np.arange(n)])

    idx = [len(grid) - 1] * (B - 1)
    used, acc = evaluate(idx)
    while True:
        best: tuple[float, list[int], float, float] | None = None
        for j in range(B - 1):
            if idx[j] == 0:
                continue
            cand = list(idx)
            cand[j] -= 1
            u, a = evaluate(cand)
            if a < full - margin:
                continue
            rate = (used - u) / max(acc - a, 1e-3)
            if best is None or rate > best[0]:
                best = (rate, cand, u, a)
        if best is None:
            break
        _, idx, used, acc = best
    return tuple(grid[i] for i in idx)


def _stop_curves(table: EpisodeTable, fusion: TaskFusion, order: Sequence[str],
                 w: F64Array) -> tuple[F64Array, F64Array, float, tuple[float, ...]]:
    """What the stop learners score, on ``table``'s episodes (all valid) weighted by ``w``
    ``(n,)`` (summing to 1): whether the fused posterior is right ``(B, n)`` and its top
    probability ``(B, n)`` after each step of ``order``; the accuracy in percent of fusing
    every behavior once; and the thresholds a property may use (the grid from its
    :func:`settled_floor`)."""
    post = prefix_posteriors(table, fusion, order)
    right = (post.argmax(axis=2) == table.y[None, :]).astype(np.float64)
    once = prefix_posteriors(table, fusion, list(dict.fromkeys(order)))[-1]
    full = 100.0 * float(w @ (once.argmax(axis=1) == table.y))
    floor = settled_floor(full / 100.0)
    grid = tuple(t for t in (*LOW_THRESHOLDS, *THRESHOLDS) if t >= floor - 1e-9)
    return right, post.max(axis=2), full, grid


def learn_thresholds_joint(tables: Mapping[str, EpisodeTable],
                           fusions: Mapping[str, TaskFusion], order: Sequence[str], *,
                           margin: float = MARGIN) -> dict[str, tuple[float, ...]]:
    """Per-k thresholds of every task learned *together*, for the stop the plan makes: an
    object stops once every property is settled (:meth:`ExplorationPlan.settled`).

    :func:`learn_thresholds_by_k` learns each property's thresholds as if that property alone
    decided the stop; under the joint rule a property that settles early waits for the other
    anyway, so both are more cautious than the margin asks. Here the greedy path lowers one
    (task, k) threshold at a time on the episodes every table holds (same object and trial),
    scoring the joint stop, and every task's accuracy at the stop must stay within ``margin``
    points of fusing every behavior once. Grids and floors as in
    :func:`learn_thresholds_by_k`. Falls back to it per task when fewer than 2 tasks share
    episodes."""
    names = [t for t, tab in tables.items() if np.any(tab.y >= 0)]
    if len(order) < 2 or not names:
        return {}
    keysets = []
    for t in names:
        tab = tables[t]
        v = tab.y >= 0
        keysets.append({(str(o), int(r)) for o, r in zip(tab.objects[v], tab.trials[v],
                                                         strict=True)})
    common = sorted(set.intersection(*keysets))
    if len(names) < 2 or len(common) < 4:
        return {t: learn_thresholds_by_k(tables[t], fusions[t], order, margin=margin)
                for t in names}
    conf, right, grids, full = {}, {}, {}, {}
    w: F64Array | None = None
    for t in names:
        tab = tables[t]
        index = {(str(o), int(r)): i for i, (o, r) in enumerate(zip(tab.objects, tab.trials,
                                                                     strict=True))}
        sub = tab.subset(np.asarray([index[e] for e in common], dtype=np.intp))
        if w is None:
            w = sub.weights() / sub.weights().sum()
        right[t], conf[t], full[t], grids[t] = _stop_curves(sub, fusions[t], order, w)
    assert w is not None
    B, n = right[names[0]].shape

    def evaluate(idx: Mapping[str, Sequence[int]]) -> tuple[float, dict[str, float]]:
        settled = np.ones((B, n), dtype=bool)
        for t in names:
            tau = np.asarray([grids[t][i] for i in idx[t]])[:, None]
            settled[:-1] &= conf[t][:-1] >= tau
        k = np.argmax(settled, axis=0)
        return float(w @ (k + 1.0)), {t: 100.0 * float(w @ right[t][k, np.arange(n)])
                                      for t in names}

    idx = {t: [len(grids[t]) - 1] * (B - 1) for t in names}
    used, acc = evaluate(idx)
    while True:
        best: tuple[float, dict[str, list[int]], float, dict[str, float]] | None = None
        for t in names:
            for j in range(B - 1):
                if idx[t][j] == 0:
                    continue
                cand = {u: list(v) for u, v in idx.items()}
                cand[t][j] -= 1
                u, a = evaluate(cand)
                if any(a[x] < full[x] - margin for x in names):
                    continue
                lost = sum(max(acc[x] - a[x], 0.0) for x in names)
                # under the joint stop one property's move may save nothing until the other
                # one's follows: such a move is taken only when none saves, the cheapest first
                # (thresholds only fall, so the path ends)
                rate = (used - u) / max(lost, 1e-3) if used - u > 1e-12 else -lost
                if best is None or rate > best[0]:
                    best = (rate, cand, u, a)
        if best is None:
            break
        _, idx, used, acc = best
    return {t: tuple(grids[t][i] for i in idx[t]) for t in names}


def behavior_confusions(table: EpisodeTable, fusion: TaskFusion,
                        behaviors: Sequence[str]) -> dict[str, tuple[tuple[float, ...], ...]]:
    """Row-normalised confusion ``C[true, said]`` of each behavior's own fused contexts."""
    n_cls = len(table.classes)
    valid = table.y >= 0
    out = {}
    for b in behaviors:
        counts = np.full((n_cls, n_cls), 0.5)
        keys = [k for k in table.contexts_of([b]) if fusion.context_weights.get(k, 0.0) > 0]
        if keys:
            said = softmax_rows(fusion.pooled_log_scores(
                {k: table.log_p[k][valid] for k in keys})).argmax(axis=1)
            np.add.at(counts, (table.y[valid], said), table.weights()[valid])
        else:
            counts[:] = 1.0  # no informative context: says nothing
        C = counts / counts.sum(axis=1, keepdims=True)
        out[b] = tuple(tuple(round(float(v), 6) for v in row) for row in C)
    return out


def align(table: EpisodeTable, classes: Sequence[str]) -> EpisodeTable:
    """The table with its class columns in ``classes``' order (missing classes get p = 0)."""
    cls = tuple(classes)
    if cls == table.classes:
        return table
    src = {c: i for i, c in enumerate(table.classes)}
    floor = np.log(EPS)
    log_p = {}
    for k, lp in table.log_p.items():
        out = np.full((len(table), len(cls)), floor)
        for j, c in enumerate(cls):
            if c in src:
                out[:, j] = lp[:, src[c]]
        log_p[k] = out
    index = {c: i for i, c in enumerate(cls)}
    y = np.asarray([index.get(table.classes[i], -1) if i >= 0 else -1 for i in table.y],
                   dtype=np.intp)
    return EpisodeTable(cls, y, table.objects, table.trials, log_p, table.weight)


@dataclass(frozen=True)
class BeliefFit:
    """A fitted fusion and plan, and how they were obtained (``info``)."""

    fusion: FusionModel
    plan: ExplorationPlan
    info: Mapping[str, Any] = field(default_factory=dict)

    def to_manifest(self) -> dict[str, Any]:
        """``manifest["belief"]`` of a bundle."""
        return {"fusion": self.fusion.to_dict(), "plan": self.plan.to_dict(),
                "statistics": self.fusion.statistics, **dict(self.info)}


def fit_belief(
    tables: Mapping[str, EpisodeTable | None],
    classes: Mapping[str, Sequence[str]],
    *,
    durations_s: Mapping[str, float],
    durations_from: str,
    source_tables: Mapping[str, EpisodeTable] | None = None,
    fallback_weights: Mapping[str, Mapping[str, float]] | None = None,
    behaviors: Sequence[str] | None = None,
    seed: int = 0,
    source_masses: Sequence[float] = SOURCE_MASSES,
    margin: float | None = None,
    temperature_prior: float | None = None,
    stop: str | None = None,
    weight_rule: str | None = None,
) -> BeliefFit:
    """Fit the belief of every task (``tables[task]``: the target's out-of-fold episodes).

    With ``source_tables``, each task's statistics are the target's own, the source's or a
    blend, chosen among ``source_masses`` by the target's held-out evidence
    (:mod:`ikt_ros.belief.blend`; ``(inf,)`` forces the source's); ``info["statistics_by_task"]``
    says which and why. A task without episodes on either side, or whose fit gives every
    context weight 0 (nothing beats the prior out of fold), keeps ``fallback_weights[task]``
    (the recognisers' own; listed in ``info["fallback_weights"]``). ``margin``: accuracy
    points the learned stop may lose out of fold (default :data:`MARGIN`);
    ``temperature_prior``: episodes' worth of the prior on ``log T`` (default
    :data:`ikt_ros.belief.fit.TEMPERATURE_PRIOR`); ``stop``: how the per-k thresholds are
    learned, ``"separate"`` per property (:func:`learn_thresholds_by_k`) or ``"joint"``
    (:func:`learn_thresholds_joint`; default :data:`STOP`); ``weight_rule``: ``"fitted"`` (fit
    the context weights on the episodes) or ``"chosen"`` (those or ``fallback_weights``,
    whichever fuses the episodes' held-out objects better,
    :func:`ikt_ros.belief.weight_choice.choose_weights`; recorded in
    ``info["weights_by_task"]``); default :data:`WEIGHTS`.
    """
    margin = MARGIN if margin is None else margin
    weight_rule = WEIGHTS if weight_rule is None else weight_rule
    if weight_rule not in WEIGHT_RULES:
        raise ModelError(f"belief weights rule {weight_rule!r}: expected one of "
                         f"{', '.join(WEIGHT_RULES)}")
    stop = STOP if stop is None else stop
    if stop not in STOPS:
        raise ModelError(f"belief stop rule {stop!r}: expected one of {', '.join(STOPS)}")
    fit_on: dict[str, EpisodeTable] = {}
    own_tables: dict[str, EpisodeTable] = {}
    choices: dict[str, SourceMassChoice] = {}
    for task in classes:
        own = tables.get(task)
        if own is not None and len(own):
            own_tables[task] = align(own, classes[task])
    present = sorted({b for t in [*own_tables.values(), *(source_tables or {}).values()]
                      for b in t.behaviors},
                     key=lambda b: (BEHAVIORS.index(b) if b in BEHAVIORS else 99, b))
    behaviors = tuple(behaviors) if behaviors is not None else tuple(present)
    for task in classes:
        own = own_tables.get(task)
        src = (source_tables or {}).get(task)
        if src is not None and len(src):
            src = align(src, classes[task])
            fallback = (fallback_weights or {}).get(task)
            choices[task] = choose_source_mass(
                own, src, behaviors, masses=source_masses, seed=seed, max_trials=MAX_TRIALS,
                # each candidate is scored with the weights the belief would deploy
                weights_for=_weights_rule(fallback, weight_rule, seed),
                temperature_prior=temperature_prior)
            chosen = fitting_table(own, src, choices[task].mass)
        else:
            chosen = own
        if chosen is not None and len(chosen):
            fit_on[task] = chosen
    used = {c.used for c in choices.values()}
    statistics = ("target" if not used or used == {"target"} else
                  "source" if used == {"source"} else "blend")
    tasks: dict[str, TaskFusion] = {}
    calibrated_on: dict[str, str] = {}
    fallbacks: list[str] = []
    weight_choices: dict[str, dict[str, Any]] = {}
    for task, cls in classes.items():
        temperatures: tuple[float, ...] = ()
        if task in fit_on:
            chosen_weights = task_weights(fit_on[task], (fallback_weights or {}).get(task),
                                          weight_rule, seed=seed)
            weights = chosen_weights.weights
            if chosen_weights.fell_back:
                fallbacks.append(task)
            if chosen_weights.choice is not None:
                weight_choices[task] = chosen_weights.choice
            own = own_tables.get(task)
            calibrate, calibrated_on[task] = fit_on[task], "source"
            if own is not None:
                # the target's recognisers (fewer objects) are less sure than the source's
                calibrate, calibrated_on[task] = own, "target"
            temperatures = fit_temperatures(calibrate, weights, seed=seed,
                                            prior=temperature_prior)
        else:
            weights = dict((fallback_weights or {}).get(task, {}))
        tasks[task] = TaskFusion(classes=tuple(cls), context_weights=weights,
                                 temperatures=temperatures)
        if task in fit_on and MAX_TRIALS > 1:
            tasks[task] = replace(tasks[task], repeat_gain=fit_repeat_gain(
                own_tables.get(task, fit_on[task]), tasks[task], max_trials=MAX_TRIALS,
                seed=seed))
    fusion = FusionModel(tasks=tasks, statistics=statistics,
                         meta={"fit": "out-of-fold log-likelihood, L1", "l1": L1})
    fitted = {t: tasks[t] for t in fit_on}
    if fit_on:
        order = learn_order(fit_on, fitted, behaviors, max_trials=MAX_TRIALS)
        thresholds = {t: learn_threshold(fit_on[t], fitted[t], order, margin=margin)
                      for t in fit_on}
        by_k = (learn_thresholds_joint(fit_on, fitted, order, margin=margin)
                if stop == "joint" else
                {t: learn_thresholds_by_k(fit_on[t], fitted[t], order, margin=margin)
                 for t in fit_on})
        confusions = {t: behavior_confusions(fit_on[t], fitted[t], behaviors) for t in fit_on}
        plan = ExplorationPlan(order=order, durations_s=dict(durations_s), threshold=0.9,
                               policy="learned", statistics=statistics, gain="bits",
                               thresholds=thresholds, confusions=confusions,
                               thresholds_by_k={t: v for t, v in by_k.items() if v})
    else:
        plan = ExplorationPlan(order=tuple(b for b in BEHAVIORS if b in behaviors)
                               or BEHAVIORS, durations_s=dict(durations_s),
                               statistics=statistics)
    info = {"durations_from": durations_from, "stop": stop, "margin": margin,
            "temperature_prior": (TEMPERATURE_PRIOR if temperature_prior is None
                                  else float(temperature_prior)),
            "episodes": {t: len(v) for t, v in fit_on.items()},
            "temperatures_from": calibrated_on, "fallback_weights": fallbacks,
            "weights": weight_rule, "weights_by_task": weight_choices,
            "statistics_by_task": {t: c.to_dict() for t, c in choices.items()}}
    return BeliefFit(fusion=fusion, plan=plan, info=info)


def belief_from_models(
    models: Mapping[str, Any],
    *,
    durations_s: Mapping[str, float],
    durations_from: str,
    source_tables: Mapping[str, EpisodeTable] | None = None,
    seed: int = 0,
    source_masses: Sequence[float] = SOURCE_MASSES,
    **options: Any,
) -> BeliefFit:
    """:func:`fit_belief` on trained :class:`~ikt_ros.transfer.TransferModel` s (per task);
    ``options``: more keyword arguments of :func:`fit_belief` (``margin``, ...)."""
    tables = {t: table_from_oof(m.recognizer) for t, m in models.items()}
    behaviors = sorted({k.split("-", 1)[0] for m in models.values()
                        for k in m.recognizer.classifiers_},
                       key=lambda b: (BEHAVIORS.index(b) if b in BEHAVIORS else 99, b))
    fitted = fit_belief(tables, {t: tuple(m.classes) for t, m in models.items()},
                        durations_s=durations_s, durations_from=durations_from,
                        source_tables=source_tables,
                        fallback_weights={t: dict(m.recognizer.weights_)
                                          for t, m in models.items()},
                        behaviors=behaviors, seed=seed, source_masses=source_masses,
                        **options)
    gated = any(hasattr(m, "gates") for m in models.values())
    return replace(fitted, info={**fitted.info, "fitted_on": FITTED_ON_GATED if gated
                                 else FITTED_ON_RECOGNISER})


FITTED_ON_RECOGNISER = "recogniser out of fold"
"""``manifest["belief"]["fitted_on"]``: the recognisers' own out-of-fold view (for KEMA and EDN
it saw the held-out object in the projection; the demo's KEMA bundle is fitted on
:data:`ikt_ros.gating.model.HELD_OUT_VIEW` instead)."""

FITTED_ON_GATED = "gated pool out of fold, KEMA held out from its projection"
"""``manifest["belief"]["fitted_on"]`` of a gated bundle
(:func:`ikt_ros.gating.model.pooled_oof`)."""


