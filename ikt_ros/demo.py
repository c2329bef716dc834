"""The end-to-end demo on the embedded synthetic world (``ikt demo``).

1. Simulate a Baxter session (the source robot explores every object; recorded as
   :data:`SOURCE_PARTS` bags of consecutive objects) and a UR5 session in which the target
   explores only a few objects; write them as MCAP bags.
2. Extract the bags into feature datasets (the same code as ``ikt extract``; the source parts
   merged into one dataset, the same as one bag would give).
3. Train four UR5 bundles for weight and content: target-only baseline, KEMA, EDN and gated
   (the default: per context a gate weighs baseline and KEMA, see :mod:`ikt_ros.gating`).

Steps 1-4 run as one graph of units on ``jobs`` worker processes (joblib/loky, one thread
each; :mod:`ikt_ros.evaluation.graph`): a unit per bag to simulate and to extract, for training
the KEMA + gated models, the baseline models and each context pair's EDN (then the EDN
recognisers, one unit per property), and a unit per replay. A unit starts as soon as the
units it needs are done, the longest remaining chain first, so the stages overlap. The results
do not depend on ``jobs``; ``results.json`` keeps each unit's CPU seconds (``unit_cpu_s``,
from which :func:`schedule_s` estimates a stage alone on an idle machine) and the timeline
(``timeline``: each unit's worker, start and end).
4. Simulate a UR5 session on novel objects (every object the target did not explore; the quick
   run: one per content-weight pair) and replay it through bag_replay -> feature_extractor ->
   transfer_node once per bundle, exactly as ``ikt replay --beliefs`` does: per-trial
   predictions and, per object, the fused belief after every trial
   (:mod:`ikt_ros.demo_objects`: all behaviors fused, and early stopping when the robot
   follows the plan).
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
from ikt_ros.evaluation.graph import Span, Unit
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
    pair_objects: tuple[str, ...] = ()
    """One novel object per content-weight pair: the test set of the demos before session 12,
    a subset of ``novel_objects`` whose object-level results are reported beside."""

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
            "pair_objects": list(self.pair_objects),
        }


FAST_EDN: dict[str, Any] = {"epochs": 300, "lr": 3e-4}
"""The full demo's EDN training (the default since round 8; ``ikt demo --paper-edn`` trains
:data:`PAPER_EDN`): 300 full-batch Adam steps at three times the paper's learning rate, about
70 % less CPU per fit, the same final training loss within 0.0006. Designed on demo seeds 1-3:
three of the four EDN accuracy means higher, per-trial weight 0.4 points lower (one trial in
266 per seed); on seed 0 the EDN bundle recognises one contents object of 19 fewer
(docs/results.md, section 3). The default because the paper's 1000 steps cost the demo about
290 s of its 300 s budget on the slower machine kind CI runs on (BENCHMARKS.md)."""

PAPER_EDN: dict[str, Any] = {"epochs": 1000}
"""``ikt demo --paper-edn``: the paper's 1000 epochs at the EDN class's default lr 1e-4."""

QUICK_EDN: dict[str, Any] = {"epochs": 100, "lr": 9e-4}
"""``ikt demo --quick`` (the test suite's end-to-end run; its numbers are a smoke check, never
reported): 100 steps at 9x the paper's lr reach the training loss of 300 at 3e-4 within
0.0005, but lose weight accuracy on every full-demo design seed (docs/results.md, section
3), so only the quick run uses them."""


def make_plan(quick: bool, seed: int = 0, n_target: int | None = None,
              fast_edn: bool = True) -> DemoPlan:
    """Pick behaviors, objects and sizes; target and novel objects never overlap.

    One object per content-weight pair is drawn first (the quick run's novel objects, the full
    run's ``pair_objects``), then the target's objects among the rest; the full run tests on
    every object the target did not explore: one object is then about 1.2 points of an
    object-level accuracy instead of 5.3, which the early-stop floor (at most 2 points lost)
    needs (docs/belief.md, session 12).

    ``fast_edn``: the full demo's EDNs train with :data:`FAST_EDN` (the default), else with
    the paper's :data:`PAPER_EDN`."""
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
                        trials=3, novel_trials=2, edn_epochs=int(QUICK_EDN["epochs"]),
                        augment=2, seed=seed,
                        edn_params={k: v for k, v in QUICK_EDN.items() if k != "epochs"})
    edn = FAST_EDN if fast_edn else PAPER_EDN
    unexplored = tuple(n for n in names if n not in set(target))
    return DemoPlan(BEHAVIORS, tuple(names), target, unexplored, trials=5, novel_trials=2,
                    edn_epochs=int(edn["epochs"]), augment=5, seed=seed,
                    edn_params={k: v for k, v in edn.items() if k != "epochs"},
                    pair_objects=tuple(novel))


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
    timeline: list[dict[str, Any]] = field(default_factory=list)
    """Every unit's :class:`~ikt_ros.evaluation.graph.Span` (where and when it ran)."""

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
        half = level.trials_per_object / 2
        lost = _points_lost(level)
        return {
            "best_method": best,
            "weight_all_fused": round(100 * level.all_fused["weight"], 1),
            "weight_ok": bool(level.all_fused["weight"] >= 0.8),
            "content_all_fused": round(100 * level.all_fused["content"], 1),
            "content_ok": bool(level.all_fused["content"] >= 0.5),
            "stop_mean_behaviors": round(level.mean_behaviors, 2),
            "stop_half_of": half,
            "stop_points_lost": lost,
            "stop_ok": _stops_early(level),
            "stop_ok_methods": [m for m, lv in self.objects.items() if _stops_early(lv)],
        }

    def table(self) -> str:
        """Plain-text table: one row per property, one column per method."""
        head = f"{'property':<10}" + "".join(f"{m:>11}" for m in METHODS)
        rows = [head]
        for task in TASKS:
            rows.append(f"{task:<10}" + "".join(
                f"{100 * self.accuracy[m].get(task, float('nan')):>10.1f}%" for m in METHODS))
        return "\n".join(rows)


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


def _simulate_bag(session: _Session, behaviors: tuple[str, ...], path: Path) -> Path:
    """Write one simulated bag (a worker-process unit); its path."""
    from ikt_ros.sim.bag import write_bag
    from ikt_ros.sim.session import simulate

    profile = load_profile(session.robot)
    write_bag(path, profile, simulate(profile, session.objects, behaviors, session.trials,
                                      session.seed, start_ns=session.start_ns,
                                      first_object=session.first))
    return path


def _extract_bag(path: Path, robot: str) -> tuple[Any, int, Any]:
    """Extract one bag: (dataset, trials extracted, problems); a worker-process unit."""
    from ikt_ros.extract import extract_bags

    ds, summary = extract_bags([path], load_profile(robot))
    return ds, summary.extracted, summary.problems


def _replay_unit(method: str, bag: Path, out: Path, bundle_path: Path,
                 novel: Any) -> tuple[dict[str, float], int, ObjectLevel]:
    """Replay the novel bag with one bundle, as ``ikt replay --beliefs`` does (a worker unit):
    per-trial accuracy, predictions and the object level."""
    from ikt_ros.bundle import load_bundle
    from ikt_ros.demo_objects import object_level
    from ikt_ros.replay import replay

    replayed = replay(bag, bundle_path, "ur5", out=out / "predictions" / f"{method}.jsonl",
                      beliefs=out / "beliefs" / f"{method}.jsonl")
    level = object_level(method, replayed.beliefs, load_bundle(bundle_path), novel, "ur5", TASKS)
    return dict(replayed.accuracy), len(replayed.predictions), level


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
    methods, tasks = payload
    out: dict[str, dict[str, Any]] = {method: {} for method in methods}
    for task in tasks:
        # ``gated`` first: it fits each context's KEMA and then, at once, that context's
        # held-out KEMA folds (sharing the source domain's kernel factors in KEMA's memo);
        # ``kema`` then reuses its projections and its KEMA recogniser from ``cache`` (the
        # same rows: the same fits, bit for bit, as in the other order)
        for method in sorted(methods, key=lambda m: m != "gated"):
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


COST_PER = {"simulate_trial": 0.018, "extract_trial": 0.011, "edn_epoch": 0.018,
            "kema_gated_context": 1.3, "baseline_context": 0.13, "edn_models_context": 0.4,
            "replay_trial": 0.02}
"""Rough CPU seconds per trial, epoch or context of each kind of unit (the reference run's
``unit_cpu_s`` on a 2-core AMD EPYC): :func:`run_demo` starts the unit with the longest
expected remaining path first; the estimates set the order only, never a result."""

STAGES = ("simulate", "extract", "train", "replay")


def run_demo(out: Path, *, quick: bool = False, seed: int = 0, n_target: int | None = None,
             log: Callable[[str], None] = print, progress: bool = True,
             jobs: int | None = None, fast_edn: bool = True) -> DemoResult:
    """Run every step (module docstring) and write the report folder ``out``.

    ``fast_edn``: train the EDNs with :data:`FAST_EDN` (the default), else :data:`PAPER_EDN`
    (:func:`make_plan`).

    ``jobs``: worker processes (default: one per core; 1 runs everything in this process).
    The results do not depend on it. Every unit of every stage is one graph
    (:func:`ikt_ros.evaluation.graph.run_graph`): a unit starts as soon as the units it needs
    are done, so stages overlap (a bag is extracted while another is simulated, replays start
    while the EDNs train); ``timings_s`` gives each stage's first start to last end.
    """
    from ikt_ros.evaluation.graph import run_graph, stage_times
    from ikt_ros.evaluation.runner import default_jobs

    plan = make_plan(quick, seed, n_target, fast_edn)
    jobs = default_jobs() if jobs is None else max(1, jobs)
    out.mkdir(parents=True, exist_ok=True)
    bags = out / "bags"
    bags.mkdir(exist_ok=True)
    started_all = time.perf_counter()

    sessions = _sessions(plan, seed)
    for session in sessions:
        if (bags / session.name).exists():
            raise ConfigError(f"{bags / session.name}: exists; give another --out folder")
    log(f"1/5 simulating {len(sessions)} bags ({len(plan.behaviors)} behaviors; source "
        f"{len(plan.source_objects)} objects in {SOURCE_PARTS} bags, target "
        f"{len(plan.target_objects)}, novel {len(plan.novel_objects)}; {jobs} worker(s))")
    log("2/5 extracting features from the source, target and novel bags")
    log("3/5 training bundles: baseline, KEMA, EDN, gated (weight and content)")
    log("4/5 replaying the novel-object UR5 session through the nodes, once per bundle")
    log("   (one graph of units: each starts when the units it needs are done, so the stages "
        "overlap)")
    graph = _DemoGraph(plan, seed, out, sessions, log)
    results, spans = run_graph(graph.first_units(), jobs=jobs, desc="demo", progress=progress,
                               on_done=graph.on_done)

    spent = stage_times(spans)
    timings = {stage: round(spent[stage][1] - spent[stage][0], 2)
               for stage in STAGES if stage in spent}
    cpu = graph.cpu(spans)
    for stage in STAGES:
        log(f"  {stage}: {timings.get(stage, 0.0):.1f} s")
        if stage == "train":
            _log_cpu(log, cpu["train"], jobs, cpu["train_edn_recognisers"])
        else:
            _log_cpu(log, cpu[stage], jobs)
    busy = sum(s.cpu_s for s in spans if s.worker) if jobs > 1 else sum(s.cpu_s for s in spans)
    wall = max(s.end_s for s in spans)
    log(f"   units: {len(spans)}, CPU {busy:.1f} s in {wall:.1f} s on {jobs} worker(s) "
        f"({100 * busy / (jobs * wall):.0f} % busy)")

    accuracy: dict[str, dict[str, float]] = {}
    counts: dict[str, int] = {}
    levels: dict[str, ObjectLevel] = {}
    for method in METHODS:
        acc, n_predictions, level = results[f"replay {method}"]
        accuracy[method] = acc
        counts[method] = n_predictions
        levels[method] = level
        log(f"  {method}: {n_predictions} predictions, " + ", ".join(
            f"{task} {100 * a:.1f}%" for task, a in acc.items())
            + "; objects, all fused: " + ", ".join(
            f"{t} {100 * level.all_fused[t]:.1f}%" for t in TASKS)
            + f"; early stop after {level.mean_behaviors:.2f} trials "
            f"({level.mean_distinct:.2f} behaviors): " + ", ".join(
            f"{t} {100 * level.stopped[t]:.1f}%" for t in TASKS))

    timings["total"] = round(time.perf_counter() - started_all, 2)
    result = DemoResult(plan, accuracy, counts, timings, out, graph.extraction(results), levels,
                        cpu, jobs, [s.to_dict() for s in spans])
    log("5/5 writing the report")
    write_report(result)
    return result


class _DemoGraph:
    """The demo's units (simulate, extract, train, replay) and the glue between them.

    Simulating and extracting each bag are worker units; merging and saving the datasets, the
    training rows and each bundle are local ones. The training and replay units are added when
    the training rows are known (one EDN fit per context pair the datasets share).
    """

    def __init__(self, plan: DemoPlan, seed: int, out: Path, sessions: Sequence[_Session],
                 log: Callable[[str], None]) -> None:
        self.plan, self.seed, self.out, self.sessions, self.log = plan, seed, out, sessions, log
        self.bags = out / "bags"
        self.work: list[Any] = []

    def first_units(self) -> list[Unit]:
        """Simulate and extract each bag, then save the three datasets and build the rows."""
        from ikt_ros.evaluation.graph import Unit

        plan, units = self.plan, []
        for s in self.sessions:
            trials = len(s.objects) * len(plan.behaviors) * s.trials
            units.append(Unit(f"simulate {s.name}", _simulate_bag,
                              (s, plan.behaviors, self.bags / s.name),
                              cost=COST_PER["simulate_trial"] * trials, stage="simulate"))
            units.append(Unit(f"extract {s.name}", _extract_bag, (self.bags / s.name, s.robot),
                              deps=(f"simulate {s.name}",),
                              cost=COST_PER["extract_trial"] * trials, stage="extract"))
        parts = tuple(f"extract {s.name}" for s in self.sessions if s.robot == "baxter")
        datasets = self.out / "datasets"
        units.append(Unit("dataset baxter_source", _merge_and_save,
                          _pick(parts, datasets / "baxter_source"), deps=parts, stage="extract",
                          local=True))
        for name in ("ur5_target", "ur5_novel"):
            units.append(Unit(f"dataset {name}", _merge_and_save,
                              _pick((f"extract {name}",), datasets / name),
                              deps=(f"extract {name}",), stage="extract", local=True))
        # The units after the rows exist once the rows do (on_done); until then the rows
        # stand for the longest chain after them (an EDN fit, its recogniser, a replay), so
        # the target's bag is simulated and extracted before the novel one.
        n_ctx = 3 * len(plan.behaviors)  # audio, effort, force
        novel = plan.novel_trials * len(plan.novel_objects) * len(plan.behaviors)
        chain = (COST_PER["edn_epoch"] * plan.edn_epochs + COST_PER["edn_models_context"] * n_ctx
                 + COST_PER["replay_trial"] * novel)
        rows = ("dataset baxter_source", "dataset ur5_target")
        units.append(Unit("training rows", _training_rows, _pick(rows, plan, self.seed),
                          deps=rows, cost=chain, stage="train", local=True))
        return units

    def on_done(self, name: str, result: Any) -> list[Unit]:
        """Log bundles as they are saved; add the training and replay units to the graph."""
        if name.startswith("bundle "):
            self.log(f"  {name.removeprefix('bundle ')} bundle: {result}")
        if name != "training rows":
            return []
        from ikt_ros.evaluation.graph import Unit

        context, work = result
        self.work = work
        plan, n = self.plan, len(context["pairs"])
        fit_context = {"plan": plan, "edn_params": context["edn_params"]}  # a fit needs its
        fits = tuple(f"edn fit {w.target_context.key}" for w in work)  # rows only, not the
        units = [                                                          # datasets
            Unit("kema+gated", _train_unit, ("models", (("kema", "gated"), TASKS), context),
                 deps=(name,), cost=COST_PER["kema_gated_context"] * n, stage="train"),
            Unit("baseline", _train_unit, ("models", (("baseline",), TASKS), context),
                 deps=(name,), cost=COST_PER["baseline_context"] * n, stage="train"),
        ]
        units += [Unit(f, _train_unit, ("fit", w, fit_context), deps=(name,),
                       cost=COST_PER["edn_epoch"] * plan.edn_epochs, stage="train")
                  for f, w in zip(fits, work, strict=True)]

        def with_cache(task: str) -> Callable[[Mapping[str, Any]], tuple[Any, ...]]:
            def args(r: Mapping[str, Any]) -> tuple[Any, ...]:
                cache = {w.key: r[f] for f, w in zip(fits, work, strict=True)}
                return "models", (("edn",), (task,)), {**context, "cache": cache}
            return args

        units += [Unit(f"edn {task}", _train_unit, with_cache(task), deps=(name, *fits),
                       cost=COST_PER["edn_models_context"] * n, stage="train")
                  for task in TASKS]
        trained = {"kema": ("kema+gated",), "gated": ("kema+gated",), "baseline": ("baseline",),
                   "edn": tuple(f"edn {t}" for t in TASKS)}
        for method in METHODS:
            units.append(Unit(f"bundle {method}", _save_bundle,
                              _pick(trained[method], method, context,
                                    self.out / "bundles" / method),
                              deps=trained[method], stage="train", local=True))
        novel = plan.novel_trials * len(plan.novel_objects) * len(plan.behaviors)
        units += [Unit(f"replay {m}", _replay_unit,
                       _pick((f"bundle {m}", "dataset ur5_novel"), m, self.bags / "ur5_novel",
                             self.out),
                       deps=(f"bundle {m}", "dataset ur5_novel"),
                       cost=COST_PER["replay_trial"] * novel, stage="replay")
                  for m in METHODS]
        return units

    def cpu(self, spans: Sequence[Span]) -> dict[str, dict[str, float]]:
        """CPU seconds of the worker units per stage (``results.json``'s ``unit_cpu_s``)."""
        out: dict[str, dict[str, float]] = {
            "simulate": {}, "extract": {}, "train": {}, "train_edn_recognisers": {},
            "replay": {}}
        by_name = {s.name: s.cpu_s for s in spans}
        for s in self.sessions:
            out["simulate"][s.name] = round(by_name[f"simulate {s.name}"], 2)
            out["extract"][s.name] = round(by_name[f"extract {s.name}"], 2)
        for name in ("kema+gated", "baseline",
                     *(f"edn fit {w.target_context.key}" for w in self.work)):
            out["train"][name] = round(by_name[name], 2)
        for task in TASKS:
            out["train_edn_recognisers"][f"edn {task}"] = round(by_name[f"edn {task}"], 2)
        for method in METHODS:
            out["replay"][method] = round(by_name[f"replay {method}"], 2)
        return out

    def extraction(self, results: Mapping[str, Any]) -> dict[str, Any]:
        """Trials extracted and problems, per bag."""
        return {s.name: {"extracted": results[f"extract {s.name}"][1],
                         "problems": results[f"extract {s.name}"][2]} for s in self.sessions}


def _pick(names: Sequence[str], *first: Any) -> Callable[[Mapping[str, Any]], tuple[Any, ...]]:
    """A unit's arguments: ``first``, then the results of the units ``names``."""
    def args(results: Mapping[str, Any]) -> tuple[Any, ...]:
        return (*first, *(results[n] for n in names))
    return args


def _merge_and_save(path: Path, *extracted: tuple[Any, ...]) -> Any:
    """One dataset of the :func:`_extract_bag` results (a local unit), saved under ``path``."""
    from ikt_ros.dataset import merge

    parts = [e[0] for e in extracted]
    ds = merge(parts) if len(parts) > 1 else parts[0]
    ds.save(path)
    return ds


def _training_rows(plan: DemoPlan, seed: int, source: Any, target: Any) -> tuple[Any, Any]:
    """The training context (datasets, context pairs) and each pair's EDN rows (a local unit).

    With object correspondence the EDN of a pair does not depend on the property: each pair's
    EDN is fitted once, as its own unit, beside the other methods' models.
    """
    from ikt_ros.transfer import TransferOptions, projection_work

    pairs = [(c, c) for c in target.contexts("ur5") if c in set(source.contexts("baxter"))]
    edn_params = dict(plan.edn_params)
    context = {"plan": plan, "target": target, "source": source, "pairs": pairs,
               "source_objects": source.objects("baxter"), "edn_params": edn_params}
    edn_options = TransferOptions(method="edn", augment=plan.augment, seed=seed,
                                  edn_epochs=plan.edn_epochs, edn_params=edn_params)
    work = projection_work(edn_options, target, "ur5", list(plan.target_objects), pairs,
                           source=source, source_robot="baxter",
                           source_objects=source.objects("baxter"))
    return context, work


DEMO_BELIEF: dict[str, Any] = {"temperature_prior": 0.0}
"""Options of the demo bundles' belief fit (:func:`ikt_ros.belief.learn.fit_belief`), chosen
on demo seeds 1-3, never on seed 0's novel objects (docs/belief.md, sessions 7, 8 and 12): no
prior on the temperatures, and the library's default context weights (chosen between the
fitted ones and the recognisers' on held-out objects). Session 12 scored 24 option sets on the
design seeds with every unexplored object as a test object (85 a seed, not 19): with these
the best method's stop meets the early-stop floor on one seed of three and loses at most 1.1
points; with the weights always fitted (sessions 8-11) on none, and the gated stop then loses
7.1 and 3.5 weight points on two seeds, where the 19-object subsets had shown no loss."""


def _save_bundle(method: str, context: Mapping[str, Any], path: Path,
                 *parts: Mapping[str, Any]) -> Path:
    """The ``method`` bundle from the training units' models (a local unit); its path."""
    from ikt_ros.bundle import build_bundle

    models: dict[str, Any] = {}
    gated: dict[str, Any] = {}
    for part in parts:
        models.update(part[method])
        gated.update(part.get("gated", {}))
    view: dict[str, Any] = {}
    if method == "kema" and gated:
        # the KEMA bundle's belief is fitted on the view held out from its projection that the
        # gated model computed in the same training unit (no new fit; docs/belief.md)
        from ikt_ros.gating.model import with_held_out_view

        models, view = with_held_out_view(models, gated)
    plan: DemoPlan = context["plan"]
    source, target = context["source"], context["target"]
    bundle = build_bundle(models, target_robot="ur5",
                          target_config=target.feature_config("ur5"), source_robot="baxter",
                          source_config=source.feature_config("baxter"),
                          target_objects=plan.target_objects, belief_options=DEMO_BELIEF)
    bundle.manifest["belief"].update(view)
    return bundle.save(path)


def write_report(result: DemoResult) -> None:
    """``results.json``, ``accuracy.png`` and ``report.md`` in the demo folder."""
    out = result.out
    doc = {"plan": result.plan.to_dict(), "default_bundle": DEFAULT_METHOD,
           "accuracy": result.accuracy,
           "predictions": result.predictions, "timings_s": result.timings_s,
           "jobs": result.jobs, "unit_cpu_s": result.cpu_s, "timeline": result.timeline,
           "extraction": result.extraction,
           "objects": {m: level.to_dict() for m, level in result.objects.items()},
           "pair_objects": {m: level.on(result.plan.pair_objects)
                            for m, level in result.objects.items()},
           "floors": result.floors()}
    write_file_atomic(out / "results.json", json.dumps(doc, indent=1) + "\n")
    _plot_accuracy(result, out / "accuracy.png")
    if result.objects:
        _plot_objects(result, out / "objects.png")
    if result.timeline:
        plot_timeline(result.timeline, out / "timeline.png")
    plan = result.plan
    lines = [
        "# ikt demo report",
        "",
        f"Source: simulated Baxter, {len(plan.source_objects)} objects x {plan.trials} trials x "
        f"{len(plan.behaviors)} behaviors ({', '.join(plan.behaviors)}).",
        f"Target: simulated UR5 that explored {len(plan.target_objects)} objects "
        f"({', '.join(plan.target_objects)}).",
        f"Test: a new UR5 session on {len(plan.novel_objects)} novel objects "
        f"({_novel_kind(plan)}) x {plan.novel_trials} trials, replayed through bag_replay -> "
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
    lines += _support_lines(result.plan)
    lines += _object_lines(result)
    if result.timeline:
        lines += ["![timeline](timeline.png) (each unit's process, start and end)", ""]
    lines += ["Timings (s; a stage from its first unit's start to its last unit's end, so they "
              "overlap): " + ", ".join(f"{k} {v}" for k, v in result.timings_s.items()),
              "", "Files: `bags/`, `datasets/`, `bundles/`, `predictions/*.jsonl`, "
              "`beliefs/*.jsonl`, `results.json`.", ""]
    write_file_atomic(out / "report.md", "\n".join(lines))


def _support_lines(plan: DemoPlan) -> list[str]:
    """What the target's objects let the bundles' out-of-fold evidence test (every bundle's
    ``class_support``; :mod:`ikt_ros.gating.support`)."""
    from ikt_ros.catalogue import task_label
    from ikt_ros.gating.support import class_support

    notes = []
    for task in TASKS:
        classes = sorted({task_label(o, task) for o in plan.source_objects})
        support = class_support(plan.target_objects, task, classes)
        note = support.note() if support is not None else None
        if note:
            notes.append(f"- {note}")
    if not notes:
        return []
    return ["Training evidence (every bundle's manifest, `class_support`):", "", *notes, ""]


def _novel_kind(plan: DemoPlan) -> str:
    """What the novel objects are, in words."""
    if plan.pair_objects:
        return "every object the target did not explore"
    return "one per content-weight pair"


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
              f"{_yes(floors['stop_ok'])}. Methods whose own early stop meets that: "
              f"{', '.join(floors['stop_ok_methods']) or 'none'}.",
              ""]
    lines += _pair_lines(result)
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


def _pair_lines(result: DemoResult) -> list[str]:
    """The object-level results on the earlier demos' test set (one novel object per
    content-weight pair), a subset of the novel objects; empty when that is all of them."""
    pairs = result.plan.pair_objects
    if not pairs or set(pairs) == set(result.plan.novel_objects):
        return []
    rows = []
    for method, level in result.objects.items():
        sub = level.on(pairs)
        if not sub["objects"]:
            continue
        fused, stop = sub["all_behaviors_accuracy"], sub["stopping"]
        rows.append(f"{method} " + " / ".join(f"{fused[t]:.1f}" for t in TASKS) + ", stop "
                    + " / ".join(f"{stop['accuracy'][t]:.1f}" for t in TASKS)
                    + f" after {stop['mean_behaviors']:.2f} trials")
    return [f"On the {len(pairs)} objects the demos before session 12 tested on (one per "
            "content-weight pair; one object is 5.3 points), all fused weight / content %: "
            + "; ".join(rows) + ".", ""]


def _points_lost(level: ObjectLevel) -> dict[str, float]:
    """Accuracy points the early stop loses against fusing every trial, per property."""
    return {t: round(100 * (level.all_fused[t] - level.stopped[t]), 1) for t in TASKS}


def _stops_early(level: ObjectLevel) -> bool:
    """The issue's early-stop floor on one method: fewer than half the trials recorded per
    object, at most 2 points below fusing them all on every property."""
    return bool(level.mean_behaviors < level.trials_per_object / 2
                and max(_points_lost(level).values()) <= 2.0)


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


STAGE_COLORS = {"simulate": "#805ad5", "extract": "#dd6b20", "train": "#2f855a",
                "replay": "#2b6cb0"}


def plot_timeline(timeline: Sequence[Mapping[str, Any]], path: Path) -> Path:
    """One row per process (this one, then each worker), a bar per unit from its start to its
    end, coloured by stage: where a core sat idle (results.json's ``timeline``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    workers = sorted({int(s["worker"]) for s in timeline})
    fig, ax = plt.subplots(figsize=(10.0, 1.2 + 0.5 * len(workers)), dpi=110)
    for row, worker in enumerate(workers):
        for span in (s for s in timeline if int(s["worker"]) == worker):
            start, end = float(span["start_s"]), float(span["end_s"])
            ax.barh(row, max(end - start, 0.2), left=start, height=0.7, edgecolor="white",
                    linewidth=0.5, color=STAGE_COLORS.get(str(span["stage"]), "gray"))
    ax.set_yticks(range(len(workers)),
                  ["this process" if w == 0 else f"worker {i}" for i, w in enumerate(workers)])
    ax.invert_yaxis()
    ax.set_xlabel("seconds from the start of the demo")
    handles = [matplotlib.patches.Patch(color=c, label=k) for k, c in STAGE_COLORS.items()]
    ax.legend(handles=handles, fontsize=8, ncol=len(handles), loc="upper center",
              bbox_to_anchor=(0.5, 1.35 if len(workers) < 3 else 1.2), frameon=False)
    fig.tight_layout()
    try:
        return save_figure(fig, path)
    finally:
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
