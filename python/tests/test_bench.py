"""The evaluation harness keeps working (tiny size; timings are never asserted)."""

import importlib.util
import json
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]
FIXTURE = ROOT / "tests" / "fixtures" / "ct-head-crop.nrrd"


def load_harness():
    """bench/harness.py of this checkout (the harness is not part of the installed package)."""
    spec = importlib.util.spec_from_file_location("harness", ROOT / "bench" / "harness.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


harness = load_harness()


def test_tiny_harness_writes_a_complete_report(tmp_path):
    pytest.importorskip("matplotlib")
    report = harness.run(tmp_path, "tiny", ct=FIXTURE, quiet=True)
    for f in ("report.json", "report.md", "rec_curves.png", "time_vs_step.png", "error_images.png"):
        assert (tmp_path / f).stat().st_size > 0, f
    saved = json.loads((tmp_path / "report.json").read_text())
    rows = saved["marschner_lobb"]["rows"]
    methods = {r["method"] for r in rows}
    assert {"reference", "split adaptive 1e-3", "split simpson-10", "stepping 0.5 voxel"} <= methods
    for r in rows:
        if "mse" in r:
            assert len(r["rec_x"]) == len(r["rec_fraction"]) == 61
            assert 0 <= r["rec_fraction"][0] <= r["rec_fraction"][-1] == 1.0
            if r["method"].startswith("split adaptive"):
                tol = float(r["method"].split()[-1])
                assert r["max_error"] <= tol  # the bound holds in the harness too
    ct = saved["ct"]
    assert ct["rows"][0]["method"] == "reference" and any(r["method"].startswith("stepping") for r in ct["rows"])
    assert "Marschner" in (tmp_path / "report.md").read_text()
    assert report["level"] == "tiny"


def test_vtk_mapping_on_a_constant_volume():
    pytest.importorskip("vtk")
    check = harness.vtk_constant_check()
    want = check["closed_form"]
    for key in ("raysplit", "fixed_point", "gpu"):
        got = check[key]
        # VTK reads back 8-bit colour: within 2/255 of the closed form.
        assert max(abs(a - b) for a, b in zip(got, want)) <= 2 / 255, (key, got, want)


def test_every_level_configures_every_section():
    keys = {level: set(harness.configs(level, None)) for level in ("tiny", "quick", "standard", "full")}
    assert keys["tiny"] == keys["quick"] == keys["standard"] == keys["full"], keys
