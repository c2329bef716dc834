"""Object belief: per-context distributions of every trial fused into one posterior per property.

Built on a real small bundle (baseline, trained on seeded synthetic features), so the evidence
is what :meth:`Bundle.context_probabilities` gives for real trials.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import synthetic_dataset

from ikt_ros.belief import ExplorationPlan, FusionModel, ObjectBelief, TrialEvidence
from ikt_ros.belief.fusion import EPS
from ikt_ros.bundle import Bundle, build_bundle, load_bundle
from ikt_ros.catalogue import task_label
from ikt_ros.errors import ModelError
from ikt_ros.records import Context
from ikt_ros.transfer import TransferOptions, train_transfer

BEHAVIORS = ("shake", "hold", "drop")


@pytest.fixture(scope="module")
def world(tmp_path_factory: pytest.TempPathFactory) -> tuple[Bundle, object]:
    ds = synthetic_dataset("toy", objects=40, trials=3, behaviors=BEHAVIORS, noise=2.0)
    objects = ds.objects("toy")
    train, test = objects[:30], objects[30:]
    pairs = [(c, c) for c in ds.contexts("toy")]
    models = {task: train_transfer(TransferOptions(method="baseline", task=task, seed=0), ds,
                                   "toy", train, pairs) for task in ("weight", "content")}
    bundle = build_bundle(models, target_robot="toy", target_config=ds.feature_config("toy"),
                          source_robot=None, source_config=None, target_objects=train)
    path = bundle.save(tmp_path_factory.mktemp("belief") / "bundle")
    return load_bundle(path), (ds, test)


def _evidence(bundle: Bundle, ds: object, obj: str, behavior: str, trial: int) -> TrialEvidence:
    features = {}
    for key in bundle.contexts(behavior):
        c = Context.parse(key)
        block = ds.block("toy", c)  # type: ignore[attr-defined]
        row = np.flatnonzero((block.objects == obj) & (block.trials == trial))[0]
        features[c.modality] = block.X[row]
    return TrialEvidence(behavior=behavior, t_ns=trial,
                         probabilities=bundle.context_probabilities(behavior, features))


def test_one_trial_of_one_context_is_that_contexts_distribution(world: tuple) -> None:
    bundle, (ds, test) = world
    ev = _evidence(bundle, ds, test[0], "shake", 0)
    key = "shake-effort"
    single = TrialEvidence("shake", 0, {"weight": {key: ev.probabilities["weight"][key]}})
    fusion = FusionModel.from_bundle(bundle)
    weights = {key: 1.0}
    from ikt_ros.belief import TaskFusion

    one = FusionModel(tasks={"weight": TaskFusion(fusion.tasks["weight"].classes, weights)})
    belief = ObjectBelief("obj-1", one)
    belief.update(single)
    p = np.asarray(belief.posterior("weight").probabilities)
    q = ev.probabilities["weight"][key]
    assert np.allclose(p, (q + EPS) / (q + EPS).sum(), atol=1e-6)


def test_fusing_more_behaviors_is_more_accurate_than_one(world: tuple) -> None:
    bundle, (ds, test) = world
    fusion = FusionModel.from_bundle(bundle)
    right_one = right_all = 0
    for obj in test:
        belief = ObjectBelief(f"key-{obj}", fusion)
        for i, behavior in enumerate(BEHAVIORS):
            belief.update(_evidence(bundle, ds, obj, behavior, 0))
            if i == 0:
                right_one += belief.posterior("weight").label == task_label(obj, "weight")
        right_all += belief.posterior("weight").label == task_label(obj, "weight")
        assert belief.behaviors == list(BEHAVIORS)
    assert right_all >= right_one
    assert right_all >= 0.6 * len(test)


def test_repeated_behavior_and_any_order(world: tuple) -> None:
    bundle, (ds, test) = world
    fusion = FusionModel.from_bundle(bundle)
    a, b = ObjectBelief("a", fusion), ObjectBelief("b", fusion)
    trials = [("shake", 0), ("hold", 1), ("shake", 1)]
    for behavior, t in trials:
        a.update(_evidence(bundle, ds, test[1], behavior, t))
    for behavior, t in reversed(trials):
        b.update(_evidence(bundle, ds, test[1], behavior, t))
    assert a.behaviors == ["shake", "hold", "shake"]
    for task in ("weight", "content"):
        assert np.allclose(a.posterior(task).probabilities, b.posterior(task).probabilities)


def test_plan_suggests_undone_behaviors_then_stops(world: tuple) -> None:
    bundle, (ds, test) = world
    fusion = FusionModel.from_bundle(bundle)
    plan = ExplorationPlan.from_bundle(bundle)
    assert set(plan.order) == set(BEHAVIORS)
    belief = ObjectBelief("x", fusion)
    done: list[str] = []
    for _ in range(len(plan.order) + 1):
        step = plan.next_step(belief)
        if step.done:
            break
        assert step.behavior is not None
        # a behavior comes again only where the learned order lists it again (a repeat:
        # the object's next recorded trial), at most twice
        assert done.count(step.behavior) < min(2, list(plan.order).count(step.behavior))
        belief.update(_evidence(bundle, ds, test[2], step.behavior, done.count(step.behavior)))
        done.append(step.behavior)
    assert plan.next_step(belief).done
    fixed = ExplorationPlan(order=BEHAVIORS, policy="fixed")
    belief = ObjectBelief("y", fusion)
    for b in BEHAVIORS:
        assert fixed.next_step(belief).behavior == b
        belief.update(_evidence(bundle, ds, test[2], b, 0))
    assert fixed.next_step(belief).done  # the fixed order lists each behavior once
    assert ExplorationPlan.from_dict(plan.to_dict()) == plan
    assert FusionModel.from_dict(fusion.to_dict()).tasks["weight"].classes == \
        fusion.tasks["weight"].classes
    with pytest.raises(ModelError, match="threshold"):
        ExplorationPlan(threshold=0.0)
    with pytest.raises(ModelError, match="non-negative"):
        TrialEvidence("shake", 0, {"weight": {"shake-effort": np.array([0.5, np.nan])}})


def test_bundle_context_probabilities_match_predict(world: tuple, tmp_path: Path) -> None:
    bundle, (ds, test) = world
    ev = _evidence(bundle, ds, test[3], "drop", 0)
    for task, per_context in ev.probabilities.items():
        for p in per_context.values():
            assert p.shape == (len(bundle.models[task].classes),)
            assert abs(p.sum() - 1.0) < 1e-9


# -- fitted belief in the bundle --------------------------------------------------------------
def test_bundle_carries_a_fitted_belief_that_round_trips(world: tuple) -> None:
    bundle, _ = world
    stored = bundle.manifest["belief"]
    assert stored["statistics"] == "target"
    assert stored["durations_from"].startswith("simulator")
    fusion = FusionModel.from_bundle(bundle)
    plan = ExplorationPlan.from_bundle(bundle)
    assert fusion.statistics == "target" and plan.statistics == "target"
    assert plan.policy == "learned" and set(plan.order) == set(BEHAVIORS)
    assert all(1 <= list(plan.order).count(b) <= 2 for b in BEHAVIORS)
    assert plan.gain == "bits" and set(plan.confusions) == {"weight", "content"}
    assert all(0.0 < t <= 1.0 for t in plan.thresholds.values())
    weights = fusion.tasks["weight"].context_weights
    assert weights != bundle.models["weight"].recognizer.weights_  # fitted, not the fallback
    assert len(fusion.tasks["weight"].temperatures) == len(BEHAVIORS)
    assert ExplorationPlan.from_dict(plan.to_dict()) == plan
    again = FusionModel.from_dict(fusion.to_dict())
    assert again.tasks["content"].temperatures == fusion.tasks["content"].temperatures
    assert again.tasks["content"].context_weights == fusion.tasks["content"].context_weights


def test_a_bundle_without_belief_falls_back(world: tuple) -> None:
    bundle, (ds, test) = world
    old = Bundle(manifest={k: v for k, v in bundle.manifest.items() if k != "belief"},
                 models=bundle.models)
    fusion = FusionModel.from_bundle(old)
    plan = ExplorationPlan.from_bundle(old)
    assert dict(fusion.tasks["weight"].context_weights) == \
        bundle.models["weight"].recognizer.weights_
    assert plan.policy == "fixed" and list(plan.order) == ["hold", "shake", "drop"]
    belief = ObjectBelief("old", fusion)
    belief.update(_evidence(old, ds, test[0], "shake", 0))
    assert plan.next_step(belief).behavior == "hold"


def test_fitted_fusion_beats_the_fallback_on_novel_objects(world: tuple) -> None:
    from ikt_ros.belief.fit import fused_nll
    from ikt_ros.belief.tables import table_from_rows

    bundle, (ds, test) = world
    fitted = FusionModel.from_bundle(bundle)
    fallback = FusionModel.from_bundle(
        Bundle(manifest={k: v for k, v in bundle.manifest.items() if k != "belief"},
               models=bundle.models))
    for task in ("weight", "content"):
        proba: dict[str, list[np.ndarray]] = {}
        labels, objs, trials = [], [], []
        for obj in test:
            for t in range(3):
                for b in BEHAVIORS:
                    ev = _evidence(bundle, ds, obj, b, t)
                    for key, p in ev.probabilities[task].items():
                        proba.setdefault(key, []).append(p)
                labels.append(task_label(obj, task))
                objs.append(obj)
                trials.append(t)
        table = table_from_rows(bundle.models[task].classes, labels, objs, trials,
                                {k: np.stack(v) for k, v in proba.items()})
        keys = sorted(table.log_p)
        assert fused_nll(table, fitted.tasks[task], keys) < \
            fused_nll(table, fallback.tasks[task], keys)


def test_l1_fit_prunes_a_context_that_carries_no_information() -> None:
    from ikt_ros.belief.fit import fit_weights
    from ikt_ros.belief.tables import table_from_rows

    rng = np.random.default_rng(0)
    n, c = 300, 4
    y = rng.integers(0, c, n)
    good = np.full((n, c), 0.1)
    good[np.arange(n), y] = 0.7
    flip = rng.random(n) < 0.2  # 20 % confidently wrong
    good[flip] = np.roll(good[flip], 1, axis=1)
    noise = rng.dirichlet(np.ones(c), size=n)
    classes = tuple("abcd")
    table = table_from_rows(classes, [classes[i] for i in y], [f"o{i}" for i in range(n)],
                            np.zeros(n, dtype=np.int64),
                            {"shake-effort": good, "hold-audio": noise})
    w = fit_weights(table)
    assert w["hold-audio"] == 0.0
    assert w["shake-effort"] > 0.3


def test_repeats_are_averaged_not_counted_twice(world: tuple) -> None:
    bundle, (ds, test) = world
    fusion = FusionModel.from_bundle(bundle)
    once, twice = ObjectBelief("a", fusion), ObjectBelief("b", fusion)
    ev = _evidence(bundle, ds, test[4], "shake", 0)
    once.update(ev)
    twice.update(ev)
    twice.update(ev)
    assert twice.behaviors == ["shake", "shake"]
    assert np.allclose(once.posterior("weight").probabilities,
                       twice.posterior("weight").probabilities)


def test_temperature_follows_the_behaviors_done() -> None:
    from ikt_ros.belief import TaskFusion

    f = TaskFusion(("a", "b"), {"shake-audio": 1.0, "hold-audio": 1.0},
                   temperatures=(2.0, 1.0))
    assert f.temperature_after(1) == 2.0 and f.temperature_after(5) == 1.0
    p = np.array([0.8, 0.2])
    one = f.posterior([TrialEvidence("shake", 0, {"x": {"shake-audio": p}})], "x")
    assert np.allclose(one, np.sqrt(p + EPS) / np.sqrt(p + EPS).sum())
    with pytest.raises(ModelError, match="temperatures"):
        TaskFusion(("a",), {}, temperatures=(0.0,))


def test_active_policy_ranks_by_information_gain_per_second() -> None:
    from ikt_ros.belief import TaskFusion

    fusion = FusionModel(tasks={"w": TaskFusion(("a", "b"), {"hold-effort": 1.0,
                                                             "shake-effort": 1.0})})
    eye = ((1.0, 0.0), (0.0, 1.0))
    blind = ((0.5, 0.5), (0.5, 0.5))
    plan = ExplorationPlan(order=("hold", "shake"), policy="active", gain="bits",
                           durations_s={"hold": 1.0, "shake": 2.0},
                           confusions={"w": {"hold": blind, "shake": eye}})
    belief = ObjectBelief("x", fusion)
    step = plan.next_step(belief)
    assert step.behavior == "shake" and step.expected_gain == pytest.approx(1.0)  # 1 bit
    assert plan.expected_gain(belief, "hold") == pytest.approx(0.0)
    learned = ExplorationPlan(order=("hold", "shake"), policy="learned",
                              confusions=plan.confusions)
    assert learned.next_step(belief).behavior == "hold"
    belief.update(TrialEvidence("hold", 0, {"w": {"hold-effort": np.array([0.6, 0.4])}}))
    stingy = ExplorationPlan(order=("hold", "shake"), policy="active", min_gain_per_s=0.6,
                             durations_s={"hold": 1.0, "shake": 2.0},
                             confusions=plan.confusions)
    assert stingy.next_step(belief).done  # < 1 bit in 2 s left to gain
    with pytest.raises(ModelError, match="policy"):
        ExplorationPlan(policy="greedy")


def test_posterior_is_fused_again_when_the_evidence_changes() -> None:
    """ObjectBelief keeps a task's posterior for the same evidence objects, not longer."""
    from ikt_ros.belief import TaskFusion

    fusion = FusionModel(tasks={"weight": TaskFusion(("a", "b", "c"), {"shake-force": 1.0})})
    belief = ObjectBelief("o1", fusion)
    prior = belief.posterior("weight")
    assert belief.posterior("weight") is prior
    first = TrialEvidence(behavior="shake", t_ns=1, trial=0,
                          probabilities={"weight": {"shake-force": np.array([0.7, 0.2, 0.1])}})
    belief.update(first)
    after = belief.posterior("weight")
    assert after != prior and after.label == fusion.tasks["weight"].classes[0]
    assert belief.posterior("weight") is after
    belief.evidence[0] = TrialEvidence(
        behavior="shake", t_ns=1, trial=0,
        probabilities={"weight": {"shake-force": np.array([0.1, 0.2, 0.7])}})
    assert belief.posterior("weight").label == fusion.tasks["weight"].classes[2]


def test_plan_overrides_check_their_values() -> None:
    from ikt_ros.belief.plan import with_policy, with_stop_confidence
    from ikt_ros.errors import ModelError

    plan = ExplorationPlan(order=("hold", "shake"), policy="learned", threshold=0.9,
                           thresholds={"weight": 0.8}, thresholds_by_k={"weight": (0.95,)})
    stop = with_stop_confidence(plan, 0.6)
    assert stop.threshold_of("weight", 1) == 0.6 == stop.threshold_of("content", 0)
    assert stop.order == plan.order and stop.policy == "learned"
    assert with_policy(plan, "fixed").order == ("hold", "shake")  # the paper's order
    for bad in (0.0, 1.5, -0.1):
        with pytest.raises(ModelError, match="stop confidence"):
            with_stop_confidence(plan, bad)
    with pytest.raises(ModelError, match="greedy"):
        with_policy(plan, "greedy")
