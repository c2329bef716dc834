"""ikt_ros: cross-robot transfer of implicit knowledge of non-visual object properties.

The core (everything outside ``ikt_ros.nodes`` and ``ikt_ros.runtime.rclpy_*``) never imports
rclpy, launch or generated message packages, so it runs on machines without ROS.
"""

__version__ = "0.1.0"
