"""``ikt demo``: the README's main job on the embedded synthetic two-robot world."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ikt_ros.commands import argtypes as at


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register the sub-command."""
    p: argparse.ArgumentParser = sub.add_parser(
        "demo",
        help="simulate Baxter + UR5, extract, train baseline/KEMA/EDN/gated, replay novel objects",
        description="End to end on simulated robots: a Baxter source that explored every "
        "object, a UR5 target that explored a few; bundles are trained and a UR5 session on "
        "novel objects is replayed through the ROS nodes (offline host). Prints the accuracy "
        "table and writes a report folder.",
    )
    p.add_argument("--quick", action="store_true",
                   help="3 behaviors, 3 trials, about 40 source objects (about 2 minutes)")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="report folder (default out/demo-<time>)")
    p.add_argument("--target-objects", type=at.integer(2, 95), default=None, metavar="N",
                   help="objects the UR5 target explored (default 10, quick 8)")
    p.add_argument("--seed", type=at.integer(0, 2**32 - 1), default=0)
    p.add_argument("--jobs", type=at.integer(1, 256), default=None, metavar="N",
                   help="worker processes for simulating, extracting and training (default: "
                   "one per core; the results do not depend on it)")
    edn = p.add_mutually_exclusive_group()
    edn.add_argument("--paper-edn", dest="fast_edn", action="store_false",
                     help="train the EDNs the paper's 1000 epochs at lr 1e-4 instead of the "
                     "default 300 at 3e-4: about 3.5x the EDN CPU (about 290 s more on two "
                     "slow cores), EDN accuracy not always the same (docs/results.md, "
                     "section 3; the quick demo always trains 300 at 1e-4)")
    edn.add_argument("--fast-edn", dest="fast_edn", action="store_true",
                     help="the default: 300 epochs at lr 3e-4 (kept for scripts of round 7)")
    p.set_defaults(fast_edn=True)
    p.add_argument("--no-progress", action="store_true")
    return p


def run(args: argparse.Namespace) -> int:
    """Run the demo and print the table."""
    from ikt_ros.demo import default_out, run_demo

    out = Path(args.out) if args.out else default_out()
    result = run_demo(out, quick=args.quick, seed=args.seed, n_target=args.target_objects,
                      progress=not args.no_progress, jobs=args.jobs,
                      fast_edn=args.fast_edn)
    print()
    print(f"Accuracy on {len(result.plan.novel_objects)} novel objects "
          f"(UR5 target explored {len(result.plan.target_objects)}; per trial):")
    print(result.table())
    if result.objects:
        print(f"\nObject-level (all {result.plan.novel_trials * len(result.plan.behaviors)} "
              "trials fused; early stop: following the plan, trials done until it says "
              "done):")
        print(result.object_table())
    print(f"\nreport: {out / 'report.md'} ({result.timings_s['total']:.0f} s in all)")
    return 0
