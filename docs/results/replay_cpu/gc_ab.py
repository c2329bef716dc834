"""Session 10, measured and not adopted: a raised generation-0 GC threshold during a replay.

Usage: python gc_ab.py DIR N host|whole   (DIR as for own_time.py; N interleaved pairs)
``host``: the threshold is raised (50,000 instead of 700) inside OfflineHost.run only;
``whole``: around the whole replay() call, set-up included. Prints the median CPU seconds of
each side and the median of the paired ratios (raised / default), one core."""
import gc
import statistics
import sys
import time
from contextlib import contextmanager
from pathlib import Path

from ikt_ros.bench.common import one_core
from ikt_ros.replay import replay
from ikt_ros.runtime.offline import OfflineHost


@contextmanager
def raised(young: int = 50_000):
    before = gc.get_threshold()
    gc.set_threshold(young, *before[1:])
    try:
        yield
    finally:
        gc.set_threshold(*before)


root, pairs, where = Path(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
bag, bundle = root / "replay-session", root / "bundle-kema"
plain_run = OfflineHost.run


def host_run(self, until=None):
    with raised():
        return plain_run(self, until)


def one(side: str) -> float:
    OfflineHost.run = host_run if side == "raised" and where == "host" else plain_run
    t = time.process_time()
    if side == "raised" and where == "whole":
        with raised():
            replay(bag, bundle, "ur5")
    else:
        replay(bag, bundle, "ur5")
    return time.process_time() - t


cpu: dict[str, list[float]] = {"default": [], "raised": []}
with one_core():
    replay(bag, bundle, "ur5")
    for i in range(pairs):
        for side in ("default", "raised") if i % 2 else ("raised", "default"):
            cpu[side].append(one(side))
ratios = [r / d for r, d in zip(cpu["raised"], cpu["default"])]
print(where, {k: round(statistics.median(v), 3) for k, v in cpu.items()},
      "paired ratio median", round(statistics.median(ratios), 3))
