"""Offline replay and extraction speed of a simulated UR5 session, against bare rosbags decoding.

The session (:func:`ikt_ros.sim.session.simulate`, written as an MCAP bag by
:func:`ikt_ros.sim.bag.write_bag`) is, in turn and in the same process, single-threaded:

- *bare decode*: opened with :class:`~ikt_ros.io.bags.BagReader` and every message read and
  deserialised by rosbags (the reference: what any Python consumer of the bag pays);
- *replay*: :func:`ikt_ros.replay.replay` with the KEMA bundle (bag_replay -> feature_extractor
  -> transfer_node in the offline host; opening the bag and loading the bundle included);
- *extract*: :func:`ikt_ros.extract.extract_bags`, batch path and (``extract_no_batch``) the
  per-message path.

Each is run ``1 + runs`` times, interleaved, the first round (one-off imports) reported
separately; the results are medians of the others. Speed = the bag's sensor-time duration /
wall time; ``*_vs_bare_decode_ratio`` = wall time / bare decode wall time (medians of the same
rounds, so both saw the same machine load); CPU times (``*_cpu_s``) are in ``details``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ikt_ros.bench.common import one_core
from ikt_ros.bench.data import Workspace


def bare_decode(bag: Path) -> int:
    """Read and deserialise every message of ``bag`` with rosbags; returns the count."""
    from ikt_ros.io.bags import BagReader

    count = 0
    with BagReader(bag) as reader:
        for _ in reader.messages():
            count += 1
    return count


def _timed(fn: Callable[[], Any]) -> tuple[float, float, Any]:
    wall, cpu = time.perf_counter(), time.process_time()
    result = fn()
    return time.perf_counter() - wall, time.process_time() - cpu, result


def measure(workspace: Workspace) -> dict[str, Any]:
    """``replay_speed_x_realtime``, the bare decode reference, extraction; module docstring."""
    from ikt_ros.config import load_profile
    from ikt_ros.extract import extract_bags
    from ikt_ros.replay import replay
    from ikt_ros.sim.bag import write_bag
    from ikt_ros.sim.session import select_objects, simulate

    quick = workspace.quick
    objects = select_objects(4 if quick else 10, workspace.seed + 3)
    trials = 2
    bag = workspace.root / "replay-session"
    profile = load_profile("ur5")
    summary = write_bag(bag, profile,
                        simulate("ur5", objects, workspace.behaviors, trials, workspace.seed))
    bundle = workspace.bundle("kema")
    runs = 2 if quick else 3
    jobs: dict[str, Callable[[], Any]] = {
        "bare_decode": lambda: bare_decode(bag),
        "replay": lambda: replay(bag, bundle, "ur5"),
        "extract": lambda: extract_bags([bag], profile)[1].extracted,
        "extract_no_batch": lambda: extract_bags([bag], profile, batch=False)[1].extracted,
    }
    wall: dict[str, list[float]] = {k: [] for k in jobs}
    cpu: dict[str, list[float]] = {k: [] for k in jobs}
    results: dict[str, Any] = {}
    with one_core():
        for _ in range(1 + runs):
            for name, job in jobs.items():
                w, c, results[name] = _timed(job)
                wall[name].append(w)
                cpu[name].append(c)
    med = {k: float(np.median(v[1:])) for k, v in wall.items()}
    med_cpu = {k: float(np.median(v[1:])) for k, v in cpu.items()}
    duration = summary.duration_s
    played = results["replay"]
    messages = sum(played.played.values())
    assert results["bare_decode"] == messages, (results["bare_decode"], messages)
    assert results["extract"] == results["extract_no_batch"]

    def speed(name: str) -> float:
        return round(duration / med[name], 1)

    return {
        "replay_speed_x_realtime": speed("replay"),
        "bare_decode_speed_x_realtime": speed("bare_decode"),
        "replay_vs_bare_decode_ratio": round(med["replay"] / med["bare_decode"], 2),
        "extract_speed_x_realtime": speed("extract"),
        "extract_no_batch_speed_x_realtime": speed("extract_no_batch"),
        "extract_vs_bare_decode_ratio": round(med["extract"] / med["bare_decode"], 2),
        "extract_batch_speedup": round(med["extract_no_batch"] / med["extract"], 2),
        "details": {
            "session": {"robot": "ur5", "objects": len(objects),
                        "behaviors": list(workspace.behaviors), "trials_per_object": trials,
                        "trials": summary.trials, "duration_s": round(duration, 1),
                        "messages": messages},
            "predictions": len(played.predictions),
            "extracted_trials": results["extract"],
            "wall_s": {k: [round(t, 3) for t in v] for k, v in wall.items()},
            "cpu_s": {k: [round(t, 3) for t in v] for k, v in cpu.items()},
            "median_cpu_s": {k: round(v, 3) for k, v in med_cpu.items()},
            "cpu_ratios": {
                "replay_vs_bare_decode": round(med_cpu["replay"] / med_cpu["bare_decode"], 2),
                "extract_vs_bare_decode": round(med_cpu["extract"] / med_cpu["bare_decode"], 2),
                "extract_batch_speedup": round(med_cpu["extract_no_batch"] / med_cpu["extract"],
                                               2),
            },
            "first_run_speed_x_realtime": round(duration / wall["replay"][0], 1),
            "messages_per_s": round(messages / med["replay"]),
            "bundle": "kema",
            "threads": 1,
        },
    }


def build_session(root: Path, seed: int = 0) -> tuple[Path, Path]:
    """The full-size bench session bag and KEMA bundle in ``root`` (as :func:`measure`)."""
    from ikt_ros.config import load_profile
    from ikt_ros.records import BEHAVIORS
    from ikt_ros.sim.bag import write_bag
    from ikt_ros.sim.session import select_objects, simulate

    workspace = Workspace(behaviors=BEHAVIORS, quick=False, seed=seed, root=root)
    bag = root / "replay-session"
    if not bag.exists():
        write_bag(bag, load_profile("ur5"),
                  simulate("ur5", select_objects(10, seed + 3), BEHAVIORS, 2, seed))
    bundle = root / "bundle-kema"
    return bag, bundle if bundle.exists() else workspace.bundle("kema")


def compare(bag: Path, bundle: Path, rounds: int = 3) -> dict[str, Any]:
    """Bare decode, replay and replay with ``batch: false``, interleaved ``1 + rounds`` times
    on one core; medians of the rounds after the first, wall and CPU, and the load average."""
    import os

    from ikt_ros.replay import replay

    jobs: dict[str, Callable[[], Any]] = {
        "bare_decode": lambda: bare_decode(bag),
        "replay": lambda: replay(bag, bundle, "ur5"),
        "replay_no_batch": lambda: replay(bag, bundle, "ur5",
                                          parameters={"bag_replay": {"batch": False}}),
    }
    wall: dict[str, list[float]] = {k: [] for k in jobs}
    cpu: dict[str, list[float]] = {k: [] for k in jobs}
    loads = [os.getloadavg()[0]]
    with one_core():
        for _ in range(1 + rounds):
            for name, job in jobs.items():
                w, c, _ = _timed(job)
                wall[name].append(w)
                cpu[name].append(c)
            loads.append(os.getloadavg()[0])
    med = {k: float(np.median(v[1:])) for k, v in wall.items()}
    med_cpu = {k: float(np.median(v[1:])) for k, v in cpu.items()}
    return {
        "median_wall_s": {k: round(v, 3) for k, v in med.items()},
        "median_cpu_s": {k: round(v, 3) for k, v in med_cpu.items()},
        "replay_vs_bare_decode_ratio": round(med["replay"] / med["bare_decode"], 2),
        "replay_no_batch_vs_bare_decode_ratio": round(med["replay_no_batch"]
                                                      / med["bare_decode"], 2),
        "cpu_ratio": round(med_cpu["replay"] / med_cpu["bare_decode"], 2),
        "load_average_1min": [round(min(loads), 2), round(max(loads), 2)],
    }


def split(bag: Path, bundle: Path, rounds: int = 3) -> dict[str, Any]:
    """The replay split into its set-up (:func:`ikt_ros.replay.pipeline`: bag open, bundle
    load, nodes) and its play loop (``Pipeline.run``), with bare decode beside them,
    ``1 + rounds`` times on one core; medians of the rounds after the first (s, CPU and wall)
    and the speeds by CPU time."""
    import os

    from ikt_ros.replay import pipeline

    parts: dict[str, list[tuple[float, float]]] = {"setup": [], "run": [], "bare_decode": []}
    loads = [os.getloadavg()[0]]
    with one_core():
        for _ in range(1 + rounds):
            w, c, pipe = _timed(lambda: pipeline(bag, bundle, "ur5"))
            parts["setup"].append((c, w))
            w, c, _ = _timed(pipe.run)
            parts["run"].append((c, w))
            w, c, _ = _timed(lambda: bare_decode(bag))
            parts["bare_decode"].append((c, w))
            loads.append(os.getloadavg()[0])
    from ikt_ros.io.bags import BagReader

    with BagReader(bag) as reader:
        duration = ((reader.end_ns or 0) - (reader.start_ns or 0)) / 1e9
    med = {k: (float(np.median([c for c, _ in v[1:]])), float(np.median([w for _, w in v[1:]])))
           for k, v in parts.items()}
    return {
        "median_cpu_s": {k: round(v[0], 3) for k, v in med.items()},
        "median_wall_s": {k: round(v[1], 3) for k, v in med.items()},
        "x_realtime_by_cpu": {"replay": round(duration / (med["setup"][0] + med["run"][0]), 1),
                              "play_loop": round(duration / med["run"][0], 1),
                              "bare_decode": round(duration / med["bare_decode"][0], 1)},
        "load_average_1min": [round(min(loads), 2), round(max(loads), 2)],
    }


if __name__ == "__main__":  # python -m ikt_ros.bench.replay FOLDER [ROUNDS] [split]
    import json
    import sys

    folder = Path(sys.argv[1])
    folder.mkdir(parents=True, exist_ok=True)
    session, kema = build_session(folder)
    n = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    job = split if sys.argv[3:] == ["split"] else compare
    print(json.dumps(job(session, kema, n), indent=1))
