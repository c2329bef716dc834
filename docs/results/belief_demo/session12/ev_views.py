"""Session 12: the KEMA bundle's belief fitted on the geometric mean of its two out-of-fold
views (ev3.py's `averaged`: in-projection, optimistic; held out from the projection,
pessimistic; w = the held-out view's share, 1 = the demo's today), with the demo's belief
options, scored on design seeds whose novel objects are every unexplored object. Never run
on seed 0.

Usage: PYTHONPATH=.:docs/results/belief_demo python ev_views.py OUT.json DIR1/inputs.json ...
"""
import json, sys
from ev import evaluate, fit
from ev2 import load
from ev3 import averaged
from ev_all_novel import verdict

OPTIONS = {"temperature_prior": 0.0}
SHARES = (0.25, 0.5, 0.75, 1.0)

if __name__ == "__main__":
    doc = {"options": OPTIONS}
    for path in sys.argv[2:]:
        seed, inputs, _ = load(path)
        tabs_in, ev, classes, fb = inputs["kema"]
        tabs_out = inputs["kema:mixed"][0]
        entry = doc.setdefault(f"seed {seed}", {})
        for w in SHARES:
            tabs = {t: None if tabs_in[t] is None or tabs_out[t] is None
                    else averaged(tabs_in[t], tabs_out[t], w) for t in tabs_in}
            s = evaluate(fit((tabs, ev, classes, fb), **OPTIONS), ev)
            s["points_lost"], s["floor_met"] = verdict(s)
            entry[f"kema held-out share {w}"] = s
            print(seed, w, "all", s["all"], "stop", s["stop"], "trials", s["trials"], "lost",
                  s["points_lost"], "floor", s["floor_met"], "ece", s["ece_walk"], flush=True)
            json.dump(doc, open(sys.argv[1], "w"), indent=1, default=float)
