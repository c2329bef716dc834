"""Session 12: what an operator's ``stop_confidence`` (transfer_node; every property settled
at that posterior maximum, after any number of trials) buys and costs, against the bundle's
learned thresholds, on the design seeds with every unexplored object novel (prep.py ... all).
Guidance for integrators, not a choice: the demo keeps the learned thresholds.

Usage: PYTHONPATH=.:docs/results/belief_demo python ev_stop_confidence.py OUT.json DIR1/inputs.json ...
"""
import dataclasses, json, sys
from ev import evaluate, fit
from ev2 import load
from ev_all_novel import verdict
from ikt_ros.belief.plan import with_stop_confidence

OPTIONS = {"temperature_prior": 0.0}
LEVELS = (None, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95)

if __name__ == "__main__":
    doc = {"options": OPTIONS}
    for path in sys.argv[2:]:
        seed, inputs, _ = load(path)
        for m in ("kema:mixed", "gated"):
            bf = fit(inputs[m], **OPTIONS)
            for level in LEVELS:
                plan = bf.plan if level is None else with_stop_confidence(bf.plan, level)
                s = evaluate(dataclasses.replace(bf, plan=plan), inputs[m][1])
                s["points_lost"], s["floor_met"] = verdict(s)
                doc.setdefault(f"seed {seed}", {}).setdefault(m, {})[str(level)] = s
                print(seed, m, level, "stop", s["stop"], "trials", s["trials"], "lost",
                      s["points_lost"], flush=True)
    json.dump(doc, open(sys.argv[1], "w"), indent=1, default=float)
