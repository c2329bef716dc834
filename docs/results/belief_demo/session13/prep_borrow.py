"""Session 13, third rule (PREREGISTERED.md): the source's context statistics for the demo's
beliefs, as ``ikt train --belief-statistics auto`` borrows them for a target with fewer than
20 objects (``ikt_ros.belief.source.source_tables``: the source's own out-of-fold episodes, its
contexts renamed to the paired target contexts).

Usage: python prep_borrow.py SEED DIR   (DIR: a prep.py folder of that seed, its bags reused;
writes DIR/source_tables.json in prep.py's table format)
"""
import json, sys, time
from pathlib import Path
import numpy as np
from ikt_ros import demo as D
from ikt_ros.belief.source import source_tables
from ikt_ros.dataset import merge

seed = int(sys.argv[1]); out = Path(sys.argv[2])
plan = D.make_plan(False, seed)
t0 = time.time()
sessions = [s for s in D._sessions(plan, seed) if s.robot == "baxter" or s.name == "ur5_target"]
ex = {s.name: D._extract_bag(out / s.name, s.robot) for s in sessions}
print("extract", time.time() - t0, flush=True)
source = merge(ex[s.name][0] for s in sessions if s.robot == "baxter")
target = ex["ur5_target"][0]
pairs = [(c, c) for c in target.contexts("ur5") if c in set(source.contexts("baxter"))]
tables = source_tables(source, "baxter", pairs, source.objects("baxter"), D.TASKS, seed=plan.seed)
print("source tables", time.time() - t0, {t: len(v) for t, v in tables.items()}, flush=True)


def dump(t):
    return {"classes": list(t.classes), "y": t.y.tolist(), "objects": t.objects.tolist(),
            "trials": t.trials.tolist(),
            "p": {k: (np.exp(v) - 0.01).clip(0).tolist() for k, v in t.log_p.items()}}


(out / "source_tables.json").write_text(json.dumps({"seed": seed, "augment": plan.augment,
                                                    "tables": {t: dump(v) for t, v in
                                                               tables.items()}}))
print("done", time.time() - t0, flush=True)
