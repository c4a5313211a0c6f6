"""Transfer-function reconstruction (the protocol of DiffDVR, Weiss & Westermann 2022, on data
we have): images of the CT head from views on a Fibonacci sphere under a known TF; from a random
start, Adam recovers the TF's positions, absorptions and colours, driven by

* ``exact``: raysplit's adjoint of the exact integral (``rs.render_vjp``, split at ε), and
* ``stepped 0.5`` / ``stepped 0.2``: autograd (JAX) through constant stepping at 0.5 and 0.2
  voxel, DiffDVR's way (premultiplied front-to-back, α = 1 − e^(−σΔ) per sample).

Written: loss curves, the TF's error, PSNR of held-out views (rendered exactly with each
recovered TF) and time per iteration, as a markdown page and a plot.

    python bench/tf-fit.py [--size 64] [--iterations 60] [--out docs/gallery]

A benchmark harness, not a test. The stepped renderer samples the volume once (the volume is
not optimised, so the samples' values do not change): its time per iteration is that of the TF
and compositing only, which favours it.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import statistics
import time

import numpy as np

import raysplit as rs

ROOT = pathlib.Path(__file__).resolve().parent.parent

# The TF to recover: a faint skin shell, soft tissue, bone (Hounsfield units).
TRUE_D = np.array([-450.0, -300.0, -150.0, 300.0, 900.0, 1800.0])
TRUE_A = np.array([0.0, 0.35, 0.0, 0.02, 0.12, 0.3])
TRUE_C = np.array(
    [[0.9, 0.5, 0.4], [0.95, 0.6, 0.5], [0.8, 0.4, 0.3], [0.9, 0.8, 0.6], [1.0, 0.95, 0.85], [1.0, 1.0, 1.0]]
)
# The parameters Adam sees, all of order 1: positions in units of D_UNIT from the value
# range's low end (a step of Adam moves a point by about lr · D_UNIT), absorptions in units of
# A_UNIT, colours as they are.
D_UNIT = 400.0
A_UNIT = 0.3


def fibonacci(n: int, offset: float = 0.0) -> list[tuple[float, float]]:
    """(yaw, pitch) in degrees of n points on a Fibonacci sphere."""
    golden = math.pi * (3.0 - math.sqrt(5.0))
    views = []
    for i in range(n):
        z = 1.0 - 2.0 * (i + 0.5) / n
        views.append((math.degrees(i * golden + offset) % 360.0, math.degrees(math.asin(z))))
    return views


class Params:
    """The TF as one vector of normalised parameters: positions u ∈ [0, (hi − lo)/D_UNIT]
    (sorted), absorptions β ≥ 0 (in units of A_UNIT), colours in [0, 1]."""

    def __init__(self, lo: float, hi: float, k: int):
        self.lo, self.span, self.top, self.k = lo, D_UNIT, (hi - lo) / D_UNIT, k

    def pack(self, d, a, c):
        return np.concatenate([(np.asarray(d) - self.lo) / self.span, np.asarray(a) / A_UNIT, np.ravel(c)])

    def unpack(self, x):
        k = self.k
        return self.lo + self.span * x[:k], A_UNIT * x[k : 2 * k], x[2 * k :].reshape(k, 3)

    def grad(self, gd, ga, gc):
        """∂L/∂x from ∂L/∂(d, a, c)."""
        return np.concatenate([gd * self.span, ga * A_UNIT, np.ravel(gc)])

    def project(self, x):
        k = self.k
        x[:k] = np.sort(np.clip(x[:k], 0.0, self.top))
        x[k : 2 * k] = np.maximum(x[k : 2 * k], 0.0)
        x[2 * k :] = np.clip(x[2 * k :], 0.0, 1.0)
        return x


class Adam:
    def __init__(self, lr: float, b1: float = 0.9, b2: float = 0.999, eps: float = 1e-8):
        self.lr, self.b1, self.b2, self.eps, self.t, self.m, self.v = lr, b1, b2, eps, 0, None, None

    def step(self, x, g):
        if self.m is None:
            self.m, self.v = np.zeros_like(x), np.zeros_like(x)
        self.t += 1
        self.m = self.b1 * self.m + (1 - self.b1) * g
        self.v = self.b2 * self.v + (1 - self.b2) * g * g
        mh, vh = self.m / (1 - self.b1**self.t), self.v / (1 - self.b2**self.t)
        return x - self.lr * mh / (np.sqrt(vh) + self.eps)


def tf_of(d, a, c) -> rs.TransferFunction:
    return rs.TransferFunction(density=list(d), absorption=list(a), color=np.asarray(c).tolist())


class Exact:
    """L and ∂L/∂TF through rs.render_vjp."""

    name = "exact"

    def __init__(self, vol, cams, targets, tolerance):
        self.vol, self.cams, self.targets, self.tol = vol, cams, targets, tolerance

    def loss_grad(self, d, a, c):
        tf = tf_of(d, a, c)
        loss, gd, ga, gc = 0.0, 0.0, 0.0, 0.0
        n = sum(t.size for t in self.targets)
        for cam, target in zip(self.cams, self.targets):
            # L = Σ (img − target)² / n: the cotangent is ∂L/∂img at the forward's image, which
            # render_vjp returns with the gradients: two calls, the first a plain render.
            img = rs.integrate_rays(self.vol, tf, *(x.reshape(-1, 3) for x in cam.rays()), tolerance=self.tol)
            r = img.reshape(target.shape) - target
            loss += float(np.sum(r * r)) / n
            g = rs.render_vjp(self.vol, tf, cam, 2.0 * r / n, tolerance=self.tol, wrt="tf")
            gd, ga, gc = gd + g.density, ga + g.absorption, gc + g.color
        return loss, gd, ga, gc


class Stepped:
    """Constant stepping at `step` voxels with JAX autograd (samples of the volume taken once)."""

    def __init__(self, vol, cams, targets, step):
        import jax
        import jax.numpy as jnp

        self.name = f"stepped {step}"
        self.jax, self.jnp = jax, jnp
        data = np.asarray(vol.data, np.float32)  # (nz, ny, nx)
        sp, org = np.array(vol.spacing), np.array(vol.origin)
        dims = np.array(data.shape[::-1])  # (nx, ny, nz)
        dt = step * sp.min()
        self.views = []
        for cam, target in zip(cams, targets):
            o, dr = (x.reshape(-1, 3) for x in cam.rays())
            dr = dr / np.linalg.norm(dr, axis=1, keepdims=True)
            lo, hi = org, org + sp * (dims - 1)
            with np.errstate(divide="ignore", invalid="ignore"):
                t1, t2 = (lo - o) / dr, (hi - o) / dr
            t_in = np.maximum(np.nanmax(np.minimum(t1, t2), axis=1), 0.0)
            t_out = np.nanmin(np.maximum(t1, t2), axis=1)
            n = max(int(np.ceil(np.max(t_out - t_in) / dt)), 1)
            t = t_in[:, None] + (np.arange(n) + 0.5) * dt
            valid = t < t_out[:, None]
            g = (o[:, None, :] + t[..., None] * dr[:, None, :] - org) / sp
            g = np.clip(g, 0.0, dims - 1 - 1e-6)
            i0 = np.floor(g).astype(np.int64)
            f = g - i0
            v = np.zeros(g.shape[:2], np.float32)
            for corner in range(8):
                bits = np.array([corner & 1, (corner >> 1) & 1, corner >> 2])
                w = np.prod(np.where(bits, f, 1.0 - f), axis=-1)
                idx = i0 + bits
                v += (w * data[idx[..., 2], idx[..., 1], idx[..., 0]]).astype(np.float32)
            self.views.append((jnp.asarray(v), jnp.asarray(valid), jnp.asarray(target.reshape(-1, 4), jnp.float32)))
        self.dt = np.float32(dt)
        self.n = sum(t.size for t in targets)
        self.fn = jax.jit(jax.value_and_grad(self._loss, argnums=(0, 1, 2)))

    def _loss(self, d, a, c, v, valid, target):
        jnp = self.jnp
        k = d.shape[0]
        i = jnp.clip(jnp.searchsorted(d, v, side="right"), 1, k - 1)
        x0, x1 = d[i - 1], d[i]
        f = jnp.clip((v - x0) / (x1 - x0), 0.0, 1.0)
        sigma = (a[i - 1] + f * (a[i] - a[i - 1])) * valid
        col = c[i - 1] + f[..., None] * (c[i] - c[i - 1])
        tau = sigma * self.dt
        alpha = 1.0 - jnp.exp(-tau)
        trans = jnp.exp(-(jnp.cumsum(tau, axis=1) - tau))
        wgt = trans * alpha
        rgba = jnp.concatenate([jnp.sum(wgt[..., None] * col, axis=1), jnp.sum(wgt, axis=1)[:, None]], axis=1)
        r = rgba - target
        return jnp.sum(r * r) / self.n

    def loss_grad(self, d, a, c):
        jnp = self.jnp
        args = (jnp.asarray(d, jnp.float32), jnp.asarray(a, jnp.float32), jnp.asarray(c, jnp.float32))
        loss, gd, ga, gc = 0.0, 0.0, 0.0, 0.0
        for v, valid, target in self.views:
            val, (g1, g2, g3) = self.fn(*args, v, valid, target)
            loss += float(val)
            gd, ga, gc = (
                gd + np.asarray(g1, np.float64),
                ga + np.asarray(g2, np.float64),
                gc + np.asarray(g3, np.float64),
            )
        return loss, gd, ga, gc


def tf_curves(d, a, c, v):
    """σ(v) and the emission density σ(v)·c(v) ((n, 3)) of a TF at values v (linear between the
    points, constant beyond them, as raysplit's TFs are)."""
    sigma = np.interp(v, d, a)
    color = np.stack([np.interp(v, d, c[:, ch]) for ch in range(3)], axis=1)
    return sigma, sigma[:, None] * color


def tf_error(d, a, c, v):
    """RMS differences of σ and σ·c from the truth's over the values v (the volume's voxels):
    the TF as a function where the data lie, which is what the images see (a point's position
    in a range no voxel has, or under σ = 0, is not)."""
    s, e = tf_curves(d, a, c, v)
    s0, e0 = tf_curves(TRUE_D, TRUE_A, TRUE_C, v)
    return float(np.sqrt(np.mean((s - s0) ** 2))), float(np.sqrt(np.mean((e - e0) ** 2)))


def psnr(vol, tf, cams, targets, tol):
    out = []
    for cam, target in zip(cams, targets):
        img = rs.integrate_rays(vol, tf, *(x.reshape(-1, 3) for x in cam.rays()), tolerance=tol)
        mse = float(np.mean((img.reshape(target.shape)[..., :3] - target[..., :3]) ** 2))
        out.append(10 * math.log10(1.0 / max(mse, 1e-20)))
    return statistics.mean(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=64, help="image width and height")
    ap.add_argument("--iterations", type=int, default=60)
    ap.add_argument("--views", type=int, default=8)
    ap.add_argument("--lr", type=float, default=0.03)
    ap.add_argument("--tolerance", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "docs" / "gallery")
    a = ap.parse_args()
    t_start = time.perf_counter()
    vol, _tf, _cam, _ = rs.load_scene(ROOT / "bench" / "scenes" / "ct_head.json", size=(a.size, a.size))
    cams = [rs.Camera.orbit(vol, y, p, width=a.size, height=a.size) for y, p in fibonacci(a.views)]
    held = [rs.Camera.orbit(vol, y, p, width=a.size, height=a.size) for y, p in fibonacci(4, offset=1.0)]
    truth = tf_of(TRUE_D, TRUE_A, TRUE_C)
    render = lambda tf, cam: rs.integrate_rays(  # noqa: E731
        vol, tf, *(x.reshape(-1, 3) for x in cam.rays()), tolerance=1e-5
    ).reshape(a.size, a.size, 4)
    targets = [render(truth, c) for c in cams]
    held_targets = [render(truth, c) for c in held]
    lo, hi = vol.value_range
    par = Params(lo, hi, len(TRUE_D))
    rng = np.random.default_rng(a.seed)
    d0 = np.sort(TRUE_D + rng.normal(0.0, 120.0, TRUE_D.shape))
    start = par.project(par.pack(d0, rng.uniform(0.0, 0.3, TRUE_A.shape), rng.uniform(0.2, 0.9, TRUE_C.shape)))
    truth_x = par.pack(TRUE_D, TRUE_A, TRUE_C)
    values = rng.choice(np.asarray(vol.data, np.float64).ravel(), 200_000)
    start_sigma_err, start_emission_err = tf_error(*par.unpack(start), values)
    methods = [
        Exact(vol, cams, targets, a.tolerance),
        Stepped(vol, cams, targets, 0.5),
        Stepped(vol, cams, targets, 0.2),
    ]
    results = {}
    for m in methods:
        x, opt = start.copy(), Adam(a.lr)
        losses, exact_losses, times = [], [], []
        m.loss_grad(*par.unpack(x))  # warm (JIT, caches)
        for it in range(a.iterations):
            t = time.perf_counter()
            loss, gd, ga, gc = m.loss_grad(*par.unpack(x))
            x = par.project(opt.step(x, par.grad(gd, ga, gc)))
            times.append(time.perf_counter() - t)
            losses.append(loss)
            if it % 10 == 9 or it == a.iterations - 1:
                tf = tf_of(*par.unpack(x))
                n = sum(t.size for t in targets)
                exact_losses.append(
                    (it + 1, sum(float(np.sum((render(tf, c) - tt) ** 2)) for c, tt in zip(cams, targets)) / n)
                )
        d, ab, c = par.unpack(x)
        k = par.k
        err = x - truth_x
        sigma_err, emission_err = tf_error(d, ab, c, values)
        results[m.name] = {
            "loss": losses,
            "exact_loss": exact_losses,
            "time": statistics.median(times),
            "position_err": float(np.sqrt(np.mean((d - TRUE_D) ** 2))),
            "absorption_err": float(np.sqrt(np.mean((ab - TRUE_A) ** 2))),
            "color_err": float(np.sqrt(np.mean((c - TRUE_C) ** 2))),
            "param_err": float(np.linalg.norm(err) / np.linalg.norm(truth_x - start)),
            "sigma_err": sigma_err / start_sigma_err,
            "emission_err": emission_err / start_emission_err,
            "psnr": psnr(vol, tf_of(d, ab, c), held, held_targets, 1e-5),
            "tf": {"density": d.tolist(), "absorption": ab.tolist(), "color": c.tolist()},
            "k": k,
        }
        r = results[m.name]
        print(
            f"{m.name}: loss {losses[0]:.3e} → {losses[-1]:.3e}, exact loss {exact_losses[-1][1]:.3e}, "
            f"held-out PSNR {r['psnr']:.1f} dB, {r['time'] * 1e3:.0f} ms/iteration"
        )
    start_psnr = psnr(vol, tf_of(*par.unpack(start)), held, held_targets, 1e-5)
    total = time.perf_counter() - t_start
    write(a, results, start_psnr, total, vol, truth, par, start, held)


def write(a, results, start_psnr, total, vol, truth, par, start, held):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a.out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    for name, r in results.items():
        ax[0].semilogy(range(1, len(r["loss"]) + 1), r["loss"], label=f"{name} (its own loss)")
        it, el = zip(*r["exact_loss"])
        ax[0].semilogy(it, el, "o--", ms=4, label=f"{name} (exact loss of its TF)")
    ax[0].set_xlabel("iteration")
    ax[0].set_ylabel("MSE over the training views")
    ax[0].legend(fontsize=7)
    lo, hi = vol.value_range
    v = np.linspace(lo, hi, 800)
    ax[1].plot(v, [truth.sigma(x) for x in v], "k", lw=2, label="truth")
    for name, r in results.items():
        tf = tf_of(r["tf"]["density"], r["tf"]["absorption"], r["tf"]["color"])
        ax[1].plot(v, [tf.sigma(x) for x in v], label=name)
    s0 = tf_of(*par.unpack(start))
    ax[1].plot(v, [s0.sigma(x) for x in v], ":", color="grey", label="start")
    ax[1].set_xlim(-700, 2200)
    ax[1].set_xlabel("value (HU)")
    ax[1].set_ylabel("σ (1/mm)")
    ax[1].legend(fontsize=7)
    rows = [("truth", truth)] + [
        (n, tf_of(r["tf"]["density"], r["tf"]["absorption"], r["tf"]["color"])) for n, r in results.items()
    ]
    imgs = []
    for _, tf in rows:
        img = rs.render(vol, tf, held[0], tolerance=1e-4)
        imgs.append(rs.to_srgb8(img)[..., :3])
    ax[2].imshow(np.concatenate(imgs, axis=1))
    ax[2].set_title("held-out view: " + " | ".join(n for n, _ in rows), fontsize=8)
    ax[2].axis("off")
    fig.tight_layout()
    fig.savefig(a.out / "tf-fit.png", dpi=110)
    lines = [
        "# Transfer-function reconstruction",
        "",
        "DiffDVR's protocol (Weiss & Westermann 2022) on the CT head (`bench/scenes/ct_head.json`): "
        f"{a.views} views on a Fibonacci sphere ({a.size}² each) rendered under a known "
        f"{len(TRUE_D)}-point TF; from one random start, Adam (learning rate {a.lr}, "
        f"{a.iterations} iterations) recovers every position, absorption and colour. `exact` is "
        f"driven by raysplit's adjoint of the exact integral (`rs.render_vjp`, split at ε = {a.tolerance}); "
        "`stepped 0.5` and `stepped 0.2` by autograd (JAX, float32) through constant stepping at 0.5 and "
        "0.2 voxel, as DiffDVR does. Every method is judged the same way: the exact image of its TF "
        "(raysplit at ε = 1e-5) against the truth, on the training views and on 4 held-out views.",
        "",
        "![TF reconstruction](tf-fit.png)",
        "",
        "| driven by | loss it sees (last) | exact loss of its TF | held-out PSNR (dB) | "
        "position error (HU, RMS) | absorption error (RMS) | colour error (RMS) | "
        "parameter error / start's | σ(v) error over the voxels / start's | σ·c error / start's | "
        "time per iteration (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        lines.append(
            f"| {name} | {r['loss'][-1]:.2e} | {r['exact_loss'][-1][1]:.2e} | {r['psnr']:.1f} | "
            f"{r['position_err']:.0f} | {r['absorption_err']:.3f} | {r['color_err']:.3f} | "
            f"{r['param_err']:.2f} | {r['sigma_err']:.2f} | {r['emission_err']:.2f} | {r['time']:.2f} |"
        )
    lines += [
        "",
        "The σ(v) and σ·c columns compare the TF as a function, over the values of 200 000 of the "
        "volume's voxels, with the truth's (RMS, over the start's): what the images can see. The "
        "parameter columns also count positions in value ranges no voxel has or under σ = 0, which "
        "no image constrains.",
    ]
    worst_sigma = max(r["sigma_err"] for r in results.values())
    worst_emission = max(r["emission_err"] for r in results.values())
    if all(r["param_err"] > 1.0 for r in results.values()) and max(worst_sigma, worst_emission) < 1.0:
        lines += [
            "",
            "Every driver recovers the TF as a function where the data lie (σ(v) error at most "
            f"{worst_sigma:.2f} of the start's, σ·c at most {worst_emission:.2f}) and matches the "
            "held-out views, while its parameters end farther from the truth's than the start's "
            "(parameter error above 1): the views determine the TF over the values the volume has, "
            "not where its points sit (a point moved along a straight stretch of the TF, or under "
            "σ = 0, changes no image; a thin, dense shell and a wider, fainter one look alike). The "
            "three drivers land close together: at this image size stepping's bias does not show.",
        ]
    elif all(r["param_err"] > 1.0 for r in results.values()):
        lines += [
            "",
            "Every driver matches the views (held-out PSNR far above the start's) while its TF ends "
            "farther from the truth than the start (parameter error above 1): at this image size "
            "the views do not determine the TF (a thin, dense shell and a wider, fainter one look "
            "alike), so this run compares how well each driver fits the images, not how well it "
            "recovers the parameters; the three land close together, so stepping's bias does not "
            "show at this size.",
        ]
    lines += [
        "",
        f"The start's held-out PSNR: {start_psnr:.1f} dB. Time per iteration is one loss and gradient "
        f"over all {a.views} views on this machine's CPUs; the stepped renderer samples the volume once "
        "beforehand (the volume is fixed here), so its time is the TF lookup and compositing only, "
        "which favours it, and it runs in float32 as DiffDVR does. The exact method's time is two "
        "calls per view (a forward for the residual, then `render_vjp`, which renders again), the "
        'latter for the TF\'s gradients alone (`wrt="tf"`: no voxel gradients). A position error '
        "counts every control point, also those of σ = 0 whose position the images barely constrain.",
        "",
        f"Produced by `python bench/tf-fit.py --size {a.size} --iterations {a.iterations}` "
        f"({total / 60:.1f} min here).",
        "",
    ]
    (a.out / "tf-fit.md").write_text("\n".join(lines))
    (a.out / "tf-fit.json").write_text(
        json.dumps({k: {kk: vv for kk, vv in r.items() if kk != "loss"} for k, r in results.items()}, indent=1)
    )


if __name__ == "__main__":
    main()
