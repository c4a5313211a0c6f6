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


def wave_bytes(data, tf, cam, brick, geo, count_rays=False):
    """Bytes the waves schedule moves per frame: each brick's live rays in (pixel index and
    state, 56 B) and the rays it changed back (56 B), replaying the schedule's own steps."""
    shape = data.shape
    bricks, counts = dist.plan_bricks(shape, brick)
    cuts = [sorted({b.lo[a] for b in bricks} | {b.hi[a] for b in bricks}) for a in range(3)]
    cw = [[geo["origin"][a] + c * geo["spacing"][a] for c in cuts[a]] for a in range(3)]
    state = dist._initial_state(cam.width * cam.height)
    ert = dist._ert("split", 1e-3)
    moved = rays = 0
    for wave in dist.visibility_waves(bricks, counts, cw, cam):
        for b in wave:
            cut = dist._cut(state, dist.brick_pixels(cam, b, geo["spacing"], geo["origin"]), ert)
            rays += len(cut[0])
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
    return rays if count_rays else moved


def rays_handed(data, tf, cam, brick, geo, schedule):
    """Rays the bricks are given per frame: waves, the live rays of each footprint (replayed);
    independent, every footprint pixel."""
    bricks, _ = dist.plan_bricks(data.shape, brick)
    if schedule == "independent":
        return sum(len(dist.brick_pixels(cam, b, geo["spacing"], geo["origin"])) for b in bricks)
    return wave_bytes(data, tf, cam, brick, geo, count_rays=True)


def main():
    # The stores (about 2 GB) go with the run.
    with tempfile.TemporaryDirectory(prefix="raysplit-bricked-") as tmp:
        run(tmp)


def run(tmp):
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
    # The overhead target, at 256³ bricks from memory: the three renders interleaved, five
    # rounds, the fastest of each (this machine's noise moves single runs by 20 % and more).
    rounds = {"whole": [], "waves": [], "independent": []}
    for _ in range(5):
        for name in rounds:
            t0 = time.perf_counter()
            if name == "whole":
                rs.render(rs.Volume(vol.data, **geo), tf, cam, tolerance=1e-3, simd=False)
            else:
                dist.render(vol.data, tf, cam, brick=(256, 256, 256), schedule=name, **geo)
            rounds[name].append(time.perf_counter() - t0)
    overhead = {k: min(v) for k, v in rounds.items()}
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
            # (schedule, brick, the store's chunks): the last, 256³ bricks of 128³ chunks (what
            # `convert` writes by default), reads a brick a small chunk at a time.
            for sched, b, ch in (
                ("waves", 256, 256),
                ("waves", 128, 128),
                ("independent", 256, 256),
                ("waves", 256, 128),
            ):
                sampler = MemorySampler()
                with sampler.sample("run"):
                    t, img = best(
                        lambda b=b, c=c, s=sched, ch=ch: dist.render(
                            stores[ch], tf, cam, client=c, brick=(b, b, b), schedule=s, **geo
                        )
                    )
                peak = max(v for _, v in sampler.samples["run"]) / 1e6 / workers
                peaks[(workers, sched, b, ch)] = (idle, peak)
                w = f"{workers} worker{'s' if workers > 1 else ''} × {threads} thread{'s' if threads > 1 else ''}"
                what = f"bricks {b}³ from the store" + (f" of {ch}³ chunks" if ch != b else "")
                row(f"{what}, {w}, {sched}", layouts[b][1], t, img, sent[(sched, b)])
    # The cost model T = T_whole + n_b·t_brick + R·t_ray, from components measured on their
    # own (not fitted to bricked runs): t_ray, one ray set up for the whole volume and walked to
    # a brick it misses; t_brick, a brick's fixed cost (its pixels, the live-ray cut, the Volume
    # and its accelerators, one ray integrated), over 50 bricks of 32³. R: rays handed to bricks.
    shape = vol.data.shape
    b0 = dist.plan_bricks(shape, (32, 32, 32))[0][0]
    part = rs.Volume(np.ascontiguousarray(vol.data[b0.vertex_slices()]), spacing=vol.spacing)
    miss = np.setdiff1d(np.arange(512 * 512), dist.brick_pixels(cam, b0, vol.spacing, vol.origin))
    kw = dict(offset=(0, 0, 0), shape=shape, origin=vol.origin, spacing=vol.spacing, pixels=miss)
    t, _ = best(lambda: rs.integrate_brick(part, tf, cam, **kw), runs=3)
    t_ray = t / len(miss)
    all32 = dist.plan_bricks(shape, (32, 32, 32))[0]
    some = all32[min(1000, len(all32) // 2) :][:50]
    st = dist._initial_state(512 * 512)

    def fixed():
        for b in some:
            pix, states = dist._cut(st, dist.brick_pixels(cam, b, vol.spacing, vol.origin), 5e-4)
            block = vol.data[b.vertex_slices()]
            dist.integrate_block(
                block, b, shape, vol.spacing, vol.origin, tf, cam, (pix[:1], states[:1]), 1e-3, {"method": "split"}
            )

    t, _ = best(fixed)
    t_brick = t / len(some)
    model = []
    for b in (256, 128, 64, 32):
        nb = layouts.get(b, (len(dist.plan_bricks(shape, (b, b, b))[0]),))[0]
        rays = rays_handed(vol.data, tf, cam, (b, b, b), geo, "waves")
        pred = t_whole + nb * t_brick + rays * t_ray
        if (("waves", b)) in t_mem:
            meas = t_mem[("waves", b)]
        else:
            meas, _ = best(lambda b=b: dist.render(vol.data, tf, cam, brick=(b, b, b), **geo), runs=1)
        model.append((b, nb, rays, pred, meas))
    # Compositing alone: the independent schedule's tree over every 128³ brick's footprint, and
    # the waves schedule's merges of a frame's states (one per wave).
    pieces = []
    for br in dist.plan_bricks(vol.data.shape, (128, 128, 128))[0]:
        y0, y1, x0, x1 = dist.footprint(
            cam,
            np.asarray(vol.origin) + np.asarray(br.lo) * vol.spacing,
            np.asarray(vol.origin) + np.asarray(br.hi) * vol.spacing,
        )
        pieces.append((y0, x0, np.full((y1 - y0, x1 - x0, 4), 0.01)))
    t_tree, _ = best(lambda: dist._composite_tree(pieces))
    px = sum(p[2].shape[0] * p[2].shape[1] for p in pieces)
    st = dist._initial_state(512 * 512)
    changed = (np.arange(0, 512 * 512, 3), np.ones((512 * 512 // 3 + 1, 6)))
    t_merge, _ = best(lambda: dist._merge(st, changed))
    # Early ray termination across bricks: the CT head, whose bone stops most rays.
    here = os.path.dirname(os.path.abspath(__file__))
    ct = None
    try:
        cvol, ctf, ccam, _ = rs.load_scene(os.path.join(here, "scenes", "ct_head.json"), size=(512, 512))
        cgeo = dict(spacing=cvol.spacing, origin=cvol.origin)
        opaque = rs.TransferFunction(
            density=ctf.density, absorption=ctf.absorption, color=ctf.color, opacity_scale=20 * ctf.opacity_scale
        )
        nb = len(dist.plan_bricks(cvol.data.shape, (64, 64, 64))[0])
        ct = {"shape": cvol.data.shape, "rows": []}
        for label, t_f in (("the scene's TF", ctf), ("its absorption × 20 (opaque bone)", opaque)):
            t_ct, ct_whole = best(lambda t_f=t_f: rs.render(rs.Volume(cvol.data, **cgeo), t_f, ccam, simd=False))
            for sched in dist.SCHEDULES:
                src = Counted(cvol.data)
                t, img = best(
                    lambda s=sched, src=src, t_f=t_f: dist.render(
                        src, t_f, ccam, brick=(64, 64, 64), schedule=s, **cgeo
                    )
                )
                ct["rows"].append((label, sched, t_ct, t, src.reads // 2, nb, np.array_equal(img, ct_whole)))
    except (OSError, ValueError) as e:
        print(f"(CT head skipped: {e})", file=sys.stderr)

    print("# Bricked rendering on a local Dask cluster\n")
    print(
        f"`python bench/bricked.py {n}` on {platform.machine()}, {os.cpu_count()} CPUs; Marschner–Lobb {n}³ f32 "
        f"({vol.data.nbytes / 1e9:.2f} GB) → 512², three peaks of width 0.002, split ε = 1e-3; fastest of 2 runs; "
        "stores of uncompressed chunks the brick's size unless a row names them. Max error against the f64 reference; "
        '"= whole": bit-identical to `rs.render` of the whole volume (`simd=False`).\n'
    )
    print(
        f"Overhead at 256³ bricks from memory, the renders interleaved over five rounds (fastest of each): the whole "
        f"volume {overhead['whole']:.2f} s, waves {overhead['waves']:.2f} s "
        f"({overhead['waves'] / overhead['whole']:.2f}×), independent {overhead['independent']:.2f} s "
        f"({overhead['independent'] / overhead['whole']:.2f}×).\n"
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
        f"Compositing: the independent schedule's tree over every 128³ brick's footprint ({len(pieces)} pieces, "
        f"{px / 1e6:.2f} M pixels) {t_tree * 1e3:.0f} ms on one core; a waves merge (a 512² frame of states, a third "
        f"of its rays changed) {t_merge * 1e3:.0f} ms.\n"
    )
    print(
        "Memory per worker (RSS sampled by the scheduler every 0.5 s during the two runs; idle: before them): "
        + "; ".join(
            f"{w} worker{'s' if w > 1 else ''}, {s}, {b}³{f' of {ch}³ chunks' if ch != b else ''}: "
            f"idle {i:.0f} MB, peak {p:.0f} MB"
            for (w, s, b, ch), (i, p) in peaks.items()
        )
        + f". A 256³ brick of f32 with its ghost layer is {257**3 * 4 / 1e6:.0f} MB; a 512² frame of ray states "
        f"{512 * 512 * 48 / 1e6:.0f} MB, of RGBA float64 {512 * 512 * 32 / 1e6:.0f} MB.\n"
    )
    print(
        f"Cost model, waves in this process: `T = T_whole + n_b·t_brick + R·t_ray` with components measured on their "
        f"own: t_ray = {t_ray * 1e6:.2f} µs (a ray set up for the whole volume and walked to a brick it misses), "
        f"t_brick = {t_brick * 1e3:.2f} ms (a 32³ brick's fixed cost: pixels, cut, Volume, accelerators, one ray), "
        f"T_whole = {t_whole:.2f} s (the baseline). No bricked run is fitted:\n"
    )
    print("| bricks | n_b | R, rays handed (M) | predicted (s) | measured (s) | measured / predicted |")
    print("|---|---|---|---|---|---|")
    for b, nb, rays, pred, meas in model:
        print(f"| {b}³ | {nb} | {rays / 1e6:.2f} | {pred:.2f} | {meas:.2f} | {meas / pred:.2f} |")
    print()
    if ct:
        print(
            f"CT head {ct['shape'][::-1]} (x, y, z) → 512², its scene's camera, 64³ bricks, this process (early ray "
            "termination across bricks: a brick no live ray reaches is not read):\n"
        )
        print("| TF | schedule | whole volume (s) | bricked (s) | vs whole | bricks read | = whole |")
        print("|---|---|---|---|---|---|---|")
        for label, sched, tw, t, reads, nb, same in ct["rows"]:
            print(
                f"| {label} | {sched} | {tw:.2f} | {t:.2f} | {t / tw:.2f}× | {reads} of {nb} | {'yes' if same else 'no'} |"
            )


if __name__ == "__main__":
    main()
