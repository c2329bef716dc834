"""Importer for the published discretized features of the original paper (read-only, safe).

The upstream files are pickles. They are opened only through :class:`RestrictedUnpickler`, which
resolves the handful of globals a numpy array needs and nothing else; any other global (the way a
hostile pickle runs code) raises :class:`UnsafePickleError` before anything is called. Before
that, the opcodes are checked (:func:`check_opcodes`): a damaged or hostile file can otherwise
make the C unpickler allocate gigabytes for one memo index (a denial of service, found by
test_fuzz.py); such a file is a :class:`DatasetError`.

Format (METHOD.md, "The real data we have"): ``dataset[behavior][modality][object_index]`` is a
float array ``(1, trials, D)``; ``object_index`` is the position of the name in
``sorted(metadata['grasp']['objects'])``. The ``look`` behavior (visual) is skipped.
"""

from __future__ import annotations

import io
import pickle
import pickletools
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ikt_ros.files import read_bounded
from ikt_ros.limits import MAX_ARRAY_FILE_BYTES

try:  # numpy >= 2 moved the pickle helpers to numpy._core; numpy.core warns there.
    from numpy._core import multiarray as _multiarray
except ImportError:  # pragma: no cover - numpy 1.x
    from numpy.core import multiarray as _multiarray  # type: ignore[no-redef]

from ikt_ros.config import FeatureConfig
from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import DatasetError, UnsafePickleError
from ikt_ros.records import BEHAVIORS, MODALITIES, Context

_ALLOWED_GLOBALS: dict[tuple[str, str], Any] = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("numpy.core.multiarray", "_reconstruct"): _multiarray._reconstruct,
    ("numpy._core.multiarray", "_reconstruct"): _multiarray._reconstruct,
    ("numpy.core.multiarray", "scalar"): _multiarray.scalar,
    ("numpy._core.multiarray", "scalar"): _multiarray.scalar,
    ("builtins", "set"): set,
    ("builtins", "frozenset"): frozenset,
}
"""The only globals a pickle may reference: what numpy arrays, sets and scalars need."""


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that refuses every global outside :data:`_ALLOWED_GLOBALS`."""

    def __init__(self, file: io.BufferedIOBase, where: str) -> None:
        super().__init__(file)
        self._where = where

    def find_class(self, module: str, name: str) -> Any:
        try:
            return _ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise UnsafePickleError(
                f"{self._where}: refused to load global {module}.{name}; only plain data "
                "(dicts, lists, sets, numpy arrays) is accepted, nothing was executed"
            ) from None


_MEMO_SLACK = 1024
"""How far ahead of the memo entries stored so far a memo index may point (a pickler writes
them in order: 0, 1, 2, ...)."""


def check_opcodes(payload: bytes, where: str) -> None:
    """Walk the opcodes of ``payload`` without running them; :class:`DatasetError` if unsound.

    Refuses what no pickler writes and what would make unpickling allocate without bound: a memo
    index far beyond the entries stored so far. Unknown or cut-off opcodes are refused too.
    """
    stored = 0
    try:
        with warnings.catch_warnings():  # a damaged STRING opcode warns of bad escapes
            warnings.simplefilter("ignore", DeprecationWarning)
            ops = list(pickletools.genops(payload))
        for opcode, arg, pos in ops:
            if opcode.name == "MEMOIZE":
                stored += 1
            elif opcode.name in ("PUT", "BINPUT", "LONG_BINPUT"):
                index = int(arg) if isinstance(arg, (int, str)) else 0
                if index > stored + _MEMO_SLACK:
                    raise DatasetError(f"{where}: not a readable pickle (memo index {index} at "
                                       f"byte {pos}, {stored} entries stored: damaged or "
                                       "hostile)")
                stored = max(stored, index + 1)
    except DatasetError:
        raise
    except Exception as err:  # ValueError and friends: a damaged file
        raise DatasetError(f"{where}: not a readable pickle ({type(err).__name__}: {err})") \
            from err


def safe_load_pickle(path: str | Path) -> Any:
    """Load a pickle of plain data through :class:`RestrictedUnpickler`."""
    p = Path(path)
    payload = read_bounded(p, MAX_ARRAY_FILE_BYTES, error=DatasetError, what="pickle")
    check_opcodes(payload, str(p))
    try:
        return RestrictedUnpickler(io.BytesIO(payload), str(p)).load()
    except UnsafePickleError:
        raise
    except Exception as err:  # any unpickling failure means a bad file for us
        raise DatasetError(f"{p}: not a readable pickle ({type(err).__name__}: {err})") from err


def import_upstream(
    dataset_path: str | Path,
    metadata_path: str | Path,
    robot: str,
    feature_config: FeatureConfig,
) -> FeatureDataset:
    """Convert the published ``dataset_discretized.bin`` (+ metadata) to a :class:`FeatureDataset`.

    ``feature_config`` describes how upstream computed the features (the robot's profile); its
    dimensions are checked against the arrays.
    """
    data = safe_load_pickle(dataset_path)
    meta = safe_load_pickle(metadata_path)
    objects = _object_names(meta, Path(metadata_path))
    if not isinstance(data, Mapping):
        raise DatasetError(f"{dataset_path}: expected a dict behavior -> modality -> object")
    out = FeatureDataset()
    out.add_robot(robot, feature_config)
    found = 0
    for behavior in BEHAVIORS:
        modalities = data.get(behavior)
        if modalities is None:
            continue
        if not isinstance(modalities, Mapping):
            raise DatasetError(f"{dataset_path}: entry {behavior!r} is not a dict of modalities")
        for modality in MODALITIES:
            per_object = modalities.get(modality)
            if per_object is None:
                continue
            context = Context(behavior, modality)
            X, names, trials = _context_rows(per_object, objects, f"{dataset_path} {context.key}")
            out.add(robot, context, X, names, trials)
            found += 1
    if found == 0:
        raise DatasetError(
            f"{dataset_path}: no behavior/modality entries of the published format found"
        )
    return out


def _object_names(meta: Any, where: Path) -> list[str]:
    try:
        names = meta["grasp"]["objects"]
    except (KeyError, TypeError) as err:
        raise DatasetError(f"{where}: metadata lacks ['grasp']['objects']") from err
    if not isinstance(names, (set, frozenset, list, tuple)) or not names:
        raise DatasetError(f"{where}: ['grasp']['objects'] must be a non-empty set of names")
    return sorted(str(n) for n in names)


def _context_rows(
    per_object: Any, objects: list[str], where: str
) -> tuple[np.ndarray, list[str], list[int]]:
    if not isinstance(per_object, Mapping):
        raise DatasetError(f"{where}: expected a dict object index -> array")
    rows: list[np.ndarray] = []
    names: list[str] = []
    trials: list[int] = []
    for index in sorted(per_object):
        if not isinstance(index, (int, np.integer)) or not 0 <= int(index) < len(objects):
            raise DatasetError(
                f"{where}: object index {index!r} outside 0..{len(objects) - 1} of the metadata"
            )
        arr = np.asarray(per_object[index], dtype=np.float64)
        if arr.ndim == 3 and arr.shape[0] == 1:
            arr = arr[0]
        if arr.ndim != 2:
            raise DatasetError(
                f"{where}: object {objects[int(index)]!r} has shape {arr.shape}, "
                "expected (1, trials, D)"
            )
        rows.append(arr)
        names += [objects[int(index)]] * arr.shape[0]
        trials += list(range(arr.shape[0]))
    if not rows:
        raise DatasetError(f"{where}: no objects")
    dims = {r.shape[1] for r in rows}
    if len(dims) != 1:
        raise DatasetError(f"{where}: objects have different feature lengths {sorted(dims)}")
    return np.concatenate(rows), names, trials
