"""Model bundles: round trip, integrity checks, feature-configuration guard, prediction."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import small_config, synthetic_dataset
from faults_support import reseal

from ikt_ros.bundle import build_bundle, load_bundle
from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import BundleError, ModelError
from ikt_ros.records import Context
from ikt_ros.transfer import TransferOptions, train_transfer


@pytest.fixture(scope="module")
def data() -> tuple[FeatureDataset, FeatureDataset]:
    source = synthetic_dataset("src", objects=40, behaviors=("hold", "shake"), joints=4, seed=1,
                               mixing_seed=5)
    target = synthetic_dataset("tgt", objects=40, behaviors=("hold", "shake"), joints=3, seed=2,
                               mixing_seed=6)
    return source, target


@pytest.fixture(scope="module", params=["baseline", "kema", "gated"])
def bundle_dir(request: pytest.FixtureRequest, data: tuple[FeatureDataset, FeatureDataset],
               tmp_path_factory: pytest.TempPathFactory) -> Path:
    source, target = data
    pairs = [(c, c) for c in target.contexts("tgt")]
    objects = target.objects("tgt")[:20]
    models = {
        task: train_transfer(TransferOptions(method=request.param, task=task), target, "tgt",
                             objects, pairs, source=source, source_robot="src",
                             source_objects=source.objects("src"))
        for task in ("weight", "content")
    }
    bundle = build_bundle(models, target_robot="tgt", target_config=target.feature_config("tgt"),
                          source_robot="src", source_config=source.feature_config("src"),
                          target_objects=objects)
    return bundle.save(tmp_path_factory.mktemp("b") / "bundle")


def _features(target: FeatureDataset, behavior: str, row: int) -> dict[str, np.ndarray]:
    return {m: target.block("tgt", Context(behavior, m)).X[row] for m in ("audio", "effort",
                                                                           "force")}


def test_round_trip_predicts_identically(bundle_dir: Path,
                                         data: tuple[FeatureDataset, FeatureDataset]) -> None:
    _, target = data
    bundle = load_bundle(bundle_dir)
    assert bundle.tasks == ["weight", "content"]
    assert bundle.contexts("hold") == ["hold-audio", "hold-effort", "hold-force"]
    manifest = json.loads((bundle_dir / "manifest.json").read_text())
    assert manifest["format_version"] == 2
    assert set(manifest["files"]) >= {"arrays.npz"}
    hits = 0
    for row in range(0, 200, 5):
        feats = _features(target, "shake", row)
        p = bundle.predict("shake", feats, config_hash=bundle.feature_config_hash)
        assert set(p) == {"weight", "content"}
        est = p["weight"]
        assert est.label in est.classes
        assert sum(est.probabilities) == pytest.approx(1.0)
        truth = str(target.block("tgt", Context("shake", "force")).objects[row]).split("-")[2]
        hits += est.label == truth
    assert hits / 40 > 0.5  # far above the 25 % of chance
    # a subset of the modalities still predicts
    only_force = {"force": _features(target, "hold", 0)["force"]}
    assert bundle.predict("hold", only_force)["weight"].label


def test_predict_with_probabilities_equals_the_two_calls(
        bundle_dir: Path, data: tuple[FeatureDataset, FeatureDataset]) -> None:
    """The transfer node's one call gives exactly predict() and context_probabilities()."""
    from ikt_ros.bundle import _plain

    _, target = data
    bundle = load_bundle(bundle_dir)
    plain = {task: _plain(model) for task, model in bundle.models.items()}
    assert all(plain.values()) == (bundle.manifest["method"] != "gated")
    for behavior, row in (("shake", 0), ("hold", 7), ("shake", 31)):
        feats = _features(target, behavior, row)
        for given in (feats, {"force": feats["force"]}):
            estimates, probabilities = bundle.predict_with_probabilities(
                behavior, given, threshold=0.6)
            assert estimates == bundle.predict(behavior, given, threshold=0.6)
            expected = bundle.context_probabilities(behavior, given)
            assert probabilities.keys() == expected.keys()
            for task, per in expected.items():
                assert probabilities[task].keys() == per.keys()
                for key, p in per.items():
                    np.testing.assert_array_equal(probabilities[task][key], p)


def test_tampered_file_is_refused(bundle_dir: Path, tmp_path: Path) -> None:
    copy = tmp_path / "b"
    shutil.copytree(bundle_dir, copy)
    arrays = copy / "arrays.npz"
    payload = bytearray(arrays.read_bytes())
    payload[100] ^= 0x01
    arrays.write_bytes(bytes(payload))
    with pytest.raises(BundleError, match="SHA-256 mismatch"):
        load_bundle(copy)


def test_truncated_file_is_refused(bundle_dir: Path, tmp_path: Path) -> None:
    copy = tmp_path / "b"
    shutil.copytree(bundle_dir, copy)
    arrays = copy / "arrays.npz"
    arrays.write_bytes(arrays.read_bytes()[:1000])
    with pytest.raises(BundleError, match=r"arrays\.npz"):
        load_bundle(copy)


def test_wrong_format_version_is_refused(bundle_dir: Path, tmp_path: Path) -> None:
    copy = tmp_path / "b"
    shutil.copytree(bundle_dir, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["format_version"] = 3
    (copy / "manifest.json").write_text(json.dumps(manifest))
    reseal(copy)
    with pytest.raises(BundleError, match="format version 3"):
        load_bundle(copy)
    with pytest.raises(BundleError, match=r"no manifest\.json"):
        load_bundle(tmp_path)


def test_edited_feature_config_is_refused(bundle_dir: Path, tmp_path: Path) -> None:
    copy = tmp_path / "b"
    shutil.copytree(bundle_dir, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["feature_config"]["haptic"]["n_time_bins"] = 20
    (copy / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match=r"does not match manifest\.sha256"):
        load_bundle(copy)
    reseal(copy)
    with pytest.raises(BundleError, match="does not match its hash"):
        load_bundle(copy)


def test_mismatched_feature_configuration_and_bad_requests(
    bundle_dir: Path, data: tuple[FeatureDataset, FeatureDataset]
) -> None:
    _, target = data
    bundle = load_bundle(bundle_dir)
    feats = _features(target, "hold", 0)
    other = small_config(joints=5).config_hash()
    with pytest.raises(BundleError, match="does not match the bundle's"):
        bundle.predict("hold", feats, config_hash=other)
    with pytest.raises(ModelError, match="behavior 'wave'"):
        bundle.predict("wave", feats)
    with pytest.raises(ModelError, match="none of the modalities"):
        bundle.predict("hold", {})
    with pytest.raises(ModelError, match="expects 30"):
        bundle.predict("hold", {"force": np.zeros(12)})
    with pytest.raises(ModelError, match="empty"):
        bundle.predict("hold", {"force": np.zeros(0)})
