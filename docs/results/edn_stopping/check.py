"""Issue 16: train the demo's EDN bundle (weight+content) on a demo folder's datasets with given
edn_params, replay the novel bag, print per-trial and object-level accuracy and timings.

Usage: python docs/results/edn_stopping/check.py DEMO_FOLDER EDN_PARAMS_JSON OUT_FOLDER [SEED]
DEMO_FOLDER holds datasets/{baxter_source,ur5_target,ur5_novel} and bags/ur5_novel (a finished
`ikt demo --seed SEED` folder, or one made by extract.py); SEED (default 0) picks the plan
(`make_plan(False, SEED, fast_edn=False)`, the paper-EDN plan of session 7) and the training seed, as `ikt demo --seed SEED` does.
EDN_PARAMS_JSON: e.g. '{"patience": 100}', '{"epochs": 300}', '{"epochs": 300, "lr": 3e-4}'
(docs/results.md, section 3). res.json adds each fit's CPU seconds (time.process_time, one
torch thread) and its final training loss.
"""
import json, sys, time, shutil, statistics
import numpy as np
from pathlib import Path
from ikt_ros.dataset import FeatureDataset
from ikt_ros.demo import make_plan, TASKS
from ikt_ros.transfer import TransferOptions, train_transfer
from ikt_ros.bundle import build_bundle, load_bundle
from ikt_ros.replay import replay
from ikt_ros.demo_objects import object_level
from ikt_ros.projection.edn import EDN

demo = Path(sys.argv[1]); params = json.loads(sys.argv[2]); out = Path(sys.argv[3])
seed = int(sys.argv[4]) if len(sys.argv) > 4 else 0
shutil.rmtree(out, ignore_errors=True); out.mkdir(parents=True)
d = demo / "datasets"
source = FeatureDataset.load(d / "baxter_source"); target = FeatureDataset.load(d / "ur5_target")
novel = FeatureDataset.load(d / "ur5_novel")
plan = make_plan(False, seed, fast_edn=False)  # session 7: the paper-EDN plan; the JSON edn_params override it
assert set(plan.target_objects) == set(target.objects("ur5")), "DEMO_FOLDER is not this seed's"
pairs = [(c, c) for c in target.contexts("ur5") if c in set(source.contexts("baxter"))]
fits = []
fit = EDN.fit

def timed_fit(self, Xs, ys, Xt, yt):  # each fit's CPU time, final loss and paired source rows
    t = time.process_time()
    r = fit(self, Xs, ys, Xt, yt)
    paired = np.isin(np.asarray(ys).astype(str), np.asarray(yt).astype(str))
    fits.append({"cpu_s": round(time.process_time() - t, 2), "final_loss": self.loss_curve_[-1],
                 "rows": int(paired.sum()),
                 "unique_rows": int(len(np.unique(np.asarray(Xs)[paired], axis=0)))})
    return r

EDN.fit = timed_fit
cache = {}; models = {}
t0, c0 = time.perf_counter(), time.process_time()
for task in TASKS:
    opts = TransferOptions(method="edn", task=task, augment=plan.augment, seed=plan.seed,
                           edn_epochs=plan.edn_epochs, edn_params=params, torch_threads=1)
    models[task] = train_transfer(opts, target, "ur5", list(plan.target_objects), pairs, source=source,
                   source_robot="baxter", source_objects=source.objects("baxter"), projection_cache=cache)
    print(task, "trained", round(time.perf_counter() - t0, 1), flush=True)
train_s, train_cpu = time.perf_counter() - t0, time.process_time() - c0
gens = models["weight"].generators
epochs = {k: g.epochs_trained_ for k, g in gens.items()}
final_loss = {k: round(g.loss_curve_[-1], 5) for k, g in gens.items()}
print("epochs", epochs, flush=True)
bundle = build_bundle(models, target_robot="ur5", target_config=target.feature_config("ur5"),
                      source_robot="baxter", source_config=source.feature_config("baxter"),
                      target_objects=plan.target_objects)
path = bundle.save(out / "bundle")
r = replay(demo / "bags" / "ur5_novel", path, "ur5", out=out / "pred.jsonl", beliefs=out / "beliefs.jsonl")
level = object_level("edn", r.beliefs, load_bundle(path), novel, "ur5", TASKS)
fit_cpu = [f["cpu_s"] for f in fits]
res = {"seed": seed, "params": params, "train_s": round(train_s, 1), "train_cpu_s": round(train_cpu, 1),
       "fits": len(fits), "fit_cpu_s_median": statistics.median(fit_cpu), "fit_cpu_s_sum": round(sum(fit_cpu), 1),
       "source_rows_per_fit": sorted({f["rows"] for f in fits}),
       "unique_source_rows_per_fit": sorted({f["unique_rows"] for f in fits}),
       "per_trial": r.accuracy, "all_fused": level.all_fused, "once": level.once, "epochs": epochs,
       "final_loss": final_loss, "fit_cpu_s": fit_cpu}
print(json.dumps({k: v for k, v in res.items() if k not in ("epochs", "final_loss", "fit_cpu_s")}), flush=True)
(out / "res.json").write_text(json.dumps(res, indent=1))
