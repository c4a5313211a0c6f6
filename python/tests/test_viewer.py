"""`raysplit view`: the server's protocol (token, scene API, frames, Save PNG, bad input) and
the page in a real browser (headless Chromium driven by Playwright)."""

import json
import os
import pathlib
import signal
import struct
import subprocess
import urllib.error
import urllib.request
import zlib

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_FLAGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
]

SCENE = {
    "volume": {"type": "marschner_lobb", "n": 41},
    "transfer_function": {
        "type": "peaks",
        "centers": [0.25, 0.5, 0.75],
        "width": 0.05,
        "absorption": [40.0],
        "colors": [[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]],
    },
    "camera": {"type": "orbit", "yaw": 30, "pitch": 25, "width": 160, "height": 120},
    "render": {"method": "split", "tolerance": 1e-3},
}


@pytest.fixture
def server(tmp_path, raysplit_cli, start_view):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    s = start_view([raysplit_cli, "view", scene, "--no-browser", "--port", "0", "--preview-pixels", "4800"])
    yield s
    s.proc.send_signal(signal.SIGINT)
    assert s.proc.wait(timeout=30) == 0, s.proc.stderr.read()


def png_text(data, keyword):
    """The text of chunk `keyword` (tEXt or iTXt) of PNG bytes, parsed independently."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    i = 8
    while i < len(data):
        (n,) = struct.unpack(">I", data[i : i + 4])
        kind = data[i + 4 : i + 8]
        chunk = data[i + 8 : i + 8 + n]
        i += 12 + n
        if kind == b"tEXt":
            k, _, t = chunk.partition(b"\0")
            if k.decode() == keyword:
                return t.decode("latin-1")
        if kind == b"iTXt":
            k, _, rest = chunk.partition(b"\0")
            if k.decode() == keyword:
                compressed, _method = rest[0], rest[1]
                rest = rest[2:].split(b"\0", 2)[2]
                return (zlib.decompress(rest) if compressed else rest).decode()
    return None


def png_pixels(path):
    image = pytest.importorskip("matplotlib.image")
    return np.rint(image.imread(path)[..., :3] * 255).astype(int)


def test_token_guards_everything(server):
    for path in ["/", "/viewer.js", "/api/scene", "/api/histogram", "/api/frame", "/api/save.png"]:
        assert server.request(path, token=False)[0] == 401, path
        status, _, body = server.request(f"{path}?token=wrong", token=False)
        assert status == 403 and b"raysplit" not in body, path
    status, _, body = server.request("/")
    assert status == 200 and b'id="view"' in body and b"save-png" in body
    # Page and script come from the binary: nothing refers to another host.
    status, _, js = server.request("/viewer.js")
    assert status == 200 and b"http" not in js.replace(b"x-raysplit", b"")


def test_scene_api_and_frames(server):
    s = server.scene()
    assert s["camera"]["type"] == "look_at" and s["camera"]["width"] == 160
    assert s["transfer_function"]["type"] == "points" and s["render"]["tolerance"] == 1e-3
    _, first = server.exact_frame()
    assert first[:8] == b"\x89PNG\r\n\x1a\n"
    # A TF change: the scene answers with it normalized, and frames of the new state follow.
    status, _, body = server.put({"transfer_function": {"type": "auto", "colormap": "gray"}})
    assert status == 200, body
    s2 = json.loads(body)
    assert len(s2["transfer_function"]["density"]) == 9 and s2["camera"] == s["camera"]
    assert server.scene() == s2
    # The histogram the editor draws.
    status, _, body = server.request("/api/histogram")
    h = json.loads(body)
    assert status == 200 and len(h["counts"]) == 256 and h["lo"] < h["hi"]


@pytest.mark.parametrize(
    ("patch", "needle"),
    [
        (b"{not json", "not JSON"),
        (b"[1, 2]", "JSON object"),
        ({"volume": {"type": "marschner_lobb"}}, "volume"),
        ({"rendr": {}}, "rendr"),
        ({"render": {"tolerance": "nan"}}, "tolerance"),
        ({"render": {"tolerance": -1}}, "tolerance"),
        ({"camera": {"type": "orbit", "width": 5000, "height": 10}}, "too large"),
        ({"render": {"crop": [[0, 0, 0], [50, 5, 5]]}}, "crop"),
        (
            {
                "transfer_function": {
                    "type": "points",
                    "density": [1, 0],
                    "absorption": [1, 1],
                    "color": [[1, 1, 1]] * 2,
                }
            },
            "density",
        ),
    ],
)
def test_bad_messages_are_refused_and_the_server_keeps_serving(server, patch, needle):
    before = server.scene()
    status, _, body = server.put(patch)
    assert 400 <= status < 500, body
    assert needle in json.loads(body)["error"], body
    assert server.scene() == before
    assert server.request("/api/histogram")[0] == 200


def test_save_png_is_exact_and_reproducible(server, tmp_path, raysplit_cli):
    server.put({"render": {**server.scene()["render"], "tolerance": 1e-4}})
    status, _, png = server.request("/api/save.png")
    assert status == 200 and png[:8] == b"\x89PNG\r\n\x1a\n"
    embedded = json.loads(png_text(png, "raysplit-scene"))
    assert embedded == server.scene() and embedded["render"]["tolerance"] == 1e-4
    shot = tmp_path / "shot.png"
    shot.write_bytes(png)
    again = tmp_path / "again.png"
    r = subprocess.run([raysplit_cli, "render", shot, "-q", "-o", again], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    assert np.array_equal(png_pixels(shot), png_pixels(again))
    # Against the f64 reference of the same scene: within ε = 1e-4 before quantisation, so at
    # most one 8-bit level apart.
    ref = tmp_path / "ref.npy"
    r = subprocess.run(
        [raysplit_cli, "render", shot, "-q", "--method", "reference", "-o", ref],
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    rgba = np.load(ref).astype(np.float64)
    rgb = np.clip(rgba[..., :3], 0, 1)
    srgb = np.where(rgb <= 0.0031308, 12.92 * rgb, 1.055 * rgb ** (1 / 2.4) - 0.055)
    assert np.abs(png_pixels(shot) - np.rint(srgb * 255)).max() <= 1


def test_sigterm_stops_cleanly(tmp_path, raysplit_cli, start_view):
    s = start_view([raysplit_cli, "view", "--no-browser", "--port", "0"])
    s.proc.send_signal(signal.SIGTERM)
    assert s.proc.wait(timeout=30) == 0


def test_view_of_a_non_scene_names_the_formats(tmp_path, raysplit_cli):
    notes = tmp_path / "notes.txt"
    notes.write_text("hello")
    r = subprocess.run(
        [raysplit_cli, "view", notes, "--no-browser"], capture_output=True, text=True, timeout=30, check=False
    )
    assert r.returncode == 1 and "notes.txt" in r.stderr and ".nrrd" in r.stderr


# ---------------------------------------------------------------------------------------------
# In a real browser


@pytest.fixture
def page(server):
    if os.environ.get("CI"):
        from playwright import sync_api  # CI installs it: missing is a failure there
    else:
        sync_api = pytest.importorskip("playwright.sync_api")
    if not os.path.exists(CHROMIUM):
        if os.environ.get("CI"):
            pytest.fail("chromium missing in CI")
        pytest.skip("no chromium at /usr/bin/chromium (apt-get install chromium)")
    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_FLAGS)
        pg = browser.new_page(accept_downloads=True)
        pg.goto(server.url)
        yield pg, server
        browser.close()


def wait_exact(pg, after, timeout=120_000):
    pg.wait_for_function(
        f"() => {{ const v = document.getElementById('view'); return v.dataset.state === 'exact' && Number(v.dataset.frame) > {after}; }}",
        timeout=timeout,
    )
    return int(pg.get_attribute("#view", "data-frame"))


def test_page_loads_drags_to_previews_and_rests_exact(page):
    pg, server = page
    wait_exact(pg, 0)
    assert "exact: split ε 1e-3, 160×120" in pg.inner_text("#status")
    # Record every state the image shows from here on.
    pg.evaluate(
        """() => { window.seen = []; window.lastFrame = performance.now();
             new MutationObserver(() => { window.seen.push(document.getElementById('view').dataset.state);
                                          window.lastFrame = performance.now(); })
             .observe(document.getElementById('view'), { attributes: true, attributeFilter: ['data-frame'] }); }"""
    )
    eye = server.scene()["camera"]["eye"]
    box = pg.locator("#view").bounding_box()
    x, y = box["x"] + box["width"] / 2, box["y"] + box["height"] / 2
    pg.mouse.move(x, y)
    pg.mouse.down()
    for i in range(1, 13):
        pg.mouse.move(x + 8 * i, y + 2 * i)
        pg.wait_for_timeout(30)
    pg.mouse.up()
    # At rest: the page has sent its last camera (`sending`, `pending` are the page script's)
    # and the image has shown the same exact frame for half a second.
    pg.wait_for_function(
        "() => !sending && !pending && document.getElementById('view').dataset.state === 'exact'"
        " && performance.now() - window.lastFrame > 500",
        timeout=120_000,
    )
    seen = pg.evaluate("() => window.seen")
    assert "preview" in seen and seen[-1] == "exact", seen
    assert "preview:" not in pg.inner_text("#status")
    assert server.scene()["camera"]["eye"] != eye
    # Wheel zoom moves the eye toward the target.
    before = np.linalg.norm(np.subtract(server.scene()["camera"]["eye"], server.scene()["camera"]["target"]))
    pg.mouse.move(x, y)
    pg.mouse.wheel(0, -400)
    wait_exact(pg, int(pg.get_attribute("#view", "data-frame")))
    pg.wait_for_timeout(200)
    s = server.scene()
    assert np.linalg.norm(np.subtract(s["camera"]["eye"], s["camera"]["target"])) < before


def test_tf_editor_adds_and_drags_points(page):
    pg, server = page
    frame = wait_exact(pg, 0)
    n = len(server.scene()["transfer_function"]["density"])
    box = pg.locator("#tf").bounding_box()
    # A click on empty canvas adds a point there.
    pg.mouse.click(box["x"] + box["width"] * 0.1, box["y"] + box["height"] * 0.3)
    pg.wait_for_timeout(300)
    tf = server.scene()["transfer_function"]
    assert len(tf["density"]) == n + 1
    added = min(range(len(tf["density"])), key=lambda i: abs(tf["density"][i] - 0.1))
    assert tf["absorption"][added] > 0
    frame = wait_exact(pg, frame)
    # Dragging it down to the axis removes its absorption.
    px = box["x"] + box["width"] * 0.1
    pg.mouse.move(px, box["y"] + box["height"] * 0.3)
    pg.mouse.down()
    pg.mouse.move(px, box["y"] + box["height"] * 0.7, steps=5)
    pg.mouse.move(px, box["y"] + box["height"] + 30, steps=5)
    pg.mouse.up()
    wait_exact(pg, frame)
    tf = server.scene()["transfer_function"]
    assert len(tf["density"]) == n + 1 and tf["absorption"][added] == 0.0
    # A preset replaces the TF.
    pg.select_option("#preset", "auto:magma")
    pg.wait_for_timeout(300)
    assert len(server.scene()["transfer_function"]["density"]) == 9


def test_controls_and_save_png_in_the_browser(page, tmp_path, raysplit_cli):
    pg, server = page
    frame = wait_exact(pg, 0)
    pg.select_option("#tolerance", "0.0001")
    frame = wait_exact(pg, frame)
    assert "ε 1e-4" in pg.inner_text("#status") and server.scene()["render"]["tolerance"] == 1e-4
    pg.fill("#width", "120")
    pg.press("#width", "Enter")
    pg.dispatch_event("#width", "change")
    wait_exact(pg, frame)
    pg.wait_for_timeout(200)
    assert server.scene()["camera"]["width"] == 120
    with pg.expect_download() as d:
        pg.click("#save-png")
    path = tmp_path / "saved.png"
    d.value.save_as(path)
    data = path.read_bytes()
    scene = json.loads(png_text(data, "raysplit-scene"))
    assert scene["camera"]["width"] == 120 and scene["render"]["tolerance"] == 1e-4
    again = tmp_path / "again.png"
    r = subprocess.run([raysplit_cli, "render", path, "-q", "-o", again], capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    assert np.array_equal(png_pixels(path), png_pixels(again))
    # A bad value from a control shows an error and changes nothing.
    pg.fill("#isovalues", "0.3, banana")
    pg.dispatch_event("#isovalues", "change")
    assert "isovalues" in pg.inner_text("#error")


def test_python_viewer_state_and_snapshot():
    import raysplit as rs

    vol = rs.marschner_lobb(33)
    cam = rs.Camera.orbit(vol, yaw=40, width=64, height=48)
    with rs.view(vol, camera=cam, tolerance=1e-4) as v:
        assert v.url.startswith("http://127.0.0.1:") and "token=" in v.url
        with urllib.request.urlopen(v.url, timeout=30) as r:
            assert r.status == 200 and b'id="view"' in r.read()
        assert 'src="http://127.0.0.1:' in v._repr_html_()
        # The automatic TF by default; the snapshot is the exact image rs.render gives the state.
        assert v.tf.density == rs.TransferFunction.auto(vol).density
        want = rs.render(vol, rs.TransferFunction.auto(vol), cam, tolerance=1e-4)
        assert np.abs(v.snapshot() - want).max() < 1e-6
        # Setting the TF and camera from Python, then the scene's render key.
        tf = rs.TransferFunction.peaks([0.5], 0.1, 20.0, [1.0, 0.5, 0.2])
        v.tf = tf
        v.camera = rs.Camera.orbit(vol, yaw=120, width=40, height=30)
        v.scene = {"render": {"method": "stepping", "step": 0.25}}
        s = v.scene
        assert s["render"]["method"] == "stepping" and s["camera"]["width"] == 40
        assert s["volume"]["type"] == "in_memory" and s["volume"]["shape"] == [33, 33, 33]
        want = rs.render(vol, tf, rs.Camera.orbit(vol, yaw=120, width=40, height=30), method="stepping", step=0.25)
        assert np.abs(v.snapshot() - want).max() < 1e-6
        # What the viewer refuses is a ValueError and changes nothing.
        with pytest.raises(ValueError, match="tolerance"):
            v.scene = {"render": {"tolerance": -1}}
        assert v.scene == s
        url = v.url
    with pytest.raises(urllib.error.URLError):
        urllib.request.urlopen(url, timeout=5)


def test_crop_is_exactly_the_sub_volume_and_the_viewer_renders_it(server, tmp_path, raysplit_cli):
    # render.crop against numpy's slice of the same volume, written as its own file and placed
    # where it lies: the same cells, so the same image.
    import raysplit as rs

    vol = rs.marschner_lobb(41)
    data = np.asarray(vol.data)
    (x0, y0, z0), (x1, y1, z1) = (5, 0, 10), (30, 40, 33)
    sub = np.ascontiguousarray(data[z0 : z1 + 1, y0 : y1 + 1, x0 : x1 + 1])
    sp = vol.spacing
    origin = [vol.origin[0] + x0 * sp[0], vol.origin[1] + y0 * sp[1], vol.origin[2] + z0 * sp[2]]
    np.save(tmp_path / "sub.npy", sub)
    cam = server.scene()["camera"]
    tf = SCENE["transfer_function"]
    cropped = {**SCENE, "camera": cam, "render": {"crop": [[x0, y0, z0], [x1, y1, z1]]}}
    sliced = {
        "volume": {"type": "file", "path": "sub.npy", "spacing": list(sp), "origin": origin},
        "transfer_function": tf,
        "camera": cam,
    }
    images = []
    for name, scene in [("cropped", cropped), ("sliced", sliced)]:
        (tmp_path / f"{name}.json").write_text(json.dumps(scene))
        out = tmp_path / f"{name}.npy"
        r = subprocess.run(
            [raysplit_cli, "render", tmp_path / f"{name}.json", "-q", "-o", out],
            capture_output=True,
            text=True,
            check=False,
        )
        assert r.returncode == 0, r.stderr
        images.append(np.load(out))
    assert np.array_equal(images[0], images[1])
    # The viewer renders the crop too: its saved PNG equals the CLI's.
    status, _, body = server.put({"render": {**server.scene()["render"], "crop": [[x0, y0, z0], [x1, y1, z1]]}})
    assert status == 200, body
    status, _, png = server.request("/api/save.png")
    (tmp_path / "shot.png").write_bytes(png)
    r = subprocess.run(
        [raysplit_cli, "render", tmp_path / "cropped.json", "-q", "-o", tmp_path / "cli.png"], check=False
    )
    assert r.returncode == 0
    assert np.array_equal(png_pixels(tmp_path / "shot.png"), png_pixels(tmp_path / "cli.png"))


def test_transparent_png_keeps_alpha(tmp_path, raysplit_cli):
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps({**SCENE, "render": {"method": "split", "background": [1, 1, 1]}}))
    npy, png = tmp_path / "img.npy", tmp_path / "img.png"
    for out, extra in [(npy, []), (png, ["--transparent"])]:
        r = subprocess.run(
            [raysplit_cli, "render", scene, "-q", "-o", out, *extra], capture_output=True, text=True, check=False
        )
        assert r.returncode == 0, r.stderr
    data = png.read_bytes()
    assert data[24:26] == bytes([8, 6])  # IHDR: 8 bits, colour type 6 (RGBA)
    image = pytest.importorskip("matplotlib.image")
    rgba = image.imread(png).astype(np.float64)
    want = np.load(npy).astype(np.float64)
    alpha = want[..., 3]
    assert np.abs(rgba[..., 3] - alpha).max() <= 0.5 / 255 + 1e-6
    # Straight colour: the premultiplied colour over alpha, sRGB-encoded (the white background
    # left out).
    seen = alpha > 0.2
    lin = np.clip(want[..., :3] / np.maximum(alpha, 1e-9)[..., None], 0, 1)
    srgb = np.where(lin <= 0.0031308, 12.92 * lin, 1.055 * lin ** (1 / 2.4) - 0.055)
    assert seen.any() and np.abs(rgba[..., :3][seen] - srgb[seen]).max() <= 0.5 / 255 + 1e-6


def test_python_console_script_views_and_stops_cleanly(tmp_path, start_view):
    # The package's `raysplit` command (installed beside the interpreter) serves the viewer
    # from Python; SIGINT and SIGTERM stop it with status 0.
    import sys

    script = pathlib.Path(sys.executable).parent / "raysplit"
    cmd = [script] if script.exists() else [sys.executable, "-m", "raysplit.cli"]
    fixture = ROOT / "tests" / "fixtures" / "ct-head-crop.nrrd"
    for sig in (signal.SIGINT, signal.SIGTERM):
        s = start_view([*cmd, "view", fixture, "--no-browser", "--port", "0", "--colormap", "bone"])
        proc = s.proc
        scene = s.scene()
        assert scene["volume"]["path"].endswith("ct-head-crop.nrrd")
        assert len(scene["transfer_function"]["density"]) == 9
        assert s.request("/", token=False)[0] == 401
        proc.send_signal(sig)
        assert proc.wait(timeout=30) == 0, proc.stderr.read()
    r = subprocess.run(
        [*cmd, "view", tmp_path / "absent.nrrd", "--no-browser"],
        capture_output=True,
        text=True,
        timeout=30,
        check=False,
    )
    assert r.returncode == 1 and "absent.nrrd" in r.stderr


def test_certified_save_png(server, tmp_path, raysplit_cli):
    status, _, body = server.put({"render": {**server.scene()["render"], "certify": True}})
    assert status == 200, body
    status, _, png = server.request("/api/save.png")
    assert status == 200
    scene = json.loads(png_text(png, "raysplit-scene"))
    assert scene["render"]["certify"] is True
    shot, again = tmp_path / "shot.png", tmp_path / "again.png"
    shot.write_bytes(png)
    r = subprocess.run([raysplit_cli, "render", shot, "-o", again], capture_output=True, text=True, check=False)
    assert r.returncode == 0 and "certified 8-bit" in r.stderr, r.stderr
    assert np.array_equal(png_pixels(shot), png_pixels(again))
    # Certification needs a background to composite over.
    server.put({"render": {**server.scene()["render"], "transparent": True}})
    status, _, body = server.request("/api/save.png")
    assert status == 400 and b"transparent" in body
