"""Paired-point rigid registration of the vertebra (CT) frame V to the robot base W.

A real setup measures fiducials (screws, beads) in the CT and, with a tracked pointer or the
robot's own tool, in the room; the rigid transform X_WV that best maps the first onto the
second in the least-squares sense (Arun, Huang & Blostein 1987) is what the affine map and
the task frame need. The rotation comes from ``scipy.spatial.transform.Rotation.align_vectors``
(the Kabsch solution) on the centred points, the translation from the centroids.
Fiducial registration error (FRE): the RMS distance between the measured points and the
mapped CT points (Fitzpatrick, West & Maurer 1998).
"""

from __future__ import annotations

import dataclasses as dc

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from scipy.spatial.transform import Rotation


class RegistrationError(ValueError):
    """Fiducials that cannot determine a rigid transform; the message says which and why."""


@dc.dataclass(frozen=True)
class Registration:
    """X_WV, the fiducial registration error (m) and each fiducial's residual (m)."""

    X_WV: RigidTransform
    fre: float
    residuals: np.ndarray


def register_fiducials(p_V, p_W, collinear_tolerance: float = 1e-3,
                       names: tuple[str, str] = ("fiducials_V", "fiducials_W")) -> Registration:
    """The least-squares rigid X_WV with p_W ~ X_WV p_V for paired fiducials (N x 3 each, m,
    N >= 3, not collinear: the smallest spread across the points' best line must exceed
    ``collinear_tolerance`` m). ``names``: what the errors call the two sets."""
    a = np.asarray(p_V, dtype=float)
    b = np.asarray(p_W, dtype=float)
    name_a, name_b = names
    for name, p in ((name_a, a), (name_b, b)):
        if p.ndim != 2 or p.shape[1] != 3:
            raise RegistrationError(f"{name}: expected N x 3 points, got shape {p.shape}")
        if not np.all(np.isfinite(p)):
            raise RegistrationError(f"{name}: point {int(np.argwhere(~np.isfinite(p))[0, 0])} "
                                    "is not finite")
    if len(a) != len(b):
        raise RegistrationError(f"{name_a} has {len(a)} points, {name_b} {len(b)}: "
                                "they must be paired")
    if len(a) < 3:
        raise RegistrationError(f"{len(a)} fiducials: a rigid registration needs at least 3 "
                                "that are not on one line")
    centred = a - a.mean(axis=0)
    spread = np.linalg.svd(centred, compute_uv=False)[1] / np.sqrt(len(a))
    if spread < collinear_tolerance:
        raise RegistrationError(
            f"{name_a} are collinear: they spread {spread * 1e3:.2f} mm off their best line "
            f"(at least {collinear_tolerance * 1e3:.2f} mm needed; the rotation about that "
            "line would be undetermined)")
    rotation, _ = Rotation.align_vectors(b - b.mean(axis=0), centred)
    R = rotation.as_matrix()
    p = b.mean(axis=0) - R @ a.mean(axis=0)
    residuals = np.linalg.norm(a @ R.T + p - b, axis=1)
    return Registration(RigidTransform(RotationMatrix(R), p),
                        float(np.sqrt(np.mean(residuals ** 2))), residuals)
