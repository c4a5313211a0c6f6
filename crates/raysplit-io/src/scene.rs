//! JSON scene files: volume, transfer function, camera and render options in one document.
//! The schema is written down in `docs/scene-format.md`; unknown keys are errors (a typo
//! should not silently fall back to a default).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use raysplit::{Camera, Projection, Quadrature, RenderOptions, TransferFunction, Volume};

use crate::{IoError, Result};

/// The embedded default scene: Marschner–Lobb 128³ at 512×512 with three narrow triangular
/// peaks (no downloads). Identical to `examples/marschner_lobb.json`.
pub const DEFAULT_SCENE: &str = include_str!("default_scene.json");

/// A whole scene.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a scene object: volume, transfer_function, and optionally camera and render")]
pub struct Scene {
    /// Where the values come from.
    pub volume: VolumeSpec,
    /// The transfer function.
    pub transfer_function: TfSpec,
    /// The camera (default: an orbit view).
    #[serde(default)]
    pub camera: CameraSpec,
    /// Method and options (default: split, adaptive, ε = 1e-3).
    #[serde(default)]
    pub render: RenderSpec,
    /// Directory that relative paths are resolved against (the scene file's).
    #[serde(skip)]
    pub base_dir: PathBuf,
}

/// The volume of a scene.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(
    tag = "type",
    rename_all = "snake_case",
    deny_unknown_fields,
    expecting = r#"a volume object with "type": "marschner_lobb", "file" or "zarr""#
)]
pub enum VolumeSpec {
    /// The synthetic Marschner–Lobb volume.
    MarschnerLobb {
        /// Vertices per axis.
        #[serde(default = "default_n")]
        n: usize,
        /// f_M.
        #[serde(default = "default_fm")]
        fm: f64,
        /// α.
        #[serde(default = "default_alpha")]
        alpha: f64,
    },
    /// A volume file (`.npy`); spacing and origin override the file's where given.
    File {
        /// Path, relative to the scene file.
        path: PathBuf,
        /// Voxel spacing (x, y, z).
        #[serde(skip_serializing_if = "Option::is_none")]
        spacing: Option<[f64; 3]>,
        /// World position of vertex 0.
        #[serde(skip_serializing_if = "Option::is_none")]
        origin: Option<[f64; 3]>,
        /// Replaces NaN voxels (missing data, else transparent).
        #[serde(skip_serializing_if = "Option::is_none")]
        nan_value: Option<f64>,
        /// The DICOM series to read from a folder holding several (SeriesInstanceUID or
        /// SeriesNumber).
        #[serde(skip_serializing_if = "Option::is_none")]
        series: Option<String>,
    },
    /// A Zarr array or OME-Zarr image, rendered brick by brick by `raysplit.distributed`
    /// (`raysplit-dask render`); this process does not read it whole.
    Zarr {
        /// Path of the store, relative to the scene file.
        path: PathBuf,
        /// OME-Zarr pyramid level.
        #[serde(default)]
        level: usize,
        /// Voxel spacing (x, y, z), overriding the store's metadata.
        #[serde(skip_serializing_if = "Option::is_none")]
        spacing: Option<[f64; 3]>,
        /// World position of vertex 0, overriding the store's metadata.
        #[serde(skip_serializing_if = "Option::is_none")]
        origin: Option<[f64; 3]>,
        /// Replaces NaN voxels (missing data, else transparent).
        #[serde(skip_serializing_if = "Option::is_none")]
        nan_value: Option<f64>,
    },
}

fn default_n() -> usize {
    128
}
fn default_fm() -> f64 {
    6.0
}
fn default_alpha() -> f64 {
    0.25
}
fn default_one() -> f64 {
    1.0
}

/// The transfer function of a scene.
#[derive(Debug, Clone, Deserialize)]
#[serde(
    tag = "type",
    rename_all = "snake_case",
    deny_unknown_fields,
    expecting = r#"a transfer_function object with "type": "points", "axes", "peaks" or "auto""#
)]
pub enum TfSpec {
    /// The volume's automatic TF ([`TransferFunction::auto`]): a colormap ramp over the robust
    /// range of its histogram.
    Auto {
        /// A built-in colormap (default viridis).
        colormap: Option<String>,
        /// Factor on σ.
        #[serde(default = "default_one")]
        opacity_scale: f64,
    },
    /// One list of control points.
    Points {
        /// Positions (data units), non-decreasing (two equal ones: a step).
        density: Vec<f64>,
        /// σ per world length at each point.
        absorption: Vec<f64>,
        /// Linear RGB at each point.
        color: Vec<[f64; 3]>,
        /// Factor on σ.
        #[serde(default = "default_one")]
        opacity_scale: f64,
    },
    /// Separate absorption and colour axes, merged exactly.
    Axes {
        /// `[density, absorption]` pairs.
        absorption: Vec<[f64; 2]>,
        /// `[density, r, g, b]` rows.
        color: Vec<[f64; 4]>,
        /// Factor on σ.
        #[serde(default = "default_one")]
        opacity_scale: f64,
    },
    /// Triangular peaks.
    Peaks {
        /// Peak centres.
        centers: Vec<f64>,
        /// Full width at the base.
        width: f64,
        /// Peak absorption (one, or one per peak).
        absorption: Vec<f64>,
        /// Colour per peak (one, or one per peak).
        colors: Vec<[f64; 3]>,
        /// Factor on σ.
        #[serde(default = "default_one")]
        opacity_scale: f64,
    },
}

/// The camera of a scene.
#[derive(Debug, Clone, Deserialize)]
#[serde(
    tag = "type",
    rename_all = "snake_case",
    deny_unknown_fields,
    expecting = r#"a camera object with "type": "orbit" or "look_at""#
)]
pub enum CameraSpec {
    /// Orbit around the volume's centre, +z up.
    Orbit {
        /// Degrees about +z.
        #[serde(default = "default_yaw")]
        yaw: f64,
        /// Degrees of elevation.
        #[serde(default = "default_pitch")]
        pitch: f64,
        /// In bounding-sphere radii; omitted fits the volume.
        distance: Option<f64>,
        /// Vertical field of view, degrees.
        #[serde(default = "default_fov")]
        fov_y: f64,
        /// Pixels.
        #[serde(default = "default_size")]
        width: usize,
        /// Pixels.
        #[serde(default = "default_size")]
        height: usize,
    },
    /// Explicit look-at pinhole (or orthographic with `view_height`).
    LookAt {
        /// Eye position (world).
        eye: [f64; 3],
        /// Target (world).
        target: [f64; 3],
        /// Up vector.
        up: [f64; 3],
        /// Vertical field of view, degrees (perspective).
        #[serde(default = "default_fov")]
        fov_y: f64,
        /// World height of an orthographic view; given, the camera is orthographic.
        view_height: Option<f64>,
        /// Pixels.
        #[serde(default = "default_size")]
        width: usize,
        /// Pixels.
        #[serde(default = "default_size")]
        height: usize,
    },
}

fn default_yaw() -> f64 {
    30.0
}
fn default_pitch() -> f64 {
    25.0
}
fn default_fov() -> f64 {
    45.0
}
fn default_size() -> usize {
    512
}

impl Default for CameraSpec {
    fn default() -> Self {
        CameraSpec::Orbit {
            yaw: default_yaw(),
            pitch: default_pitch(),
            distance: None,
            fov_y: default_fov(),
            width: default_size(),
            height: default_size(),
        }
    }
}

/// Render options of a scene; every field optional.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields, expecting = "a render object of method options (method, tolerance, step, ...)")]
pub struct RenderSpec {
    /// `split`, `stepping` or `reference`.
    pub method: Option<String>,
    /// Absolute per-channel tolerance.
    pub tolerance: Option<f64>,
    /// Step in voxels (stepping).
    pub step: Option<f64>,
    /// `adaptive` or `simpson`.
    pub quadrature: Option<String>,
    /// Simpson sub-intervals.
    pub samples: Option<usize>,
    /// `f32` or `f64`.
    pub precision: Option<String>,
    /// `by_parts` or `direct`.
    pub emission: Option<String>,
    /// Linear RGB background for PNG output.
    pub background: Option<[f64; 3]>,
    /// Pre-integration table side.
    pub table_size: Option<usize>,
    /// Isovalues (`isosurfaces`).
    pub isovalues: Option<Vec<f64>>,
    /// RGBA per isovalue.
    pub iso_colors: Option<Vec<[f64; 4]>>,
    /// Phong shading with default weights (`true`) or none.
    pub shading: Option<bool>,
    /// `scale_invariant` by stepping.
    pub si_stepping: Option<bool>,
    /// Render only the cells between these vertices: `[[x0, y0, z0], [x1, y1, z1]]`, vertex
    /// indices, inclusive.
    pub crop: Option<[[usize; 3]; 2]>,
    /// PNG output with alpha instead of composited over the background.
    pub transparent: Option<bool>,
    /// Certified quantised PNG output: every channel the rounding of the exact value.
    pub certify: Option<bool>,
}

fn core_err(path: &Path) -> impl Fn(raysplit::Error) -> IoError + '_ {
    move |error| IoError::Invalid { path: path.display().to_string(), error }
}

impl Scene {
    /// Parses a scene from JSON text; `origin` names it in errors, `base_dir` resolves paths.
    pub fn parse(text: &str, origin: &Path, base_dir: &Path) -> Result<Self> {
        let mut s: Scene =
            serde_json::from_str(text).map_err(|e| IoError::format(origin, "scene", crate::json_error(&e)))?;
        s.base_dir = base_dir.to_path_buf();
        Ok(s)
    }

    /// Reads a scene file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| IoError::os(path, e))?;
        Scene::parse(&text, path, path.parent().unwrap_or(Path::new(".")))
    }

    /// The embedded default scene.
    pub fn default_scene() -> Self {
        match Scene::parse(DEFAULT_SCENE, Path::new("<default scene>"), Path::new(".")) {
            Ok(s) => s,
            // The embedded scene is checked by a test; this cannot happen in a release.
            Err(e) => unreachable!("embedded default scene is invalid: {e}"),
        }
    }

    /// Builds the volume.
    pub fn volume(&self) -> Result<Volume> {
        match &self.volume {
            VolumeSpec::MarschnerLobb { n, fm, alpha } => {
                raysplit::marschner_lobb(*n, *fm, *alpha).map_err(core_err(Path::new("volume")))
            }
            VolumeSpec::File { path, spacing, origin, nan_value, series } => {
                let p = self.base_dir.join(path);
                let vol = load_volume_from(&p, series.as_deref(), *spacing, *origin)?;
                match nan_value {
                    Some(v) => vol.with_nan_value(*v).map_err(core_err(&p)),
                    None => Ok(vol),
                }
            }
            VolumeSpec::Zarr { path, .. } => Err(IoError::format(
                &self.base_dir.join(path),
                "volume",
                "a Zarr store is rendered brick by brick: `raysplit-dask render SCENE` (pip install \"raysplit[distributed]\")",
            )),
        }
    }

    /// Builds the transfer function; an `auto` one needs the volume
    /// ([`Scene::transfer_function_for`]).
    pub fn transfer_function(&self) -> Result<TransferFunction> {
        self.transfer_function.build(None)
    }

    /// Builds the transfer function for the scene's volume `vol` (which an `auto` TF reads).
    pub fn transfer_function_for(&self, vol: &Volume) -> Result<TransferFunction> {
        self.transfer_function.build(Some(vol))
    }

    /// The scene in `path`, whatever it is: a scene file (`.json` with a `volume` key), or a
    /// volume file of any readable format (another `.json` is a raw volume's sidecar),
    /// which becomes a scene with the default orbit camera and the automatic TF. Anything else
    /// is an error naming the formats expected.
    pub fn open(path: &Path) -> Result<Self> {
        let name = path.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
        if name.ends_with(".json") {
            let text = std::fs::read_to_string(path).map_err(|e| IoError::os(path, e))?;
            // A raw volume's sidecar has no `volume` key; text that is not JSON at all gets the
            // scene parser's error.
            let is_scene = match serde_json::from_str::<serde_json::Value>(&text) {
                Ok(serde_json::Value::Object(m)) => m.contains_key("volume"),
                _ => true,
            };
            if is_scene {
                return Scene::parse(&text, path, path.parent().unwrap_or(Path::new(".")));
            }
        } else if name.ends_with(".png") {
            return match crate::image::read_png_text(path, crate::image::SCENE_KEYWORD)? {
                Some(text) => Scene::parse(&text, path, path.parent().unwrap_or(Path::new("."))),
                None => Err(IoError::Unsupported {
                    path: path.display().to_string(),
                    reason: format!(
                        "a PNG without a \"{}\" text chunk (only images raysplit saved with their scene are scenes)",
                        crate::image::SCENE_KEYWORD
                    ),
                }),
            };
        } else if !VOLUME_EXTENSIONS.iter().any(|e| name.ends_with(e))
            && !path.is_dir()
            && !crate::dicom::is_dicom_file(path)
        {
            if !path.exists() {
                return Err(IoError::os(path, std::io::Error::from(std::io::ErrorKind::NotFound)));
            }
            return Err(IoError::Unsupported {
                path: path.display().to_string(),
                reason: format!(
                    "neither a scene (.json with a \"volume\" key, or a .png raysplit saved) nor a volume file \
                     (endings: {}; a DICOM file or a folder holding a DICOM series)",
                    VOLUME_EXTENSIONS.join(" ")
                ),
            });
        }
        Ok(Scene::for_volume(path))
    }

    /// Chooses the DICOM series of the scene's volume folder (`--series`).
    pub fn set_series(&mut self, want: &str) -> Result<()> {
        match &mut self.volume {
            VolumeSpec::File { series, .. } => {
                *series = Some(want.to_string());
                Ok(())
            }
            VolumeSpec::MarschnerLobb { .. } | VolumeSpec::Zarr { .. } => Err(IoError::format(
                Path::new("volume"),
                "series",
                "a DICOM series is chosen for a volume read from a folder; this scene's volume is not one",
            )),
        }
    }

    /// A scene of the volume file `path`: default orbit camera, automatic TF, default options.
    pub fn for_volume(path: &Path) -> Self {
        let file = path.file_name().map_or_else(|| path.to_path_buf(), PathBuf::from);
        Scene {
            volume: VolumeSpec::File { path: file, spacing: None, origin: None, nan_value: None, series: None },
            transfer_function: TfSpec::Auto { colormap: None, opacity_scale: 1.0 },
            camera: CameraSpec::default(),
            render: RenderSpec::default(),
            base_dir: path.parent().map_or_else(|| PathBuf::from("."), Path::to_path_buf),
        }
    }
}

impl TfSpec {
    /// The TF this describes; `vol` is what an `auto` TF reads.
    pub fn build(&self, vol: Option<&Volume>) -> Result<TransferFunction> {
        let e = core_err(Path::new("transfer_function"));
        let (tf, scale) = match self {
            TfSpec::Auto { colormap, opacity_scale } => {
                let Some(vol) = vol else {
                    return Err(IoError::Invalid {
                        path: "transfer_function".into(),
                        error: raysplit::Error::InvalidArgument {
                            field: "transfer_function".into(),
                            reason: "an \"auto\" transfer function needs its volume".into(),
                        },
                    });
                };
                (TransferFunction::auto(vol, colormap.as_deref().unwrap_or("viridis")), *opacity_scale)
            }
            TfSpec::Points { density, absorption, color, opacity_scale } => {
                (TransferFunction::new(density.clone(), absorption.clone(), color.clone()), *opacity_scale)
            }
            TfSpec::Axes { absorption, color, opacity_scale } => {
                let a: Vec<(f64, f64)> = absorption.iter().map(|p| (p[0], p[1])).collect();
                let c: Vec<(f64, [f64; 3])> = color.iter().map(|p| (p[0], [p[1], p[2], p[3]])).collect();
                (TransferFunction::from_axes(&a, &c), *opacity_scale)
            }
            TfSpec::Peaks { centers, width, absorption, colors, opacity_scale } => {
                (TransferFunction::peaks(centers, *width, absorption, colors), *opacity_scale)
            }
        };
        tf.and_then(|t| t.with_opacity_scale(scale)).map_err(e)
    }

    /// Reads a transfer function file: a JSON object of any `transfer_function` form (or a
    /// whole scene, whose `transfer_function` is taken).
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| IoError::os(path, e))?;
        let value: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| IoError::format(path, "transfer function", crate::json_error(&e)))?;
        let value = match value {
            serde_json::Value::Object(mut m) if m.contains_key("volume") && m.contains_key("transfer_function") => {
                m.remove("transfer_function").unwrap_or_default()
            }
            v => v,
        };
        serde_json::from_value(value).map_err(|e| IoError::format(path, "transfer function", crate::json_error(&e)))
    }
}

impl Scene {
    /// Builds the camera for `vol`; `size` overrides the scene's image size.
    pub fn camera(&self, vol: &Volume, size: Option<(usize, usize)>) -> Result<Camera> {
        let e = core_err(Path::new("camera"));
        match &self.camera {
            CameraSpec::Orbit { yaw, pitch, distance, fov_y, width, height } => {
                let (w, h) = size.unwrap_or((*width, *height));
                Camera::orbit(vol.bounds(), *yaw, *pitch, *distance, *fov_y, w, h).map_err(e)
            }
            CameraSpec::LookAt { eye, target, up, fov_y, view_height, width, height } => {
                let (w, h) = size.unwrap_or((*width, *height));
                let proj = match view_height {
                    Some(hv) => Projection::Orthographic { height: *hv },
                    None => Projection::Perspective { fov_y: *fov_y },
                };
                Camera::new(*eye, *target, *up, proj, w, h).map_err(e)
            }
        }
    }

    /// The render options of the scene over the library defaults.
    pub fn options(&self) -> Result<RenderOptions> {
        let r = &self.render;
        let overrides = raysplit::Overrides {
            method: r.method.clone(),
            tolerance: r.tolerance,
            step: r.step,
            quadrature: r.quadrature.clone(),
            samples: r.samples,
            emission: r.emission.clone(),
            precision: r.precision.clone(),
            table_size: r.table_size,
            isovalues: r.isovalues.clone(),
            iso_colors: r.isovalues.as_ref().and(r.iso_colors.clone()),
            shading: (r.shading == Some(true)).then(raysplit::Shading::default),
            si_stepping: r.si_stepping,
            ..raysplit::Overrides::default()
        };
        overrides.apply(RenderOptions::default()).map_err(core_err(Path::new("render")))
    }

    /// The `volume` key as JSON, a file's path made absolute (so it loads from anywhere).
    pub fn volume_json(&self) -> Result<serde_json::Value> {
        let spec = match &self.volume {
            VolumeSpec::File { path, spacing, origin, nan_value, series } => {
                let p = self.base_dir.join(path);
                let p = std::fs::canonicalize(&p).unwrap_or(p);
                let (spacing, origin, nan_value, series) = (*spacing, *origin, *nan_value, series.clone());
                VolumeSpec::File { path: p, spacing, origin, nan_value, series }
            }
            VolumeSpec::Zarr { path, level, spacing, origin, nan_value } => {
                let p = self.base_dir.join(path);
                let p = std::fs::canonicalize(&p).unwrap_or(p);
                VolumeSpec::Zarr { path: p, level: *level, spacing: *spacing, origin: *origin, nan_value: *nan_value }
            }
            v => v.clone(),
        };
        serde_json::to_value(spec).map_err(|e| IoError::format(Path::new("volume"), "scene", e.to_string()))
    }

    /// The scene as JSON with every default filled in and every TF, camera and option in one
    /// canonical form (`points`, `look_at`, all render keys), for the volume `vol` it describes;
    /// a file volume's path made absolute so the JSON loads from anywhere. `Scene::parse` of it
    /// gives the same images.
    pub fn normalized(&self, vol: &Volume) -> Result<serde_json::Value> {
        let tf = self.transfer_function_for(vol)?;
        let cam = self.camera(vol, None)?;
        let o = self.options()?;
        self.normalized_from(&tf, &cam, &o)
    }

    /// [`Scene::normalized`] from the TF, camera and options already built from this scene.
    pub fn normalized_from(&self, tf: &TransferFunction, cam: &Camera, o: &RenderOptions) -> Result<serde_json::Value> {
        let mut v = normalized_parts(tf, cam, o, self.background());
        v["volume"] = self.volume_json()?;
        if let Some(c) = self.render.crop {
            v["render"]["crop"] = serde_json::json!(c);
        }
        v["render"]["transparent"] = serde_json::json!(self.transparent());
        v["render"]["certify"] = serde_json::json!(self.certify());
        Ok(v)
    }

    /// The volume to render: `vol` cropped to `render.crop` when the scene has one (the TF,
    /// automatic or not, is built from the whole volume).
    pub fn cropped(&self, vol: Volume) -> Result<Volume> {
        match self.render.crop {
            Some([lo, hi]) => vol.cropped(lo, hi).map_err(core_err(Path::new("render"))),
            None => Ok(vol),
        }
    }

    /// Whether PNG output is certified (`render.certify`).
    pub fn certify(&self) -> bool {
        self.render.certify == Some(true)
    }

    /// Whether PNG output keeps alpha (`render.transparent`) instead of compositing.
    pub fn transparent(&self) -> bool {
        self.render.transparent == Some(true)
    }

    /// The background for PNG output (default black).
    pub fn background(&self) -> [f64; 3] {
        self.render.background.unwrap_or([0.0; 3])
    }
}

/// The `transfer_function`, `camera` and `render` keys of a normalized scene (see
/// [`Scene::normalized`]) for built objects: what a viewer of an in-memory volume starts from.
pub fn normalized_parts(
    tf: &TransferFunction,
    cam: &Camera,
    o: &RenderOptions,
    background: [f64; 3],
) -> serde_json::Value {
    serde_json::json!({
        "transfer_function": tf_json(tf),
        "camera": camera_json(cam),
        "render": render_json(o, background),
    })
}

/// A TF as a scene's `transfer_function` (`points`).
pub fn tf_json(tf: &TransferFunction) -> serde_json::Value {
    serde_json::json!({
        "type": "points", "density": tf.density(), "absorption": tf.absorption(),
        "color": tf.color(), "opacity_scale": tf.opacity_scale(),
    })
}

/// A camera as a scene's `camera` (`look_at`).
pub fn camera_json(cam: &Camera) -> serde_json::Value {
    use serde_json::json;
    let mut camera = json!({
        "type": "look_at", "eye": cam.eye(), "target": cam.target(), "up": cam.up(),
        "width": cam.width(), "height": cam.height(),
    });
    match cam.projection() {
        Projection::Perspective { fov_y } => camera["fov_y"] = json!(fov_y),
        Projection::Orthographic { height } => camera["view_height"] = json!(height),
    }
    camera
}

/// Options and background as a scene's `render`, every key present (`transparent` and `certify`
/// false: those are the scene's, [`Scene::normalized`] sets them).
pub fn render_json(o: &RenderOptions, background: [f64; 3]) -> serde_json::Value {
    use serde_json::json;
    let mut render = json!({
        "method": o.method.name(),
        "tolerance": o.tolerance,
        "step": o.step,
        "precision": o.precision.name(),
        "emission": o.emission.name(),
        "background": background,
        "table_size": o.table_size,
        "shading": o.shading.is_some(),
        "si_stepping": o.si_stepping,
        "transparent": false,
        "certify": false,
    });
    render["quadrature"] = json!(o.quadrature.name());
    if let Quadrature::Simpson(n) = o.quadrature {
        render["samples"] = json!(n);
    }
    if !o.isovalues.is_empty() {
        render["isovalues"] = json!(o.isovalues);
        render["iso_colors"] = json!(o.iso_colors);
    }
    render
}

/// The volume formats `load_volume` reads, by file name ending.
pub const VOLUME_EXTENSIONS: &[&str] =
    &[".nrrd", ".nhdr", ".nii", ".nii.gz", ".hdr", ".npy", ".cvol", ".dat", ".json", ".raw", ".tif", ".tiff", ".dcm"];

/// Loads a volume file by its name's ending: NRRD (`.nrrd`, `.nhdr`), NIfTI (`.nii`,
/// `.nii.gz`, `.hdr`), `.npy`, `.cvol`, `.dat` (+ raw), raw + JSON sidecar (`.json`, or
/// `.raw` with a `.json` beside it), TIFF; a folder is a DICOM series, as is a file that is
/// DICOM whatever its name. `spacing` and `origin`, when given, replace the file's.
pub fn load_volume(path: &Path, spacing: Option<[f64; 3]>, origin: Option<[f64; 3]>) -> Result<Volume> {
    load_volume_from(path, None, spacing, origin)
}

/// [`load_volume`] with the DICOM series to read from a folder holding several.
pub fn load_volume_from(
    path: &Path,
    series: Option<&str>,
    spacing: Option<[f64; 3]>,
    origin: Option<[f64; 3]>,
) -> Result<Volume> {
    let vol = load_volume_oriented(path, series)?.0;
    if spacing.is_none() && origin.is_none() {
        return Ok(vol);
    }
    let s = spacing.unwrap_or(vol.spacing());
    let o = origin.unwrap_or(vol.origin());
    let dims = vol.dims();
    Volume::new(vol.into_data(), dims, s, o)
        .map_err(|error| IoError::Invalid { path: path.display().to_string(), error })
}

/// Loads a volume file as [`load_volume`] does and says how the header's orientation was
/// applied (`None` for formats without orientation: npy, raw, cvol, dat, TIFF).
pub fn load_volume_oriented(path: &Path, series: Option<&str>) -> Result<(Volume, Option<crate::orient::Orientation>)> {
    let name = path.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    if is_zarr(path) {
        return Err(IoError::Unsupported { path: path.display().to_string(), reason: ZARR_TOOL.into() });
    }
    if path.is_dir() || name.ends_with(".dcm") || crate::dicom::is_dicom_file(path) {
        return crate::dicom::read_oriented(path, series).map(|(v, o)| (v, Some(o)));
    }
    if series.is_some() {
        return Err(IoError::format(path, "series", "a series is chosen among the DICOM series of a folder"));
    }
    if name.ends_with(".nrrd") || name.ends_with(".nhdr") {
        return crate::nrrd::read_oriented(path).map(|(v, o)| (v, Some(o)));
    }
    if name.ends_with(".nii") || name.ends_with(".nii.gz") || name.ends_with(".hdr") || name.ends_with(".hdr.gz") {
        return crate::nifti::read_oriented(path).map(|(v, o)| (v, Some(o)));
    }
    let vol = if name.ends_with(".npy") {
        crate::npy::read_volume(path, [1.0; 3], [0.0; 3])?
    } else if name.ends_with(".cvol") {
        crate::formats::read_cvol(path)?
    } else if name.ends_with(".dat") {
        crate::formats::read_dat(path)?
    } else if name.ends_with(".tif") || name.ends_with(".tiff") {
        crate::tiff::read(path)?
    } else if name.ends_with(".json") || name.ends_with(".raw") {
        crate::formats::read_raw_json(path)?
    } else {
        return Err(IoError::Unsupported {
            path: path.display().to_string(),
            reason: format!("unknown volume format; supported endings: {}", VOLUME_EXTENSIONS.join(" ")),
        });
    };
    Ok((vol, None))
}

/// What reads and writes Zarr stores: the Python package's bricked renderer.
const ZARR_TOOL: &str = "a Zarr store: `raysplit-dask info|render|convert` reads and writes it brick by brick \
                         (pip install \"raysplit[distributed]\")";

/// Whether `path` is (or, not existing yet, is named as) a Zarr store.
fn is_zarr(path: &Path) -> bool {
    let name = path.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    name.ends_with(".zarr")
        || path.join("zarr.json").is_file()
        || path.join(".zarray").is_file()
        || path.join(".zgroup").is_file()
}

/// Saves a volume by extension: `.nrrd` (gzip), `.nhdr` is not written; `.npy`. An
/// `anatomical` volume (read from a file with a patient frame, now RAS) is written as a NRRD in
/// `right-anterior-superior` space so that other tools place it the same way.
pub fn save_volume(path: &Path, vol: &Volume, anatomical: bool) -> Result<()> {
    let name = path.file_name().map(|n| n.to_string_lossy().to_ascii_lowercase()).unwrap_or_default();
    if is_zarr(path) {
        return Err(IoError::Unsupported { path: path.display().to_string(), reason: ZARR_TOOL.into() });
    }
    if name.ends_with(".nrrd") {
        crate::nrrd::write(path, vol, true, anatomical)
    } else if name.ends_with(".npy") {
        crate::npy::write_volume(path, vol)
    } else {
        Err(IoError::Unsupported {
            path: path.display().to_string(),
            reason: "volumes are written as .nrrd (gzip) or .npy".into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_scene_parses() {
        let s = Scene::default_scene();
        let v = s.volume().unwrap();
        assert_eq!(v.dims(), [128; 3]);
        let c = s.camera(&v, None).unwrap();
        assert_eq!((c.width(), c.height()), (512, 512));
        assert_eq!(s.transfer_function().unwrap().density().len(), 9);
        assert_eq!(s.options().unwrap().method, raysplit::Method::Split);
    }

    #[test]
    fn unknown_keys_are_errors() {
        let text = r#"{"volume": {"type": "marschner_lobb", "n": 8}, "transfer_function": {"type": "peaks", "centers": [0.5], "width": 0.1, "absorption": [1], "colors": [[1,1,1]]}, "rendr": {}}"#;
        let e = Scene::parse(text, Path::new("s.json"), Path::new(".")).unwrap_err();
        assert!(e.to_string().contains("rendr"), "{e}");
    }

    #[test]
    fn schema_errors_speak_the_schema() {
        // Wrong kinds of value are named in the scene format's words, not as Rust types.
        let tf = r#""transfer_function": {"type": "peaks", "centers": [0.5], "width": 0.1, "absorption": [1], "colors": [[1,1,1]]}"#;
        for (text, want) in [
            (format!(r#"{{"volume": 3, {tf}}}"#), r#"expected a volume object with "type""#),
            (
                r#"{"volume": {"type": "marschner_lobb"}, "transfer_function": "x"}"#.to_string(),
                "transfer_function object",
            ),
            (format!(r#"{{"volume": {{"type": "marschner_lobb"}}, {tf}, "camera": 1}}"#), "camera object"),
            (
                format!(r#"{{"volume": {{"type": "marschner_lobb"}}, {tf}, "camera": [1]}}"#),
                r#"an object with a "type""#,
            ),
            (format!(r#"{{"volume": {{"type": "marschner_lobb"}}, {tf}, "render": 0}}"#), "render object"),
            (format!(r#"{{"volume": {{"type": "marschner_lobb", "n": -4}}, {tf}}}"#), "expected a whole number ≥ 0"),
            (format!(r#"{{"volume": {{"type": "marschner_lobb", "fm": true}}, {tf}}}"#), "expected a number"),
        ] {
            let e = Scene::parse(&text, Path::new("s.json"), Path::new(".")).unwrap_err().to_string();
            assert!(e.contains(want), "{text}: {e}");
            assert!(!e.contains("Spec") && !e.contains("usize") && !e.contains("f64"), "{text}: {e}");
        }
    }

    #[test]
    fn open_tells_scenes_from_volumes() {
        let dir = std::env::temp_dir().join(format!("raysplit-scene-open-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // A raw volume: its sidecar is a .json without a `volume` key.
        std::fs::write(dir.join("v.raw"), [0u8, 10, 20, 30, 40, 50, 60, 70]).unwrap();
        std::fs::write(dir.join("v.json"), r#"{"file": "v.raw", "shape": [2, 2, 2], "dtype": "uint8"}"#).unwrap();
        let s = Scene::open(&dir.join("v.json")).unwrap();
        assert!(matches!(s.transfer_function, TfSpec::Auto { .. }));
        let vol = s.volume().unwrap();
        assert_eq!((vol.dims(), vol.value(1, 1, 1)), ([2; 3], 70.0));
        assert_eq!(s.transfer_function_for(&vol).unwrap().density().len(), 9);
        // An auto TF without its volume is an error, not a guess.
        assert!(s.transfer_function().unwrap_err().to_string().contains("needs its volume"));
        // A scene: a .json with a `volume` key.
        let scene = r#"{"volume": {"type": "file", "path": "v.json"}, "transfer_function": {"type": "auto", "colormap": "gray"}}"#;
        std::fs::write(dir.join("s.json"), scene).unwrap();
        let s = Scene::open(&dir.join("s.json")).unwrap();
        let tf = s.transfer_function_for(&s.volume().unwrap()).unwrap();
        assert!(tf.color().iter().all(|c| c[0] == c[1] && c[1] == c[2]));
        // TF files: a bare TF object, or a scene whose TF is taken.
        assert!(
            matches!(TfSpec::load(&dir.join("s.json")).unwrap(), TfSpec::Auto { colormap: Some(c), .. } if c == "gray")
        );
        std::fs::write(
            dir.join("tf.json"),
            r#"{"type": "peaks", "centers": [0.5], "width": 0.1, "absorption": [1], "colors": [[1,1,1]]}"#,
        )
        .unwrap();
        assert!(matches!(TfSpec::load(&dir.join("tf.json")).unwrap(), TfSpec::Peaks { .. }));
        let e = TfSpec::load(&dir.join("v.json")).unwrap_err().to_string();
        assert!(e.contains("v.json") && e.contains("transfer function"), "{e}");
        // Neither: the error lists what was expected.
        std::fs::write(dir.join("notes.txt"), "hello").unwrap();
        let e = Scene::open(&dir.join("notes.txt")).unwrap_err().to_string();
        assert!(e.contains("notes.txt") && e.contains("scene") && e.contains(".nrrd"), "{e}");
        let e = Scene::open(&dir.join("absent.txt")).unwrap_err().to_string();
        assert!(e.contains("absent.txt"), "{e}");
    }
}
