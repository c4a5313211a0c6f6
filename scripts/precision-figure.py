"""What precision buys: constant stepping beside analytic splitting at the same time budget,
with their error images against the f64 reference. Writes docs/images/precision.png (or OUT)
and prints the measured times and errors. A figure harness, not a test.

    python scripts/precision-figure.py [SCENE.json] [OUT.png]   # default: bench/scenes/marschner_lobb_narrow.json

The stepping step is the one (from a ladder of halvings) whose render time is closest to
split's; every time is the best of three renders in one run, side by side.
"""

import pathlib
import sys
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import raysplit as rs

ROOT = pathlib.Path(__file__).resolve().parents[1]


def best_of(f, n=3):
    best, out = float("inf"), None
    for _ in range(n):
        t0 = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t0)
    return out, best


def main() -> None:
    scene = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "bench" / "scenes" / "marschner_lobb_narrow.json"
    out = pathlib.Path(sys.argv[2]) if len(sys.argv) > 2 else ROOT / "docs" / "images" / "precision.png"
    vol, tf, cam, opts = rs.load_scene(scene, size=(384, 384))
    ref = rs.render(vol, tf, cam, method="reference")
    split, t_split = best_of(lambda: rs.render(vol, tf, cam, **opts))
    runs = []
    step = 1.0
    while step > 1e-3:
        img, t = best_of(lambda s=step: rs.render(vol, tf, cam, method="stepping", step=s))
        runs.append((abs(np.log(t / t_split)), step, img, t))
        if t > 2 * t_split:
            break
        step /= 2
    _, step, stepping, t_step = min(runs, key=lambda r: r[0])
    panels = [
        (f"stepping Δ = {step:g} voxel, {t_step:.2f} s", stepping),
        (f"split ε = {opts['tolerance']:g}, {t_split:.2f} s", split),
    ]
    fig, axes = plt.subplots(2, 2, figsize=(8, 8.6), layout="constrained")
    norm = matplotlib.colors.LogNorm(vmin=1e-5, vmax=1.0)
    for col, (title, img) in enumerate(panels):
        err = np.abs(img - ref).max(axis=-1)
        axes[0, col].imshow(rs.to_srgb8(img))
        axes[0, col].set_title(title, fontsize=10)
        shown = axes[1, col].imshow(np.maximum(err, 1e-5), cmap="magma", norm=norm)
        axes[1, col].set_title(f"error: max {err.max():.2g}, mean {err.mean():.2g}", fontsize=10)
        print(f"{title}: max error {err.max():.3g}, mean {err.mean():.3g}")
    for ax in axes.flat:
        ax.axis("off")
    fig.colorbar(shown, ax=axes[1, :], shrink=0.9, label="max per-channel |error| against the f64 reference")
    fig.suptitle(f"{scene.name}, {cam.width}×{cam.height}: the same time budget", fontsize=11)
    fig.savefig(out, dpi=80, bbox_inches="tight")
    print("wrote", out)


if __name__ == "__main__":
    main()
