"""Bricked rendering on a local Dask cluster, measured (a report, never a test).

    python bench/bricked.py [N] > docs/bench/bricked.md

Marschner–Lobb N³ (default 513: 511³ cells, f32, 0.5 GB) → 512², narrow peaks, split ε = 1e-3:
the whole volume in one process against the bricks, in both schedules ("waves": ray states
carried brick to brick; "independent": ε/K per brick, composited), from memory and from a Zarr
store (uncompressed chunks of the brick's size) in this process and on LocalClusters of 1 and 2
workers, bricks of 256³ and 128³ cells; bytes moved per frame and each worker's peak memory.
Then many small bricks (32³) against the cost model fitted on the 256³ and 128³ runs, and the
CT head (opaque bone) for early ray termination across bricks.
"""

from __future__ import annotations

import os
import platform
import sys
import tempfile
import time

import numpy as np
import zarr

import raysplit as rs
from raysplit import distributed as dist

COLORS = [[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]]


def best(f, runs=2):
    times = []
    for _ in range(runs):
        t = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t)
    return min(times), out


def rss_mb():
    import psutil

    return psutil.Process().memory_info().rss / 1e6


class Counted:
    """A (z, y, x) source that counts the boxes read from it."""

    def __init__(self, data):
        self.data, self.shape, self.dtype, self.reads = data, data.shape, data.dtype, 0

    def __getitem__(self, sl):
        self.reads += 1
        return self.data[sl]


def wave_bytes(data, tf, cam, brick, geo):
    """Bytes the waves schedule moves per frame: each brick's live rays in (pixel index and
    state, 56 B) and the rays it changed back (56 B), replaying the schedule's own steps."""
    shape = data.shape
    bricks, counts = dist.plan_bricks(shape, brick)
    cuts = [sorted({b.lo[a] for b in bricks} | {b.hi[a] for b in bricks}) for a in range(3)]
    cw = [[geo["origin"][a] + c * geo["spacing"][a] for c in cuts[a]] for a in range(3)]
    state = dist._initial_state(cam.width * cam.height)
    ert = dist._ert("split", 1e-3)
    moved = 0
    for wave in dist.visibility_waves(bricks, counts, cw, cam):
        for b in wave:
            cut = dist._cut(state, dist.brick_pixels(cam, b, geo["spacing"], geo["origin"]), ert)
            moved += 56 * len(cut[0])
            if len(cut[0]):
                pix, st = dist.integrate_block(
                    data[b.vertex_slices()],
                    b,
                    shape,
                    geo["spacing"],
                    geo["origin"],
                    tf,
                    cam,
                    cut,
                    1e-3,
                    {"method": "split"},
                )
                moved += 56 * len(pix)
                state[pix] = st
    return moved


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 513
    from dask.distributed import Client, LocalCluster
    from distributed.diagnostics import MemorySampler

    vol = rs.marschner_lobb(n)
    tf = rs.TransferFunction.peaks([0.25, 0.5, 0.75], 0.002, 1000.0, COLORS)
    cam = rs.Camera.orbit(vol, yaw=30, pitch=25, width=512, height=512)
    geo = dict(spacing=vol.spacing, origin=vol.origin)
    rows = []
    # Cold, like every brick: a fresh volume (no kept cell mask) per run.
    t_whole, whole = best(lambda: rs.render(rs.Volume(vol.data, **geo), tf, cam, tolerance=1e-3, simd=False))
    ref = rs.render(vol, tf, cam, method="reference")

    def row(name, nb, t, img, sent="—"):
        same = "yes" if np.array_equal(img, whole) else "no"
        rows.append((name, nb, t, float(np.abs(img - ref).max()), same, sent))

    row("whole volume in memory, one process (2 threads; the baseline)", "—", t_whole, whole)
    tmp = tempfile.mkdtemp()
    io_path = os.path.join(tmp, "whole.zarr")
    z = zarr.create_array(io_path, shape=vol.data.shape, chunks=(256, 256, 256), dtype="f4", compressors=None)
    z[:] = vol.data

    def read_then_render():
        data = zarr.open_array(io_path, mode="r")[:]
        return rs.render(rs.Volume(data, **geo), tf, cam, tolerance=1e-3, simd=False)

    t_io, img = best(read_then_render)
    row("whole volume read from a store (256³ chunks), then rendered, one process", "—", t_io, img)
    layouts = {}
    for b in (256, 128, 32):
        bricks, counts = dist.plan_bricks(vol.data.shape, (b, b, b))
        layouts[b] = (len(bricks), f"{len(bricks)} (K = {dist.max_bricks_per_ray(counts)})")
    t_mem = {}
    for sched in dist.SCHEDULES:
        for b in (256, 128):
            t, img = best(lambda b=b, s=sched: dist.render(vol.data, tf, cam, brick=(b, b, b), schedule=s, **geo))
            t_mem[(sched, b)] = t
            row(f"bricks {b}³ of the array in memory, this process, {sched}", layouts[b][1], t, img)
    stores = {}
    for b in (256, 128):
        path = os.path.join(tmp, f"ml{b}.zarr")
        z = zarr.create_array(
            path,
            shape=vol.data.shape,
            chunks=(b, b, b),
            dtype="f4",
            compressors=None,
            config={"write_empty_chunks": True},
        )
        z[:] = vol.data
        stores[b] = path
    sent = {}
    for b in (256, 128):
        sent[("waves", b)] = f"{wave_bytes(vol.data, tf, cam, (b, b, b), geo) / 1e6:.1f} MB"
        bricks, _ = dist.plan_bricks(vol.data.shape, (b, b, b))
        lo = lambda br: np.asarray(vol.origin) + np.asarray(br.lo) * vol.spacing  # noqa: E731
        hi = lambda br: np.asarray(vol.origin) + np.asarray(br.hi) * vol.spacing  # noqa: E731
        fps = [dist.footprint(cam, lo(br), hi(br)) for br in bricks]
        sent[("independent", b)] = f"{sum((y1 - y0) * (x1 - x0) * 32 for y0, y1, x0, x1 in fps) / 1e6:.1f} MB"
    for sched in dist.SCHEDULES:
        for b in (256, 128):
            t, img = best(lambda b=b, s=sched: dist.render(stores[b], tf, cam, brick=(b, b, b), schedule=s, **geo))
            row(f"bricks {b}³ from the store, this process, {sched}", layouts[b][1], t, img)
    peaks = {}
    for workers, threads in ((1, 2), (2, 1)):
        with (
            LocalCluster(
                n_workers=workers,
                threads_per_worker=threads,
                processes=True,
                host="127.0.0.1",
                dashboard_address="127.0.0.1:0",
            ) as cl,
            Client(cl) as c,
        ):
            idle = sum(c.run(rss_mb).values()) / workers
            for sched, b in (("waves", 256), ("waves", 128), ("independent", 256)):
                sampler = MemorySampler()
                with sampler.sample("run"):
                    t, img = best(
                        lambda b=b, c=c, s=sched: dist.render(
                            stores[b], tf, cam, client=c, brick=(b, b, b), schedule=s, **geo
                        )
                    )
                peak = max(v for _, v in sampler.samples["run"]) / 1e6 / workers
                peaks[(workers, sched, b)] = (idle, peak)
                w = f"{workers} worker{'s' if workers > 1 else ''} × {threads} thread{'s' if threads > 1 else ''}"
                row(f"bricks {b}³ from the store, {w}, {sched}", layouts[b][1], t, img, sent[(sched, b)])
    # The cost model T = T₀ + n_b·t_brick, fitted on the 256³ and 128³ runs from memory, then
    # checked against a run it was not fitted on: 4096 bricks of 32³.
    n256, n128, n32 = layouts[256][0], layouts[128][0], layouts[32][0]
    fit = {}
    for sched in dist.SCHEDULES if n128 > n256 else ():
        t_brick = (t_mem[(sched, 128)] - t_mem[(sched, 256)]) / (n128 - n256)
        t0 = t_mem[(sched, 256)] - n256 * t_brick
        t32, img32 = best(lambda s=sched: dist.render(vol.data, tf, cam, brick=(32, 32, 32), schedule=s, **geo), runs=1)
        fit[sched] = (
            t0,
            t_brick,
            t0 + n32 * t_brick,
            t32,
            float(np.abs(img32 - ref).max()),
            np.array_equal(img32, whole),
        )
    # Early ray termination across bricks: the CT head, whose bone stops most rays.
    here = os.path.dirname(os.path.abspath(__file__))
    ct = None
    try:
        cvol, ctf, ccam, _ = rs.load_scene(os.path.join(here, "scenes", "ct_head.json"), size=(512, 512))
        cgeo = dict(spacing=cvol.spacing, origin=cvol.origin)
        t_ct, ct_whole = best(lambda: rs.render(rs.Volume(cvol.data, **cgeo), ctf, ccam, simd=False))
        ct = {"whole": t_ct, "shape": cvol.data.shape}
        for sched in dist.SCHEDULES:
            src = Counted(cvol.data)
            t, img = best(lambda s=sched, src=src: dist.render(src, ctf, ccam, brick=(32, 32, 32), schedule=s, **cgeo))
            nb = len(dist.plan_bricks(cvol.data.shape, (32, 32, 32))[0])
            ct[sched] = (t, src.reads // 2, nb, np.array_equal(img, ct_whole))
    except (OSError, ValueError) as e:
        print(f"(CT head skipped: {e})", file=sys.stderr)

    print("# Bricked rendering on a local Dask cluster\n")
    print(
        f"`python bench/bricked.py {n}` on {platform.machine()}, {os.cpu_count()} CPUs; Marschner–Lobb {n}³ f32 "
        f"({vol.data.nbytes / 1e9:.2f} GB) → 512², three peaks of width 0.002, split ε = 1e-3; fastest of 2 runs; "
        "stores of uncompressed chunks the brick's size. Max error against the f64 reference; "
        '"= whole": bit-identical to `rs.render` of the whole volume (`simd=False`).\n'
    )
    print("| run | bricks | time (s) | vs one process | max error | = whole | moved per frame |")
    print("|---|---|---|---|---|---|---|")
    for name, nb, t, err, same, moved in rows:
        print(f"| {name} | {nb} | {t:.2f} | {t / t_whole:.2f}× | {err:.1e} | {same} | {moved} |")
    print()
    print(
        "Moved per frame: waves, each brick's live rays in and changed rays back (56 B a ray each way); "
        "independent, each brick's footprint back (32 B a pixel).\n"
    )
    print(
        "Memory per worker (RSS sampled by the scheduler every 0.5 s during the two runs; idle: before them): "
        + "; ".join(
            f"{w} worker{'s' if w > 1 else ''}, {s}, {b}³: idle {i:.0f} MB, peak {p:.0f} MB"
            for (w, s, b), (i, p) in peaks.items()
        )
        + f". A 256³ brick of f32 with its ghost layer is {257**3 * 4 / 1e6:.0f} MB; a 512² frame of ray states "
        f"{512 * 512 * 48 / 1e6:.0f} MB, of RGBA float64 {512 * 512 * 32 / 1e6:.0f} MB.\n"
    )
    print("Cost model `T = T₀ + n_b·t_brick`, fitted on the 256³ and 128³ runs from memory, checked on 32³ bricks:\n")
    print("| schedule | T₀ (s) | t_brick (ms) | predicted, 4096 bricks (s) | measured (s) | max error | = whole |")
    print("|---|---|---|---|---|---|---|")
    for sched, (t0, tb, pred, meas, err, same) in fit.items():
        print(
            f"| {sched} | {t0:.2f} | {tb * 1e3:.1f} | {pred:.1f} | {meas:.1f} | {err:.1e} | {'yes' if same else 'no'} |"
        )
    print()
    if ct:
        print(
            f"CT head {ct['shape'][::-1]} (x, y, z) → 512², its scene's TF and camera, 32³ bricks, this process; "
            f"the whole volume {ct['whole']:.2f} s:\n"
        )
        print("| schedule | time (s) | vs whole | bricks read | = whole |")
        print("|---|---|---|---|---|")
        for sched in dist.SCHEDULES:
            t, reads, nb, same = ct[sched]
            print(f"| {sched} | {t:.2f} | {t / ct['whole']:.2f}× | {reads} of {nb} | {'yes' if same else 'no'} |")


if __name__ == "__main__":
    main()
