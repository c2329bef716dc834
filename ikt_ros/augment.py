"""Per-object Gaussian trial augmentation (METHOD.md, "Augmentation").

For every group of rows (one object, within one context and one robot) the per-feature mean and
*population* standard deviation (``ddof=0``) over the group's real trials parametrise ``D``
independent Gaussians, from which ``k`` new trials are drawn. A group with a single real trial
has standard deviation zero, so its draws are exact copies of that trial.

Only training data is augmented, source and target separately, before any pairing: that is the
caller's job (:mod:`ikt_ros.transfer`); this module only knows rows and groups.

The output keeps the real rows first, in input order, and appends the generated rows group by
group (groups in order of first appearance), ``k`` rows each, as the original code appends
generated trials to the real ones. :attr:`Augmented.origin` maps every output row to a row of the
input, so any per-row label array is carried along with ``labels[aug.origin]``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from ikt_ros.errors import ConfigError, FeatureError


class Augmented(NamedTuple):
    """The result of :func:`augment_trials` (``m = n + k * n_groups`` rows).

    ``X``: ``(m, D)`` float64, the ``n`` real rows (unchanged, input order), then the new ones.
    ``origin``: ``(m,)`` int64 into the input rows; ``origin[:n] == arange(n)``, and a generated
    row points at the first real row of its group (``labels[origin]`` labels every output row).
    ``generated``: ``(m,)`` bool, True for the generated rows.
    """

    X: npt.NDArray[np.float64]
    origin: npt.NDArray[np.int64]
    generated: npt.NDArray[np.bool_]


def group_statistics(
    X: npt.ArrayLike, groups: npt.ArrayLike
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Per-group feature mean and population standard deviation.

    ``X``: ``(n, D)``; ``groups``: ``(n,)`` hashable group keys (object names, ids).
    Returns ``(first, mean, std)``: ``first`` ``(G,)`` the index of each group's first row, in
    order of first appearance; ``mean`` and ``std`` ``(G, D)`` float64 in the units of ``X``.
    """
    X64, codes, first = _check(X, groups)
    n_groups = first.shape[0]
    counts = np.bincount(codes, minlength=n_groups).astype(np.float64)
    sums = np.zeros((n_groups, X64.shape[1]))
    np.add.at(sums, codes, X64)
    mean = sums / counts[:, None]
    # Two-pass variance: deviations from the group mean, so a one-row group gives exactly 0.
    sq = np.zeros_like(sums)
    np.add.at(sq, codes, (X64 - mean[codes]) ** 2)
    std = np.sqrt(sq / counts[:, None])
    return first, mean, std


def augment_trials(
    X: npt.ArrayLike, groups: npt.ArrayLike, *, k: int = 5, rng: np.random.Generator
) -> Augmented:
    """Append ``k`` Gaussian trials per group to the real ones.

    ``X``: ``(n, D)`` finite features of one context and one robot (any units; each feature is
    drawn independently in its own units). ``groups``: ``(n,)`` the group (object) of every row.
    ``k``: new rows per group (``k = 0`` returns a copy). ``rng``: the only source of randomness,
    so equal generators give equal output. The draws are made group by group, in order of first
    appearance, as one ``(G, k, D)`` standard-normal array.

    Raises :class:`ConfigError` for a bad ``k`` and :class:`FeatureError` for bad arrays.
    """
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
        raise ConfigError(f"augmentation k={k!r}: expected an integer >= 0")
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(f"augmentation rng: expected a numpy.random.Generator, got {rng!r}")
    first, mean, std = group_statistics(X, groups)
    X64 = np.asarray(X, dtype=np.float64)
    n, n_features = X64.shape
    n_groups = first.shape[0]
    noise = rng.standard_normal((n_groups, int(k), n_features))
    new = (mean[:, None, :] + std[:, None, :] * noise).reshape(-1, n_features)
    origin = np.concatenate([np.arange(n, dtype=np.int64), np.repeat(first, int(k))])
    generated = np.zeros(origin.shape[0], dtype=np.bool_)
    generated[n:] = True
    return Augmented(np.vstack([X64, new]), origin, generated)


def _check(
    X: npt.ArrayLike, groups: npt.ArrayLike
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Validate the inputs; return float64 ``X``, group codes ``(n,)`` and first rows ``(G,)``."""
    try:
        X64 = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise FeatureError(f"augmentation: features are not numeric: {err}") from err
    if X64.ndim != 2:
        raise FeatureError(f"augmentation: features must be 2-D (n, D), got shape {X64.shape}")
    if not np.all(np.isfinite(X64)):
        raise FeatureError("augmentation: features contain NaN or infinity")
    keys = np.asarray(groups)
    if keys.ndim != 1 or keys.shape[0] != X64.shape[0]:
        raise FeatureError(
            f"augmentation: groups must have shape ({X64.shape[0]},), got {keys.shape}"
        )
    try:
        _, first_sorted, inverse = np.unique(keys, return_index=True, return_inverse=True)
    except TypeError as err:
        raise FeatureError(f"augmentation: group keys cannot be compared: {err}") from err
    # Renumber groups in order of first appearance (np.unique sorts them).
    order = np.argsort(first_sorted, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(order.shape[0])
    codes = rank[inverse.reshape(-1)].astype(np.int64)
    return X64, codes, first_sorted[order].astype(np.int64)
