//! The aarch64 lane type (`neon`) and the entry points that instantiate the front and back
//! ends for it (NEON is part of every aarch64 processor).

mod neon;

use super::{back_end, front_end, Lane, Path, Pieces, Queue, TfLanes, TileRays, VectorSplit};
use crate::integrate::SplitRay;

/// The best lane path this processor runs.
pub(super) fn detect() -> Path {
    if std::arch::is_aarch64_feature_detected!("neon") {
        Path::Neon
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

entries!(on_neon, neon::Neon, "neon", 1);

/// Calls `$f` of the entry points of `$path` (not `Scalar`).
macro_rules! dispatch {
    ($path:expr, $f:ident($($arg:expr),*)) => {
        match $path {
            Path::Neon => on_neon::$f($($arg),*),
            _ => unreachable!("no lanes for {} here", $path),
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
