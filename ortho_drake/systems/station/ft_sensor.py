"""The ATI Mini40 F/T sensor, simulated: the station's ``ft`` device.

``FtSensor`` (the station's simulated Mini40): the wrench the tool exerts on the sensor, in the
sensor frame S, as the Mini40 reports it (the order of ``lcmt_force_torque``: fx, fy, fz, tx,
ty, tz): the tool's static equilibrium with the bone's wrench on the bit and the tool's weight,

    f_S = R_SW (F_bone + m g_W),
    tau_S = R_SW tau_bone + r_tip x R_SW F_bone + r_cm x R_SW m g_W,

(r_tip, r_cm: the bit's tip and the tool's centre of mass in S; R_SW from the compiled DH
kinematics at the arm's q), turned into the sensor's mounting (``tool.rpy_FS``: the wrench
R_FS^T [f_S, tau_S] about the same point), plus the transducer's unloaded reading
(``ft_sensor.offset``) and Gaussian noise drawn from the scenario's seed
(``framework/noise.py``). This is the weld's reaction less the tool's inertial force, which here
is below 0.01 N (tool accelerations < 0.01 m/s^2), and needs no 1 kHz read of the plant's
list-valued reaction port. Past the SI-80-4 calibration range (80, 80, 240 N; 4 N*m) each
channel saturates at its range, as the real transducer does, and ``saturated`` reads 1.

The controller's side, the force in the task frame from this reading, is
``systems/controller/ft_to_task_force.py``.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer, Multiplexer

from ortho_drake.config.scenario import FtSensorConfig
from ortho_drake.framework.noise import FT_NOISE, gaussian, held
from ortho_drake.models.ur5 import TOOL_TIP_OFFSET, ur5_model
from ortho_drake.robot.ur5_fk import sensor_rotation


class FtTransducer(LeafSystem):
    """Bone wrench + arm state + unit noise -> the measured wrench and the saturation flag.

    Input ``u`` (18): [bone_wrench_W (6: force (N) and torque (N*m) of the bone on the bit,
    at the tip, in W), q (6, rad), noise (6, unit Gaussian)], one packed port (FtSensor's C++
    Multiplexer fills it). Output ``measured`` (7): [wrench_S (6), saturated (1)]. The sensor
    is mounted ``R_FS`` on the flange (default unrotated)."""

    def __init__(self, config: FtSensorConfig, R_FS: np.ndarray | None = None,
                 gravity: float = 9.81):
        super().__init__()
        self.config = config
        names = ur5_model()
        self._weight_W = np.array([0.0, 0.0, -gravity * names.tool_mass])
        self._r_tip = np.array([0.0, 0.0, TOOL_TIP_OFFSET])
        self._r_cm = np.asarray(names.p_SScm, dtype=float)
        self._R_SF = np.eye(3) if R_FS is None else np.ascontiguousarray(np.asarray(R_FS).T)
        self._offset = np.array(config.offset, dtype=float)
        self._u = self.DeclareVectorInputPort("u", 18)
        # Per channel (fx, fy, fz, tx, ty, tz): noise scale and calibration range.
        self._scale = np.array([config.force_noise] * 3 + [config.torque_noise] * 3)
        self._limit = np.array([float(r) for r in config.force_range] + [config.torque_range] * 3)
        self.DeclareVectorOutputPort("measured", 7, self._calc_measured, {self._u.ticket()})

    def wrench(self, bone_W: np.ndarray, q: np.ndarray) -> np.ndarray:
        """The noiseless wrench of the tool on the sensor (6, in S), module docstring."""
        return _mounted(self._R_SF, _static_wrench(np.asarray(q, float),
                                                   np.asarray(bone_W, float), self._weight_W,
                                                   self._r_tip, self._r_cm))

    def _calc_measured(self, context, output):
        u = self._u.Eval(context)
        output.SetFromVector(_measure(u[6:12], u[:6], u[12:], self._scale, self._limit,
                                      self._weight_W, self._r_tip, self._r_cm, self._R_SF,
                                      self._offset))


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
def _mounted(R_SF, wrench) -> np.ndarray:
    """The wrench in the mounted sensor's frame (force and torque turned by R_SF)."""
    out = np.empty(6)
    out[:3] = R_SF @ wrench[:3]
    out[3:] = R_SF @ wrench[3:]
    return out


@njit(cache=True)
def _measure(q, bone_W, noise, scale, limit, weight_W, r_tip, r_cm, R_SF,
             offset) -> np.ndarray:
    """[wrench_S (6), saturated]: the static model in the mounted frame plus the offset and
    noise, clipped to the ranges (a NaN passes through the clip unchanged and is not counted
    as saturation)."""
    out = np.empty(7)
    out[:6] = _mounted(R_SF, _static_wrench(q, bone_W, weight_W, r_tip, r_cm))
    saturated = 0.0
    for i in range(6):
        raw = out[i] + offset[i] + scale[i] * noise[i]
        if abs(raw) > limit[i]:
            saturated = 1.0
            raw = limit[i] if raw > 0 else -limit[i]
        out[i] = raw
    out[6] = saturated
    return out


class FtSensor(Diagram):
    """The Mini40: inputs ``bone_wrench_W`` (6) and ``q`` (6); outputs ``wrench_S`` (6) and
    ``saturated`` (1). Its noise is drawn from ``seed`` for a run of up to ``duration`` s; it
    is mounted ``R_FS`` on the flange."""

    def __init__(self, config: FtSensorConfig, seed: int, duration: float,
                 R_FS: np.ndarray | None = None):
        super().__init__()
        builder = DiagramBuilder()
        inputs = builder.AddNamedSystem("inputs", Multiplexer([6, 6, 6]))
        transducer = builder.AddNamedSystem("transducer", FtTransducer(config, R_FS))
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
