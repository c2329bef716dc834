"""The offline node: rclpy's small node API, served by an offline host.

:class:`OfflineNode` offers what the ikt_ros nodes use of ``rclpy.node.Node``, with the same names
and call forms::

    create_subscription(msg_type, topic, callback, qos)   -> Subscription
    create_publisher(msg_type, topic, qos)                -> Publisher (.publish(msg))
    create_service(srv_type, name, callback)              -> Service; callback(request, response)
    create_timer(period_s, callback)                      -> Timer (.cancel())
    create_wall_timer(period_s, callback)                 -> Timer on the steady clock (extra)
    declare_parameter(name, default) / get_parameter(name).value
    declare_bounded_parameter(name, default, bounds)      # with a ParamRange (extra)
    set_parameters([...]) / set_parameters_atomically([...])
    add_on_set_parameters_callback(callback)              # validate: list[Parameter] -> result
    add_post_set_parameters_callback(callback)            # apply: list[Parameter] -> None
    count_subscribers(topic)
    get_logger().debug / info / warning (warn) / error
    get_clock().now().nanoseconds
    get_message(name) / get_service(name)                 # the offline (rosbags) classes

``qos`` is a :class:`~ikt_ros.runtime.qos.QosSpec` or an int depth (reliable). Names resolve as in
ROS: ``topic`` -> ``/<namespace>/topic``, ``~/topic`` -> ``/<namespace>/<node>/topic``. The node's
clock is the host's simulated clock when its ``use_sim_time`` parameter is true (declared by every
node, default false, as rclpy does) and the host's wall clock otherwise. ``create_wall_timer``
(not rclpy API: :mod:`~ikt_ros.runtime.rclpy_host` gives rclpy nodes the same method, a timer on
a ``STEADY_TIME`` clock) always runs on the wall clock, and does not keep
:meth:`OfflineHost.run <ikt_ros.runtime.offline.OfflineHost.run>` going by itself.

Parameters follow rclpy's two-phase contract (rclpy/rclpy/node.py, jazzy,
``_set_parameters_atomically_common``): the on-set callbacks see the whole list and may refuse it
(nothing is set then); only when all accept are the values stored and the post-set callbacks
called with the list. ``set_parameters`` runs that once per parameter,
``set_parameters_atomically`` once for all. Callbacks added later run first (rclpy inserts them
at the front). A parameter declared with a :class:`~ikt_ros.runtime.params.ParamRange`
(``declare_bounded_parameter``; under rclpy a ``ParameterDescriptor`` with that range) refuses an
out-of-range override at declaration (:class:`~ikt_ros.errors.ConfigError`; rclpy raises
``InvalidParameterValueException``) and an out-of-range set before any on-set callback, as
rclpy's ``_apply_descriptors`` does.

A publisher and a subscription whose QoS do not match
(:func:`~ikt_ros.runtime.qos.incompatibility`) are reported to both nodes'
:attr:`OfflineNode.qos_listener` (``listener(topic, detail)``), as rclpy reports them to the
``incompatible_qos`` event callbacks of both endpoints.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from ikt_ros.errors import ConfigError
from ikt_ros.runtime import messages
from ikt_ros.runtime.params import Parameter, ParamRange, check_value, parameters_for
from ikt_ros.runtime.qos import QosSpec, reliable

if TYPE_CHECKING:
    from ikt_ros.runtime.offline import OfflineHost

__all__ = [
    "Clock",
    "Logger",
    "OfflineNode",
    "Publisher",
    "Service",
    "Subscription",
    "Time",
    "Timer",
    "resolve_name",
]

NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class Time:
    """A point on a node's clock, as ``rclpy.time.Time``: ``nanoseconds`` (int)."""

    nanoseconds: int

    def to_msg(self) -> Any:
        """``builtin_interfaces/msg/Time`` (offline class)."""
        sec, nanosec = divmod(self.nanoseconds, NS_PER_S)
        return messages.get_message("builtin_interfaces/msg/Time", "offline")(
            sec=sec, nanosec=nanosec)


class Clock:
    """A node's clock: the host's simulated clock (``use_sim_time``) or its wall clock."""

    def __init__(self, node: OfflineNode) -> None:
        self._node = node

    def now(self) -> Time:
        """The current time of this node's clock."""
        return Time(self._node.host.now_ns(self._node.use_sim_time))


class Logger:
    """``rclpy``-style logger methods on a :mod:`logging` logger ``ikt_ros.node.<name>``."""

    def __init__(self, name: str) -> None:
        self.name = name
        self._log = logging.getLogger(f"ikt_ros.node.{name}")

    def debug(self, message: str) -> None:
        """Log at DEBUG."""
        self._log.debug(message)

    def info(self, message: str) -> None:
        """Log at INFO."""
        self._log.info(message)

    def warning(self, message: str) -> None:
        """Log at WARNING."""
        self._log.warning(message)

    warn = warning

    def error(self, message: str) -> None:
        """Log at ERROR."""
        self._log.error(message)

    def fatal(self, message: str) -> None:
        """Log at CRITICAL."""
        self._log.critical(message)


def resolve_name(name: str, namespace: str, node_name: str) -> str:
    """A topic or service name made absolute as ROS resolves it."""
    text = name.strip()
    if not text:
        raise ConfigError("empty topic or service name")
    base = "/" + namespace.strip("/") if namespace.strip("/") else ""
    if text.startswith("~"):
        text = f"{base}/{node_name}/{text[1:].lstrip('/')}"
    elif not text.startswith("/"):
        text = f"{base}/{text}"
    return "/" + "/".join(p for p in text.split("/") if p)


def _qos(profile: QosSpec | int) -> QosSpec:
    if isinstance(profile, QosSpec):
        return profile
    if isinstance(profile, int) and not isinstance(profile, bool):
        return reliable(profile)
    raise ConfigError(f"QoS must be a QosSpec or a depth, got {profile!r}")


@dataclass(eq=False)
class Publisher:
    """A publisher of ``msg_type`` on ``topic``; transient-local ones keep their last messages."""

    node: OfflineNode
    msg_type: type[Any]
    topic: str
    qos: QosSpec
    history: deque[Any] = field(default_factory=deque)

    def __post_init__(self) -> None:
        self.msgtype = messages.msgtype_of(self.msg_type)
        self.history = deque(maxlen=self.qos.depth if self.qos.transient_local else 0)

    def publish(self, msg: Any) -> None:
        """Send ``msg`` to every compatible subscription (delivered by the host, in order)."""
        have = messages.msgtype_of(msg)
        if have and self.msgtype and have != self.msgtype:
            raise TypeError(f"publisher on {self.topic} expects {self.msgtype}, got {have}")
        if self.qos.transient_local:
            self.history.append(msg)
        self.node.host.route(self, msg)

    def publish_batch(self, batch: Any) -> None:
        """Offline only: send ``len(batch)`` messages as one delivery (see
        :meth:`OfflineHost.route_batch`); only when :meth:`OfflineHost.accepts_batches`."""
        self.node.host.route_batch(self, batch)

    def get_subscription_count(self) -> int:
        """Subscriptions this publisher reaches."""
        return self.node.host.subscription_count(self)


@dataclass(eq=False)
class Subscription:
    """A subscription: messages wait in ``queue`` (bounded by the QoS depth) for the host."""

    node: OfflineNode
    msg_type: type[Any]
    topic: str
    callback: Callable[[Any], None]
    qos: QosSpec
    queue: deque[tuple[int, Any]] = field(default_factory=deque)
    batch_callback: Callable[[Any], None] | None = None
    """Offline only: takes a batch of messages at once (:meth:`accept_batches`)."""

    def __post_init__(self) -> None:
        self.msgtype = messages.msgtype_of(self.msg_type)
        self.queue = deque(maxlen=self.qos.depth)

    def accept_batches(self, callback: Callable[[Any], None]) -> None:
        """Offline only (rclpy subscriptions have no such method): ``callback(batch)`` takes
        several messages of this topic at once, in stamp order, with the same effect as
        ``callback`` on each. A player may then deliver batches (``OfflineHost.route_batch``)."""
        self.batch_callback = callback


@dataclass(eq=False)
class Service:
    """A service server: ``callback(request, response) -> response``."""

    node: OfflineNode
    srv_type: Any
    name: str
    callback: Callable[[Any, Any], Any]


@dataclass(eq=False)
class Timer:
    """A periodic timer on its node's clock; ``next_ns`` is when it fires next."""

    node: OfflineNode
    period_ns: int
    callback: Callable[[], None]
    next_ns: int
    canceled: bool = False
    steady: bool = False
    """On the wall (steady) clock whatever the node's ``use_sim_time`` (``create_wall_timer``)."""

    @property
    def uses_sim(self) -> bool:
        """Whether the timer runs on the simulated clock."""
        return self.node.use_sim_time and not self.steady

    def cancel(self) -> None:
        """Stop the timer."""
        self.canceled = True

    def is_canceled(self) -> bool:
        """Whether :meth:`cancel` was called."""
        return self.canceled

    def reset(self) -> None:
        """Restart the period from now (un-cancels)."""
        self.canceled = False
        self.next_ns = self.node.host.now_ns(self.uses_sim) + self.period_ns


ParametersCallback = Callable[[list[Parameter]], Any]
PostSetCallback = Callable[[list[Parameter]], None]


class OfflineNode:
    """A node hosted by an :class:`OfflineHost`; see the module docstring for the API.

    ``parameters`` override those the host's parameter files give this node.
    """

    backend = "offline"

    def __init__(
        self,
        node_name: str,
        *,
        host: OfflineHost,
        namespace: str = "",
        parameters: Mapping[str, Any] | None = None,
    ) -> None:
        self.host = host
        self.done = False
        """Set by a node that has finished its work (the host then stops its timers)."""
        self._name = node_name
        self._namespace = "/" + namespace.strip("/") if namespace.strip("/") else "/"
        self._logger = Logger(node_name)
        self._clock = Clock(self)
        self._params: dict[str, Any] = {}
        self._ranges: dict[str, ParamRange] = {}
        self._callbacks: list[ParametersCallback] = []
        self._post_callbacks: list[PostSetCallback] = []
        self.qos_listener: Callable[[str, str], None] | None = None
        """Told ``(topic, detail)`` when an endpoint of this node meets an incompatible QoS."""
        self._fqn = resolve_name(self._name, self._namespace, self._name)
        fqn = self._fqn
        self.overrides: dict[str, Any] = parameters_for(fqn, host.param_entries)
        self.overrides.update(parameters or {})
        named = [e for e in host.param_entries if "*" not in e.pattern]
        self.named_overrides = set(parameters_for(fqn, named)) | set(parameters or {})
        """Override names given for this node by name (not by a wildcard entry)."""
        self.use_sim_time = False
        self.use_sim_time = bool(self.declare_parameter("use_sim_time", False).value)
        host.register_node(self)

    # -- identity --------------------------------------------------------------------------------

    def get_name(self) -> str:
        """The node's name."""
        return self._name

    def get_namespace(self) -> str:
        """The node's namespace (``/`` for the root)."""
        return self._namespace

    def get_fully_qualified_name(self) -> str:
        """``/<namespace>/<name>`` (fixed at construction; asked on every delivery)."""
        return self._fqn

    def resolve(self, name: str) -> str:
        """A topic or service name of this node made absolute."""
        return resolve_name(name, self._namespace, self._name)

    # -- communication ------------------------------------------------------------------------

    def create_publisher(self, msg_type: type[Any], topic: str,
                         qos_profile: QosSpec | int) -> Publisher:
        """A publisher of ``msg_type`` on ``topic``."""
        pub = Publisher(self, msg_type, self.resolve(topic), _qos(qos_profile))
        self.host.add_publisher(pub)
        return pub

    def create_subscription(self, msg_type: type[Any], topic: str,
                            callback: Callable[[Any], None],
                            qos_profile: QosSpec | int) -> Subscription:
        """Call ``callback(msg)`` for every message on ``topic``."""
        sub = Subscription(self, msg_type, self.resolve(topic), callback, _qos(qos_profile))
        self.host.add_subscription(sub)
        return sub

    def create_service(self, srv_type: Any, srv_name: str,
                       callback: Callable[[Any, Any], Any]) -> Service:
        """Serve ``srv_name``: ``callback(request, response)`` returns the response."""
        service = Service(self, srv_type, self.resolve(srv_name), callback)
        self.host.add_service(service)
        return service

    def create_timer(self, timer_period_sec: float, callback: Callable[[], None]) -> Timer:
        """Call ``callback()`` every ``timer_period_sec`` seconds of this node's clock."""
        return self._timer(timer_period_sec, callback, steady=False)

    def create_wall_timer(self, timer_period_sec: float, callback: Callable[[], None]) -> Timer:
        """Call ``callback()`` every ``timer_period_sec`` seconds of the wall (steady) clock."""
        return self._timer(timer_period_sec, callback, steady=True)

    def _timer(self, period_s: float, callback: Callable[[], None], *, steady: bool) -> Timer:
        period = round(float(period_s) * NS_PER_S)
        if period <= 0:
            raise ConfigError(f"timer period must be > 0 s, got {period_s!r}")
        sim = self.use_sim_time and not steady
        timer = Timer(self, period, callback, self.host.now_ns(sim) + period, steady=steady)
        self.host.add_timer(timer)
        return timer

    def count_subscribers(self, topic_name: str) -> int:
        """Subscriptions on ``topic_name`` in the host, whatever their QoS (as rclpy counts)."""
        return self.host.count_subscribers(self.resolve(topic_name))

    def incompatible_qos(self, topic: str, detail: str) -> None:
        """Called by the host for an endpoint of this node that another's QoS cannot serve."""
        if self.qos_listener is not None:
            self.qos_listener(topic, detail)

    def get_message(self, name: str) -> type[Any]:
        """The offline message class of ``name``."""
        return messages.get_message(name, "offline")

    def get_service(self, name: str) -> Any:
        """The offline service type of ``name``."""
        return messages.get_service(name, "offline")

    # -- parameters ------------------------------------------------------------------------------

    def declare_parameter(self, name: str, value: Any) -> Parameter:
        """Declare ``name`` with default ``value``; the host's parameter files may override it."""
        if name in self._params:
            raise ConfigError(f"node {self._name}: parameter {name!r} declared twice")
        if value is None:
            raise ConfigError(f"node {self._name}: parameter {name!r} needs a default value")
        where = f"node {self._name}"
        if name in self.overrides:
            value = check_value(name, value, self.overrides[name], where)
        self._params[name] = value
        return Parameter(name, value)

    def declare_bounded_parameter(self, name: str, value: Any, bounds: ParamRange) -> Parameter:
        """:meth:`declare_parameter` of a number kept within ``bounds`` (at start-up and on set).

        Not rclpy API: :class:`~ikt_ros.runtime.rclpy_host.RclpyExtras` declares the same with a
        ``ParameterDescriptor`` holding the range.
        """
        where = f"node {self._name}"
        bounds.check(name, value, f"{where}: default of")
        if name in self.overrides:
            bounds.check(name, check_value(name, value, self.overrides[name], where), where)
        declared = self.declare_parameter(name, value)
        self._ranges[name] = bounds
        return declared

    def has_parameter(self, name: str) -> bool:
        """Whether ``name`` was declared."""
        return name in self._params

    def get_parameter(self, name: str) -> Parameter:
        """The current value of a declared parameter."""
        if name not in self._params:
            raise ConfigError(f"node {self._name}: parameter {name!r} is not declared")
        return Parameter(name, self._params[name])

    def declared_parameters(self) -> dict[str, Any]:
        """Every declared parameter and its value."""
        return dict(self._params)

    def add_on_set_parameters_callback(self, callback: ParametersCallback) -> None:
        """``callback(params)`` vets a change before it is applied (``successful=False``: no).

        It must not act on the change: the set may still be refused by another callback.
        """
        self._callbacks.insert(0, callback)

    def add_post_set_parameters_callback(self, callback: PostSetCallback) -> None:
        """``callback(params)`` after ``params`` were set (the place for side effects)."""
        self._post_callbacks.insert(0, callback)

    def set_parameters(self, parameter_list: Sequence[Parameter]) -> list[Any]:
        """Set parameters one at a time, as rclpy does; one ``SetParametersResult`` each."""
        return [self._set_atomically([param]) for param in parameter_list]

    def set_parameters_atomically(self, parameter_list: Sequence[Parameter]) -> Any:
        """Set all of ``parameter_list`` or none of it; one ``SetParametersResult``."""
        return self._set_atomically(list(parameter_list))

    def _set_atomically(self, parameter_list: list[Parameter]) -> Any:
        result_cls = self.get_message("rcl_interfaces/msg/SetParametersResult")
        checked: list[Parameter] = []
        for param in parameter_list:
            if param.name not in self._params:
                return result_cls(successful=False,
                                  reason=f"parameter {param.name!r} is not declared")
            try:
                value = check_value(param.name, self._params[param.name], param.value,
                                    f"node {self._name}")
            except ConfigError as err:
                return result_cls(successful=False, reason=str(err))
            bounds = self._ranges.get(param.name)
            why = bounds.error(param.name, value) if bounds is not None else None
            if why is not None:
                return result_cls(successful=False, reason=why)
            checked.append(Parameter(param.name, value))
        for callback in self._callbacks:
            result = callback(list(checked))
            if not result.successful:
                return result
        for param in checked:
            self._params[param.name] = param.value
            if param.name == "use_sim_time":
                self.use_sim_time = bool(param.value)
        for post in self._post_callbacks:
            post(list(checked))
        return result_cls(successful=True, reason="")

    # -- the rest --------------------------------------------------------------------------------

    def get_logger(self) -> Logger:
        """The node's logger."""
        return self._logger

    def get_clock(self) -> Clock:
        """The node's clock (simulated when ``use_sim_time``)."""
        return self._clock

    def queue_drops(self) -> dict[str, int]:
        """Messages pushed out of this node's full subscription queues, by topic.

        Offline only (rclpy does not tell); :class:`~ikt_ros.runtime.health.NodeHealth` reports
        them on ``/diagnostics``.
        """
        name = self.get_name()
        return {topic: n for (topic, node), n in sorted(self.host.dropped.items())
                if node == name and n}

    def destroy_node(self) -> None:
        """Remove the node, its endpoints and timers from the host."""
        self.host.unregister_node(self)
