"""Issue 14's real-data floors for the round-4 gate over any fold seeds, from the exported
JSON of export_v4.py (real_seedK.json here). Usage: python over_seeds.py 1,2,3,4,5,6
Per pair: the mean gain over the baseline (mean over seeds of the mean over counts 4..20), the
worst count of the seed-mean curve, and the (seed, count) cells more than 1.5 points below."""
import json
import sys
from pathlib import Path

import numpy as np

here = Path(__file__).parent
seeds = [int(s) for s in sys.argv[1].split(",")]
gains: dict[str, dict[int, dict[int, float]]] = {}  # pair -> seed -> count -> gain (points)
for k in seeds:
    for pair, rows in json.load(open(here / f"real_seed{k}.json"))["pairs"].items():
        by_count: dict[int, list[tuple[float, float]]] = {}
        for r in rows:
            a = r["accuracy"]
            by_count.setdefault(r["count"], []).append((a["gated_round4"], a["baseline"]))
        gains.setdefault(pair, {})[k] = {c: 100 * float(np.mean([g - b for g, b in v]))
                                         for c, v in sorted(by_count.items())}
print(f"seeds {seeds}\n")
print("| pair | mean gain (per seed) | worst count of the seed-mean curve | cells below -1.5 |")
print("|---|---|---|---|")
met_mean = 0
for pair, per_seed in sorted(gains.items()):
    counts = sorted(next(iter(per_seed.values())))
    curve = np.array([[per_seed[k][c] for c in counts] for k in seeds])  # (seeds, counts)
    mean = float(curve.mean())
    met_mean += mean >= 3
    worst = int(np.argmin(curve.mean(axis=0)))
    bad = [f"s{k} n{c} {per_seed[k][c]:+.1f}" for k in seeds for c in counts
           if per_seed[k][c] < -1.5]
    print(f"| {pair} | {mean:+.2f} ({', '.join(f'{curve[i].mean():+.1f}' for i in range(len(seeds)))}) "
          f"| {curve.mean(axis=0)[worst]:+.1f} at {counts[worst]} | {len(bad)}: {', '.join(bad) or '-'} |")
print(f"\npairs with mean gain >= +3: {met_mean} of {len(gains)}")
