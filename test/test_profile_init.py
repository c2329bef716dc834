"""ikt profile init / check and ikt record-topics, on real recordings and on bags written here.

The real ROS 1 bags of ../shared/bags (UBR-1 joint states, TIAGo wrist wrench) are skipped when
absent. The synthetic bag has two wrench topics, joints that vary and joints
that do not, and 44.1 kHz audio with its AudioInfo, to show each choice and each check.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from ikt_ros.cli import main
from ikt_ros.config import load_profile
from ikt_ros.extract import extract_bags
from ikt_ros.io import convert
from ikt_ros.io.bags import BagWriter, read_messages
from ikt_ros.profiles import check_profile, init_profile
from ikt_ros.records import AudioFormat, Context, JointSample, WrenchSample
from ikt_ros.rig import TrialTableWriter, behavior_events
from ikt_ros.transfer import context_notes

SHARED = Path(os.environ.get("IKT_SHARED", Path(__file__).resolve().parents[2] / "shared"))
BAGS = SHARED / "bags"
UBR1 = BAGS / "ubr1_calibration_poses_jointstate.bag"
TIAGO = BAGS / "tiago_wrist_ft_wrench.bag"
needs_bags = pytest.mark.skipif(not (UBR1.is_file() and TIAGO.is_file()),
                                reason="../shared/bags is absent")
UBR1_JOINTS = 15


def _stamps(bag: Path, topic: str) -> np.ndarray:
    return np.array([convert.header_ns(m.msg) for m in read_messages(bag, [topic])])


def _table(path: Path, stamps: np.ndarray, trials: list[tuple[str, str]],
           length_s: float) -> Path:
    """Trials written by the rig's TrialTableWriter, its clock walking through the stamps."""
    now = {"t": int(stamps.min())}
    span = int(stamps.max()) - int(stamps.min())
    gap = (span - len(trials) * length_s * 1e9) / (len(trials) + 1)
    assert gap > 0
    with TrialTableWriter(path, clock=lambda: now["t"]) as table:
        for n, (behavior, label) in enumerate(trials):
            now["t"] = int(stamps.min() + gap * (n + 1) + n * length_s * 1e9)
            with behavior_events.trial(table, behavior, object_id=f"obj{n}", label=label):
                now["t"] += int(length_s * 1e9)
    return path


@needs_bags
def test_real_bags_init_check_extract(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ubr1 = tmp_path / "ubr1.yaml"
    assert main(["profile", "init", str(UBR1), "-o", str(ubr1), "--name", "ubr1"]) == 0
    text = ubr1.read_text()
    first = next(iter(read_messages(UBR1, ["calibration_joint_states"]))).msg
    names = list(first.name)
    assert len(names) == UBR1_JOINTS
    listed = [ln for ln in text.splitlines() if ln.strip().lstrip("# ").startswith("- \"")]
    assert len(listed) == UBR1_JOINTS and all(f'"{n}"' in text for n in names)
    profile = load_profile(str(ubr1))
    assert profile.topics.joint_states == "calibration_joint_states"
    assert profile.topics.wrench == "" and profile.topics.audio == ""
    # Arm joints: effort varies and the name is not a wheel / head / gripper joint.
    assert set(profile.joints) <= set(names)
    arm = {"shoulder_lift_joint", "elbow_flex_joint", "upperarm_roll_joint"}
    assert arm <= set(profile.joints)
    assert not {"head_pan_joint", "torso_lift_joint", "left_gripper_joint",
                "base_l_wheel_joint"} & set(profile.joints)
    assert abs(profile.rates_hz["joint_states"] - 0.1213) < 0.01
    assert main(["profile", "check", str(ubr1), str(UBR1)]) == 0

    tiago = tmp_path / "tiago.yaml"
    assert main(["profile", "init", str(TIAGO), "-o", str(tiago), "--name", "tiago"]) == 0
    tprofile = load_profile(str(tiago))
    assert tprofile.topics.wrench == "/wrist_right_ft" and tprofile.topics.joint_states == ""
    assert tprofile.rates_hz["wrench"] == pytest.approx(50.0, rel=0.02)
    assert main(["profile", "check", str(tiago), str(TIAGO)]) == 0
    capsys.readouterr()
    # Each profile against the other robot's bag says what to fix.
    assert main(["profile", "check", str(tiago), str(UBR1)]) == 1
    out = capsys.readouterr().out
    assert "topics.wrench: /wrist_right_ft is in none of the bags" in out

    # A trial table from the rig helper, then features from each bag with its own profile.
    table = _table(tmp_path / "ubr1.csv", _stamps(UBR1, "calibration_joint_states"),
                   [("push", "green-dices-150g"), ("push", "yellow-empty-22g"),
                    ("lower", "green-dices-150g")], length_s=180.0)
    dataset, summary = extract_bags([UBR1], profile, trial_table=table)
    assert summary.extracted == 3
    block = dataset.block("ubr1", dataset.contexts("ubr1")[-1])
    assert block.X.shape[1] == 10 * len(profile.joints) and np.all(np.isfinite(block.X))
    ttable = _table(tmp_path / "tiago.csv", _stamps(TIAGO, "/wrist_right_ft"),
                    [("shake", "red-rice-50g"), ("shake", "blue-pasta-100g"),
                     ("drop", "red-rice-50g")], length_s=3.0)
    tdata, tsummary = extract_bags([TIAGO], tprofile, trial_table=ttable)
    assert tsummary.extracted == 3
    assert sorted(c.key for c in tdata.contexts("tiago")) == ["drop-force", "shake-force"]
    assert tdata.block("tiago", tdata.contexts("tiago")[0]).X.shape[1] == 30


T0 = 1_760_000_000 * 10**9


def _synthetic_bag(path: Path) -> Path:
    """4 s: joint states 200 Hz (2 arm joints vary, a finger varies, a lift is constant),
    wrench on /gizmo/ft at 100 Hz and a spare wrench topic, 44.1 kHz S16LE audio + AudioInfo."""
    names = ["gz_lift", "gz_shoulder", "gz_elbow", "gz_finger"]
    rng = np.random.default_rng(0)
    fmt = AudioFormat(channels=1, rate_hz=44100, sample_format="S16LE", coding_format="pcm")
    with BagWriter(path, "mcap") as bag:
        bag.add_topic("/gizmo/joints", "sensor_msgs/msg/JointState", "sensor_data")
        bag.add_topic("/gizmo/ft", "geometry_msgs/msg/WrenchStamped", "sensor_data")
        bag.add_topic("/gizmo/ft_raw", "geometry_msgs/msg/WrenchStamped", "sensor_data")
        bag.add_topic("/gizmo/mic", "audio_common_msgs/msg/AudioDataStamped", "sensor_data")
        bag.add_topic("/gizmo/mic_info", "audio_common_msgs/msg/AudioInfo", "latched")
        bag.write("/gizmo/mic_info", T0, convert.audio_info_msg(fmt))
        for i in range(800):
            t = T0 + i * 5_000_000
            effort = np.array([12.0, np.sin(i / 20), 2 * np.cos(i / 30), 0.5 * np.sin(i / 7)])
            sample = JointSample(t, np.zeros(4), np.zeros(4), effort)
            bag.write("/gizmo/joints", t, convert.joint_state_msg(sample, names))
            if i % 2 == 0:
                w = WrenchSample(t, rng.normal(size=3), np.zeros(3))
                bag.write("/gizmo/ft", t, convert.wrench_msg(w))
            if i % 20 == 0:
                bag.write("/gizmo/ft_raw", t, convert.wrench_msg(w))
                pcm = (rng.normal(size=4410) * 1000).astype("<i2").tobytes()
                bag.write("/gizmo/mic", t, convert.audio_msg(pcm, t))
    return path


def test_init_choices_and_check_findings(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    bag = _synthetic_bag(tmp_path / "gizmo_bag")
    result = init_profile([bag], tmp_path / "gizmo.yaml", name="gizmo")
    profile = result.profile
    assert profile.joints == ("gz_shoulder", "gz_elbow")  # lift constant, finger = hand
    assert profile.topics.wrench == "/gizmo/ft"  # the most messages of two
    assert profile.topics.audio == "/gizmo/mic" and profile.topics.audio_info == "/gizmo/mic_info"
    assert profile.topics.events == "/ikt/behavior_events"
    assert profile.rates_hz == {"joint_states": 200.0, "wrench": 100.0, "audio": 44100.0}
    assert profile.features.audio.sample_rate_hz == 44100
    assert profile.features.audio.n_fft == 2048 and profile.features.audio.hop_length == 1024
    text = result.path.read_text()
    assert '# - "gz_lift"' in text and '# - "gz_finger"' in text
    assert '# wrench: "/gizmo/ft_raw"  # also in the bags' in text
    assert "guess:" in text
    assert result.check.ok, result.check.problems
    with pytest.raises(Exception, match="exists already"):
        init_profile([bag], result.path)

    # Break the profile one way at a time; the check names the field and the fix.
    def broken(**changes: object) -> Path:
        data = yaml.safe_load(text)
        for key, value in changes.items():
            section, _, field = key.partition("__")
            data[section][field] = value
        path = tmp_path / f"broken{len(list(tmp_path.glob('broken*')))}.yaml"
        path.write_text(yaml.safe_dump(data))
        return path

    cases = {
        "topics.wrench: /gizmo/joints is sensor_msgs/msg/JointState in the bags, expected "
        "geometry_msgs/msg/WrenchStamped": broken(topics__wrench="/gizmo/joints"),
        "topics.joint_states: /joint_states is in none of the bags; the bags have it on "
        "/gizmo/joints (800 messages)": broken(topics__joint_states="/joint_states"),
        "features.joints: gz_wrist never named on /gizmo/joints":
            broken(features__joints=["gz_shoulder", "gz_wrist"]),
        "rates_hz.wrench: 300 Hz, but /gizmo/ft runs at 100 Hz": broken(rates_hz__wrench=300.0),
    }
    for expected, path in cases.items():
        checked = check_profile(str(path), [bag])
        assert not checked.ok and any(expected in p for p in checked.problems), checked.problems
    capsys.readouterr()
    assert main(["profile", "check", str(cases[next(iter(cases))]), str(bag), "--json"]) == 1
    report = json.loads(capsys.readouterr().out)
    assert report["ok"] is False and len(report["problems"]) == 1
    # A schema error is the loader's (ConfigError, exit 2), before any bag is read.
    assert main(["profile", "check", str(broken(features__audio={"n_fft": -1})), str(bag)]) == 2
    assert "n_fft" in capsys.readouterr().err
    # The profile alone: valid.
    assert main(["profile", "check", str(result.path)]) == 0


def test_record_topics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = _synthetic_bag(tmp_path / "gizmo_bag")
    profile = init_profile([bag], tmp_path / "gizmo.yaml", name="gizmo").path
    qos = tmp_path / "qos.yaml"
    assert main(["record-topics", "--robot", str(profile), "-o", "session1", "--qos-file",
                 str(qos), "--json"]) == 0
    plan = json.loads(capsys.readouterr().out)
    command = plan["command"]
    assert command[:3] == ["ros2", "bag", "record"]
    topics = command[command.index("--topics") + 1:]
    assert topics == ["/gizmo/joints", "/gizmo/ft", "/gizmo/mic", "/gizmo/mic_info",
                      "/ikt/behavior_events"]
    assert command[command.index("--qos-profile-overrides-path") + 1] == str(qos)
    overrides = yaml.safe_load(qos.read_text())
    assert set(overrides) == {"/gizmo/joints", "/gizmo/ft", "/gizmo/mic"}
    assert all(o["reliability"] == "best_effort" and o["history"] == "keep_last"
               for o in overrides.values())
    # A stream that is off is not recorded; a relative name is made absolute.
    data = yaml.safe_load(profile.read_text())
    data["topics"].update({"audio": "", "audio_info": "", "joint_states": "gizmo/joints"})
    off = tmp_path / "off.yaml"
    off.write_text(yaml.safe_dump(data))
    assert main(["record-topics", "--robot", str(off), "--qos-file", str(qos),
                 "--overwrite"]) == 0
    line = capsys.readouterr().out.strip().splitlines()[-1]
    assert line.endswith("--topics /gizmo/joints /gizmo/ft /ikt/behavior_events")
    assert main(["record-topics", "--robot", str(profile), "--qos-file", str(qos)]) == 2


def test_init_from_two_bags_and_context_notes(tmp_path: Path) -> None:
    """Topics are pooled over bags; one missing from a bag is a note, not a problem."""
    full = _synthetic_bag(tmp_path / "full")
    with BagWriter(tmp_path / "j", "mcap") as bag:
        bag.add_topic("gizmo/joints", "sensor_msgs/msg/JointState", "sensor_data")
        for i in range(100):
            effort = np.array([12.0, np.sin(i / 5), np.cos(i / 5), 0.0])
            sample = JointSample(T0 + i * 5_000_000, np.zeros(4), np.zeros(4), effort)
            bag.write("gizmo/joints", sample.t_ns, convert.joint_state_msg(
                sample, ["gz_lift", "gz_shoulder", "gz_elbow", "gz_finger"]))
    joints_only = tmp_path / "j"
    result = init_profile([full, joints_only], tmp_path / "two.yaml", name="gizmo")
    assert result.profile.topics.joint_states == "/gizmo/joints"  # one topic, either spelling
    assert result.survey.topics["/gizmo/joints"].count == 900
    assert result.check.ok
    assert any(f"topics.wrench: /gizmo/ft is not in {joints_only}" in n
               for n in result.check.notes)

    target = [Context(b, m) for b in ("shake", "hold") for m in ("effort", "force")]
    source = [Context(b, m) for b in ("shake", "push") for m in ("audio", "effort", "force")]
    assert context_notes(target, source) == [
        "source behavior(s) push not in the target: skipped",
        "source modality(s) audio not in the target: skipped",
        "target context(s) hold-effort, hold-force not in the source: not trained "
        "(--method baseline trains them from the target alone)",
    ]
