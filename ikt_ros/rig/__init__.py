"""Helpers for the robot's own behavior scripts: behavior events and trial tables.

::

    from ikt_ros.rig import behavior_events, TrialTableWriter

    with behavior_events.trial(node, "shake", object_id="cup-3", label="red-rice-50g"):
        ...                                    # START, then END (or ABORT on an exception)

- :mod:`~ikt_ros.rig.behavior_events`: publish ``BehaviorEvent`` from a node (rclpy or offline);
- :mod:`~ikt_ros.rig.table`: :class:`TrialTableWriter`, the same ``trial()`` without ROS;
- :mod:`~ikt_ros.rig.runner`: the shared bookkeeping (trial indices, nesting, ABORT).

The package imports no ROS module; a plain ``rclpy.node.Node`` is handled through
:mod:`ikt_ros.runtime.rclpy_host` when one is passed in.
"""

from ikt_ros.rig import behavior_events
from ikt_ros.rig.behavior_events import BehaviorEvents
from ikt_ros.rig.runner import TrialHandle, TrialRunner
from ikt_ros.rig.table import TrialTableWriter

__all__ = ["BehaviorEvents", "TrialHandle", "TrialRunner", "TrialTableWriter", "behavior_events"]
