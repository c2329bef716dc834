"""Tests of ikt_ros.augment: per-object Gaussian trial augmentation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ikt_ros.augment import augment_trials, group_statistics
from ikt_ros.errors import ConfigError, FeatureError


def _data(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    groups = np.array(["b", "b", "a", "b", "c", "a", "a", "b"])
    X = rng.normal(size=(8, 4)) * np.array([1.0, 10.0, 0.1, 100.0]) + np.array([0, -85, 2, 17])
    return X, groups


def test_layout_real_rows_first_then_k_per_group_in_first_appearance_order() -> None:
    X, groups = _data()
    aug = augment_trials(X, groups, k=3, rng=np.random.default_rng(1))
    assert aug.X.shape == (8 + 3 * 3, 4)
    np.testing.assert_array_equal(aug.X[:8], X)
    np.testing.assert_array_equal(aug.origin[:8], np.arange(8))
    # groups in order of first appearance: b (row 0), a (row 2), c (row 4)
    np.testing.assert_array_equal(aug.origin[8:], [0, 0, 0, 2, 2, 2, 4, 4, 4])
    np.testing.assert_array_equal(aug.generated, [False] * 8 + [True] * 9)
    np.testing.assert_array_equal(groups[aug.origin][8:], list("bbbaaaccc"))


def test_draws_follow_group_mean_and_population_std() -> None:
    rng = np.random.default_rng(2)
    X = np.vstack([rng.normal(3.0, 2.0, size=(5, 3)), rng.normal(-50.0, 0.5, size=(5, 3))])
    groups = np.repeat([0, 1], 5)
    aug = augment_trials(X, groups, k=20000, rng=np.random.default_rng(3))
    for g in (0, 1):
        real = X[groups == g]
        new = aug.X[aug.generated & (groups[aug.origin] == g)]
        assert new.shape == (20000, 3)
        np.testing.assert_allclose(new.mean(axis=0), real.mean(axis=0), atol=0.05 * real.std())
        # population std (ddof=0), not the sample std
        np.testing.assert_allclose(new.std(axis=0), real.std(axis=0, ddof=0), rtol=0.03)


def test_one_real_trial_gives_copies() -> None:
    X = np.array([[1.5, -2.0], [3.0, 4.0], [3.5, 4.5]])
    aug = augment_trials(X, ["solo", "pair", "pair"], k=4, rng=np.random.default_rng(0))
    solo = aug.X[3:7]
    np.testing.assert_array_equal(solo, np.repeat(X[:1], 4, axis=0))
    pair = aug.X[7:]
    assert not np.allclose(pair, pair[0])


def test_seeded_and_k_zero() -> None:
    X, groups = _data()
    a = augment_trials(X, groups, k=5, rng=np.random.default_rng(7))
    b = augment_trials(X, groups, k=5, rng=np.random.default_rng(7))
    c = augment_trials(X, groups, k=5, rng=np.random.default_rng(8))
    np.testing.assert_array_equal(a.X, b.X)
    assert not np.array_equal(a.X, c.X)
    zero = augment_trials(X, groups, k=0, rng=np.random.default_rng(7))
    np.testing.assert_array_equal(zero.X, X)
    assert not zero.generated.any()


def test_group_statistics_match_numpy() -> None:
    X, groups = _data()
    first, mean, std = group_statistics(X, groups)
    np.testing.assert_array_equal(first, [0, 2, 4])
    for i, g in enumerate(["b", "a", "c"]):
        np.testing.assert_allclose(mean[i], X[groups == g].mean(axis=0))
        np.testing.assert_allclose(std[i], X[groups == g].std(axis=0), atol=1e-12)


@pytest.mark.parametrize(
    ("X", "groups", "k", "error"),
    [
        (np.zeros((3, 2)), ["a", "b", "c"], -1, ConfigError),
        (np.zeros((3, 2)), ["a", "b", "c"], 2.0, ConfigError),
        (np.zeros(3), ["a", "b", "c"], 2, FeatureError),
        (np.zeros((3, 2)), ["a", "b"], 2, FeatureError),
        (np.array([[0.0, np.nan], [1.0, 2.0]]), ["a", "a"], 2, FeatureError),
        (np.array([["x", "y"]]), ["a"], 2, FeatureError),
    ],
)
def test_bad_input_raises(X: object, groups: object, k: object, error: type) -> None:
    with pytest.raises(error, match="augmentation"):
        augment_trials(X, groups, k=k, rng=np.random.default_rng(0))  # type: ignore[arg-type]


def test_rng_must_be_a_generator() -> None:
    with pytest.raises(ConfigError, match="Generator"):
        augment_trials(np.zeros((2, 2)), [0, 1], k=1, rng=0)  # type: ignore[arg-type]


@settings(max_examples=40, deadline=None)
@given(
    n=st.integers(1, 12),
    d=st.integers(1, 4),
    n_groups=st.integers(1, 4),
    k=st.integers(0, 4),
    seed=st.integers(0, 2**32 - 1),
)
def test_properties(n: int, d: int, n_groups: int, k: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, d)) * 50.0
    groups = rng.integers(0, n_groups, size=n)
    aug = augment_trials(X, groups, k=k, rng=rng)
    n_present = len(set(groups.tolist()))
    assert aug.X.shape == (n + k * n_present, d)
    assert aug.origin.shape == aug.generated.shape == (aug.X.shape[0],)
    np.testing.assert_array_equal(aug.X[:n], X)
    # k generated rows per group present; a one-row group's rows are exact copies
    gen_groups = groups[aug.origin[aug.generated]]
    per_group = np.bincount(gen_groups, minlength=n_groups)
    assert all(per_group[g] == k for g in set(groups.tolist()))
    assert per_group.sum() == k * n_present
    generated = aug.X[aug.generated]
    for g in set(groups.tolist()):
        real = X[groups == g]
        if real.shape[0] == 1:
            np.testing.assert_array_equal(generated[gen_groups == g], np.repeat(real, k, 0))
