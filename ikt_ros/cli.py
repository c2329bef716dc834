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
import signal
import sys
import threading
from collections.abc import Sequence
from typing import Any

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
    interrupts = _InterruptWatch()
    try:
        parser = build_parser()
        interrupts.check()  # one the import machinery swallowed counts too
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
        return _interrupted(command)
    except BrokenPipeError:
        _quiet_stdout()
        return SIGPIPE_EXIT
    except Exception:
        if not interrupts.seen:
            raise
        # the interrupt, turned into another error on its way out (numpy's import wraps a
        # KeyboardInterrupt raised in its C extensions into an ImportError)
        return _interrupted(command)
    finally:
        interrupts.close()


def _interrupted(command: str) -> int:
    """Say that ``command`` was interrupted (one line, no traceback); its exit code."""
    print(f"{command}: interrupted", file=sys.stderr)
    return INTERRUPT_EXIT


class _InterruptWatch:
    """Notes every SIGINT while installed, then raises ``KeyboardInterrupt`` as Python's own
    handler does; :attr:`seen` tells :func:`main` that an error on its way out was caused by
    one. Installed only in the main thread (where Python delivers signals), else inert.

    An interrupt that lands in a callback Python cannot raise from (the import system's
    module-lock weakref callback, a ``__del__``) goes to ``sys.unraisablehook``, which prints
    "Exception ignored ... Traceback" and carries on: the command would then run to its end.
    While installed, such a ``KeyboardInterrupt`` is only noted, and :meth:`check` raises it
    again where :func:`main` can act on it.
    """

    def __init__(self) -> None:
        self.seen = False
        self._installed = threading.current_thread() is threading.main_thread()
        self._previous: Any = (signal.signal(signal.SIGINT, self._on_interrupt)
                               if self._installed else None)
        self._previous_hook = sys.unraisablehook
        if self._installed:
            sys.unraisablehook = self._on_unraisable

    def _on_interrupt(self, signum: int, frame: object) -> None:
        self.seen = True
        raise KeyboardInterrupt

    def _on_unraisable(self, unraisable: Any) -> None:
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            self.seen = True
            return
        self._previous_hook(unraisable)

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` if one arrived (and was swallowed) since installed."""
        if self.seen:
            raise KeyboardInterrupt

    def close(self) -> None:
        """Put the previous handler back."""
        if self._installed:  # None: the handler was not set from Python; Python's default
            signal.signal(signal.SIGINT, self._previous if self._previous is not None
                          else signal.default_int_handler)
            sys.unraisablehook = self._previous_hook
            self._installed = False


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
