"""The nodes under faults: an exception in any callback is counted and the node goes on; queues
and buffers are bounded and what they drop is reported on /diagnostics.

Real nodes in the offline host; the faults are injected by replacing one collaborator (a
converter, the segmenter's clock step, the prediction, the publisher) with one that raises.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import test_nodes_support as support

from ikt_ros.io import convert
from ikt_ros.io.bags import BagReader
from ikt_ros.nodes import transfer_node as transfer_module
from ikt_ros.nodes.bag_replay import BagReplay
from ikt_ros.nodes.feature_extractor import FeatureExtractor
from ikt_ros.nodes.transfer_node import GIVEN, TransferNode
from ikt_ros.records import BehaviorEventRecord, EventPhase, JointSample, TrialFeatures
from ikt_ros.runtime import messages
from ikt_ros.runtime.interfaces import trial_features_msg
from ikt_ros.runtime.node import NodeBase
from ikt_ros.runtime.offline import OfflineHost
from ikt_ros.runtime.qos import latched, reliable
from ikt_ros.segmentation import OutcomeKind, Segmenter

NS = 1_000_000_000
UR5 = support.profile()


class Sender(NodeBase):
    """Publishes joint states, events and trial features on the UR5 topics."""

    NODE_NAME = "sender"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.joints = self.create_publisher(self.get_message("sensor_msgs/msg/JointState"),
                                            UR5.topics.joint_states, reliable(1000))
        self.events = self.create_publisher(self.get_message("ikt_ros_msgs/msg/BehaviorEvent"),
                                            UR5.topics.events, latched(10))
        self.features = self.create_publisher(
            self.get_message("ikt_ros_msgs/msg/TrialFeatures"), "/ikt/trial_features",
            reliable(10))

    def joint(self, t_ns: int) -> None:
        n = len(UR5.joints)
        sample = JointSample(t_ns=t_ns, position=np.zeros(n), velocity=np.zeros(n),
                             effort=np.full(n, t_ns / NS))
        self.joints.publish(convert.joint_state_msg(sample, UR5.joints, lookup=self.get_message))

    def event(self, t_ns: int, phase: EventPhase, trial: int = 0) -> None:
        record = BehaviorEventRecord(t_ns=t_ns, robot="ur5", behavior="shake",
                                     object_label="blue-rice-100g", trial=trial, phase=phase)
        self.events.publish(convert.behavior_event_msg(record, lookup=self.get_message))


class Flaky:
    """Wraps a callable; raises ``RuntimeError`` on the calls numbered in ``fail_on``."""

    def __init__(self, inner: Any, fail_on: set[int]) -> None:
        self.inner, self.fail_on, self.calls = inner, fail_on, 0

    def __getattr__(self, name: str) -> Any:  # e.g. the converter's stats
        return getattr(self.inner, name)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        self.calls += 1
        if self.calls in self.fail_on:
            raise RuntimeError(f"injected fault on call {self.calls}")
        return self.inner(*args, **kwargs)


def _values(node: Any) -> dict[str, str]:
    (status,) = node.health.publish().status
    return {kv.key: kv.value for kv in status.values}


@pytest.fixture(scope="session")
def bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.synthetic_bundle(tmp_path_factory.getbasetemp())


# -- an exception in any callback -------------------------------------------------------------


def test_feature_extractor_survives_exceptions_in_its_callbacks(
        caplog: pytest.LogCaptureFixture) -> None:
    host = OfflineHost(parameters={"feature_extractor": {"modalities": "effort",
                                                         "diagnostics_period_s": 0.0}})
    node = host.add_node(FeatureExtractor)
    sender = host.add_node(Sender)
    keeper = host.add_node(Keeper)
    node.joints = Flaky(node.joints, fail_on={3})  # the JointState callback raises once
    node.segmenter.advance_to = Flaky(node.segmenter.advance_to, fail_on={1})  # the timer too
    with caplog.at_level(logging.ERROR):
        sender.event(NS, EventPhase.START)
        for k in range(130):
            sender.joint(NS + k * 8_000_000)
        sender.event(2 * NS, EventPhase.END)
        host.spin_until_idle()
        assert not keeper.features  # the END is within the reorder window: the timer emits
        host.run(until=lambda: bool(keeper.features) or host.wall_ns > 20 * NS)
    assert node.health.rejected_by_topic()[UR5.topics.joint_states] == {
        "internal:RuntimeError": 1}
    assert node.health.rejected_by_topic()["timer:advance"] == {"internal:RuntimeError": 1}
    assert "injected fault" in caplog.text and "Traceback" in caplog.text
    assert len(keeper.features) == 1  # the node went on: later messages and ticks handled
    values = _values(node)
    assert values[f"rejected {UR5.topics.joint_states} internal:RuntimeError"] == "1"
    assert values["trials published"] == "1"


class Keeper(NodeBase):
    """Keeps the TrialFeatures it receives."""

    NODE_NAME = "keeper"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.features: list[Any] = []
        self.create_subscription(self.get_message("ikt_ros_msgs/msg/TrialFeatures"),
                                 "/ikt/trial_features", self.features.append, reliable(10))


def _features_msg(node: Any) -> Any:
    config = UR5.features
    rng = np.random.default_rng(0)
    record = TrialFeatures(robot="ur5", behavior="shake", object_label="", trial=0,
                           start_ns=0, end_ns=NS,
                           features={m: rng.normal(size=d) for m, d in config.dims().items()})
    return trial_features_msg(record, config, lookup=node.get_message)


def test_transfer_node_survives_exceptions_in_subscription_and_service(
        bundle_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    host = OfflineHost(parameters={"transfer_node": {"bundle_path": str(bundle_dir)}})
    node = host.add_node(TransferNode)
    sender = host.add_node(Sender)
    flaky = Flaky(transfer_module.trial_features_from_msg, fail_on={1})
    monkeypatch.setattr(transfer_module, "trial_features_from_msg", flaky)
    for _ in range(3):
        sender.features.publish(_features_msg(node))
    host.spin_until_idle()
    assert node.health.rejected_by_topic() == {"/ikt/trial_features": {
        "internal:RuntimeError": 1}}
    assert node.health.counters["predictions published"] == 2
    srv = messages.get_service("ikt_ros_msgs/srv/PredictProperties", "offline")
    req = messages.new_message(srv.Request)
    req.mode = GIVEN
    req.features = _features_msg(node)
    monkeypatch.setattr(node, "predict", Flaky(node.predict, fail_on={1}))
    failed = host.call_service("/predict_properties", req)
    assert not failed.success and failed.message.startswith("RuntimeError: injected fault")
    assert host.call_service("/predict_properties", req).success  # answered again
    assert _values(node)["rejected service:predict_properties internal:RuntimeError"] == "1"


def test_bag_replay_survives_a_failing_publish(tmp_path_factory: pytest.TempPathFactory
                                               ) -> None:
    bag = support.sim_bag(tmp_path_factory.getbasetemp())
    host = OfflineHost(parameters={"bag_replay": {"bag_path": str(bag), "rate": 0.0}})
    player = host.add_node(BagReplay)
    player._send = Flaky(player._send, fail_on={5, 6})
    player._send_guarded = player.health.guard("playback", player._send)
    host.run()
    with BagReader(bag) as reader:
        total = reader.message_count
    assert player.finished and sum(player.played.values()) == total - 2  # the rest went out
    assert player.health.rejected_by_topic() == {"playback": {"internal:RuntimeError": 2}}


# -- bounded queues and buffers ---------------------------------------------------------------


def test_full_subscription_queue_drops_oldest_and_reports_it() -> None:
    host = OfflineHost(parameters={"feature_extractor": {"sensor_queue_depth": 5,
                                                         "diagnostics_period_s": 0.0}})
    node = host.add_node(FeatureExtractor)
    sender = host.add_node(Sender)
    for k in range(50):  # a burst, published before the extractor gets to run
        sender.joint(NS + k * 1_000_000)
    host.spin_until_idle()
    assert host.dropped[(UR5.topics.joint_states, "feature_extractor")] == 45
    assert node.health.received[UR5.topics.joint_states] == 5  # the newest five
    (status,) = node.health.publish().status
    values = {kv.key: kv.value for kv in status.values}
    assert values[f"dropped {UR5.topics.joint_states} (queue full)"] == "45"
    assert status.level == status.WARN and "45 dropped from full queues" in status.message
    assert node.health.publish().status[0].level == status.OK  # nothing new since


def test_segmenter_buffers_are_capped() -> None:
    n = len(UR5.joints)
    seg = Segmenter(robot="ur5", n_joints=n, max_trial_mb=0.05, reorder_window_s=0.0)
    seg.push(BehaviorEventRecord(t_ns=NS, robot="ur5", behavior="shake", object_label="a",
                                 trial=0, phase=EventPhase.START))
    for k in range(5000):  # a flood: 56 bytes a sample, far beyond 0.05 MB
        seg.push(JointSample(t_ns=NS + k * 10_000, position=np.zeros(n),
                             velocity=np.zeros(n), effort=np.zeros(n)))
        assert seg.buffered <= 1000
    assert seg.report.count(OutcomeKind.OVERSIZED) == 1 and not seg.is_open
    # The reorder heap holds at most max_pending records, however wide the window.
    wide = Segmenter(robot="ur5", n_joints=n, reorder_window_s=100.0, max_pending=50)
    for k in range(500):
        wide.push(JointSample(t_ns=NS + k * NS // 100, position=np.zeros(n),
                              velocity=np.zeros(n), effort=np.zeros(n)))
        assert wide.pending <= 50
    wide.push(JointSample(t_ns=NS, position=np.zeros(n), velocity=np.zeros(n),
                          effort=np.zeros(n)))  # behind what the cap forced out: late
    assert wide.report.late_samples["effort"] == 1


def test_transfer_node_trial_cache_is_bounded(bundle_dir: Path) -> None:
    host = OfflineHost(parameters={"transfer_node": {"bundle_path": str(bundle_dir),
                                                     "cache_size": 4}})
    node = host.add_node(TransferNode)
    sender = host.add_node(Sender)
    for trial in range(10):
        msg = _features_msg(node)
        msg.trial = trial
        sender.features.publish(msg)
    host.spin_until_idle()
    assert [key[1] for key in node.cache] == [6, 7, 8, 9]


def test_failing_parameter_callback_refuses_the_change(bundle_dir: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    host = OfflineHost(parameters={"transfer_node": {"bundle_path": str(bundle_dir)}})
    node = host.add_node(TransferNode)
    sender = host.add_node(Sender)
    monkeypatch.setattr(transfer_module, "load_bundle", Flaky(transfer_module.load_bundle,
                                                              fail_on={1}))
    (refused,) = host.set_parameters("transfer_node", {"bundle_path": str(bundle_dir)})
    assert not refused.successful and refused.reason.startswith("RuntimeError: injected")
    assert node.get_parameter("bundle_path").value == str(bundle_dir)  # kept
    assert node.health.rejected_by_topic()["parameters"] == {"internal:RuntimeError": 1}
    (taken,) = host.set_parameters("transfer_node", {"bundle_path": str(bundle_dir)})
    assert taken.successful
    sender.features.publish(_features_msg(node))
    host.spin_until_idle()
    assert node.health.counters["predictions published"] == 1
