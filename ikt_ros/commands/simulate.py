"""``ikt simulate``: a synthetic exploration session of one robot, written as a rosbag2 bag."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from ikt_ros.commands import argtypes as at
from ikt_ros.errors import ConfigError
from ikt_ros.io.outputs import staged_path
from ikt_ros.limits import MAX_TRIALS
from ikt_ros.records import BEHAVIORS
from ikt_ros.sim.bag import write_bag
from ikt_ros.sim.behaviors import check_behaviors
from ikt_ros.sim.robots import sim_robot
from ikt_ros.sim.session import (
    SimSegment,
    count_trials,
    read_object_list,
    select_objects,
    simulate,
)

STORAGES = ("mcap", "sqlite3")


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register the sub-command."""
    p: argparse.ArgumentParser = sub.add_parser(
        "simulate",
        help="simulate a robot exploring objects and write its raw sensor streams to a bag",
        description=(
            "Simulate Baxter, UR5 or Fetch performing the 7 interactive behaviors on catalogue "
            "objects and write JointState, WrenchStamped, AudioDataStamped (+ AudioInfo) and "
            "BehaviorEvent messages to a rosbag2 bag (see docs/simulator.md)."
        ),
    )
    p.add_argument("--robot", required=True,
                   help="robot profile: baxter, ur5, fetch or a YAML path")
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--objects",
        default="all",
        metavar="N|all",
        help="a seeded, class-balanced subset of N catalogue objects (default: all 95)",
    )
    group.add_argument(
        "--object-list",
        metavar="FILE",
        help="simulate the objects named in FILE (one 'color-content-weight' per line)",
    )
    p.add_argument("--trials", type=at.integer(1, MAX_TRIALS), default=5,
                   help="trials per object and behavior (5)")
    p.add_argument(
        "--behaviors",
        nargs="+",
        default=list(BEHAVIORS),
        metavar="B",
        help=f"behaviors to perform (default: all of {' '.join(BEHAVIORS)})",
    )
    p.add_argument("--seed", type=at.integer(0, 2**32 - 1), default=0,
                   help="random seed (same seed, same bag)")
    p.add_argument(
        "--world-seed",
        type=at.integer(0, 2**32 - 1),
        default=0,
        help="seed of the objects' physical variation; keep it equal across robots and sessions "
        "so they explore the same objects (default 0)",
    )
    p.add_argument("--unlabeled", action="store_true",
                   help="leave BehaviorEvent.object_label empty (events keep the instance key "
                        "object_id obj-<n>)")
    p.add_argument("--storage", default="mcap", help="bag storage: mcap (default) or sqlite3")
    p.add_argument(
        "--no-compress",
        action="store_true",
        help="write MCAP chunks uncompressed (about 2.3x larger)",
    )
    p.add_argument("-o", "--output", required=True, metavar="BAG", help="bag folder to create")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def run(args: argparse.Namespace) -> int:
    """Simulate and write the bag; prints a one-screen summary."""
    if args.storage not in STORAGES:
        raise ConfigError(f"--storage {args.storage!r}: expected one of {', '.join(STORAGES)}")
    behaviors = check_behaviors(list(args.behaviors))
    output = Path(args.output)
    if output.exists():
        raise ConfigError(f"-o {output}: exists already; not overwriting")
    robot = sim_robot(args.robot)
    if args.object_list:
        objects = read_object_list(args.object_list)
    else:
        objects = select_objects(args.objects, args.seed)
    total = count_trials(objects, behaviors, args.trials)

    from tqdm import tqdm

    started = time.perf_counter()
    with tqdm(
        total=total, unit="trial", desc=f"simulate {robot.name}", disable=args.no_progress
    ) as bar:

        def advance(_segment: SimSegment) -> None:
            bar.update(1)

        with staged_path(output, flag="-o") as staged:  # no half-written bag on Ctrl-C
            summary = write_bag(
                staged,
                robot.profile,
                simulate(
                    robot, objects, behaviors, args.trials, args.seed,
                    world_seed=args.world_seed, labeled=not args.unlabeled,
                ),
                storage=args.storage,
                compress=not args.no_compress,
                on_segment=advance,
            )
    elapsed = time.perf_counter() - started
    print(
        f"{output}: {summary.storage}, {robot.name}, {len(objects)} objects x "
        f"{len(behaviors)} behaviors x {args.trials} trials = {summary.trials} trials, "
        f"{summary.duration_s:.1f} s of sensor time, {summary.size_bytes / 1e6:.1f} MB, "
        f"written in {elapsed:.1f} s"
    )
    for topic, count in sorted(summary.counts.items()):
        print(f"  {topic:<40} {count:>9} messages")
    sys.stdout.flush()
    return 0
