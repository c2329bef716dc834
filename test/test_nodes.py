"""The nodes in the offline host: transfer_node (service, reloads), feature_extractor, replay."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import test_nodes_support as support

from ikt_ros.bundle import load_bundle
from ikt_ros.config import load_profile
from ikt_ros.io import convert
from ikt_ros.nodes.bag_replay import BagReplay
from ikt_ros.nodes.feature_extractor import FeatureExtractor
from ikt_ros.nodes.transfer_node import GIVEN, LATEST, NAMED, TransferNode
from ikt_ros.records import TrialFeatures
from ikt_ros.runtime import messages
from ikt_ros.runtime.interfaces import trial_features_msg
from ikt_ros.runtime.node import NodeBase
from ikt_ros.runtime.offline import OfflineHost
from ikt_ros.runtime.qos import reliable

SERVICE = "ikt_ros_msgs/srv/PredictProperties"


@pytest.fixture(scope="session")
def bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.synthetic_bundle(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="session")
def other_bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.synthetic_bundle(tmp_path_factory.getbasetemp(), "bundle-other", seed=1,
                                    behaviors=("shake",))


@pytest.fixture(scope="session")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.sim_bag(tmp_path_factory.getbasetemp())


class Probe(NodeBase):
    """Publishes TrialFeatures and keeps the predictions and diagnostics it receives."""

    NODE_NAME = "probe"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.pub = self.create_publisher(self.get_message("ikt_ros_msgs/msg/TrialFeatures"),
                                         "/ikt/trial_features", reliable(10))
        self.predictions: list[Any] = []
        self.features: list[Any] = []
        self.create_subscription(self.get_message("ikt_ros_msgs/msg/PropertyPrediction"),
                                 "/ikt/predictions", self.predictions.append, reliable(100))
        self.create_subscription(self.get_message("ikt_ros_msgs/msg/TrialFeatures"),
                                 "/ikt/trial_features", self.features.append, reliable(100))


def features_msg(behavior: str = "shake", trial: int = 0, *, seed: int = 0,
                 end_ns: int = 7_000_000_000, label: str = support.OBJECTS[0]) -> Any:
    config = load_profile("ur5").features
    rng = np.random.default_rng(seed)
    vectors = {m: rng.normal(size=d) for m, d in config.dims().items()}
    record = TrialFeatures(robot="ur5", behavior=behavior, object_label=label, trial=trial,
                           start_ns=end_ns - 2_000_000_000, end_ns=end_ns, features=vectors)
    return trial_features_msg(record, config)


def request(mode: int, features: Any = None, **fields: Any) -> Any:
    srv = messages.get_service(SERVICE, "offline")
    req = messages.new_message(srv.Request)
    req.mode = mode
    if features is not None:
        req.features = features
    for key, value in fields.items():
        setattr(req, key, value)
    return req


def transfer_host(bundle: Path | str, **parameters: Any) -> tuple[OfflineHost, Any, Any]:
    host = OfflineHost(parameters={"transfer_node": {"bundle_path": str(bundle), **parameters}})
    node = host.add_node(TransferNode)
    probe = host.add_node(Probe)
    return host, node, probe


# -- transfer_node --------------------------------------------------------------------------------


def test_given_features_are_predicted(bundle_dir: Path) -> None:
    host, _, _ = transfer_host(bundle_dir)
    msg = features_msg()
    response = host.call_service("/predict_properties", request(GIVEN, msg))
    assert response.success, response.message
    prediction = response.prediction
    assert convert.header_ns(prediction) == 7_000_000_000
    assert {p.property for p in prediction.properties} == {"weight", "content"}
    assert list(prediction.contexts) == ["shake-audio", "shake-effort", "shake-force"]
    bundle = load_bundle(bundle_dir)
    expected = bundle.predict("shake", {m.name: np.asarray(m.data, dtype=np.float64)
                                        for m in msg.modalities},
                              config_hash=msg.feature_config_hash)
    for est in prediction.properties:
        assert est.label == expected[est.property].label
        assert est.probability == pytest.approx(expected[est.property].probability, abs=1e-6)


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ("truncate", "holds 100 values, data has 99"),
        ("small_shape", "50 features, the bundle expects 100"),
        ("behavior", "'juggle': the bundle has no context"),
        ("empty", "no features given"),
        ("hash", "feature configuration"),
        ("mode", "mode 9: expected GIVEN"),
    ],
)
def test_bad_requests_are_answered(bundle_dir: Path, change: str, message: str) -> None:
    host, node, _ = transfer_host(bundle_dir)
    msg = features_msg()
    mode = GIVEN
    audio = msg.modalities[0]
    if change == "truncate":
        audio.data = audio.data[:-1]
    elif change == "small_shape":
        audio.shape = np.array([5, 10], dtype=np.uint32)
        audio.data = audio.data[:50]
    elif change == "behavior":
        msg.behavior = "juggle"
    elif change == "empty":
        msg.modalities = []
    elif change == "hash":
        msg.feature_config_hash = "0" * 64
    else:
        mode = 9
    response = host.call_service("/predict_properties", request(mode, msg))
    assert not response.success
    assert message in response.message
    assert node.health.counters["service requests refused"] == 1


def test_topic_predictions_latest_and_named(bundle_dir: Path) -> None:
    host, _, probe = transfer_host(bundle_dir, confidence_threshold=0.99)
    response = host.call_service("/predict_properties", request(LATEST))
    assert not response.success and "no trial received yet" in response.message
    for trial, behavior in enumerate(("shake", "drop")):
        probe.pub.publish(features_msg(behavior, trial, seed=trial, end_ns=(trial + 5) * 10**9))
    host.spin_until_idle()
    assert [convert.header_ns(p) for p in probe.predictions] == [5 * 10**9, 6 * 10**9]
    assert all(p.low_confidence for p in probe.predictions)  # threshold 0.99
    latest = host.call_service("/predict_properties", request(LATEST))
    assert latest.success and latest.prediction.behavior == "drop"
    named = host.call_service("/predict_properties",
                              request(NAMED, behavior="shake", trial=0))
    assert named.success and named.prediction.trial == 0
    assert named.prediction.object_label == support.OBJECTS[0]
    wrong = host.call_service("/predict_properties",
                              request(NAMED, behavior="shake", trial=0, object_label="other"))
    assert not wrong.success and "no trial shake/0/other" in wrong.message


def test_bad_features_on_the_topic_are_counted(bundle_dir: Path,
                                               caplog: pytest.LogCaptureFixture) -> None:
    host, node, probe = transfer_host(bundle_dir)
    bad = features_msg()
    bad.feature_config_hash = "f" * 64
    with caplog.at_level(logging.WARNING):
        probe.pub.publish(bad)
        probe.pub.publish(features_msg("juggle"))
        probe.pub.publish(features_msg())
        host.spin_until_idle()
    assert len(probe.predictions) == 1
    assert node.health.rejected_by_topic() == {
        "/ikt/trial_features": {"BundleError": 1, "ModelError": 1}}
    assert "feature configuration" in caplog.text


def test_bundle_reload_on_parameter_change(bundle_dir: Path, other_bundle_dir: Path,
                                           caplog: pytest.LogCaptureFixture) -> None:
    host, node, _ = transfer_host(bundle_dir)
    first = node.bundle
    (ok,) = host.set_parameters("transfer_node", {"bundle_path": str(other_bundle_dir)})
    assert ok.successful
    assert node.bundle is not first and node.bundle.path == other_bundle_dir
    assert node.get_parameter("bundle_path").value == str(other_bundle_dir)
    # the other bundle knows only shake
    response = host.call_service("/predict_properties", request(GIVEN, features_msg("drop")))
    assert not response.success and "no context" in response.message
    current = node.bundle
    broken = other_bundle_dir.parent / "broken-bundle"
    broken.mkdir(exist_ok=True)
    with caplog.at_level(logging.ERROR):
        (refused,) = host.set_parameters("transfer_node", {"bundle_path": str(broken)})
        (empty,) = host.set_parameters("transfer_node", {"bundle_path": ""})
    assert not refused.successful and "not a model bundle" in refused.reason
    assert not empty.successful
    assert node.bundle is current
    assert node.get_parameter("bundle_path").value == str(other_bundle_dir)
    assert "refusing bundle_path" in caplog.text
    assert node.health.counters["refused parameter changes"] == 2
    (threshold,) = host.set_parameters("transfer_node", {"confidence_threshold": 1.5})
    assert not threshold.successful


def test_without_a_bundle_the_node_still_runs(tmp_path: Path) -> None:
    host, node, probe = transfer_host(tmp_path / "missing")
    assert node.bundle is None
    status = node.health.publish().status[0]
    assert status.level == status.ERROR and "no bundle loaded" in status.message
    probe.pub.publish(features_msg())
    host.spin_until_idle()
    assert probe.predictions == []
    response = host.call_service("/predict_properties", request(GIVEN, features_msg()))
    assert not response.success and "no bundle loaded" in response.message


# -- feature_extractor ----------------------------------------------------------------------------


def test_extractor_parameters_from_a_params_file(tmp_path: Path) -> None:
    params = tmp_path / "nodes.yaml"
    params.write_text("feature_extractor:\n  ros__parameters:\n    robot_profile: baxter\n"
                      "    modalities: effort,force\n    reorder_window_s: 0.2\n",
                      encoding="utf-8")
    host = OfflineHost(params_files=[params])
    node = host.add_node(FeatureExtractor)
    assert node.profile.name == "baxter" and node.modalities == ("effort", "force")
    assert node.segmenter.reorder_window_s == 0.2
    topics = {s.topic for subs in host._subs.values() for s in subs}
    assert "/robot/joint_states" in topics and "/robot/limb/left/endpoint_wrench" in topics
    (refused,) = host.set_parameters("feature_extractor", {"robot_profile": "ur5"})
    assert not refused.successful and "restart" in refused.reason


def test_installed_params_files_parse() -> None:
    repo = Path(__file__).resolve().parents[1]
    for robot in ("ur5", "baxter"):
        host = OfflineHost(params_files=[repo / "config" / f"{robot}_nodes.yaml"])
        node = host.add_node(FeatureExtractor)
        assert node.profile.name == robot
        transfer = host.add_node(TransferNode)
        assert transfer.bundle is None and transfer.threshold == 0.5
        player = host.add_node(BagReplay)
        assert player.error == "no bag_path set"


def test_loop_replay_resets_segmentation(bag: Path, bundle_dir: Path) -> None:
    # Without end-of-stream markers (as with ros2 bag play --loop) the clock jump resets the
    # segmenter; with them each pass is flushed (test_ros_reality.py).
    host = OfflineHost(parameters={
        "bag_replay": {"bag_path": str(bag), "rate": 0.0, "loop": True,
                       "end_of_stream_topic": ""},
        "feature_extractor": {"use_sim_time": True},
        "transfer_node": {"bundle_path": str(bundle_dir), "use_sim_time": True},
    })
    extractor = host.add_node(FeatureExtractor)
    host.add_node(TransferNode)
    probe = host.add_node(Probe)
    player = host.add_node(BagReplay)
    host.run(until=lambda: player.loops >= 2)
    host.flush()
    trials = len(support.events_of(bag)) // 2
    assert extractor.health.counters["time jumps"] == 1
    assert len(probe.predictions) == 2 * trials
    first = [convert.header_ns(p) for p in probe.predictions[:trials]]
    assert first == [convert.header_ns(p) for p in probe.predictions[trials:]]
    assert extractor.health.total_rejected() == 0


def test_replay_of_a_missing_bag_reports_an_error(tmp_path: Path) -> None:
    host = OfflineHost(parameters={"bag_replay": {"bag_path": str(tmp_path / "none")}})
    player = host.add_node(BagReplay)
    assert player.done and "no such file" in player.error
    status = player.health.publish().status[0]
    assert status.level == status.ERROR
    host.run()  # returns at once: the node is done
