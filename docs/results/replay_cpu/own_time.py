"""Own CPU time by source file of one replay of the bench session, under cProfile.

Usage: python own_time.py DIR   (DIR holds `replay-session` and `bundle-kema`, e.g. made with
ikt_ros.bench.data.Workspace(root=DIR).bundle("kema") and the session of ikt_ros/bench/replay.py)"""
import collections
import cProfile
import pstats
import sys
from pathlib import Path

from ikt_ros.replay import replay

root = Path(sys.argv[1])
bag, bundle = root / "replay-session", root / "bundle-kema"
replay(bag, bundle, "ur5")  # warm-up: imports, caches
profile = cProfile.Profile()
profile.enable()
replay(bag, bundle, "ur5")
profile.disable()
own: collections.Counter[str] = collections.Counter()
for (path, _, name), (_, _, tottime, _, _) in pstats.Stats(profile).stats.items():  # type: ignore[attr-defined]
    if "site-packages/" in path:
        key = "site-packages/" + path.split("site-packages/")[1].split("/")[0]
    elif path.startswith("~"):
        key = "builtin: " + name[:40]
    else:
        key = path.split("/ikt_ros/", 1)[-1] if "/ikt_ros/" in path else path
    own[key] += tottime
total = sum(own.values())
print(f"total {total:.3f} s")
for key, seconds in own.most_common(30):
    print(f"{seconds:.3f} s {100 * seconds / total:5.1f} %  {key}")
