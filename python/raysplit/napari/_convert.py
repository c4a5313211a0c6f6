"""napari's state as raysplit's: an Image layer as a volume and a TF, napari's camera as an
:class:`raysplit.Camera`. Plain functions (no Qt), so they can be tested and reused."""

from __future__ import annotations

import math

import numpy as np

#: Control points of the TF made from a layer's colormap (as many as the automatic TF has: each one
#: splits every cell a ray crosses, so more cost time).
TF_POINTS = 9
#: The default absorption at the upper contrast limit, in units of 1 / (the volume's diagonal):
#: a ray through the whole volume at that value has this optical depth.
SIGMA_DIAGONALS = 8.0


def volume_from_layer(layer):
    """The :class:`raysplit.Volume` of a 3D Image layer: its data (z, y, x), ``spacing`` its
    ``scale`` and ``origin`` its ``translate``, both reversed into raysplit's (x, y, z)."""
    import raysplit as rs

    data = np.asarray(layer.data)
    if data.ndim != 3:
        raise ValueError(f"layer {layer.name!r}: raysplit renders 3D Image layers, this one has {data.ndim} dimensions")
    if getattr(layer, "rgb", False):
        raise ValueError(f"layer {layer.name!r}: an RGB layer has no scalar values to render")
    if data.dtype not in (np.uint8, np.uint16, np.int16, np.float32, np.float64):
        data = data.astype(np.float32)
    scale = [float(s) for s in layer.scale]
    translate = [float(t) for t in layer.translate]
    return rs.Volume(np.ascontiguousarray(data), spacing=tuple(scale[::-1]), origin=tuple(translate[::-1]))


def _linear(c):
    """sRGB-encoded [0, 1] (napari's colormaps) → linear (raysplit's TF colours)."""
    c = np.clip(np.asarray(c, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def diagonal(volume) -> float:
    lo, hi = volume.bounds if hasattr(volume, "bounds") else ((0, 0, 0), (1, 1, 1))
    return float(np.linalg.norm(np.subtract(hi, lo))) or 1.0


def tf_from_layer(layer, sigma: float | None = None, volume=None, floor: float | None = None):
    """A :class:`raysplit.TransferFunction` from an Image layer: :data:`TF_POINTS` points from
    the lower to the upper contrast limit, coloured by the layer's colormap (sRGB → linear),
    absorption rising linearly from 0 to ``sigma`` times the colormap's alpha and the layer's
    opacity. ``sigma`` defaults to :data:`SIGMA_DIAGONALS` / the volume's diagonal.

    ``floor``: values up to it absorb nothing (the top of the volume's background,
    :meth:`raysplit.Volume.background`). napari's default contrast limits span the whole data
    range, air included; a TF absorbing there would fill the empty space with fog and leave
    no cell to skip. Where ``floor`` lies between the limits, the absorption rises from 0 at
    ``floor`` instead, the colours still following the colormap over the limits."""
    import raysplit as rs

    lo, hi = (float(v) for v in layer.contrast_limits)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"layer {layer.name!r}: contrast limits {lo}, {hi} are not finite")
    if hi <= lo:
        hi = lo + max(abs(lo), 1.0) * 1e-6
    if sigma is None:
        sigma = SIGMA_DIAGONALS / (diagonal(volume) if volume is not None else 1.0)
    if not (math.isfinite(sigma) and sigma >= 0):
        raise ValueError(f"sigma: {sigma} must be a finite number ≥ 0")
    if floor is not None and not math.isfinite(floor):
        raise ValueError(f"floor: {floor} must be a finite number or None")
    start = floor if floor is not None and lo < floor < hi else lo
    density = start + np.linspace(0.0, 1.0, TF_POINTS) * (hi - start)
    density[-1] = hi
    t = (density - lo) / (hi - lo)
    rgba = np.asarray(layer.colormap.map(t), dtype=np.float64).reshape(TF_POINTS, 4)
    opacity = float(layer.opacity)
    rise = (density - start) / (hi - start)
    return rs.TransferFunction(
        density=list(density),
        absorption=list(sigma * opacity * rgba[:, 3] * rise),
        color=_linear(rgba[:, :3]).tolist(),
    )


def camera_from_napari(camera, canvas_size, width: int, height: int, volume=None):
    """The :class:`raysplit.Camera` that sees what napari's 3D ``camera`` shows on a canvas of
    ``canvas_size`` (height, width) pixels, as a ``width`` × ``height`` image.

    napari (vispy) looks at ``center`` along ``view_direction`` with ``up_direction`` up, all in
    (z, y, x) world order; ``zoom`` is canvas pixels per world unit across the canvas's smaller
    side; ``perspective`` is the field of view in degrees across that side (0: orthographic).
    The eye sits where vispy puts it (perspective: half that side's extent over tan(fov / 2)
    from the centre; orthographic: outside the volume). With napari's default axes the image
    is napari's view mirrored left to right (:func:`mirrored`)."""
    import raysplit as rs

    ch, cw = (float(v) for v in canvas_size)
    if not (ch > 0 and cw > 0 and camera.zoom > 0):
        raise ValueError(f"canvas size {canvas_size} and zoom {camera.zoom} must be > 0")
    target = np.asarray(camera.center, dtype=np.float64)[::-1]
    forward = np.asarray(camera.view_direction, dtype=np.float64)[::-1]
    up = np.asarray(camera.up_direction, dtype=np.float64)[::-1]
    forward /= np.linalg.norm(forward)
    # The world extent across the canvas's smaller side, and across its height.
    extent = min(ch, cw) / float(camera.zoom)
    view_height = extent * (ch / min(ch, cw))
    fov = float(camera.perspective)
    size = {"width": int(width), "height": int(height)}
    if fov > 0:
        dist = 0.5 * extent / math.tan(math.radians(fov) / 2)
        eye = target - forward * dist
        fov_y = math.degrees(2 * math.atan(math.tan(math.radians(fov) / 2) * (ch / min(ch, cw))))
        return rs.Camera(eye=tuple(eye), target=tuple(target), up=tuple(up), fov_y=fov_y, **size)
    reach = diagonal(volume) if volume is not None else extent
    if volume is not None:
        lo, hi = volume.bounds
        reach += float(np.linalg.norm(target - 0.5 * (np.asarray(lo) + np.asarray(hi))))
    eye = target - forward * 2 * reach
    return rs.Camera.orthographic(eye=tuple(eye), target=tuple(target), up=tuple(up), view_height=view_height, **size)


def mirrored(camera) -> bool:
    """Whether raysplit's image of napari's view is napari's mirrored left to right: where
    napari's axes are right-handed in its (z, y, x) order (its default: z towards the viewer,
    y down, x right), they are left-handed in raysplit's (x, y, z)."""
    try:
        from napari.utils.camera_orientations import Handedness
    except ImportError:  # pragma: no cover - older napari: its default axes
        return True
    return camera.handedness == Handedness.RIGHT
