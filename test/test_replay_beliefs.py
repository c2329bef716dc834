"""Live floor: a bag of several unlabeled objects through the three nodes gives object beliefs.

The bag is a simulated UR5 session whose events carry no object label, only the instance key
``obj-<n>`` the robot's code sets. ``ikt replay --beliefs`` writes one JSON line per trial per
object in the issue's format; afterwards the service answers for a named object and refuses an
unknown one.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import test_nodes_support as support

from ikt_ros.cli import main
from ikt_ros.config import load_profile
from ikt_ros.io.bags import BagReader
from ikt_ros.nodes.transfer_node import BELIEF
from ikt_ros.records import EventPhase
from ikt_ros.replay import pipeline, replay
from ikt_ros.runtime import messages
from ikt_ros.sim.bag import write_bag
from ikt_ros.sim.session import simulate

SERVICE = "ikt_ros_msgs/srv/PredictProperties"
KEYS = {"stamp_ns", "object_key", "object", "behaviors", "beliefs", "next_behavior", "done"}


@pytest.fixture(scope="session")
def unlabeled_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.getbasetemp() / "sim-ur5-unlabeled"
    if not path.exists():
        segments = simulate("ur5", support.OBJECTS, support.BEHAVIORS, 1, support.SEED,
                            labeled=False)
        write_bag(path, load_profile("ur5"), segments)
    return path


@pytest.fixture(scope="session")
def bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.sim_bundle(tmp_path_factory.getbasetemp())


def test_the_bag_is_unlabeled_but_keyed(unlabeled_bag: Path) -> None:
    events = support.events_of(unlabeled_bag)
    assert {e.object_label for e in events} == {""}
    assert [e.object_id for e in events if e.phase == EventPhase.START] == [
        f"obj-{i + 1}" for i in range(len(support.OBJECTS)) for _ in support.BEHAVIORS]


def test_one_belief_per_trial_per_object(unlabeled_bag: Path, bundle_dir: Path,
                                         tmp_path: Path) -> None:
    out = tmp_path / "beliefs.jsonl"
    mcap = tmp_path / "replay.mcap"
    result = replay(unlabeled_bag, bundle_dir, "ur5", beliefs=out, mcap=mcap)
    n_trials = len(support.OBJECTS) * len(support.BEHAVIORS)
    assert result.trials == len(result.beliefs) == n_trials
    assert result.accuracy == {}  # nothing labeled
    lines = [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()]
    assert len(lines) == n_trials
    ends = [p.stamp_ns for p in result.predictions]
    for i, line in enumerate(lines):
        assert set(line) >= KEYS
        obj, k = divmod(i, len(support.BEHAVIORS))
        assert line["object_key"] == f"obj-{obj + 1}" and line["object"] is None
        assert line["behaviors"] == list(support.BEHAVIORS[: k + 1])
        assert line["stamp_ns"] == ends[i]
        assert line["done"] or line["next_behavior"] in support.BEHAVIORS
        assert line["done"] == (line["next_behavior"] is None)
        assert set(line["beliefs"]) == {"weight", "content"}
        for belief in line["beliefs"].values():
            assert set(belief) == {"label", "probability", "classes", "probabilities"}
            assert belief["label"] in belief["classes"]
            assert sum(belief["probabilities"]) == pytest.approx(1.0, abs=1e-4)
            assert belief["probability"] == pytest.approx(max(belief["probabilities"]))
    # each object's last line: all its behaviors and nothing left to do
    assert all(lines[i]["done"] for i in range(len(support.BEHAVIORS) - 1, n_trials,
                                                len(support.BEHAVIORS)))
    with BagReader(mcap) as written:
        assert written.topics["/ikt/object_beliefs"].count == n_trials
    values = result.diagnostics["ikt_ros: transfer_node"]
    assert values["beliefs published"] == str(n_trials)
    assert values["object sessions opened"] == str(len(support.OBJECTS))
    assert f"{n_trials} for {len(support.OBJECTS)} objects" in result.summary()


def test_service_returns_a_named_belief_and_refuses_an_unknown(unlabeled_bag: Path,
                                                               bundle_dir: Path) -> None:
    pipe = pipeline(unlabeled_bag, bundle_dir, "ur5")
    pipe.run()
    srv = messages.get_service(SERVICE, "offline")
    req = messages.new_message(srv.Request)
    req.mode = BELIEF
    req.object_key = "obj-2"
    answer = pipe.host.call_service("/predict_properties", req)
    assert answer.success, answer.message
    assert answer.belief.object_key == "obj-2"
    assert list(answer.belief.behaviors) == list(support.BEHAVIORS)
    last = [b for b in pipe.beliefs() if b.object_key == "obj-2"][-1]
    assert [p.label for p in answer.belief.properties] == [
        e.label for e in last.properties.values()]
    req.object_key = "obj-99"
    refused = pipe.host.call_service("/predict_properties", req)
    assert not refused.success
    assert "no session of object 'obj-99'" in refused.message
    pipe.host.shutdown()


def test_cli_beliefs(unlabeled_bag: Path, bundle_dir: Path, tmp_path: Path,
                     capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "b.jsonl"
    assert main(["replay", "--bag", str(unlabeled_bag), "--bundle", str(bundle_dir),
                 "--beliefs", str(out)]) == 0
    assert "wrote beliefs" in capsys.readouterr().out
    assert len(out.read_text(encoding="utf-8").splitlines()) == 12


def test_cli_plan_overrides(unlabeled_bag: Path, bundle_dir: Path, tmp_path: Path,
                            capsys: pytest.CaptureFixture[str]) -> None:
    done = tmp_path / "done.jsonl"
    assert main(["replay", "--bag", str(unlabeled_bag), "--bundle", str(bundle_dir),
                 "--beliefs", str(done), "--stop-confidence", "0.01"]) == 0
    lines = [json.loads(x) for x in done.read_text(encoding="utf-8").splitlines()]
    assert len(lines) == 12 and all(x["done"] and x["next_behavior"] is None for x in lines)
    fixed = tmp_path / "fixed.jsonl"
    assert main(["replay", "--bag", str(unlabeled_bag), "--bundle", str(bundle_dir),
                 "--beliefs", str(fixed), "--policy", "fixed", "--stop-confidence", "1"]) == 0
    lines = [json.loads(x) for x in fixed.read_text(encoding="utf-8").splitlines()]
    # the bag does shake, drop, push on each object: the paper's order over them, no stop
    nexts = {(tuple(x["behaviors"]), x["next_behavior"]) for x in lines}
    assert nexts == {(("shake",), "drop"), (("shake", "drop"), "push"),
                     (("shake", "drop", "push"), None)}
    capsys.readouterr()
    assert main(["replay", "--bag", str(unlabeled_bag), "--bundle", str(bundle_dir),
                 "--policy", "greedy"]) == 2
    assert "invalid choice: 'greedy'" in capsys.readouterr().err


def test_the_cli_policies_are_the_plans() -> None:
    from ikt_ros.belief.plan import POLICIES
    from ikt_ros.commands.replay import POLICY_CHOICES

    assert POLICY_CHOICES == POLICIES
