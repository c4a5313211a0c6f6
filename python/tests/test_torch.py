"""The PyTorch adapter (DESIGN §13): `raysplit.torch.render` through `torch.autograd.gradcheck`
in float64 against the `reference`; float32; a `raysplit.Volume` given as is; bad input.
Skips where PyTorch is not installed (it is not in the required test set)."""

import numpy as np
import pytest

import raysplit as rs

from . import test_gradients

torch = pytest.importorskip("torch")
rst = pytest.importorskip("raysplit.torch")

RNG = np.random.default_rng(11)


def small_scene():
    return test_gradients.small_scene(RNG)


def tensors(data, tf, dtype=torch.float64):
    return (
        torch.tensor(data, dtype=dtype, requires_grad=True),
        *(torch.tensor(tf[k], dtype=dtype, requires_grad=True) for k in ("density", "absorption", "color")),
    )


def test_gradcheck_against_the_reference():
    data, tf, cam = small_scene()
    args = tensors(data, tf)

    def f(volume, density, absorption, color):
        return rst.render(volume, density, absorption, color, cam, method="reference")

    img = f(*args)
    assert img.shape == (5, 6, 4) and img.dtype == torch.float64
    want = rs.render(rs.Volume(data), rs.TransferFunction(**tf), cam, method="reference")
    np.testing.assert_allclose(img.detach().numpy(), want, rtol=1e-6, atol=1e-7)
    # The reference is exact to ~1e-9: steps of 1e-5 see its rounding at the 1e-4 level.
    assert torch.autograd.gradcheck(f, args, eps=1e-5, atol=1e-5, rtol=1e-4)


def test_backward_is_render_vjp():
    data, tf, cam = small_scene()
    volume, density, absorption, color = tensors(data, tf)
    w = RNG.normal(size=(5, 6, 4))
    img = rst.render(volume, density, absorption, color, cam, tolerance=1e-5)
    (img * torch.from_numpy(w)).sum().backward()
    g = rs.render_vjp(rs.Volume(data), rs.TransferFunction(**tf), cam, w, tolerance=1e-5)
    for got, want in ((volume, g.volume), (density, g.density), (absorption, g.absorption), (color, g.color)):
        np.testing.assert_array_equal(got.grad.numpy(), want)


def test_only_what_requires_grad_is_computed():
    # The TF's gradients alone when the voxels do not require grad, and the other way round:
    # the same values as with everything (render_vjp's wrt keeps their bits).
    data, tf, cam = small_scene()
    w = RNG.normal(size=(5, 6, 4))
    full = rs.render_vjp(rs.Volume(data), rs.TransferFunction(**tf), cam, w, tolerance=1e-5)
    volume, density, absorption, color = tensors(data, tf)
    volume.requires_grad_(False)
    (rst.render(volume, density, absorption, color, cam, tolerance=1e-5) * torch.from_numpy(w)).sum().backward()
    assert volume.grad is None
    for got, want in ((density, full.density), (absorption, full.absorption), (color, full.color)):
        np.testing.assert_array_equal(got.grad.numpy(), want)
    volume, density, absorption, color = tensors(data, tf)
    for t in (density, absorption, color):
        t.requires_grad_(False)
    (rst.render(volume, density, absorption, color, cam, tolerance=1e-5) * torch.from_numpy(w)).sum().backward()
    np.testing.assert_array_equal(volume.grad.numpy(), full.volume)
    with pytest.raises(ValueError, match="wrt"):
        rst.render(volume, density, absorption, color, cam, wrt="tf")


def test_float32_and_a_raysplit_volume():
    data, tf, cam = small_scene()
    _, density, absorption, color = tensors(data, tf, torch.float32)
    vol = rs.Volume(data, spacing=(1.0, 0.9, 1.1))
    img = rst.render(vol, density, absorption, color, cam)
    assert img.dtype == torch.float32
    img.sum().backward()
    g = rs.render_vjp(vol, rs.TransferFunction(**tf), cam, np.ones((5, 6, 4)))
    np.testing.assert_allclose(color.grad.numpy(), g.color, rtol=1e-6)
    # The same volume as voxels placed by the keywords.
    v = torch.tensor(data, requires_grad=True)
    img2 = rst.render(
        v,
        density.detach().double(),
        absorption.detach().double(),
        color.detach().double(),
        cam,
        spacing=(1.0, 0.9, 1.1),
    )
    np.testing.assert_allclose(img2.detach().numpy(), img.detach().numpy(), rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"volume": np.zeros((4, 5))}, "volume"),
        ({"absorption": [1.0, 2.0]}, "absorption"),
        ({"color": np.zeros((4, 2))}, "color"),
        ({"method": "stepping"}, "method"),
        ({"backend": "gpu"}, "backend"),
        ({"camera": "front"}, "camera"),
    ],
)
def test_bad_input_names_the_field(change, field):
    data, tf, cam = small_scene()
    args = dict(zip(("volume", "density", "absorption", "color"), tensors(data, tf)), camera=cam)
    args.update(change)
    with pytest.raises(ValueError, match=field):
        img = rst.render(**args)
        img.sum().backward()
