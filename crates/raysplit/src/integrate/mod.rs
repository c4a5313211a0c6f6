//! Per-ray integrators of the emission–absorption model (DESIGN §1, §5, §6): analytic ray
//! splitting and constant stepping, generic over the voxel type and the working precision.

use crate::accel::{EmptySpace, SkippingWalk};
use crate::grid::{Grid, Voxel};
use crate::poly::{cubic_range, deriv3, eval3, monotone_pieces, monotone_root_within, shift3, RootStop};
use crate::real::{fmax, fmin, Real};
use crate::tf::{count_le, count_lt, Interval, TfTable};
use crate::traversal::{box_interval, CellSegment, CellWalk};

mod cell;
mod quadrature;
mod segment;

pub use cell::*;
pub(crate) use quadrature::*;
pub use segment::*;

thread_local! {
    /// Empty cells this thread's rays have tested by their corners for want of a cell mask: the
    /// work a mask would have saved (read per tile by the renderer, to decide when one pays).
    static UNMASKED_EMPTY: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// How many empty cells this thread's rays have tested by their corners so far (no cell mask).
pub(crate) fn unmasked_empty_cells() -> u64 {
    UNMASKED_EMPTY.with(std::cell::Cell::get)
}

/// Quadrature of the emission on each split segment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quadrature {
    /// Composite Simpson with `n` sub-intervals (rounded up to even); the paper uses 10.
    Simpson(usize),
    /// Adaptive quadrature to the per-segment share of the tolerance: by parts, one sample per
    /// panel with the integrand's end derivatives (`adaptive_hermite`); the direct integrand
    /// and shaded split (no by-parts form) under adaptive Simpson.
    Adaptive,
}

/// Which integrand the quadrature sees (DESIGN §6.5).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Emission {
    /// Integration by parts: `E = c(0)·α + c′_v ∫ v′(u) (e^{−P(u)} − e^{−τ}) du`, exact where
    /// the colour is constant on the segment; only the colour's variation goes to quadrature.
    ByParts,
    /// The paper's form: quadrature of `σ(u) c(u) e^{−P(u)}` directly.
    Direct,
}

/// Everything a ray integrator needs besides the data, in working precision.
#[derive(Debug, Clone, Copy)]
pub struct RayParams<T> {
    /// Split (analytic) or constant stepping.
    pub stepping: bool,
    /// Segment quadrature (split only).
    pub quadrature: Quadrature,
    /// Integrand form (split only).
    pub emission: Emission,
    /// Absolute error share for quadrature, per channel and pixel.
    pub quad_tolerance: T,
    /// Absolute error share for the split points, per channel and pixel (0: roots to the last
    /// bit; see [`RootBudget`]).
    pub root_tolerance: T,
    /// Early ray termination: stop once transmittance falls below this.
    pub ert: T,
    /// Step in world length (stepping only).
    pub step: T,
    /// Bisection depth limit of the adaptive rule.
    pub max_depth: u32,
}

/// Premultiplied RGBA of one ray.
pub type Rgba<T> = [T; 4];

/// A ray in grid space over its part inside the box: `p(t) = o + t·d` with `o`, `d` in grid
/// units and `t` in world length (`d` is the unit world direction divided by the spacing).
#[derive(Debug, Clone, Copy)]
pub struct Ray<T> {
    /// Origin (grid units).
    pub o: [T; 3],
    /// Direction (grid units per world length).
    pub d: [T; 3],
    /// Unit world direction (for shading).
    pub d_world: [T; 3],
    /// Box entry (`t ≥ 0`).
    pub t_enter: T,
    /// Box exit.
    pub t_exit: T,
}

impl<T: Real> Ray<T> {
    /// Clips `o + t·d` (±0 components normalised) to the closed box of `dims`; `None` if it misses.
    #[inline]
    pub fn clip(o: [T; 3], d: [T; 3], d_world: [T; 3], dims: [usize; 3]) -> Option<Self> {
        let d = d.map(|x| if x == T::zero() { T::zero() } else { x }); // −0.0 → +0.0
        let (t_enter, t_exit) = box_interval(o, d, dims)?;
        Some(Ray { o, d, d_world, t_enter, t_exit })
    }
}

/// Front-to-back compositing of premultiplied colour (DESIGN §6.6): colour `C`, opacity `A` and
/// the transmittance `T` in front of what comes next.
#[derive(Debug, Clone, Copy)]
pub struct Composite<T> {
    /// Premultiplied colour so far.
    pub rgb: [T; 3],
    /// Opacity so far (accumulated as `Σ T·α`, accurate where it is small).
    pub a: T,
    /// Transmittance in front.
    pub trans: T,
}

impl<T: Real> Composite<T> {
    /// Nothing composited yet.
    #[inline(always)]
    pub fn new() -> Self {
        Composite { rgb: [T::zero(); 3], a: T::zero(), trans: T::one() }
    }
    /// A segment with emission `e` (before the transmittance in front) and opacity
    /// `alpha = 1 − e^{−τ}` ([`Real::opacity`]: accurate for thin segments too).
    #[inline(always)]
    pub fn segment(&mut self, e: [T; 3], alpha: T) {
        for c in 0..3 {
            self.rgb[c] += self.trans * e[c];
        }
        let w = self.trans * alpha;
        self.a += w;
        self.trans -= w;
    }
    /// A sample of colour `c` (not premultiplied) with opacity `alpha`.
    #[inline(always)]
    pub fn sample(&mut self, c: [T; 3], alpha: T) {
        let w = self.trans * alpha;
        for k in 0..3 {
            self.rgb[k] += w * c[k];
        }
        self.a += w;
        self.trans -= w;
    }
    /// A step given as premultiplied RGBA.
    #[inline(always)]
    pub fn step(&mut self, rgba: Rgba<T>) {
        for c in 0..3 {
            self.rgb[c] += self.trans * rgba[c];
        }
        self.a += self.trans * rgba[3];
        self.trans *= T::one() - rgba[3];
    }
    /// The result.
    #[inline(always)]
    pub fn rgba(&self) -> Rgba<T> {
        [self.rgb[0], self.rgb[1], self.rgb[2], self.a]
    }
}

impl<T: Real> Default for Composite<T> {
    fn default() -> Self {
        Composite::new()
    }
}

/// Integrates one ray given in grid space (`o`, `d`: grid units, `t` in world length; `d` is
/// the world unit direction divided by the spacing). Returns premultiplied RGBA.
#[inline]
pub fn integrate_ray<T: Real, S: Voxel>(
    grid: &Grid<'_, S>,
    tf: &TfTable<T>,
    p: &RayParams<T>,
    empty: Option<EmptySpace<'_>>,
    o: [T; 3],
    d: [T; 3],
) -> Rgba<T> {
    let Some(ray) = Ray::clip(o, d, [T::zero(); 3], grid.dims) else {
        return [T::zero(); 4];
    };
    if p.stepping {
        stepping(grid, tf, p, &ray)
    } else {
        split(grid, tf, p, empty, &ray)
    }
}

/// A cell a ray crosses, with what the per-cell integrators need.
#[derive(Debug, Clone, Copy)]
pub struct CellPiece<T> {
    /// Cell index.
    pub cell: [usize; 3],
    /// The walk's ray parameter at the cell's entry (world length from the ray's origin).
    pub t0: T,
    /// Length of the ray inside the cell (world).
    pub len: T,
    /// Corner values `c[x + 2y + 4z]`.
    pub corners: [T; 8],
    /// Value range along the piece: the bounds of the cubic on `[0, len]` ([`cubic_range`]).
    pub lo: T,
    /// Upper end of the value range.
    pub hi: T,
    /// Cell-local entry point in `[0, 1]³`.
    pub local: [T; 3],
    /// `v(s)` from the cell entry ([`cell_cubic`]).
    pub cubic: [T; 4],
}

/// The cells of a ray over its `[t_enter, t_exit]` front to back, without zero-length pieces,
/// empty blocks and cells (`empty`), and cells whose value range `skip(lo, hi)` rejects: first
/// the corner range (before the cubic is formed; the cell mask holds that outcome when there is
/// one), then the range of the cubic along the ray, which is much tighter where the ray only
/// clips a cell's corner or runs along an isosurface.
#[inline]
pub fn cells<'a, T: Real, S: Voxel>(
    grid: &'a Grid<'a, S>,
    empty: Option<EmptySpace<'a>>,
    ray: &Ray<T>,
    skip: impl Fn(T, T) -> bool + 'a,
) -> impl Iterator<Item = CellPiece<T>> + 'a {
    let Ray { o, d, t_enter, t_exit, .. } = *ray;
    cells_along(grid, empty, CellWalk::new(o, d, grid.dims, t_enter, t_exit), d, skip)
}

/// [`cells`] along a given walk of direction `d` (a brick's: [`CellWalk::into_brick`]; its
/// cell-local points use the whole volume's cell positions, `cell + base`).
#[inline]
pub fn cells_along<'a, T: Real, S: Voxel>(
    grid: &'a Grid<'a, S>,
    empty: Option<EmptySpace<'a>>,
    walk: CellWalk<T>,
    d: [T; 3],
    skip: impl Fn(T, T) -> bool + 'a,
) -> impl Iterator<Item = CellPiece<T>> + 'a {
    let (o, base) = (walk.o, walk.base());
    // A cell mask holds the corner-range test's outcome for every cell already.
    let masked = empty.is_some_and(|e| e.cells.is_some());
    SkippingWalk::new(walk, empty)
        .filter_map(move |seg| piece_of(grid, &seg, o, base, d, masked, &skip, &|_: T, _: T| None::<()>).map(|p| p.0))
}

/// Calls `f` with each cell [`cells`] gives, in order, until it returns false (then returns
/// false), except that a cell whose corner range `whole(lo, hi)` takes (returns `Some`) comes
/// with that range as its `lo`, `hi` instead of its cubic's (a superset: the trilinear
/// interpolant stays within its corners) and with what `whole` returned, which saves finding
/// the cubic's extrema where the corner range is all a caller needs. One loop without an
/// iterator's copies of each piece.
#[inline(always)]
pub(crate) fn for_cells_with<T: Real, S: Voxel, W>(
    grid: &Grid<'_, S>,
    empty: Option<EmptySpace<'_>>,
    ray: &Ray<T>,
    skip: impl Fn(T, T) -> bool,
    whole: impl Fn(T, T) -> Option<W>,
    mut f: impl FnMut(&CellPiece<T>, Option<W>) -> bool,
) -> bool {
    let Ray { o, d, t_enter, t_exit, .. } = *ray;
    let walk = CellWalk::new(o, d, grid.dims, t_enter, t_exit);
    let (o, base) = (walk.o, walk.base());
    let masked = empty.is_some_and(|e| e.cells.is_some());
    for seg in SkippingWalk::new(walk, empty) {
        if let Some((piece, taken)) = piece_of(grid, &seg, o, base, d, masked, &skip, &whole) {
            if !f(&piece, taken) {
                return false;
            }
        }
    }
    true
}

/// The piece of segment `seg` of a walk from `o` (cell offset `base`, direction `d`) for
/// [`cells_along`] and [`for_cells_with`], with what `whole` said of it; `masked`: a cell mask
/// took the corner-range test.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn piece_of<T: Real, S: Voxel, W>(
    grid: &Grid<'_, S>,
    seg: &CellSegment<T>,
    o: [T; 3],
    base: [isize; 3],
    d: [T; 3],
    masked: bool,
    skip: &impl Fn(T, T) -> bool,
    whole: &impl Fn(T, T) -> Option<W>,
) -> Option<(CellPiece<T>, Option<W>)> {
    let zero = T::zero();
    let len = seg.t1 - seg.t0;
    if len <= zero {
        return None;
    }
    let corners = grid.corners::<T>(seg.cell);
    let mut corner_range = None;
    if !masked {
        // Missing data (a NaN corner) is transparent; a cell mask marks such cells empty.
        if grid.nan && corners.iter().any(|c| c.is_nan()) {
            return None;
        }
        let (mut lo, mut hi) = (corners[0], corners[0]);
        for &c in &corners[1..] {
            lo = fmin(lo, c);
            hi = fmax(hi, c);
        }
        if skip(lo, hi) {
            UNMASKED_EMPTY.with(|n| n.set(n.get() + 1));
            return None;
        }
        corner_range = Some((lo, hi));
    }
    let local: [T; 3] = std::array::from_fn(|a| {
        (o[a] + seg.t0 * d[a] - T::c((seg.cell[a] as isize + base[a]) as f64)).max(zero).min(T::one())
    });
    let cubic = cell_cubic(&corners, local, d);
    if let Some((lo, hi)) = corner_range {
        if let Some(w) = whole(lo, hi) {
            return Some((CellPiece { cell: seg.cell, t0: seg.t0, len, corners, lo, hi, local, cubic }, Some(w)));
        }
    }
    let (lo, hi) = cubic_range(&cubic, len);
    if skip(lo, hi) {
        return None;
    }
    Some((CellPiece { cell: seg.cell, t0: seg.t0, len, corners, lo, hi, local, cubic }, None))
}

fn split<T: Real, S: Voxel>(
    grid: &Grid<'_, S>,
    tf: &TfTable<T>,
    p: &RayParams<T>,
    empty: Option<EmptySpace<'_>>,
    ray: &Ray<T>,
) -> Rgba<T> {
    // The trilinear interpolant stays within the corner range: σ = 0 there means the cell
    // neither absorbs nor emits (DESIGN §6.3), so skipping it is exact.
    let pieces = cells(grid, empty, ray, |lo, hi| tf.empty_on(lo, hi)).map(|c| (c.cubic, c.len, c.lo, c.hi));
    split_pieces(tf, p, ray.t_exit - ray.t_enter, pieces)
}

/// The split integral of one ray from its non-empty cells in ray order, each given as its
/// cubic, length and value range (`cells`, or the vector front end in `vector/`); `total`
/// is the ray's length inside the box.
#[inline]
pub(crate) fn split_pieces<T: Real>(
    tf: &TfTable<T>,
    p: &RayParams<T>,
    total: T,
    pieces: impl Iterator<Item = ([T; 4], T, T, T)>,
) -> Rgba<T> {
    let mut ray = SplitRay::new(tf, p, total);
    ray.feed(tf, p, pieces);
    ray.rgba()
}

/// One ray's split integral taken piece by piece, in as many calls as its pieces come in
/// (the vector front end delivers them in rounds).
#[derive(Debug, Clone, Copy)]
pub(crate) struct SplitRay<'a, T> {
    /// Per unit length of the ray, share of the quadrature budget (DESIGN §6.7).
    pub(crate) tol_per_len: T,
    pub(crate) acc: Composite<T>,
    pub(crate) budget: RootBudget<'a, T>,
    /// Terminated early: later pieces change nothing.
    pub(crate) done: bool,
}

impl<'a, T: Real> SplitRay<'a, T> {
    /// Nothing integrated yet of a ray `total` long inside the box.
    #[inline]
    pub(crate) fn new(tf: &'a TfTable<T>, p: &RayParams<T>, total: T) -> Self {
        let tol_per_len = if total > T::zero() { p.quad_tolerance / total } else { p.quad_tolerance };
        SplitRay { tol_per_len, acc: Composite::new(), budget: RootBudget::new(tf, p.root_tolerance), done: false }
    }

    /// Integrates the next pieces in ray order; returns false once the ray has terminated.
    #[inline]
    pub(crate) fn feed(
        &mut self,
        tf: &TfTable<T>,
        p: &RayParams<T>,
        pieces: impl Iterator<Item = ([T; 4], T, T, T)>,
    ) -> bool {
        let zero = T::zero();
        let n_points = tf.d.len();
        let (tol_per_len, acc, budget) = (self.tol_per_len, &mut self.acc, &mut self.budget);
        if self.done {
            return false;
        }
        for (cubic, len, lo, hi) in pieces {
            budget.in_front(acc.trans);
            let go_on = split_cell_in(&cubic, len, tf, lo, hi, budget, |s0, s1, k| {
                let l = s1 - s0;
                let iv = &tf.intervals[k];
                if l <= zero || iv.sigma_max == zero {
                    return true;
                }
                let q = shift3(&cubic, s0);
                let tol = tol_per_len * l / acc.trans;
                let r = segment(&q, l, iv, k == 0 || k == n_points, p, tol);
                acc.segment(r.e, r.alpha);
                acc.trans >= p.ert
            });
            if !go_on {
                self.done = true;
                return false;
            }
        }
        true
    }

    /// Premultiplied RGBA so far.
    #[inline]
    pub(crate) fn rgba(&self) -> Rgba<T> {
        self.acc.rgba()
    }

    /// A ray `total` long inside the whole box continued from `state`, what
    /// [`SplitRay::state`] left after the cells in front (the bricks before this one).
    #[inline]
    pub(crate) fn resume(tf: &'a TfTable<T>, p: &RayParams<T>, total: T, state: &RayState) -> Self {
        let mut ray = SplitRay::new(tf, p, total);
        ray.acc = Composite { rgb: state.rgb.map(T::c), a: T::c(state.a), trans: T::c(state.trans) };
        ray.budget.n = T::c(state.crossings);
        ray.done = ray.acc.trans < p.ert;
        ray
    }

    /// What a later piece of the ray continues from ([`SplitRay::resume`]).
    #[inline]
    pub(crate) fn state(&self) -> RayState {
        let c = &self.acc;
        RayState {
            rgb: c.rgb.map(Real::to_f64),
            a: Real::to_f64(c.a),
            trans: Real::to_f64(c.trans),
            crossings: Real::to_f64(self.budget.n),
        }
    }
}

/// A split ray's state between two stretches of it (bricks), in f64 (f32 values convert
/// both ways exactly): the composite so far and the crossings counted by the root budget.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayState {
    /// Premultiplied colour so far.
    pub rgb: [f64; 3],
    /// Opacity so far.
    pub a: f64,
    /// Transmittance in front of what comes next.
    pub trans: f64,
    /// Transfer-function points crossed so far (the root budget's count).
    pub crossings: f64,
}

impl Default for RayState {
    /// Nothing integrated yet.
    fn default() -> Self {
        RayState { rgb: [0.0; 3], a: 0.0, trans: 1.0, crossings: 0.0 }
    }
}

impl RayState {
    /// Premultiplied RGBA so far.
    pub fn rgba(&self) -> [f64; 4] {
        [self.rgb[0], self.rgb[1], self.rgb[2], self.a]
    }
}

/// The constant-step samples of `[t_enter, t_exit]`: each step's midpoint and length, a last
/// partial step at its own midpoint (DESIGN §5, `stepping`). Positions are computed from the
/// step index, not accumulated.
#[inline]
pub fn midpoints<T: Real>(t_enter: T, t_exit: T, step: T) -> impl Iterator<Item = (T, T)> {
    let len = t_exit - t_enter;
    let n_full = (len / step).floor().to_usize().unwrap_or(0);
    let rest = len - T::c(n_full as f64) * step;
    let n = if rest > T::zero() { n_full + 1 } else { n_full };
    let half = T::c(0.5);
    (0..n).map(move |i| {
        if i < n_full {
            (t_enter + (T::c(i as f64) + half) * step, step)
        } else {
            (t_enter + T::c(n_full as f64) * step + half * rest, rest)
        }
    })
}

fn stepping<T: Real, S: Voxel>(grid: &Grid<'_, S>, tf: &TfTable<T>, p: &RayParams<T>, ray: &Ray<T>) -> Rgba<T> {
    let Ray { o, d, t_enter, t_exit, .. } = *ray;
    let mut acc = Composite::new();
    for (t, dt) in midpoints(t_enter, t_exit, p.step) {
        let v = grid.sample::<T>([o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]]);
        let (sigma, c) = tf.eval(v);
        if sigma == T::zero() {
            continue;
        }
        // α_i = 1 − exp(−σ_i Δ_i)
        acc.sample(c, (sigma * dt).opacity());
        if acc.trans < p.ert {
            break;
        }
    }
    acc.rgba()
}

#[cfg(test)]
mod tests {
    use super::segment::{by_parts_ends, by_parts_integrand};
    use super::*;
    use crate::grid::trilinear;

    #[test]
    fn cells_with_a_nan_corner_are_never_yielded() {
        // A 5×3×3 grid along x whose vertex x = 2 is NaN in one corner row: cells 1 and 2 touch
        // it. With a `skip` that accepts everything, only cells 0 and 3 come out, also where the
        // NaN would make the corner and cubic ranges NaN rather than wide.
        let dims = [5, 3, 3];
        let mut data: Vec<f64> = (0..45).map(|i| f64::from(i) * 0.01).collect();
        data[2 + 5 * (1 + 3)] = f64::NAN; // vertex (2, 1, 1)
        for nan in [true, false] {
            let grid = Grid { data: &data[..], dims, nan };
            let ray = Ray::clip([-1.0, 0.5, 0.5], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], dims).unwrap_or_else(|| panic!());
            let seen: Vec<[usize; 3]> = cells(&grid, None, &ray, |_: f64, _| false).map(|c| c.cell).collect();
            if nan {
                assert_eq!(seen, vec![[0, 0, 0], [3, 0, 0]]);
            } else {
                // Without the flag the integrators would meet NaN (what the flag prevents).
                assert_eq!(seen.len(), 4, "{seen:?}");
            }
        }
    }

    #[test]
    fn cubic_equals_trilinear() {
        let c: [f64; 8] = [0.1, 0.9, -0.3, 0.4, 1.2, 0.0, 0.7, -0.8];
        let p = [0.2, 0.7, 0.1];
        let d = [0.3, -0.4, 0.5];
        let cub = cell_cubic(&c, p, d);
        for s in [0.0, 0.3, 0.9, 1.1] {
            let f = [p[0] + s * d[0], p[1] + s * d[1], p[2] + s * d[2]];
            assert!((eval3(&cub, s) - trilinear(&c, f)).abs() < 1e-14);
        }
    }

    #[test]
    fn split_points_are_in_order_and_in_one_interval() {
        let tf = crate::TransferFunction::peaks(&[0.2, 0.5, 0.8], 0.05, &[10.0], &[[1.0; 3]]).unwrap();
        let t = tf.table::<f64>();
        // A cubic that rises over all points, turns, and falls back over some.
        let c = [0.0, 3.0, -1.5, 0.0]; // v = 3s − 1.5 s², max 1.5 at s = 1
        let mut segs = vec![];
        split_cell(&c, 1.8, &t, &mut RootBudget::exact(), |a, b, k| {
            segs.push((a, b, k));
            true
        });
        let mut prev = 0.0;
        for &(a, b, k) in &segs {
            assert_eq!(a, prev);
            assert!(b >= a);
            prev = b;
            // Every point of the segment lies in interval k = [d[k−1], d[k]].
            for i in 1..10 {
                let v = eval3(&c, a + (b - a) * f64::from(i) / 10.0);
                let lo = if k == 0 { f64::NEG_INFINITY } else { t.d[k - 1] };
                let hi = if k == t.d.len() { f64::INFINITY } else { t.d[k] };
                assert!(v >= lo - 1e-12 && v <= hi + 1e-12, "v={v} not in interval {k}");
            }
        }
        assert_eq!(prev, 1.8);
        // Up over all 9 points, down from 1.5 to 3·1.8 − 1.5·1.8² = 0.54 over the top 3.
        assert_eq!(segs.len(), 9 + 3 + 1);
    }

    /// Composites the segments `(s0, s1, k)` of cubic `c` (quadrature to 1e-14): RGBA and the
    /// transmittance in front of each segment.
    fn composite(c: &[f64; 4], t: &TfTable<f64>, segs: &[(f64, f64, usize)]) -> (Rgba<f64>, Vec<f64>) {
        let p = RayParams {
            stepping: false,
            quadrature: Quadrature::Adaptive,
            emission: Emission::ByParts,
            quad_tolerance: 1e-14,
            root_tolerance: 0.0,
            ert: 0.0,
            step: 1.0,
            max_depth: 50,
        };
        let mut acc = Composite::new();
        let mut front = vec![];
        for &(s0, s1, k) in segs {
            front.push(acc.trans);
            let r = segment(&shift3(c, s0), s1 - s0, &t.intervals[k], k == 0 || k == t.d.len(), &p, 1e-15);
            acc.segment(r.e, r.alpha);
        }
        (acc.rgba(), front)
    }

    #[test]
    fn crossing_cost_bounds_a_misplaced_split_point() {
        // Moving one split point off its root by λ, to residual ρ, changes the composite by at
        // most T·K·ρ·λ (crossing_costs): checked on peaks (σ kinks, constant colours) and on a
        // TF whose colour and σ both bend at every point.
        let tfs = [
            crate::TransferFunction::peaks(&[0.3, 0.6], 0.05, &[40.0, 25.0], &[[0.9, 0.2, 0.1], [0.1, 0.5, 1.0]])
                .unwrap(),
            crate::TransferFunction::new(
                vec![0.1, 0.35, 0.5, 0.8],
                vec![0.0, 30.0, 5.0, 60.0],
                vec![[0.0, 0.2, 1.0], [1.0, 0.9, 0.0], [0.3, 0.0, 0.6], [1.0, 0.7, 0.9]],
            )
            .unwrap(),
        ];
        // v rises from 0.05 to 0.95 over [0, 1] with some curvature.
        let c = [0.05, 0.6, 0.6, -0.3];
        let mut checked = 0;
        for tf in &tfs {
            let t = tf.table::<f64>();
            let costs = crate::tf::crossing_costs(tf);
            let mut segs = vec![];
            split_cell(&c, 1.0, &t, &mut RootBudget::exact(), |a, b, k| {
                segs.push((a, b, k));
                true
            });
            let (exact, front) = composite(&c, &t, &segs);
            for j in 0..segs.len() - 1 {
                // The boundary between segments j and j + 1 is the crossing of point k.
                let (k, r) = (segs[j].2, segs[j].1);
                for delta in [-3e-3, -1e-3, -1e-4, -1e-5, 1e-5, 1e-4, 1e-3, 3e-3] {
                    let moved = r + delta;
                    if moved <= segs[j].0 || moved >= segs[j + 1].1 {
                        continue;
                    }
                    let mut m = segs.clone();
                    m[j].1 = moved;
                    m[j + 1].0 = moved;
                    let (got, _) = composite(&c, &t, &m);
                    let rho = (eval3(&c, moved) - t.d[k]).abs();
                    let bound = front[j + 1].max(front[j]) * costs[k].0 * rho * delta.abs();
                    let err = (0..4).map(|ch| (got[ch] - exact[ch]).abs()).fold(0.0, f64::max);
                    assert!(err <= bound * (1.0 + 1e-6) + 1e-12, "point {k}, δ {delta}: error {err} > bound {bound}");
                    checked += 1;
                }
            }
        }
        assert!(checked > 40, "{checked} cases");
    }

    #[test]
    fn adaptive_simpson_reaches_tolerance() {
        let g = |u: f64| [(3.0 * u).sin() * (-u).exp()];
        // ∫0^2 sin(3u) e^{−u} du = (3 − e^{−2}(sin 6 + 3 cos 6)) / 10
        let exact = (3.0 - (-2f64).exp() * (6f64.sin() + 3.0 * 6f64.cos())) / 10.0;
        for tol in [1e-4, 1e-8, 1e-12] {
            let got = adaptive_simpson(&g, 2.0, tol, 0.0, 40)[0];
            assert!((got - exact).abs() < tol, "tol {tol}: err {}", (got - exact).abs());
        }
        let s = simpson(&g, 2.0, 10)[0];
        assert!((s - exact).abs() < 1e-3);
    }

    #[test]
    fn gauss4_is_exact_to_degree_7() {
        for deg in 0..=7 {
            let got: f64 = GAUSS4_UNIT.iter().map(|&(x, w)| w * x.powi(deg)).sum();
            let exact = 1.0 / f64::from(deg + 1);
            assert!((got - exact).abs() < 1e-15, "degree {deg}: {got} vs {exact}");
        }
    }

    #[test]
    fn adaptive_gauss45_is_exact_to_degree_9_and_reaches_tolerance() {
        // One panel (no depth left) integrates u^d exactly up to degree 9, and the two rules
        // agree to rounding up to degree 7 (so such a panel is accepted by any tolerance).
        for d in 0..=9 {
            let got = adaptive_gauss45(&|u: f64| [u.powi(d)], 2.0, 0.0, &|| 0.0, 0)[0];
            let exact = 2f64.powi(d + 1) / f64::from(d + 1);
            assert!((got - exact).abs() < 1e-13 * exact, "degree {d}: {got} vs {exact}");
        }
        for d in 0..=7 {
            let calls = std::cell::Cell::new(0usize);
            let poly = |u: f64| {
                calls.set(calls.get() + 1);
                [u.powi(d), 1.0 - u.powi(d)]
            };
            adaptive_gauss45(&poly, 2.0, 1e-300, &|| 16.0 * f64::EPSILON, 40);
            assert_eq!(calls.get(), 9, "degree {d}");
        }
        let g = |u: f64| [(3.0 * u).sin() * (-u).exp()];
        let exact = (3.0 - (-2f64).exp() * (6f64.sin() + 3.0 * 6f64.cos())) / 10.0;
        for tol in [1e-4, 1e-8, 1e-12] {
            let got = adaptive_gauss45(&g, 2.0, tol, &|| 0.0, 40)[0];
            assert!((got - exact).abs() < tol, "tol {tol}: err {}", (got - exact).abs());
        }
        // Below rounding it stops at rounding instead of taking 2^depth panels.
        let calls = std::cell::Cell::new(0usize);
        let counted = |u: f64| {
            calls.set(calls.get() + 1);
            g(u)
        };
        let got = adaptive_gauss45(&counted, 2.0, 1e-300, &|| 0.0, 20)[0];
        assert!((got - exact).abs() < 1e-14, "err {}", (got - exact).abs());
        assert!(calls.get() < 10_000, "{} samples", calls.get());
    }

    #[test]
    fn by_parts_integrand_and_its_derivative() {
        // Against the integrand written with exponentials and a central difference of it.
        let q = [0.4, 0.9, -0.6, 0.25];
        let sigma = SegmentSigma { sg: [0.3, 1.1, -0.4, 0.2] };
        let len = 1.3;
        let tau = sigma.depth(len);
        let alpha = tau.opacity();
        let g = |u: f64| deriv3(&q, u) * ((-sigma.depth(u)).exp() - (-tau).exp());
        for i in 0..=20 {
            let u = len * f64::from(i) / 20.0;
            let (v, d) = by_parts_integrand(&q, &sigma, alpha, u);
            assert!((v - g(u)).abs() < 1e-15, "g({u}): {v} vs {}", g(u));
            let h = 1e-5;
            let fd = (g(u + h) - g(u - h)) / (2.0 * h);
            assert!((d - fd).abs() < 1e-8, "g′({u}): {d} vs {fd}");
        }
        let (start, end) = by_parts_ends(&q, &sigma, alpha, len);
        for ((v, d), u) in [(start, 0.0), (end, len)] {
            let (gv, gd) = by_parts_integrand(&q, &sigma, alpha, u);
            assert!((v - gv).abs() < 1e-15 && (d - gd).abs() < 1e-14, "end {u}: {v}, {d} vs {gv}, {gd}");
        }
    }

    #[test]
    fn tolerances_below_rounding_end_at_rounding() {
        // ε = 1e-300 cannot be met: both rules stop where their difference is rounding noise
        // (about 8 k samples here; 2^20 panels each without that stop).
        let calls = std::cell::Cell::new(0usize);
        let g1 = |u: f64| {
            calls.set(calls.get() + 1);
            ((3.0 * u).sin() * (-u).exp(), (3.0 * (3.0 * u).cos() - (3.0 * u).sin()) * (-u).exp())
        };
        let exact = (3.0 - (-2f64).exp() * (6f64.sin() + 3.0 * 6f64.cos())) / 10.0;
        let got = adaptive_hermite(&g1, 2.0, g1(0.0), g1(2.0), 1e-300, 16.0 * f64::EPSILON, 20);
        assert!((got - exact).abs() < 1e-14, "hermite: err {}", (got - exact).abs());
        assert!(calls.get() < 20_000, "hermite: {} samples", calls.get());
        calls.set(0);
        let got = adaptive_simpson(&|u| [g1(u).0], 2.0, 1e-300, 0.0, 20)[0];
        assert!((got - exact).abs() < 1e-14, "simpson: err {}", (got - exact).abs());
        assert!(calls.get() < 40_000, "simpson: {} samples", calls.get());
    }

    #[test]
    fn adaptive_hermite_is_exact_for_quintics_and_reaches_tolerance() {
        // A quintic is integrated exactly by the first panel's (A + 4B)/5 (no refinement).
        let c = [0.3, -1.2, 0.7, 2.5, -1.1, 0.4];
        let gd = |u: f64| {
            let g = c.iter().rev().fold(0.0, |acc, &x| acc * u + x);
            let d = (1..6).rev().fold(0.0, |acc, k| acc * u + k as f64 * c[k]);
            (g, d)
        };
        let len: f64 = 1.7;
        let exact: f64 = (0..6).map(|k| c[k] * len.powi(k as i32 + 1) / (k + 1) as f64).sum();
        let got = adaptive_hermite(&gd, len, gd(0.0), gd(len), 0.0, 0.0, 0);
        assert!((got - exact).abs() < 1e-13 * exact.abs().max(1.0), "quintic: {got} vs {exact}");
        // Smooth integrands to each tolerance; Runge's function needs many levels for 1e-12.
        let g1 = |u: f64| ((3.0 * u).sin() * (-u).exp(), (3.0 * (3.0 * u).cos() - (3.0 * u).sin()) * (-u).exp());
        let e1 = (3.0 - (-2f64).exp() * (6f64.sin() + 3.0 * 6f64.cos())) / 10.0;
        let g2 = |u: f64| {
            let r = 1.0 / (1.0 + 25.0 * (u - 1.0) * (u - 1.0));
            (r, -50.0 * (u - 1.0) * r * r)
        };
        let e2 = 0.4 * 5f64.atan();
        for tol in [1e-4, 1e-8, 1e-12] {
            for (gd, exact) in [(&g1 as &dyn Fn(f64) -> (f64, f64), e1), (&g2, e2)] {
                let got = adaptive_hermite(&gd, 2.0, gd(0.0), gd(2.0), tol, 16.0 * f64::EPSILON, 40);
                assert!((got - exact).abs() < tol, "tol {tol}: err {}", (got - exact).abs());
            }
        }
    }
}
