"""Behavior plans: per-trial random variation and the joint trajectory of each behavior.

A trial of behavior ``b`` on an object lasts ``D`` seconds (:data:`NOMINAL_DURATION_S` scaled by
a per-trial speed factor and rounded to :data:`TIME_QUANTUM_S`, so every stream has a whole number
of samples). Motions between workspace poses follow the minimum-jerk profile
``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5``:

- grasp: approach from ``pre`` to ``grasp``, close the gripper; the object stays on the table
  (load fraction 0, a slight squeeze-lift of 4 % at the end);
- pick: ``grasp`` -> ``up``, the load is taken over during the first 7 % of the trial;
- hold: static at ``up`` with the full load;
- shake: ``up`` plus ``A(t) sin(2 pi f t)`` along the robot's shake direction; the shake is a
  scripted motion, so ``f`` is the robot's (Baxter 2.7 Hz, UR5 3.1 Hz) scaled with the trial's
  speed factor (the same number of cycles in every trial) and jittered by 0.5 %;
- lower: ``up`` -> ``grasp``, the table takes the load at touchdown;
- drop: static at ``up``; the gripper opens near mid-trial and the load vanishes within 30 ms;
  the object lands ``sqrt(2 h / g)`` later;
- push: ``push0`` -> ``push1`` along the table with the closed gripper; the object slides
  (friction, see :mod:`ikt_ros.sim.physics`).

A :class:`TrialPlan` holds everything random about one trial; it is drawn from a generator keyed
by ``(seed, robot, object, behavior, trial)``, so a trial is the same whatever else is simulated.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np

from ikt_ros.errors import ConfigError
from ikt_ros.records import BEHAVIORS, F64Array
from ikt_ros.sim.objects import ObjectPhysics, object_key
from ikt_ros.sim.robots import SimRobot

NOMINAL_DURATION_S: dict[str, float] = {
    "grasp": 1.6,
    "pick": 2.0,
    "hold": 1.6,
    "shake": 2.4,
    "lower": 2.0,
    "drop": 1.6,
    "push": 2.4,
}
"""Nominal trial length per behavior (s), before the per-trial speed factor."""

TIME_QUANTUM_S = 0.04
"""Trial and gap lengths are multiples of 40 ms: whole samples at 100, 125 Hz and 16 kHz."""

DEFAULT_GAP_S = 0.52
"""Pause between two trials (s), during which the arm moves to the next start pose."""

GRAVITY_MS2 = 9.81


@dataclass(frozen=True)
class TrialPlan:
    """Everything random about one trial (SI units; ``(J,)`` arrays per joint).

    ``q_start``/``q_end`` include the trial's pose jitter; ``load_start``/``load_end`` are the load
    fractions (1 = object carried by the gripper), ``grip_start``/``grip_end`` the gripper closure
    (0 open, 1 closed) at the trial's ends; ``rattle_gain`` scales how loudly the contents happen
    to hit the walls this time; ``noise_key`` seeds the sensor noise.
    """

    robot: str
    object_label: str
    behavior: str
    trial: int
    duration_s: float
    dq: F64Array
    q_start: F64Array
    q_end: F64Array
    load_start: float
    load_end: float
    grip_start: float
    grip_end: float
    grip_offset_m: float
    shake_hz: float
    shake_scale: float
    release_frac: float
    friction_scale: float
    roughness: float
    effort_drift: F64Array
    force_drift: F64Array
    audio_gain: float
    rattle_gain: float
    noise_key: tuple[int, ...]


@dataclass(frozen=True)
class Motion:
    """Commanded motion over ``T`` samples at times ``t_s`` ``(T,)`` s from the trial start.

    ``q``: ``(T, J)`` rad; ``load``: ``(T,)`` fraction of the object's weight on the gripper;
    ``grip``: ``(T,)`` gripper closure; ``push``: ``(T,)`` 1 while the gripper pushes the object;
    ``release_s``/``touchdown_s``: times (s) of a release (drop) or a set-down (lower), or None.
    """

    t_s: F64Array
    q: F64Array
    load: F64Array
    grip: F64Array
    push: F64Array
    release_s: float | None
    touchdown_s: float | None


def min_jerk(t: F64Array, t0: float, t1: float) -> F64Array:
    """Minimum-jerk ramp from 0 (``t <= t0``) to 1 (``t >= t1``); ``t`` in s."""
    tau = np.clip((t - t0) / max(t1 - t0, 1e-9), 0.0, 1.0)
    return np.asarray(tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2), dtype=float)


def check_behaviors(behaviors: tuple[str, ...] | list[str]) -> tuple[str, ...]:
    """Validate behavior names; returns them in the paper's order. ConfigError otherwise."""
    unknown = [b for b in behaviors if b not in BEHAVIORS]
    if unknown:
        raise ConfigError(
            f"behavior(s) {', '.join(map(repr, unknown))}: expected some of {', '.join(BEHAVIORS)}"
        )
    if not behaviors:
        raise ConfigError("no behaviors given: expected some of " + ", ".join(BEHAVIORS))
    return tuple(b for b in BEHAVIORS if b in behaviors)


_ENDPOINTS: dict[str, tuple[str, str, float, float, float, float]] = {
    # behavior: start pose, end pose, load at start/end, grip at start/end
    "grasp": ("pre", "grasp", 0.0, 0.04, 0.0, 1.0),
    "pick": ("grasp", "up", 0.0, 1.0, 1.0, 1.0),
    "hold": ("up", "up", 1.0, 1.0, 1.0, 1.0),
    "shake": ("up", "up", 1.0, 1.0, 1.0, 1.0),
    "lower": ("up", "grasp", 1.0, 0.0, 1.0, 1.0),
    "drop": ("up", "up", 1.0, 0.0, 1.0, 0.0),
    "push": ("push0", "push1", 0.0, 0.0, 1.0, 1.0),
}


def plan_trial(
    robot: SimRobot, obj: ObjectPhysics, behavior: str, trial: int, seed: int
) -> TrialPlan:
    """Draw the random variation of one trial (deterministic in all arguments)."""
    b_index = BEHAVIORS.index(behavior)
    key = (seed, zlib.crc32(robot.name.encode()), object_key(obj.name), b_index, trial)
    rng = np.random.default_rng([*key, 11])
    n_j = robot.n_joints
    speed = rng.uniform(0.94, 1.06)
    quanta = max(1, round(NOMINAL_DURATION_S[behavior] * speed / TIME_QUANTUM_S))
    dq = rng.normal(0.0, robot.pose_jitter, n_j)
    start, end, l0, l1, g0, g1 = _ENDPOINTS[behavior]
    sensors = robot.sensors
    return TrialPlan(
        robot=robot.name,
        object_label=obj.name,
        behavior=behavior,
        trial=trial,
        duration_s=quanta * TIME_QUANTUM_S,
        dq=dq,
        q_start=robot.poses[start] + dq,
        q_end=robot.poses[end] + dq,
        load_start=l0,
        load_end=l1,
        grip_start=g0,
        grip_end=g1,
        grip_offset_m=float(rng.normal(0.0, 0.004)),
        shake_hz=float(
            robot.shake_hz * NOMINAL_DURATION_S["shake"] / (quanta * TIME_QUANTUM_S)
            * rng.normal(1.0, 0.005)
        ),
        shake_scale=float(rng.uniform(0.88, 1.12)),
        release_frac=float(rng.uniform(0.42, 0.52)),
        friction_scale=float(rng.uniform(0.85, 1.15)),
        roughness=float(rng.uniform(0.6, 1.4)),
        effort_drift=rng.normal(0.0, 1.0, n_j) * sensors.effort_drift,
        force_drift=rng.normal(0.0, sensors.force_drift, 3),
        audio_gain=float(10.0 ** (rng.normal(0.0, 1.0) / 20.0)),
        rattle_gain=float(rng.lognormal(0.0, 0.7)),
        noise_key=(*key, 13),
    )


def trial_motion(robot: SimRobot, obj: ObjectPhysics, plan: TrialPlan, rate_hz: float) -> Motion:
    """The commanded motion of ``plan`` sampled at ``rate_hz`` over the trial (no gap)."""
    n = round(plan.duration_s * rate_hz)
    t = np.arange(n) / rate_hz
    d = plan.duration_s
    poses = {k: v + plan.dq for k, v in robot.poses.items()}
    ones = np.ones(n)
    release: float | None = None
    touchdown: float | None = None
    push = np.zeros(n)
    grip = ones.copy()
    load = ones.copy()
    b = plan.behavior
    if b == "grasp":
        s = min_jerk(t, 0.05 * d, 0.40 * d)
        q = poses["pre"] + s[:, None] * (poses["grasp"] - poses["pre"])
        grip = min_jerk(t, 0.40 * d, 0.75 * d)
        load = 0.04 * min_jerk(t, 0.75 * d, 0.85 * d)
    elif b == "pick":
        s = min_jerk(t, 0.15 * d, 0.85 * d)
        q = poses["grasp"] + s[:, None] * (poses["up"] - poses["grasp"])
        load = min_jerk(t, 0.15 * d, 0.22 * d)
    elif b == "hold":
        q = np.broadcast_to(poses["up"], (n, robot.n_joints)).copy()
    elif b == "shake":
        t0, t1 = 0.08 * d, 0.92 * d
        env = min_jerk(t, t0, t0 + 0.2) * (1.0 - min_jerk(t, t1 - 0.2, t1))
        wave = plan.shake_scale * env * np.sin(2.0 * np.pi * plan.shake_hz * (t - t0))
        q = poses["up"] + wave[:, None] * robot.shake_vector[None, :]
    elif b == "lower":
        s = min_jerk(t, 0.15 * d, 0.85 * d)
        q = poses["up"] + s[:, None] * (poses["grasp"] - poses["up"])
        load = 1.0 - min_jerk(t, 0.85 * d, 0.92 * d)
        touchdown = 0.85 * d
    elif b == "drop":
        q = np.broadcast_to(poses["up"], (n, robot.n_joints)).copy()
        release = plan.release_frac * d
        load = 1.0 - min_jerk(t, release, release + 0.03)
        grip = 1.0 - min_jerk(t, release - 0.05, release + 0.2)
    elif b == "push":
        s = min_jerk(t, 0.15 * d, 0.85 * d)
        q = poses["push0"] + s[:, None] * (poses["push1"] - poses["push0"])
        load = np.zeros(n)
        push = ((t >= 0.12 * d) & (t <= 0.88 * d)).astype(float)
    else:  # pragma: no cover - check_behaviors rejects anything else
        raise ConfigError(f"behavior {b!r}: not simulated")
    return Motion(t, q, load, grip, push, release, touchdown)


def gap_motion(
    plan: TrialPlan, following: TrialPlan | None, gap_s: float, rate_hz: float
) -> Motion:
    """The pause after ``plan``: the arm moves (minimum jerk) to the next trial's start pose.

    Times ``t_s`` continue from the trial's end. Without a following trial the arm stays.
    """
    n = round(gap_s * rate_hz)
    t = plan.duration_s + np.arange(n) / rate_hz
    if following is None:
        nxt_q, nxt_load, nxt_grip = plan.q_end, plan.load_end, plan.grip_end
    else:
        nxt_q, nxt_load, nxt_grip = following.q_start, following.load_start, following.grip_start
    s = min_jerk(t, plan.duration_s + 0.05, plan.duration_s + max(gap_s - 0.05, 0.06))
    q = plan.q_end + s[:, None] * (nxt_q - plan.q_end)
    load = plan.load_end + s * (nxt_load - plan.load_end)
    grip = plan.grip_end + s * (nxt_grip - plan.grip_end)
    return Motion(t, q, load, grip, np.zeros(n), None, None)


def concat_motion(a: Motion, b: Motion) -> Motion:
    """Trial motion followed by its gap (events keep the trial's times)."""
    return Motion(
        np.concatenate([a.t_s, b.t_s]),
        np.vstack([a.q, b.q]),
        np.concatenate([a.load, b.load]),
        np.concatenate([a.grip, b.grip]),
        np.concatenate([a.push, b.push]),
        a.release_s,
        a.touchdown_s,
    )


def fall_height_m(robot: SimRobot, obj: ObjectPhysics) -> float:
    """How far a dropped object falls (m): from its bottom at the ``up`` pose to the table."""
    ws = robot.workspace
    bottom = ws.grasp_point[2] + ws.lift_m - 0.5 * obj.height_m
    return float(max(bottom - ws.table_z, 0.01))


def fall_time_s(height_m: float) -> float:
    """Free-fall time ``sqrt(2 h / g)`` (s) for ``height_m`` (m)."""
    return float(np.sqrt(2.0 * height_m / GRAVITY_MS2))
