"""What a set of bags holds, as far as a robot profile cares: the survey behind ``ikt profile``.

::

    survey = survey_bags(["run1.bag", "run2/"])
    survey.of_type("sensor_msgs/msg/JointState")      # [TopicSurvey], most messages first
    survey.topics["/joint_states"].joints             # {name: JointEffort}, in first-seen order
    survey.topics["/audio/audio_info"].audio_format   # AudioFormat of the last AudioInfo

Per topic, over all bags: the message type, the message count, the rate (Hz: the message count
weighted mean of :func:`ikt_ros.io.inspect.inspect_bag`'s per-bag rates, which come from the
header stamps when the type has a header) and the problems ``inspect_bag`` found. For
``JointState`` topics, per joint name: how many messages carried it, how many of those had a
finite effort, and the effort's mean and standard deviation (the unit of the robot's driver:
N m, A, ...). For ``AudioInfo`` topics the format of the last message. Topic names are kept as
the first bag spells them; a topic spelled with and without the leading ``/`` in two bags is
one topic.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ikt_ros.errors import MessageError
from ikt_ros.io.bags import BagReader, PathLike
from ikt_ros.io.convert import audio_format_from_msg
from ikt_ros.io.inspect import inspect_bag
from ikt_ros.records import AudioFormat

__all__ = ["BagSurvey", "JointEffort", "TopicSurvey", "survey_bags"]

JOINT_STATE = "sensor_msgs/msg/JointState"
AUDIO_INFO = "audio_common_msgs/msg/AudioInfo"


@dataclass
class JointEffort:
    """Effort statistics of one joint over every message that named it (driver units)."""

    messages: int = 0
    finite: int = 0
    total: float = 0.0
    total_sq: float = 0.0

    def add(self, value: float | None) -> None:
        """Count one message naming the joint; ``value`` is its effort (None: not given)."""
        self.messages += 1
        if value is not None and math.isfinite(value):
            self.finite += 1
            self.total += value
            self.total_sq += value * value

    @property
    def mean(self) -> float:
        """Mean effort (NaN without a finite value)."""
        return self.total / self.finite if self.finite else math.nan

    @property
    def std(self) -> float:
        """Population standard deviation of the effort (NaN without a finite value)."""
        if not self.finite:
            return math.nan
        var = self.total_sq / self.finite - self.mean**2
        return math.sqrt(max(var, 0.0))


@dataclass
class TopicSurvey:
    """One topic over all bags; ``bags`` lists the bags it is in."""

    topic: str
    msgtype: str
    count: int = 0
    rate_hz: float | None = None
    bags: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    joints: dict[str, JointEffort] = field(default_factory=dict)
    audio_format: AudioFormat | None = None
    _rate_weight: int = 0

    def add_rate(self, rate_hz: float | None, count: int) -> None:
        """Fold one bag's rate into the count-weighted mean."""
        if rate_hz is None or count <= 0:
            return
        total = (self.rate_hz or 0.0) * self._rate_weight + rate_hz * count
        self._rate_weight += count
        self.rate_hz = total / self._rate_weight


@dataclass
class BagSurvey:
    """Every topic of the surveyed bags, keyed by name as first spelled."""

    bags: list[str]
    topics: dict[str, TopicSurvey] = field(default_factory=dict)
    duration_s: float = 0.0

    def of_type(self, *msgtypes: str) -> list[TopicSurvey]:
        """The topics of any of ``msgtypes``, most messages first (then by name)."""
        found = [t for t in self.topics.values() if t.msgtype in msgtypes]
        return sorted(found, key=lambda t: (-t.count, t.topic))

    def find(self, name: str) -> TopicSurvey | None:
        """The topic called ``name``, with or without the leading ``/``."""
        for topic in self.topics.values():
            if topic.topic.lstrip("/") == name.lstrip("/"):
                return topic
        return None


def _key(survey: BagSurvey, topic: str) -> str:
    existing = survey.find(topic)
    return existing.topic if existing is not None else topic


def survey_bags(paths: Sequence[PathLike], *, recover: bool = False) -> BagSurvey:
    """Survey ``paths`` (any bag format :class:`~ikt_ros.io.bags.BagReader` reads).

    One :func:`~ikt_ros.io.inspect.inspect_bag` pass per bag (counts, rates, problems), then one
    pass over its ``JointState`` and ``AudioInfo`` topics (names, efforts, audio format).
    :raises BagError: a bag that cannot be opened; ``DataLossError`` for a damaged one unless
        ``recover``.
    """
    survey = BagSurvey(bags=[str(p) for p in paths])
    for path in paths:
        report = inspect_bag(path, recover=recover)
        survey.duration_s += report.duration_s
        for entry in report.topics:
            key = _key(survey, entry.topic)
            topic = survey.topics.setdefault(key, TopicSurvey(key, entry.msgtype))
            if topic.msgtype != entry.msgtype:
                topic.problems.append(f"{path}: recorded as {entry.msgtype}, not {topic.msgtype}")
                continue
            topic.count += entry.count
            topic.add_rate(entry.rate_hz, entry.count)
            topic.bags.append(str(path))
            topic.problems.extend(f"{path}: {p}" for p in entry.problems)
        _read_details(Path(path), survey, recover)
    return survey


def _read_details(path: Path, survey: BagSurvey, recover: bool) -> None:
    wanted = [t.topic for t in survey.of_type(JOINT_STATE, AUDIO_INFO)]
    if not wanted:
        return
    with BagReader(path, recover=recover) as bag:
        for message in bag.messages(wanted, on_error="skip"):
            topic = survey.topics[_key(survey, message.topic)]
            if message.msgtype == JOINT_STATE:
                _add_joint_state(topic, message.msg)
            elif message.msgtype == AUDIO_INFO:
                try:
                    topic.audio_format = audio_format_from_msg(message.msg)
                except MessageError as err:
                    topic.problems.append(f"{path}: {err}")


def _add_joint_state(topic: TopicSurvey, msg: object) -> None:
    names = getattr(msg, "name", None)
    raw = getattr(msg, "effort", None)
    if names is None:
        return
    effort = [] if raw is None else list(raw)
    for i, name in enumerate(names):
        value = float(effort[i]) if i < len(effort) else None
        topic.joints.setdefault(str(name), JointEffort()).add(value)
