//! Test support shared by the raysplit crates' integration tests (a dev-dependency only):
//! SplitMix64 random numbers, random volumes, transfer functions and rays, the error measures
//! the tests compare images with, and the one lookup of the real scans (`RAYSPLIT_DATA`).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::PathBuf;

use raysplit::{TransferFunction, Volume};

/// SplitMix64 (Steele, Lea & Flood 2014): deterministic, dependency-free random numbers for
/// reproducible tests.
pub struct Rng(pub u64);

impl Rng {
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [lo, hi).
    #[allow(clippy::cast_precision_loss)]
    pub fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * ((self.next_u64() >> 11) as f64 / (1u64 << 53) as f64)
    }
    /// Uniform in 0..n.
    #[allow(clippy::cast_possible_truncation)]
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

/// Random rays aimed through the volume's box: origins on a sphere around it (every fifth
/// inside the box), targets inside.
pub fn random_rays(rng: &mut Rng, vol: &Volume, count: usize) -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    let (lo, hi) = vol.bounds();
    let c: [f64; 3] = std::array::from_fn(|a| (lo[a] + hi[a]) / 2.0);
    let r = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt();
    let mut o = Vec::new();
    let mut d = Vec::new();
    for i in 0..count {
        let target: [f64; 3] = std::array::from_fn(|a| rng.uniform(lo[a], hi[a]));
        let origin: [f64; 3] = if i % 5 == 0 {
            std::array::from_fn(|a| rng.uniform(lo[a], hi[a]))
        } else {
            std::array::from_fn(|a| c[a] + r * rng.uniform(-1.0, 1.0))
        };
        o.push(origin);
        d.push(std::array::from_fn(|a| target[a] - origin[a] + 1e-3 * rng.uniform(-1.0, 1.0)));
    }
    (o, d)
}

/// The largest per-channel difference of two RGBA lists and the pixel where it is; a NaN
/// difference counts as the worst.
pub fn max_err(a: &[[f64; 4]], b: &[[f64; 4]]) -> (f64, usize) {
    assert_eq!(a.len(), b.len(), "images of different sizes");
    let mut worst = (0.0, 0);
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        for c in 0..4 {
            let e = (x[c] - y[c]).abs();
            if e > worst.0 || (e.is_nan() && !worst.0.is_nan()) {
                worst = (e, i);
            }
        }
    }
    worst
}

/// The largest difference of two flat f32 buffers (image channels), in f64.
pub fn max_abs_f32(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len(), "buffers of different sizes");
    a.iter().zip(b).map(|(x, y)| f64::from((x - y).abs())).fold(0.0, f64::max)
}

/// The folder of the real scans: `RAYSPLIT_DATA`, else `shared/data` beside the checkout.
pub fn data_dir() -> PathBuf {
    std::env::var_os("RAYSPLIT_DATA")
        .map_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../../../shared/data")), PathBuf::from)
}

/// The real scan `name` from [`data_dir`]; `None` (with a note on stderr) when it is absent,
/// except in CI (`CI` set), which lays the scans out and where their absence is a failure.
pub fn data_file(name: &str) -> Option<PathBuf> {
    let p = data_dir().join(name);
    if p.exists() {
        return Some(p);
    }
    assert!(std::env::var_os("CI").is_none(), "{} missing in CI (set RAYSPLIT_DATA)", p.display());
    eprintln!("skipping: {} not present (set RAYSPLIT_DATA to the scans' folder)", p.display());
    None
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix_matches_its_published_sequence() {
        // The first outputs of SplitMix64 seeded with 1234567 (the reference implementation).
        let mut r = Rng(1_234_567);
        assert_eq!(r.next_u64(), 6_457_827_717_110_365_317);
        assert_eq!(r.next_u64(), 3_203_168_211_198_807_973);
    }

    #[test]
    fn max_err_finds_the_worst_channel_and_nan() {
        let a = [[0.0; 4], [0.5, 0.0, 0.0, 0.0]];
        let b = [[0.0, 0.1, 0.0, 0.0], [0.0; 4]];
        assert_eq!(max_err(&a, &b), (0.5, 1));
        assert!(max_err(&[[f64::NAN, 0.0, 0.0, 0.0]], &[[0.0; 4]]).0.is_nan());
    }
}
