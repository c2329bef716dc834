"""Gate design data for the simulated Baxter -> UR5 pairs (docs/simulator.md), like collect.py:
per (pair, fold, count) the gate's evidence and each candidate's probabilities on the fold's
test rows. Usage: python collect_sim.py SEED TARGET_DS SOURCE_DS OUT_DIR N_FOLDS
(strict novel objects, --augment 5, counts 4..10; the 12 pairs below)."""
import json
import sys
import time

import numpy as np

import ikt_ros.gating.model as gm
from ikt_ros.dataset import FeatureDataset, labeled_rows
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.setup import resolve_pairs
from ikt_ros.transfer import TransferOptions, train_transfer

PAIRS = [("content", "shake-audio", "shake-audio"), ("content", "drop-audio", "drop-audio"),
         ("content", "lower-audio", "lower-audio"), ("content", "pick-audio", "pick-audio"),
         ("content", "shake-audio", "drop-audio"), ("weight", "shake-force", "shake-force"),
         ("weight", "pick-force", "pick-force"), ("weight", "shake-effort", "shake-effort"),
         ("weight", "pick-effort", "pick-effort"), ("weight", "lower-effort", "lower-effort"),
         ("weight", "hold-effort", "hold-effort"), ("weight", "shake-audio", "pick-effort")]
COUNTS = (4, 5, 6, 7, 8, 9, 10)

captured = []
_decide = gm.decide


def spy(ev, params=None):
    captured.append(ev)
    return _decide(ev, params)


gm.decide = spy
seed, n_folds = int(sys.argv[1]), int(sys.argv[5])
tgt, src = FeatureDataset.load(sys.argv[2]), FeatureDataset.load(sys.argv[3])
for task, s, t in PAIRS:
    folds = make_folds(tgt.objects("ur5"), task, n_folds=n_folds, seed=seed)
    pairs = resolve_pairs(tgt, "ur5", src, "baxter", s, t)
    out = []
    t0 = time.perf_counter()
    for fold in folds:
        src_objects = [o for o in src.objects("baxter") if o not in set(fold.test)]
        test = labeled_rows(tgt, "ur5", pairs[0][1], list(fold.test), task)
        for c in COUNTS:
            opts = TransferOptions(method="gated", task=task, augment=5, seed=seed + 7919 * c)
            captured.clear()
            model = train_transfer(opts, tgt, "ur5", fold.train[:c], pairs, source=src,
                                   source_robot="baxter", source_objects=src_objects)
            key = pairs[0][1].key
            ev = captured[0]
            test_p = {m: model._mapped(comp, key, test.X) for m, comp in model.components.items()}
            out.append(dict(fold=fold.name, count=c, classes=list(model.classes),
                            y_test=np.searchsorted(np.asarray(model.classes), test.y).tolist(),
                            ev_proba={m: p.tolist() for m, p in ev.proba.items()},
                            ev_y=ev.y.tolist(), ev_groups=ev.groups.tolist(),
                            ev_src=dict(ev.source_accuracy),
                            test_p={m: p.tolist() for m, p in test_p.items()}))
    print(task, s, t, round(time.perf_counter() - t0), "s", flush=True)
    with open(f"{sys.argv[4]}/seed{seed}_{task}_{s}_{t}.json", "w") as f:
        json.dump(out, f)
