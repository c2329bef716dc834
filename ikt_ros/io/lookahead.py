"""A bag read and batch decoded a chunk ahead, handed out by log time (issue 16, offline replay).

::

    for chunk in decoded_chunks(bag, connections, decodable):
        k = chunk.upto(t_ns)                 # messages of the chunk stamped <= t_ns
        for i in chunk.singles_in(a, k):     # messages that are not in a block, ascending
            chunk.conns[i], chunk.times[i], chunk.raws[i]
        for run in chunk.runs:               # decoded blocks, one connection each
            lo, hi = run.rows_in(a, k)       # block rows of the messages a..k-1

A chunk is one MCAP chunk (:func:`ikt_ros.io.mcap_chunks.read_chunks`) or, for other bags,
:data:`CHUNK_MESSAGES` messages of :meth:`BagReader.raw_messages`; messages keep the order
rosbags gives. Each connection whose type ``decodable`` accepts has its messages of the chunk
decoded at once (:func:`ikt_ros.io.batch_decode.decode_run`): a :class:`Run` per block, with the
chunk positions of its rows; what ``decode_run`` hands back as a ``Single`` stays a single
message. So the work per message is one decoder pass per chunk, and a consumer takes any span of
log time with a few ``searchsorted`` calls.

A damaged bag met while reading (:class:`~ikt_ros.errors.DataLossError`) ends the iteration
with that error after the intact messages before it (the MCAP reader: the chunks before the
damaged one; otherwise every message read before the damage).
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from ikt_ros.errors import DataLossError
from ikt_ros.io.batch_decode import Block, Single, decode_run
from ikt_ros.io.mcap_chunks import read_chunks

__all__ = ["CHUNK_MESSAGES", "DecodedChunk", "Run", "decoded_chunks"]

CHUNK_MESSAGES = 2048
"""Messages per chunk for bags that are not read by MCAP chunks."""

Index = npt.NDArray[np.intp]


@dataclass(eq=False)
class Run:
    """One decoded ``block`` of connection ``conn``: its row ``r`` is message ``index[r]``."""

    conn: Any
    block: Block
    index: Index

    def __post_init__(self) -> None:
        self._positions: list[int] = self.index.tolist()  # bisect on a list beats numpy here

    def rows_in(self, start: int, stop: int) -> tuple[int, int]:
        """The rows ``(lo, hi)`` whose messages are at chunk positions ``start..stop-1``."""
        positions = self._positions
        return bisect.bisect_left(positions, start), bisect.bisect_left(positions, stop)


@dataclass(eq=False)
class DecodedChunk:
    """Messages ``conns[i]``, ``times[i]`` (log time, ns, non-decreasing), ``raws[i]``; the
    decoded ``runs`` and the positions of the other messages (``singles``, ascending)."""

    conns: list[Any]
    times: npt.NDArray[np.int64]
    raws: list[bytes]
    runs: list[Run]
    singles: Index

    def __post_init__(self) -> None:
        self._times: list[int] = self.times.tolist()  # bisect on lists beats numpy here
        self._singles: list[int] = self.singles.tolist()

    @property
    def n(self) -> int:
        """Messages in the chunk."""
        return int(self.times.size)

    def upto(self, t_ns: int) -> int:
        """How many messages are stamped at or before ``t_ns``."""
        return bisect.bisect_right(self._times, t_ns)

    def singles_in(self, start: int, stop: int) -> list[int]:
        """Positions of the single messages in ``start..stop-1``, ascending."""
        singles = self._singles
        return singles[bisect.bisect_left(singles, start):bisect.bisect_left(singles, stop)]


def _numbered(conns: list[Any]) -> tuple[list[Any], Index]:
    """The distinct connections of ``conns`` in order of first appearance, and the number of
    each message's connection in that list ``(n,)`` (by identity; numpy does the pass)."""
    ids = np.fromiter(map(id, conns), dtype=np.uintp, count=len(conns))
    if not ids.size or bool((ids == ids[0]).all()):
        return conns[:1], np.zeros(len(conns), dtype=np.intp)
    _, first_at, inverse = np.unique(ids, return_index=True, return_inverse=True)
    order = np.argsort(first_at)  # the distinct ids by first appearance
    rank = np.empty(order.size, dtype=np.intp)
    rank[order] = np.arange(order.size)
    return [conns[i] for i in first_at[order].tolist()], rank[inverse.ravel()]


def _decode(conns: list[Any], times: list[int], raws: list[bytes],
            decodable: Callable[[Any], bool], templates: dict[int, list[Any]]) -> DecodedChunk:
    firsts, codes = _numbered(conns)
    runs: list[Run] = []
    singles: list[npt.NDArray[np.intp]] = []
    for k, conn in enumerate(firsts):
        where = np.flatnonzero(codes == k) if len(firsts) > 1 else np.arange(len(conns))
        if not decodable(conn):
            singles.append(where)
            continue
        at = 0
        positions = where.tolist()
        lone: list[int] = []
        for block in decode_run(conn.msgtype, list(map(raws.__getitem__, positions)),
                                templates.setdefault(id(conn), [])):
            if isinstance(block, Single):
                lone.append(positions[at])
                at += 1
                continue
            runs.append(Run(conn, block, where[at:at + block.n]))
            at += block.n
        if lone:
            singles.append(np.asarray(lone, dtype=np.intp))
    alone = np.sort(np.concatenate(singles)) if singles else np.empty(0, dtype=np.intp)
    return DecodedChunk(conns, np.asarray(times, dtype=np.int64), raws, runs, alone)


def _grouped(bag: Any, connections: Sequence[Any]) -> Iterator[tuple[list[Any], list[int],
                                                                     list[bytes]]]:
    conns: list[Any] = []
    times: list[int] = []
    raws: list[bytes] = []
    try:
        for conn, t_ns, raw in bag.raw_messages(connections):
            conns.append(conn)
            times.append(t_ns)
            raws.append(raw)
            if len(times) >= CHUNK_MESSAGES:
                yield conns, times, raws
                conns, times, raws = [], [], []
    except DataLossError:
        if times:
            yield conns, times, raws
        raise
    if times:
        yield conns, times, raws


def decoded_chunks(bag: Any, connections: Sequence[Any],
                   decodable: Callable[[Any], bool]) -> Iterator[DecodedChunk]:
    """The messages of ``connections`` in ``bag`` (an open BagReader) as decoded chunks."""
    templates: dict[int, list[Any]] = {}
    source = read_chunks(bag, connections)
    for conns, times, raws in (source if source is not None else _grouped(bag, connections)):
        yield _decode(conns, times, raws, decodable, templates)
