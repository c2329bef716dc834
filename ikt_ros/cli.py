"""The ``ikt`` command: the research workflow (import, info, evaluate, train, ...).

Each sub-command lives in ``ikt_ros/commands/<name>.py`` with two functions:
``add_parser(subparsers) -> argparse.ArgumentParser`` and ``run(args) -> int``.
Errors derived from :class:`ikt_ros.errors.IktError` are printed as one line
(``ikt <command>: error: <message>``) and mapped to their exit code; no traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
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


SIGPIPE_EXIT = 141
"""Exit status when the reader of standard output went away (``ikt ... | head``): 128 + SIGPIPE,
as a shell reports a command killed by it."""
INTERRUPT_EXIT = 130
"""Exit status on Ctrl-C (128 + SIGINT), at any moment after the interpreter has started."""


def _quiet_stdout() -> None:
    """Point standard output at /dev/null so the interpreter's final flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):  # stdout closed or replaced (tests)
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ikt`` console script; returns the process exit code.

    Our errors are one line and their class's code; a usage error is argparse's line and 2;
    Ctrl-C (also while the command modules and numpy / torch are imported) is
    ``ikt: interrupted`` and :data:`INTERRUPT_EXIT`; a closed output pipe ends quietly with
    :data:`SIGPIPE_EXIT`. No traceback for any of them.
    """
    command = "ikt"
    try:
        parser = build_parser()
        try:
            args = parser.parse_args(argv)
        except SystemExit as done:  # --help, --version or a usage error (already printed)
            code = done.code if isinstance(done.code, int) else (0 if done.code is None else 2)
        else:
            command = f"ikt {args.command}"
            try:
                code = int(args._run(args))
            except IktError as err:
                print(f"{command}: error: {err}", file=sys.stderr)
                code = err.exit_code
        sys.stdout.flush()  # a closed pipe shows here, not in the interpreter's exit
        return code
    except KeyboardInterrupt:
        print(f"{command}: interrupted", file=sys.stderr)
        return INTERRUPT_EXIT
    except BrokenPipeError:
        _quiet_stdout()
        return SIGPIPE_EXIT


def run() -> None:
    """The console script and ``python -m ikt_ros.cli``: :func:`main`, then exit with its code.

    After an interrupt :func:`main` has printed its line, every ``with`` block has unwound
    (staging folders removed) and the code is :data:`INTERRUPT_EXIT`; the process then leaves
    with ``os._exit``. A normal interpreter exit was seen to end killed by SIGINT instead
    (status -2, in 4 of 9 Ctrl-Cs of ``ikt simulate`` at 0.2-3 s on CPython 3.11): CPython
    keeps an "unhandled KeyboardInterrupt" flag (``_Py_UnhandledKeyboardInterrupt``,
    Modules/main.c and Python/pythonrun.c) that decides the exit status over ours, and code
    run during the imports can leave it set although the interrupt was caught.
    """
    code = main()
    if code == INTERRUPT_EXIT:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError, ValueError):
                stream.flush()
        os._exit(code)
    sys.exit(code)


if __name__ == "__main__":
    run()
