"""An LCM message kept as its bytes, for subscribers that must survive bad messages.

Drake's ``LcmSubscriberSystem`` decodes each message with its type's ``decode``; a message of
the wrong type (another fingerprint) or truncated would raise inside the simulator's step and
stop the loop. Subscribing ``RawLcmMessage`` instead, the system that reads the subscriber
decodes the bytes itself and counts the messages that do not decode.
"""

from __future__ import annotations

import itertools
import os
import struct
import sys
import time

from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmSubscriberSystem

_serials = itertools.count(1)


class LcmUnavailableError(RuntimeError):
    """LCM cannot be opened on a URL (no provider, no multicast route); the message says
    which URL and what to check."""


def check_lcm(url: str, what: str) -> None:
    """Opens LCM on ``url`` once, as the real run will: LcmUnavailableError naming ``what`` if
    it cannot (Drake's DrakeLcm only prints the problem and goes on, deaf and mute)."""
    import lcm

    # LCM's C library explains a failure on the process's stderr, a dozen lines; the one
    # line below says it.
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 2)
            lcm.LCM(url)
    except RuntimeError:
        raise LcmUnavailableError(
            f"{what} = {url!r}: LCM cannot be opened there (for udpm://, a multicast route: "
            "`ip route add 224.0.0.0/4 dev lo` on a machine alone)") from None
    finally:
        os.dup2(saved, 2)
        os.close(saved)
# What an lcm-gen type's decode raises on bytes that are not one of its messages: another
# type's fingerprint (ValueError), too few bytes (struct.error), and the like.
DECODE_ERRORS = (ValueError, struct.error, IndexError, TypeError, OverflowError)


class RawLcmMessage:
    """The bytes of one LCM message, a serial number (new for every message received, so a
    reader can tell a new message from the one it has already seen; 0 before any) and when it
    was received (``time.time()`` as LCM handed it over: its age on the wall clock,
    ``hardware/clock.py``, does not depend on when the Simulator gets round to reading it).

    A message is never changed once made, so a copy is the message itself: Drake copies the
    subscriber's abstract value at every evaluation of its output (``Value<object>``'s Clone
    is a ``copy.deepcopy``), which for the bytes of a status cost 22 us a time at 1 kHz."""

    __slots__ = ("data", "serial", "received")

    def __init__(self, data: bytes = b"", serial: int = 0, received: float = -float("inf")):
        self.data = data
        self.serial = serial
        self.received = received

    def __copy__(self) -> RawLcmMessage:
        return self

    def __deepcopy__(self, memo: dict) -> RawLcmMessage:
        return self

    @staticmethod
    def decode(data: bytes) -> RawLcmMessage:
        return RawLcmMessage(bytes(data), next(_serials), time.time())

    def encode(self) -> bytes:
        return self.data


def add_raw_receiver(builder: DiagramBuilder, name: str, channel: str, lcm,
                     receiver: LeafSystem, wait: float = 0.0) -> LeafSystem:
    """Adds ``receiver`` (named ``name``) fed with the raw messages of ``channel`` on ``lcm``
    (its input port 0); ``wait`` s of wall time are waited for a first message when the run
    initializes. Returns the receiver."""
    subscriber = builder.AddNamedSystem(f"{name}_subscriber", LcmSubscriberSystem.Make(
        channel, RawLcmMessage, lcm, wait_for_message_on_initialization_timeout=wait))
    builder.AddNamedSystem(name, receiver)
    builder.Connect(subscriber.get_output_port(), receiver.get_input_port(0))
    return receiver
