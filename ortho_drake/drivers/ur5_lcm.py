"""The UR5 over LCM, wire-compatible with drake-ur-driver, and the simulated arm behind the
same messages (the emulator's side).

The driver side (the station's ``ur5`` device with ``hardware.ur5.driver: lcm``):

- ``Ur5StatusReceiver`` reads ``lcmt_ur_status`` (subscribed as raw bytes, ``raw_lcm.py``) every
  ``period``: joint positions and velocities of the last good status, the velocity the robot
  is executing (``joint_velocity_desired``, its target_qd), and ``status`` = [age (s since the
  last good status arrived, simulated/real-time clock), robot_mode, good messages, bad
  messages, unacknowledged (s)]. The last is how long the robot's executed velocity has
  differed from the velocity we command by more than ``ACK_TOLERANCE`` (a command changed less
  than ``command_period`` ago is not held against it yet): a robot that stops taking commands
  while reporting its state. A message that does not decode as ``lcmt_ur_status``
  (another type's fingerprint, truncated) or carries a non-finite joint value is counted as
  bad and dropped; before the first good status q and v are NaN (the controller's servo then
  holds the arm).
- ``Ur5CommandSender`` turns ``v_cmd`` into ``lcmt_ur_command`` in velocity mode
  (``control_mode_expected = kVelocity``, the joint velocities for speedj, utime the run's
  clock in µs), published every ``command_period``. A non-finite command is sent as zero
  velocity (the robot stops).

The emulator side (``add_ur5_lcm_emulator``): the simulated arm of the station
(``station.add_ur5_hardware``) taking ``lcmt_ur_command`` and publishing ``lcmt_ur_status``
(``ortho_drake/emulator.py`` runs it with the rest of the simulated world),
with the control box's own rule that a velocity command older than ``command_timeout`` is
replaced by zero (speedj's time argument on the real controller).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import DiagramBuilder, InputPort, LeafSystem, OutputPort
from pydrake.systems.lcm import LcmPublisherSystem
from pydrake.systems.primitives import PassThrough

from ortho_drake.drivers.raw_lcm import DECODE_ERRORS, RawLcmMessage, add_raw_receiver
from ortho_drake.lcmtypes.drake_ur_driver import lcmt_ur_command, lcmt_ur_status
from ortho_drake.scenario import Ur5DriverConfig

ROBOT_MODE_RUNNING = lcmt_ur_status.kRunning
# |executed - commanded| joint velocity below which a command counts as taken, rad/s: the
# speedj ramp (1.4 rad/s^2 by default) closes a drilling command's steps within a few ms.
ACK_TOLERANCE = 0.005


def _utime(t: float) -> int:
    return int(round(t * 1e6))


class Ur5StatusReceiver(LeafSystem):
    """Inputs ``status_message`` (RawLcmMessage of ``lcmt_ur_status``) and ``v_cmd`` (6, what
    we command). State outputs ``q_measured`` (6, rad), ``v_measured`` (6, rad/s) and
    ``status`` (5: age s, robot_mode, good messages, bad messages, unacknowledged s). Polled
    every ``period`` and at initialization."""

    def __init__(self, period: float, command_period: float = 0.008):
        super().__init__()
        self.command_period = command_period
        self._message = self.DeclareAbstractInputPort("status_message",
                                                      AbstractValue.Make(RawLcmMessage()))
        self._v_cmd = self.DeclareVectorInputPort("v_cmd", 6)
        self._q = self.DeclareDiscreteState(np.full(6, np.nan))
        self._v = self.DeclareDiscreteState(np.full(6, np.nan))
        self._status = self.DeclareDiscreteState(np.array([math.inf, -1.0, 0.0, 0.0, 0.0]))
        # [serial of the last message seen, time the last good status arrived, time the
        # executed velocity last agreed with the command, the robot's executed velocity (6),
        # the command (6) and when it last changed]
        self._seen = self.DeclareDiscreteState(np.r_[0.0, -math.inf, 0.0, np.zeros(12), 0.0])
        self.DeclareInitializationDiscreteUpdateEvent(self._poll)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._poll)
        for name, group in (("q_measured", self._q), ("v_measured", self._v),
                            ("status", self._status)):
            self.DeclareStateOutputPort(name, group)

    def _poll(self, context, discrete_state):
        message = self._message.Eval(context)
        seen = context.get_discrete_state(self._seen).value()
        serial, arrived, agreed = seen[:3]
        executing, previous, changed = seen[3:9], seen[9:15], seen[15]
        _, mode, good, bad, _ = context.get_discrete_state(self._status).value()
        t = context.get_time()
        if message.serial != serial:
            serial = message.serial
            status = _decode_status(message.data)
            if status is None:
                bad += 1
            else:
                q, v, executing, mode = status
                good += 1
                arrived = t
                discrete_state.set_value(self._q, q)
                discrete_state.set_value(self._v, v)
        v_cmd = np.asarray(self._v_cmd.Eval(context), float)
        if not np.array_equal(v_cmd, previous):
            previous, changed = v_cmd, t
        # A command newer than one command period may not have been sent or executed yet.
        if t - changed <= self.command_period or np.max(np.abs(executing - v_cmd)) <= ACK_TOLERANCE:
            agreed = t
        discrete_state.set_value(self._seen, np.r_[serial, arrived, agreed, executing,
                                                   previous, changed])
        discrete_state.set_value(self._status, [t - arrived, mode, good, bad, t - agreed])


def _decode_status(data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """(q, v, v_desired, robot_mode) of an ``lcmt_ur_status``, or None if it does not decode
    or is not finite."""
    try:
        status = lcmt_ur_status.decode(data)
    except DECODE_ERRORS:
        return None
    q, v = np.array(status.joint_position, float), np.array(status.joint_velocity, float)
    v_desired = np.array(status.joint_velocity_desired, float)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))
            and np.all(np.isfinite(v_desired))):
        return None
    return q, v, v_desired, float(status.robot_mode)


class Ur5CommandSender(LeafSystem):
    """Input ``v_cmd`` (6, rad/s). Output ``command_message`` (``lcmt_ur_command``, velocity
    mode). A non-finite v_cmd is sent as zero velocity."""

    def __init__(self):
        super().__init__()
        self._v = self.DeclareVectorInputPort("v_cmd", 6)
        self.DeclareAbstractOutputPort("command_message",
                                       lambda: AbstractValue.Make(lcmt_ur_command()), self._calc)

    @staticmethod
    def command(t: float, v_cmd: np.ndarray) -> lcmt_ur_command:
        """The message for v_cmd at time t."""
        message = lcmt_ur_command()
        message.utime = _utime(t)
        v = np.asarray(v_cmd, float)
        message.joint_velocity = (v if np.all(np.isfinite(v)) else np.zeros(6)).tolist()
        message.control_mode_expected = lcmt_ur_command.kVelocity
        return message

    def _calc(self, context, output):
        output.set_value(self.command(context.get_time(), self._v.Eval(context)))


@dataclass
class Ur5LcmDriver:
    """The driver's ports inside a builder."""

    v_cmd: InputPort
    q_measured: OutputPort
    v_measured: OutputPort
    status: OutputPort


def add_ur5_lcm_driver(builder: DiagramBuilder, config: Ur5DriverConfig, lcm,
                       period: float) -> Ur5LcmDriver:
    """The UR5 behind drake-ur-driver's messages on ``lcm`` (a DrakeLcm the builder's Diagram
    pumps with an LcmInterfaceSystem). Status polled every ``period``; the first status is
    waited for up to ``config.startup_timeout`` s (wall time) when the run initializes."""
    receiver = add_raw_receiver(builder, "ur5_status", config.status_channel, lcm,
                                Ur5StatusReceiver(period, config.command_period),
                                wait=config.startup_timeout)
    sender = builder.AddNamedSystem("ur5_command", Ur5CommandSender())
    # One entry for v_cmd: what is sent is also what the status is checked against.
    v_cmd = builder.AddNamedSystem("ur5_v_cmd", PassThrough(6))
    builder.Connect(v_cmd.get_output_port(), sender.get_input_port())
    builder.Connect(v_cmd.get_output_port(), receiver.GetInputPort("v_cmd"))
    publisher = builder.AddNamedSystem("ur5_command_publisher", LcmPublisherSystem.Make(
        config.command_channel, lcmt_ur_command, lcm, publish_period=config.command_period))
    builder.Connect(sender.get_output_port(), publisher.get_input_port())
    return Ur5LcmDriver(v_cmd.get_input_port(), receiver.GetOutputPort("q_measured"),
                        receiver.GetOutputPort("v_measured"), receiver.GetOutputPort("status"))


# ----------------------------------------------------------------------------------------------
# The emulator's side: the simulated arm behind the same messages.


class Ur5CommandReceiver(LeafSystem):
    """Input ``command_message`` (RawLcmMessage of ``lcmt_ur_command``). State outputs ``v_cmd``
    (6, rad/s: the last velocity-mode command, zero once it is older than ``timeout``) and
    ``counts`` (2: good, bad messages). Polled every ``period``."""

    def __init__(self, period: float, timeout: float):
        super().__init__()
        self.timeout = timeout
        self._message = self.DeclareAbstractInputPort("command_message",
                                                      AbstractValue.Make(RawLcmMessage()))
        self._v = self.DeclareDiscreteState(np.zeros(6))
        self._counts = self.DeclareDiscreteState(np.zeros(2))
        self._seen = self.DeclareDiscreteState(np.array([0.0, -math.inf]))  # serial, arrived
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._poll)
        self.DeclareStateOutputPort("v_cmd", self._v)
        self.DeclareStateOutputPort("counts", self._counts)

    def _poll(self, context, discrete_state):
        message = self._message.Eval(context)
        serial, arrived = context.get_discrete_state(self._seen).value()
        good, bad = context.get_discrete_state(self._counts).value()
        t = context.get_time()
        if message.serial != serial:
            serial = message.serial
            try:
                command = lcmt_ur_command.decode(message.data)
                v = np.array(command.joint_velocity, float)
                ok = (command.control_mode_expected == lcmt_ur_command.kVelocity
                      and np.all(np.isfinite(v)))
            except DECODE_ERRORS:
                ok = False
            if ok:
                good, arrived = good + 1, t
                discrete_state.set_value(self._v, v)
            else:
                bad += 1
        if t - arrived > self.timeout:
            discrete_state.set_value(self._v, np.zeros(6))
        discrete_state.set_value(self._seen, [serial, arrived])
        discrete_state.set_value(self._counts, [good, bad])


class Ur5StatusSender(LeafSystem):
    """Inputs ``state`` (12: q, v of the arm) and ``x_des`` (12: the control box's q_des, v_des).
    Output ``status_message`` (``lcmt_ur_status``, robot_mode running, the desired velocity
    the box executes)."""

    def __init__(self):
        super().__init__()
        self._x = self.DeclareVectorInputPort("state", 12)
        self._x_des = self.DeclareVectorInputPort("x_des", 12)
        self.DeclareAbstractOutputPort("status_message",
                                       lambda: AbstractValue.Make(lcmt_ur_status()), self._calc)

    def _calc(self, context, output):
        x = self._x.Eval(context)
        status = lcmt_ur_status()
        status.utime = status.robot_utime = _utime(context.get_time())
        status.joint_position = x[:6].tolist()
        status.joint_velocity = x[6:].tolist()
        x_des = self._x_des.Eval(context)
        status.joint_position_desired = x_des[:6].tolist()
        status.joint_velocity_desired = x_des[6:].tolist()
        status.robot_mode = ROBOT_MODE_RUNNING
        output.set_value(status)


def add_ur5_lcm_emulator(builder: DiagramBuilder, config: Ur5DriverConfig, ur5, lcm,
                         period: float, status_period: float = 0.002,
                         command_timeout: float = 0.1) -> Ur5CommandReceiver:
    """Puts the simulated arm ``ur5`` (a ``station.Ur5Hardware``) behind drake-ur-driver's
    messages on ``lcm``: commands in on ``config.command_channel`` (polled every ``period``),
    status out every ``status_period`` on ``config.status_channel``. Returns the command
    receiver."""
    receiver = add_raw_receiver(builder, "emulator_command", config.command_channel, lcm,
                                Ur5CommandReceiver(period, command_timeout))
    builder.Connect(receiver.GetOutputPort("v_cmd"), ur5.speedj.GetInputPort("v_cmd"))
    sender = builder.AddNamedSystem("emulator_status", Ur5StatusSender())
    builder.Connect(ur5.plant.get_state_output_port(ur5.instance), sender.GetInputPort("state"))
    builder.Connect(ur5.speedj.GetOutputPort("x_des"), sender.GetInputPort("x_des"))
    publisher = builder.AddNamedSystem("emulator_status_publisher", LcmPublisherSystem.Make(
        config.status_channel, lcmt_ur_status, lcm, publish_period=status_period))
    builder.Connect(sender.get_output_port(), publisher.get_input_port())
    return receiver
