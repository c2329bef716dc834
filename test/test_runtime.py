"""The runtime: message lookup, parameters files, the offline host, QoS, clocks, health."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ikt_ros.errors import ConfigError, MessageError
from ikt_ros.io import convert
from ikt_ros.records import TrialFeatures
from ikt_ros.runtime import messages
from ikt_ros.runtime.health import NodeHealth
from ikt_ros.runtime.interfaces import (
    prediction_from_msg,
    prediction_msg,
    prediction_to_dict,
    trial_features_from_msg,
    trial_features_msg,
)
from ikt_ros.runtime.node import NodeBase, bind
from ikt_ros.runtime.offline import OfflineHost
from ikt_ros.runtime.offline_node import OfflineNode, resolve_name
from ikt_ros.runtime.params import check_value, load_params_file, node_matches, parameters_for
from ikt_ros.runtime.qos import latched, reliable, sensor_data

STRING = "std_msgs/msg/String"


class Talker(NodeBase):
    """Publishes strings on ``chatter`` when told to."""

    NODE_NAME = "talker"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.greeting = self.declare_parameter("greeting", "hello").value
        self.rate = self.declare_parameter("rate", 1.0).value
        qos = self.declare_parameter("qos", "reliable").value
        spec = {"reliable": reliable(10), "best_effort": sensor_data(10),
                "latched": latched(2)}[qos]
        self.cls = self.get_message(STRING)
        self.pub = self.create_publisher(self.cls, "chatter", spec)

    def say(self, text: str) -> None:
        self.pub.publish(self.cls(data=text))


class Listener(NodeBase):
    """Keeps what it hears; a timer counts ticks; serves an echo-like service."""

    NODE_NAME = "listener"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        depth = self.declare_parameter("depth", 10).value
        qos = self.declare_parameter("qos", "reliable").value
        spec = {"reliable": reliable(depth), "best_effort": sensor_data(depth),
                "latched": latched(depth)}[qos]
        self.heard: list[str] = []
        self.ticks: list[int] = []
        self.create_subscription(self.get_message(STRING), "chatter",
                                 lambda m: self.heard.append(m.data), spec)
        self.create_timer(0.5, lambda: self.ticks.append(self.get_clock().now().nanoseconds))
        self.create_service(self.get_service("ikt_ros_msgs/srv/PredictProperties"), "echo",
                            self._echo)
        self.limit = self.declare_parameter("limit", 3).value
        self.add_on_set_parameters_callback(self._check)

    def _echo(self, request: Any, response: Any) -> Any:
        response.success = bool(request.behavior)
        response.message = request.behavior.upper()
        return response

    def _check(self, params: list[Any]) -> Any:
        result = self.get_message("rcl_interfaces/msg/SetParametersResult")
        for p in params:
            if p.name == "limit" and p.value > 10:
                return result(successful=False, reason="limit must be <= 10")
        return result(successful=True, reason="")


def clock_msg(t_ns: int) -> Any:
    return messages.get_message("rosgraph_msgs/msg/Clock", "offline")(clock=convert.time_msg(t_ns))


class Clocker(NodeBase):
    """Publishes /clock when told to (a stand-in for bag_replay)."""

    NODE_NAME = "clocker"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.pub = self.create_publisher(self.get_message("rosgraph_msgs/msg/Clock"), "/clock",
                                         reliable(10))

    def tick(self, t_ns: int) -> None:
        self.pub.publish(clock_msg(t_ns))


# -- messages -------------------------------------------------------------------------------------


def test_get_message_offline_classes() -> None:
    cls = messages.get_message("sensor_msgs/JointState", "offline")
    assert cls is messages.get_message("sensor_msgs/msg/JointState", "offline")
    assert messages.msgtype_of(cls) == "sensor_msgs/msg/JointState"
    srv = messages.get_service("ikt_ros_msgs/PredictProperties", "offline")
    assert messages.msgtype_of(srv.Request) == "ikt_ros_msgs/srv/PredictProperties_Request"
    with pytest.raises(MessageError, match="unknown message type"):
        messages.get_message("nope_msgs/msg/Nothing", "offline")


def test_backend_choice(monkeypatch: pytest.MonkeyPatch) -> None:
    messages.ros_available.cache_clear()
    try:
        monkeypatch.setenv(messages.BACKEND_ENV, "offline")
        assert not messages.ros_available()
        assert messages.default_backend() == "offline"
        messages.ros_available.cache_clear()
        monkeypatch.setenv(messages.BACKEND_ENV, "bogus")
        with pytest.raises(ConfigError, match="IKT_ROS_BACKEND"):
            messages.ros_available()
    finally:
        messages.ros_available.cache_clear()


def test_new_message_defaults_and_sequences() -> None:
    response = messages.new_message(messages.get_service("ikt_ros_msgs/srv/PredictProperties",
                                                         "offline").Response)
    assert response.success is False and response.message == ""
    assert response.prediction.properties == [] and response.prediction.trial == 0
    joint = messages.new_message(messages.get_message("sensor_msgs/msg/JointState", "offline"))
    assert joint.effort.dtype == np.float64 and joint.effort.size == 0 and joint.name == []
    cls = messages.get_message("ikt_ros_msgs/msg/ModalityFeatures", "offline")
    seq = messages.primitive_sequence(cls, [[1, 2], [3, 4]], "uint32")
    assert seq.dtype == np.uint32 and seq.tolist() == [1, 2, 3, 4]


# -- parameters files -----------------------------------------------------------------------------


def test_params_file(tmp_path: Path) -> None:
    path = tmp_path / "params.yaml"
    path.write_text(
        "/**:\n  ros__parameters:\n    greeting: all\n    rate: 2.0\n"
        "talker:\n  ros__parameters:\n    greeting: mine\n    nested:\n      depth: 3\n"
        "/ns:\n  other:\n    ros__parameters:\n      greeting: namespaced\n",
        encoding="utf-8")
    entries = load_params_file(path)
    assert parameters_for("/talker", entries) == {"greeting": "mine", "rate": 2.0,
                                                  "nested.depth": 3}
    assert parameters_for("/listener", entries) == {"greeting": "all", "rate": 2.0}
    assert parameters_for("/ns/other", entries)["greeting"] == "namespaced"


@pytest.mark.parametrize(
    ("pattern", "fqn", "expected"),
    [("/**", "/a/b", True), ("/*", "/a", True), ("/*", "/a/b", False), ("a", "/a", True),
     ("/**/a", "/x/y/a", True), ("/**/a", "/a", True), ("/ns/*", "/ns/a", True),
     ("b", "/a", False)],
)
def test_node_patterns(pattern: str, fqn: str, expected: bool) -> None:
    assert node_matches(pattern, fqn) is expected


def test_parameter_types_follow_rclpy() -> None:
    assert check_value("rate", 1.0, 2.5, "here") == 2.5
    with pytest.raises(ConfigError, match="decimal point"):
        check_value("rate", 1.0, 2, "here")
    with pytest.raises(ConfigError, match="bool"):
        check_value("loop", False, "yes", "here")
    assert check_value("names", ["a"], ["b", "c"], "here") == ["b", "c"]


def test_bad_params_file(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("talker:\n  ros__parameters:\n    greeting: [1, a]\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="greeting"):
        load_params_file(path)
    with pytest.raises(ConfigError, match="not found"):
        load_params_file(tmp_path / "missing.yaml")


# -- the host -------------------------------------------------------------------------------------


def test_node_definitions_need_a_host() -> None:
    with pytest.raises(TypeError, match="node definition"):
        Talker()
    assert issubclass(bind(Talker, OfflineNode), OfflineNode)
    assert bind(Talker, OfflineNode) is bind(Talker, OfflineNode)


def test_names_resolve_as_in_ros() -> None:
    assert resolve_name("chatter", "/", "n") == "/chatter"
    assert resolve_name("chatter", "/ns", "n") == "/ns/chatter"
    assert resolve_name("~/out", "/ns", "n") == "/ns/n/out"
    assert resolve_name("/abs//x", "/ns", "n") == "/abs/x"


def test_delivery_in_order_with_parameters(tmp_path: Path, caplog: pytest.LogCaptureFixture
                                           ) -> None:
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    greeting: hi\n    only_some_nodes: 1\n"
                    "talker:\n  ros__parameters:\n    typo_param: 1\n", encoding="utf-8")
    host = OfflineHost(params_files=[path], parameters={"talker": {"rate": 3.0}})
    with caplog.at_level(logging.WARNING):
        talker = host.add_node(Talker)
    assert "typo_param" in caplog.text  # named for this node: worth a warning
    assert "only_some_nodes" not in caplog.text  # wildcards may carry others' parameters
    listener = host.add_node(Listener)
    assert (talker.greeting, talker.rate) == ("hi", 3.0)
    for word in ("a", "b", "c"):
        talker.say(word)
    assert host.spin_until_idle() == 3
    assert listener.heard == ["a", "b", "c"]
    assert talker.pub.get_subscription_count() == 1


def test_wrong_parameter_type_is_refused(tmp_path: Path) -> None:
    host = OfflineHost(parameters={"talker": {"rate": 3}})
    with pytest.raises(ConfigError, match="decimal point"):
        host.add_node(Talker)


def test_bounded_queues_drop_oldest() -> None:
    host = OfflineHost()
    talker = host.add_node(Talker)
    listener = host.add_node(Listener, parameters={"depth": 2})
    for i in range(5):
        talker.say(str(i))
    host.spin_until_idle()
    assert listener.heard == ["3", "4"]
    assert host.dropped[("/chatter", "listener")] == 3


def test_incompatible_qos_does_not_connect(caplog: pytest.LogCaptureFixture) -> None:
    host = OfflineHost()
    talker = host.add_node(Talker, parameters={"qos": "best_effort"})
    listener = host.add_node(Listener)  # reliable
    with caplog.at_level(logging.WARNING):
        talker.say("lost")
        host.spin_until_idle()
    assert listener.heard == []
    assert "reliable" in caplog.text and "do not connect" in caplog.text


def test_transient_local_reaches_late_subscribers() -> None:
    host = OfflineHost()
    talker = host.add_node(Talker, parameters={"qos": "latched"})
    for word in ("x", "y", "z"):
        talker.say(word)
    listener = host.add_node(Listener, parameters={"qos": "latched"})
    host.spin_until_idle()
    assert listener.heard == ["y", "z"]  # the publisher keeps its last 2


def test_sim_clock_and_timers() -> None:
    host = OfflineHost(wall_start_ns=123)
    clock = host.add_node(Clocker)
    listener = host.add_node(Listener, parameters={"use_sim_time": True})
    assert listener.get_clock().now().nanoseconds == 0
    assert clock.get_clock().now().nanoseconds == 123  # the wall clock
    start = 1_000_000_000_000
    for k in range(1, 4):
        clock.tick(start + k * 400_000_000)  # 0.4 s steps; the timer's period is 0.5 s
        host.spin_until_idle()
    assert listener.get_clock().now().nanoseconds == start + 1_200_000_000
    # due on the 0.5 s grid from its creation at time 0 (missed periods are skipped, as rcl does)
    assert listener.ticks == [start + 400_000_000, start + 800_000_000, start + 1_200_000_000]
    clock.tick(start)  # time jumps back: timer periods restart from there
    host.spin_until_idle()
    clock.tick(start + 500_000_000)
    host.spin_until_idle()
    assert listener.ticks[-1] == start + 500_000_000


def test_run_advances_wall_timers_until_done() -> None:
    class Counter(NodeBase):
        NODE_NAME = "counter"

        def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
            super().__init__(node_name, **kwargs)
            self.count = 0
            self.create_timer(0.25, self._tick)

        def _tick(self) -> None:
            self.count += 1
            self.done = self.count == 8

    host = OfflineHost()
    counter = host.add_node(Counter)
    host.run()
    assert counter.count == 8
    assert host.wall_ns == 2_000_000_000


def test_services_and_parameter_callbacks() -> None:
    host = OfflineHost()
    host.add_node(Listener)
    srv = messages.get_service("ikt_ros_msgs/srv/PredictProperties", "offline")
    request = messages.new_message(srv.Request)
    request.behavior = "shake"
    response = host.call_service("echo", request)
    assert response.success and response.message == "SHAKE"
    with pytest.raises(ConfigError, match="no service /nope"):
        host.call_service("/nope", request)
    (ok,) = host.set_parameters("listener", {"limit": 5})
    assert ok.successful and host.node("listener").get_parameter("limit").value == 5
    (refused,) = host.set_parameters("listener", {"limit": 50})
    assert not refused.successful and "<= 10" in refused.reason
    assert host.node("listener").get_parameter("limit").value == 5
    (wrong,) = host.set_parameters("listener", {"limit": "many"})
    assert not wrong.successful and "integer" in wrong.reason
    (undeclared,) = host.set_parameters("listener", {"nope": 1})
    assert not undeclared.successful


def test_duplicate_names_are_refused() -> None:
    host = OfflineHost()
    host.add_node(Talker)
    with pytest.raises(ConfigError, match="exists already"):
        host.add_node(Talker)
    other = host.add_node(Talker, name="talker2", namespace="/robot")
    assert other.get_fully_qualified_name() == "/robot/talker2"
    assert other.pub.topic == "/robot/chatter"


# -- health ---------------------------------------------------------------------------------------


def test_guard_counts_and_rate_limits(caplog: pytest.LogCaptureFixture) -> None:
    host = OfflineHost()
    node = host.add_node(Talker)
    health = NodeHealth(node, hardware_id="toy", period_s=0)

    def bad(msg: Any) -> None:
        raise MessageError(f"bad value {msg}")

    def buggy(msg: Any) -> None:
        raise ZeroDivisionError("oops")

    guarded, crashing = health.guard("/in", bad), health.guard("/in", buggy)
    with caplog.at_level(logging.WARNING):
        for i in range(5):
            guarded(i)
        crashing(0)
    assert health.rejected_by_topic() == {
        "/in": {"MessageError": 5, "internal:ZeroDivisionError": 1}}
    assert health.received["/in"] == 6
    assert caplog.text.count("rejected (MessageError)") == 1  # rate limited
    assert "ZeroDivisionError" in caplog.text and "Traceback" in caplog.text
    report = health.publish()
    (status,) = report.status
    assert status.level == status.WARN and status.hardware_id == "toy"
    values = {kv.key: kv.value for kv in status.values}
    assert values["rejected /in MessageError"] == "5"
    assert health.publish().status[0].level == status.OK  # nothing new since the last report
    health.set_error("no bundle")
    assert health.publish().status[0].level == status.ERROR


def test_guarded_service_answers_failures() -> None:
    host = OfflineHost()
    node = host.add_node(Talker)
    health = NodeHealth(node, period_s=0)
    srv = messages.get_service("ikt_ros_msgs/srv/PredictProperties", "offline")

    def failing(request: Any, response: Any) -> Any:
        raise KeyError("x")

    response = health.guard("service:x", failing)(messages.new_message(srv.Request),
                                                  messages.new_message(srv.Response))
    assert response.success is False and "KeyError" in response.message


def test_diagnostics_timer_on_the_wall_clock() -> None:
    # Issue 12 item 9: under use_sim_time a paused or finished replay stops /clock; diagnostics
    # run on the steady clock and go on (rclpy: create_timer(..., clock=STEADY_TIME)).
    host = OfflineHost()
    clock = host.add_node(Clocker)
    node = host.add_node(Talker, parameters={"use_sim_time": True})
    health = NodeHealth(node, period_s=1.0)
    for t in (10**9, 2 * 10**9, 3 * 10**9):
        clock.tick(t)
        host.spin_until_idle()
    assert health.reports == 0  # the sim clock does not drive them
    host.wall_ns = 0
    host._fire_due(sim=False)
    host.wall_ns = 3 * 10**9
    host._fire_due(sim=False)
    assert health.reports == 1  # missed periods are skipped, as rcl timers do
    host.run()  # only a steady (diagnostics) timer is left: it does not keep the host running


# -- ikt_ros_msgs <-> records ---------------------------------------------------------------------


def test_trial_features_round_trip() -> None:
    from ikt_ros.config import load_profile

    config = load_profile("ur5").features
    rng = np.random.default_rng(0)
    vectors = {m: rng.normal(size=d) for m, d in config.dims().items()}
    record = TrialFeatures(robot="ur5", behavior="shake", object_label="x", trial=3,
                           start_ns=10, end_ns=2_000_000_010, features=vectors)
    msg = trial_features_msg(record, config)
    assert convert.header_ns(msg) == 2_000_000_010
    shapes = {m.name: list(m.shape) for m in msg.modalities}
    assert shapes == {"audio": [10, 10], "effort": [10, 6], "force": [10, 3]}
    back = trial_features_from_msg(msg)
    assert back.config_hash == config.config_hash()
    assert back.methods["audio"] == "logmel-histogram"
    for m, v in vectors.items():
        np.testing.assert_allclose(back.features.features[m], v, rtol=1e-6, atol=1e-6)

    msg.modalities[0].data = msg.modalities[0].data[:-1]
    with pytest.raises(MessageError, match=r"shape \[10, 10\] holds 100 values, data has 99"):
        trial_features_from_msg(msg)
    msg.modalities[0].data = np.full(100, np.nan, dtype=np.float32)
    with pytest.raises(MessageError, match="NaN"):
        trial_features_from_msg(msg)
    msg.modalities[0].name = "effort"
    msg.modalities[0].data = np.zeros(100, dtype=np.float32)
    with pytest.raises(MessageError, match="listed twice"):
        trial_features_from_msg(msg)


def test_prediction_round_trip() -> None:
    from ikt_ros.records import Prediction, PropertyEstimate

    estimate = PropertyEstimate(label="50g", probability=0.4, classes=("22g", "50g"),
                                probabilities=(0.6, 0.4), low_confidence=True)
    pred = Prediction(robot="ur5", behavior="drop", trial=1, object_label="",
                      stamp_ns=5_000_000_001, contexts=("drop-audio",),
                      properties={"weight": estimate})
    msg = prediction_msg(pred)
    assert msg.low_confidence is True
    back = prediction_from_msg(msg)
    assert back.stamp_ns == pred.stamp_ns and back.properties["weight"].label == "50g"
    data = prediction_to_dict(back)
    assert data["object"] is None and data["predictions"]["weight"]["classes"] == ["22g", "50g"]
    assert data["predictions"]["weight"]["probabilities"] == pytest.approx([0.6, 0.4], abs=1e-6)
