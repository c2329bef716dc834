"""Message lookup, the Node base, the offline host and the rclpy glue.

- :mod:`~ikt_ros.runtime.messages`: ``get_message`` / ``get_service`` (rclpy's generated classes
  under ROS, the rosbags typestore's offline), ``new_message``, ``primitive_sequence``;
- :mod:`~ikt_ros.runtime.node`: :class:`NodeBase` (what node definitions subclass) and
  :func:`bind` (definition + host base -> runnable node class);
- :mod:`~ikt_ros.runtime.offline` / :mod:`~ikt_ros.runtime.offline_node`: the in-process host;
- :mod:`~ikt_ros.runtime.qos`, :mod:`~ikt_ros.runtime.params`: QoS presets, parameter files;
- :mod:`~ikt_ros.runtime.health`: callback guards, counters, ``/diagnostics``;
- :mod:`~ikt_ros.runtime.interfaces`: ``ikt_ros_msgs`` TrialFeatures / PropertyPrediction <->
  records;
- :mod:`~ikt_ros.runtime.rclpy_host`: the rclpy glue (imports rclpy inside its functions only).

Nothing in this package imports rclpy, launch or a generated message package when imported.
"""

from ikt_ros.runtime.messages import (
    ServiceType,
    default_backend,
    get_message,
    get_service,
    new_message,
    ros_available,
)
from ikt_ros.runtime.node import NodeBase, bind
from ikt_ros.runtime.offline import OfflineHost
from ikt_ros.runtime.qos import QosSpec, latched, reliable, sensor_data

__all__ = [
    "NodeBase",
    "OfflineHost",
    "QosSpec",
    "ServiceType",
    "bind",
    "default_backend",
    "get_message",
    "get_service",
    "latched",
    "new_message",
    "reliable",
    "ros_available",
    "sensor_data",
]
