"""Reading and writing bags: rosbag2 (MCAP, sqlite3), bare files, ROS 1, damaged files."""

from __future__ import annotations

import dataclasses
import os
import shutil
import sqlite3
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.interfaces import QosDurability, QosReliability
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from ikt_ros.errors import BagError, DataLossError, MessageError
from ikt_ros.io import bags, convert, schemas
from ikt_ros.io.bags import BagReader, BagWriter, read_messages, write_bag
from ikt_ros.records import (
    AudioFormat,
    BehaviorEventRecord,
    EventPhase,
    JointSample,
    WrenchSample,
)

T0 = 1_700_000_000_000_000_000
STORAGES = ["mcap", "sqlite3"]


def shared_dir() -> Path:
    env = os.environ.get("IKT_SHARED")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "shared"


SHARED_BAGS = shared_dir() / "bags"
needs_shared = pytest.mark.skipif(
    not (SHARED_BAGS / "SOURCES.md").is_file(), reason="../shared/bags is absent"
)


def cls(name: str) -> Any:
    return schemas.msg_class(name)


def trial_features(seed: int) -> Any:
    rng = np.random.default_rng(seed)
    modality = cls("ikt_ros_msgs/msg/ModalityFeatures")
    return cls("ikt_ros_msgs/msg/TrialFeatures")(
        header=convert.header_msg(T0 + 5, "base"),
        robot="ur5",
        behavior="shake",
        object_label="red-rice-50g",
        trial=3,
        start=convert.time_msg(T0),
        end=convert.time_msg(T0 + 5),
        feature_config_hash="ab" * 32,
        modalities=[
            modality(
                name=name,
                shape=np.array([10, k], dtype=np.uint32),
                data=rng.standard_normal(10 * k).astype(np.float32),
                method="temporal-bin-mean",
            )
            for name, k in (("effort", 6), ("force", 3))
        ],
        object_id="obj-3",
    )


def prediction() -> Any:
    estimate = cls("ikt_ros_msgs/msg/PropertyEstimate")
    return cls("ikt_ros_msgs/msg/PropertyPrediction")(
        header=convert.header_msg(T0 + 5),
        robot="ur5",
        behavior="shake",
        contexts=["shake-audio", "shake-effort"],
        trial=3,
        object_label="red-rice-50g",
        properties=[
            estimate(
                property="weight",
                label="50g",
                probability=0.75,
                classes=["22g", "50g", "100g", "150g"],
                probabilities=np.array([0.1, 0.75, 0.1, 0.05], dtype=np.float32),
                low_confidence=False,
            )
        ],
        low_confidence=False,
    )


def object_belief() -> Any:
    estimate = cls("ikt_ros_msgs/msg/PropertyEstimate")
    return cls("ikt_ros_msgs/msg/ObjectBelief")(
        header=convert.header_msg(T0 + 5), robot="ur5", object_key="obj-3", object_label="",
        behaviors=["shake", "pick", "shake"],
        properties=[estimate(property="content", label="rice", probability=0.5,
                             classes=["rice", "pasta"],
                             probabilities=np.array([0.5, 0.5], dtype=np.float32),
                             low_confidence=False)],
        next_behavior="push", expected_gain=0.25, gain_unit="bits", done=False,
    )


def every_message() -> list[tuple[str, str, int, Any]]:
    """One message of every type we use, at distinct log times."""
    joints = ("shoulder_pan_joint", "elbow_joint")
    sample = JointSample(T0, np.array([0.1, -0.2]), np.array([0.0, 0.5]), np.array([1.5, -3.0]))
    wrench = WrenchSample(T0 + 1, np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.2, 0.3]))
    event = BehaviorEventRecord(T0 + 2, "ur5", "shake", "red-rice-50g", 3, EventPhase.END)
    fmt = AudioFormat(channels=2, rate_hz=16000, sample_format="S16LE", coding_format="wave")
    request = cls("ikt_ros_msgs/srv/PredictProperties_Request")(
        mode=0, features=trial_features(1), behavior="shake", trial=3, object_label="",
        object_key="obj-3",
    )
    response = cls("ikt_ros_msgs/srv/PredictProperties_Response")(
        success=True, message="ok", prediction=prediction(), belief=object_belief()
    )
    return [
        ("/joint_states", "sensor_msgs/msg/JointState", T0,
         convert.joint_state_msg(sample, joints)),
        ("/wrench", "geometry_msgs/msg/WrenchStamped", T0 + 1, convert.wrench_msg(wrench)),
        ("/events", "ikt_ros_msgs/msg/BehaviorEvent", T0 + 2, convert.behavior_event_msg(event)),
        ("/audio/audio_info", "audio_common_msgs/msg/AudioInfo", T0 + 3,
         convert.audio_info_msg(fmt)),
        ("/audio/audio_stamped", "audio_common_msgs/msg/AudioDataStamped", T0 + 4,
         convert.audio_msg(bytes(range(256)) * 4, T0 + 4)),
        ("/features", "ikt_ros_msgs/msg/TrialFeatures", T0 + 5, trial_features(0)),
        ("/prediction", "ikt_ros_msgs/msg/PropertyPrediction", T0 + 6, prediction()),
        ("/request", "ikt_ros_msgs/srv/PredictProperties_Request", T0 + 7, request),
        ("/response", "ikt_ros_msgs/srv/PredictProperties_Response", T0 + 8, response),
        ("/beliefs", "ikt_ros_msgs/msg/ObjectBelief", T0 + 9, object_belief()),
    ]


def assert_same(a: Any, b: Any, where: str = "msg") -> None:
    """Field-by-field equality of two messages (arrays compared by value)."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert a.__msgtype__ == b.__msgtype__, where
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=where)
    elif isinstance(a, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


@pytest.mark.parametrize("storage", STORAGES)
def test_every_type_round_trips(tmp_path: Path, storage: str) -> None:
    written = every_message()
    path = write_bag(tmp_path / "bag", written, storage=storage)  # type: ignore[arg-type]
    with BagReader(path) as bag:
        assert bag.format == f"rosbag2-{storage}"
        assert bag.message_count == len(written)
        assert bag.start_ns == T0
        assert bag.end_ns == T0 + 9
        assert {t: i.msgtype for t, i in bag.topics.items()} == {w[0]: w[1] for w in written}
        got = list(bag.messages())
    assert [(m.topic, m.msgtype, m.t_ns) for m in got] == [w[:3] for w in written]
    for (_, msgtype, _, sent), read in zip(written, got, strict=True):
        assert_same(sent, read.msg, msgtype)


@pytest.mark.parametrize("storage", STORAGES)
def test_bare_storage_files_read(tmp_path: Path, storage: str) -> None:
    written = every_message()
    path = write_bag(tmp_path / "bag", written, storage=storage)  # type: ignore[arg-type]
    suffix = ".mcap" if storage == "mcap" else ".db3"
    (inner,) = path.glob(f"*{suffix}")
    bare = shutil.copy(inner, tmp_path / f"bare{suffix}")
    renamed = shutil.copy(inner, tmp_path / "renamed.bin")
    for candidate, fmt in ((bare, suffix[1:]), (renamed, suffix[1:])):
        with BagReader(candidate) as bag:
            assert bag.format == fmt
            got = list(bag.messages())
        assert [m.t_ns for m in got] == [w[2] for w in written]
        assert_same(written[5][3], got[5].msg)
    (path / "metadata.yaml").unlink()  # A directory without metadata reads its storage file.
    assert len(list(read_messages(path))) == len(written)


@pytest.mark.parametrize("storage", STORAGES)
def test_messages_come_in_log_time_order(tmp_path: Path, storage: str) -> None:
    rng = np.random.default_rng(7)
    times = [int(t) for t in T0 + rng.permutation(200) * 1000]
    msgs = [("/wrench", "geometry_msgs/msg/WrenchStamped", t,
             convert.wrench_msg(WrenchSample(t, np.zeros(3), np.zeros(3)))) for t in times]
    path = write_bag(tmp_path / "bag", msgs, storage=storage)  # type: ignore[arg-type]
    got = [m.t_ns for m in read_messages(path)]
    assert got == sorted(times)


def test_topic_filters_and_time_window(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "bag", every_message())
    assert [m.topic for m in read_messages(path, ["/wrench", "events"])] == ["/wrench", "/events"]
    assert list(read_messages(path, ["/nothing"])) == []
    window = [m.t_ns for m in read_messages(path, start_ns=T0 + 2, stop_ns=T0 + 4)]
    assert window == [T0 + 2, T0 + 3]


def test_qos_presets_are_recorded(tmp_path: Path) -> None:
    with BagWriter(tmp_path / "bag") as writer:
        writer.add_topic("/audio/audio_info", "audio_common_msgs/msg/AudioInfo", qos="latched")
        writer.add_topic("/wrench", "geometry_msgs/msg/WrenchStamped", qos="sensor_data")
        assert writer.topics == {"/audio/audio_info": "audio_common_msgs/msg/AudioInfo",
                                 "/wrench": "geometry_msgs/msg/WrenchStamped"}
    with BagReader(tmp_path / "bag") as bag:
        qos = {c.topic: c.ext.offered_qos_profiles[0] for c in bag.select()}  # type: ignore[union-attr]
        assert bag.topics["/wrench"].count == 0
    assert qos["/audio/audio_info"].durability == QosDurability.TRANSIENT_LOCAL
    assert qos["/wrench"].reliability == QosReliability.BEST_EFFORT


def test_writer_refuses_misuse(tmp_path: Path) -> None:
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="exists already"):
        BagWriter(tmp_path / "exists").open()
    with pytest.raises(BagError, match="'zip'"):
        BagWriter(tmp_path / "x", "zip")  # type: ignore[arg-type]
    wrench = convert.wrench_msg(WrenchSample(T0, np.zeros(3), np.zeros(3)))
    with BagWriter(tmp_path / "ok") as writer:
        with pytest.raises(BagError, match="unknown message type"):
            writer.add_topic("/x", "no_msgs/msg/Nothing")
        with pytest.raises(BagError, match="add_topic first"):
            writer.write("/wrench", T0, wrench)
        writer.add_topic("/wrench", "geometry_msgs/msg/WrenchStamped")
        with pytest.raises(BagError, match="added twice"):
            writer.add_topic("/wrench", "geometry_msgs/msg/WrenchStamped")
        with pytest.raises(BagError, match="QoS preset"):
            writer.add_topic("/other", "geometry_msgs/msg/WrenchStamped", qos="fast")
        event = convert.behavior_event_msg(
            BehaviorEventRecord(T0, "ur5", "shake", "", 0, EventPhase.START))
        with pytest.raises(MessageError, match="got a ikt_ros_msgs/msg/BehaviorEvent"):
            writer.write("/wrench", T0, event)
        broken = dataclasses.replace(wrench, wrench=None)
        with pytest.raises(MessageError, match="cannot serialise"):
            writer.write("/wrench", T0, broken)
        with pytest.raises(BagError, match="negative"):
            writer.write("/wrench", -1, wrench)
        writer.write("/wrench", T0, wrench)
    assert len(list(read_messages(tmp_path / "ok"))) == 1


def test_writer_compresses_mcap_chunks(tmp_path: Path) -> None:
    """zstd chunks read back the same messages in less space; sqlite3 refuses compression."""
    sizes = {}
    for compression in ("none", "zstd"):
        path = tmp_path / compression
        with BagWriter(path, compression=compression) as writer:  # type: ignore[arg-type]
            writer.add_topic("/wrench", "geometry_msgs/msg/WrenchStamped")
            for i in range(2000):
                force = np.array([0.0, 0.0, -9.81 + 0.001 * (i % 7)])
                writer.write("/wrench", T0 + i * 10_000_000,
                             convert.wrench_msg(WrenchSample(T0 + i * 10_000_000, force,
                                                             np.zeros(3))))
        sizes[compression] = sum(f.stat().st_size for f in path.glob("*.mcap"))
        assert len(list(read_messages(path))) == 2000
    assert sizes["zstd"] < 0.5 * sizes["none"]
    with pytest.raises(BagError, match="needs storage 'mcap'"):
        BagWriter(tmp_path / "db", "sqlite3", compression="zstd")
    with pytest.raises(BagError, match="'lzma'"):
        BagWriter(tmp_path / "x", compression="lzma")  # type: ignore[arg-type]


def test_writer_removes_partial_bag_on_error(tmp_path: Path) -> None:
    with pytest.raises(RuntimeError), BagWriter(tmp_path / "bag") as writer:
        writer.add_topic("/wrench", "geometry_msgs/msg/WrenchStamped")
        raise RuntimeError("simulator failed")
    assert not (tmp_path / "bag").exists()


# -- unreadable and damaged files -------------------------------------------------------------


def test_missing_path_names_the_file(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=r"nope.mcap: no such file"):
        BagReader(tmp_path / "nope.mcap").open()


@pytest.mark.parametrize(
    ("content", "reason"),
    [(b"", "empty"), (b"hello, not a bag\n" * 4, "not a bag"),
     (b"#ROSBAG V1.2\n....", "format 1.2 is not supported")],
)
def test_not_a_bag(tmp_path: Path, content: bytes, reason: str) -> None:
    path = tmp_path / "thing.bag"
    path.write_bytes(content)
    with pytest.raises(BagError, match=f"thing.bag: .*{reason}"):
        BagReader(path).open()


def test_directory_without_bag(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=r"no metadata.yaml and no .mcap or .db3"):
        BagReader(tmp_path).open()


def test_corrupt_sqlite_and_mcap(tmp_path: Path) -> None:
    db = tmp_path / "broken.db3"
    with sqlite3.connect(db) as conn:
        conn.execute("CREATE TABLE unrelated(x)")
    with pytest.raises(BagError, match=r"broken.db3: cannot read db3 bag"):
        BagReader(db).open()
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(bags.MCAP_MAGIC + bytes(range(256)) * 8)
    with pytest.raises(BagError, match=r"garbage.mcap"):
        BagReader(garbage).open()


def test_truncated_mcap_raises_and_recovers(tmp_path: Path) -> None:
    times = [T0 + i * 10_000_000 for i in range(600)]  # 4.8 MB: several 1 MiB MCAP chunks
    msgs = [("/audio", "audio_common_msgs/msg/AudioDataStamped", t,
             convert.audio_msg(np.full(4000, i, dtype="<i2").tobytes(), t))
            for i, t in enumerate(times)]
    path = write_bag(tmp_path / "bag", msgs)
    (inner,) = path.glob("*.mcap")
    data = inner.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    with pytest.raises(DataLossError, match=r"cut.mcap: the MCAP file is truncated"):
        BagReader(cut).open()
    with BagReader(cut, recover=True) as bag:
        assert bag.recovered
        got = list(bag.messages())
        assert bag.topics["/audio"].count == len(got)
        assert bag.end_ns == got[-1].t_ns
    assert 0 < len(got) < len(msgs)
    assert [m.t_ns for m in got] == times[: len(got)]
    _, payload = convert.audio_payload(got[-1].msg)
    np.testing.assert_array_equal(np.frombuffer(payload, "<i2"), len(got) - 1)


def test_undecodable_message(tmp_path: Path) -> None:
    path = write_bag(tmp_path / "bag", every_message()[:3], storage="sqlite3")
    (db,) = path.glob("*.db3")
    with sqlite3.connect(db) as conn:
        conn.execute("UPDATE messages SET data = x'00010000ff' WHERE timestamp = ?", (T0 + 1,))
    with pytest.raises(DataLossError, match=r"/wrench at log time .* cannot be decoded"):
        list(read_messages(path))
    with BagReader(path) as bag:
        assert [m.topic for m in bag.messages(on_error="skip")] == ["/joint_states", "/events"]
        assert bag.undecodable == {"/wrench": 1}


def test_types_resolve_without_embedded_definitions(tmp_path: Path) -> None:
    """A bag without definitions falls back to our typestore; unknown types are reported."""
    store = schemas.typestore()
    own = get_typestore(Stores.ROS2_JAZZY)
    thing_type = get_types_from_msg("int32 x", "custom_msgs/msg/Thing")
    own.register({**schemas.extra_types(), **thing_type})
    thing = own.types["custom_msgs/msg/Thing"](x=5)
    event = every_message()[2]
    with BagWriter(tmp_path / "bag", "sqlite3", typestore=own) as writer:
        writer.add_topic("/events", event[1])
        writer.add_topic("/thing", "custom_msgs/msg/Thing")
        writer.write("/events", event[2], event[3])
        writer.write("/thing", T0 + 9, thing)
    (db,) = (tmp_path / "bag").glob("*.db3")
    with sqlite3.connect(db) as conn:
        conn.execute("DELETE FROM message_definitions")
    with BagReader(tmp_path / "bag") as bag:
        assert bag.topics["/events"].known
        assert not bag.topics["/thing"].known
        (got,) = bag.messages(["/events"])
        assert_same(event[3], got.msg)
        with pytest.raises(BagError, match=r"unknown message type.*custom_msgs/msg/Thing"):
            list(bag.messages())
        assert [m.topic for m in bag.messages(on_error="skip")] == ["/events"]
    assert store is schemas.typestore()


# -- ROS 1 ------------------------------------------------------------------------------------


def test_ros1_bag_written_with_rosbags(tmp_path: Path) -> None:
    store = schemas.ros1_typestore()
    header = store.types["std_msgs/msg/Header"]
    time = store.types["builtin_interfaces/msg/Time"]
    event_cls = store.types["ikt_ros_msgs/msg/BehaviorEvent"]
    state_cls = store.types["sensor_msgs/msg/JointState"]
    path = tmp_path / "run.bag"
    with Ros1Writer(path) as writer:
        events = writer.add_connection("/ikt/behavior_events", event_cls.__msgtype__,
                                       typestore=store)
        states = writer.add_connection("joint_states", state_cls.__msgtype__, typestore=store)
        for i in range(10):
            t = T0 + i * 10_000_000
            stamp = header(seq=i, stamp=time(sec=t // 10**9, nanosec=t % 10**9), frame_id="")
            state = state_cls(header=stamp, name=["b", "a"], position=np.array([1.0, 2.0]),
                              velocity=np.zeros(0), effort=np.array([float(i), -1.0]))
            writer.write(states, t, store.serialize_ros1(state, state_cls.__msgtype__))
            if i in (2, 7):
                event = event_cls(header=stamp, robot="ur5", behavior="shake", object_label="",
                                  trial=0, phase=0 if i == 2 else 1, object_id="")
                writer.write(events, t, store.serialize_ros1(event, event_cls.__msgtype__))
    with BagReader(path) as bag:
        assert bag.format == "rosbag1"
        assert bag.topics["joint_states"].count == 10
        assert bag.end_ns == T0 + 9 * 10_000_000
        got = list(bag.messages(["/ikt/behavior_events", "/joint_states"]))
    records = [convert.behavior_event_to_record(m.msg) for m in got if "events" in m.topic]
    assert [r.phase for r in records] == [EventPhase.START, EventPhase.END]
    assert records[0].t_ns == T0 + 2 * 10_000_000
    conv = convert.JointStateConverter(["a", "b"])
    samples = [conv(m.msg) for m in got if m.topic == "joint_states"]
    assert samples[-1] is not None
    np.testing.assert_array_equal(samples[-1].effort, [-1.0, 9.0])
    assert np.isnan(samples[-1].velocity).all()
    assert conv.stats.short["velocity"] == 10


@pytest.mark.real_data
@needs_shared
def test_real_ros1_joint_states() -> None:
    path = SHARED_BAGS / "ubr1_calibration_poses_jointstate.bag"
    with BagReader(path) as bag:
        assert bag.format == "rosbag1"
        assert bag.topics["calibration_joint_states"].msgtype == "sensor_msgs/msg/JointState"
        msgs = list(bag.messages(["/calibration_joint_states"]))
    assert len(msgs) == 61
    names = list(msgs[0].msg.name)
    assert len(names) == 15
    conv = convert.JointStateConverter(names)
    samples = [conv(m.msg) for m in msgs]
    assert all(s is not None and s.effort.shape == (15,) for s in samples)
    assert not conv.stats.missing
    assert [m.t_ns for m in msgs] == sorted(m.t_ns for m in msgs)
    assert 600 < (msgs[-1].t_ns - msgs[0].t_ns) / 1e9 < 630


@pytest.mark.real_data
@needs_shared
def test_real_ros1_wrench() -> None:
    msgs = list(read_messages(SHARED_BAGS / "tiago_wrist_ft_wrench.bag", ["/wrist_right_ft"]))
    assert len(msgs) == 576
    assert {m.msgtype for m in msgs} == {"geometry_msgs/msg/WrenchStamped"}
    samples = [convert.wrench_to_sample(m.msg) for m in msgs]
    force = np.stack([s.force for s in samples])
    assert force.shape == (576, 3)
    assert np.isfinite(force).all()
    stamps = np.array([s.t_ns for s in samples])
    rate = 1e9 / np.median(np.diff(stamps))
    assert 40 < rate < 60
