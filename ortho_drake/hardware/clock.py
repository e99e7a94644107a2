"""The clock a driver stamps its messages with and ages its streams by.

On the real kit every message's ``utime`` is the sender's system clock in microseconds since
the Unix epoch: drake-ur-driver (``drake-ur-driver/ur_driver.cc``) stamps its
``lcmt_ur_status.utime`` with ``std::chrono::system_clock`` and drops every
``lcmt_ur_command`` whose ``utime`` is more than ``--expire_sec`` from that clock
(``getCommandMessage``), and LCM's tools (lcm-spy, lcm-logger) read ``utime`` the same way. A
stream's age is then measured on the wall clock from the message's arrival, so a Simulator that
lags behind real time cannot make a stale stream look fresh.

``WallClock`` is that clock (the default of every driver and of the emulator). A test that runs
the drivers and the emulator in one process, faster or slower than real time, gives both a
``SimulatedClock``: the same rules on the Simulator's time, so its figures are deterministic.
"""

from __future__ import annotations

import time

from pydrake.systems.framework import Context

from ortho_drake.hardware.raw_lcm import RawLcmMessage


class WallClock:
    """The system clock, seconds since the Unix epoch, ``offset`` s ahead of this machine's
    (the emulator's stand-in for a second PC whose clock is not synchronized with ours)."""

    def __init__(self, offset: float = 0.0):
        self.offset = offset

    def now(self, context: Context) -> float:
        """Seconds since the epoch, now (``context`` unused: the wall clock is not the run's)."""
        return time.time() + self.offset

    def received(self, message: RawLcmMessage, context: Context) -> float:
        """When ``message`` arrived: stamped on this machine's clock as LCM handed it over."""
        return message.received + self.offset


class SimulatedClock:
    """The Simulator's time plus ``epoch`` s: deterministic stand-in for the wall clock."""

    def __init__(self, epoch: float = 0.0):
        self.epoch = epoch

    def now(self, context: Context) -> float:
        return self.epoch + context.get_time()

    def received(self, message: RawLcmMessage, context: Context) -> float:
        # Seen at the poll that reads it: at most one poll period after it was handed over.
        return self.now(context)


Clock = WallClock | SimulatedClock


def utime(seconds: float) -> int:
    """Microseconds (an LCM ``utime``) of a clock reading in seconds."""
    return int(round(seconds * 1e6))
