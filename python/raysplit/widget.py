"""The notebook widget of :func:`raysplit.view` (``pip install 'raysplit[notebook]'``).

An anywidget whose front end is the viewer page's own ES module (``viewer.js``, compiled into
the package from the one copy the page is served from). Frames travel over the widget's comm
as binary buffers, like jupyter_rfb's: previews (JPEG, or WebP where the background is
transparent) while the state changes, the exact frame as a lossless PNG at rest. The front end
acknowledges each frame once shown and at most :data:`MAX_IN_FLIGHT` are unacknowledged; a
newer frame replaces one not yet sent, and nothing is sent while the widget is off screen.
Rendering runs on the viewer's scheduler (threads of the compiled core, a newer state
cancelling older work); a daemon thread of this process hands its frames to the comm, so the
kernel stays free for the next cell.
"""

from __future__ import annotations

import io
import json
import threading
from typing import Any

try:
    import anywidget
    import traitlets
except ImportError as e:  # pragma: no cover - exercised where the extra is absent
    raise ImportError(f"the raysplit notebook widget needs anywidget: pip install 'raysplit[notebook]' ({e})") from e

from ._raysplit import _Viewer, _viewer_asset
from .viewer import Viewer

#: Frames sent and not yet acknowledged by the front end, at most.
MAX_IN_FLIGHT = 2
#: JPEG quality of previews (they are replaced by the exact frame at rest).
PREVIEW_QUALITY = 85


def encode_preview(png: bytes) -> tuple[bytes, str]:
    """A preview frame's PNG recompressed (JPEG; WebP when it has alpha) and its MIME type;
    the PNG itself when Pillow is absent."""
    try:
        from PIL import Image
    except ImportError:
        return png, "image/png"
    im = Image.open(io.BytesIO(png))
    out = io.BytesIO()
    if im.mode in ("RGBA", "LA"):
        im.save(out, format="WEBP", quality=PREVIEW_QUALITY)
        return out.getvalue(), "image/webp"
    im.convert("RGB").save(out, format="JPEG", quality=PREVIEW_QUALITY)
    return out.getvalue(), "image/jpeg"


class Widget(Viewer, anywidget.AnyWidget):
    """The viewer as a notebook widget; made by :func:`raysplit.view` in a kernel. State,
    ``snapshot`` and ``save_png`` as :class:`raysplit.Viewer`; ``frames_sent`` counts the
    frames sent to the front end."""

    _esm = _viewer_asset("viewer.js")
    _css = _viewer_asset("viewer.css")
    _markup = traitlets.Unicode(_viewer_asset("viewer.html")).tag(sync=True)
    # The state as scene JSON (the front end reads it when it mounts and follows changes made
    # from Python), the histogram the TF editor draws, whether the widget is on screen.
    _scene = traitlets.Unicode("{}").tag(sync=True)
    _histogram = traitlets.Unicode("{}").tag(sync=True)
    _visible = traitlets.Bool(False).tag(sync=True)

    def __init__(self, core: _Viewer, **kwargs: Any):
        self._core = core
        self._lock = threading.Condition()
        self._unacked: set[int] = set()
        self._pending: tuple | None = None  # the newest frame not yet sent
        self._newest: tuple | None = None  # the newest frame made (resent to a new view)
        self._closing = False
        self.frames_sent = 0
        anywidget.AnyWidget.__init__(self, _scene=core.scene_json(), _histogram=core.histogram_json(), **kwargs)
        self.on_msg(self._on_msg)
        self.observe(self._on_visible, names="_visible")
        self._pump = threading.Thread(target=self._run, name="raysplit-widget-frames", daemon=True)
        self._pump.start()

    # -- Python side of the state ----------------------------------------------------------

    def _changed(self, scene_json: str) -> None:
        self._scene = scene_json

    def close(self) -> None:
        """Stops the viewer's renders and closes the widget."""
        with self._lock:
            self._closing = True
            self._lock.notify_all()
        self._core.close()
        if self._pump is not threading.current_thread():
            self._pump.join(timeout=5)
        anywidget.AnyWidget.close(self)

    def __repr__(self) -> str:
        return "<raysplit.widget.Widget>"

    def _repr_html_(self) -> None:
        return None  # the widget's own view, not the page's iframe

    # -- Messages from the front end ---------------------------------------------------------

    def _on_visible(self, change: dict) -> None:
        with self._lock:
            self._lock.notify_all()

    def _on_msg(self, _widget: Any, content: dict, buffers: list) -> None:
        kind = content.get("type") if isinstance(content, dict) else None
        if kind == "ack":
            with self._lock:
                self._unacked.discard(content.get("id"))
                self._lock.notify_all()
        elif kind == "ready":
            # A new view (or a reload): it has no frame yet; earlier acknowledgements are moot.
            with self._lock:
                self._unacked.clear()
                if self._pending is None:
                    self._pending = self._newest
                self._lock.notify_all()
        elif kind == "put":
            self._put(content.get("seq"), content.get("patch"))
        elif kind == "save":
            threading.Thread(target=self._save, name="raysplit-widget-save", daemon=True).start()

    def _put(self, seq: Any, patch: Any) -> None:
        if not isinstance(patch, dict):
            self.send({"type": "put-done", "seq": seq, "error": "expected a JSON object"})
            return
        patch = {k: v for k, v in patch.items() if k != "volume"}
        try:
            scene_json = self._core.update_json(json.dumps(patch))
        except ValueError as e:
            self.send({"type": "put-done", "seq": seq, "error": str(e)})
            return
        # The answer first: the front end then knows the trait change that follows is its own.
        self.send({"type": "put-done", "seq": seq, "scene": json.loads(scene_json)})
        self._scene = scene_json

    def _save(self) -> None:
        try:
            png = self._core.save_png()
        except (ValueError, RuntimeError, OSError) as e:
            self.send({"type": "saved", "error": str(e)})
            return
        self.send({"type": "saved"}, buffers=[png])

    # -- Frames to the front end -------------------------------------------------------------

    def _run(self) -> None:
        seen = 0
        while True:
            with self._lock:
                if self._closing:
                    return
                ready = self._pending is not None and self._visible and len(self._unacked) < MAX_IN_FLIGHT
                if self._pending is not None and not ready:
                    # Wait for an acknowledgement or the widget to show (and poll for newer frames).
                    self._lock.wait(0.05)
                    ready = None
            if ready:
                self._send_pending()
                continue
            frame = self._core.next_frame(seen, 0.0 if ready is None else 0.5)
            if frame is None:
                if self._core_closed():
                    return
                continue
            seen = frame[0]
            with self._lock:
                self._pending = self._newest = frame

    def _core_closed(self) -> bool:
        with self._lock:
            return self._closing

    def _send_pending(self) -> None:
        with self._lock:
            frame = self._pending
            self._pending = None
            if frame is None:
                return
            self.frames_sent += 1
            n = self.frames_sent
            self._unacked.add(n)
        _, exact, png, status = frame
        if not png:  # a render that failed: its status says why
            self.send({"type": "frame", "id": n, "state": "exact", "status": status})
            return
        data, mime = (png, "image/png") if exact else encode_preview(png)
        msg = {"type": "frame", "id": n, "state": "exact" if exact else "preview", "mime": mime, "status": status}
        self.send(msg, buffers=[data])
