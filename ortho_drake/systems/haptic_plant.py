"""The simulated Force Dimension omega.3 (paper eq. 5): the delta's dynamics behind the SDK's
force interface, as the station's ``omega`` device.

Mechanism, frames and dynamics: ``systems/delta_kinematics.py``. The task frame T (of the
haptic side) has the axes of the device base H and its origin at ``DeviceConfig.p_HTo``, the
handle position that corresponds to the entry point; all ports are in T.

    M(theta) thetaddot + C thetadot + g = tau_ext + tau,   tau_ext = J^T f_ext,

with joint-limit stops (unilateral spring-dampers) and viscous joint friction.

Command. As the real device's SDK (``dhdSetForce``), the plant takes a Cartesian force command
on the handle, limits its norm to the device's ceiling (12 N), maps it through J^T and adds
gravity compensation g(theta). So the paper's u = J^T(...) + g(theta) is split between the
controller (the bracket) and this device model (J^T and g), as on the hardware.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from ortho_drake.scenario import DeviceConfig
from ortho_drake.systems.delta_kinematics import DeltaMechanism, limit_force, step


class HapticPlant(LeafSystem):
    """omega.3 device dynamics with the SDK's force interface, stepped at ``time_step``.

    The state [theta, thetadot] advances by semi-implicit Euler at ``DeviceConfig.time_step``
    (1 ms, the device's servo rate) in one compiled call (``delta_kinematics.step``); the
    handle position and velocity are kept in the discrete state too, so the outputs cost
    nothing to evaluate. The command read at step k is the one the controller produced at
    step k-1: the one-sample read-compute-write delay of the real loop.

    Input ports:
      - ``f_cmd_T`` (3): handle force command in T, N (as ``dhdSetForce``).
      - ``f_ext_T`` (3): force of the hand on the handle in T, N.
    Output ports:
      - ``x_T`` (3): handle position in T, m.   - ``xdot_T`` (3): handle velocity in T, m/s.
      - ``theta`` (3): joint angles, rad.        - ``force_saturated`` (1): 1 while the command
        norm exceeds ``max_force`` and is scaled down to it, else 0.

    A non-finite command or hand force raises (a simulation cannot continue from it); the
    controller upstream already zeroes its own output on bad input.
    """

    def __init__(self, config: DeviceConfig, x0_T: np.ndarray | None = None):
        super().__init__()
        self.config = config
        self.mech = DeltaMechanism(config)
        self.p_HTo = np.array(config.p_HTo, dtype=float)
        x0 = np.zeros(3) if x0_T is None else np.asarray(x0_T, dtype=float)
        theta0 = self.mech.inverse(self.p_HTo + x0)
        self._check_limits(theta0, "initial handle position")
        self._parameters = self.mech.step_parameters()
        self._f_cmd = self.DeclareVectorInputPort("f_cmd_T", 3)
        self._f_ext = self.DeclareVectorInputPort("f_ext_T", 3)
        # State groups (each output port is one, so Drake serves the outputs without Python):
        # theta (3), thetadot (3), x_T (3), xdot_T (3), saturated (1).
        x_T0 = self.mech.forward(theta0) - self.p_HTo
        self._groups = [self.DeclareDiscreteState(v) for v in (
            theta0, np.zeros(3), x_T0, np.zeros(3), np.zeros(1))]
        self.DeclarePeriodicDiscreteUpdateEvent(config.time_step, 0.0, self._step)
        for name, group in (("theta", 0), ("x_T", 2), ("xdot_T", 3), ("force_saturated", 4)):
            self.DeclareStateOutputPort(name, self._groups[group])

    def _check_limits(self, theta, what):
        if np.any(theta < self.config.joint_lower) or np.any(theta > self.config.joint_upper):
            raise ValueError(
                f"{what}: joint angles {np.degrees(theta).round(2)} deg outside the limits "
                f"[{math.degrees(self.config.joint_lower):.1f}, "
                f"{math.degrees(self.config.joint_upper):.1f}] deg")

    def limited_command(self, f_cmd: np.ndarray) -> tuple[np.ndarray, bool]:
        """The command after the device's force ceiling (direction kept) and whether it bit:
        ``delta_kinematics.limit_force``, the rule each step applies."""
        return limit_force(np.asarray(f_cmd, dtype=float), self.config.max_force)

    def _step(self, context, discrete_state):
        xd = context.get_discrete_state()
        f_cmd = self._f_cmd.Eval(context)
        f_ext = self._f_ext.Eval(context)
        if not math.isfinite(f_cmd.sum() + f_ext.sum()):
            raise ValueError(f"HapticPlant: non-finite input f_cmd_T = {f_cmd}, "
                             f"f_ext_T = {f_ext} at t = {context.get_time()}")
        theta, thetadot, p, xdot, saturated = step(xd.get_value(0), xd.get_value(1), f_cmd,
                                                   f_ext, self._parameters)
        discrete_state.set_value(0, theta)
        discrete_state.set_value(1, thetadot)
        discrete_state.set_value(2, p - self.p_HTo)
        discrete_state.set_value(3, xdot)
        discrete_state.set_value(4, [float(saturated)])
