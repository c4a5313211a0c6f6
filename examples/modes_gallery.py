"""Render every method on Marschner-Lobb and the CT head; writes docs/images/modes_*.png.

Usage: python examples/modes_gallery.py [OUT_DIR]   (needs matplotlib; the CT head needs
../shared/data/ct-head.nrrd beside the repository).
"""

import pathlib
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

import raysplit as rs

ROOT = pathlib.Path(__file__).resolve().parents[1]
OUT = pathlib.Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs" / "images"
SIZE = 256


def gallery(name, vol, tf, cam, iso, si_scale):
    panels = [
        ("split ε=1e-3", {}),
        ("split + shading", {"shading": True}),
        ("stepping 0.1 voxel", {"method": "stepping", "step": 0.1}),
        ("preintegrated 1 voxel", {"method": "preintegrated", "step": 1.0}),
        ("scale_invariant", {"method": "scale_invariant", "tf": si_scale}),
        ("isosurfaces + shading", {"method": "isosurfaces", "shading": True, **iso}),
    ]
    fig, axes = plt.subplots(1, len(panels), figsize=(3 * len(panels), 3.3))
    for ax, (title, kw) in zip(axes, panels):
        t = kw.pop("tf", tf)
        img = rs.render(vol, t, cam, **kw)
        ax.imshow(rs.to_srgb8(img))
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(OUT / f"modes_{name}.png", dpi=72)
    print("wrote", OUT / f"modes_{name}.png")


vol, tf, cam, _ = rs.load_scene(ROOT / "examples" / "marschner_lobb.json", size=(SIZE, SIZE))
# Scale-invariant σ counts per unit of value: a peak of height h and width w gives τ = h·w/2
# per crossing, independent of the gradient.
si = rs.TransferFunction.peaks([0.25, 0.5, 0.75], 0.05, 40.0, [[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]])
iso = {
    "isovalues": [0.25, 0.5, 0.75],
    "iso_colors": [[0.9, 0.25, 0.1, 0.5], [0.2, 0.8, 0.3, 0.5], [0.15, 0.35, 0.95, 0.7]],
}
gallery("ml", vol, tf, cam, iso, si)

ct_scene = ROOT / "bench" / "scenes" / "ct_head.json"
if (ROOT.parent / "shared" / "data" / "ct-head.nrrd").exists():
    vol, tf, cam, _ = rs.load_scene(ct_scene, size=(SIZE, SIZE))
    si = rs.TransferFunction(
        density=[-600, -400, -300, -200, 250, 600, 2500],
        absorption=[0, 0, 0.004, 0, 0, 0.0004, 0.001],
        color=[[0.95, 0.62, 0.5]] * 5 + [[1.0, 0.95, 0.9]] * 2,
    )
    iso = {"isovalues": [-300.0, 500.0], "iso_colors": [[0.95, 0.62, 0.5, 0.3], [1.0, 0.97, 0.9, 0.9]]}
    gallery("ct", vol, tf, cam, iso, si)
