"""The notebook widget's protocol in plain Python (no browser, no kernel): frames as binary
messages (compressed previews, a lossless exact frame equal to rs.render at the viewer's ε),
at most two unacknowledged, nothing while off screen, patches from the front end, assignments
from Python, Save PNG. The front end itself is tested in a real JupyterLab (test_notebook.py)."""

import io
import json
import sys
import threading
import time

import numpy as np
import pytest

import raysplit as rs

from .test_viewer import png_text

pytest.importorskip("anywidget", reason="the notebook widget needs anywidget: pip install 'raysplit[notebook]'")
Image = pytest.importorskip("PIL.Image", reason="the widget's previews need Pillow")


class FrontEnd:
    """Records what the widget sends; acknowledges on request, like the ESM front end."""

    def __init__(self, widget):
        self.widget = widget
        self.lock = threading.Lock()
        self.messages = []
        self.acked = set()
        widget.send = self.record

    def record(self, content, buffers=None):
        with self.lock:
            self.messages.append((content, [bytes(b) for b in buffers or []]))

    def frames(self):
        with self.lock:
            return [(c, b) for c, b in self.messages if c["type"] == "frame"]

    def in_flight(self):
        return [c["id"] for c, _ in self.frames() if c["id"] not in self.acked]

    def ack(self, n):
        self.acked.add(n)
        self.widget._on_msg(self.widget, {"type": "ack", "id": n}, [])

    def ack_all(self):
        for n in self.in_flight():
            self.ack(n)

    def show(self, visible=True):
        # What the comm does with the front end's state update.
        self.widget.set_state({"_visible": visible})

    def put(self, seq, patch):
        self.widget._on_msg(self.widget, {"type": "put", "seq": seq, "patch": patch}, [])
        with self.lock:
            done = [c for c, _ in self.messages if c["type"] == "put-done" and c["seq"] == seq]
        assert done, f"no answer to put {seq}"
        return done[-1]

    def wait(self, cond, timeout=60, what="a frame"):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            r = cond()
            if r:
                return r
            time.sleep(0.01)
        pytest.fail(f"timed out waiting for {what}")

    def wait_exact(self, after=0, acking=True):
        def last_exact():
            if acking:
                self.ack_all()
            f = self.frames()
            return f[-1] if f and f[-1][0]["state"] == "exact" and f[-1][0]["id"] > after else None

        return self.wait(last_exact, what="the exact frame")


def pixels(data):
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


@pytest.fixture
def widget():
    vol = rs.marschner_lobb(33)
    cam = rs.Camera.orbit(vol, yaw=40, width=96, height=80)
    w = rs.view(vol, camera=cam, tolerance=1e-4, widget=True, preview_pixels=48 * 40)
    yield vol, cam, w, FrontEnd(w)
    w.close()


def test_exact_frame_is_the_lossless_render_at_the_viewers_tolerance(widget):
    vol, cam, w, fe = widget
    assert isinstance(w, rs.Viewer) and w.url is None
    fe.show()
    msg, (data,) = fe.wait_exact()
    assert msg["mime"] == "image/png" and data[:8] == b"\x89PNG\r\n\x1a\n"
    want = rs.to_srgb8(rs.render(vol, rs.TransferFunction.auto(vol), cam, tolerance=1e-4))
    assert np.array_equal(pixels(data), want)
    assert "exact" in msg["status"] and "96×80" in msg["status"]


def test_nothing_is_sent_while_off_screen(widget):
    _vol, _cam, w, fe = widget
    time.sleep(1.0)  # the first exact frame is made meanwhile
    assert fe.frames() == []
    fe.show()
    fe.wait_exact()
    fe.show(False)
    n = len(fe.frames())
    fe.put(1, {"camera": json.loads(json.dumps(w.scene["camera"])) | {"eye": [3.0, 0.5, 0.2]}})
    time.sleep(1.0)
    assert len(fe.frames()) == n
    # Back on screen: the newest frame comes (the exact one of the new state), not the backlog.
    fe.show()
    msg, _ = fe.wait_exact(after=n)
    assert len(fe.frames()) == n + 1 and msg["state"] == "exact"


def test_drag_previews_then_exact_never_more_than_two_in_flight(widget):
    vol, _cam, w, fe = widget
    fe.show()
    fe.wait_exact()
    camera = w.scene["camera"]
    most = 0
    for i in range(40):
        camera = camera | {"eye": [3 * np.cos(i / 10), 3 * np.sin(i / 10), 0.4]}
        assert "error" not in fe.put(i, {"camera": camera})
        most = max(most, len(fe.in_flight()))
        time.sleep(0.01)
    # Nothing acknowledged: the widget stopped at two.
    time.sleep(0.5)
    assert 1 <= len(fe.in_flight()) <= 2 and most <= 2
    sent = len(fe.frames())
    time.sleep(0.3)
    assert len(fe.frames()) == sent
    # Acknowledged: the newest frame follows (older ones were replaced), finally the exact one.
    _msg, (data,) = fe.wait_exact(after=0)
    kinds = [c["state"] for c, _ in fe.frames()]
    assert "preview" in kinds and kinds[-1] == "exact"
    previews = [(c, b) for c, b in fe.frames() if c["state"] == "preview"]
    assert all(c["mime"] == "image/jpeg" and b[0][:2] == b"\xff\xd8" for c, b in previews)
    # The preview is smaller than the frame; the exact frame is the final camera's render.
    assert pixels(previews[0][1][0]).shape[:2] == (40, 48)
    assert w.camera.eye == pytest.approx(camera["eye"])
    final = rs.Camera(
        eye=camera["eye"], target=camera["target"], up=camera["up"], fov_y=camera["fov_y"], width=96, height=80
    )
    want = rs.to_srgb8(rs.render(vol, rs.TransferFunction.auto(vol), final, tolerance=1e-4))
    assert np.array_equal(pixels(data), want)


def test_python_assignments_redraw_and_bad_patches_name_the_field(widget):
    vol, _cam, w, fe = widget
    fe.show()
    fe.wait_exact()
    before = w.scene
    answer = fe.put(1, {"render": {"tolerance": -1}})
    assert "tolerance" in answer["error"] and w.scene == before
    assert "rendr" in fe.put(2, {"rendr": {}})["error"]
    # From Python: the trait the front end follows changes, and frames of the new state come.
    n = len(fe.frames())
    w.camera = rs.Camera.orbit(vol, yaw=200, width=64, height=48)
    assert json.loads(w._scene)["camera"]["width"] == 64
    _msg, (data,) = fe.wait_exact(after=n)
    want = rs.to_srgb8(rs.render(vol, w.tf, rs.Camera.orbit(vol, yaw=200, width=64, height=48), tolerance=1e-4))
    assert np.array_equal(pixels(data), want)
    assert np.abs(w.snapshot() - rs.render(vol, w.tf, w.camera, tolerance=1e-4)).max() == 0


def test_save_png_is_the_exact_frame_with_its_scene(widget):
    _vol, _cam, w, fe = widget
    fe.show()
    _, (exact,) = fe.wait_exact()
    w._on_msg(w, {"type": "save"}, [])
    saved = fe.wait(lambda: [b for c, b in fe.messages if c["type"] == "saved"], what="the saved PNG")[0][0]
    scene = json.loads(png_text(saved, "raysplit-scene"))
    assert scene["camera"]["width"] == 96 and scene["render"]["tolerance"] == 1e-4
    assert np.array_equal(pixels(saved), pixels(exact))


def test_a_new_view_gets_the_current_frame(widget):
    _vol, _cam, w, fe = widget
    fe.show()
    fe.wait_exact()
    n = len(fe.frames())
    w._on_msg(w, {"type": "ready"}, [])
    msg, _ = fe.wait(lambda: fe.frames()[n:] and fe.frames()[-1], what="the resent frame")
    assert msg["state"] == "exact"


def test_without_anywidget_the_error_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "anywidget", None)
    monkeypatch.delitem(sys.modules, "raysplit.widget", raising=False)
    with pytest.raises(ImportError, match=r"raysplit\[notebook\]"):
        rs.view(rs.marschner_lobb(9), widget=True)
    # Outside a kernel the viewer is the served page, anywidget or not.
    with rs.view(rs.marschner_lobb(9)) as v:
        assert v.url.startswith("http://127.0.0.1:")
