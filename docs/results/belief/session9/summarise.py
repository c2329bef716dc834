"""Session 9: own vs borrowed context statistics at 10 target objects, before and after the
source-mass check scored candidates with the deployed weights (docs/belief.md, session 9).

Usage: python summarise.py [PREFIX [SEEDS [DIR]]]   (reads
{DIR}/{PREFIX}{real,sim}_{weight,content}_seed{K}.json for K in SEEDS; defaults: "", 0,1, here;
session 10: python summarise.py "" 2,3 ../session10)
Worst k / mean over k of the borrowed plan's gain over the target's own, in points.
"""
import json
import sys
from collections import Counter
from pathlib import Path

prefix = sys.argv[1] if len(sys.argv) > 1 else ""
seeds = [int(k) for k in sys.argv[2].split(",")] if len(sys.argv) > 2 else [0, 1]
here = Path(__file__).parent / sys.argv[3] if len(sys.argv) > 3 else Path(__file__).parent
print("| data, task | seed | all behaviors own / borrowed | fixed | learned | active | used per fold |")
print("|---|---|---|---|---|---|---|")
for data in ("real", "sim"):
    for task in ("weight", "content"):
        for seed in seeds:
            r = json.loads((here / f"{prefix}{data}_{task}_seed{seed}.json").read_text())
            own = r["methods"]["baseline"]["10"]
            bor = own["borrowed"]
            cells = []
            for order in ("fixed", "learned", "active"):
                a, b = own["orders"][order]["accuracy_by_k"], bor["orders"][order]["accuracy_by_k"]
                gain = [y - x for x, y in zip(a, b)]
                cells.append(f"{min(gain):+.1f} / {sum(gain) / len(gain):+.1f}")
            used = Counter(c["used"] for c in bor["choices"])
            print(f"| {data}, {task} | {seed} | {own['all_behaviors_accuracy']:.1f} / "
                  f"{bor['all_behaviors_accuracy']:.1f} | " + " | ".join(cells) + " | "
                  + ", ".join(f"{k} {v}" for k, v in sorted(used.items())) + " |")
