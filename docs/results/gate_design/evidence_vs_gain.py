"""Does the gate's evidence predict the test gain? Per (pair, count) on collect.py's seed-0 output:
KEMA's out-of-fold accuracy on all target rows and on the rows every candidate could get right,
the baseline's on those rows, and the correlation over the 10 folds of the KEMA-minus-baseline
test gain with them. Usage: python evidence_vs_gain.py SEED DIR (docs/results.md, 2d)."""
import sys

import numpy as np
from score_v2 import acc, load


def corr(a, b):
    ok = np.isfinite(a)
    return np.corrcoef(a[ok], b[ok])[0, 1] if ok.sum() > 2 and np.std(a[ok]) > 0 else np.nan


for name, units in load(int(sys.argv[1]), sys.argv[2]).items():
    print("==", name)
    for c in sorted({u["count"] for u in units}):
        rows = []
        for u in (u for u in units if u["count"] == c):
            ev = u["ev"]
            v = ev.valid()
            k_all = np.mean(np.argmax(ev.proba["kema"], 1) == ev.y)
            k_v = np.mean(np.argmax(ev.proba["kema"][v], 1) == ev.y[v]) if v.any() else np.nan
            b_v = np.mean(np.argmax(ev.proba["baseline"][v], 1) == ev.y[v]) if v.any() else np.nan
            gain = acc(u["test_p"]["kema"], u["y_test"]) - acc(u["test_p"]["baseline"], u["y_test"])
            rows.append((k_all, k_v, b_v, gain * 100))
        r = np.array(rows)
        print(f"  {c:>2} objects: KEMA oof (all rows) {r[:, 0].mean():.2f}, (valid) {np.nanmean(r[:, 1]) if np.isfinite(r[:, 1]).any() else np.nan:.2f}, "
              f"baseline oof (valid) {np.nanmean(r[:, 2]) if np.isfinite(r[:, 2]).any() else np.nan:.2f}; test gain {r[:, 3].mean():+5.1f}; "
              f"corr(gain, KEMA oof all) {corr(r[:, 0], r[:, 3]):+.2f}, corr(gain, KEMA - baseline oof) {corr(r[:, 1] - r[:, 2], r[:, 3]):+.2f}")
