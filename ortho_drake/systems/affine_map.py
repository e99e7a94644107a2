"""The affine map from the haptic handle to the drill target (paper eq. 3).

    x'_d,ur = T^vertebrae_robot-base . diag(1, 1, 1, k_scale) . T^task-space_vertebrae . x'

with homogeneous vectors. Scaling the homogeneous coordinate by k_scale divides the point the
task frame maps to in the vertebra frame by k_scale: the AR vertebra is k_scale times larger,
so X_VT maps the handle into the enlarged model and dividing by k_scale brings it to the real
vertebra. Written out with the entry point p_VE and the plan's rotation R_VT in the real
vertebra frame (so that the enlarged model's X_VT has translation k_scale p_VE),

    p_WD = X_WV (p_VE + R_VT x / k_scale):

3 mm of handle motion along task z moves the drill 1 mm along the plan (k_scale = 3).

The robot-side task frame T and the scale come from the trial's ``TaskGeometry``
(ortho_drake/geometry.py).
"""

from __future__ import annotations

from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import LeafSystem

from ortho_drake.geometry import TaskGeometry


class HapticToRobotMap(LeafSystem):
    """Eq. 3: handle position in the haptic task frame -> drill-tip target in the robot base.

    Input ``x_T`` (3, m). Outputs ``p_WD_des`` (3, m) and ``X_WD_des`` (RigidTransform): the
    target pose of the ``drill_tip`` frame, whose rotation is the geometry's ``R_WD0`` (the
    drill axis on the plan; the roll about it is the one the initial configuration chose).
    """

    def __init__(self, geometry: TaskGeometry):
        super().__init__()
        self.geometry = geometry
        if abs(geometry.R_WD0.col(2) @ geometry.X_WT.rotation().col(2) - 1.0) > 1e-6:
            raise ValueError("HapticToRobotMap: R_WD0 must keep the drill axis on the plan")
        self._x = self.DeclareVectorInputPort("x_T", 3)
        self.DeclareVectorOutputPort("p_WD_des", 3, self._calc_p)
        self.DeclareAbstractOutputPort("X_WD_des", lambda: AbstractValue.Make(RigidTransform()),
                                       self._calc_X)

    def _calc_p(self, context, output):
        output.SetFromVector(self.geometry.p_WD(self._x.Eval(context)))

    def _calc_X(self, context, output):
        output.set_value(RigidTransform(self.geometry.R_WD0,
                                        self.geometry.p_WD(self._x.Eval(context))))
