"""Issue 11 design harness, part 1: simulate, extract and train one `ikt demo` seed (no EDN unless asked) and dump
what the belief is fitted on (the bundles' out-of-fold episode tables) and the novel objects' per-context evidence.

Usage: python prep.py SEED OUT_FOLDER baseline,kema,gated [all]  (bags in OUT_FOLDER are reused;
``all``: the novel objects are every object the target did not explore, session 12).
"""
import dataclasses, json, sys, time
from pathlib import Path
import numpy as np
from ikt_ros import demo as D
from ikt_ros.dataset import merge
from ikt_ros.bundle import build_bundle
from ikt_ros.belief.tables import table_from_oof
from ikt_ros.demo_objects import trial_evidence
from ikt_ros.gating.model import held_out_view

seed = int(sys.argv[1]); out = Path(sys.argv[2]); methods = sys.argv[3].split(",")
out.mkdir(parents=True, exist_ok=True)
plan = D.make_plan(False, seed, fast_edn=False)  # the plan of sessions 6-7 (EDN only if asked)
if len(sys.argv) > 4 and sys.argv[4] == "all":  # the demo's plan today (its EDN epochs too)
    plan = dataclasses.replace(D.make_plan(False, seed), novel_objects=tuple(
        n for n in plan.source_objects if n not in set(plan.target_objects)))
t0 = time.time()
sessions = D._sessions(plan, seed)
for s in sessions:
    if not (out / s.name).exists():
        D._simulate_bag(s, plan.behaviors, out / s.name)
    print("sim", s.name, time.time() - t0, flush=True)
ex = {s.name: D._extract_bag(out / s.name, s.robot) for s in sessions}
print("extract", time.time() - t0, flush=True)
source = merge(ex[s.name][0] for s in sessions if s.robot == "baxter")
target, novel = ex["ur5_target"][0], ex["ur5_novel"][0]
pairs = [(c, c) for c in target.contexts("ur5") if c in set(source.contexts("baxter"))]
ctx = {"plan": plan, "target": target, "source": source, "pairs": pairs,
       "source_objects": source.objects("baxter"), "edn_params": dict(plan.edn_params)}
models = {}
if "gated" in methods or "kema" in methods:
    models.update(D._train_unit("models", (("kema", "gated"), D.TASKS), ctx))
if "baseline" in methods:
    models.update(D._train_unit("models", (("baseline",), D.TASKS), ctx))
if "edn" in methods:
    models.update(D._train_unit("models", (("edn",), D.TASKS), ctx))
print("train", time.time() - t0, flush=True)
doc = {"seed": seed, "target_objects": list(plan.target_objects), "methods": {}}
for m in methods:
    bundle = build_bundle(models[m], target_robot="ur5", target_config=target.feature_config("ur5"),
                          source_robot="baxter", source_config=source.feature_config("baxter"),
                          target_objects=plan.target_objects, belief={})
    def dump(t):
        return None if t is None else {
            "classes": list(t.classes), "y": t.y.tolist(), "objects": t.objects.tolist(),
            "trials": t.trials.tolist(),
            "p": {k: (np.exp(v) - 0.01).clip(0).tolist() for k, v in t.log_p.items()}}
    tabs, views, replaced = {}, {}, {}
    for task, model in models[m].items():
        tabs[task] = dump(table_from_oof(model.recognizer))
        if m == "kema" and "gated" in models:
            # direction 1: the KEMA bundle's belief fitted on the gated unit's held-out view
            oof, keys = held_out_view(model.recognizer, models["gated"][task])
            replaced[task] = keys
            rec = dataclasses.replace(model.recognizer, oof_=oof)
            views.setdefault("mixed", {})[task] = dump(table_from_oof(rec))
            only = dataclasses.replace(model.recognizer, oof_={k: oof[k] for k in keys})
            views.setdefault("held_out_only", {})[task] = dump(table_from_oof(only))
    ev = trial_evidence(bundle, novel, "ur5")
    evd = {o: {b: [{"trial": e.trial, "p": {t: {k: np.asarray(v).tolist() for k, v in pc.items()}
                                            for t, pc in e.probabilities.items()}} for e in trs]
               for b, trs in per.items()} for o, per in ev.items()}
    classes = {t: list(model.classes) for t, model in models[m].items()}
    fb = {t: dict(model.recognizer.weights_) for t, model in models[m].items()}
    doc["methods"][m] = {"tables": tabs, "evidence": evd, "classes": classes, "fallback": fb,
                         "views": views, "held_out_contexts": replaced}
(out / "inputs.json").write_text(json.dumps(doc))
print("done", time.time() - t0, flush=True)
