"""Object folds for the property protocol: seeded, balanced, or read from a JSON file.

A fold is ``{"train": [names in exploration order], "test": [names]}``; the target robot explores
the first ``n`` training objects. Generated folds hold out one object of every content-weight
pair (19 of 95: every weight and content class in every test set, no two test objects alike)
and order the training objects round-robin over the task's classes in a seeded random order, so
every prefix is as class-balanced as the catalogue allows and the first ``n_classes`` objects
cover every class.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ikt_ros.catalogue import parse_object, task_label
from ikt_ros.errors import EvaluationError
from ikt_ros.files import read_bounded
from ikt_ros.io.outputs import write_file_atomic
from ikt_ros.limits import MAX_JSON_BYTES


@dataclass(frozen=True)
class Fold:
    """Training objects in exploration order and held-out test objects."""

    name: str
    train: tuple[str, ...]
    test: tuple[str, ...]


def balanced_order(names: Sequence[str], task: str, rng: np.random.Generator) -> list[str]:
    """Round-robin over the task's classes (class order reshuffled every round)."""
    by_class: dict[str, list[str]] = defaultdict(list)
    for name in names:
        by_class[task_label(name, task)].append(name)
    queues = {c: list(rng.permutation(sorted(v))) for c, v in sorted(by_class.items())}
    order: list[str] = []
    while any(queues.values()):
        classes = [c for c in sorted(queues) if queues[c]]
        for c in rng.permutation(classes):
            order.append(str(queues[str(c)].pop()))
    return order


def make_folds(
    objects: Sequence[str], task: str, *, n_folds: int = 10, seed: int = 0
) -> list[Fold]:
    """Generate ``n_folds`` seeded folds (see the module docstring)."""
    rng = np.random.default_rng(seed)
    by_pair: dict[tuple[str, str], list[str]] = defaultdict(list)
    for name in sorted(objects):
        info = parse_object(name)
        by_pair[(info.content, info.weight)].append(name)
    if any(len(v) < 2 for v in by_pair.values()):
        thin = [f"{c}-{w}" for (c, w), v in sorted(by_pair.items()) if len(v) < 2]
        raise EvaluationError(
            f"cannot make balanced folds: content-weight pairs with fewer than 2 objects: "
            f"{', '.join(thin)}"
        )
    folds = []
    for i in range(n_folds):
        test = sorted(str(rng.choice(sorted(v))) for _, v in sorted(by_pair.items()))
        train_pool = [n for n in sorted(objects) if n not in set(test)]
        folds.append(Fold(f"fold_{i}", tuple(balanced_order(train_pool, task, rng)), tuple(test)))
    return folds


def load_folds(path: str | Path, known_objects: Sequence[str]) -> list[Fold]:
    """Read ``{"fold_0": {"train": [...], "test": [...]}, ...}`` and validate the names."""
    p = Path(path)
    try:
        raw = json.loads(read_bounded(p, MAX_JSON_BYTES, error=EvaluationError,
                                      what="folds file").decode("utf-8"))
    except (ValueError, RecursionError) as err:  # RecursionError: absurdly nested JSON
        raise EvaluationError(f"{p}: cannot read folds ({type(err).__name__}: "
                              f"{str(err)[:200]})") from err
    if not isinstance(raw, dict) or not raw:
        raise EvaluationError(f"{p}: expected an object of folds {{'fold_0': {{...}}}}")
    known = set(known_objects)
    folds = []
    for name, fold in raw.items():
        if not isinstance(fold, dict) or not {"train", "test"} <= set(fold):
            raise EvaluationError(f"{p}: {name}: expected keys 'train' and 'test'")
        if not all(isinstance(fold[k], list) and fold[k] and
                   all(isinstance(x, str) for x in fold[k]) for k in ("train", "test")):
            raise EvaluationError(f"{p}: {name}: 'train' and 'test' must be non-empty lists "
                                  "of object names (a fold with an empty test set cannot be "
                                  "scored)")
        train, test = list(fold["train"]), list(fold["test"])
        unknown = sorted((set(train) | set(test)) - known)
        if unknown:
            raise EvaluationError(f"{p}: {name}: objects not in the dataset: {', '.join(unknown)}")
        overlap = sorted(set(train) & set(test))
        if overlap:
            raise EvaluationError(f"{p}: {name}: objects in train and test: {', '.join(overlap)}")
        if len(set(train)) != len(train) or len(set(test)) != len(test):
            raise EvaluationError(f"{p}: {name}: an object is listed twice")
        folds.append(Fold(str(name), tuple(train), tuple(test)))
    return folds


def save_folds(folds: Sequence[Fold], path: str | Path) -> None:
    """Write folds in the format :func:`load_folds` reads."""
    data = {f.name: {"train": list(f.train), "test": list(f.test)} for f in folds}
    write_file_atomic(path, json.dumps(data, indent=1) + "\n")
