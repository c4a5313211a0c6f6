"""backend="gpu" through the Python API: parity with the CPU reference, the same conventions
(shapes, dtypes, row order), errors by name. Skips without a GPU adapter unless
RAYSPLIT_REQUIRE_GPU is set (CI sets it and runs these on Mesa's lavapipe)."""

import os

import numpy as np
import pytest

import raysplit as rs


@pytest.fixture(scope="module")
def gpu():
    try:
        return rs.gpu_info()
    except RuntimeError as e:
        if os.environ.get("RAYSPLIT_REQUIRE_GPU"):
            raise
        pytest.skip(f"no GPU adapter: {e}")


def test_gpu_info_names_the_adapter(gpu):
    assert isinstance(gpu, str) and gpu


@pytest.mark.parametrize("kw", [{}, {"quadrature": "simpson", "samples": 10}])
def test_split_matches_the_reference(gpu, peaks_tf, kw):
    vol = rs.marschner_lobb(33)
    cam = rs.Camera.orbit(vol, yaw=30, pitch=25, width=40, height=30)
    ref = rs.render(vol, peaks_tf, cam, method="reference")
    img = rs.render(vol, peaks_tf, cam, backend="gpu", tolerance=1e-3, **kw)
    assert img.shape == (30, 40, 4) and img.dtype == np.float32
    assert ref.max() > 0.1
    # ε = 1e-3 is the bound on every channel; f32 positions add a little on top.
    assert np.abs(img - ref).max() < 1.2e-3


def test_stepping_matches_cpu_stepping(gpu, peaks_tf):
    vol = rs.marschner_lobb(24)
    cam = rs.Camera.orbit(vol, yaw=-40, pitch=10, width=24, height=24)
    cpu = rs.render(vol, peaks_tf, cam, method="stepping", step=0.5)
    img = rs.render(vol, peaks_tf, cam, method="stepping", step=0.5, backend="gpu")
    assert np.abs(img - cpu).max() < 1e-4


def test_integrate_rays_on_the_gpu(gpu, constant_scene):
    vol, tf = constant_scene
    # Along x through the constant box [0, 3]: α = 1 − e^{−0.8·3}, C = c·α.
    rgba = rs.integrate_rays(
        vol, tf, [[-1, 1, 0.5], [-1, 5, 0.5]], [[2, 0, 0], [1, 0, 0]], method="split", backend="gpu"
    )
    assert rgba.shape == (2, 4) and rgba.dtype == np.float64
    a = 1 - np.exp(-2.4)
    np.testing.assert_allclose(rgba[0], [0.2 * a, 0.4 * a, 0.6 * a, a], atol=1e-5)
    np.testing.assert_array_equal(rgba[1], 0.0)  # misses the box


def test_row_zero_is_the_top(gpu):
    # Only the top half of the volume (z > 0.5) absorbs; looking along −y with z up.
    data = np.zeros((8, 8, 8), np.float32)
    data[4:] = 1.0
    vol = rs.Volume(data)
    tf = rs.TransferFunction(density=[0, 1], absorption=[0, 5], color=[[1, 1, 1]] * 2)
    cam = rs.Camera(eye=(3.5, 30, 3.5), target=(3.5, 3.5, 3.5), up=(0, 0, 1), fov_y=20, width=16, height=16)
    img = rs.render(vol, tf, cam, backend="gpu")
    assert img[2, 8, 3] > 0.5 and img[13, 8, 3] < 0.05
    np.testing.assert_allclose(img, rs.render(vol, tf, cam), atol=1e-3)


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"method": "preintegrated"}, "method"),
        ({"method": "isosurfaces", "isovalues": [0.5]}, "method"),
        ({"shading": True}, "shading"),
        ({"emission": "direct"}, "emission"),
        ({"tolerance": -1.0}, "tolerance"),
    ],
)
def test_unsupported_options_raise_by_name(constant_scene, kw, match):
    vol, tf = constant_scene
    cam = rs.Camera.orbit(vol, width=4, height=4)
    with pytest.raises(ValueError, match=match):
        rs.render(vol, tf, cam, backend="gpu", **kw)
