"""Seeded balanced folds and the folds file format."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ikt_ros.catalogue import catalogue, parse_object, task_label
from ikt_ros.errors import EvaluationError
from ikt_ros.evaluation.folds import load_folds, make_folds, save_folds


@pytest.mark.parametrize("task,n_classes", [("weight", 4), ("content", 7)])
def test_generated_folds_are_balanced_seeded_and_disjoint(task: str, n_classes: int) -> None:
    objects = list(catalogue())
    folds = make_folds(objects, task, n_folds=10, seed=3)
    assert folds == make_folds(objects, task, n_folds=10, seed=3)
    assert folds != make_folds(objects, task, n_folds=10, seed=4)
    for f in folds:
        assert len(f.train) == 76 and len(f.test) == 19
        assert not set(f.train) & set(f.test)
        pairs = {(parse_object(o).content, parse_object(o).weight) for o in f.test}
        assert len(pairs) == 19  # one test object per content-weight pair
        assert len({task_label(o, task) for o in f.train[:n_classes]}) == n_classes
        assert len({task_label(o, task) for o in f.test}) == n_classes


def test_folds_file_round_trip_and_validation(tmp_path: Path) -> None:
    objects = list(catalogue())
    folds = make_folds(objects, "weight", n_folds=2)
    save_folds(folds, tmp_path / "folds.json")
    assert load_folds(tmp_path / "folds.json", objects) == folds
    bad = {"fold_0": {"train": ["a-b-1g"], "test": [objects[1]]}}
    (tmp_path / "bad.json").write_text(json.dumps(bad))
    with pytest.raises(EvaluationError, match="not in the dataset: a-b-1g"):
        load_folds(tmp_path / "bad.json", objects)
    overlap = {"fold_0": {"train": [objects[0]], "test": [objects[0]]}}
    (tmp_path / "overlap.json").write_text(json.dumps(overlap))
    with pytest.raises(EvaluationError, match="in train and test"):
        load_folds(tmp_path / "overlap.json", objects)
    (tmp_path / "garbage.json").write_text("{")
    with pytest.raises(EvaluationError, match=r"garbage\.json"):
        load_folds(tmp_path / "garbage.json", objects)
