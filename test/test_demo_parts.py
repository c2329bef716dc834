"""The demo's source session recorded in parts: the same trials, features and instance keys."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ikt_ros.config import load_profile
from ikt_ros.dataset import merge
from ikt_ros.demo import SOURCE_PARTS, _sessions, make_plan
from ikt_ros.extract import extract_bags
from ikt_ros.sim.bag import write_bag
from ikt_ros.sim.session import DEFAULT_START_NS, select_objects, simulate


def test_a_session_in_two_bags_extracts_to_the_dataset_of_one_bag(tmp_path: Path) -> None:
    profile = load_profile("ur5")
    objects = select_objects(3, seed=4)
    behaviors = ("hold", "drop")
    write_bag(tmp_path / "one", profile, simulate(profile, objects, behaviors, 2, seed=7))
    write_bag(tmp_path / "a", profile, simulate(profile, objects[:2], behaviors, 2, seed=7))
    later = DEFAULT_START_NS + 86_400 * 10**9  # another day, as the demo's second part
    part = list(simulate(profile, objects[2:], behaviors, 2, seed=7, start_ns=later,
                         first_object=2))
    assert {s.object_id for s in part} == {"obj-3"}  # instance keys go on across the parts
    write_bag(tmp_path / "b", profile, part)
    whole, _ = extract_bags([tmp_path / "one"], profile)
    parts = merge(extract_bags([tmp_path / p], profile)[0] for p in ("a", "b"))
    contexts = whole.contexts("ur5")
    assert contexts == parts.contexts("ur5") and len(contexts) == 6
    for c in contexts:
        a, b = whole.block("ur5", c), parts.block("ur5", c)
        assert a.X.shape[0] == 3 * 2
        np.testing.assert_array_equal(a.X, b.X)
        assert list(a.objects) == list(b.objects) and list(a.trials) == list(b.trials)


def test_demo_sessions_cover_every_source_object_once() -> None:
    plan = make_plan(quick=True)
    sessions = _sessions(plan, seed=0)
    source = [s for s in sessions if s.robot == "baxter"]
    assert len(source) == SOURCE_PARTS
    assert sum((s.objects for s in source), ()) == plan.source_objects
    assert [s.first for s in source] == [0, len(source[0].objects)]
    assert len({s.start_ns for s in source}) == SOURCE_PARTS


def test_schedule_hands_units_in_order_to_the_first_free_worker() -> None:
    from ikt_ros.demo import schedule_s

    assert schedule_s([5.0, 1.0, 1.0, 1.0], 2) == 5.0
    assert schedule_s([1.0, 1.0, 5.0], 2) == 6.0  # the long unit came last
    assert schedule_s([2.0, 3.0], 1) == 5.0


def test_the_full_demo_trains_fast_edns_and_the_papers_are_a_flag_away(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The full plan's EDN settings reach the demo's EDN fit unit (and so every manifest,
    which records every EDN parameter): :data:`FAST_EDN` by default, or with ``--paper-edn``
    the paper's 1000 epochs at the EDN class's default learning rate; the quick plan (the
    suite's smoke run) trains :data:`QUICK_EDN` whichever is asked."""
    from ikt_ros import demo
    from ikt_ros.cli import build_parser
    from ikt_ros.dataset import LabeledRows
    from ikt_ros.projection.edn import EDN
    from ikt_ros.transfer import ProjectionWork

    seen: list[dict[str, object]] = []

    class Captured(Exception):
        pass

    def capture(self: EDN, *args: object) -> EDN:
        seen.append(self.get_params())
        raise Captured

    monkeypatch.setattr(EDN, "fit", capture)
    rows = LabeledRows(np.zeros((2, 3)), np.array(["a", "b"]), np.array(["o1", "o2"]),
                       np.array([0, 0]))
    work = ProjectionWork(None, rows, [rows], None)  # type: ignore[arg-type]

    def fit_params(plan: demo.DemoPlan) -> dict[str, object]:
        with pytest.raises(Captured):  # the demo's own EDN fit unit, up to EDN.fit
            demo._train_unit("fit", work, {"plan": plan, "edn_params": dict(plan.edn_params)})
        return seen.pop()

    paper, fast = make_plan(False, fast_edn=False), make_plan(False)
    got = fit_params(paper)
    assert got["epochs"] == 1000 and got["lr"] == EDN().lr == 1e-4
    assert fit_params(fast)["epochs"] == demo.FAST_EDN["epochs"] == 300
    assert fit_params(fast)["lr"] == demo.FAST_EDN["lr"] == 3e-4
    assert fast.to_dict()["edn_params"] == {"lr": 3e-4} and paper.to_dict()["edn_params"] == {}
    assert (fast.target_objects, fast.novel_objects) == (paper.target_objects,
                                                         paper.novel_objects)
    quick = make_plan(True)
    assert fit_params(quick)["epochs"] == demo.QUICK_EDN["epochs"] == 100
    assert fit_params(quick)["lr"] == demo.QUICK_EDN["lr"] == 9e-4
    assert make_plan(True, fast_edn=False).to_dict() == quick.to_dict()
    assert build_parser().parse_args(["demo"]).fast_edn is True
    assert build_parser().parse_args(["demo", "--fast-edn"]).fast_edn is True
    assert build_parser().parse_args(["demo", "--paper-edn"]).fast_edn is False
    with pytest.raises(SystemExit):
        build_parser().parse_args(["demo", "--paper-edn", "--fast-edn"])


def test_object_level_on_a_subset_counts_only_those_objects() -> None:
    from ikt_ros.demo_objects import ObjectLevel

    right = {"a": {"all": {"weight": True}, "stop": {"weight": False}},
             "b": {"all": {"weight": True}, "stop": {"weight": True}},
             "c": {"all": {"weight": False}, "stop": {"weight": False}}}
    used = {"a": ["shake"], "b": ["shake", "hold", "pick"], "c": ["drop"] * 2}
    level = ObjectLevel(method="kema", objects=3, all_fused={"weight": 2 / 3}, curve={},
                        stopped={"weight": 1 / 3}, used=used, trials_per_object=14, right=right)
    sub = level.on(["a", "b", "unknown"])
    assert sub["objects"] == 2
    assert sub["all_behaviors_accuracy"] == {"weight": 100.0}
    assert sub["stopping"] == {"accuracy": {"weight": 50.0}, "mean_behaviors": 2.0}
    assert level.on(["unknown"]) == {"objects": 0}


def test_every_demo_method_has_its_own_plot_colour() -> None:
    from ikt_ros.demo import METHODS
    from ikt_ros.evaluation.plots import COLORS

    # a method without one takes matplotlib's cycle colour: its line and its stop marker differed
    assert set(METHODS) <= set(COLORS)
    assert len({COLORS[m] for m in METHODS}) == len(METHODS)


def test_the_report_shows_the_pair_subset_only_when_it_is_a_subset(tmp_path: Path) -> None:
    import dataclasses

    from ikt_ros.demo import DemoResult, _pair_lines
    from ikt_ros.demo_objects import ObjectLevel

    plan = make_plan(False, seed=3)
    right = {o: {"all": {"weight": True, "content": i % 2 == 0},
                 "stop": {"weight": True, "content": False}}
             for i, o in enumerate(plan.novel_objects)}
    used = {o: ["shake", "drop"] for o in plan.novel_objects}
    level = ObjectLevel(method="kema", objects=len(right), all_fused={}, curve={}, stopped={},
                        used=used, trials_per_object=14, right=right)
    result = DemoResult(plan=plan, accuracy={}, predictions={}, timings_s={}, out=tmp_path,
                        objects={"kema": level})
    (line, blank) = _pair_lines(result)
    expected = level.on(plan.pair_objects)
    assert expected["objects"] == 19 and blank == ""
    assert line.startswith("On the 19 objects")
    assert (f"kema {expected['all_behaviors_accuracy']['weight']:.1f} / "
            f"{expected['all_behaviors_accuracy']['content']:.1f}, stop 100.0 / 0.0 after "
            "2.00 trials") in line
    # the quick plan tests on the pair draw itself: nothing to show beside
    same = dataclasses.replace(plan, novel_objects=plan.pair_objects)
    assert _pair_lines(dataclasses.replace(result, plan=same)) == []
