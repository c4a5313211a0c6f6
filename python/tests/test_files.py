"""Volume files: our readers against independent ones (pynrrd, nibabel) on the real scans."""

import json
import pathlib

import numpy as np
import pytest

import raysplit as rs

ROOT = pathlib.Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "tests" / "fixtures"


def test_ct_head_matches_pynrrd(scan):
    nrrd = pytest.importorskip("nrrd")
    p = scan("ct-head.nrrd")
    vol = rs.Volume.load(p)
    data, header = nrrd.read(str(p))  # index order (x, y, z), LPS with positive directions
    assert header["space"] == "left-posterior-superior"
    assert vol.dtype == "int16" and vol.shape == data.T.shape
    # In RAS+ the file's x and y run backwards: reversed, the box starts at the negated far corner.
    np.testing.assert_array_equal(vol.data, data[::-1, ::-1, :].T)
    d = np.diag(header["space directions"])
    np.testing.assert_allclose(vol.spacing, np.abs(d))
    far = (np.array(data.shape) - 1) * d
    np.testing.assert_allclose(vol.origin, [-far[0], -far[1], 0.0])
    assert vol.value_range == (-1024.0, 2986.0)


@pytest.mark.parametrize("name", ["mri-colin27-1mm.nii.gz", "mri-colin27-0.5mm.nii.gz"])
def test_mri_matches_nibabel(scan, name):
    nib = pytest.importorskip("nibabel")
    p = scan(name)
    vol = rs.Volume.load(p)
    img = nib.load(str(p))
    arr = np.asarray(img.dataobj)
    assert vol.dtype == str(arr.dtype) and vol.shape == arr.T.shape
    np.testing.assert_array_equal(vol.data, arr.T)
    np.testing.assert_allclose(vol.spacing, img.header.get_zooms()[:3])
    np.testing.assert_allclose(vol.origin, img.affine[:3, 3])


def test_fixtures_and_their_statistics():
    expected = json.loads((FIXTURES / "expected.json").read_text())
    ct = rs.Volume.load(FIXTURES / "ct-head-crop.nrrd")
    e = expected["ct-head-crop.nrrd"]
    assert list(ct.shape) == e["shape_zyx"] and int(ct.data.astype(np.int64).sum()) == e["sum"]
    # expected.json indexes the file (LPS, 64 × 64 in x and y); our array is RAS+.
    assert int(ct.data[5, 63 - 20, 63 - 10]) == e["value_xyz_10_20_5"]
    mri = rs.Volume.load(FIXTURES / "mri-colin27-crop.nii.gz")
    e = expected["mri-colin27-crop.nii.gz"]
    assert int(mri.data[11, 7, 3]) == e["value_ijk_3_7_11"] and list(mri.origin) == e["origin"]


def test_npy_and_overrides(tmp_path):
    a = (np.arange(60).reshape(3, 4, 5) * 7).astype(np.uint16)
    np.save(tmp_path / "v.npy", a)
    v = rs.Volume.load(tmp_path / "v.npy", spacing=(1, 2, 3), origin=(4, 5, 6))
    np.testing.assert_array_equal(v.data, a)
    assert v.spacing == (1.0, 2.0, 3.0) and v.origin == (4.0, 5.0, 6.0)
    np.save(tmp_path / "f.npy", np.asfortranarray(a))
    np.testing.assert_array_equal(rs.Volume.load(tmp_path / "f.npy").data, a)
    np.save(tmp_path / "be.npy", a.astype(">u2"))
    np.testing.assert_array_equal(rs.Volume.load(tmp_path / "be.npy").data, a)


def test_file_errors(tmp_path):
    with pytest.raises(OSError, match="no_such"):
        rs.Volume.load(tmp_path / "no_such.nrrd")
    bad = tmp_path / "bad.nrrd"
    bad.write_bytes(b"NRRD0004\ntype: uint16\ndimension: 3\nsizes: 4 4 4\nencoding: raw\n\n" + b"\0" * 10)
    with pytest.raises(OSError, match=r"bad\.nrrd.*truncated"):
        rs.Volume.load(bad)
    nan = tmp_path / "nan.npy"
    np.save(nan, np.full((2, 2, 2), np.nan))
    with pytest.raises(ValueError, match="all 8 values are NaN"):
        rs.Volume.load(nan)
    holes = np.zeros((2, 2, 2))
    holes[0, 0, 0] = np.nan
    np.save(nan, holes)
    assert rs.Volume.load(nan).nan_count == 1
    assert rs.Volume.load(nan, nan_value=3.0).value_range == (0.0, 3.0)
    with pytest.raises(OSError, match="unknown volume format"):
        rs.Volume.load(tmp_path / "x.xyz")


def test_render_real_ct_head_crop():
    vol = rs.Volume.load(FIXTURES / "ct-head-crop.nrrd")
    tf = rs.TransferFunction(
        density=[-200, 0, 100, 300, 600, 1500],
        absorption=[0.0, 0.02, 0.0, 0.0, 0.3, 0.5],
        color=[[0.9, 0.6, 0.5]] * 3 + [[1.0, 1.0, 0.95]] * 3,
    )
    cam = rs.Camera.orbit(vol, width=24, height=24)
    ref = rs.render(vol, tf, cam, method="reference")
    img = rs.render(vol, tf, cam, tolerance=1e-3)
    assert ref[..., 3].max() > 0.05
    assert rs.metrics.max_abs(img, ref) <= 1e-3


def test_nan_in_nibabels_resampled_image():
    # nibabel's own test image: resampled, NaN outside the original field of view. Our reader
    # against nibabel's: the same NaN voxels and value range; the volume renders (missing data
    # transparent), and `info` reports the count.
    nib = pytest.importorskip("nibabel")
    path = pathlib.Path(nib.__file__).parent / "tests" / "data" / "resampled_anat_moved.nii"
    if not path.exists():
        pytest.skip("nibabel installed without its test data")
    theirs = np.asanyarray(nib.as_closest_canonical(nib.load(path)).dataobj).astype(np.float64)
    vol = rs.Volume.load(path)
    assert vol.nan_count == int(np.isnan(theirs).sum()) > 100
    assert vol.value_range == (np.nanmin(theirs), np.nanmax(theirs))
    # nibabel's canonical array is (I, J, K); ours (K, J, I).
    np.testing.assert_array_equal(np.isnan(vol.data), np.isnan(theirs.transpose(2, 1, 0)))
    lo, hi = vol.value_range
    tf = rs.TransferFunction(density=[lo, hi], absorption=[0.0, 0.05], color=[[1, 1, 1]] * 2)
    img = rs.render(vol, tf, rs.Camera.orbit(vol, width=32, height=32), tolerance=1e-3)
    assert np.isfinite(img).all() and img[..., 3].max() > 0.1
    ref = rs.render(vol, tf, rs.Camera.orbit(vol, width=32, height=32), method="reference")
    assert rs.metrics.max_abs(img, ref) <= 1e-3


@pytest.mark.parametrize("encoding", ["bzip2", "gzip", "raw"])
@pytest.mark.parametrize("detached", [False, True])
def test_nrrd_written_by_pynrrd(tmp_path, encoding, detached):
    # pynrrd as the peer writer: its bzip2 (and gzip, raw), attached and detached, read back
    # value for value with its spacing.
    nrrd = pytest.importorskip("nrrd")
    rng = np.random.default_rng(9)
    data = rng.normal(size=(6, 5, 4)).astype(np.float32)  # pynrrd index order (x, y, z)
    path = tmp_path / ("v.nhdr" if detached else "v.nrrd")
    header = {"encoding": encoding, "spacings": [0.5, 1.0, 2.0]}
    nrrd.write(str(path), data, header, detached_header=detached)
    vol = rs.Volume.load(path)
    assert vol.shape == (4, 5, 6) and vol.spacing == (0.5, 1.0, 2.0)
    np.testing.assert_array_equal(vol.data, data.T)


@pytest.mark.parametrize("dtype", ["uint8", "uint16", "int16", "float32", "float64", "int8", "uint32"])
def test_tiff_stacks_written_by_tifffile(tmp_path, dtype):
    tifffile = pytest.importorskip("tifffile")
    rng = np.random.default_rng(3)
    data = (rng.uniform(0, 100, (5, 6, 7))).astype(dtype)
    # Plain multi-page TIFF: spacing 1; ImageJ hyperstack: resolution tags and spacing=;
    # OME-TIFF: PhysicalSize*; BigTIFF.
    plain, ij, ome, big = (tmp_path / n for n in ("plain.tif", "ij.tif", "ome.ome.tif", "big.tiff"))
    tifffile.imwrite(plain, data)
    if dtype in ("uint8", "uint16", "float32"):
        tifffile.imwrite(ij, data, imagej=True, resolution=(1 / 0.5, 1 / 0.25), metadata={"spacing": 2.5, "unit": "um"})
    tifffile.imwrite(ome, data, ome=True, metadata={"PhysicalSizeX": 0.3, "PhysicalSizeY": 0.4, "PhysicalSizeZ": 1.5})
    tifffile.imwrite(big, data, bigtiff=True)
    want_dtype = {"int8": np.int16, "uint32": np.float64}.get(dtype, np.dtype(dtype))
    for path, spacing in [(plain, (1, 1, 1)), (ij, (0.5, 0.25, 2.5)), (ome, (0.3, 0.4, 1.5)), (big, (1, 1, 1))]:
        if not path.exists():
            continue
        vol = rs.Volume.load(path)
        assert vol.shape == (5, 6, 7), path
        assert np.asarray(vol.data).dtype == want_dtype, (path, np.asarray(vol.data).dtype)
        np.testing.assert_array_equal(np.asarray(vol.data), tifffile.imread(path).astype(want_dtype))
        assert vol.spacing == pytest.approx(spacing), (path, vol.spacing)


def test_tiff_that_is_not_a_volume(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    rgb = tmp_path / "rgb.tif"
    tifffile.imwrite(rgb, np.zeros((3, 8, 9, 3), np.uint8), photometric="rgb")
    with pytest.raises(OSError, match="one channel"):
        rs.Volume.load(rgb)
    single = tmp_path / "single.tif"
    tifffile.imwrite(single, np.zeros((8, 9), np.uint16))
    with pytest.raises(OSError, match="at least 2"):
        rs.Volume.load(single)
    broken = tmp_path / "broken.tif"
    broken.write_bytes(b"II*\x00garbage")
    with pytest.raises(OSError, match=r"broken\.tif"):
        rs.Volume.load(broken)


def test_truncated_and_corrupted_tiffs_are_errors(tmp_path):
    tifffile = pytest.importorskip("tifffile")
    good = tmp_path / "good.tif"
    stack = np.arange(5 * 6 * 7, dtype=np.uint16).reshape(5, 6, 7)
    tifffile.imwrite(good, stack, compression="zlib", photometric="minisblack")
    np.testing.assert_array_equal(np.asarray(rs.Volume.load(good).data), stack)
    data = good.read_bytes()
    rng = np.random.default_rng(11)
    bad = tmp_path / "bad.tif"
    # (The last bytes of what tifffile writes are metadata, not pixels: cut into the pixels.)
    for n in [8, 16, 40, len(data) // 2]:
        bad.write_bytes(data[:n])
        with pytest.raises(OSError, match=r"bad\.tif"):
            rs.Volume.load(bad)
    for _ in range(40):
        b = bytearray(data)
        for i in rng.integers(0, len(b), 6):
            b[i] = int(rng.integers(0, 256))
        bad.write_bytes(bytes(b))
        try:
            rs.Volume.load(bad)
        except (OSError, ValueError):
            pass  # an error naming the file, or a volume whose values changed: never a crash
