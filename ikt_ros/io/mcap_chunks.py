"""Read an MCAP bag's raw messages a chunk at a time, in the order rosbags gives them (issue 16).

::

    chunks = read_chunks(bag, connections)      # None: not a plain indexed MCAP, use rosbags
    for conns, times, raws in chunks:           # one MCAP chunk each, log-time order
        ...                                     # conns[i] (a bag connection), times[i] (ns),
                                                # raws[i] (the serialised message, bytes)

rosbags' MCAP reader (``rosbags.rosbag2.storage_mcap``) wraps every record of a chunk in a
``BytesIO`` and merges all chunks through one generator per chunk: about 10 us per message, as
much as the replay's whole budget. Here a chunk is decompressed once (with rosbags' own
``decompress``: the same codecs, size and CRC checks) and its message records are walked with
``struct.unpack_from`` on the chunk's bytes.

Order. Exactly rosbags': within a chunk the messages sorted by log time (stable, so records of
equal time keep their file order); across chunks merged by (log time, chunk offset), which for
chunks that do not overlap in time (any recorder's) is the chunks one after the other.
``test/test_mcap_chunks.py`` compares both on MCAP bags, message by message.

Scope. Only a bag :class:`~ikt_ros.io.bags.BagReader` opened normally (not ``recover``) from
one rosbag2 MCAP storage file with a chunk index and no per-message compression; anything else
(sqlite3, ROS 1, split or damaged bags, unindexed MCAP) gives ``None`` and the caller reads with
rosbags. The chunk index and the channels come from rosbags' reader of the file (version 0.11:
``McapReader.chunks`` / ``.connections``); if those attributes are not there, ``None`` as well.
A damaged chunk raises :class:`~ikt_ros.errors.DataLossError` naming the bag, after the chunks
before it.
"""

from __future__ import annotations

import heapq
import itertools
import operator
import struct
from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from ikt_ros.errors import DataLossError, error_reason

__all__ = ["Chunk", "read_chunks"]

Chunk = tuple[list[Any], list[int], list[bytes]]
"""(connections, log times ns, raw messages) of one chunk, in rosbags' order."""

_MESSAGE = 0x05
_INDEX = 0x07
_INDEX_HEAD = struct.Struct("<HI")  # channel id, bytes of (log time, offset) pairs
_RECORD = struct.Struct("<BQ")  # opcode, record length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CRC = struct.Struct("<I")
_first = operator.itemgetter(0)


def _storage(bag: Any) -> tuple[Any, bool] | None:
    """rosbags' McapReader of the bag's one storage file and whether it sits in a rosbag2
    folder (its channels then map to the folder's connections), or None (module docstring)."""
    if getattr(bag, "recovered", True) or getattr(bag, "_recovered", None):
        return None
    readers = getattr(bag, "_readers", None)
    if not readers or len(readers) != 1:
        return None
    storage = getattr(readers[0], "storage", None)  # rosbags.rosbag2.Reader's plugin
    folder = type(storage).__name__ == "DirectoryReader"
    if folder:
        storages = getattr(storage, "storages", None)
        metadata = getattr(storage, "metadata", None)
        if not storages or len(storages) != 1 or getattr(metadata, "compression_mode", None):
            return None  # split, or compressed per message or per file
        storage = storages[0]
    if type(storage).__name__ != "McapReader" or not getattr(storage, "chunks", None) \
            or getattr(storage, "bio", None) is None:
        return None
    return storage, folder


def _channel_map(storage: Any, folder: bool, connections: Sequence[Any]) -> dict[int, Any]:
    """MCAP channel id -> the bag connection it belongs to. In a folder rosbags' rule (reader.py
    ``DirectoryReader.messages``: same topic, type and QoS extension, digests equal where both
    set); a bare file's connections are its channels."""
    if not folder:
        return {conn.id: conn for conn in connections}
    out: dict[int, Any] = {}
    for channel in storage.connections:
        for conn in connections:
            if (conn.topic == channel.topic and conn.msgtype == channel.msgtype
                    and conn.ext == channel.ext
                    and (not channel.digest or not conn.digest or conn.digest == channel.digest)):
                out[channel.id] = conn
                break
    return out


def read_chunks(bag: Any, connections: Sequence[Any]) -> Iterator[Chunk] | None:
    """The messages of ``connections`` one MCAP chunk at a time, or ``None`` (module docstring).

    ``bag``: an open :class:`~ikt_ros.io.bags.BagReader`; ``connections``: some of its
    connections (``bag.select(...)``).
    """
    found = _storage(bag)
    if found is None:
        return None
    storage, folder = found
    try:
        from rosbags.rosbag2.storage_mcap import decompress
    except ImportError:  # pragma: no cover - another rosbags layout
        return None
    channels = _channel_map(storage, folder, connections)
    if not channels:
        return iter(())
    chunks = [c for c in storage.chunks if any(c.channel_count.get(i, 0) for i in channels)]
    return _read(bag, storage, decompress, chunks, channels)


def _read(bag: Any, storage: Any, decompress: Any, chunks: list[Any],
          channels: dict[int, Any]) -> Iterator[Chunk]:
    ordered = all(a.message_end_time < b.message_start_time or
                  (a.message_end_time == b.message_start_time
                   and a.chunk_start_offset < b.chunk_start_offset)
                  for a, b in itertools.pairwise(chunks))
    parsed = (_parse(bag, storage, decompress, c, channels) for c in chunks)
    if ordered:  # one after the other: what rosbags' heap merge gives for such chunks
        for conns, times, raws in parsed:
            if times:
                yield conns, times, raws
        return
    # Overlapping chunks (rare): merge as rosbags does, by (log time, chunk offset).
    def keyed(i: int, chunk: Chunk) -> Iterator[tuple[int, int, int, Any, bytes]]:
        offset = chunks[i].chunk_start_offset
        for k, t in enumerate(chunk[1]):
            yield t, offset, k, chunk[0][k], chunk[2][k]

    merged = heapq.merge(*(keyed(i, _parse(bag, storage, decompress, c, channels))
                           for i, c in enumerate(chunks)))
    out: Chunk = ([], [], [])
    for t, _, _, conn, raw in merged:
        out[0].append(conn)
        out[1].append(t)
        out[2].append(raw)
        if len(out[1]) >= 4096:
            yield out
            out = ([], [], [])
    if out[1]:
        yield out


def _parse(bag: Any, storage: Any, decompress: Any, chunk: Any,
           channels: dict[int, Any]) -> Chunk:
    """One chunk's wanted messages sorted by log time (stable), as rosbags' ``msgsrc``."""
    try:
        bio = storage.bio
        bio.seek(chunk.chunk_start_offset + 9 + 24)
        (crc,) = _CRC.unpack(bio.read(4))
        bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
        compressed = bio.read(chunk.compressed_size)
        if len(compressed) != chunk.compressed_size:
            raise ValueError(f"truncated chunk at offset {chunk.chunk_start_offset}")
        data = decompress(compressed, chunk.compression, chunk.uncompressed_size, crc)
        found = _indexed(bio, chunk, data, channels)
        return found if found is not None else _walk(chunk, data, channels)
    except DataLossError:
        raise
    except Exception as err:  # damage: what rosbags would raise as a ReaderError
        raise DataLossError(f"{bag.path}: a damaged MCAP chunk: {error_reason(err)}; read what "
                            "is intact with recover=True (ikt inspect / extract --recover)"
                            ) from err


def _walk(chunk: Any, data: bytes, channels: dict[int, Any]) -> Chunk:
    """Every record of the chunk in turn (rosbags' way; used when the index does not serve)."""
    found: list[tuple[int, Any, bytes]] = []
    pos, end = 0, len(data)
    unpack_record, unpack_head = _RECORD.unpack_from, _MESSAGE_HEAD.unpack_from
    get = channels.get
    while pos < end:
        op, length = unpack_record(data, pos)
        body = pos + 9
        pos = body + length
        if pos > end:
            raise ValueError(f"a record runs past the end of the chunk at offset "
                             f"{chunk.chunk_start_offset}")
        if op != _MESSAGE:
            continue
        channel, _, log_time, _ = unpack_head(data, body)
        conn = get(channel)
        if conn is not None and chunk.message_start_time <= log_time <= chunk.message_end_time:
            found.append((log_time, conn, data[body + 22:pos]))
    found.sort(key=_first)  # stable: equal log times keep their file order
    if not found:
        return [], [], []
    times, conns, raws = zip(*found, strict=True)
    return list(conns), list(times), list(raws)


def _gather(raw: npt.NDArray[np.uint8], at: npt.NDArray[np.int64], width: int,
            dtype: str) -> npt.NDArray[Any]:
    """The little-endian integers of ``width`` bytes at byte offsets ``at`` of ``raw``."""
    out: npt.NDArray[Any] = raw[at[:, None] + np.arange(width)].copy().view(dtype).ravel()
    return out


def _indexed(bio: Any, chunk: Any, data: bytes, channels: dict[int, Any]) -> Chunk | None:
    """The chunk's messages located by its MessageIndex records (MCAP spec: one per channel,
    after the chunk, (log time, offset) per message), read as arrays instead of record by
    record. Every indexed record is checked (opcode, channel, log time, bounds) and the bytes
    between them are walked: a message record there (an incomplete index) or anything that
    does not add up gives None, and the caller walks the whole chunk."""
    offsets = getattr(chunk, "message_index_offsets", None)
    if not offsets or not getattr(chunk, "message_index_length", 0):
        return None
    first = min(offsets.values())
    bio.seek(first)
    index = bio.read(chunk.message_index_length)
    times_l, offs_l, ids_l = [], [], []
    pos = 0
    while pos + 9 <= len(index):
        op, length = _RECORD.unpack_from(index, pos)
        body, pos = pos + 9, pos + 9 + length
        if op != _INDEX or pos > len(index):
            return None
        channel, size = _INDEX_HEAD.unpack_from(index, body)
        if size % 16 or 6 + size > length:
            return None
        pairs = np.frombuffer(index, dtype="<u8", count=size // 8, offset=body + 6)
        times_l.append(pairs[0::2])
        offs_l.append(pairs[1::2])
        ids_l.append(np.full(size // 16, channel, dtype=np.int64))
    if not times_l:
        return None
    times = np.concatenate(times_l).astype(np.int64)
    offs = np.concatenate(offs_l).astype(np.int64)
    ids = np.concatenate(ids_l)
    end = len(data)
    order = np.argsort(offs, kind="stable")
    times, offs, ids = times[order], offs[order], ids[order]
    if offs.size and (offs[0] < 0 or offs[-1] + 31 > end):
        return None
    raw = np.frombuffer(data, dtype=np.uint8)
    lengths = _gather(raw, offs + 1, 8, "<u8").astype(np.int64)
    stops = offs + 9 + lengths
    if (np.any(raw[offs] != _MESSAGE) or np.any(lengths < 22) or np.any(stops > end)
            or np.any(_gather(raw, offs + 9, 2, "<u2") != ids)
            or np.any(_gather(raw, offs + 15, 8, "<u8").astype(np.int64) != times)
            or np.any(stops[:-1] > offs[1:])):
        return None
    gaps = [(0, int(offs[0]) if offs.size else end)]
    between = np.flatnonzero(stops[:-1] < offs[1:])
    gaps += list(zip(stops[between].tolist(), offs[between + 1].tolist(), strict=True))
    gaps.append((int(stops[-1]) if offs.size else end, end))
    for a, b in gaps:  # schemas and channels sit there; a message would mean a partial index
        while a < b:
            if a + 9 > b:
                return None
            op, length = _RECORD.unpack_from(data, a)
            a += 9 + length
            if op == _MESSAGE or a > b:
                return None
    wanted = np.isin(ids, np.fromiter(channels, dtype=np.int64, count=len(channels)))
    wanted &= (times >= chunk.message_start_time) & (times <= chunk.message_end_time)
    pick = np.flatnonzero(wanted)
    pick = pick[np.argsort(times[pick], kind="stable")]  # by time, file order among equals
    starts, stops_l = (offs[pick] + 31).tolist(), stops[pick].tolist()
    return (list(map(channels.__getitem__, ids[pick].tolist())), times[pick].tolist(),
            [data[a:b] for a, b in zip(starts, stops_l, strict=True)])
