"""Session 13: for each demo bundle, the Pareto front over fixed per-property stop thresholds
(tw, tc) across design seeds: the most trials any seed uses against the most points any seed
loses on any property. Shows how far a fixed pair is from the floor on all seeds at once.

Usage (from the repository root): PYTHONPATH=.:docs/results/belief_demo:docs/results/belief_demo/session12:docs/results/belief_demo/session13 python docs/results/belief_demo/session13/pareto.py OUT.json DIR1/inputs.json ...
"""
import json, sys
from stop_pairs import GRID, METHODS, score_pair, walks_of

if __name__ == "__main__":
    seeds = [walks_of(p) for p in sys.argv[2:]]
    doc = {"seeds": [s for s, _ in seeds]}
    for m in METHODS:
        pts = []
        for tw in GRID:
            for tc in GRID:
                sc = [score_pair(w[m][2], tw, tc) for _, w in seeds]
                pts.append((max(k for k, _ in sc), max(max(l.values()) for _, l in sc), tw, tc,
                            [round(k, 2) for k, _ in sc], [l for _, l in sc]))
        front = []
        for p in sorted(pts):
            if not front or p[1] < front[-1][1] - 1e-9:
                front.append(p)
        doc[m] = [{"max_trials": round(a, 2), "max_lost": b, "pair": [tw, tc], "trials": ks,
                   "lost": ls} for a, b, tw, tc, ks, ls in front]
        print(m)
        for f in doc[m]:
            if f["max_trials"] <= 10:
                print("  ", f["max_trials"], f["max_lost"], f["pair"], f["trials"])
    json.dump(doc, open(sys.argv[1], "w"), indent=1)
