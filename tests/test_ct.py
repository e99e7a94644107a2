"""CT volumes (ortho_drake/patient/ct.py), the lumbar phantom (ortho_drake/patient/phantom.py) and
its bone surface (ortho_drake/patient/bone_mesh.py)."""

import math

import nibabel
import numpy as np
import pydicom
import pytest
from pydicom.dataset import Dataset, FileMetaDataset
from pydicom.uid import ExplicitVRLittleEndian, generate_uid

from ortho_drake.patient import phantom
from ortho_drake.patient.bone_mesh import bone_surface
from ortho_drake.patient.ct import CtError, CtVolume, density, load_ct, write_nifti


@pytest.fixture(scope="module")
def ct():
    return phantom.lumbar_phantom()


@pytest.fixture(scope="module")
def mesh(ct):
    return bone_surface(ct, 150.0)  # the scenario default


def test_phantom_surface_is_closed_and_of_lumbar_size(mesh):
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0.0
    assert len(mesh.faces) <= 40000
    lo, hi = mesh.bounds / phantom.MM
    # Body 34 mm deep in front, spinous process 68.5 mm behind the body's centre, transverse
    # processes 42 mm to either side, body 27 mm high (within the blur, 1 mm).
    np.testing.assert_allclose([lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]],
                               [-42.0, 42.0, -68.5, 17.0, -13.5, 13.5], atol=1.5)
    # 48 x 34 x 27 mm body (pi a b h) plus the posterior elements; a sanity band, cm^3.
    assert math.pi * 24 * 17 * 27 * 1e-3 < mesh.volume * 1e6 < 2.0 * math.pi * 24 * 17 * 27e-3


def test_pedicle_has_the_published_width(ct):
    # Across the left pedicle's isthmus, perpendicular to its axis, in the axial plane: 9 mm
    # between the edges at half the cortex's height over soft tissue (the blur's midpoint).
    p, d = phantom.pedicle_axis(-1.0)
    across = np.array([d[1], -d[0], 0.0])
    s = np.arange(-10.0, 10.0, 0.05) * phantom.MM
    half = 0.5 * (phantom.HU_CORTICAL + phantom.HU_SOFT)
    bone = ct.sample(p[None, :] + s[:, None] * across[None, :]) >= half
    width = (s[bone].max() - s[bone].min()) / phantom.MM  # outer edge to outer edge
    assert width == pytest.approx(2 * phantom.PEDICLE_HALF[0], abs=0.3)


def test_density_along_the_plan_is_cortex_cancellous_cortex_where_the_geometry_says(ct):
    entry, d = phantom.default_plan()
    s = np.arange(0.0, 70.0, 0.1)
    rho = density(ct.sample(entry[None, :] + s[:, None] * phantom.MM * d[None, :]))
    # Where the line leaves the body's ellipse anteriorly (solve |(x/a, y/b)| = 1).
    a, b = phantom.BODY_HALF[:2]
    e, u = entry[:2] / phantom.MM, d[:2]
    qa = (u[0] / a) ** 2 + (u[1] / b) ** 2
    qb = 2 * (e[0] * u[0] / a ** 2 + e[1] * u[1] / b ** 2)
    qc = (e[0] / a) ** 2 + (e[1] / b) ** 2 - 1.0
    exit_s = (-qb + math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa)
    cortex = rho > 0.36  # g/cm^3: between cancellous (0.24) and cortical (0.48)
    entry_cortex = s[cortex & (s < 5.0)]
    far_cortex = s[cortex & (s > 5.0)]
    assert entry_cortex.min() < 0.5 and entry_cortex.max() < 2.0  # the 1 mm shell at entry
    assert far_cortex.min() == pytest.approx(exit_s - 1.0, abs=0.6)
    assert far_cortex.max() == pytest.approx(exit_s, abs=0.6)
    between = (s > 3.0) & (s < exit_s - 2.5)
    np.testing.assert_allclose(rho[between], 0.24, atol=0.01)  # cancellous all the way
    assert np.all(rho[s > exit_s + 1.5] < 0.05)  # soft tissue beyond (40 HU)


def test_nifti_round_trip_keeps_hu_and_affine(ct, tmp_path):
    path = write_nifti(ct, tmp_path / "phantom.nii.gz")
    back = load_ct(path)
    np.testing.assert_allclose(back.affine, ct.affine, atol=1e-12)
    np.testing.assert_array_equal(back.hu, np.round(ct.hu))
    assert back.spacing == pytest.approx([0.5e-3] * 3)


def _write_dicom_series(folder, hu, spacing_rc, slice_step, origin, bits=16):
    uid = generate_uid()
    for k in [2, 0, 3, 1]:  # out of order on disk: the loader sorts by position
        meta = FileMetaDataset()
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        meta.MediaStorageSOPClassUID = pydicom.uid.CTImageStorage
        meta.MediaStorageSOPInstanceUID = generate_uid()
        ds = Dataset()
        ds.file_meta = meta
        ds.SeriesInstanceUID = uid
        ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
        ds.Modality = "CT"
        ds.Rows, ds.Columns = hu.shape[1], hu.shape[0]
        ds.PixelSpacing = list(spacing_rc)
        ds.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
        ds.ImagePositionPatient = [origin[0], origin[1], origin[2] + k * slice_step]
        ds.RescaleSlope, ds.RescaleIntercept = 1, (-1024 if bits == 16 else -1000)
        ds.BitsAllocated, ds.BitsStored, ds.HighBit = bits, bits, bits - 1
        ds.PixelRepresentation, ds.SamplesPerPixel = int(bits == 16), 1
        ds.PhotometricInterpretation = "MONOCHROME2"
        stored = hu[:, :, k].T - ds.RescaleIntercept
        ds.PixelData = stored.astype(np.int16 if bits == 16 else np.uint8).tobytes()
        ds.save_as(folder / f"slice{k}.dcm", enforce_file_format=True)


def test_dicom_series_loads_in_ras_metres(tmp_path):
    hu = np.arange(6 * 5 * 4, dtype=np.float32).reshape(6, 5, 4) * 10.0 - 500.0
    _write_dicom_series(tmp_path, hu, (0.8, 0.7), 1.5, (10.0, 20.0, 30.0))
    (tmp_path / "README.txt").write_text("not a slice")
    ct = load_ct(tmp_path)
    np.testing.assert_array_equal(ct.hu, hu)
    # LPS (mm) -> RAS (m): x and y negated. Columns step 0.7 mm, rows 0.8 mm, slices 1.5 mm.
    expected = np.array([[-0.7e-3, 0, 0, -10e-3], [0, -0.8e-3, 0, -20e-3],
                         [0, 0, 1.5e-3, 30e-3], [0, 0, 0, 1]])
    np.testing.assert_allclose(ct.affine, expected, atol=1e-12)


def test_bad_ct_input_says_what_and_where(tmp_path):
    with pytest.raises(CtError, match=r"CT '.*nope.nii': no such file or folder"):
        load_ct(tmp_path / "nope.nii")
    text = tmp_path / "notes.nii"
    text.write_text("hello")
    with pytest.raises(CtError, match=r"not a NIfTI file nibabel can read"):
        load_ct(text)
    flat = tmp_path / "slice.nii"
    nibabel.save(nibabel.Nifti1Image(np.zeros((8, 8), np.int16), np.eye(4)), str(flat))
    with pytest.raises(CtError, match=r"a 3-D volume is needed, the file holds shape \(8, 8\)"):
        load_ct(flat)
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(CtError, match=r"CT folder '.*empty': no DICOM image slices in it"):
        load_ct(empty)
    soft = CtVolume(np.full((4, 4, 4), 40.0, np.float32), np.eye(4))
    with pytest.raises(CtError, match=r"CT: no voxel at or above the bone threshold 300 HU "
                                      r"\(the volume's HU range 40 to 40\)"):
        bone_surface(soft, 300.0)


def test_damaged_scans_are_one_line_naming_the_file_and_what_is_wrong(tmp_path):
    """A truncated NIfTI (compressed or not), one whose affine or voxel sizes are zero, and a
    DICOM series with one slice cut in half: each a CtError of one line."""
    # Noise, so the compressed file is long and a cut leaves its header whole.
    hu = np.random.default_rng(0).integers(-1000, 2000, (32, 32, 16)).astype(np.float32)
    cases = []
    for name in ("scan.nii.gz", "scan.nii"):
        whole = tmp_path / name
        nibabel.save(nibabel.Nifti1Image(hu.astype(np.int16), np.diag([0.5, 0.5, 1.0, 1.0])),
                     str(whole))
        cut = tmp_path / f"cut_{name}"
        cut.write_bytes(whole.read_bytes()[:len(whole.read_bytes()) * 2 // 3])
        cases.append((cut, "its voxels cannot be read, the file is truncated or damaged"))
    zero = tmp_path / "zero_affine.nii"
    header = nibabel.Nifti1Image(hu.astype(np.int16), np.eye(4)).header
    for row in ("srow_x", "srow_y", "srow_z"):  # an sform of zeros, in use; no qform
        header[row] = 0.0
    header["sform_code"], header["qform_code"] = 1, 0
    nibabel.save(nibabel.Nifti1Image(hu.astype(np.int16), None, header=header), str(zero))
    cases.append((zero, "affine"))
    pixdim = tmp_path / "zero_pixdim.nii"
    header = nibabel.Nifti1Image(hu.astype(np.int16), np.eye(4)).header
    header["sform_code"], header["qform_code"] = 0, 0
    nibabel.save(nibabel.Nifti1Image(hu.astype(np.int16), None, header=header), str(pixdim))
    data = bytearray(pixdim.read_bytes())  # nibabel will not write zero sizes: patch them
    data[80:92] = bytes(12)  # pixdim[1:4], float32 at byte 76 of the NIfTI-1 header
    pixdim.write_bytes(bytes(data))
    cases.append((pixdim, r"its voxel sizes \(pixdim\) are \[0.0, 0.0, 0.0\] mm"))
    series = tmp_path / "series"
    series.mkdir()
    _write_dicom_series(series, hu[:6, :5, :4] * 10.0, (0.8, 0.7), 1.5, (10.0, 20.0, 30.0))
    sliced = series / "slice2.dcm"
    sliced.write_bytes(sliced.read_bytes()[:-30])
    cases.append((series, r"DICOM '.*slice2.dcm': its pixels cannot be decoded \(transfer "
                          r"syntax Explicit VR Little Endian"))
    for path, says in cases:
        with pytest.raises(CtError, match=says) as error:
            load_ct(path)
            pytest.fail(f"{path.name} loaded")
        assert "\n" not in str(error.value), path


# What scanners and PACS write: the compressed transfer syntaxes of DICOM PS3.5 Sec. 8 and
# Annex A.4, each decoded by GDCM through pydicom's pixel-data plugins.
CODECS = {
    "JPEGLosslessProcess14_1": pydicom.uid.JPEGLosslessSV1,
    "JPEGLosslessProcess14": pydicom.uid.JPEGLossless,
    "JPEGLSLossless": pydicom.uid.JPEGLSLossless,
    "JPEG2000Lossless": pydicom.uid.JPEG2000Lossless,
    "RLELossless": pydicom.uid.RLELossless,
}


def _transcode(path, syntax: str) -> None:
    """Rewrites the DICOM file at ``path`` in GDCM's transfer syntax ``syntax`` (GDCM, not
    pydicom, encodes: the decoder is not tested against its own encoder)."""
    import gdcm

    reader = gdcm.ImageReader()
    reader.SetFileName(str(path))
    assert reader.Read(), path
    change = gdcm.ImageChangeTransferSyntax()
    change.SetTransferSyntax(gdcm.TransferSyntax(getattr(gdcm.TransferSyntax, syntax)))
    change.SetInput(reader.GetImage())
    assert change.Change(), syntax
    writer = gdcm.ImageWriter()
    writer.SetFileName(str(path))
    writer.SetFile(reader.GetFile())
    writer.SetImage(change.GetOutput())
    assert writer.Write(), path


@pytest.mark.parametrize("syntax", sorted(CODECS))
def test_compressed_dicom_series_load_as_the_uncompressed_one(tmp_path, syntax):
    hu = np.random.default_rng(3).integers(-1000, 2500, (12, 10, 4)).astype(np.float32)
    _write_dicom_series(tmp_path, hu, (0.8, 0.7), 1.5, (10.0, 20.0, 30.0))
    for f in tmp_path.iterdir():
        _transcode(f, syntax)
        assert pydicom.dcmread(f).file_meta.TransferSyntaxUID == CODECS[syntax]
    np.testing.assert_array_equal(load_ct(tmp_path).hu, hu)  # lossless: every HU


def test_jpeg_baseline_series_load_within_its_loss(tmp_path):
    """Lossy JPEG (baseline, 8 bits; what a PACS may hand out for a low-dose preview): the HU
    within the codec's error."""
    hu = np.repeat(np.linspace(-1000.0, -1000.0 + 255.0, 12), 40).reshape(12, 10, 4)
    _write_dicom_series(tmp_path, hu.astype(np.float32), (0.8, 0.7), 1.5, (0.0, 0.0, 0.0),
                        bits=8)
    for f in tmp_path.iterdir():
        _transcode(f, "JPEGBaselineProcess1")
    assert np.max(np.abs(load_ct(tmp_path).hu - hu)) <= 4.0


def test_an_undecodable_compressed_slice_is_one_line_naming_it_and_its_syntax(tmp_path):
    hu = np.random.default_rng(4).integers(-1000, 2500, (12, 10, 4)).astype(np.float32)
    _write_dicom_series(tmp_path, hu, (0.8, 0.7), 1.5, (10.0, 20.0, 30.0))
    for f in tmp_path.iterdir():
        _transcode(f, "JPEGLSLossless")
    broken = tmp_path / "slice1.dcm"
    ds = pydicom.dcmread(broken)
    ds.PixelData = ds.PixelData[:len(ds.PixelData) // 3] + bytes(16)  # a frame cut short
    ds.save_as(broken)
    with pytest.raises(CtError, match=r"DICOM '.*slice1.dcm': its pixels cannot be decoded "
                                      r"\(transfer syntax JPEG-LS Lossless Image Compression") \
            as error:
        load_ct(tmp_path)
    assert "\n" not in str(error.value)
