//! The x86-64 lane types (`avx512`, `avx2`) and the entry points that instantiate the front
//! and back ends for each inside a function enabling its features (so the generic kernels and
//! the lane type's intrinsics compile, inlined, for that set).

mod avx2;
mod avx512;

use super::lanes::op;
use super::{back_end, front_end, Lane, Path, Pieces, Queue, TfLanes, TileRays, VectorSplit};
use crate::integrate::SplitRay;
use std::arch::x86_64::*;

// The predicates [`op`] names are the x86 immediates (AVX2's `vcmppd` takes the same).
const _: () = assert!(
    op::EQ == _CMP_EQ_OQ
        && op::LT == _CMP_LT_OQ
        && op::LE == _CMP_LE_OQ
        && op::NEQ == _CMP_NEQ_UQ
        && op::NLT == _CMP_NLT_UQ
        && op::NLE == _CMP_NLE_UQ
        && op::GE == _CMP_GE_OQ
        && op::GT == _CMP_GT_OQ
);

/// The best lane path this processor runs.
pub(super) fn detect() -> Path {
    if is_x86_feature_detected!("avx512f") && is_x86_feature_detected!("avx512dq") && is_x86_feature_detected!("avx2") {
        Path::Avx512
    } else if is_x86_feature_detected!("avx2") {
        Path::Avx2
    } else {
        Path::Scalar
    }
}

/// One set's entry points: each kernel instantiated for the lane type `$s` under
/// `$features`; `$sets` sets of eight lanes in the back end.
macro_rules! entries {
    ($name:ident, $s:ty, $features:literal, $sets:expr) => {
        mod $name {
            use super::*;

            /// # Safety
            /// The processor must have the set's features; see `front_end::walk_rays`.
            #[target_feature(enable = $features)]
            pub(super) unsafe fn walk_rays(
                origin: [f64; 3],
                spacing: [f64; 3],
                dims: [usize; 3],
                rays: &[([f64; 3], [f64; 3])],
                tr: &mut TileRays,
            ) {
                front_end::walk_rays::<$s>(origin, spacing, dims, rays, tr)
            }

            /// # Safety
            /// The processor must have the set's features; see `front_end::start_lanes`.
            #[target_feature(enable = $features)]
            pub(super) unsafe fn start_lanes(
                rays: &TileRays,
                dims: [usize; 3],
                strides: [usize; 3],
                out: &mut Vec<Lane>,
            ) {
                front_end::start_lanes::<$s>(rays, dims, strides, out)
            }

            /// # Safety
            /// The processor must have the set's features; see `front_end::front_end` (the walk in
            /// lanes, `v.walk_in_lanes`) and `front_end::front_end_rays`.
            #[target_feature(enable = $features)]
            pub(super) unsafe fn front_end(
                v: &VectorSplit<'_>,
                rays: &TileRays,
                jobs: &[u32],
                saved: &mut [Lane],
                q: &mut Queue,
                pieces: &mut Pieces,
                resumed: &mut Vec<u32>,
                round: i64,
            ) {
                if v.walk_in_lanes {
                    front_end::front_end::<$s>(v, rays, jobs, saved, q, pieces, resumed, round)
                } else {
                    front_end::front_end_rays::<$s>(v, rays, jobs, saved, q, pieces, resumed, round)
                }
            }

            /// # Safety
            /// The processor must have the set's features; see `back_end::back_end`.
            #[target_feature(enable = $features)]
            pub(super) unsafe fn back_end(
                v: &VectorSplit<'_>,
                tl: &TfLanes,
                pieces: &Pieces,
                order: &[u32],
                groups: &[(u32, u32, u32)],
                integ: &mut [SplitRay<'_, f64>],
            ) {
                back_end::back_end::<$s, { $sets }>(v, tl, pieces, order, groups, integ)
            }
        }
    };
}

// Two sets of eight lanes in the back end made the narrow-peak render 5–7 % faster than one
// on AVX-512 (one thread; three or four were no faster than two).
entries!(on_avx512, avx512::Avx512, "avx2,avx512f,avx512dq", 2);
entries!(on_avx2, avx2::Avx2, "avx2", 1);

/// Calls `$f` of the entry points of `$path` (not `Scalar`).
macro_rules! dispatch {
    ($path:expr, $f:ident($($arg:expr),*)) => {
        match $path {
            Path::Avx512 => on_avx512::$f($($arg),*),
            Path::Avx2 => on_avx2::$f($($arg),*),
            Path::Scalar | Path::Neon => unreachable!("no lanes for {} here", $path),
        }
    };
}

/// `front_end::walk_rays` on `path`.
///
/// # Safety
/// The processor must run `path` (`path <= detect()`).
pub(super) unsafe fn walk_rays(
    path: Path,
    origin: [f64; 3],
    spacing: [f64; 3],
    dims: [usize; 3],
    rays: &[([f64; 3], [f64; 3])],
    tr: &mut TileRays,
) {
    dispatch!(path, walk_rays(origin, spacing, dims, rays, tr))
}

/// `front_end::start_lanes` on `path`.
///
/// # Safety
/// As [`walk_rays`].
pub(super) unsafe fn start_lanes(
    path: Path,
    rays: &TileRays,
    dims: [usize; 3],
    strides: [usize; 3],
    out: &mut Vec<Lane>,
) {
    dispatch!(path, start_lanes(rays, dims, strides, out))
}

/// `front_end::front_end` on `path`.
///
/// # Safety
/// As [`walk_rays`].
pub(super) unsafe fn front_end(
    path: Path,
    v: &VectorSplit<'_>,
    rays: &TileRays,
    jobs: &[u32],
    saved: &mut [Lane],
    q: &mut Queue,
    pieces: &mut Pieces,
    resumed: &mut Vec<u32>,
    round: i64,
) {
    dispatch!(path, front_end(v, rays, jobs, saved, q, pieces, resumed, round))
}

/// `back_end::back_end` on `path`.
///
/// # Safety
/// As [`walk_rays`].
pub(super) unsafe fn back_end(
    path: Path,
    v: &VectorSplit<'_>,
    tl: &TfLanes,
    pieces: &Pieces,
    order: &[u32],
    groups: &[(u32, u32, u32)],
    integ: &mut [SplitRay<'_, f64>],
) {
    dispatch!(path, back_end(v, tl, pieces, order, groups, integ))
}
