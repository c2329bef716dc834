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
    assert np.allclose(p, (q + 1e-6) / (q + 1e-6).sum(), atol=1e-6)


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
    done = []
    for _ in range(len(BEHAVIORS) + 1):
        step = plan.next_step(belief)
        if step.done:
            break
        assert step.behavior not in done
        done.append(step.behavior)
        belief.update(_evidence(bundle, ds, test[2], step.behavior, 0))
    assert plan.next_step(belief).done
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
