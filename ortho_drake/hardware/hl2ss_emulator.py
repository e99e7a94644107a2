"""A stand-in for the HoloLens 2 running hl2ss: its extended-eye-tracking stream, its clock-offset
answer, its spatial input (the hands) and the Unity app's Remote Unity Scene, written from
hl2ss's own rules (``hardware/hl2ss_eet.py``, ``hl2ss_si.py`` and ``hl2ss_rus.py`` list them
with the hl2ss source files they come from), not from this project's clients.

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

On ``si_port`` it streams spatial input at 60 Hz: the right index fingertip where
``hand(t)`` says (A, m; None: the hand not tracked), the other joints around it. On
``rus_port`` it is the Unity app's ``RemoteUnityScene``: each command answered as that script
answers it (a key for a creation, Unity's negative instance ids; 1 or 0 by its checks of
length and key), one command per Unity frame (60 Hz) outside a display list and a whole list
in one frame, keeping the objects (``objects``: kind, active, transform, colour, text) and a
record of every display list (``display_lists``: its arrival time and commands).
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

from ortho_drake.hardware import hl2ss_rus as rus
from ortho_drake.hardware import hl2ss_si as si
from ortho_drake.hardware.hl2ss_eet import (
    BIT_CALIBRATION,
    BIT_COMBINED,
    BIT_LEFT,
    BIT_RIGHT,
    FILETIME_UNIX,
    RATES,
    eet_packet,
)
from ortho_drake.hardware.reconnecting_client import receive

FILLER_PERIODS = 9  # frame periods without a reading before a filler packet
MIN_SPACING = 1.0 / 180.0  # s: readings closer than this to the previous are dropped
HALF_IPD = 0.032  # m: each eye's origin beside the combined one
SI_PERIOD = 1.0 / 60.0  # s: hl2ss's spatial input loop (spatial_input.cpp)
UNITY_FRAME = 1.0 / 60.0  # s: RemoteUnityScene runs its commands in Update, once a frame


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
                 offset: int = 132_000_000_000_000_000,
                 hand: Callable[[float], np.ndarray | None] | None = None,
                 si_port: int = 0, rus_port: int = 0):
        self.source, self.X_AR, self.offset = source, X_RA.inverse(), offset
        self.hand = hand or (lambda t: None)
        self.uncalibrated = self.unlocated = self.silent = False
        self.sessions = 0  # EET sessions started
        self.objects: dict[int, dict] = {}
        self.display_lists: list[tuple[float, list[tuple[int, bytes, int]]]] = []
        self._next_key = -1000  # Unity's instance ids of objects made at run time are negative
        self._stop = threading.Event()
        self._client: socket.socket | None = None
        self._lock = threading.Lock()
        self._servers = [socket.create_server((host, port))
                         for port in (eet_port, rc_port, si_port, rus_port)]
        self._eet, self._rc, self._si, self._rus = self._servers
        self.eet_port, self.rc_port, self.si_port, self.rus_port = (
            server.getsockname()[1] for server in self._servers)
        self._pose = np.zeros((4, 4))
        self._threads = [threading.Thread(target=f, daemon=True) for f in (
            self._serve_eet, self._serve_rc, self._serve_si, self._serve_rus)]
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
        for server in self._servers:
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

    def _serve_si(self) -> None:
        def session(client: socket.socket) -> None:
            next_at = time.time()
            while not self._stop.is_set():
                time.sleep(max(next_at - time.time(), 0.0))
                next_at += SI_PERIOD
                client.sendall(self._hands(time.time()))

        self._serve(self._si, session)

    def _hands(self, now: float) -> bytes:
        """A spatial input packet: the right hand's joints around the fingertip ``hand`` gives
        (a flat hand 8 cm long behind it, along -z of A), the head at the origin."""
        tip = self.hand(now)
        left, right = np.zeros((si.JOINTS, 9)), np.zeros((si.JOINTS, 9))
        valid = si.BIT_HEAD
        if tip is not None:
            valid |= si.BIT_RIGHT
            right[:, 3] = 1.0  # identity orientations
            right[:, 4:7] = np.asarray(tip, float) + np.outer(
                np.linspace(0.08, 0.0, si.JOINTS), [0.0, 0.0, 1.0])
            right[si.INDEX_TIP, 4:7] = tip
            right[:, 7] = 0.008
        head = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
        return si.si_packet(self._ticks(now), valid, head, np.zeros((2, 3)), left, right)

    def _serve_rus(self) -> None:
        def session(client: socket.socket) -> None:
            in_list, current = False, []
            while not self._stop.is_set():
                kind, length = struct.unpack("<II", receive(client, 8))
                payload = receive(client, length) if length else b""
                result = self._apply(kind, payload)
                client.sendall(struct.pack("<I", result & 0xFFFFFFFF))
                if kind == rus.BEGIN_DISPLAY_LIST:
                    in_list, current = True, []
                elif kind == rus.END_DISPLAY_LIST and in_list:
                    in_list = False
                    with self._lock:
                        self.display_lists.append((time.time(), current))
                elif in_list:
                    current.append((kind, payload, result))
                if not in_list:
                    time.sleep(UNITY_FRAME)  # the next command in the next frame

        self._serve(self._rus, session)

    def _apply(self, kind: int, data: bytes) -> int:
        """One command as RemoteUnityScene.ProcessMessage does it: its result."""
        def key() -> int | None:
            k = struct.unpack_from("<i", data)[0] if len(data) >= 4 else None
            return k if k in self.objects else None

        def new(**fields) -> int:
            self._next_key -= 2
            self.objects[self._next_key] = dict(active=False, position=None, rotation=None,
                                                scale=None, color=None, text=None, **fields)
            return self._next_key

        needs = {rus.CREATE_PRIMITIVE: 4, rus.SET_ACTIVE: 8, rus.SET_WORLD_TRANSFORM: 44,
                 rus.SET_LOCAL_TRANSFORM: 44, rus.SET_COLOR: 20, rus.SET_TEXT: 24, rus.REMOVE: 4,
                 rus.SET_TARGET_MODE: 4}
        with self._lock:
            if len(data) < needs.get(kind, 0):
                return 0
            if kind == rus.CREATE_PRIMITIVE:
                return new(kind=min(struct.unpack_from("<I", data)[0], rus.QUAD), parent=None)
            if kind == rus.CREATE_TEXT:
                return new(kind="text", parent=None, font_size=None)
            if kind in (rus.BEGIN_DISPLAY_LIST, rus.END_DISPLAY_LIST, rus.REMOVE_ALL,
                        rus.SET_TARGET_MODE, rus.SAY):
                if kind == rus.REMOVE_ALL:
                    self.objects.clear()
                return 1
            k = key()
            if k is None:
                return 0
            o = self.objects[k]
            f = np.frombuffer(data, np.float32, count=(min(len(data), 44) - 4) // 4, offset=4)
            if kind == rus.SET_ACTIVE:
                o["active"] = struct.unpack_from("<i", data, 4)[0] != 0
            elif kind in (rus.SET_WORLD_TRANSFORM, rus.SET_LOCAL_TRANSFORM):
                o.update(position=f[0:3].astype(float), rotation=f[3:7].astype(float),
                         scale=f[7:10].astype(float),
                         parent="camera" if kind == rus.SET_LOCAL_TRANSFORM else None)
            elif kind == rus.SET_COLOR:
                o["color"] = f[0:4].astype(float)
            elif kind == rus.SET_TEXT:
                if o["kind"] != "text":
                    return 0
                size, *rgba = struct.unpack_from("<5f", data, 4)
                o.update(font_size=size, color=np.array(rgba), text=data[24:].decode("utf-8"))
            elif kind == rus.REMOVE:
                del self.objects[k]
            elif kind != rus.SET_TEXTURE:
                return 0
            return 1
