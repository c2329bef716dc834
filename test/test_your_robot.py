"""docs/your_robot.md end to end, for a made-up robot the simulator does not know.

"gizmo" has joint names, topics and rates unlike Baxter's and UR5's, extra joints that are not
arm joints (a mast lift with a constant effort, a caster wheel), no microphone, and its own
events topic. Its bags are written here from simulated UR5-body sessions (renamed, reordered,
joint states at half the rate). The path: ``ikt profile init`` -> ``ikt record-topics`` ->
``ikt extract`` -> ``ikt train`` with a simulated Baxter as the source (in memory) ->
``ikt replay`` of novel objects -> predictions.
"""

from __future__ import annotations

import dataclasses
import json
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from ikt_ros.cli import main
from ikt_ros.config import load_profile
from ikt_ros.dataset import FeatureDataset
from ikt_ros.features.extractor import extract_trial
from ikt_ros.io import convert
from ikt_ros.io.bags import BagWriter
from ikt_ros.records import Context, JointSample, WrenchSample
from ikt_ros.sim.session import select_objects, simulate, simulate_trials

ARM = ["gz_wrist_roll", "gz_wrist_yaw", "gz_wrist_pitch", "gz_stick", "gz_boom", "gz_turret"]
"""The UR5 body's six joints, renamed, in reverse order."""
EXTRA = ["gz_mast_lift", "gz_caster_wheel"]
JOINTS_TOPIC = "/gizmo/arm/joint_feedback"
WRENCH_TOPIC = "/gizmo/wrist/ft"
EVENTS_TOPIC = "/gizmo/behaviors"


def _gizmo_bag(path: Path, objects: tuple[str, ...], behaviors: list[str], trials: int,
               seed: int) -> Path:
    rng = np.random.default_rng(seed)
    names = EXTRA + ARM
    with BagWriter(path, "mcap") as bag:
        bag.add_topic(JOINTS_TOPIC, "sensor_msgs/msg/JointState", "sensor_data")
        bag.add_topic(WRENCH_TOPIC, "geometry_msgs/msg/WrenchStamped", "sensor_data")
        bag.add_topic(EVENTS_TOPIC, "ikt_ros_msgs/msg/BehaviorEvent", "latched")
        for seg in simulate("ur5", objects, behaviors, trials, seed):
            for event in seg.events():
                record = dataclasses.replace(event, robot="gizmo",
                                             object_id=f"jar-{event.object_label}")
                bag.write(EVENTS_TOPIC, record.t_ns, convert.behavior_event_msg(record))
            for i in range(0, seg.joint_t_ns.size, 2):  # 62.5 Hz
                extra = np.array([40.0, 0.05 * rng.normal()])
                effort = np.concatenate([extra, seg.effort[i, ::-1]])
                zeros = np.zeros(len(names))
                sample = JointSample(int(seg.joint_t_ns[i]), zeros, zeros, effort)
                bag.write(JOINTS_TOPIC, sample.t_ns, convert.joint_state_msg(sample, names))
            for i in range(seg.wrench_t_ns.size):
                wrench = WrenchSample(int(seg.wrench_t_ns[i]), seg.force[i], seg.torque[i])
                bag.write(WRENCH_TOPIC, wrench.t_ns,
                          convert.wrench_msg(wrench, frame_id="gizmo_ft"))
    return path


def _baxter_dataset(path: Path, objects: tuple[str, ...], behaviors: list[str]) -> Path:
    """The simulated Baxter source, simulated and extracted in memory."""
    profile = load_profile("baxter")
    rows: dict[Context, list[tuple[np.ndarray, str, int]]] = defaultdict(list)
    for trial in simulate_trials("baxter", objects, behaviors, trials=1, seed=5):
        result = extract_trial(trial, profile.features)
        for modality, x in result.features.features.items():
            rows[Context(trial.behavior, modality)].append((x, trial.object_label, trial.trial))
    ds = FeatureDataset()
    ds.add_robot("baxter", profile.features)
    for context, items in rows.items():
        ds.add("baxter", context, np.array([x for x, _, _ in items]), [o for _, o, _ in items],
               [t for _, _, t in items])
    ds.save(path)
    return path


def test_made_up_robot_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    source_objects = select_objects(19)
    target_objects = select_objects(8)
    novel = tuple(sorted(set(source_objects) - set(target_objects)))[:3]
    bag = _gizmo_bag(tmp_path / "gizmo_session", target_objects, ["shake", "drop", "hold"],
                     trials=2, seed=1)

    # 1. Profile from the bag.
    profile_path = tmp_path / "gizmo.yaml"
    assert main(["profile", "init", str(bag), "-o", str(profile_path), "--name", "gizmo"]) == 0
    profile = load_profile(str(profile_path))
    assert profile.joints == tuple(ARM)  # the mast (constant) and the caster (a wheel) left out
    assert (profile.topics.joint_states, profile.topics.wrench, profile.topics.events) == (
        JOINTS_TOPIC, WRENCH_TOPIC, EVENTS_TOPIC)
    assert profile.topics.audio == "" and profile.topics.audio_info == ""
    assert profile.rates_hz["joint_states"] == pytest.approx(62.5, rel=0.01)
    assert profile.rates_hz["wrench"] == pytest.approx(125.0, rel=0.01)
    assert main(["profile", "check", str(profile_path), str(bag)]) == 0
    assert main(["inspect", str(bag), "--robot", str(profile_path)]) == 0  # off streams: fine

    # 2. What to record.
    capsys.readouterr()
    assert main(["record-topics", "--robot", str(profile_path), "--qos-file",
                 str(tmp_path / "qos.yaml"), "--json"]) == 0
    command = json.loads(capsys.readouterr().out)["command"]
    assert command[command.index("--topics") + 1:] == [JOINTS_TOPIC, WRENCH_TOPIC, EVENTS_TOPIC]

    # 3. Extract.
    target = tmp_path / "gizmo_ds"
    assert main(["extract", str(bag), "--robot", str(profile_path), "-o", str(target),
                 "--no-progress"]) == 0
    ds = FeatureDataset.load(target)
    assert sorted(c.key for c in ds.contexts("gizmo")) == sorted(
        f"{b}-{m}" for b in ("shake", "drop", "hold") for m in ("effort", "force"))
    assert ds.block("gizmo", Context("shake", "effort")).X.shape == (16, 10 * len(ARM))

    # 4. Train with the simulated Baxter as the source: contexts matched by name.
    source = _baxter_dataset(tmp_path / "baxter_ds", source_objects, ["shake", "drop", "push"])
    bundle = tmp_path / "bundle"
    capsys.readouterr()
    assert main(["train", "--target", str(target), "--source", str(source), "--method", "kema",
                 "--task", "weight", "-o", str(bundle)]) == 0
    out = capsys.readouterr().out
    assert "note: source behavior(s) push not in the target: skipped" in out
    assert "note: source modality(s) audio not in the target: skipped" in out
    assert "note: target context(s) hold-effort, hold-force not in the source" in out
    assert "4 context pair(s)" in out
    manifest = json.loads((bundle / "manifest.json").read_text())
    assert manifest["target_robot"] == "gizmo"

    # 5. Replay novel objects through the nodes: one prediction per trial.
    replay_bag = _gizmo_bag(tmp_path / "gizmo_novel", novel, ["shake", "drop"], trials=1,
                            seed=9)
    predictions = tmp_path / "pred.jsonl"
    assert main(["replay", "--bag", str(replay_bag), "--bundle", str(bundle), "--robot",
                 str(profile_path), "--out", str(predictions)]) == 0
    lines = [json.loads(x) for x in predictions.read_text().splitlines()]
    assert sorted((p["behavior"], p["object"]) for p in lines) == sorted(
        (b, o) for o in novel for b in ("shake", "drop"))
    for p in lines:
        assert p["robot"] == "gizmo"
        assert p["contexts"] == [f"{p['behavior']}-effort", f"{p['behavior']}-force"]
        weight = p["predictions"]["weight"]
        assert sorted(weight["classes"]) == ["100g", "150g", "22g", "50g"]
        assert weight["label"] in weight["classes"]
        assert sum(weight["probabilities"]) == pytest.approx(1.0, abs=1e-4)
