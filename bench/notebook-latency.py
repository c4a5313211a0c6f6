#!/usr/bin/env python3
"""Latency harness of the notebook widget and the napari dock widget (not a test), on the
default scene (Marschner–Lobb 128³, three peaks, orbit yaw 30 pitch 25, 512×512, split ε 1e-3):

- first frame: the cell runs (Shift+Enter) / the dock widget is made, until the first frame is
  shown, and until the first exact frame;
- previews per second while dragging: frames shown during a 3 s drag (mouse moves at 60 Hz in
  JupyterLab; camera changes at 60 Hz in napari);
- exact after mouse-up: the drag ends, until the exact frame of the last state is shown.

    bench/notebook-latency.py jupyterlab     # JupyterLab 4 in headless Chromium (Playwright)
    bench/notebook-latency.py notebook7      # the same in Notebook 7
    xvfb-run -a env QT_QPA_PLATFORM=offscreen bench/notebook-latency.py napari [--hidden] [--limits=LO,HI]
        [--scan=FILE] [--fog] [--tf=scene] [--camera=scene]

``--scan`` renders a volume file (e.g. the CT head) in napari instead of Marschner–Lobb, in gray
at napari's default contrast limits unless ``--limits``; ``--fog`` unticks the dock's
"background transparent"; ``--tf=scene`` renders the default scene's TF (its three peaks) through
the dock's TF editor instead of the layer's colormap (the dock starts with the layer's TF and
switches at once, so the first frame may wait for that state to give way); ``--camera=scene``
sets napari's camera to the default scene's (perspective orbit, yaw 30 pitch 25, 45°) instead of
napari's own orthographic view, the drag then turning about it.

Prints one JSON object per run.
"""

import json
import math
import os
import pathlib
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request

CHROMIUM = "/usr/bin/chromium"
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
         "--disable-sync", "--disable-quic"]  # fmt: skip
SCENE = """import raysplit as rs
vol = rs.marschner_lobb(128)
tf = rs.TransferFunction.peaks([0.25, 0.5, 0.75], 0.05, 40.0, [[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]])
cam = rs.Camera.orbit(vol, yaw=30, pitch=25, width=512, height=512)
"""
DRAG_S = 3.0


def jupyterlab(app="jupyterlab"):
    """The widget in JupyterLab (``app`` "jupyterlab") or Notebook 7 ("notebook")."""
    from playwright.sync_api import sync_playwright

    work = pathlib.Path(tempfile.mkdtemp())
    root, home = work / "root", work / "home"
    root.mkdir()
    cells = [
        SCENE + "rs.render(vol, tf, cam).shape  # warms the thread pool",
        "viewer = rs.view(vol, tf, cam)\nviewer",
        "viewer2 = rs.view(vol, tf, cam)\nviewer2",
    ]
    nb = {"cells": [{"cell_type": "code", "metadata": {}, "execution_count": None, "outputs": [], "source": c} for c in cells],
          "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}},
          "nbformat": 4, "nbformat_minor": 5}  # fmt: skip
    (root / "bench.ipynb").write_text(json.dumps(nb))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ)
    for var in ("JUPYTER_CONFIG_DIR", "JUPYTER_RUNTIME_DIR", "JUPYTERLAB_SETTINGS_DIR", "JUPYTERLAB_WORKSPACES_DIR"):
        env[var] = str(home / var.lower())
    args = [sys.executable, "-m", app, "--no-browser", "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={port}",
            "--IdentityProvider.token=bench", f"--ServerApp.root_dir={root}"]  # fmt: skip
    if os.geteuid() == 0:
        args.append("--allow-root")
    lab = subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    base = f"http://127.0.0.1:{port}"
    for _ in range(400):
        try:
            urllib.request.urlopen(f"{base}/api/status?token=bench", timeout=5)
            break
        except OSError:
            time.sleep(0.3)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
            pg = browser.new_page(viewport={"width": 1400, "height": 1000})
            page = "lab/tree" if app == "jupyterlab" else "notebooks"
            pg.goto(f"{base}/{page}/bench.ipynb?token=bench", timeout=120_000)
            pg.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle']", timeout=120_000)

            def run(i, shows):
                cell = pg.locator(".jp-Notebook .jp-Cell").nth(i)
                for _ in range(6):
                    cell.locator(".jp-InputArea-editor").click()
                    pg.evaluate("() => { window.t0 = performance.now(); }")
                    pg.keyboard.press("Shift+Enter")
                    try:
                        cell.locator(f".jp-OutputArea-output {shows}").first.wait_for(timeout=60_000)
                        return
                    except Exception:
                        continue
                raise RuntimeError(f"cell {i} showed no {shows}")

            run(0, "pre, .jp-RenderedText, .jp-RenderedHTMLCommon")
            # Frames are recorded (time, state) per image element, from the moment it appears.
            pg.evaluate(
                """() => { window.frames = [[], []]; new MutationObserver(() => {
                     document.querySelectorAll('.raysplit img#view').forEach((v, k) => {
                       if (v.dataset.watched) return;
                       v.dataset.watched = 1;
                       new MutationObserver(() => window.frames[k].push([performance.now(), v.dataset.state]))
                         .observe(v, { attributes: true, attributeFilter: ['data-frame'] }); }); })
                   .observe(document.body, { childList: true, subtree: true }); }"""
            )
            firsts = []
            for k in (0, 1):
                # The first widget of a session also loads the widget manager's front end.
                run(1 + k, ".raysplit")
                pg.wait_for_function(f"() => window.frames[{k}].some(f => f[1] === 'exact')", timeout=120_000)
                t0, frames = pg.evaluate(f"() => [window.t0, window.frames[{k}]]")
                firsts.append((frames[0][0] - t0, next(t for t, s in frames if s == "exact") - t0))
            pg.wait_for_timeout(1000)
            view = pg.locator(".raysplit img#view").nth(1)
            view.scroll_into_view_if_needed()
            pg.wait_for_timeout(1000)
            box = view.bounding_box()
            x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
            pg.mouse.move(x, y)
            pg.mouse.down()
            # The drag: pointer moves at 60 Hz dispatched in the page (Playwright's own round
            # trips are slower than a mouse).
            start, up = pg.evaluate(
                f"""async () => {{
                  const v = document.querySelectorAll('.raysplit img#view')[1];
                  window.frames[1] = [];
                  const start = performance.now();
                  for (let i = 1; performance.now() - start < {DRAG_S * 1000}; i++) {{
                    v.dispatchEvent(new PointerEvent('pointermove', {{ bubbles: true, pointerId: 1,
                      clientX: {x} + 150 * Math.sin(i / 20), clientY: {y} + 40 * Math.cos(i / 25) }}));
                    await new Promise((r) => setTimeout(r, 1000 / 60));
                  }}
                  return [start, performance.now()];
                }}"""
            )
            pg.mouse.up()
            pg.wait_for_function(
                "() => { const f = window.frames[1]; return f.length && f[f.length - 1][1] === 'exact'"
                " && performance.now() - f[f.length - 1][0] > 1500; }",
                timeout=120_000,
            )
            frames = pg.evaluate("() => window.frames[1]")
            during = [t for t, s in frames if start <= t <= up]
            last_exact = frames[-1][0]
            browser.close()
    finally:
        lab.terminate()
        lab.wait(timeout=30)
    return {
        "front_end": "JupyterLab 4 widget" if app == "jupyterlab" else "Notebook 7 widget",
        "first_frame_ms": firsts[0][0],
        "first_exact_ms": firsts[0][1],
        "second_widget_first_frame_ms": firsts[1][0],
        "second_widget_first_exact_ms": firsts[1][1],
        "previews_per_s": len(during) / ((up - start) / 1000),
        "drag_s": (up - start) / 1000,
        "exact_after_mouse_up_ms": last_exact - up,
    }


def napari_scene_camera(viewer, canvas, cam):
    """Sets napari's 3D camera to show what the raysplit camera `cam` (perspective) sees on a
    canvas of `canvas` (height, width) pixels: the inverse of the dock's mapping
    (`raysplit.napari._convert.camera_from_napari`), axes in napari's (z, y, x) order."""
    import numpy as np

    eye, target = np.asarray(cam.eye), np.asarray(cam.target)
    dist = float(np.linalg.norm(target - eye))
    fov = (
        cam.fov_y
        if canvas[0] <= canvas[1]
        else 2 * math.degrees(math.atan(math.tan(math.radians(cam.fov_y) / 2) * canvas[1] / canvas[0]))
    )
    viewer.scene.camera.perspective = fov
    viewer.scene.camera.center = tuple(target[::-1])
    viewer.scene.camera.set_view_direction(tuple((target - eye)[::-1]), up_direction=tuple(np.asarray(cam.up)[::-1]))
    viewer.scene.camera.zoom = min(canvas) / (2 * dist * math.tan(math.radians(fov) / 2))


def napari_widget(hidden=False, limits=None, scan=None, fog=False, scene_tf=False, scene_camera=False):
    import napari
    import numpy as np
    from qtpy.QtWidgets import QApplication

    import raysplit as rs
    from raysplit.napari import RenderWidget

    vol = rs.Volume.load(scan) if scan else rs.marschner_lobb(128)
    viewer = napari.Viewer(show=False)
    sx, sy, sz = vol.spacing
    ox, oy, oz = vol.origin
    cmap = "gray" if scan else "viridis"
    layer = viewer.add_image(np.asarray(vol.data), scale=(sz, sy, sx), translate=(oz, oy, ox), colormap=cmap)
    # Hidden: napari does not draw the layer itself (with Mesa's software OpenGL that draw
    # shares the CPU with raysplit); the dock widget still renders it.
    layer.visible = not hidden
    if limits is not None:
        layer.contrast_limits = limits
    viewer.dims.ndisplay = 3
    app = QApplication.instance()
    rs.render(vol, rs.TransferFunction.auto(vol), rs.Camera.orbit(vol, width=64, height=64))  # warm the pool
    t0 = time.perf_counter()
    w = RenderWidget(viewer)
    w.transparent_background.setChecked(not fog)
    if scene_camera:
        want = rs.Camera.orbit(vol, yaw=30, pitch=25, fov_y=45, width=512, height=512)
        napari_scene_camera(viewer, w.canvas_size(), want)
        got = w.camera()
        off = max(abs(a - b) for a, b in zip(got.eye, want.eye))
        assert off < 1e-6 * max(map(abs, want.eye)), (got, want)
    if scene_tf:
        ns = {}
        exec(SCENE, ns)
        w.tf_source.setCurrentText("editor")
        w.editor.set_tf(ns["tf"], vol.value_range, vol.data)
        w.editor.changed.emit()
    log = []  # (time, state) of each frame shown, polled as the event loop runs

    def pump_until(cond, timeout=120):
        end = time.perf_counter() + timeout
        while not cond() and time.perf_counter() < end:
            step()

    def step():
        app.processEvents()
        if w.frames_shown > len(log) + skipped[0]:
            log.append((time.perf_counter(), w.last_state))
        time.sleep(0.002)

    skipped = [0]
    pump_until(lambda: any(s == "exact" for _, s in log))
    first = log[0][0] - t0
    first_exact = next(t for t, s in log if s == "exact") - t0
    skipped[0] += len(log)
    log.clear()
    start = time.perf_counter()
    angles = list(viewer.scene.camera.angles)
    i = 0
    while time.perf_counter() - start < DRAG_S:
        i += 1
        viewer.scene.camera.angles = (angles[0], angles[1] + 40 * math.sin(i / 20), angles[2] + 20 * math.cos(i / 25))
        tick = time.perf_counter()
        while time.perf_counter() - tick < 1 / 60:
            step()
    up = time.perf_counter()
    pump_until(lambda: log and log[-1][1] == "exact" and time.perf_counter() - log[-1][0] > 1.5)
    during = [t for t, _ in log if start <= t <= up]
    out = {
        "front_end": "napari dock widget" + (" (layer hidden in napari)" if hidden else ""),
        "volume": str(scan) if scan else "Marschner–Lobb 128³",
        "background_transparent": not fog,
        "tf": "the default scene's (editor)" if scene_tf else "the layer's colormap",
        "contrast_limits": list(layer.contrast_limits),
        "canvas": w.canvas_size(),
        "size": [w.camera().width, w.camera().height],
        "first_frame_ms": 1000 * first,
        "first_exact_ms": 1000 * first_exact,
        "previews_per_s": len(during) / (up - start),
        "drag_s": up - start,
        "exact_after_mouse_up_ms": 1000 * (log[-1][0] - up),
    }
    w.close()
    viewer.close()
    return out


if __name__ == "__main__":
    which = sys.argv[1] if len(sys.argv) > 1 else "jupyterlab"
    if which == "jupyterlab":
        print(json.dumps(jupyterlab()))
    elif which == "notebook7":
        print(json.dumps(jupyterlab("notebook")))
    else:
        limits = next(
            (tuple(map(float, a.split("=")[1].split(","))) for a in sys.argv if a.startswith("--limits=")), None
        )
        scan = next((a.split("=", 1)[1] for a in sys.argv if a.startswith("--scan=")), None)
        print(
            json.dumps(
                napari_widget(
                    hidden="--hidden" in sys.argv,
                    limits=limits,
                    scan=scan,
                    fog="--fog" in sys.argv,
                    scene_tf="--tf=scene" in sys.argv,
                    scene_camera="--camera=scene" in sys.argv,
                )
            )
        )
