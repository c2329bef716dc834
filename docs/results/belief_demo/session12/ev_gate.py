"""Session 12: the gated bundle's object level on the demo's design seeds with a gate variant
(prep_gate.py dumps) against the shipped gate (prep.py ... all dumps), the demo's options.

Usage: PYTHONPATH=.:docs/results/belief_demo python ev_gate.py OUT.json SHIPPED/inputs.json:VARIANT/inputs.json ...
"""
import json, sys
from ev import evaluate, fit
from ev2 import load
from ev_all_novel import verdict

OPTIONS = {"temperature_prior": 0.0}

if __name__ == "__main__":
    doc = {"options": OPTIONS}
    for pair in sys.argv[2:]:
        shipped, variant = pair.split(":")
        for name, path in (("shipped", shipped), ("variant", variant)):
            seed, inputs, _ = load(path)
            s = evaluate(fit(inputs["gated"], **OPTIONS), inputs["gated"][1])
            s["points_lost"], s["floor_met"] = verdict(s)
            doc.setdefault(f"seed {seed}", {})[name] = s
            print(seed, name, "all", s["all"], "stop", s["stop"], "trials", s["trials"],
                  "lost", s["points_lost"], flush=True)
    json.dump(doc, open(sys.argv[1], "w"), indent=1, default=float)
