"""A stand-in for the HoloLens 2 running the hl2ss server: its extended-eye-tracking stream and
its clock-offset answer, written from the server's own rules (``hardware/hl2ss_eet.py`` lists
them with the hl2ss source files they come from), not from this project's client.

``Hl2ssHeadsetEmulator`` listens on ``rc_port`` (answers 0x01 with the clock offset) and on
``eet_port`` (one client at a time: reads the frame-rate byte and closes the session unless it
is 30, 60 or 90, then sends one 168-byte packet per frame period). Each packet carries the
reading ``source(t)`` gives for the Unix time ``t`` — a ``gaze.sample`` vector (15), turned
back into the tracker's frame and pose through ``X_RA`` — or none: after 9 frame periods
without a reading it sends a filler (reading zeroed, validity 0, the pose kept), as the
server does. Readings less than 5.6 ms after the previous are not sent. Switches a test (or
``ortho-drake emulate-headset``) flips while it runs: ``uncalibrated`` (validity bit 0
cleared), ``unlocated`` (the pose all zeros), ``silent`` (no readings: fillers only) and
``drop()`` (the client's connection closed, as a Wi-Fi loss does).
"""

from __future__ import annotations

import contextlib
import socket
import struct
import threading
import time
from collections.abc import Callable

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix

from ortho_drake.hardware.hl2ss_eet import (
    BIT_CALIBRATION,
    BIT_COMBINED,
    BIT_LEFT,
    BIT_RIGHT,
    FILETIME_UNIX,
    RATES,
    eet_packet,
)

FILLER_PERIODS = 9  # frame periods without a reading before a filler packet
MIN_SPACING = 1.0 / 180.0  # s: readings closer than this to the previous are dropped
HALF_IPD = 0.032  # m: each eye's origin beside the combined one


def recording_source(samples: np.ndarray, start: float,
                     loop: bool = False) -> Callable[[float], np.ndarray | None]:
    """A source playing ``samples`` (N x 15, their own timestamps) from Unix time ``start``:
    at time t the last sample whose timestamp (from the first) is at most t - start, each
    given once; with ``loop``, over again from the start after the last."""
    times = samples[:, 0] - samples[0, 0]
    length = times[-1] + (times[-1] - times[-2] if len(times) > 1 else 1.0)
    given = [-1]

    def source(t: float) -> np.ndarray | None:
        elapsed = (t - start) % length if loop else t - start
        i = int(np.searchsorted(times, elapsed, side="right")) - 1
        if i < 0 or i == given[0]:
            return None
        given[0] = i
        return samples[i]

    return source


class Hl2ssHeadsetEmulator:
    """The stand-in on ``host`` (module docstring); ports 0 take free ones (``eet_port``,
    ``rc_port`` then say which)."""

    def __init__(self, source: Callable[[float], np.ndarray | None], X_RA: RigidTransform,
                 host: str = "127.0.0.1", eet_port: int = 0, rc_port: int = 0,
                 offset: int = 132_000_000_000_000_000):
        self.source, self.X_AR, self.offset = source, X_RA.inverse(), offset
        self.uncalibrated = self.unlocated = self.silent = False
        self.sessions = 0  # EET sessions started
        self._stop = threading.Event()
        self._client: socket.socket | None = None
        self._lock = threading.Lock()
        self._eet = socket.create_server((host, eet_port))
        self._rc = socket.create_server((host, rc_port))
        self.eet_port, self.rc_port = self._eet.getsockname()[1], self._rc.getsockname()[1]
        self._pose = np.zeros((4, 4))
        self._threads = [threading.Thread(target=f, daemon=True) for f in (self._serve_eet,
                                                                          self._serve_rc)]
        for thread in self._threads:
            thread.start()

    def drop(self) -> None:
        """Closes the client's connection."""
        with self._lock:
            if self._client is not None:
                with contextlib.suppress(OSError):  # already gone
                    self._client.shutdown(socket.SHUT_RDWR)

    def close(self) -> None:
        self._stop.set()
        self.drop()
        for server in (self._eet, self._rc):
            server.close()
        for thread in self._threads:
            thread.join(timeout=2.0)

    def __enter__(self) -> Hl2ssHeadsetEmulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _serve(self, server: socket.socket, session: Callable[[socket.socket], None]) -> None:
        """One client at a time on ``server`` until closed; a client that goes (or
        ``drop()``) ends its session."""
        while not self._stop.is_set():
            try:
                client, _ = server.accept()
            except OSError:
                return  # closed
            with client, contextlib.suppress(OSError):
                session(client)

    def _serve_rc(self) -> None:
        def answer(client: socket.socket) -> None:
            if client.recv(1) == b"\x01":
                client.sendall(struct.pack("<Q", self.offset))

        self._serve(self._rc, answer)

    def _serve_eet(self) -> None:
        def session(client: socket.socket) -> None:
            with self._lock:
                self._client = client
            try:
                rate = client.recv(1)
                if len(rate) == 1 and rate[0] in RATES:
                    self.sessions += 1
                    self._stream(client, rate[0])
            finally:
                with self._lock:
                    self._client = None

        self._serve(self._eet, session)

    def _stream(self, client: socket.socket, rate: int) -> None:
        period = 1.0 / rate
        next_at = time.time()
        last_sent = -np.inf
        while not self._stop.is_set():
            time.sleep(max(next_at - time.time(), 0.0))
            now = time.time()
            next_at += period
            sample = None if self.silent else self.source(now)
            if sample is None:
                if now - last_sent < FILLER_PERIODS * period:
                    continue
                packet = eet_packet(self._ticks(now), {}, 0, self._pose)
            elif now - last_sent < MIN_SPACING:
                continue
            else:
                packet = self._reading(sample, now)
            last_sent = now
            client.sendall(packet)

    def _ticks(self, t: float) -> int:
        return int(round(t * 1e7)) + FILETIME_UNIX - self.offset

    def _reading(self, sample: np.ndarray, now: float) -> bytes:
        """The packet of one ``gaze.sample``: its head pose back in the hl2ss world."""
        q = sample[5:9] / np.linalg.norm(sample[5:9])
        X_AHead = self.X_AR @ RigidTransform(RotationMatrix(Quaternion(q)), sample[2:5])
        P = np.zeros((4, 4))
        P[:3, :3], P[3, :3], P[3, 3] = X_AHead.rotation().matrix().T, X_AHead.translation(), 1
        self._pose = np.zeros((4, 4)) if self.unlocated else P
        origin, direction = sample[9:12], sample[12:15]
        side = np.array([HALF_IPD, 0.0, 0.0])
        valid = sample[1] > 0.5
        gaze = {"combined": (origin, direction), "left": (origin - side, direction),
                "right": (origin + side, direction)} if valid else {}
        bits = (0 if self.uncalibrated else BIT_CALIBRATION) | (
            BIT_COMBINED | BIT_LEFT | BIT_RIGHT if valid else 0)
        return eet_packet(self._ticks(now), gaze, bits, self._pose)
