#!/usr/bin/env python3
"""Load and faults against `raysplit view`: many clients polling frames while the state changes,
clients hanging up mid-request, Save PNG storms, then a stop signal during a render.

    python bench/viewer-load.py target/release/raysplit [--clients 50] [--seconds 20] [--json OUT]

Prints a markdown table (requests/s and latency of ordinary requests under load, frames
delivered, saves answered and refused, RSS idle and after, the answer time of a fresh client
afterwards, the exit time on SIGTERM) and the same figures as JSON. The test suite runs `run`
briefly and asserts what must hold (python/tests/test_viewer_faults.py).
"""

from __future__ import annotations

import argparse
import http.client
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

SCENE = {
    "volume": {"type": "marschner_lobb", "n": 64},
    "transfer_function": {
        "type": "peaks",
        "centers": [0.25, 0.5, 0.75],
        "width": 0.05,
        "absorption": [40.0],
        "colors": [[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]],
    },
    "camera": {"type": "orbit", "yaw": 30, "pitch": 25, "width": 384, "height": 384},
    "render": {"method": "split", "tolerance": 1e-3},
}


def rss_kib(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class View:
    """A running `raysplit view` and plain HTTP/1.1 requests to it."""

    def __init__(self, cli: str, scene: dict, workdir: Path):
        path = workdir / "load-scene.json"
        path.write_text(json.dumps(scene))
        self.proc = subprocess.Popen(
            [str(cli), "view", str(path), "--no-browser", "--port", "0"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        line = self.proc.stdout.readline()
        if not line.startswith("raysplit view: http://"):
            raise RuntimeError(
                f"no address: {line!r} {self.proc.stderr.read() if self.proc.poll() is not None else ''}"
            )
        url = line.split(": ", 1)[1].strip()
        base, self.token = url.split("/?token=")
        hostport = base.removeprefix("http://")
        self.host, port = hostport.rsplit(":", 1)
        self.port = int(port)

    def path(self, p: str) -> str:
        return f"{p}{'&' if '?' in p else '?'}token={self.token}"

    def connect(self, timeout: float = 30.0) -> http.client.HTTPConnection:
        return http.client.HTTPConnection(self.host, self.port, timeout=timeout)

    def request(self, method: str, p: str, body=None, headers=None, timeout: float = 30.0, conn=None):
        c = conn or self.connect(timeout)
        try:
            c.request(method, self.path(p), body=body, headers=headers or {})
            r = c.getresponse()
            return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
        finally:
            if conn is None:
                c.close()

    def put(self, patch: dict, timeout: float = 30.0):
        return self.request(
            "PUT", "/api/scene", json.dumps(patch).encode(), {"content-type": "application/json"}, timeout
        )

    def wait_exact(self, version: int, timeout: float = 60.0) -> float:
        """Seconds until the exact frame of `version` arrives."""
        start = time.perf_counter()
        after = 0
        while time.perf_counter() - start < timeout:
            status, h, _ = self.request("GET", f"/api/frame?after={after}", timeout=timeout)
            if status == 204:
                continue
            after = int(h["x-raysplit-frame"])
            if h["x-raysplit-state"] == "exact" and int(h["x-raysplit-version"]) >= version:
                return time.perf_counter() - start
        raise TimeoutError(f"no exact frame of version {version} within {timeout} s")

    def hang_up(self, p: str, after_s: float) -> None:
        """Sends a request and closes the socket after `after_s` without reading the answer."""
        s = socket.create_connection((self.host, self.port), timeout=5)
        try:
            s.sendall(f"GET {self.path(p)} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n\r\n".encode())
            time.sleep(after_s)
        finally:
            s.close()


def percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")


def run(cli: str, clients: int = 50, seconds: float = 20.0, workdir: Path | None = None) -> dict:
    """The load run; returns its figures (times in ms, memory in MiB)."""
    workdir = Path(workdir or tempfile.mkdtemp())
    v = View(cli, SCENE, workdir)
    out: dict = {"clients": clients, "seconds": seconds}
    try:
        version = int(
            v.put({"camera": {"type": "orbit", "yaw": 31, "pitch": 25, "width": 384, "height": 384}})[1][
                "x-raysplit-version"
            ]
        )
        v.wait_exact(version)
        time.sleep(0.5)
        out["rss_idle_mib"] = rss_kib(v.proc.pid) / 1024
        stop = threading.Event()
        lock = threading.Lock()
        counts = {
            "frames": 0,
            "puts": 0,
            "put_errors": 0,
            "hangups": 0,
            "save_200": 0,
            "save_429": 0,
            "save_503": 0,
            "save_other": 0,
        }
        latencies: list[float] = []
        errors: list[str] = []

        def add(key: str, n: int = 1) -> None:
            with lock:
                counts[key] += n

        def poller() -> None:
            conn, after = v.connect(30), 0
            while not stop.is_set():
                try:
                    status, h, _ = v.request("GET", f"/api/frame?after={after}", conn=conn)
                    if status == 200:
                        after = int(h["x-raysplit-frame"])
                        add("frames")
                except (OSError, http.client.HTTPException) as e:
                    errors.append(f"poll: {e!r}")
                    conn.close()
                    conn = v.connect(30)

        def ordinary() -> None:
            conn = v.connect(10)
            while not stop.is_set():
                t = time.perf_counter()
                try:
                    status, _, _ = v.request("GET", random.choice(["/api/scene", "/api/histogram", "/"]), conn=conn)
                    if status != 200:
                        errors.append(f"ordinary: HTTP {status}")
                    with lock:
                        latencies.append(time.perf_counter() - t)
                except (OSError, http.client.HTTPException) as e:
                    errors.append(f"ordinary: {e!r}")
                    conn.close()
                    conn = v.connect(10)

        def changer() -> None:
            i = 0
            while not stop.is_set():
                i += 1
                if i % 25 == 0:
                    patch = {
                        "transfer_function": {"type": "auto", "colormap": random.choice(["bone", "viridis", "gray"])}
                    }
                elif i % 40 == 0:
                    patch = {"render": {"method": "reference"}}
                elif i % 41 == 0:
                    patch = {"render": {"method": "split", "tolerance": 1e-3}}
                else:
                    patch = {"camera": {"type": "orbit", "yaw": 30 + i, "pitch": 25, "width": 384, "height": 384}}
                try:
                    status, _, _ = v.put(patch, timeout=10)
                    add("puts" if status == 200 else "put_errors")
                except (OSError, http.client.HTTPException) as e:
                    errors.append(f"put: {e!r}")
                time.sleep(1 / 30)

        def hanger() -> None:
            while not stop.is_set():
                try:
                    v.hang_up(
                        random.choice(["/api/frame?after=0", "/api/save.png", "/api/save.png?client=gone"]),
                        random.uniform(0, 0.2),
                    )
                    add("hangups")
                except OSError as e:
                    errors.append(f"hang-up: {e!r}")

        def saver(k: int) -> None:
            while not stop.is_set():
                try:
                    status, _, _ = v.request("GET", f"/api/save.png?client=saver{k % 3}", timeout=60)
                except (OSError, http.client.HTTPException) as e:
                    errors.append(f"save: {e!r}")
                    continue
                add({200: "save_200", 429: "save_429", 503: "save_503"}.get(status, "save_other"))
                time.sleep(0.05)

        threads = [threading.Thread(target=poller) for _ in range(clients)]
        threads += [threading.Thread(target=ordinary) for _ in range(4)]
        threads += [threading.Thread(target=changer)]
        threads += [threading.Thread(target=hanger) for _ in range(4)]
        threads += [threading.Thread(target=saver, args=(k,)) for k in range(6)]
        for t in threads:
            t.daemon = True
            t.start()
        time.sleep(seconds)
        stop.set()
        out["rss_load_mib"] = rss_kib(v.proc.pid) / 1024
        # The pollers end with their next frame; the state change below gives them one.
        version = int(
            v.put({"camera": {"type": "orbit", "yaw": 200, "pitch": 10, "width": 384, "height": 384}})[1][
                "x-raysplit-version"
            ]
        )
        for t in threads:
            t.join(timeout=30)
        out.update(counts)
        out["errors"] = errors[:20]
        out["error_count"] = len(errors)
        out["ordinary_requests"] = len(latencies)
        out["ordinary_per_s"] = len(latencies) / seconds
        out["ordinary_p50_ms"] = 1e3 * percentile(latencies, 0.5)
        out["ordinary_p99_ms"] = 1e3 * percentile(latencies, 0.99)
        out["ordinary_max_ms"] = 1e3 * max(latencies, default=float("nan"))
        # Afterwards: a fresh client is answered at once and frames show the newest state.
        t = time.perf_counter()
        status, _, _ = v.request("GET", "/api/scene", timeout=5)
        out["fresh_client_ms"] = 1e3 * (time.perf_counter() - t)
        out["fresh_client_status"] = status
        out["newest_exact_s"] = v.wait_exact(version, timeout=30)
        # Nothing keeps rendering for clients that left (saves of hung-up clients cancelled).
        time.sleep(1.0)
        c0 = cpu_seconds(v.proc.pid)
        time.sleep(2.0)
        out["cpu_at_rest"] = (cpu_seconds(v.proc.pid) - c0) / 2.0
        out["rss_after_mib"] = rss_kib(v.proc.pid) / 1024
        # SIGTERM during a render: a reference render of a larger image is in progress.
        v.put(
            {
                "camera": {"type": "orbit", "yaw": 10, "pitch": 5, "width": 1024, "height": 1024},
                "render": {"method": "reference"},
            }
        )
        time.sleep(0.3)
        t = time.perf_counter()
        v.proc.send_signal(signal.SIGTERM)
        out["exit_code"] = v.proc.wait(timeout=30)
        out["exit_ms"] = 1e3 * (time.perf_counter() - t)
        return out
    finally:
        if v.proc.poll() is None:
            v.proc.kill()
            v.proc.wait()


def markdown(r: dict) -> str:
    rows = [
        ("clients polling frames", f"{r['clients']}"),
        ("load duration", f"{r['seconds']:.0f} s"),
        ("state changes accepted (one in flight, at most 30/s)", f"{r['puts']}"),
        ("frames delivered to pollers", f"{r['frames']}"),
        (
            "ordinary requests (scene, histogram, page)",
            f"{r['ordinary_per_s']:.0f}/s, p50 {r['ordinary_p50_ms']:.1f} ms, p99 {r['ordinary_p99_ms']:.1f} ms, max {r['ordinary_max_ms']:.0f} ms",
        ),
        ("requests hung up mid-way", f"{r['hangups']}"),
        ("Save PNG answered / 429 / 503", f"{r['save_200']} / {r['save_429']} / {r['save_503']}"),
        ("client errors seen", f"{r['error_count']}"),
        ("fresh client afterwards", f"{r['fresh_client_ms']:.1f} ms (HTTP {r['fresh_client_status']})"),
        ("newest state's exact frame afterwards", f"{r['newest_exact_s'] * 1e3:.0f} ms"),
        ("CPU at rest afterwards", f"{100 * r['cpu_at_rest']:.1f} % of a core"),
        (
            "RSS idle → under load → after",
            f"{r['rss_idle_mib']:.0f} → {r['rss_load_mib']:.0f} → {r['rss_after_mib']:.0f} MiB",
        ),
        ("SIGTERM during a render", f"exit {r['exit_code']} after {r['exit_ms']:.0f} ms"),
    ]
    return "\n".join(["| figure | value |", "|---|---|", *[f"| {a} | {b} |" for a, b in rows]])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("cli", help="the raysplit binary (target/release/raysplit)")
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--json", type=Path, help="also write the figures here")
    a = ap.parse_args()
    r = run(a.cli, a.clients, a.seconds)
    print(markdown(r))
    print(json.dumps(r, indent=1))
    if a.json:
        a.json.write_text(json.dumps(r, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
