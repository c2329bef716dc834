"""The importer of the published discretized format and its restricted unpickler."""

from __future__ import annotations

import io
import pickle
from pathlib import Path

import numpy as np
import pytest

from ikt_ros.config import load_profile
from ikt_ros.errors import DatasetError, UnsafePickleError
from ikt_ros.io.upstream import import_upstream, safe_load_pickle

SIDE_EFFECT = Path("/tmp/ikt_hostile_pickle_ran")


class _Hostile:
    """Unpickling this calls os.system: the way a malicious pickle runs code."""

    def __reduce__(self) -> tuple[object, tuple[str]]:
        import os

        return (os.system, (f"touch {SIDE_EFFECT}",))


def _write_upstream(tmp_path: Path, objects: list[str], dim: int = 30) -> tuple[Path, Path]:
    rng = np.random.default_rng(0)
    data = {
        "shake": {"force": {i: rng.normal(size=(1, 5, dim)) for i in range(len(objects))}},
        "look": {"camera_rgb_image_raw": {0: np.zeros((1, 5, 64), dtype=np.float32)}},
    }
    meta = {"grasp": {"objects": set(objects), "trials": {"trial-0"}}}
    data_path, meta_path = tmp_path / "data.bin", tmp_path / "meta.bin"
    data_path.write_bytes(pickle.dumps(data))
    meta_path.write_bytes(pickle.dumps(meta))
    return data_path, meta_path


def test_hostile_pickle_is_refused_and_executes_nothing(tmp_path: Path) -> None:
    SIDE_EFFECT.unlink(missing_ok=True)
    path = tmp_path / "evil.bin"
    path.write_bytes(pickle.dumps({"shake": _Hostile()}))
    with pytest.raises(UnsafePickleError, match=r"posix\.system|os\.system|nothing was executed"):
        safe_load_pickle(path)
    assert not SIDE_EFFECT.exists()


@pytest.mark.parametrize("payload", [b"not a pickle at all", b""])
def test_garbage_is_a_clear_dataset_error(tmp_path: Path, payload: bytes) -> None:
    path = tmp_path / "bad.bin"
    path.write_bytes(payload)
    with pytest.raises(DatasetError, match=r"bad\.bin"):
        safe_load_pickle(path)


def test_plain_data_and_numpy_arrays_load() -> None:
    buf = io.BytesIO(pickle.dumps({"a": {1, 2}, "b": [np.arange(3.0)]}))
    from ikt_ros.io.upstream import RestrictedUnpickler

    out = RestrictedUnpickler(buf, "mem").load()
    assert out["a"] == {1, 2}
    np.testing.assert_array_equal(out["b"][0], [0.0, 1.0, 2.0])


def test_import_maps_object_index_to_sorted_names(tmp_path: Path) -> None:
    objects = ["red-rice-50g", "blue-rice-50g", "green-empty-22g"]
    data_path, meta_path = _write_upstream(tmp_path, objects)
    profile = load_profile("ur5")
    ds = import_upstream(data_path, meta_path, "ur5", profile.features)
    block = ds.block("ur5", ds.contexts("ur5")[0])
    raw = pickle.loads(data_path.read_bytes())
    # index 0 is the first name in sorted order
    np.testing.assert_allclose(block.X[block.objects == "blue-rice-50g"],
                               raw["shake"]["force"][0][0])
    assert [c.key for c in ds.contexts("ur5")] == ["shake-force"]


def test_import_rejects_wrong_dimension(tmp_path: Path) -> None:
    data_path, meta_path = _write_upstream(tmp_path, ["red-rice-50g"], dim=31)
    with pytest.raises(DatasetError, match="31 features per row"):
        import_upstream(data_path, meta_path, "ur5", load_profile("ur5").features)


def test_real_ur5_file_imports(ur5_upstream_files: tuple[Path, Path]) -> None:
    data, meta = ur5_upstream_files
    ds = import_upstream(data, meta, "ur5", load_profile("ur5").features)
    summary = ds.summary()
    assert len(summary["contexts"]) == 21
    assert summary["contexts"]["shake-audio"]["dim"] == 100
    assert summary["contexts"]["pick-effort"]["dim"] == 60
    assert summary["contexts"]["drop-force"] == {
        "dim": 30, "objects": 95, "trials": 475, "trials_per_object": {"min": 5, "max": 5}
    }
