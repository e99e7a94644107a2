"""The shared interaction controller on the haptic device (paper eqs. 6-9).

The paper's control law (eq. 9) is

    u_haptic = J^T(theta) (K(w)(x_d - x) - D xdot + f_fdbk) + g(theta),
    K(w) = diag(k_x, k_y, w k_z,max),                       (stiffness, Sec. III.C.2)
    x_d  = diag(0, 0, 1)(v_drill K(1)^-1 D z_hat + x),      (eq. 8)
    f_fdbk = (1 - 0.5 w) f_sensor.

This system computes the bracket, a Cartesian force on the handle in the task frame T; the
device (HapticPlant, like the omega.3 SDK's ``dhdSetForce``) applies J^T and adds g(theta).

The additional drilling force (docs/drilling_force.md derives it). Along the axis, with the
hand force f_h and the sensed thrust f_s (negative: bone pushes the drill back), eq. 9 gives

    D_z zdot = w D_z v_drill + (1 - 0.5 w) f_s + f_h,

so at w = 1 with no hand force the handle moves at v_drill + 0.5 f_s / D_z, which is negative
for any thrust above D_z v_drill / 0.5 = 0.1 N: taken literally the robot cannot drill. The
paper's Fig. 7 caption says the robot drills "by applying an additional drilling force". We add

    f_add = -g w f_fdbk,z z_hat     (g = HapticControllerConfig.drilling_force_gain, default 1),

which cancels the share w g of the axial feedback, so

    zdot = w v_drill + (1 - g w)(1 - 0.5 w) f_s / D_z + f_h / D_z.

At w = 1, g = 1 the handle moves at exactly v_drill whatever the thrust, with no hand force
(the paper: "the automatic controller provided almost all the required drilling force"); at
w = 0 the hand must supply the thrust itself ("the drilling force and the force exerted by the
surgeon were almost identical"); lateral feedback and stiffness are untouched at every w.

Feedback filter: f_sensor passes a first-order low-pass (``feedback_filter_time``, 50 ms by
default) before it enters the law. Bone thrust rises steeply with the feed rate, so the force
fed back to a lightly damped handle through the robot's servo lag is a high-gain loop that
limit-cycles (stick-slip) without it; real F/T feedback is filtered for the same reason.

Bad input: a non-finite value on any input (a sensor glitch, a dropped packet), or ``w``
outside [0, 1] (a wiring error), makes the controller command zero force for that period and
raise ``fault`` = 1 on its output, so the device goes passive instead of pushing on garbage
(the filter keeps its last good value); it recovers at the next good sample.

The law runs in Drake's C++: it is written once, in :func:`shared_impedance_force`, which
evaluates on floats (the reference, for tests and for anyone reading the equations) and on
``pydrake.symbolic`` expressions, from which ``SharedImpedanceController`` builds a discrete
``SymbolicVectorSystem``.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake import symbolic as sym
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, Multiplexer, SymbolicVectorSystem

from ortho_drake.config.scenario import HapticControllerConfig


def shared_impedance_force(config: HapticControllerConfig, w, x, xdot, f_sensor,
                           z_stop: float = math.inf, minimum=min) -> tuple[list, list]:
    """The handle force of eq. 9 (without J^T and g) and the additional drilling force in it,
    as 3-lists; the arguments are floats or symbolic expressions (then ``minimum`` is
    ``pydrake.symbolic.min``).

    ``z_stop`` is the handle depth of the planned hole's bottom: the robot's drive ends there
    (x_d,z is capped at z_stop, so at w > 0 the handle settles on it, 1 s time constant at
    w = 1); the surgeon's own motion (w = 0) is not limited by it.
    """
    D = config.D
    K = (config.k_x, config.k_y, w * config.k_z_max)
    x_d = (0.0, 0.0, minimum(config.v_drill * D[2] / config.k_z_max + x[2], z_stop))
    reduction = 1.0 - config.feedback_reduction * w
    f_add_z = -config.drilling_force_gain * w * reduction * f_sensor[2]
    f = [K[i] * (x_d[i] - x[i]) - D[i] * xdot[i] + reduction * f_sensor[i] for i in range(3)]
    f[2] += f_add_z
    return f, [0.0, 0.0, f_add_z]


def feedback_filter_gain(config: HapticControllerConfig) -> float:
    """alpha of the first-order low-pass f <- f + alpha (f_sensor - f) per period."""
    tau = config.feedback_filter_time
    return 1.0 if tau == 0.0 else min(config.period / tau, 1.0)


def _law(config: HapticControllerConfig, z_stop: float) -> SymbolicVectorSystem:
    """State [f_cmd (3), f_add (3), fault (1), f_filt (3)], input [w, f_sensor (3), x (3),
    xdot (3)], one update per period, output the first seven states."""
    state = sym.MakeVectorContinuousVariable(10, "s")
    u = sym.MakeVectorContinuousVariable(10, "u")
    w, f_sensor, x, xdot = u[0], u[1:4], u[4:7], u[7:10]
    alpha = feedback_filter_gain(config)
    f_filt = [state[7 + i] + alpha * (f_sensor[i] - state[7 + i]) for i in range(3)]
    f, f_add = shared_impedance_force(config, w, x, xdot, f_filt, z_stop, minimum=sym.min)
    # Every input finite (NaN and infinities fail the comparison) and w in [0, 1].
    good = sym.logical_and(*[abs(u[i]) < math.inf for i in range(10)], w >= 0.0, w <= 1.0)
    kept = [state[7 + i] for i in range(3)]
    update = [sym.if_then_else(good, value, fallback) for value, fallback in zip(
        [*f, *f_add, 0.0, *f_filt], [0.0] * 6 + [1.0] + kept, strict=True)]
    return SymbolicVectorSystem(state=state, input=u, dynamics=update, output=state[:7],
                                time_period=config.period)


class SharedImpedanceController(Diagram):
    """Discrete (``config.period``, 1 kHz by default) shared impedance law, eq. 9, in C++.

    ``z_stop`` (m, handle depth of the hole's bottom, k_scale * target depth): where the
    robot's drive stops (see :func:`shared_impedance_force`).

    Input ports: ``w`` (1, allocation weight in [0, 1]), ``f_sensor_T`` (3, drilling force felt
    at the F/T sensor, in T, N), ``x_Th`` (3, m) and ``xdot_Th`` (3, m/s) of the handle.
    Output ports: ``f_cmd_Th`` (3, N) the handle force command, held between samples;
    ``f_add_Th`` (3, N) the additional drilling force inside it; ``fault`` (1) 1 while the last
    sample had a bad input.
    """

    def __init__(self, config: HapticControllerConfig, z_stop: float = math.inf):
        super().__init__()
        self.config = config
        self.z_stop = z_stop
        builder = DiagramBuilder()
        inputs = builder.AddNamedSystem("inputs", Multiplexer([1, 3, 3, 3]))
        law = builder.AddNamedSystem("law", _law(config, z_stop))
        outputs = builder.AddNamedSystem("outputs", Demultiplexer([3, 3, 1]))
        builder.Connect(inputs.get_output_port(), law.get_input_port())
        builder.Connect(law.get_output_port(), outputs.get_input_port())
        for i, name in enumerate(("w", "f_sensor_T", "x_Th", "xdot_Th")):
            builder.ExportInput(inputs.get_input_port(i), name)
        for i, name in enumerate(("f_cmd_Th", "f_add_Th", "fault")):
            builder.ExportOutput(outputs.get_output_port(i), name)
        builder.BuildInto(self)
        self.set_name("shared_impedance")

    @staticmethod
    def reference_update(config: HapticControllerConfig, z_stop: float, state: np.ndarray,
                         u: np.ndarray) -> np.ndarray:
        """The law's update in plain Python (the same equations; for tests)."""
        w, f_sensor, x, xdot = u[0], u[1:4], u[4:7], u[7:10]
        if not (np.all(np.isfinite(u)) and 0.0 <= w <= 1.0):
            return np.r_[np.zeros(6), 1.0, state[7:10]]
        alpha = feedback_filter_gain(config)
        f_filt = [state[7 + i] + alpha * (f_sensor[i] - state[7 + i]) for i in range(3)]
        f, f_add = shared_impedance_force(config, w, x, xdot, f_filt, z_stop)
        return np.r_[f, f_add, 0.0, f_filt]
