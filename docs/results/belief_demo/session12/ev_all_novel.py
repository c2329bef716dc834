"""Session 12: the demo's belief options scored on design seeds whose novel objects are every
object the target did not explore (prep.py S DIR baseline,kema,gated,edn all), and on the
19-object draw the demo used before (one per content-weight pair). Never run on seed 0 for a choice.

Usage: PYTHONPATH=.:docs/results/belief_demo python ev_all_novel.py OUT.json '{"temperature_prior": 0.0}' DIR1/inputs.json ...
Per seed and method: all fused / at the stop (percent), trials at the stop (of 14), points lost,
and the demo floor (< 7 trials, <= 2 points lost on each property) for every method and the
best one (highest mean all-fused accuracy), as ikt_ros.demo.DemoResult.floors does.
"""
import json, sys
from ikt_ros import demo as D
from ev import evaluate, fit
from ev2 import load

METHODS = ("baseline", "kema:mixed", "gated", "edn")


def verdict(score):
    lost = {t: round(score["all"][t] - score["stop"][t], 1) for t in score["all"]}
    return lost, bool(score["trials"] < 7 and max(lost.values()) <= 2.0)


if __name__ == "__main__":
    kw = json.loads(sys.argv[2])
    doc = {"options": kw}
    for path in sys.argv[3:]:
        seed, inputs, _ = load(path)
        pairs = set(D.make_plan(False, seed).pair_objects)  # the 19-object draw
        entry = doc.setdefault(f"seed {seed}", {})
        for m in METHODS:
            if m not in inputs:
                continue
            belief = fit(inputs[m], **kw)
            tabs, ev, classes, fb = inputs[m]
            for name, subset in (("all novel", ev), ("one per pair",
                                                     {o: v for o, v in ev.items() if o in pairs})):
                s = evaluate(belief, subset)
                s["objects"] = len(subset)
                s["points_lost"], s["floor_met"] = verdict(s)
                entry.setdefault(name, {})[m] = s
                print(seed, name, len(subset), m, "all", s["all"], "stop", s["stop"], "trials",
                      s["trials"], "lost", s["points_lost"], "floor", s["floor_met"], flush=True)
        for name, per in entry.items():
            best = max(per, key=lambda m: sum(per[m]["all"].values()))
            per["best"] = {"method": best, "floor_met": per[best]["floor_met"]}
            print(seed, name, "best", best, per[best]["floor_met"], flush=True)
        json.dump(doc, open(sys.argv[1], "w"), indent=1)
