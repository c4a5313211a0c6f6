//! Piecewise-linear transfer functions (DESIGN §3): absorption σ(v) ≥ 0 per world length and
//! linear RGB colour c(v), linear between control points, constant outside them.

use crate::error::{invalid, Result};
use crate::real::Real;

/// A validated piecewise-linear transfer function.
#[derive(Debug, Clone, PartialEq)]
pub struct TransferFunction {
    density: Vec<f64>,
    absorption: Vec<f64>,
    color: Vec<[f64; 3]>,
    opacity_scale: f64,
}

fn check_positions(field: &str, d: &[f64]) -> Result<()> {
    if d.len() < 2 {
        return Err(invalid(field, format!("{} control points; at least 2 are needed", d.len())));
    }
    for (i, x) in d.iter().enumerate() {
        if !x.is_finite() {
            return Err(invalid(field, format!("position {i} is {x:?}; positions must be finite")));
        }
        if i > 0 && *x < d[i - 1] {
            return Err(invalid(
                field,
                format!("positions must not decrease, but [{}] = {} > [{i}] = {x}", i - 1, d[i - 1]),
            ));
        }
        if i > 1 && *x == d[i - 2] {
            return Err(invalid(
                field,
                format!(
                    "[{}], [{}] and [{i}] are all {x}: at most two points may share a position (a step)",
                    i - 2,
                    i - 1
                ),
            ));
        }
    }
    Ok(())
}

fn check_absorption(field: &str, a: &[f64]) -> Result<()> {
    for (i, x) in a.iter().enumerate() {
        if !x.is_finite() || *x < 0.0 {
            return Err(invalid(field, format!("value {i} is {x:?}; absorption must be finite and ≥ 0")));
        }
    }
    Ok(())
}

fn check_color(field: &str, c: &[[f64; 3]]) -> Result<()> {
    for (i, rgb) in c.iter().enumerate() {
        if rgb.iter().any(|x| !x.is_finite() || !(0.0..=1.0).contains(x)) {
            return Err(invalid(field, format!("colour {i} is {rgb:?}; components must lie in [0, 1]")));
        }
    }
    Ok(())
}

/// Piecewise-linear interpolation with constant extrapolation; at a step (two points at one
/// position) the upper side applies (right-continuous, DESIGN §3).
fn interp<const K: usize>(pos: &[f64], val: &[[f64; K]], v: f64) -> [f64; K] {
    let n = pos.len();
    if v < pos[0] {
        return val[0];
    }
    if v >= pos[n - 1] {
        return val[n - 1];
    }
    let k = pos.partition_point(|&d| d <= v); // pos[k-1] <= v < pos[k]
    let w = (v - pos[k - 1]) / (pos[k] - pos[k - 1]);
    std::array::from_fn(|c| val[k - 1][c] + (val[k][c] - val[k - 1][c]) * w)
}

/// [`interp`]'s limit from below at `v` (the lower side of a step there).
fn interp_left<const K: usize>(pos: &[f64], val: &[[f64; K]], v: f64) -> [f64; K] {
    let n = pos.len();
    if v <= pos[0] {
        return val[0];
    }
    if v > pos[n - 1] {
        return val[n - 1];
    }
    let k = pos.partition_point(|&d| d < v); // pos[k-1] < v <= pos[k]
    let w = (v - pos[k - 1]) / (pos[k] - pos[k - 1]);
    std::array::from_fn(|c| val[k - 1][c] + (val[k][c] - val[k - 1][c]) * w)
}

impl TransferFunction {
    /// A TF from control points `density[0] ≤ … ≤ density[N−1]` with absorption and colour; at
    /// most two points share a position: a step (jump) there, right-continuous.
    pub fn new(density: Vec<f64>, absorption: Vec<f64>, color: Vec<[f64; 3]>) -> Result<Self> {
        check_positions("tf.density", &density)?;
        if absorption.len() != density.len() {
            return Err(invalid(
                "tf.absorption",
                format!("{} values for {} density points", absorption.len(), density.len()),
            ));
        }
        if color.len() != density.len() {
            return Err(invalid("tf.color", format!("{} colours for {} density points", color.len(), density.len())));
        }
        check_absorption("tf.absorption", &absorption)?;
        check_color("tf.color", &color)?;
        Ok(TransferFunction { density, absorption, color, opacity_scale: 1.0 })
    }

    /// Merges separate absorption and colour axes (as TF editors have them) exactly into one
    /// point list on the union of both axes' positions (both are piecewise linear there).
    pub fn from_axes(absorption: &[(f64, f64)], color: &[(f64, [f64; 3])]) -> Result<Self> {
        let apos: Vec<f64> = absorption.iter().map(|p| p.0).collect();
        let cpos: Vec<f64> = color.iter().map(|p| p.0).collect();
        check_positions("tf.absorption_points", &apos)?;
        check_positions("tf.color_points", &cpos)?;
        let aval: Vec<[f64; 1]> = absorption.iter().map(|p| [p.1]).collect();
        check_absorption("tf.absorption_points", &absorption.iter().map(|p| p.1).collect::<Vec<_>>())?;
        let cval: Vec<[f64; 3]> = color.iter().map(|p| p.1).collect();
        check_color("tf.color_points", &cval)?;
        let mut unique: Vec<f64> = apos.iter().chain(&cpos).copied().collect();
        unique.sort_by(f64::total_cmp);
        unique.dedup();
        // A step on either axis is a step of the merged TF: its position twice, the values
        // from below, then from above (the other axis is continuous there).
        let (mut density, mut absorption, mut color) = (Vec::new(), Vec::new(), Vec::new());
        for &v in &unique {
            let steps = |pos: &[f64]| pos.iter().filter(|&&x| x == v).count() > 1;
            if steps(&apos) || steps(&cpos) {
                density.push(v);
                absorption.push(interp_left(&apos, &aval, v)[0]);
                color.push(interp_left(&cpos, &cval, v));
            }
            density.push(v);
            absorption.push(interp(&apos, &aval, v)[0]);
            color.push(interp(&cpos, &cval, v));
        }
        TransferFunction::new(density, absorption, color)
    }

    /// The paper's TFs: triangular absorption peaks at `centers` with full width `width`
    /// (zero at `c ± width/2`), height `absorption` (one value for all or one per peak) and a
    /// constant colour per peak. Peaks must not overlap.
    pub fn peaks(centers: &[f64], width: f64, absorption: &[f64], colors: &[[f64; 3]]) -> Result<Self> {
        if centers.is_empty() {
            return Err(invalid("peaks.centers", "no peaks given"));
        }
        if !width.is_finite() || width <= 0.0 {
            return Err(invalid("peaks.width", format!("{width:?}: must be finite and > 0")));
        }
        let pick = |field: &str, n: usize| -> Result<()> {
            if n == 1 || n == centers.len() {
                Ok(())
            } else {
                Err(invalid(
                    field.to_string(),
                    format!("{n} values for {} peaks (give 1 or one per peak)", centers.len()),
                ))
            }
        };
        pick("peaks.absorption", absorption.len())?;
        pick("peaks.colors", colors.len())?;
        let h = width / 2.0;
        let mut density = Vec::new();
        let mut absn = Vec::new();
        let mut color = Vec::new();
        for (i, &c) in centers.iter().enumerate() {
            if let Some(&prev) = density.last() {
                if c - h <= prev {
                    return Err(invalid(
                        "peaks.centers",
                        format!("peak {i} at {c} overlaps the previous one (width {width})"),
                    ));
                }
            }
            let a = absorption[if absorption.len() == 1 { 0 } else { i }];
            let rgb = colors[if colors.len() == 1 { 0 } else { i }];
            density.extend([c - h, c, c + h]);
            absn.extend([0.0, a, 0.0]);
            color.extend([rgb; 3]);
        }
        TransferFunction::new(density, absn, color).map_err(|e| match e {
            crate::Error::InvalidArgument { field, reason } => invalid(field.replace("tf.", "peaks."), reason),
            other => other,
        })
    }

    /// Returns the TF with σ multiplied by `scale` (≥ 0, finite).
    pub fn with_opacity_scale(mut self, scale: f64) -> Result<Self> {
        if !scale.is_finite() || scale < 0.0 {
            return Err(invalid("opacity_scale", format!("{scale:?}: must be finite and ≥ 0")));
        }
        self.opacity_scale = scale;
        Ok(self)
    }

    /// Control-point positions.
    pub fn density(&self) -> &[f64] {
        &self.density
    }
    /// Absorption at the control points (before `opacity_scale`).
    pub fn absorption(&self) -> &[f64] {
        &self.absorption
    }
    /// Colour at the control points.
    pub fn color(&self) -> &[[f64; 3]] {
        &self.color
    }
    /// The global factor on σ.
    pub fn opacity_scale(&self) -> f64 {
        self.opacity_scale
    }

    /// σ(v) including `opacity_scale`.
    pub fn sigma(&self, v: f64) -> f64 {
        let a: Vec<[f64; 1]> = self.absorption.iter().map(|&x| [x]).collect();
        interp(&self.density, &a, v)[0] * self.opacity_scale
    }
    /// c(v).
    pub fn rgb(&self, v: f64) -> [f64; 3] {
        interp(&self.density, &self.color, v)
    }

    /// The per-interval linear forms in working precision, `opacity_scale` folded in.
    pub fn table<T: Real>(&self) -> TfTable<T> {
        TfTable::new(self)
    }
}

/// One TF interval: σ(v) = `sigma0 + sigma_slope (v − d0)`, c(v) = `color0 + color_slope (v − d0)`.
#[derive(Debug, Clone, Copy, Default)]
pub struct Interval<T> {
    /// Left end (data units; −∞ for the lower extrapolation interval is stored as the first point).
    pub d0: T,
    /// σ at `d0`.
    pub sigma0: T,
    /// dσ/dv.
    pub sigma_slope: T,
    /// c at `d0`.
    pub color0: [T; 3],
    /// dc/dv.
    pub color_slope: [T; 3],
    /// max σ over the interval (0 means the interval is empty space).
    pub sigma_max: T,
}

/// The length of the prefix of sorted `d` where `pred` holds (`partition_point`): counted
/// without branches for the short lists transfer functions have, where a binary search's
/// unpredictable steps cost more than a pass.
#[inline(always)]
pub fn count_sorted<T: Copy>(d: &[T], pred: impl Fn(T) -> bool) -> usize {
    if d.len() <= 16 {
        d.iter().map(|&x| usize::from(pred(x))).sum()
    } else {
        d.partition_point(|&x| pred(x))
    }
}

/// Number of values `<= v` in sorted `d` ([`count_sorted`]).
#[inline(always)]
pub fn count_le<T: Real>(d: &[T], v: T) -> usize {
    count_sorted(d, |x| x <= v)
}

/// Number of values `< v` in sorted `d` ([`count_sorted`]).
#[inline(always)]
pub fn count_lt<T: Real>(d: &[T], v: T) -> usize {
    count_sorted(d, |x| x < v)
}

/// A TF prepared for integration: points in working precision and N + 1 intervals, interval
/// `k` spanning `[d[k−1], d[k]]` (interval 0 and N are the constant extrapolations).
#[derive(Debug, Clone)]
pub struct TfTable<T> {
    /// Control-point positions.
    pub d: Vec<T>,
    /// σ at the control points (scaled).
    pub sigma: Vec<T>,
    /// The N + 1 intervals.
    pub intervals: Vec<Interval<T>>,
    /// The set where σ > 0, as sorted disjoint pieces (`lo`, `lo` included, `hi`, `hi` included).
    pub(crate) support: Vec<(T, bool, T, bool)>,
    /// Per control point, `1 / (2K)` for its crossing cost `K` ([`crossing_costs`]).
    pub root_inv_cost: Vec<T>,
    /// Per control point, the largest residual a crossing may keep: half the gap to the nearest
    /// other point, so the next point's root stays bracketed.
    pub root_rho_max: Vec<T>,
}

/// What misplacing the crossing of each control point costs (DESIGN §6.7): a split point whose
/// residual is `ρ = |v − d_k|`, with the slope of v at least `m` in between, moves a stretch of
/// length `λ ≤ ρ/m` into the neighbouring interval, whose linear σ and colour differ from the
/// right ones by at most `Δσ′·ρ` and `Δc′·ρ` there (both pieces agree at `d_k`). The emission
/// changes by at most `(Δσ′·c_near + σ_near·Δc′)·ρλ`, the optical depth by `Δσ′·ρλ`, which
/// changes what lies behind by at most `c_max` times that; all of it is scaled by the
/// transmittance in front. So the error in any channel is at most `T·K·ρ²/m` with
/// `K = Δσ′·(max(c_near, 1) + max(c_max, 1)) + σ_near·Δc′` (the 1s for the opacity channel).
/// Returns `(K, ρ_max)` per point, `ρ_max` half the gap to the nearest other point (infinite for
/// a lone point), which bounds `ρ` and so `σ_near`, `c_near`.
pub fn crossing_costs(tf: &TransferFunction) -> Vec<(f64, f64)> {
    let (d, s) = (&tf.density, tf.opacity_scale);
    let n = d.len();
    let sigma = |k: usize| tf.absorption[k] * s;
    // Slopes of the interval below point k (k = 0: the constant extrapolation) and above it.
    // Interval k spans [d[k−1], d[k]]; a step's zero-width interval has no slope.
    let flat = |k: usize| k == 0 || k == n || d[k] == d[k - 1];
    let sigma_slope = |k: usize| if flat(k) { 0.0 } else { (sigma(k) - sigma(k - 1)) / (d[k] - d[k - 1]) };
    let color_slope = |k: usize, c: usize| {
        if flat(k) {
            0.0
        } else {
            (tf.color[k][c] - tf.color[k - 1][c]) / (d[k] - d[k - 1])
        }
    };
    let c_max = tf.color.iter().flatten().fold(0.0f64, |m, &c| m.max(c.abs()));
    (0..n)
        .map(|k| {
            // A step: σ or c jumps there, so a misplaced split point costs in proportion to
            // its distance, not its square; its crossings are found to the last bit.
            if (k > 0 && d[k - 1] == d[k]) || (k + 1 < n && d[k + 1] == d[k]) {
                return (f64::INFINITY, 0.0);
            }
            let below = if k > 0 { d[k] - d[k - 1] } else { f64::INFINITY };
            let above = if k + 1 < n { d[k + 1] - d[k] } else { f64::INFINITY };
            let rho_max = 0.5 * below.min(above);
            let d_sigma = (sigma_slope(k + 1) - sigma_slope(k)).abs();
            let d_color = (0..3).fold(0.0f64, |m, c| m.max((color_slope(k + 1, c) - color_slope(k, c)).abs()));
            // Within ρ_max of d_k the value stays in the two intervals next to it.
            let sigma_near = (k.saturating_sub(1)..(k + 2).min(n)).fold(0.0f64, |m, j| m.max(sigma(j)));
            let c_slope = (0..3).fold(0.0f64, |m, c| m.max(color_slope(k, c).abs()).max(color_slope(k + 1, c).abs()));
            let c_here = tf.color[k].iter().fold(0.0f64, |m, &c| m.max(c.abs()));
            let c_near = if c_slope == 0.0 { c_here } else { c_here + c_slope * rho_max };
            let mut cost = d_sigma * (c_near.max(1.0) + c_max.max(1.0));
            if d_color > 0.0 {
                cost += sigma_near * d_color;
            }
            (cost, rho_max)
        })
        .collect()
}

impl<T: Real> TfTable<T> {
    fn new(tf: &TransferFunction) -> Self {
        let n = tf.density.len();
        let s = tf.opacity_scale;
        let d: Vec<T> = tf.density.iter().map(|&x| T::c(x)).collect();
        let sigma: Vec<T> = tf.absorption.iter().map(|&x| T::c(x * s)).collect();
        let mut intervals = Vec::with_capacity(n + 1);
        let constant = |i: usize| Interval {
            d0: T::c(tf.density[i]),
            sigma0: T::c(tf.absorption[i] * s),
            sigma_slope: T::zero(),
            color0: tf.color[i].map(T::c),
            color_slope: [T::zero(); 3],
            sigma_max: T::c(tf.absorption[i] * s),
        };
        intervals.push(constant(0));
        for k in 1..n {
            let (d0, d1) = (tf.density[k - 1], tf.density[k]);
            let w = d1 - d0;
            let (a0, a1) = (tf.absorption[k - 1] * s, tf.absorption[k] * s);
            if w == 0.0 {
                // A step's interval has zero width: no value lies in it (at the step the upper
                // side applies), only a split segment of zero length between its two crossings.
                intervals.push(Interval { sigma_max: T::zero(), ..constant(k) });
                continue;
            }
            intervals.push(Interval {
                d0: T::c(d0),
                sigma0: T::c(a0),
                sigma_slope: T::c((a1 - a0) / w),
                color0: tf.color[k - 1].map(T::c),
                color_slope: std::array::from_fn(|c| T::c((tf.color[k][c] - tf.color[k - 1][c]) / w)),
                sigma_max: T::c(a0.max(a1)),
            });
        }
        intervals.push(constant(n - 1));
        // Where σ > 0: per interval, its span with each end included when σ > 0 there; pieces
        // that meet at an included point merge.
        let mut support: Vec<(T, bool, T, bool)> = Vec::new();
        let zero = T::zero();
        let mut push = |lo: T, lo_in: bool, hi: T, hi_in: bool| match support.last_mut() {
            Some(last) if last.2 == lo && (last.3 || lo_in) => {
                last.2 = hi;
                last.3 = hi_in;
            }
            _ => support.push((lo, lo_in, hi, hi_in)),
        };
        // σ at a point's position: the upper side of a step there (right-continuous).
        let at = |k: usize| if k + 1 < n && tf.density[k + 1] == tf.density[k] { sigma[k + 1] } else { sigma[k] };
        if sigma[0] > zero {
            push(T::neg_infinity(), false, d[0], at(0) > zero);
        }
        for k in 1..n {
            let (s0, s1) = (sigma[k - 1], sigma[k]);
            // A step's zero-width interval holds no value.
            if (s0 > zero || s1 > zero) && tf.density[k - 1] != tf.density[k] {
                push(d[k - 1], at(k - 1) > zero, d[k], at(k) > zero);
            }
        }
        if sigma[n - 1] > zero {
            push(d[n - 1], true, T::infinity(), false);
        }
        let costs = crossing_costs(tf);
        // K = 0 (nothing changes at the point) accepts any residual: 1/(2K) = ∞.
        let root_inv_cost = costs.iter().map(|&(k, _)| T::c(0.5 / k)).collect();
        let root_rho_max = costs.iter().map(|&(_, r)| T::c(r)).collect();
        TfTable { d, sigma, intervals, support, root_inv_cost, root_rho_max }
    }

    /// Number of control points whose position is `<= v` (interval index just above `v`).
    #[inline(always)]
    pub fn upper(&self, v: T) -> usize {
        count_le(&self.d, v)
    }
    /// Number of control points whose position is `< v` (interval index just below `v`).
    #[inline(always)]
    pub fn lower(&self, v: T) -> usize {
        count_lt(&self.d, v)
    }

    /// Identifies [`TfTable::empty_on`] (the support, in this precision): equal keys, equal
    /// answers. Keys the cell mask a volume keeps between renders.
    pub fn empty_key(&self) -> Vec<u64> {
        let mut key = vec![0, T::EPS.to_f64().to_bits()];
        for &(lo, lo_in, hi, hi_in) in &self.support {
            key.extend([lo.to_f64().to_bits(), u64::from(lo_in), hi.to_f64().to_bits(), u64::from(hi_in)]);
        }
        key
    }

    /// True when σ = 0 on all of `[lo, hi]`: nothing there absorbs or emits.
    #[inline]
    pub fn empty_on(&self, lo: T, hi: T) -> bool {
        // The first piece of the support that does not end before lo; [lo, hi] meets the
        // support iff that piece starts at or before hi.
        let i = count_sorted(&self.support, |p| p.2 < lo || (p.2 == lo && !p.3));
        match self.support.get(i) {
            None => true,
            Some(p) => !(p.0 < hi || (p.0 == hi && p.1)),
        }
    }

    /// σ and c at value `v` (scaled σ); NaN (missing data) is transparent: σ = 0.
    #[inline(always)]
    pub fn eval(&self, v: T) -> (T, [T; 3]) {
        if v.is_nan() {
            return (T::zero(), [T::zero(); 3]);
        }
        let k = self.upper(v);
        let iv = &self.intervals[k];
        let x = if k == 0 || k == self.d.len() { T::zero() } else { v - iv.d0 };
        ((iv.sigma0 + iv.sigma_slope * x).max(T::zero()), std::array::from_fn(|c| iv.color0[c] + iv.color_slope[c] * x))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_field() {
        let e = TransferFunction::new(vec![1.0, 0.0], vec![1.0, 1.0], vec![[0.0; 3]; 2]).unwrap_err();
        assert!(e.to_string().contains("tf.density") && e.to_string().contains("decrease"), "{e}");
        let e = TransferFunction::new(vec![0.0, 1.0, 1.0, 1.0], vec![1.0; 4], vec![[0.0; 3]; 4]).unwrap_err();
        assert!(e.to_string().contains("tf.density") && e.to_string().contains("at most two"), "{e}");
        let e = TransferFunction::new(vec![0.0], vec![1.0], vec![[0.0; 3]]).unwrap_err();
        assert!(e.to_string().contains("at least 2"), "{e}");
        let e = TransferFunction::new(vec![0.0, 1.0], vec![1.0, -1.0], vec![[0.0; 3]; 2]).unwrap_err();
        assert!(e.to_string().contains("tf.absorption"), "{e}");
        let e = TransferFunction::new(vec![0.0, 1.0], vec![1.0, f64::NAN], vec![[0.0; 3]; 2]).unwrap_err();
        assert!(e.to_string().contains("tf.absorption"), "{e}");
        let e = TransferFunction::new(vec![0.0, 1.0], vec![1.0, 1.0], vec![[0.0, 1.5, 0.0]; 2]).unwrap_err();
        assert!(e.to_string().contains("tf.color"), "{e}");
        let e = TransferFunction::new(vec![0.0, 1.0, 2.0], vec![1.0, 1.0], vec![[0.0; 3]; 3]).unwrap_err();
        assert!(e.to_string().contains("tf.absorption"), "{e}");
        let e = TransferFunction::peaks(&[0.5, 0.52], 0.05, &[1.0], &[[1.0; 3]]).unwrap_err();
        assert!(e.to_string().contains("peaks.centers"), "{e}");
    }

    #[test]
    fn interpolation_and_constant_extrapolation() {
        let tf = TransferFunction::new(vec![0.0, 1.0], vec![2.0, 4.0], vec![[0.0, 0.5, 1.0], [1.0, 0.5, 0.0]])
            .unwrap()
            .with_opacity_scale(0.5)
            .unwrap();
        assert_eq!(tf.sigma(-5.0), 1.0);
        assert_eq!(tf.sigma(0.25), 1.25);
        assert_eq!(tf.sigma(7.0), 2.0);
        assert_eq!(tf.rgb(0.5), [0.5, 0.5, 0.5]);
        let t = tf.table::<f64>();
        assert_eq!(t.eval(0.25).0, 1.25);
        assert_eq!(t.eval(-3.0).0, 1.0);
        assert_eq!(t.eval(3.0).1, [1.0, 0.5, 0.0]);
    }

    #[test]
    fn axes_merge_exactly() {
        let a = [(0.0, 0.0), (0.5, 2.0), (1.0, 0.0)];
        let c = [(0.2, [1.0, 0.0, 0.0]), (0.8, [0.0, 0.0, 1.0])];
        let tf = TransferFunction::from_axes(&a, &c).unwrap();
        assert_eq!(tf.density(), &[0.0, 0.2, 0.5, 0.8, 1.0]);
        for i in 0..=100 {
            let v = -0.2 + 1.4 * f64::from(i) / 100.0;
            let sa = interp(&[0.0, 0.5, 1.0], &[[0.0], [2.0], [0.0]], v)[0];
            let sc = interp(&[0.2, 0.8], &[[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]], v);
            assert!((tf.sigma(v) - sa).abs() < 1e-15);
            for k in 0..3 {
                assert!((tf.rgb(v)[k] - sc[k]).abs() < 1e-15);
            }
        }
    }

    /// The emptiness test by definition: σ > 0 somewhere on [lo, hi]? σ is right-continuous
    /// (`sigma`) and linear inside each interval of non-zero width, where its values reach the
    /// interval's end values as limits.
    fn empty_by_intervals(tf: &TransferFunction, lo: f64, hi: f64) -> bool {
        let (d, a) = (tf.density(), tf.absorption());
        let n = d.len();
        // The values at lo, hi and every control point between.
        if tf.sigma(lo) > 0.0 || tf.sigma(hi) > 0.0 || d.iter().any(|&x| x >= lo && x <= hi && tf.sigma(x) > 0.0) {
            return false;
        }
        // Below the first point σ is a[0].
        if lo < d[0] && a[0] > 0.0 {
            return false;
        }
        for k in 1..n {
            if d[k - 1] == d[k] {
                continue; // a step: no values strictly between
            }
            let (x0, x1) = (lo.max(d[k - 1]), hi.min(d[k]));
            if x0 >= x1 {
                continue;
            }
            // Linear on [d[k−1], d[k]] with these end values: positive on [x0, x1) iff at an end.
            let lin = |x: f64| a[k - 1] + (a[k] - a[k - 1]) * (x - d[k - 1]) / (d[k] - d[k - 1]);
            if lin(x0) > 0.0 || lin(x1) > 0.0 {
                return false;
            }
        }
        true
    }

    #[test]
    fn steps_are_right_continuous() {
        // Up from 0 to 2 at 0.3, down to 0 at 0.6, a colour step at 0.8.
        let tf = TransferFunction::new(
            vec![0.0, 0.3, 0.3, 0.6, 0.6, 0.8, 0.8, 1.0],
            vec![0.0, 0.0, 2.0, 2.0, 0.0, 0.0, 0.0, 0.0],
            vec![[0.1; 3], [0.1; 3], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.5; 3], [0.5; 3], [0.9; 3], [0.9; 3]],
        )
        .unwrap();
        assert_eq!((tf.sigma(0.2999), tf.sigma(0.3), tf.sigma(0.45)), (0.0, 2.0, 2.0));
        assert_eq!((tf.sigma(0.5999), tf.sigma(0.6)), (2.0, 0.0));
        assert_eq!((tf.rgb(0.7999), tf.rgb(0.8)), ([0.5; 3], [0.9; 3]));
        let t = tf.table::<f64>();
        for v in [0.0, 0.2999, 0.3, 0.45, 0.5999, 0.6, 0.7, 0.8, 0.9, 1.0, 2.0] {
            let (sigma, c) = t.eval(v);
            assert_eq!(sigma, tf.sigma(v), "σ at {v}");
            assert_eq!(c, tf.rgb(v), "colour at {v}");
        }
        assert!(t.empty_on(0.0, 0.2999) && !t.empty_on(0.0, 0.3) && !t.empty_on(0.5, 0.6));
        assert!(t.empty_on(0.6, 0.6) && t.empty_on(0.6, 2.0) && !t.empty_on(0.59, 2.0));
        // A step at the first point: below it the lower value, at it the upper.
        let first = TransferFunction::new(vec![0.5, 0.5, 1.0], vec![3.0, 0.0, 0.0], vec![[1.0; 3]; 3]).unwrap();
        assert_eq!((first.sigma(0.4), first.sigma(0.5)), (3.0, 0.0));
        let t = first.table::<f64>();
        assert!(t.empty_on(0.5, 3.0) && !t.empty_on(0.4999, 0.5));
        // Merged axes keep a step on either axis.
        let m = TransferFunction::from_axes(
            &[(0.0, 0.0), (0.5, 0.0), (0.5, 4.0), (1.0, 4.0)],
            &[(0.0, [0.2; 3]), (1.0, [1.0; 3])],
        )
        .unwrap();
        assert_eq!(m.density(), &[0.0, 0.5, 0.5, 1.0]);
        assert_eq!((m.sigma(0.4999), m.sigma(0.5)), (0.0, 4.0));
        assert!((m.rgb(0.5)[0] - 0.6).abs() < 1e-15 && (m.rgb(0.4999)[0] - 0.6).abs() < 1e-4);
    }

    #[test]
    fn count_sorted_is_partition_point() {
        // Both sides of the 16-element switch, probes on, between and outside the points.
        for n in [0usize, 1, 2, 9, 16, 17, 40] {
            let d: Vec<f64> = (0..n).map(|i| (i / 2) as f64 * 0.5).collect(); // with repeats
            for k in -2..(n as i32 + 2) {
                let v = f64::from(k) * 0.25;
                assert_eq!(count_sorted(&d, |x| x <= v), d.partition_point(|&x| x <= v), "n {n}, <= {v}");
                assert_eq!(count_sorted(&d, |x| x < v), d.partition_point(|&x| x < v), "n {n}, < {v}");
            }
        }
    }

    #[test]
    fn empty_on_matches_its_definition() {
        let tfs = [
            TransferFunction::peaks(&[0.2, 0.5, 0.8], 0.1, &[3.0], &[[1.0; 3]]).unwrap(),
            TransferFunction::new(vec![0.0, 0.3, 0.6, 1.0], vec![1.0, 0.0, 2.0, 2.0], vec![[0.5; 3]; 4]).unwrap(),
            TransferFunction::new(vec![0.0, 0.5, 1.0], vec![2.0, 0.0, 3.0], vec![[0.5; 3]; 3]).unwrap(),
            // Steps: up and down, one at the first point, one into another ramp.
            TransferFunction::new(
                vec![0.1, 0.1, 0.3, 0.3, 0.5, 0.7, 0.7, 0.9],
                vec![1.0, 0.0, 0.0, 2.0, 2.0, 0.0, 1.5, 0.0],
                vec![[0.5; 3]; 8],
            )
            .unwrap(),
            TransferFunction::new(vec![0.2, 0.4, 0.4, 0.6, 0.6], vec![0.0, 3.0, 0.0, 0.0, 1.0], vec![[0.5; 3]; 5])
                .unwrap(),
        ];
        let mut x = 0.123_456_f64;
        let mut next = || {
            x = (x * 9301.0 + 0.49297).fract();
            x
        };
        for tf in &tfs {
            let t = tf.table::<f64>();
            let mut probes: Vec<f64> = tf.density().to_vec();
            probes.extend([-0.5, 1.5]);
            for _ in 0..400 {
                probes.push(next() * 1.4 - 0.2);
            }
            for &lo in &probes {
                for &hi in &probes {
                    if lo <= hi {
                        assert_eq!(t.empty_on(lo, hi), empty_by_intervals(tf, lo, hi), "[{lo}, {hi}] with {tf:?}");
                    }
                }
            }
        }
    }

    #[test]
    fn peaks_shape_and_emptiness() {
        let tf =
            TransferFunction::peaks(&[0.25, 0.75], 0.1, &[10.0, 20.0], &[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]).unwrap();
        assert_eq!(tf.sigma(0.25), 10.0);
        assert!((tf.sigma(0.225) - 5.0).abs() < 1e-12);
        assert_eq!(tf.sigma(0.5), 0.0);
        assert_eq!(tf.rgb(0.76), [0.0, 1.0, 0.0]);
        let t = tf.table::<f64>();
        assert!(t.empty_on(0.31, 0.69));
        assert!(t.empty_on(-1.0, 0.2));
        assert!(t.empty_on(0.2, 0.2));
        assert!(!t.empty_on(0.25, 0.25));
        assert!(!t.empty_on(0.29, 0.71));
        assert!(!t.empty_on(0.699, 0.7001));
        assert!(t.empty_on(0.8, 2.0));
    }
}
