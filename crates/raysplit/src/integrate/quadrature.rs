//! Quadrature of the segment integrals: composite Simpson, adaptive Simpson, and the adaptive
//! Hermite-corrected rule the by-parts emission uses.

use super::*;

/// Composite Simpson of `g` over `[0, len]` with `n` (even) sub-intervals.
#[inline]
pub(crate) fn simpson<T: Real, const K: usize>(g: &impl Fn(T) -> [T; K], len: T, n: usize) -> [T; K] {
    simpson_ends(g, len, n, g(T::zero()), g(len))
}

/// [`simpson`] with the end values `g(0)`, `g(len)` given (known in closed form).
#[inline]
pub(crate) fn simpson_ends<T: Real, const K: usize>(
    g: &impl Fn(T) -> [T; K],
    len: T,
    n: usize,
    start: [T; K],
    end: [T; K],
) -> [T; K] {
    let h = len / T::c(n as f64);
    let mut acc = start;
    for k in 0..K {
        acc[k] += end[k];
    }
    for i in 1..n {
        let w = if i % 2 == 1 { T::c(4.0) } else { T::c(2.0) };
        let v = g(h * T::c(i as f64));
        for k in 0..K {
            acc[k] += w * v[k];
        }
    }
    acc.map(|x| x * h / T::c(3.0))
}

/// Adaptive Simpson of `g` over `[0, len]` to absolute tolerance `tol` (max over components):
/// accept `S₂ + (S₂ − S₁)/15` where `|S₂ − S₁| ≤ 15·tol` (Lyness 1969), or where that
/// difference is within the rules' own rounding (`noise`: the absolute rounding of a value of
/// `g`), so that a tolerance below the working precision's reach ends. No heap: depth-first
/// recursion, at most `max_depth` (and never more than 62) levels deep.
#[inline]
pub(crate) fn adaptive_simpson<T: Real, const K: usize>(
    g: &impl Fn(T) -> [T; K],
    len: T,
    tol: T,
    noise: T,
    max_depth: u32,
) -> [T; K] {
    let (fa, fm, fb) = (g(T::zero()), g(len * T::c(0.5)), g(len));
    let whole = simpson_rule(len, &fa, &fm, &fb);
    let mut out = [T::zero(); K];
    let panel = Panel { a: T::zero(), b: len, fa, fm, fb, whole };
    refine(g, &panel, tol, noise, max_depth.min(62), &mut out);
    out
}

/// One panel of [`adaptive_simpson`]: its ends, its values at the ends and the middle, and
/// Simpson's rule over it.
struct Panel<T, const K: usize> {
    a: T,
    b: T,
    fa: [T; K],
    fm: [T; K],
    fb: [T; K],
    whole: [T; K],
}

/// Simpson's rule over a panel of width `h` from its end and middle values.
#[inline(always)]
fn simpson_rule<T: Real, const K: usize>(h: T, fa: &[T; K], fm: &[T; K], fb: &[T; K]) -> [T; K] {
    std::array::from_fn(|k| h * T::c(1.0 / 6.0) * (fa[k] + T::c(4.0) * fm[k] + fb[k]))
}

/// Halves `p`, accepts the halves' sum with Richardson's correction when it agrees with `p`'s
/// rule to `15·tol` (or no depth is left), else refines each half, left first, to `tol/2`.
fn refine<T: Real, const K: usize>(
    g: &impl Fn(T) -> [T; K],
    p: &Panel<T, K>,
    tol: T,
    noise: T,
    depth_left: u32,
    out: &mut [T; K],
) {
    let m = (p.a + p.b) * T::c(0.5);
    let flm = g((p.a + m) * T::c(0.5));
    let frm = g((m + p.b) * T::c(0.5));
    let h = (p.b - p.a) * T::c(0.5);
    let left = simpson_rule(h, &p.fa, &flm, &p.fm);
    let right = simpson_rule(h, &p.fm, &frm, &p.fb);
    let mut err = T::zero();
    for k in 0..K {
        err = err.max((left[k] + right[k] - p.whole[k]).abs());
    }
    if err <= T::c(15.0) * tol || depth_left == 0 || simpson_within_rounding(err, p, &flm, &frm, h, noise) {
        for k in 0..K {
            let s2 = left[k] + right[k];
            out[k] += s2 + (s2 - p.whole[k]) / T::c(15.0);
        }
    } else {
        let tol = tol * T::c(0.5);
        refine(g, &Panel { a: p.a, b: m, fa: p.fa, fm: flm, fb: p.fm, whole: left }, tol, noise, depth_left - 1, out);
        refine(g, &Panel { a: m, b: p.b, fa: p.fm, fm: frm, fb: p.fb, whole: right }, tol, noise, depth_left - 1, out);
    }
}

/// Whether the difference `err` of [`refine`]'s two rules lies within their own rounding: the
/// values' (`noise` each, over the panel) and the rules' sums', relative. Below it the
/// difference is noise, so a tolerance under the working precision's reach ends there (tiny ε
/// took 2^depth panels). A cold call: panels the tolerance accepts pay only that comparison.
#[cold]
#[inline(never)]
fn simpson_within_rounding<T: Real, const K: usize>(
    err: T,
    p: &Panel<T, K>,
    flm: &[T; K],
    frm: &[T; K],
    h: T,
    noise: T,
) -> bool {
    let mut size = T::zero();
    for k in 0..K {
        let terms =
            p.fa[k].abs() + T::c(4.0) * (flm[k].abs() + frm[k].abs()) + T::c(2.0) * p.fm[k].abs() + p.fb[k].abs();
        size = size.max(h * T::c(1.0 / 6.0) * terms);
    }
    err <= T::c(4.0) * (p.b - p.a) * noise + T::c(16.0) * T::EPS * size
}

/// Gauss–Legendre with 4 and 5 points on `[−1, 1]`: the non-negative nodes (each but 0 with its
/// mirror) and weights (Abramowitz & Stegun 25.4.30).
const GAUSS_4: [(f64, f64); 2] =
    [(0.339_981_043_584_856_26, 0.652_145_154_862_546_4), (0.861_136_311_594_052_6, 0.347_854_845_137_453_57)];
const GAUSS_5: [(f64, f64); 3] = [
    (0.0, 0.568_888_888_888_888_9),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_3),
    (0.906_179_845_938_664, 0.236_926_885_056_189_28),
];

/// [`GAUSS_4`] on `[0, 1]`, in order (nodes, weights): exact to degree 7.
pub(crate) const GAUSS4_UNIT: [(f64, f64); 4] = [
    (0.5 - 0.5 * GAUSS_4[1].0, 0.5 * GAUSS_4[1].1),
    (0.5 - 0.5 * GAUSS_4[0].0, 0.5 * GAUSS_4[0].1),
    (0.5 + 0.5 * GAUSS_4[0].0, 0.5 * GAUSS_4[0].1),
    (0.5 + 0.5 * GAUSS_4[1].0, 0.5 * GAUSS_4[1].1),
];

/// [`GAUSS_5`]'s nodes on `[0, 1]`, in order.
pub(crate) const GAUSS5_UNIT_NODES: [f64; 5] =
    [0.5 - 0.5 * GAUSS_5[2].0, 0.5 - 0.5 * GAUSS_5[1].0, 0.5, 0.5 + 0.5 * GAUSS_5[1].0, 0.5 + 0.5 * GAUSS_5[2].0];

/// Adaptive Gauss–Legendre of `g` over `[0, len]` to absolute tolerance `tol` (max over
/// components): a panel's 5-point rule (exact to degree 9) is accepted where it agrees with the
/// 4-point rule (degree 7) to `tol` — an estimate of the lower rule's error, so the accepted
/// value's is smaller — or within the rules' own rounding (`noise()`: the absolute rounding of
/// a value of `g`, asked for only there), else the panel is halved, `tol/2` each, at most `max_depth` (and never more
/// than 62) levels deep. Made for an exponential times polynomials of degree ≤ 7 (the adjoint's
/// integrands): both rules integrate the polynomial part exactly, so their difference is the
/// exponential's alone, and one panel of nine samples is nearly always enough.
#[inline]
pub(crate) fn adaptive_gauss45<T: Real, const K: usize>(
    g: &impl Fn(T) -> [T; K],
    len: T,
    tol: T,
    noise: &impl Fn() -> T,
    max_depth: u32,
) -> [T; K] {
    let mut out = [T::zero(); K];
    gauss45_refine(g, T::zero(), len, tol, noise, max_depth.min(62), &mut out);
    out
}

/// One panel `[a, b]` of [`adaptive_gauss45`].
fn gauss45_refine<T: Real, const K: usize>(
    g: &impl Fn(T) -> [T; K],
    a: T,
    b: T,
    tol: T,
    noise: &impl Fn() -> T,
    depth_left: u32,
    out: &mut [T; K],
) {
    let half = T::c(0.5);
    let (c, h) = (half * (a + b), half * (b - a));
    // The 5-point sum, the 4-point sum and the 5-point sum of |g| (for the rounding test).
    let mut five = [T::zero(); K];
    let mut four = [T::zero(); K];
    let mut abs = [T::zero(); K];
    let mid = g(c);
    let w0 = T::c(GAUSS_5[0].1);
    for k in 0..K {
        five[k] = w0 * mid[k];
        abs[k] = w0 * mid[k].abs();
    }
    for &(x, w) in &GAUSS_5[1..] {
        let (x, w) = (T::c(x), T::c(w));
        let (f0, f1) = (g(c - h * x), g(c + h * x));
        for k in 0..K {
            five[k] += w * (f0[k] + f1[k]);
            abs[k] += w * (f0[k].abs() + f1[k].abs());
        }
    }
    for &(x, w) in &GAUSS_4 {
        let (x, w) = (T::c(x), T::c(w));
        let (f0, f1) = (g(c - h * x), g(c + h * x));
        for k in 0..K {
            four[k] += w * (f0[k] + f1[k]);
        }
    }
    let mut err = T::zero();
    for k in 0..K {
        err = err.max((five[k] - four[k]).abs());
    }
    let err = h * err;
    if err <= tol || depth_left == 0 || gauss45_within_rounding(err, h, &abs, noise) {
        for k in 0..K {
            out[k] += h * five[k];
        }
    } else {
        let tol = tol * half;
        gauss45_refine(g, a, c, tol, noise, depth_left - 1, out);
        gauss45_refine(g, c, b, tol, noise, depth_left - 1, out);
    }
}

/// Whether [`gauss45_refine`]'s difference `err` over a panel of half-width `h` lies within the
/// rules' rounding: the values' (`noise` each) and the sums', relative to `abs` (the 5-point
/// sum of |g| per component). Cold, as [`simpson_within_rounding`].
#[cold]
#[inline(never)]
fn gauss45_within_rounding<T: Real, const K: usize>(err: T, h: T, abs: &[T; K], noise: &impl Fn() -> T) -> bool {
    let size = abs.iter().fold(T::zero(), |m, &x| m.max(x));
    err <= T::c(8.0) * h * noise() + T::c(64.0) * T::EPS * h * size
}

/// Adaptive quadrature of `g` over `[0, len]` to absolute tolerance `tol` from values and
/// derivatives (`gd(u) = (g(u), g′(u))`; `fa`, `fb` those at the ends, known in closed form;
/// `noise` estimates the absolute rounding of a value of `g`).
/// One new sample per panel, its middle: Simpson's rule `B` and the trapezoid rule corrected
/// by the end derivatives, `A = h/2·(g_a + g_b) + h²/12·(g′_a − g′_b)` (Euler–Maclaurin), err
/// by `−h⁵g⁗/2880` and `h⁵g⁗/720`, so `∫ − B ≈ (A − B)/5`. A panel is accepted once `|A − B|`
/// is within `tol` (the estimate of B's error within `tol/5`: the asymptotic estimate alone
/// let a stiff colour ramp overshoot ε by 1.6× in `against_reference`), with `(A + 4B)/5`
/// (exact for quintics); else it is halved (`tol/2` each), down to `max_depth` (at most 62)
/// levels. A difference within the rules' own rounding is accepted as well, so a tolerance
/// below the working precision's reach ends (at that rounding) instead of taking `2^depth`
/// panels. Adaptive Simpson needs three samples for a panel it accepts at once; this rule one.
#[inline]
pub(crate) fn adaptive_hermite<T: Real>(
    gd: &impl Fn(T) -> (T, T),
    len: T,
    fa: (T, T),
    fb: (T, T),
    tol: T,
    noise: T,
    max_depth: u32,
) -> T {
    hermite_refine(gd, T::zero(), len, fa, fb, tol, noise, max_depth.min(62))
}

/// One panel `[a, a + h]` of [`adaptive_hermite`], its ends' values and derivatives given;
/// `noise` is the absolute rounding of a value of `g`.
#[allow(clippy::too_many_arguments)]
fn hermite_refine<T: Real>(
    gd: &impl Fn(T) -> (T, T),
    a: T,
    h: T,
    fa: (T, T),
    fb: (T, T),
    tol: T,
    noise: T,
    depth_left: u32,
) -> T {
    let half = T::c(0.5);
    let m = a + half * h;
    let fm = gd(m);
    let simpson = h * T::c(1.0 / 6.0) * (fa.0 + T::c(4.0) * fm.0 + fb.0);
    let ends = h * h * T::c(1.0 / 12.0) * (fa.1 - fb.1);
    let corrected = h * half * (fa.0 + fb.0) + ends;
    let diff = corrected - simpson;
    if diff.abs() <= tol || depth_left == 0 || hermite_within_rounding(diff, h, ends, [fa.0, fm.0, fb.0], noise) {
        return simpson + diff * T::c(0.2);
    }
    let (hh, tol) = (half * h, half * tol);
    hermite_refine(gd, a, hh, fa, fm, tol, noise, depth_left - 1)
        + hermite_refine(gd, m, hh, fm, fb, tol, noise, depth_left - 1)
}

/// Whether a panel's difference `diff` lies within the rules' own rounding: the values'
/// (`noise` each, weights summing to `h`) and the derivative term's, relative. A cold call:
/// the panels accepted by the tolerance, nearly all, pay only that comparison.
#[cold]
#[inline(never)]
fn hermite_within_rounding<T: Real>(diff: T, h: T, ends: T, f: [T; 3], noise: T) -> bool {
    let values = f[0].abs() + f[1].abs() + f[2].abs();
    diff.abs() <= T::c(2.0) * h * noise + T::c(16.0) * T::EPS * (ends.abs() + h * values)
}
