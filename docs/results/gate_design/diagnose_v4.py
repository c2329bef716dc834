"""Why gated pairs lose (round 4, seed 0 only): per pair and count, the test gain over the
baseline of KEMA and of the round-2 gate, the gate's mean weights and the training-time
signals each unit had (valid objects, out-of-fold accuracies, source held-out accuracy, the
source-kNN vote on the target's projected rows). Usage: python diagnose_v4.py DIR [SEED]."""
import sys

import numpy as np
from score_v4 import acc, features, load

from ikt_ros.gating.gate import decide, pool


def main(d: str, seed: int) -> None:
    data = load(f"{d}/seed{seed}_*.json")
    for name, units in data.items():
        print(f"== {name}")
        print("  n  | kema  r2   | w_base | valid | b_oof k_oof k_all knn  src | test b / k")
        for c in sorted({u["count"] for u in units}):
            us = [u for u in units if u["count"] == c]
            gk, gg, wb, rows = [], [], [], []
            for u in us:
                b = acc(u["test_p"]["baseline"], u["y_test"])
                k = acc(u["test_p"]["kema"], u["y_test"])
                dec = decide(u["ev"], {"skill_slope": 0.0})
                g = acc(pool(dec.weights, u["test_p"], dec.pool), u["y_test"])
                gk.append(100 * (k - b))
                gg.append(100 * (g - b))
                wb.append(dec.weights["baseline"])
                f = features(u)
                rows.append([f["valid"], f["b_oof"], f["k_oof"], f["k_all"], f["knn_all"],
                             f["src"], b, k])
            r = np.nanmean(np.array(rows, dtype=float), axis=0)
            print(f"  {c:2d} | {np.mean(gk):+5.1f} {np.mean(gg):+5.1f} | {np.mean(wb):.2f}   | "
                  f"{r[0]:4.1f}  | {r[1]:.2f}  {r[2]:.2f}  {r[3]:.2f}  {r[4]:.2f} {r[5]:.2f} | "
                  f"{r[6]:.2f} / {r[7]:.2f}")


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 0)
