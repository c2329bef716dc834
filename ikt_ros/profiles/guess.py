"""Bag survey -> the choices of a new robot profile, each with the reason it was made.

:func:`guess_profile` picks, from a :class:`~ikt_ros.profiles.survey.BagSurvey`:

- **joint_states**: among the ``JointState`` topics, the one with the most *arm joints* (then
  the most messages); the others are listed as alternatives.
- **joints**: the arm joints of that topic, in the order the bags list them. A joint is an arm
  joint when its effort varies -- standard deviation above :data:`EFFORT_VARIES` times the
  largest one of the topic -- and its name does not say it belongs to a base, head or hand
  (:data:`NOT_ARM`). Every other joint is kept with the reason it was left out, so the profile
  can list it commented out. If no joint qualifies, every joint with a finite effort is taken.
- **wrench**, **audio**, **audio_info**, **events**: the topic of that type with the most
  messages (alternatives listed); a stream the bags lack is off (``""``), except ``events``,
  which defaults to ``/ikt/behavior_events`` (the behavior script publishes it).
- **rates**: the measured joint state and wrench rates; the audio rate is the AudioInfo's
  sample rate.
- **features**: the audio sample rate of the AudioInfo (else 16 kHz), an FFT window of about
  :data:`FFT_WINDOW_S` (a power of two; 1024 at 16 kHz, as in the paper) with half-window hops,
  ``haptic.n_time_bins`` 10 (the paper's), and ``max_trial_s`` long enough for
  :data:`SAMPLES_PER_BIN` samples per temporal bin at the slowest haptic rate (at least 30 s).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

from ikt_ros.config import TopicConfig
from ikt_ros.profiles.survey import BagSurvey, TopicSurvey
from ikt_ros.records import AudioFormat

__all__ = [
    "EFFORT_VARIES",
    "NOT_ARM",
    "STREAM_TYPES",
    "JointChoice",
    "ProfileGuess",
    "StreamChoice",
    "guess_profile",
]

EFFORT_VARIES = 0.01
"""A joint's effort varies when its standard deviation exceeds this fraction of the largest."""

NOT_ARM = re.compile(r"wheel|caster|head|gripper|finger|camera|laser|bellows", re.IGNORECASE)
"""Joint names that are not arm joints (base, head, hand, sensors), whatever their effort."""

FFT_WINDOW_S = 0.064
"""Audio FFT window length aimed at (s): 1024 samples at 16 kHz."""

HAPTIC_BINS = 10
"""Temporal bins of the effort and force features (METHOD.md)."""

SAMPLES_PER_BIN = 3
"""Samples per temporal bin a longest trial must allow at the slowest haptic rate."""

DEFAULT_AUDIO_RATE_HZ = 16000
DEFAULT_MAX_TRIAL_S = 30.0

STREAM_TYPES: dict[str, tuple[str, ...]] = {
    "joint_states": ("sensor_msgs/msg/JointState",),
    "wrench": ("geometry_msgs/msg/WrenchStamped",),
    "audio": ("audio_common_msgs/msg/AudioDataStamped", "audio_common_msgs/msg/AudioData"),
    "audio_info": ("audio_common_msgs/msg/AudioInfo",),
    "events": ("ikt_ros_msgs/msg/BehaviorEvent",),
}
"""Message types a profile's stream accepts (as :data:`ikt_ros.extract_stream.MSG_TYPES`)."""


@dataclass(frozen=True)
class StreamChoice:
    """The topic chosen for one stream ('' = off), why, and the other candidates."""

    key: str
    topic: str
    reason: str
    alternatives: tuple[str, ...] = ()


@dataclass(frozen=True)
class JointChoice:
    """One joint of the chosen JointState topic: taken into the features or not, and why."""

    name: str
    arm: bool
    reason: str


@dataclass
class ProfileGuess:
    """Everything ``ikt profile init`` writes; ``notes`` are remarks for the user."""

    name: str
    streams: dict[str, StreamChoice]
    joints: list[JointChoice]
    rates_hz: dict[str, float]
    audio_format: AudioFormat | None
    sample_rate_hz: int
    n_fft: int
    hop_length: int
    max_trial_s: float
    notes: list[str] = field(default_factory=list)

    @property
    def arm_joints(self) -> list[str]:
        """Names of the joints taken into the effort features, in order."""
        return [j.name for j in self.joints if j.arm]


def _pick(survey: BagSurvey, key: str) -> tuple[TopicSurvey | None, list[TopicSurvey]]:
    found = survey.of_type(*STREAM_TYPES[key])
    return (found[0] if found else None), found[1:]


def _effort_text(std: float) -> str:
    return "no finite effort" if math.isnan(std) else f"effort std {std:.3g}"


def choose_joints(topic: TopicSurvey) -> list[JointChoice]:
    """Arm joints of one JointState topic (see the module docstring), every joint listed."""
    stds = {name: stats.std for name, stats in topic.joints.items()}
    finite = [s for s in stds.values() if not math.isnan(s)]
    largest = max(finite, default=0.0)
    threshold = EFFORT_VARIES * largest
    choices = []
    for name, std in stds.items():
        effort = _effort_text(std)
        if math.isnan(std):
            choices.append(JointChoice(name, False, f"{effort} in the bags"))
        elif NOT_ARM.search(name):
            choices.append(JointChoice(name, False, f"{effort}, but the name says base, head "
                                                    "or hand"))
        elif std <= threshold or largest == 0.0:
            choices.append(JointChoice(name, False, f"{effort}: does not vary (at most "
                                                    f"{EFFORT_VARIES:.0%} of the largest)"))
        else:
            choices.append(JointChoice(name, True, f"{effort}"))
    if not any(c.arm for c in choices):
        choices = [JointChoice(c.name, not math.isnan(stds[c.name]),
                               f"{c.reason}; taken: no joint looked like an arm joint")
                   for c in choices]
    return choices


def _stream(key: str, chosen: TopicSurvey | None, others: list[TopicSurvey],
            what: str) -> StreamChoice:
    alternatives = tuple(t.topic for t in others)
    if chosen is None:
        return StreamChoice(key, "", f"no {what} topic in the bags: off")
    reason = f"{chosen.msgtype}, {chosen.count} messages"
    if chosen.rate_hz is not None:
        reason += f", {chosen.rate_hz:.4g} Hz"
    if alternatives:
        reason += f"; the most messages of {1 + len(alternatives)} such topics"
    return StreamChoice(key, chosen.topic, reason, alternatives)


def _fft_size(rate_hz: int) -> int:
    return int(2 ** round(math.log2(max(rate_hz * FFT_WINDOW_S, 16.0))))


def guess_profile(survey: BagSurvey, name: str) -> ProfileGuess:
    """The profile choices for ``survey`` (see the module docstring)."""
    notes: list[str] = []
    joint_topics = survey.of_type(*STREAM_TYPES["joint_states"])
    joint_topics.sort(key=lambda t: (-sum(c.arm for c in choose_joints(t)), -t.count, t.topic))
    js = joint_topics[0] if joint_topics else None
    streams = {"joint_states": _stream("joint_states", js, joint_topics[1:], "JointState")}
    for key, what in (("wrench", "WrenchStamped"), ("audio", "audio"),
                      ("audio_info", "AudioInfo")):
        chosen, others = _pick(survey, key)
        streams[key] = _stream(key, chosen, others, what)
    chosen, others = _pick(survey, "events")
    streams["events"] = _stream("events", chosen, others, "BehaviorEvent")
    if chosen is None:
        default = TopicConfig().events
        streams["events"] = StreamChoice(
            "events", default, "no BehaviorEvent topic in the bags: the default, where "
            "ikt_ros.rig.behavior_events publishes (or extract with --trials TABLE.csv)")
    joints = choose_joints(js) if js is not None else []
    if js is not None and not any(j.arm for j in joints):
        streams["joint_states"] = StreamChoice(
            "joint_states", "", f"{js.topic} carries no finite effort: off",
            tuple(t.topic for t in joint_topics))
        joints = []
    rates: dict[str, float] = {}
    for key in ("joint_states", "wrench"):
        topic = survey.find(streams[key].topic) if streams[key].topic else None
        if topic is not None and topic.rate_hz is not None:
            rates[key] = float(f"{topic.rate_hz:.4g}")
    info = survey.find(streams["audio_info"].topic) if streams["audio_info"].topic else None
    fmt = info.audio_format if info is not None else None
    if fmt is not None:
        rates["audio"] = float(fmt.rate_hz)
    elif streams["audio"].topic:
        notes.append(f"{streams['audio'].topic}: no AudioInfo in the bags: audio is decoded "
                     f"as mono S16LE at {DEFAULT_AUDIO_RATE_HZ} Hz unless rates_hz.audio says "
                     "otherwise")
    sample_rate = fmt.rate_hz if fmt is not None and fmt.rate_hz > 0 else DEFAULT_AUDIO_RATE_HZ
    n_fft = _fft_size(sample_rate)
    haptic = [r for k, r in rates.items() if k in ("joint_states", "wrench") and r > 0]
    max_trial = DEFAULT_MAX_TRIAL_S
    if haptic:
        needed = SAMPLES_PER_BIN * HAPTIC_BINS / min(haptic)
        max_trial = max(DEFAULT_MAX_TRIAL_S, 10.0 * math.ceil(needed / 10.0))
    if not any(streams[k].topic for k in ("joint_states", "wrench", "audio")):
        notes.append("the bags hold no JointState, WrenchStamped or audio topic: nothing to "
                     "extract features from")
    return ProfileGuess(
        name=name, streams=streams, joints=joints, rates_hz=rates, audio_format=fmt,
        sample_rate_hz=sample_rate, n_fft=n_fft, hop_length=n_fft // 2, max_trial_s=max_trial,
        notes=notes,
    )
