"""Bricked rendering (raysplit.distributed): bricks composite into the whole volume's image
within ε of the f64 reference, for any brick layout and camera; the Dask path (a local cluster
started here) gives the in-process image; faults are clear errors or recomputed bricks."""

import json
import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

import raysplit as rs
from raysplit import distributed as dist

COLORS = [[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]]
B16 = (16, 16, 16)  # the test store's chunks: 27 bricks over the 41³ volume


def geo(vol):
    return {"spacing": vol.spacing, "origin": vol.origin}


@pytest.fixture(scope="module")
def ml():
    vol = rs.marschner_lobb(41)
    # Narrow peaks: thin shells that cross brick faces everywhere.
    tf = rs.TransferFunction.peaks([0.25, 0.5, 0.75], 0.01, 200.0, COLORS)
    return vol, tf


def cameras(vol):
    return {
        "perspective": rs.Camera.orbit(vol, yaw=30, pitch=25, width=40, height=40),
        "orthographic": rs.Camera.orthographic(
            eye=(0.13, -5, 0.07), target=(0.1, 0, 0.05), up=(0, 0, 1), view_height=2.5, width=36, height=36
        ),
        "inside": rs.Camera(eye=(0.1, 0.2, 0.05), target=(1, 0.3, 0.2), up=(0, 0, 1), fov_y=80, width=36, height=36),
    }


@pytest.mark.parametrize("camera", ["perspective", "orthographic", "inside"])
@pytest.mark.parametrize("brick", [(16, 16, 16), (7, 13, 40), (1, 40, 40), (40, 1, 3), (3, 5, 9)])
def test_bricks_are_within_eps_of_the_reference_and_waves_are_the_whole_image(ml, camera, brick):
    vol, tf = ml
    cam = cameras(vol)[camera]
    ref = rs.render(vol, tf, cam, method="reference")
    assert ref[..., 3].max() > 0.5  # the scene is not empty
    for eps in (1e-3, 1e-6):
        whole = rs.render(vol, tf, cam, tolerance=eps, simd=False)
        for schedule in dist.SCHEDULES:
            img = dist.render(
                vol.data, tf, cam, brick=brick, spacing=vol.spacing, origin=vol.origin, tolerance=eps, schedule=schedule
            )
            assert img.dtype == np.float32 and img.shape == ref.shape
            # The f32 image adds its rounding (half an ulp of values ≤ 1).
            assert np.abs(img.astype(np.float64) - ref).max() <= eps + 1e-7, (camera, brick, eps, schedule)
            if schedule == "waves":
                # Each ray continues from brick to brick: the whole volume's image, bit for bit.
                assert np.array_equal(img, whole), (camera, brick, eps, np.abs(img - whole).max())


@pytest.mark.parametrize("kw", [dict(precision="f32"), dict(method="reference"), dict(quadrature="simpson", samples=6)])
def test_waves_reproduce_every_precision_and_method(ml, kw):
    vol, tf = ml
    for cam in cameras(vol).values():
        whole = rs.render(vol, tf, cam, simd=False, **kw)
        img = dist.render(vol.data, tf, cam, brick=(9, 14, 11), spacing=vol.spacing, origin=vol.origin, **kw)
        assert np.array_equal(img, whole), kw


class Counted:
    """A (z, y, x) source that records which vertex boxes were read from it."""

    def __init__(self, data):
        self.data, self.shape, self.dtype, self.reads = data, data.shape, data.dtype, []

    def __getitem__(self, sl):
        self.reads.append(tuple((s.start, s.stop) for s in sl))
        return self.data[sl]


def test_rays_that_terminate_are_not_traced_further_and_hidden_bricks_not_read():
    # An opaque slab in front (z < 8, seen from above: the eye looks down −z), noise behind it.
    # Every ray stops in the first brick layer; the bricks behind are never read, and the image
    # is still the whole volume's.
    data = np.random.default_rng(4).random((33, 17, 17))
    data[25:] = 1.0
    tf = rs.TransferFunction(density=[0, 0.99, 1], absorption=[0.5, 0.5, 500], color=[[1, 0.5, 0.2]] * 3)
    cam = rs.Camera.orthographic(eye=(8, 8, 60), target=(8, 8, 0), up=(0, 1, 0), view_height=16, width=24, height=24)
    whole = rs.render(rs.Volume(data), tf, cam, simd=False)
    assert whole[..., 3].min() > 1 - 1e-3
    src = Counted(data)
    img = dist.render(src, tf, cam, brick=(8, 16, 16))
    assert np.array_equal(img, whole)
    read_z = sorted({r[0] for r in src.reads})
    assert read_z == [(24, 33)], read_z  # only the front brick of four
    # The independent schedule reads and integrates every brick.
    src = Counted(data)
    dist.render(src, tf, cam, brick=(8, 16, 16), schedule="independent")
    assert len(src.reads) == 4


def test_integrate_brick_names_bad_input():
    data = np.random.default_rng(5).random((9, 9, 9))
    tf = rs.TransferFunction(density=[0, 1], absorption=[1, 1], color=[[1, 1, 1]] * 2)
    cam = rs.Camera.orbit(rs.Volume(data), width=4, height=4)
    part = rs.Volume(data[:5])
    cases = [
        (dict(offset=(5, 0, 0), shape=(9, 9, 9)), "offset"),
        (dict(offset=(0, 0, 0), shape=(9, 9, 9), pixels=[0, 16]), "pixels"),
        (dict(offset=(0, 0, 0), shape=(9, 9, 9), pixels=[-1]), "pixels"),
        (dict(offset=(0, 0, 0), shape=(9, 9, 9), state=np.zeros((16, 5))), "state"),
        (dict(offset=(0, 0, 0), shape=(9, 9, 9), state=np.full((16, 6), np.nan)), "state"),
        (dict(offset=(0, 0, 0), shape=(9, 9, 9), spacing=(2, 1, 1)), "spacing"),
        (dict(offset=(0, 0, 0), shape=(9, 9, 9), method="stepping"), "method"),
    ]
    for kw, needle in cases:
        with pytest.raises(ValueError, match=needle):
            rs.integrate_brick(part, tf, cam, **kw)


def test_one_brick_is_the_whole_volume_render(ml):
    vol, tf = ml
    cam = cameras(vol)["perspective"]
    whole = rs.integrate_rays(vol, tf, *(a.reshape(-1, 3) for a in cam.rays()), method="split", tolerance=1e-3)
    img = dist.render(vol.data, tf, cam, brick=(40, 40, 40), spacing=vol.spacing, origin=vol.origin, tolerance=1e-3)
    assert np.array_equal(img, whole.reshape(40, 40, 4).astype(np.float32))


def test_rays_in_a_shared_face_are_counted_once():
    # Orthographic, axis-aligned, pixel centres exactly on the planes x = 1..8, among them the
    # face x = 4 the two brick columns share: such a ray lies in both closed boxes.
    data = np.random.default_rng(1).random((9, 9, 9))
    vol = rs.Volume(data)
    tf = rs.TransferFunction(density=[0, 1], absorption=[0.2, 0.2], color=[[1, 0.5, 0.2]] * 2)
    cam = rs.Camera.orthographic(
        eye=(4.5, -10, 4.5), target=(4.5, 0, 4.5), up=(0, 0, 1), view_height=8, width=8, height=8
    )
    assert 4.0 in cam.rays()[0][..., 0]
    ref = rs.render(vol, tf, cam, method="reference")
    img = dist.render(data, tf, cam, brick=(4, 4, 4), tolerance=1e-6)
    assert np.abs(img - ref).max() <= 1e-6 + 1e-7
    # Rays a few ulps beside the shared face, which both bricks' boxes take as on their face.
    for shift in (-3e-15, 3e-15, -1e-13):
        cam = rs.Camera.orthographic(
            eye=(4.5 + shift, -10, 4.5), target=(4.5 + shift, 0, 4.5), up=(0, 0, 1), view_height=8, width=8, height=8
        )
        ref = rs.render(vol, tf, cam, method="reference")
        img = dist.render(data, tf, cam, brick=(4, 4, 4), tolerance=1e-6)
        assert np.abs(img - ref).max() <= 1e-6 + 1e-7, shift


@pytest.mark.parametrize("kind", ["perspective", "orthographic", "inside"])
def test_a_bricks_footprint_holds_every_pixel_whose_ray_meets_it(kind):
    rng = np.random.default_rng(3)
    tf = rs.TransferFunction(density=[0, 1], absorption=[1, 1], color=[[1, 1, 1]] * 2)
    for _ in range(20):
        lo = rng.uniform(-1, 0.5, 3)
        hi = lo + rng.uniform(0.05, 1.0, 3)
        vol = rs.Volume(np.full((2, 2, 2), 0.5), spacing=tuple(hi - lo), origin=tuple(lo))
        if kind == "orthographic":
            cam = rs.Camera.orthographic(
                eye=tuple(rng.normal(size=3) * 4), target=(0, 0, 0), up=(0, 0, 1), view_height=3, width=31, height=23
            )
        else:
            eye = rng.normal(size=3) * (0.3 if kind == "inside" else 4)
            cam = rs.Camera(eye=tuple(eye), target=(0.1, 0, 0), up=(0, 0, 1), fov_y=60, width=31, height=23)
        o, d = cam.rays()
        hit = rs.integrate_rays(vol, tf, o.reshape(-1, 3), d.reshape(-1, 3))[:, 3].reshape(23, 31) > 0
        y0, y1, x0, x1 = dist.footprint(cam, lo, hi)
        inside = np.zeros_like(hit)
        inside[y0:y1, x0:x1] = True
        assert not (hit & ~inside).any(), (kind, lo, hi)


def crossed(bricks, spacing, origin, o, d):
    """The bricks a ray crosses, in the order it meets them (slab intersection with t ≥ 0)."""
    hits = []
    for b in bricks:
        lo = np.asarray(origin) + np.asarray(b.lo) * spacing
        hi = np.asarray(origin) + np.asarray(b.hi) * spacing
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo - o) / d, (hi - o) / d
        tmin = np.where(d == 0, np.where((o >= lo) & (o <= hi), -np.inf, np.inf), np.minimum(t1, t2))
        tmax = np.where(d == 0, np.where((o >= lo) & (o <= hi), np.inf, -np.inf), np.maximum(t1, t2))
        t0, t1_ = max(tmin.max(), 0.0), tmax.min()
        if t1_ - t0 > 1e-9:
            hits.append((t0, b))
    return [b for _, b in sorted(hits, key=lambda h: h[0])]


@pytest.mark.parametrize("eye", [(5.0, -3.0, 2.0), (0.3, 0.4, 0.5), (-4.0, 0.2, -6.0)])
def test_visibility_order_and_brick_count_hold_for_every_ray(eye):
    shape, spacing, origin = (25, 30, 20), np.array([0.1, 0.1, 0.1]), np.array([-1.0, -1.5, -1.2])
    bricks, counts = dist.plan_bricks(shape, (6, 7, 5))
    cuts = [sorted({b.lo[a] for b in bricks} | {b.hi[a] for b in bricks}) for a in range(3)]
    cuts_world = [[origin[a] + c * spacing[a] for c in cuts[a]] for a in range(3)]
    cam = rs.Camera(eye=eye, target=(0, 0, 0), up=(0, 0, 1), fov_y=70, width=12, height=12)
    rank = {b.index: i for i, b in enumerate(dist.visibility_order(bricks, counts, cuts_world, cam))}
    _o, d = cam.rays()
    rng = np.random.default_rng(7)
    dirs = [*d.reshape(-1, 3), *rng.normal(size=(200, 3))]
    k = dist.max_bricks_per_ray(counts)
    seen = 0
    for di in dirs:
        seq = crossed(bricks, spacing, origin, np.asarray(eye, float), np.asarray(di, float))
        seen = max(seen, len(seq))
        assert len(seq) <= k
        assert [rank[b.index] for b in seq] == sorted(rank[b.index] for b in seq)
    assert seen > 2


def test_bad_input_is_a_clear_error(ml):
    vol, tf = ml
    cam = cameras(vol)["perspective"]
    cases = [
        (dict(method="stepping"), "bricked rendering integrates split or reference"),
        (dict(brick=(0, 4, 4)), "at least one cell"),
        (dict(brick=(4, 4)), "expected three whole numbers"),
        (dict(tolerance=float("nan")), "tolerance nan"),
        (dict(spacing=(1, -1, 1)), "spacing"),
        (dict(backend="gpu"), "CPU backend"),
        (dict(missing_chunks="skip"), "missing_chunks"),
        (dict(shading=True), "shading: bricked rendering integrates the unshaded"),
        (dict(schedule="eager"), "schedule"),
    ]
    for kw, needle in cases:
        with pytest.raises(ValueError, match=needle):
            dist.render(vol.data, tf, cam, **kw)
    with pytest.raises(ValueError, match="3-D"):
        dist.render(np.zeros((4, 4)), tf, cam)
    # Keywords of rs.render that a split brick never reads are accepted, as rs.render accepts them.
    same = dict(step=0.5, table_size=256, shading=False, isovalues=None, simd=True)
    geo_ = dict(spacing=vol.spacing, origin=vol.origin, brick=(20, 20, 20))
    assert np.array_equal(dist.render(vol.data, tf, cam, **geo_, **same), dist.render(vol.data, tf, cam, **geo_))
    with pytest.raises(FileNotFoundError, match="no such Zarr store"):
        dist.render("/no/such/store.zarr", tf, cam)


# --- Zarr stores and the Dask cluster -------------------------------------------------------

zarr = pytest.importorskip("zarr")


@pytest.fixture(scope="module")
def store(ml, tmp_path_factory):
    vol, _ = ml
    path = tmp_path_factory.mktemp("zarr") / "ml.zarr"
    assert dist.convert(vol, path, chunks=16, levels=2) == 2
    return path


def test_convert_writes_an_ome_zarr_pyramid(ml, store):
    vol, _ = ml
    group = zarr.open_group(str(store), mode="r")
    ms = group.attrs["ome"]["multiscales"][0]
    assert [d["path"] for d in ms["datasets"]] == ["0", "1"]
    assert np.array_equal(group["0"][:], vol.data)
    assert np.array_equal(group["1"][:], vol.data[::2, ::2, ::2])
    _arr, spacing, origin = dist._open_source(store, 1)
    # Every second vertex: twice the spacing, the same first vertex.
    assert spacing == [2 * s for s in vol.spacing] and origin == list(vol.origin)
    lo, hi, nan = dist.value_range(store)
    assert (lo, hi, nan) == (float(vol.data.min()), float(vol.data.max()), 0)


def test_convert_reads_any_volume_file_with_its_geometry(tmp_path):
    fixture = pathlib.Path(__file__).resolve().parents[2] / "tests" / "fixtures" / "ct-head-crop.nrrd"
    vol = rs.Volume.load(str(fixture))
    out = tmp_path / "ct.zarr"
    r = subprocess.run(
        [sys.executable, "-m", "raysplit.distributed", "convert", str(fixture), str(out), "--chunks", "8"],
        check=False,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    arr, spacing, origin = dist._open_source(out, 0)
    assert np.array_equal(arr[:], vol.data) and arr.dtype == vol.data.dtype and arr.chunks == (8, 8, 8)
    assert tuple(spacing) == vol.spacing and tuple(origin) == vol.origin


def test_a_store_renders_like_the_array_it_holds(ml, store):
    vol, tf = ml
    cam = cameras(vol)["perspective"]
    mem = dist.render(vol.data, tf, cam, brick=(16, 16, 16), spacing=vol.spacing, origin=vol.origin)
    from_store = dist.render(store, tf, cam, brick=B16)  # spacing and origin from the store
    # Without ``brick``: whole chunks, about 256 voxels a side.
    assert dist.default_brick(zarr.open_array(str(store / "0"), mode="r")) == (256, 256, 256)
    assert dist.default_brick(np.zeros((3, 3, 3))) == (256, 256, 256)
    assert np.array_equal(dist.render(store, tf, cam), dist.render(vol.data, tf, cam, brick=(256,) * 3, **geo(vol)))
    assert np.array_equal(mem, from_store)
    level1 = dist.render(store, tf, cam, brick=B16, level=1)
    coarse = rs.Volume(vol.data[::2, ::2, ::2], spacing=tuple(2 * s for s in vol.spacing), origin=vol.origin)
    ref = rs.render(coarse, tf, cam, method="reference")
    assert np.abs(level1 - ref).max() <= 1e-3 + 1e-7
    with pytest.raises(ValueError, match=r"levels 0\.\.1"):
        dist.render(store, tf, cam, brick=B16, level=2)


def test_a_missing_or_corrupt_chunk_is_an_error_naming_it(ml, store, tmp_path):
    vol, tf = ml
    cam = cameras(vol)["perspective"]
    import shutil

    broken = tmp_path / "broken.zarr"
    shutil.copytree(store, broken)
    (broken / "0" / "c" / "1" / "1" / "1").unlink()
    with pytest.raises(OSError, match=r"broken.zarr: chunk c/1/1/1 missing"):
        dist.render(broken, tf, cam, brick=B16)
    # A store that leaves out empty chunks on purpose reads them as its fill value.
    img = dist.render(broken, tf, cam, brick=B16, missing_chunks="fill")
    assert img.shape == (40, 40, 4)
    (broken / "0" / "c" / "0" / "0" / "0").write_bytes(b"not a chunk")
    with pytest.raises(OSError, match=r"broken.zarr: chunk c/0/0/0 does not decode"):
        dist.render(broken, tf, cam, brick=B16, missing_chunks="fill")


distributed = pytest.importorskip("distributed")
cloudpickle = pytest.importorskip("cloudpickle")
# The workers cannot import this test module by name: its plugin travels by value.
cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.fixture(scope="module")
def client():
    from dask.distributed import Client, LocalCluster

    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0"
    ) as cluster:
        with Client(cluster) as c:
            yield c


@pytest.mark.parametrize("schedule", dist.SCHEDULES)
def test_a_dask_cluster_renders_the_in_process_image(ml, store, client, schedule):
    vol, tf = ml
    for name, cam in cameras(vol).items():
        here = dist.render(store, tf, cam, brick=B16, schedule=schedule)
        there = dist.render(store, tf, cam, brick=B16, client=client, schedule=schedule)
        assert np.array_equal(here, there), name
        if schedule == "waves":
            assert np.array_equal(there, rs.render(vol, tf, cam, simd=False)), name
    arr = dist.render(
        vol.data, tf, cam, client=client, brick=B16, spacing=vol.spacing, origin=vol.origin, schedule=schedule
    )
    assert np.array_equal(arr, here)
    # Bricks across the store's chunks (each read chunk by chunk, ghost planes too).
    whole = rs.render(vol, tf, cam, simd=False)
    for brick in ((7, 20, 33), (32, 32, 32)):
        img = dist.render(store, tf, cam, brick=brick, schedule=schedule, client=client)
        if schedule == "waves":
            assert np.array_equal(img, whole), brick
        else:  # each within ε = 1e-3 of the exact integral
            assert np.abs(img - whole).max() <= 2e-3, brick
    # A dask array, bricks across its chunks.
    import dask.array as da

    x = da.from_array(vol.data, chunks=(10, 20, 41))
    arr = dist.render(x, tf, cam, client=client, brick=(7, 9, 11), spacing=vol.spacing, origin=vol.origin)
    assert np.array_equal(arr, rs.render(vol, tf, cam, simd=False))


def test_concurrent_renders_of_different_tfs_keep_their_own_tasks(ml, store, client):
    from concurrent.futures import ThreadPoolExecutor

    vol, tf = ml
    other = rs.TransferFunction.peaks([0.4], 0.05, 50.0, [[0.2, 0.9, 0.4]])
    cam = cameras(vol)["perspective"]
    with ThreadPoolExecutor(2) as pool:
        a, b = pool.map(lambda t: dist.render(store, t, cam, brick=B16, client=client), (tf, other))
    assert np.array_equal(a, dist.render(store, tf, cam, brick=B16)) and np.array_equal(
        b, dist.render(store, other, cam, brick=B16)
    )
    assert not np.array_equal(a, b)


class KillOnce(distributed.WorkerPlugin):
    """A worker plugin that kills its worker's process the moment a brick task starts
    executing there, once per cluster (a marker file says it happened)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def setup(self, worker):
        self.worker = worker

    def transition(self, key, start, finish, **kwargs):
        if finish == "executing" and str(key).startswith("raysplit-brick-") and not os.path.exists(self.marker):
            with open(self.marker, "w") as f:
                f.write(str(key))
            os._exit(1)


def test_a_worker_killed_mid_render_costs_only_its_bricks(ml, store, tmp_path):
    from dask.distributed import Client, LocalCluster

    vol, tf = ml
    cam = cameras(vol)["orthographic"]
    expected = dist.render(store, tf, cam, brick=B16)
    marker = tmp_path / "killed"
    with LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0"
    ) as cluster:
        with Client(cluster) as c:
            c.register_plugin(KillOnce(marker))
            img = dist.render(store, tf, cam, brick=B16, client=c)
    assert marker.exists(), "no worker was killed"
    assert np.array_equal(img, expected)


def test_a_cluster_that_goes_away_is_a_clear_error(ml, store):
    from dask.distributed import Client, LocalCluster

    vol, tf = ml
    cam = cameras(vol)["perspective"]
    cluster = LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0"
    )
    c = Client(cluster)
    c.close()
    cluster.close()
    with pytest.raises(RuntimeError, match="Dask cluster"):
        dist.render(store, tf, cam, brick=B16, client=c)


def test_the_command_line_renders_a_zarr_scene_on_a_local_cluster(ml, store, tmp_path):
    vol, tf = ml
    scene = {
        "volume": {"type": "zarr", "path": str(store)},
        "transfer_function": {
            "type": "peaks",
            "centers": [0.25, 0.5, 0.75],
            "width": 0.01,
            "absorption": [200.0] * 3,
            "colors": COLORS,
        },
        "camera": {"type": "orbit", "yaw": 30, "pitch": 25, "width": 40, "height": 40},
        "render": {"tolerance": 1e-3},
    }
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    out = tmp_path / "img.npy"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "raysplit.distributed",
            "render",
            str(path),
            "-o",
            str(out),
            "--workers",
            "2",
            "--brick",
            "16",
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    assert "bricks 27/27 (100 %)" in r.stderr
    img = np.load(out)
    ref = rs.render(vol, tf, cameras(vol)["perspective"], method="reference")
    assert np.abs(img - ref).max() <= 1e-3 + 1e-7
    # The Rust command line names the tool that renders a Zarr scene.
    r = subprocess.run(
        [sys.executable, "-m", "raysplit.distributed", "info", str(store)], check=False, capture_output=True, text=True
    )
    assert r.returncode == 0 and "chunks: (16, 16, 16)" in r.stdout, r.stderr
    bad = subprocess.run(
        [sys.executable, "-m", "raysplit.distributed", "render", str(path), "--brick", "x"],
        check=False,
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 1 and "--brick 'x'" in bad.stderr


def test_the_rust_cli_names_the_tool_for_a_zarr_scene(store, tmp_path, raysplit_cli):
    scene = {"volume": {"type": "zarr", "path": str(store)}, "transfer_function": {"type": "auto"}}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    r = subprocess.run(
        [raysplit_cli, "render", str(path), "-o", str(tmp_path / "x.png")], check=False, capture_output=True, text=True
    )
    assert r.returncode != 0 and "raysplit-dask render" in r.stderr, r.stderr


def test_a_scene_with_the_automatic_tf_takes_it_from_the_store(ml, store, tmp_path):
    vol, _ = ml
    scene = {"volume": {"type": "zarr", "path": str(store)}, "transfer_function": {"type": "auto"}}
    path = tmp_path / "auto.json"
    path.write_text(json.dumps(scene))
    source, tf, cam, _opts, info = dist.load_scene(path, size=(16, 16))
    assert source == str(pathlib.Path(store).resolve()) and (cam.width, cam.height) == (16, 16)
    # The fitted camera frames the store's box as it frames the volume's.
    fitted = rs.Camera.orbit(vol, yaw=30, pitch=25, width=16, height=16)
    assert np.allclose(cam.eye, fitted.eye) and np.allclose(cam.target, fitted.target)
    assert info["spacing"] == vol.spacing
    # The store's histogram, counted brick by brick: the TF of the same volume in memory.
    whole = rs.TransferFunction.auto(vol)
    assert (tf.density, tf.absorption, tf.color) == (whole.density, whole.absorption, whole.color)


def test_the_histogram_counts_each_voxel_once_as_the_volume_bins_them(tmp_path, client):
    rng = np.random.default_rng(6)
    data = rng.gamma(2.0, 100.0, size=(30, 41, 23)).astype(np.float32)
    data[:5] = 0.0  # a background: the automatic TF's rule leaves its bin out
    data[7, 3, 2] = np.nan
    vol = rs.Volume(data, spacing=(0.5, 0.7, 1.1))
    lo, hi = vol.value_range
    idx = np.minimum(((data[~np.isnan(data)].astype(np.float64) - lo) * (1024 / (hi - lo))).astype(int), 1023)
    expected = np.bincount(idx, minlength=1024)
    path = tmp_path / "h.zarr"
    dist.convert(vol, path, chunks=8)
    for source, kw in ((data, {}), (str(path), {}), (str(path), {"client": client}), (data, {"brick": (1, 40, 7)})):
        counts, (a, b) = dist.histogram(source, **kw)
        assert (a, b) == (lo, hi) and np.array_equal(counts, expected), kw
    tf = rs.TransferFunction.auto_from_histogram(counts.tolist(), (lo, hi), vol.bounds, "gray")
    assert tf.density == rs.TransferFunction.auto(vol, "gray").density
    # A sentinel for missing data is left out like NaN; a range of one's own, and bad input.
    counts, _ = dist.histogram(data, nan_value=0.0, range=(0.0, 2000.0), bins=10)
    assert counts.sum() == data.size - 1 - int((data == 0).sum())
    with pytest.raises(ValueError, match="bins"):
        dist.histogram(data, bins=0)
    with pytest.raises(ValueError, match="range"):
        dist.histogram(np.full((3, 3, 3), np.nan))


def test_a_store_three_times_the_workers_memory_renders(tmp_path):
    from dask.distributed import Client, LocalCluster

    # 1025³ uint8 (1.08 GB, uncompressed chunks) against two workers of 175 MB each (350 MB):
    # no process holds the volume; each task reads its 256³ brick and its ghost layer.
    n, limit = 1025, 175e6
    path = tmp_path / "big.zarr"
    z = zarr.create_array(
        path, shape=(n, n, n), chunks=(128, 128, 128), dtype="u1", compressors=None, config={"write_empty_chunks": True}
    )
    x = np.linspace(-1, 1, n, dtype=np.float32)
    for k0 in range(0, n, 128):
        r = np.sqrt(x[k0 : k0 + 128, None, None] ** 2 + x[None, :, None] ** 2 + x[None, None, :] ** 2)
        z[k0 : k0 + 128] = np.clip(255 * (1 - r), 0, 255).astype(np.uint8)
    assert n**3 >= 3 * 2 * limit
    tf = rs.TransferFunction(density=[0, 100, 110, 255], absorption=[0, 0, 0.05, 0.05], color=[[1, 0.8, 0.6]] * 4)
    cam = rs.Camera(eye=(2500, -1800, 1400), target=(512, 512, 512), up=(0, 0, 1), fov_y=30, width=12, height=12)
    with LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        memory_limit=int(limit),
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",
    ) as cluster:
        with Client(cluster) as c:
            img = dist.render(path, tf, cam, client=c, brick=(256, 256, 256))
    whole = rs.Volume(zarr.open_array(path, mode="r")[:])
    ref = rs.render(whole, tf, cam, method="reference")
    assert ref[..., 3].max() > 0.5
    assert np.abs(img - ref).max() <= 1e-3 + 1e-7


def test_render_frames_writes_an_orbit_as_a_png_sequence(ml, store, tmp_path):
    vol, tf = ml
    box = dist.bounds_volume(store)
    assert box.bounds == vol.bounds
    cams = [rs.Camera.orbit(box, yaw=yaw, pitch=20, width=24, height=24) for yaw in (0, 120)]
    scene = {
        "volume": {"type": "zarr", "path": str(store)},
        "transfer_function": {
            "type": "peaks",
            "centers": [0.5],
            "width": 0.05,
            "absorption": [40.0],
            "colors": [[1, 1, 1]],
        },
        "camera": {"type": "orbit", "yaw": 240, "pitch": 20, "width": 24, "height": 24},
    }
    seen = []
    paths = dist.render_frames(
        [(store, tf, c) for c in cams] + [scene],
        out=tmp_path / "orbit",
        brick=B16,
        progress=lambda d, t: seen.append((d, t)),
    )
    assert [p.name for p in paths] == ["frame_0000.png", "frame_0001.png", "frame_0002.png"]
    assert seen == [(1, 3), (2, 3), (3, 3)]
    expected = tmp_path / "expected.png"
    for p, cam in zip(paths, cams):
        rs.save_image(str(expected), dist.render(store, tf, cam, brick=B16))
        assert p.read_bytes() == expected.read_bytes()
    # The scene dict: its TF and fitted camera, as a scene file of it renders in one process.
    peaks = rs.TransferFunction.peaks([0.5], 0.05, 40.0, [[1, 1, 1]])
    cam = rs.Camera.orbit(vol, yaw=240, pitch=20, width=24, height=24)
    img = np.asarray(dist.render(vol.data, peaks, cam, brick=B16, **geo(vol)))
    rs.save_image(str(expected), img)
    assert paths[2].read_bytes() == expected.read_bytes()
    with pytest.raises(ValueError, match="at least one"):
        dist.render_frames([], out=tmp_path / "none")


def test_render_frames_writes_an_mp4_of_the_frames(ml, store, tmp_path):
    imageio = pytest.importorskip("imageio.v2")
    pytest.importorskip("imageio_ffmpeg")
    _vol, tf = ml
    box = dist.bounds_volume(store)
    cams = [rs.Camera.orbit(box, yaw=yaw, pitch=20, width=32, height=32) for yaw in (0, 15, 30, 45)]
    video = tmp_path / "orbit.mp4"
    paths = dist.render_frames([(store, tf, c) for c in cams], out=tmp_path / "f", brick=B16, mp4=video, fps=10)
    frames = imageio.mimread(str(video))
    assert len(frames) == len(paths) == 4
    for frame, cam in zip(frames, cams):
        exact = rs.to_srgb8(dist.render(store, tf, cam, brick=B16))[..., :3].astype(float)
        assert frame.shape[:2] == (32, 32)
        # H.264 is lossy: each frame is near its exact image, and far from another view's (the
        # volume is symmetric under quarter turns: 0° and 45° differ most).
        assert np.abs(frame[..., :3] - exact).mean() < 6
    assert np.abs(frames[0][..., :3].astype(float) - frames[3][..., :3]).mean() > 6


def test_a_store_served_over_http_renders_as_on_disk(ml, tmp_path):
    # A remote store by URL (fsspec's HTTP file system), served from this machine: an OME-Zarr
    # pyramid level, its chunk list probed key by key (HTTP cannot list), a missing chunk named.
    pytest.importorskip("aiohttp")
    import functools
    import http.server
    import shutil
    import threading

    vol, tf = ml
    dist.convert(vol, tmp_path / "ml.zarr", chunks=16, levels=2)

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args):
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Quiet, directory=str(tmp_path)))
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        url = f"http://127.0.0.1:{srv.server_address[1]}"
        cam = cameras(vol)["perspective"]
        for level in (0, 1):
            here = dist.render(tmp_path / "ml.zarr", tf, cam, brick=B16, level=level)
            assert np.array_equal(dist.render(f"{url}/ml.zarr", tf, cam, brick=B16, level=level), here), level
        shutil.copytree(tmp_path / "ml.zarr", tmp_path / "holed.zarr")
        (tmp_path / "holed.zarr" / "0" / "c" / "1" / "0" / "1").unlink()
        with pytest.raises(OSError, match="chunk c/1/0/1 missing"):
            dist.render(f"{url}/holed.zarr", tf, cam, brick=B16)
    finally:
        srv.shutdown()
