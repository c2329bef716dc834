"""EDN training time vs epochs, on the CPU (one thread) and on a GPU when torch sees one.

Problem: the protocol's cross-context shape, a 30-feature source context (force) mapped to a
60-feature target context (effort) with object correspondence; 20 objects (quick: 10) x 10 rows
(5 trials plus 5 augmented), so 200 (100) full-batch rows per epoch through the METHOD.md
network (1000-500-250-125-250-500-1000). One thread, as each parallel evaluation worker uses.
The time is the whole :meth:`ikt_ros.projection.edn.EDN.fit`; ``ms_per_epoch`` is the slope
between the smallest and the largest epoch count (set-up cost removed); in ``--quick`` the
1000-epoch time is extrapolated along it (and flagged so).
"""

from __future__ import annotations

from functools import partial
from typing import Any

import numpy as np

from ikt_ros.bench.common import median_time, one_core

EPOCHS = {True: (5, 40), False: (10, 100, 1000)}
"""Epoch counts per mode (``quick`` -> counts)."""


def _problem(n_objects: int, seed: int) -> tuple[Any, Any, Any, Any]:
    rng = np.random.default_rng(seed)
    objects = np.repeat([f"object{i}" for i in range(n_objects)], 10)
    centres_s = rng.normal(size=(n_objects, 30))
    centres_t = rng.normal(size=(n_objects, 60))
    index = np.repeat(np.arange(n_objects), 10)
    X_s = centres_s[index] + 0.3 * rng.normal(size=(index.size, 30))
    X_t = centres_t[index] + 0.3 * rng.normal(size=(index.size, 60))
    return X_s, objects, X_t, objects


def _timings(device: str, epochs: tuple[int, ...], problem: tuple[Any, ...],
             seed: int) -> dict[str, Any]:
    from ikt_ros.projection.edn import EDN

    def fit(n_epochs: int) -> Any:
        return EDN(epochs=n_epochs, device=device, seed=seed).fit(*problem)

    fit(2)  # warm-up: kernels, allocator
    fit_s = {}
    for e in epochs:
        seconds, _ = median_time(partial(fit, e), 1)
        fit_s[str(e)] = round(seconds, 3)
    lo, hi = str(min(epochs)), str(max(epochs))
    slope = (fit_s[hi] - fit_s[lo]) / max(1, max(epochs) - min(epochs))
    return {"fit_s": fit_s, "ms_per_epoch": round(1e3 * max(slope, 0.0), 3)}


def measure(quick: bool, seed: int = 0) -> dict[str, Any]:
    """CPU (and GPU) fit times; see the module docstring."""
    import torch

    epochs = EPOCHS[quick]
    n_objects = 10 if quick else 20
    problem = _problem(n_objects, seed)
    with one_core():
        cpu = _timings("cpu", epochs, problem, seed)
    gpu = None
    if torch.cuda.is_available():
        gpu = _timings("cuda", epochs, problem, seed)
        gpu["name"] = torch.cuda.get_device_name(0)
    out: dict[str, Any] = {
        "edn_ms_per_epoch_cpu": cpu["ms_per_epoch"],
        "edn_fit_s_1000_epochs_cpu": _at_1000(cpu, epochs),
        "details": {"rows": n_objects * 10, "source_dim": 30, "target_dim": 60,
                    "cpu": cpu, "gpu": gpu, "cpu_threads": 1,
                    "gpu_available": gpu is not None,
                    "fit_s_1000_epochs_estimated": 1000 not in epochs},
    }
    if gpu is not None:
        out["edn_ms_per_epoch_gpu"] = gpu["ms_per_epoch"]
        out["edn_fit_s_1000_epochs_gpu"] = _at_1000(gpu, epochs)
    return out


def _at_1000(timings: dict[str, Any], epochs: tuple[int, ...]) -> float:
    """The 1000-epoch fit time: measured, or extrapolated along ``ms_per_epoch``."""
    if 1000 in epochs:
        return float(timings["fit_s"]["1000"])
    top = max(epochs)
    per_epoch_s = float(timings["ms_per_epoch"]) / 1e3
    return round(float(timings["fit_s"][str(top)]) + (1000 - top) * per_epoch_s, 3)
