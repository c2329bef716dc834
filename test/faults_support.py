"""Builders for the fault tests: short seeded UR5 sessions as real bags of every format.

- :func:`session`: messages ``(topic, type, log t_ns, msg)`` of a few 1 s shake trials (joint
  states and wrench at 50 Hz, optional audio, START / END events);
- :func:`write_mcap`: an MCAP file written with the ``mcap`` library (chunk size and compression
  chosen, schemas as ROS 2 ``.msg`` text, CDR payloads) -- as rosbag2 writes them;
- :func:`write_ros1`: a ROS 1 bag written with rosbags (definitions may be replaced, e.g. with
  the legacy ``roslib/Header``);
- :func:`mcap_chunks`: where each chunk of an MCAP file is and how many messages it holds.
"""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import Reader as Rosbag2Reader
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Rosbag2Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from ikt_ros.config import load_profile
from ikt_ros.io import convert, schemas
from ikt_ros.records import BehaviorEventRecord, EventPhase, JointSample, WrenchSample
from ikt_ros.versioned import checksum_line

NS = 1_000_000_000
T0 = 1_700_000_000 * NS
UR5 = load_profile("ur5")
JOINTS = UR5.joints
RATE = 50
EVENTS = "/ikt/behavior_events"
Msg = tuple[str, str, int, Any]


def reseal(bundle: Path) -> Path:
    """Rewrite ``bundle``'s manifest.sha256 after a test edited its manifest on purpose (to
    reach the checks behind the manifest checksum)."""
    raw = (bundle / "manifest.json").read_bytes()
    (bundle / "manifest.sha256").write_bytes(checksum_line(raw, "manifest.json"))
    return bundle


def trials(n: int = 3) -> list[tuple[int, int, str, int]]:
    """``(start_ns, end_ns, object, trial)``: 1 s trials 0.5 s apart, from T0 + 0.5 s."""
    labels = ("blue-rice-100g", "green-pasta-150g", "red-beans-22g")
    return [(T0 + NS // 2 + i * 3 * NS // 2, T0 + NS // 2 + i * 3 * NS // 2 + NS,
             labels[i % len(labels)], i) for i in range(n)]


def event(t_ns: int, obj: str, trial: int, phase: EventPhase, behavior: str = "shake"
          ) -> BehaviorEventRecord:
    """A UR5 behavior event."""
    return BehaviorEventRecord(t_ns=t_ns, robot="ur5", behavior=behavior, object_label=obj,
                               trial=trial, phase=phase)


def haptic_messages(end_ns: int, rng: np.random.Generator, rate_hz: int = RATE) -> list[Msg]:
    """UR5 joint states (sine efforts plus noise) and wrenches (ramps) from T0 to ``end_ns``."""
    msgs: list[Msg] = []
    for k, t in enumerate(range(T0, end_ns, NS // rate_hz)):
        effort = np.sin(np.arange(len(JOINTS)) + k / 7.0) + 0.01 * rng.standard_normal(len(JOINTS))
        js = JointSample(t_ns=t, position=np.zeros(len(JOINTS)), velocity=np.zeros(len(JOINTS)),
                         effort=effort)
        msgs.append(("/joint_states", "sensor_msgs/msg/JointState", t,
                     convert.joint_state_msg(js, JOINTS)))
        ws = WrenchSample(t_ns=t, force=np.array([k / 50.0, 1.0, -9.8 + np.cos(k / 5)]),
                          torque=np.zeros(3))
        msgs.append(("/wrench", "geometry_msgs/msg/WrenchStamped", t, convert.wrench_msg(ws)))
    return msgs


def session(spans: list[tuple[int, int, str, int]], *, audio: bool = False,
            events: bool = True, seed: int = 0) -> list[Msg]:
    """Messages covering ``spans`` in log-time order (stamps = log times)."""
    end = max(s[1] for s in spans) + NS // 2
    msgs = haptic_messages(end, np.random.default_rng(seed))
    if audio:
        from ikt_ros.records import AudioFormat

        fmt = AudioFormat(channels=1, rate_hz=16000, sample_format="S16LE", coding_format="wave")
        msgs.append(("/audio/audio_info", "audio_common_msgs/msg/AudioInfo", T0,
                     convert.audio_info_msg(fmt)))
        for i, t in enumerate(range(T0, end, 640 * NS // 16000)):
            n = np.arange(i * 640, (i + 1) * 640)
            pcm = (0.3 * np.sin(2 * np.pi * 440 * n / 16000) * 32767).astype("<i2")
            msgs.append(("/audio/audio_stamped", "audio_common_msgs/msg/AudioDataStamped", t,
                         convert.audio_msg(pcm.tobytes(), t)))
    if events:
        for start, stop, obj, trial in spans:
            for t, phase in ((start, EventPhase.START), (stop, EventPhase.END)):
                msgs.append((EVENTS, "ikt_ros_msgs/msg/BehaviorEvent", t,
                             convert.behavior_event_msg(event(t, obj, trial, phase))))
    msgs.sort(key=lambda m: m[2])
    return msgs


def write_mcap(path: Path, msgs: list[Msg], *, compression: str = "zstd",
               chunk_size: int = 8192, schema_text: dict[str, str] | None = None) -> Path:
    """Write ``msgs`` as a ROS 2 MCAP file with the ``mcap`` library.

    ``schema_text`` replaces the definition text of some types (e.g. ``""``: empty).
    """
    store = schemas.typestore()
    kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
             "none": CompressionType.NONE}
    with path.open("wb") as handle:
        writer = Writer(handle, chunk_size=chunk_size, compression=kinds[compression])
        writer.start(profile="ros2", library="ikt_ros tests")
        schema_ids: dict[str, int] = {}
        channels: dict[str, int] = {}
        for seq, (topic, msgtype, t_ns, msg) in enumerate(msgs):
            if msgtype not in schema_ids:
                text = (schema_text or {}).get(msgtype)
                if text is None:
                    text = store.generate_msgdef(msgtype, ros_version=2)[0]
                schema_ids[msgtype] = writer.register_schema(msgtype, "ros2msg", text.encode())
            if topic not in channels:
                channels[topic] = writer.register_channel(topic, "cdr", schema_ids[msgtype])
            data = store.serialize_cdr(msg, msgtype)
            writer.add_message(channels[topic], t_ns, bytes(data), t_ns, sequence=seq)
        writer.finish()
    return path


def mcap_chunks(path: Path) -> list[tuple[int, int, int, Counter[int]]]:
    """``(offset, length, compressed start offset, messages per channel)`` of every chunk."""
    with path.open("rb") as handle:
        summary = make_reader(handle).get_summary()
        assert summary is not None
        out = []
        for ci in summary.chunk_indexes:
            counts: Counter[int] = Counter()
            for channel, offset in ci.message_index_offsets.items():
                handle.seek(offset + 9 + 2)  # opcode, length, channel id
                records_length = int.from_bytes(handle.read(4), "little")
                counts[channel] = records_length // 16
            # compressed data: after the chunk header (opcode 1, length 8, 8+8+8+4, string, 8)
            handle.seek(ci.chunk_start_offset + 9 + 28)
            n = int.from_bytes(handle.read(4), "little")
            data_offset = ci.chunk_start_offset + 9 + 28 + 4 + n + 8
            out.append((ci.chunk_start_offset, ci.chunk_length, data_offset, counts))
    return out


def ros1_msg(store: Any, msgtype: str, msg: Any) -> Any:
    """A ROS 2 typestore message rebuilt with the ROS 1 store's classes (Header gets seq)."""
    cls = store.types[msgtype]
    fields: dict[str, Any] = {}
    for name in cls.__dataclass_fields__:
        if name == "__msgtype__":
            continue
        if name == "seq":
            fields[name] = 0
            continue
        value = getattr(msg, name)
        if hasattr(value, "__msgtype__"):
            value = ros1_msg(store, value.__msgtype__, value)
        elif isinstance(value, list) and value and hasattr(value[0], "__msgtype__"):
            value = [ros1_msg(store, v.__msgtype__, v) for v in value]
        fields[name] = value
    return cls(**fields)


def write_ros1(path: Path, msgs: list[Msg], *, compression: str | None = None,
               msgdefs: dict[str, str] | None = None, chunk_threshold: int | None = None
               ) -> Path:
    """Write ``msgs`` as a ROS 1 bag; ``msgdefs`` replaces the definition text of some types."""
    store = schemas.ros1_typestore()
    writer = Ros1Writer(path)
    if compression == "bz2":
        writer.set_compression(Ros1Writer.CompressionFormat.BZ2)
    elif compression == "lz4":
        writer.set_compression(Ros1Writer.CompressionFormat.LZ4)
    if chunk_threshold is not None:
        writer.chunk_threshold = chunk_threshold
    with writer:
        conns: dict[str, Any] = {}
        for topic, msgtype, t_ns, msg in msgs:
            if topic not in conns:
                text, md5 = store.generate_msgdef(msgtype)
                if msgdefs and msgtype in msgdefs:
                    text = msgdefs[msgtype]
                conns[topic] = writer.add_connection(topic, msgtype, msgdef=text, md5sum=md5)
            data = store.serialize_ros1(ros1_msg(store, msgtype, msg), msgtype)
            writer.write(conns[topic], t_ns, data)
    return path


def rewrite_rosbag2(src: Path, dst: Path, *, parts: int = 1, compression: str | None = None
                    ) -> Path:
    """``src``'s messages written again by rosbags as a rosbag2 bag of the same storage:
    ``compression`` ``"file"`` or ``"message"`` (zstd, as ``ros2 bag record
    --compression-mode``), or split into ``parts`` storage files in order, one
    ``metadata.yaml`` listing them all (as ``ros2 bag record --max-bag-size`` leaves it)."""
    with Rosbag2Reader(src) as reader:
        connections = list(reader.connections)
        messages = list(reader.messages())
    source_info = yaml.safe_load((src / "metadata.yaml").read_text())
    storage = (StoragePlugin.MCAP
               if source_info["rosbag2_bagfile_information"]["storage_identifier"] == "mcap"
               else StoragePlugin.SQLITE3)
    bounds = np.linspace(0, len(messages), parts + 1).astype(int)
    written = []
    for i in range(parts):
        part = dst if parts == 1 else dst.parent / f"{dst.name}-part{i}"
        writer = Rosbag2Writer(part, version=9, storage_plugin=storage)
        if compression is not None:
            writer.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)
        with writer:
            out = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data,
                                               rihs01=c.digest,
                                               offered_qos_profiles=c.ext.offered_qos_profiles)
                   for c in connections}
            for connection, stamp, raw in messages[bounds[i]:bounds[i + 1]]:
                writer.write(out[connection.id], stamp, raw)
        written.append(part)
    if parts == 1:
        return dst
    dst.mkdir()
    metas = [yaml.safe_load((p / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
             for p in written]
    info = metas[0]
    files = []
    for i, (part, meta) in enumerate(zip(written, metas, strict=True)):
        (storage_file,) = [f for f in part.iterdir() if f.name != "metadata.yaml"]
        name = f"{dst.name}_{i}{''.join(storage_file.suffixes)}"
        shutil.move(str(storage_file), dst / name)
        files.append({**meta["files"][0], "path": name})
    last = metas[-1]
    start = info["starting_time"]["nanoseconds_since_epoch"]
    end = last["starting_time"]["nanoseconds_since_epoch"] + last["duration"]["nanoseconds"]
    info.update(relative_file_paths=[f["path"] for f in files], files=files,
                message_count=sum(m["message_count"] for m in metas),
                duration={"nanoseconds": end - start})
    counts: Counter[str] = Counter()
    for meta in metas:
        for t in meta["topics_with_message_count"]:
            counts[t["topic_metadata"]["name"]] += t["message_count"]
    for t in info["topics_with_message_count"]:
        t["message_count"] = counts[t["topic_metadata"]["name"]]
    (dst / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}))
    return dst
