//! The split for eight rays per instruction (AVX-512): the front end (the tile's rays clipped
//! and their walks started, the walk over the cell mask, and each non-empty cell's cubic and
//! range test) for a tile of rays at once, and, for TFs whose colour is constant where they
//! absorb, the back end too.
//!
//! One ray's scalar walk is bound by its instructions and their branches (docs/performance/history.md),
//! so this one runs eight walks in the lanes of 512-bit registers: every step advances all
//! eight, the mask bit of each lane's cell is gathered, and the cells it marks non-empty are
//! queued (stream compaction) and tested eight at a time: corners gathered, the cubic formed
//! and its Bernstein range taken as `cell_cubic` and `cubic_range` do, the same IEEE
//! operations in the same order (no fused multiply–add), so the cells that pass and their
//! cubics are bit for bit those of the scalar `cells`. A lane whose ray ends takes the next ray
//! of the tile. Each piece then goes to its ray's scalar [`SplitRay`] (each ray's pieces come
//! in ray order, other rays' between them): images are bit-identical to the scalar path.
//!
//! The back end in lanes (`x86::back_end`) takes each round's pieces grouped by ray, one ray
//! per lane, sixteen lanes in two registers per value that iterate together (one set's
//! arithmetic fills the other's waits: each lane's split points follow one another through
//! divisions), and integrates each lane's pieces in order as `SplitRay::feed` does, operation
//! for operation: the split points by Newton's safeguarded iteration under the root budget
//! (each lane iterating until its own stop), the segments' optical depth and opacity
//! (`real::thick_opacity` above ln 2/2, no libm), emission `c·α` (the colour is constant on
//! the interval, so no quadrature), compositing and early termination. A piece with an
//! extremum inside goes to the scalar `feed` (its lane's state passed over and back). A TF
//! with colour ramps where it absorbs, or more than `MAX_POINTS` points, keeps the scalar back
//! end. Rays are bit-identical to the scalar path (test binary `vector_back_end`).
//!
//! The walk goes in rounds: a ray stops once `ROUND` of its cells were queued, its pieces are
//! integrated, and only rays that have not terminated early walk on in the next round. Unlike
//! the scalar walk it does not leap over empty regions (eight lanes stepping every cell cost
//! less than the leaps' bookkeeping would).
//!
//! Taken only where it is exact: `split` without shading, f64 working precision, any voxel
//! type, with a cell mask, on a processor with AVX-512 F and DQ (checked at run time);
//! everything else takes the scalar path.

// The only module with `unsafe`: intrinsics behind a run-time feature check, and gathers whose
// indices are clamped into their slices first (see `front_end`).
#![allow(unsafe_code)]

use crate::accel::CellMask;
use crate::integrate::{RayParams, Rgba, SplitRay};
use crate::tf::TfTable;
use crate::traversal::CellWalk;
use crate::volume::Voxel;
use std::cell::RefCell;
use std::sync::atomic::{AtomicU64, Ordering};

/// Rays traced here so far (`render::vector_rays_traced`).
pub(crate) static TRACED: AtomicU64 = AtomicU64::new(0);
/// Pieces the back end's lanes integrated, pieces they passed to the scalar `feed` (an
/// extremum inside), segments thicker than ln 2/2, and rays the lanes took up again in a later
/// round (`render::vector_back_end_counts`).
pub(crate) static BACK_END: [AtomicU64; 4] = [const { AtomicU64::new(0) }; 4];

/// Whether this processor runs the vector front end.
pub(crate) fn available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512dq")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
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
        let w = CellWalk::with_inv(o, d, inv, dims, rays.t0[i], rays.t1[i]).with_strides(strides);
        Lane {
            o: w.o,
            inv: w.inv,
            cell: w.cell.map(|c| c as i64),
            step: w.step.map(|c| c as i64),
            t_next: w.t_next,
            t_cur: w.t_cur,
            t_exit: w.t_exit,
            lin: w.lin as i64,
            dlin: w.dlin.map(|c| c as i64),
            ray: i as i64,
        }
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
}

/// Whether the back end runs in lanes (`x86::back_end`): emission by parts, and a TF whose
/// colour is constant on every interval that absorbs (no segment needs quadrature), with few
/// points (the lanes count them one by one, its tables fit two registers each), and no steps.
fn lanes_back_end(tf: &TfTable<f64>, params: &RayParams<f64>) -> bool {
    params.emission == crate::integrate::Emission::ByParts
        && tf.d.len() <= MAX_POINTS
        && tf.root_inv_cost.len() == tf.d.len()
        && tf.root_rho_max.len() == tf.d.len()
        && tf.intervals.iter().all(|iv| iv.sigma_max == 0.0 || iv.color_slope == [0.0; 3])
        // A step's two crossings share one root (`for_each_crossing`); the lanes find each.
        && tf.d.windows(2).all(|w| w[0] < w[1])
}

impl<'a> VectorSplit<'a> {
    /// Integrates a group of world rays (origin, direction), writing each one's premultiplied
    /// RGBA to `out` (same order).
    pub(crate) fn trace(&self, rays: &[([f64; 3], [f64; 3])], out: &mut [Rgba<f64>]) {
        // The intrinsics below rely on it (a cached feature test, once per group).
        assert!(available(), "the vector path needs AVX-512 F and DQ");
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
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the processor has AVX-512 F and DQ (asserted above).
            unsafe {
                x86::walk_rays(self.origin, self.spacing, self.dims, rays, tr);
            }
            let n = tr.slot.len();
            if n == 0 {
                return;
            }
            TRACED.fetch_add(n as u64, Ordering::Relaxed);
            let strides = self.mask.strides();
            s.lanes.clear();
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the processor has AVX-512 F and DQ (asserted above).
            unsafe {
                x86::start_lanes(&s.rays, self.dims, strides, &mut s.lanes);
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
                    #[cfg(target_arch = "x86_64")]
                    // SAFETY: the processor has AVX-512 F and DQ (`front_end` asserted it).
                    unsafe {
                        if let Some(tables) = &self.tables {
                            x86::back_end::<{ x86::LANE_SETS }>(
                                self, tables, &s.pieces, &s.order, &s.groups, &mut integ,
                            );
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
        let tables = (cfg!(target_arch = "x86_64") && lanes_back_end(tf, params)).then(|| TfLanes::new(tf));
        VectorSplit { mask, data, dims, origin, spacing, tf, params, tables }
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
        assert!(available(), "the vector front end needs AVX-512 F and DQ");
        let [nx, ny, nz] = self.dims;
        assert!(nx >= 2 && ny >= 2 && nz >= 2 && self.data.len() == nx * ny * nz);
        assert!(u32::try_from(rays.t0.len()).is_ok());
        #[cfg(target_arch = "x86_64")]
        // SAFETY: the processor has AVX-512 F and DQ (asserted above).
        unsafe {
            x86::front_end(self, rays, jobs, lanes, queue, pieces, resumed, round);
        }
    }
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Lane, Pieces, Queue, TfLanes, TileRays, VectorSplit, Voxels, QUEUE};
    use crate::integrate::SplitRay;
    use std::arch::x86_64::*;

    /// `fmin(a, b)` of real.rs (`b < a ? b : a`) is `vminpd(b, a)`; likewise `fmax`. Macros,
    /// not functions: a function without the target features would not inline the intrinsic.
    macro_rules! fmin {
        ($a:expr, $b:expr) => {
            _mm512_min_pd($b, $a)
        };
    }
    macro_rules! fmax {
        ($a:expr, $b:expr) => {
            _mm512_max_pd($b, $a)
        };
    }

    /// Walks every ray of `rays` eight at a time; see the module's documentation.
    ///
    /// # Safety
    /// The processor must have AVX-512 F and DQ. Memory: every gather index is clamped into
    /// its slice (mask words, voxels, rays), and queue stores stay within its `QUEUE + 16`.
    #[target_feature(enable = "avx2,avx512f,avx512dq")]
    pub(super) unsafe fn front_end(
        v: &VectorSplit<'_>,
        rays: &TileRays,
        jobs: &[u32],
        saved: &mut [Lane],
        q: &mut Queue,
        pieces: &mut Pieces,
        resumed: &mut Vec<u32>,
        round: i64,
    ) {
        let n = jobs.len();
        let round = _mm512_set1_epi64(round);
        let bits = v.mask.bits.as_ptr().cast::<i64>();
        let max_pos = _mm512_set1_epi64((v.mask.bits.len() * 64 - 1) as i64);
        let zero_i = _mm512_setzero_si512();
        let one_i = _mm512_set1_epi64(1);
        let c63 = _mm512_set1_epi64(63);
        let lane_ids = _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0);
        let zd = _mm512_setzero_pd();
        let (mut o, mut inv, mut t_next) = ([zd; 3], [zd; 3], [zd; 3]);
        // A cell index past the box on axis a is -1 or `last_cell[a] + 1`: as unsigned, both are
        // above `last_cell[a]`.
        let last_cell = v.dims.map(|n| _mm512_set1_epi64(n as i64 - 2));
        let (mut step, mut dlin, mut cell) = ([zero_i; 3], [zero_i; 3], [zero_i; 3]);
        let (mut t_cur, mut t_exit) = (zd, zd);
        let (mut lin, mut ray, mut queued) = (zero_i, zero_i, zero_i);
        // Lane `l` takes `w` (one masked broadcast per field: the other lanes stay in registers).
        macro_rules! load_lane {
            ($l:expr, $w:expr) => {{
                let (k, w): (u8, &Lane) = (1 << $l, $w);
                let pd = |v: __m512d, x: f64| _mm512_mask_mov_pd(v, k, _mm512_set1_pd(x));
                let ep = |v: __m512i, x: i64| _mm512_mask_mov_epi64(v, k, _mm512_set1_epi64(x));
                for a in 0..3 {
                    o[a] = pd(o[a], w.o[a]);
                    inv[a] = pd(inv[a], w.inv[a]);
                    t_next[a] = pd(t_next[a], w.t_next[a]);
                    step[a] = ep(step[a], w.step[a]);
                    dlin[a] = ep(dlin[a], w.dlin[a]);
                    cell[a] = ep(cell[a], w.cell[a]);
                }
                t_cur = pd(t_cur, w.t_cur);
                t_exit = pd(t_exit, w.t_exit);
                lin = ep(lin, w.lin);
                ray = ep(ray, w.ray);
                queued = ep(queued, 0);
            }};
        }
        // Lane `l`'s walk, out of the registers.
        macro_rules! lane_of {
            ($l:expr) => {{
                let l = $l;
                let pd = |v: __m512d| {
                    let mut f = [0f64; 8];
                    _mm512_storeu_pd(f.as_mut_ptr(), v);
                    f[l]
                };
                let ep = |v: __m512i| {
                    let mut i = [0i64; 8];
                    _mm512_storeu_epi64(i.as_mut_ptr(), v);
                    i[l]
                };
                Lane {
                    o: o.map(pd),
                    inv: inv.map(pd),
                    cell: cell.map(ep),
                    step: step.map(ep),
                    t_next: t_next.map(pd),
                    t_cur: pd(t_cur),
                    t_exit: pd(t_exit),
                    lin: ep(lin),
                    dlin: dlin.map(ep),
                    ray: ep(ray),
                }
            }};
        }
        let mut active: u8 = 0;
        let mut next = 0usize;
        q.n = 0;
        while active != 0xff && next < n {
            let l = (!active).trailing_zeros() as usize;
            load_lane!(l, &saved[jobs[next] as usize]);
            active |= 1 << l;
            next += 1;
        }
        while active != 0 {
            // The walk's loop holds no call, so its state stays in registers (with `test_cells`
            // called inside it, the walk stored a third of its registers to the stack every
            // step); a full queue is tested between stretches of steps.
            while active != 0 && q.n < QUEUE {
                // As `CellWalk::next`: the next crossing; at or past the exit the last segment.
                let tn = fmin!(fmin!(t_next[0], t_next[1]), t_next[2]);
                let last = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(tn, t_exit) & active;
                let moving = active & !last;
                let mut hit = [0u8; 3];
                let mut moved = cell;
                let mut leave = 0u8;
                for a in 0..3 {
                    hit[a] = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(t_next[a], tn) & moving;
                    moved[a] = _mm512_mask_add_epi64(cell[a], hit[a], cell[a], step[a]);
                    leave |= hit[a] & _mm512_cmpgt_epu64_mask(moved[a], last_cell[a]);
                }
                let ends = last | leave;
                // `last_segment`: the segment ends at max(t_exit, t_cur).
                let t1 = _mm512_mask_mov_pd(tn, ends, fmax!(t_exit, t_cur));
                // The mask bit of each lane's cell (set: empty).
                let pos = _mm512_min_epi64(_mm512_max_epi64(lin, zero_i), max_pos);
                let word = _mm512_mask_i64gather_epi64::<8>(zero_i, active, _mm512_srli_epi64::<6>(pos), bits);
                let empty = _mm512_test_epi64_mask(_mm512_srlv_epi64(word, _mm512_and_si512(pos, c63)), one_i);
                // `cells` drops zero-length pieces.
                let long = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(_mm512_sub_pd(t1, t_cur), _mm512_setzero_pd());
                let take = active & !empty & long;
                if take != 0 {
                    let k = q.n;
                    // The taken lanes' indices, compressed once; each field is then permuted by
                    // them (one instruction each, where a compress is two).
                    let idx = _mm512_maskz_compress_epi64(take, lane_ids);
                    let pick = |x: __m512i| _mm512_permutexvar_epi64(idx, x);
                    let pick_pd = |x: __m512d| _mm512_permutexvar_pd(idx, x);
                    _mm512_storeu_epi64(q.ray.as_mut_ptr().add(k), pick(ray));
                    for a in 0..3 {
                        _mm512_storeu_epi64(q.cell[a].as_mut_ptr().add(k), pick(cell[a]));
                    }
                    _mm512_storeu_pd(q.t0.as_mut_ptr().add(k), pick_pd(t_cur));
                    _mm512_storeu_pd(q.t1.as_mut_ptr().add(k), pick_pd(t1));
                    q.n = k + take.count_ones() as usize;
                    queued = _mm512_mask_add_epi64(queued, take, queued, one_i);
                }
                // Lanes whose ray has had its round (and goes on) stop after this step.
                let full = _mm512_cmpeq_epi64_mask(queued, round) & active & !ends;
                // `CellWalk::cross`: every axis whose crossing is the next moves.
                for a in 0..3 {
                    lin = _mm512_mask_add_epi64(lin, hit[a], lin, dlin[a]);
                    // The next plane is `cell + 1` moving up (step 1), `cell` moving down.
                    let plane = _mm512_cvtepi64_pd(_mm512_add_epi64(moved[a], _mm512_max_epi64(step[a], zero_i)));
                    let t = _mm512_mul_pd(_mm512_sub_pd(plane, o[a]), inv[a]);
                    t_next[a] = _mm512_mask_mov_pd(t_next[a], hit[a], t);
                }
                cell = moved;
                t_cur = _mm512_mask_mov_pd(t_cur, moving, tn);
                let stop = ends | full;
                if stop != 0 {
                    active &= !stop;
                    // Stopped rays keep their walk for the next round.
                    let mut f = full;
                    while f != 0 {
                        let l = f.trailing_zeros() as usize;
                        f &= f - 1;
                        let w = lane_of!(l);
                        saved[w.ray as usize] = w;
                        resumed.push(w.ray as u32);
                    }
                    // Freed lanes take the next rays.
                    let mut free = stop;
                    while free != 0 && next < n {
                        let l = free.trailing_zeros() as usize;
                        free &= free - 1;
                        load_lane!(l, &saved[jobs[next] as usize]);
                        active |= 1 << l;
                        next += 1;
                    }
                }
            }
            if q.n >= QUEUE {
                test_cells(v, rays, q, pieces);
            }
        }
        if q.n > 0 {
            test_cells(v, rays, q, pieces);
        }
    }

    /// Each world ray of `rays` as the scalar path takes it, eight at a time: `grid_ray`, then
    /// `Ray::clip` (render.rs, `trace`), the same operations in the same order (the slab
    /// tests' `max`/`min` as `f64::max`/`min` take them, the clamp as `f64::clamp`), and the
    /// reciprocal direction once for both box intervals and the walk. The rays that meet the
    /// box are appended to `tr`, their index in `rays` to its `slot`.
    ///
    /// # Safety
    /// The processor must have AVX-512 F and DQ.
    #[target_feature(enable = "avx2,avx512f,avx512dq")]
    pub(super) unsafe fn walk_rays(
        origin: [f64; 3],
        spacing: [f64; 3],
        dims: [usize; 3],
        rays: &[([f64; 3], [f64; 3])],
        tr: &mut TileRays,
    ) {
        let zero = _mm512_setzero_pd();
        let one = _mm512_set1_pd(1.0);
        let inf = _mm512_set1_pd(f64::INFINITY);
        let hi = dims.map(|n| _mm512_set1_pd((n - 1) as f64));
        // `box_interval` per lane (its reciprocals given): the lanes that meet the box, and the
        // interval.
        let slab = |o: &[__m512d; 3], d: &[__m512d; 3], inv: &[__m512d; 3]| {
            let (mut t0, mut t1) = (zero, inf);
            let mut meet: u8 = 0xff;
            for a in 0..3 {
                let still = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(d[a], zero);
                meet &= !(still
                    & (_mm512_cmp_pd_mask::<_CMP_LT_OQ>(o[a], zero) | _mm512_cmp_pd_mask::<_CMP_GT_OQ>(o[a], hi[a])));
                let ta = _mm512_mul_pd(_mm512_sub_pd(zero, o[a]), inv[a]);
                let tb = _mm512_mul_pd(_mm512_sub_pd(hi[a], o[a]), inv[a]);
                let swap = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(ta, tb);
                let (ta, tb) = (_mm512_mask_mov_pd(ta, swap, tb), _mm512_mask_mov_pd(tb, swap, ta));
                // f64::max(t0, ta): t0 where ta is NaN (vmaxpd returns its second operand).
                t0 = _mm512_mask_max_pd(t0, !still, ta, t0);
                t1 = _mm512_mask_min_pd(t1, !still, tb, t1);
            }
            let finite = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(_mm512_abs_pd(t1), inf);
            (meet & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(t0, t1) & finite, t0, t1)
        };
        for (chunk, first) in rays.chunks(8).zip((0..).step_by(8)) {
            let valid: u8 = if chunk.len() == 8 { 0xff } else { (1u8 << chunk.len()) - 1 };
            let mut w = [[0f64; 8]; 6];
            for (l, (o, d)) in chunk.iter().enumerate() {
                for a in 0..3 {
                    w[a][l] = o[a];
                    w[3 + a][l] = d[a];
                }
            }
            let ld = |j: usize| _mm512_loadu_pd(w[j].as_ptr());
            // `to_grid`: (o_w − origin) / spacing put on a face within rounding (`face_snap`),
            // d_w · (1/|d_w|) / spacing.
            let mut o = [0, 1, 2].map(|a| {
                let (x, org, s) = (ld(a), _mm512_set1_pd(origin[a]), _mm512_set1_pd(spacing[a]));
                let g = _mm512_div_pd(_mm512_sub_pd(x, org), s);
                let size = _mm512_add_pd(_mm512_div_pd(_mm512_add_pd(_mm512_abs_pd(x), _mm512_abs_pd(org)), s), hi[a]);
                let tol = _mm512_mul_pd(_mm512_set1_pd(16.0 * f64::EPSILON), size);
                let on_hi = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(_mm512_abs_pd(_mm512_sub_pd(g, hi[a])), tol);
                let on_lo = !on_hi & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(_mm512_abs_pd(g), tol);
                _mm512_mask_mov_pd(_mm512_mask_mov_pd(g, on_hi, hi[a]), on_lo, zero)
            });
            let dw = [ld(3), ld(4), ld(5)];
            let dot = _mm512_add_pd(
                _mm512_add_pd(_mm512_mul_pd(dw[0], dw[0]), _mm512_mul_pd(dw[1], dw[1])),
                _mm512_mul_pd(dw[2], dw[2]),
            );
            let inv_len = _mm512_div_pd(one, _mm512_sqrt_pd(dot));
            let d = [0, 1, 2].map(|a| _mm512_div_pd(_mm512_mul_pd(dw[a], inv_len), _mm512_set1_pd(spacing[a])));
            // `traversal::recip`: 0 where d is ±0; the box intervals divide by the same.
            let inv = d.map(|x| _mm512_maskz_mov_pd(!_mm512_cmp_pd_mask::<_CMP_EQ_OQ>(x, zero), _mm512_div_pd(one, x)));
            let (meet, t_enter, _) = slab(&o, &d, &inv);
            let moved = meet & _mm512_cmp_pd_mask::<_CMP_GT_OQ>(t_enter, zero);
            for a in 0..3 {
                // (o + t·d).clamp(0, dims − 1)
                let x = _mm512_add_pd(o[a], _mm512_mul_pd(t_enter, d[a]));
                let x = _mm512_mask_mov_pd(x, _mm512_cmp_pd_mask::<_CMP_LT_OQ>(x, zero), zero);
                let x = _mm512_mask_mov_pd(x, _mm512_cmp_pd_mask::<_CMP_GT_OQ>(x, hi[a]), hi[a]);
                o[a] = _mm512_mask_mov_pd(o[a], moved, x);
            }
            // `Ray::clip`: −0 components as +0, then the box interval again.
            let d = d.map(|x| _mm512_maskz_mov_pd(!_mm512_cmp_pd_mask::<_CMP_EQ_OQ>(x, zero), x));
            let (meet, t0, t1) = slab(&o, &d, &inv);
            let keep = meet & valid;
            if keep == 0 {
                continue;
            }
            let mut f = [[0f64; 8]; 11];
            for a in 0..3 {
                _mm512_storeu_pd(f[a].as_mut_ptr(), o[a]);
                _mm512_storeu_pd(f[3 + a].as_mut_ptr(), d[a]);
                _mm512_storeu_pd(f[6 + a].as_mut_ptr(), inv[a]);
            }
            _mm512_storeu_pd(f[9].as_mut_ptr(), t0);
            _mm512_storeu_pd(f[10].as_mut_ptr(), t1);
            let mut m = keep;
            while m != 0 {
                let l = m.trailing_zeros() as usize;
                m &= m - 1;
                let v = |j: usize| [f[j][l], f[j + 1][l], f[j + 2][l]];
                tr.push((v(0), v(3), v(6), f[9][l], f[10][l]));
                tr.slot.push(first + l);
            }
        }
    }

    /// `Lane::start` of every ray of `rays`, eight at a time, into `out` (cleared): the same
    /// operations as `CellWalk::with_inv` and `with_strides` (the entry cell by floor or ceil,
    /// clamped; each axis's first crossing). A ray whose first crossing lies at or before its
    /// entry (rounding puts some there; `CellWalk::pass_entry` then steps) takes the scalar
    /// `Lane::start`.
    ///
    /// # Safety
    /// The processor must have AVX-512 F and DQ. Loads are masked to the rays present.
    #[target_feature(enable = "avx2,avx512f,avx512dq")]
    pub(super) unsafe fn start_lanes(rays: &TileRays, dims: [usize; 3], strides: [usize; 3], out: &mut Vec<Lane>) {
        let n = rays.t0.len();
        assert!(rays.o.iter().chain(&rays.d).chain(&rays.inv).all(|v| v.len() == n) && rays.t1.len() == n);
        out.clear();
        let zero = _mm512_setzero_pd();
        let zero_i = _mm512_setzero_si512();
        let one_i = _mm512_set1_epi64(1);
        let mut k = 0;
        while k < n {
            let valid: u8 = if n - k >= 8 { 0xff } else { (1u8 << (n - k)) - 1 };
            let ld = |v: &Vec<f64>| _mm512_maskz_loadu_pd(valid, v.as_ptr().add(k));
            let (t_enter, t_exit) = (ld(&rays.t0), ld(&rays.t1));
            let (mut o, mut inv, mut t_next) = ([[0f64; 8]; 3], [[0f64; 8]; 3], [[0f64; 8]; 3]);
            let (mut cell, mut step, mut dlin) = ([[0i64; 8]; 3], [[0i64; 8]; 3], [[0i64; 8]; 3]);
            let mut tn = [zero; 3];
            let mut lin = zero_i;
            for a in 0..3 {
                let (oa, da, ia) = (ld(&rays.o[a]), ld(&rays.d[a]), ld(&rays.inv[a]));
                let p = _mm512_add_pd(oa, _mm512_mul_pd(t_enter, da));
                // For d < 0 a point on plane k belongs to cell k − 1.
                let down = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(da, zero);
                let up = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(da, zero);
                let moving = _mm512_cmp_pd_mask::<_CMP_NEQ_UQ>(da, zero);
                let fl = _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(p);
                let ce = _mm512_roundscale_pd::<{ _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC }>(p);
                let c = _mm512_mask_mov_pd(fl, down, _mm512_sub_pd(ce, _mm512_set1_pd(1.0)));
                // Out of range or NaN converts to i64::MIN, which the clamp takes to 0 (as
                // `to_isize().unwrap_or(0).clamp(0, last)`).
                let last = _mm512_set1_epi64(dims[a] as i64 - 2);
                let c = _mm512_min_epi64(_mm512_max_epi64(_mm512_cvttpd_epi64(c), zero_i), last);
                let st = _mm512_mask_mov_epi64(_mm512_maskz_mov_epi64(moving, _mm512_set1_epi64(-1)), up, one_i);
                let plane = _mm512_cvtepi64_pd(_mm512_mask_add_epi64(c, up, c, one_i));
                let t = _mm512_mul_pd(_mm512_sub_pd(plane, oa), ia);
                tn[a] = _mm512_mask_mov_pd(_mm512_set1_pd(f64::INFINITY), moving, t);
                let stride = _mm512_set1_epi64(strides[a] as i64);
                lin = _mm512_add_epi64(lin, _mm512_mullo_epi64(c, stride));
                _mm512_storeu_pd(o[a].as_mut_ptr(), oa);
                _mm512_storeu_pd(inv[a].as_mut_ptr(), _mm512_maskz_mov_pd(moving, ia));
                _mm512_storeu_pd(t_next[a].as_mut_ptr(), tn[a]);
                _mm512_storeu_epi64(cell[a].as_mut_ptr(), c);
                _mm512_storeu_epi64(step[a].as_mut_ptr(), st);
                _mm512_storeu_epi64(dlin[a].as_mut_ptr(), _mm512_mullo_epi64(st, stride));
            }
            // `pass_entry` returns at once unless the first crossing is before the exit and at
            // or before the entry.
            let first = fmin!(fmin!(tn[0], tn[1]), tn[2]);
            let done =
                _mm512_cmp_pd_mask::<_CMP_GE_OQ>(first, t_exit) | _mm512_cmp_pd_mask::<_CMP_GT_OQ>(first, t_enter);
            let (mut t0, mut t1, mut li) = ([0f64; 8], [0f64; 8], [0i64; 8]);
            _mm512_storeu_pd(t0.as_mut_ptr(), t_enter);
            _mm512_storeu_pd(t1.as_mut_ptr(), t_exit);
            _mm512_storeu_epi64(li.as_mut_ptr(), lin);
            for l in 0..(n - k).min(8) {
                let i = k + l;
                if (done >> l) & 1 == 0 {
                    out.push(Lane::start(rays, i, dims, strides));
                    continue;
                }
                out.push(Lane {
                    o: [o[0][l], o[1][l], o[2][l]],
                    inv: [inv[0][l], inv[1][l], inv[2][l]],
                    cell: [cell[0][l], cell[1][l], cell[2][l]],
                    step: [step[0][l], step[1][l], step[2][l]],
                    t_next: [t_next[0][l], t_next[1][l], t_next[2][l]],
                    t_cur: t0[l],
                    t_exit: t1[l],
                    lin: li[l],
                    dlin: [dlin[0][l], dlin[1][l], dlin[2][l]],
                    ray: i as i64,
                });
            }
            k += 8;
        }
    }

    /// The eight corner values of each lane's cell (`base` its first vertex, `off` the corners'
    /// offsets, `c[x + 2y + 4z]`), as `Grid::corners` converts them: exactly, to f64.
    #[inline]
    #[target_feature(enable = "avx2,avx512f,avx512dq")]
    unsafe fn corners(data: Voxels<'_>, base: __m512i, off: [i64; 8]) -> [__m512d; 8] {
        let at = |o: i64| _mm512_add_epi64(base, _mm512_set1_epi64(o));
        match data {
            Voxels::F32(d) => off.map(|o| _mm512_cvtps_pd(_mm512_i64gather_ps::<4>(at(o), d.as_ptr()))),
            Voxels::F64(d) => off.map(|o| _mm512_i64gather_pd::<8>(at(o), d.as_ptr())),
            Voxels::U8(d) => {
                // Corners 2k and 2k + 1 are neighbouring bytes: one 32-bit gather reads both
                // (the first in the low byte). Its address is moved back from the volume's last
                // four bytes (a volume has at least eight) and the word shifted to match, so
                // nothing past the last voxel is read.
                let last = _mm512_set1_epi64(d.len() as i64 - 4);
                let mut c = [_mm512_setzero_pd(); 8];
                for k in 0..4 {
                    let a = at(off[2 * k]);
                    let safe = _mm512_min_epi64(a, last);
                    let w = _mm512_i64gather_epi32::<1>(safe, d.as_ptr().cast());
                    let shift = _mm512_cvtepi64_epi32(_mm512_slli_epi64::<3>(_mm512_sub_epi64(a, safe)));
                    let w = _mm256_srlv_epi32(w, shift);
                    let byte = _mm256_set1_epi32(0xff);
                    c[2 * k] = _mm512_cvtepi32_pd(_mm256_and_si256(w, byte));
                    c[2 * k + 1] = _mm512_cvtepi32_pd(_mm256_and_si256(_mm256_srli_epi32::<8>(w), byte));
                }
                c
            }
            Voxels::I16(_) | Voxels::U16(_) => {
                // Corners 2k and 2k + 1 are neighbours along x: one 32-bit gather reads both
                // (little-endian: the first in the low half), never past the last voxel.
                let (ptr, signed) = match data {
                    Voxels::I16(d) => (d.as_ptr().cast::<i32>(), true),
                    Voxels::U16(d) => (d.as_ptr().cast::<i32>(), false),
                    _ => unreachable!(),
                };
                let mut c = [_mm512_setzero_pd(); 8];
                for k in 0..4 {
                    let w = _mm512_i64gather_epi32::<2>(at(off[2 * k]), ptr);
                    let (lo, hi) = if signed {
                        (_mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(w)), _mm256_srai_epi32::<16>(w))
                    } else {
                        (_mm256_and_si256(w, _mm256_set1_epi32(0xffff)), _mm256_srli_epi32::<16>(w))
                    };
                    c[2 * k] = _mm512_cvtepi32_pd(lo);
                    c[2 * k + 1] = _mm512_cvtepi32_pd(hi);
                }
                c
            }
        }
    }

    /// Tests the queued cells eight at a time (`cells` in integrate.rs: the cubic from the
    /// entry point, its range on the piece, the TF's emptiness on that range) and appends those
    /// that pass to `pieces`; empties the queue.
    #[target_feature(enable = "avx2,avx512f,avx512dq")]
    unsafe fn test_cells(v: &VectorSplit<'_>, rays: &TileRays, q: &mut Queue, pieces: &mut Pieces) {
        let [nx, ny, _] = v.dims;
        let (sy, sz) = (nx as i64, (nx * ny) as i64);
        let corner = [0, 1, sy, sy + 1, sz, sz + 1, sz + sy, sz + sy + 1];
        let max_base = _mm512_set1_epi64(v.data.len() as i64 - 1 - (sz + sy + 1));
        let max_ray = _mm512_set1_epi64(rays.t0.len() as i64 - 1);
        let zero_i = _mm512_setzero_si512();
        let (zero, one, two) = (_mm512_setzero_pd(), _mm512_set1_pd(1.0), _mm512_set1_pd(2.0));
        let third = _mm512_set1_pd(1.0 / 3.0);
        let margin16 = _mm512_set1_pd(16.0 * f64::EPSILON);
        let (nxv, nyv) = (_mm512_set1_epi64(nx as i64), _mm512_set1_epi64(ny as i64));
        let support = &v.tf.support;
        let lane_ids = _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0);
        // Each cell gives at most one piece; the stores below write eight from `pieces.n`.
        pieces.reserve(q.n);
        // The batch at `k`: its lanes (eight, or the queue's last few), masked loads from the
        // queue, and its rays (clamped into `rays`).
        macro_rules! batch {
            ($k:ident, $valid:ident, $ld_i:ident, $ld_f:ident, $ray:ident) => {
                let $valid: u8 = if q.n - $k >= 8 { 0xff } else { (1u8 << (q.n - $k)) - 1 };
                let $ld_i = |s: &Vec<i64>| _mm512_maskz_loadu_epi64($valid, s.as_ptr().add($k));
                let $ld_f = |s: &Vec<f64>| _mm512_maskz_loadu_pd($valid, s.as_ptr().add($k));
                let $ray = _mm512_min_epi64(_mm512_max_epi64($ld_i(&q.ray), zero_i), max_ray);
            };
        }
        let mut k = 0;
        while k < q.n {
            batch!(k, valid, ld_i, ld_f, ray);
            let cell = [ld_i(&q.cell[0]), ld_i(&q.cell[1]), ld_i(&q.cell[2])];
            let t0 = ld_f(&q.t0);
            // The cell-local entry point, clamped to [0, 1]³ (`.max(0).min(1)`).
            let mut p = [zero; 3];
            let mut d = [zero; 3];
            for a in 0..3 {
                let o = _mm512_i64gather_pd::<8>(ray, rays.o[a].as_ptr());
                d[a] = _mm512_i64gather_pd::<8>(ray, rays.d[a].as_ptr());
                let x = _mm512_sub_pd(_mm512_add_pd(o, _mm512_mul_pd(t0, d[a])), _mm512_cvtepi64_pd(cell[a]));
                p[a] = _mm512_min_pd(_mm512_max_pd(x, zero), one);
            }
            let base = _mm512_add_epi64(
                cell[0],
                _mm512_mullo_epi64(nxv, _mm512_add_epi64(cell[1], _mm512_mullo_epi64(nyv, cell[2]))),
            );
            let base = _mm512_min_epi64(_mm512_max_epi64(base, zero_i), max_base);
            let c = corners(v.data, base, corner);
            // `cell_cubic`, operation for operation.
            let lin = |a: __m512d, b: __m512d| {
                let db = _mm512_sub_pd(b, a);
                [_mm512_add_pd(a, _mm512_mul_pd(p[0], db)), _mm512_mul_pd(d[0], db)]
            };
            let quad = |e0: [__m512d; 2], e1: [__m512d; 2]| {
                let (g0, g1) = (_mm512_sub_pd(e1[0], e0[0]), _mm512_sub_pd(e1[1], e0[1]));
                [
                    _mm512_add_pd(e0[0], _mm512_mul_pd(p[1], g0)),
                    _mm512_add_pd(_mm512_add_pd(e0[1], _mm512_mul_pd(p[1], g1)), _mm512_mul_pd(d[1], g0)),
                    _mm512_mul_pd(d[1], g1),
                ]
            };
            let f0 = quad(lin(c[0], c[1]), lin(c[2], c[3]));
            let f1 = quad(lin(c[4], c[5]), lin(c[6], c[7]));
            let h = [0, 1, 2].map(|j| _mm512_sub_pd(f1[j], f0[j]));
            let c0 = _mm512_add_pd(f0[0], _mm512_mul_pd(p[2], h[0]));
            let c1 = _mm512_add_pd(_mm512_add_pd(f0[1], _mm512_mul_pd(p[2], h[1])), _mm512_mul_pd(d[2], h[0]));
            let c2 = _mm512_add_pd(_mm512_add_pd(f0[2], _mm512_mul_pd(p[2], h[2])), _mm512_mul_pd(d[2], h[1]));
            let c3 = _mm512_mul_pd(d[2], h[2]);
            for (j, x) in [c0, c1, c2, c3].into_iter().enumerate() {
                _mm512_storeu_pd(q.cubic[j].as_mut_ptr().add(k), x);
            }
            k += 8;
        }
        // Second pass: each cell's range on its piece and the TF's emptiness there. One pass
        // doing both measured 6–9 % slower (docs/performance/history.md, eleventh round): a cell's chain of
        // gathers and arithmetic is long, and a shorter loop lets more cells be in flight.
        let mut k = 0;
        while k < q.n {
            batch!(k, valid, _ld_i, ld_f, ray);
            let len = _mm512_sub_pd(ld_f(&q.t1), ld_f(&q.t0));
            let [c0, c1, c2, c3] = [0, 1, 2, 3].map(|j| ld_f(&q.cubic[j]));
            // `cubic_range`, operation for operation.
            let a1 = _mm512_mul_pd(c1, len);
            let a2 = _mm512_mul_pd(_mm512_mul_pd(c2, len), len);
            let a3 = _mm512_mul_pd(_mm512_mul_pd(_mm512_mul_pd(c3, len), len), len);
            let b1 = _mm512_add_pd(c0, _mm512_mul_pd(a1, third));
            let b2 = _mm512_add_pd(c0, _mm512_mul_pd(_mm512_add_pd(_mm512_mul_pd(two, a1), a2), third));
            let b3 = _mm512_add_pd(_mm512_add_pd(_mm512_add_pd(c0, a1), a2), a3);
            let sum_abs = _mm512_add_pd(
                _mm512_add_pd(_mm512_add_pd(_mm512_abs_pd(c0), _mm512_abs_pd(a1)), _mm512_abs_pd(a2)),
                _mm512_abs_pd(a3),
            );
            let margin = _mm512_mul_pd(margin16, sum_abs);
            let lo = _mm512_sub_pd(fmin!(fmin!(c0, b1), fmin!(b2, b3)), margin);
            let hi = _mm512_add_pd(fmax!(fmax!(c0, b1), fmax!(b2, b3)), margin);
            // `TfTable::empty_on`: [lo, hi] meets the support iff some piece neither ends
            // before lo nor starts after hi (the pieces are sorted and disjoint).
            let mut meets = 0u8;
            for &(s_lo, lo_in, s_hi, hi_in) in support {
                let (s_lo, s_hi) = (_mm512_set1_pd(s_lo), _mm512_set1_pd(s_hi));
                let mut ends_before = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(s_hi, lo);
                if !hi_in {
                    ends_before |= _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(s_hi, lo);
                }
                let mut starts_by = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(s_lo, hi);
                if lo_in {
                    starts_by |= _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(s_lo, hi);
                }
                meets |= !ends_before & starts_by;
            }
            // The passing lanes stored at the end of `pieces`, eight at a time (no loop over
            // how many pass); a batch that passes none skips the stores.
            let pass = meets & valid;
            if pass != 0 {
                let at = pieces.n;
                // The passing lanes' indices compressed once, each field permuted by them.
                let idx = _mm512_maskz_compress_epi64(pass, lane_ids);
                let r = _mm512_cvtepi64_epi32(_mm512_permutexvar_epi64(idx, ray));
                _mm256_storeu_si256(pieces.ray.as_mut_ptr().add(at).cast(), r);
                for (f, x) in pieces.f.iter_mut().zip([c0, c1, c2, c3, len, lo, hi]) {
                    _mm512_storeu_pd(f.as_mut_ptr().add(at), _mm512_permutexvar_pd(idx, x));
                }
                pieces.n = at + pass.count_ones() as usize;
            }
            k += 8;
        }
        q.n = 0;
    }

    /// Lane masks over `N` registers: bit `8·b + l` is lane `l` of register `b`.
    type M = u32;

    /// Register `b`'s eight bits of `m`.
    #[inline(always)]
    fn part(m: M, b: usize) -> u8 {
        (m >> (8 * b)) as u8
    }

    /// `N` registers of f64 lanes worked as one vector of `8·N` lanes (the back end's sets of
    /// lanes, interleaved). Each operation is the intrinsic on each register, so a lane's
    /// arithmetic is that of one register's.
    #[derive(Clone, Copy)]
    struct F<const N: usize>([__m512d; N]);
    /// `N` registers of i64 lanes (as [`F`]).
    #[derive(Clone, Copy)]
    struct I<const N: usize>([__m512i; N]);

    /// The operations [`F`] and [`I`] share, each the intrinsic on each register: the binary
    /// `ops`, `splat`, `cmp` (`self OP o` per lane), `select` (`a` in the lanes of `m`, `self`
    /// elsewhere), `keep` (`self` in the lanes of `m`, zero elsewhere), `load` and `store`.
    macro_rules! lanes {
        ($t:ident, $e:ty, $zero:ident, $set1:ident, $cmp:ident, $mov:ident, $movz:ident, $load:ident,
         $store:ident; $($name:ident => $intr:ident),*) => {
            impl<const N: usize> $t<N> {
                $(
                    #[inline(always)]
                    unsafe fn $name(self, o: Self) -> Self {
                        let mut r = self;
                        for b in 0..N {
                            r.0[b] = $intr(self.0[b], o.0[b]);
                        }
                        r
                    }
                )*
                #[inline(always)]
                unsafe fn splat(x: $e) -> Self {
                    $t([$set1(x); N])
                }
                #[inline(always)]
                unsafe fn cmp<const OP: i32>(self, o: Self) -> M {
                    let mut m = 0;
                    for b in 0..N {
                        m |= M::from($cmp::<OP>(self.0[b], o.0[b])) << (8 * b);
                    }
                    m
                }
                #[inline(always)]
                unsafe fn select(self, m: M, a: Self) -> Self {
                    let mut r = self;
                    for b in 0..N {
                        r.0[b] = $mov(self.0[b], part(m, b), a.0[b]);
                    }
                    r
                }
                #[inline(always)]
                unsafe fn keep(self, m: M) -> Self {
                    let mut r = self;
                    for b in 0..N {
                        r.0[b] = $movz(part(m, b), self.0[b]);
                    }
                    r
                }
                #[inline(always)]
                unsafe fn load(p: &[$e; MAX_LANES]) -> Self {
                    let mut r = $t([$zero(); N]);
                    for b in 0..N {
                        r.0[b] = $load(p.as_ptr().add(8 * b));
                    }
                    r
                }
                #[inline(always)]
                unsafe fn store(self, p: &mut [$e; MAX_LANES]) {
                    for b in 0..N {
                        $store(p.as_mut_ptr().add(8 * b), self.0[b]);
                    }
                }
            }
        };
    }

    lanes!(F, f64, _mm512_setzero_pd, _mm512_set1_pd, _mm512_cmp_pd_mask, _mm512_mask_mov_pd,
        _mm512_maskz_mov_pd, _mm512_loadu_pd, _mm512_storeu_pd;
        add => _mm512_add_pd, sub => _mm512_sub_pd, mul => _mm512_mul_pd, div => _mm512_div_pd,
        min => _mm512_min_pd, max => _mm512_max_pd);
    // `cmp` takes `_MM_CMPINT_*` here.
    lanes!(I, i64, _mm512_setzero_si512, _mm512_set1_epi64, _mm512_cmp_epi64_mask, _mm512_mask_mov_epi64,
        _mm512_maskz_mov_epi64, _mm512_loadu_epi64, _mm512_storeu_epi64;
        add => _mm512_add_epi64, sub => _mm512_sub_epi64, max => _mm512_max_epi64);

    impl<const N: usize> F<N> {
        #[inline(always)]
        unsafe fn abs(self) -> Self {
            let mut r = self;
            for b in 0..N {
                r.0[b] = _mm512_abs_pd(self.0[b]);
            }
            r
        }
        #[inline(always)]
        unsafe fn store_masked(self, p: &mut [f64; MAX_LANES], m: M) {
            for b in 0..N {
                _mm512_mask_storeu_pd(p.as_mut_ptr().add(8 * b), part(m, b), self.0[b]);
            }
        }
    }

    /// `table[i]` per lane (`i` taken modulo 16).
    #[inline(always)]
    unsafe fn perm<const N: usize>(table: &[f64; 16], i: I<N>) -> F<N> {
        let (lo, hi) = (_mm512_loadu_pd(table.as_ptr()), _mm512_loadu_pd(table.as_ptr().add(8)));
        let mut r = F([lo; N]);
        for b in 0..N {
            r.0[b] = _mm512_permutex2var_pd(lo, i.0[b], hi);
        }
        r
    }

    /// `Σ_j [d_j ≤ v]` (`le`) or `Σ_j [d_j < v]` per lane: `count_le` / `count_lt`.
    #[inline(always)]
    unsafe fn count<const N: usize>(d: &[f64], v: F<N>, le: bool) -> I<N> {
        let one = I::<N>::splat(1);
        let mut n = I::<N>::splat(0);
        for &x in d {
            let x = F::<N>::splat(x);
            let m = if le { x.cmp::<_CMP_LE_OQ>(v) } else { x.cmp::<_CMP_LT_OQ>(v) };
            n = n.select(m, n.add(one));
        }
        n
    }

    /// `eval3` per lane.
    #[inline(always)]
    unsafe fn eval3v<const N: usize>(c: &[F<N>; 4], t: F<N>) -> F<N> {
        c[3].mul(t).add(c[2]).mul(t).add(c[1]).mul(t).add(c[0])
    }

    /// `deriv3` per lane: `(3·c₃·t + 2·c₂)·t + c₁`.
    #[inline(always)]
    unsafe fn deriv3v<const N: usize>(c: &[F<N>; 4], t: F<N>) -> F<N> {
        let (two, three) = (F::<N>::splat(2.0), F::<N>::splat(3.0));
        three.mul(c[3]).mul(t).add(two.mul(c[2])).mul(t).add(c[1])
    }

    /// `RootStop::accepts` per lane.
    #[inline(always)]
    unsafe fn accepts<const N: usize>(a: F<N>, rho_max: F<N>, v2: F<N>, rho: F<N>, dx: F<N>, df: F<N>) -> M {
        let adf = df.abs();
        let c16 = F::<N>::splat(16.0).mul(v2);
        let c4 = F::<N>::splat(4.0).mul(v2);
        rho.mul(rho).cmp::<_CMP_LE_OQ>(a.mul(adf))
            & rho.cmp::<_CMP_LE_OQ>(rho_max)
            & c16.mul(rho).cmp::<_CMP_LE_OQ>(df.mul(df))
            & c4.mul(dx.abs()).cmp::<_CMP_LE_OQ>(adf)
    }

    /// `monotone_root_within` per lane (lanes of `act`), operation for operation; the lanes
    /// of all `N` registers iterate together.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    unsafe fn root<const N: usize>(
        c: &[F<N>; 4],
        target: F<N>,
        mut lo: F<N>,
        mut hi: F<N>,
        rising: M,
        guess: F<N>,
        stop: (F<N>, F<N>, F<N>),
        act: M,
    ) -> (F<N>, F<N>) {
        let (a, rho_max, v2) = stop;
        let zero = F::<N>::splat(0.0);
        let half = F::<N>::splat(0.5);
        let two = F::<N>::splat(2.0);
        let three = F::<N>::splat(3.0);
        let eps = F::<N>::splat(f64::EPSILON);
        let eps2 = F::<N>::splat(f64::EPSILON * 2.0);
        let inside = guess.cmp::<_CMP_GT_OQ>(lo) & guess.cmp::<_CMP_LT_OQ>(hi);
        let mut t = half.mul(lo.add(hi)).select(inside, guess);
        let mut dx_old = hi.sub(lo).abs();
        let mut dx = dx_old;
        let mut f = eval3v(c, t).sub(target);
        let mut df = deriv3v(c, t);
        let mut run = act & !accepts(a, rho_max, v2, f.abs(), zero, df);
        let mut iter = 0;
        while run != 0 && iter < 100 {
            iter += 1;
            let q = f.div(df);
            let tn = t.sub(q);
            let newton = df.cmp::<_CMP_NEQ_UQ>(zero)
                & tn.sub(lo).mul(tn.sub(hi)).cmp::<_CMP_LT_OQ>(zero)
                & two.mul(f).abs().cmp::<_CMP_LE_OQ>(dx_old.mul(df).abs());
            dx_old = dx_old.select(run, dx);
            let nw = run & newton;
            let bi = run & !newton;
            // Newton's step, and whether the step after it would be below the resolution.
            let half_f2 = three.mul(c[3]).mul(t).add(c[2]);
            let residual = half_f2.abs().add(c[3].mul(q).abs()).mul(q).mul(q);
            dx = dx.select(nw, q);
            t = t.select(nw, tn);
            let res_scale = eps2.mul(t.abs().max(hi.sub(lo))).mul(df.abs());
            let done1 = nw & (residual.cmp::<_CMP_LE_OQ>(res_scale) | accepts(a, rho_max, v2, residual, q, df));
            // Bisection.
            let hb = half.mul(hi.sub(lo));
            dx = dx.select(bi, hb);
            t = t.select(bi, lo.add(hb));
            run &= !done1;
            let span = hi.sub(lo);
            let done2 =
                dx.abs().cmp::<_CMP_LE_OQ>(eps2.mul(t.abs().max(span))) | span.cmp::<_CMP_LE_OQ>(eps.mul(t.abs()));
            run &= !done2;
            f = f.select(run, eval3v(c, t).sub(target));
            run &= !f.cmp::<_CMP_EQ_OQ>(zero);
            df = df.select(run, deriv3v(c, t));
            let neg = f.cmp::<_CMP_LT_OQ>(zero);
            // (f < 0) == rising: the root is above t.
            let up = !(neg ^ rising);
            lo = lo.select(run & up, t);
            hi = hi.select(run & !up, t);
            let done4 = hi.sub(lo).cmp::<_CMP_LE_OQ>(eps.mul(lo.abs().add(hi.abs())));
            run &= !done4;
        }
        // t.max(lo).min(hi)
        (t.max(lo).min(hi), df)
    }

    /// Each lane's ray's composite and root budget, struct of arrays (up to 16 lanes).
    #[derive(Default, Clone, Copy)]
    struct LaneAcc {
        rgb: [[f64; MAX_LANES]; 3],
        a: [f64; MAX_LANES],
        trans: [f64; MAX_LANES],
        n: [f64; MAX_LANES],
    }

    /// The most lanes the back end takes (`M` holds their bits).
    const MAX_LANES: usize = 16;

    /// Sets of eight lanes the back end interleaves: two made the narrow-peak render 5–7 %
    /// faster than one (one thread); three or four were no faster than two.
    pub(super) const LANE_SETS: usize = 2;

    /// The split's back end for `8·N` rays at a time (`N` ≤ 2 registers per value, their
    /// lanes iterating together so that one set's arithmetic fills the other's waits), each
    /// lane integrating its ray's pieces in ray order: `SplitRay::feed` operation for operation
    /// (split points, segments, compositing, early termination), for a TF whose colour is
    /// constant on every interval that absorbs (so no segment needs quadrature). A piece with
    /// an extremum inside (or not clearly without one) goes to the scalar `feed`, with its
    /// lane's state. `groups` lists each ray (index into `integ`) with its pieces,
    /// `order[start..end]` indices into `pieces`.
    ///
    /// # Safety
    /// The processor must have AVX-512 F and DQ. Memory: a lane gathers only while live, from
    /// `order` at its position (below its group's end, within `order`) and from `pieces` at
    /// that entry (an index into `pieces`, as `trace` builds `order`); the TF's tables are read
    /// by permutes (indices modulo 16).
    #[target_feature(enable = "avx2,avx512f,avx512dq")]
    pub(super) unsafe fn back_end<const N: usize>(
        v: &VectorSplit<'_>,
        tl: &TfLanes,
        pieces: &Pieces,
        order: &[u32],
        groups: &[(u32, u32, u32)],
        integ: &mut [SplitRay<'_, f64>],
    ) {
        let Some(first) = groups.first() else { return };
        assert!((1..=MAX_LANES / 8).contains(&N));
        assert!(groups.iter().all(|&(r, s, e)| s < e && e as usize <= order.len() && (r as usize) < integ.len()));
        debug_assert!(order.iter().all(|&j| (j as usize) < pieces.n));
        assert!(pieces.f.iter().all(|f| f.len() >= pieces.n) && pieces.ray.len() >= pieces.n);
        let budget = integ[first.0 as usize].budget;
        let budgeted = !budget.inv_cost.is_empty();
        let share = F::<N>::splat(budget.share);
        let nd = tl.nd;
        let points = &tl.d[..nd];
        let n_points = I::<N>::splat(nd as i64);
        let zero = F::<N>::splat(0.0);
        let zero_i = I::<N>::splat(0);
        let one_i = I::<N>::splat(1);
        let one = F::<N>::splat(1.0);
        let (two, three, six) = (F::<N>::splat(2.0), F::<N>::splat(3.0), F::<N>::splat(6.0));
        let ert = F::<N>::splat(v.params.ert);
        let mut counts = [0u64; 3];
        let mut st = LaneAcc::default();
        let mut ray = [0usize; MAX_LANES];
        let (mut pos, mut end) = ([0i64; MAX_LANES], [0i64; MAX_LANES]);
        let mut live: M = 0;
        let mut next = 0;
        macro_rules! load {
            ($l:expr) => {{
                let l = $l;
                let (r, s, e) = groups[next];
                next += 1;
                let (r, s, e) = (r as usize, s as usize, e as usize);
                ray[l] = r;
                pos[l] = s as i64;
                end[l] = e as i64;
                let acc = &integ[r].acc;
                for c in 0..3 {
                    st.rgb[c][l] = acc.rgb[c];
                }
                st.a[l] = acc.a;
                st.trans[l] = acc.trans;
                st.n[l] = integ[r].budget.n;
                live |= 1 << l;
            }};
        }
        macro_rules! save {
            ($l:expr) => {{
                let l = $l;
                let it = &mut integ[ray[l]];
                for c in 0..3 {
                    it.acc.rgb[c] = st.rgb[c][l];
                }
                it.acc.a = st.a[l];
                it.acc.trans = st.trans[l];
                it.budget.n = st.n[l];
                it.budget.trans = st.trans[l];
            }};
        }
        for l in 0..8 * N {
            if next < groups.len() {
                load!(l);
            }
        }
        while live != 0 {
            // Each live lane's next piece (`pos` is within `order` in live lanes).
            let pos_v = I::<N>::load(&pos);
            let mut pv = zero_i;
            for b in 0..N {
                let at = _mm512_mask_i64gather_epi32::<4>(
                    _mm256_setzero_si256(),
                    part(live, b),
                    pos_v.0[b],
                    order.as_ptr().cast(),
                );
                pv.0[b] = _mm512_cvtepu32_epi64(at);
            }
            let field = |f: usize| {
                let mut r = zero;
                for b in 0..N {
                    r.0[b] = _mm512_mask_i64gather_pd::<8>(
                        _mm512_setzero_pd(),
                        part(live, b),
                        pv.0[b],
                        pieces.f[f].as_ptr(),
                    );
                }
                r
            };
            let c = [field(0), field(1), field(2), field(3)];
            let (len, plo, phi) = (field(4), field(5), field(6));
            let mut m = live;
            // Lanes whose ray terminated in the scalar `feed`.
            let mut ended: M = 0;
            // `split_cell_in`: one segment when no point lies inside the piece's range.
            let k_single = count(points, plo, true);
            let single = count(points, phi, false).cmp::<_MM_CMPINT_LE>(k_single) & m;
            // `monotone_pieces`: a piece with an extremum inside goes to the scalar path.
            let b0 = c[1];
            let b1 = c[1].add(c[2].mul(len));
            let b2 = c[1].add(two.mul(c[2]).add(three.mul(c[3]).mul(len)).mul(len));
            let margin = F::<N>::splat(8.0 * f64::EPSILON)
                .mul(c[1].abs().add(two.mul(c[2].abs()).add(three.mul(c[3].abs()).mul(len)).mul(len)));
            let bmin = b2.min(b1.min(b0));
            let bmax = b2.max(b1.max(b0));
            let monotone = bmin.cmp::<_CMP_GT_OQ>(margin) | bmax.cmp::<_CMP_LT_OQ>(zero.sub(margin));
            let scalar = m & !single & !monotone;
            if scalar != 0 {
                let mut f = [[0f64; MAX_LANES]; 7];
                for (j, x) in c.iter().chain([len, plo, phi].iter()).enumerate() {
                    x.store(&mut f[j]);
                }
                let mut s = scalar;
                while s != 0 {
                    let bit = s & s.wrapping_neg();
                    let l = s.trailing_zeros() as usize;
                    s &= s - 1;
                    save!(l);
                    let it = &mut integ[ray[l]];
                    let piece = ([f[0][l], f[1][l], f[2][l], f[3][l]], f[4][l], f[5][l], f[6][l]);
                    it.feed(v.tf, v.params, std::iter::once(piece));
                    for ch in 0..3 {
                        st.rgb[ch][l] = it.acc.rgb[ch];
                    }
                    st.a[l] = it.acc.a;
                    st.trans[l] = it.acc.trans;
                    st.n[l] = it.budget.n;
                    if it.done {
                        ended |= bit;
                    }
                }
                m &= !scalar;
                counts[1] += u64::from(scalar.count_ones());
            }
            counts[0] += u64::from(m.count_ones());
            let mut rgb = [zero; 3];
            for ch in 0..3 {
                rgb[ch] = F::load(&st.rgb[ch]);
            }
            let mut acc_a = F::<N>::load(&st.a);
            let mut trans = F::<N>::load(&st.trans);
            let mut n = F::<N>::load(&st.n);
            let bt = trans;
            let mut done: M = 0;
            // `split_cell`: the interval at the start, from the first non-zero derivative.
            let nz1 = c[1].cmp::<_CMP_NEQ_UQ>(zero);
            let nz2 = c[2].cmp::<_CMP_NEQ_UQ>(zero);
            let neg = |x: F<N>| x.cmp::<_CMP_LT_OQ>(zero);
            let falling = (nz1 & neg(c[1])) | (!nz1 & nz2 & neg(c[2])) | (!nz1 & !nz2 & neg(c[3]));
            let k_start = count(points, c[0], true).select(falling, count(points, c[0], false));
            let mut k = k_start.select(single, k_single);
            // `for_each_crossing` over the one monotone piece [0, len].
            let (sa, sb) = (zero, len);
            let va = eval3v(&c, sa);
            let vb = eval3v(&c, sb);
            let rising = vb.cmp::<_CMP_GT_OQ>(va);
            let fallp = vb.cmp::<_CMP_LT_OQ>(va);
            let v_lo = vb.select(rising, va);
            let v_hi = va.select(rising, vb);
            let first = count(points, v_lo, true);
            let endc = count(points, v_hi, false);
            let crossing = m & !single & (rising | fallp);
            let nroots = endc.sub(first).max(zero_i).keep(crossing);
            let mut i = endc.sub(one_i).select(rising, first);
            let d_i = perm(&tl.d, i);
            let secant = sa.add(sb.sub(sa).mul(d_i.sub(va).div(vb.sub(va))));
            let has = nroots.cmp::<_MM_CMPINT_NLE>(zero_i);
            let mut guess = sa.select(has, secant);
            // |v″| is linear in s, so its bound over the cell is at one end.
            let v2 = two.mul(c[2]).abs().max(two.mul(c[2]).add(six.mul(c[3]).mul(len)).abs());
            let mut lo_t = sa;
            let mut s_start = zero;
            // emit(s0, s1, k) of the lanes `act`: the segment's opacity and emission, composited.
            macro_rules! emit {
                ($act:expr, $s0:expr, $s1:expr) => {{
                    let (act, s0, s1): (M, F<N>, F<N>) = ($act, $s0, $s1);
                    let l = s1.sub(s0);
                    let smax = perm(&tl.smax, k);
                    let seg = act & l.cmp::<_CMP_NLE_UQ>(zero) & smax.cmp::<_CMP_NEQ_UQ>(zero);
                    if seg != 0 {
                        // shift3(cubic, s0)
                        let q0 = eval3v(&c, s0);
                        let c3x3 = three.mul(c[3]);
                        let q1 = c3x3.mul(s0).add(two.mul(c[2])).mul(s0).add(c[1]);
                        let q2 = c3x3.mul(s0).add(c[2]);
                        let q3 = c[3];
                        let constant = k.cmp::<_MM_CMPINT_EQ>(zero_i) | k.cmp::<_MM_CMPINT_EQ>(n_points);
                        let x0 = q0.sub(perm(&tl.d0, k)).keep(!constant);
                        let ss = perm(&tl.ss, k);
                        let sg0 = perm(&tl.s0, k).add(ss.mul(x0));
                        let (sg1, sg2, sg3) = (ss.mul(q1), ss.mul(q2), ss.mul(q3));
                        // depth(l) = ((((σ₃/4)·l + σ₂/3)·l + σ₁/2)·l + σ₀)·l
                        let p = sg3.mul(F::splat(0.25)).mul(l).add(sg2.mul(F::splat(1.0 / 3.0)));
                        let p = p.mul(l).add(sg1.mul(F::splat(0.5)));
                        let p = p.mul(l).add(sg0).mul(l);
                        let tau = p.max(zero);
                        let mut alpha = zero;
                        for b in 0..N {
                            alpha.0[b] = opacity(tau.0[b], part(seg, b), &mut counts[2]);
                        }
                        let w = trans.mul(alpha);
                        for ch in 0..3 {
                            let c0 = perm(&tl.col[ch], k).add(perm(&tl.slope[ch], k).mul(x0));
                            let e = c0.mul(alpha);
                            rgb[ch] = rgb[ch].select(seg, rgb[ch].add(trans.mul(e)));
                        }
                        acc_a = acc_a.select(seg, acc_a.add(w));
                        trans = trans.select(seg, trans.sub(w));
                        done |= seg & !trans.cmp::<_CMP_GE_OQ>(ert);
                    }
                }};
            }
            let mut j = zero_i;
            loop {
                let act = m & !done & nroots.cmp::<_MM_CMPINT_NLE>(j);
                if act == 0 {
                    break;
                }
                let stop = if budgeted {
                    n = n.select(act, n.add(one));
                    let a = share.mul(perm(&tl.inv_cost, i)).div(bt.mul(n).mul(n));
                    (a, perm(&tl.rho_max, i), v2)
                } else {
                    (zero, zero, zero)
                };
                let target = perm(&tl.d, i);
                let (r, dv) = root(&c, target, lo_t, sb, rising, guess, stop, act);
                emit!(act, s_start, r);
                s_start = s_start.select(act, r);
                let up = i.select(rising, i.add(one_i));
                k = k.select(act, up);
                lo_t = lo_t.select(act, r);
                let nxt = i.sub(one_i).select(rising, i.add(one_i));
                let in_range = nxt.cmp::<_MM_CMPINT_NLT>(zero_i) & nxt.cmp::<_MM_CMPINT_LT>(n_points);
                let d_next = perm(&tl.d, nxt);
                let g = r.add(d_next.sub(target).div(dv));
                guess = guess.select(act, sb.select(in_range, g));
                i = i.select(act, nxt);
                j = j.add(one_i);
            }
            emit!(m & !done, s_start, len);
            for ch in 0..3 {
                rgb[ch].store_masked(&mut st.rgb[ch], m);
            }
            acc_a.store_masked(&mut st.a, m);
            trans.store_masked(&mut st.trans, m);
            n.store_masked(&mut st.n, m);
            // Lanes whose ray ended (terminated, or out of pieces this round) take the next.
            let pos_v = pos_v.add(one_i);
            pos_v.store(&mut pos);
            let mut retire = live & (done | ended | pos_v.cmp::<_MM_CMPINT_EQ>(I::load(&end)));
            while retire != 0 {
                let l = retire.trailing_zeros() as usize;
                retire &= retire - 1;
                save!(l);
                if (done >> l) & 1 == 1 {
                    integ[ray[l]].done = true;
                }
                live &= !(1 << l);
                if next < groups.len() {
                    load!(l);
                }
            }
        }
        for (total, n) in super::BACK_END.iter().zip(counts) {
            total.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
        }
    }

    /// `Real::opacity` per lane (lanes of `m`), operation for operation: the series up to
    /// ln 2/2, `real::thick_opacity` above; the scalar function for negative or NaN depths
    /// (which segments do not have).
    #[inline]
    #[target_feature(enable = "avx2,avx512f,avx512dq")]
    unsafe fn opacity(t: __m512d, m: u8, thick: &mut u64) -> __m512d {
        use crate::real::{LN2_HI, LN2_LO, SERIES64, THICK};
        let series = |t: __m512d| {
            let cv = |j: usize| _mm512_set1_pd(SERIES64[j]);
            let lin = |a: usize| _mm512_add_pd(cv(a), _mm512_mul_pd(cv(a + 1), t));
            let t2 = _mm512_mul_pd(t, t);
            let t4 = _mm512_mul_pd(t2, t2);
            let t8 = _mm512_mul_pd(t4, t4);
            let p03 = _mm512_add_pd(lin(0), _mm512_mul_pd(lin(2), t2));
            let p47 = _mm512_add_pd(lin(4), _mm512_mul_pd(lin(6), t2));
            let p8c = _mm512_add_pd(_mm512_add_pd(lin(8), _mm512_mul_pd(lin(10), t2)), _mm512_mul_pd(cv(12), t4));
            _mm512_add_pd(_mm512_add_pd(p03, _mm512_mul_pd(p47, t4)), _mm512_mul_pd(p8c, t8))
        };
        let one = _mm512_set1_pd(1.0);
        let zero = _mm512_setzero_pd();
        let poly = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(t, zero)
            & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(t, _mm512_set1_pd(std::f64::consts::LN_2 / 2.0));
        let thin = _mm512_mul_pd(t, _mm512_sub_pd(one, _mm512_mul_pd(t, series(t))));
        let over = m & !poly & _mm512_cmp_pd_mask::<_CMP_GT_OQ>(t, zero);
        let mut alpha = thin;
        if over != 0 {
            *thick += u64::from(over.count_ones());
            // thick_opacity: e^{−τ} = 2^k·e^r, e^r − 1 = r·(1 + r·P(−r)), α = (1 − 2^k) − 2^k·(e^r − 1).
            let x = _mm512_xor_pd(t, _mm512_set1_pd(-0.0));
            let k = _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(_mm512_mul_pd(
                x,
                _mm512_set1_pd(std::f64::consts::LOG2_E),
            ));
            let r = _mm512_sub_pd(
                _mm512_sub_pd(x, _mm512_mul_pd(k, _mm512_set1_pd(LN2_HI))),
                _mm512_mul_pd(k, _mm512_set1_pd(LN2_LO)),
            );
            let neg_r = _mm512_xor_pd(r, _mm512_set1_pd(-0.0));
            let q = _mm512_mul_pd(r, _mm512_add_pd(one, _mm512_mul_pd(r, series(neg_r))));
            let bits = _mm512_slli_epi64::<52>(_mm512_add_epi64(
                _mm512_cvtpd_epi64(_mm512_min_pd(_mm512_max_pd(k, _mm512_set1_pd(-1022.0)), zero)),
                _mm512_set1_epi64(1023),
            ));
            let s = _mm512_castsi512_pd(bits);
            let a = _mm512_sub_pd(_mm512_sub_pd(one, s), _mm512_mul_pd(s, q));
            let a = _mm512_mask_mov_pd(a, _mm512_cmp_pd_mask::<_CMP_NLT_UQ>(t, _mm512_set1_pd(THICK)), one);
            alpha = _mm512_mask_mov_pd(alpha, over, a);
        }
        let rest = m & !poly & !over;
        if rest == 0 {
            return alpha;
        }
        let mut a = [0f64; 8];
        let mut tv = [0f64; 8];
        _mm512_storeu_pd(a.as_mut_ptr(), alpha);
        _mm512_storeu_pd(tv.as_mut_ptr(), t);
        let mut r = rest;
        while r != 0 {
            let l = r.trailing_zeros() as usize;
            r &= r - 1;
            a[l] = crate::real::Real::opacity(tv[l]);
        }
        _mm512_loadu_pd(a.as_ptr())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::accel::{CellMask, EmptySpace, MacroGrid};
    use crate::integrate::{cells, Ray};
    use crate::volume::Grid;
    use crate::TransferFunction;

    /// A fixed pseudo-random sequence in [0, 1) from `seed` (the same recurrence as the other
    /// modules' tests: reproducible, no dependency).
    fn sequence(seed: f64) -> impl FnMut() -> f64 {
        let mut x = seed;
        move || {
            x = (x * 9301.0 + 0.49297).fract();
            x
        }
    }

    /// Each ray's pieces, cubic, length and range included, are those of the scalar `cells`
    /// bit for bit and in the same order (the image test sees only what reaches a pixel; a
    /// range off by its rounding margin would not show there).
    #[test]
    fn pieces_are_the_scalar_cells_bit_for_bit() {
        if !available() {
            eprintln!("no AVX-512 here: nothing to compare");
            return;
        }
        let dims = [23, 17, 19];
        let value = |i: usize| {
            let (x, y, z) = (i % dims[0], i / dims[0] % dims[1], i / (dims[0] * dims[1]));
            0.5 + 0.2 * (x as f64 * 0.7).sin() + 0.2 * (y as f64 * 0.45 + z as f64 * 0.3).cos()
        };
        let n = dims[0] * dims[1] * dims[2];
        let f32s: Vec<f32> = (0..n).map(|i| value(i) as f32).collect();
        let f64s: Vec<f64> = (0..n).map(value).collect();
        // Integers over their whole range, signs included (the pair gather's sign extension).
        let i16s: Vec<i16> = (0..n).map(|i| ((value(i) - 0.5) * 65000.0) as i16).collect();
        let u16s: Vec<u16> = (0..n).map(|i| (value(i) * 65535.0) as u16).collect();
        let u8s: Vec<u8> = (0..n).map(|i| (value(i) * 255.0) as u8).collect();
        let points = [0.3, 0.35, 0.5, 0.6, 0.62];
        let tf = |scale: f64, shift: f64| {
            let d = points.iter().map(|p| (p - shift) * scale).collect();
            TransferFunction::new(d, vec![0.0, 4.0, 4.0, 0.0, 3.0], vec![[0.5; 3]; 5]).unwrap()
        };
        let total = compare(&Grid { data: &f32s[..], dims, nan: false }, &tf(1.0, 0.0))
            + compare(&Grid { data: &f64s[..], dims, nan: false }, &tf(1.0, 0.0))
            + compare(&Grid { data: &i16s[..], dims, nan: false }, &tf(65000.0, 0.5))
            + compare(&Grid { data: &u16s[..], dims, nan: false }, &tf(65535.0, 0.0))
            + compare(&Grid { data: &u8s[..], dims, nan: false }, &tf(255.0, 0.0));
        assert!(total > 20_000, "only {total} pieces: the comparison is too thin");
    }

    /// Pieces compared for one volume and TF; returns how many.
    fn compare<S: Voxel>(grid: &Grid<'_, S>, tf: &TransferFunction) -> usize {
        let dims = grid.dims;
        let table = tf.table::<f64>();
        let blocks = MacroGrid::build(grid).empty_blocks(&table);
        let mask = CellMask::build::<f64, S>(grid, &blocks, |lo, hi| table.empty_on(lo, hi));
        let es = EmptySpace { bdims: MacroGrid::build(grid).bdims, empty: &blocks, cells: Some(&mask) };
        let params = crate::RenderOptions::default().params::<f64>(1.0);
        let v = VectorSplit::new(&mask, voxels(grid.data).unwrap(), dims, [0.0; 3], [1.0; 3], &table, &params);
        let mut rays = TileRays::default();
        let mut next = sequence(0.271_831_f64);
        for i in 0..3000 {
            let o: [f64; 3] = std::array::from_fn(|a| next() * (dims[a] - 1) as f64);
            let mut d: [f64; 3] = std::array::from_fn(|_| next() - 0.5);
            if i % 7 == 0 {
                d[i % 3] = 0.0; // in a plane of the grid
            }
            let Some(ray) = Ray::clip(o, d, [0.0; 3], dims) else { continue };
            rays.push((ray.o, ray.d, crate::traversal::recip(ray.d), ray.t_enter, ray.t_exit));
        }
        // Round after round until every walk has reached its exit.
        let strides = mask.strides();
        let mut lanes: Vec<Lane> = (0..rays.t0.len()).map(|i| Lane::start(&rays, i, dims, strides)).collect();
        let mut jobs: Vec<u32> = (0..rays.t0.len() as u32).collect();
        let (mut pieces, mut queue, mut rounds) = (Pieces::default(), Queue::new(), 0);
        while !jobs.is_empty() {
            let mut resumed = Vec::new();
            // Short rounds (this volume's rays queue fewer cells than `ROUND`).
            v.front_end(&rays, &jobs, &mut lanes, &mut queue, &mut pieces, &mut resumed, 8);
            jobs = resumed;
            rounds += 1;
        }
        assert!(rounds > 1, "one round only: resuming a walk went untested");
        let mut total = 0;
        for r in 0..rays.t0.len() {
            let ray = Ray {
                o: [rays.o[0][r], rays.o[1][r], rays.o[2][r]],
                d: [rays.d[0][r], rays.d[1][r], rays.d[2][r]],
                d_world: [0.0; 3],
                t_enter: rays.t0[r],
                t_exit: rays.t1[r],
            };
            let want: Vec<_> = cells(grid, Some(es), &ray, |lo, hi| table.empty_on(lo, hi))
                .map(|c| (c.cubic, c.len, c.lo, c.hi).map_bits())
                .collect();
            let got: Vec<_> = (0..pieces.n)
                .map(|j| pieces.get(j))
                .filter(|p| p.0 as usize == r)
                .map(|(_, cubic, len, lo, hi)| (cubic, len, lo, hi).map_bits())
                .collect();
            assert_eq!(got, want, "{:?} voxels, ray {r}", S::DTYPE);
            total += want.len();
        }
        total
    }

    /// `walk_rays` clips each world ray as `grid_ray` and `Ray::clip` do, bit for bit (and
    /// drops the same rays): rays from one eye and from many origins, inside and outside the
    /// box, along axes and in planes (zero components of either sign), in the box's faces,
    /// grazing and missing.
    #[test]
    fn world_rays_clip_as_the_scalar_path() {
        if !available() {
            eprintln!("no AVX-512 here: nothing to compare");
            return;
        }
        let mut next = sequence(0.377_014_f64);
        let (mut hit, mut missed) = (0, 0);
        for (dims, origin, spacing) in
            [([23, 17, 19], [0.0; 3], [1.0; 3]), ([9, 40, 5], [-3.0, 0.5, 2.0], [0.7, 0.013, 1.9])]
        {
            let size: [f64; 3] = std::array::from_fn(|a| (dims[a] - 1) as f64 * spacing[a]);
            let eye: [f64; 3] = std::array::from_fn(|a| origin[a] - 0.8 * size[a]);
            let mut rays = Vec::new();
            for i in 0..3000 {
                let inside: [f64; 3] = std::array::from_fn(|a| origin[a] + next() * size[a]);
                let target: [f64; 3] = std::array::from_fn(|a| origin[a] + (1.4 * next() - 0.2) * size[a]);
                let o = match i % 4 {
                    0 | 1 => eye,
                    2 => inside,
                    _ => std::array::from_fn(|a| origin[a] + (3.0 * next() - 1.0) * size[a]),
                };
                let mut d: [f64; 3] = std::array::from_fn(|a| target[a] - o[a]);
                if i % 7 == 0 {
                    d[i % 3] = if i % 2 == 0 { 0.0 } else { -0.0 };
                }
                if i % 29 == 0 {
                    d = [0.0; 3];
                    d[i % 3] = if i % 2 == 0 { 2.5 } else { -0.3 };
                }
                let mut o = o;
                if i % 11 == 0 {
                    // In a face plane, its world position computed as `Volume::bounds` does
                    // (the grid coordinate then lies within rounding of the face: snapped).
                    let a = (i / 11) % 3;
                    o[a] = if i % 2 == 0 { origin[a] + (dims[a] - 1) as f64 * spacing[a] } else { origin[a] };
                    d[a] = 0.0;
                }
                if d == [0.0; 3] {
                    continue;
                }
                rays.push((o, d));
            }
            let mut tr = TileRays::default();
            for group in rays.chunks(GROUP) {
                tr.clear();
                // SAFETY: AVX-512 F and DQ are present (checked above).
                unsafe { x86::walk_rays(origin, spacing, dims, group, &mut tr) };
                let mut k = 0;
                for (i, &(o_w, d_w)) in group.iter().enumerate() {
                    let (o, d, dw) = crate::render::grid_ray(origin, spacing, dims, o_w, d_w);
                    let Some(ray) = Ray::clip(o, d, dw, dims) else {
                        missed += 1;
                        assert!(k == tr.slot.len() || tr.slot[k] != i, "ray {i} misses, yet was kept");
                        continue;
                    };
                    assert_eq!(tr.slot.get(k), Some(&i), "ray {i} meets the box, yet was dropped");
                    let want = (ray.o, ray.d, crate::traversal::recip(ray.d), ray.t_enter, ray.t_exit);
                    let v = |f: &[Vec<f64>; 3]| [f[0][k], f[1][k], f[2][k]];
                    let got = (v(&tr.o), v(&tr.d), v(&tr.inv), tr.t0[k], tr.t1[k]);
                    let bits = |r: WalkRay| {
                        (
                            r.0.map(f64::to_bits),
                            r.1.map(f64::to_bits),
                            r.2.map(f64::to_bits),
                            r.3.to_bits(),
                            r.4.to_bits(),
                        )
                    };
                    assert_eq!(bits(got), bits(want), "ray {i}: {o_w:?} {d_w:?}");
                    k += 1;
                    hit += 1;
                }
                assert_eq!(k, tr.slot.len());
            }
        }
        assert!(hit > 3000 && missed > 300, "{hit} rays kept, {missed} missed: too few of either");
    }

    /// `start_lanes` gives each ray the walk `Lane::start` gives it, bit for bit: random rays,
    /// rays in grid planes and along axes (zero components of either sign), rays from outside
    /// whose entry point lies on a plane, and rays whose first crossing rounding put at or
    /// before their entry (`CellWalk::pass_entry` steps there; rare, so searched for).
    #[test]
    fn lanes_start_as_the_scalar_walk() {
        if !available() {
            eprintln!("no AVX-512 here: nothing to compare");
            return;
        }
        let mut next = sequence(0.618_034_f64);
        // Whether `pass_entry` steps for this ray: the entry cell's first crossing lies before
        // the exit and at or before the entry.
        let steps_at_entry = |o: [f64; 3], d: [f64; 3], inv: [f64; 3], t0: f64, t1: f64, dims: [usize; 3]| {
            let first = (0..3)
                .filter(|&a| d[a] != 0.0)
                .map(|a| {
                    let p = o[a] + t0 * d[a];
                    let c = if d[a] < 0.0 { p.ceil() - 1.0 } else { p.floor() };
                    let c = (c as i64).clamp(0, dims[a] as i64 - 2);
                    ((c + i64::from(d[a] > 0.0)) as f64 - o[a]) * inv[a]
                })
                .fold(f64::INFINITY, f64::min);
            first < t1 && first <= t0
        };
        let (mut stepped, mut total) = (0, 0);
        for dims in [[23, 17, 19], [2, 9, 5], [40, 2, 2]] {
            let strides = [1, 7 * 128, 7 * 128 * 31];
            let mut rays = TileRays::default();
            let (mut found, mut tries) = (0, 0);
            for i in 0.. {
                let mut o: [f64; 3] = std::array::from_fn(|a| next() * (dims[a] - 1) as f64);
                let mut d: [f64; 3] = std::array::from_fn(|_| next() - 0.5);
                let search = i >= 2000;
                if search {
                    // From outside through the face x = 0 near where y crosses a plane.
                    let t = 0.5 + next();
                    let j = 1 + (next() * (dims[1] - 2) as f64) as usize;
                    d[0] = 0.3 + next();
                    o = [-t * d[0], j as f64 - t * d[1], o[2]];
                    tries += 1;
                } else {
                    if i % 5 == 0 {
                        o[i % 3] = ((next() * (dims[i % 3] - 1) as f64) as usize) as f64;
                        // on a plane
                    }
                    if i % 11 == 0 {
                        o = o.map(f64::floor); // on a vertex
                    }
                    if i % 7 == 0 {
                        d[i % 3] = if i % 2 == 0 { 0.0 } else { -0.0 };
                    }
                    if i % 13 == 0 {
                        d = [0.0; 3];
                        d[i % 3] = if i % 2 == 0 { 1.0 } else { -1.0 };
                    }
                }
                let Some(ray) = Ray::clip(o, d, [0.0; 3], dims) else { continue };
                let inv = crate::traversal::recip(ray.d);
                let at_entry = steps_at_entry(ray.o, ray.d, inv, ray.t_enter, ray.t_exit, dims);
                if search && !at_entry {
                    if found >= 30 || tries > 400_000 {
                        break;
                    }
                    continue;
                }
                found += usize::from(search);
                stepped += usize::from(at_entry);
                rays.push((ray.o, ray.d, inv, ray.t_enter, ray.t_exit));
            }
            let mut got = Vec::new();
            // SAFETY: AVX-512 F and DQ are present (checked above).
            unsafe { x86::start_lanes(&rays, dims, strides, &mut got) };
            assert_eq!(got.len(), rays.t0.len());
            for (i, g) in got.iter().enumerate() {
                let want = Lane::start(&rays, i, dims, strides);
                let bits = |l: &Lane| {
                    let f = |v: [f64; 3]| v.map(f64::to_bits);
                    (
                        f(l.o),
                        f(l.inv),
                        l.cell,
                        l.step,
                        f(l.t_next),
                        l.t_cur.to_bits(),
                        l.t_exit.to_bits(),
                        l.lin,
                        l.dlin,
                        l.ray,
                    )
                };
                assert_eq!(bits(g), bits(&want), "dims {dims:?}, ray {i}");
                total += 1;
            }
        }
        assert!(total > 5000 && stepped > 20, "{total} rays, {stepped} stepping at their entry: too few");
    }

    trait Bits {
        fn map_bits(self) -> ([u64; 4], u64, u64, u64);
    }
    impl Bits for ([f64; 4], f64, f64, f64) {
        fn map_bits(self) -> ([u64; 4], u64, u64, u64) {
            (self.0.map(f64::to_bits), self.1.to_bits(), self.2.to_bits(), self.3.to_bits())
        }
    }
}
