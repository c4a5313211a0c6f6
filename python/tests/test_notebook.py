"""The notebook widget in a real JupyterLab 4 and a real Notebook 7, driven in headless Chromium
by Playwright: the widget shows the exact frame, a drag shows previews then the exact frame, the
kernel sees the dragged camera, and the page talks to no port but the server's."""

import importlib
import json
import math
import os
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.parse
import urllib.request

import pytest

from .test_viewer import CHROMIUM, CHROMIUM_FLAGS


def need(module, why):
    # CI installs every one of these: missing is a failure there.
    # import_module, not __import__: a dotted name must give its last part.
    if os.environ.get("CI"):
        return importlib.import_module(module)
    return pytest.importorskip(module, reason=why)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def orbited(cam, d_yaw, d_pitch):
    """The eye of `cam` turned about its target as the viewer's orbit turns it (yaw about the up
    vector, pitch towards it), computed here from the camera alone."""
    import numpy as np

    up = np.asarray(cam.up) / np.linalg.norm(cam.up)
    seed = np.array([1.0, 0, 0]) if abs(up[0]) < 0.9 else np.array([0, 1.0, 0])
    a = np.cross(up, np.cross(seed, up))
    a /= np.linalg.norm(a)
    b = np.cross(up, a)
    off = np.subtract(cam.eye, cam.target)
    dist = np.linalg.norm(off)
    pitch = math.asin(np.clip(off @ up / dist, -1, 1)) + d_pitch
    yaw = math.atan2(off @ b, off @ a) + d_yaw
    turned = math.cos(pitch) * (math.cos(yaw) * a + math.sin(yaw) * b) + math.sin(pitch) * up
    return [float(x) for x in np.asarray(cam.target) + dist * turned]


NOTEBOOK = {
    "cells": [
        {
            "cell_type": "code",
            "metadata": {},
            "execution_count": None,
            "outputs": [],
            "source": (
                "import raysplit as rs\n"
                "vol = rs.marschner_lobb(41)\n"
                "viewer = rs.view(vol, camera=rs.Camera.orbit(vol, yaw=30, width=512, height=512))\n"
                "viewer"
            ),
        },
        {
            "cell_type": "code",
            "metadata": {},
            "execution_count": None,
            "outputs": [],
            "source": 'import json; print("CAMERA", json.dumps(viewer.scene["camera"]))',
        },
    ],
    "metadata": {"kernelspec": {"name": "python3", "display_name": "Python 3 (ipykernel)", "language": "python"}},
    "nbformat": 4,
    "nbformat_minor": 5,
}


#: The front ends: (module that serves it, the notebook's page under it).
FRONT_ENDS = {"jupyterlab": ("jupyterlab", "lab/tree"), "notebook7": ("notebook", "notebooks")}


@pytest.fixture(scope="module", params=sorted(FRONT_ENDS))
def lab(request, tmp_path_factory):
    app, page = FRONT_ENDS[request.param]
    need(app, f"the notebook test needs {app}: pip install jupyterlab notebook")
    need("anywidget", "the notebook widget needs anywidget: pip install 'raysplit[notebook]'")
    if not os.path.exists(CHROMIUM):
        if os.environ.get("CI"):
            pytest.fail("chromium missing in CI")
        pytest.skip("no chromium at /usr/bin/chromium (apt-get install chromium)")
    root = tmp_path_factory.mktemp("lab")
    home = tmp_path_factory.mktemp("lab-settings")
    (root / "widget.ipynb").write_text(json.dumps(NOTEBOOK))
    port, token = free_port(), "raysplit-test-token"
    # Its settings, workspaces and runtime files in the temporary folder, none of the user's.
    env = dict(os.environ)
    for var in ("JUPYTER_CONFIG_DIR", "JUPYTER_RUNTIME_DIR", "JUPYTERLAB_SETTINGS_DIR", "JUPYTERLAB_WORKSPACES_DIR"):
        env[var] = str(home / var.lower())
    args = [sys.executable, "-m", app, "--no-browser", "--ServerApp.ip=127.0.0.1",
            f"--ServerApp.port={port}", f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={root}",
            "--ServerApp.port_retries=0"]  # fmt: skip
    if app == "jupyterlab":
        args += ["--LabApp.news_url=", "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"]
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        args.append("--allow-root")
    log = open(root / "lab.log", "w")
    proc = subprocess.Popen(args, cwd=root, env=env, stdout=log, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    end = time.monotonic() + 120
    while True:
        try:
            with urllib.request.urlopen(f"{base}/api/status?token={token}", timeout=5):
                break
        except (urllib.error.URLError, ConnectionError):
            if proc.poll() is not None or time.monotonic() > end:
                log.close()
                pytest.fail(f"{app} did not start:\n{(root / 'lab.log').read_text()[-3000:]}")
            time.sleep(0.3)
    yield base, token, port, page
    proc.terminate()
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        proc.kill()
    log.close()


def run_cell(pg, index, shows, tries=6):
    """Runs cell ``index`` until its output holds ``shows`` (a selector): a run asked for while
    the notebook still connects to its new kernel may be dropped."""
    cell = pg.locator(".jp-Notebook .jp-Cell").nth(index)
    for attempt in range(tries):
        try:
            # Right after the kernel connects the notebook may still be laying itself out (the
            # click then times out on a loaded machine): that too is a try.
            cell.locator(".jp-InputArea-editor").click(timeout=15_000)
            pg.keyboard.press("Shift+Enter")
            cell.locator(f".jp-OutputArea-output {shows}").first.wait_for(timeout=20_000)
            return cell
        except Exception:  # a Playwright timeout: run it again, every second time after a reload
            if attempt % 2 == 1:
                # A notebook whose runs are all dropped (its kernel connection not taken up, seen
                # on a loaded 2-core machine) takes them after a reload.
                pg.reload(timeout=120_000)
                pg.wait_for_selector(".jp-Notebook .jp-Cell", timeout=120_000)
                pg.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle']", timeout=120_000)
                cell = pg.locator(".jp-Notebook .jp-Cell").nth(index)
            pg.wait_for_timeout(1000)
            continue
    pytest.fail(f"cell {index} did not show {shows}")


def test_widget_in_a_notebook_streams_over_the_kernel(lab):
    sync_api = need("playwright.sync_api", "the browser tests need Playwright: pip install playwright")
    base, token, port, page = lab
    contacted = []
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        pg = browser.new_page()
        pg.on("request", lambda r: contacted.append(r.url))
        pg.on("websocket", lambda w: contacted.append(w.url))
        pg.goto(f"{base}/{page}/widget.ipynb?token={token}", timeout=120_000)
        pg.wait_for_selector(".jp-Notebook .jp-Cell", timeout=120_000)
        # The kernel is up once its status says idle (a kernel dialog, should one come, accepted).
        pg.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle']", timeout=120_000)
        if pg.locator(".jp-Dialog").count():
            pg.locator(".jp-Dialog .jp-mod-accept").click()
        run_cell(pg, 0, ".raysplit")
        view = pg.locator(".raysplit img#view")
        pg.wait_for_function(
            "() => { const v = document.querySelector('.raysplit img#view');"
            " return v && v.dataset.state === 'exact' && Number(v.dataset.frame) > 0; }",
            timeout=120_000,
        )
        assert "exact" in pg.locator(".raysplit #status").inner_text()
        # Record every state shown from here on, then drag.
        pg.evaluate(
            """() => { const v = document.querySelector('.raysplit img#view'); window.seen = [];
                 window.lastFrame = performance.now();
                 new MutationObserver(() => { window.seen.push(v.dataset.state); window.lastFrame = performance.now(); })
                   .observe(v, { attributes: true, attributeFilter: ['data-frame'] }); }"""
        )
        box = view.bounding_box()
        # Whole pixels: the drag's length is then the same whatever the browser rounds.
        x, y = round(box["x"] + box["width"] / 2), round(box["y"] + box["height"] / 2)
        pg.mouse.move(x, y)
        pg.mouse.down()
        # Faster than the kernel answers: several edits are in flight at once.
        for i in range(1, 41):
            pg.mouse.move(x + 3 * i, y + i)
            pg.wait_for_timeout(8)
        pg.mouse.up()
        pg.wait_for_function(
            "() => window.seen.length && document.querySelector('.raysplit img#view').dataset.state === 'exact'"
            " && performance.now() - window.lastFrame > 700",
            timeout=120_000,
        )
        seen = pg.evaluate("() => window.seen")
        assert "preview" in seen and seen[-1] == "exact", seen
        # The kernel sees the camera the drag made.
        cell = run_cell(pg, 1, "pre")
        out = cell.locator(".jp-OutputArea-output")
        line = next(t for t in out.inner_text().splitlines() if t.startswith("CAMERA"))
        camera = json.loads(line.split(" ", 1)[1])
        assert camera["width"] == 512
        browser.close()
    # The kernel's camera is the whole drag's: 40 moves of (3, 1) pixels turn the orbit by
    # 0.01 rad a pixel (viewer.js), none of them lost on the way.
    import raysplit as rs

    vol = rs.marschner_lobb(41)
    start = rs.Camera.orbit(vol, yaw=30, width=512, height=512)
    want = orbited(start, d_yaw=-40 * 3 * 0.01, d_pitch=40 * 1 * 0.01)
    assert max(abs(a - b) for a, b in zip(camera["eye"], start.eye)) > 1e-3
    assert max(abs(a - b) for a, b in zip(camera["eye"], want)) < 1e-9 * math.dist(start.eye, start.target), (
        camera["eye"],
        want,
    )
    # Nothing but the server's own address (and in-page blob/data URLs) was contacted.
    others = {u for u in contacted if not u.startswith(("blob:", "data:")) and urllib.parse.urlsplit(u).port != port}
    hosts = {urllib.parse.urlsplit(u).hostname for u in contacted if not u.startswith(("blob:", "data:"))}
    assert not others and hosts == {"127.0.0.1"}, sorted(others)[:10]
