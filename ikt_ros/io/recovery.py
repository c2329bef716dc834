"""What the recovering bag readers share: loss accounting and a lazy merge of chunks by time.

A damaged storage file (a truncated or corrupt MCAP, a ROS 1 bag whose index is damaged, a
truncated sqlite3 file) is read by one of :class:`~ikt_ros.io.mcap_recovery.McapRecovery`,
:class:`~ikt_ros.io.ros1_recovery.Ros1Recovery` or :class:`~ikt_ros.io.db3_recovery.Db3Recovery`.
Each is a :class:`RecoveredFile`: the readable messages, as rosbags ``Connection`` s, plus one
:class:`Loss` per damaged place saying where, why and how many messages it cost (counted where
the file says so -- an MCAP message index, a ROS 1 index record, a row id -- else estimated from
the missing bytes and marked ``about``). :class:`~ikt_ros.io.bags.BagReader` uses them with
``recover=True``; nothing here is meant to be used directly.
"""

from __future__ import annotations

import heapq
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from rosbags.interfaces import Connection

from ikt_ros.errors import error_reason

__all__ = ["ChunkRef", "Loss", "RecoveredFile", "estimate", "merge_chunks"]

Raw = tuple[Connection, int, bytes]
"""``(connection, log t_ns, serialised bytes)``, what ``raw_messages`` yields."""


@dataclass
class Loss:
    """One damaged place of a file and the messages it cost.

    ``messages`` is the exact count when the file tells it, else ``None`` and ``estimated``
    holds an estimate from the missing bytes (``None`` when even that is impossible).
    """

    where: str
    reason: str
    messages: int | None = None
    estimated: int | None = None
    by_topic: Counter[str] = field(default_factory=Counter)

    @property
    def count(self) -> int:
        """The exact count, else the estimate, else 0."""
        if self.messages is not None:
            return self.messages
        return self.estimated or 0

    def describe(self) -> str:
        """E.g. ``chunk at offset 2980 failed to decompress (...): 40 messages lost (/x 40)``."""
        if self.messages is not None:
            lost = f"{self.messages} messages lost"
        elif self.estimated is not None:
            lost = f"about {self.estimated} messages lost (estimated from the missing bytes)"
        else:
            lost = "an unknown number of messages lost"
        topics = ", ".join(f"{t} {n}" for t, n in sorted(self.by_topic.items()) if n)
        return f"{self.where} {self.reason}: {lost}" + (f" ({topics})" if topics else "")


def estimate(missing_bytes: int, bytes_read: int, messages_read: int) -> int | None:
    """Messages in ``missing_bytes``, at the average size of the ones read (``None``: no basis)."""
    if missing_bytes <= 0:
        return 0
    if messages_read <= 0 or bytes_read <= 0:
        return None
    return max(1, round(missing_bytes * messages_read / bytes_read))


@dataclass(frozen=True)
class ChunkRef:
    """A block of messages (a chunk, or a run of rows): its log-time range and how to load it."""

    start_ns: int
    end_ns: int
    order: int
    key: Any


def merge_chunks(
    chunks: Sequence[ChunkRef],
    load: Callable[[ChunkRef], Iterable[Raw]],
    start: int | None,
    stop: int | None,
) -> Iterator[Raw]:
    """The messages of ``chunks`` in log-time order, loading a chunk only when it is needed.

    A chunk is loaded once the smallest pending log time reaches its ``start_ns``, so memory
    holds only the chunks that overlap in time (one or two for a recorder's output). Ties keep
    chunk order, then the order within a chunk.
    """
    refs = sorted((c for c in chunks
                   if not (stop is not None and c.start_ns >= stop)
                   and not (start is not None and c.end_ns < start)),
                  key=lambda c: (c.start_ns, c.order))
    heap: list[tuple[int, int, int, Connection, bytes]] = []
    seq = 0
    i = 0
    while i < len(refs) or heap:
        while i < len(refs) and (not heap or refs[i].start_ns <= heap[0][0]):
            ref = refs[i]
            for conn, t_ns, data in load(ref):
                if (start is None or t_ns >= start) and (stop is None or t_ns < stop):
                    heapq.heappush(heap, (t_ns, ref.order, seq, conn, data))
                    seq += 1
            i += 1
        if heap:
            t_ns, _, _, conn, data = heapq.heappop(heap)
            yield conn, t_ns, data


class RecoveredFile:
    """The readable part of one damaged storage file (see the module docstring).

    Subclasses fill :attr:`connections` (rosbags ``Connection`` s whose ``msgcount`` is what
    can be read), :attr:`losses`, :attr:`start_ns` / :attr:`end_ns` and implement
    :meth:`messages`. ``path`` is read; ``shown`` names the file in messages.
    """

    def __init__(self, path: Path, shown: Path) -> None:
        self.path = path
        self.shown = shown
        self.connections: list[Connection] = []
        self.losses: list[Loss] = []
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        self.notes: list[str] = []
        """Findings that cost no message (e.g. a damaged index that a scan replaced)."""

    def close(self) -> None:
        """Release what the reader holds (nothing here; the sqlite3 reader closes its copy)."""

    @property
    def lost(self) -> int:
        """Messages lost, exact counts plus estimates."""
        return sum(loss.count for loss in self.losses)

    def _span(self, times: Iterable[int]) -> None:
        for t_ns in times:
            if self.start_ns is None or t_ns < self.start_ns:
                self.start_ns = t_ns
            if self.end_ns is None or t_ns > self.end_ns:
                self.end_ns = t_ns

    def messages(
        self, connections: Sequence[Connection], start: int | None, stop: int | None
    ) -> Iterator[Raw]:
        """``(connection, log t_ns, raw bytes)`` of ``connections`` in ``[start, stop)``."""
        raise NotImplementedError


class Damaged(Exception):
    """A record or chunk that cannot be decoded (the reason is the message)."""


def decompress(compression: str, data: bytes, *, partial: bool, size: int | None = None) -> bytes:
    """A chunk's payload decompressed: ``""``/``none``, ``zstd``, ``lz4`` (frames) or ``bz2``.

    ``partial``: ``data`` is cut off; return what its stream decompresses to so far.
    ``size``: the expected size (zstd frames without a content size need it). Raises
    :class:`Damaged` when the data do not decompress or the compression is unknown.
    """
    try:
        if compression in ("", "none"):
            return data
        if compression == "zstd":
            import zstandard

            if partial:
                return bytes(zstandard.ZstdDecompressor().decompressobj().decompress(data))
            if size is None:
                return bytes(zstandard.ZstdDecompressor().decompress(data))
            return bytes(zstandard.ZstdDecompressor().decompress(data, max_output_size=size))
        if compression == "lz4":
            import lz4.frame

            if partial:
                return bytes(lz4.frame.LZ4FrameDecompressor().decompress(data))
            return bytes(lz4.frame.decompress(data))
        if compression == "bz2":
            import bz2

            return bz2.BZ2Decompressor().decompress(data) if partial else bz2.decompress(data)
    except Exception as err:
        raise Damaged(f"failed to decompress ({error_reason(err)})") from err
    raise Damaged(f"uses unsupported compression {compression!r}")
