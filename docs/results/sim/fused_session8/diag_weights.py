"""Session 8: one anytime unit (sim Baxter -> UR5, weight, fold seed 1, fold 0, 4 target
objects, gated): every behavior fused with the belief's fitted context weights, with the
weights chosen on held-out objects (the recognisers' here), and the property protocol's
combined recogniser on the same test rows.

Usage: python diag_weights.py UR5_DS BAXTER_DS   (the datasets of docs/simulator.md)
"""
import sys
from ikt_ros.belief.durations import behavior_durations
from ikt_ros.belief.learn import fit_belief
from ikt_ros.belief.tables import table_from_oof
from ikt_ros.dataset import FeatureDataset
from ikt_ros.evaluation import anytime as A
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.setup import EvalSetup
from ikt_ros.sources import resolve_sources
from ikt_ros.transfer import train_transfer

target = FeatureDataset.load(sys.argv[1])
srcs = resolve_sources(target, "ur5", [sys.argv[2]], None, None, None)
setup = EvalSetup(target=target, target_robot="ur5", task="weight", pairs=tuple(srcs.pairs),
                  augment=5, seed=1, source=srcs.dataset, source_robot=srcs.robot)
fold = make_folds(target.objects("ur5"), "weight", n_folds=5, seed=1)[0]
model = train_transfer(A._options(setup, "gated", 4), target, "ur5", list(fold.train[:4]),
                       setup.pairs, source=setup.source, source_robot=setup.source_robot,
                       source_objects=A._source_objects(setup, fold))
table, combined = A.held_out_table(setup, model, fold.test)
for rule in ("fitted", "chosen"):
    fb = fit_belief({"weight": table_from_oof(model.recognizer)}, {"weight": model.classes},
                    durations_s=behavior_durations(table.behaviors), durations_from="sim",
                    fallback_weights={"weight": dict(model.recognizer.weights_)},
                    behaviors=table.behaviors, seed=1, weight_rule=rule)
    right = A.all_trials_right(table, fb.fusion, "weight", table.behaviors).mean()
    print(f"{rule}: every behavior fused {100 * right:.1f} %;",
          fb.info.get("weights_by_task", {}).get("weight", "fitted on every episode"))
print(f"combined recogniser (per trial) {100 * combined.mean():.1f} %")
