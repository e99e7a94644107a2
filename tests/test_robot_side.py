"""The robot side on its own: affine map, Cartesian servo on the simulated UR5, drill-bone and
F/T sensor models."""

import dataclasses

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantValueSource,
    ConstantVectorSource,
    Multiplexer,
    VectorLogSink,
)

from ortho_drake.builders.station import add_ur5_hardware
from ortho_drake.config.scenario import (
    FtSensorConfig,
    PatientConfig,
    Scenario,
    ScenarioError,
    ToolConfig,
    load_scenario,
)
from ortho_drake.config.tool import tool_parameters
from ortho_drake.models.ur5 import kinematic_ur5, ur5_model
from ortho_drake.patient.geometry import plan_frame, task_frame, task_geometry, vertebra_pose
from ortho_drake.patient.plan import plan_rotation
from ortho_drake.robot.ur5_fk import sensor_rotation
from ortho_drake.systems.controller.affine_map import HapticToRobotMap, pose_vector
from ortho_drake.systems.controller.ft_to_task_force import FtToTaskForce
from ortho_drake.systems.controller.ur5_servo import Ur5CartesianServo
from ortho_drake.systems.station.drill_bone import (
    _layer_at,
    feed_for_thrust,
    layer_tops,
    thrust_steady,
)
from ortho_drake.systems.station.ft_sensor import FtTransducer


def test_affine_map_3_mm_of_handle_is_1_mm_along_an_oblique_plan():
    patient = PatientConfig(d_V=[0.3, -0.4, -0.85], rpy_WV=[0.2, -0.1, 0.7])
    X_WT = task_frame(patient)
    axis = X_WT.rotation().col(2)
    assert np.max(np.abs(axis)) < 0.95  # not along any base axis
    # The geometry of this plan (the map needs the frames and the scale, not the arm's pose).
    geometry = dataclasses.replace(task_geometry(Scenario()), X_WT=X_WT,
                                   X_VT=plan_frame(patient), k_scale=3.0,
                                   R_WD0=X_WT.rotation())
    amap = HapticToRobotMap(geometry)
    p0 = geometry.p_WD(np.zeros(3))
    np.testing.assert_allclose(p0, X_WT.translation(), atol=1e-15)  # handle home = entry
    p1 = geometry.p_WD(np.array([0.0, 0.0, 0.003]))
    np.testing.assert_allclose(p1 - p0, 0.001 * axis, atol=1e-15)
    lateral = geometry.p_WD(np.array([0.003, 0.0, 0.0])) - p0
    assert abs(lateral @ axis) < 1e-15 and np.linalg.norm(lateral) == pytest.approx(0.001)
    # The same through the Diagram's ports (Drake's C++ AffineSystem), as eq. 3 with
    # homogeneous coordinates, at random handle positions across the device's workspace.
    ctx = amap.CreateDefaultContext()
    X_VT = RigidTransform(plan_rotation(patient.d_V), 3.0 * np.asarray(patient.p_VE))
    eq3 = vertebra_pose(patient).GetAsMatrix4() @ np.diag([1, 1, 1, 3.0]) @ X_VT.GetAsMatrix4()
    rng = np.random.default_rng(3)
    for x in rng.uniform(-0.08, 0.08, size=(50, 3)):
        amap.GetInputPort("x_Th").FixValue(ctx, x)
        h = eq3 @ np.r_[x, 1.0]
        np.testing.assert_allclose(amap.GetOutputPort("p_WD_des").Eval(ctx), h[:3] / h[3],
                                   rtol=0, atol=1e-15)
        X = amap.GetOutputPort("X_WD_des").Eval(ctx)
        np.testing.assert_array_equal(X[:9], geometry.R_WD0.matrix().ravel(order="F"))
        np.testing.assert_array_equal(X[9:], amap.GetOutputPort("p_WD_des").Eval(ctx))


def test_a_pose_vector_is_the_pose_column_by_column():
    X = RigidTransform(RollPitchYaw(0.3, -0.2, 1.1), [0.1, -0.2, 0.3])
    v = pose_vector(X)
    for j in range(3):
        np.testing.assert_array_equal(v[3 * j:3 * j + 3], X.rotation().col(j))
    np.testing.assert_array_equal(v[9:], X.translation())


def _servo_rig(scenario, X_target):
    builder = DiagramBuilder()
    ur5 = add_ur5_hardware(builder, scenario, task_geometry(scenario).q0)
    servo = builder.AddSystem(Ur5CartesianServo(scenario.robot, scenario.safety))
    target = builder.AddSystem(ConstantVectorSource(pose_vector(X_target)))
    builder.Connect(target.get_output_port(), servo.GetInputPort("X_WD_des"))
    builder.Connect(ur5.q_port, servo.GetInputPort("q"))
    builder.Connect(servo.GetOutputPort("v_cmd"), ur5.speedj.GetInputPort("v_cmd"))
    state_log = builder.AddSystem(VectorLogSink(12, 0.002))
    builder.Connect(ur5.plant.get_state_output_port(ur5.instance), state_log.get_input_port())
    cmd_log = builder.AddSystem(VectorLogSink(7, 0.002))
    mux = builder.AddSystem(Multiplexer([6, 1]))
    builder.Connect(servo.GetOutputPort("v_cmd"), mux.get_input_port(0))
    builder.Connect(servo.GetOutputPort("velocity_limited"), mux.get_input_port(1))
    builder.Connect(mux.get_output_port(), cmd_log.get_input_port())
    return builder.Build(), servo, state_log, cmd_log


def _tip_poses(q_log):
    """The tip's poses on the parsed model (the servo uses its compiled DH chain)."""
    plant = kinematic_ur5()
    ctx, tip = plant.CreateDefaultContext(), plant.GetFrameByName(ur5_model().tip_frame)
    out = []
    for q in q_log:
        plant.SetPositions(ctx, q)
        out.append(plant.CalcRelativeTransform(ctx, plant.world_frame(), tip))
    return out


# Eq. 4's own behaviour: no tool speed limit in the way (tests/test_safety.py checks it).
FAST_TOOL = "safety: {tool_speed_limit: 10.0}"


def test_servo_tracks_a_5_mm_step_along_the_axis_as_its_gain_predicts():
    s = load_scenario(scenario_text=f"{{{FAST_TOOL}}}")
    geometry = task_geometry(s)
    X_WT, R_WD0 = geometry.X_WT, geometry.R_WD0
    axis = X_WT.rotation().col(2)
    X_target = RigidTransform(R_WD0, X_WT.translation() + 0.005 * axis)
    diagram, servo, state_log, cmd_log = _servo_rig(s, X_target)
    sim = Simulator(diagram)
    sim.AdvanceTo(0.8)
    ctx = sim.get_context()
    log = state_log.FindLog(ctx)
    t, x = log.sample_times(), log.data().T
    poses = _tip_poses(x[:, :6])
    offset = np.array([X.translation() - X_WT.translation() for X in poses])
    along = offset @ axis
    lateral = np.linalg.norm(offset - np.outer(along, axis), axis=1)
    tilt = np.degrees(np.arccos(np.clip([X.rotation().col(2) @ axis for X in poses], -1, 1)))
    error = 0.005 - along
    kp = s.robot.kp_position
    # First order with time constant 1/Kp (0.1 s) plus the sampling and tracking lag (< 40 ms).
    at = lambda time: float(np.interp(time, t, error))  # noqa: E731
    assert at(1.0 / kp) > 0.005 * np.exp(-1.0) * 0.9
    assert at(1.0 / kp + 0.04) < 0.005 * np.exp(-1.0) * 1.1
    assert at(3.0 / kp + 0.04) < 0.005 * 0.06
    assert abs(error[-1]) < 5e-5
    assert np.max(lateral) < 1e-4 and np.max(tilt) < 0.5
    v = x[:, 6:]
    assert np.max(np.abs(v)) <= s.robot.joint_velocity_limit * 1.02


def test_servo_scales_commands_to_the_joint_velocity_limit_and_flags_it():
    s = load_scenario(scenario_text=f"{{robot: {{joint_velocity_limit: 0.05}}, {FAST_TOOL}}}")
    geometry = task_geometry(s)
    X_WT, R_WD0 = geometry.X_WT, geometry.R_WD0
    X_target = RigidTransform(R_WD0, X_WT.translation() + [0.0, 0.05, 0.0])  # 5 cm away
    diagram, servo, state_log, cmd_log = _servo_rig(s, X_target)
    sim = Simulator(diagram)
    sim.AdvanceTo(0.3)
    cmd = cmd_log.FindLog(sim.get_context()).data().T
    assert np.max(np.abs(cmd[:, :6])) == pytest.approx(0.05)
    assert np.any(cmd[:, 6] == 1.0)
    # The arm's tracking overshoots the speedj ramp by a few percent, never more than 10 %.
    v = state_log.FindLog(sim.get_context()).data().T[:, 6:]
    assert np.max(np.abs(v)) <= 0.05 * 1.1
    # The direction is kept: the command is the unlimited one scaled.
    q = state_log.FindLog(sim.get_context()).data().T[-1, :6]
    u, limited = servo.command(q, X_target)
    assert limited and np.max(np.abs(u)) == pytest.approx(0.05)


def test_bone_layers_and_thrust_law():
    p = PatientConfig()
    tops = layer_tops(p.layers)  # the compiled lookup of the drill-bone update
    assert [_layer_at(d, tops) for d in (-0.001, 0.0005, 0.01, 0.037, 0.05)] == [-1, 0, 1, 2, -1]
    rho = p.layers[1].density
    f = thrust_steady(p, 0.5, rho)
    assert f == pytest.approx(p.thrust_C * 0.5**p.thrust_a * rho**p.thrust_b)
    assert feed_for_thrust(p, f, rho) == pytest.approx(0.5)
    small = thrust_steady(p, 0.01, rho)  # linear below f0
    assert small == pytest.approx(thrust_steady(p, p.thrust_f0, rho) * 0.01 / p.thrust_f0)
    assert feed_for_thrust(p, small, rho) == pytest.approx(0.01)
    assert thrust_steady(p, -0.1, rho) == 0.0 and thrust_steady(p, 0.5, 0.0) == 0.0
    # Cortical vs cancellous at the same feed: the density ratio (b = 1).
    assert thrust_steady(p, 0.33, 0.48) / thrust_steady(p, 0.33, 0.24) == pytest.approx(2.0)
    # The synthetic bone lands in the reported artificial-bone range at the design feed.
    assert 3.9 <= thrust_steady(p, 1.0 / 3.0, rho) <= 5.6


def test_ft_to_task_force_compensates_the_tool_weight_and_rotates_to_T():
    geometry = task_geometry(load_scenario())
    X_WT, q0 = geometry.X_WT, geometry.q0
    conv = FtToTaskForce(X_WT, tool_parameters(ToolConfig()))
    ctx = conv.CreateDefaultContext()
    # The sensor's rotation from the parsed model (the converter uses the compiled DH chain).
    plant = kinematic_ur5()
    pctx = plant.CreateDefaultContext()
    plant.SetPositions(pctx, q0)
    R_SW = plant.CalcRelativeRotationMatrix(pctx, plant.GetFrameByName(ur5_model().sensor_frame),
                                            plant.world_frame()).matrix()
    weight_W = np.array([0, 0, -9.81 * ur5_model().tool_mass])
    bone_T = np.array([0.3, -0.2, -5.0])
    bone_W = X_WT.rotation().matrix() @ bone_T
    f_S = R_SW @ (weight_W + bone_W)  # what the tool puts on the sensor
    conv.GetInputPort("wrench_S").FixValue(ctx, np.r_[f_S, 0, 0, 0])
    conv.GetInputPort("q").FixValue(ctx, q0)
    np.testing.assert_allclose(conv.GetOutputPort("f_sensor_T").Eval(ctx), bone_T, atol=1e-12)
    # A NaN measurement is passed on, for the haptic controller's fault response.
    conv.GetInputPort("wrench_S").FixValue(ctx, np.r_[np.nan, f_S[1:], 0, 0, 0])
    assert np.all(np.isnan(conv.GetOutputPort("f_sensor_T").Eval(ctx)))


def test_a_mounted_sensor_with_an_offset_is_compensated_by_the_tool_it_is_told():
    """The simulated Mini40 turned 0.7 rad about its axis and tilted, with an unloaded
    offset: the controller told the same mounting and offset recovers the bone's force; told
    no offset, it is off by exactly the offset turned into T."""
    geometry = task_geometry(load_scenario())
    q0 = geometry.q0
    offset = [0.8, -0.5, 2.0, 0.01, -0.02, 0.005]
    rpy = [0.1, -0.05, 0.7]
    told = ToolConfig(offset_S=offset, rpy_FS=rpy)
    tool = tool_parameters(told)
    transducer = FtTransducer(FtSensorConfig(offset=offset), tool.R_FS)
    ctx = transducer.CreateDefaultContext()
    bone_T = np.array([0.3, -0.2, -5.0])
    bone_W = geometry.X_WT.rotation().matrix() @ bone_T
    transducer.get_input_port().FixValue(ctx, np.r_[bone_W, 0, 0, 0, q0, np.zeros(6)])
    wrench_S = transducer.get_output_port().Eval(ctx)[:6]
    for tool_told, expected in ((told, bone_T), (ToolConfig(rpy_FS=rpy), None)):
        conv = FtToTaskForce(geometry.X_WT, tool_parameters(tool_told))
        cctx = conv.CreateDefaultContext()
        conv.GetInputPort("wrench_S").FixValue(cctx, wrench_S)
        conv.GetInputPort("q").FixValue(cctx, q0)
        f_T = conv.GetOutputPort("f_sensor_T").Eval(cctx)
        if expected is not None:
            np.testing.assert_allclose(f_T, expected, atol=1e-9)
        else:
            R_TS = (geometry.X_WT.rotation().inverse().matrix()
                    @ sensor_rotation(q0) @ tool.R_FS)
            np.testing.assert_allclose(f_T - bone_T, R_TS @ offset[:3], atol=1e-9)


def test_unknown_sim_time_step_of_servo_is_rejected():
    with pytest.raises(ScenarioError, match=r"robot\.servo_period = 0\.0: must be > 0\.0"):
        load_scenario(scenario_text="{robot: {servo_period: 0.0}}")


def test_joint_controller_computes_the_inverse_dynamics_pid_law():
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import SpatialInertia

    from ortho_drake.systems.station.ur5_joint_controller import JointController

    plant = kinematic_ur5()
    kp, ki, kd, h = 400.0, 8000.0, 40.0, 0.001
    ctrl = JointController(plant, kp, ki, kd, h)
    ctx = ctrl.CreateDefaultContext()
    q = np.array([0.1, -1.2, 1.5, -1.9, -1.5, 0.3])
    v = np.array([0.2, -0.1, 0.05, 0.0, 0.1, -0.2])
    dq, dv, a_d = np.full(6, 1e-3), np.full(6, -2e-3), np.linspace(-1.0, 1.0, 6)
    ctrl.GetInputPort("estimated_state").FixValue(ctx, np.r_[q, v])
    ctrl.GetInputPort("desired_state").FixValue(ctx, np.r_[q + dq, v + dv])
    ctrl.GetInputPort("desired_acceleration").FixValue(ctx, a_d)
    pc = plant.CreateDefaultContext()
    plant.SetPositions(pc, q)
    plant.SetVelocities(pc, v)

    def expected(z):
        a_cmd = a_d + kp * dq + kd * dv + ki * z
        return (plant.CalcMassMatrix(pc) @ a_cmd + plant.CalcBiasTerm(pc)
                - plant.CalcGravityGeneralizedForces(pc))

    tau = ctrl.GetOutputPort("generalized_force").Eval(ctx)
    np.testing.assert_allclose(tau, expected(np.zeros(6)), rtol=1e-9, atol=1e-9)
    # One step later the integral holds h * (q_d - q).
    simulator = Simulator(ctrl, ctx)
    simulator.AdvanceTo(h)
    np.testing.assert_allclose(ctrl.GetOutputPort("generalized_force").Eval(ctx),
                               expected(h * dq), rtol=1e-9, atol=1e-9)
    floating = MultibodyPlant(0.0)
    floating.AddRigidBody("free", SpatialInertia.SolidSphereWithMass(1.0, 0.1))
    floating.Finalize()
    with pytest.raises(ValueError, match="7 positions but 6 velocities"):
        JointController(floating, kp, ki, kd, h)


def test_ft_model_equals_the_plants_weld_reaction_and_saturates_at_its_range():
    """The sensor's static model against Drake's reaction of the weld it sits in, with the arm
    held at the entry pose and a wrench on the bit."""
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.plant import ExternallyAppliedSpatialForce

    from ortho_drake.models.ur5 import TOOL_TIP_OFFSET

    s = load_scenario()
    q0 = task_geometry(s).q0
    builder = DiagramBuilder()
    ur5 = add_ur5_hardware(builder, s, q0)
    builder.Connect(builder.AddSystem(ConstantVectorSource(np.zeros(6))).get_output_port(),
                    ur5.speedj.GetInputPort("v_cmd"))
    bone_W = np.array([1.5, -2.0, 6.0, 0.05, -0.02, 0.01])  # force, torque at the tip, in W
    force = ExternallyAppliedSpatialForce()
    force.body_index = ur5.plant.GetBodyByName("drill").index()
    force.p_BoBq_B = [0.0, 0.0, TOOL_TIP_OFFSET]
    force.F_Bq_W = SpatialForce(bone_W[3:], bone_W[:3])
    source = builder.AddSystem(ConstantValueSource(AbstractValue.Make([force])))
    builder.Connect(source.get_output_port(), ur5.plant.get_applied_spatial_force_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(0.5)  # the arm settles against the load
    context = ur5.plant.GetMyContextFromRoot(simulator.get_context())
    joint = ur5.plant.GetJointByName(ur5_model().sensor_joint)
    reaction = ur5.plant.get_reaction_forces_output_port().Eval(context)[joint.index()]
    measured_by_drake = -np.r_[reaction.translational(), reaction.rotational()]
    q = ur5.plant.GetPositions(context)
    transducer = FtTransducer(FtSensorConfig())
    np.testing.assert_allclose(transducer.wrench(bone_W, q), measured_by_drake, atol=2e-3)

    # Noise on top, and past the calibration range each channel reads its range, flagged.
    config = FtSensorConfig()
    ctx = transducer.CreateDefaultContext()
    noise = np.array([1.0, -1.0, 0.5, 0.0, 2.0, -2.0])
    scale = np.r_[np.full(3, config.force_noise), np.full(3, config.torque_noise)]

    def read(bone):
        transducer.get_input_port().FixValue(ctx, np.r_[bone, q, noise])
        measured = transducer.get_output_port().Eval(ctx)
        return measured[:6].copy(), measured[6]

    wrench, saturated = read(bone_W)
    np.testing.assert_allclose(wrench, transducer.wrench(bone_W, q) + scale * noise)
    assert saturated == 0.0
    wrench, saturated = read([0.0, 0.0, -500.0, 0.0, 0.0, 0.0])
    assert np.max(np.abs(wrench[:3])) == config.force_range[2] and saturated == 1.0
    wrench, saturated = read([np.nan, 0.0, 0.0, 0.0, 0.0, 0.0])
    assert np.isnan(wrench[0]) and saturated == 0.0  # passed on for the controller's fault


def test_speedj_ramp_in_cpp_equals_its_python_reference():
    from ortho_drake.systems.station.ur5_speedj import SpeedjIntegrator, speedj_update

    rng = np.random.default_rng(3)
    q0 = rng.normal(size=6)
    period, acceleration = 0.001, 4.0
    speedj = SpeedjIntegrator(q0, period, acceleration)
    simulator = Simulator(speedj)
    ctx = simulator.get_mutable_context()
    q, v = q0.copy(), np.zeros(6)
    np.testing.assert_allclose(speedj.GetOutputPort("x_des").Eval(ctx), np.r_[q0, v])
    for k in range(1, 60):
        # Small commands are followed within one step, large ones ramp at the limit.
        v_cmd = rng.normal(0, 0.001 if k % 2 else 0.5, 6)
        speedj.get_input_port().FixValue(ctx, v_cmd)
        simulator.AdvanceTo((k - 0.5) * period)  # the update at (k - 1) h, with v_cmd
        expected = speedj_update(q, v, v_cmd, period, acceleration * period)
        q, v = np.array(expected[:6]), np.array(expected[6:12])
        np.testing.assert_allclose(speedj.GetOutputPort("x_des").Eval(ctx), expected[:12],
                                   rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(speedj.GetOutputPort("a_des").Eval(ctx), expected[12:],
                                   rtol=1e-9, atol=1e-9)
        assert np.max(np.abs(expected[12:])) <= acceleration * (1 + 1e-12)


def test_servo_holds_the_arm_while_its_inputs_are_not_finite():
    """No status from a real arm yet (q NaN) or a broken target: zero joint velocity, flagged,
    and the servo runs on once the inputs are good again."""

    s = load_scenario()
    geometry = task_geometry(s)
    servo = Ur5CartesianServo(s.robot)
    sim = Simulator(servo)
    ctx = sim.get_mutable_context()
    target = RigidTransform(geometry.R_WD0, geometry.X_WT.translation() + [0.0, 0.0, 0.01])
    servo.GetInputPort("X_WD_des").FixValue(ctx, pose_vector(target))
    for k, (q, fault) in enumerate(((np.full(6, np.nan), 1.0), (geometry.q0, 0.0))):
        servo.GetInputPort("q").FixValue(ctx, q)
        sim.AdvanceTo((k + 0.5) * s.robot.servo_period)  # one servo sample
        v = servo.GetOutputPort("v_cmd").Eval(ctx)
        assert servo.GetOutputPort("input_fault").Eval(ctx)[0] == fault
        assert (np.all(v == 0.0)) == (fault == 1.0)
