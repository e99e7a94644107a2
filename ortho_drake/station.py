"""The one Diagram of the paper's system: haptic side, affine map, UR5 servo and plant, drill-bone
force, F/T sensor, closed through the haptic feedback.

``make_station(scenario)`` returns a Diagram (named ``station``) with exported ports, in the
spirit of the manipulation course's ``MakeHardwareStation``:

  inputs   ``w`` (1, allocation weight), ``attending`` (1, the simulated participant's flag),
           ``f_push_T`` (3, N, any further force on the handle: an interactive user, a test)
  outputs  handle ``x_T``, ``xdot_T``; hand ``f_hand_T``, ``hand_push``; controller
           ``f_cmd_T``, ``f_add_T``, ``fault``, ``force_saturated``; robot ``ur5_state``
           (q, v), ``v_cmd``, ``velocity_limited``, ``p_WD_des``; sensor ``wrench_S``,
           ``ft_saturated``, ``f_sensor_T``; bone ``thrust``, ``depth``, ``front``, ``layer``,
           ``lateral_offset``, ``p_tip_T``; ``body_poses`` and ``query_object`` (for
           visualization)

The sim-side boxes (haptic plant, hand, UR5 plant with its emulated speedj tracking, F/T
transducer) speak the port contract of the hardware (see ../shared/design.md): force command
in / handle state out; speedj in / joint state out; wrench in S out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, SceneGraph
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, Saturation

from ortho_drake.haptic_demo import make_haptic_loop
from ortho_drake.models.ur5 import EFFORT_LIMITS, TOOL_TIP_OFFSET, add_ur5, ur5_model
from ortho_drake.scenario import Scenario
from ortho_drake.systems.affine_map import HapticToRobotMap, task_frame
from ortho_drake.systems.drill_bone import DrillBoneForce
from ortho_drake.systems.ft_sensor import FtSensor, FtToTaskForce
from ortho_drake.systems.ur5_joint_controller import JointController
from ortho_drake.systems.ur5_servo import Ur5CartesianServo
from ortho_drake.systems.ur5_speedj import SpeedjIntegrator
from ortho_drake.ur5_ik import make_kinematic_ur5, solve_initial_configuration


@dataclass
class Station:
    """The built station Diagram and the parts a caller may need to reach into."""

    diagram: Diagram
    plant: MultibodyPlant
    scene_graph: SceneGraph
    q0: np.ndarray
    X_WT: RigidTransform
    control_plant: MultibodyPlant  # the model the joint controller holds a reference to


@dataclass
class Ur5Hardware:
    """The simulated UR5 "hardware" inside a builder: speedj in, joint state out."""

    plant: MultibodyPlant
    scene_graph: SceneGraph
    instance: object
    speedj: SpeedjIntegrator
    q_port: object  # measured joint positions (6), as lcmt_ur_status carries them
    control_plant: MultibodyPlant


def add_ur5_hardware(builder: DiagramBuilder, scenario: Scenario, q0: np.ndarray) -> Ur5Hardware:
    """The discrete UR5 plant (with SceneGraph) whose joints track speedj commands through
    a discrete inverse-dynamics PID (systems/ur5_joint_controller.py); starts at q0."""
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, scenario.robot.time_step)
    plant.set_name("ur5_plant")
    instance = add_ur5(plant)
    # Outputs computed from the current state, not sampled at the last step: otherwise the
    # reaction forces (the F/T reading) are zero at t = 0, before the first step.
    plant.SetUseSampledOutputPorts(False)
    plant.Finalize()
    plant.SetDefaultPositions(instance, q0)
    # The arm's simple cylinders overlap at the joints: no self-contact.
    geometries = GeometrySet()
    for i in plant.GetBodyIndices(instance):
        geometries.Add(plant.GetCollisionGeometriesForBody(plant.get_body(i)))
    scene_graph.collision_filter_manager().Apply(
        CollisionFilterDeclaration().ExcludeWithin(geometries))
    omega = scenario.robot.tracking_bandwidth
    control_plant = make_kinematic_ur5()
    # PID with a triple closed-loop pole at -omega: the integral removes the steady tracking
    # error under the drilling load, as the CB3's velocity loop does.
    joint_ctrl = builder.AddSystem(JointController(
        control_plant, 3.0 * omega**2, omega**3, 3.0 * omega, scenario.robot.time_step))
    effort = np.array(EFFORT_LIMITS)
    clip = builder.AddNamedSystem("ur5_effort_limits", Saturation(-effort, effort))
    speedj = builder.AddNamedSystem("ur5_speedj", SpeedjIntegrator(
        q0, scenario.robot.time_step, scenario.robot.speedj_acceleration))
    builder.Connect(plant.get_state_output_port(instance),
                    joint_ctrl.GetInputPort("estimated_state"))
    builder.Connect(speedj.GetOutputPort("x_des"), joint_ctrl.GetInputPort("desired_state"))
    builder.Connect(speedj.GetOutputPort("a_des"), joint_ctrl.GetInputPort("desired_acceleration"))
    builder.Connect(joint_ctrl.GetOutputPort("generalized_force"), clip.get_input_port())
    builder.Connect(clip.get_output_port(), plant.get_actuation_input_port(instance))
    state_split = builder.AddNamedSystem("ur5_state_split", Demultiplexer([6, 6]))
    builder.Connect(plant.get_state_output_port(instance), state_split.get_input_port())
    return Ur5Hardware(plant, scene_graph, instance, speedj, state_split.get_output_port(0),
                       control_plant)


def initial_configuration(scenario: Scenario) -> tuple[np.ndarray, RotationMatrix]:
    """q0 from InverseKinematics and the drill tip's rotation there (the target roll)."""
    X_WT = task_frame(scenario.patient)
    q0 = solve_initial_configuration(X_WT, scenario.robot.q_nominal)
    kin = make_kinematic_ur5()
    ctx = kin.CreateDefaultContext()
    kin.SetPositions(ctx, q0)
    R_WD0 = kin.CalcRelativeTransform(ctx, kin.world_frame(), kin.GetFrameByName(
        ur5_model().tip_frame)).rotation()
    return q0, R_WD0


def make_station(scenario: Scenario) -> Station:
    """Builds the closed-loop Diagram for ``scenario`` (one step per stage, top to bottom)."""
    builder = DiagramBuilder()
    names = ur5_model()
    X_WT = task_frame(scenario.patient)

    # Initial configuration: drill tip at the entry point, on the plan, elbow up.
    q0, R_WD0 = initial_configuration(scenario)

    # Robot "hardware": the discrete plant, its joints tracking speedj like the CB3 controller.
    ur5 = add_ur5_hardware(builder, scenario, q0)
    plant, instance = ur5.plant, ur5.instance

    # Haptic side: device, shared impedance controller, simulated hand.
    haptic = builder.AddNamedSystem("haptic_loop", make_haptic_loop(scenario))

    # Affine map (eq. 3) and Cartesian servo (eq. 4).
    amap = builder.AddNamedSystem("affine_map", HapticToRobotMap(
        scenario.patient, scenario.map.k_scale, R_WD0))
    servo = builder.AddNamedSystem("ur5_servo", Ur5CartesianServo(scenario.robot))
    builder.Connect(haptic.GetOutputPort("x_T"), amap.GetInputPort("x_T"))
    builder.Connect(amap.GetOutputPort("X_WD_des"), servo.GetInputPort("X_WD_des"))
    builder.Connect(ur5.q_port, servo.GetInputPort("q"))
    builder.Connect(servo.GetOutputPort("v_cmd"), ur5.speedj.GetInputPort("v_cmd"))

    # Drill-bone interaction on the tool.
    drill = plant.GetBodyByName(names.tool_body, instance)
    bone = builder.AddNamedSystem("drill_bone", DrillBoneForce(
        scenario.patient, drill.index(), np.array([0.0, 0.0, TOOL_TIP_OFFSET]),
        scenario.robot.time_step, plant.get_body_poses_output_port().Allocate(),
        plant.get_body_spatial_velocities_output_port().Allocate()))
    builder.Connect(plant.get_body_poses_output_port(), bone.GetInputPort("body_poses"))
    builder.Connect(plant.get_body_spatial_velocities_output_port(),
                    bone.GetInputPort("body_spatial_velocities"))
    builder.Connect(bone.GetOutputPort("applied_spatial_force"),
                    plant.get_applied_spatial_force_input_port())
    builder.Connect(bone.GetOutputPort("depth"), haptic.GetInputPort("depth"))

    # F/T sensor and the feedback force in the task frame.
    joint = plant.GetJointByName(names.sensor_joint, instance)
    ft = builder.AddNamedSystem("ft_sensor", FtSensor(
        scenario.ft_sensor, joint.index(), plant.get_reaction_forces_output_port().Allocate()))
    builder.Connect(plant.get_reaction_forces_output_port(), ft.GetInputPort("reaction_forces"))
    to_task = builder.AddNamedSystem("ft_to_task", FtToTaskForce(X_WT))
    builder.Connect(ft.GetOutputPort("wrench_S"), to_task.GetInputPort("wrench_S"))
    builder.Connect(ur5.q_port, to_task.GetInputPort("q"))
    builder.Connect(to_task.GetOutputPort("f_sensor_T"), haptic.GetInputPort("f_sensor_T"))

    # Exported ports.
    builder.ExportInput(haptic.GetInputPort("w"), "w")
    builder.ExportInput(haptic.GetInputPort("attending"), "attending")
    builder.ExportInput(haptic.GetInputPort("f_push_T"), "f_push_T")
    for name in ("x_T", "xdot_T", "f_hand_T", "hand_push", "f_cmd_T", "f_add_T", "fault",
                 "force_saturated"):
        builder.ExportOutput(haptic.GetOutputPort(name), name)
    builder.ExportOutput(plant.get_state_output_port(instance), "ur5_state")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")
    builder.ExportOutput(ur5.scene_graph.get_query_output_port(), "query_object")
    builder.ExportOutput(servo.GetOutputPort("v_cmd"), "v_cmd")
    builder.ExportOutput(servo.GetOutputPort("velocity_limited"), "velocity_limited")
    builder.ExportOutput(amap.GetOutputPort("p_WD_des"), "p_WD_des")
    builder.ExportOutput(ft.GetOutputPort("wrench_S"), "wrench_S")
    builder.ExportOutput(ft.GetOutputPort("saturated"), "ft_saturated")
    builder.ExportOutput(to_task.GetOutputPort("f_sensor_T"), "f_sensor_T")
    for name in ("thrust", "depth", "front", "layer", "lateral_offset", "p_tip_T"):
        builder.ExportOutput(bone.GetOutputPort(name), name)
    diagram = builder.Build()
    diagram.set_name("station")
    return Station(diagram, plant, ur5.scene_graph, q0, X_WT, ur5.control_plant)
