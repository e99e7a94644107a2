"""The controller: the paper's control stack as one Diagram, reading device outputs and writing
device inputs only, so the same Diagram drives the simulated station or the hardware.

``make_controller(scenario)`` wires, top to bottom:
- the affine map (eq. 3, ``HapticToRobotMap``): handle position -> drill-tip target;
- the Cartesian servo (eq. 4, ``Ur5CartesianServo``): joint-velocity (speedj) commands from
  the measured joint angles, with the controller's own kinematic model of the UR5;
- the F/T transform (``FtToTaskForce``): the sensor's wrench, gravity-compensated, as the bone's
  force in the task frame;
- the shared impedance law (eqs. 8-9, ``SharedImpedanceController``): the handle force command;
- the allocation weight w from its one source (``ortho_drake/builders/w_source.py``): robot
  (1), human (0), a schedule, or attention (gaze ray casting -> fixation segmentation ->
  attention (eq. 1) -> weight (eq. 2)); in an interactive run the browser's buttons choose
  among them;
- the safety supervisor (``systems/controller/safety.py``) between these laws and the devices:
  it limits the handle position the affine map sees (the depth limit), gates w, the joint
  velocity and the handle force, and holds the safe state.

Inputs (each the station output of the same name): ``omega.x_Th``, ``omega.xdot_Th``,
``ur5.q_measured``, ``ft.wrench_S``, ``ft.saturated``, the drivers' ``ur5.status`` and
``ft.status`` (a simulated device reports fresh ones), ``operator.reset`` (1, clears the
supervisor's latched faults) and, when w comes from attention, ``gaze.sample`` and
``gaze.status``.
Device commands (each the station input of the same name): ``omega.f_cmd_Th``, ``ur5.v_cmd``.
Status, for logs and displays, each named for the stage that makes it (sizes, units and frames
in ``framework/ports.py: STATUS_PORTS``): ``impedance.f_add_Th`` (the additional drilling
force inside the command), ``impedance.fault`` (the haptic law's inputs not finite),
``servo.velocity_limited``, ``servo.fault`` (the servo's inputs not finite: the arm held),
``map.p_WD_des``, ``estimate.depth_measured`` (the tip's depth along the plan from the measured
joints), ``estimate.f_sensor_T``, ``safety.w`` (w as the supervisor lets it through),
``safety.mode`` (an index into ``safety.MODES``), ``safety.reasons`` (the flags of
``safety.REASONS``), ``safety.d_limit`` (the depth the drill may reach) and, with attention,
``attention.alpha``, ``attention.alpha_raw``, ``attention.gaze``, ``attention.classified``; in
an interactive run ``meshcat.setting`` (the index of the chosen w source).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from ortho_drake.builders.w_source import add_w_source, uses_attention
from ortho_drake.config.scenario import Scenario
from ortho_drake.config.tool import tool_parameters
from ortho_drake.gaze.sample import GAZE_SAMPLE_SIZE
from ortho_drake.gaze.scene import GazeScene
from ortho_drake.patient.geometry import TaskGeometry, task_geometry
from ortho_drake.systems.controller.affine_map import HapticToRobotMap
from ortho_drake.systems.controller.ft_to_task_force import FtToTaskForce
from ortho_drake.systems.controller.measured_depth import MeasuredDepth
from ortho_drake.systems.controller.safety import FRESH, SafetySupervisor
from ortho_drake.systems.controller.shared_impedance import SharedImpedanceController
from ortho_drake.systems.controller.ur5_servo import Ur5CartesianServo

DEVICE_COMMANDS = ("omega.f_cmd_Th", "ur5.v_cmd")


@dataclass
class Controller:
    """The built controller Diagram and the w sources it can choose among."""

    diagram: Diagram
    geometry: TaskGeometry
    w_sources: tuple[str, ...]


def make_controller(scenario: Scenario, geometry: TaskGeometry | None = None,
                    scene: GazeScene | None = None, meshcat: Meshcat | None = None) -> Controller:
    """Builds the controller for ``scenario``. ``geometry`` defaults to
    ``task_geometry(scenario)``, ``scene`` (the AR scene and room mesh the gaze is cast on) to
    ``GazeScene(scenario.scene, geometry)`` when attention is used; with a ``meshcat`` the
    browser's "setting: ..." buttons choose w's source (and attention is always built, so
    "shared" can be chosen from any setting)."""
    geometry = geometry or task_geometry(scenario)
    builder = DiagramBuilder()

    # Affine map (eq. 3) and Cartesian servo (eq. 4).
    amap = builder.AddNamedSystem("affine_map", HapticToRobotMap(geometry))
    servo = builder.AddNamedSystem("ur5_servo", Ur5CartesianServo(scenario.robot,
                                                                  scenario.safety))
    builder.Connect(amap.GetOutputPort("X_WD_des"), servo.GetInputPort("X_WD_des"))

    # The sensed drilling force in the task frame, and the shared impedance law (eqs. 8-9).
    to_task = builder.AddNamedSystem("ft_to_task", FtToTaskForce(
        geometry.X_WT, tool_parameters(scenario.tool)))
    impedance = builder.AddNamedSystem("shared_impedance", SharedImpedanceController(
        scenario.haptic, z_stop=geometry.z_stop))
    builder.Connect(to_task.GetOutputPort("f_sensor_T"), impedance.GetInputPort("f_sensor_T"))

    # The allocation weight w.
    attention = uses_attention(scenario) or meshcat is not None
    if attention and scene is None:
        scene = GazeScene(scenario.scene, geometry)
    source = add_w_source(builder, scenario, scene if attention else None, meshcat)

    # The safety supervisor between the laws and the devices (systems/controller/safety.py).
    safety = builder.AddNamedSystem("safety", SafetySupervisor.for_scenario(
        scenario, geometry, watch_gaze=source.pipeline is not None))
    builder.Connect(safety.GetOutputPort("x_Th_limited"), amap.GetInputPort("x_Th"))
    builder.Connect(to_task.GetOutputPort("f_sensor_T"), safety.GetInputPort("f_sensor_T"))
    builder.Connect(servo.GetOutputPort("robot_limits"), safety.GetInputPort("robot_limits"))
    builder.Connect(source.w, safety.GetInputPort("w"))
    builder.Connect(servo.GetOutputPort("v_cmd"), safety.GetInputPort("v_cmd"))
    builder.Connect(impedance.GetOutputPort("f_cmd_Th"), safety.GetInputPort("f_cmd_Th"))
    w = safety.GetOutputPort("w")
    builder.Connect(w, impedance.GetInputPort("w"))

    # Device outputs in: each fans out to the systems that read it.
    builder.ExportInput(safety.GetInputPort("omega.x_Th"), "omega.x_Th")
    builder.ConnectInput("omega.x_Th", impedance.GetInputPort("x_Th"))
    builder.ExportInput(impedance.GetInputPort("xdot_Th"), "omega.xdot_Th")
    builder.ConnectInput("omega.xdot_Th", safety.GetInputPort("omega.xdot_Th"))
    builder.ExportInput(servo.GetInputPort("q"), "ur5.q_measured")
    builder.ConnectInput("ur5.q_measured", to_task.GetInputPort("q"))
    builder.ConnectInput("ur5.q_measured", safety.GetInputPort("ur5.q_measured"))
    builder.ExportInput(to_task.GetInputPort("wrench_S"), "ft.wrench_S")
    for name in ("ft.saturated", "ur5.status", "ft.status"):
        builder.ExportInput(safety.GetInputPort(name), name)
    builder.ExportInput(safety.GetInputPort("reset"), "operator.reset")
    if source.pipeline is not None:
        builder.ExportInput(source.pipeline.GetInputPort("gaze.sample"), "gaze.sample")
        builder.ConnectInput("gaze.sample", safety.GetInputPort("gaze.sample"))
        builder.ConnectInput("omega.x_Th", source.pipeline.GetInputPort("x_Th"))
        builder.ExportInput(safety.GetInputPort("gaze.status"), "gaze.status")
    else:  # w does not come from the gaze: the supervisor does not watch it
        for name, value in (("gaze.sample", np.zeros(GAZE_SAMPLE_SIZE)),
                            ("gaze.status", FRESH["gaze.status"])):
            unused = builder.AddNamedSystem(f"unwatched_{name}", ConstantVectorSource(value))
            builder.Connect(unused.get_output_port(), safety.GetInputPort(name))

    # Device commands out, then status.
    builder.ExportOutput(safety.GetOutputPort("f_cmd_Th"), "omega.f_cmd_Th")
    builder.ExportOutput(safety.GetOutputPort("v_cmd"), "ur5.v_cmd")
    # Status out, each named for the stage that makes it (the trial's logs drop the stage:
    # ortho_drake/builders/trial.py).
    for name in ("f_add_Th", "fault"):
        builder.ExportOutput(impedance.GetOutputPort(name), f"impedance.{name}")
    builder.ExportOutput(servo.GetOutputPort("velocity_limited"), "servo.velocity_limited")
    builder.ExportOutput(servo.GetOutputPort("input_fault"), "servo.fault")
    builder.ExportOutput(amap.GetOutputPort("p_WD_des"), "map.p_WD_des")
    depth = builder.AddNamedSystem("measured_depth", MeasuredDepth(geometry.X_WT))
    builder.ConnectInput("ur5.q_measured", depth.get_input_port())
    builder.ExportOutput(depth.get_output_port(), "estimate.depth_measured")
    builder.ExportOutput(to_task.GetOutputPort("f_sensor_T"), "estimate.f_sensor_T")
    builder.ExportOutput(w, "safety.w")
    for name in ("mode", "reasons", "d_limit"):
        builder.ExportOutput(safety.GetOutputPort(name), f"safety.{name}")
    if source.pipeline is not None:
        for name in ("alpha", "alpha_raw", "gaze", "classified"):
            builder.ExportOutput(source.pipeline.GetOutputPort(name), f"attention.{name}")
    if source.setting is not None:
        builder.ExportOutput(source.setting, "meshcat.setting")
    diagram = builder.Build()
    diagram.set_name("controller")
    return Controller(diagram, geometry, source.names)
