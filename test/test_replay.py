"""End to end: a simulated UR5 bag through bag_replay -> feature_extractor -> transfer_node."""

from __future__ import annotations

import json
import logging
import math
from pathlib import Path

import pytest
import test_nodes_support as support

from ikt_ros.bundle import load_bundle
from ikt_ros.cli import main
from ikt_ros.config import load_profile
from ikt_ros.errors import BagError, BundleError, OutputError
from ikt_ros.features.extractor import extract_features
from ikt_ros.io.bags import BagReader
from ikt_ros.nodes.transfer_node import GIVEN, LATEST
from ikt_ros.records import EventPhase
from ikt_ros.replay import pipeline, replay
from ikt_ros.runtime import messages
from ikt_ros.runtime.interfaces import trial_features_from_msg
from ikt_ros.sim.session import simulate_trials

SERVICE = "ikt_ros_msgs/srv/PredictProperties"


@pytest.fixture(scope="session")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.sim_bag(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="session")
def bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.sim_bundle(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="session")
def bad_bag(tmp_path_factory: pytest.TempPathFactory, bag: Path) -> Path:
    base = tmp_path_factory.getbasetemp()
    return support.copy_bag_with(bag, base / "sim-malformed", support.malformed_messages(bag))


def end_stamps(bag: Path) -> list[int]:
    return [e.t_ns for e in support.events_of(bag) if e.phase == EventPhase.END]


def test_one_prediction_per_trial_stamped_with_bag_time(bag: Path, bundle_dir: Path,
                                                        tmp_path: Path) -> None:
    out, mcap = tmp_path / "predictions.jsonl", tmp_path / "replay.mcap"
    result = replay(bag, bundle_dir, "ur5", out=out, mcap=mcap)
    ends = end_stamps(bag)
    assert result.trials == len(ends) == 12
    assert [p.stamp_ns for p in result.predictions] == ends
    assert result.rejected == {} and result.dropped == {}
    # the nodes' predictions are the bundle's predictions of the directly extracted features
    config = load_profile("ur5").features
    direct = [extract_features(t, config) for t in simulate_trials(
        "ur5", support.OBJECTS, support.BEHAVIORS, 1, support.SEED)]
    bundle = load_bundle(bundle_dir)
    for pred, features in zip(result.predictions, direct, strict=True):
        assert (pred.behavior, pred.object_label, pred.trial) == (
            features.behavior, features.object_label, features.trial)
        expected = bundle.predict(features.behavior, features.features)
        for task, est in pred.properties.items():
            assert est.label == expected[task].label
            assert est.probability == pytest.approx(expected[task].probability, abs=1e-4)
    assert set(result.accuracy) == {"weight", "content"}
    assert result.labeled == {"content": 12, "weight": 12}

    lines = [json.loads(line) for line in out.read_text(encoding="utf-8").splitlines()]
    assert len(lines) == 12
    first = lines[0]
    assert first["stamp_ns"] == ends[0] and first["object"] == support.OBJECTS[0]
    assert first["behavior"] == "shake" and first["trial"] == 0
    weight = first["predictions"]["weight"]
    assert set(weight) >= {"label", "probability", "classes", "probabilities"}
    assert weight["label"] in weight["classes"]
    assert sum(weight["probabilities"]) == pytest.approx(1.0, abs=1e-4)

    with BagReader(mcap) as written:
        counts = {t: i.count for t, i in written.topics.items()}
        assert counts == {"/ikt/trial_features": 12, "/ikt/predictions": 12,
                          "/ikt/object_beliefs": 12}
        features = [trial_features_from_msg(m.msg) for m in
                    written.messages(["/ikt/trial_features"])]
        assert [m.t_ns for m in written.messages(["/ikt/predictions"])] == ends
    assert features[0].shapes == {"audio": (10, 10), "effort": (10, 6), "force": (10, 3)}
    assert "accuracy: content" in result.summary()
    assert result.diagnostics["ikt_ros: transfer_node"]["predictions published"] == "12"


def test_malformed_messages_are_counted_and_the_pipeline_goes_on(
        bag: Path, bad_bag: Path, bundle_dir: Path, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="ikt_ros"):
        result = replay(bad_bag, bundle_dir)  # the profile comes from the bundle
    assert len(result.predictions) == result.trials == 12
    assert result.rejected == {
        "/audio/audio_info": {"MessageError": 1},
        "/ikt/behavior_events": {"MessageError": 1},
        "/joint_states": {"MessageError": 1},
        "/wrench": {"nonfinite": 1},
    }
    values = result.diagnostics["ikt_ros: feature_extractor"]
    assert values["rejected /joint_states MessageError"] == "1"
    assert values["rejected /wrench nonfinite"] == "1"
    assert values["rejected /audio/audio_info MessageError"] == "1"
    assert values["rejected /ikt/behavior_events MessageError"] == "1"
    assert values["trials published"] == "12"
    for text in ("7 values for 6 names", "'opus' audio cannot be decoded", "NaN/Inf",
                 "BehaviorEvent.phase"):
        assert text in caplog.text
    summary = result.summary()
    assert "/wrench: nonfinite 1" in summary
    # the bad messages were extra ones: dropping them leaves the clean bag's predictions
    clean = replay(bag, bundle_dir)
    for got, want in zip(result.predictions, clean.predictions, strict=True):
        assert got.stamp_ns == want.stamp_ns
        for task, est in got.properties.items():
            assert est.probabilities == pytest.approx(want.properties[task].probabilities)


def test_service_answers_after_a_replay(bag: Path, bundle_dir: Path) -> None:
    pipe = pipeline(bag, bundle_dir, "ur5")
    pipe.run()
    assert pipe.diagnostics()["ikt_ros: feature_extractor"]["trials published"] == "12"
    srv = messages.get_service(SERVICE, "offline")
    latest = messages.new_message(srv.Request)
    latest.mode = LATEST
    answer = pipe.host.call_service("/predict_properties", latest)
    assert answer.success, answer.message
    last = pipe.predictions()[-1]
    assert answer.prediction.trial == last.trial and answer.prediction.behavior == last.behavior
    given = messages.new_message(srv.Request)
    given.mode = GIVEN
    given.features = pipe.recorder.features[0]
    answer = pipe.host.call_service("/predict_properties", given)
    assert answer.success and answer.prediction.behavior == "shake"
    given.features.behavior = "juggle"
    assert not pipe.host.call_service("/predict_properties", given).success
    given.features.modalities = []
    refused = pipe.host.call_service("/predict_properties", given)
    assert not refused.success and "no features given" in refused.message
    pipe.host.shutdown()


def test_params_file_and_rate(bag: Path, bundle_dir: Path, tmp_path: Path) -> None:
    params = tmp_path / "nodes.yaml"
    params.write_text(
        "feature_extractor:\n  ros__parameters:\n    modalities: effort,force\n"
        "transfer_node:\n  ros__parameters:\n    confidence_threshold: 0.999\n"
        "bag_replay:\n  ros__parameters:\n    rate: 5.0\n", encoding="utf-8")
    result = replay(bag, bundle_dir, "ur5", params=params, rate=2.0)
    assert len(result.predictions) == 12
    for pred in result.predictions:
        assert all(not c.endswith("-audio") for c in pred.contexts)
        assert all(e.low_confidence for e in pred.properties.values())


def test_cli(bag: Path, bundle_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
             ) -> None:
    out = tmp_path / "p.jsonl"
    assert main(["replay", "--bag", str(bag), "--bundle", str(bundle_dir), "--robot", "ur5",
                 "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "12 trials" in text and "12 predictions" in text and "rejected messages: none" in text
    assert len(out.read_text(encoding="utf-8").splitlines()) == 12
    assert main(["replay", "--bag", str(tmp_path / "nope"), "--bundle", str(bundle_dir)]) == 5
    assert main(["replay", "--bag", str(bag), "--bundle", str(tmp_path)]) == 11
    assert "error:" in capsys.readouterr().err


def test_errors_before_playing(bag: Path, bundle_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(BagError, match="no such file"):
        replay(tmp_path / "missing", bundle_dir, "ur5")
    with pytest.raises(BundleError, match="not a model bundle"):
        replay(bag, tmp_path, "ur5")
    taken = tmp_path / "taken.mcap"
    taken.write_bytes(b"")
    with pytest.raises(OutputError, match="exists already"):
        replay(bag, bundle_dir, "ur5", mcap=taken)


def test_batch_delivery_equals_message_by_message(bad_bag: Path, bundle_dir: Path) -> None:
    """bag_replay's batches (issue 16) and its per-message path: same predictions, counts."""
    batched = replay(bad_bag, bundle_dir)
    single = replay(bad_bag, bundle_dir, parameters={"bag_replay": {"batch": False}})
    assert batched.played == single.played and batched.rejected == single.rejected
    assert batched.dropped == single.dropped == {}
    assert [p.stamp_ns for p in batched.predictions] == [p.stamp_ns for p in single.predictions]
    for got, want in zip(batched.predictions, single.predictions, strict=True):
        for task, est in got.properties.items():
            assert est.probabilities == pytest.approx(want.properties[task].probabilities)
    a = batched.diagnostics["ikt_ros: feature_extractor"]
    b = single.diagnostics["ikt_ros: feature_extractor"]
    assert {k: v for k, v in a.items() if "received" in k or "rejected" in k} == {
        k: v for k, v in b.items() if "received" in k or "rejected" in k}


def hostile_messages(bag: Path) -> list[tuple[str, str, int, object]]:
    """Inside the third trial: bad stamps, repeated messages, absurd efforts, NaN/Inf forces,
    another robot's joints -- the per-message rules the batch path must apply the same way."""
    import numpy as np

    from ikt_ros.io import convert, schemas
    from ikt_ros.records import JointSample, WrenchSample

    prof = load_profile("ur5")
    topics, names = prof.topics, list(prof.joints)
    events = support.events_of(bag)
    start, end = events[4].t_ns, events[5].t_ns
    joint = schemas.msg_class("sensor_msgs/msg/JointState")
    out: list[tuple[str, str, int, object]] = []
    js, ws = "sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped"
    for k in range(12):
        t = start + (end - start) * (k + 1) // 14
        sample = JointSample(t_ns=t, position=np.zeros(6), velocity=np.zeros(6),
                             effort=np.full(6, 1e300 if k % 3 == 0 else 0.5))
        msg = convert.joint_state_msg(sample, names)
        if k % 4 == 1:
            msg.header.stamp.nanosec = 2_000_000_000  # not a valid stamp
        out.append((topics.joint_states, js, t, msg))
        out.append((topics.joint_states, js, t, convert.joint_state_msg(sample, names)))  # twice
        gripper = joint(header=convert.header_msg(t), name=["finger"], position=np.zeros(1),
                        velocity=np.zeros(1), effort=np.zeros(1))
        out.append((topics.joint_states, js, t + 1, gripper))
        force = np.array([math.inf if k % 2 else math.nan, 0.0, 0.0])
        out.append((topics.wrench, ws, t + 2, convert.wrench_msg(
            WrenchSample(t_ns=t + 2, force=force, torque=np.zeros(3)))))
        if k % 3 == 2:  # finite, but beyond the profile's plausible force (1e5 N)
            absurd = np.array([0.0, -3.0e5, 0.0])
            out.append((topics.wrench, ws, t + 3, convert.wrench_msg(
                WrenchSample(t_ns=t + 3, force=absurd, torque=np.zeros(3)))))
    return out


def test_batch_delivery_equals_message_by_message_on_hostile_input(
        bag: Path, bundle_dir: Path, tmp_path: Path) -> None:
    hostile = support.copy_bag_with(bag, tmp_path / "hostile", hostile_messages(bag))
    runs = {name: replay(hostile, bundle_dir, parameters={"bag_replay": params})
            for name, params in (("batch", {}), ("single", {"batch": False}),
                                 ("short_steps", {"step_s": 0.05}))}
    batched = runs["batch"]
    assert batched.segmentation.get("duplicate_samples.effort", 0) > 0
    assert batched.rejected["/joint_states"]  # the bad stamps
    # the live node applies the profile's plausible bounds as `ikt extract` does
    assert batched.rejected["/wrench"]["implausible"] == 4
    values = batched.diagnostics["ikt_ros: feature_extractor"]
    # efforts of 1e300: k = 0, 3, 6, 9, each sent twice, 6 joints; k = 9's first copy has a bad
    # stamp and is rejected before conversion: (8 - 1) x 6 values
    assert [v for k, v in values.items() if k.startswith("joint states implausible")] == ["42"]
    for other in (runs["single"], runs["short_steps"]):
        assert batched.played == other.played and batched.rejected == other.rejected
        assert batched.segmentation == other.segmentation
        assert [p.stamp_ns for p in batched.predictions] == [
            p.stamp_ns for p in other.predictions]
        a = batched.diagnostics["ikt_ros: feature_extractor"]
        b = other.diagnostics["ikt_ros: feature_extractor"]
        keys = [k for k in a if k.startswith(("segmentation", "joint states", "received",
                                              "rejected", "ignored"))]
        assert keys and {k: a[k] for k in keys} == {k: b.get(k) for k in keys}


def test_offline_replay_steps(bag: Path, bundle_dir: Path) -> None:
    """0.25 s of bag time per tick by default, half a smaller reorder window, or as set."""
    def step(**parameters: dict[str, object]) -> float:
        pipe = pipeline(bag, bundle_dir, parameters=parameters)
        try:
            return pipe.player.step_ns / 1e9
        finally:
            pipe.host.shutdown()

    assert step() == 0.25
    assert step(feature_extractor={"reorder_window_s": 0.3}) == 0.15
    assert step(feature_extractor={"reorder_window_s": 0.0}) == 0.05
    assert step(bag_replay={"step_s": 0.5}) == 0.5
