"""Session 13: how few trials *any* stopping rule could use on the demo's novel objects.

For each method, the belief is fitted as the demo fits it (``DEMO_BELIEF``) and every novel
object is walked along the bundle's own plan with stopping switched off, so that after each
trial k = 1..K we know whether its weight and contents answers are right. A stop rule that
knew the labels (hindsight) picks one k per object, minimising the mean trials used, subject
to the demo's floor: on each property at most 2 points (of the novel objects) fewer right
than with every recorded trial fused. That minimum is a lower bound for every real stop rule
along that order: no threshold, calibration or gain rule can do better without seeing the
labels. If it is at or above 7 trials (half of 14), the early-stop floor cannot be met with
that plan's order, whatever the stop rule.

The bound is exact: a dynamic programme over objects whose state is each property's running
surplus (right at the stop minus right with everything fused), the surplus clipped at
``CLIP`` above (enough for 85 objects, see ``solve``).

Usage (from the repository root): PYTHONPATH=.:docs/results/belief_demo:docs/results/belief_demo/session12:docs/results/belief_demo/session13 python docs/results/belief_demo/session13/hindsight_stop.py OUT.json DIR0/inputs.json ...
"""
import dataclasses, json, math, sys
import numpy as np
from ikt_ros.belief import ObjectBelief
from ikt_ros.catalogue import task_label
from ikt_ros.demo import DEMO_BELIEF
from ikt_ros.demo_objects import follow_plan
from ev import TASKS, evaluate, fit
from ev2 import load

METHODS = ("baseline", "kema:mixed", "gated", "edn")
CLIP = 30


def walk_rights(per, fusion, plan, obj):
    """(K, 2) bool: after trial k (row k-1), weight and contents right, along ``plan`` with
    stopping off; (2,) bool: right with every recorded trial fused; (K, 2) float: the
    posterior maxima after each trial."""
    never = dataclasses.replace(plan, threshold=1.0, thresholds={}, thresholds_by_k={},
                                min_gain_per_s=0.0)
    left = {b: list(v) for b, v in per.items()}
    belief = ObjectBelief(obj, fusion)
    rows, probs = [], []
    while True:
        step = never.next_step(belief)
        if step.behavior is None or not left.get(step.behavior):
            break
        belief.update(left[step.behavior].pop(0))
        rows.append([belief.posterior(t).label == task_label(obj, t) for t in TASKS])
        probs.append([belief.posterior(t).probability for t in TASKS])
    every = ObjectBelief(obj, fusion)
    for rec in per.values():
        for e in rec:
            every.update(e)
    return np.asarray(rows, bool), np.asarray([every.posterior(t).label == task_label(obj, t)
                                               for t in TASKS]), np.asarray(probs)


def solve(walks, allowed):
    """Least total trials over per-object stops with each property's surplus >= -allowed.
    ``walks``: list of (rights (K, 2), all_right (2,)). Returns (total trials, stops)."""
    lo = -allowed
    size = CLIP - lo + 1
    INF = math.inf
    best = np.full((size, size), INF)
    best[-lo, -lo] = 0.0
    choice = []
    for rights, final, *_ in walks:
        new = np.full((size, size), INF)
        arg = np.zeros((size, size, 3), int)  # k, previous state
        for k in range(1, len(rights) + 1):
            dw, dc = (rights[k - 1].astype(int) - final.astype(int))
            for i, j in zip(*np.nonzero(np.isfinite(best))):
                ni = min(i + dw, size - 1)
                nj = min(j + dc, size - 1)
                if ni < 0 or nj < 0:
                    continue
                cost = best[i, j] + k
                if cost < new[ni, nj]:
                    new[ni, nj] = cost
                    arg[ni, nj] = (k, i, j)
        choice.append(arg)
        best = new
    i, j = np.unravel_index(np.argmin(best), best.shape)
    total = best[i, j]
    stops = []
    for arg in reversed(choice):
        k, i, j = arg[i, j]
        stops.append(int(k))
    return float(total), stops[::-1]


LEVELS = tuple(round(x, 2) for x in np.arange(0.20, 1.0001, 0.02))


def stops_at(walks, tw, tc):
    """Per object, the trial at which weight's posterior maximum is >= tw and contents' >= tc
    (else the walk's end) ``(n,)``, and whether each property is right there ``(n, 2)``."""
    ks, right = [], []
    for rights, _, probs in walks:
        hit = np.nonzero((probs[:, 0] >= tw) & (probs[:, 1] >= tc))[0]
        k = int(hit[0]) + 1 if len(hit) else len(rights)
        ks.append(k)
        right.append(rights[k - 1])
    return np.asarray(ks), np.asarray(right, bool)


def best_thresholds(walks, allowed):
    """The posterior-threshold stop (stop once weight's maximum >= tw and contents' >= tc,
    else at the walk's end) with the fewest mean trials among those within the floor, the pair
    (tw, tc) chosen on the novel objects themselves: a rule that sees only the belief, tuned in
    hindsight. Returns (mean trials, (tw, tc), accuracy per task) or None if none is within."""
    final = np.asarray([w[1] for w in walks], int)
    found = None
    for tw in LEVELS:
        for tc in LEVELS:
            ks, right = stops_at(walks, tw, tc)
            right = right.astype(int)
            if np.all(right.sum(axis=0) - final.sum(axis=0) >= -allowed):
                mean = float(np.mean(ks))
                if found is None or mean < found[0]:
                    found = (mean, (tw, tc), {t: round(100 * float(right[:, i].mean()), 1)
                                              for i, t in enumerate(TASKS)})
    return found


if __name__ == "__main__":
    doc = {"options": DEMO_BELIEF, "clip": CLIP}
    for path in sys.argv[2:]:
        seed, inputs, _ = load(path)
        for m in METHODS:
            if m not in inputs:
                continue
            bf = fit(inputs[m], **DEMO_BELIEF)
            ev = inputs[m][1]
            walks = [walk_rights(per, bf.fusion, bf.plan, obj) for obj, per in sorted(ev.items())]
            n = len(walks)
            allowed = int(math.floor(0.02 * n + 1e-9))
            total, stops = solve(walks, allowed)
            zero, _ = solve(walks, 0)
            rights = np.asarray([w[0][s - 1] for w, s in zip(walks, stops)])
            shipped = evaluate(bf, ev)
            tuned = best_thresholds(walks, allowed)
            entry = {
                "objects": n, "points_allowed": 2.0, "objects_allowed": allowed,
                "plan_policy": bf.plan.policy, "plan_order": list(bf.plan.order),
                "walk_length": float(np.mean([len(w[0]) for w in walks])),
                "all_fused": {t: round(100 * float(np.mean([w[1][i] for w in walks])), 1)
                              for i, t in enumerate(TASKS)},
                "hindsight_stop": {"mean_trials": round(total / n, 2),
                                   "accuracy": {t: round(100 * float(rights[:, i].mean()), 1)
                                                for i, t in enumerate(TASKS)}},
                "hindsight_stop_no_loss": {"mean_trials": round(zero / n, 2)},
                "accuracy_by_k": {t: [round(100 * float(np.mean(
                    [w[0][min(k, len(w[0])) - 1, i] for w in walks])), 1)
                    for k in range(1, 15)] for i, t in enumerate(TASKS)},
                "threshold_stop_tuned_on_test": None if tuned is None else {
                    "mean_trials": round(tuned[0], 2), "thresholds": list(tuned[1]),
                    "accuracy": tuned[2]},
                "shipped_stop": {"mean_trials": shipped["trials"], "accuracy": shipped["stop"]},
            }
            doc.setdefault(f"seed {seed}", {})[m] = entry
            print(seed, m, "walk", entry["walk_length"], "all", entry["all_fused"],
                  "hindsight", entry["hindsight_stop"], "tuned",
                  entry["threshold_stop_tuned_on_test"], "shipped", entry["shipped_stop"], flush=True)
        json.dump(doc, open(sys.argv[1], "w"), indent=1)
