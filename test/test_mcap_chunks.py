"""The chunk-level MCAP reader gives exactly rosbags' messages, in rosbags' order (issue 16)."""

from __future__ import annotations

import io
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ikt_ros.config import load_profile
from ikt_ros.errors import DataLossError
from ikt_ros.io import convert, mcap_chunks
from ikt_ros.io.bag_writer import BagWriter
from ikt_ros.io.bags import BagReader
from ikt_ros.io.lookahead import decoded_chunks
from ikt_ros.io.mcap_chunks import read_chunks
from ikt_ros.records import WrenchSample
from ikt_ros.sim.bag import write_bag
from ikt_ros.sim.session import simulate

UR5 = load_profile("ur5")


def flat(bag: BagReader) -> list[tuple[Any, int, bytes]]:
    chunks = read_chunks(bag, list(bag.select(None)))
    assert chunks is not None
    return [(c, t, r) for conns, times, raws in chunks
            for c, t, r in zip(conns, times, raws, strict=True)]


def same_as_rosbags(bag: BagReader) -> int:
    want = list(bag.raw_messages(list(bag.select(None))))
    got = flat(bag)
    assert len(got) == len(want)
    for (c1, t1, r1), (c2, t2, r2) in zip(got, want, strict=True):
        assert c1 is c2 and t1 == t2 and r1 == bytes(r2)
    return len(got)


@pytest.mark.parametrize("indexed", [True, False])
@pytest.mark.parametrize("compress", [True, False])
def test_simulated_session_reads_as_rosbags(tmp_path: Path, compress: bool, indexed: bool,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    if not indexed:  # the record-by-record walk (a chunk whose message index does not serve)
        monkeypatch.setattr(mcap_chunks, "_indexed", lambda *args: None)
    write_bag(tmp_path / "bag", UR5, simulate("ur5", ["blue-rice-100g"], ["shake", "drop"], 1),
              compress=compress)
    with BagReader(tmp_path / "bag") as bag:
        assert same_as_rosbags(bag) > 1000
    (file,) = (tmp_path / "bag").glob("*.mcap")
    with BagReader(file) as bare:  # a bare .mcap file: its channels are its connections
        assert same_as_rosbags(bare) > 1000


def test_an_unchunked_unindexed_mcap_extracts_as_the_chunked_one(tmp_path: Path) -> None:
    """``ros2 bag record --storage-preset-profile fastwrite`` writes MCAP without chunks,
    message indexes or CRCs: the same dataset as the chunked file, by whatever path reads it."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, IndexType, Writer

    from ikt_ros.extract import extract_bags

    write_bag(tmp_path / "bag", UR5, simulate("ur5", ["blue-rice-100g", "red-beans-50g"],
                                              ["shake", "drop"], 1))
    (chunked,) = (tmp_path / "bag").glob("*.mcap")
    flat_file = tmp_path / "fastwrite.mcap"
    with chunked.open("rb") as source, flat_file.open("wb") as sink:
        writer = Writer(sink, use_chunking=False, use_statistics=False,
                        use_summary_offsets=False, index_types=IndexType.NONE,
                        compression=CompressionType.NONE, enable_crcs=False)
        writer.start(profile="ros2", library="fastwrite-like")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, message in make_reader(source).iter_messages(log_time_order=False):
            assert schema is not None
            if schema.id not in schemas:
                schemas[schema.id] = writer.register_schema(schema.name, schema.encoding,
                                                            schema.data)
            if channel.id not in channels:
                channels[channel.id] = writer.register_channel(
                    channel.topic, channel.message_encoding, schemas[schema.id],
                    metadata=channel.metadata)
            writer.add_message(channels[channel.id], message.log_time, message.data,
                               message.publish_time, message.sequence)
        writer.finish()
    want, _ = extract_bags([chunked], UR5)
    got, summary = extract_bags([flat_file], UR5)
    assert summary.bags[0].trials == 4 and not summary.failed_messages
    for context in want.contexts("ur5"):
        np.testing.assert_array_equal(got.block("ur5", context).X, want.block("ur5", context).X)


def test_overlapping_chunks_and_equal_stamps_keep_rosbags_order(tmp_path: Path) -> None:
    """Messages written out of time order make chunks overlap; equal log times across topics
    and chunks must come out as rosbags' heap merge gives them."""
    rng = np.random.default_rng(3)
    with BagWriter(tmp_path / "bag", "mcap") as writer:
        writer.add_topic("/a", "geometry_msgs/msg/WrenchStamped")
        writer.add_topic("/b", "geometry_msgs/msg/WrenchStamped")
        for i in range(30_000):  # ~2.3 MB: three chunks of rosbags' 1 MB
            t = int(rng.integers(0, 400)) * 1_000_000  # many equal stamps
            sample = WrenchSample(t_ns=t, force=np.full(3, float(i)), torque=np.zeros(3))
            writer.write("/a" if i % 3 else "/b", t, convert.wrench_msg(sample))
    with BagReader(tmp_path / "bag") as bag:
        assert same_as_rosbags(bag) == 30_000
        some = [c for c in bag.select(None) if c.topic == "/b"]
        want = [(t, r) for _, t, r in bag.raw_messages(some)]
        chunks = read_chunks(bag, some)
        assert chunks is not None
        assert [(t, r) for _, times, raws in chunks for t, r in zip(times, raws,
                                                                    strict=True)] == want


def test_other_bags_are_left_to_rosbags(tmp_path: Path) -> None:
    segments = list(simulate("ur5", ["blue-rice-100g"], ["shake"], 1))
    write_bag(tmp_path / "db", UR5, segments, storage="sqlite3")
    with BagReader(tmp_path / "db") as bag:
        assert read_chunks(bag, list(bag.select(None))) is None
        lookahead = [(c, int(t)) for chunk in decoded_chunks(bag, list(bag.select(None)),
                                                             lambda conn: True)
                     for c, t in zip(chunk.conns, chunk.times, strict=True)]
        assert lookahead == [(c, t) for c, t, _ in bag.raw_messages(list(bag.select(None)))]
    write_bag(tmp_path / "mcap", UR5, segments)
    with BagReader(tmp_path / "mcap", recover=True) as bag:
        assert read_chunks(bag, list(bag.select(None))) is None


def test_a_damaged_chunk_is_data_loss(tmp_path: Path) -> None:
    write_bag(tmp_path / "bag", UR5, simulate("ur5", ["blue-rice-100g"], ["shake"], 1))
    (file,) = (tmp_path / "bag").glob("*.mcap")
    data = bytearray(file.read_bytes())
    middle = len(data) // 3
    data[middle:middle + 64] = bytes(64)  # inside the first chunk: zstd can no longer read it
    file.write_bytes(bytes(data))
    with BagReader(tmp_path / "bag") as bag:
        with pytest.raises(Exception):  # noqa: B017 - rosbags: its own ReaderError kinds
            list(bag.raw_messages(list(bag.select(None))))
        with pytest.raises(DataLossError, match="damaged MCAP chunk"):
            flat(bag)


def test_an_incomplete_message_index_falls_back_to_the_walk(tmp_path: Path) -> None:
    """A message the chunk's index does not list is found between the indexed records."""
    write_bag(tmp_path / "bag", UR5, simulate("ur5", ["blue-rice-100g"], ["shake"], 1),
              compress=False)
    with BagReader(tmp_path / "bag") as bag:
        storage = bag._readers[0].storage.storages[0]
        chunk = storage.chunks[0]
        bio = storage.bio
        bio.seek(chunk.chunk_start_offset + 9 + 40 + len(chunk.compression))
        records = bio.read(chunk.compressed_size)
        bio.seek(min(chunk.message_index_offsets.values()))
        index = bio.read(chunk.message_index_length)
        channels = {c.id: c for c in storage.connections}
        full = mcap_chunks._indexed(io.BytesIO(index), chunk._replace(
            message_index_offsets={0: 0}), records, channels)
        assert full is not None and full == mcap_chunks._walk(chunk, records, channels)
        # Re-serialise the index with the last entry of the first channel left out.
        out, pos = bytearray(), 0
        while pos < len(index):
            op, length = struct.unpack_from("<BQ", index, pos)
            channel, size = struct.unpack_from("<HI", index, pos + 9)
            pairs = index[pos + 15:pos + 15 + size]
            if not out:
                pairs = pairs[:-16]
            out += struct.pack("<BQHI", op, 6 + len(pairs), channel, len(pairs)) + pairs
            pos += 9 + length
        partial = chunk._replace(message_index_offsets={0: 0}, message_index_length=len(out))
        assert mcap_chunks._indexed(io.BytesIO(bytes(out)), partial, records, channels) is None
