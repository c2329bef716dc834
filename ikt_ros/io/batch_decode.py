"""Batch CDR decoding of the hot sensor types: a run of one connection's messages -> arrays.

::

    blocks = decode_run("sensor_msgs/msg/JointState", raws)   # raws: serialised CDR payloads
    for block in blocks:              # in the order of ``raws``; each covers consecutive messages
        if isinstance(block, Single):
            msg = bag.deserialize(block.raw, msgtype)      # the per-message path (rosbags)
        else:
            block.t_ns, block.effort                       # (n,) int64 ns, (n, E) float64

Types (:data:`BATCH_TYPES`): ``sensor_msgs/msg/JointState`` -> :class:`JointStateBlock`,
``geometry_msgs/msg/WrenchStamped`` -> :class:`WrenchBlock`,
``audio_common_msgs/msg/AudioDataStamped`` and ``audio_common_msgs/msg/AudioData`` ->
:class:`AudioBlock`, each with the standard (ROS 2 Jazzy / audio_common) definition; a bag that
embeds another definition under the same name is not batch decoded (see
:func:`standard_layout`).

How. The first message of a stretch is parsed field by field (its *template*: where each array
starts, how long it is, the frame id and the joint names). The messages that follow with the same
length and the same bytes in the template's structural parts (the frame id, the names, every
sequence length) have the same layout, so their stamps and arrays are read at fixed offsets from
one ``(n, length)`` byte matrix: one numpy view per field for the whole stretch. A message that
does not match starts a new template. Both byte orders of CDR (encapsulation ``00 00`` big
endian, ``00 01`` little endian) are read.

Fallback. Anything the template parser does not accept -- another encapsulation (XCDR2), a string
without its terminator, a sequence longer than the bytes, trailing bytes, invalid UTF-8 -- comes
back as a :class:`Single` holding the raw bytes, for the caller's per-message path (rosbags'
deserialiser, which raises the error a user sees). The checks are rosbags' own, so a message is
batch decoded exactly when rosbags would decode it; ``test/test_batch_decode.py`` checks the
arrays against rosbags' on every message of the test bags.

Nothing here interprets the values: stamps are returned as ``sec`` / ``nanosec`` as recorded
(``t_ns`` is their sum in ns), non-finite floats as they are; the converters' rules
(:mod:`ikt_ros.io.convert`) are applied by the callers, once per block.
"""

from __future__ import annotations

import dataclasses
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

__all__ = [
    "AUDIO_DATA",
    "AUDIO_DATA_STAMPED",
    "BATCH_TYPES",
    "JOINT_STATE",
    "WRENCH_STAMPED",
    "AudioBlock",
    "Block",
    "JointStateBlock",
    "Rows",
    "Single",
    "WrenchBlock",
    "decode_run",
    "standard_layout",
]

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
AUDIO_DATA_STAMPED = "audio_common_msgs/msg/AudioDataStamped"
AUDIO_DATA = "audio_common_msgs/msg/AudioData"
BATCH_TYPES = frozenset({JOINT_STATE, WRENCH_STAMPED, AUDIO_DATA_STAMPED, AUDIO_DATA})
"""Message types :func:`decode_run` decodes in batches (others come back as :class:`Single`)."""

_NS = 1_000_000_000
_HEAD = 4  # CDR encapsulation header; offsets in the payload are aligned relative to its end
_MAX_TEMPLATES = 8  # templates remembered per run (a topic with two publishers needs two)

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]
U8 = npt.NDArray[np.uint8]


class _Unsupported(Exception):
    """The template parser does not accept this message: hand it to the per-message path."""


@dataclass(frozen=True, eq=False)
class _Stamps:
    """Header fields shared by the stamped blocks: ``sec`` / ``nanosec`` ``(n,)`` as recorded."""

    sec: I64
    nanosec: I64
    frame_id: str

    @property
    def n(self) -> int:
        """Messages in the block."""
        return int(self.sec.size)

    def __len__(self) -> int:
        return int(self.sec.size)

    def rows(self, start: int, stop: int) -> Any:
        """Messages ``start`` to ``stop - 1`` as a block of the same kind (views, no copies)."""
        changes: dict[str, Any] = {"sec": self.sec[start:stop],
                                   "nanosec": self.nanosec[start:stop]}
        for name in ("position", "velocity", "effort", "force", "torque", "data", "matrix"):
            value = getattr(self, name, None)
            if value is not None:
                changes[name] = value[start:stop]
        return dataclasses.replace(self, **changes)

    @property
    def t_ns(self) -> I64:
        """Header stamps in integer ns ``(n,)`` (``sec * 1e9 + nanosec``, unchecked)."""
        return self.sec * _NS + self.nanosec


@dataclass(frozen=True, eq=False, kw_only=True)
class JointStateBlock(_Stamps):
    """Consecutive ``JointState`` messages with one layout.

    ``names``: the joint names ``(N,)``; ``position`` / ``velocity`` / ``effort``: float64 arrays
    ``(n, P)``, ``(n, V)``, ``(n, E)`` as in the messages (``P``, ``V``, ``E`` may be 0 or differ
    from ``N``: the converter decides what that means).
    """

    names: tuple[str, ...]
    position: F64
    velocity: F64
    effort: F64


@dataclass(frozen=True, eq=False, kw_only=True)
class WrenchBlock(_Stamps):
    """Consecutive ``WrenchStamped`` messages: ``force`` (N) and ``torque`` (N m), ``(n, 3)``."""

    force: F64
    torque: F64


@dataclass(frozen=True, eq=False, kw_only=True)
class AudioBlock(_Stamps):
    """Consecutive ``AudioDataStamped`` (or unstamped ``AudioData``) messages.

    ``data``: one uint8 array per message (the PCM bytes); ``stamped``: False for ``AudioData``,
    whose ``sec`` / ``nanosec`` are then zeros.
    """

    data: tuple[U8, ...]
    stamped: bool
    matrix: U8 | None = None
    """The same bytes as one ``(n, L)`` array when every message has ``L`` bytes (a decoded
    block: ``data`` holds its rows), else None."""


@dataclass(frozen=True)
class Single:
    """One message the batch path does not decode: its raw bytes, for the per-message path."""

    raw: bytes | memoryview


Block = JointStateBlock | WrenchBlock | AudioBlock


@dataclass(frozen=True, eq=False)
class Rows:
    """Messages ``start`` to ``stop - 1`` of a decoded ``block``, not copied (one delivery of a
    batch: a consumer may work on the whole ``block`` once and take slices of the result)."""

    block: Block
    start: int
    stop: int

    @property
    def n(self) -> int:
        """Messages in the span."""
        return self.stop - self.start

    def __len__(self) -> int:
        return self.stop - self.start

    def view(self) -> Block:
        """The span as a block of its own (views of the arrays)."""
        if (self.start, self.stop) == (0, self.block.n):
            return self.block
        return self.block.rows(self.start, self.stop)  # type: ignore[no-any-return]


def standard_layout(store: Typestore, msgtype: str) -> bool:
    """Whether ``store`` defines ``msgtype`` as the standard type :func:`decode_run` reads.

    Compares the type's RIHS01 hash (which covers every nested type) with the built-in one of
    :func:`ikt_ros.io.schemas.typestore`.
    """
    if msgtype not in BATCH_TYPES:
        return False
    from ikt_ros.io import schemas

    try:
        return bool(store.hash_rihs01(msgtype) == schemas.typestore().hash_rihs01(msgtype))
    except Exception:  # noqa: BLE001 - an incomplete embedded definition: not ours to batch
        return False


# -- template parsing ----------------------------------------------------------------------------


class _Cursor:
    """Reads one CDR payload with rosbags' checks (offsets relative to the payload's data)."""

    def __init__(self, raw: bytes, endian: str) -> None:
        self.raw = raw
        self.data = memoryview(raw)[_HEAD:]
        self.end = len(self.data)
        self.endian = endian
        self.u32 = struct.Struct(endian + "I")
        self.pos = 0

    def align(self, size: int) -> None:
        self.pos = (self.pos + size - 1) & -size

    def uint32(self) -> int:
        self.align(4)
        if self.pos + 4 > self.end:
            raise _Unsupported("truncated")
        value = int(self.u32.unpack_from(self.data, self.pos)[0])
        self.pos += 4
        return value

    def string(self) -> str:
        length = self.uint32()
        start = self.pos
        if length < 1 or start + length > self.end or self.data[start + length - 1] != 0:
            raise _Unsupported("bad string")
        try:
            text = bytes(self.data[start:start + length - 1]).decode()
        except UnicodeDecodeError as err:
            raise _Unsupported("bad string") from err
        self.pos = start + length
        return text

    def sequence(self, itemsize: int, minimum: int | None = None) -> tuple[int, int]:
        """A primitive sequence: ``(count, offset of the first item in the raw bytes)``."""
        count = self.uint32()
        if self.pos + count * (minimum or itemsize) > self.end:
            raise _Unsupported("sequence longer than the message")
        if count and itemsize > 4:
            self.align(itemsize)
        offset = self.pos + _HEAD
        self.pos += count * itemsize
        if self.pos > self.end:
            raise _Unsupported("sequence longer than the message")
        return count, offset

    def finish(self) -> None:
        if self.pos + 3 < self.end:  # rosbags tolerates up to 3 bytes of final padding
            raise _Unsupported("trailing bytes")


def _endian(raw: bytes) -> str:
    if len(raw) < _HEAD:
        raise _Unsupported("no encapsulation header")
    if raw[0] != 0 or raw[1] not in (0, 1):
        raise _Unsupported("not plain CDR")
    return "<" if raw[1] else ">"


@dataclass(frozen=True)
class _Template:
    """Where the fields of one message layout are; ``checks`` = (offset, bytes) to compare."""

    length: int
    endian: str
    fixed: bytes  # raw[0:2] + raw[12:fixed_end]: encapsulation, frame id, names, first count
    fixed_end: int
    words: tuple[tuple[int, bytes], ...]  # later sequence counts: (raw offset, 4 bytes)
    arrays: tuple[tuple[int, int], ...]  # (raw offset, count) of each decoded array
    frame_id: str
    names: tuple[str, ...] = ()

    def matches(self, raw: bytes) -> bool:
        return (len(raw) == self.length and raw[:2] == self.fixed[:2]
                and raw[12:self.fixed_end] == self.fixed[2:])


def _header(cur: _Cursor) -> str:
    if cur.end < 8:
        raise _Unsupported("truncated header")
    cur.pos = 8
    return cur.string()


def _template(msgtype: str, raw: bytes) -> _Template:
    endian = _endian(raw)
    cur = _Cursor(raw, endian)
    names: tuple[str, ...] = ()
    words: list[tuple[int, bytes]] = []
    arrays: list[tuple[int, int]] = []
    if msgtype == AUDIO_DATA:
        frame_id = ""
        count, offset = cur.sequence(1)
        arrays.append((offset, count))
        words.append((_HEAD, raw[_HEAD:_HEAD + 4]))
        fixed_end = 12
    else:
        frame_id = _header(cur)
        if msgtype == JOINT_STATE:
            n_names = cur.uint32()
            if cur.pos + n_names * 5 > cur.end:
                raise _Unsupported("sequence longer than the message")
            names = tuple(cur.string() for _ in range(n_names))
            fixed_end = 0
            for i in range(3):
                word_at = ((cur.pos + 3) & -4) + _HEAD
                count, offset = cur.sequence(8)
                if i == 0:
                    fixed_end = word_at + 4
                else:
                    words.append((word_at, raw[word_at:word_at + 4]))
                arrays.append((offset, count))
        elif msgtype == WRENCH_STAMPED:
            cur.align(8)
            if cur.pos + 48 > cur.end:
                raise _Unsupported("truncated wrench")
            arrays.append((cur.pos + _HEAD, 6))
            fixed_end = cur.pos + _HEAD
            cur.pos += 48
        elif msgtype == AUDIO_DATA_STAMPED:
            count, offset = cur.sequence(1)
            arrays.append((offset, count))
            fixed_end = offset
        else:
            raise _Unsupported(msgtype)
    cur.finish()
    fixed = raw[:2] + raw[12:fixed_end]  # unstamped audio: fixed_end 12, its count is a word
    return _Template(len(raw), endian, fixed, fixed_end, tuple(words), tuple(arrays), frame_id,
                     names)


# -- decoding ------------------------------------------------------------------------------------


def decode_run(msgtype: str, raws: Sequence[bytes | memoryview],
               templates: list[Any] | None = None) -> list[Block | Single]:
    """Decode consecutive raw CDR messages of one connection (module docstring).

    :param msgtype: the connection's type; a type not in :data:`BATCH_TYPES` gives one
        :class:`Single` per message.
    :param raws: the serialised messages (CDR with its 4-byte encapsulation header).
    :param templates: layouts seen so far, kept by the caller between runs of the same
        connection (an empty list to start; updated in place). Saves parsing the first message
        of every run.
    :returns: blocks and singles covering ``raws`` in order.
    """
    if msgtype not in BATCH_TYPES:
        return [Single(r) for r in raws]
    out: list[Block | Single] = []
    templates = [] if templates is None else templates
    items = list(map(bytes, raws))  # bytes(b) is b itself for bytes, a copy for views
    lengths = np.fromiter(map(len, items), dtype=np.int64, count=len(items))
    at, n = 0, len(items)
    while at < n:
        raw = items[at]
        current = next((t for t in templates if t.matches(raw)), None)
        if current is None:
            try:
                current = _template(msgtype, raw)
            except _Unsupported:
                out.append(Single(raw))
                at += 1
                continue
            templates.append(current)
            if len(templates) > _MAX_TEMPLATES:
                templates.pop(0)
        stop, matrix = _same_layout(current, items, lengths, at)
        out += _decode(msgtype, current, items[at:stop], matrix)
        at = stop
    return out


def _same_layout(tpl: _Template, items: list[bytes], lengths: npt.NDArray[np.int64],
                 start: int) -> tuple[int, U8]:
    """How far from ``start`` (which matches) the messages match ``tpl`` -- what
    :meth:`_Template.matches` says of each, decided on byte matrices of growing windows (so a
    run costs its own length, however the layouts alternate) -- and the run's byte matrix."""
    fixed = np.frombuffer(tpl.fixed, dtype=np.uint8)
    parts: list[U8] = []
    at, window, n = start, 16, len(items)
    while at < n:
        same = lengths[at:at + window] == tpl.length
        upto = at + (int(np.argmin(same)) if not same.all() else same.size)
        matrix = np.frombuffer(b"".join(items[at:upto]), dtype=np.uint8).reshape(
            upto - at, tpl.length)
        differs = (matrix[:, :2] != fixed[:2]).any(axis=1)
        if tpl.fixed_end > 12:
            differs |= (matrix[:, 12:tpl.fixed_end] != fixed[2:]).any(axis=1)
        if differs.any():
            upto = at + int(np.argmax(differs))
            matrix = matrix[:upto - at]
        parts.append(matrix)
        if upto < at + window:  # the run ended inside this window
            at = upto
            break
        at, window = upto, window * 2
    return at, parts[0] if len(parts) == 1 else np.concatenate(parts)


def _decode(msgtype: str, tpl: _Template, raws: list[bytes],
            matrix: U8 | None = None) -> list[Block | Single]:
    """Messages known to share ``tpl``'s fixed part -> blocks (rows failing a check: singles).
    ``matrix``: their bytes as ``(n, length)``, when the caller has it already."""
    n = len(raws)
    if matrix is None:
        matrix = np.frombuffer(b"".join(raws), dtype=np.uint8).reshape(n, tpl.length)
    ok = np.ones(n, dtype=bool)
    for offset, word in tpl.words:  # sequence counts after the first array's data
        ok &= (matrix[:, offset:offset + 4] == np.frombuffer(word, dtype=np.uint8)).all(axis=1)
    if not ok.all():  # split at the rows whose layout differs after all: re-decode them
        out: list[Block | Single] = []
        bad = np.flatnonzero(~ok)
        start = 0
        for i in bad.tolist():
            if i > start:
                out += _decode(msgtype, tpl, raws[start:i])
            out += decode_run(msgtype, [raws[i]])
            start = i + 1
        if start < n:
            out += _decode(msgtype, tpl, raws[start:])
        return out
    return [_block(msgtype, tpl, matrix)]


def _column(matrix: U8, offset: int, count: int, dtype: str) -> npt.NDArray[Any]:
    """``count`` values of ``dtype`` at byte ``offset`` of every row, as a new ``(n, count)``."""
    size = np.dtype(dtype).itemsize
    chunk = np.ascontiguousarray(matrix[:, offset:offset + count * size])
    values = chunk.view(dtype).reshape(matrix.shape[0], count)
    return values.astype(np.dtype(dtype).newbyteorder("="), copy=True)


def _block(msgtype: str, tpl: _Template, matrix: U8) -> Block:
    e = tpl.endian
    if msgtype == AUDIO_DATA:
        sec = nanosec = np.zeros(matrix.shape[0], dtype=np.int64)
    else:
        sec = _column(matrix, _HEAD, 1, e + "i4")[:, 0].astype(np.int64)
        nanosec = _column(matrix, _HEAD + 4, 1, e + "u4")[:, 0].astype(np.int64)
    if msgtype == JOINT_STATE:
        pos, vel, eff = (_column(matrix, off, count, e + "f8") for off, count in tpl.arrays)
        return JointStateBlock(sec, nanosec, tpl.frame_id, names=tpl.names, position=pos,
                               velocity=vel, effort=eff)
    if msgtype == WRENCH_STAMPED:
        values = _column(matrix, tpl.arrays[0][0], 6, e + "f8")
        return WrenchBlock(sec, nanosec, tpl.frame_id, force=values[:, :3].copy(),
                           torque=values[:, 3:].copy())
    offset, count = tpl.arrays[0]
    data = np.ascontiguousarray(matrix[:, offset:offset + count])
    return AudioBlock(sec, nanosec, tpl.frame_id, data=tuple(data),
                      stamped=msgtype == AUDIO_DATA_STAMPED, matrix=data)
