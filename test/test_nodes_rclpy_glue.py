"""The rclpy glue against a stand-in rclpy (the real one cannot be installed here).

The stand-in's ``Node`` is an offline node that insists on rclpy-style ``QoSProfile`` arguments,
and ``rosidl_runtime_py.utilities`` hands out the offline classes. That checks what the glue
itself does: the class binding (definition, extras, Node), QosSpec -> QoSProfile, the lookups
through rosidl, raw (CDR bytes) publishing by bag_replay, the spin loop ending when the node is
done, clean shutdown, and start-up errors as one line with the error's exit code. Whether real
rclpy behaves like the stand-in is what the ros2 GitHub workflow is for.
"""

from __future__ import annotations

import enum
import sys
import types
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
import test_nodes_support as support

from ikt_ros.errors import ConfigError
from ikt_ros.io import convert
from ikt_ros.io.bags import BagReader
from ikt_ros.nodes.bag_replay import BagReplay
from ikt_ros.nodes.feature_extractor import FeatureExtractor
from ikt_ros.runtime import messages, rclpy_host
from ikt_ros.runtime.offline import OfflineHost
from ikt_ros.runtime.offline_node import OfflineNode
from ikt_ros.runtime.params import ParamRange
from ikt_ros.runtime.qos import QosSpec, latched, sensor_data
from ikt_ros.runtime.rclpy_host import spin, to_qos_profile


class ReliabilityPolicy(enum.Enum):
    RELIABLE = 1
    BEST_EFFORT = 2


class DurabilityPolicy(enum.Enum):
    TRANSIENT_LOCAL = 1
    VOLATILE = 2


class HistoryPolicy(enum.Enum):
    KEEP_LAST = 1


class SignalHandlerOptions(enum.Enum):
    NO = 0
    ALL = 3


class ClockType(enum.Enum):
    ROS_TIME = 1
    STEADY_TIME = 3


class Clock:
    def __init__(self, *, clock_type: ClockType = ClockType.ROS_TIME) -> None:
        self.clock_type = clock_type


class EventCallbacks:
    def __init__(self, *, incompatible_qos: Any = None) -> None:
        self.incompatible_qos = incompatible_qos


class ParameterException(Exception):
    pass


class InvalidParameterTypeException(ParameterException):
    pass


class InvalidParameterValueException(ParameterException):
    pass


class FloatingPointRange:
    def __init__(self, *, from_value: float, to_value: float, step: float) -> None:
        assert all(isinstance(v, float) for v in (from_value, to_value, step))
        self.from_value, self.to_value, self.step = from_value, to_value, step


class IntegerRange:
    def __init__(self, *, from_value: int, to_value: int, step: int) -> None:
        assert all(isinstance(v, int) and abs(v) < 2**63 for v in (from_value, to_value, step))
        self.from_value, self.to_value, self.step = from_value, to_value, step


class ParameterDescriptor:
    def __init__(self, *, floating_point_range: list[FloatingPointRange] | None = None,
                 integer_range: list[IntegerRange] | None = None) -> None:
        self.floating_point_range = floating_point_range or []
        self.integer_range = integer_range or []


class NameValidationException(Exception):
    pass


class QoSProfile:
    def __init__(self, *, history: Any, depth: int, reliability: Any, durability: Any) -> None:
        self.history, self.depth = history, depth
        self.reliability, self.durability = reliability, durability

    def spec(self) -> QosSpec:
        return QosSpec(depth=self.depth, reliable=self.reliability is ReliabilityPolicy.RELIABLE,
                       transient_local=self.durability is DurabilityPolicy.TRANSIENT_LOCAL)


class FakeRclpy:
    """The modules ``rclpy``, ``rclpy.node``, ``rclpy.qos``, ``rclpy.executors``, rosidl."""

    def __init__(self, host: OfflineHost) -> None:
        self.host = host
        self.calls: list[str] = []
        self.event_callbacks: dict[tuple[str, str], Any] = {}
        self.descriptors: dict[str, ParameterDescriptor] = {}
        self.init_error: BaseException | None = None
        fake = self

        class Node(OfflineNode):
            def __init__(self, node_name: str) -> None:
                super().__init__(node_name, host=fake.host,
                                 parameters=fake.host.node_parameters.get(node_name, {}))

            def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any, *,
                                 event_callbacks: Any = None) -> Any:
                assert isinstance(qos_profile, QoSProfile)
                fake.event_callbacks[("publisher", topic)] = event_callbacks
                return super().create_publisher(msg_type, topic, qos_profile.spec())

            def create_subscription(self, msg_type: Any, topic: str, callback: Any,
                                    qos_profile: Any, *, event_callbacks: Any = None) -> Any:
                assert isinstance(qos_profile, QoSProfile)
                fake.event_callbacks[("subscription", topic)] = event_callbacks
                return super().create_subscription(msg_type, topic, callback,
                                                   qos_profile.spec())

            def create_timer(self, timer_period_sec: float, callback: Any,
                             clock: Any = None) -> Any:
                if clock is not None and clock.clock_type is ClockType.STEADY_TIME:
                    return self._timer(timer_period_sec, callback, steady=True)
                return self._timer(timer_period_sec, callback, steady=False)

            def declare_parameter(self, name: str, value: Any,
                                  descriptor: ParameterDescriptor | None = None) -> Any:
                """rclpy checks a descriptor's range against the override at declaration."""
                if descriptor is None:
                    return super().declare_parameter(name, value)
                (limits,) = descriptor.floating_point_range or descriptor.integer_range
                assert isinstance(limits, FloatingPointRange if isinstance(value, float)
                                  else IntegerRange)
                fake.descriptors[name] = descriptor
                try:
                    return super().declare_bounded_parameter(
                        name, value, ParamRange(limits.from_value, limits.to_value))
                except ConfigError as err:
                    raise InvalidParameterValueException(str(err)) from err

            def declare_bounded_parameter(self, *args: Any) -> Any:
                raise AssertionError("the glue must declare ranges through a descriptor")

            def destroy_node(self) -> None:
                fake.calls.append("destroy_node")
                super().destroy_node()

        class Executor:
            def add_node(self, node: Any) -> None:
                fake.calls.append("add_node")

            def spin_once(self, timeout_sec: float) -> None:
                if not fake.host.spin_once():
                    fake.host._fire_wall_timers()

        self.modules = {
            "rclpy": types.SimpleNamespace(
                init=self._init, ok=lambda: True,
                try_shutdown=lambda: self.calls.append("try_shutdown")),
            "rclpy.signals": types.SimpleNamespace(SignalHandlerOptions=SignalHandlerOptions),
            "rclpy.clock": types.SimpleNamespace(Clock=Clock, ClockType=ClockType),
            "rclpy.event_handler": types.SimpleNamespace(
                SubscriptionEventCallbacks=EventCallbacks, PublisherEventCallbacks=EventCallbacks),
            "rclpy.exceptions": types.SimpleNamespace(
                ParameterException=ParameterException,
                InvalidParameterTypeException=InvalidParameterTypeException,
                InvalidParameterValueException=InvalidParameterValueException,
                NameValidationException=NameValidationException),
            "rclpy.node": types.SimpleNamespace(Node=Node),
            "rclpy.qos": types.SimpleNamespace(
                QoSProfile=QoSProfile, ReliabilityPolicy=ReliabilityPolicy,
                DurabilityPolicy=DurabilityPolicy, HistoryPolicy=HistoryPolicy,
                qos_policy_name_from_kind=lambda kind: str(kind)),
            "rclpy.executors": types.SimpleNamespace(
                SingleThreadedExecutor=Executor, ExternalShutdownException=RuntimeError),
            "rcl_interfaces": types.SimpleNamespace(),
            "rcl_interfaces.msg": types.SimpleNamespace(
                FloatingPointRange=FloatingPointRange, IntegerRange=IntegerRange,
                ParameterDescriptor=ParameterDescriptor),
            "rosidl_runtime_py": types.SimpleNamespace(),
            "rosidl_runtime_py.utilities": types.SimpleNamespace(
                get_message=lambda name: messages.get_message(name, "offline"),
                get_service=lambda name: messages.get_service(name, "offline")),
        }
        self.modules["rosidl_runtime_py"].utilities = self.modules["rosidl_runtime_py.utilities"]
        self.modules["rclpy"].node = self.modules["rclpy.node"]

    def _init(self, args: Any = None, signal_handler_options: Any = None) -> None:
        self.calls.append(f"init {args}")
        self.signal_handler_options = signal_handler_options
        if self.init_error is not None:
            raise self.init_error


@pytest.fixture
def fake(monkeypatch: pytest.MonkeyPatch) -> Callable[[OfflineHost], FakeRclpy]:
    """Installs the stand-in modules for one test; call it with the host to use."""

    def install(host: OfflineHost) -> FakeRclpy:
        stub = FakeRclpy(host)
        for name, module in stub.modules.items():
            monkeypatch.setitem(sys.modules, name, module)
        return stub

    return install


def test_qos_profiles(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "rclpy.qos", types.SimpleNamespace(
        QoSProfile=QoSProfile, ReliabilityPolicy=ReliabilityPolicy,
        DurabilityPolicy=DurabilityPolicy, HistoryPolicy=HistoryPolicy))
    sensor = to_qos_profile(sensor_data(7))
    assert (sensor.depth, sensor.reliability, sensor.durability) == (
        7, ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
    assert to_qos_profile(latched(1)).durability is DurabilityPolicy.TRANSIENT_LOCAL
    assert to_qos_profile(10) == 10  # rclpy's own forms pass through


def test_bag_replay_spins_until_done(fake: Any, tmp_path_factory: pytest.TempPathFactory
                                     ) -> None:
    bag = support.sim_bag(tmp_path_factory.getbasetemp())
    host = OfflineHost(parameters={"bag_replay": {"bag_path": str(bag), "rate": 0.0}})
    stub = fake(host)
    spin(BagReplay, ["--ros-args"])
    node_cls = rclpy_host.node_class(BagReplay)
    assert node_cls.__mro__[1:4] == (BagReplay, BagReplay.__mro__[1], rclpy_host.RclpyExtras)
    assert stub.calls[:2] == ["init ['--ros-args']", "add_node"]
    assert stub.calls[-2:] == ["destroy_node", "try_shutdown"]
    with BagReader(bag) as reader:
        counts = {t: i.count for t, i in reader.topics.items()}
    assert host.published["/clock"] > 0
    assert {t: host.published[t] for t in counts} == counts  # raw CDR bytes, every message


def test_start_up_errors_exit_with_one_line(fake: Any, capsys: pytest.CaptureFixture[str]
                                            ) -> None:
    host = OfflineHost(parameters={"feature_extractor": {"robot_profile": "no-such-robot"}})
    stub = fake(host)
    with pytest.raises(SystemExit) as exit_info:
        spin(FeatureExtractor)
    assert exit_info.value.code == 2  # ConfigError
    assert "feature_extractor: error: robot profile 'no-such-robot'" in capsys.readouterr().err
    assert stub.calls[-1] == "try_shutdown"


# -- issue 12: exit codes, rclpy's own errors, flush on SIGINT, QoS events, signal handling ------


def test_bag_replay_that_cannot_start_exits_with_its_code(
        fake: Any, tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    host = OfflineHost(parameters={"bag_replay": {"bag_path": str(tmp_path / "missing")}})
    stub = fake(host)
    with pytest.raises(SystemExit) as exit_info:
        spin(BagReplay)
    assert exit_info.value.code == 5  # BagError, not 0 as before issue 12
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("bag_replay: error: ") and "missing" in err[-1]
    assert stub.calls[-2:] == ["destroy_node", "try_shutdown"]


def test_rclpy_parameter_errors_exit_2_with_one_line(
        fake: Any, capsys: pytest.CaptureFixture[str]) -> None:
    stub = fake(OfflineHost())
    stub.init_error = InvalidParameterTypeException(
        "Trying to set parameter 'rate' to '1' of type 'INTEGER', expecting type 'DOUBLE'")
    with pytest.raises(SystemExit) as exit_info:
        spin(BagReplay, ["--ros-args", "-p", "rate:=1"])
    assert exit_info.value.code == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("bag_replay: error: Trying to set parameter 'rate'")
    assert stub.signal_handler_options is SignalHandlerOptions.NO  # see rclpy_host docstring


def test_parameter_ranges_go_to_rclpy_as_descriptors(
        fake: Any, capsys: pytest.CaptureFixture[str], tmp_path_factory: pytest.TempPathFactory
) -> None:
    bag = support.sim_bag(tmp_path_factory.getbasetemp())
    stub = fake(OfflineHost(parameters={"bag_replay": {"bag_path": str(bag), "rate": 0.0}}))
    spin(BagReplay, ["--ros-args"])
    rate, burst = stub.descriptors["rate"], stub.descriptors["max_burst"]
    assert (rate.floating_point_range[0].from_value, rate.integer_range) == (0.0, [])
    assert (burst.integer_range[0].from_value, burst.floating_point_range) == (1, [])
    assert burst.integer_range[0].to_value == 2**63 - 1  # "no upper bound" in an int64 field

    fake(OfflineHost(parameters={"bag_replay": {"bag_path": str(bag), "rate": -1.0}}))
    with pytest.raises(SystemExit) as exit_info:
        spin(BagReplay, ["--ros-args"])
    assert exit_info.value.code == 2  # rclpy's InvalidParameterValueException
    (line,) = capsys.readouterr().err.strip().splitlines()[-1:]
    assert line.startswith("bag_replay: error: ") and "'rate' = -1.0" in line


class Keeper(OfflineNode):
    def __init__(self, host: OfflineHost) -> None:
        super().__init__("keeper", host=host)
        self.features: list[Any] = []
        self.create_subscription(self.get_message("ikt_ros_msgs/msg/TrialFeatures"),
                                 "/ikt/trial_features", self.features.append, sensor_data(10))


def test_interrupt_flushes_the_last_trial_before_destroying(fake: Any) -> None:
    host = OfflineHost(parameters={"feature_extractor": {"modalities": "effort",
                                                         "diagnostics_period_s": 0.0}})
    stub = fake(host)
    keeper = Keeper(host)
    sender = OfflineNode("sender", host=host)
    profile = support.profile()
    joints = sender.create_publisher(sender.get_message("sensor_msgs/msg/JointState"),
                                     profile.topics.joint_states, 1000)
    events = sender.create_publisher(sender.get_message("ikt_ros_msgs/msg/BehaviorEvent"),
                                     profile.topics.events, latched(10))
    from ikt_ros.records import BehaviorEventRecord, EventPhase, JointSample

    def event(t_ns: int, phase: EventPhase) -> None:
        record = BehaviorEventRecord(t_ns=t_ns, robot="ur5", behavior="shake",
                                     object_label="blue-rice-100g", trial=0, phase=phase)
        events.publish(convert.behavior_event_msg(record, lookup=sender.get_message))

    n = len(profile.joints)
    calls = {"spins": 0}
    original = stub.modules["rclpy.executors"].SingleThreadedExecutor

    class Interrupted(original):  # type: ignore[misc, valid-type]
        def spin_once(self, timeout_sec: float) -> None:
            calls["spins"] += 1
            if calls["spins"] == 1:  # the robot does one trial, then Ctrl-C
                event(10**9, EventPhase.START)
                for k in range(100):
                    t = 10**9 + k * 10_000_000
                    joints.publish(convert.joint_state_msg(
                        JointSample(t_ns=t, position=np.zeros(n), velocity=np.zeros(n),
                                    effort=np.ones(n)), profile.joints,
                        lookup=sender.get_message))
                event(2 * 10**9, EventPhase.END)
                host.spin_until_idle()
            if calls["spins"] == 2:
                assert not keeper.features  # END is within the reorder window: still held
                raise KeyboardInterrupt
            host.spin_until_idle()

    stub.modules["rclpy.executors"].SingleThreadedExecutor = Interrupted
    assert not keeper.features
    spin(FeatureExtractor)
    assert len(keeper.features) == 1  # flushed and delivered before destroy_node
    assert stub.calls[-2:] == ["destroy_node", "try_shutdown"]


def test_incompatible_qos_events_are_counted(fake: Any) -> None:
    stub = fake(OfflineHost())
    node = rclpy_host.node_class(FeatureExtractor)()
    topic = support.profile().topics.audio_info
    callbacks = stub.event_callbacks[("subscription", topic)]
    callbacks.incompatible_qos(types.SimpleNamespace(last_policy_kind="DURABILITY"))
    assert node.health.counters[f"incompatible QoS {topic}"] == 1
    (status,) = node.health.publish().status
    assert status.level == 1 and "DURABILITY" in status.message
    assert ("publisher", "/diagnostics") in stub.event_callbacks


# -- the replay launch file, against stand-in launch modules ------------------------------------


class _Action:
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self.args, self.kwargs = args, kwargs


def _launch_modules(arguments: dict[str, str]) -> dict[str, Any]:
    class LaunchConfiguration:
        def __init__(self, name: str) -> None:
            self.name = name

        def perform(self, context: Any) -> str:
            return arguments[self.name]

    actions = types.SimpleNamespace(**{n: type(n, (_Action,), {}) for n in (
        "DeclareLaunchArgument", "EmitEvent", "LogInfo", "OpaqueFunction",
        "RegisterEventHandler")})
    return {
        "launch": types.SimpleNamespace(LaunchDescription=_Action),
        "launch.actions": actions,
        "launch.event_handlers": types.SimpleNamespace(OnProcessExit=type(
            "OnProcessExit", (_Action,), {})),
        "launch.events": types.SimpleNamespace(Shutdown=type("Shutdown", (_Action,), {})),
        "launch.substitutions": types.SimpleNamespace(LaunchConfiguration=LaunchConfiguration),
        "launch_ros": types.SimpleNamespace(),
        "launch_ros.actions": types.SimpleNamespace(Node=type("Node", (_Action,), {})),
        "ament_index_python": types.SimpleNamespace(),
        "ament_index_python.packages": types.SimpleNamespace(
            get_package_share_directory=lambda name: "/nonexistent"),
    }


def test_replay_launch_waits_and_fails_loudly(monkeypatch: pytest.MonkeyPatch) -> None:
    import runpy
    from pathlib import Path

    arguments = {"robot": "ur5", "bundle": "", "params_file": "", "bag": "run1/", "rate": "1.0",
                 "loop": "false", "wait": "true", "wait_timeout": "60.0", "start_delay": "0.5"}
    for name, module in _launch_modules(arguments).items():
        monkeypatch.setitem(sys.modules, name, module)
    path = Path(__file__).resolve().parents[1] / "launch" / "replay_pipeline.launch.py"
    launch = runpy.run_path(str(path))
    entities = launch["_launch"](None)
    (player,) = [e for e in entities if getattr(e, "kwargs", {}).get("name") == "bag_replay"]
    params = player.kwargs["parameters"][-1]
    assert params["wait_for_subscribers"] is True and params["start_delay_s"] == 0.5
    profile = support.profile()
    for topic in (profile.topics.joint_states, profile.topics.events, "/ikt/trial_features",
                  "/ikt/end_of_stream"):
        assert topic in params["wait_topics"].split(",")
    (handler,) = [e for e in entities if type(e).__name__ == "RegisterEventHandler"]
    on_exit = handler.args[0].kwargs["on_exit"]
    (shutdown,) = on_exit(types.SimpleNamespace(returncode=0), None)
    assert shutdown.kwargs["event"].kwargs["reason"] == "bag_replay finished"
    with pytest.raises(RuntimeError, match="exit code 5"):  # ros2 launch then exits 1
        on_exit(types.SimpleNamespace(returncode=5), None)
