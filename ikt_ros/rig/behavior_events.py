"""Behavior events from the robot's own code: START, END, or ABORT on an exception.

In a behavior script (an rclpy node, ours or yours, or a node of the offline host)::

    from ikt_ros.rig import behavior_events

    with behavior_events.trial(node, "shake", object_id="cup-3", label="red-rice-50g"):
        arm.shake()                 # an exception here publishes ABORT, then goes on up

publishes ``ikt_ros_msgs/BehaviorEvent`` on the robot profile's ``topics.events``, stamped with
the node's clock (``node.get_clock().now()``: sim time under ``use_sim_time``), robot = the
profile's name. The profile is ``profile=`` (a name, a YAML path or a
:class:`~ikt_ros.config.RobotProfile`), else the node's ``robot_profile`` parameter (declared
here if the node has not). The first call makes one :class:`BehaviorEvents` per node and keeps
it (so the publisher and the trial counters live as long as the node); build one yourself for
other settings. Trial indices, nesting and ABORT: :mod:`ikt_ros.rig.runner`.

Without ROS (an offline rig whose sensors are logged some other way), pass a
:class:`~ikt_ros.rig.table.TrialTableWriter` instead of the node: the same ``trial(...)`` then
writes trial-table rows that ``ikt extract --trials`` reads.

QoS: reliable, transient local, depth :data:`EVENTS_DEPTH`. Such a publisher matches both a
transient-local subscription (``feature_extractor``'s ``events_durability`` default) and a
volatile one; a subscriber that joins late receives the last few events.

Messages come from the node's own lookup (``node.get_message``, rclpy's generated class under
ROS) or, for a plain ``rclpy.node.Node``, from :func:`ikt_ros.runtime.messages.get_message`;
our :class:`~ikt_ros.runtime.qos.QosSpec` is turned into an rclpy ``QoSProfile`` for a plain
node by :func:`ikt_ros.runtime.rclpy_host.to_qos_profile` (imported only then).
"""

from __future__ import annotations

import weakref
from contextlib import AbstractContextManager
from typing import Any

from ikt_ros.config import RobotProfile, load_profile
from ikt_ros.errors import ConfigError
from ikt_ros.io.convert import behavior_event_msg
from ikt_ros.records import BehaviorEventRecord, EventPhase
from ikt_ros.rig.runner import TrialHandle, TrialRunner
from ikt_ros.runtime import messages
from ikt_ros.runtime.qos import QosSpec, latched

__all__ = ["EVENTS_DEPTH", "EVENT_TYPE", "BehaviorEvents", "events_for", "trial"]

EVENT_TYPE = "ikt_ros_msgs/msg/BehaviorEvent"
EVENTS_DEPTH = 10
"""History depth of the events publisher (a late subscriber gets at most this many)."""

PROFILE_PARAMETER = "robot_profile"

_PER_NODE: weakref.WeakKeyDictionary[Any, BehaviorEvents] = weakref.WeakKeyDictionary()


def _profile_of(node: Any, profile: str | RobotProfile | None) -> RobotProfile:
    if isinstance(profile, RobotProfile):
        return profile
    if profile is None:
        if node.has_parameter(PROFILE_PARAMETER):
            profile = str(node.get_parameter(PROFILE_PARAMETER).value)
        else:
            profile = str(node.declare_parameter(PROFILE_PARAMETER, "").value)
    if not profile.strip():
        raise ConfigError(f"behavior_events: give profile=PROFILE or set the node parameter "
                          f"{PROFILE_PARAMETER} (a profile name or YAML path)")
    return load_profile(profile)


class BehaviorEvents(TrialRunner):
    """Publishes one robot's behavior events from ``node`` (see the module docstring).

    :param node: a node with the rclpy API (``create_publisher``, ``get_clock``,
        ``get_logger``, parameters).
    :param profile: the robot profile (name, path or loaded); None: the node's parameter.
    :param topic: publish here instead of the profile's ``topics.events``.
    """

    def __init__(self, node: Any, profile: str | RobotProfile | None = None, *,
                 topic: str | None = None, qos: QosSpec | None = None) -> None:
        self.profile = _profile_of(node, profile)
        super().__init__(self.profile.name)
        self.node = node
        self.topic = (topic or self.profile.topics.events).strip()
        if not self.topic:
            raise ConfigError(f"{self.profile.source or self.profile.name}: topics.events is "
                              "empty: behavior events need a topic")
        lookup = getattr(node, "get_message", None)
        self._lookup = lookup if callable(lookup) else messages.get_message
        spec = qos or latched(EVENTS_DEPTH)
        qos_arg: Any = spec
        if not hasattr(node, "backend"):  # a plain rclpy node: it wants a QoSProfile
            from ikt_ros.runtime.rclpy_host import to_qos_profile

            qos_arg = to_qos_profile(spec)
        self.publisher = node.create_publisher(self._lookup(EVENT_TYPE), self.topic, qos_arg)
        self.published = 0

    def now_ns(self) -> int:
        """The node clock (int ns)."""
        return int(self.node.get_clock().now().nanoseconds)

    def emit(self, record: BehaviorEventRecord, reason: str = "") -> None:
        """Publish ``record``; an ABORT is also logged as a warning with its reason."""
        self.publisher.publish(behavior_event_msg(record, lookup=self._lookup))
        self.published += 1
        if record.phase is EventPhase.ABORT:
            what = record.object_label or record.object_id or "an unlabeled object"
            self.node.get_logger().warning(
                f"{record.behavior} trial {record.trial} on {what} aborted: {reason}")


def events_for(node: Any, profile: str | RobotProfile | None = None) -> BehaviorEvents:
    """The :class:`BehaviorEvents` kept for ``node`` (made on first use with ``profile``)."""
    existing = _PER_NODE.get(node)
    if existing is None:
        existing = BehaviorEvents(node, profile)
        _PER_NODE[node] = existing
    elif profile is not None:
        wanted = profile.name if isinstance(profile, RobotProfile) else None
        if wanted is not None and wanted != existing.profile.name:
            raise ConfigError(f"behavior_events: this node already publishes for robot "
                              f"{existing.profile.name!r}; make a BehaviorEvents for another")
    return existing


def trial(target: Any, behavior: str, *, object_id: str = "", label: str = "",
          trial: int | None = None,
          profile: str | RobotProfile | None = None) -> AbstractContextManager[TrialHandle]:
    """``with trial(node, "shake", object_id=..., label=...):`` (see the module docstring).

    ``target`` is a node (events are published) or a :class:`TrialRunner` such as
    :class:`~ikt_ros.rig.table.TrialTableWriter` (rows are written).
    """
    runner = target if isinstance(target, TrialRunner) else events_for(target, profile)
    return runner.trial(behavior, object_id=object_id, label=label, trial=trial)
