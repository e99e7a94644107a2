"""The shipped UR5 model against the published DH kinematics; IK; the servo's pieces."""

import numpy as np
import pytest
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable

from ortho_drake.config.scenario import load_scenario
from ortho_drake.models.ur5 import dh_forward, kinematic_ur5, ur5_model, ur5_urdf_text
from ortho_drake.patient.geometry import task_frame
from ortho_drake.robot.ur5_ik import (
    UnreachablePlanError,
    elbow_up,
    solve_initial_configuration,
)
from ortho_drake.systems.controller.ur5_servo import damped_pseudoinverse, rotation_error


def test_shipped_urdf_is_the_generators_output():
    assert ur5_model().path.read_text() == ur5_urdf_text()


def test_fk_equals_dh_at_100_random_configurations():
    plant = kinematic_ur5()
    ctx = plant.CreateDefaultContext()
    flange = plant.GetFrameByName(ur5_model().flange_frame)
    rng = np.random.default_rng(0)
    for _ in range(100):
        q = rng.uniform(-np.pi, np.pi, 6)
        plant.SetPositions(ctx, q)
        X = plant.CalcRelativeTransform(ctx, plant.world_frame(), flange).GetAsMatrix4()
        # The URDF base is the DH base frame and tool0 the DH flange: no fixed offsets.
        np.testing.assert_allclose(X, dh_forward(q), atol=1e-12)
        assert np.linalg.norm(X[:3, 3] - dh_forward(q)[:3, 3]) < 1e-9


def test_model_limits_and_tool_frames():
    plant = kinematic_ur5()
    names = ur5_model()
    for name in names.joint_names:
        joint = plant.GetJointByName(name)
        assert joint.velocity_upper_limits()[0] == pytest.approx(3.14)
    assert plant.GetJointActuatorByName("elbow_joint_motor").effort_limit() == 150.0
    assert plant.GetJointActuatorByName("wrist_2_joint_motor").effort_limit() == 28.0
    ctx = plant.CreateDefaultContext()
    X_ST = plant.CalcRelativeTransform(ctx, plant.GetFrameByName(names.sensor_frame),
                                       plant.GetFrameByName(names.tip_frame))
    np.testing.assert_allclose(X_ST.rotation().matrix(), np.eye(3), atol=1e-12)
    assert X_ST.translation()[2] == pytest.approx(0.21)  # drill body + bit, along S's z


def test_jacobian_matches_finite_differences():
    plant = kinematic_ur5()
    ctx = plant.CreateDefaultContext()
    tip = plant.GetFrameByName(ur5_model().tip_frame)
    q = np.array([0.4, -1.2, -1.9, -1.0, 1.4, 0.3])
    plant.SetPositions(ctx, q)
    J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, tip, np.zeros(3),
                                          plant.world_frame(), plant.world_frame())
    X0 = plant.CalcRelativeTransform(ctx, plant.world_frame(), tip)
    h = 1e-6
    for i in range(6):
        plant.SetPositions(ctx, q + h * np.eye(6)[i])
        X = plant.CalcRelativeTransform(ctx, plant.world_frame(), tip)
        np.testing.assert_allclose((X.translation() - X0.translation()) / h, J[3:, i],
                                   atol=1e-5)
        np.testing.assert_allclose(rotation_error(X.rotation(), X0.rotation()) / h, J[:3, i],
                                   atol=1e-5)


def test_initial_configuration_puts_the_tip_on_the_plan_elbow_up():
    s = load_scenario()
    X_WT = task_frame(s.patient)
    q = solve_initial_configuration(X_WT, s.robot.q_nominal)
    plant = kinematic_ur5()
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, q)
    X = plant.CalcRelativeTransform(ctx, plant.world_frame(),
                                    plant.GetFrameByName(ur5_model().tip_frame))
    assert np.linalg.norm(X.translation() - X_WT.translation()) < 1e-6
    assert X.rotation().col(2) @ X_WT.rotation().col(2) == pytest.approx(1.0, abs=1e-9)
    assert elbow_up(plant, q)


def test_unreachable_plan_raises_naming_the_entry_point():
    s = load_scenario(scenario_text="{patient: {p_WV: [1.6, 0.0, 0.0]}}")
    with pytest.raises(UnreachablePlanError, match=r"entry point p_WT = \[ *1\.58"):
        solve_initial_configuration(task_frame(s.patient), s.robot.q_nominal)


def test_damped_pseudoinverse_is_exact_away_from_singularities_and_bounded_near_them():
    rng = np.random.default_rng(2)
    J = rng.normal(size=(6, 6))
    np.testing.assert_allclose(damped_pseudoinverse(J, 1e-3, 0.05) @ J, np.eye(6), atol=1e-9)
    J_sing = J.copy()
    J_sing[:, 5] = J_sing[:, 4]  # rank 5
    pinv = damped_pseudoinverse(J_sing, 0.04, 0.04)
    assert np.all(np.isfinite(pinv))
    assert np.linalg.norm(pinv, 2) <= 1 / (2 * 0.04) + 1e-9  # sigma/(sigma^2+lambda^2) max


def test_rotation_error_is_the_axis_angle_between():
    R = RollPitchYaw(0.1, -0.2, 0.3).ToRotationMatrix()
    R_d = RollPitchYaw(0.0, 0.05, 0.0).ToRotationMatrix() @ R
    e = rotation_error(R_d, R)
    np.testing.assert_allclose(e, [0.0, 0.05, 0.0], atol=1e-12)


def test_compiled_dh_kinematics_equal_the_parsed_model():
    from ortho_drake.robot.ur5_fk import sensor_rotation, tip_state

    plant = kinematic_ur5()
    ctx = plant.CreateDefaultContext()
    names = ur5_model()
    sensor, tip = plant.GetFrameByName(names.sensor_frame), plant.GetFrameByName(names.tip_frame)
    rng = np.random.default_rng(5)
    for _ in range(30):
        q, v = rng.uniform(-np.pi, np.pi, 6), rng.normal(size=6)
        plant.SetPositions(ctx, q)
        X_WTip = plant.CalcRelativeTransform(ctx, plant.world_frame(), tip)
        J = plant.CalcJacobianTranslationalVelocity(ctx, JacobianWrtVariable.kV, tip,
                                                    np.zeros(3), plant.world_frame(),
                                                    plant.world_frame())
        p, velocity, axis = tip_state(q, v)
        np.testing.assert_allclose(p, X_WTip.translation(), atol=1e-12)
        np.testing.assert_allclose(velocity, J @ v, atol=1e-12)
        np.testing.assert_allclose(axis, X_WTip.rotation().col(2), atol=1e-12)
        np.testing.assert_allclose(sensor_rotation(q), plant.CalcRelativeRotationMatrix(
            ctx, plant.world_frame(), sensor).matrix(), atol=1e-12)


def test_compiled_tip_generalized_force_is_drakes_jacobian_transpose():
    """The drill-bone wrench reaches the plant as J_tip^T F: Drake's spatial Jacobian of the
    tip frame (rows [omega; v]) transposed, applied to [torque; force]."""
    from ortho_drake.robot.ur5_fk import tip_generalized_force

    plant = kinematic_ur5()
    ctx = plant.CreateDefaultContext()
    tip = plant.GetFrameByName(ur5_model().tip_frame)
    rng = np.random.default_rng(6)
    for _ in range(30):
        q, force, torque = rng.uniform(-np.pi, np.pi, 6), rng.normal(size=3), rng.normal(size=3)
        plant.SetPositions(ctx, q)
        J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, tip, np.zeros(3),
                                              plant.world_frame(), plant.world_frame())
        np.testing.assert_allclose(tip_generalized_force(q, force, torque),
                                   J.T @ np.r_[torque, force], atol=1e-12)


def test_compiled_rotation_error_is_drakes_angle_axis_at_any_angle():
    rng = np.random.default_rng(7)
    angles = [0.0, 1e-9, 1e-4, 0.3, 2.0, np.pi - 1e-4, np.pi - 1e-8, np.pi]
    for angle in angles:
        for _ in range(5):
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            R = RollPitchYaw(*rng.uniform(-np.pi, np.pi, 3)).ToRotationMatrix()
            R_d = RotationMatrix(AngleAxis(angle, axis)) @ R
            e = rotation_error(R_d, R)
            assert np.linalg.norm(e) == pytest.approx(angle, abs=1e-7)
            if angle > 1e-6:
                # At pi the axis and its opposite are the same rotation.
                sign = np.sign(e @ axis) if angle > np.pi - 1e-6 else 1.0
                np.testing.assert_allclose(sign * e / angle, axis, atol=1e-6)


def test_servo_command_equals_eq_4_on_drakes_kinematics():
    """The compiled command against eq. 4 written with the parsed model's pose and Jacobian,
    Drake's angle-axis and numpy's SVD, at random states and targets."""
    from pydrake.math import RigidTransform

    from ortho_drake.systems.controller.ur5_servo import Ur5CartesianServo

    s = load_scenario(scenario_text="{safety: {tool_speed_limit: 10.0}}")  # eq. 4 unclipped
    config = s.robot
    servo = Ur5CartesianServo(config, s.safety)
    plant = kinematic_ur5()
    ctx = plant.CreateDefaultContext()
    tip = plant.GetFrameByName(ur5_model().tip_frame)
    rng = np.random.default_rng(8)
    for _ in range(20):
        q = np.array([0.4, -1.2, -1.9, -1.0, 1.4, 0.3]) + rng.normal(scale=0.3, size=6)
        plant.SetPositions(ctx, q)
        X = plant.CalcRelativeTransform(ctx, plant.world_frame(), tip)
        J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, tip, np.zeros(3),
                                              plant.world_frame(), plant.world_frame())
        target = RigidTransform(RollPitchYaw(*rng.normal(scale=0.05, size=3)).ToRotationMatrix()
                                @ X.rotation(), X.translation() + rng.normal(scale=0.01, size=3))
        aa = (target.rotation() @ X.rotation().inverse()).ToAngleAxis()
        twist = np.r_[config.kp_orientation * aa.axis() * aa.angle(),
                      config.kp_position * (target.translation() - X.translation())]
        s_min = np.linalg.svd(J, compute_uv=False)[-1]
        eps, lam = config.singular_threshold, config.max_damping
        lam2 = 0.0 if s_min >= eps else (1 - (s_min / eps) ** 2) * lam**2
        u = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), twist)
        peak = np.max(np.abs(u))
        expected = u * min(1.0, config.joint_velocity_limit / peak)
        command, limited = servo.command(q, target)
        np.testing.assert_allclose(command, expected, rtol=1e-8, atol=1e-12)
        assert limited == (peak > config.joint_velocity_limit)
