"""The omega.3 in process through the Force Dimension SDK, behind a small device interface.

``HapticDevice`` is what the station's ``omega`` driver needs of a device: ``open``, ``read``
(handle position, m, and velocity, m/s, in the device's frame D), ``set_force`` (N in D;
returns whether the device saturated it) and ``close``. Two stand behind it:

- ``ForceDimensionDevice``: the real omega.3 through the SDK's Python bindings,
  ``forcedimension-core`` (``pip install 'ortho-drake[hardware]'``, plus the SDK's ``libdrd``
  from Force Dimension): ``dhdOpen``, ``dhdEnableForce``, ``dhdGetPosition``,
  ``dhdGetLinearVelocity``, ``dhdSetForce`` (whose return flags motor saturation), ``dhdClose``.
  The SDK applies Jᵀ and its own gravity compensation.
- ``SimulatedDeltaDevice``: the project's delta model (``robot/delta_kinematics.py``) stepped
  once per ``set_force``, as the device's 1 kHz servo loop does, reporting in D like the real
  one; it lets the driver be tested with no device.

``OmegaDriver`` is the station's ``omega`` device on a ``HapticDevice``: every ``period`` it
sends the command (the 12 N ceiling applied first, as the simulated device does; a non-finite
command is sent as zero force) and reads the handle back, in the haptic task frame T_h:
x_Th = R_HD p_D - p_HTo, xdot_Th = R_HD v_D. The device is opened when the run initializes.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
from pydrake.math import RollPitchYaw
from pydrake.systems.framework import LeafSystem

from ortho_drake.config.scenario import DeviceConfig, OmegaSdkDriver
from ortho_drake.robot.delta_kinematics import DeltaMechanism, limit_force, step

INSTALL = ("pip install 'ortho-drake[hardware]' (the forcedimension-core bindings) and install "
           "the Force Dimension SDK, whose libdrd they load")


class HardwareUnavailableError(RuntimeError):
    """A real device was asked for and cannot be reached; the message says what is missing."""


class HapticDevice(Protocol):
    def open(self) -> None: ...
    def read(self) -> tuple[np.ndarray, np.ndarray]: ...
    def set_force(self, f_D: np.ndarray) -> bool: ...
    def close(self) -> None: ...


def load_sdk():
    """forcedimension-core's ``dhd`` and ``constants`` modules; HardwareUnavailableError, saying
    what to install, if the bindings or the SDK's libdrd cannot be loaded."""
    try:  # an optional dependency (the [hardware] extra) and a vendor library
        import forcedimension_core.constants as constants
        import forcedimension_core.dhd as dhd
    except (ImportError, OSError) as e:
        raise HardwareUnavailableError(
            f"hardware.omega = !OmegaSdkDriver: the Force Dimension SDK cannot be loaded "
            f"({e}); {INSTALL}") from None
    return dhd, constants


class ForceDimensionDevice:
    """The first Force Dimension device on this computer, through forcedimension-core."""

    def __init__(self):
        dhd, constants = load_sdk()
        self._dhd, self._saturated_code, self.id = dhd, constants.MOTOR_SATURATED, -1

    def open(self) -> None:
        self.id = self._dhd.open()
        if self.id < 0:
            raise HardwareUnavailableError(f"hardware.omega = !OmegaSdkDriver: no device opened "
                                           f"({self._dhd.errorGetLastStr()})")
        self._dhd.enableForce(True, self.id)

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        p, v = [0.0] * 3, [0.0] * 3
        self._dhd.getPosition(p, self.id)
        self._dhd.getLinearVelocity(v, self.id)
        return np.array(p), np.array(v)

    def set_force(self, f_D: np.ndarray) -> bool:
        return self._dhd.setForce([float(f) for f in f_D], self.id) == self._saturated_code

    def close(self) -> None:
        if self.id >= 0:
            self._dhd.close(self.id)
            self.id = -1


class SimulatedDeltaDevice:
    """The delta model behind the device interface, in the device frame D of ``rpy_HD`` (the
    SDK's origin, the motor circle's centre, is H's). ``hand_force_H`` (N) is the hand on it."""

    def __init__(self, config: DeviceConfig, rpy_HD, x0_T=(0.0, 0.0, 0.0)):
        self.mech = DeltaMechanism(config)
        self._parameters = self.mech.step_parameters()
        self.R_HD = RollPitchYaw(rpy_HD).ToRotationMatrix().matrix()
        self.theta = self.mech.inverse(np.asarray(config.p_HTo) + np.asarray(x0_T, float))
        self.thetadot = np.zeros(3)
        self.p_H, self.v_H = self.mech.forward(self.theta), np.zeros(3)
        self.hand_force_H = np.zeros(3)

    def open(self) -> None:
        pass

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        return self.R_HD.T @ self.p_H, self.R_HD.T @ self.v_H

    def set_force(self, f_D: np.ndarray) -> bool:
        self.theta, self.thetadot, self.p_H, self.v_H, saturated = step(
            self.theta, self.thetadot, self.R_HD @ np.asarray(f_D, float), self.hand_force_H,
            self._parameters)
        return bool(saturated)

    def close(self) -> None:
        pass


def read_handle(device: HapticDevice, R_HD: np.ndarray,
                p_HTo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The handle's position and velocity in the task frame T_h (m, m/s):
    x_Th = R_HD p_D - p_HTo, xdot_Th = R_HD v_D."""
    p_D, v_D = device.read()
    return R_HD @ p_D - p_HTo, R_HD @ v_D


class OmegaDriver(LeafSystem):
    """Input ``f_cmd_Th`` (3, N). State outputs ``x_Th`` (3, m), ``xdot_Th`` (3, m/s),
    ``theta`` (3, NaN: not read from the device) and ``force_saturated`` (1)."""

    def __init__(self, device: HapticDevice, device_config: DeviceConfig,
                 config: OmegaSdkDriver):
        super().__init__()
        self.device = device
        self.max_force = device_config.max_force
        self.p_HTo = np.array(device_config.p_HTo, dtype=float)
        self.R_HD = RollPitchYaw(config.rpy_HD).ToRotationMatrix().matrix()
        self._f = self.DeclareVectorInputPort("f_cmd_Th", 3)
        groups = {name: self.DeclareDiscreteState(np.full(size, value)) for name, size, value in
                  (("x_Th", 3, math.nan), ("xdot_Th", 3, 0.0), ("theta", 3, math.nan),
                   ("force_saturated", 1, 0.0))}
        self._groups = groups
        self.DeclareInitializationDiscreteUpdateEvent(self._open)
        self.DeclarePeriodicDiscreteUpdateEvent(device_config.time_step, 0.0, self._tick)
        for name, group in groups.items():
            self.DeclareStateOutputPort(name, group)

    def _read(self, discrete_state) -> None:
        x_Th, xdot_Th = read_handle(self.device, self.R_HD, self.p_HTo)
        discrete_state.set_value(self._groups["x_Th"], x_Th)
        discrete_state.set_value(self._groups["xdot_Th"], xdot_Th)

    def _open(self, context, discrete_state):
        self.device.open()
        self._read(discrete_state)

    def _tick(self, context, discrete_state):
        f = self._f.Eval(context)
        f = f if np.all(np.isfinite(f)) else np.zeros(3)
        f, limited = limit_force(np.asarray(f, float), self.max_force)
        saturated = self.device.set_force(self.R_HD.T @ f) or limited
        discrete_state.set_value(self._groups["force_saturated"], [float(saturated)])
        self._read(discrete_state)
