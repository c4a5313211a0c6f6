//! PyO3 glue: the `raysplit._raysplit` extension module. No numerics here — every call
//! converts arguments, releases the GIL, calls the core and maps errors in one place
//! (`core_err`, `io_err`), like polars' `enter_polars`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use numpy::{Element, PyArray1, PyArray2, PyArray3, PyArrayMethods, PyUntypedArrayMethods};
use pyo3::exceptions::{PyKeyboardInterrupt, PyOSError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{IntoPyDict, PyDict};

use raysplit::{Error, Projection, Quadrature, RenderControl, RenderOptions, VolumeData, VoxelBuffer};
use raysplit_gpu::{Gpu, GpuError};
use raysplit_io::IoError;

mod buffer;
use buffer::NumpyBuffer;

/// Maps a core error to a Python exception: bad arguments → ValueError, a cancelled render
/// → KeyboardInterrupt.
fn core_err(e: Error) -> PyErr {
    match e {
        Error::InvalidArgument { .. } => PyValueError::new_err(e.to_string()),
        Error::Cancelled => PyKeyboardInterrupt::new_err("render cancelled"),
    }
}

/// Maps a file error: the file's fault → OSError, valid file with invalid content → ValueError.
fn io_err(e: IoError) -> PyErr {
    match e {
        IoError::Invalid { .. } => PyValueError::new_err(e.to_string()),
        _ => PyOSError::new_err(e.to_string()),
    }
}

/// Maps a GPU backend error: bad or unsupported arguments and device limits → ValueError,
/// no adapter or a failing device → RuntimeError.
fn gpu_err(e: GpuError) -> PyErr {
    match e {
        GpuError::Core(e) => core_err(e),
        GpuError::Limit { .. } | GpuError::Unsupported { .. } => PyValueError::new_err(e.to_string()),
        GpuError::NoAdapter(_) | GpuError::Device(_) => PyRuntimeError::new_err(e.to_string()),
    }
}

fn value_err(field: &str, reason: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("invalid {field}: {reason}"))
}

/// A count or index from a Python int: taken as i64 so that a negative one is a ValueError
/// naming the argument (an unsigned parameter would raise an OverflowError naming nothing).
fn count(field: &str, v: i64) -> PyResult<usize> {
    usize::try_from(v).map_err(|_| value_err(field, format!("{v}: must be ≥ 0")))
}

/// Runs `work` with the GIL released on a worker thread while this thread watches for
/// signals; Ctrl-C cancels the render and raises KeyboardInterrupt.
fn interruptible<R: Send>(py: Python<'_>, work: impl FnOnce(&RenderControl<'_>) -> PyResult<R> + Send) -> PyResult<R> {
    let cancel_flag = AtomicBool::new(false);
    let cancel = &cancel_flag;
    let mut signal: Option<PyErr> = None;
    let joined = py.detach(|| {
        let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
        std::thread::scope(|s| {
            let handle = s.spawn(move || {
                let r = work(&RenderControl { cancel: Some(cancel), progress: None });
                let _ = done_tx.send(());
                r
            });
            // Wake as soon as the work ends (or its thread panics and drops the sender); every
            // 10 ms in between, look for Ctrl-C.
            while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) = done_rx.recv_timeout(Duration::from_millis(10))
            {
                if signal.is_none() {
                    if let Err(e) = Python::attach(|py| py.check_signals()) {
                        signal = Some(e);
                        cancel.store(true, Ordering::Relaxed);
                    }
                }
            }
            handle.join()
        })
    });
    if let Some(e) = signal {
        return Err(e);
    }
    match joined {
        Ok(r) => r,
        Err(_) => Err(PyRuntimeError::new_err("internal error: the render thread panicked (please report this)")),
    }
}

// ---------------------------------------------------------------------------------------------
// Volume

/// A scalar volume: values at grid vertices, numpy shape (nz, ny, nx), x fastest.
///
/// ``Volume(data, *, spacing=(1, 1, 1), origin=(0, 0, 0), nan_value=None)``. ``data`` is any
/// numeric array of 3 dimensions. C-contiguous arrays of uint8, uint16, int16, float32 or
/// float64 in native byte order are used without a copy (the volume keeps a reference; do not
/// modify the array while rendering). Other layouts are copied to C order; other dtypes are
/// converted: bool → uint8, int8 → int16, float16 → float32, wider integers → float64.
/// ``spacing`` and ``origin`` are given in (x, y, z) order. NaN values are missing data: every
/// cell with a NaN corner is transparent (``nan_count`` says how many there are), unless
/// ``nan_value`` replaces them (a copy); ±inf is an error.
///
/// >>> import numpy as np, raysplit as rs
/// >>> v = rs.Volume(np.zeros((4, 5, 6), np.uint16), spacing=(1.0, 1.0, 2.0))
/// >>> v.shape, v.dtype, v.bounds
/// ((4, 5, 6), 'uint16', ((0.0, 0.0, 0.0), (5.0, 4.0, 6.0)))
#[pyclass(module = "raysplit", name = "Volume", frozen)]
pub struct PyVolume {
    inner: raysplit::Volume,
    array: Py<PyAny>,
    copied: bool,
}

fn native_dtype(py: Python<'_>, data: &Bound<'_, PyAny>) -> PyResult<&'static str> {
    let dtype = data.getattr("dtype")?;
    let kind: String = dtype.getattr("kind")?.extract()?;
    let size: usize = dtype.getattr("itemsize")?.extract()?;
    let _ = py;
    Ok(match (kind.as_str(), size) {
        ("b", _) | ("u", 1) => "uint8",
        ("u", 2) => "uint16",
        ("i", 1 | 2) => "int16",
        ("f", 2 | 4) => "float32",
        ("f", 8) | ("u" | "i", 4 | 8) => "float64",
        _ => {
            let name: String = dtype.str()?.extract()?;
            return Err(value_err("volume.data", format!("dtype {name} is not numeric (use integer or float data)")));
        }
    })
}

fn lend<T: Element + Send + Sync + 'static>(arr: &Bound<'_, PyAny>) -> PyResult<Arc<dyn VoxelBuffer<T>>> {
    let a = arr.cast::<PyArray3<T>>().map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(Arc::new(NumpyBuffer::new(a)?))
}

impl PyVolume {
    /// Wraps a C-contiguous native-dtype 3-D numpy array without copying it.
    fn from_array(array: Bound<'_, PyAny>, spacing: [f64; 3], origin: [f64; 3], copied: bool) -> PyResult<Self> {
        let shape: Vec<usize> = array.getattr("shape")?.extract()?;
        let dims = [shape[2], shape[1], shape[0]];
        let dtype: String = array.getattr("dtype")?.getattr("name")?.extract()?;
        let data = match dtype.as_str() {
            "uint8" => VolumeData::U8(lend::<u8>(&array)?),
            "uint16" => VolumeData::U16(lend::<u16>(&array)?),
            "int16" => VolumeData::I16(lend::<i16>(&array)?),
            "float32" => VolumeData::F32(lend::<f32>(&array)?),
            _ => VolumeData::F64(lend::<f64>(&array)?),
        };
        let inner = array.py().detach(|| raysplit::Volume::new(data, dims, spacing, origin)).map_err(core_err)?;
        Ok(PyVolume { inner, array: array.unbind(), copied })
    }

    /// This volume with NaN replaced by `value` (a copy when there are any).
    fn replace_nan(self, py: Python<'_>, value: f64) -> PyResult<Self> {
        if self.inner.nan_count() == 0 {
            // Validates the value all the same.
            self.inner.clone().with_nan_value(value).map_err(core_err)?;
            return Ok(self);
        }
        let vol = py.detach(|| self.inner.clone().with_nan_value(value)).map_err(core_err)?;
        let mut out = PyVolume::from_core(py, vol)?;
        out.copied = true;
        Ok(out)
    }

    /// Hands a core volume's memory to numpy (no copy when the core owns it alone).
    pub(crate) fn from_core(py: Python<'_>, vol: raysplit::Volume) -> PyResult<Self> {
        let [nz, ny, nx] = vol.shape();
        let (spacing, origin) = (vol.spacing(), vol.origin());
        fn to_np<'py, T: Element + Copy + Send + Sync>(
            py: Python<'py>,
            mut buf: Arc<dyn VoxelBuffer<T>>,
            shape: [usize; 3],
        ) -> PyResult<Bound<'py, PyAny>> {
            // The sole owner of a vector hands it to numpy; anything else is copied.
            let v = Arc::get_mut(&mut buf).and_then(|b| b.take_vec()).unwrap_or_else(|| buf.voxels().to_vec());
            drop(buf);
            Ok(PyArray1::from_vec(py, v).reshape(shape)?.into_any())
        }
        let shape = [nz, ny, nx];
        let arr = match vol.into_data() {
            VolumeData::U8(b) => to_np(py, b, shape)?,
            VolumeData::U16(b) => to_np(py, b, shape)?,
            VolumeData::I16(b) => to_np(py, b, shape)?,
            VolumeData::F32(b) => to_np(py, b, shape)?,
            VolumeData::F64(b) => to_np(py, b, shape)?,
        };
        PyVolume::from_array(arr, spacing, origin, false)
    }
}

fn triple(field: &str, v: &Bound<'_, PyAny>) -> PyResult<[f64; 3]> {
    let x: Vec<f64> = v.extract().map_err(|_| value_err(field, "expected 3 numbers"))?;
    x.try_into().map_err(|x: Vec<f64>| value_err(field, format!("expected 3 numbers, got {}", x.len())))
}

#[pymethods]
impl PyVolume {
    #[new]
    #[pyo3(signature = (data, *, spacing=None, origin=None, nan_value=None))]
    fn new(
        py: Python<'_>,
        data: &Bound<'_, PyAny>,
        spacing: Option<&Bound<'_, PyAny>>,
        origin: Option<&Bound<'_, PyAny>>,
        nan_value: Option<f64>,
    ) -> PyResult<Self> {
        let np = py.import("numpy")?;
        let arr = if data.hasattr("dtype")? { data.clone() } else { np.call_method1("asarray", (data,))? };
        let ndim: usize = arr.getattr("ndim")?.extract()?;
        if ndim != 3 {
            let shape = arr.getattr("shape")?.str()?.to_string();
            return Err(value_err(
                "volume.data",
                format!("expected a 3-D array of shape (nz, ny, nx), got shape {shape}"),
            ));
        }
        let dtype = native_dtype(py, &arr)?;
        let conv = np.call_method("ascontiguousarray", (&arr,), Some(&[("dtype", dtype)].into_py_dict(py)?))?;
        let copied = !conv.is(&arr);
        let spacing = spacing.map(|s| triple("volume.spacing", s)).transpose()?.unwrap_or([1.0; 3]);
        let origin = origin.map(|s| triple("volume.origin", s)).transpose()?.unwrap_or([0.0; 3]);
        let vol = PyVolume::from_array(conv, spacing, origin, copied)?;
        match nan_value {
            Some(v) => vol.replace_nan(py, v),
            None => Ok(vol),
        }
    }

    /// Loads a volume file (by extension: NRRD, NIfTI, ``.npy``, raw + JSON, cvol, dat, TIFF)
    /// or a DICOM series (a folder, or one multi-frame file). Header orientations are applied:
    /// the array's axes run along +x, +y, +z of RAS+ for anatomical data. ``series`` picks one
    /// of several DICOM series in a folder (SeriesInstanceUID or SeriesNumber). Spacing and
    /// origin override the file's; ``nan_value`` replaces NaN voxels.
    #[staticmethod]
    #[pyo3(signature = (path, *, series=None, spacing=None, origin=None, nan_value=None))]
    fn load(
        py: Python<'_>,
        path: std::path::PathBuf,
        series: Option<String>,
        spacing: Option<&Bound<'_, PyAny>>,
        origin: Option<&Bound<'_, PyAny>>,
        nan_value: Option<f64>,
    ) -> PyResult<Self> {
        let spacing = spacing.map(|s| triple("volume.spacing", s)).transpose()?;
        let origin = origin.map(|s| triple("volume.origin", s)).transpose()?;
        let vol = py
            .detach(|| raysplit_io::scene::load_volume_from(&path, series.as_deref(), spacing, origin))
            .map_err(io_err)?;
        let vol = match nan_value {
            Some(v) => vol.with_nan_value(v).map_err(core_err)?,
            None => vol,
        };
        PyVolume::from_core(py, vol)
    }

    /// How many voxels are NaN (missing data: the cells they touch are transparent).
    #[getter]
    fn nan_count(&self) -> usize {
        self.inner.nan_count()
    }

    /// The values as a read-only numpy array of the native dtype, shape (nz, ny, nx).
    #[getter]
    fn data<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let view = self.array.bind(py).call_method0("view")?;
        view.call_method("setflags", (), Some(&[("write", false)].into_py_dict(py)?))?;
        Ok(view)
    }
    /// numpy shape (nz, ny, nx).
    #[getter]
    fn shape(&self) -> (usize, usize, usize) {
        let [a, b, c] = self.inner.shape();
        (a, b, c)
    }
    /// Vertex spacing (sx, sy, sz).
    #[getter]
    fn spacing(&self) -> (f64, f64, f64) {
        let [a, b, c] = self.inner.spacing();
        (a, b, c)
    }
    /// World position of vertex (0, 0, 0), (x, y, z).
    #[getter]
    fn origin(&self) -> (f64, f64, f64) {
        let [a, b, c] = self.inner.origin();
        (a, b, c)
    }
    /// numpy dtype name of the storage.
    #[getter]
    fn dtype(&self) -> &'static str {
        self.inner.dtype().name()
    }
    /// (min, max) of the values that are not NaN.
    #[getter]
    fn value_range(&self) -> (f64, f64) {
        self.inner.value_range()
    }
    /// World box ((x0, y0, z0), (x1, y1, z1)) from vertex 0 to vertex n−1.
    #[getter]
    fn bounds(&self) -> ((f64, f64, f64), (f64, f64, f64)) {
        let (lo, hi) = self.inner.bounds();
        ((lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2]))
    }
    /// True when the constructor had to copy or convert the input array.
    #[getter]
    fn copied(&self) -> bool {
        self.copied
    }
    fn __repr__(&self) -> String {
        let (s, o) = (self.inner.spacing(), self.inner.origin());
        let [nz, ny, nx] = self.inner.shape();
        format!(
            "Volume(shape=({nz}, {ny}, {nx}), dtype={}, spacing=({}, {}, {}), origin=({}, {}, {}))",
            self.inner.dtype().name(),
            s[0],
            s[1],
            s[2],
            o[0],
            o[1],
            o[2]
        )
    }
}

/// The Marschner–Lobb test volume: ``n`` vertices per axis on [−1, 1]³, float32.
///
/// >>> import raysplit as rs
/// >>> v = rs.marschner_lobb(5)
/// >>> round(float(v.data[2, 2, 2]), 6)
/// 0.6
#[pyfunction]
#[pyo3(signature = (n, *, fm=6.0, alpha=0.25))]
fn marschner_lobb(py: Python<'_>, n: i64, fm: f64, alpha: f64) -> PyResult<PyVolume> {
    let n = count("n", n)?;
    let vol = py.detach(|| raysplit::marschner_lobb(n, fm, alpha)).map_err(core_err)?;
    PyVolume::from_core(py, vol)
}

// ---------------------------------------------------------------------------------------------
// Transfer function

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
pub struct PyTf {
    inner: raysplit::TransferFunction,
}

fn rgb_rows(field: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<[f64; 3]>> {
    let rows: Vec<Vec<f64>> = v.extract().map_err(|_| value_err(field, "expected a sequence of [r, g, b]"))?;
    rows.into_iter()
        .enumerate()
        .map(|(i, r)| {
            r.try_into().map_err(|r: Vec<f64>| value_err(field, format!("row {i} has {} values, expected 3", r.len())))
        })
        .collect()
}

fn floats(field: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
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
    /// dominant background bin left out, absorption rising with value to 16 / (box diagonal).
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

fn srgb_to_linear(x: f64) -> f64 {
    if x <= 0.04045 {
        x / 12.92
    } else {
        ((x + 0.055) / 1.055).powf(2.4)
    }
}

// ---------------------------------------------------------------------------------------------
// Camera

type Tuple3 = (f64, f64, f64);
type Rays3<'py> = Bound<'py, PyArray3<f64>>;

/// A look-at camera. Row 0 of the image is the top; pixel (x, y)'s ray passes through its
/// centre. ``Camera(*, eye, target, up=(0, 0, 1), fov_y=45.0, width=512, height=512)``.
///
/// >>> import raysplit as rs
/// >>> cam = rs.Camera(eye=(0, 0, 5), target=(0, 0, 0), up=(0, 1, 0), width=3, height=3)
/// >>> o, d = cam.ray(1, 1)
/// >>> [round(x, 12) for x in d]
/// [0.0, 0.0, -1.0]
#[pyclass(module = "raysplit", name = "Camera", frozen)]
#[derive(Clone)]
pub struct PyCamera {
    inner: raysplit::Camera,
}

#[pymethods]
impl PyCamera {
    #[new]
    #[pyo3(signature = (*, eye, target, up=None, fov_y=45.0, width=512, height=512))]
    fn new(
        eye: &Bound<'_, PyAny>,
        target: &Bound<'_, PyAny>,
        up: Option<&Bound<'_, PyAny>>,
        fov_y: f64,
        width: i64,
        height: i64,
    ) -> PyResult<Self> {
        let (width, height) = (count("camera.width", width)?, count("camera.height", height)?);
        let up = up.map(|u| triple("camera.up", u)).transpose()?.unwrap_or([0.0, 0.0, 1.0]);
        let cam = raysplit::Camera::new(
            triple("camera.eye", eye)?,
            triple("camera.target", target)?,
            up,
            Projection::Perspective { fov_y },
            width,
            height,
        )
        .map_err(core_err)?;
        Ok(PyCamera { inner: cam })
    }

    /// An orthographic camera: parallel rays along ``target − eye`` from a plane through the
    /// eye, ``view_height`` world units tall.
    #[staticmethod]
    #[pyo3(signature = (*, eye, target, view_height, up=None, width=512, height=512))]
    fn orthographic(
        eye: &Bound<'_, PyAny>,
        target: &Bound<'_, PyAny>,
        view_height: f64,
        up: Option<&Bound<'_, PyAny>>,
        width: i64,
        height: i64,
    ) -> PyResult<Self> {
        let (width, height) = (count("camera.width", width)?, count("camera.height", height)?);
        let up = up.map(|u| triple("camera.up", u)).transpose()?.unwrap_or([0.0, 0.0, 1.0]);
        let cam = raysplit::Camera::new(
            triple("camera.eye", eye)?,
            triple("camera.target", target)?,
            up,
            Projection::Orthographic { height: view_height },
            width,
            height,
        )
        .map_err(core_err)?;
        Ok(PyCamera { inner: cam })
    }

    /// Frames ``volume``: orbit its centre by ``yaw`` (degrees about +z) and ``pitch``
    /// (elevation), +z up; ``distance`` in bounding-sphere radii (None fits the volume).
    #[staticmethod]
    #[pyo3(signature = (volume, yaw=30.0, pitch=25.0, *, distance=None, fov_y=45.0, width=512, height=512))]
    fn orbit(
        volume: &PyVolume,
        yaw: f64,
        pitch: f64,
        distance: Option<f64>,
        fov_y: f64,
        width: i64,
        height: i64,
    ) -> PyResult<Self> {
        let (width, height) = (count("camera.width", width)?, count("camera.height", height)?);
        let cam = raysplit::Camera::orbit(volume.inner.bounds(), yaw, pitch, distance, fov_y, width, height)
            .map_err(core_err)?;
        Ok(PyCamera { inner: cam })
    }

    /// World ray (origin, unit direction) through the centre of pixel (x, y).
    fn ray(&self, x: i64, y: i64) -> PyResult<(Tuple3, Tuple3)> {
        let (x, y) = (count("pixel x", x)?, count("pixel y", y)?);
        if x >= self.inner.width() || y >= self.inner.height() {
            return Err(value_err(
                "pixel",
                format!("({x}, {y}) outside {}×{}", self.inner.width(), self.inner.height()),
            ));
        }
        let (o, d) = self.inner.ray(x, y);
        Ok(((o[0], o[1], o[2]), (d[0], d[1], d[2])))
    }

    /// All pixel rays as two float64 arrays of shape (height, width, 3).
    fn rays<'py>(&self, py: Python<'py>) -> PyResult<(Rays3<'py>, Rays3<'py>)> {
        let (w, h) = (self.inner.width(), self.inner.height());
        let mut o = Vec::with_capacity(w * h * 3);
        let mut d = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            for x in 0..w {
                let (ro, rd) = self.inner.ray(x, y);
                o.extend_from_slice(&ro);
                d.extend_from_slice(&rd);
            }
        }
        Ok((PyArray1::from_vec(py, o).reshape([h, w, 3])?, PyArray1::from_vec(py, d).reshape([h, w, 3])?))
    }

    #[getter]
    fn width(&self) -> usize {
        self.inner.width()
    }
    #[getter]
    fn height(&self) -> usize {
        self.inner.height()
    }
    #[getter]
    fn eye(&self) -> (f64, f64, f64) {
        let e = self.inner.eye();
        (e[0], e[1], e[2])
    }
    #[getter]
    fn target(&self) -> (f64, f64, f64) {
        let e = self.inner.target();
        (e[0], e[1], e[2])
    }
    /// The up vector as given.
    #[getter]
    fn up(&self) -> (f64, f64, f64) {
        let e = self.inner.up();
        (e[0], e[1], e[2])
    }
    /// Vertical field of view in degrees (None for an orthographic camera).
    #[getter]
    fn fov_y(&self) -> Option<f64> {
        match self.inner.projection() {
            Projection::Perspective { fov_y } => Some(fov_y),
            Projection::Orthographic { .. } => None,
        }
    }
    /// World height of an orthographic view (None for a perspective camera).
    #[getter]
    fn view_height(&self) -> Option<f64> {
        match self.inner.projection() {
            Projection::Orthographic { height } => Some(height),
            Projection::Perspective { .. } => None,
        }
    }
    fn __repr__(&self) -> String {
        format!(
            "Camera(eye={:?}, target={:?}, {:?}, {}×{})",
            self.inner.eye(),
            self.inner.target(),
            self.inner.projection(),
            self.inner.width(),
            self.inner.height()
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Rendering

/// The mode-specific keywords of `render` and `integrate_rays`.
#[derive(Default)]
struct ModeArgs {
    table_size: usize,
    isovalues: Option<Vec<f64>>,
    iso_colors: Option<Vec<Vec<f64>>>,
    shading: Option<raysplit::Shading>,
    si_stepping: bool,
    skip_empty: bool,
    simd: bool,
}

fn shading_arg(v: Option<&Bound<'_, PyAny>>) -> PyResult<Option<raysplit::Shading>> {
    let Some(v) = v else { return Ok(None) };
    if v.is_none() {
        return Ok(None);
    }
    if let Ok(b) = v.extract::<bool>() {
        return Ok(b.then(raysplit::Shading::default));
    }
    let d = v
        .cast::<PyDict>()
        .map_err(|_| value_err("shading", "expected True/False or a dict of ambient, diffuse, specular, shininess"))?;
    let mut s = raysplit::Shading::default();
    for (k, val) in d.iter() {
        let k: String = k.extract()?;
        let x: f64 = val.extract().map_err(|_| value_err("shading", format!("{k} must be a number")))?;
        match k.as_str() {
            "ambient" => s.ambient = x,
            "diffuse" => s.diffuse = x,
            "specular" => s.specular = x,
            "shininess" => s.shininess = x,
            other => return Err(value_err("shading", format!("unknown key {other:?}"))),
        }
    }
    Ok(Some(s))
}

#[allow(clippy::too_many_arguments)]
fn options(
    method: &str,
    tolerance: f64,
    step: f64,
    quadrature: Option<&str>,
    samples: Option<i64>,
    precision: &str,
    emission: &str,
    threads: Option<i64>,
    backend: &str,
    modes: ModeArgs,
) -> PyResult<(RenderOptions, bool)> {
    let samples = samples.map(|n| count("samples", n)).transpose()?;
    let threads = threads.map(|n| count("threads", n)).transpose()?;
    let gpu = backend.parse::<raysplit::Backend>().map_err(core_err)? == raysplit::Backend::Gpu;
    let iso_colors = modes
        .iso_colors
        .map(|colors| {
            colors
                .into_iter()
                .enumerate()
                .map(|(i, c)| {
                    c.try_into().map_err(|c: Vec<f64>| {
                        value_err("iso_colors", format!("colour {i} has {} values, expected RGBA (4)", c.len()))
                    })
                })
                .collect::<PyResult<Vec<[f64; 4]>>>()
        })
        .transpose()?;
    let o = raysplit::Overrides {
        method: Some(method.to_string()),
        tolerance: Some(tolerance),
        step: Some(step),
        quadrature: quadrature.map(str::to_string),
        samples,
        emission: Some(emission.to_string()),
        precision: Some(precision.to_string()),
        threads,
        table_size: Some(modes.table_size),
        isovalues: modes.isovalues,
        iso_colors,
        shading: modes.shading,
        si_stepping: Some(modes.si_stepping),
        skip_empty: Some(modes.skip_empty),
        simd: Some(modes.simd),
    }
    .apply(RenderOptions::default())
    .map_err(core_err)?;
    if gpu {
        raysplit_gpu::check_options(&o).map_err(gpu_err)?;
    }
    Ok((o, gpu))
}

/// Renders ``volume`` through ``camera``: float32 premultiplied linear RGBA, shape
/// (height, width, 4), row 0 at the top. Releases the GIL; Ctrl-C raises KeyboardInterrupt.
///
/// ``method``: "split" (default), "stepping", "reference" (f64 ground truth),
/// "preintegrated" (``table_size`` × ``table_size`` table, default 512), "scale_invariant"
/// (σ per unit of data value; ``si_stepping=True`` for the stepping version) or "isosurfaces"
/// (``isovalues=[...]``, ``iso_colors=[[r, g, b, a], ...]`` with opacity ``a`` per crossing).
/// ``shading``: True (Phong, headlight) or a dict of ambient/diffuse/specular/shininess, for
/// split, stepping and isosurfaces. ``skip_empty``: skip empty macro-cells and cells (exact:
/// the image is bit-identical either way; off only to measure what it saves). ``simd``: walk
/// eight rays per instruction where the processor has AVX-512 (split unshaded in f64; exact:
/// bit-identical either way; off only to measure what it saves).
/// ``tolerance``: absolute error bound per channel (split adaptive: quadrature, split points and
/// early termination share it; split Simpson: split points and early termination; stepping:
/// early termination).
/// ``step``: voxels (stepping). ``quadrature``: "adaptive" (default) or "simpson";
/// ``samples``: Simpson sub-intervals, odd rounded up to even (alone it implies "simpson").
/// ``precision``: "f64" (default) or "f32". ``emission``: "by_parts" (default) or "direct".
/// ``threads``: worker threads (default all cores). ``backend``: "cpu" (default) or "gpu"
/// (split and stepping in f32 on any Vulkan/Metal/DX12 device; ``precision`` and ``threads``
/// do not apply there; no device raises RuntimeError, a volume beyond the device's limits
/// ValueError).
///
/// >>> import raysplit as rs
/// >>> vol = rs.marschner_lobb(16)
/// >>> tf = rs.TransferFunction.peaks([0.25, 0.5, 0.75], 0.05, 40.0, [0.9, 0.5, 0.2])
/// >>> img = rs.render(vol, tf, rs.Camera.orbit(vol, width=32, height=24))
/// >>> img.shape, img.dtype.name
/// ((24, 32, 4), 'float32')
#[pyfunction]
#[pyo3(signature = (volume, tf, camera, *, method="split", tolerance=1e-3, step=0.1, quadrature=None, samples=None,
                    precision="f64", emission="by_parts", threads=None, backend="cpu", table_size=512, isovalues=None,
                    iso_colors=None, shading=None, si_stepping=false, skip_empty=true, simd=true))]
#[allow(clippy::too_many_arguments)]
fn render<'py>(
    py: Python<'py>,
    volume: &PyVolume,
    tf: &PyTf,
    camera: &PyCamera,
    method: &str,
    tolerance: f64,
    step: f64,
    quadrature: Option<&str>,
    samples: Option<i64>,
    precision: &str,
    emission: &str,
    threads: Option<i64>,
    backend: &str,
    table_size: i64,
    isovalues: Option<Vec<f64>>,
    iso_colors: Option<Vec<Vec<f64>>>,
    shading: Option<&Bound<'_, PyAny>>,
    si_stepping: bool,
    skip_empty: bool,
    simd: bool,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let table_size = count("table_size", table_size)?;
    let modes =
        ModeArgs { table_size, isovalues, iso_colors, shading: shading_arg(shading)?, si_stepping, skip_empty, simd };
    let (opts, gpu) =
        options(method, tolerance, step, quadrature, samples, precision, emission, threads, backend, modes)?;
    let (vol, tf, cam) = (&volume.inner, &tf.inner, &camera.inner);
    let img = interruptible(py, |ctrl| {
        if gpu {
            Gpu::shared().and_then(|g| g.render(vol, tf, cam, &opts, ctrl)).map_err(gpu_err)
        } else {
            raysplit::render(vol, tf, cam, &opts, ctrl).map_err(core_err)
        }
    })?;
    PyArray1::from_vec(py, img.data).reshape([img.height, img.width, 4])
}

/// Renders and certifies the quantised image: every channel of the returned ``bits``-bit
/// sRGB image (composited over ``background``, linear RGB) equals the rounding of the exact
/// integral's value. Rays whose rounding the first pass leaves open are integrated again at a
/// tighter ε, down to the f64 floor. Returns ``(image, info)``: ``image`` uint8 or uint16
/// (H, W, 3); ``info`` a dict with ``refined`` and ``undecided`` (ray counts), ``rounds``, and
/// ``bound`` (H, W): the tolerance each pixel's channels were finally bounded by. Methods
/// ``split`` and ``reference`` only (others have no bound: ValueError); CPU only.
///
/// >>> import raysplit as rs
/// >>> vol = rs.marschner_lobb(16)
/// >>> tf = rs.TransferFunction.peaks([0.25, 0.5, 0.75], 0.05, 40.0, [0.9, 0.5, 0.2])
/// >>> img, info = rs.render_certified(vol, tf, rs.Camera.orbit(vol, width=32, height=24))
/// >>> img.shape, img.dtype.name, info["undecided"]
/// ((24, 32, 3), 'uint8', 0)
#[pyfunction]
#[pyo3(signature = (volume, tf, camera, *, bits=8, background=(0.0, 0.0, 0.0), method="split", tolerance=1e-3,
                    step=0.1, quadrature=None, samples=None, precision="f64", emission="by_parts", threads=None,
                    backend="cpu", shading=None, skip_empty=true, simd=true))]
#[allow(clippy::too_many_arguments)]
fn render_certified<'py>(
    py: Python<'py>,
    volume: &PyVolume,
    tf: &PyTf,
    camera: &PyCamera,
    bits: u32,
    background: (f64, f64, f64),
    method: &str,
    tolerance: f64,
    step: f64,
    quadrature: Option<&str>,
    samples: Option<i64>,
    precision: &str,
    emission: &str,
    threads: Option<i64>,
    backend: &str,
    shading: Option<&Bound<'_, PyAny>>,
    skip_empty: bool,
    simd: bool,
) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyDict>)> {
    let modes = ModeArgs {
        table_size: 512,
        isovalues: None,
        iso_colors: None,
        shading: shading_arg(shading)?,
        si_stepping: false,
        skip_empty,
        simd,
    };
    let (opts, gpu) =
        options(method, tolerance, step, quadrature, samples, precision, emission, threads, backend, modes)?;
    if gpu {
        return Err(value_err(
            "backend",
            "render_certified runs on the CPU (the GPU's f32 bound cannot be refined to the f64 floor)",
        ));
    }
    let (vol, tf, cam) = (&volume.inner, &tf.inner, &camera.inner);
    let bg = [background.0, background.1, background.2];
    let c = interruptible(py, |ctrl| {
        raysplit_io::certify::render_certified(vol, tf, cam, &opts, bits, bg, ctrl).map_err(core_err)
    })?;
    let (h, w) = (c.height, c.width);
    let image: Bound<'py, PyAny> = if bits == 8 {
        #[allow(clippy::cast_possible_truncation)]
        let v: Vec<u8> = c.codes.iter().map(|&x| x as u8).collect();
        PyArray1::from_vec(py, v).reshape([h, w, 3])?.into_any()
    } else {
        PyArray1::from_vec(py, c.codes).reshape([h, w, 3])?.into_any()
    };
    let info = PyDict::new(py);
    info.set_item("refined", c.refined)?;
    info.set_item("undecided", c.undecided)?;
    info.set_item("rounds", c.rounds)?;
    info.set_item("bound", PyArray1::from_vec(py, c.bound).reshape([h, w])?)?;
    Ok((image, info))
}

fn rows3(py: Python<'_>, field: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<[f64; 3]>> {
    let np = py.import("numpy")?;
    let kw = PyDict::new(py);
    kw.set_item("dtype", "float64")?;
    let arr = np
        .call_method("ascontiguousarray", (v,), Some(&kw))
        .map_err(|_| value_err(field, "expected an (N, 3) array of numbers"))?;
    let arr = arr.cast::<PyArray2<f64>>().map_err(|_| {
        let shape = v.getattr("shape").map(|s| s.to_string()).unwrap_or_else(|_| "?".into());
        value_err(field, format!("expected an (N, 3) array, got shape {shape}"))
    })?;
    let ro = arr.readonly();
    let shape = ro.shape();
    if shape[1] != 3 {
        return Err(value_err(field, format!("expected an (N, 3) array, got shape ({}, {})", shape[0], shape[1])));
    }
    let s = ro.as_slice().map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(s.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

/// Integrates arbitrary world-space rays: ``origins`` and ``directions`` of shape (N, 3)
/// (directions need not be unit length; t ≥ 0 from each origin). Returns float64 (N, 4)
/// premultiplied RGBA. Same options as :func:`render`; default method "reference".
///
/// >>> import numpy as np, raysplit as rs
/// >>> vol = rs.Volume(np.full((2, 2, 2), 0.5))
/// >>> tf = rs.TransferFunction(density=[0, 1], absorption=[1, 1], color=[[1, 1, 1]] * 2)
/// >>> rgba = rs.integrate_rays(vol, tf, [[-1, 0.5, 0.5]], [[1, 0, 0]])
/// >>> bool(abs(rgba[0, 3] - (1 - np.exp(-1))) < 1e-12)
/// True
#[pyfunction]
#[pyo3(signature = (volume, tf, origins, directions, *, method="reference", tolerance=1e-3, step=0.1, quadrature=None,
                    samples=None, precision="f64", emission="by_parts", threads=None, backend="cpu", table_size=512,
                    isovalues=None, iso_colors=None, shading=None, si_stepping=false, skip_empty=true, simd=true))]
#[allow(clippy::too_many_arguments)]
fn integrate_rays<'py>(
    py: Python<'py>,
    volume: &PyVolume,
    tf: &PyTf,
    origins: &Bound<'_, PyAny>,
    directions: &Bound<'_, PyAny>,
    method: &str,
    tolerance: f64,
    step: f64,
    quadrature: Option<&str>,
    samples: Option<i64>,
    precision: &str,
    emission: &str,
    threads: Option<i64>,
    backend: &str,
    table_size: i64,
    isovalues: Option<Vec<f64>>,
    iso_colors: Option<Vec<Vec<f64>>>,
    shading: Option<&Bound<'_, PyAny>>,
    si_stepping: bool,
    skip_empty: bool,
    simd: bool,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let table_size = count("table_size", table_size)?;
    let modes =
        ModeArgs { table_size, isovalues, iso_colors, shading: shading_arg(shading)?, si_stepping, skip_empty, simd };
    let (opts, gpu) =
        options(method, tolerance, step, quadrature, samples, precision, emission, threads, backend, modes)?;
    let o = rows3(py, "origins", origins)?;
    let d = rows3(py, "directions", directions)?;
    let (vol, tf) = (&volume.inner, &tf.inner);
    let out = interruptible(py, |ctrl| {
        if gpu {
            Gpu::shared().and_then(|g| g.integrate_rays(vol, tf, &o, &d, &opts, ctrl)).map_err(gpu_err)
        } else {
            raysplit::integrate_rays(vol, tf, &o, &d, &opts, ctrl).map_err(core_err)
        }
    })?;
    let n = out.len();
    PyArray1::from_vec(py, out.into_iter().flatten().collect()).reshape([n, 4])
}

fn image_from(img: &Bound<'_, PyAny>) -> PyResult<raysplit::Image> {
    let py = img.py();
    let np = py.import("numpy")?;
    let kw = PyDict::new(py);
    kw.set_item("dtype", "float32")?;
    let arr = np
        .call_method("ascontiguousarray", (img,), Some(&kw))
        .map_err(|_| value_err("img", "expected an (H, W, 4) array"))?;
    let arr = arr.cast::<PyArray3<f32>>().map_err(|_| value_err("img", "expected an (H, W, 4) array"))?;
    let ro = arr.readonly();
    let shape = ro.shape().to_vec();
    if shape[2] != 4 || shape[0] == 0 || shape[1] == 0 {
        return Err(value_err("img", format!("expected a non-empty (H, W, 4) array, got shape {shape:?}")));
    }
    let data = ro.as_slice().map_err(|e| PyValueError::new_err(e.to_string()))?.to_vec();
    Ok(raysplit::Image { width: shape[1], height: shape[0], data })
}

/// Composites a premultiplied linear RGBA image over ``background`` (linear RGB) and encodes
/// 8-bit sRGB: uint8 array (H, W, 3). The same conversion the CLI's PNG writer uses.
#[pyfunction]
#[pyo3(signature = (img, background=(0.0, 0.0, 0.0)))]
fn to_srgb8<'py>(
    py: Python<'py>,
    img: &Bound<'py, PyAny>,
    background: (f64, f64, f64),
) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let im = image_from(img)?;
    raysplit_io::image::check_finite(&im, [background.0, background.1, background.2], "img").map_err(core_err)?;
    let bytes = raysplit_io::to_srgb8(&im, [background.0, background.1, background.2]);
    PyArray1::from_vec(py, bytes).reshape([im.height, im.width, 3])
}

/// Saves an image by extension: ``.png`` (sRGB over ``background``; ``bits`` 8 or 16) or
/// ``.npy`` (float32 premultiplied linear RGBA).
#[pyfunction]
#[pyo3(signature = (path, img, *, background=(0.0, 0.0, 0.0), bits=8))]
fn save_image(
    path: std::path::PathBuf,
    img: &Bound<'_, PyAny>,
    background: (f64, f64, f64),
    bits: i64,
) -> PyResult<()> {
    let im = image_from(img)?;
    let fmt = raysplit_io::ImageFormat::from_path(&path).map_err(io_err)?;
    let fmt = match (fmt, bits) {
        (f, 8) => f,
        (raysplit_io::ImageFormat::Png8, 16) => raysplit_io::ImageFormat::Png16,
        (_, b) => return Err(value_err("bits", format!("{b}: PNG takes 8 or 16"))),
    };
    let bg = [background.0, background.1, background.2];
    raysplit_io::image::save_image_named(&path, &im, fmt, bg, "img").map_err(io_err)
}

/// Loads a JSON scene file, or a volume file as a scene (default orbit camera, automatic
/// TF), or the built-in default scene when ``path`` is None; returns
/// ``(volume, tf, camera, options)`` where options is a dict of ``render`` keywords (every
/// option the scene sets: method, tolerance, quadrature, shading, isovalues, …). A DICOM
/// folder is a volume too; ``series`` picks one of several.
#[pyfunction]
#[pyo3(signature = (path=None, *, size=None, series=None))]
fn load_scene<'py>(
    py: Python<'py>,
    path: Option<std::path::PathBuf>,
    size: Option<(i64, i64)>,
    series: Option<&str>,
) -> PyResult<(PyVolume, PyTf, PyCamera, Bound<'py, PyDict>)> {
    let size = size.map(|(w, h)| Ok::<_, PyErr>((count("size width", w)?, count("size height", h)?))).transpose()?;
    let mut scene = match &path {
        Some(p) => raysplit_io::Scene::open(p).map_err(io_err)?,
        None => raysplit_io::Scene::default_scene(),
    };
    if let Some(s) = series {
        scene.set_series(s).map_err(io_err)?;
    }
    let vol = py.detach(|| scene.volume()).map_err(io_err)?;
    let tf = py.detach(|| scene.transfer_function_for(&vol)).map_err(io_err)?;
    let cam = scene.camera(&vol, size).map_err(io_err)?;
    let vol = py.detach(|| scene.cropped(vol)).map_err(io_err)?;
    let o = scene.options().map_err(io_err)?;
    let d = PyDict::new(py);
    d.set_item("method", o.method.name())?;
    d.set_item("tolerance", o.tolerance)?;
    d.set_item("step", o.step)?;
    d.set_item("quadrature", o.quadrature.name())?;
    if let Quadrature::Simpson(n) = o.quadrature {
        d.set_item("samples", n)?;
    }
    d.set_item("precision", o.precision.name())?;
    d.set_item("emission", o.emission.name())?;
    d.set_item("table_size", o.table_size)?;
    d.set_item("si_stepping", o.si_stepping)?;
    if let Some(sh) = o.shading {
        let s = PyDict::new(py);
        s.set_item("ambient", sh.ambient)?;
        s.set_item("diffuse", sh.diffuse)?;
        s.set_item("specular", sh.specular)?;
        s.set_item("shininess", sh.shininess)?;
        d.set_item("shading", s)?;
    }
    if !o.isovalues.is_empty() {
        d.set_item("isovalues", o.isovalues.clone())?;
        d.set_item("iso_colors", o.iso_colors.iter().map(|c| c.to_vec()).collect::<Vec<_>>())?;
    }
    Ok((PyVolume::from_core(py, vol)?, PyTf { inner: tf }, PyCamera { inner: cam }, d))
}

// ---------------------------------------------------------------------------------------------
// Viewer

/// The viewer server behind :func:`raysplit.view` (see ``raysplit/viewer.py``): a local HTTP
/// server on its own thread, rendering previews while the state changes and the exact frame at
/// rest. The state is a scene as JSON text.
#[pyclass(module = "raysplit", name = "_Viewer")]
struct PyViewer {
    viewer: std::sync::Arc<raysplit_view::Viewer>,
    url: String,
    stop: Option<tokio::sync::oneshot::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
    /// Keeps a lent numpy array alive as long as the viewer reads it.
    _array: Py<PyAny>,
}

fn view_err(e: raysplit_view::ViewError) -> PyErr {
    PyValueError::new_err(e.0)
}

#[pymethods]
impl PyViewer {
    #[new]
    #[pyo3(signature = (volume, tf, camera, *, method="split", tolerance=1e-3, step=0.1, quadrature=None, samples=None,
                        shading=None, background=(0.0, 0.0, 0.0), backend="cpu", host="127.0.0.1", port=0,
                        preview_pixels=65536))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        py: Python<'_>,
        volume: &PyVolume,
        tf: &PyTf,
        camera: &PyCamera,
        method: &str,
        tolerance: f64,
        step: f64,
        quadrature: Option<&str>,
        samples: Option<i64>,
        shading: Option<&Bound<'_, PyAny>>,
        background: (f64, f64, f64),
        backend: &str,
        host: &str,
        port: u16,
        preview_pixels: i64,
    ) -> PyResult<Self> {
        let modes = ModeArgs {
            table_size: 512,
            isovalues: None,
            iso_colors: None,
            shading: shading_arg(shading)?,
            si_stepping: false,
            skip_empty: true,
            simd: true,
        };
        let (opts, gpu) =
            options(method, tolerance, step, quadrature, samples, "f64", "by_parts", None, backend, modes)?;
        let vol = volume.inner.clone();
        let backend = if gpu {
            let g = Gpu::shared().map_err(gpu_err)?;
            let gv = py.detach(|| g.upload(&vol)).map_err(gpu_err)?;
            raysplit_view::Backend::Gpu(g, std::sync::Arc::new(gv))
        } else {
            raysplit_view::Backend::Cpu
        };
        let bg = [background.0, background.1, background.2];
        let mut first = raysplit_io::scene::normalized_parts(&tf.inner, &camera.inner, &opts, bg);
        let [nz, ny, nx] = vol.shape();
        let volume_json = serde_json::json!({
            "type": "in_memory", "shape": [nz, ny, nx], "dtype": vol.dtype().name(),
            "spacing": vol.spacing(), "origin": vol.origin(),
        });
        first["volume"] = volume_json.clone();
        let viewer = raysplit_view::Viewer::from_json(vol, first, std::path::PathBuf::from("."), volume_json, backend)
            .map_err(view_err)?;
        viewer.set_preview_pixels(count("preview_pixels", preview_pixels)?);
        PyViewer::start(py, viewer, host, port, volume.array.clone_ref(py))
    }

    /// A viewer of a scene file, a volume file (automatic TF) or a PNG raysplit saved (what
    /// ``raysplit view PATH`` shows; None: the built-in scene); ``tf`` (a TF JSON file) or
    /// ``colormap`` replace the TF; ``series`` picks a DICOM series of a folder.
    #[staticmethod]
    #[pyo3(signature = (path=None, *, tf=None, colormap=None, nan_value=None, series=None, backend="cpu",
                        host="127.0.0.1", port=0, preview_pixels=65536))]
    #[allow(clippy::too_many_arguments)]
    fn open(
        py: Python<'_>,
        path: Option<std::path::PathBuf>,
        tf: Option<std::path::PathBuf>,
        colormap: Option<&str>,
        nan_value: Option<f64>,
        series: Option<&str>,
        backend: &str,
        host: &str,
        port: u16,
        preview_pixels: i64,
    ) -> PyResult<Self> {
        let mut scene = match &path {
            Some(p) => raysplit_io::Scene::open(p).map_err(io_err)?,
            None => raysplit_io::Scene::default_scene(),
        };
        if let Some(s) = series {
            scene.set_series(s).map_err(io_err)?;
        }
        if let Some(p) = &tf {
            scene.transfer_function = raysplit_io::scene::TfSpec::load(p).map_err(io_err)?;
        }
        if let Some(name) = colormap {
            raysplit::Colormap::get(name).map_err(core_err)?;
            scene.transfer_function =
                raysplit_io::scene::TfSpec::Auto { colormap: Some(name.to_string()), opacity_scale: 1.0 };
        }
        let vol = py.detach(|| scene.volume()).map_err(io_err)?;
        let mut volume_json = scene.volume_json().map_err(io_err)?;
        let vol = match nan_value {
            Some(v) => {
                volume_json["nan_value"] = serde_json::json!(v);
                vol.with_nan_value(v).map_err(core_err)?
            }
            None => vol,
        };
        let backend = match backend.parse::<raysplit::Backend>().map_err(core_err)? {
            raysplit::Backend::Cpu => raysplit_view::Backend::Cpu,
            raysplit::Backend::Gpu => {
                let g = Gpu::shared().map_err(gpu_err)?;
                let gv = py.detach(|| g.upload(&vol)).map_err(gpu_err)?;
                raysplit_view::Backend::Gpu(g, std::sync::Arc::new(gv))
            }
        };
        let viewer = py.detach(|| raysplit_view::Viewer::new(vol, &scene, volume_json, backend)).map_err(view_err)?;
        viewer.set_preview_pixels(count("preview_pixels", preview_pixels)?);
        PyViewer::start(py, viewer, host, port, py.None())
    }

    /// The page's address (token included).
    #[getter]
    fn url(&self) -> String {
        self.url.clone()
    }

    /// The state as normalized scene JSON text.
    fn scene_json(&self) -> String {
        self.viewer.scene().to_string()
    }

    /// Replaces the keys of the JSON object ``patch`` (transfer_function, camera, render);
    /// returns the new state. ValueError (state unchanged) for what the viewer refuses.
    fn update_json(&self, patch: &str) -> PyResult<String> {
        let v: serde_json::Value =
            serde_json::from_str(patch).map_err(|e| value_err("scene", format!("not JSON: {e}")))?;
        self.viewer.update(&v).map(|(s, _)| s.to_string()).map_err(view_err)
    }

    /// Sets the transfer function.
    fn set_tf(&self, tf: &PyTf) -> PyResult<String> {
        let patch = serde_json::json!({"transfer_function": raysplit_io::scene::tf_json(&tf.inner)});
        self.viewer.update(&patch).map(|(s, _)| s.to_string()).map_err(view_err)
    }

    /// Sets the camera.
    fn set_camera(&self, camera: &PyCamera) -> PyResult<String> {
        let patch = serde_json::json!({"camera": raysplit_io::scene::camera_json(&camera.inner)});
        self.viewer.update(&patch).map(|(s, _)| s.to_string()).map_err(view_err)
    }

    /// The exact image of the current state (float32 (H, W, 4), as :func:`render` returns).
    fn snapshot<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<f32>>> {
        let viewer = std::sync::Arc::clone(&self.viewer);
        let (img, _, _) = py.detach(move || viewer.exact()).map_err(view_err)?;
        PyArray1::from_vec(py, img.data.clone()).reshape([img.height, img.width, 4])
    }

    /// Stops the server (the page stops updating).
    fn close(&mut self, py: Python<'_>) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        if let Some(t) = self.thread.take() {
            py.detach(|| {
                let _ = t.join();
            });
        }
        self.viewer.close();
    }
}

impl PyViewer {
    /// Serves `viewer` on a thread of its own; returns once it listens.
    fn start(
        py: Python<'_>,
        viewer: std::sync::Arc<raysplit_view::Viewer>,
        host: &str,
        port: u16,
        array: Py<PyAny>,
    ) -> PyResult<Self> {
        let (stop, stopped) = tokio::sync::oneshot::channel::<()>();
        let (ready, url) = std::sync::mpsc::channel::<Result<String, String>>();
        let served = std::sync::Arc::clone(&viewer);
        let opts = raysplit_view::ServeOptions { host: host.to_string(), port, token: None };
        let thread = std::thread::Builder::new()
            .name("raysplit-view-server".into())
            .spawn(move || {
                let rt = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
                    Ok(rt) => rt,
                    Err(e) => {
                        let _ = ready.send(Err(e.to_string()));
                        return;
                    }
                };
                let failed = ready.clone();
                let r = rt.block_on(raysplit_view::serve(
                    served,
                    opts,
                    move |s| {
                        let _ = ready.send(Ok(s.url.clone()));
                    },
                    async move {
                        let _ = stopped.await;
                    },
                ));
                if let Err(e) = r {
                    let _ = failed.send(Err(e.to_string()));
                }
            })
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let url = py
            .detach(move || url.recv_timeout(std::time::Duration::from_secs(30)))
            .map_err(|_| PyRuntimeError::new_err("the viewer server did not start"))?
            .map_err(|e| PyOSError::new_err(format!("viewer server on {host}:{port}: {e}")))?;
        Ok(PyViewer { viewer, url, stop: Some(stop), thread: Some(thread), _array: array })
    }
}

impl Drop for PyViewer {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.take() {
            let _ = stop.send(());
        }
        self.viewer.close();
    }
}

/// The GPU adapter ``backend="gpu"`` uses, e.g. "NVIDIA H100 (Vulkan)"; RuntimeError when there
/// is none. The device is opened once per process.
#[pyfunction]
fn gpu_info(py: Python<'_>) -> PyResult<String> {
    py.detach(Gpu::shared).map(|g| g.adapter_name()).map_err(gpu_err)
}

/// The compiled core of the ``raysplit`` package.
#[pymodule]
fn _raysplit(m: &Bound<'_, PyModule>) -> PyResult<()> {
    raysplit::cpu_check().map_err(pyo3::exceptions::PyImportError::new_err)?;
    m.add_class::<PyVolume>()?;
    m.add_class::<PyTf>()?;
    m.add_class::<PyCamera>()?;
    m.add_function(wrap_pyfunction!(marschner_lobb, m)?)?;
    m.add_function(wrap_pyfunction!(render, m)?)?;
    m.add_function(wrap_pyfunction!(render_certified, m)?)?;
    m.add_function(wrap_pyfunction!(integrate_rays, m)?)?;
    m.add_function(wrap_pyfunction!(gpu_info, m)?)?;
    m.add_function(wrap_pyfunction!(to_srgb8, m)?)?;
    m.add_function(wrap_pyfunction!(save_image, m)?)?;
    m.add_function(wrap_pyfunction!(load_scene, m)?)?;
    m.add_class::<PyViewer>()?;
    m.add("REFERENCE_TOLERANCE", raysplit::REFERENCE_TOLERANCE)?;
    Ok(())
}
