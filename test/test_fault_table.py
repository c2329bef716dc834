"""docs/faults.md cannot rot: every test it names exists, every fault test is named in it."""

from __future__ import annotations

import ast
import re
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
TABLE = REPO / "docs" / "faults.md"
REFERENCE = re.compile(r"(test_[a-z0-9_]+\.py)::(test_[A-Za-z0-9_]+)")


def _rows() -> list[list[str]]:
    rows = []
    for line in TABLE.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and len(cells) == 3 and cells[0] not in ("Case", "---"):
            rows.append(cells)
    return rows


def _tests(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    return {node.name for node in tree.body
            if isinstance(node, ast.FunctionDef) and node.name.startswith("test_")}


def test_every_row_names_tests_that_exist() -> None:
    rows = _rows()
    assert len(rows) >= 35  # the cases of issue 7, in four tables
    for case, outcome, tests in rows:
        refs = REFERENCE.findall(tests)
        assert refs, f"{case!r}: no test named"
        assert outcome, f"{case!r}: no outcome"
        for file, name in refs:
            path = REPO / "test" / file
            assert path.is_file(), f"{case!r}: {file} does not exist"
            assert name in _tests(path), f"{case!r}: {file}::{name} does not exist"


def test_every_fault_test_is_in_the_table() -> None:
    named = {ref for _, _, tests in _rows() for ref in REFERENCE.findall(tests)}
    for path in sorted((REPO / "test").glob("test_faults_*.py")):
        for name in sorted(_tests(path)):
            assert (path.name, name) in named, f"{path.name}::{name} is not in docs/faults.md"


def test_cases_of_the_issue_are_all_there() -> None:
    cases = " ".join(row[0].lower() for row in _rows())
    for needle in ("truncated mcap", "compressed mcap chunk", ".db3", "ros 1 bag",
                   "roslib/header", "empty message definition", "metadata.yaml",
                   "two types", "required topics", "unknown custom types",
                   "out-of-order", "clock jump", "duplicate start", "end without start",
                   "zero-length", "nan", "empty effort", "joints renamed", "flat-lined",
                   "1 khz", "mp3", "sample rate", "never sends end", "tampered", "truncated",
                   "format version", "feature configuration", "hostile pickle",
                   "/predict_properties", "exception in any callback", "diagnostics",
                   "bounded", "fuzz"):
        assert needle in cases, f"no row for {needle!r}"


def test_cases_of_issue_13_are_all_there() -> None:
    cases = " ".join(row[0].lower() for row in _rows())
    for needle in ("user's", "interrupted", "full disk", "read-only", "unknown extension",
                   "n_fft: 1000000000", "shape of 10^12", "decompressed size", "size cap",
                   "fifo", "symlink leaving", "robot: null", "deep alias", "absurd",
                   "losing trials", "one class", "head", "ctrl-c", "--rate nan",
                   "--source", "labels", "manifest edited", "3 gb sparse", "empty test set",
                   "not a number", "pause between trials", "duplicated", "4 gb"):
        assert needle in cases, f"no row for {needle!r}"
