"""Feature dataset store: building, saving, loading, validation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import small_config, synthetic_dataset

from ikt_ros.dataset import FeatureDataset, labeled_rows, merge
from ikt_ros.errors import DatasetError
from ikt_ros.records import Context


def test_round_trip_preserves_every_block(tmp_path: Path) -> None:
    ds = synthetic_dataset(objects=12, trials=3)
    ds.save(tmp_path / "ds")
    back = FeatureDataset.load(tmp_path / "ds")
    assert back.robots == ["toy"]
    assert back.contexts("toy") == ds.contexts("toy")
    for c in ds.contexts("toy"):
        a, b = ds.block("toy", c), back.block("toy", c)
        np.testing.assert_array_equal(a.X, b.X)
        np.testing.assert_array_equal(a.objects, b.objects)
        np.testing.assert_array_equal(a.trials, b.trials)
    assert back.feature_config("toy").config_hash() == ds.feature_config("toy").config_hash()


def test_files_are_plain_json_and_npz_without_pickle(tmp_path: Path) -> None:
    synthetic_dataset(objects=4, trials=2).save(tmp_path / "ds")
    index = json.loads((tmp_path / "ds" / "index.json").read_text())
    assert index["format"] == "ikt_ros.dataset" and index["version"] == 1
    with np.load(tmp_path / "ds" / "arrays.npz", allow_pickle=False) as npz:
        assert all(npz[k].dtype != object for k in npz.files)


def test_tampered_arrays_are_refused(tmp_path: Path) -> None:
    synthetic_dataset(objects=4, trials=2).save(tmp_path / "ds")
    path = tmp_path / "ds" / "arrays.npz"
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match="checksum"):
        FeatureDataset.load(tmp_path / "ds")


def test_an_edited_index_is_refused_and_an_old_one_without_its_checksum_loads(
        tmp_path: Path) -> None:
    ds = synthetic_dataset(objects=4, trials=2)
    ds.save(tmp_path / "ds")
    index_path = tmp_path / "ds" / "index.json"
    index = json.loads(index_path.read_text())
    audio = [b for b in index["blocks"] if b["context"].endswith("-audio")]
    first, second = audio[0], audio[1]  # two behaviors' audio blocks: same shape
    assert first["context"] != second["context"] and first["dim"] == second["dim"]
    first["context"], second["context"] = second["context"], first["context"]  # swapped labels
    index_path.write_text(json.dumps(index))
    with pytest.raises(DatasetError, match=r"index\.json: checksum mismatch"):
        FeatureDataset.load(tmp_path / "ds")
    del index["index_sha256"]  # as written before the index had a checksum
    first["context"], second["context"] = second["context"], first["context"]
    index_path.write_text(json.dumps(index))
    back = FeatureDataset.load(tmp_path / "ds")
    assert back.contexts("toy") == ds.contexts("toy")
    first["rows"] += 1  # shapes are checked against the arrays even without the checksum
    index_path.write_text(json.dumps(index))
    with pytest.raises(DatasetError, match=f"index says {first['rows']} rows"):
        FeatureDataset.load(tmp_path / "ds")


def test_wrong_version_and_missing_index_are_refused(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="not a feature dataset"):
        FeatureDataset.load(tmp_path)
    synthetic_dataset(objects=4, trials=2).save(tmp_path / "ds")
    index_path = tmp_path / "ds" / "index.json"
    index = json.loads(index_path.read_text())
    index["version"] = 99
    index_path.write_text(json.dumps(index))
    with pytest.raises(DatasetError, match="version 99"):
        FeatureDataset.load(tmp_path / "ds")


def test_add_validates_shapes_duplicates_and_values() -> None:
    ds = FeatureDataset()
    with pytest.raises(DatasetError, match="add_robot"):
        ds.add("r", Context("shake", "force"), np.zeros((1, 30)), ["a-b-1g"], [0])
    ds.add_robot("r", small_config())
    with pytest.raises(DatasetError, match="feature config gives 30"):
        ds.add("r", Context("shake", "force"), np.zeros((1, 29)), ["a-b-1g"], [0])
    with pytest.raises(DatasetError, match="NaN"):
        ds.add("r", Context("shake", "force"), np.full((1, 30), np.nan), ["a-b-1g"], [0])
    # a cast that would change the values silently is refused, naming the block
    with pytest.raises(DatasetError, match=r"r/shake-force: features of dtype complex128"):
        ds.add("r", Context("shake", "force"), np.full((1, 30), 1 + 2j), ["a-b-1g"], [0])
    with pytest.raises(DatasetError, match=r"r/shake-force: trial numbers: expected whole"):
        ds.add("r", Context("shake", "force"), np.zeros((1, 30)), ["a-b-1g"], [1.5])
    with pytest.raises(DatasetError, match=r"trial numbers of dtype datetime64"):
        ds.add("r", Context("shake", "force"), np.zeros((1, 30)), ["a-b-1g"],
               np.zeros(1, dtype="datetime64[s]"))
    ds.add("r", Context("shake", "force"), np.zeros((1, 30), dtype=np.float32), ["a-b-1g"],
           [0.0])
    with pytest.raises(DatasetError, match="duplicate trial 0"):
        ds.add("r", Context("shake", "force"), np.ones((1, 30)), ["a-b-1g"], [0])
    with pytest.raises(DatasetError, match="other feature configuration"):
        ds.add_robot("r", small_config(joints=4))


def test_summary_counts_objects_and_trials() -> None:
    ds = synthetic_dataset(objects=10, trials=4, behaviors=("drop",))
    summary = ds.summary()
    assert summary["robots"] == ["toy"]
    assert summary["contexts"]["drop-effort"] == {
        "dim": 30, "objects": 10, "trials": 40, "trials_per_object": {"min": 4, "max": 4}
    }


def test_labeled_rows_follow_the_given_object_order_and_trial_filters() -> None:
    ds = synthetic_dataset(objects=6, trials=5, behaviors=("hold",))
    names = ds.objects("toy")
    picked = [names[3], names[0]]
    rows = labeled_rows(ds, "toy", Context("hold", "force"), picked, "weight")
    assert list(rows.groups) == [names[3]] * 5 + [names[0]] * 5
    assert rows.y[0] == names[3].split("-")[2]
    rows = labeled_rows(ds, "toy", Context("hold", "force"), picked, "object", trial_subset=[1, 3])
    assert list(rows.trials) == [1, 3, 1, 3]
    with pytest.raises(DatasetError, match="no trials"):
        labeled_rows(ds, "toy", Context("hold", "force"), ["blue-rice-999g"], "weight")


def test_merge_combines_robots_and_rejects_unknown_robot() -> None:
    a = synthetic_dataset("a", objects=3, trials=2, behaviors=("hold",))
    b = synthetic_dataset("b", objects=3, trials=2, behaviors=("hold",))
    both = merge([a, b])
    assert both.robots == ["a", "b"]
    with pytest.raises(DatasetError, match="one robot, found 2"):
        both.single_robot()
    with pytest.raises(DatasetError, match="not in the dataset"):
        both.feature_config("c")
