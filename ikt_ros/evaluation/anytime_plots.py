"""The anytime report as figures (accuracy vs behaviors done; reliability) and a text table."""

from __future__ import annotations

from pathlib import Path
from typing import Any

ORDER_COLORS = {"fixed": "#8a8a8a", "learned": "#2b6cb0", "active": "#d16a1a"}
ORDER_LABELS = {"fixed": "fixed (paper's order)", "learned": "learned order",
                "active": "active (information gain / s)"}


def reliability_path(path: Path) -> Path:
    """Where the reliability plot of ``--plot path`` goes."""
    return path.with_name(f"{path.stem}-reliability{path.suffix or '.png'}")


def _cells(report: dict[str, Any]) -> list[tuple[str, str, dict[str, Any]]]:
    return [(m, c, entry) for m, per in report["methods"].items() for c, entry in per.items()]


def plot_anytime(report: dict[str, Any], path: Path) -> list[Path]:
    """Write the accuracy-vs-behaviors figure at ``path`` and the reliability figure beside
    it (:func:`reliability_path`); one panel per (method, target object count)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cells = _cells(report)
    task, robot = report["task"], report.get("target_robot", "")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(cells), figsize=(5.6 * len(cells), 4.2), dpi=110,
                             squeeze=False)
    for ax, (method, count, entry) in zip(axes[0], cells, strict=True):
        for stats, style in (("target", "-"), ("borrowed", "--")):
            block = entry if stats == "target" else entry.get("borrowed")
            if block is None:
                continue
            for order, res in block["orders"].items():
                acc = res["accuracy_by_k"]
                ks = list(range(1, len(acc) + 1))
                suffix = "" if stats == "target" else ", source statistics"
                ax.plot(ks, acc, style, marker="o", ms=3, color=ORDER_COLORS.get(order),
                        label=f"{ORDER_LABELS.get(order, order)}{suffix}")
                stop = res["stopping"]
                ax.plot([stop["mean_behaviors"]], [stop["accuracy"]],
                        marker="*" if stats == "target" else "P", ms=11,
                        color=ORDER_COLORS.get(order), ls="none")
        ax.axhline(entry["all_behaviors_accuracy"], color="black", ls=":", lw=1,
                   label=f"every behavior once fused ({entry['all_behaviors_accuracy']:.1f} %)")
        if "all_recorded_accuracy" in entry:
            ax.axhline(entry["all_recorded_accuracy"], color="black", ls="--", lw=1,
                       label="every recorded trial fused "
                       f"({entry['all_recorded_accuracy']:.1f} %)")
        if "property_accuracy" in entry:
            ax.axhline(entry["property_accuracy"], color="#b83280", ls="-.", lw=1,
                       label="property protocol, all contexts "
                       f"({entry['property_accuracy']:.1f} %)")
        ax.set_xlabel("behaviors done on the object (stars: early stop)")
        ax.set_ylabel(f"% {task} recognition accuracy (novel objects)")
        ax.set_title(f"{robot} {task}, {method}, {count} target objects", fontsize=10)
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)

    rel = reliability_path(path)
    fig, axes = plt.subplots(1, len(cells), figsize=(4.4 * len(cells), 4.2), dpi=110,
                             squeeze=False)
    for ax, (method, count, entry) in zip(axes[0], cells, strict=True):
        ax.plot([0, 1], [0, 1], color="gray", lw=1, ls="--", label="perfect calibration")
        for stats, color in (("target", "#2b6cb0"), ("borrowed", "#d16a1a")):
            block = entry if stats == "target" else entry.get("borrowed")
            if block is None:
                continue
            r = block["reliability"]
            sizes = [max(8.0, 300.0 * n / max(sum(r["count"]), 1)) for n in r["count"]]
            ax.plot(r["confidence"], r["accuracy"], color=color, lw=1)
            ax.scatter(r["confidence"], r["accuracy"], s=sizes, color=color,
                       label=f"{stats} statistics, ECE {block['ece']:.3f}")
        ax.set_xlabel("fused posterior maximum (all behaviors)")
        ax.set_ylabel("fraction correct")
        ax.set_title(f"{robot} {task}, {method}, {count} objects: reliability", fontsize=10)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    fig.savefig(rel)
    plt.close(fig)
    return [path, rel]


def print_anytime(report: dict[str, Any]) -> None:
    """Accuracy by k per order, the early stop and ECE, as plain text."""
    print(f"{report['task']} (anytime, {report['classifier']} classifier), "
          f"{len(report['folds'])} folds, {report.get('target_robot')}")
    for method, count, entry in _cells(report):
        blocks = [("target", entry)]
        if "borrowed" in entry:
            blocks.append(("borrowed (chosen)", entry["borrowed"]))
        if "borrowed_only" in entry:
            blocks.append(("source-only", entry["borrowed_only"]))
        for stats, block in blocks:
            print(f"{method}, {count} objects, {stats} statistics: all behaviors "
                  f"{block['all_behaviors_accuracy']:.1f} %, ECE {block['ece']:.3f}"
                  + "".join(f", {name} {block[key]:.1f} %" for key, name in (
                      ("all_trials_accuracy", "every trial a plan may do"),
                      ("all_recorded_accuracy", "every recorded trial")) if key in block)
                  + (f", property protocol {entry['property_accuracy']:.1f} %"
                     if stats == "target" else ""))
            for order, res in block["orders"].items():
                acc = " ".join(f"{a:5.1f}" for a in res["accuracy_by_k"])
                s = res["stopping"]
                print(f"  {order:>8}: {acc} | stop {s['mean_behaviors']:.2f} behaviors, "
                      f"{s['mean_seconds']:.1f} s, {s['accuracy']:.1f} %")
                if "gain_se_by_k" in block:
                    gain = " ".join(f"{g:+5.1f}" for g in block["gain_by_k"][order])
                    se = " ".join(f"{g:5.1f}" for g in block["gain_se_by_k"][order])
                    print(f"  {'gain':>8}: {gain}\n  {'its SE':>8}: {se}")
                    worst = block.get("worst_gain", {}).get(order)
                    if worst and worst.get("k") is not None:
                        z = "" if worst["z"] is None else f", z {worst['z']:+.2f}"
                        print(f"  {'lowest':>8}: k={worst['k']} {worst['gain']:+.1f} "
                              f"+- {worst['se']:.1f}{z}")
            for choice in block.get("choices", []):
                print(f"    fold: {choice.get('used')} (source mass "
                      f"{choice.get('source_mass')}), {choice.get('why')}")
    print(f"{report['elapsed_s']:.0f} s")
