"""The first run on the real kit, in one process: the hardware station and the controller
against the emulated drake-ur-driver (its own rules, hardware/ur5_emulator.py) and Net F/T box,
on an in-process LCM and RDT on 127.0.0.1, every clock the Simulator's at today's epoch. The
failures a lab meets (a protective stop, a driver that skips commands, late statuses, an
unsynchronized clock, the wrong control mode, an arm away from q0, an unknown tool) each get
the response the safety design gives them."""

from __future__ import annotations

import socket

import numpy as np
import pytest
from pydrake.common.eigen_geometry import Quaternion
from pydrake.lcm import DrakeLcm
from pydrake.math import RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import VectorLogSink

from ortho_drake.builders.controller import make_controller
from ortho_drake.builders.emulator import build_emulator
from ortho_drake.builders.station import make_station
from ortho_drake.builders.trial import connect_by_name
from ortho_drake.config.scenario import ToolConfig, load_scenario
from ortho_drake.config.tool import tool_parameters
from ortho_drake.hardware.clock import SimulatedClock
from ortho_drake.hardware.ft_calibration import NetFtReader, calibrate, fit
from ortho_drake.hardware.operator_lcm import send_reset
from ortho_drake.hardware.ur5_link import HardwareError, Ur5Link, check_home, startup_check
from ortho_drake.models.ur5 import ur5_model
from ortho_drake.patient.geometry import task_geometry
from ortho_drake.robot.ur5_fk import tip_state
from ortho_drake.systems.controller.safety import MODES, REASONS

EPOCH = 1.8e9  # s: the clocks' epoch, as drake-ur-driver's system_clock
STATUS_PERIOD = 0.008


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _scenario(text: str = "", ur5: str = ""):
    """The robot setting on the emulated kit; ``text``: more top-level fields, ``ur5``: more
    fields of hardware.ur5."""
    return load_scenario(scenario_text=(
        f"{{setting: robot, hardware: {{ur5: !LcmUr5Driver {{{ur5}}}, "
        f"ft: !NetFtDriver {{address: 127.0.0.1, port: {_free_port()}}}}}"
        + (f", {text}" if text else "") + "}"))


class Kit:
    """The emulator and, unless ``arm_only``, the hardware station and the controller in one
    Diagram; logs of the controller's safety mode and reasons and its joint command."""

    def __init__(self, scenario, arm_only: bool = False):
        self.scenario = s = scenario
        geometry = task_geometry(s)
        self.lcm = DrakeLcm("memq://")
        builder = DiagramBuilder()
        self.emulator = builder.AddNamedSystem("emulator", build_emulator(
            s, geometry, self.lcm, SimulatedClock(EPOCH + s.emulator.clock_offset)))
        self.logs = {}
        if not arm_only:
            station = builder.AddNamedSystem("station", make_station(
                s, geometry, lcm=self.lcm, clock=SimulatedClock(EPOCH)).diagram)
            controller = builder.AddNamedSystem("controller", make_controller(s, geometry).diagram)
            connect_by_name(builder, station, controller)
            connect_by_name(builder, controller, station)
            for name, size in (("safety.mode", 1), ("safety.reasons", len(REASONS)),
                               ("ur5.v_cmd", 6)):
                self.logs[name] = builder.AddSystem(VectorLogSink(size, 0.002))
                builder.Connect(controller.GetOutputPort(name), self.logs[name].get_input_port())
            self.station = station
        self.diagram = builder.Build()
        self.sim = Simulator(self.diagram)
        if not arm_only:
            root = self.sim.get_mutable_context()
            self.station.GetInputPort("participant.f_hand_Th").FixValue(
                self.station.GetMyMutableContextFromRoot(root), np.zeros(3))
            # The driver is up before the trial starts (the station waits for its first
            # status when it initializes): its status at the start, sent once.
            driver = self.emulator.GetSubsystemByName("emulator_driver")
            status = driver.status(driver.GetMyContextFromRoot(root))
            self.lcm.Publish(s.hardware.ur5.status_channel, status.encode())

    def advance(self, t: float) -> None:
        self.sim.AdvanceTo(t)

    def log(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        log = self.logs[name].FindLog(self.sim.get_context())
        return log.sample_times(), log.data().T

    def first_safe(self) -> float:
        t, mode = self.log("safety.mode")
        safe = np.flatnonzero(mode[:, 0] == MODES.index("safe"))
        return t[safe[0]] if safe.size else np.inf

    def reasons_at(self, t: float) -> set[str]:
        times, flags = self.log("safety.reasons")
        row = flags[np.searchsorted(times, t)]
        return {n for n, on in zip(REASONS, row, strict=True) if on}

    def link(self) -> Ur5Link:
        """Our side of the arm outside a trial, paced by the emulator's Simulator."""
        period = self.scenario.hardware.ur5.command_period

        def pace():
            self.sim.AdvanceTo(self.sim.get_context().get_time() + period)

        return Ur5Link(self.scenario, self.lcm,
                       now=lambda: EPOCH + self.sim.get_context().get_time(), pace=pace)

    def close(self) -> None:
        self.emulator.GetSubsystemByName("netft_server").socket.close()
        if hasattr(self, "station"):
            self.station.GetSubsystemByName("ft").socket.close()


@pytest.fixture
def kits():
    made = []
    yield lambda *a, **k: made.append(Kit(*a, **k)) or made[-1]
    for kit in made:
        kit.close()


def test_protective_stop_mid_hole_is_a_latched_safe_state_at_drilling_speed(kits):
    """A protective stop 4 s into the robot's drilling (status goes on, robot_mode running,
    target_qd and the arm at zero): safe within ack_timeout and two status periods, the joint
    commands zero from then on; still safe after the stop is cleared, until the operator's
    reset; then the arm drills on."""
    kit = kits(_scenario("emulator: {protective_stop_start: 4.0, protective_stop_duration: "
                         "1.0}"))
    kit.advance(5.5)
    ack = kit.scenario.hardware.ur5.ack_timeout
    t_safe = kit.first_safe()
    assert 4.0 < t_safe <= 4.0 + ack + 2 * STATUS_PERIOD + kit.scenario.safety.period
    assert "ur5_not_running" in kit.reasons_at(t_safe)
    t, v = kit.log("ur5.v_cmd")
    assert np.max(np.abs(v[t < 4.0])) > 1e-4  # it was drilling
    assert np.all(v[t > t_safe + 0.002] == 0.0)
    _, mode = kit.log("safety.mode")
    assert mode[-1, 0] == MODES.index("safe")  # the stop is over: still latched
    send_reset(kit.scenario.hardware.operator, kit.lcm)
    kit.advance(6.5)
    t, v = kit.log("ur5.v_cmd")
    _, mode = kit.log("safety.mode")
    assert mode[-1, 0] != MODES.index("safe")
    assert np.max(np.abs(v[t > 6.0])) > 1e-4  # the arm drills again


def test_a_driver_that_skips_commands_stops_the_loop(kits):
    """Every command skipped for 0.5 s (as drake-ur-driver skips expired ones): the driver
    stops the arm after 5 empty cycles, the arm does not follow, the controller goes safe."""
    kit = kits(_scenario("emulator: {skip_commands_start: 2.0, skip_commands_duration: 0.5}"))
    kit.advance(2.5)
    ack = kit.scenario.hardware.ur5.ack_timeout
    stop = 2.0 + 5 * STATUS_PERIOD  # the driver's command_stop_limit
    assert stop < kit.first_safe() <= stop + ack + 3 * STATUS_PERIOD
    assert "ur5_not_running" in kit.reasons_at(kit.first_safe())


def test_statuses_that_arrive_late_are_stale(kits):
    """Each status reaches us 0.1 s after the driver stamped it (status_timeout 0.05 s): fresh
    by arrival, but as old as its stamp says, so the arm's stream is stale from the first."""
    kit = kits(_scenario("emulator: {status_lag: 0.1}"))
    kit.advance(0.4)
    assert kit.first_safe() <= 0.1 + 2 * STATUS_PERIOD
    assert "ur5_stale" in kit.reasons_at(kit.first_safe())


@pytest.mark.parametrize("text, why", [
    ("emulator: {clock_offset: 0.5}", "0.500 s ahead of this PC's"),
    ("emulator: {clock_offset: -0.2}", "0.200 s behind this PC's"),
    ("emulator: {control_mode: position}", "--control_mode=velocity"),
    ("emulator: {protective_stop_start: 0.0, protective_stop_duration: 10.0}",
     "is not executing the commands"),
    ("emulator: {start_offset: [0.0, 0.05, 0.0, 0.0, 0.0, 0.0]}",  # 2 cm back from the entry
     r"0\.05\d* rad from q0 at joint 1 \(shoulder_lift_joint\).*ortho-drake home"),
])
def test_the_start_up_check_refuses_a_kit_the_trial_cannot_run_on(kits, text, why):
    kit = kits(_scenario(text), arm_only=True)
    with pytest.raises(HardwareError, match=why):
        startup_check(kit.link(), task_geometry(kit.scenario).q0)


def test_the_start_up_check_passes_a_kit_in_order_and_leaves_the_arm_at_q0(kits):
    kit = kits(_scenario(), arm_only=True)
    link = kit.link()
    q0 = task_geometry(kit.scenario).q0
    startup_check(link, q0)  # the probe turns the last joint and back
    check_home(link, q0)


def test_homing_brings_the_arm_to_q0_within_the_speed_limits(kits):
    # Left 35 mm back from the entry point, turned and off to the side.
    kit = kits(_scenario("emulator: {start_offset: [0.03, 0.06, 0.02, 0.02, 0.0, 0.3]}, "
                         "safety: {tool_speed_limit: 0.05}", ur5="home_speed: 0.2"),
               arm_only=True)
    link = kit.link()
    q0 = task_geometry(kit.scenario).q0
    link.wait_for_status()
    speeds = []
    tick = link.tick

    def watched(v):
        speeds.append((np.max(np.abs(v)), np.linalg.norm(tip_state(link.q, v)[1])))
        tick(v)

    link.tick = watched
    link.move_to(q0)
    check_home(link, q0)
    joint, tip = np.array(speeds).T
    assert np.max(joint) <= 0.2 + 1e-12 and np.max(tip) <= 0.05 + 1e-9
    assert np.max(np.abs(link.target_qd())) == 0.0  # stopped there


def test_the_calibration_recovers_a_known_offset_mass_and_centre_of_mass(kits, tmp_path):
    """The emulated Mini40 with an unloaded offset; the tool the model's drill. Told nothing
    (no offset, a wrong mass and centre of mass), the calibration finds them."""
    offset = [1.2, -0.7, 3.1, 0.02, -0.015, 0.004]
    kit = kits(_scenario(f"ft_sensor: {{offset: {offset}}}, "
                         "tool: {mass: 0.4, com_S: [0, 0, 0]}, safety: {tool_speed_limit: 0.2}",
                         ur5="home_speed: 0.5"),
               arm_only=True)
    geometry = task_geometry(kit.scenario)
    reader = NetFtReader(kit.scenario.hardware.ft)
    result = calibrate(kit.link(), reader, geometry.q0, geometry.X_WT, np.eye(3),
                       log=lambda message: None)
    model = ur5_model()
    assert np.max(np.abs(result.offset_S[:3] - offset[:3])) <= 0.05
    assert result.mass == pytest.approx(model.tool_mass, rel=0.02)
    assert np.linalg.norm(result.com_S - model.p_SScm) <= 0.002
    result.write(tmp_path / "cal.yaml")
    told = tool_parameters(ToolConfig(calibration=str(tmp_path / "cal.yaml")))
    assert told.mass == result.mass and np.array_equal(told.offset_S, result.offset_S)


def test_the_fit_is_exact_on_noiseless_readings_and_refuses_poses_that_do_not_tilt():
    rng = np.random.default_rng(0)
    rotations = []
    for _ in range(6):
        q = rng.standard_normal(4)
        rotations.append(np.array(_rotation(q / np.linalg.norm(q))))
    mass, com, offset = 0.73, np.array([0.01, -0.02, 0.09]), rng.standard_normal(6)
    g = np.array([0.0, 0.0, -9.81])
    wrenches = []
    for R_SW in rotations:
        g_S = R_SW @ g
        wrenches.append(np.r_[mass * g_S + offset[:3], np.cross(com, mass * g_S) + offset[3:]])
    result = fit(np.array(wrenches), np.array(rotations))
    assert result.mass == pytest.approx(mass, rel=1e-12)
    np.testing.assert_allclose(result.com_S, com, atol=1e-12)
    np.testing.assert_allclose(result.offset_S, offset, atol=1e-12)
    with pytest.raises(ValueError, match="tilt the wrist more"):
        fit(np.array(wrenches[:1] * 3), np.array(rotations[:1] * 3))


def _rotation(q):
    return RotationMatrix(Quaternion(q)).matrix()


def test_home_dry_run_prints_q0_and_moves_nothing(capsys):
    from ortho_drake.cli import main

    assert main(["home", "--dry-run"]) == 0
    line = capsys.readouterr().out.splitlines()[0]
    q0 = task_geometry(load_scenario()).q0
    assert line.startswith("q0 (rad): shoulder_pan_joint ")
    values = [float(part.split()[1]) for part in line.split(": ", 1)[1].split(", ")]
    np.testing.assert_allclose(values, q0, atol=1e-6)


@pytest.mark.parametrize("argv, why", [
    (["home"], "home: hardware.ur5 is the simulated arm"),
    (["ft-calibrate"], "ft-calibrate: hardware.ur5 is the simulated arm"),
    (["simulate", "--scenario_text", "{tool: {calibration: no_such_file.yaml}}"],
     "tool.calibration = 'no_such_file.yaml': cannot be read"),
])
def test_hardware_commands_refuse_what_cannot_work_in_one_line(capsys, tmp_path, argv, why):
    from ortho_drake.cli import main

    assert main([*argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert why in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_ft_calibrate_refuses_poses_that_are_not_joint_configurations(capsys, tmp_path):
    from ortho_drake.cli import main

    poses = tmp_path / "poses.yaml"
    poses.write_text("[[0.1, 0.2, 0.3]]\n")
    assert main(["ft-calibrate", "--poses", str(poses), "--out", str(tmp_path)]) == 2
    assert "each pose must be 6 finite joint angles" in capsys.readouterr().err


def test_a_calibration_file_that_is_not_one_is_named_with_what_is_wrong(tmp_path):
    from ortho_drake.config.scenario import ScenarioError

    bad = tmp_path / "cal.yaml"
    bad.write_text("mass: 0.6\ncom_S: [0, 0]\noffset_S: [0, 0, 0, 0, 0, 0]\n")
    with pytest.raises(ScenarioError, match=r"com_S = \[0, 0\]: must be 3 finite number"):
        tool_parameters(ToolConfig(calibration=str(bad)))
    bad.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(ScenarioError, match="not a YAML calibration file"):
        tool_parameters(ToolConfig(calibration=str(bad)))


def test_a_hardware_run_reports_what_latched_and_each_status_bit_the_box_sent():
    from ortho_drake.cli import _safety_report
    from ortho_drake.hardware.netft_rdt import SATURATED_WORD

    t = np.arange(0.0, 3.0, 0.01)
    reasons = np.zeros((t.size, len(REASONS)))
    reasons[t >= 1.0, REASONS.index("ur5_not_running")] = 1.0
    reasons[:, REASONS.index("feed_lead")] = 1.0  # a limit acting: not a latch
    ft_status = np.zeros((t.size, 6))
    ft_status[t >= 2.0, 1] = SATURATED_WORD
    lines = _safety_report({"t": t, "safety_reasons": reasons, "ft_status": ft_status})
    assert lines == ["ur5_not_running from 1.000 s",
                     "Net F/T status word 0x80020000 from 2.000 s: bit 31: error summary "
                     "(another bit is set) (reported); bit 17: transducer saturation or A/D "
                     "error (fault)"]
