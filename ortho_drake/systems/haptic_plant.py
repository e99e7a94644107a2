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
from ortho_drake.systems.delta_kinematics import DeltaMechanism, solve3, times, transpose_times


class HapticPlant(LeafSystem):
    """omega.3 device dynamics with the SDK's force interface, stepped at ``time_step``.

    The state [theta, thetadot] advances by semi-implicit Euler at ``DeviceConfig.time_step``
    (1 ms, the device's servo rate); the handle position and velocity are kept in the discrete
    state too, so the outputs cost nothing to evaluate. The command read at step k is the one the
    controller produced at step k-1: the one-sample read-compute-write delay of the real loop.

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
        self._p_HTo = self.p_HTo.tolist()
        self._kin = None  # (theta, kinematics) of the last state, reused by the next step
        self._f_cmd = self.DeclareVectorInputPort("f_cmd_T", 3)
        self._f_ext = self.DeclareVectorInputPort("f_ext_T", 3)
        # State groups (each output port is one, so Drake serves the outputs without Python):
        # theta (3), thetadot (3), x_T (3), xdot_T (3), saturated (1).
        x_T0 = np.array(self.mech.forward(theta0)) - self.p_HTo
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
        """The command after the device's force ceiling (direction kept) and whether it bit."""
        norm = math.sqrt(float(f_cmd[0]) ** 2 + float(f_cmd[1]) ** 2 + float(f_cmd[2]) ** 2)
        if norm > self.config.max_force:
            return f_cmd * (self.config.max_force / norm), True
        return f_cmd, False

    def acceleration(self, theta, thetadot, p, f_dev, f_ext, kinematics=None) -> list[float]:
        """thetaddot from eq. 5 with the device's command path and the joint-limit stops;
        ``f_dev`` is the handle force command after the ceiling (``limited_command``);
        ``kinematics`` is ``mech.kinematics(theta, p)`` if already known. Plain floats: this
        runs at 1 kHz, where numpy's per-call overhead on 3-vectors dominated."""
        mech, cfg = self.mech, self.config
        kin = kinematics or mech.kinematics(theta, p)
        J = kin[0]
        xdot = times(J, thetadot)
        g = mech.gravity_torque(theta, J)
        tau = transpose_times(J, f_dev)
        tau_ext = transpose_times(J, f_ext)
        bias = mech.bias_acceleration(kin, thetadot, p, xdot)
        coriolis = transpose_times(J, bias)
        rhs = []
        for k in range(3):
            # Joint-limit stops: one-sided spring-damper beyond each limit.
            over = min(theta[k] - cfg.joint_lower, 0.0) + max(theta[k] - cfg.joint_upper, 0.0)
            stop = cfg.limit_stiffness * over + (cfg.limit_damping * thetadot[k] if over else 0.0)
            rhs.append(tau[k] + (g[k] if cfg.gravity_compensation else 0.0) + tau_ext[k]
                       - cfg.joint_damping * thetadot[k] - stop - mech.m * coriolis[k] - g[k])
        return list(solve3(mech.mass_matrix(J), rhs))

    def _step(self, context, discrete_state):
        xd = context.get_discrete_state()
        theta, thetadot = xd.get_value(0).tolist(), xd.get_value(1).tolist()
        f_cmd = self._f_cmd.Eval(context)
        f_ext = self._f_ext.Eval(context).tolist()
        if not math.isfinite(f_cmd.sum() + sum(f_ext)):
            raise ValueError(f"HapticPlant: non-finite input f_cmd_T = {f_cmd}, "
                             f"f_ext_T = {f_ext} at t = {context.get_time()}")
        p = [x + o for x, o in zip(xd.get_value(2).tolist(), self._p_HTo, strict=True)]
        key = tuple(theta)
        kin = self._kin[1] if self._kin is not None and self._kin[0] == key else None
        h = self.config.time_step
        f_dev, saturated = self.limited_command(f_cmd)
        acc = self.acceleration(theta, thetadot, p, f_dev.tolist(), f_ext, kin)
        thetadot_new = [w + h * a for w, a in zip(thetadot, acc, strict=True)]
        theta_new = [q + h * w for q, w in zip(theta, thetadot_new, strict=True)]
        p_new = self.mech.forward(theta_new)
        kin_new = self.mech.kinematics(theta_new, p_new)
        self._kin = (tuple(theta_new), kin_new)
        discrete_state.set_value(0, theta_new)
        discrete_state.set_value(1, thetadot_new)
        discrete_state.set_value(2, [x - o for x, o in zip(p_new, self._p_HTo, strict=True)])
        discrete_state.set_value(3, times(kin_new[0], thetadot_new))
        discrete_state.set_value(4, [float(saturated)])
