"""Evaluation harness: the paper's figures as a command, and peers measured side by side.

``python bench/harness.py [--quick | --tiny] --out DIR`` writes ``DIR/report.json`` (every
number), ``DIR/report.md`` (tables) and PNG plots (matplotlib). Timings are reported, never
asserted; errors are per premultiplied channel against ``method="reference"``.

1. Marschner-Lobb (paper section 3, Fig. 5 and 6): three triangular peaks of log-spaced widths,
   several camera yaws; stepping, pre-integration and split against the reference; time, MSE,
   max error, PSNR and REC curves; plots of REC curves, time against step size and per-pixel
   error images scaled by x^0.3.
2. Real CT (paper Table 1): the CT head, split Simpson-10 against constant stepping, where
   converged stepping halves the step until no pixel changes by more than 1/256.
3. Peers: VTK's ``vtkFixedPointVolumeRayCastMapper`` (CPU) and ``vtkGPUVolumeRayCastMapper``
   (Mesa through EGL here) on the same volume, TF, camera and resolution, when ``vtk`` is
   installed. The mapping of conventions is in :func:`vtk_render`, checked on a constant volume.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import pathlib
import sys
import time

import numpy as np

import raysplit as rs
from raysplit import metrics

COLORS = [[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]]
ROOT = pathlib.Path(__file__).resolve().parents[1]
# The CT head's TF is the example scene's (skin + bone; HU, σ per mm): one definition.
CT_TF = {
    k: v
    for k, v in json.loads((ROOT / "bench" / "scenes" / "ct_head.json").read_text())["transfer_function"].items()
    if k in ("density", "absorption", "color")
}


class Progress:
    """A one-line progress report on stderr."""

    def __init__(self, total: int, quiet: bool = False):
        self.total, self.done, self.quiet, self.start = total, 0, quiet, time.perf_counter()

    def step(self, what: str):
        self.done += 1
        if not self.quiet:
            el = time.perf_counter() - self.start
            print(f"\r[{self.done:3d}/{self.total}] {el:7.1f} s  {what:<60.60}", end="", file=sys.stderr, flush=True)

    def close(self):
        if not self.quiet:
            print(file=sys.stderr)


def peaks_tf(width: float) -> rs.TransferFunction:
    """Three peaks at 0.25/0.5/0.75 of height 2/width (constant optical depth per surface)."""
    return rs.TransferFunction.peaks([0.25, 0.5, 0.75], width, 2.0 / width, COLORS)


REPEAT_BELOW = 1.0  # seconds: faster runs are repeated and the fastest time kept


def timed(fn, repeats: int = 3):
    """``(fn(), seconds)``. A run under ``REPEAT_BELOW`` is repeated ``repeats`` times in all and the
    fastest time kept: this machine is noisy, and the same rule holds for every method and peer."""
    t0 = time.perf_counter()
    out = fn()
    best = time.perf_counter() - t0
    if best < REPEAT_BELOW:
        for _ in range(repeats - 1):
            t0 = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t0)
    return out, best


def timed_pair(fa, fb, repeats: int = 5):
    """Fastest seconds of ``fa`` and of ``fb``, run alternately ``repeats`` times each: a ratio
    of two settings (threads, skipping) from side-by-side runs, so that a slow phase of this
    noisy machine falls on both."""
    best = [math.inf, math.inf]
    for _ in range(repeats):
        for i, fn in enumerate((fa, fb)):
            t0 = time.perf_counter()
            fn()
            best[i] = min(best[i], time.perf_counter() - t0)
    return best[0], best[1]


def error_row(img, ref) -> dict:
    x, frac = metrics.rec_curve(img, ref)
    return {
        "mse": metrics.mse(img, ref),
        "max_error": metrics.max_abs(img, ref),
        "psnr": metrics.psnr(img, ref),
        "rec_x": x.tolist(),
        "rec_fraction": frac.tolist(),
    }


# ---------------------------------------------------------------------------------------------
# VTK


def vtk_render(vol: rs.Volume, tf: rs.TransferFunction, cam: rs.Camera, mapper: str, sample_distance: float):
    """Renders with VTK under our conventions; returns (premultiplied RGB over black in [0,1],
    seconds of the timed second render).

    Mapping: vtkImageData with our origin and spacing holds the vertex values (x fastest, as
    ours); linear interpolation, no shading; the camera's position, focal point, view-up and
    vertical view angle are ours. VTK's per-sample opacity is ``1 − (1 − o)^(Δ/u)`` with
    ``u = ScalarOpacityUnitDistance``; ours is ``1 − e^(−σΔ)``, so with ``u = 1`` world unit
    ``o(v) = 1 − e^(−σ(v))``. That is not linear between TF points, so σ is resampled at 4096
    points before the conversion. Sample distances are fixed (auto-adjust off), and the image
    is read back as 8-bit RGBA (VTK's framebuffer here), compared on RGB.
    """
    import vtk
    from vtk.util import numpy_support as ns

    data = np.ascontiguousarray(vol.data, dtype=np.float32)
    img = vtk.vtkImageData()
    nz, ny, nx = data.shape
    img.SetDimensions(nx, ny, nz)
    img.SetSpacing(*vol.spacing)
    img.SetOrigin(*vol.origin)
    img.GetPointData().SetScalars(ns.numpy_to_vtk(data.ravel(), deep=True))
    lo, hi = vol.value_range
    d = np.array(tf.density)
    grid = np.unique(np.concatenate([np.linspace(min(lo, d[0]), max(hi, d[-1]), 4096), d]))
    otf = vtk.vtkPiecewiseFunction()
    ctf = vtk.vtkColorTransferFunction()
    for v in grid:
        otf.AddPoint(float(v), 1.0 - math.exp(-tf.sigma(float(v))))
    for v, c in zip(tf.density, tf.color):
        ctf.AddRGBPoint(float(v), *c)
    prop = vtk.vtkVolumeProperty()
    prop.SetScalarOpacity(otf)
    prop.SetColor(ctf)
    prop.SetInterpolationTypeToLinear()
    prop.ShadeOff()
    prop.SetScalarOpacityUnitDistance(1.0)
    m = vtk.vtkFixedPointVolumeRayCastMapper() if mapper == "fixed_point" else vtk.vtkGPUVolumeRayCastMapper()
    m.SetInputData(img)
    m.SetAutoAdjustSampleDistances(0)
    m.SetSampleDistance(sample_distance)
    if mapper == "fixed_point":
        m.SetImageSampleDistance(1.0)
    volume = vtk.vtkVolume()
    volume.SetMapper(m)
    volume.SetProperty(prop)
    ren = vtk.vtkRenderer()
    ren.SetBackground(0, 0, 0)
    ren.AddVolume(volume)
    c = ren.GetActiveCamera()
    c.SetPosition(*cam.eye)
    c.SetFocalPoint(*cam.target)
    c.SetViewUp(*cam.up)
    c.SetViewAngle(cam.fov_y)
    ren.ResetCameraClippingRange()
    win = vtk.vtkRenderWindow()
    win.SetOffScreenRendering(1)
    win.AddRenderer(ren)
    win.SetSize(cam.width, cam.height)
    win.Render()  # first render builds textures and shaders: not timed
    _, secs = timed(win.Render)
    w2i = vtk.vtkWindowToImageFilter()
    w2i.SetInput(win)
    w2i.SetInputBufferTypeToRGBA()
    w2i.ReadFrontBufferOff()
    w2i.Update()
    px = ns.vtk_to_numpy(w2i.GetOutput().GetPointData().GetScalars()).reshape(cam.height, cam.width, 4)
    win.Finalize()
    # VTK's image rows start at the bottom; ours at the top.
    return px[::-1, :, :3].astype(np.float64) / 255.0, secs


def vtk_available() -> bool:
    try:
        import vtk  # noqa: F401
    except ImportError:
        return False
    return True


def vtk_constant_check() -> dict:
    """The mapping on a constant volume: the centre ray crosses a known length."""
    vol = rs.Volume(np.full((9, 9, 9), 0.5, np.float32))
    tf = rs.TransferFunction(density=[0, 1], absorption=[0.2, 0.2], color=[[1.0, 0.5, 0.25]] * 2)
    cam = rs.Camera(eye=(4, -30, 4), target=(4, 4, 4), up=(0, 0, 1), fov_y=10, width=33, height=33)
    want = (1 - math.exp(-0.2 * 8)) * np.array([1.0, 0.5, 0.25])
    ours = rs.render(vol, tf, cam)[16, 16, :3]
    out = {"closed_form": want.tolist(), "raysplit": ours.tolist()}
    for mapper in ("fixed_point", "gpu"):
        img, _ = vtk_render(vol, tf, cam, mapper, 0.05)
        out[mapper] = img[16, 16].tolist()
    return out


# ---------------------------------------------------------------------------------------------
# Sections


def ml_section(cfg: dict, out: pathlib.Path, progress: Progress, plots: bool) -> dict:
    vol = rs.marschner_lobb(cfg["n"])
    spacing = vol.spacing[0]
    methods = [("stepping", {"method": "stepping", "step": s}, s) for s in cfg["steps"]]
    methods += [("preintegrated", {"method": "preintegrated", "step": s}, s) for s in cfg["preint_steps"]]
    methods += [
        ("split simpson-10", {"quadrature": "simpson", "samples": 10}, None),
        ("split adaptive 1e-3", {"tolerance": 1e-3}, None),
        ("split adaptive 1e-5", {"tolerance": 1e-5}, None),
    ]
    rows = []
    images = {}
    for width in cfg["widths"]:
        tf = peaks_tf(width)
        for yaw in cfg["yaws"]:
            cam = rs.Camera.orbit(vol, yaw=yaw, pitch=25, width=cfg["size"], height=cfg["size"])
            ref, t_ref = timed(lambda cam=cam, tf=tf: rs.render(vol, tf, cam, method="reference"))
            progress.step(f"ML width {width:g} yaw {yaw}: reference")
            rows.append({"width": width, "yaw": yaw, "method": "reference", "step_voxels": None, "seconds": t_ref})
            for name, kw, step in methods:
                img, secs = timed(lambda kw=kw, cam=cam, tf=tf: rs.render(vol, tf, cam, **kw))
                label = f"{name} {step:g} voxel" if step is not None else name
                progress.step(f"ML width {width:g} yaw {yaw}: {label}")
                rows.append(
                    {
                        "width": width,
                        "yaw": yaw,
                        "method": label,
                        "kind": name,
                        "step_voxels": step,
                        "seconds": secs,
                        **error_row(img, ref),
                    }
                )
                if yaw == cfg["yaws"][0]:
                    images[(width, label)] = metrics.pixel_error(img, ref)
            if cfg.get("vtk") and yaw == cfg["yaws"][0] and width == cfg["widths"][-1]:
                for mapper in ("fixed_point", "gpu"):
                    for s in cfg["vtk_steps"]:
                        try:
                            img, secs = vtk_render(vol, tf, cam, mapper, s * spacing)
                        except Exception as e:  # a peer that cannot run is reported, not fatal
                            rows.append(
                                {"width": width, "yaw": yaw, "method": f"vtk {mapper} {s:g} voxel", "error": str(e)}
                            )
                            continue
                        progress.step(f"ML width {width:g}: vtk {mapper} {s:g}")
                        rows.append(
                            {
                                "width": width,
                                "yaw": yaw,
                                "method": f"vtk {mapper} {s:g} voxel",
                                "kind": f"vtk {mapper}",
                                "step_voxels": s,
                                "seconds": secs,
                                **error_row(img, ref[..., :3]),
                            }
                        )
    if plots:
        ml_plots(rows, images, cfg, out)
    return {"volume": f"marschner_lobb {cfg['n']}", "size": cfg["size"], "rows": rows}


def ml_plots(rows, images, cfg, out):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    widths = cfg["widths"]
    fig, axes = plt.subplots(1, len(widths), figsize=(5 * len(widths), 4), squeeze=False)
    for ax, w in zip(axes[0], widths):
        for r in rows:
            if r["width"] == w and r["yaw"] == cfg["yaws"][0] and "rec_x" in r:
                ax.semilogx(r["rec_x"], r["rec_fraction"], label=r["method"])
        ax.set_title(f"REC, peak width {w:g}")
        ax.set_xlabel("error x")
        ax.set_ylabel("fraction of pixels ≤ x")
        ax.grid(True, alpha=0.3)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "rec_curves.png", dpi=80)
    plt.close(fig)

    fig, axes = plt.subplots(1, len(widths), figsize=(5 * len(widths), 4), squeeze=False)
    for ax, w in zip(axes[0], widths):
        sel = [r for r in rows if r["width"] == w and r["yaw"] == cfg["yaws"][0] and "seconds" in r]
        for kind in sorted({r.get("kind") for r in sel if r.get("step_voxels") is not None}):
            pts = sorted((r["step_voxels"], r["seconds"]) for r in sel if r.get("kind") == kind)
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], "o-", label=kind)
        for r in sel:
            if r["method"].startswith("split"):
                ax.axhline(
                    r["seconds"], ls="--", lw=1, label=r["method"], color="C5" if "simpson" in r["method"] else "C6"
                )
        ax.set_title(f"time vs step, peak width {w:g}")
        ax.set_xlabel("step (voxels)")
        ax.set_ylabel("seconds")
        ax.grid(True, alpha=0.3)
    axes[0][-1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "time_vs_step.png", dpi=80)
    plt.close(fig)

    keys = [k for k in images if k[0] == widths[-1]]
    fig, axes = plt.subplots(1, len(keys), figsize=(3 * len(keys), 3.3), squeeze=False)
    for ax, k in zip(axes[0], keys):
        ax.imshow(images[k] ** 0.3, vmin=0, vmax=1, cmap="viridis")
        ax.set_title(k[1], fontsize=8)
        ax.axis("off")
    fig.suptitle(f"per-pixel error$^{{0.3}}$, peak width {widths[-1]:g}")
    fig.tight_layout()
    fig.savefig(out / "error_images.png", dpi=80)
    plt.close(fig)


def ct_section(cfg: dict, progress: Progress) -> dict:
    path = cfg["ct_path"]
    if path is None or not path.exists():
        return {"skipped": f"{path} not found (give --ct PATH)"}
    vol = rs.Volume.load(path)
    tf = rs.TransferFunction(**CT_TF)
    w, h = cfg["ct_size"]
    cam = rs.Camera.orbit(vol, yaw=120, pitch=20, fov_y=35, width=w, height=h)
    ref, t_ref = timed(lambda: rs.render(vol, tf, cam, method="reference"))
    progress.step("CT: reference")
    rows = [{"method": "reference", "seconds": t_ref}]
    for n in cfg["ct_simpson"]:
        img, secs = timed(lambda n=n: rs.render(vol, tf, cam, quadrature="simpson", samples=n))
        progress.step(f"CT: split simpson-{n}")
        rows.append(
            {
                "method": f"split simpson-{n}",
                "seconds": secs,
                "mse": metrics.mse(img, ref),
                "max_error": metrics.max_abs(img, ref),
            }
        )
    img, secs = timed(lambda: rs.render(vol, tf, cam, tolerance=1e-3))
    progress.step("CT: split adaptive 1e-3")
    rows.append(
        {
            "method": "split adaptive 1e-3",
            "seconds": secs,
            "mse": metrics.mse(img, ref),
            "max_error": metrics.max_abs(img, ref),
        }
    )
    # Converged stepping: halve the step until no pixel changes by more than 1/256.
    step, prev, converged = 1.0, None, None
    while step >= cfg["ct_min_step"]:
        img, secs = timed(lambda step=step: rs.render(vol, tf, cam, method="stepping", step=step))
        progress.step(f"CT: stepping {step:g}")
        change = None if prev is None else metrics.max_abs(img, prev)
        rows.append(
            {
                "method": f"stepping {step:g} voxel",
                "step_voxels": step,
                "seconds": secs,
                "mse": metrics.mse(img, ref),
                "max_error": metrics.max_abs(img, ref),
                "max_change_from_previous": change,
            }
        )
        if change is not None and change <= 1 / 256:
            converged = rows[-1]
            break
        prev, step = img, step / 2
    return {"size": [w, h], "rows": rows, "converged_stepping": converged}


def perf_section(cfg: dict, progress: Progress) -> dict:
    """Where the time goes: threads, pixel count, volume size, empty-space skipping."""
    tf = peaks_tf(0.002)
    size = cfg["perf_size"]
    vol = rs.marschner_lobb(cfg["n"])
    out = {"scene": f"marschner_lobb {cfg['n']}, peak width 0.002, split adaptive 1e-3"}

    def t(v, cam, **kw):
        return timed(lambda: rs.render(v, tf, cam, **kw))[1]

    cam = rs.Camera.orbit(vol, width=size, height=size)
    rs.render(vol, tf, cam)  # warm up: builds the macro grid once
    one, two = timed_pair(lambda: rs.render(vol, tf, cam, threads=1), lambda: rs.render(vol, tf, cam, threads=2))
    progress.step("perf: threads")
    out["threads"] = {"1": one, "2": two, "speedup": one / two}
    on, off = timed_pair(lambda: rs.render(vol, tf, cam), lambda: rs.render(vol, tf, cam, skip_empty=False))
    progress.step("perf: empty-space skipping")
    out["skip_empty"] = {"on": on, "off": off, "speedup": off / on}
    rows = []
    for px in (size // 2, size, size * 2):
        c = rs.Camera.orbit(vol, width=px, height=px)
        secs = t(vol, c)
        rows.append({"pixels": px * px, "seconds": secs, "us_per_ray": 1e6 * secs / (px * px)})
    progress.step("perf: pixel count")
    out["pixel_count"] = rows
    rows = []
    for n in cfg["perf_volumes"]:
        v = rs.marschner_lobb(n)
        c = rs.Camera.orbit(v, width=size, height=size)
        rs.render(v, tf, c)  # builds this volume's macro grid
        secs = t(v, c)
        rows.append({"n": n, "seconds": secs, "us_per_ray": 1e6 * secs / (size * size)})
        progress.step(f"perf: volume {n}^3")
    out["volume_size"] = rows
    return out


# ---------------------------------------------------------------------------------------------


def configs(level: str, ct: pathlib.Path | None) -> dict:
    if level == "full":
        return {
            "n": 128,
            "size": 512,
            "widths": np.geomspace(0.05, 0.002, 4).round(4).tolist(),
            "yaws": [30, 120],
            "steps": [0.1, 0.01, 0.001],
            "preint_steps": [0.1, 0.01],
            "vtk_steps": [1.0, 0.5, 0.25, 0.1],
            "ct_path": ct,
            "ct_size": (1920, 1080),
            "ct_simpson": [10, 4, 2],
            "ct_min_step": 1 / 256,
            "perf_size": 512,
            "perf_volumes": [64, 128, 256, 512],
        }
    if level == "standard":
        # The documented run (docs/performance/evaluation.md): paper sizes for ML (two widths, one yaw) and the CT head at 1920×1080.
        return {
            "n": 128,
            "size": 512,
            "widths": [0.05, 0.002],
            "yaws": [30],
            "steps": [0.1, 0.01],
            "preint_steps": [0.1],
            "vtk_steps": [1.0, 0.5, 0.25, 0.1],
            "ct_path": ct,
            "ct_size": (1920, 1080),
            "ct_simpson": [10],
            "ct_min_step": 1 / 64,
            "perf_size": 512,
            "perf_volumes": [64, 128, 256, 512],
        }
    if level == "quick":
        return {
            "n": 64,
            "size": 128,
            "widths": [0.05, 0.002],
            "yaws": [30],
            "steps": [0.1, 0.01],
            "preint_steps": [0.1],
            "vtk_steps": [1.0, 0.25],
            "ct_path": ct,
            "ct_size": (480, 270),
            "ct_simpson": [10],
            "ct_min_step": 1 / 64,
            "perf_size": 256,
            "perf_volumes": [64, 128, 256],
        }
    # tiny: keeps the harness working in the test suite (seconds).
    return {
        "n": 12,
        "size": 16,
        "widths": [0.05, 0.01],
        "yaws": [30],
        "steps": [0.5],
        "preint_steps": [0.5],
        "vtk_steps": [1.0],
        "ct_path": ct,
        "ct_size": (24, 16),
        "ct_simpson": [10],
        "ct_min_step": 0.25,
        "perf_size": 16,
        "perf_volumes": [8, 12],
    }


def markdown(report: dict) -> str:
    lines = [f"# raysplit benchmark ({report['level']})", "", f"Machine: {report['machine']}", ""]
    ml = report["marschner_lobb"]
    lines += [
        f"## Marschner–Lobb {ml['volume'].split()[-1]}³ → {ml['size']}², first yaw",
        "",
        "| peak width | method | time (s) | MSE | max error | PSNR (dB) |",
        "|---|---|---|---|---|---|",
    ]
    first_yaw = ml["rows"][0]["yaw"] if ml["rows"] else None
    for r in ml["rows"]:
        if r["yaw"] != first_yaw:
            continue
        if "error" in r:
            lines.append(f"| {r['width']:g} | {r['method']} | failed: {r['error'][:60]} | | | |")
        elif "mse" in r:
            lines.append(
                f"| {r['width']:g} | {r['method']} | {r['seconds']:.3f} | {r['mse']:.2e} | {r['max_error']:.2e} | {r['psnr']:.1f} |"
            )
        else:
            lines.append(f"| {r['width']:g} | {r['method']} | {r['seconds']:.3f} | — | — | — |")
    ct = report.get("ct", {})
    if "rows" in ct:
        lines += [
            "",
            f"## CT head → {ct['size'][0]}×{ct['size'][1]} (paper Table 1)",
            "",
            "| method | step (voxels) | time (s) | MSE e | max error |",
            "|---|---|---|---|---|",
        ]
        for r in ct["rows"]:
            if "mse" in r:
                lines.append(
                    f"| {r['method']} | {r.get('step_voxels') or '—'} | {r['seconds']:.3f} | {r['mse']:.2e} | {r['max_error']:.2e} |"
                )
            else:
                lines.append(f"| {r['method']} | — | {r['seconds']:.3f} | — | — |")
        c = ct.get("converged_stepping")
        lines += [
            "",
            f"Converged stepping (no pixel changes by more than 1/256 on halving): {c['method'] if c else 'not reached'}.",
        ]
    elif ct:
        lines += ["", f"CT section skipped: {ct.get('skipped')}"]
    p = report.get("performance")
    if p:
        lines += [
            "",
            f"## Performance ({p['scene']})",
            "",
            "Times under 1 s here and above are the fastest of three runs; the thread and"
            " skipping pairs are the fastest of five runs each, the two settings alternating.",
            "",
            f"- threads: 1 → {p['threads']['1']:.3f} s, 2 → {p['threads']['2']:.3f} s ({p['threads']['speedup']:.2f}×)",
            f"- empty-space skipping: on {p['skip_empty']['on']:.3f} s, off {p['skip_empty']['off']:.3f} s ({p['skip_empty']['speedup']:.2f}×)",
            "- pixel count: " + ", ".join(f"{r['pixels']} px {r['us_per_ray']:.2f} µs/ray" for r in p["pixel_count"]),
            "- volume size: " + ", ".join(f"{r['n']}³ {r['us_per_ray']:.2f} µs/ray" for r in p["volume_size"]),
        ]
    if "vtk_constant_check" in report:
        lines += [
            "",
            "VTK mapping on a constant volume (centre pixel RGB): " + json.dumps(report["vtk_constant_check"]),
        ]
    return "\n".join(lines) + "\n"


def default_ct() -> pathlib.Path | None:
    """The CT head: in ``RAYSPLIT_DATA``, else ``../shared/data`` beside the working directory
    (or a folder above it)."""
    env = os.environ.get("RAYSPLIT_DATA")
    if env:
        p = pathlib.Path(env) / "ct-head.nrrd"
        return p if p.exists() else None
    for base in (pathlib.Path.cwd(), *pathlib.Path.cwd().parents):
        p = base.parent / "shared" / "data" / "ct-head.nrrd"
        if p.exists():
            return p
    return None


def run(out, level: str = "quick", use_vtk: bool = True, plots: bool = True, quiet: bool = False, ct=None) -> dict:
    """Runs the harness at ``level`` ("full", "standard", "quick" or "tiny") and writes the report to
    ``out``. ``ct``: path of the CT head (default: looked for in ``../shared/data``)."""
    import platform

    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = configs(level, pathlib.Path(ct) if ct is not None else default_ct())
    cfg["vtk"] = use_vtk and vtk_available()
    if plots:
        try:
            import matplotlib  # noqa: F401
        except ImportError:
            plots = False
    per_view = len(cfg["steps"]) + len(cfg["preint_steps"]) + 4
    total = len(cfg["widths"]) * len(cfg["yaws"]) * per_view + 2 * len(cfg["vtk_steps"]) * cfg["vtk"] + 12
    progress = Progress(total, quiet)
    report = {
        "level": level,
        "machine": f"{platform.machine()}, {__import__('os').cpu_count()} CPUs, {platform.system()}",
        "marschner_lobb": ml_section(cfg, out, progress, plots),
        "ct": ct_section(cfg, progress),
        "performance": perf_section(cfg, progress),
    }
    if cfg["vtk"]:
        report["vtk_constant_check"] = vtk_constant_check()
    progress.close()
    (out / "report.json").write_text(json.dumps(report, indent=1, default=str))
    (out / "report.md").write_text(markdown(report))
    return report


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python bench/harness.py", description=__doc__.split("\n")[0])
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--quick", action="store_true", help="a few minutes on 2 cores (default)")
    g.add_argument("--standard", action="store_true", help="the documented run: paper sizes, two widths (~5 min)")
    g.add_argument("--full", action="store_true", help="the paper's sizes, all widths and yaws (may take an hour)")
    g.add_argument("--tiny", action="store_true", help="seconds; for tests")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--no-vtk", action="store_true", help="skip the VTK peers")
    ap.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    ap.add_argument("--ct", help="CT head volume (default: ct-head.nrrd in RAYSPLIT_DATA or ../shared/data)")
    a = ap.parse_args(argv)
    level = "full" if a.full else "standard" if a.standard else "tiny" if a.tiny else "quick"
    run(a.out, level, use_vtk=not a.no_vtk, plots=not a.no_plots, ct=a.ct)
    print((pathlib.Path(a.out) / "report.md").read_text())


if __name__ == "__main__":
    main()
