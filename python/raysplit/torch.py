"""PyTorch adapter: ``raysplit.torch.render`` is differentiable (``loss.backward()``,
``torch.autograd.grad``) with respect to the voxels and the transfer function's control points,
through the exact adjoint of the split integrator (:func:`raysplit.render_vjp`), not through a
stepped approximation.

    import torch, raysplit as rs, raysplit.torch as rst
    img = rst.render(volume, density, absorption, color, camera, tolerance=1e-4)

``volume`` is a tensor of voxel values (nz, ny, nx), placed by the keywords ``spacing`` and
``origin`` as :class:`raysplit.Volume` places them, or an :class:`raysplit.Volume` itself (then
no gradient flows to the voxels, and the volume is not copied on every call: the way to fit a
transfer function to a large scan). ``density`` and ``absorption`` are (K,) tensors, ``color``
(K, 3); ``camera`` an :class:`raysplit.Camera`; the other keywords are those of
:func:`raysplit.render_vjp` (``method`` "split" or "reference", ``tolerance``, ``threads``, …).
The image is (H, W, 4) premultiplied linear RGBA, computed in float64 and returned in the
inputs' floating dtype (float64 or float32) on the volume's device (the work runs on the CPU).
Install with ``pip install "raysplit[torch]"``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from . import _raysplit as _rs

__all__ = ["render"]


def _host(t: torch.Tensor) -> np.ndarray:
    return t.detach().to("cpu", torch.float64).numpy()


def _tf(density: torch.Tensor, absorption: torch.Tensor, color: torch.Tensor) -> _rs.TransferFunction:
    return _rs.TransferFunction(
        density=_host(density).tolist(), absorption=_host(absorption).tolist(), color=_host(color).tolist()
    )


class _Render(torch.autograd.Function):
    """The image and its vector–Jacobian product (DESIGN §13). ``scene`` carries what is not
    differentiated: the camera, the options and how to make the :class:`raysplit.Volume`."""

    @staticmethod
    def forward(ctx, scene, volume, density, absorption, color):
        vol = scene["volume"](volume)
        tf = _tf(density, absorption, color)
        camera = scene["camera"]
        # The camera's pixel rays in float64 (`render` rounds its image to float32): the same
        # values `render_vjp` differentiates.
        o, d = (a.reshape(-1, 3) for a in camera.rays())
        rgba = _rs.integrate_rays(vol, tf, o, d, **scene["options"])
        ctx.scene = scene
        ctx.save_for_backward(volume, density, absorption, color)
        out = torch.from_numpy(np.ascontiguousarray(rgba.reshape(camera.height, camera.width, 4)))
        return out.to(scene["device"], scene["dtype"])

    @staticmethod
    def backward(ctx, g):
        scene = ctx.scene
        volume, density, absorption, color = ctx.saved_tensors
        vol = scene["volume"](volume)
        # Only the groups autograd asks for: the voxels' accumulators cost most of a small call.
        need = ctx.needs_input_grad
        wrt = [name for name, want in (("volume", need[1]), ("tf", any(need[2:]))) if want]
        tf = _tf(density, absorption, color)
        grads = _rs.render_vjp(vol, tf, scene["camera"], _host(g), wrt=wrt, **scene["options"])

        def back(a: np.ndarray, like: torch.Tensor) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(a)).to(like.device, like.dtype)

        d_volume = back(grads.volume, volume) if ctx.needs_input_grad[1] else None
        return (
            None,
            d_volume,
            back(grads.density, density) if ctx.needs_input_grad[2] else None,
            back(grads.absorption, absorption) if ctx.needs_input_grad[3] else None,
            back(grads.color, color) if ctx.needs_input_grad[4] else None,
        )


def _tensor(name: str, x: Any, shape_ok, want: str) -> torch.Tensor:
    t = x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x, np.float64))
    if not t.is_floating_point():
        t = t.to(torch.float64)
    if not shape_ok(tuple(t.shape)):
        raise ValueError(f"invalid {name}: shape {tuple(t.shape)}; expected {want}")
    return t


def render(
    volume: torch.Tensor | _rs.Volume,
    density: torch.Tensor,
    absorption: torch.Tensor,
    color: torch.Tensor,
    camera: _rs.Camera,
    *,
    spacing: tuple[float, float, float] | None = None,
    origin: tuple[float, float, float] | None = None,
    **options: Any,
) -> torch.Tensor:
    """The image of ``volume`` through the TF (``density``, ``absorption``, ``color``) and
    ``camera``, differentiable with respect to the four tensors (module docs)."""
    if not isinstance(camera, _rs.Camera):
        raise ValueError(f"invalid camera: expected a raysplit.Camera, got {type(camera).__name__}")
    density = _tensor("density", density, lambda s: len(s) == 1 and s[0] > 0, "(K,)")
    k = density.shape[0]
    absorption = _tensor("absorption", absorption, lambda s: s == (k,), f"({k},) like density")
    color = _tensor("color", color, lambda s: s == (k, 3), f"({k}, 3)")
    if isinstance(volume, _rs.Volume):
        if spacing is not None or origin is not None:
            raise ValueError("invalid spacing/origin: a raysplit.Volume has its own (give voxels as a tensor instead)")
        held = volume
        # A placeholder in the graph: no gradient for a volume given as a raysplit.Volume.
        volume = torch.zeros((), dtype=density.dtype, device=density.device)
        make = lambda _t: held  # noqa: E731
    else:
        volume = _tensor("volume", volume, lambda s: len(s) == 3, "(nz, ny, nx)")
        place = {"spacing": tuple(spacing or (1.0, 1.0, 1.0)), "origin": tuple(origin or (0.0, 0.0, 0.0))}
        make = lambda t: _rs.Volume(np.ascontiguousarray(_host(t)), **place)  # noqa: E731
    floats = [t.dtype for t in (volume, density, absorption, color)]
    dtype = torch.float64 if torch.float64 in floats else floats[0]
    options = {"method": "split", "tolerance": 1e-3, **options}
    if "wrt" in options:
        raise ValueError("invalid wrt: the torch adapter differentiates what requires grad (set requires_grad instead)")
    if options["method"] not in ("split", "reference"):
        # Checked here: the forward would render, the backward refuse.
        raise ValueError(f"invalid method: {options['method']!r}: gradients are available for split and reference only")
    if options.get("backend", "cpu") != "cpu":
        raise ValueError(f"invalid backend: {options['backend']!r}: gradients are computed on the CPU only")
    scene = {"volume": make, "camera": camera, "options": options, "dtype": dtype, "device": volume.device}
    return _Render.apply(scene, volume, density, absorption, color)
