"""Log-mel spectro-temporal histogram (ikt_ros.features.audio)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ikt_ros.errors import FeatureError
from ikt_ros.features.audio import (
    audio_features,
    bin_edges,
    log_mel_spectrogram,
    mel_filter_bank,
    power_spectrogram,
    power_to_db,
    resample,
    spectro_temporal_histogram,
)

SR = 16000


def tone(freq_hz: float, seconds: float, sr: int = SR, amplitude: float = 0.5) -> np.ndarray:
    t = np.arange(int(seconds * sr)) / sr
    return (amplitude * np.sin(2 * np.pi * freq_hz * t)).astype(np.float32)


def test_histogram_hand_computed_2x2() -> None:
    # Frequency rows, time columns.
    S = np.arange(16, dtype=float).reshape(4, 4)
    out = spectro_temporal_histogram(S, n_time_bins=2, n_freq_bins=2)
    # t0 = cols 0-1, t1 = cols 2-3; f0 = rows 0-1, f1 = rows 2-3.
    # (t0,f0) mean(0,1,4,5)=2.5  (t0,f1) mean(8,9,12,13)=10.5
    # (t1,f0) mean(2,3,6,7)=4.5  (t1,f1) mean(10,11,14,15)=12.5; flattened time-major.
    np.testing.assert_array_equal(out, [2.5, 10.5, 4.5, 12.5])


def test_histogram_uneven_bins() -> None:
    # 5 frames into 2 bins: cuts at 0, 2, 5 -> frames {0,1} and {2,3,4}.
    S = np.array([[0.0, 2.0, 3.0, 6.0, 9.0]])
    np.testing.assert_array_equal(
        spectro_temporal_histogram(S, n_time_bins=2, n_freq_bins=1), [1.0, 6.0]
    )


def test_histogram_repeats_frames_when_there_are_fewer_frames_than_bins() -> None:
    S = np.array([[1.0], [3.0]])  # one frame, two mel bands
    out = spectro_temporal_histogram(S, n_time_bins=3, n_freq_bins=2)
    np.testing.assert_array_equal(out, [1.0, 3.0, 1.0, 3.0, 1.0, 3.0])
    starts, stops = bin_edges(3, 5)  # bins start at frames 0,0,1,1,2, each holds one frame
    np.testing.assert_array_equal(starts, [0, 0, 1, 1, 2])
    np.testing.assert_array_equal(stops, [1, 1, 2, 2, 3])


def test_power_to_db_hand_computed() -> None:
    S = np.array([1.0, 10.0, 1e-12])
    np.testing.assert_allclose(power_to_db(S, top_db=None), [0.0, 10.0, -100.0])  # amin floor
    np.testing.assert_allclose(power_to_db(S, top_db=80.0), [0.0, 10.0, -70.0])  # max - 80
    np.testing.assert_allclose(power_to_db(S, ref=10.0, top_db=None), [-10.0, 0.0, -110.0])


@pytest.mark.parametrize("n", [1, 100, 1024, 1500, 16000])
def test_matches_librosa(n: int) -> None:
    librosa = pytest.importorskip("librosa")
    y = np.random.default_rng(n).normal(scale=0.1, size=n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # librosa warns when n_fft > len(y)
        mel = librosa.feature.melspectrogram(y=y, sr=SR, n_fft=1024, hop_length=512, n_mels=60)
    expected = librosa.power_to_db(mel, ref=1.0, amin=1e-10, top_db=80.0)
    ours = log_mel_spectrogram(y, sr=SR, n_fft=1024, hop_length=512, n_mels=60, top_db=80.0)
    assert ours.shape == expected.shape
    np.testing.assert_allclose(ours, expected, atol=1e-4)


def test_spectrogram_shape_and_short_input_padding() -> None:
    assert power_spectrogram(np.ones(48000), n_fft=1024, hop_length=512).shape == (513, 94)
    assert power_spectrogram(np.ones(10), n_fft=1024, hop_length=512).shape == (513, 1)
    assert power_spectrogram(np.ones(3), n_fft=7, hop_length=2).shape == (4, 2)  # odd n_fft
    out = audio_features(np.ones(10, dtype=np.float32), sr=SR)  # 1 frame, 10 time bins
    assert out.shape == (100,) and np.all(np.isfinite(out))
    np.testing.assert_array_equal(out.reshape(10, 10), np.tile(out[:10], (10, 1)))


def test_mel_filter_bank_is_cached_and_read_only() -> None:
    a = mel_filter_bank(sr=SR, n_fft=1024, n_mels=60)
    assert a is mel_filter_bank(sr=SR, n_fft=1024, n_mels=60)
    assert a.shape == (60, 513) and a.dtype == np.float64
    assert not a.flags.writeable


def test_tone_lands_in_its_frequency_bin_and_layout_is_time_major() -> None:
    noise = np.random.default_rng(1).normal(scale=0.1, size=SR)
    y = np.concatenate([1e-4 * noise, noise])  # quiet first half, loud second half
    grid = audio_features(y, sr=SR).reshape(10, 10)  # rows = time bins, cols = frequency bins
    rows = grid.mean(axis=1)
    assert rows[:4].max() + 40 < rows[6:].min()  # the loud rows are the late temporal bins
    low = audio_features(tone(300.0, 1.0), sr=SR).reshape(10, 10)
    assert np.all(np.argmax(low, axis=1) == 0)  # 300 Hz is in the lowest frequency bin
    high = audio_features(tone(6000.0, 1.0), sr=SR).reshape(10, 10)
    assert np.all(np.argmax(high, axis=1) >= 8)  # a 6 kHz tone sits in the top bins


def test_published_range_of_values() -> None:
    # Absolute reference (ref=1): a moderately loud trial is in the published -85..+7 dB range.
    rng = np.random.default_rng(0)
    y = (0.05 * rng.normal(size=3 * SR)).astype(np.float32)
    out = audio_features(y, sr=SR)
    assert out.min() >= -100.0 and out.max() < 10.0
    silent = audio_features(np.zeros(SR, dtype=np.float32), sr=SR)
    np.testing.assert_array_equal(silent, -100.0)  # amin floor, like the published hold cells


def test_resampling_to_the_configured_rate() -> None:
    y44 = tone(440.0, 1.0, sr=44100)
    y16 = tone(440.0, 1.0, sr=SR)
    assert resample(y44, orig_sr=44100, target_sr=SR).shape == (SR,)
    a = audio_features(y44, sr=44100, target_sr=SR)
    b = audio_features(y16, sr=SR)
    loud = b > b.max() - 40  # compare where there is signal, away from the clipping floor
    np.testing.assert_allclose(a[loud], b[loud], atol=1.0)
    np.testing.assert_array_equal(resample(y16, orig_sr=SR, target_sr=SR), y16)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"sr": 0}, "sr"),
        ({"sr": SR, "target_sr": -1}, "target_sr"),
        ({"sr": SR, "n_fft": 0}, "n_fft"),
        ({"sr": SR, "hop_length": 1.5}, "hop_length"),
        ({"sr": SR, "n_mels": 8, "n_freq_bins": 10}, "n_freq_bins"),
        ({"sr": SR, "n_time_bins": 0}, "n_time_bins"),
        ({"sr": SR, "top_db": -1.0}, "top_db"),
    ],
)
def test_parameter_errors_before_any_work(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(FeatureError, match=message):
        audio_features(np.zeros(0), **kwargs)  # type: ignore[arg-type]


def test_signal_errors() -> None:
    with pytest.raises(FeatureError, match="empty"):
        audio_features(np.zeros(0), sr=SR)
    with pytest.raises(FeatureError, match="mono"):
        audio_features(np.zeros((10, 2)), sr=SR)
    with pytest.raises(FeatureError, match="NaN"):
        audio_features(np.array([0.0, np.nan]), sr=SR)
    with pytest.raises(FeatureError, match="2-D"):
        spectro_temporal_histogram(np.zeros((0, 3)))


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 20000),
    n_time_bins=st.integers(1, 12),
    n_freq_bins=st.integers(1, 12),
    sr=st.sampled_from([8000, 16000, 22050, 44100]),
    amplitude=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**31 - 1),
)
def test_shape_and_finiteness(
    n: int, n_time_bins: int, n_freq_bins: int, sr: int, amplitude: float, seed: int
) -> None:
    y = amplitude * np.random.default_rng(seed).uniform(-1, 1, n)
    out = audio_features(
        y, sr=sr, target_sr=SR, n_mels=24, n_time_bins=n_time_bins, n_freq_bins=n_freq_bins
    )
    assert out.shape == (n_time_bins * n_freq_bins,)
    assert np.all(np.isfinite(out))
    assert out.min() >= -100.0 - 1e-9  # the amin floor
    assert out.max() - out.min() <= 80.0 + 1e-9  # top_db


@settings(max_examples=40, deadline=None)
@given(
    n_freq=st.integers(1, 30),
    n_frames=st.integers(1, 40),
    n_time_bins=st.integers(1, 12),
    n_freq_bins=st.integers(1, 12),
    seed=st.integers(0, 2**31 - 1),
)
def test_histogram_matches_a_direct_loop(
    n_freq: int, n_frames: int, n_time_bins: int, n_freq_bins: int, seed: int
) -> None:
    S = np.random.default_rng(seed).normal(size=(n_freq, n_frames))
    out = spectro_temporal_histogram(S, n_time_bins=n_time_bins, n_freq_bins=n_freq_bins)
    fs, fe = bin_edges(n_freq, n_freq_bins)
    ts, te = bin_edges(n_frames, n_time_bins)
    expected = [S[fs[f]:fe[f], ts[t]:te[t]].mean()
                for t in range(n_time_bins) for f in range(n_freq_bins)]  # time-major
    np.testing.assert_allclose(out, expected, atol=1e-12)
    # A constant spectrogram gives that constant everywhere.
    np.testing.assert_allclose(
        spectro_temporal_histogram(np.full_like(S, -42.0), n_time_bins=n_time_bins,
                                   n_freq_bins=n_freq_bins), -42.0)
