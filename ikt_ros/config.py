"""Robot profiles and feature configurations, loaded from ``config/<robot>.yaml``.

A :class:`FeatureConfig` says exactly how feature vectors were computed; its :meth:`hash
<FeatureConfig.config_hash>` is stored in every dataset and model bundle so that a model refuses
features computed differently. A :class:`RobotProfile` adds what a robot's streams look like:
topic names, joint names in feature order, nominal rates.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import yaml

from ikt_ros.errors import ConfigError
from ikt_ros.files import read_bounded
from ikt_ros.limits import (
    MAX_ABS_EFFORT,
    MAX_ABS_FORCE,
    MAX_CONFIG_BYTES,
    MAX_JOINTS,
    MAX_N_FFT,
    MAX_N_MELS,
    MAX_SAMPLE_RATE_HZ,
    MAX_STREAM_RATE_HZ,
    MAX_TIME_BINS,
    MAX_TOP_DB,
    MAX_TRIAL_S,
    MAX_YAML_DEPTH,
    MAX_YAML_NODES,
    MIN_N_FFT,
)

FEATURE_CONFIG_VERSION = 1
PLAUSIBLE: dict[str, float] = {"effort": MAX_ABS_EFFORT, "force": MAX_ABS_FORCE}
"""Default plausible sensor magnitudes (a profile's ``plausible`` section overrides them)."""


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
        """Inverse of :meth:`to_dict`, checked by :func:`validate_feature_dict`."""
        return validate_feature_dict(data, where, "feature_config")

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
    """Topic names of a robot's streams; an empty name turns a sensor stream off."""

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
    plausible: Mapping[str, float] = field(default_factory=lambda: dict(PLAUSIBLE))
    """Largest plausible magnitude per sensor (``effort``: N m, ``force``: N); finite values
    beyond it are counted as implausible and dropped at extraction."""

    @property
    def joints(self) -> tuple[str, ...]:
        """Joint names in feature order."""
        return self.features.joints

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str) -> RobotProfile:
        """Build a profile from parsed YAML with :func:`validate_profile_dict`."""
        return validate_profile_dict(data, where)


# ---------------------------------------------------------------------------------------------
# The profile schema (issue 13, class 6): one validation for every door that reads a profile or
# a feature configuration (profiles, dataset indexes, bundle manifests, `ikt profile check`).
# Every message names the file and the key path (``features.audio.n_fft``).

_MISSING = object()
_TOPIC = re.compile(r"/?[A-Za-z_~][A-Za-z0-9_]*(/[A-Za-z_][A-Za-z0-9_]*)*")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")
_JOINT = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_./:-]{0,127}")
STREAMS = ("joint_states", "wrench", "audio")
"""Keys of a profile's ``rates_hz``."""
FORCE_AXES = ("x", "y", "z")


def _show(value: Any) -> str:
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"{str(value).lower()} (a boolean)"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, (list, tuple)):
        return "a list"
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _fail(where: str, path: str, message: str) -> ConfigError:
    return ConfigError(f"{where}: {path}: {message}")


def _mapping(value: Any, where: str, path: str, known: Sequence[str]) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise _fail(where, path, f"expected a mapping, got {_show(value)}")
    for key in value:
        if not isinstance(key, str) or key not in known:
            raise _fail(where, f"{path}.{key}" if path else str(key),
                        f"unknown key (expected one of: {', '.join(known)})")
    return value


def _int(value: Any, where: str, path: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(where, path, f"expected an integer in [{lo}, {hi}], got {_show(value)}")
    if not lo <= value <= hi:
        raise _fail(where, path, f"{value} is outside [{lo}, {hi}]")
    return value


def _float(value: Any, where: str, path: str, lo: float, hi: float, *,
           open_lo: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(where, path, f"expected a number, got {_show(value)}")
    number = float(value)
    low_ok = number > lo if open_lo else number >= lo
    if not (math.isfinite(number) and low_ok and number <= hi):
        bracket = "(" if open_lo else "["
        raise _fail(where, path, f"{value!r} is outside {bracket}{lo:g}, {hi:g}]")
    return number


def _text(value: Any, where: str, path: str, pattern: re.Pattern[str], expected: str) -> str:
    if not isinstance(value, str):
        raise _fail(where, path, f"expected {expected}, got {_show(value)}")
    if not pattern.fullmatch(value):
        raise _fail(where, path, f"{_show(value)} is not {expected}")
    return value


def _names(value: Any, where: str, path: str, pattern: re.Pattern[str], expected: str,
           most: int) -> tuple[str, ...]:
    if not isinstance(value, (list, tuple)) or not value:
        raise _fail(where, path, f"expected a non-empty list of {expected}, got {_show(value)}")
    if len(value) > most:
        raise _fail(where, path, f"{len(value)} entries, at most {most} are supported")
    names = tuple(_text(v, where, f"{path}[{i}]", pattern, expected)
                  for i, v in enumerate(value))
    if len(set(names)) != len(names):
        raise _fail(where, path, "entries must be unique")
    return names


def _get(data: Mapping[str, Any], key: str, default: Any) -> Any:
    value = data.get(key, _MISSING)
    return default if value is _MISSING else value


def validate_feature_dict(data: Any, where: str, path: str = "features") -> FeatureConfig:
    """A :class:`FeatureConfig` from parsed data, checked against the schema.

    Raises :class:`ConfigError` ``"<where>: <key path>: <what was expected>"``.
    """
    d = _mapping(data, where, path, ("joints", "audio", "haptic", "force_axes", "version"))
    if "joints" not in d:
        raise _fail(where, f"{path}.joints", "required key is missing")
    joints = _names(d["joints"], where, f"{path}.joints", _JOINT, "joint names", MAX_JOINTS)
    a_path = f"{path}.audio"
    a = _mapping(_get(d, "audio", {}), where, a_path,
                 [f.name for f in fields(AudioFeatureConfig)])
    base = AudioFeatureConfig()
    n_fft = _int(_get(a, "n_fft", base.n_fft), where, f"{a_path}.n_fft", MIN_N_FFT, MAX_N_FFT)
    n_mels = _int(_get(a, "n_mels", base.n_mels), where, f"{a_path}.n_mels", 1, MAX_N_MELS)
    audio = AudioFeatureConfig(
        sample_rate_hz=_int(_get(a, "sample_rate_hz", base.sample_rate_hz), where,
                            f"{a_path}.sample_rate_hz", 1, MAX_SAMPLE_RATE_HZ),
        n_fft=n_fft,
        hop_length=_int(_get(a, "hop_length", base.hop_length), where,
                        f"{a_path}.hop_length", 1, n_fft),
        n_mels=n_mels,
        n_time_bins=_int(_get(a, "n_time_bins", base.n_time_bins), where,
                         f"{a_path}.n_time_bins", 1, MAX_TIME_BINS),
        n_freq_bins=_int(_get(a, "n_freq_bins", base.n_freq_bins), where,
                         f"{a_path}.n_freq_bins (at most n_mels)", 1, n_mels),
        top_db=_float(_get(a, "top_db", base.top_db), where, f"{a_path}.top_db", 0.0,
                      MAX_TOP_DB),
    )
    h = _mapping(_get(d, "haptic", {}), where, f"{path}.haptic", ("n_time_bins",))
    haptic = HapticFeatureConfig(n_time_bins=_int(
        _get(h, "n_time_bins", HapticFeatureConfig.n_time_bins), where,
        f"{path}.haptic.n_time_bins", 1, MAX_TIME_BINS))
    axes = _names(_get(d, "force_axes", list(FORCE_AXES)), where, f"{path}.force_axes",
                  re.compile("[xyz]"), "axes x, y, z", 3)
    version = _int(_get(d, "version", FEATURE_CONFIG_VERSION), where, f"{path}.version",
                   FEATURE_CONFIG_VERSION, FEATURE_CONFIG_VERSION)
    return FeatureConfig(joints=joints, audio=audio, haptic=haptic, force_axes=axes,
                         version=version)


PROFILE_KEYS = ("robot", "topics", "rates_hz", "max_trial_s", "features", "joints", "plausible")
"""Top-level keys of a robot profile (``joints`` may stand beside ``features``)."""


def validate_profile_dict(data: Any, where: str) -> RobotProfile:
    """A :class:`RobotProfile` from parsed YAML, checked against the whole schema.

    Types, ranges (:mod:`ikt_ros.limits`), required keys and unknown keys are checked; the
    error is :class:`ConfigError` ``"<where>: <key path>: <what was expected>"``. The public
    entry point for any tool that checks a profile (``ikt profile check``).
    """
    d = _mapping(data, where, "(top level)", PROFILE_KEYS)
    if "robot" not in d:
        raise _fail(where, "robot", "required key is missing")
    name = _text(d["robot"], where, "robot", _NAME,
                 "a robot name (letters, digits, '_', '.', '-'; at most 64)")
    feats = dict(_mapping(_get(d, "features", {}), where, "features",
                          ("joints", "audio", "haptic", "force_axes", "version")))
    if "joints" in d:
        if "joints" in feats:
            raise _fail(where, "joints", "given twice (here and under features)")
        feats["joints"] = d["joints"]
    features = validate_feature_dict(feats, where)
    t = _mapping(_get(d, "topics", {}), where, "topics", [f.name for f in fields(TopicConfig)])
    # An empty sensor topic turns that stream off (``ikt profile init`` writes one for a stream
    # the robot's bags lack); the events topic is always needed.
    topics = TopicConfig(**{k: v if v == "" and k != "events" else
                            _text(v, where, f"topics.{k}", _TOPIC, "a ROS topic name")
                            for k, v in t.items()})
    r = _mapping(_get(d, "rates_hz", {}), where, "rates_hz", STREAMS)
    rates = {k: _float(v, where, f"rates_hz.{k}", 0.0, MAX_STREAM_RATE_HZ)
             for k, v in r.items()}
    max_trial_s = _float(_get(d, "max_trial_s", 60.0), where, "max_trial_s", 0.0, MAX_TRIAL_S)
    p = _mapping(_get(d, "plausible", {}), where, "plausible", tuple(PLAUSIBLE))
    plausible = {**PLAUSIBLE, **{k: _float(v, where, f"plausible.{k}", 0.0, 1e12)
                                 for k, v in p.items()}}
    return RobotProfile(name=name, features=features, topics=topics, rates_hz=rates,
                        max_trial_s=max_trial_s, source=where, plausible=plausible)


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
    if path.is_file() or (os.path.lexists(path) and not path.is_dir()):
        return path  # a FIFO or device is refused by load_yaml, not taken for a name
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


class _BoundedLoader(yaml.SafeLoader):
    """PyYAML's safe loader with a bound on nesting depth (checked while composing, before the
    recursive composer can exhaust the stack)."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        self._depth += 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise _YamlTooBig(f"nested deeper than {MAX_YAML_DEPTH} levels")
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


class _YamlTooBig(Exception):
    """A YAML document over one of the limits."""


def _expanded_size(root: yaml.Node) -> int:
    """Number of nodes of ``root`` with every alias expanded, stopping at the bound.

    An alias is the same node object as its anchor, so sizes are memoised by identity and a
    billion-laughs document is measured in linear time; a node inside itself is refused.
    """
    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(node: yaml.Node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in active:
            raise _YamlTooBig("an alias refers to a node that contains it")
        active.add(key)
        total = 1
        if isinstance(node, yaml.SequenceNode):
            total += sum(size(child) for child in node.value)
        elif isinstance(node, yaml.MappingNode):
            total += sum(size(k) + size(v) for k, v in node.value)
        active.discard(key)
        if total > MAX_YAML_NODES:
            raise _YamlTooBig(f"more than {MAX_YAML_NODES} nodes once aliases are expanded")
        sizes[key] = total
        return total

    return size(root)


def parse_yaml(text: str, where: str) -> Any:
    """Parse YAML text safely, within :data:`~ikt_ros.limits.MAX_YAML_DEPTH` and
    :data:`~ikt_ros.limits.MAX_YAML_NODES`; :class:`ConfigError` naming ``where``."""
    try:
        loader = _BoundedLoader(text)  # its reader checks the characters already
    except yaml.YAMLError as err:
        raise ConfigError(f"{where}: invalid YAML ({' '.join(str(err).split())})") from err
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_size(node)
        return loader.construct_document(node)
    except _YamlTooBig as err:
        raise ConfigError(f"{where}: YAML refused: {err}") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"{where}: invalid YAML ({' '.join(str(err).split())})") from err
    except (TypeError, ValueError) as err:  # e.g. an unhashable mapping key
        raise ConfigError(f"{where}: invalid YAML ({err})") from err
    finally:
        loader.dispose()


def load_yaml(path: Path) -> Any:
    """Read and parse a YAML file (profile or node parameters) within the limits.

    The file must be a regular file (:func:`ikt_ros.files.read_bounded`) of at most
    :data:`~ikt_ros.limits.MAX_CONFIG_BYTES` of UTF-8 text; :class:`ConfigError` naming the
    file otherwise.
    """
    data = read_bounded(path, MAX_CONFIG_BYTES, error=ConfigError, what="YAML file")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not UTF-8 text (byte 0x{data[err.start]:02x} at offset "
                          f"{err.start})") from err
    return parse_yaml(text, str(path))


def load_profile(name_or_path: str) -> RobotProfile:
    """Load a robot profile by name (``ur5``, ``baxter``) or path."""
    path = find_config_file(name_or_path)
    return RobotProfile.from_dict(load_yaml(path), str(path))
