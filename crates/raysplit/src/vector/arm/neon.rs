//! [`Lanes`] on NEON (aarch64): each value four 128-bit registers of two lanes, masks as all
//! ones per lane. NEON has no gathers, compresses or 64-bit products: those go lane by lane
//! through arrays. `vminq`/`vmaxq` treat NaN and signed zeros otherwise than the x86
//! instructions the kernels are written for, so `min` and `max` are a compare and a select.

use super::super::lanes::{op, Lanes};
use std::arch::aarch64::*;

/// NEON (no fused multiply–add used).
#[derive(Clone, Copy)]
pub(in crate::vector) struct Neon;

type D = [float64x2_t; 4];
type Q = [int64x2_t; 4];
type U = [uint64x2_t; 4];

/// `$e` of each register of `$a` (macros, not closures, as in the x86 sets).
macro_rules! each {
    ($a:expr, |$x:ident| $e:expr) => {{
        let a = $a;
        [
            {
                let $x = a[0];
                $e
            },
            {
                let $x = a[1];
                $e
            },
            {
                let $x = a[2];
                $e
            },
            {
                let $x = a[3];
                $e
            },
        ]
    }};
}

/// `$e` of each register of `$a` and `$b`.
macro_rules! both {
    ($a:expr, $b:expr, |$x:ident, $y:ident| $e:expr) => {{
        let (a, b) = ($a, $b);
        [
            {
                let ($x, $y) = (a[0], b[0]);
                $e
            },
            {
                let ($x, $y) = (a[1], b[1]);
                $e
            },
            {
                let ($x, $y) = (a[2], b[2]);
                $e
            },
            {
                let ($x, $y) = (a[3], b[3]);
                $e
            },
        ]
    }};
}

#[inline(always)]
unsafe fn not(x: uint64x2_t) -> uint64x2_t {
    veorq_u64(x, vdupq_n_u64(u64::MAX))
}

#[inline(always)]
unsafe fn lanes_f(x: D) -> [f64; 8] {
    let mut t = [0f64; 8];
    Neon::store(t.as_mut_ptr(), x);
    t
}

#[inline(always)]
unsafe fn lanes_i(x: Q) -> [i64; 8] {
    let mut t = [0i64; 8];
    Neon::store_i(t.as_mut_ptr(), x);
    t
}

impl Lanes for Neon {
    type F = D;
    type I = Q;
    /// The picked lanes' indices, in order (the rest zero).
    type Pick = [u8; 8];
    /// All ones in the lanes of the mask.
    type K = U;

    #[inline(always)]
    unsafe fn splat(x: f64) -> D {
        [vdupq_n_f64(x); 4]
    }
    #[inline(always)]
    unsafe fn load(p: *const f64) -> D {
        [vld1q_f64(p), vld1q_f64(p.add(2)), vld1q_f64(p.add(4)), vld1q_f64(p.add(6))]
    }
    #[inline(always)]
    unsafe fn load_masked(m: u8, p: *const f64) -> D {
        let mut t = [0f64; 8];
        for l in 0..8 {
            if (m >> l) & 1 == 1 {
                t[l] = *p.add(l);
            }
        }
        Self::load(t.as_ptr())
    }
    #[inline(always)]
    unsafe fn store(p: *mut f64, x: D) {
        for j in 0..4 {
            vst1q_f64(p.add(2 * j), x[j]);
        }
    }
    #[inline(always)]
    unsafe fn store_masked(p: *mut f64, m: u8, x: D) {
        let t = lanes_f(x);
        for l in 0..8 {
            if (m >> l) & 1 == 1 {
                *p.add(l) = t[l];
            }
        }
    }
    #[inline(always)]
    unsafe fn add(a: D, b: D) -> D {
        both!(a, b, |a, b| vaddq_f64(a, b))
    }
    #[inline(always)]
    unsafe fn sub(a: D, b: D) -> D {
        both!(a, b, |a, b| vsubq_f64(a, b))
    }
    #[inline(always)]
    unsafe fn mul(a: D, b: D) -> D {
        both!(a, b, |a, b| vmulq_f64(a, b))
    }
    #[inline(always)]
    unsafe fn div(a: D, b: D) -> D {
        both!(a, b, |a, b| vdivq_f64(a, b))
    }
    #[inline(always)]
    unsafe fn sqrt(a: D) -> D {
        each!(a, |a| vsqrtq_f64(a))
    }
    #[inline(always)]
    unsafe fn min(a: D, b: D) -> D {
        both!(a, b, |a, b| vbslq_f64(vcltq_f64(a, b), a, b))
    }
    #[inline(always)]
    unsafe fn max(a: D, b: D) -> D {
        both!(a, b, |a, b| vbslq_f64(vcgtq_f64(a, b), a, b))
    }
    #[inline(always)]
    unsafe fn abs(a: D) -> D {
        each!(a, |a| vabsq_f64(a))
    }
    #[inline(always)]
    unsafe fn neg(a: D) -> D {
        each!(a, |a| vnegq_f64(a))
    }
    #[inline(always)]
    unsafe fn floor(a: D) -> D {
        each!(a, |a| vrndmq_f64(a))
    }
    #[inline(always)]
    unsafe fn ceil(a: D) -> D {
        each!(a, |a| vrndpq_f64(a))
    }
    #[inline(always)]
    unsafe fn round(a: D) -> D {
        each!(a, |a| vrndnq_f64(a))
    }
    #[inline(always)]
    unsafe fn cmp<const OP: i32>(a: D, b: D) -> u8 {
        Self::k_bits(Self::cmp_k::<OP>(a, b))
    }
    #[inline(always)]
    unsafe fn select(a: D, m: u8, b: D) -> D {
        Self::select_k(a, Self::k_of(m), b)
    }
    #[inline(always)]
    unsafe fn keep(m: u8, a: D) -> D {
        Self::select_k(Self::splat(0.0), Self::k_of(m), a)
    }

    #[inline(always)]
    unsafe fn k_of(m: u8) -> U {
        let b = vdupq_n_u64(u64::from(m));
        let bit = |j: u64| vcombine_u64(vcreate_u64(1 << (2 * j)), vcreate_u64(1 << (2 * j + 1)));
        [vtstq_u64(b, bit(0)), vtstq_u64(b, bit(1)), vtstq_u64(b, bit(2)), vtstq_u64(b, bit(3))]
    }
    #[inline(always)]
    unsafe fn k_bits(k: U) -> u8 {
        let mut m = 0u64;
        for j in 0..4 {
            let s = vshrq_n_u64::<63>(k[j]);
            m |= (vgetq_lane_u64::<0>(s) | (vgetq_lane_u64::<1>(s) << 1)) << (2 * j);
        }
        m as u8
    }
    #[inline(always)]
    unsafe fn k_and(a: U, b: U) -> U {
        both!(a, b, |a, b| vandq_u64(a, b))
    }
    #[inline(always)]
    unsafe fn k_or(a: U, b: U) -> U {
        both!(a, b, |a, b| vorrq_u64(a, b))
    }
    #[inline(always)]
    unsafe fn k_andnot(a: U, b: U) -> U {
        both!(a, b, |a, b| vbicq_u64(a, b))
    }
    #[inline(always)]
    unsafe fn cmp_k<const OP: i32>(a: D, b: D) -> U {
        match OP {
            op::EQ => both!(a, b, |a, b| vceqq_f64(a, b)),
            op::LT => both!(a, b, |a, b| vcltq_f64(a, b)),
            op::LE => both!(a, b, |a, b| vcleq_f64(a, b)),
            op::GT => both!(a, b, |a, b| vcgtq_f64(a, b)),
            op::GE => both!(a, b, |a, b| vcgeq_f64(a, b)),
            op::NEQ => both!(a, b, |a, b| not(vceqq_f64(a, b))),
            op::NLT => both!(a, b, |a, b| not(vcltq_f64(a, b))),
            op::NLE => both!(a, b, |a, b| not(vcleq_f64(a, b))),
            _ => unreachable!("predicate {OP}"),
        }
    }
    #[inline(always)]
    unsafe fn eq_k(a: Q, b: Q) -> U {
        both!(a, b, |a, b| vceqq_s64(a, b))
    }
    #[inline(always)]
    unsafe fn gt_uk(a: Q, b: Q) -> U {
        both!(a, b, |a, b| vcgtq_u64(vreinterpretq_u64_s64(a), vreinterpretq_u64_s64(b)))
    }
    #[inline(always)]
    unsafe fn gt_k(a: Q, b: Q) -> U {
        both!(a, b, |a, b| vcgtq_s64(a, b))
    }
    #[inline(always)]
    unsafe fn testn_k(a: Q, b: Q) -> U {
        both!(a, b, |a, b| not(vtstq_s64(a, b)))
    }
    #[inline(always)]
    unsafe fn select_k(a: D, k: U, b: D) -> D {
        [
            vbslq_f64(k[0], b[0], a[0]),
            vbslq_f64(k[1], b[1], a[1]),
            vbslq_f64(k[2], b[2], a[2]),
            vbslq_f64(k[3], b[3], a[3]),
        ]
    }
    #[inline(always)]
    unsafe fn select_ik(a: Q, k: U, b: Q) -> Q {
        [
            vbslq_s64(k[0], b[0], a[0]),
            vbslq_s64(k[1], b[1], a[1]),
            vbslq_s64(k[2], b[2], a[2]),
            vbslq_s64(k[3], b[3], a[3]),
        ]
    }
    #[inline(always)]
    unsafe fn gather_masked_ik(k: U, p: *const i64, idx: Q) -> Q {
        let (m, i) = (Self::k_bits(k), lanes_i(idx));
        let mut t = [0i64; 8];
        for l in 0..8 {
            if (m >> l) & 1 == 1 {
                t[l] = *p.offset(i[l] as isize);
            }
        }
        Self::load_i(t.as_ptr())
    }

    #[inline(always)]
    unsafe fn splat_i(x: i64) -> Q {
        [vdupq_n_s64(x); 4]
    }
    #[inline(always)]
    unsafe fn load_i(p: *const i64) -> Q {
        [vld1q_s64(p), vld1q_s64(p.add(2)), vld1q_s64(p.add(4)), vld1q_s64(p.add(6))]
    }
    #[inline(always)]
    unsafe fn load_masked_i(m: u8, p: *const i64) -> Q {
        let mut t = [0i64; 8];
        for l in 0..8 {
            if (m >> l) & 1 == 1 {
                t[l] = *p.add(l);
            }
        }
        Self::load_i(t.as_ptr())
    }
    #[inline(always)]
    unsafe fn store_i(p: *mut i64, x: Q) {
        for j in 0..4 {
            vst1q_s64(p.add(2 * j), x[j]);
        }
    }
    #[inline(always)]
    unsafe fn add_i(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| vaddq_s64(a, b))
    }
    #[inline(always)]
    unsafe fn sub_i(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| vsubq_s64(a, b))
    }
    #[inline(always)]
    unsafe fn mul_i(a: Q, b: Q) -> Q {
        let (a, b) = (lanes_i(a), lanes_i(b));
        let mut t = [0i64; 8];
        for l in 0..8 {
            t[l] = a[l].wrapping_mul(b[l]);
        }
        Self::load_i(t.as_ptr())
    }
    #[inline(always)]
    unsafe fn and_i(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| vandq_s64(a, b))
    }
    #[inline(always)]
    unsafe fn shr_i(a: Q, n: i32) -> Q {
        let n = vdupq_n_s64(-i64::from(n));
        each!(a, |a| vreinterpretq_s64_u64(vshlq_u64(vreinterpretq_u64_s64(a), n)))
    }
    #[inline(always)]
    unsafe fn shl_i(a: Q, n: i32) -> Q {
        let n = vdupq_n_s64(i64::from(n));
        each!(a, |a| vshlq_s64(a, n))
    }
    #[inline(always)]
    unsafe fn shrv_i(a: Q, n: Q) -> Q {
        both!(a, n, |a, n| vreinterpretq_s64_u64(vshlq_u64(vreinterpretq_u64_s64(a), vnegq_s64(n))))
    }
    #[inline(always)]
    unsafe fn min_i(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| vbslq_s64(vcltq_s64(a, b), a, b))
    }
    #[inline(always)]
    unsafe fn max_i(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| vbslq_s64(vcgtq_s64(a, b), a, b))
    }
    #[inline(always)]
    unsafe fn gt_i(a: Q, b: Q) -> u8 {
        Self::k_bits(both!(a, b, |a, b| vcgtq_s64(a, b)))
    }
    #[inline(always)]
    unsafe fn select_i(a: Q, m: u8, b: Q) -> Q {
        Self::select_ik(a, Self::k_of(m), b)
    }
    #[inline(always)]
    unsafe fn keep_i(m: u8, a: Q) -> Q {
        Self::select_ik(Self::splat_i(0), Self::k_of(m), a)
    }

    #[inline(always)]
    unsafe fn to_f(x: Q) -> D {
        each!(x, |x| vcvtq_f64_s64(x))
    }
    #[inline(always)]
    unsafe fn to_i(x: D) -> Q {
        each!(x, |x| vcvtq_s64_f64(x))
    }
    #[inline(always)]
    unsafe fn to_index(x: D, hi: Q) -> Q {
        // As on AVX2: 0 ≤ trunc(x) < 2⁶³ (NaN fails both), then min(trunc(x), hi).
        let t = each!(x, |x| vrndq_f64(x));
        let inside = Self::k_and(
            Self::cmp_k::<{ op::GE }>(t, Self::splat(0.0)),
            Self::cmp_k::<{ op::LT }>(t, Self::splat((1u64 << 63) as f64)),
        );
        Self::to_i(Self::select_k(Self::splat(0.0), inside, Self::min(t, Self::to_f(hi))))
    }
    #[inline(always)]
    unsafe fn bits_f(x: Q) -> D {
        each!(x, |x| vreinterpretq_f64_s64(x))
    }

    #[inline(always)]
    unsafe fn gather(p: *const f64, idx: Q) -> D {
        let i = lanes_i(idx);
        let t: [f64; 8] = std::array::from_fn(|l| *p.offset(i[l] as isize));
        Self::load(t.as_ptr())
    }
    #[inline(always)]
    unsafe fn gather_masked_u32(m: u8, p: *const u32, idx: Q) -> Q {
        let i = lanes_i(idx);
        let mut t = [0i64; 8];
        for l in 0..8 {
            if (m >> l) & 1 == 1 {
                t[l] = i64::from(*p.offset(i[l] as isize));
            }
        }
        Self::load_i(t.as_ptr())
    }
    #[inline(always)]
    unsafe fn gather_f32(p: *const f32, idx: Q) -> D {
        let i = lanes_i(idx);
        let t: [f64; 8] = std::array::from_fn(|l| f64::from(*p.offset(i[l] as isize)));
        Self::load(t.as_ptr())
    }
    #[inline(always)]
    unsafe fn gather_u8_pair(p: *const u8, _len: usize, idx: Q) -> (D, D) {
        let i = lanes_i(idx);
        let a: [f64; 8] = std::array::from_fn(|l| f64::from(*p.offset(i[l] as isize)));
        let b: [f64; 8] = std::array::from_fn(|l| f64::from(*p.offset(i[l] as isize + 1)));
        (Self::load(a.as_ptr()), Self::load(b.as_ptr()))
    }
    #[inline(always)]
    unsafe fn gather_16_pair(p: *const u16, idx: Q, signed: bool) -> (D, D) {
        let i = lanes_i(idx);
        let v = |x: u16| if signed { f64::from(x as i16) } else { f64::from(x) };
        let a: [f64; 8] = std::array::from_fn(|l| v(*p.offset(i[l] as isize)));
        let b: [f64; 8] = std::array::from_fn(|l| v(*p.offset(i[l] as isize + 1)));
        (Self::load(a.as_ptr()), Self::load(b.as_ptr()))
    }
    #[inline(always)]
    unsafe fn table16(t: &[f64; 16], i: Q) -> D {
        let i = lanes_i(i);
        let v: [f64; 8] = std::array::from_fn(|l| t[(i[l] & 15) as usize]);
        Self::load(v.as_ptr())
    }

    #[inline(always)]
    unsafe fn compress(m: u8) -> [u8; 8] {
        let mut k = [0u8; 8];
        let mut n = 0;
        for l in 0..8 {
            if (m >> l) & 1 == 1 {
                k[n] = l as u8;
                n += 1;
            }
        }
        k
    }
    #[inline(always)]
    unsafe fn store_picked(p: *mut f64, k: [u8; 8], x: D) {
        let t = lanes_f(x);
        for j in 0..8 {
            *p.add(j) = t[usize::from(k[j])];
        }
    }
    #[inline(always)]
    unsafe fn store_picked_i(p: *mut i64, k: [u8; 8], x: Q) {
        let t = lanes_i(x);
        for j in 0..8 {
            *p.add(j) = t[usize::from(k[j])];
        }
    }
    #[inline(always)]
    unsafe fn store_picked_u32(p: *mut u32, k: [u8; 8], x: Q) {
        let t = lanes_i(x);
        for j in 0..8 {
            *p.add(j) = t[usize::from(k[j])] as u32;
        }
    }
}
