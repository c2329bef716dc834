"""bag_replay: play a bag into its topics with the recorded stamps and drive ``/clock``.

Reads any bag :class:`~ikt_ros.io.bags.BagReader` reads (rosbag2 MCAP / sqlite3, bare files;
ROS 1 ``.bag`` offline only) and publishes its messages unchanged (header stamps as recorded)
in log-time order. Each tick first publishes ``rosgraph_msgs/Clock`` on ``/clock`` with the log
time it plays up to, then the messages up to there, so nodes with ``use_sim_time`` follow the
bag's clock. Under ROS the recorded CDR bytes are published as they are; offline they are
deserialised.

Pacing: a timer ticks every ``tick_s`` (this node's own clock: leave its ``use_sim_time``
false). With ``rate`` > 0 bag time runs ``rate`` times as fast as this clock; with ``rate`` 0
each tick advances ``step_s`` of bag time (jumping over stretches without messages), which is
as fast as possible offline (the offline host's wall clock jumps to the next tick) and about
``step_s / tick_s`` times real time under ROS. At most ``max_burst`` messages go out per tick.
After the last message ``/clock`` runs on for ``tail_s`` so that consumers' timers flush; then
the bag starts over (``loop``) or the node finishes (and exits when ``exit_on_end``). Under
``ros2 run`` a bag that cannot be opened ends the process with the error's exit code (BagError 5,
DataLossError 6) and one line on stderr.

Start-up: playback begins ``start_delay_s`` after the node starts and, with
``wait_for_subscribers``, only once every topic of ``wait_topics`` (comma-separated; "" = every
played topic) has a subscriber (a played topic: a QoS-compatible one, ``get_subscription_count``;
another, e.g. the transfer node's ``/ikt/trial_features``: any, ``count_subscribers``), as
``ros2 bag play --delay / --wait-for-all-acked`` help against messages lost before discovery.
If they are not matched within ``wait_timeout_s`` the node fails (exit code 2) naming them.
The replay launch file turns the wait on for the extractor's and transfer node's inputs.

End of the bag: right after the last message, a ``std_msgs/String`` holding the bag path is
published on ``end_of_stream_topic`` (/ikt/end_of_stream; "" = none), on which the feature
extractor flushes its last trial; ``/clock`` then runs on for ``tail_s``. A ``/clock`` recorded
in the bag is not played while ``publish_clock`` is true (two clocks would fight), and is
counted as skipped.

QoS: reliable, depth ``queue_depth``; transient local (latched) for topics recorded so and for
``AudioInfo`` (depth 1) and ``BehaviorEvent`` (depth 10), so that transient-local subscribers
connect. Parameters: ``bag_path``, ``rate`` (1.0), ``loop`` (false), ``topics`` ("" = all,
else comma-separated), ``publish_clock`` (true), ``tick_s`` (0.01), ``step_s`` (0.05),
``max_burst`` (1000), ``tail_s`` (1.0), ``exit_on_end`` (true), ``queue_depth`` (100),
``recover`` (false), ``start_delay_s`` (0.0), ``wait_for_subscribers`` (false),
``wait_topics`` (""), ``wait_timeout_s`` (30.0), ``end_of_stream_topic`` (/ikt/end_of_stream),
``diagnostics_period_s`` (1.0; wall clock), ``batch`` (true; offline only: decode
joint states, wrenches and audio a chunk ahead and hand runs of them to subscribers that take
batches, see :meth:`~ikt_ros.runtime.OfflineHost.route_batch`; false: message by message).
Only ``rate`` can be changed at run time.

Bad bags: a topic of unknown type is not played, and a topic recorded with two types plays
only the type of its first connection; both are logged and counted (``skipped <topic> ...`` on
``/diagnostics``). A damaged bag fails to open (the node reports the error) unless ``recover``
is true: then its intact part is played and ``lost messages (damaged bag)`` counts what the
damage cost (each damaged place is logged). Damage met while playing is counted as rejected
``bag DataLossError`` and playback ends there.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator
from typing import Any

from ikt_ros.errors import BagError, ConfigError, DataLossError, IktError
from ikt_ros.io import convert
from ikt_ros.io.bags import BagReader
from ikt_ros.io.batch_decode import Rows
from ikt_ros.io.lookahead import DecodedChunk, decoded_chunks
from ikt_ros.runtime.health import NodeHealth
from ikt_ros.runtime.node import NodeBase
from ikt_ros.runtime.params import UNBOUNDED, ParamRange, declare_in_range
from ikt_ros.runtime.qos import QosSpec, latched, reliable

__all__ = ["PARAMETER_RANGES", "BagReplay", "main"]

_NS = 1_000_000_000

PARAMETER_RANGES: dict[str, ParamRange] = {
    "rate": ParamRange(0.0, UNBOUNDED),
    "tick_s": ParamRange(1e-4, UNBOUNDED),
    "step_s": ParamRange(1e-6, UNBOUNDED),
    "max_burst": ParamRange(1, UNBOUNDED),
    "tail_s": ParamRange(0.0, UNBOUNDED),
    "queue_depth": ParamRange(1, UNBOUNDED),
    "start_delay_s": ParamRange(0.0, UNBOUNDED),
    "wait_timeout_s": ParamRange(0.0, UNBOUNDED),
    "diagnostics_period_s": ParamRange(0.0, UNBOUNDED),
}
"""Bounds of the numeric parameters (a ``ParameterDescriptor`` range under rclpy)."""
LATCHED_TYPES = {"audio_common_msgs/msg/AudioInfo": 1, "ikt_ros_msgs/msg/BehaviorEvent": 10}
"""Message types always published transient local, with their history depth."""


def recorded_latched(connection: Any) -> bool:
    """Whether a bag connection was recorded transient local (rosbag2) or latched (ROS 1)."""
    ext = getattr(connection, "ext", None)
    if int(getattr(ext, "latching", 0) or 0):
        return True
    for profile in getattr(ext, "offered_qos_profiles", None) or ():
        durability = getattr(profile, "durability", None)
        if getattr(durability, "name", "") == "TRANSIENT_LOCAL":
            return True
    return False


class BagReplay(NodeBase):
    """Plays a bag into the graph (see the module docstring)."""

    NODE_NAME = "bag_replay"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self._startup_parameters: set[str] = set()
        param = self._declare
        self.bag_path = param("bag_path", "")
        self.rate = float(param("rate", 1.0))
        self.loop = bool(param("loop", False))
        wanted = [t.strip() for t in param("topics", "").split(",") if t.strip()]
        self.publish_clock = bool(param("publish_clock", True))
        tick_s = param("tick_s", 0.01)
        self.step_ns = round(param("step_s", 0.05) * _NS)
        self.max_burst = param("max_burst", 1000)
        self.tail_ns = round(param("tail_s", 1.0) * _NS)
        self.exit_on_end = bool(param("exit_on_end", True))
        self.queue_depth = param("queue_depth", 100)
        self.recover = bool(param("recover", False))
        self.batch = bool(param("batch", True))
        self.start_delay_ns = round(param("start_delay_s", 0.0) * _NS)
        self.wait_for_subscribers = bool(param("wait_for_subscribers", False))
        self.wait_topics = [t.strip() for t in param("wait_topics", "").split(",") if t.strip()]
        self.wait_timeout_ns = round(param("wait_timeout_s", 30.0) * _NS)
        end_topic = param("end_of_stream_topic", "/ikt/end_of_stream")
        period = param("diagnostics_period_s", 1.0)

        self.health = NodeHealth(self, period_s=period)
        self.health.sources.append(self._report)
        self.played: Counter[str] = Counter()
        self.loops = 0
        self.finished = False
        self.error = ""
        self.publishers_: dict[str, Any] = {}
        self._bag: BagReader | None = None
        self._source: Iterator[tuple[Any, int, bytes]] | None = None
        self._chunked = False
        self._chunks: Iterator[DecodedChunk] | None = None
        self._chunk: DecodedChunk | None = None
        self._pos = 0
        self._next: tuple[Any, int, bytes] | None = None
        self._connections: list[Any] = []
        self._start_ns = self._end_ns = 0
        self._wall0: int | None = None
        self._target = 0
        self._clock_cls = self.get_message("rosgraph_msgs/msg/Clock")
        self._time_cls = self.get_message("builtin_interfaces/msg/Time")
        self._clock_pub = self.create_publisher(self._clock_cls, "/clock", reliable(10))
        self._end_cls = self.get_message("std_msgs/msg/String")
        self._end_pub = (self.create_publisher(self._end_cls, end_topic, reliable(10))
                         if end_topic else None)
        self._ended = False  # the end-of-stream marker of this pass went out
        self.started = not (self.start_delay_ns or self.wait_for_subscribers)
        """Whether playback began (after ``start_delay_s`` and the subscribers' match)."""
        self._created_ns = self.get_clock().now().nanoseconds
        self.add_on_set_parameters_callback(self.health.guard_parameters(self._on_parameters))
        self.add_post_set_parameters_callback(self._apply_parameters)
        self._decodable: dict[int, bool] = {}
        self._templates: dict[int, list[Any]] = {}
        self.failure: IktError | None = None
        """The error that stopped the node at start-up (its class gives the exit code)."""
        try:
            self._open(wanted)
        except IktError as err:
            self.failure = err
            self._fail(str(err))
            return
        self._send_guarded = self.health.guard("playback", self._send)
        self._publish_rows_guarded = self.health.guard("playback", self._publish_rows)
        self.timer = self.create_timer(tick_s, self.health.guard("timer:playback", self._tick))

    def _declare(self, name: str, default: Any) -> Any:
        if name != "rate":
            self._startup_parameters.add(name)
        return declare_in_range(self, name, default, PARAMETER_RANGES)

    def _on_parameters(self, params: list[Any]) -> Any:
        """Validation phase (rclpy's on-set callback): refuse, never apply."""
        result = self.get_message("rcl_interfaces/msg/SetParametersResult")
        for p in params:
            if p.name in self._startup_parameters:
                return result(successful=False,
                              reason=f"{p.name}: read at start-up; restart the node")
        return result(successful=True, reason="")

    def _apply_parameters(self, params: list[Any]) -> None:
        """Apply phase (post-set): the set was accepted."""
        for p in params:
            if p.name == "rate":
                self.rate = float(p.value)
                self._wall0 = None  # re-anchor the pacing at the current position

    # -- opening ---------------------------------------------------------------------------------

    def _open(self, wanted: list[str]) -> None:
        if not self.bag_path:
            raise BagError("no bag_path set")
        bag = BagReader(self.bag_path, recover=self.recover)
        bag.open()
        self._bag = bag
        for loss in bag.losses:
            self.get_logger().warning(f"{self.bag_path}: data lost: {loss}")
        if bag.losses:
            self.health.counters["lost messages (damaged bag)"] += bag.lost_messages
            self.health.counters["damaged places in the bag"] += len(bag.losses)
        if self.backend == "rclpy" and bag.format == "rosbag1":
            raise BagError(f"{self.bag_path}: ROS 1 bags can be replayed offline only (ikt "
                           "replay); convert it with rosbags-convert for ROS 2")
        infos = bag.topics
        missing = [t for t in wanted if t.lstrip("/") not in {k.lstrip("/") for k in infos}]
        if missing:
            self.get_logger().warning(f"{self.bag_path}: no topic {', '.join(missing)} in the bag")
        first_type: dict[str, str] = {}
        for conn in bag.select(wanted or None):
            if conn.topic == "/clock" and self.publish_clock:
                self.get_logger().warning(
                    f"{conn.topic}: recorded in the bag; not played next to bag_replay's own "
                    "clock (set publish_clock:=false to play the recorded one)")
                self.health.counters["skipped /clock (recorded; bag_replay publishes its own)"] \
                    += conn.msgcount
                continue
            if not bag.is_known(conn.msgtype):
                self.get_logger().warning(f"{conn.topic}: unknown type {conn.msgtype}; "
                                          f"{conn.msgcount} messages skipped")
                self.health.counters[f"skipped {conn.topic} (unknown type {conn.msgtype})"] += \
                    conn.msgcount
                continue
            kept = first_type.setdefault(conn.topic, conn.msgtype)
            if conn.msgtype != kept:
                self.get_logger().warning(
                    f"{conn.topic}: recorded with two types, {kept} and {conn.msgtype}; playing "
                    f"{kept} only, {conn.msgcount} messages of {conn.msgtype} skipped")
                self.health.counters[f"skipped {conn.topic} (second type {conn.msgtype})"] += \
                    conn.msgcount
                continue
            if conn.topic not in self.publishers_:
                try:
                    cls = self.get_message(conn.msgtype)
                except IktError as err:
                    self.get_logger().warning(f"{conn.topic}: {err}; skipped")
                    continue
                self.publishers_[conn.topic] = self.create_publisher(
                    cls, conn.topic, self._qos(conn))
            self._connections.append(conn)
        self._start_ns = bag.start_ns or 0
        self._end_ns = bag.end_ns or 0
        self._restart()
        self.get_logger().info(
            f"playing {self.bag_path} ({bag.format}, {len(self.publishers_)} topics, "
            f"{(self._end_ns - self._start_ns) / 1e9:.1f} s) at rate "
            f"{self.rate:g}{' (as fast as possible)' if self.rate == 0 else ''}")

    def _qos(self, conn: Any) -> QosSpec:
        if conn.msgtype in LATCHED_TYPES:
            return latched(LATCHED_TYPES[conn.msgtype])
        if recorded_latched(conn):
            return latched(1)
        return reliable(self.queue_depth)

    def _restart(self) -> None:
        assert self._bag is not None
        self._chunked = self.backend != "rclpy" and self.batch
        if self._chunked:
            self._source = None
            self._chunks = decoded_chunks(self._bag, self._connections, self._decodable_type)
            self._chunk = None
            self._pos = 0
            self._load_chunk()
            self._next = None
        else:
            self._source = self._bag.raw_messages(self._connections)
            self._next = next(self._source, None)
        self._wall0 = None
        self._target = self._start_ns - self.step_ns
        self._ended = False

    def _fail(self, message: str) -> None:
        self.error = message
        self.get_logger().error(f"bag_replay: {message}")
        self.health.set_error(message)
        self._close()
        self.finished = True
        self.done = self.exit_on_end

    def _close(self) -> None:
        bag, self._bag = self._bag, None
        self._source = None
        self._chunks, self._chunk = None, None
        if bag is not None:
            bag.close()

    # -- playback --------------------------------------------------------------------------------

    def _unmatched(self) -> list[str]:
        """``wait_topics`` (default: every played topic) that no subscriber has matched yet."""
        out = []
        for topic in self.wait_topics or list(self.publishers_):
            pub = self.publishers_.get(topic) or self.publishers_.get("/" + topic.lstrip("/"))
            count = (pub.get_subscription_count() if pub is not None
                     else self.count_subscribers(topic))
            if not count:
                out.append(topic)
        return out

    def _ready(self, now: int) -> bool:
        """Whether playback may begin (start delay over, subscribers matched)."""
        waited = now - self._created_ns
        if waited < self.start_delay_ns:
            return False
        if self.wait_for_subscribers:
            missing = self._unmatched()
            if missing:
                if waited >= self.start_delay_ns + self.wait_timeout_ns:
                    err = ConfigError(
                        f"no subscriber matched {', '.join(missing)} within "
                        f"{self.wait_timeout_ns / _NS:g} s (wait_for_subscribers): are the "
                        "consumers running, with the bag's topic names and a compatible QoS? "
                        "(wait_for_subscribers:=false plays anyway)")
                    self.failure = err
                    self._fail(str(err))
                return False
        self.started = True
        self.get_logger().info(f"{self.bag_path}: starting playback after "
                               f"{waited / _NS:.1f} s")
        return True

    def _tick(self) -> None:
        if self.finished or self._bag is None:
            return
        now = self.get_clock().now().nanoseconds
        if not self.started and not self._ready(now):
            return
        if self.rate > 0:
            if self._wall0 is None:
                self._wall0 = now - round((max(self._target, self._start_ns) - self._start_ns)
                                           / self.rate)
            target = self._start_ns + round((now - self._wall0) * self.rate)
        else:
            target = self._target + self.step_ns
            upcoming = self._upcoming_ns()
            if upcoming is not None and upcoming > target:
                target = upcoming
        target = max(target, self._target)
        if self._chunked:
            self._tick_chunks(target)
            return
        batch: list[tuple[Any, int, bytes]] = []
        while self._next is not None and self._next[1] <= target:
            if len(batch) == self.max_burst:
                target = self._next[1] - 1  # the clock waits for what is still to send
                break
            batch.append(self._next)
            try:
                self._next = next(self._source) if self._source is not None else None
            except StopIteration:
                self._next = None
            except DataLossError as err:
                self.health.reject("bag", "DataLossError", str(err))
                self._next = None
        self._target = target
        if self.publish_clock:  # the clock leads, as with ros2 bag play
            self._clock_pub.publish(self._clock_msg(target))
        for item in batch:  # one failing message must not cost the rest of the batch
            self._send_guarded(*item)
        self._after_tick(target, self._next is None)

    def _clock_msg(self, t_ns: int) -> Any:
        """``rosgraph_msgs/Clock`` at ``t_ns`` (the message classes looked up once)."""
        return self._clock_cls(clock=convert.time_msg(t_ns, self._time_class))

    def _time_class(self, _name: str) -> Any:
        return self._time_cls

    def _upcoming_ns(self) -> int | None:
        """Log time of the next message to play (None: none left)."""
        if self._chunked:
            chunk = self._chunk
            return None if chunk is None else int(chunk.times[self._pos])
        return None if self._next is None else int(self._next[1])

    def _after_tick(self, target: int, drained: bool) -> None:
        if drained and not self._ended:
            self._ended = True
            if self._end_pub is not None:  # the consumers flush their last trial on it
                self._end_pub.publish(self._end_cls(data=str(self.bag_path)))
                self.health.counters["end-of-stream markers sent"] += 1
        if drained and target >= self._end_ns + self.tail_ns:
            self._end_of_bag()

    def _send(self, conn: Any, t_ns: int, raw: Any) -> None:
        pub = self.publishers_.get(conn.topic)
        if pub is None:
            return
        if self.backend == "rclpy":
            pub.publish(bytes(raw))
        else:
            assert self._bag is not None
            try:
                msg = self._bag.deserialize(raw, conn.msgtype)
            except DataLossError as err:
                self.health.reject(conn.topic, "undecodable", f"log time {t_ns}: {err}")
                return
            pub.publish(msg)
        self.played[conn.topic] += 1

    # -- offline batches (issue 16): the bag decoded a chunk ahead -----------------------------

    def _load_chunk(self) -> None:
        """Make the next chunk with messages current (``_chunk`` None: the bag is played)."""
        self._chunk, self._pos = None, 0
        if self._chunks is None:
            return
        try:
            chunk = next(self._chunks, None)
        except DataLossError as err:
            self.health.reject("bag", "DataLossError", str(err))
            chunk = None
        if chunk is None:
            self._chunks = None
        self._chunk = chunk

    def _tick_chunks(self, target: int) -> None:
        """One tick of the offline batch path: as :meth:`_tick`'s message loop (``max_burst``,
        the clock leads), with the messages taken a span of a decoded chunk at a time."""
        spans: list[tuple[Any, int, int]] = []
        room = self.max_burst
        while self._chunk is not None:
            chunk, pos = self._chunk, self._pos
            stop = chunk.upto(target)
            if stop - pos > room:  # the clock waits for what is still to send
                stop = pos + room
                target = int(chunk.times[stop]) - 1
            if stop > pos:
                spans.append((chunk, pos, stop))
                room -= stop - pos
                self._pos = stop
            if stop < chunk.n:
                break
            self._load_chunk()
        self._target = target
        if self.publish_clock:  # the clock leads, as with ros2 bag play
            self._clock_pub.publish(self._clock_msg(target))
        for chunk, pos, stop in spans:
            self._send_span(chunk, pos, stop)
        self._after_tick(target, self._chunk is None)

    def _send_span(self, chunk: DecodedChunk, start: int, stop: int) -> None:
        """Publish messages ``start..stop-1`` of ``chunk``: each decoded run of a topic whose
        subscribers all take batches as one :class:`~ikt_ros.io.batch_decode.Rows` delivery
        (each topic in stamp order), the other messages one by one in log-time order first."""
        rows: list[tuple[Any, Rows]] = []
        singles = chunk.singles_in(start, stop)
        extra = False
        for run in chunk.runs:
            lo, hi = run.rows_in(start, stop)
            if lo == hi:
                continue
            if self._batchable(run.conn):
                rows.append((run.conn, Rows(run.block, lo, hi)))
            else:
                singles += run.index[lo:hi].tolist()
                extra = True
        if extra:
            singles.sort()
        conns, times, raws = chunk.conns, chunk.times, chunk.raws
        for i in singles:
            self._send_guarded(conns[i], int(times[i]), raws[i])
        for conn, part in rows:
            self._publish_rows_guarded(conn, part)

    def _publish_rows(self, conn: Any, part: Rows) -> None:
        self.publishers_[conn.topic].publish_batch(part)
        self.played[conn.topic] += part.n

    def _decodable_type(self, conn: Any) -> bool:
        known = self._decodable.get(id(conn))
        if known is None:
            known = self._decodable[id(conn)] = (self._bag is not None
                                                 and self._bag.batch_decodable(conn.msgtype))
        return known

    def _batchable(self, conn: Any) -> bool:
        pub = self.publishers_.get(conn.topic)
        host = getattr(self, "host", None)
        return pub is not None and host is not None and bool(host.accepts_batches(pub))

    def _end_of_bag(self) -> None:
        total = sum(self.played.values())
        if self.loop:
            self.loops += 1
            self.get_logger().info(f"{self.bag_path}: loop {self.loops} done, starting over")
            self._restart()
            return
        self.get_logger().info(f"{self.bag_path}: finished, {total} messages played")
        self.finished = True
        self.timer.cancel()
        self._close()
        self.done = self.exit_on_end

    def _report(self) -> list[tuple[str, object]]:
        out: list[tuple[str, object]] = [("bag", self.bag_path), ("loops", self.loops),
                                         ("finished", self.finished)]
        out += [(f"played {t}", n) for t, n in sorted(self.played.items())]
        return out

    def destroy_node(self) -> Any:
        """Close the bag, then destroy the node."""
        self._close()
        return super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """``ros2 run ikt_ros bag_replay --ros-args -p bag_path:=BAG``."""
    from ikt_ros.runtime.rclpy_host import spin

    spin(BagReplay, args)
