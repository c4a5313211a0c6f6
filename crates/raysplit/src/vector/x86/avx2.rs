//! [`Lanes`] on AVX2: each value a pair of 256-bit registers (lanes 0–3, 4–7), masks as
//! `u8` bits (compares through `movemask`, blends from the bits expanded to lanes). What AVX2
//! lacks is built exactly: 64-bit min/max and unsigned compares from signed ones, the 64-bit
//! product from 32-bit ones, integer–f64 conversions of indices by the 2⁵²+2⁵¹ bias, the
//! compress by a table of permutes per half, the TF tables read by gathers. Most gathers are
//! scalar loads by the lanes' indices: faster here than `vpgatherqq` on AMD Zen 3.

use super::super::lanes::Lanes;
use std::arch::x86_64::*;

/// AVX2 (no fused multiply–add used).
#[derive(Clone, Copy)]
pub(in crate::vector) struct Avx2;

type D = [__m256d; 2];
type Q = [__m256i; 2];

/// 2⁵² + 2⁵¹: `x + BIAS` holds an integer |x| < 2⁵¹ in its low mantissa bits.
const BIAS: f64 = 6_755_399_441_055_744.0;

/// The bits of `m` as lane masks: lane `l`'s sign bit is bit `l` of `m` (what blends, masked
/// loads, stores and gathers read; the other bits are not a mask).
#[inline(always)]
unsafe fn lanes_of(m: u8) -> Q {
    let b = _mm256_set1_epi64x(i64::from(m));
    [_mm256_sllv_epi64(b, _mm256_set_epi64x(60, 61, 62, 63)), _mm256_sllv_epi64(b, _mm256_set_epi64x(56, 57, 58, 59))]
}

/// As [`lanes_of`], for 32-bit lanes (the 32-bit gathers).
#[inline(always)]
unsafe fn lanes32_of(m: u8) -> [__m128i; 2] {
    let b = _mm_set1_epi32(i32::from(m));
    [_mm_sllv_epi32(b, _mm_set_epi32(28, 29, 30, 31)), _mm_sllv_epi32(b, _mm_set_epi32(24, 25, 26, 27))]
}

/// `b` in the lanes whose sign bit `k` has set, `a` elsewhere.
#[inline(always)]
unsafe fn blend_i(a: __m256i, b: __m256i, k: __m256i) -> __m256i {
    _mm256_castpd_si256(_mm256_blendv_pd(_mm256_castsi256_pd(a), _mm256_castsi256_pd(b), _mm256_castsi256_pd(k)))
}

/// The lanes of `q` in memory. Scalar loads by them beat AVX2's 64-bit-index gathers on AMD
/// Zen 3 (docs/bench/real-data-speed.md, third and fourth rounds); the masked 32-bit gather
/// stays a gather (slower as loads with a branch per lane).
#[inline(always)]
unsafe fn indices(q: Q) -> [i64; 8] {
    let mut ix = [0i64; 8];
    _mm256_storeu_si256(ix.as_mut_ptr().cast(), q[0]);
    _mm256_storeu_si256(ix.as_mut_ptr().add(4).cast(), q[1]);
    ix
}

/// The pair of registers `$set` makes of lanes 0–7, lane `l` being `$g(l)`.
macro_rules! by_lane {
    ($set:ident, $g:expr) => {{
        let g = $g;
        [$set(g(3), g(2), g(1), g(0)), $set(g(7), g(6), g(5), g(4))]
    }};
}

/// Lane masks of f64 lanes as bits.
#[inline(always)]
unsafe fn bits_of(m: D) -> u8 {
    (_mm256_movemask_pd(m[0]) | (_mm256_movemask_pd(m[1]) << 4)) as u8
}

/// Lane masks of i64 lanes as bits.
#[inline(always)]
unsafe fn bits_of_i(m: Q) -> u8 {
    bits_of([_mm256_castsi256_pd(m[0]), _mm256_castsi256_pd(m[1])])
}

/// `$e` of each half of `$a` (macros, not closures: a closure has no target features, so
/// the intrinsics in it would not inline).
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
        ]
    }};
}

/// `$e` of each half of `$a` and `$b`.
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
        ]
    }};
}

/// For each 4-bit mask, the 32-bit permute that moves its 64-bit lanes to the front, in order.
const COMPRESS: [[i32; 8]; 16] = {
    let mut t = [[0i32; 8]; 16];
    let mut m = 0;
    while m < 16 {
        let mut k = 0;
        let mut l: i32 = 0;
        while l < 4 {
            if m & (1 << l) != 0 {
                t[m][2 * k] = 2 * l;
                t[m][2 * k + 1] = 2 * l + 1;
                k += 1;
            }
            l += 1;
        }
        m += 1;
    }
    t
};

impl Lanes for Avx2 {
    type F = D;
    type I = Q;
    /// Each half's permute, and how many lanes the low half keeps.
    type Pick = (Q, usize);
    /// Lane `l`'s sign bit is the mask's (compares set every bit, [`lanes_of`] the sign).
    type K = Q;

    #[inline(always)]
    unsafe fn splat(x: f64) -> D {
        [_mm256_set1_pd(x); 2]
    }
    #[inline(always)]
    unsafe fn load(p: *const f64) -> D {
        [_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(4))]
    }
    #[inline(always)]
    unsafe fn load_masked(m: u8, p: *const f64) -> D {
        let k = lanes_of(m);
        [_mm256_maskload_pd(p, k[0]), _mm256_maskload_pd(p.add(4), k[1])]
    }
    #[inline(always)]
    unsafe fn store(p: *mut f64, x: D) {
        _mm256_storeu_pd(p, x[0]);
        _mm256_storeu_pd(p.add(4), x[1]);
    }
    #[inline(always)]
    unsafe fn store_masked(p: *mut f64, m: u8, x: D) {
        let k = lanes_of(m);
        _mm256_maskstore_pd(p, k[0], x[0]);
        _mm256_maskstore_pd(p.add(4), k[1], x[1]);
    }
    #[inline(always)]
    unsafe fn add(a: D, b: D) -> D {
        both!(a, b, |a, b| _mm256_add_pd(a, b))
    }
    #[inline(always)]
    unsafe fn sub(a: D, b: D) -> D {
        both!(a, b, |a, b| _mm256_sub_pd(a, b))
    }
    #[inline(always)]
    unsafe fn mul(a: D, b: D) -> D {
        both!(a, b, |a, b| _mm256_mul_pd(a, b))
    }
    #[inline(always)]
    unsafe fn div(a: D, b: D) -> D {
        both!(a, b, |a, b| _mm256_div_pd(a, b))
    }
    #[inline(always)]
    unsafe fn sqrt(a: D) -> D {
        each!(a, |a| _mm256_sqrt_pd(a))
    }
    #[inline(always)]
    unsafe fn min(a: D, b: D) -> D {
        both!(a, b, |a, b| _mm256_min_pd(a, b))
    }
    #[inline(always)]
    unsafe fn max(a: D, b: D) -> D {
        both!(a, b, |a, b| _mm256_max_pd(a, b))
    }
    #[inline(always)]
    unsafe fn abs(a: D) -> D {
        let m = _mm256_castsi256_pd(_mm256_set1_epi64x(i64::MAX));
        each!(a, |a| _mm256_and_pd(a, m))
    }
    #[inline(always)]
    unsafe fn neg(a: D) -> D {
        let s = _mm256_set1_pd(-0.0);
        each!(a, |a| _mm256_xor_pd(a, s))
    }
    #[inline(always)]
    unsafe fn floor(a: D) -> D {
        each!(a, |a| _mm256_round_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(a))
    }
    #[inline(always)]
    unsafe fn ceil(a: D) -> D {
        each!(a, |a| _mm256_round_pd::<{ _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC }>(a))
    }
    #[inline(always)]
    unsafe fn round(a: D) -> D {
        each!(a, |a| _mm256_round_pd::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(a))
    }
    #[inline(always)]
    unsafe fn cmp<const OP: i32>(a: D, b: D) -> u8 {
        bits_of(both!(a, b, |a, b| _mm256_cmp_pd::<OP>(a, b)))
    }
    #[inline(always)]
    unsafe fn select(a: D, m: u8, b: D) -> D {
        let k = lanes_of(m);
        [
            _mm256_blendv_pd(a[0], b[0], _mm256_castsi256_pd(k[0])),
            _mm256_blendv_pd(a[1], b[1], _mm256_castsi256_pd(k[1])),
        ]
    }
    #[inline(always)]
    unsafe fn keep(m: u8, a: D) -> D {
        let (k, z) = (lanes_of(m), _mm256_setzero_pd());
        [_mm256_blendv_pd(z, a[0], _mm256_castsi256_pd(k[0])), _mm256_blendv_pd(z, a[1], _mm256_castsi256_pd(k[1]))]
    }

    #[inline(always)]
    unsafe fn k_of(m: u8) -> Q {
        lanes_of(m)
    }
    #[inline(always)]
    unsafe fn k_bits(k: Q) -> u8 {
        bits_of_i(k)
    }
    #[inline(always)]
    unsafe fn k_and(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| _mm256_and_si256(a, b))
    }
    #[inline(always)]
    unsafe fn k_or(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| _mm256_or_si256(a, b))
    }
    #[inline(always)]
    unsafe fn k_andnot(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| _mm256_andnot_si256(b, a))
    }
    #[inline(always)]
    unsafe fn cmp_k<const OP: i32>(a: D, b: D) -> Q {
        both!(a, b, |a, b| _mm256_castpd_si256(_mm256_cmp_pd::<OP>(a, b)))
    }
    #[inline(always)]
    unsafe fn eq_k(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| _mm256_cmpeq_epi64(a, b))
    }
    #[inline(always)]
    unsafe fn gt_uk(a: Q, b: Q) -> Q {
        let s = _mm256_set1_epi64x(i64::MIN);
        both!(a, b, |a, b| _mm256_cmpgt_epi64(_mm256_xor_si256(a, s), _mm256_xor_si256(b, s)))
    }
    #[inline(always)]
    unsafe fn gt_k(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| _mm256_cmpgt_epi64(a, b))
    }
    #[inline(always)]
    unsafe fn testn_k(a: Q, b: Q) -> Q {
        let z = _mm256_setzero_si256();
        both!(a, b, |a, b| _mm256_cmpeq_epi64(_mm256_and_si256(a, b), z))
    }
    #[inline(always)]
    unsafe fn select_k(a: D, k: Q, b: D) -> D {
        [
            _mm256_blendv_pd(a[0], b[0], _mm256_castsi256_pd(k[0])),
            _mm256_blendv_pd(a[1], b[1], _mm256_castsi256_pd(k[1])),
        ]
    }
    #[inline(always)]
    unsafe fn select_ik(a: Q, k: Q, b: Q) -> Q {
        [blend_i(a[0], b[0], k[0]), blend_i(a[1], b[1], k[1])]
    }
    #[inline(always)]
    unsafe fn gather_masked_ik(k: Q, p: *const i64, idx: Q) -> Q {
        let (m, ix) = (Self::k_bits(k), indices(idx));
        by_lane!(_mm256_set_epi64x, |l: usize| if (m >> l) & 1 != 0 { *p.add(ix[l] as usize) } else { 0 })
    }

    #[inline(always)]
    unsafe fn splat_i(x: i64) -> Q {
        [_mm256_set1_epi64x(x); 2]
    }
    #[inline(always)]
    unsafe fn load_i(p: *const i64) -> Q {
        [_mm256_loadu_si256(p.cast()), _mm256_loadu_si256(p.add(4).cast())]
    }
    #[inline(always)]
    unsafe fn load_masked_i(m: u8, p: *const i64) -> Q {
        let k = lanes_of(m);
        [_mm256_maskload_epi64(p, k[0]), _mm256_maskload_epi64(p.add(4), k[1])]
    }
    #[inline(always)]
    unsafe fn store_i(p: *mut i64, x: Q) {
        _mm256_storeu_si256(p.cast(), x[0]);
        _mm256_storeu_si256(p.add(4).cast(), x[1]);
    }
    #[inline(always)]
    unsafe fn add_i(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| _mm256_add_epi64(a, b))
    }
    #[inline(always)]
    unsafe fn sub_i(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| _mm256_sub_epi64(a, b))
    }
    #[inline(always)]
    unsafe fn mul_i(a: Q, b: Q) -> Q {
        // lo·lo + (hi·lo + lo·hi)·2³², modulo 2⁶⁴.
        both!(a, b, |a, b| {
            let ll = _mm256_mul_epu32(a, b);
            let hl = _mm256_mul_epu32(_mm256_srli_epi64::<32>(a), b);
            let lh = _mm256_mul_epu32(a, _mm256_srli_epi64::<32>(b));
            _mm256_add_epi64(ll, _mm256_slli_epi64::<32>(_mm256_add_epi64(hl, lh)))
        })
    }
    #[inline(always)]
    unsafe fn and_i(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| _mm256_and_si256(a, b))
    }
    #[inline(always)]
    unsafe fn shr_i(a: Q, n: i32) -> Q {
        let n = _mm_cvtsi32_si128(n);
        each!(a, |a| _mm256_srl_epi64(a, n))
    }
    #[inline(always)]
    unsafe fn shl_i(a: Q, n: i32) -> Q {
        let n = _mm_cvtsi32_si128(n);
        each!(a, |a| _mm256_sll_epi64(a, n))
    }
    #[inline(always)]
    unsafe fn shrv_i(a: Q, n: Q) -> Q {
        both!(a, n, |a, n| _mm256_srlv_epi64(a, n))
    }
    #[inline(always)]
    unsafe fn min_i(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| _mm256_blendv_epi8(a, b, _mm256_cmpgt_epi64(a, b)))
    }
    #[inline(always)]
    unsafe fn max_i(a: Q, b: Q) -> Q {
        both!(a, b, |a, b| _mm256_blendv_epi8(b, a, _mm256_cmpgt_epi64(a, b)))
    }
    #[inline(always)]
    unsafe fn gt_i(a: Q, b: Q) -> u8 {
        bits_of_i(both!(a, b, |a, b| _mm256_cmpgt_epi64(a, b)))
    }
    #[inline(always)]
    unsafe fn select_i(a: Q, m: u8, b: Q) -> Q {
        let k = lanes_of(m);
        [blend_i(a[0], b[0], k[0]), blend_i(a[1], b[1], k[1])]
    }
    #[inline(always)]
    unsafe fn keep_i(m: u8, a: Q) -> Q {
        let (k, z) = (lanes_of(m), _mm256_setzero_si256());
        [blend_i(z, a[0], k[0]), blend_i(z, a[1], k[1])]
    }

    #[inline(always)]
    unsafe fn to_f(x: Q) -> D {
        let (bias_i, bias) = (_mm256_castpd_si256(_mm256_set1_pd(BIAS)), _mm256_set1_pd(BIAS));
        each!(x, |x| _mm256_sub_pd(_mm256_castsi256_pd(_mm256_add_epi64(x, bias_i)), bias))
    }
    #[inline(always)]
    unsafe fn to_i(x: D) -> Q {
        let (bias_i, bias) = (_mm256_castpd_si256(_mm256_set1_pd(BIAS)), _mm256_set1_pd(BIAS));
        each!(x, |x| _mm256_sub_epi64(_mm256_castpd_si256(_mm256_add_pd(x, bias)), bias_i))
    }
    #[inline(always)]
    unsafe fn to_index(x: D, hi: Q) -> Q {
        // In range: 0 ≤ trunc(x) < 2⁶³ (NaN fails both); then min(trunc(x), hi), an integer
        // below 2⁵¹, converted exactly. −0 converts to 0.
        let t = each!(x, |x| _mm256_round_pd::<{ _MM_FROUND_TO_ZERO | _MM_FROUND_NO_EXC }>(x));
        let inside = Self::cmp::<{ _CMP_GE_OQ }>(t, Self::splat(0.0))
            & Self::cmp::<{ _CMP_LT_OQ }>(t, Self::splat((1u64 << 63) as f64));
        Self::to_i(Self::keep(inside, Self::min(t, Self::to_f(hi))))
    }
    #[inline(always)]
    unsafe fn bits_f(x: Q) -> D {
        each!(x, |x| _mm256_castsi256_pd(x))
    }

    #[inline(always)]
    unsafe fn gather(p: *const f64, idx: Q) -> D {
        let ix = indices(idx);
        by_lane!(_mm256_set_pd, |l: usize| *p.add(ix[l] as usize))
    }
    #[inline(always)]
    unsafe fn gather_masked_u32(m: u8, p: *const u32, idx: Q) -> Q {
        let k = lanes32_of(m);
        let z = _mm_setzero_si128();
        [
            _mm256_cvtepu32_epi64(_mm256_mask_i64gather_epi32::<4>(z, p.cast(), idx[0], k[0])),
            _mm256_cvtepu32_epi64(_mm256_mask_i64gather_epi32::<4>(z, p.cast(), idx[1], k[1])),
        ]
    }
    #[inline(always)]
    unsafe fn gather_f32(p: *const f32, idx: Q) -> D {
        each!(idx, |i| _mm256_cvtps_pd(_mm256_i64gather_ps::<4>(p, i)))
    }
    #[inline(always)]
    unsafe fn gather_u8_pair(p: *const u8, len: usize, idx: Q) -> (D, D) {
        // One 16-bit load reads both (the first in the low byte; the pair never passes the
        // last voxel).
        let ix = indices(idx);
        debug_assert!(ix.iter().all(|&i| (i as usize) + 1 < len));
        let w = by_lane!(_mm_set_epi32, |l: usize| i32::from(p.add(ix[l] as usize).cast::<u16>().read_unaligned()));
        let m = _mm_set1_epi32(0xff);
        let (lo, hi) = (each!(w, |w| _mm_and_si128(w, m)), each!(w, |w| _mm_srli_epi32::<8>(w)));
        (each!(lo, |x| _mm256_cvtepi32_pd(x)), each!(hi, |x| _mm256_cvtepi32_pd(x)))
    }
    #[inline(always)]
    unsafe fn gather_16_pair(p: *const u16, idx: Q, signed: bool) -> (D, D) {
        // One 32-bit load reads both (little-endian: the first in the low half).
        let ix = indices(idx);
        let w = by_lane!(_mm_set_epi32, |l: usize| p.add(ix[l] as usize).cast::<i32>().read_unaligned());
        let (lo, hi) = if signed {
            (each!(w, |w| _mm_srai_epi32::<16>(_mm_slli_epi32::<16>(w))), each!(w, |w| _mm_srai_epi32::<16>(w)))
        } else {
            let m = _mm_set1_epi32(0xffff);
            (each!(w, |w| _mm_and_si128(w, m)), each!(w, |w| _mm_srli_epi32::<16>(w)))
        };
        (each!(lo, |x| _mm256_cvtepi32_pd(x)), each!(hi, |x| _mm256_cvtepi32_pd(x)))
    }
    #[inline(always)]
    unsafe fn table16(t: &[f64; 16], i: Q) -> D {
        Self::gather(t.as_ptr(), Self::and_i(i, Self::splat_i(15)))
    }

    #[inline(always)]
    unsafe fn compress(m: u8) -> (Q, usize) {
        let lo = usize::from(m & 15);
        let hi = usize::from(m >> 4);
        let t = &COMPRESS;
        (
            [_mm256_loadu_si256(t[lo].as_ptr().cast()), _mm256_loadu_si256(t[hi].as_ptr().cast())],
            lo.count_ones() as usize,
        )
    }
    #[inline(always)]
    unsafe fn store_picked(p: *mut f64, (k, n): (Q, usize), x: D) {
        let v = both!(x, k, |x, k| _mm256_castsi256_pd(_mm256_permutevar8x32_epi32(_mm256_castpd_si256(x), k)));
        _mm256_storeu_pd(p, v[0]);
        _mm256_storeu_pd(p.add(n), v[1]);
    }
    #[inline(always)]
    unsafe fn store_picked_i(p: *mut i64, (k, n): (Q, usize), x: Q) {
        _mm256_storeu_si256(p.cast(), _mm256_permutevar8x32_epi32(x[0], k[0]));
        _mm256_storeu_si256(p.add(n).cast(), _mm256_permutevar8x32_epi32(x[1], k[1]));
    }
    #[inline(always)]
    unsafe fn store_picked_u32(p: *mut u32, (k, n): (Q, usize), x: Q) {
        // Picked, then each lane's low half to the front.
        let low = _mm256_set_epi32(7, 5, 3, 1, 6, 4, 2, 0);
        let v = both!(x, k, |x, k| {
            _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(_mm256_permutevar8x32_epi32(x, k), low))
        });
        _mm_storeu_si128(p.cast(), v[0]);
        _mm_storeu_si128(p.add(n).cast(), v[1]);
    }
}
