"""Numeric node parameters carry ranges, enforced at start-up and on set, as rclpy does.

rclpy checks a ``ParameterDescriptor``'s ``floating_point_range`` / ``integer_range`` when a
parameter is declared (the override from ``--ros-args`` or a parameters file) and on every set
before the on-set callbacks (``_apply_descriptors``, ``_apply_floating_point_range``,
rclpy/rclpy/node.py, jazzy). The offline node does the same, so a value that rclpy would refuse
is refused offline too, with one line naming the node, the parameter and the bound.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest
import test_nodes_support as support

from ikt_ros.errors import ConfigError
from ikt_ros.nodes import bag_replay, feature_extractor, transfer_node
from ikt_ros.runtime.offline import OfflineHost
from ikt_ros.runtime.offline_node import OfflineNode
from ikt_ros.runtime.params import UNBOUNDED, ParamRange

NODES = [
    (feature_extractor.FeatureExtractor, feature_extractor.PARAMETER_RANGES),
    (transfer_node.TransferNode, transfer_node.PARAMETER_RANGES),
    (bag_replay.BagReplay, bag_replay.PARAMETER_RANGES),
]


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.sim_bag(tmp_path_factory.getbasetemp())


def _start(node_class: type[Any], bag: Path, **parameters: Any) -> Any:
    name = node_class.NODE_NAME
    base: dict[str, Any] = {"bag_path": str(bag)} if name == "bag_replay" else {}
    host = OfflineHost(parameters={name: {**base, **parameters}})
    return host, host.add_node(node_class)


def _below(bounds: ParamRange, default: Any) -> Any:
    """A value of the default's type under the range's low edge."""
    return int(bounds.low) - 1 if isinstance(default, int) else bounds.low - 1.0


@pytest.mark.parametrize(("node_class", "ranges"), NODES, ids=lambda v: getattr(v, "NODE_NAME",
                                                                                 ""))
def test_every_numeric_parameter_has_a_range(node_class: type[Any], ranges: dict[str, ParamRange],
                                             bag: Path) -> None:
    _, node = _start(node_class, bag)
    numeric = {name for name, value in node.declared_parameters().items()
               if isinstance(value, int | float) and not isinstance(value, bool)}
    assert numeric == set(ranges), "a numeric parameter without a range (or a stale range)"
    for name in ranges:  # the defaults lie inside their own ranges
        assert ranges[name].error(name, node.get_parameter(name).value) is None


@pytest.mark.parametrize(("node_class", "name"), [
    (cls, name) for cls, ranges in NODES for name in ranges])
def test_an_out_of_range_override_stops_the_node_with_one_line(node_class: type[Any], name: str,
                                                                bag: Path) -> None:
    ranges = dict(NODES)[node_class]
    bounds = ranges[name]
    _, probe = _start(node_class, bag)
    value = _below(bounds, probe.get_parameter(name).value)
    with pytest.raises(ConfigError) as err:
        _start(node_class, bag, **{name: value})
    text = str(err.value)
    assert text.startswith(f"node {node_class.NODE_NAME}: parameter {name!r} = {value!r}")
    assert f"expected >= {bounds.low:g}" in text or f"[{bounds.low:g}," in text
    assert "\n" not in text


def test_nan_is_refused_and_an_edge_within_rclpys_tolerance_is_taken(bag: Path) -> None:
    with pytest.raises(ConfigError, match="'diagnostics_period_s' = nan"):
        _start(transfer_node.TransferNode, bag, diagnostics_period_s=math.nan)
    # rclpy: a value within PARAM_REL_TOL (1e-6, relative) of an edge is always OK
    _, node = _start(transfer_node.TransferNode, bag, confidence_threshold=1.0 + 1e-9)
    assert node.threshold == pytest.approx(1.0)
    with pytest.raises(ConfigError, match="expected a value in \\[0, 1\\]"):
        _start(transfer_node.TransferNode, bag, confidence_threshold=1.001)


class Recorder(OfflineNode):
    """A node with one bounded parameter whose on-set callback records what it was shown."""

    def __init__(self, host: OfflineHost) -> None:
        super().__init__("recorder", host=host)
        self.declare_bounded_parameter("gain", 1.0, ParamRange(0.0, 2.0))
        self.declare_bounded_parameter("count", 3, ParamRange(1, UNBOUNDED))
        self.shown: list[list[str]] = []
        self.add_on_set_parameters_callback(self._seen)

    def _seen(self, params: list[Any]) -> Any:
        self.shown.append([p.name for p in params])
        result = self.get_message("rcl_interfaces/msg/SetParametersResult")
        return result(successful=True, reason="")


def test_a_set_out_of_range_is_refused_before_the_callbacks() -> None:
    host = OfflineHost()
    node = Recorder(host)
    refused = host.set_parameters_atomically("recorder", {"count": 5, "gain": 2.5})
    assert not refused.successful and "'gain' = 2.5" in refused.reason
    assert node.shown == [] and node.get_parameter("count").value == 3  # nothing set
    (taken,) = host.set_parameters("recorder", {"count": 10**12})  # no upper bound
    assert taken.successful and node.shown == [["count"]]


def test_bag_replay_refuses_a_negative_rate_at_start_up_as_it_does_at_run_time(bag: Path
                                                                               ) -> None:
    with pytest.raises(ConfigError, match=r"'rate' = -1\.0 is out of range: expected >= 0"):
        _start(bag_replay.BagReplay, bag, rate=-1.0)
    host, node = _start(bag_replay.BagReplay, bag, rate=0.0)
    (result,) = host.set_parameters("bag_replay", {"rate": -1.0})
    assert not result.successful and "expected >= 0" in result.reason
    assert node.rate == 0.0


def test_a_range_must_be_ordered() -> None:
    with pytest.raises(ValueError, match="low 2 > high 1"):
        ParamRange(2, 1)
