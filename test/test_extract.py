"""Bags -> feature dataset (ikt_ros.extract, ``ikt extract``) on simulated and hand-built bags."""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from faults_support import haptic_messages, rewrite_rosbag2
from rosbags.rosbag2 import StoragePlugin, Writer

from ikt_ros import cli
from ikt_ros.config import load_profile
from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import BagError, ConfigError, DatasetError, OutputError
from ikt_ros.extract import extract_bags
from ikt_ros.io import convert, schemas
from ikt_ros.io.bags import read_messages
from ikt_ros.records import (
    MODALITIES,
    AudioFormat,
    BehaviorEventRecord,
    Context,
    EventPhase,
    JointSample,
)

NS = 1_000_000_000
T0 = 1_700_000_000 * NS
UR5 = load_profile("ur5")
OBJECTS = ("blue-rice-100g", "green-pasta-150g")
BEHAVIORS = ("shake", "drop")


# -- simulated sessions ------------------------------------------------------------------------


@pytest.fixture(scope="module", params=["mcap", "sqlite3"])
def sim_bag(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """4 objects x 2 behaviors x 2 trials of the simulated UR5."""
    path = tmp_path_factory.mktemp(f"sim-{request.param}") / "bag"
    code = cli.main(["simulate", "--robot", "ur5", "--objects", "4", "--trials", "2",
                     "--behaviors", *BEHAVIORS, "--storage", request.param, "-o", str(path),
                     "--no-progress"])
    assert code == 0
    return path


def test_simulated_session_gives_every_context(sim_bag: Path) -> None:
    dataset, summary = extract_bags([sim_bag], UR5)
    assert dataset.robots == ["ur5"]
    assert {c.key for c in dataset.contexts("ur5")} == {
        f"{b}-{m}" for b in BEHAVIORS for m in MODALITIES}
    dims = {"audio": 100, "effort": 10 * len(UR5.joints), "force": 30}
    for context in dataset.contexts("ur5"):
        block = dataset.block("ur5", context)
        assert block.X.shape == (8, dims[context.modality])
        assert np.all(np.isfinite(block.X))
        assert block.trials_per_object() == {o: 2 for o in block.object_names()}
        assert np.ptp(block.X, axis=0).max() > 0  # not constant
    assert len(dataset.objects("ur5")) == 4
    assert summary.extracted == 16 and dict(summary.trials) == {"shake": 8, "drop": 8}
    assert not summary.problems, summary.lines()
    assert dataset.feature_config("ur5") == UR5.features


def _table_from_events(bag: Path, out: Path) -> Path:
    lines = ["start_s,end_s,behavior,object,trial"]
    starts: dict[tuple[str, str, int], int] = {}
    for m in read_messages(bag, [UR5.topics.events]):
        e = convert.behavior_event_to_record(m.msg)
        key = (e.behavior, e.object_label, e.trial)
        if e.phase is EventPhase.START:
            starts[key] = e.t_ns
        else:
            start = starts.pop(key)
            lines.append(f"{start // NS}.{start % NS:09d},{e.t_ns // NS}.{e.t_ns % NS:09d},"
                         f"{e.behavior},{e.object_label},{e.trial}")
    out.write_text("\n".join(lines) + "\n")
    return out


@pytest.mark.parametrize("layout", ["file", "message", "split"])
def test_rosbag2_compressed_or_split_gives_the_same_dataset_and_replay(
        sim_bag: Path, tmp_path: Path, layout: str) -> None:
    """Bags as ``ros2 bag record`` also leaves them: ``--compression-mode file|message
    --compression-format zstd`` (``*.mcap.zstd`` / ``*.db3.zstd``, or each message
    compressed) and ``--max-bag-size`` (several storage files); the batch readers must not
    assume one plain file (rosbags reads all of these)."""
    import test_nodes_support as support

    from ikt_ros.replay import replay

    packed = rewrite_rosbag2(sim_bag, tmp_path / f"bag-{layout}",
                             parts=3 if layout == "split" else 1,
                             compression=None if layout == "split" else layout)
    files = [p for p in packed.iterdir() if p.name != "metadata.yaml"]
    assert len(files) == (3 if layout == "split" else 1)
    assert any(p.suffix == ".zstd" for p in files) == (layout == "file")
    plain, _ = extract_bags([sim_bag], UR5)
    again, summary = extract_bags([packed], UR5)
    assert summary.bags[0].trials == 16
    for context in plain.contexts("ur5"):
        np.testing.assert_array_equal(again.block("ur5", context).X,
                                      plain.block("ur5", context).X)
    bundle = support.synthetic_bundle(tmp_path)
    want, got = replay(sim_bag, bundle, "ur5"), replay(packed, bundle, "ur5")
    assert len(got.predictions) == len(want.predictions) == 16
    assert got.predictions == want.predictions


def test_trial_table_equals_bag_events(sim_bag: Path, tmp_path: Path) -> None:
    table = _table_from_events(sim_bag, tmp_path / "trials.csv")
    from_events, _ = extract_bags([sim_bag], UR5)
    from_table, summary = extract_bags([sim_bag], UR5, trial_table=table)
    assert from_table.contexts("ur5") == from_events.contexts("ur5")
    for context in from_events.contexts("ur5"):
        a, b = from_events.block("ur5", context), from_table.block("ur5", context)
        np.testing.assert_array_equal(a.objects, b.objects)
        np.testing.assert_array_equal(a.trials, b.trials)
        np.testing.assert_array_equal(a.X, b.X)
    assert any("ignored: the trial table takes precedence" in n for n in summary.notes)


def test_cli_writes_dataset(sim_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
                            ) -> None:
    out = tmp_path / "ds"
    assert cli.main(["extract", str(sim_bag), "--robot", "ur5", "-o", str(out),
                     "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "16 trials extracted" in text and "trials per behavior: drop 8, shake 8" in text
    assert FeatureDataset.load(out).summary()["per_robot"]["ur5"]["objects"] == 4
    # An existing dataset is not overwritten without --overwrite.
    assert cli.main(["extract", str(sim_bag), "--robot", "ur5", "-o", str(out),
                     "--no-progress"]) == OutputError.exit_code


def test_same_bag_twice_is_a_duplicate(sim_bag: Path) -> None:
    with pytest.raises(DatasetError, match=r"twice: in .*bag.* and in .*bag"):
        extract_bags([sim_bag, sim_bag], UR5)
    dataset, summary = extract_bags([sim_bag, sim_bag], UR5, on_duplicate="keep-first")
    assert summary.skipped.counts["duplicate"] == 16
    assert dataset.block("ur5", Context("shake", "force")).X.shape[0] == 8


# -- hand-built bags ---------------------------------------------------------------------------

JOINTS = UR5.joints
RATE = 50  # Hz, joint states and wrench
AUDIO_HZ = 16000
CHUNK = 640  # samples per audio message
Msg = tuple[str, str, int, Any]  # topic, type, log time, message (or raw bytes)


def _trials(n: int = 2, labels: Iterable[str] = OBJECTS) -> list[tuple[int, int, str, int]]:
    """(start_ns, end_ns, object, trial): 1 s trials, 0.5 s apart, from T0 + 0.5 s."""
    labels = list(labels)
    return [(T0 + (NS // 2) + i * (3 * NS // 2), T0 + (NS // 2) + i * (3 * NS // 2) + NS,
             labels[i % len(labels)], i) for i in range(n)]


def _session(trials: list[tuple[int, int, str, int]], *, channels: int = 1,
             info_delay_ns: int = 0, with_info: bool = True, events: bool = True) -> list[Msg]:
    """Messages of a short session covering ``trials`` (sine effort, ramps, a tone)."""
    t_end = max(t[1] for t in trials) + NS // 2
    msgs: list[Msg] = haptic_messages(t_end, np.random.default_rng(0), RATE)
    chunk_ns = CHUNK * NS // AUDIO_HZ
    for i, t in enumerate(range(T0, t_end, chunk_ns)):
        n = np.arange(i * CHUNK, (i + 1) * CHUNK)
        tone = (0.3 * np.sin(2 * np.pi * 440 * n / AUDIO_HZ) * (1 + (n // 4000) % 3))
        pcm = np.repeat((tone * 32767).astype("<i2")[:, None], channels, axis=1)
        msgs.append(("/audio/audio_stamped", "audio_common_msgs/msg/AudioDataStamped", t,
                     convert.audio_msg(pcm.tobytes(), t)))
    if with_info:
        fmt = AudioFormat(channels=channels, rate_hz=AUDIO_HZ, sample_format="S16LE",
                          coding_format="wave")
        msgs.append(("/audio/audio_info", "audio_common_msgs/msg/AudioInfo", T0 + info_delay_ns,
                     convert.audio_info_msg(fmt)))
    if events:
        for start, end, obj, trial in trials:
            for t, phase in ((start, EventPhase.START), (end, EventPhase.END)):
                rec = BehaviorEventRecord(t_ns=t, robot="ur5", behavior="shake",
                                          object_label=obj, trial=trial, phase=phase)
                msgs.append(("/ikt/behavior_events", "ikt_ros_msgs/msg/BehaviorEvent", t,
                             convert.behavior_event_msg(rec)))
    return msgs


def _write(path: Path, msgs: list[Msg], storage: str = "mcap") -> Path:
    """Write ``msgs`` with rosbags directly (raw ``bytes`` are written as they are)."""
    store = schemas.typestore()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    writer = Writer(path, version=Writer.VERSION_LATEST, storage_plugin=plugin)
    writer.open()
    conns: dict[str, Any] = {}
    for topic, msgtype, t, msg in sorted(msgs, key=lambda m: m[2]):
        if topic not in conns:
            conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
        data = msg if isinstance(msg, bytes) else store.serialize_cdr(msg, msgtype)
        writer.write(conns[topic], t, data)
    writer.close()
    return path


def _rows(dataset: FeatureDataset, key: str) -> np.ndarray:
    return dataset.block("ur5", Context.parse(key)).X


def test_corrupt_messages_are_counted_not_fatal(tmp_path: Path) -> None:
    msgs = _session(_trials())
    t_bad = T0 + NS  # inside the first trial
    bad_js = convert.joint_state_msg(
        JointSample(t_ns=t_bad + 1, position=np.zeros(len(JOINTS)),
                    velocity=np.zeros(len(JOINTS)), effort=np.zeros(len(JOINTS))), JOINTS)
    bad_js.effort = np.zeros(len(JOINTS) + 2)  # more values than names: malformed
    msgs.append(("/joint_states", "sensor_msgs/msg/JointState", t_bad + 1, bad_js))
    msgs.append(("/wrench", "geometry_msgs/msg/WrenchStamped", t_bad + 2, b"\x00\x01\x00"))
    msgs.append(("/wrench", "geometry_msgs/msg/WrenchStamped", t_bad + 3, b"\x00\x01\x00\x00"))
    dataset, summary = extract_bags([_write(tmp_path / "bag", msgs)], UR5)
    assert summary.extracted == 2
    assert summary.failed_messages.counts == {"/joint_states": 1, "/wrench": 2}
    assert "values for 6 names" in summary.failed_messages.first["/joint_states"]
    assert "cannot be decoded as geometry_msgs/msg/WrenchStamped" in (
        summary.failed_messages.first["/wrench"])
    assert summary.problems
    text = "\n".join(summary.lines())
    assert "messages that failed to convert: 3" in text and "/wrench: 2 (first:" in text
    assert _rows(dataset, "shake-force").shape == (2, 30)


def test_missing_required_topics_name_the_topic(tmp_path: Path) -> None:
    bag = _write(tmp_path / "bag", _session(_trials(), events=False))
    with pytest.raises(BagError, match=r"/ikt/behavior_events.*bag's topics: /audio/audio_info"
                                       r" \(audio_common_msgs/msg/AudioInfo, 1\), .*/wrench"):
        extract_bags([bag], UR5)
    with pytest.raises(BagError, match=r"no topic '/ft' \(given for wrench\).*/joint_states"):
        extract_bags([bag], UR5, topics={"wrench": "/ft"}, trial_table=_events(_trials()))
    with pytest.raises(BagError, match=r"/wrench \(joint_states\) has type geometry_msgs/msg/"
                                       r"WrenchStamped, expected sensor_msgs/msg/JointState"):
        extract_bags([bag], UR5, topics={"joint_states": "/wrench"},
                     trial_table=_events(_trials()))
    with pytest.raises(BagError, match=r"none of the sensor topics"):
        extract_bags([bag], UR5, topics={"joint_states": "", "wrench": "", "audio": ""},
                     trial_table=_events(_trials()))
    with pytest.raises(ConfigError, match=r"unknown stream"):
        extract_bags([bag], UR5, topics={"imu": "/imu"})


def _events(trials: list[tuple[int, int, str, int]]) -> list[BehaviorEventRecord]:
    return [BehaviorEventRecord(t_ns=t, robot="ur5", behavior="shake", object_label=o,
                                trial=i, phase=p)
            for s, e, o, i in trials for t, p in ((s, EventPhase.START), (e, EventPhase.END))]


def test_audio_before_audio_info_is_held_back(tmp_path: Path) -> None:
    trials = _trials()
    first = _write(tmp_path / "first", _session(trials, channels=2))
    late = _write(tmp_path / "late", _session(trials, channels=2, info_delay_ns=NS // 2))
    none = _write(tmp_path / "none", _session(trials, channels=1, with_info=False))
    ds_first, _ = extract_bags([first], UR5)
    ds_late, s_late = extract_bags([late], UR5)
    ds_none, s_none = extract_bags([none], UR5)
    np.testing.assert_array_equal(_rows(ds_first, "shake-audio"), _rows(ds_late, "shake-audio"))
    np.testing.assert_array_equal(_rows(ds_first, "shake-force"), _rows(ds_late, "shake-force"))
    assert not s_late.problems and not s_late.notes
    # No AudioInfo at all: S16LE mono at the profile rate, said in a note; same audio here.
    assert any("assumed S16LE 1 channel(s) at 16000 Hz" in n for n in s_none.notes)
    np.testing.assert_allclose(_rows(ds_none, "shake-audio"), _rows(ds_first, "shake-audio"),
                               atol=1e-3)


def test_unlabeled_and_empty_trials_are_counted(tmp_path: Path) -> None:
    trials = _trials(3, labels=["red-rice-50g", "", "blue-dices-100g"])
    bag = _write(tmp_path / "bag", _session(trials))
    beyond = [(T0 + 60 * NS, T0 + 61 * NS, "red-rice-150g", 9)]  # after the bag's data
    dataset, summary = extract_bags([bag], UR5, trial_table=_events(trials + beyond))
    assert summary.extracted == 2
    assert summary.skipped.counts == {"unlabeled": 1, "no sensor data": 1}
    assert "shake/red-rice-150g/9" in summary.skipped.first["no sensor data"]
    assert dataset.objects("ur5") == ["blue-dices-100g", "red-rice-50g"]


def test_force_only_bag_gives_force_contexts(tmp_path: Path) -> None:
    msgs = [m for m in _session(_trials()) if m[0] in ("/wrench", "/ikt/behavior_events")]
    dataset, summary = extract_bags([_write(tmp_path / "bag", msgs, "sqlite3")], UR5)
    assert [c.key for c in dataset.contexts("ur5")] == ["shake-force"]
    assert summary.unrecorded == {"audio": 2, "effort": 2} and not summary.modalities
    assert not summary.problems
    assert any("no topic /joint_states (joint_states): no effort features" in n
               for n in summary.notes)


def test_cli_exit_codes_and_topic_flags(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                        ) -> None:
    trials = _trials()
    msgs = [m for m in _session(trials) if m[0] != "/ikt/behavior_events"]
    bag = _write(tmp_path / "bag", [(("/ft" if t == "/wrench" else t), ty, s, m)
                                    for t, ty, s, m in msgs])
    table = tmp_path / "trials.csv"
    table.write_text("start_s,end_s,behavior,object,trial\n" + "".join(
        f"{s / NS:.3f},{e / NS:.3f},shake,{o},{i}\n" for s, e, o, i in trials))
    out = tmp_path / "ds"
    args = ["extract", str(bag), "--robot", "ur5", "--trials", str(table), "-o", str(out),
            "--no-progress"]
    assert cli.main([*args, "--wrench-topic", "/ft", "--topic-map", "audio="]) == 0
    assert [c.key for c in FeatureDataset.load(out).contexts("ur5")] == [
        "shake-effort", "shake-force"]
    assert cli.main([*args, "--overwrite", "--wrench-topic", "/ft", "--strict"]) == 0
    capsys.readouterr()
    assert cli.main([*args, "--overwrite", "--wrench-topic", "/ft", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["extracted"] == 2 and report["dataset"] == str(out)
    assert report["rows_per_context"] == {"shake-audio": 2, "shake-effort": 2, "shake-force": 2}
    assert report["bags"][0]["topics"]["wrench"] == "/ft" and not report["problems"]
    assert cli.main([*args, "--overwrite", "--topic-map", "wrench=/ft",
                     "--wrench-topic", "/x"]) == ConfigError.exit_code
    capsys.readouterr()
    # Every trial unlabeled: nothing extracted, nothing written, exit 1.
    table.write_text("start_s,end_s,behavior,object,trial\n" + "".join(
        f"{s / NS:.3f},{e / NS:.3f},shake,,{i}\n" for s, e, _, i in trials))
    empty = tmp_path / "empty"
    assert cli.main(["extract", str(bag), "--robot", "ur5", "--trials", str(table), "-o",
                     str(empty), "--wrench-topic", "/ft", "--no-progress"]) == 1
    assert not empty.exists()
    assert "no trial extracted" in capsys.readouterr().out


def test_compressed_audio_is_counted_and_other_modalities_kept(tmp_path: Path) -> None:
    msgs = [m for m in _session(_trials()) if m[0] != "/audio/audio_info"]
    mp3 = AudioFormat(channels=1, rate_hz=AUDIO_HZ, sample_format="", coding_format="mp3")
    msgs.append(("/audio/audio_info", "audio_common_msgs/msg/AudioInfo", T0 + NS // 10,
                 convert.audio_info_msg(mp3)))
    n_audio = sum(m[0] == "/audio/audio_stamped" for m in msgs)
    dataset, summary = extract_bags([_write(tmp_path / "bag", msgs)], UR5)
    # An mp3 AudioInfo is taken (MP3 is decoded, test_mp3.py); PCM bytes under it are not MPEG
    # audio: counted as failed, never decoded as PCM (issue 12)
    assert set(summary.failed_messages.counts) == {"/audio/audio_stamped"}
    assert summary.failed_messages.counts["/audio/audio_stamped"] > 0.9 * n_audio
    assert "no MPEG audio frame" in summary.failed_messages.first["/audio/audio_stamped"]
    assert summary.modalities.counts == {"audio: no samples in trial": 2}
    assert [c.key for c in dataset.contexts("ur5")] == ["shake-effort", "shake-force"]
