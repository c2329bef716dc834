"""Trial -> TrialFeatures facade (ikt_ros.features.extractor)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from ikt_ros.config import FeatureConfig, load_profile
from ikt_ros.errors import FeatureError
from ikt_ros.features.audio import audio_features
from ikt_ros.features.extractor import (
    extract_features,
    extract_modality,
    extract_trial,
    skipped_modalities,
)
from ikt_ros.features.haptic import haptic_features
from ikt_ros.records import Trial

NS = 1_000_000_000


def make_trial(
    *, seconds: float = 3.0, joints: int = 6, audio_hz: int = 16000, haptic_hz: float = 125.0,
    seed: int = 0, missing: tuple[str, ...] = (),
) -> Trial:
    rng = np.random.default_rng(seed)
    start = 5 * NS
    end = start + int(seconds * NS)
    t_haptic = np.arange(start, end, int(NS / haptic_hz), dtype=np.int64)
    effort = rng.normal(size=(len(t_haptic), joints))
    force = rng.normal(size=(len(t_haptic), 3)) * 20
    audio = (0.1 * rng.normal(size=int(seconds * audio_hz))).astype(np.float32)
    empty_t = np.empty(0, dtype=np.int64)
    return Trial(
        robot="ur5", behavior="shake", object_label="red-rice-100g", trial=2,
        start_ns=start, end_ns=end,
        effort_t_ns=empty_t if "effort" in missing else t_haptic,
        effort=np.empty((0, joints)) if "effort" in missing else effort,
        force_t_ns=empty_t if "force" in missing else t_haptic,
        force=np.empty((0, 3)) if "force" in missing else force,
        audio=np.empty(0, np.float32) if "audio" in missing else audio,
        audio_rate_hz=0 if "audio" in missing else audio_hz, audio_t_ns=start, missing=missing,
    )


@pytest.fixture(scope="module")
def config() -> FeatureConfig:
    return load_profile("ur5").features


def test_all_modalities(config: FeatureConfig) -> None:
    trial = make_trial()
    out = extract_features(trial, config)
    assert (out.robot, out.behavior, out.object_label, out.trial) == (
        "ur5", "shake", "red-rice-100g", 2)
    assert (out.start_ns, out.end_ns) == (trial.start_ns, trial.end_ns)
    assert {m: v.shape for m, v in out.features.items()} == {
        "audio": (100,), "effort": (60,), "force": (30,)}
    assert all(v.dtype == np.float64 and not v.flags.writeable for v in out.features.values())
    np.testing.assert_array_equal(out.features["audio"], audio_features(trial.audio, sr=16000))
    np.testing.assert_array_equal(
        out.features["effort"],
        haptic_features(trial.effort, trial.effort_t_ns, start_ns=trial.start_ns,
                        end_ns=trial.end_ns),
    )
    assert config.dims() == {m: v.size for m, v in out.features.items()}


def test_missing_modalities_are_skipped_and_named(config: FeatureConfig) -> None:
    trial = make_trial(missing=("audio", "force"))
    out = extract_features(trial, config)
    assert set(out.features) == {"effort"}
    assert skipped_modalities(trial) == ("audio", "force")
    result = extract_trial(trial, config)
    assert set(result.features.features) == {"effort"}
    assert result.skipped == {"audio": "missing from trial", "force": "missing from trial"}


def test_audio_is_resampled_to_the_configured_rate(config: FeatureConfig) -> None:
    trial = make_trial(audio_hz=44100)
    out = extract_features(trial, config, modalities=("audio",))
    expected = audio_features(trial.audio, sr=44100, target_sr=16000)
    np.testing.assert_array_equal(out.features["audio"], expected)


def test_bad_modality_raises_or_is_recorded(config: FeatureConfig) -> None:
    trial = make_trial(joints=7)  # a Baxter trial against the UR5 configuration
    with pytest.raises(FeatureError, match=r"trial ur5/shake/red-rice-100g/2, effort: expected"):
        extract_features(trial, config)
    result = extract_trial(trial, config)
    assert set(result.features.features) == {"audio", "force"}
    assert "expected shape (n, 6)" in result.skipped["effort"]
    with pytest.raises(FeatureError, match="unknown modality"):
        extract_modality(trial, "vision", config)


def test_baxter_profile_gives_70_effort_values() -> None:
    config = load_profile("baxter").features
    out = extract_features(make_trial(joints=7, haptic_hz=100.0), config)
    assert out.features["effort"].shape == (70,)


def test_speed_of_a_three_second_trial(config: FeatureConfig) -> None:
    trial = make_trial()
    extract_features(trial, config)  # warm caches (mel filter bank, librosa import)
    times = []
    for _ in range(30):
        t0 = time.process_time()  # CPU time: robust to a busy machine, counts any extra thread
        extract_features(trial, config)
        times.append(time.process_time() - t0)
    assert float(np.median(times)) < 0.020  # the budget; measured about 1.5 ms
