"""BagWriter.write_many: the same bag, byte for byte, as writing each message on its own."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ikt_ros.errors import BagError
from ikt_ros.io import bag_writer, convert
from ikt_ros.io.bag_writer import BagWriter
from ikt_ros.io.bags import BagReader
from ikt_ros.records import JointSample, WrenchSample

JOINT, WRENCH = "sensor_msgs/msg/JointState", "geometry_msgs/msg/WrenchStamped"


def _items(writer: BagWriter, n: int) -> list[tuple[str, int, bytes]]:
    """Interleaved joint states and wrenches, payloads of varying size, one out of stamp order
    at the end (a reader sorts them), enough of them for several 1 MiB MCAP chunks."""
    out = []
    for i in range(n):
        t = 1_000_000_000 + i * 1_000_000
        names = [f"joint_{k}" for k in range(1 + i % 7)]
        values = np.full(len(names), 0.1 * i)
        msg = convert.joint_state_msg(JointSample(t, values, values, values), names)
        out.append(("/joints", t, writer.serialize("/joints", msg)))
        if i % 3 == 0:
            w = convert.wrench_msg(WrenchSample(t + 5, np.array([1.0, 2.0, i]), np.ones(3)),
                                   frame_id="tool0")
            out.append(("/wrench", t + 5, writer.serialize("/wrench", w)))
    out.append(("/wrench", 999_000_000, out[-1][2]))  # earlier than the first
    return out


def _write(path: Path, storage: Any, compression: Any, many: bool, n: int) -> None:
    with BagWriter(path, storage, compression=compression) as bag:
        bag.add_topic("/joints", JOINT, "sensor_data")
        bag.add_topic("/wrench", WRENCH, "sensor_data")
        items = _items(bag, n)
        half = len(items) // 2
        if many:
            bag.write_many(items[:half])
            bag.write_many(iter(items[half:]))
        else:
            for topic, t, data in items:
                bag.write_raw(topic, t, data)
        counts = dict(bag.counts)
    assert counts == {"/joints": n, "/wrench": len(items) - n}


def _files(bag: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(bag.iterdir())}


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_many_writes_the_bytes_of_one_at_a_time(tmp_path: Path, compression: str) -> None:
    _write(tmp_path / "one" / "bag", "mcap", compression, many=False, n=8000)
    _write(tmp_path / "many" / "bag", "mcap", compression, many=True, n=8000)
    one, many = _files(tmp_path / "one" / "bag"), _files(tmp_path / "many" / "bag")
    assert set(one) == {"bag.mcap", "metadata.yaml"}
    assert one == many
    if compression == "none":
        assert len(one["bag.mcap"]) > 2 * 2**20  # several chunks
    with BagReader(tmp_path / "many" / "bag") as reader:
        stamps = [t for _, t, _ in reader.raw_messages(reader.select())]
        assert reader.message_count == len(stamps)
    assert stamps == sorted(stamps) and stamps[0] == 999_000_000


def test_sqlite_and_other_rosbags_versions_go_message_by_message(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    _write(tmp_path / "sq_one", "sqlite3", "none", many=False, n=50)
    _write(tmp_path / "sq_many", "sqlite3", "none", many=True, n=50)
    with BagReader(tmp_path / "sq_one") as a, BagReader(tmp_path / "sq_many") as b:
        assert ([(c.topic, t, bytes(d)) for c, t, d in a.raw_messages(a.select())]
                == [(c.topic, t, bytes(d)) for c, t, d in b.raw_messages(b.select())])
    calls: list[str] = []
    original = BagWriter.write_raw

    def counted(self: BagWriter, topic: str, t_ns: int, data: bytes) -> None:
        calls.append(topic)
        original(self, topic, t_ns, data)

    monkeypatch.setattr(BagWriter, "write_raw", counted)
    _write(tmp_path / "sq", "sqlite3", "none", many=True, n=50)
    assert len(calls) == 50 + 17 + 1  # message by message
    calls.clear()
    _write(tmp_path / "fast", "mcap", "zstd", many=True, n=50)
    assert calls == []  # this rosbags: straight into the chunk
    monkeypatch.setattr(bag_writer, "_FAST_MCAP_ROSBAGS", frozenset())
    _write(tmp_path / "other", "mcap", "zstd", many=True, n=50)
    assert len(calls) == 50 + 17 + 1  # another rosbags: message by message


def test_many_refuses_an_unknown_topic_and_a_negative_stamp(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="/nope was not added"), \
            BagWriter(tmp_path / "a", "mcap") as bag:
        bag.add_topic("/joints", JOINT)
        bag.write_many([("/nope", 1, b"")])
    with pytest.raises(BagError, match="negative"), BagWriter(tmp_path / "b", "mcap") as bag:
        bag.add_topic("/joints", JOINT)
        bag.write_many([("/joints", -1, b"")])
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()
