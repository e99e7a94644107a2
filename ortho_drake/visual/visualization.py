"""The scene in Drake's Meshcat: robot, bone and plan, the room with the haptic device and the
AR copy registered to it, the gaze, and bars for w, alpha and depth.

``add_meshcat(builder, ports, meshcat, scenario, geometry, query_object_port, scene)`` adds a
MeshcatVisualizer for the UR5 plant (its URDF visuals: the white drill) and a ``SceneOverlay``
that draws the rest from the same scene description the ray caster uses
(``ortho_drake/gaze/scene.py``) and the trial's ``TaskGeometry``:

- ``/ortho/bone``: the vertebra at real size on the plan, translucent; ``/ortho/path`` the
  planned trajectory, a transparent blue cylinder; ``/ortho/hole`` the drilled part, growing
  with the cutting front.
- ``/ortho/room/...``: the room's meshes (table, haptic device, display) drawn in the room frame
  R, which Meshcat places beside the robot (``ROOM_IN_WORLD``); ``/ortho/room/ar/...``: the AR
  vertebra and path (k_scale larger) and the AR drill, which follows the handle, as in the
  paper's Fig. 2; ``/ortho/room/handle`` the omega.3 handle.
- ``/ortho/room/gaze/point`` a green dot on a fixation (orange on a saccade, grey when invalid)
  and ``/ortho/room/gaze/ray`` the line from the eye.
- ``/ortho/room/bars/{w,alpha,depth}``: boxes whose height is the value (depth: fraction of the
  target) above the display.
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatVisualizer, Rgba, Sphere
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.systems.framework import LeafSystem
from pydrake.systems.primitives import ConstantVectorSource

from ortho_drake.config.scenario import Scenario
from ortho_drake.gaze.scene import (
    LABELS,
    PATH_RADIUS,
    GazeScene,
    drill_mesh,
    path_mesh,
    vertebra_mesh,
)
from ortho_drake.patient.geometry import TaskGeometry

ROOM_IN_WORLD = RigidTransform(RollPitchYaw(0.0, 0.0, np.pi / 2), [-0.6, 0.9, -1.05])
BONE = Rgba(0.95, 0.92, 0.82, 0.45)
PATH = Rgba(0.2, 0.45, 1.0, 0.35)
HOLE = Rgba(0.55, 0.1, 0.1, 0.9)
GAZE = {0: Rgba(0.1, 0.85, 0.2, 1.0), 1: Rgba(1.0, 0.55, 0.0, 1.0), -1: Rgba(0.5, 0.5, 0.5, 1)}
ROOM_COLORS = {"table": Rgba(0.55, 0.42, 0.3, 1.0), "haptic_device": Rgba(0.25, 0.25, 0.28, 1.0),
               "display": Rgba(0.1, 0.1, 0.12, 1.0)}


def camera_view(geometry: TaskGeometry) -> tuple[np.ndarray, np.ndarray]:
    """(target, camera position) in W of the opening view: looking at a point 3 cm above the
    entry point (so the drill's lower part, the vertebra and the hole share the frame) from
    0.3 m away, in front of and beside the plan, a little above it."""
    entry = geometry.X_WT.translation()
    target = entry + np.array([0.0, 0.0, 0.01])
    return target, target + np.array([0.06, -0.08, 0.025])


def _mesh(meshcat: Meshcat, path: str, mesh, color: Rgba) -> None:
    meshcat.SetTriangleMesh(path, np.asarray(mesh.vertices).T, np.asarray(mesh.faces).T,
                            color)


class SceneOverlay(LeafSystem):
    """Publishes the non-plant parts of the scene at ``period``.

    Input ports: ``x_Th`` (3, handle), ``front`` (1, m drilled), ``gaze`` (9, cast sample),
    ``classified`` (4), ``w`` (1), ``alpha`` (1), ``depth`` (1).
    """

    def __init__(self, meshcat: Meshcat, scenario: Scenario, scene: GazeScene,
                 period: float = 1.0 / 30.0):
        super().__init__()
        self.meshcat = meshcat
        self.scenario = scenario
        self.scene = scene
        self.geometry = scene.geometry
        self._ports = {name: self.DeclareVectorInputPort(name, n) for name, n in (
            ("x_Th", 3), ("front", 1), ("gaze", 9), ("classified", 4), ("w", 1), ("alpha", 1),
            ("depth", 1))}
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)
        self.DeclareInitializationPublishEvent(self._publish)
        # A forced publish (Diagram.ForcedPublish) draws the given state, as the plant's
        # MeshcatVisualizer does.
        self.DeclareForcedPublishEvent(self._publish)
        self._draw_static()

    def _draw_static(self) -> None:
        m, scene, geometry = self.meshcat, self.scene, self.geometry
        X_WT = geometry.X_WT
        _mesh(m, "/ortho/bone", vertebra_mesh(geometry, 1.0), BONE)
        m.SetTransform("/ortho/bone", X_WT)
        _mesh(m, "/ortho/path", path_mesh(geometry.plan_length, PATH_RADIUS, 1.0), PATH)
        m.SetTransform("/ortho/path", X_WT)
        # A unit-length cylinder, scaled along its axis to the depth cut.
        m.SetObject("/ortho/hole", Cylinder(0.0017, 1.0), HOLE)
        m.SetTransform("/ortho/room", ROOM_IN_WORLD)
        # Open on the surgical site: the drill, the vertebra and the hole fill the view.
        site, camera = camera_view(geometry)
        m.SetCameraPose(camera, site)
        for obj in scene.objects:
            if obj.label in ROOM_COLORS:
                _mesh(m, f"/ortho/room/{obj.label}", obj.mesh, ROOM_COLORS[obj.label])
                m.SetTransform(f"/ortho/room/{obj.label}", obj.X_RO)
        k = geometry.k_scale
        _mesh(m, "/ortho/room/ar/vertebra", vertebra_mesh(geometry, k), BONE)
        _mesh(m, "/ortho/room/ar/path", path_mesh(geometry.plan_length, PATH_RADIUS, k), PATH)
        for path in ("/ortho/room/ar/vertebra", "/ortho/room/ar/path"):
            m.SetTransform(path, scene.X_RTh)
        _mesh(m, "/ortho/room/ar/drill", drill_mesh(k), Rgba(1, 1, 1, 1))
        m.SetObject("/ortho/room/handle", Sphere(0.012), Rgba(0.15, 0.15, 0.15, 1))
        m.SetObject("/ortho/room/gaze/point", Sphere(0.008), GAZE[0])
        for i, name in enumerate(("w", "alpha", "depth")):
            m.SetObject(f"/ortho/room/bars/{name}", Box(0.04, 0.01, 1.0),
                        [Rgba(0.2, 0.7, 0.2, 1), Rgba(0.55, 0.35, 0.25, 1),
                         Rgba(0.6, 0.1, 0.1, 1)][i])

    def _publish(self, context) -> None:
        m, s, scene = self.meshcat, self.scenario, self.scene
        v = {name: port.Eval(context) for name, port in self._ports.items()}
        front = max(float(v["front"][0]), 1e-5)
        m.SetTransform("/ortho/hole", self.geometry.X_WT @ RigidTransform([0, 0, front / 2]))
        m.SetProperty("/ortho/hole", "scale", [1.0, 1.0, front])
        X_drill = scene.X_R_drill(v["x_Th"])
        m.SetTransform("/ortho/room/ar/drill", X_drill)
        m.SetTransform("/ortho/room/handle", X_drill)
        gaze, cls = v["gaze"], int(v["classified"][1])
        eye = None
        if gaze[1] > 0.5 and np.all(np.isfinite(gaze[3:6])):
            point = gaze[3:6]
            eye = point - gaze[6:9] * np.linalg.norm(point - np.asarray(s.scene.p_R_eye))
            m.SetTransform("/ortho/room/gaze/point", RigidTransform(point))
            m.SetProperty("/ortho/room/gaze/point", "visible", True)
            m.SetLine("/ortho/room/gaze/ray", np.column_stack([eye, point]), 2.0,
                      GAZE.get(cls, GAZE[-1]))
        else:
            m.SetProperty("/ortho/room/gaze/point", "visible", False)
        m.SetObject("/ortho/room/gaze/point", Sphere(0.008), GAZE.get(cls, GAZE[-1]))
        display = np.asarray(s.scene.p_RD)
        target = s.protocol.target_depth
        for i, (name, value) in enumerate((("w", v["w"][0]), ("alpha", v["alpha"][0]),
                                           ("depth", v["depth"][0] / target))):
            h = float(np.clip(value, 0.0, 1.0)) * 0.3 + 1e-3
            m.SetTransform(f"/ortho/room/bars/{name}", RigidTransform(
                display + [-0.1 + 0.1 * i, 0.0, 0.2 + h / 2]))
            m.SetProperty(f"/ortho/room/bars/{name}", "scale", [1.0, 1.0, h])
        self.last_label = LABELS[int(gaze[2])] if gaze[2] >= 0 else "none"
        self.last_eye = eye


def add_meshcat(builder, ports: dict, meshcat: Meshcat, scenario: Scenario,
                geometry: TaskGeometry, query_object_port,
                scene: GazeScene | None = None) -> SceneOverlay:
    """Adds the plant's MeshcatVisualizer and the overlay; ``ports`` maps the overlay's input
    names to output ports (missing gaze/attention ports read as idle); ``scene`` defaults to
    ``GazeScene(scenario.scene, geometry)``."""
    MeshcatVisualizer.AddToBuilder(builder, query_object_port, meshcat)
    overlay = builder.AddNamedSystem("meshcat_overlay", SceneOverlay(
        meshcat, scenario, scene or GazeScene(scenario.scene, geometry)))
    idle = {"gaze": np.r_[0.0, 0.0, -1.0, np.full(6, np.nan)], "classified": [0, -1, -1, 0],
            "alpha": [0.0]}
    for name in ("x_Th", "front", "gaze", "classified", "w", "alpha", "depth"):
        if name in ports:
            builder.Connect(ports[name], overlay.GetInputPort(name))
        else:
            src = builder.AddSystem(ConstantVectorSource(np.asarray(idle[name], float)))
            builder.Connect(src.get_output_port(), overlay.GetInputPort(name))
    return overlay

