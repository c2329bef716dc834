"""The anytime protocol: object-level recognition after 1..B behaviors, early stopping, ECE.

For every method, target object count ``n`` and fold, the target's model is trained on the
first ``n`` training objects (as in the property protocol); its belief (fusion weights, learned
order, thresholds, confusions) is fitted on those objects' out-of-fold evidence only
(:mod:`ikt_ros.belief.learn`). Each test *episode* is one test object explored with trial ``t``
of every behavior (the rows the property protocol scores with all contexts at once). Each order
(``fixed``: the paper's, ``learned``, ``active``: information gain per second) is walked with
:class:`~ikt_ros.belief.ObjectBelief` and :class:`~ikt_ros.belief.ExplorationPlan`, the very
classes the live node uses: accuracy after k behaviors, and where the plan's stopping rule
stops (behaviors, robot seconds, accuracy). With a source dataset, the same is repeated with
the source robot's statistics (``borrowed``). ``property_accuracy`` is the property protocol's
weighted sum of every context on the same models and test rows.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ikt_ros.belief import ExplorationPlan, FusionModel, ObjectBelief, TrialEvidence
from ikt_ros.belief.blend import SOURCE_MASSES
from ikt_ros.belief.durations import DURATIONS_FROM, behavior_durations
from ikt_ros.belief.fusion import EPS
from ikt_ros.belief.learn import MAX_TRIALS, BeliefFit, fit_belief
from ikt_ros.belief.order import prefix_posteriors, repeat_rows
from ikt_ros.belief.plan import with_policy
from ikt_ros.belief.source import source_tables
from ikt_ros.belief.tables import EpisodeTable, table_from_oof, table_from_rows
from ikt_ros.dataset import labeled_rows
from ikt_ros.errors import EvaluationError
from ikt_ros.evaluation.folds import Fold
from ikt_ros.evaluation.runner import run_units
from ikt_ros.evaluation.setup import EvalSetup
from ikt_ros.records import F64Array
from ikt_ros.transfer import TransferModel, TransferOptions, source_key, train_transfer

ORDERS: tuple[str, ...] = ("fixed", "learned", "active")
ECE_BINS = 15


@dataclass(frozen=True)
class PlanRun:
    """One plan walked over a fold's test episodes (``n`` episodes, ``B`` behaviors).

    ``right`` ``(B, n)``: correct after k+1 behaviors; ``confidence`` ``(B, n)``: posterior
    maximum; ``used`` ``(n,)`` behaviors at the stop, ``seconds`` ``(n,)``, ``right_stop``
    ``(n,)``.
    """

    right: F64Array
    confidence: F64Array
    used: F64Array
    seconds: F64Array
    right_stop: F64Array


@dataclass(frozen=True)
class AnytimeUnit:
    """Result of one (method, fold, count): per statistics (``target``/``source``) and order."""

    method: str
    fold: str
    count: int
    runs: Mapping[str, Mapping[str, PlanRun]]
    orders: Mapping[str, tuple[str, ...]]
    property_right: F64Array
    choices: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    all_trials_right: Mapping[str, F64Array] = field(default_factory=dict)
    all_recorded_right: Mapping[str, F64Array] = field(default_factory=dict)
    episode_objects: tuple[str, ...] = ()


def walk(table: EpisodeTable, fusion: FusionModel, plan: ExplorationPlan, task: str,
         behaviors: Sequence[str]) -> PlanRun:
    """Walk ``plan`` over every episode of ``table`` (see :class:`PlanRun`).

    ``K`` steps: every behavior once, plus the repeats the plan's order asks for (a repeat
    uses the object's next recorded trial, :func:`~ikt_ros.belief.order.repeat_rows`)."""
    n = len(table)
    steps = len(plan.ranked(ObjectBelief("probe", fusion)))  # distinct behaviors
    if plan.policy != "active":
        steps = len(plan.order)
    K = max(steps, 1)
    right = np.zeros((K, n))
    confidence = np.zeros((K, n))
    used, seconds, right_stop = np.zeros(n), np.zeros(n), np.zeros(n)
    contexts = {b: table.contexts_of([b]) for b in behaviors}
    repeats = [repeat_rows(table, r) for r in range(K)]
    for e in range(n):
        belief = ObjectBelief(f"{table.objects[e]}#{table.trials[e]}", fusion)
        stopped = False
        for k in range(K):
            if k > 0 and not stopped and plan.next_step(belief).done:
                stopped = True
                used[e], right_stop[e] = k, right[k - 1, e]
            ranked = plan.ranked(belief)
            behavior = str(ranked[0].behavior) if ranked else next(
                b for b in behaviors if b not in belief.behaviors)
            row = repeats[belief.behaviors.count(behavior)][e]
            probs = {key: np.clip(np.exp(table.log_p[key][row]) - EPS, 0.0, None)
                     for key in contexts[behavior]}
            belief.update(TrialEvidence(behavior, k, {task: probs}, int(table.trials[row])))
            if not stopped:
                seconds[e] += float(plan.durations_s.get(behavior, 0.0))
            estimate = belief.posterior(task)
            right[k, e] = float(estimate.label == table.classes[table.y[e]]
                                if table.y[e] >= 0 else 0.0)
            confidence[k, e] = estimate.probability
        if not stopped:
            used[e], right_stop[e] = K, right[K - 1, e]
    return PlanRun(right, confidence, used, seconds, right_stop)


def _options(setup: EvalSetup, method: str, count: int) -> TransferOptions:
    return TransferOptions(
        method=method, task=setup.task, correspondence=setup.correspondence,
        classifier=setup.classifier, augment=setup.augment, seed=setup.seed + 7919 * count,
        edn_epochs=setup.edn_epochs, device=setup.device, torch_threads=setup.torch_threads,
        kema_preset=setup.kema_preset,
    )


def _source_objects(setup: EvalSetup, fold: Fold) -> list[str]:
    return setup.source_objects(fold.test)


def source_table(setup: EvalSetup, fold: Fold) -> EpisodeTable | None:
    """The source robot's own out-of-fold episodes, keyed by the target's contexts."""
    assert setup.source is not None and setup.source_robot is not None
    tables = source_tables(setup.source, setup.source_robot, setup.pairs,
                           _source_objects(setup, fold), [setup.task],
                           classifier=setup.classifier, seed=setup.seed)
    return tables.get(setup.task)


def held_out_table(setup: EvalSetup, model: TransferModel,
               tests: Sequence[str]) -> tuple[EpisodeTable, F64Array]:
    """The test episodes' per-context distributions, and the property protocol's combined
    prediction being right ``(n,)``."""
    Xs, ref = {}, None
    for _, t_ctx in setup.pairs:
        rows = labeled_rows(setup.target, setup.target_robot, t_ctx, tests, setup.task)
        Xs[t_ctx.key] = rows.X
        if ref is None:
            ref = rows
        elif not (np.array_equal(ref.groups, rows.groups)
                  and np.array_equal(ref.trials, rows.trials)):
            raise EvaluationError(
                f"test rows of {t_ctx.key} do not line up with the other contexts "
                "(every context needs the same trials of every test object)")
    assert ref is not None
    proba = {k: model.context_proba(k, X) for k, X in Xs.items()}
    table = table_from_rows(model.classes, ref.y, ref.groups, ref.trials, proba)
    classes = np.asarray(model.classes, dtype=np.str_)
    combined = classes[np.argmax(model.predict_proba(Xs), axis=1)] == ref.y
    return table, combined.astype(np.float64)


def _anytime_unit(setup: EvalSetup, method: str, fold: Fold, count: int,
                  borrow: bool) -> AnytimeUnit:
    source_objects = _source_objects(setup, fold) if method != "baseline" else []
    model = train_transfer(
        _options(setup, method, count), setup.target, setup.target_robot,
        list(fold.train[:count]), setup.pairs, source=setup.source,
        source_robot=setup.source_robot, source_objects=source_objects)
    table, property_right = held_out_table(setup, model, fold.test)
    behaviors = table.behaviors
    durations = behavior_durations(behaviors)
    own = table_from_oof(model.recognizer)
    # "source": the statistics the target would use with the source's (own, blend or the
    # source's, chosen on its own held-out objects); "source_only": the source's, forced
    variants: dict[str, tuple[Mapping[str, EpisodeTable] | None, tuple[float, ...]]] = {
        "target": (None, SOURCE_MASSES)}
    if borrow:
        src = source_table(setup, fold)
        if src is not None:
            variants["source"] = ({setup.task: src}, SOURCE_MASSES)
            variants["source_only"] = ({setup.task: src}, (math.inf,))
    runs: dict[str, dict[str, PlanRun]] = {}
    orders: dict[str, tuple[str, ...]] = {}
    choices: dict[str, Mapping[str, Any]] = {}
    all_trials: dict[str, F64Array] = {}
    all_recorded: dict[str, F64Array] = {}
    recorded = int(np.bincount(np.unique(table.objects, return_inverse=True)[1]).max()
                   ) if len(table) else 1
    for name, (borrowed, masses) in variants.items():
        fitted: BeliefFit = fit_belief(
            {setup.task: own}, {setup.task: model.classes}, durations_s=durations,
            durations_from=DURATIONS_FROM, source_tables=borrowed,
            fallback_weights={setup.task: dict(model.recognizer.weights_)},
            behaviors=behaviors, seed=setup.seed, source_masses=masses)
        orders[name] = tuple(fitted.plan.order)
        choice = fitted.info.get("statistics_by_task", {}).get(setup.task)
        if choice is not None:
            choices[name] = choice
        runs[name] = {order: walk(table, fitted.fusion, with_policy(fitted.plan, order),
                                  setup.task, behaviors) for order in ORDERS}
        all_trials[name] = all_trials_right(table, fitted.fusion, setup.task, behaviors)
        all_recorded[name] = all_trials_right(table, fitted.fusion, setup.task, behaviors,
                                              trials=recorded)
    return AnytimeUnit(method, fold.name, count, runs, orders, property_right, choices,
                       all_trials, all_recorded, tuple(str(o) for o in table.objects))


def all_trials_right(table: EpisodeTable, fusion: FusionModel, task: str,
                     behaviors: Sequence[str], *, trials: int = MAX_TRIALS) -> F64Array:
    """``(n,)``: right after fusing ``trials`` trials of every behavior (a repeat is the
    object's next recorded trial; :data:`~ikt_ros.belief.learn.MAX_TRIALS`: every trial a
    plan may do; the most an object has: every trial recorded on it)."""
    valid = table.y >= 0
    post = prefix_posteriors(table, fusion.tasks[task], list(behaviors) * max(trials, 1))
    if post.shape[0] == 0:
        return np.zeros(len(table))
    right: F64Array = ((post[-1].argmax(axis=1) == table.y) & valid).astype(np.float64)
    return right


def run_anytime_protocol(
    setup: EvalSetup,
    methods: Sequence[str],
    folds: Sequence[Fold],
    counts: Sequence[int],
    *,
    borrow: bool | None = None,
    jobs: int = 1,
    backend: str = "loky",
    progress: bool = True,
) -> dict[str, Any]:
    """Run every (method, fold, count) unit; return the JSON report (README, "Anytime")."""
    setup.check(tuple(methods))
    if setup.task not in ("weight", "content"):
        raise EvaluationError("the anytime protocol needs --task weight or content")
    n_train = min(len(f.train) for f in folds)
    bad = [c for c in counts if not 1 <= c <= n_train]
    if bad:
        raise EvaluationError(f"counts {bad} outside 1..{n_train} training objects per fold")
    borrow = setup.source is not None if borrow is None else borrow
    if borrow and setup.source is None:
        raise EvaluationError("borrowing source statistics needs --source DATASET")
    started = time.perf_counter()
    units: list[tuple[Any, ...]] = [(setup, m, f, c, borrow) for m in methods for f in folds
                                     for c in counts]
    results = run_units(_anytime_unit, units, jobs=jobs, backend=backend,
                        desc=f"{setup.task} anytime protocol", progress=progress)
    return anytime_report(setup, methods, folds, counts, results,
                          time.perf_counter() - started)


def expected_calibration_error(confidence: F64Array, right: F64Array,
                               bins: int = ECE_BINS) -> tuple[float, dict[str, list[float]]]:
    """ECE (fraction) of top-label confidences, equal-width bins, and the reliability table."""
    edges = np.linspace(0.0, 1.0, bins + 1)
    index = np.clip(np.digitize(confidence, edges[1:-1]), 0, bins - 1)
    ece = 0.0
    table: dict[str, list[float]] = {"confidence": [], "accuracy": [], "count": []}
    for b in range(bins):
        m = index == b
        if not np.any(m):
            continue
        conf, acc = float(confidence[m].mean()), float(right[m].mean())
        ece += m.mean() * abs(conf - acc)
        table["confidence"].append(round(conf, 4))
        table["accuracy"].append(round(acc, 4))
        table["count"].append(int(m.sum()))
    return float(ece), table


def _pct(x: float) -> float:
    return round(100.0 * float(x), 3)


def _order_summary(runs: Sequence[PlanRun]) -> dict[str, Any]:
    right = np.concatenate([r.right for r in runs], axis=1)
    per_fold = [100.0 * r.right.mean(axis=1) for r in runs]
    return {
        "accuracy_by_k": [_pct(v) for v in right.mean(axis=1)],
        "std_by_k": [round(float(v), 3) for v in np.std(per_fold, axis=0)],
        "stopping": {
            "mean_behaviors": round(float(np.concatenate([r.used for r in runs]).mean()), 3),
            "mean_seconds": round(float(np.concatenate([r.seconds for r in runs]).mean()), 3),
            "accuracy": _pct(np.concatenate([r.right_stop for r in runs]).mean()),
        },
    }


def by_distinct_behaviors(runs: Sequence[PlanRun],
                          orders: Sequence[Sequence[str]]) -> dict[str, list[float]]:
    """The learned order read by *distinct* behaviors done (a repeat is more of the same
    behavior): accuracy (percent, all episodes) with m = 1..B behaviors done, each as often
    as the order does it before the next new behavior, and the mean trials that took."""
    right: dict[int, list[F64Array]] = {}
    trials: dict[int, list[float]] = {}
    for run, order in zip(runs, orders, strict=True):
        steps = min(len(order), run.right.shape[0])
        seen: list[str] = []
        last: dict[int, int] = {}
        for k, behavior in enumerate(order[:steps]):
            if behavior not in seen:
                seen.append(behavior)
            last[len(seen)] = k
        for m, k in last.items():
            right.setdefault(m, []).append(run.right[k])
            trials.setdefault(m, []).extend([k + 1.0] * run.right.shape[1])
    if not right or len({len(r) for r in right.values()}) != 1:
        return {}  # a fold whose order lacks some behavior: no common reading
    ms = sorted(right)
    return {"accuracy_by_behaviors": [_pct(np.concatenate(right[m]).mean()) for m in ms],
            "trials_by_behaviors": [round(float(np.mean(trials[m])), 3) for m in ms]}


def _padded(runs: Sequence[PlanRun]) -> list[PlanRun]:
    """Runs with as many steps as the longest (orders of folds may differ in repeats): after
    its last step an episode keeps its final belief."""
    K = max(r.right.shape[0] for r in runs)

    def pad(a: F64Array) -> F64Array:
        return np.vstack([a, np.repeat(a[-1:], K - a.shape[0], axis=0)])

    return [PlanRun(pad(r.right), pad(r.confidence), r.used, r.seconds, r.right_stop)
            for r in runs]


def _against_own(units: Sequence[AnytimeUnit], run: str, own: dict[str, Any]) -> dict[str, Any]:
    """The summary of the borrowed-statistics ``run`` (``"source"``: chosen per fold,
    ``"source_only"``: the source's alone), with its gain over ``own`` per order and k."""
    summary = _statistics_summary(units, run)
    summary["statistics"] = "source"
    summary["gain_by_k"] = {
        o: [round(b - a, 3) for a, b in zip(own["orders"][o]["accuracy_by_k"],
                                            summary["orders"][o]["accuracy_by_k"], strict=False)]
        for o in ORDERS}
    if all(u.episode_objects for u in units):
        summary["gain_se_by_k"] = {o: gain_standard_error(units, run, o) for o in ORDERS}
        summary["worst_gain"] = {o: worst_gain(summary["gain_by_k"][o],
                                               summary["gain_se_by_k"][o]) for o in ORDERS}
    return summary


def worst_gain(gain: Sequence[float], se: Sequence[float]) -> dict[str, float | int | None]:
    """The step where ``gain`` (points, per k) is lowest: ``k`` (1-based), ``gain``, its
    standard error ``se`` and ``z = gain / se`` (None where the standard error is 0: the two
    plans agree on every episode there). Whether a dip is more than noise: with 95 test
    objects a per-k standard error is 1.5-2.5 points (docs/belief.md, session 11)."""
    if not gain:
        return {"k": None, "gain": None, "se": None, "z": None}
    i = int(np.argmin(gain))
    s = float(se[i]) if i < len(se) else 0.0
    return {"k": i + 1, "gain": float(gain[i]), "se": s,
            "z": round(float(gain[i]) / s, 3) if s > 0 else None}


def gain_standard_error(units: Sequence[AnytimeUnit], run: str, order: str) -> list[float]:
    """Standard error (points) of the per-k accuracy gain of ``run`` over the target's own
    statistics, paired per episode and clustered by test object (an object's episodes share
    its recognisers' errors): ``sqrt(sum_o D_o^2) / N`` with ``D_o`` the summed per-episode
    differences of object ``o`` (its fold's), ``N`` the episodes."""
    own = _padded([u.runs["target"][order] for u in units])
    other = _padded([u.runs[run][order] for u in units])
    K = max(own[0].right.shape[0], other[0].right.shape[0])

    def steps(r: PlanRun) -> F64Array:
        return np.vstack([r.right, np.repeat(r.right[-1:], K - r.right.shape[0], axis=0)])

    sq = np.zeros(K)
    n = 0
    for u, a, b in zip(units, own, other, strict=True):
        d = steps(b) - steps(a)  # (K, n_fold)
        codes = np.unique(np.asarray(u.episode_objects), return_inverse=True)[1]
        per_object = np.stack([np.bincount(codes, weights=row) for row in d])  # (K, objects)
        sq += (per_object ** 2).sum(axis=1)
        n += d.shape[1]
    return [round(100.0 * float(np.sqrt(v)) / max(n, 1), 3) for v in sq]


def _pooled_accuracy(key: str, rights: Sequence[Mapping[str, F64Array]],
                     stats: str) -> dict[str, float]:
    """``{key: percent}`` over every unit's episodes (empty where a unit lacks ``stats``)."""
    if not rights or not all(stats in r for r in rights):
        return {}
    return {key: _pct(np.concatenate([r[stats] for r in rights]).mean())}


def _statistics_summary(units: Sequence[AnytimeUnit], stats: str) -> dict[str, Any]:
    runs = {o: _padded([u.runs[stats][o] for u in units]) for o in ORDERS}
    learned = runs["learned"]
    conf = np.concatenate([r.confidence[-1] for r in learned])
    right = np.concatenate([r.right[-1] for r in learned])
    ece, reliability = expected_calibration_error(conf, right)
    # every behavior once (the fixed order's end; the learned order may add repeats)
    once = runs["fixed"]
    ece_by_k = [round(expected_calibration_error(
        np.concatenate([r.confidence[k] for r in learned]),
        np.concatenate([r.right[k] for r in learned]))[0], 4)
        for k in range(learned[0].right.shape[0])]
    orders = [list(u.orders[stats]) for u in units]
    by_behaviors = by_distinct_behaviors([u.runs[stats]["learned"] for u in units],
                                         [u.orders[stats] for u in units])
    summaries = {o: _order_summary(rs) for o, rs in runs.items()}
    summaries["learned"].update(by_behaviors)
    return {
        "orders": summaries,
        "all_behaviors_accuracy": _pct(np.concatenate([r.right[-1] for r in once]).mean()),
        "all_behaviors_per_fold": [_pct(r.right[-1].mean()) for r in once],
        "learned_end_accuracy": _pct(right.mean()),
        **_pooled_accuracy("all_trials_accuracy", [u.all_trials_right for u in units], stats),
        **_pooled_accuracy("all_recorded_accuracy", [u.all_recorded_right for u in units],
                           stats),
        "ece": round(ece, 4),
        "ece_by_k": ece_by_k,
        "reliability": reliability,
        "learned_orders": orders,
    }


def anytime_report(setup: EvalSetup, methods: Sequence[str], folds: Sequence[Fold],
                   counts: Sequence[int], results: Sequence[AnytimeUnit],
                   elapsed_s: float) -> dict[str, Any]:
    """Aggregate unit results into the report document (README, "Anytime report")."""
    report: dict[str, Any] = {
        "protocol": "anytime", "task": setup.task, "counts": list(counts),
        "orders": list(ORDERS), "classifier": setup.classifier, "augment": setup.augment,
        "seed": setup.seed, "target_robot": setup.target_robot,
        "source_robot": setup.source_label,
        **({"sources": list(setup.sources)} if setup.sources else {}),
        "pairs": [f"{source_key(s)}->{t.key}" for s, t in setup.pairs],
        "correspondence": setup.correspondence,
        "source_sees_test_objects": setup.source_sees_test_objects,
        "folds": [f.name for f in folds],
        "durations_s": behavior_durations(), "durations_from": DURATIONS_FROM,
        "ece_bins": ECE_BINS, "methods": {}, "elapsed_s": round(elapsed_s, 2),
    }
    for method in methods:
        per_count: dict[str, Any] = {}
        for c in counts:
            us = [u for u in results if u.method == method and u.count == c]
            entry = _statistics_summary(us, "target")
            entry["statistics"] = "target"
            entry["property_accuracy"] = _pct(np.concatenate([u.property_right
                                                              for u in us]).mean())
            if all("source" in u.runs for u in us) and us:
                entry["borrowed"] = _against_own(us, "source", entry)
                entry["borrowed"]["choices"] = [dict(u.choices.get("source", {})) for u in us]
            if all("source_only" in u.runs for u in us) and us:
                entry["borrowed_only"] = _against_own(us, "source_only", entry)
            per_count[str(c)] = entry
        report["methods"][method] = per_count
    return report
