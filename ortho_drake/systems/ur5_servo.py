"""The UR5 Cartesian servo (paper eq. 4, extended to position and orientation).

    u_ur = J^+(q) [K_R e_R ; K_p (p_d - p)]      (joint velocities, rad/s)

with Drake's spatial Jacobian of the ``drill_tip`` frame in the world (rows [omega; v]), the
orientation error e_R the axis-angle vector of R_d R^T (so the drill is held on the planned axis
and at the roll the initial configuration chose), and a damped pseudoinverse

    J^+ = J^T (J J^T + lambda^2 I)^-1,
    lambda^2 = 0 if sigma_min >= eps, else (1 - (sigma_min / eps)^2) lambda_max^2

(the singular-value-based damping of Chiaverini / Nakamura), where sigma_min is J's smallest
singular value, eps = ``RobotConfig.singular_threshold`` and lambda_max = ``max_damping``: an
exact pseudoinverse away from singularities, bounded joint speeds near them.

Joint-velocity limit (a safety rule): if any |u_i| exceeds ``joint_velocity_limit`` the whole
vector is scaled down so the largest is at the limit (the Cartesian direction is kept) and the
``velocity_limited`` output is 1 for that period. The servo runs at ``servo_period`` (8 ms, the
CB3's 125 Hz speedj stream) and holds its command between samples.

Note the paper writes x_ur - x_d,ur in eq. 4; with u a joint velocity that would drive away
from the target, so the sign here is the converging one, p_d - p.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

from ortho_drake.models.ur5 import kinematic_ur5, ur5_model
from ortho_drake.scenario import RobotConfig


def rotation_error(R_d: RotationMatrix, R: RotationMatrix) -> np.ndarray:
    """Axis-angle vector (world frame) of the rotation that takes R to R_d."""
    aa = (R_d @ R.inverse()).ToAngleAxis()
    return aa.axis() * aa.angle()


def damped_pseudoinverse(J: np.ndarray, threshold: float, max_damping: float) -> np.ndarray:
    """J^+ with singular-value-based damping (see the module docstring)."""
    sigma_min = np.linalg.svd(J, compute_uv=False)[-1]
    lam2 = 0.0 if sigma_min >= threshold else (1.0 - (sigma_min / threshold) ** 2) * \
        max_damping**2
    return J.T @ np.linalg.inv(J @ J.T + lam2 * np.eye(J.shape[0]))


class Ur5CartesianServo(LeafSystem):
    """Input ports: ``q`` (6, measured joint positions, rad), ``X_WD_des`` (RigidTransform of
    the drill tip target). Output ports: ``v_cmd`` (6, rad/s, the speedj command) and
    ``velocity_limited`` (1), both held between servo samples.

    The Jacobian and the tip pose come from the controller's own kinematic model of the arm
    (``kinematic_ur5``) evaluated at the measured q, never from the simulated plant.
    """

    def __init__(self, config: RobotConfig):
        super().__init__()
        self.config = config
        self.plant = kinematic_ur5()
        self.plant_context = self.plant.CreateDefaultContext()
        self.tip = self.plant.GetFrameByName(ur5_model().tip_frame)
        self._q = self.DeclareVectorInputPort("q", 6)
        self._X_des = self.DeclareAbstractInputPort(
            "X_WD_des", AbstractValue.Make(RigidTransform()))
        self._state = self.DeclareDiscreteState(7)  # v_cmd (6), limited (1)
        self.DeclarePeriodicDiscreteUpdateEvent(config.servo_period, 0.0, self._update)
        self.DeclareVectorOutputPort("v_cmd", 6, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._state).value()[:6]), {self.xd_ticket()})
        self.DeclareVectorOutputPort("velocity_limited", 1, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._state).value()[6:]), {self.xd_ticket()})

    def command(self, q: np.ndarray, X_WD_des: RigidTransform) -> tuple[np.ndarray, bool]:
        """The limited joint-velocity command for measured q and the target."""
        cfg = self.config
        self.plant.SetPositions(self.plant_context, q)
        X = self.plant.CalcRelativeTransform(self.plant_context, self.plant.world_frame(),
                                             self.tip)
        J = self.plant.CalcJacobianSpatialVelocity(
            self.plant_context, JacobianWrtVariable.kV, self.tip, np.zeros(3),
            self.plant.world_frame(), self.plant.world_frame())
        twist = np.concatenate([
            cfg.kp_orientation * rotation_error(X_WD_des.rotation(), X.rotation()),
            cfg.kp_position * (X_WD_des.translation() - X.translation())])
        u = damped_pseudoinverse(J, cfg.singular_threshold, cfg.max_damping) @ twist
        peak = float(np.max(np.abs(u)))
        if peak > cfg.joint_velocity_limit:
            return u * (cfg.joint_velocity_limit / peak), True
        return u, False

    def _update(self, context, discrete_state):
        q = self._q.Eval(context)
        X_des = self._X_des.Eval(context)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(X_des.GetAsMatrix34()))):
            raise ValueError(f"Ur5CartesianServo: non-finite input q = {q} or target "
                             f"{X_des.translation()} at t = {context.get_time()}")
        u, limited = self.command(q, X_des)
        discrete_state.set_value(self._state, np.append(u, float(limited)))
