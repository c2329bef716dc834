"""Node definitions, written once and bound to a host: rclpy's ``Node`` or the offline node.

A node is defined as a subclass of :class:`NodeBase` that calls the rclpy API on ``self``::

    class Talker(NodeBase):
        NODE_NAME = "talker"

        def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
            super().__init__(node_name, **kwargs)
            self.pub = self.create_publisher(self.get_message("std_msgs/msg/String"), "chatter",
                                             reliable(10))

The definition is not a node yet: :func:`bind` makes the runnable class by putting a host base
after it, ``bind(Talker, OfflineNode)`` (what :meth:`OfflineHost.add_node
<ikt_ros.runtime.offline.OfflineHost.add_node>` does) or ``bind(Talker, RclpyExtras,
rclpy.node.Node)`` (what :mod:`ikt_ros.runtime.rclpy_host` does, so under ROS the node *is* an
``rclpy.node.Node``). ``super().__init__`` in the definition then reaches the host's constructor.

For type checkers :class:`NodeBase` is :class:`~ikt_ros.runtime.offline_node.OfflineNode`, whose
API is the common one; at run time it is a thin class that only forwards to the host base.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, TypeVar

__all__ = ["NodeBase", "bind"]

T = TypeVar("T")

if TYPE_CHECKING:
    from ikt_ros.runtime.offline_node import OfflineNode as NodeBase
else:

    class NodeBase:
        """Base of node definitions; forwards construction to the host base :func:`bind` adds."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            mro = type(self).__mro__
            if mro[mro.index(NodeBase) + 1] is object:
                raise TypeError(
                    f"{type(self).__name__} is a node definition, not a node: run it with "
                    "OfflineHost.add_node() or its main() (ros2 run ikt_ros ...)"
                )
            super().__init__(*args, **kwargs)


_BOUND: dict[tuple[type, ...], type] = {}


def bind(definition: type[T], *bases: type) -> type[T]:
    """The class of ``definition`` running on ``bases`` (cached, so one class per pair)."""
    key = (definition, *bases)
    if key in _BOUND:
        return _BOUND[key]
    namespace = {
        "__module__": definition.__module__,
        "__qualname__": definition.__qualname__,
        "__doc__": definition.__doc__,
    }
    bound = type(definition.__name__, (definition, *bases), namespace)
    _BOUND[key] = bound
    return bound
