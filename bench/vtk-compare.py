"""Times split against VTK's fixed-point CPU mapper side by side, interleaved in one run: the
performance target that compares with VTK (Marschner–Lobb 128³ → 512², peaks of width 0.002,
VTK at one voxel). A timing harness, not a test; needs the ``vtk`` package.

    python bench/vtk-compare.py [RUNS]

Each run renders once with each, both on all cores; the fastest of RUNS is reported (this
machine is noisy). The split render reuses the volume's cell mask after the first render, as the
harness's does; the VTK render is its pipeline's second (the first, untimed, builds its tables).
"""

import sys
import time

from harness import peaks_tf, vtk_available, vtk_render

import raysplit as rs
from raysplit import metrics


def main() -> None:
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 7
    if runs < 1:
        sys.exit("RUNS must be at least 1")
    if not vtk_available():
        sys.exit("the vtk package is not installed (pip install vtk)")
    vol = rs.marschner_lobb(128)
    tf = peaks_tf(0.002)
    cam = rs.Camera.orbit(vol, yaw=30, pitch=25, width=512, height=512)
    ref = rs.render(vol, tf, cam, method="reference")
    voxel = vol.spacing[0]  # VTK's sample distance is in world units
    split_s, vtk_s = [], []
    img = vimg = None
    for _ in range(runs):
        t0 = time.perf_counter()
        img = rs.render(vol, tf, cam, tolerance=1e-3)
        split_s.append(time.perf_counter() - t0)
        vimg, secs = vtk_render(vol, tf, cam, "fixed_point", voxel)
        vtk_s.append(secs)
    rgb = ref[..., :3]
    print(f"| method ({runs} runs, fastest) | time (s) | MSE | max error |")
    print("|---|---|---|---|")
    print(
        f"| split adaptive 1e-3 | {min(split_s):.3f} | {metrics.mse(img, ref):.1e} | {metrics.max_abs(img, ref):.1e} |"
    )
    print(
        f"| VTK fixed-point 1 voxel | {min(vtk_s):.3f} | {metrics.mse(vimg, rgb):.1e} | "
        f"{metrics.max_abs(vimg, rgb):.1e} |"
    )
    print(f"\nsplit / VTK: {min(split_s) / min(vtk_s):.2f}× (all runs: split", end=" ")
    print(" ".join(f"{t:.3f}" for t in split_s), "; VTK", " ".join(f"{t:.3f}" for t in vtk_s) + ")")


if __name__ == "__main__":
    main()
