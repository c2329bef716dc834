"""Run independent evaluation units in parallel (joblib) with a progress bar.

The joblib backend is pluggable: ``backend="loky"`` (processes, the default), ``"threading"``,
``"sequential"``, or any backend registered with joblib, e.g. ``"dask"`` after
``distributed.Client(...)`` or ``"ray"`` after ``ray.util.joblib.register_ray()``.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from joblib import Parallel, delayed, parallel_config
from tqdm import tqdm

T = TypeVar("T")


def default_jobs() -> int:
    """Number of CPU cores available to this process."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def run_units(
    fn: Callable[..., T],
    units: Sequence[tuple[Any, ...]],
    *,
    jobs: int = 1,
    backend: str = "loky",
    desc: str = "evaluating",
    progress: bool = True,
) -> list[T]:
    """``[fn(*u) for u in units]`` in parallel, results in the order of ``units``."""
    bar = tqdm(total=len(units), desc=desc, disable=not progress, unit="unit", leave=False)
    results: list[T | None] = [None] * len(units)
    if jobs == 1 or backend == "sequential" or len(units) <= 1:
        for i, unit in enumerate(units):
            results[i] = fn(*unit)
            bar.update()
    else:
        with parallel_config(backend=backend, n_jobs=jobs):
            parallel = Parallel(return_as="generator_unordered")
            for i, result in parallel(delayed(_indexed)(fn, i, u) for i, u in enumerate(units)):
                results[i] = result
                bar.update()
    bar.close()
    return [r for r in results if r is not None] if None not in results else _fail(results)


def _indexed(fn: Callable[..., T], i: int, unit: tuple[Any, ...]) -> tuple[int, T]:
    return i, fn(*unit)


def _fail(results: list[Any]) -> list[Any]:
    raise RuntimeError(f"{results.count(None)} evaluation unit(s) returned no result")
