"""raysplit — direct volume rendering with controlled precision by analytic ray splitting.

Quick start::

    import raysplit as rs
    vol = rs.marschner_lobb(128)
    tf = rs.TransferFunction.peaks([0.25, 0.5, 0.75], 0.05, 40.0,
                                   [[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]])
    cam = rs.Camera.orbit(vol, yaw=30, pitch=25, width=512, height=512)
    img = rs.render(vol, tf, cam, method="split", tolerance=1e-3)   # (512, 512, 4) float32
    rs.save_image("ml.png", img)

Images are premultiplied linear RGBA; :func:`to_srgb8` and :func:`save_image` composite them
over a background and encode sRGB.
"""

from __future__ import annotations

import copyreg

from . import metrics
from ._raysplit import (
    REFERENCE_TOLERANCE,
    Camera,
    Gradients,
    TransferFunction,
    Volume,
    cpu_info,
    gpu_info,
    integrate_brick,
    integrate_rays,
    integrate_rays_vjp,
    load_scene,
    marschner_lobb,
    render,
    render_certified,
    render_vjp,
    save_image,
    to_srgb8,
)
from .viewer import Viewer, view


# Cameras and transfer functions pickle (for worker processes: multiprocessing, Dask) by their
# constructors' arguments.
def _camera(eye, target, up, fov_y, view_height, width, height):
    if view_height is None:
        return Camera(eye=eye, target=target, up=up, fov_y=fov_y, width=width, height=height)
    return Camera.orthographic(eye=eye, target=target, up=up, view_height=view_height, width=width, height=height)


def _transfer_function(density, absorption, color, opacity_scale):
    return TransferFunction(density=density, absorption=absorption, color=color, opacity_scale=opacity_scale)


copyreg.pickle(Camera, lambda c: (_camera, (c.eye, c.target, c.up, c.fov_y, c.view_height, c.width, c.height)))
copyreg.pickle(TransferFunction, lambda t: (_transfer_function, (t.density, t.absorption, t.color, t.opacity_scale)))

METHODS = ("split", "stepping", "reference", "preintegrated", "scale_invariant", "isosurfaces")
"""The integration methods available in this build."""

GPU_METHODS = ("split", "stepping")
"""The methods ``backend="gpu"`` implements."""

__all__ = [
    "GPU_METHODS",
    "METHODS",
    "REFERENCE_TOLERANCE",
    "Camera",
    "Gradients",
    "TransferFunction",
    "Viewer",
    "Volume",
    "cpu_info",
    "gpu_info",
    "integrate_brick",
    "integrate_rays",
    "integrate_rays_vjp",
    "load_scene",
    "marschner_lobb",
    "metrics",
    "render",
    "render_certified",
    "render_vjp",
    "save_image",
    "to_srgb8",
    "view",
]
