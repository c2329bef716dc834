"""Issue 11 design harness, part 3 (session 6): the variants of the KEMA view, temperature prior,
stop margin and fusion weights, refitted on dumped design seeds (prep.py) and scored on their
novel objects. Never run on seed 0 (the demo's own novel objects).

Usage: python ev2.py OUT.json /tmp/seed1/inputs.json /tmp/seed2/inputs.json ...
"""
import contextlib, json, sys
import numpy as np
import ikt_ros.belief.learn as L
from ikt_ros.belief import ObjectBelief
from ikt_ros.catalogue import task_label
from ikt_ros.demo_objects import follow_plan
from ev import TASKS, fit, load as load1, ece, walk_posteriors
from ikt_ros.belief.tables import table_from_rows


def load(path):
    doc = json.load(open(path))
    out = load1(path)
    k = doc["methods"].get("kema", {})
    for view, tabs in k.get("views", {}).items():
        t2 = {}
        for t, tb in tabs.items():
            t2[t] = None if tb is None else table_from_rows(
                tb["classes"], [tb["classes"][i] if i >= 0 else "?" for i in tb["y"]],
                tb["objects"], tb["trials"], {c: np.asarray(v) for c, v in tb["p"].items()})
        out[f"kema:{view}"] = (t2, *out["kema"][1:])
    return doc["seed"], out, k.get("held_out_contexts", {})


def each_seed(argv):
    """For ``OUT.json OPTIONS_JSON INPUTS.json...`` (argv[1:]): the options, then per inputs
    file ``(doc, entry, seed, inputs)``, ``doc["seed S"] = entry`` (what ev4.py / ev5.py fill)."""
    kw = json.loads(argv[2])
    doc = {"options": kw}
    for path in argv[3:]:
        seed, inputs, _ = load(path)
        yield kw, doc, doc.setdefault(f"seed {seed}", {}), seed, inputs


@contextlib.contextmanager
def knobs(l1=None, settled_min=None):
    orig_fw, orig_min = L.fit_weights, L.SETTLED_MIN
    if l1 is not None:
        L.fit_weights = lambda *a, **kw: orig_fw(*a, **{**kw, "l1": l1})
    if settled_min is not None:
        L.SETTLED_MIN = settled_min
    try:
        yield
    finally:
        L.fit_weights, L.SETTLED_MIN = orig_fw, orig_min


def fallback_all(inp):
    """All trials fused with the recognisers' own weights (T = 1): percent right per task."""
    from ikt_ros.belief.fusion import FusionModel, TaskFusion
    tabs, ev, classes, fb = inp
    fusion = FusionModel(tasks={t: TaskFusion(classes=tuple(classes[t]), context_weights=fb[t])
                                for t in TASKS})
    right = {t: [] for t in TASKS}
    for obj, per in sorted(ev.items()):
        b = ObjectBelief(obj, fusion)
        for rec in per.values():
            for e in rec:
                b.update(e)
        for t in TASKS:
            right[t].append(b.posterior(t).label == task_label(obj, t))
    return {t: round(100 * float(np.mean(v)), 1) for t, v in right.items()}


def score(bf, ev):
    fusion, plan = bf.fusion, bf.plan
    r = {k: {t: [] for t in TASKS} for k in ("all", "stop")}
    used, distinct, confs = [], [], {t: ([], []) for t in TASKS}
    for obj, per in sorted(ev.items()):
        b = follow_plan(per, fusion, plan, obj, obj)
        used.append(len(b.behaviors)); distinct.append(len(set(b.behaviors)))
        every = ObjectBelief(obj, fusion)
        for rec in per.values():
            for e in rec:
                every.update(e)
        for t, prob, right in walk_posteriors(obj, per, fusion, plan):
            confs[t][0].append(prob); confs[t][1].append(right)
        for t in TASKS:
            truth = task_label(obj, t)
            r["all"][t].append(every.posterior(t).label == truth)
            r["stop"][t].append(b.posterior(t).label == truth)
    out = {k: {t: round(100 * float(np.mean(v)), 1) for t, v in d.items()} for k, d in r.items()}
    out["lost"] = {t: round(out["all"][t] - out["stop"][t], 1) for t in TASKS}
    out["trials"] = round(float(np.mean(used)), 2)
    out["distinct"] = round(float(np.mean(distinct)), 2)
    out["ece"] = {t: [round(ece(np.asarray(c), np.asarray(h, float))[0], 3),
                      round(float(np.mean(c) - np.mean(h)), 3)] for t, (c, h) in confs.items()}
    out["thr"] = {t: [round(v, 2) for v in ts] for t, ts in plan.thresholds_by_k.items()}
    out["T"] = {t: [round(v, 2) for v in f.temperatures] for t, f in fusion.tasks.items()}
    return out


if __name__ == "__main__":
    VARIANTS = {"now": {}, "joint": {"stop": "joint"},
                "joint margin 1": {"stop": "joint", "margin": 1.0},
                "joint margin 2": {"stop": "joint", "margin": 2.0},
                "margin 1": {"margin": 1.0}, "margin 2": {"margin": 2.0},
                "prior 0": {"temperature_prior": 0.0}, "prior 50": {"temperature_prior": 50.0},
                "l1 0.0005": {"l1": 0.0005}, "l1 0.005": {"l1": 0.005},
                "min 0.7": {"settled_min": 0.7},
                "joint min 0.7": {"stop": "joint", "settled_min": 0.7}}
    if len(sys.argv) > 2 and sys.argv[1] == "--only":
        VARIANTS = {k: VARIANTS[k] for k in sys.argv[2].split(",")}
        del sys.argv[1:3]
    doc = {}
    for path in sys.argv[2:]:
        seed, inputs, held = load(path)
        doc[f"seed {seed}"] = {"held_out_contexts": {t: len(v) for t, v in held.items()}}
        print(seed, "held-out contexts", doc[f"seed {seed}"]["held_out_contexts"], flush=True)
        for vname, kw in VARIANTS.items():
            for m, inp in inputs.items():
                if vname != "now" and m in ("baseline", "kema"):
                    continue  # the variants are for the candidates of the best method
                if m == "kema:held_out_only" and all(
                        len(v) == len(inputs["kema:mixed"][0][t].log_p) for t, v in held.items()
                        if inputs["kema:mixed"][0][t]):
                    continue  # every context was held out: the same as kema:mixed
                fkw = {k: v for k, v in kw.items() if k not in ("l1", "settled_min")}
                with knobs(l1=kw.get("l1"), settled_min=kw.get("settled_min")):
                    s = score(fit(inp, **fkw), inp[1])
                s["all_recogniser_weights"] = fallback_all(inp)
                doc[f"seed {seed}"][f"{m} | {vname}"] = s
                print(seed, f"{m:22s} {vname:10s} all {s['all']} stop {s['stop']} trials {s['trials']}"
                      f" ({s['distinct']}) ece {s['ece']} recw {s['all_recogniser_weights']}",
                      flush=True)
                json.dump(doc, open(sys.argv[1], "w"), indent=1)
    json.dump(doc, open(sys.argv[1], "w"), indent=1)
