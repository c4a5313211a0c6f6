//! The lane type the kernels are written over: eight f64 lanes, eight i64 lanes and their
//! masks (bit `l` of a `u8` is lane `l`), one implementation per instruction set
//! (`x86::avx512`, `x86::avx2`). Each operation is one IEEE operation per lane, the one its
//! name says (no fused multiply–add), so a kernel's lanes compute what the scalar code does
//! whichever set runs it.
//!
//! Every method is `#[inline(always)]` and has no target features of its own: the kernels
//! are generic `#[inline(always)]` functions instantiated inside the entry points
//! (`x86/mod.rs`), which enable the set's features, so the intrinsics inline there.
//!
//! # Safety
//! Every method needs the processor to have the implementing set's features; the memory
//! operations' own conditions are given with each.

/// Comparison predicates for [`Lanes::cmp`] (the `_CMP_*_OQ`/`_UQ` immediates).
pub(super) mod op {
    pub(crate) const EQ: i32 = 0x00; // _CMP_EQ_OQ
    pub(crate) const LT: i32 = 0x11; // _CMP_LT_OQ
    pub(crate) const LE: i32 = 0x12; // _CMP_LE_OQ
    pub(crate) const NEQ: i32 = 0x04; // _CMP_NEQ_UQ
    pub(crate) const NLT: i32 = 0x15; // _CMP_NLT_UQ
    pub(crate) const NLE: i32 = 0x16; // _CMP_NLE_UQ
    pub(crate) const GE: i32 = 0x1d; // _CMP_GE_OQ
    pub(crate) const GT: i32 = 0x1e; // _CMP_GT_OQ
}

/// Eight lanes of f64 and of i64 on one instruction set.
#[allow(clippy::missing_safety_doc)]
pub(super) trait Lanes: Copy {
    /// Eight f64 lanes.
    type F: Copy;
    /// Eight i64 lanes.
    type I: Copy;
    /// Lane indices compressed by a mask ([`Lanes::compress`]).
    type Pick: Copy;
    /// A lane mask as the set holds it (AVX-512: a mask register; AVX2: a vector whose lanes'
    /// sign bits are the mask), for the walk's step, whose masks go from compares to blends
    /// without passing through the bits of a `u8`.
    type K: Copy;

    // f64 lanes.
    unsafe fn splat(x: f64) -> Self::F;
    /// Eight values from `p`.
    unsafe fn load(p: *const f64) -> Self::F;
    /// The lanes of `m` from `p` (the others zero, their memory not read).
    unsafe fn load_masked(m: u8, p: *const f64) -> Self::F;
    unsafe fn store(p: *mut f64, x: Self::F);
    /// The lanes of `m` to `p` (the others' memory not written).
    unsafe fn store_masked(p: *mut f64, m: u8, x: Self::F);
    unsafe fn add(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn sub(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn mul(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn div(a: Self::F, b: Self::F) -> Self::F;
    unsafe fn sqrt(a: Self::F) -> Self::F;
    /// `vminpd`: `a < b ? a : b` (so `b` where either is NaN).
    unsafe fn min(a: Self::F, b: Self::F) -> Self::F;
    /// `vmaxpd`: `a > b ? a : b` (so `b` where either is NaN).
    unsafe fn max(a: Self::F, b: Self::F) -> Self::F;
    /// The sign bit cleared.
    unsafe fn abs(a: Self::F) -> Self::F;
    /// The sign bit flipped.
    unsafe fn neg(a: Self::F) -> Self::F;
    unsafe fn floor(a: Self::F) -> Self::F;
    unsafe fn ceil(a: Self::F) -> Self::F;
    /// To the nearest integer, ties to even.
    unsafe fn round(a: Self::F) -> Self::F;
    /// `a OP b` per lane ([`op`]).
    unsafe fn cmp<const OP: i32>(a: Self::F, b: Self::F) -> u8;
    /// `b` in the lanes of `m`, `a` elsewhere.
    unsafe fn select(a: Self::F, m: u8, b: Self::F) -> Self::F;
    /// `a` in the lanes of `m`, +0 elsewhere.
    unsafe fn keep(m: u8, a: Self::F) -> Self::F;

    // Masks as the set holds them.
    unsafe fn k_of(m: u8) -> Self::K;
    unsafe fn k_bits(k: Self::K) -> u8;
    unsafe fn k_and(a: Self::K, b: Self::K) -> Self::K;
    unsafe fn k_or(a: Self::K, b: Self::K) -> Self::K;
    /// `a & !b`.
    unsafe fn k_andnot(a: Self::K, b: Self::K) -> Self::K;
    /// As [`Lanes::cmp`].
    unsafe fn cmp_k<const OP: i32>(a: Self::F, b: Self::F) -> Self::K;
    unsafe fn eq_k(a: Self::I, b: Self::I) -> Self::K;
    /// `a > b`, unsigned.
    unsafe fn gt_uk(a: Self::I, b: Self::I) -> Self::K;
    /// `a > b`, signed.
    unsafe fn gt_k(a: Self::I, b: Self::I) -> Self::K;
    /// `a & b == 0`.
    unsafe fn testn_k(a: Self::I, b: Self::I) -> Self::K;
    /// As [`Lanes::select`].
    unsafe fn select_k(a: Self::F, k: Self::K, b: Self::F) -> Self::F;
    unsafe fn select_ik(a: Self::I, k: Self::K, b: Self::I) -> Self::I;
    /// The i64 elements at `idx` in the lanes of `k`, zero elsewhere (their indices not read).
    unsafe fn gather_masked_ik(k: Self::K, p: *const i64, idx: Self::I) -> Self::I;

    // i64 lanes.
    unsafe fn splat_i(x: i64) -> Self::I;
    unsafe fn load_i(p: *const i64) -> Self::I;
    /// As [`Lanes::load_masked`].
    unsafe fn load_masked_i(m: u8, p: *const i64) -> Self::I;
    unsafe fn store_i(p: *mut i64, x: Self::I);
    unsafe fn add_i(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn sub_i(a: Self::I, b: Self::I) -> Self::I;
    /// The low 64 bits of the product.
    unsafe fn mul_i(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn and_i(a: Self::I, b: Self::I) -> Self::I;
    /// Logical shifts by `n` (< 64), and by each lane's count.
    unsafe fn shr_i(a: Self::I, n: i32) -> Self::I;
    unsafe fn shl_i(a: Self::I, n: i32) -> Self::I;
    unsafe fn shrv_i(a: Self::I, n: Self::I) -> Self::I;
    unsafe fn min_i(a: Self::I, b: Self::I) -> Self::I;
    unsafe fn max_i(a: Self::I, b: Self::I) -> Self::I;
    /// `a > b`, signed.
    unsafe fn gt_i(a: Self::I, b: Self::I) -> u8;
    unsafe fn select_i(a: Self::I, m: u8, b: Self::I) -> Self::I;
    unsafe fn keep_i(m: u8, a: Self::I) -> Self::I;

    // Conversions.
    /// Exactly, for |x| < 2⁵¹ (indices).
    unsafe fn to_f(x: Self::I) -> Self::F;
    /// `x` integral with |x| < 2⁵¹, exactly.
    unsafe fn to_i(x: Self::F) -> Self::I;
    /// `x` truncated to an integer and clamped to `[0, hi]` (`hi` ≥ 0), 0 where it is NaN or
    /// outside the i64 range (as `to_isize().unwrap_or(0).clamp(0, hi)`).
    unsafe fn to_index(x: Self::F, hi: Self::I) -> Self::I;
    /// The bits of `x` as f64 lanes.
    unsafe fn bits_f(x: Self::I) -> Self::F;

    // Gathers (`idx` in elements; every index must lie within the slice behind the pointer,
    // where the lane is in the mask when there is one).
    unsafe fn gather(p: *const f64, idx: Self::I) -> Self::F;
    /// u32 elements, zero-extended; zero outside `m`.
    unsafe fn gather_masked_u32(m: u8, p: *const u32, idx: Self::I) -> Self::I;
    /// f32 elements, converted.
    unsafe fn gather_f32(p: *const f32, idx: Self::I) -> Self::F;
    /// The bytes at `idx` and `idx + 1` of `p[..len]` (`len` ≥ 4, `idx + 1 < len`), as f64;
    /// nothing past `p[len - 1]` is read.
    unsafe fn gather_u8_pair(p: *const u8, len: usize, idx: Self::I) -> (Self::F, Self::F);
    /// The 16-bit values at `idx` and `idx + 1` (both in the slice), as f64, signed or not.
    unsafe fn gather_16_pair(p: *const u16, idx: Self::I, signed: bool) -> (Self::F, Self::F);
    /// `t[i mod 16]` per lane.
    unsafe fn table16(t: &[f64; 16], i: Self::I) -> Self::F;

    // Stream compaction.
    /// The indices of the lanes of `m`, in order.
    unsafe fn compress(m: u8) -> Self::Pick;
    /// The lanes `k` picked stored to `p` in that order; writes eight values from `p`.
    unsafe fn store_picked(p: *mut f64, k: Self::Pick, x: Self::F);
    /// As [`Lanes::store_picked`].
    unsafe fn store_picked_i(p: *mut i64, k: Self::Pick, x: Self::I);
    /// As [`Lanes::store_picked`], each lane's low 32 bits.
    unsafe fn store_picked_u32(p: *mut u32, k: Self::Pick, x: Self::I);
}
