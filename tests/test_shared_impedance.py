"""The shared impedance law (eq. 9), its additional drilling force, and its bad-input response."""

import numpy as np
import pytest
from conftest import run_device_loop, slope
from pydrake.systems.analysis import Simulator

from ortho_drake.config.scenario import HapticControllerConfig, load_scenario
from ortho_drake.systems.controller.shared_impedance import (
    SharedImpedanceController,
    shared_impedance_force,
)


def test_law_terms_match_eq_9():
    c = HapticControllerConfig()
    x, xdot = np.array([1e-3, -2e-3, 5e-3]), np.array([1e-3, 0.0, 2e-3])
    fs = np.array([0.3, 0, -4.0])
    for w in (0.0, 0.25, 1.0):
        f, f_add = shared_impedance_force(c, w, x, xdot, fs)
        f_fdbk = (1 - 0.5 * w) * fs
        expected = np.array([-1000 * x[0] - 10 * xdot[0] + f_fdbk[0],
                             -1000 * x[1] - 10 * xdot[1] + f_fdbk[1],
                             w * 50 * (0.001 * 50 / 50) - 50 * xdot[2] + f_fdbk[2]
                             - w * f_fdbk[2]])
        np.testing.assert_allclose(f, expected, atol=1e-12)
        np.testing.assert_allclose(f_add, [0, 0, -w * f_fdbk[2]])


def test_static_lateral_push_of_1_N_deflects_1_mm(quiet):
    for w in (0.0, 1.0):
        out = run_device_loop(quiet, w, f_ext=[1.0, 0, 0], f_sensor=[0, 0, 0], duration=1.0)
        assert out["x_Th"][-1, 0] == pytest.approx(1e-3, rel=0.01)  # k_x = 1000 N/m
    out = run_device_loop(quiet, 0.0, f_ext=[0, -2.0, 0], f_sensor=[0, 0, 0], duration=1.0)
    assert out["x_Th"][-1, 1] == pytest.approx(-2e-3, rel=0.01)


def test_axial_push_at_w0_drifts_at_one_over_Dz(quiet):
    out = run_device_loop(quiet, 0.0, f_ext=[0, 0, 0.5], f_sensor=[0, 0, 0], duration=1.0)
    keep = out["t"] > 0.2
    assert slope(out["t"][keep], out["x_Th"][keep, 2]) == pytest.approx(0.5 / 50.0, rel=0.02)


def test_w1_without_forces_moves_down_at_v_drill(quiet):
    out = run_device_loop(quiet, 1.0, f_ext=[0, 0, 0], f_sensor=[0, 0, 0], duration=3.0)
    keep = out["t"] > 0.5
    assert slope(out["t"][keep], out["x_Th"][keep, 2]) == pytest.approx(0.001, rel=0.02)
    assert np.max(np.abs(out["x_Th"][:, :2])) < 1e-5


def test_w0_without_forces_stays_put_for_10_s(quiet):
    out = run_device_loop(quiet, 0.0, f_ext=[0, 0, 0], f_sensor=[0, 0, 0], duration=10.0,
                          log_period=0.1)
    assert np.max(np.linalg.norm(out["x_Th"] - out["x_Th"][0], axis=1)) < 1e-4


def test_additional_drilling_force_keeps_v_drill_through_bone(quiet):
    """The paper's gap: with g = 1 the handle holds v_drill against 5 N of thrust at w = 1;
    taken literally (g = 0) the feedback drives it back up the axis."""
    out = run_device_loop(quiet, 1.0, f_ext=[0, 0, 0], f_sensor=[0, 0, -5.0], duration=2.0)
    keep = out["t"] > 0.5
    assert slope(out["t"][keep], out["x_Th"][keep, 2]) == pytest.approx(0.001, rel=0.02)
    literal = load_scenario(scenario_text="{hand: {tremor_rms: 0.0}, "
                                          "haptic: {drilling_force_gain: 0.0}}")
    out = run_device_loop(literal, 1.0, f_ext=[0, 0, 0], f_sensor=[0, 0, -5.0], duration=0.6)
    keep = out["t"] > 0.4
    # zdot = v + 0.5 f_s / D_z = 0.001 - 0.05 m/s: up, away from the bone.
    assert slope(out["t"][keep], out["x_Th"][keep, 2]) == pytest.approx(-0.049, rel=0.05)


def test_at_w0_the_hand_must_supply_the_thrust(quiet):
    # Thrust 4 N balanced by a 4 N hand push: no motion; and lateral feedback is felt in full.
    out = run_device_loop(quiet, 0.0, f_ext=[0, 0, 4.0], f_sensor=[0.5, 0, -4.0], duration=1.0)
    keep = out["t"] > 0.5  # after the feedback filter (50 ms) has settled
    assert abs(slope(out["t"][keep], out["x_Th"][keep, 2])) < 1e-5
    assert out["x_Th"][-1, 0] == pytest.approx(0.5 / 1000.0, rel=0.02)
    # At w = 1 the lateral feedback is halved, the axial one cancelled.
    out = run_device_loop(quiet, 1.0, f_ext=[0, 0, 0], f_sensor=[0.5, 0, -4.0], duration=1.0)
    assert out["x_Th"][-1, 0] == pytest.approx(0.25 / 1000.0, rel=0.02)


def _controller_context(config=None):
    ctrl = SharedImpedanceController(config or HapticControllerConfig())
    sim = Simulator(ctrl)
    ctx = sim.get_mutable_context()
    for name, v in (("w", [1.0]), ("f_sensor_T", [0, 0, -2.0]), ("x_Th", [0.001, 0, 0]),
                    ("xdot_Th", [0, 0, 0])):
        ctrl.GetInputPort(name).FixValue(ctx, np.array(v, dtype=float))
    return ctrl, sim, ctx


@pytest.mark.parametrize("port, bad", [("w", [np.nan]), ("f_sensor_T", [0, np.inf, 0]),
                                       ("x_Th", [np.nan, 0, 0]), ("xdot_Th", [0, 0, -np.inf])])
def test_non_finite_input_commands_zero_force_and_flags_fault(port, bad):
    ctrl, sim, ctx = _controller_context()
    sim.AdvanceTo(0.0105)
    assert np.linalg.norm(ctrl.GetOutputPort("f_cmd_Th").Eval(ctx)) > 0.5
    ctrl.GetInputPort(port).FixValue(ctx, np.array(bad, dtype=float))
    sim.AdvanceTo(0.0125)
    np.testing.assert_array_equal(ctrl.GetOutputPort("f_cmd_Th").Eval(ctx), [0, 0, 0])
    assert ctrl.GetOutputPort("fault").Eval(ctx)[0] == 1.0
    # Recovers at the next finite sample.
    good = {"w": [1.0], "f_sensor_T": [0, 0, -2.0], "x_Th": [0.001, 0, 0], "xdot_Th": [0, 0, 0]}
    ctrl.GetInputPort(port).FixValue(ctx, np.array(good[port], dtype=float))
    sim.AdvanceTo(0.0145)
    assert ctrl.GetOutputPort("fault").Eval(ctx)[0] == 0.0
    assert ctrl.GetOutputPort("f_cmd_Th").Eval(ctx)[0] == pytest.approx(-1.0)


def test_w_outside_unit_interval_is_a_fault_too():
    ctrl, sim, ctx = _controller_context()
    ctrl.GetInputPort("w").FixValue(ctx, np.array([1.2]))
    sim.AdvanceTo(0.002)
    np.testing.assert_array_equal(ctrl.GetOutputPort("f_cmd_Th").Eval(ctx), [0, 0, 0])
    assert ctrl.GetOutputPort("fault").Eval(ctx)[0] == 1.0


def test_the_cpp_law_equals_its_python_reference_on_random_inputs():
    rng = np.random.default_rng(7)
    config = HapticControllerConfig()
    z_stop = 0.09
    ctrl = SharedImpedanceController(config, z_stop)
    law = ctrl.GetSubsystemByName("law")
    ctx = law.CreateDefaultContext()
    state = np.zeros(10)
    update = law.AllocateDiscreteVariables()
    for k in range(200):
        u = np.r_[rng.uniform(0, 1), rng.normal(0, 5, 3), rng.normal(0, 0.03, 3),
                  rng.normal(0, 0.01, 3)]
        if k % 25 == 0:
            u[rng.integers(10)] = [np.nan, np.inf, -np.inf, 1.5][k // 25 % 4]
        if k % 40 == 0:
            u[6] = z_stop + 0.01  # past the plan's bottom: the drive's cap
        ctx.SetDiscreteState(state)
        law.get_input_port().FixValue(ctx, u)
        law.CalcForcedDiscreteVariableUpdate(ctx, update)
        expected = SharedImpedanceController.reference_update(config, z_stop, state, u)
        np.testing.assert_allclose(update.get_vector().value(), expected, rtol=1e-12,
                                   atol=1e-12, err_msg=f"input {u}")
        state = expected
