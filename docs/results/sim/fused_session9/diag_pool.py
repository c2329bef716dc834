"""Session 9: sim Baxter -> UR5, gated, count N: every behavior fused once by the belief as
deployed (chosen weights), a log pool and a linear pool with the recognisers' weights, and
the combined recogniser, per fold. Usage: diag_pool.py UR5_DS BAXTER_DS TASK SEED COUNT"""
import json, sys
import numpy as np
from ikt_ros.belief.durations import behavior_durations
from ikt_ros.belief.learn import fit_belief
from ikt_ros.belief.fusion import EPS, TaskFusion, FusionModel
from ikt_ros.belief.tables import table_from_oof
from ikt_ros.dataset import FeatureDataset
from ikt_ros.evaluation import anytime as A
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.setup import EvalSetup
from ikt_ros.sources import resolve_sources
from ikt_ros.transfer import train_transfer

target = FeatureDataset.load(sys.argv[1]); task = sys.argv[3]; seed = int(sys.argv[4]); count = int(sys.argv[5])
method = sys.argv[6] if len(sys.argv) > 6 else "gated"
srcs = resolve_sources(target, "ur5", [sys.argv[2]], None, None, None)
setup = EvalSetup(target=target, target_robot="ur5", task=task, pairs=tuple(srcs.pairs),
                  augment=5, seed=seed, source=srcs.dataset, source_robot=srcs.robot)
rows = []
for i, fold in enumerate(make_folds(target.objects("ur5"), task, n_folds=5, seed=seed)):
    model = train_transfer(A._options(setup, method, count), target, "ur5", list(fold.train[:count]),
                           setup.pairs, source=setup.source, source_robot=setup.source_robot,
                           source_objects=A._source_objects(setup, fold))
    table, combined = A.held_out_table(setup, model, fold.test)
    rec = dict(model.recognizer.weights_)
    fb = fit_belief({task: table_from_oof(model.recognizer)}, {task: model.classes},
                    durations_s=behavior_durations(table.behaviors), durations_from="sim",
                    fallback_weights={task: rec}, behaviors=table.behaviors, seed=seed)
    beh = table.behaviors
    valid = table.y >= 0
    r = {"fold": i, "deployed": 100 * A.all_trials_right(table, fb.fusion, task, beh, trials=1).mean(),
         "weights_used": fb.info.get("weights_by_task", {}).get(task, {}).get("used", "fitted"),
         "held_out": fb.info.get("weights_by_task", {}).get(task, {}).get("held_out_accuracy")}
    logpool = FusionModel(tasks={task: TaskFusion(classes=tuple(model.classes), context_weights=rec)})
    r["log_pool_rec"] = 100 * A.all_trials_right(table, logpool, task, beh, trials=1).mean()
    keys = [k for k in table.log_p if rec.get(k, 0) > 0]
    lin = sum(rec[k] * np.clip(np.exp(table.log_p[k]) - EPS, 0, None) for k in keys)
    r["linear_pool_rec"] = 100 * float(((lin.argmax(1) == table.y) & valid).mean())
    fw = dict(fb.fusion.tasks[task].context_weights)
    lin2 = sum(fw[k] * np.clip(np.exp(table.log_p[k]) - EPS, 0, None) for k in table.log_p if fw.get(k, 0) > 0)
    r["linear_pool_deployed_w"] = 100 * float(((np.asarray(lin2).argmax(1) == table.y) & valid).mean()) if np.ndim(lin2) else float("nan")
    r["combined"] = 100 * float(np.mean(combined))
    rows.append(r); print(json.dumps({k: (round(v, 1) if isinstance(v, float) else v) for k, v in r.items()}), flush=True)
print("mean", {k: round(float(np.mean([r[k] for r in rows])), 1) for k in rows[0] if k not in ("fold", "weights_used", "held_out")})
