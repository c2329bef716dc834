"""No command deletes or overwrites what it did not write (ikt_ros.io.outputs, issue 13 class 1).

Every door that writes a folder (``ikt train``, ``ikt extract``, ``ikt import-upstream``,
``Bundle.save``, ``FeatureDataset.save``) goes through one claim/publish mechanism; these tests
try each door against a user's folder, a file, a symlink and our own earlier output.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from conftest import synthetic_dataset

from ikt_ros.bundle import load_bundle
from ikt_ros.cli import main
from ikt_ros.dataset import FeatureDataset
from ikt_ros.errors import OutputError
from ikt_ros.io.outputs import (
    BUNDLE,
    DATASET,
    atomic_file,
    claim_file,
    claim_folder,
    foreign_entries,
    write_file_atomic,
    write_folder,
)


def _user_folder(path: Path) -> Path:
    path.mkdir()
    (path / "thesis.tex").write_text("years of work\n", encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def toy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return synthetic_dataset("toy", objects=8, trials=3, behaviors=("hold",)).save(
        tmp_path_factory.mktemp("toy") / "ds")


def _train(toy: Path, out: Path, *extra: str) -> int:
    return main(["train", "--target", str(toy), "--method", "baseline", "--task", "weight",
                 "-o", str(out), *extra])


def test_train_refuses_a_users_folder_even_with_overwrite(
    toy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mine = _user_folder(tmp_path / "results")
    assert _train(toy, mine) == OutputError.exit_code
    assert "exists and is not empty; not overwriting" in capsys.readouterr().err
    assert _train(toy, mine, "--overwrite") == OutputError.exit_code
    err = capsys.readouterr().err
    assert "not an ikt_ros bundle" in err and "Traceback" not in err
    assert (mine / "thesis.tex").read_text(encoding="utf-8") == "years of work\n"
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]


def test_train_replaces_only_its_own_bundle(toy: Path, tmp_path: Path) -> None:
    out = tmp_path / "bundle"
    assert _train(toy, out) == 0
    first = json.loads((out / "manifest.json").read_text(encoding="utf-8"))["created"]
    assert _train(toy, out) == OutputError.exit_code  # exists: needs --overwrite
    assert _train(toy, out, "--overwrite", "--seed", "3") == 0
    assert load_bundle(out).manifest["seed"] == 3
    assert json.loads((out / "manifest.json").read_text(encoding="utf-8"))["created"] >= first
    # A user's file dropped into our bundle makes it not ours any more.
    (out / "notes.txt").write_text("mine\n", encoding="utf-8")
    assert _train(toy, out, "--overwrite") == OutputError.exit_code
    assert (out / "notes.txt").exists() and load_bundle(out).manifest["seed"] == 3
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")], "no staging left"


def test_extract_and_import_doors_refuse_a_users_folder(
    toy: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    mine = _user_folder(tmp_path / "data")
    code = main(["import-upstream", str(tmp_path / "nope.bin"), "--metadata",
                 str(tmp_path / "nope.bin"), "--robot", "ur5", "-o", str(mine), "--overwrite"])
    assert code == OutputError.exit_code  # refused before the (missing) input is even read
    assert "not an ikt_ros dataset" in capsys.readouterr().err
    code = main(["extract", str(tmp_path / "no.bag"), "--robot", "ur5", "-o", str(mine),
                 "--overwrite", "--no-progress"])
    assert code == OutputError.exit_code
    assert sorted(p.name for p in mine.iterdir()) == ["thesis.tex"]


def test_library_saves_guard_the_same_way(toy: Path, tmp_path: Path) -> None:
    ds = FeatureDataset.load(toy)
    mine = _user_folder(tmp_path / "mine")
    with pytest.raises(OutputError, match="not an ikt_ros dataset"):
        ds.save(mine)
    bundle = load_bundle(_bundle(toy, tmp_path))
    with pytest.raises(OutputError, match="not an ikt_ros bundle"):
        bundle.save(mine)
    with pytest.raises(OutputError, match="not an ikt_ros bundle"):
        bundle.save(toy)  # a dataset is ours, but not a bundle
    assert (mine / "thesis.tex").exists() and FeatureDataset.load(toy).robots == ["toy"]
    again = ds.save(tmp_path / "copy")
    assert ds.save(again) == again  # our own dataset is replaced (library: the caller decided)


def _bundle(toy: Path, tmp_path: Path) -> Path:
    out = tmp_path / "b"
    if not out.exists():
        assert _train(toy, out) == 0
    return out


def test_claims_refuse_files_symlinks_and_wrong_kinds(tmp_path: Path) -> None:
    a_file = tmp_path / "f.json"
    a_file.write_text("{}", encoding="utf-8")
    with pytest.raises(OutputError, match="is a file; a bundle is written as a new folder"):
        claim_folder(a_file, BUNDLE, overwrite=True)
    link = tmp_path / "link"
    os.symlink(_user_folder(tmp_path / "real"), link)
    with pytest.raises(OutputError, match="symbolic link"):
        claim_folder(link, DATASET, overwrite=True)
    with pytest.raises(OutputError, match="is a folder; expected a new file name"):
        claim_file(tmp_path / "real", overwrite=True, flag="--json")
    with pytest.raises(OutputError, match="exists already; not overwriting"):
        claim_file(a_file, overwrite=False, flag="--json")
    assert claim_file(a_file, overwrite=True, flag="--json") == a_file
    (tmp_path / "empty").mkdir()
    assert claim_folder(tmp_path / "empty", DATASET, overwrite=False) == tmp_path / "empty"
    # A marker that claims to be ours but names a file the folder does not list.
    fake = tmp_path / "fake"
    write_folder(fake, {"index.json": b'{"format": "ikt_ros.dataset"}', "arrays.npz": b""},
                 DATASET)
    assert foreign_entries(fake, DATASET) == []
    (fake / "sub").mkdir()
    assert foreign_entries(fake, DATASET) == ["sub"]


def test_atomic_file_leaves_the_old_file_on_failure(tmp_path: Path) -> None:
    out = tmp_path / "report.json"
    out.write_text("old\n", encoding="utf-8")
    with pytest.raises(KeyboardInterrupt), atomic_file(out) as fh:
        fh.write("half a rep")
        raise KeyboardInterrupt
    assert out.read_text(encoding="utf-8") == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json"]
    with atomic_file(out) as fh:
        fh.write("new\n")
    assert out.read_text(encoding="utf-8") == "new\n"


def test_outputs_get_the_modes_a_plain_write_would_give(toy: Path, tmp_path: Path) -> None:
    """Staging names come from mkstemp/mkdtemp (0600/0700); the outputs must not keep that
    (a bundle copied to the robot must be readable by the ROS user)."""
    umask = os.umask(0o022)
    try:
        report = write_file_atomic(tmp_path / "r.json", "{}\n")
        folder = write_folder(tmp_path / "ds", {"index.json": b"{}", "arrays.npz": b""}, DATASET)
    finally:
        os.umask(umask)
    assert report.stat().st_mode & 0o777 == 0o644
    assert folder.stat().st_mode & 0o777 == 0o755
    assert (folder / "index.json").stat().st_mode & 0o777 == 0o644
