"""The drill-bone interaction along the planned path.

The bone is a stack of layers along the robot-side task frame's z (entry cortical shell,
cancellous core, far cortex; ``PatientConfig.layers``, or with a CT its density profile along
the plan in thin layers, ``ortho_drake/patient/patient.py``). Every ``period`` the system reads the
arm's joint state, takes the drill tip's pose and velocity from the compiled kinematics of the
arm (``ortho_drake/robot/ur5_fk.py``, the DH table the shipped model is built from), and computes,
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

The wrench acts on the drill at the tip. It reaches the plant as the generalized force it
exerts on the joints, tau = J_tip(q)^T [tau_W; f_W] (the DH chain's geometric Jacobian,
``ur5_fk.tip_generalized_force``), through the plant's applied-generalized-force input: the same
dynamics as a spatial force on the drill body at the tip, with no list-valued port evaluated
from Python at 1 kHz. The F/T model reads the wrench itself (``wrench_W``).

The update is one compiled call (numba, ``_update``) behind one input (the arm's state) and one
discrete state group, split into the output ports by a C++ Demultiplexer.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer

from ortho_drake.config.scenario import BoneLayer, PatientConfig
from ortho_drake.robot.ur5_fk import tip_generalized_force, tip_state

# The one state group, in order (name, size); each is an output port of DrillBoneForce.
STATE = (("front", 1), ("thrust", 1), ("wrench_W", 6), ("depth", 1), ("layer", 1),
         ("lateral_offset", 1), ("feed", 1), ("p_tip_T", 3), ("generalized_force", 6))
# Indices into the parameter vector of ``_update``; the layers follow it (tops, densities).
(K_C, D_C, C, EXP_A, EXP_B, F0, K_LAT, K_TILT, ENGAGE, PERIOD) = range(10)


@njit(cache=True)
def _thrust_steady(feed, density, C_, a, b, f0):
    if feed <= 0.0 or density <= 0.0:
        return 0.0
    g = feed**a if feed >= f0 else f0**a * feed / f0
    return C_ * g * density**b


@njit(cache=True)
def _feed_for_thrust(thrust, density, C_, a, b, f0):
    if thrust <= 0.0 or density <= 0.0:
        return 0.0
    scale = C_ * density**b
    at_f0 = scale * f0**a
    return f0 * thrust / at_f0 if thrust < at_f0 else (thrust / scale) ** (1.0 / a)


@njit(cache=True)
def _layer_at(depth, tops):
    """Index of the layer at ``depth`` (m along the plan) for layers ending at ``tops``; -1
    before the entry or past the bone."""
    if depth < 0.0:
        return -1
    for i in range(tops.size):
        if depth < tops[i]:
            return i
    return -1


def _law(patient: PatientConfig) -> tuple[float, float, float, float]:
    return patient.thrust_C, patient.thrust_a, patient.thrust_b, patient.thrust_f0


def thrust_steady(patient: PatientConfig, feed_mm_s: float, density: float) -> float:
    """F_ss = C f^a rho^b (N), linear below f0, zero for f <= 0 or rho = 0."""
    return _thrust_steady(float(feed_mm_s), float(density), *_law(patient))


def feed_for_thrust(patient: PatientConfig, thrust: float, density: float) -> float:
    """The inverse of :func:`thrust_steady`: feed (mm/s) at which the bone yields to a thrust."""
    return _feed_for_thrust(float(thrust), float(density), *_law(patient))


def layer_tops(layers: list[BoneLayer]) -> np.ndarray:
    """The depth (m) at which each layer ends, from the entry."""
    return np.cumsum([layer.thickness for layer in layers])


@njit(cache=True)
def _update(s, x, prm, tops, densities, R_TW, p_TWo):
    """The next state (``STATE``) from the state ``s``, the arm's state x = [q, v] and the
    parameters: the module docstring's contact, cutting and lateral support."""
    p_W, v_W, z_W = tip_state(x[:6], x[6:])
    p_T = R_TW @ p_W + p_TWo
    v_T = R_TW @ v_W
    axis_T = R_TW @ z_W
    front, depth = s[0], p_T[2]
    layer = _layer_at(front, tops)
    thrust, feed = 0.0, 0.0
    if layer >= 0 and depth > front:
        thrust = max(prm[K_C] * (depth - front) + prm[D_C] * v_T[2], 0.0)
        feed = _feed_for_thrust(thrust, densities[layer], prm[C], prm[EXP_A], prm[EXP_B],
                                prm[F0])
        front = min(front + 1e-3 * feed * prm[PERIOD], depth)
    elif depth > front and front >= 0.0:
        front = depth  # past the bone: nothing to cut
    engaged = min(depth / prm[ENGAGE], 1.0) if depth > 0.0 else 0.0
    k_lat, k_tilt = prm[K_LAT] * engaged, prm[K_TILT] * engaged
    f_T = np.array([-k_lat * p_T[0], -k_lat * p_T[1], -thrust])
    # k_tilt (a x z_hat) turns the axis a back toward the plan.
    tau_T = np.array([k_tilt * axis_T[1], -k_tilt * axis_T[0], 0.0])
    f_W, tau_W = R_TW.T @ f_T, R_TW.T @ tau_T
    out = np.empty(s.size)
    out[0], out[1] = front, thrust
    out[2:5], out[5:8] = f_W, tau_W
    out[8], out[9], out[10], out[11] = depth, float(layer), np.hypot(p_T[0], p_T[1]), feed
    out[12:15] = p_T
    out[15:21] = tip_generalized_force(x[:6], f_W, tau_W)
    return out


class DrillBoneLaw(LeafSystem):
    """The update of :class:`DrillBoneForce`: input ``x`` (12, the arm's [q, v]), state output
    ``state`` (``STATE``, 21), one compiled step every ``period``."""

    def __init__(self, patient: PatientConfig, X_WT: RigidTransform, period: float,
                 layers: list[BoneLayer] | None = None):
        super().__init__()
        X_TW = X_WT.inverse()
        self._R_TW = X_TW.rotation().matrix().copy()
        self._p_TWo = X_TW.translation().copy()
        layers = patient.layers if layers is None else layers
        self._tops = layer_tops(layers)
        self._densities = np.array([layer.density for layer in layers], dtype=float)
        prm = np.empty(10)
        prm[[K_C, D_C, C, EXP_A, EXP_B, F0]] = (
            patient.contact_stiffness, patient.contact_damping, *_law(patient))
        prm[[K_LAT, K_TILT, ENGAGE, PERIOD]] = (patient.lateral_stiffness,
                                                patient.tilt_stiffness, patient.engage_depth,
                                                period)
        self._parameters = prm
        self._x = self.DeclareVectorInputPort("x", 12)
        group = self.DeclareDiscreteState(sum(size for _, size in STATE))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("state", group)

    def update(self, state: np.ndarray, x: np.ndarray) -> np.ndarray:
        """The next state (``STATE``) from a state and the arm's [q, v]."""
        return _update(np.asarray(state, float), np.asarray(x, float), self._parameters,
                       self._tops, self._densities, self._R_TW, self._p_TWo)

    def _update(self, context, discrete_state):
        discrete_state.get_mutable_vector().SetFromVector(self.update(
            context.get_discrete_state_vector().value(), self._x.Eval(context)))


class DrillBoneForce(Diagram):
    """Input port: ``x`` (12: the arm's joint positions, rad, and velocities, rad/s; the
    tip's pose and velocity come from the compiled DH kinematics, ``ortho_drake/robot/ur5_fk.py``).
    Output ports: ``generalized_force`` (6, N*m, to the plant's applied-generalized-force
    input), ``wrench_W`` (6: force N and torque N*m of the bone on the bit at the tip, in W),
    ``thrust`` (1, N), ``depth`` (1, m, tip depth along the plan), ``front`` (1, m, deepest
    cut), ``layer`` (1, index, -1 outside), ``lateral_offset`` (1, m, tip distance from the
    planned axis), ``feed`` (1, mm/s, the cutting speed), ``p_tip_T`` (3, m, the tip in the
    task frame ``X_WT``, the plan). All are held between updates (every ``period``).
    ``layers``: the bone along the plan (``patient.bone_layers``: a CT's profile), by default
    ``patient.layers``.
    """

    def __init__(self, patient: PatientConfig, X_WT: RigidTransform, period: float,
                 layers: list[BoneLayer] | None = None):
        super().__init__()
        self.patient = patient
        self.X_WT = X_WT
        builder = DiagramBuilder()
        self.law = builder.AddNamedSystem("law", DrillBoneLaw(patient, X_WT, period, layers))
        split = builder.AddNamedSystem("split", Demultiplexer([size for _, size in STATE]))
        builder.Connect(self.law.get_output_port(), split.get_input_port())
        builder.ExportInput(self.law.get_input_port(), "x")
        for i, (name, _) in enumerate(STATE):
            builder.ExportOutput(split.get_output_port(i), name)
        builder.BuildInto(self)
