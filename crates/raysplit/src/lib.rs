//! raysplit: direct volume rendering with controlled precision by analytic ray splitting
//! (Weiss & Westermann, EuroVis 2021), with constant stepping and an f64 reference beside it.
//!
//! The life of one ray: [`render()`] turns a pixel into a world ray ([`Camera::ray`]), maps it to
//! grid space, walks its cells ([`traversal::CellWalk`]), builds each cell's value cubic
//! ([`integrate::cell_cubic`]), splits it at TF control points ([`integrate::split_cell`]) and
//! integrates each segment ([`integrate::segment`]), compositing front to back.

pub mod accel;
pub mod camera;
pub mod error;
pub mod integrate;
pub mod modes;
pub mod poly;
pub mod real;
pub mod render;
pub mod tf;
pub mod traversal;
pub mod volume;

pub use camera::{Camera, Projection};
pub use error::{Error, Result};
pub use integrate::{Emission, Quadrature};
pub use modes::Shading;
pub use real::Real;
pub use render::{
    grid_ray, integrate_rays, render, Image, Method, Precision, RenderControl, RenderOptions, REFERENCE_TOLERANCE,
};
pub use tf::TransferFunction;
pub use volume::{marschner_lobb, marschner_lobb_value, DType, Volume, VolumeData, VoxelBuffer};
