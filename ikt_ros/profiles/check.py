"""A robot profile against bags: does every stream it names exist, with the right type and rate?

::

    result = check_profile("gizmo.yaml", ["run1.mcap"], rate_tolerance=0.2)
    print("\\n".join(result.lines())); result.ok

The schema (types, ranges, required keys) is the project's profile loader's job
(:func:`ikt_ros.config.load_profile`, which raises :class:`~ikt_ros.errors.ConfigError`); this
module adds what only the bags can tell. A **problem** is something to fix before extraction:

- a sensor stream (joint_states, wrench, audio) whose topic is in none of the bags, or is there
  with another type (the message names the topics of the right type the bags do have);
- a profile joint that the JointState topic never names, or never gives a finite effort;
- a joint state or wrench rate more than ``rate_tolerance`` away from ``rates_hz``;
- no sensor stream at all (nothing to extract).

A **note** is worth knowing but does not stop extraction: a stream that is off although the
bags have a topic of its type, a topic present in only some bags, no events topic (extract with
``--trials``), audio without AudioInfo, a joint whose effort never changes, an AudioInfo rate
that differs from ``rates_hz.audio`` or ``features.audio.sample_rate_hz`` (audio is resampled),
the bag health findings of ``ikt inspect`` on the profile's topics.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from ikt_ros.config import RobotProfile, load_profile
from ikt_ros.io.bags import PathLike
from ikt_ros.profiles.guess import STREAM_TYPES
from ikt_ros.profiles.survey import BagSurvey, survey_bags

__all__ = ["DEFAULT_RATE_TOLERANCE", "CheckResult", "check_against", "check_profile"]

DEFAULT_RATE_TOLERANCE = 0.2
"""Relative rate deviation accepted (the same default as ``ikt inspect``)."""

SENSOR_KEYS = ("joint_states", "wrench", "audio")


@dataclass
class CheckResult:
    """Problems (to fix) and notes of one profile against some bags."""

    profile: str
    bags: list[str]
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """True when there is nothing to fix."""
        return not self.problems

    def lines(self) -> list[str]:
        """Human-readable report ending in a verdict line."""
        out = [f"problem: {p}" for p in self.problems] + [f"note: {n}" for n in self.notes]
        against = f" against {len(self.bags)} bag(s)" if self.bags else ""
        if self.ok:
            out.append(f"ok: {self.profile} is a valid profile{against}")
        else:
            out.append(f"{len(self.problems)} problem(s) in {self.profile}{against}: fix "
                       "them and run 'ikt profile check' again")
        return out

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return {"profile": self.profile, "bags": self.bags, "ok": self.ok,
                "problems": self.problems, "notes": self.notes}


def check_profile(path: str, bags: Sequence[PathLike] = (), *,
                  rate_tolerance: float = DEFAULT_RATE_TOLERANCE,
                  recover: bool = False) -> CheckResult:
    """Load ``path`` with the project's loader (ConfigError on a schema error), then check it.

    Without ``bags`` only the profile itself is checked (streams on, rates given).
    """
    profile = load_profile(path)
    survey = survey_bags(bags, recover=recover) if bags else None
    return check_against(profile, survey, rate_tolerance=rate_tolerance, name=path)


def _topic(profile: RobotProfile, key: str) -> str:
    return str(getattr(profile.topics, key)).strip()


def check_against(profile: RobotProfile, survey: BagSurvey | None, *,
                  rate_tolerance: float = DEFAULT_RATE_TOLERANCE,
                  name: str = "") -> CheckResult:
    """Check a loaded profile against a bag survey (``None``: the profile alone)."""
    result = CheckResult(name or profile.source or profile.name,
                         survey.bags if survey is not None else [])
    if not any(_topic(profile, k) for k in SENSOR_KEYS):
        result.problems.append("topics: joint_states, wrench and audio are all off: nothing "
                               "to extract features from")
    for key in ("joint_states", "wrench"):
        if _topic(profile, key) and not profile.rates_hz.get(key):
            result.notes.append(f"rates_hz.{key} is not given: its rate is not checked")
    if survey is None:
        return result
    for key in STREAM_TYPES:
        _check_stream(profile, survey, key, result)
    _check_joints(profile, survey, result)
    _check_rates(profile, survey, rate_tolerance, result)
    _check_audio(profile, survey, result)
    return result


def _candidates(survey: BagSurvey, key: str) -> str:
    found = survey.of_type(*STREAM_TYPES[key])
    if not found:
        return f"the bags have no {' or '.join(STREAM_TYPES[key])} topic"
    return "the bags have it on " + ", ".join(f"{t.topic} ({t.count} messages)" for t in found)


def _check_stream(profile: RobotProfile, survey: BagSurvey, key: str,
                  result: CheckResult) -> None:
    topic = _topic(profile, key)
    expected = STREAM_TYPES[key]
    if not topic:
        found = survey.of_type(*expected)
        if found and key != "audio_info":
            result.notes.append(f"topics.{key} is off, but {_candidates(survey, key)}")
        return
    entry = survey.find(topic)
    if entry is None:
        message = f"topics.{key}: {topic} is in none of the bags; {_candidates(survey, key)}"
        if key in SENSOR_KEYS:
            fix = (f"set topics.{key} to one of them, or to \"\" to turn the stream off"
                   if survey.of_type(*expected) else f"set topics.{key}: \"\" to turn it off")
            result.problems.append(f"{message} ({fix})")
        elif key == "events":
            result.notes.append(f"{message}: extract with --trials TABLE.csv "
                                "(ikt_ros.rig writes one)")
        else:
            result.notes.append(f"{message}: audio is decoded with the profile's default format")
        return
    if entry.msgtype not in expected:
        result.problems.append(f"topics.{key}: {topic} is {entry.msgtype} in the bags, expected "
                               f"{' or '.join(expected)}; {_candidates(survey, key)}")
        return
    if len(entry.bags) < len(survey.bags):
        missing = [b for b in survey.bags if b not in entry.bags]
        result.notes.append(f"topics.{key}: {topic} is not in {', '.join(missing)}")
    result.notes.extend(f"{topic}: {p}" for p in entry.problems)


def _check_joints(profile: RobotProfile, survey: BagSurvey, result: CheckResult) -> None:
    topic = _topic(profile, "joint_states")
    entry = survey.find(topic) if topic else None
    if entry is None or entry.msgtype not in STREAM_TYPES["joint_states"]:
        return
    missing = [j for j in profile.joints if j not in entry.joints]
    if missing:
        result.problems.append(
            f"features.joints: {', '.join(missing)} never named on {topic} (it names "
            f"{', '.join(entry.joints) or 'no joint'})")
    for joint in profile.joints:
        stats = entry.joints.get(joint)
        if stats is None:
            continue
        if stats.finite == 0:
            result.problems.append(f"features.joints: {joint} never has a finite effort on "
                                   f"{topic}: it would give no effort features")
        elif stats.std == 0.0:
            result.notes.append(f"features.joints: the effort of {joint} never changes on "
                                f"{topic} ({stats.mean:.4g}): it carries no information")


def _check_rates(profile: RobotProfile, survey: BagSurvey, tolerance: float,
                 result: CheckResult) -> None:
    for key in ("joint_states", "wrench"):
        topic = _topic(profile, key)
        nominal = profile.rates_hz.get(key)
        entry = survey.find(topic) if topic else None
        if (entry is None or entry.msgtype not in STREAM_TYPES[key] or entry.rate_hz is None
                or not nominal):
            continue
        if abs(entry.rate_hz - nominal) > tolerance * nominal:
            result.problems.append(
                f"rates_hz.{key}: {nominal:g} Hz, but {topic} runs at {entry.rate_hz:.4g} Hz "
                f"(more than {tolerance:.0%} off): set rates_hz.{key}: {entry.rate_hz:.4g}")


def _check_audio(profile: RobotProfile, survey: BagSurvey, result: CheckResult) -> None:
    audio, info_topic = _topic(profile, "audio"), _topic(profile, "audio_info")
    if not audio or survey.find(audio) is None:
        return
    info = survey.find(info_topic) if info_topic else None
    fmt = info.audio_format if info is not None else None
    if fmt is None:
        result.notes.append(f"{audio}: no AudioInfo read: audio is decoded as mono S16LE at "
                            f"rates_hz.audio ({profile.rates_hz.get('audio', 'not given')})")
        return
    nominal = profile.rates_hz.get("audio")
    if nominal and not math.isclose(nominal, fmt.rate_hz):
        result.notes.append(f"rates_hz.audio {nominal:g} Hz, but the AudioInfo on {info_topic} "
                            f"says {fmt.rate_hz} Hz (the AudioInfo is used)")
    feature_rate = profile.features.audio.sample_rate_hz
    if fmt.rate_hz != feature_rate:
        result.notes.append(f"features.audio.sample_rate_hz {feature_rate}: audio at "
                            f"{fmt.rate_hz} Hz is resampled before its features")
