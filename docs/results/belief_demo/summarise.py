"""Summarise ev2/ev3/ev4 JSONs: per (method | variant), each design seed's all-fused and stop
accuracy (weight/contents) and trials, then the mean trials, mean points lost at the stop and
how many seeds meet the demo's early-stop floor (< 7 trials, <= 2 points lost on each property).

Usage: python summarise.py A.json [B.json ...]
"""
import collections, json, sys

docs = {}
for p in sys.argv[1:]:
    for k, v in json.load(open(p)).items():
        if k.startswith("seed "):
            docs.setdefault(k, {}).update(v)
rows = collections.defaultdict(dict)
for seed, d in docs.items():
    for k, s in d.items():
        if k != "held_out_contexts":
            rows[k][seed] = s
print(f"{'method | variant':34s} seed: all w/c  stop w/c  trials || mean trials, mean lost w/c, "
      "max lost, seeds meeting the floor")
for k, per in rows.items():
    cells, tr, lw, lc, met = [], [], [], [], 0
    for seed in sorted(per):
        s = per[seed]
        lost = {t: s["all"][t] - s["stop"][t] for t in ("weight", "content")}
        cells.append(f"{seed[-1]}: {s['all']['weight']:.0f}/{s['all']['content']:.0f} "
                     f"{s['stop']['weight']:.0f}/{s['stop']['content']:.0f} {s['trials']:.1f}")
        tr.append(s["trials"]); lw.append(lost["weight"]); lc.append(lost["content"])
        met += s["trials"] < 7 and max(lost.values()) <= 2
    n = len(tr)
    print(f"{k:34s} " + " | ".join(cells) + f" || {sum(tr) / n:.2f}, {sum(lw) / n:+.1f}/"
          f"{sum(lc) / n:+.1f}, {max(lw + lc):+.1f}, {met}/{n}")
