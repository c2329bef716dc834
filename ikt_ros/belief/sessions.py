"""Object sessions: which trials belong to one object, and how many objects are kept.

One :class:`ObjectSession` per object under exploration, each holding an
:class:`~ikt_ros.belief.ObjectBelief`. ``transfer_node`` and ``ikt replay --beliefs`` share this
table, so live and offline sessions follow one rule::

    table = SessionTable(FusionModel.from_bundle(b), ExplorationPlan.from_bundle(b),
                         max_sessions=64, idle_timeout_s=300.0)
    session = table.add(evidence, object_id="obj-3", object_label="", robot="ur5")
    session.report()            # BeliefReport: behaviors, posteriors, next behavior, done
    table.find("obj-3")         # or table.find() for the latest; ModelError when unknown

Keying (:func:`session_key`), in order:

1. ``object_id`` of the behavior events (the object-instance key the robot's code sets) when
   it is not empty: the key is that id;
2. else the ``object_label`` when not empty (a labeled run recorded before ``object_id``
   existed): the key is the label;
3. else one *rolling* session per robot, ``<robot>#<n>``: every unkeyed trial of that robot
   joins its current rolling session; a new one (``n + 1``) starts when that session has
   been closed (idle timeout or cap). Unkeyed trials cannot be told apart otherwise: a robot
   that explores several objects should set ``object_id``.

Bounds. Time is sensor time: the END stamps of the trials. When a trial arrives, every session
whose last trial is more than ``idle_timeout_s`` away from it (either way: a clock that jumped
back also ends a session) is closed (*idled out*). A new session beyond ``max_sessions``
closes the least recently updated one (*evicted*). A closed session's key may come back: it
then starts a new, empty session. :attr:`SessionTable.counts` counts ``opened``, ``idled
out``, ``evicted`` and ``trials``; the node reports them on ``/diagnostics``.
"""

from __future__ import annotations

import math
from collections import Counter, OrderedDict, deque
from dataclasses import dataclass, replace

from ikt_ros.belief.evidence import TrialEvidence
from ikt_ros.belief.fusion import FusionModel
from ikt_ros.belief.object_belief import ObjectBelief
from ikt_ros.belief.plan import ExplorationPlan, PlanStep
from ikt_ros.belief.report import BeliefReport
from ikt_ros.errors import ConfigError, ModelError
from ikt_ros.records import PropertyEstimate

__all__ = ["ObjectSession", "SessionTable", "session_key"]

ROLLING = "#"
"""Separator of a rolling session's key: ``<robot>#<n>``."""


def session_key(object_id: str, object_label: str) -> str | None:
    """The session key of a trial by rules 1-2 of the module docstring; ``None``: rolling."""
    if object_id:
        return object_id
    if object_label:
        return object_label
    return None


@dataclass
class ObjectSession:
    """One object under exploration: its belief, the plan's last step and its time span (ns)."""

    key: str
    robot: str
    belief: ObjectBelief
    step: PlanStep
    opened_ns: int
    updated_ns: int
    threshold: float = 0.0

    def report(self) -> BeliefReport:
        """The belief as published after the latest trial (stamp: that trial's END)."""
        estimates = self.belief.estimates()
        return BeliefReport(
            stamp_ns=self.updated_ns, robot=self.robot, object_key=self.key,
            object_label=self.belief.label, behaviors=tuple(self.belief.behaviors),
            properties={t: _flagged(e, self.threshold) for t, e in estimates.items()},
            next_behavior=self.step.behavior, expected_gain=float(self.step.expected_gain),
            done=bool(self.step.done),
        )


def _flagged(estimate: PropertyEstimate, threshold: float) -> PropertyEstimate:
    return replace(estimate, low_confidence=bool(estimate.probability < threshold))


class SessionTable:
    """The open object sessions, bounded by ``max_sessions`` and ``idle_timeout_s``.

    :param fusion: how a session fuses its trials (the bundle's).
    :param plan: which behavior to suggest next and when to stop (the bundle's).
    :param max_sessions: most sessions open at once (>= 1).
    :param idle_timeout_s: sensor seconds without a trial after which a session closes (> 0).
    :param threshold: a fused property below this probability is flagged ``low_confidence``.
    :param history: how many closed keys are remembered to explain a lookup that fails.
    """

    def __init__(self, fusion: FusionModel, plan: ExplorationPlan, *, max_sessions: int = 64,
                 idle_timeout_s: float = 300.0, threshold: float = 0.0,
                 history: int = 64) -> None:
        if max_sessions < 1:
            raise ConfigError(f"max_sessions {max_sessions}: expected >= 1")
        if not idle_timeout_s > 0 or not math.isfinite(idle_timeout_s):
            raise ConfigError(f"session idle timeout {idle_timeout_s} s: expected > 0")
        self.fusion = fusion
        self.plan = plan
        self.max_sessions = int(max_sessions)
        self.idle_timeout_ns = round(idle_timeout_s * 1e9)
        self.threshold = float(threshold)
        self.sessions: OrderedDict[str, ObjectSession] = OrderedDict()
        """Open sessions, least recently updated first."""
        self.counts: Counter[str] = Counter()
        self._rolling: dict[str, int] = {}
        self._closed: deque[tuple[str, str]] = deque(maxlen=history)

    def __len__(self) -> int:
        return len(self.sessions)

    @property
    def latest(self) -> ObjectSession | None:
        """The session updated last (``None`` before any trial)."""
        return next(reversed(self.sessions.values()), None)

    def reset(self, fusion: FusionModel, plan: ExplorationPlan, reason: str) -> int:
        """Close every session (e.g. a new bundle: old beliefs do not fit it); how many."""
        closed = len(self.sessions)
        for key in list(self.sessions):
            self._close(key, reason)
        self.fusion, self.plan = fusion, plan
        return closed

    def add(self, evidence: TrialEvidence, *, object_id: str = "", object_label: str = "",
            robot: str = "") -> ObjectSession:
        """Fuse one trial into its object's session (opened if needed); the session."""
        now = int(evidence.t_ns)
        self.expire(now)
        key = session_key(object_id, object_label)
        if key is None:
            name = robot or "robot"
            n = self._rolling.get(name, 1)
            key = f"{name}{ROLLING}{n}"
            self._rolling[name] = n
        session = self.sessions.get(key)
        if session is None:
            while len(self.sessions) >= self.max_sessions:
                oldest = next(iter(self.sessions))
                self._close(oldest, f"evicted: more than {self.max_sessions} sessions open")
                self.counts["evicted"] += 1
            belief = ObjectBelief(key, self.fusion, label=object_label)
            session = ObjectSession(key=key, robot=robot, belief=belief,
                                    step=self.plan.next_step(belief), opened_ns=now,
                                    updated_ns=now, threshold=self.threshold)
            self.sessions[key] = session
            self.counts["opened"] += 1
        if object_label and not session.belief.label:
            session.belief.label = object_label
        session.belief.update(evidence)
        session.updated_ns = max(session.updated_ns, now)
        session.step = self.plan.next_step(session.belief)
        self.sessions.move_to_end(key)
        self.counts["trials"] += 1
        return session

    def expire(self, now_ns: int) -> list[str]:
        """Close the sessions idle for more than the timeout at sensor time ``now_ns``."""
        idle = [k for k, s in self.sessions.items()
                if abs(now_ns - s.updated_ns) > self.idle_timeout_ns]
        for key in idle:
            self._close(key, f"idled out: no trial for more than "
                             f"{self.idle_timeout_ns / 1e9:g} s")
            self.counts["idled out"] += 1
        return idle

    def _close(self, key: str, reason: str) -> None:
        session = self.sessions.pop(key)
        head, sep, n = key.rpartition(ROLLING)
        if sep and self._rolling.get(head) == _int(n):
            self._rolling[head] = _int(n) + 1  # the robot's next unkeyed trial starts anew
        self._closed.append((key, reason))
        session.belief.evidence.clear()

    def find(self, key: str = "", label: str = "") -> ObjectSession:
        """The session named ``key`` (else the latest with ``label``; both empty: the latest).

        Raises :class:`ModelError` naming the open sessions (and why ``key`` closed, if it did).
        """
        if key:
            session = self.sessions.get(key)
        elif label:
            session = next((s for s in reversed(self.sessions.values())
                            if s.belief.label == label), None)
        else:
            session = self.latest
        if session is not None:
            return session
        if not key and not label:
            raise ModelError("no object session yet (no trial fused)")
        wanted = f"object {key!r}" if key else f"object label {label!r}"
        closed = [reason for k, reason in reversed(self._closed) if k == key] if key else []
        why = f" (its session closed: {closed[0]})" if closed else ""
        open_keys = list(self.sessions)
        listed = ", ".join(open_keys[-10:]) + (" ..." if len(open_keys) > 10 else "")
        raise ModelError(f"no session of {wanted}{why}; open: {listed or 'none'}")


def _int(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        return -1
