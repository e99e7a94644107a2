"""The Mini40 through an ATI Net F/T box, over its RDT (Raw Data Transfer) UDP protocol.

Protocol (ATI's Net F/T manual, "RDT"): the client sends 8-byte requests to UDP port 49152 of
the box — big-endian uint16 header 0x1234, uint16 command (0x0002 start high-speed streaming,
0x0000 stop, 0x0042 set software bias), uint32 sample count (0 = stream until stopped) — and
the box answers each sample with a 36-byte big-endian record: uint32 rdt_sequence, uint32
ft_sequence, uint32 status, int32 Fx Fy Fz Tx Ty Tz in counts. Forces are counts /
counts_per_force (N), torques counts / counts_per_torque (N*m), both from the box's
calibration; the wrench is the load on the transducer in its frame S, the convention of the
simulated sensor (``systems/station/ft_sensor.py``).

``NetFtReceiver`` owns a UDP socket. At initialization it asks the box to stream (after a
software-bias request if ``bias_at_start``), and asks again every ``RETRY`` s while no record
comes (a box that restarted, or one that was not up yet, streams again); every ``period`` it
reads every datagram that has arrived, without blocking, and keeps the newest record:

- a datagram that is not 36 bytes is counted ``bad`` and dropped;
- a record older than the newest one (reordered on the way) is counted ``late`` and dropped;
- missing rdt_sequence numbers are counted as ``gaps``;
- ``saturated`` is 1 while the box's status word has its saturation bit (17, "transducer
  saturation or A/D error"); the other bits are the safety supervisor's (``ft_fault`` for
  those of ``FAULT_BITS``) and the run's report (:func:`describe_status`);
- ``status`` = [age (s since the newest record arrived, on the clock), status word, records,
  bad, gaps, late].
Before the first record the wrench is NaN (the controller's haptic law then goes passive).

The status word is the box's system status code (ATI, *Net F/T Installation and Operation
Manual*, document 9620-05-NET FT, "System Status Code"): bit 31 summarizes that another is set;
16 is a user-set monitor threshold, and 1, 18-22 report interfaces other than the RDT stream
(HTTP, DeviceNet, EtherNet/IP, the box's RDT output buffer, CAN, the network): the readings
are still good, so they are reported, not faults. Every other documented bit says the readings
cannot be trusted (the gauges' excitation, the analog board, its supply and reference, the
temperature, memory and configuration), and is a fault.
"""

from __future__ import annotations

import math
import socket
import struct

import numpy as np
from pydrake.systems.framework import LeafSystem

from ortho_drake.config.scenario import NetFtDriver
from ortho_drake.hardware.clock import Clock, WallClock

HEADER = 0x1234
STOP, START_STREAMING, SET_SOFTWARE_BIAS = 0x0000, 0x0002, 0x0042
REQUEST = struct.Struct(">HHI")
RECORD = struct.Struct(">III6i")  # 36 bytes
STATUS_FIELDS = ("age", "status_word", "records", "bad", "gaps", "late")
RETRY = 0.5  # s between stream requests while the box sends nothing

# The system status code's bits (module docstring): bit -> (meaning, whether it is a fault).
STATUS_BITS = {
    31: ("error summary (another bit is set)", False),
    30: ("CPU or RAM error", True),
    29: ("digital board error", True),
    28: ("analog board error", True),
    27: ("serial link communication error", True),
    26: ("program memory verification error", True),
    25: ("halted due to configuration errors", True),
    24: ("settings validation error", True),
    23: ("configuration incompatible with calibration", True),
    22: ("network communication failure", False),
    21: ("CAN communication error", False),
    20: ("RDT communication error", False),
    19: ("EtherNet/IP protocol failure", False),
    18: ("DeviceNet protocol failure", False),
    17: ("transducer saturation or A/D error", True),
    16: ("monitor condition latched", False),
    14: ("watchdog timeout error", True),
    13: ("stack check error", True),
    12: ("serial EEPROM I2C failure", True),
    11: ("serial flash SPI failure", True),
    10: ("analog board watchdog timeout", True),
    9: ("excessive strain gage excitation current", True),
    8: ("insufficient strain gage excitation current", True),
    7: ("artificial analog ground out of range", True),
    6: ("analog board power supply too high", True),
    5: ("analog board power supply too low", True),
    4: ("serial link data unavailable", True),
    3: ("reference voltage or power monitoring error", True),
    2: ("internal temperature error", True),
    1: ("HTTP protocol failure", False),
}
SATURATION_BIT = 17
SUMMARY_BIT = 31
SATURATED_WORD = (1 << SUMMARY_BIT) | (1 << SATURATION_BIT)  # what the box sends saturated
REPORTED_BITS = sum(1 << bit for bit, (_, fault) in STATUS_BITS.items() if not fault)
# The fault bits other than saturation (which stops the feed), undocumented ones included:
# the supervisor's ft_fault.
FAULT_BITS = 0xFFFFFFFF & ~REPORTED_BITS & ~(1 << SATURATION_BIT)


def describe_status(word: int) -> list[str]:
    """One line per bit set in a status word: "bit N: meaning (fault|reported)"; an
    undocumented bit is named as such, and is a fault."""
    lines = []
    for bit in range(31, -1, -1):
        if int(word) >> bit & 1:
            meaning, fault = STATUS_BITS.get(bit, ("undocumented bit", True))
            lines.append(f"bit {bit}: {meaning} ({'fault' if fault else 'reported'})")
    return lines


def request(command: int, count: int = 0) -> bytes:
    """The 8-byte RDT request for ``command`` (``count`` samples, 0 = until stopped)."""
    return REQUEST.pack(HEADER, command, count)


def counts_per_unit(config: NetFtDriver) -> np.ndarray:
    """The box's calibration per channel (fx fy fz tx ty tz): counts per N, per N*m."""
    return np.r_[np.full(3, config.counts_per_force), np.full(3, config.counts_per_torque)]


def parse_record(data: bytes) -> tuple[int, int, int, np.ndarray]:
    """(rdt_sequence, ft_sequence, status, counts (6)) of a 36-byte RDT record; ValueError if
    the datagram is not one."""
    if len(data) != RECORD.size:
        raise ValueError(f"RDT record: {len(data)} bytes, expected {RECORD.size}")
    rdt, ft, status, *counts = RECORD.unpack(data)
    return rdt, ft, status, np.array(counts, dtype=float)


class NetFtReceiver(LeafSystem):
    """The ``ft`` device from a Net F/T box. State outputs ``wrench_S`` (6: N, N*m),
    ``saturated`` (1) and ``status`` (6, ``STATUS_FIELDS``); see the module docstring."""

    def __init__(self, config: NetFtDriver, period: float, clock: Clock | None = None):
        super().__init__()
        self.config = config
        self.clock = clock or WallClock()
        self.address = (config.address, config.port)
        self._scale = 1.0 / counts_per_unit(config)
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.setblocking(False)
        self._wrench = self.DeclareDiscreteState(np.full(6, np.nan))
        self._saturated = self.DeclareDiscreteState(np.zeros(1))
        self._status = self.DeclareDiscreteState(np.r_[math.inf, np.zeros(5)])
        # [newest rdt_sequence, time it arrived, time of the last stream request]
        self._newest = self.DeclareDiscreteState(np.array([-1.0, -math.inf, 0.0]))
        self.DeclareInitializationDiscreteUpdateEvent(self._start)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._poll)
        self.DeclareStateOutputPort("wrench_S", self._wrench)
        self.DeclareStateOutputPort("saturated", self._saturated)
        self.DeclareStateOutputPort("status", self._status)

    def _start(self, context, discrete_state):
        if self.config.bias_at_start:
            self.socket.sendto(request(SET_SOFTWARE_BIAS), self.address)
        self.socket.sendto(request(START_STREAMING), self.address)

    def stop(self) -> None:
        """Asks the box to stop streaming."""
        self.socket.sendto(request(STOP), self.address)

    def _poll(self, context, discrete_state):
        newest, arrived, requested = context.get_discrete_state(self._newest).value()
        _, word, records, bad, gaps, late = context.get_discrete_state(self._status).value()
        t = self.clock.now(context)
        record = None
        while True:
            try:
                data = self.socket.recv(64)
            except (BlockingIOError, InterruptedError):
                break
            try:
                sequence, _, status, counts = parse_record(data)
            except ValueError:
                bad += 1
                continue
            if newest >= 0 and sequence <= newest and t - arrived <= RETRY:
                late += 1
                continue  # (after a silence a restarted box counts from 1 again)
            if 0 <= newest < sequence:
                gaps += sequence - newest - 1
            newest, record, records, arrived = sequence, (status, counts), records + 1, t
        if record is not None:
            word = float(record[0])
            discrete_state.set_value(self._wrench, record[1] * self._scale)
            saturated = float(record[0] >> SATURATION_BIT & 1)
            if saturated != context.get_discrete_state(self._saturated).value()[0]:
                discrete_state.set_value(self._saturated, [saturated])
        if t - max(arrived, requested) >= RETRY:
            self.socket.sendto(request(START_STREAMING), self.address)
            requested = t
        # Written in place: a list converted to a new vector costs more, 1000 times a second.
        newest_state = discrete_state.get_mutable_value(self._newest)
        newest_state[0], newest_state[1], newest_state[2] = newest, arrived, requested
        status = discrete_state.get_mutable_value(self._status)
        status[0], status[1], status[2], status[3], status[4], status[5] = \
            t - arrived, word, records, bad, gaps, late


class NetFtServer(LeafSystem):
    """The Net F/T box's side of RDT, for the emulator: input ``wrench_S`` (6, N and N*m) and
    ``saturated`` (1). Bound to ``config.address``:``config.port``; every ``period`` it answers
    the requests that have arrived (start streaming, stop, software bias) and, while streaming,
    sends the requester one record of the input in counts (status 0, or ``SATURATED_WORD``
    while saturated, as the box reports it), with a software bias subtracted if one was asked
    for."""

    def __init__(self, config: NetFtDriver, period: float):
        super().__init__()
        self._scale = counts_per_unit(config)
        self.socket = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.socket.bind((config.address, config.port))
        self.socket.setblocking(False)
        self.client = None
        self.sequence = 0
        self.bias = np.zeros(6)
        self._wrench = self.DeclareVectorInputPort("wrench_S", 6)
        self._saturated = self.DeclareVectorInputPort("saturated", 1)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._serve)

    def _serve(self, context):
        wrench = self._wrench.Eval(context)
        while True:
            try:
                data, sender = self.socket.recvfrom(64)
            except (BlockingIOError, InterruptedError):
                break
            if len(data) != REQUEST.size:
                continue
            header, command, _ = REQUEST.unpack(data)
            if header != HEADER:
                continue
            if command == START_STREAMING:
                self.client = sender
            elif command == STOP:
                self.client = None
            elif command == SET_SOFTWARE_BIAS:
                self.bias = np.asarray(wrench, float).copy()
        if self.client is None:
            return
        self.sequence += 1
        status = SATURATED_WORD if self._saturated.Eval(context)[0] > 0.5 else 0
        counts = np.round((wrench - self.bias) * self._scale).astype(np.int64)
        counts = np.clip(counts, -2**31, 2**31 - 1)
        try:
            self.socket.sendto(RECORD.pack(self.sequence, self.sequence, status, *counts.tolist()),
                               self.client)
        except OSError:
            pass  # the client went away; it asks again when it comes back
