"""The AR-haptic scene and the room: one description, used by gaze ray-casting and Meshcat.

Frames: R is the room (the headset's world: origin on the floor under the table centre, +z up,
+y away from the seated surgeon). The haptic device base H sits on the table (``SceneConfig``);
its task frame T_h (origin at the handle's home = the planned entry point, +z down the
drilling axis) is where the AR scene is registered (the paper's QR-code registration), so the
AR drill tip is at the handle.

Objects, each with a label (``SURGERY_LABELS`` are the paper's set S):
- AR scene, in T_h, enlarged by k_scale: ``vertebra`` (a stylised lumbar vertebra built around
  the plan: pedicle along the planned path, body, lamina, spinous and transverse processes),
  ``path`` (the planned trajectory, a cylinder), ``drill`` (moves with the handle).
- Spatial mesh of the room: ``table``, ``haptic_device``, ``display`` (the external display of
  the distraction task), ``floor``, ``wall``. Like a HoloLens spatial-mapping mesh it is fine
  (subdivided), so the default scene has over 20k triangles.

Ray casting uses trimesh with Intel Embree (``embreex``), a BVH ray tracer: the static objects
form one Embree scene (one cast per gaze sample), the moving drill another, cast in its own
frame. Embree reports the first surface a ray meets from its origin, front or back face, so a
ray starting inside an object hits that object's inner surface and returns its label.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
import trimesh
from pydrake.math import RigidTransform, RollPitchYaw
from trimesh.ray.ray_pyembree import RayMeshIntersector

from ortho_drake.config.scenario import SceneConfig
from ortho_drake.patient.geometry import TaskGeometry

SURGERY_LABELS = ("vertebra", "drill", "path")
LABELS = ("vertebra", "drill", "path", "table", "haptic_device", "display", "floor", "wall")
NONE = -1  # label id of a ray that hits nothing
PATH_RADIUS = 0.003  # m: radius of the drawn planned trajectory (real size)


def label_id(name: str) -> int:
    return LABELS.index(name)


def is_surgery(label: int) -> bool:
    return 0 <= label < len(SURGERY_LABELS)


def _frame(mesh: trimesh.Trimesh, X: RigidTransform) -> trimesh.Trimesh:
    mesh = mesh.copy()
    mesh.apply_transform(X.GetAsMatrix4())
    return mesh


def _cylinder_between(p0, p1, radius: float, sections: int = 48) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=radius, segment=np.array([p0, p1]),
                                     sections=sections)


def vertebra_mesh(geometry: TaskGeometry, k_scale: float) -> trimesh.Trimesh:
    """The vertebra in task-frame coordinates (entry at the origin, plan along +z), k_scale
    times real size: the CT's bone surface when the scenario has a CT, else a stylised lumbar
    vertebra (body Ø40 x 25 mm, pedicle Ø8 mm, processes)."""
    if geometry.surface_V is not None:
        mesh = geometry.surface_V.copy()
        mesh.apply_transform(geometry.X_VT.inverse().GetAsMatrix4())
        mesh.apply_scale(k_scale)
        return mesh
    R_TV = geometry.X_VT.rotation().inverse()  # real vertebra axes seen from the task frame
    parts = []
    # Pedicle along the planned path, the body beyond it (both in the task frame).
    parts.append(_cylinder_between([0, 0, -0.002], [0, 0, 0.016], 0.0045))
    body = trimesh.creation.cylinder(radius=0.02, height=0.025, sections=96)
    # Body axis along the vertebra's y (cranio-caudal), centred 30 mm down the plan.
    body.apply_transform(RigidTransform(RollPitchYaw(np.pi / 2, 0, 0),
                                        [0, 0, 0]).GetAsMatrix4())
    body.apply_transform(RigidTransform(R_TV, [0, 0, 0]).GetAsMatrix4())
    body.apply_translation([0, 0, 0.030])
    parts.append(body)
    # Posterior elements in the vertebra's own axes (x lateral, z posterior), around the entry.
    for extents, center in (((0.030, 0.012, 0.006), (-0.012, 0.0, 0.004)),   # lamina
                            ((0.008, 0.010, 0.030), (-0.024, 0.0, 0.018)),   # spinous process
                            ((0.030, 0.008, 0.006), (0.014, 0.0, 0.000))):   # transverse
        box = trimesh.creation.box(extents=extents)
        box.apply_translation(center)
        box.apply_transform(RigidTransform(R_TV, [0, 0, 0]).GetAsMatrix4())
        parts.append(box)
    mesh = trimesh.util.concatenate(parts)
    mesh.apply_scale(k_scale)
    return mesh


def path_mesh(length: float, radius: float, k_scale: float) -> trimesh.Trimesh:
    return _cylinder_between([0, 0, 0], [0, 0, length * k_scale], radius * k_scale)


def drill_parts(k_scale: float) -> list[tuple[float, float, float]]:
    """The AR drill's cylinders in its own frame, tip at the origin, up the axis (-z), as
    (z from, z to, radius), m: the 60 mm bit at the AR scale (so it matches the enlarged hole),
    drawn 8 mm thick so it can be looked at (a 1.5 deg gaze error is 16 mm at arm's length),
    and a short stub of the drill body."""
    bit = 0.060 * k_scale
    return [(0.0, -bit, 0.004 * k_scale / 1.5), (-bit, -bit - 0.03, 0.008)]


def drill_mesh(k_scale: float) -> trimesh.Trimesh:
    """The AR drill in its own frame (``drill_parts``)."""
    return trimesh.util.concatenate([_cylinder_between([0, 0, z0], [0, 0, z1], r)
                                     for z0, z1, r in drill_parts(k_scale)])


def _fine_box(extents, center, subdivisions: int) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(center)
    for _ in range(subdivisions):
        box = box.subdivide()
    return box


@dc.dataclass
class SceneObject:
    label: str
    mesh: trimesh.Trimesh  # in the object's frame
    X_RO: RigidTransform   # the object's frame in the room (drill: at the handle home)


class GazeScene:
    """The scene's meshes and a ray caster over them: the room (``SceneConfig``) and the AR
    scene of the trial's ``TaskGeometry`` (the plan, the scale, the handle's frame T_h)."""

    def __init__(self, config: SceneConfig, geometry: TaskGeometry):
        self.config = config
        self.geometry = geometry
        k_scale = geometry.k_scale
        self.X_RH, self.X_RTh = geometry.X_RH, geometry.X_RTh
        n = config.mesh_subdivisions
        room = [
            SceneObject("vertebra", vertebra_mesh(geometry, k_scale), self.X_RTh),
            SceneObject("path", path_mesh(geometry.plan_length, PATH_RADIUS, k_scale),
                        self.X_RTh),
            SceneObject("table", _fine_box([1.2, 0.8, 0.9], [0, 0.1, 0.45], n), RigidTransform()),
            SceneObject("haptic_device", _haptic_device_mesh(config, n), RigidTransform()),
            SceneObject("display", _fine_box([0.6, 0.04, 0.36], [0, 0, 0], n),
                        RigidTransform(RollPitchYaw(config.rpy_RD), np.asarray(config.p_RD))),
            SceneObject("floor", _fine_box([4.0, 4.0, 0.02], [0, 0.5, -0.01], n),
                        RigidTransform()),
            SceneObject("wall", trimesh.util.concatenate([
                _fine_box([4.0, 0.02, 2.6], [0, 2.5, 1.3], n),
                _fine_box([0.02, 4.0, 2.6], [-2.0, 0.5, 1.3], n),
                _fine_box([0.02, 4.0, 2.6], [2.0, 0.5, 1.3], n)]), RigidTransform()),
        ]
        self.objects = room
        self.drill = SceneObject("drill", drill_mesh(k_scale), self.X_RTh)
        # One static Embree scene of the room-frame meshes; the drill in its own frame.
        self._static = LabelledRayCaster([(label_id(o.label), _frame(o.mesh, o.X_RO))
                                          for o in room])
        self._drill = LabelledRayCaster([(label_id("drill"), self.drill.mesh)])
        self._R_ThR = self.X_RTh.rotation().inverse().matrix()
        self._p_RTh = self.X_RTh.translation()

    @property
    def triangle_count(self) -> int:
        return self._static.triangle_count + self._drill.triangle_count

    def X_R_drill(self, x_Th: np.ndarray) -> RigidTransform:
        """Pose of the AR drill when the handle is at x_Th (task frame)."""
        return self.X_RTh @ RigidTransform(np.asarray(x_Th, float))

    def cast(self, origin_R: np.ndarray, direction_R: np.ndarray,
             x_Th: np.ndarray | None = None) -> tuple[np.ndarray | None, int]:
        """First hit of the ray (room frame): (point, label id), or (None, NONE) on a miss."""
        o = np.asarray(origin_R, float)
        d = np.asarray(direction_R, float)
        d = d / np.linalg.norm(d)
        best_t, best_label = self._static.first_hit(o, d)
        # The drill frame is T_h moved by x_Th: the ray in drill coordinates.
        x = np.zeros(3) if x_Th is None else np.asarray(x_Th, float)
        t_drill, label = self._drill.first_hit(self._R_ThR @ (o - self._p_RTh) - x,
                                               self._R_ThR @ d)
        if t_drill < best_t:
            best_t, best_label = t_drill, label
        if best_label == NONE:
            return None, NONE
        return o + best_t * d, best_label

    def labels_hit(self, origin_R: np.ndarray, directions_R: np.ndarray,
                   x_Th: np.ndarray | None = None) -> np.ndarray:
        """The label id each ray (rows of ``directions_R``, any length > 0) from one origin
        first hits, ``NONE`` on a miss: :meth:`cast` for many rays in one Embree call (20 rays
        cost what two single casts do)."""
        o = np.asarray(origin_R, float)
        d = np.asarray(directions_R, float)
        d = d / np.linalg.norm(d, axis=1)[:, None]
        best_t, best_label = self._static.first_hits(np.broadcast_to(o, d.shape), d)
        x = np.zeros(3) if x_Th is None else np.asarray(x_Th, float)
        o_drill = self._R_ThR @ (o - self._p_RTh) - x
        t_drill, label = self._drill.first_hits(np.broadcast_to(o_drill, d.shape),
                                                d @ self._R_ThR.T)
        return np.where(t_drill < best_t, label, best_label)


class LabelledRayCaster:
    """First hit of a ray on a set of labelled triangle meshes (one Embree BVH)."""

    def __init__(self, meshes: list[tuple[int, trimesh.Trimesh]]):
        self.labels = np.concatenate([np.full(len(m.faces), label) for label, m in meshes])
        self.intersector = RayMeshIntersector(trimesh.util.concatenate([m for _, m in meshes]))
        self.triangles = np.array(self.intersector.mesh.triangles)
        # trimesh builds the BVH at the first ray (~80 ms): build it now, not inside a run's
        # first step, where a hardware trial's commands are already on the wire.
        self.intersector.intersects_first(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]))

    @property
    def triangle_count(self) -> int:
        return int(len(self.labels))

    def first_hit(self, o: np.ndarray, d: np.ndarray) -> tuple[float, int]:
        """(distance along the unit ray d from o, label) of the first triangle hit, front or
        back face; (inf, NONE) on a miss."""
        tri = int(self.intersector.intersects_first(o[None, :], d[None, :])[0])
        if tri < 0:
            return np.inf, NONE
        v0, v1, v2 = self.triangles[tri]
        n = np.cross(v1 - v0, v2 - v0)
        return float(n @ (v0 - o) / (n @ d)), int(self.labels[tri])

    def first_hits(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`first_hit` for the rays of rows of o and d (n x 3) in one call: distances
        (inf on a miss) and labels (``NONE``)."""
        tri = self.intersector.intersects_first(o, d)
        hit = tri >= 0
        t = np.full(len(tri), np.inf)
        labels = np.full(len(tri), NONE, dtype=self.labels.dtype)
        v0, v1, v2 = (self.triangles[tri[hit], i] for i in range(3))
        n = np.cross(v1 - v0, v2 - v0)
        t[hit] = np.sum(n * (v0 - o[hit]), axis=1) / np.sum(n * d[hit], axis=1)
        labels[hit] = self.labels[tri[hit]]
        return t, labels


def _haptic_device_mesh(config: SceneConfig, n: int) -> trimesh.Trimesh:
    """The omega.3 as a base box on the table, a column and the delta head, all behind the
    handle (+y), which reaches toward the surgeon (room frame)."""
    p = np.asarray(config.p_RH, float)
    base = _fine_box([0.25, 0.25, 0.04], [p[0], p[1] + 0.2, 0.92], n)
    column = _fine_box([0.06, 0.06, p[2] - 0.94], [p[0], p[1] + 0.25, (p[2] + 0.94) / 2], n)
    head = _fine_box([0.2, 0.12, 0.12], [p[0], p[1] + 0.16, p[2]], n)
    return trimesh.util.concatenate([base, column, head])
