"""Times two builds of the Python extension against each other in one process, interleaved: a
timing harness for tuning, not a test. Both builds render the same scene alternately, so a slow
phase of a noisy machine falls on both; each one's fastest time is reported, with the ratio and
whether their images are identical.

    python bench/ab-compare.py OLD.so NEW.so [SCENE] [RUNS] [THREADS]

OLD.so and NEW.so are copies of ``raysplit/_raysplit.abi3.so`` from two installs (copy the file
out of site-packages after each ``pip install --force-reinstall --no-deps .``). SCENE is
``narrow`` (Marschner–Lobb 128³ → 512², peaks of width 0.002; the default), ``wide`` (width
0.05), ``far`` (narrow, the camera 50 bounding radii away: few rays meet the volume, so it
times the rays' setup), ``ct`` (``bench/scenes/ct_head.json`` at 960×540) or ``mri`` (``bench/scenes/mri_colin27.json``
at 512², the 1 mm Colin27); the scans must lie beside the checkout, as the scene files name them; split adaptive ε = 1e-3 throughout. RUNS defaults to 15, THREADS to 1.
"""

import importlib.machinery
import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
# As bench/harness.py's COLORS (not imported: that would load the installed extension too).
COLORS = [[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]]


def load(path: str):
    """The extension module at ``path`` (each load is its own copy of the library)."""
    sys.modules.pop("_raysplit", None)
    loader = importlib.machinery.ExtensionFileLoader("_raysplit", path)
    spec = importlib.util.spec_from_loader("_raysplit", loader)
    module = importlib.util.module_from_spec(spec)
    loader.exec_module(module)
    return module


def scene(m, name: str):
    if name in ("ct", "mri"):
        path, size = {"ct": ("ct_head.json", (960, 540)), "mri": ("mri_colin27.json", (512, 512))}[name]
        vol, tf, cam, _ = m.load_scene(str(ROOT / "bench" / "scenes" / path), size=size)
        return vol, tf, cam
    width = {"narrow": 0.002, "wide": 0.05, "far": 0.002}[name]
    vol = m.marschner_lobb(128)
    tf = m.TransferFunction.peaks([0.25, 0.5, 0.75], width, 2.0 / width, COLORS)
    # `far`: the camera 50 radii away, so few rays meet the volume and the time is the setup's.
    distance = 50.0 if name == "far" else None
    return vol, tf, m.Camera.orbit(vol, yaw=30, pitch=25, width=512, height=512, distance=distance)


def main() -> None:
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    old, new = sys.argv[1], sys.argv[2]
    name = sys.argv[3] if len(sys.argv) > 3 else "narrow"
    try:
        runs = int(sys.argv[4]) if len(sys.argv) > 4 else 15
        threads = int(sys.argv[5]) if len(sys.argv) > 5 else 1
    except ValueError:
        sys.exit(f"RUNS and THREADS must be whole numbers\n{__doc__}")
    if name not in ("narrow", "wide", "far", "ct", "mri") or runs < 1 or threads < 1:
        sys.exit(__doc__)
    for path in (old, new):
        if not Path(path).is_file():
            sys.exit(f"{path}: no such file (give the two builds' _raysplit.abi3.so)")
    builds = []
    for path in (old, new):
        m = load(path)
        vol, tf, cam = scene(m, name)
        for _ in range(3):  # the volume keeps its cell mask from here on
            m.render(vol, tf, cam, tolerance=1e-3, threads=threads)
        builds.append((m, vol, tf, cam))
    times = [[], []]
    images = [None, None]
    for _ in range(runs):
        for i, (m, vol, tf, cam) in enumerate(builds):
            t0 = time.perf_counter()
            images[i] = m.render(vol, tf, cam, tolerance=1e-3, threads=threads)
            times[i].append(time.perf_counter() - t0)
    a, b = min(times[0]), min(times[1])
    same = np.array_equal(images[0], images[1])
    diff = "identical" if same else f"max difference {np.abs(images[0] - images[1]).max():.2e}"
    print(
        f"{name}, {threads} thread(s), fastest of {runs}: old {a:.4f} s, new {b:.4f} s, new/old {b / a:.3f}; images {diff}"
    )


if __name__ == "__main__":
    main()
