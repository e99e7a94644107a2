"""The safety supervisor: the rules the robot enforces whatever the surgeon, the sensors or the
links do (the paper: "the robot will continuously monitor and enforce safety constraints").

It sits at the controller's boundary with the devices, in simulation and on hardware alike: it
reads every device output the controller reads (and the drivers' status), limits the handle
position the affine map turns into the drill's target, and gates the three commands (w, the
joint velocity, the handle force). Every ``safety.period`` (2 ms: a safety controller's
cycle; the CB3 takes a command every 8 ms, and the gates act on every 1 ms sample)
:class:`SupervisorLaw` evaluates the rules and latches what it finds; its state is the
supervisor's ``mode`` and ``reasons``.

Rules (``REASONS``), by response (``MODES``):

- ``limited`` (while it holds, not latched):
  - ``depth_limit``: the handle is past the depth limit, so the drill's target is capped at
    the limit (eq. 3 is linear: the target's depth is x_Th,z / k_scale, so capping x_Th,z at
    k_scale * d_limit caps the target at d_limit) and the handle meets a wall there
    (``safety.wall_stiffness``), a virtual fixture the surgeon feels. d_limit is the plan's
    ``protocol.target_depth + safety.depth_margin``, or where a stopped feed stopped;
  - ``feed_lead``: the handle asks for a target more than ``safety.feed_lead`` deeper than
    the drill is, so the target is capped there. The servo (eq. 4) feeds the drill at
    kp_position times that lead, and the bone's thrust follows the feed (F = C f^a rho^b),
    so the cap bounds the thrust the robot can drive into bone (0.6 mm: 6 mm/s, ~25 N in
    cancellous bone) whatever the handle does: a hand pushing while the arm was held, a
    spike. After a safe state the cap starts from zero and grows back to ``feed_lead`` over
    ``release_time`` (a soft restart: the arm, held while the hand pushed on, takes up the
    handle's lead gradually, not in one lunge). No wall: the surgeon feels the bone's thrust
    as the paper renders it;
  - ``joint_limit``, ``tool_speed``: the servo's command was clipped so no joint reaches its
    position limit sooner than ``joint_stop_time`` and the tip moves no faster than
    ``tool_speed_limit`` (:func:`limit_joint_command`, applied in the servo's compiled step).
- ``feed_stopped`` (latched): the feed is cut where the drill is (d_limit := the measured depth,
  the wall moves there) and w = 0 (the robot's drive stops; the surgeon keeps the stiff lateral
  axes and can withdraw):
  - ``lateral``: the tip is farther than ``lateral_limit`` from the planned axis;
  - ``thrust``: the low-passed thrust exceeds ``thrust_limit``;
  - ``ft_saturated``: the F/T sensor reports a saturated gauge (its reading is not the load);
  - ``breakthrough``: the drill exits a cortex. Ong & Bouazza-Marouf ("The detection of drill
    bit break-through for the enhancement of safety in mechatronic assisted orthopaedic
    drilling", Mechatronics 9(6), 1999) detect it as the filtered thrust collapsing while a
    feed-controlled drill advances. Here the feed is the surgeon's at w = 0, and a hand-held
    feed also drops the thrust when the drill stops or bounces back off hard cortex
    (stick-slip), so the rule asks for the drill's measured advance as well: the thrust,
    low-passed (``thrust_filter_time``; a steady-state Kalman filter of a random-walk force is
    this first-order filter), had a recent peak (decaying over ``peak_memory``) above
    ``breakthrough_min_thrust``, has fallen below ``breakthrough_drop`` of that peak and below
    ``breakthrough_residual``, and the tip is more than ``breakthrough_advance`` deeper than
    where the thrust last stood above ``breakthrough_min_thrust``: the drill is moving into
    where no bone pushes back. The cortex-to-cancellous step only halves the thrust, and a
    drill that stops or bounces is not deeper than its last contact.
- ``safe`` (latched): w = 0, zero joint velocity, the handle held where it was
  (``haptic.hold_stiffness``; after the reset the hold hands over to the command over
  ``safety.release_time``):
  - ``non_finite``: a non-finite value on any device input;
  - ``ur5_stale``, ``ft_stale``, ``ur5_not_running``, ``gaze_stale``: a driver's status says
    its stream is older than its limit, the arm is not running or not following a non-zero
    command (``hardware/ur5_lcm.py``: a protective stop, a stopped program, commands the driver
    skips) for ``hardware.ur5.ack_timeout`` (``hardware.*``; the gaze's only when w comes
    from it);
  - ``ft_fault``: the Net F/T box's status word has a fault bit other than saturation
    (``hardware/netft_rdt.py``: the gauges' excitation, the analog board, its supply, memory,
    configuration); its other bits are reported, not latched.

Latched rules stay until ``reset`` is 1 (the operator's console, or the live run's Meshcat
button) and the rule no longer holds. The handle force is always limited to the device's
``max_force`` (direction kept), so no command above the omega.3's 12 N ever leaves.

The rules' state is one compiled call (numba, ``_supervise``) behind one packed input; the
gates are closed form and run in Drake's C++ (``SymbolicVectorSystem``), feedthrough, so with
no rule firing every command passes unchanged.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from pydrake import symbolic as sym
from pydrake.math import RigidTransform
from pydrake.systems.framework import Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer, Multiplexer, SymbolicVectorSystem

from ortho_drake.config.scenario import HardwareConfig, SafetyConfig, Scenario
from ortho_drake.framework.ports import size
from ortho_drake.hardware.netft_rdt import FAULT_BITS
from ortho_drake.patient.geometry import TaskGeometry
from ortho_drake.robot.ur5_fk import tip_state

MODES = ("normal", "limited", "feed_stopped", "safe")
REASONS = ("depth_limit", "feed_lead", "joint_limit", "tool_speed", "lateral", "thrust",
           "ft_saturated", "breakthrough", "non_finite", "ur5_stale", "ft_stale",
           "ur5_not_running", "gaze_stale", "ft_fault")
(R_DEPTH, R_LEAD, R_JOINT, R_TOOL, R_LATERAL, R_THRUST, R_SATURATED, R_BREAKTHROUGH,
 R_NON_FINITE, R_UR5_STALE, R_FT_STALE, R_NOT_RUNNING, R_GAZE_STALE,
 R_FT_FAULT) = range(len(REASONS))
N_REASONS = len(REASONS)
LIMITING = REASONS[:R_LATERAL]

# The packed input of SupervisorLaw, in order (name, size): the controller's port names.
# The device ports' sizes are the port contract's.
INPUTS = (("omega.x_Th", size("omega.x_Th")), ("omega.xdot_Th", size("omega.xdot_Th")),
          ("ur5.q_measured", size("ur5.q_measured")), ("f_sensor_T", 3),
          ("ft.saturated", size("ft.saturated")), ("ur5.status", size("ur5.status")),
          ("ft.status", size("ft.status")), ("gaze.status", size("gaze.status")),
          ("gaze.sample", size("gaze.sample")), ("reset", 1), ("robot_limits", 2))
# What a simulated device reports: fresh, running, one good message, commands taken.
FRESH = {"ur5.status": [0.0, 7.0, 1.0, 0.0, 0.0], "ft.status": [0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
         "gaze.status": [0.0, 1.0, 0.0, 0.0, 0.0]}
# The law's state, in order (name, size).
STATE = (("mode", 1), ("flags", N_REASONS), ("z_target_Th", 1), ("z_wall_Th", 1),
         ("d_limit", 1), ("depth", 1), ("lateral", 1), ("thrust", 1), ("thrust_peak", 1),
         ("contact_depth", 1), ("lead_cap", 1))


def _offsets(layout) -> tuple[list[int], int]:
    starts, at = [], 0
    for _, n in layout:
        starts.append(at)
        at += n
    return starts, at


(S_MODE, S_FLAGS, S_Z_TARGET, S_Z_WALL, S_D_LIMIT, S_DEPTH, S_LATERAL, S_THRUST, S_PEAK,
 S_CONTACT, S_LEAD_CAP), STATE_SIZE = _offsets(STATE)
(U_X, U_XDOT, U_Q, U_F, U_SATURATED, U_UR5, U_FT, U_GAZE, U_SAMPLE, U_RESET,
 U_LIMITS), INPUT_SIZE = _offsets(INPUTS)

# Parameters of _supervise, by index.
(P_PERIOD, P_D_MAX, P_K_SCALE, P_LATERAL, P_THRUST, P_FILTER, P_BT_MIN, P_BT_DROP,
 P_BT_RESIDUAL, P_BT_ADVANCE, P_PEAK, P_UR5_TIMEOUT, P_STARTUP, P_ACK, P_FT_TIMEOUT,
 P_GAZE_TIMEOUT, P_WATCH_GAZE, P_LEAD, P_RELEASE, P_FT_FAULTS) = range(20)


# Not cached: with one cache entry of it on disk, its first call from Python in a process that
# had run a trial failed to box the result (numba 0.68.1, "NRT_adapt_ndarray_to_python:
# 'descr' is NULL"; not reproduced from a fresh cache). The servo's cached step has it
# compiled in, so trials load no less from the cache.
@njit(cache=False)
def limit_joint_command(q, u, J, lower, upper, stop_time, tool_speed):
    """The joint-velocity command u made safe at q: each joint slowed so it reaches its
    position limit no sooner than ``stop_time`` (u_i <= (upper_i - q_i) / stop_time and
    u_i >= (lower_i - q_i) / stop_time: a joint at its limit cannot go on, and can always come
    back), then the whole vector scaled so the tip speed |J_v u| is at most ``tool_speed``.
    Returns (u, joint_limited, tool_speed_limited)."""
    out = u.copy()
    joint = 0.0
    for i in range(6):
        hi = (upper[i] - q[i]) / stop_time
        lo = (lower[i] - q[i]) / stop_time
        if out[i] > hi:
            out[i], joint = hi, 1.0
        if out[i] < lo:
            out[i], joint = lo, 1.0
    # The tip's linear velocity (J's lower rows); a copy, as numba's matmul wants contiguous
    # operands and types a slice as of any layout.
    v = np.ascontiguousarray(J[3:, :]) @ out
    speed = np.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    tool = 0.0
    if speed > tool_speed:
        out *= tool_speed / speed
        tool = 1.0
    return out, joint, tool


@njit(cache=True)
def _all_finite(u):
    for value in u:
        if not math.isfinite(value):
            return False
    return True


@njit(cache=True)
def _supervise(s, u, t, prm, R_TW, p_TWo):
    """The next state (``STATE``) from the state ``s`` and the packed input u (``INPUTS``) at
    time t: the module docstring's rules."""
    out = s.copy()
    flags = s[S_FLAGS:S_FLAGS + N_REASONS].copy()
    now = np.zeros(N_REASONS)
    dt = prm[P_PERIOD]
    reset = u[U_RESET] > 0.5

    # Safe-state rules: non-finite inputs and stale or stopped streams. A real device's
    # values count once its stream has started (before, a driver reports NaN, and the ages
    # are infinite); a simulated device's stream reports itself started.
    ur5_age, mode, ur5_good, unacked = u[U_UR5], u[U_UR5 + 1], u[U_UR5 + 2], u[U_UR5 + 4]
    ft_age, ft_records = u[U_FT], u[U_FT + 2]
    gaze_age, gaze_good = u[U_GAZE], u[U_GAZE + 1]
    watch_gaze = prm[P_WATCH_GAZE] > 0.5
    finite = _all_finite(u[U_X:U_Q]) and _all_finite(u[U_RESET:])
    if ur5_good > 0.5:
        finite = finite and _all_finite(u[U_Q:U_F])
    if ft_records > 0.5:
        finite = finite and _all_finite(u[U_F:U_UR5])
    if watch_gaze and gaze_good > 0.5:
        finite = finite and _all_finite(u[U_SAMPLE:U_RESET])
    now[R_NON_FINITE] = 0.0 if finite else 1.0
    if ur5_good > 0.5:
        now[R_UR5_STALE] = 1.0 if ur5_age > prm[P_UR5_TIMEOUT] else 0.0
        now[R_NOT_RUNNING] = 1.0 if (abs(mode - 7.0) > 0.5 or unacked > prm[P_ACK]) else 0.0
    elif t > prm[P_STARTUP]:
        now[R_UR5_STALE] = 1.0
    if ft_records > 0.5:
        now[R_FT_STALE] = 1.0 if ft_age > prm[P_FT_TIMEOUT] else 0.0
        if math.isfinite(u[U_FT + 1]) and int(u[U_FT + 1]) & int(prm[P_FT_FAULTS]):
            now[R_FT_FAULT] = 1.0
    elif t > prm[P_STARTUP]:
        now[R_FT_STALE] = 1.0
    if watch_gaze:
        if gaze_good > 0.5:
            now[R_GAZE_STALE] = 1.0 if gaze_age > prm[P_GAZE_TIMEOUT] else 0.0
        elif t > prm[P_STARTUP]:
            now[R_GAZE_STALE] = 1.0

    # The drill as measured: depth and lateral offset of the tip in T; the thrust, filtered.
    depth, lateral = s[S_DEPTH], s[S_LATERAL]
    q = u[U_Q:U_F]
    if _all_finite(q):
        p_T = R_TW @ tip_state(q, np.zeros(6))[0] + p_TWo
        depth, lateral = p_T[2], np.hypot(p_T[0], p_T[1])
    a = min(dt / prm[P_FILTER], 1.0)
    thrust, peak, contact = s[S_THRUST], s[S_PEAK], s[S_CONTACT]
    f_z = -u[U_F + 2]
    if math.isfinite(f_z):
        thrust += a * (f_z - thrust)
    peak = max(thrust, peak * (1.0 - dt / prm[P_PEAK]))
    if thrust > prm[P_BT_MIN]:
        contact = depth

    # Feed-stopping rules.
    now[R_LATERAL] = 1.0 if lateral > prm[P_LATERAL] else 0.0
    now[R_THRUST] = 1.0 if thrust > prm[P_THRUST] else 0.0
    now[R_SATURATED] = 1.0 if u[U_SATURATED] > 0.5 else 0.0
    if (peak > prm[P_BT_MIN] and thrust < min(prm[P_BT_DROP] * peak, prm[P_BT_RESIDUAL])
            and depth > contact + prm[P_BT_ADVANCE]):
        now[R_BREAKTHROUGH] = 1.0

    # Latch (a reset clears what no longer holds), then the limits.
    for i in range(R_LATERAL, N_REASONS):
        flags[i] = now[i] if reset else max(flags[i], now[i])
    stopping = flags[R_LATERAL:R_NON_FINITE] > 0.5
    stopped = np.any(stopping)
    d_limit = s[S_D_LIMIT]
    if not stopped:
        d_limit = prm[P_D_MAX]
    elif not np.any(s[S_FLAGS + R_LATERAL:S_FLAGS + R_NON_FINITE] > 0.5):
        d_limit = min(max(depth, 0.0), prm[P_D_MAX])  # the feed stops where the drill is
    # The lead allowed: feed_lead, from zero again (over release_time) after a safe state.
    safe = np.any(flags[R_NON_FINITE:] > 0.5)
    lead = 0.0 if safe else min(s[S_LEAD_CAP] + prm[P_LEAD] * dt / prm[P_RELEASE],
                                prm[P_LEAD])
    z_wall = prm[P_K_SCALE] * d_limit
    z_target = prm[P_K_SCALE] * min(d_limit, depth + lead)
    handle_z = u[U_X + 2]
    flags[R_DEPTH] = 1.0 if handle_z > z_wall else 0.0
    flags[R_LEAD] = 1.0 if z_target < handle_z <= z_wall else 0.0
    flags[R_JOINT], flags[R_TOOL] = u[U_LIMITS], u[U_LIMITS + 1]

    if safe:
        out[S_MODE] = 3.0
    elif stopped:
        out[S_MODE] = 2.0
    elif np.any(flags[:R_LATERAL] > 0.5):
        out[S_MODE] = 1.0
    else:
        out[S_MODE] = 0.0
    out[S_FLAGS:S_FLAGS + N_REASONS] = flags
    out[S_Z_TARGET], out[S_Z_WALL], out[S_D_LIMIT] = z_target, z_wall, d_limit
    out[S_DEPTH], out[S_LATERAL] = depth, lateral
    out[S_THRUST], out[S_PEAK], out[S_CONTACT] = thrust, peak, contact
    out[S_LEAD_CAP] = lead
    return out


def supervisor_parameters(safety: SafetyConfig, hardware: HardwareConfig, target_depth: float,
                          k_scale: float, watch_gaze: bool) -> np.ndarray:
    """The parameter vector of ``_supervise`` (its period is ``safety.period``)."""
    prm = np.empty(20)
    prm[P_PERIOD], prm[P_D_MAX], prm[P_K_SCALE] = safety.period, \
        target_depth + safety.depth_margin, k_scale
    prm[P_LATERAL], prm[P_THRUST], prm[P_FILTER] = safety.lateral_limit, safety.thrust_limit, \
        safety.thrust_filter_time
    prm[P_BT_MIN], prm[P_BT_DROP] = safety.breakthrough_min_thrust, safety.breakthrough_drop
    prm[P_BT_RESIDUAL], prm[P_BT_ADVANCE] = safety.breakthrough_residual, \
        safety.breakthrough_advance
    prm[P_PEAK], prm[P_LEAD], prm[P_RELEASE] = safety.peak_memory, safety.feed_lead, \
        safety.release_time
    prm[P_UR5_TIMEOUT], prm[P_STARTUP] = hardware.ur5.status_timeout, \
        hardware.ur5.startup_timeout
    prm[P_ACK], prm[P_FT_TIMEOUT] = hardware.ur5.ack_timeout, hardware.ft.timeout
    prm[P_GAZE_TIMEOUT], prm[P_WATCH_GAZE] = hardware.gaze.timeout, float(watch_gaze)
    prm[P_FT_FAULTS] = float(FAULT_BITS)
    return prm


class SupervisorLaw(LeafSystem):
    """Input ``u`` (``INPUTS`` packed, 48); state output ``state`` (``STATE``, 23), one
    compiled step every ``period``."""

    def __init__(self, prm: np.ndarray, X_WT: RigidTransform):
        super().__init__()
        X_TW = X_WT.inverse()
        self._R_TW = X_TW.rotation().matrix().copy()
        self._p_TWo = X_TW.translation().copy()
        self._prm = prm
        self._u = self.DeclareVectorInputPort("u", INPUT_SIZE)
        initial = np.zeros(STATE_SIZE)
        initial[S_D_LIMIT] = prm[P_D_MAX]
        initial[S_Z_WALL] = prm[P_K_SCALE] * prm[P_D_MAX]
        initial[S_Z_TARGET] = prm[P_K_SCALE] * min(prm[P_D_MAX], prm[P_LEAD])
        initial[S_LEAD_CAP] = prm[P_LEAD]
        group = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(prm[P_PERIOD], 0.0, self._update)
        self.DeclareStateOutputPort("state", group)

    def update(self, state: np.ndarray, u: np.ndarray, t: float) -> np.ndarray:
        """The next state from a state, the packed input and the time (for tests)."""
        return _supervise(np.asarray(state, float), np.asarray(u, float), float(t), self._prm,
                          self._R_TW, self._p_TWo)

    def _update(self, context, discrete_state):
        discrete_state.get_mutable_vector().SetFromVector(self.update(
            context.get_discrete_state_vector().value(), self._u.Eval(context),
            context.get_time()))


def _finite(values) -> sym.Formula:
    return sym.logical_and(*[abs(v) < math.inf for v in values])


# The gates' packed input and output, in order (name, size).
GATE_INPUTS = (("x_Th", 3), ("xdot_Th", 3), ("w", 1), ("v_cmd", 6), ("f_cmd_Th", 3), ("mode", 1),
               ("z_target_Th", 1), ("z_wall_Th", 1))
GATE_OUTPUTS = (("x_Th_limited", 3), ("w", 1), ("v_cmd", 6), ("f_cmd_Th", 3))


def gates(hold_stiffness: float, damping: tuple[float, float, float], wall_stiffness: float,
          max_force: float, period: float, release_time: float) -> SymbolicVectorSystem:
    """What the supervisor lets through, in one closed-form system (Drake C++): input
    ``GATE_INPUTS`` packed, output ``GATE_OUTPUTS`` packed, feedthrough.

    - ``x_Th_limited``: the handle position with z capped at z_target_Th (the depth limit and
      the lead cap), what the affine map may turn into the drill's target;
    - ``w``: w, or 0 in feed_stopped and safe (or not finite);
    - ``v_cmd``: the joint velocity, or zeros in safe (or not finite);
    - ``f_cmd_Th``: normally the command plus the wall -wall_stiffness (x_z - z_wall_Th) on z
      while the handle is past z_wall_Th; in safe the hold force K (x_hold - x) - D xdot,
      x_hold where the handle was a period before the safe state began; after it, for
      ``release_time``, a blend that hands the handle back from the hold to the command
      linearly (a hand that pushed against the hold does not lunge when it ends); zero if
      anything it needs is not finite; then limited in norm to ``max_force`` (direction
      kept), as the device would.

    State [x_hold (3), hold share (1)], every ``period``: x_hold follows x while the share is
    0; the share is 1 while safe, then falls to 0 over release_time."""
    u = sym.MakeVectorContinuousVariable(sum(n for _, n in GATE_INPUTS), "u")
    state = sym.MakeVectorContinuousVariable(4, "s")
    x, xdot, w, v, f = u[0:3], u[3:6], u[6], u[7:13], u[13:16]
    mode, z_target, z_wall = u[16], u[17], u[18]
    x_hold, share = state[:3], state[3]
    held = mode > 2.5
    feed = mode < 1.5
    x_limited = [x[0], x[1], sym.min(x[2], z_target)]
    w_out = sym.if_then_else(sym.logical_and(feed, abs(w) < math.inf), w, 0.0)
    moving = sym.logical_and(sym.logical_not(held), _finite(v))
    v_out = [sym.if_then_else(moving, v[i], 0.0) for i in range(6)]

    wall = -wall_stiffness * sym.max(x[2] - z_wall, 0.0)
    normal = [f[0], f[1], f[2] + wall]
    hold = [hold_stiffness * (x_hold[i] - x[i]) - damping[i] * xdot[i] for i in range(3)]
    weight = sym.if_then_else(held, 1.0, share)
    hold_good = _finite(list(x) + list(xdot) + list(x_hold))
    normal_good = _finite(list(x) + list(xdot) + list(f) + [z_wall])
    blended = [weight * hold[i] + (1.0 - weight) * normal[i] for i in range(3)]
    raw = [sym.if_then_else(held, sym.if_then_else(hold_good, hold[i], 0.0),
                            sym.if_then_else(share > 0.0, sym.if_then_else(
                                sym.logical_and(hold_good, normal_good), blended[i], 0.0),
                                sym.if_then_else(normal_good, normal[i], 0.0)))
           for i in range(3)]
    norm = sym.sqrt(raw[0] ** 2 + raw[1] ** 2 + raw[2] ** 2)
    scale = sym.if_then_else(norm > max_force, max_force / norm, 1.0)
    step = period / release_time
    update = [sym.if_then_else(sym.logical_or(held, share > 0.0), x_hold[i], x[i])
              for i in range(3)]
    update.append(sym.if_then_else(held, 1.0, sym.max(share - step, 0.0)))
    output = [*x_limited, w_out, *v_out, *[raw[i] * scale for i in range(3)]]
    return SymbolicVectorSystem(state=state, input=u, dynamics=update, output=output,
                                time_period=period)


class SafetySupervisor(Diagram):
    """The supervisor (module docstring) as one Diagram.

    Inputs: the device outputs and status of ``INPUTS`` by their names (``omega.x_Th``,
    ``omega.xdot_Th``, ``ur5.q_measured``, ``f_sensor_T`` (3, N, the sensed force in T),
    ``ft.saturated``, ``ur5.status``, ``ft.status``, ``gaze.status``, ``gaze.sample``),
    ``reset`` (1), ``robot_limits`` (2: the servo's joint_limited, tool_speed_limited), and the
    commands to guard: ``w`` (1), ``v_cmd`` (6, rad/s), ``f_cmd_Th`` (3, N).
    Outputs: ``x_Th_limited`` (3, m, the handle position the affine map may use: z capped at
    k_scale min(d_limit, measured depth + feed_lead)), the guarded
    ``w``, ``v_cmd``, ``f_cmd_Th``; ``mode`` (1, index into ``MODES``), ``reasons`` (13, the
    flags of ``REASONS``), ``d_limit`` (1, m, the depth the drill may reach).
    """

    def __init__(self, safety: SafetyConfig, hardware: HardwareConfig, hold_stiffness: float,
                 damping: tuple[float, float, float], max_force: float, period: float,
                 target_depth: float, k_scale: float, X_WT: RigidTransform,
                 watch_gaze: bool):
        """``period``: the gates' (the haptic law's, 1 ms); the rules run every
        ``safety.period``."""
        super().__init__()
        prm = supervisor_parameters(safety, hardware, target_depth, k_scale, watch_gaze)
        builder = DiagramBuilder()
        inputs = builder.AddNamedSystem("inputs", Multiplexer([n for _, n in INPUTS]))
        self.law = builder.AddNamedSystem("law", SupervisorLaw(prm, X_WT))
        split = builder.AddNamedSystem("state", Demultiplexer([n for _, n in STATE]))
        builder.Connect(inputs.get_output_port(), self.law.get_input_port())
        builder.Connect(self.law.get_output_port(), split.get_input_port())
        for i, (name, _) in enumerate(INPUTS):
            builder.ExportInput(inputs.get_input_port(i), name)
        state = {name: split.get_output_port(i) for i, (name, _) in enumerate(STATE)}

        gate_in = builder.AddNamedSystem("gate_inputs", Multiplexer(
            [n for _, n in GATE_INPUTS]))
        self.gates = builder.AddNamedSystem("gates", gates(
            hold_stiffness, damping, safety.wall_stiffness, max_force, period,
            safety.release_time))
        gate_out = builder.AddNamedSystem("gate_outputs", Demultiplexer(
            [n for _, n in GATE_OUTPUTS]))
        builder.Connect(gate_in.get_output_port(), self.gates.get_input_port())
        builder.Connect(self.gates.get_output_port(), gate_out.get_input_port())
        for i, (name, _) in enumerate(GATE_INPUTS):
            if name in ("x_Th", "xdot_Th"):
                builder.ConnectInput(f"omega.{name}", gate_in.get_input_port(i))
            elif name in state:
                builder.Connect(state[name], gate_in.get_input_port(i))
            else:
                builder.ExportInput(gate_in.get_input_port(i), name)
        for i, (name, _) in enumerate(GATE_OUTPUTS):
            builder.ExportOutput(gate_out.get_output_port(i), name)

        for name in ("mode", "d_limit"):
            builder.ExportOutput(state[name], name)
        builder.ExportOutput(state["flags"], "reasons")
        builder.BuildInto(self)
        self.set_name("safety")

    @staticmethod
    def for_scenario(scenario: Scenario, geometry: TaskGeometry,
                     watch_gaze: bool) -> SafetySupervisor:
        """The supervisor of ``scenario``'s limits on ``geometry``'s plan; ``watch_gaze``: w
        comes from the gaze, so its stream is watched."""
        haptic = scenario.haptic
        return SafetySupervisor(
            scenario.safety, scenario.hardware, haptic.hold_stiffness, tuple(haptic.D),
            scenario.device.max_force, haptic.period, scenario.protocol.target_depth,
            geometry.k_scale, geometry.X_WT, watch_gaze)
