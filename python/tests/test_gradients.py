"""Exact gradients from Python (DESIGN §13): `render_vjp`, `integrate_rays_vjp`, `Gradients`,
against central finite differences of the f64 `reference` and a closed form; the JAX adapter
through `jax.test_util.check_grads` where JAX is installed."""

import numpy as np
import pytest

import raysplit as rs

RNG = np.random.default_rng(7)


def small_scene(rng=RNG):
    """A random 6×5×4 volume, a 4-point TF and a 6×5 orbit camera (the torch tests take it too,
    with their own generator)."""
    data = rng.uniform(0.0, 1.0, (4, 5, 6))
    tf = dict(density=[0.1, 0.35, 0.6, 0.9], absorption=[0.5, 3.0, 1.0, 2.5], color=rng.uniform(0, 1, (4, 3)).tolist())
    cam = rs.Camera.orbit(rs.Volume(data), yaw=35, pitch=20, width=6, height=5)
    return data, tf, cam


def loss(data, tf, cam, w):
    # Through the camera's pixel rays in float64 (`render` rounds its image to float32, which
    # finite differences cannot see through).
    o, d = (a.reshape(-1, 3) for a in cam.rays())
    rgba = rs.integrate_rays(rs.Volume(data), rs.TransferFunction(**tf), o, d, method="reference")
    return float(np.sum(w.reshape(-1, 4) * rgba))


def central(f, x, h):
    # Richardson: two step sizes, the fourth-order combination.
    d1 = (f(x + h) - f(x - h)) / (2 * h)
    d2 = (f(x + h / 2) - f(x - h / 2)) / h
    return (4 * d2 - d1) / 3, abs(d1 - d2)


def test_render_vjp_matches_finite_differences_of_the_reference():
    data, tf, cam = small_scene()
    w = RNG.normal(size=(5, 6, 4))
    g = rs.render_vjp(rs.Volume(data), rs.TransferFunction(**tf), cam, w, method="reference")
    assert g.value.shape == (5, 6, 4) and g.value.dtype == np.float32
    np.testing.assert_array_equal(
        g.value, rs.render(rs.Volume(data), rs.TransferFunction(**tf), cam, method="reference")
    )
    assert g.volume.shape == (4, 5, 6) and g.color.shape == (4, 3) and g.origins is None
    # The same as the rays' product over the camera's pixel rays.
    o, d = (a.reshape(-1, 3) for a in cam.rays())
    gi = rs.integrate_rays_vjp(rs.Volume(data), rs.TransferFunction(**tf), o, d, w.reshape(-1, 4), method="reference")
    for a, b in ((g.volume, gi.volume), (g.density, gi.density), (g.absorption, gi.absorption), (g.color, gi.color)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    # The voxels the image sees most, and every TF parameter.
    for idx in np.argsort(-np.abs(g.volume).ravel())[:4]:
        i = np.unravel_index(idx, data.shape)

        def f(x, i=i):
            d = data.copy()
            d[i] = x
            return loss(d, tf, cam, w)

        fd, spread = central(f, data[i], 1e-4)
        assert spread < 1e-3 * abs(fd) + 1e-7, "kink"
        assert abs(g.volume[i] - fd) <= 1e-6 * abs(fd) + 1e-8, (i, g.volume[i], fd)
    for key, grad in (("absorption", g.absorption), ("density", g.density)):
        for k in range(4):

            def f(x, key=key, k=k):
                t = {**tf, key: list(tf[key])}
                t[key][k] = x
                return loss(data, t, cam, w)

            fd, _ = central(f, tf[key][k], 1e-5)
            assert abs(grad[k] - fd) <= 1e-6 * abs(fd) + 1e-8, (key, k, grad[k], fd)
    for k in range(4):
        for c in range(3):

            def f(x, k=k, c=c):
                col = [list(row) for row in tf["color"]]
                col[k][c] = x
                return loss(data, {**tf, "color": col}, cam, w)

            fd, _ = central(f, tf["color"][k][c], 1e-5)
            assert abs(g.color[k, c] - fd) <= 1e-6 * abs(fd) + 1e-8, (k, c, g.color[k, c], fd)


def test_integrate_rays_vjp_closed_form_and_rays():
    # A constant slab along x, length 3, σ = 0.8: α = 1 − e^(−σ·3), dα/dσ = 3·e^(−σ·3), split
    # between the two control points by their weights at the value (both 0.5 here).
    vol = rs.Volume(np.full((2, 3, 4), 0.5))
    tf = rs.TransferFunction(density=[0.0, 1.0], absorption=[0.8, 0.8], color=[[0.2, 0.4, 0.6]] * 2)
    o, d = [[-1.0, 1.0, 0.5]], [[1.0, 0.0, 0.0]]
    g = rs.integrate_rays_vjp(vol, tf, o, d, [[0, 0, 0, 1]], method="reference")
    assert abs(g.value[0, 3] - (1 - np.exp(-2.4))) < 1e-12
    np.testing.assert_allclose(g.absorption, [1.5 * np.exp(-2.4)] * 2, rtol=1e-9)
    assert np.abs(g.volume).max() < 1e-9 and g.origins.shape == (1, 3) and g.directions.shape == (1, 3)
    # Moving the origin along the ray changes nothing; the direction's length does not either
    # (t ≥ 0 from the origin, the same segment).
    assert abs(g.origins[0, 0]) < 1e-9 and abs(g.directions[0, 0]) < 1e-9
    # The rays' gradient against finite differences, off-axis.
    vol = rs.Volume(RNG.uniform(0, 1, (4, 4, 4)))
    tf = rs.TransferFunction(density=[0.2, 0.5, 0.8], absorption=[1.0, 4.0, 1.5], color=[[1, 0.5, 0.2]] * 3)
    o, d = np.array([[-1.0, 1.3, 1.7]]), np.array([[1.0, 0.2, 0.1]])
    g = rs.integrate_rays_vjp(vol, tf, o, d, [[0, 0, 0, 1]], method="reference")
    for a in range(3):

        def f(x, a=a):
            oo = o.copy()
            oo[0, a] = x
            return rs.integrate_rays(vol, tf, oo, d)[0, 3]

        fd, _ = central(f, o[0, a], 1e-5)
        assert abs(g.origins[0, a] - fd) <= 1e-6 * abs(fd) + 1e-8, (a, g.origins[0, a], fd)


def test_split_gradients_approach_the_references():
    data, tf, cam = small_scene()
    w = np.ones((5, 6, 4))
    ref = rs.render_vjp(rs.Volume(data), rs.TransferFunction(**tf), cam, w, method="reference")
    split = rs.render_vjp(rs.Volume(data), rs.TransferFunction(**tf), cam, w, tolerance=1e-6)
    assert np.abs(split.volume - ref.volume).max() <= 1e-3 * np.abs(ref.volume).max()


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"method": "stepping"}, "method"),
        ({"backend": "gpu"}, "backend"),
        ({"shading": True}, "shading"),
        ({"tolerance": -1.0}, "tolerance"),
    ],
)
def test_bad_options_name_the_field(kwargs, field):
    vol = rs.marschner_lobb(8)
    tf = rs.TransferFunction.peaks([0.5], 0.1, 10.0, [0.9, 0.5, 0.2])
    cam = rs.Camera.orbit(vol, width=4, height=3)
    with pytest.raises(ValueError, match=field):
        rs.render_vjp(vol, tf, cam, np.ones((3, 4, 4)), **kwargs)


def test_cotangent_of_the_wrong_shape_is_refused():
    vol = rs.marschner_lobb(8)
    tf = rs.TransferFunction.peaks([0.5], 0.1, 10.0, [0.9, 0.5, 0.2])
    cam = rs.Camera.orbit(vol, width=4, height=3)
    with pytest.raises(ValueError, match="cotangent"):
        rs.render_vjp(vol, tf, cam, np.ones((4, 3, 4)))
    with pytest.raises(ValueError, match="cotangent"):
        rs.integrate_rays_vjp(vol, tf, [[0, 0, 0]], [[1, 0, 0]], np.ones((2, 4)))


def test_jax_adapter_gradients():
    jax = pytest.importorskip("jax")
    from jax.test_util import check_grads

    import raysplit.jax as rsj

    jax.config.update("jax_enable_x64", True)
    data, tf, cam = small_scene()
    args = (
        jax.numpy.asarray(data),
        *(jax.numpy.asarray(tf[k], dtype=jax.numpy.float64) for k in ("density", "absorption", "color")),
    )

    def f(volume, density, absorption, color):
        return rsj.render(volume, density, absorption, color, cam, method="reference")

    img = f(*args)
    want = rs.render(rs.Volume(data), rs.TransferFunction(**tf), cam, method="reference")
    np.testing.assert_allclose(np.asarray(img), want, rtol=1e-6, atol=1e-7)
    check_grads(f, args, order=1, modes=["rev"], eps=1e-5, atol=1e-6, rtol=1e-5)
    # Under jit too.
    grads = jax.jit(jax.grad(lambda v: f(v, *args[1:]).sum()))(args[0])
    want = rs.render_vjp(rs.Volume(data), rs.TransferFunction(**tf), cam, np.ones((5, 6, 4)), method="reference")
    np.testing.assert_allclose(np.asarray(grads), want.volume, rtol=1e-9, atol=1e-12)


def test_simd_false_gives_the_same_bits():
    # The forward of a vjp on the scalar path (DESIGN §15): the same image and gradients, bit
    # for bit, as the vector path's and as `render` with `simd=False`.
    vol = rs.marschner_lobb(24)
    tf = rs.TransferFunction.peaks([0.3, 0.6], 0.05, 20.0, [[0.9, 0.4, 0.2], [0.2, 0.5, 0.9]])
    cam = rs.Camera.orbit(vol, yaw=30, pitch=25, width=40, height=32)
    w = np.random.default_rng(5).uniform(-1, 1, (32, 40, 4))
    fast, slow = rs.render_vjp(vol, tf, cam, w), rs.render_vjp(vol, tf, cam, w, simd=False)
    np.testing.assert_array_equal(slow.value, rs.render(vol, tf, cam, simd=False))
    for name in ("value", "volume", "density", "absorption", "color"):
        np.testing.assert_array_equal(getattr(slow, name), getattr(fast, name))
    assert slow.opacity_scale == fast.opacity_scale


def test_wrt_leaves_out_groups_and_keeps_the_others_bits():
    data, tf, cam = small_scene(np.random.default_rng(11))
    vol, tf = rs.Volume(data), rs.TransferFunction(**tf)
    w = np.random.default_rng(3).uniform(-1, 1, (cam.height, cam.width, 4))
    full = rs.render_vjp(vol, tf, cam, w)
    g = rs.render_vjp(vol, tf, cam, w, wrt="tf")
    assert g.volume is None
    for name in ("density", "absorption", "color"):
        np.testing.assert_array_equal(getattr(g, name), getattr(full, name))
    assert g.opacity_scale == full.opacity_scale
    np.testing.assert_array_equal(g.value, full.value)
    g = rs.render_vjp(vol, tf, cam, w, wrt=["volume"])
    assert g.density is None and g.absorption is None and g.color is None and g.opacity_scale is None
    np.testing.assert_array_equal(g.volume, full.volume)
    assert "None" in repr(g)
    o, d = (a.reshape(-1, 3) for a in cam.rays())
    w = w.reshape(-1, 4)
    full = rs.integrate_rays_vjp(vol, tf, o, d, w)
    g = rs.integrate_rays_vjp(vol, tf, o, d, w, wrt=("rays",))
    assert g.volume is None and g.density is None
    np.testing.assert_array_equal(g.origins, full.origins)
    np.testing.assert_array_equal(g.directions, full.directions)
    assert rs.integrate_rays_vjp(vol, tf, o, d, w, wrt="tf").origins is None


@pytest.mark.parametrize(
    "wrt, match",
    [("voxels", "voxels"), ([], "no group"), ("rays", "integrate_rays_vjp"), (3, "sequence of names")],
)
def test_bad_wrt_names_what_is_wrong(wrt, match):
    data, tf, cam = small_scene(np.random.default_rng(11))
    with pytest.raises(ValueError, match=f"wrt.*{match}"):
        rs.render_vjp(rs.Volume(data), rs.TransferFunction(**tf), cam, np.ones((cam.height, cam.width, 4)), wrt=wrt)


def test_jax_adapter_tf_only():
    jax = pytest.importorskip("jax")
    import raysplit.jax as rsj

    jax.config.update("jax_enable_x64", True)
    data, tf, cam = small_scene(np.random.default_rng(11))
    args = (
        jax.numpy.asarray(data),
        *(jax.numpy.asarray(tf[k], dtype=jax.numpy.float64) for k in ("density", "absorption", "color")),
    )

    def loss(wrt):
        return lambda *a: rsj.render(*a, cam, method="reference", wrt=wrt).sum()

    full = jax.grad(loss(None), argnums=(0, 1, 2, 3))(*args)
    tf_only = jax.grad(loss(["tf"]), argnums=(0, 1, 2, 3))(*args)
    assert not np.any(np.asarray(tf_only[0])) and np.any(np.asarray(full[0]))
    for a, b in zip(full[1:], tf_only[1:]):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_progress_reports_the_rays_and_can_stop_the_call():
    vol = rs.marschner_lobb(16)
    tf = rs.TransferFunction.peaks([0.5], 0.1, 10.0, [0.9, 0.5, 0.2])
    cam = rs.Camera.orbit(vol, width=40, height=30)
    # One walk per ray in f64; in f32 the forward's rays first, then the walk's.
    for precision, n in (("f64", 40 * 30), ("f32", 2 * 40 * 30)):
        seen = []
        w = np.ones((30, 40, 4))
        rs.render_vjp(
            vol, tf, cam, w, precision=precision, progress=lambda done, total, seen=seen: seen.append((done, total))
        )
        assert seen[-1] == (n, n) and all(t == n for _, t in seen)
        assert [d for d, _ in seen] == sorted(d for d, _ in seen)

    def stop(done, total):
        raise RuntimeError("enough")

    with pytest.raises(RuntimeError, match="enough"):
        rs.render_vjp(vol, tf, cam, np.ones((30, 40, 4)), progress=stop)
    with pytest.raises(ValueError, match="progress"):
        rs.render_vjp(vol, tf, cam, np.ones((30, 40, 4)), progress=3)
