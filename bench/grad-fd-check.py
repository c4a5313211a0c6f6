"""The TF gradients of ``rs.render_vjp`` (split, ε = 1e-3) on a real scene against finite
differences of the f64 ``reference`` render: central differences, one-sided (second order)
at a point of absorption 0, where ∂L/∂a is a right derivative. The tests do the same on small
random grids; this runs it on a scene's own volume, TF and camera at a small image size.

    python bench/grad-fd-check.py [--scene bench/scenes/ct_head.json] [--size 40]

A check to read, not a test: it prints each parameter's two values and their relative
difference, and asserts nothing.
"""

from __future__ import annotations

import argparse
import pathlib

import numpy as np

import raysplit as rs

ROOT = pathlib.Path(__file__).resolve().parent.parent


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default=str(ROOT / "bench" / "scenes" / "ct_head.json"))
    ap.add_argument("--size", type=int, default=40, help="image width and height")
    args = ap.parse_args()
    vol, tf, cam, _ = rs.load_scene(args.scene, size=(args.size, args.size))
    d, a, c = list(tf.density), list(tf.absorption), [list(x) for x in tf.color]
    w = np.full((args.size, args.size, 4), 0.25)
    g = rs.render_vjp(vol, tf, cam, w, method="split", tolerance=1e-3, wrt="tf")

    def loss(d: list[float], a: list[float]) -> float:
        tf = rs.TransferFunction(density=d, absorption=a, color=c, opacity_scale=tf_scale)
        return float((np.asarray(rs.render(vol, tf, cam, method="reference")) * w).sum())

    tf_scale = tf.opacity_scale
    print(f"{args.scene} at {args.size}²: adjoint (split, ε = 1e-3) against differences of reference")
    for kind in ("absorption", "density"):
        base = a if kind == "absorption" else d
        for i in range(len(base)):
            h = 1e-4 * max(1.0, abs(base[i]))
            one_sided = kind == "absorption" and base[i] == 0.0
            vals = []
            for s in (0, 1, 2) if one_sided else (1, -1):
                p = list(base)
                p[i] += s * h
                vals.append(loss(d, p) if kind == "absorption" else loss(p, a))
            fd = (-3 * vals[0] + 4 * vals[1] - vals[2]) / (2 * h) if one_sided else (vals[0] - vals[1]) / (2 * h)
            got = float(getattr(g, kind)[i])
            rel = abs(got - fd) / max(abs(fd), 1e-300)
            side = " (one-sided)" if one_sided else ""
            print(f"  {kind}[{i}]{side}: adjoint {got:.6e}, differences {fd:.6e}, relative difference {rel:.1e}")


if __name__ == "__main__":
    main()
