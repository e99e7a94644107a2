"""The bone surface of a CT: threshold, marching cubes (scikit-image), cleaned, in V.

The mask is the voxels at or above ``threshold`` HU; the surface is the iso-surface of the HU
at that level (``skimage.measure.marching_cubes``, Lewiner's variant), on the volume padded
with air so that bone touching the volume's edge still closes. The marching step grows until
the surface has at most ``max_faces`` triangles (each step halves the resolution per axis, a
quarter of the faces): a closed iso-surface stays closed, which a decimation of the fine
surface does not promise. Cleaning keeps the largest connected piece (a real CT's specks and
the table are not the vertebra) and orients the faces outwards.
"""

from __future__ import annotations

import numpy as np
import trimesh
from skimage import measure

from ortho_drake.patient.ct import CtError, CtVolume


def bone_surface(ct: CtVolume, threshold: float, max_faces: int = 40000,
                 name: str = "CT") -> trimesh.Trimesh:
    """The closed bone surface (m, in V) of ``ct`` at ``threshold`` HU."""
    above = int(np.count_nonzero(ct.hu >= threshold))
    if above == 0:
        raise CtError(f"{name}: no voxel at or above the bone threshold {threshold:g} HU "
                      f"(the volume's HU range {float(ct.hu.min()):g} to "
                      f"{float(ct.hu.max()):g})")
    padded = np.pad(ct.hu, 1, constant_values=min(float(ct.hu.min()), threshold) - 1000.0)
    step = 1
    while True:
        verts, faces, _, _ = measure.marching_cubes(padded, level=threshold, step_size=step)
        if len(faces) <= max_faces or step >= 8:
            break
        step *= 2
    ijk = verts - 1.0  # the padding
    mesh = trimesh.Trimesh(ijk @ ct.affine[:3, :3].T + ct.affine[:3, 3], faces)
    pieces = mesh.split(only_watertight=False)
    if len(pieces) > 1:
        mesh = max(pieces, key=lambda m: len(m.faces))
    if mesh.volume < 0.0:  # marching cubes' winding depends on the affine's handedness
        mesh.invert()
    return mesh
