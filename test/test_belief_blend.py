"""Borrowed context statistics as a prior the target's own held-out evidence can overrule.

Seeded synthetic episode tables: a context is *informative* (its distribution peaks on the true
class, 15 % confidently wrong) or *noise* (a random Dirichlet draw). A source whose informative
behavior is the target's must be used; one that trusts the wrong behavior must not.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ikt_ros.belief.blend import (
    choose_source_mass,
    heldout_curve,
    heldout_groups,
    object_groups,
)
from ikt_ros.belief.durations import behavior_durations
from ikt_ros.belief.learn import fit_belief
from ikt_ros.belief.tables import EpisodeTable, pooled, table_from_rows
from ikt_ros.errors import ModelError

CLASSES = tuple("abcd")
BEHAVIORS = ("grasp", "hold", "shake")
SEVEN = ("grasp", "pick", "hold", "shake", "lower", "drop", "push")


def _table(informative: dict[str, float], objects: int, trials: int, seed: int,
           prefix: str, behaviors: tuple[str, ...] = BEHAVIORS) -> EpisodeTable:
    """``informative[behavior]``: peak probability of that behavior's one context (0: noise)."""
    rng = np.random.default_rng(seed)
    obj_class = rng.integers(0, len(CLASSES), objects)
    y = np.repeat(obj_class, trials)
    n = len(y)
    proba = {}
    for b in behaviors:
        peak = informative.get(b, 0.0)
        if peak <= 0:
            proba[f"{b}-effort"] = rng.dirichlet(np.ones(len(CLASSES)), size=n)
            continue
        p = np.full((n, len(CLASSES)), (1 - peak) / (len(CLASSES) - 1))
        said = np.where(rng.random(n) < 0.15, (y + 1) % len(CLASSES), y)
        p[np.arange(n), said] = peak
        proba[f"{b}-effort"] = p
    return table_from_rows(CLASSES, [CLASSES[i] for i in y],
                           [f"{prefix}{i // trials}" for i in range(n)],
                           np.tile(np.arange(trials), objects), proba)


def test_pooled_weighs_the_source_by_mass() -> None:
    own = _table({"hold": 0.8}, objects=4, trials=2, seed=0, prefix="t")
    src = _table({"hold": 0.8}, objects=20, trials=3, seed=1, prefix="s")
    both = pooled(own, src, 0.5)
    w = both.weights()
    assert len(both) == len(own) + len(src)
    assert np.allclose(w[:len(own)], 1.0)
    assert math.isclose(w[len(own):].sum(), 0.5 * len(own))
    assert pooled(own, src, 0.0) is own
    with pytest.raises(ModelError, match="classes differ"):
        pooled(own, EpisodeTable(("x",), own.y, own.objects, own.trials, own.log_p), 1.0)


def test_object_groups_deal_every_object_once() -> None:
    groups = object_groups(["o3", "o1", "o2", "o1", "o4", "o5"], 2)
    assert sorted(o for g in groups for o in g) == ["o1", "o2", "o3", "o4", "o5"]
    assert len(groups) == 2


def test_the_check_holds_one_target_object_out_up_to_ten_objects() -> None:
    # each fit of the check should see nearly what the deployed belief sees: with 5 groups a
    # 10-object target was scored on fits of 8 objects, where a source helps more (session 10)
    source = _table({"hold": 0.5}, objects=30, trials=2, seed=5, prefix="s")
    for n, groups in ((10, 10), (12, 10)):
        own = _table({"hold": 0.5}, objects=n, trials=1, seed=3, prefix="t")
        choice = choose_source_mass(own, source, BEHAVIORS, seed=0)
        assert f"over {groups} groups of the target's {n} objects" in choice.reason, choice


def test_the_check_curve_is_the_sum_of_its_held_out_groups() -> None:
    source = _table({"hold": 0.5}, objects=30, trials=2, seed=5, prefix="s")
    own = _table({"hold": 0.6}, objects=10, trials=2, seed=3, prefix="t")
    parts = heldout_groups(own, source, 1.0, BEHAVIORS, seed=0)
    # one target object out at a time, every episode scored once
    assert sorted(o for g in parts for o in g.objects) == sorted(set(own.objects.tolist()))
    assert all(len(g.objects) == 1 for g in parts)
    assert sum(g.episodes for g in parts) == int(np.sum(own.y >= 0))
    ll, acc = heldout_curve(own, source, 1.0, BEHAVIORS, seed=0)
    n = sum(g.episodes for g in parts)
    assert ll == pytest.approx([float(v) / n for v in np.sum([g.ll for g in parts], axis=0)])
    assert acc == pytest.approx([100.0 * float(v) / n
                                 for v in np.sum([g.right for g in parts], axis=0)], abs=0.01)
    assert all(0 <= r <= g.episodes for g in parts for r in g.right)


def test_a_source_that_trusts_another_behavior_is_overruled() -> None:
    own = _table({"hold": 0.75}, objects=10, trials=5, seed=2, prefix="t")
    wrong = _table({"shake": 0.9}, objects=60, trials=5, seed=3, prefix="s")
    choice = choose_source_mass(own, wrong, BEHAVIORS)
    assert choice.used == "target", choice
    assert choice.scores["0"] is not None and choice.scores["inf"] is not None
    assert choice.scores["0"] > choice.scores["inf"]
    # the borrowed-only plan would start with shake and be near chance after one behavior
    _, acc_src = heldout_curve(own, wrong, math.inf, BEHAVIORS)
    _, acc_own = heldout_curve(own, wrong, 0.0, BEHAVIORS)
    assert acc_own[0] > acc_src[0] + 20


def test_a_source_that_agrees_is_borrowed_and_recorded() -> None:
    # the target's own evidence is thin (6 episodes): by chance some of its six noise
    # contexts look informative; the source's 300 episodes say only hold is
    own = _table({"hold": 0.5}, objects=6, trials=1, seed=11, prefix="t", behaviors=SEVEN)
    good = _table({"hold": 0.5}, objects=60, trials=5, seed=21, prefix="s", behaviors=SEVEN)
    fitted = fit_belief({"weight": own}, {"weight": CLASSES},
                        durations_s=behavior_durations(SEVEN), durations_from="test",
                        source_tables={"weight": good}, behaviors=SEVEN)
    entry = fitted.info["statistics_by_task"]["weight"]
    assert entry["used"] in ("blend", "source"), entry
    assert fitted.fusion.statistics == entry["used"]
    assert "held-out" in entry["why"] and set(entry["heldout_score"]) == {
        "0", "0.25", "1", "4", "inf"}
    assert fitted.plan.order[0] == "hold"
    assert entry["heldout_score"]["0"] < min(v for k, v in entry["heldout_score"].items()
                                             if k != "0")
    manifest = fitted.to_manifest()
    assert manifest["statistics_by_task"]["weight"]["used"] == entry["used"]


def test_forced_source_and_no_source() -> None:
    own = _table({"hold": 0.75}, objects=6, trials=3, seed=6, prefix="t")
    src = _table({"shake": 0.9}, objects=30, trials=3, seed=7, prefix="s")
    forced = fit_belief({"weight": own}, {"weight": CLASSES},
                        durations_s=behavior_durations(BEHAVIORS), durations_from="test",
                        source_tables={"weight": src}, behaviors=BEHAVIORS,
                        source_masses=(math.inf,))
    assert forced.fusion.statistics == "source"
    assert forced.plan.order[0] == "shake"
    assert forced.info["temperatures_from"]["weight"] == "target"
    alone = fit_belief({"weight": own}, {"weight": CLASSES},
                       durations_s=behavior_durations(BEHAVIORS), durations_from="test",
                       behaviors=BEHAVIORS)
    assert alone.fusion.statistics == "target" and alone.info["statistics_by_task"] == {}
    assert alone.plan.order[0] == "hold"


def test_thresholds_by_k_stop_confident_objects_after_one_behavior() -> None:
    from ikt_ros.belief import (
        ExplorationPlan,
        FusionModel,
        ObjectBelief,
        TaskFusion,
        TrialEvidence,
    )
    from ikt_ros.belief.learn import learn_thresholds_by_k
    from ikt_ros.belief.order import prefix_posteriors

    # hold is sure and right for most objects; grasp settles the rest
    table = _table({"hold": 0.9, "grasp": 0.6}, objects=80, trials=2, seed=8, prefix="o")
    fitted = fit_belief({"weight": table}, {"weight": CLASSES},
                        durations_s=behavior_durations(BEHAVIORS), durations_from="test",
                        behaviors=BEHAVIORS)
    fusion, plan = fitted.fusion.tasks["weight"], fitted.plan
    taus = learn_thresholds_by_k(table, fusion, plan.order, margin=0.5)
    assert len(taus) == len(plan.order) - 1 and all(0.8 <= t <= 1 for t in taus)
    assert plan.thresholds_by_k["weight"] == taus
    post = prefix_posteriors(table, fusion, plan.order)
    right = post.argmax(axis=2) == table.y[None]
    stop_k = np.array([next((k for k in range(len(taus)) if post[k, e].max() >= taus[k]),
                            len(taus)) for e in range(len(table))])
    assert np.mean(stop_k == 0) > 0.3  # confident objects stop after one behavior
    once = prefix_posteriors(table, fusion, list(dict.fromkeys(plan.order)))[-1]
    mark = 100 * (once.argmax(axis=1) == table.y).mean()  # every behavior once
    assert 100 * right[stop_k, np.arange(len(table))].mean() >= mark - 0.5
    # the live plan uses the threshold of the number of behaviors done, and round-trips
    again = ExplorationPlan.from_dict(plan.to_dict())
    assert again.thresholds_by_k == {"weight": taus}
    assert again.threshold_of("weight", 1) == taus[0]
    assert again.threshold_of("weight", len(plan.order)) == plan.thresholds["weight"]
    belief = ObjectBelief("o", FusionModel(tasks={"weight": TaskFusion(
        CLASSES, {"hold-effort": 1.0})}))
    belief.update(TrialEvidence("hold", 0, {"weight": {"hold-effort": np.array(
        [0.97, 0.01, 0.01, 0.01])}}))
    assert ExplorationPlan(order=BEHAVIORS, thresholds_by_k={"weight": (0.9,)}).next_step(
        belief).done
    assert not ExplorationPlan(order=BEHAVIORS, thresholds_by_k={"weight": (1.0,)}).next_step(
        belief).done


def test_a_repeat_uses_the_objects_next_trial_and_can_be_learned() -> None:
    from ikt_ros.belief import TaskFusion
    from ikt_ros.belief.order import learn_order, prefix_posteriors, repeat_rows

    table = _table({"hold": 0.5}, objects=30, trials=3, seed=9, prefix="o")
    rows = repeat_rows(table, 1)
    assert np.array_equal(table.objects[rows], table.objects)  # same object ...
    assert np.all(table.trials[rows] != table.trials)  # ... another trial
    assert np.array_equal(repeat_rows(table, 3), np.arange(len(table)))  # cyclic
    fusion = TaskFusion(CLASSES, {"hold-effort": 1.0, "grasp-effort": 0.0,
                                  "shake-effort": 0.0})
    post = prefix_posteriors(table, fusion, ["hold", "hold"])
    expected = np.exp(0.5 * (table.log_p["hold-effort"] + table.log_p["hold-effort"][rows]))
    assert np.allclose(post[1], expected / expected.sum(axis=1, keepdims=True))
    # noise behaviors add nothing; a second hold trial does: the learned order repeats hold
    order = learn_order({"w": table}, {"w": TaskFusion(CLASSES, {"hold-effort": 1.0,
                                                                 "grasp-effort": 0.3,
                                                                 "shake-effort": 0.3})},
                        BEHAVIORS, max_trials=2)
    assert order[:2] == ("hold", "hold") and set(order) == set(BEHAVIORS)
    once = learn_order({"w": table}, {"w": fusion}, BEHAVIORS)  # max_trials=1: no repeat
    assert sorted(once) == sorted(BEHAVIORS) and once[0] == "hold"


def test_repeats_sharpen_the_belief_by_a_fitted_gain() -> None:
    from ikt_ros.belief import FusionModel, ObjectBelief, TaskFusion, TrialEvidence
    from ikt_ros.belief.fit import fit_repeat_gain

    f = TaskFusion(CLASSES, {"hold-effort": 1.0}, temperatures=(2.0, 1.0), repeat_gain=1.0)
    assert f.temperature_after(1) == 2.0 and f.temperature_after(1, 1) == 1.0
    assert f.temperature_after(2, 1) == pytest.approx(1.0 / 1.5)
    with pytest.raises(ModelError, match="repeat_gain"):
        TaskFusion(CLASSES, {}, repeat_gain=-1.0)
    model = FusionModel(tasks={"weight": f})
    assert FusionModel.from_dict(model.to_dict()).tasks["weight"].repeat_gain == 1.0
    p = np.array([0.7, 0.1, 0.1, 0.1])
    once, twice = ObjectBelief("a", model), ObjectBelief("b", model)
    for belief, n in ((once, 1), (twice, 2)):
        for t in range(n):
            belief.update(TrialEvidence("hold", t, {"weight": {"hold-effort": p}}, trial=t))
    assert twice.posterior("weight").probability > once.posterior("weight").probability
    # each trial alone is often wrong, two averaged less often: the fit sharpens repeats
    table = _table({"hold": 0.6}, objects=80, trials=2, seed=12, prefix="o")
    fitted = fit_belief({"weight": table}, {"weight": CLASSES},
                        durations_s=behavior_durations(BEHAVIORS), durations_from="test",
                        behaviors=BEHAVIORS)
    assert fitted.fusion.tasks["weight"].repeat_gain > 0
    single = _table({"hold": 0.6}, objects=80, trials=1, seed=12, prefix="o")
    assert fit_repeat_gain(single, fitted.fusion.tasks["weight"]) == 0.0  # nothing to repeat


def test_overconfident_evidence_gets_a_temperature_above_one_and_stops_later() -> None:
    """Pooled probabilities sharper than they are right (a product of experts) get a fitted
    temperature above 1 on the training episodes; the tempered belief is calibrated, and the
    plan, reading the same threshold, stops later than on the raw belief."""
    from ikt_ros.belief import (
        ExplorationPlan,
        FusionModel,
        ObjectBelief,
        TaskFusion,
        TrialEvidence,
    )
    from ikt_ros.belief.fit import fit_temperatures
    from ikt_ros.belief.fusion import EPS
    from ikt_ros.belief.order import prefix_posteriors
    from ikt_ros.evaluation.anytime import expected_calibration_error

    honest = _table({"hold": 0.55, "grasp": 0.55, "shake": 0.55}, objects=80, trials=2,
                    seed=11, prefix="o")
    sharp = {}
    for key, lp in honest.log_p.items():
        p = (np.exp(lp) - EPS) ** 4  # as sure as four agreeing experts, right as often as one
        sharp[key] = np.log(EPS + p / p.sum(axis=1, keepdims=True))
    table = EpisodeTable(honest.classes, honest.y, honest.objects, honest.trials, sharp)
    weights = dict.fromkeys(table.log_p, 1.0)
    temperatures = fit_temperatures(table, weights)
    assert len(temperatures) == 3 and all(t > 1.3 for t in temperatures)
    raw = TaskFusion(CLASSES, weights)
    tempered = TaskFusion(CLASSES, weights, temperatures=temperatures)
    order = ("hold", "grasp", "shake")

    def calibration(fusion: TaskFusion) -> float:
        post = prefix_posteriors(table, fusion, order)
        right = (post.argmax(axis=2) == table.y[None]).astype(float)
        return expected_calibration_error(post.max(axis=2).ravel(), right.ravel())[0]

    assert calibration(tempered) < 0.05 < calibration(raw)
    plan = ExplorationPlan(order=order, threshold=0.9)

    def trials_done(fusion: TaskFusion) -> float:
        done = []
        for e in range(len(table)):
            belief = ObjectBelief(str(e), FusionModel(tasks={"w": fusion}))
            while not (step := plan.next_step(belief)).done:
                b = str(step.behavior)
                p = np.exp(table.log_p[f"{b}-effort"][e]) - EPS
                belief.update(TrialEvidence(b, len(belief.behaviors), {"w": {f"{b}-effort": p}}))
            done.append(len(belief.behaviors))
        return float(np.mean(done))

    assert trials_done(tempered) > trials_done(raw) + 0.3


def test_an_unsure_property_may_settle_below_the_usual_floor() -> None:
    """A property whose every-behavior belief is right about half the time (out of fold) gets
    per-k thresholds down to that accuracy, so the robot can stop before the end; one learned
    well keeps the usual floor (0.8)."""
    from ikt_ros.belief.learn import SETTLED_MIN, learn_thresholds_by_k, settled_floor

    assert settled_floor(0.93) == SETTLED_MIN == 0.8
    assert settled_floor(0.5) == 0.5 and settled_floor(0.05) == 0.3
    rng = np.random.default_rng(12)
    y = np.repeat(rng.integers(0, len(CLASSES), 80), 2)
    proba = {}
    for b in BEHAVIORS:  # each context names the truth 45 % of the time, a wrong class else
        said = np.where(rng.random(len(y)) < 0.45, y, (y + rng.integers(1, 4, len(y))) % 4)
        p = np.full((len(y), len(CLASSES)), 0.6 / 3)
        p[np.arange(len(y)), said] = 0.4
        proba[f"{b}-effort"] = p
    weak = table_from_rows(CLASSES, [CLASSES[i] for i in y], [f"o{i // 2}" for i in range(160)],
                           np.tile(np.arange(2), 80), proba)
    fitted = fit_belief({"weight": weak}, {"weight": CLASSES},
                        durations_s=behavior_durations(BEHAVIORS), durations_from="test",
                        behaviors=BEHAVIORS)
    taus = fitted.plan.thresholds_by_k["weight"]
    assert min(taus) < SETTLED_MIN
    strong = _table({"hold": 0.9, "grasp": 0.6}, objects=80, trials=2, seed=8, prefix="o")
    sure = fit_belief({"weight": strong}, {"weight": CLASSES},
                      durations_s=behavior_durations(BEHAVIORS), durations_from="test",
                      behaviors=BEHAVIORS)
    assert min(learn_thresholds_by_k(strong, sure.fusion.tasks["weight"], sure.plan.order)) \
        >= SETTLED_MIN


def _two_tasks(seed: int) -> tuple[EpisodeTable, EpisodeTable]:
    """The same 80 objects x 2 trials for two properties: hold is sure of the first, shake of
    the second, grasp a weaker second opinion on both."""
    first = _table({"hold": 0.9, "grasp": 0.6}, objects=80, trials=2, seed=seed, prefix="o")
    second = _table({"shake": 0.9, "grasp": 0.6}, objects=80, trials=2, seed=seed, prefix="o")
    return first, second


def test_joint_thresholds_stop_no_later_and_keep_every_property_within_the_margin() -> None:
    """Under the plan's stop (every property settled) thresholds learned together stop no
    later than those learned one property at a time, on the same out-of-fold episodes, and
    neither property loses more than the margin against every behavior once; no threshold is
    below the floor, and nothing stops before one behavior."""
    from ikt_ros.belief.learn import (
        SETTLED_MIN,
        learn_thresholds_by_k,
        learn_thresholds_joint,
    )
    from ikt_ros.belief.order import prefix_posteriors

    a, b = _two_tasks(13)
    tables = {"weight": a, "content": b}
    fitted = fit_belief(tables, {"weight": CLASSES, "content": CLASSES},
                        durations_s=behavior_durations(BEHAVIORS), durations_from="test",
                        behaviors=BEHAVIORS, stop="separate")
    fusions, order = fitted.fusion.tasks, fitted.plan.order
    joint = learn_thresholds_joint(tables, fusions, order, margin=0.5)
    separate = {t: learn_thresholds_by_k(tables[t], fusions[t], order, margin=0.5)
                for t in tables}
    assert set(joint) == set(tables)
    assert all(len(v) == len(order) - 1 and min(v) >= SETTLED_MIN for v in joint.values())
    post = {t: prefix_posteriors(tables[t], fusions[t], order) for t in tables}

    def stops(taus: dict[str, tuple[float, ...]]) -> np.ndarray:
        n = len(a)
        settled = np.ones((len(order), n), dtype=bool)
        for t in tables:
            settled[:-1] &= post[t][:-1].max(axis=2) >= np.asarray(taus[t])[:, None]
        return np.argmax(settled, axis=0)

    k_joint, k_sep = stops(joint), stops(separate)
    assert k_joint.mean() <= k_sep.mean() and k_joint.min() >= 0
    assert np.mean(k_joint == 0) > 0  # some objects are sure of both after one behavior
    for t, tab in tables.items():
        once = prefix_posteriors(tab, fusions[t], list(dict.fromkeys(order)))[-1]
        mark = 100 * (once.argmax(axis=1) == tab.y).mean()
        at_stop = post[t].argmax(axis=2)[k_joint, np.arange(len(tab))] == tab.y
        assert 100 * at_stop.mean() >= mark - 0.5
    chosen = fit_belief(tables, {"weight": CLASSES, "content": CLASSES},
                        durations_s=behavior_durations(BEHAVIORS), durations_from="test",
                        behaviors=BEHAVIORS, stop="joint")
    assert chosen.plan.thresholds_by_k == {t: tuple(v) for t, v in joint.items()}
    assert chosen.info["stop"] == "joint"
    with pytest.raises(ModelError, match="stop rule"):
        fit_belief(tables, {"weight": CLASSES, "content": CLASSES},
                   durations_s=behavior_durations(BEHAVIORS), durations_from="test",
                   behaviors=BEHAVIORS, stop="sometimes")


def test_the_temperature_prior_pulls_few_episodes_towards_one_and_is_recorded() -> None:
    """Few, over-sharp out-of-fold episodes: without the prior (``temperature_prior=0``, the
    demo's choice) the fitted temperatures move further from 1 than with the default prior,
    and the belief's manifest says which prior it was fitted with."""
    from ikt_ros.belief.fit import TEMPERATURE_PRIOR
    from ikt_ros.belief.fusion import EPS

    honest = _table({"hold": 0.55, "grasp": 0.55, "shake": 0.55}, objects=8, trials=2,
                    seed=5, prefix="o")
    sharp = {}
    for key, lp in honest.log_p.items():
        p = (np.exp(lp) - EPS) ** 4
        sharp[key] = np.log(EPS + p / p.sum(axis=1, keepdims=True))
    table = EpisodeTable(honest.classes, honest.y, honest.objects, honest.trials, sharp)

    def fitted(**kw: float) -> tuple[float, dict[str, object]]:
        f = fit_belief({"w": table}, {"w": CLASSES}, durations_s=behavior_durations(BEHAVIORS),
                       durations_from="test", behaviors=BEHAVIORS, **kw)
        temps = f.fusion.tasks["w"].temperatures
        return float(np.max(np.abs(np.log(temps)))), f.to_manifest()

    spread_free, manifest_free = fitted(temperature_prior=0.0)
    spread_default, manifest_default = fitted()
    assert spread_free > spread_default > 0.0
    assert manifest_free["temperature_prior"] == 0.0
    assert manifest_default["temperature_prior"] == TEMPERATURE_PRIOR
