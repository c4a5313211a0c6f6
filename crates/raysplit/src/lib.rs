//! raysplit: direct volume rendering with controlled precision by analytic ray splitting
//! (Weiss & Westermann, EuroVis 2021), with constant stepping and an f64 reference beside it.
//!
//! The life of one ray: [`render()`] turns a pixel into a world ray ([`Camera::ray`]), maps it to
//! grid space, walks its cells ([`traversal::CellWalk`]), builds each cell's value cubic
//! ([`integrate::cell_cubic`]), splits it at TF control points ([`integrate::split_cell`]) and
//! integrates each segment ([`integrate::segment`]), compositing front to back.

pub mod accel;
pub mod adjoint;
mod auto_tf;
pub use auto_tf::AUTO_BINS;
pub mod brick;
pub mod camera;
pub mod colormap;
pub mod error;
pub mod grid;
pub mod integrate;
pub mod modes;
pub mod options;
pub mod poly;
pub mod real;
pub mod render;
pub mod tf;
pub mod traversal;
mod vector;
pub mod volume;

pub use adjoint::{integrate_rays_vjp, integrate_rays_vjp_wrt, render_vjp, render_vjp_wrt, Gradients, Wrt};
pub use camera::{Camera, Projection};
pub use colormap::Colormap;
pub use error::{Error, Result};
pub use grid::DType;
pub use integrate::{Emission, Quadrature};
pub use modes::Shading;
pub use options::{Backend, Overrides};
pub use real::Real;
pub use render::{
    grid_ray, integrate_rays, render, Image, Method, Precision, RenderControl, RenderOptions, REFERENCE_TOLERANCE,
};
pub use tf::TransferFunction;
pub use volume::{marschner_lobb, marschner_lobb_value, Volume, VolumeData, VoxelBuffer};

/// Checks this processor against the instruction set the build was compiled for (x86-64-v2 on
/// x86-64, set in `.cargo/config.toml`): an error naming what is missing, where running on would
/// stop at an illegal instruction. The CLI and the Python module call it first.
pub fn cpu_check() -> std::result::Result<(), String> {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse4.2"))]
    {
        let missing: Vec<&str> = [
            ("sse3", std::arch::is_x86_feature_detected!("sse3")),
            ("ssse3", std::arch::is_x86_feature_detected!("ssse3")),
            ("sse4.1", std::arch::is_x86_feature_detected!("sse4.1")),
            ("sse4.2", std::arch::is_x86_feature_detected!("sse4.2")),
            ("popcnt", std::arch::is_x86_feature_detected!("popcnt")),
        ]
        .into_iter()
        .filter_map(|(name, present)| (!present).then_some(name))
        .collect();
        if !missing.is_empty() {
            return Err(format!(
                "this build of raysplit needs an x86-64-v2 processor; this one lacks {}. Rebuild for \
                 it with RUSTFLAGS=\"-C target-cpu=native\"",
                missing.join(", ")
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn this_processor_runs_this_build() {
        // The build level of `.cargo/config.toml` is in effect (a RUSTFLAGS variable replaces it).
        #[cfg(target_arch = "x86_64")]
        #[allow(clippy::assertions_on_constants)]
        {
            assert!(cfg!(target_feature = "sse4.2"), "built below x86-64-v2: is RUSTFLAGS set?");
        }
        assert_eq!(super::cpu_check(), Ok(()));
    }
}
