"""Registering the headset's world to the room (ortho_drake/hardware/headset_registration.py)
through hl2ss's spatial input (ortho_drake/hardware/hl2ss_si.py), against the headset stand-in
streaming a fingertip that touches the handle where the test puts it."""

import struct

import numpy as np
import pytest
import yaml
from pydrake.math import RigidTransform, RollPitchYaw

from ortho_drake.cli import main
from ortho_drake.config.scenario import load_scenario
from ortho_drake.hardware.hl2ss_emulator import Hl2ssHeadsetEmulator
from ortho_drake.hardware.hl2ss_si import PAYLOAD_SIZE, decode_si, read_fingertip
from ortho_drake.patient.geometry import haptic_task_frame

# The headset's world as it really is in the room (the scenario's default is another).
TRUE_X_RA = RigidTransform(RollPitchYaw(np.pi / 2, 0.0, -0.4), [0.5, -0.9, 0.02])
HANDLE_Th = np.array([[0.0, 0.0, 0.0], [0.04, 0.0, 0.01], [0.0, 0.04, -0.01],
                      [-0.03, -0.03, 0.03], [0.03, -0.02, -0.03]])  # m, in T_h


def test_a_spatial_input_packet_is_read_at_hl2ss_offsets():
    """A packet laid out by hand from hl2ss's encoder_si.cpp: header u64 + u32, the validity
    bits, head and eye (15 f32), then 26 + 26 joints of 9 values (quaternion, position,
    radius, accuracy) — the right index fingertip is the right hand's joint 10."""
    packet = bytearray(12 + PAYLOAD_SIZE)
    struct.pack_into("<QI", packet, 0, 123, 1936)
    struct.pack_into("<I", packet, 12, 0b1001)  # head and right hand
    tip = 12 + 4 + 15 * 4 + (26 + 10) * 36
    struct.pack_into("<4f3ffi", packet, tip, 0, 0, 0, 1, 0.1, 0.2, -0.3, 0.008, 0)
    frame = decode_si(bytes(packet))
    assert PAYLOAD_SIZE == 1936 and frame.timestamp == 123
    np.testing.assert_allclose(frame.fingertip("right"), [0.1, 0.2, -0.3], rtol=1e-6)
    assert frame.fingertip("left") is None  # bit 2 clear
    struct.pack_into("<i", packet, tip + 32, 1)  # approximate accuracy: not taken
    assert decode_si(bytes(packet)).fingertip("right") is None
    with pytest.raises(ValueError, match="1900 bytes"):
        decode_si(struct.pack("<QI", 0, 1900) + bytes(1900))


def _scenario_text(headset) -> str:
    return ("{hardware: {gaze: !Hl2ssGazeDriver {host: 127.0.0.1, "
            f"si_port: {headset.si_port}}}}}}}")


def test_registering_the_headset_recovers_its_world_in_the_room(tmp_path, monkeypatch, capsys):
    """The wearer touches the handle at 5 positions (the stand-in's fingertip there, 1 mm of
    tracking noise per reading): the printed p_RA, rpy_RA map the headset's world onto the
    room within a millimetre over the handle's workspace, and within a degree (its origin,
    about a metre away, moves by more: the lever of that small rotation)."""
    scenario = load_scenario()
    _, X_RTh = haptic_task_frame(scenario)
    rng = np.random.default_rng(4)
    at = [0]

    def fingertip(t):
        return TRUE_X_RA.inverse() @ (X_RTh @ HANDLE_Th[at[0]]) + rng.normal(0, 0.001, 3)

    prompts = []

    def enter(prompt):  # the wearer moves to the next point, then presses Enter
        prompts.append(prompt)
        at[0] = len(prompts) - 1

    monkeypatch.setattr("builtins.input", enter)
    csv = tmp_path / "handle.csv"
    np.savetxt(csv, HANDLE_Th, delimiter=",", header="x, y, z (m, T_h)")
    with Hl2ssHeadsetEmulator(lambda t: None, TRUE_X_RA, hand=fingertip) as headset:
        code = main(["register-headset", "--scenario_text", _scenario_text(headset),
                     "--handle-positions", str(csv), "--hold", "0.3", "--out", str(tmp_path)])
    assert code == 0
    assert len(prompts) == 5 and "to (40, 0, 10) mm in T_h" in prompts[1]
    fields = yaml.safe_load((tmp_path / "headset_registration.yaml").read_text())
    X = RigidTransform(RollPitchYaw(fields["rpy_RA"]), fields["p_RA"])
    workspace_A = TRUE_X_RA.inverse() @ (X_RTh @ np.vstack([HANDLE_Th, [0, 0, 0.045]]).T)
    errors = np.linalg.norm((X @ workspace_A) - (TRUE_X_RA @ workspace_A), axis=0)
    assert errors.max() < 0.001
    angle = np.arccos((np.trace(X.rotation().matrix().T @ TRUE_X_RA.rotation().matrix()) - 1) / 2)
    assert np.degrees(angle) < 1.0
    out = capsys.readouterr().out
    assert "FRE" in out and "p_RA: [" in out
    fre_mm = float(out.split("FRE ")[1].split(" mm")[0])
    assert 0.0 < fre_mm < 1.0  # averaged readings: well under the 1 mm per reading


def test_a_hand_out_of_view_and_too_few_points_are_refused(tmp_path, monkeypatch, capsys):
    prompts = []
    monkeypatch.setattr("builtins.input", prompts.append)
    csv = tmp_path / "handle.csv"
    np.savetxt(csv, HANDLE_Th[:4], delimiter=",")
    with Hl2ssHeadsetEmulator(lambda t: None, TRUE_X_RA) as headset:  # no hand tracked
        args = ["register-headset", "--scenario_text", _scenario_text(headset),
                "--handle-positions", str(csv), "--hold", "0.2", "--out", str(tmp_path)]
        assert main(args) == 2
        assert "the right index fingertip was tracked (high accuracy) in 0 of" in (
            capsys.readouterr().err)
    with Hl2ssHeadsetEmulator(lambda t: None, TRUE_X_RA,
                              hand=lambda t: np.array([0.1, 1.0, -0.4])) as headset:
        args[2] = _scenario_text(headset)
        np.savetxt(csv, HANDLE_Th[:3], delimiter=",")
        prompts.clear()
        assert main(args) == 2
        assert "3 handle positions: registering the headset needs at least 4" in (
            capsys.readouterr().err)
        assert prompts == []  # refused before the wearer touches anything
        np.savetxt(csv, [[0.0, 0.0, 0.0], [0.01, 0, 0], [0.02, 0, 0], [0.03, 0, 0]],
                   delimiter=",")
        assert main(args) == 2  # the same fingertip at each: collinear handle points
        assert "collinear" in capsys.readouterr().err
    np.savetxt(csv, 1e3 * HANDLE_Th, delimiter=",")
    assert main(args) == 2
    assert "beyond the omega.3's reach (0.08 m): are they in metres?" in capsys.readouterr().err
    assert main(["register-headset", "--out", str(tmp_path)]) == 2
    assert "hardware.gaze is !SimGaze" in capsys.readouterr().err


def test_read_fingertip_averages_the_hold():
    tip = np.array([0.1, 1.1, -0.5])
    with Hl2ssHeadsetEmulator(lambda t: None, TRUE_X_RA, hand=lambda t: tip) as headset:
        mean, spread, n = read_fingertip("127.0.0.1", headset.si_port, "right", 0.3)
    np.testing.assert_allclose(mean, tip, atol=1e-6)
    assert spread < 1e-6 and 12 <= n <= 20  # 60 Hz for 0.3 s
