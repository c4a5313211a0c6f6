import json
import os
import pathlib
import subprocess
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

import raysplit as rs


@pytest.fixture
def peaks_tf():
    return rs.TransferFunction.peaks(
        [0.25, 0.5, 0.75], 0.05, 40.0, [[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]]
    )


@pytest.fixture
def constant_scene():
    """A 4×3×2-vertex constant volume (box [0, 3] × [0, 2] × [0, 1]) and a constant TF."""
    vol = rs.Volume(np.full((2, 3, 4), 0.5, np.float32))
    tf = rs.TransferFunction(density=[0.0, 1.0], absorption=[0.8, 0.8], color=[[0.2, 0.4, 0.6]] * 2)
    return vol, tf


@pytest.fixture(scope="session")
def data_dir():
    """The folder of the real scans: ``RAYSPLIT_DATA``, else ``shared/data`` beside the checkout."""
    env = os.environ.get("RAYSPLIT_DATA")
    return pathlib.Path(env) if env else pathlib.Path(__file__).resolve().parents[3] / "shared" / "data"


@pytest.fixture(scope="session")
def scan(data_dir):
    """``scan(name)``: the real scan's path; skips when it is absent, except in CI (``CI`` set),
    which lays the scans out and where their absence is a failure."""

    def find(name):
        p = data_dir / name
        if not p.exists():
            assert not os.environ.get("CI"), f"{p} missing in CI (set RAYSPLIT_DATA)"
            pytest.skip(f"{p} not present (set RAYSPLIT_DATA to the scans' folder)")
        return p

    return find


@pytest.fixture(scope="session")
def raysplit_cli():
    """The `raysplit` binary cargo built (release if there is one); skips when there is none."""
    root = pathlib.Path(__file__).resolve().parents[2]
    for profile in ("release", "debug"):
        p = root / "target" / profile / "raysplit"
        if p.exists():
            return p
    pytest.skip("the raysplit CLI is not built (cargo build -p raysplit-cli)")


class Server:
    def __init__(self, proc, url):
        self.proc = proc
        self.url = url
        self.base, self.token = url.split("/?token=")

    def api(self, path, token=True):
        sep = "&" if "?" in path else "?"
        return f"{self.base}{path}{sep}token={self.token}" if token else f"{self.base}{path}"

    def request(self, path, method="GET", body=None, token=True):
        req = urllib.request.Request(self.api(path, token), data=body, method=method)
        try:
            with urllib.request.urlopen(req, timeout=60) as r:
                return r.status, dict(r.headers), r.read()
        except urllib.error.HTTPError as e:
            return e.code, dict(e.headers), e.read()

    def scene(self):
        status, _, body = self.request("/api/scene")
        assert status == 200
        return json.loads(body)

    def put(self, patch):
        body = patch if isinstance(patch, bytes) else json.dumps(patch).encode()
        return self.request("/api/scene", "PUT", body)

    def exact_frame(self, version=None, after=0, timeout=120):
        """The first exact frame after `after` (of state `version`, if given)."""
        end = time.time() + timeout
        while time.time() < end:
            status, headers, body = self.request(f"/api/frame?after={after}")
            if status == 204:
                continue
            assert status == 200, body
            h = {k.lower(): v for k, v in headers.items()}
            after = int(h["x-raysplit-frame"])
            if h["x-raysplit-state"] == "exact" and (version is None or int(h["x-raysplit-version"]) == version):
                return after, body
        raise AssertionError("no exact frame")


def _start_view(cmd):
    """Starts `cmd` (a `raysplit view` command line) and waits for the address it prints."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.startswith("raysplit view: http://127.0.0.1:"), (line, proc.stderr.read() if proc.poll() else "")
    return Server(proc, line.split(": ", 1)[1].strip())


@pytest.fixture
def start_view():
    """Starts a `raysplit view` command line and returns a `Server` once it prints its address."""
    return _start_view
