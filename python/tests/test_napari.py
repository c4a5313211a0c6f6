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
    cam = viewer.scene.camera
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
    viewer.scene.camera.set_view_direction((0.3, -0.8, 0.5), up_direction=(-1, 0, 0))
    viewer.scene.camera.zoom *= 1.3
    moved = rs.to_srgb8(rs.render(vol, tf, expected_camera(viewer, w, vol), tolerance=1e-4))
    assert not np.array_equal(moved, first)
    wait_showing(qtbot, w, moved)
    assert w.frames_shown > shown
    # The eye is on the far side of the view direction (z, y, x) from the centre.
    fwd = np.array([0.5, -0.8, 0.3]) / math.sqrt(0.98)
    assert np.dot(np.subtract(w.camera().target, w.camera().eye), fwd) > 0
    # Perspective: the eye at vispy's distance, half the smaller side's extent over tan(fov / 2).
    viewer.scene.camera.perspective = 40
    c = w.camera()
    ch, cw = w.canvas_size()
    extent = min(ch, cw) / viewer.scene.camera.zoom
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
    assert mirrored(viewer.scene.camera)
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


def test_tf_editor_edits_what_the_dock_renders(make_napari_viewer, qtbot, tmp_path):
    # raysplit's TF editor in the dock: it starts from the layer's TF; a drag moves a point
    # (value across, absorption up, on linear axes over the plot), a double-click adds one
    # with the colour the TF has there, a right-click removes it; the exact frame follows.
    from qtpy.QtCore import QEvent, QPoint, QPointF, Qt
    from qtpy.QtGui import QMouseEvent
    from qtpy.QtWidgets import QApplication

    from raysplit.napari import RenderWidget
    from raysplit.napari._tf_editor import HEADROOM, MARGIN

    vol = rs.marschner_lobb(33)
    viewer = make_napari_viewer()
    sx, sy, sz = vol.spacing
    ox, oy, oz = vol.origin
    layer = viewer.add_image(
        np.asarray(vol.data), scale=(sz, sy, sx), translate=(oz, oy, ox), colormap="viridis", contrast_limits=(0.2, 1.0)
    )
    viewer.dims.ndisplay = 3
    w = RenderWidget(viewer)
    qtbot.addWidget(w)
    w.size.setValue(48)
    w.tolerance.setCurrentText("1e-4")
    start = w.layer_tf()
    w.tf_source.setCurrentText("editor")
    ed = w.editor
    assert ed.isVisibleTo(w) and not w.sigma.isEnabled()
    assert w.tf().density == start.density and w.tf().absorption == start.absorption
    ed.resize(400, 160)
    width, height = ed.width() - 2 * MARGIN, ed.height() - 2 * MARGIN
    lo, hi = vol.value_range
    a_max = max(start.absorption) * HEADROOM
    d, a, c = list(start.density), list(start.absorption), [list(x) for x in start.color]
    assert len(d) >= 3
    # The interior point of most absorption, dragged right by a third of the gap to the next
    # point and up by 10 px.
    i = max(range(1, len(d) - 1), key=lambda k: a[k])
    px = lambda v: MARGIN + (v - lo) / (hi - lo) * width  # noqa: E731
    py = lambda s: MARGIN + height - s / a_max * height  # noqa: E731
    x0, y0 = round(px(d[i])), round(py(a[i]))
    x1, y1 = x0 + max(1, round((px(d[i + 1]) - px(d[i])) / 3)), y0 - 10
    qtbot.mousePress(ed, Qt.MouseButton.LeftButton, pos=QPoint(x0, y0))
    # Qt 5's QTest.mouseMove sends no event with a button held: a move event by hand.
    move = QMouseEvent(
        QEvent.Type.MouseMove, QPointF(x1, y1), Qt.MouseButton.NoButton, Qt.MouseButton.LeftButton,
        Qt.KeyboardModifier.NoModifier,
    )  # fmt: skip
    QApplication.sendEvent(ed, move)
    qtbot.mouseRelease(ed, Qt.MouseButton.LeftButton, pos=QPoint(x1, y1))
    d[i] = lo + (x1 - MARGIN) / width * (hi - lo)
    a[i] = (MARGIN + height - y1) / height * a_max
    got = w.tf()
    np.testing.assert_allclose(got.density, d, rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.absorption, a, rtol=0, atol=1e-12)
    edited = rs.TransferFunction(density=d, absorption=a, color=c)
    cam = expected_camera(viewer, w, vol)
    moved = rs.to_srgb8(rs.render(vol, edited, cam, tolerance=1e-4))
    assert not np.array_equal(moved, rs.to_srgb8(rs.render(vol, start, cam, tolerance=1e-4)))
    wait_showing(qtbot, w, moved)
    # A double-click where no point is adds one, coloured as the TF is there.
    x2 = next(x for x in range(MARGIN, MARGIN + width) if all(abs(x - px(v)) > 20 for v in d))
    y2 = MARGIN + height // 2
    qtbot.mouseDClick(ed, Qt.MouseButton.LeftButton, pos=QPoint(x2, y2))
    got = w.tf()
    assert len(got.density) == len(d) + 1
    v2 = lo + (x2 - MARGIN) / width * (hi - lo)
    k = got.density.index(min(got.density, key=lambda x: abs(x - v2)))
    assert got.density[k] == pytest.approx(v2) and got.absorption[k] == pytest.approx(
        a_max * (height - height // 2) / height
    )
    np.testing.assert_allclose(got.color[k], [np.interp(v2, d, [x[ch] for x in c]) for ch in range(3)])
    # A right-click on it removes it; the points left are the edited ones.
    qtbot.mouseClick(ed, Qt.MouseButton.RightButton, pos=QPoint(x2, y2))
    assert w.tf().density == got.density[:k] + got.density[k + 1 :]
    wait_showing(qtbot, w, moved)
    path = w.save_png(str(tmp_path / "edited.png"))
    scene = json.loads(png_text(open(path, "rb").read(), "raysplit-scene"))
    np.testing.assert_allclose(scene["transfer_function"]["density"], d)
    # Back to the layer's look: the layer's TF again, its controls enabled.
    w.tf_source.setCurrentText("layer colormap")
    assert w.sigma.isEnabled() and not ed.isVisibleTo(w)
    assert w.tf().density == start.density
    layer.contrast_limits = (0.3, 1.0)
    assert w.tf().density[0] == pytest.approx(0.3)
