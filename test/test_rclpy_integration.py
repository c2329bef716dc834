"""The node suite under real rclpy (issue 12 item 8): needs a sourced ROS 2 Jazzy workspace.

Skipped where rclpy or the generated ``ikt_ros_msgs`` cannot be imported (as on our Debian
machines) unless ``IKT_ROS_REQUIRE_RCLPY=1`` (the ros2 GitHub workflow sets it), where a
missing import is a failure, so the job cannot pass by skipping.

It starts bag_replay, feature_extractor and transfer_node as separate processes (their
``main()``: what ``ros2 run`` runs) on a small simulated UR5 bag with a small bundle, on a
ROS domain of its own, and checks from an rclpy node in this process that

- bag_replay waits for the pipeline (``wait_for_subscribers``) and exits 0 at the bag's end;
- every completed trial (a TrialFeatures message) yields a PropertyPrediction, the last one
  included (the end-of-stream marker);
- ``/predict_properties`` answers LATEST and NAMED requests from an rclpy client;
- ``/diagnostics`` carries the status of all three nodes;
- the extractor and transfer node exit 0 on SIGINT;
- start-up failures exit with one line and their code: a missing bag 5, ``-p rate:=1`` on a
  float parameter (rclpy's ``InvalidParameterTypeException``) 2.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import test_nodes_support as support

REQUIRED = os.environ.get("IKT_ROS_REQUIRE_RCLPY") == "1"
try:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from ikt_ros_msgs.msg import PropertyPrediction, TrialFeatures
    from ikt_ros_msgs.srv import PredictProperties
    from rclpy.node import Node
    from rclpy.qos import QoSProfile
except ImportError as err:  # pragma: no cover - depends on the machine
    if REQUIRED:
        raise
    pytest.skip(f"needs a sourced ROS 2 Jazzy with ikt_ros_msgs built ({err})",
                allow_module_level=True)

REPO = Path(__file__).resolve().parents[1]
NS = 1_000_000_000


def _node_cmd(executable: str, params: dict[str, Any]) -> list[str]:
    args = [sys.executable, "-c",
            f"import sys; from ikt_ros.nodes.{executable} import main; sys.exit(main())",
            "--ros-args"]
    for key, value in params.items():
        text = str(value).lower() if isinstance(value, bool) else str(value)
        args += ["-p", f"{key}:={text}"]
    return args


@pytest.fixture(scope="module")
def domain() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(60 + os.getpid() % 40)  # away from other runs on the machine
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _start(executable: str, params: dict[str, Any], env: dict[str, str],
           log: Path) -> subprocess.Popen[bytes]:
    handle = log.open("wb")
    return subprocess.Popen(_node_cmd(executable, params), env=env, stdout=handle,
                            stderr=subprocess.STDOUT)


class Observer(Node):  # type: ignore[misc]
    """Keeps TrialFeatures, PropertyPredictions and diagnostics; calls the service."""

    def __init__(self) -> None:
        super().__init__("ikt_integration_observer")
        qos = QoSProfile(depth=100)
        self.features: list[Any] = []
        self.predictions: list[Any] = []
        self.statuses: dict[str, Any] = {}
        self.create_subscription(TrialFeatures, "/ikt/trial_features", self.features.append, qos)
        self.create_subscription(PropertyPrediction, "/ikt/predictions",
                                 self.predictions.append, qos)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, qos)
        self.client = self.create_client(PredictProperties, "/predict_properties")

    def _on_diagnostics(self, msg: Any) -> None:
        for status in msg.status:
            self.statuses[status.name] = status


def _spin_until(node: Any, done: Callable[[], bool], timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if done():
            return True
    return done()


def _call(node: Any, mode: int, **fields: Any) -> Any:
    request = PredictProperties.Request()
    request.mode = mode
    for key, value in fields.items():
        setattr(request, key, value)
    future = node.client.call_async(request)
    assert _spin_until(node, future.done, 20.0), "no answer from /predict_properties"
    return future.result()


def _stop(process: subprocess.Popen[bytes]) -> int:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
            return -9
    return int(process.returncode)


def test_pipeline_under_rclpy(tmp_path: Path, domain: dict[str, str]) -> None:
    bag = support.sim_bag(tmp_path)
    bundle = support.sim_bundle(tmp_path)
    trials = len(support.events_of(bag)) // 2
    topics = support.profile().topics
    wait = ",".join([topics.joint_states, topics.wrench, topics.audio, topics.audio_info,
                     topics.events, "/ikt/end_of_stream", "/ikt/trial_features"])
    os.environ["ROS_DOMAIN_ID"] = domain["ROS_DOMAIN_ID"]
    rclpy.init()
    observer = Observer()
    processes: dict[str, subprocess.Popen[bytes]] = {}
    try:
        processes["transfer_node"] = _start("transfer_node", {
            "bundle_path": str(bundle), "use_sim_time": True}, domain, tmp_path / "transfer.log")
        processes["feature_extractor"] = _start("feature_extractor", {
            "robot_profile": "ur5", "use_sim_time": True}, domain, tmp_path / "extractor.log")
        # The observer also subscribes to /ikt/trial_features: make sure the transfer node
        # and the extractor are up, so that bag_replay's own wait is about the sensor topics.
        assert observer.client.wait_for_service(timeout_sec=120.0), "no transfer_node"
        assert _spin_until(observer, lambda: observer.count_publishers("/ikt/trial_features")
                           > 0, 60.0), "no feature_extractor"
        processes["bag_replay"] = _start("bag_replay", {
            "bag_path": str(bag), "rate": 2.0, "wait_for_subscribers": True,
            "wait_topics": wait, "wait_timeout_s": 60.0, "start_delay_s": 0.5},
            domain, tmp_path / "replay.log")
        replay = processes["bag_replay"]
        assert _spin_until(observer, lambda: replay.poll() is not None, 180.0), "replay hangs"
        assert replay.returncode == 0, (tmp_path / "replay.log").read_text()
        _spin_until(observer, lambda: len(observer.predictions) >= trials, 30.0)
        logs = "\n".join(p.read_text(errors="replace") for p in tmp_path.glob("*.log"))
        assert len(observer.features) == trials, logs
        assert len(observer.predictions) == len(observer.features), logs
        stamps = {(f.behavior, f.trial, f.object_label) for f in observer.features}
        assert {(p.behavior, p.trial, p.object_label) for p in observer.predictions} == stamps

        assert observer.client.wait_for_service(timeout_sec=10.0)
        latest = _call(observer, PredictProperties.Request.LATEST)
        assert latest.success, latest.message
        last = observer.features[-1]
        assert (latest.prediction.behavior, latest.prediction.trial) == (last.behavior,
                                                                         last.trial)
        first = observer.features[0]
        named = _call(observer, PredictProperties.Request.NAMED, behavior=first.behavior,
                      trial=first.trial, object_label=first.object_label)
        assert named.success, named.message
        assert named.prediction.object_label == first.object_label
        missing = _call(observer, PredictProperties.Request.NAMED, behavior="no-such",
                        trial=99)
        assert not missing.success and "no trial no-such/99" in missing.message

        names = {"ikt_ros: feature_extractor", "ikt_ros: transfer_node", "ikt_ros: bag_replay"}

        def extractor_values() -> dict[str, str]:
            status = observer.statuses.get("ikt_ros: feature_extractor")
            return {kv.key: kv.value for kv in status.values} if status is not None else {}

        # diagnostics run on the wall clock: they go on after the bag (and /clock) ended
        _spin_until(observer, lambda: names <= set(observer.statuses) and extractor_values().get(
            "end-of-stream markers") == "1", 10.0)
        assert names <= set(observer.statuses), sorted(observer.statuses)
        values = extractor_values()
        assert values.get("trials published") == str(trials), values
        assert values.get("end-of-stream markers") == "1", values
    finally:
        codes = {name: _stop(p) for name, p in processes.items()}
        observer.destroy_node()
        rclpy.try_shutdown()
    assert codes == dict.fromkeys(processes, 0), codes


@pytest.mark.parametrize(("params", "code", "text"), [
    ({"bag_path": "/nonexistent/bag"}, 5, "bag_replay: error: "),
    ({"bag_path": "/nonexistent/bag", "rate": 1}, 2, "bag_replay: error: "),
    # a ParameterDescriptor range refuses the override at declaration (rclpy/rclpy/node.py)
    ({"bag_path": "/nonexistent/bag", "rate": -1.0}, 2, "bag_replay: error: "),
], ids=["missing-bag", "int-for-float", "out-of-range"])
def test_start_up_failures_exit_with_one_line(tmp_path: Path, domain: dict[str, str],
                                              params: dict[str, Any], code: int,
                                              text: str) -> None:
    result = subprocess.run(_node_cmd("bag_replay", params), env=domain, capture_output=True,
                            timeout=120, check=False)
    err = result.stderr.decode(errors="replace")
    assert result.returncode == code, err
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1].startswith(text), err
