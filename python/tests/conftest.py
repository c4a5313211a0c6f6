import pathlib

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
def raysplit_cli():
    """The `raysplit` binary cargo built (release if there is one); skips when there is none."""
    root = pathlib.Path(__file__).resolve().parents[2]
    for profile in ("release", "debug"):
        p = root / "target" / profile / "raysplit"
        if p.exists():
            return p
    pytest.skip("the raysplit CLI is not built (cargo build -p raysplit-cli)")
