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
- an ``AudioInfo`` that is not PCM (it could not be decoded later);
- with a robot ``profile``: its topics missing from the bag, and joint state / wrench rates more
  than ``rate_tolerance`` (default 20 %) away from its nominal ``rates_hz``;
- a truncated MCAP file read with ``recover=True``; damage met part-way through the read.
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
from ikt_ros.io.convert import audio_format_from_msg, stamp_to_ns

AUDIO_INFO_TYPE = "audio_common_msgs/msg/AudioInfo"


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
    topics: list[TopicReport] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    """Findings that do not make the bag unhealthy (e.g. a type hash mismatch)."""

    @property
    def healthy(self) -> bool:
        """True when neither the bag nor any topic has a problem."""
        return not self.problems

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (adds ``healthy``)."""
        data = asdict(self)
        data["healthy"] = self.healthy
        return data


class _Collector:
    """Log times and header stamps of one topic, as it streams by."""

    def __init__(self) -> None:
        self.log = array.array("q")
        self.stamps = array.array("q")
        self.audio_info: Any = None
        self.bad_stamps = 0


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
            warnings=list(bag.warnings),
        )
        if bag.recovered:
            report.problems.append("truncated MCAP file: read the complete records only")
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
        except DataLossError as err:
            report.problems.append(f"damaged: {err}")
        for topic, info in topics.items():
            entry = TopicReport(topic, info.msgtype, info.count, info.known)
            entry.undecodable = bag.undecodable[topic]
            _summarise(entry, collectors[topic], gap_factor)
            report.topics.append(entry)
        if profile is not None:
            _check_profile(report, profile, rate_tolerance)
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
        entry.stamps_out_of_order = int((np.diff(stamps) < 0).sum())
        if entry.stamps_out_of_order:
            problems.append(f"header stamps go backwards {entry.stamps_out_of_order} times")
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
        try:
            check_format(audio_format_from_msg(col.audio_info))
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
    return "\n".join(lines)
