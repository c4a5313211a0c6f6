"""Image error metrics against a reference, per premultiplied channel.

>>> import numpy as np
>>> a = np.zeros((2, 2, 4)); b = a.copy(); b[0, 0, 0] = 0.1
>>> round(max_abs(a, b), 12), round(mse(a, b), 12)
(0.1, 0.000625)
>>> x, frac = rec_curve(a, b, thresholds=[0.01, 1.0])
>>> frac.tolist()
[0.75, 1.0]
"""

from __future__ import annotations

import numpy as np

__all__ = ["max_abs", "mse", "pixel_error", "psnr", "rec_curve"]


def _pair(img, ref):
    a = np.asarray(img, dtype=np.float64)
    b = np.asarray(ref, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"invalid img: shape {a.shape} differs from the reference's {b.shape}")
    return a, b


def pixel_error(img, ref) -> np.ndarray:
    """Per-pixel error: the largest absolute channel difference, shape (H, W)."""
    a, b = _pair(img, ref)
    return np.abs(a - b).max(axis=-1)


def mse(img, ref) -> float:
    """Mean square error over all pixels and channels."""
    a, b = _pair(img, ref)
    return float(np.mean((a - b) ** 2))


def max_abs(img, ref) -> float:
    """Largest absolute difference over all pixels and channels."""
    a, b = _pair(img, ref)
    return float(np.max(np.abs(a - b)))


def psnr(img, ref, peak: float = 1.0) -> float:
    """Peak signal-to-noise ratio in dB (infinite for identical images)."""
    m = mse(img, ref)
    return float("inf") if m == 0 else float(10.0 * np.log10(peak * peak / m))


def rec_curve(img, ref, thresholds=None):
    """Regression error characteristic: for each threshold x, the fraction of pixels whose
    :func:`pixel_error` is ≤ x. Default thresholds: 61 log-spaced values from 1e-6 to 1.
    Returns ``(thresholds, fractions)``."""
    e = pixel_error(img, ref).ravel()
    x = np.logspace(-6, 0, 61) if thresholds is None else np.asarray(thresholds, dtype=np.float64)
    e.sort()
    frac = np.searchsorted(e, x, side="right") / e.size
    return x, frac
