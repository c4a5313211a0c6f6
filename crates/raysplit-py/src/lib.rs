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
mod camera;
mod gradients;
mod render;
mod tf;
mod viewer;
mod volume;

use buffer::NumpyBuffer;
use camera::PyCamera;
use render::*;
use tf::PyTf;
use viewer::PyViewer;
use volume::*;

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
    interruptible_progress(py, None, work)
}

/// [`interruptible`], and with `progress` a Python callable `progress(done, total)` called
/// from this thread (with the GIL) whenever the count moved, at most every 10 ms and once at
/// the end; an exception it raises cancels the work and is raised.
fn interruptible_progress<R: Send>(
    py: Python<'_>,
    progress: Option<&Bound<'_, PyAny>>,
    work: impl FnOnce(&RenderControl<'_>) -> PyResult<R> + Send,
) -> PyResult<R> {
    use std::sync::atomic::AtomicUsize;
    let cancel_flag = AtomicBool::new(false);
    let cancel = &cancel_flag;
    let (done, total) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let (done, total) = (&done, &total);
    let report = move |d: usize, t: usize| {
        done.fetch_max(d, Ordering::Relaxed);
        total.store(t, Ordering::Relaxed);
    };
    let callback = progress.map(|p| p.clone().unbind());
    let mut signal: Option<PyErr> = None;
    let mut shown = (0, 0);
    let show = |signal: &mut Option<PyErr>, shown: &mut (usize, usize)| {
        let Some(cb) = callback.as_ref() else { return };
        let now = (done.load(Ordering::Relaxed), total.load(Ordering::Relaxed));
        if signal.is_none() && now != *shown && now.1 > 0 {
            *shown = now;
            if let Err(e) = Python::attach(|py| cb.bind(py).call1(now).map(|_| ())) {
                *signal = Some(e);
                cancel.store(true, Ordering::Relaxed);
            }
        }
    };
    let joined = py.detach(|| {
        let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
        let joined = std::thread::scope(|s| {
            let handle = s.spawn(move || {
                let ctrl = RenderControl { cancel: Some(cancel), progress: Some(&report) };
                let r = work(&ctrl);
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
                show(&mut signal, &mut shown);
            }
            handle.join()
        });
        show(&mut signal, &mut shown);
        joined
    });
    if let Some(e) = signal {
        return Err(e);
    }
    match joined {
        Ok(r) => r,
        Err(_) => Err(PyRuntimeError::new_err("internal error: the render thread panicked (please report this)")),
    }
}

/// The vector path CPU `split` renders take on this processor: "avx512", "avx2", "neon" or
/// "scalar" (``simd=False`` forces the scalar path).
#[pyfunction]
fn cpu_info() -> String {
    raysplit::render::vector_path().name().to_string()
}

/// Caps the vector path CPU renders take from now on, in this process, at ``name``
/// ("avx512", "avx2", "neon" or "scalar"; a path this processor lacks falls to the best
/// below it) and returns the path taken: for benchmarks that time each path on one machine
/// (every path gives the same image, bit for bit).
#[pyfunction]
fn _limit_vector_path(name: &str) -> PyResult<String> {
    use raysplit::render::VectorPath;
    let best = match name {
        "avx512" => VectorPath::Avx512,
        "avx2" => VectorPath::Avx2,
        "neon" => VectorPath::Neon,
        "scalar" => VectorPath::Scalar,
        other => return Err(value_err("name", format!("{other:?}: expected avx512, avx2, neon or scalar"))),
    };
    raysplit::render::limit_vector_path(best);
    Ok(cpu_info())
}

/// The GPU adapter ``backend="gpu"`` uses, e.g. "NVIDIA H100 (Vulkan)"; RuntimeError when there
/// is none. The device is opened once per process.
#[pyfunction]
fn gpu_info(py: Python<'_>) -> PyResult<String> {
    py.detach(Gpu::shared).map(|g| g.adapter_name()).map_err(gpu_err)
}

/// One of the viewer's front-end files (``"viewer.js"``, the ES module; ``"viewer.html"``, the
/// controls; ``"viewer.css"``), shared by the page ``raysplit view`` serves and the notebook
/// widget: compiled in from the one copy both use.
#[pyfunction]
fn _viewer_asset(name: &str) -> PyResult<&'static str> {
    match name {
        "viewer.js" => Ok(raysplit_view::SCRIPT),
        "viewer.html" => Ok(raysplit_view::MARKUP),
        "viewer.css" => Ok(raysplit_view::STYLE),
        other => Err(value_err("name", format!("{other:?}: expected viewer.js, viewer.html or viewer.css"))),
    }
}

/// The compiled core of the ``raysplit`` package.
#[pymodule]
fn _raysplit(m: &Bound<'_, PyModule>) -> PyResult<()> {
    raysplit::cpu_check().map_err(pyo3::exceptions::PyImportError::new_err)?;
    m.add_class::<PyVolume>()?;
    m.add_class::<PyTf>()?;
    m.add_class::<PyCamera>()?;
    m.add_function(wrap_pyfunction!(volume::marschner_lobb, m)?)?;
    m.add_function(wrap_pyfunction!(render::render, m)?)?;
    m.add_function(wrap_pyfunction!(render::render_certified, m)?)?;
    m.add_function(wrap_pyfunction!(render::integrate_rays, m)?)?;
    m.add_function(wrap_pyfunction!(render::integrate_brick, m)?)?;
    m.add_function(wrap_pyfunction!(gradients::render_vjp, m)?)?;
    m.add_function(wrap_pyfunction!(gradients::integrate_rays_vjp, m)?)?;
    m.add_class::<gradients::PyGradients>()?;
    m.add_function(wrap_pyfunction!(gpu_info, m)?)?;
    m.add_function(wrap_pyfunction!(cpu_info, m)?)?;
    m.add_function(wrap_pyfunction!(_limit_vector_path, m)?)?;
    m.add_function(wrap_pyfunction!(render::to_srgb8, m)?)?;
    m.add_function(wrap_pyfunction!(render::save_image, m)?)?;
    m.add_function(wrap_pyfunction!(render::load_scene, m)?)?;
    m.add_class::<PyViewer>()?;
    m.add_function(wrap_pyfunction!(_viewer_asset, m)?)?;
    m.add("REFERENCE_TOLERANCE", raysplit::REFERENCE_TOLERANCE)?;
    Ok(())
}
