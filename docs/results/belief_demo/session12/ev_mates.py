"""Session 12: session 8's class-mate variants of the belief fit (ev5.py: `mates`, `w0.25`),
every method fitted the same way, scored on design seeds with every unexplored object novel
(prep.py S DIR baseline,kema,gated,edn all). Never run on seed 0.

Usage: PYTHONPATH=.:docs/results/belief_demo python ev_mates.py OUT.json DIR1/inputs.json ...
"""
import json, sys
from ev import evaluate, fit
from ev2 import load
from ev5 import reweighted
from ev_all_novel import METHODS, verdict

OPTIONS = {"temperature_prior": 0.0}
VARIANTS = {"full": None, "mates": 0.0, "w0.25": 0.25}

if __name__ == "__main__":
    doc = {"options": OPTIONS}
    for path in sys.argv[2:]:
        seed, inputs, _ = load(path)
        entry = doc.setdefault(f"seed {seed}", {})
        for name, w in VARIANTS.items():
            per = {}
            for m in METHODS:
                inp = inputs[m] if w is None else reweighted(inputs[m], w)
                s = evaluate(fit(inp, **OPTIONS), inp[1])
                s["points_lost"], s["floor_met"] = verdict(s)
                per[m] = s
            best = max(per, key=lambda m: sum(per[m]["all"].values()))
            per["best"] = {"method": best, "floor_met": per[best]["floor_met"]}
            entry[name] = per
            print(seed, name, "best", best, per[best]["all"], "->", per[best]["stop"],
                  per[best]["trials"], "lost", per[best]["points_lost"], "floor",
                  per[best]["floor_met"], flush=True)
            json.dump(doc, open(sys.argv[1], "w"), indent=1, default=float)
