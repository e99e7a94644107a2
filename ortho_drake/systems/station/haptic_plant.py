"""The simulated Force Dimension omega.3 (paper eq. 5): the delta's dynamics behind the SDK's
force interface, as the station's ``omega`` device.

Mechanism, frames and dynamics: ``robot/delta_kinematics.py``. The task frame T (of the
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
from numba import njit
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer, Multiplexer

from ortho_drake.config.scenario import DeviceConfig
from ortho_drake.robot.delta_kinematics import DeltaMechanism, limit_force, step

# The device state, one discrete group: theta (3), thetadot (3), x_Th (3), xdot_Th (3),
# saturated (1). One group read and written once a step, split by a C++ Demultiplexer, so no
# output of the device costs a call into Python.
STATE_SIZES = (3, 3, 3, 3, 1)
STATE_NAMES = ("theta", "thetadot", "x_Th", "xdot_Th", "force_saturated")


class DeltaDynamics(LeafSystem):
    """The device step of :class:`HapticPlant`: input ``u`` = [f_cmd_Th (3), f_ext_Th (3)],
    state output ``state`` = [theta, thetadot, x_Th, xdot_Th, saturated] (13)."""

    def __init__(self, config: DeviceConfig, mech: DeltaMechanism, x0_T: np.ndarray):
        super().__init__()
        self.p_HTo = np.array(config.p_HTo, dtype=float)
        theta0 = mech.inverse(self.p_HTo + x0_T)
        _check_limits(config, theta0, "initial handle position")
        self._parameters = mech.step_parameters()
        self._u = self.DeclareVectorInputPort("u", 6)
        x_T0 = mech.forward(theta0) - self.p_HTo
        group = self.DeclareDiscreteState(np.r_[theta0, np.zeros(3), x_T0, np.zeros(4)])
        self.DeclarePeriodicDiscreteUpdateEvent(config.time_step, 0.0, self._step)
        self.DeclareStateOutputPort("state", group)

    def _step(self, context, discrete_state):
        u = self._u.Eval(context)
        out = _packed_step(context.get_discrete_state_vector().value(), u, self._parameters,
                           self.p_HTo)
        if out.size == 0:
            raise ValueError(f"HapticPlant: non-finite input f_cmd_Th = {u[:3]}, "
                             f"f_ext_Th = {u[3:]} at t = {context.get_time()}")
        discrete_state.get_mutable_vector().SetFromVector(out)


@njit(cache=True)
def _packed_step(s, u, parameters, p_HTo):
    """``delta_kinematics.step`` from and to the packed state, with u = [f_cmd, f_ext]; an
    empty array if u is not finite (the check compiled too: a numpy call per tick costs more
    than the step)."""
    for i in range(6):
        if not math.isfinite(u[i]):
            return np.empty(0)
    theta, thetadot, p, xdot, saturated = step(s[:3], s[3:6], u[:3], u[3:], parameters)
    out = np.empty(13)
    out[:3], out[3:6], out[6:9], out[9:12] = theta, thetadot, p - p_HTo, xdot
    out[12] = 1.0 if saturated else 0.0
    return out


def _check_limits(config: DeviceConfig, theta: np.ndarray, what: str) -> None:
    if np.any(theta < config.joint_lower) or np.any(theta > config.joint_upper):
        raise ValueError(
            f"{what}: joint angles {np.degrees(theta).round(2)} deg outside the limits "
            f"[{math.degrees(config.joint_lower):.1f}, "
            f"{math.degrees(config.joint_upper):.1f}] deg")


class HapticPlant(Diagram):
    """omega.3 device dynamics with the SDK's force interface, stepped at ``time_step``.

    The state [theta, thetadot] advances by semi-implicit Euler at ``DeviceConfig.time_step``
    (1 ms, the device's servo rate) in one compiled call (``delta_kinematics.step``) of the
    leaf ``DeltaDynamics``; the handle position and velocity are kept in the state too, so
    the outputs cost nothing to evaluate. The command read at step k is the one the controller
    produced at step k-1: the one-sample read-compute-write delay of the real loop.

    Input ports:
      - ``f_cmd_Th`` (3): handle force command in T, N (as ``dhdSetForce``).
      - ``f_ext_Th`` (3): force of the hand on the handle in T, N.
    Output ports:
      - ``x_Th`` (3): handle position in T, m.   - ``xdot_Th`` (3): handle velocity in T, m/s.
      - ``theta`` (3): joint angles, rad.        - ``thetadot`` (3): joint rates, rad/s.
      - ``force_saturated`` (1): 1 while the command norm exceeds ``max_force`` and is scaled
        down to it, else 0.

    A non-finite command or hand force raises (a simulation cannot continue from it); the
    controller upstream already zeroes its own output on bad input.
    """

    def __init__(self, config: DeviceConfig, x0_T: np.ndarray | None = None):
        super().__init__()
        self.config = config
        self.mech = DeltaMechanism(config)
        x0 = np.zeros(3) if x0_T is None else np.asarray(x0_T, dtype=float)
        builder = DiagramBuilder()
        inputs = builder.AddNamedSystem("inputs", Multiplexer([3, 3]))
        self.dynamics = builder.AddNamedSystem("dynamics", DeltaDynamics(config, self.mech, x0))
        outputs = builder.AddNamedSystem("outputs", Demultiplexer(list(STATE_SIZES)))
        builder.Connect(inputs.get_output_port(), self.dynamics.get_input_port())
        builder.Connect(self.dynamics.get_output_port(), outputs.get_input_port())
        builder.ExportInput(inputs.get_input_port(0), "f_cmd_Th")
        builder.ExportInput(inputs.get_input_port(1), "f_ext_Th")
        for i, name in enumerate(STATE_NAMES):
            builder.ExportOutput(outputs.get_output_port(i), name)
        builder.BuildInto(self)

    def limited_command(self, f_cmd: np.ndarray) -> tuple[np.ndarray, bool]:
        """The command after the device's force ceiling (direction kept) and whether it bit:
        ``delta_kinematics.limit_force``, the rule each step applies."""
        return limit_force(np.asarray(f_cmd, dtype=float), self.config.max_force)
