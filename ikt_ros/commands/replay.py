"""``ikt replay``: a bag through the ROS nodes, offline, with a model bundle.

Exit status 0; 6 (:class:`~ikt_ros.errors.DataLossError`) when ``--recover`` played a damaged
bag in part (the damaged places are printed); 14 (:class:`~ikt_ros.errors.IncompleteError`) when
fewer trials gave a prediction than the bag started (the summary's segmentation and rejection
lines say why; what was predicted is still written); the error codes of the README otherwise.
"""

from __future__ import annotations

import argparse
from typing import Any

from ikt_ros.commands import argtypes as at
from ikt_ros.errors import DataLossError, IncompleteError

POLICY_CHOICES = ("fixed", "learned", "active")
"""``--policy``'s choices: :data:`ikt_ros.belief.plan.POLICIES` (a test keeps them equal), not
imported, so that parsing the command line stays free of numpy."""

LOST_KEY = "lost messages (damaged bag)"
"""The bag_replay diagnostics key that counts what a damaged bag cost."""


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Register the sub-command."""
    p: argparse.ArgumentParser = sub.add_parser(
        "replay",
        help="replay a bag through feature_extractor and transfer_node (no ROS needed)",
        description=(
            "Run bag_replay -> feature_extractor -> transfer_node in one process on the bag's "
            "clock and write one JSON line per property prediction (see docs/nodes.md)."
        ),
    )
    p.add_argument("--bag", required=True, help="bag: rosbag2 folder, .mcap, .db3 or ROS 1 .bag")
    p.add_argument("--bundle", required=True, help="model bundle folder (ikt train)")
    p.add_argument("--robot", metavar="PROFILE",
                   help="robot profile name or YAML path (default: the bundle's target robot)")
    p.add_argument("--out", metavar="PREDICTIONS.jsonl", help="write the predictions here")
    p.add_argument("--mcap", metavar="OUT.mcap",
                   help="write the TrialFeatures, PropertyPrediction and ObjectBelief messages "
                        "(Foxglove)")
    p.add_argument("--beliefs", metavar="OUT.jsonl",
                   help="write one JSON line per trial per object: the object's fused belief, "
                        "next behavior and done flag (see docs/nodes.md)")
    p.add_argument("--params", metavar="FILE",
                   help="node parameters file (<node>: ros__parameters: ...), e.g. "
                        "config/ur5_nodes.yaml")
    p.add_argument("--rate", type=at.real(0.0, 1e6), default=0.0,
                   help="playback rate (0: as fast as possible, the default)")
    p.add_argument("--recover", action="store_true",
                   help="play the intact part of a damaged bag (exit 6 if data was lost)")
    p.add_argument("--policy", choices=POLICY_CHOICES,
                   help="transfer_node's exploration_policy (default: the bundle's plan)")
    p.add_argument("--stop-confidence", type=at.real(0.0, 1.0), metavar="P",
                   help="transfer_node's stop_confidence: every property settled at this "
                        "posterior maximum (default: the bundle's learned thresholds)")
    return p


def node_parameters(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """The per-node parameters the options set (over a ``--params`` file's)."""
    parameters: dict[str, dict[str, Any]] = {}
    if args.recover:
        parameters["bag_replay"] = {"recover": True}
    plan = {"exploration_policy": args.policy, "stop_confidence": args.stop_confidence}
    plan = {k: v for k, v in plan.items() if v is not None}
    if plan:
        parameters["transfer_node"] = plan
    return parameters


def run(args: argparse.Namespace) -> int:
    """Replay and print the summary."""
    from ikt_ros.replay import replay

    result = replay(args.bag, args.bundle, args.robot, out=args.out, mcap=args.mcap,
                    params=args.params, rate=args.rate, parameters=node_parameters(args) or None,
                    beliefs=args.beliefs)
    print(result.summary())
    lost = max((int(values.get(LOST_KEY, 0)) for values in result.diagnostics.values()),
               default=0)
    if lost:
        print(f"warning: the bag is damaged: about {lost} messages lost; the rest was played "
              "(the damaged places are in the log)")
        return DataLossError.exit_code
    if result.lost_trials:
        raise IncompleteError(f"{args.bag}: {result.lost_description()}")
    return 0
