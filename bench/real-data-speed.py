#!/usr/bin/env python3
"""Split against VTK's fixed-point CPU mapper on real scans, side by side in one run: the four
scenes of the speed target (CT head with the bench TF, Colin27 MRI, Marschner–Lobb narrow
peaks, CT head with the automatic TF of ``raysplit view ct-head.nrrd``), each rendered by
split ε = 1e-3 with the vector path, split with ``simd=False`` and VTK at one voxel, interleaved
(on a processor with AVX-512, split on the AVX2 path too);
the median of RUNS is reported with each image's error against ``reference``. A timing harness,
not a test; needs the ``vtk`` package and the scans in ``../shared/data`` (or RAYSPLIT_DATA).

    python bench/real-data-speed.py [--runs N] [--json OUT.json] > docs/bench/real-data-speed.md

Also times the CT head at 1920×1080 (split only, each vector path) and, with ``--sizes``, time
against image size and volume size (Marschner–Lobb 128³ → 512³) for split on each path (the
processor's, the lower lane paths it runs, scalar) and VTK, with a plot.
"""

import argparse
import json
import os
import pathlib
import statistics
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
from harness import peaks_tf, vtk_available, vtk_render

import raysplit as rs
from raysplit import metrics
from raysplit._raysplit import _limit_vector_path

ROOT = pathlib.Path(__file__).resolve().parents[1]


def data_dir() -> pathlib.Path:
    env = os.environ.get("RAYSPLIT_DATA")
    return pathlib.Path(env) if env else ROOT.parent / "shared" / "data"


def scenes():
    d = data_dir()
    out = []
    ct = d / "ct-head.nrrd"
    if ct.exists():
        v, tf, cam, _ = rs.load_scene(ROOT / "bench/scenes/ct_head.json", size=(960, 540))
        out.append(("CT head (bench/scenes/ct_head.json), 960×540", v, tf, cam))
    mri = ROOT / "bench/scenes/mri_colin27.json"
    if (d / "mri-colin27-1mm.nii.gz").exists():
        v, tf, cam, _ = rs.load_scene(mri, size=(960, 540))
        out.append(("Colin27 MRI (bench/scenes/mri_colin27.json), 960×540", v, tf, cam))
    v = rs.marschner_lobb(128)
    cam = rs.Camera.orbit(v, yaw=30, pitch=25, width=512, height=512)
    out.append(("Marschner–Lobb 128³ → 512², peaks 0.002", v, peaks_tf(0.002), cam))
    if ct.exists():
        v, tf, cam, _ = rs.load_scene(ct, size=(512, 512))
        out.append(("CT head as a file (automatic TF, colour ramp), 512²", v, tf, cam))
    return out


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def lower_paths():
    """The lane paths below the one this processor takes that it also runs (each is timed)."""
    return ["avx2"] if rs.cpu_info() == "avx512" else []


def on_path(path, fn):
    """`fn()` with the vector path capped at `path`."""
    best = rs.cpu_info()
    try:
        if _limit_vector_path(path) != path:
            raise RuntimeError(f"this processor does not run the {path} path")
        return fn()
    finally:
        _limit_vector_path(best)


def row(name, vol, tf, cam, runs, use_vtk):
    ref = rs.render(vol, tf, cam, method="reference")
    rs.render(vol, tf, cam)  # builds the volume's macro grid and cell mask, as a viewer would
    split, plain, vtk = [], [], []
    lower = {p: [] for p in lower_paths()}
    img = pimg = vimg = None
    identical = True
    for _ in range(runs):
        img, s = timed(lambda: rs.render(vol, tf, cam, tolerance=1e-3))
        split.append(s)
        for p, times in lower.items():
            limg, s = on_path(p, lambda: timed(lambda: rs.render(vol, tf, cam, tolerance=1e-3)))
            times.append(s)
            identical &= bool((limg == img).all())
        pimg, s = timed(lambda: rs.render(vol, tf, cam, tolerance=1e-3, simd=False))
        plain.append(s)
        if use_vtk:
            vimg, s = vtk_render(vol, tf, cam, "fixed_point", min(vol.spacing))
            vtk.append(s)
    r = {
        "scene": name,
        "split_s": statistics.median(split),
        "split_no_simd_s": statistics.median(plain),
        "split_max_error": metrics.max_abs(img, ref),
        "split_mse": metrics.mse(img, ref),
        "no_simd_identical": bool((img == pimg).all()),
        "lower_paths_identical": identical,
        "all_runs": {"split": split, "no_simd": plain, "vtk": vtk, **lower},
    }
    for p, times in lower.items():
        r[f"split_{p}_s"] = statistics.median(times)
    if use_vtk:
        rgb = ref[..., :3]
        r.update(
            vtk_s=statistics.median(vtk),
            vtk_max_error=metrics.max_abs(vimg, rgb),
            vtk_mse=metrics.mse(vimg, rgb),
        )
    return r


def time_pair(vol, tf, cam, runs, use_vtk):
    """Median seconds of split (per path: this processor's, each lower one, scalar) and of VTK
    (None without it) for one scene, the paths interleaved run by run."""
    # A large volume's cell mask is built only once enough renders would have used it (here
    # by the fifth render of Marschner–Lobb 512³ at 512²): the warm-up renders until then.
    for _ in range(6):
        rs.render(vol, tf, cam)
    times = {rs.cpu_info(): [], **{p: [] for p in lower_paths()}, "scalar": []}
    vtk = []
    for _ in range(runs):
        for path, t in times.items():
            if path == "scalar":
                t.append(timed(lambda: rs.render(vol, tf, cam, simd=False))[1])
            elif path == rs.cpu_info():
                t.append(timed(lambda: rs.render(vol, tf, cam))[1])
            else:
                t.append(on_path(path, lambda: timed(lambda: rs.render(vol, tf, cam))[1]))
        if use_vtk:
            vtk.append(vtk_render(vol, tf, cam, "fixed_point", vol.spacing[0])[1])
    split = {p: statistics.median(t) for p, t in times.items()}
    return split, statistics.median(vtk) if use_vtk else None


def size_rows(runs, use_vtk):
    tf = peaks_tf(0.002)
    rows = []
    vol = rs.marschner_lobb(128)
    for px in (256, 512, 1024):
        cam = rs.Camera.orbit(vol, yaw=30, pitch=25, width=px, height=px)
        s, t = time_pair(vol, tf, cam, runs, use_vtk)
        rows.append({"axis": "image", "n": 128, "pixels": px, "split_s": s, "vtk_s": t})
    for n in (128, 256, 512):
        vol = rs.marschner_lobb(n)
        cam = rs.Camera.orbit(vol, yaw=30, pitch=25, width=512, height=512)
        s, t = time_pair(vol, tf, cam, runs, use_vtk)
        rows.append({"axis": "volume", "n": n, "pixels": 512, "split_s": s, "vtk_s": t})
    return rows


def plot(rows, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    for ax, axis, key, label in (
        (axes[0], "image", "pixels", "image side (pixels), ML 128³"),
        (axes[1], "volume", "n", "volume side (voxels), 512² image"),
    ):
        rs_ = [r for r in rows if r["axis"] == axis]
        xs = [r[key] for r in rs_]
        for path in rs_[0]["split_s"] if rs_ else []:
            ax.loglog(xs, [r["split_s"][path] for r in rs_], "o-", label=f"split ε=1e-3, {path}")
        if rs_ and rs_[0]["vtk_s"] is not None:
            ax.loglog(xs, [r["vtk_s"] for r in rs_], "s--", label="VTK fixed-point, 1 voxel")
        ax.set_xlabel(label)
        ax.set_ylabel("seconds")
        ax.minorticks_off()
        ax.set_xticks(xs, [str(x) for x in xs])
        ax.legend()
    fig.suptitle("Marschner–Lobb, peaks 0.002: time against image and volume size")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--json", type=pathlib.Path)
    ap.add_argument("--sizes", type=pathlib.Path, help="also time sizes and save the plot here (PNG)")
    ap.add_argument("--no-vtk", action="store_true")
    a = ap.parse_args(argv)
    if a.runs < 1:
        sys.exit("--runs must be at least 1")
    use_vtk = not a.no_vtk and vtk_available()
    rows = [row(*s, a.runs, use_vtk) for s in scenes()]
    report = {"vector_path": rs.cpu_info(), "runs": a.runs, "rows": rows}
    ct = data_dir() / "ct-head.nrrd"
    if ct.exists():
        v, tf, cam, _ = rs.load_scene(ROOT / "bench/scenes/ct_head.json", size=(1920, 1080))
        rs.render(v, tf, cam)
        report["ct_1080p_s"] = statistics.median(timed(lambda: rs.render(v, tf, cam))[1] for _ in range(a.runs))
        for p in lower_paths():
            report[f"ct_1080p_{p}_s"] = on_path(
                p, lambda: statistics.median(timed(lambda: rs.render(v, tf, cam))[1] for _ in range(a.runs))
            )
    if a.sizes:
        report["sizes"] = size_rows(a.runs, use_vtk)
        plot(report["sizes"], a.sizes)
    if a.json:
        a.json.write_text(json.dumps(report, indent=1))
    print(f"Vector path: `{report['vector_path']}`; median of {a.runs} interleaved runs.\n")
    lower = lower_paths()
    print(
        f"| scene | split ε=1e-3 ({report['vector_path']}) | "
        + "".join(f"split, {p} | " for p in lower)
        + "split, simd off | VTK fixed-point 1 voxel | VTK / split | "
        + "".join(f"VTK / split ({p}) | " for p in lower)
        + "VTK / split (simd off) | split max error | VTK max error |"
    )
    print("|---" * (8 + 2 * len(lower)) + "|")
    for r in rows:
        v = r.get("vtk_s")

        def ratio(key, r=r, v=v):
            return f"{v / r[key]:.2f}×" if v else "—"

        print(
            f"| {r['scene']} | {r['split_s']:.3f} s | "
            + "".join(f"{r[f'split_{p}_s']:.3f} s | " for p in lower)
            + f"{r['split_no_simd_s']:.3f} s | "
            + (f"{v:.3f} s" if v else "—")
            + f" | {ratio('split_s')} | "
            + "".join(f"{ratio(f'split_{p}_s')} | " for p in lower)
            + f"{ratio('split_no_simd_s')} | {r['split_max_error']:.1e} | "
            + (f"{r['vtk_max_error']:.2f}" if v else "—")
            + " |"
        )
    if not all(r["no_simd_identical"] and r["lower_paths_identical"] for r in rows):
        print("\n**Some path's image differs from the others'** (see the JSON): a bug to report.")
    if "ct_1080p_s" in report:
        others = "".join(f", {report[f'ct_1080p_{p}_s']:.3f} s on {p}" for p in lower_paths())
        print(f"\nCT head 1920×1080, split ε=1e-3: {report['ct_1080p_s']:.3f} s{others}")
    if "sizes" in report:
        paths = list(report["sizes"][0]["split_s"])
        print("\n| axis | volume | image | " + " | ".join(f"split, {p}" for p in paths) + " | VTK |")
        print("|---" * (4 + len(paths)) + "|")
        for r in report["sizes"]:
            t = f"{r['vtk_s']:.3f} s" if r["vtk_s"] else "—"
            split = " | ".join(f"{r['split_s'][p]:.3f} s" for p in paths)
            print(f"| {r['axis']} | {r['n']}³ | {r['pixels']}² | {split} | {t} |")


if __name__ == "__main__":
    main()
