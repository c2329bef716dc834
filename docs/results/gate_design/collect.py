"""Gate design data for one fold seed: per (pair, fold, count) of the real UR5 cross-context
protocol (weight, strict novel objects, --augment 5, counts 4..20, 10 folds), the gate's evidence
and each candidate's probabilities on the fold's test rows, so that gate variants can be scored
without retraining (score.py). Usage: python collect.py SEED DATASET OUT_DIR (docs/results.md 2d).
"""
import json, sys, time
import numpy as np
import ikt_ros.gating.model as gm
from ikt_ros.dataset import FeatureDataset, labeled_rows
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.setup import resolve_pairs
from ikt_ros.transfer import TransferOptions, train_transfer

captured = []
orig = gm.decide
def spy(ev, params=None):
    captured.append(ev); return orig(ev, params)
gm.decide = spy
seed = int(sys.argv[1]); task = "weight"
ds = FeatureDataset.load(sys.argv[2])
folds = make_folds(ds.objects("ur5"), task, n_folds=10, seed=seed)
PAIRS = [("shake-force", "shake-effort"), ("shake-audio", "pick-effort"), ("lower-force", "lower-effort"), ("hold-effort", "hold-force")]
for s, t in PAIRS:
    pairs = resolve_pairs(ds, "ur5", ds, "ur5", s, t)
    out = []
    t0 = time.perf_counter()
    for fold in folds:
        src = [o for o in ds.objects("ur5") if o not in set(fold.test)]
        test = labeled_rows(ds, "ur5", pairs[0][1], list(fold.test), task)
        for c in (4, 5, 6, 7, 8, 9, 10, 15, 20):
            opts = TransferOptions(method="gated", task=task, augment=5, seed=seed + 7919 * c)
            captured.clear()
            model = train_transfer(opts, ds, "ur5", fold.train[:c], pairs, source=ds, source_robot="ur5", source_objects=src)
            key = pairs[0][1].key
            ev = captured[0]
            test_p = {m: model._mapped(comp, key, test.X) for m, comp in model.components.items()}
            out.append(dict(fold=fold.name, count=c, classes=list(model.classes),
                            y_test=np.searchsorted(np.asarray(model.classes), test.y).tolist(),
                            ev_proba={m: p.tolist() for m, p in ev.proba.items()}, ev_y=ev.y.tolist(),
                            ev_groups=ev.groups.tolist(), ev_src=dict(ev.source_accuracy),
                            test_p={m: p.tolist() for m, p in test_p.items()}))
        print(s, t, fold.name, round(time.perf_counter() - t0), flush=True)
    with open(f"{sys.argv[3]}/seed{seed}_{s}_{t}.json", "w") as f:
        json.dump(out, f)
