"""``ikt profile init BAG... -o PROFILE.yaml`` and ``ikt profile check PROFILE [BAG...]``.

Exit status: 0 when the profile is valid (and matches the bags); 1 when ``check`` found
problems (each printed with what to fix); 2 for a schema error of the profile or a bad option
(:class:`~ikt_ros.errors.ConfigError`), 5 for an unreadable bag, 6 for a damaged one (without
``--recover``).
"""

from __future__ import annotations

import argparse
import json
from typing import Any

PROBLEMS_EXIT = 1
"""Exit status of ``ikt profile check`` when the profile does not match the bags."""


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register the sub-command and its two actions."""
    p: argparse.ArgumentParser = sub.add_parser(
        "profile",
        help="write a robot profile from bags, or check one against bags",
        description="Robot profiles for a new robot (docs/your_robot.md): 'init' writes one "
        "from bags you recorded, 'check' validates one (schema, and against bags).",
    )
    actions = p.add_subparsers(dest="action", metavar="ACTION")
    actions.required = True
    init = actions.add_parser(
        "init", help="write a commented robot profile from one or more bags",
        description="Survey the bags (rosbag2 folder, .mcap, .db3 or ROS 1 .bag) and write a "
        "robot profile: topics by type, arm joints (effort varies; the others commented out), "
        "measured rates, audio format, feature settings; every guess commented. The profile is "
        "loaded back before it is kept, then checked against the bags.")
    init.add_argument("bags", nargs="+", metavar="BAG")
    init.add_argument("-o", "--output", required=True, metavar="PROFILE.yaml")
    init.add_argument("--name", help="robot name (default: from the first bag's name)")
    init.add_argument("--overwrite", action="store_true", help="replace an existing file")
    init.add_argument("--recover", action="store_true", help="read damaged bags in part")
    check = actions.add_parser(
        "check", help="validate a profile, and check it against bags",
        description="Load the profile with the project's loader (schema), then check it against "
        "the bags: every topic present with the right type, joints present with effort, rates "
        "within the tolerance. Prints each problem with what to fix.")
    check.add_argument("profile", metavar="PROFILE")
    check.add_argument("bags", nargs="*", metavar="BAG")
    check.add_argument("--rate-tolerance", type=float, default=0.2, metavar="FRACTION",
                       help="accepted relative rate deviation (default 0.2, as ikt inspect)")
    check.add_argument("--recover", action="store_true", help="read damaged bags in part")
    check.add_argument("--json", action="store_true", help="print the result as JSON")
    return p


def run(args: argparse.Namespace) -> int:
    """Run ``init`` or ``check``."""
    from ikt_ros.errors import ConfigError
    from ikt_ros.profiles import check_profile, init_profile

    if args.action == "init":
        result = init_profile(args.bags, args.output, name=args.name,
                              overwrite=args.overwrite, recover=args.recover)
        guess = result.guess
        print(f"wrote {result.path}: robot {result.profile.name}, "
              f"{len(guess.arm_joints)} of {len(guess.joints)} joints taken")
        for key, choice in guess.streams.items():
            print(f"  {key:<12} {choice.topic or '(off)'}  ({choice.reason})")
        print("\n".join(result.check.lines()))
        print(f"next: review the 'guess:' comments, then: ikt record-topics --robot "
              f"{result.path}")
        return 0 if result.check.ok else PROBLEMS_EXIT
    if not 0 < args.rate_tolerance < 1:
        raise ConfigError(f"--rate-tolerance {args.rate_tolerance}: expected 0 < FRACTION < 1")
    checked = check_profile(args.profile, args.bags, rate_tolerance=args.rate_tolerance,
                            recover=args.recover)
    if args.json:
        print(json.dumps(checked.to_dict(), indent=2))
    else:
        print("\n".join(checked.lines()))
    return 0 if checked.ok else PROBLEMS_EXIT
