"""The napari plugin with napari's own fixture (``make_napari_viewer``, pytest-qt; Qt offscreen):
the reader's layer, and the dock widget's render following napari's camera, checked against
rs.render with the camera computed here from napari's view by hand."""

import io
import json
import math
import os

import numpy as np
import pytest

if os.environ.get("RAYSPLIT_REQUIRE_NAPARI"):
    import napari  # the napari step of CI installs it: missing is a failure there
else:
    napari = pytest.importorskip("napari", reason="the napari plugin needs napari: pip install 'raysplit[napari]'")
pytest.importorskip("pytestqt", reason="the napari tests need pytest-qt")
Image = pytest.importorskip("PIL.Image", reason="the napari tests decode frames with Pillow")

import raysplit as rs  # noqa: E402
from raysplit.napari import tf_from_layer  # noqa: E402

from .test_viewer import png_text  # noqa: E402


def pixels(png):
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def test_reader_gives_spacing_and_origin_in_napari_order(make_napari_viewer, tmp_path):
    nrrd = pytest.importorskip("nrrd")
    data = np.random.default_rng(1).random((6, 7, 8)).astype(np.float32)  # (z, y, x)
    path = tmp_path / "vol.nrrd"
    # pynrrd writes in Fortran order: axes (x, y, z).
    header = {"space": "left-posterior-superior", "space directions": np.diag([0.5, 0.75, 2.0]),
              "space origin": np.array([1.0, -2.0, 3.0])}  # fmt: skip
    nrrd.write(str(path), np.asfortranarray(data.transpose(2, 1, 0)), header, index_order="F")
    vol = rs.Volume.load(path)
    viewer = make_napari_viewer()
    layers = viewer.open(str(path), plugin="raysplit")
    (layer,) = layers
    assert layer.data.shape == (6, 7, 8)
    sx, sy, sz = vol.spacing
    ox, oy, oz = vol.origin
    np.testing.assert_allclose(layer.scale, (sz, sy, sx))
    np.testing.assert_allclose(layer.translate, (oz, oy, ox))
    np.testing.assert_array_equal(layer.data, np.asarray(vol.data))
    # The plugin's reader turns down what raysplit does not read.
    from raysplit.napari._reader import get_reader

    (tmp_path / "notes.txt").write_text("no")
    (tmp_path / "scene.json").write_text(json.dumps({"volume": {"type": "marschner_lobb"}}))
    assert get_reader(str(tmp_path / "notes.txt")) is None and get_reader(str(tmp_path / "scene.json")) is None


def wait_showing(qtbot, w, want):
    """Waits until the widget shows the exact frame whose pixels are ``want`` (uint8 (H, W, 3))."""

    def shows():
        assert w.last_state == "exact" and w.last_png and np.array_equal(pixels(w.last_png), want)

    qtbot.waitUntil(shows, timeout=60_000)


def expected_camera(viewer, w, vol):
    """napari's view as raysplit's camera, by hand from the view napari reports."""
    ch, cw = w.canvas_size()
    cam = viewer.camera
    height = w.size.value()
    width = round(height * cw / ch)
    target = np.array(cam.center[::-1])
    fwd = np.array(cam.view_direction[::-1])
    fwd /= np.linalg.norm(fwd)
    up = tuple(cam.up_direction[::-1])
    extent = min(ch, cw) / cam.zoom  # world units across the smaller side
    lo, hi = vol.bounds
    reach = np.linalg.norm(np.subtract(hi, lo)) + np.linalg.norm(target - (np.add(lo, hi) / 2))
    return rs.Camera.orthographic(
        eye=tuple(target - 2 * reach * fwd), target=tuple(target), up=up,
        view_height=extent * ch / min(ch, cw), width=width, height=height,
    )  # fmt: skip


def test_dock_widget_renders_and_follows_the_camera(make_napari_viewer, qtbot, tmp_path):
    from raysplit.napari import RenderWidget

    vol = rs.marschner_lobb(33)
    viewer = make_napari_viewer()
    data = np.asarray(vol.data)
    sx, sy, sz = vol.spacing
    ox, oy, oz = vol.origin
    layer = viewer.add_image(data, scale=(sz, sy, sx), translate=(oz, oy, ox), colormap="viridis", opacity=0.8)
    viewer.dims.ndisplay = 3
    w = RenderWidget(viewer)
    qtbot.addWidget(w)
    w.size.setValue(64)
    w.tolerance.setCurrentText("1e-4")
    tf = tf_from_layer(layer, w.sigma.value() / np.linalg.norm(np.subtract(*vol.bounds)), vol)
    first = rs.to_srgb8(rs.render(vol, tf, expected_camera(viewer, w, vol), tolerance=1e-4))
    wait_showing(qtbot, w, first)
    # A camera change: previews or not, the exact frame of the new view follows.
    shown = w.frames_shown
    viewer.camera.set_view_direction((0.3, -0.8, 0.5), up_direction=(-1, 0, 0))
    viewer.camera.zoom *= 1.3
    moved = rs.to_srgb8(rs.render(vol, tf, expected_camera(viewer, w, vol), tolerance=1e-4))
    assert not np.array_equal(moved, first)
    wait_showing(qtbot, w, moved)
    assert w.frames_shown > shown
    # The eye is on the far side of the view direction (z, y, x) from the centre.
    fwd = np.array([0.5, -0.8, 0.3]) / math.sqrt(0.98)
    assert np.dot(np.subtract(w.camera().target, w.camera().eye), fwd) > 0
    # Perspective: the eye at vispy's distance, half the smaller side's extent over tan(fov / 2).
    viewer.camera.perspective = 40
    c = w.camera()
    ch, cw = w.canvas_size()
    extent = min(ch, cw) / viewer.camera.zoom
    assert np.linalg.norm(np.subtract(c.eye, c.target)) == pytest.approx(extent / 2 / math.tan(math.radians(20)))
    assert c.fov_y == pytest.approx(2 * math.degrees(math.atan(math.tan(math.radians(20)) * ch / min(ch, cw))))
    wait_showing(qtbot, w, rs.to_srgb8(rs.render(vol, tf, c, tolerance=1e-4)))
    # The layer's look changes the TF; Save PNG writes the exact frame with its scene.
    layer.contrast_limits = (0.3, 0.9)
    tf = tf_from_layer(layer, w.sigma.value() / np.linalg.norm(np.subtract(*vol.bounds)), vol)
    assert tf.density[0] == pytest.approx(0.3)
    wait_showing(qtbot, w, rs.to_srgb8(rs.render(vol, tf, c, tolerance=1e-4)))
    path = w.save_png(str(tmp_path / "napari.png"))
    saved = open(path, "rb").read()
    scene = json.loads(png_text(saved, "raysplit-scene"))
    assert scene["transfer_function"]["density"][0] == pytest.approx(0.3)
    assert np.array_equal(pixels(saved), pixels(w.last_png))


def test_dock_shows_napari_s_orientation(make_napari_viewer, qtbot):
    # A blob at high x and low y: napari's default axes put x to the right and y down, so the
    # dock shows it top right (raysplit's own frame, right-handed, has it top left).
    from qtpy.QtCore import QBuffer, QIODevice

    from raysplit.napari import RenderWidget, mirrored

    d = np.zeros((40, 40, 40), np.float32)
    d[15:25, 5:12, 28:36] = 1.0
    viewer = make_napari_viewer()
    viewer.add_image(d, colormap="gray")
    viewer.dims.ndisplay = 3
    assert mirrored(viewer.camera)
    w = RenderWidget(viewer)
    qtbot.addWidget(w)
    w.size.setValue(64)
    qtbot.waitUntil(lambda: w.last_state == "exact", timeout=60_000)

    def blob(img):
        ys, xs = np.nonzero(img > img.max() * 0.5)
        return xs.mean() / img.shape[1], ys.mean() / img.shape[0]

    raw = np.asarray(Image.open(io.BytesIO(w.last_png)).convert("L"), dtype=float)
    buf = QBuffer()
    buf.open(QIODevice.OpenModeFlag.WriteOnly)
    w.image.pixmap().toImage().save(buf, "PNG")
    shown = np.asarray(Image.open(io.BytesIO(bytes(buf.data()))).convert("L"), dtype=float)
    (rx, ry), (sx, sy) = blob(raw), blob(shown)
    assert rx < 0.5 and ry < 0.5, (rx, ry)
    assert sx > 0.5 and sy < 0.5, (sx, sy)


def test_dock_leaves_the_background_transparent(make_napari_viewer, qtbot):
    # napari's default contrast limits span the data range, air included: the dock's TF
    # absorbs from the top of the volume's background, and with the box unticked from the
    # lower limit.
    from raysplit.napari import RenderWidget

    rng = np.random.default_rng(3)
    d = rng.uniform(0.0, 0.02, (24, 24, 24)).astype(np.float32)
    d[8:16, 8:16, 8:16] = 1.0
    vol = rs.Volume(d)
    viewer = make_napari_viewer()
    layer = viewer.add_image(d, colormap="gray")
    viewer.dims.ndisplay = 3
    w = RenderWidget(viewer)
    qtbot.addWidget(w)
    w.size.setValue(48)
    w.tolerance.setCurrentText("1e-4")
    sigma = w.sigma.value() / np.linalg.norm(np.subtract(*vol.bounds))
    floor = vol.background()[1]
    assert w.transparent_background.isChecked() and layer.contrast_limits[0] < floor
    clear = tf_from_layer(layer, sigma, vol, floor)
    assert w.tf().density == clear.density and clear.sigma(0.01) == 0.0
    cam = expected_camera(viewer, w, vol)
    img = rs.render(vol, clear, cam, tolerance=1e-4)
    wait_showing(qtbot, w, rs.to_srgb8(img))
    w.transparent_background.setChecked(False)
    fog = tf_from_layer(layer, sigma, vol)
    fogged = rs.render(vol, fog, cam, tolerance=1e-4)
    wait_showing(qtbot, w, rs.to_srgb8(fogged))
    # Rays through air alone: clear with the floor, fogged without.
    air = (img[..., 3] == 0.0) & (fogged[..., 3] > 1e-3)
    assert air.sum() > 50 and img[..., 3].max() > 0.5
