"""The simulated hand in the haptic loop: feed speed, attention, depth stop, force limit, tremor."""

import numpy as np
import pytest
from conftest import slope
from pydrake.systems.analysis import Simulator

from ortho_drake.builders.haptic_demo import build_haptic_demo, simulate_demo
from ortho_drake.config.scenario import load_scenario
from ortho_drake.systems.participant.surgeon_hand import SurgeonHand


def demo(text: str, duration: float):
    s = load_scenario(scenario_text=text)
    return s, simulate_demo(build_haptic_demo(s), s, duration)


def test_w0_attending_hand_feeds_at_its_preferred_speed_through_thrust():
    for thrust in (0.0, 3.0):
        s, logs = demo("{setting: human, hand: {tremor_rms: 0.0}, protocol: "
                       f"{{distraction_duration: 0.0}}, demo: {{thrust: {thrust}}}}}", 6.0)
        keep = logs["t"] > 3.0
        assert slope(logs["t"][keep], logs["x_Th"][keep, 2]) == pytest.approx(
            s.hand.preferred_speed, rel=0.05)
        # The hand carries the drilling force itself (paper: at w ~ 0 "the drilling force and
        # the force exerted by the surgeon were almost identical").
        f_hand = np.mean(logs["f_hand_Th"][keep, 2])
        assert f_hand == pytest.approx(thrust + 50.0 * s.hand.preferred_speed, abs=0.05)


def test_w1_robot_drills_and_the_hand_force_is_nearly_zero():
    # A hand slower than the robot leaves it to the robot: it does not push, the handle runs at
    # v_drill less the passive hand's drag (D_z / (D_z + K_g tau + D_g) = 50 / 53.5).
    s, logs = demo("{setting: robot, hand: {tremor_rms: 0.0, preferred_speed: 0.0005}, "
                   "protocol: {distraction_duration: 0.0}, demo: {thrust: 3.0}}", 6.0)
    keep = logs["t"] > 2.0
    v = slope(logs["t"][keep], logs["x_Th"][keep, 2])
    assert v == pytest.approx(0.001 * 50 / 53.5, rel=0.02)
    assert np.max(np.abs(logs["f_hand_Th"][keep, 2])) < 0.01
    assert np.mean(logs["f_sensor_T"][keep, 2]) < -2.5  # it is cutting against the thrust


def test_hand_stops_within_a_second_when_attention_goes():
    s, logs = demo("{setting: human, hand: {tremor_rms: 0.0}, protocol: "
                   "{distraction_onset: time, distraction_start: 4.0, distraction_duration: 10.0},"
                   " demo: {thrust: 3.0}}",
                   7.0)
    t, z = logs["t"], logs["x_Th"][:, 2]
    before = slope(t[(t > 2.5) & (t < 4.0)], z[(t > 2.5) & (t < 4.0)])
    assert before == pytest.approx(s.hand.preferred_speed, rel=0.1)
    after = (t >= 5.0) & (t <= 7.0)  # from 1 s after the distraction starts
    assert np.ptp(z[after]) < 0.02e-3
    assert np.all(logs["hand_push"][after] == 0.0)
    assert np.all(np.abs(logs["f_hand_Th"][after, 2]) < 0.05)  # passive: only the grip remains


def test_hand_stops_pushing_at_the_target_depth():
    # 1 mm of drill depth = 3 mm of handle travel at k_scale 3.
    s, logs = demo("{setting: human, hand: {tremor_rms: 0.0}, protocol: "
                   "{target_depth: 0.001, distraction_duration: 0.0}, demo: {thrust: 3.0}}", 5.0)
    z, t = logs["x_Th"][:, 2], logs["t"]
    assert np.max(z) / 3.0 == pytest.approx(0.001, abs=0.1e-3)
    # On release the rendered thrust kicks the handle back (docs/drilling_force.md); bounded.
    assert np.max(z) - z[-1] < 2.5e-3
    assert np.ptp(z[t > 4.0]) < 0.02e-3
    assert np.all(logs["hand_push"][t > 4.0] == 0.0)


def test_a_stalled_hand_pushes_at_its_force_limit_and_no_more():
    config = load_scenario(scenario_text="{hand: {force_limit: 4.0, tremor_rms: 0.0, "
                                         "reaction_delay: 0.0}}").hand
    hand = SurgeonHand(config, target_depth=0.03)
    sim = Simulator(hand)
    ctx = sim.get_mutable_context()
    hand.GetInputPort("x_Th").FixValue(ctx, np.zeros(3))
    hand.GetInputPort("xdot_Th").FixValue(ctx, np.zeros(3))  # held: it cannot move
    hand.GetInputPort("attending").FixValue(ctx, [1.0])
    hand.GetInputPort("depth").FixValue(ctx, [0.0])
    # push rate = push_gain * v_pref = 4.5 N/s: 4 N after 0.89 s, then held there.
    sim.AdvanceTo(0.5)
    assert hand.GetOutputPort("push").Eval(ctx)[0] == pytest.approx(2.25, rel=0.01)
    sim.AdvanceTo(3.0)
    assert hand.GetOutputPort("push").Eval(ctx)[0] == pytest.approx(4.0)
    # The grip holds the handle where it was grasped: the force on it is the push alone.
    np.testing.assert_allclose(hand.GetOutputPort("f_ext_Th").Eval(ctx), [0.0, 0.0, 4.0],
                               atol=1e-12)
    # Moved 1 mm aside and moving down, the grip pulls back by K_g and drags by D_g.
    hand.GetInputPort("x_Th").FixValue(ctx, np.array([0.001, 0.0, 0.0]))
    hand.GetInputPort("xdot_Th").FixValue(ctx, np.array([0.0, 0.0, 0.002]))
    f = hand.GetOutputPort("f_ext_Th").Eval(ctx)
    assert f[0] == pytest.approx(-config.grip_stiffness * 0.001)
    assert f[2] == pytest.approx(4.0 - config.grip_damping * 0.002)
    # Attention off: the push ramps to zero in fade_time * 4 / force_limit = 0.2 s.
    hand.GetInputPort("xdot_Th").FixValue(ctx, np.zeros(3))
    hand.GetInputPort("attending").FixValue(ctx, [0.0])
    sim.AdvanceTo(3.1)
    assert hand.GetOutputPort("push").Eval(ctx)[0] == pytest.approx(2.0, abs=0.05)
    sim.AdvanceTo(3.25)
    assert hand.GetOutputPort("push").Eval(ctx)[0] == 0.0


def test_tremor_is_band_limited_to_8_12_hz_with_the_configured_rms():
    s = load_scenario(scenario_text="{setting: human, log_period: 0.001, "
                                    "hand: {tremor_rms: 0.2}, demo: {thrust: 0.0}, "
                                    "protocol: {distraction_onset: time, distraction_start: 0.0,"
                                    " distraction_duration: 9}}")
    logs = simulate_demo(build_haptic_demo(s), s, 8.0)
    f = logs["f_hand_Th"][logs["t"] > 1.0, 0]
    f = f - f.mean()
    spectrum = np.abs(np.fft.rfft(f)) ** 2
    freqs = np.fft.rfftfreq(len(f), 0.001)
    band = (freqs >= 6.0) & (freqs <= 14.0)
    assert spectrum[band].sum() / spectrum.sum() > 0.6
    assert 8.0 <= freqs[np.argmax(spectrum)] <= 12.0
    # The grip carries part of it; the hand force RMS is the tremor's order.
    assert 0.1 < np.std(f) < 0.3
