"""The UR5 Cartesian servo (paper eq. 4, extended to position and orientation).

    u_ur = J^+(q) [K_R e_R ; K_p (p_d - p)]      (joint velocities, rad/s)

with the spatial Jacobian of the drill tip in the world (rows [omega; v], from the compiled
kinematics named below, not Drake's plant), the
orientation error e_R the axis-angle vector of R_d R^T (so the drill is held on the planned axis
and at the roll the initial configuration chose), and a damped pseudoinverse

    J^+ = J^T (J J^T + lambda^2 I)^-1,
    lambda^2 = 0 if sigma_min >= eps, else (1 - (sigma_min / eps)^2) lambda_max^2

(the singular-value-based damping of Chiaverini / Nakamura), where sigma_min is J's smallest
singular value, eps = ``RobotConfig.singular_threshold`` and lambda_max = ``max_damping``: an
exact pseudoinverse away from singularities, bounded joint speeds near them.

Robot limits (the safety supervisor's, ``systems/controller/safety.py``, applied here where the
Jacobian is at hand): each joint is slowed so it reaches ``safety.joint_lower``/``joint_upper`` no
sooner than ``joint_stop_time``, and the whole command scaled so the tip moves no faster than
``tool_speed_limit``; the ``robot_limits`` output says which clipped it.

Joint-velocity limit (a safety rule): if any |u_i| exceeds ``joint_velocity_limit`` the whole
vector is scaled down so the largest is at the limit (the Cartesian direction is kept) and the
``velocity_limited`` output is 1 for that period. A measured q or a target that is not finite
(no status from a real arm yet, or a bad one) gives zero joint velocity, the arm held, and the
``input_fault`` output is 1 for that period. The servo runs at ``servo_period`` (8 ms, the
CB3's 125 Hz speedj stream) and holds its command between samples.

The tip pose and the Jacobian come from the controller's compiled kinematics of the arm
(``ortho_drake/robot/ur5_fk.py``, the DH table the shipped model is built from; tests compare them
with Drake's on the parsed model), and the whole command is one compiled call (numba).

Note the paper writes x_ur - x_d,ur in eq. 4; with u a joint velocity that would drive away
from the target, so the sign here is the converging one, p_d - p.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from ortho_drake.config.scenario import RobotConfig, SafetyConfig
from ortho_drake.robot.ur5_fk import tip_pose_jacobian
from ortho_drake.systems.controller.affine_map import POSE_SIZE, pose_vector
from ortho_drake.systems.controller.safety import limit_joint_command


@njit(cache=True)
def _rotation_error(R_d: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Axis-angle vector of M = R_d R^T: the angle atan2(sin, cos) from M's skew part and
    trace (accurate at every angle), the axis from the skew part (from the symmetric part near
    pi, where the skew part vanishes)."""
    M = R_d @ R.T
    skew = 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
    cosine = min(max(0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0), -1.0), 1.0)
    sine = np.sqrt(skew[0] ** 2 + skew[1] ** 2 + skew[2] ** 2)  # sin(angle) >= 0
    angle = np.arctan2(sine, cosine)
    if sine > 1e-6 or cosine > 0.0:
        # angle / sin(angle) -> 1 as the angle -> 0.
        return skew * (angle / sine if sine > 0.0 else 1.0)
    # Near pi: the symmetric part of M is cos(angle) I + (1 - cos(angle)) a a^T; the column of
    # the largest diagonal is the best-conditioned multiple of a.
    k = np.argmax(np.array([M[0, 0], M[1, 1], M[2, 2]]))
    axis = 0.5 * (M[:, k] + M[k, :])
    axis[k] -= cosine
    axis /= np.sqrt(axis[0] ** 2 + axis[1] ** 2 + axis[2] ** 2)
    if axis @ skew < 0.0:
        axis = -axis
    return axis * angle


def rotation_error(R_d: RotationMatrix, R: RotationMatrix) -> np.ndarray:
    """Axis-angle vector (world frame) of the rotation that takes R to R_d."""
    return _rotation_error(R_d.matrix(), R.matrix())


@njit(cache=True)
def damped_pseudoinverse(J: np.ndarray, threshold: float, max_damping: float) -> np.ndarray:
    """J^+ with singular-value-based damping (see the module docstring)."""
    sigma_min = np.linalg.svd(J)[1][-1]
    lam2 = 0.0 if sigma_min >= threshold else (1.0 - (sigma_min / threshold) ** 2) * \
        max_damping**2
    return J.T @ np.linalg.inv(J @ J.T + lam2 * np.eye(J.shape[0]))


@njit(cache=True)
def _command(q, R_d, p_d, gains, lower, upper):
    """[u (6), velocity_limited, joint_limited, tool_speed_limited]: eq. 4 at q for the target
    (R_d, p_d), then the supervisor's robot limits (``safety.limit_joint_command``: joint
    positions, tool speed), then the joint speed limit; ``gains`` = (kp_orientation,
    kp_position, singular_threshold, max_damping, joint_velocity_limit, joint_stop_time,
    tool_speed_limit)."""
    R, p, J = tip_pose_jacobian(q)
    twist = np.empty(6)
    twist[:3] = gains[0] * _rotation_error(R_d, R)
    twist[3:] = gains[1] * (p_d - p)
    u = damped_pseudoinverse(J, gains[2], gains[3]) @ twist
    u, joint, tool = limit_joint_command(q, u, J, lower, upper, gains[5], gains[6])
    out = np.zeros(9)
    peak = np.max(np.abs(u))
    if peak > gains[4]:
        out[:6], out[6] = u * (gains[4] / peak), 1.0
    else:
        out[:6] = u
    out[7], out[8] = joint, tool
    return out


@njit(cache=True)
def _servo_state(q, R_d, p_d, gains, lower, upper):
    """The servo's state [command (9, ``_command``), input_fault]: zeros and input_fault 1 if
    q or the target (R_d, p_d) is not finite."""
    out = np.zeros(10)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(R_d)) and np.all(np.isfinite(p_d))):
        out[9] = 1.0
        return out
    out[:9] = _command(q, R_d, p_d, gains, lower, upper)
    return out


def _target(X_WD_des: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R_d, p_d) of the target's ``pose_vector`` as the contiguous arrays the compiled servo
    takes."""
    return X_WD_des[:9].reshape((3, 3), order="F").copy(), X_WD_des[9:].copy()


class Ur5CartesianServo(LeafSystem):
    """Input ports: ``q`` (6, measured joint positions, rad), ``X_WD_des`` (12, the drill tip
    target as ``affine_map.pose_vector``: R column by column, then p). Output ports: ``v_cmd``
    (6, rad/s, the speedj command), ``velocity_limited`` (1), ``robot_limits`` (2: the
    supervisor's joint-position and tool-speed limits clipped it, ``systems/controller/safety.py``)
    and ``input_fault`` (1), held between servo samples.

    The Jacobian and the tip pose come from the controller's own kinematic model of the arm
    (the compiled DH chain, ``ortho_drake/robot/ur5_fk.py``) evaluated at the measured q, never from
    the simulated plant.
    """

    def __init__(self, config: RobotConfig, safety: SafetyConfig | None = None):
        super().__init__()
        self.config = config
        safety = safety or SafetyConfig()
        self._gains = np.array([config.kp_orientation, config.kp_position,
                                config.singular_threshold, config.max_damping,
                                config.joint_velocity_limit, safety.joint_stop_time,
                                safety.tool_speed_limit])
        self._lower = np.array(safety.joint_lower, dtype=float)
        self._upper = np.array(safety.joint_upper, dtype=float)
        self._q = self.DeclareVectorInputPort("q", 6)
        self._X_des = self.DeclareVectorInputPort("X_WD_des", POSE_SIZE)
        # v_cmd (6), velocity limited, joint limited, tool speed limited, input fault.
        self._state = self.DeclareDiscreteState(10)
        self.DeclarePeriodicDiscreteUpdateEvent(config.servo_period, 0.0, self._update)
        self.DeclareVectorOutputPort("v_cmd", 6, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._state).value()[:6]), {self.xd_ticket()})
        self.DeclareVectorOutputPort("velocity_limited", 1, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._state).value()[6:7]), {self.xd_ticket()})
        self.DeclareVectorOutputPort("robot_limits", 2, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._state).value()[7:9]), {self.xd_ticket()})
        self.DeclareVectorOutputPort("input_fault", 1, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._state).value()[9:]), {self.xd_ticket()})

    def command(self, q: np.ndarray, X_WD_des: RigidTransform) -> tuple[np.ndarray, bool]:
        """The limited joint-velocity command for measured q and the target, and whether the
        joint speed limit scaled it."""
        out = _command(np.asarray(q, float), *_target(pose_vector(X_WD_des)), self._gains,
                       self._lower, self._upper)
        return out[:6], bool(out[6])

    def _update(self, context, discrete_state):
        discrete_state.get_mutable_vector().SetFromVector(_servo_state(
            self._q.Eval(context), *_target(self._X_des.Eval(context)), self._gains,
            self._lower, self._upper))
