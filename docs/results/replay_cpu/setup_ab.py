import json, os, subprocess, sys, statistics as st
code = r'''
import time, json
from pathlib import Path
from ikt_ros.bench.common import one_core
from ikt_ros.replay import pipeline
from ikt_ros.bundle import load_bundle
R = Path("/tmp/s6-replay-bench")
with one_core():
    pipeline(R/"replay-session", R/"bundle-kema", "ur5")
    s, b = [], []
    for _ in range(4):
        t = time.process_time(); pipeline(R/"replay-session", R/"bundle-kema", "ur5"); s.append(time.process_time()-t)
        t = time.process_time(); load_bundle(R/"bundle-kema"); b.append(time.process_time()-t)
print(json.dumps([s, b]))
'''
res = {k: ([], []) for k in ("main", "4")}
for r in range(3):
    for k in (("main", "4") if r % 2 == 0 else ("4", "main")):
        env = dict(os.environ, PYTHONPATH=f"/tmp/s6-replay/snap-{k}", OMP_NUM_THREADS="1")
        o = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
        s, b = json.loads(o.stdout.splitlines()[-1]); res[k][0].extend(s); res[k][1].extend(b)
for k, (s, b) in res.items():
    print(k, "pipeline setup median", round(st.median(s), 3), "load_bundle median", round(st.median(b), 3))
