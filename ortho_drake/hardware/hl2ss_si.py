"""The HoloLens 2's hands through hl2ss's spatial input (SI) stream: where the index fingertip
is in the headset's world, for registering that world to the haptic device.

The wire format, as the hl2ss server writes it (hl2ss: ``hl2ss/hl2ss/stream_si.cpp``,
``encoder_si.cpp``, ``spatial_input.cpp``, ``spatial_input.h``; the Python client's
``decode_si`` in ``viewer/hl2ss.py`` reads the same), little-endian, TCP ``SI_PORT`` (3812):
the client sends nothing; the server sends a packet every 1/60 s — u64 timestamp, u32 size of
what follows (``PAYLOAD_SIZE``, 1936), u32 validity bits (``BIT_HEAD``, ``BIT_EYE``,
``BIT_LEFT``, ``BIT_RIGHT``), the head's position, forward and up (f32 x 9), the eye ray's
origin and direction (f32 x 6), then ``JOINTS`` (26) joints of the left hand and 26 of the
right, each orientation quaternion x y z w, position (f32 x 3), radius (f32) and accuracy
(i32: 0 high, 1 approximate), all in the hl2ss world A (metres).

``read_fingertip`` averages the index fingertip (``INDEX_TIP``) of one hand over a hold,
from the readings where that hand is tracked with high accuracy.
"""

from __future__ import annotations

import dataclasses as dc
import socket
import struct
import time

import numpy as np

from ortho_drake.hardware.reconnecting_client import receive

SI_PORT = 3812
JOINTS = 26  # per hand (Windows.Perception.People.HandJointKind)
INDEX_TIP = 10
HEADER = struct.Struct("<QI")
PAYLOAD_SIZE = 4 + 4 * 15 + 2 * JOINTS * 9 * 4  # 1936
BIT_HEAD, BIT_EYE, BIT_LEFT, BIT_RIGHT = 1, 2, 4, 8
HAND_BITS = {"left": BIT_LEFT, "right": BIT_RIGHT}
HIGH_ACCURACY = 0


class HandNotTrackedError(RuntimeError):
    """Too few readings of the fingertip in a hold; the message says how many and why."""


@dc.dataclass(frozen=True)
class SiFrame:
    """One SI reading: the validity bits, the head (position, forward, up: 3 x 3), the eye ray
    (origin, direction: 2 x 3) and each hand's joints (26 x 9: quaternion x y z w, position,
    radius, accuracy)."""

    timestamp: int
    valid: int
    head: np.ndarray
    eye: np.ndarray
    left: np.ndarray
    right: np.ndarray

    def fingertip(self, hand: str) -> np.ndarray | None:
        """The index fingertip of ``hand`` (m, A) if tracked with high accuracy, else None."""
        joints = self.left if hand == "left" else self.right
        accuracy = joints[INDEX_TIP, 8:9].astype(np.float32).view(np.int32)[0]
        if not self.valid & HAND_BITS[hand] or accuracy != HIGH_ACCURACY:
            return None
        return joints[INDEX_TIP, 4:7].astype(float)


def si_packet(timestamp: int, valid: int, head: np.ndarray, eye: np.ndarray,
              left: np.ndarray, right: np.ndarray) -> bytes:
    """A packet as the server writes it (joints 26 x 9; the accuracy column holds the i32)."""
    joints = np.vstack([left, right]).astype(np.float32)
    accuracy = np.vstack([left, right])[:, 8].astype(np.int32)
    joints[:, 8] = accuracy.view(np.float32)
    body = (struct.pack("<I", valid) + np.asarray(head, np.float32).tobytes()
            + np.asarray(eye, np.float32).tobytes() + joints.tobytes())
    return HEADER.pack(timestamp, PAYLOAD_SIZE) + body


def decode_si(packet: bytes) -> SiFrame:
    """One packet (header and payload) as an ``SiFrame``; ValueError if its size is not SI's."""
    timestamp, size = HEADER.unpack_from(packet)
    if size != PAYLOAD_SIZE or len(packet) != HEADER.size + PAYLOAD_SIZE:
        raise ValueError(f"spatial input packet of {size} bytes (expected {PAYLOAD_SIZE}): not "
                         "hl2ss's spatial input stream")
    (valid,) = struct.unpack_from("<I", packet, HEADER.size)
    f = np.frombuffer(packet, np.float32, offset=HEADER.size + 4)
    joints = f[15:].reshape(2 * JOINTS, 9).copy()
    return SiFrame(timestamp, valid, f[0:9].reshape(3, 3).copy(), f[9:15].reshape(2, 3).copy(),
                   joints[:JOINTS], joints[JOINTS:])


def read_fingertip(host: str, port: int, hand: str, hold: float, timeout: float = 2.0,
                   min_readings: int = 10) -> tuple[np.ndarray, float, int]:
    """The mean index fingertip of ``hand`` over ``hold`` s of the SI stream (m, A), the RMS
    spread of its readings about it (m) and how many there were; ``HandNotTrackedError`` with
    fewer than ``min_readings`` tracked with high accuracy."""
    if hand not in HAND_BITS:
        raise ValueError(f"hand = {hand!r}: left or right")
    tips, seen = [], 0
    with socket.create_connection((host, port), timeout=timeout) as sock:
        end = time.monotonic() + hold
        while time.monotonic() < end:
            packet = receive(sock, HEADER.size + PAYLOAD_SIZE)
            seen += 1
            tip = decode_si(packet).fingertip(hand)
            if tip is not None:
                tips.append(tip)
    if len(tips) < min_readings:
        raise HandNotTrackedError(
            f"the {hand} index fingertip was tracked (high accuracy) in {len(tips)} of {seen} "
            f"readings over {hold:g} s, at least {min_readings} needed: keep the {hand} hand in "
            "the headset's view, fingers apart, and hold still")
    tips = np.array(tips)
    mean = tips.mean(axis=0)
    return mean, float(np.sqrt(np.mean(np.sum((tips - mean) ** 2, axis=1)))), len(tips)
