"""Session 12: a grid of the demo's belief options, scored on design seeds whose novel objects
are every object the target did not explore (prep.py S DIR baseline,kema,gated,edn all).
Never run on seed 0. The choice rule is fixed in PREREGISTERED.md before this runs.

Usage: PYTHONPATH=.:docs/results/belief_demo python grid.py OUT.json WORKERS DIR1/inputs.json ...
"""
import itertools, json, sys
from concurrent.futures import ProcessPoolExecutor
from ev import evaluate, fit
from ev2 import load
from ev_all_novel import METHODS, verdict

GRID = [dict(temperature_prior=tp, weight_rule=wr, stop=st, margin=mg)
        for tp, wr, st, mg in itertools.product((0.0, None), ("fitted", "chosen"),
                                                ("separate", "joint"), (0.5, 1.0, 2.0))]


def one(args):
    path, kw = args
    seed, inputs, _ = load(path)
    out = {}
    for m in METHODS:
        s = evaluate(fit(inputs[m], **{k: v for k, v in kw.items() if v is not None}), inputs[m][1])
        s["points_lost"], s["floor_met"] = verdict(s)
        out[m] = s
    best = max(out, key=lambda m: sum(out[m]["all"].values()))
    return seed, kw, out, best


if __name__ == "__main__":
    jobs = [(p, kw) for kw in GRID for p in sys.argv[3:]]
    rows = []
    with ProcessPoolExecutor(int(sys.argv[2])) as pool:
        for seed, kw, out, best in pool.map(one, jobs):
            rows.append({"seed": seed, "options": kw, "methods": out, "best": best})
            print(seed, json.dumps(kw), "best", best, {m: (out[m]["trials"], out[m]["points_lost"],
                                                      out[m]["floor_met"]) for m in out}, flush=True)
            json.dump(rows, open(sys.argv[1], "w"), indent=1, default=float)
