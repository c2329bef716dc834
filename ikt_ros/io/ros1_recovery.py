"""Read a ROS 1 bag whose index is missing or damaged by scanning its chunks (as `rosbag reindex`).

A ROS 1 bag (format 2.0) is a sequence of records: chunks of connection and message records,
each chunk followed by index-data records that count its messages per connection, and at the
end an index (connection and chunk-info records) that rosbags' reader needs. A recording that
was killed has no index (``index_pos`` 0); a damaged one has an unreadable index. Either way
:class:`Ros1Recovery` walks the records from the start:

- every chunk that decompresses (none, bz2, lz4) is read;
- a chunk that does not costs its messages, counted from the index-data records after it;
- a bag cut off in its last chunk: the complete messages of that chunk are read when its
  compression allows streaming; the rest is estimated from the missing bytes;
- damage inside the index section costs nothing (the scan replaced the index): a note says so.

Used by :class:`ikt_ros.io.bags.BagReader` with ``recover=True``; not meant to be used directly.
"""

from __future__ import annotations

import contextlib
import struct
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag1,
    MessageDefinition,
    MessageDefinitionFormat,
)

from ikt_ros.errors import BagError, error_reason
from ikt_ros.io.recovery import (
    ChunkRef,
    Damaged,
    Loss,
    Raw,
    RecoveredFile,
    decompress,
    estimate,
    merge_chunks,
)

__all__ = ["Ros1Recovery"]

_MAGIC = b"#ROSBAG V2.0\n"
_MSG_DATA, _BAG_HEADER, _INDEX_DATA, _CHUNK, _CONNECTION = 2, 3, 4, 5, 7
_CUT_CHUNK = "the chunk is cut off"


def _fields(raw: bytes) -> dict[str, bytes]:
    """A record header: ``len u32, name=value`` fields."""
    out: dict[str, bytes] = {}
    pos = 0
    while pos < len(raw):
        if pos + 4 > len(raw):
            raise Damaged("a header field is cut off")
        (size,) = struct.unpack_from("<I", raw, pos)
        pos += 4
        if pos + size > len(raw):
            raise Damaged("a header field is longer than its header")
        name, sep, value = raw[pos: pos + size].partition(b"=")
        if not sep:
            raise Damaged("a header field has no '='")
        out[name.decode("utf-8", "replace")] = value
        pos += size
    return out


def _uint(fields: dict[str, bytes], name: str, fmt: str) -> int:
    try:
        (value,) = struct.unpack(fmt, fields[name])
    except (KeyError, struct.error) as err:
        raise Damaged(f"field {name!r} is missing or malformed") from err
    return int(value)


def _time(fields: dict[str, bytes]) -> int:
    try:
        sec, nsec = struct.unpack("<II", fields["time"])
    except (KeyError, struct.error) as err:
        raise Damaged("field 'time' is missing or malformed") from err
    return int(sec) * 1_000_000_000 + int(nsec)


def _records(data: bytes, partial: bool) -> Iterator[tuple[dict[str, bytes], bytes, int]]:
    """``(header fields, data, bytes used)`` of the records in ``data``."""
    pos = 0
    while pos < len(data):
        try:
            (hlen,) = struct.unpack_from("<I", data, pos)
            (dlen,) = struct.unpack_from("<I", data, pos + 4 + hlen)
        except struct.error as err:
            if partial:
                return
            raise Damaged(f"a record at byte {pos} is cut off") from err
        end = pos + 8 + hlen + dlen
        if end > len(data):
            if partial:
                return
            raise Damaged(f"a record at byte {pos} is longer than the chunk")
        fields = _fields(data[pos + 4: pos + 4 + hlen])
        yield fields, data[pos + 8 + hlen: end], end - pos
        pos = end


@dataclass
class _ChunkState:
    offset: int
    size: int = 0
    parsed: int = 0
    indexed: Counter[int] = field(default_factory=Counter)
    read: Counter[int] = field(default_factory=Counter)
    failed: str = ""
    partial: bool = False


class Ros1Recovery(RecoveredFile):
    """The readable chunks of one ROS 1 bag (see the module docstring)."""

    def __init__(self, path: Path, shown: Path) -> None:
        super().__init__(path, shown)
        self._conns: dict[int, tuple[str, str, str, str, str | None, int | None]] = {}
        self._counts: Counter[int] = Counter()
        self._chunks: list[ChunkRef] = []
        self._by_id: dict[int, Connection] = {}
        self._size = path.stat().st_size
        self._ok_bytes = 0
        self._scan()

    def _scan(self) -> None:
        states: list[_ChunkState] = []
        with self.path.open("rb") as handle:
            if handle.read(len(_MAGIC)) != _MAGIC:
                raise BagError(f"{self.shown}: not a ROS 1 bag (format 2.0)")
            offset = len(_MAGIC)
            index_pos = 0
            first = True
            while offset < self._size:
                handle.seek(offset)
                try:
                    fields, data, end = self._record(handle, offset)
                    op = _uint(fields, "op", "<B")
                except Damaged as err:
                    if first:
                        raise BagError(f"{self.shown}: the bag header is unreadable ({err})") \
                            from err
                    if index_pos and offset >= index_pos:
                        self.notes.append(f"the index (from offset {index_pos}) is damaged at "
                                          f"offset {offset} ({err}); the chunks were scanned")
                    elif str(err) == _CUT_CHUNK:
                        states.append(self._partial_chunk(handle, offset))
                    else:
                        missing = self._size - offset
                        reason = ("is cut off: the recording was interrupted" if "cut off" in
                                  str(err) else f"is unreadable ({err})")
                        self.losses.append(Loss(
                            f"the end of the file (offset {offset}, {missing} bytes)", reason,
                            estimated=estimate(missing, offset, sum(self._counts.values()))))
                    break
                if first:
                    first = False
                    if op != _BAG_HEADER:
                        raise BagError(f"{self.shown}: the bag header is missing")
                    index_pos = _uint(fields, "index_pos", "<Q")
                    if index_pos == 0:
                        self.notes.append("the bag has no index (the recording was "
                                          "interrupted); its chunks were scanned")
                elif op == _CHUNK:
                    states.append(self._chunk(offset, fields, data, partial=False))
                elif op == _INDEX_DATA and states:
                    with contextlib.suppress(Damaged):
                        states[-1].indexed[_uint(fields, "conn", "<I")] += \
                            _uint(fields, "count", "<I")
                elif op == _CONNECTION:
                    self._connection(fields, data)
                offset = end
        self._account(states)
        self._make_connections()

    def _record(self, handle: BinaryIO, offset: int) -> tuple[dict[str, bytes], bytes, int]:
        """The record at ``offset``: (fields, data, end offset); ``Damaged`` if unreadable."""
        head = handle.read(4)
        if len(head) < 4:
            raise Damaged("the record is cut off")
        (hlen,) = struct.unpack("<I", head)
        if offset + 8 + hlen > self._size:
            raise Damaged("the record is cut off")
        fields = _fields(handle.read(hlen))
        (dlen,) = struct.unpack("<I", handle.read(4))
        end = offset + 8 + hlen + dlen
        if end > self._size:
            if fields.get("op") == bytes([_CHUNK]):
                raise Damaged(_CUT_CHUNK)
            raise Damaged("the record is cut off")
        return fields, handle.read(dlen), end

    def _connection(self, fields: dict[str, bytes], data: bytes) -> None:
        try:
            conn = _uint(fields, "conn", "<I")
            topic = fields["topic"].decode()
            info = _fields(data)
            latching = info.get("latching", b"").decode()
            self._conns.setdefault(conn, (
                topic, info["type"].decode(), info["md5sum"].decode(),
                info.get("message_definition", b"").decode("utf-8", "replace"),
                info["callerid"].decode() if "callerid" in info else None,
                int(latching) if latching.isdigit() else None,
            ))
        except (KeyError, UnicodeDecodeError, Damaged) as err:
            self.notes.append(f"an unreadable connection record ({error_reason(err)})")

    def _chunk(self, offset: int, fields: dict[str, bytes], data: bytes,
               partial: bool) -> _ChunkState:
        state = _ChunkState(offset, partial=partial)
        try:
            state.size = _uint(fields, "size", "<I")
            content = decompress(fields.get("compression", b"?").decode("utf-8", "replace"),
                                 data, partial=partial)
            if not partial and len(content) != state.size:
                raise Damaged(f"decompressed to {len(content)} bytes, expected {state.size}")
            self._add(state, content, partial)
        except Damaged as err:
            state.failed = str(err)
            state.read.clear()
        if partial and not state.failed:
            state.failed = "is cut off: the recording was interrupted"
        return state

    def _partial_chunk(self, handle: BinaryIO, offset: int) -> _ChunkState:
        handle.seek(offset)
        raw = handle.read()
        try:
            (hlen,) = struct.unpack_from("<I", raw, 0)
            fields = _fields(raw[4: 4 + hlen])
            data = raw[8 + hlen:]
        except (struct.error, Damaged):
            return _ChunkState(offset, partial=True, failed="is cut off: the recording was "
                               "interrupted")
        return self._chunk(offset, fields, data, partial=True)

    def _add(self, state: _ChunkState, content: bytes, partial: bool) -> None:
        times: list[int] = []
        size = 0
        for fields, data, used in _records(content, partial):
            state.parsed += used
            op = _uint(fields, "op", "<B")
            if op == _CONNECTION:
                self._connection(fields, data)
            elif op == _MSG_DATA:
                state.read[_uint(fields, "conn", "<I")] += 1
                times.append(_time(fields))
                size += used
        if times:
            self._chunks.append(ChunkRef(min(times), max(times), len(self._chunks),
                                         (state.offset, partial)))
            self._span(times)
            self._ok_bytes += size
            self._counts.update(state.read)

    def _account(self, states: list[_ChunkState]) -> None:
        read = sum(self._counts.values())
        for state in states:
            if not state.failed:
                continue
            where = f"chunk at offset {state.offset}"
            if state.partial:
                if state.size:
                    guess = estimate(state.size - state.parsed, self._ok_bytes, read)
                else:
                    guess = estimate(self._size - state.offset, state.offset, read)
                self.losses.append(Loss(f"the last {where}", state.failed, estimated=guess))
            elif state.indexed:
                lost = state.indexed - state.read
                by_topic = Counter({self._topic(c): n for c, n in lost.items()})
                self.losses.append(Loss(where, state.failed, messages=sum(lost.values()),
                                        by_topic=by_topic))
            else:
                self.losses.append(Loss(where, state.failed,
                                        estimated=estimate(state.size, self._ok_bytes, read)))

    def _topic(self, conn: int) -> str:
        return self._conns[conn][0] if conn in self._conns else f"connection {conn}"

    def _make_connections(self) -> None:
        unknown = sorted(set(self._counts) - set(self._conns))
        if unknown:
            lost = sum(self._counts.pop(c) for c in unknown)
            self.losses.append(Loss(f"connection(s) {', '.join(map(str, unknown))}",
                                    "have no readable connection record", messages=lost))
        for cid, (topic, msgtype, md5, text, callerid, latching) in sorted(self._conns.items()):
            name = msgtype if msgtype.count("/") != 1 else msgtype.replace("/", "/msg/")
            topic = "/" * topic.startswith("/") + "/".join(p for p in topic.split("/") if p)
            conn = Connection(cid, topic, name,
                              MessageDefinition(MessageDefinitionFormat.MSG, text), md5,
                              self._counts[cid], ConnectionExtRosbag1(callerid, latching), self)
            self.connections.append(conn)
            self._by_id[cid] = conn

    def messages(
        self, connections: Sequence[Connection], start: int | None, stop: int | None
    ) -> Iterator[Raw]:
        """``(connection, log t_ns, raw ROS 1 bytes)`` of ``connections`` in ``[start, stop)``."""
        wanted = {c.id for c in connections if c.owner is self}
        if not wanted:
            return
        with self.path.open("rb") as handle:

            def load(ref: ChunkRef) -> Iterator[Raw]:
                offset, partial = ref.key
                handle.seek(offset)
                try:
                    if partial:
                        raw = handle.read()
                        (hlen,) = struct.unpack_from("<I", raw, 0)
                        fields, data = _fields(raw[4: 4 + hlen]), raw[8 + hlen:]
                    else:
                        fields, data, _ = self._record(handle, offset)
                    content = decompress(fields["compression"].decode(), data, partial=partial)
                    for rec, payload, _ in _records(content, partial):
                        if _uint(rec, "op", "<B") != _MSG_DATA:
                            continue
                        conn = _uint(rec, "conn", "<I")
                        if conn in wanted:
                            yield self._by_id[conn], _time(rec), payload
                except (Damaged, KeyError, struct.error) as err:
                    raise BagError(f"{self.shown}: chunk at offset {offset} changed while "
                                   f"reading: {error_reason(err)}") from err

            yield from merge_chunks(self._chunks, load, start, stop)
