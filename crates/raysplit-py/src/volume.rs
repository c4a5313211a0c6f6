//! `Volume` and `marschner_lobb`: numpy arrays lent to the core without a copy where they can be.

use crate::*;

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
pub(crate) struct PyVolume {
    pub(crate) inner: raysplit::Volume,
    pub(crate) array: Py<PyAny>,
    pub(crate) copied: bool,
}

pub(crate) fn native_dtype(py: Python<'_>, data: &Bound<'_, PyAny>) -> PyResult<&'static str> {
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

pub(crate) fn lend<T: Element + Send + Sync + 'static>(arr: &Bound<'_, PyAny>) -> PyResult<Arc<dyn VoxelBuffer<T>>> {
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

pub(crate) fn triple(field: &str, v: &Bound<'_, PyAny>) -> PyResult<[f64; 3]> {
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
    /// The value span ``(lo, hi)`` of the volume's background (a CT's air, the zero around
    /// an MRI's head), found as :meth:`TransferFunction.auto` finds it (a peak of its histogram
    /// holding at least a fifth of the voxels, at the bottom of the range), or None when it has
    /// none. A transfer function absorbing there fills the empty space with fog.
    ///
    /// >>> import numpy as np, raysplit as rs
    /// >>> v = np.zeros((16, 16, 16), np.float32); v[4:12, 4:12, 4:12] = np.linspace(1, 2, 8)
    /// >>> lo, hi = rs.Volume(v).background(); lo == 0.0 and hi < 1.0
    /// True
    /// >>> rs.marschner_lobb(16).background() is None
    /// True
    fn background(&self, py: Python<'_>) -> Option<(f64, f64)> {
        py.detach(|| self.inner.background())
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
pub(crate) fn marschner_lobb(py: Python<'_>, n: i64, fm: f64, alpha: f64) -> PyResult<PyVolume> {
    let n = count("n", n)?;
    let vol = py.detach(|| raysplit::marschner_lobb(n, fm, alpha)).map_err(core_err)?;
    PyVolume::from_core(py, vol)
}
