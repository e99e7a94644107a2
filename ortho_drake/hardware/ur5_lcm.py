"""The UR5 over LCM, wire-compatible with drake-ur-driver (the station's ``ur5`` device with
``hardware.ur5: !LcmUr5Driver``; the emulator's side is ``hardware/ur5_emulator.py``).

drake-ur-driver's rules (``drake-ur-driver/ur_driver.cc``), which everything here follows:

- ``getCommandMessage`` skips a command whose ``control_mode_expected`` is not the driver's
  ``--control_mode`` (default ``position``: start it with ``--control_mode=velocity``), or
  whose ``utime`` is more than ``--expire_sec`` (default 0.1 s) from its
  ``std::chrono::system_clock`` in microseconds since the Unix epoch;
- ``handleCommandMessage`` runs every 8 ms (``handleTimeout(1000 / 125)``): the newest valid
  command is written as speedj (URScript ``speedj(qd, 40.0, steptime)`` in the client library's
  ``external_control.urscript``); a cycle without one repeats the previous, and after
  ``--command_stop_limit`` (5) such cycles it stops writing commands (the script's
  ``stopj(4.0)``) until one comes;
- ``handleStatusMessage`` publishes ``lcmt_ur_status`` at the RTDE's 125 Hz, ``utime`` its
  system clock, ``robot_utime`` the controller's timestamp, ``joint_velocity_desired`` the
  controller's target_qd. There is no safety-mode field: a protective stop shows as
  ``robot_mode`` 7 (running) with target_qd at zero.

``Ur5CommandSender`` turns ``v_cmd`` into ``lcmt_ur_command`` in velocity mode, ``utime`` the
sender's clock (``hardware/clock.py``: the wall clock on the real kit), published every
``command_period``. A non-finite command is sent as zero velocity (the robot stops).

``Ur5StatusReceiver`` reads ``lcmt_ur_status`` (as raw bytes, ``raw_lcm.py``) every ``period``:
the joint positions and velocities of the newest good status, and ``status`` = [age, robot_mode,
good messages, bad messages, unexecuted]:

- age (s): since the newest good status arrived, on the clock; never less than its own stamp
  says (``now - utime``), so a status that arrives late is as old as it is;
- unexecuted (s): how long the arm, as of the newest status, has not followed a non-zero
  command (:func:`follows`): its target_qd neither within ``ACK_RELATIVE`` of one of the
  commands of the last ``ACK_WINDOW`` command periods and ``status_timeout`` (a status that
  old is still fresh), plus how late the status came after the one before, nor moving toward
  the newest. The tolerance is relative to the command's size, so it holds at drilling's
  0.003 rad/s as at 1 rad/s. The timer restarts only when the arm is seen following, or when
  there is nothing to follow (every recent command zero), not when the command changes; when
  the statuses stop it stops too (that is the stale rule's).

A message that does not decode as ``lcmt_ur_status`` (another type's fingerprint, truncated) or
carries a non-finite joint value is counted as bad and dropped; before the first good status q
and v are NaN (the controller's servo then holds the arm).
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import DiagramBuilder, InputPort, LeafSystem, OutputPort
from pydrake.systems.lcm import LcmPublisherSystem
from pydrake.systems.primitives import PassThrough

from ortho_drake.config.scenario import LcmUr5Driver
from ortho_drake.hardware.clock import Clock, WallClock, utime
from ortho_drake.hardware.lcmtypes.drake_ur_driver import lcmt_ur_command, lcmt_ur_status
from ortho_drake.hardware.raw_lcm import DECODE_ERRORS, RawLcmMessage, add_raw_receiver

ROBOT_MODE_RUNNING = lcmt_ur_status.kRunning
# The arm follows a command when its target_qd is within this fraction of the command's size
# (largest joint) of it: speedj at 40 rad/s^2 reaches a drilling command within a millisecond,
# so a tenth of it apart is an arm doing something else.
ACK_RELATIVE = 0.05
# rad/s: below this a velocity is zero (a double's noise on the way, far below drilling's
# 0.003 rad/s; the property test goes down to 1e-4 rad/s).
ACK_FLOOR = 1e-6
# Command periods over which a command still counts as in effect: it is sent within one, the
# driver writes it within the next, the status that shows it comes within a third. A status
# that comes late after the one before (a loaded PC, a network hiccup) shows a command that
# much older, so the window grows by how much more than a period the gap between them was.
ACK_WINDOW = 3
RECENT = 32  # commands remembered (the servo changes it at most once a period)


def follows(target_qd: np.ndarray, previous_qd: np.ndarray, commands: np.ndarray) -> bool:
    """Whether an arm whose target_qd went from ``previous_qd`` to ``target_qd`` follows the
    recent ``commands`` (rows, newest first): it is within ``ACK_RELATIVE`` of one of them, or
    it moved toward the newest (speedj still ramping to a large step)."""
    for command in commands:
        size = np.max(np.abs(command))
        if np.max(np.abs(target_qd - command)) <= ACK_RELATIVE * size + ACK_FLOOR:
            return True
    newest = commands[0]
    before = np.max(np.abs(previous_qd - newest))
    after = np.max(np.abs(target_qd - newest))
    return after < before - ACK_FLOOR


def _nothing_to_follow(followed: float, last_moving: float, in_effect_since: float) -> bool:
    """Whether the "not following" clock restarts whatever the arm does: it never started, or
    every command in effect (replaced at ``in_effect_since`` or later) is within ``ACK_FLOOR``
    of standing still, i.e. the newest moving one was replaced (``last_moving``) before."""
    return math.isnan(followed) or last_moving < in_effect_since


class Ur5StatusReceiver(LeafSystem):
    """Inputs ``status_message`` (RawLcmMessage of ``lcmt_ur_status``) and ``v_cmd`` (6, what
    we command). State outputs ``q_measured`` (6, rad), ``v_measured`` (6, rad/s) and
    ``status`` (5: age s, robot_mode, good messages, bad messages, unexecuted s). Polled
    every ``period`` and at initialization; ages on ``clock``."""

    def __init__(self, period: float, command_period: float = 0.008,
                 clock: Clock | None = None, status_timeout: float = 0.05):
        super().__init__()
        self.command_period = command_period
        # A status is fresh up to status_timeout old: it may show a command that much older.
        self.window = ACK_WINDOW * command_period + status_timeout
        self.clock = clock or WallClock()
        self._message = self.DeclareAbstractInputPort("status_message",
                                                      AbstractValue.Make(RawLcmMessage()))
        self._v_cmd = self.DeclareVectorInputPort("v_cmd", 6)
        self._q = self.DeclareDiscreteState(np.full(6, np.nan))
        self._v = self.DeclareDiscreteState(np.full(6, np.nan))
        self._status = self.DeclareDiscreteState(np.array([math.inf, -1.0, 0.0, 0.0, 0.0]))
        # [serial of the last message seen, when the newest good status arrived, its stamp
        # (s), when the arm was last seen following (NaN: not yet), when the newest non-zero
        # command among the recent ones was replaced (inf: it is the newest; -inf: none), its
        # target_qd (6) and the one before (6)]
        self._seen = self.DeclareDiscreteState(
            np.concatenate(([0.0, -math.inf, -math.inf, math.nan, -math.inf], np.zeros(12))))
        # The recent commands, newest first (RECENT x 6), and when each was replaced (RECENT).
        self._recent = self.DeclareDiscreteState(np.r_[np.zeros(6 * RECENT), math.inf,
                                                       np.full(RECENT - 1, -math.inf)])
        self.DeclareInitializationDiscreteUpdateEvent(self._poll)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._poll)
        for name, group in (("q_measured", self._q), ("v_measured", self._v),
                            ("status", self._status)):
            self.DeclareStateOutputPort(name, group)

    def _poll(self, context, discrete_state):
        now = self.clock.now(context)
        seen = context.get_discrete_state(self._seen).value()
        recent = context.get_discrete_state(self._recent).value()
        v_cmd = self._v_cmd.Eval(context)
        message = self._message.Eval(context)
        if message.serial == seen[0] and v_cmd.tolist() == recent[:6].tolist():
            # Seven polls in eight: no new status, the same command. Only the clock moves, so
            # only the age and the "nothing to follow" restart can change; done from the state
            # as it is, in plain Python (the 1 kHz loop's largest callback otherwise).
            self._keep_time(context, discrete_state, now, seen)
            return
        serial, arrived, stamp, followed = seen[:4]
        target_qd, previous_qd = seen[5:11], seen[11:17]
        commands = recent[:6 * RECENT].reshape(RECENT, 6).copy()
        replaced = recent[6 * RECENT:].copy()
        v_cmd = np.asarray(v_cmd, float)
        if not np.array_equal(v_cmd, commands[0]):
            commands[1:], replaced[1:] = commands[:-1], replaced[:-1]
            commands[0], replaced[0], replaced[1] = v_cmd, math.inf, now
        _, mode, good, bad, _ = context.get_discrete_state(self._status).value()
        fresh, gap = False, 0.0
        if message.serial != serial:
            serial = message.serial
            status = _decode_status(message.data)
            if status is None:
                bad += 1
            else:
                q, v, executing, mode, stamped = status
                received = self.clock.received(message, context)
                # How much later than a period after the one before it came.
                gap = max(received - arrived - self.command_period, 0.0) \
                    if math.isfinite(arrived) else 0.0
                good, fresh = good + 1, True
                arrived, stamp = received, stamped
                previous_qd, target_qd = target_qd, executing
                discrete_state.set_value(self._q, q)
                discrete_state.set_value(self._v, v)
        moving = np.max(np.abs(commands), axis=1) > ACK_FLOOR
        last_moving = float(np.max(replaced[moving])) if moving.any() else -math.inf
        since = now - self.window - gap
        if _nothing_to_follow(followed, last_moving, since) or (
                fresh and follows(target_qd, previous_qd, commands[replaced >= since])):
            followed = now  # nothing to follow, or the arm follows
        discrete_state.set_value(self._seen, np.concatenate(
            ([serial, arrived, stamp, followed, last_moving], target_qd, previous_qd)))
        discrete_state.set_value(self._recent, np.concatenate((commands.ravel(), replaced)))
        self._set_status(discrete_state, now, arrived, stamp, followed, (mode, good, bad))

    def _keep_time(self, context, discrete_state, now, seen) -> None:
        """The poll when neither the status nor the command changed: the full poll's rule
        without a new status (the gap after the one before is zero)."""
        arrived, stamp, followed, last_moving = seen[1], seen[2], seen[3], seen[4]
        if _nothing_to_follow(followed, last_moving, now - self.window):
            followed = now
            discrete_state.get_mutable_value(self._seen)[3] = now
        self._set_status(discrete_state, now, arrived, stamp, followed)

    def _set_status(self, discrete_state, now, arrived, stamp, followed,
                    counts: tuple[float, float, float] | None = None) -> None:
        """Writes the status's age and unexecuted time and, if given, its (robot_mode, good,
        bad); the rest stays as it was."""
        age = max(now - arrived, now - stamp)
        # As of the newest status: a stream that stops is the stale rule's, not this one's.
        unexecuted = max(arrived - followed, 0.0) if math.isfinite(arrived) else 0.0
        status = discrete_state.get_mutable_value(self._status)  # in place: every poll
        status[0], status[4] = age, unexecuted
        if counts is not None:
            status[1], status[2], status[3] = counts


def _decode_status(data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray, float,
                                         float] | None:
    """(q, v, v_desired, robot_mode, utime in s) of an ``lcmt_ur_status``, or None if it does
    not decode or is not finite."""
    try:
        status = lcmt_ur_status.decode(data)
    except DECODE_ERRORS:
        return None
    q, v = np.array(status.joint_position, float), np.array(status.joint_velocity, float)
    v_desired = np.array(status.joint_velocity_desired, float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))
            and np.all(np.isfinite(v_desired))):
        return None
    return q, v, v_desired, float(status.robot_mode), status.utime * 1e-6


class Ur5CommandSender(LeafSystem):
    """Input ``v_cmd`` (6, rad/s). Output ``command_message`` (``lcmt_ur_command``, velocity
    mode, ``utime`` on ``clock``). A non-finite v_cmd is sent as zero velocity."""

    def __init__(self, clock: Clock | None = None):
        super().__init__()
        self.clock = clock or WallClock()
        self._v = self.DeclareVectorInputPort("v_cmd", 6)
        self.DeclareAbstractOutputPort("command_message",
                                       lambda: AbstractValue.Make(lcmt_ur_command()), self._calc)

    @staticmethod
    def command(t: float, v_cmd: np.ndarray) -> lcmt_ur_command:
        """The message for v_cmd at clock time t (s)."""
        message = lcmt_ur_command()
        message.utime = utime(t)
        v = np.asarray(v_cmd, float)
        message.joint_velocity = (v if np.all(np.isfinite(v)) else np.zeros(6)).tolist()
        message.control_mode_expected = lcmt_ur_command.kVelocity
        return message

    def _calc(self, context, output):
        output.set_value(self.command(self.clock.now(context), self._v.Eval(context)))


def add_ur5_lcm_driver(builder: DiagramBuilder, config: LcmUr5Driver, lcm, period: float,
                       clock: Clock | None = None) -> dict[str, InputPort | OutputPort]:
    """The UR5 behind drake-ur-driver's messages on ``lcm`` (a DrakeLcm the builder's Diagram
    pumps with an LcmInterfaceSystem), as the station's ports ``ur5.v_cmd``, ``ur5.q_measured``,
    ``ur5.v_measured`` and ``ur5.status``. Status polled every ``period``; the first status is
    waited for up to ``config.startup_timeout`` s (wall time) when the run initializes.
    Messages are stamped and aged on ``clock`` (default the wall clock)."""
    clock = clock or WallClock()
    receiver = add_raw_receiver(builder, "ur5_status", config.status_channel, lcm,
                                Ur5StatusReceiver(period, config.command_period, clock,
                                                  config.status_timeout),
                                wait=config.startup_timeout)
    sender = builder.AddNamedSystem("ur5_command", Ur5CommandSender(clock))
    # One entry for v_cmd: what is sent is also what the status is checked against.
    v_cmd = builder.AddNamedSystem("ur5_v_cmd", PassThrough(6))
    builder.Connect(v_cmd.get_output_port(), sender.get_input_port())
    builder.Connect(v_cmd.get_output_port(), receiver.GetInputPort("v_cmd"))
    publisher = builder.AddNamedSystem("ur5_command_publisher", LcmPublisherSystem.Make(
        config.command_channel, lcmt_ur_command, lcm, publish_period=config.command_period))
    builder.Connect(sender.get_output_port(), publisher.get_input_port())
    return {"ur5.v_cmd": v_cmd.get_input_port(),
            "ur5.q_measured": receiver.GetOutputPort("q_measured"),
            "ur5.v_measured": receiver.GetOutputPort("v_measured"),
            "ur5.status": receiver.GetOutputPort("status")}
