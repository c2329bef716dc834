"""Cache per-fold episode tables (own OOF, test, source) for fast design experiments."""
import sys, json, numpy as np
from pathlib import Path
from ikt_ros.dataset import FeatureDataset
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.setup import EvalSetup
from ikt_ros.evaluation.anytime import _options, held_out_table, source_table
from ikt_ros.belief.tables import table_from_oof
from ikt_ros.sources import resolve_sources
from ikt_ros.transfer import train_transfer

target_path, source_path, task, count, nf, seed, out = sys.argv[1:8]
count, nf, seed = int(count), int(nf), int(seed)
target = FeatureDataset.load(target_path)
trobot = target.single_robot()
src = FeatureDataset.load(source_path) if source_path != "-" else None
sources = resolve_sources(target, trobot, [source_path] if src is not None else None, None, None, None)
setup = EvalSetup(target=target, target_robot=trobot, task=task, pairs=sources.pairs,
                  classifier="default", augment=0, seed=seed, source=sources.dataset,
                  source_robot=sources.robot, correspondence="object",
                  source_sees_test_objects=False)
folds = make_folds(target.objects(trobot), task, n_folds=nf, seed=seed)
def save(t, p):
    np.savez(p, classes=np.asarray(t.classes), y=t.y, objects=t.objects, trials=t.trials,
             keys=np.asarray(list(t.log_p)), **{"lp_" + k: v for k, v in t.log_p.items()})
for i, fold in enumerate(folds):
    count_ = min(count, len(fold.train))
    model = train_transfer(_options(setup, "baseline", count_), setup.target, setup.target_robot,
                           list(fold.train[:count_]), setup.pairs, source=setup.source,
                           source_robot=setup.source_robot, source_objects=[])
    table, prop = held_out_table(setup, model, fold.test)
    own = table_from_oof(model.recognizer)
    save(table, f"{out}_f{i}_test.npz"); save(own, f"{out}_f{i}_own.npz")
    np.save(f"{out}_f{i}_prop.npy", prop)
    if src is not None:
        s = source_table(setup, fold)
        save(s, f"{out}_f{i}_src.npz")
    print("fold", i, "done", flush=True)
