//! What one request may cost. The viewer renders whatever state a page or a client sets, so a
//! state whose render has no useful bound is refused when it is set (HTTP 400 naming the field
//! and the limit), not discovered by a render that never ends. Each limit lies where a tighter
//! value would gain nothing visible or numerical.

use raysplit::{Camera, Method, Quadrature, RenderOptions, Volume};

use crate::ViewError;

/// The largest image side a client may ask for.
pub const MAX_SIDE: usize = 4096;
/// The most pixels of one frame.
pub const MAX_PIXELS: usize = 4096 * 2304;
/// The smallest ε: the `reference` method's own tolerance ([`raysplit::REFERENCE_TOLERANCE`]);
/// below it `split` cannot be more exact than the ground truth it is measured against, and the
/// quadrature's subdivision only grows.
pub const MIN_TOLERANCE: f64 = raysplit::REFERENCE_TOLERANCE;
/// The most samples a stepping method takes along the volume's diagonal (1e5: a step of
/// 0.004 voxel through a 256³ volume, 0.009 through 512³, far below any visible change).
pub const MAX_SAMPLES_PER_RAY: f64 = 1e5;
/// The most Simpson sub-intervals per segment.
pub const MAX_SIMPSON: usize = 1000;
/// The largest pre-integration table side (a 1024² table is 32 MiB; 4096² would be 512 MiB
/// per request).
pub const MAX_TABLE: usize = 1024;
/// The most isovalues.
pub const MAX_ISOVALUES: usize = 64;

fn refuse(field: &str, msg: String) -> ViewError {
    ViewError(format!("{field}: {msg}"))
}

/// Refuses a state whose render the viewer cannot bound: the image size, ε, the stepping
/// methods' sample count along the diagonal, Simpson's sub-intervals, the table size.
pub fn check(vol: &Volume, cam: &Camera, opts: &RenderOptions) -> Result<(), ViewError> {
    let (w, h) = (cam.width(), cam.height());
    if w > MAX_SIDE || h > MAX_SIDE || w * h > MAX_PIXELS {
        return Err(refuse(
            "camera",
            format!("{w}×{h} is too large for the viewer (at most {MAX_SIDE} a side, {MAX_PIXELS} pixels)"),
        ));
    }
    let uses_tolerance = !matches!(opts.method, Method::Reference);
    if uses_tolerance && opts.tolerance < MIN_TOLERANCE {
        return Err(refuse(
            "render.tolerance",
            format!(
                "{:e} is below the viewer's floor {MIN_TOLERANCE:e} (the reference's own tolerance: a smaller ε gains nothing)",
                opts.tolerance
            ),
        ));
    }
    let steps = matches!(opts.method, Method::Stepping | Method::Preintegrated)
        || (opts.method == Method::ScaleInvariant && opts.si_stepping);
    if steps {
        let (lo, hi) = vol.bounds();
        let diag = (0..3).map(|a| (hi[a] - lo[a]).powi(2)).sum::<f64>().sqrt();
        let samples = diag / (opts.step * vol.min_spacing());
        if samples > MAX_SAMPLES_PER_RAY {
            let least = diag / (MAX_SAMPLES_PER_RAY * vol.min_spacing());
            return Err(refuse(
                "render.step",
                format!(
                    "{:e} voxel takes {samples:.3e} samples along this volume's diagonal; the viewer allows at most {MAX_SAMPLES_PER_RAY:e} (a step of at least {least:.3e} voxel)",
                    opts.step
                ),
            ));
        }
    }
    if let Quadrature::Simpson(n) = opts.quadrature {
        if n > MAX_SIMPSON {
            return Err(refuse(
                "render.samples",
                format!("{n} Simpson sub-intervals; the viewer allows at most {MAX_SIMPSON}"),
            ));
        }
    }
    if opts.method == Method::Preintegrated && opts.table_size > MAX_TABLE {
        return Err(refuse("render.table_size", format!("{}; the viewer allows at most {MAX_TABLE}", opts.table_size)));
    }
    if opts.isovalues.len() > MAX_ISOVALUES {
        return Err(refuse(
            "render.isovalues",
            format!("{} isovalues; the viewer allows at most {MAX_ISOVALUES}", opts.isovalues.len()),
        ));
    }
    Ok(())
}
