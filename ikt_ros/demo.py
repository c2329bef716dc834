"""The end-to-end demo on the embedded synthetic world (``ikt demo``).

1. Simulate a Baxter session (the source robot explores every object) and a UR5 session in
   which the target explores only a few objects; write both as MCAP bags.
2. Extract both bags into feature datasets (the same code as ``ikt extract``).
3. Train four UR5 bundles for weight and content: target-only baseline, KEMA, EDN and gated
   (the default: per context a gate weighs baseline and KEMA, see :mod:`ikt_ros.gating`).
4. Simulate a UR5 session on novel objects (one per content-weight pair, none of them explored
   by the target) and replay it through bag_replay -> feature_extractor -> transfer_node once
   per bundle, exactly as ``ikt replay`` does.
5. Print the accuracy table and write a report folder: ``report.md``, ``results.json``, plots,
   the predictions (JSON lines) and the bundles.

The source robot has explored every object, including the target's novel ones: that is the
deployment setting the paper studies (a fleet robot knows the objects, the new robot does not).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ikt_ros.catalogue import catalogue, parse_object
from ikt_ros.config import load_profile
from ikt_ros.errors import ConfigError
from ikt_ros.io.outputs import save_figure, write_file_atomic
from ikt_ros.records import BEHAVIORS

METHODS = ("baseline", "kema", "edn", "gated")
DEFAULT_METHOD = "gated"
"""The bundle the demo recommends (``results.json``'s ``default_bundle``): per context the gate
weighs baseline and KEMA from the target's own objects (docs/results.md, section 2d)."""
TASKS = ("weight", "content")


@dataclass(frozen=True)
class DemoPlan:
    """Sizes of one demo run (``quick`` shrinks everything to fit in two minutes)."""

    behaviors: tuple[str, ...]
    source_objects: tuple[str, ...]
    target_objects: tuple[str, ...]
    novel_objects: tuple[str, ...]
    trials: int
    novel_trials: int
    edn_epochs: int
    augment: int
    seed: int

    def to_dict(self) -> dict[str, Any]:
        """JSON form for results.json."""
        return {
            "behaviors": list(self.behaviors),
            "source_objects": len(self.source_objects),
            "target_objects": list(self.target_objects),
            "novel_objects": list(self.novel_objects),
            "trials": self.trials,
            "novel_trials": self.novel_trials,
            "edn_epochs": self.edn_epochs,
            "augment": self.augment,
            "seed": self.seed,
        }


def make_plan(quick: bool, seed: int = 0, n_target: int | None = None) -> DemoPlan:
    """Pick behaviors, objects and sizes; target and novel objects never overlap."""
    rng = np.random.default_rng(seed)
    names = sorted(catalogue())
    by_pair: dict[tuple[str, str], list[str]] = {}
    for name in names:
        info = parse_object(name)
        by_pair.setdefault((info.content, info.weight), []).append(name)
    novel = sorted(str(rng.choice(v)) for _, v in sorted(by_pair.items()))
    remaining = [n for n in names if n not in set(novel)]
    from ikt_ros.evaluation.folds import balanced_order

    n_target = n_target or (8 if quick else 10)
    if not 7 <= n_target <= len(remaining):
        raise ConfigError(f"--target-objects {n_target}: expected 7..{len(remaining)}")
    target = tuple(sorted(balanced_order(remaining, "content", rng)[:n_target]))
    if quick:
        # two objects per content-weight pair, always including the novel ones
        source = sorted(set(novel) | {v[0] if v[0] not in novel else v[1]
                                      for v in by_pair.values()} | set(target))
        return DemoPlan(("hold", "shake", "drop"), tuple(source), target, tuple(novel),
                        trials=3, novel_trials=2, edn_epochs=300, augment=2, seed=seed)
    return DemoPlan(BEHAVIORS, tuple(names), target, tuple(novel), trials=5, novel_trials=2,
                    edn_epochs=1000, augment=5, seed=seed)


@dataclass
class DemoResult:
    """Accuracy per method and property on the novel-object replay, and where things are."""

    plan: DemoPlan
    accuracy: dict[str, dict[str, float]]
    predictions: dict[str, int]
    timings_s: dict[str, float]
    out: Path
    extraction: dict[str, Any] = field(default_factory=dict)

    def table(self) -> str:
        """Plain-text table: one row per property, one column per method."""
        head = f"{'property':<10}" + "".join(f"{m:>11}" for m in METHODS)
        rows = [head]
        for task in TASKS:
            rows.append(f"{task:<10}" + "".join(
                f"{100 * self.accuracy[m].get(task, float('nan')):>10.1f}%" for m in METHODS))
        return "\n".join(rows)


def _step(log: Callable[[str], None], timings: dict[str, float], name: str,
          started: float) -> None:
    timings[name] = round(time.perf_counter() - started, 2)
    log(f"  {name}: {timings[name]:.1f} s")


def run_demo(out: Path, *, quick: bool = False, seed: int = 0, n_target: int | None = None,
             log: Callable[[str], None] = print, progress: bool = True) -> DemoResult:
    """Run every step (module docstring) and write the report folder ``out``."""
    from tqdm import tqdm

    from ikt_ros.bundle import build_bundle
    from ikt_ros.extract import extract_bags
    from ikt_ros.replay import replay
    from ikt_ros.sim.bag import write_bag
    from ikt_ros.sim.session import simulate
    from ikt_ros.transfer import TransferOptions, train_transfer

    plan = make_plan(quick, seed, n_target)
    out.mkdir(parents=True, exist_ok=True)
    bags = out / "bags"
    bags.mkdir(exist_ok=True)
    baxter, ur5 = load_profile("baxter"), load_profile("ur5")
    timings: dict[str, float] = {}
    started_all = time.perf_counter()

    sessions = [
        ("baxter_source", baxter, plan.source_objects, plan.trials, seed),
        ("ur5_target", ur5, plan.target_objects, plan.trials, seed + 1),
        ("ur5_novel", ur5, plan.novel_objects, plan.novel_trials, seed + 2),
    ]
    log(f"1/5 simulating {len(sessions)} sessions ({len(plan.behaviors)} behaviors; source "
        f"{len(plan.source_objects)} objects, target {len(plan.target_objects)}, novel "
        f"{len(plan.novel_objects)})")
    t0 = time.perf_counter()
    for name, profile, objects, trials, s in sessions:
        path = bags / name
        if path.exists():
            raise ConfigError(f"{path}: exists; give another --out folder")
        total = len(objects) * trials * len(plan.behaviors)
        with tqdm(total=total, desc=f"simulate {name}", unit="trial", disable=not progress,
                  leave=False) as bar:

            def advance(_segment: object, bar: Any = bar) -> None:
                bar.update()

            write_bag(path, profile, simulate(profile, objects, plan.behaviors, trials, s),
                      on_segment=advance)
    _step(log, timings, "simulate", t0)

    log("2/5 extracting features from the source and target bags")
    t0 = time.perf_counter()
    datasets = {}
    extraction = {}
    for name, profile in (("baxter_source", baxter), ("ur5_target", ur5)):
        with tqdm(desc=f"extract {name}", unit="msg", disable=not progress, leave=False) as bar:
            ds, summary = extract_bags([bags / name], profile, progress=bar)
        ds.save(out / "datasets" / name)
        datasets[name] = ds
        extraction[name] = {"extracted": summary.extracted, "problems": summary.problems}
    _step(log, timings, "extract", t0)

    log("3/5 training bundles: baseline, KEMA, EDN, gated (weight and content)")
    t0 = time.perf_counter()
    source, target = datasets["baxter_source"], datasets["ur5_target"]
    pairs = [(c, c) for c in target.contexts("ur5") if c in set(source.contexts("baxter"))]
    bundle_paths = {}
    cache: dict[tuple[Any, ...], Any] = {}
    for method in METHODS:
        models = {}
        for task in TASKS:
            options = TransferOptions(method=method, task=task, augment=plan.augment,
                                      seed=seed, edn_epochs=plan.edn_epochs)
            models[task] = train_transfer(
                options, target, "ur5", list(plan.target_objects), pairs, source=source,
                source_robot="baxter", source_objects=source.objects("baxter"),
                projection_cache=cache)
        bundle = build_bundle(models, target_robot="ur5",
                              target_config=target.feature_config("ur5"),
                              source_robot="baxter",
                              source_config=source.feature_config("baxter"),
                              target_objects=plan.target_objects)
        bundle_paths[method] = bundle.save(out / "bundles" / method)
        log(f"  {method} bundle: {bundle_paths[method]}")
    _step(log, timings, "train", t0)

    log("4/5 replaying the novel-object UR5 session through the nodes, once per bundle")
    t0 = time.perf_counter()
    accuracy: dict[str, dict[str, float]] = {}
    counts: dict[str, int] = {}
    for method, bundle_path in bundle_paths.items():
        replayed = replay(bags / "ur5_novel", bundle_path, "ur5",
                          out=out / "predictions" / f"{method}.jsonl")
        accuracy[method] = dict(replayed.accuracy)
        counts[method] = len(replayed.predictions)
        log(f"  {method}: {len(replayed.predictions)} predictions, " + ", ".join(
            f"{task} {100 * acc:.1f}%" for task, acc in replayed.accuracy.items()))
    _step(log, timings, "replay", t0)

    timings["total"] = round(time.perf_counter() - started_all, 2)
    result = DemoResult(plan, accuracy, counts, timings, out, extraction)
    log("5/5 writing the report")
    write_report(result)
    return result


def write_report(result: DemoResult) -> None:
    """``results.json``, ``accuracy.png`` and ``report.md`` in the demo folder."""
    out = result.out
    doc = {"plan": result.plan.to_dict(), "default_bundle": DEFAULT_METHOD,
           "accuracy": result.accuracy,
           "predictions": result.predictions, "timings_s": result.timings_s,
           "extraction": result.extraction}
    write_file_atomic(out / "results.json", json.dumps(doc, indent=1) + "\n")
    _plot_accuracy(result, out / "accuracy.png")
    plan = result.plan
    lines = [
        "# ikt demo report",
        "",
        f"Source: simulated Baxter, {len(plan.source_objects)} objects x {plan.trials} trials x "
        f"{len(plan.behaviors)} behaviors ({', '.join(plan.behaviors)}).",
        f"Target: simulated UR5 that explored {len(plan.target_objects)} objects "
        f"({', '.join(plan.target_objects)}).",
        f"Test: a new UR5 session on {len(plan.novel_objects)} novel objects (one per "
        f"content-weight pair) x {plan.novel_trials} trials, replayed through bag_replay -> "
        "feature_extractor -> transfer_node.",
        "",
        "Per-trial accuracy on the novel objects (each trial predicted from its own behavior's "
        "audio, effort and force):",
        "",
        "| property | " + " | ".join(METHODS) + " |",
        "|---|" + "---|" * len(METHODS),
    ]
    for task in TASKS:
        lines.append(f"| {task} | " + " | ".join(
            f"{100 * result.accuracy[m].get(task, float('nan')):.1f} %" for m in METHODS) + " |")
    lines += ["", f"Default bundle: `{DEFAULT_METHOD}` (`bundles/{DEFAULT_METHOD}`; its manifest "
              "says per context which recogniser the gate chose, with which weight and why).",
              "", "![accuracy](accuracy.png)", "",
              "Timings (s): " + ", ".join(f"{k} {v}" for k, v in result.timings_s.items()),
              "", "Files: `bags/`, `datasets/`, `bundles/`, `predictions/*.jsonl`, "
              "`results.json`.", ""]
    write_file_atomic(out / "report.md", "\n".join(lines))


def _plot_accuracy(result: DemoResult, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ikt_ros.evaluation.plots import COLORS

    fig, ax = plt.subplots(figsize=(6.0, 3.6), dpi=110)
    width = 0.8 / len(METHODS)
    for i, method in enumerate(METHODS):
        values = [100 * result.accuracy[method].get(t, 0.0) for t in TASKS]
        xs = [j + (i - (len(METHODS) - 1) / 2) * width for j in range(len(TASKS))]
        ax.bar(xs, values, width, label=method, color=COLORS.get(method))
        for x, v in zip(xs, values, strict=True):
            ax.text(x, v + 1, f"{v:.0f}", ha="center", fontsize=8)
    chance = {"weight": 25.0, "content": 100 / 7}
    for j, task in enumerate(TASKS):
        ax.hlines(chance[task], j - 0.45, j + 0.45, colors="gray", linestyles=":", lw=1)
    ax.set_xticks(range(len(TASKS)), [t.capitalize() for t in TASKS])
    ax.set_ylabel("% accuracy on novel objects")
    ax.set_ylim(0, 105)
    ax.set_title(f"UR5 target after {len(result.plan.target_objects)} objects "
                 "(dotted: chance)", fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        save_figure(fig, path)
    finally:
        plt.close(fig)


def default_out() -> Path:
    """``out/demo-<timestamp>`` under the current folder."""
    return Path("out") / time.strftime("demo-%Y%m%d-%H%M%S")


def format_plan(plan: DemoPlan) -> Sequence[str]:
    """Lines describing the plan (for ``--dry-run``)."""
    return [json.dumps(plan.to_dict())]
