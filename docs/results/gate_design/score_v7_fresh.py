"""Session 12's fresh test of ``skill_by_total`` (PREREGISTERED.md of
docs/results/belief_demo/session12): per pair of a collect_v4.py directory, the shipped gate's
and the variant's mean gain over the baseline (all counts), the decisions that change, and
the (count) cells more than 1.5 points below the baseline for either.

Usage: python score_v7_fresh.py "DIR/seed7_*.json"
"""
import sys

import numpy as np
from score_v4 import curve, fixed, gate, load

from ikt_ros.gating.gate import decide

shipped, variant = gate(), gate({"skill_by_total": 1.0})
for pair, units in sorted(load(sys.argv[1]).items()):
    counts, base = curve(units, fixed(1.0, "linear"))
    _, a = curve(units, shipped)
    _, b = curve(units, variant)
    changed = sum(any(abs(decide(u["ev"]).weights[m] - decide(u["ev"], {"skill_by_total": 1.0})
                          .weights[m]) > 1e-12 for m in ("baseline", "kema")) for u in units)
    low_a = [c for c, g in zip(counts, a - base) if g < -1.5]
    low_b = [c for c, g in zip(counts, b - base) if g < -1.5]
    print(f"{pair}: shipped {np.mean(a - base):+.2f} variant {np.mean(b - base):+.2f} "
          f"(difference {np.mean(b - a):+.2f}); {changed} of {len(units)} decisions change; "
          f"cells below -1.5: shipped {low_a} variant {low_b}")
