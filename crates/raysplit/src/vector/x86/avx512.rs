//! [`Lanes`] on AVX-512 F and DQ: one 512-bit register per value, `__mmask8` masks.

use super::super::lanes::Lanes;
use std::arch::x86_64::*;

/// AVX-512 F and DQ (with AVX2 for the 256-bit halves of the pair gathers).
#[derive(Clone, Copy)]
pub(in crate::vector) struct Avx512;

impl Lanes for Avx512 {
    type F = __m512d;
    type I = __m512i;
    type Pick = __m512i;
    type K = u8;

    #[inline(always)]
    unsafe fn splat(x: f64) -> __m512d {
        _mm512_set1_pd(x)
    }
    #[inline(always)]
    unsafe fn load(p: *const f64) -> __m512d {
        _mm512_loadu_pd(p)
    }
    #[inline(always)]
    unsafe fn load_masked(m: u8, p: *const f64) -> __m512d {
        _mm512_maskz_loadu_pd(m, p)
    }
    #[inline(always)]
    unsafe fn store(p: *mut f64, x: __m512d) {
        _mm512_storeu_pd(p, x)
    }
    #[inline(always)]
    unsafe fn store_masked(p: *mut f64, m: u8, x: __m512d) {
        _mm512_mask_storeu_pd(p, m, x)
    }
    #[inline(always)]
    unsafe fn add(a: __m512d, b: __m512d) -> __m512d {
        _mm512_add_pd(a, b)
    }
    #[inline(always)]
    unsafe fn sub(a: __m512d, b: __m512d) -> __m512d {
        _mm512_sub_pd(a, b)
    }
    #[inline(always)]
    unsafe fn mul(a: __m512d, b: __m512d) -> __m512d {
        _mm512_mul_pd(a, b)
    }
    #[inline(always)]
    unsafe fn div(a: __m512d, b: __m512d) -> __m512d {
        _mm512_div_pd(a, b)
    }
    #[inline(always)]
    unsafe fn sqrt(a: __m512d) -> __m512d {
        _mm512_sqrt_pd(a)
    }
    #[inline(always)]
    unsafe fn min(a: __m512d, b: __m512d) -> __m512d {
        _mm512_min_pd(a, b)
    }
    #[inline(always)]
    unsafe fn max(a: __m512d, b: __m512d) -> __m512d {
        _mm512_max_pd(a, b)
    }
    #[inline(always)]
    unsafe fn abs(a: __m512d) -> __m512d {
        _mm512_abs_pd(a)
    }
    #[inline(always)]
    unsafe fn neg(a: __m512d) -> __m512d {
        _mm512_xor_pd(a, _mm512_set1_pd(-0.0))
    }
    #[inline(always)]
    unsafe fn floor(a: __m512d) -> __m512d {
        _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(a)
    }
    #[inline(always)]
    unsafe fn ceil(a: __m512d) -> __m512d {
        _mm512_roundscale_pd::<{ _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC }>(a)
    }
    #[inline(always)]
    unsafe fn round(a: __m512d) -> __m512d {
        _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(a)
    }
    #[inline(always)]
    unsafe fn cmp<const OP: i32>(a: __m512d, b: __m512d) -> u8 {
        _mm512_cmp_pd_mask::<OP>(a, b)
    }
    #[inline(always)]
    unsafe fn select(a: __m512d, m: u8, b: __m512d) -> __m512d {
        _mm512_mask_mov_pd(a, m, b)
    }
    #[inline(always)]
    unsafe fn keep(m: u8, a: __m512d) -> __m512d {
        _mm512_maskz_mov_pd(m, a)
    }

    #[inline(always)]
    unsafe fn k_of(m: u8) -> u8 {
        m
    }
    #[inline(always)]
    unsafe fn k_bits(k: u8) -> u8 {
        k
    }
    #[inline(always)]
    unsafe fn k_and(a: u8, b: u8) -> u8 {
        a & b
    }
    #[inline(always)]
    unsafe fn k_or(a: u8, b: u8) -> u8 {
        a | b
    }
    #[inline(always)]
    unsafe fn k_andnot(a: u8, b: u8) -> u8 {
        a & !b
    }
    #[inline(always)]
    unsafe fn cmp_k<const OP: i32>(a: __m512d, b: __m512d) -> u8 {
        _mm512_cmp_pd_mask::<OP>(a, b)
    }
    #[inline(always)]
    unsafe fn eq_k(a: __m512i, b: __m512i) -> u8 {
        _mm512_cmpeq_epi64_mask(a, b)
    }
    #[inline(always)]
    unsafe fn gt_uk(a: __m512i, b: __m512i) -> u8 {
        _mm512_cmpgt_epu64_mask(a, b)
    }
    #[inline(always)]
    unsafe fn gt_k(a: __m512i, b: __m512i) -> u8 {
        _mm512_cmpgt_epi64_mask(a, b)
    }
    #[inline(always)]
    unsafe fn testn_k(a: __m512i, b: __m512i) -> u8 {
        _mm512_testn_epi64_mask(a, b)
    }
    #[inline(always)]
    unsafe fn select_k(a: __m512d, k: u8, b: __m512d) -> __m512d {
        _mm512_mask_mov_pd(a, k, b)
    }
    #[inline(always)]
    unsafe fn select_ik(a: __m512i, k: u8, b: __m512i) -> __m512i {
        _mm512_mask_mov_epi64(a, k, b)
    }
    #[inline(always)]
    unsafe fn gather_masked_ik(k: u8, p: *const i64, idx: __m512i) -> __m512i {
        _mm512_mask_i64gather_epi64::<8>(_mm512_setzero_si512(), k, idx, p)
    }

    #[inline(always)]
    unsafe fn splat_i(x: i64) -> __m512i {
        _mm512_set1_epi64(x)
    }
    #[inline(always)]
    unsafe fn load_i(p: *const i64) -> __m512i {
        _mm512_loadu_epi64(p)
    }
    #[inline(always)]
    unsafe fn load_masked_i(m: u8, p: *const i64) -> __m512i {
        _mm512_maskz_loadu_epi64(m, p)
    }
    #[inline(always)]
    unsafe fn store_i(p: *mut i64, x: __m512i) {
        _mm512_storeu_epi64(p, x)
    }
    #[inline(always)]
    unsafe fn add_i(a: __m512i, b: __m512i) -> __m512i {
        _mm512_add_epi64(a, b)
    }
    #[inline(always)]
    unsafe fn sub_i(a: __m512i, b: __m512i) -> __m512i {
        _mm512_sub_epi64(a, b)
    }
    #[inline(always)]
    unsafe fn mul_i(a: __m512i, b: __m512i) -> __m512i {
        _mm512_mullo_epi64(a, b)
    }
    #[inline(always)]
    unsafe fn and_i(a: __m512i, b: __m512i) -> __m512i {
        _mm512_and_si512(a, b)
    }
    #[inline(always)]
    unsafe fn shr_i(a: __m512i, n: i32) -> __m512i {
        _mm512_srl_epi64(a, _mm_cvtsi32_si128(n))
    }
    #[inline(always)]
    unsafe fn shl_i(a: __m512i, n: i32) -> __m512i {
        _mm512_sll_epi64(a, _mm_cvtsi32_si128(n))
    }
    #[inline(always)]
    unsafe fn shrv_i(a: __m512i, n: __m512i) -> __m512i {
        _mm512_srlv_epi64(a, n)
    }
    #[inline(always)]
    unsafe fn min_i(a: __m512i, b: __m512i) -> __m512i {
        _mm512_min_epi64(a, b)
    }
    #[inline(always)]
    unsafe fn max_i(a: __m512i, b: __m512i) -> __m512i {
        _mm512_max_epi64(a, b)
    }
    #[inline(always)]
    unsafe fn gt_i(a: __m512i, b: __m512i) -> u8 {
        _mm512_cmpgt_epi64_mask(a, b)
    }
    #[inline(always)]
    unsafe fn select_i(a: __m512i, m: u8, b: __m512i) -> __m512i {
        _mm512_mask_mov_epi64(a, m, b)
    }
    #[inline(always)]
    unsafe fn keep_i(m: u8, a: __m512i) -> __m512i {
        _mm512_maskz_mov_epi64(m, a)
    }

    #[inline(always)]
    unsafe fn to_f(x: __m512i) -> __m512d {
        _mm512_cvtepi64_pd(x)
    }
    #[inline(always)]
    unsafe fn to_i(x: __m512d) -> __m512i {
        _mm512_cvtpd_epi64(x)
    }
    #[inline(always)]
    unsafe fn to_index(x: __m512d, hi: __m512i) -> __m512i {
        // Out of range or NaN converts to i64::MIN, which the clamp takes to 0.
        _mm512_min_epi64(_mm512_max_epi64(_mm512_cvttpd_epi64(x), _mm512_setzero_si512()), hi)
    }
    #[inline(always)]
    unsafe fn bits_f(x: __m512i) -> __m512d {
        _mm512_castsi512_pd(x)
    }

    #[inline(always)]
    unsafe fn gather(p: *const f64, idx: __m512i) -> __m512d {
        _mm512_i64gather_pd::<8>(idx, p)
    }
    #[inline(always)]
    unsafe fn gather_masked_u32(m: u8, p: *const u32, idx: __m512i) -> __m512i {
        _mm512_cvtepu32_epi64(_mm512_mask_i64gather_epi32::<4>(_mm256_setzero_si256(), m, idx, p.cast()))
    }
    #[inline(always)]
    unsafe fn gather_f32(p: *const f32, idx: __m512i) -> __m512d {
        _mm512_cvtps_pd(_mm512_i64gather_ps::<4>(idx, p))
    }
    #[inline(always)]
    unsafe fn gather_u8_pair(p: *const u8, len: usize, idx: __m512i) -> (__m512d, __m512d) {
        // One 32-bit gather reads both (the first in the low byte). Its address is moved back
        // from the last four bytes and the word shifted to match.
        let safe = _mm512_min_epi64(idx, _mm512_set1_epi64(len as i64 - 4));
        let w = _mm512_i64gather_epi32::<1>(safe, p.cast());
        let shift = _mm512_cvtepi64_epi32(_mm512_slli_epi64::<3>(_mm512_sub_epi64(idx, safe)));
        let w = _mm256_srlv_epi32(w, shift);
        let byte = _mm256_set1_epi32(0xff);
        (
            _mm512_cvtepi32_pd(_mm256_and_si256(w, byte)),
            _mm512_cvtepi32_pd(_mm256_and_si256(_mm256_srli_epi32::<8>(w), byte)),
        )
    }
    #[inline(always)]
    unsafe fn gather_16_pair(p: *const u16, idx: __m512i, signed: bool) -> (__m512d, __m512d) {
        // One 32-bit gather reads both (little-endian: the first in the low half).
        let w = _mm512_i64gather_epi32::<2>(idx, p.cast());
        let (lo, hi) = if signed {
            (_mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(w)), _mm256_srai_epi32::<16>(w))
        } else {
            (_mm256_and_si256(w, _mm256_set1_epi32(0xffff)), _mm256_srli_epi32::<16>(w))
        };
        (_mm512_cvtepi32_pd(lo), _mm512_cvtepi32_pd(hi))
    }
    #[inline(always)]
    unsafe fn table16(t: &[f64; 16], i: __m512i) -> __m512d {
        let (lo, hi) = (_mm512_loadu_pd(t.as_ptr()), _mm512_loadu_pd(t.as_ptr().add(8)));
        _mm512_permutex2var_pd(lo, i, hi)
    }

    #[inline(always)]
    unsafe fn compress(m: u8) -> __m512i {
        _mm512_maskz_compress_epi64(m, _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0))
    }
    #[inline(always)]
    unsafe fn store_picked(p: *mut f64, k: __m512i, x: __m512d) {
        _mm512_storeu_pd(p, _mm512_permutexvar_pd(k, x))
    }
    #[inline(always)]
    unsafe fn store_picked_i(p: *mut i64, k: __m512i, x: __m512i) {
        _mm512_storeu_epi64(p, _mm512_permutexvar_epi64(k, x))
    }
    #[inline(always)]
    unsafe fn store_picked_u32(p: *mut u32, k: __m512i, x: __m512i) {
        _mm256_storeu_si256(p.cast(), _mm512_cvtepi64_epi32(_mm512_permutexvar_epi64(k, x)))
    }
}
