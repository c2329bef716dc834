"""Frozen, typed records passed between the pipeline stages.

Units are in the names: ``t_ns`` is a time stamp in integer nanoseconds of the sensor clock
(the message header stamp), ``rate_hz`` a rate in hertz. Arrays are numpy arrays; their shapes
are stated per field. Records never hold ROS messages: converting messages to records is the job
of :mod:`ikt_ros.io.convert`.
"""

from __future__ import annotations

import enum
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from ikt_ros.errors import ConfigError

FloatArray = npt.NDArray[np.floating]
F32Array = npt.NDArray[np.float32]
F64Array = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.integer]

BEHAVIORS: tuple[str, ...] = ("grasp", "pick", "hold", "shake", "lower", "drop", "push")
"""The seven interactive behaviors, in the paper's order (``look`` is visual and unused)."""

OBJECT_LABEL = re.compile(r"[a-z0-9_]+-[a-z0-9_]+-[0-9]+g")
"""An object label: ``color-content-weight`` (``blue-rice-100g``), lower case, digits and ``_``;
the one rule for labels from bag events, trial tables, datasets and training (issue 13, class
12). An empty label is an unlabeled trial."""


def label_problem(behavior: str, object_label: str,
                  behaviors: Sequence[str] = BEHAVIORS) -> str | None:
    """Why a trial's behavior or object label is unusable, or None when both are fine."""
    if behavior not in behaviors:
        return (f"unknown behavior {behavior[:60]!r} (expected one of "
                f"{', '.join(behaviors)})")
    if object_label and not OBJECT_LABEL.fullmatch(object_label):
        return (f"object label {object_label[:60]!r} is not 'color-content-weight' (lower-case "
                "letters, digits and '_', e.g. 'blue-rice-100g')")
    return None


MODALITIES: tuple[str, ...] = ("audio", "effort", "force")
"""The three non-visual modalities, in the paper's order."""


@dataclass(frozen=True, order=True)
class Context:
    """One behavior performed while sensing one modality, e.g. ``shake-audio``."""

    behavior: str
    modality: str

    @property
    def key(self) -> str:
        """The ``<behavior>-<modality>`` name used in files, JSON and on the command line."""
        return f"{self.behavior}-{self.modality}"

    @classmethod
    def parse(cls, text: str) -> Context:
        """Parse ``<behavior>-<modality>``; raises :class:`ConfigError` on anything else."""
        behavior, sep, modality = text.strip().rpartition("-")
        if not sep or not behavior or not modality:
            raise ConfigError(
                f"context {text!r}: expected '<behavior>-<modality>', e.g. 'shake-audio'"
            )
        return cls(behavior, modality)

    def __str__(self) -> str:
        return self.key


def all_contexts() -> tuple[Context, ...]:
    """The 21 contexts (7 behaviors x 3 modalities) in behavior-major order."""
    return tuple(Context(b, m) for b in BEHAVIORS for m in MODALITIES)


class EventPhase(enum.IntEnum):
    """Phase of a behavior event; values match ``ikt_ros_msgs/BehaviorEvent``."""

    START = 0
    END = 1
    ABORT = 2


@dataclass(frozen=True)
class BehaviorEventRecord:
    """A robot starts, ends or aborts one behavior on one object.

    ``object_label`` may be empty for an unlabeled run; ``trial`` is the trial index (>= 0).
    ``object_id`` is the object-instance key of the exploration session (what the robot's own
    code calls the object in front of it, never the ground-truth label); empty on events
    recorded before the field existed.
    """

    t_ns: int
    robot: str
    behavior: str
    object_label: str
    trial: int
    phase: EventPhase
    object_id: str = ""


@dataclass(frozen=True)
class JointSample:
    """One joint state message, reordered to the robot profile's joint order.

    ``effort``, ``position``, ``velocity``: shape ``(J,)`` float64, NaN where the message did not
    provide a value for that joint (see :mod:`ikt_ros.io.convert` for the rules).
    """

    t_ns: int
    position: F64Array
    velocity: F64Array
    effort: F64Array


@dataclass(frozen=True)
class WrenchSample:
    """One end-effector wrench: ``force`` (N) and ``torque`` (N m), each shape ``(3,)`` float64."""

    t_ns: int
    force: F64Array
    torque: F64Array


@dataclass(frozen=True, eq=False)
class SampleBlock:
    """Consecutive samples of one modality, in stamp order (the batch form of the samples above).

    ``modality``: ``"effort"`` (``values`` ``(n, J)``, the profile's joint order, NaN where no
    value) or ``"force"`` (``values`` ``(n, 3)``, N); ``stamps``: ``(n,)`` int64 ns,
    non-decreasing; ``t_ns``: the first stamp (for merging by stamp). A segmenter treats a block
    exactly as its samples pushed one by one.
    """

    modality: str
    stamps: npt.NDArray[np.int64]
    values: F64Array

    @property
    def t_ns(self) -> int:
        """Stamp of the first sample (ns)."""
        return int(self.stamps[0]) if self.stamps.size else 0

    def __len__(self) -> int:
        return int(self.stamps.size)


@dataclass(frozen=True)
class AudioFrames:
    """Decoded PCM audio: ``samples`` shape ``(n, channels)`` float32 in [-1, 1].

    ``t_ns`` is the stamp of the first sample.
    """

    t_ns: int
    samples: F32Array
    rate_hz: int


@dataclass(frozen=True)
class AudioRun:
    """Consecutive audio chunks of one stream, in stamp order (the batch form of
    :class:`AudioFrames`): a segmenter treats a run exactly as its chunks pushed one by one
    (each chunk stays a chunk: counts, duplicates and the audio timeline are per chunk).
    ``t_ns``: the first chunk's stamp (for merging by stamp)."""

    frames: tuple[AudioFrames, ...]

    @property
    def t_ns(self) -> int:
        """Stamp of the first chunk (ns)."""
        return int(self.frames[0].t_ns) if self.frames else 0

    def __len__(self) -> int:
        return len(self.frames)


@dataclass(frozen=True)
class AudioFormat:
    """What an ``audio_common_msgs/AudioInfo`` message says about the audio stream."""

    channels: int
    rate_hz: int
    sample_format: str
    coding_format: str
    bitrate: int = 0


@dataclass(frozen=True)
class StreamGap:
    """A stretch ``[start_ns, end_ns)`` inside a trial without samples of one modality.

    Reported by :mod:`ikt_ros.segmentation` when consecutive samples (or the trial's START / END
    and the first / last sample) are further apart than its gap threshold.
    """

    modality: str
    start_ns: int
    end_ns: int

    @property
    def duration_s(self) -> float:
        """Length of the gap in seconds."""
        return (self.end_ns - self.start_ns) / 1e9


@dataclass(frozen=True)
class Trial:
    """The raw streams of one behavior trial, cut between its START and END stamps.

    ``effort``: ``(T, J)`` float64 joint efforts at stamps ``effort_t_ns`` ``(T,)``;
    ``force``: ``(F, 3)`` float64 at ``force_t_ns`` ``(F,)``;
    ``audio``: ``(S,)`` float32 mono samples at ``audio_rate_hz`` starting at ``audio_t_ns``.
    A modality that was not recorded has zero rows; ``missing`` names such modalities.
    ``gaps`` lists stretches without samples longer than the segmenter's gap threshold.
    ``object_id``: the object-instance key the behavior events carried (empty: none).
    """

    robot: str
    behavior: str
    object_label: str
    trial: int
    start_ns: int
    end_ns: int
    effort_t_ns: npt.NDArray[np.int64]
    effort: F64Array
    force_t_ns: npt.NDArray[np.int64]
    force: F64Array
    audio: F32Array
    audio_rate_hz: int
    audio_t_ns: int
    missing: tuple[str, ...] = ()
    gaps: tuple[StreamGap, ...] = ()
    object_id: str = ""

    @property
    def duration_s(self) -> float:
        """Length of the trial in seconds (END stamp minus START stamp)."""
        return (self.end_ns - self.start_ns) / 1e9


@dataclass(frozen=True)
class TrialFeatures:
    """The feature vectors of one trial: ``features[modality]`` has shape ``(D,)``.

    ``object_id``: the object-instance key of the trial's exploration session (empty: none).
    """

    robot: str
    behavior: str
    object_label: str
    trial: int
    start_ns: int
    end_ns: int
    features: Mapping[str, F64Array] = field(default_factory=dict)
    object_id: str = ""


@dataclass(frozen=True)
class PropertyEstimate:
    """The recognised class of one property with its probability and the full distribution."""

    label: str
    probability: float
    classes: tuple[str, ...]
    probabilities: tuple[float, ...]
    low_confidence: bool = False


@dataclass(frozen=True)
class Prediction:
    """Property estimates for one trial (keys: ``weight``, ``content``, ``object``)."""

    robot: str
    behavior: str
    trial: int
    object_label: str
    stamp_ns: int
    contexts: tuple[str, ...]
    properties: Mapping[str, PropertyEstimate]
