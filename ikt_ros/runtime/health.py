"""Callback guards, counters and ``/diagnostics`` for the ikt_ros nodes (both hosts).

One bad message must not stop a node. Every subscription, service and timer callback of the
ikt_ros nodes is wrapped by :meth:`NodeHealth.guard`::

    health = NodeHealth(node, period_s=1.0)               # publishes /diagnostics every second
    node.create_subscription(cls, topic, health.guard(topic, self.on_msg), qos)
    health.reject(topic, "nonfinite", "force holds NaN")  # a node's own refusal

- an :class:`~ikt_ros.errors.IktError` (a malformed message, a bundle refusing features, ...)
  is counted under ``(topic, cause)`` with the error class as cause (``MessageError``) and logged
  as a warning; any other exception is a bug in ikt_ros: counted as ``internal:<Type>`` and
  logged as an error with its traceback. Either way the callback returns and the node goes on.
- parameter callbacks are wrapped by :meth:`NodeHealth.guard_parameters`: an exception refuses
  the change (``successful=False`` with the error) and is counted under ``parameters``.
- logging is rate limited per ``(topic, cause)``: the first occurrence is logged, then at most one
  line per ``log_interval_s`` (wall time) saying how many were suppressed in between.
- :meth:`NodeHealth.publish` sends one ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics``: a
  status named after the node whose level is ERROR while an error is set (:meth:`set_error`),
  WARN when messages were rejected (or, offline, dropped from a full subscription queue) since
  the previous report, or while a ``warnings`` source names a standing problem (e.g. audio
  without AudioInfo, an incompatible QoS), else OK, with key/value pairs ``received <topic>``,
  ``rejected <topic> <cause>``, ``dropped <topic> (queue full)`` (offline host only: rclpy does
  not report drops), the node's counters and whatever the node's ``sources`` add. Offline, call
  it any time ("on demand"); it returns the message. The period runs on the wall (steady) clock
  (``create_wall_timer``), not the node clock: under ``use_sim_time`` a paused or finished replay
  stops ``/clock``, and diagnostics must not stop with it.
- incompatible QoS: both hosts tell :meth:`NodeHealth.incompatible_qos` when an endpoint of the
  node cannot match another's QoS (rclpy: the ``incompatible_qos`` event callbacks registered by
  :mod:`~ikt_ros.runtime.rclpy_host`); counted as ``incompatible QoS <topic>`` and reported WARN.
"""

from __future__ import annotations

import time
import traceback
from collections import Counter
from collections.abc import Callable, Iterable
from typing import Any, TypeVar

from ikt_ros.errors import IktError
from ikt_ros.io import convert
from ikt_ros.runtime.qos import reliable

__all__ = ["DIAGNOSTICS_TOPIC", "NodeHealth"]

DIAGNOSTICS_TOPIC = "/diagnostics"
F = TypeVar("F", bound=Callable[..., Any])


class _RateLimit:
    """Per-key log throttle: (log now?, occurrences suppressed since the last line)."""

    def __init__(self, interval_s: float) -> None:
        self.interval_s = interval_s
        self._last: dict[tuple[str, str], float] = {}
        self._suppressed: Counter[tuple[str, str]] = Counter()

    def check(self, key: tuple[str, str]) -> tuple[bool, int]:
        now = time.monotonic()
        last = self._last.get(key)
        if last is not None and now - last < self.interval_s:
            self._suppressed[key] += 1
            return False, 0
        self._last[key] = now
        return True, self._suppressed.pop(key, 0)


class NodeHealth:
    """Guards, counts and reports one node's callbacks (see the module docstring).

    :param node: the node (either host); its logger, clock and ``get_message`` are used.
    :param hardware_id: the ``hardware_id`` of the diagnostic status (e.g. the robot name).
    :param period_s: publish diagnostics every ``period_s`` of wall (steady) time (0: only on
        demand).
    :param log_interval_s: at most one log line per (topic, cause) per this many seconds.
    """

    def __init__(self, node: Any, *, hardware_id: str = "", period_s: float = 1.0,
                 log_interval_s: float = 10.0) -> None:
        self.node = node
        self.hardware_id = hardware_id
        self.received: Counter[str] = Counter()
        self.rejected: dict[str, Counter[str]] = {}
        self.counters: Counter[str] = Counter()
        """Named counts a node keeps (``trials published``, ...), reported as they are."""
        self.sources: list[Callable[[], Iterable[tuple[str, object]]]] = []
        """Callables returning extra (key, value) pairs for the report."""
        self.warnings: list[Callable[[], str | None]] = []
        """Callables naming a standing problem (or None); any makes the report WARN."""
        self.qos_problems: dict[str, str] = {}
        """Incompatible QoS met, by topic (the latest detail)."""
        self.error = ""
        self.reports = 0
        self._limit = _RateLimit(log_interval_s)
        self._reported_rejections = 0
        self._reported_drops = 0
        self._array = node.get_message("diagnostic_msgs/msg/DiagnosticArray")
        self._status = node.get_message("diagnostic_msgs/msg/DiagnosticStatus")
        self._key_value = node.get_message("diagnostic_msgs/msg/KeyValue")
        self._pub = node.create_publisher(self._array, DIAGNOSTICS_TOPIC, reliable(10))
        self._timer = (node.create_wall_timer(period_s,
                                              self.guard("timer:diagnostics", self.publish))
                       if period_s > 0 else None)
        node.qos_listener = self.incompatible_qos

    # -- guarding ------------------------------------------------------------------------------

    def guard(self, topic: str, callback: F) -> F:
        """``callback`` wrapped: exceptions are counted under ``topic`` and logged, not raised.

        Subscription callbacks (one argument) also count ``received <topic>``; a failing service
        callback (two arguments: request, response) returns its response with ``success`` false
        and the error as ``message``.
        """

        def guarded(*args: Any) -> Any:
            if len(args) == 1:
                self.received[topic] += 1
            try:
                return callback(*args)
            except Exception as err:  # noqa: BLE001 - keep the node alive, say so
                self._count_failure(topic, err)
                failure = err
            if len(args) != 2:
                return None
            response = args[1]  # a service: answer the failure rather than leave it blank
            if hasattr(response, "success"):
                response.success = False
            if hasattr(response, "message"):
                response.message = f"{type(failure).__name__}: {failure}"
            return response

        guarded.__name__ = getattr(callback, "__name__", "guarded")
        guarded.__doc__ = callback.__doc__
        return guarded  # type: ignore[return-value]

    def guard_parameters(self, callback: F) -> F:
        """A parameter callback wrapped: an exception refuses the change (counted, logged).

        The node keeps its current values; the caller gets ``successful=False`` and the error.
        Counted under ``parameters``.
        """
        result_cls = self.node.get_message("rcl_interfaces/msg/SetParametersResult")

        def guarded(params: Any) -> Any:
            try:
                return callback(params)
            except Exception as err:  # noqa: BLE001 - refuse the change, keep running
                self._count_failure("parameters", err)
                failure = err
            return result_cls(successful=False, reason=f"{type(failure).__name__}: {failure}")

        guarded.__name__ = getattr(callback, "__name__", "guarded")
        return guarded  # type: ignore[return-value]

    def reject(self, topic: str, cause: str, message: str) -> None:
        """Count a refused message under ``(topic, cause)`` and log it (rate limited)."""
        self.rejected.setdefault(topic, Counter())[cause] += 1
        log_now, suppressed = self._limit.check((topic, cause))
        if log_now:
            more = f" ({suppressed} more since the last report)" if suppressed else ""
            self.node.get_logger().warning(f"{topic}: rejected ({cause}): {message}{more}")

    def _count_failure(self, topic: str, err: Exception) -> None:
        """Count ``err``: an ``IktError`` as a rejected input, anything else as a bug."""
        if isinstance(err, IktError):
            self.reject(topic, type(err).__name__, str(err))
        else:
            self._internal(topic, err)

    def _internal(self, topic: str, err: Exception) -> None:
        cause = f"internal:{type(err).__name__}"
        self.rejected.setdefault(topic, Counter())[cause] += 1
        log_now, suppressed = self._limit.check((topic, cause))
        if log_now:
            more = f" ({suppressed} more since the last report)" if suppressed else ""
            text = "".join(traceback.format_exception(type(err), err, err.__traceback__))
            self.node.get_logger().error(f"{topic}: unexpected error{more}: {err}\n{text}")

    def incompatible_qos(self, topic: str, detail: str) -> None:
        """An endpoint on ``topic`` cannot match another's QoS: count, log, report WARN."""
        self.counters[f"incompatible QoS {topic}"] += 1
        self.qos_problems[topic] = detail
        self.node.get_logger().warning(f"{topic}: incompatible QoS, no messages pass between "
                                       f"these endpoints: {detail}")

    def standing_warnings(self) -> list[str]:
        """The standing problems the report names (incompatible QoS, the nodes' own)."""
        out = [f"incompatible QoS on {t}: {d}" for t, d in sorted(self.qos_problems.items())]
        for source in self.warnings:
            text = source()
            if text:
                out.append(text)
        return out

    def set_error(self, message: str) -> None:
        """Report ERROR with ``message`` until :meth:`clear_error`."""
        self.error = message

    def clear_error(self) -> None:
        """Back to OK / WARN."""
        self.error = ""

    # -- reporting -----------------------------------------------------------------------------

    def total_rejected(self) -> int:
        """Messages rejected so far, all topics and causes."""
        return sum(sum(c.values()) for c in self.rejected.values())

    def rejected_by_topic(self) -> dict[str, dict[str, int]]:
        """``{topic: {cause: count}}``, sorted."""
        return {t: dict(sorted(c.items())) for t, c in sorted(self.rejected.items())}

    def dropped(self) -> dict[str, int]:
        """Messages dropped from the node's full subscription queues, by topic (offline)."""
        drops = getattr(self.node, "queue_drops", None)
        return dict(drops()) if callable(drops) else {}

    def values(self) -> list[tuple[str, str]]:
        """The key/value pairs of the report."""
        out = [(f"received {t}", str(n)) for t, n in sorted(self.received.items())]
        for topic, causes in sorted(self.rejected.items()):
            out += [(f"rejected {topic} {c}", str(n)) for c, n in sorted(causes.items())]
        out += [(f"dropped {t} (queue full)", str(n)) for t, n in sorted(self.dropped().items())]
        out += [(k, str(v)) for k, v in sorted(self.counters.items())]
        for source in self.sources:
            out += [(str(k), str(v)) for k, v in source()]
        return out

    def publish(self) -> Any:
        """Publish (and return) one ``DiagnosticArray`` with this node's status."""
        total = self.total_rejected()
        new = total - self._reported_rejections
        self._reported_rejections = total
        drops = sum(self.dropped().values())
        new_drops = drops - self._reported_drops
        self._reported_drops = drops
        cls = self._status
        standing = self.standing_warnings()
        if self.error:
            level, message = cls.ERROR, self.error
        elif new or new_drops or standing:
            parts = [f"{new} messages rejected"] if new else []
            parts += [f"{new_drops} dropped from full queues"] if new_drops else []
            text = [f"{' and '.join(parts)} since the last report"] if parts else []
            level, message = cls.WARN, "; ".join(text + standing)
        else:
            level, message = cls.OK, f"ok ({total} messages rejected in total)"
        pairs = [self._key_value(key=k, value=v) for k, v in self.values()]
        status = cls(level=level, name=f"ikt_ros: {self.node.get_name()}", message=message,
                     hardware_id=self.hardware_id, values=pairs)
        now = self.node.get_clock().now().nanoseconds
        msg = self._array(header=convert.header_msg(now, "", self.node.get_message),
                          status=[status])
        self._pub.publish(msg)
        self.reports += 1
        return msg
