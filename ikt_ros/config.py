"""Robot profiles and feature configurations, loaded from ``config/<robot>.yaml``.

A :class:`FeatureConfig` says exactly how feature vectors were computed; its :meth:`hash
<FeatureConfig.config_hash>` is stored in every dataset and model bundle so that a model refuses
features computed differently. A :class:`RobotProfile` adds what a robot's streams look like:
topic names, joint names in feature order, nominal rates.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import yaml

from ikt_ros.errors import ConfigError

FEATURE_CONFIG_VERSION = 1


@dataclass(frozen=True)
class AudioFeatureConfig:
    """Log-mel spectro-temporal histogram settings (METHOD.md, "Features")."""

    sample_rate_hz: int = 44100
    n_fft: int = 1024
    hop_length: int = 512
    n_mels: int = 60
    n_time_bins: int = 10
    n_freq_bins: int = 10
    top_db: float = 80.0


@dataclass(frozen=True)
class HapticFeatureConfig:
    """Temporal binning of effort (per joint) and force (x, y, z)."""

    n_time_bins: int = 10


@dataclass(frozen=True)
class FeatureConfig:
    """Everything that determines the feature vectors of one robot.

    ``joints`` fixes the effort channel order (effort dim = ``n_time_bins * len(joints)``).
    """

    joints: tuple[str, ...]
    audio: AudioFeatureConfig = field(default_factory=AudioFeatureConfig)
    haptic: HapticFeatureConfig = field(default_factory=HapticFeatureConfig)
    force_axes: tuple[str, ...] = ("x", "y", "z")
    version: int = FEATURE_CONFIG_VERSION

    def dims(self) -> dict[str, int]:
        """Feature vector length per modality."""
        return {
            "audio": self.audio.n_time_bins * self.audio.n_freq_bins,
            "effort": self.haptic.n_time_bins * len(self.joints),
            "force": self.haptic.n_time_bins * len(self.force_axes),
        }

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-ready form (tuples become lists)."""
        plain: dict[str, Any] = json.loads(json.dumps(asdict(self)))
        return plain

    def config_hash(self) -> str:
        """SHA-256 of the canonical JSON form: equal hashes mean identical feature pipelines."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "feature config") -> FeatureConfig:
        """Inverse of :meth:`to_dict`; raises :class:`ConfigError` naming ``where``."""
        try:
            audio = AudioFeatureConfig(**dict(data.get("audio", {})))
            haptic = HapticFeatureConfig(**dict(data.get("haptic", {})))
            joints = tuple(str(j) for j in data["joints"])
            axes = tuple(str(a) for a in data.get("force_axes", ("x", "y", "z")))
            version = int(data.get("version", FEATURE_CONFIG_VERSION))
        except (KeyError, TypeError, ValueError) as err:
            raise ConfigError(f"{where}: invalid feature configuration ({err})") from err
        config = cls(joints=joints, audio=audio, haptic=haptic, force_axes=axes, version=version)
        config.validate(where)
        return config

    def validate(self, where: str = "feature config") -> None:
        """Raise :class:`ConfigError` if any setting is out of range."""
        a = self.audio
        checks = [
            (len(self.joints) > 0, "joints must not be empty"),
            (len(set(self.joints)) == len(self.joints), "joint names must be unique"),
            (a.sample_rate_hz > 0, "audio.sample_rate_hz must be > 0"),
            (a.n_fft > 0 and a.hop_length > 0, "audio.n_fft and audio.hop_length must be > 0"),
            (a.n_mels >= a.n_freq_bins > 0, "need audio.n_mels >= audio.n_freq_bins > 0"),
            (a.n_time_bins > 0, "audio.n_time_bins must be > 0"),
            (self.haptic.n_time_bins > 0, "haptic.n_time_bins must be > 0"),
            (self.version == FEATURE_CONFIG_VERSION, f"version must be {FEATURE_CONFIG_VERSION}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ConfigError(f"{where}: {message}")


@dataclass(frozen=True)
class TopicConfig:
    """Topic names of a robot's streams."""

    joint_states: str = "/joint_states"
    wrench: str = "/wrench"
    audio: str = "/audio/audio_stamped"
    audio_info: str = "/audio/audio_info"
    events: str = "/ikt/behavior_events"


@dataclass(frozen=True)
class RobotProfile:
    """One robot: its name, topics, nominal rates and feature configuration.

    ``rates_hz`` holds nominal stream rates (``joint_states``, ``wrench``, ``audio``), used by the
    simulator and by ``ikt inspect`` to flag drops. ``max_trial_s`` bounds a trial's duration (and
    therefore the memory a streaming segmenter holds).
    """

    name: str
    features: FeatureConfig
    topics: TopicConfig = field(default_factory=TopicConfig)
    rates_hz: Mapping[str, float] = field(default_factory=dict)
    max_trial_s: float = 60.0
    source: str = ""

    @property
    def joints(self) -> tuple[str, ...]:
        """Joint names in feature order."""
        return self.features.joints

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str) -> RobotProfile:
        """Build a profile from parsed YAML; raises :class:`ConfigError` naming ``where``."""
        if not isinstance(data, Mapping) or "robot" not in data:
            raise ConfigError(f"{where}: expected a mapping with a 'robot' key")
        feats = dict(data.get("features", {}))
        if "joints" not in feats:
            feats["joints"] = data.get("joints", [])
        features = FeatureConfig.from_dict(feats, where)
        try:
            topics = TopicConfig(**dict(data.get("topics", {})))
            rates = {str(k): float(v) for k, v in dict(data.get("rates_hz", {})).items()}
            max_trial_s = float(data.get("max_trial_s", 60.0))
        except (TypeError, ValueError) as err:
            raise ConfigError(f"{where}: {err}") from err
        if max_trial_s <= 0:
            raise ConfigError(f"{where}: max_trial_s must be > 0")
        return cls(
            name=str(data["robot"]),
            features=features,
            topics=topics,
            rates_hz=rates,
            max_trial_s=max_trial_s,
            source=where,
        )


def config_dirs() -> list[Path]:
    """Where robot profiles are looked up: the source tree, then the installed share folder."""
    dirs = [Path(__file__).resolve().parent.parent / "config"]
    dirs.append(Path(sys.prefix) / "share" / "ikt_ros" / "config")
    try:  # A sourced ROS workspace: ament's index knows the share folder.
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory("ikt_ros")) / "config")
    except Exception:  # noqa: BLE001 - ament is optional; any failure means "not installed".
        pass
    return dirs


def find_config_file(name_or_path: str) -> Path:
    """Resolve ``ur5`` / ``ur5.yaml`` / a path to an existing profile file."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    stem = name_or_path if name_or_path.endswith(".yaml") else f"{name_or_path}.yaml"
    for folder in config_dirs():
        candidate = folder / stem
        if candidate.is_file():
            return candidate
    known = sorted({p.stem for d in config_dirs() if d.is_dir() for p in d.glob("*.yaml")})
    raise ConfigError(
        f"robot profile {name_or_path!r}: no such file, and not a known profile "
        f"(known: {', '.join(known) or 'none'})"
    )


def load_yaml(path: Path) -> Any:
    """Parse a YAML file; raises :class:`ConfigError` naming the file on failure."""
    try:
        with path.open(encoding="utf-8") as handle:
            return yaml.safe_load(handle)
    except OSError as err:
        raise ConfigError(f"{path}: cannot read ({err.strerror})") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: invalid YAML ({err})") from err


def load_profile(name_or_path: str) -> RobotProfile:
    """Load a robot profile by name (``ur5``, ``baxter``) or path."""
    path = find_config_file(name_or_path)
    return RobotProfile.from_dict(load_yaml(path), str(path))
