"""The controller: the paper's control stack as one Diagram, reading device outputs and writing
device inputs only, so the same Diagram drives the simulated station or the hardware.

``make_controller(scenario)`` wires, top to bottom:
- the affine map (eq. 3, ``HapticToRobotMap``): handle position -> drill-tip target;
- the Cartesian servo (eq. 4, ``Ur5CartesianServo``): joint-velocity (speedj) commands from
  the measured joint angles, with the controller's own kinematic model of the UR5;
- the F/T transform (``FtToTaskForce``): the sensor's wrench, gravity-compensated, as the bone's
  force in the task frame;
- the shared impedance law (eqs. 8-9, ``SharedImpedanceController``): the handle force command;
- the allocation weight w from its one source (``ortho_drake/w_source.py``): robot (1), human
  (0), a schedule, or attention (gaze ray casting -> fixation segmentation -> attention (eq. 1)
  -> weight (eq. 2)); in an interactive run the browser's buttons choose among them.

Inputs (each the station output of the same name): ``omega.x_T``, ``omega.xdot_T``,
``ur5.q_measured``, ``ft.wrench_S`` and, when w comes from attention, ``gaze.sample``.
Device commands (each the station input of the same name): ``omega.f_cmd_T``, ``ur5.v_cmd``.
Status, for logs and displays: ``f_add_T`` (3, N, the additional drilling force inside the
command), ``fault`` (1, the haptic law's), ``velocity_limited`` (1), ``servo_fault`` (1, the
servo's inputs not finite: the arm held), ``p_WD_des`` (3, m), ``depth_measured`` (1, m,
the tip's depth along the plan from the measured joints), ``f_sensor_T`` (3, N),
``w`` (1) and, with attention, ``alpha``, ``alpha_raw`` (1), ``gaze`` (9), ``classified`` (4);
in an interactive run ``setting`` (1, the index of the chosen w source). With real devices
(the scenario's ``hardware``) it also reads their ``*.status`` ports and ``operator.reset``, and
outputs ``safe`` (1) and ``safety_reasons`` (4): the stream watchdog's safe state, which gates
w and the joint velocity command (systems/stream_watchdog.py).
"""

from __future__ import annotations

from dataclasses import dataclass

from pydrake.geometry import Meshcat
from pydrake.systems.framework import Diagram, DiagramBuilder, OutputPort
from pydrake.systems.primitives import ConstantVectorSource, Multiplexer

from ortho_drake.geometry import TaskGeometry, task_geometry
from ortho_drake.scenario import Scenario
from ortho_drake.scene import GazeScene
from ortho_drake.systems.affine_map import HapticToRobotMap
from ortho_drake.systems.ft_sensor import FtToTaskForce
from ortho_drake.systems.measured_depth import MeasuredDepth
from ortho_drake.systems.shared_impedance import SharedImpedanceController
from ortho_drake.systems.stream_watchdog import FRESH, StreamWatchdog, handle_hold, safe_gate
from ortho_drake.systems.ur5_servo import Ur5CartesianServo
from ortho_drake.w_source import add_w_source, uses_attention

DEVICE_COMMANDS = ("omega.f_cmd_T", "ur5.v_cmd")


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
    servo = builder.AddNamedSystem("ur5_servo", Ur5CartesianServo(scenario.robot))
    builder.Connect(amap.GetOutputPort("X_WD_des"), servo.GetInputPort("X_WD_des"))

    # The sensed drilling force in the task frame, and the shared impedance law (eqs. 8-9).
    to_task = builder.AddNamedSystem("ft_to_task", FtToTaskForce(geometry.X_WT))
    impedance = builder.AddNamedSystem("shared_impedance", SharedImpedanceController(
        scenario.haptic, z_stop=geometry.z_stop))
    builder.Connect(to_task.GetOutputPort("f_sensor_T"), impedance.GetInputPort("f_sensor_T"))

    # Device outputs in: each fans out to the systems that read it.
    builder.ExportInput(amap.GetInputPort("x_T"), "omega.x_T")
    builder.ConnectInput("omega.x_T", impedance.GetInputPort("x_T"))
    builder.ExportInput(impedance.GetInputPort("xdot_T"), "omega.xdot_T")
    builder.ExportInput(servo.GetInputPort("q"), "ur5.q_measured")
    builder.ConnectInput("ur5.q_measured", to_task.GetInputPort("q"))
    builder.ExportInput(to_task.GetInputPort("wrench_S"), "ft.wrench_S")

    # The allocation weight w.
    attention = uses_attention(scenario) or meshcat is not None
    if attention and scene is None:
        scene = GazeScene(scenario.scene, geometry)
    source = add_w_source(builder, scenario, scene if attention else None, meshcat)
    w, v_cmd = source.w, servo.GetOutputPort("v_cmd")
    f_cmd = impedance.GetOutputPort("f_cmd_T")
    if scenario.hardware.any_real():
        w, v_cmd, f_cmd = _add_watchdog(builder, scenario, w, v_cmd, f_cmd)
    builder.Connect(w, impedance.GetInputPort("w"))
    if source.pipeline is not None:
        builder.ExportInput(source.pipeline.GetInputPort("gaze_sample"), "gaze.sample")
        builder.ConnectInput("omega.x_T", source.pipeline.GetInputPort("x_T"))

    # Device commands out, then status.
    builder.ExportOutput(f_cmd, "omega.f_cmd_T")
    builder.ExportOutput(v_cmd, "ur5.v_cmd")
    for name in ("f_add_T", "fault"):
        builder.ExportOutput(impedance.GetOutputPort(name), name)
    builder.ExportOutput(servo.GetOutputPort("velocity_limited"), "velocity_limited")
    builder.ExportOutput(servo.GetOutputPort("input_fault"), "servo_fault")
    builder.ExportOutput(amap.GetOutputPort("p_WD_des"), "p_WD_des")
    depth = builder.AddNamedSystem("measured_depth", MeasuredDepth(geometry.X_WT))
    builder.ConnectInput("ur5.q_measured", depth.get_input_port())
    builder.ExportOutput(depth.get_output_port(), "depth_measured")
    builder.ExportOutput(to_task.GetOutputPort("f_sensor_T"), "f_sensor_T")
    builder.ExportOutput(w, "w")
    if source.pipeline is not None:
        for name in ("alpha", "alpha_raw", "gaze", "classified"):
            builder.ExportOutput(source.pipeline.GetOutputPort(name), name)
    if source.setting is not None:
        builder.ExportOutput(source.setting, "setting")
    diagram = builder.Build()
    diagram.set_name("controller")
    return Controller(diagram, geometry, source.names)


def _add_watchdog(builder: DiagramBuilder, scenario: Scenario, w: OutputPort, v_cmd: OutputPort,
                  f_cmd: OutputPort) -> tuple[OutputPort, OutputPort, OutputPort]:
    """Real devices: the stream watchdog (systems/stream_watchdog.py) reads the real drivers'
    status ports (the gaze's only when w comes from it) and, while it holds the safe state, w
    is 0, the joint velocity command zero and the handle held. Returns the gated (w, v_cmd,
    f_cmd). The operator's ``operator.reset`` (a station output: ``ortho-drake reset``) clears
    what no longer holds."""
    watchdog = builder.AddNamedSystem("watchdog", StreamWatchdog(
        scenario.hardware, scenario.robot.time_step))
    real = {"ur5.status": scenario.hardware.ur5.driver != "sim",
            "ft.status": scenario.hardware.ft.driver != "sim",
            "gaze.status": scenario.hardware.gaze.driver != "sim" and uses_attention(scenario)}
    for name, is_real in real.items():
        if is_real:
            builder.ExportInput(watchdog.GetInputPort(name), name)
        else:  # a simulated device's stream is always fresh
            fresh = builder.AddNamedSystem(f"fresh_{name}", ConstantVectorSource(FRESH[name]))
            builder.Connect(fresh.get_output_port(), watchdog.GetInputPort(name))
    builder.ExportInput(watchdog.GetInputPort("reset"), "operator.reset")
    gated = []
    for name, port in (("w", w), ("v_cmd", v_cmd)):
        mux = builder.AddNamedSystem(f"{name}_and_safe", Multiplexer([port.size(), 1]))
        gate = builder.AddNamedSystem(f"{name}_gate", safe_gate(port.size()))
        builder.Connect(port, mux.get_input_port(0))
        builder.Connect(watchdog.GetOutputPort("safe"), mux.get_input_port(1))
        builder.Connect(mux.get_output_port(), gate.get_input_port())
        gated.append(gate.get_output_port())
    haptic = scenario.haptic
    hold = builder.AddNamedSystem("handle_hold", handle_hold(
        (haptic.hold_stiffness,) * 3, tuple(haptic.D), haptic.period))
    hold_inputs = builder.AddNamedSystem("handle_hold_inputs", Multiplexer([3, 3, 3, 1]))
    builder.Connect(f_cmd, hold_inputs.get_input_port(0))
    builder.ConnectInput("omega.x_T", hold_inputs.get_input_port(1))
    builder.ConnectInput("omega.xdot_T", hold_inputs.get_input_port(2))
    builder.Connect(watchdog.GetOutputPort("safe"), hold_inputs.get_input_port(3))
    builder.Connect(hold_inputs.get_output_port(), hold.get_input_port())
    builder.ExportOutput(watchdog.GetOutputPort("safe"), "safe")
    builder.ExportOutput(watchdog.GetOutputPort("reasons"), "safety_reasons")
    return gated[0], gated[1], hold.get_output_port()
