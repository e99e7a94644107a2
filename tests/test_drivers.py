"""Hardware drivers: the LCM types, the UR5 over LCM (in-process memq), the Net F/T RDT stream
(a server in the test, on 127.0.0.1)."""

import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import Gates, supervisor_alone
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.lcm import LcmInterfaceSystem
from pydrake.systems.primitives import ConstantVectorSource, VectorLogSink

import ortho_drake.hardware.lcmtypes as lcmtypes
from ortho_drake.builders.station import add_ur5_hardware
from ortho_drake.config.scenario import EmulatorConfig, ScenarioError, load_scenario
from ortho_drake.hardware.clock import SimulatedClock
from ortho_drake.hardware.lcmtypes.drake_ur_driver import lcmt_ur_command, lcmt_ur_status
from ortho_drake.hardware.netft_rdt import (
    RECORD,
    REQUEST,
    SATURATED_WORD,
    STATUS_FIELDS,
    NetFtReceiver,
    describe_status,
)
from ortho_drake.hardware.ur5_emulator import COUNTS, add_ur5_lcm_emulator, emulated_arm
from ortho_drake.hardware.ur5_lcm import Ur5CommandSender, add_ur5_lcm_driver
from ortho_drake.patient.geometry import task_geometry

LCM_DIR = Path(lcmtypes.__file__).parent
# Both sides of an in-process test on the Simulator's clock, at today's wall-clock epoch (the
# driver's utime is microseconds since 1970, as drake-ur-driver's system_clock).
EPOCH = 1.8e9


def test_shipped_lcm_python_is_lcm_gens_output(tmp_path):
    # The PyPI lcm package installs lcm-gen next to the interpreter.
    lcm_gen = Path(sys.executable).parent / "lcm-gen"
    lcm_gen = str(lcm_gen) if lcm_gen.exists() else shutil.which("lcm-gen")
    sources = sorted(str(p) for p in LCM_DIR.glob("*.lcm"))
    subprocess.run([lcm_gen, "-p", "--ppath", str(tmp_path), *sources], check=True)
    generated = sorted(tmp_path.glob("*/*.py"))
    assert {p.parent.name for p in generated} == {"drake_ur_driver", "ortho_drake_lcm"}
    for path in generated:
        shipped = LCM_DIR / path.parent.name / path.name
        assert path.read_text() == shipped.read_text(), shipped


def test_ur_types_have_drake_ur_drivers_fingerprints_and_layout():
    # The base hashes lcm-gen computes from drake-ur-driver's own .lcm files (field names,
    # types and array sizes written as DOF / nTCP); the fingerprint is the hash rotated by 1.
    def fingerprint(base):
        return ((base << 1) & (2**64 - 1)) | (base >> 63)

    assert lcmt_ur_command._get_hash_recursive([]) == fingerprint(0x2E82B6EB6DAAD9C2)
    assert lcmt_ur_status._get_hash_recursive([]) == fingerprint(0xB95DB4552C9ED92B)
    command = lcmt_ur_command()
    assert len(command.encode()) == 8 + 8 + 4 * 6 * 8 + 1  # fingerprint, utime, 4 x 6, mode
    status = lcmt_ur_status()
    assert len(status.encode()) == 8 + 8 + 12 * 6 * 8 + 4 + 8
    assert (command.kStatusOnly, command.kVelocity, command.kPosition, command.kTCPPose,
            command.kTCPVelocity) == (0, 1, 2, 3, 4)
    assert status.kRunning == 7


def _driver_and_emulator(v_cmd):
    """The driver and the emulated arm in one Diagram, connected only through memq LCM."""
    s = load_scenario(scenario_text="{hardware: {ur5: !LcmUr5Driver {startup_timeout: 0.0}, "
                                    "ft: !NetFtDriver {}}}")
    q0 = task_geometry(s).q0
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm))
    clock = SimulatedClock(EPOCH)
    driver = add_ur5_lcm_driver(builder, s.hardware.ur5, lcm, period=0.001, clock=clock)
    ur5 = add_ur5_hardware(builder, emulated_arm(s), q0)
    receiver = add_ur5_lcm_emulator(builder, s, ur5, lcm, clock)
    source = builder.AddSystem(ConstantVectorSource(np.asarray(v_cmd, float)))
    builder.Connect(source.get_output_port(), driver["ur5.v_cmd"])
    logs = {}
    for name, port in (("q", driver["ur5.q_measured"]), ("v", driver["ur5.v_measured"]),
                       ("status", driver["ur5.status"]),
                       ("x", ur5.plant.get_state_output_port(ur5.instance)),
                       ("counts", receiver.GetOutputPort("counts"))):
        logs[name] = builder.AddSystem(VectorLogSink(port.size(), 0.001))
        builder.Connect(port, logs[name].get_input_port())
    return builder.Build(), lcm, logs, q0


def test_ur5_over_lcm_moves_the_emulated_arm_and_reads_it_back():
    v = np.array([0.02, -0.01, 0.0, 0.0, 0.0, 0.01])
    diagram, lcm, logs, q0 = _driver_and_emulator(v)
    commands = []
    lcm.Subscribe("UR_ROBOT_COMMAND", lambda data: commands.append(lcmt_ur_command.decode(data)))
    sim = Simulator(diagram)
    sim.AdvanceTo(1.0)
    ctx = sim.get_context()

    def log(name):
        return logs[name].FindLog(ctx).data().T

    # What the driver sends is velocity mode with v, at the command period (8 ms).
    assert len(commands) == pytest.approx(1.0 / 0.008, abs=2)
    assert all(c.control_mode_expected == lcmt_ur_command.kVelocity for c in commands)
    np.testing.assert_array_equal(commands[-1].joint_velocity, v)
    assert np.diff([c.utime for c in commands]).tolist() == [8000] * (len(commands) - 1)
    assert commands[0].utime == EPOCH * 1e6  # on the clock, since the epoch
    # The emulated arm follows it (speedj ramp, then the commanded speed) ...
    x = log("x")
    np.testing.assert_allclose(x[-1, 6:], v, atol=2e-4)
    # ... and the driver reads the arm back from the status stream: within one status period
    # (8 ms, the RTDE's 125 Hz) of motion of the emulated arm's own state.
    q = log("q")
    assert np.isnan(q[0]).all() or np.allclose(q[0], q0)
    lag = np.max(np.abs(q[-1] - x[-1, :6]))
    assert lag <= 0.008 * np.max(np.abs(v)) + 1e-6
    status = log("status")[-1]
    assert status[0] <= 0.008 + 1e-9 and status[1] == 7  # fresh, running
    assert status[2] == pytest.approx(1.0 / 0.008, abs=2) and status[3] == 0
    # The emulated driver takes every command and the arm follows: the unexecuted time
    # never exceeds the two status periods between looks.
    assert np.max(log("status")[:, 4]) <= 0.016
    counts = dict(zip(COUNTS, log("counts")[-1], strict=True))
    assert counts["taken"] == len(commands) and counts["bad"] == counts["expired"] == 0


def _driver_alone(v_cmd):
    """The UR5 LCM driver on memq, commanding a constant v_cmd, with no robot behind it."""
    s = load_scenario(scenario_text="{hardware: {ur5: !LcmUr5Driver {startup_timeout: 0.0}, "
                                    "ft: !NetFtDriver {}}}")
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm))
    driver = add_ur5_lcm_driver(builder, s.hardware.ur5, lcm, period=0.001,
                                clock=SimulatedClock())
    source = builder.AddNamedSystem("v_cmd", ConstantVectorSource(np.asarray(v_cmd, float)))
    builder.Connect(source.get_output_port(), driver["ur5.v_cmd"])
    return builder.Build(), lcm, driver, s


def test_bad_status_messages_are_counted_and_dropped():
    diagram, lcm, driver, _ = _driver_alone(np.zeros(6))
    sim = Simulator(diagram)
    ctx = sim.get_context()

    def read():
        q, status = driver["ur5.q_measured"], driver["ur5.status"]
        return (q.Eval(diagram.GetSubsystemContext(q.get_system(), ctx)).copy(),
                status.Eval(diagram.GetSubsystemContext(status.get_system(), ctx)))

    q, status = read()
    assert np.isnan(q).all() and status[2:4].tolist() == [0, 0]  # nothing yet: q unknown
    good = lcmt_ur_status()
    good.joint_position = [0.1, -1.0, 1.2, 0.0, 0.3, 0.0]
    good.robot_mode = 7
    lcm.Publish("UR_ROBOT_STATUS", good.encode())
    sim.AdvanceTo(0.002)
    q, status = read()
    np.testing.assert_array_equal(q, good.joint_position)
    # A command on the status channel (wrong fingerprint), a truncated status, garbage, and a
    # status with a NaN joint: each counted bad, none reaches q, the loop goes on.
    nan_status = lcmt_ur_status()
    nan_status.joint_position = [np.nan] * 6
    for data in (lcmt_ur_command().encode(), good.encode()[:40], b"\x00junk",
                 nan_status.encode()):
        lcm.Publish("UR_ROBOT_STATUS", data)
        sim.AdvanceTo(ctx.get_time() + 0.002)
    q, status = read()
    np.testing.assert_array_equal(q, good.joint_position)
    assert status[2:4].tolist() == [1, 4]
    # The status ages while no good one comes: at the last poll (1 ms ago), from its own stamp
    # (utime 0), which is older than its arrival (seen at the 1 ms poll).
    assert status[0] == pytest.approx(ctx.get_time() - 0.001, abs=1e-9)


def test_non_finite_velocity_is_sent_as_zero():
    message = Ur5CommandSender.command(1.5, [0.1, np.nan, 0, 0, 0, 0])
    assert message.joint_velocity == [0.0] * 6 and message.utime == 1_500_000


def test_net_ft_status_words_name_each_bit_as_the_manual_does():
    """ATI's system status code: saturation (17) and the gauge faults are faults; the summary
    bit (31), a latched monitor (16) and the other interfaces' errors are reported."""
    from ortho_drake.hardware.netft_rdt import FAULT_BITS

    assert describe_status(0) == []
    assert describe_status(SATURATED_WORD) == [
        "bit 31: error summary (another bit is set) (reported)",
        "bit 17: transducer saturation or A/D error (fault)"]
    assert describe_status(0x80010000)[1] == "bit 16: monitor condition latched (reported)"
    assert describe_status(1 << 9) == ["bit 9: excessive strain gage excitation current (fault)"]
    assert describe_status(1 << 15) == ["bit 15: undocumented bit (fault)"]
    # The supervisor's ft_fault: every fault bit but saturation (which stops the feed).
    assert FAULT_BITS & (1 << 9) and FAULT_BITS & (1 << 15)
    assert not FAULT_BITS & ((1 << 17) | (1 << 16) | (1 << 31) | (1 << 1) | (1 << 20))


def _emulated_driver(scenario_text: str = ""):
    """The emulated drake-ur-driver and arm alone on memq, on a simulated clock at EPOCH."""
    s = load_scenario(scenario_text="{hardware: {ur5: !LcmUr5Driver {}, ft: !NetFtDriver {}}"
                                    + (f", {scenario_text}" if scenario_text else "") + "}")
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm))
    ur5 = add_ur5_hardware(builder, emulated_arm(s), task_geometry(s).q0)
    emulator = add_ur5_lcm_emulator(builder, s, ur5, lcm, SimulatedClock(EPOCH))
    sim = Simulator(builder.Build())
    context = emulator.GetMyContextFromRoot(sim.get_mutable_context())

    def send(v, age=0.0, mode=lcmt_ur_command.kVelocity):
        """A command stamped ``age`` s before the emulated driver's clock says it is now."""
        message = Ur5CommandSender.command(EPOCH + sim.get_context().get_time() - age, v)
        message.control_mode_expected = mode
        lcm.Publish("UR_ROBOT_COMMAND", message.encode())

    def read():
        counts = emulator.GetOutputPort("counts").Eval(context)
        return (emulator.GetOutputPort("v_cmd").Eval(context).copy(),
                dict(zip(COUNTS, counts, strict=True)))

    return sim, send, read


def test_emulated_driver_takes_only_fresh_velocity_commands_and_stops_as_drake_ur_driver():
    """drake-ur-driver's getCommandMessage and handleCommandMessage: a command is taken only
    in the driver's control mode and within expire_sec of its clock; it is repeated for
    command_stop_limit - 1 empty 8 ms cycles, then the arm stops at stopj's 4 rad/s^2."""
    sim, send, read = _emulated_driver()
    v = np.full(6, 0.05)
    send(v)  # before the start: the driver's first cycle, at 0 ms, writes it
    sim.AdvanceTo(0.0005)
    assert read()[0].tolist() == v.tolist() and read()[1]["taken"] == 1
    # Stamped 0.15 s ago (expire_sec 0.1), or 0.15 s in the future (a fast clock): skipped.
    for age in (0.15, -0.15):
        send(2 * v, age=age)
        sim.AdvanceTo(sim.get_context().get_time() + 0.008)
        assert read()[0].tolist() == v.tolist()
    assert read()[1]["expired"] == 2
    send(2 * v, mode=lcmt_ur_command.kPosition)  # the driver runs in velocity mode
    sim.AdvanceTo(sim.get_context().get_time() + 0.008)
    assert read()[0].tolist() == v.tolist() and read()[1]["wrong_mode"] == 1
    # The last taken command was written at 0 ms; it is repeated through the cycles at 8,
    # 16, 24, 32 ms (the skipped ones came in between), and the fifth empty cycle, at 40 ms,
    # stops.
    sim.AdvanceTo(0.0395)
    assert read()[0].tolist() == v.tolist()
    sim.AdvanceTo(0.0405)
    stopping = np.max(read()[0])
    assert stopping < 0.05
    sim.AdvanceTo(0.0505)
    assert stopping - np.max(read()[0]) == pytest.approx(4.0 * 0.010, abs=1e-12)
    sim.AdvanceTo(0.07)
    assert np.all(read()[0] == 0.0)
    send(v)  # a fresh command: the driver writes again
    sim.AdvanceTo(0.0805)
    assert read()[0].tolist() == v.tolist()


def test_an_emulated_driver_in_position_mode_takes_none_of_our_commands():
    sim, send, read = _emulated_driver("emulator: {control_mode: position}")
    for _ in range(10):
        send(np.full(6, 0.05))
        sim.AdvanceTo(sim.get_context().get_time() + 0.008)
    v, counts = read()
    assert np.all(v == 0.0) and counts["taken"] == 0 and counts["wrong_mode"] == 10


class _RdtServer:
    """A Net F/T box's RDT side on 127.0.0.1, for the test: records the requests it gets and
    sends the datagrams it is told to the requester."""

    def __init__(self):
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind(("127.0.0.1", 0))
        self.socket.settimeout(2.0)
        self.port = self.socket.getsockname()[1]
        self.requests, self.client = [], None

    def receive_requests(self, n):
        for _ in range(n):
            data, self.client = self.socket.recvfrom(64)
            self.requests.append(REQUEST.unpack(data))

    def send(self, *datagrams):
        for data in datagrams:
            self.socket.sendto(data, self.client)
        time.sleep(0.05)  # on loopback, delivered long before this


def _record(sequence, counts, status=0):
    return RECORD.pack(sequence, sequence + 100, status, *counts)


def test_net_ft_driver_reads_rdt_counts_as_newtons_and_counts_what_goes_wrong():
    server = _RdtServer()
    config = load_scenario(scenario_text=(
        f"{{hardware: {{ur5: !LcmUr5Driver {{}}, ft: !NetFtDriver {{address: 127.0.0.1, "
        f"port: {server.port}, "
        "counts_per_force: 1000000, counts_per_torque: 2000000, bias_at_start: true}}}")
    ).hardware.ft
    receiver = NetFtReceiver(config, period=0.001, clock=SimulatedClock())
    sim = Simulator(receiver)
    ctx = sim.get_mutable_context()
    try:
        sim.Initialize()
        server.receive_requests(2)
        assert server.requests == [(0x1234, 0x0042, 0), (0x1234, 0x0002, 0)]  # bias, stream
        assert np.isnan(receiver.GetOutputPort("wrench_S").Eval(ctx)).all()
        counts = [1_500_000, -2_000_000, 5_000_000, 100_000, -200_000, 400_000]
        server.send(_record(1, counts))
        sim.AdvanceTo(0.002)
        np.testing.assert_allclose(receiver.GetOutputPort("wrench_S").Eval(ctx),
                                   [1.5, -2.0, 5.0, 0.05, -0.1, 0.2])
        # 2 arrives, 3 is lost, 5 overtakes 4 (4 is late and dropped), then a short datagram
        # and a long one; and the box flags saturation in 5's status word.
        server.send(_record(2, counts), _record(5, [0, 0, 240_000_000, 0, 0, 0],
                                                status=SATURATED_WORD),
                    _record(4, counts), b"\x12\x34", b"x" * 37)
        sim.AdvanceTo(0.004)
        np.testing.assert_allclose(receiver.GetOutputPort("wrench_S").Eval(ctx),
                                   [0, 0, 240.0, 0, 0, 0])
        assert receiver.GetOutputPort("saturated").Eval(ctx)[0] == 1.0
        status = dict(zip(STATUS_FIELDS, receiver.GetOutputPort("status").Eval(ctx),
                          strict=True))
        assert (status["records"], status["bad"], status["gaps"], status["late"]) == (3, 2, 2, 1)
        assert status["status_word"] == SATURATED_WORD
        # A monitor threshold latched (bit 16, with the summary bit 31) is no saturation.
        server.send(_record(6, counts, status=0x80010000))
        sim.AdvanceTo(0.006)
        assert receiver.GetOutputPort("saturated").Eval(ctx)[0] == 0.0
        assert receiver.GetOutputPort("status").Eval(ctx)[1] == 0x80010000
        sim.AdvanceTo(0.050)  # no record for 44 ms: the reading is that old
        assert receiver.GetOutputPort("status").Eval(ctx)[0] == pytest.approx(0.045, abs=1e-9)
        # Silent for longer than the retry interval (a box that restarted): the driver asks
        # it to stream again, and takes its records from sequence 1 again.
        sim.AdvanceTo(0.6)
        server.receive_requests(1)
        assert server.requests[-1] == (0x1234, 0x0002, 0)
        server.send(_record(1, counts))
        sim.AdvanceTo(0.602)
        np.testing.assert_allclose(receiver.GetOutputPort("wrench_S").Eval(ctx)[:3],
                                   [1.5, -2.0, 5.0])
        receiver.stop()
        server.receive_requests(1)
        assert server.requests[-1] == (0x1234, 0x0000, 0)
    finally:
        receiver.socket.close()
        server.socket.close()


def test_the_controller_drives_a_real_world_station_by_port_name():
    """The hardware station (UR5 over LCM, Mini40 over RDT) under the unchanged controller at
    w = 1: the emulated arm (memq LCM, in the same Diagram) follows the affine map's target,
    and the controller reads the device ports the drivers fill."""
    from ortho_drake.builders.controller import make_controller
    from ortho_drake.builders.station import make_station
    from ortho_drake.builders.trial import connect_by_name
    from ortho_drake.gaze.sample import EYE_STATE_SIZE
    from ortho_drake.systems.station.ft_sensor import FtTransducer

    server = _RdtServer()
    s = load_scenario(scenario_text=(
        "{setting: robot, hardware: {ur5: !LcmUr5Driver {startup_timeout: 0.0}, "
        # One record is sent below: the reading must stay fresh for the whole run.
        f"ft: !NetFtDriver {{address: 127.0.0.1, port: {server.port}, timeout: 10.0}}}}}}"))
    geometry = task_geometry(s)
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    clock = SimulatedClock(EPOCH)
    station = builder.AddNamedSystem("station", make_station(s, geometry, lcm=lcm,
                                                             clock=clock).diagram)
    controller = builder.AddNamedSystem("controller", make_controller(s, geometry).diagram)
    connect_by_name(builder, station, controller)
    connect_by_name(builder, controller, station)
    ur5 = add_ur5_hardware(builder, emulated_arm(s), geometry.q0)
    add_ur5_lcm_emulator(builder, s, ur5, lcm, clock)
    arm = builder.AddSystem(VectorLogSink(12, 0.01))
    builder.Connect(ur5.plant.get_state_output_port(ur5.instance), arm.get_input_port())
    target = builder.AddSystem(VectorLogSink(3, 0.01))
    builder.Connect(controller.GetOutputPort("map.p_WD_des"), target.get_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    sctx = station.GetMyContextFromRoot(ctx)
    station.GetInputPort("participant.f_hand_Th").FixValue(sctx, np.zeros(3))
    eye = np.zeros(EYE_STATE_SIZE)
    eye[0], eye[5], eye[11] = -1.0, 1.0, 1.0  # no sample yet: the headset's placeholder
    station.GetInputPort("participant.eye").FixValue(sctx, eye)
    # The arm's driver is up before the controller starts (as drake-ur-driver is): its first
    # status is there when the run initializes.
    first = lcmt_ur_status()
    first.joint_position, first.robot_mode = geometry.q0.tolist(), 7
    first.utime = int(EPOCH * 1e6)
    lcm.Publish("UR_ROBOT_STATUS", first.encode())
    try:
        sim.Initialize()
        server.receive_requests(1)
        # The box streams what the sensor sees of the tool at rest (no bone: nothing else).
        wrench = FtTransducer(s.ft_sensor).wrench(np.zeros(6), geometry.q0)
        server.send(_record(1, np.round(wrench * 1e6).astype(int).tolist()))
        sim.AdvanceTo(2.0)
    finally:
        server.socket.close()
        station.GetSubsystemByName("ft").socket.close()
    f_sensor = controller.GetOutputPort("estimate.f_sensor_T").Eval(
        controller.GetMyContextFromRoot(ctx))
    np.testing.assert_allclose(f_sensor, 0.0, atol=1e-5)  # the weight compensated, no bone
    from ortho_drake.robot.ur5_fk import tip_state

    x = arm.FindLog(ctx).data().T
    p_des = target.FindLog(ctx).data().T
    tips = np.array([tip_state(q, np.zeros(6))[0] for q in x[:, :6]])
    moved = tips[-1] - tips[0]
    axis = geometry.X_WT.rotation().col(2)
    # At w = 1 the handle goes down the drilling axis and the arm with it (no bone to stop
    # it here), tracking the target to within a millimetre, along the plan.
    assert moved @ axis > 1e-4
    assert np.linalg.norm(moved - (moved @ axis) * axis) < 1e-5
    assert np.max(np.linalg.norm(tips[50:] - p_des[50:], axis=1)) < 1e-3


def test_supervisor_latches_each_stale_stream_until_reset():
    from ortho_drake.systems.controller.safety import REASONS

    hardware = load_scenario(scenario_text="{hardware: {ft: {timeout: 0.01}}}").hardware
    watchdog, sim, ctx, _ = supervisor_alone(hardware=hardware)

    def step(ur5_age, ft_age, mode=7.0, reset=0.0, ur5_good=1.0, ft_records=1.0,
             gaze_age=0.0, gaze_good=1.0, unacknowledged=0.0):
        watchdog.GetInputPort("ur5.status").FixValue(ctx, [ur5_age, mode, ur5_good, 0.0,
                                                            unacknowledged])
        watchdog.GetInputPort("ft.status").FixValue(ctx, [ft_age, 0.0, ft_records, 0, 0, 0])
        watchdog.GetInputPort("gaze.status").FixValue(ctx, [gaze_age, gaze_good, 0.0, 0.0, 0.0])
        watchdog.GetInputPort("reset").FixValue(ctx, [reset])
        sim.AdvanceTo(ctx.get_time() + 0.002)
        flags = watchdog.GetOutputPort("reasons").Eval(ctx)
        return float(watchdog.GetOutputPort("mode").Eval(ctx)[0] == 3.0), dict(zip(
            REASONS, flags, strict=True))

    assert step(0.008, 0.001) == (0.0, dict.fromkeys(REASONS, 0.0))
    # (the ages are infinite before a stream's first message: that is not a non-finite fault)
    assert step(0.049, 0.0099)[0] == 0.0  # just inside both limits
    safe, flags = step(0.051, 0.001)
    assert safe == 1.0 and flags["ur5_stale"] == 1.0 and flags["ft_stale"] == 0.0
    safe, flags = step(0.001, 0.001)  # fresh again: still latched
    assert safe == 1.0 and flags["ur5_stale"] == 1.0
    assert step(0.001, 0.001, reset=1.0)[0] == 0.0  # reset with the rule clear
    safe, flags = step(0.001, 0.02, reset=1.0)  # a reset does not clear a rule that holds
    assert safe == 1.0 and flags["ft_stale"] == 1.0
    assert step(0.001, 0.001, reset=1.0)[0] == 0.0
    safe, flags = step(0.001, 0.001, mode=5.0)  # robot idle (protective stop, e-stop)
    assert safe == 1.0 and flags["ur5_not_running"] == 1.0
    assert step(0.001, 0.001, reset=1.0)[0] == 0.0
    safe, flags = step(0.001, 0.001, unacknowledged=0.15)  # the arm ignores our commands
    assert safe == 1.0 and flags["ur5_not_running"] == 1.0
    assert step(0.001, 0.001, reset=1.0)[0] == 0.0
    safe, flags = step(0.001, 0.001, gaze_age=0.25)  # the headset silent for 0.25 s
    assert safe == 1.0 and flags["gaze_stale"] == 1.0
    assert step(0.001, 0.001, reset=1.0)[0] == 0.0
    # No stream at all: tolerated until the startup timeout (5 s), then stale.
    silent = dict(ur5_good=0.0, ft_records=0.0, gaze_age=np.inf, gaze_good=0.0)
    assert step(np.inf, np.inf, **silent)[0] == 0.0
    sim.AdvanceTo(5.005)
    safe, flags = step(np.inf, np.inf, **silent)
    assert safe == 1.0
    assert flags["ur5_stale"] == flags["ft_stale"] == flags["gaze_stale"] == 1.0


def test_gaze_over_lcm_reaches_the_port_and_bad_samples_are_dropped():
    from pydrake.systems.lcm import LcmSubscriberSystem

    from ortho_drake.hardware.gaze_lcm import GazeLcmReceiver, gaze_message
    from ortho_drake.hardware.raw_lcm import RawLcmMessage
    from ortho_drake.systems.station.gaze_replay import load_gaze_csv

    samples = load_gaze_csv("example_gaze.csv")  # the shipped recording
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm))
    subscriber = builder.AddSystem(LcmSubscriberSystem.Make("GAZE_SAMPLE", RawLcmMessage, lcm))
    receiver = builder.AddSystem(GazeLcmReceiver(0.001, SimulatedClock()))
    builder.Connect(subscriber.get_output_port(), receiver.get_input_port())
    sim = Simulator(builder.Build())
    ctx = receiver.GetMyContextFromRoot(sim.get_mutable_context())
    sample, status = receiver.GetOutputPort("sample"), receiver.GetOutputPort("status")
    assert sample.Eval(ctx)[0] == -1.0 and sample.Eval(ctx)[1] == 0.0  # the placeholder
    for row in samples[:5]:
        lcm.Publish("GAZE_SAMPLE", gaze_message(row).encode())
        sim.AdvanceTo(sim.get_context().get_time() + 0.002)
        np.testing.assert_array_equal(sample.Eval(ctx), row)  # field for field
    # Bad: garbage, a valid sample with a zero quaternion, one with a NaN direction, an old
    # timestamp. None reaches the port; each is counted.
    zero_q, nan_dir, old = samples[5].copy(), samples[5].copy(), samples[0].copy()
    zero_q[1], zero_q[5:9] = 1.0, 0.0
    nan_dir[1], nan_dir[12] = 1.0, np.nan
    for data in (b"junk", gaze_message(zero_q).encode(), gaze_message(nan_dir).encode(),
                 gaze_message(old).encode()):
        lcm.Publish("GAZE_SAMPLE", data)
        sim.AdvanceTo(sim.get_context().get_time() + 0.002)
    np.testing.assert_array_equal(sample.Eval(ctx), samples[4])
    age, good, bad, uncalibrated, unlocated = status.Eval(ctx)
    assert (good, bad, uncalibrated, unlocated) == (5, 4, 0, 0)
    assert age == pytest.approx(0.008, abs=1e-9)


def test_shared_station_with_the_headset_over_lcm_has_its_ports():
    from ortho_drake.builders.controller import make_controller
    from ortho_drake.builders.station import make_station

    s = load_scenario(scenario_text="{setting: shared, hardware: {gaze: !LcmGazeDriver {}}}")
    station = make_station(s, lcm=DrakeLcm("memq://")).diagram
    outputs = {station.get_output_port(i).get_name() for i in range(station.num_output_ports())}
    inputs = {station.get_input_port(i).get_name() for i in range(station.num_input_ports())}
    assert {"gaze.sample", "gaze.status", "truth.depth"} <= outputs  # the world still simulated
    assert "participant.eye" not in inputs
    controller = make_controller(s).diagram
    needs = {controller.get_input_port(i).get_name()
             for i in range(controller.num_input_ports())}
    # The supervisor watches every stream (a simulated one reports fresh) and the gaze's
    # because w comes from it.
    assert {"gaze.status", "ur5.status", "ft.status", "operator.reset"} <= needs
    assert controller.HasOutputPort("safety.mode")
    with pytest.raises(ScenarioError, match="gaze comes from one of them"):
        load_scenario(scenario_text="{gaze_replay: example_gaze.csv, "
                                    "hardware: {gaze: !LcmGazeDriver {}}}")


def test_omega_driver_on_the_delta_model_moves_as_the_simulated_device():
    """The driver's frames and timing, with the project's delta model behind the device
    interface (reporting in the omega.3's own frame, z up): the handle moves as the simulated
    station device does under the same command."""
    from ortho_drake.hardware.omega_sdk import OmegaDriver, SimulatedDeltaDevice
    from ortho_drake.systems.station.haptic_plant import HapticPlant

    s = load_scenario(scenario_text="{hardware: {omega: !OmegaSdkDriver {}}}")
    command = np.array([0.5, -0.3, 1.0])
    device = SimulatedDeltaDevice(s.device, s.hardware.omega.rpy_HD)
    runs = {}
    for name, system in (("driver", OmegaDriver(device, s.device, s.hardware.omega)),
                         ("model", HapticPlant(s.device))):
        sim = Simulator(system)
        ctx = sim.get_mutable_context()
        system.GetInputPort("f_cmd_Th").FixValue(ctx, command)
        if name == "model":
            system.GetInputPort("f_ext_Th").FixValue(ctx, np.zeros(3))
        sim.AdvanceTo(0.2)
        runs[name] = [system.GetOutputPort(p).Eval(ctx).copy() for p in ("x_Th", "xdot_Th")]
    # Both stepped 201 times under the same force: the same handle state, frames undone.
    for driven, modelled in zip(runs["driver"], runs["model"], strict=True):
        np.testing.assert_allclose(driven, modelled, atol=1e-12)
    assert runs["model"][0][2] > 0.001  # it did move (down, +z in T)


def test_omega_sdk_missing_says_what_to_install():
    from ortho_drake.builders.station import make_station
    from ortho_drake.hardware.omega_sdk import ForceDimensionDevice, HardwareUnavailableError

    # The SDK is not on the CI machine: building an sdk station must fail at once, saying why.
    try:
        import forcedimension_core  # noqa: F401
    except (ImportError, OSError):
        pass
    else:
        pytest.skip("the Force Dimension SDK is installed here")
    with pytest.raises(HardwareUnavailableError, match=r"pip install 'ortho-drake\[hardware\]'"):
        ForceDimensionDevice()
    with pytest.raises(HardwareUnavailableError, match="hardware.omega = !OmegaSdkDriver"):
        make_station(load_scenario(scenario_text="{hardware: {omega: !OmegaSdkDriver {}}}"))


def test_operator_reset_is_one_pulse_per_request():
    from pydrake.systems.lcm import LcmSubscriberSystem

    from ortho_drake.hardware.operator_lcm import OperatorReceiver, send_reset
    from ortho_drake.hardware.raw_lcm import RawLcmMessage

    config = load_scenario().hardware.operator
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm))
    subscriber = builder.AddSystem(LcmSubscriberSystem.Make(config.channel, RawLcmMessage, lcm))
    receiver = builder.AddSystem(OperatorReceiver(0.001))
    builder.Connect(subscriber.get_output_port(), receiver.get_input_port())
    log = builder.AddSystem(VectorLogSink(1, 0.001))
    builder.Connect(receiver.GetOutputPort("reset"), log.get_input_port())
    sim = Simulator(builder.Build())
    sim.AdvanceTo(0.01)
    send_reset(config, lcm)
    sim.AdvanceTo(0.02)
    lcm.Publish(config.channel, b"junk")
    sim.AdvanceTo(0.03)
    send_reset(config, lcm)
    sim.AdvanceTo(0.04)
    pulses = log.FindLog(sim.get_context()).data()[0]
    assert pulses.sum() == 2.0 and set(np.diff(np.flatnonzero(pulses))) == {20}
    rctx = receiver.GetMyContextFromRoot(sim.get_context())
    assert receiver.GetOutputPort("counts").Eval(rctx).tolist() == [2, 1]


def test_handle_gate_passes_the_command_until_safe_then_holds_where_the_handle_was():
    gate = Gates(hold_stiffness=1000.0)
    f = np.array([0.1, -0.2, 0.3])

    def run(x, xdot, safe, until, z_wall=1.0):
        return gate(until, f_cmd_Th=f, x_Th=x, xdot_Th=xdot, mode=[3.0 * safe],
                    z_wall_Th=[z_wall])["f_cmd_Th"]

    np.testing.assert_array_equal(run([0.0, 0.0, 0.01], [0, 0, 0.001], 0.0, 0.01), f)
    # Safe: the handle is pulled back to where it was (z = 10 mm), damped.
    out = run([0.001, 0.0, 0.012], [0.0, 0.0, 0.001], 1.0, 0.02)
    np.testing.assert_allclose(out, [-1.0, 0.0, -2.0 - 0.05], atol=1e-12)
    # Out of the safe state the hold hands over to the command over release_time (0.5 s):
    # half way after 0.25 s, then the command alone.
    hold_force = np.array([0.0, 0.0, 1000.0 * (0.01 - 0.02)])  # held at z = 10 mm
    np.testing.assert_allclose(run([0.0, 0.0, 0.02], [0, 0, 0], 0.0, 0.02 + 0.25),
                               0.5 * f + 0.5 * hold_force, atol=1e-12)
    np.testing.assert_array_equal(run([0.0, 0.0, 0.02], [0, 0, 0], 0.0, 0.03 + 0.5), f)
    # Past the depth limit the wall pushes back; the total is limited to the device's 12 N.
    out = run([0.0, 0.0, 0.021], [0, 0, 0], 0.0, 0.54, z_wall=0.02)
    np.testing.assert_allclose(out, f + [0.0, 0.0, -5.0], atol=1e-12)
    out = run([0.0, 0.0, 0.03], [0, 0, 0], 0.0, 0.55, z_wall=0.02)
    assert np.linalg.norm(out) == pytest.approx(12.0)
    np.testing.assert_allclose(out / 12.0, (f + [0, 0, -50.0]) / np.linalg.norm(
        f + [0, 0, -50.0]))
    # Nothing it needs finite: no force.
    np.testing.assert_array_equal(run([np.nan, 0.0, 0.0], [0, 0, 0], 1.0, 0.56), np.zeros(3))


def _unexecuted_times(size: float, arm: str, seconds: float = 0.5, stop_at: float = 0.1):
    """The driver's unexecuted time (ur5.status[4]) at each 8 ms status, commanding a velocity
    of ``size`` rad/s (largest joint) that changes every command period, against an arm that
    follows one period late, ramps at speedj's 4 rad/s^2, or stops at ``stop_at``."""
    diagram, lcm, driver, s = _driver_alone(np.zeros(6))
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    source = diagram.GetSubsystemByName("v_cmd")
    source_context = source.GetMyMutableContextFromRoot(root)
    driver_context = driver["ur5.status"].get_system().GetMyContextFromRoot(root)
    direction = np.array([1.0, -0.5, 0.3, 0.0, 0.2, -0.1])
    target, sent, out = np.zeros(6), [np.zeros(6)], []
    for k in range(int(round(seconds / 0.008))):
        t = k * 0.008
        command = size * (1.0 + 0.03 * k) * direction  # a new command every period
        source.get_mutable_source_value(source_context).SetFromVector(command)
        previous = sent[-1]
        if arm == "follows" or (arm == "stops" and t < stop_at):
            target = previous
        elif arm == "ramps":
            target = target + np.clip(previous - target, -4.0 * 0.008, 4.0 * 0.008)
        elif arm == "hiccups":  # the driver's PC stalls 48 ms, then shows where it stalled
            target = sent[19] if 26 <= k < 34 else previous
        else:
            target = np.zeros(6)
        if not (arm == "hiccups" and 20 <= k < 26):
            status = lcmt_ur_status()
            status.utime, status.robot_mode = int(round(t * 1e6)), 7
            status.joint_velocity_desired = target.tolist()
            lcm.Publish("UR_ROBOT_STATUS", status.encode())
        sent.append(command)
        sim.AdvanceTo(t + 0.008)
        out.append((t + 0.008, driver["ur5.status"].Eval(driver_context)[4]))
    return np.array(out), s.hardware.ur5.ack_timeout


@settings(max_examples=12, deadline=None, derandomize=True)
@given(size=st.floats(1e-4, 1.0))
def test_an_arm_that_stops_following_is_seen_within_the_ack_timeout_at_any_speed(size):
    """A protective stop (target_qd at zero, robot_mode still running) while the command
    keeps changing every 8 ms: the unexecuted time passes ack_timeout within two status
    periods of it, at drilling's 0.003 rad/s as at 1 rad/s."""
    out, ack = _unexecuted_times(size, "stops")
    fired = out[out[:, 1] > ack, 0]
    assert fired.size and fired[0] <= 0.1 + ack + 2 * 0.008
    assert np.all(out[out[:, 0] < 0.1, 1] <= 2 * 0.008)  # while it followed


@settings(max_examples=12, deadline=None, derandomize=True)
@given(size=st.floats(1e-4, 1.0), arm=st.sampled_from(["follows", "ramps"]))
def test_an_arm_that_follows_or_ramps_toward_the_command_is_never_held_against(size, arm):
    out, ack = _unexecuted_times(size, arm)
    assert np.max(out[:, 1]) <= 2 * 0.008 < ack


@pytest.mark.parametrize("size", [1e-4, 0.003, 1.0])
def test_an_arm_whose_statuses_come_late_after_a_stall_is_not_held_against(size):
    """The driver's PC stalls 48 ms (no status), then for 64 ms more shows the command
    it stalled on: late, but no fault (seen on a loaded 2-core PC; a status after a gap may
    show a command that much older)."""
    out, ack = _unexecuted_times(size, "hiccups")
    assert np.max(out[:, 1]) < ack


@pytest.mark.parametrize("channel", ["UR_ROBOT_COMMAND", "GAZE_SAMPLE", "OPERATOR_COMMAND"])
def test_every_lcm_receiver_counts_wrong_and_truncated_messages(channel):
    """Another type's message (wrong fingerprint), a truncated message and garbage on each
    LCM channel the project reads: counted as bad, the loop goes on, the port unchanged."""
    from pydrake.systems.lcm import LcmSubscriberSystem

    from ortho_drake.gaze.sample import placeholder_sample
    from ortho_drake.hardware.gaze_lcm import GazeLcmReceiver, gaze_message
    from ortho_drake.hardware.lcmtypes.ortho_drake_lcm import lcmt_operator_command
    from ortho_drake.hardware.operator_lcm import OperatorReceiver
    from ortho_drake.hardware.raw_lcm import RawLcmMessage
    from ortho_drake.hardware.ur5_emulator import DrakeUrDriverEmulator

    lcm = DrakeLcm("memq://")
    receiver, good, counts, value = {
        "UR_ROBOT_COMMAND": (DrakeUrDriverEmulator(EmulatorConfig(), 10.0, 5, lcm,
                                                   "UR_ROBOT_STATUS", 0.001, SimulatedClock()),
                             Ur5CommandSender.command(0.0, np.full(6, 0.01)),
                             lambda r, c: r.GetOutputPort("counts").Eval(c)[COUNTS.index("bad")],
                             lambda r, c: r.GetOutputPort("v_cmd").Eval(c).copy()),
        "GAZE_SAMPLE": (GazeLcmReceiver(0.001, SimulatedClock()),
                        gaze_message(np.r_[0.5, placeholder_sample()[1:]]),
                        lambda r, c: r.GetOutputPort("status").Eval(c)[2],
                        lambda r, c: r.GetOutputPort("sample").Eval(c).copy()),
        "OPERATOR_COMMAND": (OperatorReceiver(0.001), lcmt_operator_command(),
                             lambda r, c: r.GetOutputPort("counts").Eval(c)[1],
                             lambda r, c: r.GetOutputPort("reset").Eval(c).copy()),
    }[channel]
    builder = DiagramBuilder()
    builder.AddSystem(LcmInterfaceSystem(lcm))
    subscriber = builder.AddSystem(LcmSubscriberSystem.Make(channel, RawLcmMessage, lcm))
    builder.AddSystem(receiver)
    builder.Connect(subscriber.get_output_port(), receiver.get_input_port(0))
    sim = Simulator(builder.Build())
    ctx = receiver.GetMyContextFromRoot(sim.get_mutable_context())
    if channel == "UR_ROBOT_COMMAND":  # the emulated arm's state, for its status
        for name in ("state", "x_des"):
            receiver.GetInputPort(name).FixValue(ctx, np.zeros(12))
    lcm.Publish(channel, good.encode())
    sim.AdvanceTo(0.005)
    before = value(receiver, ctx)
    wrong = lcmt_ur_status() if channel != "UR_ROBOT_STATUS" else lcmt_ur_command()
    for data in (wrong.encode(), good.encode()[:-3], b"\xff" * 7):
        lcm.Publish(channel, data)
        sim.AdvanceTo(sim.get_context().get_time() + 0.002)
    assert counts(receiver, ctx) == 3
    np.testing.assert_array_equal(value(receiver, ctx), before)


@pytest.mark.parametrize("period", [0.002, 0.005])
def test_a_console_reset_clears_the_latch_whatever_millisecond_it_arrives(period):
    """The station (a real headset, so the console is read) and the controller, on one
    in-process LCM: a latched safe state, then the operator's reset request arriving at each
    millisecond of a safety period. The supervisor ticks every ``safety.period``; each request
    must reach it (a 1 ms pulse was missed at every other millisecond of the 2 ms default)."""
    from ortho_drake.builders.controller import make_controller
    from ortho_drake.builders.station import make_station
    from ortho_drake.builders.trial import connect_by_name
    from ortho_drake.hardware.operator_lcm import send_reset
    from ortho_drake.systems.controller.safety import LIMITING, MODES, R_UR5_STALE, REASONS, S_FLAGS

    s = load_scenario(scenario_text=f"{{setting: robot, safety: {{period: {period}}}, "
                                    "hardware: {gaze: !LcmGazeDriver {}}}")
    lcm = DrakeLcm("memq://")
    builder = DiagramBuilder()
    station = builder.AddNamedSystem("station", make_station(s, lcm=lcm).diagram)
    controller = builder.AddNamedSystem("controller", make_controller(s).diagram)
    connect_by_name(builder, station, controller)
    connect_by_name(builder, controller, station)
    builder.ExportInput(station.GetInputPort("participant.f_hand_Th"), "f_hand_Th")
    diagram = builder.Build()
    sim = Simulator(diagram)
    root = sim.get_mutable_context()
    diagram.GetInputPort("f_hand_Th").FixValue(root, np.zeros(3))
    law = controller.GetSubsystemByName("safety").GetSubsystemByName("law")
    law_context = law.GetMyMutableContextFromRoot(root)
    controller_context = controller.GetMyContextFromRoot(root)

    def out(name):
        return controller.GetOutputPort(name).Eval(controller_context)

    ms, missed = round(period * 1000), []
    for phase in range(ms):
        start = 0.1 + 0.05 * phase  # on both periods' grids
        sim.AdvanceTo(start + 0.00025)
        state = law_context.get_discrete_state_vector().value().copy()
        state[S_FLAGS + R_UR5_STALE] = 1.0  # as if the arm's status had gone stale
        law_context.SetDiscreteState(state)
        sim.AdvanceTo(start + period + 0.001 * phase + 0.0005)
        assert out("safety.mode")[0] == MODES.index("safe")  # latched: the arm is fresh
        send_reset(s.hardware.operator, lcm)
        sim.AdvanceTo(sim.get_context().get_time() + 2 * period)
        if {n for n, on in zip(REASONS, out("safety.reasons"), strict=True)
                if on and n not in LIMITING}:
            missed.append(phase)
    assert missed == []
