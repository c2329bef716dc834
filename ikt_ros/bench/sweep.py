"""Parallel speedup of the evaluation sweep (:mod:`ikt_ros.evaluation.runner`, joblib).

The property protocol (baseline, KEMA and EDN with few epochs) on seeded synthetic features of
the 95 catalogue objects, run twice: sequentially on one core, then with the ``loky`` backend
on every core. Speedup = sequential / parallel wall time (the loky workers are started and
warmed up before the timed run: a worker's first EDN fit costs seconds of one-off torch set-up);
the two reports must agree exactly.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

from ikt_ros.bench.common import one_core, ratio


@dataclass(frozen=True)
class SweepSettings:
    """Folds, object counts and EDN epochs of the timed sweep."""

    folds: int
    counts: tuple[int, ...]
    epochs: int


SWEEP = {True: SweepSettings(2, (4, 8), 20),
         False: SweepSettings(4, (4, 6, 8, 10, 20, 40), 200)}
"""Settings per mode (``quick`` -> settings)."""

METHODS = ("baseline", "kema", "edn")


def _setup(seed: int, epochs: int) -> Any:
    from ikt_ros.bench.data import property_dataset
    from ikt_ros.config import FeatureConfig
    from ikt_ros.evaluation.setup import EvalSetup, resolve_pairs

    config = FeatureConfig(joints=("j0", "j1", "j2"))
    target = property_dataset("target", config, behaviors=("shake",), seed=seed + 11)
    source = property_dataset("source", config, behaviors=("shake",), seed=seed + 12)
    pairs = resolve_pairs(target, "target", source, "source", "shake-force", "shake-effort")
    return EvalSetup(target=target, target_robot="target", task="weight", pairs=pairs,
                     source=source, source_robot="source", edn_epochs=epochs, torch_threads=1,
                     seed=seed)


def _load_modules() -> int:
    """In a worker: import the evaluation stack and train tiny models (first-call costs)."""
    import numpy as np

    from ikt_ros.projection.edn import EDN, set_torch_threads
    from ikt_ros.projection.kema import KEMA

    set_torch_threads(1)
    rng = np.random.default_rng(0)
    X = rng.normal(size=(20, 4))
    y = np.repeat(["a", "b"], 10)
    EDN(encoder=(8,), code_size=4, decoder=(8,), epochs=2).fit(X, y, X, y)
    KEMA(max_components=2).fit([X, X], [y, y])
    time.sleep(0.2)  # hold this worker so that the next task goes to another one
    return 0


def _warm_up(workers: int) -> None:
    """Start the loky workers and warm up the evaluation stack in every one of them."""
    from joblib import Parallel, delayed, parallel_config

    with parallel_config(backend="loky", n_jobs=workers):
        Parallel()(delayed(_load_modules)() for _ in range(2 * workers))


def measure(quick: bool, seed: int = 0, jobs: int | None = None) -> dict[str, Any]:
    """Sequential and parallel wall time of one sweep; see the module docstring."""
    from ikt_ros.evaluation.folds import make_folds
    from ikt_ros.evaluation.property import run_property_protocol
    from ikt_ros.evaluation.runner import default_jobs

    settings = SWEEP[quick]
    workers = jobs or default_jobs()
    setup = _setup(seed, settings.epochs)
    folds = make_folds(setup.target.objects("target"), "weight", n_folds=settings.folds,
                       seed=seed)
    counts = list(settings.counts)

    def run(n_jobs: int, backend: str) -> dict[str, Any]:
        return run_property_protocol(setup, METHODS, folds, counts, jobs=n_jobs,
                                     backend=backend, progress=False)

    with one_core():
        _load_modules()  # the same warm-up as the workers get
        start = time.perf_counter()
        sequential = run(1, "sequential")
        sequential_s = time.perf_counter() - start
    parallel_s = float("nan")
    same = True
    if workers > 1:
        _warm_up(workers)
        start = time.perf_counter()
        parallel = run(workers, "loky")
        parallel_s = time.perf_counter() - start
        same = parallel["methods"] == sequential["methods"] and \
            parallel["a_all"] == sequential["a_all"]
    units = len(METHODS) * len(folds) * len(counts) + len(folds)
    speedup = ratio(sequential_s, parallel_s) if workers > 1 else 1.0
    return {
        "sweep_parallel_speedup": speedup,
        "details": {
            "units": units, "methods": list(METHODS), "folds": len(folds), "counts": counts,
            "edn_epochs": settings.epochs, "workers": workers, "backend": "loky",
            "sequential_s": round(sequential_s, 2), "parallel_s": round(parallel_s, 2),
            "efficiency": round(speedup / workers, 2), "results_identical": bool(same),
        },
    }
