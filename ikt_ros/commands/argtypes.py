"""Argument types shared by every ``ikt`` sub-command (issue 13, class 11).

Each function builds an ``argparse`` ``type=`` callable that accepts exactly the values the
flag can use and refuses the rest at parse time, so ``--rate nan``, ``--augment -5`` or
``--gap-factor 0`` are an ``ikt <command>: error: argument --flag: ...`` line and exit 2 (the
parser's usage error, which is also :class:`~ikt_ros.errors.ConfigError`'s code), never a
traceback or a silently odd run. Bounds on counts that size allocations come from
:mod:`ikt_ros.limits`.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from ikt_ros.errors import ConfigError

BACKENDS = ("loky", "threading", "multiprocessing", "sequential", "dask", "ray")
"""joblib backends ``--backend`` accepts (``dask`` and ``ray`` need their optional packages)."""


def _bounds(lo: float | None, hi: float | None, lo_open: bool) -> str:
    if hi is None:
        return f"> {lo:g}" if lo_open else f">= {lo:g}"
    return f"in {'(' if lo_open else '['}{lo:g}, {hi:g}]"


def real(lo: float = 0.0, hi: float | None = None, *,
         lo_open: bool = False) -> Callable[[str], float]:
    """A finite number ``>= lo`` (``> lo`` with ``lo_open``) and ``<= hi``."""
    want = f"a finite number {_bounds(lo, hi, lo_open)}"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}") from None
        ok = math.isfinite(value) and (value > lo if lo_open else value >= lo) and (
            hi is None or value <= hi)
        if not ok:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return value

    parse.__name__ = "number"  # argparse names the type in its fallback message
    return parse


def integer(lo: int = 0, hi: int | None = None) -> Callable[[str], int]:
    """A whole number in ``[lo, hi]`` (``hi=None``: no upper bound)."""
    want = f"an integer {_bounds(lo, hi, False)}"

    def parse(text: str) -> int:
        try:
            value = int(text.strip())
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}") from None
        if value < lo or (hi is not None and value > hi):
            raise argparse.ArgumentTypeError(f"expected {want}, got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


def integer_list(lo: int = 1, hi: int | None = None) -> Callable[[str], list[int]]:
    """Comma-separated integers, each in ``[lo, hi]``; at least one."""
    one = integer(lo, hi)

    def parse(text: str) -> list[int]:
        values = [one(v) for v in text.split(",") if v.strip()]
        if not values:
            raise argparse.ArgumentTypeError("expected at least one integer")
        return values

    parse.__name__ = "integer list"
    return parse


def name_list(text: str) -> list[str]:
    """Comma-separated names (blanks dropped); at least one."""
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not values:
        raise argparse.ArgumentTypeError("expected at least one comma-separated name")
    return values


def choice_list(choices: tuple[str, ...]) -> Callable[[str], list[str]]:
    """Comma-separated names, each one of ``choices``."""
    def parse(text: str) -> list[str]:
        values = name_list(text)
        bad = [v for v in values if v not in choices]
        if bad:
            raise argparse.ArgumentTypeError(
                f"unknown {', '.join(map(repr, bad))} (choose from {', '.join(choices)})")
        return values

    parse.__name__ = "name list"
    return parse


def refuse_unused(args: argparse.Namespace, flags: dict[str, str], reason: str) -> None:
    """:class:`ConfigError` if any of ``flags`` (dest -> ``--flag``) was given but is unused.

    For flags whose meaning depends on another (a ``--source`` given to a baseline training
    would otherwise be silently ignored).
    """
    given = [flag for dest, flag in flags.items() if getattr(args, dest, None) is not None]
    if given:
        them = "them" if len(given) > 1 else "it"
        raise ConfigError(f"{', '.join(given)}: not used {reason}; leave {them} out")
