"""The trial bookkeeping behind :mod:`ikt_ros.rig.behavior_events` (ROS and table sinks alike).

A :class:`TrialRunner` turns ``with runner.trial("shake", object_id=..., label=...):`` into a
START event when the block is entered and an END event when it ends normally, or an ABORT event
when it raises (the exception goes on) or when :meth:`TrialHandle.abort` was called. Subclasses
say what an event becomes (:meth:`TrialRunner.emit`): a published ``BehaviorEvent`` or a row of
a trial table; and where the time comes from (:meth:`TrialRunner.now_ns`).

Trial indices: when ``trial`` is not given, the index is the number of trials of that behavior
completed so far on that label (on every unlabeled object together when ``label`` is empty), so
``(behavior, label, trial)`` is unique as the feature store and the trial table require, and a
trial retried after an ABORT gets the index the aborted one had.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

from ikt_ros.errors import ConfigError
from ikt_ros.records import BEHAVIORS, BehaviorEventRecord, EventPhase

__all__ = ["TrialHandle", "TrialRunner"]


@dataclass
class TrialHandle:
    """The trial a ``with`` block runs: its START event; call :meth:`abort` to end it ABORTed."""

    start: BehaviorEventRecord
    aborted: str | None = None
    end: BehaviorEventRecord | None = None

    @property
    def trial(self) -> int:
        """The trial index."""
        return self.start.trial

    def abort(self, reason: str = "aborted by the behavior script") -> None:
        """End this trial with ABORT instead of END when the block exits."""
        self.aborted = reason


class TrialRunner:
    """Trial bookkeeping for one robot (see the module docstring); subclass :meth:`emit`."""

    def __init__(self, robot: str, *, behaviors: Sequence[str] = BEHAVIORS) -> None:
        self.robot = robot
        self.behaviors = tuple(behaviors)
        self.completed: Counter[tuple[str, str]] = Counter()
        """Trials ended with END, per (behavior, label)."""
        self.aborted = 0
        self._open: TrialHandle | None = None

    def now_ns(self) -> int:
        """The clock events are stamped with (int ns)."""
        raise NotImplementedError

    def emit(self, record: BehaviorEventRecord, reason: str = "") -> None:
        """Deliver one event; ``reason`` says why an ABORT happened."""
        raise NotImplementedError

    def _record(self, behavior: str, label: str, object_id: str, trial: int,
                phase: EventPhase) -> BehaviorEventRecord:
        return BehaviorEventRecord(t_ns=self.now_ns(), robot=self.robot, behavior=behavior,
                                   object_label=label, trial=trial, phase=phase,
                                   object_id=object_id)

    @contextmanager
    def trial(self, behavior: str, *, object_id: str = "", label: str = "",
              trial: int | None = None) -> Iterator[TrialHandle]:
        """START on entry; END on a normal exit; ABORT on an exception (re-raised) or abort().

        :param behavior: one of ``behaviors`` (the paper's seven by default).
        :param object_id: the object-instance key of this exploration session (your code's).
        :param label: the ground-truth object name (``color-content-weight``), "" if unknown.
        :param trial: the trial index; default: see the module docstring.
        :raises ConfigError: an unknown behavior, a negative index, or a trial still open.
        """
        behavior = behavior.strip()
        if behavior not in self.behaviors:
            raise ConfigError(f"behavior {behavior!r}: expected one of "
                              f"{', '.join(self.behaviors)}")
        if self._open is not None:
            raise ConfigError(f"trial {self._open.start.behavior!r} on "
                              f"{self._open.start.object_label or self._open.start.object_id!r} "
                              "is still open: trials cannot nest")
        key = (behavior, label)
        index = self.completed[key] if trial is None else int(trial)
        if index < 0:
            raise ConfigError(f"trial index {index}: expected >= 0")
        handle = TrialHandle(self._record(behavior, label, object_id, index, EventPhase.START))
        self.emit(handle.start)
        self._open = handle
        try:
            yield handle
        except BaseException as err:
            self._finish(handle, EventPhase.ABORT, f"{type(err).__name__}: {err}")
            raise
        finally:
            self._open = None
        if handle.aborted is not None:
            self._finish(handle, EventPhase.ABORT, handle.aborted)
        else:
            self._finish(handle, EventPhase.END, "")
            self.completed[key] += 1

    def _finish(self, handle: TrialHandle, phase: EventPhase, reason: str) -> None:
        s = handle.start
        handle.end = self._record(s.behavior, s.object_label, s.object_id, s.trial, phase)
        if phase is EventPhase.ABORT:
            self.aborted += 1
        self.emit(handle.end, reason)
