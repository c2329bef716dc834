"""Message <-> record conversion, shared by the live nodes and bag replay.

Duck-typed: the functions read fields by name, so the same code accepts rclpy messages (under
ROS) and rosbags messages (offline, from :class:`ikt_ros.io.bags.BagReader`). Constructors take a
``lookup`` (type name -> message class; default :func:`ikt_ros.io.schemas.msg_class`), so under ROS
the runtime passes its ``get_message`` and gets rclpy messages. Every message is constructed with
every field as a keyword. Malformed messages raise :class:`MessageError` naming the field.

Message -> record::

    stamp_to_ns(stamp) -> int                     # builtin_interfaces/Time -> int ns
    header_ns(msg) -> int                         # msg.header.stamp -> int ns
    JointStateConverter(joints, aliases=None, fields=...)  # conv(msg) -> JointSample | None
    joint_state_to_sample(msg, joints) -> JointSample
    wrench_to_sample(msg) -> WrenchSample
    audio_format_from_msg(info) -> AudioFormat
    audio_payload(msg) -> tuple[int | None, bytes]   # AudioDataStamped / AudioData
    behavior_event_to_record(msg) -> BehaviorEventRecord

Record -> message::

    time_msg(t_ns, lookup) / header_msg(t_ns, frame_id, lookup)
    joint_state_msg(sample, names, *, frame_id="", lookup)
    wrench_msg(sample, *, frame_id="", lookup)
    audio_msg(data, t_ns, *, frame_id="", lookup)          # -> AudioDataStamped
    audio_info_msg(fmt, *, lookup)                         # -> AudioInfo
    behavior_event_msg(record, *, frame_id="", lookup)     # -> ikt_ros_msgs/BehaviorEvent

Joint state rules (``JointState`` -> :class:`JointSample`, arrays ``(J,)`` float64 in the
profile's joint order):

- joints are matched by NAME (``aliases`` maps message names to profile names); message order
  does not matter; joints the profile does not list are ignored;
- a profile joint missing from the message is NaN in all three arrays and counted in
  ``stats.missing[joint]``;
- ``position`` / ``velocity`` / ``effort`` may be empty or shorter than ``name`` (ROS allows
  empty arrays): joints without a value are NaN (counted in ``stats.short[field]``); an array
  *longer* than ``name`` or a repeated joint name is malformed (:class:`MessageError`);
- NaN and +/-Inf values are stored as NaN (``stats.nonfinite`` counts them), so downstream code
  sees one "no value" marker; so are finite values beyond the plausible bound ``max_abs``
  (default :data:`ikt_ros.limits.MAX_ABS_EFFORT`, a profile's ``plausible.effort``; counted in
  ``stats.implausible``): an effort of 1e300 is a driver bug, not a measurement;
- a message holding none of the profile's joints (another publisher on the same topic, e.g. a
  gripper) gives ``None`` from :class:`JointStateConverter` and counts in ``stats.foreign``.
"""

from __future__ import annotations

import array
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from ikt_ros.errors import MessageError
from ikt_ros.io import schemas
from ikt_ros.limits import MAX_ABS_EFFORT
from ikt_ros.records import (
    AudioFormat,
    BehaviorEventRecord,
    EventPhase,
    F64Array,
    JointSample,
    WrenchSample,
    label_problem,
)

MsgLookup = Callable[[str], Any]
"""Type name (``'sensor_msgs/msg/JointState'``) -> message class."""

NS_PER_S = 1_000_000_000
_JOINT_FIELDS = ("position", "velocity", "effort")


def _field(msg: Any, name: str, where: str) -> Any:
    try:
        return getattr(msg, name)
    except AttributeError:
        raise MessageError(f"{where}: missing field {name!r}") from None


# -- time --------------------------------------------------------------------------------------


def stamp_to_ns(stamp: Any, where: str = "stamp") -> int:
    """``builtin_interfaces/Time`` (``sec``, ``nanosec``) -> integer nanoseconds."""
    sec = _field(stamp, "sec", where)
    nanosec = _field(stamp, "nanosec", where)
    try:
        sec_i, nsec_i = int(sec), int(nanosec)
    except (TypeError, ValueError):
        raise MessageError(f"{where}: sec and nanosec must be integers") from None
    if not 0 <= nsec_i < NS_PER_S:
        raise MessageError(f"{where}.nanosec: expected 0 <= nanosec < 1e9, got {nsec_i}")
    return sec_i * NS_PER_S + nsec_i


def type_label(msg: Any) -> str:
    """The short type name of ``msg`` for error texts: ``JointState`` under rclpy and offline.

    rosbags names its classes ``sensor_msgs__msg__JointState``, rclpy ``JointState``; an error
    about one bad message reads the same whichever path decoded it.
    """
    return type(msg).__name__.rsplit("__", 1)[-1]


def header_ns(msg: Any) -> int:
    """The header stamp of ``msg`` in integer nanoseconds."""
    name = type_label(msg)
    where = f"{name}.header"
    return stamp_to_ns(_field(_field(msg, "header", name), "stamp", where), f"{where}.stamp")


def time_msg(t_ns: int, lookup: MsgLookup = schemas.msg_class) -> Any:
    """Integer nanoseconds -> ``builtin_interfaces/msg/Time`` (floor division for t < 0)."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    return lookup("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def header_msg(t_ns: int, frame_id: str = "", lookup: MsgLookup = schemas.msg_class) -> Any:
    """``std_msgs/msg/Header`` stamped ``t_ns`` (int ns)."""
    return lookup("std_msgs/msg/Header")(stamp=time_msg(t_ns, lookup), frame_id=frame_id)


# -- joint states ------------------------------------------------------------------------------


@dataclass
class JointStats:
    """What :class:`JointStateConverter` saw: counts of messages and of missing values."""

    messages: int = 0
    foreign: int = 0
    missing: Counter[str] = field(default_factory=Counter)
    short: Counter[str] = field(default_factory=Counter)
    nonfinite: int = 0
    implausible: int = 0
    max_abs: float = MAX_ABS_EFFORT

    def summary(self) -> str:
        """One line for logs, e.g. ``"120 messages; missing: wrist_3_joint x120"``."""
        parts = [f"{self.messages} messages"]
        if self.foreign:
            parts.append(f"{self.foreign} without any profile joint")
        if self.missing:
            parts.append("missing: " + ", ".join(f"{j} x{n}" for j, n in self.missing.items()))
        if self.short:
            parts.append("short arrays: " + ", ".join(f"{f} x{n}" for f, n in self.short.items()))
        if self.nonfinite:
            parts.append(f"{self.nonfinite} NaN/Inf values")
        if self.implausible:
            parts.append(f"{self.implausible} implausible values (|value| > {self.max_abs:g}, "
                         "dropped as NaN)")
        return "; ".join(parts)


class JointStateConverter:
    """``sensor_msgs/JointState`` -> :class:`JointSample` in a fixed joint order.

    ``joints``: profile joint names (feature order, length ``J``); ``aliases``: message joint name
    -> profile joint name. The name -> index mapping is cached per distinct ``name`` list, so a
    steady stream costs one numpy gather per converted field and message. ``fields``: which of
    position, velocity, effort to convert; the others are all NaN in every sample (one shared,
    read-only array: the feature pipeline reads effort only, and skipping the other two is a
    tenth of a replay's time). See the module docstring for the rules.
    """

    def __init__(self, joints: Sequence[str], aliases: Mapping[str, str] | None = None, *,
                 fields: Sequence[str] = _JOINT_FIELDS,
                 max_abs: float = MAX_ABS_EFFORT) -> None:
        self.joints = tuple(joints)
        if len(set(self.joints)) != len(self.joints):
            raise MessageError(f"joint names must be unique, got {list(self.joints)}")
        unknown = [f for f in fields if f not in _JOINT_FIELDS]
        if unknown or not fields:
            raise MessageError(f"JointState fields {list(fields)}: expected some of "
                               f"{', '.join(_JOINT_FIELDS)}")
        self.fields = frozenset(fields)
        self._unconverted = np.full(len(self.joints), np.nan)
        self._unconverted.flags.writeable = False
        self.aliases = dict(aliases or {})
        self.stats = JointStats(max_abs=float(max_abs))
        self._index = {name: i for i, name in enumerate(self.joints)}
        self._names: tuple[str, ...] | None = None
        self._src = np.zeros(0, dtype=np.intp)
        self._dst = np.zeros(0, dtype=np.intp)
        self._missing: tuple[str, ...] = ()
        self._in_order = False

    def _map(self, names: tuple[str, ...]) -> None:
        if not all(isinstance(n, str) for n in names):
            raise MessageError("JointState.name: expected a sequence of strings")
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise MessageError(f"JointState.name: joint names repeated: {', '.join(dup)}")
        src, dst = [], []
        for i, name in enumerate(names):
            j = self._index.get(self.aliases.get(name, name))
            if j is not None:
                src.append(i)
                dst.append(j)
        self._src = np.asarray(src, dtype=np.intp)
        self._dst = np.asarray(dst, dtype=np.intp)
        present = set(dst)
        self._missing = tuple(j for i, j in enumerate(self.joints) if i not in present)
        self._names = names
        # The common case: exactly the profile's joints, in its order (no gather needed).
        self._in_order = len(names) == len(self.joints) and dst == list(range(len(self.joints))) \
            and src == dst

    def __call__(self, msg: Any) -> JointSample | None:
        """Convert one message; ``None`` when it holds none of the profile's joints."""
        names = tuple(_field(msg, "name", "JointState"))
        if names != self._names:
            self._map(names)
        t_ns = header_ns(msg)
        stats = self.stats
        stats.messages += 1
        if self._src.size == 0:
            stats.foreign += 1
            return None
        for joint in self._missing:
            stats.missing[joint] += 1
        arrays = [self._gather(msg, name, len(names)) if name in self.fields
                  else self._unconverted for name in _JOINT_FIELDS]
        return JointSample(t_ns=t_ns, position=arrays[0], velocity=arrays[1], effort=arrays[2])

    def _gather(self, msg: Any, name: str, n_names: int) -> F64Array:
        values = _float_array(_field(msg, name, "JointState"), f"JointState.{name}")
        if values.size > n_names:
            raise MessageError(f"JointState.{name}: {values.size} values for {n_names} names")
        in_order = self._in_order and values.size == n_names
        src, dst = self._src, self._dst
        if values.size < n_names:  # ROS allows empty arrays; shorter ones are tolerated too.
            keep = src < values.size
            if not keep.all():
                self.stats.short[name] += 1
            src, dst = src[keep], dst[keep]
        # Both are copies: the message's buffer is not ours to keep.
        taken: F64Array = values.copy() if in_order else values[src]
        bad = ~np.isfinite(taken)
        if bad.any():
            self.stats.nonfinite += int(bad.sum())
            taken[bad] = np.nan
        absurd = np.abs(taken) > self.stats.max_abs  # NaN compares False
        if absurd.any():  # finite but no sensor reads this: a driver bug, not data
            self.stats.implausible += int(absurd.sum())
            taken[absurd] = np.nan
        if in_order:  # already in the profile's order: nothing to scatter
            return taken
        out = np.full(len(self.joints), np.nan)
        out[dst] = taken
        return out


@dataclass
class JointBlockCounts:
    """What :func:`convert_joint_block` would add to :class:`JointStats` for ``n`` messages,
    kept per row, so that a consumer handing the rows on in parts counts each part when it
    hands it on (:meth:`add_to`)."""

    n: int
    foreign: bool = False
    missing: tuple[str, ...] = ()
    short: tuple[str, ...] = ()
    nonfinite: npt.NDArray[np.int64] | None = None
    """Cumulative NaN/Inf values before each row ``(n + 1,)``; None: none at all."""
    implausible: npt.NDArray[np.int64] | None = None
    """Cumulative implausible values before each row ``(n + 1,)``; None: none at all."""

    def add_to(self, stats: JointStats, start: int = 0, stop: int | None = None) -> None:
        """Count rows ``start..stop-1`` into ``stats``, as converting them one by one would."""
        stop = self.n if stop is None else stop
        m = stop - start
        if m <= 0:
            return
        stats.messages += m
        if self.foreign:
            stats.foreign += m
            return
        for joint in self.missing:
            stats.missing[joint] += m
        for name in self.short:
            stats.short[name] += m
        if self.nonfinite is not None:
            stats.nonfinite += int(self.nonfinite[stop] - self.nonfinite[start])
        if self.implausible is not None:
            stats.implausible += int(self.implausible[stop] - self.implausible[start])


def _per_row(mask: npt.NDArray[np.bool_]) -> npt.NDArray[np.int64]:
    out = np.zeros(mask.shape[0] + 1, dtype=np.int64)
    np.cumsum(mask.sum(axis=1), out=out[1:])
    return out


def convert_joint_block(
    conv: JointStateConverter, names: Sequence[str], values: Mapping[str, F64Array],
    *, counts: list[JointBlockCounts] | None = None,
) -> dict[str, F64Array] | None:
    """``n`` messages of one layout at once: what ``conv`` gives for each, stacked.

    ``values``: per field, ``(n, k)`` as in the messages (``k`` values for ``len(names)``
    names). Returns per field ``(n, J)`` in the profile's order, or ``None`` when the messages
    hold none of the profile's joints; the statistics count every message, as ``n`` calls of
    ``conv`` would (with ``counts``, a list: not into ``conv.stats`` but into one
    :class:`JointBlockCounts` appended to it). Raises :class:`MessageError` (before counting
    anything) where ``conv`` would raise for each message: repeated names, an array longer than
    ``names``.
    """
    names = tuple(names)
    if names != conv._names:
        conv._map(names)
    n = next(iter(values.values())).shape[0] if values else 0
    for name in conv.fields:
        if values[name].shape[1] > len(names):
            raise MessageError(f"JointState.{name}: {values[name].shape[1]} values for "
                               f"{len(names)} names")
    rows = JointBlockCounts(n, foreign=conv._src.size == 0, missing=tuple(conv._missing))
    out: dict[str, F64Array] = {}
    short: list[str] = []
    nonfinite: list[npt.NDArray[np.bool_]] = []
    implausible: list[npt.NDArray[np.bool_]] = []
    for name in () if rows.foreign else _JOINT_FIELDS:
        if name not in conv.fields:
            out[name] = np.broadcast_to(conv._unconverted, (n, len(conv.joints)))
            continue
        block = values[name]
        src, dst = conv._src, conv._dst
        if block.shape[1] < len(names):
            keep = src < block.shape[1]
            if not keep.all():
                short.append(name)
            src, dst = src[keep], dst[keep]
        taken = block[:, src]
        bad = ~np.isfinite(taken)
        if bad.any():
            nonfinite.append(bad)
            taken[bad] = np.nan
        absurd = np.abs(taken) > conv.stats.max_abs  # as _gather: NaN compares False
        if absurd.any():
            implausible.append(absurd)
            taken[absurd] = np.nan
        result = np.full((n, len(conv.joints)), np.nan)
        result[:, dst] = taken
        out[name] = result
    rows.short = tuple(short)
    if nonfinite:
        rows.nonfinite = sum((_per_row(m) for m in nonfinite), np.zeros(n + 1, dtype=np.int64))
    if implausible:
        rows.implausible = sum((_per_row(m) for m in implausible),
                               np.zeros(n + 1, dtype=np.int64))
    if counts is None:
        rows.add_to(conv.stats)
    else:
        counts.append(rows)
    return None if rows.foreign else out


def _float_array(values: Any, where: str) -> F64Array:
    try:
        return np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise MessageError(f"{where}: expected a sequence of numbers") from None


def joint_state_to_sample(msg: Any, joints: Sequence[str]) -> JointSample:
    """One-shot conversion (no statistics); a message without profile joints is all NaN."""
    sample = JointStateConverter(joints)(msg)
    if sample is None:
        nan = np.full(len(joints), np.nan)
        return JointSample(t_ns=header_ns(msg), position=nan, velocity=nan.copy(),
                           effort=nan.copy())
    return sample


def joint_state_msg(
    sample: JointSample,
    names: Sequence[str],
    *,
    frame_id: str = "",
    lookup: MsgLookup = schemas.msg_class,
) -> Any:
    """:class:`JointSample` (arrays ``(J,)``) + joint names ``(J,)`` -> ``JointState``."""
    cls = lookup("sensor_msgs/msg/JointState")
    arrays = {}
    for name in _JOINT_FIELDS:
        values = np.asarray(getattr(sample, name), dtype=np.float64).reshape(-1)
        if values.size not in (0, len(names)):
            raise MessageError(f"JointSample.{name}: {values.size} values for {len(names)} names")
        arrays[name] = _sequence(cls, values, "d")
    return cls(header=header_msg(sample.t_ns, frame_id, lookup), name=list(names), **arrays)


def _sequence(cls: Any, values: npt.NDArray[Any], typecode: str) -> Any:
    """A primitive sequence in the form the message class takes.

    rclpy classes (they have ``get_fields_and_field_types``) take ``array.array``; rosbags classes
    take numpy arrays.
    """
    if hasattr(cls, "get_fields_and_field_types"):
        return array.array(typecode, values.tobytes())
    return values


# -- wrench ------------------------------------------------------------------------------------


def _vector(msg: Any, where: str) -> F64Array:
    try:
        out = np.array([msg.x, msg.y, msg.z], dtype=np.float64)
    except AttributeError:
        raise MessageError(f"{where}: expected a Vector3 with x, y, z") from None
    except (TypeError, ValueError):
        raise MessageError(f"{where}: x, y, z must be numbers") from None
    out[~np.isfinite(out)] = np.nan
    return out


def wrench_to_sample(msg: Any) -> WrenchSample:
    """``geometry_msgs/WrenchStamped`` -> :class:`WrenchSample` (N, N m; Inf -> NaN)."""
    wrench = _field(msg, "wrench", "WrenchStamped")
    return WrenchSample(
        t_ns=header_ns(msg),
        force=_vector(_field(wrench, "force", "WrenchStamped.wrench"),
                      "WrenchStamped.wrench.force"),
        torque=_vector(_field(wrench, "torque", "WrenchStamped.wrench"),
                       "WrenchStamped.wrench.torque"),
    )


def wrench_msg(
    sample: WrenchSample, *, frame_id: str = "", lookup: MsgLookup = schemas.msg_class
) -> Any:
    """:class:`WrenchSample` -> ``geometry_msgs/WrenchStamped``."""
    vector = lookup("geometry_msgs/msg/Vector3")

    def vec(values: F64Array, where: str) -> Any:
        v = np.asarray(values, dtype=np.float64).reshape(-1)
        if v.size != 3:
            raise MessageError(f"WrenchSample.{where}: expected 3 values, got {v.size}")
        return vector(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    wrench = lookup("geometry_msgs/msg/Wrench")(
        force=vec(sample.force, "force"), torque=vec(sample.torque, "torque")
    )
    return lookup("geometry_msgs/msg/WrenchStamped")(
        header=header_msg(sample.t_ns, frame_id, lookup), wrench=wrench
    )


# -- audio -------------------------------------------------------------------------------------


def audio_format_from_msg(msg: Any) -> AudioFormat:
    """``audio_common_msgs/AudioInfo`` -> :class:`AudioFormat` (checked by the PCM decoder)."""
    values = {f: _field(msg, f, "AudioInfo") for f in
              ("channels", "sample_rate", "sample_format", "coding_format", "bitrate")}
    try:
        return AudioFormat(
            channels=int(values["channels"]),
            rate_hz=int(values["sample_rate"]),
            sample_format=str(values["sample_format"]),
            coding_format=str(values["coding_format"]),
            bitrate=int(values["bitrate"]),
        )
    except (TypeError, ValueError):
        raise MessageError(
            "AudioInfo: channels, sample_rate and bitrate must be integers"
        ) from None


def audio_info_msg(fmt: AudioFormat, *, lookup: MsgLookup = schemas.msg_class) -> Any:
    """:class:`AudioFormat` -> ``audio_common_msgs/AudioInfo``."""
    return lookup("audio_common_msgs/msg/AudioInfo")(
        channels=fmt.channels,
        sample_rate=fmt.rate_hz,
        sample_format=fmt.sample_format,
        bitrate=fmt.bitrate,
        coding_format=fmt.coding_format,
    )


def audio_payload(msg: Any) -> tuple[int | None, bytes]:
    """``AudioDataStamped`` -> (header stamp ns, bytes); ``AudioData`` -> (None, bytes)."""
    if hasattr(msg, "audio"):
        t_ns: int | None = header_ns(msg)
        data = _field(msg.audio, "data", "AudioDataStamped.audio")
    else:
        t_ns = None
        data = _field(msg, "data", "AudioData")
    try:
        return t_ns, memoryview(data).cast("B").tobytes()
    except TypeError:
        try:
            return t_ns, bytes(data)
        except (TypeError, ValueError):
            raise MessageError("AudioData.data: expected a uint8 sequence") from None


def audio_msg(
    data: bytes, t_ns: int, *, frame_id: str = "", lookup: MsgLookup = schemas.msg_class
) -> Any:
    """PCM bytes + stamp of their first sample (int ns) -> ``AudioDataStamped``."""
    cls = lookup("audio_common_msgs/msg/AudioData")
    payload = _sequence(cls, np.frombuffer(bytes(data), dtype=np.uint8), "B")
    return lookup("audio_common_msgs/msg/AudioDataStamped")(
        header=header_msg(t_ns, frame_id, lookup), audio=cls(data=payload)
    )


# -- behavior events ---------------------------------------------------------------------------


def behavior_event_to_record(msg: Any) -> BehaviorEventRecord:
    """``ikt_ros_msgs/BehaviorEvent`` -> :class:`BehaviorEventRecord` (phase and names checked)."""
    raw_phase = _field(msg, "phase", "BehaviorEvent")
    try:
        phase = EventPhase(int(raw_phase))
    except (TypeError, ValueError):
        choices = ", ".join(f"{p.value} ({p.name})" for p in EventPhase)
        raise MessageError(f"BehaviorEvent.phase: expected one of {choices}, "
                           f"got {raw_phase!r}") from None
    behavior = _field(msg, "behavior", "BehaviorEvent")
    if not isinstance(behavior, str) or not behavior:
        raise MessageError("BehaviorEvent.behavior: expected a non-empty behavior name")
    trial = _field(msg, "trial", "BehaviorEvent")
    if int(trial) < 0:
        raise MessageError(f"BehaviorEvent.trial: expected an index >= 0, got {trial}")
    label = str(_field(msg, "object_label", "BehaviorEvent"))
    problem = label_problem(behavior, label)
    if problem is not None:  # the trial-table reader refuses the same (records.label_problem)
        raise MessageError(f"BehaviorEvent: {problem}")
    return BehaviorEventRecord(
        t_ns=header_ns(msg),
        robot=str(_field(msg, "robot", "BehaviorEvent")),
        behavior=behavior,
        object_label=label,
        trial=int(trial),
        phase=phase,
        # Bags recorded before the field existed decode with their own definition, without it.
        object_id=str(getattr(msg, "object_id", "") or ""),
    )


def behavior_event_msg(
    record: BehaviorEventRecord, *, frame_id: str = "", lookup: MsgLookup = schemas.msg_class
) -> Any:
    """:class:`BehaviorEventRecord` -> ``ikt_ros_msgs/msg/BehaviorEvent``."""
    return lookup("ikt_ros_msgs/msg/BehaviorEvent")(
        header=header_msg(record.t_ns, frame_id, lookup),
        robot=record.robot,
        behavior=record.behavior,
        object_label=record.object_label,
        trial=int(record.trial),
        phase=int(EventPhase(record.phase)),
        object_id=record.object_id,
    )
