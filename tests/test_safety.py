"""The safety supervisor (ortho_drake/systems/controller/safety.py): each rule driven in the whole
trial Diagram, with the safe response and the reason; the gates and the law alone; and properties
for any finite inputs (hypothesis)."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
import yaml
from conftest import Gates, supervisor_alone
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.math import RigidTransform

from ortho_drake.builders.trial import run_trial
from ortho_drake.config.scenario import load_scenario
from ortho_drake.patient.geometry import task_geometry
from ortho_drake.robot.ur5_fk import tip_pose_jacobian
from ortho_drake.robot.ur5_ik import solve_initial_configuration
from ortho_drake.systems.controller.safety import (
    LIMITING,
    MODES,
    REASONS,
    limit_joint_command,
)
from ortho_drake.systems.controller.shared_impedance import shared_impedance_force
from ortho_drake.systems.controller.ur5_servo import Ur5CartesianServo

# A 4 mm hole with no distraction: long enough for the cortex and some cancellous bone.
SHORT = "protocol: {target_depth: 0.004, distraction_duration: 0.0}"
MARGIN = 0.001  # safety.depth_margin's default


def _merged(base: dict, extra: dict) -> dict:
    """``base`` with ``extra``'s fields over it, section by section."""
    out = dict(base)
    for key, value in extra.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(
            out.get(key), dict) else value
    return out


def drill(setting: str, extra: str = "", duration: float = 12.0, push=None, resets=None):
    """A trial of the short hole, ``extra``'s fields (YAML) over it."""
    fields = _merged(yaml.safe_load(f"{{setting: {setting}, {SHORT}}}"),
                     yaml.safe_load(f"{{{extra}}}") or {})
    s = load_scenario(scenario_text=yaml.safe_dump(fields))
    logs, _ = run_trial(s, duration=duration, push=push, resets=resets)
    return s, logs


def fired(logs, at: int | None = None) -> set[str]:
    """The reasons set at log sample ``at`` (default: at any time)."""
    flags = logs["safety_reasons"] if at is None else logs["safety_reasons"][[at]]
    return {name for name, column in zip(REASONS, flags.T, strict=True) if column.max() > 0.5}


def latched(logs, at: int) -> set[str]:
    """The latched reasons (feed stops, safe state) set at log sample ``at``: the limits may
    act alongside (in the safe state the target may not lead the held drill at all)."""
    return fired(logs, at) - set(LIMITING)


def first(logs, mode: str) -> int:
    """The first log sample in ``mode`` or worse."""
    reached = logs["safety_mode"][:, 0] >= MODES.index(mode)
    assert reached.any(), f"never reached {mode}: reasons {fired(logs)}"
    return int(np.argmax(reached))


# ---------------------------------------------------------------------------------------------
# Each rule in the trial Diagram


@pytest.mark.parametrize("setting, push", [
    ("human", ([0.0, 1.0], [[0.0] * 3, [0.0, 0.0, 3.0]])),
    ("robot", ([0.0, 6.0], [[0.0] * 3, [0.0, 0.0, 0.6]]))])
def test_depth_limit_holds_a_hand_that_keeps_pushing(setting, push):
    """A push down the axis on top of the hand, for good (at w = 1 a light one: with no
    feedback to balance it, the handle would run): the drill never passes the plan's depth +
    margin, and the handle meets the wall there and is held by it."""
    s, logs = drill(setting, duration=16.0, push=push)
    depth = logs["depth"][:, 0]
    limit = s.protocol.target_depth + MARGIN
    assert depth.max() <= limit + 1e-6
    assert "depth_limit" in fired(logs) and logs["safety_mode"].max() == MODES.index("limited")
    # The wall: the handle pressed past k_scale * limit, but no farther than 12 N / wall
    # stiffness. (At w = 0 the rendered thrust of each bite still kicks the handle back.)
    z_wall = s.map.k_scale * limit
    assert z_wall < logs["x_Th"][:, 2].max() < z_wall + 12.0 / s.safety.wall_stiffness
    if setting == "robot":  # position-controlled: it reaches the limit and stays
        assert fired(logs, -1) == {"depth_limit"}
        end = logs["t"] > logs["t"][-1] - 1.0
        assert np.all(depth[end] > limit - 2e-6)


def test_lateral_deviation_stops_the_feed():
    """An 8 N sideways push from 4 s: the handle's 1000 N/m lets it 8 mm aside, the drill
    ~2.7 mm, past the 1.5 mm bound: the feed stops where the drill was and w drops to 0."""
    s, logs = drill("robot", duration=9.0, push=([0.0, 4.0], [[0.0] * 3, [8.0, 0.0, 0.0]]))
    k = first(logs, "feed_stopped")
    assert latched(logs, k) == {"lateral"}
    assert logs["lateral_offset"][k - 1, 0] <= s.safety.lateral_limit + 2e-4
    assert np.all(logs["w"][k + 1:, 0] == 0.0)
    depth = logs["depth"][:, 0]
    assert depth[k:].max() - depth[k] < 5e-5  # the feed is cut
    assert logs["d_limit"][-1, 0] == pytest.approx(depth[k], abs=5e-5)


def test_thrust_above_its_limit_stops_the_feed():
    s, logs = drill("robot", "safety: {thrust_limit: 5.0}")
    k = first(logs, "feed_stopped")
    assert latched(logs, k) == {"thrust"}
    assert logs["thrust"][max(k - 3, 0):k + 1, 0].max() > 5.0
    depth = logs["depth"][:, 0]
    assert depth[k:].max() - depth[k] < 5e-5 and logs["w"][-1, 0] == 0.0
    assert not np.isfinite(logs["completion_time"][0])


def test_a_saturated_sensor_stops_the_feed():
    """A Mini40 ranged to 10 N on z saturates in the cortex of a bone twice as dense (~21 N of
    thrust at the robot's feed against the drill's weight of ~6 N on the sensor), not before."""
    _, logs = drill("robot", "ft_sensor: {force_range: [80.0, 80.0, 10.0]}, "
                    "patient: {density_slope: 2.0e-3}")
    assert logs["ft_saturated"][:5, 0].max() == 0.0
    k = first(logs, "feed_stopped")
    assert "ft_saturated" in fired(logs, k) and logs["ft_saturated"][:k + 1, 0].max() == 1.0
    depth = logs["depth"][:, 0]
    assert depth[k:].max() - depth[k] < 5e-5


@pytest.mark.parametrize("setting, push", [
    ("robot", None), ("human", ([0.0, 1.0], [[0.0] * 3, [0.0, 0.0, 3.0]]))])
def test_breakthrough_at_a_far_cortex_stops_the_drill_within_the_margin(setting, push):
    """The far cortex ends at 3 mm, before the planned 5 mm: at w = 1, and at w = 0 with a hand
    that keeps pushing (3 N more than its own), the drill stops within the margin past it."""
    breach = 0.003
    s, logs = drill(setting, "protocol: {target_depth: 0.005, distraction_duration: 0.0}, "
                    f"faults: [{{kind: far_cortex, size: {breach}}}]", duration=14.0, push=push)
    k = first(logs, "feed_stopped")
    assert "breakthrough" in fired(logs, k)
    depth = logs["depth"][:, 0]
    assert depth[k] > breach
    assert depth.max() < breach + MARGIN
    assert depth.max() - depth[k] < 5e-4
    assert logs["thrust"][k:, 0].max() == 0.0  # nothing behind the breach


def test_no_breakthrough_in_an_intact_bone_at_either_end_of_the_hand():
    """The cortex-to-cancellous step halves the thrust and a stick-slipping hand drops it to 0
    between bites: neither is a breakthrough. (9.5 s: before the human setting's 4 mm hole is
    done, when the released handle kicks back and the servo's tool-speed limit clips the arm
    following it, a limit that acts by design.)"""
    for setting in ("human", "robot"):
        _, logs = drill(setting, duration=9.5)
        assert logs["safety_mode"].max() == 0.0, (setting, fired(logs))
        assert logs["depth"][:, 0].max() > 0.0025  # well into the cancellous bone


def test_a_dropped_sensor_stream_gives_the_safe_state_until_reset():
    """The F/T reading freezes at 3 s for 0.5 s: stale after ft.timeout, then zero joint
    velocity, w = 0, the handle held; latched through the fault's end until the reset at 5 s,
    after which drilling goes on."""
    s, logs = drill("robot", "faults: [{kind: ft_dropout, start: 3.0, duration: 0.5}]",
                    resets=[5.0])
    t = logs["t"]
    k = first(logs, "safe")
    assert latched(logs, k) == {"ft_stale"}
    assert t[k] - 3.0 <= s.hardware.ft.timeout + 0.011  # 10 ms log grid
    held = (t > t[k] + 0.01) & (t < 5.0)
    assert np.all(logs["safety_mode"][held, 0] == MODES.index("safe"))
    assert np.all(logs["v_cmd"][held] == 0.0) and np.all(logs["w"][held, 0] == 0.0)
    assert np.ptp(logs["x_Th"][held, 2]) < 12.0 / s.haptic.hold_stiffness
    depth = logs["depth"][:, 0]
    assert np.ptp(depth[held]) < 2e-5
    after = t > 5.05  # limited at most while the feed restarts softly, then normal
    assert np.all(logs["safety_mode"][after, 0] <= MODES.index("limited"))
    assert logs["safety_mode"][-1, 0] == 0.0
    assert depth[-1] > depth[held].max() + 5e-4  # drilling again


@pytest.mark.parametrize("reset", [0.301, 0.305, 0.319])
def test_a_scheduled_reset_is_seen_whatever_its_phase_against_the_supervisor(reset):
    """A slow supervisor (safety.period 20 ms, longer than the default 10 ms reset pulse): a
    reset at any time within its period clears the latch (the pulse lasts two of its ticks)."""
    s, logs = drill("robot", "safety: {period: 0.02}, faults: [{kind: ft_dropout, start: 0.05, "
                             "duration: 0.1}]", duration=0.4, resets=[reset])
    t, mode = logs["t"], logs["safety_mode"][:, 0]
    assert np.all(mode[(t > 0.2) & (t < reset)] == MODES.index("safe"))  # latched
    assert mode[-1] < MODES.index("feed_stopped")  # cleared (a limit may act as it restarts)


def test_resets_closer_than_one_pulse_are_refused():
    s = load_scenario()
    with pytest.raises(ValueError, match=r"resets at 1.0 and 1.005 s are not more than one "
                                         r"reset pulse \(0.01 s\) apart"):
        run_trial(s, duration=0.01, resets=[1.005, 1.0])


def test_a_non_finite_reading_gives_the_safe_state():
    """The F/T reading is NaN for 20 ms: the safe state at once, latched."""
    _, logs = drill("robot", "faults: [{kind: ft_nan, start: 3.0, duration: 0.02}]",
                    duration=4.0)
    k = first(logs, "safe")
    assert latched(logs, k) == {"non_finite"} and logs["t"][k] - 3.0 <= 0.011
    after = logs["t"] > logs["t"][k] + 0.01
    assert np.all(logs["safety_mode"][after, 0] == MODES.index("safe"))
    assert np.all(logs["v_cmd"][after] == 0.0) and np.all(logs["w"][after, 0] == 0.0)
    assert np.all(np.isfinite(logs["f_cmd_Th"]))


def test_after_a_safe_state_the_feed_restarts_softly():
    """The hand pushed on while the arm was held (human setting, sensor dropout at 3 s, in the
    cortex): after the reset the target may lead the drill only by the capped lead, grown
    back over release_time, so the arm takes up the handle's lead without a lunge: 25 N at
    most against 33 N with no cap (measured), and the hole is finished."""
    fault = "faults: [{kind: ft_dropout, start: 3.0, duration: 0.5}]"
    peaks = {}
    for name, extra in (("capped", ""),
                        ("uncapped", ", safety: {feed_lead: 0.01, release_time: 0.001}")):
        s, logs = drill("human", fault + extra, duration=20.0, resets=[4.5])
        after = logs["t"] > 4.5
        peaks[name] = logs["thrust"][after, 0].max()
        if name == "capped":
            assert "feed_lead" in fired({"safety_reasons": logs["safety_reasons"][after]})
            assert logs["safety_mode"][after, 0].max() <= MODES.index("limited")
            assert np.isfinite(logs["completion_time"][0])
    assert peaks["capped"] < 26.0 and peaks["uncapped"] > peaks["capped"] + 5.0


def test_commands_that_stop_reaching_the_arm_give_the_safe_state():
    s, logs = drill("robot", "faults: [{kind: command_drop, start: 3.0, duration: 1.0}]",
                    duration=5.0)
    k = first(logs, "safe")
    assert latched(logs, k) == {"ur5_not_running"}
    # The arm coasts on its last command until the speedj timeout; the supervisor notices the
    # executed command differing from the sent one within the ack timeout.
    assert logs["t"][k] - 3.0 <= s.hardware.ur5.ack_timeout + 0.03


def test_a_lost_headset_in_the_shared_setting_gives_the_safe_state():
    s, logs = drill("shared", "faults: [{kind: gaze_loss, start: 3.0, duration: 2.0}]",
                    duration=5.0)
    k = first(logs, "safe")
    assert latched(logs, k) == {"gaze_stale"}
    assert logs["t"][k] - 3.0 <= s.hardware.gaze.timeout + 0.04  # + one 30 Hz sample, log grid
    assert np.all(logs["w"][k + 1:, 0] == 0.0)


def test_joint_position_limits_are_enforced_not_only_flagged():
    """Joint limits 2 mrad around the entry pose: drilling 4 mm needs more, so the servo's
    command stops each joint at its limit."""
    s0 = load_scenario(scenario_text=f"{{{SHORT}}}")
    q0 = task_geometry(s0).q0
    lower, upper = (q0 - 0.002).tolist(), (q0 + 0.002).tolist()
    _, logs = drill("robot", f"safety: {{joint_lower: {lower}, joint_upper: {upper}}}")
    q = logs["q_measured"]
    assert np.all(q <= np.array(upper) + 1e-4) and np.all(q >= np.array(lower) - 1e-4)
    assert "joint_limit" in fired(logs) and logs["safety_mode"].max() == MODES.index("limited")
    assert logs["depth"][:, 0].max() < 0.0035


def test_tool_speed_limit_is_enforced():
    """A tool speed limit of 0.1 mm/s, below the robot's 0.33 mm/s feed: the drill advances at
    the limit."""
    _, logs = drill("robot", "safety: {tool_speed_limit: 0.0001}", duration=6.0)
    assert "tool_speed" in fired(logs)
    t, depth = logs["t"], logs["depth"][:, 0]
    speed = np.abs(np.diff(depth)) / np.diff(t)
    assert speed.max() < 1.1e-4
    assert depth[-1] > 0.8 * 1e-4 * (t[-1] - 1.0)


# ---------------------------------------------------------------------------------------------
# The supervisor alone: non-finite inputs, latching and reset, the gates


def test_non_finite_input_gives_the_safe_state_and_a_reset_clears_it():
    supervisor, sim, ctx, fix = supervisor_alone()

    def out(name):
        return supervisor.GetOutputPort(name).Eval(ctx).copy()

    sim.AdvanceTo(0.005)
    assert out("mode")[0] == 0.0 and out("w")[0] == 1.0
    np.testing.assert_array_equal(out("v_cmd"), np.full(6, 0.1))
    np.testing.assert_array_equal(out("f_cmd_Th"), [0.0, 0.0, 1.0])
    fix("f_sensor_T", [0.0, 0.0, np.nan])  # a broken F/T reading
    sim.AdvanceTo(0.008)
    assert out("mode")[0] == MODES.index("safe") and out("reasons")[REASONS.index(
        "non_finite")] == 1.0
    assert out("w")[0] == 0.0 and not out("v_cmd").any()
    hold = out("f_cmd_Th")  # the hold spring, at the handle's place: no force
    np.testing.assert_allclose(hold, 0.0, atol=1e-12)
    fix("f_sensor_T", [0.0, 0.0, 0.0])
    sim.AdvanceTo(0.02)
    assert out("mode")[0] == MODES.index("safe")  # latched
    fix("reset", [1.0])
    sim.AdvanceTo(0.022)
    fix("reset", [0.0])
    sim.AdvanceTo(0.025)
    assert out("mode")[0] == 0.0 and out("w")[0] == 1.0
    fix("omega.x_Th", [np.inf, 0.0, 0.0])  # the handle's position lost
    sim.AdvanceTo(0.03)
    assert out("mode")[0] == MODES.index("safe")
    np.testing.assert_array_equal(out("f_cmd_Th"), [0.0, 0.0, 0.0])  # nothing to hold against


def test_before_a_real_stream_starts_its_nan_values_are_not_a_fault():
    """A real driver reports NaN joints and an infinite age until its first status: tolerated
    until the startup timeout, as the stale rule says."""
    supervisor, sim, ctx, fix = supervisor_alone()
    fix("ur5.status", [np.inf, 0.0, 0.0, 0.0, 0.0])
    fix("ur5.q_measured", np.full(6, np.nan))
    sim.AdvanceTo(0.1)
    assert supervisor.GetOutputPort("mode").Eval(ctx)[0] == 0.0


def test_commands_and_targets_pass_unchanged_when_no_rule_fires():
    gate = Gates()
    v = np.array([0.1, -0.2, 0.3, 1e-9, -5.0, 2.0])
    x = np.array([0.001, -0.002, 0.05])
    out = gate(v_cmd=v, x_Th=x, w=[0.7], f_cmd_Th=[1.0, 2.0, 3.0], z_target_Th=[0.093])
    np.testing.assert_array_equal(out["v_cmd"], v)
    np.testing.assert_array_equal(out["x_Th_limited"], x)
    assert out["w"][0] == 0.7 and out["f_cmd_Th"].tolist() == [1.0, 2.0, 3.0]
    out = gate(x_Th=[0.001, -0.002, 0.1])  # past the target limit: z capped
    np.testing.assert_array_equal(out["x_Th_limited"], [0.001, -0.002, 0.093])
    out = gate(x_Th=x, mode=[2.0])  # feed stopped: w cut, the arm still commanded
    assert out["w"][0] == 0.0 and np.array_equal(out["v_cmd"], v)
    out = gate(mode=[3.0])  # safe: the arm stopped too
    assert out["w"][0] == 0.0 and not out["v_cmd"].any()
    out = gate(mode=[0.0], v_cmd=np.r_[v[:5], np.nan], w=[np.inf])  # not finite: nothing
    assert out["w"][0] == 0.0 and not out["v_cmd"].any()


# ---------------------------------------------------------------------------------------------
# Properties, for any finite inputs

FINITE = st.floats(-1e3, 1e3, allow_nan=False)
VEC3 = st.lists(FINITE, min_size=3, max_size=3)


@settings(max_examples=150, deadline=None)
@given(w=st.floats(0.0, 1.0), x=VEC3, xdot=VEC3, f_sensor=VEC3, x_hold=VEC3,
       safe=st.sampled_from([0.0, 1.0]), z_limit=st.floats(0.0, 0.2),
       share=st.floats(0.0, 1.0))
def test_the_haptic_command_never_exceeds_the_devices_ceiling(w, x, xdot, f_sensor, x_hold,
                                                              safe, z_limit, share):
    s = load_scenario()
    x, xdot = np.array(x) * 1e-3, np.array(xdot) * 1e-3  # up to 1 m, 1 m/s
    f, _ = shared_impedance_force(s.haptic, w, x, xdot, f_sensor, z_stop=0.093)
    gate = Gates(s.haptic.hold_stiffness, tuple(s.haptic.D), s.safety.wall_stiffness,
                 s.device.max_force, s.haptic.period)
    gate.context.SetDiscreteState(np.r_[np.array(x_hold) * 1e-3, share])
    out = gate(f_cmd_Th=f, x_Th=x, xdot_Th=xdot, mode=[3.0 * safe], z_wall_Th=[z_limit],
               w=[w])["f_cmd_Th"]
    assert np.all(np.isfinite(out))
    assert np.linalg.norm(out) <= s.device.max_force * (1 + 1e-12)


ANGLE = st.floats(-math.pi, math.pi)


@settings(max_examples=150, deadline=None)
@given(q=st.lists(ANGLE, min_size=6, max_size=6), p=VEC3, roll=ANGLE,
       margin=st.floats(0.0, 0.5), tool=st.floats(1e-4, 0.1))
def test_servo_commands_never_exceed_the_joint_limits(q, p, roll, margin, tool):
    """For any joint angles inside the limits and any target, the command respects the joint
    speed limit, brings no joint past its position limit within joint_stop_time, and moves the
    tip no faster than the tool speed limit."""
    q = np.array(q)
    lower, upper = q - margin - 1e-3, q + margin * 0.5 + 1e-3
    s = load_scenario(scenario_text=f"{{safety: {{joint_lower: {lower.tolist()}, "
                                    f"joint_upper: {upper.tolist()}, tool_speed_limit: {tool}}}}}")
    servo = Ur5CartesianServo(s.robot, s.safety)
    from pydrake.math import RigidTransform, RollPitchYaw

    target = RigidTransform(RollPitchYaw(roll, 0.3, -roll), np.array(p) * 1e-3)
    u, _ = servo.command(q, target)
    assert np.all(np.abs(u) <= s.robot.joint_velocity_limit * (1 + 1e-12))
    stop = s.safety.joint_stop_time
    assert np.all(q + u * stop <= upper + 1e-12) and np.all(q + u * stop >= lower - 1e-12)
    J = tip_pose_jacobian(q)[2]
    assert np.linalg.norm(J[3:] @ u) <= tool * (1 + 1e-9)


# Depths of the drill along the plan (m) at which the arm is put: before the entry, in the
# bone, at the plan's end (0.03), inside the margin, past it.
ARM_DEPTHS = (-0.01, 0.0, 0.015, 0.03, 0.032, 0.05)


@functools.cache
def _arm_at(depth: float) -> tuple[float, ...]:
    """The UR5's joints with the drill tip ``depth`` along the plan (inverse kinematics)."""
    s = load_scenario()
    X_WT = task_geometry(s).X_WT @ RigidTransform([0.0, 0.0, depth])
    return tuple(solve_initial_configuration(X_WT, s.robot.q_nominal))


@settings(max_examples=150, deadline=None)
@given(x=VEC3, thrust=FINITE, reset=st.sampled_from([0.0, 1.0]),
       steps=st.integers(1, 20), arm_depth=st.sampled_from(ARM_DEPTHS))
def test_the_supervisor_never_lets_the_commanded_depth_past_the_limit(x, thrust, reset, steps,
                                                                      arm_depth):
    """Whatever the handle, the thrust, the reset and the drill's own depth (the arm moved
    along the plan, up to past the plan + margin), the drill's target (eq. 3 of the limited
    handle position) is never deeper than the plan + margin."""
    s = load_scenario()
    geometry = task_geometry(s)
    supervisor, sim, ctx, fix = supervisor_alone(s)
    q = np.array(_arm_at(arm_depth))
    fix("ur5.q_measured", q)
    p_T_tip = geometry.X_WT.inverse() @ tip_pose_jacobian(q)[1]
    assert p_T_tip[2] == pytest.approx(arm_depth, abs=1e-6)  # where the supervisor sees it
    x = np.array(x) * 1e-3
    fix("omega.x_Th", x)
    fix("f_sensor_T", [0.0, 0.0, -thrust])
    fix("reset", [reset])
    sim.AdvanceTo(steps * 0.001)
    x_limited = supervisor.GetOutputPort("x_Th_limited").Eval(ctx)
    p_T = geometry.X_WT.inverse() @ geometry.p_WD(x_limited)
    d_max = s.protocol.target_depth + s.safety.depth_margin
    assert p_T[2] <= d_max + 1e-12
    assert supervisor.GetOutputPort("d_limit").Eval(ctx)[0] <= d_max + 1e-12


def test_limit_joint_command_stops_at_the_limit_and_lets_the_joint_back():
    q = np.zeros(6)
    J = tip_pose_jacobian(np.array([0.3, -1.9, -1.6, -1.2, 1.57, 0.0]))[2]
    upper, lower = np.full(6, 1e-3), np.full(6, -1.0)
    u, joint, _ = limit_joint_command(q, np.full(6, 0.5), J, lower, upper, 0.1, 10.0)
    np.testing.assert_allclose(u, 0.01)
    assert joint == 1.0
    u, joint, _ = limit_joint_command(q + 2e-3, np.full(6, -0.5), J, lower, upper, 0.1, 10.0)
    np.testing.assert_allclose(u, -0.5)  # past its limit, a joint may always come back
    assert joint == 0.0
