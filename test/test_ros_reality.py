"""Issue 12 offline: the contracts the nodes rely on under ROS 2, held by the offline host.

Each test names the item of issue 12 it covers. The rclpy side of the same contracts (exit codes
through ``spin``, flush on SIGINT, the QoS event callback) is in test_nodes_rclpy_glue.py; the
nodes under real rclpy in test_rclpy_integration.py (skipped without ROS 2). Where a contract
comes from rclpy's sources the file is named (github.com/ros2/rclpy, branch jazzy).
"""

from __future__ import annotations

import ast
import re
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pytest
import test_nodes_support as support

from ikt_ros.errors import ConfigError
from ikt_ros.io import convert
from ikt_ros.io.bags import BagReader, BagWriter
from ikt_ros.nodes.bag_replay import BagReplay
from ikt_ros.nodes.feature_extractor import FeatureExtractor
from ikt_ros.nodes.transfer_node import TransferNode
from ikt_ros.records import AudioFormat
from ikt_ros.runtime.node import NodeBase
from ikt_ros.runtime.offline import OfflineHost
from ikt_ros.runtime.params import Parameter
from ikt_ros.runtime.qos import latched, reliable

REPO = Path(__file__).resolve().parents[1]
NS = 1_000_000_000
UR5 = support.profile()


@pytest.fixture(scope="session")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.sim_bag(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="session")
def bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.synthetic_bundle(tmp_path_factory.getbasetemp())


@pytest.fixture(scope="session")
def other_bundle_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.synthetic_bundle(tmp_path_factory.getbasetemp(), "bundle-other", seed=1,
                                    behaviors=("shake",))


class Predictions(NodeBase):
    """Keeps the PropertyPredictions it receives."""

    NODE_NAME = "predictions"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.predictions: list[Any] = []
        self.create_subscription(self.get_message("ikt_ros_msgs/msg/PropertyPrediction"),
                                 "/ikt/predictions", self.predictions.append, reliable(100))


class CaptureDriver(NodeBase):
    """Publishes as audio_common's audio_capture does: AudioInfo reliable, volatile, depth 1
    (audio_capture_node.cpp, ros2 branch: ``create_publisher<AudioInfo>("audio_info", 1)``)
    and S16LE audio."""

    NODE_NAME = "audio_capture_node"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.info = self.create_publisher(self.get_message("audio_common_msgs/msg/AudioInfo"),
                                          UR5.topics.audio_info, reliable(1))
        self.audio = self.create_publisher(
            self.get_message("audio_common_msgs/msg/AudioDataStamped"), UR5.topics.audio,
            reliable(10))

    def send_info(self) -> None:
        self.info.publish(convert.audio_info_msg(AudioFormat(1, 16000, "S16LE", "wave"),
                                                 lookup=self.get_message))

    def send_audio(self, t_ns: int) -> None:
        self.audio.publish(convert.audio_msg(bytes(640), t_ns, lookup=self.get_message))


def _copy(src: Path, dst: Path, *, extra: Sequence[tuple[str, str, int, Any]] = (),
          until_ns: int | None = None) -> Path:
    """``src`` up to log time ``until_ns``, plus ``extra`` (topic, type, t_ns, msg) messages."""
    with BagReader(src) as reader, BagWriter(dst, "mcap") as writer:
        for topic, info in reader.topics.items():
            writer.add_topic(topic, info.msgtype)
        for topic, msgtype in {(e[0], e[1]) for e in extra}:
            writer.add_topic(topic, msgtype)
        for m in reader.messages():
            if until_ns is None or m.t_ns <= until_ns:
                writer.write(m.topic, m.t_ns, m.msg)
        for topic, _, t_ns, msg in extra:
            writer.write(topic, t_ns, msg)
    return dst


def _status(node: Any) -> tuple[int, str, dict[str, str]]:
    (status,) = node.health.publish().status
    return int(status.level), str(status.message), {kv.key: kv.value for kv in status.values}


def _pipeline(bag: Path, bundle: Path, **replay: Any) -> tuple[OfflineHost, Any, Any, Any]:
    host = OfflineHost(parameters={
        "bag_replay": {"bag_path": str(bag), "rate": 0.0, **replay},
        "feature_extractor": {"use_sim_time": True},
        "transfer_node": {"bundle_path": str(bundle), "use_sim_time": True},
    })
    extractor = host.add_node(FeatureExtractor)
    host.add_node(TransferNode)
    probe = host.add_node(Predictions)
    player = host.add_node(BagReplay)
    return host, extractor, probe, player


# -- item 1: defaults that connect to the common drivers -----------------------------------------


def test_default_durability_connects_to_a_volatile_audio_info_publisher() -> None:
    host = OfflineHost(parameters={"feature_extractor": {"diagnostics_period_s": 0.0}})
    node = host.add_node(FeatureExtractor)
    driver = host.add_node(CaptureDriver)
    driver.send_info()
    driver.send_audio(NS)
    host.spin_until_idle()
    assert node.decoder is not None
    assert node.health.total_rejected() == 0
    assert not any(k.startswith("incompatible QoS") for k in node.health.counters)


def test_transient_local_audio_info_is_incompatible_and_says_so() -> None:
    host = OfflineHost(parameters={"feature_extractor": {
        "diagnostics_period_s": 0.0, "audio_info_durability": "transient_local"}})
    node = host.add_node(FeatureExtractor)
    driver = host.add_node(CaptureDriver)
    driver.send_info()  # never reaches the node: transient local does not match volatile
    for k in range(5):  # 4 s of audio (stamps), no AudioInfo
        driver.send_audio(NS + k * NS)
        host.spin_until_idle()
    assert node.decoder is None
    level, message, values = _status(node)
    assert level == 1  # WARN
    assert f"incompatible QoS {UR5.topics.audio_info}" in values
    assert f"audio on {UR5.topics.audio} for 4.0 s without an AudioInfo" in message
    assert "audio_info_durability:=volatile" in message
    assert values[f"rejected {UR5.topics.audio} no_audio_info"] == "5"


def test_audio_without_audio_info_warns_after_the_timeout_only() -> None:
    host = OfflineHost(parameters={"feature_extractor": {"diagnostics_period_s": 0.0}})
    node = host.add_node(FeatureExtractor)
    driver = host.add_node(CaptureDriver)
    for k in range(3):  # 2 s: under audio_info_timeout_s (3 s)
        driver.send_audio(NS + k * NS)
    host.spin_until_idle()
    assert node._audio_info_warning() is None
    driver.send_audio(5 * NS)
    host.spin_until_idle()
    warning = node._audio_info_warning()
    assert warning is not None and UR5.topics.audio_info in warning
    driver.send_info()  # AudioInfo arrives: the standing warning goes
    host.spin_until_idle()
    assert node._audio_info_warning() is None


def test_volatile_subscription_matches_transient_local_but_not_the_reverse() -> None:
    """The matching rules the defaults rely on, as DDS applies them."""

    class Pair(NodeBase):
        NODE_NAME = "pair"

        def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
            super().__init__(node_name, **kwargs)
            self.events: list[tuple[str, str]] = []
            self.qos_listener = lambda topic, detail: self.events.append((topic, detail))
            cls = self.get_message("std_msgs/msg/String")
            self.latched_pub = self.create_publisher(cls, "/a", latched(1))
            self.volatile_pub = self.create_publisher(cls, "/b", reliable(1))
            self.got: dict[str, list[Any]] = {"/a": [], "/b": []}
            self.create_subscription(cls, "/a", self.got["/a"].append, reliable(1))
            self.create_subscription(cls, "/b", self.got["/b"].append, latched(1))

    host = OfflineHost()
    node = host.add_node(Pair)
    events = node.events
    cls = node.get_message("std_msgs/msg/String")
    node.latched_pub.publish(cls(data="x"))
    node.volatile_pub.publish(cls(data="y"))
    host.spin_until_idle()
    assert [m.data for m in node.got["/a"]] == ["x"] and node.got["/b"] == []
    assert {t for t, _ in events} == {"/b"}  # both endpoints were told (publisher, subscriber)
    assert len(events) == 2


# -- item 3: start-up race, recorded /clock ------------------------------------------------------


def test_replay_waits_for_its_subscribers(bag: Path, bundle_dir: Path) -> None:
    wait = ",".join([UR5.topics.joint_states, UR5.topics.wrench, UR5.topics.events,
                     "/ikt/trial_features"])
    host = OfflineHost(parameters={
        "bag_replay": {"bag_path": str(bag), "rate": 0.0, "wait_for_subscribers": True,
                       "wait_topics": wait, "start_delay_s": 0.2},
        "feature_extractor": {"use_sim_time": True},
        "transfer_node": {"bundle_path": str(bundle_dir), "use_sim_time": True},
    })
    player = host.add_node(BagReplay)  # first, as a launch may start it
    host.run(until=lambda: host.wall_ns > 2 * NS)
    assert not player.started and not player.finished
    assert sum(host.published[t] for t in player.publishers_) == 0  # nothing lost to nobody
    host.add_node(FeatureExtractor)
    assert not player._ready(host.wall_ns)  # the transfer node is still missing
    host.add_node(TransferNode)
    probe = host.add_node(Predictions)
    host.run()
    assert player.started and player.finished
    assert len(probe.predictions) == len(support.events_of(bag)) // 2


def test_replay_fails_loudly_when_nobody_subscribes(bag: Path) -> None:
    host = OfflineHost(parameters={"bag_replay": {
        "bag_path": str(bag), "wait_for_subscribers": True, "wait_timeout_s": 1.0,
        "wait_topics": f"{UR5.topics.joint_states},/ikt/trial_features"}})
    player = host.add_node(BagReplay)
    host.run()  # the node fails and is done: run returns
    assert isinstance(player.failure, ConfigError) and player.failure.exit_code == 2
    assert UR5.topics.joint_states in player.error and "/ikt/trial_features" in player.error
    assert "wait_for_subscribers:=false" in player.error
    assert 1 * NS <= host.wall_ns < 2 * NS
    assert sum(host.published[t] for t in player.publishers_) == 0


def test_start_delay_holds_playback(bag: Path) -> None:
    host = OfflineHost(parameters={"bag_replay": {"bag_path": str(bag), "rate": 0.0,
                                                  "start_delay_s": 1.5}})
    player = host.add_node(BagReplay)
    topic = UR5.topics.joint_states
    host.run(until=lambda: host.published[topic] > 0)
    assert host.wall_ns >= 1.5 * NS and player.started


def test_a_recorded_clock_is_not_republished(tmp_path: Path, bag: Path) -> None:
    clock_cls = support.schemas.msg_class("rosgraph_msgs/msg/Clock")
    start = support.events_of(bag)[0].t_ns
    stamps = [42 * NS + k for k in range(5)]  # what a recorded clock would jump to
    recorded = [("/clock", "rosgraph_msgs/msg/Clock", start + k * NS,
                 clock_cls(clock=convert.time_msg(t))) for k, t in enumerate(stamps)]
    with_clock = _copy(bag, tmp_path / "with-clock", extra=recorded)
    seen: list[int] = []

    class ClockProbe(NodeBase):
        NODE_NAME = "clock_probe"

        def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
            super().__init__(node_name, **kwargs)
            self.create_subscription(clock_cls, "/clock",
                                     lambda m: seen.append(convert.stamp_to_ns(m.clock, "c")),
                                     reliable(100))

    host = OfflineHost(parameters={"bag_replay": {"bag_path": str(with_clock), "rate": 0.0}})
    host.add_node(ClockProbe)
    player = host.add_node(BagReplay)
    host.run()
    assert seen and not set(seen) & set(stamps)  # only bag_replay's own clock
    assert seen == sorted(seen)
    assert player.health.counters[
        "skipped /clock (recorded; bag_replay publishes its own)"] == 5


# -- item 4: two-phase parameters ----------------------------------------------------------------


class TwoPhase(NodeBase):
    """Records what its on-set and post-set callbacks see."""

    NODE_NAME = "two_phase"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.declare_parameter("a", 1)
        self.declare_parameter("b", 1.0)
        self.seen: list[tuple[str, list[str]]] = []
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(
            lambda ps: self.seen.append(("post", [p.name for p in ps])))

    def _validate(self, params: list[Any]) -> Any:
        self.seen.append(("on", [p.name for p in params]))
        ok = all(not (p.name == "b" and p.value > 1.5) for p in params)
        return self.get_message("rcl_interfaces/msg/SetParametersResult")(
            successful=ok, reason="" if ok else "b too large")


def test_offline_host_runs_rclpy_two_phase_contract() -> None:
    """rclpy/rclpy/node.py (jazzy) ``_set_parameters_atomically_common``: on-set callbacks
    see the whole list; nothing is stored and no post-set callback runs when one refuses."""
    host = OfflineHost()
    node = host.add_node(TwoPhase)
    refused = host.set_parameters_atomically("two_phase", {"a": 5, "b": 2.0})
    assert not refused.successful and refused.reason == "b too large"
    assert node.get_parameter("a").value == 1  # atomic: a was not set either
    assert node.seen == [("on", ["a", "b"])]
    node.seen.clear()
    taken = host.set_parameters_atomically("two_phase", {"a": 5, "b": 1.25})
    assert taken.successful and node.get_parameter("a").value == 5
    assert node.seen == [("on", ["a", "b"]), ("post", ["a", "b"])]
    node.seen.clear()
    results = host.set_parameters("two_phase", {"a": 6, "b": 3.0})  # one at a time
    assert [r.successful for r in results] == [True, False]
    assert node.get_parameter("a").value == 6
    assert node.seen == [("on", ["a"]), ("post", ["a"]), ("on", ["b"])]


def test_transfer_node_does_not_switch_bundles_in_a_refused_set(
        bundle_dir: Path, other_bundle_dir: Path) -> None:
    host = OfflineHost(parameters={"transfer_node": {"bundle_path": str(bundle_dir),
                                                     "diagnostics_period_s": 0.0}})
    node = host.add_node(TransferNode)
    before = node.bundle
    refused = host.set_parameters_atomically(
        "transfer_node", {"bundle_path": str(other_bundle_dir), "confidence_threshold": 2.0})
    assert not refused.successful and "confidence_threshold" in refused.reason
    assert node.bundle is before and node.threshold == 0.5
    assert node.get_parameter("bundle_path").value == str(bundle_dir)
    taken = host.set_parameters_atomically(
        "transfer_node", {"bundle_path": str(other_bundle_dir), "confidence_threshold": 0.7})
    assert taken.successful and node.bundle is not before and node.threshold == 0.7
    assert str(node.bundle.path) == str(other_bundle_dir) or node.bundle.path == other_bundle_dir


@pytest.mark.parametrize("node_class", [TransferNode, FeatureExtractor, BagReplay])
def test_parameters_the_node_does_not_own_are_not_refused(node_class: type[Any],
                                                          bag: Path) -> None:
    host = OfflineHost(parameters={"bag_replay": {"bag_path": str(bag)}})
    node = host.add_node(node_class)
    # rclpy declares its own (e.g. start_type_description_service in Jazzy, QoS overrides)
    node.declare_parameter("start_type_description_service", True)
    (own,) = node.set_parameters([Parameter("start_type_description_service", False)])
    assert own.successful, own.reason
    fixed = {"TransferNode": "features_topic", "FeatureExtractor": "robot_profile",
             "BagReplay": "bag_path"}[node_class.__name__]
    (refused,) = node.set_parameters([Parameter(fixed, "x")])
    assert not refused.successful and "restart" in refused.reason


def test_bag_replay_rate_is_applied_after_validation(bag: Path) -> None:
    host = OfflineHost(parameters={"bag_replay": {"bag_path": str(bag)}})
    node = host.add_node(BagReplay)
    refused = host.set_parameters_atomically("bag_replay", {"rate": 4.0, "loop": True})
    assert not refused.successful and node.rate == 1.0
    (bad,) = host.set_parameters("bag_replay", {"rate": -1.0})
    assert not bad.successful and node.rate == 1.0
    (ok,) = host.set_parameters("bag_replay", {"rate": 4.0})
    assert ok.successful and node.rate == 4.0


# -- item 5: end of stream ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def cut_bag(bag: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The simulated bag cut right after its last END event (no sensor data after it)."""
    last_end = support.events_of(bag)[-1].t_ns
    return _copy(bag, tmp_path_factory.mktemp("cut") / "bag", until_ns=last_end)


@pytest.mark.parametrize("marker", [True, False], ids=["end-marker", "no-marker"])
def test_end_of_bag_marker_flushes_the_last_trial(cut_bag: Path, bundle_dir: Path,
                                                  marker: bool) -> None:
    # The bag ends at the last END and tail_s is 0: /clock stops there, as when a launch shuts
    # down at once. The last END is within the reorder window of the newest stamp, so only the
    # marker gets that trial out (no host.flush(): rclpy has none at a bag's end).
    bag = cut_bag
    extra = {} if marker else {"end_of_stream_topic": ""}
    host, extractor, probe, player = _pipeline(bag, bundle_dir, tail_s=0.0, **extra)
    host.run()
    trials = len(support.events_of(bag)) // 2
    if marker:
        assert len(probe.predictions) == trials
        assert extractor.health.counters["end-of-stream markers"] == 1
        assert player.health.counters["end-of-stream markers sent"] == 1
    else:
        assert len(probe.predictions) == trials - 1  # what happened before issue 12


def test_looping_replay_flushes_every_pass(bag: Path, bundle_dir: Path) -> None:
    host, extractor, probe, player = _pipeline(bag, bundle_dir, loop=True)
    host.run(until=lambda: player.loops >= 2)
    host.spin_until_idle()
    trials = len(support.events_of(bag)) // 2
    assert extractor.health.counters["end-of-stream markers"] == 2
    assert extractor.health.counters["time jumps"] == 0  # flushed before the clock jumped
    assert len(probe.predictions) == 2 * trials


# -- item 9: diagnostics on the wall clock ------------------------------------------------------


def test_diagnostics_go_on_after_the_bag_ends(bag: Path, bundle_dir: Path) -> None:
    host, extractor, _, player = _pipeline(bag, bundle_dir)
    host.run()
    assert player.finished
    sim_at_end, reports = host.sim_ns, extractor.health.reports
    assert reports > 0
    host.wall_ns += 5 * NS  # wall time passes, /clock does not
    host._fire_due(sim=False)
    assert host.sim_ns == sim_at_end
    assert extractor.health.reports == reports + 1


# -- item 7: package.xml ------------------------------------------------------------------------


def _ros_packages_used() -> set[str]:
    """ROS packages the nodes, runtime and launch files import or look up by name."""
    names: set[str] = set()
    sources = [*(REPO / "ikt_ros" / "nodes").glob("*.py"),
               *(REPO / "ikt_ros" / "runtime").glob("*.py"),
               REPO / "ikt_ros" / "io" / "convert.py",
               *(REPO / "launch").glob("*.launch.py")]
    ros_modules = {"rclpy", "rosidl_runtime_py", "ament_index_python", "launch", "launch_ros"}
    for path in sources:
        text = path.read_text(encoding="utf-8")
        names |= set(re.findall(r"\"([a-z_]+)/(?:msg|srv)/[A-Z]\w*\"", text))
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, ast.ImportFrom) and node.module:
                top = node.module.split(".")[0]
            elif isinstance(node, ast.Import):
                top = node.names[0].name.split(".")[0]
            else:
                continue
            if top in ros_modules:
                names.add(top)
    return names


def test_package_xml_declares_every_ros_dependency() -> None:
    root = ET.parse(REPO / "package.xml").getroot()
    exec_depends = {e.text for e in root.iter("exec_depend")}
    used = _ros_packages_used()
    assert {"rclpy", "rosidl_runtime_py", "ament_index_python", "audio_common_msgs",
            "rcl_interfaces", "std_msgs"} <= used  # the scan finds them
    assert used <= exec_depends, f"undeclared: {sorted(used - exec_depends)}"
    test_depends = {e.text for e in root.iter("test_depend")}
    tests = " ".join(p.read_text(encoding="utf-8") for p in (REPO / "test").glob("*.py"))
    for dep in test_depends - {"python3-pytest"}:
        assert dep in tests, f"test_depend {dep} is used by no test"


def test_nodes_yaml_files_use_volatile_defaults() -> None:
    for name in ("ur5_nodes.yaml", "baxter_nodes.yaml"):
        text = (REPO / "config" / name).read_text(encoding="utf-8")
        assert "audio_info_durability: volatile" in text and "events_durability: volatile" in text


def test_predictions_are_unchanged_by_the_steady_diagnostics(bag: Path,
                                                             bundle_dir: Path) -> None:
    """Diagnostics firing on the wall clock must not change what the pipeline computes."""
    results = []
    for period in (0.0, 0.05):
        host = OfflineHost(parameters={
            "bag_replay": {"bag_path": str(bag), "rate": 0.0, "diagnostics_period_s": period},
            "feature_extractor": {"use_sim_time": True, "diagnostics_period_s": period},
            "transfer_node": {"bundle_path": str(bundle_dir), "use_sim_time": True,
                              "diagnostics_period_s": period},
        })
        host.add_node(FeatureExtractor)
        host.add_node(TransferNode)
        probe = host.add_node(Predictions)
        host.add_node(BagReplay)
        host.run()
        results.append([repr(m) for m in probe.predictions])
        assert host.published["/diagnostics"] > (0 if period else -1)
    assert results[0] == results[1] and results[0]
