"""rclpy glue: run a node definition as a real ``rclpy.node.Node`` (needs a sourced ROS 2 Jazzy).

This is the only module that imports rclpy, and only inside its functions, so it can be imported
(and type checked) without ROS. It adds to ``rclpy.node.Node`` exactly what the node definitions
use beyond rclpy's own API: ``backend``, ``done``, ``get_message`` / ``get_service`` (the
generated classes) and :class:`~ikt_ros.runtime.qos.QosSpec` arguments for publishers and
subscriptions (turned into ``QoSProfile``), ``create_wall_timer`` (a timer on a ``STEADY_TIME``
clock: ``Node.create_timer(..., clock=...)``, rclpy/rclpy/node.py, jazzy) and an
``incompatible_qos`` event callback on every publisher and subscription that counts the event on
``/diagnostics`` (``SubscriptionEventCallbacks`` / ``PublisherEventCallbacks``,
rclpy/rclpy/event_handler.py, jazzy; without one rclpy only logs a warning). Everything else is
rclpy's.

:func:`spin` is every executable's ``main()``. Exit codes: 0 when the node finished or was
interrupted; the :class:`~ikt_ros.errors.IktError` exit code, with one line on stderr, when the
node failed at start-up (raised, or kept in its ``failure`` attribute as bag_replay does); 2,
with one line, for parameter and name errors raised by rclpy itself (``rclpy.exceptions``:
``ParameterException`` subclasses such as ``InvalidParameterTypeException`` for ``-p rate:=1``
on a float parameter, ``NameValidationException``) and for ``--ros-args`` that rcl refuses.
SIGINT (Ctrl-C, ``ros2 launch`` shutting down) ends spinning through ``KeyboardInterrupt``:
rclpy's own signal handler is not installed (``SignalHandlerOptions.NO``) because it shuts the
context down at once (rclpy/src/rclpy/signal_handler.cpp, jazzy), and a node must still publish
what its ``flush()`` emits (the last trial) before it is destroyed.
"""

from __future__ import annotations

import contextlib
import sys
from typing import Any

from ikt_ros.errors import ConfigError, IktError
from ikt_ros.runtime.messages import get_message, get_service
from ikt_ros.runtime.node import bind
from ikt_ros.runtime.params import ParamRange
from ikt_ros.runtime.qos import QosSpec

__all__ = ["RclpyExtras", "node_class", "spin", "to_qos_profile"]

FLUSH_SPIN_S = 0.5
"""After ``flush()`` at shutdown, spin this long so its messages go out."""


def to_qos_profile(qos: Any) -> Any:
    """A :class:`QosSpec` as an ``rclpy.qos.QoSProfile`` (KEEP_LAST); anything else unchanged."""
    if not isinstance(qos, QosSpec):
        return qos
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=qos.depth,
        reliability=ReliabilityPolicy.RELIABLE if qos.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if qos.transient_local
                    else DurabilityPolicy.VOLATILE),
    )


class RclpyExtras:
    """Mixed in before ``rclpy.node.Node``: the extras of the common node API."""

    backend = "rclpy"
    done = False

    def get_message(self, name: str) -> Any:
        """The generated message class of ``name``."""
        return get_message(name, "rclpy")

    def get_service(self, name: str) -> Any:
        """The generated service class of ``name``."""
        return get_service(name, "rclpy")

    qos_listener: Any = None

    def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any, **kwargs: Any) -> Any:
        """``Node.create_publisher`` taking a QosSpec too; counts incompatible QoS."""
        if "event_callbacks" not in kwargs:
            from rclpy.event_handler import PublisherEventCallbacks

            kwargs["event_callbacks"] = PublisherEventCallbacks(
                incompatible_qos=self._qos_event(topic, "a subscription requests"))
        return super().create_publisher(  # type: ignore[misc]
            msg_type, topic, to_qos_profile(qos_profile), **kwargs)

    def create_subscription(self, msg_type: Any, topic: str, callback: Any, qos_profile: Any,
                            **kwargs: Any) -> Any:
        """``Node.create_subscription`` taking a QosSpec too; counts incompatible QoS."""
        if "event_callbacks" not in kwargs:
            from rclpy.event_handler import SubscriptionEventCallbacks

            kwargs["event_callbacks"] = SubscriptionEventCallbacks(
                incompatible_qos=self._qos_event(topic, "a publisher offers"))
        return super().create_subscription(  # type: ignore[misc]
            msg_type, topic, callback, to_qos_profile(qos_profile), **kwargs)

    def declare_bounded_parameter(self, name: str, value: Any, bounds: ParamRange) -> Any:
        """``Node.declare_parameter`` with a ``ParameterDescriptor`` holding ``bounds``.

        rclpy checks the range against the override at declaration (``InvalidParameterValue
        Exception``, exit 2 in :func:`spin`) and before the on-set callbacks on every set
        (``_apply_descriptors``, rclpy/rclpy/node.py, jazzy); ``ros2 param describe`` shows it.
        """
        from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor

        if isinstance(value, int) and not isinstance(value, bool):
            limit = 2**63 - 1  # an int64 field
            descriptor = ParameterDescriptor(integer_range=[IntegerRange(
                from_value=max(-limit, int(bounds.low)), to_value=min(limit, int(bounds.high)),
                step=0)])
        else:
            descriptor = ParameterDescriptor(floating_point_range=[FloatingPointRange(
                from_value=float(bounds.low), to_value=float(bounds.high), step=0.0)])
        return self.declare_parameter(name, value, descriptor)  # type: ignore[attr-defined]

    def create_wall_timer(self, timer_period_sec: float, callback: Any) -> Any:
        """A timer on the steady clock, whatever ``use_sim_time`` says."""
        from rclpy.clock import Clock, ClockType

        return self.create_timer(  # type: ignore[attr-defined]
            timer_period_sec, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _qos_event(self, topic: str, other: str) -> Any:
        """The ``incompatible_qos`` callback of an endpoint on ``topic``."""

        def on_event(event: Any) -> None:
            from rclpy.qos import qos_policy_name_from_kind

            policy = qos_policy_name_from_kind(event.last_policy_kind)
            detail = f"{other} an incompatible {policy} (see the node's durability parameters)"
            listener = self.qos_listener
            if listener is not None:
                listener(topic, detail)
            else:
                self.get_logger().warning(  # type: ignore[attr-defined]
                    f"{topic}: incompatible QoS: {detail}")

        return on_event


def node_class(definition: type[Any]) -> type[Any]:
    """``definition`` bound to rclpy: a subclass of ``rclpy.node.Node``."""
    from rclpy.node import Node

    return bind(definition, RclpyExtras, Node)


def _rclpy_usage_errors() -> tuple[type[BaseException], ...]:
    """Exceptions rclpy raises for a bad parameter, name or ``--ros-args`` (exit 2, one line)."""
    from rclpy.exceptions import NameValidationException, ParameterException

    errors: list[type[BaseException]] = [ParameterException, NameValidationException]
    try:
        from rclpy.impl.implementation_singleton import rclpy_implementation

        errors.append(rclpy_implementation.RCLError)
    except (ImportError, AttributeError):  # pragma: no cover - a stand-in or another rclpy
        pass
    return tuple(errors)


def _fail(definition: type[Any], err: BaseException, code: int) -> None:
    name = getattr(definition, "NODE_NAME", definition.__name__)
    text = " ".join(str(err).split()) or type(err).__name__
    print(f"{name}: error: {text}", file=sys.stderr)
    raise SystemExit(code) from None


def _flush(node: Any, executor: Any) -> None:
    """``node.flush()`` (end of stream), then spin briefly so what it published goes out."""
    import time

    flush = getattr(node, "flush", None)
    if not callable(flush):
        return
    flush()
    deadline = time.monotonic() + FLUSH_SPIN_S
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)


def spin(definition: type[Any], args: list[str] | None = None) -> None:
    """``main()`` of a node: init rclpy, spin the node until it is done or shut down.

    See the module docstring for exit codes and shutdown.
    """
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    from rclpy.signals import SignalHandlerOptions

    usage_errors = _rclpy_usage_errors()
    node = None
    executor = None
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        node = node_class(definition)()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.done:
            executor.spin_once(timeout_sec=0.1)
        failure = getattr(node, "failure", None)
        if isinstance(failure, IktError):  # bag_replay keeps its start-up failure
            _fail(definition, failure, failure.exit_code)
        if rclpy.ok():
            _flush(node, executor)
    except KeyboardInterrupt:
        if node is not None and executor is not None and rclpy.ok():
            with contextlib.suppress(KeyboardInterrupt):  # a second Ctrl-C stops the flush
                _flush(node, executor)
    except ExternalShutdownException:
        pass
    except IktError as err:  # a bad parameter, profile or bundle at start-up: no traceback
        _fail(definition, err, err.exit_code)
    except usage_errors as err:  # rclpy's own refusal of a parameter, name or argument
        _fail(definition, err, ConfigError.exit_code)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
