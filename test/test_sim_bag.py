"""Simulated sessions written to rosbag2 bags (MCAP, sqlite3) and read back; the CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ikt_ros.cli import main
from ikt_ros.config import load_profile
from ikt_ros.errors import BagError, ConfigError
from ikt_ros.io import convert
from ikt_ros.io.bags import BagReader
from ikt_ros.records import EventPhase
from ikt_ros.sim.bag import write_bag
from ikt_ros.sim.session import simulate

OBJECTS = ["red-marbles-100g", "blue-empty-22g"]
BEHAVIORS = ["hold", "drop"]


@pytest.mark.parametrize(
    ("robot", "storage", "compress"),
    [("ur5", "mcap", True), ("baxter", "sqlite3", False), ("baxter", "mcap", False)],
)
def test_bag_round_trip(tmp_path: Path, robot: str, storage: str, compress: bool) -> None:
    profile = load_profile(robot)
    segments = list(simulate(robot, OBJECTS, BEHAVIORS, trials=2, seed=3))
    path = tmp_path / "session"
    summary = write_bag(path, profile, segments, storage=storage,  # type: ignore[arg-type]
                        compress=compress)
    assert summary.trials == len(segments) == 8
    assert summary.size_bytes > 0
    topics = profile.topics
    n_joint = sum(s.joint_t_ns.size for s in segments)
    n_audio = sum(-(-s.audio.size // 640) for s in segments)
    with BagReader(path) as bag:
        info = bag.topics
        assert {t: i.msgtype for t, i in info.items()} == {
            topics.joint_states: "sensor_msgs/msg/JointState",
            topics.wrench: "geometry_msgs/msg/WrenchStamped",
            topics.audio: "audio_common_msgs/msg/AudioDataStamped",
            topics.audio_info: "audio_common_msgs/msg/AudioInfo",
            topics.events: "ikt_ros_msgs/msg/BehaviorEvent",
        }
        counts = {t: i.count for t, i in info.items()}
        assert counts == summary.counts
        assert counts[topics.joint_states] == counts[topics.wrench] == n_joint
        assert counts[topics.audio] == n_audio
        assert counts[topics.audio_info] == 1
        assert counts[topics.events] == 2 * len(segments)

        events = [convert.behavior_event_to_record(m.msg)
                  for m in bag.messages([topics.events])]
        starts, ends = events[0::2], events[1::2]
        assert all(e.phase == EventPhase.START for e in starts)
        assert all(e.phase == EventPhase.END for e in ends)
        expected = [(s.object_label, s.behavior, s.trial, s.start_ns, s.end_ns) for s in segments]
        got = [(a.object_label, a.behavior, a.trial, a.t_ns, b.t_ns)
               for a, b in zip(starts, ends, strict=True)]
        assert got == expected
        assert {e.robot for e in events} == {robot}

        info_msg = next(iter(bag.messages([topics.audio_info]))).msg
        fmt = convert.audio_format_from_msg(info_msg)
        assert (fmt.channels, fmt.rate_hz, fmt.sample_format) == (1, 16000, "S16LE")

        joint_msgs = list(bag.messages([topics.joint_states]))
        assert all(m.t_ns == convert.header_ns(m.msg) for m in joint_msgs[:50])
        sample = convert.joint_state_to_sample(joint_msgs[10].msg, profile.joints)
        np.testing.assert_array_equal(sample.effort, segments[0].effort[10])
        np.testing.assert_array_equal(sample.position, segments[0].position[10])
        assert list(joint_msgs[0].msg.name) == list(profile.joints)

        wrench = [convert.wrench_to_sample(m.msg) for m in bag.messages([topics.wrench])]
        np.testing.assert_array_equal(wrench[5].force, segments[0].force[5])

        pcm = b"".join(convert.audio_payload(m.msg)[1] for m in bag.messages([topics.audio]))
        audio = np.frombuffer(pcm, dtype="<i2")
        np.testing.assert_array_equal(audio, np.concatenate([s.audio for s in segments]))

        stamps = [m.t_ns for m in bag.messages()]
        assert stamps == sorted(stamps)


def test_same_seed_same_bag_bytes(tmp_path: Path) -> None:
    profile = load_profile("ur5")
    files = []
    for folder in ("a", "b"):
        path = tmp_path / folder / "bag"
        path.parent.mkdir()
        write_bag(path, profile, simulate("ur5", OBJECTS, ["shake"], trials=1, seed=11))
        files.append((path / "bag.mcap").read_bytes())
    assert files[0] == files[1]


def test_existing_bag_is_not_overwritten(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    path.mkdir()
    with pytest.raises(BagError):
        write_bag(path, load_profile("ur5"), simulate("ur5", OBJECTS[:1], ["hold"], 1))


def test_cli_writes_a_bag(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    code = main(["simulate", "--robot", "baxter", "--objects", "2", "--trials", "1",
                 "--behaviors", "grasp", "push", "--seed", "7", "-o", str(out), "--no-progress"])
    assert code == 0
    assert "4 trials" in capsys.readouterr().out
    with BagReader(out) as bag:
        assert bag.topics["/ikt/behavior_events"].count == 8
        labels = {convert.behavior_event_to_record(m.msg).object_label
                  for m in bag.messages(["/ikt/behavior_events"])}
    assert len(labels) == 2


def test_cli_object_list_and_sqlite3(tmp_path: Path) -> None:
    names = tmp_path / "objects.txt"
    names.write_text("green-dices-150g\nyellow-rice-50g\n")
    out = tmp_path / "novel"
    code = main(["simulate", "--robot", "ur5", "--object-list", str(names), "--trials", "1",
                 "--behaviors", "shake", "--storage", "sqlite3", "-o", str(out),
                 "--no-progress"])
    assert code == 0
    assert (out / "novel.db3").is_file()


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--objects", "0"], "--objects"),
        (["--objects", "lots"], "--objects"),
        (["--behaviors", "look"], "behavior"),
        (["--trials", "0"], "--trials"),
        (["--storage", "zip"], "--storage"),
        (["--robot", "pr2"], "pr2"),
    ],
)
def test_cli_bad_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    base = ["simulate", "--robot", "ur5", "-o", str(tmp_path / "x"), "--no-progress"]
    code = main(base + argv)
    assert code == ConfigError.exit_code
    err = capsys.readouterr().err
    assert "ikt simulate: error:" in err and message in err
    assert not (tmp_path / "x").exists()


def test_cli_refuses_existing_output(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["simulate", "--robot", "ur5", "-o", str(tmp_path), "--no-progress"])
    assert code == ConfigError.exit_code
    assert "exists" in capsys.readouterr().err


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_extracted_bag_features_match_the_in_memory_trials(tmp_path: Path, storage: str) -> None:
    """Bag -> segmentation -> features gives the features of the simulated trials themselves."""
    extract = pytest.importorskip("ikt_ros.extract")
    from ikt_ros.features.extractor import extract_features
    from ikt_ros.records import Context

    profile = load_profile("baxter")
    segments = list(simulate("baxter", OBJECTS, ["shake", "drop"], trials=2, seed=5))
    path = tmp_path / "bag"
    write_bag(path, profile, segments, storage=storage)  # type: ignore[arg-type]
    dataset, _summary = extract.extract_bags([path], profile)
    for segment in segments:
        expected = extract_features(segment.to_trial(), profile.features).features
        for modality, vector in expected.items():
            block = dataset.block("baxter", Context(segment.behavior, modality))
            label, trial = segment.object_label, segment.trial
            row = [r for r in range(block.X.shape[0])
                   if block.objects[r] == label and block.trials[r] == trial]
            assert len(row) == 1
            np.testing.assert_allclose(block.X[row[0]], vector, rtol=1e-6, atol=1e-6)
