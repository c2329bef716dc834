"""``ikt demo --quick`` end to end: simulate, extract, train, replay through the nodes, report."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ikt_ros.catalogue import parse_object
from ikt_ros.cli import main
from ikt_ros.demo import make_plan
from ikt_ros.gating.support import support_notes

pytestmark = pytest.mark.slow


def test_plans_keep_novel_objects_away_from_the_target() -> None:
    for quick in (True, False):
        plan = make_plan(quick, seed=3)
        assert not set(plan.target_objects) & set(plan.novel_objects)
        assert set(plan.novel_objects) <= set(plan.source_objects)
    quick, full = make_plan(True, seed=3), make_plan(False, seed=3)
    assert len(quick.novel_objects) == 19  # one per content-weight pair
    # the full demo tests on every object its target did not explore, the pair draw among them
    assert set(full.novel_objects) == set(full.source_objects) - set(full.target_objects)
    assert len(full.pair_objects) == 19 and set(full.pair_objects) <= set(full.novel_objects)
    pairs = {(parse_object(o).content, parse_object(o).weight) for o in full.pair_objects}
    assert len(pairs) == 19


def test_quick_demo_runs_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "property" in printed and "kema" in printed and "edn" in printed
    assert "gated" in printed
    results = json.loads((out / "results.json").read_text())
    plan = results["plan"]
    expected = len(plan["novel_objects"]) * plan["novel_trials"] * len(plan["behaviors"])
    assert results["default_bundle"] == "gated"
    manifest = json.loads((out / "bundles" / "gated" / "manifest.json").read_text())
    assert all(c["gate"]["why"] for c in manifest["tasks"]["weight"]["contexts"].values())
    for method in ("baseline", "kema", "edn", "gated"):
        # one prediction per completed trial of the novel session, for every bundle
        assert results["predictions"][method] == expected
        for task, chance in (("weight", 0.25), ("content", 1 / 7)):
            assert results["accuracy"][method][task] > chance
        lines = (out / "predictions" / f"{method}.jsonl").read_text().splitlines()
        assert len(lines) == expected
        # object level: one belief line per trial, per object; the live beliefs are the core
        # fusion of the same trials; early stopping follows the plan over recorded trials
        beliefs = [json.loads(x) for x in
                   (out / "beliefs" / f"{method}.jsonl").read_text().splitlines()]
        assert len(beliefs) == expected
        assert {b["object"] for b in beliefs} == set(plan["novel_objects"])
        assert {b["object_key"] for b in beliefs} == {
            f"obj-{i + 1}" for i in range(len(plan["novel_objects"]))}
        objects = results["objects"][method]
        assert objects["objects"] == len(plan["novel_objects"])
        assert objects["live_agrees_with_core"] == len(plan["novel_objects"])
        assert objects["trials_per_object"] == plan["novel_trials"] * len(plan["behaviors"])
        assert len(objects["accuracy_by_trials"]["weight"]) == objects["trials_per_object"]
        used = objects["behaviors_used"]
        assert set(used) == set(plan["novel_objects"])
        assert all(1 <= len(v) <= objects["trials_per_object"] for v in used.values())
        stop = objects["stopping"]
        assert stop["mean_behaviors"] == pytest.approx(
            sum(len(v) for v in used.values()) / len(used), abs=0.01)
        # per object right / wrong, the source of any subset's accuracy (pair_objects)
        right = objects["right"]
        assert set(right) == set(plan["novel_objects"])
        for task in ("weight", "content"):
            assert 0 <= objects["all_behaviors_accuracy"][task] <= 100
            assert 0 <= stop["accuracy"][task] <= 100
            for view, reported in (("all", objects["all_behaviors_accuracy"][task]),
                                   ("stop", stop["accuracy"][task])):
                assert reported == pytest.approx(
                    100 * sum(r[view][task] for r in right.values()) / len(right), abs=0.06)
    assert set(results["floors"]) >= {"best_method", "weight_ok", "content_ok", "stop_ok",
                                      "stop_ok_methods"}
    for method, objects in results["objects"].items():
        # a method is listed exactly when its own stop uses fewer than half the trials and
        # loses at most 2 points on every property against fusing them all
        lost = max(objects["all_behaviors_accuracy"][t] - objects["stopping"]["accuracy"][t]
                   for t in ("weight", "content"))
        early = objects["stopping"]["mean_behaviors"] < objects["trials_per_object"] / 2
        listed = method in results["floors"]["stop_ok_methods"]
        if listed:  # the JSON rounds to 0.1 point
            assert early and lost <= 2.0 + 0.11, method
        else:
            assert not early or lost > 2.0 - 0.11, method
    report = (out / "report.md").read_text()
    assert report.startswith("# ikt demo report") and "Object-level accuracy" in report
    # the quick target's 8 objects leave classes with one object: the report names them, as
    # the default bundle's manifest does
    gated = json.loads((out / "bundles" / "gated" / "manifest.json").read_text())
    notes = support_notes(gated)
    assert len(notes) == 2 and all(f"- {note}" in report for note in notes)
    assert "Object-level" in printed
    assert (out / "accuracy.png").stat().st_size > 5_000
    assert (out / "objects.png").stat().st_size > 5_000
    # one graph of units: every unit's span; none starts before the units it needs are done
    spans = results["timeline"]
    names = {s["name"] for s in spans}
    assert {"simulate ur5_novel", "extract baxter_source_1", "kema+gated", "edn weight",
            "replay gated"} <= names
    end = {s["name"]: s["end_s"] for s in spans}
    for s in spans:
        assert 0 <= s["start_s"] <= s["end_s"] and s["cpu_s"] >= 0
    start = {s["name"]: s["start_s"] for s in spans}
    assert start["extract ur5_novel"] >= end["simulate ur5_novel"]
    assert start["replay edn"] >= max(end["edn weight"], end["edn content"])
    assert (out / "timeline.png").stat().st_size > 5_000
