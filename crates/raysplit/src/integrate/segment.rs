//! One segment inside one TF interval: exact optical depth, emission by parts or direct
//! (DESIGN §6.5–6.6).

use super::*;

/// σ along a segment in TF interval `iv` whose value cubic (re-expanded at the segment start)
/// is `q`: σ is linear in v and v cubic in u, so σ(u) is a cubic and its integral, the optical
/// depth P(u), a quartic — integrated exactly (DESIGN §6.5).
#[derive(Debug, Clone, Copy)]
pub struct SegmentSigma<T> {
    /// σ(u) coefficients, lowest degree first.
    pub sg: [T; 4],
}

impl<T: Real> SegmentSigma<T> {
    /// For interval `iv`; `constant` for the extrapolation intervals (σ independent of v).
    #[inline(always)]
    pub fn new(q: &[T; 4], iv: &Interval<T>, constant: bool) -> Self {
        let x0 = if constant { T::zero() } else { q[0] - iv.d0 };
        let ss = iv.sigma_slope;
        SegmentSigma { sg: [iv.sigma0 + ss * x0, ss * q[1], ss * q[2], ss * q[3]] }
    }
    /// σ(u).
    #[inline(always)]
    pub fn sigma(&self, u: T) -> T {
        let sg = &self.sg;
        ((sg[3] * u + sg[2]) * u + sg[1]) * u + sg[0]
    }
    /// A bound on the magnitudes of σ's terms over `[0, len]` (`len` times it bounds P's): the
    /// absolute rounding of a value is a few `EPS` times this (the terms cancel where σ nears 0).
    #[inline(always)]
    pub fn term_bound(&self, len: T) -> T {
        let sg = &self.sg;
        ((sg[3].abs() * len + sg[2].abs()) * len + sg[1].abs()) * len + sg[0].abs()
    }
    /// P(u) = ∫₀ᵘ σ.
    #[inline(always)]
    pub fn depth(&self, u: T) -> T {
        let sg = &self.sg;
        let (half, third, quarter) = (T::c(0.5), T::c(1.0 / 3.0), T::c(0.25));
        (((sg[3] * quarter * u + sg[2] * third) * u + sg[1] * half) * u + sg[0]) * u
    }
}

/// What one segment contributes: emission `e` (premultiplied RGB, before the transmittance in
/// front), optical depth `tau` and opacity `alpha = 1 − e^{−τ}`.
#[derive(Debug, Clone, Copy)]
pub struct SegmentResult<T> {
    /// Emission.
    pub e: [T; 3],
    /// Optical depth.
    pub tau: T,
    /// Opacity.
    pub alpha: T,
}

/// Emission, optical depth and opacity of one segment `[0, len]` whose value cubic
/// (re-expanded at its start) is `q` and lies in TF interval `iv`. `tol` bounds the absolute
/// quadrature error of each channel of the emission.
#[inline(always)]
pub fn segment<T: Real>(
    q: &[T; 4],
    len: T,
    iv: &Interval<T>,
    constant: bool,
    p: &RayParams<T>,
    tol: T,
) -> SegmentResult<T> {
    let zero = T::zero();
    let x0 = if constant { zero } else { q[0] - iv.d0 };
    let sigma = SegmentSigma::new(q, iv, constant);
    let optical_depth = move |u: T| sigma.depth(u);
    let tau = optical_depth(len).max(zero);
    let alpha = tau.opacity();
    let c0: [T; 3] = std::array::from_fn(|k| iv.color0[k] + iv.color_slope[k] * x0);
    let sc = iv.color_slope;
    let slope_max = sc[0].abs().max(sc[1].abs()).max(sc[2].abs());
    let e = match p.emission {
        Emission::ByParts => {
            if slope_max == zero {
                return SegmentResult { e: c0.map(|c| c * alpha), tau, alpha };
            }
            // J = ∫ v′(u) (e^{−P(u)} − e^{−τ}) du; E = c(0)·α + c′_v·J (DESIGN §6.5, by parts).
            let g = move |u: T| by_parts_integrand(q, &sigma, alpha, u);
            let (start, end) = by_parts_ends(q, &sigma, alpha, len);
            let j = match p.quadrature {
                Quadrature::Simpson(n) => simpson_ends(&|u| [g(u).0], len, n, [start.0], [end.0])[0],
                Quadrature::Adaptive => {
                    by_parts_adaptive(q, &sigma, alpha, tau, len, start, end, tol / slope_max, p.max_depth)
                }
            };
            std::array::from_fn(|k| c0[k] * alpha + sc[k] * j)
        }
        Emission::Direct => {
            let g = move |u: T| {
                let pu = optical_depth(u);
                let sig = sigma.sigma(u);
                let dv = eval3(q, u) - q[0];
                let w = sig * (-pu).exp();
                std::array::from_fn(|k| w * (c0[k] + sc[k] * dv))
            };
            match p.quadrature {
                Quadrature::Simpson(n) => simpson(&g, len, n),
                Quadrature::Adaptive => {
                    // σ·c·e^{−P}: colours in [0, 1], σ's terms cancel where it nears 0.
                    let noise = T::c(8.0) * T::EPS * sigma.term_bound(len);
                    adaptive_simpson(&g, len, tol, noise, p.max_depth)
                }
            }
        }
    };
    SegmentResult { e, tau, alpha }
}

/// The by-parts integral `J` of a segment ([`segment`]) by adaptive quadrature to `tol`
/// (absolute, on `J`), its integrand's end values and derivatives `start`, `end` given
/// ([`by_parts_ends`]). Shared by the scalar path and the vector back end, which takes a
/// segment here when its lanes' first panel is not accepted.
#[allow(clippy::too_many_arguments)]
#[inline]
pub(crate) fn by_parts_adaptive<T: Real>(
    q: &[T; 4],
    sigma: &SegmentSigma<T>,
    alpha: T,
    tau: T,
    len: T,
    start: (T, T),
    end: (T, T),
    tol: T,
    max_depth: u32,
) -> T {
    let g = move |u: T| by_parts_integrand(q, sigma, alpha, u);
    // g = v′·(α(τ) − α(P)), the difference rounded to a few ulp of α and of P (more where P's
    // terms cancel: then the stop comes later, never early).
    let scale = T::c(8.0) * (q[1].abs() + deriv3(q, len).abs()) * (alpha + tau);
    adaptive_hermite(&g, len, start, end, tol, T::c(16.0) * T::EPS * scale, max_depth)
}

/// The by-parts emission's integrand `g(u) = v′(u)·(e^{−P(u)} − e^{−τ})` and its derivative
/// `g′ = v″·(e^{−P} − e^{−τ}) − v′·σ·e^{−P}` ([`segment`]; `alpha` = 1 − e^{−τ}). The difference
/// is taken as `α(τ) − α(P(u))`: no exponential where P ≤ ln 2/2 (the inline opacity), and
/// rounded in absolute terms, which is what the quadrature tolerance bounds.
#[inline(always)]
pub(super) fn by_parts_integrand<T: Real>(q: &[T; 4], sigma: &SegmentSigma<T>, alpha: T, u: T) -> (T, T) {
    let (two, three, six) = (T::c(2.0), T::c(3.0), T::c(6.0));
    let a = sigma.depth(u).opacity();
    let dv = (three * q[3] * u + two * q[2]) * u + q[1];
    let w = alpha - a;
    (dv * w, (six * q[3] * u + two * q[2]) * w - dv * sigma.sigma(u) * (T::one() - a))
}

/// [`by_parts_integrand`] at the segment's ends, in closed form: `P(0) = 0` gives
/// `g = v′(0)·α`, `g′ = v″(0)·α − v′(0)·σ(0)`; `P(len) = τ` gives `g = 0`,
/// `g′ = −v′(len)·σ(len)·e^{−τ}`.
#[inline(always)]
pub(super) fn by_parts_ends<T: Real>(q: &[T; 4], sigma: &SegmentSigma<T>, alpha: T, len: T) -> ((T, T), (T, T)) {
    let two = T::c(2.0);
    let start = (q[1] * alpha, two * q[2] * alpha - q[1] * sigma.sg[0]);
    (start, (T::zero(), -deriv3(q, len) * sigma.sigma(len) * (T::one() - alpha)))
}
