"""docs/results.md 2e with the shipped gate: per source configuration -> shake-effort, KEMA and gated gains over the baseline,
seed means with spread. Usage: python summarize_multi.py"""
import json
import numpy as np
CFG = [("shake-force (single)", "docs/results/gated_shake-force_shake-effort_seed{k}.json"),
       ("shake-audio (single)", "docs/results/multi_shake-audio_shake-effort_seed{k}.json"),
       ("shake-force + shake-audio", "docs/results/multi_shake-force+shake-audio_shake-effort_seed{k}.json")]
print("| source(s) -> shake-effort | seeds | KEMA gain 4-20 | gated gain 4-20 (min..max) | gated gain 4-10 | gated worst (seed mean / any seed) |")
print("|---|---|---|---|---|---|")
for name, pat in CFG:
    rows = []
    seeds = []
    for k in (1, 2, 3):
        try:
            d = json.load(open(pat.format(k=k)))
        except FileNotFoundError:
            continue
        seeds.append(k)
        c = d["counts"]; g = d["methods"]["gated"]
        b = np.array([g[str(x)]["components"]["baseline"]["mean"] for x in c])
        km = np.array([g[str(x)]["components"]["kema"]["mean"] for x in c])
        m = np.array([g[str(x)]["mean"] for x in c])
        rows.append((km - b, m - b))
    small = [i for i, x in enumerate(c) if x <= 10]
    kg = [r[0].mean() for r in rows]; gg = [r[1].mean() for r in rows]; gs = [r[1][small].mean() for r in rows]
    curve = np.mean([r[1] for r in rows], axis=0)
    print(f"| {name} | {','.join(map(str, seeds))} | {np.mean(kg):+.1f} | {np.mean(gg):+.1f} ({min(gg):+.1f}..{max(gg):+.1f}) | {np.mean(gs):+.1f} | {curve.min():+.1f} / {min(r[1].min() for r in rows):+.1f} |")
