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

Bad input: ``w`` outside [0, 1] raises (it is a wiring error). A non-finite value on any input
(a sensor glitch, a dropped packet) makes the controller command zero force for that period
and raise ``fault`` = 1 on its output, so the device goes passive instead of pushing on
garbage; it recovers at the next finite sample.
"""

from __future__ import annotations

import math

from pydrake.systems.framework import LeafSystem

from ortho_drake.scenario import HapticControllerConfig


def shared_impedance_force(config: HapticControllerConfig, w: float, x, xdot, f_sensor,
                           z_stop: float = math.inf) -> tuple[list[float], list[float]]:
    """The handle force of eq. 9 (without J^T and g) and the additional drilling force in it,
    as 3-lists (plain floats: this runs at 1 kHz).

    ``z_stop`` is the handle depth of the planned hole's bottom: the robot's drive ends there
    (x_d,z is capped at z_stop, so at w > 0 the handle settles on it, 1 s time constant at
    w = 1); the surgeon's own motion (w = 0) is not limited by it.
    """
    D = config.D
    K = (config.k_x, config.k_y, w * config.k_z_max)
    x_d = (0.0, 0.0, min(config.v_drill * D[2] / config.k_z_max + x[2], z_stop))
    reduction = 1.0 - config.feedback_reduction * w
    f_add_z = -config.drilling_force_gain * w * reduction * f_sensor[2]
    f = [K[i] * (x_d[i] - x[i]) - D[i] * xdot[i] + reduction * f_sensor[i] for i in range(3)]
    f[2] += f_add_z
    return f, [0.0, 0.0, f_add_z]


class SharedImpedanceController(LeafSystem):
    """Discrete (``config.period``, 1 kHz by default) shared impedance law, eq. 9.

    ``z_stop`` (m, handle depth of the hole's bottom, k_scale * target depth): where the
    robot's drive stops (see :func:`shared_impedance_force`).

    Input ports: ``w`` (1, allocation weight in [0, 1]), ``f_sensor_T`` (3, drilling force felt
    at the F/T sensor, in T, N), ``x_T`` (3, m) and ``xdot_T`` (3, m/s) of the handle.
    Output ports: ``f_cmd_T`` (3, N) the handle force command, held between samples;
    ``f_add_T`` (3, N) the additional drilling force inside it; ``fault`` (1) 1 while the last
    sample had a non-finite input.
    """

    def __init__(self, config: HapticControllerConfig, z_stop: float = math.inf):
        super().__init__()
        self.config = config
        self.z_stop = z_stop
        self._w, self._f_sensor, self._x, self._xdot = (
            self.DeclareVectorInputPort(name, size)
            for name, size in (("w", 1), ("f_sensor_T", 3), ("x_T", 3), ("xdot_T", 3)))
        # State groups f_cmd (3), f_add (3), fault (1), filtered f_sensor (3); the first three
        # are the outputs, held between samples (a zero-order hold).
        self._groups = [self.DeclareDiscreteState(n) for n in (3, 3, 1, 3)]
        tau = config.feedback_filter_time
        self._alpha = 1.0 if tau == 0.0 else min(config.period / tau, 1.0)
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, 0.0, self._update)
        for name, group in (("f_cmd_T", 0), ("f_add_T", 1), ("fault", 2)):
            self.DeclareStateOutputPort(name, self._groups[group])

    def _update(self, context, discrete_state):
        w = float(self._w.Eval(context)[0])
        f_sensor = self._f_sensor.Eval(context).tolist()
        x = self._x.Eval(context).tolist()
        xdot = self._xdot.Eval(context).tolist()
        if not math.isfinite(w + sum(f_sensor) + sum(x) + sum(xdot)):
            for group, value in ((0, (0.0, 0.0, 0.0)), (1, (0.0, 0.0, 0.0)), (2, (1.0,))):
                discrete_state.set_value(group, value)
            return
        if not 0.0 <= w <= 1.0:
            raise ValueError(f"SharedImpedanceController: input w = {w} is outside [0, 1]")
        alpha = self._alpha
        f_filt = [f + alpha * (m - f)
                  for f, m in zip(context.get_discrete_state(3).value().tolist(), f_sensor,
                                 strict=True)]
        f, f_add = shared_impedance_force(self.config, w, x, xdot, f_filt, self.z_stop)
        for group, value in enumerate((f, f_add, (0.0,), f_filt)):
            discrete_state.set_value(group, value)
