import sys
from pathlib import Path
from ikt_ros.bench.data import Workspace
from ikt_ros.records import BEHAVIORS
root = Path("/tmp/s6-replay-bench")
ws = Workspace(behaviors=BEHAVIORS, quick=False, seed=0, root=root)
for m in sys.argv[1:]:
    p = root / f"bundle-{m}"
    if not p.exists():
        print(m, ws.bundle(m))
