//! Small polynomials on a ray: evaluation, the stable quadratic formula, a safeguarded
//! bracketed root finder and a cubic solver built from them (DESIGN §6.4).
//!
//! Coefficients are stored lowest degree first: `[c0, c1, c2, c3]` means
//! `c0 + c1 t + c2 t² + c3 t³`.

use crate::real::{fmax, fmin, Real};

/// Evaluates a cubic `[c0, c1, c2, c3]` at `t` (Horner).
#[inline(always)]
pub fn eval3<T: Real>(c: &[T; 4], t: T) -> T {
    ((c[3] * t + c[2]) * t + c[1]) * t + c[0]
}

/// Evaluates the derivative of a cubic at `t`.
#[inline(always)]
pub fn deriv3<T: Real>(c: &[T; 4], t: T) -> T {
    let three = T::c(3.0);
    let two = T::c(2.0);
    (three * c[3] * t + two * c[2]) * t + c[1]
}

/// Re-expands a cubic around `s0`: returns `q` with `q(u) = c(s0 + u)`.
#[inline(always)]
pub fn shift3<T: Real>(c: &[T; 4], s0: T) -> [T; 4] {
    let three = T::c(3.0);
    let two = T::c(2.0);
    [eval3(c, s0), (three * c[3] * s0 + two * c[2]) * s0 + c[1], three * c[3] * s0 + c[2], c[3]]
}

/// Bounds on a cubic over `[0, len]`: the min and max of its Bernstein coefficients on that
/// interval (the convex-hull property, Farin 2002 §5), widened by a bound on the rounding of
/// both their computation and [`eval3`] (Higham 2002 §5.1: Horner's error is at most
/// γ₂ₙ·Σ|cᵢ tⁱ|), so every `eval3(c, s)` with `s` in `[0, len]` lies inside.
#[inline(always)]
pub fn cubic_range<T: Real>(c: &[T; 4], len: T) -> (T, T) {
    let (a1, a2, a3) = (c[1] * len, c[2] * len * len, c[3] * len * len * len);
    let third = T::c(1.0 / 3.0);
    let b1 = c[0] + a1 * third;
    let b2 = c[0] + (T::c(2.0) * a1 + a2) * third;
    let b3 = c[0] + a1 + a2 + a3;
    let margin = T::c(16.0) * T::EPS * (c[0].abs() + a1.abs() + a2.abs() + a3.abs());
    let (lo, hi) = (fmin(fmin(c[0], b1), fmin(b2, b3)), fmax(fmax(c[0], b1), fmax(b2, b3)));
    (lo - margin, hi + margin)
}

/// Real roots of `a t² + b t + c = 0` by the stable form `q = −(b + sign(b)√D)/2`,
/// roots `q/a` and `c/q` (no cancellation). Handles `a = 0` (linear) and `D < 0` (none).
/// Returns the roots in ascending order; a double root is returned once.
pub fn quadratic_roots<T: Real>(a: T, b: T, c: T) -> ([T; 2], usize) {
    let zero = T::zero();
    let mut out = [zero; 2];
    if a == zero {
        if b == zero {
            return (out, 0);
        }
        out[0] = -c / b;
        return (out, 1);
    }
    let disc = b * b - T::c(4.0) * a * c;
    if disc < zero {
        return (out, 0);
    }
    let sq = disc.sqrt();
    let q = if b >= zero { -(b + sq) * T::c(0.5) } else { -(b - sq) * T::c(0.5) };
    if q == zero {
        // b = 0 and a·c = 0: the double root t = 0.
        return (out, 1);
    }
    let (r0, r1) = (q / a, c / q);
    let (lo, hi) = if r0 <= r1 { (r0, r1) } else { (r1, r0) };
    out[0] = lo;
    if hi == lo {
        return (out, 1);
    }
    out[1] = hi;
    (out, 2)
}

/// Finds the root of `f(t) = target` of a cubic that is monotone on `[lo, hi]` with the
/// root bracketed (f(lo) − target and f(hi) − target of opposite sign or zero).
/// Newton steps with bisection whenever Newton leaves the bracket or stalls
/// (Numerical Recipes' `rtsafe`). Always returns a point inside `[lo, hi]`.
pub fn monotone_root<T: Real>(c: &[T; 4], target: T, lo: T, hi: T) -> T {
    let zero = T::zero();
    let f_lo = eval3(c, lo) - target;
    if f_lo == zero {
        return lo;
    }
    let f_hi = eval3(c, hi) - target;
    if f_hi == zero {
        return hi;
    }
    // Start from the secant through the bracket's ends (false position): inside one cell the
    // cubic is nearly linear, so Newton starts close and needs fewer steps than from the middle.
    let guess = lo + (hi - lo) * (f_lo / (f_lo - f_hi));
    monotone_root_from(c, target, lo, hi, f_lo < zero, guess).0
}

/// [`monotone_root`] for a cubic known to be rising (or falling) on `[lo, hi]`, from a starting
/// point `guess` (the middle where it lies outside): callers that know the ends' values or a
/// nearby root start closer than the secant. Returns the root and the derivative there.
#[inline]
pub fn monotone_root_from<T: Real>(c: &[T; 4], target: T, lo: T, hi: T, rising: bool, guess: T) -> (T, T) {
    monotone_root_within(c, target, lo, hi, rising, guess, &RootStop::exact())
}

/// When a root is close enough (the split's ε-budgeted roots, DESIGN §6.7): an iterate whose
/// residual `ρ = |v(t) − target|` is known to satisfy `ρ² ≤ a·|v′|`, `ρ ≤ rho_max` and
/// `16ρ·v2 ≤ v′²`, and whose last step `dx` satisfies `4|dx|·v2 ≤ |v′|`, is accepted (`v′` taken
/// where the step started, `v2` a bound on `|v″|` over the piece). The last two keep the slope
/// above `|v′|/2` from the iterate to the root, so the root lies within `2ρ/|v′|` of it.
/// `a = 0` asks for the last bit.
#[derive(Debug, Clone, Copy)]
pub struct RootStop<T> {
    /// Accepts `ρ² ≤ a·|v′|`.
    pub a: T,
    /// Largest residual accepted.
    pub rho_max: T,
    /// Bound on `|v″|` over the piece.
    pub v2: T,
}

impl<T: Real> RootStop<T> {
    /// Roots to the last bit.
    #[inline(always)]
    pub fn exact() -> Self {
        RootStop { a: T::zero(), rho_max: T::zero(), v2: T::zero() }
    }
    /// Whether residual `rho` after a step `dx` at slope `df` is accepted.
    #[inline(always)]
    fn accepts(&self, rho: T, dx: T, df: T) -> bool {
        let adf = df.abs();
        rho * rho <= self.a * adf
            && rho <= self.rho_max
            && T::c(16.0) * self.v2 * rho <= df * df
            && T::c(4.0) * self.v2 * dx.abs() <= adf
    }
}

/// [`monotone_root_from`] that stops as soon as `stop` accepts the iterate (and at the last
/// bit otherwise).
#[inline]
pub fn monotone_root_within<T: Real>(
    c: &[T; 4],
    target: T,
    mut lo: T,
    mut hi: T,
    rising: bool,
    guess: T,
    stop: &RootStop<T>,
) -> (T, T) {
    let zero = T::zero();
    let half = T::c(0.5);
    let mut t = if guess > lo && guess < hi { guess } else { half * (lo + hi) };
    let mut dx_old = (hi - lo).abs();
    let mut dx = dx_old;
    let mut f = eval3(c, t) - target;
    let mut df = deriv3(c, t);
    if stop.accepts(f.abs(), zero, df) {
        return (t, df);
    }
    // f64 needs ~60 bisections at worst to reach the ulp; Newton normally ends in < 6.
    for _ in 0..100 {
        let newton_ok = df != zero && {
            let tn = t - f / df;
            (tn - lo) * (tn - hi) < zero && (T::c(2.0) * f).abs() <= (dx_old * df).abs()
        };
        dx_old = dx;
        if newton_ok {
            dx = f / df;
            let t_old = t;
            t -= dx;
            // The residual after this step is exactly f″(t_old)/2·dx² − c₃·dx³ (Taylor, for a
            // cubic), so the next step would be about that over f′: once that is below the
            // resolution the test below asks of dx, the step that would confirm it is not taken.
            let half_f2 = T::c(3.0) * c[3] * t_old + c[2];
            let residual = (half_f2.abs() + (c[3] * dx).abs()) * dx * dx;
            if residual <= T::c(2.0) * T::EPS * t.abs().max(hi - lo) * df.abs() || stop.accepts(residual, dx, df) {
                break;
            }
        } else {
            dx = half * (hi - lo);
            t = lo + dx;
        }
        if dx.abs() <= T::EPS * T::c(2.0) * t.abs().max(hi - lo) || hi - lo <= T::EPS * t.abs() {
            break;
        }
        f = eval3(c, t) - target;
        if f == zero {
            break;
        }
        df = deriv3(c, t);
        if (f < zero) == rising {
            lo = t;
        } else {
            hi = t;
        }
        if hi - lo <= T::EPS * (lo.abs() + hi.abs()) {
            break;
        }
    }
    (t.max(lo).min(hi), df)
}

/// Splits `[0, len]` at the extrema of a cubic that lie strictly inside, so each piece is
/// monotone. Returns the breakpoints `0 = b0 < ... < bk = len` and their count.
#[inline]
pub fn monotone_pieces<T: Real>(c: &[T; 4], len: T) -> ([T; 4], usize) {
    // Most cells hold no extremum: when v′'s Bernstein coefficients on [0, len] share a sign
    // beyond their rounding, v′ has none of its roots there (convex hull) and no square root or
    // division is needed.
    let (b0, b1, b2) = (c[1], c[1] + c[2] * len, c[1] + (T::c(2.0) * c[2] + T::c(3.0) * c[3] * len) * len);
    let margin = T::c(8.0) * T::EPS * (c[1].abs() + (T::c(2.0) * c[2].abs() + T::c(3.0) * c[3].abs() * len) * len);
    if fmin(fmin(b0, b1), b2) > margin || fmax(fmax(b0, b1), b2) < -margin {
        return ([T::zero(), len, len, len], 2);
    }
    extrema_pieces(c, len)
}

/// [`monotone_pieces`] from the roots of `v′` alone.
#[inline]
fn extrema_pieces<T: Real>(c: &[T; 4], len: T) -> ([T; 4], usize) {
    let zero = T::zero();
    let mut b = [zero, len, len, len];
    let (r, n) = quadratic_roots(T::c(3.0) * c[3], T::c(2.0) * c[2], c[1]);
    let mut k = 1;
    for &x in &r[..n] {
        if x > zero && x < len && x > b[k - 1] {
            b[k] = x;
            k += 1;
        }
    }
    b[k] = len;
    (b, k + 1)
}

/// All real roots of `c3 t³ + c2 t² + c1 t + c0` in ascending order (a double root once).
/// Degenerate leading coefficients fall back to the quadratic and linear cases.
/// Roots are found on the monotone pieces between the extrema, bracketed by the
/// Cauchy bound `1 + max|ci / c3|`.
pub fn cubic_roots<T: Real>(c: &[T; 4]) -> ([T; 3], usize) {
    let zero = T::zero();
    let mut out = [zero; 3];
    if c[3] == zero {
        let (r, n) = quadratic_roots(c[2], c[1], c[0]);
        out[..n].copy_from_slice(&r[..n]);
        return (out, n);
    }
    let bound = T::one() + (c[0] / c[3]).abs().max((c[1] / c[3]).abs()).max((c[2] / c[3]).abs());
    let (ext, ne) = quadratic_roots(T::c(3.0) * c[3], T::c(2.0) * c[2], c[1]);
    let mut knots = [-bound, zero, zero, bound];
    knots[1..=ne].copy_from_slice(&ext[..ne]);
    knots[ne + 1] = bound;
    let nk = ne + 2;
    let mut n = 0;
    // A value that is zero to rounding at an extremum is a double root.
    let scale = c.iter().fold(zero, |m, &x| m.max(x.abs()));
    for &e in &knots[1..nk - 1] {
        let mag = T::c(8.0) * T::EPS * scale * (T::one() + e.abs()).powi(3);
        if eval3(c, e).abs() <= mag && (n == 0 || e != out[n - 1]) {
            out[n] = e;
            n += 1;
        }
    }
    for w in knots[..nk].windows(2) {
        let (lo, hi) = (w[0], w[1]);
        let (flo, fhi) = (eval3(c, lo), eval3(c, hi));
        if (flo < zero && fhi > zero) || (flo > zero && fhi < zero) {
            let r = monotone_root(c, zero, lo, hi);
            if !out[..n].iter().any(|&x| (x - r).abs() <= T::c(16.0) * T::EPS * (T::one() + r.abs())) {
                out[n] = r;
                n += 1;
            }
        }
    }
    out[..n].sort_by(|a, b| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    (out, n)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reproducible numbers in [−1, 1) (a linear congruential sequence) for randomised cases.
    fn uniform(seed: f64) -> impl FnMut() -> f64 {
        let mut x = seed;
        move || {
            x = (x * 9301.0 + 0.49297).fract();
            2.0 * x - 1.0
        }
    }

    fn roots_of(c: [f64; 4]) -> Vec<f64> {
        let (r, n) = cubic_roots(&c);
        r[..n].to_vec()
    }

    fn close(got: &[f64], want: &[f64], tol: f64) {
        assert_eq!(got.len(), want.len(), "got {got:?}, want {want:?}");
        for (g, w) in got.iter().zip(want) {
            assert!((g - w).abs() <= tol * (1.0 + w.abs()), "got {got:?}, want {want:?}");
        }
    }

    #[test]
    fn cubic_range_holds_every_evaluation() {
        // Cubics with wild coefficients, including near-cancelling ones, sampled densely.
        let mut next = uniform(0.271_828_f64);
        let mut tight = 0;
        for case in 0..2000 {
            let scale = [1.0, 1e-3, 1e3][case % 3];
            let c = [next() * scale, next() * 4.0, next() * 8.0, next() * 16.0];
            let len = 1.8 * next().abs();
            let (lo, hi) = cubic_range(&c, len);
            let (mut vlo, mut vhi) = (f64::INFINITY, f64::NEG_INFINITY);
            for i in 0..=400 {
                let v = eval3(&c, len * f64::from(i) / 400.0);
                assert!(v >= lo && v <= hi, "{c:?} on [0, {len}]: {v} outside [{lo}, {hi}]");
                vlo = vlo.min(v);
                vhi = vhi.max(v);
            }
            // The same in f32 arithmetic.
            let c32 = c.map(|v| v as f32);
            let (lo32, hi32) = cubic_range(&c32, len as f32);
            for i in 0..=400 {
                let v = eval3(&c32, len as f32 * i as f32 / 400.0);
                assert!(v >= lo32 && v <= hi32, "f32 {c32:?}: {v} outside [{lo32}, {hi32}]");
            }
            if hi - lo <= 2.0 * (vhi - vlo) + 1e-9 {
                tight += 1;
            }
        }
        // A bound, not a blanket: mostly within twice the sampled range.
        assert!(tight > 1500, "only {tight} of 2000 bounds within 2× the range");
    }

    /// A monotone piece `[sa, sb]` of a random cubic, a target value inside it and its root by
    /// plain bisection to the last bit.
    struct RootCase {
        c: [f64; 4],
        len: f64,
        sa: f64,
        sb: f64,
        rising: bool,
        target: f64,
        want: f64,
        secant: f64,
    }

    fn root_cases(seed: f64, cubics: usize) -> Vec<RootCase> {
        let mut next = uniform(seed);
        let mut cases = vec![];
        for _ in 0..cubics {
            let c = [next(), next() * 4.0, next() * 8.0, next() * 16.0];
            let len = 0.1 + 1.7 * next().abs();
            let (b, nb) = monotone_pieces(&c, len);
            for p in 0..nb - 1 {
                let (sa, sb) = (b[p], b[p + 1]);
                let (va, vb) = (eval3(&c, sa), eval3(&c, sb));
                if va == vb {
                    continue;
                }
                let rising = vb > va;
                let target = va + (vb - va) * (0.5 + 0.49 * next());
                let (mut lo, mut hi) = (sa, sb);
                for _ in 0..200 {
                    let m = 0.5 * (lo + hi);
                    if (eval3(&c, m) < target) == rising {
                        lo = m;
                    } else {
                        hi = m;
                    }
                }
                let secant = sa + (sb - sa) * (target - va) / (vb - va);
                cases.push(RootCase { c, len, sa, sb, rising, target, want: 0.5 * (lo + hi), secant });
            }
        }
        cases
    }

    /// Horner's rounding at `t`: a few of these bound the error of `eval3`.
    fn horner_ulps(c: &[f64; 4], t: f64, target: f64) -> f64 {
        let horner: f64 = (0..4).map(|i| (c[i] * t.powi(i as i32)).abs()).sum();
        64.0 * f64::EPSILON * (horner + target.abs())
    }

    #[test]
    fn monotone_root_within_stops_inside_its_bound() {
        // What the split's error bound needs of an early stop: the residual ρ within the
        // budget, and the true root (bisection) within 2ρ/|v′| of the iterate.
        let mut next = uniform(0.577_215_f64);
        let (mut checked, mut early) = (0, 0);
        for RootCase { c, len, sa, sb, rising, target, want, secant } in root_cases(0.577_215, 400) {
            let v2 = (2.0 * c[2]).abs().max((2.0 * c[2] + 6.0 * c[3] * len).abs());
            for a in [1e-14, 1e-9, 1e-5, 1e-2, 1.0] {
                let stop = RootStop { a, rho_max: 0.3 * next().abs(), v2 };
                let (got, dv) = monotone_root_within(&c, target, sa, sb, rising, secant, &stop);
                assert!(got >= sa && got <= sb, "{c:?}: {got} outside [{sa}, {sb}]");
                let rho = (eval3(&c, got) - target).abs();
                let ulps = horner_ulps(&c, got, target);
                if (got - want).abs() <= 1e-12 * len || rho <= ulps {
                    continue; // found to the last bit
                }
                early += 1;
                assert!(rho * rho <= a * dv.abs() * (1.0 + 1e-9) + ulps, "{c:?} = {target}: ρ = {rho}, a = {a}");
                assert!(rho <= stop.rho_max + ulps, "{c:?} = {target}: ρ = {rho} > {}", stop.rho_max);
                let lambda = (got - want).abs();
                assert!(
                    lambda <= 2.0 * rho / dv.abs() + 1e-12 * len,
                    "{c:?} = {target}: root {lambda} away, ρ = {rho}"
                );
                checked += 1;
            }
        }
        assert!(early > 500 && checked == early, "{early} early stops");
    }

    #[test]
    fn monotone_root_from_any_start_reaches_the_root() {
        let mut checked = 0;
        for RootCase { c, len, sa, sb, rising, target, want, secant } in root_cases(0.271_828, 500) {
            for guess in [secant, 0.5 * (sa + sb), sa, sb, sa - 1.0, sb + 5.0, f64::NAN, want + 1e-9] {
                let (got, dv) = monotone_root_from(&c, target, sa, sb, rising, guess);
                assert!(got >= sa && got <= sb, "{c:?} from {guess}: {got} outside [{sa}, {sb}]");
                // Within a few ulps of the value (Horner's rounding), or of the position.
                let near_value = (eval3(&c, got) - target).abs() <= horner_ulps(&c, got, target);
                let near_position = (got - want).abs() <= 1e-12 * len;
                assert!(near_value || near_position, "{c:?} = {target} from {guess}: {got}, want {want}");
                assert!((dv - deriv3(&c, got)).abs() <= 1e-6 * (1.0 + dv.abs()), "derivative at the root");
                checked += 1;
            }
        }
        assert!(checked > 3000, "{checked} roots checked");
    }

    #[test]
    fn cubic_three_roots() {
        // x³ − 6x² − 9x + 54 = (x + 3)(x − 3)(x − 6)
        close(&roots_of([54.0, -9.0, -6.0, 1.0]), &[-3.0, 3.0, 6.0], 1e-13);
        // −0.25x³ + 2.475x² + 0.25x = −0.25 x (x + 0.1)(x − 10)
        close(&roots_of([0.0, 0.25, 2.475, -0.25]), &[-0.1, 0.0, 10.0], 1e-13);
        // 10x³ − 100x² − 0.1x + 1 = 10 (x − 0.1)(x + 0.1)(x − 10)
        close(&roots_of([1.0, -0.1, -100.0, 10.0]), &[-0.1, 0.1, 10.0], 1e-13);
    }

    #[test]
    fn cubic_f32() {
        let (r, n) = cubic_roots(&[54.0f32, -9.0, -6.0, 1.0]);
        assert_eq!(n, 3);
        for (g, w) in r.iter().zip([-3.0f32, 3.0, 6.0]) {
            assert!((g - w).abs() < 1e-5, "{r:?}");
        }
    }

    #[test]
    fn degenerate_leading_coefficients() {
        // Quadratic: x² − 5x + 6
        close(&roots_of([6.0, -5.0, 1.0, 0.0]), &[2.0, 3.0], 1e-15);
        // Linear: 2x − 1
        close(&roots_of([-1.0, 2.0, 0.0, 0.0]), &[0.5], 1e-15);
        // Constant: no roots
        close(&roots_of([1.0, 0.0, 0.0, 0.0]), &[], 0.0);
        // Quadratic without real roots
        close(&roots_of([1.0, 0.0, 1.0, 0.0]), &[], 0.0);
    }

    #[test]
    fn double_roots() {
        // (x − 1)² (x + 2) = x³ − 3x + 2
        close(&roots_of([2.0, -3.0, 0.0, 1.0]), &[-2.0, 1.0], 1e-12);
        // x²(x − 4): double root at 0
        close(&roots_of([0.0, 0.0, -4.0, 1.0]), &[0.0, 4.0], 1e-12);
        // Quadratic double root: (x − 2)²
        close(&roots_of([4.0, -4.0, 1.0, 0.0]), &[2.0], 1e-15);
    }

    #[test]
    fn stable_quadratic_no_cancellation() {
        // x² − 1e8 x + 1: roots ≈ 1e-8 and 1e8; the naive formula loses the small one.
        let (r, n) = quadratic_roots(1.0f64, -1e8, 1.0);
        assert_eq!(n, 2);
        assert!((r[0] - 1e-8).abs() < 1e-20, "{r:?}");
        assert!((r[1] - 1e8).abs() < 1e-6, "{r:?}");
        // a = 0 exactly: the extremum of a cubic with zero cubic coefficient is not lost.
        let (r, n) = quadratic_roots(0.0f64, 2.0, -1.0);
        assert_eq!((n, r[0]), (1, 0.5));
    }

    #[test]
    fn monotone_pieces_of_cubic() {
        // Extrema of x³ − 6x² − 9x + 54: 3x² − 12x − 9 = 0 → x = 2 ± √7.
        let c = [54.0, -9.0, -6.0, 1.0];
        let (b, n) = monotone_pieces(&c, 10.0);
        assert_eq!(n, 3);
        assert!((b[1] - (2.0 + 7f64.sqrt())).abs() < 1e-13);
        // Zero cubic coefficient: quadratic with its vertex at 0.5 inside [0, 1].
        let (b, n) = monotone_pieces(&[0.0, 1.0, -1.0, 0.0], 1.0);
        assert_eq!((n, b[1]), (3, 0.5));
    }

    #[test]
    fn monotone_shortcut_agrees_with_the_extrema() {
        let mut next = uniform(0.577_215_f64);
        let mut short = 0;
        for case in 0..20_000 {
            let scale = [1.0, 1e-4, 1e4][case % 3];
            let c = [next(), next() * scale, next() * 3.0, next() * 2.0];
            let len = 1.5 * next().abs();
            let got = monotone_pieces(&c, len);
            let want = extrema_pieces(&c, len);
            assert_eq!(got, want, "{c:?} on [0, {len}]");
            short += usize::from(got.1 == 2);
        }
        assert!(short > 5000, "{short}: the shortcut case is exercised");
    }

    #[test]
    fn shift_is_exact_reexpansion() {
        let c: [f64; 4] = [0.3, -1.2, 0.7, 2.5];
        let q = shift3(&c, 0.4);
        for u in [0.0, 0.1, 0.5, 1.3] {
            assert!((eval3(&q, u) - eval3(&c, 0.4 + u)).abs() < 1e-14);
        }
    }
}
