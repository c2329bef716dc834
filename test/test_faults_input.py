"""Careless and hostile input, round two (issue 13): one test per class and door.

Each test goes through a real door (the ``ikt`` command, a reader, a loader) and checks the
documented outcome: one line naming the file / flag / field, the documented exit code, no
traceback, nothing written that looks complete but is not. docs/faults.md names every test here.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import os
import resource
import shutil
import signal
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import test_nodes_support as support
import yaml
from conftest import synthetic_dataset
from faults_support import UR5, reseal, session, trials

import ikt_ros.cli as cli
from ikt_ros.bundle import load_bundle
from ikt_ros.catalogue import catalogue, parse_object
from ikt_ros.cli import main
from ikt_ros.config import validate_profile_dict
from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import (
    BagError,
    BundleError,
    ConfigError,
    DatasetError,
    EvaluationError,
    IncompleteError,
    MessageError,
    ModelError,
    OutputError,
    SegmentationError,
)
from ikt_ros.extract import extract_bags
from ikt_ros.io import convert
from ikt_ros.io.arrays import load_npz, read_hashed
from ikt_ros.io.bags import BagReader, BagWriter, write_bag
from ikt_ros.io.inspect import inspect_bag
from ikt_ros.io.outputs import json_report
from ikt_ros.records import (
    BehaviorEventRecord,
    Context,
    EventPhase,
    JointSample,
    WrenchSample,
)
from ikt_ros.replay import Recorder, replay

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return synthetic_dataset("toy", objects=8, trials=3, behaviors=("hold",)).save(
        tmp_path_factory.mktemp("toy") / "ds")


def _ikt(*argv: str, stdin: int | None = None) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-m", "ikt_ros.cli", *argv], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=stdin)


# --- class 11: flags ---------------------------------------------------------------------------

@pytest.mark.parametrize(("argv", "flag"), [
    (["replay", "--bag", "b", "--bundle", "x", "--rate", "nan"], "--rate"),
    (["replay", "--bag", "b", "--bundle", "x", "--rate", "-1"], "--rate"),
    (["train", "--target", "t", "--method", "baseline", "-o", "o", "--augment", "-5"],
     "--augment"),
    (["train", "--target", "t", "--method", "baseline", "-o", "o", "--augment", "100000000"],
     "--augment"),
    (["inspect", "bag", "--gap-factor", "0"], "--gap-factor"),
    (["inspect", "bag", "--gap-factor", "nan"], "--gap-factor"),
    (["evaluate", "--target", "t", "--task", "weight", "--json", "j", "--backend", "nope"],
     "--backend"),
    (["evaluate", "--target", "t", "--task", "weight", "--json", "j", "--methods", "kmea"],
     "--methods"),
    (["evaluate", "--target", "t", "--task", "weight", "--json", "j", "--repeats", "0"],
     "--repeats"),
    (["extract", "b", "--robot", "ur5", "-o", "o", "--max-trial-s", "inf"], "--max-trial-s"),
    (["simulate", "--robot", "ur5", "-o", "o", "--trials", "10000000000"], "--trials"),
    (["bench", "--jobs", "0"], "--jobs"),
])
def test_every_flag_is_checked_by_the_parser(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], flag: str
) -> None:
    os.chdir(tmp_path)
    assert main(argv) == ConfigError.exit_code
    err = capsys.readouterr().err
    assert f"error: argument {flag}" in err and "Traceback" not in err
    assert list(tmp_path.iterdir()) == []


def test_a_flag_the_method_does_not_use_is_refused(
    toy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code = main(["train", "--target", str(toy), "--source", str(toy), "--method", "baseline",
                 "--belief-statistics", "target", "--task", "weight", "-o", str(tmp_path / "b")])
    assert code == ConfigError.exit_code
    assert "--source: not used by --method baseline" in capsys.readouterr().err
    code = main(["evaluate", "--target", str(toy), "--source", str(toy), "--task", "weight",
                 "--json", str(tmp_path / "r.json")])
    assert code == ConfigError.exit_code
    assert "--source: not used by --methods baseline" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


# --- class 10: terminal use --------------------------------------------------------------------

def test_closed_output_pipe_exits_141_without_a_traceback(toy: Path) -> None:
    for argv in (("info", str(toy), "--json"), ("info", str(toy))):
        proc = _ikt(*argv)
        assert proc.stdout is not None and proc.stderr is not None
        proc.stdout.close()  # the reader went away before the first line (`| head -0`)
        err = proc.stderr.read().decode()
        assert proc.wait(timeout=60) == cli.SIGPIPE_EXIT, err
        assert "Traceback" not in err and "BrokenPipe" not in err


def test_ctrl_c_during_start_up_imports_exits_130(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    def interrupted(name: str) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.importlib, "import_module", interrupted)
    assert main(["info", "x"]) == cli.INTERRUPT_EXIT
    assert capsys.readouterr().err == "ikt: interrupted\n"


@pytest.mark.parametrize("when", ["importing", "running"])
def test_ctrl_c_in_a_running_command_exits_130(tmp_path: Path, when: str) -> None:
    """130 whenever Ctrl-C lands (cli.run: CPython's unhandled-interrupt flag once gave -2)."""
    delays = (0.3, 0.8, 1.4) if when == "importing" else (None,)
    for k, delay in enumerate(delays):
        out = tmp_path / f"run{k}"
        out.mkdir()
        proc = _ikt("simulate", "--robot", "ur5", "-o", str(out / "bag"), "--no-progress")
        assert proc.stderr is not None
        if delay is None:  # inside the simulation: its staging folder exists (a fixed sleep
            deadline = time.monotonic() + 60.0                # raced the imports under load)
            while not any(out.iterdir()) and time.monotonic() < deadline:
                time.sleep(0.05)
            delay = 0.5
        time.sleep(delay)
        proc.send_signal(signal.SIGINT)
        err = proc.stderr.read().decode()
        assert proc.wait(timeout=60) == cli.INTERRUPT_EXIT, (delay, err)
        assert "Traceback" not in err and "interrupted" in err
        assert not (out / "bag").exists()


# --- class 4: sizes from files, checked before allocation -------------------------------------

def _npz(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)  # type: ignore[arg-type]
    return buffer.getvalue()


def _hostile_header(shape: tuple[int, ...]) -> bytes:
    """A one-entry .npz whose .npy header declares ``shape`` (float64) over 8 bytes of data."""
    buffer = io.BytesIO()
    header = {"descr": "<f8", "fortran_order": False, "shape": shape}
    np.lib.format.write_array_header_1_0(buffer, header)
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("b000.X.npy", buffer.getvalue() + b"\0" * 8)
    return out.getvalue()


def _declared_size(payload: bytes, size: int) -> bytes:
    """``payload`` (a zip) with every entry's declared decompressed size set to ``size``."""
    data = bytearray(payload)
    for signature, offset in ((b"PK\x01\x02", 24), (b"PK\x03\x04", 22)):
        at = data.find(signature)
        while at >= 0:
            data[at + offset: at + offset + 4] = struct.pack("<I", size)
            at = data.find(signature, at + 4)
    return bytes(data)


def _with_arrays(dataset: Path, tmp_path: Path, payload: bytes) -> Path:
    copy = tmp_path / "ds"
    shutil.copytree(dataset, copy)
    (copy / "arrays.npz").write_bytes(payload)
    index = json.loads((copy / "index.json").read_text(encoding="utf-8"))
    index["arrays_sha256"] = hashlib.sha256(payload).hexdigest()
    (copy / "index.json").write_text(json.dumps(index), encoding="utf-8")
    return copy


def test_npy_header_declaring_a_huge_shape_is_refused_before_loading(
    toy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    copy = _with_arrays(toy, tmp_path, _hostile_header((10**12,)))
    code = main(["info", str(copy)])
    err = capsys.readouterr().err
    assert code == DatasetError.exit_code and "Traceback" not in err
    assert "declares shape (1000000000000,) of float64 (8000000000000 bytes), more than" in err
    small = _with_arrays(toy, tmp_path / "b", _hostile_header((1000,)))
    with pytest.raises(DatasetError, match=r"\(8000 bytes\) but holds 8"):
        FeatureDataset.load(small)
    objects = _with_arrays(toy, tmp_path / "c", _npz({"b000.X": np.array([{}], dtype=object)}))
    with pytest.raises(DatasetError, match="holds Python objects"):
        FeatureDataset.load(objects)


def test_declared_decompressed_size_is_bounded(tmp_path: Path) -> None:
    bomb = _declared_size(_npz({"a": np.zeros(1000)}), 0xFFFFFFF0)
    with pytest.raises(BundleError, match="declares 4294967280 bytes decompressed, more than"):
        load_npz(bomb, "arrays.npz", error=BundleError)
    lying = _declared_size(_npz({"a": np.zeros(1000)}), 100)  # says 100 bytes, holds 8 kB
    with pytest.raises(BundleError, match=r"arrays\.npz: "):
        load_npz(lying, "arrays.npz", error=BundleError)
    assert load_npz(_npz({"a": np.arange(3.0)}), "ok", error=BundleError)["a"].tolist() == [
        0.0, 1.0, 2.0]


# --- class 5: non-regular files ----------------------------------------------------------------

@pytest.fixture(scope="module")
def bundle(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return support.synthetic_bundle(tmp_path_factory.getbasetemp())


def test_a_fifo_or_device_where_a_bag_should_be_is_refused_at_once(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fifo = tmp_path / "run.mcap"
    os.mkfifo(fifo)  # no writer: reading it would block forever
    zero = tmp_path / "zero.mcap"
    zero.symlink_to("/dev/zero")  # reading it would never end
    folder = tmp_path / "rosbag2"
    folder.mkdir()
    os.mkfifo(folder / "run_0.mcap")
    for bag, kind in ((fifo, "a FIFO (named pipe)"), (zero, "a character device"),
                      (folder / "run_0.mcap", "a FIFO (named pipe)")):
        started = time.monotonic()
        code = main(["inspect", str(bag if bag.parent != folder else folder)])
        err = capsys.readouterr().err
        assert code == BagError.exit_code and f"is {kind}, not a regular bag" in err, err
        assert time.monotonic() - started < 10
    with pytest.raises(BagError, match="is a FIFO"):
        BagReader(fifo).open()


def test_bundle_and_dataset_files_must_be_regular_and_inside_their_folder(
    bundle: Path, toy: Path, tmp_path: Path
) -> None:
    zero = tmp_path / "zero"
    shutil.copytree(bundle, zero)
    (zero / "arrays.npz").unlink()
    (zero / "arrays.npz").symlink_to("/dev/zero")
    with pytest.raises(BundleError, match=r"arrays\.npz: is a link that leaves its folder"):
        load_bundle(zero)
    inside = tmp_path / "fifo"
    shutil.copytree(bundle, inside)
    (inside / "arrays.npz").unlink()
    os.mkfifo(inside / "arrays.npz")
    with pytest.raises(BundleError, match=r"arrays.npz: is a FIFO \(named pipe\), not a regular"):
        load_bundle(inside)
    elsewhere = tmp_path / "elsewhere"
    shutil.copytree(bundle, elsewhere)
    (tmp_path / "outside.npz").write_bytes((elsewhere / "arrays.npz").read_bytes())
    (elsewhere / "arrays.npz").unlink()
    (elsewhere / "arrays.npz").symlink_to(tmp_path / "outside.npz")
    with pytest.raises(BundleError, match="leaves its folder"):
        load_bundle(elsewhere)
    ds = tmp_path / "ds"
    shutil.copytree(toy, ds)
    (ds / "index.json").unlink()
    os.mkfifo(ds / "index.json")
    with pytest.raises(DatasetError, match=r"index\.json: is a FIFO"):
        FeatureDataset.load(ds)


# --- class 13: bundle integrity ----------------------------------------------------------------

def test_an_edited_manifest_is_refused(bundle: Path, tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    copy = tmp_path / "b"
    shutil.copytree(bundle, copy)
    manifest = json.loads((copy / "manifest.json").read_text(encoding="utf-8"))
    manifest["target_robot"] = "baxter"
    (copy / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n", encoding="utf-8")
    with pytest.raises(BundleError, match=r"manifest.json: does not match manifest\.sha256"):
        load_bundle(copy)
    (copy / "manifest.sha256").unlink()
    with pytest.raises(BundleError, match=r"no manifest\.sha256 beside it"):
        load_bundle(copy)
    assert load_bundle(reseal(copy)).manifest["target_robot"] == "baxter"  # the check is it


def test_listed_files_are_hashed_in_chunks_with_a_size_bound(bundle: Path,
                                                              tmp_path: Path) -> None:
    copy = tmp_path / "b"
    shutil.copytree(bundle, copy)
    with (copy / "huge.bin").open("wb") as fh:
        fh.truncate(3 << 30)  # 3 GB sparse: reading it whole would take 3 GB of memory
    manifest = json.loads((copy / "manifest.json").read_text(encoding="utf-8"))
    manifest["files"]["huge.bin"] = "0" * 64
    (copy / "manifest.json").write_text(json.dumps(manifest), encoding="utf-8")
    reseal(copy)
    started = time.monotonic()
    with pytest.raises(BundleError, match=r"huge\.bin: 3221225472 bytes, more than the"):
        load_bundle(copy)
    assert time.monotonic() - started < 10
    data, digest = read_hashed(copy / "arrays.npz", folder=copy, error=BundleError)
    assert digest == hashlib.sha256((copy / "arrays.npz").read_bytes()).hexdigest()
    assert len(data) == (copy / "arrays.npz").stat().st_size


# --- class 2 and 3: outputs that look complete but are not; writing errors ---------------------

def test_interrupted_replay_leaves_neither_mcap_nor_jsonl(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, tmp_path_factory: pytest.TempPathFactory
) -> None:
    base = tmp_path_factory.getbasetemp()
    bag, bundle_dir = support.sim_bag(base), support.sim_bundle(base)
    original = Recorder._keeper

    def keeper(self: Recorder, topic: str, store: list[object]) -> object:
        keep = original(self, topic, store)

        def interrupted(msg: object) -> None:
            keep(msg)
            if len(self.features) >= 3:  # Ctrl-C part-way through the bag
                raise KeyboardInterrupt

        return interrupted

    monkeypatch.setattr(Recorder, "_keeper", keeper)
    out, mcap = tmp_path / "predictions.jsonl", tmp_path / "replay.mcap"
    with pytest.raises(KeyboardInterrupt):
        replay(bag, bundle_dir, "ur5", out=out, mcap=mcap)
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no output, no staging left
    monkeypatch.undo()
    result = replay(bag, bundle_dir, "ur5", out=out, mcap=mcap)
    assert len(out.read_text(encoding="utf-8").splitlines()) == len(result.predictions)
    with BagReader(mcap) as reader:
        assert reader.message_count == (result.features + len(result.predictions)
                                        + len(result.beliefs))


def _limited(*argv: str, max_bytes: int) -> subprocess.CompletedProcess[str]:
    """``ikt argv`` with files limited to ``max_bytes`` (a full disk, as the writer sees it)."""
    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (max_bytes, max_bytes))

    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-m", "ikt_ros.cli", *argv], env=env, text=True,
                          capture_output=True, preexec_fn=limit, timeout=120, check=False)


def test_full_disk_is_one_line_exit_13_and_leaves_nothing(toy: Path, tmp_path: Path) -> None:
    done = _limited("simulate", "--robot", "ur5", "--objects", "2", "--trials", "1",
                    "--behaviors", "hold", "-o", str(tmp_path / "bag"), "--no-progress",
                    max_bytes=64 << 10)
    assert done.returncode == OutputError.exit_code, done.stderr
    assert "cannot write" in done.stderr and "Traceback" not in done.stderr
    done = _limited("train", "--target", str(toy), "--method", "baseline", "--task", "weight",
                    "-o", str(tmp_path / "bundle"), max_bytes=4 << 10)
    assert done.returncode == OutputError.exit_code, done.stderr
    assert "cannot write" in done.stderr and "Traceback" not in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_wrong_kind_of_output_path_is_refused_before_any_work(
    toy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "folder.json").mkdir()
    base = ["evaluate", "--target", str(toy), "--task", "weight", "--counts", "4"]
    assert main([*base, "--json", str(tmp_path / "folder.json")]) == OutputError.exit_code
    assert "is a folder; expected a new file name" in capsys.readouterr().err
    code = main([*base, "--json", str(tmp_path / "r.json"), "--plot", str(tmp_path / "r.xyz")])
    assert code == OutputError.exit_code
    assert "unknown figure format '.xyz'" in capsys.readouterr().err
    code = main(["bench", "--json", str(tmp_path / "folder.json"), "--only", "latency"])
    assert code == OutputError.exit_code
    capsys.readouterr()
    for unwritable in ("/proc/ikt/r.json", "/proc/r.json", f"{toy}/index.json/r.json"):
        code = main([*base, "--json", unwritable])  # read-only or not a folder: before work
        err = capsys.readouterr().err
        assert code == OutputError.exit_code and "Traceback" not in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["folder.json"]


# --- class 14: evaluation edge cases -----------------------------------------------------------

@pytest.mark.parametrize(("folds", "message"), [
    ('{"fold_0": {"train": ["%s"], "test": []}}', "empty test set cannot be scored"),
    ('{"fold_0": {"train": "%s", "test": ["x"]}}', "must be non-empty lists"),
    ("[" * 100_000 + "]" * 100_000, "cannot read folds (RecursionError"),
])
def test_degenerate_or_hostile_folds_exit_12(
    toy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], folds: str, message: str
) -> None:
    first = FeatureDataset.load(toy).objects("toy")[0]
    path = tmp_path / "folds.json"
    path.write_text(folds.replace("%s", first), encoding="utf-8")
    code = main(["evaluate", "--target", str(toy), "--task", "weight", "--folds", str(path),
                 "--json", str(tmp_path / "r.json")])
    err = capsys.readouterr().err
    assert code == EvaluationError.exit_code and message in err and "Traceback" not in err
    assert not (tmp_path / "r.json").exists()


def test_reports_never_hold_nan_tokens() -> None:
    doc = {"methods": {"kema": {"4": {"mean": math.nan, "std": math.inf}}}, "ok": [1.0, -math.inf]}
    text = json_report(doc, reason="no repetition produced a value")
    parsed = json.loads(text, parse_constant=lambda token: pytest.fail(f"{token} in the JSON"))
    assert parsed["methods"]["kema"]["4"] == {"mean": None, "std": None}
    assert parsed["ok"] == [1.0, None]
    assert parsed["null_values"] == {"reason": "no repetition produced a value", "count": 3,
                                     "paths": ["methods.kema.4.mean", "methods.kema.4.std",
                                               "ok[1]"]}


# --- classes 7 and 9: data a model cannot be trained on ---------------------------------------

def test_training_on_one_class_or_absurd_features_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    light = [n for n in catalogue() if n.endswith("-22g")][:4]
    one_class = synthetic_dataset("toy", objects=light, trials=3, behaviors=("hold",)).save(
        tmp_path / "one")
    code = main(["train", "--target", str(one_class), "--method", "baseline", "--task",
                 "weight", "-o", str(tmp_path / "b")])
    err = capsys.readouterr().err
    assert code == ModelError.exit_code and "hold 1 weight class;" in err, err
    ds = synthetic_dataset("toy", objects=8, trials=3, behaviors=("hold",))
    hostile = FeatureDataset()
    hostile.add_robot("toy", ds.feature_config("toy"))
    for context in ds.contexts("toy"):
        block = ds.block("toy", context)
        X = np.array(block.X)
        if context == Context("hold", "effort"):
            X[0, 0] = 1e300  # finite, absurd: an effort of 1e300 N m
        hostile.add("toy", context, X, list(block.objects), block.trials)
    absurd = hostile.save(tmp_path / "absurd")
    code = main(["train", "--target", str(absurd), "--method", "baseline", "--task", "weight",
                 "-o", str(tmp_path / "b")])
    err = capsys.readouterr().err
    assert code == ModelError.exit_code and "magnitude 1e+300" in err, err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["absurd", "one"]


# --- class 12: labels and names, one rule at extraction ----------------------------------------

@pytest.mark.parametrize("label", ["green-empty-22g,x", "a/b-rice-1g", "..", "red-rice-1g\nx",
                                   "Blue-rice-100g"])
def test_trial_table_refuses_labels_that_training_would_refuse(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], label: str
) -> None:
    quoted = '"' + label.replace('"', '""') + '"'
    table = tmp_path / "t.csv"
    table.write_text(f"start_s,end_s,behavior,object,trial\n1.0,2.0,shake,{quoted},0\n",
                     encoding="utf-8")
    code = main(["extract", str(tmp_path / "none.mcap"), "--robot", "ur5", "--trials",
                 str(table), "-o", str(tmp_path / "ds"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == SegmentationError.exit_code and "t.csv:2: " in err, err
    assert "object label" in err or "\n" in label  # a newline splits the line: refused too
    with pytest.raises(ConfigError):
        parse_object(label)  # what train / evaluate would have said later


def test_bag_events_with_bad_labels_or_behaviors_are_counted_not_extracted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spans = trials(3)
    spans[1] = (*spans[1][:2], "x/../y-rice-1g", spans[1][3])
    msgs = session(spans)
    bag = write_bag(tmp_path / "bag", msgs)
    code = main(["extract", str(bag), "--robot", "ur5", "-o", str(tmp_path / "ds"), "--json",
                 "--no-progress"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    failed = json.dumps(summary["failed_messages"])
    assert "/ikt/behavior_events" in failed and "x/../y-rice-1g" in failed
    assert FeatureDataset.load(tmp_path / "ds").objects("ur5") == ["blue-rice-100g",
                                                                   "red-beans-22g"]
    event = convert.behavior_event_msg(BehaviorEventRecord(
        t_ns=1, robot="ur5", behavior="look", object_label="", trial=0, phase=EventPhase.START))
    with pytest.raises(MessageError, match="unknown behavior 'look'"):
        convert.behavior_event_to_record(event)


# --- class 8: replay never loses trials silently -----------------------------------------------

def _zero_stamps(src: Path, dst: Path) -> Path:
    """``src`` with every sensor message's header stamp set to 0 (a driver without a clock)."""
    with BagReader(src) as reader, BagWriter(dst, "mcap") as writer:
        for topic, info in reader.topics.items():
            writer.add_topic(topic, info.msgtype)
        for m in reader.messages():
            msg = m.msg
            if m.topic != "/ikt/behavior_events" and hasattr(msg, "header"):
                zero = type(msg.header.stamp)(sec=0, nanosec=0)
                msg = dataclasses.replace(msg, header=dataclasses.replace(msg.header, stamp=zero))
            writer.write(m.topic, m.t_ns, msg)
    return dst


def test_replay_that_loses_trials_says_so_and_exits_14(
    tmp_path: Path, tmp_path_factory: pytest.TempPathFactory,
    capsys: pytest.CaptureFixture[str]
) -> None:
    base = tmp_path_factory.getbasetemp()
    bag, bundle_dir = support.sim_bag(base), support.sim_bundle(base)
    assert main(["replay", "--bag", str(bag), "--bundle", str(bundle_dir)]) == 0
    assert "segmentation: emitted" in capsys.readouterr().out  # always printed
    zero = _zero_stamps(bag, tmp_path / "zero")
    out = tmp_path / "p.jsonl"
    code = main(["replay", "--bag", str(zero), "--bundle", str(bundle_dir), "--out", str(out)])
    captured = capsys.readouterr()
    assert code == IncompleteError.exit_code, captured.err
    assert "segmentation:" in captured.out and "lost: " in captured.out
    assert "trials gave no prediction" in captured.err and "Traceback" not in captured.err
    assert out.exists()  # what was predicted (here: nothing) is still written
    code = main(["replay", "--bag", str(bag), "--bundle", str(bundle_dir), "--robot", "baxter"])
    captured = capsys.readouterr()
    assert code == IncompleteError.exit_code, captured  # was: "0 trials", exit 0
    assert "events are of another robot" in captured.err and "Traceback" not in captured.err


# --- the whole issue: bounded memory and time ----------------------------------------------------

def test_hostile_inputs_stay_under_4gb_and_a_minute(toy: Path, bundle: Path,
                                                    tmp_path: Path) -> None:
    """``ulimit -v 4000000``: every hostile input of this file ends in its documented code."""
    huge = _with_arrays(toy, tmp_path / "h", _hostile_header((10**12,)))
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("a: &a [x, x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 10)}]\n"
        for p, c in zip("abcdefgh", "bcdefghi", strict=True)), encoding="utf-8")
    sparse = tmp_path / "sparse"
    shutil.copytree(bundle, sparse)
    with (sparse / "arrays.npz").open("r+b") as fh:
        fh.truncate(3 << 30)
    zero = tmp_path / "zero.mcap"
    zero.symlink_to("/dev/zero")
    cases = [(["info", str(huge)], DatasetError.exit_code),
             (["extract", str(zero), "--robot", str(bomb), "-o", str(tmp_path / "o")],
              ConfigError.exit_code),
             (["inspect", str(zero)], BagError.exit_code),
             (["replay", "--bag", str(zero), "--bundle", str(sparse)], BundleError.exit_code)]

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_AS, (4_000_000 * 1024, 4_000_000 * 1024))

    env = {**os.environ, "PYTHONPATH": str(REPO)}
    for argv, expected in cases:
        started = time.monotonic()
        done = subprocess.run([sys.executable, "-m", "ikt_ros.cli", *argv], env=env, text=True,
                              capture_output=True, preexec_fn=limit, timeout=60, check=False)
        assert done.returncode == expected, (argv, done.stderr)
        assert "Traceback" not in done.stderr and "MemoryError" not in done.stderr
        assert time.monotonic() - started < 60


# --- class 15: notes must be true, duplicates used once ----------------------------------------

def test_a_long_pause_between_trials_is_not_a_wrong_sample_rate(tmp_path: Path) -> None:
    spans = trials(2)
    late = 60 * 1_000_000_000  # the robot idles a minute before the third trial
    spans.append((spans[1][0] + late, spans[1][1] + late, "red-beans-22g", 2))
    pause = (spans[1][1] + 500_000_000, spans[2][0] - 500_000_000)
    msgs = [m for m in session(spans, audio=True)
            if not (m[0] == "/audio/audio_stamped" and pause[0] < m[2] < pause[1])]
    bag = write_bag(tmp_path / "bag", msgs)
    assert not [p for t in inspect_bag(bag).topics for p in t.problems if "advance" in p]
    dataset, summary = extract_bags([bag], UR5)
    assert not [n for n in summary.notes if "samples per second" in n], summary.notes
    assert dataset.objects("ur5") == ["blue-rice-100g", "green-pasta-150g", "red-beans-22g"]


def test_duplicated_messages_are_used_once_and_counted(tmp_path: Path) -> None:
    msgs = session(trials(3))
    doubled = sorted(msgs + [m for m in msgs if m[0] == "/joint_states"], key=lambda m: m[2])
    clean_ds, _ = extract_bags([write_bag(tmp_path / "clean", msgs)], UR5)
    bag = write_bag(tmp_path / "doubled", doubled)
    dataset, summary = extract_bags([bag], UR5)
    n_joint = sum(m[0] == "/joint_states" for m in msgs)
    inside = summary.samples["duplicate_samples.effort"]
    assert 0 < inside <= n_joint and summary.problems
    assert any("samples dropped by segmentation" in line for line in summary.lines())
    effort = Context("shake", "effort")
    np.testing.assert_array_equal(dataset.block("ur5", effort).X,
                                  clean_ds.block("ur5", effort).X)  # not used twice
    problems = {t.topic: t.problems for t in inspect_bag(bag).topics}
    assert any(f"{n_joint} messages repeat the previous header stamp" in p
               for p in problems["/joint_states"])  # no longer "healthy"


# --- class 7: finite but absurd sensor values --------------------------------------------------

def test_absurd_finite_sensor_values_are_counted_and_dropped(tmp_path: Path) -> None:
    msgs = session(trials(3))
    absurd = 0
    for i, (topic, msgtype, t, _) in enumerate(msgs):
        if topic == "/joint_states" and i % 7 == 0:
            js = JointSample(t_ns=t, position=np.zeros(6), velocity=np.zeros(6),
                             effort=np.full(6, 1e300))
            msgs[i] = (topic, msgtype, t, convert.joint_state_msg(js, UR5.joints))
            absurd += 6
        elif topic == "/wrench" and i % 11 == 0:
            ws = WrenchSample(t_ns=t, force=np.array([1e200, 0.0, 0.0]), torque=np.zeros(3))
            msgs[i] = (topic, msgtype, t, convert.wrench_msg(ws))
    dataset, summary = extract_bags([write_bag(tmp_path / "bag", msgs)], UR5)
    notes = " ".join(summary.notes)
    assert f"{absurd} implausible values (|value| > 10000" in notes, notes
    assert "samples hold implausible forces (|f| > 100000 N" in notes
    for context in dataset.contexts("ur5"):
        X = dataset.block("ur5", context).X
        assert np.isfinite(X).all() and np.abs(X).max() < 1e3  # nothing of 1e300 got in
    strict = validate_profile_dict({**yaml.safe_load((REPO / "config" / "ur5.yaml").read_text(
        encoding="utf-8")), "plausible": {"effort": 0.5}}, "strict.yaml")
    assert strict.plausible == {"effort": 0.5, "force": 1e5}
    _, summary = extract_bags([tmp_path / "bag"], strict)
    assert "implausible values (|value| > 0.5" in " ".join(summary.notes)  # configurable


def test_messages_above_the_size_cap_are_refused_undecoded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import ikt_ros.extract_stream as stream

    msgs = session(trials(2), audio=True)
    bag = write_bag(tmp_path / "bag", msgs)
    decoded: list[str] = []
    real = BagReader.deserialize

    def spy(self: BagReader, raw: bytes | memoryview, msgtype: str) -> object:
        decoded.append(msgtype)
        return real(self, raw, msgtype)

    monkeypatch.setattr(BagReader, "deserialize", spy)
    monkeypatch.setattr(stream, "MAX_MESSAGE_BYTES", 1000)  # audio chunks are 1.3 kB here
    dataset, summary = extract_bags([bag], UR5)
    n_audio = sum(m[0] == "/audio/audio_stamped" for m in msgs)
    assert summary.failed_messages.counts["/audio/audio_stamped"] == n_audio
    assert "more than the 1000-byte cap" in summary.failed_messages.first["/audio/audio_stamped"]
    assert "audio_common_msgs/msg/AudioDataStamped" not in decoded  # never decoded
    assert [c.modality for c in dataset.contexts("ur5")] == ["effort", "force"]


def test_every_text_input_refuses_a_fifo_at_once(
    tmp_path: Path, toy: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)  # reading it would block forever: each door must refuse before reading
    cases = [
        (["extract", str(tmp_path / "b.mcap"), "--robot", "ur5", "--trials", str(fifo), "-o",
          str(tmp_path / "o")], SegmentationError.exit_code),
        (["import-upstream", str(fifo), "--metadata", str(fifo), "--robot", "ur5", "-o",
          str(tmp_path / "o")], DatasetError.exit_code),
        (["train", "--target", str(toy), "--method", "baseline", "--task", "weight",
          "--target-objects", str(fifo), "-o", str(tmp_path / "o")], ConfigError.exit_code),
        (["simulate", "--robot", "ur5", "--object-list", str(fifo), "-o", str(tmp_path / "o")],
         ConfigError.exit_code),
        (["replay", "--bag", str(fifo), "--bundle", str(tmp_path), "--params", str(fifo)],
         None),
    ]
    for argv, expected in cases:
        started = time.monotonic()
        code = main(argv)
        err = capsys.readouterr().err
        assert (code == expected if expected else code != 0), (argv, err)
        assert "FIFO" in err or expected is None, err
        assert "Traceback" not in err and time.monotonic() - started < 10
