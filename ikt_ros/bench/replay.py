"""Offline replay speed: a simulated UR5 session through bag_replay -> extractor -> transfer.

The session (:func:`ikt_ros.sim.session.simulate`, written as an MCAP bag by
:func:`ikt_ros.sim.bag.write_bag`) is replayed with :func:`ikt_ros.replay.replay` and the KEMA
bundle of the workspace, single-threaded. Speed = the bag's sensor-time duration / the wall time
of the whole :func:`~ikt_ros.replay.replay` call (opening the bag and loading the bundle
included). The first replay of a process also pays one-off imports; it is reported separately
and the median of the following runs is the result.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ikt_ros.bench.common import one_core
from ikt_ros.bench.data import Workspace


def measure(workspace: Workspace) -> dict[str, Any]:
    """``replay_speed_x_realtime`` and the session's size; see the module docstring."""
    from ikt_ros.config import load_profile
    from ikt_ros.replay import replay
    from ikt_ros.sim.bag import write_bag
    from ikt_ros.sim.session import select_objects, simulate

    quick = workspace.quick
    objects = select_objects(4 if quick else 10, workspace.seed + 3)
    trials = 2
    bag = workspace.root / "replay-session"
    summary = write_bag(bag, load_profile("ur5"),
                        simulate("ur5", objects, workspace.behaviors, trials, workspace.seed))
    bundle = workspace.bundle("kema")
    runs = 2 if quick else 3
    times = []
    result = None
    with one_core():
        for _ in range(1 + runs):
            start = time.perf_counter()
            result = replay(bag, bundle, "ur5")
            times.append(time.perf_counter() - start)
    assert result is not None
    median = float(np.median(times[1:]))
    messages = sum(result.played.values())
    return {
        "replay_speed_x_realtime": round(summary.duration_s / median, 1),
        "details": {
            "session": {"robot": "ur5", "objects": len(objects),
                        "behaviors": list(workspace.behaviors), "trials_per_object": trials,
                        "trials": summary.trials, "duration_s": round(summary.duration_s, 1),
                        "messages": messages},
            "predictions": len(result.predictions),
            "wall_s": [round(t, 3) for t in times],
            "first_run_speed_x_realtime": round(summary.duration_s / times[0], 1),
            "messages_per_s": round(messages / median),
            "bundle": "kema",
            "threads": 1,
        },
    }
