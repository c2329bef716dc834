"""The anytime protocol (object-level belief after 1..B behaviors) on seeded synthetic robots.

Real small models: baseline recognisers trained per fold; the belief is fitted on their
out-of-fold evidence and walked with the same ObjectBelief / ExplorationPlan the live node uses.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import synthetic_dataset

from ikt_ros.belief.durations import behavior_durations
from ikt_ros.belief.learn import fit_belief, prefix_posteriors
from ikt_ros.belief.plan import with_policy
from ikt_ros.belief.tables import table_from_oof
from ikt_ros.bundle import load_bundle
from ikt_ros.cli import main
from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import EXIT_CODES
from ikt_ros.evaluation.anytime import (
    ORDERS,
    _options,
    expected_calibration_error,
    held_out_table,
    run_anytime_protocol,
    walk,
)
from ikt_ros.evaluation.anytime_plots import print_anytime
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.setup import EvalSetup, resolve_pairs
from ikt_ros.transfer import train_transfer

BEHAVIORS = ("hold", "shake", "drop")


@pytest.fixture(scope="module")
def robots() -> tuple[FeatureDataset, FeatureDataset]:
    target = synthetic_dataset("tgt", trials=2, behaviors=BEHAVIORS, noise=2.5, seed=3,
                               mixing_seed=3)
    source = synthetic_dataset("src", trials=2, behaviors=BEHAVIORS, noise=1.5, seed=4,
                               mixing_seed=4)
    return target, source


def _setup(robots: tuple[FeatureDataset, FeatureDataset], task: str) -> EvalSetup:
    target, source = robots
    pairs = resolve_pairs(target, "tgt", source, "src", None, None)
    return EvalSetup(target=target, target_robot="tgt", task=task, pairs=pairs,
                     source=source, source_robot="src")


def test_report_has_the_issue_keys_and_consistent_numbers(
        robots: tuple, capsys: pytest.CaptureFixture[str]) -> None:
    setup = _setup(robots, "weight")
    folds = make_folds(setup.target.objects("tgt"), "weight", n_folds=2, seed=0)
    report = run_anytime_protocol(setup, ["baseline"], folds, [10, 40], progress=False)
    assert report["protocol"] == "anytime" and report["task"] == "weight"
    assert report["counts"] == [10, 40]
    total_s = sum(behavior_durations(BEHAVIORS).values())
    for count in ("10", "40"):
        entry = report["methods"]["baseline"][count]
        assert set(entry["orders"]) == set(ORDERS)
        assert 0.0 <= entry["ece"] <= 1.0
        for block in (entry, entry["borrowed"], entry["borrowed_only"]):
            for order in ORDERS:
                res = block["orders"][order]
                acc = res["accuracy_by_k"]
                # k counts trials: every behavior once, plus the repeats the learned order
                # asks for (at most one per behavior)
                assert len(BEHAVIORS) <= len(acc) <= 2 * len(BEHAVIORS)
                if order != "learned":
                    # every behavior once: the same fused posterior as the mark
                    assert len(acc) == len(BEHAVIORS)
                    assert acc[-1] == pytest.approx(block["all_behaviors_accuracy"])
                else:
                    assert acc[-1] == pytest.approx(block["learned_end_accuracy"])
                stop = res["stopping"]
                assert set(stop) == {"mean_behaviors", "mean_seconds", "accuracy"}
                assert 1.0 <= stop["mean_behaviors"] <= len(acc)
                assert 0.0 < stop["mean_seconds"] <= 2 * total_s + 1e-9
                assert 0.0 <= stop["accuracy"] <= 100.0
        assert entry["borrowed"]["statistics"] == "source"
        # which statistics each fold used (own, blend or the source's), and why
        choices = entry["borrowed"]["choices"]
        assert len(choices) == 2
        assert all(c["used"] in ("target", "blend", "source") and "held-out" in c["why"]
                   for c in choices)
        forced = entry["borrowed_only"]["orders"]["learned"]["accuracy_by_k"]
        assert entry["borrowed_only"]["gain_by_k"]["learned"] == pytest.approx(
            [b - a for a, b in zip(entry["orders"]["learned"]["accuracy_by_k"], forced,
                                   strict=False)], abs=1e-3)
        gain = entry["borrowed"]["gain_by_k"]["learned"]
        assert gain == pytest.approx([b - a for a, b in zip(
            entry["orders"]["learned"]["accuracy_by_k"],
            entry["borrowed"]["orders"]["learned"]["accuracy_by_k"], strict=False)], abs=1e-3)
        for order in entry["learned_orders"]:
            assert set(order) == set(BEHAVIORS) and len(order) <= 2 * len(BEHAVIORS)
        by_m = entry["orders"]["learned"]["accuracy_by_behaviors"]
        assert len(by_m) == len(BEHAVIORS)
        assert by_m[-1] == pytest.approx(entry["learned_end_accuracy"])
        # two trials recorded per object: every trial recorded = every trial a plan may do
        assert entry["all_recorded_accuracy"] == pytest.approx(entry["all_trials_accuracy"])
        if all(len(o) == 2 * len(BEHAVIORS) for o in entry["learned_orders"]):
            assert entry["learned_end_accuracy"] == pytest.approx(entry["all_trials_accuracy"])
        se = entry["borrowed"]["gain_se_by_k"]
        assert set(se) == set(ORDERS)
        assert all(len(se[o]) == len(entry["borrowed"]["gain_by_k"][o]) and min(se[o]) >= 0
                   for o in ORDERS)
        for o in ORDERS:  # the lowest step of each order, with its noise
            gains, worst = entry["borrowed"]["gain_by_k"][o], entry["borrowed"]["worst_gain"][o]
            assert worst["gain"] == pytest.approx(min(gains))
            assert gains[worst["k"] - 1] == pytest.approx(min(gains))
            assert worst["se"] == pytest.approx(se[o][worst["k"] - 1])
            if worst["se"] > 0:
                assert worst["z"] == pytest.approx(worst["gain"] / worst["se"], abs=1e-3)
            else:
                assert worst["z"] is None
    # the printed table names each borrowed order's lowest step with its noise
    print_anytime(report)
    lowest = [line for line in capsys.readouterr().out.splitlines() if "lowest:" in line]
    worst = report["methods"]["baseline"]["10"]["borrowed"]["worst_gain"]["fixed"]
    assert len(lowest) == 2 * 2 * len(ORDERS)  # borrowed + source-only, 2 counts, 3 orders
    assert lowest[0].split("lowest:")[1].strip().startswith(
        f"k={worst['k']} {worst['gain']:+.1f} +- {worst['se']:.1f}")
    full = report["methods"]["baseline"]["40"]
    assert full["all_behaviors_accuracy"] > 60.0  # chance is 25 %
    assert full["all_behaviors_accuracy"] >= full["orders"]["fixed"]["accuracy_by_k"][0]
    json.dumps(report)


def test_gain_standard_error_is_paired_and_clustered_by_object() -> None:
    from ikt_ros.evaluation.anytime import AnytimeUnit, PlanRun, gain_standard_error

    def run(right: list[list[float]]) -> PlanRun:
        r = np.asarray(right)
        n = r.shape[1]
        return PlanRun(r, r, np.ones(n), np.ones(n), r[-1])

    # 4 episodes of 2 objects; after k = 1 object a gains 2 episodes, b loses 1; k = 2 ties
    own = run([[0, 0, 1, 1], [1, 1, 1, 1]])
    other = run([[1, 1, 0, 1], [1, 1, 1, 1]])
    unit = AnytimeUnit("baseline", "f0", 2, {"target": {"learned": own},
                                             "source": {"learned": other}},
                       {}, np.zeros(4), episode_objects=("a", "a", "b", "b"))
    se = gain_standard_error([unit], "source", "learned")
    assert se[0] == pytest.approx(100 * np.sqrt(2 ** 2 + 1 ** 2) / 4, abs=1e-3)
    assert se[1] == 0.0
    # the same differences on 4 distinct objects: a smaller (unclustered) error
    apart = AnytimeUnit("baseline", "f0", 2, unit.runs, {}, np.zeros(4),
                        episode_objects=("a", "b", "c", "d"))
    assert gain_standard_error([apart], "source", "learned")[0] < se[0]


def test_worst_gain_names_the_lowest_step_and_its_noise() -> None:
    from ikt_ros.evaluation.anytime import worst_gain

    assert worst_gain([1.0, -2.0, 0.5], [1.0, 2.0, 0.5]) == {
        "k": 2, "gain": -2.0, "se": 2.0, "z": -1.0}
    # the first of two equal dips; no standard error there: no z
    assert worst_gain([-1.0, -1.0], [0.0, 1.0]) == {"k": 1, "gain": -1.0, "se": 0.0, "z": None}
    assert worst_gain([], []) == {"k": None, "gain": None, "se": None, "z": None}


def test_learned_order_read_by_distinct_behaviors() -> None:
    from ikt_ros.evaluation.anytime import PlanRun, by_distinct_behaviors

    right = np.asarray([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)  # 4 trials, 2 episodes
    run = PlanRun(right, right, np.ones(2), np.ones(2), right[-1])
    # hold, hold, shake, drop: one behavior after 2 trials, two after 3, three after 4
    out = by_distinct_behaviors([run], [("hold", "hold", "shake", "drop")])
    assert out == {"accuracy_by_behaviors": [50.0, 100.0, 50.0],
                   "trials_by_behaviors": [2.0, 3.0, 4.0]}
    # folds that disagree on how many behaviors their order holds: no common reading
    assert by_distinct_behaviors([run, run], [("hold", "hold", "shake", "drop"),
                                              ("hold", "shake", "shake", "shake")]) == {}


def test_walking_the_api_matches_the_vectorised_fusion(robots: tuple) -> None:
    setup = _setup(robots, "content")
    fold = make_folds(setup.target.objects("tgt"), "content", n_folds=1, seed=1)[0]
    model = train_transfer(_options(setup, "baseline", 40), setup.target, "tgt",
                           list(fold.train[:40]), setup.pairs)
    table, _ = held_out_table(setup, model, fold.test)
    own = table_from_oof(model.recognizer)
    assert own is not None and len(own) == 80  # 40 objects x 2 trials, all out of fold
    fitted = fit_belief({"content": own}, {"content": model.classes},
                        durations_s=behavior_durations(), durations_from="test",
                        behaviors=table.behaviors)
    plan = with_policy(fitted.plan, "learned")
    run = walk(table, fitted.fusion, plan, "content", table.behaviors)
    post = prefix_posteriors(table, fitted.fusion.tasks["content"], plan.order)
    assert np.allclose(run.confidence, post.max(axis=2), atol=1e-6)
    assert np.array_equal(run.right, (post.argmax(axis=2) == table.y[None]).astype(float))


def test_expected_calibration_error() -> None:
    conf = np.array([0.9] * 10 + [0.6] * 10)
    right = np.array([1.0] * 9 + [0.0] + [1.0] * 6 + [0.0] * 4)
    ece, table = expected_calibration_error(conf, right)
    assert ece == pytest.approx(0.0)
    ece, _ = expected_calibration_error(conf, np.ones(20))
    assert ece == pytest.approx(0.5 * 0.1 + 0.5 * 0.4)
    assert table["count"] == [10, 10]


def test_cli_anytime_and_train_with_borrowed_statistics(tmp_path: Path, robots: tuple,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    target, source = robots
    target.save(tmp_path / "tgt")
    source.save(tmp_path / "src")
    out = tmp_path / "any.json"
    plot = tmp_path / "any.png"
    assert main(["evaluate", "--protocol", "anytime", "--target", str(tmp_path / "tgt"),
                 "--task", "weight", "--repeats", "1", "--counts", "20", "--jobs", "1",
                 "--quiet", "--json", str(out), "--plot", str(plot)]) == 0
    report = json.loads(out.read_text())
    assert "borrowed" not in report["methods"]["baseline"]["20"]
    assert report["datasets"]["target"]["dataset_sha256"] == \
        FeatureDataset.load(tmp_path / "tgt").arrays_sha256
    assert plot.is_file() and (tmp_path / "any-reliability.png").is_file()
    assert "learned:" in capsys.readouterr().out
    assert main(["evaluate", "--protocol", "anytime", "--target", str(tmp_path / "tgt"),
                 "--task", "object", "--json", str(tmp_path / "x.json")]) == \
        EXIT_CODES["ConfigError"]
    assert main(["train", "--target", str(tmp_path / "tgt"), "--source", str(tmp_path / "src"),
                 "--method", "baseline", "--target-objects", "10",
                 "-o", str(tmp_path / "b")]) == 0
    belief = load_bundle(tmp_path / "b").manifest["belief"]
    by_task = belief["statistics_by_task"]
    assert set(by_task) == {"weight", "content"}
    assert all(v["used"] in ("target", "blend", "source") and v["why"] for v in by_task.values())
    assert belief["statistics"] == belief["plan"]["statistics"]
    assert belief["temperatures_from"] == {"weight": "target", "content": "target"}
    assert main(["train", "--target", str(tmp_path / "tgt"), "--source", str(tmp_path / "src"),
                 "--method", "baseline", "--target-objects", "10", "--belief-statistics",
                 "source", "-o", str(tmp_path / "f")]) == 0
    forced = load_bundle(tmp_path / "f").manifest["belief"]
    assert forced["statistics"] == "source"
    assert {v["why"] for v in forced["statistics_by_task"].values()} == {"forced"}
    assert main(["train", "--target", str(tmp_path / "tgt"), "--method", "baseline",
                 "--belief-statistics", "source", "-o", str(tmp_path / "c")]) == \
        EXIT_CODES["ConfigError"]


@pytest.mark.parametrize("method", ["kema", "edn"])
def test_transfer_models_fit_the_belief_on_target_trials_only(robots: tuple,
                                                              method: str) -> None:
    from ikt_ros.belief.learn import belief_from_models
    from ikt_ros.transfer import TransferOptions

    target, source = robots
    objects = make_folds(target.objects("tgt"), "weight", n_folds=1, seed=2)[0].train[:12]
    pairs = [(c, c) for c in target.contexts("tgt") if c.behavior in ("shake", "hold")]
    model = train_transfer(TransferOptions(method=method, task="weight", edn_epochs=5), target,
                           "tgt", list(objects), pairs, source=source, source_robot="src",
                           source_objects=source.objects("src"))
    table = table_from_oof(model.recognizer)
    assert table is not None
    assert set(table.objects) <= set(objects) and set(table.trials) <= {0, 1}
    fitted = belief_from_models({"weight": model}, durations_s=behavior_durations(),
                                durations_from="test")
    assert fitted.fusion.statistics == "target"
    assert set(fitted.plan.order) == {"hold", "shake"} and len(fitted.plan.order) <= 4
    assert any(w > 0 for w in fitted.fusion.tasks["weight"].context_weights.values())
