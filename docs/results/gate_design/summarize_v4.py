"""Round-4 report tables (markdown) from collect_v4.py data on the reporting seeds.

Usage: python summarize_v4.py SEEDS DIR KIND   (SEEDS "1,2,3"; KIND real|sim)
Per pair and seed: baseline mean accuracy, the gain over the baseline of KEMA, of the round-2
gate and of the round-4 gate (mean over the counts, worst count), then over the seeds: the mean
gain (min..max), the worst point of the seed-mean curve and the worst (seed, count) cell, and
the floors of issue 14. All gates are scored by ikt_ros.gating.gate.decide on the collected
evidence and test probabilities (the candidates of ``ikt evaluate --methods gated``)."""
import sys

import numpy as np
from score_v4 import AUDIO, VARIANTS, curve, load

METHODS = {"KEMA": "kema", "round 2": "round 2 (log 1:1, shrink 64, guard)",
           "round 4": "round 4 (shipped: round 2 + baseline skill rule)"}


def main(seeds: list[int], d: str, kind: str) -> None:
    per = {}  # pair -> seed -> method -> gain curve
    counts = None
    for k in seeds:
        for pair, units in load(f"{d}/seed{k}_*.json").items():
            folds = len({u["fold"] for u in units})
            counts, base = curve(units, VARIANTS["baseline"])
            row = {"baseline": base, "folds": folds}
            for label, name in METHODS.items():
                row[label] = curve(units, VARIANTS[name])[1] - base
            per.setdefault(pair, {})[k] = row
    print(f"counts {counts}\n")
    print("| pair | seed | folds | baseline avg | KEMA gain | round-2 gain (worst) | "
          "round-4 gain (worst) | round-4 gain per count |")
    print("|---|---|---|---|---|---|---|---|")
    for pair, by_seed in per.items():
        for k, r in sorted(by_seed.items()):
            g4 = r["round 4"]
            worst2 = counts[int(np.argmin(r["round 2"]))]
            worst4 = counts[int(np.argmin(g4))]
            print(f"| {pair} | {k} | {r['folds']} | {r['baseline'].mean():.1f} | "
                  f"{r['KEMA'].mean():+.1f} | {r['round 2'].mean():+.1f} "
                  f"({r['round 2'].min():+.1f} at {worst2}) | **{g4.mean():+.1f}** "
                  f"({g4.min():+.1f} at {worst4}) | " + " ".join(f"{x:+.1f}" for x in g4) + " |")
    print("\nOver the seeds (mean of per-seed gains, min..max; worst: seed-mean curve / any "
          "(seed, count) cell):\n")
    print("| pair | seeds | KEMA | round 2 | round 4 | round-2 worst | round-4 worst |")
    print("|---|---|---|---|---|---|---|")
    floors = {label: {"gain": {}, "cell": {}, "curve": {}} for label in METHODS}
    for pair, by_seed in per.items():
        cells = []
        for label in METHODS:
            gains = np.array([r[label].mean() for r in by_seed.values()])
            mean_curve = np.mean([r[label] for r in by_seed.values()], axis=0)
            cell = min(r[label].min() for r in by_seed.values())
            floors[label]["gain"][pair] = gains.mean()
            floors[label]["cell"][pair] = cell
            floors[label]["curve"][pair] = mean_curve.min()
            cells.append(f"{gains.mean():+.1f} ({gains.min():+.1f}..{gains.max():+.1f})")
        w = [f"{floors[m]['curve'][pair]:+.1f} / {floors[m]['cell'][pair]:+.1f}"
             for m in ("round 2", "round 4")]
        print(f"| {pair} | {','.join(map(str, sorted(by_seed)))} | " + " | ".join(cells)
              + f" | {w[0]} | {w[1]} |")
    print()
    for label in METHODS:
        g, c, cu = floors[label]["gain"], floors[label]["cell"], floors[label]["curve"]
        if kind == "real":
            print(f"- {label}: pairs with mean gain >= +3: {sum(x >= 3 for x in g.values())}/"
                  f"{len(g)}; worst seed-mean count {min(cu.values()):+.1f}; worst (seed, count) "
                  f"cell {min(c.values()):+.1f}; cells below -1.5: see the table")
        else:
            audio = [g[a] for a in AUDIO if a in g]
            print(f"- {label}: lowest pair mean gain (4-10) {min(g.values()):+.1f} "
                  f"({min(g, key=g.get)}); pairs below -1: {sum(x < -1 for x in g.values())}/"
                  f"{len(g)}; audio content pairs >= +4: {sum(x >= 4 for x in audio)}/"
                  f"{len(audio)} (lowest {min(audio, default=float('nan')):+.1f})")
    if kind == "real":
        for label in METHODS:
            bad = [(pair, k, counts[i], r[label][i]) for pair, by in per.items()
                   for k, r in by.items() for i in range(len(counts)) if r[label][i] < -1.5]
            print(f"- {label}: (pair, seed, count) cells below -1.5: {len(bad)} "
                  + ", ".join(f"{p} s{k} n{c} {x:+.1f}" for p, k, c, x in bad))


if __name__ == "__main__":
    main([int(x) for x in sys.argv[1].split(",")], sys.argv[2], sys.argv[3])
