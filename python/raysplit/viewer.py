"""The interactive viewer from Python: ``viewer = rs.view(volume)``.

The viewer is the same local server and page as ``raysplit view``, started on a thread of this
process: previews while the state changes, the exact frame (within ε) at rest, a transfer
function editor over the histogram, Save PNG. In Jupyter the viewer displays itself as the page
in an iframe (the notebook's browser must reach this machine's loopback address: a local
notebook does; for a remote one forward the port or pass ``host=``). ``viewer.tf``,
``viewer.camera`` and ``viewer.scene`` read and set the state; ``viewer.snapshot()`` returns
the exact image of the current state, with or without a page connected.
"""

from __future__ import annotations

import html
import json
from typing import Any

from ._raysplit import Camera, TransferFunction, Volume, _Viewer


class Viewer:
    """A running viewer; see :func:`view`."""

    def __init__(self, core: _Viewer):
        self._core = core

    @property
    def url(self) -> str:
        """The page's address (with the session token)."""
        return self._core.url

    @property
    def scene(self) -> dict[str, Any]:
        """The state as a normalized scene (the scene format's JSON, as a dict)."""
        return json.loads(self._core.scene_json())

    @scene.setter
    def scene(self, value: dict[str, Any]) -> None:
        # The keys given replace the state's; the volume stays.
        patch = {k: v for k, v in value.items() if k != "volume"}
        self._core.update_json(json.dumps(patch))

    @property
    def tf(self) -> TransferFunction:
        """The current transfer function."""
        t = self.scene["transfer_function"]
        return TransferFunction(
            density=t["density"], absorption=t["absorption"], color=t["color"], opacity_scale=t["opacity_scale"]
        )

    @tf.setter
    def tf(self, value: TransferFunction) -> None:
        self._core.set_tf(value)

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
        self._core.set_camera(value)

    def snapshot(self):
        """The exact image of the current state: float32 (H, W, 4) premultiplied linear RGBA,
        as :func:`raysplit.render` returns it for the state's volume, TF, camera and options."""
        return self._core.snapshot()

    def close(self) -> None:
        """Stops the server."""
        self._core.close()

    def __enter__(self) -> Viewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _repr_html_(self) -> str:
        c = self.scene["camera"]
        height = min(900, max(420, int(c["height"]) + 60))
        return (
            f'<iframe src="{html.escape(self.url)}" style="width: 100%; height: {height}px; border: 0" '
            f'title="raysplit viewer"></iframe>'
        )

    def __repr__(self) -> str:
        return f"<raysplit.Viewer {self.url}>"


def view(
    volume: Volume,
    tf: TransferFunction | None = None,
    camera: Camera | None = None,
    *,
    host: str = "127.0.0.1",
    port: int = 0,
    **options: Any,
) -> Viewer:
    """Starts a viewer of ``volume``. ``tf`` defaults to the automatic TF
    (:meth:`TransferFunction.auto`), ``camera`` to the fitted orbit view at 512×512.
    ``options``: ``method``, ``tolerance``, ``step``, ``quadrature``, ``samples``,
    ``shading``, ``background``, ``backend``, ``preview_pixels``. Display it in a notebook,
    or open ``viewer.url`` in a browser."""
    if tf is None:
        tf = TransferFunction.auto(volume)
    if camera is None:
        camera = Camera.orbit(volume)
    return Viewer(_Viewer(volume, tf, camera, host=host, port=port, **options))
