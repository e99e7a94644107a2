"""drake-ur-driver and the UR5 behind it, for the emulator: what the station's ``ur5`` driver
(``hardware/ur5_lcm.py``) meets on the real kit, written from the driver's own rules rather
than from what this project sends.

The rules, from ``drake-ur-driver/ur_driver.cc`` and the URScript it runs (the Universal Robots
client library's ``resources/external_control.urscript``):

- a command is taken only if its ``control_mode_expected`` is the driver's ``--control_mode``
  (``ControlMode`` enum order: status_only 0, velocity 1, position 2, tcp_pose 3,
  tcp_velocity 4) and |now - utime| <= ``--expire_sec`` on the driver's own clock
  (``getCommandMessage``); others are skipped;
- every 8 ms cycle (``handleCommandMessage``) the newest command taken since the last cycle is
  written as speedj; a cycle without one repeats the previous, and from the
  ``--command_stop_limit``-th such cycle on the driver writes only keep-alives, so the script
  leaves its speed thread with ``stopj(STOPJ_ACCELERATION)``, 4 rad/s^2, until a command comes;
- speedj itself ramps at 40 rad/s^2 (``speedThread``: ``speedj(qd, 40.0, steptime)``);
- status (``handleStatusMessage``) at the RTDE's 125 Hz: ``utime`` the driver PC's system
  clock, ``robot_utime`` the controller's timestamp, target_q / target_qd the controller's
  targets, ``robot_mode`` 7 (running). There is no safety mode in ``lcmt_ur_status``: a
  protective stop shows as running with target_qd at zero.

The emulation polls the command channel every ``period`` (1 ms) where the driver handles each
message as it comes, and runs the 8 ms cycle on the Simulator's grid where the driver's is
paced by ``handleTimeout``. A test can switch on (``EmulatorConfig``): a protective stop, every
command skipped for a while, statuses that reach the network late, and a clock offset between
the driver's PC and ours.
"""

from __future__ import annotations

import collections
import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from ortho_drake.config.scenario import UR_CONTROL_MODES, EmulatorConfig, Scenario
from ortho_drake.hardware.clock import Clock, SimulatedClock, WallClock, utime
from ortho_drake.hardware.lcmtypes.drake_ur_driver import lcmt_ur_command, lcmt_ur_status
from ortho_drake.hardware.raw_lcm import DECODE_ERRORS, RawLcmMessage, add_raw_receiver

SPEEDJ_ACCELERATION = 40.0  # rad/s^2, external_control.urscript's speedThread
STOPJ_ACCELERATION = 4.0  # rad/s^2, external_control.urscript's STOPJ_ACCELERATION
DRIVER_CYCLE = 0.008  # s, handleCommandMessage's handleTimeout(1000 / 125)
COUNTS = ("taken", "wrong_mode", "expired", "bad", "skipped")


def _window(start: float, duration: float, t: float) -> bool:
    return duration > 0.0 and start - 1e-9 <= t < start + duration - 1e-9


class DrakeUrDriverEmulator(LeafSystem):
    """drake-ur-driver and the CB3's speed thread. Inputs ``command_message`` (RawLcmMessage of
    ``lcmt_ur_command``), ``state`` (12: the arm's q, v) and ``x_des`` (12: the speedj
    integrator's target_q, target_qd). Output ``v_cmd`` (6, rad/s: what speedj is given, with
    stopj's ramp and the protective stop applied) and ``counts`` (``COUNTS``). Publishes
    ``lcmt_ur_status`` on ``status_channel`` of ``lcm`` every ``emulator.status_period``."""

    def __init__(self, emulator: EmulatorConfig, expire_sec: float, command_stop_limit: int,
                 lcm, status_channel: str, period: float, clock: Clock):
        super().__init__()
        self.emulator, self.clock, self.lcm = emulator, clock, lcm
        self.status_channel = status_channel
        self.expire_usec = int(round(expire_sec * 1e6))
        self.stop_limit = command_stop_limit
        self.mode = UR_CONTROL_MODES.index(emulator.control_mode)
        self.period = period
        self._cycle_ticks = max(int(round(DRIVER_CYCLE / period)), 1)
        self._message = self.DeclareAbstractInputPort("command_message",
                                                      AbstractValue.Make(RawLcmMessage()))
        self._x = self.DeclareVectorInputPort("state", 12)
        self._x_des = self.DeclareVectorInputPort("x_des", 12)
        self._v_out = self.DeclareDiscreteState(np.zeros(6))
        self._counts = self.DeclareDiscreteState(np.zeros(len(COUNTS)))
        # [serial seen, started, cycles without a command, has pending, pending (6),
        #  written speedj qd (6), tick]
        self._driver = self.DeclareDiscreteState(np.zeros(17))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._poll)
        self.DeclarePeriodicPublishEvent(emulator.status_period, 0.0, self._publish_status)
        self.DeclareStateOutputPort("v_cmd", self._v_out)
        self.DeclareStateOutputPort("counts", self._counts)
        self._outbox = collections.deque()  # (due time, bytes): statuses held back by the lag

    def _taken(self, data: bytes, now: float, t: float) -> tuple[np.ndarray | None, int]:
        """(joint velocity, None) of a command the driver takes, or (None, the COUNTS index of
        why it is skipped)."""
        try:
            command = lcmt_ur_command.decode(data)
        except DECODE_ERRORS:
            return None, COUNTS.index("bad")
        if command.control_mode_expected != self.mode:
            return None, COUNTS.index("wrong_mode")
        if abs(utime(now) - command.utime) > self.expire_usec:
            return None, COUNTS.index("expired")
        if _window(self.emulator.skip_commands_start, self.emulator.skip_commands_duration, t):
            return None, COUNTS.index("skipped")
        v = np.array(command.joint_velocity, float)
        if not np.all(np.isfinite(v)):
            return None, COUNTS.index("bad")
        return v, COUNTS.index("taken")

    def _poll(self, context, discrete_state):
        t = context.get_time()
        d = context.get_discrete_state(self._driver).value().copy()
        counts = context.get_discrete_state(self._counts).value().copy()
        message = self._message.Eval(context)
        if message.serial != d[0]:
            d[0] = message.serial
            v, why = self._taken(message.data, self.clock.now(context), t)
            counts[why] += 1
            if v is not None:
                d[3], d[4:10] = 1.0, v
        tick = int(d[16])
        if tick % self._cycle_ticks == 0:  # the driver's command cycle
            if d[3] > 0.5:
                d[1], d[2], d[10:16] = 1.0, 0.0, d[4:10]
            elif d[1] > 0.5:
                d[2] += 1.0  # repeats the previous until the stop limit
            d[3] = 0.0
        d[16] = tick + 1
        v_out = context.get_discrete_state(self._v_out).value().copy()
        if _window(self.emulator.protective_stop_start, self.emulator.protective_stop_duration,
                   t):
            v_out[:] = 0.0  # the controller brakes the arm; no command is executed
        elif d[2] >= self.stop_limit:
            peak = np.max(np.abs(v_out))  # stopj: all joints to zero at 4 rad/s^2
            step = STOPJ_ACCELERATION * self.period
            v_out *= max(peak - step, 0.0) / peak if peak > 0.0 else 0.0
        else:
            v_out = d[10:16].copy()
        discrete_state.set_value(self._driver, d)
        discrete_state.set_value(self._counts, counts)
        discrete_state.set_value(self._v_out, v_out)

    def status(self, context) -> lcmt_ur_status:
        """The status the driver would publish now."""
        x, x_des = self._x.Eval(context), self._x_des.Eval(context)
        status = lcmt_ur_status()
        status.utime = utime(self.clock.now(context))
        status.robot_utime = utime(context.get_time())
        status.joint_position = x[:6].tolist()
        status.joint_velocity = x[6:].tolist()
        status.joint_position_desired = x_des[:6].tolist()
        status.joint_velocity_desired = x_des[6:].tolist()
        status.robot_mode = lcmt_ur_status.kRunning
        return status

    def _publish_status(self, context):
        t = context.get_time()
        self._outbox.append((t + self.emulator.status_lag, self.status(context).encode()))
        while self._outbox and self._outbox[0][0] <= t + 1e-9:
            self.lcm.Publish(self.status_channel, self._outbox.popleft()[1])


def emulated_arm(scenario: Scenario) -> Scenario:
    """``scenario`` with the control box's speedj as the driver's script calls it (40 rad/s^2;
    the all-simulated station's speedj keeps ``robot.speedj_acceleration``)."""
    return dataclasses.replace(scenario, robot=dataclasses.replace(
        scenario.robot, speedj_acceleration=SPEEDJ_ACCELERATION))


def emulator_clock(emulator: EmulatorConfig, simulated: bool) -> Clock:
    """The emulated driver PC's clock: the wall clock (or, for a test in one process, the
    Simulator's time) ``clock_offset`` ahead of ours."""
    if simulated:
        return SimulatedClock(emulator.clock_offset)
    return WallClock(emulator.clock_offset)


def add_ur5_lcm_emulator(builder: DiagramBuilder, scenario: Scenario, ur5, lcm,
                         clock: Clock | None = None) -> DrakeUrDriverEmulator:
    """Puts the simulated arm ``ur5`` (a ``station.Ur5Hardware`` whose speedj ramps at
    ``SPEEDJ_ACCELERATION``) behind drake-ur-driver's rules on ``lcm``: commands in on
    ``hardware.ur5.command_channel`` (polled every ``robot.time_step``), status out on
    ``hardware.ur5.status_channel``. ``clock`` is the driver PC's (default: the wall clock
    ``emulator.clock_offset`` ahead). Returns the emulated driver."""
    config = scenario.hardware.ur5
    clock = clock or emulator_clock(scenario.emulator, simulated=False)
    driver = add_raw_receiver(builder, "emulator_driver", config.command_channel, lcm,
                              DrakeUrDriverEmulator(scenario.emulator, config.expire_sec,
                                                    config.command_stop_limit, lcm,
                                                    config.status_channel,
                                                    scenario.robot.time_step, clock))
    builder.Connect(driver.GetOutputPort("v_cmd"), ur5.speedj.GetInputPort("v_cmd"))
    builder.Connect(ur5.plant.get_state_output_port(ur5.instance), driver.GetInputPort("state"))
    builder.Connect(ur5.speedj.GetOutputPort("x_des"), driver.GetInputPort("x_des"))
    return driver

