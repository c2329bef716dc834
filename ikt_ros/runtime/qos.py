"""Quality-of-service descriptions that both hosts understand.

Nodes pass a :class:`QosSpec` to ``create_subscription`` / ``create_publisher``; the rclpy glue
turns it into an ``rclpy.qos.QoSProfile`` (history KEEP_LAST), the offline host applies it itself:
``depth`` bounds each subscription's queue (the oldest message is dropped and counted), and a
publisher and subscription connect only when ROS would connect them (:func:`incompatibility`).

Presets::

    sensor_data(depth=5)   best effort, volatile       (like rclpy.qos.qos_profile_sensor_data)
    reliable(depth=10)     reliable, volatile          (the ROS 2 default profile)
    latched(depth=1)       reliable, transient local   (late subscribers get the last messages)
"""

from __future__ import annotations

from dataclasses import dataclass

from ikt_ros.errors import ConfigError

__all__ = ["QosSpec", "durability", "incompatibility", "latched", "reliable", "sensor_data"]


@dataclass(frozen=True)
class QosSpec:
    """KEEP_LAST ``depth`` history with a reliability and a durability policy."""

    depth: int = 10
    reliable: bool = True
    transient_local: bool = False

    def __post_init__(self) -> None:
        if self.depth < 1:
            raise ConfigError(f"QoS depth must be >= 1, got {self.depth}")

    def describe(self) -> str:
        """E.g. ``"reliable, transient local, depth 1"``."""
        return (f"{'reliable' if self.reliable else 'best effort'}, "
                f"{'transient local' if self.transient_local else 'volatile'}, depth {self.depth}")


def sensor_data(depth: int = 5) -> QosSpec:
    """Best effort, volatile: for high-rate sensor streams."""
    return QosSpec(depth=depth, reliable=False, transient_local=False)


def reliable(depth: int = 10) -> QosSpec:
    """Reliable, volatile: the ROS 2 default."""
    return QosSpec(depth=depth, reliable=True, transient_local=False)


def latched(depth: int = 1) -> QosSpec:
    """Reliable, transient local: late-joining subscribers receive the last ``depth`` messages."""
    return QosSpec(depth=depth, reliable=True, transient_local=True)


def durability(name: str, depth: int) -> QosSpec:
    """Reliable QoS with the durability named ``"transient_local"`` or ``"volatile"``."""
    key = name.strip().lower().replace("-", "_").replace(" ", "_")
    if key == "transient_local":
        return latched(depth)
    if key == "volatile":
        return reliable(depth)
    raise ConfigError(f"durability {name!r}: expected 'transient_local' or 'volatile'")


def incompatibility(offered: QosSpec, requested: QosSpec) -> str | None:
    """Why a publisher offering ``offered`` cannot serve a subscription ``requested`` (or None).

    As in DDS: a reliable subscription needs a reliable publisher, a transient-local
    subscription a transient-local publisher.
    """
    if requested.reliable and not offered.reliable:
        return "the subscription requests reliable delivery, the publisher offers best effort"
    if requested.transient_local and not offered.transient_local:
        return "the subscription requests transient local durability, the publisher is volatile"
    return None
