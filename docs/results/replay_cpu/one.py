"""CPU seconds of replays (and bare decodes) of the bench session in this process, JSON."""
import json, sys, time
from pathlib import Path
from ikt_ros.bench.common import one_core
from ikt_ros.bench.replay import bare_decode
from ikt_ros.replay import replay
R = Path("/tmp/s6-replay-bench")
n = int(sys.argv[1])
bag, bundle = R / "replay-session", R / (sys.argv[2] if len(sys.argv) > 2 else "bundle-kema")
out = {"replay": [], "bare": []}
with one_core():
    replay(bag, bundle, "ur5"); bare_decode(bag)
    for _ in range(n):
        t = time.process_time(); replay(bag, bundle, "ur5"); out["replay"].append(time.process_time() - t)
        t = time.process_time(); bare_decode(bag); out["bare"].append(time.process_time() - t)
print(json.dumps(out))
