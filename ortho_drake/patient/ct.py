"""CT volumes: loading (NIfTI with nibabel, a DICOM series with pydicom), Hounsfield units to
apparent bone density, and sampling the volume at points of the vertebra frame V.

V is the scanner's patient frame in metres, RAS+ as NIfTI uses it (+x towards the patient's
right, +y anterior, +z superior). DICOM positions are LPS (+x left, +y posterior); a DICOM
series is converted to RAS (x and y negated) so that every volume is in the one frame.
``CtVolume.affine`` maps voxel indices (i, j, k) to V in metres.

HU -> apparent density (g/cm^3): a linear calibration rho = slope * HU + intercept, zero where
that is negative (no bone); QCT calibrates exactly so, with a phantom of known density scanned
beside the patient. The default (1e-3 g/cm^3 per HU, 0) puts dense cortical bone at about
1.8 g/cm^3 at 1800 HU and vertebral cancellous bone at 0.1-0.3 g/cm^3 at 100-300 HU.
"""

from __future__ import annotations

import dataclasses as dc
import math
import zlib
from pathlib import Path

import numpy as np
from scipy.ndimage import map_coordinates


class CtError(ValueError):
    """A CT file or volume that cannot be used; the message names the file and the problem."""


@dc.dataclass(frozen=True, eq=False)
class CtVolume:
    """Hounsfield units on a voxel grid (I x J x K) and the voxel -> V affine (4 x 4, m)."""

    hu: np.ndarray
    affine: np.ndarray

    @property
    def spacing(self) -> np.ndarray:
        """Voxel edge lengths along i, j, k, m."""
        return np.linalg.norm(self.affine[:3, :3], axis=0)

    def to_voxel(self, p_V) -> np.ndarray:
        """Continuous voxel indices (N x 3) of points in V (N x 3, m)."""
        p = np.atleast_2d(np.asarray(p_V, dtype=float))
        inv = np.linalg.inv(self.affine)
        return p @ inv[:3, :3].T + inv[:3, 3]

    def contains(self, p_V) -> np.ndarray:
        """Whether each point (N x 3, m) lies inside the volume's voxel grid."""
        ijk = self.to_voxel(p_V)
        return np.all((ijk >= 0.0) & (ijk <= np.array(self.hu.shape) - 1.0), axis=1)

    def crop(self, lo_V, hi_V) -> CtVolume:
        """The part of the volume (whole voxels) covering the box from ``lo_V`` to ``hi_V``
        (m, in V), clipped to the volume."""
        corners = np.array([[x, y, z] for x in (lo_V[0], hi_V[0]) for y in (lo_V[1], hi_V[1])
                            for z in (lo_V[2], hi_V[2])], dtype=float)
        ijk = self.to_voxel(corners)
        start = np.clip(np.floor(ijk.min(axis=0)).astype(int), 0, np.array(self.hu.shape) - 1)
        stop = np.clip(np.ceil(ijk.max(axis=0)).astype(int) + 1, 1, self.hu.shape)
        affine = self.affine.copy()
        affine[:3, 3] = self.affine[:3, :3] @ start + self.affine[:3, 3]
        return CtVolume(self.hu[start[0]:stop[0], start[1]:stop[1], start[2]:stop[2]], affine)

    def sample(self, p_V) -> np.ndarray:
        """HU at points of V (N x 3, m), trilinear; outside the volume -1000 (air)."""
        return map_coordinates(self.hu, self.to_voxel(p_V).T, order=1, mode="constant",
                               cval=-1000.0)


def density(hu, slope: float = 1e-3, intercept: float = 0.0) -> np.ndarray:
    """Apparent bone density, g/cm^3, of Hounsfield units: slope * HU + intercept, >= 0."""
    return np.maximum(slope * np.asarray(hu, dtype=float) + intercept, 0.0)


def load_ct(path) -> CtVolume:
    """A CT from a NIfTI file (.nii, .nii.gz) or a folder holding one DICOM series."""
    path = Path(path)
    if path.is_dir():
        return _load_dicom(path)
    if not path.exists():
        raise CtError(f"CT '{path}': no such file or folder")
    import nibabel  # lazy, as pydicom below: loaded only when a CT is used

    try:
        image = nibabel.load(str(path))
    except Exception as e:  # nibabel raises several types for files it cannot read
        raise CtError(f"CT '{path}': not a NIfTI file nibabel can read ({e})") from e
    zooms = _stored_voxel_sizes(path, image)
    if not np.all(np.isfinite(zooms)) or np.any(zooms <= 0.0):
        raise CtError(f"CT '{path}': its voxel sizes (pixdim) are {zooms.tolist()} mm: each "
                      "must be a finite number > 0")
    try:
        data = np.asanyarray(image.dataobj)
    except (EOFError, OSError, ValueError, zlib.error) as e:
        raise CtError(f"CT '{path}': its voxels cannot be read, the file is truncated or "
                      f"damaged ({type(e).__name__}: {str(e).splitlines()[0]})") from None
    if data.ndim == 4 and data.shape[3] == 1:
        data = data[..., 0]
    if data.ndim != 3:
        raise CtError(f"CT '{path}': a 3-D volume is needed, the file holds shape "
                      f"{data.shape}")
    return _checked(path, np.asarray(data, dtype=np.float32), _mm_to_m(image.affine))


def _stored_voxel_sizes(path: Path, image) -> np.ndarray:
    """The voxel sizes as the file stores them (pixdim 1-3): nibabel's header replaces a zero
    with 1 mm on loading, which would make a broken file a plausible one."""
    from nibabel.openers import ImageOpener

    try:
        with ImageOpener(str(path)) as f:
            raw = type(image.header).from_fileobj(f, check=False)
        return np.asarray(raw["pixdim"][1:4], dtype=float)
    except Exception:  # not a header nibabel reads raw (another format): its own sizes
        return np.asarray(image.header.get_zooms()[:3], dtype=float)


def write_nifti(ct: CtVolume, path) -> Path:
    """Writes the volume as NIfTI (int16 HU, the affine in mm); returns the path."""
    import nibabel  # lazy, as pydicom below: loaded only when a CT is used

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    affine = ct.affine.copy()
    affine[:3, :] *= 1e3
    image = nibabel.Nifti1Image(np.round(ct.hu).astype(np.int16), affine)
    image.header.set_xyzt_units("mm")
    nibabel.save(image, str(path))
    return path


def _mm_to_m(affine_mm: np.ndarray) -> np.ndarray:
    affine = np.array(affine_mm, dtype=float)
    affine[:3, :] *= 1e-3
    return affine


def _checked(path: Path, hu: np.ndarray, affine: np.ndarray) -> CtVolume:
    if min(hu.shape) < 2:
        raise CtError(f"CT '{path}': shape {hu.shape} has fewer than 2 voxels along an axis")
    if not np.all(np.isfinite(affine)) or abs(np.linalg.det(affine[:3, :3])) < 1e-15:
        det = np.linalg.det(affine[:3, :3]) if np.all(np.isfinite(affine)) else math.nan
        raise CtError(f"CT '{path}': its affine (voxel to patient) is singular or not finite "
                      f"(determinant {det:.3g}): the file's qform/sform is not a scan's")
    if not np.all(np.isfinite(hu)):
        raise CtError(f"CT '{path}': {int(np.sum(~np.isfinite(hu)))} voxels are not finite")
    return CtVolume(hu, affine)


def _pixels(ds) -> np.ndarray:
    """A slice's pixels; CtError naming the file and its transfer syntax if they cannot be
    decoded (cut short, or compressed with no decoder installed)."""
    try:
        return ds.pixel_array.astype(np.float32)
    except Exception as e:  # pydicom's pixel handlers raise several types
        syntax = getattr(getattr(ds, "file_meta", None), "TransferSyntaxUID", None)
        name = getattr(syntax, "name", str(syntax))
        raise CtError(f"DICOM '{ds.filename}': its pixels cannot be decoded (transfer "
                      f"syntax {name}: {str(e).splitlines()[0]})") from None


def _load_dicom(folder: Path) -> CtVolume:
    import pydicom  # only when a DICOM series is loaded

    slices = []
    for f in sorted(folder.iterdir()):
        if not f.is_file():
            continue
        try:
            ds = pydicom.dcmread(str(f))
        except pydicom.errors.InvalidDicomError:
            continue  # not DICOM (a README, a thumbnail): skipped
        if "PixelData" in ds and "ImagePositionPatient" in ds:
            slices.append(ds)
    if not slices:
        raise CtError(f"CT folder '{folder}': no DICOM image slices in it")
    series = {str(s.get("SeriesInstanceUID", "")) for s in slices}
    if len(series) > 1:
        raise CtError(f"CT folder '{folder}': {len(series)} DICOM series in one folder; "
                      "give the folder of one")
    if len(slices) < 2:
        raise CtError(f"CT folder '{folder}': 1 slice; a 3-D volume needs at least 2")
    row, col = (np.array(v, dtype=float) for v in (
        slices[0].ImageOrientationPatient[:3], slices[0].ImageOrientationPatient[3:]))
    normal = np.cross(row, col)
    slices.sort(key=lambda s: float(np.dot(normal, np.array(s.ImagePositionPatient, float))))
    positions = np.array([np.array(s.ImagePositionPatient, dtype=float) for s in slices])
    steps = np.diff(positions @ normal)
    if np.any(steps <= 0.0) or np.ptp(steps) > 1e-3 * np.mean(steps) + 1e-6:
        raise CtError(f"CT folder '{folder}': slices are not evenly spaced (spacings "
                      f"{np.round(steps, 4).tolist()} mm)")
    dr, dc_ = (float(v) for v in slices[0].PixelSpacing)  # between rows, between columns
    hu = np.stack([_pixels(s) * float(s.get("RescaleSlope", 1.0))
                   + float(s.get("RescaleIntercept", 0.0)) for s in slices], axis=-1)
    hu = np.transpose(hu, (1, 0, 2))  # index (column i, row j, slice k)
    affine_lps = np.eye(4)
    affine_lps[:3, 0] = row * dc_
    affine_lps[:3, 1] = col * dr
    affine_lps[:3, 2] = (positions[-1] - positions[0]) / (len(slices) - 1)
    affine_lps[:3, 3] = positions[0]
    lps_to_ras = np.diag([-1.0, -1.0, 1.0, 1.0])
    return _checked(folder, hu, _mm_to_m(lps_to_ras @ affine_lps))
