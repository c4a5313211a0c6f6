"""Bricked rendering on a local Dask cluster, measured (a report, never a test).

    python bench/bricked.py [N] > docs/bench/distributed.md

Marschner–Lobb N³ (default 513: 511³ cells, f32, 0.5 GB) → 512², narrow peaks, split ε = 1e-3:
the whole volume in one process against the bricks from a Zarr store (uncompressed chunks of
the brick's size) in this process and on LocalClusters of 1 and 2 workers, bricks of 256³ and
128³ cells; compositing cost, bytes the workers send back, and each worker's peak memory. Then
many small bricks (32³) to check the stated cost model.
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


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 513
    from dask.distributed import Client, LocalCluster
    from distributed.diagnostics import MemorySampler

    vol = rs.marschner_lobb(n)
    tf = rs.TransferFunction.peaks([0.25, 0.5, 0.75], 0.002, 1000.0, COLORS)
    cam = rs.Camera.orbit(vol, yaw=30, pitch=25, width=512, height=512)
    rows = []
    # Cold, like every brick: a fresh volume (no kept cell mask) per run.
    t_whole, ref_img = best(
        lambda: rs.render(rs.Volume(vol.data, spacing=vol.spacing, origin=vol.origin), tf, cam, tolerance=1e-3)
    )
    ref = rs.render(vol, tf, cam, method="reference")
    rows.append(
        (
            "whole volume in memory, one process (2 threads; the baseline)",
            "—",
            t_whole,
            float(np.abs(ref_img - ref).max()),
            "—",
        )
    )
    tmp = tempfile.mkdtemp()
    io_path = os.path.join(tmp, "whole.zarr")
    z = zarr.create_array(io_path, shape=vol.data.shape, chunks=(256, 256, 256), dtype="f4", compressors=None)
    z[:] = vol.data

    def read_then_render():
        data = zarr.open_array(io_path, mode="r")[:]
        return rs.render(rs.Volume(data, spacing=vol.spacing, origin=vol.origin), tf, cam, tolerance=1e-3)

    t_io, _ = best(read_then_render)
    rows.append(
        (
            "whole volume read from a store (256³ chunks), then rendered, one process",
            "—",
            t_io,
            float(np.abs(ref_img - ref).max()),
            "—",
        )
    )
    t_mem, img = best(
        lambda: dist.render(vol.data, tf, cam, brick=(256, 256, 256), spacing=vol.spacing, origin=vol.origin)
    )
    rows.append(
        ("bricks 256³ of the array in memory, this process", "8 (K = 4)", t_mem, float(np.abs(img - ref).max()), "—")
    )
    stores = {}
    for b in (256, 128, 32):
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
    geo = dict(spacing=vol.spacing, origin=vol.origin)
    bytes_back = {}
    for b in (256, 128):
        bricks, counts = dist.plan_bricks(vol.data.shape, (b, b, b))
        lo = lambda br: np.asarray(vol.origin) + np.asarray(br.lo) * vol.spacing  # noqa: E731
        hi = lambda br: np.asarray(vol.origin) + np.asarray(br.hi) * vol.spacing  # noqa: E731
        fps = [dist.footprint(cam, lo(br), hi(br)) for br in bricks]
        bytes_back[b] = sum((y1 - y0) * (x1 - x0) * 32 for y0, y1, x0, x1 in fps)
        t, img = best(lambda b=b: dist.render(stores[b], tf, cam, brick=(b, b, b), **geo))
        rows.append(
            (
                f"bricks {b}³, this process",
                f"{len(bricks)} (K = {dist.max_bricks_per_ray(counts)})",
                t,
                float(np.abs(img - ref).max()),
                f"{bytes_back[b] / 1e6:.1f} MB",
            )
        )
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
            for b in (256, 128):
                sampler = MemorySampler()
                with sampler.sample(f"{b}"):
                    t, img = best(lambda b=b, c=c: dist.render(stores[b], tf, cam, client=c, brick=(b, b, b), **geo))
                peak = max(v for _, v in sampler.samples[f"{b}"]) / 1e6 / workers
                peaks[(workers, b)] = (idle, peak)
                rows.append(
                    (
                        f"bricks {b}³, {workers} worker{'s' if workers > 1 else ''} × {threads} thread{'s' if threads > 1 else ''}",
                        "",
                        t,
                        float(np.abs(img - ref).max()),
                        f"{bytes_back[b] / 1e6:.1f} MB",
                    )
                )
    # Compositing alone: every 128³ brick's footprint composited into one frame.
    bricks, _ = dist.plan_bricks(vol.data.shape, (128, 128, 128))
    pieces = []
    for br in bricks:
        y0, y1, x0, x1 = dist.footprint(
            cam,
            np.asarray(vol.origin) + np.asarray(br.lo) * vol.spacing,
            np.asarray(vol.origin) + np.asarray(br.hi) * vol.spacing,
        )
        pieces.append((y0, x0, np.full((y1 - y0, x1 - x0, 4), 0.01)))
    acc = np.zeros((512, 512, 4))
    t0 = time.perf_counter()
    for p in pieces:
        dist.composite_over(acc, p)
    t_comp = time.perf_counter() - t0
    px = sum(p[2].shape[0] * p[2].shape[1] for p in pieces)
    # Many small bricks: the per-brick cost the model charges.
    bricks32, counts32 = dist.plan_bricks(vol.data.shape, (32, 32, 32))
    t32, img32 = best(lambda: dist.render(stores[32], tf, cam, brick=(32, 32, 32), **geo), runs=1)

    print("# Bricked rendering on a local Dask cluster\n")
    print(
        f"`python bench/bricked.py {n}` on {platform.machine()}, {os.cpu_count()} CPUs; Marschner–Lobb {n}³ f32 "
        f"({vol.data.nbytes / 1e9:.2f} GB) → 512², three peaks of width 0.002, split ε = 1e-3; fastest of 2 runs; "
        "bricks from Zarr stores of uncompressed chunks the brick's size. Max error against the f64 reference.\n"
    )
    print("| run | bricks | time (s) | vs one process | max error | sent back per frame |")
    print("|---|---|---|---|---|---|")
    for name, nb, t, err, sent in rows:
        print(f"| {name} | {nb} | {t:.2f} | {t / t_whole:.2f}× | {err:.1e} | {sent} |")
    print()
    print(
        f"Compositing every 128³ brick's footprint ({len(pieces)} pieces, {px / 1e6:.2f} M pixels, "
        f"{px / 512**2:.1f}× the frame) into one 512² image: {t_comp * 1e3:.0f} ms.\n"
    )
    print(
        "Memory per worker (RSS sampled by the scheduler every 0.5 s during the two runs; idle: before them): "
        + "; ".join(
            f"{w} worker{'s' if w > 1 else ''}, {b}³ bricks: idle {i:.0f} MB, peak {p:.0f} MB"
            for (w, b), (i, p) in peaks.items()
        )
        + f". A 256³ brick of f32 with its ghost layer is {257**3 * 4 / 1e6:.0f} MB, a 512² float64 image 8 MB.\n"
    )
    print(
        f"Many small bricks: {len(bricks32)} bricks of 32³ (K = {dist.max_bricks_per_ray(counts32)}) in this process "
        f"{t32:.2f} s, max error {float(np.abs(img32 - ref).max()):.1e}."
    )


if __name__ == "__main__":
    main()
