"""The drill-bone interaction along the planned path.

The bone is a stack of layers along the robot-side task frame's z (entry cortical shell,
cancellous core, far cortex; ``PatientConfig.layers``). Every ``period`` the system reads the
drill body's pose and spatial velocity from the plant and computes, at the drill tip:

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

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem

from ortho_drake.scenario import PatientConfig
from ortho_drake.systems.affine_map import task_frame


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
    """Input ports: ``body_poses``, ``body_spatial_velocities`` (from the MultibodyPlant).
    Output ports: ``applied_spatial_force`` (to the plant), ``thrust`` (1, N), ``depth`` (1, m,
    tip depth along the plan), ``front`` (1, m, deepest cut), ``layer`` (1, index, -1 outside),
    ``lateral_offset`` (1, m, tip distance from the planned axis), ``p_tip_T`` (3, m, the tip in
    the task frame).
    """

    _STATE = ("front", "thrust", "fx", "fy", "fz", "tx", "ty", "tz", "depth", "layer", "lateral",
              "feed", "px", "py", "pz")

    def __init__(self, patient: PatientConfig, drill_body_index, p_BTip: np.ndarray,
                 period: float, poses_model: AbstractValue, velocities_model: AbstractValue):
        """``poses_model``/``velocities_model``: the plant's port values (``Allocate()``), which
        fix the C++ types of the two input ports."""
        super().__init__()
        self.patient = patient
        self.body_index = drill_body_index
        self.p_BTip = np.asarray(p_BTip, dtype=float)
        self.X_WT = task_frame(patient)
        self.X_TW = self.X_WT.inverse()
        self.R_TW = self.X_TW.rotation().matrix()
        self.R_WT = self.X_WT.rotation().matrix()
        self.p_TWo = self.X_TW.translation()
        self.period = period
        self._poses = self.DeclareAbstractInputPort("body_poses", poses_model)
        self._velocities = self.DeclareAbstractInputPort("body_spatial_velocities",
                                                         velocities_model)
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

    def tip_state(self, X_WB, V_WB) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tip position and velocity in T, and the drill axis in T."""
        M = X_WB.GetAsMatrix34()
        R_WB = M[:, :3]
        r = R_WB @ self.p_BTip
        w = V_WB.rotational()
        v_W = V_WB.translational() + np.array([w[1] * r[2] - w[2] * r[1],
                                               w[2] * r[0] - w[0] * r[2],
                                               w[0] * r[1] - w[1] * r[0]])
        return self.R_TW @ (M[:, 3] + r) + self.p_TWo, self.R_TW @ v_W, self.R_TW @ R_WB[:, 2]

    def _update(self, context, discrete_state):
        p = self.patient
        s = context.get_discrete_state(self._state).value()
        front = s[0]
        X_WB = self._poses.Eval(context)[int(self.body_index)]
        V_WB = self._velocities.Eval(context)[int(self.body_index)]
        p_T, v_T, axis_T = self.tip_state(X_WB, V_WB)
        depth = p_T[2]
        layer = layer_at(p, front)
        thrust, feed = 0.0, 0.0
        if layer >= 0 and depth > front:
            thrust = max(p.contact_stiffness * (depth - front) + p.contact_damping * v_T[2], 0.0)
            feed = feed_for_thrust(p, thrust, p.layers[layer].density)
            front = min(front + 1e-3 * feed * self.period, depth)
        elif depth > front and front >= 0.0:
            front = depth  # past the bone: nothing to cut
        engaged = float(np.clip(depth / p.engage_depth, 0.0, 1.0)) if depth > 0.0 else 0.0
        lateral = p_T[:2]
        f_T = np.array([-p.lateral_stiffness * engaged * lateral[0],
                        -p.lateral_stiffness * engaged * lateral[1], -thrust])
        # k_tilt (a x z_hat) turns the axis a back toward the plan.
        tau_T = p.tilt_stiffness * engaged * np.array([axis_T[1], -axis_T[0], 0.0])
        discrete_state.set_value(self._state, np.concatenate([
            [front, thrust], self.R_WT @ f_T, self.R_WT @ tau_T,
            [depth, float(layer), float(np.linalg.norm(lateral)), feed], p_T]))

    def _calc_force(self, context, output):
        s = context.get_discrete_state(self._state).value()
        force = ExternallyAppliedSpatialForce()
        force.body_index = self.body_index
        force.p_BoBq_B = self.p_BTip
        force.F_Bq_W = SpatialForce(s[5:8], s[2:5])
        output.set_value([force])
