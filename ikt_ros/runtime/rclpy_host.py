"""rclpy glue: run a node definition as a real ``rclpy.node.Node`` (needs a sourced ROS 2 Jazzy).

This is the only module that imports rclpy, and only inside its functions, so it can be imported
(and type checked) without ROS. It adds to ``rclpy.node.Node`` exactly what the node definitions
use beyond rclpy's own API: ``backend``, ``done``, ``get_message`` / ``get_service`` (the
generated classes) and :class:`~ikt_ros.runtime.qos.QosSpec` arguments for publishers and
subscriptions (turned into ``QoSProfile``). Everything else is rclpy's.
"""

from __future__ import annotations

import sys
from typing import Any

from ikt_ros.errors import IktError
from ikt_ros.runtime.messages import get_message, get_service
from ikt_ros.runtime.node import bind
from ikt_ros.runtime.qos import QosSpec

__all__ = ["RclpyExtras", "node_class", "spin", "to_qos_profile"]


def to_qos_profile(qos: Any) -> Any:
    """A :class:`QosSpec` as an ``rclpy.qos.QoSProfile`` (KEEP_LAST); anything else unchanged."""
    if not isinstance(qos, QosSpec):
        return qos
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=qos.depth,
        reliability=ReliabilityPolicy.RELIABLE if qos.reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if qos.transient_local
                    else DurabilityPolicy.VOLATILE),
    )


class RclpyExtras:
    """Mixed in before ``rclpy.node.Node``: the extras of the common node API."""

    backend = "rclpy"
    done = False

    def get_message(self, name: str) -> Any:
        """The generated message class of ``name``."""
        return get_message(name, "rclpy")

    def get_service(self, name: str) -> Any:
        """The generated service class of ``name``."""
        return get_service(name, "rclpy")

    def create_publisher(self, msg_type: Any, topic: str, qos_profile: Any, **kwargs: Any) -> Any:
        """``Node.create_publisher`` taking a QosSpec too."""
        return super().create_publisher(  # type: ignore[misc]
            msg_type, topic, to_qos_profile(qos_profile), **kwargs)

    def create_subscription(self, msg_type: Any, topic: str, callback: Any, qos_profile: Any,
                            **kwargs: Any) -> Any:
        """``Node.create_subscription`` taking a QosSpec too."""
        return super().create_subscription(  # type: ignore[misc]
            msg_type, topic, callback, to_qos_profile(qos_profile), **kwargs)


def node_class(definition: type[Any]) -> type[Any]:
    """``definition`` bound to rclpy: a subclass of ``rclpy.node.Node``."""
    from rclpy.node import Node

    return bind(definition, RclpyExtras, Node)


def spin(definition: type[Any], args: list[str] | None = None) -> None:
    """``main()`` of a node: init rclpy, spin the node until it is done or shut down."""
    import rclpy
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    rclpy.init(args=args)
    node = None
    try:
        node = node_class(definition)()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while rclpy.ok() and not node.done:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except IktError as err:  # a bad parameter, profile or bundle at start-up: no traceback
        name = getattr(definition, "NODE_NAME", definition.__name__)
        print(f"{name}: error: {err}", file=sys.stderr)
        raise SystemExit(err.exit_code) from None
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
