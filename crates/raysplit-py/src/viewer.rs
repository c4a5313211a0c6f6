//! `_Viewer`: the viewer served from this process (`raysplit view`, `rs.view`).

use crate::*;

/// The viewer behind :func:`raysplit.view` (see ``raysplit/viewer.py``): the state and its
/// render scheduler (previews while the state changes, the exact frame at rest), served by a
/// local HTTP server on its own thread (``serve=True``) and/or read frame by frame
/// (``next_frame``: the notebook widget). The state is a scene as JSON text.
#[pyclass(module = "raysplit", name = "_Viewer")]
pub(crate) struct PyViewer {
    viewer: std::sync::Arc<raysplit_view::Viewer>,
    url: Option<String>,
    /// Drives `next_frame`'s wait (a timer only; the server has its own runtime).
    waiter: tokio::runtime::Runtime,
    // Behind locks: `close` runs while another thread waits in `next_frame` (both borrow `self`).
    stop: std::sync::Mutex<Option<tokio::sync::oneshot::Sender<()>>>,
    thread: std::sync::Mutex<Option<std::thread::JoinHandle<()>>>,
    /// Keeps a lent numpy array alive as long as the viewer reads it.
    _array: Py<PyAny>,
}

/// A frame as Python gets it: `(id, exact, png, status)`.
type FrameTuple<'py> = (u64, bool, Bound<'py, pyo3::types::PyBytes>, String);

pub(crate) fn view_err(e: raysplit_view::ViewError) -> PyErr {
    PyValueError::new_err(e.0)
}

#[pymethods]
impl PyViewer {
    #[new]
    #[pyo3(signature = (volume, tf, camera, *, method="split", tolerance=1e-3, step=0.1, quadrature=None, samples=None,
                        shading=None, background=(0.0, 0.0, 0.0), backend="cpu", host="127.0.0.1", port=0,
                        preview_pixels=65536, serve=true))]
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
        serve: bool,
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
        if serve {
            PyViewer::start(py, viewer, host, port, volume.array.clone_ref(py))
        } else {
            PyViewer::unserved(viewer, volume.array.clone_ref(py))
        }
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

    /// The page's address (token included); None when not served.
    #[getter]
    fn url(&self) -> Option<String> {
        self.url.clone()
    }

    /// The histogram the TF editor draws, as JSON text: ``{lo, hi, counts, dims}``.
    fn histogram_json(&self) -> String {
        self.viewer.histogram().to_string()
    }

    /// Waits (GIL released) up to ``timeout`` seconds for a frame newer than ``after``:
    /// ``(id, exact, png, status)`` (``png`` empty for a frame that failed: ``status`` says
    /// why), or None on timeout or once closed. Frames of older states are skipped.
    #[pyo3(signature = (after, timeout=0.5))]
    fn next_frame<'py>(&self, py: Python<'py>, after: u64, timeout: f64) -> PyResult<Option<FrameTuple<'py>>> {
        if !(timeout.is_finite() && timeout >= 0.0) {
            return Err(value_err("timeout", format!("{timeout}: must be a finite number of seconds ≥ 0")));
        }
        let wait = Duration::from_secs_f64(timeout.min(3600.0));
        let viewer = std::sync::Arc::clone(&self.viewer);
        let f = py.detach(|| self.waiter.block_on(viewer.next_frame(after, wait)));
        Ok(f.map(|f| (f.id, f.exact, pyo3::types::PyBytes::new(py, &f.png), f.status.clone())))
    }

    /// The current state's exact frame as the PNG Save PNG downloads (the scene in its
    /// ``raysplit-scene`` text chunk; certified with ``render.certify``). Blocks, GIL released.
    fn save_png<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyBytes>> {
        let viewer = std::sync::Arc::clone(&self.viewer);
        let png = py.detach(move || viewer.save_png()).map_err(view_err)?;
        Ok(pyo3::types::PyBytes::new(py, &png))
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
    fn close(&self, py: Python<'_>) {
        if let Some(stop) = self.stop.lock().unwrap_or_else(std::sync::PoisonError::into_inner).take() {
            let _ = stop.send(());
        }
        let thread = self.thread.lock().unwrap_or_else(std::sync::PoisonError::into_inner).take();
        if let Some(t) = thread {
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
        Ok(PyViewer {
            viewer,
            url: Some(url),
            waiter: waiter()?,
            stop: std::sync::Mutex::new(Some(stop)),
            thread: std::sync::Mutex::new(Some(thread)),
            _array: array,
        })
    }

    /// No server: frames are read with `next_frame`.
    fn unserved(viewer: std::sync::Arc<raysplit_view::Viewer>, array: Py<PyAny>) -> PyResult<Self> {
        Ok(PyViewer {
            viewer,
            url: None,
            waiter: waiter()?,
            stop: std::sync::Mutex::new(None),
            thread: std::sync::Mutex::new(None),
            _array: array,
        })
    }
}

fn waiter() -> PyResult<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_current_thread()
        .enable_time()
        .build()
        .map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

impl Drop for PyViewer {
    fn drop(&mut self) {
        if let Some(stop) = self.stop.get_mut().unwrap_or_else(std::sync::PoisonError::into_inner).take() {
            let _ = stop.send(());
        }
        self.viewer.close();
    }
}
