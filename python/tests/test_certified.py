"""Certified quantised output: every channel of the 8/16-bit image equals the rounding of the
exact value, checked against the f64 reference integrated ray by ray."""

import pathlib
import subprocess

import numpy as np
import pytest

import raysplit as rs

ROOT = pathlib.Path(__file__).resolve().parents[2]


def quantised_reference(vol, tf, cam, bits, background):
    # Ground truth per ray in f64 (the image `rs.render` returns is float32, whose rounding
    # alone can move a value across a code boundary).
    o, d = cam.rays()
    rgba = rs.integrate_rays(vol, tf, o.reshape(-1, 3), d.reshape(-1, 3), method="reference")
    v = rgba[:, :3] + (1 - rgba[:, 3:4]) * np.asarray(background)
    v = np.clip(v, 0, 1)
    s = np.where(v <= 0.0031308, 12.92 * v, 1.055 * v ** (1 / 2.4) - 0.055)
    scale = 255 if bits == 8 else 65535
    return np.floor(s * scale + 0.5).astype(np.int64).reshape(cam.height, cam.width, 3)


def scenes():
    ml = rs.marschner_lobb(41)
    cols = [[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]]
    yield "ml-0.05", ml, rs.TransferFunction.peaks([0.25, 0.5, 0.75], 0.05, 40.0, cols), (0, 0, 0)
    yield "ml-0.002", ml, rs.TransferFunction.peaks([0.25, 0.5, 0.75], 0.002, 1000.0, cols), (0.2, 0.3, 0.4)
    rng = np.random.default_rng(7)
    grid = rs.Volume(rng.uniform(0, 1, (7, 8, 9)))
    tf = rs.TransferFunction(
        density=[0, 0.3, 0.5, 0.8], absorption=[0, 3, 0.5, 6], color=rng.uniform(0, 1, (4, 3)).tolist()
    )
    yield "random", grid, tf, (1, 1, 1)
    ct = rs.Volume.load(ROOT / "tests" / "fixtures" / "ct-head-crop.nrrd")
    yield "ct-crop", ct, rs.TransferFunction.auto(ct, "bone"), (0, 0, 0)


@pytest.mark.parametrize("bits", [8, 16])
def test_certified_equals_the_quantised_reference(bits):
    for name, vol, tf, bg in scenes():
        cam = rs.Camera.orbit(vol, yaw=35, pitch=20, width=48, height=40)
        img, info = rs.render_certified(vol, tf, cam, bits=bits, background=bg, tolerance=1e-3)
        assert img.dtype == (np.uint8 if bits == 8 else np.uint16) and img.shape == (40, 48, 3)
        want = quantised_reference(vol, tf, cam, bits, bg)
        wrong = np.argwhere(np.any(img.astype(np.int64) != want, axis=2))
        assert info["undecided"] == 0, (name, info)
        assert len(wrong) == 0, (name, bits, wrong[:5], info)
        # Refinement touched few rays; the bound image says which and how far.
        assert info["refined"] <= 0.4 * 48 * 40, (name, info["refined"])
        assert info["bound"].shape == (40, 48) and info["bound"].max() <= 1e-3
        assert (info["bound"] < info["bound"].max()).sum() == info["refined"] or info["refined"] == 0


def test_certified_png_from_the_cli_equals_python(tmp_path, raysplit_cli):
    cli = raysplit_cli
    image = pytest.importorskip("matplotlib.image")
    out = tmp_path / "c.png"
    r = subprocess.run(
        [cli, "render", "--certify", "--size", "40x30", "-o", out], capture_output=True, text=True, check=False
    )
    assert r.returncode == 0 and "certified 8-bit" in r.stderr and "0 undecided" in r.stderr, r.stderr
    vol, tf, cam, opts = rs.load_scene(None, size=(40, 30))
    img, _ = rs.render_certified(vol, tf, cam, tolerance=opts["tolerance"])
    assert np.array_equal(np.rint(image.imread(out)[..., :3] * 255).astype(np.uint8), img)
    # .npy: the floats certified and, beside them, each pixel's bound.
    npy = tmp_path / "c.npy"
    r = subprocess.run(
        [cli, "render", "--certify", "--size", "40x30", "-o", npy], capture_output=True, text=True, check=False
    )
    assert r.returncode == 0, r.stderr
    rgba, bound = np.load(npy), np.load(tmp_path / "c.bound.npy")
    assert rgba.shape == (30, 40, 4) and bound.shape == (30, 40) and bound.dtype == np.float64
    refined = int(r.stderr.split(" rays refined")[0].rsplit(" ", 1)[1])
    assert (bound < bound.max()).sum() == refined and bound.max() <= opts["tolerance"]
    r = subprocess.run(
        [cli, "render", "--certify", "--method", "stepping", "-o", out], capture_output=True, text=True, check=False
    )
    assert r.returncode == 1 and "stepping" in r.stderr


def test_certified_refuses_what_it_cannot_bound():
    vol = rs.marschner_lobb(9)
    tf = rs.TransferFunction.peaks([0.5], 0.1, 10.0, [1, 1, 1])
    cam = rs.Camera.orbit(vol, width=8, height=8)
    for kw, needle in [
        ({"method": "stepping"}, "stepping"),
        ({"method": "preintegrated"}, "preintegrated"),
        ({"bits": 12}, "bits"),
        ({"background": (2, 0, 0)}, "background"),
        ({"backend": "gpu"}, "CPU"),
    ]:
        with pytest.raises(ValueError, match=needle):
            rs.render_certified(vol, tf, cam, **kw)
