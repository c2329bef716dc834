"""Damaged and unusual bags: each has a defined outcome (an error, or recovery that counts).

Every bag here is real: written by rosbags, the ``mcap`` library or the package's BagWriter,
then damaged byte by byte the way real files get damaged (cut short, a page or chunk
overwritten, an index zeroed).
"""

from __future__ import annotations

import json
import shutil
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from faults_support import (
    EVENTS,
    NS,
    T0,
    UR5,
    event,
    mcap_chunks,
    session,
    trials,
    write_mcap,
    write_ros1,
)
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer

from ikt_ros import cli
from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import BagError, DataLossError
from ikt_ros.extract import extract_bags
from ikt_ros.io import convert, schemas
from ikt_ros.io.bags import BagReader, read_messages, write_bag
from ikt_ros.io.inspect import inspect_bag
from ikt_ros.records import EventPhase, WrenchSample
from ikt_ros.runtime.offline import OfflineHost


def _ikt(*args: str) -> int:
    return cli.main([str(a) for a in args])


def _times(path: Path, **kwargs: Any) -> list[int]:
    with BagReader(path, **kwargs) as bag:
        return [m.t_ns for m in bag.messages()]


# -- truncated MCAP ----------------------------------------------------------------------------


def test_truncated_mcap_extracts_the_intact_part_and_exits_data_lost(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spans = trials(6)
    full = tmp_path / "full.mcap"
    write_mcap(full, session(spans), compression="none", chunk_size=16_000)
    data = full.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 55 // 100])  # the recorder was killed mid-session
    # Without --recover: a clear error naming the file, exit 6.
    with pytest.raises(DataLossError, match=r"cut.mcap: the MCAP file is truncated.*recover"):
        extract_bags([cut], UR5)
    assert _ikt("extract", cut, "--robot", "ur5", "-o", tmp_path / "no", "--no-progress") == 6
    assert "truncated" in capsys.readouterr().err
    # With --recover: the complete messages are read in order, the loss is counted.
    with BagReader(cut, recover=True) as bag:
        got = [m.t_ns for m in bag.messages()]
        assert bag.recovered and bag.losses and bag.lost_messages > 0
        assert "is cut off" in bag.losses[0] and "messages lost" in bag.losses[0]
    assert got == _times(full)[: len(got)] and 0 < len(got) < len(_times(full))
    out = tmp_path / "ds"
    code = _ikt("extract", cut, "--robot", "ur5", "-o", out, "--recover", "--no-progress",
                "--json")
    report = json.loads(capsys.readouterr().out)
    assert code == DataLossError.exit_code  # written, but the exit status says data was lost
    assert report["data_loss"] and report["lost_messages"] > 0 and report["problems"]
    assert 0 < report["extracted"] < 6  # the trials before the cut
    assert FeatureDataset.load(out).summary()["per_robot"]["ur5"]["objects"] >= 1


def test_truncated_rosbag2_directory_recovers_each_file(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "bag", session(trials(2)))
    (inner,) = bag.glob("*.mcap")
    data = inner.read_bytes()
    inner.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataLossError, match="truncated"):
        BagReader(bag).open()
    with BagReader(bag, recover=True) as reader:
        assert reader.losses and reader.message_count > 0
    (bag / "metadata.yaml").unlink()  # a killed recorder leaves no metadata either
    with pytest.raises(DataLossError, match="truncated"):
        BagReader(bag).open()
    with BagReader(bag, recover=True) as reader:
        assert reader.format == "rosbag2-mcap"
        assert reader.message_count > 0 and reader.losses
        assert reader.topics["/wrench"].count > 0


# -- corrupt compressed chunk ------------------------------------------------------------------


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
def test_corrupt_compressed_chunk_costs_only_its_messages(tmp_path: Path,
                                                          compression: str) -> None:
    msgs = session(trials(2))
    path = write_mcap(tmp_path / "run.mcap", msgs, compression=compression, chunk_size=6000)
    chunks = mcap_chunks(path)
    assert len(chunks) >= 4
    offset, _, data_offset, counts = chunks[2]
    data = bytearray(path.read_bytes())
    data[data_offset: data_offset + 16] = b"\xa5" * 16  # the frame header: cannot decompress
    path.write_bytes(bytes(data))
    with pytest.raises(DataLossError, match=r"run.mcap: read \d+ of \d+ messages, then"):
        list(read_messages(path))
    with BagReader(path, recover=True) as bag:
        got = list(bag.messages())
        (loss,) = bag.losses
        assert bag.lost_messages == sum(counts.values())
    assert loss.startswith(f"chunk at offset {offset} failed to decompress")
    assert f": {sum(counts.values())} messages lost (" in loss
    assert len(got) == len(msgs) - sum(counts.values())  # every other chunk is read
    assert [m.t_ns for m in got] == sorted(m.t_ns for m in got)
    report = inspect_bag(path, recover=True)
    assert report.data_lost and any("failed to decompress" in p for p in report.problems)
    assert _ikt("inspect", path, "--recover") == DataLossError.exit_code


def test_corrupt_chunk_payload_fails_its_crc(tmp_path: Path) -> None:
    msgs = session(trials(2))
    path = write_mcap(tmp_path / "run.mcap", msgs, compression="none", chunk_size=6000)
    offset, length, data_offset, counts = mcap_chunks(path)[1]
    data = bytearray(path.read_bytes())
    middle = data_offset + (offset + 9 + length - data_offset) // 2
    data[middle: middle + 8] = b"\x00" * 8
    path.write_bytes(bytes(data))
    with BagReader(path, recover=True) as bag:
        (loss,) = bag.losses
        assert len(list(bag.messages())) == len(msgs) - sum(counts.values())
    assert "CRC" in loss and f"{sum(counts.values())} messages lost" in loss


# -- sqlite3 ----------------------------------------------------------------------------------


def _db3(tmp_path: Path, n: int = 3000) -> tuple[Path, list[int]]:
    msgs = [("/wrench", "geometry_msgs/msg/WrenchStamped", T0 + i * 10**6,
             convert.wrench_msg(WrenchSample(T0 + i * 10**6, np.full(3, float(i)), np.zeros(3)),
                                frame_id=f"row-{i + 1:06d}"))
            for i in range(n)]
    bag = write_bag(tmp_path / "bag", msgs, storage="sqlite3")
    (db,) = bag.glob("*.db3")
    return db, [m[2] for m in msgs]


def test_truncated_db3_reads_the_rows_before_the_cut(tmp_path: Path) -> None:
    db, times = _db3(tmp_path)
    data = db.read_bytes()
    cut = tmp_path / "cut.db3"
    cut.write_bytes(data[: len(data) * 6 // 10])
    with pytest.raises(DataLossError, match=r"cut.db3: the sqlite3 file is damaged.*recover"):
        BagReader(cut).open()
    folder = db.parent  # the same damage inside a rosbag2 directory
    shutil.copy(cut, db)
    with pytest.raises(DataLossError, match=r"the sqlite3 file is damaged"):
        BagReader(folder).open()
    with BagReader(cut, recover=True) as bag:
        got = [m.t_ns for m in bag.messages()]
        (loss,) = bag.losses
        assert bag.warnings and "cut short" in bag.warnings[0]
        lost = bag.lost_messages
    assert got == times[: len(got)] and len(times) // 3 < len(got) < len(times)
    assert "is cut off" in loss and "about" in loss
    with BagReader(folder, recover=True) as reader:
        assert reader.format == "rosbag2-sqlite3" and reader.message_count == len(got)
    assert 0.5 < lost / (len(times) - len(got)) < 2  # the estimate is of the right size


def test_corrupt_db3_page_costs_exactly_its_rows(tmp_path: Path) -> None:
    db, times = _db3(tmp_path)
    data = bytearray(db.read_bytes())
    page = int.from_bytes(data[16:18], "big")
    marker = data.find(b"row-001500")
    start = marker - marker % page
    inside = {int(data[i + 4: i + 10]) for i in range(start, start + page)
              if data[i: i + 4] == b"row-"}  # the rows whose payload sits in that page
    data[start: start + page] = b"\xff" * page
    db.write_bytes(bytes(data))
    with BagReader(db, recover=True) as bag:
        got = list(bag.messages())
        (loss,) = bag.losses
    assert f"{len(inside)} messages lost" in loss and "damaged pages" in loss
    frames = {int(m.msg.header.frame_id[4:]) for m in got}
    assert frames == set(range(1, len(times) + 1)) - inside


def test_db3_that_is_not_a_bag(tmp_path: Path) -> None:
    db = tmp_path / "other.db3"
    with sqlite3.connect(db) as conn:
        conn.execute("CREATE TABLE unrelated(x)")
    with pytest.raises(BagError, match=r"other.db3: cannot read db3 bag"):
        BagReader(db).open()
    with pytest.raises(BagError, match=r"other.db3: the topics table is unreadable"):
        BagReader(db, recover=True).open()


# -- ROS 1: damaged index, legacy headers, empty definitions ---------------------------------


def _ros1(tmp_path: Path, name: str = "run.bag", **kwargs: Any) -> tuple[Path, list[int]]:
    msgs = [m for m in session(trials(2)) if m[0] in ("/wrench", "/joint_states")]
    path = write_ros1(tmp_path / name, msgs, chunk_threshold=12_000, **kwargs)
    return path, [m[2] for m in msgs]


def _index_pos(data: bytes) -> int:
    at = data.index(b"index_pos=") + len(b"index_pos=")
    return int.from_bytes(data[at: at + 8], "little")


def test_ros1_bag_without_index_is_scanned(tmp_path: Path) -> None:
    path, times = _ros1(tmp_path)
    data = bytearray(path.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at: at + 8] = bytes(8)  # index_pos 0: what a killed `rosbag record` leaves
    path.write_bytes(bytes(data))
    with pytest.raises(DataLossError, match=r"index is missing or damaged.*rosbag reindex"):
        BagReader(path).open()
    with BagReader(path, recover=True) as bag:
        assert [m.t_ns for m in bag.messages()] == sorted(times)
        assert not bag.losses  # every chunk was intact: nothing lost
        assert any("no index" in w for w in bag.warnings)
        assert bag.topics["/wrench"].count == len(times) // 2


def test_ros1_bag_with_garbage_index_is_scanned(tmp_path: Path) -> None:
    path, times = _ros1(tmp_path)
    data = bytearray(path.read_bytes())
    index = _index_pos(bytes(data))
    data[index + 4: index + 40] = b"\x13" * 36
    path.write_bytes(bytes(data))
    with pytest.raises(DataLossError, match=r"run.bag: the ROS 1 bag's index is missing or "
                                            r"damaged .*Bag index looks damaged"):
        BagReader(path).open()
    with BagReader(path, recover=True) as bag:
        assert len(list(bag.messages())) == len(times) and not bag.losses
        assert any("index" in w and "damaged" in w for w in bag.warnings)


def test_truncated_ros1_bag_keeps_complete_chunks(tmp_path: Path) -> None:
    path, times = _ros1(tmp_path)
    data = path.read_bytes()
    cut = tmp_path / "cut.bag"
    cut.write_bytes(data[: _index_pos(data) * 6 // 10])
    with pytest.raises(DataLossError, match=r"cut.bag: the ROS 1 bag's index is missing"):
        BagReader(cut).open()
    with BagReader(cut, recover=True) as bag:
        got = [m.t_ns for m in bag.messages()]
        (loss,) = bag.losses
    assert got == sorted(times)[: len(got)] and 0 < len(got) < len(times)
    assert "cut off" in loss and "messages lost" in loss


def test_corrupt_bz2_chunk_in_ros1_bag_is_counted(tmp_path: Path) -> None:
    path, times = _ros1(tmp_path, compression="bz2")
    data = bytearray(path.read_bytes())
    second = data.index(b"BZh", data.index(b"BZh") + 1)  # the second chunk's bz2 stream
    data[second: second + 12] = b"\x00" * 12
    path.write_bytes(bytes(data))
    with BagReader(path, recover=True) as bag:
        got = list(bag.messages())
        (loss,) = bag.losses
        lost = bag.lost_messages
    assert "failed to decompress" in loss and lost > 0
    assert len(got) == len(times) - lost  # counted from the chunk's index records: exact


def test_legacy_roslib_header_reads_as_std_msgs_header(tmp_path: Path) -> None:
    store = schemas.ros1_typestore()
    text = store.generate_msgdef("geometry_msgs/msg/WrenchStamped")[0]
    legacy = text.replace("std_msgs/Header", "roslib/Header")
    assert "MSG: roslib/Header" in legacy
    spans = trials(2)
    msgs = [m for m in session(spans) if m[0] == "/wrench"]
    path = write_ros1(tmp_path / "old.bag", msgs,
                      msgdefs={"geometry_msgs/msg/WrenchStamped": legacy})
    with BagReader(path) as bag:
        got = list(bag.messages())
        assert not bag.warnings  # same layout, same MD5: nothing to warn about
    assert got[0].msg.header.__msgtype__ == "std_msgs/msg/Header"
    assert convert.wrench_to_sample(got[5].msg).t_ns == msgs[5][2]
    table = [event(t, o, i, p) for s, e, o, i in spans
             for t, p in ((s, EventPhase.START), (e, EventPhase.END))]
    dataset, summary = extract_bags([path], UR5, trial_table=table)
    assert summary.extracted == 2
    assert [c.key for c in dataset.contexts("ur5")] == ["shake-force"]


def test_empty_definition_falls_back_to_the_builtin_type(tmp_path: Path) -> None:
    msgs = [m for m in session(trials(1)) if m[0] == "/wrench"]
    ros1 = write_ros1(tmp_path / "empty.bag", msgs,
                      msgdefs={"geometry_msgs/msg/WrenchStamped": ""})
    mcap = write_mcap(tmp_path / "empty.mcap", msgs,
                      schema_text={"geometry_msgs/msg/WrenchStamped": ""})
    for path in (ros1, mcap):
        with BagReader(path) as bag:
            assert bag.topics["/wrench"].known
            got = list(bag.messages())
            assert any("empty definition; using the built-in one" in w for w in bag.warnings)
        assert len(got) == len(msgs)
        np.testing.assert_array_equal(convert.wrench_to_sample(got[3].msg).force,
                                      convert.wrench_to_sample(msgs[3][3]).force)


# -- rosbag2 layouts and topics -----------------------------------------------------------------


def test_split_rosbag2_without_metadata_reads_all_files_in_order(tmp_path: Path) -> None:
    msgs = session(trials(3))
    whole = write_bag(tmp_path / "whole", msgs)
    parts = [msgs[:200], msgs[200:400], msgs[400:]]
    split = tmp_path / "split"
    split.mkdir()
    for index, part in zip((0, 2, 10), parts, strict=True):  # run_10 after run_2, not before
        inner = next(write_bag(tmp_path / f"p{index}", part).glob("*.mcap"))
        shutil.copy(inner, split / f"run_{index}.mcap")
    with BagReader(split) as bag:
        assert bag.format == "rosbag2-mcap"
        assert [m.t_ns for m in bag.messages()] == [m[2] for m in msgs]
        (warning,) = bag.warnings
    assert "run_0.mcap, run_2.mcap, run_10.mcap" in warning and "ros2 bag reindex" in warning
    from_split, _ = extract_bags([split], UR5)
    from_whole, _ = extract_bags([whole], UR5)
    for context in from_whole.contexts("ur5"):  # a trial straddling two files is whole
        np.testing.assert_array_equal(from_split.block("ur5", context).X,
                                      from_whole.block("ur5", context).X)


def _two_types_bag(path: Path) -> tuple[Path, int, int]:
    """/joint_states recorded as JointState and, by a second publisher, as WrenchStamped.

    Returns the bag, the JointState count and the WrenchStamped count on /joint_states.
    """
    msgs = session(trials(2))
    states = sum(m[0] == "/joint_states" for m in msgs)
    store = schemas.typestore()
    writer = Rosbag2Writer(path, version=Rosbag2Writer.VERSION_LATEST,
                           storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conns: dict[tuple[str, str], Any] = {}
    strays = 0
    for topic, msgtype, t_ns, msg in msgs:
        key = (topic, msgtype)
        if key not in conns:
            conns[key] = writer.add_connection(topic, msgtype, typestore=store)
        writer.write(conns[key], t_ns, store.serialize_cdr(msg, msgtype))
        if topic == "/wrench" and t_ns % (10 * NS // 50) == 0:
            other = ("/joint_states", msgtype)
            if other not in conns:
                conns[other] = writer.add_connection(*other, typestore=store)
            writer.write(conns[other], t_ns + 1, store.serialize_cdr(msg, msgtype))
            strays += 1
    writer.close()
    return path, states, strays


def test_topic_with_two_types_reads_the_expected_one_and_counts_the_other(
        tmp_path: Path) -> None:
    path, states, strays = _two_types_bag(tmp_path / "bag")
    with BagReader(path) as bag:
        info = bag.topics["/joint_states"]
    assert dict(info.types) == {"sensor_msgs/msg/JointState": states,
                                "geometry_msgs/msg/WrenchStamped": strays}
    report = inspect_bag(path)
    assert any(f"/joint_states: recorded with 2 types: sensor_msgs/msg/JointState ({states}), "
               f"geometry_msgs/msg/WrenchStamped ({strays})" in p for p in report.problems)
    dataset, summary = extract_bags([path], UR5)
    assert summary.extracted == 2 and "shake-effort" in {c.key for c in dataset.contexts("ur5")}
    key = "/joint_states (geometry_msgs/msg/WrenchStamped)"
    assert summary.failed_messages.counts[key] == strays
    assert "recorded with 2 types" in summary.failed_messages.first[key]
    assert summary.problems  # skipped messages are never silent


def test_topic_with_two_types_replays_one_type(tmp_path: Path) -> None:
    from ikt_ros.nodes.bag_replay import BagReplay

    path, states, strays = _two_types_bag(tmp_path / "bag")
    host = OfflineHost(parameters={"bag_replay": {"bag_path": str(path), "rate": 0.0}})
    player = host.add_node(BagReplay)
    host.run()
    assert player.played["/joint_states"] == states
    key = "skipped /joint_states (second type geometry_msgs/msg/WrenchStamped)"
    assert player.health.counters[key] == strays
    assert player.health.total_rejected() == 0


def test_unknown_custom_types_are_skipped_unless_required(tmp_path: Path) -> None:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    own = get_typestore(Stores.ROS2_JAZZY)
    own.register({**schemas.extra_types(),
                  **get_types_from_msg("float64 level", "acme_msgs/msg/Gauge")})
    spans = trials(2)
    msgs = session(spans)
    gauge = own.types["acme_msgs/msg/Gauge"]
    extra = [("/gauge", "acme_msgs/msg/Gauge", T0 + k * NS // 10, gauge(level=float(k)))
             for k in range(20)]
    bag = write_bag(tmp_path / "bag", sorted(msgs + extra, key=lambda m: m[2]),
                    storage="sqlite3", typestore=own)
    (db,) = bag.glob("*.db3")
    with sqlite3.connect(db) as conn:  # recorded without definitions: the type is unknown
        conn.execute("DELETE FROM message_definitions")
    with BagReader(bag) as reader:
        assert not reader.topics["/gauge"].known and reader.topics["/wrench"].known
    dataset, summary = extract_bags([bag], UR5)  # the profile does not need /gauge
    assert {c.key for c in dataset.contexts("ur5")} == {"shake-effort", "shake-force"}
    assert summary.extracted == 2 and not summary.problems
    report = inspect_bag(bag, profile=UR5)
    assert any("/gauge: unknown message type acme_msgs/msg/Gauge" in w for w in report.warnings)
    assert not any("/gauge" in p for p in report.problems)
    with pytest.raises(BagError, match=r"/gauge \(wrench\) has type acme_msgs/msg/Gauge"):
        extract_bags([bag], UR5, topics={"wrench": "/gauge"})


def test_missing_required_topic_is_named(tmp_path: Path) -> None:
    bag = write_bag(tmp_path / "bag", [m for m in session(trials(1)) if m[0] != EVENTS])
    with pytest.raises(BagError, match=r"no behavior events: topic '/ikt/behavior_events' is "
                                       r"absent.*bag's topics: /joint_states"):
        extract_bags([bag], UR5)
    assert _ikt("extract", bag, "--robot", "ur5", "-o", tmp_path / "ds",
                "--no-progress") == BagError.exit_code


def test_damaged_bag_replays_its_intact_part_with_recover(
        tmp_path: Path, tmp_path_factory: pytest.TempPathFactory,
        capsys: pytest.CaptureFixture[str]) -> None:
    import test_nodes_support as support

    from ikt_ros.nodes.bag_replay import BagReplay

    (inner,) = support.sim_bag(tmp_path_factory.getbasetemp()).glob("*.mcap")
    data = inner.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 6 // 10])
    refused = OfflineHost(parameters={"bag_replay": {"bag_path": str(cut)}}).add_node(BagReplay)
    assert refused.done and "truncated" in refused.error
    host = OfflineHost(parameters={"bag_replay": {"bag_path": str(cut), "rate": 0.0,
                                                  "recover": True}})
    player = host.add_node(BagReplay)
    host.run()
    assert player.finished and sum(player.played.values()) > 0
    assert player.health.counters["lost messages (damaged bag)"] > 0
    bundle = support.synthetic_bundle(tmp_path_factory.getbasetemp())
    assert _ikt("replay", "--bag", cut, "--bundle", bundle, "--recover") == 6
    assert "the bag is damaged" in capsys.readouterr().out
    assert _ikt("replay", "--bag", cut, "--bundle", bundle) == 6  # refused: data would be lost
    assert "truncated" in capsys.readouterr().err
