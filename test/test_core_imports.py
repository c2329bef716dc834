"""No ikt_ros module imports rclpy, launch or a generated ROS interface package.

Every module of the package (the nodes and the rclpy glue included: they import rclpy only
inside ``main()``) is imported in a fresh interpreter whose ``sys.meta_path`` starts with a
finder that refuses, and records, any attempt to import rclpy, launch, launch_ros, rosidl*,
``*_msgs``, ``*_srvs`` or ``*_interfaces``. Then the offline host and message lookup are used a
little, which must not try either.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

SCRIPT = textwrap.dedent(
    """
    import importlib, json, pkgutil, sys

    def blocked(name):
        top = name.partition(".")[0]
        return (top in ("rclpy", "launch", "launch_ros") or top.startswith("rosidl")
                or top.endswith(("_msgs", "_srvs", "_interfaces")))

    class Blocker:
        attempts = []

        def find_spec(self, name, path=None, target=None):
            if blocked(name):
                self.attempts.append(name)
                raise ModuleNotFoundError(f"blocked by the test: {name}", name=name)
            return None

    blocker = Blocker()
    sys.meta_path.insert(0, blocker)
    import ikt_ros
    names = sorted(m.name for m in pkgutil.walk_packages(ikt_ros.__path__, "ikt_ros."))
    for name in names:
        importlib.import_module(name)
    at_import = list(blocker.attempts)

    from ikt_ros.runtime import OfflineHost, get_message, ros_available
    from ikt_ros.nodes.transfer_node import TransferNode
    cls = get_message("sensor_msgs/msg/JointState")
    host = OfflineHost()
    host.add_node(TransferNode)
    host.spin_until_idle()
    try:
        import rclpy  # noqa: F401
        blocker_works = False
    except ImportError:
        blocker_works = True
    print(json.dumps({
        "modules": names,
        "at_import": at_import,
        "loaded": sorted(m for m in sys.modules if blocked(m)),
        "ros_available": ros_available(),
        "class_module": cls.__module__,
        "blocker_works": blocker_works,
    }))
    """
)


def test_core_never_imports_ros() -> None:
    env = {k: v for k, v in os.environ.items() if k != "IKT_ROS_BACKEND"}
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, "-c", SCRIPT], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr[-4000:]
    report = json.loads(proc.stdout.strip().splitlines()[-1])
    modules = set(report["modules"])
    assert {"ikt_ros.runtime.offline", "ikt_ros.runtime.rclpy_host", "ikt_ros.replay",
            "ikt_ros.nodes.feature_extractor", "ikt_ros.nodes.transfer_node",
            "ikt_ros.nodes.bag_replay", "ikt_ros.cli"} <= modules
    assert report["at_import"] == [], "tried to import ROS while importing ikt_ros"
    assert report["loaded"] == []
    assert report["blocker_works"]
    assert report["ros_available"] is False
    assert report["class_module"].startswith("rosbags.")
