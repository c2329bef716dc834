"""Gate design data, round 4 (issue 14, gate floors): per (pair, fold, count) the gate's evidence,
every candidate's probabilities on the fold's test rows, and one extra piece of training-time
evidence, ``knn_proba``: a 15-nearest-neighbour vote of the *source's* rows in KEMA's shared
space on each of the target's training rows (how well the alignment puts the target's own
objects onto the source's classes; no target label is used by the vote itself).

Usage (N_FOLDS: "N", folds 0..N-1 of the seed's N-fold set, or "A:B", folds A..B-1 of its B-fold
set, written as seedK_fA_...json):
  python collect_v4.py real SEED N_FOLDS REAL_DS OUT_DIR          # 4 real UR5 pairs, 4..20
  python collect_v4.py sim SEED N_FOLDS UR5_DS BAXTER_DS OUT_DIR  # 12 sim pairs, 4..10
  ... [TASK]  (optional last argument: only the pairs of that task, e.g. content)
Strict novel objects, ``--augment 5``, the seeds of ``ikt evaluate`` (fold seed SEED, model
seed SEED + 7919 * count), so the candidates equal those of ``ikt evaluate --methods gated``.
"""
import json
import sys
import time

import numpy as np
from sklearn.neighbors import KNeighborsClassifier

import ikt_ros.gating.model as gm
from ikt_ros.dataset import FeatureDataset, labeled_rows
from ikt_ros.evaluation.folds import make_folds
from ikt_ros.evaluation.setup import resolve_pairs
from ikt_ros.transfer import TransferOptions, train_transfer

REAL_PAIRS = [("weight", "shake-force", "shake-effort"), ("weight", "shake-audio", "pick-effort"),
              ("weight", "lower-force", "lower-effort"), ("weight", "hold-effort", "hold-force")]
SIM_PAIRS = [("content", "shake-audio", "shake-audio"), ("content", "drop-audio", "drop-audio"),
             ("content", "lower-audio", "lower-audio"), ("content", "pick-audio", "pick-audio"),
             ("content", "shake-audio", "drop-audio"), ("weight", "shake-force", "shake-force"),
             ("weight", "pick-force", "pick-force"), ("weight", "shake-effort", "shake-effort"),
             ("weight", "pick-effort", "pick-effort"), ("weight", "lower-effort", "lower-effort"),
             ("weight", "hold-effort", "hold-effort"), ("weight", "shake-audio", "pick-effort")]

captured: list = []
extra: list = []
_decide, _evidence = gm.decide, gm._evidence


def spy_decide(ev, params=None):
    captured.append(ev)
    return _decide(ev, params)


def spy_evidence(components, data, target_slices, source_slices, key, classes, held_out=None):
    ev = _evidence(components, data, target_slices, source_slices, key, classes, held_out)
    if "kema" in data:
        d = data["kema"][key]
        src, tgt = source_slices["kema"][key], target_slices["kema"][key]
        knn = KNeighborsClassifier(n_neighbors=15).fit(d.X[src], d.y[src])
        p = np.zeros((tgt.stop - tgt.start, len(classes)))
        p[:, np.searchsorted(np.asarray(classes), knn.classes_)] = knn.predict_proba(d.X[tgt])
        extra.append(p)
    return ev


gm.decide, gm._evidence = spy_decide, spy_evidence


def main() -> None:
    kind, seed = sys.argv[1], int(sys.argv[2])
    lo, _, hi = sys.argv[3].rpartition(":")  # "N" (folds 0..N-1) or "A:B" (folds A..B-1)
    first, n_folds = int(lo or 0), int(hi)
    if kind == "real":
        tgt = src = FeatureDataset.load(sys.argv[4])
        t_robot = s_robot = "ur5"
        out_dir, plist, counts = sys.argv[5], REAL_PAIRS, (4, 5, 6, 7, 8, 9, 10, 15, 20)
    else:
        tgt, src = FeatureDataset.load(sys.argv[4]), FeatureDataset.load(sys.argv[5])
        t_robot, s_robot = "ur5", "baxter"
        out_dir, plist, counts = sys.argv[6], SIM_PAIRS, (4, 5, 6, 7, 8, 9, 10)
    only = sys.argv[7 if kind == "sim" else 6:][:1]
    plist = [p for p in plist if not only or p[0] == only[0]]
    for task, s, t in plist:
        folds = make_folds(tgt.objects(t_robot), task, n_folds=n_folds, seed=seed)[first:]
        pairs = resolve_pairs(tgt, t_robot, src, s_robot, s, t)
        key = pairs[0][1].key
        out = []
        t0 = time.perf_counter()
        for fold in folds:
            src_objects = [o for o in src.objects(s_robot) if o not in set(fold.test)]
            test = labeled_rows(tgt, t_robot, pairs[0][1], list(fold.test), task)
            for c in counts:
                opts = TransferOptions(method="gated", task=task, augment=5, seed=seed + 7919 * c)
                captured.clear()
                extra.clear()
                model = train_transfer(opts, tgt, t_robot, fold.train[:c], pairs, source=src,
                                       source_robot=s_robot, source_objects=src_objects)
                ev = captured[0]
                test_p = {m: model._mapped(comp, key, test.X)
                          for m, comp in model.components.items()}
                out.append(dict(fold=fold.name, count=c, classes=list(model.classes),
                                y_test=np.searchsorted(np.asarray(model.classes),
                                                       test.y).tolist(),
                                ev_proba={m: p.tolist() for m, p in ev.proba.items()},
                                ev_y=ev.y.tolist(), ev_groups=ev.groups.tolist(),
                                ev_src=dict(ev.source_accuracy),
                                knn_proba=extra[0].tolist(),
                                test_p={m: p.tolist() for m, p in test_p.items()}))
        print(kind, seed, task, s, t, round(time.perf_counter() - t0), "s", flush=True)
        part = f"_f{first}" if first else ""
        with open(f"{out_dir}/seed{seed}{part}_{task}_{s}_{t}.json", "w") as f:
            json.dump(out, f)


if __name__ == "__main__":
    main()
