"""The profile schema and the bounded YAML loader (ikt_ros.config, issue 13 class 6).

Every door that reads a profile (``load_profile``, ``RobotProfile.from_dict``, the feature
configuration stored in datasets and bundles) and every node parameters file goes through one
validation; a bad value is a :class:`ConfigError` naming the file and the key path.
"""

from __future__ import annotations

import copy
import math
import os
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ikt_ros.cli import main
from ikt_ros.config import (
    FeatureConfig,
    load_profile,
    load_yaml,
    parse_yaml,
    validate_profile_dict,
)
from ikt_ros.errors import ConfigError
from ikt_ros.runtime.params import load_params_file

BOUNDED = settings(max_examples=150, deadline=None, derandomize=True,
                   suppress_health_check=[HealthCheck.too_slow])
UR5: dict[str, Any] = yaml.safe_load(
    (Path(__file__).resolve().parents[1] / "config" / "ur5.yaml").read_text(encoding="utf-8"))


def _with(path: str, value: Any) -> dict[str, Any]:
    """The UR5 profile with the key at dotted ``path`` set to ``value``."""
    doc = copy.deepcopy(UR5)
    *parents, last = path.split(".")
    node = doc
    for key in parents:
        node = node[key]
    node[last] = value
    return doc


@pytest.mark.parametrize(("path", "value", "message"), [
    ("robot", None, "robot: expected a robot name"),
    ("features.audio.n_fft", 1.5, "features.audio.n_fft: expected an integer"),
    ("features.audio.n_fft", 1_000_000_000, "features.audio.n_fft: 1000000000 is outside"),
    ("features.audio.n_time_bins", 1_000_000_000, "features.audio.n_time_bins: 1000000000"),
    ("features.audio.n_time_bins", True, "expected an integer in [1, 1000], got true"),
    ("features.audio.top_db", math.nan, "features.audio.top_db: nan is outside"),
    ("features.audio.sample_rate_hz", "16000", "sample_rate_hz: expected an integer"),
    ("features.force_axes", [], "features.force_axes: expected a non-empty list"),
    ("features.force_axes", ["x", "w"], "features.force_axes[1]"),
    ("features.joints", ["a", "a"], "features.joints: entries must be unique"),
    ("features.audio", [1, 2], "features.audio: expected a mapping, got a list"),
    ("features.audio.n_ftt", 512, "features.audio.n_ftt: unknown key"),
    ("topics.wrench", 5, "topics.wrench: expected a ROS topic name, got 5"),
    ("topics.wrench", "not a topic", "topics.wrench: 'not a topic' is not a ROS topic name"),
    ("rates_hz.audio", 1e12, "rates_hz.audio: 1000000000000.0 is outside (0, 384000]"),
    ("rates_hz.audio", "fast", "rates_hz.audio: expected a number"),
    ("max_trial_s", -1, "max_trial_s: -1 is outside"),
    ("max_trial_s", math.inf, "max_trial_s: inf is outside"),
])
def test_profile_schema_names_the_key_path(path: str, value: Any, message: str) -> None:
    with pytest.raises(ConfigError) as err:
        validate_profile_dict(_with(path, value), "p.yaml")
    assert str(err.value).startswith("p.yaml: ") and message in str(err.value)


def test_profile_of_the_wrong_shape_or_missing_keys() -> None:
    for doc, message in (([1, 2], "(top level): expected a mapping, got a list"),
                         ({"features": UR5["features"]}, "robot: required key is missing"),
                         ({"robot": "r"}, "features.joints: required key is missing"),
                         ({**UR5, "rates": {}}, "rates: unknown key")):
        with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
            validate_profile_dict(doc, "p.yaml")


def test_the_shipped_profiles_and_stored_configurations_validate() -> None:
    for name in ("ur5", "baxter"):
        profile = load_profile(name)
        again = FeatureConfig.from_dict(profile.features.to_dict(), "stored")
        assert again.config_hash() == profile.features.config_hash()


def test_stored_feature_configuration_uses_the_same_schema() -> None:
    doc = load_profile("ur5").features.to_dict()
    doc["audio"]["n_fft"] = 10**12
    with pytest.raises(ConfigError, match=r"manifest.json: feature_config.audio.n_fft"):
        FeatureConfig.from_dict(doc, "manifest.json")


def test_yaml_bombs_and_deep_nesting_are_refused() -> None:
    laughs = "a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 10)}]\n"
        for p, c in zip("abcdefgh", "bcdefghi", strict=True))
    with pytest.raises(ConfigError, match="more than 100000 nodes once aliases are expanded"):
        parse_yaml(laughs, "bomb.yaml")
    with pytest.raises(ConfigError, match="nested deeper than 32 levels"):
        parse_yaml("[" * 10_000 + "]" * 10_000, "deep.yaml")
    with pytest.raises(ConfigError, match="an alias refers to a node that contains it"):
        parse_yaml("a: &a [1, *a]\n", "loop.yaml")
    assert parse_yaml("a: &a [1, 2]\nb: *a\n", "ok.yaml") == {"a": [1, 2], "b": [1, 2]}
    with pytest.raises(ConfigError, match="invalid YAML"):
        parse_yaml("!!python/object:os.system ls", "tag.yaml")
    with pytest.raises(ConfigError, match="invalid YAML"):  # found by test_fuzz
        parse_yaml("robot: ur\x005\n", "nul.yaml")


def test_non_utf8_fifo_and_huge_files_are_refused(tmp_path: Path) -> None:
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes("robot: caf\xe9\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=r"not UTF-8 text \(byte 0xe9 at offset 10\)"):
        load_yaml(bad)
    fifo = tmp_path / "fifo.yaml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="is a FIFO"):
        load_profile(str(fifo))  # returns at once: the FIFO is never read
    huge = tmp_path / "huge.yaml"
    with huge.open("wb") as fh:
        fh.truncate(3 << 30)  # sparse: nothing is allocated
    with pytest.raises(ConfigError, match="more than the 1048576-byte limit"):
        load_yaml(huge)


def test_node_parameter_files_use_the_same_loader(tmp_path: Path) -> None:
    bomb = tmp_path / "params.yaml"
    bomb.write_text("a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 10)}]\n"
        for p, c in zip("abcdefgh", "bcdefghi", strict=True)), encoding="utf-8")
    with pytest.raises(ConfigError, match="aliases are expanded"):
        load_params_file(bomb)
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"node:\n  ros__parameters:\n    x: \xff\xfe\n")
    with pytest.raises(ConfigError, match="not UTF-8 text"):
        load_params_file(binary)


def test_a_bad_profile_on_the_command_line_is_one_line_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    profile = tmp_path / "robot.yaml"
    profile.write_text(yaml.safe_dump(_with("features.haptic.n_time_bins", True)),
                       encoding="utf-8")
    code = main(["extract", str(tmp_path / "none.mcap"), "--robot", str(profile),
                 "-o", str(tmp_path / "ds")])
    err = capsys.readouterr().err
    assert code == ConfigError.exit_code and "Traceback" not in err
    assert "features.haptic.n_time_bins: expected an integer" in err
    assert not (tmp_path / "ds").exists()


_LEAVES = [("robot",), ("max_trial_s",), ("topics", "audio"), ("rates_hz", "wrench"),
           ("features", "joints"), ("features", "force_axes"), ("features", "haptic"),
           ("features", "audio", "n_fft"), ("features", "audio", "hop_length"),
           ("features", "audio", "n_mels"), ("features", "audio", "n_freq_bins"),
           ("features", "audio", "top_db"), ("features", "audio", "sample_rate_hz")]
_HOSTILE = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=20),
    st.lists(st.one_of(st.integers(), st.text(max_size=5)), max_size=4),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
)


@BOUNDED
@given(leaf=st.sampled_from(_LEAVES), value=_HOSTILE)
def test_any_value_anywhere_validates_in_range_or_names_its_key(
    leaf: tuple[str, ...], value: Any
) -> None:
    doc = _with(".".join(leaf), value)
    try:
        profile = validate_profile_dict(doc, "p.yaml")
    except ConfigError as err:
        assert str(err).startswith(f"p.yaml: {leaf[0]}")
        return
    features = profile.features
    features.validate()
    a = features.audio
    assert 16 <= a.n_fft <= 65_536 and 1 <= a.hop_length <= a.n_fft
    assert 1 <= a.n_freq_bins <= a.n_mels <= 512 and math.isfinite(a.top_db)
    assert all(0 < r <= 384_000 for r in profile.rates_hz.values())
    assert 0 < profile.max_trial_s <= 3600 and profile.name and profile.name != "None"
    assert sum(features.dims().values()) <= 1000 * (64 + 3) + 1000 * 512
