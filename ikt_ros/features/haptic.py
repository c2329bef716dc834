"""Haptic features: joint efforts and end-effector force averaged over equal temporal bins.

The trial interval ``[start_ns, end_ns]`` is cut into ``n_time_bins`` bins of equal *duration* and
every sample goes to the bin its header stamp falls in::

    bin = floor((t_ns - start_ns) * n_time_bins / (end_ns - start_ns))   (exact integer arithmetic)

with ``t_ns == end_ns`` put in the last bin and samples outside the interval ignored. Binning by
stamp rather than by sample index keeps the bins aligned with the behavior's phases when the
stream rate is irregular or messages were dropped: a 40 ms hole shifts no later sample into an
earlier bin, and the same constant signal gives the same features at 50 Hz, 125 Hz or a jittered
rate.

Per bin and channel the value is the mean of the finite samples (NaN, e.g. a joint whose effort was
not reported in some messages, is ignored per channel). A bin with no finite sample of a channel
(a gap, or fewer samples than bins) gets the linear interpolation between the means of the nearest
non-empty bins of that channel, at the bin centres; before the first / after the last non-empty bin
the nearest mean is repeated. A channel with no finite sample at all raises :class:`FeatureError`.

The output is flattened time-major: element ``b * C + c`` is bin ``b`` of channel ``c``, which
gives ``10 * J`` values for effort and 30 for force. Everything is vectorised (``np.bincount``);
there is no per-sample Python loop.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from ikt_ros.errors import FeatureError

F64Array = npt.NDArray[np.float64]

__all__ = ["haptic_features", "temporal_bin_means"]


def temporal_bin_means(
    values: npt.ArrayLike,
    t_ns: npt.ArrayLike,
    *,
    start_ns: int,
    end_ns: int,
    n_time_bins: int = 10,
) -> F64Array:
    """Mean of each channel over ``n_time_bins`` equal-duration bins of ``[start_ns, end_ns]``.

    :param values: samples, shape ``(T, C)`` (a ``(T,)`` array is one channel); NaN is ignored.
    :param t_ns: header stamps in integer nanoseconds, shape ``(T,)``, any order.
    :param start_ns: trial start stamp (ns).
    :param end_ns: trial end stamp (ns), ``> start_ns``.
    :param n_time_bins: number of temporal bins (>= 1).
    :returns: shape ``(n_time_bins, C)``, finite; empty bins interpolated (module docstring).
    :raises FeatureError: bad parameters or shapes, or a channel without any finite sample.
    """
    if isinstance(n_time_bins, bool) or not isinstance(n_time_bins, (int, np.integer)):
        raise FeatureError(f"n_time_bins must be a positive integer, got {n_time_bins!r}")
    if n_time_bins <= 0:
        raise FeatureError(f"n_time_bins must be a positive integer, got {n_time_bins!r}")
    start, end = int(start_ns), int(end_ns)
    if end <= start:
        raise FeatureError(f"end_ns ({end}) must be greater than start_ns ({start})")
    data = np.asarray(values, dtype=np.float64)
    if data.ndim == 1:
        data = data[:, None]
    stamps = np.asarray(t_ns)
    if data.ndim != 2 or data.shape[1] == 0:
        raise FeatureError(f"values must have shape (T, C) with C >= 1, got {data.shape}")
    if stamps.shape != (data.shape[0],):
        raise FeatureError(f"t_ns must have shape ({data.shape[0]},), got {stamps.shape}")
    if stamps.size and not np.issubdtype(stamps.dtype, np.integer):
        raise FeatureError(f"t_ns must be integer nanoseconds, got dtype {stamps.dtype}")
    stamps = stamps.astype(np.int64, copy=False)
    n_channels = data.shape[1]

    inside = (stamps >= start) & (stamps <= end)
    data, stamps = data[inside], stamps[inside]
    # (t - start) * n_bins < 2**63 for any trial shorter than ~29 years / n_bins: exact.
    bins = ((stamps - start) * n_time_bins) // (end - start)
    np.minimum(bins, n_time_bins - 1, out=bins)

    finite = np.isfinite(data)
    flat = (bins[:, None] * n_channels + np.arange(n_channels)[None, :]).ravel()
    size = n_time_bins * n_channels
    weights = np.where(finite, data, 0.0).ravel()
    # (bincount of an empty input returns integers, hence the casts.)
    shape = (n_time_bins, n_channels)
    sums = np.bincount(flat, weights, size).astype(np.float64, copy=False).reshape(shape)
    counts = np.bincount(flat, finite.ravel(), size).astype(np.float64, copy=False).reshape(shape)
    filled = counts > 0
    means = np.divide(sums, counts, out=np.zeros_like(sums), where=filled)
    if filled.all():
        return means

    empty_channels = np.flatnonzero(~filled.any(axis=0))
    if empty_channels.size:
        raise FeatureError(
            f"channel(s) {empty_channels.tolist()} have no finite sample in "
            f"[{start}, {end}] ns ({int(inside.sum())} samples in the interval)"
        )
    centres = np.arange(n_time_bins, dtype=np.float64)
    for c in np.flatnonzero(~filled.all(axis=0)):  # Loop over channels (<= J), not samples.
        ok = filled[:, c]
        means[~ok, c] = np.interp(centres[~ok], centres[ok], means[ok, c])
    return means


def haptic_features(
    values: npt.ArrayLike,
    t_ns: npt.ArrayLike,
    *,
    start_ns: int,
    end_ns: int,
    n_time_bins: int = 10,
) -> F64Array:
    """Temporal-bin means flattened time-major: ``(T, C)`` samples -> ``(n_time_bins * C,)``.

    Effort ``(T, J)`` gives ``n_time_bins * J`` values, force ``(F, 3)`` gives ``n_time_bins * 3``.
    Element ``b * C + c`` is temporal bin ``b`` of channel ``c``. See :func:`temporal_bin_means`.
    """
    means = temporal_bin_means(
        values, t_ns, start_ns=start_ns, end_ns=end_ns, n_time_bins=n_time_bins
    )
    return means.reshape(-1)
