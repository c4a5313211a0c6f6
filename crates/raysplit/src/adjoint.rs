//! Exact gradients of the split integral (DESIGN §13): the vector–Jacobian product of the
//! premultiplied RGBA of a batch of rays ([`integrate_rays_vjp`]) or of an image
//! ([`render_vjp`]) with respect to the voxel values and every transfer-function parameter.
//!
//! # The model and what is differentiated
//!
//! Along a ray, with σ(t) = σ(v(t)) and c(t) = c(v(t)) the TF applied to the trilinear value
//! v(t), the emission–absorption model (Max 1995) gives the premultiplied output
//!
//! ```text
//! C = ∫ c(t) σ(t) T(t) dt,   T(t) = exp(−∫₀ᵗ σ),   α = 1 − T_end,
//! ```
//!
//! and the split integrator (Weiss & Westermann 2021) evaluates it segment by segment: the ray
//! is cut where v crosses a control point, so on each segment `j` σ and c are linear in v and v
//! is a cubic in the segment's parameter u ∈ [0, ℓⱼ]. Composited front to back,
//! `C = Σⱼ Tⱼ Eⱼ`, `α = Σⱼ Tⱼ αⱼ`, `Tⱼ₊₁ = Tⱼ (1 − αⱼ)`, with `Eⱼ = ∫ c σ e^{−Pⱼ(u)} du`,
//! `Pⱼ(u) = ∫₀ᵘ σ` and `αⱼ = 1 − e^{−τⱼ}`, `τⱼ = Pⱼ(ℓⱼ)`.
//!
//! For weights w (the cotangent) the loss is `L = w_rgb·C + w_a·α`. Let `Rⱼ = Σ_{i>j} Tᵢ
//! (w_rgb·Eᵢ + w_a αᵢ)` be what lies behind segment `j` (the suffix, `L − L_prefix` in the
//! front-to-back walk, `L` taken at the ray's end: see below; nothing is inverted).
//! Perturbing σ on segment `j` by `δσ(u)`, with `Δ(u) = ∫₀ᵘ δσ`, changes
//!
//! * the segment's own emission: `δEⱼ = ∫ c δσ e^{−P} du − ∫ c σ e^{−P} Δ(u) du`;
//! * its opacity: `δαⱼ = e^{−τⱼ} Δ(ℓⱼ)`;
//! * the transmittance of everything behind by the factor `(1 − Δ(ℓⱼ))`: `δL = −Rⱼ Δ(ℓⱼ)`.
//!
//! So `δL = Tⱼ ∫ e^{−P} (w·c) (δσ − σ Δ) du + Δ(ℓⱼ) (Tⱼ w_a e^{−τⱼ} − Rⱼ)`, and perturbing the
//! colour by δc gives `δL = Tⱼ ∫ e^{−P} σ (w·δc) du`. The suffix inside the segment never
//! appears: the inner integral of the adjoint is turned around so that only `Δ(u)`, an integral
//! of a polynomial, is needed, and that is analytic.
//!
//! Every parameter θ enters σ and c on a segment through a few basis functions φ (σ and c are
//! linear in v on the segment, v is linear in the corners): `φ₀ = 1`, `φ₁ = y(u) = v(u) − d_{k−1}`
//! and the eight trilinear weights `bᵢ(u)` of the cell's corners along the ray (each a cubic:
//! [`cell_cubic`] of a unit corner vector). With `Φ(u) = ∫₀ᵘ φ` (a quartic) the per-segment
//! integrals are
//!
//! ```text
//! Iₘ = ∫₀^ℓ e^{−P} (w·c) (φₘ − σ Φₘ) du,   Jₘ = ∫₀^ℓ e^{−P} σ φₘ du,
//! g^σₘ = Tⱼ Iₘ + Φₘ(ℓ) (Tⱼ w_a e^{−τ} − Rⱼ),   g^cₘ = Tⱼ Jₘ,
//! ```
//!
//! taken to the same per-segment share of the tolerance as the forward emission, `I` by parts
//! so that every integrand is `e^{−P}` times a polynomial of degree ≤ 7: where an a-priori
//! bound allows, by product integration, e^{−P} replaced by its quartic interpolant at five
//! Gauss nodes (`product_integrals`: five exponentials for all ten integrals), else by
//! adaptive Gauss–Legendre 4/5 points (`integrals`); exactly where σ ≡ 0 (Gauss–Legendre, 4
//! points; in closed form where σ is flat too, the common case of tissue between two points of
//! absorption 0: then only `∫ y` and `∫ y²` are needed, a cell whose corners lie strictly
//! inside such an interval is known to be one such segment without its cubic's extrema or a
//! split, and a run of them is visited once with its summed length and moments, `T` and `R`
//! being fixed across it). Every φ is a polynomial of degree ≤ 4 in u, so one quadrature of
//! the monomials `ψₘ = (u/ℓ)ᵐ`, m ≤ 4 (ten integrands `Dₘ`, `Cₘ`), gives all of them as
//! `Iₘ = Σ fₘₚ Dₚ`, `Jₘ = Σ fₘₚ Cₚ` for `φₘ = Σ fₘₚ ψₚ`. In TF
//! interval `k` (between points `k − 1` and `k`, width `W`, opacity scale `s`, slopes
//! `σ′ = s(a_k − a_{k−1})/W` and `c′ = (c_k − c_{k−1})/W`):
//!
//! ```text
//! ∂L/∂a_{k−1} += s g^σ₀ − (s/W) g^σ₁        ∂L/∂a_k += (s/W) g^σ₁
//! ∂L/∂d_{k−1} += σ′(g^σ₁/W − g^σ₀) + Σ_ch w_ch c′_ch (g^c₁/W − g^c₀)
//! ∂L/∂d_k     += −σ′ g^σ₁/W − Σ_ch w_ch c′_ch g^c₁/W
//! ∂L/∂c_{k−1} += w (g^c₀ − g^c₁/W)          ∂L/∂c_k += w g^c₁/W
//! ∂L/∂s       += a_{k−1} g^σ₀ + (a_k − a_{k−1})/W g^σ₁
//! ∂L/∂corner_i += σ′ g^σ_{2+i} + (w·c′) g^c_{2+i}
//! ```
//!
//! and in the constant extrapolation intervals only the end point's absorption, colour and `s`.
//!
//! The ray `p(t) = o + t û` (world, `û = d/|d|`) enters the values as `δv = ∇v·(δo + t δû)`:
//! six more basis functions, the world gradient of the trilinear interpolant along the ray per
//! axis (a polynomial: [`cell_cubic`] of the corner differences across that axis) and `t` times
//! it, integrated in a quadrature of their own so that the other gradients keep their bits. Its
//! ends move too: `∂L/∂t_exit = T_end σ (w·c + w_a)` (unless the ray terminated early),
//! `∂L/∂t_enter = −σ (w·c + w_a − L)` where it enters the box from outside, each through the
//! face that sets it (`t = (face − o_a)/û_a`); finally `∂L/∂d = (I − û ûᵀ) ∂L/∂û / |d|`.
//! σ and c are continuous in v (no steps), so moving a split point changes nothing to first
//! order: the split points need no derivative. A TF step (two points at one position) makes
//! the integrand jump there; its boundary term is not included. Cells with a NaN corner
//! contribute nothing.
//!
//! # Passes and memory
//!
//! One walk per ray, front to back, is the forward pass and the backward: it takes the forward
//! integrator's split points (the same root budget, counted in the same cells), segments and
//! compositing, so the ray's RGBA is [`integrate_rays`]' bit for bit (tested on every path) and
//! `Tⱼ` and the prefix of `L` are the forward's exactly. `L` itself, which the radiance behind
//! a segment `Rⱼ = L − L_prefix` needs, is known only at the ray's end; every gradient is
//! linear in it, `a − L·b` with `a` and `b` known at the segment, so the `a` parts are summed
//! as they come and the `b` parts wait for the ray's end: the TF's as sums per interval, the
//! voxels' as the ray's terms (`RayParts`; nothing is inverted). Where the forward runs in f32
//! it runs first, for `value`, and the walk's `L` is its own f64 one. The walk goes through the
//! cells the forward skips as empty too (an absorption that is 0 still has a derivative),
//! except air: where σ ≡ 0 because the values lie in an extrapolation interval whose end point
//! has absorption 0, only that point's ∂L/∂a gets anything, `s ℓ (T (w·c + w_a) − R)` for a
//! stretch of length ℓ with `T` and `R` fixed, so runs of such cells are leapt over by the
//! macro grid's blocks and counted by their length (a value on the end point is not air: the
//! right derivative sees the next interval). Without the TF's gradients it skips more: every
//! cell whose values lie where σ ≡ 0 and touch no interval on which σ has a slope (the TF's
//! support with its ends), for there σ′ = 0 and neither the voxels nor the rays get anything (a
//! value on a sloped interval's foot is walked: its right derivative is not 0), by the blocks
//! and a cell mask of that test, which the volume keeps for the next call. Nothing is stored
//! per sample beyond one ray's voxel terms until its end (per worker; eight per cell, from its
//! segments' summed functionals). Rays go in chunks of 64, the TF's gradients summed per chunk
//! and the chunks' sums in chunk order. The voxels' gradients are summed one of two ways,
//! chosen from the problem's size (not the thread count):
//! for a small volume a sum per group of rays (at least 8 groups, every group taking every 8th
//! chunk, say), added in group order; else one sum, into which each chunk's terms, kept in the
//! order they were made and sorted by range of voxels, are added chunk after chunk, a window of
//! chunks (a few per thread) at a time, each range by one thread. Memory is the output, the
//! parameters and the groups' sums (at most 2²⁵ voxels in all) or the one sum and the window's
//! terms; the result does not depend on the number of threads.

use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use crate::accel::{CellMask, EmptySpace};
use crate::camera::Camera;
use crate::error::{invalid, Error, Result};
use crate::grid::{Grid, Voxel};
use crate::integrate::{
    adaptive_gauss45, cell_cubic, for_cells_with, segment, split_cell_in, CellPiece, Composite, Ray, GAUSS4_UNIT,
    GAUSS5_UNIT_NODES,
};
use crate::integrate::{integrate_ray, RayParams, RootBudget, SegmentResult, SegmentSigma};
use crate::poly::{eval3, shift3};
use crate::real::{fmax, fmin};
use crate::render::{
    check_rays, grid_ray, integrate_rays, tf_masks, with_pool, Method, Precision, RenderControl, RenderOptions,
};
use crate::tf::{Interval, TfTable, TransferFunction};
use crate::volume::{Volume, VolumeData};

/// The forward result and the gradients of `L = Σ w · out` (DESIGN §13).
#[derive(Debug, Clone, PartialEq)]
pub struct Gradients {
    /// The forward output, premultiplied linear RGBA per ray (per pixel, row 0 at the top, for
    /// [`render_vjp`]), as [`integrate_rays`] returns it.
    pub value: Vec<[f64; 4]>,
    /// ∂L/∂ each voxel value (data units), in the volume's order (x fastest: `(nz, ny, nx)`);
    /// empty without [`Wrt::volume`].
    pub volume: Vec<f64>,
    /// ∂L/∂ each control point's position (`tf.density`); empty without [`Wrt::tf`], as are
    /// `absorption` and `color` (and `opacity_scale` is 0).
    pub density: Vec<f64>,
    /// ∂L/∂ each control point's absorption (before `opacity_scale`).
    pub absorption: Vec<f64>,
    /// ∂L/∂ each control point's colour.
    pub color: Vec<[f64; 3]>,
    /// ∂L/∂ the TF's `opacity_scale`.
    pub opacity_scale: f64,
    /// ∂L/∂ each ray's origin (world), [`integrate_rays_vjp`] with [`Wrt::rays`] only (else
    /// empty).
    pub origins: Vec<[f64; 3]>,
    /// ∂L/∂ each ray's direction as given (any length; the component along it is 0),
    /// [`integrate_rays_vjp`] with [`Wrt::rays`] only (else empty).
    pub directions: Vec<[f64; 3]>,
}

/// The parameter groups a vector–Jacobian product differentiates (Python's `wrt=`). The
/// forward result always comes with them; a group left out costs nothing and comes back empty
/// ([`Gradients`]). Leaving out the voxels saves a sum the size of the volume and the corners'
/// weights and terms on every absorbing segment (most of a small call's time); leaving out the
/// TF saves the quadrature of the segments where only the TF's parameters have a derivative
/// (σ ≡ 0 with both points' absorption 0, and the extrapolation intervals).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wrt {
    /// ∂L/∂ each voxel value.
    pub volume: bool,
    /// ∂L/∂ the TF's positions, absorptions, colours and opacity scale.
    pub tf: bool,
    /// ∂L/∂ each ray's origin and direction ([`integrate_rays_vjp_wrt`] only).
    pub rays: bool,
}

impl Wrt {
    /// Every group.
    pub const ALL: Wrt = Wrt { volume: true, tf: true, rays: true };
}

/// The voxels' gradient sums of a chunk of rays, one of two ways (`backward`):
///
/// * `dense`, a sum per voxel, when the volume is small enough for one per group of rays;
/// * else the terms `(voxel, term)` in the order the walk made them, stably sorted by range
///   of voxels ([`Scatter::by_range`]) so that they are added into the volume's one sum chunk
///   after chunk, each range by one thread. A term for a voxel the chunk already has a term
///   for is added to that one where a small table of recent voxels finds it (neighbouring rays
///   cross the same cells: about four terms per voxel in a chunk of the CT head at 512²); what
///   merges depends on the chunk's terms alone.
#[derive(Default)]
struct Scatter {
    dense: Vec<f64>,
    /// log2 of the voxels per range.
    shift: u32,
    terms: Vec<(usize, f64)>,
    /// Per hashed voxel, the index in `terms` of the latest term that hashed there ([`SLOTS`]
    /// of them; none for a dense sum). Never cleared: an index from an earlier chunk points past
    /// the end or at a term of another voxel, since the chunk's first term of a voxel that
    /// hashes there would have replaced it, so it merges nothing.
    slot: Vec<usize>,
    /// `terms` by range, range `r` at `sorted[start[r]..start[r + 1]]`.
    sorted: Vec<(usize, f64)>,
    start: Vec<usize>,
}

impl Scatter {
    /// Ranges of at least 2¹⁵ voxels, about 64 of them: enough for the threads, few enough that
    /// each is a long run of additions.
    fn shift_for(voxels: usize) -> u32 {
        voxels.div_ceil(64).next_power_of_two().trailing_zeros().max(15)
    }
    fn new(voxels: usize) -> Self {
        if voxels == 0 {
            return Scatter::default();
        }
        let shift = Self::shift_for(voxels);
        Scatter {
            shift,
            start: vec![0; voxels.div_ceil(1 << shift) + 1],
            slot: vec![usize::MAX; SLOTS],
            ..Scatter::default()
        }
    }
    /// `voxel`'s place in [`Scatter::slot`] (Fibonacci hashing: neighbouring voxels, a row or a
    /// slice apart, land far apart).
    #[inline(always)]
    fn slot_of(voxel: usize) -> usize {
        ((voxel as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - SLOTS.trailing_zeros())) as usize
    }
    #[inline(always)]
    fn add(&mut self, voxel: usize, x: f64) {
        if !self.dense.is_empty() {
            self.dense[voxel] += x;
            return;
        }
        let h = Self::slot_of(voxel);
        let Some(j) = self.slot.get_mut(h) else {
            self.terms.push((voxel, x));
            return;
        };
        match self.terms.get_mut(*j) {
            Some(t) if t.0 == voxel => t.1 += x,
            _ => {
                *j = self.terms.len();
                self.terms.push((voxel, x));
            }
        }
    }

    /// Sorts the terms by range, each range's in their order (a counting sort).
    fn by_range(&mut self) {
        let (shift, n) = (self.shift, self.start.len() - 1);
        self.start.fill(0);
        for &(i, _) in &self.terms {
            self.start[(i >> shift) + 1] += 1;
        }
        for r in 0..n {
            self.start[r + 1] += self.start[r];
        }
        self.sorted.clear();
        self.sorted.resize(self.terms.len(), (0, 0.0));
        // `start[r]` as range r's cursor: afterwards it holds range r + 1's start.
        for &t in &self.terms {
            let r = t.0 >> shift;
            self.sorted[self.start[r]] = t;
            self.start[r] += 1;
        }
        self.start.copy_within(0..n, 1);
        self.start[0] = 0;
        self.terms.clear();
    }
    /// Range `r`'s terms, after [`Scatter::by_range`].
    #[inline(always)]
    fn range(&self, r: usize) -> &[(usize, f64)] {
        &self.sorted[self.start[r]..self.start[r + 1]]
    }
}

/// Gradient sums of one chunk of rays.
struct Accum {
    volume: Scatter,
    density: Vec<f64>,
    absorption: Vec<f64>,
    color: Vec<[f64; 3]>,
    scale: f64,
    /// Per TF interval, the dark flat segments' `(g^σ₀, g^σ₁)` so far: their TF gradients are
    /// linear in these, so they are added once per chunk ([`Accum::add_dark`]) instead of once
    /// per segment.
    dark: Vec<[f64; 2]>,
    /// The current ray's parts that wait for its L ([`RayParts`]).
    parts: RayParts,
}

impl Accum {
    fn new(voxels: usize, points: usize) -> Self {
        Accum {
            volume: Scatter::new(voxels),
            density: vec![0.0; points],
            absorption: vec![0.0; points],
            color: vec![[0.0; 3]; points],
            scale: 0.0,
            dark: vec![[0.0; 2]; points + 1],
            parts: RayParts::default(),
        }
    }
    /// Zero sums, the memory kept.
    fn clear(&mut self) {
        self.volume.terms.clear();
        self.density.fill(0.0);
        self.absorption.fill(0.0);
        self.color.fill([0.0; 3]);
        self.scale = 0.0;
        self.dark.fill([0.0; 2]);
    }
    /// Adds the dark segments' sums to the TF gradients (as `add_tf` would have, segment by
    /// segment: their `g^c` are 0) and clears them.
    fn add_dark(&mut self, tf: &TfParams<'_>) {
        for k in 0..self.dark.len() {
            let [gs0, gs1] = std::mem::take(&mut self.dark[k]);
            if gs0 != 0.0 || gs1 != 0.0 {
                add_tf(self, tf, k, tf.interior(k), [0.0; 3], (gs0, 0.0), (gs1, 0.0));
            }
        }
    }
    /// Adds `o`'s TF gradients (the voxels' are summed apart: [`sum_groups`]).
    fn add_tf(&mut self, o: &Accum) {
        for (a, b) in self.density.iter_mut().zip(&o.density) {
            *a += b;
        }
        for (a, b) in self.absorption.iter_mut().zip(&o.absorption) {
            *a += b;
        }
        for (a, b) in self.color.iter_mut().zip(&o.color) {
            for c in 0..3 {
                a[c] += b[c];
            }
        }
        self.scale += o.scale;
    }
}

/// One segment of a backward walk: where it lies in its cell, its cubic and TF interval, the
/// forward's result for it and the transmittance in front.
struct Seg<'a> {
    s0: f64,
    len: f64,
    k: usize,
    q: [f64; 4],
    iv: &'a Interval<f64>,
    r: SegmentResult<f64>,
    trans: f64,
    /// σ ≡ 0 on the segment (the forward skipped it).
    dark: bool,
    /// A run of dark cells inside one flat interval, given by its `(∫y, ∫y²)` (`y = v − d₀`)
    /// instead of a cubic.
    moments: Option<[f64; 2]>,
}

/// Space the backward walk leaps over (module docs): the cells whose values all lie in a TF
/// extrapolation interval `k` (0 or K) where σ ≡ 0 because that end point's absorption is 0.
/// There σ and c are constant and σ ≡ 0, so of all the gradients only ∂L/∂a at that end
/// point gets anything, `s·ℓ·(T (w·c + w_a) − R)` over a stretch of length `ℓ` (g^σ₀ of a dark
/// segment), and `T` and `R` are the same across a run of such cells: its length is all that
/// is needed, and the walk takes it from the gaps between the cells it visits.
struct Air {
    /// Per macro block: all its values in the interval.
    blocks: Vec<bool>,
    bdims: [usize; 3],
    /// The interval (0 or K).
    k: usize,
    /// Its end point: air is `hi < edge` (k = 0) or `lo > edge` (k = K).
    edge: f64,
}

impl Air {
    /// The dark extrapolation interval of `tf` over `vol`'s blocks, if there is one and the
    /// volume has no missing data (a NaN cell is skipped too, and is not air).
    fn new(vol: &Volume, tf: &TransferFunction, grid_nan: bool) -> Option<Air> {
        let (d, a) = (tf.density(), tf.absorption());
        let n = d.len();
        if grid_nan || n == 0 {
            return None;
        }
        let mg = vol.macro_grid();
        let (k, edge) = if a[0] == 0.0 {
            (0, d[0])
        } else if a[n - 1] == 0.0 {
            (n, d[n - 1])
        } else {
            return None;
        };
        let air = Air { blocks: Vec::new(), bdims: mg.bdims, k, edge };
        let blocks = mg.range.iter().map(|&(lo, hi)| air.is_air(lo, hi)).collect();
        Some(Air { blocks, ..air })
    }

    /// Whether values in `[lo, hi]` all lie in the interval (strictly inside: a value on the
    /// end point belongs to the next interval, whose σ need not be 0).
    #[inline(always)]
    fn is_air(&self, lo: f64, hi: f64) -> bool {
        if self.k == 0 {
            hi < self.edge
        } else {
            lo > self.edge
        }
    }
}

/// What the backward walk leaps over (module docs).
enum Leap {
    /// Nothing: every cell (`skip_empty` off, a check).
    Nothing,
    /// Air, each run of which the walk visits as one dark segment, by its length.
    Air(Air),
    /// Without the TF's gradients, the cells on whose values σ ≡ 0 and which touch no TF
    /// interval where σ has a slope (`closed`: the TF's support with its ends, whose
    /// emptiness test this is): there σ′ = 0, so neither the voxels nor the rays get anything
    /// through them, and they leave the transmittance and L alone. By their blocks and a cell
    /// mask of the test, as the forward skips its empty cells.
    Quiet { closed: TfTable<f64>, bdims: [usize; 3], blocks: Vec<bool>, mask: std::sync::Arc<CellMask> },
}

impl Leap {
    fn air(&self) -> Option<&Air> {
        match self {
            Leap::Air(a) => Some(a),
            _ => None,
        }
    }
}

/// Walks a ray's cells and segments front to back as [`crate::integrate`]'s split integrator
/// does (the same split points, results and early termination), through the cells it skips as
/// empty too except those `leap` leaps over: each run of air it visits as one dark segment of
/// interval `air.k` without a piece, quiet cells not at all; calls `visit` for every segment
/// of positive length. Returns the ray's premultiplied RGBA (the forward's: its compositing),
/// the transmittance where it ended and whether it ended early.
fn walk<'g, S: Voxel>(
    grid: &'g Grid<'g, S>,
    table: &TfTable<f64>,
    p: &RayParams<f64>,
    ray: &Ray<f64>,
    leap: &Leap,
    mut visit: impl FnMut(Option<&CellPiece<f64>>, &Seg<'_>),
) -> ([f64; 4], f64, bool) {
    let total = ray.t_exit - ray.t_enter;
    let tol_per_len = if total > 0.0 { p.quad_tolerance / total } else { p.quad_tolerance };
    let n_points = table.d.len();
    let mut acc = Composite::<f64>::new();
    let mut budget = RootBudget::new(table, p.root_tolerance);
    let no_result = SegmentResult { e: [0.0; 3], tau: 0.0, alpha: 0.0 };
    // Where the last visited piece ended (air lies between it and the next).
    let mut t_done = ray.t_enter;
    let air = leap.air();
    let gap = |from: f64, to: f64, trans: f64, visit: &mut dyn FnMut(Option<&CellPiece<f64>>, &Seg<'_>)| {
        if let Some(air) = air {
            let len = to - from;
            if len > 0.0 {
                let iv = &table.intervals[air.k];
                visit(
                    None,
                    &Seg { s0: 0.0, len, k: air.k, q: [0.0; 4], iv, r: no_result, trans, dark: true, moments: None },
                );
            }
        }
    };
    let empty = match leap {
        Leap::Nothing => None,
        Leap::Air(a) => Some(EmptySpace { bdims: a.bdims, empty: &a.blocks, cells: None }),
        Leap::Quiet { bdims, blocks, mask, .. } => {
            Some(EmptySpace { bdims: *bdims, empty: blocks, cells: Some(&**mask) })
        }
    };
    let skip = |lo: f64, hi: f64| match leap {
        Leap::Nothing => false,
        Leap::Air(a) => a.is_air(lo, hi),
        Leap::Quiet { closed, .. } => closed.empty_on(lo, hi),
    };
    // The interior intervals where σ ≡ 0 with both ends' absorption 0: a cell whose values lie
    // strictly inside one is one dark segment of it (`split_cell_in`'s whole cell), found from
    // its corner range alone (`for_cells_with`'s `whole`). The first few such intervals: any
    // others take the general path, which gives the same.
    let mut flat = [(0.0, 0.0, 0); 8];
    let mut n_flat = 0;
    for k in (1..n_points).filter(|&k| table.intervals[k].sigma_max == 0.0).take(flat.len()) {
        flat[n_flat] = (table.d[k - 1], table.d[k], k);
        n_flat += 1;
    }
    let flat = &flat[..n_flat];
    let flat_in = |lo: f64, hi: f64| flat.iter().find(|f| f.0 < lo && hi < f.1).map(|f| f.2);
    // Consecutive such cells of one interval are visited as one segment, by their length and
    // moments: across them σ ≡ 0 leaves the transmittance and L alone, so their gradients'
    // sums are linear in these (`(k, length, (∫y, ∫y²))`, visited before the next segment that
    // absorbs; air between changes nothing either).
    let mut run: Option<(usize, f64, [f64; 2])> = None;
    let flush = |run: &mut Option<(usize, f64, [f64; 2])>,
                 trans: f64,
                 visit: &mut dyn FnMut(Option<&CellPiece<f64>>, &Seg<'_>)| {
        if let Some((k, len, m)) = run.take() {
            let iv = &table.intervals[k];
            visit(None, &Seg { s0: 0.0, len, k, q: [0.0; 4], iv, r: no_result, trans, dark: true, moments: Some(m) });
        }
    };
    let finished = for_cells_with(grid, empty, ray, skip, flat_in, |piece, taken| {
        if air.is_some() {
            let t0 = piece.t0;
            gap(t_done, t0, acc.trans, &mut visit);
            t_done = t0 + piece.len;
        }
        // Taken whole by its corners, or a cubic's range inside such an interval.
        if let Some(k) = taken.or_else(|| flat_in(piece.lo, piece.hi)) {
            let c = &piece.cubic;
            let (m1, m2) = y_moments(&[c[0] - table.intervals[k].d0, c[1], c[2], c[3]], piece.len);
            match &mut run {
                Some((rk, len, m)) if *rk == k => {
                    *len += piece.len;
                    m[0] += m1;
                    m[1] += m2;
                }
                _ => {
                    flush(&mut run, acc.trans, &mut visit);
                    run = Some((k, piece.len, [m1, m2]));
                }
            }
            return true;
        }
        flush(&mut run, acc.trans, &mut visit);
        // The forward visits a cell unless its corner range or its cubic's range is empty.
        let (mut lo, mut hi) = (piece.corners[0], piece.corners[0]);
        for &c in &piece.corners[1..] {
            lo = fmin(lo, c);
            hi = fmax(hi, c);
        }
        let visited = !table.empty_on(lo, hi) && !table.empty_on(piece.lo, piece.hi);
        let mut exact = RootBudget::exact();
        let b = if visited {
            budget.in_front(acc.trans);
            &mut budget
        } else {
            &mut exact
        };
        let cubic = piece.cubic;
        split_cell_in(&cubic, piece.len, table, piece.lo, piece.hi, b, |s0, s1, k| {
            let len = s1 - s0;
            if len <= 0.0 {
                return true;
            }
            let iv = &table.intervals[k];
            let q = shift3(&cubic, s0);
            let dark = !visited || iv.sigma_max == 0.0;
            let constant = k == 0 || k == n_points;
            let r = if dark { no_result } else { segment(&q, len, iv, constant, p, tol_per_len * len / acc.trans) };
            visit(Some(piece), &Seg { s0, len, k, q, iv, r, trans: acc.trans, dark, moments: None });
            if dark {
                return true;
            }
            acc.segment(r.e, r.alpha);
            acc.trans >= p.ert
        })
    });
    flush(&mut run, acc.trans, &mut visit);
    if !finished {
        return (acc.rgba(), acc.trans, true);
    }
    gap(t_done, ray.t_exit, acc.trans, &mut visit);
    (acc.rgba(), acc.trans, false)
}

/// Monomials ψₘ(u) = (u/ℓ)ᵐ, m < NM, on a segment of length ℓ: every basis function φ of the
/// module docs is a polynomial of degree ≤ 4 in u (1, y and the corner weights are cubics, the
/// geometry's t·∇v a quartic), so its integrals `I`, `J` are combinations of the monomials'
/// (ten integrands per segment, whatever the number of parameters it touches; the same ones
/// with the rays' gradients or without, so the others keep their bits).
const NM: usize = 5;

/// `1/(m + 1)`, m < 7: multiplied where the per-segment sums would divide.
const RECIP: [f64; 7] = [1.0, 1.0 / 2.0, 1.0 / 3.0, 1.0 / 4.0, 1.0 / 5.0, 1.0 / 6.0, 1.0 / 7.0];

/// `(ψ(u), Ψ(u))` of [`NM`] on a segment of length `len`: `Ψₘ(u) = ∫₀ᵘ ψₘ = ℓ xᵐ⁺¹/(m + 1)`.
#[inline(always)]
fn monomials(len: f64) -> impl Fn(f64) -> ([f64; NM], [f64; NM]) {
    let inv = 1.0 / len;
    move |u| {
        let x = u * inv;
        let mut phi = [1.0; NM];
        for m in 1..NM {
            phi[m] = phi[m - 1] * x;
        }
        let big = std::array::from_fn(|m| len * phi[m] * x * RECIP[m]);
        (phi, big)
    }
}

/// A cubic in u as coefficients on the monomials ψ of a segment of length `len`.
#[inline(always)]
fn scaled(c: &[f64; 4], len: f64) -> [f64; NM] {
    [c[0], c[1] * len, c[2] * len * len, c[3] * len * len * len, 0.0]
}

/// `(∫₀ˡ y, ∫₀ˡ y²)` of a cubic `y` (coefficients in u) over `[0, len]`, in closed form, the
/// polynomials in ℓ by Estrin's scheme (a short dependency chain: one per dark segment).
#[inline(always)]
fn y_moments(y: &[f64; 4], len: f64) -> (f64, f64) {
    let l2 = len * len;
    let m1 = len * ((y[0] + y[1] * 0.5 * len) + (y[2] * RECIP[2] + y[3] * 0.25 * len) * l2);
    // y² = Σ sₚ uᵖ, p ≤ 6; ∫₀ˡ = Σ sₚ ℓᵖ⁺¹/(p + 1).
    let t = [
        y[0] * y[0],
        y[0] * y[1],
        (2.0 * y[0] * y[2] + y[1] * y[1]) * RECIP[2],
        (y[0] * y[3] + y[1] * y[2]) * 0.5,
        (2.0 * y[1] * y[3] + y[2] * y[2]) * RECIP[4],
        y[2] * y[3] * RECIP[2],
        y[3] * y[3] * RECIP[6],
    ];
    let m2 = ((t[0] + t[1] * len) + (t[2] + t[3] * len) * l2) + ((t[4] + t[5] * len) + t[6] * l2) * (l2 * l2);
    (m1, m2 * len)
}

/// The eight corner weights' cubics along a ray from `p` (cell-local) in direction `d`, corner
/// `x + 2y + 4z` (as [`cell_cubic`] orders them): each weight is a product of one linear factor
/// per axis, `x` or `1 − x`, so the eight share the four products over x and y.
#[inline(always)]
fn corner_cubics(p: [f64; 3], d: [f64; 3]) -> [[f64; 4]; 8] {
    let f = |a: usize| [[1.0 - p[a], -d[a]], [p[a], d[a]]];
    let (fx, fy, fz) = (f(0), f(1), f(2));
    let mut out = [[0.0; 4]; 8];
    for y in 0..2 {
        for x in 0..2 {
            let (a, b) = (fx[x], fy[y]);
            let q = [a[0] * b[0], a[0] * b[1] + a[1] * b[0], a[1] * b[1]];
            for (z, c) in fz.iter().enumerate() {
                out[x + 2 * y + 4 * z] =
                    [q[0] * c[0], q[0] * c[1] + q[1] * c[0], q[1] * c[1] + q[2] * c[0], q[2] * c[1]];
            }
        }
    }
    out
}

/// The TF's parameters in f64, as given.
struct TfParams<'a> {
    d: &'a [f64],
    a: &'a [f64],
    c: &'a [[f64; 3]],
    s: f64,
    /// Per interval `k` between two points ([`TfParams::interior`]; zeros elsewhere): `1/W`,
    /// σ′ = s(a_k − a_{k−1})/W and c′ = (c_k − c_{k−1})/W, once per call instead of per segment.
    slopes: Vec<Slopes>,
}

/// See [`TfParams::slopes`].
#[derive(Clone, Copy, Default)]
struct Slopes {
    inv_w: f64,
    ss: f64,
    sc: [f64; 3],
}

impl<'a> TfParams<'a> {
    fn new(tf: &'a TransferFunction) -> Self {
        let mut p =
            TfParams { d: tf.density(), a: tf.absorption(), c: tf.color(), s: tf.opacity_scale(), slopes: vec![] };
        p.slopes = (0..=p.d.len())
            .map(|k| {
                if !p.interior(k) {
                    return Slopes::default();
                }
                let inv_w = 1.0 / (p.d[k] - p.d[k - 1]);
                let ss = p.s * (p.a[k] - p.a[k - 1]) * inv_w;
                Slopes { inv_w, ss, sc: std::array::from_fn(|ch| (p.c[k][ch] - p.c[k - 1][ch]) * inv_w) }
            })
            .collect();
        p
    }
    /// Whether TF interval `k` lies between two points (not an extrapolation interval, not of
    /// zero width): there σ and c depend on both points.
    #[inline(always)]
    fn interior(&self, k: usize) -> bool {
        k > 0 && k < self.d.len() && self.d[k] > self.d[k - 1]
    }
}

/// What one ray's backward walk found besides the parameters' gradients: ∂L/∂o and ∂L/∂û
/// through the values along the ray (zero without geometry), the transmittance at the end
/// and whether the walk stopped early.
struct RayEnd {
    d_origin: [f64; 3],
    d_unit: [f64; 3],
    trans: f64,
    stopped: bool,
    /// The ray's premultiplied RGBA and `L = w · out`.
    rgba: [f64; 4],
    l_total: f64,
}

/// The integrals `[I.., J..]` of a segment (module docs) for basis functions `phis(u) =
/// (φ(u), Φ(u))`, the first `nb` of them, with `wc(u) = (w·c, (w·c)′)` and the segment's
/// transmittance `e_tau` = e^{−τ} (the forward's `1 − α`): by 4-point
/// Gauss–Legendre where σ ≡ 0 (`sigma` `None`: the integrands are polynomials of degree ≤ 7),
/// else by adaptive Gauss–Legendre 4/5 ([`adaptive_gauss45`]), `I` by parts: with
/// `(e^{−P})′ = −σ e^{−P}` and `Φ(0) = 0`,
/// `Iₘ = ∫ e^{−P} (w·c)(φₘ − σ Φₘ) = e^{−τ} (w·c)(ℓ) Φₘ(ℓ) − ∫ e^{−P} (w·c)′ Φₘ`, so every
/// integrand is `e^{−P}` times a polynomial of degree ≤ 7 (where it was 11), which both rules
/// integrate exactly, and `I` needs no quadrature where the colour is constant. The caller
/// tries [`product_integrals`] first.
#[inline(always)]
fn integrals<const B: usize, const K: usize>(
    phis: &impl Fn(f64) -> ([f64; B], [f64; B]),
    nb: usize,
    len: f64,
    wc: &impl Fn(f64) -> (f64, f64),
    sigma: Option<&SegmentSigma<f64>>,
    e_tau: f64,
    tol: f64,
    max_depth: u32,
) -> [f64; K] {
    let mut ij = [0.0; K];
    let Some(sigma) = sigma else {
        for &(x, gw) in &GAUSS4_UNIT {
            let u = x * len;
            let (phi, _) = phis(u);
            let c = wc(u).0;
            for m in 0..nb {
                ij[m] += gw * len * c * phi[m];
            }
        }
        return ij;
    };
    let g = |u: f64| -> [f64; K] {
        let e = (-sigma.depth(u)).exp();
        let sig = sigma.sigma(u);
        let (phi, big) = phis(u);
        let dc = e * wc(u).1;
        let es = e * sig;
        let mut out = [0.0; K];
        for m in 0..nb {
            out[m] = -dc * big[m];
            out[B + m] = es * phi[m];
        }
        out
    };
    // The values' rounding (asked for only where the rules' difference is that small): their
    // terms' size times a few ulp.
    let size = |u: f64| {
        let (phi, big) = phis(u);
        let (sig, dc) = (sigma.sigma(u).abs(), wc(u).1.abs());
        (0..nb).fold(0.0f64, |m, i| m.max(dc * big[i].abs()).max(sig * phi[i].abs()))
    };
    let noise = || 8.0 * f64::EPSILON * size(0.0).max(size(0.5 * len)).max(size(len));
    let mut ij: [f64; K] = adaptive_gauss45(&g, len, tol, &noise, max_depth);
    let (_, big) = phis(len);
    let end = e_tau * wc(len).0;
    for m in 0..nb {
        ij[m] += end * big[m];
    }
    ij
}

/// `Λᵢⱼ = ∫₀¹ Lᵢ(x) xʲ dx` for the Lagrange basis `Lᵢ` of [`GAUSS5_UNIT_NODES`], j ≤ 7 (rounded
/// to f64; for j ≤ 5 the Gauss weights times `xᵢʲ`).
const PRODUCT_WEIGHTS: [[f64; 8]; 5] = [
    [
        0.118_463_442_528_094_54,
        0.005_557_129_214_311_027,
        0.000_260_685_359_512_705_8,
        1.222_877_029_550_841_3e-05,
        5.736_525_565_526_444e-07,
        2.691_008_561_672_418e-08,
        2.625_547_270_376_082_4e-05,
        7.999_427_729_572_495e-05,
    ],
    [
        0.239_314_335_249_683_24,
        0.055_225_455_124_693_075,
        0.012_744_121_201_713_617,
        0.002_940_901_525_161_838,
        0.000_678_658_154_909_596_1,
        0.000_156_610_783_218_915_02,
        -3.821_391_703_766_216_5e-05,
        -0.000_231_881_223_095_837_43,
    ],
    [
        0.284_444_444_444_444_44,
        0.142_222_222_222_222_22,
        0.071_111_111_111_111_11,
        0.035_555_555_555_555_556,
        0.017_777_777_777_777_778,
        0.008_888_888_888_888_889,
        0.004_540_644_540_644_54,
        0.002_558_922_558_922_558_8,
    ],
    [
        0.239_314_335_249_683_24,
        0.184_088_880_124_990_17,
        0.141_607_546_202_010_71,
        0.108_929_431_955_583_02,
        0.083_792_294_015_454_89,
        0.064_455_936_383_064_71,
        0.049_507_385_731_285_07,
        0.037_859_734_010_224_18,
    ],
    [
        0.118_463_442_528_094_54,
        0.112_906_313_313_783_52,
        0.107_609_869_458_985_2,
        0.102_561_882_193_404_08,
        0.097_750_696_399_301_19,
        0.093_165_203_701_408_53,
        0.088_821_071_029_547_16,
        0.084_733_230_376_653_38,
    ],
];
/// `∫₀¹ |Πᵢ (x − xᵢ)| dx` over [`GAUSS5_UNIT_NODES`] (1.02875…e−3), rounded up.
const PRODUCT_OMEGA: f64 = 1.03e-3;

/// σ and `(w·c)′` of a segment in x = u/ℓ, lowest degree first.
#[inline(always)]
fn product_coefficients(len: f64, dwc: &[f64; 3], sigma: &SegmentSigma<f64>) -> ([f64; 4], [f64; 3]) {
    let sg = &sigma.sg;
    ([sg[0], sg[1] * len, sg[2] * len * len, sg[3] * len * len * len], [dwc[0], dwc[1] * len, dwc[2] * len * len])
}

/// A bound on the error of each of [`product_integrals`]' ten integrals, from σ (`b`) and
/// `(w·c)′` (`a`) in x = u/ℓ ([`product_coefficients`]).
#[inline(always)]
fn product_error_bound(len: f64, b: &[f64; 4], a: &[f64; 3]) -> f64 {
    let ab = b.map(f64::abs);
    // ℓᵏ⁺¹ max |σ⁽ᵏ⁾| ≤ ℓ Σⱼ |bⱼ| j!/(j − k)!.
    let s = [
        len * (ab[0] + ab[1] + ab[2] + ab[3]),
        len * (ab[1] + 2.0 * ab[2] + 3.0 * ab[3]),
        len * (2.0 * ab[2] + 6.0 * ab[3]),
        len * 6.0 * ab[3],
    ];
    // ℓ⁵ max |e^{−P}⁽⁵⁾| ≤ Y₅(s₀, s₁, s₂, s₃, 0) (σ⁗ = 0).
    let y5 = s[0].powi(5)
        + 10.0 * s[0].powi(3) * s[1]
        + 15.0 * s[0] * s[1] * s[1]
        + 10.0 * s[0] * s[0] * s[2]
        + 10.0 * s[1] * s[2]
        + 5.0 * s[0] * s[3];
    // Each moment ∫₀ˡ e^{−P} xʲ du is off by at most ℓ·Y₅/5!·Ω; an integral by that times its
    // polynomial's coefficient sum (C: Σ|bⱼ|; D: ℓ/(m + 1) Σ|aⱼ|). Twice it, for the rounding
    // of the bound's own terms.
    let moment_err = len * y5 * (PRODUCT_OMEGA / 120.0);
    let scale = (ab[0] + ab[1] + ab[2] + ab[3]).max(len * (a[0].abs() + a[1].abs() + a[2].abs()));
    2.0 * moment_err * scale
}

/// The ten integrals of [`integrals`] for the monomials of [`NM`] where σ > 0, by product
/// integration (Davis & Rabinowitz, *Methods of Numerical Integration*, §2.11): e^{−P} is
/// replaced by its quartic interpolant at five Gauss nodes, whose products with the
/// polynomials (degree ≤ 7) are integrated exactly, so five exponentials give all ten, against
/// nine for one panel of [`adaptive_gauss45`]. The interpolation error is
/// `e^{−P}⁽⁵⁾(ξ)/5! · Π(u − uᵢ)` (Cauchy's remainder) and `e^{−P}⁽⁵⁾ = e^{−P} Y₅(−σ, −σ′, …)`
/// (Faà di Bruno, `Y₅` the complete Bell polynomial; e^{−P} ≤ 1 as σ ≥ 0), so bounding σ's
/// derivatives by its coefficients bounds every integral's error a priori. `None` where that
/// bound exceeds `tol` (the caller then refines adaptively) or is not finite. `dwc`: `(w·c)′` in
/// u, lowest degree first; `wc_end`: `(w·c)(ℓ)`.
#[inline(always)]
fn product_integrals(
    len: f64,
    dwc: &[f64; 3],
    wc_end: f64,
    sigma: &SegmentSigma<f64>,
    e_tau: f64,
    tol: f64,
) -> Option<[f64; 2 * NM]> {
    let (b, a) = product_coefficients(len, dwc, sigma);
    // A bound that is NaN (from NaN data or tolerance) takes the adaptive rule too.
    if product_error_bound(len, &b, &a).partial_cmp(&tol) != Some(std::cmp::Ordering::Less) {
        return None;
    }
    let e: [f64; 5] = std::array::from_fn(|i| (-sigma.depth(GAUSS5_UNIT_NODES[i] * len)).exp());
    let mm: [f64; 8] = std::array::from_fn(|j| len * (0..5).map(|i| e[i] * PRODUCT_WEIGHTS[i][j]).sum::<f64>());
    let mut ij = [0.0; 2 * NM];
    for m in 0..NM {
        let scale_m = len * RECIP[m];
        let d = a[0] * mm[m + 1] + a[1] * mm[m + 2] + a[2] * mm[m + 3];
        ij[m] = scale_m * (e_tau * wc_end - d);
        ij[NM + m] = b[0] * mm[m] + b[1] * mm[m + 1] + b[2] * mm[m + 2] + b[3] * mm[m + 3];
    }
    Some(ij)
}

/// Adds a segment's TF gradients (the module docs' table) from its `(g^σ₀, g^c₀)` and, in an
/// interior interval `k`, `(g^σ₁, g^c₁)`; returns that interval's σ′ (`ss`, scaled by s) and `w·c′`
/// (0 outside one), which the voxels' gradients take.
#[inline(always)]
fn add_tf(
    acc: &mut Accum,
    tf: &TfParams<'_>,
    k: usize,
    interior: bool,
    wrgb: [f64; 3],
    (gs0, gc0): (f64, f64),
    (gs1, gc1): (f64, f64),
) -> (f64, f64) {
    let n = tf.d.len();
    if !interior {
        let i = if k == 0 { 0 } else { n - 1 };
        acc.absorption[i] += tf.s * gs0;
        acc.scale += tf.a[i] * gs0;
        for ch in 0..3 {
            acc.color[i][ch] += wrgb[ch] * gc0;
        }
        return (0.0, 0.0);
    }
    let (i0, i1) = (k - 1, k);
    let Slopes { inv_w, ss, sc } = tf.slopes[k];
    let (a0, a1) = (tf.a[i0], tf.a[i1]);
    let wsc_p = wrgb[0] * sc[0] + wrgb[1] * sc[1] + wrgb[2] * sc[2];
    acc.absorption[i0] += tf.s * (gs0 - inv_w * gs1);
    acc.absorption[i1] += tf.s * inv_w * gs1;
    acc.density[i0] += ss * (inv_w * gs1 - gs0) + wsc_p * (inv_w * gc1 - gc0);
    acc.density[i1] -= inv_w * (ss * gs1 + wsc_p * gc1);
    acc.scale += a0 * gs0 + (a1 - a0) * inv_w * gs1;
    for ch in 0..3 {
        acc.color[i0][ch] += wrgb[ch] * (gc0 - inv_w * gc1);
        acc.color[i1][ch] += wrgb[ch] * inv_w * gc1;
    }
    (ss, wsc_p)
}

/// The parts of one ray's gradients that are proportional to its `L = w · out`, which the walk
/// knows only at its end: the radiance behind segment `j` is `Rⱼ = L − L_prefix`, so every
/// `g^σ` is `a − L·b` with `a` and `b` known at the segment (module docs). The `a` parts go
/// straight into the chunk's sums; these hold the `b` parts until `L` is known
/// ([`RayParts::settle`]). Kept per worker, cleared by each ray.
#[derive(Default)]
struct RayParts {
    /// Per TF interval, the `b` of `(g^σ₀, g^σ₁)`: the TF's gradients are linear in them, so
    /// they join the chunk's dark sums ([`Accum::dark`]) as `−L` times them.
    sums: Vec<[f64; 2]>,
    /// The intervals `sums` holds something for.
    touched: Vec<usize>,
    /// Voxel terms `(voxel, a, b)`, in the order made: the voxel gets `a − L·b`.
    voxels: Vec<(usize, f64, f64)>,
}

impl RayParts {
    #[inline(always)]
    fn add(&mut self, k: usize, b0: f64, b1: f64) {
        if self.sums.len() <= k {
            self.sums.resize(k + 1, [0.0; 2]);
        }
        let s = &mut self.sums[k];
        // Every segment adds its length (> 0), so a touched interval's sum never returns to 0.
        if *s == [0.0; 2] {
            self.touched.push(k);
        }
        s[0] += b0;
        s[1] += b1;
    }
    /// The ray's `L` known: its parts into `acc`, and cleared.
    fn settle(&mut self, l_total: f64, acc: &mut Accum) {
        for k in self.touched.drain(..) {
            let [b0, b1] = std::mem::take(&mut self.sums[k]);
            let d = &mut acc.dark[k];
            d[0] -= l_total * b0;
            d[1] -= l_total * b1;
        }
        for (i, a, b) in self.voxels.drain(..) {
            acc.volume.add(i, a - l_total * b);
        }
    }
}

/// One ray's forward and backward pass in one walk: adds its gradients to `acc` and returns
/// its premultiplied RGBA (the forward integrator's, bit for bit: the walk's segments and
/// compositing are its) with `L = w · out`. With `geo` (the world length from the world origin
/// to `ray.o`, the inverse spacing) also the gradient with respect to the ray's origin and unit
/// direction through the values along it.
#[allow(clippy::too_many_lines, clippy::too_many_arguments)]
fn ray_vjp<S: Voxel>(
    grid: &Grid<'_, S>,
    table: &TfTable<f64>,
    tf: &TfParams<'_>,
    p: &RayParams<f64>,
    ray: &Ray<f64>,
    w: [f64; 4],
    geo: Option<(f64, [f64; 3])>,
    leap: &Leap,
    wrt: Wrt,
    acc: &mut Accum,
) -> RayEnd {
    let mut parts = std::mem::take(&mut acc.parts);
    let total = ray.t_exit - ray.t_enter;
    let tol_per_len = if total > 0.0 { p.quad_tolerance / total } else { p.quad_tolerance };
    let wmax = w.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let n = tf.d.len();
    // L's part up to the segment's end.
    let mut prefix = 0.0;
    // ∂L/∂o and ∂L/∂û: the `a` and `b` parts (`RayParts`).
    let (mut d_origin, mut d_unit) = ([[0.0; 3]; 2], [[0.0; 3]; 2]);
    // The corner weights' cubics along the ray from the current cell's entry, the grid
    // gradient's (per axis) and the world length from the world origin to the cell's entry.
    let mut basis_cell = [usize::MAX; 3];
    let mut basis = [[0.0; 4]; 8];
    let mut grad = [[0.0; 4]; 3];
    let mut t_cell = 0.0;
    // The current cell's segments' β, summed (its voxel terms wait for the next cell).
    let mut beta_sum = [[0.0; 4]; 2];
    let mut beta_open = false;
    let (rgba, trans_end, stopped) = walk(grid, table, p, ray, leap, |piece, sg| {
        let Seg { s0, len, k, q, iv, r, trans, dark, moments } = *sg;
        let wa = w[3];
        let wrgb = [w[0], w[1], w[2]];
        if !dark {
            // The segment's share of L.
            prefix += trans * (wrgb[0] * r.e[0] + wrgb[1] * r.e[1] + wrgb[2] * r.e[2] + wa * r.alpha);
        }
        let interior = tf.interior(k);
        let constant = k == 0 || k == n;
        if !wrt.tf && (constant || (dark && iv.sigma_slope == 0.0)) {
            // Only the TF's parameters have a derivative here (σ′ = 0, module docs).
            return;
        }
        let y = [q[0] - iv.d0, q[1], q[2], q[3]];
        let wc0 = wrgb[0] * iv.color0[0] + wrgb[1] * iv.color0[1] + wrgb[2] * iv.color0[2];
        let wsc = wrgb[0] * iv.color_slope[0] + wrgb[1] * iv.color_slope[1] + wrgb[2] * iv.color_slope[2];
        if dark && iv.sigma_slope == 0.0 {
            // σ ≡ 0 and flat (both points' absorption 0, or s = 0): J = 0, ss = 0, and
            // Iₘ = ∫ w·c φₘ is a polynomial's integral, in closed form. Only the absorptions
            // and s get anything (module docs; the general path below gives the same to
            // rounding, by quadrature). `kc = trans·w_a − R` with `R = L − prefix`.
            let kc_a = trans * wa + prefix;
            let (m1, m2) = match moments {
                Some([m1, m2]) => (m1, m2),
                None if interior => y_moments(&y, len),
                None => (0.0, 0.0),
            };
            let sums = &mut acc.dark[k];
            sums[0] += trans * wc0 * len + len * kc_a + trans * wsc * m1;
            sums[1] += trans * (wc0 * m1 + wsc * m2) + kc_a * m1;
            parts.add(k, len, m1);
            return;
        }
        let dy = [y[1], 2.0 * y[2], 3.0 * y[3]];
        let wc = |u: f64| {
            if interior {
                (wc0 + wsc * eval3(&y, u), wsc * (dy[0] + u * (dy[1] + u * dy[2])))
            } else {
                (wc0, 0.0)
            }
        };
        let sigma = SegmentSigma::new(&q, iv, constant);
        let sigma = (!dark).then_some(&sigma);
        let tol = tol_per_len * len / trans * wmax.max(1.0);
        // [D₀..D₄, C₀..C₄]: the monomials' integrals (without the transmittance in front).
        let e_tau = if dark { 1.0 } else { 1.0 - r.alpha };
        let dwc = if interior { [wsc * dy[0], wsc * dy[1], wsc * dy[2]] } else { [0.0; 3] };
        let ij: [f64; 2 * NM] = match sigma.and_then(|sg| product_integrals(len, &dwc, wc(len).0, sg, e_tau, tol)) {
            Some(ij) => ij,
            None => integrals(&monomials(len), NM, len, &wc, sigma, e_tau, tol, p.max_depth),
        };
        let y_m = scaled(&y, len);
        // `kc = trans·w_a·e^{−τ} − R`, `R = L − prefix`: `kc_a − L`.
        let kc_a = trans * wa * e_tau + prefix;
        // g^σ and g^c of a basis function φ = Σ f_m ψ_m (module docs), g^σ's `a` part and its
        // `b` part. Ψₘ(ℓ) = ℓ/(m + 1), with the end's term in front.
        let ends_b: [f64; NM] = std::array::from_fn(|m| len * RECIP[m]);
        let ends_a: [f64; NM] = std::array::from_fn(|m| ends_b[m] * kc_a);
        let g_of = |f: &[f64; NM]| -> (f64, f64, f64) {
            let (mut i, mut j, mut end_a, mut end_b) = (0.0, 0.0, 0.0, 0.0);
            for m in 0..NM {
                i += f[m] * ij[m];
                j += f[m] * ij[NM + m];
                end_a += f[m] * ends_a[m];
                end_b += f[m] * ends_b[m];
            }
            (trans * i + end_a, trans * j, end_b)
        };
        let g0 = (trans * ij[0] + len * kc_a, trans * ij[NM]);
        let (g1, b1) = if interior {
            let (gs, gc, b) = g_of(&y_m);
            ((gs, gc), b)
        } else {
            ((0.0, 0.0), 0.0)
        };
        let (ss, wsc_p) = add_tf(acc, tf, k, interior, wrgb, g0, g1);
        parts.add(k, len, b1);
        if !interior {
            return;
        }
        if !(wrt.volume || geo.is_some()) {
            return;
        }
        let Some(piece) = piece else { return };
        // The cell's cubics, once per cell.
        if piece.cell != basis_cell {
            if beta_open {
                push_cell_terms(&mut parts.voxels, basis_cell, grid.dims, &basis, &beta_sum);
                beta_sum = [[0.0; 4]; 2];
                beta_open = false;
            }
            basis_cell = piece.cell;
            if wrt.volume {
                basis = corner_cubics(piece.local, ray.d);
            }
            if let Some((t_off, inv_spacing)) = geo {
                let c = &piece.corners;
                for (a, g) in grad.iter_mut().enumerate() {
                    // The trilinear derivative along axis a: the differences across it,
                    // interpolated (constant along a), in world units.
                    let bit = 1 << a;
                    let diff: [f64; 8] = std::array::from_fn(|j| (c[j | bit] - c[j & !bit]) * inv_spacing[a]);
                    *g = cell_cubic(&diff, piece.local, ray.d);
                }
                t_cell = t_off + piece.t0;
            }
        }
        if wrt.volume {
            // A corner's `ss·g^σ + (w·c′)·g^c` is linear in its weight's cubic `b` (from the
            // cell's entry): `Σⱼ bⱼ βⱼ`, with β that functional (`g_of` after `shift3` by s0
            // and `scaled`) taken once per segment, its `a` and `b` parts.
            let lm: [[f64; 2]; 4] = std::array::from_fn(|m| {
                let pw = len.powi(m as i32);
                [pw * (ss * (trans * ij[m] + ends_a[m]) + wsc_p * trans * ij[NM + m]), pw * ss * ends_b[m]]
            });
            let beta = |h: usize| {
                let l = |m: usize| lm[m][h];
                [
                    l(0),
                    l(1) + s0 * l(0),
                    l(2) + s0 * (2.0 * l(1) + s0 * l(0)),
                    l(3) + s0 * (3.0 * l(2) + s0 * (3.0 * l(1) + s0 * l(0))),
                ]
            };
            // Summed over the cell's segments: its corners' terms are linear in it.
            for (h, sum) in beta_sum.iter_mut().enumerate() {
                let be = beta(h);
                for m in 0..4 {
                    sum[m] += be[m];
                }
            }
            beta_open = true;
        }
        if geo.is_some() {
            // v moves with the ray: δv = ∇v·(δo + t δû) along it, t = t0 + u.
            let t0 = t_cell + s0;
            for a in 0..3 {
                let g = shift3(&grad[a], s0);
                let tg = [t0 * g[0], t0 * g[1] + g[0], t0 * g[2] + g[1], t0 * g[3] + g[2]];
                let mut tg = scaled(&tg, len);
                tg[4] = g[3] * len.powi(4);
                let term = |f: &[f64; NM]| {
                    let (gs, gc, b) = g_of(f);
                    (ss * gs + wsc_p * gc, ss * b)
                };
                let (oa, ob) = term(&scaled(&g, len));
                let (ua, ub) = term(&tg);
                d_origin[0][a] += oa;
                d_origin[1][a] += ob;
                d_unit[0][a] += ua;
                d_unit[1][a] += ub;
            }
        }
    });
    if beta_open {
        push_cell_terms(&mut parts.voxels, basis_cell, grid.dims, &basis, &beta_sum);
    }
    let l_total = (0..4).map(|c| w[c] * rgba[c]).sum::<f64>();
    debug_assert!(
        (prefix - l_total).abs() <= 1e-12 * (1.0 + w.iter().map(|x| x.abs()).sum::<f64>()),
        "the walk's loss {prefix} is not w · out = {l_total}"
    );
    parts.settle(l_total, acc);
    acc.parts = parts;
    let settle = |x: [[f64; 3]; 2]| -> [f64; 3] { std::array::from_fn(|a| x[0][a] - l_total * x[1][a]) };
    RayEnd { d_origin: settle(d_origin), d_unit: settle(d_unit), trans: trans_end, stopped, rgba, l_total }
}

/// A cell's voxel terms `(voxel, a, b)` from its corner weights' cubics `basis` and its
/// segments' summed functionals `beta` (`a` and `b` parts): `Σⱼ bⱼ βⱼ` per corner.
#[inline(always)]
fn push_cell_terms(
    voxels: &mut Vec<(usize, f64, f64)>,
    cell: [usize; 3],
    dims: [usize; 3],
    basis: &[[f64; 4]; 8],
    beta: &[[f64; 4]; 2],
) {
    let [nx, ny, _] = dims;
    let [cx, cy, cz] = cell;
    let base = cx + nx * (cy + ny * cz);
    let offsets = [0, 1, nx, nx + 1, nx * ny, nx * ny + 1, nx * ny + nx, nx * ny + nx + 1];
    for (b, off) in basis.iter().zip(offsets) {
        let dot = |be: &[f64; 4]| b[0] * be[0] + b[1] * be[1] + b[2] * be[2] + b[3] * be[3];
        voxels.push((base + off, dot(&beta[0]), dot(&beta[1])));
    }
}

/// Slots of [`Scatter::slot`] (a power of two): a few times a chunk's distinct voxels.
const SLOTS: usize = 1 << 12;

/// Rays per chunk: the unit of the threads' work, of the sums' order, of cancellation and of
/// progress.
const CHUNK: usize = 64;
/// Voxels held by dense groups' sums together at most (f64 each).
const GROUP_VOXELS: usize = 1 << 25;
/// Rays per dense group at least: each group's sum costs a pass over the whole volume.
const GROUP_RAYS: usize = 8192;
/// Dense groups of rays: at least [`MIN_GROUPS`] (else the volume's one sum takes each
/// chunk's sorted terms, which costs more memory traffic but any number of threads can share),
/// at most [`MAX_GROUPS`].
const MIN_GROUPS: usize = 8;
const MAX_GROUPS: usize = 16;
/// Chunks in flight per thread between two additions of sorted terms into the voxels' sum:
/// each holds its terms (about 10⁴ on a CT head at 512²), a few MB in all.
const WINDOW_PER_THREAD: usize = 8;

/// Gradients of `L = Σᵢ wᵢ · outᵢ` over world-space rays (as [`integrate_rays`] takes them)
/// for the cotangent `w` (one RGBA weight per ray), with the forward result: DESIGN §13.
///
/// Methods `split` and `reference` only (others: [`Error::InvalidArgument`] naming `method`),
/// unshaded (else naming `shading`). The gradient is of the exact integral, with quadrature to
/// the method's tolerance. The result is the same for any thread count. `ctrl` cancels and
/// reports progress: over the rays of the one walk that gives the forward result and the
/// gradients, or in f32 working precision over the forward's rays, then the walk's.
pub fn integrate_rays_vjp(
    vol: &Volume,
    tf: &TransferFunction,
    origins: &[[f64; 3]],
    directions: &[[f64; 3]],
    cotangent: &[[f64; 4]],
    opts: &RenderOptions,
    ctrl: &RenderControl<'_>,
) -> Result<Gradients> {
    integrate_rays_vjp_wrt(vol, tf, origins, directions, cotangent, opts, Wrt::ALL, ctrl)
}

/// [`integrate_rays_vjp`] for the parameter groups `wrt` only (the others come back empty);
/// the gradients it gives are bit-identical to [`integrate_rays_vjp`]'s.
#[allow(clippy::too_many_arguments)]
pub fn integrate_rays_vjp_wrt(
    vol: &Volume,
    tf: &TransferFunction,
    origins: &[[f64; 3]],
    directions: &[[f64; 3]],
    cotangent: &[[f64; 4]],
    opts: &RenderOptions,
    wrt: Wrt,
    ctrl: &RenderControl<'_>,
) -> Result<Gradients> {
    opts.validate()?;
    if !matches!(opts.method, Method::Split | Method::Reference) {
        return Err(invalid(
            "method",
            format!("{}: gradients are available for split and reference only", opts.method.name()),
        ));
    }
    if opts.shading.is_some() {
        return Err(invalid("shading", "gradients of shaded renders are not available"));
    }
    check_rays(origins, directions)?;
    if cotangent.len() != origins.len() {
        return Err(invalid("cotangent", format!("{} weights for {} rays", cotangent.len(), origins.len())));
    }
    if let Some(i) = cotangent.iter().position(|w| w.iter().any(|x| !x.is_finite())) {
        return Err(invalid("cotangent", format!("row {i} is {:?}: must be finite", cotangent[i])));
    }
    let n_rays = origins.len();
    if !(wrt.volume || wrt.tf || wrt.rays) {
        // Nothing to differentiate: the forward alone.
        let value = integrate_rays(vol, tf, origins, directions, opts, ctrl)?;
        return Ok(Gradients {
            value,
            volume: vec![],
            density: vec![],
            absorption: vec![],
            color: vec![],
            opacity_scale: 0.0,
            origins: vec![],
            directions: vec![],
        });
    }
    // The backward walk is the forward's, segment for segment, where the forward runs in f64:
    // one walk gives both (module docs). An f32 forward runs first, for `value`; the backward's
    // L is its own f64 walk's.
    let same_walk = opts.method == Method::Reference || opts.precision == Precision::F64;
    let forward = if same_walk {
        None
    } else {
        let forward_progress = |done: usize, _: usize| {
            if let Some(p) = ctrl.progress {
                p(done, 2 * n_rays);
            }
        };
        let forward_ctrl = RenderControl { cancel: ctrl.cancel, progress: Some(&forward_progress) };
        Some(integrate_rays(vol, tf, origins, directions, opts, &forward_ctrl)?)
    };
    let progress = if same_walk { (0, n_rays) } else { (n_rays, 2 * n_rays) };
    macro_rules! go {
        ($buf:expr) => {
            backward(vol, $buf.voxels(), tf, origins, directions, cotangent, wrt, opts, ctrl, progress)
        };
    }
    let (acc, volume, rays, walked) = with_pool(opts.threads, || match vol.data() {
        VolumeData::U8(b) => go!(b),
        VolumeData::U16(b) => go!(b),
        VolumeData::I16(b) => go!(b),
        VolumeData::F32(b) => go!(b),
        VolumeData::F64(b) => go!(b),
    })??;
    let value = forward.unwrap_or(walked);
    let tf_or_none = |v: Vec<f64>| if wrt.tf { v } else { Vec::new() };
    Ok(Gradients {
        value,
        volume,
        density: tf_or_none(acc.density),
        absorption: tf_or_none(acc.absorption),
        color: if wrt.tf { acc.color } else { Vec::new() },
        opacity_scale: if wrt.tf { acc.scale } else { 0.0 },
        origins: rays.iter().map(|r| r[0]).collect(),
        directions: rays.iter().map(|r| r[1]).collect(),
    })
}

/// ∂L/∂ one ray's origin and direction.
type RayGrad = [[f64; 3]; 2];

/// One ray of a chunk: its index, its gradient with respect to origin and direction (zero
/// without the rays'), its premultiplied RGBA.
type RayOut = (usize, RayGrad, [f64; 4]);

/// What [`backward`] gives: the summed gradients, the voxels', each ray's (origin,
/// direction) with `geometry` (else none), each ray's RGBA (the forward's, in f64).
type Backward = (Accum, Vec<f64>, Vec<RayGrad>, Vec<[f64; 4]>);

/// The backward pass over all rays, in groups (module docs): the summed gradients and, with
/// `geometry`, each ray's (origin, direction), else none.
fn backward<S: Voxel>(
    vol: &Volume,
    data: &[S],
    tf: &TransferFunction,
    origins: &[[f64; 3]],
    directions: &[[f64; 3]],
    cotangent: &[[f64; 4]],
    wrt: Wrt,
    opts: &RenderOptions,
    ctrl: &RenderControl<'_>,
    (progress_from, progress_total): (usize, usize),
) -> Result<Backward> {
    let grid = Grid { data, dims: vol.dims(), nan: vol.nan_count() > 0 };
    let table: TfTable<f64> = tf.table();
    let params: RayParams<f64> = opts.params(vol.min_spacing());
    let tfp = TfParams::new(tf);
    // Leaping is exact (Leap); `skip_empty = false` walks every cell, as a check.
    let leap = if !opts.skip_empty {
        Leap::Nothing
    } else if wrt.tf {
        Air::new(vol, tf, grid.nan).map_or(Leap::Nothing, Leap::Air)
    } else {
        let mut closed = table.clone();
        closed.support = table.support.iter().map(|&(lo, _, hi, _)| (lo, true, hi, true)).collect();
        let mg = vol.macro_grid();
        let blocks = mg.empty_blocks(&closed);
        let mask = vol.backward_mask(closed.empty_key(), || {
            CellMask::build::<f64, S>(&grid, &blocks, |lo, hi| closed.empty_on(lo, hi))
        });
        Leap::Quiet { closed, bdims: mg.bdims, blocks, mask }
    };
    let (origin, spacing, dims) = (vol.origin(), vol.spacing(), vol.dims());
    let (lo, hi) = vol.bounds();
    let inv_spacing = spacing.map(|x| 1.0 / x);
    let geometry = wrt.rays;
    let n_voxels = if wrt.volume { data.len() } else { 0 };
    let n_points = tfp.d.len();
    let n_rays = origins.len();
    let n_chunks = n_rays.div_ceil(CHUNK);
    let done = AtomicUsize::new(0);
    // The forward's empty space, for rays without a gradient (a mask the volume keeps, if any).
    let forward_masks = (opts.skip_empty && cotangent.iter().any(|w| w.iter().all(|&x| x == 0.0)))
        .then(|| tf_masks(vol, &grid, &table, false));
    let one = |i: usize, acc: &mut Accum| -> (RayGrad, [f64; 4]) {
        let w = cotangent[i];
        let (o_w, d_w) = (origins[i], directions[i]);
        let (o, d, unit) = grid_ray(origin, spacing, dims, o_w, d_w);
        let Some(ray) = Ray::clip(o, d, [0.0; 3], dims) else { return ([[0.0; 3]; 2], [0.0; 4]) };
        if w.iter().all(|&x| x == 0.0) {
            // No gradient: the forward alone, the forward integrator's (with its empty space).
            let empty = forward_masks.as_ref().map(|(b, c, _)| EmptySpace {
                bdims: vol.macro_grid().bdims,
                empty: b,
                cells: c.as_deref(),
            });
            return ([[0.0; 3]; 2], integrate_ray(&grid, &table, &params, empty, o, d));
        }
        if !geometry {
            let end = ray_vjp(&grid, &table, &tfp, &params, &ray, w, None, &leap, wrt, acc);
            return ([[0.0; 3]; 2], end.rgba);
        }
        // The box's entry and exit in world length from the world origin, and the faces that
        // set them (the ray is moved to its entry when it starts outside: grid_ray).
        let (mut t_in, mut a_in, mut t_out, mut a_out) = (f64::NEG_INFINITY, 3, f64::INFINITY, 3);
        for a in 0..3 {
            if unit[a] != 0.0 {
                let (t1, t2) = ((lo[a] - o_w[a]) / unit[a], (hi[a] - o_w[a]) / unit[a]);
                if t1.min(t2) > t_in {
                    (t_in, a_in) = (t1.min(t2), a);
                }
                if t1.max(t2) < t_out {
                    (t_out, a_out) = (t1.max(t2), a);
                }
            }
        }
        let t_off = t_in.max(0.0);
        let geo = Some((t_off, inv_spacing));
        let end = ray_vjp(&grid, &table, &tfp, &params, &ray, w, geo, &leap, wrt, acc);
        let l_total = end.l_total;
        let (mut d_o, mut d_u) = (end.d_origin, end.d_unit);
        let radiance = |v: f64| {
            let (sigma, c) = table.eval(v);
            (sigma, w[0] * c[0] + w[1] * c[1] + w[2] * c[2] + w[3])
        };
        // The ends move with the ray: dL/dt_exit = T_end σ (w·c + w_a) there (unless the ray
        // ended early), dL/dt_enter = −σ (w·c + w_a − L) where it enters from outside; a face
        // time t = (face − o_a)/û_a has ∂t/∂o_a = −1/û_a, ∂t/∂û_a = −t/û_a.
        if !end.stopped && a_out < 3 {
            let p: [f64; 3] = std::array::from_fn(|a| ray.o[a] + ray.t_exit * ray.d[a]);
            let (sigma, wc) = radiance(grid.sample(p));
            let b = end.trans * sigma * wc;
            d_o[a_out] -= b / unit[a_out];
            d_u[a_out] -= b * (t_off + ray.t_exit) / unit[a_out];
        }
        if t_in > 0.0 && a_in < 3 {
            let (sigma, wc) = radiance(grid.sample(ray.o));
            let b = -sigma * (wc - l_total);
            d_o[a_in] -= b / unit[a_in];
            d_u[a_in] -= b * t_in / unit[a_in];
        }
        // û = d/|d|: ∂L/∂d = (I − û ûᵀ) ∂L/∂û / |d|.
        let len = (d_w[0] * d_w[0] + d_w[1] * d_w[1] + d_w[2] * d_w[2]).sqrt();
        let along = d_u[0] * unit[0] + d_u[1] * unit[1] + d_u[2] * unit[2];
        ([d_o, std::array::from_fn(|a| (d_u[a] - along * unit[a]) / len)], end.rgba)
    };
    // One chunk's sums into `acc` and `rays` (cleared, their memory kept): its TF gradients and
    // voxel terms, its rays' gradients and results.
    let chunk_sums = |chunk: usize, (acc, rays): &mut (Accum, Vec<RayOut>)| -> Result<()> {
        if ctrl.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Err(Error::Cancelled);
        }
        acc.clear();
        rays.clear();
        let range = chunk * CHUNK..((chunk + 1) * CHUNK).min(n_rays);
        let count = range.len();
        for i in range {
            let (r, rgba) = one(i, acc);
            rays.push((i, r, rgba));
        }
        acc.add_dark(&tfp);
        if n_voxels > 0 && acc.volume.dense.is_empty() {
            acc.volume.by_range();
        }
        let now = done.fetch_add(count, Ordering::Relaxed) + count;
        if let Some(p) = ctrl.progress {
            p(progress_from + now, progress_total);
        }
        Ok(())
    };
    // The voxels' sums: dense per group when the volume is small (the groups from the
    // problem's size: each takes every `groups`-th chunk), else sorted terms per chunk added
    // into one sum window after window (each window's chunks in parallel). Either way every
    // voxel's sum and the TF's (chunk after chunk) are taken in an order that does not depend
    // on the thread count.
    let groups = (GROUP_VOXELS / n_voxels.max(1)).min(MAX_GROUPS).min(n_rays.div_ceil(GROUP_RAYS)).max(1);
    let dense = n_voxels > 0 && groups >= MIN_GROUPS;
    let zeros = |n: usize| {
        // Zeroed by writing, not `vec!`'s lazily zeroed pages: an addition's read would map
        // the shared zero page and its write then fault again.
        let mut v = Vec::with_capacity(n);
        v.resize(n, 0.0);
        v
    };
    let mut sum = Accum::new(0, n_points);
    let mut per_ray = vec![[[0.0; 3]; 2]; if geometry { n_rays } else { 0 }];
    let mut values = vec![[0.0; 4]; n_rays];
    let mut take = |sum: &mut Accum, acc: &Accum, rays: &[RayOut]| {
        sum.add_tf(acc);
        for &(i, r, rgba) in rays {
            if geometry {
                per_ray[i] = r;
            }
            values[i] = rgba;
        }
    };
    if dense {
        type Part = (Vec<f64>, Vec<(Accum, Vec<RayOut>)>);
        let parts: Vec<Part> = (0..groups)
            .into_par_iter()
            .with_max_len(1)
            .map(|g| {
                let mut volume = zeros(n_voxels);
                let mut chunks = Vec::new();
                for chunk in (g..n_chunks).step_by(groups) {
                    let mut buf = (Accum::new(0, n_points), Vec::new());
                    buf.0.volume.dense = std::mem::take(&mut volume);
                    chunk_sums(chunk, &mut buf)?;
                    volume = std::mem::take(&mut buf.0.volume.dense);
                    chunks.push(buf);
                }
                Ok((volume, chunks))
            })
            .collect::<Result<_>>()?;
        // The TF's chunk after chunk: chunk `c` is group `c % groups`'s `c / groups`-th.
        for c in 0..n_chunks {
            let (acc, rays) = &parts[c % groups].1[c / groups];
            take(&mut sum, acc, rays);
        }
        let mut parts = parts.into_iter().map(|(v, _)| v);
        let mut volume = parts.next().unwrap_or_default();
        let rest: Vec<Vec<f64>> = parts.collect();
        const BLOCK: usize = 1 << 15;
        volume.par_chunks_mut(BLOCK).enumerate().for_each(|(b, out)| {
            let (from, n) = (b * BLOCK, out.len());
            for part in &rest {
                for (a, x) in out.iter_mut().zip(&part[from..from + n]) {
                    *a += x;
                }
            }
        });
        return Ok((sum, volume, per_ray, values));
    }
    let window = if n_voxels == 0 { n_chunks } else { WINDOW_PER_THREAD * rayon::current_num_threads() }.max(1);
    let mut volume = zeros(n_voxels);
    let shift = Scatter::shift_for(n_voxels);
    let mut bufs: Vec<(Accum, Vec<RayOut>)> = Vec::new();
    for from in (0..n_chunks).step_by(window) {
        let m = window.min(n_chunks - from);
        bufs.resize_with(m, || (Accum::new(n_voxels, n_points), Vec::new()));
        let parts = &mut bufs[..m];
        // The unsorted terms in a buffer per worker, not per chunk: only the sorted ones wait.
        parts.par_iter_mut().enumerate().with_max_len(1).try_for_each_init(Vec::new, |terms, (j, buf)| {
            std::mem::swap(&mut buf.0.volume.terms, terms);
            let r = chunk_sums(from + j, buf);
            std::mem::swap(&mut buf.0.volume.terms, terms);
            r
        })?;
        let parts = &bufs[..m];
        if n_voxels > 0 {
            volume.par_chunks_mut(1 << shift).enumerate().for_each(|(r, out)| {
                let base = r << shift;
                for (acc, _) in parts {
                    for &(i, x) in acc.volume.range(r) {
                        out[i - base] += x;
                    }
                }
            });
        }
        for (acc, rays) in parts {
            take(&mut sum, acc, rays);
        }
    }
    Ok((sum, volume, per_ray, values))
}

/// [`integrate_rays_vjp`] over the pixel rays of `cam` ([`Camera::ray`], the rays [`render()`]
/// traces): `cotangent` holds one RGBA weight per pixel, row after row from the top
/// (`height × width`), and `value` is the image in f64 (the render's before its f32 rounding).
///
/// [`render()`]: crate::render()
pub fn render_vjp(
    vol: &Volume,
    tf: &TransferFunction,
    cam: &Camera,
    cotangent: &[[f64; 4]],
    opts: &RenderOptions,
    ctrl: &RenderControl<'_>,
) -> Result<Gradients> {
    render_vjp_wrt(vol, tf, cam, cotangent, opts, Wrt::ALL, ctrl)
}

/// [`render_vjp`] for the parameter groups `wrt` only (the others come back empty, the rays'
/// always); the gradients it gives are bit-identical to [`render_vjp`]'s.
pub fn render_vjp_wrt(
    vol: &Volume,
    tf: &TransferFunction,
    cam: &Camera,
    cotangent: &[[f64; 4]],
    opts: &RenderOptions,
    wrt: Wrt,
    ctrl: &RenderControl<'_>,
) -> Result<Gradients> {
    let (w, h) = (cam.width(), cam.height());
    if cotangent.len() != w * h {
        return Err(invalid(
            "cotangent",
            format!("{} weights for a {w}×{h} image (give height × width × 4)", cotangent.len()),
        ));
    }
    let (origins, directions): (Vec<[f64; 3]>, Vec<[f64; 3]>) = (0..w * h).map(|i| cam.ray(i % w, i / w)).unzip();
    integrate_rays_vjp_wrt(vol, tf, &origins, &directions, cotangent, opts, Wrt { rays: false, ..wrt }, ctrl)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corner_cubics_are_the_one_hot_cell_cubics() {
        // Entry points on faces and inside, directions of every sign (and a zero component).
        let cases = [
            ([0.0, 0.3, 1.0], [0.7, -0.2, 0.0]),
            ([0.25, 0.5, 0.125], [-1.5, 0.75, 2.0]),
            ([1.0, 0.0, 0.6], [0.1, 0.9, -0.4]),
        ];
        for (p, d) in cases {
            let got = corner_cubics(p, d);
            for (i, g) in got.iter().enumerate() {
                let e: [f64; 8] = std::array::from_fn(|j| if j == i { 1.0 } else { 0.0 });
                let want = cell_cubic(&e, p, d);
                for m in 0..4 {
                    assert!(
                        (g[m] - want[m]).abs() <= 4.0 * f64::EPSILON,
                        "corner {i} coefficient {m}: {g:?} against {want:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn y_moments_are_the_integrals_of_y_and_its_square() {
        // Against 4-point Gauss–Legendre, exact for y² (degree 6).
        for (i, len) in [0.03, 0.4, 1.0, 1.7].into_iter().enumerate() {
            let y = [0.3 - 0.2 * i as f64, 1.1, -2.5 + i as f64, 0.9];
            let (m1, m2) = y_moments(&y, len);
            let (mut w1, mut w2) = (0.0, 0.0);
            for &(x, w) in &GAUSS4_UNIT {
                let v = eval3(&y, x * len);
                w1 += w * len * v;
                w2 += w * len * v * v;
            }
            assert!(
                (m1 - w1).abs() <= 1e-14 * (1.0 + w1.abs()) && (m2 - w2).abs() <= 1e-14 * (1.0 + w2),
                "{len}: {m1} {m2} against {w1} {w2}"
            );
        }
    }

    #[test]
    fn product_weights_integrate_the_interpolants_exactly() {
        // Σᵢ xᵢᵏ Λᵢⱼ = ∫₀¹ xᵏ⁺ʲ = 1/(k + j + 1) for k ≤ 4 (the interpolant of xᵏ is xᵏ), j ≤ 7.
        for k in 0..5 {
            for j in 0..8 {
                let got: f64 = (0..5).map(|i| GAUSS5_UNIT_NODES[i].powi(k) * PRODUCT_WEIGHTS[i][j]).sum();
                let want = 1.0 / (k as usize + j + 1) as f64;
                assert!((got - want).abs() <= 1e-15, "x^{k} against x^{j}: {got} against {want}");
            }
        }
    }

    #[test]
    fn product_integrals_are_within_their_bound() {
        // Random segments: σ ≥ 0 a cubic, (w·c)′ a quadratic, lengths 0.05–2, optical depths
        // from 10⁻³ to about 10; the adaptive rule at 10⁻¹⁵ is the reference.
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut worst, mut largest_err) = (0.0f64, 0.0f64);
        for case in 0..3000 {
            let len = 0.05 + 1.95 * next();
            let size = 10f64.powf(-3.0 + 4.0 * next()) / len;
            let c: [f64; 4] = std::array::from_fn(|_| 2.0 * next() - 1.0);
            let cubic = |x: f64| ((c[3] * x + c[2]) * x + c[1]) * x + c[0];
            let min = (0..=400).map(|i| cubic(f64::from(i) / 400.0)).fold(f64::INFINITY, f64::min);
            // Lifted to ≥ 0 on [0, ℓ] with a margin for the grid.
            let c0 = c[0] - min + 0.05;
            let sg = [size * c0, size * c[1] / len, size * c[2] / (len * len), size * c[3] / (len * len * len)];
            let sigma = SegmentSigma { sg };
            let dwc: [f64; 3] = std::array::from_fn(|j| (2.0 * next() - 1.0) / len.powi(j as i32 + 1));
            let wc_end = 2.0 * next() - 1.0;
            let wc = |u: f64| {
                let prim = |t: f64| t * (dwc[0] + t * (dwc[1] / 2.0 + t * dwc[2] / 3.0));
                (wc_end + prim(u) - prim(len), dwc[0] + u * (dwc[1] + u * dwc[2]))
            };
            let e_tau = (-sigma.depth(len)).exp();
            let want: [f64; 2 * NM] = integrals(&monomials(len), NM, len, &wc, Some(&sigma), e_tau, 1e-15, 40);
            let got = product_integrals(len, &dwc, wc_end, &sigma, e_tau, f64::INFINITY).unwrap();
            let (b, a) = product_coefficients(len, &dwc, &sigma);
            let bound = product_error_bound(len, &b, &a);
            for k in 0..2 * NM {
                let err = (got[k] - want[k]).abs();
                let slack = 1e-14 * (1.0 + want[k].abs());
                assert!(
                    err <= bound + slack,
                    "case {case}, integral {k}: error {err:e} above the bound {bound:e} (ℓ {len}, σ {sg:?})"
                );
                largest_err = largest_err.max(err);
                if err > 1e-12 {
                    worst = worst.max(err / bound);
                }
            }
        }
        // The cases reach errors well above rounding, and there the bound is within four orders
        // of magnitude of the error (about 10³ above it at worst: the price of a bound a priori).
        assert!(largest_err > 1e-6, "largest error {largest_err:e}");
        assert!(worst > 1e-4, "error / bound at most {worst:e}");
    }

    #[test]
    fn product_integrals_take_the_tolerance_or_leave_it() {
        // A gentle segment is taken at a tolerance its bound meets; a steep one (τ ≈ 20) is left
        // to the adaptive rule.
        let gentle = SegmentSigma { sg: [0.05, 0.01, -0.002, 0.0003] };
        let steep = SegmentSigma { sg: [2.0, 8.0, -3.0, 0.5] };
        let dwc = [0.3, -0.1, 0.02];
        assert!(product_integrals(1.0, &dwc, 0.5, &gentle, (-gentle.depth(1.0)).exp(), 1e-6).is_some());
        assert!(product_integrals(1.7, &dwc, 0.5, &steep, (-steep.depth(1.7)).exp(), 1e-6).is_none());
        assert!(product_integrals(1.0, &dwc, 0.5, &gentle, (-gentle.depth(1.0)).exp(), f64::NAN).is_none());
    }

    #[test]
    fn monomials_and_their_integrals() {
        // ψ(u) = (u/ℓ)ᵐ and Ψ = ∫ψ; a cubic on them is the cubic.
        let (len, u) = (1.7, 0.9);
        let (phi, big) = monomials(len)(u);
        for m in 0..NM {
            let x = u / len;
            assert!((phi[m] - x.powi(m as i32)).abs() < 1e-15);
            assert!((big[m] - len * x.powi(m as i32 + 1) / (m + 1) as f64).abs() < 1e-15);
        }
        let c = [0.3, -1.0, 2.0, 0.5];
        let f = scaled(&c, len);
        let got: f64 = (0..NM).map(|m| f[m] * phi[m]).sum();
        assert!((got - eval3(&c, u)).abs() < 1e-14);
    }
}
