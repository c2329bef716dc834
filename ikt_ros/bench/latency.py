"""Per-trial latency on one core: feature extraction per modality, and bundle prediction.

Inputs are simulated UR5 and Baxter trials (:func:`ikt_ros.sim.session.simulate_trials`, one
trial per object and behavior). Extraction is timed per modality with
:func:`ikt_ros.features.extractor.extract_modality`; a trial's latency is the sum over its three
modalities. Prediction is :meth:`ikt_ros.bundle.Bundle.predict` of one UR5 trial (every context
of its behavior, weight and content) through a bundle loaded from disk, for each method. The
naive reference (:func:`ikt_ros.bench.references.naive_extract`) runs on the same trials, and
its output is checked against the product's. Latencies are wall-clock (what the targets are
about); ``*_cpu_*`` is the thread's CPU time of the same calls, which a busy shared machine
inflates much less (preemption counts in wall time only).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ikt_ros.bench.common import one_core, percentiles_ms, ratio
from ikt_ros.bench.data import Workspace
from ikt_ros.records import MODALITIES, Trial

PREDICT_METHODS: tuple[str, ...] = ("baseline", "kema")
"""Bundles timed (an EDN bundle predicts like the baseline: its recogniser reads raw features)."""


def simulated_trials(workspace: Workspace) -> dict[str, list[Trial]]:
    """Simulated trials per robot: 4 (quick) or 8 objects x the workspace's behaviors x 1."""
    from ikt_ros.sim.session import select_objects, simulate_trials

    objects = select_objects(4 if workspace.quick else 8, workspace.seed)
    return {robot: simulate_trials(robot, objects, workspace.behaviors, 1, workspace.seed)
            for robot in ("ur5", "baxter")}


def measure(workspace: Workspace) -> dict[str, Any]:
    """Extraction and prediction percentiles (ms), the naive ratio; see the module docstring."""
    from ikt_ros.bundle import load_bundle
    from ikt_ros.config import load_profile
    from ikt_ros.features.extractor import extract_features, extract_modality

    repeats = 5 if workspace.quick else 20
    trials = simulated_trials(workspace)
    configs = {robot: load_profile(robot).features for robot in trials}
    with one_core():
        bundles = {m: load_bundle(workspace.bundle(m)) for m in PREDICT_METHODS}
        extract = _time_extraction(trials, configs, repeats, extract_modality)
        naive = _time_naive(trials, configs, 1 if workspace.quick else 3, extract_modality)
        ur5 = [(t.behavior, extract_features(t, configs["ur5"]).features) for t in trials["ur5"]]
        config_hash = configs["ur5"].config_hash()
        predict = {m: _time_predict(b, ur5, repeats, config_hash) for m, b in bundles.items()}
    slowest = max(predict, key=lambda m: predict[m]["p99"])
    total = extract["trial"]
    return {
        "extract_latency_ms_p50": total["p50"],
        "extract_latency_ms_p99": total["p99"],
        "predict_latency_ms_p50": predict[slowest]["p50"],
        "predict_latency_ms_p99": predict[slowest]["p99"],
        "extract_cpu_ms_p99": extract["trial_cpu"]["p99"],
        "predict_cpu_ms_p99": predict[slowest]["cpu"]["p99"],
        "extract_speedup_vs_naive": ratio(naive["trial"]["p50"], total["p50"]),
        "details": {
            "trials": {robot: len(ts) for robot, ts in trials.items()},
            "trial_duration_s": _durations(trials),
            "extract_ms": extract,
            "naive_extract_ms": naive,
            "naive_speedup_per_modality": {m: ratio(naive[m]["p50"], extract[m]["p50"])
                                           for m in MODALITIES},
            "predict_ms": predict,
            "predict_method_reported": slowest,
            "threads": 1,
        },
    }


def _durations(trials: dict[str, list[Trial]]) -> dict[str, float]:
    values = [t.duration_s for ts in trials.values() for t in ts]
    return {"min": round(min(values), 2), "max": round(max(values), 2),
            "mean": round(float(np.mean(values)), 2)}


def _time_extraction(trials: dict[str, list[Trial]], configs: dict[str, Any], repeats: int,
                     extract_modality: Any) -> dict[str, Any]:
    per_modality: dict[str, list[float]] = {m: [] for m in MODALITIES}
    per_trial: list[float] = []
    cpu_trial: list[float] = []
    for robot, ts in trials.items():  # warm-up: imports, caches (the mel filter bank)
        for t in ts[:3]:
            for m in MODALITIES:
                extract_modality(t, m, configs[robot])
    for _ in range(repeats):
        for robot, ts in trials.items():
            for t in ts:
                total = 0.0
                cpu_start = time.thread_time()
                for m in MODALITIES:
                    start = time.perf_counter()
                    extract_modality(t, m, configs[robot])
                    elapsed = time.perf_counter() - start
                    per_modality[m].append(elapsed)
                    total += elapsed
                cpu_trial.append(time.thread_time() - cpu_start)
                per_trial.append(total)
    out: dict[str, Any] = {m: percentiles_ms(v) for m, v in per_modality.items()}
    out["trial"] = percentiles_ms(per_trial)
    out["trial_cpu"] = percentiles_ms(cpu_trial)
    return out


def _time_naive(trials: dict[str, list[Trial]], configs: dict[str, Any], repeats: int,
                extract_modality: Any) -> dict[str, Any]:
    from ikt_ros.bench.references import naive_extract

    per_modality: dict[str, list[float]] = {m: [] for m in MODALITIES}
    per_trial: list[float] = []
    worst = 0.0
    for _ in range(repeats):
        for robot, ts in trials.items():
            for t in ts:
                total = 0.0
                for m in MODALITIES:
                    start = time.perf_counter()
                    vector = naive_extract(t, configs[robot], m)
                    elapsed = time.perf_counter() - start
                    per_modality[m].append(elapsed)
                    total += elapsed
                    ours = extract_modality(t, m, configs[robot])
                    worst = max(worst, float(np.max(np.abs(vector - ours))))
                per_trial.append(total)
    out: dict[str, Any] = {m: percentiles_ms(v) for m, v in per_modality.items()}
    out["trial"] = percentiles_ms(per_trial)
    out["max_abs_difference_to_product"] = worst
    return out


def _time_predict(bundle: Any, rows: list[tuple[str, Any]], repeats: int,
                  config_hash: str) -> dict[str, Any]:
    first_of_behavior = {behavior: features for behavior, features in reversed(rows)}
    for behavior, features in first_of_behavior.items():  # warm-up: one trial per behavior
        bundle.predict(behavior, features, config_hash=config_hash)
    times, cpu = [], []
    for _ in range(repeats):
        for behavior, features in rows:
            cpu_start = time.thread_time()
            start = time.perf_counter()
            bundle.predict(behavior, features, config_hash=config_hash)
            times.append(time.perf_counter() - start)
            cpu.append(time.thread_time() - cpu_start)
    return {**percentiles_ms(times), "cpu": percentiles_ms(cpu)}
