"""Figures like the paper's: accuracy vs number of target objects (or trials), mean +- std."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ikt_ros.io.outputs import save_figure

COLORS = {"baseline": "#d16a8a", "kema": "#2b6cb0", "edn": "#2f855a", "gated": "#dd6b20"}
"""One colour per method, so a method looks the same in every plot (a method missing here would
take matplotlib's next cycle colour, and its line and its markers could differ)."""
LABELS = {"baseline": "Baseline (target only)", "kema": "KEMA transfer", "edn": "EDN transfer",
          "gated": "Gated (per-context gate)"}


def plot_report(report: dict[str, Any], path: str | Path) -> Path:
    """Write a PNG of every method's mean accuracy with a +-std band and the A_all line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    counts = [int(c) for c in report["counts"]]
    fig, ax = plt.subplots(figsize=(7.0, 4.4), dpi=110)
    for method, per_count in report["methods"].items():
        mean = np.array([per_count[str(c)]["mean"] for c in counts])
        std = np.array([per_count[str(c)]["std"] for c in counts])
        color = COLORS.get(method)
        label = LABELS.get(method, method)
        if method in report.get("mDA", {}):
            label += f" (mDA {report['mDA'][method]:.1f})"
        ax.plot(counts, mean, marker="o", ms=3, color=color, label=label)
        ax.fill_between(counts, mean - std, mean + std, color=color, alpha=0.2)
    a_all = report.get("a_all")
    if a_all:
        ax.axhline(a_all["mean"], color="gray", ls="--", lw=1,
                   label=f"A_all: target, all training objects ({a_all['mean']:.1f} %)")
    identity = report.get("protocol") == "identity"
    ax.set_xlabel("training trials per object (target)" if identity
                  else "number of objects explored by the target robot")
    task = report.get("task", "")
    ax.set_ylabel(f"% {task} recognition accuracy")
    pairs = report.get("pairs") or []
    subtitle = pairs[0] if len(pairs) == 1 else f"{len(pairs)} contexts"
    ax.set_title(f"{report.get('target_robot', '')} {task} ({report.get('protocol')}), "
                 f"{subtitle}, {report.get('classifier')} classifier", fontsize=10)
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        save_figure(fig, out)
    finally:
        plt.close(fig)
    return out
