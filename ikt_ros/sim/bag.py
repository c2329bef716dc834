"""Write simulated sessions into rosbag2 bags (MCAP or sqlite3) through :mod:`ikt_ros.io`.

Topics come from the robot profile (``profile.topics``):

- ``joint_states``: ``sensor_msgs/msg/JointState`` (name, position, velocity, effort) at the
  profile's ``joint_states`` rate, QoS ``sensor_data``;
- ``wrench``: ``geometry_msgs/msg/WrenchStamped`` in the gripper frame, QoS ``sensor_data``;
- ``audio``: ``audio_common_msgs/msg/AudioDataStamped``, mono S16LE chunks of
  :data:`AUDIO_CHUNK_S` (stamp = first sample), QoS ``sensor_data``;
- ``audio_info``: ``audio_common_msgs/msg/AudioInfo``, once at the session start, QoS ``latched``;
- ``events``: ``ikt_ros_msgs/msg/BehaviorEvent`` START/END of every trial, QoS ``default``.

Header stamps are sensor time and the log time of every message equals its stamp. Within a
segment messages are written in stamp order (an event before sensor samples of the same stamp).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ikt_ros.config import RobotProfile
from ikt_ros.errors import BagError
from ikt_ros.io import convert
from ikt_ros.io.bag_writer import Compression
from ikt_ros.io.bags import BagWriter, Storage
from ikt_ros.io.batch_encode import encode_audio, encode_joint_states, encode_wrenches
from ikt_ros.records import AudioFormat
from ikt_ros.sim.session import SimSegment

AUDIO_CHUNK_S = 0.04
"""Length of one audio message (s): 640 samples at 16 kHz."""

JOINT_STATE = "sensor_msgs/msg/JointState"
WRENCH = "geometry_msgs/msg/WrenchStamped"
AUDIO = "audio_common_msgs/msg/AudioDataStamped"
AUDIO_INFO = "audio_common_msgs/msg/AudioInfo"
EVENT = "ikt_ros_msgs/msg/BehaviorEvent"


@dataclass
class BagSummary:
    """What was written: messages per topic, trials, the session's time span and bytes on disk."""

    path: Path
    storage: str
    counts: dict[str, int] = field(default_factory=dict)
    trials: int = 0
    start_ns: int = 0
    stop_ns: int = 0
    size_bytes: int = 0

    @property
    def duration_s(self) -> float:
        """Length of the recorded session (s)."""
        return (self.stop_ns - self.start_ns) / 1e9


def audio_format(rate_hz: int) -> AudioFormat:
    """The AudioInfo of the simulated microphone: mono S16LE PCM at ``rate_hz``."""
    return AudioFormat(
        channels=1, rate_hz=rate_hz, sample_format="S16LE", coding_format="wave",
        bitrate=16 * rate_hz,
    )


def _dir_size(path: Path) -> int:
    total = 0
    for root, _dirs, files in os.walk(path):
        total += sum((Path(root) / f).stat().st_size for f in files)
    return total


def _write_segment(bag: BagWriter, profile: RobotProfile, segment: SimSegment) -> None:
    """All messages of one segment, in stamp order; joint states, wrenches and audio chunks
    serialised a segment at a time (:mod:`ikt_ros.io.batch_encode`: rosbags' bytes), and
    the segment written in one :meth:`~ikt_ros.io.bags.BagWriter.write_block`."""
    topics = profile.topics
    chunk = max(1, round(AUDIO_CHUNK_S * segment.audio_rate_hz))
    n_audio = segment.audio.size
    audio_starts = np.arange(0, n_audio, chunk)
    audio_t = segment.audio_t_ns + np.round(audio_starts * 1e9 / segment.audio_rate_hz)
    events = segment.events()
    # One merged order: (stamp, kind) with events (kind 0) first at equal stamps.
    stamps = np.concatenate([
        np.array([e.t_ns for e in events], dtype=np.int64),
        segment.joint_t_ns,
        segment.wrench_t_ns,
        audio_t.astype(np.int64),
    ])
    kinds = np.concatenate([
        np.zeros(len(events), dtype=np.int64),
        np.full(segment.joint_t_ns.size, 1),
        np.full(segment.wrench_t_ns.size, 2),
        np.full(audio_t.size, 3),
    ])
    order = np.lexsort((kinds, stamps))
    pcm = segment.audio.astype("<i2").tobytes()
    store = bag.typestore
    joint_raws = encode_joint_states(segment.joint_t_ns, segment.joint_names, segment.position,
                                     segment.velocity, segment.effort, store)
    wrench_raws = encode_wrenches(segment.wrench_t_ns, segment.wrench_frame, segment.force,
                                  segment.torque, store)
    audio_raws = encode_audio(audio_t.astype(np.int64), pcm, 2 * chunk, store)
    event_raws = [bag.serialize(topics.events, convert.behavior_event_msg(e)) for e in events]
    # The payloads and topics in the order of ``stamps``, then picked in the merged order.
    payloads = [*event_raws, *joint_raws, *wrench_raws, *audio_raws]
    names = [topics.events, topics.joint_states, topics.wrench, topics.audio]
    picked = [payloads[i] for i in order.tolist()]
    # one call, as columns: rosbags' per-message overhead was a fifth of the time
    bag.write_block(names, kinds[order], stamps[order], picked)


def write_bag(
    path: str | Path,
    profile: RobotProfile,
    segments: Iterable[SimSegment],
    *,
    storage: Storage = "mcap",
    compress: bool = True,
    on_segment: Callable[[SimSegment], None] | None = None,
) -> BagSummary:
    """Write simulated ``segments`` (in time order) of ``profile``'s robot to a new bag.

    MCAP chunks are zstd-compressed unless ``compress`` is false (sqlite3 bags never are, see
    :class:`~ikt_ros.io.bags.BagWriter`).
    ``on_segment`` is called after each segment (e.g. to advance a progress bar). Raises
    :class:`BagError` if ``path`` exists or cannot be written; a partial bag is removed.
    """
    path = Path(path)
    summary = BagSummary(path=path, storage=storage)
    topics = profile.topics
    compression: Compression = "zstd" if storage == "mcap" and compress else "none"
    with BagWriter(path, storage, compression=compression) as bag:
        bag.add_topic(topics.joint_states, JOINT_STATE, "sensor_data")
        bag.add_topic(topics.wrench, WRENCH, "sensor_data")
        bag.add_topic(topics.audio_info, AUDIO_INFO, "latched")
        bag.add_topic(topics.audio, AUDIO, "sensor_data")
        bag.add_topic(topics.events, EVENT, "default")
        first = True
        for segment in segments:
            if first:
                fmt = audio_format(segment.audio_rate_hz)
                bag.write(topics.audio_info, segment.start_ns, convert.audio_info_msg(fmt))
                summary.start_ns = segment.start_ns
                first = False
            _write_segment(bag, profile, segment)
            summary.trials += 1
            summary.stop_ns = segment.stop_ns
            if on_segment is not None:
                on_segment(segment)
        if first:
            raise BagError(f"{path}: nothing to write (no simulated trials)")
        summary.counts = dict(bag.counts)
    summary.size_bytes = _dir_size(path)
    return summary
