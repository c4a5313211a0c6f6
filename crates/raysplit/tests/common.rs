//! Helpers for this crate's integration tests: the shared test support (RNG, random scenes,
//! `max_err`) and an independent integrator to check the library against.
#![allow(dead_code, unused_imports)]
#![allow(clippy::unwrap_used)]

use raysplit::{Method, Quadrature, RenderOptions, TransferFunction, Volume};

pub use raysplit_testing::{max_err, random_rays, random_tf, random_volume, Rng};

/// Default options with `method`.
pub fn opts(method: Method) -> RenderOptions {
    RenderOptions { method, ..RenderOptions::default() }
}

/// Default options with Simpson-`n` quadrature.
pub fn simpson(n: usize) -> RenderOptions {
    RenderOptions { quadrature: Quadrature::Simpson(n), ..RenderOptions::default() }
}

/// The value at world point `p` of the closed box, by trilinear interpolation of the vertices
/// (NaN where a corner of the cell is NaN: missing data).
pub fn value_at(vol: &Volume, p: [f64; 3]) -> f64 {
    let (dims, o, s) = (vol.dims(), vol.origin(), vol.spacing());
    let mut cell = [0usize; 3];
    let mut f = [0.0; 3];
    for a in 0..3 {
        let g = ((p[a] - o[a]) / s[a]).clamp(0.0, (dims[a] - 1) as f64);
        cell[a] = (g.floor() as usize).min(dims[a] - 2);
        f[a] = g - cell[a] as f64;
    }
    let mut v = 0.0;
    for corner in 0..8 {
        let mut w = 1.0;
        let mut idx = [0usize; 3];
        for a in 0..3 {
            let up = (corner >> a) & 1 == 1;
            w *= if up { f[a] } else { 1.0 - f[a] };
            idx[a] = cell[a] + usize::from(up);
        }
        let x = vol.value(idx[0], idx[1], idx[2]);
        if x.is_nan() {
            return f64::NAN;
        }
        v += w * x;
    }
    v
}

/// Premultiplied RGBA of the ray `o + t·d̂`, `t ≥ 0`, by midpoint steps of world length `h`
/// over the part inside the closed world box (clipped in world coordinates); samples in cells
/// with missing data (a NaN corner) are transparent. Independent of the library's integrators.
pub fn independent(vol: &Volume, tf: &TransferFunction, o: [f64; 3], d: [f64; 3], h: f64) -> [f64; 4] {
    let (lo, hi) = vol.bounds();
    let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    let d = d.map(|x| x / len);
    let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
    for a in 0..3 {
        if d[a] == 0.0 {
            if o[a] < lo[a] || o[a] > hi[a] {
                return [0.0; 4];
            }
        } else {
            let (ta, tb) = ((lo[a] - o[a]) / d[a], (hi[a] - o[a]) / d[a]);
            t0 = t0.max(ta.min(tb));
            t1 = t1.min(ta.max(tb));
        }
    }
    if t0 >= t1 {
        return [0.0; 4];
    }
    let n = ((t1 - t0) / h).ceil().max(1.0) as usize;
    let dt = (t1 - t0) / n as f64;
    let (mut rgb, mut trans) = ([0.0; 3], 1.0f64);
    for i in 0..n {
        let t = t0 + (i as f64 + 0.5) * dt;
        let p: [f64; 3] = std::array::from_fn(|a| (o[a] + t * d[a]).clamp(lo[a], hi[a]));
        let v = value_at(vol, p);
        if v.is_nan() {
            continue;
        }
        let alpha = 1.0 - (-tf.sigma(v) * dt).exp();
        let c = tf.rgb(v);
        for k in 0..3 {
            rgb[k] += trans * alpha * c[k];
        }
        trans *= 1.0 - alpha;
    }
    [rgb[0], rgb[1], rgb[2], 1.0 - trans]
}
