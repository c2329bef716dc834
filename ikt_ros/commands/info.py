"""``ikt info``: what a feature dataset holds."""

from __future__ import annotations

import argparse
import json
from typing import Any

from ikt_ros.dataset import FeatureDataset


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register the sub-command."""
    p: argparse.ArgumentParser = sub.add_parser(
        "info", help="robots, contexts, dimensions, objects and trials of a dataset"
    )
    p.add_argument("dataset", metavar="DATASET", help="dataset folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    return p


def run(args: argparse.Namespace) -> int:
    """Print the summary (table or JSON)."""
    summary = FeatureDataset.load(args.dataset).summary()
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"dataset {args.dataset} (arrays sha256 {summary['arrays_sha256'] or 'not saved'})")
    for robot, info in summary["per_robot"].items():
        print(f"robot {robot}: {info['objects']} objects in all contexts, "
              f"feature config {info['feature_config_hash'][:12]}")
        print(f"  {'context':<16}{'dim':>5}{'objects':>9}{'trials':>8}{'trials/object':>15}")
        for key, c in info["contexts"].items():
            tpo = c["trials_per_object"]
            span = str(tpo["min"]) if tpo["min"] == tpo["max"] else f"{tpo['min']}-{tpo['max']}"
            print(f"  {key:<16}{c['dim']:>5}{c['objects']:>9}{c['trials']:>8}{span:>15}")
    return 0
