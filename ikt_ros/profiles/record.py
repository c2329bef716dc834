"""The ``ros2 bag record`` command line that records exactly what a robot profile needs.

::

    plan = record_plan(load_profile("gizmo.yaml"))
    plan.topics             # {"joint_states": "/gizmo/joints", ...} (streams that are on)
    plan.qos_overrides      # {"/gizmo/joints": {"reliability": "best_effort", ...}, ...}
    plan.command("session_01", "gizmo_qos.yaml")   # ["ros2", "bag", "record", ...]

Topics: every stream of the profile that is on (``topics.*`` not empty), made absolute the way
ROS 2 resolves a relative name in the root namespace. Options as ``ros2 bag record`` of Jazzy
takes them (ros2/rosbag2, branch jazzy, ``ros2bag/ros2bag/verb/record.py``): ``-o``, ``-s mcap``,
``--qos-profile-overrides-path`` and ``--topics`` (positional topics are deprecated there).

QoS overrides (format of ``ros2bag/ros2bag/api/__init__.py``, ``convert_yaml_to_qos_profile``:
per topic ``history``, ``depth``, ``reliability``, ``durability``). The sensor streams
(joint_states, wrench, audio) are recorded **best effort**: a best-effort subscription matches
both best-effort and reliable publishers, so a recorder started before the drivers (which
cannot adapt to a publisher it has not seen yet, and then asks for reliable) still receives
sensor-data-QoS streams. ``audio_info`` and ``events`` are not overridden: the recorder adapts
to their publishers, which keeps a transient-local ``AudioInfo`` (published once) recordable.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import yaml

from ikt_ros.config import RobotProfile

__all__ = ["SENSOR_STREAMS", "RecordPlan", "absolute", "record_plan"]

SENSOR_STREAMS = ("joint_states", "wrench", "audio")
STREAMS = (*SENSOR_STREAMS, "audio_info", "events")
RECORD_DEPTH = 1000
"""Queue depth of the recorder's best-effort subscriptions (about 8 s of 125 Hz joint states)."""


def absolute(topic: str) -> str:
    """A topic name as ROS 2 resolves it in the root namespace (``a/b`` -> ``/a/b``)."""
    return "/" + "/".join(p for p in topic.strip().split("/") if p)


@dataclass(frozen=True)
class RecordPlan:
    """What to record for one profile (see the module docstring)."""

    robot: str
    topics: dict[str, str]
    qos_overrides: dict[str, dict[str, Any]]

    def qos_yaml(self) -> str:
        """The ``--qos-profile-overrides-path`` file's text."""
        head = (f"# ros2 bag record QoS overrides for robot {self.robot} (ikt record-topics):\n"
                "# sensor streams best effort, so that they are recorded whatever their\n"
                "# publishers offer and whenever they start.\n")
        return head + yaml.safe_dump(self.qos_overrides, sort_keys=False)

    def command(self, output: str | None = None, qos_file: str | None = None,
                storage: str = "mcap") -> list[str]:
        """``ros2 bag record`` as an argument list."""
        argv = ["ros2", "bag", "record", "-s", storage]
        if output:
            argv += ["-o", output]
        if qos_file and self.qos_overrides:
            argv += ["--qos-profile-overrides-path", qos_file]
        return [*argv, "--topics", *dict.fromkeys(self.topics.values())]


def record_plan(profile: RobotProfile) -> RecordPlan:
    """The topics and QoS overrides of ``profile`` (streams that are off are left out)."""
    topics = {key: absolute(str(getattr(profile.topics, key)))
              for key in STREAMS if str(getattr(profile.topics, key)).strip()}
    overrides = {
        topics[key]: {"history": "keep_last", "depth": RECORD_DEPTH,
                      "reliability": "best_effort", "durability": "volatile"}
        for key in SENSOR_STREAMS if key in topics
    }
    return RecordPlan(profile.name, topics, overrides)
