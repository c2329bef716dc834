"""``ikt train``: train a target model (baseline, KEMA or EDN) and write a model bundle."""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

from ikt_ros.commands import argtypes as at
from ikt_ros.errors import ConfigError
from ikt_ros.files import read_bounded
from ikt_ros.limits import MAX_AUGMENT, MAX_TABLE_BYTES


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register the sub-command."""
    p: argparse.ArgumentParser = sub.add_parser(
        "train",
        help="train projections + target recognisers and write a model bundle",
        description="Train the target robot's recognisers for every shared context (or the "
        "given pair), with knowledge transferred from the source robot, and write a bundle "
        "that transfer_node and 'ikt predict' load.",
    )
    p.add_argument("--target", required=True, metavar="DS", help="target robot's dataset")
    p.add_argument("--target-robot", default=None)
    p.add_argument("--source", default=None, metavar="DS", action="append",
                   help="source robot's dataset (needed for kema and edn); repeat for several "
                   "source robots, pooled in one KEMA space (docs/simulator.md, two sources)")
    p.add_argument("--source-robot", default=None, action="append",
                   help="robot in a source dataset (once, or once per --source)")
    p.add_argument("--method", required=True, choices=("baseline", "kema", "edn", "gated"))
    p.add_argument("--gate-methods", default="baseline,kema",
                   help="gated: candidates weighed per context, comma-separated among "
                   "baseline,kema,edn (default baseline,kema)")
    p.add_argument("--correspondence", default="object", choices=("object", "property"))
    p.add_argument("--task", default="weight,content",
                   help="comma-separated tasks: weight, content, object (default weight,content)")
    p.add_argument("--source-context", default=None, metavar="B-M[,B-M...]", action="append",
                   help="source context(s) for --target-context; several, comma-separated, "
                   "are pooled: KEMA aligns them all with the target, EDN trains one network "
                   "per source context; with several --source: once for all, or once per "
                   "--source in the same order")
    p.add_argument("--target-context", default=None, metavar="B-M")
    p.add_argument("--target-objects", default=None, metavar="N|FILE",
                   help="objects the target explored: the first N of a seeded balanced order, "
                   "or a file with one object name per line (default: all)")
    p.add_argument("--classifier", default="default", choices=("default", "upstream"))
    p.add_argument("--augment", type=at.integer(0, MAX_AUGMENT), default=0,
                   help="Gaussian trials per object (paper: 5)")
    p.add_argument("--kema", dest="kema_preset", default="scaled", choices=("scaled", "paper"),
                   help="KEMA configuration (see 'ikt evaluate --help')")
    p.add_argument("--edn-epochs", type=at.integer(1, 1_000_000), default=1000)
    p.add_argument("--edn-patience", type=at.integer(0, 1_000_000), default=0, metavar="N",
                   help="EDN early stopping: steps without a better loss on held-out target "
                   "objects (0: the fixed --edn-epochs; recorded in the manifest; it cost "
                   "accuracy in the simulated demo, docs/results.md)")
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda", "auto"))
    p.add_argument("--seed", type=at.integer(0, 2**32 - 1), default=0)
    p.add_argument("--belief-statistics", default="auto", choices=("auto", "target", "source"),
                   help="context statistics of the object belief stored in the bundle: the "
                   "target's own out-of-fold evidence, or the source robot's alone (needs "
                   "--source); auto: when --source is given and the target explored fewer "
                   "than 20 objects, the source's as a prior its own held-out objects can "
                   "overrule (own, blend or source, per property; docs/belief.md)")
    p.add_argument("-o", "--output", required=True, metavar="BUNDLE",
                   help="bundle folder to write (must not exist, or be empty)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing bundle folder written by ikt "
                   "(never a folder holding anything else)")
    return p


_SOURCE_FLAGS = {"source": "--source", "source_robot": "--source-robot",
                 "source_context": "--source-context"}


def resolve_target_objects(
    spec: str | None, objects: list[str], task: str, seed: int
) -> list[str]:
    """All objects, the first N of a balanced seeded order, or the names listed in a file."""
    import numpy as np

    from ikt_ros.evaluation.folds import balanced_order

    if spec is None:
        return objects
    if spec.isdigit():
        n = int(spec)
        if not 1 <= n <= len(objects):
            raise ConfigError(f"--target-objects {n}: the target has {len(objects)} objects")
        return balanced_order(objects, task, np.random.default_rng(seed))[:n]
    path = Path(spec)
    try:
        text = read_bounded(path, MAX_TABLE_BYTES, error=ConfigError, what="object list")
        names = [ln.strip() for ln in text.decode("utf-8").splitlines()]
    except (ConfigError, UnicodeDecodeError) as err:
        raise ConfigError(f"--target-objects {spec}: not a number and not a readable text "
                          f"file ({err})") from err
    names = [n for n in names if n and not n.startswith("#")]
    unknown = sorted(set(names) - set(objects))
    if unknown:
        raise ConfigError(f"{path}: objects not in the target dataset: {', '.join(unknown[:8])}")
    if not names:
        raise ConfigError(f"{path}: no object names")
    return names


def run(args: argparse.Namespace) -> int:
    """Train every task and write the bundle."""
    from ikt_ros.belief.learn import BORROW_BELOW
    from ikt_ros.belief.source import source_tables
    from ikt_ros.bundle import build_bundle
    from ikt_ros.catalogue import check_task
    from ikt_ros.dataset import FeatureDataset
    from ikt_ros.gating.support import support_notes
    from ikt_ros.io.outputs import BUNDLE, claim_folder
    from ikt_ros.sources import check_source_classes, resolve_sources
    from ikt_ros.transfer import TransferOptions, available_source_objects, train_transfer

    tasks = [check_task(t.strip()) for t in args.task.split(",") if t.strip()]
    if not tasks:
        raise ConfigError("--task: give at least one task")
    if args.method == "baseline" and args.belief_statistics == "target":
        # A baseline's recognisers never see the source; only a borrowed belief reads it.
        at.refuse_unused(args, _SOURCE_FLAGS, "by --method baseline with --belief-statistics "
                         "target (it trains on the target only)")
    claim_folder(args.output, BUNDLE, overwrite=args.overwrite)
    target = FeatureDataset.load(args.target)
    target_robot = args.target_robot or target.single_robot()
    sources = resolve_sources(target, target_robot, args.source, args.source_robot,
                              args.source_context, args.target_context)
    source, source_robot, pairs = sources.dataset, sources.robot, sources.pairs
    gate_methods = tuple(m.strip() for m in args.gate_methods.split(",") if m.strip())
    needs_source = args.method not in ("baseline", "gated") or (
        args.method == "gated" and gate_methods != ("baseline",))
    if needs_source and source is None:
        raise ConfigError(f"--method {args.method} needs --source DATASET")
    if source is not None and args.method != "baseline" and args.source_context is None:
        from ikt_ros.transfer import context_notes

        for info in sources.infos:
            for note in context_notes(target.contexts(target_robot),
                                      source.contexts(info.robot)):
                print(f"note: {info.robot}: {note}" if len(sources.infos) > 1 else
                      f"note: {note}")
    objects = resolve_target_objects(args.target_objects, target.objects(target_robot),
                                     tasks[0], args.seed)
    for task in tasks:
        check_source_classes(sources, task, objects)
    source_objects = (available_source_objects(source, source_robot, pairs)
                      if source is not None else [])
    models = {}
    cache: dict[tuple[Any, ...], Any] = {}
    for task in tasks:
        options = TransferOptions(
            method=args.method, task=task, correspondence=args.correspondence,
            classifier=args.classifier, augment=args.augment, seed=args.seed,
            edn_epochs=args.edn_epochs, device=args.device, kema_preset=args.kema_preset,
            gate_methods=gate_methods,
            edn_params={"patience": args.edn_patience} if args.edn_patience else {},
        )
        print(f"training {args.method} for {task}: {len(objects)} target objects, "
              f"{len(pairs)} context pair(s)")
        models[task] = train_transfer(
            options, target, target_robot, objects, pairs,
            source=source, source_robot=source_robot, source_objects=source_objects,
            projection_cache=cache,
        )
    statistics = args.belief_statistics
    if statistics == "source" and source is None:
        raise ConfigError("--belief-statistics source needs --source DATASET")
    if statistics == "auto":
        statistics = "source" if source is not None and len(objects) < BORROW_BELOW else "target"
    borrowed = None
    if statistics == "source" and source is not None and source_robot is not None:
        print(f"object belief: borrowing {source_robot}'s context statistics "
              f"({len(source_objects)} source objects)")
        borrowed = source_tables(source, source_robot, pairs, source_objects, tasks,
                                 classifier=args.classifier, seed=args.seed)
    bundle = build_bundle(
        models, target_robot=target_robot, target_config=target.feature_config(target_robot),
        source_robot=sources.label,
        source_config=source.feature_config(source_robot) if source and source_robot else None,
        target_objects=objects, source_tables=borrowed,
        sources=sources.manifest(source_objects) if source is not None else None,
        source_masses=(math.inf,) if args.belief_statistics == "source" else None,
    )
    path = bundle.save(args.output)
    explored = set(objects)
    unexplored = [o for o in source_objects if o not in explored]
    for note in support_notes(bundle.manifest, unexplored):
        print(f"note: {note}")
    plan = bundle.manifest["belief"]["plan"]
    print(f"wrote bundle {path} ({', '.join(tasks)}; feature config "
          f"{bundle.feature_config_hash[:12]}; belief: {bundle.manifest['belief']['statistics']} "
          f"statistics, order {' '.join(plan['order'])})")
    return 0
