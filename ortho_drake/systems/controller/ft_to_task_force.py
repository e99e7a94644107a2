"""The bone's force on the drill in the robot task frame, from the F/T sensor's reading.

``FtToTaskForce`` (the controller's): the force of the bone on the drill in the robot task frame
T, from the measured wrench and joint angles: f_T = R_TW (R_WF R_FS (f_S - f_0) - m g_W), with
the sensor's offset f_0, the tool's mass m and the mounting R_FS as the scenario's ``tool``
gives them (or the calibration ``ortho-drake ft-calibrate`` identified, ``ft_calibration.py``):
static gravity compensation; the tool's accelerations here are < 0.01 m/s^2, so its inertial
force is below 0.01 N. This is the f_sensor of the haptic controller. A non-finite
measurement is passed on (the haptic controller then goes passive and flags it).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Multiplexer

from ortho_drake.config.tool import ToolParameters
from ortho_drake.robot.ur5_fk import sensor_rotation


class TaskForceLaw(LeafSystem):
    """The computation of :class:`FtToTaskForce`: input ``u`` = [wrench_S (6), q (6)],
    output ``f_sensor_T`` (3)."""

    def __init__(self, R_TW: np.ndarray, tool: ToolParameters, gravity: float):
        super().__init__()
        self._R_TW = R_TW
        self._weight_W = np.array([0.0, 0.0, -gravity * tool.mass])
        self._R_FS = np.ascontiguousarray(tool.R_FS)
        self._offset = np.ascontiguousarray(tool.offset_S[:3])
        self._u = self.DeclareVectorInputPort("u", 12)
        self.DeclareVectorOutputPort("f_sensor_T", 3, self._calc, {self._u.ticket()})

    def _calc(self, context, output):
        u = self._u.Eval(context)
        output.SetFromVector(_task_force(self._R_TW, u[:6], u[6:], self._weight_W, self._R_FS,
                                         self._offset))


class FtToTaskForce(Diagram):
    """Input ports ``wrench_S`` (6), ``q`` (6). Output ``f_sensor_T`` (3, N): the bone's force on
    the drill in the robot task frame T (``X_WT``), the sensor's offset removed and the tool's
    weight compensated (``tool``, the module docstring's f_T); R_WF from the controller's own
    compiled kinematics of the arm at the measured q (``ortho_drake/robot/ur5_fk.py``, the DH
    table). The two inputs reach the Python computation as one packed port."""

    def __init__(self, X_WT: RigidTransform, tool: ToolParameters, gravity: float = 9.81):
        super().__init__()
        R_TW = X_WT.rotation().inverse().matrix()
        builder = DiagramBuilder()
        inputs = builder.AddNamedSystem("inputs", Multiplexer([6, 6]))
        law = builder.AddNamedSystem("law", TaskForceLaw(R_TW, tool, gravity))
        builder.Connect(inputs.get_output_port(), law.get_input_port())
        builder.ExportInput(inputs.get_input_port(0), "wrench_S")
        builder.ExportInput(inputs.get_input_port(1), "q")
        builder.ExportOutput(law.get_output_port(), "f_sensor_T")
        builder.BuildInto(self)


@njit(cache=True)
def _task_force(R_TW, wrench_S, q, weight_W, R_FS, offset) -> np.ndarray:
    # R_FS applied on its own (not folded into R_WF): unrotated and unbiased, the force is
    # bitwise the model's R_TW (R_WS f_S - m g_W).
    return R_TW @ (sensor_rotation(q) @ (R_FS @ (wrench_S[:3] - offset)) - weight_W)
