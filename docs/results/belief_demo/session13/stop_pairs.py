"""Session 13, second rule (PREREGISTERED.md): fixed stop thresholds per property for each demo
bundle, chosen on design seeds 1-3, then scored on other seeds.

(from the repository root, PYTHONPATH=.:docs/results/belief_demo:docs/results/belief_demo/session12:docs/results/belief_demo/session13
python docs/results/belief_demo/session13/stop_pairs.py ...)

    choose OUT.json DIR1/inputs.json DIR2/inputs.json DIR3/inputs.json   # the design seeds
    score CHOSEN.json OUT.json DIR/inputs.json ...                        # any seeds

Every novel object is walked once per method along the bundle's own plan with stopping off
(``hindsight_stop.walk_rights``); a pair ``(tw, tc)`` stops an object at the first trial where
weight's posterior maximum is >= tw and contents' >= tc (else at the walk's end), which is what
``ExplorationPlan`` does with ``thresholds = {"weight": tw, "content": tc}`` and no per-k
thresholds (checked in ``score`` against ``follow_plan`` with that plan).
"""
import dataclasses, json, sys
import numpy as np
from ikt_ros.demo import DEMO_BELIEF
from ev import TASKS, evaluate, fit
from ev2 import load
from hindsight_stop import stops_at, walk_rights

METHODS = ("baseline", "kema:mixed", "gated", "edn")
GRID = tuple(round(x, 2) for x in np.arange(0.20, 1.0001, 0.02))


def walks_of(path):
    seed, inputs, _ = load(path)
    out = {}
    for m in METHODS:
        bf = fit(inputs[m], **DEMO_BELIEF)
        ev = inputs[m][1]
        out[m] = (bf, ev, [walk_rights(per, bf.fusion, bf.plan, obj)
                           for obj, per in sorted(ev.items())])
    return seed, out


def score_pair(walks, tw, tc):
    """(mean trials, points lost per task against every recorded trial fused)."""
    ks, right = stops_at(walks, tw, tc)
    right = right.astype(float)
    final = np.asarray([w[1] for w in walks], float)
    lost = 100.0 * (final.mean(axis=0) - right.mean(axis=0))
    return float(np.mean(ks)), {t: round(float(lost[i]), 1) for i, t in enumerate(TASKS)}


def choose(per_seed, max_trials, max_lost):
    best = None
    for tw in GRID:
        for tc in GRID:
            scores = [score_pair(w, tw, tc) for w in per_seed]
            if all(k <= max_trials and max(lost.values()) <= max_lost for k, lost in scores):
                mean = float(np.mean([k for k, _ in scores]))
                key = (mean, -tw, -tc)
                if best is None or key < best[0]:
                    best = (key, (tw, tc), scores)
    return best


if __name__ == "__main__":
    if sys.argv[1] == "choose":
        seeds = [walks_of(p) for p in sys.argv[3:]]
        doc = {"design_seeds": [s for s, _ in seeds], "options": DEMO_BELIEF, "grid": list(GRID)}
        for m in METHODS:
            per_seed = [w[m][2] for _, w in seeds]
            found = choose(per_seed, 6.5, 1.0)
            rule = "margin (<= 6.5 trials, <= 1.0 point)"
            if found is None:
                found = choose(per_seed, 6.999, 2.0)
                rule = "floor (< 7 trials, <= 2 points)"
            if found is None:
                doc[m] = {"pair": None, "rule": "none feasible: learned thresholds kept"}
            else:
                doc[m] = {"pair": list(found[1]), "rule": rule,
                          "design": [{"seed": s, "trials": round(k, 2), "lost": lost}
                                     for (s, _), (k, lost) in zip(seeds, found[2])]}
            print(m, doc[m], flush=True)
        json.dump(doc, open(sys.argv[2], "w"), indent=1)
    else:
        chosen = json.load(open(sys.argv[2]))
        doc = {"chosen": chosen}
        for path in sys.argv[4:]:
            seed, w = walks_of(path)
            for m in METHODS:
                bf, ev, walks = w[m]
                shipped = evaluate(bf, ev)
                lost_shipped = {t: round(shipped["all"][t] - shipped["stop"][t], 1) for t in TASKS}
                entry = {"all_fused": shipped["all"],
                         "shipped": {"trials": shipped["trials"], "lost": lost_shipped}}
                pair = chosen[m]["pair"]
                if pair is not None:
                    k, lost = score_pair(walks, *pair)
                    plan = dataclasses.replace(bf.plan, thresholds=dict(zip(TASKS, pair)),
                                               thresholds_by_k={})
                    check = evaluate(dataclasses.replace(bf, plan=plan), ev)
                    assert abs(check["trials"] - k) < 0.006, (check["trials"], k)
                    entry["pair"] = {"thresholds": pair, "trials": round(k, 2), "lost": lost,
                                     "stop": check["stop"],
                                     "floor_met": bool(k < 7 and max(lost.values()) <= 2.0)}
                entry["shipped"]["floor_met"] = bool(shipped["trials"] < 7 and
                                                     max(lost_shipped.values()) <= 2.0)
                doc.setdefault(f"seed {seed}", {})[m] = entry
                print(seed, m, entry, flush=True)
        json.dump(doc, open(sys.argv[3], "w"), indent=1, default=float)
