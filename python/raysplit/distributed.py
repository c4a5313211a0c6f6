"""Bricked rendering: the image of a volume too large for one process, rendered brick by brick
(on a Dask cluster or in this process) and equal to what :func:`raysplit.render` gives for the
whole volume.

Why it is exact. The bricks partition the volume's *cells*; each brick holds the vertices of its
cells (one shared vertex layer with each neighbour, the ghost layer trilinear interpolation
needs), so inside every cell the values, and so the split points, are the whole volume's.

Visibility order. Along a ray from the eye every coordinate moves monotonically, so the number
of brick slabs between a brick and the eye's slab, summed over the three axes, grows by one at
each brick face the ray crosses (for an orthographic camera: ``Σ sign(d_a) · i_a``). Sorting the
bricks by it gives one front-to-back order valid for every pixel; bricks with the same value
(a *wave*) never share a ray.

Two schedules. ``"waves"`` (the default) integrates the bricks wave after wave, each ray
continuing in the next brick from the state the last one left (:func:`raysplit.integrate_brick`:
the whole volume's ray set-up, cell walk and error budget), so the image is the whole volume's
bit for bit, whatever the bricks, and rays that terminate early are not traced further: a brick
none of whose rays is still alive is not even read. ``"independent"`` integrates every brick at
once, each to ``ε / K`` where ``K = 1 + Σ_a (n_a − 1)`` is the most bricks one ray crosses, and
composites the pieces front to back (``C = C_front + (1 − A_front) C_back``): all bricks in
parallel, within ``ε`` of the exact integral but not bit-identical across brick layouts.

Rays lying in a face shared by two bricks belong to the brick on the face's far side (the one
the whole volume's cell walk uses: ``floor`` of the coordinate), so no ray is counted twice.
"""

from __future__ import annotations

import collections
import functools
import itertools
import math
import os
import pathlib
import sys
from dataclasses import dataclass

import numpy as np

from . import _raysplit as rs

# What dask.distributed raises when the scheduler or the client's connection is gone.
_CLUSTER_GONE = {
    "CancelledError",
    "FutureCancelledError",
    "CommClosedError",
    "ClosedClientError",
    "TimeoutError",
    "KilledWorker",
}

# Methods whose integral splits exactly at brick faces (stepping restarts its samples at each
# brick's entry, so its bricked image would be another sampling, not the same image).
BRICKABLE = ("split", "reference")


@dataclass(frozen=True)
class Brick:
    """One brick: cells ``[lo, hi)`` per axis in (x, y, z) order, so vertices ``lo..hi``."""

    index: tuple[int, int, int]
    lo: tuple[int, int, int]
    hi: tuple[int, int, int]
    #: The next brick's ``hi`` per axis (its own ``hi`` where it is the last).
    next_hi: tuple[int, int, int] = (0, 0, 0)

    def vertex_slices(self) -> tuple[slice, slice, slice]:
        """The numpy (z, y, x) slices of the brick's vertices, ghost layer included."""
        return tuple(slice(self.lo[a], self.hi[a] + 1) for a in (2, 1, 0))


def _cuts(cells: int, size: int) -> list[int]:
    return [*range(0, cells, size), cells]


def plan_bricks(shape, brick) -> tuple[list[Brick], tuple[int, int, int]]:
    """Bricks of ``brick = (bz, by, bx)`` cells (the last per axis may be smaller) over a volume
    of numpy ``shape = (nz, ny, nx)`` vertices; returns the bricks and their count per axis (x, y, z)."""
    if len(shape) != 3 or min(shape) < 2:
        raise ValueError(f"shape {tuple(shape)}: a volume needs at least 2 vertices per axis")
    try:
        bz, by, bx = (int(b) for b in brick)
    except (TypeError, ValueError):
        raise ValueError(f"brick {brick!r}: expected three whole numbers (nz, ny, nx) of cells") from None
    if min(bz, by, bx) < 1:
        raise ValueError(f"brick {brick!r}: every side needs at least one cell")
    cells = (shape[2] - 1, shape[1] - 1, shape[0] - 1)
    cuts = [_cuts(c, b) for c, b in zip(cells, (bx, by, bz))]

    def nxt(c, i):
        return c[min(i + 2, len(c) - 1)]

    bricks = [
        Brick(
            (i, j, k),
            (cuts[0][i], cuts[1][j], cuts[2][k]),
            (cuts[0][i + 1], cuts[1][j + 1], cuts[2][k + 1]),
            (nxt(cuts[0], i), nxt(cuts[1], j), nxt(cuts[2], k)),
        )
        for k in range(len(cuts[2]) - 1)
        for j in range(len(cuts[1]) - 1)
        for i in range(len(cuts[0]) - 1)
    ]
    return bricks, tuple(len(c) - 1 for c in cuts)


def max_bricks_per_ray(counts) -> int:
    """The most bricks one straight ray can cross: ``1 + Σ (n_a − 1)``."""
    return 1 + sum(n - 1 for n in counts)


def _visibility_key(counts, cuts_world, camera):
    """The brick → wave number function of the module docstring's visibility order."""
    if camera.view_height is not None:  # orthographic: parallel rays
        d = np.asarray(camera.target, float) - np.asarray(camera.eye, float)
        sign = np.sign(d)
        return lambda b: int(sum(sign[a] * b.index[a] for a in range(3)))
    eye = np.asarray(camera.eye, float)
    # The eye's slab per axis: −1 below the first boundary, n above the last.
    slab = [int(np.searchsorted(cuts_world[a][1:-1], eye[a], side="right")) for a in range(3)]
    for a in range(3):
        if eye[a] < cuts_world[a][0]:
            slab[a] = -1
        elif eye[a] > cuts_world[a][-1]:
            slab[a] = counts[a]
    return lambda b: sum(abs(b.index[a] - slab[a]) for a in range(3))


def visibility_order(bricks, counts, cuts_world, camera) -> list[Brick]:
    """``bricks`` front to back for every ray of ``camera``; ``cuts_world[a]`` are the world
    coordinates of the slab boundaries along axis ``a``."""
    return sorted(bricks, key=_visibility_key(counts, cuts_world, camera))


def visibility_waves(bricks, counts, cuts_world, camera) -> list[list[Brick]]:
    """:func:`visibility_order` cut into waves: the bricks of one wave share no ray, and every
    brick a ray meets before one of a wave lies in an earlier wave."""
    key = _visibility_key(counts, cuts_world, camera)
    return [list(g) for _, g in itertools.groupby(sorted(bricks, key=key), key=key)]


def composite_over(acc: np.ndarray, piece) -> None:
    """``acc ← acc over piece``: front-to-back premultiplied compositing, in place, of a brick's
    ``(y0, x0, rgba)`` into its footprint."""
    y0, x0, rgba = piece
    view = acc[y0 : y0 + rgba.shape[0], x0 : x0 + rgba.shape[1]]
    view += (1.0 - view[..., 3:4]) * rgba


def footprint(camera, lo, hi, margin=2):
    """The pixel rectangle ``(y0, y1, x0, x1)`` (half-open) holding every pixel whose ray can meet
    the world box ``[lo, hi]``: its corners projected through the camera's own pixel rays (a
    box straddling the eye's plane gets the whole frame), widened by ``margin`` pixels for
    rounding. Rays outside it miss the box, so they are not traced at all."""
    w, h = camera.width, camera.height
    full = (0, h, 0, w)
    if w < 2 or h < 2:
        return full
    (o00, d00), (o10, d10), (o01, d01) = camera.ray(0, 0), camera.ray(w - 1, 0), camera.ray(0, h - 1)
    o00, d00, o10, d10, o01, d01 = (np.asarray(v, float) for v in (o00, d00, o10, d10, o01, d01))
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])], float)
    if camera.view_height is not None:  # parallel rays: origins move across the image plane
        fwd = d00 / np.linalg.norm(d00)
        ax, ay = (o10 - o00) / (w - 1), (o01 - o00) / (h - 1)
        rel = corners - o00
    else:  # pinhole: directions scaled to unit depth move across the plane at depth 1
        fwd = (np.asarray(camera.target, float) - o00) / np.linalg.norm(np.asarray(camera.target, float) - o00)
        p00, p10, p01 = (d / np.dot(d, fwd) for d in (d00, d10, d01))
        ax, ay = (p10 - p00) / (w - 1), (p01 - p00) / (h - 1)
        depth = (corners - o00) @ fwd
        if depth.min() <= 1e-9 * max(1.0, np.abs(depth).max()):
            return full
        rel = (corners - o00) / depth[:, None] - p00
    xs = rel @ ax / np.dot(ax, ax)
    ys = rel @ ay / np.dot(ay, ay)
    x0, x1 = math.floor(xs.min()) - margin, math.ceil(xs.max()) + margin + 1
    y0, y1 = math.floor(ys.min()) - margin, math.ceil(ys.max()) + margin + 1
    return (max(0, y0), min(h, max(0, y1)), max(0, x0), min(w, max(0, x1)))


def render_brick(block, brick: Brick, dims, spacing, origin, tf, camera, tolerance, options):
    """The premultiplied RGBA float64 of every pixel's ray inside ``brick``, whose vertices
    ``block`` holds (numpy (z, y, x)); ``dims`` the whole volume's vertices (x, y, z). Returns
    ``(y0, x0, rgba)``: the brick's screen footprint (:func:`footprint`) and its pixels."""
    spacing = np.asarray(spacing, float)
    origin = np.asarray(origin, float)
    lo = origin + np.asarray(brick.lo, float) * spacing
    hi = origin + np.asarray(brick.hi, float) * spacing
    y0, y1, x0, x1 = footprint(camera, lo, hi)
    out = np.zeros((max(0, y1 - y0), max(0, x1 - x0), 4))
    if out.size == 0:
        return y0, x0, out
    vol = rs.Volume(np.ascontiguousarray(block), spacing=tuple(spacing), origin=tuple(lo), **options.pop("volume", {}))
    o, d = _camera_rays(camera)
    o = o[y0:y1, x0:x1].reshape(-1, 3)
    d = d[y0:y1, x0:x1].reshape(-1, 3)
    keep = np.ones(len(o), bool)
    # A ray lying in a face this brick shares with the next brick belongs to that next brick:
    # every ray the next brick's box takes (its low face closed, and a ray within rounding of it
    # put on it, as the core's `face_snap` does: the same f64 operations here) is dropped here.
    eps64 = np.finfo(np.float64).eps
    for a in range(3):
        if brick.hi[a] < dims[a] - 1:
            x = o[:, a]
            g = (x - hi[a]) / spacing[a]
            tol = 16.0 * eps64 * ((np.abs(x) + abs(hi[a])) / spacing[a] + (brick.next_hi[a] - brick.hi[a]))
            keep &= ~((d[:, a] == 0) & ((g >= 0) | (np.abs(g) <= tol)))
    # Rays in 16×16 tiles, as `render` orders an image's: the core takes a list in runs of 256,
    # and neighbouring rays meet the same cells while their corners are in cache (1.4× faster
    # than rows on a 513³ volume).
    tiles = _tile_order(y1 - y0, x1 - x0)
    sel = tiles[keep[tiles]]
    flat = out.reshape(-1, 4)
    if len(sel):
        flat[sel] = rs.integrate_rays(vol, tf, o[sel], d[sel], tolerance=tolerance, **options)
    return y0, x0, out


_RAYS: dict = {}


def _camera_rays(camera):
    """``camera.rays()``, kept for the last camera: a process renders many bricks of one frame."""
    key = (
        tuple(camera.eye),
        tuple(camera.target),
        tuple(camera.up),
        camera.fov_y,
        camera.view_height,
        camera.width,
        camera.height,
    )
    if key not in _RAYS:
        _RAYS.clear()
        _RAYS[key] = camera.rays()
    return _RAYS[key]


def _tile_order(h, w, t=16):
    """The pixel indices of an ``h × w`` image, 16×16 tile after tile, row-major inside each."""
    idx = np.full((-(-h // t) * t, -(-w // t) * t), -1)
    idx[:h, :w] = np.arange(h * w).reshape(h, w)
    order = idx.reshape(idx.shape[0] // t, t, idx.shape[1] // t, t).transpose(0, 2, 1, 3).ravel()
    return order[order >= 0]


# ---------------------------------------------------------------------------------------------
# The "waves" schedule: each ray's state carried from brick to brick

#: Keywords of :func:`raysplit.render` a brick takes besides ``method`` and ``tolerance``
#: (``simd`` is accepted and changes nothing: a brick walks its rays one at a time, the
#: renderer's scalar path, whose image it reproduces).
BRICK_OPTIONS = ("quadrature", "samples", "precision", "emission", "threads", "skip_empty", "simd")

SCHEDULES = ("waves", "independent")


def _initial_state(n: int) -> np.ndarray:
    """``n`` rays with nothing integrated yet (rows r, g, b, a, transmittance, crossings)."""
    st = np.zeros((n, 6))
    st[:, 4] = 1.0
    return st


def _ert(method, tolerance) -> float:
    """The transmittance below which the core has terminated a ray (half the budget, as
    ``RayParams::ert``), a hair lower so that a ray on the edge in f32 is left to the core."""
    tol = rs.REFERENCE_TOLERANCE if method == "reference" else tolerance
    return 0.5 * tol * (1.0 - 1e-6)


def brick_pixels(camera, b: Brick, spacing, origin) -> np.ndarray:
    """The pixels (``y·width + x``) whose rays can meet brick ``b`` (its :func:`footprint`),
    16×16 tile after tile: neighbouring rays meet the same cells while their corners are in
    cache (1.4× faster than rows on a 513³ volume)."""
    spacing, origin = np.asarray(spacing, float), np.asarray(origin, float)
    y0, y1, x0, x1 = footprint(camera, origin + np.asarray(b.lo) * spacing, origin + np.asarray(b.hi) * spacing)
    if y1 <= y0 or x1 <= x0:
        return np.empty(0, np.int64)
    ys, xs = np.divmod(_tile_order(y1 - y0, x1 - x0), x1 - x0)
    return ((ys + y0) * camera.width + xs + x0).astype(np.int64)


def _cut(state, pix, ert):
    """The rays of ``pix`` still alive in ``state``, and their states."""
    keep = pix[state[pix, 4] >= ert]
    return keep, state[keep]


def _cut_task(state, camera, b, spacing, origin, ert):
    return _cut(state, brick_pixels(camera, b, spacing, origin), ert)


def integrate_block(block, b: Brick, shape, spacing, origin, tf, camera, cut, tolerance, opts):
    """Continues the rays ``cut = (pixels, states)`` through brick ``b``, whose vertices (ghost
    layer included, numpy (z, y, x)) ``block`` holds, in the volume of numpy ``shape``;
    returns the rays it changed as ``(pixels, states)``."""
    pix, st = cut
    if not len(pix):
        return pix, st
    opts = dict(opts)
    opts.pop("simd", None)
    # C order and aligned (arrays that came over the network can sit misaligned in a buffer).
    vol = rs.Volume(np.require(block, requirements="CA"), spacing=tuple(spacing), **opts.pop("volume", {}))
    new = rs.integrate_brick(
        vol,
        tf,
        camera,
        offset=(b.lo[2], b.lo[1], b.lo[0]),
        shape=tuple(shape),
        origin=tuple(origin),
        spacing=tuple(spacing),
        pixels=pix,
        state=st,
        tolerance=tolerance,
        **opts,
    )
    changed = (new != st).any(axis=1)
    return pix[changed], new[changed]


def _merge(state, *pieces):
    """``state`` with the rays a wave's bricks changed (no ray is in two of them)."""
    out = state.copy()
    for pix, st in pieces:
        out[pix] = st
    return out


def _image(state, camera) -> np.ndarray:
    return state[:, :4].astype(np.float32).reshape(camera.height, camera.width, 4)


def _own_slices(b: Brick, dims):
    """The numpy (z, y, x) slices of the vertices brick ``b`` owns: ``lo..hi − 1`` per axis,
    and the volume's last vertex where the brick is the last along that axis."""
    return tuple(slice(b.lo[a], b.hi[a] + (b.hi[a] == dims[a] - 1)) for a in (2, 1, 0))


def _read_own(arr, b: Brick, dims, where):
    slices = _own_slices(b, dims)
    try:
        return np.asarray(arr[slices])
    except Exception as e:
        raise _read_error(arr, slices, b, where, e) from e


def _read_error(arr, slices, b: Brick, where, e) -> OSError:
    """The error for a brick that did not read: naming the chunk that does not decode (each of
    the brick's chunks read alone to find it) where the source is a chunked store."""
    meta = getattr(arr, "metadata", None)
    if _is_zarr(arr) and hasattr(meta, "encode_chunk_key"):
        ranges = [range(sl.start // c, (sl.stop - 1) // c + 1) for sl, c in zip(slices, arr.chunks)]
        for idx in itertools.product(*ranges):
            one = tuple(slice(i * c, min((i + 1) * c, n)) for i, c, n in zip(idx, arr.chunks, arr.shape))
            try:
                arr[one]
            except Exception as ce:
                key = meta.encode_chunk_key(idx)
                return OSError(
                    f"{where}: chunk {key} does not decode ({type(ce).__name__}: {ce}); brick {b.index} "
                    f"(vertices {_extent(b)}) needs it"
                )
    return OSError(f"{where}: reading brick {b.index} (vertices {_extent(b)}): {e}")


def _chunk_boxes(arr, slices):
    """``slices`` (numpy (z, y, x)) cut at a Zarr array's chunk boundaries, one box per chunk
    (the whole box for other arrays): reading box by box decodes one chunk at a time."""
    chunks = getattr(arr, "chunks", None)
    if not _is_zarr(arr) or not chunks:
        return [tuple(slices)]
    per_axis = []
    for sl, c in zip(slices, chunks):
        edges = [sl.start, *range((sl.start // c + 1) * c, sl.stop, c), sl.stop]
        per_axis.append([slice(a, b) for a, b in zip(edges[:-1], edges[1:])])
    return list(itertools.product(*per_axis))


def _read_into(arr, out, slices, b: Brick, where):
    """``arr[slices]`` into ``out`` (an array of that shape), chunk by chunk."""
    try:
        for box in _chunk_boxes(arr, slices):
            out[tuple(slice(x.start - o.start, x.stop - o.start) for x, o in zip(box, slices))] = arr[box]
    except Exception as e:
        raise _read_error(arr, slices, b, where, e) from e


def low_planes(arr, b: Brick, dims, where="source"):
    """Brick ``b``'s first vertex layer along x, y and z over the vertices it owns (numpy
    (z, y), (z, x), (y, x)): the ghost layers of the bricks in front of it on each axis. Read
    once per brick (only its chunks that touch those faces, one at a time), they spare every
    brick decoding its up to seven neighbours' chunks."""
    sl = _own_slices(b, dims)
    nz, ny, nx = (x.stop - x.start for x in sl)
    dt = arr.dtype
    px, py, pz = np.empty((nz, ny), dt), np.empty((nz, nx), dt), np.empty((ny, nx), dt)
    try:
        for box in _chunk_boxes(arr, sl):
            z0, y0, x0 = (box[a].start - sl[a].start for a in range(3))
            if z0 and y0 and x0:
                continue
            part = np.asarray(arr[box])
            ez, ey, ex = part.shape
            if x0 == 0:
                px[z0 : z0 + ez, y0 : y0 + ey] = part[:, :, 0]
            if y0 == 0:
                py[z0 : z0 + ez, x0 : x0 + ex] = part[:, 0, :]
            if z0 == 0:
                pz[y0 : y0 + ey, x0 : x0 + ex] = part[0]
    except Exception as e:
        raise _read_error(arr, sl, b, where, e) from e
    return px, py, pz


def _own_planes(block, b: Brick, dims):
    """:func:`low_planes` of a brick from its vertices already read."""
    nz, ny, nx = (x.stop - x.start for x in _own_slices(b, dims))
    own = block[:nz, :ny, :nx]
    return own[:, :, 0].copy(), own[:, 0, :].copy(), own[0].copy()


def _ghost_sources(b: Brick, dims):
    """The index offsets (x, y, z) of the bricks whose low planes brick ``b``'s ghost layer
    comes from: one per non-empty combination of the axes along which it is not the last."""
    g = [int(b.hi[a] < dims[a] - 1) for a in range(3)]
    return [off for off in itertools.product(*[(0, 1) if g[a] else (0,) for a in range(3)]) if any(off)]


def assemble_block(arr, b: Brick, dims, planes, where="source") -> np.ndarray:
    """Brick ``b``'s vertices: those it owns read from ``arr`` chunk by chunk into the block,
    its ghost layer from ``planes``, for each offset of :func:`_ghost_sources` the
    :func:`low_planes` of the brick there. At most the block and one chunk are in memory."""
    g = [int(b.hi[a] < dims[a] - 1) for a in range(3)]
    sl = _own_slices(b, dims)
    nz, ny, nx = (x.stop - x.start for x in sl)
    block = np.empty((nz + g[2], ny + g[1], nx + g[0]), arr.dtype)
    _read_into(arr, block[:nz, :ny, :nx], sl, b, where)
    if g[0]:
        block[:nz, :ny, nx] = planes[(1, 0, 0)][0]
    if g[1]:
        block[:nz, ny, :nx] = planes[(0, 1, 0)][1]
    if g[2]:
        block[nz, :ny, :nx] = planes[(0, 0, 1)][2]
    if g[0] and g[1]:
        block[:nz, ny, nx] = planes[(1, 1, 0)][0][:, 0]
    if g[0] and g[2]:
        block[nz, :ny, nx] = planes[(1, 0, 1)][0][0, :]
    if g[1] and g[2]:
        block[nz, ny, :nx] = planes[(0, 1, 1)][1][0, :]
    if all(g):
        block[nz, ny, nx] = planes[(1, 1, 1)][0][0, 0]
    return block


def _planes_from_store(path, level, b, dims):
    """A worker's task: :func:`low_planes` of brick ``b`` of the store."""
    arr, _, _ = _open_source(path, level)
    return low_planes(arr, b, dims, path)


def _wave_task_from_store(path, level, b, shape, spacing, origin, tf, camera, cut, tolerance, opts, offsets, *planes):
    """A worker's task: brick ``b``'s rays continued (:func:`integrate_block`), its vertices
    read from the store and the neighbours' low planes only once a ray is still alive in it."""
    if not len(cut[0]):
        return cut
    arr, _, _ = _open_source(path, level)
    dims = (shape[2], shape[1], shape[0])
    block = assemble_block(arr, b, dims, dict(zip(offsets, planes)), path)
    return integrate_block(block, b, shape, spacing, origin, tf, camera, cut, tolerance, opts)


def _is_zarr(arr) -> bool:
    return type(arr).__module__.startswith("zarr")


def _render_waves(
    source,
    arr,
    level,
    brick,
    bricks,
    waves,
    shape,
    spacing,
    origin,
    tf,
    camera,
    tolerance,
    opts,
    where,
    missing_chunks,
    client,
    progress,
):
    """The ``"waves"`` schedule, in this process (``client`` None) or as one task graph on the
    cluster: wave after wave, each brick continuing the rays the waves before left."""
    dims = (shape[2], shape[1], shape[0])
    ert = _ert(opts["method"], tolerance)
    zarr_source = _is_zarr(arr)
    if zarr_source and missing_chunks != "fill":
        _check_chunks(arr, where)  # once: the store listed once, not per brick
    total = len(bricks)

    def neighbours(b):
        offs = _ghost_sources(b, dims)
        return offs, [tuple(b.index[a] + o[a] for a in range(3)) for o in offs]

    if client is None:
        state = _initial_state(camera.width * camera.height)
        by_index = {b.index: b for b in bricks}
        # A brick's low planes are kept from when it is read (or first needed) until the last
        # brick whose ghost layer they are has been done.
        planes, need = {}, collections.Counter(i for b in bricks for i in neighbours(b)[1])

        def planes_of(i):
            if i not in planes:
                planes[i] = low_planes(arr, by_index[i], dims, where)
            return planes[i]

        done = 0
        for wave in waves:
            for b in wave:
                cut = _cut(state, brick_pixels(camera, b, spacing, origin), ert)
                offs, idx = neighbours(b)
                if len(cut[0]):
                    if zarr_source:
                        block = assemble_block(arr, b, dims, {o: planes_of(i) for o, i in zip(offs, idx)}, where)
                        if need[b.index] and b.index not in planes:
                            planes[b.index] = _own_planes(block, b, dims)
                    else:
                        block = read_block(arr, b, where, missing_chunks)
                    pix, st = integrate_block(block, b, shape, spacing, origin, tf, camera, cut, tolerance, opts)
                    del block
                    state[pix] = st
                for i in idx:
                    need[i] -= 1
                    if not need[i]:
                        planes.pop(i, None)
                done += 1
                if progress:
                    progress(done, total)
        return _image(state, camera)

    from dask.base import tokenize

    token = _render_token(where, level, brick, spacing, origin, tolerance, opts, tf, camera) + "-waves"
    store = isinstance(source, (str, os.PathLike))
    # The client holds only the brick tasks (for progress) and the last state: every other
    # result (planes, cuts, earlier states, blocks) is released on the workers as soon as the
    # tasks that need it are done.
    brick_futures, state = [], None
    try:
        state = client.submit(_initial_state, camera.width * camera.height, key=f"raysplit-state-0-{token}")
        planes = {}
        if store:
            ptoken = tokenize(where, level, tuple(brick))
            for b in bricks:
                if any(b.index):
                    i, j, k = b.index
                    key = f"raysplit-planes-{i}-{j}-{k}-{ptoken}"
                    planes[b.index] = client.submit(_planes_from_store, str(source), level, b, dims, key=key)
        for w, wave in enumerate(waves, 1):
            outs = []
            for b in wave:
                i, j, k = b.index
                cut = client.submit(
                    _cut_task, state, camera, b, spacing, origin, ert, key=f"raysplit-cut-{i}-{j}-{k}-{token}"
                )
                key = _brick_key(b, token)
                if store:
                    offs, idx = neighbours(b)
                    args = (str(source), level, b, shape, spacing, origin, tf, camera, cut, tolerance, opts, offs)
                    f = client.submit(_wave_task_from_store, *args, *[planes[x] for x in idx], key=key)
                else:
                    if _is_dask(arr):
                        block = client.compute(arr[b.vertex_slices()])
                    else:
                        block = read_block(arr, b, where, missing_chunks)
                    args = (block, b, shape, spacing, origin, tf, camera, cut, tolerance, opts)
                    f = client.submit(integrate_block, *args, key=key)
                brick_futures.append(f)
                outs.append(f)
            state = client.submit(_merge, state, *outs, key=f"raysplit-state-{w}-{token}")
        planes.clear()
        from distributed import as_completed

        for done, f in enumerate(as_completed(brick_futures), 1):
            if f.status == "error":
                f.result()
            f.release()
            if progress:
                progress(done, total)
        return _image(state.result(), camera)
    except Exception as e:
        if type(e).__name__ in _CLUSTER_GONE:
            raise RuntimeError(
                f"the Dask cluster could not finish the render ({type(e).__name__}: {e}); no image was made"
            ) from e
        raise
    finally:
        for f in [*brick_futures, state]:
            if f is not None:
                f.release()


def _open_source(source, level):
    """A sliceable (z, y, x) array and its metadata spacing/origin (or None) for ``source``."""
    if isinstance(source, (str, os.PathLike)):
        import zarr

        path = pathlib.Path(source)
        url = "://" in str(source)  # a remote store (fsspec: s3://, gs://, https://, …)
        if not url and not path.exists():
            raise FileNotFoundError(f"{path}: no such Zarr store")
        try:
            node = zarr.open(str(source) if url else str(path), mode="r")
        except Exception as e:
            raise ValueError(f"{path}: not a readable Zarr store ({e})") from None
        if isinstance(node, zarr.Group):
            return _ome_level(node, level, path)
        if level:
            raise ValueError(f"{path}: level {level}: a plain Zarr array has only level 0")
        return node, None, None
    return source, None, None


def _missing_chunks(arr, slices=None) -> list[str]:
    """The keys of the chunks of Zarr array ``arr`` (under ``slices``, else all) that its store
    lacks: Zarr reads them as the fill value, which would render as data that is not there."""
    meta = getattr(arr, "metadata", None)
    if meta is None or not hasattr(meta, "encode_chunk_key"):
        return []
    from zarr.core.sync import sync

    store, prefix = arr.store_path.store, arr.store_path.path
    if slices is None:
        slices = tuple(slice(0, n) for n in arr.shape)
    ranges = [range(sl.start // c, (sl.stop - 1) // c + 1) for sl, c in zip(slices, arr.chunks)]

    async def listed():
        return {k async for k in store.list_prefix(f"{prefix}/" if prefix else "")}

    try:
        keys = {k[len(prefix) + 1 :] if prefix else k for k in sync(listed())}
    except Exception:  # a store that cannot list: ask for each key
        keys = None
    lost = []
    for coords in itertools.product(*ranges):
        key = meta.encode_chunk_key(coords)
        if (key not in keys) if keys is not None else not sync(store.exists(f"{prefix}/{key}" if prefix else key)):
            lost.append(key)
    return lost


def _check_chunks(arr, where, slices=None, brick=None):
    """Raises an error naming the first chunks the store lacks (and the brick that needs them)."""
    lost = _missing_chunks(arr, slices)
    if lost:
        more = f" and {len(lost) - 3} more" if len(lost) > 3 else ""
        at = f" (brick {brick.index}, vertices {_extent(brick)})" if brick is not None else ""
        raise OSError(
            f"{where}: chunk {', '.join(lost[:3])}{more} missing{at}; "
            'pass missing_chunks="fill" if the store leaves out empty chunks'
        )


def _extent(b: Brick) -> str:
    return f"x {b.lo[0]}..{b.hi[0]}, y {b.lo[1]}..{b.hi[1]}, z {b.lo[2]}..{b.hi[2]}"


def read_block(arr, b: Brick, where: str = "source", missing_chunks: str = "error") -> np.ndarray:
    """Brick ``b``'s vertices from ``arr`` (numpy, memmap, Zarr or dask), as a numpy array. A
    chunk the store lacks is an error naming it (``missing_chunks="fill"``: read the fill value,
    for stores that leave out empty chunks on purpose); a chunk that does not decode is an error
    naming the brick."""
    slices = b.vertex_slices()
    if missing_chunks != "fill":
        _check_chunks(arr, where, slices, b)
    try:
        block = arr[slices]
        return np.asarray(block.compute() if hasattr(block, "compute") else block)
    except Exception as e:
        raise _read_error(arr, slices, b, where, e) from e


def _ome_level(group, level, path):
    """The array of pyramid ``level`` of an OME-Zarr image and its scale/translation (x, y, z)."""
    attrs = dict(group.attrs)
    ms = attrs.get("multiscales") or attrs.get("ome", {}).get("multiscales")
    if not ms:
        raise ValueError(f"{path}: a Zarr group without OME 'multiscales' metadata; name the array inside it")
    datasets = ms[0]["datasets"]
    if not 0 <= level < len(datasets):
        raise ValueError(f"{path}: level {level}: the image has levels 0..{len(datasets) - 1}")
    ds = datasets[level]
    scale = translation = None
    for t in ds.get("coordinateTransformations", []):
        if t.get("type") == "scale":
            scale = t["scale"][-3:][::-1]
        elif t.get("type") == "translation":
            translation = t["translation"][-3:][::-1]
    arr = group[ds["path"]]
    if arr.ndim != 3:
        raise ValueError(
            f"{path}: level {level} has {arr.ndim} dimensions; bricked rendering reads 3-D (z, y, x) images"
        )
    return arr, scale, translation


def render(
    source,
    tf,
    camera,
    *,
    client=None,
    brick=None,
    level=0,
    spacing=None,
    origin=None,
    nan_value=None,
    tolerance=1e-3,
    method="split",
    missing_chunks="error",
    progress=None,
    schedule="waves",
    **options,
) -> np.ndarray:
    """Renders ``source`` brick by brick and returns what :func:`raysplit.render` returns for the
    whole volume (float32 (height, width, 4) premultiplied), within ``tolerance`` of the exact
    integral.

    ``source``: a numpy array or memmap (z, y, x), a Zarr array, the path of a Zarr array or of an
    OME-Zarr image (``level`` picks the pyramid level; spacing and origin come from its scale and
    translation), or a dask array. ``brick``: (nz, ny, nx) voxels per brick; None aligns them
    to the store's chunks, about 256³ (:func:`default_brick`). ``client``: a ``dask.distributed.Client`` (any
    cluster): each brick is a task that reads only its own vertices from the store; None renders
    the bricks in this process, one after the other, each on every core. ``missing_chunks``:
    "error" (default) or "fill" (see :func:`read_block`). ``progress``: a callable
    ``(done, total)`` called as bricks are done. ``schedule``: "waves" (default: the image is
    :func:`raysplit.render`'s bit for bit, ``simd=False``, and rays that terminate stop) or
    "independent" (every brick at once to ``ε / K``, composited; within ``ε``). Other
    keywords are those of :func:`raysplit.render` (``method`` "split" or "reference").
    """
    if method not in BRICKABLE:
        raise ValueError(
            f"method {method!r}: bricked rendering integrates {' or '.join(BRICKABLE)} (exact at brick faces)"
        )
    if (
        isinstance(tolerance, bool)
        or not isinstance(tolerance, (int, float))
        or not (math.isfinite(tolerance) and tolerance > 0)
    ):
        raise ValueError(f"tolerance {tolerance!r}: expected a number > 0")
    if options.get("backend", "cpu") != "cpu":
        raise ValueError("bricked rendering runs on the CPU backend")
    if missing_chunks not in ("error", "fill"):
        raise ValueError(f"missing_chunks {missing_chunks!r}: expected 'error' or 'fill'")
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule {schedule!r}: expected one of {', '.join(SCHEDULES)}")
    # What `rs.render` takes but a split brick never reads (other methods' settings, modes left
    # off) is accepted, so one set of keywords serves both; what would change the image is not.
    for k in ("step", "table_size"):
        options.pop(k, None)
    for k in ("shading", "si_stepping", "isovalues", "iso_colors"):
        if k in options and not options[k]:
            del options[k]
    unknown = sorted(set(options) - set(BRICK_OPTIONS) - {"backend"})
    if unknown:
        raise ValueError(
            f"{', '.join(unknown)}: bricked rendering integrates the unshaded {' or '.join(BRICKABLE)} integral "
            f"and takes {', '.join(BRICK_OPTIONS)}"
        )
    options.pop("backend", None)
    arr, meta_spacing, meta_origin = _open_source(source, level)
    shape, spacing, origin = _geometry(arr, meta_spacing, meta_origin, spacing, origin)
    if brick is None:
        brick = default_brick(arr)
    bricks, counts = plan_bricks(shape, brick)
    dims = (shape[2], shape[1], shape[0])
    cuts = [sorted({b.lo[a] for b in bricks} | {b.hi[a] for b in bricks}) for a in range(3)]
    cuts_world = [[origin[a] + c * spacing[a] for c in cuts[a]] for a in range(3)]
    order = visibility_order(bricks, counts, cuts_world, camera)
    eps_brick = tolerance / max_bricks_per_ray(counts)
    opts = dict(options, method=method)
    if nan_value is not None:
        opts["volume"] = {"nan_value": nan_value}
    where = str(source) if isinstance(source, (str, os.PathLike)) else type(source).__name__
    if schedule == "waves":
        waves = visibility_waves(bricks, counts, cuts_world, camera)
        args = (shape, spacing, origin, tf, camera, tolerance, opts, where, missing_chunks, client, progress)
        return _render_waves(source, arr, level, brick, bricks, waves, *args)
    acc = np.zeros((camera.height, camera.width, 4))

    if isinstance(source, (str, os.PathLike)) or _is_dask(arr):
        return _render_graph(
            source,
            arr,
            level,
            brick,
            bricks,
            order,
            dims,
            spacing,
            origin,
            tf,
            camera,
            eps_brick,
            opts,
            where,
            missing_chunks,
            client,
            progress,
            acc,
        )
    if client is None:
        pieces = []
        for done, b in enumerate(order, 1):
            block = read_block(arr, b, where, missing_chunks)
            pieces.append(render_brick(block, b, dims, spacing, origin, tf, camera, eps_brick, dict(opts)))
            if progress:
                progress(done, len(order))
        composite_over(acc, _composite_tree(pieces))
        return acc.astype(np.float32)

    token = _render_token(where, level, brick, spacing, origin, eps_brick, opts, tf, camera)

    def submit():
        futures = []
        for b in order:
            key = _brick_key(b, token)
            if isinstance(source, (str, os.PathLike)):
                args = (str(source), level, b, dims, spacing, origin, tf, camera, eps_brick, opts, missing_chunks)
                futures.append(client.submit(_task_from_store, *args, key=key))
            else:
                block = read_block(arr, b, where, missing_chunks)
                args = (block, b, dims, spacing, origin, tf, camera, eps_brick, dict(opts))
                futures.append(client.submit(render_brick, *args, key=key))
        return futures

    _gather(submit, acc, progress, client)
    return acc.astype(np.float32)


def _render_token(where, level, brick, spacing, origin, eps, opts, tf, camera) -> str:
    """What makes one render's brick tasks its own: two renders that differ in anything (the
    TF, the camera, the budget) never share a task key on the cluster."""
    from dask.base import tokenize

    cam = (camera.eye, camera.target, camera.up, camera.fov_y, camera.view_height, camera.width, camera.height)
    tf_key = (tf.density, tf.absorption, tf.color, tf.opacity_scale)
    return tokenize(where, level, brick, spacing, origin, eps, sorted(opts.items(), key=str), tf_key, cam)


def _brick_key(b: Brick, token: str) -> str:
    # The prefix is what progress callbacks (and the tests' worker plugin) look for.
    return f"raysplit-brick-{b.index[0]}-{b.index[1]}-{b.index[2]}-{token}"


def _over_pair(front, back):
    """``front over back`` of two bricks' ``(y0, x0, rgba)`` pieces, over the union of their
    footprints: one node of the composite tree (premultiplied *over* is associative)."""
    (fy, fx, f), (by, bx, b) = front, back
    if not f.size:
        return back
    if not b.size:
        return front
    y0, x0 = min(fy, by), min(fx, bx)
    y1, x1 = max(fy + f.shape[0], by + b.shape[0]), max(fx + f.shape[1], bx + b.shape[1])
    out = np.zeros((y1 - y0, x1 - x0, 4))
    out[fy - y0 : fy - y0 + f.shape[0], fx - x0 : fx - x0 + f.shape[1]] = f
    composite_over(out, (by - y0, bx - x0, b))
    return y0, x0, out


def _composite_tree(pieces):
    """The bricks' pieces (in visibility order) composited by the tree :func:`_gather` runs on
    the cluster, here: the same pairs in the same order, so the same image bit for bit."""
    level = list(pieces)
    while len(level) > 1:
        nxt = [_over_pair(a, b) for a, b in zip(level[::2], level[1::2])]
        if len(level) % 2:
            nxt.append(level[-1])
        level = nxt
    return level[0]


def _gather(submit, acc, progress, client):
    """Submits the brick tasks (``submit()`` returns their futures in visibility order) and
    composites them on the workers as a tree of depth ⌈log₂ n⌉ (neighbours in visibility order
    pairwise, level by level), so the client receives one piece; a cluster that goes away on
    the way is an error, and no image is returned."""
    from distributed import as_completed

    futures = []
    try:
        leaves = submit()
        futures = list(leaves)
        level = list(leaves)
        while len(level) > 1:
            nxt = [client.submit(_over_pair, a, b) for a, b in zip(level[::2], level[1::2])]
            if len(level) % 2:
                nxt.append(level[-1])
            futures += nxt
            level = nxt
        for done, fut in enumerate(as_completed(leaves), 1):
            if fut.status == "error":
                fut.result()
            if progress:
                progress(done, len(leaves))
        composite_over(acc, level[0].result())
    except Exception as e:
        if type(e).__name__ in _CLUSTER_GONE:
            raise RuntimeError(
                f"the Dask cluster could not finish the render ({type(e).__name__}: {e}); no image was made"
            ) from e
        raise
    finally:
        for fut in futures:
            fut.release()


def _is_dask(arr) -> bool:
    return type(arr).__module__.startswith("dask.")


def _read_chunk(path, level, idx):
    """A task: chunk ``idx`` of the store's array (Zarr reads a chunk whole)."""
    arr, _, _ = _open_source(path, level)
    sl = tuple(slice(i * c, min((i + 1) * c, n)) for i, c, n in zip(idx, arr.chunks, arr.shape))
    try:
        return np.asarray(arr[sl])
    except Exception as e:
        key = arr.metadata.encode_chunk_key(idx) if hasattr(arr.metadata, "encode_chunk_key") else str(idx)
        raise OSError(f"{path}: chunk {key} does not decode ({type(e).__name__}: {e})") from e


def _render_graph(
    source,
    arr,
    level,
    brick,
    bricks,
    order,
    dims,
    spacing,
    origin,
    tf,
    camera,
    eps,
    opts,
    where,
    missing_chunks,
    client,
    progress,
    acc,
):
    """Stores and dask arrays: one dask graph in which each chunk is read once, and each brick
    gets its ghost layer as thin slices of its neighbours' chunks (``dask.array.overlap``),
    instead of every brick decoding up to eight whole chunks for one vertex layer."""
    import dask
    import dask.array as da

    if _is_dask(arr):
        x = arr
    else:
        if missing_chunks != "fill":
            _check_chunks(arr, where)
        counts = [-(-n // c) for n, c in zip(arr.shape, arr.chunks)]
        blocks = np.empty(counts, dtype=object)
        for idx in np.ndindex(*counts):
            shape = tuple(min(c, n - i * c) for i, c, n in zip(idx, arr.chunks, arr.shape))
            read = dask.delayed(_read_chunk, pure=True)(
                str(source), level, idx, dask_key_name=("raysplit-chunk", where, level, *idx)
            )
            blocks[idx] = da.from_delayed(read, shape=shape, dtype=arr.dtype)
        x = da.block(blocks.tolist())
    if tuple(c[0] for c in x.chunks) != tuple(brick) or any(len(set(c[:-1])) > 1 for c in x.chunks):
        x = x.rechunk(tuple(brick))
    ghost = da.overlap.overlap(x, depth={0: (0, 1), 1: (0, 1), 2: (0, 1)}, boundary="none")
    pieces = ghost.to_delayed()
    by_index = {b.index: b for b in bricks}
    token = _render_token(where, level, brick, spacing, origin, eps, opts, tf, camera)
    tasks = []
    for b in order:
        i, j, k = b.index
        tasks.append(
            dask.delayed(render_brick, pure=True)(
                pieces[k, j, i],
                by_index[b.index],
                dims,
                spacing,
                origin,
                tf,
                camera,
                eps,
                dict(opts),
                dask_key_name=_brick_key(b, token),
            )
        )
    total = len(tasks)
    if client is None:
        from dask.callbacks import Callback

        done = [0]

        class Bricks(Callback):
            def _posttask(self, key, result, dsk, state, worker_id):
                if isinstance(key, str) and key.startswith("raysplit-brick-"):
                    done[0] += 1
                    if progress:
                        progress(done[0], total)

        with Bricks():
            results = dask.compute(*tasks, scheduler="synchronous")
        composite_over(acc, _composite_tree(results))
        return acc.astype(np.float32)
    _gather(lambda: client.compute(tasks), acc, progress, client)
    return acc.astype(np.float32)


def _geometry(arr, meta_spacing, meta_origin, spacing=None, origin=None):
    """The volume's numpy shape and its spacing and origin (x, y, z): the caller's, else the
    store's metadata, else 1 and 0."""
    shape = tuple(int(n) for n in getattr(arr, "shape", ()))
    if len(shape) != 3:
        raise ValueError(f"source has shape {shape}: expected a 3-D (z, y, x) volume")
    spacing = _triple("spacing", spacing if spacing is not None else meta_spacing or (1.0, 1.0, 1.0), positive=True)
    origin = _triple("origin", origin if origin is not None else meta_origin or (0.0, 0.0, 0.0))
    return shape, spacing, origin


def _triple(field, v, positive=False):
    try:
        t = tuple(float(x) for x in v)
    except (TypeError, ValueError):
        t = ()
    if len(t) != 3 or not all(math.isfinite(x) and (x > 0 or not positive) for x in t):
        raise ValueError(f"{field} {v!r}: expected three finite numbers{' > 0' if positive else ''} (x, y, z)")
    return t


def default_brick(arr) -> tuple[int, int, int]:
    """Bricks aligned to the store's chunks, about 256 voxels a side (the whole multiple of the
    chunk nearest 256); 256³ for arrays without chunks. A brick of n voxels owns n vertex layers
    and the n cells that start at them (its ghost layer is the next brick's first)."""
    chunks = getattr(arr, "chunks", None)
    if chunks and all(isinstance(c, int) for c in chunks):
        sizes = chunks
    elif chunks:  # dask: per axis, the tuple of its chunk sizes
        sizes = [c[0] for c in chunks]
    else:
        return (256, 256, 256)
    return tuple(int(c) * max(1, round(256 / int(c))) for c in sizes)


def _task_from_store(path, level, b, dims, spacing, origin, tf, camera, eps, opts, missing_chunks):
    """A worker's task: read one brick's vertices from the store and render it."""
    arr, _, _ = _open_source(path, level)
    block = read_block(arr, b, path, missing_chunks)
    return render_brick(block, b, dims, spacing, origin, tf, camera, eps, dict(opts))


# ---------------------------------------------------------------------------------------------
# Scenes, stores and the command line


def _proxy(arr, shape, spacing, origin, side=64):
    """A small volume spanning the same box (so a fitted camera frames the same view) whose
    values are a strided sample of the store's (what the automatic TF's histogram reads)."""
    step = [max(1, -(-(n - 1) // (side - 1))) for n in shape]
    sample = np.asarray(arr[:: step[0], :: step[1], :: step[2]], dtype=np.float64)
    nz, ny, nx = sample.shape
    span = [(shape[2] - 1) * spacing[0], (shape[1] - 1) * spacing[1], (shape[0] - 1) * spacing[2]]
    sp = [span[0] / max(nx - 1, 1), span[1] / max(ny - 1, 1), span[2] / max(nz - 1, 1)]
    return sample, sp


def load_scene(path, *, size=None):
    """A scene (a JSON file, or its object as a dict, whose relative paths then start at the
    working directory) whose volume may be a Zarr store: returns ``(source, tf, camera,
    options, info)`` where ``source`` is the store's path (or an in-memory volume's array),
    ``options`` the ``render`` keywords and ``info`` a dict of ``level``, ``spacing``,
    ``origin``, ``nan_value``, ``background``. A scene with an ``"auto"`` TF takes it from the
    store's histogram (:func:`histogram`), as the same volume in memory would."""
    import json
    import tempfile

    if isinstance(path, dict):
        with tempfile.TemporaryDirectory() as tmp:
            scene = json.loads(json.dumps(path))
            spec = scene.get("volume")
            if isinstance(spec, dict) and isinstance(spec.get("path"), str):
                spec["path"] = str(pathlib.Path(spec["path"]).resolve())
            (pathlib.Path(tmp) / "scene.json").write_text(json.dumps(scene))
            return load_scene(pathlib.Path(tmp) / "scene.json", size=size)
    path = pathlib.Path(path)
    try:
        scene = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a readable JSON scene ({e})") from None
    spec = scene.get("volume") if isinstance(scene, dict) else None
    if not isinstance(spec, dict) or spec.get("type") != "zarr":
        vol, tf, cam, opts = rs.load_scene(path, size=size)
        info = {
            "level": 0,
            "spacing": vol.spacing,
            "origin": vol.origin,
            "nan_value": None,
            "background": _background(scene),
        }
        return vol.data, tf, cam, opts, info
    unknown = set(spec) - {"type", "path", "level", "spacing", "origin", "nan_value"}
    if unknown:
        raise ValueError(f"{path}: volume: unknown key {sorted(unknown)[0]!r} for a Zarr volume")
    store = (path.parent / spec.get("path", "")).resolve()
    level = spec.get("level", 0)
    if isinstance(level, bool) or not isinstance(level, int) or level < 0:
        raise ValueError(f"{path}: volume.level {level!r}: expected a whole number ≥ 0")
    arr, meta_spacing, meta_origin = _open_source(store, level)
    shape, spacing, origin = _geometry(arr, meta_spacing, meta_origin, spec.get("spacing"), spec.get("origin"))
    sample, sp = _proxy(arr, shape, spacing, origin)
    proxy_scene = dict(scene)
    with tempfile.TemporaryDirectory() as tmp:
        np.save(pathlib.Path(tmp) / "proxy.npy", sample)
        proxy_scene["volume"] = {
            "type": "file",
            "path": str(pathlib.Path(tmp) / "proxy.npy"),
            "spacing": sp,
            "origin": list(origin),
        }
        if spec.get("nan_value") is not None:
            proxy_scene["volume"]["nan_value"] = spec["nan_value"]
        (pathlib.Path(tmp) / "scene.json").write_text(json.dumps(proxy_scene))
        _vol, tf, cam, opts = rs.load_scene(pathlib.Path(tmp) / "scene.json", size=size)
    tf_spec = scene.get("transfer_function")
    if tf_spec is None or (isinstance(tf_spec, dict) and tf_spec.get("type") == "auto"):
        # The whole store's histogram, counted brick by brick: the TF `raysplit.render` gives
        # the same volume in memory.
        counts, rng = histogram(str(store), level=level, nan_value=spec.get("nan_value"))
        hi = tuple(origin[a] + (shape[2 - a] - 1) * spacing[a] for a in range(3))
        spec_tf = tf_spec or {}
        tf = rs.TransferFunction.auto_from_histogram(
            counts.tolist(),
            rng,
            (tuple(origin), hi),
            spec_tf.get("colormap") or "viridis",
            opacity_scale=spec_tf.get("opacity_scale", 1.0),
        )
    info = {
        "level": level,
        "spacing": spacing,
        "origin": origin,
        "nan_value": spec.get("nan_value"),
        "background": _background(scene),
    }
    return str(store), tf, cam, opts, info


def bounds_volume(source, *, level=0, spacing=None, origin=None):
    """A two-vertex volume spanning the box of ``source`` (a store, array or dask array), for
    what needs only the box: ``rs.Camera.orbit(distributed.bounds_volume(store), ...)``."""
    arr, meta_spacing, meta_origin = _open_source(source, level)
    shape, sp, org = _geometry(arr, meta_spacing, meta_origin, spacing, origin)
    extent = ((shape[2] - 1) * sp[0], (shape[1] - 1) * sp[1], (shape[0] - 1) * sp[2])
    return rs.Volume(np.zeros((2, 2, 2), np.uint8), spacing=extent, origin=org)


def render_frames(
    scenes,
    *,
    client=None,
    out,
    pattern="frame_{:04d}.png",
    mp4=None,
    fps=24,
    size=None,
    progress=None,
    **options,
) -> list[pathlib.Path]:
    """Renders a list of scenes — an orbit, a TF sweep, a time series — each as :func:`render`
    does, to ``out/frame_0000.png`` … (``pattern`` names them). A scene is a scene file, its
    JSON object as a dict (its volume may be ``{"type": "zarr", …}``), or a ``(source, tf,
    camera)`` triple. ``mp4``: also write this video (needs the ``imageio`` and
    ``imageio-ffmpeg`` packages; an error naming them otherwise). ``size``: (width, height) for
    scenes from files or dicts. ``progress``: a callable ``(done, total)`` per frame. Other
    keywords go to :func:`render` (``brick``, ``tolerance``, …) and override a scene's.
    Returns the PNG paths."""
    scenes = list(scenes)
    if not scenes:
        raise ValueError("scenes: expected at least one scene")
    if mp4 is not None:
        try:
            import imageio.v2 as imageio
        except ImportError:
            raise ImportError(f"{mp4}: writing MP4 needs the imageio and imageio-ffmpeg packages") from None
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths, writer = [], None
    try:
        for i, scene in enumerate(scenes):
            if isinstance(scene, tuple):
                if len(scene) != 3:
                    raise ValueError(f"scene {i}: expected a scene file, a scene dict or (source, tf, camera)")
                (source, tf, cam), kw, background = scene, {}, (0.0, 0.0, 0.0)
            else:
                source, tf, cam, opts, info = load_scene(scene, size=size)
                kw = {k: v for k, v in opts.items() if k in _SCENE_KEYWORDS}
                kw.update(
                    level=info["level"], spacing=info["spacing"], origin=info["origin"], nan_value=info["nan_value"]
                )
                background = info["background"]
            img = render(source, tf, cam, client=client, **{**kw, **options})
            path = out / pattern.format(i)
            rs.save_image(str(path), img, background=background)
            paths.append(path)
            if mp4 is not None:
                if writer is None:
                    writer = imageio.get_writer(str(mp4), fps=fps)
                writer.append_data(rs.to_srgb8(img, background=background))
            if progress:
                progress(i + 1, len(scenes))
    finally:
        if writer is not None:
            writer.close()
    return paths


# The render keywords of a scene that bricked rendering takes.
_SCENE_KEYWORDS = ("tolerance", "method", "quadrature", "samples", "precision", "emission", "shading", "threads")


def _background(scene):
    bg = (scene.get("render") or {}).get("background") if isinstance(scene, dict) else None
    return tuple(bg) if bg else (0.0, 0.0, 0.0)


def _finite(block, nan_value=None):
    """The values of ``block`` that are not missing (NaN, or equal to ``nan_value``), as float64."""
    x = np.asarray(block, dtype=np.float64).ravel()
    missing = np.isnan(x) if nan_value is None else np.isnan(x) | (x == nan_value)
    return x[~missing] if missing.any() else x


def _brick_range(block, nan_value=None):
    x = _finite(block, nan_value)
    return (float(x.min()), float(x.max()), block.size - x.size) if x.size else (math.inf, -math.inf, block.size)


def _brick_counts(block, lo, hi, bins, nan_value=None):
    # As the core's Volume::histogram bins: min(⌊(v − lo)·scale⌋, bins − 1) in f64.
    scale = bins / (hi - lo) if hi > lo else 0.0
    out = np.zeros(bins, np.int64)
    for z in range(0, block.shape[0], 16):  # slabs: a float64 copy of a 16-layer slab at a time
        idx = ((_finite(block[z : z + 16], nan_value) - lo) * scale).astype(np.int64)
        out += np.bincount(np.minimum(idx, bins - 1), minlength=bins)
    return out


def _stats_task(path, level, b, dims, fn):
    arr, _, _ = _open_source(path, level)
    return fn(_read_own(arr, b, dims, path))


def _map_bricks(source, level, brick, client, fn):
    """``fn`` of every brick's own vertices (each voxel in exactly one brick), read brick by
    brick; on the cluster, one task per brick for a store."""
    arr, _, _ = _open_source(source, level)
    where = str(source) if isinstance(source, (str, os.PathLike)) else type(source).__name__
    if _is_zarr(arr):
        _check_chunks(arr, where)
    bricks, _ = plan_bricks(arr.shape, brick or default_brick(arr))
    dims = (arr.shape[2], arr.shape[1], arr.shape[0])
    if client is not None and isinstance(source, (str, os.PathLike)):
        return client.gather([client.submit(_stats_task, str(source), level, b, dims, fn, pure=False) for b in bricks])
    out = []
    for b in bricks:
        block = _read_own(arr, b, dims, where)
        out.append(fn(block.compute() if hasattr(block, "compute") else block))
    return out


def value_range(source, level=0, brick=None, *, nan_value=None, client=None) -> tuple[float, float, int]:
    """The value range over the voxels that are not NaN (nor ``nan_value``), and how many are,
    read brick by brick (so no more than one brick is in memory)."""
    parts = _map_bricks(source, level, brick, client, functools.partial(_brick_range, nan_value=nan_value))
    return min(p[0] for p in parts), max(p[1] for p in parts), sum(p[2] for p in parts)


def histogram(source, bins=1024, *, level=0, range=None, brick=None, nan_value=None, client=None):
    """The histogram of the values of ``source`` (NaN and ``nan_value`` left out) in ``bins``
    equal bins over ``range`` (default: the value range, :func:`value_range`), counted brick by
    brick and summed: returns ``(counts, (lo, hi))``. Bins as :class:`raysplit.Volume` bins, so
    with 1024 bins :meth:`raysplit.TransferFunction.auto_from_histogram` gives the automatic TF
    of the whole volume."""
    if isinstance(bins, bool) or not isinstance(bins, int) or bins < 1:
        raise ValueError(f"bins {bins!r}: expected a whole number ≥ 1")
    if range is None:
        lo, hi, _ = value_range(source, level, brick, nan_value=nan_value, client=client)
    else:
        try:
            lo, hi = (float(x) for x in range)
        except (TypeError, ValueError):
            raise ValueError(f"range {range!r}: expected two numbers (lo, hi)") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
        raise ValueError(f"range ({lo}, {hi}): the volume has no values (all missing), or lo > hi")
    fn = functools.partial(_brick_counts, lo=lo, hi=hi, bins=bins, nan_value=nan_value)
    return np.sum(_map_bricks(source, level, brick, client, fn), axis=0), (lo, hi)


def convert(volume, out, *, chunks=128, levels=1, series=None):
    """Writes ``volume`` (a :class:`raysplit.Volume`, or the path of any file or DICOM folder
    :meth:`raysplit.Volume.load` reads) as an OME-Zarr image at ``out``: ``levels`` pyramid
    levels, each taking every second vertex of the one before (vertex-centred, so the first
    vertex stays in place), ``chunks`` vertices per chunk side, every chunk written (so a
    missing one is an error, not a hole). Returns the number of levels written."""
    import zarr

    if isinstance(chunks, bool) or not isinstance(chunks, int) or chunks < 2:
        raise ValueError(f"chunks {chunks!r}: expected a whole number ≥ 2")
    if isinstance(levels, bool) or not isinstance(levels, int) or levels < 1:
        raise ValueError(f"levels {levels!r}: expected a whole number ≥ 1")
    if isinstance(volume, rs.Volume):
        vol = volume
    else:
        vol = rs.Volume.load(str(volume), series=series) if series else rs.Volume.load(str(volume))
    data = vol.data
    root = zarr.open_group(str(out), mode="w")
    datasets = []
    sx, sy, sz = vol.spacing
    ox, oy, oz = vol.origin
    for lv in range(levels):
        if min(data.shape) < 2:
            break
        a = root.create_array(
            str(lv),
            shape=data.shape,
            chunks=(min(chunks, data.shape[0]), min(chunks, data.shape[1]), min(chunks, data.shape[2])),
            dtype=data.dtype,
            config={"write_empty_chunks": True},
        )
        a[:] = data
        f = 2**lv
        datasets.append(
            {
                "path": str(lv),
                "coordinateTransformations": [
                    {"type": "scale", "scale": [sz * f, sy * f, sx * f]},
                    {"type": "translation", "translation": [oz, oy, ox]},
                ],
            }
        )
        data = data[::2, ::2, ::2]
    axes = [{"name": n, "type": "space"} for n in ("z", "y", "x")]
    root.attrs["ome"] = {
        "version": "0.5",
        "multiscales": [{"axes": axes, "datasets": datasets, "name": pathlib.Path(str(volume)).name}],
    }
    return len(datasets)


class _Bar:
    def __init__(self, enabled):
        self.enabled, self.start = enabled, __import__("time").perf_counter()

    def __call__(self, done, total):
        if self.enabled:
            el = __import__("time").perf_counter() - self.start
            end = "\n" if done == total else ""
            print(
                f"\rbricks {done}/{total} ({100 * done // total} %) {el:6.1f} s", end=end, file=sys.stderr, flush=True
            )


def main(argv=None) -> int:
    """``raysplit-dask``: render a scene whose volume is a Zarr store on a Dask cluster, convert
    a volume file to OME-Zarr, or describe a store."""
    import argparse

    ap = argparse.ArgumentParser(
        prog="raysplit-dask",
        description="Bricked rendering on Dask: render a scene whose volume is a Zarr store, convert a volume file "
        "to OME-Zarr, or describe a store.",
    )
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("render", help="render a scene (its volume a Zarr store or any file) brick by brick")
    r.add_argument("scene")
    r.add_argument("-o", "--output", default="raysplit.png", help=".png (8-bit sRGB) or .npy (float32)")
    g = r.add_mutually_exclusive_group()
    g.add_argument("--scheduler", help="address of a running Dask scheduler (tcp://host:8786)")
    g.add_argument("--workers", type=int, help="start a local cluster of N worker processes")
    r.add_argument("--brick", help="voxels per brick, nz,ny,nx or one number (default: whole chunks, about 256 a side)")
    r.add_argument("--size", help="image size WxH, overriding the scene's")
    r.add_argument("--tolerance", type=float, help="the error bound ε, overriding the scene's")
    r.add_argument(
        "--schedule",
        choices=SCHEDULES,
        default="waves",
        help="waves (default: rays carried brick to brick, the whole volume's image bit for bit) or independent "
        "(all bricks at once, each to ε/K, composited)",
    )
    r.add_argument("-q", "--quiet", action="store_true", help="no progress")
    c = sub.add_parser("convert", help="write a volume file as an OME-Zarr image")
    c.add_argument("input")
    c.add_argument("output")
    c.add_argument("--chunks", type=int, default=128, help="vertices per chunk side (default 128)")
    c.add_argument("--levels", type=int, default=1, help="pyramid levels (default 1)")
    c.add_argument("--series", help="the DICOM series of a folder holding several")
    i = sub.add_parser("info", help="shape, chunks, levels, spacing and value range of a Zarr store")
    i.add_argument("store")
    i.add_argument("--level", type=int, default=0)
    a = ap.parse_args(argv)
    try:
        if a.command == "render":
            return _cli_render(a)
        if a.command == "convert":
            n = convert(a.input, a.output, chunks=a.chunks, levels=a.levels, series=a.series)
            print(f"{a.input} → {a.output} ({n} level{'s' if n > 1 else ''})", file=sys.stderr)
            return 0
        arr, sp, org = _open_source(a.store, a.level)
        lo, hi, nan = value_range(a.store, a.level)
        print(f"shape (z, y, x): {tuple(arr.shape)}\ndtype: {arr.dtype}\nchunks: {tuple(arr.chunks)}")
        print(f"spacing (x, y, z): {sp or '(none: 1, 1, 1)'}\norigin (x, y, z): {org or '(none: 0, 0, 0)'}")
        print(f"value range: {lo:g} .. {hi:g}" + (f" ({nan} NaN voxels)" if nan else ""))
        return 0
    except (OSError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1


def _cli_render(a) -> int:
    size = None
    if a.size:
        try:
            w, h = (int(x) for x in a.size.lower().split("x"))
        except ValueError:
            raise ValueError(f"--size {a.size!r}: expected WxH, e.g. 512x512") from None
        size = (w, h)
    brick = None
    if a.brick:
        try:
            parts = [int(x) for x in a.brick.split(",")]
        except ValueError:
            raise ValueError(f"--brick {a.brick!r}: expected nz,ny,nx or one number") from None
        brick = tuple(parts * 3 if len(parts) == 1 else parts)
    source, tf, cam, opts, info = load_scene(a.scene, size=size)
    if a.tolerance is not None:
        opts["tolerance"] = a.tolerance
    kw = {k: v for k, v in opts.items() if k in _SCENE_KEYWORDS}
    client = cluster = None
    try:
        if a.scheduler or a.workers:
            from dask.distributed import Client, LocalCluster

            if a.scheduler:
                client = Client(a.scheduler, timeout="30s")
            else:
                if a.workers < 1:
                    raise ValueError(f"--workers {a.workers}: expected at least 1")
                cluster = LocalCluster(
                    n_workers=a.workers,
                    threads_per_worker=max(1, (os.cpu_count() or 1) // a.workers),
                    host="127.0.0.1",
                    dashboard_address="127.0.0.1:0",
                )
                client = Client(cluster)
        img = render(
            source,
            tf,
            cam,
            client=client,
            brick=brick,
            level=info["level"],
            spacing=info["spacing"],
            origin=info["origin"],
            nan_value=info["nan_value"],
            progress=_Bar(not a.quiet),
            schedule=a.schedule,
            **kw,
        )
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
    rs.save_image(a.output, img, background=info["background"])
    print(f"{a.scene} → {a.output} ({cam.width}×{cam.height})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
