//! The split for eight rays per instruction (AVX-512, AVX2 or NEON): the front end (the tile's rays
//! clipped and their walks started, the walk over the cell mask, and each non-empty cell's
//! cubic and range test) for a tile of rays at once, and the back end too.
//!
//! The walk over the cell mask runs in eight lanes on NEON, and on AVX-512 (one register a lane's
//! value) where little of the volume leaps and its mask fits the cache: every step advances all
//! eight, the mask bit of each lane's cell is gathered, and the cells it marks non-empty are queued
//! (stream compaction). On AVX2, where each value is a pair of registers and the walk's do not fit,
//! and on AVX-512 elsewhere, each ray is walked on its own as the scalar path walks it
//! (`front_end_rays`), which costs less per step and per leap, and its non-empty cells are queued
//! the same way ([`walk_in_lanes`]). A lane whose ray ends takes the next ray of the tile. Queued
//! cells are tested eight at a time: corners gathered, the cubic formed and its Bernstein range
//! taken as `cell_cubic` and `cubic_range` do, the same IEEE operations in the same order (no fused
//! multiply–add), so the cells that pass and their cubics are bit for bit those of the scalar
//! `cells`. Each piece then goes to its ray's scalar [`SplitRay`] (each ray's pieces come in ray
//! order, other rays' between them): images are bit-identical to the scalar path.
//!
//! The back end in lanes (`back_end`) takes each round's pieces grouped by ray, one ray per
//! lane, sixteen lanes in two sets per value that iterate together (one set's arithmetic
//! fills the other's waits: each lane's split points follow one another through divisions),
//! and integrates each lane's pieces in order as `SplitRay::feed` does, operation for
//! operation: the split points by Newton's safeguarded iteration under the root budget (each
//! lane iterating until its own stop), the segments' optical depth and opacity
//! (`real::thick_opacity` above ln 2/2, no libm), emission `c·α` where the colour is constant
//! on the interval, and on a colour ramp the by-parts integral's adaptive quadrature: its first
//! panel in lanes (nearly every segment's only one), a panel it would halve passed to the
//! scalar quadrature with its lane's numbers; compositing and early termination. A piece with
//! an extremum inside goes to the scalar `feed` (its lane's state passed over and back). A TF
//! with more than `MAX_POINTS` points, or colour ramps under Simpson's rule, keeps the scalar
//! back end. Rays are bit-identical to the scalar path (test binary `vector_back_end`).
//!
//! The walk goes in rounds: a ray stops once `ROUND` of its cells were queued, its pieces are
//! integrated, and only rays that have not terminated early walk on in the next round. A lane
//! whose cell's far bit is set (the cell mask holds it beside the cell's own, so the step's one
//! gather reads both) leaps out of the empty cube around it as the scalar walk does
//! (`CellWalk::skip_around`: the same crossing times, so the walk after the leap is the one
//! stepping through would have left).
//!
//! Written once: `front_end` and `back_end` are generic over the lane type of `lanes` (eight
//! f64 lanes, eight i64 lanes, masks as the bits of a `u8`), whose implementations are the
//! instruction sets: `x86::avx512` (one 512-bit register per value, `__mmask8` masks) and
//! `x86::avx2` (a pair of 256-bit registers per value; what AVX2 lacks, such as 64-bit
//! min/max, products and conversions or the compress, is built exactly from what it has), and
//! on aarch64 `arm::neon` (four 128-bit registers per value; gathers and compresses lane by
//! lane). `x86` and `arm` instantiate the kernels per set inside functions that enable its
//! features, and
//! [`path`] chooses at run time: the best set the processor has ([`VectorPath`]), or the
//! scalar path with `RenderOptions::simd` off. The scalar path stays the definition: the unit
//! tests here and the test binaries `vector` and `vector_back_end` compare every lane path the
//! processor runs with it, bit for bit.
//!
//! Taken only where it is exact: `split` without shading, f64 working precision, any voxel
//! type, with a cell mask, on a processor with AVX-512 F and DQ, with AVX2 or with NEON
//! (checked at run time); everything else takes the scalar path.

// The only module with `unsafe`: intrinsics behind a run-time feature check, and gathers whose
// indices are clamped into their slices first (see `front_end`).
#![allow(unsafe_code)]

use crate::accel::CellMask;
use crate::grid::Voxel;
use crate::integrate::{RayParams, Rgba, SplitRay};
use crate::tf::TfTable;
use crate::traversal::CellWalk;
use std::cell::RefCell;
use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};

/// Rays traced here so far (`render::vector_rays_traced`).
pub(crate) static TRACED: AtomicU64 = AtomicU64::new(0);
/// Lanes' leaps over empty space so far (`render::vector_leaps`).
pub(crate) static LEAPS: AtomicU64 = AtomicU64::new(0);
/// Pieces the back end's lanes integrated, pieces they passed to the scalar `feed` (an
/// extremum inside), segments thicker than ln 2/2, rays the lanes took up again in a later
/// round, segments of colour ramps whose emission the lanes' first quadrature panel gave, and
/// those whose panel was refined by the scalar quadrature (`render::vector_back_end_counts`).
pub(crate) static BACK_END: [AtomicU64; 6] = [const { AtomicU64::new(0) }; 6];

/// The path an unshaded f64 `split` render takes on the CPU: eight rays per instruction on
/// AVX-512 F+DQ, AVX2 or NEON (chosen at run time, the best the processor has), else one ray
/// at a time. Every path gives the same image, bit for bit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[non_exhaustive]
pub enum VectorPath {
    /// One ray at a time (`RenderOptions::simd` off, or no vector unit the lanes use).
    Scalar,
    /// Eight lanes in four 128-bit registers (aarch64).
    Neon,
    /// Eight lanes in pairs of 256-bit registers.
    Avx2,
    /// Eight lanes in 512-bit registers.
    Avx512,
}

impl VectorPath {
    /// `"scalar"`, `"neon"`, `"avx2"` or `"avx512"`.
    pub fn name(self) -> &'static str {
        match self {
            VectorPath::Scalar => "scalar",
            VectorPath::Neon => "neon",
            VectorPath::Avx2 => "avx2",
            VectorPath::Avx512 => "avx512",
        }
    }
}

impl std::fmt::Display for VectorPath {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

type Path = VectorPath;

/// The best path [`path`] may return (`render::limit_vector_path`), as `VectorPath as u8`.
static LIMIT: AtomicU8 = AtomicU8::new(u8::MAX);

/// The best lane path this processor runs.
fn detected() -> Path {
    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
    {
        arch::detect()
    }
    #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
    {
        Path::Scalar
    }
}

/// Whether this processor runs `p`.
fn runs(p: Path) -> bool {
    let best = detected();
    match p {
        Path::Scalar => true,
        Path::Avx2 => best == Path::Avx2 || best == Path::Avx512,
        _ => best == p,
    }
}

/// The path the vector front end takes here: the best this processor runs, at most the
/// limit set.
pub(crate) fn path() -> Path {
    let best = detected();
    match LIMIT.load(Ordering::Relaxed) {
        l if l >= best as u8 => best,
        l if l >= Path::Avx2 as u8 && runs(Path::Avx2) => Path::Avx2,
        _ => Path::Scalar,
    }
}

/// Sets the best path [`path`] may return (for tests and measurements: the AVX2 path on a
/// processor with AVX-512).
pub(crate) fn limit(best: Path) {
    LIMIT.store(best as u8, Ordering::Relaxed);
}

/// Whether this processor runs the vector front end.
pub(crate) fn available() -> bool {
    path() != Path::Scalar
}

/// The lane paths this processor runs (for tests: each is compared with the scalar path).
#[cfg(test)]
fn paths() -> Vec<Path> {
    [Path::Avx512, Path::Avx2, Path::Neon].into_iter().filter(|&p| runs(p)).collect()
}

/// The voxel types the vector path gathers.
#[derive(Debug, Clone, Copy)]
pub(crate) enum Voxels<'a> {
    U8(&'a [u8]),
    U16(&'a [u16]),
    I16(&'a [i16]),
    F32(&'a [f32]),
    F64(&'a [f64]),
}

impl Voxels<'_> {
    fn len(&self) -> usize {
        match self {
            Voxels::U8(d) => d.len(),
            Voxels::U16(d) => d.len(),
            Voxels::I16(d) => d.len(),
            Voxels::F32(d) => d.len(),
            Voxels::F64(d) => d.len(),
        }
    }
}

/// `data` as one of [`Voxels`], when `S` is one of its types.
pub(crate) fn voxels<S: Voxel>(data: &[S]) -> Option<Voxels<'_>> {
    use std::any::TypeId;
    let id = TypeId::of::<S>();
    let (ptr, len) = (data.as_ptr(), data.len());
    // SAFETY (each arm): S is the element type named (same TypeId), so the cast is the identity.
    unsafe {
        if id == TypeId::of::<u8>() {
            Some(Voxels::U8(std::slice::from_raw_parts(ptr.cast(), len)))
        } else if id == TypeId::of::<u16>() {
            Some(Voxels::U16(std::slice::from_raw_parts(ptr.cast(), len)))
        } else if id == TypeId::of::<i16>() {
            Some(Voxels::I16(std::slice::from_raw_parts(ptr.cast(), len)))
        } else if id == TypeId::of::<f32>() {
            Some(Voxels::F32(std::slice::from_raw_parts(ptr.cast(), len)))
        } else if id == TypeId::of::<f64>() {
            Some(Voxels::F64(std::slice::from_raw_parts(ptr.cast(), len)))
        } else {
            None
        }
    }
}

/// The cells rays integrate, struct of arrays: each one's ray (in the tile), cubic, length
/// and value range. The range test stores eight at a time (the passing lanes moved to the
/// front by a permute), the back end's lanes gather each field by index.
#[derive(Default)]
struct Pieces {
    ray: Vec<u32>,
    /// `cubic[0..4]`, `len`, `lo`, `hi`.
    f: [Vec<f64>; 7],
    /// Pieces held (the arrays are longer: a store writes eight).
    n: usize,
}

/// One piece: ray, cubic, length, value range.
type Piece = (u32, [f64; 4], f64, f64, f64);

impl Pieces {
    fn clear(&mut self) {
        self.n = 0;
    }

    /// Room for `more` pieces, and the overhang of a store of eight past the last.
    fn reserve(&mut self, more: usize) {
        let need = self.n + more + 8;
        if self.ray.len() < need {
            let len = need.max(2 * self.ray.len());
            self.ray.resize(len, 0);
            for f in &mut self.f {
                f.resize(len, 0.0);
            }
        }
    }

    #[inline(always)]
    fn get(&self, j: usize) -> Piece {
        assert!(j < self.n);
        let f = |k: usize| self.f[k][j];
        (self.ray[j], [f(0), f(1), f(2), f(3)], f(4), f(5), f(6))
    }
}

/// A tile's clipped rays, struct of arrays (the lanes gather from them).
#[derive(Default)]
struct TileRays {
    o: [Vec<f64>; 3],
    d: [Vec<f64>; 3],
    /// `recip(d)`.
    inv: [Vec<f64>; 3],
    t0: Vec<f64>,
    t1: Vec<f64>,
    /// Index of the ray in the caller's group.
    slot: Vec<usize>,
}

/// A clipped grid ray: origin, direction, reciprocal direction (`traversal::recip`), box
/// interval.
type WalkRay = ([f64; 3], [f64; 3], [f64; 3], f64, f64);

impl TileRays {
    fn clear(&mut self) {
        for v in self.o.iter_mut().chain(self.d.iter_mut()).chain(self.inv.iter_mut()) {
            v.clear();
        }
        self.t0.clear();
        self.t1.clear();
        self.slot.clear();
    }

    /// Appends a clipped ray: origin, direction, `recip(direction)`, box interval.
    fn push(&mut self, (o, d, inv, t0, t1): WalkRay) {
        for a in 0..3 {
            self.o[a].push(o[a]);
            self.d[a].push(d[a]);
            self.inv[a].push(inv[a]);
        }
        self.t0.push(t0);
        self.t1.push(t1);
    }
}

/// Cell tests waiting for a full batch, struct of arrays.
struct Queue {
    ray: Vec<i64>,
    cell: [Vec<i64>; 3],
    t0: Vec<f64>,
    t1: Vec<f64>,
    /// Each cell's cubic, between the range test's two passes.
    cubic: [Vec<f64>; 4],
    n: usize,
}

/// The most TF points the back end's lanes take: its tables, the points and the intervals
/// (one more), each fit two registers, read by permutes.
const MAX_POINTS: usize = 15;

/// Tests queue up to this many cells before a batch runs (plus room for one more step's 8).
const QUEUE: usize = 1024;

impl Queue {
    fn new() -> Self {
        let v = || vec![0; QUEUE + 16];
        let f = || vec![0.0; QUEUE + 16];
        Queue { ray: v(), cell: [v(), v(), v()], t0: f(), t1: f(), cubic: [f(), f(), f(), f()], n: 0 }
    }
}

/// One lane's walk as `CellWalk::new` and `with_strides` leave it.
#[derive(Clone, Copy, Default)]
struct Lane {
    o: [f64; 3],
    inv: [f64; 3],
    cell: [i64; 3],
    step: [i64; 3],
    t_next: [f64; 3],
    t_cur: f64,
    t_exit: f64,
    lin: i64,
    dlin: [i64; 3],
    ray: i64,
}

impl Lane {
    fn start(rays: &TileRays, i: usize, dims: [usize; 3], strides: [usize; 3]) -> Lane {
        let o = [rays.o[0][i], rays.o[1][i], rays.o[2][i]];
        let d = [rays.d[0][i], rays.d[1][i], rays.d[2][i]];
        let inv = [rays.inv[0][i], rays.inv[1][i], rays.inv[2][i]];
        Lane::of(&CellWalk::with_inv(o, d, inv, dims, rays.t0[i], rays.t1[i]).with_strides(strides), i as i64)
    }

    /// Ray `ray`'s walk `w` (not done) as a lane holds it.
    fn of(w: &CellWalk<f64>, ray: i64) -> Lane {
        let wide = |x: [isize; 3]| x.map(|c| c as i64);
        Lane {
            o: w.o,
            inv: w.inv,
            cell: wide(w.cell),
            step: wide(w.step),
            t_next: w.t_next,
            t_cur: w.t_cur,
            t_exit: w.t_exit,
            lin: w.lin as i64,
            dlin: wide(w.dlin),
            ray,
        }
    }

    /// The walk this lane holds, over a volume of `dims` vertices ([`Lane::of`] undone).
    fn walk(&self, dims: [usize; 3]) -> CellWalk<f64> {
        let narrow = |x: [i64; 3]| x.map(|c| c as isize);
        CellWalk::resume(
            self.o,
            self.inv,
            narrow(self.cell),
            narrow(self.step),
            self.t_next,
            self.t_cur,
            self.t_exit,
            self.lin as isize,
            narrow(self.dlin),
            dims,
        )
    }
}

/// Per-thread scratch: no allocation per tile once warm.
struct Scratch {
    rays: TileRays,
    queue: Queue,
    pieces: Pieces,
    /// Each ray's walk between rounds.
    lanes: Vec<Lane>,
    /// The rays the next round walks on, and those a round stopped before their exit.
    jobs: Vec<u32>,
    resumed: Vec<u32>,
    /// Each round's pieces grouped by ray, for the back end's lanes.
    order: Vec<u32>,
    groups: Vec<(u32, u32, u32)>,
    starts: Vec<u32>,
}

/// The most rays one call of [`VectorSplit::trace`] takes (a 16×16 tile, a chunk of 256).
pub(crate) const GROUP: usize = 256;

/// A round walks each ray until this many cells were queued for it (or it ends), then the
/// pieces are integrated: rays that terminated early are not walked further. 64 since the back
/// end runs in lanes (narrow peaks 4 % faster than 32, and 128 or 256 no faster than 64).
const ROUND: i64 = 64;

/// The TF as tables of 16 the back end's lanes read by index (`permutex2var`): its points,
/// and per interval `d0`, `σ0`, `dσ/dv`, `σ_max`, colour and colour slope; per point the
/// root budget's costs.
#[derive(Default)]
struct TfLanes {
    nd: usize,
    d: [f64; 16],
    d0: [f64; 16],
    s0: [f64; 16],
    ss: [f64; 16],
    smax: [f64; 16],
    col: [[f64; 16]; 3],
    slope: [[f64; 16]; 3],
    /// The largest colour slope's magnitude (as `integrate::segment` takes it).
    slope_max: [f64; 16],
    inv_cost: [f64; 16],
    rho_max: [f64; 16],
}

impl TfLanes {
    /// `tf`'s tables (at most [`MAX_POINTS`] points).
    fn new(tf: &TfTable<f64>) -> Self {
        assert!(tf.d.len() <= MAX_POINTS && tf.intervals.len() == tf.d.len() + 1);
        let mut t = TfLanes { nd: tf.d.len(), ..TfLanes::default() };
        t.d[..tf.d.len()].copy_from_slice(&tf.d);
        for (j, iv) in tf.intervals.iter().enumerate() {
            t.d0[j] = iv.d0;
            t.s0[j] = iv.sigma0;
            t.ss[j] = iv.sigma_slope;
            t.smax[j] = iv.sigma_max;
            for c in 0..3 {
                t.col[c][j] = iv.color0[c];
                t.slope[c][j] = iv.color_slope[c];
            }
            let sc = iv.color_slope;
            t.slope_max[j] = sc[0].abs().max(sc[1].abs()).max(sc[2].abs());
        }
        let n = tf.root_inv_cost.len().min(16);
        t.inv_cost[..n].copy_from_slice(&tf.root_inv_cost[..n]);
        let n = tf.root_rho_max.len().min(16);
        t.rho_max[..n].copy_from_slice(&tf.root_rho_max[..n]);
        t
    }
}

thread_local! {
    static SCRATCH: RefCell<Option<Scratch>> = const { RefCell::new(None) };
}

/// What the vector path needs from a render.
pub(crate) struct VectorSplit<'a> {
    pub(crate) mask: &'a CellMask,
    pub(crate) data: Voxels<'a>,
    pub(crate) dims: [usize; 3],
    /// The volume's origin and spacing (world rays to grid rays).
    origin: [f64; 3],
    spacing: [f64; 3],
    pub(crate) tf: &'a TfTable<f64>,
    pub(crate) params: &'a RayParams<f64>,
    /// The TF's tables for the back end's lanes, when it runs there.
    tables: Option<TfLanes>,
    /// The lanes' instruction set (never `Scalar`), chosen once per render.
    path: Path,
    /// Whether the walk runs in lanes (`front_end::front_end`) or ray by ray
    /// (`front_end::front_end_rays`): [`walk_in_lanes`].
    pub(crate) walk_in_lanes: bool,
}

/// [`walk_in_lanes`] as set by `render::force_lane_walk`: 0 the path's own choice, 1 in
/// lanes, 2 ray by ray.
static LANE_WALK: AtomicU8 = AtomicU8::new(0);

/// Sets how the walk runs from now on (`None`: as [`walk_in_lanes`] chooses per path).
pub(crate) fn force_lane_walk(lanes: Option<bool>) {
    LANE_WALK.store(lanes.map_or(0, |l| if l { 1 } else { 2 }), Ordering::Relaxed);
}

/// Whether the walk over the cell mask runs in lanes on `path` through a volume whose mask has
/// `far_share` of its cells far from any non-empty one and takes `mask_bytes`. On AVX2 each
/// value of a lane walk is a pair of registers, the walk's 23 values a lane do not fit the 16
/// registers, and one ray's walk (`SkippingWalk`'s steps and leaps) costs less per step: ray by
/// ray there. On AVX-512 (one register a value) the lanes step faster, but a leap serves only
/// the lanes that take it while the others wait, and eight lanes' mask words lie apart where
/// one ray's follow each other: ray by ray where much of the volume leaps (the CT head, 52 % of
/// its cells far: 16 % faster) or the mask outgrows the cache (Marschner–Lobb 384³ and 512³,
/// masks of 14 and 33 MB: 15 % and 30 %), in lanes otherwise (Colin27 MRI, 27 %: 5 % faster
/// in lanes; Marschner–Lobb 128³'s narrow peaks, 21 %: 13 %), docs/bench/real-data-speed.md,
/// sixth round. NEON keeps the lanes (not measured on ARM hardware).
fn walk_in_lanes(path: Path, far_share: f64, mask_bytes: usize) -> bool {
    match LANE_WALK.load(Ordering::Relaxed) {
        1 => true,
        2 => false,
        _ => match path {
            Path::Avx2 => false,
            Path::Avx512 => far_share < RAYS_FAR_SHARE && mask_bytes < RAYS_MASK_BYTES,
            _ => true,
        },
    }
}

/// The share of far cells from which the AVX-512 path walks ray by ray ([`walk_in_lanes`]):
/// between the MRI's (0.27) and the CT head's (0.52), above the automatic TF's CT head (0.34),
/// where both walks take the same time.
const RAYS_FAR_SHARE: f64 = 0.42;

/// The size of cell mask from which the AVX-512 path walks ray by ray ([`walk_in_lanes`]):
/// between Marschner–Lobb 256³'s (4 MB, both walks the same) and 384³'s (14 MB).
const RAYS_MASK_BYTES: usize = 8 << 20;

/// Whether the back end runs in lanes (`back_end`): emission by parts, either a TF whose
/// colour is constant on every interval that absorbs (no segment needs quadrature) or the
/// adaptive quadrature (whose first panel the lanes take), with few points (the lanes count
/// them one by one, its tables fit two registers each), and no steps.
fn lanes_back_end(tf: &TfTable<f64>, params: &RayParams<f64>) -> bool {
    params.emission == crate::integrate::Emission::ByParts
        && tf.d.len() <= MAX_POINTS
        && tf.root_inv_cost.len() == tf.d.len()
        && tf.root_rho_max.len() == tf.d.len()
        && (params.quadrature == crate::integrate::Quadrature::Adaptive
            || tf.intervals.iter().all(|iv| iv.sigma_max == 0.0 || iv.color_slope == [0.0; 3]))
        // A step's two crossings share one root (`for_each_crossing`); the lanes find each.
        && tf.d.windows(2).all(|w| w[0] < w[1])
}

impl<'a> VectorSplit<'a> {
    /// Integrates a group of world rays (origin, direction), writing each one's premultiplied
    /// RGBA to `out` (same order).
    pub(crate) fn trace(&self, rays: &[([f64; 3], [f64; 3])], out: &mut [Rgba<f64>]) {
        // The intrinsics below rely on it (a cached feature test, once per group).
        assert!(self.path != Path::Scalar && runs(self.path), "no {} here", self.path);
        assert!(rays.len() <= GROUP && out.len() >= rays.len(), "a group of {} rays", rays.len());
        SCRATCH.with(|s| {
            let mut s = s.borrow_mut();
            let s = s.get_or_insert_with(|| Scratch {
                rays: TileRays::default(),
                queue: Queue::new(),
                pieces: Pieces::default(),
                lanes: Vec::new(),
                jobs: Vec::new(),
                resumed: Vec::new(),
                order: Vec::new(),
                groups: Vec::new(),
                starts: Vec::new(),
            });
            let tr = &mut s.rays;
            tr.clear();
            for o in out.iter_mut().take(rays.len()) {
                *o = [0.0; 4];
            }
            #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
            // SAFETY: the processor runs `self.path` (asserted above).
            unsafe {
                arch::walk_rays(self.path, self.origin, self.spacing, self.dims, rays, tr);
            }
            let n = tr.slot.len();
            if n == 0 {
                return;
            }
            TRACED.fetch_add(n as u64, Ordering::Relaxed);
            let strides = self.mask.strides();
            s.lanes.clear();
            #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
            // SAFETY: the processor runs `self.path` (asserted above).
            unsafe {
                arch::start_lanes(self.path, &s.rays, self.dims, strides, &mut s.lanes);
            }
            // One allocation per group (it borrows the TF, so it cannot live in the scratch); a
            // `GROUP`-long array on the stack instead measured 2–3 % slower.
            let mut integ: Vec<SplitRay<'_, f64>> =
                (0..n).map(|i| SplitRay::new(self.tf, self.params, s.rays.t1[i] - s.rays.t0[i])).collect();
            s.jobs.clear();
            s.jobs.extend(0..n as u32);
            let lanes = self.tables.is_some();
            while !s.jobs.is_empty() {
                s.pieces.clear();
                s.resumed.clear();
                self.front_end(&s.rays, &s.jobs, &mut s.lanes, &mut s.queue, &mut s.pieces, &mut s.resumed, ROUND);
                if lanes {
                    // Each ray's pieces together, in ray order (a counting sort), for its lane.
                    s.starts.clear();
                    s.starts.resize(n + 1, 0);
                    let rays = &s.pieces.ray[..s.pieces.n];
                    for &r in rays {
                        s.starts[r as usize + 1] += 1;
                    }
                    for r in 0..n {
                        s.starts[r + 1] += s.starts[r];
                    }
                    s.groups.clear();
                    for r in 0..n {
                        if s.starts[r + 1] > s.starts[r] {
                            s.groups.push((r as u32, s.starts[r], s.starts[r + 1]));
                        }
                    }
                    s.order.clear();
                    s.order.resize(rays.len(), 0);
                    for (j, &r) in rays.iter().enumerate() {
                        let at = &mut s.starts[r as usize];
                        s.order[*at as usize] = j as u32;
                        *at += 1;
                    }
                    #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
                    // SAFETY: the processor runs `self.path` (asserted above).
                    unsafe {
                        if let Some(tables) = &self.tables {
                            arch::back_end(self.path, self, tables, &s.pieces, &s.order, &s.groups, &mut integ);
                        }
                    }
                } else {
                    // Each piece to its ray's integrator as it comes: the pieces hold each ray's
                    // in ray order (other rays' between them), and a ray's integral depends on
                    // its own alone, so no grouping by ray is needed.
                    for j in 0..s.pieces.n {
                        let (r, cubic, len, lo, hi) = s.pieces.get(j);
                        integ[r as usize].feed(self.tf, self.params, std::iter::once((cubic, len, lo, hi)));
                    }
                }
                s.jobs.clear();
                s.jobs.extend(s.resumed.iter().filter(|&&j| !integ[j as usize].done));
                if lanes {
                    BACK_END[3].fetch_add(s.jobs.len() as u64, Ordering::Relaxed);
                }
            }
            for (i, r) in integ.iter().enumerate().take(n) {
                out[s.rays.slot[i]] = r.rgba();
            }
        });
    }

    /// The vector path for a render; the back end too runs in lanes when [`lanes_back_end`]
    /// holds (its tables built here, once per render).
    pub(crate) fn new(
        mask: &'a CellMask,
        data: Voxels<'a>,
        dims: [usize; 3],
        origin: [f64; 3],
        spacing: [f64; 3],
        tf: &'a TfTable<f64>,
        params: &'a RayParams<f64>,
    ) -> Self {
        let tables = (cfg!(any(target_arch = "x86_64", target_arch = "aarch64")) && lanes_back_end(tf, params))
            .then(|| TfLanes::new(tf));
        let path = path();
        VectorSplit {
            mask,
            data,
            dims,
            origin,
            spacing,
            tf,
            params,
            tables,
            path,
            walk_in_lanes: walk_in_lanes(path, mask.far_share(), std::mem::size_of_val(&mask.bits[..])),
        }
    }

    /// The non-empty cells of the rays `jobs` (indices into `rays`, walks in `lanes`) that pass
    /// the range test, with their cubics, appended to `pieces` (each ray's in ray order, rays
    /// interleaved); rays stopped after `round` cells (`ROUND`; tests take fewer) go to
    /// `resumed`, their walks kept.
    #[allow(clippy::too_many_arguments)]
    fn front_end(
        &self,
        rays: &TileRays,
        jobs: &[u32],
        lanes: &mut [Lane],
        queue: &mut Queue,
        pieces: &mut Pieces,
        resumed: &mut Vec<u32>,
        round: i64,
    ) {
        assert!(round >= 1);
        assert!(self.path != Path::Scalar && runs(self.path), "no {} here", self.path);
        let [nx, ny, nz] = self.dims;
        assert!(nx >= 2 && ny >= 2 && nz >= 2 && self.data.len() == nx * ny * nz);
        assert!(u32::try_from(rays.t0.len()).is_ok());
        #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
        // SAFETY: the processor runs `self.path` (asserted above).
        unsafe {
            arch::front_end(self.path, self, rays, jobs, lanes, queue, pieces, resumed, round);
        }
    }
}

#[cfg(target_arch = "aarch64")]
mod arm;
#[cfg(target_arch = "aarch64")]
use arm as arch;
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
mod back_end;
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
mod front_end;
#[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
mod lanes;
#[cfg(target_arch = "x86_64")]
mod x86;
#[cfg(target_arch = "x86_64")]
use x86 as arch;

#[cfg(test)]
mod tests;
