"""The HoloLens 2's own eye tracker through hl2ss (github jdibenes/hl2ss): its extended eye
tracking (EET) stream to the station's ``gaze.sample`` and ``gaze.status`` ports.

The wire format, as the hl2ss server writes it (its sources: ``hl2ss/hl2ss/server_ports.h``,
``stream_eet.cpp``, ``encoder_eet.cpp``, ``extended_eye_tracking.cpp``, ``ipc_rc.cpp``), all
little-endian, time in 100 ns ticks:

- **EET, TCP ``EET_PORT`` (3817).** The client sends one byte, the frame rate; the server sets
  it only if it is one the tracker supports (30, 60 or 90) and otherwise ends the session. It
  then sends ``PACKET``s of 168 bytes: u64 timestamp, u32 size of what follows before the pose
  (92), u32 reserved, the reading — combined, left and right gaze as origin and unit direction
  (f32 x 3 each, m, in the tracker's head-fixed frame), left and right openness and vergence
  distance (f32), u32 validity bits (``BIT_*``) — and the tracker's pose in the hl2ss world as
  16 f32, row-major for row vectors (a world point is [x y z 1] P: the translation is
  P[3, 0:3]), all zeros when the headset cannot locate itself. Readings within 5.6 ms of the
  previous are not sent; after 9 frame periods without one the server sends a filler (reading
  zeroed, validity 0, the pose). No keep-alive; one client at a time; closing ends it.
- **Clock, TCP ``RC_PORT`` (3809, remote configuration).** The byte 0x01 answers with a u64,
  the offset fixed when the app started: Unix seconds = (timestamp + offset -
  ``FILETIME_UNIX``) / 1e7 (the timestamp is the reading's UTC FILETIME less that offset).

``Hl2ssEetLink`` is the client: a thread that connects, asks for the offset, starts the
stream and keeps the newest packet, and on any failure (refused, reset, a packet whose size
field is not 92, no packet for ``read_timeout``) closes and connects again after a backoff
(``hardware/reconnecting_client.py``). ``Hl2ssGazeReceiver`` polls it (never
blocking the loop) and turns each new packet into a ``gaze.sample`` (``gaze/sample.py``): the
combined gaze (or, with ``eye_fallback``, the left eye's, else the right eye's, when only
that eye's is valid), the head pose = the tracker's pose mapped into the room R by
``X_RA`` (the scenario's placement of the hl2ss world), valid only with the eye calibration
valid, the headset located and a gaze ray; ``gaze.status`` = [age s (wall clock, from
arrival), good, bad, uncalibrated (the newest reading says the eye calibration is not valid),
unlocated (the newest pose is all zeros)].
"""

from __future__ import annotations

import math
import struct
import time

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.systems.framework import LeafSystem

from ortho_drake.config.scenario import Hl2ssGazeDriver
from ortho_drake.gaze.sample import make_sample, placeholder_sample
from ortho_drake.hardware.reconnecting_client import ReconnectingClient, receive

EET_PORT, RC_PORT = 3817, 3809
RATES = (30, 60, 90)  # the frame rates the HoloLens 2's tracker supports
PACKET = struct.Struct("<QII18f3fI16f")  # 168 bytes
PAYLOAD_SIZE = 92  # the size field: reserved, the reading (gaze, openness, vergence, validity)
BIT_CALIBRATION, BIT_COMBINED, BIT_LEFT, BIT_RIGHT = 1, 2, 4, 8
GET_UTC_OFFSET = b"\x01"
FILETIME_UNIX = 116444736000000000  # 100 ns ticks from 1601-01-01 to 1970-01-01


def unix_seconds(timestamp: int, offset: int) -> float:
    """A packet's timestamp on the Unix clock, s."""
    return (timestamp + offset - FILETIME_UNIX) / 1e7


def eet_packet(timestamp: int, gaze: dict, valid: int, pose: np.ndarray) -> bytes:
    """A packet as the server writes it; ``gaze`` maps ``combined``, ``left``, ``right`` to
    (origin, direction); ``pose`` is the 4 x 4 row-vector matrix."""
    rays = []
    for eye in ("combined", "left", "right"):
        origin, direction = gaze.get(eye, (np.zeros(3), np.zeros(3)))
        rays += [*origin, *direction]
    return PACKET.pack(timestamp, PAYLOAD_SIZE, 0, *rays, 0.0, 0.0, 0.0, valid,
                       *np.asarray(pose, dtype=float).ravel())


def decode_packet(data: bytes, offset: int, X_RA: RigidTransform,
                  eye_fallback: bool) -> tuple[np.ndarray, bool, bool] | None:
    """(gaze.sample, uncalibrated, unlocated) of a packet, or None if it is not one (its size
    field is not 92, or a number is not finite)."""
    fields = PACKET.unpack(data)
    timestamp, payload, _ = fields[:3]
    rays = np.array(fields[3:21]).reshape(3, 2, 3)  # combined, left, right x origin, direction
    valid = fields[24]
    P = np.array(fields[25:41]).reshape(4, 4)
    if payload != PAYLOAD_SIZE or not (np.all(np.isfinite(rays)) and np.all(np.isfinite(P))):
        return None
    t = unix_seconds(timestamp, offset)
    unlocated = not P.any()
    uncalibrated = not valid & BIT_CALIBRATION
    eyes = [(BIT_COMBINED, 0)] + ([(BIT_LEFT, 1), (BIT_RIGHT, 2)] if eye_fallback else [])
    ray = next((rays[i] for bit, i in eyes if valid & bit and np.linalg.norm(rays[i][1]) > 0.0),
               None)
    if unlocated:
        sample = placeholder_sample()
        sample[0] = t
        return sample, uncalibrated, unlocated
    head = X_RA @ _tracker_pose(P)
    if uncalibrated or ray is None:  # the head is located, the gaze is not usable
        return make_sample(t, False, head.translation(), head.rotation(), np.zeros(3),
                           np.zeros(3)), uncalibrated, unlocated
    direction = ray[1] / np.linalg.norm(ray[1])
    return make_sample(t, True, head.translation(), head.rotation(), ray[0], direction), \
        uncalibrated, unlocated


def _tracker_pose(P: np.ndarray) -> RigidTransform:
    """The tracker in the hl2ss world from its row-vector pose matrix (world = [x y z 1] P)."""
    R = P[:3, :3].T
    # The pose is a rigid transform up to f32 rounding: project onto the rotations.
    u, _, vt = np.linalg.svd(R)
    return RigidTransform(RotationMatrix(u @ vt), P[3, :3])


def room_from_headset_world(config: Hl2ssGazeDriver) -> RigidTransform:
    """X_RA: the hl2ss world A (origin where the app started, +y up, forward -z) in the room R."""
    return RigidTransform(RollPitchYaw(config.rpy_RA), np.asarray(config.p_RA, dtype=float))


class Hl2ssEetLink(ReconnectingClient):
    """The EET client thread (module docstring); ``newest()`` is (serial, packet, arrived on
    the wall clock, offset) of the newest packet, serial 0 before the first."""

    def __init__(self, config: Hl2ssGazeDriver):
        super().__init__("hl2ss-eet")
        self.config = config
        self._newest: tuple[int, bytes, float, int] = (0, b"", -math.inf, 0)
        self.bad = 0  # packets whose size field is not 92
        self.start()

    def newest(self) -> tuple[int, bytes, float, int]:
        with self._lock:
            return self._newest

    def _session(self) -> None:
        c = self.config
        with self.connect(c.host, c.rc_port, c.connect_timeout) as rc:
            rc.sendall(GET_UTC_OFFSET)
            (offset,) = struct.unpack("<Q", receive(rc, 8))
        eet = self.connect(c.host, c.eet_port, c.connect_timeout)
        eet.settimeout(c.read_timeout)
        eet.sendall(bytes([c.rate]))
        self.connections += 1
        while not self.stopping:
            packet = receive(eet, PACKET.size)
            if PACKET.unpack_from(packet)[1] != PAYLOAD_SIZE:
                self.bad += 1  # out of step with the stream: start a new session
                return
            arrived = time.time()
            with self._lock:
                self._newest = (self._newest[0] + 1, packet, arrived, offset)


class Hl2ssGazeReceiver(LeafSystem):
    """Polls ``link`` every ``period``. State outputs ``sample`` (15, ``gaze/sample.py``) and
    ``status`` (5: age s, good, bad, uncalibrated, unlocated; module docstring), aged on the
    wall clock (the link stamps each packet's arrival on it). A packet whose timestamp does not
    increase, or that does not decode, is counted bad and dropped."""

    def __init__(self, config: Hl2ssGazeDriver, period: float, link: Hl2ssEetLink):
        super().__init__()
        self.config, self.link = config, link
        self.X_RA = room_from_headset_world(config)
        self._sample = self.DeclareDiscreteState(placeholder_sample())
        self._status = self.DeclareDiscreteState(np.array([math.inf, 0.0, 0.0, 0.0, 0.0]))
        # serial seen, when it arrived, packets this system found bad
        self._seen = self.DeclareDiscreteState(np.array([0.0, -math.inf, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._poll)
        self.DeclareStateOutputPort("sample", self._sample)
        self.DeclareStateOutputPort("status", self._status)

    def _poll(self, context, discrete_state):
        serial, packet, received, offset = self.link.newest()
        seen, arrived, bad = context.get_discrete_state(self._seen).value()
        _, good, _, uncalibrated, unlocated = context.get_discrete_state(self._status).value()
        if serial != seen:
            decoded = decode_packet(packet, offset, self.X_RA, self.config.eye_fallback)
            last = context.get_discrete_state(self._sample).value()[0]
            if decoded is None or not decoded[0][0] > last:
                bad += 1
            else:
                sample, uncalibrated, unlocated = decoded
                good, arrived = good + 1, received
                discrete_state.set_value(self._sample, sample)
        discrete_state.set_value(self._seen, [serial, arrived, bad])
        discrete_state.set_value(self._status, [time.time() - arrived, good,
                                                bad + self.link.bad, float(uncalibrated),
                                                float(unlocated)])
