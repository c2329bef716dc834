"""Peak memory of streaming extraction: a 1-hour 1 kHz stream vs a 1-minute one.

Each stream length runs in a fresh child process (``python -m ikt_ros.bench.memory``) so that
its peak resident set size is its own: the child reads its high-water mark ``VmHWM`` from
``/proc/self/status``, which ``exec`` resets (``getrusage(RUSAGE_SELF).ru_maxrss``, the
fallback elsewhere, keeps the parent's peak across ``fork`` + ``exec`` on Linux, so a bench
parent of 700 MB would report 700 MB for every child). The child feeds a
generator of UR5 records -- :class:`~ikt_ros.records.JointSample` and
:class:`~ikt_ros.records.WrenchSample` at ``rate_hz`` each, and behavior events cutting the
stream into 8 s trials with 2 s gaps -- through :class:`~ikt_ros.segmentation.Segmenter` and
:func:`~ikt_ros.features.extractor.extract_trial`, as ``ikt extract`` and the live node do.
Nothing is written to disk and nothing but the current trial is kept, so the peak should not
depend on the stream length. ``--quick`` compares 10 minutes with 1 minute.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time
from collections.abc import Iterator
from typing import Any

import numpy as np

from ikt_ros.records import (
    BEHAVIORS,
    BehaviorEventRecord,
    EventPhase,
    JointSample,
    WrenchSample,
)

TRIAL_S = 8.0
GAP_S = 2.0
MINUTES = {True: (1.0, 10.0), False: (1.0, 60.0)}
"""Short and long stream length in minutes per mode (``quick`` -> lengths)."""


def records(minutes: float, rate_hz: int, n_joints: int, seed: int = 0
            ) -> Iterator[JointSample | WrenchSample | BehaviorEventRecord]:
    """``minutes`` of joint states and wrenches at ``rate_hz`` each, plus START/END events.

    Sample values are drawn once per trial period and reused, so the generator itself holds
    ``O(period)`` memory and costs about a microsecond per record.
    """
    rng = np.random.default_rng(seed)
    period = round((TRIAL_S + GAP_S) * rate_hz)
    trial_len = round(TRIAL_S * rate_hz)
    effort = list(rng.normal(size=(period, n_joints)))
    force = list(rng.normal(size=(period, 3)))
    unused = np.full(n_joints, np.nan)
    torque = np.zeros(3)
    dt = 1_000_000_000 // rate_hz
    t0 = 1_700_000_000 * 1_000_000_000
    trial = 0
    for i in range(round(minutes * 60 * rate_hz)):
        phase, t = i % period, t0 + i * dt
        if phase in (0, trial_len):
            behavior = BEHAVIORS[trial % len(BEHAVIORS)]
            yield BehaviorEventRecord(
                t_ns=t, robot="ur5", behavior=behavior, object_label="", trial=trial,
                phase=EventPhase.START if phase == 0 else EventPhase.END)
            trial += phase != 0
        yield JointSample(t_ns=t, position=unused, velocity=unused, effort=effort[phase])
        yield WrenchSample(t_ns=t, force=force[phase], torque=torque)


def peak_rss_mb() -> float:
    """This process's peak resident set size in MB (VmHWM; ru_maxrss where /proc is absent)."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024  # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def stream(minutes: float, rate_hz: int) -> dict[str, Any]:
    """Segment and extract ``minutes`` of records in this process; peak RSS in MB."""
    from ikt_ros.config import load_profile
    from ikt_ros.features.extractor import extract_trial
    from ikt_ros.segmentation import Segmenter

    profile = load_profile("ur5")
    segmenter = Segmenter.from_profile(profile)
    before = peak_rss_mb()
    start = time.perf_counter()
    count = trials = 0
    for item in records(minutes, rate_hz, len(profile.joints)):
        count += 1
        for trial in segmenter.push(item):
            extract_trial(trial, profile.features)
            trials += 1
    for trial in segmenter.finish():
        extract_trial(trial, profile.features)
        trials += 1
    return {
        "minutes": minutes, "rate_hz": rate_hz, "records": count, "trials": trials,
        "seconds": round(time.perf_counter() - start, 2),
        "peak_rss_mb": round(peak_rss_mb(), 1),
        "rss_before_stream_mb": round(before, 1),
    }


def _child(minutes: float, rate_hz: int) -> dict[str, Any]:
    command = [sys.executable, "-m", "ikt_ros.bench.memory", "--minutes", str(minutes),
               "--rate", str(rate_hz)]
    done = subprocess.run(command, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"memory child failed ({done.returncode}): {done.stderr[-2000:]}")
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def measure(quick: bool, rate_hz: int = 1000) -> dict[str, Any]:
    """Peak RSS of the short and the long stream, each in its own child process."""
    short_min, long_min = MINUTES[quick]
    short = _child(short_min, rate_hz)
    long = _child(long_min, rate_hz)
    return {
        "peak_rss_mb_1min_stream": short["peak_rss_mb"],
        "peak_rss_mb_1h_stream": long["peak_rss_mb"],
        "peak_rss_ratio_long_vs_1min": round(long["peak_rss_mb"] / short["peak_rss_mb"], 3),
        "details": {
            "long_stream_minutes": long_min,
            "note": ("quick: the '1h' key holds a 10-minute stream" if quick
                     else "1 hour at 1 kHz"),
            "short": short, "long": long,
            "records_per_s": round(long["records"] / max(long["seconds"], 1e-9)),
        },
    }


def main(argv: list[str] | None = None) -> int:
    """Child entry point: stream, then print one JSON line."""
    parser = argparse.ArgumentParser(prog="python -m ikt_ros.bench.memory")
    parser.add_argument("--minutes", type=float, required=True)
    parser.add_argument("--rate", type=int, default=1000)
    args = parser.parse_args(argv)
    print(json.dumps(stream(args.minutes, args.rate)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
