"""Read the complete records of a truncated MCAP file (a recording killed before its footer).

rosbags needs an MCAP file's footer and summary; a file cut short has neither. The ``mcap``
library's stream reader walks the records from the start instead; everything up to the first
incomplete record (usually the chunk being written, at most about 1 MiB) is recovered.

Used by :class:`ikt_ros.io.bags.BagReader` with ``recover=True``; not meant to be used directly::

    stream = McapStream(path, shown=path)     # scans once: schemas, channels, counts, times
    stream.connections                        # rosbags Connection per channel (definitions kept)
    for conn, t_ns, raw in stream.messages(stream.connections, None, None): ...
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinition,
    MessageDefinitionFormat,
)

from ikt_ros.errors import BagError

_FORMATS = {"ros2msg": MessageDefinitionFormat.MSG, "ros2idl": MessageDefinitionFormat.IDL}


class McapStream:
    """The readable prefix of an MCAP file, in file order (checked to be log-time order).

    ``path`` is read; ``shown`` is the name used in error messages. ``start_ns`` / ``end_ns``
    are the first and last log times (int ns), ``None`` without messages.
    """

    def __init__(self, path: Path, shown: Path) -> None:
        self.path = path
        self.shown = shown
        self.connections: list[Connection] = []
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self._by_channel: dict[int, Connection] = {}
        self._scan()

    def _records(self) -> Iterator[Any]:
        from mcap.stream_reader import StreamReader

        with self.path.open("rb") as handle:
            try:
                yield from StreamReader(handle, record_size_limit=2**31).records
            except Exception:  # noqa: BLE001 - EndOfFile, struct.error, ...: the truncated tail ends the file.
                return

    def _scan(self) -> None:
        schemas: dict[int, MessageDefinition] = {}
        names: dict[int, str] = {}
        channels: dict[int, tuple[str, str, str]] = {}
        counts: Counter[int] = Counter()
        previous = -(2**63)
        for record in self._records():
            kind = type(record).__name__
            if kind == "Schema":
                fmt = _FORMATS.get(record.encoding, MessageDefinitionFormat.NONE)
                text = bytes(record.data).decode("utf-8", errors="replace")
                if fmt is MessageDefinitionFormat.NONE:
                    text = ""
                schemas[record.id] = MessageDefinition(fmt, text)
                names[record.id] = record.name
            elif kind == "Channel":
                channels[record.id] = (record.topic, names.get(record.schema_id, ""),
                                       record.message_encoding)
            elif kind == "Message":
                if record.log_time < previous:
                    raise BagError(f"{self.shown}: the truncated MCAP file's messages are not "
                                   "in log-time order; they cannot be recovered in order")
                previous = record.log_time
                counts[record.channel_id] += 1
                if self.start_ns is None:
                    self.start_ns = int(record.log_time)
                self.end_ns = int(record.log_time)
        by_name = {names[i]: d for i, d in schemas.items()}
        none = MessageDefinition(MessageDefinitionFormat.NONE, "")
        for cid, (topic, msgtype, encoding) in sorted(channels.items()):
            if encoding != "cdr":
                raise BagError(f"{self.shown}: topic {topic}: message encoding {encoding!r} is "
                               "not supported (only cdr)")
            conn = Connection(cid, topic, msgtype, by_name.get(msgtype, none), "", counts[cid],
                              ConnectionExtRosbag2("cdr", []), self)
            self.connections.append(conn)
            self._by_channel[cid] = conn

    def messages(
        self, connections: Sequence[Connection], start: int | None, stop: int | None
    ) -> Iterator[tuple[Connection, int, bytes]]:
        """``(connection, log t_ns, raw CDR bytes)`` of ``connections`` in ``[start, stop)``."""
        wanted = {c.id for c in connections}
        for record in self._records():
            if type(record).__name__ != "Message" or record.channel_id not in wanted:
                continue
            t_ns = int(record.log_time)
            if (start is None or t_ns >= start) and (stop is None or t_ns < stop):
                yield self._by_channel[record.channel_id], t_ns, bytes(record.data)
