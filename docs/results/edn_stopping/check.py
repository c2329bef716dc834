"""Issue 16: train the demo's EDN bundle (weight+content) on a finished demo folder's datasets with given
edn_params, replay the novel bag, print per-trial and object-level accuracy and timings.

Usage: python docs/results/edn_stopping/check.py DEMO_FOLDER EDN_PARAMS_JSON OUT_FOLDER
(e.g. '{"patience": 100}' or '{"epochs": 300}'; docs/results.md, section 3).
"""
import json, sys, time, shutil
from pathlib import Path
from ikt_ros.dataset import FeatureDataset
from ikt_ros.demo import make_plan, TASKS
from ikt_ros.transfer import TransferOptions, train_transfer
from ikt_ros.bundle import build_bundle, load_bundle
from ikt_ros.replay import replay
from ikt_ros.demo_objects import object_level
demo = Path(sys.argv[1]); params = json.loads(sys.argv[2]); out = Path(sys.argv[3])
shutil.rmtree(out, ignore_errors=True); out.mkdir(parents=True)
d = demo / "datasets"
source = FeatureDataset.load(d / "baxter_source"); target = FeatureDataset.load(d / "ur5_target")
novel = FeatureDataset.load(d / "ur5_novel")
plan = make_plan(False, 0)
pairs = [(c, c) for c in target.contexts("ur5") if c in set(source.contexts("baxter"))]
cache = {}; models = {}
t0 = time.perf_counter()
for task in TASKS:
    opts = TransferOptions(method="edn", task=task, augment=plan.augment, seed=0,
                           edn_epochs=plan.edn_epochs, edn_params=params, torch_threads=1)
    models[task] = train_transfer(opts, target, "ur5", list(plan.target_objects), pairs, source=source,
                   source_robot="baxter", source_objects=source.objects("baxter"), projection_cache=cache)
    print(task, "trained", round(time.perf_counter() - t0, 1), flush=True)
train_s = time.perf_counter() - t0
epochs = {k: g.epochs_trained_ for k, g in models["weight"].generators.items()}
print("epochs", epochs, flush=True)
bundle = build_bundle(models, target_robot="ur5", target_config=target.feature_config("ur5"),
                      source_robot="baxter", source_config=source.feature_config("baxter"),
                      target_objects=plan.target_objects)
path = bundle.save(out / "bundle")
r = replay(demo / "bags" / "ur5_novel", path, "ur5", out=out / "pred.jsonl", beliefs=out / "beliefs.jsonl")
level = object_level("edn", r.beliefs, load_bundle(path), novel, "ur5", TASKS)
res = {"params": params, "train_s": round(train_s, 1), "per_trial": r.accuracy,
       "all_fused": level.all_fused, "once": level.once, "epochs": epochs}
print(json.dumps(res), flush=True)
(out / "res.json").write_text(json.dumps(res, indent=1))
