"""The whole loop: haptic side + affine map + UR5 + drill-bone + F/T, simulated.

Feeds are raised where the test only needs the behaviour, not the paper's speed, to keep the
suite short: at v_drill = 3 mm/s the 30 mm hole takes 30 s instead of 90 s.
"""

import numpy as np
import pytest
from conftest import slope

from ortho_drake.analysis.metrics import trial_summary
from ortho_drake.builders.trial import run_trial
from ortho_drake.cli import main
from ortho_drake.config.scenario import ScenarioError, load_scenario
from ortho_drake.patient.patient import bone_layers

FAST_ROBOT = ("{setting: robot, hand: {present: false}, haptic: {v_drill: 0.003}, "
              "protocol: {distraction_duration: 0.0}}")


@pytest.fixture(scope="module")
def robot_hole():
    s = load_scenario(scenario_text=FAST_ROBOT)
    logs, summary = run_trial(s)
    return s, logs, summary


def test_w1_robot_drills_the_30_mm_hole_at_the_designed_speed_and_stops(robot_hole):
    s, logs, summary = robot_hole
    t, depth = logs["t"], logs["depth"][:, 0]
    design = s.haptic.v_drill / s.map.k_scale  # 1 mm/s of drill for 3 mm/s of handle
    mid = (depth > 0.005) & (depth < 0.025)
    assert slope(t[mid], depth[mid]) == pytest.approx(design, rel=0.02)
    assert summary["depth_reached_m"] == pytest.approx(0.03, abs=0.1e-3)
    assert summary["completion_time_s"] < 0.03 / design + 3.0
    # It stops: no deeper than the plan, settling on it (the robot's drive ends at the plan's
    # bottom; the handle settles there with time constant D_z / k_z,max = 1 s).
    assert np.max(depth) < 0.03 + 0.05e-3
    last = t > t[-1] - 1.0
    assert abs(slope(t[last], depth[last])) < 0.05 * design
    assert summary["impulse_Ns"] == 0.0
    assert np.max(np.abs(logs["f_hand_Th"])) == 0.0


def test_thrust_rises_in_cortex_and_falls_in_cancellous_bone(robot_hole):
    s, logs, _ = robot_hole
    depth, thrust, layer = logs["depth"][:, 0], logs["thrust"][:, 0], logs["layer"][:, 0]
    # The bone the front is in (the CT's profile, 0.25 mm layers), at each log sample.
    bone = bone_layers(s.patient, s.protocol.target_depth)
    inside = layer >= 0
    rho, name = np.zeros(len(layer)), np.full(len(layer), "", dtype="<U4")
    rho[inside] = [bone[int(i)].density for i in layer[inside]]
    name[inside] = [bone[int(i)].name[:4] for i in layer[inside]]
    cortex = (depth > 0.0005) & (depth < 0.003) & (name == "cort")
    cancellous = (depth > 0.005) & (depth < 0.025)
    ratio = np.mean(thrust[cortex]) / np.mean(thrust[cancellous])
    # At the robot's steady feed, thrust goes as density^b (the law's calibration).
    expected = (np.mean(rho[cortex]) / np.mean(rho[cancellous])) ** s.patient.thrust_b
    assert ratio > 1.4 and ratio == pytest.approx(expected, rel=0.15)
    # The F/T feedback, gravity compensated, sees the bone's thrust along -z of T.
    f_z = logs["f_sensor_T"][cancellous, 2]
    assert np.mean(f_z) == pytest.approx(-np.mean(thrust[cancellous]), rel=0.02)
    # At w = 1 the additional drilling force cancels the axial feedback (0.5 f_s, filtered).
    f_add = logs["f_add_Th"][cancellous, 2]
    assert np.mean(f_add) == pytest.approx(0.5 * np.mean(thrust[cancellous]), rel=0.03)


def test_the_drill_stays_on_the_planned_axis(robot_hole):
    _, logs, summary = robot_hole
    assert summary["max_lateral_m"] < 0.1e-3
    assert not np.any(logs["velocity_limited"])
    assert not np.any(logs["ft_saturated"])


def test_w0_attending_hand_drills_the_hole_and_carries_the_thrust():
    s = load_scenario(scenario_text="{setting: human, hand: {preferred_speed: 0.003}, "
                                    "protocol: {distraction_duration: 0.0}}")
    logs, summary = run_trial(s)
    assert summary["depth_reached_m"] >= 0.03 - 1e-4
    t = logs["t"]
    dt = np.diff(t, append=t[-1])
    impulse_z = np.sum(logs["f_hand_Th"][:, 2] * dt)
    thrust_impulse = np.sum(logs["thrust"][:, 0] * dt)
    assert summary["impulse_Ns"] > 0.0
    # The hand beats the thrust (fed back in full at w = 0) plus the device's damping.
    damping = 50.0 * (logs["x_Th"][-1, 2] - logs["x_Th"][0, 2])
    assert impulse_z == pytest.approx(thrust_impulse + damping, rel=0.05)


def test_w0_passive_hand_leaves_the_drill_still():
    s = load_scenario(scenario_text="{setting: human, protocol: {distraction_onset: time, "
                                    "distraction_start: 0.0, distraction_duration: 30.0}}")
    logs, _ = run_trial(s, duration=10.0)
    depth = logs["depth"][:, 0]
    assert np.max(depth) - np.min(depth) < 0.1e-3


def test_lateral_push_deflects_the_drill_by_at_most_the_stiffness_and_it_returns():
    s = load_scenario(scenario_text="{setting: robot, hand: {present: false}, "
                                    "protocol: {distraction_duration: 0.0}}")
    push = ([0.0, 1.0, 4.0], [[0, 0, 0], [5.0, 0, 0], [0, 0, 0]])
    logs, _ = run_trial(s, duration=6.0, push=push)
    t, lateral = logs["t"], logs["lateral_offset"][:, 0]
    bound = 5.0 / s.haptic.k_x / s.map.k_scale  # 5 mm of handle, 1.67 mm of drill
    pushed = (t > 2.5) & (t < 4.0)
    assert np.max(lateral) <= bound * 1.02
    assert np.mean(lateral[pushed]) > 0.5 * bound  # it did move
    assert np.max(lateral[t > 5.5]) < 0.1e-3  # and came back


def test_same_seed_gives_identical_logs_and_another_seed_differs():
    s = load_scenario(scenario_text="{setting: human, protocol: {distraction_duration: 0.0}}")
    a, _ = run_trial(s, duration=1.5)
    b, _ = run_trial(s, duration=1.5)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    s.seed = 3
    c, _ = run_trial(s, duration=1.5)
    assert not np.array_equal(a["wrench_S"], c["wrench_S"])


def test_plan_beyond_the_bone_is_a_scenario_error():
    with pytest.raises(ScenarioError, match="the plan leaves the bone"):
        # The layered bone (a CT's plan is checked against the CT: tests/test_patient.py).
        load_scenario("diagrams/scenarios.yaml", "synthetic_bone",
                      "{protocol: {target_depth: 0.05}}")


def test_cli_simulate_runs_the_drilling_task(tmp_path, capsys):
    rc = main(["simulate", "--setting", "robot", "--out", str(tmp_path), "--scenario_text",
               "{protocol: {duration: 1.0, distraction_duration: 0.0}}"])
    assert rc == 0
    out = capsys.readouterr().out
    for key in ("depth_reached_m", "completion_time_s", "peak_thrust_N", "impulse_Ns"):
        assert key in out
    logs = np.load(tmp_path / "trial.npz")
    assert logs["t"][-1] == pytest.approx(1.0)
    assert trial_summary(dict(logs))["simulated_s"] == pytest.approx(1.0)


def test_gravity_compensated_ft_reads_zero_before_contact_from_t0():
    s = load_scenario(scenario_text="{setting: robot, hand: {present: false}, ft_sensor: "
                                    "{force_noise: 0.0, torque_noise: 0.0}}")
    logs, _ = run_trial(s, duration=0.05)
    # The tool's weight is compensated from the first sample on: what is left is the bone.
    bone = np.zeros_like(logs["f_sensor_T"])
    bone[:, 2] = -logs["thrust"][:, 0]
    assert np.max(np.abs(logs["f_sensor_T"] - bone)) < 0.05
    assert np.linalg.norm(logs["wrench_S"][0, :3]) == pytest.approx(9.81 * 0.6, rel=1e-3)
