"""The paper's object-identity protocol (METHOD.md, "Protocols and metrics").

Each repetition draws 12 objects with unique content-weight pairs. A 5-fold split over trials
holds out one trial per object; the target trains on the first ``t`` (1..4) of its remaining
trials, the source on all of its trials of the 12 objects. ``A_all`` is the target with all 4
training trials. mDA averages over the 4 trial counts.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from ikt_ros.catalogue import parse_object
from ikt_ros.errors import EvaluationError
from ikt_ros.evaluation.folds import Fold
from ikt_ros.evaluation.property import UnitResult, property_report, score_unit
from ikt_ros.evaluation.runner import run_units
from ikt_ros.evaluation.setup import EvalSetup

IDENTITY_COUNTS = (1, 2, 3, 4)
N_IDENTITY_OBJECTS = 12


def identity_objects(objects: Sequence[str], rng: np.random.Generator,
                     n: int = N_IDENTITY_OBJECTS) -> list[str]:
    """``n`` objects with pairwise distinct (content, weight), drawn with ``rng``."""
    by_pair: dict[tuple[str, str], list[str]] = {}
    for name in sorted(objects):
        info = parse_object(name)
        by_pair.setdefault((info.content, info.weight), []).append(name)
    if len(by_pair) < n:
        raise EvaluationError(
            f"identity protocol needs {n} distinct content-weight pairs, the data has "
            f"{len(by_pair)}"
        )
    pairs = sorted(by_pair)
    chosen = rng.choice(len(pairs), size=n, replace=False)
    return sorted(str(rng.choice(by_pair[pairs[i]])) for i in chosen)


def _identity_unit(setup: EvalSetup, method: str, fold: Fold, test_trial: int,
                   train_trials: tuple[int, ...], count: int) -> UnitResult:
    objects = list(fold.train)
    return score_unit(setup, method, fold, objects, count, trials=train_trials[:count],
                      test_trials=[test_trial], test_objects=objects,
                      source_objects=objects if method != "baseline" else None)


def run_identity_protocol(
    setup: EvalSetup,
    methods: Sequence[str],
    counts: Sequence[int] = IDENTITY_COUNTS,
    *,
    repeats: int = 10,
    jobs: int = 1,
    backend: str = "loky",
    progress: bool = True,
) -> dict[str, Any]:
    """Run the identity protocol; the report has the property protocol's layout."""
    if setup.task != "object":
        raise EvaluationError("the identity protocol recognises objects: use --task object")
    setup.check(tuple(methods))
    key = setup.pairs[0][1]
    trials = sorted({int(t) for t in setup.target.block(setup.target_robot, key).trials})
    if len(trials) < 2 or max(counts) > len(trials) - 1:
        raise EvaluationError(
            f"identity protocol: {len(trials)} trials per object allow counts up to "
            f"{len(trials) - 1}, asked for {max(counts)}"
        )
    rng = np.random.default_rng(setup.seed)
    objects = setup.target.objects(setup.target_robot)
    if setup.source is not None and setup.source_robot is not None:
        objects = sorted(set(objects) & set(setup.source_objects(())))
    units: list[tuple[Any, ...]] = []
    a_all_units: list[tuple[Any, ...]] = []
    folds = []
    for r in range(repeats):
        chosen = identity_objects(objects, rng)
        for test_trial in trials:
            train_trials = tuple(int(t) for t in rng.permutation([t for t in trials
                                                                   if t != test_trial]))
            fold = Fold(f"rep{r}_trial{test_trial}", tuple(chosen), tuple(chosen))
            folds.append(fold)
            units += [(setup, m, fold, test_trial, train_trials, c) for m in methods
                      for c in counts]
            a_all_units.append((setup, "baseline", fold, test_trial, train_trials,
                                len(train_trials)))
    started = time.perf_counter()
    results = run_units(_identity_unit, units + a_all_units, jobs=jobs, backend=backend,
                        desc="identity protocol", progress=progress)
    elapsed = time.perf_counter() - started
    return property_report(setup, methods, folds, counts, results[: len(units)],
                           results[len(units):], elapsed, protocol="identity", mda_m=4)
