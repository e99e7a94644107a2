"""The HoloLens 2 through hl2ss (ortho_drake/hardware/hl2ss_eet.py): its packets, and the driver
against a stand-in serving them on loopback (ortho_drake/hardware/hl2ss_emulator.py)."""

import math
import time

import numpy as np
import pytest
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from ortho_drake.config.scenario import Hl2ssGazeDriver, ScenarioError, load_scenario
from ortho_drake.gaze.sample import make_sample, sample_ray
from ortho_drake.hardware.hl2ss_eet import (
    BIT_CALIBRATION,
    BIT_COMBINED,
    BIT_LEFT,
    FILETIME_UNIX,
    PACKET,
    Hl2ssEetLink,
    Hl2ssGazeReceiver,
    decode_packet,
    eet_packet,
    room_from_headset_world,
    unix_seconds,
)
from ortho_drake.hardware.hl2ss_emulator import Hl2ssHeadsetEmulator, recording_source

X_RA = room_from_headset_world(Hl2ssGazeDriver())


def _samples(n=600, rate=30.0):
    """A head turning slowly in the room, the gaze straight ahead and a little down."""
    rows = []
    for i in range(n):
        t = i / rate
        X = RigidTransform(RollPitchYaw(0.1, 0.05 * math.sin(t), 0.3 * math.sin(0.5 * t)),
                           [0.2 + 0.01 * t, -0.4, 1.6])
        d = np.array([0.0, -0.2, 1.0]) / np.linalg.norm([0.0, -0.2, 1.0])
        rows.append(make_sample(t, True, X.translation(), X.rotation(), [0.0, 0.0, 0.05], d))
    return np.array(rows)


def test_a_packet_is_168_bytes_and_its_row_vector_pose_maps_the_tracker_into_the_world():
    assert PACKET.size == 168
    # A tracker 1 m up (+y of the hl2ss world), turned -90 deg about +y: row i of P is where
    # its axis i goes ([x y z 1] P), so its +x is the world's +z, its +z the world's -x and its
    # forward (-z) the world's +x; the translation is the last row.
    P = np.array([[0, 0, 1, 0], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 1, 0, 1]], dtype=float)
    offset = 132_000_000_000_000_000
    ticks = int(1.7e9 * 1e7) + FILETIME_UNIX - offset
    packet = eet_packet(ticks, {"combined": ([0, 0, 0], [0, 0, -1])},
                        BIT_CALIBRATION | BIT_COMBINED, P)
    sample, uncalibrated, unlocated = decode_packet(packet, offset, RigidTransform(), False)
    assert unix_seconds(ticks, offset) == pytest.approx(1.7e9, abs=1e-6)
    assert sample[0] == pytest.approx(1.7e9, abs=1e-6) and sample[1] == 1.0
    assert not uncalibrated and not unlocated
    origin, direction = sample_ray(sample)
    np.testing.assert_allclose(origin, [0, 1, 0], atol=1e-6)
    np.testing.assert_allclose(direction, [1, 0, 0], atol=1e-6)


def test_validity_bits_calibration_and_lost_tracking_make_invalid_samples():
    P = np.eye(4)
    gaze = {"combined": ([0, 0, 0], [0, 0, -1]), "left": ([-0.03, 0, 0], [0, 0, -1])}
    cases = {  # validity bits, fallback -> valid, uncalibrated, unlocated
        "no calibration": (BIT_COMBINED, False, P, (0.0, True, False)),
        "no combined gaze": (BIT_CALIBRATION | BIT_LEFT, False, P, (0.0, False, False)),
        "the left eye instead": (BIT_CALIBRATION | BIT_LEFT, True, P, (1.0, False, False)),
        "lost tracking": (BIT_CALIBRATION | BIT_COMBINED, False, np.zeros((4, 4)),
                          (0.0, False, True)),
        "filler": (0, False, P, (0.0, True, False)),
    }
    for name, (bits, fallback, pose, expected) in cases.items():
        sample, uncalibrated, unlocated = decode_packet(
            eet_packet(10**15, gaze if bits else {}, bits, pose), 0, RigidTransform(), fallback)
        assert (sample[1], uncalibrated, unlocated) == expected, name
    broken = bytearray(eet_packet(10**15, gaze, BIT_CALIBRATION | BIT_COMBINED, P))
    broken[8:12] = (91).to_bytes(4, "little")  # the size field
    assert decode_packet(bytes(broken), 0, RigidTransform(), False) is None


def _run(receiver, seconds):
    builder = DiagramBuilder()
    builder.AddSystem(receiver)
    simulator = Simulator(builder.Build())
    simulator.set_target_realtime_rate(1.0)
    context = receiver.GetMyContextFromRoot(simulator.get_context())
    out = []
    while simulator.get_context().get_time() < seconds:
        simulator.AdvanceTo(simulator.get_context().get_time() + 0.01)
        out.append((receiver.GetOutputPort("sample").Eval(context).copy(),
                    receiver.GetOutputPort("status").Eval(context).copy()))
    return out


@pytest.fixture
def headset():
    samples = _samples()
    with Hl2ssHeadsetEmulator(recording_source(samples, time.time()), X_RA) as emulator:
        yield emulator, samples


def _config(emulator, **fields):
    return Hl2ssGazeDriver(host="127.0.0.1", eet_port=emulator.eet_port,
                           rc_port=emulator.rc_port, **fields)


def test_the_driver_streams_the_headsets_gaze_at_its_rate_on_the_wall_clock(headset):
    emulator, samples = headset
    config = _config(emulator, rate=60)
    link = Hl2ssEetLink(config)
    try:
        out = _run(Hl2ssGazeReceiver(config, 0.001, link), 1.0)
    finally:
        link.close()
    sample, status = out[-1]
    assert sample[1] == 1.0 and status[0] < 0.1 and status[2] == 0 and not status[3:].any()
    # The recording plays at 30 Hz: every reading arrives, each once (60 Hz asks for more).
    assert 20 <= status[1] <= 36
    assert abs(sample[0] - time.time()) < 1.0  # the headset's clock is the Unix one
    # The head pose and the ray come back as the recording holds them (f32 on the wire).
    row = samples[np.argmin(np.linalg.norm(samples[:, 2:5] - sample[2:5], axis=1))]
    np.testing.assert_allclose(sample[2:5], row[2:5], atol=1e-5)
    np.testing.assert_allclose(abs(sample[5:9] @ row[5:9]), 1.0, atol=1e-6)
    np.testing.assert_allclose(sample[12:15], row[12:15], atol=1e-6)


def test_lost_calibration_lost_tracking_and_silence_show_in_the_status(headset):
    emulator, _ = headset
    config = _config(emulator)
    link = Hl2ssEetLink(config)
    try:
        emulator.uncalibrated = True
        out = _run(Hl2ssGazeReceiver(config, 0.001, link), 0.4)
        assert out[-1][0][1] == 0.0 and out[-1][1][3] == 1.0
        emulator.uncalibrated, emulator.unlocated = False, True
        out = _run(Hl2ssGazeReceiver(config, 0.001, link), 0.4)
        assert out[-1][0][1] == 0.0 and out[-1][1][4] == 1.0
        emulator.unlocated, emulator.silent = False, True
        out = _run(Hl2ssGazeReceiver(config, 0.001, link), 1.0)
        ages = np.array([status[0] for _, status in out])
        # Fillers only, every 9 frame periods (0.3 s at 30 Hz): invalid samples, and the age
        # rises past the supervisor's gaze timeout (0.2 s) between them.
        assert all(sample[1] == 0.0 for sample, _ in out[-50:])
        assert ages.max() > config.timeout and ages.max() < 0.4
    finally:
        link.close()


def test_the_driver_reconnects_after_a_dropped_connection(headset):
    emulator, _ = headset
    config = _config(emulator)
    link = Hl2ssEetLink(config)
    try:
        out = _run(Hl2ssGazeReceiver(config, 0.001, link), 0.3)
        emulator.drop()
        deadline = time.time() + 3.0
        while (link.connections < 2 or emulator.sessions < 2) and time.time() < deadline:
            time.sleep(0.05)
        assert link.connections == 2 and emulator.sessions == 2
        before = out[-1][1][1]
        out = _run(Hl2ssGazeReceiver(config, 0.001, link), 0.3)
        assert out[-1][1][1] > 0 and out[-1][0][1] == 1.0 and before > 0
    finally:
        link.close()


def test_the_scenario_takes_the_hl2ss_driver_and_refuses_a_rate_it_has_not():
    s = load_scenario(scenario_text="{setting: shared, hardware: {gaze: !Hl2ssGazeDriver "
                                    "{host: 192.168.1.20, rate: 90}}}")
    assert isinstance(s.hardware.gaze, Hl2ssGazeDriver) and s.hardware.gaze.rate == 90
    with pytest.raises(ScenarioError, match=r"hardware.gaze.rate = 45: the HoloLens 2's eye "
                                            r"tracker runs at 30, 60 or 90"):
        load_scenario(scenario_text="{hardware: {gaze: !Hl2ssGazeDriver {host: h, rate: 45}}}")
    with pytest.raises(ScenarioError, match=r"hardware.gaze.host is empty"):
        load_scenario(scenario_text="{hardware: {gaze: !Hl2ssGazeDriver {}}}")


def test_a_hardware_run_reports_the_headsets_lost_calibration_and_tracking():
    from ortho_drake.cli import _safety_report
    from ortho_drake.systems.controller.safety import REASONS

    t = np.arange(0.0, 3.0, 0.01)
    gaze_status = np.zeros((t.size, 5))
    gaze_status[t >= 1.5, 3] = 1.0
    gaze_status[t >= 2.5, 4] = 1.0
    lines = _safety_report({"t": t, "safety_reasons": np.zeros((t.size, len(REASONS))),
                            "ft_status": np.zeros((t.size, 6)), "gaze_status": gaze_status})
    assert lines == [
        "gaze: the HoloLens 2's eye calibration was not valid (run its eye calibration for "
        "this wearer) from 1.500 s: its samples were invalid",
        "gaze: the HoloLens 2 could not locate itself (tracking lost) from 2.500 s: its "
        "samples were invalid"]


def test_the_headset_stand_in_refuses_a_scenario_without_the_hl2ss_driver(capsys):
    from ortho_drake.cli import main

    assert main(["emulate-headset", "--duration", "1"]) == 2
    assert "hardware.gaze is !SimGaze; the stand-in serves hl2ss" in capsys.readouterr().err


def test_a_shared_trial_takes_its_gaze_from_the_headset_over_tcp():
    """The station's gaze from the hl2ss driver, the stand-in playing the shipped recording on
    loopback, the rest simulated: the run is paced at real time, the controller's attention
    sees the headset's samples and the supervisor finds them fresh; the headset draws the AR
    overlay the whole run (the drill at the handle's last position) and it is gone after."""
    from ortho_drake.builders.trial import build_trial, simulate_trial, warm_up
    from ortho_drake.config.resources import EXAMPLE_GAZE
    from ortho_drake.hardware.hl2ss_rus import overlay_scene
    from ortho_drake.systems.controller.safety import REASONS
    from ortho_drake.systems.station.gaze_replay import load_gaze_csv

    samples = load_gaze_csv(EXAMPLE_GAZE)
    with Hl2ssHeadsetEmulator(recording_source(samples, time.time(), loop=True),
                              X_RA) as emulator:
        s = load_scenario(scenario_text=(
            "{setting: shared, hardware: {gaze: !Hl2ssGazeDriver "
            f"{{host: 127.0.0.1, eet_port: {emulator.eet_port}, rc_port: {emulator.rc_port}, "
            f"ar_overlay: true, rus_port: {emulator.rus_port}}}}}}}"))
        warm_up(s)  # as a hardware run does: nothing compiles once the run is paced
        trial = build_trial(s)
        try:
            start = time.time()
            logs = simulate_trial(trial, s, duration=2.0)
            wall = time.time() - start
            drawn = {key: dict(o) for key, o in emulator.objects.items()}
        finally:
            trial.close()
        left = dict(emulator.objects)
        updates = emulator.display_lists[2:-1]
    # The fixation pipeline's own process (a run paced at real time) ended with the trial.
    pipeline = trial.subsystem("controller").GetSubsystemByName("attention").segmenter.process
    pipeline.process.join(timeout=10)
    assert not pipeline.process.is_alive()
    assert wall >= 1.9  # paced at real time: a device is real
    late = logs["t"] > 0.5  # connected and streaming by then
    assert np.all(logs["gaze_status"][late, 0] < s.hardware.gaze.timeout)
    assert logs["gaze_status"][-1, 1] >= 30  # about 30 Hz for 2 s
    assert not logs["safety_reasons"][:, REASONS.index("gaze_stale")][late].any()
    # The overlay: updated through the run, the drill where the scene has it, then removed.
    assert 30 <= len(updates) <= 2.0 / 0.034 + 1 and left == {}
    overlay = overlay_scene(s.hardware.gaze, trial.station.geometry)
    drawn_at = sorted(o["position"].tolist() for o in drawn.values())

    def off(x_Th) -> float:  # how far the drawn objects are from the overlay at x_Th, m
        expected = [position for _, _, position, _, _ in overlay.static]
        expected += [position for position, _, _ in overlay.drill(x_Th)]
        expected.append(overlay.text_position)
        return max(min(np.linalg.norm(np.subtract(d, e)) for d in drawn_at) for e in expected)

    # The last 0.15 s of the handle: logged every 10 ms, drawn every 34 ms, so the drawn drill
    # is within one logged step of a logged position.
    last = logs["x_Th"][-15:]
    step = np.linalg.norm(np.diff(last, axis=0), axis=1).max()
    assert min(off(x) for x in last) < step + 2e-5 < off(logs["x_Th"][0])


def _free_ports(n):
    import socket

    sockets = [socket.create_server(("127.0.0.1", 0)) for _ in range(n)]
    ports = [s.getsockname()[1] for s in sockets]
    for s in sockets:
        s.close()
    return ports


def test_the_stand_in_serves_the_simulated_participants_eyes_and_drops_the_connection():
    """``ortho-drake emulate-headset --simulated-eyes``: the scenario's simulated participant
    looking at the surgical site, served over hl2ss; ``--drop-every`` closes the connection,
    and the driver comes back each time."""
    import subprocess
    import sys

    eet, rc, si, rus = _free_ports(4)
    text = ("{hardware: {gaze: !Hl2ssGazeDriver {host: 127.0.0.1, "
            f"eet_port: {eet}, rc_port: {rc}, si_port: {si}, rus_port: {rus}}}}}}}")
    stand_in = subprocess.Popen(
        [sys.executable, "-m", "ortho_drake.cli", "emulate-headset", "--scenario_text", text,
         "--simulated-eyes", "3", "--drop-every", "0.7", "--duration", "60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert "simulated participant's eyes in a loop" in stand_in.stdout.readline()
        config = load_scenario(scenario_text=text).hardware.gaze
        link = Hl2ssEetLink(config)
        try:
            out = _run(Hl2ssGazeReceiver(config, 0.001, link), 2.5)
        finally:
            link.close()
    finally:
        stand_in.terminate()
        stand_in.wait(timeout=30)
    valid = np.array([sample[1] for sample, _ in out])
    assert valid[-500:].mean() > 0.8  # the participant attends: the eyes are seen
    assert link.connections >= 3  # dropped twice or more in 2.5 s, back each time
    heads = np.array([sample[2:5] for sample, _ in out if sample[1] == 1.0])
    assert 1.0 < np.median(heads[:, 2]) < 2.0  # a seated head, in the room
