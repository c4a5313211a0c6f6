//! The raysplit viewer: a local HTTP server that holds one volume and a scene state, renders
//! a preview (fewer pixels, a looser ε) as soon as the state changes and the exact frame (the
//! scene's own ε and size) once it has not changed since, and serves a page to drive it.
//!
//! The newest state wins: an exact render in progress is cancelled when the state changes
//! (previews are short and always finish, so a drag keeps getting frames); one frame is in
//! flight at a time and no queue builds up. Frames reach the page by long polling
//! (`GET /api/frame?after=N`). Every request needs the session's random token. The contract
//! (element ids, `/api/scene`, the PNG text chunk) is fixed in the design brief §10.

mod server;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::Instant;

use raysplit::{Camera, Image, Method, RenderControl, RenderOptions, TransferFunction, Volume};
use raysplit_io::Scene;
use serde_json::{json, Value};

pub use server::{serve, ServeOptions, Served};

/// The largest image side a client may ask for.
pub const MAX_SIDE: usize = 4096;
/// The most pixels of one frame.
pub const MAX_PIXELS: usize = 4096 * 2304;
/// Previews have at most this many pixels (the exact frame's size divided by a whole factor),
/// fewer where the machine renders too slowly for that.
pub const PREVIEW_PIXELS: usize = 256 * 256;
/// Previews are sized to take about this long (from the measured rate of earlier previews).
pub const PREVIEW_SECONDS: f64 = 0.03;
/// Previews have at least this many pixels (unless the frame is smaller).
pub const MIN_PREVIEW_PIXELS: usize = 64 * 64;
/// Previews' ε is at least this (ε is nearly free: their speed comes from their size).
pub const PREVIEW_TOLERANCE: f64 = 1e-2;

/// Where frames are rendered.
#[derive(Clone)]
pub enum Backend {
    /// The CPU renderer.
    Cpu,
    /// A GPU, with the volume resident on it; options it cannot render go to the CPU.
    Gpu(Arc<raysplit_gpu::Gpu>, Arc<raysplit_gpu::GpuVolume>),
}

/// A frame as the page receives it.
pub struct Frame {
    /// Grows by one per frame.
    pub id: u64,
    /// The state version it shows.
    pub version: u64,
    /// The exact frame of its state (else a preview).
    pub exact: bool,
    /// 8-bit sRGB PNG (RGBA when the background is transparent; empty for an error frame).
    pub png: Vec<u8>,
    /// `preview: split ε 1e-2, 256×256, 24 ms` and the like.
    pub status: String,
}

/// A crop box: `[[x0, y0, z0], [x1, y1, z1]]` vertex indices (`render.crop`).
pub type Crop = [[usize; 3]; 2];

/// The current state's exact image, its normalized scene and PNG background (`None`:
/// transparent).
pub type Exact = (Arc<Image>, Value, Option<[f64; 3]>);

/// The state: a normalized scene and what it builds.
struct State {
    version: u64,
    scene: Value,
    tf: TransferFunction,
    cam: Camera,
    opts: RenderOptions,
    /// `None` for a transparent background (frames and saved PNGs keep alpha).
    background: Option<[f64; 3]>,
    crop: Option<Crop>,
}

/// One viewer session: the volume, the state, the render worker's mailbox and the frames.
pub struct Viewer {
    vol: Arc<Volume>,
    /// The scene's `volume` key as served (a file's absolute path, or a description).
    volume_json: Value,
    base_dir: PathBuf,
    state: Mutex<State>,
    wake: Condvar,
    cancel: AtomicBool,
    closed: AtomicBool,
    frames: tokio::sync::watch::Sender<Option<Arc<Frame>>>,
    last_exact: Mutex<Option<(u64, Arc<Image>)>>,
    backend: Backend,
    histogram: Value,
    preview_pixels: AtomicUsize,
    /// The last cropped volume made (`render.crop`), kept while the crop stays.
    cropped: Mutex<Option<(Crop, Arc<Volume>)>>,
}

/// An error a client caused (HTTP 400) or the server met.
#[derive(Debug)]
pub struct ViewError(pub String);

impl std::fmt::Display for ViewError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for ViewError {}

fn err(e: impl std::fmt::Display) -> ViewError {
    ViewError(e.to_string())
}

impl Viewer {
    /// A viewer of `vol` starting at `scene` (whose `volume` key is replaced by `volume_json`
    /// in what is served and saved). Starts the render worker.
    pub fn new(vol: Volume, scene: &Scene, volume_json: Value, backend: Backend) -> Result<Arc<Viewer>, ViewError> {
        let first = scene.normalized(&vol).map_err(err)?;
        Viewer::from_json(vol, first, scene.base_dir.clone(), volume_json, backend)
    }

    /// A viewer of `vol` starting at the scene JSON `first` (its `volume` key is replaced by
    /// `volume_json`; relative paths resolve against `base_dir`).
    pub fn from_json(
        vol: Volume,
        first: Value,
        base_dir: PathBuf,
        volume_json: Value,
        backend: Backend,
    ) -> Result<Arc<Viewer>, ViewError> {
        let vol = Arc::new(vol);
        let (lo, hi) = vol.value_range();
        let histogram = json!({"lo": lo, "hi": hi, "counts": vol.histogram(256), "dims": vol.dims()});
        let state = build(&vol, &base_dir, &volume_json, &first, 1)?;
        let viewer = Arc::new(Viewer {
            vol,
            volume_json,
            base_dir,
            state: Mutex::new(state),
            wake: Condvar::new(),
            cancel: AtomicBool::new(false),
            closed: AtomicBool::new(false),
            frames: tokio::sync::watch::Sender::new(None),
            last_exact: Mutex::new(None),
            backend,
            histogram,
            preview_pixels: AtomicUsize::new(PREVIEW_PIXELS),
            cropped: Mutex::new(None),
        });
        let worker = Arc::clone(&viewer);
        std::thread::Builder::new().name("raysplit-view-render".into()).spawn(move || worker.run()).map_err(err)?;
        Ok(viewer)
    }

    /// Sets the most pixels of a preview (default [`PREVIEW_PIXELS`]); frames no larger get no
    /// preview.
    pub fn set_preview_pixels(&self, n: usize) {
        self.preview_pixels.store(n.max(1), Ordering::SeqCst);
    }

    /// The volume.
    pub fn volume(&self) -> &Volume {
        &self.vol
    }

    /// The current state as a normalized scene.
    pub fn scene(&self) -> Value {
        lock(&self.state).scene.clone()
    }

    /// The state's version (grows by one per accepted change).
    pub fn version(&self) -> u64 {
        lock(&self.state).version
    }

    /// The histogram the TF editor draws: `{lo, hi, counts}` (256 bins, NaN not counted).
    pub fn histogram(&self) -> &Value {
        &self.histogram
    }

    /// Replaces the keys of `patch` (`transfer_function`, `camera`, `render`) in the state and
    /// returns the new normalized scene and its version; anything else (a `volume` key, unknown keys, a scene
    /// the renderer refuses, an absurd size) is an error and leaves the state as it was.
    pub fn update(&self, patch: &Value) -> Result<(Value, u64), ViewError> {
        let Value::Object(patch) = patch else {
            return Err(err("expected a JSON object with transfer_function, camera and/or render"));
        };
        for k in patch.keys() {
            match k.as_str() {
                "transfer_function" | "camera" | "render" => {}
                "volume" => return Err(err("the volume of a viewer cannot be changed (start another)")),
                other => {
                    return Err(err(format!("unknown key {other:?}: expected transfer_function, camera or render")))
                }
            }
        }
        let mut st = lock(&self.state);
        let mut scene = st.scene.clone();
        for (k, v) in patch {
            scene[k] = v.clone();
        }
        let new = build(&self.vol, &self.base_dir, &self.volume_json, &scene, st.version + 1)?;
        *st = new;
        self.cancel.store(true, Ordering::SeqCst);
        self.wake.notify_all();
        Ok((st.scene.clone(), st.version))
    }

    /// Waits for a frame newer than `after` (up to `timeout`); `None` on timeout.
    pub async fn next_frame(&self, after: u64, timeout: std::time::Duration) -> Option<Arc<Frame>> {
        let mut rx = self.frames.subscribe();
        let found = tokio::time::timeout(timeout, async {
            rx.wait_for(|f| f.as_ref().is_some_and(|f| f.id > after)).await.ok().and_then(|f| f.clone())
        })
        .await;
        found.ok().flatten()
    }

    /// The exact image of the current state (the last exact frame when it shows this state,
    /// else a fresh render), its normalized scene and background.
    pub fn exact(&self) -> Result<Exact, ViewError> {
        let (version, scene, tf, cam, opts, bg, crop) = {
            let st = lock(&self.state);
            (st.version, st.scene.clone(), st.tf.clone(), st.cam.clone(), st.opts.clone(), st.background, st.crop)
        };
        if let Some((v, img)) = lock(&self.last_exact).as_ref() {
            if *v == version {
                return Ok((Arc::clone(img), scene, bg));
            }
        }
        let never = AtomicBool::new(false);
        let img = self.render(crop, &tf, &cam, &opts, &never).map_err(err)?;
        Ok((Arc::new(img), scene, bg))
    }

    /// The current state's exact frame as a PNG carrying its scene (text chunk
    /// `raysplit-scene`): what Save PNG downloads.
    /// With `render.certify` the PNG is certified: every channel the rounding of the exact value.
    pub fn save_png(&self) -> Result<Vec<u8>, ViewError> {
        let certify = lock(&self.state).scene["render"]["certify"] == json!(true);
        if certify {
            return self.save_certified_png();
        }
        let (img, scene, bg) = self.exact()?;
        let text = serde_json::to_string_pretty(&scene).map_err(err)?;
        raysplit_io::image::encode_png(&img, false, bg, &[(raysplit_io::image::SCENE_KEYWORD, &text)], false)
            .map_err(err)
    }

    fn save_certified_png(&self) -> Result<Vec<u8>, ViewError> {
        let (scene, tf, cam, opts, bg, crop) = {
            let st = lock(&self.state);
            (st.scene.clone(), st.tf.clone(), st.cam.clone(), st.opts.clone(), st.background, st.crop)
        };
        let Some(bg) = bg else {
            return Err(err("render.certify composites over the background; turn transparent off to certify"));
        };
        let vol = self.volume_for(crop).map_err(err)?;
        let c = raysplit_io::certify::render_certified(&vol, &tf, &cam, &opts, 8, bg, &RenderControl::default())
            .map_err(err)?;
        let text = serde_json::to_string_pretty(&scene).map_err(err)?;
        raysplit_io::certify::encode_certified_png(&c, &[(raysplit_io::image::SCENE_KEYWORD, &text)]).map_err(err)
    }

    /// Stops the render worker.
    pub fn close(&self) {
        self.closed.store(true, Ordering::SeqCst);
        self.cancel.store(true, Ordering::SeqCst);
        self.wake.notify_all();
    }

    /// The volume a state renders: the whole one, or its crop (made once per crop).
    fn volume_for(&self, crop: Option<Crop>) -> raysplit::Result<Arc<Volume>> {
        let Some(c) = crop else { return Ok(Arc::clone(&self.vol)) };
        let mut cache = lock(&self.cropped);
        if let Some((k, v)) = cache.as_ref() {
            if *k == c {
                return Ok(Arc::clone(v));
            }
        }
        let v = Arc::new(self.vol.cropped(c[0], c[1])?);
        *cache = Some((c, Arc::clone(&v)));
        Ok(v)
    }

    fn render(
        &self,
        crop: Option<Crop>,
        tf: &TransferFunction,
        cam: &Camera,
        opts: &RenderOptions,
        cancel: &AtomicBool,
    ) -> raysplit::Result<Image> {
        let ctrl = RenderControl { cancel: Some(cancel), progress: None };
        let vol = self.volume_for(crop)?;
        if let Backend::Gpu(gpu, gv) = &self.backend {
            // The resident volume is the whole one; crops render on the CPU.
            if crop.is_none() && raysplit_gpu::check_options(opts).is_ok() {
                return gpu.render_uploaded(gv, &self.vol, tf, cam, opts, &ctrl).map_err(|e| match e {
                    raysplit_gpu::GpuError::Core(e) => e,
                    e => raysplit::Error::InvalidArgument { field: "backend".into(), reason: e.to_string() },
                });
            }
        }
        raysplit::render(&vol, tf, cam, opts, &ctrl)
    }

    /// The render worker: for each new state a preview, then (unless the state changed) the
    /// exact frame, which a change cancels.
    fn run(&self) {
        let mut done = 0u64;
        let mut frame_id = 0u64;
        // Preview pixels rendered per second (a running estimate): previews are sized to take
        // about PREVIEW_SECONDS, so they keep up with a drag on any machine and scene.
        let mut rate: Option<f64> = None;
        let never = AtomicBool::new(false);
        loop {
            let (version, tf, cam, opts, bg, crop) = {
                let mut st = lock(&self.state);
                while st.version == done && !self.closed.load(Ordering::SeqCst) {
                    st = self.wake.wait(st).unwrap_or_else(std::sync::PoisonError::into_inner);
                }
                if self.closed.load(Ordering::SeqCst) {
                    return;
                }
                self.cancel.store(false, Ordering::SeqCst);
                (st.version, st.tf.clone(), st.cam.clone(), st.opts.clone(), st.background, st.crop)
            };
            let mut stages = Vec::with_capacity(2);
            let most = self.preview_pixels.load(Ordering::SeqCst);
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            let budget =
                rate.map_or(most, |r| ((r * PREVIEW_SECONDS) as usize).clamp(MIN_PREVIEW_PIXELS.min(most), most));
            if let Some(p) = preview(&cam, &opts, budget) {
                stages.push((false, p));
            }
            stages.push((true, (cam.clone(), opts.clone())));
            let mut finished = true;
            for (exact, (c, o)) in stages {
                let start = Instant::now();
                // A preview is short and always finishes (a drag would otherwise cancel every
                // one of them); the exact frame gives way to any change.
                let cancel = if exact { &self.cancel } else { &never };
                match self.render(crop, &tf, &c, &o, cancel) {
                    Ok(img) => {
                        let secs = start.elapsed().as_secs_f64();
                        if !exact {
                            #[allow(clippy::cast_precision_loss)]
                            let r = (c.width() * c.height()) as f64 / secs.max(1e-4);
                            rate = Some(rate.map_or(r, |old| 0.5 * old + 0.5 * r));
                        }
                        frame_id += 1;
                        let png = raysplit_io::image::encode_png(&img, false, bg, &[], true).unwrap_or_default();
                        let status = status(exact, &o, &c, secs);
                        if exact {
                            *lock(&self.last_exact) = Some((version, Arc::new(img)));
                        }
                        self.frames.send_replace(Some(Arc::new(Frame { id: frame_id, version, exact, png, status })));
                    }
                    Err(raysplit::Error::Cancelled) => {
                        finished = false;
                        break;
                    }
                    Err(e) => {
                        // The state was checked when it was accepted; report what is left.
                        frame_id += 1;
                        let status = format!("error: {e}");
                        self.frames.send_replace(Some(Arc::new(Frame {
                            id: frame_id,
                            version,
                            exact: true,
                            png: Vec::new(),
                            status,
                        })));
                        break;
                    }
                }
                if self.cancel.load(Ordering::SeqCst) {
                    finished = false;
                    break;
                }
            }
            if finished {
                done = version;
            } else if lock(&self.state).version == version {
                // Cancelled by close() or by a change that was then undone: nothing newer.
                done = version;
            }
        }
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The preview of a frame: the size divided by the smallest whole factor that brings it to
/// at most `pixels`, ε at least [`PREVIEW_TOLERANCE`], `reference` previewed by `split`;
/// `None` when the frame itself is that small.
fn preview(cam: &Camera, opts: &RenderOptions, pixels: usize) -> Option<(Camera, RenderOptions)> {
    let (w, h) = (cam.width(), cam.height());
    if w * h <= pixels {
        return None;
    }
    let mut d = 2;
    while (w / d).max(1) * (h / d).max(1) > pixels {
        d += 1;
    }
    let c = cam.with_size((w / d).max(1), (h / d).max(1)).ok()?;
    let mut o = opts.clone();
    if o.method == Method::Reference {
        o.method = Method::Split;
    }
    o.tolerance = o.tolerance.max(PREVIEW_TOLERANCE);
    Some((c, o))
}

fn status(exact: bool, o: &RenderOptions, c: &Camera, secs: f64) -> String {
    let what = match o.method {
        Method::Stepping => format!("stepping {} voxel", o.step),
        Method::Reference => "reference".to_string(),
        m => format!("{} ε {:.0e}", m.name(), o.tolerance),
    };
    let time = if secs < 1.0 { format!("{:.0} ms", secs * 1e3) } else { format!("{secs:.2} s") };
    format!("{}: {what}, {}×{}, {time}", if exact { "exact" } else { "preview" }, c.width(), c.height())
}

/// Builds a state from a scene (its `volume` key is ignored: the viewer's volume is fixed).
fn build(vol: &Volume, base_dir: &Path, volume_json: &Value, scene: &Value, version: u64) -> Result<State, ViewError> {
    let mut parsable = scene.clone();
    // The loader never reads the volume here; a placeholder keeps in-memory volumes parsable.
    parsable["volume"] = json!({"type": "marschner_lobb", "n": 2});
    // Errors name the field (`render.tolerance: invalid type …`).
    let mut s: Scene = serde_path_to_error::deserialize(parsable).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        if path.is_empty() || path == "." {
            err(inner)
        } else {
            err(format!("{path}: {inner}"))
        }
    })?;
    s.base_dir = base_dir.to_path_buf();
    let tf = s.transfer_function_for(vol).map_err(err)?;
    let cam = s.camera(vol, None).map_err(err)?;
    let (w, h) = (cam.width(), cam.height());
    if w > MAX_SIDE || h > MAX_SIDE || w * h > MAX_PIXELS {
        return Err(err(format!(
            "camera: {w}×{h} is too large for the viewer (at most {MAX_SIDE} a side, {MAX_PIXELS} pixels)"
        )));
    }
    let opts = s.options().map_err(err)?;
    let crop = s.render.crop;
    if let Some([lo, hi]) = crop {
        let dims = vol.dims();
        if !(0..3).all(|a| lo[a] < hi[a] && hi[a] < dims[a]) {
            return Err(err(format!(
                "render.crop: {lo:?} – {hi:?} (x, y, z vertex indices) must satisfy lo < hi ≤ n − 1 on every axis; the volume has {dims:?} vertices"
            )));
        }
    }
    let background = s.background();
    if !background.iter().all(|b| b.is_finite()) {
        return Err(err("render.background: components must be finite"));
    }
    let background = if s.transparent() { None } else { Some(background) };
    let mut normalized = s.normalized_from(&tf, &cam, &opts).map_err(err)?;
    normalized["volume"] = volume_json.clone();
    Ok(State { version, scene: normalized, tf, cam, opts, background, crop })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn previews_divide_the_size_and_loosen_epsilon() {
        let vol = raysplit::marschner_lobb(9, 6.0, 0.25).unwrap_or_else(|e| panic!("{e}"));
        let cam = Camera::orbit(vol.bounds(), 30.0, 25.0, None, 45.0, 1024, 768).unwrap_or_else(|e| panic!("{e}"));
        let opts = RenderOptions { method: Method::Reference, tolerance: 1e-5, ..RenderOptions::default() };
        let Some((c, o)) = preview(&cam, &opts, PREVIEW_PIXELS) else { panic!("no preview") };
        // 1024×768 / 4 = 256×192 is the first whole factor within 65536 pixels.
        assert_eq!((c.width(), c.height()), (256, 192));
        assert_eq!((o.method, o.tolerance), (Method::Split, PREVIEW_TOLERANCE));
        assert_eq!(c.eye(), cam.eye());
        let small = cam.with_size(200, 100).unwrap_or_else(|e| panic!("{e}"));
        assert!(preview(&small, &opts, PREVIEW_PIXELS).is_none());
    }

    #[test]
    fn updates_replace_keys_or_change_nothing() {
        let scene = Scene::default_scene();
        let vol = raysplit::marschner_lobb(9, 6.0, 0.25).unwrap_or_else(|e| panic!("{e}"));
        let v = Viewer::new(vol, &scene, json!({"type": "marschner_lobb", "n": 9}), Backend::Cpu)
            .unwrap_or_else(|e| panic!("{e}"));
        let before = v.scene();
        for bad in [
            json!({"volume": {}}),
            json!({"camera": {"type": "orbit", "width": 0}}),
            json!({"render": {"crop": [[0, 0, 0], [9, 1, 1]]}}),
            json!({"render": {"method": "magic"}}),
            json!(3),
        ] {
            assert!(v.update(&bad).is_err(), "{bad}");
            assert_eq!(v.scene(), before);
        }
        let (after, version) = v.update(&json!({"render": {"tolerance": 1e-4}})).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!((after["render"]["tolerance"].as_f64(), version), (Some(1e-4), 2));
        // The render key was replaced whole: the rest of it is back to the defaults.
        assert_eq!(after["render"]["method"], "split");
        assert_eq!(after["camera"], before["camera"]);
        v.close();
    }
}
