"""ikt extract's batch path gives the dataset and summary of the per-message path."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from test_extract import JOINTS, NS, T0, UR5, _session, _trials, _write

from ikt_ros import cli
from ikt_ros.extract import extract_bags
from ikt_ros.io import convert
from ikt_ros.records import JointSample, WrenchSample


def both(paths: list[Path], **kwargs: Any) -> tuple[Any, Any]:
    """Extract with and without the batch path; assert the results are identical."""
    results = []
    for batch in (False, True):
        dataset, summary = extract_bags(paths, UR5, batch=batch, **kwargs)
        doc = summary.to_dict()
        doc.pop("elapsed_s")
        for bag in doc["bags"]:
            bag.pop("seconds")
        results.append((dataset, doc))
    (old, old_doc), (new, new_doc) = results
    assert new_doc == old_doc
    assert old.contexts("ur5") == new.contexts("ur5")
    for context in old.contexts("ur5"):
        a, b = old.block("ur5", context), new.block("ur5", context)
        np.testing.assert_array_equal(a.X, b.X)
        assert list(a.objects) == list(b.objects)
    return old, old_doc


def js(t_ns: int, names: list[str], effort: list[float], position: list[float] | None = None
       ) -> Any:
    msg = convert.joint_state_msg(JointSample(t_ns=t_ns, position=np.zeros(len(names)),
                                              velocity=np.zeros(len(names)),
                                              effort=np.zeros(len(names))), names)
    msg.effort = np.asarray(effort, dtype=np.float64)
    msg.position = np.asarray(position if position is not None else [], dtype=np.float64)
    msg.velocity = np.zeros(0)
    return msg


def test_odd_messages_same_as_per_message(tmp_path: Path) -> None:
    msgs = _session(_trials(3))
    t = T0 + NS
    odd = [
        js(t + 1, list(JOINTS), [1.0] * (len(JOINTS) + 2)),            # longer than names
        js(t + 2, [*JOINTS, JOINTS[0]], [1.0] * (len(JOINTS) + 1)),  # repeated name
        js(t + 3, ["gripper"], [0.5]),                                  # foreign joints
        js(t + 4, list(JOINTS[:3]), [np.nan, np.inf, 2.0]),            # missing, non-finite
        js(t + 5, list(reversed(JOINTS)), [3.0, 2.0]),                  # reordered, short
        js(t + 6, list(JOINTS), []),                                    # empty effort
    ]
    msgs += [("/joint_states", "sensor_msgs/msg/JointState", m.header.stamp.sec * NS
              + m.header.stamp.nanosec, m) for m in odd]
    bad_stamp = js(t + 7, list(JOINTS), [1.0] * len(JOINTS))
    bad_stamp.header.stamp.nanosec = 2_000_000_000                    # out of range
    msgs.append(("/joint_states", "sensor_msgs/msg/JointState", t + 7, bad_stamp))
    msgs.append(("/wrench", "geometry_msgs/msg/WrenchStamped", t + 8, b"\x00\x01\x00"))
    wrench = convert.wrench_msg(WrenchSample(t_ns=t + 9, force=np.zeros(3), torque=np.zeros(3)))
    wrench.wrench.force.x = float("inf")
    msgs.append(("/wrench", "geometry_msgs/msg/WrenchStamped", t + 9, wrench))
    for storage in ("mcap", "sqlite3"):
        _, doc = both([_write(tmp_path / storage, msgs, storage)])
        assert doc["extracted"] == 3
        failed = {k: v["count"] for k, v in doc["failed_messages"].items()}
        assert failed == {"/joint_states": 3, "/wrench": 1}
        assert any("NaN/Inf" in note for note in doc["notes"])


@pytest.mark.parametrize("window", [0.05, 1.0])
def test_simulated_session_same_as_per_message(tmp_path: Path, window: float) -> None:
    bag = tmp_path / "sim"
    assert cli.main(["simulate", "--robot", "ur5", "--objects", "3", "--trials", "1",
                     "--behaviors", "shake", "drop", "-o", str(bag), "--no-progress"]) == 0
    _, doc = both([bag], reorder_window_s=window)
    assert doc["extracted"] == 6


def _audio_msg(t_ns: int, pcm: bytes) -> Any:
    return ("/audio/audio_stamped", "audio_common_msgs/msg/AudioDataStamped", t_ns,
            convert.audio_msg(pcm, t_ns))


def test_odd_audio_same_as_per_message(tmp_path: Path) -> None:
    """Audio the batch path cannot decode in one pass (carried bytes, a held stretch before a
    late AudioInfo, a format change, a repeated chunk) gives the per-message dataset, in MCAP
    files of small chunks (windows cut at chunk boundaries) and in sqlite3."""
    from faults_support import write_mcap

    from ikt_ros.records import AudioFormat

    t = T0 + NS
    odd = [_audio_msg(t + 11, b"\x01\x02\x03"),               # a partial frame: bytes carried
           _audio_msg(t + 12, b"\x04" * 1281),               # ... then completed
           _audio_msg(t + NS // 4, b"\x05\x06" * 640),        # the same stamp twice
           _audio_msg(t + NS // 4, b"\x05\x06" * 640)]
    stereo = ("/audio/audio_info", "audio_common_msgs/msg/AudioInfo", T0 + 3 * NS,
              convert.audio_info_msg(AudioFormat(channels=2, rate_hz=8000,
                                                 sample_format="S16LE", coding_format="wave")))
    for name, msgs in (("late", _session(_trials(3), info_delay_ns=NS // 2) + odd),
                       ("change", _session(_trials(3)) + odd + [stereo]),
                       ("none", _session(_trials(3), with_info=False) + odd)):
        ordered = sorted(msgs, key=lambda m: m[2])
        _, doc = both([write_mcap(tmp_path / f"{name}.mcap", ordered, chunk_size=4000)])
        assert doc["extracted"] == 3
        _, doc_db3 = both([_write(tmp_path / f"{name}-db3", msgs, "sqlite3")])
        for key in ("samples", "rows_per_context", "segmentation"):
            assert doc_db3[key] == doc[key]


def test_mcap_bags_are_read_by_chunks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The batch path reads MCAP through io/mcap_chunks, anything else through rosbags."""
    from ikt_ros import extract_batch
    from ikt_ros.io.mcap_chunks import read_chunks

    seen: list[bool] = []

    def spy(bag: Any, conns: Any) -> Any:
        chunks = read_chunks(bag, conns)
        seen.append(chunks is not None)
        return chunks

    monkeypatch.setattr(extract_batch, "read_chunks", spy)
    msgs = _session(_trials(2))
    for storage in ("mcap", "sqlite3"):
        _, summary = extract_bags([_write(tmp_path / storage, msgs, storage)], UR5)
        assert summary.extracted == 2
    assert seen == [True, False]


def test_audio_topic_with_two_types_same_as_per_message(tmp_path: Path) -> None:
    """Stamped and unstamped audio on one topic (two connections, one decoder): message by
    message on both paths, the same dataset."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from ikt_ros.io import schemas

    msgs = _session(_trials(2))
    stamped = [m for m in msgs if m[0] == "/audio/audio_stamped"]
    for k, (topic, _, t, msg) in enumerate(stamped):
        if k % 3 == 1:  # every third chunk recorded as unstamped AudioData (odd size: carried)
            data = bytes(msg.audio.data)[: 1279 if k % 2 else None]
            msgs.remove((topic, _, t, msg))
            cls = schemas.msg_class("audio_common_msgs/msg/AudioData")
            msgs.append((topic, "audio_common_msgs/msg/AudioData", t,
                         cls(data=np.frombuffer(data, dtype=np.uint8))))
    store = schemas.typestore()
    path = tmp_path / "two-types"
    writer = Writer(path, version=Writer.VERSION_LATEST, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conns: dict[tuple[str, str], Any] = {}
    for topic, msgtype, t, msg in sorted(msgs, key=lambda m: m[2]):
        if (topic, msgtype) not in conns:
            conns[topic, msgtype] = writer.add_connection(topic, msgtype, typestore=store)
        writer.write(conns[topic, msgtype], t, store.serialize_cdr(msg, msgtype))
    writer.close()
    _, doc = both([path])
    assert doc["extracted"] == 2
