"""Trial tables written by the behavior script itself, for rigs that run without ROS.

::

    from ikt_ros.rig import TrialTableWriter, behavior_events

    with TrialTableWriter("trials.csv", robot="gizmo") as table:      # clock: time.time_ns
        with behavior_events.trial(table, "shake", object_id="cup-3", label="red-rice-50g"):
            arm.shake()

Each completed trial is one row of the trial-table format that ``ikt extract --trials`` reads
(:mod:`ikt_ros.trial_table`: ``start_s,end_s,behavior,object,trial`` plus ``object_id``),
written and flushed when the trial ends, so a crash loses at most the open trial. An aborted
trial is kept as a comment line (``# ABORT ...`` with the reason), which the reader skips.
Times are the ``clock``'s integer nanoseconds written as exact decimal seconds: give the clock
your sensors stamp their data with (the default, ``time.time_ns``, is the wall clock that most
drivers stamp with).
"""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType

from ikt_ros.errors import ConfigError
from ikt_ros.records import BehaviorEventRecord, EventPhase
from ikt_ros.rig.runner import TrialRunner
from ikt_ros.trial_table import COLUMNS

__all__ = ["HEADER", "TrialTableWriter", "seconds_text"]

HEADER: tuple[str, ...] = (*COLUMNS, "object_id")
"""The columns written, in order."""

_NS = 1_000_000_000


def seconds_text(t_ns: int) -> str:
    """Integer nanoseconds as exact decimal seconds, ``1700000012.250000000``."""
    if t_ns < 0:
        raise ConfigError(f"time {t_ns} ns: a trial table needs times >= 0")
    return f"{t_ns // _NS}.{t_ns % _NS:09d}"


class TrialTableWriter(TrialRunner):
    """A :class:`~ikt_ros.rig.runner.TrialRunner` that writes a trial table (module docstring).

    :param path: the CSV file to write (refused if it exists, unless ``overwrite``).
    :param robot: the robot's profile name (kept for the records; not a column).
    :param clock: integer nanoseconds on the sensors' clock.
    """

    def __init__(self, path: str | Path, *, robot: str = "",
                 clock: Callable[[], int] = time.time_ns, overwrite: bool = False) -> None:
        super().__init__(robot)
        self.path = Path(path)
        if self.path.exists() and not overwrite:
            raise ConfigError(f"{self.path}: exists already; not overwriting")
        self.clock = clock
        try:
            self._file = self.path.open("w", encoding="utf-8", newline="")
        except OSError as err:
            raise ConfigError(f"{self.path}: cannot write the trial table "
                              f"({err.strerror})") from err
        self._write_line(HEADER)
        self._start: BehaviorEventRecord | None = None
        self.rows = 0

    def now_ns(self) -> int:
        """The clock's time (int ns)."""
        return int(self.clock())

    def _write_line(self, fields: tuple[str, ...], prefix: str = "") -> None:
        buffer = io.StringIO()
        csv.writer(buffer, lineterminator="\n").writerow(fields)
        self._file.write(prefix + buffer.getvalue())
        self._file.flush()

    def emit(self, record: BehaviorEventRecord, reason: str = "") -> None:
        """Remember a START; write the row at END, a comment at ABORT."""
        if record.phase is EventPhase.START:
            self._start = record
            return
        start, self._start = self._start, None
        assert start is not None, "END or ABORT without START"
        row = (seconds_text(start.t_ns), seconds_text(record.t_ns), record.behavior,
               record.object_label, str(record.trial), record.object_id)
        if record.phase is EventPhase.END and record.t_ns <= start.t_ns:
            reason = "the clock did not advance during the trial"
            record = BehaviorEventRecord(**{**vars(record), "phase": EventPhase.ABORT})
        if record.phase is EventPhase.ABORT:
            self._write_line(row, prefix=f"# ABORT ({' '.join(reason.split())}): ")
        else:
            self._write_line(row)
            self.rows += 1

    def close(self) -> None:
        """Close the file (rows are already on disk)."""
        self._file.close()

    def __enter__(self) -> TrialTableWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
