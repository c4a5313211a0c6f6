//! The raysplit viewer: a local HTTP server that holds one volume and a scene state, renders
//! a preview (fewer pixels, a looser ε) as soon as the state changes and the exact frame (the
//! scene's own ε and size) once it has not changed since, and serves a page to drive it.
//!
//! One scheduler (`scheduler.rs`) owns every render: the frame lane (a preview, then the exact
//! frame, of the newest state) and the save lane (Save PNG and `snapshot`, one at a time from
//! a short queue). Every job is cancellable: a newer state cancels the exact frame and, past
//! its patience, the preview; previews stop at a time budget; a client that hangs up cancels
//! its save. Request handlers only read and swap the state and wait on the lanes' results:
//! building a state is cheap (the automatic TF comes from the histogram counted once when the
//! viewer starts) and a state whose render would be unbounded is refused ([`limits`]). The
//! contract (element ids, `/api/scene`, the PNG text chunk) is fixed in the design brief §10.

pub mod limits;
mod scheduler;
mod server;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

use raysplit::{Camera, Image, RenderControl, RenderOptions, TransferFunction, Volume};
use raysplit_io::scene::TfSpec;
use raysplit_io::Scene;
use serde_json::{json, Value};

pub use scheduler::{SaveRefused, PREVIEW_LIMIT, PREVIEW_PATIENCE, SAVE_QUEUE};
pub use server::{serve, ServeOptions, Served, MARKUP, SCRIPT, STYLE};

/// Previews have at most this many pixels (the exact frame's size divided by a whole factor),
/// fewer where the machine renders too slowly for that.
pub const PREVIEW_PIXELS: usize = 256 * 256;
/// Previews are sized to take about this long (from the measured rate of earlier previews).
pub const PREVIEW_SECONDS: f64 = 0.03;
/// Previews have at least this many pixels (unless the frame is smaller).
pub const MIN_PREVIEW_PIXELS: usize = 64 * 64;
/// Previews' ε is at least this (ε is nearly free: their speed comes from their size).
pub const PREVIEW_TOLERANCE: f64 = 1e-2;
pub use limits::{MAX_PIXELS, MAX_SIDE};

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

/// The state: a normalized scene and what it builds. Shared read-only by the lanes.
pub(crate) struct State {
    pub(crate) version: u64,
    pub(crate) scene: Value,
    pub(crate) tf: TransferFunction,
    pub(crate) cam: Camera,
    pub(crate) opts: RenderOptions,
    /// `None` for a transparent background (frames and saved PNGs keep alpha).
    pub(crate) background: Option<[f64; 3]>,
    pub(crate) crop: Option<Crop>,
}

/// What an automatic TF reads of the volume, counted once when the viewer starts so that a
/// request asking for one builds it without touching the voxels.
struct AutoSource {
    counts: Vec<u64>,
    range: (f64, f64),
    bounds: ([f64; 3], [f64; 3]),
}

/// One viewer session: the volume, the state and the render scheduler.
pub struct Viewer {
    vol: Arc<Volume>,
    /// The scene's `volume` key as served (a file's absolute path, or a description).
    volume_json: Value,
    base_dir: PathBuf,
    state: Mutex<Arc<State>>,
    backend: Backend,
    histogram: Value,
    auto: AutoSource,
    preview_pixels: AtomicUsize,
    /// The last cropped volume made (`render.crop`), kept while the crop stays.
    cropped: Mutex<Option<(Crop, Arc<Volume>)>>,
    sched: scheduler::Scheduler,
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
    /// in what is served and saved). Starts the render scheduler.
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
        // The counts `TransferFunction::auto` reads (the same TF, built from them).
        let counts = if hi > lo { vol.histogram(raysplit::AUTO_BINS) } else { Vec::new() };
        let auto = AutoSource { counts, range: (lo, hi), bounds: vol.bounds() };
        let state = build(&vol, &auto, &base_dir, &volume_json, &first, 1)?;
        let viewer = Arc::new(Viewer {
            vol,
            volume_json,
            base_dir,
            state: Mutex::new(Arc::new(state)),
            backend,
            histogram,
            auto,
            preview_pixels: AtomicUsize::new(PREVIEW_PIXELS),
            cropped: Mutex::new(None),
            sched: scheduler::Scheduler::new(),
        });
        scheduler::start(&viewer).map_err(err)?;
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
        self.current().scene.clone()
    }

    /// The state's version (grows by one per accepted change).
    pub fn version(&self) -> u64 {
        self.current().version
    }

    pub(crate) fn current(&self) -> Arc<State> {
        Arc::clone(&lock(&self.state))
    }

    /// The histogram the TF editor draws: `{lo, hi, counts}` (256 bins, NaN not counted).
    pub fn histogram(&self) -> &Value {
        &self.histogram
    }

    /// Replaces the keys of `patch` (`transfer_function`, `camera`, `render`) in the state and
    /// returns the new normalized scene and its version; anything else (a `volume` key,
    /// unknown keys, a scene the renderer refuses, a render beyond the viewer's [`limits`]) is
    /// an error and leaves the state as it was. Never renders and never waits on a render:
    /// the scheduler takes the new state up and cancels what it makes stale.
    pub fn update(&self, patch: &Value) -> Result<(Value, u64), ViewError> {
        let Some(patch) = patch.as_object() else {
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
        // Building is cheap (no voxel is read), so the lock is held across it: two updates at
        // once apply one after the other, each to the state the other left.
        let mut st = lock(&self.state);
        let mut scene = st.scene.clone();
        for (k, v) in patch {
            scene[k] = v.clone();
        }
        let new = Arc::new(build(&self.vol, &self.auto, &self.base_dir, &self.volume_json, &scene, st.version + 1)?);
        let out = (new.scene.clone(), new.version);
        *st = Arc::clone(&new);
        drop(st);
        self.sched.state_changed(new.version);
        Ok(out)
    }

    /// Waits for a frame newer than `after` (up to `timeout`); `None` on timeout or once the
    /// viewer is closed.
    pub async fn next_frame(&self, after: u64, timeout: std::time::Duration) -> Option<Arc<Frame>> {
        self.sched.next_frame(after, timeout).await
    }

    /// The exact image of the current state (the last exact frame when it shows this state,
    /// else a render on the save lane), its normalized scene and background. Blocks; for
    /// callers outside the server (Python's `snapshot`).
    pub fn exact(&self) -> Result<Exact, ViewError> {
        let st = self.current();
        let job = self.sched.submit(Arc::clone(&st), scheduler::Want::Image, None).map_err(err)?;
        match job.wait_blocking()? {
            scheduler::Output::Image(img) => Ok((img, st.scene.clone(), st.background)),
            scheduler::Output::Png(_) => Err(err("internal: the save lane answered a PNG for an image")),
        }
    }

    /// The current state's exact frame as a PNG carrying its scene (text chunk
    /// `raysplit-scene`): what Save PNG downloads. Blocks.
    /// With `render.certify` the PNG is certified: every channel the rounding of the exact value.
    pub fn save_png(&self) -> Result<Vec<u8>, ViewError> {
        let job = self.sched.submit(self.current(), scheduler::Want::Png, None).map_err(err)?;
        match job.wait_blocking()? {
            scheduler::Output::Png(png) => Ok(png),
            scheduler::Output::Image(_) => Err(err("internal: the save lane answered an image for a PNG")),
        }
    }

    /// Stops the scheduler: every render in progress is cancelled, waiting saves fail and
    /// frame requests answer at once.
    pub fn close(&self) {
        self.sched.close();
    }

    /// Whether [`Viewer::close`] was called.
    pub fn is_closed(&self) -> bool {
        self.sched.is_closed()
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
        ctrl: &RenderControl<'_>,
    ) -> raysplit::Result<Image> {
        let vol = self.volume_for(crop)?;
        if let Backend::Gpu(gpu, gv) = &self.backend {
            // The resident volume is the whole one; crops render on the CPU.
            if crop.is_none() && raysplit_gpu::check_options(opts).is_ok() {
                return gpu.render_uploaded(gv, &self.vol, tf, cam, opts, ctrl).map_err(|e| match e {
                    raysplit_gpu::GpuError::Core(e) => e,
                    e => raysplit::Error::InvalidArgument { field: "backend".into(), reason: e.to_string() },
                });
            }
        }
        raysplit::render(&vol, tf, cam, opts, ctrl)
    }

    /// The PNG Save PNG downloads for state `st`: its exact image (certified with
    /// `render.certify`) with the scene in a text chunk.
    fn encode_save(
        &self,
        st: &State,
        opts: &RenderOptions,
        img: Option<&Image>,
        ctrl: &RenderControl<'_>,
    ) -> Result<Vec<u8>, ViewError> {
        let text = serde_json::to_string_pretty(&st.scene).map_err(err)?;
        let chunks = [(raysplit_io::image::SCENE_KEYWORD, text.as_str())];
        if st.scene["render"]["certify"] == json!(true) {
            let Some(bg) = st.background else {
                return Err(err("render.certify composites over the background; turn transparent off to certify"));
            };
            let vol = self.volume_for(st.crop).map_err(err)?;
            let c = raysplit_io::certify::render_certified(&vol, &st.tf, &st.cam, opts, 8, bg, ctrl).map_err(err)?;
            return raysplit_io::certify::encode_certified_png(&c, &chunks).map_err(err);
        }
        let rendered;
        let img = match img {
            Some(i) => i,
            None => {
                rendered = self.render(st.crop, &st.tf, &st.cam, opts, ctrl).map_err(err)?;
                &rendered
            }
        };
        raysplit_io::image::encode_png(img, false, st.background, &chunks, false).map_err(err)
    }
}

pub(crate) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
}

/// The parse error of a scene, named by its field (`render.tolerance: invalid type …`).
fn parse_scene(scene: &Value) -> Result<Scene, ViewError> {
    let mut parsable = scene.clone();
    // The loader never reads the volume here; a placeholder keeps in-memory volumes parsable.
    parsable["volume"] = json!({"type": "marschner_lobb", "n": 2});
    serde_path_to_error::deserialize(parsable).map_err(|e| {
        let path = e.path().to_string();
        let inner = e.into_inner();
        if path.is_empty() || path == "." {
            err(inner)
        } else {
            err(format!("{path}: {inner}"))
        }
    })
}

/// Builds a state from a scene (its `volume` key is ignored: the viewer's volume is fixed).
/// Reads no voxel: an automatic TF is built from the histogram counted at start.
fn build(
    vol: &Volume,
    auto: &AutoSource,
    base_dir: &Path,
    volume_json: &Value,
    scene: &Value,
    version: u64,
) -> Result<State, ViewError> {
    let mut s = parse_scene(scene)?;
    s.base_dir = base_dir.to_path_buf();
    let tf = match &s.transfer_function {
        TfSpec::Auto { colormap, opacity_scale } => TransferFunction::auto_from_histogram(
            &auto.counts,
            auto.range,
            auto.bounds,
            colormap.as_deref().unwrap_or("viridis"),
        )
        .and_then(|t| t.with_opacity_scale(*opacity_scale))
        .map_err(|e| err(format!("transfer_function: {e}")))?,
        _ => s.transfer_function_for(vol).map_err(err)?,
    };
    let cam = s.camera(vol, None).map_err(err)?;
    let opts = s.options().map_err(err)?;
    limits::check(vol, &cam, &opts)?;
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

    fn viewer(n: usize) -> Arc<Viewer> {
        let scene = Scene::default_scene();
        let vol = raysplit::marschner_lobb(n, 6.0, 0.25).unwrap_or_else(|e| panic!("{e}"));
        Viewer::new(vol, &scene, json!({"type": "marschner_lobb", "n": n}), Backend::Cpu)
            .unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn updates_replace_keys_or_change_nothing() {
        let v = viewer(9);
        let before = v.scene();
        for bad in [
            json!({"volume": {}}),
            json!({"camera": {"type": "orbit", "width": 0}}),
            json!({"render": {"crop": [[0, 0, 0], [9, 1, 1]]}}),
            json!({"render": {"method": "magic"}}),
            json!({"render": {"tolerance": 1e-300}}),
            json!({"render": {"method": "stepping", "step": 1e-7}}),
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

    #[test]
    fn an_automatic_tf_from_the_start_histogram_is_the_volumes_own() {
        // The viewer builds `auto` TFs from the counts it took at start, without the voxels:
        // the same TF as `TransferFunction::auto` of the volume, for each colormap.
        let v = viewer(17);
        for cmap in ["viridis", "bone", "gray"] {
            let (scene, _) = v
                .update(&json!({"transfer_function": {"type": "auto", "colormap": cmap}}))
                .unwrap_or_else(|e| panic!("{e}"));
            let want = TransferFunction::auto(v.volume(), cmap).unwrap_or_else(|e| panic!("{e}"));
            let tf = &scene["transfer_function"];
            let got = TransferFunction::new(
                serde_json::from_value(tf["density"].clone()).unwrap_or_default(),
                serde_json::from_value(tf["absorption"].clone()).unwrap_or_default(),
                serde_json::from_value(tf["color"].clone()).unwrap_or_default(),
            )
            .unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(got, want, "{cmap}");
        }
        v.close();
    }

    #[test]
    fn snapshot_and_save_come_from_the_save_lane_and_close_fails_them() {
        let v = viewer(9);
        let (img, scene, bg) = v.exact().unwrap_or_else(|e| panic!("{e}"));
        let st = v.current();
        let want = raysplit::render(v.volume(), &st.tf, &st.cam, &st.opts, &RenderControl::default())
            .unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(*img, want);
        assert_eq!((scene, bg), (st.scene.clone(), st.background));
        let png = v.save_png().unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
        v.close();
        assert!(v.save_png().is_err() && v.exact().is_err());
    }
}
