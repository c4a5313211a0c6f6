#!/usr/bin/env python3
"""Viewer latency harness (not a test): starts `raysplit view`, drives it as the page does
(camera changes at 60 Hz, one request in flight, the newest state sent) and measures

- input → first preview: a single camera change until the first frame of that state;
- previews per second while dragging (frames shown during a 3 s drag);
- last input → exact: the drag ends, until the exact frame of the last state.

    bench/viewer-latency.py [RAYSPLIT_BINARY] > docs/bench/viewer.md

The CT row needs the scan in ../shared/data beside the checkout.
"""

import json
import math
import pathlib
import signal
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request

ROOT = pathlib.Path(__file__).resolve().parents[1]


class Session:
    def __init__(self, binary, scene):
        self.proc = subprocess.Popen(
            [binary, "view", scene, "--no-browser", "--port", "0"],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        url = self.proc.stdout.readline().split(": ", 1)[1].strip()
        self.base, self.token = url.split("/?token=")

    def call(self, path, body=None):
        sep = "&" if "?" in path else "?"
        req = urllib.request.Request(
            f"{self.base}{path}{sep}token={self.token}", data=body, method="PUT" if body is not None else "GET"
        )
        with urllib.request.urlopen(req, timeout=120) as r:
            return r.status, {k.lower(): v for k, v in r.headers.items()}, r.read()

    def scene(self):
        return json.loads(self.call("/api/scene")[2])

    def put_camera(self, cam):
        """Sends a camera; returns the new state's version."""
        _, h, _ = self.call("/api/scene", json.dumps({"camera": cam}).encode())
        return int(h["x-raysplit-version"])

    def wait(self, after, version, exact):
        """Frames after `after` until one of `version` (exact if asked); returns (frame, time)."""
        while True:
            status, h, _ = self.call(f"/api/frame?after={after}")
            if status == 204:
                continue
            after = int(h["x-raysplit-frame"])
            if int(h["x-raysplit-version"]) >= version and (not exact or h["x-raysplit-state"] == "exact"):
                return after, time.perf_counter()

    def close(self):
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=30)


def turned(cam, angle):
    """`cam` orbited by `angle` radians about +z through its target."""
    e, t = cam["eye"], cam["target"]
    dx, dy = e[0] - t[0], e[1] - t[1]
    c, s = math.cos(angle), math.sin(angle)
    return {**cam, "eye": [t[0] + c * dx - s * dy, t[1] + s * dx + c * dy, e[2]]}


def measure(binary, name, scene_json):
    with tempfile.TemporaryDirectory() as d:
        path = pathlib.Path(d) / "scene.json"
        path.write_text(json.dumps(scene_json))
        s = Session(binary, path)
        try:
            cam = s.scene()["camera"]
            frame, _ = s.wait(0, 1, exact=True)  # warm: volume, masks, tables
            # One input → its first frame (a preview), repeated.
            firsts = []
            for i in range(5):
                t0 = time.perf_counter()
                version = s.put_camera(turned(cam, 0.05 * (i + 1)))
                frame, t1 = s.wait(frame, version, exact=False)
                firsts.append(t1 - t0)
                frame, _ = s.wait(frame, 0, exact=True)
            # A 3 s drag at 60 Hz, one request in flight.
            shown = []
            stop = threading.Event()
            last = {"frame": frame}

            def frames():
                f = last["frame"]
                while not stop.is_set():
                    status, h, _ = s.call(f"/api/frame?after={f}")
                    if status == 200:
                        f = int(h["x-raysplit-frame"])
                        shown.append((time.perf_counter(), h["x-raysplit-state"]))
                last["frame"] = f

            th = threading.Thread(target=frames)
            th.start()
            t_start = time.perf_counter()
            angle = 0.0
            versions = 0
            while time.perf_counter() - t_start < 3.0:
                angle += 0.02
                s.put_camera(turned(cam, angle))
                versions += 1
                time.sleep(1 / 60)
            t_last = time.perf_counter()
            # Wait for the exact frame of the last state.
            while not any(st == "exact" and t > t_last for t, st in shown):
                time.sleep(0.005)
            t_exact = min(t for t, st in shown if st == "exact" and t > t_last)
            stop.set()
            s.put_camera(turned(cam, angle + 0.01))  # wakes the frame thread
            th.join()
            previews = [t for t, st in shown if st == "preview" and t_start <= t <= t_last]
            fps = len(previews) / (t_last - t_start)
            w, h = cam["width"], cam["height"]
            return {
                "scene": name,
                "size": f"{w}×{h}",
                "first_preview_ms": 1e3 * sorted(firsts)[len(firsts) // 2],
                "previews_per_s": fps,
                "exact_after_last_ms": 1e3 * (t_exact - t_last),
                "inputs": versions,
            }
        finally:
            s.close()


def main():
    binary = sys.argv[1] if len(sys.argv) > 1 else str(ROOT / "target" / "release" / "raysplit")
    default = json.loads((ROOT / "examples" / "marschner_lobb.json").read_text())
    rows = [measure(binary, "Marschner–Lobb 128³ (default scene)", default)]
    ct = json.loads((ROOT / "bench" / "scenes" / "ct_head.json").read_text())
    ct_path = (ROOT / "bench" / "scenes" / ct["volume"]["path"]).resolve()
    if ct_path.exists():
        ct["volume"]["path"] = str(ct_path)
        for w, h in ((512, 512), (1024, 768)):
            ct["camera"]["width"], ct["camera"]["height"] = w, h
            rows.append(measure(binary, "CT head (bench/scenes/ct_head.json)", ct))
        # What `raysplit view ct-head.nrrd` opens: the automatic TF and the fitted camera.
        auto = {"volume": {"type": "file", "path": str(ct_path)}, "transfer_function": {"type": "auto"}}
        auto["camera"] = {"type": "orbit", "width": 512, "height": 512}
        rows.append(measure(binary, "CT head as a file (automatic TF)", auto))
    print("| scene | exact size | input → first preview | previews/s while dragging | last input → exact |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['scene']} | {r['size']} | {r['first_preview_ms']:.0f} ms | {r['previews_per_s']:.1f} | "
            f"{r['exact_after_last_ms']:.0f} ms |"
        )
    print()
    print("```json")
    print(json.dumps(rows, indent=1, ensure_ascii=False))
    print("```")


if __name__ == "__main__":
    main()
