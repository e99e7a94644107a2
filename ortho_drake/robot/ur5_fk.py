"""Compiled forward kinematics of the UR5 + Mini40 + drill from the published DH table.

The 1 kHz systems that need the tool's pose from the joint angles (the controller's F/T
transform; the world's drill-bone contact, which also maps its wrench to joint torques) call
these instead of evaluating a MultibodyPlant from Python. Standard DH,
T_{i-1,i} = Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i), with the table of ``models/ur5.py`` (the
shipped URDF is generated from it, and tests/test_ur5_model.py checks the two agree); the
sensor frame S is the flange moved ``SENSOR_LENGTH`` along its z, the drill tip
``TOOL_TIP_OFFSET`` further. Compiled with numba.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ortho_drake.models.ur5 import DH_A, DH_ALPHA, DH_D, SENSOR_LENGTH, TOOL_TIP_OFFSET

_D, _A, _ALPHA = np.array(DH_D), np.array(DH_A), np.array(DH_ALPHA)


@njit(cache=True)
def _frames(q: np.ndarray):
    """Origins (7 x 3) and z axes (7 x 3) of DH frames 0..6, and the flange rotation."""
    R = np.eye(3)
    origins = np.zeros((7, 3))
    axes = np.zeros((7, 3))
    axes[0, 2] = 1.0
    T = np.empty((3, 3))
    for i in range(6):
        cq, sq = np.cos(q[i]), np.sin(q[i])
        ca, sa = np.cos(_ALPHA[i]), np.sin(_ALPHA[i])
        ox, oy, oz = _A[i] * cq, _A[i] * sq, _D[i]
        for r in range(3):
            origins[i + 1, r] = origins[i, r] + R[r, 0] * ox + R[r, 1] * oy + R[r, 2] * oz
        T[0, 0], T[0, 1], T[0, 2] = cq, -sq * ca, sq * sa
        T[1, 0], T[1, 1], T[1, 2] = sq, cq * ca, -cq * sa
        T[2, 0], T[2, 1], T[2, 2] = 0.0, sa, ca
        R = R @ T
        axes[i + 1] = R[:, 2]
    return origins, axes, R


@njit(cache=True)
def sensor_rotation(q: np.ndarray) -> np.ndarray:
    """R_WS: the F/T sensor frame's rotation (the flange's) at joint angles q."""
    return _frames(q)[2]


@njit(cache=True)
def tip_state(q: np.ndarray, v: np.ndarray):
    """The drill tip's position and velocity in W and the drill axis (W) at (q, v): the
    geometric Jacobian of the DH chain applied to v."""
    origins, axes, R = _frames(q)
    tip = origins[6] + R[:, 2] * (SENSOR_LENGTH + TOOL_TIP_OFFSET)
    velocity = np.zeros(3)
    for i in range(6):  # v_tip = sum_i z_i x (tip - o_i) qdot_i
        z = axes[i]
        rx, ry, rz = tip[0] - origins[i, 0], tip[1] - origins[i, 1], tip[2] - origins[i, 2]
        velocity[0] += (z[1] * rz - z[2] * ry) * v[i]
        velocity[1] += (z[2] * rx - z[0] * rz) * v[i]
        velocity[2] += (z[0] * ry - z[1] * rx) * v[i]
    return tip, velocity, R[:, 2].copy()


@njit(cache=True)
def tip_generalized_force(q: np.ndarray, force_W: np.ndarray, torque_W: np.ndarray) -> np.ndarray:
    """J_tip(q)^T [torque_W; force_W]: the joint torques (N*m) that a wrench applied at the drill
    tip exerts, with the geometric Jacobian of the DH chain (column i: [z_i; z_i x (tip - o_i)]),
    i.e. tau_i = z_i . (torque_W + (tip - o_i) x force_W)."""
    origins, axes, R = _frames(q)
    tip = origins[6] + R[:, 2] * (SENSOR_LENGTH + TOOL_TIP_OFFSET)
    tau = np.empty(6)
    for i in range(6):
        rx, ry, rz = tip[0] - origins[i, 0], tip[1] - origins[i, 1], tip[2] - origins[i, 2]
        mx = torque_W[0] + ry * force_W[2] - rz * force_W[1]
        my = torque_W[1] + rz * force_W[0] - rx * force_W[2]
        mz = torque_W[2] + rx * force_W[1] - ry * force_W[0]
        tau[i] = axes[i, 0] * mx + axes[i, 1] * my + axes[i, 2] * mz
    return tau


@njit(cache=True)
def tip_pose_jacobian(q: np.ndarray):
    """The drill tip's rotation R_WTip (3x3, the flange's), position p_WTip (3) and spatial
    Jacobian in W (6x6, rows [omega; v], column i: [z_i; z_i x (tip - o_i)]) at q."""
    origins, axes, R = _frames(q)
    tip = origins[6] + R[:, 2] * (SENSOR_LENGTH + TOOL_TIP_OFFSET)
    J = np.empty((6, 6))
    for i in range(6):
        z = axes[i]
        rx, ry, rz = tip[0] - origins[i, 0], tip[1] - origins[i, 1], tip[2] - origins[i, 2]
        J[0, i], J[1, i], J[2, i] = z[0], z[1], z[2]
        J[3, i] = z[1] * rz - z[2] * ry
        J[4, i] = z[2] * rx - z[0] * rz
        J[5, i] = z[0] * ry - z[1] * rx
    return R, tip, J
