"""Trial tables: behavior events for bags recorded without them.

A trial table is a CSV file with the header ``start_s,end_s,behavior,object,trial`` (in any column
order) and one row per trial::

    start_s,end_s,behavior,object,trial
    1700000012.250,1700000015.250,shake,red-rice-100g,0
    # comment lines and blank lines are skipped
    1700000020.0,1700000023.5,drop,,1

An optional ``object_id`` column carries the object-instance key of the exploration session
(what ``BehaviorEvent.object_id`` carries; ``ikt_ros.rig`` writes it).

``start_s`` / ``end_s`` are header-stamp seconds of the bag's clock (parsed as decimals, so
nanoseconds are exact), ``object`` may be empty (an unlabeled run), ``trial`` is an integer >= 0.
Every problem raises :class:`SegmentationError` naming the file and line: a missing or unknown
column, a row with the wrong number of fields, a non-numeric or non-finite time, ``end_s <=
start_s``, a negative time, an unknown behavior, a bad trial index, two rows for the same
behavior/object/trial, trials that overlap (touching is allowed), or no rows at all.

:func:`trial_table_events` turns the rows into START / END :class:`BehaviorEventRecord` pairs in
stamp order, to be merged with the bag's samples (``segmentation.merge_by_stamp``) and cut by the
same :class:`~ikt_ros.segmentation.Segmenter` as a live stream.
"""

from __future__ import annotations

import csv
import itertools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from decimal import Decimal, InvalidOperation
from pathlib import Path

from ikt_ros.errors import SegmentationError
from ikt_ros.files import read_bounded
from ikt_ros.limits import MAX_TABLE_BYTES
from ikt_ros.records import BEHAVIORS, BehaviorEventRecord, EventPhase, label_problem

__all__ = [
    "COLUMNS",
    "OPTIONAL_COLUMNS",
    "TrialTableRow",
    "load_trial_events",
    "parse_trial_table",
    "read_trial_table",
    "trial_table_events",
]

COLUMNS: tuple[str, ...] = ("start_s", "end_s", "behavior", "object", "trial")
"""The columns a trial table must have."""

OPTIONAL_COLUMNS: tuple[str, ...] = ("object_id",)
"""Columns a trial table may have besides :data:`COLUMNS`."""

_NS = Decimal(1_000_000_000)


@dataclass(frozen=True)
class TrialTableRow:
    """One trial of a table: ``[start_ns, end_ns)`` and its labels; ``line`` is 1-based."""

    line: int
    start_ns: int
    end_ns: int
    behavior: str
    object_label: str
    trial: int
    object_id: str = ""


_MAX_S = Decimal(2**63 - 1) / _NS  # int64 nanoseconds: the year 2262


def _seconds_to_ns(text: str, column: str, where: str) -> int:
    try:
        value = Decimal(text.strip())
    except InvalidOperation as err:
        raise SegmentationError(f"{where}: {column} {text!r} is not a number") from err
    if not value.is_finite():
        raise SegmentationError(f"{where}: {column} {text!r} is not a finite number")
    if value < 0:
        raise SegmentationError(f"{where}: {column} {text!r} is negative")
    if value > _MAX_S:
        raise SegmentationError(f"{where}: {column} {text!r} is beyond the int64 nanosecond "
                                "range of ROS time")
    return int((value * _NS).to_integral_value())


def _parse_row(
    fields: dict[str, str], where: str, line: int, behaviors: Sequence[str]
) -> TrialTableRow:
    start = _seconds_to_ns(fields["start_s"], "start_s", where)
    end = _seconds_to_ns(fields["end_s"], "end_s", where)
    if end <= start:
        raise SegmentationError(
            f"{where}: end_s {fields['end_s'].strip()} must be greater than "
            f"start_s {fields['start_s'].strip()}"
        )
    behavior, label = fields["behavior"].strip(), fields["object"].strip()
    problem = label_problem(behavior, label, behaviors)
    if problem is not None:  # bag events are refused by the same rule (io.convert)
        raise SegmentationError(f"{where}: {problem}")
    text = fields["trial"].strip()
    try:
        trial = int(text)
    except ValueError as err:
        raise SegmentationError(f"{where}: trial {text!r} is not an integer") from err
    if trial < 0:
        raise SegmentationError(f"{where}: trial {trial} must be >= 0")
    return TrialTableRow(line, start, end, behavior, label, trial,
                         fields.get("object_id", "").strip())


def parse_trial_table(
    lines: Iterable[str], *, source: str = "<trial table>", behaviors: Sequence[str] = BEHAVIORS
) -> list[TrialTableRow]:
    """Parse and validate trial-table text (``lines`` without or with line ends).

    :param source: the file name used in error messages.
    :param behaviors: behaviors accepted in the ``behavior`` column.
    :returns: the rows sorted by start time.
    :raises SegmentationError: naming ``source`` and the line of the first problem.
    """
    numbered = (
        (n, text) for n, text in enumerate(lines, start=1)
        if text.strip() and not text.lstrip().startswith("#")
    )
    header: list[str] | None = None
    rows: list[TrialTableRow] = []
    for line, text in numbered:
        where = f"{source}:{line}"
        try:
            fields = next(csv.reader([text]))
        except csv.Error as err:
            raise SegmentationError(f"{where}: not valid CSV ({err})") from err
        if header is None:
            header = [name.strip() for name in fields]
            missing = [c for c in COLUMNS if c not in header]
            unknown = [c for c in header if c not in COLUMNS + OPTIONAL_COLUMNS]
            duplicated = sorted({c for c in header if header.count(c) > 1})
            if missing or unknown or duplicated:
                problems = [f"missing column(s) {', '.join(missing)}"] if missing else []
                problems += [f"unknown column(s) {', '.join(unknown)}"] if unknown else []
                problems += [f"repeated column(s) {', '.join(duplicated)}"] if duplicated else []
                raise SegmentationError(
                    f"{where}: bad header ({'; '.join(problems)}); expected {','.join(COLUMNS)}"
                )
            continue
        if len(fields) != len(header):
            raise SegmentationError(
                f"{where}: expected {len(header)} fields ({','.join(header)}), got {len(fields)}"
            )
        rows.append(_parse_row(dict(zip(header, fields, strict=True)), where, line, behaviors))
    if header is None:
        raise SegmentationError(f"{source}: empty trial table (no header {','.join(COLUMNS)})")
    if not rows:
        raise SegmentationError(f"{source}: trial table has a header but no trials")
    _check_unique(rows, source)
    rows.sort(key=lambda r: (r.start_ns, r.line))
    for before, after in itertools.pairwise(rows):
        if after.start_ns < before.end_ns:
            raise SegmentationError(
                f"{source}:{after.line}: trial overlaps the trial on line {before.line} "
                f"(starts {after.start_ns / 1e9:.9f} s, before that one ends at "
                f"{before.end_ns / 1e9:.9f} s)"
            )
    return rows


def _check_unique(rows: list[TrialTableRow], source: str) -> None:
    seen: dict[tuple[str, str, int], int] = {}
    for row in rows:
        key = (row.behavior, row.object_label, row.trial)
        if key in seen:
            raise SegmentationError(
                f"{source}:{row.line}: behavior {row.behavior!r}, object {row.object_label!r}, "
                f"trial {row.trial} already on line {seen[key]}"
            )
        seen[key] = row.line


def read_trial_table(
    path: str | Path, *, behaviors: Sequence[str] = BEHAVIORS
) -> list[TrialTableRow]:
    """Read and validate a trial-table file; see :func:`parse_trial_table`."""
    file = Path(path)
    raw = read_bounded(file, MAX_TABLE_BYTES, error=SegmentationError, what="trial table")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise SegmentationError(f"{file}: trial table is not UTF-8 text ({err})") from err
    return parse_trial_table(text.splitlines(), source=str(file), behaviors=behaviors)


def trial_table_events(rows: Iterable[TrialTableRow], *, robot: str) -> list[BehaviorEventRecord]:
    """START and END events of each row, in stamp order (an END before a START at equal stamps)."""
    events: list[tuple[int, int, BehaviorEventRecord]] = []
    for row in rows:
        for t, phase in ((row.start_ns, EventPhase.START), (row.end_ns, EventPhase.END)):
            record = BehaviorEventRecord(
                t_ns=t, robot=robot, behavior=row.behavior, object_label=row.object_label,
                trial=row.trial, phase=phase, object_id=row.object_id,
            )
            events.append((t, 0 if phase is EventPhase.END else 1, record))
    events.sort(key=lambda e: (e[0], e[1]))
    return [record for _, _, record in events]


def load_trial_events(
    path: str | Path, *, robot: str, behaviors: Sequence[str] = BEHAVIORS
) -> list[BehaviorEventRecord]:
    """:func:`read_trial_table` then :func:`trial_table_events`."""
    return trial_table_events(read_trial_table(path, behaviors=behaviors), robot=robot)
