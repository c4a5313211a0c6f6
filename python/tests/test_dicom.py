"""DICOM series and anatomical orientation, checked against peer readers.

pydicom writes and decodes the series (its bundled test files, written by dcmtk and gdcm, carry
the transfer syntaxes); nibabel's ``as_closest_canonical`` is the independent reorientation:
every volume here is compared with the canonical image nibabel makes from the RAS affine the
header implies (DICOM's LPS patient frame with x and y negated).
"""

import io
import json
import pathlib
import subprocess

import numpy as np
import pytest

import raysplit as rs

pydicom = pytest.importorskip("pydicom")
nib = pytest.importorskip("nibabel")
from pydicom.data import get_testdata_file  # noqa: E402
from pydicom.dataset import Dataset, FileMetaDataset  # noqa: E402
from pydicom.encaps import encapsulate  # noqa: E402
from pydicom.uid import (  # noqa: E402
    JPEG2000Lossless,
    JPEGBaseline8Bit,
    RLELossless,
    generate_uid,
)

ROOT = pathlib.Path(__file__).resolve().parents[2]
LPS_TO_RAS = np.diag([-1.0, -1.0, 1.0])


def bundled(name):
    """A test file pydicom ships (never one it would download)."""
    p = get_testdata_file(name, download=False)
    if p is None:
        pytest.skip(f"pydicom was installed without {name}")
    return p


def write_series(folder, template, slices, *, step=2.0, normal_sign=1, encode=None, uid=None, number=7, rng=None):
    """Writes one file per slice of ``slices`` (k, rows, cols) from the dataset ``template``:
    ImagePositionPatient advances by ``step`` along the slice normal (times ``normal_sign``),
    files get shuffled random names and InstanceNumbers, so neither orders the slices."""
    rng = rng or np.random.default_rng(0)
    folder = pathlib.Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    uid = uid or generate_uid()
    o = np.array(template.ImageOrientationPatient, float)
    n = np.cross(o[:3], o[3:]) * normal_sign
    p0 = np.array(template.ImagePositionPatient, float)
    order = rng.permutation(len(slices))
    for k in range(len(slices)):
        ds = template.copy()
        ds.file_meta = template.file_meta.copy()
        ds.SeriesInstanceUID = uid
        ds.SeriesNumber = number
        ds.SOPInstanceUID = generate_uid()
        ds.file_meta.MediaStorageSOPInstanceUID = ds.SOPInstanceUID
        ds.InstanceNumber = int(order[k]) + 1
        ds.ImagePositionPatient = [f"{v:.6f}" for v in p0 + k * step * n]
        if encode is None:
            dtype = f"{'i' if ds.PixelRepresentation else 'u'}{ds.BitsAllocated // 8}"
            ds.PixelData = np.ascontiguousarray(slices[k]).astype(dtype).tobytes()
        else:
            encode(ds, slices[k])
        ds.save_as(folder / f"IM{number:02d}{order[k] * 7919 % 10007:05d}", enforce_file_format=True)
    return uid


def peer(folder):
    """The series as pydicom reads it, put in RAS+ canonical order by nibabel: (data in our
    (z, y, x) order, spacing, origin)."""
    dss = [pydicom.dcmread(p) for p in sorted(pathlib.Path(folder).iterdir()) if p.is_file() and is_dicom(p)]
    o = np.array(dss[0].ImageOrientationPatient, float)
    n = np.cross(o[:3], o[3:])
    dss.sort(key=lambda d: float(np.dot(np.array(d.ImagePositionPatient, float), n)))
    slope = float(dss[0].get("RescaleSlope", 1))
    inter = float(dss[0].get("RescaleIntercept", 0))
    stack = np.stack([d.pixel_array.astype(np.float64) * slope + inter for d in dss])  # (k, row, col)
    dr, dc = (float(v) for v in dss[0].PixelSpacing)  # row spacing, column spacing
    p0 = np.array(dss[0].ImagePositionPatient, float)
    pk = np.array(dss[-1].ImagePositionPatient, float)
    lps = np.eye(4)
    lps[:3, 0] = o[:3] * dc  # along a row: column index i
    lps[:3, 1] = o[3:] * dr  # down a column: row index j
    lps[:3, 2] = (pk - p0) / (len(dss) - 1)
    lps[:3, 3] = p0
    ras = np.diag([-1.0, -1.0, 1.0, 1.0]) @ lps
    img = nib.as_closest_canonical(nib.Nifti1Image(stack.transpose(2, 1, 0), ras))  # (i, j, k)
    a = img.affine
    return np.asarray(img.dataobj).transpose(2, 1, 0), np.diag(a)[:3], a[:3, 3]


def is_dicom(p):
    with open(p, "rb") as f:
        return f.read(132)[128:] == b"DICM"


def assert_matches_peer(vol, folder, *, atol=0.0):
    data, spacing, origin = peer(folder)
    assert vol.shape == data.shape
    np.testing.assert_allclose(vol.data.astype(np.float64), data, atol=atol, rtol=0)
    np.testing.assert_allclose(vol.spacing, spacing, rtol=1e-6)
    np.testing.assert_allclose(vol.origin, origin, atol=1e-4)


def mr_slices(n=5):
    """``n`` different slices from MR_small (each shifted so that a mis-ordered stack shows)."""
    a = pydicom.dcmread(bundled("MR_small.dcm")).pixel_array.astype(np.int32)
    return np.stack([np.roll(a, 3 * k, axis=1) + 10 * k for k in range(n)]).astype(np.int16)


def encode_rle(ds, arr):
    ds.compress(RLELossless, arr.astype(np.int16))


@pytest.mark.parametrize(
    ("name", "encode"),
    [
        ("MR_small_implicit.dcm", None),  # implicit VR little endian (dcmodify)
        ("MR_small.dcm", None),  # explicit VR little endian
        ("MR_small_bigendian.dcm", lambda ds, a: setattr(ds, "PixelData", a.astype(">i2").tobytes())),
        ("MR_small_RLE.dcm", encode_rle),
    ],
)
def test_series_in_each_transfer_syntax_matches_pydicom(tmp_path, name, encode):
    template = pydicom.dcmread(bundled(name))
    write_series(tmp_path / "s", template, mr_slices(), encode=encode)
    assert_matches_peer(rs.Volume.load(tmp_path / "s"), tmp_path / "s")


def test_deflated_series(tmp_path):
    template = pydicom.dcmread(bundled("MR_small.dcm"))
    template.file_meta.TransferSyntaxUID = pydicom.uid.DeflatedExplicitVRLittleEndian
    write_series(tmp_path / "s", template, mr_slices(3))
    assert pydicom.dcmread(next((tmp_path / "s").iterdir())).file_meta.TransferSyntaxUID.name.startswith("Deflated")
    assert_matches_peer(rs.Volume.load(tmp_path / "s"), tmp_path / "s")


def test_jpeg2000_lossless_series(tmp_path):
    # Pillow (OpenJPEG) encodes the frames; lossless, so pydicom's decode and ours agree exactly.
    pil = pytest.importorskip("PIL.Image")
    template = pydicom.dcmread(bundled("MR_small.dcm"))
    template.PixelRepresentation = 0

    def encode(ds, a):
        buf = io.BytesIO()
        pil.fromarray(a.astype(np.uint16)).save(buf, format="JPEG2000", irreversible=False, no_jp2=True)
        ds.PixelData = encapsulate([buf.getvalue()])
        ds["PixelData"].VR = "OB"
        ds.file_meta.TransferSyntaxUID = JPEG2000Lossless

    slices = mr_slices(3)
    write_series(tmp_path / "s", template, slices, encode=encode)
    vol = rs.Volume.load(tmp_path / "s")
    assert vol.dtype == "uint16"
    assert_matches_peer(vol, tmp_path / "s")
    # Lossless: the values written, reoriented (LPS axial → RAS reverses x and y).
    np.testing.assert_array_equal(vol.data, slices[:, ::-1, ::-1])


def test_jpeg_baseline_series(tmp_path):
    # 8-bit JPEG (Pillow's libjpeg encodes); two decoders may round the IDCT differently.
    pil = pytest.importorskip("PIL.Image")
    template = pydicom.dcmread(bundled("MR_small.dcm"))
    template.BitsAllocated = template.BitsStored = 8
    template.HighBit = 7
    template.PixelRepresentation = 0
    slices = (mr_slices(3).astype(np.float64) / 2200 * 255).clip(0, 255).astype(np.uint8)

    def encode(ds, a):
        buf = io.BytesIO()
        pil.fromarray(a).save(buf, format="JPEG", quality=95)
        ds.PixelData = encapsulate([buf.getvalue()])
        ds["PixelData"].VR = "OB"
        ds.file_meta.TransferSyntaxUID = JPEGBaseline8Bit

    write_series(tmp_path / "s", template, slices, encode=encode)
    vol = rs.Volume.load(tmp_path / "s")
    assert vol.dtype == "uint8"
    assert_matches_peer(vol, tmp_path / "s", atol=2)


@pytest.mark.parametrize(
    ("name", "syntax"),
    [("MR_small_jpeg_ls_lossless.dcm", "JPEG-LS"), ("JPGExtended.dcm", "JPEG Extended")],  # no decoder; 12-bit
)
def test_undecodable_transfer_syntax_is_an_error_naming_it(tmp_path, name, syntax):
    template = pydicom.dcmread(bundled(name))
    template.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    template.ImagePositionPatient = [0, 0, 0]
    template.PixelSpacing = template.get("PixelSpacing", [1, 1])
    write_series(tmp_path / "s", template, [None, None], encode=lambda ds, a: None)
    with pytest.raises(OSError, match=syntax):
        rs.Volume.load(tmp_path / "s")


def test_ct_rescale_gives_hounsfield_units(tmp_path):
    # CT_small: RescaleSlope 1, RescaleIntercept −1024 → int16 Hounsfield units.
    template = pydicom.dcmread(bundled("CT_small.dcm"))
    raw = template.pixel_array.astype(np.int32)
    slices = np.stack([raw, raw + 50, raw + 100]).astype(np.int16)
    write_series(tmp_path / "s", template, slices, step=5.0)
    vol = rs.Volume.load(tmp_path / "s")
    assert float(template.RescaleIntercept) == -1024 and vol.dtype == "int16"
    assert_matches_peer(vol, tmp_path / "s")
    # A fractional slope gives float32 values.
    template.RescaleSlope = 0.5
    write_series(tmp_path / "f", template, slices, step=5.0)
    vol = rs.Volume.load(tmp_path / "f")
    assert vol.dtype == "float32"
    assert_matches_peer(vol, tmp_path / "f")


@pytest.mark.parametrize(
    "iop",
    [
        [1, 0, 0, 0, 1, 0],  # axial
        [0, 1, 0, 0, 0, -1],  # sagittal
        [1, 0, 0, 0, 0, -1],  # coronal
        [-1, 0, 0, 0, -1, 0],  # axial, rows and columns reversed
        [0, 0, -1, 1, 0, 0],  # permuted: rows along −z, columns along +x
    ],
)
@pytest.mark.parametrize("normal_sign", [1, -1])
def test_orientations_match_nibabels_canonical(tmp_path, iop, normal_sign):
    template = pydicom.dcmread(bundled("MR_small.dcm"))
    template.ImageOrientationPatient = iop
    template.PixelSpacing = [0.5, 0.75]  # unequal, so that a swapped row/column spacing shows
    write_series(tmp_path / "s", template, mr_slices(4), step=1.25, normal_sign=normal_sign)
    vol = rs.Volume.load(tmp_path / "s")
    assert_matches_peer(vol, tmp_path / "s")
    assert min(vol.spacing) > 0


def test_oblique_series_is_an_error(tmp_path):
    template = pydicom.dcmread(bundled("MR_small.dcm"))
    c, s = np.cos(np.radians(10)), np.sin(np.radians(10))
    template.ImageOrientationPatient = [c, s, 0, -s, c, 0]
    write_series(tmp_path / "s", template, mr_slices(3))
    with pytest.raises(Exception, match=r"oblique|rotat"):
        rs.Volume.load(tmp_path / "s")


def test_folder_rules(tmp_path, raysplit_cli):
    template = pydicom.dcmread(bundled("MR_small.dcm"))
    slices = mr_slices(4)
    # Non-DICOM files and a subfolder's series are found; notes and DICOMDIR ignored.
    (tmp_path / "one").mkdir()
    (tmp_path / "one" / "README.txt").write_text("scanner export\n")
    (tmp_path / "one" / "DICOMDIR").write_bytes(b"\0" * 200)
    write_series(tmp_path / "one" / "series", template, slices)
    assert_matches_peer(rs.Volume.load(tmp_path / "one"), tmp_path / "one" / "series")
    # Two series: an error listing both; either chosen by SeriesNumber or UID.
    uid = write_series(tmp_path / "two", template, slices, number=3)
    other = write_series(tmp_path / "two", template, slices[:3] + 100, number=4, rng=np.random.default_rng(1))
    with pytest.raises(Exception) as e:
        rs.Volume.load(tmp_path / "two")
    assert "2 series" in str(e.value) and uid in str(e.value) and other in str(e.value)
    assert rs.Volume.load(tmp_path / "two", series="3").shape == (4, 64, 64)
    assert rs.Volume.load(tmp_path / "two", series=other).shape == (3, 64, 64)
    with pytest.raises(Exception, match="no series"):
        rs.Volume.load(tmp_path / "two", series="99")
    # The command line: info names the orientation; --series picks; a scene file may say it too.
    out = subprocess.run(
        [raysplit_cli, "info", tmp_path / "two", "--series", "4"], capture_output=True, text=True, check=True
    ).stdout
    assert "(3, 64, 64)" in out and "orientation: LPS" in out, out
    r = subprocess.run([raysplit_cli, "info", tmp_path / "two"], capture_output=True, text=True, check=False)
    assert r.returncode != 0 and "--series" in r.stderr and other in r.stderr
    scene = {
        "volume": {"type": "file", "path": str(tmp_path / "two"), "series": "3"},
        "transfer_function": {"type": "auto"},
    }
    (tmp_path / "scene.json").write_text(json.dumps(scene))
    png = tmp_path / "s.png"
    subprocess.run([raysplit_cli, "render", tmp_path / "scene.json", "-o", png, "--size", "16x16"], check=True)
    assert png.stat().st_size > 0
    # No DICOM at all.
    (tmp_path / "empty").mkdir()
    with pytest.raises(Exception, match="no DICOM files"):
        rs.Volume.load(tmp_path / "empty")


def test_missing_and_duplicate_slices_are_errors(tmp_path):
    template = pydicom.dcmread(bundled("MR_small.dcm"))
    write_series(tmp_path / "gap", template, mr_slices(6))
    files = sorted((tmp_path / "gap").iterdir(), key=lambda p: float(pydicom.dcmread(p).ImagePositionPatient[2]))
    files[3].unlink()
    with pytest.raises(Exception, match="uneven slice spacing"):
        rs.Volume.load(tmp_path / "gap")
    uid = write_series(tmp_path / "dup", template, mr_slices(3), number=1)
    write_series(tmp_path / "dup", template, mr_slices(3), number=2, uid=uid)  # a second echo
    with pytest.raises(Exception, match="same position"):
        rs.Volume.load(tmp_path / "dup")


def test_enhanced_multiframe_file(tmp_path):
    # One file, frames stored out of order, positions in the per-frame functional groups,
    # orientation, spacing and rescale in the shared ones (PS3.3 C.7.6.16).
    slices = mr_slices(4)
    order = [2, 0, 3, 1]
    ds = Dataset()
    ds.file_meta = FileMetaDataset()
    ds.file_meta.TransferSyntaxUID = pydicom.uid.ExplicitVRLittleEndian
    ds.file_meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.4.1"  # Enhanced MR
    ds.file_meta.MediaStorageSOPInstanceUID = ds.SOPInstanceUID = generate_uid()
    ds.SOPClassUID = ds.file_meta.MediaStorageSOPClassUID
    ds.SeriesInstanceUID = generate_uid()
    ds.Modality = "MR"
    ds.Rows = ds.Columns = 64
    ds.NumberOfFrames = 4
    ds.SamplesPerPixel = 1
    ds.PhotometricInterpretation = "MONOCHROME2"
    ds.BitsAllocated = ds.BitsStored = 16
    ds.HighBit = 15
    ds.PixelRepresentation = 1
    shared = Dataset()
    shared.PlaneOrientationSequence = [Dataset()]
    shared.PlaneOrientationSequence[0].ImageOrientationPatient = [0, 1, 0, 0, 0, -1]
    shared.PixelMeasuresSequence = [Dataset()]
    shared.PixelMeasuresSequence[0].PixelSpacing = [0.8, 0.6]
    shared.PixelValueTransformationSequence = [Dataset()]
    shared.PixelValueTransformationSequence[0].RescaleSlope = 2
    shared.PixelValueTransformationSequence[0].RescaleIntercept = -5
    ds.SharedFunctionalGroupsSequence = [shared]
    frames = []
    for k in order:
        f = Dataset()
        f.PlanePositionSequence = [Dataset()]
        f.PlanePositionSequence[0].ImagePositionPatient = [10 + 1.5 * k, -20, 30]  # normal +x
        frames.append(f)
    ds.PerFrameFunctionalGroupsSequence = frames
    ds.PixelData = slices[order].tobytes()
    path = tmp_path / "enhanced.dcm"
    ds.save_as(path, enforce_file_format=True)
    vol = rs.Volume.load(path)
    # Sagittal: i (along a row) is +y_LPS = −y_RAS, j (down a column) −z, and the normal
    # row × column is −x_LPS = +x_RAS: frame k = 3 lies at x_RAS −14.5, the volume's x = 0.
    # Canonical order reverses all three; (k, j, i) → (z, y, x) = (j, i, k) reversed.
    want = slices.astype(np.float64)[::-1, ::-1, ::-1].transpose(1, 2, 0) * 2 - 5
    np.testing.assert_array_equal(vol.data.astype(np.float64), want)
    np.testing.assert_allclose(vol.spacing, [1.5, 0.6, 0.8])
    np.testing.assert_allclose(vol.origin, [-(10 + 4.5), 20 - 63 * 0.6, 30 - 63 * 0.8])


def test_rt_dose_multiframe_uses_grid_frame_offsets():
    path = bundled("rtdose.dcm")
    ds = pydicom.dcmread(path)
    vol = rs.Volume.load(path)
    arr = ds.pixel_array.astype(np.float64) * float(ds.DoseGridScaling)  # (frames, rows, cols)
    o = np.array(ds.ImageOrientationPatient, float)
    offsets = np.array(ds.GridFrameOffsetVector, float)
    lps = np.eye(4)
    lps[:3, 0] = o[:3] * float(ds.PixelSpacing[1])
    lps[:3, 1] = o[3:] * float(ds.PixelSpacing[0])
    lps[:3, 2] = np.cross(o[:3], o[3:]) * (offsets[-1] - offsets[0]) / (len(offsets) - 1)
    lps[:3, 3] = np.array(ds.ImagePositionPatient, float) + np.cross(o[:3], o[3:]) * offsets[0]
    img = nib.as_closest_canonical(nib.Nifti1Image(arr.transpose(2, 1, 0), np.diag([-1, -1, 1, 1]) @ lps))
    np.testing.assert_allclose(vol.data, np.asarray(img.dataobj).transpose(2, 1, 0), rtol=1e-6)
    np.testing.assert_allclose(vol.origin, img.affine[:3, 3], atol=1e-4)


def anatomical_volume():
    """A small asymmetric int16 volume (every flip and permutation changes it)."""
    z, y, x = np.mgrid[0:6, 0:7, 0:8]
    return (100 * x + 10 * y + z + 3 * x * y * z).astype(np.int16)  # (z, y, x) = (k, j, i)


@pytest.mark.parametrize(
    "axes",
    [
        np.diag([0.5, 0.75, 1.25]),
        np.diag([-0.5, 0.75, -1.25]),  # LAS-like
        np.array([[0, 0, -1.25], [0.5, 0, 0], [0, -0.75, 0]]),  # permuted and flipped
    ],
)
def test_nifti_and_nrrd_orientations_match_nibabel(tmp_path, axes):
    nrrd = pytest.importorskip("nrrd")
    data = anatomical_volume()  # (k, j, i)
    ras = np.eye(4)
    ras[:3, :3] = axes
    ras[:3, 3] = [4, -5, 6]
    canon = nib.as_closest_canonical(nib.Nifti1Image(data.transpose(2, 1, 0), ras))
    want = np.asarray(canon.dataobj).transpose(2, 1, 0)
    nib.save(nib.Nifti1Image(data.transpose(2, 1, 0), ras), tmp_path / "v.nii.gz")
    lps = LPS_TO_RAS @ ras[:3, :3]  # NRRD in LPS: columns of "space directions" per index axis
    header = {
        "space": "left-posterior-superior",
        "space directions": lps.T,
        "space origin": LPS_TO_RAS @ ras[:3, 3],
    }
    nrrd.write(str(tmp_path / "v.nrrd"), data.transpose(2, 1, 0), header)
    for name in ("v.nii.gz", "v.nrrd"):
        vol = rs.Volume.load(tmp_path / name)
        np.testing.assert_array_equal(vol.data, want, err_msg=name)
        np.testing.assert_allclose(vol.spacing, np.diag(canon.affine)[:3], err_msg=name)
        np.testing.assert_allclose(vol.origin, canon.affine[:3, 3], atol=1e-9, err_msg=name)


def test_nibabels_anatomical_image_las():
    # nibabel's own LAS test image (x reversed): our array is nibabel's canonical one.
    path = pathlib.Path(nib.__file__).parent / "tests" / "data" / "anatomical.nii"
    if not path.exists():
        pytest.skip("nibabel installed without its test data")
    img = nib.load(path)
    assert "".join(nib.aff2axcodes(img.affine)) == "LAS"
    canon = nib.as_closest_canonical(img)
    vol = rs.Volume.load(path)
    np.testing.assert_array_equal(vol.data, np.asarray(canon.dataobj).transpose(2, 1, 0))
    np.testing.assert_allclose(vol.origin, canon.affine[:3, 3], atol=1e-4)


def test_one_scan_in_three_formats_renders_identically(tmp_path):
    # The same anatomy as NIfTI (RAS, x reversed), NRRD (LPS, axes permuted, x reversed) and a
    # sagittal DICOM series: the same volume and the same picture.
    nrrd = pytest.importorskip("nrrd")
    data = anatomical_volume()  # (k, j, i): voxel (i, j, k) at RAS o + (0.5 i, 0.75 j, 1.25 k)
    nz, ny, nx = data.shape
    o = np.array([4.0, -5.0, 6.0])
    far_x = o + np.array([0.5 * (nx - 1), 0, 0])
    # NIfTI: file index i' runs along −x from the far end.
    aff = np.eye(4)
    aff[:3, :3] = np.diag([-0.5, 0.75, 1.25])
    aff[:3, 3] = far_x
    nib.save(nib.Nifti1Image(data[:, :, ::-1].transpose(2, 1, 0), aff), tmp_path / "v.nii")
    # NRRD (LPS): file axes (a, b, c) along RAS +y, −x, +z.
    dirs_ras = np.array([[0, 0.75, 0], [-0.5, 0, 0], [0, 0, 1.25]])
    nrrd.write(
        str(tmp_path / "v.nrrd"),
        np.ascontiguousarray(data[:, :, ::-1].transpose(1, 2, 0)),
        {
            "space": "left-posterior-superior",
            "space directions": dirs_ras @ LPS_TO_RAS,
            "space origin": LPS_TO_RAS @ far_x,
        },
    )
    # DICOM, sagittal: along a row RAS +y (LPS (0, −1, 0)), down a column −z; slices along +x.
    template = pydicom.dcmread(bundled("MR_small.dcm"))
    template.Rows, template.Columns = nz, ny
    template.ImageOrientationPatient = [0, -1, 0, 0, 0, -1]  # normal LPS +x = RAS −x
    template.PixelSpacing = [1.25, 0.75]
    template.ImagePositionPatient = list(LPS_TO_RAS @ (o + np.array([0, 0, 1.25 * (nz - 1)])))
    sag = np.stack([data[::-1, :, i] for i in range(nx)])
    write_series(tmp_path / "dcm", template, sag, step=0.5, normal_sign=-1)
    tf = rs.TransferFunction(density=[0, 600, 1500], absorption=[0, 0.4, 0.8], color=[[1, 0.5, 0.2]] * 3)
    pictures = {}
    for n in ("v.nii", "v.nrrd", "dcm"):
        v = rs.Volume.load(tmp_path / n)
        np.testing.assert_array_equal(v.data, data, err_msg=n)
        np.testing.assert_allclose(v.spacing, [0.5, 0.75, 1.25], err_msg=n)
        np.testing.assert_allclose(v.origin, o, atol=1e-5, err_msg=n)
        pictures[n] = rs.render(v, tf, rs.Camera.orbit(v, yaw=35, pitch=20, width=24, height=24))
    assert pictures["v.nii"][..., 3].max() > 0.1
    for n in ("v.nrrd", "dcm"):
        np.testing.assert_allclose(pictures[n], pictures["v.nii"], atol=1e-5, err_msg=n)


def test_ct_head_scene_from_a_dicom_series_equals_the_nrrd(tmp_path, data_dir):
    # bench/scenes/ct_head.json with its volume written as an axial DICOM series (one file per
    # slice, LPS, HU through RescaleIntercept): the same image as from the NRRD.
    nrrd = pytest.importorskip("nrrd")
    src = data_dir / "ct-head.nrrd"
    # Without the scans (a fresh clone), the fixture's 64×64×32 crop stands in for the head;
    # the bench scene's TF is made for the whole head's depth, so the crop's absorption is
    # scaled to give it a comparable opacity.
    crop = not src.exists()
    if crop:
        src = ROOT / "tests" / "fixtures" / "ct-head-crop.nrrd"
    data, header = nrrd.read(str(src))  # (x, y, z), LPS
    assert header["space"] == "left-posterior-superior"
    d = np.asarray(header["space directions"], float)
    template = pydicom.dcmread(bundled("CT_small.dcm"))
    template.Rows, template.Columns = data.shape[1], data.shape[0]
    template.ImageOrientationPatient = [1, 0, 0, 0, 1, 0]
    template.PixelSpacing = [d[1, 1], d[0, 0]]
    template.ImagePositionPatient = list(np.asarray(header["space origin"], float))
    template.RescaleSlope, template.RescaleIntercept = 1, -1024
    stored = (data.transpose(2, 1, 0).astype(np.int32) + 1024).astype(np.int16)  # (k, row, col)
    write_series(tmp_path / "ct", template, stored, step=d[2, 2])
    scene = json.loads((ROOT / "bench" / "scenes" / "ct_head.json").read_text())
    scene["camera"].update(width=96, height=96)
    if crop:
        scene["transfer_function"]["absorption"] = [8 * a for a in scene["transfer_function"]["absorption"]]
    pictures = []
    for path in (src, tmp_path / "ct"):
        scene["volume"]["path"] = str(path)
        (tmp_path / "scene.json").write_text(json.dumps(scene))
        vol, tf, cam, opts = rs.load_scene(tmp_path / "scene.json")
        pictures.append((vol, rs.render(vol, tf, cam, **opts)))
    (a, ia), (b, ib) = pictures
    np.testing.assert_array_equal(a.data, b.data)
    np.testing.assert_allclose(b.origin, a.origin, atol=1e-5)
    np.testing.assert_allclose(b.spacing, a.spacing, rtol=1e-7)
    assert ia[..., 3].max() > 0.5
    np.testing.assert_allclose(ib, ia, atol=1e-5)


def test_viewer_opens_a_dicom_folder(tmp_path, raysplit_cli, start_view):
    # `raysplit view FOLDER --series N`: the page's scene names the folder and the series, an
    # exact frame arrives, and the PNG it saves renders again from its embedded scene.
    import signal
    import sys

    template = pydicom.dcmread(bundled("MR_small.dcm"))
    write_series(tmp_path / "scan", template, mr_slices(4), number=3)
    write_series(tmp_path / "scan", template, mr_slices(3) + 100, number=4, rng=np.random.default_rng(1))
    script = pathlib.Path(sys.executable).parent / "raysplit"
    for cmd in ([raysplit_cli], [script] if script.exists() else [sys.executable, "-m", "raysplit.cli"]):
        s = start_view([*cmd, "view", tmp_path / "scan", "--series", "4", "--no-browser", "--port", "0"])
        try:
            scene = s.scene()
            assert scene["volume"]["series"] == "4" and pathlib.Path(scene["volume"]["path"]).name == "scan"
            _, frame = s.exact_frame()
            assert frame[:8] == b"\x89PNG\r\n\x1a\n"
            status, _, png = s.request("/api/save.png")
            assert status == 200
        finally:
            s.proc.send_signal(signal.SIGINT)
            assert s.proc.wait(timeout=30) == 0, s.proc.stderr.read()
        shot = tmp_path / "shot.png"
        shot.write_bytes(png)
        subprocess.run([raysplit_cli, "render", shot, "-o", tmp_path / "again.png"], check=True)
