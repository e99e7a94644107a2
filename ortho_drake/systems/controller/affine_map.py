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
(ortho_drake/patient/geometry.py). With X_WT = X_WV X_VT this is p_WD = p_WT + (R_WT / k_scale) x:
linear in x, so it runs as Drake's C++ ``AffineSystem`` (y = D x + y0), read by the servo and the
logs without a call into Python.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import AffineSystem, Demultiplexer

from ortho_drake.patient.geometry import TaskGeometry

POSE_SIZE = 12  # a pose as a vector: R column by column (9), then p (3)


def pose_vector(X: RigidTransform) -> np.ndarray:
    """``X`` as the 12-vector of a pose port: its rotation matrix column by column, then its
    translation (the layout of ``RigidTransform.GetAsMatrix34()`` read column by column)."""
    return X.GetAsMatrix34().ravel(order="F")


class HapticToRobotMap(Diagram):
    """Eq. 3: handle position in the haptic task frame -> drill-tip target in the robot base.

    Input ``x_Th`` (3, m). Outputs ``X_WD_des`` (12, ``pose_vector``: the target pose of the
    ``drill_tip`` frame, whose rotation is the geometry's ``R_WD0``, the drill axis on the plan
    with the roll about it the initial configuration chose) and ``p_WD_des`` (3, m, its
    position). One C++ ``AffineSystem`` computes the pose, a ``Demultiplexer`` splits off p.
    """

    def __init__(self, geometry: TaskGeometry):
        super().__init__()
        self.geometry = geometry
        if abs(geometry.R_WD0.col(2) @ geometry.X_WT.rotation().col(2) - 1.0) > 1e-6:
            raise ValueError("HapticToRobotMap: R_WD0 must keep the drill axis on the plan")
        D = np.zeros((POSE_SIZE, 3))
        D[9:] = geometry.X_WT.rotation().matrix() / geometry.k_scale
        y0 = pose_vector(RigidTransform(geometry.R_WD0, geometry.X_WT.translation()))
        builder = DiagramBuilder()
        law = builder.AddNamedSystem("law", AffineSystem(
            A=np.zeros((0, 0)), B=np.zeros((0, 3)), f0=np.zeros(0), C=np.zeros((POSE_SIZE, 0)),
            D=D, y0=y0))
        split = builder.AddNamedSystem("split", Demultiplexer([9, 3]))
        builder.Connect(law.get_output_port(), split.get_input_port())
        builder.ExportInput(law.get_input_port(), "x_Th")
        builder.ExportOutput(law.get_output_port(), "X_WD_des")
        builder.ExportOutput(split.get_output_port(1), "p_WD_des")
        builder.BuildInto(self)
