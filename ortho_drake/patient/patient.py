"""The patient a scenario describes: its CT (loaded once per process), the plan checked against
it, the bone along the plan as the drill-bone force's layers, and the bone surface for the AR
scene and Meshcat.

Without a CT (``patient.ct`` empty) the bone is ``patient.layers`` and the scene draws a
stylised vertebra. With one, the density along the plan comes from the CT: every ``STEP``
along the axis from the entry point, the mean apparent density (``ct.density``, the
scenario's calibration) over the drill's cross-section (the axis and two rings, at half the
radius and at the radius), as one thin layer each, to the last bone on the axis; beyond it
the drill has broken through. Fat and air (density 0 under the calibration) get
``MIN_DENSITY``, so that the drill passes them instead of meeting a wall that cannot be cut.
A layer is named cortical when its HU is past the split between the CT's own two kinds of
bone around the plan (``cortical_split``), whatever the scanner's calibration.
"""

from __future__ import annotations

import functools
import math

import numpy as np
import trimesh

from ortho_drake.config.scenario import BoneLayer, PatientConfig
from ortho_drake.patient.ct import CtError, CtVolume, density, load_ct
from ortho_drake.patient.phantom import lumbar_phantom
from ortho_drake.patient.plan import plan_rotation
from ortho_drake.patient.plan_check import PlanError, check_plan

STEP = 0.25e-3  # m: thickness of one CT layer along the plan
MIN_DENSITY = 1e-3  # g/cm^3: what fat and air offer the drill
SPLIT_REACH = 0.012  # m: the bone around the plan whose HU histogram splits cortex from the rest


class PatientError(ValueError):
    """A CT or plan that cannot be used; the message says what and where."""


@functools.lru_cache(maxsize=4)
def _ct(source: str) -> CtVolume:
    if source == "phantom":
        return lumbar_phantom()
    try:
        return load_ct(source)
    except CtError as e:
        raise PatientError(str(e)) from None


def patient_ct(patient: PatientConfig) -> CtVolume | None:
    """The scenario's CT, or None without one."""
    return _ct(patient.ct) if patient.ct else None


def bone_layers(patient: PatientConfig, plan_length: float) -> list[BoneLayer]:
    """The bone along the plan, from the entry point: the CT's profile (checked first: the
    plan of ``plan_length`` m must stay in the volume and inside the cortex) or
    ``patient.layers``."""
    ct = patient_ct(patient)
    if ct is None:
        return list(patient.layers)
    return _ct_layers(patient.ct, tuple(patient.to_V(patient.p_VE)),
                      tuple(patient.to_V(patient.d_V)), plan_length,
                      patient.drill_radius, patient.bone_threshold, patient.density_slope,
                      patient.density_intercept)


@functools.lru_cache(maxsize=16)
def _ct_layers(source, p_VE, d_V, plan_length, radius, threshold, slope, intercept):
    ct = _ct(source)
    entry = np.asarray(p_VE, dtype=float)
    d = np.asarray(d_V, dtype=float) / np.linalg.norm(d_V)
    try:
        check_plan(ct, entry, d, plan_length, radius, threshold)
    except PlanError as e:
        raise PatientError(str(e)) from None
    # Sample as far as the volume reaches along the axis.
    s = np.arange(0.5 * STEP, 0.5, STEP)
    axis = entry[None, :] + s[:, None] * d[None, :]
    axis = axis[ct.contains(axis)]
    u, v = plan_rotation(d).matrix()[:, :2].T  # the axes across the plan
    offsets = [np.zeros(3)]
    for r, n in ((0.5 * radius, 6), (radius, 12)):
        for a in np.linspace(0.0, 2.0 * np.pi, n, endpoint=False):
            offsets.append(r * (np.cos(a) * u + np.sin(a) * v))
    points = axis[:, None, :] + np.array(offsets)[None, :, :]
    hu = ct.sample(points.reshape(-1, 3)).reshape(points.shape[:2])
    rho = density(hu, slope, intercept).mean(axis=1)
    split = cortical_split(ct, entry, entry + plan_length * d, threshold)
    cortical = hu.mean(axis=1) >= split
    bone = np.flatnonzero(hu[:, 0] >= threshold)  # on the axis (the first offset)
    last = bone[-1] + 1  # through the last bone on the axis; beyond it, broken through
    layers = []
    for i in range(last):
        name = ("cortical" if cortical[i] else
                "cancellous" if hu[i, 0] >= threshold else "soft tissue")
        layers.append(BoneLayer(name, STEP, float(max(rho[i], MIN_DENSITY))))
    return layers


def cortical_split(ct: CtVolume, entry, target, threshold: float) -> float:
    """The HU that parts cortical from cancellous bone around the plan, from the volume's own
    histogram: the bone voxels (at or above ``threshold``) within ``SPLIT_REACH`` of the
    plan's box fall into two classes by Otsu's rule (scikit-image), and the split is half-way
    between the classes' medians (the half-maximum between the two bones, as the surface is
    placed between bone and tissue)."""
    from skimage.filters import threshold_otsu  # scikit-image: only when a CT is used

    near = ct.crop(np.minimum(entry, target) - SPLIT_REACH,
                   np.maximum(entry, target) + SPLIT_REACH)
    bone = near.hu[near.hu >= threshold].astype(float)
    if bone.size < 2 or bone.min() == bone.max():
        return math.inf  # one kind of bone: none of it cortex
    t = threshold_otsu(bone)
    return 0.5 * (float(np.median(bone[bone < t])) + float(np.median(bone[bone >= t])))


@functools.lru_cache(maxsize=4)
def _surface(source: str, threshold: float) -> trimesh.Trimesh:
    from ortho_drake.patient.bone_mesh import bone_surface  # scikit-image: only when a CT is used

    try:
        return bone_surface(_ct(source), threshold, name=f"CT '{source}'")
    except CtError as e:
        raise PatientError(str(e)) from None


def surface_V(patient: PatientConfig) -> trimesh.Trimesh | None:
    """The CT's bone surface in V (m), or None without a CT. A copy: callers may move it."""
    if not patient.ct:
        return None
    return _surface(patient.ct, patient.bone_threshold).copy()
