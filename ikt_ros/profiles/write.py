"""A :class:`~ikt_ros.profiles.guess.ProfileGuess` -> robot profile YAML text, commented.

The text has today's schema (``robot``, ``topics``, ``rates_hz``, ``max_trial_s``,
``features``, as ``config/ur5.yaml``); every value taken from the bags carries a comment with
its evidence, and every choice that is a guess says ``guess:``. Joints left out of the features
are listed commented out, with the reason, so that taking one in is deleting a ``#``.
"""

from __future__ import annotations

import json

from ikt_ros.config import AudioFeatureConfig
from ikt_ros.profiles.guess import HAPTIC_BINS, ProfileGuess
from ikt_ros.profiles.survey import BagSurvey

__all__ = ["profile_text"]

_STREAM_ORDER = ("joint_states", "wrench", "audio", "audio_info", "events")


def _q(text: str) -> str:
    """A YAML double-quoted scalar (JSON strings are valid YAML)."""
    return json.dumps(text)


def profile_text(guess: ProfileGuess, survey: BagSurvey, *, named: bool) -> str:
    """The profile YAML for ``guess``; ``named``: the robot name came from ``--name``."""
    lines = [f"# Robot profile {guess.name!r}, written by 'ikt profile init' from:"]
    for bag in survey.bags:
        lines.append(f"#   {bag}")
    lines += [
        "# Values read from the bags say where they come from; 'guess:' marks a choice to review.",
        "# Check it against your bags:  ikt profile check THIS.yaml BAG...",
    ]
    lines += [f"# note: {n}" for n in guess.notes]
    origin = "from --name" if named else "guess: from the first bag's name (use --name)"
    lines.append(f"robot: {_q(guess.name)}  # {origin}")
    lines.append("topics:")
    for key in _STREAM_ORDER:
        choice = guess.streams[key]
        guessed = "guess: " if choice.alternatives else ""
        lines.append(f"  {key}: {_q(choice.topic)}  # {guessed}{choice.reason}")
        for other in choice.alternatives:
            lines.append(f"  # {key}: {_q(other)}  # also in the bags")
    lines.append("rates_hz:")
    for key, rate in guess.rates_hz.items():
        source = ("AudioInfo sample_rate" if key == "audio"
                  else "measured: 1 / median period of the header stamps")
        lines.append(f"  {key}: {rate!r}  # {source}")
    if not guess.rates_hz:
        lines[-1] = "rates_hz: {}  # no sensor stream with a measurable rate in the bags"
    lines.append(f"max_trial_s: {guess.max_trial_s!r}  # guess: the longest trial accepted; "
                 "enough for a few samples per temporal bin at the slowest rate")
    lines += ["features:", *_joint_lines(guess), *_audio_lines(guess)]
    lines += ["  haptic:", f"    n_time_bins: {HAPTIC_BINS}  # the paper's temporal bins",
              "  force_axes: [x, y, z]"]
    return "\n".join(lines) + "\n"


def _joint_lines(guess: ProfileGuess) -> list[str]:
    if not guess.joints:
        return [
            "  # No JointState topic in the bags. The schema needs one joint name: this",
            "  # placeholder gives no effort features; list your arm's joints once you record",
            "  # joint states.",
            "  joints: [\"no_joint_states\"]",
        ]
    taken = len(guess.arm_joints)
    lines = [f"  # guess: {taken} arm joint(s) of {len(guess.joints)}: a joint is taken when its "
             "effort varies",
             "  # and its name is not a base, head or hand joint; the others are commented out.",
             "  joints:"]
    for joint in guess.joints:
        mark = "" if joint.arm else "# "
        lines.append(f"    {mark}- {_q(joint.name)}  # {joint.reason}")
    return lines


def _audio_lines(guess: ProfileGuess) -> list[str]:
    defaults = AudioFeatureConfig()
    fmt = guess.audio_format
    if fmt is not None:
        rate_note = (f"AudioInfo: {fmt.channels} channel(s) {fmt.sample_format} "
                     f"({fmt.coding_format or 'pcm'}) at {fmt.rate_hz} Hz")
    elif guess.streams["audio"].topic:
        rate_note = "guess: no AudioInfo in the bags"
    else:
        rate_note = "no audio in the bags: not used"
    return [
        "  audio:",
        f"    sample_rate_hz: {guess.sample_rate_hz}  # {rate_note}",
        f"    n_fft: {guess.n_fft}  # guess: a window of about 64 ms (the paper: 1024 at 16 kHz)",
        f"    hop_length: {guess.hop_length}  # half the window",
        f"    n_mels: {defaults.n_mels}",
        f"    n_time_bins: {defaults.n_time_bins}",
        f"    n_freq_bins: {defaults.n_freq_bins}",
        f"    top_db: {defaults.top_db!r}",
    ]
