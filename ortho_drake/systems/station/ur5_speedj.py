"""The speedj reference of the simulated UR5's control box (the station's ``ur5`` device).

The real CB3 controller takes joint velocity commands (speedj) and tracks them. The station
emulates it (``station.add_ur5_hardware``): the commanded velocity, ramped at the speedj
acceleration, is integrated to a desired position (``SpeedjIntegrator``, here), which the
discrete inverse-dynamics PID of ``systems/station/ur5_joint_controller.py`` tracks,
tau = M(q)(a_d + Kp (q_d - q) + Ki z + Kd (v_d - v)) + C(q, v) v - tau_g(q), z the discrete
integral of q_d - q, with Kp = 3 omega^2, Ki = omega^3, Kd = 3 omega
(``RobotConfig.tracking_bandwidth``): a triple closed-loop pole at -omega per joint, and no
steady error under the drilling load. Torques are clipped to the UR5's effort limits
(150 N*m, 28 N*m) by a Saturation block.

The ramp runs in Drake's C++: ``speedj_update`` writes it once, evaluated on floats (the
reference) or on ``pydrake.symbolic`` expressions, from which ``SpeedjIntegrator`` builds a
discrete ``SymbolicVectorSystem``.
"""

from __future__ import annotations

from functools import reduce

import numpy as np
from pydrake import symbolic as sym
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, SymbolicVectorSystem


def speedj_update(q, v, v_cmd, period: float, dv_max: float, maximum=max, where=None) -> list:
    """The next [q (6), v_des (6), a_des (6)] (q: q_des, or its offset from a fixed q0):
    v_des moves toward v_cmd by at most dv_max per period (all joints scaled together, so the
    direction of the change is kept), q integrates it. Floats, or symbolic expressions with
    ``maximum`` = ``symbolic.max`` and ``where`` = ``symbolic.if_then_else``."""
    dv = [c - vi for c, vi in zip(v_cmd, v, strict=True)]
    peak = reduce(maximum, [abs(d) for d in dv])
    if where is None:
        scale = dv_max / peak if peak > dv_max else 1.0
    else:
        scale = where(peak > dv_max, dv_max / peak, 1.0)
    dv = [d * scale for d in dv]
    v_new = [vi + d for vi, d in zip(v, dv, strict=True)]
    q_new = [qi + period * vi for qi, vi in zip(q, v_new, strict=True)]
    return q_new + v_new + [d / period for d in dv]


class SpeedjIntegrator(Diagram):
    """Turns the speedj command into the reference of the joint controller.

    Like ``speedj(qd, a, t)`` on the CB3, the desired joint velocity v_des moves toward the
    command at most at ``acceleration`` rad/s^2 (the change of all joints is scaled together, so
    its direction is kept), and q_des integrates it. Input ``v_cmd`` (6, rad/s). Outputs
    ``x_des`` (12): [q_des, v_des], and ``a_des`` (6, rad/s^2), the ramp's acceleration, which
    the controller feeds forward; q_des starts at q0.
    """

    def __init__(self, q0: np.ndarray, period: float, acceleration: float):
        super().__init__()
        self.period = period
        self.dv_max = acceleration * period
        q0 = np.asarray(q0, dtype=float)
        # The state is [q_des - q0, v_des, a_des], so Drake's zero initial state starts at q0.
        state = sym.MakeVectorContinuousVariable(18, "s")
        v_cmd = sym.MakeVectorContinuousVariable(6, "v_cmd")
        update = speedj_update(state[:6], state[6:12], v_cmd, period, self.dv_max,
                               maximum=sym.max, where=sym.if_then_else)
        output = [q0[i] + state[i] for i in range(6)] + list(state[6:])
        builder = DiagramBuilder()
        ramp = builder.AddNamedSystem("ramp", SymbolicVectorSystem(
            state=state, input=v_cmd, dynamics=update, output=output, time_period=period))
        split = builder.AddNamedSystem("split", Demultiplexer([12, 6]))
        builder.Connect(ramp.get_output_port(), split.get_input_port())
        builder.ExportInput(ramp.get_input_port(), "v_cmd")
        builder.ExportOutput(split.get_output_port(0), "x_des")
        builder.ExportOutput(split.get_output_port(1), "a_des")
        builder.BuildInto(self)
        self.set_name("ur5_speedj")
