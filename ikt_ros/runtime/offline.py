"""The offline host: several nodes in one process, deterministic, no ROS installation needed.

::

    host = OfflineHost(params_files=["config/ur5_nodes.yaml"],
                       parameters={"transfer_node": {"bundle_path": "bundle/"}})
    replay = host.add_node(BagReplay, parameters={"bag_path": "run1/"})
    extractor = host.add_node(FeatureExtractor, parameters={"use_sim_time": True})
    host.run()                                   # until the bag is played and everything handled
    host.call_service("/predict_properties", request)       # -> response, in-process
    host.set_parameters("transfer_node", {"bundle_path": "other/"})   # -> [SetParametersResult]
    host.set_parameters_atomically("transfer_node", {...})           # -> SetParametersResult
    host.flush()                                 # flush() every node, handle what that published
    host.shutdown()                              # flush, then destroy the nodes

Delivery. A published message is queued for every subscription of its topic whose QoS and type
match (a mismatch is logged once per pair, and a QoS mismatch is reported to both nodes'
``qos_listener``, as rclpy calls both endpoints' ``incompatible_qos`` event callbacks).
Messages are delivered one at a time in publish order, so a replay that publishes in stamp order is
delivered in stamp order. Each subscription holds at most its QoS ``depth`` undelivered messages;
a newer one pushes out the oldest, which is counted in :attr:`OfflineHost.dropped`. A
transient-local publisher's last ``depth`` messages reach subscriptions created later.
Offline only, a player may hand several messages of one publisher to subscriptions that all
accept batches (:meth:`OfflineHost.accepts_batches`, :meth:`OfflineHost.route_batch`): one
delivery, the messages in stamp order, the same effect as delivering them one by one.

Clocks. The simulated clock (``use_sim_time`` nodes) is set by ``rosgraph_msgs/Clock`` messages
on ``/clock`` when they are delivered; timers of sim-time nodes that fall due then fire, once
per clock update even if several periods passed (as rcl timers skip missed periods). Nodes
without ``use_sim_time`` run on a virtual wall clock that jumps ahead to the next wall timer
whenever nothing else is pending, so a replay at any ``rate`` runs as fast as the CPU allows
(``realtime=True`` sleeps instead, for watching a replay live). Before the first ``/clock``
message the simulated clock reads 0, as in ROS.

:meth:`OfflineHost.run` stops when no message is pending and no node that is not ``done`` has an
active wall timer other than a ``create_wall_timer`` one (diagnostics), or when ``until()`` is
true. Wall timers of both kinds fire while it runs. Exceptions from callbacks propagate: nodes
guard their own callbacks (:mod:`ikt_ros.runtime.health`), so an exception here is a bug.
"""

from __future__ import annotations

import logging
import os
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar, cast

from ikt_ros.errors import ConfigError, MessageError
from ikt_ros.io import convert
from ikt_ros.runtime import messages
from ikt_ros.runtime.node import bind
from ikt_ros.runtime.offline_node import (
    OfflineNode,
    Publisher,
    Service,
    Subscription,
    Timer,
    resolve_name,
)
from ikt_ros.runtime.params import ParamEntry, Parameter, load_params_file
from ikt_ros.runtime.qos import incompatibility

__all__ = ["CLOCK_TOPIC", "OfflineHost"]

CLOCK_TOPIC = "/clock"
_log = logging.getLogger("ikt_ros.runtime.offline")
N = TypeVar("N")


class _Batch:
    """A queued batch (keeps batches apart from messages in a subscription's queue)."""

    __slots__ = ("batch",)

    def __init__(self, batch: Any) -> None:
        self.batch = batch


class OfflineHost:
    """Runs nodes in-process; see the module docstring.

    :param params_files: YAML parameter files (``<node>: ros__parameters: {...}``, ``/**``).
    :param parameters: per node name, parameters that override the files.
    :param wall_start_ns: the virtual wall clock's start.
    :param realtime: sleep until wall timers are due instead of jumping the clock.
    """

    def __init__(
        self,
        *,
        params_files: Iterable[str | os.PathLike[str]] = (),
        parameters: Mapping[str, Mapping[str, Any]] | None = None,
        wall_start_ns: int = 0,
        realtime: bool = False,
    ) -> None:
        self.param_entries: list[ParamEntry] = []
        for path in params_files:
            self.param_entries.extend(load_params_file(Path(path)))
        self.node_parameters = {k: dict(v) for k, v in (parameters or {}).items()}
        self.sim_ns = 0
        self.wall_ns = int(wall_start_ns)
        self.realtime = realtime
        self._wall_origin = time.monotonic_ns() - self.wall_ns
        self.nodes: dict[str, OfflineNode] = {}
        self._subs: dict[str, list[Subscription]] = {}
        self._pubs: dict[str, list[Publisher]] = {}
        self._services: dict[str, Service] = {}
        self._timers: list[Timer] = []
        self._tokens: deque[tuple[int, Subscription | None, Any]] = deque()
        self._seq = 0
        self._verdicts: dict[tuple[int, int], tuple[Publisher, Subscription, bool]] = {}
        """Whether a (publisher, subscription) pair connects: types and QoS never change."""
        self.dropped: Counter[tuple[str, str]] = Counter()
        """Messages pushed out of a full subscription queue, by (topic, node name)."""
        self.published: Counter[str] = Counter()
        """Messages published, by topic."""
        self.delivered = 0

    # -- nodes -----------------------------------------------------------------------------------

    def add_node(
        self,
        node_class: type[N],
        *,
        name: str | None = None,
        namespace: str = "",
        parameters: Mapping[str, Any] | None = None,
    ) -> N:
        """Create a node of ``node_class`` (a node definition) in this host and return it."""
        kwargs: dict[str, Any] = {"host": self, "namespace": namespace}
        if name is not None:
            kwargs["node_name"] = name
        merged: dict[str, Any] = {}
        key = name or getattr(node_class, "NODE_NAME", node_class.__name__)
        merged.update(self.node_parameters.get(str(key), {}))
        merged.update(parameters or {})
        kwargs["parameters"] = merged
        cls: type[Any] = (node_class if issubclass(node_class, OfflineNode)
                          else bind(node_class, OfflineNode))
        node = cls(**kwargs)
        assert isinstance(node, OfflineNode)
        unknown = sorted(node.named_overrides - set(node.declared_parameters()))
        if unknown:
            node.get_logger().warning(f"parameters not declared by {node.get_name()} (ignored; "
                                      f"a typo?): {', '.join(unknown)}")
        return cast(N, node)

    def register_node(self, node: OfflineNode) -> None:
        """Called by :class:`OfflineNode` when it is created."""
        name = node.get_fully_qualified_name()
        if name in self.nodes:
            raise ConfigError(f"a node named {name} exists already in this host")
        self.nodes[name] = node

    def unregister_node(self, node: OfflineNode) -> None:
        """Remove a node and everything it created."""
        self.nodes.pop(node.get_fully_qualified_name(), None)
        for subs in self._subs.values():
            subs[:] = [s for s in subs if s.node is not node]
        for pubs in self._pubs.values():
            pubs[:] = [p for p in pubs if p.node is not node]
        self._services = {k: s for k, s in self._services.items() if s.node is not node}
        self._timers = [t for t in self._timers if t.node is not node]

    def node(self, name: str) -> OfflineNode:
        """The node called ``name`` (or its fully qualified name)."""
        fqn = resolve_name(name, "", name)
        try:
            return self.nodes[fqn]
        except KeyError:
            raise ConfigError(f"no node {fqn} in this host (nodes: "
                              f"{', '.join(self.nodes) or 'none'})") from None

    # -- endpoints -------------------------------------------------------------------------------

    def add_publisher(self, pub: Publisher) -> None:
        """Called by :meth:`OfflineNode.create_publisher`."""
        self._pubs.setdefault(pub.topic, []).append(pub)

    def add_subscription(self, sub: Subscription) -> None:
        """Called by :meth:`OfflineNode.create_subscription`; replays transient-local history."""
        self._subs.setdefault(sub.topic, []).append(sub)
        if sub.qos.transient_local:
            for pub in self._pubs.get(sub.topic, []):
                if self._connects(pub, sub):
                    for msg in pub.history:
                        self._enqueue(sub, msg)

    def add_service(self, service: Service) -> None:
        """Called by :meth:`OfflineNode.create_service`."""
        if service.name in self._services:
            raise ConfigError(f"service {service.name} is served already")
        self._services[service.name] = service

    def add_timer(self, timer: Timer) -> None:
        """Called by :meth:`OfflineNode.create_timer`."""
        self._timers.append(timer)

    def subscription_count(self, pub: Publisher) -> int:
        """How many subscriptions ``pub`` reaches."""
        return sum(self._connects(pub, s) for s in self._subs.get(pub.topic, []))

    def count_subscribers(self, topic: str) -> int:
        """Subscriptions on absolute ``topic``, compatible or not (``Node.count_subscribers``)."""
        return len(self._subs.get(topic, []))

    def _connects(self, pub: Publisher, sub: Subscription) -> bool:
        key = (id(pub), id(sub))
        known = self._verdicts.get(key)
        if known is not None:
            return known[2]
        verdict = self._check_connection(pub, sub)
        # The pair is kept alive with its verdict, so its ids cannot be reused by other objects.
        self._verdicts[key] = (pub, sub, verdict)
        return verdict

    def _check_connection(self, pub: Publisher, sub: Subscription) -> bool:
        """Whether the pair connects; one that does not is logged (once: verdicts are cached)."""
        if pub.msgtype and sub.msgtype and pub.msgtype != sub.msgtype:
            reason: str | None = f"type {pub.msgtype} published, {sub.msgtype} subscribed"
        else:
            reason = incompatibility(pub.qos, sub.qos)
        if reason is None:
            return True
        if pub.msgtype == sub.msgtype or not (pub.msgtype and sub.msgtype):
            detail = f"{pub.node.get_name()} offers {pub.qos.describe()}: {reason}"
            pub.node.incompatible_qos(pub.topic, f"publisher of {detail}")
            sub.node.incompatible_qos(sub.topic, detail)
        _log.warning("%s: %s (publisher of %s) and %s (subscriber) do not connect: %s",
                     pub.topic, pub.node.get_name(), pub.qos.describe(), sub.node.get_name(),
                     reason)
        return False

    # -- delivery --------------------------------------------------------------------------------

    def route(self, pub: Publisher, msg: Any) -> None:
        """Queue ``msg`` for every subscription ``pub`` reaches (called by ``publish``)."""
        self.published[pub.topic] += 1
        for sub in self._subs.get(pub.topic, []):
            if self._connects(pub, sub):
                self._enqueue(sub, msg)
        if pub.topic == CLOCK_TOPIC:
            self._seq += 1
            self._tokens.append((self._seq, None, msg))

    # Batches (additive; issue 16): a player that decoded several messages of one publisher at
    # once hands them over as one delivery to subscriptions that all accept batches.

    def accepts_batches(self, pub: Publisher) -> bool:
        """Whether every subscription ``pub`` reaches takes batches (volatile publishers only)."""
        return not pub.qos.transient_local and all(
            s.batch_callback is not None for s in self._subs.get(pub.topic, [])
            if self._connects(pub, s))

    def route_batch(self, pub: Publisher, batch: Any) -> None:
        """Queue ``batch`` (``len(batch)`` messages, stamp order) as one delivery per subscription.

        A batch takes one place in a subscription's queue; pushed out, it counts ``len(batch)``
        dropped messages.
        """
        self.published[pub.topic] += len(batch)
        for sub in self._subs.get(pub.topic, []):
            if self._connects(pub, sub):
                self._enqueue(sub, _Batch(batch))

    def _enqueue(self, sub: Subscription, msg: Any) -> None:
        self._seq += 1
        if len(sub.queue) == sub.queue.maxlen:
            old = sub.queue[0][1] if sub.queue else None
            self.dropped[(sub.topic, sub.node.get_name())] += (
                len(old.batch) if isinstance(old, _Batch) else 1)
        sub.queue.append((self._seq, msg))
        self._tokens.append((self._seq, sub, None))

    def pending(self) -> int:
        """Messages waiting to be delivered (an upper bound: dropped ones still count)."""
        return len(self._tokens)

    def spin_once(self) -> bool:
        """Deliver the next message (or clock update); False when nothing was pending."""
        while self._tokens:
            seq, sub, payload = self._tokens.popleft()
            if sub is None:
                self._set_clock(payload)
                return True
            if not sub.queue or sub.queue[0][0] != seq:
                continue  # pushed out of a full queue
            _, msg = sub.queue.popleft()
            if sub.node.get_fully_qualified_name() not in self.nodes:
                continue
            if isinstance(msg, _Batch):
                assert sub.batch_callback is not None
                self.delivered += len(msg.batch)
                sub.batch_callback(msg.batch)
                return True
            self.delivered += 1
            sub.callback(msg)
            return True
        return False

    def spin_until_idle(self) -> int:
        """Deliver until nothing is pending; returns how many deliveries were made."""
        count = 0
        while self.spin_once():
            count += 1
        return count

    def run(self, until: Callable[[], bool] | None = None) -> None:
        """Deliver messages and fire wall timers until done (see the module docstring)."""
        while until is None or not until():
            if self.spin_once():
                continue
            if not self._fire_wall_timers():
                return

    # -- clocks and timers -----------------------------------------------------------------------

    def now_ns(self, sim: bool) -> int:
        """The simulated clock (``sim``) or the virtual wall clock, in ns."""
        return self.sim_ns if sim else self.wall_ns

    def _set_clock(self, msg: Any) -> None:
        try:
            t_ns = convert.stamp_to_ns(msg.clock, "Clock.clock")
        except (AttributeError, MessageError) as err:
            _log.warning("%s: ignoring a malformed Clock message (%s)", CLOCK_TOPIC, err)
            return
        if t_ns < self.sim_ns:  # time jumped back (a looping replay): restart the periods
            for timer in self._timers:
                if timer.uses_sim:
                    timer.next_ns = t_ns + timer.period_ns
        self.sim_ns = t_ns
        self._fire_due(sim=True)

    def _active(self, timer: Timer, sim: bool) -> bool:
        return (not timer.canceled and timer.uses_sim == sim and not timer.node.done
                and timer.node.get_fully_qualified_name() in self.nodes)

    def _fire_due(self, sim: bool) -> int:
        now = self.now_ns(sim)
        due = sorted((t for t in self._timers if t.next_ns <= now and self._active(t, sim)),
                     key=lambda t: t.next_ns)
        for timer in due:
            if not self._active(timer, sim):  # canceled by an earlier callback
                continue
            missed = (now - timer.next_ns) // timer.period_ns
            timer.next_ns += timer.period_ns * (missed + 1)
            timer.callback()
        return len(due)

    def _fire_wall_timers(self) -> bool:
        """Advance the wall clock to the next wall timer and fire it.

        False (nothing fired) when no active wall timer but steady ones (diagnostics) is left:
        those alone do not keep a run going.
        """
        active = [t for t in self._timers if self._active(t, sim=False)]
        if all(t.steady for t in active):
            return False
        target = max(min(t.next_ns for t in active), self.wall_ns)
        if self.realtime:
            delay = (self._wall_origin + target - time.monotonic_ns()) / 1e9
            if delay > 0:
                time.sleep(delay)
        self.wall_ns = target
        self._fire_due(sim=False)
        return True

    # -- services and parameters -----------------------------------------------------------------

    def call_service(self, name: str, request: Any) -> Any:
        """Call service ``name`` in-process with ``request``; returns the response."""
        fqn = resolve_name(name, "", "")
        service = self._services.get(fqn)
        if service is None:
            raise ConfigError(f"no service {fqn} (services: "
                              f"{', '.join(sorted(self._services)) or 'none'})")
        want = messages.msgtype_of(service.srv_type.Request)
        have = messages.msgtype_of(request)
        if want and have and want != have:
            raise TypeError(f"service {fqn} takes {want}, got {have}")
        response = messages.new_message(service.srv_type.Response)
        return service.callback(request, response)

    def set_parameters(self, node_name: str, values: Mapping[str, Any]) -> list[Any]:
        """Set parameters of a node as ``ros2 param set`` would; one result per parameter."""
        node = self.node(node_name)
        return node.set_parameters([Parameter(k, v) for k, v in values.items()])

    def set_parameters_atomically(self, node_name: str, values: Mapping[str, Any]) -> Any:
        """All of ``values`` or none (``ros2 param load``, the atomic service); one result."""
        node = self.node(node_name)
        return node.set_parameters_atomically([Parameter(k, v) for k, v in values.items()])

    def flush(self) -> None:
        """End of input: ``flush()`` every node that has one and deliver what that published."""
        self.spin_until_idle()
        for node in list(self.nodes.values()):
            flush = getattr(node, "flush", None)
            if callable(flush):
                flush()
                self.spin_until_idle()

    def shutdown(self) -> None:
        """:meth:`flush`, then destroy every node."""
        self.flush()
        for node in list(self.nodes.values()):
            node.destroy_node()
