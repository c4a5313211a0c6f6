//! `render`, `render_certified`, `integrate_rays` (one keyword parser for all three), images and scenes.

use crate::*;

/// The mode-specific keywords of `render` and `integrate_rays`.
#[derive(Default)]
pub(crate) struct ModeArgs {
    pub(crate) table_size: usize,
    pub(crate) isovalues: Option<Vec<f64>>,
    pub(crate) iso_colors: Option<Vec<Vec<f64>>>,
    pub(crate) shading: Option<raysplit::Shading>,
    pub(crate) si_stepping: bool,
    pub(crate) skip_empty: bool,
    pub(crate) simd: bool,
}

pub(crate) fn shading_arg(v: Option<&Bound<'_, PyAny>>) -> PyResult<Option<raysplit::Shading>> {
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
pub(crate) fn options(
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
/// eight rays per instruction where the processor has AVX-512, AVX2 or NEON (split unshaded in f64; exact:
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
pub(crate) fn render<'py>(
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
pub(crate) fn render_certified<'py>(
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

pub(crate) fn rows3(py: Python<'_>, field: &str, v: &Bound<'_, PyAny>) -> PyResult<Vec<[f64; 3]>> {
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
pub(crate) fn integrate_rays<'py>(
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

pub(crate) fn image_from(img: &Bound<'_, PyAny>) -> PyResult<raysplit::Image> {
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
pub(crate) fn to_srgb8<'py>(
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
pub(crate) fn save_image(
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
pub(crate) fn load_scene<'py>(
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

/// Continues the rays of ``camera``'s ``pixels`` through one brick of a larger volume.
///
/// ``brick``: a :class:`Volume` of the brick's vertices (its cells and the vertex layer it
/// shares with the next brick along each axis; the whole volume's spacing). ``offset``: the
/// whole volume's index (z, y, x) of the brick's first vertex; ``shape``: the whole volume's
/// vertices (nz, ny, nx); ``origin``, ``spacing``: the whole volume's (x, y, z). ``pixels``:
/// pixel indices ``y·width + x`` (default all). ``state``: float64 (N, 6) rows
/// (r, g, b, a, transmittance, crossings) that the bricks in front left (default: nothing
/// integrated yet, ``(0, 0, 0, 0, 1, 0)``). Returns the new states; rays that miss the brick
/// keep theirs. Bricks taken front to back along every ray leave ``state[:, :4]`` equal to what
/// :func:`render` gives for the whole volume (``simd=False``; in f32 after rounding), bit for
/// bit, early termination included. ``method``: "split" (default) or "reference", unshaded;
/// the other keywords as in :func:`render`.
///
/// >>> import numpy as np, raysplit as rs
/// >>> data = np.random.default_rng(1).random((17, 17, 17))
/// >>> vol = rs.Volume(data)
/// >>> tf = rs.TransferFunction.peaks([0.5], 0.05, 40.0, [0.9, 0.5, 0.2])
/// >>> cam = rs.Camera.orbit(vol, width=8, height=8)
/// >>> st = None
/// >>> for z0, z1 in [(8, 16), (0, 8)] if cam.eye[2] > 8 else [(0, 8), (8, 16)]:
/// ...     part = rs.Volume(data[z0:z1 + 1])
/// ...     st = rs.integrate_brick(part, tf, cam, offset=(z0, 0, 0), shape=data.shape, state=st)
/// >>> whole = rs.render(vol, tf, cam, simd=False)
/// >>> bool((st[:, :4].astype(np.float32).reshape(8, 8, 4) == whole).all())
/// True
#[pyfunction]
#[pyo3(signature = (brick, tf, camera, *, offset, shape, origin=None, spacing=None, pixels=None, state=None,
                    method="split", tolerance=1e-3, quadrature=None, samples=None, precision="f64",
                    emission="by_parts", threads=None, skip_empty=true))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn integrate_brick<'py>(
    py: Python<'py>,
    brick: &PyVolume,
    tf: &PyTf,
    camera: &PyCamera,
    offset: (usize, usize, usize),
    shape: (usize, usize, usize),
    origin: Option<&Bound<'_, PyAny>>,
    spacing: Option<&Bound<'_, PyAny>>,
    pixels: Option<&Bound<'_, PyAny>>,
    state: Option<&Bound<'_, PyAny>>,
    method: &str,
    tolerance: f64,
    quadrature: Option<&str>,
    samples: Option<i64>,
    precision: &str,
    emission: &str,
    threads: Option<i64>,
    skip_empty: bool,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let modes = ModeArgs { table_size: 512, skip_empty, ..ModeArgs::default() };
    let (opts, _) = options(method, tolerance, 0.1, quadrature, samples, precision, emission, threads, "cpu", modes)?;
    let cam = &camera.inner;
    let n_px = cam.width() * cam.height();
    let pixels: Vec<usize> = match pixels {
        None => (0..n_px).collect(),
        Some(p) => {
            let arr = aligned(py, p, "int64", "pixels", "a 1-D array of pixel indices")?;
            let arr = arr.cast::<PyArray1<i64>>().map_err(|_| value_err("pixels", "expected a 1-D array"))?;
            let ro = arr.readonly();
            let s = ro.as_slice().map_err(|e| PyValueError::new_err(e.to_string()))?;
            s.iter()
                .enumerate()
                .map(|(i, &x)| {
                    usize::try_from(x).map_err(|_| value_err("pixels", format!("entry {i} is {x}: must be ≥ 0")))
                })
                .collect::<PyResult<_>>()?
        }
    };
    let mut states = match state.filter(|s| !s.is_none()) {
        None => vec![raysplit::brick::RayState::default(); pixels.len()],
        Some(s) => {
            let arr = aligned(py, s, "float64", "state", "an (N, 6) array of numbers")?;
            let arr = arr.cast::<PyArray2<f64>>().map_err(|_| value_err("state", "expected an (N, 6) array"))?;
            let ro = arr.readonly();
            if ro.shape()[1] != 6 || ro.shape()[0] != pixels.len() {
                return Err(value_err(
                    "state",
                    format!("expected shape ({}, 6) (one row per pixel), got {:?}", pixels.len(), ro.shape()),
                ));
            }
            let s = ro.as_slice().map_err(|e| PyValueError::new_err(e.to_string()))?;
            s.chunks_exact(6)
                .map(|r| raysplit::brick::RayState { rgb: [r[0], r[1], r[2]], a: r[3], trans: r[4], crossings: r[5] })
                .collect()
        }
    };
    let origin = origin.map(|o| triple("origin", o)).transpose()?.unwrap_or([0.0; 3]);
    let spacing = spacing.map(|s| triple("spacing", s)).transpose()?.unwrap_or([1.0; 3]);
    let place = raysplit::brick::BrickPlace {
        offset: [offset.2, offset.1, offset.0],
        dims: [shape.2, shape.1, shape.0],
        origin,
        spacing,
    };
    let (vol, tf) = (&brick.inner, &tf.inner);
    interruptible(py, |ctrl| {
        raysplit::brick::integrate_brick(vol, &place, tf, cam, &pixels, &mut states, &opts, ctrl).map_err(core_err)
    })?;
    let n = states.len();
    let flat: Vec<f64> =
        states.iter().flat_map(|s| [s.rgb[0], s.rgb[1], s.rgb[2], s.a, s.trans, s.crossings]).collect();
    PyArray1::from_vec(py, flat).reshape([n, 6])
}

/// `v` as a C-contiguous, aligned numpy array of `dtype` (arrays that came over the network can
/// sit misaligned in a buffer); an error naming `field` and `what` it expected otherwise.
fn aligned<'py>(
    py: Python<'py>,
    v: &Bound<'py, PyAny>,
    dtype: &str,
    field: &str,
    what: &str,
) -> PyResult<Bound<'py, PyAny>> {
    let kw = PyDict::new(py);
    kw.set_item("dtype", dtype)?;
    kw.set_item("requirements", "CA")?;
    py.import("numpy")?
        .call_method("require", (v,), Some(&kw))
        .map_err(|_| value_err(field, format!("expected {what}")))
}
