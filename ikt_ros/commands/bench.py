"""``ikt bench``: time the hot paths, compare them with naive references, check the targets."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ikt_ros.commands import argtypes as at
from ikt_ros.errors import ConfigError
from ikt_ros.io.outputs import claim_file, json_report, write_file_atomic


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register the sub-command."""
    from ikt_ros.bench import MEASUREMENTS
    from ikt_ros.bench.protocol import CONTENT_COUNTS, WEIGHT_COUNTS

    p: argparse.ArgumentParser = sub.add_parser(
        "bench",
        help="measure latency, replay speed, KEMA/EDN fit times, speedup and memory",
        description="Run the benchmark suite (see BENCHMARKS.md): per-trial extraction and "
        "prediction latency on one core, replay speed, KEMA fit time vs samples (exact and "
        "Nystroem) against a dense scipy eig, EDN time vs epochs, parallel sweep speedup, "
        "peak memory of a long stream, and optionally the full property protocol on a "
        "dataset. Prints a PASS/FAIL table; exits 0 unless --check and a target failed.",
    )
    p.add_argument("--quick", action="store_true",
                   help="small sizes (under a minute); the '1h' memory key holds 10 minutes")
    p.add_argument("--json", default=None, metavar="OUT.json", help="write the report here")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    p.add_argument("--check", action="store_true",
                   help="exit with status 1 when a target that was measured failed")
    p.add_argument("--only", default=None, metavar="NAMES",
                   help=f"comma-separated measurements to run: {','.join(MEASUREMENTS)}")
    p.add_argument("--full-protocol", default=None, metavar="DATASET",
                   help="also time the property protocol (both tasks, baseline+KEMA+EDN, "
                   "cross-context) on this dataset, e.g. the imported UR5 features")
    p.add_argument("--protocol-folds", type=at.integer(2, 1000), default=10, metavar="N",
                   help="folds of the protocol (default 10)")
    p.add_argument("--weight-counts", type=at.integer_list(1, 10_000), default=WEIGHT_COUNTS,
                   metavar="LIST",
                   help="object counts of the weight task (default %(default)s)")
    p.add_argument("--content-counts", type=at.integer_list(1, 10_000), default=CONTENT_COUNTS,
                   metavar="LIST",
                   help="object counts of the content task (default %(default)s)")
    p.add_argument("--edn-epochs", type=at.integer(1, 1_000_000), default=1000, metavar="N",
                   help="EDN epochs in the protocol (default 1000)")
    p.add_argument("--source-context", default="shake-force", metavar="B-M",
                   help="protocol source context (default shake-force)")
    p.add_argument("--target-context", default="shake-effort", metavar="B-M",
                   help="protocol target context (default shake-effort)")
    p.add_argument("--jobs", type=at.integer(1, 4096), default=None,
                   help="parallel workers of the sweep and the protocol (default: all cores)")
    p.add_argument("--backend", default="loky", choices=at.BACKENDS,
                   help="joblib backend of the protocol (dask: set IKT_DASK_SCHEDULER)")
    p.add_argument("--seed", type=at.integer(0, 2**32 - 1), default=0)
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def run(args: argparse.Namespace) -> int:
    """Run the selected measurements, print the table, write the JSON."""
    from ikt_ros.bench import MEASUREMENTS
    from ikt_ros.bench.protocol import ProtocolSettings
    from ikt_ros.bench.runner import format_table, run_bench

    only = None
    if args.only is not None:
        only = [m.strip() for m in args.only.split(",") if m.strip()]
        unknown = sorted(set(only) - set(MEASUREMENTS))
        if unknown or not only:
            raise ConfigError(f"--only {args.only!r}: expected names from "
                              f"{', '.join(MEASUREMENTS)}")
        if "protocol" in only and args.full_protocol is None:
            raise ConfigError("--only protocol needs --full-protocol DATASET")
    if args.json:
        claim_file(args.json, overwrite=args.overwrite, flag="--json")
    if args.full_protocol is not None and not Path(args.full_protocol).is_dir():
        raise ConfigError(f"--full-protocol {args.full_protocol}: not a dataset folder")
    settings = ProtocolSettings(
        folds=args.protocol_folds, weight_counts=tuple(args.weight_counts),
        content_counts=tuple(args.content_counts), edn_epochs=args.edn_epochs,
        source_context=args.source_context, target_context=args.target_context,
        seed=args.seed, jobs=args.jobs, backend=args.backend,
    )
    report = run_bench(quick=args.quick, only=only, protocol_dataset=args.full_protocol,
                       protocol_settings=settings, seed=args.seed,
                       progress=not args.no_progress)
    print(format_table(report))
    if args.json:
        out = Path(args.json)
        out.parent.mkdir(parents=True, exist_ok=True)
        write_file_atomic(out, json_report(report, reason="not measured"))
        print(f"report: {out}")
    if args.check and not report["all_targets_pass"]:
        failed = [k for k, t in report["targets"].items() if t["status"] == "FAIL"]
        print(f"ikt bench: targets failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0
