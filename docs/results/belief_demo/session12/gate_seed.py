"""Session 12: what the demo's gate decided, per context, on one dumped design seed
(prep.py's bags in DIR are reused; trains the KEMA + gated unit only, about a minute).

Usage: python gate_seed.py SEED DIR [OUT.json]
"""
import json, sys
from pathlib import Path
from ikt_ros import demo as D
from ikt_ros.dataset import merge

seed, out = int(sys.argv[1]), Path(sys.argv[2])
plan = D.make_plan(False, seed)
sessions = [s for s in D._sessions(plan, seed) if s.name != "ur5_novel"]
ex = {s.name: D._extract_bag(out / s.name, s.robot) for s in sessions}
source = merge(ex[s.name][0] for s in sessions if s.robot == "baxter")
target = ex["ur5_target"][0]
pairs = [(c, c) for c in target.contexts("ur5") if c in set(source.contexts("baxter"))]
ctx = {"plan": plan, "target": target, "source": source, "pairs": pairs,
       "source_objects": source.objects("baxter"), "edn_params": dict(plan.edn_params)}
models = D._train_unit("models", (("kema", "gated"), D.TASKS), ctx)
doc = {}
for task, model in models["gated"].items():
    gates = getattr(model, "gates", None)
    if gates is None:
        found = [v for v in vars(model).values() if hasattr(v, "gates")]
        if not found:
            sys.exit(f"{type(model)}: no gates among {list(vars(model))}")
        gates = found[0].gates
    doc[task] = {}
    for key, dec in sorted(gates.items()):
        d = dec.to_dict()
        doc[task][key] = d
        ev = d.get("evidence", {})
        print(task, key, d.get("method"), {k: round(v, 2) for k, v in d.get("weights", {}).items()},
              "|", d.get("why", "")[:160], flush=True)
if len(sys.argv) > 3:
    Path(sys.argv[3]).write_text(json.dumps(doc, indent=1, default=float))
