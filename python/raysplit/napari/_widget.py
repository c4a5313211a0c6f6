"""The napari dock widget: the selected Image layer's current 3D view rendered by raysplit.

The state lives in a raysplit viewer core without a page (the scheduler ``raysplit view`` uses):
every camera or layer change replaces its state, it renders a preview and then the exact
frame of the newest state on its own threads (a newer state cancels older work), and a worker
thread here hands the frames to the Qt thread. Save PNG writes the exact frame with its scene.
The TF follows the layer's colormap, contrast limits and opacity, or raysplit's own editor
(``_tf_editor``), which starts from the layer's.
"""

from __future__ import annotations

import json
import threading

from qtpy.QtCore import QObject, Qt, Signal
from qtpy.QtGui import QImage, QPixmap
from qtpy.QtWidgets import (
    QCheckBox,
    QComboBox,
    QDoubleSpinBox,
    QFileDialog,
    QFormLayout,
    QLabel,
    QPushButton,
    QSpinBox,
    QVBoxLayout,
    QWidget,
)

from ._convert import SIGMA_DIAGONALS, camera_from_napari, diagonal, mirrored, tf_from_layer, volume_from_layer
from ._tf_editor import TfEditor

METHODS = ("split", "reference", "stepping")
TOLERANCES = ("1e-1", "1e-2", "1e-3", "1e-4", "1e-5")
#: Where the TF comes from: the layer's look, or raysplit's editor.
TF_SOURCES = ("layer colormap", "editor")


class _Frames(QObject):
    arrived = Signal(object)


class RenderWidget(QWidget):
    """Renders the selected Image layer of ``napari_viewer`` as napari's camera sees it.
    ``frames_shown``, ``last_state`` (``preview``/``exact``) and ``last_png`` tell what it
    shows; :meth:`camera` and :meth:`tf` what it renders."""

    def __init__(self, napari_viewer, parent=None):
        super().__init__(parent)
        self.viewer = napari_viewer
        self._core = None
        self._layer = None
        self._volume = None
        self._background = None
        self._pump = None
        self._sent_camera = self._sent_tf = None
        self._stop = threading.Event()
        self.frames_shown = 0
        self.last_state = ""
        self.last_png = b""
        self._frames = _Frames()
        self._frames.arrived.connect(self._show)

        self.image = QLabel("select a 3D Image layer")
        self.image.setAlignment(Qt.AlignmentFlag.AlignCenter)
        self.image.setMinimumSize(128, 128)
        self.status = QLabel("")
        self.status.setWordWrap(True)
        self.method = QComboBox()
        self.method.addItems(METHODS)
        self.tolerance = QComboBox()
        self.tolerance.addItems(TOLERANCES)
        self.tolerance.setCurrentText("1e-3")
        self.size = QSpinBox()
        self.size.setRange(16, 2048)
        self.size.setValue(512)
        self.size.setToolTip("image height in pixels (the width follows napari's canvas)")
        self.sigma = QDoubleSpinBox()
        self.sigma.setRange(0.0, 1e6)
        self.sigma.setDecimals(2)
        self.sigma.setValue(SIGMA_DIAGONALS)
        self.sigma.setToolTip("optical depth across the volume's diagonal at the upper contrast limit")
        self.transparent_background = QCheckBox("background transparent")
        self.transparent_background.setChecked(True)
        self.transparent_background.setToolTip(
            "values up to the top of the volume's background (a CT's air, the zero around an MRI) absorb nothing"
        )
        self.tf_source = QComboBox()
        self.tf_source.addItems(TF_SOURCES)
        self.tf_source.setToolTip("the layer's colormap, contrast limits and opacity, or raysplit's TF editor")
        self.editor = TfEditor()
        self.editor.setVisible(False)
        self.save = QPushButton("Save PNG")
        self.save.setToolTip("the exact frame, with its scene in the PNG")
        form = QFormLayout()
        form.addRow("method", self.method)
        form.addRow("ε (per channel)", self.tolerance)
        form.addRow("height (px)", self.size)
        form.addRow("σ (depth / diagonal)", self.sigma)
        form.addRow("", self.transparent_background)
        form.addRow("transfer function", self.tf_source)
        box = QVBoxLayout(self)
        box.addWidget(self.image, 1)
        box.addWidget(self.status)
        box.addLayout(form)
        box.addWidget(self.editor)
        box.addWidget(self.save)

        self.method.currentTextChanged.connect(self._render_changed)
        self.tolerance.currentTextChanged.connect(self._render_changed)
        self.size.valueChanged.connect(self._camera_changed)
        self.sigma.valueChanged.connect(self._tf_changed)
        self.transparent_background.toggled.connect(self._tf_changed)
        self.tf_source.currentTextChanged.connect(self._tf_source_changed)
        self.editor.changed.connect(self._tf_changed)
        self.save.clicked.connect(self._save_clicked)
        napari_viewer.scene.camera.events.connect(self._camera_changed)
        napari_viewer.layers.selection.events.active.connect(self._select)
        napari_viewer.layers.events.inserted.connect(self._select)
        napari_viewer.layers.events.removed.connect(self._select)
        self._select()

    # -- What is rendered --------------------------------------------------------------------

    def canvas_size(self) -> tuple[int, int]:
        """napari's canvas (height, width) in pixels."""
        size = getattr(self.viewer, "_canvas_size", None)
        if size is None or min(size) <= 0:
            return (512, 512)
        return (int(size[0]), int(size[1]))

    def camera(self):
        """The :class:`raysplit.Camera` of napari's current view (see ``camera_from_napari``)."""
        ch, cw = self.canvas_size()
        height = self.size.value()
        width = max(1, round(height * cw / ch))
        return camera_from_napari(self.viewer.scene.camera, (ch, cw), width, height, self._volume)

    def tf(self):
        """The TF rendered: the editor's (``tf_source`` "editor"), else :meth:`layer_tf`."""
        if self.tf_source.currentText() == "editor":
            return self.editor.tf()
        return self.layer_tf()

    def layer_tf(self):
        """The TF of the layer's colormap, contrast limits and opacity (see ``tf_from_layer``),
        transparent up to the top of the volume's background while that box is ticked."""
        floor = self._background[1] if self._background and self.transparent_background.isChecked() else None
        return tf_from_layer(self._layer, self.sigma.value() / diagonal(self._volume), self._volume, floor)

    def _start_editor(self):
        """The editor from the layer's TF, over the volume's values."""
        self.editor.set_tf(self.layer_tf(), self._volume.value_range, self._volume.data)

    def _tf_source_changed(self, source):
        editing = source == "editor"
        # The layer's controls of the TF mean nothing to the editor's.
        self.sigma.setEnabled(not editing)
        self.transparent_background.setEnabled(not editing)
        self.editor.setVisible(editing)
        if editing and self._volume is not None:
            self._start_editor()
        self._tf_changed()

    def _image_layer(self):
        from napari.layers import Image

        active = self.viewer.layers.selection.active
        if isinstance(active, Image) and active.ndim == 3 and not active.rgb:
            return active
        for layer in reversed(self.viewer.layers):
            if isinstance(layer, Image) and layer.ndim == 3 and not layer.rgb:
                return layer
        return None

    def _select(self, *_):
        layer = self._image_layer()
        if layer is self._layer and self._core is not None:
            return
        self._close_core()
        if self._layer is not None:
            for name in ("colormap", "contrast_limits", "opacity"):
                getattr(self._layer.events, name).disconnect(self._tf_changed)
        self._layer = layer
        if layer is None:
            self.image.setText("select a 3D Image layer")
            return
        for name in ("colormap", "contrast_limits", "opacity"):
            getattr(layer.events, name).connect(self._tf_changed)
        from .._raysplit import _Viewer

        try:
            self._volume = volume_from_layer(layer)
            self._background = self._volume.background()
            if self.tf_source.currentText() == "editor":
                self._start_editor()
            self._core = _Viewer(
                self._volume,
                self.tf(),
                self.camera(),
                method=self.method.currentText(),
                tolerance=float(self.tolerance.currentText()),
                serve=False,
            )
        except ValueError as e:
            self._core = None
            self.status.setText(f"error: {e}")
            return
        self._sent_camera = self._sent_tf = None
        self._stop = threading.Event()
        self._pump = threading.Thread(target=self._run, args=(self._core, self._stop), daemon=True)
        self._pump.start()

    def _update(self, what, fn):
        if self._core is None:
            return
        try:
            fn()
        except ValueError as e:
            self.status.setText(f"{what}: {e}")

    def _camera_changed(self, *_):
        # napari re-emits camera events with nothing changed (its canvas syncs the model); a
        # new state would cancel the exact frame in progress, so only a new view is sent.
        def apply():
            cam = self.camera()
            key = (cam.eye, cam.target, cam.up, cam.fov_y, cam.view_height, cam.width, cam.height)
            if key != self._sent_camera:
                self._core.set_camera(cam)
                self._sent_camera = key

        self._update("camera", apply)

    def _tf_changed(self, *_):
        def apply():
            tf = self.tf()
            key = (tuple(tf.density), tuple(tf.absorption), tuple(map(tuple, tf.color)))
            if key != self._sent_tf:
                self._core.set_tf(tf)
                self._sent_tf = key

        self._update("transfer function", apply)

    def _render_changed(self, *_):
        def apply():
            render = json.loads(self._core.scene_json())["render"]
            render.update(method=self.method.currentText(), tolerance=float(self.tolerance.currentText()))
            self._core.update_json(json.dumps({"render": render}))

        self._update("render", apply)

    # -- Frames --------------------------------------------------------------------------------

    def _run(self, core, stop):
        seen = 0
        while not stop.is_set():
            frame = core.next_frame(seen, 0.25)
            if frame is None:
                continue
            seen = frame[0]
            self._frames.arrived.emit(frame)

    def _show(self, frame):
        _, exact, png, status = frame
        self.status.setText(status)
        if not png:
            return
        image = QImage.fromData(png, "PNG")
        if mirrored(self.viewer.scene.camera):
            # napari's default axes are left-handed in (x, y, z): show its view, not the mirror.
            image = image.mirrored(True, False)
        shown = QPixmap.fromImage(image).scaled(
            self.image.size(), Qt.AspectRatioMode.KeepAspectRatio, Qt.TransformationMode.SmoothTransformation
        )
        self.image.setPixmap(shown)
        self.frames_shown += 1
        self.last_state = "exact" if exact else "preview"
        self.last_png = bytes(png)

    def _save_clicked(self, _checked=False):
        self.save_png()  # not connected directly: `clicked` passes a bool, not a path

    def save_png(self, path: str | None = None) -> str | None:
        """Writes the exact frame of the current view with its scene (``raysplit-scene`` text
        chunk; never a preview) to ``path`` (asked for when None); returns the path."""
        if self._core is None:
            self.status.setText("Save PNG: no 3D Image layer to render")
            return None
        if path is None:
            path, _ = QFileDialog.getSaveFileName(self, "Save the exact frame", "raysplit.png", "PNG (*.png)")
            if not path:
                return None
        png = self._core.save_png()
        with open(path, "wb") as f:
            f.write(png)
        self.status.setText(f"saved {path}")
        return path

    def _close_core(self):
        self._stop.set()
        if self._core is not None:
            self._core.close()
        if self._pump is not None:
            self._pump.join(timeout=5)
        self._core = None
        self._pump = None

    def closeEvent(self, event):
        self._close_core()
        super().closeEvent(event)
