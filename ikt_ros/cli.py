"""The ``ikt`` command: the research workflow (import, info, evaluate, train, ...).

Each sub-command lives in ``ikt_ros/commands/<name>.py`` with two functions:
``add_parser(subparsers) -> argparse.ArgumentParser`` and ``run(args) -> int``.
Errors derived from :class:`ikt_ros.errors.IktError` are printed as one line
(``ikt <command>: error: <message>``) and mapped to their exit code; no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from ikt_ros import __version__
from ikt_ros.errors import IktError

COMMANDS: tuple[str, ...] = (
    "simulate",
    "extract",
    "import_upstream",
    "info",
    "evaluate",
    "train",
    "inspect",
    "replay",
    "demo",
    "bench",
    "profile",
    "record_topics",
)
"""Modules under ``ikt_ros.commands`` that provide a sub-command, in ``--help`` order."""


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every sub-command registered."""
    parser = argparse.ArgumentParser(
        prog="ikt",
        description="Cross-robot transfer of non-visual object property knowledge.",
    )
    parser.add_argument("--version", action="version", version=f"ikt_ros {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        module = importlib.import_module(f"ikt_ros.commands.{name}")
        command_parser = module.add_parser(sub)
        command_parser.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ikt`` console script; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args))
    except IktError as err:
        print(f"ikt {args.command}: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print(f"ikt {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
