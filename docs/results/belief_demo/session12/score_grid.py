"""Session 12: the grid (grid.py) scored by the rule of PREREGISTERED.md, best first.

Usage: python score_grid.py"""
import json, sys, collections
import pathlib
here = pathlib.Path(__file__).parent
rows = json.load(open(here / 'grid12.json')) + json.load(open(here / 'grid3.json'))
by = collections.defaultdict(list)
for r in rows:
    by[json.dumps(r['options'])].append(r)
out = []
for kw, rs in by.items():
    met = sum(r['methods'][r['best']]['floor_met'] for r in rs)
    lost = sum(max(r['methods'][r['best']]['points_lost'].values()) for r in rs) / len(rs)
    trials = sum(r['methods'][r['best']]['trials'] for r in rs) / len(rs)
    anym = {m: sum(r['methods'][m]['floor_met'] for r in rs) for m in rs[0]['methods']}
    cells = " ".join(f"s{r['seed']}:{r['best'][:6]} {r['methods'][r['best']]['trials']:.1f}t {max(r['methods'][r['best']]['points_lost'].values()):+.1f}" for r in sorted(rs, key=lambda r: r['seed']))
    out.append((-met, lost, trials, kw, len(rs), cells, anym))
for o in sorted(out):
    print(-o[0], f"lost {o[1]:+.2f} trials {o[2]:.2f}", o[3], o[4], "|", o[5], "| per method seeds met", o[6])
