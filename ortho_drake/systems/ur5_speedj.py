"""The speedj reference of the simulated UR5's control box (the station's ``ur5`` device).

The real CB3 controller takes joint velocity commands (speedj) and tracks them. The station
emulates it (``station.add_ur5_hardware``): the commanded velocity, ramped at the speedj
acceleration, is integrated to a desired position (``SpeedjIntegrator``, here), which the
discrete inverse-dynamics PID of ``systems/ur5_joint_controller.py`` tracks,
tau = M(q)(a_d + Kp (q_d - q) + Ki z + Kd (v_d - v)) + C(q, v) v - tau_g(q), z the discrete
integral of q_d - q, with Kp = 3 omega^2, Ki = omega^3, Kd = 3 omega
(``RobotConfig.tracking_bandwidth``): a triple closed-loop pole at -omega per joint, and no
steady error under the drilling load. Torques are clipped to the UR5's effort limits
(150 N*m, 28 N*m) by a Saturation block.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem


class SpeedjIntegrator(LeafSystem):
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
        self._v = self.DeclareVectorInputPort("v_cmd", 6)
        # State groups x_des = [q_des, v_des] (12) and a_des (6), served as the outputs.
        self._x_des = self.DeclareDiscreteState(np.concatenate([np.asarray(q0, float),
                                                                np.zeros(6)]))
        self._a_des = self.DeclareDiscreteState(6)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("x_des", self._x_des)
        self.DeclareStateOutputPort("a_des", self._a_des)

    def _update(self, context, discrete_state):
        # Plain floats: this runs at 1 kHz, where numpy's per-call overhead dominated.
        x = context.get_discrete_state(self._x_des).value().tolist()
        dv = [c - v for c, v in zip(self._v.Eval(context).tolist(), x[6:], strict=True)]
        peak = max(abs(d) for d in dv)
        if peak > self.dv_max:
            dv = [d * (self.dv_max / peak) for d in dv]
        v = [vi + d for vi, d in zip(x[6:], dv, strict=True)]
        h = self.period
        q = [qi + h * vi for qi, vi in zip(x[:6], v, strict=True)]
        discrete_state.set_value(self._x_des, q + v)
        discrete_state.set_value(self._a_des, [d / h for d in dv])
