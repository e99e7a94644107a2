"""The UR5 through drake-ur-driver outside a trial: the start-up check, homing and the moves of
the F/T calibration.

These run before the trial's Diagram exists, as a plain 125 Hz loop: ``Ur5Link.tick(v)`` sends
one velocity command (``lcmt_ur_command``, velocity mode, ``utime`` on the clock), waits one
command period and reads the statuses that came. Every tick checks what the trial's safety
supervisor checks of the arm (``systems/controller/safety.py``): the status fresh, robot_mode
running, and the arm following a non-zero command (``hardware/ur5_lcm.follows``); anything
else stops the arm (zero commands) and raises ``HardwareError`` with what was seen.

``startup_check`` is what a hardware trial runs first (``cli.py``), and refuses to start, with
what to do, when:

- no status comes within ``hardware.ur5.startup_timeout`` (the driver is not running, or on
  another LCM URL or channel);
- the driver's clock is further than half of ``expire_sec`` from ours (the median of arrival
  minus ``utime`` over the first statuses): drake-ur-driver would drop our commands;
- ``robot_mode`` is not running;
- the arm is further than ``home_tolerance`` from q0 (``ortho-drake home`` brings it there);
- the driver does not execute what it is sent: the last joint, which spins the drill about its
  own axis, is turned at ``probe_speed`` for three command periods and back, and target_qd
  must follow (it does not when the driver runs in another ``--control_mode`` or drops the
  commands as expired).

In a test the emulator runs in the same process: ``pace`` advances its Simulator by one command
period and ``now`` reads its clock, instead of sleeping on the wall clock.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from ortho_drake.config.scenario import Scenario
from ortho_drake.hardware.lcmtypes.drake_ur_driver import lcmt_ur_status
from ortho_drake.hardware.raw_lcm import DECODE_ERRORS
from ortho_drake.hardware.ur5_lcm import ACK_FLOOR, Ur5CommandSender, follows
from ortho_drake.models.ur5 import JOINT_NAMES
from ortho_drake.robot.ur5_fk import tip_state

PROBE_PERIODS = 3  # command periods each way of the start-up probe
CLOCK_SAMPLES = 5  # statuses whose arrival minus utime gives the clock offset
HOME_ACCELERATION = 0.5  # rad/s^2: homing slows down into q0 no harder than this


class HardwareError(RuntimeError):
    """The arm or its driver is not as a trial needs it; the message says what and what to do."""


class Ur5Link:
    """drake-ur-driver's messages on ``lcm`` (a DrakeLcm) for ``scenario.hardware.ur5``.
    ``now()`` is the clock the commands are stamped and the statuses aged by (default the
    wall clock); ``pace()`` waits one command period (default: sleeps to the next tick)."""

    def __init__(self, scenario: Scenario, lcm, now: Callable[[], float] | None = None,
                 pace: Callable[[], None] | None = None):
        self.scenario, self.config, self.lcm = scenario, scenario.hardware.ur5, lcm
        self.now = now or time.time
        self.pace = pace or self._sleep_to_next_tick
        self._next_tick = None
        self.status: lcmt_ur_status | None = None
        self.arrived = -math.inf
        self.offsets: list[float] = []  # arrival minus utime of each status, s
        self.previous_qd = np.zeros(6)
        self.recent = [np.zeros(6)]  # the commands of the last few periods, newest first
        self.unfollowed_since: float | None = None
        lcm.Subscribe(self.config.status_channel, self._on_status)

    def _on_status(self, data: bytes) -> None:
        try:
            status = lcmt_ur_status.decode(data)
        except DECODE_ERRORS:
            return
        if not all(math.isfinite(x) for x in (*status.joint_position, *status.joint_velocity,
                                             *status.joint_velocity_desired)):
            return
        if self.status is not None:
            self.previous_qd = np.array(self.status.joint_velocity_desired)
        self.status, self.arrived = status, self.now()
        self.offsets.append(self.arrived - status.utime * 1e-6)

    def _sleep_to_next_tick(self) -> None:
        period = self.config.command_period
        now = time.monotonic()
        self._next_tick = now + period if self._next_tick is None else self._next_tick + period
        if self._next_tick < now - period:  # fell far behind: start the cadence again
            self._next_tick = now
        time.sleep(max(self._next_tick - now, 0.0))

    @property
    def q(self) -> np.ndarray:
        return np.array(self.status.joint_position, float)

    def target_qd(self) -> np.ndarray:
        return np.array(self.status.joint_velocity_desired, float)

    def wait_for_status(self) -> None:
        """Waits up to ``startup_timeout`` for statuses (sending nothing); HardwareError if none
        comes."""
        deadline = self.now() + max(self.config.startup_timeout, 0.1)
        while len(self.offsets) < CLOCK_SAMPLES and self.now() < deadline:
            self.pace()
            self.lcm.HandleSubscriptions(0)
        if self.status is None:
            raise HardwareError(
                f"no lcmt_ur_status on {self.config.status_channel} ({self.config.lcm_url}) "
                f"within {self.config.startup_timeout:g} s: is drake-ur-driver running with "
                "--lcm_url and --lcm_status_channel as hardware.ur5 says?")

    def tick(self, v: np.ndarray) -> None:
        """Sends ``v`` (rad/s) for one command period and checks the arm; on a fault, zero
        commands and HardwareError."""
        v = np.asarray(v, float)
        if not np.array_equal(v, self.recent[0]):
            self.recent = [v, *self.recent][:3]
        self.send(v)
        problem = self.problem()
        if problem:
            self.stop()
            raise HardwareError(problem)

    def problem(self) -> str:
        """What is wrong with the arm now (empty: nothing)."""
        config, now = self.config, self.now()
        age = max(now - self.arrived, now - self.status.utime * 1e-6)
        if age > config.status_timeout:
            return (f"the UR5's status is {age:.3f} s old (hardware.ur5.status_timeout = "
                    f"{config.status_timeout:g} s): the driver or the network stopped")
        if self.status.robot_mode != lcmt_ur_status.kRunning:
            return (f"the UR5's robot_mode is {self.status.robot_mode}, not running (7): "
                    "release the brakes and start the program on the pendant")
        if max(np.max(np.abs(c)) for c in self.recent) <= ACK_FLOOR or follows(
                self.target_qd(), self.previous_qd, np.array(self.recent)):
            self.unfollowed_since = None
        elif self.unfollowed_since is None:
            self.unfollowed_since = now
        elif now - self.unfollowed_since > config.ack_timeout:
            return (f"the UR5 has not followed the commanded {self.recent[0].round(4)} rad/s "
                    f"for {now - self.unfollowed_since:.3f} s (target_qd "
                    f"{self.target_qd().round(4)}): a protective stop, the program stopped, "
                    "or drake-ur-driver skipping the commands")
        return ""

    def stop(self, periods: int = 3) -> None:
        """Zero commands for a few periods (no checks: the arm is being stopped)."""
        for _ in range(periods):
            self.send(np.zeros(6))

    def send(self, v: np.ndarray) -> None:
        """Sends ``v`` (rad/s), waits one command period and reads the statuses that came;
        checks nothing (``tick`` does)."""
        self.lcm.Publish(self.config.command_channel,
                         Ur5CommandSender.command(self.now(), v).encode())
        self.pace()
        self.lcm.HandleSubscriptions(0)

    def settle(self, seconds: float) -> None:
        """Zero commands for ``seconds``, checked."""
        for _ in range(max(int(round(seconds / self.config.command_period)), 1)):
            self.tick(np.zeros(6))

    def move_to(self, q_goal: np.ndarray, tolerance: float | None = None) -> None:
        """speedj to ``q_goal``: all joints together, at most ``home_speed`` per joint and
        ``safety.tool_speed_limit`` at the tip, slowing at ``HOME_ACCELERATION`` into the
        goal; done within ``tolerance`` (default half of ``home_tolerance``), then stopped."""
        q_goal = np.asarray(q_goal, float)
        tolerance = tolerance if tolerance is not None else 0.5 * self.config.home_tolerance
        tool_limit = self.scenario.safety.tool_speed_limit
        while True:
            error = q_goal - self.q
            distance = np.max(np.abs(error))
            if distance <= tolerance:
                break
            # The last term keeps a tick's step a tenth of what is left: no overshoot.
            speed = min(self.config.home_speed, math.sqrt(2 * HOME_ACCELERATION * distance),
                        10.0 * distance)
            v = error / distance * speed
            tip_speed = np.linalg.norm(tip_state(self.q, v)[1])
            if tip_speed > tool_limit:
                v *= tool_limit / tip_speed
            self.tick(v)
        self.settle(0.1)


def clock_offset(link: Ur5Link) -> float:
    """The median of arrival minus utime over the first statuses, s: how far the driver PC's
    clock is behind ours (plus the network's latency)."""
    return float(np.median(link.offsets[:CLOCK_SAMPLES]))


def check_clock(link: Ur5Link) -> None:
    """HardwareError if the driver PC's clock is too far from ours for its expire_sec."""
    expire = link.config.expire_sec
    offset = clock_offset(link)
    if abs(offset) > 0.5 * expire:
        side = "behind" if offset > 0 else "ahead of"
        raise HardwareError(
            f"the UR5 driver's clock is {abs(offset):.3f} s {side} this PC's: drake-ur-driver "
            f"drops every command whose utime is more than --expire_sec = {expire:g} s from "
            "its clock (hardware.ur5.expire_sec); synchronize the two clocks (chrony or PTP)")


def check_home(link: Ur5Link, q0: np.ndarray) -> None:
    """HardwareError if the arm is not within ``home_tolerance`` of q0."""
    error = link.q - np.asarray(q0, float)
    j = int(np.argmax(np.abs(error)))
    tolerance = link.config.home_tolerance
    if abs(error[j]) > tolerance:
        raise HardwareError(
            f"the arm is {abs(error[j]):.4f} rad from q0 at joint {j} ({JOINT_NAMES[j]}), more "
            f"than hardware.ur5.home_tolerance = {tolerance:g} rad: run `ortho-drake home` "
            "with the same scenario (q0: `ortho-drake home --dry-run`)")


def probe(link: Ur5Link) -> None:
    """Turns the last joint at ``probe_speed`` for a few periods and back; HardwareError if
    target_qd does not follow."""
    speed = link.config.probe_speed
    seen = 0.0
    for sign in (1.0, -1.0):
        v = np.zeros(6)
        v[5] = sign * speed
        for _ in range(PROBE_PERIODS):
            link.send(v)
            seen = max(seen, sign * link.target_qd()[5])
    link.stop()
    if seen < 0.5 * speed:
        raise HardwareError(
            f"drake-ur-driver is not executing the commands: target_qd of the last joint "
            f"stayed at {seen:.4f} rad/s while {speed:g} rad/s was sent for "
            f"{PROBE_PERIODS * link.config.command_period * 1e3:.0f} ms. Start the driver with "
            f"--control_mode=velocity, and keep its clock within --expire_sec = "
            f"{link.config.expire_sec:g} s of this PC's")


def startup_check(link: Ur5Link, q0: np.ndarray) -> None:
    """The checks a hardware trial runs before it starts (module docstring)."""
    link.wait_for_status()
    check_clock(link)
    problem = link.problem()
    if problem:
        raise HardwareError(problem)
    check_home(link, q0)
    probe(link)
