"""Append a block of serialised messages to rosbags' MCAP writer, and close its chunks, with
numpy instead of per-message Python calls: the bytes rosbags' own ``McapWriter.write`` and
``McapWriter.close_chunk`` write (rosbags 0.11.9, ``rosbag2/storage_mcap.py``).

::

    append_block(storage, cids, t_ns, payloads, limit)   # cids, t_ns: (n,) ints; payloads: n bytes

Used by :meth:`ikt_ros.io.bag_writer.BagWriter.write_block` (and ``write_many``) only once it
has checked that the storage is that writer (``_fast_mcap``); ``test_mcap_write.py`` and
``test_bag_writer_many.py`` compare the bag files with the ones rosbags writes message by
message. The last chunk is still closed by rosbags (``McapWriter.close``), from the same lists.

Layouts (MCAP, little endian): a Message record is opcode ``0x05``, u64 record length, u16
channel, u32 sequence (0), u64 log time, u64 publish time, then the payload; a Chunk ``0x06``
holds the pending records (compressed); after it, one MessageIndex ``0x07`` per channel (u16
channel, u32 byte length, then (u64 log time, u64 offset in the chunk) per message, in the order
the channels first appeared in the chunk); the ChunkIndex record body is kept for the summary.
"""

from __future__ import annotations

import itertools
import struct
from collections import defaultdict
from io import BytesIO
from typing import Any

import numpy as np
import numpy.typing as npt

_HEADER = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                    ("log", "<u8"), ("publish", "<u8")])
"""An MCAP Message record's header, packed: 31 bytes."""
_U64 = struct.Struct("<Q")


def message_records(cids: npt.NDArray[np.int64], t_ns: npt.NDArray[np.int64],
                    payloads: list[bytes]) -> tuple[bytes, npt.NDArray[np.int64]]:
    """The Message records of ``payloads`` (channel ``cids``, log = publish time ``t_ns``, both
    ``(n,)``) back to back, and where each record ends in them ``(n,)`` (bytes)."""
    n = len(payloads)
    lengths = np.fromiter(map(len, payloads), dtype=np.int64, count=n)
    head = np.zeros(n, dtype=_HEADER)
    head["op"] = 0x05
    head["length"] = 22 + lengths
    head["channel"] = cids
    head["log"] = t_ns
    head["publish"] = t_ns
    raw = head.tobytes()
    width = _HEADER.itemsize
    parts: list[bytes] = [b""] * (2 * n)
    parts[0::2] = [raw[i:i + width] for i in range(0, n * width, width)]
    parts[1::2] = payloads
    return b"".join(parts), np.cumsum(lengths + width)


def append_block(storage: Any, cids: npt.NDArray[np.int64], t_ns: npt.NDArray[np.int64],
                 payloads: list[bytes], limit: int) -> None:
    """Append messages to ``storage`` (a rosbags ``McapWriter``) in the given order, closing
    the pending chunk after the message that takes it over ``limit`` bytes, as its ``write``
    does; the chunks' and storage's time ranges and the chunks' message indexes are updated
    (not the channel statistics: the caller counts)."""
    n = len(payloads)
    if n == 0:
        return
    blob, ends = message_records(cids, t_ns, payloads)
    begins = ends - np.diff(ends, prepend=0)  # where each record starts in ``blob``
    view = memoryview(blob)
    storage.message_start_time = min(storage.message_start_time, int(t_ns.min()))
    storage.message_end_time = max(storage.message_end_time, int(t_ns.max()))
    pos, base = 0, 0
    while pos < n:
        chunk = storage.chunk
        at = chunk.bio.tell()
        after = ends[pos:] - base + at  # the chunk's size after each message
        over = int(np.searchsorted(after, limit, side="right"))  # first message past it
        stop = pos + min(over + 1, n - pos)
        end = int(ends[stop - 1])
        times = t_ns[pos:stop]
        chunk.message_start_time = min(chunk.message_start_time, int(times.min()))
        chunk.message_end_time = max(chunk.message_end_time, int(times.max()))
        _index(chunk.msgs, cids[pos:stop], times, begins[pos:stop] - base + at)
        chunk.bio.write(view[base:end])
        if over < n - pos:
            close_chunk(storage)
        pos, base = stop, end


def _index(msgs: dict[int, list[tuple[int, int]]], cids: npt.NDArray[np.int64],
           t_ns: npt.NDArray[np.int64], offsets: npt.NDArray[np.int64]) -> None:
    """Extend the chunk's per-channel (log time, offset) lists; new channels in the order of
    their first message."""
    found, first = np.unique(cids, return_index=True)
    for cid in found[np.argsort(first)].tolist():
        sel = cids == cid
        msgs[cid].extend(zip(t_ns[sel].tolist(), offsets[sel].tolist(), strict=True))


def _record(opcode: int, body: bytes) -> bytes:
    return bytes((opcode,)) + _U64.pack(len(body)) + body


def _string(text: str) -> bytes:
    data = text.encode()
    return struct.pack("<I", len(data)) + data


def close_chunk(storage: Any) -> None:
    """Write the pending chunk, its message indexes and keep its chunk index: the bytes of
    rosbags' ``McapWriter.close_chunk``, with the message indexes packed by numpy."""
    chunk = storage.chunk
    size = chunk.bio.tell()
    compressed = storage.compressor(chunk.bio.getvalue())
    body = (struct.pack("<QQQI", chunk.message_start_time, chunk.message_end_time, size, 0)
            + _string(storage.compression) + _U64.pack(len(compressed)))
    out = storage.bio
    chunk_start = out.tell()
    out.write(bytes((0x06,)) + _U64.pack(len(body) + len(compressed)))
    out.write(body)
    out.write(compressed)
    chunk_end = out.tell()
    offsets: list[tuple[int, int]] = []
    for cid, entries in chunk.msgs.items():
        offsets.append((cid, out.tell()))
        pairs = np.fromiter(itertools.chain.from_iterable(entries), dtype="<u8",
                            count=2 * len(entries))
        out.write(_record(0x07, struct.pack("<HI", cid, len(entries) * 16) + pairs.tobytes()))
    index = BytesIO()
    index.write(struct.pack("<QQQQI", chunk.message_start_time, chunk.message_end_time,
                            chunk_start, chunk_end - chunk_start, len(offsets) * 10))
    for cid, offset in offsets:
        index.write(struct.pack("<HQ", cid, offset))
    index.write(_U64.pack(out.tell() - chunk_end))
    index.write(_string(storage.compression))
    index.write(struct.pack("<QQ", len(compressed), size))
    storage.chunks.append(index)
    storage.chunk = type(chunk)(2**63 - 1, 0, BytesIO(), defaultdict(list))
