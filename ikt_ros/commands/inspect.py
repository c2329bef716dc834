"""``ikt inspect BAG``: topics, types, counts, rates, duration and problems of a bag.

Exit status: 0 when the bag is healthy, 1 when problems were found (they are listed), 6
(:class:`~ikt_ros.errors.DataLossError`) when the bag is damaged -- without ``--recover`` it is
not read; with ``--recover`` its intact part is reported and every damaged place is listed with
the messages it cost -- and 5 (:class:`~ikt_ros.errors.BagError`) when it cannot be read at all.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from ikt_ros.commands import argtypes as at
from ikt_ros.config import load_profile
from ikt_ros.errors import DataLossError
from ikt_ros.io.inspect import format_report, inspect_bag

PROBLEMS_EXIT = 1
"""Exit status when the bag was read but problems were found."""


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``inspect`` on the ``ikt`` sub-command parsers."""
    parser: argparse.ArgumentParser = subparsers.add_parser(
        "inspect",
        help="report topics, rates and problems of a bag",
        description="Report the topics, types, message counts, rates and duration of a bag "
        "(rosbag2 directory, .mcap, .db3 or ROS 1 .bag) and the problems found in it.",
    )
    parser.add_argument("bag", metavar="BAG", help="rosbag2 directory, .mcap, .db3 or .bag file")
    parser.add_argument("--json", action="store_true", help="print the report as JSON")
    parser.add_argument(
        "--robot", metavar="PROFILE",
        help="also check the topics and nominal rates of this robot profile (e.g. ur5)",
    )
    parser.add_argument(
        "--gap-factor", type=at.real(1.0, 1e6, lo_open=True), default=5.0, metavar="K",
        help="flag gaps longer than K times the median period (default: 5)",
    )
    parser.add_argument(
        "--recover", action="store_true",
        help="read what is intact in a damaged bag (truncated or corrupt MCAP / sqlite3, ROS 1 "
        "bag with a damaged index) and list what was lost (exit 6 if anything was)",
    )
    return parser


def run(args: argparse.Namespace) -> int:
    """Inspect ``args.bag``; print the report; return the exit status."""
    profile = load_profile(args.robot) if args.robot else None
    report = inspect_bag(args.bag, gap_factor=args.gap_factor, profile=profile,
                         recover=args.recover)
    if args.json:
        print(json.dumps(report.to_dict(), indent=2))
    else:
        print(format_report(report))
    if report.data_lost:
        return DataLossError.exit_code
    return 0 if report.healthy else PROBLEMS_EXIT
