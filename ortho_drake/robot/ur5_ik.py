"""The UR5's initial configuration: drill tip at the entry point, axis on the plan, elbow up.

Solved with Drake's InverseKinematics: a position constraint on ``drill_tip`` at the entry point,
an angle constraint between the drill axis and the planned direction, joint limits, and a
quadratic cost toward ``RobotConfig.q_nominal`` (an elbow-up posture), which picks the branch.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import InverseKinematics
from pydrake.multibody.plant import MultibodyPlant
from pydrake.solvers import Solve

from ortho_drake.models.ur5 import kinematic_ur5, ur5_model


class UnreachablePlanError(ValueError):
    """The planned entry pose cannot be reached by the UR5."""


def tip_rotation(q: np.ndarray) -> RotationMatrix:
    """R_WD: the rotation of the ``drill_tip`` frame at joint angles q."""
    plant = kinematic_ur5()
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    return plant.CalcRelativeRotationMatrix(ctx, plant.world_frame(),
                                            plant.GetFrameByName(ur5_model().tip_frame))


def elbow_up(plant: MultibodyPlant, q: np.ndarray) -> bool:
    """True if the elbow is above the line from shoulder to wrist (in base z)."""
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)

    def z(name):
        return plant.CalcRelativeTransform(ctx, plant.world_frame(),
                                           plant.GetFrameByName(name)).translation()

    shoulder, elbow, wrist = z("upper_arm_link"), z("forearm_link"), z("wrist_1_link")
    mid = shoulder + (wrist - shoulder) * (
        (elbow - shoulder) @ (wrist - shoulder)) / np.dot(wrist - shoulder, wrist - shoulder)
    return bool(elbow[2] > mid[2])


def solve_initial_configuration(X_WT: RigidTransform, q_nominal,
                                position_tolerance: float = 1e-9,
                                angle_tolerance: float = 1e-7) -> np.ndarray:
    """Joint angles with the drill tip at X_WT's origin and the drill axis along X_WT's z.

    Raises UnreachablePlanError (with the entry point) when the solver finds no solution or the
    solution is not elbow up.
    """
    plant = kinematic_ur5()
    names = ur5_model()
    tip = plant.GetFrameByName(names.tip_frame)
    p = X_WT.translation()
    ik = InverseKinematics(plant)
    ik.AddPositionConstraint(tip, np.zeros(3), plant.world_frame(),
                             p - position_tolerance, p + position_tolerance)
    ik.AddAngleBetweenVectorsConstraint(tip, [0.0, 0.0, 1.0], plant.world_frame(),
                                        X_WT.rotation().col(2), 0.0, angle_tolerance)
    q = ik.q()
    q0 = np.asarray(q_nominal, dtype=float)
    ik.prog().AddQuadraticErrorCost(np.eye(6), q0, q)
    ik.prog().SetInitialGuess(q, q0)
    result = Solve(ik.prog())
    if not result.is_success():
        raise UnreachablePlanError(
            f"the UR5 cannot put the drill tip at the entry point p_WT = {p.round(4)} m with "
            f"the axis {X_WT.rotation().col(2).round(3)} (solver: "
            f"{result.get_solver_id().name()}, {result.get_solution_result()})")
    q_sol = result.GetSolution(q)
    if not elbow_up(plant, q_sol):
        raise UnreachablePlanError(
            f"the only configuration found for the entry point p_WT = {p.round(4)} m is elbow "
            f"down: q = {q_sol.round(3)}")
    return q_sol
