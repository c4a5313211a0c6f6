"""The napari plugin's conversions that need no napari: a layer's look as a TF, with the
volume's background left transparent (the napari step of CI tests the widget itself)."""

import math

import numpy as np
import pytest

import raysplit as rs
from raysplit.napari import tf_from_layer


class Colormap:
    """napari's ``Colormap.map``: (N,) values in [0, 1] → (N, 4) RGBA, here a grey ramp with
    alpha 1."""

    def map(self, t):
        t = np.asarray(t, dtype=np.float64)
        return np.stack([t, t, t, np.ones_like(t)], axis=-1)


class Layer:
    def __init__(self, lo, hi, opacity=1.0):
        self.name = "scan"
        self.contrast_limits = (lo, hi)
        self.opacity = opacity
        self.colormap = Colormap()


def srgb_to_linear(c):
    return c / 12.92 if c <= 0.04045 else ((c + 0.055) / 1.055) ** 2.4


def ct_like():
    """Air in [0, 0.02] (noise) filling most of a 24³ box, a cube of value 1 in its middle."""
    rng = np.random.default_rng(3)
    d = rng.uniform(0.0, 0.02, (24, 24, 24)).astype(np.float32)
    d[8:16, 8:16, 8:16] = 1.0
    return rs.Volume(d)


def test_the_ramp_follows_the_layer():
    tf = tf_from_layer(Layer(0.2, 0.8, opacity=0.5), sigma=4.0)
    assert tf.density[0] == pytest.approx(0.2) and tf.density[-1] == 0.8
    assert tf.sigma(0.2) == 0.0 and tf.sigma(0.8) == pytest.approx(4.0 * 0.5)
    # Linear in between; the colour is the colormap's at (v − lo) / (hi − lo), made linear.
    assert tf.sigma(0.5) == pytest.approx(1.0, rel=1e-9)
    assert tf.rgb(0.8)[0] == pytest.approx(1.0)
    assert tf.rgb(tf.density[2])[0] == pytest.approx(srgb_to_linear(0.25), rel=1e-9)


def test_the_floor_leaves_the_background_transparent():
    vol = ct_like()
    lo, hi = vol.background()
    assert lo == pytest.approx(0.0, abs=1e-6) and 0.02 <= hi < 0.05, (lo, hi)
    layer = Layer(*vol.value_range)  # napari's default limits: the whole range, air included
    fog = tf_from_layer(layer, sigma=2.0, volume=vol)
    clear = tf_from_layer(layer, sigma=2.0, volume=vol, floor=hi)
    assert fog.sigma(0.01) > 0.0
    assert clear.sigma(0.01) == 0.0 and clear.sigma(hi) == 0.0
    assert clear.density[0] == pytest.approx(hi) and clear.sigma(1.0) == pytest.approx(fog.sigma(1.0))
    # The colours still follow the colormap over the contrast limits.
    v, (vmin, vmax) = clear.density[4], vol.value_range
    assert clear.rgb(v)[0] == pytest.approx(srgb_to_linear((v - vmin) / (vmax - vmin)), rel=1e-9)
    # Rendered: a ray through air alone stays clear with the floor, and is fogged without.
    cam = rs.Camera.orthographic(eye=(11.5, 11.5, 60.0), target=(11.5, 11.5, 11.5), up=(0, 1, 0),
                                 view_height=23.0, width=24, height=24)  # fmt: skip
    with_floor = rs.render(vol, clear, cam, tolerance=1e-5)
    without = rs.render(vol, fog, cam, tolerance=1e-5)
    assert with_floor[1, 1, 3] == 0.0 and without[1, 1, 3] > 1e-3
    assert with_floor[12, 12, 3] > 0.5


@pytest.mark.parametrize("floor", [-1.0, 0.2, 0.8, 2.0])
def test_a_floor_outside_the_limits_changes_nothing(floor):
    layer = Layer(0.2, 0.8)
    plain = tf_from_layer(layer, sigma=1.0)
    tf = tf_from_layer(layer, sigma=1.0, floor=floor)
    assert tf.density == plain.density and tf.absorption == plain.absorption


def test_bad_parameters_are_named():
    with pytest.raises(ValueError, match="floor"):
        tf_from_layer(Layer(0.0, 1.0), sigma=1.0, floor=math.nan)
    with pytest.raises(ValueError, match="sigma"):
        tf_from_layer(Layer(0.0, 1.0), sigma=-1.0)
    with pytest.raises(ValueError, match="contrast limits"):
        tf_from_layer(Layer(0.0, math.inf), sigma=1.0)
