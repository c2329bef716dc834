"""Trial tables -> behavior events (ikt_ros.trial_table)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ikt_ros.errors import SegmentationError
from ikt_ros.records import EventPhase, JointSample
from ikt_ros.segmentation import Segmenter, merge_by_stamp, segment_stream
from ikt_ros.trial_table import (
    load_trial_events,
    parse_trial_table,
    read_trial_table,
    trial_table_events,
)

HEADER = "start_s,end_s,behavior,object,trial"
NS = 1_000_000_000


def write(tmp_path: Path, *lines: str) -> Path:
    path = tmp_path / "trials.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_valid_table(tmp_path: Path) -> None:
    path = write(
        tmp_path,
        "# recorded on the UR5, 2024-01-01",
        " trial , object,behavior,start_s,end_s",  # any column order, spaces trimmed
        "1, ,drop,1700000020.0,1700000023.5",
        "",
        "0,a-b-1g,shake,1700000012.123456789,1700000015.25",
    )
    rows = read_trial_table(path)
    assert [r.line for r in rows] == [5, 3]  # sorted by start
    first = rows[0]
    assert first.start_ns == 1700000012123456789  # exact nanoseconds (decimal parsing)
    assert first.end_ns == 1700000015250000000
    assert (first.behavior, first.object_label, first.trial) == ("shake", "a-b-1g", 0)
    assert rows[1].object_label == ""  # unlabeled run
    events = trial_table_events(rows, robot="ur5")
    assert [(e.t_ns, e.phase) for e in events] == [
        (rows[0].start_ns, EventPhase.START), (rows[0].end_ns, EventPhase.END),
        (rows[1].start_ns, EventPhase.START), (rows[1].end_ns, EventPhase.END)]
    assert {e.robot for e in events} == {"ur5"}


def test_touching_trials_put_end_before_start(tmp_path: Path) -> None:
    path = write(tmp_path, HEADER, "2,3,pick,a-b-1g,1", "1,2,grasp,a-b-1g,0")
    events = load_trial_events(path, robot="ur5")
    assert [(e.t_ns // NS, e.phase, e.trial) for e in events] == [
        (1, EventPhase.START, 0), (2, EventPhase.END, 0), (2, EventPhase.START, 1),
        (3, EventPhase.END, 1)]


@pytest.mark.parametrize(
    ("lines", "where", "message"),
    [
        (["start_s,end_s,behavior,trial", "1,2,shake,0"], ":1:", "missing column.*object"),
        ([HEADER + ",note", "1,2,shake,a-b-1g,0,x"], ":1:", "unknown column.*note"),
        (["start_s,start_s,end_s,behavior,object,trial"], ":1:", "repeated column.*start_s"),
        ([HEADER, "1,2,shake,a"], ":2:", "expected 5 fields"),
        ([HEADER, "1,2,shake,a-b-1g,0", "x1,3,shake,a-b-1g,1"],
         ":3:", "start_s 'x1' is not a number"),
        ([HEADER, "1,nan,shake,a-b-1g,0"], ":2:", "end_s 'nan' is not a finite"),
        ([HEADER, "1,inf,shake,a-b-1g,0"], ":2:", "not a finite"),
        ([HEADER, "-1,2,shake,a-b-1g,0"], ":2:", "negative"),
        ([HEADER, "# c", "", "2,2,shake,a-b-1g,0"],
         ":4:", "end_s 2 must be greater than start_s 2"),
        ([HEADER, "3,2,shake,a-b-1g,0"], ":2:", "greater than"),
        ([HEADER, "1,2,look,a-b-1g,0"], ":2:", "unknown behavior 'look'"),
        ([HEADER, "1,2,shake,a-b-1g,one"], ":2:", "trial 'one' is not an integer"),
        ([HEADER, "1,2,shake,a-b-1g,-1"], ":2:", "trial -1 must be >= 0"),
        ([HEADER, "1,3,shake,a-b-1g,0", "2.5,4,drop,a-b-1g,0"],
         ":3:", "overlaps the trial on line 2"),
        ([HEADER, "5,6,shake,a-b-1g,0", "1,5.5,drop,a-b-1g,0"],
         ":2:", "overlaps the trial on line 3"),
        ([HEADER, "1,2,shake,a-b-1g,0", "3,4,shake,a-b-1g,0"], ":3:", "already on line 2"),
        ([HEADER], "", "no trials"),
        (["# only a comment"], "", "empty trial table"),
    ],
)
def test_errors_name_file_and_line(
    tmp_path: Path, lines: list[str], where: str, message: str
) -> None:
    path = write(tmp_path, *lines)
    with pytest.raises(SegmentationError, match=message) as info:
        read_trial_table(path)
    assert str(info.value).startswith(f"{path}{where}")


def test_unreadable_file(tmp_path: Path) -> None:
    with pytest.raises(SegmentationError, match="cannot read the trial table"):
        read_trial_table(tmp_path / "absent.csv")
    bad = tmp_path / "latin1.csv"
    bad.write_bytes(HEADER.encode() + b"\n1,2,shake,caf\xe9,0\n")
    with pytest.raises(SegmentationError, match="not UTF-8"):
        read_trial_table(bad)


def test_custom_behaviors_and_source_name() -> None:
    rows = parse_trial_table([HEADER, "1,2,look,a-b-1g,0"], behaviors=("look",))
    assert rows[0].behavior == "look"
    with pytest.raises(SegmentationError, match=r"^mem:2: unknown behavior"):
        parse_trial_table([HEADER, "1,2,look,a-b-1g,0"], source="mem")


def test_table_events_drive_the_segmenter(tmp_path: Path) -> None:
    path = write(tmp_path, HEADER, "1.0,2.0,shake,a-b-1g,0", "2.5,3.0,drop,b-c-2g,1")
    events = load_trial_events(path, robot="ur5")
    samples = [JointSample(t_ns=t, position=np.zeros(6), velocity=np.zeros(6),
                           effort=np.full(6, t / NS)) for t in range(0, 4 * NS, 10_000_000)]
    seg = Segmenter(robot="ur5", n_joints=6, reorder_window_s=0.0)
    trials = list(segment_stream(merge_by_stamp(events, samples), seg))
    assert [(t.behavior, t.object_label, len(t.effort)) for t in trials] == [
        ("shake", "a-b-1g", 100), ("drop", "b-c-2g", 50)]
    assert seg.report.summary()["emitted"] == 2
