//! One cell: its value cubic along the ray, the TF points it crosses in ray order, and the
//! monotone pieces cut at them (DESIGN §6.1–6.4).

use super::*;

/// The cubic `v(s)` along the ray inside a cell (Parker et al. 1998): `p` is the cell-local
/// entry point in `[0,1]³`, `d` the grid-space direction per world length, corners `c[x+2y+4z]`.
/// Equal to trilinear interpolation at `p + s·d` exactly (up to rounding).
#[inline(always)]
pub fn cell_cubic<T: Real>(c: &[T; 8], p: [T; 3], d: [T; 3]) -> [T; 4] {
    // Interpolate along x: four linear polynomials e(s) = c0 + x(s) (c1 − c0), x(s) = px + s dx.
    let lin = |a: T, b: T| -> [T; 2] {
        let db = b - a;
        [a + p[0] * db, d[0] * db]
    };
    let e00 = lin(c[0], c[1]);
    let e10 = lin(c[2], c[3]);
    let e01 = lin(c[4], c[5]);
    let e11 = lin(c[6], c[7]);
    // Along y: f = e0 + y(s) (e1 − e0), quadratic.
    let quad = |e0: [T; 2], e1: [T; 2]| -> [T; 3] {
        let (g0, g1) = (e1[0] - e0[0], e1[1] - e0[1]);
        [e0[0] + p[1] * g0, e0[1] + p[1] * g1 + d[1] * g0, d[1] * g1]
    };
    let f0 = quad(e00, e10);
    let f1 = quad(e01, e11);
    // Along z: cubic.
    let h = [f1[0] - f0[0], f1[1] - f0[1], f1[2] - f0[2]];
    [f0[0] + p[2] * h[0], f0[1] + p[2] * h[1] + d[2] * h[0], f0[2] + p[2] * h[2] + d[2] * h[1], d[2] * h[2]]
}

/// How precisely one ray's split points are found (DESIGN §6.7). The `n`-th crossing of the
/// ray (from 1) may cost up to `η_n = ε_R·6/(π² n²)` in any channel, so all of them together
/// stay within `ε_R`: a crossing of point `k` with transmittance `T` in front is accepted with
/// residual `ρ` once `T·K_k·ρ·λ ≤ η_n`, `λ ≤ 2ρ/|v′|` the distance to the root
/// ([`RootStop`], [`crate::tf::crossing_costs`]), i.e. `ρ² ≤ η_n/(2K_k·T)·|v′|`.
#[derive(Debug, Clone, Copy)]
pub struct RootBudget<'a, T> {
    /// Per control point `1/(2K)`; empty for roots to the last bit.
    pub(crate) inv_cost: &'a [T],
    /// Per control point, the largest residual.
    pub(crate) rho_max: &'a [T],
    /// `ε_R·6/π²`.
    pub(crate) share: T,
    /// The transmittance in front of the current cell.
    pub(crate) trans: T,
    /// Crossings so far on this ray.
    pub(crate) n: T,
}

impl<'a, T: Real> RootBudget<'a, T> {
    /// Roots to the last bit.
    pub fn exact() -> Self {
        let zero = T::zero();
        RootBudget { inv_cost: &[], rho_max: &[], share: zero, trans: T::one(), n: zero }
    }
    /// A budget of `tolerance` for the crossings of `tf`'s points on one ray (exact when 0).
    pub fn new(tf: &'a TfTable<T>, tolerance: T) -> Self {
        if tolerance <= T::zero() {
            return Self::exact();
        }
        let share = tolerance * T::c(6.0 / (std::f64::consts::PI * std::f64::consts::PI));
        RootBudget { inv_cost: &tf.root_inv_cost, rho_max: &tf.root_rho_max, share, trans: T::one(), n: T::zero() }
    }
    /// Sets the transmittance in front of the next cell (it only falls along the cell, so the
    /// budget stays on the safe side).
    #[inline(always)]
    pub fn in_front(&mut self, trans: T) {
        self.trans = trans;
    }
    /// The stopping rule for the next crossing, of point `i` on a piece where `|v″| ≤ v2`.
    #[inline(always)]
    fn next(&mut self, i: usize, v2: T) -> RootStop<T> {
        if self.inv_cost.is_empty() {
            return RootStop::exact();
        }
        self.n += T::one();
        RootStop { a: self.share * self.inv_cost[i] / (self.trans * self.n * self.n), rho_max: self.rho_max[i], v2 }
    }
}

/// Visits, in ray order, every point of `[0, len]` where a cell's cubic crosses one of the
/// sorted values `d` (DESIGN §6.4): the cubic is cut at the roots of `v′` into monotone pieces;
/// on each piece every value strictly between its end values is crossed exactly once, in
/// increasing or decreasing order, so iterating the values in that order yields the roots in
/// ray order with no sorting and no ambiguous cases. Calls `f(s, i, rising)` for a crossing of
/// `d[i]`; stops early (returning false) when `f` returns false. Roots are found as precisely
/// as `budget` asks ([`RootBudget::exact`]: to the last bit).
#[inline]
pub fn for_each_crossing<T: Real>(
    c: &[T; 4],
    len: T,
    d: &[T],
    budget: &mut RootBudget<'_, T>,
    mut f: impl FnMut(T, usize, bool) -> bool,
) -> bool {
    let (b, nb) = monotone_pieces(c, len);
    // |v″| is linear in s, so its bound over the cell is at one end.
    let (two, six) = (T::c(2.0), T::c(6.0));
    let v2 = (two * c[2]).abs().max((two * c[2] + six * c[3] * len).abs());
    for piece in 0..nb - 1 {
        let (sa, sb) = (b[piece], b[piece + 1]);
        let (va, vb) = (eval3(c, sa), eval3(c, sb));
        // The first root starts from the secant through the piece's ends, each next one from
        // the tangent at the root before (control points are often close: a peak's three).
        let secant = |v: T| sa + (sb - sa) * ((v - va) / (vb - va));
        let mut lo = sa;
        if vb > va {
            let range = count_le(d, va)..count_lt(d, vb);
            let first = range.start;
            let mut guess = range.clone().next().map_or(sa, |i| secant(d[i]));
            for i in range {
                // The second point of a step (DESIGN §3) is crossed where the first was.
                if i > first && d[i] == d[i - 1] {
                    if !f(lo, i, true) {
                        return false;
                    }
                    continue;
                }
                let stop = budget.next(i, v2);
                let (r, dv) = monotone_root_within(c, d[i], lo, sb, true, guess, &stop);
                if !f(r, i, true) {
                    return false;
                }
                lo = r;
                guess = d.get(i + 1).map_or(sb, |&next| r + (next - d[i]) / dv);
            }
        } else if vb < va {
            let range = (count_le(d, vb)..count_lt(d, va)).rev();
            let first = range.clone().next();
            let mut guess = first.map_or(sa, |i| secant(d[i]));
            for i in range {
                if Some(i) != first && d[i] == d[i + 1] {
                    if !f(lo, i, false) {
                        return false;
                    }
                    continue;
                }
                let stop = budget.next(i, v2);
                let (r, dv) = monotone_root_within(c, d[i], lo, sb, false, guess, &stop);
                if !f(r, i, false) {
                    return false;
                }
                lo = r;
                guess = if i > 0 { r + (d[i - 1] - d[i]) / dv } else { sb };
            }
        }
    }
    true
}

/// Splits `[0, len]` of a cell's cubic where it crosses TF control points
/// ([`for_each_crossing`]). Calls `emit(s0, s1, interval)` for each segment, pieces in the
/// same TF interval merged; stops early when `emit` returns false. Returns false if stopped.
#[inline]
pub fn split_cell<T: Real>(
    c: &[T; 4],
    len: T,
    tf: &TfTable<T>,
    budget: &mut RootBudget<'_, T>,
    mut emit: impl FnMut(T, T, usize) -> bool,
) -> bool {
    // The interval the ray starts in: on a control point, the side it moves into, given by
    // the first non-zero derivative at s = 0.
    let zero = T::zero();
    let v0 = c[0];
    let falling = if c[1] != zero {
        c[1] < zero
    } else if c[2] != zero {
        c[2] < zero
    } else {
        c[3] < zero
    };
    let mut k = if falling { tf.lower(v0) } else { tf.upper(v0) };
    let mut s_start = zero;
    let go_on = for_each_crossing(c, len, &tf.d, budget, |r, i, rising| {
        if !emit(s_start, r, k) {
            return false;
        }
        s_start = r;
        k = if rising { i + 1 } else { i };
        true
    });
    go_on && emit(s_start, len, k)
}

/// [`split_cell`] for a cell whose values lie in `[lo, hi]` (its corner range): when no control
/// point lies strictly inside that range the whole cell is one segment of one interval, and the
/// extrema and roots need not be computed at all (DESIGN §6.3, only reachable points).
#[inline]
pub fn split_cell_in<T: Real>(
    c: &[T; 4],
    len: T,
    tf: &TfTable<T>,
    lo: T,
    hi: T,
    budget: &mut RootBudget<'_, T>,
    mut emit: impl FnMut(T, T, usize) -> bool,
) -> bool {
    let k = tf.upper(lo);
    if k == tf.d.len() || tf.d[k] >= hi {
        return emit(T::zero(), len, k);
    }
    split_cell(c, len, tf, budget, emit)
}
