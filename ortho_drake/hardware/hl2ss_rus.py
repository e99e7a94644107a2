"""The AR overlay on the HoloLens 2 through hl2ss's Remote Unity Scene (RUS): the drill, the
planned path, the target and the depth read-out, drawn by the headset's Unity app.

The wire format, as the hl2ss Unity plugin's ``RemoteUnityScene.cs`` reads it (hl2ss:
``hl2ss_unity/Assets/Scripts/RemoteUnityScene.cs``; the Python client's
``viewer/hl2ss_rus.py`` packs the same), little-endian, TCP ``RUS_PORT`` (3816): the client
sends commands ``[u32 id][u32 payload length][payload]`` and reads one u32 result per command,
in order — the new object's key for a creation, 1 or 0 (done, or not: an unknown key, a short
payload) for the others. Ids used here: ``CREATE_PRIMITIVE`` (u32 kind: ``SPHERE``,
``CYLINDER``, ...; created inactive), ``SET_ACTIVE`` (key, u32), ``SET_WORLD_TRANSFORM``
(key, position f32 x 3, quaternion x y z w, scale f32 x 3), ``SET_COLOR`` (key, RGBA f32 x 4),
``CREATE_TEXT``, ``SET_TEXT`` (key, f32 font size, RGBA, UTF-8 text), ``REMOVE`` (key),
``BEGIN_DISPLAY_LIST`` / ``END_DISPLAY_LIST``: Unity runs one command per frame, and every
command between the two in one frame. Unity's primitives: the cylinder is 2 long along its
local y and 1 across, the sphere 1 across. There is no command to send a mesh (the vertebra
is exported for the Unity app instead: ``visual/ar_scene_export.py``).

Frames: the scene's poses are in the room R (``gaze/scene.py``); the scenario's ``p_RA``,
``rpy_RA`` place the hl2ss world A (right-handed, +y up, forward -z) in it; Unity's world is A
mirrored in z (left-handed): a point (x, y, z) of A is (x, y, -z) in Unity, and a rotation's
quaternion (x, y, z, w) is (-x, -y, z, w) (``unity_pose``).

``RusLink`` is the client, a thread (``hardware/reconnecting_client.py``): it creates the
objects in one display list, colours and places them, then sends each new frame
(``show``: the handle position and the depth) as one display list moving the drill and
rewriting the read-out; a 0 result (Unity lost an object) or a dropped connection starts over
with a new session, which first removes what the last one created; ``close()`` removes what
it created. ``ArOverlay`` is the LeafSystem that
hands it the handle and the depth every ``period`` (at most 30 Hz, the rate the headset's
display is fed at here) without waiting for the headset.
"""

from __future__ import annotations

import math
import struct
import threading

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

from ortho_drake.config.scenario import Hl2ssGazeDriver
from ortho_drake.framework.ports import GRID
from ortho_drake.gaze.scene import PATH_RADIUS, drill_parts
from ortho_drake.hardware.hl2ss_eet import room_from_headset_world
from ortho_drake.hardware.reconnecting_client import ReconnectingClient, receive
from ortho_drake.patient.geometry import TaskGeometry

RUS_PORT = 3816
(CREATE_PRIMITIVE, SET_ACTIVE, SET_WORLD_TRANSFORM, SET_LOCAL_TRANSFORM, SET_COLOR, SET_TEXTURE,
 CREATE_TEXT, SET_TEXT, SAY) = range(9)
REMOVE, REMOVE_ALL, BEGIN_DISPLAY_LIST, END_DISPLAY_LIST, SET_TARGET_MODE = 16, 17, 18, 19, 20
SPHERE, CAPSULE, CYLINDER, CUBE, PLANE, QUAD = range(6)
MAX_RATE = 30.0  # Hz: the overlay is updated at most this often
TARGET_RADIUS = 0.002  # m (real size): the sphere at the plan's bottom
FONT_SIZE = 0.25  # the read-out's TextMeshPro size (hl2ss's text sample: 0.4 at 1 m)
TEXT_OFFSET_R = np.array([0.08, 0.0, 0.05])  # m: the read-out, right of and above the entry
DRILL_RGBA, PATH_RGBA, TARGET_RGBA, TEXT_RGBA = ((0.9, 0.9, 0.9, 1.0), (0.2, 0.4, 1.0, 0.5),
                                                 (1.0, 0.2, 0.2, 0.8), (1.0, 1.0, 1.0, 1.0))
MIRROR = np.diag([1.0, 1.0, -1.0])  # A to Unity's world


class RusError(ConnectionError):
    """The Unity app answered a command with 0 (an object it no longer has)."""


def command(kind: int, payload: bytes = b"") -> bytes:
    return struct.pack("<II", kind, len(payload)) + payload


def create_primitive(kind: int) -> bytes:
    return command(CREATE_PRIMITIVE, struct.pack("<I", kind))


def set_active(key: int, active: bool) -> bytes:
    return command(SET_ACTIVE, struct.pack("<II", key, int(active)))


def set_world_transform(key: int, position, quaternion_xyzw, scale) -> bytes:
    return command(SET_WORLD_TRANSFORM, struct.pack("<I10f", key, *position, *quaternion_xyzw,
                                                    *scale))


def set_color(key: int, rgba) -> bytes:
    return command(SET_COLOR, struct.pack("<I4f", key, *rgba))


def set_text(key: int, size: float, rgba, text: str) -> bytes:
    return command(SET_TEXT, struct.pack("<I5f", key, size, *rgba) + text.encode("utf-8"))


def remove(key: int) -> bytes:
    return command(REMOVE, struct.pack("<I", key))


def display_list(commands: list[bytes]) -> list[bytes]:
    return [command(BEGIN_DISPLAY_LIST), *commands, command(END_DISPLAY_LIST)]


def unity_pose(X_AO: RigidTransform) -> tuple[np.ndarray, np.ndarray]:
    """Position and quaternion (x, y, z, w) in Unity's world of a pose in the hl2ss world A:
    the mirror S = diag(1, 1, -1) on both sides of the rotation (S R S), on the position."""
    q = X_AO.rotation().ToQuaternion()
    return MIRROR @ X_AO.translation(), np.array([-q.x(), -q.y(), q.z(), q.w()])


def cylinder_pose(p0_A, p1_A, radius: float) -> tuple[RigidTransform, np.ndarray]:
    """Unity's cylinder (2 long on its local y, 1 across) between two points of A: its pose in
    A (centred, local y along p1 - p0) and its scale."""
    p0, p1 = np.asarray(p0_A, float), np.asarray(p1_A, float)
    length = float(np.linalg.norm(p1 - p0))
    y = (p1 - p0) / length
    x = np.cross(y, [0.0, 0.0, 1.0] if abs(y[2]) < 0.9 else [1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    R = RotationMatrix(np.column_stack([x, y, np.cross(x, y)]))
    return RigidTransform(R, (p0 + p1) / 2), np.array([2 * radius, length / 2, 2 * radius])


def text_rotation(R_AR: RotationMatrix) -> np.ndarray:
    """The read-out's quaternion in Unity (x, y, z, w): facing the seated surgeon, who looks
    along +y of the room with +z up (TextMeshPro reads from behind its local -z, its x to the
    right, y up: in Unity's own, left-handed, coordinates)."""
    axes_A = R_AR.matrix() @ np.column_stack([[1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])
    q = RotationMatrix(MIRROR @ axes_A).ToQuaternion()  # a proper rotation in Unity's world
    return np.array([q.x(), q.y(), q.z(), q.w()])


def read_out(depth: float, target: float) -> str:
    return f"depth {1e3 * depth:.1f} / {1e3 * target:.0f} mm"


class OverlayScene:
    """The overlay's objects in Unity's world for one trial's geometry and registration: the
    static ones (path, target) and the drill's parts as a function of the handle."""

    def __init__(self, geometry: TaskGeometry, X_RA: RigidTransform):
        self.target = geometry.plan_length
        self.X_AR = X_RA.inverse()
        self.X_ATh = self.X_AR @ geometry.X_RTh
        k, z_stop = geometry.k_scale, geometry.z_stop
        self.static = []  # (primitive, rgba, Unity position, quaternion, scale)
        pose, scale = cylinder_pose(self.X_ATh @ np.zeros(3), self.X_ATh @ [0, 0, z_stop],
                                    PATH_RADIUS * k)
        self.static.append((CYLINDER, PATH_RGBA, *unity_pose(pose), scale))
        target = RigidTransform(self.X_ATh @ [0.0, 0.0, z_stop])
        self.static.append((SPHERE, TARGET_RGBA, *unity_pose(target),
                            np.full(3, 2 * TARGET_RADIUS * k)))
        self.parts = drill_parts(k)
        p_text = self.X_AR @ (geometry.X_RTh.translation() + TEXT_OFFSET_R)
        self.text_position = MIRROR @ p_text
        self.text_rotation = text_rotation(self.X_AR.rotation())

    def drill(self, x_Th) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Each drill part's Unity position, quaternion and scale with the handle at x_Th."""
        X_A_drill = self.X_ATh @ RigidTransform(np.asarray(x_Th, float))
        out = []
        for z0, z1, radius in self.parts:
            pose, scale = cylinder_pose(X_A_drill @ [0.0, 0.0, z0], X_A_drill @ [0.0, 0.0, z1],
                                        radius)
            out.append((*unity_pose(pose), scale))
        return out


class RusLink(ReconnectingClient):
    """The RUS client thread (module docstring). ``frames`` counts the display lists the
    Unity app accepted."""

    def __init__(self, config: Hl2ssGazeDriver, scene: OverlayScene):
        super().__init__("hl2ss-rus")
        self.config, self.scene = config, scene
        self._frame: tuple[np.ndarray, float] | None = None
        self._new = threading.Event()
        self.frames = 0
        self._drawn: list[int] = []  # the keys of the objects the last session created
        self.start()

    def show(self, x_Th, depth: float) -> None:
        """The newest frame to draw (never waits: the thread sends it when it can)."""
        with self._lock:
            self._frame = (np.array(x_Th, dtype=float), float(depth))
        self._new.set()

    def _wake(self) -> None:
        self._new.set()  # the session removes its objects, then ends

    def _session(self) -> None:
        c = self.config
        sock = self.connect(c.host, c.rus_port, c.connect_timeout)
        sock.settimeout(c.read_timeout)
        self.connections += 1
        scene = self.scene
        kinds = [kind for kind, *_ in scene.static] + [CYLINDER] * len(scene.parts)
        # What a failed session drew is removed first (a key Unity no longer has answers 0),
        # so a redraw never leaves a stale copy beside the new one.
        stale = [remove(key) for key in self._drawn]
        keys = _send(sock, display_list(stale + [create_primitive(k) for k in kinds]
                                        + [command(CREATE_TEXT)]))[1 + len(stale):-1]
        self._drawn = keys
        statics, drill, text = keys[:len(scene.static)], keys[len(scene.static):-1], keys[-1]
        setup = [set_color(key, DRILL_RGBA) for key in drill]
        for key, (_, rgba, position, quaternion, scale) in zip(statics, scene.static,
                                                               strict=True):
            setup += [set_color(key, rgba), set_world_transform(key, position, quaternion, scale)]
        setup.append(set_world_transform(text, scene.text_position, scene.text_rotation,
                                         [1.0, 1.0, 1.0]))
        setup.append(set_text(text, FONT_SIZE, TEXT_RGBA, read_out(0.0, scene.target)))
        try:
            _check(_send(sock, display_list(setup + [set_active(key, True) for key in keys])))
            while not self.stopping:
                if not self._new.wait(0.1):
                    continue
                self._new.clear()
                with self._lock:
                    frame, self._frame = self._frame, None
                if frame is None or self.stopping:
                    continue
                x_Th, depth = frame
                update = [set_world_transform(key, *part)
                          for key, part in zip(drill, scene.drill(x_Th), strict=True)]
                update.append(set_text(text, FONT_SIZE, TEXT_RGBA, read_out(depth, scene.target)))
                _check(_send(sock, display_list(update)))
                self.frames += 1
        finally:
            if self.stopping:  # the end of the run: leave the Unity scene as it was
                _send(sock, display_list([remove(key) for key in keys]))
                self._drawn = []


def _send(sock, commands: list[bytes]) -> list[int]:
    """Sends ``commands`` and reads their results (u32 each, in order)."""
    sock.sendall(b"".join(commands))
    return list(struct.unpack(f"<{len(commands)}I", receive(sock, 4 * len(commands))))


def _check(results: list[int]) -> None:
    if 0 in results:
        raise RusError(f"the Unity app refused command {results.index(0)} of a display list "
                       "(an object it no longer has): drawing the overlay again")


def overlay_period(rate: float) -> float:
    """The update period on the 1 ms grid, at most ``rate`` (<= 30 Hz) often."""
    return math.ceil(round(1.0 / min(rate, MAX_RATE) / GRID, 9)) * GRID


class ArOverlay(LeafSystem):
    """Inputs ``x_Th`` (3, m, the handle) and ``depth`` (1, m, the measured drilling depth);
    every ``overlay_period(rate)`` hands both to ``link`` (``RusLink.show``). No outputs: it
    draws on the headset."""

    def __init__(self, config: Hl2ssGazeDriver, link: RusLink):
        super().__init__()
        self.link = link
        self._x = self.DeclareVectorInputPort("x_Th", 3)
        self._depth = self.DeclareVectorInputPort("depth", 1)
        self.DeclarePeriodicPublishEvent(overlay_period(config.overlay_rate), 0.0, self._show)

    def _show(self, context) -> None:
        self.link.show(self._x.Eval(context), self._depth.Eval(context)[0])


def overlay_scene(config: Hl2ssGazeDriver, geometry: TaskGeometry) -> OverlayScene:
    """The trial's overlay in Unity's world, through the scenario's registration of A."""
    return OverlayScene(geometry, room_from_headset_world(config))
