"""The end-to-end demo on the embedded synthetic world (``ikt demo``).

1. Simulate a Baxter session (the source robot explores every object; recorded as
   :data:`SOURCE_PARTS` bags of consecutive objects) and a UR5 session in which the target
   explores only a few objects; write them as MCAP bags.
2. Extract the bags into feature datasets (the same code as ``ikt extract``; the source parts
   merged into one dataset, the same as one bag would give).
3. Train four UR5 bundles for weight and content: target-only baseline, KEMA, EDN and gated
   (the default: per context a gate weighs baseline and KEMA, see :mod:`ikt_ros.gating`).

Steps 1-3 run as units on ``jobs`` worker processes (joblib/loky, one torch thread each, as the
evaluation runner does): one unit per bag, and for training the KEMA + gated models, the
baseline models and each context pair's EDN (then the EDN recognisers, one unit per property).
The results do not depend on ``jobs``; ``results.json`` keeps each unit's CPU seconds
(``unit_cpu_s``), from which :func:`schedule_s` estimates a stage on an idle machine.
4. Simulate a UR5 session on novel objects (one per content-weight pair, none of them explored
   by the target) and replay it through bag_replay -> feature_extractor -> transfer_node once
   per bundle, exactly as ``ikt replay --beliefs`` does: per-trial predictions and, per object,
   the fused belief after every trial (:mod:`ikt_ros.demo_objects`: all behaviors fused, and
   early stopping when the robot follows the plan).
5. Print the accuracy tables and write a report folder: ``report.md``, ``results.json``, plots,
   the predictions and beliefs (JSON lines) and the bundles.

The source robot has explored every object, including the target's novel ones: that is the
deployment setting the paper studies (a fleet robot knows the objects, the new robot does not).
"""

from __future__ import annotations

import itertools
import json
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ikt_ros.catalogue import catalogue, parse_object
from ikt_ros.config import load_profile
from ikt_ros.demo_objects import ObjectLevel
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
    edn_params: Mapping[str, Any] = field(default_factory=dict)
    """Further :class:`~ikt_ros.projection.edn.EDN` arguments (e.g. early stopping's
    ``patience``); the bundles' manifests record every EDN parameter."""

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
            "edn_params": dict(self.edn_params),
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
    objects: dict[str, ObjectLevel] = field(default_factory=dict)
    cpu_s: dict[str, dict[str, float]] = field(default_factory=dict)
    """CPU seconds of each worker unit, per stage (load-independent, unlike ``timings_s``)."""
    jobs: int = 1

    def object_table(self) -> str:
        """Plain-text object-level table: all trials fused, and early stopping per method."""
        head = (f"{'method':<10}" + "".join(f"{'all ' + t:>13}" for t in TASKS)
                + "".join(f"{'stop ' + t:>13}" for t in TASKS) + f"{'trials':>13}")
        rows = [head]
        for method in METHODS:
            level = self.objects.get(method)
            if level is None:
                continue
            rows.append(f"{method:<10}"
                        + "".join(f"{100 * level.all_fused[t]:>12.1f}%" for t in TASKS)
                        + "".join(f"{100 * level.stopped[t]:>12.1f}%" for t in TASKS)
                        + f"{level.mean_behaviors:>7.2f} / {level.trials_per_object:g}")
        return "\n".join(rows)

    def floors(self) -> dict[str, Any]:
        """The issue's demo floors, checked on the best method (highest mean all-fused)."""
        if not self.objects:
            return {}
        best = max(self.objects, key=lambda m: np.mean(list(self.objects[m].all_fused.values())))
        level = self.objects[best]
        # fewer than half the trials recorded per object, at most 2 points below fusing them all
        half = level.trials_per_object / 2
        lost = {t: round(100 * (level.all_fused[t] - level.stopped[t]), 1) for t in TASKS}
        return {
            "best_method": best,
            "weight_all_fused": round(100 * level.all_fused["weight"], 1),
            "weight_ok": bool(level.all_fused["weight"] >= 0.8),
            "content_all_fused": round(100 * level.all_fused["content"], 1),
            "content_ok": bool(level.all_fused["content"] >= 0.5),
            "stop_mean_behaviors": round(level.mean_behaviors, 2),
            "stop_half_of": half,
            "stop_points_lost": lost,
            "stop_ok": bool(level.mean_behaviors < half and max(lost.values()) <= 2.0),
        }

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


SOURCE_PARTS = 2
"""The source session is recorded as this many bags (consecutive objects; instance keys go on
across them), simulated and extracted in parallel; the trials are those of one bag."""


@dataclass(frozen=True)
class _Session:
    """One bag to simulate: ``objects`` of ``robot`` from the ``first``-th of its session."""

    name: str
    robot: str
    objects: tuple[str, ...]
    trials: int
    seed: int
    first: int = 0
    start_ns: int = 0


def _sessions(plan: DemoPlan, seed: int) -> list[_Session]:
    """The demo's bags, the largest first (they are handed to the workers in this order)."""
    from ikt_ros.sim.session import DEFAULT_START_NS

    n = len(plan.source_objects)
    cuts = [round(i * n / SOURCE_PARTS) for i in range(SOURCE_PARTS + 1)]
    day_ns = 86_400 * 10**9
    parts = [_Session(f"baxter_source_{i + 1}", "baxter", plan.source_objects[a:b], plan.trials,
                      seed, a, DEFAULT_START_NS + i * day_ns)
             for i, (a, b) in enumerate(itertools.pairwise(cuts)) if b > a]
    return [
        *parts,
        _Session("ur5_target", "ur5", plan.target_objects, plan.trials, seed + 1,
                 start_ns=DEFAULT_START_NS),
        _Session("ur5_novel", "ur5", plan.novel_objects, plan.novel_trials, seed + 2,
                 start_ns=DEFAULT_START_NS),
    ]


def _simulate_bag(session: _Session, behaviors: tuple[str, ...], path: Path) -> float:
    """Write one simulated bag; returns the CPU seconds it took (a worker-process unit)."""
    from ikt_ros.sim.bag import write_bag
    from ikt_ros.sim.session import simulate

    started = time.process_time()
    profile = load_profile(session.robot)
    write_bag(path, profile, simulate(profile, session.objects, behaviors, session.trials,
                                      session.seed, start_ns=session.start_ns,
                                      first_object=session.first))
    return time.process_time() - started


def _extract_bag(path: Path, robot: str) -> tuple[Any, int, Any, float]:
    """Extract one bag: (dataset, trials extracted, problems, CPU seconds); a worker-process
    unit."""
    from ikt_ros.extract import extract_bags

    started = time.process_time()
    ds, summary = extract_bags([path], load_profile(robot))
    return ds, summary.extracted, summary.problems, time.process_time() - started


def _timed_train_unit(kind: str, payload: Any, context: dict[str, Any]) -> tuple[Any, float]:
    """:func:`_train_unit` and the CPU seconds it took."""
    started = time.process_time()
    value = _train_unit(kind, payload, context)
    return value, time.process_time() - started


def _replay_unit(method: str, bag: Path, bundle_path: Path, out: Path,
                 novel: Any) -> tuple[dict[str, float], int, ObjectLevel, float]:
    """Replay the novel bag with one bundle, as ``ikt replay --beliefs`` does (a worker unit):
    per-trial accuracy, predictions, the object level and the CPU seconds."""
    from ikt_ros.bundle import load_bundle
    from ikt_ros.demo_objects import object_level
    from ikt_ros.replay import replay

    started = time.process_time()
    replayed = replay(bag, bundle_path, "ur5", out=out / "predictions" / f"{method}.jsonl",
                      beliefs=out / "beliefs" / f"{method}.jsonl")
    level = object_level(method, replayed.beliefs, load_bundle(bundle_path), novel, "ur5", TASKS)
    return (dict(replayed.accuracy), len(replayed.predictions), level,
            time.process_time() - started)


def schedule_s(cpu_s: Sequence[float], jobs: int) -> float:
    """Wall time of units of ``cpu_s`` seconds handed in order to ``jobs`` free cores, each to
    the first worker that is free (how joblib dispatches them): the stage's time on an idle
    machine, estimated from CPU times measured on a busy one."""
    free = [0.0] * max(1, jobs)
    for t in cpu_s:
        i = free.index(min(free))
        free[i] += t
    return max(free)


def _train_unit(kind: str, payload: Any, context: dict[str, Any]) -> Any:
    """One training unit in a worker: ``("models", (methods, tasks))`` trains those methods'
    models (``("kema", "gated")``: the gate reuses the KEMA fits), ``("fit", work)`` fits one
    EDN projection (:func:`ikt_ros.transfer.fit_projection`)."""
    from ikt_ros.transfer import TransferOptions, fit_projection, train_transfer

    plan: DemoPlan = context["plan"]
    if kind == "fit":
        options = TransferOptions(method="edn", augment=plan.augment, seed=plan.seed,
                                  edn_epochs=plan.edn_epochs, edn_params=context["edn_params"],
                                  torch_threads=1)
        return fit_projection(options, payload.s_rows, payload.t_rows)[0]
    from ikt_ros.projection.edn import set_torch_threads

    set_torch_threads(1)
    cache: dict[tuple[Any, ...], Any] = dict(context.get("cache", {}))
    out: dict[str, dict[str, Any]] = {}
    methods, tasks = payload
    for method in methods:
        out[method] = {}
        for task in tasks:
            options = TransferOptions(method=method, task=task, augment=plan.augment,
                                      seed=plan.seed, edn_epochs=plan.edn_epochs,
                                      edn_params=context["edn_params"])
            out[method][task] = train_transfer(
                options, context["target"], "ur5", list(plan.target_objects), context["pairs"],
                source=context["source"], source_robot="baxter",
                source_objects=context["source_objects"], projection_cache=cache)
    return out


def _log_cpu(log: Callable[[str], None], units: dict[str, float], jobs: int,
             then: dict[str, float] | None = None) -> None:
    """The units' CPU seconds and what they take on ``jobs`` idle cores (:func:`schedule_s`)."""
    wall = schedule_s(list(units.values()), jobs) + schedule_s(list((then or {}).values()), jobs)
    shown = units if len(units) <= 6 else dict(sorted(units.items(), key=lambda kv: -kv[1])[:4])
    log(f"   CPU {sum(units.values()) + sum((then or {}).values()):.1f} s in {len(units)} unit(s)"
        f" ({', '.join(f'{k} {v:.1f}' for k, v in shown.items())}"
        f"{', ...' if len(shown) < len(units) else ''}); on {jobs} idle core(s): ~{wall:.0f} s")


def run_demo(out: Path, *, quick: bool = False, seed: int = 0, n_target: int | None = None,
             log: Callable[[str], None] = print, progress: bool = True,
             jobs: int | None = None) -> DemoResult:
    """Run every step (module docstring) and write the report folder ``out``.

    ``jobs``: worker processes for simulating, extracting and training (default: one per
    core; 1 runs everything in this process). The results do not depend on it.
    """
    from ikt_ros.bundle import build_bundle
    from ikt_ros.dataset import merge
    from ikt_ros.evaluation.runner import default_jobs, run_units
    from ikt_ros.transfer import TransferOptions, projection_work

    plan = make_plan(quick, seed, n_target)
    jobs = default_jobs() if jobs is None else max(1, jobs)
    out.mkdir(parents=True, exist_ok=True)
    bags = out / "bags"
    bags.mkdir(exist_ok=True)
    timings: dict[str, float] = {}
    started_all = time.perf_counter()

    sessions = _sessions(plan, seed)
    for session in sessions:
        if (bags / session.name).exists():
            raise ConfigError(f"{bags / session.name}: exists; give another --out folder")
    log(f"1/5 simulating {len(sessions)} bags ({len(plan.behaviors)} behaviors; source "
        f"{len(plan.source_objects)} objects in {SOURCE_PARTS} bags, target "
        f"{len(plan.target_objects)}, novel {len(plan.novel_objects)}; {jobs} worker(s))")
    t0 = time.perf_counter()
    seconds = run_units(_simulate_bag, [(s, plan.behaviors, bags / s.name) for s in sessions],
                        jobs=jobs, desc="simulating", progress=progress)
    _step(log, timings, "simulate", t0)
    cpu: dict[str, dict[str, float]] = {
        "simulate": {s.name: round(t, 2) for s, t in zip(sessions, seconds, strict=True)}}
    _log_cpu(log, cpu["simulate"], jobs)

    log("2/5 extracting features from the source, target and novel bags")
    t0 = time.perf_counter()
    extracted = run_units(_extract_bag, [(bags / s.name, s.robot) for s in sessions],
                          jobs=jobs, desc="extracting", progress=progress)
    _step(log, timings, "extract", t0)
    cpu["extract"] = {s.name: round(e[3], 2) for s, e in zip(sessions, extracted, strict=True)}
    _log_cpu(log, cpu["extract"], jobs)
    by_name = dict(zip((s.name for s in sessions), extracted, strict=True))
    source_parts = [s.name for s in sessions if s.robot == "baxter"]
    datasets = {"baxter_source": merge(by_name[n][0] for n in source_parts),
                "ur5_target": by_name["ur5_target"][0], "ur5_novel": by_name["ur5_novel"][0]}
    extraction = {name: {"extracted": e[1], "problems": e[2]} for name, e in by_name.items()}
    for name, ds in datasets.items():
        ds.save(out / "datasets" / name)

    log("3/5 training bundles: baseline, KEMA, EDN, gated (weight and content)")
    t0 = time.perf_counter()
    source, target = datasets["baxter_source"], datasets["ur5_target"]
    pairs = [(c, c) for c in target.contexts("ur5") if c in set(source.contexts("baxter"))]
    edn_params = dict(plan.edn_params)
    context = {"plan": plan, "target": target, "source": source, "pairs": pairs,
               "source_objects": source.objects("baxter"), "edn_params": edn_params}
    # With object correspondence the EDN of a pair does not depend on the property: fit each
    # pair's EDN once, as its own unit, beside the other methods' models.
    edn_options = TransferOptions(method="edn", augment=plan.augment, seed=seed,
                                  edn_epochs=plan.edn_epochs, edn_params=edn_params)
    work = projection_work(edn_options, target, "ur5", list(plan.target_objects), pairs,
                           source=source, source_robot="baxter",
                           source_objects=source.objects("baxter"))
    units: list[tuple[Any, ...]] = [("models", (("kema", "gated"), TASKS), context),
                                    ("models", (("baseline",), TASKS), context)]
    fit_context = {"plan": plan, "edn_params": edn_params}  # a fit needs its rows only: not
    units += [("fit", w, fit_context) for w in work]        # the datasets, pickled per unit
    timed = run_units(_timed_train_unit, units, jobs=jobs, desc="training", progress=progress)
    results = [r for r, _ in timed]
    models: dict[str, dict[str, Any]] = {**results[0], **results[1]}
    cache = {w.key: edn for w, edn in zip(work, results[2:], strict=True)}
    with_edn = {**context, "cache": cache}
    edn_timed = run_units(_timed_train_unit,
                          [("models", (("edn",), (t,)), with_edn) for t in TASKS],
                          jobs=jobs, desc="training edn", progress=progress)
    for part, _ in edn_timed:
        models.setdefault("edn", {}).update(part["edn"])
    names = ["kema+gated", "baseline"] + [f"edn fit {w.target_context.key}" for w in work]
    cpu["train"] = {n: round(t, 2) for n, (_, t) in zip(names, timed, strict=True)}
    cpu["train_edn_recognisers"] = {f"edn {task}": round(t, 2)
                                    for task, (_, t) in zip(TASKS, edn_timed, strict=True)}
    _log_cpu(log, cpu["train"], jobs, cpu["train_edn_recognisers"])
    bundle_paths = {}
    for method in METHODS:
        bundle = build_bundle(models[method], target_robot="ur5",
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
    levels: dict[str, ObjectLevel] = {}
    replays = run_units(_replay_unit, [(m, bags / "ur5_novel", p, out, datasets["ur5_novel"])
                                       for m, p in bundle_paths.items()],
                        jobs=jobs, desc="replaying", progress=progress)
    cpu["replay"] = {}
    for method, (acc, n_predictions, level, spent) in zip(bundle_paths, replays, strict=True):
        accuracy[method] = acc
        counts[method] = n_predictions
        levels[method] = level
        cpu["replay"][method] = round(spent, 2)
        log(f"  {method}: {n_predictions} predictions, " + ", ".join(
            f"{task} {100 * a:.1f}%" for task, a in acc.items())
            + "; objects, all fused: " + ", ".join(
            f"{t} {100 * level.all_fused[t]:.1f}%" for t in TASKS)
            + f"; early stop after {level.mean_behaviors:.2f} trials "
            f"({level.mean_distinct:.2f} behaviors): " + ", ".join(
            f"{t} {100 * level.stopped[t]:.1f}%" for t in TASKS))
    _step(log, timings, "replay", t0)
    _log_cpu(log, cpu["replay"], jobs)

    timings["total"] = round(time.perf_counter() - started_all, 2)
    result = DemoResult(plan, accuracy, counts, timings, out, extraction, levels, cpu, jobs)
    log("5/5 writing the report")
    write_report(result)
    return result


def write_report(result: DemoResult) -> None:
    """``results.json``, ``accuracy.png`` and ``report.md`` in the demo folder."""
    out = result.out
    doc = {"plan": result.plan.to_dict(), "default_bundle": DEFAULT_METHOD,
           "accuracy": result.accuracy,
           "predictions": result.predictions, "timings_s": result.timings_s,
           "jobs": result.jobs, "unit_cpu_s": result.cpu_s,
           "extraction": result.extraction,
           "objects": {m: level.to_dict() for m, level in result.objects.items()},
           "floors": result.floors()}
    write_file_atomic(out / "results.json", json.dumps(doc, indent=1) + "\n")
    _plot_accuracy(result, out / "accuracy.png")
    if result.objects:
        _plot_objects(result, out / "objects.png")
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
              "", "![accuracy](accuracy.png)", ""]
    lines += _object_lines(result)
    lines += ["Timings (s): " + ", ".join(f"{k} {v}" for k, v in result.timings_s.items()),
              "", "Files: `bags/`, `datasets/`, `bundles/`, `predictions/*.jsonl`, "
              "`beliefs/*.jsonl`, `results.json`.", ""]
    write_file_atomic(out / "report.md", "\n".join(lines))


def _object_lines(result: DemoResult) -> list[str]:
    """The object-level section of report.md."""
    if not result.objects:
        return []
    plan = result.plan
    n_trials = plan.novel_trials * len(plan.behaviors)
    lines = [
        "Object-level accuracy on the same novel objects (transfer_node's ObjectBelief: every "
        "trial of an object fused). *All fused*: the belief after all "
        f"{n_trials} trials ({plan.novel_trials} per behavior) in the robot's order. *Early "
        "stop*: the robot does the behavior the plan suggests, one recorded trial at a time, "
        "and stops when the belief says `done`; *trials*: how many trials it did, on "
        "average (a behavior the learned order repeats counts twice). Its stop is compared "
        "with *all fused*; *each behavior once* (one recorded trial of every behavior fused) "
        "is shown beside. *ECE*: expected calibration error of the published beliefs (every "
        "trial of every object; in brackets, mean top probability minus accuracy: > 0 is "
        "over-confident).",
        "",
        "| method | all fused: weight | all fused: content | each behavior once: weight | "
        "each once: content | early stop: weight | early stop: content | trials | "
        "ECE weight | ECE content |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for method, level in result.objects.items():
        lines.append(
            f"| {method} | " + " | ".join(f"{100 * level.all_fused[t]:.1f} %" for t in TASKS)
            + " | " + " | ".join(f"{100 * level.once[t]:.1f} %" for t in TASKS)
            + " | " + " | ".join(f"{100 * level.stopped[t]:.1f} %" for t in TASKS)
            + f" | {level.mean_behaviors:.2f} of {level.trials_per_object:g} "
            f"({level.mean_distinct:.2f} behaviors) | "
            + " | ".join(f"{level.ece.get(t, float('nan')):.3f} "
                         f"({level.overconfidence.get(t, float('nan')):+.3f})" for t in TASKS)
            + " |")
    floors = result.floors()
    best = result.objects[floors["best_method"]]
    lines += ["", "![objects](objects.png)", "",
              f"Floors (best method: {floors['best_method']}): weight all fused "
              f"{floors['weight_all_fused']} % (>= 80: {_yes(floors['weight_ok'])}), content "
              f"{floors['content_all_fused']} % (>= 50: {_yes(floors['content_ok'])}), early "
              f"stop {floors['stop_mean_behaviors']} trials (< {floors['stop_half_of']:g}) "
              f"losing {floors['stop_points_lost']} points against all fused (<= 2): "
              f"{_yes(floors['stop_ok'])}.",
              ""]
    if not floors["content_ok"]:
        ranked = sorted(best.context_accuracy["content"].items(), key=lambda kv: -kv[1])
        lines += [
            "Why content stays low: each context alone recognises the content of a novel "
            "object's trial at " + ", ".join(f"{k} {v:.0f} %" for k, v in
                                             [(k, 100 * v) for k, v in ranked[:4]])
            + f" (best four of {len(ranked)}; chance {100 / 7:.0f} %), and fusing all "
            f"{n_trials} trials reaches {100 * best.all_fused['content']:.1f} %: the simulated "
            "contents differ too little in the UR5's effort, force and sound for "
            f"{len(plan.target_objects)} target objects to separate them (see "
            "docs/simulator.md).", ""]
    agree = ", ".join(f"{m} {lv.live_agrees}/{lv.objects}" for m, lv in result.objects.items())
    lines += [f"Live beliefs agree with the core fusion of the same trials on: {agree} objects.",
              ""]
    return lines


def _yes(flag: bool) -> str:
    return "yes" if flag else "**no**"


def _plot_objects(result: DemoResult, path: Path) -> None:
    """Accuracy vs trials fused (live, robot's order) per method; a cross at each early stop."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ikt_ros.evaluation.plots import COLORS

    fig, axes = plt.subplots(1, len(TASKS), figsize=(9.0, 3.6), dpi=110, sharey=True)
    chance = {"weight": 25.0, "content": 100 / 7}
    for ax, task in zip(axes, TASKS, strict=True):
        for method, level in result.objects.items():
            curve = [100 * v for v in level.curve[task]]
            color = COLORS.get(method)
            ax.plot(range(1, len(curve) + 1), curve, marker="o", ms=3, label=method,
                    color=color)
            ax.plot([level.mean_behaviors], [100 * level.stopped[task]], marker="X", ms=9,
                    color=color, ls="none")
        ax.axhline(chance[task], color="gray", ls=":", lw=1)
        ax.set_title(f"{task.capitalize()} (X: early stop, following the plan)", fontsize=9)
        ax.set_xlabel("trials fused (robot's order)")
        ax.set_ylim(0, 105)
    axes[0].set_ylabel("% of novel objects right")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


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
