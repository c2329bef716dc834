"""On the published UR5 features (skipped when ../shared is absent): the recogniser's floor."""

from __future__ import annotations

from pathlib import Path

import pytest

from ikt_ros.config import load_profile
from ikt_ros.dataset import FeatureDataset
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.property import run_property_protocol
from ikt_ros.evaluation.setup import EvalSetup, resolve_pairs
from ikt_ros.io.upstream import import_upstream

pytestmark = pytest.mark.real_data


@pytest.fixture(scope="module")
def ur5(ur5_upstream_files: tuple[Path, Path]) -> FeatureDataset:
    data, meta = ur5_upstream_files
    return import_upstream(data, meta, "ur5", load_profile("ur5").features)


@pytest.mark.parametrize("task,floor", [("weight", 85.0), ("content", 72.0)])
def test_default_recogniser_with_all_training_objects(ur5: FeatureDataset, task: str,
                                                      floor: float) -> None:
    pairs = resolve_pairs(ur5, "ur5", None, None, None, None)
    assert len(pairs) == 21
    setup = EvalSetup(target=ur5, target_robot="ur5", task=task, pairs=pairs)
    folds = make_folds(ur5.objects("ur5"), task, n_folds=2, seed=0)
    report = run_property_protocol(setup, ["baseline"], folds, [76], jobs=2, progress=False)
    assert report["a_all"]["mean"] >= floor
