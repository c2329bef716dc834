"""``ikt import-upstream``: convert the published discretized features to a dataset store."""

from __future__ import annotations

import argparse
from typing import Any

from ikt_ros.config import load_profile
from ikt_ros.io.outputs import DATASET, claim_folder
from ikt_ros.io.upstream import import_upstream


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register the sub-command."""
    p: argparse.ArgumentParser = sub.add_parser(
        "import-upstream",
        help="convert the paper's published discretized features (safe unpickler)",
        description=(
            "Convert dataset_discretized.bin + dataset_metadata_discretized.bin of the original "
            "paper to an ikt_ros feature dataset. The pickles are read with a restricted "
            "unpickler that accepts plain data only."
        ),
    )
    p.add_argument("dataset", metavar="DATASET_PICKLE", help="dataset_discretized.bin")
    p.add_argument("--metadata", required=True, metavar="META_PICKLE",
                   help="dataset_metadata_discretized.bin")
    p.add_argument("--robot", required=True, help="robot name, also the profile (ur5, baxter)")
    p.add_argument("--profile", default=None,
                   help="robot profile name or YAML path (default: the --robot name)")
    p.add_argument("-o", "--output", required=True, metavar="OUT", help="dataset folder to write")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing dataset folder written by ikt "
                   "(never a folder holding anything else)")
    return p


def run(args: argparse.Namespace) -> int:
    """Import and save; prints a one-line summary."""
    claim_folder(args.output, DATASET, overwrite=args.overwrite)
    profile = load_profile(args.profile or args.robot)
    dataset = import_upstream(args.dataset, args.metadata, args.robot, profile.features)
    dataset.save(args.output)
    contexts = dataset.contexts(args.robot)
    print(
        f"wrote {args.output}: robot {args.robot}, {len(dataset.objects(args.robot))} objects, "
        f"{len(contexts)} contexts"
    )
    return 0
