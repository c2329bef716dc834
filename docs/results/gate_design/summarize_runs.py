"""Markdown tables from `ikt evaluate --methods gated` JSONs (docs/results.md 2d, simulator.md).

Usage: python summarize_runs.py SEEDS PATTERN PAIR [PAIR ...]
  SEEDS: comma-separated fold seeds; PATTERN: path with {pair} and {k}, e.g.
  docs/results/gated_{pair}_seed{k}.json; PAIR: the {pair} part, e.g. shake-force_shake-effort.
Per pair and seed: baseline average, KEMA and gated gains over the baseline (candidates scored on
the same rows, methods.gated.<count>.components), over all counts and over 4-10, the worst
count and the gain per count. Then per pair the mean over seeds with min..max, and the floor read
both ways: the lowest point of the seed-mean gain curve, and the lowest single (seed, count)."""
import json
import sys

import numpy as np


def curves(path):
    d = json.load(open(path))
    counts = d["counts"]
    g = d["methods"]["gated"]
    b = np.array([g[str(c)]["components"]["baseline"]["mean"] for c in counts])
    k = np.array([g[str(c)]["components"]["kema"]["mean"] for c in counts])
    m = np.array([g[str(c)]["mean"] for c in counts])
    return counts, b, k, m, d.get("elapsed_s")


def main(seeds, pattern, pairs):
    print("| pair | seed | baseline avg | KEMA gain | gated gain | gated gain 4-10 | gated worst | gated gain per count |")
    print("|---|---|---|---|---|---|---|---|")
    summary = {}
    for pair in pairs:
        rows = []
        for k in seeds:
            counts, b, km, g, _ = curves(pattern.format(pair=pair, k=k))
            small = [i for i, c in enumerate(counts) if c <= 10]
            gg = g - b
            rows.append((b, km, g))
            print(f"| {pair} | {k} | {b.mean():.1f} | {(km - b).mean():+.1f} | {gg.mean():+.1f} | "
                  f"{gg[small].mean():+.1f} | {gg.min():+.1f} ({counts[int(np.argmin(gg))]}) | "
                  + " ".join(f"{x:+.1f}" for x in gg) + " |")
        summary[pair] = (counts, rows)
    print()
    print("| pair | KEMA gain (min..max over seeds) | gated gain (min..max) | gated gain 4-10 (min..max) | KEMA worst: seed-mean curve / any seed | gated worst: seed-mean curve / any (seed, count) | gated seed-mean gain per count |")
    print("|---|---|---|---|---|---|---|")
    for pair, (counts, rows) in summary.items():
        small = [i for i, c in enumerate(counts) if c <= 10]
        kg = [(km - b).mean() for b, km, _ in rows]
        gg = [(g - b).mean() for b, _, g in rows]
        gs = [(g - b)[small].mean() for b, _, g in rows]
        kcurve = np.mean([km - b for b, km, _ in rows], axis=0)
        gcurve = np.mean([g - b for b, _, g in rows], axis=0)
        cells = [(float((g - b)[i]), seeds[j], counts[i]) for j, (b, _, g) in enumerate(rows)
                 for i in range(len(counts))]
        kcells = [float((km - b)[i]) for b, km, _ in rows for i in range(len(counts))]
        worst = min(cells)
        print(f"| {pair} | {np.mean(kg):+.1f} ({min(kg):+.1f}..{max(kg):+.1f}) | **{np.mean(gg):+.1f}** "
              f"({min(gg):+.1f}..{max(gg):+.1f}) | {np.mean(gs):+.1f} ({min(gs):+.1f}..{max(gs):+.1f}) | "
              f"{kcurve.min():+.1f} / {min(kcells):+.1f} | {gcurve.min():+.1f} ({counts[int(np.argmin(gcurve))]}) / "
              f"{worst[0]:+.1f} (seed {worst[1]}, {worst[2]}) | " + " ".join(f"{x:+.1f}" for x in gcurve) + " |")


if __name__ == "__main__":
    main([int(s) for s in sys.argv[1].split(",")], sys.argv[2], sys.argv[3:])
