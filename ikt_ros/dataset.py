"""The feature dataset store: per robot and context, one feature vector per (object, trial).

On disk a dataset is a folder with two files, written without pickle:

``index.json``
    ``{"format": "ikt_ros.dataset", "version": 1, "robots": {name: {"feature_config": {...},
    "feature_config_hash": "..."}}, "blocks": [{"robot", "context", "key", "rows", "dim"}],
    "arrays_sha256": "...", "index_sha256": "..."}``; ``index_sha256`` is the SHA-256 of the
    index itself without that key (canonical JSON: sorted keys, no spaces), so an edited block
    label or feature configuration is refused as a changed arrays file is. Datasets written
    before it existed (no ``index_sha256``) still load; block shapes are checked against the
    arrays either way.
``arrays.npz``
    for each block ``key``: ``<key>.X`` ``(rows, dim)`` float64 features, ``<key>.objects``
    ``(rows,)`` unicode object names, ``<key>.trials`` ``(rows,)`` int64 trial indices.
    Loaded with ``allow_pickle=False``.

Rows of a block are kept sorted by (object, trial); (object, trial) pairs are unique per block.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from ikt_ros.config import FeatureConfig
from ikt_ros.errors import DatasetError
from ikt_ros.io.arrays import load_npz, read_hashed
from ikt_ros.io.outputs import DATASET as DATASET_FOLDER
from ikt_ros.io.outputs import write_folder
from ikt_ros.records import Context, F64Array
from ikt_ros.versioned import read_versioned_json

DATASET_FORMAT = "ikt_ros.dataset"
DATASET_VERSION = 1
INDEX_FILE = "index.json"
ARRAYS_FILE = "arrays.npz"


@dataclass(frozen=True)
class Block:
    """All trials of one robot in one context.

    ``X``: ``(rows, dim)`` float64; ``objects``: ``(rows,)`` str; ``trials``: ``(rows,)`` int64.
    """

    X: F64Array
    objects: npt.NDArray[np.str_]
    trials: npt.NDArray[np.int64]

    @property
    def dim(self) -> int:
        """Feature vector length."""
        return int(self.X.shape[1])

    def object_names(self) -> list[str]:
        """Distinct object names in sorted order."""
        return sorted({str(o) for o in self.objects})

    def rows_of(self, objects: Sequence[str]) -> npt.NDArray[np.intp]:
        """Row indices of the given objects, grouped in the order given (trials ascending)."""
        wanted = {name: i for i, name in enumerate(objects)}
        rows = [r for r, o in enumerate(self.objects) if str(o) in wanted]
        rows.sort(key=lambda r: (wanted[str(self.objects[r])], int(self.trials[r])))
        return np.asarray(rows, dtype=np.intp)

    def trials_per_object(self) -> dict[str, int]:
        """Number of trials of each object."""
        names, counts = np.unique(self.objects, return_counts=True)
        return {str(n): int(c) for n, c in zip(names, counts, strict=True)}


def _real_array(values: npt.ArrayLike, what: str) -> npt.NDArray[np.float64]:
    """``values`` as float64, refusing what that cast would change silently (complex numbers,
    dates, text): a damaged or hand-made file must fail, not lose its imaginary parts."""
    raw = np.asarray(values)
    if raw.dtype.kind not in "biuf":
        raise DatasetError(f"{what} of dtype {raw.dtype}: expected real numbers")
    return raw.astype(np.float64, copy=False)


def _integer_array(values: npt.ArrayLike, what: str) -> npt.NDArray[np.int64]:
    """``values`` as int64: integers, or floats that are whole numbers (never truncated)."""
    raw = np.asarray(values)
    whole = np.isfinite(raw) & (raw == np.round(raw)) if raw.dtype.kind == "f" else True
    if not np.all(whole):
        raise DatasetError(f"{what}: expected whole numbers")
    if raw.dtype.kind not in "biuf" and raw.size:
        raise DatasetError(f"{what} of dtype {raw.dtype}: expected integers")
    return raw.astype(np.int64, copy=False)


class FeatureDataset:
    """Feature vectors of one or more robots, keyed by ``(robot, context)``.

    Each robot carries the :class:`FeatureConfig` that produced its features.
    """

    def __init__(self) -> None:
        self._configs: dict[str, FeatureConfig] = {}
        self._blocks: dict[tuple[str, Context], Block] = {}
        self.arrays_sha256: str | None = None
        """SHA-256 of the arrays file this dataset was loaded from (None when built here)."""

    # -- building -------------------------------------------------------------------------
    def add_robot(self, robot: str, config: FeatureConfig) -> None:
        """Declare a robot and its feature configuration (again with the same one is a no-op)."""
        known = self._configs.get(robot)
        if known is not None and known.config_hash() != config.config_hash():
            raise DatasetError(
                f"robot {robot!r} is already in the dataset with another feature configuration"
            )
        self._configs[robot] = config

    def add(
        self,
        robot: str,
        context: Context,
        X: npt.ArrayLike,
        objects: Sequence[str],
        trials: Sequence[int] | npt.NDArray[np.integer],
    ) -> None:
        """Add rows to the block of ``(robot, context)``; rows of an existing block are merged.

        Raises :class:`DatasetError` for unknown robots, shape mismatches, non-finite values or
        a duplicate (object, trial) pair.
        """
        if robot not in self._configs:
            raise DatasetError(f"robot {robot!r}: call add_robot() with its feature config first")
        where = f"{robot}/{context.key}"
        x = _real_array(X, f"{where}: features")
        obj = np.asarray([str(o) for o in objects], dtype=np.str_)
        tri = _integer_array(trials, f"{where}: trial numbers")
        if x.ndim != 2 or x.shape[0] != obj.shape[0] or obj.shape != tri.shape:
            raise DatasetError(
                f"{where}: expected X (rows, dim) with one object and trial per row, got "
                f"X {x.shape}, objects {obj.shape}, trials {tri.shape}"
            )
        if not np.all(np.isfinite(x)):
            raise DatasetError(f"{where}: features contain NaN or Inf")
        expected = self._configs[robot].dims().get(context.modality)
        if expected is not None and x.shape[1] != expected:
            raise DatasetError(
                f"{where}: {x.shape[1]} features per row, the feature config gives {expected}"
            )
        old = self._blocks.get((robot, context))
        if old is not None:
            if old.dim != x.shape[1]:
                raise DatasetError(f"{where}: {x.shape[1]} features per row, block has {old.dim}")
            x = np.concatenate([old.X, x])
            obj = np.concatenate([old.objects, obj])
            tri = np.concatenate([old.trials, tri])
        self._blocks[(robot, context)] = _sorted_block(x, obj, tri, where)

    # -- reading --------------------------------------------------------------------------
    @property
    def robots(self) -> list[str]:
        """Robot names, sorted."""
        return sorted(self._configs)

    def feature_config(self, robot: str) -> FeatureConfig:
        """The feature configuration of ``robot``."""
        try:
            return self._configs[robot]
        except KeyError:
            raise DatasetError(
                f"robot {robot!r} is not in the dataset (robots: {', '.join(self.robots)})"
            ) from None

    def contexts(self, robot: str) -> list[Context]:
        """Contexts recorded for ``robot``, sorted in the paper's behavior/modality order."""
        from ikt_ros.records import BEHAVIORS, MODALITIES

        def order(c: Context) -> tuple[int, int, str]:
            b = BEHAVIORS.index(c.behavior) if c.behavior in BEHAVIORS else len(BEHAVIORS)
            m = MODALITIES.index(c.modality) if c.modality in MODALITIES else len(MODALITIES)
            return (b, m, c.key)

        return sorted((c for r, c in self._blocks if r == robot), key=order)

    def block(self, robot: str, context: Context) -> Block:
        """The block of ``(robot, context)``; :class:`DatasetError` when absent."""
        try:
            return self._blocks[(robot, context)]
        except KeyError:
            have = ", ".join(c.key for c in self.contexts(robot)) or "none"
            raise DatasetError(
                f"no {context.key} features for robot {robot!r} (contexts: {have})"
            ) from None

    def objects(self, robot: str) -> list[str]:
        """Objects seen by ``robot`` in every one of its contexts, sorted."""
        blocks = [self._blocks[(robot, c)] for c in self.contexts(robot)]
        if not blocks:
            return []
        common = set(blocks[0].object_names())
        for b in blocks[1:]:
            common &= set(b.object_names())
        return sorted(common)

    def single_robot(self) -> str:
        """The dataset's only robot; :class:`DatasetError` when there are several or none."""
        if len(self._configs) != 1:
            raise DatasetError(
                f"expected a dataset of one robot, found {len(self._configs)} "
                f"({', '.join(self.robots) or 'none'}); name the robot"
            )
        return self.robots[0]

    def summary(self) -> dict[str, Any]:
        """The ``ikt info --json`` document (see README)."""
        contexts: dict[str, dict[str, Any]] = {}
        per_robot: dict[str, Any] = {}
        for robot in self.robots:
            robot_contexts = {}
            for c in self.contexts(robot):
                b = self._blocks[(robot, c)]
                tpo = b.trials_per_object()
                entry = {
                    "dim": b.dim,
                    "objects": len(tpo),
                    "trials": int(b.X.shape[0]),
                    "trials_per_object": {
                        "min": min(tpo.values()),
                        "max": max(tpo.values()),
                    },
                }
                robot_contexts[c.key] = entry
                contexts.setdefault(c.key, entry)
            per_robot[robot] = {
                "feature_config_hash": self._configs[robot].config_hash(),
                "objects": len(self.objects(robot)),
                "contexts": robot_contexts,
            }
        return {"robots": self.robots, "contexts": contexts, "per_robot": per_robot,
                "arrays_sha256": self.arrays_sha256}

    # -- files ----------------------------------------------------------------------------
    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the dataset folder whole (:mod:`ikt_ros.io.outputs`).

        An existing ``path`` is replaced only when it is empty or a dataset folder we wrote;
        anything else raises :class:`~ikt_ros.errors.OutputError` and is left untouched.
        """
        arrays: dict[str, npt.NDArray[Any]] = {}
        blocks_meta = []
        for i, ((robot, context), b) in enumerate(sorted(self._blocks.items())):
            key = f"b{i:03d}"
            arrays[f"{key}.X"] = b.X
            arrays[f"{key}.objects"] = b.objects
            arrays[f"{key}.trials"] = b.trials
            blocks_meta.append(
                {"robot": robot, "context": context.key, "key": key, "rows": int(b.X.shape[0]),
                 "dim": b.dim}
            )
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)  # type: ignore[arg-type]
        payload = buffer.getvalue()
        index = {
            "format": DATASET_FORMAT,
            "version": DATASET_VERSION,
            "robots": {
                r: {"feature_config": c.to_dict(), "feature_config_hash": c.config_hash()}
                for r, c in sorted(self._configs.items())
            },
            "blocks": blocks_meta,
            "arrays_sha256": hashlib.sha256(payload).hexdigest(),
        }
        index["index_sha256"] = index_digest(index)
        files = {ARRAYS_FILE: payload,
                 INDEX_FILE: (json.dumps(index, indent=1) + "\n").encode("utf-8")}
        return write_folder(path, files, DATASET_FOLDER)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> FeatureDataset:
        """Read a dataset folder, verifying format, version and checksum."""
        folder = Path(path)
        index_path = folder / INDEX_FILE
        index = read_versioned_json(
            index_path, fmt=DATASET_FORMAT, version_key="version", version=DATASET_VERSION,
            error=DatasetError, kind="dataset",
            missing=f"{folder}: not a feature dataset (no {INDEX_FILE}); create one with "
            "'ikt import-upstream' or 'ikt extract'",
        )
        stored = index.get("index_sha256")
        if stored is not None and stored != index_digest(index):
            raise DatasetError(f"{index_path}: checksum mismatch (the index was edited or "
                               "damaged; re-create the dataset with 'ikt extract' or "
                               "'ikt import-upstream')")
        arrays_path = folder / ARRAYS_FILE
        payload, digest = read_hashed(arrays_path, folder=folder, error=DatasetError)
        if digest != index.get("arrays_sha256"):
            raise DatasetError(f"{arrays_path}: checksum mismatch (file changed or truncated)")
        npz = load_npz(payload, str(arrays_path), error=DatasetError)
        dataset = cls()
        try:
            for robot, meta in index["robots"].items():
                where = f"{index_path} robot {robot!r}"
                dataset.add_robot(robot, FeatureConfig.from_dict(meta["feature_config"], where))
            for meta in index["blocks"]:
                key = meta["key"]
                shape = npz[f"{key}.X"].shape
                if tuple(shape) != (meta["rows"], meta["dim"]):
                    raise DatasetError(
                        f"{index_path} block {key} ({meta['robot']}/{meta['context']}): index "
                        f"says {meta['rows']} rows x {meta['dim']}, {ARRAYS_FILE} has {shape}")
                dataset.add(
                    meta["robot"],
                    Context.parse(meta["context"]),
                    npz[f"{key}.X"],
                    [str(o) for o in npz[f"{key}.objects"]],
                    npz[f"{key}.trials"],
                )
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise DatasetError(f"{folder}: inconsistent dataset ({err!r})") from err
        dataset.arrays_sha256 = digest
        return dataset


def index_digest(index: dict[str, Any]) -> str:
    """SHA-256 of ``index`` without its ``index_sha256`` key, as canonical JSON."""
    body = {k: v for k, v in index.items() if k != "index_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _sorted_block(
    x: F64Array, obj: npt.NDArray[np.str_], tri: npt.NDArray[np.int64], where: str
) -> Block:
    order = np.lexsort((tri, obj))
    x, obj, tri = x[order], obj[order], tri[order]
    if len(obj) > 1:
        same = (obj[1:] == obj[:-1]) & (tri[1:] == tri[:-1])
        if np.any(same):
            i = int(np.argmax(same))
            raise DatasetError(f"{where}: duplicate trial {int(tri[i])} of object {obj[i]!r}")
    x.setflags(write=False)
    obj.setflags(write=False)
    tri.setflags(write=False)
    return Block(X=x, objects=obj, trials=tri)


def merge(datasets: Iterable[FeatureDataset]) -> FeatureDataset:
    """One dataset holding every robot and block of ``datasets`` (robots must not clash)."""
    out = FeatureDataset()
    for ds in datasets:
        for robot in ds.robots:
            out.add_robot(robot, ds.feature_config(robot))
            for c in ds.contexts(robot):
                b = ds.block(robot, c)
                out.add(robot, c, b.X, list(b.objects), b.trials)
    return out


@dataclass(frozen=True)
class LabeledRows:
    """Rows of one context for a list of objects: ``X`` ``(n, D)``, ``y`` labels, ``groups`` names.

    Rows are grouped by object in the order the objects were given, trials ascending.
    """

    X: F64Array
    y: npt.NDArray[np.str_]
    groups: npt.NDArray[np.str_]
    trials: npt.NDArray[np.int64]


def labeled_rows(
    dataset: FeatureDataset,
    robot: str,
    context: Context,
    objects: Sequence[str],
    task: str,
    *,
    max_trials: int | None = None,
    trial_subset: Sequence[int] | None = None,
) -> LabeledRows:
    """Select the rows of ``objects`` in one context and label them for ``task``.

    ``trial_subset`` keeps only those trial indices; ``max_trials`` keeps the first trials of
    each object. Raises :class:`DatasetError` when an object has no rows.
    """
    from ikt_ros.catalogue import task_labels

    block = dataset.block(robot, context)
    rows = block.rows_of(objects)
    if trial_subset is not None:
        keep = np.isin(block.trials[rows], np.asarray(list(trial_subset)))
        rows = rows[keep]
    names = block.objects[rows]
    if max_trials is not None:
        first: dict[str, int] = {}
        keep_list = []
        for n in names:
            first[str(n)] = first.get(str(n), 0) + 1
            keep_list.append(first[str(n)] <= max_trials)
        rows = rows[np.asarray(keep_list, dtype=bool)]
        names = block.objects[rows]
    missing = sorted(set(objects) - {str(n) for n in names})
    if missing:
        raise DatasetError(
            f"{robot}/{context.key}: no trials for {len(missing)} object(s): "
            f"{', '.join(missing[:5])}{' ...' if len(missing) > 5 else ''}"
        )
    return LabeledRows(
        X=block.X[rows],
        y=np.asarray(task_labels([str(n) for n in names], task), dtype=np.str_),
        groups=names,
        trials=block.trials[rows],
    )
