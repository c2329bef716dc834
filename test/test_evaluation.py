"""The property and identity protocols on seeded synthetic data (real parts, small sizes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import synthetic_dataset

from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import EvaluationError
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.identity import run_identity_protocol
from ikt_ros.evaluation.metrics import mean_accuracy_delta, summarize
from ikt_ros.evaluation.plots import plot_report
from ikt_ros.evaluation.property import run_property_protocol
from ikt_ros.evaluation.setup import EvalSetup, resolve_pairs


def test_mda_is_the_mean_drop_over_the_smallest_counts() -> None:
    assert mean_accuracy_delta(80.0, {4: 50.0, 10: 60.0, 76: 80.0}, m=2) == pytest.approx(25.0)
    assert summarize([0.5, 1.0]) == {"mean": 75.0, "std": 25.0, "per_fold": [50.0, 100.0]}


@pytest.fixture(scope="module")
def target() -> FeatureDataset:
    return synthetic_dataset("tgt", behaviors=("hold",), noise=1.5, seed=1)


def _setup(target: FeatureDataset, **kw: object) -> EvalSetup:
    pairs = resolve_pairs(target, "tgt", None, None, None, None)
    return EvalSetup(target=target, target_robot="tgt", task="weight", pairs=pairs, **kw)  # type: ignore[arg-type]


def test_property_protocol_report_layout_and_learning_curve(target: FeatureDataset,
                                                           tmp_path: Path) -> None:
    folds = make_folds(target.objects("tgt"), "weight", n_folds=2, seed=0)
    report = run_property_protocol(_setup(target), ["baseline"], folds, [4, 20, 76], jobs=1,
                                   progress=False)
    assert report["task"] == "weight" and report["protocol"] == "property"
    assert report["counts"] == [4, 20, 76]
    per = report["methods"]["baseline"]
    assert set(per) == {"4", "20", "76"}
    assert len(per["76"]["per_fold"]) == 2
    assert set(per["76"]["contexts"]) == {"hold-audio", "hold-effort", "hold-force"}
    # more objects help, and A_all equals training on all 76 training objects
    assert per["76"]["mean"] > per["4"]["mean"]
    assert report["a_all"]["mean"] == pytest.approx(per["76"]["mean"])
    assert report["mDA"]["baseline"] > 0
    png = plot_report(report, tmp_path / "curve.png")
    assert png.stat().st_size > 10_000


def test_parallel_run_gives_the_same_numbers(target: FeatureDataset) -> None:
    folds = make_folds(target.objects("tgt"), "weight", n_folds=2, seed=0)
    one = run_property_protocol(_setup(target), ["baseline"], folds, [10], jobs=1,
                                progress=False)
    two = run_property_protocol(_setup(target), ["baseline"], folds, [10], jobs=2,
                                progress=False)
    assert one["methods"] == two["methods"]


def test_counts_beyond_the_training_objects_are_refused(target: FeatureDataset) -> None:
    folds = make_folds(target.objects("tgt"), "weight", n_folds=1, seed=0)
    with pytest.raises(EvaluationError, match=r"outside 1\.\.76"):
        run_property_protocol(_setup(target), ["baseline"], folds, [80], progress=False)
    with pytest.raises(EvaluationError, match="need --source"):
        run_property_protocol(_setup(target), ["kema"], folds, [4], progress=False)


def test_identity_protocol_recognises_objects_and_reports_mda(target: FeatureDataset) -> None:
    pairs = resolve_pairs(target, "tgt", None, None, None, None)
    setup = EvalSetup(target=target, target_robot="tgt", task="object", pairs=pairs)
    report = run_identity_protocol(setup, ["baseline"], [1, 4], repeats=1, progress=False)
    assert report["protocol"] == "identity"
    per = report["methods"]["baseline"]
    assert len(per["1"]["per_fold"]) == 5  # 5 trial folds x 1 repetition
    assert per["4"]["mean"] >= per["1"]["mean"]
    assert per["4"]["mean"] > 100 / 12 * 2  # far above chance with 12 objects
    assert np.isfinite(report["mDA"]["baseline"])
