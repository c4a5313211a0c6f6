//! `TransferFunction`: the constructors and the TF's evaluation.

use crate::*;

/// A piecewise-linear transfer function: absorption σ ≥ 0 (per world length) and linear RGB
/// colour at control points ``density[0] ≤ … ≤ density[N−1]``, constant outside them. Two
/// points at one position make a step (a jump, right-continuous: at the step value the upper
/// point applies); ``split`` and ``reference`` integrate it exactly.
///
/// >>> import raysplit as rs
/// >>> tf = rs.TransferFunction(density=[0, 1], absorption=[0, 2], color=[[1, 0, 0], [0, 0, 1]])
/// >>> tf.sigma(0.25), tf.rgb(0.5)
/// (0.5, (0.5, 0.0, 0.5))
#[pyclass(module = "raysplit", name = "TransferFunction", frozen)]
#[derive(Clone)]
pub(crate) struct PyTf {
    pub(crate) inner: raysplit::TransferFunction,
}

pub(crate) fn rgb_rows(field: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<[f64; 3]>> {
    let rows: Vec<Vec<f64>> = v.extract().map_err(|_| value_err(field, "expected a sequence of [r, g, b]"))?;
    rows.into_iter()
        .enumerate()
        .map(|(i, r)| {
            r.try_into().map_err(|r: Vec<f64>| value_err(field, format!("row {i} has {} values, expected 3", r.len())))
        })
        .collect()
}

pub(crate) fn floats(field: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    if let Ok(x) = v.extract::<f64>() {
        return Ok(vec![x]);
    }
    v.extract().map_err(|_| value_err(field, "expected a sequence of numbers"))
}

#[pymethods]
impl PyTf {
    #[new]
    #[pyo3(signature = (*, density, absorption, color, opacity_scale=1.0))]
    fn new(
        density: &Bound<'_, PyAny>,
        absorption: &Bound<'_, PyAny>,
        color: &Bound<'_, PyAny>,
        opacity_scale: f64,
    ) -> PyResult<Self> {
        let tf = raysplit::TransferFunction::new(
            floats("tf.density", density)?,
            floats("tf.absorption", absorption)?,
            rgb_rows("tf.color", color)?,
        )
        .and_then(|t| t.with_opacity_scale(opacity_scale))
        .map_err(core_err)?;
        Ok(PyTf { inner: tf })
    }

    /// Merges separate absorption ``[(density, σ), …]`` and colour ``[(density, (r, g, b)), …]``
    /// axes exactly onto the union of their positions.
    #[staticmethod]
    #[pyo3(signature = (*, absorption, color, opacity_scale=1.0))]
    fn from_axes(
        absorption: Vec<(f64, f64)>,
        color: Vec<(f64, (f64, f64, f64))>,
        opacity_scale: f64,
    ) -> PyResult<Self> {
        let c: Vec<(f64, [f64; 3])> = color.into_iter().map(|(d, (r, g, b))| (d, [r, g, b])).collect();
        let tf = raysplit::TransferFunction::from_axes(&absorption, &c)
            .and_then(|t| t.with_opacity_scale(opacity_scale))
            .map_err(core_err)?;
        Ok(PyTf { inner: tf })
    }

    /// The paper's TFs: triangular absorption peaks at ``centers`` with full base ``width``,
    /// height ``absorption`` (one value or one per peak), one colour per peak (or one for all).
    ///
    /// >>> import raysplit as rs
    /// >>> tf = rs.TransferFunction.peaks([0.3, 0.7], 0.1, 10.0, [[1, 0, 0], [0, 1, 0]])
    /// >>> tf.density
    /// [0.25, 0.3, 0.35, 0.6499999999999999, 0.7, 0.75]
    #[staticmethod]
    #[pyo3(signature = (centers, width, absorption, colors, *, opacity_scale=1.0))]
    fn peaks(
        centers: &Bound<'_, PyAny>,
        width: f64,
        absorption: &Bound<'_, PyAny>,
        colors: &Bound<'_, PyAny>,
        opacity_scale: f64,
    ) -> PyResult<Self> {
        let colors = match rgb_rows("peaks.colors", colors) {
            Ok(c) => c,
            Err(_) => vec![triple("peaks.colors", colors)?],
        };
        let tf = raysplit::TransferFunction::peaks(
            &floats("peaks.centers", centers)?,
            width,
            &floats("peaks.absorption", absorption)?,
            &colors,
        )
        .and_then(|t| t.with_opacity_scale(opacity_scale))
        .map_err(core_err)?;
        Ok(PyTf { inner: tf })
    }

    /// The automatic TF of ``volume`` (what ``raysplit render VOLUME-FILE`` shows): a
    /// ``colormap`` ramp (a built-in name) between robust percentiles of its histogram, the
    /// dominant background peak (a CT's air) left out, absorption rising with value to 16 / (box diagonal).
    ///
    /// >>> import raysplit as rs
    /// >>> tf = rs.TransferFunction.auto(rs.marschner_lobb(16))
    /// >>> len(tf.density), tf.absorption[0]
    /// (9, 0.0)
    #[staticmethod]
    #[pyo3(signature = (volume, colormap="viridis", *, opacity_scale=1.0))]
    fn auto(py: Python<'_>, volume: &PyVolume, colormap: &str, opacity_scale: f64) -> PyResult<Self> {
        let tf = py
            .detach(|| raysplit::TransferFunction::auto(&volume.inner, colormap))
            .and_then(|t| t.with_opacity_scale(opacity_scale))
            .map_err(core_err)?;
        Ok(PyTf { inner: tf })
    }

    /// :meth:`auto` from what it reads of a volume, for one no process holds whole:
    /// ``counts``, the histogram of its values in 1024 equal bins over ``range`` = (lo, hi),
    /// the non-NaN value range (bin ``min(⌊(v − lo)·1024/(hi − lo)⌋, 1023)``, as the volume
    /// counts it), and ``bounds``, its world box ((x0, y0, z0), (x1, y1, z1)). Counted part by
    /// part, it gives the TF :meth:`auto` gives for the whole volume.
    ///
    /// >>> import numpy as np, raysplit as rs
    /// >>> v = np.random.default_rng(0).random((8, 9, 10))
    /// >>> vol = rs.Volume(v)
    /// >>> lo, hi = vol.value_range
    /// >>> counts = np.bincount(np.minimum(((v.ravel() - lo) * (1024 / (hi - lo))).astype(int), 1023), minlength=1024)
    /// >>> rs.TransferFunction.auto_from_histogram(counts, (lo, hi), vol.bounds).density == rs.TransferFunction.auto(vol).density
    /// True
    #[staticmethod]
    #[pyo3(signature = (counts, range, bounds, colormap="viridis", *, opacity_scale=1.0))]
    fn auto_from_histogram(
        counts: Vec<u64>,
        range: (f64, f64),
        bounds: ([f64; 3], [f64; 3]),
        colormap: &str,
        opacity_scale: f64,
    ) -> PyResult<Self> {
        let tf = raysplit::TransferFunction::auto_from_histogram(&counts, range, bounds, colormap)
            .and_then(|t| t.with_opacity_scale(opacity_scale))
            .map_err(core_err)?;
        Ok(PyTf { inner: tf })
    }

    /// A TF from a colormap sampled at ``samples`` points over ``range`` = (lo, hi) in data
    /// units, with absorption ramping linearly from ``absorption[0]`` at lo to
    /// ``absorption[1]`` at hi. The built-in maps (viridis, magma, inferno, plasma, cividis,
    /// gray, bone) need nothing else; any other name is looked up in matplotlib.
    #[staticmethod]
    #[pyo3(signature = (name, *, range, absorption=(0.0, 1.0), samples=32, opacity_scale=1.0))]
    fn from_colormap(
        py: Python<'_>,
        name: &str,
        range: (f64, f64),
        absorption: (f64, f64),
        samples: i64,
        opacity_scale: f64,
    ) -> PyResult<Self> {
        let samples = count("samples", samples)?;
        if samples < 2 {
            return Err(value_err("samples", format!("{samples}: at least 2")));
        }
        if !(range.0.is_finite() && range.1.is_finite() && range.0 < range.1) {
            return Err(value_err("range", format!("{range:?}: need finite lo < hi")));
        }
        let ws: Vec<f64> = (0..samples).map(|i| i as f64 / (samples - 1) as f64).collect();
        let color: Vec<[f64; 3]> = match raysplit::Colormap::get(name) {
            Ok(c) => ws.iter().map(|&w| c.linear(w)).collect(),
            Err(_) => {
                let mpl = py.import("matplotlib").map_err(|_| {
                    pyo3::exceptions::PyImportError::new_err(format!(
                        "{name:?} is not a built-in colormap ({}); other names need matplotlib (pip install matplotlib)",
                        raysplit::colormap::NAMES.join(", ")
                    ))
                })?;
                let cmap = mpl
                    .getattr("colormaps")?
                    .get_item(name)
                    .map_err(|_| value_err("name", format!("{name:?} is not a built-in or matplotlib colormap")))?;
                ws.iter()
                    .map(|&w| {
                        let rgba: (f64, f64, f64, f64) = cmap.call1((w,))?.extract()?;
                        // matplotlib colours are sRGB; the TF's are linear.
                        Ok([rgba.0, rgba.1, rgba.2].map(srgb_to_linear))
                    })
                    .collect::<PyResult<_>>()?
            }
        };
        let density = ws.iter().map(|w| range.0 + w * (range.1 - range.0)).collect();
        let absn = ws.iter().map(|w| absorption.0 + w * (absorption.1 - absorption.0)).collect();
        let tf = raysplit::TransferFunction::new(density, absn, color)
            .and_then(|t| t.with_opacity_scale(opacity_scale))
            .map_err(core_err)?;
        Ok(PyTf { inner: tf })
    }

    /// Control-point positions.
    #[getter]
    fn density(&self) -> Vec<f64> {
        self.inner.density().to_vec()
    }
    /// Absorption at the control points (before ``opacity_scale``).
    #[getter]
    fn absorption(&self) -> Vec<f64> {
        self.inner.absorption().to_vec()
    }
    /// Colours at the control points.
    #[getter]
    fn color(&self) -> Vec<(f64, f64, f64)> {
        self.inner.color().iter().map(|c| (c[0], c[1], c[2])).collect()
    }
    /// The factor on σ.
    #[getter]
    fn opacity_scale(&self) -> f64 {
        self.inner.opacity_scale()
    }
    /// σ(v), ``opacity_scale`` included.
    fn sigma(&self, v: f64) -> f64 {
        self.inner.sigma(v)
    }
    /// c(v).
    fn rgb(&self, v: f64) -> (f64, f64, f64) {
        let c = self.inner.rgb(v);
        (c[0], c[1], c[2])
    }
    fn __repr__(&self) -> String {
        format!("TransferFunction(points={}, opacity_scale={})", self.inner.density().len(), self.inner.opacity_scale())
    }
}

pub(crate) fn srgb_to_linear(x: f64) -> f64 {
    if x <= 0.04045 {
        x / 12.92
    } else {
        ((x + 0.055) / 1.055).powf(2.4)
    }
}
