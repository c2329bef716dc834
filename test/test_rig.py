"""ikt_ros.rig: a behavior script publishes its own events, through the offline host.

The script node plays a small simulated arm: it drives ``/clock`` (so its node clock is sim
time), publishes joint states whose effort follows the held object's mass, and wraps every
behavior in ``behavior_events.trial``. The real ``feature_extractor`` node cuts the trials; one
behavior raises mid-way (ABORT) and is retried. Without ROS, the same ``trial`` writes a trial
table that ``extract_bags`` reads against a bag written from the same samples.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from ikt_ros.config import load_profile
from ikt_ros.errors import ConfigError
from ikt_ros.extract import extract_bags
from ikt_ros.io import convert
from ikt_ros.io.bags import BagWriter
from ikt_ros.nodes.feature_extractor import FeatureExtractor
from ikt_ros.records import EventPhase, JointSample
from ikt_ros.replay import Recorder
from ikt_ros.rig import TrialTableWriter, behavior_events
from ikt_ros.runtime import NodeBase, OfflineHost, reliable, sensor_data
from ikt_ros.trial_table import read_trial_table

JOINTS = ("rig_pan", "rig_lift", "rig_wrist")
RATE_HZ = 50.0
START_NS = 1_750_000_000 * 10**9
MASS = {"red-rice-50g": 0.05, "blue-marbles-150g": 0.15}


def _profile(tmp_path: Path) -> Path:
    path = tmp_path / "rig.yaml"
    path.write_text(yaml.safe_dump({
        "robot": "rig",
        "topics": {"joint_states": "/rig/joints", "wrench": "", "audio": "", "audio_info": "",
                   "events": "/rig/behaviors"},
        "rates_hz": {"joint_states": RATE_HZ},
        "max_trial_s": 10.0,
        "features": {"joints": list(JOINTS)},
    }))
    return path


def _effort(t_ns: int, mass: float) -> np.ndarray:
    phase = (t_ns - START_NS) / 1e9
    return np.array([0.1 * np.sin(phase), 9.81 * mass * 4.0 + 0.05 * np.cos(3 * phase),
                     9.81 * mass + 0.01 * np.sin(5 * phase)])


class Arm(NodeBase):
    """A behavior script's robot: sim clock, joint states, events through the rig helper."""

    NODE_NAME = "behavior_script"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.profile = load_profile(self.declare_parameter("robot_profile", "").value)
        self.clock_pub = self.create_publisher(self.get_message("rosgraph_msgs/msg/Clock"),
                                               "/clock", reliable(10))
        self.joint_pub = self.create_publisher(self.get_message("sensor_msgs/msg/JointState"),
                                               self.profile.topics.joint_states, sensor_data(50))
        self.t_ns = START_NS
        self.mass = 0.0
        self.samples: list[JointSample] = []

    def move(self, seconds: float) -> None:
        """Run the arm for ``seconds``: one clock tick and one joint state per period."""
        assert self.host is not None
        step = round(1e9 / RATE_HZ)
        for _ in range(round(seconds * RATE_HZ)):
            self.t_ns += step
            self.clock_pub.publish(self.get_message("rosgraph_msgs/msg/Clock")(
                clock=convert.time_msg(self.t_ns, self.get_message)))
            effort = _effort(self.t_ns, self.mass)
            sample = JointSample(self.t_ns, np.zeros(3), np.zeros(3), effort)
            self.samples.append(sample)
            msg = convert.joint_state_msg(sample, JOINTS, lookup=self.get_message)
            self.joint_pub.publish(msg)
            self.host.spin_until_idle()


class EventLog(NodeBase):
    """Keeps every BehaviorEvent of the rig's events topic."""

    NODE_NAME = "event_log"

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)
        self.events: list[Any] = []
        self.create_subscription(self.get_message("ikt_ros_msgs/msg/BehaviorEvent"),
                                 "/rig/behaviors", self.events.append, reliable(100))


def behavior_script(arm: Arm) -> list[tuple[str, str, int]]:
    """Two objects x (shake, hold); the drop on the second raises mid-way and is retried."""
    done = []
    arm.move(0.2)  # the sim clock reads 0 until the first /clock message, as in ROS
    for n, label in enumerate(MASS):
        arm.mass = MASS[label]
        for behavior in ("shake", "hold"):
            with behavior_events.trial(arm, behavior, object_id=f"cup-{n}", label=label) as t:
                arm.move(1.0)
            done.append((behavior, label, t.trial))
            arm.move(0.3)
    with (pytest.raises(RuntimeError, match="gripper slipped"),
          behavior_events.trial(arm, "drop", object_id="cup-1", label="blue-marbles-150g")):
        arm.move(0.5)
        raise RuntimeError("gripper slipped")
    arm.move(0.3)
    with behavior_events.trial(arm, "drop", object_id="cup-1", label="blue-marbles-150g") as t:
        arm.move(1.0)
    done.append(("drop", "blue-marbles-150g", t.trial))
    arm.move(1.0)  # let the extractor's reorder window pass the last END
    return done


def test_behavior_script_through_offline_host(tmp_path: Path) -> None:
    profile = str(_profile(tmp_path))
    host = OfflineHost(parameters={
        "behavior_script": {"robot_profile": profile, "use_sim_time": True},
        "feature_extractor": {"robot_profile": profile, "use_sim_time": True,
                              "modalities": "effort"},
    })
    host.add_node(FeatureExtractor)
    recorder = host.add_node(Recorder)
    log = host.add_node(EventLog)
    arm = host.add_node(Arm)
    done = behavior_script(arm)
    host.flush()

    phases = [(e.behavior, e.object_label, e.object_id, e.trial, EventPhase(e.phase))
              for e in log.events]
    assert phases[-4:] == [
        ("drop", "blue-marbles-150g", "cup-1", 0, EventPhase.START),
        ("drop", "blue-marbles-150g", "cup-1", 0, EventPhase.ABORT),
        ("drop", "blue-marbles-150g", "cup-1", 0, EventPhase.START),
        ("drop", "blue-marbles-150g", "cup-1", 0, EventPhase.END),
    ]
    assert {e.robot for e in log.events} == {"rig"}
    stamps = [convert.header_ns(e) for e in log.events]
    assert stamps == sorted(stamps)
    # Stamped with the node's sim clock: the last /clock tick before entering / leaving.
    step = round(1e9 / RATE_HZ)
    assert stamps[:2] == [START_NS + 10 * step, START_NS + 60 * step]

    got = sorted((m.behavior, m.object_label, m.trial) for m in recorder.features)
    assert got == sorted(done) and len(got) == 5  # the aborted drop gave no trial
    for msg in recorder.features:
        assert [f.name for f in msg.modalities] == ["effort"]
        data = np.asarray(msg.modalities[0].data)
        assert data.shape == (10 * len(JOINTS),) and np.all(np.isfinite(data))
    # The lift joint's effort follows the mass: the 150 g object's trials are heavier.
    lift = {(m.behavior, m.object_label): float(np.asarray(m.modalities[0].data)[1::3].mean())
            for m in recorder.features}
    assert lift[("shake", "blue-marbles-150g")] > lift[("shake", "red-rice-50g")] + 2.0


def test_trial_table_without_ros_extracts(tmp_path: Path) -> None:
    """No ROS: the same trial() writes a table; extract_bags cuts a bag with it."""
    profile = load_profile(str(_profile(tmp_path)))
    arm_clock = {"t": START_NS}
    samples: list[JointSample] = []
    mass = {"m": 0.0}

    def run(seconds: float) -> None:
        for _ in range(round(seconds * RATE_HZ)):
            arm_clock["t"] += round(1e9 / RATE_HZ)
            samples.append(JointSample(arm_clock["t"], np.zeros(3), np.zeros(3),
                                       _effort(arm_clock["t"], mass["m"])))

    table_path = tmp_path / "trials.csv"
    with TrialTableWriter(table_path, robot="rig", clock=lambda: arm_clock["t"]) as table:
        for label in MASS:
            mass["m"] = MASS[label]
            with behavior_events.trial(table, "shake", object_id=f"id-{label}", label=label):
                run(1.0)
            run(0.2)
        with (pytest.raises(ValueError, match="object dropped"),
              behavior_events.trial(table, "hold", label="red-rice-50g")):
            run(0.4)
            raise ValueError("object dropped")
        with behavior_events.trial(table, "hold", label="red-rice-50g") as t:
            run(1.0)
        assert t.trial == 0 and table.aborted == 1 and table.rows == 3
    text = table_path.read_text()
    assert text.splitlines()[0] == "start_s,end_s,behavior,object,trial,object_id"
    assert "# ABORT (ValueError: object dropped): " in text
    rows = read_trial_table(table_path)
    assert [(r.behavior, r.object_label, r.trial) for r in rows] == [
        ("shake", "red-rice-50g", 0), ("shake", "blue-marbles-150g", 0),
        ("hold", "red-rice-50g", 0)]
    assert rows[0].object_id == "id-red-rice-50g"

    bag = tmp_path / "rig_bag"
    with BagWriter(bag, "mcap") as writer:
        writer.add_topic("/rig/joints", "sensor_msgs/msg/JointState", "sensor_data")
        for s in samples:
            writer.write("/rig/joints", s.t_ns, convert.joint_state_msg(s, JOINTS))
    dataset, summary = extract_bags([bag], profile, trial_table=table_path)
    assert summary.extracted == 3
    assert sorted(c.key for c in dataset.contexts("rig")) == ["hold-effort", "shake-effort"]
    assert dataset.block("rig", dataset.contexts("rig")[0]).X.shape[1] == 10 * len(JOINTS)


def test_rig_refuses_bad_use(tmp_path: Path) -> None:
    profile = str(_profile(tmp_path))
    host = OfflineHost(parameters={"behavior_script": {"robot_profile": profile}})
    arm = host.add_node(Arm)
    log = host.add_node(EventLog)
    with (pytest.raises(ConfigError, match="expected one of"),
          behavior_events.trial(arm, "juggle", label="red-rice-50g")):
        pass
    with (behavior_events.trial(arm, "shake", label="red-rice-50g"),
          pytest.raises(ConfigError, match="still open"),
          behavior_events.trial(arm, "hold", label="red-rice-50g")):
        pass
    host.spin_until_idle()
    assert [EventPhase(e.phase) for e in log.events] == [EventPhase.START, EventPhase.END]
    # The node's robot_profile parameter was used, and the publisher is kept per node.
    assert behavior_events.events_for(arm).profile.name == "rig"
    assert behavior_events.events_for(arm) is behavior_events.events_for(arm)
    # A node without a profile parameter and no profile= is told what to give.
    bare = OfflineHost().add_node(EventLog)
    with pytest.raises(ConfigError, match="robot_profile"):
        behavior_events.trial(bare, "shake")
    with pytest.raises(ConfigError, match="exists already"):
        (tmp_path / "t.csv").write_text("x")
        TrialTableWriter(tmp_path / "t.csv")
