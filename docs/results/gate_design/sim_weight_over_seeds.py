"""Issue 14's sim floor "no pair's mean gain over 4-10 objects below -1", read over every fold
seed the shipped gate has been scored on for the seven weight pairs (session 13).

The weight pairs' decisions are those of gate round 4 (round 6's coverage prior cannot move a
weight pair: 4 classes, every count from 4 covers them). Seeds 1-3 come from round 4's exports
(``docs/results/gate_round4/sim_seedK.json``, accuracy of ``gated_round4`` and ``baseline`` per
unit); any other seed from a ``collect_v4.py sim K 10 ... weight`` directory, scored with the
shipped gate (``decide`` with the defaults). No choice is made here.

Usage: python sim_weight_over_seeds.py "DIR/seed{k}_weight_*.json" 4,5,6,7
"""
import json
import sys
from pathlib import Path

import numpy as np
from score_v4 import curve, fixed, gate, load

ROUND4 = Path(__file__).resolve().parent.parent / "gate_round4"


def from_export(seed):
    """pair -> (counts, gain per count) from round 4's export of ``seed``."""
    doc = json.loads((ROUND4 / f"sim_seed{seed}.json").read_text())
    out = {}
    for pair, units in doc["pairs"].items():
        if not pair.startswith("weight_"):
            continue
        counts = sorted({u["count"] for u in units})
        gain = [100 * np.mean([u["accuracy"]["gated_round4"] - u["accuracy"]["baseline"]
                               for u in units if u["count"] == c]) for c in counts]
        out[pair] = (counts, np.asarray(gain))
    return out


def from_collection(pattern):
    out = {}
    for pair, units in sorted(load(pattern).items()):
        counts, base = curve(units, fixed(1.0, "linear"))
        _, shipped = curve(units, gate())
        out[pair] = (list(counts), shipped - base)  # percent points
    return out


if __name__ == "__main__":
    pattern, fresh = sys.argv[1], [int(k) for k in sys.argv[2].split(",")]
    per_seed = {k: from_export(k) for k in (1, 2, 3)}
    for k in fresh:
        per_seed[k] = from_collection(pattern.format(k=k))
    pairs = sorted({p for v in per_seed.values() for p in v})
    seeds = sorted(per_seed)
    print("| pair | " + " | ".join(f"seed {k}" for k in seeds) + " | mean over seeds | "
          "seeds below -1 | worst count of the seed-mean curve | seed-mean gain per count |")
    print("|---|" + "---|" * (len(seeds) + 4))
    for pair in pairs:
        means = [float(np.mean(per_seed[k][pair][1])) for k in seeds if pair in per_seed[k]]
        curves = np.asarray([per_seed[k][pair][1] for k in seeds if pair in per_seed[k]])
        counts = per_seed[seeds[0]][pair][0]
        worst = int(np.argmin(curves.mean(axis=0)))
        print(f"| {pair} | " + " | ".join(f"{m:+.2f}" for m in means) +
              f" | **{np.mean(means):+.2f}** | {sum(m < -1 for m in means)} of {len(means)} | "
              f"{curves.mean(axis=0)[worst]:+.1f} at {counts[worst]} | " +
              " ".join(f"{g:+.1f}" for g in curves.mean(axis=0)) + " |")
