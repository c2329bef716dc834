"""One bag's messages -> segmenter records: the reading half of ``ikt extract``.

Streams. A robot profile names five topics (``profile.topics``); each is a *stream key*:

=============== ===================================================== ==================
key             message type                                          gives
=============== ===================================================== ==================
``joint_states`` ``sensor_msgs/msg/JointState``                        effort
``wrench``       ``geometry_msgs/msg/WrenchStamped``                   force
``audio``        ``audio_common_msgs/msg/AudioDataStamped`` (or        audio
                 unstamped ``AudioData``: stamped with its log time)
``audio_info``   ``audio_common_msgs/msg/AudioInfo``                   the PCM format
``events``       ``ikt_ros_msgs/msg/BehaviorEvent``                    START / END / ABORT
=============== ===================================================== ==================

:func:`resolve_topics` applies overrides (``{"wrench": "/wrist_right_ft"}``; an empty name turns a
stream off) and :func:`plan_bag` checks one bag against them, before anything is read:

- a topic named explicitly (an override) must be in the bag, with the right type;
- a profile topic absent from the bag is only a note (its modality will be missing);
- at least one sensor stream (joint_states, wrench, audio) must be present;
- a topic recorded with two types (say JointState and another message): only the accepted
  type is read and the messages of the other are counted as skipped (``failed_messages``,
  naming both types); a topic with no accepted type raises :class:`BagError` naming them all;
- the events topic must be present and non-empty unless a trial table gives the events; with a
  trial table the bag's events are not read (a note says how many were ignored).

Every failure raises :class:`BagError` naming the bag and the topic and listing the bag's topics.

Conversion (:class:`RecordStream`). Messages are read in log-time order, one at a time (memory does
not grow with the bag), deserialised and converted with :mod:`ikt_ros.io.convert`: joints by name
into the profile's order, wrench force in N, audio decoded by :class:`~ikt_ros.io.audio.PcmDecoder`
with the format of the latest ``AudioInfo`` (or by :class:`~ikt_ros.io.mp3.Mp3Decoder` when that
says ``mp3``, audio_capture's default). A message that cannot be deserialised or converted is
counted per topic with its first error (``failed_messages``) and skipped; it never stops the bag.

Audio before ``AudioInfo``. When the bag has an ``AudioInfo`` topic, audio that arrives before the
first ``AudioInfo`` is held back -- together with every other record, so the stream stays in stamp
order -- until it arrives, then decoded with it. If none arrives within
:data:`AUDIO_INFO_WAIT_S` of stamp time (or the bag has no ``AudioInfo`` at all), the profile
default is assumed with a note: mono S16LE at ``profile.rates_hz["audio"]`` (else the feature
sample rate) -- unless the audio bytes are MP3 (an ID3 tag or chained MPEG frame headers,
:func:`~ikt_ros.io.mp3.looks_like_mp3`), which is then decoded as MP3, with a note. MP3 that
cannot be decoded here fails every audio message with the reason (naming ``format:=wave``);
features are never computed from compressed bytes. A later ``AudioInfo`` with another format
switches the decoder.

Checks that cost nothing and catch silent garbage (each a note naming the topic): wrench samples
holding NaN/Inf (counted; they are ignored in the bin means, as are NaN efforts), and audio whose
stamps advance at another pace than its sample count at the declared rate implies (more than
:data:`AUDIO_RATE_TOLERANCE` off: a wrong ``AudioInfo.sample_rate`` or sample format).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from ikt_ros.config import RobotProfile, TopicConfig
from ikt_ros.errors import BagError, ConfigError, DataLossError, MessageError
from ikt_ros.extract_report import ExtractionSummary
from ikt_ros.io.audio import AudioDecoder, PcmDecoder, decoder_for, sniff_decoder
from ikt_ros.io.bags import BagReader, TopicInfo
from ikt_ros.io.convert import (
    JointStateConverter,
    audio_format_from_msg,
    audio_payload,
    behavior_event_to_record,
    wrench_to_sample,
)
from ikt_ros.io.stamps import StreamPace
from ikt_ros.limits import MAX_MESSAGE_BYTES
from ikt_ros.records import AudioFormat
from ikt_ros.segmentation import StreamItem

__all__ = [
    "AUDIO_INFO_WAIT_S",
    "MODALITY_OF",
    "MSG_TYPES",
    "STREAM_KEYS",
    "BagPlan",
    "RecordStream",
    "default_audio_format",
    "plan_bag",
    "resolve_topics",
]

STREAM_KEYS: tuple[str, ...] = tuple(f.name for f in fields(TopicConfig))
"""The stream keys, as in ``TopicConfig``: joint_states, wrench, audio, audio_info, events."""

MODALITY_OF: dict[str, str] = {"joint_states": "effort", "wrench": "force", "audio": "audio"}
"""Sensor stream key -> the modality it gives."""

MSG_TYPES: dict[str, tuple[str, ...]] = {
    "joint_states": ("sensor_msgs/msg/JointState",),
    "wrench": ("geometry_msgs/msg/WrenchStamped",),
    "audio": ("audio_common_msgs/msg/AudioDataStamped", "audio_common_msgs/msg/AudioData"),
    "audio_info": ("audio_common_msgs/msg/AudioInfo",),
    "events": ("ikt_ros_msgs/msg/BehaviorEvent",),
}
"""Accepted message types per stream key."""

AUDIO_INFO_WAIT_S = 2.0
"""How long (stamp time) audio is held back waiting for the first ``AudioInfo``."""

AUDIO_RATE_TOLERANCE = 0.2
"""Audio whose samples per second of stamp time differ more than this from its declared rate
is reported (a note)."""

_HOLD_MAX = 20_000  # records held back at most while waiting for AudioInfo
_PROGRESS_EVERY = 2000


def resolve_topics(
    profile: RobotProfile, overrides: Mapping[str, str] | None = None
) -> tuple[dict[str, str], frozenset[str]]:
    """The topic of every stream key, and the keys named explicitly by ``overrides``.

    :raises ConfigError: an override key that is not a stream key.
    """
    topics = {key: str(getattr(profile.topics, key)) for key in STREAM_KEYS}
    overrides = dict(overrides or {})
    unknown = sorted(set(overrides) - set(STREAM_KEYS))
    if unknown:
        raise ConfigError(f"topic override(s) {', '.join(unknown)}: unknown stream (expected "
                          f"{', '.join(STREAM_KEYS)})")
    topics.update({k: str(v).strip() for k, v in overrides.items()})
    return topics, frozenset(k for k, v in overrides.items() if str(v).strip())


def default_audio_format(profile: RobotProfile) -> AudioFormat:
    """Mono S16LE PCM at the profile's nominal audio rate (else its feature sample rate)."""
    rate = profile.rates_hz.get("audio", profile.features.audio.sample_rate_hz)
    return AudioFormat(channels=1, rate_hz=int(rate), sample_format="S16LE", coding_format="pcm")


@dataclass(frozen=True)
class BagPlan:
    """What will be read from one bag: stream key -> topic (as spelled in the bag) and count."""

    path: Path
    format: str
    topics: Mapping[str, str]
    counts: Mapping[str, int]
    notes: tuple[str, ...] = ()
    types: Mapping[str, tuple[str, ...]] = field(default_factory=dict)
    """Per stream key, the types read from its topic (others recorded on it are skipped)."""
    skipped: tuple[tuple[str, str, int, str], ...] = ()
    """``(topic, type, messages, why)`` of messages that will not be read."""

    @property
    def messages(self) -> int:
        """Messages that will be read, all streams."""
        return sum(self.counts.values())


def _find(available: Mapping[str, TopicInfo], name: str) -> TopicInfo | None:
    """The bag's topic called ``name``, with or without the leading ``/``."""
    for topic, info in available.items():
        if topic.lstrip("/") == name.lstrip("/"):
            return info
    return None


def _listing(available: Mapping[str, TopicInfo]) -> str:
    return ", ".join(f"{t} ({i.msgtype}, {i.count})" for t, i in available.items()) or "none"


def plan_bag(
    bag: BagReader, topics: Mapping[str, str], explicit: frozenset[str], *, with_table: bool
) -> BagPlan:
    """Check an open bag against ``topics`` (see the module docstring); BagError if unusable."""
    available = bag.topics
    chosen: dict[str, str] = {}
    counts: dict[str, int] = {}
    types: dict[str, tuple[str, ...]] = {}
    notes: list[str] = []
    skipped: list[tuple[str, str, int, str]] = []

    def fail(what: str) -> BagError:
        return BagError(f"{bag.path}: {what} (the bag's topics: {_listing(available)})")

    for key in STREAM_KEYS:
        name = topics.get(key, "")
        if not name:
            continue
        info = _find(available, name)
        if key == "events" and with_table:
            if info is not None and info.count:
                notes.append(f"{bag.path}: {info.count} events on {info.topic} ignored: the "
                             "trial table takes precedence")
            continue
        if info is None:
            if key in explicit:
                raise fail(f"no topic {name!r} (given for {key})")
            if key == "events":
                raise fail(f"no behavior events: topic {name!r} is absent; give a trial table "
                           "(--trials) or the events topic (--events-topic)")
            if key in MODALITY_OF:
                notes.append(f"{bag.path}: no topic {name} ({key}): no {MODALITY_OF[key]} "
                             "features")
            continue
        recorded = info.types or ((info.msgtype, info.count),)
        accepted = tuple(t for t, _ in recorded if t in MSG_TYPES[key])
        if not accepted:
            have = " and ".join(t for t, _ in recorded)
            raise fail(f"topic {info.topic} ({key}) has type {have}, expected "
                       f"{' or '.join(MSG_TYPES[key])}")
        if not all(bag.is_known(t) for t in accepted):
            raise fail(f"topic {info.topic}: type {info.msgtype} has no definition in the bag")
        count = sum(n for t, n in recorded if t in accepted)
        for other, n in recorded:
            if other not in accepted:
                why = (f"topic {info.topic} was recorded with {len(recorded)} types ("
                       f"{', '.join(t for t, _ in recorded)}): only {' and '.join(accepted)} "
                       f"is read; {n} messages of {other} skipped")
                skipped.append((info.topic, other, n, why))
                notes.append(f"{bag.path}: {why}")
        if key == "events" and count == 0:
            raise fail(f"no behavior events: topic {info.topic} is empty; give a trial table")
        chosen[key], counts[key], types[key] = info.topic, count, accepted
    if not any(counts.get(k) for k in MODALITY_OF):
        wanted = ", ".join(f"{topics.get(k) or '(off)'} ({k})" for k in MODALITY_OF)
        raise fail(f"none of the sensor topics {wanted} has messages; name them with "
                   "--joint-states-topic, --wrench-topic or --audio-topic")
    return BagPlan(bag.path, bag.format, chosen, counts, tuple(notes), types, tuple(skipped))


class RecordStream:
    """Iterate over the records of one open bag, converting as it goes (module docstring).

    ``summary`` receives failures (``failed_messages``) and notes; ``progress`` is called with the
    number of messages read since its last call.
    """

    def __init__(
        self,
        bag: BagReader,
        plan: BagPlan,
        profile: RobotProfile,
        summary: ExtractionSummary,
        progress: Callable[[int], object] | None = None,
    ) -> None:
        self.bag, self.plan, self.profile, self.summary = bag, plan, profile, summary
        self.progress = progress
        self.joints = JointStateConverter(profile.joints, fields=("effort",),
                                          max_abs=profile.plausible["effort"])
        self._max_force = profile.plausible["force"]
        self._wrench_implausible = 0
        self.messages = 0
        """Messages read so far."""
        self._decoder: AudioDecoder | None = None
        self._audio_error = ""  # why audio cannot be decoded (an unusable AudioInfo)
        self._wait_info = plan.counts.get("audio_info", 0) > 0 and "audio" in plan.topics
        self._held: deque[StreamItem | tuple[int, bytes]] = deque()
        self._held_since: int | None = None
        self._keys = {topic: key for key, topic in plan.topics.items()}
        self._stamped_note = False
        self._wrench_nonfinite = 0
        self._audio_pace: StreamPace | None = None

    def __iter__(self) -> Iterator[StreamItem]:
        bag, plan = self.bag, self.plan
        conns = [c for c in bag.select(plan.topics.values())
                 if c.msgtype in plan.types.get(self._keys[c.topic], (c.msgtype,))]
        handlers: dict[int, tuple[str, str, Callable[[int, Any], Iterator[StreamItem]]]] = {}
        for conn in conns:
            key = self._keys[conn.topic]
            handlers[id(conn)] = (conn.topic, conn.msgtype, getattr(self, f"_on_{key}"))
        unreported = 0
        for conn, t_log, raw in bag.raw_messages(conns):
            topic, msgtype, handler = handlers[id(conn)]
            self.messages += 1
            unreported += 1
            if unreported >= _PROGRESS_EVERY and self.progress is not None:
                self.progress(unreported)
                unreported = 0
            if len(raw) > MAX_MESSAGE_BYTES:  # refused before decoding costs a multiple of it
                self.summary.failed_messages.add(
                    topic, f"a message of {len(raw)} bytes, more than the {MAX_MESSAGE_BYTES}-"
                    "byte cap (ikt_ros.limits.MAX_MESSAGE_BYTES); skipped undecoded")
                continue
            try:
                msg = bag.deserialize(raw, msgtype)
                for item in handler(t_log, msg):
                    if self._held:
                        self._hold(item)
                    else:
                        yield item
            except (DataLossError, MessageError) as err:
                self.summary.failed_messages.add(topic, str(err))
            if self._held and self._held_since is not None and self._held_limit(t_log):
                yield from self._give_up_waiting("none arrived within "
                                                 f"{AUDIO_INFO_WAIT_S:g} s of the first audio")
        yield from self._end_of_bag(unreported)

    def _end_of_bag(self, unreported: int) -> Iterator[StreamItem]:
        """The bag is read: progress not yet reported, a pending AudioInfo wait given up, the
        notes of the joint converter and the streams."""
        if self.progress is not None and unreported:
            self.progress(unreported)
        if self._held:
            yield from self._give_up_waiting("none arrived before the end of the bag")
        self._joint_notes()
        self._stream_notes()

    # -- per stream --------------------------------------------------------------------------

    def _on_joint_states(self, t_log: int, msg: Any) -> Iterator[StreamItem]:
        sample = self.joints(msg)
        if sample is not None:
            yield sample

    def _on_wrench(self, t_log: int, msg: Any) -> Iterator[StreamItem]:
        sample = wrench_to_sample(msg)
        if not np.all(np.isfinite(sample.force)):
            self._wrench_nonfinite += 1
        absurd = np.abs(sample.force) > self._max_force  # NaN compares False
        if absurd.any():  # finite but implausible: dropped like a non-finite value
            self._wrench_implausible += 1
            force = np.where(absurd, np.nan, sample.force)
            sample = replace(sample, force=force)
        yield sample

    def _on_events(self, t_log: int, msg: Any) -> Iterator[StreamItem]:
        yield behavior_event_to_record(msg)

    def _on_audio_info(self, t_log: int, msg: Any) -> Iterator[StreamItem]:
        fmt = audio_format_from_msg(msg)
        try:
            old = getattr(self._decoder, "format", None)
            if self._decoder is not None and fmt != old:
                self.summary.note(f"{self.bag.path}: AudioInfo at log time {t_log} ns changes "
                                  f"the audio format from {old} to {fmt}")
            self._decoder = decoder_for(fmt, self._decoder)
        except MessageError as err:
            self._audio_error = f"unusable AudioInfo: {err}"
            self._decoder = None
            self._wait_info = False
            yield from self._release()  # the held audio is counted as failed
            raise
        self._audio_error = ""
        self._wait_info = False
        yield from self._release()

    def _on_audio(self, t_log: int, msg: Any) -> Iterator[StreamItem]:
        t_ns, data = audio_payload(msg)
        return self._on_audio_payload(t_log, t_ns, data)

    def _on_audio_payload(self, t_log: int, t_ns: int | None,
                          data: bytes) -> Iterator[StreamItem]:
        """One audio message's stamp (None: unstamped) and PCM bytes."""
        if t_ns is None:
            t_ns = t_log
            if not self._stamped_note:
                self._stamped_note = True
                self.summary.note(f"{self.bag.path}: audio on {self.plan.topics['audio']} is "
                                  "unstamped AudioData: stamped with its log time")
        if self._audio_error:
            raise MessageError(self._audio_error)
        if self._decoder is None:
            if self._wait_info:
                if self._held_since is None:
                    self._held_since = t_log
                self._hold((t_ns, data))
                return
            self._assume_default("the bag has no AudioInfo", data)
        if self._decoder is None:
            raise MessageError(self._audio_error)
        frames = self._decoder.decode(data, t_ns)
        if frames is not None:
            self._clock_audio(t_ns, len(frames.samples), int(frames.rate_hz))
            yield frames

    # -- audio before AudioInfo --------------------------------------------------------------

    def _hold(self, entry: StreamItem | tuple[int, bytes]) -> None:
        self._held.append(entry)

    def _held_limit(self, t_log: int) -> bool:
        assert self._held_since is not None
        return (len(self._held) > _HOLD_MAX
                or t_log - self._held_since > AUDIO_INFO_WAIT_S * 1e9)

    def _assume_default(self, why: str, first: bytes) -> None:
        """No AudioInfo: MP3 when the first audio bytes are, else the profile's PCM default."""
        self._wait_info = False
        audio = self.plan.topics["audio"]
        try:
            self._decoder = sniff_decoder(first)
        except MessageError as err:  # MP3, but no decoder here: refuse the audio
            self._audio_error = f"{audio}: MP3 audio ({why}): {err}"
            self._decoder = None
            self.summary.note(f"{self.bag.path}: {self._audio_error}")
            return
        if self._decoder is not None:
            self.summary.note(f"{self.bag.path}: {audio}: MP3 audio recognised by its frame "
                              f"headers ({why}): decoded to PCM")
            return
        fmt = default_audio_format(self.profile)
        self._decoder = PcmDecoder(fmt)
        self.summary.note(
            f"{self.bag.path}: audio before any AudioInfo ({why}): assumed {fmt.sample_format} "
            f"{fmt.channels} channel(s) at {fmt.rate_hz} Hz (profile default)"
        )

    def _give_up_waiting(self, why: str) -> Iterator[StreamItem]:
        first = next((e[1] for e in self._held if isinstance(e, tuple)), b"")
        self._assume_default(f"waited for AudioInfo on {self.plan.topics['audio_info']}: {why}",
                             first)
        yield from self._release()

    def _release(self) -> Iterator[StreamItem]:
        """Decode the held audio with the now known format; yield every held record in order."""
        held, self._held, self._held_since = self._held, deque(), None
        decoder = self._decoder
        for entry in held:
            if not isinstance(entry, tuple):
                yield entry
                continue
            t_ns, data = entry
            if decoder is None:  # an unusable AudioInfo: the held audio cannot be decoded
                self.summary.failed_messages.add(self.plan.topics["audio"], self._audio_error)
                continue
            try:
                frames = decoder.decode(data, t_ns)
            except MessageError as err:
                self.summary.failed_messages.add(self.plan.topics["audio"], str(err))
                continue
            if frames is not None:
                self._clock_audio(t_ns, len(frames.samples), int(frames.rate_hz))
                yield frames

    def _clock_audio(self, t_ns: int, frames: int, rate: int) -> None:
        """Count decoded frames against the stamps (frames before the last chunk)."""
        pace = self._audio_pace
        if pace is None or pace.rate_hz != rate:
            pace = self._audio_pace = StreamPace(rate)
        pace.add(t_ns, frames)  # pauses between trials are left out (io/stamps.py)

    def _stream_notes(self) -> None:
        topics = self.plan.topics
        if self._wrench_nonfinite:
            self.summary.note(f"{self.bag.path}: {topics['wrench']}: {self._wrench_nonfinite} "
                              "samples hold NaN/Inf force values (ignored in the bin means)")
        if self._wrench_implausible:
            self.summary.note(f"{self.bag.path}: {topics['wrench']}: {self._wrench_implausible} "
                              f"samples hold implausible forces (|f| > {self._max_force:g} N; "
                              "dropped, ignored in the bin means)")
        pace = self._audio_pace
        measured = pace.disagrees(AUDIO_RATE_TOLERANCE) if pace is not None else None
        if pace is not None and measured is not None:
            rate = int(pace.rate_hz)
            self.summary.note(
                f"{self.bag.path}: {topics['audio']}: the stamps advance {measured:.0f} samples "
                f"per second, the audio format says {rate} Hz: a wrong AudioInfo sample rate or "
                "sample format? (the audio features are likely wrong)")

    def _joint_notes(self) -> None:
        stats = self.joints.stats
        if stats.messages and (stats.foreign or stats.missing or stats.short or stats.nonfinite
                               or stats.implausible):
            self.summary.note(f"{self.bag.path}: {self.plan.topics['joint_states']}: "
                              f"{stats.summary()}")
