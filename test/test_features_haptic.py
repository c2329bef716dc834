"""Temporal binning of effort and force (ikt_ros.features.haptic)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ikt_ros.errors import FeatureError
from ikt_ros.features.haptic import haptic_features, temporal_bin_means


def test_hand_computed_two_bins_with_nan() -> None:
    # 4 samples over [0, 1000) ns, 2 bins of 500 ns: stamps 0, 250 -> bin 0; 500, 750 -> bin 1.
    # Channel 1 has a NaN in bin 1, which is ignored: bin 1 of channel 1 is 40, not NaN.
    values = np.array([[1.0, 10.0], [3.0, 20.0], [5.0, np.nan], [7.0, 40.0]])
    t_ns = np.array([0, 250, 500, 750])
    out = haptic_features(values, t_ns, start_ns=0, end_ns=1000, n_time_bins=2)
    # time-major: [bin0 ch0, bin0 ch1, bin1 ch0, bin1 ch1] = [(1+3)/2, (10+20)/2, (5+7)/2, 40]
    np.testing.assert_array_equal(out, [2.0, 15.0, 6.0, 40.0])


def test_bins_are_by_stamp_not_by_index() -> None:
    # Three samples crowded in the first half, one in the second: by index, 2 bins would take
    # two samples each; by stamp, bin 0 gets [1, 2, 3] and bin 1 gets [10].
    values = np.array([1.0, 2.0, 3.0, 10.0])
    t_ns = np.array([100, 200, 300, 900])
    out = haptic_features(values, t_ns, start_ns=0, end_ns=1000, n_time_bins=2)
    np.testing.assert_array_equal(out, [2.0, 10.0])


def test_sample_at_end_goes_to_last_bin_and_outside_samples_are_ignored() -> None:
    values = np.array([100.0, 0.0, 6.0, -100.0])
    t_ns = np.array([-1, 0, 900, 901])
    means = temporal_bin_means(values, t_ns, start_ns=0, end_ns=900, n_time_bins=3)
    # Bin 1 is empty: linear interpolation between the centres of bins 0 (0.0) and 2 (6.0).
    np.testing.assert_array_equal(means[:, 0], [0.0, 3.0, 6.0])


def test_empty_edge_bins_repeat_the_nearest_mean() -> None:
    means = temporal_bin_means(np.array([[4.0]]), np.array([500]), start_ns=0, end_ns=1000,
                               n_time_bins=4)
    np.testing.assert_array_equal(means[:, 0], [4.0, 4.0, 4.0, 4.0])


def test_time_major_layout() -> None:
    t_ns = np.arange(0, 1_000_000_000, 8_000_000)  # 125 Hz for 1 s
    channels = np.arange(7, dtype=float)
    bins = (t_ns * 10) // 1_000_000_000
    values = channels[None, :] + 100.0 * bins[:, None]  # value = 100 * bin + channel
    out = haptic_features(values, t_ns, start_ns=0, end_ns=1_000_000_000, n_time_bins=10)
    assert out.shape == (70,)
    expected = (100.0 * np.arange(10)[:, None] + channels[None, :]).reshape(-1)
    np.testing.assert_allclose(out, expected)
    np.testing.assert_allclose(out.reshape(10, 7)[3], 300 + channels)  # row = temporal bin


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"start_ns": 10, "end_ns": 10}, "greater than start_ns"),
        ({"start_ns": 0, "end_ns": 10, "n_time_bins": 0}, "n_time_bins"),
        ({"start_ns": 0, "end_ns": 10, "n_time_bins": 2.5}, "n_time_bins"),
    ],
)
def test_parameter_errors(kwargs: dict[str, float], message: str) -> None:
    with pytest.raises(FeatureError, match=message):
        haptic_features(np.ones((3, 2)), np.array([0, 1, 2]), **kwargs)  # type: ignore[arg-type]


def test_shape_errors_and_all_nan_channel() -> None:
    with pytest.raises(FeatureError, match="t_ns must have shape"):
        haptic_features(np.ones((3, 2)), np.array([0, 1]), start_ns=0, end_ns=10)
    with pytest.raises(FeatureError, match="integer nanoseconds"):
        haptic_features(np.ones((2, 2)), np.array([0.0, 1.0]), start_ns=0, end_ns=10)
    with pytest.raises(FeatureError, match=r"channel\(s\) \[1\]"):
        haptic_features(np.array([[1.0, np.nan], [2.0, np.nan]]), np.array([0, 5]),
                        start_ns=0, end_ns=10, n_time_bins=2)
    with pytest.raises(FeatureError, match="no finite sample"):
        haptic_features(np.ones((2, 3)), np.array([20, 30]), start_ns=0, end_ns=10)


@settings(max_examples=60, deadline=None)
@given(
    rate_hz=st.floats(5.0, 2000.0),
    jitter=st.floats(0.0, 0.45),
    duration_s=st.floats(0.05, 10.0),
    n_bins=st.integers(1, 20),
    seed=st.integers(0, 2**31 - 1),
)
def test_constant_signal_is_invariant_to_rate(
    rate_hz: float, jitter: float, duration_s: float, n_bins: int, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    end_ns = int(duration_s * 1e9)
    period = 1e9 / rate_hz
    n = max(1, int(end_ns / period))
    t = (np.arange(n) + rng.uniform(-jitter, jitter, n)) * period
    t_ns = np.clip(t, 0, end_ns).astype(np.int64)
    level = np.array([1.5, -0.25, 86.0])
    values = np.tile(level, (n, 1))
    out = haptic_features(values, t_ns, start_ns=0, end_ns=end_ns, n_time_bins=n_bins)
    np.testing.assert_allclose(out, np.tile(level, n_bins), rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 400),
    channels=st.integers(1, 8),
    n_bins=st.integers(1, 15),
    nan_fraction=st.floats(0.0, 0.5),
    seed=st.integers(0, 2**31 - 1),
)
def test_shape_and_finiteness(
    n: int, channels: int, n_bins: int, nan_fraction: float, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    t_ns = np.sort(rng.integers(0, 3_000_000_000, n))
    values = rng.normal(size=(n, channels))
    values[rng.random((n, channels)) < nan_fraction] = np.nan
    values[0] = 1.0  # every channel keeps at least one finite sample
    out = haptic_features(values, t_ns, start_ns=0, end_ns=3_000_000_000, n_time_bins=n_bins)
    assert out.shape == (n_bins * channels,)
    assert np.all(np.isfinite(out))
    lo, hi = np.nanmin(values, axis=0), np.nanmax(values, axis=0)
    grid = out.reshape(n_bins, channels)
    assert np.all(grid >= lo - 1e-12) and np.all(grid <= hi + 1e-12)  # means stay in range
    # Order of the samples does not matter.
    perm = rng.permutation(n)
    again = haptic_features(values[perm], t_ns[perm], start_ns=0, end_ns=3_000_000_000,
                            n_time_bins=n_bins)
    np.testing.assert_allclose(again, out, rtol=1e-12, atol=1e-12)
