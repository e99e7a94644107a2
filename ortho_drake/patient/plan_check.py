"""Checking a planned pilot hole against the CT: it must stay in the volume, and the drill must
stay inside the bone's outer cortex (for a pedicle hole: inside the pedicle, not through its
wall into the canal or out laterally).

The bone is where the CT's HU (trilinear) is at or above the bone threshold. At each depth
along the plan, rays perpendicular to the axis (24 directions) are marched outwards to the
first point that is not bone: the shortest is the axis's distance to the outer cortex there
(through the pedicle's wall into the canal, or out laterally), and the drill of radius r
clears the cortex by that distance minus r. The check starts at the first depth where the
drill's whole circumference is in bone (before it, the drill is still entering through the
entry cortex) and runs to the target; the smallest clearance is reported, a negative one is
a breach. Rays perpendicular to the axis do not see the entry surface, so the entry does not
count as a breach.
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np

from ortho_drake.patient.ct import CtVolume
from ortho_drake.patient.plan import plan_rotation


class PlanError(ValueError):
    """A plan the CT rules out; the message says where."""


@dc.dataclass(frozen=True)
class PlanReport:
    """The smallest clearance between the drill and the outer cortex, m, the depth along the
    plan where it is (m from the entry) and that point of the axis in V (m)."""

    clearance: float
    depth: float
    point_V: np.ndarray


def check_plan(ct: CtVolume, entry_V, direction_V, depth: float, radius: float,
               threshold: float, step: float = 0.25e-3, reach: float = 0.012) -> PlanReport:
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
            raise PlanError(f"the plan's {name} {_mm(p)} mm is outside the CT volume "
                            f"(corners {_mm(lo)} and {_mm(hi)} mm)")
    s = np.arange(0.0, depth + 0.5 * step, step)
    axis = entry[None, :] + s[:, None] * d[None, :]
    u, v = plan_rotation(d).matrix()[:, :2].T  # the axes across the plan
    angles = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    rays = np.cos(angles)[:, None] * u + np.sin(angles)[:, None] * v  # 24 x 3
    r = np.arange(0.0, reach + 0.5e-4, 1e-4)  # along each ray, m
    points = axis[:, None, None, :] + r[None, None, :, None] * rays[None, :, None, :]
    hu = ct.sample(points.reshape(-1, 3)).reshape(len(s), len(angles), len(r))
    out = hu < threshold
    # Distance to the first non-bone point along each ray (reach if none), then the nearest.
    first = np.where(out.any(axis=2), r[np.argmax(out, axis=2)], reach)
    lateral = first.min(axis=1)
    inside = np.flatnonzero(lateral >= radius)
    if inside.size == 0:
        raise PlanError(f"the drill (radius {radius * 1e3:.3g} mm) is never inside the bone "
                        f"along the plan from {_mm(entry)} mm: its axis is at most "
                        f"{lateral.max() * 1e3:.2f} mm from the bone's surface (is the entry "
                        "point on the bone and the direction into it?)")
    k = inside[0] + int(np.argmin(lateral[inside[0]:]))
    report = PlanReport(float(lateral[k] - radius), float(s[k]), axis[k])
    if report.clearance < 0.0:
        raise PlanError(
            f"the drill breaches the cortex {report.depth * 1e3:.1f} mm along the plan, at "
            f"{_mm(report.point_V)} mm in V: its axis is {lateral[k] * 1e3:.2f} mm from the "
            f"bone's surface, less than the drill's radius {radius * 1e3:.3g} mm")
    return report


def _mm(p) -> str:
    return "(" + ", ".join(f"{1e3 * v:.1f}" for v in p) + ")"
