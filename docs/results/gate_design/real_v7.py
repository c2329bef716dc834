"""Session 12: skill_by_total against the shipped gate on the real seed 4-6 collections (collect_v4.py real K 10 ... in /tmp/s10/g4): per (seed, pair) mean gain, and the gains at 9 and 10 objects."""
import numpy as np
from score_v4 import load, curve, gate, fixed
shipped, variant = gate(), gate({"skill_by_total": 1.0})
for s in (4, 5, 6):
    data = load(f"/tmp/s10/g4/seed{s}_weight_*.json")
    for pair, units in sorted(data.items()):
        c, base = curve(units, fixed(1.0, "linear"))
        _, a = curve(units, shipped); _, b = curve(units, variant)
        i = [k for k, x in enumerate(c) if x in (9, 10)]
        print(s, pair.split("_",1)[1], f"shipped {np.mean(a-base):+.2f} variant {np.mean(b-base):+.2f}",
              "at 9/10:", " ".join(f"{a[k]-base[k]:+.1f}->{b[k]-base[k]:+.1f}" for k in i))
