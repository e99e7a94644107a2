"""The drill-bone interaction along the planned path.

The bone is a stack of layers along the robot-side task frame's z (entry cortical shell,
cancellous core, far cortex; ``PatientConfig.layers``). Every ``period`` the system reads the
arm's joint state, takes the drill tip's pose and velocity from the compiled kinematics of the
arm (``ortho_drake/ur5_fk.py``, the DH table the shipped model is built from), and computes,
at the tip:

- Axial thrust. Uncut bone is a wall at the cutting front (the deepest point cut so far): the
  bit pressing into it by e > 0 meets the contact force F = k_c e + c_c edot (>= 0), and the
  front advances (the bone is cut) at the feed rate the thrust-feed power law gives for that
  force, f = (F / (C rho^b))^(1/a), i.e. F = C f^a rho^b (Jacobs 1976; the form used by haptic
  drilling simulators; linear below ``thrust_f0`` where the power law's slope is unbounded),
  rho the density of the layer at the front. In steady drilling F is the power law at the
  robot's feed; a stalled drill presses with whatever the robot pushes; there is no thrust
  while the drill backs off, inside the hole already cut, or past the last layer (breakthrough).
  (A thrust computed from the measured feed instead makes the position-controlled arm stick
  and slip: at zero feed the bone would offer no resistance.)
- Lateral support inside the bone: a spring -k_lat e_xy toward the planned axis (e_xy the tip's
  lateral offset) and a restoring moment k_tilt (a x z_T) on the drill axis a, both ramped in
  over the first ``engage_depth`` of the hole.

The wrench is applied to the drill body at the tip through the plant's applied-spatial-force
input; the F/T sensor sees it through the weld's reaction.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem

from ortho_drake.scenario import PatientConfig
from ortho_drake.ur5_fk import tip_state


def _dot(a, b) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def thrust_steady(patient: PatientConfig, feed_mm_s: float, density: float) -> float:
    """F_ss = C f^a rho^b (N), linear below f0, zero for f <= 0 or rho = 0."""
    if feed_mm_s <= 0.0 or density <= 0.0:
        return 0.0
    f0, a = patient.thrust_f0, patient.thrust_a
    g = feed_mm_s**a if feed_mm_s >= f0 else f0**a * feed_mm_s / f0
    return patient.thrust_C * g * density**patient.thrust_b


def feed_for_thrust(patient: PatientConfig, thrust: float, density: float) -> float:
    """The inverse of :func:`thrust_steady`: feed (mm/s) at which the bone yields to a thrust."""
    if thrust <= 0.0 or density <= 0.0:
        return 0.0
    scale = patient.thrust_C * density**patient.thrust_b
    f0, a = patient.thrust_f0, patient.thrust_a
    at_f0 = scale * f0**a
    return f0 * thrust / at_f0 if thrust < at_f0 else (thrust / scale) ** (1.0 / a)


def layer_at(patient: PatientConfig, depth: float) -> int:
    """Index of the layer at a depth along the plan; -1 before the entry or past the bone."""
    if depth < 0.0:
        return -1
    top = 0.0
    for i, layer in enumerate(patient.layers):
        top += layer.thickness
        if depth < top:
            return i
    return -1


class DrillBoneForce(LeafSystem):
    """Input ports: ``q`` (6, rad) and ``v`` (6, rad/s), the arm's state (the tip's pose and
    velocity come from the compiled DH kinematics, ``ortho_drake/ur5_fk.py``). Output ports:
    ``applied_spatial_force`` (to the plant, on the drill body), ``thrust`` (1, N), ``depth``
    (1, m, tip depth along the plan), ``front`` (1, m, deepest cut), ``layer`` (1, index, -1
    outside), ``lateral_offset`` (1, m, tip distance from the planned axis), ``p_tip_T`` (3, m,
    the tip in the task frame).
    """

    _STATE = ("front", "thrust", "fx", "fy", "fz", "tx", "ty", "tz", "depth", "layer", "lateral",
              "feed", "px", "py", "pz")

    def __init__(self, patient: PatientConfig, X_WT: RigidTransform, drill_body_index,
                 p_BTip: np.ndarray, period: float):
        """``X_WT``: the task frame (the plan); the force acts on the body ``drill_body_index``
        at ``p_BTip`` (the tip in the body frame)."""
        super().__init__()
        self.patient = patient
        self.body_index = drill_body_index
        self.p_BTip = np.asarray(p_BTip, dtype=float)
        self.X_WT = X_WT
        X_TW = X_WT.inverse()
        self._R_TW, self._p_TWo = X_TW.rotation().matrix(), X_TW.translation()
        self._R_WT = self.X_WT.rotation().matrix().tolist()
        self.period = period
        self._q = self.DeclareVectorInputPort("q", 6)
        self._v = self.DeclareVectorInputPort("v", 6)
        self._state = self.DeclareDiscreteState(len(self._STATE))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareAbstractOutputPort(
            "applied_spatial_force", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]),
            self._calc_force, {self.xd_ticket()})
        for name in ("thrust", "depth", "front", "layer", "lateral"):
            i = self._STATE.index(name)
            self.DeclareVectorOutputPort(
                "lateral_offset" if name == "lateral" else name, 1,
                lambda c, o, i=i: o.SetAtIndex(0, c.get_discrete_state(self._state).value()[i]),
                {self.xd_ticket()})
        self.DeclareVectorOutputPort("p_tip_T", 3, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._state).value()[12:15]), {self.xd_ticket()})
        self.DeclareVectorOutputPort("wrench_W", 6, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._state).value()[2:8]), {self.xd_ticket()})

    def tip_in_task_frame(self, q: np.ndarray, v: np.ndarray) -> tuple[list, list, list]:
        """Tip position and velocity in T, and the drill axis in T, at the arm state (q, v)."""
        p_W, v_W, z_W = tip_state(q, v)
        R = self._R_TW
        return ((R @ p_W + self._p_TWo).tolist(), (R @ v_W).tolist(), (R @ z_W).tolist())

    def _update(self, context, discrete_state):
        p = self.patient
        front = context.get_discrete_state(self._state).value()[0]
        p_T, v_T, axis_T = self.tip_in_task_frame(self._q.Eval(context), self._v.Eval(context))
        depth = p_T[2]
        layer = layer_at(p, front)
        thrust, feed = 0.0, 0.0
        if layer >= 0 and depth > front:
            thrust = max(p.contact_stiffness * (depth - front) + p.contact_damping * v_T[2], 0.0)
            feed = feed_for_thrust(p, thrust, p.layers[layer].density)
            front = min(front + 1e-3 * feed * self.period, depth)
        elif depth > front and front >= 0.0:
            front = depth  # past the bone: nothing to cut
        engaged = min(depth / p.engage_depth, 1.0) if depth > 0.0 else 0.0
        k_lat, k_tilt = p.lateral_stiffness * engaged, p.tilt_stiffness * engaged
        f_T = (-k_lat * p_T[0], -k_lat * p_T[1], -thrust)
        # k_tilt (a x z_hat) turns the axis a back toward the plan.
        tau_T = (k_tilt * axis_T[1], -k_tilt * axis_T[0], 0.0)
        R = self._R_WT
        discrete_state.set_value(self._state, [
            front, thrust, *(_dot(R[i], f_T) for i in range(3)),
            *(_dot(R[i], tau_T) for i in range(3)),
            depth, float(layer), math.hypot(p_T[0], p_T[1]), feed, *p_T])

    def _calc_force(self, context, output):
        s = context.get_discrete_state(self._state).value()
        force = ExternallyAppliedSpatialForce()
        force.body_index = self.body_index
        force.p_BoBq_B = self.p_BTip
        force.F_Bq_W = SpatialForce(s[5:8], s[2:5])
        output.set_value([force])
