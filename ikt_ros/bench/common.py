"""Timing helpers shared by the measurements: one-core limits, repeated timing, percentiles."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np


@contextmanager
def one_core() -> Iterator[None]:
    """Run the body with one BLAS/OpenMP thread and one torch thread (restored afterwards).

    Single-threaded is what "per trial on one core" means: the process may still be moved
    between cores by the scheduler, but never uses two at a time for the measured call.
    """
    import torch
    from threadpoolctl import threadpool_limits

    torch_threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(limits=1):
            yield
    finally:
        torch.set_num_threads(torch_threads)


def median_time(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """``(median seconds, last result)`` of ``repeats`` timed calls (no warm-up)."""
    times = []
    result = None
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times)), result


def percentiles_ms(seconds: Sequence[float]) -> dict[str, float]:
    """``{"p50", "p99", "max", "mean"}`` in milliseconds, rounded to 1 us, and ``n``."""
    ms = np.asarray(seconds, dtype=np.float64) * 1e3
    return {
        "p50": round(float(np.percentile(ms, 50)), 3),
        "p99": round(float(np.percentile(ms, 99)), 3),
        "max": round(float(ms.max()), 3),
        "mean": round(float(ms.mean()), 3),
        "n": int(ms.size),
    }


def ratio(slow: float, fast: float) -> float:
    """``slow / fast`` rounded to 0.1 (inf-safe: a zero ``fast`` gives a large finite number)."""
    return round(slow / max(fast, 1e-9), 1)
