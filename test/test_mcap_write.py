"""ikt_ros.io.mcap_write (BagWriter.write_many's MCAP path): the bytes of rosbags' own writer.

Each case writes one bag through rosbags message by message (``write_raw``) and one through
``write_many`` and compares the files byte for byte: chunks closed in the middle of a block,
a message larger than a chunk, a block ending exactly on a chunk's close, messages written by
rosbags into the same chunk before a block (the message index's channel order), empty blocks.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ikt_ros.io.bag_writer import BagWriter
from ikt_ros.io.bags import BagReader
from ikt_ros.io.mcap_write import message_records

Item = tuple[str, int, bytes]
TOPICS = ("/a", "/b", "/c")
TYPE = "std_msgs/msg/String"


def _payload(writer: BagWriter, topic: str, text: str) -> bytes:
    cls = writer.typestore.types[TYPE]
    return writer.serialize(topic, cls(data=text))


def _bag(path: Path, blocks: list[list[Item]], many: bool, compression: Any = "none",
         before: tuple[Item, ...] = ()) -> dict[str, bytes]:
    with BagWriter(path, "mcap", compression=compression) as bag:
        for topic in TOPICS:
            bag.add_topic(topic, TYPE)
        for topic, t, data in before:  # rosbags' own per-message write
            bag.write_raw(topic, t, data)
        for block in blocks:
            if many:
                bag.write_many(block)
            else:
                for topic, t, data in block:
                    bag.write_raw(topic, t, data)
    return {p.name: p.read_bytes() for p in sorted(path.iterdir())}


def _items(writer_path: Path, sizes: list[int], topics: list[str], t0: int = 10**9
           ) -> list[Item]:
    """Messages of the given payload sizes (strings of that many characters) and topics."""
    with BagWriter(writer_path, "mcap") as w:
        for topic in TOPICS:
            w.add_topic(topic, TYPE)
        out = [(topic, t0 + 1000 * i, _payload(w, topic, "x" * size))
               for i, (size, topic) in enumerate(zip(sizes, topics, strict=True))]
        w.abort()
    return out


def _same(tmp_path: Path, blocks: list[list[Item]], **kw: Any) -> dict[str, bytes]:
    one = _bag(tmp_path / "one" / "bag", blocks, many=False, **kw)
    many = _bag(tmp_path / "many" / "bag", blocks, many=True, **kw)
    assert set(one) == {"bag.mcap", "metadata.yaml"}
    assert one == many
    return many


def test_a_block_spanning_several_chunks(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    n = 3000
    sizes = rng.integers(0, 2000, n).tolist()
    topics = [TOPICS[i] for i in rng.integers(0, 3, n)]
    items = _items(tmp_path / "w", sizes, topics)
    files = _same(tmp_path, [items[:10], items[10:2500], [], items[2500:]])
    assert len(files["bag.mcap"]) > 2 * 2**20  # the middle block alone closed a chunk
    with BagReader(tmp_path / "many" / "bag") as reader:
        got = [(c.topic, t, bytes(d)) for c, t, d in reader.raw_messages(reader.select())]
    assert got == items


@pytest.mark.parametrize("compression", ["none", "zstd"])
def test_a_message_larger_than_a_chunk_and_a_block_that_ends_a_chunk(
        tmp_path: Path, compression: str) -> None:
    big = 2**20 + 5000
    items = _items(tmp_path / "w", [10, big, 10, 2**20 - 200, 300, 7],
                   ["/a", "/b", "/a", "/c", "/c", "/b"])
    # block 1 ends with the message that takes the chunk past 1 MiB: it closes there
    _same(tmp_path, [items[:2], items[2:5], items[5:]], compression=compression)


def test_rosbags_messages_before_a_block_keep_the_index_order(tmp_path: Path) -> None:
    items = _items(tmp_path / "w", [5, 6, 7, 8, 9], ["/c", "/a", "/b", "/c", "/a"])
    before = (("/b", 10**9 - 5, items[2][2]), ("/c", 10**9 - 3, items[0][2]))
    _same(tmp_path, [items[:3], items[3:]], before=before)


def test_message_records_layout() -> None:
    payloads = [b"", b"abc", b"\x00" * 9]
    blob, ends = message_records(np.array([1, 2, 1]), np.array([5, 6, 2**63 - 1]), payloads)
    assert ends.tolist() == [31, 65, 105]
    assert blob[:31] == (b"\x05" + (22).to_bytes(8, "little") + (1).to_bytes(2, "little")
                         + bytes(4) + (5).to_bytes(8, "little") * 2)
    assert blob[31 + 31:65] == b"abc"
    assert blob[65 + 1:65 + 9] == (22 + 9).to_bytes(8, "little")
    assert blob[65 + 15:65 + 23] == (2**63 - 1).to_bytes(8, "little")


def test_write_block_is_write_many_in_columns(tmp_path: Path) -> None:
    from ikt_ros.errors import BagError

    items = _items(tmp_path / "w", [3, 4, 5, 6], ["/c", "/a", "/c", "/b"])
    names = ["/c", "/a", "/b"]
    for storage in ("mcap", "sqlite3"):
        paths = []
        for columns in (False, True):
            path = tmp_path / f"{storage}-{columns}"
            with BagWriter(path, storage) as bag:  # type: ignore[arg-type]
                for topic in TOPICS:
                    bag.add_topic(topic, TYPE)
                if columns:
                    bag.write_block(names, [0, 1, 0, 2], [t for _, t, _ in items],
                                    [d for _, _, d in items])
                else:
                    bag.write_many(items)
                assert dict(bag.counts) == {"/a": 1, "/b": 1, "/c": 2}
            paths.append(path)
        with BagReader(paths[0]) as a, BagReader(paths[1]) as b:
            assert ([(c.topic, t, bytes(d)) for c, t, d in a.raw_messages(a.select())]
                    == [(c.topic, t, bytes(d)) for c, t, d in b.raw_messages(b.select())])
    with pytest.raises(BagError, match="2 topic indexes, 1 stamps"), \
            BagWriter(tmp_path / "bad1", "mcap") as bag:
        bag.add_topic("/a", TYPE)
        bag.write_block(["/a"], [0, 0], [5], [b"", b""])
    with pytest.raises(BagError, match="topic index out of range"), \
            BagWriter(tmp_path / "bad2", "mcap") as bag:
        bag.add_topic("/a", TYPE)
        bag.write_block(["/a"], [1], [5], [b""])
    assert not (tmp_path / "bad1").exists() and not (tmp_path / "bad2").exists()
