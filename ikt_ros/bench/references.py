"""Naive reference implementations of the two hot paths, for side-by-side timing only.

NOT product code: nothing outside :mod:`ikt_ros.bench` may use these. They compute the same
numbers as the product (the bench checks that) the straightforward way:

- :func:`naive_extract`: features of one trial with Python loops over the samples (messages)
  for the temporal bins, a Python loop over STFT frames, the mel filter bank rebuilt by
  librosa on every call, a dense mel product and a Python loop over histogram cells;
- :func:`dense_kema_eig`: KEMA's generalised eigenproblem ``K A K alpha = lambda K B K alpha``
  (METHOD.md, "Projections") built as dense ``n x n`` matrices and handed to the general dense
  solver :func:`scipy.linalg.eig`, as a direct transcription of the paper would do.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from ikt_ros.config import FeatureConfig
from ikt_ros.records import Trial

F64 = npt.NDArray[np.float64]

__all__ = ["DenseKemaResult", "dense_kema_eig", "naive_audio", "naive_extract", "naive_haptic"]


# -- extraction --------------------------------------------------------------------------------
def naive_haptic(values: F64, t_ns: npt.NDArray[np.int64], start_ns: int, end_ns: int,
                 n_bins: int) -> F64:
    """Temporal-bin means ``(n_bins * C,)`` by a Python loop over samples ``(T, C)``."""
    n_channels = values.shape[1]
    sums = [[0.0] * n_channels for _ in range(n_bins)]
    counts = [[0] * n_channels for _ in range(n_bins)]
    span = end_ns - start_ns
    for t, row in zip(t_ns.tolist(), values.tolist(), strict=True):
        if t < start_ns or t > end_ns:
            continue
        b = min((t - start_ns) * n_bins // span, n_bins - 1)
        for c, v in enumerate(row):
            if math.isfinite(v):
                sums[b][c] += v
                counts[b][c] += 1
    means = np.zeros((n_bins, n_channels))
    for c in range(n_channels):
        filled = [b for b in range(n_bins) if counts[b][c] > 0]
        for b in filled:
            means[b, c] = sums[b][c] / counts[b][c]
        empty = [b for b in range(n_bins) if counts[b][c] == 0]
        if empty:
            means[empty, c] = np.interp(empty, filled, means[filled, c])
    return means.reshape(-1)


def naive_audio(y: npt.NDArray[np.floating], sr: int, config: FeatureConfig) -> F64:
    """Log-mel spectro-temporal histogram ``(n_time_bins * n_freq_bins,)`` of mono ``y (n,)``.

    ``sr`` must equal the configured rate (no resampling here).
    """
    import librosa

    a = config.audio
    bank = librosa.filters.mel(sr=sr, n_fft=a.n_fft, n_mels=a.n_mels)  # rebuilt every call
    window = np.array([0.5 - 0.5 * math.cos(2.0 * math.pi * k / a.n_fft) for k in range(a.n_fft)])
    signal = np.asarray(y, dtype=np.float64)
    pad = a.n_fft // 2
    right = pad + max(0, a.n_fft - (signal.size + 2 * pad))
    padded = np.concatenate([np.zeros(pad), signal, np.zeros(right)])
    frames = []
    for start in range(0, padded.size - a.n_fft + 1, a.hop_length):
        spectrum = np.fft.rfft(padded[start:start + a.n_fft] * window)
        frames.append(np.abs(spectrum) ** 2)
    power = np.array(frames).T  # (1 + n_fft // 2, n_frames)
    mel = bank.astype(np.float64) @ power
    db = 10.0 * np.log10(np.maximum(mel, 1e-10))
    db = np.maximum(db, db.max() - a.top_db)
    n_freq, n_frames = db.shape
    cells = []
    for t in range(a.n_time_bins):
        t0 = t * n_frames // a.n_time_bins
        t1 = max((t + 1) * n_frames // a.n_time_bins, t0 + 1)
        for f in range(a.n_freq_bins):
            f0 = f * n_freq // a.n_freq_bins
            f1 = max((f + 1) * n_freq // a.n_freq_bins, f0 + 1)
            total = 0.0
            for i in range(f0, f1):
                for j in range(t0, t1):
                    total += float(db[i, j])
            cells.append(total / ((f1 - f0) * (t1 - t0)))
    return np.asarray(cells)


def naive_extract(trial: Trial, config: FeatureConfig, modality: str) -> F64:
    """One modality's feature vector of ``trial`` the naive way (same values as the product)."""
    n_bins = config.haptic.n_time_bins
    if modality == "audio":
        return naive_audio(trial.audio, trial.audio_rate_hz, config)
    if modality == "effort":
        return naive_haptic(trial.effort, trial.effort_t_ns, trial.start_ns, trial.end_ns, n_bins)
    return naive_haptic(trial.force, trial.force_t_ns, trial.start_ns, trial.end_ns, n_bins)


# -- KEMA --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DenseKemaResult:
    """Smallest finite eigenvalues ``(c,)`` and ``alpha`` ``(n, c)`` of the dense solve.

    ``n_finite``: how many of the ``n`` generalised eigenvalues came out finite and real.
    """

    eigenvalues: F64
    alpha: F64
    n_finite: int


def dense_kema_eig(
    Xs: Sequence[F64],
    ys: Sequence[npt.NDArray[np.str_]],
    *,
    mu: float = 0.5,
    n_neighbors: int = 10,
    sigma_scale: float = 15.0,
    max_components: int = 10,
) -> DenseKemaResult:
    """KEMA by the book: dense ``K``, ``L``, ``Ls``, ``Ld``, then ``scipy.linalg.eig``.

    Same graphs and kernel widths as :class:`ikt_ros.projection.kema.KEMA` (every row
    labeled). ``K B K`` is singular, so many eigenvalues are infinite or 0/0; the finite real
    ones are sorted and the smallest ``max_components`` kept, each eigenvector scaled to
    ``alpha' K B K alpha = 1``.
    """
    import scipy.linalg as la

    from ikt_ros.projection.graphs import distance_graph, rbf_kernel

    kernels, graphs = [], []
    for X in Xs:
        mean_distance, G = distance_graph(X, min(n_neighbors, X.shape[0] - 1))
        kernels.append(rbf_kernel(X, X, sigma_scale * mean_distance))
        graphs.append(G.toarray())
    K = la.block_diag(*kernels)  # K = blockdiag(K_d), (n, n)
    W = la.block_diag(*graphs)  # geometry: kNN graph per domain
    labels = np.concatenate([np.asarray(y) for y in ys])
    same = (labels[:, None] == labels[None, :]).astype(np.float64)
    Ws = same * (W.sum() / same.sum())  # same label, rescaled to the weight of W
    different = 1.0 - same
    Wd = different * (W.sum() / different.sum())  # different label, rescaled

    def laplacian(M: F64) -> F64:
        return np.asarray(np.diag(M.sum(axis=1)) - M, dtype=np.float64)

    A = (1.0 - mu) * laplacian(W) + mu * laplacian(Ws)
    B = laplacian(Wd)
    KAK = K @ A @ K
    KBK = K @ B @ K
    lam, V = la.eig(KAK, KBK)
    finite = np.isfinite(lam) & (np.abs(lam.imag) <= 1e-9 * np.maximum(1.0, np.abs(lam.real)))
    order = np.flatnonzero(finite)[np.argsort(lam.real[finite])][:max_components]
    alpha = V[:, order].real
    scale = np.sqrt(np.abs(np.sum(alpha * (KBK @ alpha), axis=0)))
    alpha = alpha / np.where(scale > 0, scale, 1.0)
    return DenseKemaResult(lam.real[order], alpha, int(finite.sum()))
