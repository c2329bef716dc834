"""The research commands end to end: import-upstream, info, evaluate, train (real CLI)."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import numpy as np
import pytest
from conftest import synthetic_dataset

from ikt_ros.bundle import load_bundle
from ikt_ros.catalogue import catalogue
from ikt_ros.cli import main
from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import EXIT_CODES


def _write_upstream(tmp_path: Path) -> tuple[Path, Path]:
    rng = np.random.default_rng(0)
    names = sorted(catalogue())
    data = {b: {m: {i: rng.normal(size=(1, 5, d)) for i in range(len(names))}
                for m, d in (("audio", 100), ("effort", 60), ("force", 30))}
            for b in ("hold", "shake")}
    meta = {"grasp": {"objects": set(names)}}
    (tmp_path / "d.bin").write_bytes(pickle.dumps(data))
    (tmp_path / "m.bin").write_bytes(pickle.dumps(meta))
    return tmp_path / "d.bin", tmp_path / "m.bin"


def test_import_then_info_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    d, m = _write_upstream(tmp_path)
    assert main(["import-upstream", str(d), "--metadata", str(m), "--robot", "ur5",
                 "-o", str(tmp_path / "ds")]) == 0
    capsys.readouterr()
    assert main(["info", str(tmp_path / "ds"), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["robots"] == ["ur5"]
    assert info["contexts"]["shake-effort"] == {
        "dim": 60, "objects": 95, "trials": 475, "trials_per_object": {"min": 5, "max": 5}
    }
    assert info["arrays_sha256"] == FeatureDataset.load(tmp_path / "ds").arrays_sha256
    assert main(["info", str(tmp_path / "ds")]) == 0
    text = capsys.readouterr().out
    assert "shake-audio" in text and f"arrays sha256 {info['arrays_sha256']}" in text


def test_user_errors_are_one_line_with_the_documented_exit_code(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    evil = tmp_path / "evil.bin"
    evil.write_bytes(b"cos\nsystem\n(S'true'\ntR.")
    code = main(["import-upstream", str(evil), "--metadata", str(evil), "--robot", "ur5",
                 "-o", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == EXIT_CODES["UnsafePickleError"]
    assert "refused to load global os.system" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()
    code = main(["info", str(tmp_path / "missing")])
    assert code == EXIT_CODES["DatasetError"]
    assert "not a feature dataset" in capsys.readouterr().err


def test_evaluate_writes_report_and_plot(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    synthetic_dataset("toy", behaviors=("hold",)).save(tmp_path / "ds")
    out, png = tmp_path / "r.json", tmp_path / "r.png"
    assert main(["evaluate", "--target", str(tmp_path / "ds"), "--task", "content",
                 "--counts", "7,20", "--repeats", "2", "--jobs", "1", "--quiet",
                 "--json", str(out), "--plot", str(png)]) == 0
    report = json.loads(out.read_text())
    assert report["counts"] == [7, 20]
    stored = FeatureDataset.load(tmp_path / "ds")
    assert report["datasets"] == {"target": {
        "robot": "toy", "dataset": str(tmp_path / "ds"),
        "dataset_sha256": stored.arrays_sha256,
        "feature_config_hash": stored.feature_config("toy").config_hash()}, "sources": []}
    assert set(report["methods"]["baseline"]) == {"7", "20"}
    assert {"mean", "std"} <= set(report["a_all"])
    assert png.stat().st_size > 10_000
    assert "A_all" in capsys.readouterr().out
    code = main(["evaluate", "--target", str(tmp_path / "ds"), "--task", "object",
                 "--json", str(tmp_path / "object.json")])
    assert code == EXIT_CODES["ConfigError"]
    # The first run's report is not overwritten without --overwrite.
    code = main(["evaluate", "--target", str(tmp_path / "ds"), "--task", "content",
                 "--json", str(out)])
    assert code == EXIT_CODES["OutputError"]


def test_train_writes_a_loadable_bundle(tmp_path: Path) -> None:
    synthetic_dataset("a", objects=30, behaviors=("hold",), seed=1, mixing_seed=1).save(
        tmp_path / "src")
    synthetic_dataset("b", objects=30, behaviors=("hold",), seed=2, mixing_seed=2).save(
        tmp_path / "tgt")
    objects = tmp_path / "objects.txt"
    objects.write_text("\n".join(sorted(catalogue())[:10]) + "\n")
    assert main(["train", "--source", str(tmp_path / "src"), "--target", str(tmp_path / "tgt"),
                 "--method", "kema", "--task", "weight", "--target-objects", str(objects),
                 "--source-context", "hold-force", "--target-context", "hold-effort",
                 "-o", str(tmp_path / "bundle")]) == 0
    bundle = load_bundle(tmp_path / "bundle")
    assert bundle.manifest["method"] == "kema"
    assert bundle.manifest["target_objects"] == sorted(catalogue())[:10]
    assert bundle.contexts() == ["hold-effort"]
    assert bundle.manifest["tasks"]["weight"]["contexts"]["hold-effort"]["source_context"] == (
        "hold-force")
    code = main(["train", "--target", str(tmp_path / "tgt"), "--method", "edn",
                 "-o", str(tmp_path / "b2")])
    assert code == EXIT_CODES["ConfigError"]


def test_train_edn_patience_is_recorded_in_the_manifest(tmp_path: Path) -> None:
    synthetic_dataset("a", objects=20, behaviors=("hold",), seed=1, mixing_seed=1).save(
        tmp_path / "src")
    synthetic_dataset("b", objects=20, behaviors=("hold",), seed=2, mixing_seed=2).save(
        tmp_path / "tgt")
    objects = tmp_path / "objects.txt"
    objects.write_text("\n".join(sorted(catalogue())[:8]) + "\n")
    assert main(["train", "--source", str(tmp_path / "src"), "--target", str(tmp_path / "tgt"),
                 "--method", "edn", "--task", "weight", "--target-objects", str(objects),
                 "--source-context", "hold-force", "--target-context", "hold-force",
                 "--edn-epochs", "40", "--edn-patience", "10",
                 "-o", str(tmp_path / "bundle")]) == 0
    manifest = load_bundle(tmp_path / "bundle").manifest
    params = manifest["tasks"]["weight"]["contexts"]["hold-force"]["edn_params"]
    assert params["patience"] == 10 and params["epochs"] == 40 and params["validation"] == 0.2
