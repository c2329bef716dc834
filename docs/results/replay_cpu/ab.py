"""A/B: alternate subprocesses of two trees; medians of replay CPU and replay/bare ratio."""
import json, os, statistics as st, subprocess, sys
rounds = int(sys.argv[1]); per = int(sys.argv[2])
trees = {"main": sys.argv[3], "new": sys.argv[4]}
res = {k: {"replay": [], "bare": []} for k in trees}
env = dict(os.environ, OMP_NUM_THREADS="1")
for r in range(rounds):
    for name, path in (trees.items() if r % 2 == 0 else reversed(list(trees.items()))):
        env["PYTHONPATH"] = path
        o = subprocess.run(["/work/main/.venv/bin/python", "/tmp/s6-replay/one.py", str(per)],
                           env=env, capture_output=True, text=True, check=True)
        d = json.loads(o.stdout.strip().splitlines()[-1])
        for k in d: res[name][k] += d[k]
for name, d in res.items():
    ratios = [a / b for a, b in zip(d["replay"], d["bare"])]
    print(f"{name}: replay cpu median {st.median(d['replay']):.3f} s  bare {st.median(d['bare']):.3f} s  "
          f"ratio median {st.median(ratios):.3f}  n={len(ratios)}  replay={[round(x,3) for x in d['replay']]}")
m, n = st.median(res["main"]["replay"]), st.median(res["new"]["replay"])
print(f"new/main replay cpu {n/m:.3f}; os.getloadavg {os.getloadavg()}")
