"""The affine map from the haptic handle to the drill target (paper eq. 3).

    x'_d,ur = T^vertebrae_robot-base . diag(1, 1, 1, k_scale) . T^task-space_vertebrae . x'

with homogeneous vectors. Scaling the homogeneous coordinate by k_scale divides the point the
task frame maps to in the vertebra frame by k_scale: the AR vertebra is k_scale times larger,
so X_VT maps the handle into the enlarged model and dividing by k_scale brings it to the real
vertebra. Written out with the entry point p_VE and the plan's rotation R_VT in the real
vertebra frame (so that the enlarged model's X_VT has translation k_scale p_VE),

    p_WD = X_WV (p_VE + R_VT x / k_scale):

3 mm of handle motion along task z moves the drill 1 mm along the plan (k_scale = 3).

The robot-side task frame T: origin at the planned entry point, +z along the planned direction
(into the bone), x and y completing it deterministically (see :func:`task_frame`).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.framework import LeafSystem

from ortho_drake.scenario import PatientConfig


def plan_rotation(d_V) -> RotationMatrix:
    """R_VT with z along the planned direction; x is V's x (or y, if the plan is along x)
    with its component along the plan removed."""
    z = np.asarray(d_V, dtype=float)
    z = z / np.linalg.norm(z)
    ref = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = ref - (ref @ z) * z
    x /= np.linalg.norm(x)
    return RotationMatrix(np.column_stack([x, np.cross(z, x), z]))


def vertebra_pose(patient: PatientConfig) -> RigidTransform:
    """X_WV from the scenario."""
    return RigidTransform(RollPitchYaw(patient.rpy_WV), np.asarray(patient.p_WV, dtype=float))


def task_frame(patient: PatientConfig) -> RigidTransform:
    """X_WT: the robot-side task frame (entry point, +z along the plan) in the robot base."""
    X_VT = RigidTransform(plan_rotation(patient.d_V), np.asarray(patient.p_VE, dtype=float))
    return vertebra_pose(patient) @ X_VT


class HapticToRobotMap(LeafSystem):
    """Eq. 3: handle position in the haptic task frame -> drill-tip target in the robot base.

    Input ``x_T`` (3, m). Outputs ``p_WD_des`` (3, m) and ``X_WD_des`` (RigidTransform): the
    target pose of the ``drill_tip`` frame, whose rotation is ``R_WD_des`` (the drill axis on
    the plan; the roll about it is the one the initial configuration chose).
    """

    def __init__(self, patient: PatientConfig, k_scale: float, R_WD_des: RotationMatrix):
        super().__init__()
        self.X_WT = task_frame(patient)
        self.k_scale = k_scale
        if abs(R_WD_des.col(2) @ self.X_WT.rotation().col(2) - 1.0) > 1e-6:
            raise ValueError("HapticToRobotMap: R_WD_des must keep the drill axis on the plan")
        self.R_WD_des = R_WD_des
        self._x = self.DeclareVectorInputPort("x_T", 3)
        self.DeclareVectorOutputPort("p_WD_des", 3, self._calc_p)
        self.DeclareAbstractOutputPort("X_WD_des", lambda: AbstractValue.Make(RigidTransform()),
                                       self._calc_X)

    def p_WD(self, x_T: np.ndarray) -> np.ndarray:
        return self.X_WT @ (np.asarray(x_T, dtype=float) / self.k_scale)

    def _calc_p(self, context, output):
        output.SetFromVector(self.p_WD(self._x.Eval(context)))

    def _calc_X(self, context, output):
        output.set_value(RigidTransform(self.R_WD_des, self.p_WD(self._x.Eval(context))))
