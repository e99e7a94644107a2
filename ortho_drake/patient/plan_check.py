"""Checking a planned pilot hole against the CT: it must stay in the volume, and the drill must
stay inside the bone's outer cortex (for a pedicle hole: inside the pedicle, not through its
wall into the canal or out laterally).

The bone's surface near the plan is the CT's iso-surface at the bone threshold, each vertex
moved to the local half-maximum of the cortex's edge (``bone_mesh.half_maximum``: partial
volume puts a fixed threshold outside the true cortex). The drill is the cylinder of radius r
around the plan from the entry to the target. Its clearance is the smallest distance from that
cylinder to the bone's wall, each surface point's distance measured in 3-D (so a wall that
the plan meets at an angle counts with its true distance, not along a ray across the axis).

Not walls are the faces the drill crosses: a face is a part of the surface whose normal is
within 50 deg of the plan's axis (``FACE_COS``: it faces along the drill, not beside it), and
the faces excluded are the connected pieces the drill's footprint (the cylinder of radius r
along the axis) meets, facing back where the drill comes in (the entry face, at entry angles
up to about 45 deg) or facing forward only beyond the target (the far face the drill would
cross next), with ``RIM`` around them (where such a face meets a wall the scan rounds the
corner inwards). The rest of the surface is wall; a wall inside the drill's cylinder is a
breach, reported at the depth where the drill's edge first leaves the bone and at the depth
where its axis does (which, for a wall the plan meets at an angle theta, is about
r / tan(theta) deeper).
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ortho_drake.patient.bone_mesh import NORMAL_SIGMA, bone_surface
from ortho_drake.patient.ct import CtError, CtVolume

# A surface whose normal is within 50 deg of the plan's axis faces along the drill: a face it
# crosses, not a wall beside it. Measured on a block scanned in 0.5 x 0.5 x 1.25 mm voxels
# (tests/test_plan_check_geometry.py): a face at 40 deg to the plan has normals 37-46 deg from
# its axis, a wall along it 0-20 deg from square to it.
FACE_COS = math.cos(math.radians(50.0))
RIM = 2.0 * NORMAL_SIGMA  # m


class PlanError(ValueError):
    """A plan the CT rules out; the message says where."""


@dc.dataclass(frozen=True)
class PlanReport:
    """The smallest clearance between the drill and the bone's wall, m, the depth along the
    plan where it is (m from the entry) and that point of the axis in V (m)."""

    clearance: float
    depth: float
    point_V: np.ndarray


def check_plan(ct: CtVolume, entry_V, direction_V, depth: float, radius: float,
               threshold: float, reach: float = 0.012) -> PlanReport:
    """The clearance report of the plan from ``entry_V`` along ``direction_V`` for ``depth``
    m with a drill of ``radius`` m; PlanError if it leaves the volume, never gets the drill
    into bone, or breaches the cortex. Clearances beyond ``reach`` m count as ``reach``."""
    entry = np.asarray(entry_V, dtype=float)
    d = np.asarray(direction_V, dtype=float)
    d = d / np.linalg.norm(d)
    target = entry + depth * d
    for name, p in (("entry point", entry), ("target point", target)):
        if not ct.contains(p[None, :])[0]:
            lo = ct.affine[:3, 3]
            hi = ct.affine[:3, :3] @ (np.array(ct.hu.shape) - 1.0) + lo
            raise PlanError(f"the plan's {name} {_mm(p)} mm in V is outside the CT volume "
                            f"(corners {_mm(lo)} and {_mm(hi)} mm)")
    # The bone along the axis: the drill must get into it.
    s = np.arange(0.0, depth + 0.5 * ct.spacing.min(), 0.5 * ct.spacing.min())
    if not np.any(ct.sample(entry + s[:, None] * d) >= threshold):
        raise PlanError(f"the drill's axis is never inside the bone along the plan from "
                        f"{_mm(entry)} mm for {depth * 1e3:.1f} mm (is the entry point on the "
                        "bone and the direction into it?)")
    mesh = _surface_near(ct, entry, target, reach, threshold)
    if mesh is None:  # no bone surface within reach of the drill
        return PlanReport(reach, 0.0, entry.copy())
    p = mesh.vertices - entry
    a = p @ d
    rho = np.linalg.norm(p - a[:, None] * d, axis=1)
    n_d = mesh.vertex_normals @ d  # bone_surface's, out of the bone
    footprint = rho <= radius
    crossed = (_crossed(mesh, n_d <= -FACE_COS, footprint, footprint & (a <= depth))
               | _crossed(mesh, n_d >= FACE_COS, footprint, footprint & (a <= depth),
                          beyond=True))
    # The edge where a crossed face meets a wall is a blurred corner, rounded inwards by the
    # scan: the wall counts from RIM away from the face.
    wall = ~crossed
    if crossed.any():
        wall &= cKDTree(mesh.vertices[crossed]).query(mesh.vertices)[0] > RIM
    # Distance from each wall point to the drill's cylinder (negative: inside it).
    beyond = np.where(a < 0.0, -a, np.maximum(a - depth, 0.0))
    distance = np.where(beyond > 0.0, np.hypot(np.maximum(rho - radius, 0.0), beyond),
                        rho - radius)
    distance = np.where(wall, distance, np.inf)
    k = int(np.argmin(distance))
    if not np.isfinite(distance[k]) or distance[k] >= reach:
        return PlanReport(reach, 0.0, entry.copy())
    along = float(np.clip(a[k], 0.0, depth))
    report = PlanReport(float(distance[k]), along, entry + along * d)
    if report.clearance < 0.0:
        inside = wall & (distance < 0.0)
        edge = float(a[inside].min())
        axis = _axis_leaves(mesh, wall, entry, d, depth)
        raise PlanError(
            f"the drill breaches the cortex: its edge leaves the bone {edge * 1e3:.1f} mm along "
            "the plan, " + (f"its axis {axis * 1e3:.1f} mm" if axis is not None else
                            "its axis stays in the bone to the target")
            + f"; the wall comes {-report.clearance * 1e3:.2f} mm into the drill's radius "
            f"{radius * 1e3:.3g} mm at {_mm(report.point_V)} mm in V "
            f"({report.depth * 1e3:.1f} mm along the plan)")
    return report


def _surface_near(ct: CtVolume, entry, target, reach: float,
                  threshold: float) -> trimesh.Trimesh | None:
    """The bone surface (half-maximum, in V, with its outward normals) within the plan's box
    grown by ``reach``; None without bone there."""
    margin = reach + 2.0 * ct.spacing.max()
    near = ct.crop(np.minimum(entry, target) - margin, np.maximum(entry, target) + margin)
    try:
        return bone_surface(near, threshold, max_faces=None, largest_only=False)
    except CtError:  # no bone in the box
        return None


def _crossed(mesh: trimesh.Trimesh, face: np.ndarray, footprint: np.ndarray,
             drilled: np.ndarray, beyond: bool = False) -> np.ndarray:
    """The vertices of the connected pieces of ``face`` vertices that the drill's ``footprint``
    meets: where it is ``drilled``, or (``beyond``) only beyond it (a face crossed inside the
    drilled length, going out, is a breach, not the target's face)."""
    edges = mesh.edges_unique
    keep = face[edges[:, 0]] & face[edges[:, 1]]
    labels = trimesh.graph.connected_component_labels(edges[keep], node_count=len(face))
    met, inside = np.unique(labels[face & footprint]), np.unique(labels[face & drilled])
    pieces = np.setdiff1d(met, inside) if beyond else inside
    return face & np.isin(labels, pieces)


def _axis_leaves(mesh: trimesh.Trimesh, wall: np.ndarray, entry, d, depth: float):
    """The depth (m) where the plan's axis first crosses a wall triangle before the target,
    or None."""
    hits, _, triangles = mesh.ray.intersects_location([entry], [d], multiple_hits=True)
    along = (hits - entry) @ d
    crossing = wall[mesh.faces[triangles]].all(axis=1) & (along > 0.0) & (along <= depth)
    return float(along[crossing].min()) if crossing.any() else None


def _mm(p) -> str:
    return "(" + ", ".join(f"{1e3 * v:.1f}" for v in p) + ")"
