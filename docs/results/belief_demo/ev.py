"""Issue 11 design harness, part 2: fit beliefs on a dumped seed (prep.py) and score them on its novel objects.

Usage: python ev.py INPUTS.json  (or import: design(OUT.json, {"name": INPUTS.json, ...})).
"""
import json, sys
import numpy as np
from ikt_ros.belief import ObjectBelief, TrialEvidence
from ikt_ros.belief.learn import fit_belief
from ikt_ros.belief.order import prefix_posteriors
from ikt_ros.belief.tables import table_from_rows
from ikt_ros.belief.durations import behavior_durations
from ikt_ros.catalogue import task_label
from ikt_ros.demo_objects import follow_plan
from ikt_ros.evaluation.anytime import expected_calibration_error as ece
from ikt_ros.records import BEHAVIORS

TASKS = ("weight", "content")

def load(path):
    doc = json.load(open(path))
    out = {}
    for m, d in doc["methods"].items():
        tabs = {}
        for t, tb in d["tables"].items():
            if tb is None:
                tabs[t] = None; continue
            tabs[t] = table_from_rows(tb["classes"], [tb["classes"][i] if i >= 0 else "?" for i in tb["y"]],
                                      tb["objects"], tb["trials"], {k: np.asarray(v) for k, v in tb["p"].items()})
        ev = {o: {b: [TrialEvidence(b, e["trial"], {t: {k: np.asarray(v) for k, v in pc.items()} for t, pc in e["p"].items()}, e["trial"]) for e in trs]
                  for b, trs in per.items()} for o, per in d["evidence"].items()}
        out[m] = (tabs, ev, d["classes"], d["fallback"])
    return out

def fit(inp, **kw):
    tabs, ev, classes, fb = inp
    return fit_belief(tabs, classes, durations_s=behavior_durations(), durations_from="sim",
                      fallback_weights=fb, behaviors=BEHAVIORS, **kw)

def walk_posteriors(obj, per, fusion, plan):
    """Walk the plan's whole order without stopping (each behavior's next recorded trial):
    (task, top probability, right) after every trial, tasks in TASKS order, for ECE."""
    left = {k: list(v) for k, v in per.items()}
    walk = ObjectBelief(obj, fusion)
    for beh in plan.order:
        if left.get(beh):
            walk.update(left[beh].pop(0))
            for t in TASKS:
                p = walk.posterior(t)
                yield t, p.probability, p.label == task_label(obj, t)

def evaluate(bf, ev):
    fusion, plan = bf.fusion, bf.plan
    res = {"all": {}, "once": {}, "stop": {}}
    confs, rights = [], []
    used = []
    r_all = {t: [] for t in TASKS}; r_once = {t: [] for t in TASKS}; r_stop = {t: [] for t in TASKS}
    for obj, per in sorted(ev.items()):
        b = follow_plan(per, fusion, plan, obj, obj)
        used.append(len(b.behaviors))
        every = ObjectBelief(obj, fusion); once = ObjectBelief(obj, fusion)
        for rec in per.values():
            once.update(rec[0])
            for e in rec: every.update(e)
        for _, prob, right in walk_posteriors(obj, per, fusion, plan):
            confs.append(prob); rights.append(right)
        for t in TASKS:
            truth = task_label(obj, t)
            r_all[t].append(every.posterior(t).label == truth)
            r_once[t].append(once.posterior(t).label == truth)
            r_stop[t].append(b.posterior(t).label == truth)
    e_walk = {}
    c, r = np.asarray(confs), np.asarray(rights, float)
    for i, t in enumerate(TASKS):
        e_walk[t] = (round(ece(c[i::2], r[i::2])[0], 3), round(float(c[i::2].mean() - r[i::2].mean()), 3))
    f = lambda d: {t: round(100 * np.mean(v), 1) for t, v in d.items()}
    return {"all": f(r_all), "once": f(r_once), "stop": f(r_stop), "trials": round(float(np.mean(used)), 2),
            "ece_walk": e_walk}

def oof_ece(bf, tabs):
    out = {}
    for t, tab in tabs.items():
        if tab is None: continue
        v = tab.y >= 0
        post = prefix_posteriors(tab.subset(v), bf.fusion.tasks[t], bf.plan.order)
        conf = post.max(axis=2).ravel(); right = (post.argmax(axis=2) == tab.y[v][None]).ravel().astype(float)
        out[t] = round(ece(conf, right)[0], 3)
    return out

if __name__ == "__main__":
    inputs = load(sys.argv[1])
    for m, inp in inputs.items():
        bf = fit(inp)
        r = evaluate(bf, inp[1])
        print(m, r, "oof_ece", oof_ece(bf, inp[0]), "order", bf.plan.order[:6], "T", {t: f.temperatures[:3] for t, f in bf.fusion.tasks.items()},
              "thr", {t: v[:4] for t, v in bf.plan.thresholds_by_k.items()})

def variants(path):
    import ikt_ros.belief.learn as L
    ORIG = L.settled_floor
    inputs = load(path)
    for rel in (False, True):
        L.settled_floor = ORIG if rel else (lambda a: 0.8)
        for m, inp in inputs.items():
            bf = fit(inp)
            r = evaluate(bf, inp[1])
            print("rel" if rel else "abs", m, r, "thr", {t: v[:5] for t, v in bf.plan.thresholds_by_k.items()})

def old(path):
    inputs = load(path)
    tabs, ev_, classes, fb = inputs["gated"]
    bf = fit(({t: None for t in tabs}, ev_, classes, fb))
    print("old gated", evaluate(bf, ev_))

def design(out_path, runs):
    """Every variant on every design run, as JSON: old (no fitted belief: the gated bundle
    before), floor 0.8 and the relative floor, per method."""
    import ikt_ros.belief.learn as L
    orig = L.settled_floor
    doc = {}
    for name, path in runs.items():
        inputs = load(path)
        entry = {}
        tabs, ev_, classes, fb = inputs["gated"]
        entry["gated, no fitted belief (before)"] = evaluate(fit(({t: None for t in tabs}, ev_, classes, fb)), ev_)
        for rel in (False, True):
            L.settled_floor = orig if rel else (lambda a: 0.8)
            for m, inp in inputs.items():
                bf = fit(inp)
                r = evaluate(bf, inp[1])
                r["oof_ece"] = oof_ece(bf, inp[0])
                r["thresholds_by_k"] = {t: list(v) for t, v in bf.plan.thresholds_by_k.items()}
                r["order"] = list(bf.plan.order)
                entry[f"{m}, floor {'relative' if rel else '0.8'}"] = r
        L.settled_floor = orig
        doc[name] = entry
    json.dump(doc, open(out_path, "w"), indent=1, default=float)
