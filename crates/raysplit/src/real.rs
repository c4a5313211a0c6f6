//! The working-precision scalar: numeric code is generic over `f32` and `f64`.

use std::fmt::Debug;

/// A floating-point working precision (`f32` for speed, `f64` for the reference).
pub trait Real:
    num_traits::Float
    + Copy
    + Send
    + Sync
    + Debug
    + Default
    + std::ops::AddAssign
    + std::ops::SubAssign
    + std::ops::MulAssign
    + 'static
{
    /// Machine epsilon of this precision.
    const EPS: Self;
    /// Converts an `f64` constant (rounds for `f32`).
    fn c(x: f64) -> Self;
    /// Widens to `f64`.
    fn to_f64(self) -> f64;
    /// Opacity `α = 1 − e^{−τ}` of optical depth `τ = self` (as `−expm1(−τ)`: accurate for
    /// thin segments too).
    #[inline(always)]
    fn opacity(self) -> Self {
        -(-self).exp_m1()
    }
}

impl Real for f32 {
    const EPS: f32 = f32::EPSILON;
    #[inline(always)]
    #[allow(clippy::cast_possible_truncation)]
    fn c(x: f64) -> f32 {
        x as f32
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
    /// As f64's: inline instead of libm's `expm1f` (a sixth of an f32 MRI render, one per
    /// segment and per quadrature sample), a Taylor polynomial up to τ ≤ ln 2 / 2 and
    /// `1 − e^{−τ}` above. Within 2 ulp of `expm1` (test `opacity_is_expm1`).
    #[inline(always)]
    fn opacity(self) -> f32 {
        opacity_by(
            self,
            |t| {
                // P(τ) = Σ_{j=0}^{5} (−τ)^j / (j + 2)!: the first term left out of α, τ^8/8!, is
                // below 1.5·10⁻⁸ of α here (2⁻²⁴ ≈ 6·10⁻⁸).
                const C: [f32; 6] = [1.0 / 2.0, -1.0 / 6.0, 1.0 / 24.0, -1.0 / 120.0, 1.0 / 720.0, -1.0 / 5040.0];
                let t2 = t * t;
                (C[0] + C[1] * t) + (C[2] + C[3] * t) * t2 + (C[4] + C[5] * t) * (t2 * t2)
            },
            |t| 1.0 - (-t).exp(),
        )
    }
}

impl Real for f64 {
    const EPS: f64 = f64::EPSILON;
    #[inline(always)]
    fn c(x: f64) -> f64 {
        x
    }
    #[inline(always)]
    fn to_f64(self) -> f64 {
        self
    }
    /// Inline instead of libm's `expm1`, which took a tenth of a narrow-peak render (one per
    /// segment): a Taylor polynomial up to τ ≤ ln 2 / 2, `1 − e^{−τ}` above by `thick_opacity`
    /// (where `α > 0.29`, so the subtraction loses nothing). Within 2 ulp of `expm1` (test
    /// `opacity_is_expm1`).
    #[inline(always)]
    fn opacity(self) -> f64 {
        opacity_by(self, series64, thick_opacity)
    }
}

/// The f64 opacity's series `P(τ) = Σ_{j=0}^{12} (−τ)^j / (j + 2)!`, `α = τ (1 − τ P(τ))`: the
/// first term left out of α, τ^15/15!, is below 3·10⁻¹⁹ of α for τ ≤ ln 2 / 2 (2⁻⁵³ ≈
/// 1.1·10⁻¹⁶). Estrin's scheme keeps the dependency chain short. The vector back end
/// (`vector/`) evaluates the same operations.
pub(crate) const SERIES64: [f64; 13] = [
    1.0 / 2.0,
    -1.0 / 6.0,
    1.0 / 24.0,
    -1.0 / 120.0,
    1.0 / 720.0,
    -1.0 / 5040.0,
    1.0 / 40320.0,
    -1.0 / 362_880.0,
    1.0 / 3_628_800.0,
    -1.0 / 39_916_800.0,
    1.0 / 479_001_600.0,
    -1.0 / 6_227_020_800.0,
    1.0 / 87_178_291_200.0,
];

/// [`SERIES64`] at `t`.
#[inline(always)]
pub(crate) fn series64(t: f64) -> f64 {
    const C: [f64; 13] = SERIES64;
    let t2 = t * t;
    let t4 = t2 * t2;
    let t8 = t4 * t4;
    let p03 = (C[0] + C[1] * t) + (C[2] + C[3] * t) * t2;
    let p47 = (C[4] + C[5] * t) + (C[6] + C[7] * t) * t2;
    let p8c = (C[8] + C[9] * t) + (C[10] + C[11] * t) * t2 + C[12] * t4;
    p03 + p47 * t4 + p8c * t8
}

/// Above this optical depth `e^{−τ} < 2⁻⁵⁴`, so `1 − e^{−τ}` rounds to 1.
pub(crate) const THICK: f64 = 38.0;
/// ln 2 in two parts (fdlibm's): `k·LN2_HI` is exact for `|k| < 2¹¹`.
pub(crate) const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000); // 0.693147180369123816490
/// The rest of ln 2.
pub(crate) const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76); // 1.90821492927058770002e-10

/// `α = 1 − e^{−τ}` for `τ > ln 2 / 2` (or +∞) without libm, so that the vector back end can
/// take it operation for operation: `e^{−τ} = 2^k·e^r` with `k` = −τ/ln 2 rounded to even and
/// `r = −τ − k·ln 2` (Cody–Waite, `|r| ≤ ln 2 / 2`), `e^r − 1 = r·(1 + r·P(−r))` with the
/// opacity's own series, then `α = (1 − 2^k) − 2^k·(e^r − 1)`, the first difference exact.
#[inline(always)]
pub(crate) fn thick_opacity(t: f64) -> f64 {
    // Also +∞ (not NaN: the caller has t > ln 2 / 2).
    if t >= THICK {
        return 1.0;
    }
    let x = -t;
    let k = (x * std::f64::consts::LOG2_E).round_ties_even();
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let q = r * (1.0 + r * series64(-r));
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let s = f64::from_bits(((k as i64 + 1023) as u64) << 52);
    (1.0 - s) - s * q
}

/// `α = 1 − e^{−τ}` for `τ = t`: `τ (1 − τ P(τ))` up to `τ = ln 2 / 2`, where `P` is the
/// Taylor series of `(e^{−τ} − 1 + τ)/τ²` to the precision's length (`series`); `1 − e^{−τ}`
/// above (`thick`; there `α > 0.29`, so the subtraction loses nothing); `−expm1(−τ)` for
/// negative or NaN `τ`, as the default.
#[inline(always)]
fn opacity_by<T: Real>(t: T, series: impl FnOnce(T) -> T, thick: impl FnOnce(T) -> T) -> T {
    let one = T::one();
    if t >= T::zero() && t <= T::c(std::f64::consts::LN_2 / 2.0) {
        t * (one - t * series(t))
    } else if t > T::zero() {
        thick(t)
    } else {
        -(-t).exp_m1()
    }
}

/// `min` for values known not to be NaN (one instruction, where `Float::min` needs several).
#[inline(always)]
pub(crate) fn fmin<T: Real>(a: T, b: T) -> T {
    if b < a {
        b
    } else {
        a
    }
}

/// `max` for values known not to be NaN.
#[inline(always)]
pub(crate) fn fmax<T: Real>(a: T, b: T) -> T {
    if b > a {
        b
    } else {
        a
    }
}

#[cfg(test)]
mod tests {
    use super::Real;

    /// Against libm's `expm1`, across both branches, the switch between them, thin segments and
    /// the edge values.
    #[test]
    fn opacity_is_expm1() {
        let mut state: u64 = 0x9e37_79b9_7f4a_7c15;
        let mut uniform = move || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let switch = std::f64::consts::LN_2 / 2.0;
        let mut taus = vec![0.0, switch, switch.next_up(), switch.next_down(), 1e-300, 5e-324, 700.0, 800.0];
        for _ in 0..200_000 {
            let r = uniform();
            taus.extend([r * 0.35, switch + (r - 0.5) * 1e-3, r * 40.0, (r * 60.0 - 55.0).exp()]);
        }
        let mut worst = 0.0f64;
        for &t in &taus {
            let (got, want) = (t.opacity(), -(-t).exp_m1());
            let ulps = if want == 0.0 { (got - want).abs() } else { ((got - want) / want).abs() / f64::EPSILON };
            worst = worst.max(ulps);
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
        assert_eq!(f64::INFINITY.opacity(), 1.0);
        assert!(f64::NAN.opacity().is_nan());
        assert_eq!((-1.0f64).opacity(), -(1.0f64.exp_m1()));
        // f32 against f64's expm1 rounded to f32 (itself within half an f32 ulp of the truth).
        let switch = std::f32::consts::LN_2 / 2.0;
        let mut worst = 0.0f64;
        let mut t32: Vec<f32> = vec![0.0, switch, switch.next_up(), switch.next_down(), 1e-38, 1e-45, 80.0, 200.0];
        #[allow(clippy::cast_possible_truncation)]
        t32.extend(taus.iter().map(|&t| t as f32));
        for &t in &t32 {
            #[allow(clippy::cast_possible_truncation)]
            let (got, want) = (t.opacity(), -(-f64::from(t)).exp_m1() as f32);
            let ulps = if want == 0.0 {
                f64::from((got - want).abs())
            } else {
                f64::from(((got - want) / want).abs()) / f64::from(f32::EPSILON)
            };
            worst = worst.max(ulps);
        }
        assert!(worst <= 2.0, "f32: worst error {worst} ulp");
        assert_eq!(f32::INFINITY.opacity(), 1.0);
        assert!(f32::NAN.opacity().is_nan());
    }
}
