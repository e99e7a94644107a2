"""An LCM message kept as its bytes, for subscribers that must survive bad messages.

Drake's ``LcmSubscriberSystem`` decodes each message with its type's ``decode``; a message of
the wrong type (another fingerprint) or truncated would raise inside the simulator's step and
stop the loop. Subscribing ``RawLcmMessage`` instead, the system that reads the subscriber
decodes the bytes itself and counts the messages that do not decode.
"""

from __future__ import annotations

import itertools
import struct

_serials = itertools.count(1)
# What an lcm-gen type's decode raises on bytes that are not one of its messages: another
# type's fingerprint (ValueError), too few bytes (struct.error), and the like.
DECODE_ERRORS = (ValueError, struct.error, IndexError, TypeError, OverflowError)


class RawLcmMessage:
    """The bytes of one LCM message and a serial number (new for every message received, so a
    reader can tell a new message from the one it has already seen; 0 before any)."""

    __slots__ = ("data", "serial")

    def __init__(self, data: bytes = b"", serial: int = 0):
        self.data = data
        self.serial = serial

    @staticmethod
    def decode(data: bytes) -> RawLcmMessage:
        return RawLcmMessage(bytes(data), next(_serials))

    def encode(self) -> bytes:
        return self.data
