"""The Python API: behaviour, closed forms, every dtype and layout, errors."""

import math
import os
import pathlib
import tempfile

import numpy as np
import pytest

import raysplit as rs

# Where a refused image would have gone (nothing may appear in the working directory).
SCRATCH_PNG = os.path.join(tempfile.gettempdir(), "raysplit-refused.png")
ROOT = pathlib.Path(__file__).resolve().parents[2]


def closed_form(sigma, length, rgb):
    a = 1.0 - math.exp(-sigma * length)
    return np.array([rgb[0] * a, rgb[1] * a, rgb[2] * a, a])


@pytest.mark.parametrize("method", ["split", "stepping", "reference"])
@pytest.mark.parametrize("precision", ["f32", "f64"])
def test_constant_volume_closed_form(constant_scene, method, precision):
    vol, tf = constant_scene
    origins = [[-1, 1, 0.5], [1.5, -2, 0.5], [-1, -1, 0], [1, 1, 0.5], [0, 0, 0]]
    dirs = [[1, 0, 0], [0, 1, 0], [1, 1, 0], [0, 0, -1], [3, 2, 1]]
    lengths = [3.0, 2.0, 2 * math.sqrt(2), 0.5, math.sqrt(14)]
    got = rs.integrate_rays(vol, tf, origins, dirs, method=method, precision=precision, tolerance=1e-5, step=0.05)
    assert got.shape == (5, 4) and got.dtype == np.float64
    tol = 1e-5 if precision == "f32" or method == "stepping" else 1e-9
    for row, length in zip(got, lengths):
        np.testing.assert_allclose(row, closed_form(0.8, length, [0.2, 0.4, 0.6]), atol=tol)


def test_render_shape_and_row_order():
    # Values rise with z: the top image row (looking along +y with z up) sees the dense part.
    z = np.linspace(0, 1, 8)
    data = np.broadcast_to(z[:, None, None], (8, 8, 8)).copy()
    vol = rs.Volume(data, spacing=(1, 1, 1))
    tf = rs.TransferFunction(density=[0.0, 1.0], absorption=[0.0, 2.0], color=[[1, 1, 1]] * 2)
    cam = rs.Camera(eye=(3.5, -20, 3.5), target=(3.5, 3.5, 3.5), up=(0, 0, 1), fov_y=30, width=16, height=12)
    img = rs.render(vol, tf, cam)
    assert img.shape == (12, 16, 4) and img.dtype == np.float32
    assert img[2, 8, 3] > img[9, 8, 3] > 0


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.int16, np.float32, np.float64])
def test_native_dtypes_without_copy(dtype):
    rng = np.random.default_rng(1)
    data = (rng.random((4, 5, 6)) * 100).astype(dtype)
    vol = rs.Volume(data, spacing=(0.5, 1, 2), origin=(1, 2, 3))
    assert not vol.copied
    assert vol.dtype == np.dtype(dtype).name
    assert vol.shape == (4, 5, 6)
    assert vol.spacing == (0.5, 1.0, 2.0) and vol.origin == (1.0, 2.0, 3.0)
    assert vol.bounds == ((1.0, 2.0, 3.0), (3.5, 6.0, 9.0))
    np.testing.assert_array_equal(vol.data, data)
    assert np.shares_memory(vol.data, data)
    assert not vol.data.flags.writeable
    assert vol.value_range == (float(data.min()), float(data.max()))


@pytest.mark.parametrize(
    "dtype,stored",
    [(np.int8, "int16"), (np.int32, "float64"), (np.uint32, "float64"), (np.float16, "float32"), (bool, "uint8")],
)
def test_other_dtypes_are_converted(dtype, stored):
    data = np.arange(27).reshape(3, 3, 3).astype(dtype)
    vol = rs.Volume(data)
    assert vol.copied and vol.dtype == stored
    np.testing.assert_array_equal(vol.data, data.astype(stored))


def test_layouts_give_identical_images(peaks_tf):
    ml = rs.marschner_lobb(12).data
    c_order = rs.Volume(ml)
    fortran = rs.Volume(np.asfortranarray(ml))
    strided = rs.Volume(np.ascontiguousarray(np.concatenate([ml, ml], axis=2))[:, :, ::2])
    swapped = rs.Volume(ml.astype(ml.dtype.newbyteorder(">")))
    assert not c_order.copied and fortran.copied and strided.copied and swapped.copied
    cam = rs.Camera.orbit(c_order, width=20, height=16)
    ref = rs.render(c_order, peaks_tf, cam)
    assert ref[..., 3].max() > 0.05
    for v in (fortran, swapped):
        np.testing.assert_array_equal(rs.render(v, peaks_tf, cam), ref)
    # The strided view picks every other x of [ml, ml]: the same values as ml's even columns...
    np.testing.assert_array_equal(strided.data, np.concatenate([ml, ml], axis=2)[:, :, ::2])


def test_simd_off_gives_the_same_image(peaks_tf):
    # The vector path (AVX-512, AVX2 or NEON, where present) is exact: off, the image is the
    # same bits. `cpu_info` names the path taken; on x86-64 with AVX2 it is a vector one.
    path = rs.cpu_info()
    assert path in {"avx512", "avx2", "neon", "scalar"}
    if pathlib.Path("/proc/cpuinfo").exists() and " avx2 " in pathlib.Path("/proc/cpuinfo").read_text():
        assert path in {"avx512", "avx2"}
    vol = rs.marschner_lobb(32)
    cam = rs.Camera.orbit(vol, width=160, height=160)
    on = rs.render(vol, peaks_tf, cam)
    assert on[..., 3].max() > 0.05
    np.testing.assert_array_equal(rs.render(vol, peaks_tf, cam, simd=False), on)


def test_every_dtype_same_image():
    vals = (np.arange(64).reshape(4, 4, 4) * 3) % 50
    tf = rs.TransferFunction(density=[0, 50], absorption=[0, 0.3], color=[[0, 0, 0], [1, 1, 1]])
    imgs = []
    for dt in (np.uint8, np.uint16, np.int16, np.float32, np.float64):
        vol = rs.Volume(vals.astype(dt))
        imgs.append(rs.render(vol, tf, rs.Camera.orbit(vol, width=10, height=10)))
    assert imgs[0][..., 3].max() > 0.1
    for im in imgs[1:]:
        np.testing.assert_array_equal(im, imgs[0])


def test_marschner_lobb_values():
    v = rs.marschner_lobb(5)
    assert v.dtype == "float32" and v.shape == (5, 5, 5)
    assert v.bounds == ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0))
    assert abs(float(v.data[2, 2, 2]) - 0.6) < 1e-7
    assert abs(float(v.data[0, 0, 0]) - 0.83349223) < 1e-7
    assert abs(float(v.data[4, 4, 4]) - 0.03349223) < 1e-7


def test_transfer_function_constructors():
    tf = rs.TransferFunction.from_axes(absorption=[(0, 0), (1, 2)], color=[(0.5, (1, 0, 0)), (1.5, (0, 0, 1))])
    assert tf.density == [0.0, 0.5, 1.0, 1.5]
    assert tf.sigma(0.5) == 1.0 and tf.sigma(5.0) == 2.0
    assert tf.rgb(1.0) == (0.5, 0.0, 0.5)
    tf = rs.TransferFunction(density=[0, 1], absorption=[1, 1], color=[[1, 1, 1]] * 2, opacity_scale=2.5)
    assert tf.sigma(0.3) == 2.5 and tf.opacity_scale == 2.5
    p = rs.TransferFunction.peaks([0.2, 0.6], 0.1, [5.0, 7.0], [[1, 0, 0], [0, 1, 0]])
    assert p.sigma(0.6) == 7.0 and p.sigma(0.4) == 0.0 and len(p.density) == 6


def test_colormap_tf():
    pytest.importorskip("matplotlib")
    tf = rs.TransferFunction.from_colormap("viridis", range=(0.0, 100.0), absorption=(0.0, 0.5), samples=8)
    assert tf.density[0] == 0.0 and tf.density[-1] == 100.0
    assert tf.sigma(50.0) == pytest.approx(0.25)
    # viridis starts dark purple: sRGB (0.267, 0.005, 0.329) → linear.
    r, g, b = tf.rgb(0.0)
    assert r == pytest.approx(((0.267004 + 0.055) / 1.055) ** 2.4, rel=1e-4) and b > r > g
    with pytest.raises(ValueError, match="colormap"):
        rs.TransferFunction.from_colormap("no-such-map", range=(0, 1))


def test_orthographic_and_rays():
    cam = rs.Camera.orthographic(eye=(0, 0, 5), target=(0, 0, 0), up=(0, 1, 0), view_height=2.0, width=4, height=2)
    o, d = cam.rays()
    assert o.shape == (2, 4, 3) and d.shape == (2, 4, 3)
    np.testing.assert_allclose(d, np.broadcast_to([0, 0, -1], (2, 4, 3)))
    np.testing.assert_allclose(o[0, 0], [-1.5, 0.5, 5])


def test_srgb_and_save(tmp_path, peaks_tf):
    img = np.zeros((2, 3, 4), np.float32)
    img[0, 0] = [0.18, 0.0, 1.0, 1.0]
    img[1, 2] = [0.0, 0.0, 0.0, 0.0]
    s = rs.to_srgb8(img, background=(1.0, 1.0, 1.0))
    assert s.shape == (2, 3, 3) and s.dtype == np.uint8
    assert s[0, 0].tolist() == [118, 0, 255]  # 18 % grey is sRGB 118
    assert s[1, 2].tolist() == [255, 255, 255]  # transparent over white
    rs.save_image(tmp_path / "a.png", img)
    rs.save_image(tmp_path / "b.png", img, bits=16)
    rs.save_image(tmp_path / "c.npy", img)
    np.testing.assert_array_equal(np.load(tmp_path / "c.npy"), img)
    mpimg = pytest.importorskip("matplotlib.image")
    back = mpimg.imread(tmp_path / "a.png")
    assert back.shape == (2, 3, 3)
    np.testing.assert_allclose(back[0, 0] * 255, [118, 0, 255], atol=0.5)
    with pytest.raises(OSError, match="extension"):
        rs.save_image(tmp_path / "x.tiff", img)
    with pytest.raises(OSError):
        rs.save_image(tmp_path / "no" / "such" / "dir.png", img)


@pytest.mark.parametrize(
    "call,match",
    [
        (lambda: rs.Volume(np.zeros((2, 2))), "volume.data"),
        (lambda: rs.Volume(np.zeros((1, 2, 2))), "volume.shape"),
        (lambda: rs.Volume(np.array([[[np.inf, 0], [0, 0]], [[0, 0], [0, 0]]])), "not finite"),
        (lambda: rs.Volume(np.full((2, 2, 2), np.nan)), "all 8 values are NaN"),
        (lambda: rs.Volume(np.zeros((2, 2, 2)), nan_value=float("nan")), "nan_value"),
        (lambda: rs.Volume(np.zeros((2, 2, 2), complex)), "volume.data"),
        (lambda: rs.Volume(np.zeros((2, 2, 2)), spacing=(1, 0, 1)), "volume.spacing"),
        (lambda: rs.Volume(np.zeros((2, 2, 2)), spacing=(1, 1)), "volume.spacing"),
        (lambda: rs.TransferFunction(density=[1, 0], absorption=[1, 1], color=[[0, 0, 0]] * 2), "tf.density"),
        (lambda: rs.TransferFunction(density=[0, 1], absorption=[1, -1], color=[[0, 0, 0]] * 2), "tf.absorption"),
        (lambda: rs.TransferFunction(density=[0, 1], absorption=[1, 1], color=[[0, 0, 2]] * 2), "tf.color"),
        (lambda: rs.TransferFunction(density=[0, 1], absorption=[1, 1], color=[[0, 0]] * 2), "tf.color"),
        (lambda: rs.TransferFunction(density=[0], absorption=[1], color=[[0, 0, 0]]), "at least 2"),
        (
            lambda: rs.TransferFunction(density=[0, 1], absorption=[1, 1], color=[[0, 0, 0]] * 2, opacity_scale=-1),
            "opacity_scale",
        ),
        (lambda: rs.Camera(eye=(1, 1, 1), target=(1, 1, 1)), "camera.target"),
        (lambda: rs.Camera(eye=(0, 0, 1), target=(0, 0, 0), up=(0, 0, 1)), "camera.up"),
        (lambda: rs.Camera(eye=(0, 0, 1), target=(0, 0, 0), up=(0, 1, 0), width=0), "width"),
        (lambda: rs.Camera(eye=(0, 0, 1), target=(0, 0, 0), up=(0, 1, 0), fov_y=0), "fov_y"),
        (lambda: rs.marschner_lobb(1), "n"),
        # Negative counts are ValueErrors naming the argument, not anonymous OverflowErrors.
        (lambda: rs.marschner_lobb(-2), "invalid n"),
        (lambda: rs.Camera(eye=(0, 0, 1), target=(0, 0, 0), up=(0, 1, 0), height=-1), "camera.height"),
        (lambda: rs.Camera.orbit(rs.marschner_lobb(4), width=-8), "camera.width"),
        (lambda: rs.Camera.orbit(rs.marschner_lobb(4), width=4, height=4).ray(0, -1), "pixel y"),
        (lambda: rs.TransferFunction.from_colormap("viridis", range=(0, 1), samples=-3), "samples"),
        (lambda: rs.load_scene(None, size=(-4, 4)), "size width"),
        (lambda: rs.save_image(SCRATCH_PNG, np.zeros((2, 2, 4), np.float32), bits=-8), "bits"),
        (lambda: rs.to_srgb8(np.full((2, 2, 4), np.nan, np.float32)), "img.*not finite"),
        (lambda: rs.save_image(SCRATCH_PNG, np.full((2, 2, 4), np.inf, np.float32)), "img.*pixel .0, 0. channel 0"),
    ],
)
def test_bad_arguments_raise_value_error(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"method": "magic"}, "method"),
        ({"tolerance": 0.0}, "tolerance"),
        ({"tolerance": float("nan")}, "tolerance"),
        ({"step": 0.0}, "step"),
        ({"quadrature": "gauss"}, "quadrature"),
        ({"samples": 0}, "samples"),
        ({"precision": "f16"}, "precision"),
        ({"emission": "x"}, "emission"),
        ({"threads": 0}, "threads"),
        ({"threads": -1}, "invalid threads"),
        ({"samples": -2}, "invalid samples"),
        ({"table_size": -2, "method": "preintegrated"}, "invalid table_size"),
        ({"backend": "gpu", "method": "reference"}, "method"),
        ({"backend": "gpu", "shading": True}, "shading"),
        ({"backend": "tpu"}, "backend"),
    ],
)
def test_bad_options(constant_scene, kw, match):
    vol, tf = constant_scene
    cam = rs.Camera.orbit(vol, width=4, height=4)
    with pytest.raises(ValueError, match=match):
        rs.render(vol, tf, cam, **kw)


def test_bad_rays(constant_scene):
    vol, tf = constant_scene
    with pytest.raises(ValueError, match="origins"):
        rs.integrate_rays(vol, tf, [[0, 0]], [[1, 0, 0]])
    with pytest.raises(ValueError, match="directions"):
        rs.integrate_rays(vol, tf, [[0, 0, 0]], [[1, 0, 0], [0, 1, 0]])
    with pytest.raises(ValueError, match="directions"):
        rs.integrate_rays(vol, tf, [[0, 0, 0]], [[0, 0, 0]])
    with pytest.raises(ValueError, match="origins"):
        rs.integrate_rays(vol, tf, [[np.inf, 0, 0]], [[1, 0, 0]])
    assert rs.integrate_rays(vol, tf, np.zeros((0, 3)), np.zeros((0, 3))).shape == (0, 4)


def test_split_within_tolerance_of_reference(peaks_tf):
    vol = rs.marschner_lobb(20)
    cam = rs.Camera.orbit(vol, yaw=40, pitch=10, width=24, height=24)
    ref = rs.render(vol, peaks_tf, cam, method="reference")
    for eps in (1e-2, 1e-3, 1e-4):
        img = rs.render(vol, peaks_tf, cam, tolerance=eps)
        assert rs.metrics.max_abs(img, ref) <= eps
    step = rs.render(vol, peaks_tf, cam, method="stepping", step=0.5)
    assert rs.metrics.max_abs(step, ref) > 1e-3  # coarse stepping is visibly off


def test_metrics():
    a = np.zeros((4, 4, 4))
    b = a.copy()
    b[0, 0, 1] = 0.5
    assert rs.metrics.max_abs(a, b) == 0.5
    assert rs.metrics.mse(a, b) == pytest.approx(0.25 / 64)
    assert rs.metrics.psnr(a, a) == float("inf")
    assert rs.metrics.psnr(a, b) == pytest.approx(10 * math.log10(64 / 0.25))
    x, f = rs.metrics.rec_curve(a, b)
    assert len(x) == 61 and f[0] == pytest.approx(15 / 16) and f[-1] == 1.0
    with pytest.raises(ValueError, match="shape"):
        rs.metrics.mse(a, np.zeros((4, 4, 3)))


def test_modes_through_python(peaks_tf):
    vol = rs.marschner_lobb(16)
    cam = rs.Camera.orbit(vol, width=16, height=16)
    ref = rs.render(vol, peaks_tf, cam, method="reference")
    pre = rs.render(vol, peaks_tf, cam, method="preintegrated", step=0.05, table_size=256)
    assert rs.metrics.max_abs(pre, ref) < 2e-2
    si = rs.render(vol, peaks_tf, cam, method="scale_invariant")
    si_step = rs.render(vol, peaks_tf, cam, method="scale_invariant", si_stepping=True, step=0.01)
    assert si[..., 3].max() > 0.1 and rs.metrics.max_abs(si, si_step) < 1e-2
    iso = rs.render(
        vol, peaks_tf, cam, method="isosurfaces", isovalues=[0.3, 0.6], iso_colors=[[1, 0, 0, 0.5], [0, 0, 1, 0.5]]
    )
    assert iso[..., 3].max() > 0.4
    shaded = rs.render(vol, peaks_tf, cam, shading=True)
    custom = rs.render(vol, peaks_tf, cam, shading={"ambient": 1.0, "diffuse": 0.0, "specular": 0.0})
    np.testing.assert_allclose(custom, rs.render(vol, peaks_tf, cam), atol=2e-3)
    assert rs.metrics.max_abs(shaded, custom) > 1e-2


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"method": "isosurfaces"}, "isovalues"),
        ({"method": "isosurfaces", "isovalues": [0.5], "iso_colors": [[1, 1, 1]]}, "iso_colors"),
        ({"method": "preintegrated", "table_size": 1}, "table_size"),
        ({"shading": {"glossy": 1.0}}, "shading"),
        ({"shading": "yes"}, "shading"),
        ({"method": "reference", "shading": True}, "shading"),
    ],
)
def test_bad_mode_options(constant_scene, kw, match):
    vol, tf = constant_scene
    with pytest.raises(ValueError, match=match):
        rs.render(vol, tf, rs.Camera.orbit(vol, width=4, height=4), **kw)


def test_nan_voxels_are_missing_data():
    # NaN outside a "field of view" (as resampled scans carry): those cells are transparent, so
    # a ray through the hole only sees nothing, and rendering the NaN volume equals rendering
    # one whose NaN cells' values can never absorb.
    rng = np.random.default_rng(4)
    data = rng.uniform(0.2, 0.8, (8, 9, 10))
    data[:, :, 6:] = np.nan
    vol = rs.Volume(data)
    assert vol.nan_count == 8 * 9 * 4
    lo, hi = vol.value_range
    assert 0.2 <= lo < hi <= 0.8
    tf = rs.TransferFunction(density=[0, 1], absorption=[1.0, 1.0], color=[[1, 0.5, 0.2]] * 2)
    # Along z through x = 7 (in the hole) and x = 2 (in the data).
    rgba = rs.integrate_rays(vol, tf, [[7, 4, -1], [2, 4, -1]], [[0, 0, 1], [0, 0, 1]])
    assert np.all(rgba[0] == 0)
    # Constant σ = 1 over a length 7 in the data: α = 1 − e⁻⁷.
    assert abs(rgba[1, 3] - (1 - np.exp(-7))) < 1e-9
    # The cells from x = 5 to 6 touch the missing vertices at x = 6: a ray along x sees the
    # cells up to x = 5.
    rgba = rs.integrate_rays(vol, tf, [[-1, 4, 3]], [[1, 0, 0]])
    assert abs(rgba[0, 3] - (1 - np.exp(-5))) < 1e-9
    filled = rs.Volume(data, nan_value=0.5)
    assert filled.nan_count == 0 and filled.copied
    rgba = rs.integrate_rays(filled, tf, [[-1, 4, 3]], [[1, 0, 0]])
    assert abs(rgba[0, 3] - (1 - np.exp(-9))) < 1e-9
    img = rs.render(vol, tf, rs.Camera.orbit(vol, width=16, height=16))
    assert np.isfinite(img).all() and img[..., 3].max() > 0.5


def test_step_transfer_function_closed_form():
    # Values x/10 along x; σ 0.1 (red) on [0.3, 0.6), 0.3 (blue) from 0.6 on: a ray along x
    # crosses 3 units of red, then 4 of blue, both integrated exactly at the steps.
    data = np.broadcast_to(np.arange(11) / 10.0, (2, 2, 11)).copy()
    vol = rs.Volume(data)
    tf = rs.TransferFunction(
        density=[0.3, 0.3, 0.6, 0.6],
        absorption=[0.0, 0.1, 0.1, 0.3],
        color=[[1, 0, 0], [1, 0, 0], [1, 0, 0], [0, 0, 1]],
    )
    assert tf.sigma(0.3) == 0.1 and tf.sigma(0.2999) == 0.0 and tf.rgb(0.6) == (0.0, 0.0, 1.0)
    a1 = 1 - math.exp(-0.3)
    a2 = (1 - math.exp(-1.2)) * math.exp(-0.3)
    want = np.array([a1, 0.0, a2, a1 + a2])
    for method in ["split", "reference"]:
        rgba = rs.integrate_rays(vol, tf, [[-1, 0.5, 0.5]], [[1, 0, 0]], method=method)
        assert np.abs(rgba[0] - want).max() < 1e-9, (method, rgba[0], want)


def test_automatic_transfer_function():
    vol = rs.Volume.load(ROOT / "tests" / "fixtures" / "ct-head-crop.nrrd")
    tf = rs.TransferFunction.auto(vol)
    d, a = tf.density, tf.absorption
    lo, hi = vol.value_range
    assert len(d) == 9 and lo <= d[0] < d[-1] <= hi and all(x < y for x, y in zip(d, d[1:]))
    # Absorption rises from 0 to 16 / (box diagonal); colour from viridis' first to last.
    b0, b1 = vol.bounds
    diag = math.dist(b0, b1)
    assert a[0] == 0.0 and a[-1] == pytest.approx(16 / diag) and all(x < y for x, y in zip(a, a[1:]))
    assert tf.color[0] == pytest.approx(
        [((0.267004 + 0.055) / 1.055) ** 2.4, 0.004874 / 12.92, ((0.329415 + 0.055) / 1.055) ** 2.4], rel=1e-4
    )
    # The crop holds no dominant background bin: the ramp runs from the 1st to the 99.9th
    # percentile (to within a histogram bin).
    values = np.asarray(vol.data, dtype=np.float64)
    assert abs((values < d[0]).mean() - 0.01) < 0.002 and abs((values > d[-1]).mean() - 0.001) < 0.001
    gray = rs.TransferFunction.auto(vol, "gray", opacity_scale=2.0)
    assert gray.density == d and all(c[0] == c[1] == c[2] for c in gray.color) and gray.opacity_scale == 2.0
    with pytest.raises(ValueError, match="viridis"):
        rs.TransferFunction.auto(vol, "rainbow")
    # A volume file is a scene: its TF is the automatic one.
    _vol, scene_tf, _cam, _opts = rs.load_scene(ROOT / "tests" / "fixtures" / "ct-head-crop.nrrd", size=(8, 8))
    assert scene_tf.density == d and scene_tf.absorption == a and scene_tf.color == tf.color


def test_builtin_colormaps_match_matplotlib():
    # The built-in maps are matplotlib's 256-entry tables (interpolated linearly), sampled at 65
    # points: exact there, within the documented bound between.
    mpl = pytest.importorskip("matplotlib")

    def to_srgb(y):
        return np.where(y <= 0.0031308, 12.92 * y, 1.055 * np.abs(y) ** (1 / 2.4) - 0.055)

    bounds = {"cividis": 0.01, "plasma": 0.0055}
    for name in ["viridis", "magma", "inferno", "plasma", "cividis", "gray", "bone"]:
        lut = mpl.colormaps[name](np.linspace(0, 1, 256))[:, :3]
        for samples, bound in [(65, 1e-6), (1001, bounds.get(name, 0.0025))]:
            tf = rs.TransferFunction.from_colormap(name, range=(0.0, 1.0), samples=samples)
            w = np.array(tf.density) * 255
            want = np.stack([np.interp(w, np.arange(256), lut[:, k]) for k in range(3)], axis=1)
            err = np.abs(to_srgb(np.array(tf.color)) - want).max()
            assert err < bound, (name, samples, err)
