"""Health report of a bag: topics, types, counts, rates, duration and problems found.

::

    report = inspect_bag("run1.mcap", profile=load_profile("ur5"))
    print(format_report(report)); report.healthy; report.to_dict()   # JSON-ready

One pass over the bag. Per topic: message count, rate (1 / median inter-arrival, Hz, of the
header stamps for stamped types, else of the log times: recorders often log in bursts), first /
last log time, longest gap. Problems reported (each a one-line string):

- a topic with no messages, or whose type is unknown (neither embedded nor in our typestores);
- messages that do not deserialise; fewer messages read than the bag's index promises;
- header stamps that go backwards (count), or that are all zero (an unstamped publisher);
- gaps longer than ``gap_factor`` (default 5) times the median period;
- an ``AudioInfo`` that is not PCM (it could not be decoded later), and audio whose stamps
  advance at another pace than its byte count at the ``AudioInfo`` rate and format implies
  (more than 20 % off: a wrong sample rate or sample format);
- with a robot ``profile``: its topics missing from the bag, and joint state / wrench rates more
  than ``rate_tolerance`` (default 20 %) away from its nominal ``rates_hz``;
- a topic recorded with more than one type (each type and its count);
- damage met part-way through the read (without ``recover``); with ``recover=True`` every
  damaged place the recovering readers found, with the messages it cost
  (:attr:`BagReport.losses`, and :attr:`BagReport.data_lost`).

With a robot ``profile``, a topic of unknown type that the profile does not need is a warning,
not a problem: extraction never reads it.
"""

from __future__ import annotations

import array
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ikt_ros.config import RobotProfile
from ikt_ros.errors import DataLossError, MessageError
from ikt_ros.io.audio import check_format
from ikt_ros.io.bags import BagReader, PathLike
from ikt_ros.io.convert import audio_format_from_msg, audio_payload, stamp_to_ns
from ikt_ros.io.mp3 import is_mp3_coding, looks_like_mp3, mp3_unavailable
from ikt_ros.io.stamps import StreamPace

AUDIO_INFO_TYPE = "audio_common_msgs/msg/AudioInfo"
AUDIO_TYPES = ("audio_common_msgs/msg/AudioDataStamped",)


@dataclass
class TopicReport:
    """Statistics of one topic; times in int ns (log time) or float seconds (``_s``).

    ``rate_hz``, ``median_period_s``, ``max_gap_s`` and ``gaps`` are computed from the header
    stamps when the type has a header (``rate_source="header"``), else from log times.
    """

    topic: str
    msgtype: str
    count: int
    known: bool
    read: int = 0
    rate_hz: float | None = None
    rate_source: str = "log"
    median_period_s: float | None = None
    max_gap_s: float | None = None
    gaps: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    stamps_out_of_order: int = 0
    undecodable: int = 0
    problems: list[str] = field(default_factory=list)


@dataclass
class BagReport:
    """The whole report; :attr:`healthy` when no problem was found."""

    path: str
    format: str
    message_count: int
    start_ns: int | None
    end_ns: int | None
    duration_s: float
    recovered: bool = False
    losses: list[str] = field(default_factory=list)
    """Damaged places found with ``recover=True``: where, why, how many messages were lost."""
    lost_messages: int = 0
    topics: list[TopicReport] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    """Findings that do not make the bag unhealthy (e.g. a type hash mismatch)."""

    @property
    def healthy(self) -> bool:
        """True when neither the bag nor any topic has a problem."""
        return not self.problems

    @property
    def data_lost(self) -> bool:
        """True when messages were lost to damage (``recover=True`` found damaged places)."""
        return bool(self.losses)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (adds ``healthy`` and ``data_lost``)."""
        data = asdict(self)
        data["healthy"] = self.healthy
        data["data_lost"] = self.data_lost
        return data


class _Collector:
    """Log times and header stamps of one topic, as it streams by."""

    def __init__(self) -> None:
        self.log = array.array("q")
        self.stamps = array.array("q")
        self.audio_info: Any = None
        self.bad_stamps = 0
        self.audio_bytes = array.array("q")
        self.first_audio = b""


def inspect_bag(
    path: PathLike,
    *,
    gap_factor: float = 5.0,
    profile: RobotProfile | None = None,
    rate_tolerance: float = 0.2,
    recover: bool = False,
) -> BagReport:
    """Read ``path`` once and report on it; :class:`BagError` if it cannot be opened at all."""
    with BagReader(path, recover=recover) as bag:
        topics = bag.topics
        report = BagReport(
            path=str(path),
            format=bag.format,
            message_count=bag.message_count,
            start_ns=bag.start_ns,
            end_ns=bag.end_ns,
            duration_s=_duration(bag.start_ns, bag.end_ns),
            recovered=bag.recovered,
            losses=list(bag.losses),
            lost_messages=bag.lost_messages,
            warnings=list(bag.warnings),
        )
        report.problems.extend(f"data lost: {loss}" for loss in bag.losses)
        collectors = {topic: _Collector() for topic in topics}
        read = 0
        try:
            for conn, t_ns, raw in bag.raw_messages(bag.select()):
                read += 1
                col = collectors[conn.topic]
                col.log.append(t_ns)
                if not topics[conn.topic].known:
                    continue
                try:
                    msg = bag.deserialize(raw, conn.msgtype)
                except DataLossError:
                    bag.undecodable[conn.topic] += 1
                    continue
                stamp = getattr(getattr(msg, "header", None), "stamp", None)
                if stamp is not None:
                    try:
                        col.stamps.append(stamp_to_ns(stamp))
                    except MessageError:
                        col.bad_stamps += 1
                if conn.msgtype == AUDIO_INFO_TYPE:
                    col.audio_info = msg
                elif conn.msgtype in AUDIO_TYPES:
                    data = audio_payload(msg)[1]
                    if not col.first_audio:
                        col.first_audio = data[:4096]
                    if stamp is not None:
                        col.audio_bytes.append(len(data))
        except DataLossError as err:
            report.problems.append(f"damaged: {err}")
        for topic, info in topics.items():
            entry = TopicReport(topic, info.msgtype, info.count, info.known)
            entry.undecodable = bag.undecodable[topic]
            if len(info.types) > 1:
                listed = ", ".join(f"{t} ({n})" for t, n in info.types)
                entry.problems.append(f"recorded with {len(info.types)} types: {listed}")
            _summarise(entry, collectors[topic], gap_factor)
            report.topics.append(entry)
        _check_audio_rate(report, collectors, rate_tolerance)
        if profile is not None:
            _check_profile(report, profile, rate_tolerance)
            _unneeded_unknown(report, profile)
        report.problems.extend(f"{t.topic}: {p}" for t in report.topics for p in t.problems)
        if not topics:
            report.problems.append("the bag holds no topics")
        return report


def _duration(start_ns: int | None, end_ns: int | None) -> float:
    if start_ns is None or end_ns is None:
        return 0.0
    return (end_ns - start_ns) / 1e9


def _summarise(entry: TopicReport, col: _Collector, gap_factor: float) -> None:
    log = np.frombuffer(col.log, dtype=np.int64) if len(col.log) else np.zeros(0, np.int64)
    entry.read = int(log.size)
    problems = entry.problems
    if not entry.known:
        problems.append(f"unknown message type {entry.msgtype}: messages not decoded")
    if entry.count == 0 and log.size == 0:
        problems.append("no messages")
    elif log.size < entry.count:
        problems.append(f"the bag's index lists {entry.count} messages, {log.size} were read")
    if entry.undecodable:
        problems.append(f"{entry.undecodable} messages cannot be decoded as {entry.msgtype}")
    if log.size:
        entry.first_ns, entry.last_ns = int(log[0]), int(log[-1])
    if col.bad_stamps:
        problems.append(f"{col.bad_stamps} header stamps are invalid (nanosec >= 1e9)")
    stamps = np.frombuffer(col.stamps, dtype=np.int64) if len(col.stamps) else None
    if stamps is not None:
        steps = np.diff(stamps)
        entry.stamps_out_of_order = int((steps < 0).sum())
        if entry.stamps_out_of_order:
            problems.append(f"header stamps go backwards {entry.stamps_out_of_order} times")
        repeats = int((steps == 0).sum()) if stamps.any() else 0
        if repeats:
            problems.append(f"{repeats} messages repeat the previous header stamp (duplicates: "
                            "extraction uses each stamp once)")
        if not stamps.any():
            problems.append("header stamps are all zero (publisher does not stamp messages)")
            stamps = None
    # Sensor time when there is one: recorders often log messages in bursts.
    series, entry.rate_source = (stamps, "header") if stamps is not None else (log, "log")
    if series.size >= 2:
        periods = np.diff(series) / 1e9
        median = float(np.median(periods))
        entry.median_period_s = median
        entry.max_gap_s = float(periods.max())
        if median > 0:
            entry.rate_hz = 1.0 / median
            long_gaps = periods > gap_factor * median
            entry.gaps = int(long_gaps.sum())
            if entry.gaps:
                problems.append(
                    f"{entry.gaps} gaps longer than {gap_factor:g}x the median period "
                    f"{median * 1e3:.3g} ms (longest {entry.max_gap_s:.3g} s)"
                )
    if col.audio_info is not None:
        fmt = audio_format_from_msg(col.audio_info)
        if is_mp3_coding(fmt.coding_format):  # decoded by ikt_ros.io.mp3 where it can be
            reason = mp3_unavailable()
            if reason is not None:
                problems.append(f"MP3 audio cannot be decoded here: {reason}")
            return
        try:
            check_format(fmt)
        except MessageError as err:
            problems.append(str(err))


def _check_profile(report: BagReport, profile: RobotProfile, tolerance: float) -> None:
    by_name = {t.topic.lstrip("/"): t for t in report.topics}
    expected = {
        "joint_states": profile.topics.joint_states,
        "wrench": profile.topics.wrench,
        "audio": profile.topics.audio,
        "audio_info": profile.topics.audio_info,
        "events": profile.topics.events,
    }
    for stream, topic in expected.items():
        if not topic.strip():  # a stream the profile turns off
            continue
        entry = by_name.get(topic.lstrip("/"))
        if entry is None:
            report.problems.append(f"{topic}: missing ({stream} topic of robot {profile.name})")
            continue
        nominal = profile.rates_hz.get(stream)
        rate = entry.rate_hz
        if stream not in ("joint_states", "wrench") or not nominal or rate is None:
            continue
        if abs(rate - nominal) > tolerance * nominal:
            entry.problems.append(
                f"rate {rate:.4g} Hz is more than {tolerance:.0%} away from the "
                f"nominal {nominal:g} Hz of robot {profile.name}"
            )


def _check_mp3(report: BagReport, collectors: dict[str, _Collector]) -> None:
    """An AudioInfo says mp3: the audio bytes must be MPEG audio."""
    for entry in report.topics:
        first = collectors[entry.topic].first_audio
        if first and not looks_like_mp3(first):
            entry.problems.append("AudioInfo says mp3 but the audio holds no MPEG audio frames "
                                  "(PCM? then its coding_format must be 'wave')")


def _check_audio_rate(report: BagReport, collectors: dict[str, _Collector],
                      tolerance: float) -> None:
    """Samples per second of stamp time against the (single) AudioInfo's rate."""
    infos = [c.audio_info for c in collectors.values() if c.audio_info is not None]
    if len(infos) != 1:
        return
    try:
        fmt = audio_format_from_msg(infos[0])
        if is_mp3_coding(fmt.coding_format):
            _check_mp3(report, collectors)
            return
        spec = check_format(fmt)
    except MessageError:
        return  # reported on the AudioInfo topic
    frame = spec.width * fmt.channels
    for entry in report.topics:
        col = collectors[entry.topic]
        n = len(col.audio_bytes)
        if n < 2 or n != len(col.stamps):
            continue
        pace = StreamPace(fmt.rate_hz)
        for t_ns, nbytes in zip(col.stamps, col.audio_bytes, strict=True):
            pace.add(int(t_ns), nbytes // frame)
        measured = pace.disagrees(tolerance)
        if measured is not None:
            entry.problems.append(
                f"the stamps advance {measured:.0f} samples per second, AudioInfo says "
                f"{fmt.rate_hz} Hz {fmt.sample_format} x {fmt.channels}: a wrong sample rate or "
                "format?")


def _unneeded_unknown(report: BagReport, profile: RobotProfile) -> None:
    """Unknown types on topics the profile does not read: a warning, not a problem."""
    needed = {str(t).lstrip("/") for t in vars(profile.topics).values() if t}
    for entry in report.topics:
        if entry.known or entry.topic.lstrip("/") in needed:
            continue
        unknown = f"unknown message type {entry.msgtype}: messages not decoded"
        if unknown in entry.problems:
            entry.problems.remove(unknown)
            report.warnings.append(f"{entry.topic}: unknown message type {entry.msgtype}, not "
                                   f"needed by robot {profile.name}: skipped")


def format_report(report: BagReport) -> str:
    """A human-readable table of ``report`` with its problems, ending in a verdict line."""
    lines = [
        f"bag:      {report.path} ({report.format})",
        f"messages: {report.message_count} over {report.duration_s:.3f} s",
    ]
    if report.topics:
        width = max(len(t.topic) for t in report.topics)
        twidth = max(len(t.msgtype) for t in report.topics)
        lines.append(f"{'topic':<{width}}  {'type':<{twidth}}  {'count':>8}  {'rate_hz':>10}")
        for t in report.topics:
            rate = f"{t.rate_hz:.4g}" if t.rate_hz is not None else "-"
            lines.append(f"{t.topic:<{width}}  {t.msgtype:<{twidth}}  {t.count:>8}  {rate:>10}")
    if report.warnings:
        lines.append(f"warnings ({len(report.warnings)}):")
        lines.extend(f"  - {w}" for w in report.warnings)
    if report.problems:
        lines.append(f"problems ({len(report.problems)}):")
        lines.extend(f"  - {p}" for p in report.problems)
    else:
        lines.append("healthy: no problems found")
    if report.data_lost:
        lines.append(f"data lost: about {report.lost_messages} messages in "
                     f"{len(report.losses)} damaged place(s); the rest was read")
    return "\n".join(lines)
