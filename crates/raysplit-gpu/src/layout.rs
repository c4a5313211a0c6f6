//! `#[repr(C)]` twins of the WGSL structs, byte for byte. Sizes are asserted at compile time
//! here and checked member by member against naga's layout of the shader in the tests.

use bytemuck::{Pod, Zeroable};
use raysplit::tf::Interval;

/// `debug_ray` when no ray records its segments.
pub const NO_RAY: u32 = u32::MAX;

/// WGSL `Params` (uniform).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct Params {
    /// Vertices per axis; `[3]`: TF control points N.
    pub dims: [u32; 4],
    /// Macro blocks per axis; `[3]`: cells per block edge.
    pub bdims: [u32; 4],
    /// End of the tile (ray index).
    pub n_rays: u32,
    /// Start of the tile.
    pub ray_offset: u32,
    /// 0: composite Simpson, 1: adaptive.
    pub quadrature: u32,
    /// Simpson sub-intervals (even).
    pub simpson_n: u32,
    /// Adaptive bisection depth limit.
    pub max_depth: u32,
    /// 1: skip empty macro blocks.
    pub skip_empty: u32,
    /// Ray recording its segments, or [`NO_RAY`].
    pub debug_ray: u32,
    /// Segment records the buffer holds.
    pub max_records: u32,
    /// Quadrature share of the tolerance.
    pub quad_tol: f32,
    /// Early termination threshold (transmittance).
    pub ert: f32,
    /// Step (world length), stepping only.
    pub step: f32,
    /// Cells (split) or samples (stepping) one pass may take a ray further.
    pub pass_budget: u32,
    /// 1 on a tile's first pass: every ray starts afresh.
    pub first_pass: u32,
    /// Padding to the struct's 16-byte alignment.
    pub _pad: [u32; 3],
}

/// WGSL `RayState`: what a ray carries from one pass to the next (read back by nobody but the
/// kernel; the host only sizes the buffer).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct RayState {
    /// Premultiplied RGB and alpha so far.
    pub s0: [f32; 4],
    /// Transmittance, walk time, next sample (bits), done (bits).
    pub s1: [f32; 4],
    /// The walk's cell; `[3]`: segment records so far.
    pub cell: [i32; 4],
}

/// WGSL `Interval` (storage array element).
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
pub struct GpuInterval {
    /// (d0, σ0, dσ/dv, max σ).
    pub a: [f32; 4],
    /// Colour at d0; `[3]`: control points below this interval's upper end with σ > 0.
    pub c0: [f32; 4],
    /// Colour slope; `[3]` unused.
    pub cs: [f32; 4],
}

impl GpuInterval {
    /// From the CPU's f32 interval and the count of positive-σ points below it.
    pub fn new(iv: &Interval<f32>, positive_below: u32) -> Self {
        let c = iv.color0;
        let s = iv.color_slope;
        #[allow(clippy::cast_precision_loss)]
        GpuInterval {
            a: [iv.d0, iv.sigma0, iv.sigma_slope, iv.sigma_max],
            c0: [c[0], c[1], c[2], positive_below as f32],
            cs: [s[0], s[1], s[2], 0.0],
        }
    }
}

const _: () = assert!(std::mem::size_of::<Params>() == 96);
const _: () = assert!(std::mem::size_of::<RayState>() == 48);
const _: () = assert!(std::mem::size_of::<GpuInterval>() == 48);
