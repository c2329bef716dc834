"""Audio features: log-power mel spectrogram and its spectro-temporal histogram.

The pipeline (METHOD.md, "Features") is

1. :func:`resample` the mono trial audio to the configured rate if it was recorded at another one
   (polyphase filter, :func:`scipy.signal.resample_poly`);
2. :func:`power_spectrogram`: periodic Hann window of ``n_fft`` samples, hop ``hop_length``, frames
   centred on ``t = k * hop_length`` with zero padding of ``n_fft // 2`` on both sides (librosa's
   ``center=True, pad_mode="constant"``), power ``|X|**2``;
3. :func:`log_mel_spectrogram`: Slaney-normalised mel filter bank (:func:`mel_filter_bank`, the
   only use of librosa), then :func:`power_to_db`;
4. :func:`spectro_temporal_histogram`: time and frequency axes each cut into equal bins, each cell
   the mean of the dB values in it, flattened time-major.

Decibel reference. :func:`power_to_db` computes ``10 log10(max(S, amin) / ref)`` with the
absolute reference ``ref = 1.0`` and ``amin = 1e-10`` (librosa's defaults), then clips everything
more than ``top_db`` below the trial's maximum. This is the choice that reproduces the published
UR5 features: their audio cells reach +6.6 dB (``drop``) and +2.4 dB (``grasp``), which
``ref = max`` (a maximum of 0 dB) cannot produce, and ``hold`` cells sit exactly on -100 dB, the
``amin`` floor, while that trial's maximum is -61 dB, so the floor there comes from ``amin``, not
from ``top_db``. Most cells lie between about -85 and 0 dB, as METHOD.md says.

Short input. Audio shorter than ``n_fft`` is zero padded (centre padding, then on the right if
still needed), so every non-empty signal gives at least one frame. When the spectrogram has fewer
frames than ``n_time_bins`` the histogram repeats frames: bin ``i`` starts at frame
``floor(i * n / n_bins)`` and always holds at least that frame (see
:func:`spectro_temporal_histogram`), so every cell is defined and finite.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.lib.stride_tricks import sliding_window_view

from ikt_ros.errors import FeatureError

F64Array = npt.NDArray[np.float64]
F32Array = npt.NDArray[np.float32]

__all__ = [
    "audio_features",
    "bin_edges",
    "log_mel_spectrogram",
    "mel_filter_bank",
    "power_spectrogram",
    "power_to_db",
    "resample",
    "spectro_temporal_histogram",
]


def _check_positive_int(name: str, value: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value <= 0:
        raise FeatureError(f"{name} must be a positive integer, got {value!r}")


def _check_top_db(top_db: float | None) -> None:
    if top_db is not None and not (top_db >= 0 and math.isfinite(top_db)):
        raise FeatureError(f"top_db must be >= 0 or None, got {top_db!r}")


def _check_signal(y: npt.ArrayLike) -> F64Array:
    arr = np.asarray(y)
    if arr.ndim != 1:
        raise FeatureError(f"audio must be mono with shape (n,), got shape {arr.shape}")
    if arr.size == 0:
        raise FeatureError("audio is empty (0 samples)")
    if not np.issubdtype(arr.dtype, np.floating) and not np.issubdtype(arr.dtype, np.integer):
        raise FeatureError(f"audio must be real numbers, got dtype {arr.dtype}")
    out = arr.astype(np.float64, copy=False)
    if not np.all(np.isfinite(out)):
        raise FeatureError("audio contains NaN or infinite samples")
    return out


@lru_cache(maxsize=16)
def _mel_filter_bank_cached(sr: int, n_fft: int, n_mels: int) -> F64Array:
    import librosa  # Imported lazily: it is slow to import and only needed here.

    bank = np.asarray(librosa.filters.mel(sr=sr, n_fft=n_fft, n_mels=n_mels, dtype=np.float64))
    bank.setflags(write=False)
    return bank


@lru_cache(maxsize=16)
def _mel_sparse(sr: int, n_fft: int, n_mels: int) -> Any:
    # Each mel filter is non-zero over a few FFT bins only (about 2 * (1 + n_fft // 2) entries in
    # all), so a sparse product is ~30x less work than the dense one, and, unlike a BLAS matmul,
    # never starts threads: a multi-threaded BLAS on a busy machine made this tiny product take
    # 40 ms instead of 1 ms.
    from scipy.sparse import csr_array

    return csr_array(_mel_filter_bank_cached(sr, n_fft, n_mels))


def mel_filter_bank(*, sr: int, n_fft: int, n_mels: int) -> F64Array:
    """Slaney-style mel filter bank (librosa's default), cached per parameter set.

    :param sr: sample rate (Hz) of the signal the spectrogram is computed from.
    :param n_fft: FFT length in samples.
    :param n_mels: number of mel bands (0 Hz to ``sr / 2``).
    :returns: read-only array of shape ``(n_mels, 1 + n_fft // 2)``.
    """
    _check_positive_int("sr", sr)
    _check_positive_int("n_fft", n_fft)
    _check_positive_int("n_mels", n_mels)
    return _mel_filter_bank_cached(int(sr), int(n_fft), int(n_mels))


@lru_cache(maxsize=16)
def _hann(n_fft: int) -> F64Array:
    # Periodic Hann window, as scipy.signal.get_window("hann", n_fft) and librosa use.
    window = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(n_fft) / n_fft)
    window.setflags(write=False)
    return window


def power_spectrogram(y: npt.ArrayLike, *, n_fft: int, hop_length: int) -> F64Array:
    """Short-time power spectrum ``|STFT|**2`` with centred, zero-padded frames.

    :param y: mono signal, shape ``(n,)``, ``n >= 1``.
    :param n_fft: window and FFT length in samples.
    :param hop_length: frame advance in samples.
    :returns: shape ``(1 + n_fft // 2, n_frames)`` with
        ``n_frames = 1 + (max(n + 2 * (n_fft // 2), n_fft) - n_fft) // hop_length``.
    """
    _check_positive_int("n_fft", n_fft)
    _check_positive_int("hop_length", hop_length)
    signal = _check_signal(y)
    pad = n_fft // 2
    right = pad + max(0, n_fft - (signal.size + 2 * pad))
    padded = np.pad(signal, (pad, right))
    frames = sliding_window_view(padded, n_fft)[::hop_length]  # (n_frames, n_fft), a view.
    spectrum = np.fft.rfft(frames * _hann(n_fft), axis=1)
    power = spectrum.real**2 + spectrum.imag**2
    return np.ascontiguousarray(power.T)


def power_to_db(
    S: npt.ArrayLike, *, ref: float = 1.0, amin: float = 1e-10, top_db: float | None = 80.0
) -> F64Array:
    """Power to decibels: ``10 log10(max(S, amin) / ref)``, clipped at ``max - top_db``.

    Same definition as ``librosa.power_to_db`` with a fixed (absolute) ``ref``; see the module
    docstring for why the absolute reference ``ref = 1.0`` is used.

    :param S: non-negative power values, any shape.
    :param ref: reference power (> 0) mapped to 0 dB.
    :param amin: smallest power (> 0) taken into account; the floor is ``10 log10(amin / ref)``.
    :param top_db: dynamic range kept below the maximum (>= 0), or ``None`` for no clipping.
    :returns: float64 array of the same shape.
    """
    if not (ref > 0 and math.isfinite(ref)):
        raise FeatureError(f"ref must be a positive finite number, got {ref!r}")
    if not (amin > 0 and math.isfinite(amin)):
        raise FeatureError(f"amin must be a positive finite number, got {amin!r}")
    _check_top_db(top_db)
    power = np.asarray(S, dtype=np.float64)
    log_spec = 10.0 * np.log10(np.maximum(power, amin))
    log_spec -= 10.0 * math.log10(max(amin, ref))
    if top_db is not None and log_spec.size:
        np.maximum(log_spec, log_spec.max() - top_db, out=log_spec)
    return log_spec


def log_mel_spectrogram(
    y: npt.ArrayLike,
    *,
    sr: int,
    n_fft: int = 1024,
    hop_length: int = 512,
    n_mels: int = 60,
    top_db: float | None = 80.0,
) -> F64Array:
    """Log-power (dB, ``ref = 1.0``) mel spectrogram, as librosa's melspectrogram + power_to_db.

    :param y: mono signal at ``sr``, shape ``(n,)``.
    :param sr: sample rate in Hz.
    :returns: shape ``(n_mels, n_frames)``, see :func:`power_spectrogram` for ``n_frames``.
    """
    mel_filter_bank(sr=sr, n_fft=n_fft, n_mels=n_mels)  # validates the parameters
    power = power_spectrogram(y, n_fft=n_fft, hop_length=hop_length)
    mel = np.asarray(_mel_sparse(int(sr), int(n_fft), int(n_mels)) @ power, dtype=np.float64)
    return power_to_db(mel, top_db=top_db)


def resample(y: npt.ArrayLike, *, orig_sr: int, target_sr: int) -> F64Array:
    """Resample with a polyphase filter (:func:`scipy.signal.resample_poly`).

    :param y: mono signal, shape ``(n,)``.
    :returns: shape ``(ceil(n * target_sr / orig_sr),)``; ``y`` unchanged (as float64) when the
        rates are equal.
    """
    _check_positive_int("orig_sr", orig_sr)
    _check_positive_int("target_sr", target_sr)
    signal = _check_signal(y)
    if orig_sr == target_sr:
        return signal
    from scipy.signal import resample_poly

    g = math.gcd(int(orig_sr), int(target_sr))
    return np.asarray(resample_poly(signal, int(target_sr) // g, int(orig_sr) // g), np.float64)


def bin_edges(n: int, n_bins: int) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp]]:
    """Start and stop indices of ``n_bins`` equal bins over ``n`` items (``n >= 1``).

    Bin ``i`` is ``[floor(i * n / n_bins), stop_i)`` with ``stop_i = floor((i + 1) * n / n_bins)``,
    the sizes differ by at most one. When ``n < n_bins`` a bin can be empty; it is then widened to
    the single item at its start, so items are repeated rather than bins left undefined.

    :returns: ``(starts, stops)``, each shape ``(n_bins,)``, ``0 <= start < stop <= n``.
    """
    _check_positive_int("n", n)
    _check_positive_int("n_bins", n_bins)
    cuts = (np.arange(n_bins + 1, dtype=np.intp) * n) // n_bins
    starts = cuts[:-1]
    stops = np.maximum(cuts[1:], starts + 1)
    return starts, stops


def spectro_temporal_histogram(
    S: npt.ArrayLike, *, n_time_bins: int = 10, n_freq_bins: int = 10
) -> F64Array:
    """Mean of ``S`` over a grid of equal time x frequency bins, flattened time-major.

    :param S: spectrogram, shape ``(n_freq, n_frames)`` (frequency rows, time columns),
        ``n_freq >= 1``, ``n_frames >= 1``, finite values.
    :param n_time_bins: number of temporal bins (see :func:`bin_edges` when
        ``n_frames < n_time_bins``: frames are repeated).
    :param n_freq_bins: number of frequency bins.
    :returns: shape ``(n_time_bins * n_freq_bins,)``; element ``t * n_freq_bins + f`` is the mean
        of temporal bin ``t`` and frequency bin ``f`` (row = temporal bin, column = frequency bin).
    """
    _check_positive_int("n_time_bins", n_time_bins)
    _check_positive_int("n_freq_bins", n_freq_bins)
    spec = np.asarray(S, dtype=np.float64)
    if spec.ndim != 2 or spec.shape[0] == 0 or spec.shape[1] == 0:
        raise FeatureError(f"spectrogram must be 2-D and non-empty, got shape {spec.shape}")
    if not np.all(np.isfinite(spec)):
        raise FeatureError("spectrogram contains NaN or infinite values")
    f_start, f_stop = bin_edges(spec.shape[0], n_freq_bins)
    t_start, t_stop = bin_edges(spec.shape[1], n_time_bins)
    # Summed-area table with a zero row and column in front: the sum of a cell [a, b) x [c, d) is
    # I[b, d] - I[a, d] - I[b, c] + I[a, c].
    integral = np.zeros((spec.shape[0] + 1, spec.shape[1] + 1))
    np.cumsum(np.cumsum(spec, axis=0), axis=1, out=integral[1:, 1:])
    fa, fb = f_start[:, None], f_stop[:, None]
    ta, tb = t_start[None, :], t_stop[None, :]
    sums = integral[fb, tb] - integral[fa, tb] - integral[fb, ta] + integral[fa, ta]
    counts = (fb - fa) * (tb - ta)
    cells = sums / counts  # (n_freq_bins, n_time_bins)
    return np.ascontiguousarray(cells.T).reshape(-1)


def audio_features(
    y: npt.ArrayLike,
    *,
    sr: int,
    target_sr: int | None = None,
    n_fft: int = 1024,
    hop_length: int = 512,
    n_mels: int = 60,
    n_time_bins: int = 10,
    n_freq_bins: int = 10,
    top_db: float | None = 80.0,
) -> F64Array:
    """Spectro-temporal histogram of the log-mel spectrogram of one trial's audio.

    :param y: mono audio of the trial, shape ``(n,)``, float in [-1, 1], recorded at ``sr`` Hz.
    :param target_sr: rate the features are defined at; the signal is resampled when it differs
        from ``sr`` (``None``: use ``sr``).
    :returns: shape ``(n_time_bins * n_freq_bins,)``, dB values, time-major.
    """
    _check_positive_int("sr", sr)
    rate = sr if target_sr is None else target_sr
    _check_positive_int("target_sr", rate)
    _check_positive_int("n_fft", n_fft)
    _check_positive_int("hop_length", hop_length)
    _check_positive_int("n_mels", n_mels)
    _check_positive_int("n_freq_bins", n_freq_bins)
    _check_positive_int("n_time_bins", n_time_bins)
    if n_freq_bins > n_mels:
        raise FeatureError(f"n_freq_bins ({n_freq_bins}) must not exceed n_mels ({n_mels})")
    _check_top_db(top_db)
    signal = resample(y, orig_sr=sr, target_sr=rate)
    spec = log_mel_spectrogram(
        signal, sr=rate, n_fft=n_fft, hop_length=hop_length, n_mels=n_mels, top_db=top_db
    )
    return spectro_temporal_histogram(spec, n_time_bins=n_time_bins, n_freq_bins=n_freq_bins)
