"""Gate design data, round 5 (issue 14, gate floors): per (pair, fold, count) the gate's evidence
*with KEMA's held-out view* (``ikt_ros.gating.model.held_out_kema_proba``: each target row from a
KEMA and a recogniser fitted without its object, 5 folds of the target's objects) beside KEMA's
in-projection out-of-fold view, and every candidate's probabilities on the fold's test rows.

Usage (N_FOLDS: "N", folds 0..N-1 of the seed's N-fold set, or "A:B", folds A..B-1 of its B-fold
set, written as seedK_fA_...json; PAIRS optional, comma-separated indices into the pair list):
  python collect_v5.py real SEED N_FOLDS REAL_DS OUT_DIR [PAIRS]          # 4 real pairs, 4..20
  python collect_v5.py sim SEED N_FOLDS UR5_DS BAXTER_DS OUT_DIR [PAIRS]  # 12 sim pairs, 4..10
Strict novel objects, ``--augment 5``, the seeds of ``ikt evaluate`` (fold seed SEED, model
seed SEED + 7919 * count), so the candidates equal those of ``ikt evaluate --methods gated``.
Each unit also records the CPU seconds of the whole gated training (``t_train``) and of the
held-out KEMA view inside it (``t_held_out``)."""
import json
import sys
import time

import numpy as np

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
held_cpu: list = []
_decide, _held = gm.decide, gm.held_out_kema_proba


def spy_decide(ev, params=None):
    captured.append(ev)
    return _decide(ev, params)


def spy_held(*args, **kwargs):
    t = time.process_time()
    out = _held(*args, **kwargs)
    held_cpu.append(time.process_time() - t)
    return out


gm.decide, gm.held_out_kema_proba = spy_decide, spy_held


def main() -> None:
    kind, seed = sys.argv[1], int(sys.argv[2])
    lo, _, hi = sys.argv[3].rpartition(":")  # "N" (folds 0..N-1) or "A:B" (folds A..B-1)
    first, n_folds = int(lo or 0), int(hi)
    if kind == "real":
        tgt = src = FeatureDataset.load(sys.argv[4])
        t_robot = s_robot = "ur5"
        out_dir, plist, counts = sys.argv[5], REAL_PAIRS, (4, 5, 6, 7, 8, 9, 10, 15, 20)
        rest = sys.argv[6:]
    else:
        tgt, src = FeatureDataset.load(sys.argv[4]), FeatureDataset.load(sys.argv[5])
        t_robot, s_robot = "ur5", "baxter"
        out_dir, plist, counts = sys.argv[6], SIM_PAIRS, (4, 5, 6, 7, 8, 9, 10)
        rest = sys.argv[7:]
    if rest:
        plist = [plist[int(i)] for i in rest[0].split(",")]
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
                held_cpu.clear()
                cpu = time.process_time()
                model = train_transfer(opts, tgt, t_robot, fold.train[:c], pairs, source=src,
                                       source_robot=s_robot, source_objects=src_objects)
                cpu = time.process_time() - cpu
                ev = captured[0]
                test_p = {m: model._mapped(comp, key, test.X)
                          for m, comp in model.components.items()}
                out.append(dict(fold=fold.name, count=c, classes=list(model.classes),
                                y_test=np.searchsorted(np.asarray(model.classes),
                                                       test.y).tolist(),
                                ev_proba={m: p.tolist() for m, p in ev.proba.items()},
                                ev_held_out={m: p.tolist() for m, p in ev.held_out.items()},
                                ev_y=ev.y.tolist(), ev_groups=ev.groups.tolist(),
                                ev_src=dict(ev.source_accuracy),
                                t_train=round(cpu, 3), t_held_out=round(sum(held_cpu), 3),
                                test_p={m: p.tolist() for m, p in test_p.items()}))
        tt = sum(u["t_train"] for u in out)
        th = sum(u["t_held_out"] for u in out)
        print(kind, seed, task, s, t, round(time.perf_counter() - t0), "s wall,",
              f"cpu train {tt:.0f} s of which held-out KEMA {th:.0f} s", flush=True)
        part = f"_f{first}" if first else ""
        with open(f"{out_dir}/seed{seed}{part}_{task}_{s}_{t}.json", "w") as f:
            json.dump(out, f)


if __name__ == "__main__":
    main()
