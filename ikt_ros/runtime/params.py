"""Node parameters offline: the YAML files ``ros2 run ... --ros-args --params-file`` takes.

A parameters file maps node names to ``ros__parameters``::

    /**:                       # every node
      ros__parameters:
        diagnostics_period_s: 1.0
    feature_extractor:         # the node named feature_extractor (root namespace)
      ros__parameters:
        robot_profile: ur5
        segmentation:          # nested keys become dotted names: segmentation.max_gap_s
          max_gap_s: 0.1

Node keys are fully qualified names (a key without a leading ``/`` is taken from the root
namespace) and may use ``*`` (one name token) and ``**`` (any number of tokens), as rcl does;
nested namespace mappings (``/ns: {node: {ros__parameters: ...}}``) are joined. Entries apply
in file order, a later match overriding an earlier one.

Types follow rclpy: a value must have the type of the parameter's declared default (``bool``,
``int``, ``float``, ``str`` or a list of one of them); an integer is *not* accepted for a float
parameter (write ``1.0``), as rclpy refuses it too.
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from ikt_ros.config import load_yaml
from ikt_ros.errors import ConfigError

__all__ = [
    "UNBOUNDED",
    "ParamEntry",
    "ParamRange",
    "Parameter",
    "check_value",
    "load_params_file",
    "node_matches",
    "parameters_for",
]

PARAMS_KEY = "ros__parameters"
_SCALARS = (bool, int, float, str)


@dataclass(frozen=True)
class Parameter:
    """A parameter as callbacks see it: ``name`` and ``value`` (as rclpy's ``Parameter``)."""

    name: str
    value: Any


@dataclass(frozen=True)
class ParamRange:
    """Inclusive bounds of a numeric parameter: rclpy's ``FloatingPointRange`` /
    ``IntegerRange`` with step 0.

    The check is rclpy's (``Node._apply_floating_point_range`` / ``_apply_integer_range``,
    rclpy/rclpy/node.py, jazzy): a value within ``PARAM_REL_TOL`` (1e-6, relative) of an edge
    passes, anything else outside ``[low, high]`` is refused, and so is NaN (it is neither
    close to an edge nor between them). rclpy checks a declared range when the parameter is
    declared (the override from ``--ros-args`` / a parameters file) and on every set, before
    the node's on-set callbacks; :class:`~ikt_ros.runtime.offline_node.OfflineNode` does the
    same.
    """

    low: float
    high: float

    REL_TOL: ClassVar[float] = 1e-6

    def __post_init__(self) -> None:
        if not self.low <= self.high:
            raise ValueError(f"ParamRange: low {self.low} > high {self.high}")

    def error(self, name: str, value: Any) -> str | None:
        """Why ``value`` is out of range for parameter ``name``, or ``None`` when it is not."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return None  # the type check reports it
        if isinstance(value, float):
            close = (math.isclose(value, self.low, rel_tol=self.REL_TOL)
                     or math.isclose(value, self.high, rel_tol=self.REL_TOL))
            if close:
                return None
        if self.low <= value <= self.high:
            return None
        expected = (f">= {self.low:g}" if self.high >= UNBOUNDED
                    else f"a value in [{self.low:g}, {self.high:g}]")
        return f"parameter {name!r} = {value!r} is out of range: expected {expected}"

    def check(self, name: str, value: Any, where: str) -> None:
        """:class:`ConfigError` naming ``where`` when ``value`` is out of range."""
        why = self.error(name, value)
        if why is not None:
            raise ConfigError(f"{where}: {why}")


UNBOUNDED = sys.float_info.max
"""The upper edge of a range that has none (a ``float64`` field of ``FloatingPointRange``)."""


def declare_in_range(node: Any, name: str, default: Any,
                     ranges: Mapping[str, ParamRange]) -> Any:
    """The value of parameter ``name`` declared on ``node`` (an OfflineNode or an rclpy node
    with :class:`~ikt_ros.runtime.rclpy_host.RclpyExtras`), bounded when ``ranges`` names it."""
    bounds = ranges.get(name)
    if bounds is not None:
        return node.declare_bounded_parameter(name, default, bounds).value
    return node.declare_parameter(name, default).value


@dataclass(frozen=True)
class ParamEntry:
    """One node pattern of a parameters file and its flattened parameters."""

    pattern: str
    values: Mapping[str, Any]
    source: str


def _flatten(data: Mapping[str, Any], prefix: str, where: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{name}.", where))
        else:
            out[name] = _check_yaml_value(name, value, where)
    return out


def _check_yaml_value(name: str, value: Any, where: str) -> Any:
    if isinstance(value, _SCALARS):
        return value
    if isinstance(value, list) and all(isinstance(v, _SCALARS) for v in value):
        kinds = {type(v) for v in value}
        if len(kinds) <= 1:
            return list(value)
    raise ConfigError(f"{where}: parameter {name!r}: {value!r} is not a bool, int, float, "
                      "string or a list of one kind of them")


def _entries(data: Mapping[str, Any], prefix: str, where: str) -> list[ParamEntry]:
    out: list[ParamEntry] = []
    for key, value in data.items():
        if not isinstance(value, Mapping):
            raise ConfigError(f"{where}: {prefix}{key}: expected a mapping with "
                              f"'{PARAMS_KEY}'")
        name = f"{prefix}{str(key).strip('/')}"
        params = value.get(PARAMS_KEY)
        if params is not None:
            if not isinstance(params, Mapping):
                raise ConfigError(f"{where}: {name}: '{PARAMS_KEY}' must be a mapping")
            out.append(ParamEntry("/" + name, _flatten(params, "", f"{where}: {name}"), where))
        rest = {k: v for k, v in value.items() if k != PARAMS_KEY}
        if rest:
            out.extend(_entries(rest, f"{name}/", where))
    return out


def load_params_file(path: str | Path) -> list[ParamEntry]:
    """Parse a parameters file; :class:`ConfigError` naming the file on any problem."""
    file = Path(path)
    if not file.is_file():
        raise ConfigError(f"{file}: parameters file not found")
    data = load_yaml(file)
    if data is None:
        return []
    if not isinstance(data, Mapping):
        raise ConfigError(f"{file}: expected a mapping of node names to '{PARAMS_KEY}'")
    return _entries(data, "", str(file))


def node_matches(pattern: str, fqn: str) -> bool:
    """Whether node pattern ``pattern`` (``/**``, ``/ns/*``, ``name``) matches name ``fqn``."""
    tokens = [t for t in pattern.strip().strip("/").split("/") if t]
    regex = ""
    for token in tokens:
        if token == "**":
            regex += r"(/[^/]+)*"
        else:
            regex += "/" + re.escape(token).replace(r"\*", "[^/]*")
    return re.fullmatch(regex or "/", "/" + fqn.strip("/")) is not None


def parameters_for(fqn: str, entries: Iterable[ParamEntry]) -> dict[str, Any]:
    """The parameters that ``entries`` give the node named ``fqn`` (later entries win)."""
    out: dict[str, Any] = {}
    for entry in entries:
        if node_matches(entry.pattern, fqn):
            out.update(entry.values)
    return out


def _kind(value: Any) -> str:
    if isinstance(value, list):
        inner = {_kind(v) for v in value}
        return f"{inner.pop() if len(inner) == 1 else 'mixed'} array"
    return {bool: "bool", int: "integer", float: "double", str: "string"}.get(type(value),
                                                                          type(value).__name__)


def check_value(name: str, default: Any, value: Any, where: str) -> Any:
    """``value`` if it has the type of ``default`` (rclpy's rule), else :class:`ConfigError`."""
    if isinstance(default, list):
        ok = isinstance(value, list) and (not value or not default
                                          or _kind(value) == _kind(default))
    else:
        ok = type(value) is type(default)
    if not ok:
        hint = " (write it with a decimal point, e.g. 1.0)" if (
            isinstance(default, float) and type(value) is int) else ""
        raise ConfigError(f"{where}: parameter {name!r} is a {_kind(default)}, got "
                          f"{value!r} ({_kind(value)}){hint}")
    return list(value) if isinstance(value, list) else value
