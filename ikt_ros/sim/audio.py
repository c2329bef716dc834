"""Sound of one trial at the microphone, synthesised on the audio time axis (float, then S16LE).

Sources, each driven by the physics at the joint rate and interpolated to the audio rate ``fs``:

- motor hum: ``a(t) sum_h h^-rho sin(h phi(t) + phi_h)``, ``phi = 2 pi cumsum(f0) / fs`` with
  ``f0 = f_idle + k_f s(t)`` following the summed joint speed ``s``; amplitude
  ``a = a_idle + k_s s + k_l |tau|``; a gear whine at ``k_w s`` Hz; fan noise (Baxter is loud);
- gripper motor: a tone with two harmonics while the fingers move;
- contents: hits at a Poisson rate ``lambda(t) = rate (m_c / 0.1)^0.8 max(|a_rel| - a_0, 0)``
  drawn per sample, each ringing the content's impulse response (damped modes plus a noise band,
  :data:`ikt_ros.sim.objects.CONTENT_MODELS`): rice a dense high hiss, pasta sparse clicks, marbles
  and dices sharp impacts, nuts and bolts metallic rings, buttons soft low clicks, empty nothing;
- impacts: when a dropped object lands (``t = t_release + sqrt(2 h / g)``), the container's modes
  with amplitude ``~ (m / 0.15 kg)^0.6 v / 2``, damped by the fill, plus a burst of content hits
  and a bounce; a soft thump when lower sets the object down; a click when the gripper closes;
- scraping while pushing: band-passed noise with amplitude ``~ roughness v (m g)^0.2``;
- the room: low-passed background noise of random level and colour, sometimes a transient.

The microphone scales by its gain (and the trial's gain jitter), tilts the spectrum, adds its
self-noise and clips to [-1, 1] before conversion to signed 16-bit samples.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy import fft as sp_fft
from scipy import signal

from ikt_ros.records import F32Array, F64Array
from ikt_ros.sim.behaviors import TrialPlan, fall_height_m, fall_time_s
from ikt_ros.sim.objects import CONTAINER_MODES, ContentModel, ObjectPhysics
from ikt_ros.sim.physics import SoundDrivers
from ikt_ros.sim.robots import SimRobot


@dataclass(frozen=True)
class AudioEvents:
    """Times (s from the trial start) of sound events, or None: release, touchdown, closure."""

    release_s: float | None
    touchdown_s: float | None
    closure_s: float | None


def _uniform_noise(rng: np.random.Generator, n: int) -> F32Array:
    """Zero-mean, unit-variance white noise ``(n,)`` (uniform; cheaper than Gaussian draws)."""
    u = rng.random(n, dtype=np.float32)
    return np.asarray((u - np.float32(0.5)) * np.float32(np.sqrt(12.0)), dtype=np.float32)


def _band_noise(
    rng: np.random.Generator, n: int, low_hz: float, high_hz: float, fs: float
) -> F64Array:
    """White noise of length ``n`` restricted to ``[low_hz, high_hz]`` (unit rms), via the FFT."""
    spec = np.fft.rfft(rng.normal(0.0, 1.0, n))
    freqs = np.fft.rfftfreq(n, 1.0 / fs)
    spec[(freqs < low_hz) | (freqs > high_hz)] = 0.0
    out = np.fft.irfft(spec, n)
    rms = float(np.sqrt(np.mean(out**2))) or 1.0
    return np.asarray(out / rms, dtype=float)


def _modes(
    t: F64Array, modes: tuple[tuple[float, float, float], ...], pitch: float, damp: float
) -> F64Array:
    """Sum of damped sinusoids ``a exp(-t / (d damp)) sin(2 pi f pitch t)`` over ``t`` (s)."""
    out = np.zeros_like(t)
    for freq, decay, amp in modes:
        out += amp * np.exp(-t / (decay * damp)) * np.sin(2.0 * np.pi * freq * pitch * t)
    return out


def hit_kernel(
    content: ContentModel, timbre: float, fs: float, rng: np.random.Generator
) -> F64Array:
    """One content hit's impulse response ``(K,)`` (peak-normalised)."""
    n = max(int(content.kernel_s * fs), 8)
    t = np.arange(n) / fs
    pitch = timbre * rng.uniform(0.92, 1.08)
    out = _modes(t, content.modes, pitch, 1.0)
    low, high, decay, amp = content.noise
    out += amp * np.exp(-t / decay) * _band_noise(rng, n, low * pitch, high * pitch, fs)
    peak = float(np.max(np.abs(out))) or 1.0
    return np.asarray(out / peak, dtype=float)


SHIFT_RATE = 12.0
"""Settling hits per second per m/s^2 of container acceleration (for 100 g of contents)."""

N_KERNELS = 3
"""Hits of one trial ring one of this many slightly different impulse responses."""


def content_hits(
    content: ContentModel,
    timbre: float,
    rate: F32Array,
    level: F32Array,
    fs: float,
    rng: np.random.Generator,
) -> F32Array:
    """Poisson hits at ``rate`` ``(N,)`` hits/s with amplitude ``level`` ``(N,)``, rung out.

    Each hit rings one of :data:`N_KERNELS` impulse responses (one FFT convolution for all).
    """
    n = rate.size
    idx = np.flatnonzero(rng.random(n, dtype=np.float32) < np.minimum(rate / fs, 0.5))
    if idx.size == 0:
        return np.zeros(n, dtype=np.float32)
    kernels = np.stack([hit_kernel(content, timbre, fs, rng) for _ in range(N_KERNELS)])
    trains = np.zeros((N_KERNELS, n), dtype=np.float32)
    trains[rng.integers(0, N_KERNELS, idx.size), idx] = level[idx] * rng.lognormal(
        0.0, 0.6, idx.size
    )
    size = sp_fft.next_fast_len(n + kernels.shape[1] - 1, real=True)
    spec = sp_fft.rfft(trains, size, axis=1) * sp_fft.rfft(kernels.astype(np.float32), size)
    return np.asarray(sp_fft.irfft(spec.sum(axis=0), size)[:n], dtype=np.float32)


def _impact(
    obj: ObjectPhysics, speed_ms: float, fs: float, rng: np.random.Generator, length_s: float
) -> F64Array:
    """The container hitting the table at ``speed_ms`` (m/s): its modes, damped by the fill."""
    t = np.arange(int(length_s * fs)) / fs
    fill = obj.content_kg / 0.15
    amp = 0.35 * (obj.mass_kg / 0.15) ** 0.6 * speed_ms / 2.0
    thump = _modes(t, CONTAINER_MODES, obj.timbre / (1.0 + 0.12 * fill), 1.0 / (1.0 + 2.5 * fill))
    click = np.exp(-t / 0.0015) * rng.normal(0.0, 1.0, t.size)
    return np.asarray(amp * (thump + 0.4 * click), dtype=float)


def _add_at(out: F32Array, start: int, part: F64Array) -> None:
    """Add ``part`` into ``out`` from sample ``start`` (clipped at the end)."""
    if 0 <= start < out.size:
        stop = min(out.size, start + part.size)
        out[start:stop] += part[: stop - start].astype(np.float32)


@functools.lru_cache(maxsize=1024)
def _iir(kind: str, cutoff: tuple[float, ...], order: int, fs: float) -> tuple[F64Array, F64Array]:
    """Cached Butterworth coefficients (``kind`` = ``lowpass`` or ``bandpass``).

    Room to keep them all: the room's cutoffs are rounded to 10 Hz in 300-3000 Hz (271
    values, :func:`_room`), per microphone rate; with 32 entries nearly every trial designed
    its filter again (2 % of a session's simulation)."""
    wn = cutoff[0] if len(cutoff) == 1 else list(cutoff)
    b, a = signal.butter(order, wn, btype=kind, fs=fs)
    return np.asarray(b, dtype=float), np.asarray(a, dtype=float)


def _room(amp: float, n: int, fs: float, rng: np.random.Generator) -> F32Array:
    """Background noise of the room ``(n,)``.

    Low-passed noise of random level and colour and, with probability 0.35, a transient burst
    (50-200 ms of band noise) at a random time.
    """
    level = amp * rng.lognormal(0.0, 0.5)
    cutoff = float(np.exp(rng.uniform(np.log(300.0), np.log(3000.0))))
    b, a = _iir("lowpass", (round(cutoff, -1),), 1, fs)
    out = np.float32(level) * signal.lfilter(b, a, _uniform_noise(rng, n)).astype(np.float32)
    if rng.random() < 0.35:
        length = int(rng.uniform(0.05, 0.2) * fs)
        low = float(rng.uniform(200.0, 2000.0))
        burst = _band_noise(rng, length, low, min(low * rng.uniform(2.0, 4.0), 0.45 * fs), fs)
        burst *= amp * rng.uniform(3.0, 15.0) * np.hanning(length)
        _add_at(out, int(rng.integers(0, max(n - length, 1))), burst)
    return np.asarray(out, dtype=np.float32)


def _resample_drivers(
    drivers: SoundDrivers, drivers_t_s: F64Array, n: int, fs: float
) -> F32Array:
    """Linear interpolation of the six drivers to ``n`` audio samples: ``(6, n)`` float32."""
    stacked = np.stack(
        [
            drivers.speed, drivers.load, drivers.rattle, drivers.shift, drivers.scrape,
            drivers.gripper,
        ]
    )
    n_t = drivers_t_s.size
    ratio = n // n_t if n_t else 0
    uniform = n_t > 1 and abs(drivers_t_s[1] - drivers_t_s[0] - ratio / fs) < 1e-9
    if uniform and ratio * n_t == n and drivers_t_s[0] == 0.0:
        # A whole number of audio samples per driver sample: interpolate by broadcasting.
        x = stacked.astype(np.float32)
        nxt = np.concatenate([x[:, 1:], x[:, -1:]], axis=1)
        frac = (np.arange(ratio, dtype=np.float32) / np.float32(ratio))[None, None, :]
        out = x[:, :, None] + (nxt - x)[:, :, None] * frac
        return np.asarray(out.reshape(stacked.shape[0], n), dtype=np.float32)
    t = np.arange(n) / fs
    return np.stack([np.interp(t, drivers_t_s, row) for row in stacked]).astype(np.float32)


def synthesise(
    robot: SimRobot,
    obj: ObjectPhysics,
    plan: TrialPlan,
    drivers: SoundDrivers,
    drivers_t_s: F64Array,
    events: AudioEvents,
    n_samples: int,
    fs: float,
    rng: np.random.Generator,
) -> npt.NDArray[np.int16]:
    """The microphone signal ``(n_samples,)`` S16 of one trial segment (see module docs).

    ``drivers`` are sampled at ``drivers_t_s`` ``(T,)`` s (uniform) from the segment start.
    Synthesis runs in float32.
    """
    sound = robot.sound
    t = np.arange(n_samples) / fs
    speed, load, rattle, shift, scrape, gripper = _resample_drivers(
        drivers, drivers_t_s, n_samples, fs
    )
    two_pi = 2.0 * np.pi

    # Motor hum and gear whine follow the joint speed (phases wrapped, then float32).
    f0 = sound.hum_hz + sound.hum_hz_per_speed * speed.astype(float)
    phi = np.mod(two_pi * np.cumsum(f0) / fs, two_pi).astype(np.float32)
    amp = sound.hum_amp + sound.hum_amp_per_speed * speed + sound.hum_amp_per_load * load
    hum = np.zeros(n_samples, dtype=np.float32)
    for h in range(1, sound.hum_harmonics + 1):
        offset = np.float32(rng.uniform(0.0, two_pi))
        hum += np.float32(h**-sound.hum_rolloff) * np.sin(np.float32(h) * phi + offset)
    out = (amp * hum).astype(np.float32)
    whine_hz = np.minimum(sound.whine_hz_per_speed * speed.astype(float), 0.4 * fs)
    whine_phi = np.mod(two_pi * np.cumsum(whine_hz) / fs, two_pi).astype(np.float32)
    out += np.float32(sound.whine_amp_per_speed) * speed * np.sin(whine_phi)
    fan_b, fan_a = _iir("lowpass", (sound.fan_cutoff_hz,), 1, fs)
    fan = signal.lfilter(fan_b, fan_a, _uniform_noise(rng, n_samples))
    out += np.float32(sound.fan_amp) * fan.astype(np.float32)

    # Gripper motor.
    grip = np.clip(gripper / np.float32(2.0), 0.0, 1.0)
    if grip.any():
        g_phi = np.mod(two_pi * sound.gripper_hz * t, two_pi).astype(np.float32)
        tone = np.sin(g_phi) + 0.4 * np.sin(2 * g_phi) + 0.2 * np.sin(3 * g_phi)
        out += np.float32(sound.gripper_amp) * grip * tone

    # Contents: rattle while moved, and a burst of hits when a dropped object lands.
    content = obj.content
    has_content = content is not None and obj.content_kg > 0
    hit_rate = np.zeros(n_samples, dtype=np.float32)
    hit_level = np.zeros(n_samples, dtype=np.float32)
    mass_factor = (obj.content_kg / 0.1) ** 0.8
    if content is not None and has_content:
        excess = np.maximum(rattle - np.float32(content.threshold), 0.0)
        hit_rate += np.float32(content.rate * mass_factor) * excess
        level = plan.rattle_gain * content.hit_amp * (obj.content_kg / 0.1) ** 0.25
        hit_level += np.float32(level) * np.sqrt(
            np.clip(rattle / np.float32(4.0 * content.threshold), 0.2, 2.0)
        )
        # Moved gently (picked, lowered, pushed), the contents settle and creak: sparse, soft
        # hits at a rate following the container's acceleration, with no threshold (their
        # loudness is the quietest rattle's).
        hit_rate += np.float32(SHIFT_RATE * mass_factor) * shift
    if events.release_s is not None:
        height = fall_height_m(robot, obj)
        t_imp = events.release_s + fall_time_s(height)
        speed_ms = float(np.sqrt(2.0 * 9.81 * height))
        i0 = round(t_imp * fs)
        _add_at(out, i0, _impact(obj, speed_ms, fs, rng, 0.25))
        bounce = 0.55 if content is None else 0.3 / (1.0 + obj.content_kg / 0.1)
        i1 = i0 + int(rng.uniform(0.05, 0.09) * fs)
        _add_at(out, i1, bounce * _impact(obj, speed_ms * 0.5, fs, rng, 0.15))
        if content is not None and has_content:
            burst = np.where(t >= t_imp, np.exp(-np.maximum(t - t_imp, 0.0) / 0.08), 0.0)
            hit_rate += (40.0 * content.rate * mass_factor * burst).astype(np.float32)
            hit_level += (1.5 * content.hit_amp * burst).astype(np.float32)
    if content is not None and has_content:
        out += content_hits(content, obj.timbre, hit_rate, hit_level, fs, rng)
    if events.touchdown_s is not None:
        _add_at(out, round(events.touchdown_s * fs), 0.12 * _impact(obj, 0.3, fs, rng, 0.1))
    if events.closure_s is not None:
        n_click = int(0.004 * fs)
        click = np.exp(-np.arange(n_click) / (0.0008 * fs)) * rng.normal(0.0, 1.0, n_click)
        _add_at(out, round(events.closure_s * fs), 0.02 * click)

    # Scraping while pushing.
    if scrape.any():
        b, a = _iir("bandpass", (250.0, 3500.0), 2, fs)
        noise = signal.lfilter(b, a, _uniform_noise(rng, n_samples)).astype(np.float32)
        weight = (obj.mass_kg * 9.81) ** 0.2
        gain = np.float32(0.12 * plan.roughness * weight)
        out += gain * np.clip(scrape / np.float32(0.2), 0.0, 1.5) * noise

    out += _room(sound.room_amp, n_samples, fs, rng)

    # Microphone.
    out *= np.float32(sound.mic_gain * plan.audio_gain)
    tilt = sound.mic_tilt
    if tilt > 0:
        out = signal.lfilter([1.0 - tilt], [1.0, -tilt], out).astype(np.float32)
    elif tilt < 0:
        out = signal.lfilter([1.0, tilt], [1.0 + tilt], out).astype(np.float32)
    out += np.float32(sound.mic_noise) * _uniform_noise(rng, n_samples)
    pcm = np.round(np.clip(out, -1.0, 1.0) * np.float32(32767.0))
    return np.asarray(pcm, dtype=np.int16)
