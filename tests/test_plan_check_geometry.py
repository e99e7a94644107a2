"""The plan check and the bone surface on a CT block whose answer is known: a cortical-shelled
cylinder of bone on an oblique axis, cut by an oblique face at its top, scanned at 0.5 x 0.5 x
1.25 mm with partial volume (each voxel the mean of 27 points inside it)."""

import math
import re

import numpy as np
import pytest

from ortho_drake.config.scenario import PatientConfig
from ortho_drake.patient.bone_mesh import bone_surface
from ortho_drake.patient.ct import CtVolume, write_nifti
from ortho_drake.patient.patient import bone_layers
from ortho_drake.patient.plan_check import PlanError, check_plan

SPACING = np.array([0.5e-3, 0.5e-3, 1.25e-3])
R, LENGTH, CORTEX = 7e-3, 40e-3, 1.5e-3  # m: the cylinder's radius and axial length, the shell
HU = {"cortical": 1500.0, "cancellous": 300.0, "tissue": 20.0}
RADIUS, THRESHOLD = 1.25e-3, 150.0
AXIS = np.array([0.3, -0.2, 0.93]) / np.linalg.norm([0.3, -0.2, 0.93])  # the bone's, in V
TOP = np.array([0.004, -0.003, 0.010])  # m, in V: the top face's point on the axis


def _rotated(v, about, degrees):
    """``v`` turned by ``degrees`` about the unit vector ``about`` (Rodrigues)."""
    k, a = about / np.linalg.norm(about), math.radians(degrees)
    return v * math.cos(a) + np.cross(k, v) * math.sin(a) + k * (k @ v) * (1 - math.cos(a))


ACROSS = np.cross(AXIS, [1.0, 0.0, 0.0])
ACROSS /= np.linalg.norm(ACROSS)  # a direction across the bone's axis


def inside_depth(p, top_normal):
    """Each point's distance inside the bone (negative outside): the cylinder, below the top
    face (through TOP, outward normal ``top_normal``), above the bottom (LENGTH down the axis).
    A convex body: the depth inside is the smallest of the three."""
    q = p - TOP
    a = q @ AXIS
    radial = np.linalg.norm(q - a[:, None] * AXIS, axis=1)
    return np.minimum.reduce([R - radial, -(q @ top_normal), LENGTH + a])


def block(top_degrees: float) -> CtVolume:
    """The scanned block, its top face tilted ``top_degrees`` from square to the axis."""
    top_normal = _rotated(AXIS, ACROSS, top_degrees)
    ends = np.array([TOP, TOP - LENGTH * AXIS])
    lo, hi = ends.min(axis=0) - 0.012, ends.max(axis=0) + 0.012
    shape = np.ceil((hi - lo) / SPACING).astype(int) + 1
    ijk = np.stack(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), -1)
    centres = lo + ijk.reshape(-1, 3) * SPACING
    hu = np.zeros(len(centres))
    offsets = (np.arange(3) - 1.0) / 3.0
    for o in np.stack(np.meshgrid(offsets, offsets, offsets, indexing="ij"), -1).reshape(-1, 3):
        depth = inside_depth(centres + o * SPACING, top_normal)
        hu += np.where(depth < 0.0, HU["tissue"],
                       np.where(depth < CORTEX, HU["cortical"], HU["cancellous"]))
    affine = np.eye(4)
    affine[:3, :3], affine[:3, 3] = np.diag(SPACING), lo
    return CtVolume((hu / 27.0).reshape(shape).astype(np.float32), affine)


@pytest.fixture(scope="module")
def blocks():
    return {degrees: block(degrees) for degrees in (0.0, 10.0, 20.0, 40.0)}


def _entry(top_degrees, offset):
    """The plan's entry on the top face, ``offset`` m from the bone's axis along ACROSS, and
    its direction (the bone's axis, into the bone)."""
    top_normal = _rotated(AXIS, ACROSS, top_degrees)
    start = TOP + offset * ACROSS
    along = -((start - TOP) @ top_normal) / (-AXIS @ top_normal)  # to the face along -AXIS
    return start - along * AXIS, -AXIS


@pytest.mark.parametrize("degrees", [0.0, 10.0, 20.0, 40.0])
def test_an_oblique_entry_face_is_not_the_clearance_the_side_wall_is(blocks, degrees):
    """A plan along the bone's axis, 1 mm off it, entering through a face tilted 0-40 deg: the
    clearance is to the side wall, R - 1 mm - r, at any tilt, within half a voxel (0.25 mm)."""
    entry, d = _entry(degrees, 1e-3)
    report = check_plan(blocks[degrees], entry, d, 0.02, RADIUS, THRESHOLD)
    assert report.clearance == pytest.approx(R - 1e-3 - RADIUS, abs=0.25e-3)


@pytest.mark.parametrize("degrees", [10.0, 20.0])
def test_a_plan_tilted_in_the_bone_keeps_its_true_3d_clearance(blocks, degrees):
    """A plan from the square top face's centre tilted ``degrees`` from the bone's axis: the
    drill's nearest point to the wall is its tip's edge, R - depth sin - r cos away."""
    depth = 0.015
    d = -_rotated(AXIS, ACROSS, degrees)
    report = check_plan(blocks[0.0], TOP, d, depth, RADIUS, THRESHOLD)
    a = math.radians(degrees)
    expected = R - depth * math.sin(a) - RADIUS * math.cos(a)
    assert report.clearance == pytest.approx(expected, abs=0.25e-3)
    assert report.depth == pytest.approx(depth, abs=1e-3)


def test_a_breach_says_where_the_edge_leaves_the_bone_and_where_the_axis_does(blocks):
    """Tilted 40 deg, the drill's edge meets the wall at (R - r cos) / sin along the plan, its
    axis r / tan later at R / sin."""
    a = math.radians(40.0)
    d = -_rotated(AXIS, ACROSS, 40.0)
    with pytest.raises(PlanError) as e:
        check_plan(blocks[0.0], TOP, d, 0.015, RADIUS, THRESHOLD)
    found = re.search(r"its edge leaves the bone (\d+\.\d) mm along the plan, its axis "
                      r"(\d+\.\d) mm", str(e.value))
    assert found, str(e.value)
    edge, axis = (float(x) * 1e-3 for x in found.groups())
    assert edge == pytest.approx((R - RADIUS * math.cos(a)) / math.sin(a), abs=0.5e-3)
    assert axis == pytest.approx(R / math.sin(a), abs=0.5e-3)


def test_the_surface_is_at_the_true_cortex_despite_partial_volume(blocks):
    """The half-maximum surface: within 0.1 mm of the true one on average, the enclosed volume
    within 3 %."""
    mesh = bone_surface(blocks[20.0], THRESHOLD)
    top_normal = _rotated(AXIS, ACROSS, 20.0)
    offset = -inside_depth(mesh.vertices, top_normal)  # > 0: outside the true surface
    assert abs(np.mean(offset)) < 0.1e-3
    assert mesh.volume == pytest.approx(math.pi * R**2 * LENGTH, rel=0.03)


def test_the_cortex_along_the_plan_is_as_thick_as_built(blocks, tmp_path):
    """The layers the drill meets: the entry cortex (1.5 mm built) named cortical within half a
    voxel, from the volume's own split between cancellous and cortical HU."""
    path = write_nifti(blocks[0.0], tmp_path / "block.nii.gz")
    entry, d = _entry(0.0, 1e-3)
    patient = PatientConfig(ct=str(path), p_VE=[float(v) for v in entry],
                            d_V=[float(v) for v in d])
    names = [layer.name for layer in bone_layers(patient, 0.02)]
    first = names.index("cortical")
    run = next(i for i in range(first, len(names)) if names[i] != "cortical") - first
    assert run * 0.25e-3 == pytest.approx(CORTEX, abs=0.25e-3)
    assert names.count("cortical") * 0.25e-3 == pytest.approx(2 * CORTEX, abs=0.5e-3)
