"""`raysplit view` under what a page or a client may send: slow renders while requests keep
coming, costly settings, Save PNG storms and clients that hang up, foreign hosts and origins,
slow sockets, stop signals during a render, and a load run with all of them at once."""

import importlib.util
import json
import pathlib
import signal
import socket
import threading
import time

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def load_bench():
    spec = importlib.util.spec_from_file_location("viewer_load", ROOT / "bench" / "viewer-load.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


viewer_load = load_bench()

SLOW = {
    # A valid state whose exact frame takes seconds on two cores: the reference at 1400².
    "camera": {"type": "orbit", "yaw": 40, "pitch": 20, "width": 1400, "height": 1400},
    "render": {"method": "reference"},
}


@pytest.fixture
def view(tmp_path, raysplit_cli):
    v = viewer_load.View(raysplit_cli, viewer_load.SCENE, tmp_path)
    yield v
    if v.proc.poll() is None:
        v.proc.send_signal(signal.SIGTERM)
        assert v.proc.wait(timeout=10) == 0


def timed(f, *args, **kwargs):
    t = time.perf_counter()
    r = f(*args, **kwargs)
    return r, time.perf_counter() - t


def test_requests_are_answered_at_once_while_a_slow_render_runs(view):
    # The recipe that froze the server: a slow render, then two automatic TFs at once (the
    # page's `auto:` colormaps), then the page. Every answer comes within a second.
    assert view.put(SLOW)[0] == 200
    time.sleep(1.0)
    answers = {}

    def put_auto(cmap):
        answers[cmap] = timed(view.put, {"transfer_function": {"type": "auto", "colormap": cmap}}, timeout=15)

    threads = [threading.Thread(target=put_auto, args=(c,)) for c in ("viridis", "bone")]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=20)
    for cmap, ((status, _, body), secs) in answers.items():
        assert status == 200 and secs < 1.0, (cmap, status, secs, body[:200])
    (status, _, _), secs = timed(view.request, "GET", "/", timeout=5)
    assert status == 200 and secs < 1.0
    # The newest state's frames come (the slow exact frame was cancelled by the changes).
    version = int(view.put({"render": {"method": "split", "tolerance": 1e-3}})[1]["x-raysplit-version"])
    assert view.wait_exact(version, timeout=30) < 15


@pytest.mark.parametrize(
    ("patch", "field", "limit"),
    [
        ({"render": {"tolerance": 1e-300}}, "render.tolerance", "1e-12"),
        ({"render": {"method": "stepping", "step": 1e-7}}, "render.step", "at most 1e5"),
        ({"render": {"method": "preintegrated", "step": 1e-6}}, "render.step", "at least"),
        ({"render": {"quadrature": "simpson", "samples": 10000}}, "render.samples", "at most 1000"),
        ({"render": {"method": "preintegrated", "table_size": 4096}}, "render.table_size", "at most 1024"),
        ({"camera": {"type": "orbit", "width": 4096, "height": 4096}}, "camera", "at most 4096 a side"),
    ],
)
def test_costly_settings_are_refused_naming_the_field_and_the_limit(view, patch, field, limit):
    before = view.request("GET", "/api/scene")[2]
    status, _, body = view.put(patch)
    assert status == 400, body
    msg = json.loads(body)["error"]
    assert msg.startswith(field) and limit in msg and "<" not in msg, msg
    assert view.request("GET", "/api/scene")[2] == before


def test_invalid_values_name_the_field_without_placeholders(view):
    status, _, body = view.put({"render": {"tolerance": 2.0}})
    msg = json.loads(body)["error"]
    assert status == 400 and "tolerance" in msg and "<" not in msg, msg


def test_save_png_storm_is_bounded_and_hung_up_saves_stop(view):
    assert view.put(SLOW)[0] == 200
    # The same client twice: the second is told to wait (429) while the first renders.
    results = {}

    def save(key, client):
        results[key] = view.request("GET", f"/api/save.png?client={client}", timeout=60)

    first = threading.Thread(target=save, args=("first", "me"))
    first.start()
    time.sleep(0.5)
    status, headers, body = view.request("GET", "/api/save.png?client=me", timeout=10)
    assert status == 429 and "retry-after" in headers and b"Save PNG" in body, body
    # Many clients at once: a few queue, the rest get 503 at once.
    storm = [threading.Thread(target=save, args=(f"c{i}", f"c{i}")) for i in range(8)]
    for t in storm:
        t.start()
    time.sleep(1.0)
    refused = [k for k, r in results.items() if r[0] == 503]
    assert len(refused) >= 8 - 3, {k: r[0] for k, r in results.items()}
    # Every client hangs up: the process stops rendering for them.
    for i in range(10):
        view.hang_up(f"/api/save.png?client=h{i}", 0.05)
    # The slow state stays, but no one waits for it any more: a newer state cancels the
    # frame lane's exact frame, the hung-up saves are cancelled.
    assert view.put({"render": {"method": "split", "tolerance": 1e-3}})[0] == 200
    first.join(timeout=90)
    for t in storm:
        t.join(timeout=90)
    time.sleep(1.5)
    c0 = viewer_load.cpu_seconds(view.proc.pid)
    time.sleep(2.0)
    busy = (viewer_load.cpu_seconds(view.proc.pid) - c0) / 2.0
    assert busy < 0.3, f"{100 * busy:.0f} % of a core still busy after every client left"
    # The saves that were answered are real PNGs.
    assert results["first"][0] == 200 and results["first"][2][:8] == b"\x89PNG\r\n\x1a\n"


def test_a_client_that_hangs_up_cancels_its_save(view):
    assert view.put(SLOW)[0] == 200
    time.sleep(0.5)
    view.hang_up("/api/save.png?client=gone", 0.3)
    time.sleep(0.5)
    # Its place is free again (the running save was its, now cancelled) and the lane idles.
    status, _, _ = view.put({"render": {"method": "split", "tolerance": 1e-3}})
    assert status == 200
    status, _, png = view.request("GET", "/api/save.png?client=gone", timeout=30)
    assert status == 200 and png[:8] == b"\x89PNG\r\n\x1a\n"


def test_foreign_hosts_and_origins_are_refused_and_headers_are_set(view):
    status, _, body = view.request("GET", "/", headers={"Host": f"evil.example:{view.port}"})
    assert status == 403 and b"evil.example" in body and b"token" not in body
    status, _, _ = view.request("GET", "/api/scene", headers={"Host": f"localhost:{view.port}"})
    assert status == 200
    status, _, _ = view.request("GET", "/api/scene", headers={"Host": f"127.0.0.1:{view.port + 1}"})
    assert status == 403
    before = view.request("GET", "/api/scene")[2]
    patch = json.dumps({"render": {"tolerance": 1e-4}}).encode()
    for origin in ("http://evil.example", "null", f"http://evil.example:{view.port}"):
        status, _, body = view.request("PUT", "/api/scene", patch, {"Origin": origin})
        assert status == 403 and b"origin" in body, (origin, body)
    assert view.request("GET", "/api/scene")[2] == before
    status, _, _ = view.request("PUT", "/api/scene", patch, {"Origin": f"http://127.0.0.1:{view.port}"})
    assert status == 200
    status, h, _ = view.request("GET", "/")
    assert status == 200
    assert h["x-content-type-options"] == "nosniff" and h["referrer-policy"] == "no-referrer"
    csp = h["content-security-policy"]
    assert "frame-ancestors 'self'" in csp and "http://localhost:*" in csp and "*.example" not in csp
    # Errors carry them too.
    assert view.request("GET", "/", headers={"Host": "evil.example"})[1]["x-content-type-options"] == "nosniff"


def test_slow_sockets_are_closed_after_the_header_timeout(view):
    socks = []
    for _ in range(40):
        s = socket.create_connection((view.host, view.port), timeout=20)
        s.sendall(b"GET /api/scene?token=x HTTP/1.1\r\nHost: 127.0.0.1\r\n")  # headers never end
        socks.append(s)
    t = time.perf_counter()
    closed = 0
    for s in socks:
        try:
            while s.recv(4096):
                pass
            closed += 1
        except OSError:
            closed += 1
        s.close()
    assert closed == 40 and time.perf_counter() - t < 16
    assert view.request("GET", "/api/scene", timeout=5)[0] == 200


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_stop_signal_during_a_render_exits_0_within_2_s(view, sig):
    assert view.put(SLOW)[0] == 200
    results = []
    poll = threading.Thread(target=lambda: results.append(view.request("GET", "/api/frame?after=99", timeout=30)))
    poll.start()
    save = threading.Thread(target=lambda: results.append(view.request("GET", "/api/save.png", timeout=30)))
    save.start()
    time.sleep(1.0)
    t = time.perf_counter()
    view.proc.send_signal(sig)
    assert view.proc.wait(timeout=10) == 0
    assert time.perf_counter() - t < 2.0
    poll.join(timeout=5)
    save.join(timeout=5)


def test_load_and_faults(raysplit_cli, tmp_path):
    # 50 clients polling frames while the state changes 30 times a second, ordinary requests,
    # clients hanging up mid-request, Save PNG storms; afterwards the server answers a fresh
    # client within a second, shows the newest state, idles, has not grown, and stops on
    # SIGTERM within 2 s with status 0. (bench/viewer-load.py reports the same run, longer.)
    r = viewer_load.run(raysplit_cli, clients=50, seconds=6, workdir=tmp_path)
    assert r["error_count"] == 0, r["errors"]
    assert r["puts"] > 50 and r["put_errors"] == 0 and r["frames"] > 50, r
    assert r["fresh_client_status"] == 200 and r["fresh_client_ms"] < 1000, r
    assert r["newest_exact_s"] < 10, r
    assert r["cpu_at_rest"] < 0.3, r
    assert r["rss_after_mib"] < 2 * r["rss_idle_mib"], r
    assert r["exit_code"] == 0 and r["exit_ms"] < 2000, r
    assert r["save_200"] > 0, r
