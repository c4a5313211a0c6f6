"""The interactive viewer from Python: ``viewer = rs.view(volume)``.

The viewer holds a state (a scene) and renders previews while it changes and the exact frame
(within ε) at rest, with the transfer function editor and controls of ``raysplit view``'s page.
In a Jupyter kernel with the ``raysplit[notebook]`` extra installed it is a widget
(:class:`raysplit.widget.Widget`) whose frames travel over the kernel's own connection, so it
works wherever widgets do; elsewhere it serves that page from a thread of this process
(``viewer.url``). ``viewer.tf``, ``viewer.camera`` and ``viewer.scene`` read and set the state;
``viewer.snapshot()`` returns the exact image of the current state, with or without a front end.
"""

from __future__ import annotations

import html
import json
from typing import Any

from ._raysplit import Camera, TransferFunction, Volume, _Viewer

NOTEBOOK_HINT = "pip install 'raysplit[notebook]'"


class Viewer:
    """A running viewer; see :func:`view`."""

    def __init__(self, core: _Viewer):
        self._core = core

    def _changed(self, scene_json: str) -> None:
        """The state changed from Python (the widget redraws its front end)."""

    @property
    def url(self) -> str | None:
        """The page's address (with the session token); None when no page is served."""
        return self._core.url

    @property
    def scene(self) -> dict[str, Any]:
        """The state as a normalized scene (the scene format's JSON, as a dict)."""
        return json.loads(self._core.scene_json())

    @scene.setter
    def scene(self, value: dict[str, Any]) -> None:
        # The keys given replace the state's; the volume stays.
        patch = {k: v for k, v in value.items() if k != "volume"}
        self._changed(self._core.update_json(json.dumps(patch)))

    @property
    def tf(self) -> TransferFunction:
        """The current transfer function."""
        t = self.scene["transfer_function"]
        return TransferFunction(
            density=t["density"], absorption=t["absorption"], color=t["color"], opacity_scale=t["opacity_scale"]
        )

    @tf.setter
    def tf(self, value: TransferFunction) -> None:
        self._changed(self._core.set_tf(value))

    @property
    def camera(self) -> Camera:
        """The current camera."""
        c = self.scene["camera"]
        size = {"width": c["width"], "height": c["height"]}
        if "view_height" in c:
            return Camera.orthographic(
                eye=c["eye"], target=c["target"], up=c["up"], view_height=c["view_height"], **size
            )
        return Camera(eye=c["eye"], target=c["target"], up=c["up"], fov_y=c["fov_y"], **size)

    @camera.setter
    def camera(self, value: Camera) -> None:
        self._changed(self._core.set_camera(value))

    def snapshot(self):
        """The exact image of the current state: float32 (H, W, 4) premultiplied linear RGBA,
        as :func:`raysplit.render` returns it for the state's volume, TF, camera and options."""
        return self._core.snapshot()

    def save_png(self, path: str | None = None) -> bytes:
        """The exact frame of the current state as the PNG Save PNG gives (the scene in its
        ``raysplit-scene`` text chunk; never a preview); written to ``path`` when given."""
        png = self._core.save_png()
        if path is not None:
            with open(path, "wb") as f:
                f.write(png)
        return png

    def close(self) -> None:
        """Stops the viewer (its renders and its page, if served)."""
        self._core.close()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _repr_html_(self) -> str:
        # Without the widget: the page in an iframe, which only a browser that reaches this
        # machine's address shows.
        if self.url is None:
            return f"<p>raysplit viewer: no page served; for the notebook widget, {html.escape(NOTEBOOK_HINT)}</p>"
        c = self.scene["camera"]
        height = min(900, max(420, int(c["height"]) + 60))
        return (
            f'<iframe src="{html.escape(self.url)}" style="width: 100%; height: {height}px; border: 0" '
            f'title="raysplit viewer"></iframe>'
            f'<p style="font-size: small">blank? the widget needs {html.escape(NOTEBOOK_HINT)}</p>'
        )

    def __repr__(self) -> str:
        return f"<raysplit.Viewer {self.url}>"


def _in_kernel() -> bool:
    """Whether this is a Jupyter kernel (where a widget can be displayed)."""
    import sys

    ipython = sys.modules.get("IPython")
    if ipython is None:
        return False
    shell = ipython.get_ipython()
    return shell is not None and getattr(shell, "kernel", None) is not None


def view(
    volume: Volume,
    tf: TransferFunction | None = None,
    camera: Camera | None = None,
    *,
    widget: bool | None = None,
    serve: bool | None = None,
    host: str = "127.0.0.1",
    port: int = 0,
    **options: Any,
) -> Viewer:
    """Starts a viewer of ``volume``. ``tf`` defaults to the automatic TF
    (:meth:`TransferFunction.auto`), ``camera`` to the fitted orbit view at 512×512.
    ``options``: ``method``, ``tolerance``, ``step``, ``quadrature``, ``samples``,
    ``shading``, ``background``, ``backend``, ``preview_pixels``.

    ``widget``: a notebook widget (:class:`raysplit.widget.Widget`; default: in a Jupyter kernel
    when the ``raysplit[notebook]`` extra is installed). ``serve``: also serve the page at
    ``viewer.url`` on ``host:port`` (default: when not a widget). Display the viewer in a
    notebook, or open ``viewer.url`` in a browser."""
    if widget is None:
        widget = _in_kernel() and _has_anywidget()
    if serve is None:
        serve = not widget
    if tf is None:
        tf = TransferFunction.auto(volume)
    if camera is None:
        camera = Camera.orbit(volume)
    if widget:
        from .widget import Widget  # ImportError naming the extra when anywidget is absent

        return Widget(_Viewer(volume, tf, camera, host=host, port=port, serve=serve, **options))
    return Viewer(_Viewer(volume, tf, camera, host=host, port=port, serve=serve, **options))


def _has_anywidget() -> bool:
    import importlib.util

    return importlib.util.find_spec("anywidget") is not None
