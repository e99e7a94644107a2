"""The station / controller / participant split: the controller runs on plain sources standing in
for every device, against the paper's equations; nothing crosses the line it must not."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Diagram

from ortho_drake.builders.controller import DEVICE_COMMANDS, make_controller
from ortho_drake.builders.participant import make_participant
from ortho_drake.builders.station import make_station
from ortho_drake.builders.trial import build_trial
from ortho_drake.config.scenario import load_scenario
from ortho_drake.models.ur5 import SENSOR_LENGTH, TOOL_TIP_OFFSET, dh_forward, ur5_model
from ortho_drake.patient.geometry import task_geometry
from ortho_drake.systems.controller.safety import FRESH

# No feedback filter: the law's output is then a function of its inputs after the first tick.
# No feedback filter, and the supervisor's tool speed and lead limits above what the 1 mm
# target offset below asks for (eqs. 3 and 4 unclipped; tests/test_safety.py checks them).
UNFILTERED = ("{haptic: {feedback_filter_time: 0.0}, "
              "safety: {tool_speed_limit: 0.05, feed_lead: 0.01}}")


def _walk(diagram: Diagram) -> list:
    """Every system inside a Diagram, at any depth."""
    systems = []
    for system in diagram.GetSystems():
        systems.append(system)
        if isinstance(system, Diagram):
            systems.extend(_walk(system))
    return systems


def _type_names(diagram: Diagram) -> set[str]:
    return {type(system).__name__ for system in _walk(diagram)}


def _X_WS(q) -> np.ndarray:
    """The sensor frame from the published DH table (not from the URDF the code parses)."""
    X = dh_forward(q)
    X[:3, 3] += X[:3, 2] * SENSOR_LENGTH
    return X


def _tip(q) -> np.ndarray:
    X = _X_WS(q)
    return X[:3, 3] + X[:3, 2] * TOOL_TIP_OFFSET


def _jacobian(q, h=1e-7) -> np.ndarray:
    """Spatial Jacobian [omega; v] of the drill tip by central differences of the DH model."""
    J = np.zeros((6, 6))
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = h
        R_plus, R_minus = _X_WS(q + dq)[:3, :3], _X_WS(q - dq)[:3, :3]
        W = (R_plus - R_minus) @ _X_WS(q)[:3, :3].T / (2 * h)  # skew(omega_i)
        J[:3, i] = [W[2, 1], W[0, 2], W[1, 0]]
        J[3:, i] = (_tip(q + dq) - _tip(q - dq)) / (2 * h)
    return J


@pytest.mark.parametrize("setting, w", [("robot", 1.0), ("human", 0.0)])
def test_controller_alone_on_plain_sources_computes_eqs_3_4_and_9(setting, w):
    s = load_scenario(scenario_text=UNFILTERED)
    s.setting = setting
    geometry = task_geometry(s)
    controller = make_controller(s, geometry)
    diagram = controller.diagram
    assert "MultibodyPlant" not in _type_names(diagram)  # no simulated world inside
    inputs = {diagram.get_input_port(i).get_name() for i in range(diagram.num_input_ports())}
    assert inputs == {"omega.x_Th", "omega.xdot_Th", "ur5.q_measured", "ft.wrench_S",
                      "ft.saturated", "ur5.status", "ft.status", "operator.reset"}

    # What the devices would report: the handle 3 mm down and 1 mm aside, moving; the arm at
    # the entry pose; the sensor feeling the tool's weight and 4 N of bone thrust in T.
    x = np.array([0.001, -0.0005, 0.003])
    xdot = np.array([0.002, 0.0, 0.0015])
    q = geometry.q0
    f_bone_T = np.array([0.2, -0.1, -4.0])
    m_tool = ur5_model().tool_mass
    R_WT = geometry.X_WT.rotation().matrix()
    R_SW = _X_WS(q)[:3, :3].T
    wrench_S = np.r_[R_SW @ (R_WT @ f_bone_T + [0.0, 0.0, -9.81 * m_tool]), 0.0, 0.0, 0.0]

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    for name, value in (("omega.x_Th", x), ("omega.xdot_Th", xdot), ("ur5.q_measured", q),
                        ("ft.wrench_S", wrench_S), ("ft.saturated", [0.0]),
                        ("operator.reset", [0.0]), *FRESH.items()):
        if diagram.HasInputPort(name):
            diagram.GetInputPort(name).FixValue(context, value)
    simulator.AdvanceTo(0.01)

    def out(name):
        return diagram.GetOutputPort(name).Eval(context)

    # F/T to the task frame, gravity compensated.
    np.testing.assert_allclose(out("estimate.f_sensor_T"), f_bone_T, atol=1e-9)
    # Eq. 9 with K(w) = diag(k_x, k_y, w k_z,max), x_d of eq. 8, f_fdbk = (1 - 0.5 w) f_sensor,
    # and the additional drilling force -w f_fdbk,z along z.
    h = s.haptic
    x_d = np.array([0.0, 0.0, h.v_drill * h.D[2] / h.k_z_max + x[2]])
    K = np.array([h.k_x, h.k_y, w * h.k_z_max])
    f_fdbk = (1.0 - 0.5 * w) * f_bone_T
    f_add = np.array([0.0, 0.0, -w * f_fdbk[2]])
    expected = K * (x_d - x) - np.asarray(h.D) * xdot + f_fdbk + f_add
    np.testing.assert_allclose(out("omega.f_cmd_Th"), expected, atol=1e-9)
    np.testing.assert_allclose(out("impedance.f_add_Th"), f_add, atol=1e-12)
    assert out("safety.w")[0] == w and out("impedance.fault")[0] == 0.0
    # Eq. 3: the drill-tip target; eq. 4: J(q) u = [K_R e_R; K_p (p_d - p)], e_R = 0 here (the
    # target keeps the initial rotation).
    p_d = geometry.X_WT.translation() + R_WT @ x / geometry.k_scale
    np.testing.assert_allclose(out("map.p_WD_des"), p_d, atol=1e-12)
    twist = np.r_[np.zeros(3), s.robot.kp_position * (p_d - _tip(q))]
    np.testing.assert_allclose(_jacobian(q) @ out("ur5.v_cmd"), twist, atol=1e-6)
    assert out("servo.velocity_limited")[0] == 0.0
    assert out("safety.mode")[0] == 0.0 and not out("safety.reasons").any()


def test_the_shared_controller_reads_the_headset_and_nothing_else_new():
    s = load_scenario(scenario_text="{setting: shared}")
    diagram = make_controller(s).diagram
    inputs = {diagram.get_input_port(i).get_name() for i in range(diagram.num_input_ports())}
    assert inputs == {"omega.x_Th", "omega.xdot_Th", "ur5.q_measured", "ft.wrench_S",
                      "ft.saturated", "ur5.status", "ft.status", "operator.reset",
                      "gaze.sample", "gaze.status"}
    assert {"AttentionPipeline", "GazeRayCaster", "FixationSegmenter",
            "AttentionEstimator", "AllocationWeight"} <= _type_names(diagram)


CONTROLLER_SYSTEMS = {"HapticToRobotMap", "Ur5CartesianServo", "FtToTaskForce",
                      "SharedImpedanceController", "AttentionPipeline", "GazeRayCaster",
                      "FixationSegmenter", "AttentionEstimator", "AllocationWeight",
                      "MeshcatSetting", "SafetySupervisor", "SupervisorLaw"}
WORLD_SYSTEMS = {"MultibodyPlant", "SceneGraph", "HapticPlant", "DeltaDynamics", "DrillBoneForce",
                 "FtSensor", "FtTransducer", "EyeTracker", "GazeReplaySource", "JointController",
                 "SpeedjIntegrator", "SurgeonGaze", "SurgeonHand", "DistractionSchedule",
                 "MeshcatDistraction", "MeshcatPush"}


def test_station_holds_no_controller_and_controller_no_device_or_truth():
    s = load_scenario(scenario_text="{setting: shared}")
    trial = build_trial(s)
    station, controller = trial.subsystem("station"), trial.subsystem("controller")
    participant = trial.subsystem("participant")
    assert not _type_names(station) & CONTROLLER_SYSTEMS
    assert not _type_names(participant) & CONTROLLER_SYSTEMS
    assert not _type_names(controller) & WORLD_SYSTEMS
    # The controller reads device outputs only and writes device inputs only.
    station_out = {station.get_output_port(i).get_name()
                   for i in range(station.num_output_ports())}
    station_in = {station.get_input_port(i).get_name()
                  for i in range(station.num_input_ports())}
    wiring = {(system.get_name(), int(index)): (source.get_name(), int(out))
              for (system, index), (source, out) in trial.diagram.connection_map().items()}
    for i in range(controller.num_input_ports()):
        name = controller.get_input_port(i).get_name()
        assert name.split(".")[0] in ("omega", "ur5", "ft", "gaze", "operator")
        assert name in station_out
        # ... and in the trial it is wired to exactly that station output.
        source = ("station", int(station.GetOutputPort(name).get_index()))
        assert wiring[("controller", i)] == source
    commands = {controller.get_output_port(i).get_name()
                for i in range(controller.num_output_ports())
                if controller.get_output_port(i).get_name().split(".")[0] in ("omega", "ur5")}
    assert commands == set(DEVICE_COMMANDS) and commands <= station_in
    # Its other outputs are status, each named for a stage of the controller, none a device.
    stages = {n.split(".")[0] for i in range(controller.num_output_ports())
              if (n := controller.get_output_port(i).get_name()) not in commands}
    assert stages == {"impedance", "servo", "map", "estimate", "safety", "attention"}
    assert not stages & {n.split(".")[0] for n in station_in | station_out}
    # Simulation-only ports are the participant's and the truth's, nothing else.
    assert {n for n in station_in if n not in DEVICE_COMMANDS} == {"participant.f_hand_Th",
                                                                     "participant.eye"}
    assert {n.split(".")[0] for n in station_out} == {"omega", "ur5", "ft", "gaze", "truth",
                                                       "operator"}


def test_station_on_its_own_speaks_the_device_contract():
    s = load_scenario()
    station = make_station(s)
    diagram = station.diagram
    sizes = {diagram.get_output_port(i).get_name(): diagram.get_output_port(i).size()
             for i in range(diagram.num_output_ports())
             if diagram.get_output_port(i).get_name() not in ("truth.body_poses",
                                                               "truth.query_object")}
    assert {k: v for k, v in sizes.items() if not k.startswith("truth.")} == {
        "omega.x_Th": 3, "omega.xdot_Th": 3, "omega.theta": 3, "omega.force_saturated": 1,
        "ur5.q_measured": 6, "ur5.v_measured": 6, "ft.wrench_S": 6, "ft.saturated": 1,
        "gaze.sample": 15, "ur5.status": 5, "ft.status": 6, "gaze.status": 5,
        "operator.reset": 1}
    # At rest at the entry pose: the arm where the geometry put it, the handle at home, and
    # the sensor carrying the tool's weight.
    context = diagram.CreateDefaultContext()
    diagram.GetInputPort("omega.f_cmd_Th").FixValue(context, np.zeros(3))
    diagram.GetInputPort("ur5.v_cmd").FixValue(context, np.zeros(6))
    diagram.GetInputPort("participant.f_hand_Th").FixValue(context, np.zeros(3))
    diagram.GetInputPort("participant.eye").FixValue(context, np.r_[-1.0, np.zeros(11)])
    np.testing.assert_array_equal(diagram.GetOutputPort("ur5.q_measured").Eval(context),
                                  station.geometry.q0)
    np.testing.assert_allclose(diagram.GetOutputPort("omega.x_Th").Eval(context), np.zeros(3),
                               atol=1e-12)
    force = np.linalg.norm(diagram.GetOutputPort("ft.wrench_S").Eval(context)[:3])
    assert force == pytest.approx(9.81 * ur5_model().tool_mass, abs=0.2)  # plus sensor noise


def test_participant_ports_and_no_hand():
    s = load_scenario(scenario_text="{hand: {present: false}}")
    diagram = make_participant(s)
    names = {diagram.get_input_port(i).get_name() for i in range(diagram.num_input_ports())}
    assert names == {"omega.x_Th", "truth.depth", "f_push_Th"}
    assert "SurgeonHand" not in _type_names(diagram)
    context = diagram.CreateDefaultContext()
    for name, value in (("omega.x_Th", np.zeros(3)), ("truth.depth", [0.0]),
                        ("f_push_Th", [1.0, -2.0, 3.0])):
        diagram.GetInputPort(name).FixValue(context, value)
    # Nobody holds the handle: the force on it is the push alone.
    np.testing.assert_array_equal(diagram.GetOutputPort("participant.f_hand_Th").Eval(context),
                                  [1.0, -2.0, 3.0])


def test_geometry_is_computed_once_and_shared():
    s = load_scenario(scenario_text="{setting: shared}")
    trial = build_trial(s)
    geometry = trial.station.geometry
    assert trial.controller.geometry is geometry
    amap = trial.subsystem("controller").GetSubsystemByName("affine_map")
    assert amap.geometry is geometry
    # The planned path has one length: the hole to drill.
    assert geometry.plan_length == s.protocol.target_depth
    assert geometry.z_stop == pytest.approx(s.map.k_scale * s.protocol.target_depth)
    # The drill starts on the plan (to the inverse kinematics' tolerance: 1e-5 rad).
    assert geometry.R_WD0.col(2) @ geometry.X_WT.rotation().col(2) > 1.0 - 1e-9


def test_the_ur5_model_is_parsed_once_per_build_and_the_kinematics_once(monkeypatch):
    import pydrake.multibody.parsing as parsing

    from ortho_drake.models.ur5 import kinematic_ur5

    parsed = []

    class CountingParser(parsing.Parser):
        def AddModels(self, *args, **kwargs):
            parsed.append(args)
            return super().AddModels(*args, **kwargs)

    import ortho_drake.models.ur5 as ur5

    monkeypatch.setattr(ur5, "Parser", CountingParser)  # every parse of the arm goes through it
    kinematic_ur5.cache_clear()
    build_trial(load_scenario(scenario_text="{setting: shared}"))
    build_trial(load_scenario(scenario_text="{setting: robot}"))
    # Each build parses its simulated plant; the servo, the F/T transform, the joint controller
    # and the initial inverse kinematics of both builds share one kinematic model.
    assert len(parsed) == 3
    assert kinematic_ur5.cache_info().misses == 1


def test_the_built_trial_and_the_docs_keep_the_port_contract():
    """Every port of ``framework/ports.py`` is, in a built shared trial, an output of its
    source and (where that side reads it) an input of its sink, of the contract's size; the
    architecture page's port tables list exactly the contract's ports, with its sizes."""
    import re
    from pathlib import Path

    from ortho_drake.framework.ports import CONTRACT

    s = load_scenario()
    s.setting = "shared"
    trial = build_trial(s, log=False)
    read = 0
    for port in CONTRACT.values():
        source = trial.subsystem(port.source)
        if port.only == "interactive":  # a browser's: not in this trial
            assert not source.HasOutputPort(port.name)
            continue
        assert source.GetOutputPort(port.name).size() == port.size, port.name
        if port.sink == "logs":
            continue
        sink = trial.subsystem(port.sink)
        if sink.HasInputPort(port.name):
            assert sink.GetInputPort(port.name).size() == port.size, port.name
            read += 1
    assert read >= len([p for p in CONTRACT.values() if p.sink != "logs"]) // 2
    controller = trial.subsystem("controller")
    outputs = {controller.get_output_port(i).get_name()
               for i in range(controller.num_output_ports())}
    assert outputs == {p.name for p in CONTRACT.values()
                       if p.source == "controller" and p.only != "interactive"}
    page = (Path(__file__).resolve().parents[1] / "docs" / "architecture.md").read_text()
    listed = {}
    for names, size in re.findall(r"^\| (`[a-z0-9]+\.[^|]+) \| [a-z() ]+ \| (\d+) \|", page, re.M):
        listed.update(dict.fromkeys(re.findall(r"`([^`]+)`", names), int(size)))
    assert listed == {p.name: p.size for p in CONTRACT.values()}


def test_every_logged_port_has_its_own_log_name():
    """A trial's logs drop the stage from a port's name but for the words that need it; no two
    logged ports may share a log."""
    from ortho_drake.builders.trial import LOGGED, log_name

    names = [log_name(port) for ports in LOGGED.values() for port in ports]
    assert len(set(names)) == len(names)
    assert (log_name("safety.mode"), log_name("servo.fault"), log_name("safety.w"),
            log_name("hand_push")) == ("safety_mode", "servo_fault", "w", "hand_push")
