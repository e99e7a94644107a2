"""The bone surface of a CT: threshold, marching cubes (scikit-image), placed at the cortex's
half-maximum, cleaned, in V.

The mask is the voxels at or above ``threshold`` HU; the surface is the iso-surface of the HU
at that level (``skimage.measure.marching_cubes``, Lewiner's variant), on the volume padded
with air so that bone touching the volume's edge still closes. The marching step grows until
the surface has at most ``max_faces`` triangles (each step halves the resolution per axis, a
quarter of the faces): a closed iso-surface stays closed, which a decimation of the fine
surface does not promise. Cleaning keeps the largest connected piece (a real CT's specks and
the table are not the vertebra) and orients the faces outwards.

Partial volume: a voxel on the cortex's edge holds the mean of bone and soft tissue, so a
fixed threshold well below the cortex's HU (150 HU against 1000-1800) finds the surface up to
a voxel outside the true one. ``half_maximum`` moves each vertex along the HU gradient to
where the profile across the edge falls to half-way between the local cortex and the tissue
outside, the edge of a blurred step whatever the blur and the densities (the "full width at
half maximum" rule of CT measurement).
"""

from __future__ import annotations

import numpy as np
import trimesh
from scipy.ndimage import gaussian_filter, map_coordinates
from skimage import measure

from ortho_drake.patient.ct import CtError, CtVolume

SPAN = 2.5e-3  # m: how far inside and outside the edge the profile looks for cortex and tissue
NORMAL_SIGMA = 0.75e-3  # m: the smoothing of the gradient the normals are taken from


def bone_surface(ct: CtVolume, threshold: float, max_faces: int | None = 40000,
                 name: str = "CT", largest_only: bool = True) -> trimesh.Trimesh:
    """The closed bone surface (m, in V) of ``ct`` at ``threshold`` HU, at the half-maximum;
    ``max_faces`` None: at the full resolution; ``largest_only``: the largest piece alone."""
    above = int(np.count_nonzero(ct.hu >= threshold))
    if above == 0:
        raise CtError(f"{name}: no voxel at or above the bone threshold {threshold:g} HU "
                      f"(the volume's HU range {float(ct.hu.min()):g} to "
                      f"{float(ct.hu.max()):g})")
    padded = np.pad(ct.hu, 1, constant_values=min(float(ct.hu.min()), threshold) - 1000.0)
    step = 1
    while True:
        verts, faces, _, _ = measure.marching_cubes(padded, level=threshold, step_size=step)
        if max_faces is None or len(faces) <= max_faces or step >= 8:
            break
        step *= 2
    ijk = verts - 1.0  # the padding
    mesh = trimesh.Trimesh(ijk @ ct.affine[:3, :3].T + ct.affine[:3, 3], faces)
    if largest_only:
        pieces = mesh.split(only_watertight=False)
        if len(pieces) > 1:
            mesh = max(pieces, key=lambda m: len(m.faces))
    if mesh.volume < 0.0:  # marching cubes' winding depends on the affine's handedness
        mesh.invert()
    # One smoothed gradient serves the move and the normals the surface keeps (the plan check
    # reads them: mesh.vertex_normals).
    gradient = smoothed_gradient(ct)
    mesh.vertices = half_maximum(ct, mesh.vertices, threshold, gradient)
    mesh.vertex_normals = outward_normals(ct, mesh.vertices, gradient)
    return mesh


def smoothed_gradient(ct: CtVolume) -> np.ndarray:
    """The HU's derivatives along i, j, k (3 x I x J x K, per voxel) of the volume smoothed by
    a Gaussian of ``NORMAL_SIGMA`` (scipy's derivative of Gaussian: a face oblique to thick
    slices is a staircase in the voxels, and its normals would be the steps')."""
    hu, sigma = ct.hu.astype(float), NORMAL_SIGMA / ct.spacing
    return np.stack([gaussian_filter(hu, sigma, order=tuple(np.eye(3, dtype=int)[axis]))
                     for axis in range(3)])


def outward_normals(ct: CtVolume, points, gradient: np.ndarray | None = None) -> np.ndarray:
    """Unit normals (N x 3) out of the bone at ``points`` (N x 3, m, in V): against the HU
    gradient of the smoothed volume (``smoothed_gradient``, computed if not given); zero where
    the HU is flat."""
    p = np.asarray(points, dtype=float)
    gradient = smoothed_gradient(ct) if gradient is None else gradient
    ijk = ct.to_voxel(p).T
    gradient_ijk = np.stack([map_coordinates(g, ijk, order=1, mode="nearest")
                             for g in gradient], axis=1)
    # d(HU)/d(ijk) to d(HU)/d(V): the chain rule through the voxel -> V affine.
    gradient = gradient_ijk @ np.linalg.inv(ct.affine[:3, :3])
    norm = np.linalg.norm(gradient, axis=1, keepdims=True)
    return np.divide(-gradient, norm, out=np.zeros_like(gradient), where=norm > 0.0)


def half_maximum(ct: CtVolume, points, threshold: float,
                 gradient: np.ndarray | None = None) -> np.ndarray:
    """``points`` (N x 3, m, in V, on the ``threshold`` iso-surface) each moved along its
    outward normal to where the HU falls to half-way between the highest HU within ``SPAN``
    inside and the lowest within ``SPAN`` outside; a point without bone inside (its highest HU
    below ``threshold``) or without such a crossing stays. ``gradient``: ``smoothed_gradient``'s,
    if already computed."""
    p = np.asarray(points, dtype=float)
    n = outward_normals(ct, p, gradient)
    t = np.arange(-SPAN, SPAN + 1e-9, 0.2 * float(ct.spacing.min()))
    profile = ct.sample((p[:, None, :] + t[None, :, None] * n[:, None, :]).reshape(-1, 3))
    profile = profile.reshape(len(p), len(t))
    inner = t <= 0.0
    peak_at = np.argmax(np.where(inner, profile, -np.inf), axis=1)
    peak = profile[np.arange(len(p)), peak_at]
    floor = np.min(np.where(inner, np.inf, profile), axis=1)
    half = 0.5 * (peak + floor)
    # The first sample past the peak below half, and the sample before it.
    below = (profile < half[:, None]) & (np.arange(len(t))[None, :] > peak_at[:, None])
    found = below.any(axis=1) & (peak >= threshold) & np.any(n != 0.0, axis=1)
    j = np.argmax(below, axis=1)
    i = np.maximum(j - 1, 0)
    rows = np.arange(len(p))
    high, low = profile[rows, i], profile[rows, j]
    frac = np.divide(high - half, high - low, out=np.zeros_like(half), where=high > low)
    t_edge = t[i] + frac * (t[j] - t[i])
    return p + np.where(found, t_edge, 0.0)[:, None] * n
