"""Process-level behaviour: GIL release, Ctrl-C, CLI ↔ Python parity, docs and the stub."""

import ast
import doctest
import inspect
import json
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import raysplit as rs
from raysplit import _raysplit

ROOT = pathlib.Path(__file__).resolve().parents[2]


def test_cli_and_python_give_the_same_image(tmp_path, raysplit_cli):
    out = tmp_path / "cli.npy"
    subprocess.run([raysplit_cli, "render", "--size", "40x30", "-q", "-o", out], check=True, capture_output=True)
    vol, tf, cam, opts = rs.load_scene(None, size=(40, 30))
    img = rs.render(vol, tf, cam, **opts)
    np.testing.assert_array_equal(np.load(out), img)
    assert img[..., 3].max() > 0.1


@pytest.mark.parametrize(
    "render",
    [
        {"shading": True},
        {"method": "isosurfaces", "isovalues": [0.3, 0.6], "iso_colors": [[1, 0.5, 0.2, 0.4], [0.2, 0.5, 1, 0.8]]},
        {"method": "preintegrated", "table_size": 64, "step": 0.5},
        {"method": "scale_invariant", "si_stepping": True, "step": 0.5},
    ],
)
def test_load_scene_carries_every_render_option(tmp_path, raysplit_cli, render):
    # Python's render(**options) of a scene gives the CLI's image of it: the options dict holds
    # shading, isosurfaces, table size and si_stepping too, not only method and ε.
    scene = json.loads((ROOT / "examples" / "marschner_lobb.json").read_text())
    scene["volume"]["n"] = 24
    scene["render"] = render
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    out = tmp_path / "cli.npy"
    subprocess.run([raysplit_cli, "render", path, "--size", "24x20", "-q", "-o", out], check=True)
    vol, tf, cam, opts = rs.load_scene(path, size=(24, 20))
    np.testing.assert_array_equal(np.load(out), rs.render(vol, tf, cam, **opts))


def test_scene_file_round_trip():
    vol, _tf, cam, opts = rs.load_scene(ROOT / "examples" / "marschner_lobb.json", size=(8, 8))
    assert vol.shape == (128, 128, 128) and cam.width == 8 and opts["method"] == "split"
    with pytest.raises(OSError, match="no/such"):
        rs.load_scene("/no/such/scene.json")


def test_render_releases_the_gil():
    vol = rs.marschner_lobb(48)
    tf = rs.TransferFunction.peaks([0.5], 0.05, 40.0, [1, 1, 1])
    cam = rs.Camera.orbit(vol, width=200, height=200)
    ticks = 0
    done = threading.Event()

    def work():
        rs.render(vol, tf, cam, method="stepping", step=0.05, threads=1)
        done.set()

    t = threading.Thread(target=work)
    t.start()
    while not done.is_set():
        ticks += 1
        time.sleep(0.001)
    t.join()
    assert ticks > 20, "the main thread could not run while rendering"


def test_ctrl_c_interrupts_a_long_render():
    # A shell that starts jobs in the background leaves SIGINT ignored, and Python then keeps
    # it ignored: install the interactive handler explicitly, as an interactive session has it.
    code = (
        "import raysplit as rs, signal, sys\n"
        "signal.signal(signal.SIGINT, signal.default_int_handler)\n"
        "vol = rs.marschner_lobb(64)\n"
        "tf = rs.TransferFunction.peaks([0.5], 0.05, 40.0, [1, 1, 1])\n"
        "cam = rs.Camera.orbit(vol, width=2000, height=2000)\n"
        "print('ready', flush=True)\n"
        "try:\n"
        "    rs.render(vol, tf, cam, method='stepping', step=0.001)\n"
        "except KeyboardInterrupt:\n"
        "    print('interrupted', flush=True)\n"
        "    sys.exit(3)\n"
        "sys.exit(0)\n"
    )
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    time.sleep(0.5)
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    try:
        rc = p.wait(timeout=30)
    finally:
        p.kill()
    assert rc == 3, "render was not interrupted by SIGINT"
    assert "interrupted" in p.stdout.read()
    assert time.monotonic() - t0 < 10


def test_docstring_examples():
    finder = doctest.DocTestFinder()
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    objs = [rs, rs.metrics] + [getattr(_raysplit, n) for n in dir(_raysplit) if not n.startswith("_")]
    found = 0
    for obj in objs:
        globs = dict(vars(obj)) if inspect.ismodule(obj) else {}
        for test in finder.find(obj, name=getattr(obj, "__name__", repr(obj)), globs=globs):
            if test.examples:
                found += 1
                runner.run(test)
        if inspect.isclass(obj):
            for name, member in vars(obj).items():
                doc = getattr(member, "__doc__", None)
                if doc and ">>>" in doc and not name.startswith("__"):
                    test = doctest.DocTestParser().get_doctest(doc, {}, f"{obj.__name__}.{name}", None, 0)
                    found += 1
                    runner.run(test)
    assert found >= 8
    assert runner.failures == 0, f"{runner.failures} docstring example(s) failed"


def _stub():
    path = pathlib.Path(rs.__file__).with_name("_raysplit.pyi")
    return ast.parse(path.read_text())


def test_stub_matches_compiled_module():
    tree = _stub()
    stub_funcs = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    stub_classes = {n.name: n for n in tree.body if isinstance(n, ast.ClassDef)}
    stub_vars = {
        n.target.id
        for n in tree.body
        if isinstance(n, ast.AnnAssign) and not (isinstance(n.annotation, ast.Name) and n.annotation.id == "TypeAlias")
    }
    public = {n for n in dir(_raysplit) if not n.startswith("_")}
    stubbed = set(stub_funcs) | set(stub_classes) | stub_vars
    assert public == {n for n in stubbed if not n.startswith("_")}
    # Private classes the package's Python code uses (the viewer's core) are stubbed too.
    assert all(hasattr(_raysplit, n) for n in stubbed)
    for name, node in stub_funcs.items():
        params = [a.arg for a in node.args.args + node.args.kwonlyargs]
        assert params == list(inspect.signature(getattr(_raysplit, name)).parameters), name
    for name, node in stub_classes.items():
        cls = getattr(_raysplit, name)
        members = {n.name: n for n in node.body if isinstance(n, ast.FunctionDef)}
        actual = {n for n in vars(cls) if not n.startswith("_")}
        assert set(members) - {"__init__"} == actual, name
        for mname, m in members.items():
            if mname == "__init__" or any(isinstance(d, ast.Name) and d.id == "property" for d in m.decorator_list):
                continue
            params = [a.arg for a in m.args.args + m.args.kwonlyargs if a.arg != "self"]
            actual_params = [p for p in inspect.signature(getattr(cls, mname)).parameters if p != "self"]
            assert params == actual_params, f"{name}.{mname}"
        init = members.get("__init__")
        if init is not None:
            params = [a.arg for a in init.args.args + init.args.kwonlyargs if a.arg != "self"]
            assert params == list(inspect.signature(cls).parameters), f"{name}.__init__"
    assert pathlib.Path(rs.__file__).with_name("py.typed").exists()


def test_quickstart_example_runs(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run(
        [sys.executable, ROOT / "examples" / "quickstart.py"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stderr
    assert "split 1e-3" in r.stdout and (tmp_path / "quickstart.png").exists()


def test_example_scenes_follow_the_schema_and_load():
    jsonschema = pytest.importorskip("jsonschema")
    schema = json.loads((ROOT / "docs" / "scene.schema.json").read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    scenes = sorted((ROOT / "examples").glob("*.json")) + sorted((ROOT / "bench" / "scenes").glob("*.json"))
    assert len(scenes) >= 6
    for p in scenes:
        jsonschema.validate(json.loads(p.read_text()), schema)
        if "shared/data" in p.read_text() and not (ROOT.parent / "shared" / "data").exists():
            continue
        _vol, _tf, cam, opts = rs.load_scene(p, size=(4, 4))
        assert cam.width == 4 and opts["method"] in rs.METHODS
    # The schema rejects what the loader rejects.
    bad = {
        "volume": {"type": "marschner_lobb"},
        "transfer_function": {
            "type": "peaks",
            "centers": [0.5],
            "width": 0.1,
            "absorption": [1],
            "colors": [[1, 1, 1]],
        },
        "rendr": {},
    }
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(bad, schema)


def test_gpu_probe_keeps_driver_chatter_out_of_the_terminal():
    # On a headless machine without XDG_RUNTIME_DIR, Mesa's Vulkan layer makes libwayland print
    # an error while adapters are enumerated; the user must not see it unless RAYSPLIT_LOG asks.
    env = {k: v for k, v in os.environ.items() if k not in ("XDG_RUNTIME_DIR", "RAYSPLIT_LOG")}
    code = "import raysplit as rs\ntry:\n    print(rs.gpu_info())\nexcept RuntimeError as e:\n    print('no GPU:', e)"
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stderr
    if r.stdout.startswith("no GPU") and os.environ.get("RAYSPLIT_REQUIRE_GPU"):
        pytest.fail(r.stdout)
    assert "XDG_RUNTIME_DIR" not in r.stderr and r.stderr.strip() == "", r.stderr


def test_ci_runs_the_python_tests_on_the_installed_package_without_rust():
    """CI installs the wheel and runs these tests with no cargo on PATH (scripts/test.sh): the
    package must work as a user without a Rust toolchain has it."""
    if not os.environ.get("CI"):
        pytest.skip("checked in CI, where the wheel is installed")
    assert shutil.which("cargo") is None, "cargo is on PATH during the Python tests"
    assert "site-packages" in pathlib.Path(rs.__file__).parts, rs.__file__
    assert shutil.which("raysplit"), "the wheel's console script is missing"
