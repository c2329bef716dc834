"""Bags recorded before ``object_id`` was appended to ``BehaviorEvent`` still read.

Three ways an old bag reaches us: with its own (old) definition embedded (it decodes by that),
with an empty definition, and with none at all (a rosbag2 sqlite3 bag of format version 5, as
Humble and earlier wrote them). In the last two the bytes lack the trailing field and our
definition does not fit them: the reader decodes them with the definition before the field
was appended (:func:`ikt_ros.io.schemas.legacy_typestore`).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from ikt_ros.io import convert, schemas
from ikt_ros.io.bags import BagReader
from ikt_ros.records import BehaviorEventRecord, EventPhase
from ikt_ros.segmentation import Segmenter

EVENT = "ikt_ros_msgs/msg/BehaviorEvent"
TOPIC = "/ikt/behavior_events"
OLD_DEFINITION = ("std_msgs/Header header\nstring robot\nstring behavior\nstring object_label\n"
                  "uint32 trial\nuint8 phase\n")
"""BehaviorEvent as it was before object_id (commit 2c0776e and earlier)."""


def _old_store() -> Typestore:
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg(OLD_DEFINITION, EVENT))
    return store


def _old_events() -> list[tuple[int, bytes]]:
    store = _old_store()
    cls, header, time = (store.types[n] for n in (EVENT, "std_msgs/msg/Header",
                                                  "builtin_interfaces/msg/Time"))
    out = []
    for i, phase in enumerate((0, 1)):
        msg = cls(header=header(stamp=time(sec=10 + i, nanosec=0), frame_id=""), robot="ur5",
                  behavior="shake", object_label="red-rice-50g", trial=3, phase=phase)
        out.append(((10 + i) * 10**9, bytes(store.serialize_cdr(msg, EVENT))))
    return out


def _humble_bag(path: Path, rows: list[tuple[int, bytes]]) -> Path:
    """A rosbag2 sqlite3 bag of format version 5: no message definitions anywhere."""
    path.mkdir()
    con = sqlite3.connect(path / "old_0.db3")
    con.executescript(
        "CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT NOT NULL, type TEXT NOT NULL, "
        "serialization_format TEXT NOT NULL, offered_qos_profiles TEXT NOT NULL);"
        "CREATE TABLE messages(id INTEGER PRIMARY KEY, topic_id INTEGER NOT NULL, "
        "timestamp INTEGER NOT NULL, data BLOB NOT NULL);")
    con.execute("INSERT INTO topics VALUES (1, ?, ?, 'cdr', '')", (TOPIC, EVENT))
    con.executemany("INSERT INTO messages VALUES (?, 1, ?, ?)",
                    [(i + 1, t, raw) for i, (t, raw) in enumerate(rows)])
    con.commit()
    con.close()
    start, stop = rows[0][0], rows[-1][0]
    (path / "metadata.yaml").write_text(f"""rosbag2_bagfile_information:
  version: 5
  storage_identifier: sqlite3
  duration:
    nanoseconds: {stop - start}
  starting_time:
    nanoseconds_since_epoch: {start}
  message_count: {len(rows)}
  topics_with_message_count:
    - topic_metadata:
        name: {TOPIC}
        type: {EVENT}
        serialization_format: cdr
        offered_qos_profiles: ""
      message_count: {len(rows)}
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - old_0.db3
  files:
    - path: old_0.db3
      starting_time:
        nanoseconds_since_epoch: {start}
      duration:
        nanoseconds: {stop - start}
      message_count: {len(rows)}
""", encoding="utf-8")
    return path


def _records(bag: Path) -> list[BehaviorEventRecord]:
    with BagReader(bag) as reader:
        return [convert.behavior_event_to_record(m.msg) for m in reader.messages([TOPIC])]


def _check_old(records: list[BehaviorEventRecord]) -> None:
    assert [(r.t_ns, r.phase, r.object_label, r.trial, r.object_id) for r in records] == [
        (10**10, EventPhase.START, "red-rice-50g", 3, ""),
        (11 * 10**9, EventPhase.END, "red-rice-50g", 3, "")]


def test_bag_without_definitions_whose_bytes_lack_object_id(tmp_path: Path) -> None:
    bag = _humble_bag(tmp_path / "humble", _old_events())
    with BagReader(bag) as reader:
        assert [c.msgdef.format.name for c in reader.select()] == ["NONE"]
    _check_old(_records(bag))
    # the events still cut a trial (an old bag segments as before)
    segmenter = Segmenter(robot="ur5", n_joints=6, reorder_window_s=0.0)
    trials = [t for r in _records(bag) for t in segmenter.push(r)] + segmenter.finish()
    assert [(t.behavior, t.trial, t.object_id) for t in trials] == [("shake", 3, "")]


def test_new_bytes_in_the_same_kind_of_bag_keep_object_id(tmp_path: Path) -> None:
    new = convert.behavior_event_msg(BehaviorEventRecord(
        t_ns=10**10, robot="ur5", behavior="shake", object_label="", trial=0,
        phase=EventPhase.START, object_id="obj-7"))
    raw = bytes(schemas.typestore().serialize_cdr(new, EVENT))
    bag = _humble_bag(tmp_path / "humble-new", [(10**10, raw)])
    assert [r.object_id for r in _records(bag)] == ["obj-7"]


@pytest.mark.parametrize("plugin", [StoragePlugin.MCAP, StoragePlugin.SQLITE3])
def test_empty_or_old_embedded_definition(tmp_path: Path, plugin: StoragePlugin) -> None:
    for name in ("empty", "old"):
        bag = tmp_path / f"{name}-{plugin.name}"
        with Writer(bag, version=8, storage_plugin=plugin) as writer:
            if name == "empty":
                conn = writer.add_connection(TOPIC, EVENT, msgdef="", rihs01="RIHS01_" + "0" * 64)
            else:  # the definition the recorder embedded then
                conn = writer.add_connection(TOPIC, EVENT, typestore=_old_store())
            for t, raw in _old_events():
                writer.write(conn, t, raw)
        _check_old(_records(bag))


def test_damaged_bytes_are_still_an_error(tmp_path: Path) -> None:
    (_, raw), _ = _old_events()
    bag = _humble_bag(tmp_path / "humble-bad", [(10**10, raw[:20])])
    with pytest.raises(Exception, match="cannot be decoded as ikt_ros_msgs/msg/BehaviorEvent"):
        _records(bag)
