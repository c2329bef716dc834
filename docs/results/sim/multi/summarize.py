"""Summarise docs/results/sim/multi/*.json: ur5 <- baxter, fetch, baxter+fetch over fold seeds.

Writes docs/results/sim/multi/summary.json and summary.png; prints the markdown table rows.
"""
import glob
import json
import re
import sys
from collections import defaultdict

import numpy as np

folder = sys.argv[1] if len(sys.argv) > 1 else "docs/results/sim/multi"
COUNTS = [str(c) for c in range(4, 11)]
runs: dict = defaultdict(dict)
for path in sorted(glob.glob(f"{folder}/*_seed*.json")):
    name = path.rsplit("/", 1)[1][:-5]
    m = re.match(r"(weight|content)_(.+?)_(baxter\+fetch|baxter|fetch)_seed(\d+)", name)
    if not m:
        continue
    task, tctx, source, seed = m.group(1), m.group(2), m.group(3), int(m.group(4))
    report = json.load(open(path))
    key = (task, report["pairs"][0].split("->")[0].split("/")[-1] if source != "baxter+fetch"
           else report["pairs"][0].split("->")[0], tctx)
    runs[(task, tctx)][(source, seed)] = report
summary = {}
for (task, tctx), by in sorted(runs.items()):
    seeds = sorted({s for _, s in by})
    entry: dict = {"task": task, "target_context": tctx, "seeds": seeds, "methods": {}}
    curves = {}
    base = {s: [by[("baxter", s)]["methods"]["baseline"][c]["mean"] for c in COUNTS]
            for s in seeds if ("baxter", s) in by}
    curves["baseline"] = base
    for source in ("baxter", "fetch", "baxter+fetch"):
        curves[source] = {s: [by[(source, s)]["methods"]["kema"][c]["mean"] for c in COUNTS]
                          for s in seeds if (source, s) in by}
    complete = [s for s in seeds if all(s in curves[k] for k in curves)]
    entry["complete_seeds"] = complete
    for k, per_seed in curves.items():
        arr = np.array([per_seed[s] for s in complete])
        if arr.size == 0:
            continue
        b = np.array([base[s] for s in complete])
        per_seed_mean = arr.mean(axis=1)
        gain = (arr - b).mean(axis=1)
        entry["methods"][k] = {
            "mean_by_count": dict(zip(COUNTS, np.round(arr.mean(axis=0), 2).tolist())),
            "mean_4_10": round(float(per_seed_mean.mean()), 2),
            "mean_4_10_per_seed": np.round(per_seed_mean, 2).tolist(),
            "seed_spread": round(float(per_seed_mean.max() - per_seed_mean.min()), 2),
            "gain_4_10": round(float(gain.mean()), 2),
            "gain_4_10_per_seed": np.round(gain, 2).tolist(),
            "worst_gain": round(float((arr - b).mean(axis=0).min()), 2),
        }
    meth = entry["methods"]
    if {"baxter", "fetch", "baxter+fetch"} <= set(meth):
        best = max(("baxter", "fetch"), key=lambda k: meth[k]["mean_4_10"])
        entry["better_single"] = best
        entry["two_minus_better_single"] = round(meth["baxter+fetch"]["mean_4_10"]
                                                 - meth[best]["mean_4_10"], 2)
        per = [a - b for a, b in zip(meth["baxter+fetch"]["mean_4_10_per_seed"],
                                     meth[best]["mean_4_10_per_seed"])]
        entry["two_minus_better_single_per_seed"] = np.round(per, 2).tolist()
        # stricter: against whichever single source was better on that seed
        per_best = [t - max(a, b) for t, a, b in zip(meth["baxter+fetch"]["mean_4_10_per_seed"],
                                                     meth["baxter"]["mean_4_10_per_seed"],
                                                     meth["fetch"]["mean_4_10_per_seed"])]
        entry["two_minus_best_single_of_each_seed"] = np.round(per_best, 2).tolist()
    summary[f"{task}:{tctx}"] = entry
    row = " | ".join(f"{meth[k]['mean_4_10']:.1f} ({meth[k]['gain_4_10']:+.1f})"
                     for k in ("baseline", "baxter", "fetch", "baxter+fetch") if k in meth)
    print(f"| {task} | {tctx} | {len(complete)} | {row} | "
          f"{entry.get('two_minus_better_single', float('nan')):+.1f} "
          f"({', '.join(f'{x:+.1f}' for x in entry.get('two_minus_best_single_of_each_seed', []))}) |")
json.dump(summary, open(f"{folder}/summary.json", "w"), indent=1)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

fig, axes = plt.subplots(1, len(summary), figsize=(5.2 * len(summary), 4), squeeze=False)
for ax, (key, entry) in zip(axes[0], summary.items()):
    for k, style in (("baseline", "k--"), ("baxter", "C0-o"), ("fetch", "C1-s"),
                     ("baxter+fetch", "C3-^")):
        if k in entry["methods"]:
            ys = list(entry["methods"][k]["mean_by_count"].values())
            label = "target only" if k == "baseline" else f"KEMA from {k}"
            ax.plot([int(c) for c in COUNTS], ys, style, label=label)
    ax.set_title(f"ur5 {entry['task']}, {entry['target_context']} "
                 f"({len(entry['complete_seeds'])} seeds x 10 folds)")
    ax.set_xlabel("target objects")
    ax.set_ylabel("accuracy (%)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
fig.tight_layout()
fig.savefig(f"{folder}/summary.png", dpi=110)
