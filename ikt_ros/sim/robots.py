"""The simulated robot bodies: kinematic chains, workspace poses, sensor and sound models.

Each :class:`SimRobot` pairs a robot profile (topics, joint names, rates from
``config/<robot>.yaml``) with a physical model: a serial chain (:mod:`ikt_ros.sim.kinematics`,
link lengths and masses close to the real arms), the tool poses of the workspace (found once by
inverse kinematics and cached), and per-robot sensors: effort gains (Baxter reports joint torque in
N m from its series-elastic actuators, UR5 reports motor current in A, Fetch a low-rate, noisy
torque estimate), offsets, noise floors, actuator dynamics, wrench bias and noise (Baxter and UR5
estimate the wrench from joint torques, Fetch has a real wrist force-torque sensor), and the
robot's sound (motor hum, fans, gripper motor, microphone response). All lengths in m, masses in
kg, angles in rad, times in s.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ikt_ros.config import RobotProfile, load_profile
from ikt_ros.errors import ConfigError
from ikt_ros.records import F64Array
from ikt_ros.sim.kinematics import Chain, forward, jacobian, solve_ik

SIM_ROBOTS: tuple[str, ...] = ("baxter", "ur5", "fetch")
"""Robot profiles the simulator has a body for."""

@dataclass(frozen=True)
class SensorModel:
    """How a robot measures effort, wrench and joint state (per joint arrays have shape ``(J,)``).

    Effort reported = ``effort_gain * actuator(tau) + effort_offset + drift + noise``, quantised to
    ``effort_lsb``; ``actuator`` is a second-order filter (``actuator_hz``, ``actuator_zeta``)
    standing for the actuator/servo dynamics. ``friction_viscous`` (N m s/rad) and
    ``friction_coulomb`` (N m) add joint friction, ``cogging`` (N m) a position-periodic motor
    ripple. Wrench: ``force_bias`` (N, sensor frame), white noise ``force_noise`` (N), per-trial
    bias drift ``force_drift`` (N), and a pose-dependent estimation error of
    ``force_pose_error`` N/rad (both arms estimate the end-point wrench from joint torques).
    ``compliance`` (rad/N m) bends the measured joint position under load.
    ``effort_hold_hz`` > 0: the effort is an estimate refreshed at that rate and held in
    between (a joint-state message repeats the last estimate); 0: a fresh value every sample.
    """

    effort_gain: F64Array
    effort_offset: F64Array
    effort_noise: F64Array
    effort_drift: F64Array
    effort_lsb: float
    actuator_hz: float
    actuator_zeta: float
    friction_viscous: F64Array
    friction_coulomb: F64Array
    cogging: F64Array
    compliance: F64Array
    position_noise: float
    velocity_noise: float
    force_bias: F64Array
    force_noise: float
    force_drift: float
    force_pose_error: float
    force_lsb: float
    effort_hold_hz: float = 0.0


@dataclass(frozen=True)
class SoundModel:
    """The robot's own sound and its microphone (amplitudes in full-scale units, 1.0 = clip).

    Motor hum: fundamental ``hum_hz + hum_hz_per_speed * s`` with ``s`` the summed joint speed
    (rad/s), amplitude ``hum_amp + hum_amp_per_speed * s`` (+ ``hum_amp_per_load`` per N m of
    summed load torque), ``hum_harmonics`` harmonics decaying as ``1/h**hum_rolloff``. Gear whine:
    a tone at ``whine_hz_per_speed * s``. Fans: low-passed noise of rms ``fan_amp``. Gripper motor:
    a tone at ``gripper_hz`` of amplitude ``gripper_amp`` while it moves. The microphone adds white
    self-noise ``mic_noise`` and a first-order tilt ``mic_tilt`` (< 0 brighter, > 0 darker). The
    room adds low-passed background noise of typical rms ``room_amp`` (varying per trial) and,
    now and then, a transient (a door, a footstep, a voice).
    """

    hum_hz: float
    hum_hz_per_speed: float
    hum_amp: float
    hum_amp_per_speed: float
    hum_amp_per_load: float
    hum_harmonics: int
    hum_rolloff: float
    whine_hz_per_speed: float
    whine_amp_per_speed: float
    fan_amp: float
    fan_cutoff_hz: float
    gripper_hz: float
    gripper_amp: float
    mic_gain: float
    mic_noise: float
    mic_tilt: float
    room_amp: float


@dataclass(frozen=True)
class Workspace:
    """Where the robot works: the object stands on the table at ``grasp_point`` (m, base frame).

    ``table_z`` is the table-top height, ``lift_m`` how high pick lifts, ``push_dir`` the unit
    horizontal direction of push and ``push_m`` its length; ``shake_dir`` the tool's shake
    direction (unit, base frame) and ``shake_m`` its amplitude.
    """

    grasp_point: F64Array
    table_z: float
    lift_m: float
    push_dir: F64Array
    push_m: float
    shake_dir: F64Array
    shake_m: float


@dataclass(frozen=True)
class SimRobot:
    """A robot profile with its simulated body, sensors and sound."""

    profile: RobotProfile
    chain: Chain
    q_home: F64Array
    workspace: Workspace
    sensors: SensorModel
    sound: SoundModel
    gripper_mass: float
    wrench_frame: str
    pose_jitter: float
    shake_hz: float

    @property
    def name(self) -> str:
        """The robot's profile name."""
        return self.profile.name

    @property
    def n_joints(self) -> int:
        """Number of arm joints (Baxter 7, UR5 6, Fetch 7)."""
        return self.chain.n_joints

    def rate_hz(self, stream: str) -> float:
        """Nominal rate of ``joint_states``, ``wrench`` or ``audio``; ConfigError if missing."""
        try:
            rate = float(self.profile.rates_hz[stream])
        except KeyError as err:
            raise ConfigError(
                f"{self.profile.source or self.name}: rates_hz.{stream} is required to simulate"
            ) from err
        if rate <= 0:
            raise ConfigError(f"{self.profile.source or self.name}: rates_hz.{stream} must be > 0")
        return rate

    @functools.cached_property
    def poses(self) -> dict[str, F64Array]:
        """Joint configurations ``(J,)`` of the workspace: pre, grasp, up, push0, push1.

        Every pose keeps the tool orientation of ``q_home`` (gripper pointing down).
        """
        ws = self.workspace
        up = np.array([0.0, 0.0, 1.0])
        targets = {
            "pre": ws.grasp_point + 0.04 * up,
            "grasp": ws.grasp_point,
            "up": ws.grasp_point + ws.lift_m * up,
            "push0": ws.grasp_point - 0.06 * ws.push_dir - 0.01 * up,
            "push1": ws.grasp_point + (ws.push_m - 0.06) * ws.push_dir - 0.01 * up,
        }
        rotation = forward(self.chain, self.q_home[None, :]).tool_rot[0]
        poses: dict[str, F64Array] = {}
        for key in ("grasp", "pre", "up", "push0", "push1"):
            start = poses.get("grasp", self.q_home)
            q = solve_ik(self.chain, start, targets[key], rotation)
            poses[key] = (q + np.pi) % (2.0 * np.pi) - np.pi
        return poses


    @functools.cached_property
    def shake_vector(self) -> F64Array:
        """Joint direction ``(J,)`` rad that moves the tool by ``shake_m`` along ``shake_dir``.

        Found at the ``up`` pose from the full Jacobian, so the tool keeps its orientation.
        """
        jac = jacobian(self.chain, self.poses["up"])
        twist = np.concatenate([self.workspace.shake_m * self.workspace.shake_dir, np.zeros(3)])
        return np.asarray(np.linalg.pinv(jac) @ twist, dtype=float)


def _chain(
    points: list[list[float]],
    axes: list[list[float]],
    masses: list[float],
    tool: list[float],
    tool_rot: list[list[float]],
) -> Chain:
    """Build a chain; link ``i`` has its centre of mass midway between joints ``i`` and ``i+1``."""
    p = np.array(points, dtype=float)
    nxt = np.vstack([p[1:], np.array(tool, dtype=float)[None, :]])
    return Chain(
        joint_points=p,
        joint_axes=np.array(axes, dtype=float),
        link_com=0.5 * (p + nxt),
        link_mass=np.array(masses, dtype=float),
        tool_point=np.array(tool, dtype=float),
        tool_rotation=np.array(tool_rot, dtype=float).T,
    )


def _baxter(profile: RobotProfile) -> SimRobot:
    """Baxter's left arm: s0 yaw, s1 pitch, e0 roll, e1 pitch, w0 roll, w1 pitch, w2 roll."""
    y, x, z = [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]
    chain = _chain(
        points=[
            [0.0, 0.0, 0.0],
            [0.069, 0.0, 0.27],
            [0.17, 0.0, 0.27],
            [0.433, 0.0, 0.201],
            [0.55, 0.0, 0.201],
            [0.807, 0.0, 0.191],
            [0.90, 0.0, 0.191],
        ],
        axes=[z, y, x, y, x, y, x],
        masses=[5.70, 3.23, 4.31, 2.07, 2.25, 1.61, 0.85],
        tool=[1.12, 0.0, 0.191],
        tool_rot=[[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]],
    )
    sensors = SensorModel(
        effort_gain=np.array([1.0, 1.02, 0.98, 1.01, 0.99, 1.0, 1.03]),
        effort_offset=np.array([0.35, -1.1, 0.22, 0.48, -0.12, 0.21, 0.05]),
        effort_noise=np.array([0.28, 0.30, 0.16, 0.13, 0.07, 0.07, 0.035]),
        effort_drift=np.array([0.14, 0.14, 0.08, 0.07, 0.04, 0.04, 0.02]),
        effort_lsb=2.0**-8,
        actuator_hz=5.0,
        actuator_zeta=0.35,
        friction_viscous=np.array([1.2, 1.2, 0.7, 0.7, 0.35, 0.35, 0.12]),
        friction_coulomb=np.array([0.45, 0.45, 0.3, 0.3, 0.15, 0.15, 0.05]),
        cogging=np.array([0.06, 0.06, 0.04, 0.04, 0.02, 0.02, 0.01]),
        compliance=np.array([1.2e-3, 1.2e-3, 2e-3, 2e-3, 4e-3, 4e-3, 6e-3]),
        position_noise=2e-4,
        velocity_noise=4e-3,
        force_bias=np.array([1.6, -2.2, 4.1]),
        force_noise=0.9,
        force_drift=0.25,
        force_pose_error=3.0,
        force_lsb=2.0**-6,
    )
    sound = SoundModel(
        hum_hz=118.0,
        hum_hz_per_speed=35.0,
        hum_amp=0.006,
        hum_amp_per_speed=0.03,
        hum_amp_per_load=2e-4,
        hum_harmonics=6,
        hum_rolloff=0.7,
        whine_hz_per_speed=420.0,
        whine_amp_per_speed=0.004,
        fan_amp=0.006,
        fan_cutoff_hz=900.0,
        gripper_hz=880.0,
        gripper_amp=0.02,
        mic_gain=1.0,
        mic_noise=0.0003,
        mic_tilt=0.25,
        room_amp=0.002,
    )
    workspace = Workspace(
        grasp_point=np.array([0.63, 0.20, -0.27]),
        table_z=-0.34,
        lift_m=0.24,
        push_dir=np.array([0.0, 1.0, 0.0]),
        push_m=0.15,
        shake_dir=np.array([0.3, 0.0, 0.954]),
        shake_m=0.035,
    )
    return SimRobot(
        profile=profile,
        chain=chain,
        q_home=np.array([0.3, -0.3, 0.0, 1.2, 0.0, 0.67, 0.0]),
        workspace=workspace,
        sensors=sensors,
        sound=sound,
        gripper_mass=0.55,
        wrench_frame="left_gripper",
        pose_jitter=0.005,
        shake_hz=2.7,
    )


def _ur5(profile: RobotProfile) -> SimRobot:
    """UR5: base yaw, shoulder/elbow/wrist-1 pitch, wrist-2 yaw, wrist-3 roll; Robotiq 85."""
    y, z, mz = [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]
    chain = _chain(
        points=[
            [0.0, 0.0, 0.0],
            [0.0, 0.136, 0.089],
            [0.425, 0.016, 0.089],
            [0.817, 0.016, 0.089],
            [0.817, 0.109, 0.089],
            [0.817, 0.109, -0.006],
        ],
        axes=[z, y, y, y, mz, y],
        masses=[3.7, 8.393, 2.275, 1.219, 1.219, 1.09],
        tool=[0.817, 0.32, -0.006],
        tool_rot=[[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]],
    )
    torque_constant = np.array([13.2, 13.2, 13.2, 4.6, 4.6, 4.6])  # N m per A at the joint
    sensors = SensorModel(
        effort_gain=1.0 / torque_constant,
        effort_offset=np.array([0.012, 0.085, -0.04, 0.02, -0.015, 0.01]),
        effort_noise=np.array([0.015, 0.022, 0.018, 0.012, 0.01, 0.008]) * 1.6,
        effort_drift=np.array([0.006, 0.008, 0.007, 0.004, 0.003, 0.003]),
        effort_lsb=2.0**-10,
        actuator_hz=22.0,
        actuator_zeta=0.7,
        friction_viscous=np.array([2.5, 2.5, 2.0, 0.8, 0.8, 0.8]),
        friction_coulomb=np.array([1.1, 1.1, 0.9, 0.35, 0.35, 0.35]),
        cogging=np.array([0.12, 0.12, 0.1, 0.04, 0.04, 0.04]),
        compliance=np.array([1e-4, 1e-4, 1.5e-4, 3e-4, 3e-4, 3e-4]),
        position_noise=2e-5,
        velocity_noise=1e-3,
        force_bias=np.array([-3.4, 8.2, -72.0]),
        force_noise=1.8,
        force_drift=0.35,
        force_pose_error=12.0,
        force_lsb=2.0**-5,
    )
    sound = SoundModel(
        hum_hz=92.0,
        hum_hz_per_speed=22.0,
        hum_amp=0.0015,
        hum_amp_per_speed=0.009,
        hum_amp_per_load=4e-5,
        hum_harmonics=4,
        hum_rolloff=1.1,
        whine_hz_per_speed=1150.0,
        whine_amp_per_speed=0.006,
        fan_amp=0.0003,
        fan_cutoff_hz=400.0,
        gripper_hz=1370.0,
        gripper_amp=0.012,
        mic_gain=1.4,
        mic_noise=0.00012,
        mic_tilt=-0.35,
        room_amp=0.0012,
    )
    workspace = Workspace(
        grasp_point=np.array([0.36, 0.28, 0.07]),
        table_z=0.0,
        lift_m=0.22,
        push_dir=np.array([1.0, 0.0, 0.0]),
        push_m=0.15,
        shake_dir=np.array([0.0, 0.28, 0.96]),
        shake_m=0.03,
    )
    return SimRobot(
        profile=profile,
        chain=chain,
        q_home=np.array([0.5, -1.2, 1.7, 1.07, 1.5708, 0.0]),
        workspace=workspace,
        sensors=sensors,
        sound=sound,
        gripper_mass=0.9,
        wrench_frame="tool0",
        pose_jitter=0.003,
        shake_hz=3.1,
    )


def _fetch(profile: RobotProfile) -> SimRobot:
    """Fetch-like mobile manipulator: a 7-DoF arm on a mobile base, wrist F/T, head microphone.

    Joints: shoulder pan (yaw), shoulder lift (pitch), upper-arm roll, elbow flex (pitch),
    forearm roll, wrist flex (pitch), wrist roll; the base frame is at the shoulder, the table
    half a metre below it. Unlike Baxter and UR5, the wrench comes from a real 6-axis sensor at
    the wrist (low noise, no pose-dependent estimation error, but a thermal drift per trial), and
    the joint effort is a motor-current estimate refreshed at 25 Hz, filtered (4 Hz) and noisy
    (3x Baxter's floor, +-8 % gain errors). The microphone is on the head, about a metre from the
    object: quieter, darker, with more self-noise, over the base's drive electronics and fans.
    """
    y, x, z = [0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]
    chain = _chain(
        points=[
            [0.0, 0.0, 0.0],
            [0.117, 0.0, 0.06],
            [0.219, 0.0, 0.06],
            [0.352, 0.0, 0.06],
            [0.549, 0.0, 0.06],
            [0.744, 0.0, 0.06],
            [0.883, 0.0, 0.06],
        ],
        axes=[z, y, x, y, x, y, x],
        masses=[2.51, 2.77, 2.20, 1.93, 1.65, 1.55, 1.38],
        tool=[1.07, 0.0, 0.06],
        tool_rot=[[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]],
    )
    sensors = SensorModel(
        effort_gain=np.array([1.08, 0.93, 1.05, 0.95, 1.06, 0.92, 1.04]),
        effort_offset=np.array([0.9, -2.4, 0.6, 1.3, -0.4, 0.5, -0.2]),
        effort_noise=np.array([0.85, 0.9, 0.5, 0.4, 0.22, 0.22, 0.1]),
        effort_drift=np.array([0.45, 0.45, 0.25, 0.2, 0.12, 0.12, 0.06]),
        effort_lsb=2.0**-6,
        actuator_hz=4.0,
        actuator_zeta=0.9,
        friction_viscous=np.array([1.6, 1.6, 1.0, 1.0, 0.5, 0.5, 0.2]),
        friction_coulomb=np.array([0.6, 0.6, 0.4, 0.4, 0.2, 0.2, 0.08]),
        cogging=np.array([0.02, 0.02, 0.015, 0.015, 0.01, 0.01, 0.005]),
        compliance=np.array([3e-4, 3e-4, 5e-4, 5e-4, 8e-4, 8e-4, 1e-3]),
        position_noise=5e-5,
        velocity_noise=2e-3,
        force_bias=np.array([4.2, -1.3, 11.5]),
        force_noise=0.12,
        force_drift=0.4,
        force_pose_error=0.0,
        force_lsb=2.0**-8,
        effort_hold_hz=25.0,
    )
    sound = SoundModel(
        hum_hz=140.0,
        hum_hz_per_speed=28.0,
        hum_amp=0.003,
        hum_amp_per_speed=0.015,
        hum_amp_per_load=1e-4,
        hum_harmonics=5,
        hum_rolloff=0.9,
        whine_hz_per_speed=760.0,
        whine_amp_per_speed=0.003,
        fan_amp=0.01,
        fan_cutoff_hz=350.0,
        gripper_hz=620.0,
        gripper_amp=0.015,
        mic_gain=0.7,
        mic_noise=0.0008,
        mic_tilt=0.45,
        room_amp=0.0025,
    )
    workspace = Workspace(
        grasp_point=np.array([0.55, 0.15, -0.50]),
        table_z=-0.57,
        lift_m=0.22,
        push_dir=np.array([1.0, 0.0, 0.0]),
        push_m=0.15,
        shake_dir=np.array([0.0, 0.2, 0.98]),
        shake_m=0.03,
    )
    return SimRobot(
        profile=profile,
        chain=chain,
        q_home=np.array([0.3, -0.3, 0.0, 1.3, 0.0, 0.5708, 0.0]),
        workspace=workspace,
        sensors=sensors,
        sound=sound,
        gripper_mass=1.6,
        wrench_frame="wrist_ft_link",
        pose_jitter=0.004,
        shake_hz=2.4,
    )


_BUILDERS = {"baxter": _baxter, "ur5": _ur5, "fetch": _fetch}


def sim_robot(robot: str | RobotProfile) -> SimRobot:
    """The simulated robot for a profile (or profile name/path); ConfigError if unknown.

    The profile's joint count must match the simulated arm (Baxter 7, UR5 6, Fetch 7).
    """
    profile = robot if isinstance(robot, RobotProfile) else load_profile(robot)
    builder = _BUILDERS.get(profile.name)
    if builder is None:
        raise ConfigError(
            f"robot {profile.name!r}: the simulator has a body for {', '.join(SIM_ROBOTS)} only"
        )
    model = builder(profile)
    if len(profile.joints) != model.n_joints:
        raise ConfigError(
            f"{profile.source or profile.name}: {len(profile.joints)} joints listed but the "
            f"simulated {profile.name} arm has {model.n_joints}"
        )
    return model
