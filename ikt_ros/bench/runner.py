"""Run the measurements, check the targets, and assemble the bench report (JSON).

Report layout (``format`` ``"ikt_ros.bench"``, ``format_version`` 1): ``date`` (UTC, ISO 8601),
``quick``, ``machine`` (CPU count and model, load average before and after, Python and library
versions), every measurement's flat keys at the top level (units in the names: ``_ms``, ``_s``,
``_mb``, ``_x_realtime``, ``_points``), ``targets`` (per target key: ``value``, ``limit``,
``op``, ``unit``, ``status`` ``PASS``/``FAIL``/``not run`` and ``passed`` true/false/null),
``all_targets_pass``,
``details`` (per measurement) and ``seconds`` (wall time per measurement).
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ikt_ros.bench import MEASUREMENTS
from ikt_ros.bench.data import Workspace
from ikt_ros.bench.protocol import ProtocolSettings
from ikt_ros.records import BEHAVIORS

FORMAT = "ikt_ros.bench"
FORMAT_VERSION = 1

QUICK_BEHAVIORS = ("shake", "drop", "push")


@dataclass(frozen=True)
class Target:
    """A performance target: ``value op limit`` must hold for ``key``."""

    key: str
    op: str
    limit: float
    unit: str
    what: str

    def passes(self, value: float) -> bool:
        """Whether ``value`` meets the target (NaN never does)."""
        if not math.isfinite(value):
            return False
        return value <= self.limit if self.op == "<=" else value >= self.limit


TARGETS: tuple[Target, ...] = (
    Target("predict_latency_ms_p99", "<=", 5.0, "ms", "predict one trial, one core"),
    Target("extract_latency_ms_p99", "<=", 20.0, "ms", "extract one trial, one core"),
    Target("replay_speed_x_realtime", ">=", 300.0, "x", "replay a simulated session"),
    Target("replay_vs_bare_decode_ratio", "<=", 1.5, "x",
           "replay wall time / bare rosbags decode of the same bag"),
    Target("extract_batch_speedup", ">=", 3.0, "x", "ikt extract, batch vs per-message path"),
    Target("kema_fit_s_n1900", "<=", 3.0, "s", "KEMA exact fit, n = 1,900"),
    Target("kema_fit_s_n20000_approx", "<=", 60.0, "s", "KEMA Nystroem fit, n = 20,000"),
    Target("kema_approx_accuracy_drop_points", "<=", 2.0, "points",
           "accuracy lost to Nystroem"),
    Target("kema_speedup_vs_dense_eig", ">=", 3.0, "x", "KEMA vs dense scipy eig"),
    Target("peak_rss_ratio_long_vs_1min", "<=", 1.5, "x", "peak RSS, long vs 1-min stream"),
    Target("full_protocol_minutes", "<=", 30.0, "min", "full property protocol"),
)


def machine() -> dict[str, Any]:
    """CPU, load and library versions of this machine."""
    import numpy
    import scipy
    import sklearn
    import torch

    model = ""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        usable = os.cpu_count() or 1
    return {
        "cpu_count": os.cpu_count(), "usable_cpus": usable, "cpu_model": model,
        "platform": platform.platform(), "python": platform.python_version(),
        "numpy": numpy.__version__, "scipy": scipy.__version__,
        "scikit-learn": sklearn.__version__, "torch": str(torch.__version__),
        "cuda_available": bool(torch.cuda.is_available()),
        "load_average_before": [round(v, 2) for v in os.getloadavg()],
    }


def _runners(workspace: Workspace, dataset: str | None, settings: ProtocolSettings,
             progress: bool) -> dict[str, Callable[[], dict[str, Any]]]:
    from ikt_ros.bench import edn, kema, latency, memory, protocol, replay, sweep

    quick, seed = workspace.quick, workspace.seed
    runners: dict[str, Callable[[], dict[str, Any]]] = {
        "latency": lambda: latency.measure(workspace),
        "replay": lambda: replay.measure(workspace),
        "kema": lambda: kema.measure(quick, seed),
        "edn": lambda: edn.measure(quick, seed),
        "sweep": lambda: sweep.measure(quick, seed, settings.jobs),
        "memory": lambda: memory.measure(quick),
    }
    if dataset is not None:
        runners["protocol"] = lambda: protocol.measure(dataset, settings, progress)
    return runners


def run_bench(
    *,
    quick: bool = False,
    only: Sequence[str] | None = None,
    protocol_dataset: str | None = None,
    protocol_settings: ProtocolSettings | None = None,
    seed: int = 0,
    progress: bool = True,
) -> dict[str, Any]:
    """Run the selected measurements (default: all; ``protocol`` needs a dataset)."""
    from tqdm import tqdm

    settings = protocol_settings or ProtocolSettings(seed=seed)
    names = [m for m in MEASUREMENTS if (only is None or m in only)
             and (m != "protocol" or protocol_dataset is not None)]
    report: dict[str, Any] = {
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "quick": quick, "seed": seed, "measurements": names, "machine": machine(),
    }
    details: dict[str, Any] = {}
    seconds: dict[str, float] = {}
    workspace = Workspace(behaviors=QUICK_BEHAVIORS if quick else BEHAVIORS, quick=quick,
                          seed=seed)
    runners = _runners(workspace, protocol_dataset, settings, progress)
    started = time.perf_counter()
    try:
        with tqdm(names, desc="bench", unit="measurement", disable=not progress) as bar:
            for name in bar:
                bar.set_postfix_str(name)
                t0 = time.perf_counter()
                result = runners[name]()
                seconds[name] = round(time.perf_counter() - t0, 2)
                details[name] = result.pop("details", {})
                report.update(result)
    finally:
        workspace.cleanup()
    report["machine"]["load_average_after"] = [round(v, 2) for v in os.getloadavg()]
    report["targets"] = check_targets(report, details)
    report["all_targets_pass"] = all(t["status"] != "FAIL" for t in report["targets"].values())
    report["details"] = details
    report["seconds"] = seconds
    report["elapsed_s"] = round(time.perf_counter() - started, 1)
    return report


def check_targets(report: dict[str, Any],
                  details: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Each target's value, limit and status (``not run`` when its key is absent)."""
    out: dict[str, dict[str, Any]] = {}
    protocol = details.get("protocol", {})
    for target in TARGETS:
        entry: dict[str, Any] = {"op": target.op, "limit": target.limit, "unit": target.unit,
                                 "what": target.what}
        value = report.get(target.key)
        if value is None:
            entry.update(value=None, status="not run", passed=None)
        elif target.key == "full_protocol_minutes" and not protocol.get("full", True):
            entry.update(value=value, status="not run (reduced settings)", passed=None)
        else:
            passed = target.passes(float(value))
            entry.update(value=value, status="PASS" if passed else "FAIL", passed=passed)
        out[target.key] = entry
    return out


def format_table(report: dict[str, Any]) -> str:
    """The targets as a plain-text table, plus the other headline numbers."""
    lines = [f"{'target':<34} {'value':>10} {'limit':>12}  result"]
    for key, t in report["targets"].items():
        value = "-" if t["value"] is None else f"{t['value']:g}"
        lines.append(f"{key:<34} {value:>10} {t['op'] + ' ' + format(t['limit'], 'g'):>12}"
                     f"  {t['status']}")
    extra = [k for k in ("extract_speedup_vs_naive", "edn_ms_per_epoch_cpu",
                         "edn_fit_s_1000_epochs_cpu", "sweep_parallel_speedup",
                         "peak_rss_mb_1min_stream", "peak_rss_mb_1h_stream",
                         "predict_latency_ms_p50", "extract_latency_ms_p50",
                         "predict_cpu_ms_p99", "extract_cpu_ms_p99")
             if k in report]
    if extra:
        lines.append("")
        lines += [f"{k:<34} {report[k]:>10g}" for k in extra]
    load = report["machine"]
    lines.append("")
    mode = "quick" if report["quick"] else "full"
    lines.append(f"{mode} run of {', '.join(report['measurements'])}, "
                 f"{report['elapsed_s']:.0f} s; "
                 f"{load['usable_cpus']} CPUs, load average {load['load_average_before'][0]} "
                 f"-> {load['load_average_after'][0]}")
    return "\n".join(lines)
