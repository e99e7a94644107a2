"""The omega.3 delta model: kinematics, workspace, dynamics, gravity compensation, limits."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pydrake.systems.analysis import Simulator

from ortho_drake.config.scenario import DeviceConfig, load_scenario
from ortho_drake.robot.delta_kinematics import DeltaMechanism
from ortho_drake.systems.station.haptic_plant import HapticPlant

MECH = DeltaMechanism(DeviceConfig())
CFG = DeviceConfig()


def reachable(p: np.ndarray) -> bool:
    try:
        theta = MECH.inverse(p)
    except ValueError:
        return False
    return bool(np.all(theta >= CFG.joint_lower) and np.all(theta <= CFG.joint_upper))


def cylinder_fits(radius: float, z0: float, height: float) -> bool:
    """Every point of a cylinder's boundary and axis (a dense sample) is reachable."""
    for z in np.linspace(z0, z0 + height, 12):
        for r in (0.0, radius / 2, radius):
            for a in np.linspace(0, 2 * np.pi, 24, endpoint=False):
                if not reachable(np.array([r * np.cos(a), r * np.sin(a), z])):
                    return False
    return True


def best_height(radius: float) -> float:
    """Tallest reachable coaxial cylinder of the given radius (1 mm resolution)."""
    best = 0.0
    for z0 in np.arange(0.05, 0.15, 0.005):
        h = best
        while cylinder_fits(radius, z0, h + 0.001):
            h += 0.001
        best = max(best, h)
    return best


joint = st.floats(min_value=CFG.joint_lower, max_value=CFG.joint_upper)


@settings(max_examples=300, deadline=None)
@given(st.tuples(joint, joint, joint))
def test_fk_ik_round_trip(theta):
    theta = np.array(theta)
    try:
        p = np.array(MECH.forward(theta))
    except ValueError:
        p = None  # that joint triple does not assemble
    assume(p is not None)
    back = MECH.inverse(p)
    assert np.linalg.norm(np.array(MECH.forward(back)) - p) < 1e-9
    np.testing.assert_allclose(back, theta, atol=1e-7)


def test_ik_round_trip_over_the_workspace_grid():
    worst = 0.0
    for x in np.linspace(-0.08, 0.08, 9):
        for y in np.linspace(-0.08, 0.08, 9):
            for z in np.linspace(0.095, 0.2, 8):
                p = np.array([x, y, z])
                if x * x + y * y <= 0.08**2:
                    worst = max(worst, np.linalg.norm(np.array(MECH.forward(MECH.inverse(p))) - p))
    assert worst < 1e-9


def test_jacobian_and_bias_match_finite_differences():
    rng = np.random.default_rng(1)
    for _ in range(20):
        theta = MECH.inverse(np.array([*rng.uniform(-0.05, 0.05, 2), rng.uniform(0.1, 0.19)]))
        h = 1e-6
        J_fd = np.column_stack([(np.array(MECH.forward(theta + h * e))
                                 - np.array(MECH.forward(theta - h * e))) / (2 * h)
                                for e in np.eye(3)])
        J = np.array(MECH.jacobian(theta))
        np.testing.assert_allclose(J, J_fd, atol=1e-7)
        thetadot = rng.normal(size=3)
        acc_fd = (np.array(MECH.jacobian(theta + h * thetadot))
                  - np.array(MECH.jacobian(theta - h * thetadot))) @ thetadot / (2 * h)
        p = MECH.forward(theta)
        kinematics = MECH.kinematics(theta, p)
        np.testing.assert_allclose(MECH.bias_acceleration(kinematics, thetadot, p, J @ thetadot),
                                   acc_fd, atol=1e-6)


def test_workspace_is_about_160_by_110_mm():
    assert CFG.p_HTo[2] >= 0.09  # the entry point sits at the top of the workspace
    h80 = best_height(0.080)
    assert 0.110 <= h80 <= 0.130, h80  # a Ø160 mm cylinder 110 mm tall fits, not much more
    assert best_height(0.095) < 0.110  # a Ø190 mm one does not
    # The drilling stroke (30 mm at k_scale 3 = 90 mm) fits below the entry point.
    assert cylinder_fits(0.02, CFG.p_HTo[2], 0.09)


def _plant_sim(config, x0=None, f_cmd=(0, 0, 0), f_ext=(0, 0, 0)):
    plant = HapticPlant(config, x0)
    sim = Simulator(plant)
    ctx = sim.get_mutable_context()
    plant.GetInputPort("f_cmd_Th").FixValue(ctx, np.array(f_cmd, dtype=float))
    plant.GetInputPort("f_ext_Th").FixValue(ctx, np.array(f_ext, dtype=float))
    return plant, sim, ctx


def test_gravity_compensated_handle_stays_put_for_10_s():
    plant, sim, ctx = _plant_sim(DeviceConfig(), x0=[0.02, -0.01, 0.03])
    x0 = plant.GetOutputPort("x_Th").Eval(ctx).copy()
    drift = 0.0
    for t in np.arange(0.5, 10.01, 0.5):
        sim.AdvanceTo(t)
        drift = max(drift, np.linalg.norm(plant.GetOutputPort("x_Th").Eval(ctx) - x0))
    assert drift < 1e-4


def test_without_gravity_compensation_the_handle_falls():
    config = DeviceConfig(gravity_compensation=False)
    plant, sim, ctx = _plant_sim(config)
    sim.AdvanceTo(0.1)
    assert plant.GetOutputPort("x_Th").Eval(ctx)[2] > 0.01  # +z is down


def test_work_equals_kinetic_energy_without_losses():
    """Checks M(theta) and the Coriolis term together: W = F . dx = 1/2 v^T M v."""
    config = DeviceConfig(gravity=0.0, joint_damping=0.0, time_step=0.0002)
    F = np.array([0.5, -0.3, 1.0])
    plant, sim, ctx = _plant_sim(config, f_cmd=F)
    x0 = plant.GetOutputPort("x_Th").Eval(ctx).copy()
    sim.AdvanceTo(0.05)
    theta = plant.GetOutputPort("theta").Eval(ctx)
    thetadot = plant.GetOutputPort("thetadot").Eval(ctx)
    M = np.array(plant.mech.mass_matrix(plant.mech.jacobian(theta)))
    kinetic = 0.5 * thetadot @ M @ thetadot
    work = F @ (plant.GetOutputPort("x_Th").Eval(ctx) - x0)
    assert kinetic == pytest.approx(work, rel=0.02)


def test_force_ceiling_scales_the_command_and_flags_it():
    config = DeviceConfig(gravity=0.0)
    plant, _, _ = _plant_sim(config)
    f, saturated = plant.limited_command(np.array([0.0, 16.0, 12.0]))
    assert saturated and np.linalg.norm(f) == pytest.approx(12.0)
    np.testing.assert_allclose(f / 12.0, [0.0, 0.8, 0.6])
    assert not plant.limited_command(np.array([0.0, 0.0, 11.9]))[1]
    # In simulation a 20 N command moves the handle exactly as a 12 N one, and is flagged.
    finals = []
    for fz in (20.0, 12.0):
        plant, sim, ctx = _plant_sim(config, f_cmd=(0, 0, fz))
        sim.AdvanceTo(0.02)
        finals.append(plant.GetOutputPort("x_Th").Eval(ctx)[2])
        flag = plant.GetOutputPort("force_saturated").Eval(ctx)[0]
        assert flag == (1.0 if fz > 12.0 else 0.0)
    assert finals[0] == pytest.approx(finals[1], rel=1e-12)


def test_joint_limits_stop_the_handle():
    config = DeviceConfig()
    plant, sim, ctx = _plant_sim(config, f_cmd=(0, 0, 12.0))  # drive down, hard
    sim.AdvanceTo(1.0)
    theta = plant.GetOutputPort("theta").Eval(ctx)
    # Stopped near the upper limit (stop stiffness 50 N*m/rad: a few degrees of overtravel).
    assert np.all(theta < config.joint_upper + np.radians(8.0))
    assert np.max(theta) > config.joint_upper - np.radians(1.0)


def test_non_finite_input_raises_naming_the_port():
    plant, sim, ctx = _plant_sim(DeviceConfig(), f_ext=(0.0, np.nan, 0.0))
    with pytest.raises(ValueError, match="non-finite input"):
        sim.AdvanceTo(0.01)


def test_unreachable_initial_position_is_refused():
    with pytest.raises(ValueError, match="out of reach"):
        HapticPlant(DeviceConfig(), x0_T=[0.0, 0.0, 0.5])
    with pytest.raises(ValueError, match="outside the limits"):
        HapticPlant(load_scenario(scenario_text="{device: {joint_lower: 0.5}}").device)
