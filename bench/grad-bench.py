"""Forward against forward + backward (DESIGN §13): ``rs.render`` and ``rs.render_vjp`` at the
same ε, side by side, on the CT head scene and Marschner–Lobb: with every gradient, and with
the TF's alone (``wrt="tf"``, what a TF fit asks for), and with the voxels' alone
(``wrt="volume"``, what a reconstruction of the volume asks for); the median of interleaved runs
and each call's peak memory above what the process held before it.

    python bench/grad-bench.py [--runs 5] [--size 512] [--large] [--scalar] [--out docs/bench/gradients.md]

``--large`` adds Marschner–Lobb 384³ (more voxels than the backward's per-group sums fit, so
its voxel gradients share one sum among the threads). ``--scalar`` adds the same pair with
``simd=False`` (the forward on the scalar path; ``render_vjp``'s one walk is scalar either way).

A benchmark harness, not a test: it asserts nothing. Peak memory is Linux's VmHWM, reset before
each call through /proc/self/clear_refs (elsewhere it is left out).
"""

from __future__ import annotations

import argparse
import functools
import pathlib
import platform
import statistics
import time

import numpy as np

import raysplit as rs

ROOT = pathlib.Path(__file__).resolve().parent.parent


def _status(field: str) -> int | None:
    try:
        for line in pathlib.Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return None


def peak_of(call):
    """(seconds, bytes above the resident set before the call at its peak, or None)."""
    try:
        pathlib.Path("/proc/self/clear_refs").write_text("5")
        before = _status("VmRSS")
    except OSError:
        before = None
    t = time.perf_counter()
    call()
    dt = time.perf_counter() - t
    after = _status("VmHWM") if before is not None else None
    return dt, (after - before if after is not None else None)


def cpu_name() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def scenes(size: int, large: bool):
    vol, tf, cam, _ = rs.load_scene(ROOT / "bench" / "scenes" / "ct_head.json", size=(size, size))
    nz, ny, nx = vol.shape
    yield f"CT head {nx}×{ny}×{nz} int16 (bench/scenes/ct_head.json)", vol, tf, cam
    ml = rs.marschner_lobb(128)
    peaks = rs.TransferFunction.peaks([0.25, 0.5, 0.75], 0.1, 20.0, [[0.9, 0.3, 0.2], [0.2, 0.8, 0.3], [0.2, 0.3, 0.9]])
    yield "Marschner–Lobb 128³, three peaks", ml, peaks, rs.Camera.orbit(ml, yaw=30, pitch=25, width=size, height=size)
    if large:
        ml = rs.marschner_lobb(384)
        cam = rs.Camera.orbit(ml, yaw=30, pitch=25, width=size, height=size)
        yield "Marschner–Lobb 384³, three peaks", ml, peaks, cam


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--size", type=int, default=512, help="image width and height")
    ap.add_argument("--tolerance", type=float, default=1e-3)
    ap.add_argument("--large", action="store_true", help="add Marschner–Lobb 384³")
    ap.add_argument("--scalar", action="store_true", help="add forward and every gradient with simd=False")
    ap.add_argument("--out", type=pathlib.Path, help="write a markdown table here")
    a = ap.parse_args()
    rows = []
    for name, vol, tf, cam in scenes(a.size, a.large):
        opts = {"method": "split", "tolerance": a.tolerance}
        w = np.full((cam.height, cam.width, 4), 0.25)
        # Warm: the macro grid and cell mask the volume keeps between renders.
        rs.render(vol, tf, cam, **opts)
        rs.render_vjp(vol, tf, cam, w, **opts)
        fwd, both, tf_only, vol_only, mem_f, mem_b, mem_t = [], [], [], [], [], [], []
        fwd_s, both_s = [], []
        for _ in range(a.runs):
            t, m = peak_of(functools.partial(rs.render, vol, tf, cam, **opts))
            fwd.append(t)
            mem_f.append(m)
            t, m = peak_of(functools.partial(rs.render_vjp, vol, tf, cam, w, **opts))
            both.append(t)
            mem_b.append(m)
            t, m = peak_of(functools.partial(rs.render_vjp, vol, tf, cam, w, wrt="tf", **opts))
            tf_only.append(t)
            mem_t.append(m)
            vol_only.append(peak_of(functools.partial(rs.render_vjp, vol, tf, cam, w, wrt="volume", **opts))[0])
            if a.scalar:
                fwd_s.append(peak_of(functools.partial(rs.render, vol, tf, cam, simd=False, **opts))[0])
                both_s.append(peak_of(functools.partial(rs.render_vjp, vol, tf, cam, w, simd=False, **opts))[0])
        f, b, t, v = (statistics.median(x) for x in (fwd, both, tf_only, vol_only))
        mib = lambda ms: "–" if None in ms else f"{max(0, *ms) / 2**20:.0f}"  # noqa: E731
        row = (name, f"{cam.width}×{cam.height}", f * 1e3, b * 1e3, b / f, t * 1e3, t / f, v * 1e3, v / f)
        fs, bs = (statistics.median(x) if x else None for x in (fwd_s, both_s))
        rows.append((*row, mib(mem_f), mib(mem_b), mib(mem_t), fs, bs))
        scalar = (
            f", simd=False: forward {fs * 1e3:.0f} ms, every gradient {bs * 1e3:.0f} ms ({bs / fs:.1f}×)" if fs else ""
        )
        print(
            f"{name}: forward {f * 1e3:.0f} ms, forward + backward {b * 1e3:.0f} ms ({b / f:.1f}×), "
            f"TF only {t * 1e3:.0f} ms ({t / f:.1f}×), voxels only {v * 1e3:.0f} ms ({v / f:.1f}×), "
            f"peak memory above the process {mib(mem_f)} / {mib(mem_b)} / {mib(mem_t)} MiB{scalar}"
        )
    machine = f"{cpu_name()}, {rs.cpu_info()} path, threads: all ({__import__('os').cpu_count()} CPUs)"
    head = (
        "| scene | image | forward (ms) | forward + backward (ms) | ratio | TF only (ms) | ratio | "
        "voxels only (ms) | ratio | peak memory forward / all / TF only (MiB) |"
    )
    rule = "|---|---|---|---|---|---|---|---|---|---|"
    if a.scalar:
        head += " `simd=False`: forward (ms) | forward + backward (ms) | ratio |"
        rule += "---|---|---|"
    lines = [head, rule]
    for name, img, f, b, r, t, rt, v, rv, mf, mb, mt, fs, bs in rows:
        line = (
            f"| {name} | {img} | {f:.0f} | {b:.0f} | {r:.1f}× | {t:.0f} | {rt:.1f}× | {v:.0f} | {rv:.1f}× | "
            f"{mf} / {mb} / {mt} |"
        )
        if fs:
            line += f" {fs * 1e3:.0f} | {bs * 1e3:.0f} | {bs / fs:.1f}× |"
        lines.append(line)
    table = "\n".join(lines)
    print(f"\nMachine: {machine}; split, ε = {a.tolerance}, median of {a.runs} interleaved runs\n\n{table}")
    if a.out:
        a.out.write_text(
            f"Machine: {machine}; split, ε = {a.tolerance}, median of {a.runs} interleaved runs "
            f"(`python bench/grad-bench.py --runs {a.runs} --size {a.size}{' --large' if a.large else ''}{' --scalar' if a.scalar else ''}`).\n\n{table}\n"
        )


if __name__ == "__main__":
    main()
