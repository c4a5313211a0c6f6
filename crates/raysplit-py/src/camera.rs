//! `Camera`: pinhole, orthographic and orbit cameras, and their rays.

use crate::*;

type Tuple3 = (f64, f64, f64);
type Rays3<'py> = Bound<'py, PyArray3<f64>>;

/// A look-at camera. Row 0 of the image is the top; pixel (x, y)'s ray passes through its
/// centre. ``Camera(*, eye, target, up=(0, 0, 1), fov_y=45.0, width=512, height=512)``.
///
/// >>> import raysplit as rs
/// >>> cam = rs.Camera(eye=(0, 0, 5), target=(0, 0, 0), up=(0, 1, 0), width=3, height=3)
/// >>> o, d = cam.ray(1, 1)
/// >>> tuple(round(x, 12) for x in d)
/// (0.0, 0.0, -1.0)
#[pyclass(module = "raysplit", name = "Camera", frozen)]
#[derive(Clone)]
pub(crate) struct PyCamera {
    pub(crate) inner: raysplit::Camera,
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
