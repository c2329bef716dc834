"""docs/results/gated_real.png: gain over the baseline per count on the four real pairs, KEMA,
the round-1 gate (linear pool) and the shipped gate (log pool); mean of the fold seeds, band =
range over seeds, dotted = the -1.5 floor.
Usage: python plot_gated.py NEW_PATTERN OLD_PATTERN OUT.png  (patterns with {pair} and {k})."""
import json
import sys

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PAIRS = ["shake-force_shake-effort", "shake-audio_pick-effort", "lower-force_lower-effort",
         "hold-effort_hold-force"]
SEEDS = [1, 2, 3]


def gains(pattern, pair, which):
    out = []
    for k in SEEDS:
        d = json.load(open(pattern.format(pair=pair, k=k)))
        g = d["methods"]["gated"]
        counts = d["counts"]
        b = np.array([g[str(c)]["components"]["baseline"]["mean"] for c in counts])
        v = (np.array([g[str(c)]["components"]["kema"]["mean"] for c in counts]) if which == "kema"
             else np.array([g[str(c)]["mean"] for c in counts]))
        out.append(v - b)
    return counts, np.array(out)


fig, axes = plt.subplots(1, 4, figsize=(14, 3.6), dpi=110, sharey=True)
for ax, pair in zip(axes, PAIRS):
    for label, pattern, which, col in (("KEMA", sys.argv[1], "kema", "tab:orange"),
                                       ("gate round 1 (linear)", sys.argv[2], "gated", "tab:gray"),
                                       ("gate (log pool, shipped)", sys.argv[1], "gated", "tab:green")):
        counts, a = gains(pattern, pair, which)
        xs = np.arange(len(counts))
        ax.plot(xs, a.mean(0), marker="o", ms=3, color=col, label=label)
        ax.fill_between(xs, a.min(0), a.max(0), color=col, alpha=0.15)
    ax.axhline(0, color="k", lw=0.8)
    ax.axhline(-1.5, color="gray", ls=":", lw=1)
    ax.set_xticks(xs, [str(c) for c in counts], fontsize=8)
    ax.set_title(pair.replace("_", " -> "), fontsize=9)
    ax.set_xlabel("target objects")
axes[0].set_ylabel("gain over baseline (points)")
axes[0].legend(fontsize=7)
fig.suptitle("Real UR5, weight, strict novel objects, --augment 5, 10 folds, fold seeds 1-3: "
             "line = seed mean, band = range over seeds, dotted = -1.5", fontsize=9)
fig.tight_layout()
fig.savefig(sys.argv[3])
