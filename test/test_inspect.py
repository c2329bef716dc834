"""``ikt inspect``: report contents, problems found, JSON fields and exit codes."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ikt_ros import cli
from ikt_ros.io import convert
from ikt_ros.io.bags import BagWriter, write_bag
from ikt_ros.io.inspect import format_report, inspect_bag
from ikt_ros.records import AudioFormat, JointSample, WrenchSample

T0 = 1_700_000_000_000_000_000
JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
          "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
SHARED = Path(os.environ.get("IKT_SHARED", Path(__file__).resolve().parents[2] / "shared"))


@pytest.fixture
def ikt(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> Any:
    """Run ``ikt inspect ...`` through the real CLI entry point; returns (code, out, err)."""
    monkeypatch.setattr(cli, "COMMANDS", ("inspect",))  # other commands may not exist yet

    def run(*argv: str) -> tuple[int, str, str]:
        code = cli.main(["inspect", *argv])
        out, err = capsys.readouterr()
        return code, out, err

    return run


def healthy_messages(n: int = 250, period_ns: int = 8_000_000) -> list[tuple[str, str, int, Any]]:
    rng = np.random.default_rng(5)
    msgs: list[tuple[str, str, int, Any]] = [
        ("/audio/audio_info", "audio_common_msgs/msg/AudioInfo", T0,
         convert.audio_info_msg(AudioFormat(1, 16000, "S16LE", "wave")))]
    for i in range(n):
        t = T0 + i * period_ns
        sample = JointSample(t, rng.normal(size=6), rng.normal(size=6), rng.normal(size=6))
        msgs.append(("/joint_states", "sensor_msgs/msg/JointState", t + 1000,
                     convert.joint_state_msg(sample, JOINTS)))
        wrench = WrenchSample(t, rng.normal(size=3), rng.normal(size=3))
        msgs.append(("/wrench", "geometry_msgs/msg/WrenchStamped", t + 2000,
                     convert.wrench_msg(wrench)))
    return msgs


def test_healthy_bag_exit_zero_and_json(tmp_path: Path, ikt: Any) -> None:
    path = write_bag(tmp_path / "bag", healthy_messages())
    code, out, _ = ikt(str(path), "--json")
    assert code == 0
    report = json.loads(out)
    assert report["healthy"] is True
    assert report["problems"] == []
    assert report["format"] == "rosbag2-mcap"
    assert report["message_count"] == 501
    assert report["duration_s"] == pytest.approx(249 * 0.008, abs=1e-5)
    topics = {t["topic"]: t for t in report["topics"]}
    assert set(topics) == {"/audio/audio_info", "/joint_states", "/wrench"}
    joint = topics["/joint_states"]
    assert joint["msgtype"] == "sensor_msgs/msg/JointState"
    assert joint["count"] == 250
    assert joint["rate_hz"] == pytest.approx(125.0)
    assert joint["median_period_s"] == pytest.approx(0.008)
    assert joint["gaps"] == 0 and joint["stamps_out_of_order"] == 0
    for key in ("known", "first_ns", "last_ns", "max_gap_s", "undecodable", "problems"):
        assert key in joint
    code, text, _ = ikt(str(path))
    assert code == 0
    assert "/joint_states" in text and "125" in text and "healthy" in text


def test_problems_are_found(tmp_path: Path, ikt: Any) -> None:
    msgs = healthy_messages()
    # A 0.2 s hole in /wrench, and one joint state stamped before its predecessor.
    msgs = [m for m in msgs if not (m[0] == "/wrench" and T0 + 0.5e9 < m[2] < T0 + 0.7e9)]
    index = next(i for i, m in enumerate(msgs) if m[0] == "/joint_states" and m[2] > T0 + 1e9)
    topic, msgtype, t, _ = msgs[index]
    back = JointSample(t - 12_000_000, np.zeros(6), np.zeros(6), np.zeros(6))
    msgs[index] = (topic, msgtype, t, convert.joint_state_msg(back, JOINTS))
    path = tmp_path / "bag"
    with BagWriter(path, "sqlite3") as writer:
        writer.add_topic("/ikt/behavior_events", "ikt_ros_msgs/msg/BehaviorEvent")
        writer.add_topic("/audio/audio_info", "audio_common_msgs/msg/AudioInfo")
        writer.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        writer.add_topic("/wrench", "geometry_msgs/msg/WrenchStamped")
        for topic, _, t_ns, msg in msgs:
            if topic == "/audio/audio_info":
                msg = convert.audio_info_msg(AudioFormat(1, 16000, "S16LE", "opus"))
            writer.write(topic, t_ns, msg)
    code, out, _ = ikt(str(path), "--json")
    assert code == 1
    report = json.loads(out)
    assert report["healthy"] is False
    problems = "\n".join(report["problems"])
    assert "/ikt/behavior_events: no messages" in problems
    assert "/wrench: 1 gaps longer than 5x the median period" in problems
    assert "/joint_states: header stamps go backwards 1 times" in problems
    assert "'opus' audio cannot be decoded" in problems  # mp3 is decoded (issue 12)
    topics = {t["topic"]: t for t in report["topics"]}
    assert topics["/wrench"]["max_gap_s"] == pytest.approx(0.208, abs=1e-6)
    code, text, _ = ikt(str(path))
    assert code == 1 and "problems (4)" in text


def test_robot_profile_checks(tmp_path: Path) -> None:
    from ikt_ros.config import load_profile

    slow = [m for m in healthy_messages(period_ns=20_000_000) if m[0] != "/wrench"]
    path = write_bag(tmp_path / "bag", slow)
    report = inspect_bag(path, profile=load_profile("ur5"))
    problems = "\n".join(report.problems)
    assert "/wrench: missing (wrench topic of robot ur5)" in problems
    assert "/ikt/behavior_events: missing" in problems
    assert "/joint_states: rate 50 Hz is more than 20% away from the nominal 125 Hz" in problems
    assert "problems (" in format_report(report)


def test_unreadable_bag_one_line_and_exit_code(tmp_path: Path, ikt: Any) -> None:
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"definitely not a bag")
    code, out, err = ikt(str(junk))
    assert code == 5
    assert out == ""
    assert err.count("\n") == 1
    assert err.startswith("ikt inspect: error: ") and "junk.mcap" in err
    code, _, err = ikt(str(tmp_path / "missing"))
    assert code == 5 and "no such file" in err


def test_truncated_mcap_exit_code_and_recover(tmp_path: Path, ikt: Any) -> None:
    msgs = [("/audio", "audio_common_msgs/msg/AudioDataStamped", T0 + i * 10**7,
             convert.audio_msg(bytes(8000), T0 + i * 10**7)) for i in range(400)]
    path = write_bag(tmp_path / "bag", msgs)
    (inner,) = path.glob("*.mcap")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(inner.read_bytes()[:2_500_000])
    code, _, err = ikt(str(cut))
    assert code == 6 and "truncated" in err
    code, out, _ = ikt(str(cut), "--recover", "--json")
    assert code == 6  # read in part: the exit status says data was lost
    report = json.loads(out)
    assert report["recovered"] is True and report["data_lost"] is True
    assert 0 < report["topics"][0]["count"] < 400
    assert report["lost_messages"] > 0
    assert any("cut off" in p and "messages lost" in p for p in report["problems"])


@pytest.mark.real_data
@pytest.mark.skipif(not (SHARED / "bags" / "SOURCES.md").is_file(), reason="no ../shared")
def test_real_ros1_bag_report(ikt: Any) -> None:
    code, out, _ = ikt(str(SHARED / "bags" / "tiago_wrist_ft_wrench.bag"), "--json")
    report = json.loads(out)
    (topic,) = report["topics"]
    assert topic["topic"] == "/wrist_right_ft"
    assert topic["count"] == 576
    assert 40 < topic["rate_hz"] < 60
    assert report["format"] == "rosbag1"
    assert 11.0 < report["duration_s"] < 12.0
    assert code in (0, 1)
