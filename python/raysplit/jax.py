"""JAX adapter: ``raysplit.jax.render`` is differentiable (``jax.grad``, ``jax.vjp``) with
respect to the voxels and the transfer function's control points, through the exact adjoint
of the split integrator (:func:`raysplit.render_vjp`), not through a stepped approximation.

    import jax, jax.numpy as jnp, raysplit as rs, raysplit.jax as rsj
    img = rsj.render(volume, density, absorption, color, camera, tolerance=1e-4)

``volume`` (nz, ny, nx), ``density`` and ``absorption`` (K,), ``color`` (K, 3) are arrays (float64
with ``jax_enable_x64``, else float32); ``camera`` an :class:`raysplit.Camera`; the keywords are
those of :func:`raysplit.render_vjp` (``method`` "split" or "reference", ``tolerance``, ``wrt``, …)
plus ``spacing`` and ``origin`` of the grid. JAX cannot tell the adapter which arguments a
:func:`jax.grad` differentiates: ``wrt="tf"`` skips the voxels' gradients (they come back as
zeros), which makes a TF fit's backward pass cheaper (1.7–2.8× on the CT head). The image is
(H, W, 4) premultiplied RGBA in the volume's dtype, computed in float64. The render runs on the CPU through :func:`jax.pure_callback`, so it works
under :func:`jax.jit` too. Install with ``pip install "raysplit[jax]"``.
"""

from __future__ import annotations

import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import _raysplit as _rs

__all__ = ["render"]


def _scene(volume, density, absorption, color, spacing, origin):
    vol = _rs.Volume(np.ascontiguousarray(volume, dtype=np.float64), spacing=spacing, origin=origin)
    tf = _rs.TransferFunction(
        density=np.asarray(density, np.float64).tolist(),
        absorption=np.asarray(absorption, np.float64).tolist(),
        color=np.asarray(color, np.float64).tolist(),
    )
    return vol, tf


def render(
    volume: Any,
    density: Any,
    absorption: Any,
    color: Any,
    camera: _rs.Camera,
    *,
    spacing: tuple[float, float, float] = (1.0, 1.0, 1.0),
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
    **options: Any,
) -> jax.Array:
    """The image of ``volume`` through the TF (``density``, ``absorption``, ``color``) and
    ``camera``, differentiable with respect to the four arrays."""
    options = {"method": "split", "tolerance": 1e-3, **options}
    if isinstance(options.get("wrt"), list):
        options["wrt"] = tuple(options["wrt"])  # hashable: the options are a static argument
    return _render(
        tuple(spacing), tuple(origin), camera, tuple(sorted(options.items())), volume, density, absorption, color
    )


@functools.partial(jax.custom_vjp, nondiff_argnums=(0, 1, 2, 3))
def _render(spacing, origin, camera, options, volume, density, absorption, color):
    out, _ = _forward(spacing, origin, camera, options, volume, density, absorption, color)
    return out


def _shape(camera, dtype):
    return jax.ShapeDtypeStruct((camera.height, camera.width, 4), dtype)


def _forward(spacing, origin, camera, options, volume, density, absorption, color):
    dtype = jnp.result_type(volume)

    def host(volume, density, absorption, color):
        # The camera's pixel rays in float64 (`render` rounds its image to float32): the same
        # values `render_vjp` differentiates.
        vol, tf = _scene(volume, density, absorption, color, spacing, origin)
        o, d = (a.reshape(-1, 3) for a in camera.rays())
        rgba = _rs.integrate_rays(vol, tf, o, d, **{k: v for k, v in options if k != "wrt"})
        return np.asarray(rgba.reshape(camera.height, camera.width, 4), dtype=dtype)

    out = jax.pure_callback(host, _shape(camera, dtype), volume, density, absorption, color)
    return out, (volume, density, absorption, color)


def _backward(spacing, origin, camera, options, residuals, g):
    volume, density, absorption, color = residuals

    def host(volume, density, absorption, color, g):
        vol, tf = _scene(volume, density, absorption, color, spacing, origin)
        grads = _rs.render_vjp(vol, tf, camera, np.asarray(g, np.float64), **dict(options))
        # A group `wrt` left out gets zeros.
        return tuple(
            np.zeros(np.shape(x), x.dtype) if got is None else np.asarray(got, x.dtype)
            for got, x in zip(
                (grads.volume, grads.density, grads.absorption, grads.color), (volume, density, absorption, color)
            )
        )

    shapes = tuple(jax.ShapeDtypeStruct(np.shape(a), jnp.result_type(a)) for a in residuals)
    return jax.pure_callback(host, shapes, volume, density, absorption, color, g)


_render.defvjp(_forward, _backward)
