"""``ikt evaluate``: the paper's protocols on feature datasets, with JSON report and plot."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ikt_ros.commands import argtypes as at
from ikt_ros.errors import ConfigError
from ikt_ros.limits import MAX_AUGMENT


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register the sub-command."""
    p: argparse.ArgumentParser = sub.add_parser(
        "evaluate",
        help="run the property or identity protocol and write a JSON report (+ plot)",
        description="Evaluate target-only recognition and transfer (KEMA, EDN) with the "
        "paper's protocols. See README, 'Evaluation report'.",
    )
    p.add_argument("--target", required=True, metavar="DATASET", help="target robot's dataset")
    p.add_argument("--target-robot", default=None, help="robot in the target dataset")
    p.add_argument("--source", default=None, metavar="DATASET", action="append",
                   help="source robot's dataset; repeat for several source robots, pooled in "
                   "one KEMA space (docs/simulator.md, two sources)")
    p.add_argument("--source-robot", default=None, action="append",
                   help="robot in a source dataset (once, or once per --source)")
    p.add_argument("--task", required=True, choices=("weight", "content", "object"))
    p.add_argument("--protocol", default="property", choices=("property", "identity", "anytime"),
                   help="property, identity, or anytime (object-level belief after 1..B "
                   "behaviors, early stopping, calibration; README 'Anytime report')")
    p.add_argument("--statistics", default="auto", choices=("auto", "target", "both"),
                   help="anytime: the belief's context statistics: target (its own), both "
                   "(also borrowed from --source, reported under 'borrowed'), auto (both "
                   "when --source is given)")
    p.add_argument("--methods", type=at.choice_list(("baseline", "kema", "edn", "gated")),
                   default=["baseline"],
                   help="comma-separated: baseline,kema,edn,gated (default baseline)")
    p.add_argument("--gate-methods", type=at.choice_list(("baseline", "kema", "edn")),
                   default=["baseline", "kema"],
                   help="candidates the gated method weighs per context (comma-separated "
                   "among baseline,kema,edn; default baseline,kema)")
    p.add_argument("--classifier", default="default", choices=("default", "upstream"))
    p.add_argument("--correspondence", type=at.choice_list(("object", "property")),
                   default=["object"],
                   help="object and/or property (comma-separated; transfer methods)")
    p.add_argument("--source-context", default=None, metavar="B-M[,B-M...]", action="append",
                   help="source context(s) for --target-context; several, comma-separated, "
                   "are pooled: KEMA aligns them all with the target, EDN trains one network "
                   "per source context; with several --source: once for all, or once per "
                   "--source in the same order")
    p.add_argument("--target-context", default=None, metavar="B-M")
    p.add_argument("--source-sees-test-objects", action="store_true",
                   help="let the source robot's data of the target's test objects be used "
                   "(the original paper's setting; reported separately)")
    p.add_argument("--counts", type=at.integer_list(1, 10_000), default=None,
                   help="object counts (property) or trial counts (identity); default: paper's")
    p.add_argument("--folds", default=None, metavar="FOLDS.json", help="object folds to use")
    p.add_argument("--repeats", type=at.integer(1, 1000), default=10,
                   help="number of seeded folds/repetitions")
    p.add_argument("--augment", type=at.integer(0, MAX_AUGMENT), default=0,
                   help="Gaussian trials added per training object (paper: 5; default 0)")
    p.add_argument("--kema", dest="kema_preset", default="scaled", choices=("scaled", "paper"),
                   help="KEMA configuration: scaled (default: standardised inputs, 10 "
                   "components) or paper (raw inputs, up to 100 components)")
    p.add_argument("--edn-epochs", type=at.integer(1, 1_000_000), default=1000)
    p.add_argument("--device", default="cpu", choices=("cpu", "cuda", "auto"),
                   help="torch device for EDN: cpu, cuda or auto")
    p.add_argument("--seed", type=at.integer(0, 2**32 - 1), default=0)
    p.add_argument("--jobs", type=at.integer(1, 4096), default=None,
                   help="parallel workers (default: all cores; with dask all worker threads)")
    p.add_argument("--backend", default="loky", choices=at.BACKENDS,
                   help="joblib backend: loky, threading, sequential, dask, ray, ...")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="Dask scheduler for --backend dask, e.g. tcp://host:8786 (default: "
                   "$IKT_DASK_SCHEDULER, else $DASK_SCHEDULER_ADDRESS, else a local cluster)")
    p.add_argument("--json", required=True, metavar="OUT.json", help="report to write")
    p.add_argument("--plot", default=None, metavar="OUT.png", help="figure to write")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing --json / --plot files")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def run(args: argparse.Namespace) -> int:
    """Load data, build folds, run the protocol, write JSON (+ plot), print a summary table."""
    from ikt_ros.dataset import FeatureDataset
    from ikt_ros.errors import OutputError
    from ikt_ros.evaluation.anytime import run_anytime_protocol
    from ikt_ros.evaluation.anytime_plots import plot_anytime, print_anytime
    from ikt_ros.evaluation.backends import backend_session
    from ikt_ros.evaluation.folds import load_folds, make_folds
    from ikt_ros.evaluation.identity import IDENTITY_COUNTS, run_identity_protocol
    from ikt_ros.evaluation.plots import plot_report
    from ikt_ros.evaluation.property import PROPERTY_COUNTS, run_property_protocol
    from ikt_ros.evaluation.runner import default_jobs
    from ikt_ros.evaluation.setup import EvalSetup
    from ikt_ros.io.outputs import check_plot_suffix, claim_file, json_report, write_file_atomic
    from ikt_ros.sources import check_source_classes, resolve_sources

    if all(m == "baseline" for m in args.methods) and (
            args.protocol != "anytime" or args.statistics == "target"):
        # The anytime protocol reads --source for the borrowed belief statistics.
        at.refuse_unused(args, {"source": "--source", "source_robot": "--source-robot"},
                         "by --methods baseline (it uses the target only)")
    claim_file(args.json, overwrite=args.overwrite, flag="--json")
    if args.plot:
        claim_file(check_plot_suffix(args.plot), overwrite=args.overwrite, flag="--plot")
        if args.protocol == "anytime":
            from ikt_ros.evaluation.anytime_plots import reliability_path

            claim_file(reliability_path(Path(args.plot)), overwrite=args.overwrite,
                       flag="--plot (reliability)")
    target = FeatureDataset.load(args.target)
    target_robot = args.target_robot or target.single_robot()
    sources = resolve_sources(target, target_robot, args.source, args.source_robot,
                              args.source_context, args.target_context)
    source, source_robot, pairs = sources.dataset, sources.robot, sources.pairs
    if any(m != "baseline" for m in args.methods):
        check_source_classes(sources, args.task, target.objects(target_robot))
    source_manifest = tuple(sources.manifest(None))
    # dask: -1 = every thread of the cluster's workers, not this machine's core count
    jobs = args.jobs or (-1 if args.backend == "dask" else default_jobs())
    reports = []
    methods = tuple(args.methods)
    correspondences = args.correspondence if any(m != "baseline" for m in methods) else ["object"]
    def object_folds(objects: list[str]) -> list[Any]:
        """The protocol's folds over the target's objects: ``--folds`` or seeded, balanced."""
        if args.task == "object":
            raise ConfigError(f"the {args.protocol} protocol needs --task weight or content")
        return (load_folds(args.folds, objects) if args.folds else
                make_folds(objects, args.task, n_folds=args.repeats, seed=args.seed))

    with backend_session(args.backend, args.scheduler):
        for correspondence in correspondences:
            setup = EvalSetup(
                target=target, target_robot=target_robot, task=args.task, pairs=pairs,
                classifier=args.classifier, augment=args.augment, seed=args.seed,
                source=source, source_robot=source_robot, correspondence=correspondence,
                source_sees_test_objects=args.source_sees_test_objects,
                edn_epochs=args.edn_epochs, device=args.device,
                torch_threads=1 if jobs != 1 else 0, kema_preset=args.kema_preset,
                gate_methods=tuple(args.gate_methods),
                sources=source_manifest if len(sources.infos) > 1 else (),
            )
            if args.protocol == "anytime":
                folds = object_folds(target.objects(target_robot))
                counts = args.counts or [min(len(f.train) for f in folds)]
                if args.statistics == "both" and source is None:
                    raise ConfigError("--statistics both needs --source DATASET")
                borrow = source is not None if args.statistics == "auto" else (
                    args.statistics == "both")
                report = run_anytime_protocol(setup, methods, folds, counts, borrow=borrow,
                                              jobs=jobs, backend=args.backend,
                                              progress=not args.quiet)
            elif args.protocol == "property":
                folds = object_folds(target.objects(target_robot))
                counts = args.counts or list(PROPERTY_COUNTS[args.task])
                report = run_property_protocol(setup, methods, folds, counts, jobs=jobs,
                                               backend=args.backend, progress=not args.quiet)
            else:
                counts = args.counts or list(IDENTITY_COUNTS)
                report = run_identity_protocol(setup, methods, counts, repeats=args.repeats,
                                               jobs=jobs, backend=args.backend,
                                               progress=not args.quiet)
            reports.append(report)
    document = reports[0] if len(reports) == 1 else {
        "task": args.task, "protocol": args.protocol, "kema": args.kema_preset,
        "by_correspondence": {r["correspondence"]: r for r in reports},
    }
    # Which data the numbers came from, for every protocol: a report is reproducible from its
    # seed only on the same datasets, and a path alone does not say that.
    document["datasets"] = {
        "target": {"robot": target_robot, "dataset": str(args.target),
                   "dataset_sha256": target.arrays_sha256,
                   "feature_config_hash": target.feature_config(target_robot).config_hash()},
        "sources": list(source_manifest),
    }
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_file_atomic(out, json_report(
        document, reason="no repetition produced a value (e.g. no test trial for a count)"))
    for report in reports:
        if report["protocol"] == "anytime":
            print_anytime(report)
            if args.plot:
                for written in plot_anytime(report, Path(args.plot)):
                    print(f"plot: {written}")
            continue
        print_table(report)
        if args.plot:
            plot_path = Path(args.plot)
            if len(reports) > 1:
                plot_path = plot_path.with_name(
                    f"{plot_path.stem}-{report['correspondence']}{plot_path.suffix}")
            try:
                plot_report(report, plot_path)
            except OutputError as err:
                raise OutputError(f"{err} (the report {out} is written)") from err
            print(f"plot: {plot_path}")
    print(f"report: {out}")
    return 0


def print_table(report: dict[str, Any]) -> None:
    """Mean accuracy per count and method, A_all and mDA, as a plain-text table."""
    methods = list(report["methods"])
    # a gated run also shows its candidates, scored on the same rows (``gated:kema``)
    columns: list[tuple[str, str | None]] = [(m, None) for m in methods]
    if "gated" in report["methods"]:
        first = next(iter(report["methods"]["gated"].values()))
        columns += [("gated", c) for c in first.get("components", {})]
    unit = "trials" if report["protocol"] == "identity" else "objects"
    head = f"{unit:>8} " + " ".join(f"{m if c is None else m + ':' + c:>16}" for m, c in columns)
    print(f"{report['task']} ({report['protocol']}, {report['classifier']} classifier, "
          f"{report['correspondence']} correspondence) {', '.join(report['pairs'][:3])}"
          f"{' ...' if len(report['pairs']) > 3 else ''}")
    print(head)
    for c in report["counts"]:
        cells = []
        for m, comp in columns:
            e = report["methods"][m][str(c)]
            if comp is not None:
                e = e["components"][comp]
            cells.append(f"{e['mean']:7.1f} +- {e['std']:5.1f}")
        print(f"{c:>8} " + " ".join(f"{x:>16}" for x in cells))
    a = report["a_all"]
    print(f"A_all {a['mean']:.1f} +- {a['std']:.1f}; mDA "
          + ", ".join(f"{m} {v:.1f}" for m, v in report["mDA"].items())
          + f"; {report['elapsed_s']:.0f} s")
