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
