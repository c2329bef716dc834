"""Haptic physics of one trial: joint efforts and the wrist wrench from the commanded motion.

For ``T`` samples of commanded joint angles ``q`` (rad) at rate ``r`` (Hz):

1. Forward kinematics gives link centres of mass ``c_k(t)``, the tool pose ``(x(t), R(t))``;
   accelerations ``a = d^2 x / dt^2`` by central differences.
2. Contents: ``a_c = H(s) a`` per axis (:mod:`ikt_ros.sim.objects`), relative motion
   ``a_rel = a_c - a``.
3. External force of the object on the gripper (base frame, N), with load fraction ``l(t)``::

       F = l (m_container (g - a) + m_c (g - a_c)) - p(t) (mu(v) m g + m a_par) u

   ``p(t)`` is 1 while pushing along ``u``; ``mu(v) = mu_k tanh(v / 5 mm/s) + mu_s e^{-s / 4 mm}``
   (sliding friction plus break-away stiction over the first millimetres ``s`` of travel).
4. Motor torques (N m): ``tau = sum_k tau(m_k (g - a_k) at c_k) + tau(F at x_obj)`` by the
   Jacobian-transpose rule (:func:`ikt_ros.sim.kinematics.joint_torques`), plus joint friction
   ``b qdot + c tanh(qdot / 0.02)`` and cogging ``k sin(300 q + phi)``.
5. Sensors: effort = ``gain * A(s) tau + offset + drift + noise`` with ``A`` the actuator's
   second-order response (held between refreshes for a low-rate estimate);
   position bends by ``compliance * tau``; the wrench sensor (gripper
   frame) reads ``R^T (F + m_gripper (g - a)) + bias + drift + E (q - q_home) + noise`` where
   ``E`` is the pose-dependent estimation error. Every value is quantised to the sensor's LSB.
"""

from __future__ import annotations

import functools
import zlib
from dataclasses import dataclass

import numpy as np
from scipy import signal

from ikt_ros.records import F64Array
from ikt_ros.sim.behaviors import Motion, TrialPlan
from ikt_ros.sim.kinematics import GRAVITY, forward, joint_torques, link_load_torques
from ikt_ros.sim.objects import ObjectPhysics
from ikt_ros.sim.robots import SimRobot


@dataclass(frozen=True)
class HapticStreams:
    """Sensor readings at the joint rate, ``T`` samples (SI units; UR5 effort in A).

    ``position``/``velocity``/``effort``: ``(T, J)``; ``force``/``torque``: ``(T, 3)`` in the
    gripper frame.
    """

    position: F64Array
    velocity: F64Array
    effort: F64Array
    force: F64Array
    torque: F64Array


@dataclass(frozen=True)
class SoundDrivers:
    """What makes sound, at the joint rate (``(T,)`` each).

    ``speed`` summed joint speed (rad/s), ``load`` summed absolute motor torque (N m),
    ``rattle`` relative content acceleration (m/s^2) while the contents are moved, ``shift``
    the container's acceleration (m/s^2) while it is moved (contents settle and creak), ``scrape``
    sliding speed of a pushed object (m/s), ``gripper`` gripper speed (closure per s).
    """

    speed: F64Array
    load: F64Array
    rattle: F64Array
    shift: F64Array
    scrape: F64Array
    gripper: F64Array


@functools.lru_cache(maxsize=256)
def second_order(hz: float, zeta: float, rate_hz: float) -> tuple[F64Array, F64Array]:
    """Discrete (bilinear) coefficients of ``w^2 / (s^2 + 2 zeta w s + w^2)``, ``w = 2 pi hz``."""
    w = 2.0 * np.pi * min(hz, 0.45 * rate_hz)
    b, a = signal.bilinear([w * w], [1.0, 2.0 * zeta * w, w * w], fs=rate_hz)
    return np.asarray(b, dtype=float), np.asarray(a, dtype=float)


def lowpass_from_rest(x: F64Array, hz: float, zeta: float, rate_hz: float) -> F64Array:
    """Filter ``x`` ``(T, C)`` along time, starting in steady state at ``x[0]``."""
    b, a = second_order(hz, zeta, rate_hz)
    zi = signal.lfilter_zi(b, a)[:, None] * x[0][None, :]
    y, _ = signal.lfilter(b, a, x, axis=0, zi=zi)
    return np.asarray(y, dtype=float)


def quantise(x: F64Array, lsb: float) -> F64Array:
    """Round to multiples of ``lsb`` (a power of two keeps the values short in a bag)."""
    return np.asarray(np.round(x / lsb) * lsb, dtype=float)


@functools.lru_cache(maxsize=8)
def _pose_error_matrix(name: str, n_joints: int, scale: float) -> F64Array:
    """The fixed ``(3, J)`` pose-dependent wrench estimation error of a robot (N/rad)."""
    rng = np.random.default_rng([zlib.crc32(name.encode()), 5])
    return scale * rng.normal(0.0, 1.0, (3, n_joints))


def haptics(
    robot: SimRobot,
    obj: ObjectPhysics,
    plan: TrialPlan,
    motion: Motion,
    rate_hz: float,
    rng: np.random.Generator,
) -> tuple[HapticStreams, SoundDrivers]:
    """Simulate the haptic sensors of ``motion`` (sampled at ``rate_hz``); see module docs."""
    dt = 1.0 / rate_hz
    q = motion.q
    n_t, n_j = q.shape
    state = forward(robot.chain, q)
    com_acc = np.gradient(np.gradient(state.com, dt, axis=0), dt, axis=0)
    tool_vel = np.gradient(state.tool_pos, dt, axis=0)
    tool_acc = np.gradient(tool_vel, dt, axis=0)
    qdot = np.gradient(q, dt, axis=0)
    g = GRAVITY[None, :]

    # Contents follow the container through a damped spring.
    if obj.content is not None and obj.content_kg > 0:
        hz = obj.content.natural_hz * obj.resonance
        content_acc = lowpass_from_rest(tool_acc, hz, obj.content.zeta, rate_hz)
    else:
        content_acc = tool_acc
    rel_acc = content_acc - tool_acc

    offset_local = np.array([0.0, 0.0, plan.grip_offset_m])
    obj_point = state.tool_pos + np.einsum("tij,j->ti", state.tool_rot, offset_local)
    load = motion.load[:, None]
    carried = load * (obj.container_kg * (g - tool_acc) + obj.content_kg * (g - content_acc))

    # Pushing: sliding friction with break-away stiction, plus the object's inertia.
    u = robot.workspace.push_dir
    v_par = tool_vel @ u
    travelled = np.cumsum(np.abs(v_par) * motion.push) * dt
    mu = obj.friction * plan.friction_scale
    mu_v = mu * np.tanh(np.abs(v_par) / 0.005) + 0.35 * mu * np.exp(-travelled / 0.004)
    resist = obj.mass_kg * (9.81 * mu_v * np.sign(v_par) + tool_acc @ u) * motion.push
    external = carried - resist[:, None] * u[None, :]

    tau = link_load_torques(robot.chain, state, com_acc)
    tau += joint_torques(state, obj_point, external)
    sensors = robot.sensors
    tau += sensors.friction_viscous * qdot + sensors.friction_coulomb * np.tanh(qdot / 0.02)
    phase = 1.3 * np.arange(n_j)
    tau += sensors.cogging * np.sin(300.0 * q + phase)
    tau_act = lowpass_from_rest(tau, sensors.actuator_hz, sensors.actuator_zeta, rate_hz)

    speed = np.abs(qdot)
    motor_noise = rng.normal(0.0, 1.0, (n_t, n_j)) * sensors.effort_noise * (1.0 + 1.5 * speed)
    effort = sensors.effort_gain * tau_act + sensors.effort_offset + plan.effort_drift
    effort = effort + motor_noise
    if sensors.effort_hold_hz > 0:  # a low-rate estimate, repeated until the next one
        step = max(1, round(rate_hz / sensors.effort_hold_hz))
        effort = effort[(np.arange(n_t) // step) * step]
    effort = quantise(effort, sensors.effort_lsb)

    position = q - sensors.compliance * tau_act
    position = quantise(position + rng.normal(0.0, sensors.position_noise, q.shape), 2.0**-18)
    velocity = quantise(qdot + rng.normal(0.0, sensors.velocity_noise, q.shape), 2.0**-12)

    rot_t = np.transpose(state.tool_rot, (0, 2, 1))
    wrist_world = external + robot.gripper_mass * (g - tool_acc)
    force = np.einsum("tij,tj->ti", rot_t, wrist_world)
    force += sensors.force_bias + plan.force_drift
    error = _pose_error_matrix(robot.name, n_j, sensors.force_pose_error)
    force += (q - robot.q_home) @ error.T
    force_noise = rng.normal(0.0, sensors.force_noise, (n_t, 3))
    force_noise = 0.6 * force_noise + 0.4 * np.roll(force_noise, 1, axis=0)
    force = quantise(force + force_noise, sensors.force_lsb)
    lever = np.array([0.0, 0.0, 0.1 + plan.grip_offset_m])
    torque = np.cross(lever[None, :], force - sensors.force_bias)
    torque = quantise(torque + rng.normal(0.0, 0.02, (n_t, 3)), 2.0**-10)

    moving = np.maximum(motion.load, motion.push)
    drivers = SoundDrivers(
        speed=speed.sum(axis=1),
        load=np.abs(tau).sum(axis=1),
        rattle=np.linalg.norm(rel_acc, axis=1) * moving,
        # A pushed object also shakes with the stick-slip of sliding (about 15 m/s^2 per m/s).
        shift=np.linalg.norm(tool_acc, axis=1) * moving + 15.0 * np.abs(v_par) * motion.push,
        scrape=np.abs(v_par) * motion.push,
        gripper=np.abs(np.gradient(motion.grip, dt)),
    )
    streams = HapticStreams(position, velocity, effort, force, torque)
    return streams, drivers
