"""``ikt extract BAG... --robot PROFILE -o DATASET``: bags -> feature dataset store.

Exit status: 0 when at least one trial was extracted and the dataset written (anything skipped
is printed as a warning); :data:`NOTHING_EXTRACTED_EXIT` (1) when no trial was extracted (nothing
is written); with ``--strict`` also 1 when anything was skipped or failed (the dataset is still
written). ``--recover`` reads damaged bags in part: the dataset is written from their intact
part, every damaged place is printed with the messages it cost, and the exit status is 6 (data
lost). Errors exit with their :class:`~ikt_ros.errors.IktError` code: 2 bad option or profile,
3 duplicate trial, 5 unreadable bag or missing topic, 6 damaged bag (without ``--recover``), 8
bad trial table.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from ikt_ros.commands import argtypes as at
from ikt_ros.config import load_profile
from ikt_ros.errors import ConfigError, DataLossError
from ikt_ros.extract import DEFAULT_REORDER_WINDOW_S, extract_bags
from ikt_ros.extract_stream import STREAM_KEYS
from ikt_ros.io.outputs import DATASET, claim_folder
from ikt_ros.limits import MAX_TRIAL_S

NOTHING_EXTRACTED_EXIT = 1
"""Exit status when no trial was extracted (or, with ``--strict``, anything was skipped)."""

_TOPIC_FLAGS = {key: f"--{key.replace('_', '-')}-topic" for key in STREAM_KEYS}


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register the sub-command."""
    p: argparse.ArgumentParser = sub.add_parser(
        "extract",
        help="cut bags into trials and write their features as a dataset",
        description=(
            "Read JointState (effort), WrenchStamped (force) and AudioDataStamped (+ AudioInfo) "
            "from bags (rosbag2 directory, .mcap, .db3 or ROS 1 .bag), cut them into trials at "
            "behavior events (or the rows of a trial table), compute every trial's features and "
            "write the feature dataset store (see docs/extraction.md)."
        ),
    )
    p.add_argument("bags", nargs="+", metavar="BAG", help="bags to read, in order")
    p.add_argument("--robot", required=True, metavar="PROFILE",
                   help="robot profile: baxter, ur5, fetch or a YAML path")
    p.add_argument("--trials", metavar="TABLE.csv",
                   help="trial table (start_s,end_s,behavior,object,trial); replaces bag events")
    p.add_argument("--topic-map", action="append", default=[], metavar="KEY=TOPIC",
                   help=f"topic override (repeatable), KEY one of {', '.join(STREAM_KEYS)}; "
                        "an empty TOPIC turns the stream off")
    for key, flag in _TOPIC_FLAGS.items():
        p.add_argument(flag, dest=f"topic_{key}", metavar="TOPIC",
                       help=f"read {key} from TOPIC (same as --topic-map {key}=TOPIC)")
    p.add_argument("--on-duplicate", choices=("error", "keep-first"), default="error",
                   help="a trial seen twice: fail (default) or keep the first")
    p.add_argument("--reorder-window", type=at.real(0.0, 60.0), default=DEFAULT_REORDER_WINDOW_S,
                   metavar="S", help="tolerated stamp disorder in seconds "
                                     f"(default {DEFAULT_REORDER_WINDOW_S:g})")
    p.add_argument("--max-trial-s", type=at.real(0.0, MAX_TRIAL_S, lo_open=True), metavar="S",
                   help="longest accepted trial (default: the profile's max_trial_s)")
    p.add_argument("-o", "--output", required=True, metavar="DATASET",
                   help="dataset folder to write")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing dataset folder written by ikt "
                   "(never a folder holding anything else)")
    p.add_argument("--strict", action="store_true",
                   help=f"exit {NOTHING_EXTRACTED_EXIT} when anything was skipped or failed")
    p.add_argument("--recover", action="store_true",
                   help="extract the intact part of damaged bags (truncated / corrupt MCAP or "
                        "sqlite3, ROS 1 bag with a damaged index); exit 6 if data was lost")
    p.add_argument("--no-batch", action="store_true",
                   help="decode and convert message by message (the slower path, same dataset; "
                        "kept for comparison)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def topic_overrides(args: argparse.Namespace) -> dict[str, str]:
    """``--topic-map`` and ``--<key>-topic`` as one mapping; ConfigError if bad or clashing."""
    out: dict[str, str] = {}
    for item in args.topic_map:
        key, sep, topic = item.partition("=")
        key = key.strip().replace("-", "_")
        if not sep or key not in STREAM_KEYS:
            raise ConfigError(f"--topic-map {item!r}: expected KEY=TOPIC with KEY one of "
                              f"{', '.join(STREAM_KEYS)}")
        out[key] = topic.strip()
    for key, flag in _TOPIC_FLAGS.items():
        topic = getattr(args, f"topic_{key}")
        if topic is None:
            continue
        if key in out and out[key] != topic.strip():
            raise ConfigError(f"{flag} {topic!r} contradicts --topic-map {key}={out[key]}")
        out[key] = topic.strip()
    return out


def run(args: argparse.Namespace) -> int:
    """Extract, write the dataset, print the summary; returns the exit status."""
    profile = load_profile(args.robot)
    output = claim_folder(args.output, DATASET, overwrite=args.overwrite)
    topics = topic_overrides(args)

    from tqdm import tqdm

    with tqdm(unit="msg", unit_scale=True, disable=args.no_progress, file=sys.stderr,
              delay=0.5) as bar:
        dataset, summary = extract_bags(
            args.bags, profile, trial_table=args.trials, topics=topics,
            on_duplicate=args.on_duplicate, reorder_window_s=args.reorder_window,
            max_trial_s=args.max_trial_s, progress=bar, recover=args.recover,
            batch=not args.no_batch,
        )
    written = summary.extracted > 0
    if written:
        dataset.save(output)
    if args.json:
        document = summary.to_dict()
        document["dataset"] = str(output) if written else None
        print(json.dumps(document, indent=2))
    else:
        print("\n".join(summary.lines()))
        print(f"wrote {output}" if written else f"no trial extracted: {output} not written")
    if not written:
        return NOTHING_EXTRACTED_EXIT
    if summary.data_loss:
        return DataLossError.exit_code
    if args.strict and summary.problems:
        return NOTHING_EXTRACTED_EXIT
    return 0
