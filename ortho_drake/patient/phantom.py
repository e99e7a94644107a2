"""A synthetic lumbar vertebra as a CT volume, built by code so that nothing needs a download.

Frame V (RAS+, m, as a CT's): origin at the centre of the vertebral body, +x to the patient's
right, +y anterior, +z superior. The parts, with dimensions of a mid-lumbar (L3) vertebra:

- vertebral body: an elliptic cylinder 48 mm wide, 34 mm deep, 27 mm high (Panjabi et al.
  1992, "Human lumbar vertebrae: quantitative three-dimensional anatomy", Spine 17(3): L3
  upper endplate width about 48 mm, depth about 34 mm, posterior body height about 27 mm);
- spinal canal behind it: 23 mm wide, 17 mm deep (Panjabi 1992: L3 canal width about 23 mm,
  depth about 17 mm);
- pedicles: elliptic cylinders 9 mm wide and 15 mm high, their axes converging 12 deg towards
  the midline anteriorly (Zindrick et al. 1987, "Analysis of the morphometric characteristics
  of the thoracic and lumbar pedicles", Spine 12(2): L3 pedicle width about 9 mm, height
  about 15 mm, transverse angle about 12 deg);
- laminae joining them behind the canal (6.5 mm thick), a spinous process 28 mm long, 6 mm
  wide, 16 mm high, and transverse processes reaching 42 mm from the midline, 10 mm high;
- a cortical shell of 1 mm (the pedicle cortex is 0.6-1.6 mm thick; the body's shell is
  thinner in reality, 0.4-0.5 mm, which a 0.5 mm voxel cannot resolve) around cancellous
  bone, and soft tissue around it all; the canal holds soft tissue too.

HU: cortical 480, cancellous 240, soft tissue 40, then a Gaussian blur of 0.6 voxel for the
scanner's point spread. The bone's HU are density-equivalent, not what a scanner shows of real
bone (about 1500 and 200): under the default calibration (``ct.density``, 1e-3 g/cm^3 per HU)
they are the densities of the paper's synthetic vertebra, 30 and 15 pcf polyurethane foam
(0.48 and 0.24 g/cm^3, ASTM F1839), so drilling the phantom meets the forces the drill-bone
law was set for. The default plan goes down the left pedicle's axis: entry where the axis
leaves the bone posteriorly, target 30 mm in.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import distance_transform_edt, gaussian_filter

from ortho_drake.patient.ct import CtVolume

MM = 1e-3
BODY_HALF = (24.0, 17.0, 13.5)  # x, y, z half-extents of the body, mm
CANAL_HALF = (11.5, 8.5)  # x, y, mm
CANAL_CENTRE_Y = -(17.0 + 8.5)  # behind the body's posterior wall, mm
PEDICLE_HALF = (4.5, 7.5)  # width (in the axial plane), height (z), mm
PEDICLE_ANGLE = math.radians(12.0)  # axis converging medially towards anterior
PEDICLE_MID = (16.0, -28.0)  # |x|, y of the pedicle's isthmus (its narrowest point), mm
LAMINA_Y = (-40.5, -34.0)  # mm
SPINOUS = dict(half_x=3.0, y=(-68.5, -40.5), half_z=8.0)
TRANSVERSE = dict(x=(18.0, 42.0), y=(-39.0, -32.0), half_z=5.0)  # behind the isthmus
CORTEX = 1.0  # mm
HU_CORTICAL, HU_CANCELLOUS, HU_SOFT = 480.0, 240.0, 40.0
EXTENT = ((-48.0, 48.0), (-72.0, 22.0), (-18.0, 18.0))  # the volume, mm


def pedicle_axis(side: float) -> tuple[np.ndarray, np.ndarray]:
    """A point (the isthmus) and the unit direction (posterior to anterior) of a pedicle's
    axis in V, m; side -1 left, +1 right."""
    d = np.array([-side * math.sin(PEDICLE_ANGLE), math.cos(PEDICLE_ANGLE), 0.0])
    return np.array([side * PEDICLE_MID[0], PEDICLE_MID[1], 0.0]) * MM, d


def _pedicle(x, y, z, side: float) -> np.ndarray:
    p, d = pedicle_axis(side)
    rel = np.stack([x - p[0] / MM, y - p[1] / MM], axis=-1)
    along = rel @ d[:2]
    across = rel @ np.array([d[1], -d[0]])
    inside = (across / PEDICLE_HALF[0]) ** 2 + (z / PEDICLE_HALF[1]) ** 2 <= 1.0
    return inside & (along > -14.0) & (along < 18.0)  # from the lamina into the body


def bone_mask(x, y, z) -> np.ndarray:
    """Whether points (mm, arrays of one shape) are bone."""
    body = ((x / BODY_HALF[0]) ** 2 + (y / BODY_HALF[1]) ** 2 <= 1.0) & (abs(z) <= BODY_HALF[2])
    lamina = (abs(x) <= PEDICLE_MID[0] + 2.0) & (y >= LAMINA_Y[0]) & (y <= LAMINA_Y[1]) & (
        abs(z) <= 9.0)
    spinous = (abs(x) <= SPINOUS["half_x"]) & (y >= SPINOUS["y"][0]) & (
        y <= SPINOUS["y"][1]) & (abs(z) <= SPINOUS["half_z"])
    transverse = (abs(x) >= TRANSVERSE["x"][0]) & (abs(x) <= TRANSVERSE["x"][1]) & (
        y >= TRANSVERSE["y"][0]) & (y <= TRANSVERSE["y"][1]) & (abs(z) <= TRANSVERSE["half_z"])
    canal = ((x / CANAL_HALF[0]) ** 2 + ((y - CANAL_CENTRE_Y) / CANAL_HALF[1]) ** 2 <= 1.0)
    bone = body | lamina | spinous | transverse | _pedicle(x, y, z, -1.0) | _pedicle(
        x, y, z, 1.0)
    return bone & ~canal


def lumbar_phantom(voxel: float = 0.5e-3) -> CtVolume:
    """The phantom CT (see the module docstring) on a grid of ``voxel`` m."""
    h = voxel / MM
    axes = [np.arange(lo, hi + 0.5 * h, h) for lo, hi in EXTENT]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    bone = bone_mask(x, y, z)
    depth = distance_transform_edt(bone, sampling=h)  # mm to the nearest non-bone voxel
    hu = np.full(bone.shape, HU_SOFT, dtype=np.float32)
    hu[bone] = HU_CANCELLOUS
    hu[bone & (depth <= CORTEX)] = HU_CORTICAL
    hu = gaussian_filter(hu, 0.6).astype(np.float32)
    affine = np.diag([voxel, voxel, voxel, 1.0])
    affine[:3, 3] = [a[0] * MM for a in axes]
    return CtVolume(hu, affine)


def default_plan(depth: float = 0.03) -> tuple[np.ndarray, np.ndarray]:
    """Entry point (m, in V) and unit direction of the plan down the left pedicle: the axis
    from where it leaves the bone posteriorly, ``depth`` m into it."""
    p, d = pedicle_axis(-1.0)
    s = np.arange(0.0, 40.0, 0.01)  # mm back along the axis from the isthmus
    back = p[None, :] / MM - s[:, None] * d[None, :]
    inside = bone_mask(back[:, 0], back[:, 1], back[:, 2])
    entry = back[np.argmax(~inside)] * MM  # the first point out of the bone
    return entry, d
