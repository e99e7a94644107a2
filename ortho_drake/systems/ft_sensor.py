"""The ATI Mini40 F/T sensor and the controller-side force for the haptic feedback.

``FtSensor`` (the station's simulated Mini40): the wrench the tool exerts on the sensor, in the
sensor frame S, as the Mini40 reports it (the order of ``lcmt_force_torque``: fx, fy, fz, tx,
ty, tz): the tool's static equilibrium with the bone's wrench on the bit and the tool's weight,

    f_S = R_SW (F_bone + m g_W),
    tau_S = R_SW tau_bone + r_tip x R_SW F_bone + r_cm x R_SW m g_W,

(r_tip, r_cm: the bit's tip and the tool's centre of mass in S; R_SW from the compiled DH
kinematics at the arm's q), plus Gaussian noise drawn from the scenario's seed
(``systems/noise.py``). This is the weld's reaction less the tool's inertial force, which here is
below 0.01 N (tool accelerations < 0.01 m/s^2), and needs no 1 kHz read of the plant's
list-valued reaction port. Past the SI-80-4 calibration range (80, 80, 240 N; 4 N*m) each
channel saturates at its range, as the real transducer does, and ``saturated`` reads 1.

``FtToTaskForce`` (the controller's): the force of the bone on the drill in the robot task frame
T, from the measured wrench and joint angles: f_T = R_TW (R_WS f_S - m_tool g_W) (static
gravity compensation of the tool's known mass; the tool's accelerations here are < 0.01 m/s^2,
so its inertial force is below 0.01 N). This is the f_sensor of the haptic controller. A
non-finite measurement is passed on (the haptic controller then goes passive and flags it).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer, Multiplexer

from ortho_drake.models.ur5 import TOOL_TIP_OFFSET, ur5_model
from ortho_drake.scenario import FtSensorConfig
from ortho_drake.systems.noise import FT_NOISE, gaussian, held
from ortho_drake.ur5_fk import sensor_rotation


class FtTransducer(LeafSystem):
    """Bone wrench + arm state + unit noise -> the measured wrench and the saturation flag.

    Input ``u`` (18): [bone_wrench_W (6: force (N) and torque (N*m) of the bone on the bit,
    at the tip, in W), q (6, rad), noise (6, unit Gaussian)], one packed port (FtSensor's C++
    Multiplexer fills it). Output ``measured`` (7): [wrench_S (6), saturated (1)]."""

    def __init__(self, config: FtSensorConfig, gravity: float = 9.81):
        super().__init__()
        self.config = config
        names = ur5_model()
        self._weight_W = np.array([0.0, 0.0, -gravity * names.tool_mass])
        self._r_tip = np.array([0.0, 0.0, TOOL_TIP_OFFSET])
        self._r_cm = np.asarray(names.p_SScm, dtype=float)
        self._u = self.DeclareVectorInputPort("u", 18)
        # Per channel (fx, fy, fz, tx, ty, tz): noise scale and calibration range.
        self._scale = np.array([config.force_noise] * 3 + [config.torque_noise] * 3)
        self._limit = np.array([float(r) for r in config.force_range] + [config.torque_range] * 3)
        self.DeclareVectorOutputPort("measured", 7, self._calc_measured, {self._u.ticket()})

    def wrench(self, bone_W: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The noiseless wrench of the tool on the sensor (6, in S), module docstring."""
        return _static_wrench(np.asarray(q, float), np.asarray(bone_W, float), self._weight_W,
                              self._r_tip, self._r_cm)

    def _calc_measured(self, context, output):
        u = self._u.Eval(context)
        output.SetFromVector(_measure(u[6:12], u[:6], u[12:], self._scale, self._limit,
                                      self._weight_W, self._r_tip, self._r_cm))


@njit(cache=True)
def _static_wrench(q, bone_W, weight_W, r_tip, r_cm) -> np.ndarray:
    """The tool's static equilibrium on the sensor (6, in S): the module docstring's f_S, tau_S."""
    R_SW = sensor_rotation(q).T
    f_bone = R_SW @ bone_W[:3]
    weight = R_SW @ weight_W
    out = np.empty(6)
    out[:3] = f_bone + weight
    out[3:] = R_SW @ bone_W[3:] + np.cross(r_tip, f_bone) + np.cross(r_cm, weight)
    return out


@njit(cache=True)
def _measure(q, bone_W, noise, scale, limit, weight_W, r_tip, r_cm) -> np.ndarray:
    """[wrench_S (6), saturated]: the static model plus noise, clipped to the ranges (a NaN
    passes through the clip unchanged and is not counted as saturation)."""
    out = np.empty(7)
    out[:6] = _static_wrench(q, bone_W, weight_W, r_tip, r_cm)
    saturated = 0.0
    for i in range(6):
        raw = out[i] + scale[i] * noise[i]
        if abs(raw) > limit[i]:
            saturated = 1.0
            raw = limit[i] if raw > 0 else -limit[i]
        out[i] = raw
    out[6] = saturated
    return out


class FtSensor(Diagram):
    """The Mini40: inputs ``bone_wrench_W`` (6) and ``q`` (6); outputs ``wrench_S`` (6) and
    ``saturated`` (1). Its noise is drawn from ``seed`` for a run of up to ``duration`` s."""

    def __init__(self, config: FtSensorConfig, seed: int, duration: float):
        super().__init__()
        builder = DiagramBuilder()
        inputs = builder.AddNamedSystem("inputs", Multiplexer([6, 6, 6]))
        transducer = builder.AddNamedSystem("transducer", FtTransducer(config))
        outputs = builder.AddNamedSystem("outputs", Demultiplexer([6, 1]))
        noise = builder.AddNamedSystem("noise", held(
            gaussian(seed, FT_NOISE, 6, config.period, duration), config.period))
        builder.Connect(noise.get_output_port(), inputs.get_input_port(2))
        builder.Connect(inputs.get_output_port(), transducer.get_input_port())
        builder.Connect(transducer.get_output_port(), outputs.get_input_port())
        builder.ExportInput(inputs.get_input_port(0), "bone_wrench_W")
        builder.ExportInput(inputs.get_input_port(1), "q")
        builder.ExportOutput(outputs.get_output_port(0), "wrench_S")
        builder.ExportOutput(outputs.get_output_port(1), "saturated")
        builder.BuildInto(self)


class TaskForceLaw(LeafSystem):
    """The computation of :class:`FtToTaskForce`: input ``u`` = [wrench_S (6), q (6)],
    output ``f_sensor_T`` (3)."""

    def __init__(self, R_TW: np.ndarray, weight_W: np.ndarray):
        super().__init__()
        self._R_TW, self._weight_W = R_TW, weight_W
        self._u = self.DeclareVectorInputPort("u", 12)
        self.DeclareVectorOutputPort("f_sensor_T", 3, self._calc, {self._u.ticket()})

    def _calc(self, context, output):
        u = self._u.Eval(context)
        output.SetFromVector(_task_force(self._R_TW, u[:6], u[6:], self._weight_W))


class FtToTaskForce(Diagram):
    """Input ports ``wrench_S`` (6), ``q`` (6). Output ``f_sensor_T`` (3, N): the bone's force on
    the drill in the robot task frame T (``X_WT``), gravity-compensated; R_WS from the
    controller's own compiled kinematics of the arm at the measured q (``ortho_drake/ur5_fk.py``,
    the DH table). The two inputs reach the Python computation as one packed port."""

    def __init__(self, X_WT: RigidTransform, gravity: float = 9.81):
        super().__init__()
        self.R_TW = X_WT.rotation().inverse().matrix()
        self.weight_W = np.array([0.0, 0.0, -gravity * ur5_model().tool_mass])
        builder = DiagramBuilder()
        inputs = builder.AddNamedSystem("inputs", Multiplexer([6, 6]))
        law = builder.AddNamedSystem("law", TaskForceLaw(self.R_TW, self.weight_W))
        builder.Connect(inputs.get_output_port(), law.get_input_port())
        builder.ExportInput(inputs.get_input_port(0), "wrench_S")
        builder.ExportInput(inputs.get_input_port(1), "q")
        builder.ExportOutput(law.get_output_port(), "f_sensor_T")
        builder.BuildInto(self)

    def force(self, wrench_S: np.ndarray, q: np.ndarray) -> np.ndarray:
        """f_T = R_TW (R_WS f_S - m_tool g_W)."""
        return _task_force(self.R_TW, np.asarray(wrench_S, float), np.asarray(q, float),
                           self.weight_W)


@njit(cache=True)
def _task_force(R_TW, wrench_S, q, weight_W) -> np.ndarray:
    return R_TW @ (sensor_rotation(q) @ wrench_S[:3] - weight_W)
