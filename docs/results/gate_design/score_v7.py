"""Gate variant of session 12 (issue 14): the skill rule's object bound counts every target
object (``skill_by_total``), scored offline on collect_v4.py data like score_v6.py.

Usage: python score_v7.py SEEDS SIM_DIR [OUT.md]          (sim contents: gains per pair)
       python score_v7.py changed REAL_GLOB                 (how many decisions change)
"""
import sys

import numpy as np
import score_v6
from score_v4 import fixed, gate, load

from ikt_ros.gating.gate import decide

score_v6.VARIANTS = {
    "KEMA alone": fixed(0.0, "linear"),
    "round 6 (shipped)": gate(),
    "skill rule bounded by every target object": gate({"skill_by_total": 1.0}),
}

if __name__ == "__main__":
    if sys.argv[1] == "changed":
        data = load(sys.argv[2])
        changed = total = 0
        for units in data.values():
            for u in units:
                a = decide(u["ev"]).weights
                b = decide(u["ev"], {"skill_by_total": 1.0}).weights
                total += 1
                changed += any(abs(a[m] - b[m]) > 1e-12 for m in a)
        print(f"{changed} of {total} decisions change")
    else:
        score_v6.main()
