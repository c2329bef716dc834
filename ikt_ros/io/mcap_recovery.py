"""Read what is intact in a damaged MCAP file: truncated (no footer) or with corrupt chunks.

rosbags needs an MCAP file's footer and summary and stops at the first chunk that does not
decompress. :class:`McapRecovery` walks the records from the start instead, with the ``mcap``
library's non-seeking record readers (``mcap.records``, ``mcap.data_stream``):

- every complete chunk that decompresses and passes its CRC is read;
- a chunk that fails costs its messages, counted from the message index records that follow it
  (``chunk at offset N failed to decompress (...): M messages lost``);
- a truncated file (a recording killed before its footer): the complete messages of the last,
  cut chunk are read too when its compression allows streaming (none, zstd, lz4); the rest is
  estimated from the missing bytes (``about K messages lost``);
- records whose framing is damaged are skipped up to the next chunk the summary knows, when the
  file still has its summary; then the summary's statistics give the exact total lost.

Used by :class:`ikt_ros.io.bags.BagReader` with ``recover=True``; not meant to be used directly::

    stream = McapRecovery(path, shown=path)   # scans once: schemas, channels, counts, losses
    stream.connections, stream.losses
    for conn, t_ns, raw in stream.messages(stream.connections, None, None): ...
"""

from __future__ import annotations

import struct
import zlib
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any, BinaryIO

from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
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

__all__ = ["McapRecovery"]

_MAGIC = b"\x89MCAP0\r\n"
_FORMATS = {"ros2msg": MessageDefinitionFormat.MSG, "ros2idl": MessageDefinitionFormat.IDL}
# Opcodes (MCAP specification).
_SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX = 0x03, 0x04, 0x05, 0x06, 0x07
_FOOTER, _STATISTICS, _DATA_END = 0x02, 0x0B, 0x0F
_KNOWN = set(range(0x01, 0x10))
_CHUNK_HEAD = struct.Struct("<QQQI")  # message start, end, uncompressed size, CRC


@dataclass
class _ChunkState:
    offset: int
    uncompressed: int = 0
    indexed: Counter[int] = field(default_factory=Counter)
    read: Counter[int] = field(default_factory=Counter)
    failed: str = ""
    partial: bool = False
    parsed: int = 0  # bytes of the decompressed records that were parsed


def _stream(data: bytes) -> Any:
    from mcap.data_stream import ReadDataStream

    return ReadDataStream(BytesIO(data))


def _parse_chunk(body: bytes, partial: bool) -> tuple[int, bytes]:
    """A chunk record's (uncompressed size, decompressed records); ``Damaged`` if it fails."""
    head = _CHUNK_HEAD.size
    try:
        _, _, size, crc = _CHUNK_HEAD.unpack_from(body, 0)
        (n,) = struct.unpack_from("<I", body, head)
        compression = body[head + 4: head + 4 + n].decode()
        (length,) = struct.unpack_from("<Q", body, head + 4 + n)
    except (struct.error, UnicodeDecodeError) as err:
        raise Damaged("has an unreadable header") from err
    start = head + 12 + n
    data = body[start: start + length]
    if not partial and len(data) != length:
        raise Damaged("is shorter than its header says")
    records = decompress(compression, data, partial=partial, size=size)
    if not partial:
        if len(records) != size:
            raise Damaged(f"decompressed to {len(records)} bytes, expected {size}")
        if crc and zlib.crc32(records) != crc:
            raise Damaged("failed its CRC check (corrupt data)")
    return size, records


def _records(data: bytes, partial: bool) -> Iterator[tuple[int, bytes]]:
    """``(opcode, body)`` of the records in ``data``; a cut-off tail ends it when ``partial``."""
    pos = 0
    while pos < len(data):
        if pos + 9 > len(data):
            if partial:
                return
            raise Damaged(f"holds a cut-off record at byte {pos}")
        opcode, length = struct.unpack_from("<BQ", data, pos)
        if pos + 9 + length > len(data):
            if partial:
                return
            raise Damaged(f"holds a record longer than the chunk at byte {pos}")
        yield opcode, data[pos + 9: pos + 9 + length]
        pos += 9 + length


class McapRecovery(RecoveredFile):
    """The readable records of one MCAP file (see the module docstring)."""

    def __init__(self, path: Path, shown: Path) -> None:
        super().__init__(path, shown)
        self._schemas: dict[int, tuple[str, str, str]] = {}
        self._channels: dict[int, tuple[str, int, str]] = {}
        self._counts: Counter[int] = Counter()
        self._chunks: list[ChunkRef] = []
        self._by_channel: dict[int, Connection] = {}
        self._size = path.stat().st_size
        self._ok_bytes = 0  # uncompressed record bytes of the messages read
        self._statistics: Any = None
        self._scan()

    # -- scanning ------------------------------------------------------------------------------

    def _scan(self) -> None:
        summary = self._summary()
        chunks: list[_ChunkState] = []
        with self.path.open("rb") as handle:
            if handle.read(8) != _MAGIC:
                raise BagError(f"{self.shown}: not an MCAP file (bad magic)")
            offset, footer, data_end = 8, False, False
            while offset < self._size:
                handle.seek(offset)
                head = handle.read(9)
                if len(head) < 9:
                    if not data_end:
                        self._cut(offset, "is cut off: the recording was interrupted")
                    break
                opcode, length = struct.unpack("<BQ", head)
                end = offset + 9 + length
                if (opcode not in _KNOWN and opcode < 0x80) or end > self._size:
                    resume = self._resync(summary, offset)
                    if data_end:
                        self.notes.append(f"the summary section is damaged from offset "
                                          f"{offset}; every data record was read")
                        break
                    if resume is not None:
                        self.losses.append(Loss(f"records from offset {offset} to {resume}",
                                                "are unreadable (damaged framing)"))
                        offset = resume
                    elif opcode == _CHUNK and end > self._size:
                        chunks.append(self._partial_chunk(handle, offset))
                        break
                    elif end > self._size:
                        self._cut(offset, "is cut off: the recording was interrupted")
                        break
                    else:
                        self._cut(offset, f"is unreadable (unknown record opcode {opcode})")
                        break
                    continue
                body = handle.read(length)
                if opcode == _CHUNK:
                    chunks.append(self._chunk(offset, body))
                elif opcode == _MESSAGE_INDEX and chunks:
                    self._message_index(body, chunks[-1])
                elif opcode == _MESSAGE:
                    self._top_level_message(offset, end, body)
                elif opcode in (_SCHEMA, _CHANNEL):
                    self._definition(opcode, body)
                elif opcode == _STATISTICS:
                    self._statistics = self._read_statistics(body)
                elif opcode == _DATA_END:
                    data_end = True
                elif opcode == _FOOTER:
                    footer = True
                    break
                offset = end
            if not footer and not data_end and offset >= self._size:
                self.notes.append(f"the file ends after a complete record (offset {offset}) "
                                  "without its summary: messages recorded later were never "
                                  "written")
        if not footer:
            self.notes.append("the MCAP file has no footer (the recording was interrupted)")
        if self._statistics is None and summary is not None:
            self._statistics = summary.statistics
        self._account(chunks)
        self._connections()

    def _summary(self) -> Any:
        """The file's summary (mcap's seeking reader), or ``None`` when the footer is gone."""
        from mcap.reader import SeekingReader

        try:
            with self.path.open("rb") as handle:  # no record can be longer than the file
                return SeekingReader(handle, record_size_limit=self._size).get_summary()
        except Exception:  # noqa: BLE001 - any failure means "no usable summary"
            return None

    @staticmethod
    def _resync(summary: Any, offset: int) -> int | None:
        """The next chunk after ``offset`` that the summary knows, else ``None``."""
        if summary is None:
            return None
        later = [ci.chunk_start_offset for ci in summary.chunk_indexes
                 if ci.chunk_start_offset > offset]
        return min(later) if later else None

    def _definition(self, opcode: int, body: bytes) -> None:
        from mcap.records import Channel, Schema

        try:
            if opcode == _SCHEMA:
                schema = Schema.read(_stream(body))
                self._schemas[schema.id] = (schema.name, schema.encoding,
                                            bytes(schema.data).decode("utf-8", "replace"))
            else:
                channel = Channel.read(_stream(body))
                self._channels[channel.id] = (channel.topic, channel.schema_id,
                                              channel.message_encoding)
        except Exception as err:  # noqa: BLE001 - EndOfFile, struct / unicode errors
            self.notes.append(f"an unreadable schema or channel record ({error_reason(err)})")

    @staticmethod
    def _read_statistics(body: bytes) -> Any:
        from mcap.records import Statistics

        try:
            return Statistics.read(_stream(body))
        except Exception:  # noqa: BLE001 - damaged statistics are just not used
            return None

    def _message_index(self, body: bytes, chunk: _ChunkState) -> None:
        if len(body) >= 6:
            channel, length = struct.unpack_from("<HI", body, 0)
            chunk.indexed[channel] += length // 16

    def _chunk(self, offset: int, body: bytes) -> _ChunkState:
        state = _ChunkState(offset)
        try:
            state.uncompressed, data = _parse_chunk(body, partial=False)
            self._add_messages(state, data, partial=False)
        except Damaged as err:
            state.failed = str(err)
            state.read.clear()
        return state

    def _partial_chunk(self, handle: BinaryIO, offset: int) -> _ChunkState:
        """The last chunk, cut off by the end of the file: its complete messages."""
        state = _ChunkState(offset, partial=True, failed="is cut off: the recording was "
                            "interrupted")
        handle.seek(offset + 9)
        try:
            state.uncompressed, data = _parse_chunk(handle.read(), partial=True)
            self._add_messages(state, data, partial=True)
        except Damaged:
            state.read.clear()
            state.parsed = 0
        return state

    def _add_messages(self, state: _ChunkState, data: bytes, partial: bool) -> None:
        times: list[int] = []
        size = 0
        for opcode, body in _records(data, partial):
            state.parsed += 9 + len(body)
            if opcode == _MESSAGE:
                if len(body) < 22:
                    raise Damaged("holds a message record shorter than its header")
                channel, _, log_time = struct.unpack_from("<HIQ", body, 0)
                state.read[channel] += 1
                times.append(log_time)
                size += 9 + len(body)
            elif opcode in (_SCHEMA, _CHANNEL):
                self._definition(opcode, body)
        if times:
            key = ("chunk", state.offset, partial)
            self._chunks.append(ChunkRef(min(times), max(times), len(self._chunks), key))
            self._span(times)
            self._ok_bytes += size
            self._counts.update(state.read)

    def _top_level_message(self, offset: int, end: int, body: bytes) -> None:
        if len(body) < 22:
            self.losses.append(Loss(f"message record at offset {offset}", "is too short",
                                    messages=1))
            return
        channel, _, log_time = struct.unpack_from("<HIQ", body, 0)
        self._counts[channel] += 1
        self._ok_bytes += 9 + len(body)
        self._span([log_time])
        self._chunks.append(ChunkRef(log_time, log_time, len(self._chunks),
                                     ("message", offset, False)))

    def _cut(self, offset: int, reason: str) -> None:
        missing = self._size - offset
        read = sum(self._counts.values())
        file_bytes = max(offset - 8, 0)  # what was read stands for what is missing
        self.losses.append(Loss(f"the end of the file (offset {offset}, {missing} bytes)",
                                reason, estimated=estimate(missing, file_bytes, read)))

    # -- loss accounting -----------------------------------------------------------------------

    def _topic(self, channel: int) -> str:
        return self._channels.get(channel, (f"channel {channel}", 0, ""))[0]

    def _account(self, chunks: list[_ChunkState]) -> None:
        read = sum(self._counts.values())
        for state in chunks:
            where = f"chunk at offset {state.offset}"
            if not state.failed:
                if sum(state.indexed.values()) > sum(state.read.values()):
                    self._chunk_loss(where, "lost messages its index lists",
                                     state.indexed - state.read)
            elif state.partial:
                if state.uncompressed:
                    guess = estimate(state.uncompressed - state.parsed, self._ok_bytes, read)
                else:
                    guess = estimate(self._size - state.offset, max(state.offset - 8, 0), read)
                self.losses.append(Loss(f"the last {where}", state.failed, estimated=guess))
            elif state.indexed:
                self._chunk_loss(where, state.failed, state.indexed - state.read)
            else:
                self.losses.append(Loss(where, state.failed, estimated=estimate(
                    state.uncompressed, self._ok_bytes, read)))
        self._reconcile(read)

    def _reconcile(self, read: int) -> None:
        """With the summary's statistics, losses of unknown size get exact counts."""
        stats = self._statistics
        unknown = [loss for loss in self.losses if loss.messages is None]
        if stats is None or not unknown:
            return
        known = Counter[str]()
        for loss in self.losses:
            if loss.messages is not None:
                known.update(loss.by_topic)
        rest = int(stats.message_count) - read - sum(known.values())
        if rest < 0:
            return
        by_topic = Counter[str]()
        for channel, n in stats.channel_message_counts.items():
            by_topic[self._topic(channel)] += int(n) - self._counts[channel]
        by_topic.subtract(known)
        merged = Loss(" and ".join(loss.where for loss in unknown),
                      "; ".join(dict.fromkeys(loss.reason for loss in unknown)),
                      messages=rest, by_topic=+by_topic)
        self.losses = [loss for loss in self.losses if loss.messages is not None] + [merged]

    def _chunk_loss(self, where: str, reason: str, lost: Counter[int]) -> None:
        by_topic: Counter[str] = Counter()
        for channel, n in lost.items():
            by_topic[self._topic(channel)] += n
        self.losses.append(Loss(where, reason, messages=sum(lost.values()), by_topic=by_topic))

    def _connections(self) -> None:
        none = MessageDefinition(MessageDefinitionFormat.NONE, "")
        for cid, (topic, schema_id, encoding) in sorted(self._channels.items()):
            if encoding != "cdr":
                raise BagError(f"{self.shown}: topic {topic}: message encoding {encoding!r} is "
                               "not supported (only cdr)")
            name, schema_encoding, text = self._schemas.get(schema_id, ("", "", ""))
            fmt = _FORMATS.get(schema_encoding, MessageDefinitionFormat.NONE)
            msgdef = MessageDefinition(fmt, text) if fmt is not MessageDefinitionFormat.NONE \
                else none
            conn = Connection(cid, topic, name, msgdef, "", self._counts[cid],
                              ConnectionExtRosbag2("cdr", []), self)
            self.connections.append(conn)
            self._by_channel[cid] = conn

    # -- reading -------------------------------------------------------------------------------

    def messages(
        self, connections: Sequence[Connection], start: int | None, stop: int | None
    ) -> Iterator[Raw]:
        """``(connection, log t_ns, raw CDR bytes)`` of ``connections`` in ``[start, stop)``."""
        wanted = {c.id for c in connections if c.owner is self}
        if not wanted:
            return
        with self.path.open("rb") as handle:

            def load(ref: ChunkRef) -> Iterator[Raw]:
                kind, offset, partial = ref.key
                handle.seek(offset)
                _, length = struct.unpack("<BQ", handle.read(9))
                if kind == "message":
                    bodies: Iterator[tuple[int, bytes]] = iter([(_MESSAGE, handle.read(length))])
                else:
                    body = handle.read() if partial else handle.read(length)
                    try:
                        _, data = _parse_chunk(body, partial)
                    except Damaged as err:
                        raise BagError(f"{self.shown}: chunk at offset {offset} changed while "
                                       f"reading: {err}") from err
                    bodies = _records(data, partial)
                for opcode, rec in bodies:
                    if opcode != _MESSAGE:
                        continue
                    channel, _, log_time = struct.unpack_from("<HIQ", rec, 0)
                    if channel in wanted:
                        yield self._by_channel[channel], int(log_time), rec[22:]

            yield from merge_chunks(self._chunks, load, start, stop)
