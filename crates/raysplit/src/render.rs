//! Rendering: methods and options, images in parallel tiles, batches of arbitrary rays.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};

use rayon::prelude::*;

use crate::accel::{CellMask, EmptySpace};
use crate::camera::{norm, Camera};
use crate::error::{invalid, Error, Result};
use crate::grid::{Grid, Voxel};
use crate::integrate::{integrate_ray, unmasked_empty_cells, Emission, Quadrature, Ray, RayParams};
use crate::modes::{self, IsoTable, PreintTable, ShadeParams};
use crate::real::Real;
use crate::tf::{TfTable, TransferFunction};
use crate::traversal::box_interval;
use crate::vector::{VectorSplit, GROUP};
use crate::volume::{Volume, VolumeData};

/// The integration methods of DESIGN §5 implemented here.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Method {
    /// Analytic ray splitting (default).
    Split,
    /// Constant stepping with midpoint samples.
    Stepping,
    /// f64 ground truth: splitting with adaptive quadrature to ~1e-12.
    Reference,
    /// Constant stepping with a 2-D pre-integration table (Röttger/Engel).
    Preintegrated,
    /// Kraus' scale-invariant DVR, integrated in data space (σ per unit of value).
    ScaleInvariant,
    /// Semi-transparent isosurfaces at `isovalues`.
    Isosurfaces,
}

impl Method {
    /// The public name.
    pub fn name(self) -> &'static str {
        match self {
            Method::Split => "split",
            Method::Stepping => "stepping",
            Method::Reference => "reference",
            Method::Preintegrated => "preintegrated",
            Method::ScaleInvariant => "scale_invariant",
            Method::Isosurfaces => "isosurfaces",
        }
    }
}

impl std::str::FromStr for Method {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "split" => Ok(Method::Split),
            "stepping" => Ok(Method::Stepping),
            "reference" => Ok(Method::Reference),
            "preintegrated" => Ok(Method::Preintegrated),
            "scale_invariant" => Ok(Method::ScaleInvariant),
            "isosurfaces" => Ok(Method::Isosurfaces),
            _ => Err(invalid(
                "method",
                format!(
                    "{s:?}: expected one of split, stepping, reference, preintegrated, scale_invariant, isosurfaces"
                ),
            )),
        }
    }
}

/// Working precision of the integration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Precision {
    /// f32: the scalar path in single precision. Where the processor has AVX-512 (or AVX2),
    /// `split` in f64 takes the vector path instead and is the faster of the two on AVX-512
    /// (docs/performance/history.md, ninth round).
    F32,
    /// f64.
    F64,
}

impl std::str::FromStr for Precision {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "f32" | "float32" => Ok(Precision::F32),
            "f64" | "float64" => Ok(Precision::F64),
            _ => Err(invalid("precision", format!("{s:?}: expected f32 or f64"))),
        }
    }
}

/// Render options shared by every entry point. Defaults: split, adaptive, ε = 1e-3, f64.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    /// Integration method.
    pub method: Method,
    /// Absolute error bound per premultiplied channel (split adaptive); also sets early ray
    /// termination (remaining transmittance below ε/2) for split and stepping. Below what the
    /// working precision reaches (about 1e-12 in f64, 1e-6 in f32) the quadrature stops at its
    /// own rounding: the image is then as accurate as rounding allows, not to ε.
    pub tolerance: f64,
    /// Step in voxels (multiples of the smallest spacing), stepping only.
    pub step: f64,
    /// Segment quadrature, split only.
    pub quadrature: Quadrature,
    /// Integrand form of the split quadrature.
    pub emission: Emission,
    /// Working precision (ignored by `reference`, always f64). Default f64.
    pub precision: Precision,
    /// Worker threads; `None` uses all cores.
    pub threads: Option<usize>,
    /// Side of the pre-integration table (`preintegrated`).
    pub table_size: usize,
    /// Isovalues (`isosurfaces`), any order, distinct.
    pub isovalues: Vec<f64>,
    /// RGBA per isovalue (one for all, or one each); A is the opacity per crossing.
    pub iso_colors: Vec<[f64; 4]>,
    /// Phong shading (`split`, `stepping`, `isosurfaces`); `None` renders unshaded.
    pub shading: Option<crate::modes::Shading>,
    /// `scale_invariant` by constant stepping instead of analytic splitting.
    pub si_stepping: bool,
    /// Skip empty macro-cells (exact; off only to measure what it saves).
    pub skip_empty: bool,
    /// The vector front end (eight rays per instruction) where it applies and the processor
    /// has AVX-512 or AVX2 ([`vector_path`]): `split` unshaded in f64 with a cell mask.
    /// Exact: images are bit-identical either way; off only to measure what it saves.
    pub simd: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            method: Method::Split,
            tolerance: 1e-3,
            step: 0.1,
            quadrature: Quadrature::Adaptive,
            emission: Emission::ByParts,
            // f64 by default on the CPU: as fast as f32 here (measured: docs/performance/history.md) and free
            // of f32's ~1e-5 voxel position rounding, which costs ~3e-4 at 0.002-wide peaks.
            precision: Precision::F64,
            threads: None,
            table_size: 512,
            isovalues: Vec::new(),
            iso_colors: Vec::new(),
            shading: None,
            si_stepping: false,
            skip_empty: true,
            simd: true,
        }
    }
}

/// Tolerance of the `reference` method, per channel. Well above f64 rounding over a few
/// thousand segments (~1e-13) and far below anything a method under test reaches.
pub const REFERENCE_TOLERANCE: f64 = 1e-12;

impl RenderOptions {
    /// Checks every option; errors name the option.
    pub fn validate(&self) -> Result<()> {
        if !(self.tolerance.is_finite() && self.tolerance > 0.0 && self.tolerance < 1.0) {
            return Err(invalid("tolerance", format!("{:?}: must lie in (0, 1)", self.tolerance)));
        }
        if !(self.step.is_finite() && self.step >= 1e-7 && self.step <= 1e3) {
            return Err(invalid("step", format!("{:?} voxels: must lie in [1e-7, 1000]", self.step)));
        }
        if let Quadrature::Simpson(n) = self.quadrature {
            if !(1..=10_000).contains(&n) {
                return Err(invalid("samples", format!("{n}: Simpson needs 1..=10000 sub-intervals")));
            }
        }
        if let Some(t) = self.threads {
            if t == 0 || t > 1024 {
                return Err(invalid("threads", format!("{t}: must be in 1..=1024")));
            }
        }
        if !(2..=4096).contains(&self.table_size) {
            return Err(invalid("table_size", format!("{}: must be in 2..=4096", self.table_size)));
        }
        if let Some(sh) = &self.shading {
            let all = [sh.ambient, sh.diffuse, sh.specular, sh.shininess];
            if all.iter().any(|x| !x.is_finite() || *x < 0.0) {
                return Err(invalid("shading", format!("{sh:?}: weights and shininess must be finite and ≥ 0")));
            }
            if matches!(self.method, Method::Reference | Method::Preintegrated | Method::ScaleInvariant) {
                return Err(invalid("shading", format!("not available for method {}", self.method.name())));
            }
        }
        if self.method == Method::Isosurfaces {
            self.iso_table::<f64>()?;
        }
        Ok(())
    }

    /// Sorted isovalues with their RGBA, validated.
    fn iso_table<T: Real>(&self) -> Result<crate::modes::IsoTable<T>> {
        let (v, c) = (&self.isovalues, &self.iso_colors);
        if v.is_empty() {
            return Err(invalid("isovalues", "isosurfaces needs at least one isovalue"));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(invalid("isovalues", format!("{v:?}: must be finite")));
        }
        if c.len() != 1 && c.len() != v.len() {
            return Err(invalid(
                "iso_colors",
                format!("{} colours for {} isovalues (give 1 or one each)", c.len(), v.len()),
            ));
        }
        for (i, rgba) in c.iter().enumerate() {
            if rgba.iter().any(|x| !(0.0..=1.0).contains(x)) {
                return Err(invalid("iso_colors", format!("colour {i} is {rgba:?}; components must lie in [0, 1]")));
            }
        }
        let mut pairs: Vec<(f64, [f64; 4])> =
            v.iter().enumerate().map(|(i, &x)| (x, c[if c.len() == 1 { 0 } else { i }])).collect();
        pairs.sort_by(|a, b| a.0.total_cmp(&b.0));
        if pairs.windows(2).any(|w| w[0].0 == w[1].0) {
            return Err(invalid("isovalues", format!("{v:?}: values must be distinct")));
        }
        Ok(crate::modes::IsoTable {
            values: pairs.iter().map(|p| T::c(p.0)).collect(),
            rgba: pairs.iter().map(|p| p.1.map(T::c)).collect(),
        })
    }

    /// The per-ray parameters in working precision `T` for a volume whose smallest spacing is
    /// `min_spacing`: tolerance shares, termination threshold, step in world length.
    pub fn params<T: Real>(&self, min_spacing: f64) -> RayParams<T> {
        let (tol, quadrature, emission, stepping) = match self.method {
            Method::Reference => (REFERENCE_TOLERANCE, Quadrature::Adaptive, Emission::ByParts, false),
            Method::Stepping => (self.tolerance, self.quadrature, self.emission, true),
            _ => (self.tolerance, self.quadrature, self.emission, false),
        };
        let quadrature = match quadrature {
            Quadrature::Simpson(n) => Quadrature::Simpson(n + n % 2),
            q => q,
        };
        // Half the budget to early termination (the rest of the ray adds at most T to any
        // channel), three eighths to quadrature, one eighth to the split points (DESIGN §6.7);
        // the reference finds its split points to the last bit.
        let root_share = if self.method == Method::Reference { 0.0 } else { tol / 8.0 };
        RayParams {
            stepping,
            quadrature,
            emission,
            quad_tolerance: T::c(tol / 2.0 - root_share),
            root_tolerance: T::c(root_share),
            ert: T::c(tol / 2.0),
            step: T::c(self.step * min_spacing),
            max_depth: if T::EPS.to_f64() < 1e-10 { 40 } else { 18 },
        }
    }
}

/// Whether this processor runs the vector front end ([`RenderOptions::simd`]).
pub fn vector_front_end() -> bool {
    crate::vector::available()
}

pub use crate::vector::VectorPath;

/// The path unshaded f64 `split` renders take on this processor with
/// [`RenderOptions::simd`] on (the best instruction set it has that the lanes use; with it
/// off, [`VectorPath::Scalar`]): what `raysplit info --cpu` and `rs.cpu_info()` name.
pub fn vector_path() -> VectorPath {
    crate::vector::path()
}

/// Lets renders take at most the path `best` from now on, in this process (for tests and
/// measurements: the AVX2 path on a processor with AVX-512, or the scalar path throughout).
#[doc(hidden)]
pub fn limit_vector_path(best: VectorPath) {
    crate::vector::limit(best)
}

/// Makes the vector path's walk over the cell mask run in lanes (`Some(true)`), ray by ray
/// (`Some(false)`) or as the path chooses (`None`) from now on, in this process (for tests and
/// measurements: both walks give the same cells, bit for bit).
#[doc(hidden)]
pub fn force_lane_walk(lanes: Option<bool>) {
    crate::vector::force_lane_walk(lanes)
}

/// Rays traced through the vector front end so far, by this process (for tests: that the
/// path they compare was taken).
#[doc(hidden)]
pub fn vector_rays_traced() -> u64 {
    crate::vector::TRACED.load(Ordering::Relaxed)
}

/// How many leaps over empty space the vector walk's lanes made so far, by this process (for
/// tests: that the comparison with the scalar path covers them).
#[doc(hidden)]
pub fn vector_leaps() -> u64 {
    crate::vector::LEAPS.load(Ordering::Relaxed)
}

/// What the vector back end did so far, by this process (for tests: that each of its paths
/// was taken): pieces integrated in lanes, pieces it passed to the scalar path (an extremum
/// inside), segments thicker than ln 2/2, rays taken up again in a later round, colour-ramp
/// segments whose emission the lanes' first quadrature panel gave, and those the scalar
/// quadrature refined.
#[doc(hidden)]
pub fn vector_back_end_counts() -> [u64; 6] {
    crate::vector::BACK_END.each_ref().map(|c| c.load(Ordering::Relaxed))
}

/// Progress reporting and cancellation for long renders.
#[derive(Default)]
pub struct RenderControl<'a> {
    /// Set to true to stop; the render returns [`Error::Cancelled`].
    pub cancel: Option<&'a AtomicBool>,
    /// Called now and then with (rays done, rays total), from worker threads.
    pub progress: Option<&'a (dyn Fn(usize, usize) + Sync)>,
}

/// A rendered image: float32 premultiplied linear RGBA, row 0 at the top.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `height × width × 4` values.
    pub data: Vec<f32>,
}

impl Image {
    /// RGBA of pixel (x, y).
    pub fn pixel(&self, x: usize, y: usize) -> [f32; 4] {
        let i = 4 * (y * self.width + x);
        [self.data[i], self.data[i + 1], self.data[i + 2], self.data[i + 3]]
    }
}

/// Runs `f` in the global thread pool, or in a pool of `threads` threads. Pools are kept for
/// later renders (those of the last two sizes asked for): starting one per render cost its
/// threads' start and their scratch buffers' first use every time.
pub(crate) fn with_pool<R: Send>(threads: Option<usize>, f: impl FnOnce() -> R + Send) -> Result<R> {
    use std::sync::{Arc, Mutex};
    const KEPT_POOLS: usize = 2;
    static POOLS: Mutex<Vec<(usize, Arc<rayon::ThreadPool>)>> = Mutex::new(Vec::new());
    let Some(n) = threads else { return Ok(f()) };
    let kept = {
        let pools = POOLS.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
        pools.iter().find(|(k, _)| *k == n).map(|(_, p)| Arc::clone(p))
    };
    let pool = match kept {
        Some(p) => p,
        None => {
            let p = Arc::new(
                rayon::ThreadPoolBuilder::new()
                    .num_threads(n)
                    .build()
                    .map_err(|e| invalid("threads", format!("{n}: could not start the thread pool: {e}")))?,
            );
            let mut pools = POOLS.lock().unwrap_or_else(std::sync::PoisonError::into_inner);
            pools.retain(|(k, _)| *k != n);
            pools.push((n, Arc::clone(&p)));
            if pools.len() > KEPT_POOLS {
                pools.remove(0);
            }
            p
        }
    };
    Ok(pool.install(f))
}

/// A ray source: world-space ray of item `i`.
trait Rays: Sync {
    fn count(&self) -> usize;
    fn ray(&self, i: usize) -> ([f64; 3], [f64; 3]);
    /// The image width when ray `i` is pixel `(i % width, i / width)` of an image.
    fn image_width(&self) -> Option<usize> {
        None
    }
    /// The rays of pixels `x0..x1` in each of rows `y0..y1` (an image's: `image_width` is
    /// `Some`), row after row, appended to `out`.
    fn tile(&self, y0: usize, y1: usize, x0: usize, x1: usize, out: &mut Vec<([f64; 3], [f64; 3])>) {
        let w = self.image_width().unwrap_or(0);
        for y in y0..y1 {
            out.extend((x0..x1).map(|x| self.ray(y * w + x)));
        }
    }
}

struct CameraRays<'a>(&'a Camera);
impl Rays for CameraRays<'_> {
    fn count(&self) -> usize {
        self.0.width() * self.0.height()
    }
    fn ray(&self, i: usize) -> ([f64; 3], [f64; 3]) {
        self.0.ray(i % self.0.width(), i / self.0.width())
    }
    fn image_width(&self) -> Option<usize> {
        Some(self.0.width())
    }
    /// As `ray` per pixel (the same values), each column's and row's screen position once.
    fn tile(&self, y0: usize, y1: usize, x0: usize, x1: usize, out: &mut Vec<([f64; 3], [f64; 3])>) {
        let mut sx = [0.0; 64];
        let n = (x1 - x0).min(64);
        for (k, s) in sx.iter_mut().enumerate().take(n) {
            *s = self.0.screen_x(x0 + k);
        }
        for y in y0..y1 {
            let sy = self.0.screen_y(y);
            out.extend((x0..x1).enumerate().map(|(k, x)| {
                let sx = if k < n { sx[k] } else { self.0.screen_x(x) };
                self.0.ray_at(sx, sy)
            }));
        }
    }
}

struct ListRays<'a>(&'a [[f64; 3]], &'a [[f64; 3]]);
impl Rays for ListRays<'_> {
    fn count(&self) -> usize {
        self.0.len()
    }
    fn ray(&self, i: usize) -> ([f64; 3], [f64; 3]) {
        (self.0[i], self.1[i])
    }
}

/// The integrator of one render, chosen once from its options (a closed enum: pbrt-v4's tagged
/// dispatch), holding what it needs beyond the TF and the ray parameters.
#[derive(Clone, Copy)]
enum Integrator<'a, T> {
    /// `split`, `reference` and unshaded `stepping`: [`integrate_ray`].
    Plain,
    SplitShaded(&'a ShadeParams<T>),
    SteppingShaded(&'a ShadeParams<T>),
    Preintegrated(&'a PreintTable),
    ScaleInvariant,
    ScaleInvariantStepping,
    Isosurfaces(&'a IsoTable<T>, Option<&'a ShadeParams<T>>),
}

impl<'a, T: Real> Integrator<'a, T> {
    fn choose(
        method: Method,
        si_stepping: bool,
        shading: Option<&'a ShadeParams<T>>,
        preint: Option<&'a PreintTable>,
        iso: Option<&'a IsoTable<T>>,
    ) -> Self {
        match (method, shading, preint, iso) {
            (Method::Isosurfaces, sh, _, Some(iso)) => Integrator::Isosurfaces(iso, sh),
            (Method::Preintegrated, _, Some(table), _) => Integrator::Preintegrated(table),
            (Method::ScaleInvariant, ..) if si_stepping => Integrator::ScaleInvariantStepping,
            (Method::ScaleInvariant, ..) => Integrator::ScaleInvariant,
            (Method::Stepping, Some(sh), ..) => Integrator::SteppingShaded(sh),
            (Method::Split, Some(sh), ..) => Integrator::SplitShaded(sh),
            _ => Integrator::Plain,
        }
    }
}

/// Everything one ray needs besides its geometry.
struct RayCtx<'a, T> {
    integrator: Integrator<'a, T>,
    tf: &'a TfTable<T>,
    params: RayParams<T>,
    value_span: T,
    empty: Option<EmptySpace<'a>>,
}

/// Integrates one grid-space ray by the context's method; `dw` is the unit world direction.
#[inline]
fn trace<T: Real, S: Voxel>(ctx: &RayCtx<'_, T>, grid: &Grid<'_, S>, o: [T; 3], d: [T; 3], dw: [T; 3]) -> [T; 4] {
    let Some(ray) = Ray::clip(o, d, dw, grid.dims) else {
        return [T::zero(); 4];
    };
    let (tf, p, r) = (ctx.tf, &ctx.params, &ray);
    match ctx.integrator {
        Integrator::Isosurfaces(iso, sh) => modes::isosurfaces(grid, iso, p, sh, ctx.empty, r),
        Integrator::Preintegrated(table) => modes::preintegrated(grid, tf, p, table, r),
        Integrator::ScaleInvariantStepping => modes::scale_invariant_stepping(grid, tf, p, r),
        Integrator::ScaleInvariant => modes::scale_invariant(grid, tf, p, ctx.value_span, ctx.empty, r),
        Integrator::SteppingShaded(sh) => modes::stepping_shaded(grid, tf, p, sh, r),
        Integrator::SplitShaded(sh) => modes::split_shaded(grid, tf, p, sh, ctx.empty, r),
        Integrator::Plain => integrate_ray(grid, tf, p, ctx.empty, o, d),
    }
}

/// A world-space ray (`o_w`, direction `d_w` of any non-zero length) in grid space: origin and
/// direction in grid units with `t` still counting world length (`d` is the unit world direction
/// divided by the spacing), and the unit world direction. A ray starting outside the box is
/// moved to its box entry here, in f64: in f32, a far-away eye would cost its distance's rounding
/// (~1e-5 voxel) in every position along the ray, which is visible at narrow TF peaks.
#[inline]
pub fn grid_ray(
    origin: [f64; 3],
    spacing: [f64; 3],
    dims: [usize; 3],
    o_w: [f64; 3],
    d_w: [f64; 3],
) -> ([f64; 3], [f64; 3], [f64; 3]) {
    let (o, d, inv_len) = to_grid(origin, spacing, dims, o_w, d_w);
    let o = match box_interval(o, d, dims) {
        Some((t_enter, _)) if t_enter > 0.0 => {
            std::array::from_fn(|a| (o[a] + t_enter * d[a]).clamp(0.0, (dims[a] - 1) as f64))
        }
        _ => o,
    };
    (o, d, d_w.map(|x| x * inv_len))
}

/// [`grid_ray`] clipped to the box in one go: the entry point (grid units), the direction
/// (±0 components as +0) and the length inside the box (world); `None` when the ray misses.
#[inline]
pub fn clipped_grid_ray(
    origin: [f64; 3],
    spacing: [f64; 3],
    dims: [usize; 3],
    o_w: [f64; 3],
    d_w: [f64; 3],
) -> Option<([f64; 3], [f64; 3], f64)> {
    let (o, d, _) = to_grid(origin, spacing, dims, o_w, d_w);
    let d = d.map(|x| if x == 0.0 { 0.0 } else { x });
    let (t0, t1) = box_interval(o, d, dims)?;
    Some((std::array::from_fn(|a| (o[a] + t0 * d[a]).clamp(0.0, (dims[a] - 1) as f64)), d, t1 - t0))
}

/// Origin and direction in grid units (`d` the unit world direction divided by the spacing)
/// and the inverse length of `d_w`. An origin coordinate within rounding of a face of the box
/// ([`face_snap`]) is put on it.
#[inline(always)]
fn to_grid(
    origin: [f64; 3],
    spacing: [f64; 3],
    dims: [usize; 3],
    o_w: [f64; 3],
    d_w: [f64; 3],
) -> ([f64; 3], [f64; 3], f64) {
    let inv_len = 1.0 / norm(d_w);
    let o: [f64; 3] =
        std::array::from_fn(|a| face_snap((o_w[a] - origin[a]) / spacing[a], o_w[a], origin[a], spacing[a], dims[a]));
    let d: [f64; 3] = std::array::from_fn(|a| d_w[a] * inv_len / spacing[a]);
    (o, d, inv_len)
}

/// The grid coordinate `g = (x − origin)/spacing` of a world coordinate `x`, put exactly on the
/// box face (0 or `n − 1`) when it lies within the rounding of that division and of the face's
/// own world position `origin + (n − 1)·spacing` (at most `16·ε·((|x| + |origin|)/spacing + n − 1)`
/// away). The box is closed: a ray in a face plane sees the values there, and without this a
/// world point computed on the face lands a few ulps outside in about one case in twelve.
#[inline(always)]
pub(crate) fn face_snap(g: f64, x: f64, origin: f64, spacing: f64, n: usize) -> f64 {
    let hi = (n - 1) as f64;
    let tol = 16.0 * f64::EPSILON * ((x.abs() + origin.abs()) / spacing + hi);
    if (g - hi).abs() <= tol {
        hi
    } else if g.abs() <= tol {
        0.0
    } else {
        g
    }
}

/// Checks a batch of world-space rays: as many directions as origins, finite origins, finite
/// non-zero directions. Errors name the field and the row.
pub fn check_rays(origins: &[[f64; 3]], directions: &[[f64; 3]]) -> Result<()> {
    if origins.len() != directions.len() {
        return Err(invalid("directions", format!("{} directions for {} origins", directions.len(), origins.len())));
    }
    for (i, o) in origins.iter().enumerate() {
        if o.iter().any(|x| !x.is_finite()) {
            return Err(invalid("origins", format!("row {i} is {o:?}: must be finite")));
        }
    }
    for (i, d) in directions.iter().enumerate() {
        let n = norm(*d);
        if !(n.is_finite() && n > 0.0) {
            return Err(invalid("directions", format!("row {i} is {d:?}: must be finite and non-zero")));
        }
    }
    Ok(())
}

/// The blocks of `vol` the TF leaves empty, its cell mask (kept by the volume, built here
/// when `pays`; else `None`), and the mask's key (what a render without one owes it).
pub(crate) fn tf_masks<T: Real, S: Voxel>(
    vol: &Volume,
    grid: &Grid<'_, S>,
    table: &TfTable<T>,
    pays: bool,
) -> (Vec<bool>, Option<std::sync::Arc<CellMask>>, Vec<u64>) {
    let blocks = vol.macro_grid().empty_blocks(table);
    let key = table.empty_key();
    let cells =
        vol.cell_mask(key.clone(), pays, || CellMask::build::<T, S>(grid, &blocks, |lo, hi| table.empty_on(lo, hi)));
    (blocks, cells, key)
}

/// Runs `T`/`S`-generic work over all rays in chunks; output per ray via `store`.
fn run_rays<T: Real, S: Voxel, O: Send + Copy + Default>(
    vol: &Volume,
    data: &[S],
    tf: &TransferFunction,
    opts: &RenderOptions,
    rays: &dyn Rays,
    ctrl: &RenderControl<'_>,
    out: &mut [O],
    store: impl Fn([T; 4]) -> O + Sync,
) -> Result<()> {
    let grid = Grid { data, dims: vol.dims(), nan: vol.nan_count() > 0 };
    let table: TfTable<T> = tf.table();
    let params: RayParams<T> = opts.params(vol.min_spacing());
    let (vmin, vmax) = vol.value_range();
    let preint = (opts.method == Method::Preintegrated)
        .then(|| PreintTable::get(tf, opts.step * vol.min_spacing(), vmin, vmax, opts.table_size));
    let iso = if opts.method == Method::Isosurfaces { Some(opts.iso_table::<T>()?) } else { None };
    let shading = opts.shading.as_ref().map(|s| ShadeParams::<T>::new(s, vol.spacing()));
    let uses_cells =
        matches!(opts.method, Method::Split | Method::Reference | Method::ScaleInvariant | Method::Isosurfaces)
            && !(opts.method == Method::ScaleInvariant && opts.si_stepping);
    // The cell mask costs one pass over all cells: worth building only when the rays will visit
    // more cells than that (an image), not for a handful of rays through a large volume; one
    // the volume kept from an earlier render with the same test is used by any render, and
    // renders without one count what it would have saved, so that repeated renders build it
    // once that exceeds its cost (Volume::cell_mask). The factor 4 was measured
    // (docs/performance/history.md, eighth round): cold renders with it against 16 and 1,
    // from 128² to 1024² pixels.
    let cells_total: usize = grid.dims.iter().map(|n| n - 1).product();
    let longest = *grid.dims.iter().max().unwrap_or(&2);
    let mask_pays = rays.count().saturating_mul(longest) >= 4 * cells_total;
    let masks = (opts.skip_empty && uses_cells).then(|| {
        let mg = vol.macro_grid();
        match &iso {
            Some(iso) => {
                let blocks = mg.blocks_without(&iso.values);
                let key = iso.empty_key();
                let cells = vol.cell_mask(key.clone(), mask_pays, || {
                    CellMask::build::<T, S>(&grid, &blocks, |lo, hi| iso.none_in(lo, hi))
                });
                (blocks, cells, key)
            }
            None => tf_masks(vol, &grid, &table, mask_pays),
        }
    });
    let empty =
        masks.as_ref().map(|(b, c, _)| EmptySpace { bdims: vol.macro_grid().bdims, empty: b, cells: c.as_deref() });
    let integrator =
        Integrator::choose(opts.method, opts.si_stepping, shading.as_ref(), preint.as_deref(), iso.as_ref());
    let ctx = RayCtx { integrator, tf: &table, params, value_span: T::c(vmax - vmin), empty };
    let origin = vol.origin();
    let dims = vol.dims();
    let spacing = vol.spacing();
    let total = rays.count();
    // The vector front end (`vector/`) where it applies; it integrates in f64, so only when
    // that is the working precision (the table and parameters are then already f64's).
    let vector = if opts.simd && opts.method == Method::Split && shading.is_none() && crate::vector::available() {
        let tf64 = (&table as &dyn std::any::Any).downcast_ref::<TfTable<f64>>();
        let params64 = (&ctx.params as &dyn std::any::Any).downcast_ref::<RayParams<f64>>();
        match (tf64, params64, empty.and_then(|e| e.cells), crate::vector::voxels(data)) {
            (Some(tf), Some(params), Some(mask), Some(data)) => {
                Some(VectorSplit::new(mask, data, dims, origin, spacing, tf, params))
            }
            _ => None,
        }
    } else {
        None
    };
    let done = AtomicUsize::new(0);
    // Empty cells tested by their corners (no cell mask), summed per tile.
    let unmasked = AtomicU64::new(0);
    let one = |i: usize| {
        let (o_w, d_w) = rays.ray(i);
        let (o, d, dw) = grid_ray(origin, spacing, dims, o_w, d_w);
        store(trace(&ctx, &grid, o.map(T::c), d.map(T::c), dw.map(T::c)))
    };
    let finish = |n_rays: usize| {
        let n = done.fetch_add(n_rays, Ordering::Relaxed) + n_rays;
        if let Some(p) = ctrl.progress {
            p(n, total);
        }
    };
    let cancelled = || ctrl.cancel.is_some_and(|c| c.load(Ordering::Relaxed));
    // Runs a tile's or chunk's rays, counting the empty cells they test without a mask.
    let counted = |work: &mut dyn FnMut()| {
        let before = unmasked_empty_cells();
        work();
        unmasked.fetch_add(unmasked_empty_cells() - before, Ordering::Relaxed);
    };
    // Each ray's result depends on that ray alone, so any thread count and any order give the
    // same image.
    const TILE: usize = 16;
    const _: () = assert!(TILE * TILE <= GROUP);
    // Bands enough to keep every thread busy (a short, wide image goes by chunks instead).
    let bands_pay = |w: usize| w > 0 && total / (TILE * w) >= 4 * rayon::current_num_threads();
    let result = if let Some(w) = rays.image_width().filter(|&w| bands_pay(w)) {
        // An image goes by bands of TILE rows, each band tile by tile: neighbouring rays meet
        // the same cells, and a tile's rows follow each other while those cells' corners are
        // still in cache (scanline order left them behind a whole image row earlier). The
        // threads take a band's tiles four at a time, each such run its own task: with whole
        // bands as tasks one of two threads waited 1 ms for the other in the median 512² render
        // and up to 6 ms (of 55) in some (a band through the middle of the volume costs several
        // times one through its edge); with runs, 0.4 ms and at most 0.8 ms
        // (docs/performance/history.md, eleventh round).
        const SPAN: usize = 4 * TILE;
        let runs = w.div_ceil(SPAN);
        let mut tasks: Vec<(usize, usize, Vec<&mut [O]>)> = Vec::with_capacity(runs * total.div_ceil(TILE * w));
        for (band, rows) in out.chunks_mut(TILE * w).enumerate() {
            let mut parts: Vec<Vec<&mut [O]>> = (0..runs).map(|_| Vec::with_capacity(TILE)).collect();
            for row in rows.chunks_mut(w) {
                for (part, piece) in parts.iter_mut().zip(row.chunks_mut(SPAN)) {
                    part.push(piece);
                }
            }
            tasks.extend(parts.into_iter().enumerate().map(|(run, rows)| (band, run * SPAN, rows)));
        }
        tasks.into_par_iter().with_max_len(1).try_for_each(|(band, x_start, mut rows)| {
            let n_rows = rows.len();
            let x_end = (x_start + SPAN).min(w);
            // The vector path's world rays and results, reused by the run's tiles.
            let mut world = Vec::with_capacity(GROUP);
            let mut res = [[0f64; 4]; GROUP];
            for x0 in (x_start..x_end).step_by(TILE) {
                // Cancellation and progress per tile (≤ 256 rays), as for ray lists.
                if cancelled() {
                    return Err(Error::Cancelled);
                }
                let x1 = (x0 + TILE).min(x_end);
                counted(&mut || match &vector {
                    Some(v) => {
                        world.clear();
                        rays.tile(band * TILE, band * TILE + n_rows, x0, x1, &mut world);
                        v.trace(&world, &mut res);
                        let mut k = 0;
                        for row in rows.iter_mut() {
                            for slot in &mut row[x0 - x_start..x1 - x_start] {
                                *slot = store(res[k].map(T::c));
                                k += 1;
                            }
                        }
                    }
                    None => {
                        for (r, row) in rows.iter_mut().enumerate() {
                            for (x, slot) in (x0..x1).zip(&mut row[x0 - x_start..x1 - x_start]) {
                                *slot = one((band * TILE + r) * w + x);
                            }
                        }
                    }
                });
                finish(n_rows * (x1 - x0));
            }
            Ok(())
        })
    } else {
        // Chunks of 256 rays: small enough to balance, large enough for negligible overhead.
        const CHUNK: usize = 256;
        const _: () = assert!(CHUNK <= GROUP);
        out.par_chunks_mut(CHUNK).enumerate().try_for_each(|(ci, chunk)| {
            if cancelled() {
                return Err(Error::Cancelled);
            }
            counted(&mut || match &vector {
                Some(v) => {
                    let mut world = [([0.0; 3], [0.0; 3]); GROUP];
                    for (j, w) in world.iter_mut().enumerate().take(chunk.len()) {
                        *w = rays.ray(ci * CHUNK + j);
                    }
                    let mut res = [[0f64; 4]; GROUP];
                    v.trace(&world[..chunk.len()], &mut res);
                    for (slot, r) in chunk.iter_mut().zip(&res) {
                        *slot = store(r.map(T::c));
                    }
                }
                None => {
                    for (j, slot) in chunk.iter_mut().enumerate() {
                        *slot = one(ci * CHUNK + j);
                    }
                }
            });
            finish(chunk.len());
            Ok(())
        })
    };
    if let Some((_, None, key)) = masks {
        vol.owe_cell_mask(key, unmasked.into_inner());
    }
    result
}

fn dispatch<O: Send + Copy + Default>(
    vol: &Volume,
    tf: &TransferFunction,
    opts: &RenderOptions,
    rays: &dyn Rays,
    ctrl: &RenderControl<'_>,
    out: &mut [O],
    store32: impl Fn([f32; 4]) -> O + Sync,
    store64: impl Fn([f64; 4]) -> O + Sync,
) -> Result<()> {
    opts.validate()?;
    let f64_path = opts.method == Method::Reference || opts.precision == Precision::F64;
    macro_rules! go {
        ($buf:expr) => {
            if f64_path {
                run_rays::<f64, _, O>(vol, $buf.voxels(), tf, opts, rays, ctrl, out, &store64)
            } else {
                run_rays::<f32, _, O>(vol, $buf.voxels(), tf, opts, rays, ctrl, out, &store32)
            }
        };
    }
    // Everything parallel (the macro grid on first use, the cell mask, the rays) runs in the
    // requested number of threads.
    with_pool(opts.threads, || match vol.data() {
        VolumeData::U8(b) => go!(b),
        VolumeData::U16(b) => go!(b),
        VolumeData::I16(b) => go!(b),
        VolumeData::F32(b) => go!(b),
        VolumeData::F64(b) => go!(b),
    })?
}

/// Renders `vol` through `cam`: float32 premultiplied linear RGBA, `height × width × 4`.
pub fn render(
    vol: &Volume,
    tf: &TransferFunction,
    cam: &Camera,
    opts: &RenderOptions,
    ctrl: &RenderControl<'_>,
) -> Result<Image> {
    let n = cam.width() * cam.height();
    let mut px = vec![[0f32; 4]; n];
    #[allow(clippy::cast_possible_truncation)]
    dispatch(vol, tf, opts, &CameraRays(cam), ctrl, &mut px, |c| c, |c| c.map(|x| x as f32))?;
    Ok(Image { width: cam.width(), height: cam.height(), data: px.into_iter().flatten().collect() })
}

/// Integrates arbitrary world-space rays (`t ≥ 0` from each origin; directions need not be
/// unit length). Returns premultiplied RGBA per ray in f64.
pub fn integrate_rays(
    vol: &Volume,
    tf: &TransferFunction,
    origins: &[[f64; 3]],
    directions: &[[f64; 3]],
    opts: &RenderOptions,
    ctrl: &RenderControl<'_>,
) -> Result<Vec<[f64; 4]>> {
    check_rays(origins, directions)?;
    let mut out = vec![[0f64; 4]; origins.len()];
    dispatch(vol, tf, opts, &ListRays(origins, directions), ctrl, &mut out, |c| c.map(f64::from), |c| c)?;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn repeated_renders_build_the_cell_mask_once_it_pays() {
        // Few rays through a volume: one render does not build the mask, but renders with the
        // same test that together have tested half as many empty cells by their corners as the
        // volume has cells do; a render with another TF starts its own count. The image stays
        // the same bit for bit throughout.
        let vol = crate::marschner_lobb(32, 6.0, 0.25).unwrap();
        let peaks = |c: f64| TransferFunction::peaks(&[c, c + 0.3], 0.002, &[1000.0], &[[1.0, 0.5, 0.2]]).unwrap();
        let (tf, other) = (peaks(0.25), peaks(0.3));
        let cam = Camera::orbit(vol.bounds(), 30.0, 25.0, None, 45.0, 24, 24).unwrap();
        let (opts, ctrl) = (RenderOptions::default(), RenderControl::default());
        let first = render(&vol, &tf, &cam, &opts, &ctrl).unwrap();
        assert!(first.data.iter().any(|&x| x > 0.02), "empty image");
        assert!(!vol.has_cell_mask(), "a single small render built the mask");
        let same = |img: &Image| first.data.iter().zip(&img.data).all(|(a, b)| a.to_bits() == b.to_bits());
        // Another TF in between restarts the count: alternating never builds a mask here (the
        // same TF in a row builds it within 20 renders, below).
        for i in 0..20 {
            render(&vol, &other, &cam, &opts, &ctrl).unwrap();
            assert!(same(&render(&vol, &tf, &cam, &opts, &ctrl).unwrap()), "alternating render {i} differs");
            assert!(!vol.has_cell_mask(), "alternating TFs built a mask after {} renders", 2 * i + 3);
        }
        // The same TF in a row accumulates until the mask is built.
        let mut renders = 0;
        while !vol.has_cell_mask() {
            assert!(renders < 200, "no mask after {renders} renders");
            assert!(same(&render(&vol, &tf, &cam, &opts, &ctrl).unwrap()), "render {renders} differs");
            renders += 1;
        }
        assert!(renders > 1 && renders < 20, "the mask was built after {renders} renders");
        assert!(same(&render(&vol, &tf, &cam, &opts, &ctrl).unwrap()), "masked image differs");
    }
}
