"""Serial-chain kinematics and statics, vectorised over a trial's time axis.

A chain is described in the product-of-exponentials form: at the zero configuration every joint
``i`` sits at point ``p_i`` (m, base frame, z up) and turns about unit axis ``w_i``; link ``i`` is
the body moved by joints ``1..i`` and carries mass ``m_i`` (kg) at its zero-configuration centre of
mass ``c_i``. The tool point (where the gripper holds an object) is ``p_tool``; the tool frame at
the zero configuration is ``R_tool0``.

For a trial with ``T`` samples, :func:`forward` returns, per sample, the current joint positions
and axes, link centres of mass, tool position and tool orientation. :func:`joint_torques` applies
the statics of a serial chain (the Jacobian-transpose rule written per point force):

    tau_i = - z_i . ((x - P_i) x F)

the motor torque at joint ``i`` that balances an external force ``F`` (N) acting at point ``x``
(m) on a link moved by joint ``i``. Summed over every link's ``m_k (g - a_k)`` and the object's
load, this is the rigid-body inverse dynamics without rotational inertia.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ikt_ros.records import F64Array

GRAVITY: F64Array = np.array([0.0, 0.0, -9.81])
"""Gravitational acceleration in the base frame (m/s^2)."""


@dataclass(frozen=True)
class Chain:
    """A serial chain of ``J`` revolute joints (zero-configuration description, SI units).

    ``joint_points``: ``(J, 3)`` m; ``joint_axes``: ``(J, 3)`` unit vectors; ``link_com``:
    ``(J, 3)`` m, centre of mass of link ``i`` (moved by joints ``0..i``); ``link_mass``: ``(J,)``
    kg; ``tool_point``: ``(3,)`` m; ``tool_rotation``: ``(3, 3)``, columns = tool x, y, z axes.
    """

    joint_points: F64Array
    joint_axes: F64Array
    link_com: F64Array
    link_mass: F64Array
    tool_point: F64Array
    tool_rotation: F64Array

    @property
    def n_joints(self) -> int:
        """Number of joints ``J``."""
        return int(self.joint_points.shape[0])


@dataclass(frozen=True)
class ChainState:
    """The chain at ``T`` configurations.

    ``joint_pos``: ``(T, J, 3)`` current joint points (m); ``joint_axis``: ``(T, J, 3)`` current
    axes; ``com``: ``(T, J, 3)`` link centres of mass (m); ``tool_pos``: ``(T, 3)`` m;
    ``tool_rot``: ``(T, 3, 3)`` tool orientation (columns = tool axes in the base frame).
    """

    joint_pos: F64Array
    joint_axis: F64Array
    com: F64Array
    tool_pos: F64Array
    tool_rot: F64Array


def _skew(w: F64Array) -> F64Array:
    """The ``(3, 3)`` cross-product matrix of ``w`` ``(3,)``."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def axis_rotations(axis: F64Array, angle: F64Array) -> F64Array:
    """Rodrigues' formula: rotations about unit ``axis`` ``(3,)`` by ``angle`` ``(T,)`` rad.

    Returns ``(T, 3, 3)``.
    """
    k = _skew(axis)
    k2 = k @ k
    s = np.sin(angle)[:, None, None]
    c = (1.0 - np.cos(angle))[:, None, None]
    return np.eye(3)[None, :, :] + s * k[None, :, :] + c * k2[None, :, :]


def _apply(rot: F64Array, trans: F64Array, point: F64Array) -> F64Array:
    """Rigid transform ``rot @ point + trans`` for ``rot`` ``(T, 3, 3)``, ``trans`` ``(T, 3)``."""
    return np.asarray(np.einsum("tij,j->ti", rot, point) + trans, dtype=float)


def forward(chain: Chain, q: F64Array) -> ChainState:
    """Forward kinematics for joint angles ``q`` ``(T, J)`` rad; see :class:`ChainState`."""
    n_t, n_j = q.shape
    rot = np.broadcast_to(np.eye(3), (n_t, 3, 3)).copy()
    trans = np.zeros((n_t, 3))
    joint_pos = np.empty((n_t, n_j, 3))
    joint_axis = np.empty((n_t, n_j, 3))
    com = np.empty((n_t, n_j, 3))
    for i in range(n_j):
        p_i = chain.joint_points[i]
        joint_pos[:, i] = _apply(rot, trans, p_i)
        joint_axis[:, i] = rot @ chain.joint_axes[i]
        r_i = axis_rotations(chain.joint_axes[i], q[:, i])
        # Composite motion G_i = G_{i-1} o E_i, E_i(x) = R_i (x - p_i) + p_i.
        trans = np.einsum("tij,tj->ti", rot, p_i[None, :] - r_i @ p_i) + trans
        rot = rot @ r_i
        com[:, i] = _apply(rot, trans, chain.link_com[i])
    tool_pos = _apply(rot, trans, chain.tool_point)
    tool_rot = rot @ chain.tool_rotation
    return ChainState(joint_pos, joint_axis, com, tool_pos, tool_rot)


def cross3(a: F64Array, b: F64Array) -> F64Array:
    """``np.cross(a, b)`` of float64 arrays of 3-vectors (last axis), broadcast: the same
    products and differences in the same order (bit for bit ``np.cross``'s numbers), without
    its axis moves and input copies (a fifth of :func:`joint_torques`' time)."""
    cp = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    cp0, cp1, cp2 = cp[..., 0], cp[..., 1], cp[..., 2]
    tmp = np.empty(cp0.shape)
    np.multiply(a1, b2, out=cp0)
    np.multiply(a2, b1, out=tmp)
    cp0 -= tmp
    np.multiply(a2, b0, out=cp1)
    np.multiply(a0, b2, out=tmp)
    cp1 -= tmp
    np.multiply(a0, b1, out=cp2)
    np.multiply(a1, b0, out=tmp)
    cp2 -= tmp
    return cp


def joint_torques(
    state: ChainState, point: F64Array, force: F64Array, first_link: int | None = None
) -> F64Array:
    """Motor torques ``(T, J)`` N m balancing ``force`` ``(T, 3)`` N applied at ``point``.

    ``point`` ``(T, 3)`` m lies on link ``first_link`` (default: the last link); only joints
    ``0..first_link`` carry it.
    """
    n_j = state.joint_pos.shape[1]
    last = n_j - 1 if first_link is None else first_link
    arm = point[:, None, :] - state.joint_pos[:, : last + 1]
    moment = cross3(arm, force[:, None, :])
    tau = np.zeros((point.shape[0], n_j))
    tau[:, : last + 1] = -np.einsum("tjk,tjk->tj", state.joint_axis[:, : last + 1], moment)
    return tau


def link_load_torques(chain: Chain, state: ChainState, com_acc: F64Array) -> F64Array:
    """Torques ``(T, J)`` N m that hold every link against gravity and its own inertia.

    ``com_acc``: ``(T, J, 3)`` m/s^2, acceleration of each link's centre of mass.
    """
    tau = np.zeros(state.com.shape[:2])
    for k in range(chain.n_joints):
        force = chain.link_mass[k] * (GRAVITY[None, :] - com_acc[:, k])
        tau += joint_torques(state, state.com[:, k], force, first_link=k)
    return tau


def jacobian(chain: Chain, q: F64Array) -> F64Array:
    """Geometric Jacobian ``(6, J)`` of the tool point at one configuration ``q`` ``(J,)``.

    Rows 0-2: linear velocity (m/s per rad/s); rows 3-5: angular velocity.
    """
    state = forward(chain, q[None, :])
    z = state.joint_axis[0]
    arm = state.tool_pos[0][None, :] - state.joint_pos[0]
    return np.vstack([np.cross(z, arm).T, z.T])


def _rotation_error(target: F64Array, current: F64Array) -> F64Array:
    """Rotation vector ``(3,)`` that turns ``current`` into ``target`` (both ``(3, 3)``)."""
    rel = target @ current.T
    cos = np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0)
    angle = float(np.arccos(cos))
    vec = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]])
    if angle < 1e-9:
        return np.asarray(0.5 * vec, dtype=float)
    return np.asarray(angle / (2.0 * np.sin(angle)) * vec, dtype=float)


def solve_ik(
    chain: Chain,
    q_init: F64Array,
    position: F64Array,
    rotation: F64Array,
    *,
    iterations: int = 200,
    damping: float = 1e-2,
    tol: float = 1e-7,
) -> F64Array:
    """Damped-least-squares inverse kinematics for a tool pose; returns ``q`` ``(J,)`` rad.

    ``position`` ``(3,)`` m and ``rotation`` ``(3, 3)`` are the target tool pose. Redundant
    chains stay near ``q_init`` (a small null-space pull). Used once per robot pose, not per
    sample.
    """
    q = np.array(q_init, dtype=float)
    eye = np.eye(6)
    for _ in range(iterations):
        state = forward(chain, q[None, :])
        err = np.concatenate(
            [position - state.tool_pos[0], _rotation_error(rotation, state.tool_rot[0])]
        )
        if float(err @ err) < tol * tol:
            break
        jac = jacobian(chain, q)
        jj = jac @ jac.T + damping**2 * eye
        step = jac.T @ np.linalg.solve(jj, err)
        null = np.eye(q.size) - np.linalg.pinv(jac) @ jac
        q = q + step + 0.05 * null @ (q_init - q)
    return q
