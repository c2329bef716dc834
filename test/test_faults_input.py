"""Careless and hostile input, round two (issue 13): one test per class and door.

Each test goes through a real door (the ``ikt`` command, a reader, a loader) and checks the
documented outcome: one line naming the file / flag / field, the documented exit code, no
traceback, nothing written that looks complete but is not. docs/faults.md names every test here.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import synthetic_dataset

import ikt_ros.cli as cli
from ikt_ros.cli import main
from ikt_ros.errors import ConfigError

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
                 "--task", "weight", "-o", str(tmp_path / "b")])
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


def test_ctrl_c_in_a_running_command_exits_130(tmp_path: Path) -> None:
    proc = _ikt("simulate", "--robot", "ur5", "-o", str(tmp_path / "bag"), "--no-progress")
    assert proc.stderr is not None
    time.sleep(3.0)  # past the imports, inside the simulation
    proc.send_signal(signal.SIGINT)
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == cli.INTERRUPT_EXIT, err
    assert "Traceback" not in err and "interrupted" in err
    assert not (tmp_path / "bag").exists()
