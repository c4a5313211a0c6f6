//! Shared helpers for the integration tests: a tiny deterministic RNG and scene builders.
#![allow(dead_code)]
#![allow(clippy::unwrap_used)]

use raysplit::{Method, Quadrature, RenderOptions, TransferFunction, Volume};

/// SplitMix64: deterministic, dependency-free random numbers for reproducible tests.
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
    pub fn index(&mut self, n: usize) -> usize {
        (self.next_u64() % n as u64) as usize
    }
}

/// A random f64 volume of `n³` vertices with values in [0, 1] and random spacing.
pub fn random_volume(rng: &mut Rng, n: usize) -> Volume {
    let data: Vec<f64> = (0..n * n * n).map(|_| rng.uniform(0.0, 1.0)).collect();
    let spacing = [rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5)];
    Volume::new(data, [n, n, n], spacing, [rng.uniform(-1.0, 1.0), 0.0, rng.uniform(-1.0, 1.0)]).unwrap()
}

/// A random TF on [0, 1] with `k` points, random absorption up to `sigma_max` and colours.
pub fn random_tf(rng: &mut Rng, k: usize, sigma_max: f64) -> TransferFunction {
    let mut d: Vec<f64> = (0..k).map(|_| rng.uniform(-0.1, 1.1)).collect();
    d.sort_by(f64::total_cmp);
    d.dedup();
    let a = d.iter().map(|_| rng.uniform(0.0, sigma_max)).collect();
    let c = d.iter().map(|_| [rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0)]).collect();
    TransferFunction::new(d, a, c).unwrap()
}

/// Random rays aimed through the volume's box: origins on a sphere around it, targets inside.
pub fn random_rays(rng: &mut Rng, vol: &Volume, count: usize) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let (lo, hi) = vol.bounds();
    let c: [f64; 3] = std::array::from_fn(|a| (lo[a] + hi[a]) / 2.0);
    let r = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt();
    let mut o = Vec::new();
    let mut d = Vec::new();
    for i in 0..count {
        let target: [f64; 3] = std::array::from_fn(|a| rng.uniform(lo[a], hi[a]));
        let origin: [f64; 3] = if i % 5 == 0 {
            // Some rays start inside the box.
            std::array::from_fn(|a| rng.uniform(lo[a], hi[a]))
        } else {
            std::array::from_fn(|a| c[a] + r * rng.uniform(-1.0, 1.0))
        };
        o.push(origin);
        d.push(std::array::from_fn(|a| target[a] - origin[a] + 1e-3 * rng.uniform(-1.0, 1.0)));
    }
    (o, d)
}

pub fn opts(method: Method) -> RenderOptions {
    RenderOptions { method, ..RenderOptions::default() }
}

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
