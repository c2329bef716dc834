"""Physical models of the catalogue objects: container, contents, and how contents move and sound.

An object is a plastic cylinder (about 22 g) partly filled with contents of mass
``m_c = m - m_container``. The contents are a second mass coupled to the container by a damped
spring: their acceleration follows the container's through a second-order low-pass filter
``H(s) = w^2 / (s^2 + 2 zeta w s + w^2)`` (``w = 2 pi natural_hz``), so granular contents (rice,
high ``zeta``) follow smoothly while loose pieces (marbles, low ``zeta``) lag and slosh. Pieces hit
the wall when the relative acceleration exceeds ``threshold`` (m/s^2); the hit rate is
``rate * (m_c / 0.1 kg)^0.8`` per (m/s^2) above it, each hit ringing the content's impulse
response (modes and a noise band, see :class:`ContentModel`).

Per object, a draw keyed by the object's name and a world seed (not the robot, not the session
seed, so every robot and session sees the same objects) adds small differences: the container's
mass, the exact fill, the contents' resonance and timbre.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from ikt_ros.catalogue import EMPTY_CONTENT, parse_object


@dataclass(frozen=True)
class ContentModel:
    """How one kind of content moves and sounds (SI units).

    ``modes``: ``(freq_hz, decay_s, amplitude)`` damped sinusoids of one hit; ``noise``:
    ``(low_hz, high_hz, decay_s, amplitude)`` a band of decaying noise in one hit; ``hit_amp``
    scales every hit, ``kernel_s`` is the length of one hit's impulse response.
    """

    natural_hz: float
    zeta: float
    threshold: float
    rate: float
    hit_amp: float
    modes: tuple[tuple[float, float, float], ...]
    noise: tuple[float, float, float, float]
    kernel_s: float


CONTENT_MODELS: dict[str, ContentModel] = {
    "rice": ContentModel(
        natural_hz=9.0, zeta=0.8, threshold=0.6, rate=260.0, hit_amp=0.006,
        modes=(), noise=(2500.0, 7800.0, 0.0015, 1.0), kernel_s=0.006,
    ),
    "pasta": ContentModel(
        natural_hz=6.0, zeta=0.5, threshold=1.2, rate=45.0, hit_amp=0.025,
        modes=((3100.0, 0.004, 0.5), (5200.0, 0.003, 0.3)),
        noise=(1500.0, 6000.0, 0.003, 0.8), kernel_s=0.015,
    ),
    "marbles": ContentModel(
        natural_hz=3.5, zeta=0.12, threshold=2.0, rate=7.0, hit_amp=0.07,
        modes=((3900.0, 0.010, 1.0), (6300.0, 0.006, 0.6), (2200.0, 0.008, 0.3)),
        noise=(800.0, 7000.0, 0.0008, 0.7), kernel_s=0.03,
    ),
    "dices": ContentModel(
        natural_hz=4.5, zeta=0.2, threshold=2.0, rate=10.0, hit_amp=0.06,
        modes=((3300.0, 0.005, 1.0), (5600.0, 0.003, 0.5)),
        noise=(800.0, 6000.0, 0.002, 0.6), kernel_s=0.02,
    ),
    "nutsandbolts": ContentModel(
        natural_hz=5.0, zeta=0.25, threshold=2.4, rate=9.0, hit_amp=0.06,
        modes=((2900.0, 0.030, 1.0), (4650.0, 0.022, 0.7), (7300.0, 0.015, 0.5)),
        noise=(1500.0, 7500.0, 0.001, 0.5), kernel_s=0.05,
    ),
    "buttons": ContentModel(
        natural_hz=7.0, zeta=0.45, threshold=1.5, rate=22.0, hit_amp=0.025,
        modes=((1400.0, 0.003, 0.6),), noise=(500.0, 3000.0, 0.003, 1.0), kernel_s=0.012,
    ),
}
"""Content physics, by content name (``empty`` has none)."""

CONTAINER_MODES: tuple[tuple[float, float, float], ...] = (
    (190.0, 0.045, 1.0),
    (640.0, 0.025, 0.55),
    (1850.0, 0.012, 0.35),
    (3900.0, 0.006, 0.15),
)
"""The empty container's impact resonances ``(freq_hz, decay_s, amplitude)``."""


@dataclass(frozen=True)
class ObjectPhysics:
    """One object: masses (kg), contents model and the per-object variations.

    ``mass_kg`` total, ``container_kg`` the cylinder alone, ``content_kg = mass - container``;
    ``content`` is ``None`` for an empty container; ``height_m`` the cylinder's height;
    ``timbre`` multiplies the contents' and container's mode frequencies, ``resonance`` the
    contents' natural frequency; ``friction`` the container-table friction coefficient.
    """

    name: str
    content_name: str
    mass_kg: float
    container_kg: float
    content_kg: float
    content: ContentModel | None
    height_m: float
    timbre: float
    resonance: float
    friction: float


def object_key(name: str) -> int:
    """A stable 32-bit key of an object name (CRC-32; Python's ``hash`` is salted)."""
    return zlib.crc32(name.encode("utf-8"))


def object_physics(name: str, world_seed: int = 0) -> ObjectPhysics:
    """The physical model of catalogue object ``name`` (ConfigError for a malformed name).

    Deterministic in ``(name, world_seed)``: independent of the robot and of the session seed,
    so every session of the same world explores the very same objects.
    """
    info = parse_object(name)
    rng = np.random.default_rng([world_seed, object_key(name), 7])
    container = 0.022 + rng.normal(0.0, 0.0006)
    mass = info.mass_g / 1000.0 + rng.normal(0.0, 0.0015)
    if info.content == EMPTY_CONTENT:
        mass = container
    content = None if info.content == EMPTY_CONTENT else CONTENT_MODELS.get(info.content)
    if content is None and info.content != EMPTY_CONTENT:
        # Unknown contents (a novel object): behave like a medium granular filling.
        content = CONTENT_MODELS["pasta"]
    return ObjectPhysics(
        name=name,
        content_name=info.content,
        mass_kg=float(mass),
        container_kg=float(min(container, mass)),
        content_kg=float(max(mass - container, 0.0)),
        content=content,
        height_m=0.12,
        timbre=float(np.exp(rng.normal(0.0, 0.20))),
        resonance=float(np.exp(rng.normal(0.0, 0.08))),
        friction=float(np.clip(rng.normal(0.38, 0.03), 0.2, 0.6)),
    )
