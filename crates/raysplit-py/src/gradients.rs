//! `render_vjp`, `integrate_rays_vjp` and `Gradients` (DESIGN §13): the core's adjoint of the
//! split integrator, with numpy in and out.

use crate::*;
use raysplit::Wrt;

/// The gradients of L = Σ cotangent · output: ``value`` (the forward output, as ``render`` or
/// ``integrate_rays`` returns it), ``volume`` (float64 (nz, ny, nx): ∂L/∂ each voxel value),
/// ``density``, ``absorption`` (float64 (K,): ∂L/∂ each control point's position and
/// absorption), ``color`` (float64 (K, 3)), ``opacity_scale`` (float), and for
/// ``integrate_rays_vjp`` ``origins`` and ``directions`` (float64 (N, 3); ``None`` from
/// ``render_vjp``). A group the call's ``wrt`` leaves out is ``None``.
#[pyclass(name = "Gradients", module = "raysplit", frozen)]
pub(crate) struct PyGradients {
    #[pyo3(get)]
    value: Py<PyAny>,
    #[pyo3(get)]
    volume: Py<PyAny>,
    #[pyo3(get)]
    density: Py<PyAny>,
    #[pyo3(get)]
    absorption: Py<PyAny>,
    #[pyo3(get)]
    color: Py<PyAny>,
    #[pyo3(get)]
    opacity_scale: Option<f64>,
    #[pyo3(get)]
    origins: Py<PyAny>,
    #[pyo3(get)]
    directions: Py<PyAny>,
}

#[pymethods]
impl PyGradients {
    fn __repr__(&self, py: Python<'_>) -> String {
        let shape = |a: &Py<PyAny>| a.bind(py).getattr("shape").map(|s| s.to_string()).unwrap_or_default();
        let shape = |a: &Py<PyAny>| if a.is_none(py) { "None".to_owned() } else { shape(a) };
        let scale = self.opacity_scale.map_or_else(|| "None".to_owned(), |s| format!("{s:.6e}"));
        format!(
            "Gradients(value {}, volume {}, density {}, color {}, opacity_scale {scale})",
            shape(&self.value),
            shape(&self.volume),
            shape(&self.density),
            shape(&self.color),
        )
    }
}

/// The cotangent as rows of RGBA weights: shape `want` ((H, W, 4) or (N, 4)).
fn cotangent_rows(py: Python<'_>, v: &Bound<'_, PyAny>, want: &[usize]) -> PyResult<Vec<[f64; 4]>> {
    let np = py.import("numpy")?;
    let kw = PyDict::new(py);
    kw.set_item("dtype", "float64")?;
    let arr = np
        .call_method("ascontiguousarray", (v,), Some(&kw))
        .map_err(|_| value_err("cotangent", "expected an array of numbers"))?;
    let shape: Vec<usize> = arr.getattr("shape")?.extract()?;
    if shape != want {
        return Err(value_err("cotangent", format!("shape {shape:?}; the output's is {want:?}")));
    }
    let flat = arr.call_method0("ravel")?;
    let flat = flat.cast::<PyArray1<f64>>().map_err(|_| value_err("cotangent", "expected float64 values"))?;
    let ro = flat.readonly();
    let s = ro.as_slice().map_err(|e| PyValueError::new_err(e.to_string()))?;
    Ok(s.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect())
}

/// The options a gradient call accepts: the bounded methods on the CPU.
#[allow(clippy::too_many_arguments)]
fn vjp_options(
    method: &str,
    tolerance: f64,
    quadrature: Option<&str>,
    samples: Option<i64>,
    precision: &str,
    emission: &str,
    threads: Option<i64>,
    backend: &str,
    shading: Option<&Bound<'_, PyAny>>,
    skip_empty: bool,
    simd: bool,
) -> PyResult<RenderOptions> {
    if backend != "cpu" {
        return Err(value_err(
            "backend",
            format!("{backend:?}: gradients are computed on the CPU only (backend=\"cpu\")"),
        ));
    }
    let modes = ModeArgs { table_size: 512, shading: shading_arg(shading)?, skip_empty, simd, ..ModeArgs::default() };
    let (opts, _) = options(method, tolerance, 0.1, quadrature, samples, precision, emission, threads, backend, modes)?;
    Ok(opts)
}

/// The groups a `wrt=` names: `None` for all of them (the rays' for `integrate_rays_vjp` only),
/// else a name or a sequence of names.
fn wrt_arg(wrt: Option<&Bound<'_, PyAny>>, rays: bool) -> PyResult<Wrt> {
    let known: &[&str] = if rays { &["volume", "tf", "rays"] } else { &["volume", "tf"] };
    let Some(wrt) = wrt else { return Ok(Wrt { rays, ..Wrt::ALL }) };
    let names: Vec<String> = if let Ok(name) = wrt.extract::<String>() {
        vec![name]
    } else {
        wrt.try_iter()
            .and_then(|it| it.map(|x| x?.extract::<String>()).collect::<PyResult<_>>())
            .map_err(|_| value_err("wrt", format!("expected a name or a sequence of names of {known:?}")))?
    };
    if names.is_empty() {
        return Err(value_err("wrt", format!("no group named: name one or more of {known:?}")));
    }
    let mut out = Wrt { volume: false, tf: false, rays: false };
    for n in &names {
        match n.as_str() {
            "volume" => out.volume = true,
            "tf" => out.tf = true,
            "rays" if rays => out.rays = true,
            "rays" => {
                return Err(value_err("wrt", "\"rays\": render_vjp has no rays' gradients (integrate_rays_vjp has)"))
            }
            other => return Err(value_err("wrt", format!("{other:?} is not one of {known:?}"))),
        }
    }
    Ok(out)
}

fn gradients(
    py: Python<'_>,
    g: raysplit::Gradients,
    vol: &raysplit::Volume,
    value: Py<PyAny>,
    wrt: Wrt,
) -> PyResult<PyGradients> {
    let [nx, ny, nz] = vol.dims();
    let k = g.density.len();
    let rows3 = |v: Vec<[f64; 3]>| -> PyResult<Py<PyAny>> {
        let n = v.len();
        Ok(PyArray1::from_vec(py, v.into_iter().flatten().collect()).reshape([n, 3])?.into_any().unbind())
    };
    let none = || py.None();
    let vec1 = |v: Vec<f64>| PyArray1::from_vec(py, v).into_any().unbind();
    let (tf, rays) = (wrt.tf, wrt.rays);
    Ok(PyGradients {
        value,
        volume: if wrt.volume {
            PyArray1::from_vec(py, g.volume).reshape([nz, ny, nx])?.into_any().unbind()
        } else {
            none()
        },
        density: if tf { vec1(g.density) } else { none() },
        absorption: if tf { vec1(g.absorption) } else { none() },
        color: if tf {
            PyArray1::from_vec(py, g.color.into_iter().flatten().collect()).reshape([k, 3])?.into_any().unbind()
        } else {
            none()
        },
        opacity_scale: tf.then_some(g.opacity_scale),
        origins: if rays { rows3(g.origins)? } else { none() },
        directions: if rays { rows3(g.directions)? } else { none() },
    })
}

/// The vector–Jacobian product of :func:`render`: for weights ``cotangent`` of the image's
/// shape (height, width, 4), the gradients of L = Σ cotangent · image with respect to the
/// voxels and the transfer function, with the image itself (:class:`Gradients`). The
/// derivative of the exact integral, not of a stepped approximation: ``reference`` to ~1e-9
/// relative, ``split`` with its quadrature at ``tolerance``. Methods ``split`` and
/// ``reference`` on the CPU, without shading (others: ValueError). Releases the GIL; Ctrl-C
/// raises KeyboardInterrupt. ``progress``: a callable ``progress(done, total)`` called on the
/// calling thread as the work goes (``done`` of ``total`` rays, at most every
/// 10 ms; an exception it raises stops the call), e.g. a tqdm bar's update. ``wrt``: the
/// groups to differentiate, ``"volume"`` and/or ``"tf"`` (a name or a sequence; default
/// both); those left out are ``None`` in the result and cost nothing — ``wrt="tf"`` skips the
/// voxels' sums, most of a small call's time, and gives the same TF gradients. ``simd=`` is
/// taken as :func:`render` takes it and changes nothing: one scalar walk per ray gives the
/// image (:func:`render`'s, bit for bit) and the gradients. Other keywords as :func:`render`.
///
/// >>> import numpy as np, raysplit as rs
/// >>> vol = rs.marschner_lobb(8)
/// >>> tf = rs.TransferFunction.peaks([0.25, 0.5, 0.75], 0.1, 20.0, [0.9, 0.5, 0.2])
/// >>> cam = rs.Camera.orbit(vol, width=8, height=6)
/// >>> g = rs.render_vjp(vol, tf, cam, np.ones((6, 8, 4)))
/// >>> g.value.shape, g.volume.shape, g.color.shape[1]
/// ((6, 8, 4), (8, 8, 8), 3)
#[pyfunction]
#[pyo3(signature = (volume, tf, camera, cotangent, *, method="split", tolerance=1e-3, quadrature=None, samples=None,
                    precision="f64", emission="by_parts", threads=None, backend="cpu", shading=None, skip_empty=true,
                    simd=true, progress=None, wrt=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn render_vjp(
    py: Python<'_>,
    volume: &PyVolume,
    tf: &PyTf,
    camera: &PyCamera,
    cotangent: &Bound<'_, PyAny>,
    method: &str,
    tolerance: f64,
    quadrature: Option<&str>,
    samples: Option<i64>,
    precision: &str,
    emission: &str,
    threads: Option<i64>,
    backend: &str,
    shading: Option<&Bound<'_, PyAny>>,
    skip_empty: bool,
    simd: bool,
    progress: Option<&Bound<'_, PyAny>>,
    wrt: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyGradients> {
    check_progress(progress)?;
    let opts = vjp_options(
        method, tolerance, quadrature, samples, precision, emission, threads, backend, shading, skip_empty, simd,
    )?;
    let wrt = wrt_arg(wrt, false)?;
    let (vol, tf, cam) = (&volume.inner, &tf.inner, &camera.inner);
    let (w, h) = (cam.width(), cam.height());
    let cot = cotangent_rows(py, cotangent, &[h, w, 4])?;
    let g = interruptible_progress(py, progress, |ctrl| {
        raysplit::render_vjp_wrt(vol, tf, cam, &cot, &opts, wrt, ctrl).map_err(core_err)
    })?;
    // As `render` returns it: float32.
    #[allow(clippy::cast_possible_truncation)]
    let value: Vec<f32> = g.value.iter().flatten().map(|&x| x as f32).collect();
    let value = PyArray1::from_vec(py, value).reshape([h, w, 4])?.into_any().unbind();
    gradients(py, g, vol, value, wrt)
}

/// The vector–Jacobian product of :func:`integrate_rays`: for weights ``cotangent`` (N, 4),
/// the gradients of L = Σ cotangent · rgba with respect to the voxels, the transfer function
/// and the rays' ``origins`` and ``directions`` ((N, 3) each), with the forward result
/// (:class:`Gradients`). Methods ``split`` (default) and ``reference``; ``wrt`` may also name
/// ``"rays"`` (default: all three); other keywords as :func:`render_vjp`.
///
/// >>> import numpy as np, raysplit as rs
/// >>> vol = rs.Volume(np.full((2, 2, 2), 0.5))
/// >>> tf = rs.TransferFunction(density=[0, 1], absorption=[1, 1], color=[[1, 1, 1]] * 2)
/// >>> g = rs.integrate_rays_vjp(vol, tf, [[-1, 0.5, 0.5]], [[1, 0, 0]], [[0, 0, 0, 1]], method="reference")
/// >>> bool(abs(g.absorption.sum() - np.exp(-1)) < 1e-9)  # dα/dσ = length · e^(−σ·length)
/// True
#[pyfunction]
#[pyo3(signature = (volume, tf, origins, directions, cotangent, *, method="split", tolerance=1e-3, quadrature=None,
                    samples=None, precision="f64", emission="by_parts", threads=None, backend="cpu", shading=None,
                    skip_empty=true, simd=true, progress=None, wrt=None))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn integrate_rays_vjp(
    py: Python<'_>,
    volume: &PyVolume,
    tf: &PyTf,
    origins: &Bound<'_, PyAny>,
    directions: &Bound<'_, PyAny>,
    cotangent: &Bound<'_, PyAny>,
    method: &str,
    tolerance: f64,
    quadrature: Option<&str>,
    samples: Option<i64>,
    precision: &str,
    emission: &str,
    threads: Option<i64>,
    backend: &str,
    shading: Option<&Bound<'_, PyAny>>,
    skip_empty: bool,
    simd: bool,
    progress: Option<&Bound<'_, PyAny>>,
    wrt: Option<&Bound<'_, PyAny>>,
) -> PyResult<PyGradients> {
    check_progress(progress)?;
    let opts = vjp_options(
        method, tolerance, quadrature, samples, precision, emission, threads, backend, shading, skip_empty, simd,
    )?;
    let wrt = wrt_arg(wrt, true)?;
    let o = rows3(py, "origins", origins)?;
    let d = rows3(py, "directions", directions)?;
    if o.len() != d.len() {
        return Err(value_err("directions", format!("{} rows for {} origins", d.len(), o.len())));
    }
    let cot = cotangent_rows(py, cotangent, &[o.len(), 4])?;
    let (vol, tf) = (&volume.inner, &tf.inner);
    let g = interruptible_progress(py, progress, |ctrl| {
        raysplit::integrate_rays_vjp_wrt(vol, tf, &o, &d, &cot, &opts, wrt, ctrl).map_err(core_err)
    })?;
    let n = g.value.len();
    let value =
        PyArray1::from_vec(py, g.value.iter().flatten().copied().collect()).reshape([n, 4])?.into_any().unbind();
    gradients(py, g, vol, value, wrt)
}

/// A `progress=` argument must be a callable `progress(done, total)` or None.
fn check_progress(progress: Option<&Bound<'_, PyAny>>) -> PyResult<()> {
    match progress {
        Some(p) if !p.is_callable() => Err(value_err("progress", "expected a callable progress(done, total) or None")),
        _ => Ok(()),
    }
}
