"""Trial -> feature vectors: the one place that maps a :class:`FeatureConfig` onto the functions.

:func:`extract_features` computes every modality the trial has and *skips* a modality that is
missing (named in ``Trial.missing`` or with zero samples): ``TrialFeatures.features`` then lacks
that key, and :func:`skipped_modalities` / :func:`extract_trial` name it so a caller can count it.
A modality that is present but cannot be turned into features (wrong joint count, a channel with no
finite value, non-finite audio) raises :class:`FeatureError` naming the trial and the modality from
:func:`extract_features`; :func:`extract_trial` records it as skipped instead, with the reason.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

import numpy as np

from ikt_ros.config import FeatureConfig
from ikt_ros.errors import FeatureError
from ikt_ros.features.audio import audio_features
from ikt_ros.features.haptic import haptic_features
from ikt_ros.records import MODALITIES, F64Array, Trial, TrialFeatures

__all__ = [
    "ExtractionResult",
    "extract_features",
    "extract_modality",
    "extract_trial",
    "skipped_modalities",
]


@dataclass(frozen=True)
class ExtractionResult:
    """Features of one trial plus ``skipped``: modality -> why it has no feature vector."""

    features: TrialFeatures
    skipped: Mapping[str, str] = field(default_factory=dict)


def _describe(trial: Trial) -> str:
    return f"trial {trial.robot}/{trial.behavior}/{trial.object_label or '?'}/{trial.trial}"


def skipped_modalities(trial: Trial) -> tuple[str, ...]:
    """Modalities the trial has no samples of (or names in ``missing``), in MODALITIES order."""
    sizes = {"audio": trial.audio.size, "effort": len(trial.effort), "force": len(trial.force)}
    return tuple(m for m in MODALITIES if m in trial.missing or sizes[m] == 0)


def extract_modality(trial: Trial, modality: str, config: FeatureConfig) -> F64Array:
    """One modality's feature vector, shape ``(config.dims()[modality],)``.

    :raises FeatureError: unknown modality, missing data, or data that does not fit ``config``.
    """
    where = f"{_describe(trial)}, {modality}"
    try:
        if modality == "audio":
            a = config.audio
            vector = audio_features(
                trial.audio,
                sr=trial.audio_rate_hz,
                target_sr=a.sample_rate_hz,
                n_fft=a.n_fft,
                hop_length=a.hop_length,
                n_mels=a.n_mels,
                n_time_bins=a.n_time_bins,
                n_freq_bins=a.n_freq_bins,
                top_db=a.top_db,
            )
        elif modality in ("effort", "force"):
            values, stamps = (
                (trial.effort, trial.effort_t_ns)
                if modality == "effort"
                else (trial.force, trial.force_t_ns)
            )
            width = len(config.joints) if modality == "effort" else len(config.force_axes)
            if values.ndim != 2 or values.shape[1] != width:
                raise FeatureError(f"expected shape (n, {width}), got {values.shape}")
            vector = haptic_features(
                values,
                stamps,
                start_ns=trial.start_ns,
                end_ns=trial.end_ns,
                n_time_bins=config.haptic.n_time_bins,
            )
        else:
            raise FeatureError(f"unknown modality (known: {', '.join(MODALITIES)})")
    except FeatureError as err:
        raise FeatureError(f"{where}: {err}") from err
    return vector


def extract_trial(
    trial: Trial, config: FeatureConfig, *, modalities: Iterable[str] = MODALITIES
) -> ExtractionResult:
    """Features of every requested modality the trial has; never raises for a single modality.

    :returns: the :class:`TrialFeatures` and, per requested modality without a vector, the reason
        (``"missing from trial"`` or the :class:`FeatureError` message).
    """
    absent = set(skipped_modalities(trial))
    features: dict[str, F64Array] = {}
    skipped: dict[str, str] = {}
    for modality in modalities:
        if modality in absent:
            skipped[modality] = "missing from trial"
            continue
        try:
            features[modality] = extract_modality(trial, modality, config)
        except FeatureError as err:
            skipped[modality] = str(err)
    return ExtractionResult(_features(trial, features), skipped)


def extract_features(
    trial: Trial, config: FeatureConfig, *, modalities: Iterable[str] = MODALITIES
) -> TrialFeatures:
    """Feature vectors of one trial, one per modality present (``features[m]`` shape ``(D_m,)``).

    Missing modalities are skipped (absent from ``features``); see :func:`skipped_modalities`.

    :raises FeatureError: a present modality's data cannot be turned into features.
    """
    absent = set(skipped_modalities(trial))
    features = {
        m: extract_modality(trial, m, config) for m in modalities if m not in absent
    }
    return _features(trial, features)


def _features(trial: Trial, features: Mapping[str, F64Array]) -> TrialFeatures:
    vectors = {m: np.asarray(v, dtype=np.float64) for m, v in features.items()}
    for vector in vectors.values():
        vector.setflags(write=False)
    return TrialFeatures(
        robot=trial.robot,
        behavior=trial.behavior,
        object_label=trial.object_label,
        trial=trial.trial,
        start_ns=trial.start_ns,
        end_ns=trial.end_ns,
        features=vectors,
        object_id=trial.object_id,
    )
