"""``ikt record-topics --robot PROFILE``: the ``ros2 bag record`` line a profile needs.

Prints the command (exactly the profile's topics, MCAP storage) and writes the QoS override
file it names (best effort for the sensor streams; see :mod:`ikt_ros.profiles.record`). Exit 0;
2 for a bad profile or an override file that exists with other content (without
``--overwrite``).
"""

from __future__ import annotations

import argparse
import json
import shlex
from pathlib import Path
from typing import Any


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register the sub-command."""
    p: argparse.ArgumentParser = sub.add_parser(
        "record-topics",
        help="print the ros2 bag record command line for a robot profile",
        description="Print the 'ros2 bag record' command that records exactly the topics the "
        "robot profile needs, and write the QoS override file it uses (sensor topics best "
        "effort, so that a recording is never missing a stream).",
    )
    p.add_argument("--robot", required=True, metavar="PROFILE",
                   help="robot profile: a name or a YAML path")
    p.add_argument("-o", "--output", metavar="BAG", help="bag name for ros2 bag record -o")
    p.add_argument("--qos-file", metavar="FILE",
                   help="QoS override file to write (default: <robot>_record_qos.yaml)")
    p.add_argument("--storage", default="mcap", choices=("mcap", "sqlite3"))
    p.add_argument("--overwrite", action="store_true",
                   help="replace a QoS file that exists with other content")
    p.add_argument("--json", action="store_true",
                   help="print topics, QoS overrides and the command as JSON")
    return p


def run(args: argparse.Namespace) -> int:
    """Write the QoS file and print the command."""
    from ikt_ros.config import load_profile
    from ikt_ros.errors import ConfigError
    from ikt_ros.profiles.record import record_plan

    profile = load_profile(args.robot)
    plan = record_plan(profile)
    if not plan.topics:
        raise ConfigError(f"{profile.source}: every topic is off: nothing to record")
    qos_file = Path(args.qos_file or f"{profile.name}_record_qos.yaml")
    text = plan.qos_yaml()
    if plan.qos_overrides:
        if qos_file.exists() and not args.overwrite and qos_file.read_text("utf-8") != text:
            raise ConfigError(f"--qos-file {qos_file}: exists with other content; not "
                              "overwriting (use --overwrite)")
        qos_file.write_text(text, encoding="utf-8")
    command = plan.command(args.output, str(qos_file), args.storage)
    if args.json:
        print(json.dumps({"robot": plan.robot, "topics": plan.topics,
                          "qos_overrides": plan.qos_overrides,
                          "qos_file": str(qos_file) if plan.qos_overrides else None,
                          "command": command}, indent=2))
        return 0
    listed = ", ".join(f"{k} {t}" for k, t in plan.topics.items())
    print(f"# robot {plan.robot} ({profile.source}): {listed}")
    if plan.qos_overrides:
        print(f"# wrote {qos_file}: best effort for {', '.join(plan.qos_overrides)}")
    print(shlex.join(command))
    return 0
