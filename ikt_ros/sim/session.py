"""A simulated exploration session: objects x trials x behaviors, as continuous sensor streams.

The robot explores each object in turn; for every trial index it performs the chosen behaviors in
the paper's order (grasp, pick, hold, shake, lower, drop, push). Each trial is followed by a gap
(:data:`~ikt_ros.sim.behaviors.DEFAULT_GAP_S`) in which the arm moves to the next start pose, so
the streams are continuous. Every event carries the object's instance key ``obj-<n>`` (its
place in the session, :func:`object_key`; never the label). :func:`simulate` yields one
:class:`SimSegment` (the trial and the gap after it) at a time, with integer-nanosecond stamps on
the sensor clock; nothing here knows about bags (see :mod:`ikt_ros.sim.bag`).

Public API::

    simulate(robot, objects, behaviors=BEHAVIORS, trials=5, seed=0, ...) -> Iterator[SimSegment]
    simulate_trials(robot, objects, ...) -> list[Trial]      # cut trials, in memory
    select_objects(n, seed=0) -> tuple[str, ...]              # class-balanced subset
    read_object_list(path) -> tuple[str, ...]
"""

from __future__ import annotations

import dataclasses
from collections import Counter
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from ikt_ros.catalogue import (
    COLORS,
    CONTENTS,
    EMPTY_CONTENT,
    EMPTY_WEIGHT,
    WEIGHTS,
    catalogue,
    parse_object,
)
from ikt_ros.config import RobotProfile
from ikt_ros.errors import ConfigError
from ikt_ros.files import read_bounded
from ikt_ros.limits import MAX_TABLE_BYTES
from ikt_ros.records import BEHAVIORS, BehaviorEventRecord, EventPhase, F64Array, Trial
from ikt_ros.sim.audio import AudioEvents, synthesise
from ikt_ros.sim.behaviors import (
    DEFAULT_GAP_S,
    TIME_QUANTUM_S,
    TrialPlan,
    check_behaviors,
    concat_motion,
    gap_motion,
    plan_trial,
    trial_motion,
)
from ikt_ros.sim.objects import ObjectPhysics, object_physics
from ikt_ros.sim.physics import haptics
from ikt_ros.sim.robots import SimRobot, sim_robot

DEFAULT_START_NS = 1_700_000_000 * 10**9
"""Sensor clock at the start of a simulated session (2023-11-14T22:13:20Z)."""

I64Array = npt.NDArray[np.int64]


@dataclass(frozen=True)
class SimSegment:
    """One trial and the gap after it, as raw sensor streams (SI units; UR5 effort in A).

    ``joint_t_ns`` ``(T,)`` with ``position``, ``velocity``, ``effort`` ``(T, J)`` in the order of
    ``joint_names``; ``wrench_t_ns`` ``(W,)`` with ``force`` (N) and ``torque`` (N m) ``(W, 3)`` in
    frame ``wrench_frame``; ``audio`` ``(S,)`` int16 mono at ``audio_rate_hz``, first sample at
    ``audio_t_ns``. The behavior runs from ``start_ns`` to ``end_ns``; the gap until ``stop_ns``.
    ``object_id``: the object-instance key the robot's own code gives the object in front of it
    (:func:`object_key`: a per-session counter, never the label).
    """

    robot: str
    behavior: str
    object_label: str
    trial: int
    start_ns: int
    end_ns: int
    stop_ns: int
    joint_names: tuple[str, ...]
    joint_t_ns: I64Array
    position: F64Array
    velocity: F64Array
    effort: F64Array
    wrench_frame: str
    wrench_t_ns: I64Array
    force: F64Array
    torque: F64Array
    audio: npt.NDArray[np.int16]
    audio_rate_hz: int
    audio_t_ns: int
    object_id: str = ""

    def events(self) -> tuple[BehaviorEventRecord, BehaviorEventRecord]:
        """The START and END events of the trial."""
        common = (self.robot, self.behavior, self.object_label, self.trial)
        return (
            BehaviorEventRecord(self.start_ns, *common, EventPhase.START, self.object_id),
            BehaviorEventRecord(self.end_ns, *common, EventPhase.END, self.object_id),
        )

    def to_trial(self) -> Trial:
        """The trial cut between its START (inclusive) and END (exclusive) stamps."""
        j = (self.joint_t_ns >= self.start_ns) & (self.joint_t_ns < self.end_ns)
        w = (self.wrench_t_ns >= self.start_ns) & (self.wrench_t_ns < self.end_ns)
        n_audio = round((self.end_ns - self.start_ns) * self.audio_rate_hz / 1e9)
        offset = round((self.start_ns - self.audio_t_ns) * self.audio_rate_hz / 1e9)
        audio = self.audio[offset : offset + n_audio].astype(np.float32) / np.float32(32768.0)
        return Trial(
            robot=self.robot,
            behavior=self.behavior,
            object_label=self.object_label,
            trial=self.trial,
            start_ns=self.start_ns,
            end_ns=self.end_ns,
            effort_t_ns=self.joint_t_ns[j],
            effort=self.effort[j],
            force_t_ns=self.wrench_t_ns[w],
            force=self.force[w],
            audio=audio,
            audio_rate_hz=self.audio_rate_hz,
            audio_t_ns=self.start_ns,
            object_id=self.object_id,
        )


def _stamps(start_ns: int, n: int, rate_hz: float) -> I64Array:
    """``n`` stamps from ``start_ns`` at ``rate_hz`` (rounded to whole nanoseconds)."""
    return start_ns + np.round(np.arange(n) * (1e9 / rate_hz)).astype(np.int64)


def _as_robot(robot: str | RobotProfile | SimRobot) -> SimRobot:
    return robot if isinstance(robot, SimRobot) else sim_robot(robot)


def check_objects(objects: Sequence[str]) -> tuple[str, ...]:
    """Validate object names (``color-content-weight``); ConfigError if empty or malformed."""
    if not objects:
        raise ConfigError("no objects to simulate")
    for name in objects:
        parse_object(name)
    dupes = sorted(name for name, count in Counter(objects).items() if count > 1)
    if dupes:
        raise ConfigError(f"object(s) listed twice: {', '.join(dupes)}")
    return tuple(objects)


def count_trials(objects: Sequence[str], behaviors: Sequence[str], trials: int) -> int:
    """Number of trials a session yields."""
    return len(objects) * len(behaviors) * trials


def object_key(index: int) -> str:
    """The object-instance key of the ``index``-th (0-based) object of a session: ``obj-1``, ...

    What a robot's own code would call the object in front of it: it says which trials belong
    to one object, not what the object is.
    """
    return f"obj-{index + 1}"


def simulate_segment(
    robot: SimRobot,
    obj: ObjectPhysics,
    plan: TrialPlan,
    following: TrialPlan | None,
    start_ns: int,
    gap_s: float,
    object_id: str = "",
) -> SimSegment:
    """Simulate one trial (and the gap after it) starting at ``start_ns`` on the sensor clock."""
    joint_hz = robot.rate_hz("joint_states")
    wrench_hz = robot.rate_hz("wrench")
    audio_hz = robot.rate_hz("audio")
    motion = trial_motion(robot, obj, plan, joint_hz)
    if gap_s > 0:
        motion = concat_motion(motion, gap_motion(plan, following, gap_s, joint_hz))
    rng = np.random.default_rng(list(plan.noise_key))
    streams, drivers = haptics(robot, obj, plan, motion, joint_hz, rng)
    total_s = plan.duration_s + gap_s
    joint_t = _stamps(start_ns, motion.q.shape[0], joint_hz)
    n_wrench = round(total_s * wrench_hz)
    if n_wrench == motion.q.shape[0]:
        wrench_t, force, torque = joint_t, streams.force, streams.torque
    else:
        wrench_t = _stamps(start_ns, n_wrench, wrench_hz)
        tw = (wrench_t - start_ns) / 1e9
        force = np.column_stack([np.interp(tw, motion.t_s, c) for c in streams.force.T])
        torque = np.column_stack([np.interp(tw, motion.t_s, c) for c in streams.torque.T])
    closure = 0.75 * plan.duration_s if plan.behavior == "grasp" else None
    events = AudioEvents(motion.release_s, motion.touchdown_s, closure)
    n_audio = round(total_s * audio_hz)
    audio = synthesise(robot, obj, plan, drivers, motion.t_s, events, n_audio, audio_hz, rng)
    end_ns = start_ns + round(plan.duration_s * 1e9)
    return SimSegment(
        robot=robot.name,
        behavior=plan.behavior,
        object_label=obj.name,
        trial=plan.trial,
        start_ns=start_ns,
        end_ns=end_ns,
        stop_ns=start_ns + round(total_s * 1e9),
        joint_names=robot.profile.joints,
        joint_t_ns=joint_t,
        position=streams.position,
        velocity=streams.velocity,
        effort=streams.effort,
        wrench_frame=robot.wrench_frame,
        wrench_t_ns=wrench_t,
        force=force,
        torque=torque,
        audio=audio,
        audio_rate_hz=round(audio_hz),
        audio_t_ns=start_ns,
        object_id=object_id,
    )


def simulate(
    robot: str | RobotProfile | SimRobot,
    objects: Sequence[str],
    behaviors: Sequence[str] = BEHAVIORS,
    trials: int = 5,
    seed: int = 0,
    *,
    start_ns: int = DEFAULT_START_NS,
    gap_s: float = DEFAULT_GAP_S,
    world_seed: int = 0,
    labeled: bool = True,
    first_object: int = 0,
) -> Iterator[SimSegment]:
    """Simulate a session; yields segments in time order (object, trial, behavior).

    ``seed`` draws the trials (pose, speed, noise, ...); ``world_seed`` the objects themselves
    (:func:`~ikt_ros.sim.objects.object_physics`), so sessions with different seeds, on either
    robot, explore the same physical objects. Deterministic in its arguments; a given (robot,
    object, behavior, trial, seed) trial does not depend on which other objects or behaviors are
    simulated (only its gap's target pose does). ``labeled=False``: the events carry no object
    label (an unlabeled run; the instance key ``obj-<n>`` is still there). ``first_object``: the
    place of ``objects[0]`` in a longer session recorded in parts (its instance keys then go on
    from ``obj-<first_object + 1>``; the trials are the same as in one part). Raises ConfigError
    on bad arguments before simulating anything.
    """
    model = _as_robot(robot)
    names = check_objects(objects)
    chosen = check_behaviors(list(behaviors))
    if trials < 1:
        raise ConfigError(f"trials must be >= 1, got {trials}")
    if first_object < 0:
        raise ConfigError(f"first_object must be >= 0, got {first_object}")
    quanta = gap_s / TIME_QUANTUM_S
    if gap_s < 0 or abs(quanta - round(quanta)) > 1e-9:
        raise ConfigError(f"gap_s must be a non-negative multiple of {TIME_QUANTUM_S} s")
    for stream in ("joint_states", "wrench", "audio"):
        model.rate_hz(stream)

    def plans() -> Iterator[tuple[ObjectPhysics, TrialPlan, str]]:
        for index, name in enumerate(names):
            obj = object_physics(name, world_seed)
            for trial in range(trials):
                for behavior in chosen:
                    yield (obj, plan_trial(model, obj, behavior, trial, seed),
                           object_key(first_object + index))

    queue = plans()
    current = next(queue, None)
    t_ns = start_ns
    while current is not None:
        following = next(queue, None)
        obj, plan, key = current
        segment = simulate_segment(
            model, obj, plan, None if following is None else following[1], t_ns, gap_s, key
        )
        yield segment if labeled else dataclasses.replace(segment, object_label="")
        t_ns = segment.stop_ns
        current = following


def simulate_trials(
    robot: str | RobotProfile | SimRobot,
    objects: Sequence[str],
    behaviors: Sequence[str] = BEHAVIORS,
    trials: int = 5,
    seed: int = 0,
    *,
    world_seed: int = 0,
) -> list[Trial]:
    """Simulate a session in memory and cut it into :class:`~ikt_ros.records.Trial` records."""
    segments = simulate(robot, objects, behaviors, trials, seed, world_seed=world_seed)
    return [s.to_trial() for s in segments]


def _balanced_order(seed: int) -> list[str]:
    """All 95 objects in an order whose every prefix is as class-balanced as possible.

    Rounds of 19 (one object per content-weight pair, colors drawn without replacement); inside a
    round ``empty`` comes first, then three passes over the six contents, each content taking a
    different weight per pass (a Latin square), so the first 7 objects cover all 7 contents and
    all 4 weights.
    """
    rng = np.random.default_rng([seed, 19])
    colors = {pair: list(rng.permutation(COLORS)) for pair in range(19)}
    order: list[str] = []
    for rnd in range(len(COLORS)):
        contents = [str(c) for c in rng.permutation(CONTENTS)]
        shift = int(rng.integers(0, 3))
        pairs = [(EMPTY_CONTENT, EMPTY_WEIGHT, 0)]
        for k in range(len(WEIGHTS)):
            for i, content in enumerate(contents):
                w = (i + k + shift) % len(WEIGHTS)
                pairs.append((content, WEIGHTS[w], 1 + CONTENTS.index(content) * 3 + w))
        for content, weight, pair in pairs:
            order.append(f"{colors[pair][rnd]}-{content}-{weight}")
    return order


def select_objects(n: int | str, seed: int = 0) -> tuple[str, ...]:
    """A seeded, class-balanced subset of ``n`` catalogue objects (sorted), or ``'all'``.

    Every weight class is present from ``n >= 4`` and every content class from ``n >= 7``.
    """
    names = catalogue()
    if isinstance(n, str):
        if n.strip().lower() == "all":
            return names
        try:
            n = int(n)
        except ValueError as err:
            raise ConfigError(f"--objects {n!r}: expected a number or 'all'") from err
    if not 1 <= n <= len(names):
        raise ConfigError(f"--objects {n}: expected 1..{len(names)} or 'all'")
    return tuple(sorted(_balanced_order(seed)[:n]))


def read_object_list(path: str | Path) -> tuple[str, ...]:
    """Object names from a text file, one per line (blank lines and ``#`` comments skipped)."""
    path = Path(path)
    raw = read_bounded(path, MAX_TABLE_BYTES, error=ConfigError, what="object list")
    try:
        lines = raw.decode("utf-8").splitlines()
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: object list is not UTF-8 text ({err})") from err
    names: list[str] = []
    for number, line in enumerate(lines, 1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        try:
            parse_object(text)
        except ConfigError as err:
            raise ConfigError(f"{path}:{number}: {err}") from err
        names.append(text)
    if not names:
        raise ConfigError(f"{path}: no object names in the list")
    return check_objects(names)
