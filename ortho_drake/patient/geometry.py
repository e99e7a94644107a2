"""The task geometry: every frame and length the systems share, computed once per build.

Frames (docs/architecture.md has the full list):
- W, the UR5 base (the world); V, the vertebra (CT) frame; T, the robot-side task frame: origin
  at the planned entry point, +z along the planned direction into the bone, x and y completing
  it deterministically (``patient/plan.py``).
- R, the room (the headset's world); H, the haptic device base (+z down); T_h, the haptic task
  frame: the axes of H, origin at the handle's home ``device.p_HTo``, which the affine map
  (eq. 3) takes to the entry point. The AR scene is registered to T_h.

The plan is the pilot hole: from the entry point ``plan_length`` = ``protocol.target_depth``
along +z of T (the bone goes on beyond it: the far cortex lies past the hole's bottom).

``TaskGeometry`` also holds the UR5's initial configuration q0 (drill tip at the entry point,
axis on the plan, elbow up, by inverse kinematics) and the drill's rotation there, whose roll
about the axis the servo keeps. On hardware the arm is brought to q0 before a trial.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import trimesh
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix

from ortho_drake.config.scenario import PatientConfig, Scenario
from ortho_drake.patient.patient import surface_V
from ortho_drake.patient.plan import plan_rotation
from ortho_drake.patient.registration import register_fiducials
from ortho_drake.robot.ur5_ik import solve_initial_configuration, tip_rotation


def vertebra_pose(patient: PatientConfig) -> RigidTransform:
    """X_WV from the scenario: the fiducials' registration if given, else p_WV and rpy_WV."""
    if patient.fiducials_V:
        return register_fiducials(patient.to_V(patient.fiducials_V), patient.fiducials_W).X_WV
    return RigidTransform(RollPitchYaw(patient.rpy_WV), np.asarray(patient.p_WV, dtype=float))


def plan_frame(patient: PatientConfig) -> RigidTransform:
    """X_VT: the task frame (entry point, +z along the plan) in the vertebra frame."""
    return RigidTransform(plan_rotation(patient.to_V(patient.d_V)),
                          np.asarray(patient.to_V(patient.p_VE), dtype=float))


def task_frame(patient: PatientConfig) -> RigidTransform:
    """X_WT: the robot-side task frame (entry point, +z along the plan) in the robot base."""
    return vertebra_pose(patient) @ plan_frame(patient)


def haptic_task_frame(scenario: Scenario) -> tuple[RigidTransform, RigidTransform]:
    """X_RH and X_RTh: the haptic device base and its task frame (H's axes, origin at the
    handle's home ``device.p_HTo``) in the room."""
    X_RH = RigidTransform(RollPitchYaw(scenario.scene.rpy_RH),
                          np.asarray(scenario.scene.p_RH, dtype=float))
    return X_RH, X_RH @ RigidTransform(np.asarray(scenario.device.p_HTo, dtype=float))


@dc.dataclass(frozen=True, eq=False)
class TaskGeometry:
    """Frames and lengths of one trial (see the module docstring)."""

    X_WT: RigidTransform
    k_scale: float            # AR scale: handle motion / drill motion (eq. 3)
    plan_length: float        # m: depth of the planned hole along +z of T
    X_RH: RigidTransform      # haptic device base in the room
    X_RTh: RigidTransform     # haptic task frame (handle home, AR scene) in the room
    q0: np.ndarray            # rad: the UR5's initial configuration
    R_WD0: RotationMatrix     # the drill tip's rotation at q0 (axis on the plan)
    X_VT: RigidTransform = RigidTransform()  # the task frame in the vertebra (CT) frame
    surface_V: trimesh.Trimesh | None = None  # the CT's bone surface in V, if a CT is given

    @property
    def z_stop(self) -> float:
        """Handle depth of the plan's bottom (m, along +z of T_h): k_scale * plan_length."""
        return self.k_scale * self.plan_length

    def p_WD(self, x_Th) -> np.ndarray:
        """Eq. 3: the drill-tip target in W for a handle position x_Th in T_h."""
        return self.X_WT @ (np.asarray(x_Th, dtype=float) / self.k_scale)


def task_geometry(scenario: Scenario) -> TaskGeometry:
    """The scenario's geometry; solves the UR5's initial inverse kinematics (raises
    ``UnreachablePlanError`` naming the entry point when it has no elbow-up solution)."""
    p = scenario.patient
    X_WT, X_VT = task_frame(p), plan_frame(p)
    q0 = solve_initial_configuration(X_WT, scenario.robot.q_nominal)
    X_RH, X_RTh = haptic_task_frame(scenario)
    return TaskGeometry(
        X_WT=X_WT, k_scale=scenario.map.k_scale, plan_length=scenario.protocol.target_depth,
        X_RH=X_RH, X_RTh=X_RTh,
        q0=q0, R_WD0=tip_rotation(q0), X_VT=X_VT, surface_V=surface_V(p))
