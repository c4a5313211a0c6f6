//! The paper's other modes (DESIGN §5): pre-integrated stepping, scale-invariant DVR in data
//! space, multiple semi-transparent isosurfaces, and Phong shading with the analytic gradient.

use std::sync::{Arc, Mutex};

use crate::accel::EmptySpace;
use crate::grid::{Grid, Voxel};
use crate::integrate::{
    cells, for_each_crossing, midpoints, segment, split_cell, split_cell_in, Composite, Emission, Quadrature, Ray,
    RayParams, Rgba, RootBudget, SegmentSigma,
};
use crate::poly::{eval3, monotone_pieces};
use crate::real::Real;
use crate::tf::{TfTable, TransferFunction};

// ---------------------------------------------------------------------------------------------
// Shading

/// Phong shading with a headlight (light at the eye, in camera space): the emitted colour is
/// `c·(ambient + diffuse·|n·l|) + specular·|n·l|^shininess`, all of it weighted by σ like the
/// colour (the specular term is emission too, not added independently of absorption).
/// Two-sided (`|n·l|`), since a DVR gradient has no inside. The ε bound assumes shaded colours
/// ≤ 1, which holds when ambient + diffuse + specular ≤ 1 (the defaults).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shading {
    /// Ambient weight.
    pub ambient: f64,
    /// Diffuse weight.
    pub diffuse: f64,
    /// Specular weight.
    pub specular: f64,
    /// Phong exponent.
    pub shininess: f64,
}

impl Default for Shading {
    fn default() -> Self {
        Shading { ambient: 0.3, diffuse: 0.6, specular: 0.1, shininess: 20.0 }
    }
}

/// Gradient of the trilinear interpolant of corners `c[x+2y+4z]` at local `f ∈ [0,1]³`, in
/// grid units (per vertex step).
#[inline(always)]
pub fn trilinear_gradient<T: Real>(c: &[T; 8], f: [T; 3]) -> [T; 3] {
    let one = T::one();
    let (x, y, z) = (f[0], f[1], f[2]);
    let (mx, my, mz) = (one - x, one - y, one - z);
    [
        my * mz * (c[1] - c[0]) + y * mz * (c[3] - c[2]) + my * z * (c[5] - c[4]) + y * z * (c[7] - c[6]),
        mx * mz * (c[2] - c[0]) + x * mz * (c[3] - c[1]) + mx * z * (c[6] - c[4]) + x * z * (c[7] - c[5]),
        mx * my * (c[4] - c[0]) + x * my * (c[5] - c[1]) + mx * y * (c[6] - c[2]) + x * y * (c[7] - c[3]),
    ]
}

/// Shading in working precision, with what it needs of the ray.
#[derive(Debug, Clone, Copy)]
pub struct ShadeParams<T> {
    /// Weights.
    pub ambient: T,
    /// Diffuse weight.
    pub diffuse: T,
    /// Specular weight.
    pub specular: T,
    /// Exponent.
    pub shininess: T,
    /// The exponent when it is a whole number up to [`MAX_INT_SHININESS`] (Phong exponents
    /// usually are): the power is then taken by repeated squaring, a few multiplications, where
    /// `powf` took a third of a shaded render.
    pub int_shininess: Option<u32>,
    /// 1 / spacing: grid gradient → world gradient.
    pub inv_spacing: [T; 3],
}

/// The largest exponent [`ShadeParams`] raises by repeated squaring (larger ones go to `powf`).
pub const MAX_INT_SHININESS: u32 = 1024;

/// `x^n` by repeated squaring (binary exponentiation): at most 2·⌊log₂ n⌋ products. Squaring
/// doubles a relative error, so the result is within about `n − 1` ulp of `x^n`: the order of
/// what any power makes of its argument's own rounding (`x^n` has condition number `n`, and
/// `|n·l|` comes out of a dot product, a square root and a division).
#[inline(always)]
pub fn pow_int<T: Real>(x: T, mut n: u32) -> T {
    let (mut acc, mut base) = (T::one(), x);
    while n > 0 {
        if n & 1 == 1 {
            acc *= base;
        }
        n >>= 1;
        if n > 0 {
            base *= base;
        }
    }
    acc
}

impl<T: Real> ShadeParams<T> {
    /// From the public parameters and the volume's spacing.
    pub fn new(s: &Shading, spacing: [f64; 3]) -> Self {
        ShadeParams {
            ambient: T::c(s.ambient),
            diffuse: T::c(s.diffuse),
            specular: T::c(s.specular),
            shininess: T::c(s.shininess),
            #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
            int_shininess: (s.shininess.fract() == 0.0 && (0.0..=f64::from(MAX_INT_SHININESS)).contains(&s.shininess))
                .then_some(s.shininess as u32),
            inv_spacing: spacing.map(|x| T::c(1.0 / x)),
        }
    }

    /// Shaded colour for base colour `c`, grid gradient `g`, world ray direction `d_world`
    /// (unit). With a zero gradient the colour is left unshaded.
    #[inline(always)]
    pub fn shade(&self, c: [T; 3], g: [T; 3], d_world: [T; 3]) -> [T; 3] {
        let gw = [g[0] * self.inv_spacing[0], g[1] * self.inv_spacing[1], g[2] * self.inv_spacing[2]];
        let len = (gw[0] * gw[0] + gw[1] * gw[1] + gw[2] * gw[2]).sqrt();
        if len == T::zero() {
            return c;
        }
        // Headlight: the light comes from the eye, so l = h = −d and |n·l| = |n·h|.
        let ndl = ((gw[0] * d_world[0] + gw[1] * d_world[1] + gw[2] * d_world[2]) / len).abs();
        let power = match self.int_shininess {
            Some(n) => pow_int(ndl, n),
            None => ndl.powf(self.shininess),
        };
        let spec = self.specular * power;
        let w = self.ambient + self.diffuse * ndl;
        [c[0] * w + spec, c[1] * w + spec, c[2] * w + spec]
    }
}

// ---------------------------------------------------------------------------------------------
// Pre-integration

/// A 2-D pre-integration table (Röttger et al. 2000; Engel et al. 2001): premultiplied RGBA of
/// one step of length Δ over which the value runs linearly from `v_front` to `v_back`,
/// sampled on an `n × n` grid over `[vmin, vmax]²`. Entries are computed by the same exact
/// splitting as `split` (optical depth exact, emission adaptive to 1e-9) in f64, so the only
/// approximations are the linear-v assumption and the bilinear lookup; `v_front == v_back`
/// needs no special case (the 1-D form divides by zero there).
#[derive(Debug)]
pub struct PreintTable {
    /// Side length.
    pub n: usize,
    /// Value range covered.
    pub vmin: f64,
    /// Value range covered.
    pub vmax: f64,
    /// Step length (world) the table is for.
    pub step: f64,
    /// `n × n` entries, row = front value index.
    pub data: Vec<[f32; 4]>,
}

/// RGBA of one linear-v step `[v_front → v_back]` of length `len`: split at the TF points it
/// crosses, each piece integrated by [`segment`].
#[inline]
pub fn linear_step<T: Real>(tf: &TfTable<T>, vf: T, vb: T, len: T, p: &RayParams<T>, tol: T) -> Rgba<T> {
    let zero = T::zero();
    let q = [vf, (vb - vf) / len, zero, zero];
    let n = tf.d.len();
    let mut acc = Composite::new();
    split_cell(&q, len, tf, &mut RootBudget::exact(), |s0, s1, k| {
        let l = s1 - s0;
        let iv = &tf.intervals[k];
        if l <= zero || iv.sigma_max == zero {
            return true;
        }
        let qs = [vf + q[1] * s0, q[1], zero, zero];
        let r = segment(&qs, l, iv, k == 0 || k == n, p, tol);
        acc.segment(r.e, r.alpha);
        true
    });
    acc.rgba()
}

type CacheKey = (Vec<u64>, u64, u64, u64, usize);
static CACHE: Mutex<Vec<(CacheKey, Arc<PreintTable>)>> = Mutex::new(Vec::new());

impl PreintTable {
    /// The table for `tf`, step length `step` (world), values `[vmin, vmax]` and side `n`,
    /// from a small cache (the last 4 tables) or computed in parallel.
    pub fn get(tf: &TransferFunction, step: f64, vmin: f64, vmax: f64, n: usize) -> Arc<PreintTable> {
        let mut bits: Vec<u64> = tf.density().iter().chain(tf.absorption()).map(|x| x.to_bits()).collect();
        bits.extend(tf.color().iter().flatten().map(|x| x.to_bits()));
        bits.push(tf.opacity_scale().to_bits());
        let key = (bits, step.to_bits(), vmin.to_bits(), vmax.to_bits(), n);
        if let Ok(cache) = CACHE.lock() {
            if let Some((_, t)) = cache.iter().find(|(k, _)| *k == key) {
                return Arc::clone(t);
            }
        }
        let t = Arc::new(PreintTable::compute(tf, step, vmin, vmax, n));
        if let Ok(mut cache) = CACHE.lock() {
            if cache.len() >= 4 {
                cache.remove(0);
            }
            cache.push((key, Arc::clone(&t)));
        }
        t
    }

    fn compute(tf: &TransferFunction, step: f64, vmin: f64, vmax: f64, n: usize) -> PreintTable {
        use rayon::prelude::*;
        let table = tf.table::<f64>();
        let p = RayParams::<f64> {
            stepping: false,
            quadrature: Quadrature::Adaptive,
            emission: Emission::ByParts,
            quad_tolerance: 1e-9,
            root_tolerance: 0.0,
            ert: 0.0,
            step,
            max_depth: 40,
        };
        let h = if n > 1 { (vmax - vmin) / (n - 1) as f64 } else { 0.0 };
        let mut data = vec![[0f32; 4]; n * n];
        data.par_chunks_mut(n).enumerate().for_each(|(i, row)| {
            let vf = vmin + i as f64 * h;
            for (j, out) in row.iter_mut().enumerate() {
                let vb = vmin + j as f64 * h;
                #[allow(clippy::cast_possible_truncation)]
                {
                    *out = linear_step(&table, vf, vb, step, &p, 1e-9).map(|x| x as f32);
                }
            }
        });
        PreintTable { n, vmin, vmax, step, data }
    }

    /// Bilinear lookup.
    #[inline(always)]
    pub fn lookup<T: Real>(&self, vf: T, vb: T) -> Rgba<T> {
        let span = self.vmax - self.vmin;
        let scale = if span > 0.0 { (self.n - 1) as f64 / span } else { 0.0 };
        let last = (self.n - 1) as f64;
        let x = ((vf.to_f64() - self.vmin) * scale).clamp(0.0, last);
        let y = ((vb.to_f64() - self.vmin) * scale).clamp(0.0, last);
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let (i, j) = ((x as usize).min(self.n.saturating_sub(2)), (y as usize).min(self.n.saturating_sub(2)));
        let (fx, fy) = (x - i as f64, y - j as f64);
        let at = |a: usize, b: usize| self.data[(a * self.n + b).min(self.data.len() - 1)];
        let (p00, p01, p10, p11) = (at(i, j), at(i, j + 1), at(i + 1, j), at(i + 1, j + 1));
        std::array::from_fn(|c| {
            let v0 = f64::from(p00[c]) * (1.0 - fy) + f64::from(p01[c]) * fy;
            let v1 = f64::from(p10[c]) * (1.0 - fy) + f64::from(p11[c]) * fy;
            T::c(v0 * (1.0 - fx) + v1 * fx)
        })
    }
}

/// Pre-integrated constant stepping: values sampled at step boundaries, each full step looked
/// up in the table, the last partial step integrated directly with the same linear-v model.
pub fn preintegrated<T: Real, S: Voxel>(
    grid: &Grid<'_, S>,
    tf: &TfTable<T>,
    p: &RayParams<T>,
    table: &PreintTable,
    ray: &Ray<T>,
) -> Rgba<T> {
    let Ray { o, d, t_enter, t_exit, .. } = *ray;
    let zero = T::zero();
    let len = t_exit - t_enter;
    let n_full = (len / p.step).floor().to_usize().unwrap_or(0);
    let rest = len - T::c(n_full as f64) * p.step;
    let at = |t: T| grid.sample::<T>([o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]]);
    // A step with an end in missing data (a NaN cell) is transparent.
    let missing = |a: T, b: T| a.is_nan() || b.is_nan();
    let mut acc = Composite::new();
    let mut vf = at(t_enter);
    for i in 0..=n_full {
        let (t1, step_rgba) = if i < n_full {
            let t1 = t_enter + T::c((i + 1) as f64) * p.step;
            let vb = at(t1);
            (Some((t1, vb)), if missing(vf, vb) { [zero; 4] } else { table.lookup(vf, vb) })
        } else if rest > zero {
            let vb = at(t_exit);
            (None, if missing(vf, vb) { [zero; 4] } else { linear_step(tf, vf, vb, rest, p, p.quad_tolerance) })
        } else {
            break;
        };
        acc.step(step_rgba);
        if acc.trans < p.ert {
            break;
        }
        match t1 {
            Some((_, vb)) => vf = vb,
            None => break,
        }
    }
    acc.rgba()
}

// ---------------------------------------------------------------------------------------------
// Scale-invariant DVR (Kraus 2005)

/// Scale-invariant DVR: the integral runs over the data values a ray passes through instead of
/// its length, σ counting per unit of data value. Each cell's cubic is split at its extrema so
/// every piece is monotone; a piece from `va` to `vb` is the path `v = va ± x`, `x ∈ [0, |vb − va|]`,
/// which [`split_cell`] and [`segment`] integrate exactly like a ray segment (optical depth
/// exact, emission by parts). Stretching the volume therefore leaves the image unchanged.
pub fn scale_invariant<T: Real, S: Voxel>(
    grid: &Grid<'_, S>,
    tf: &TfTable<T>,
    p: &RayParams<T>,
    value_span: T,
    empty: Option<EmptySpace<'_>>,
    ray: &Ray<T>,
) -> Rgba<T> {
    let zero = T::zero();
    let n = tf.d.len();
    let tol_per_value = if value_span > zero { p.quad_tolerance / value_span } else { p.quad_tolerance };
    let mut acc = Composite::new();
    for piece in cells(grid, empty, ray, |lo, hi| tf.empty_on(lo, hi)) {
        let (cubic, len) = (piece.cubic, piece.len);
        let (b, nb) = monotone_pieces(&cubic, len);
        for piece in 0..nb - 1 {
            let (va, vb) = (eval3(&cubic, b[piece]), eval3(&cubic, b[piece + 1]));
            let path = (vb - va).abs();
            if path <= zero {
                continue;
            }
            let sgn = if vb > va { T::one() } else { -T::one() };
            let q = [va, sgn, zero, zero];
            let go_on = split_cell(&q, path, tf, &mut RootBudget::exact(), |x0, x1, k| {
                let l = x1 - x0;
                let iv = &tf.intervals[k];
                if l <= zero || iv.sigma_max == zero {
                    return true;
                }
                let qs = [va + sgn * x0, sgn, zero, zero];
                let r = segment(&qs, l, iv, k == 0 || k == n, p, tol_per_value * l / acc.trans);
                acc.segment(r.e, r.alpha);
                acc.trans >= p.ert
            });
            if !go_on {
                return acc.rgba();
            }
        }
    }
    acc.rgba()
}

/// Scale-invariant DVR by constant stepping: per step, `α = 1 − exp(−σ(v_mid)·|Δv|)` with
/// `v_mid` the mean of the values at the step's ends.
pub fn scale_invariant_stepping<T: Real, S: Voxel>(
    grid: &Grid<'_, S>,
    tf: &TfTable<T>,
    p: &RayParams<T>,
    ray: &Ray<T>,
) -> Rgba<T> {
    let Ray { o, d, t_enter, t_exit, .. } = *ray;
    let len = t_exit - t_enter;
    let n_full = (len / p.step).floor().to_usize().unwrap_or(0);
    let at = |t: T| grid.sample::<T>([o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]]);
    let mut acc = Composite::new();
    let mut vf = at(t_enter);
    for i in 0..=n_full {
        let t1 = if i < n_full { t_enter + T::c((i + 1) as f64) * p.step } else { t_exit };
        let vb = at(t1);
        let (sigma, c) = tf.eval((vf + vb) * T::c(0.5));
        // A step with an end in missing data (a NaN cell) is transparent.
        let alpha = if vf.is_nan() || vb.is_nan() { T::zero() } else { (sigma * (vb - vf).abs()).opacity() };
        acc.sample(c, alpha);
        vf = vb;
        if acc.trans < p.ert {
            break;
        }
    }
    acc.rgba()
}

// ---------------------------------------------------------------------------------------------
// Isosurfaces

/// Isovalues (sorted, distinct) with their colours and opacity per crossing.
#[derive(Debug, Clone)]
pub struct IsoTable<T> {
    /// Isovalues, ascending.
    pub values: Vec<T>,
    /// Premultiplied-to-be RGB and opacity per crossing.
    pub rgba: Vec<[T; 4]>,
}

impl<T: Real> IsoTable<T> {
    /// Identifies [`IsoTable::none_in`], like [`TfTable::empty_key`] (another first word).
    pub fn empty_key(&self) -> Vec<u64> {
        let mut key = vec![1, T::EPS.to_f64().to_bits()];
        key.extend(self.values.iter().map(|&v| Real::to_f64(v).to_bits()));
        key
    }

    /// True when no isovalue lies in `[lo, hi]`: nothing there to hit. The one test of both the
    /// cell mask and the per-cell skip, which must agree.
    #[inline(always)]
    pub fn none_in(&self, lo: T, hi: T) -> bool {
        let first = crate::tf::count_lt(&self.values, lo);
        first >= self.values.len() || self.values[first] > hi
    }
}

/// Semi-transparent isosurfaces: every crossing of an isovalue, found by the exact root
/// finder of the splitting (so two crossings inside one cell are never missed), blends its
/// colour front to back with its opacity; optionally shaded at the hit with the gradient.
pub fn isosurfaces<T: Real, S: Voxel>(
    grid: &Grid<'_, S>,
    iso: &IsoTable<T>,
    p: &RayParams<T>,
    shading: Option<&ShadeParams<T>>,
    empty: Option<EmptySpace<'_>>,
    ray: &Ray<T>,
) -> Rgba<T> {
    let Ray { d, .. } = *ray;
    let d_world = ray.d_world;
    let zero = T::zero();
    let mut acc = Composite::new();
    for piece in cells(grid, empty, ray, |lo, hi| iso.none_in(lo, hi)) {
        let (cubic, len, pl, corners) = (piece.cubic, piece.len, piece.local, piece.corners);
        let go_on = for_each_crossing(&cubic, len, &iso.values, &mut RootBudget::exact(), |s, i, _| {
            let [r, g, b, a] = iso.rgba[i];
            let mut rgb = [r, g, b];
            if let Some(sh) = shading {
                let f = [pl[0] + s * d[0], pl[1] + s * d[1], pl[2] + s * d[2]].map(|x| x.max(zero).min(T::one()));
                rgb = sh.shade(rgb, trilinear_gradient(&corners, f), d_world);
            }
            acc.sample(rgb, a);
            acc.trans >= p.ert
        });
        if !go_on {
            break;
        }
    }
    acc.rgba()
}

// ---------------------------------------------------------------------------------------------
// Shaded split and stepping

/// `split` with shading: the emission integrand `σ(u)·shade(c(u), ∇v(u))·e^{−P(u)}` has no
/// by-parts shortcut, so the direct form goes to the segment quadrature.
pub fn split_shaded<T: Real, S: Voxel>(
    grid: &Grid<'_, S>,
    tf: &TfTable<T>,
    p: &RayParams<T>,
    sh: &ShadeParams<T>,
    empty: Option<EmptySpace<'_>>,
    ray: &Ray<T>,
) -> Rgba<T> {
    let Ray { d, t_enter, t_exit, .. } = *ray;
    let d_world = ray.d_world;
    let zero = T::zero();
    let n = tf.d.len();
    let total = t_exit - t_enter;
    let tol_per_len = if total > zero { p.quad_tolerance / total } else { p.quad_tolerance };
    let mut acc = Composite::new();
    for piece in cells(grid, empty, ray, |lo, hi| tf.empty_on(lo, hi)) {
        let (cubic, pl, corners) = (piece.cubic, piece.local, piece.corners);
        let go_on = split_cell_in(&cubic, piece.len, tf, piece.lo, piece.hi, &mut RootBudget::exact(), |s0, s1, k| {
            let l = s1 - s0;
            let iv = &tf.intervals[k];
            if l <= zero || iv.sigma_max == zero {
                return true;
            }
            let constant = k == 0 || k == n;
            let q = crate::poly::shift3(&cubic, s0);
            let sigma = SegmentSigma::new(&q, iv, constant);
            let g = |u: T| -> [T; 3] {
                let v = eval3(&q, u);
                let x = if constant { zero } else { v - iv.d0 };
                let c = std::array::from_fn(|ch| iv.color0[ch] + iv.color_slope[ch] * x);
                let f = [pl[0] + (s0 + u) * d[0], pl[1] + (s0 + u) * d[1], pl[2] + (s0 + u) * d[2]]
                    .map(|x| x.max(zero).min(T::one()));
                let cs = sh.shade(c, trilinear_gradient(&corners, f), d_world);
                let w = sigma.sigma(u).max(zero) * (-sigma.depth(u)).exp();
                [w * cs[0], w * cs[1], w * cs[2]]
            };
            let e = match p.quadrature {
                Quadrature::Simpson(m) => crate::integrate::simpson(&g, l, m),
                Quadrature::Adaptive => {
                    // σ·c_shaded·e^{−P}, c_shaded ≤ ambient + diffuse + specular; σ's terms
                    // cancel where it nears 0 (the values' rounding, for the rule's noise stop).
                    let c_max = (sh.ambient + sh.diffuse + sh.specular).max(T::one());
                    let noise = T::c(8.0) * T::EPS * sigma.term_bound(l) * c_max;
                    crate::integrate::adaptive_simpson(&g, l, tol_per_len * l / acc.trans, noise, p.max_depth)
                }
            };
            acc.segment(e, sigma.depth(l).max(zero).opacity());
            acc.trans >= p.ert
        });
        if !go_on {
            break;
        }
    }
    acc.rgba()
}

/// Constant stepping with shading: the same [`ShadeParams::shade`] at every sample.
pub fn stepping_shaded<T: Real, S: Voxel>(
    grid: &Grid<'_, S>,
    tf: &TfTable<T>,
    p: &RayParams<T>,
    sh: &ShadeParams<T>,
    ray: &Ray<T>,
) -> Rgba<T> {
    let Ray { o, d, t_enter, t_exit, .. } = *ray;
    let d_world = ray.d_world;
    let mut acc = Composite::new();
    for (t, dt) in midpoints(t_enter, t_exit, p.step) {
        let x = [o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]];
        let (cell, f) = grid.locate(x);
        let corners = grid.corners::<T>(cell);
        let v = crate::grid::trilinear(&corners, f);
        let (sigma, c) = tf.eval(v);
        if sigma == T::zero() {
            continue;
        }
        let cs = sh.shade(c, trilinear_gradient(&corners, f), d_world);
        let alpha = (sigma * dt).opacity();
        acc.sample(cs, alpha);
        if acc.trans < p.ert {
            break;
        }
    }
    acc.rgba()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pow_int_is_powf_within_its_bound() {
        let mut x = 0.318_2_f64;
        let mut checked = 0;
        for _ in 0..2000 {
            x = (x * 9301.0 + 0.49297).fract();
            for n in [0u32, 1, 2, 3, 5, 7, 8, 20, 31, 64, 100, 1024] {
                let (want, got) = (x.powf(f64::from(n)), pow_int(x, n));
                // Relative, but absolute where the power underflows (subnormals keep fewer bits).
                let bound = f64::from(n + 1) * f64::EPSILON * want + f64::MIN_POSITIVE;
                assert!((got - want).abs() <= bound, "{x}^{n}: {got} against {want}");
                #[allow(clippy::cast_possible_truncation)]
                let xs = x as f32;
                #[allow(clippy::cast_precision_loss)]
                let (want, got) = (xs.powf(n as f32), pow_int(xs, n));
                assert!(
                    (got - want).abs() <= (n + 1) as f32 * f32::EPSILON * want + f32::MIN_POSITIVE,
                    "{xs}^{n}: {got} against {want} (f32)"
                );
                checked += 1;
            }
        }
        assert!(checked == 24_000);
        // A wrong squaring is far off: 0.5^20 by n multiplications of the base squared.
        assert_eq!(pow_int(0.5, 20), 0.5f64.powi(20));
        assert_eq!(pow_int(0.0, 0), 1.0);
    }

    #[test]
    fn whole_exponents_are_raised_by_squaring_and_shade_as_powf() {
        let whole = |s: f64| {
            let sh = Shading { shininess: s, ..Shading::default() };
            ShadeParams::<f64>::new(&sh, [1.0; 3]).int_shininess
        };
        assert_eq!(whole(20.0), Some(20));
        assert_eq!(whole(0.0), Some(0));
        assert_eq!(whole(20.5), None);
        assert_eq!(whole(2048.0), None);
        // The shaded colour with a whole exponent, against the same with powf.
        let sh = ShadeParams::<f64>::new(&Shading { specular: 0.4, ..Shading::default() }, [0.5, 1.0, 2.0]);
        let by_powf = ShadeParams { int_shininess: None, ..sh };
        let d = [0.6, 0.0, 0.8];
        for g in [[1.0, 2.0, 3.0], [0.3, -0.1, 0.05], [-2.0, 0.5, 1.0]] {
            let (a, b) = (sh.shade([0.2, 0.5, 0.9], g, d), by_powf.shade([0.2, 0.5, 0.9], g, d));
            for k in 0..3 {
                assert!((a[k] - b[k]).abs() <= 1e-14, "{g:?}: {a:?} against {b:?}");
            }
            assert!(a != [0.2, 0.5, 0.9]);
        }
    }
}
