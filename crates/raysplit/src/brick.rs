//! Bricks: the part of every ray inside one axis-aligned brick of a volume, integrated as the
//! whole volume's render integrates it, for volumes no process holds whole (DESIGN §11).
//!
//! A brick holds the vertices of a box of the whole volume's cells (its ghost layer is the
//! vertex layer it shares with the next brick), so inside each cell the data, and so the split
//! points, are the whole volume's. Each ray is set up for the whole volume (its entry point,
//! its length in the box, which sets its quadrature share), its cell walk moved to where it
//! enters the brick ([`CellWalk::into_brick`]), and its integral continued from the state the
//! bricks in front left ([`RayState`]). Bricks integrated front to back along each ray, each
//! continuing the last one's state, so reproduce the whole volume's image bit for bit: the
//! same cells, the same crossing times, the same accumulation, and early termination
//! carried across bricks.

use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use crate::accel::EmptySpace;
use crate::camera::Camera;
use crate::error::{invalid, Error, Result};
use crate::grid::{Grid, Voxel};
pub use crate::integrate::RayState;
use crate::integrate::{cells_along, unmasked_empty_cells, Ray, RayParams, SplitRay};
use crate::real::Real;
use crate::render::{grid_ray, tf_masks, with_pool, Method, Precision, RenderControl, RenderOptions};
use crate::tf::{TfTable, TransferFunction};
use crate::traversal::CellWalk;
use crate::volume::{Volume, VolumeData};

/// Where a brick lies in the whole volume.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BrickPlace {
    /// The whole volume's index (x, y, z) of the brick's first vertex.
    pub offset: [usize; 3],
    /// The whole volume's vertices per axis (x, y, z).
    pub dims: [usize; 3],
    /// The world position of the whole volume's vertex 0.
    pub origin: [f64; 3],
    /// World distance between vertices (the brick's own spacing too).
    pub spacing: [f64; 3],
}

impl BrickPlace {
    fn check(&self, brick: &Volume) -> Result<()> {
        let bd = brick.dims();
        for a in 0..3 {
            if self.dims[a] < 2 {
                return Err(invalid("dims", format!("{:?}: a volume needs at least 2 vertices per axis", self.dims)));
            }
            if self.offset[a] + bd[a] > self.dims[a] {
                return Err(invalid(
                    "offset",
                    format!(
                        "{:?}: a brick of {bd:?} vertices there reaches past the volume's {:?}",
                        self.offset, self.dims
                    ),
                ));
            }
            if !(self.origin[a].is_finite()) {
                return Err(invalid("origin", format!("{:?}: must be finite", self.origin)));
            }
            if !(self.spacing[a].is_finite() && self.spacing[a] > 0.0) {
                return Err(invalid("spacing", format!("{:?}: must be finite and > 0", self.spacing)));
            }
        }
        if brick.spacing() != self.spacing {
            return Err(invalid(
                "spacing",
                format!("{:?}: the brick's spacing is {:?}; it must be the volume's", self.spacing, brick.spacing()),
            ));
        }
        Ok(())
    }
}

/// Continues the rays of `cam`'s `pixels` (index `y·width + x`) through `brick`, placed in the
/// whole volume by `place`, from their `states` (one per pixel, [`RayState::default`] before
/// the first brick), which it updates. Rays that miss the brick keep their state. Bricks taken
/// front to back along every ray (any order in which each brick comes after every brick in
/// front of it) leave the states whose [`RayState::rgba`] is what [`crate::render()`] gives for
/// the whole volume on its scalar path, bit for bit. Methods `split` and `reference`, unshaded.
#[allow(clippy::too_many_arguments)]
pub fn integrate_brick(
    brick: &Volume,
    place: &BrickPlace,
    tf: &TransferFunction,
    cam: &Camera,
    pixels: &[usize],
    states: &mut [RayState],
    opts: &RenderOptions,
    ctrl: &RenderControl<'_>,
) -> Result<()> {
    opts.validate()?;
    if !matches!(opts.method, Method::Split | Method::Reference) || opts.shading.is_some() {
        return Err(invalid(
            "method",
            format!("{}: a brick integrates the unshaded split or reference integral", opts.method),
        ));
    }
    place.check(brick)?;
    if pixels.len() != states.len() {
        return Err(invalid("states", format!("{} states for {} pixels", states.len(), pixels.len())));
    }
    let n_px = cam.width() * cam.height();
    if let Some((i, &p)) = pixels.iter().enumerate().find(|(_, &p)| p >= n_px) {
        return Err(invalid("pixels", format!("entry {i} is {p}: the camera has {n_px} pixels")));
    }
    for (i, s) in states.iter().enumerate() {
        let ok = s.rgb.iter().chain([&s.a, &s.trans, &s.crossings]).all(|x| x.is_finite())
            && (0.0..=1.0).contains(&s.trans)
            && s.crossings >= 0.0;
        if !ok {
            return Err(invalid("states", format!("row {i} is {s:?}: not a ray's state")));
        }
    }
    let f64_path = opts.method == Method::Reference || opts.precision == Precision::F64;
    macro_rules! go {
        ($buf:expr) => {
            if f64_path {
                run::<f64, _>(brick, $buf.voxels(), place, tf, cam, pixels, states, opts, ctrl)
            } else {
                run::<f32, _>(brick, $buf.voxels(), place, tf, cam, pixels, states, opts, ctrl)
            }
        };
    }
    with_pool(opts.threads, || match brick.data() {
        VolumeData::U8(b) => go!(b),
        VolumeData::U16(b) => go!(b),
        VolumeData::I16(b) => go!(b),
        VolumeData::F32(b) => go!(b),
        VolumeData::F64(b) => go!(b),
    })?
}

#[allow(clippy::too_many_arguments)]
fn run<T: Real, S: Voxel>(
    brick: &Volume,
    data: &[S],
    place: &BrickPlace,
    tf: &TransferFunction,
    cam: &Camera,
    pixels: &[usize],
    states: &mut [RayState],
    opts: &RenderOptions,
    ctrl: &RenderControl<'_>,
) -> Result<()> {
    let bd = brick.dims();
    let grid = Grid { data, dims: bd, nan: brick.nan_count() > 0 };
    let table: TfTable<T> = tf.table();
    let params: RayParams<T> = opts.params(brick.min_spacing());
    // The brick's cells in the whole volume's indices.
    let lo = place.offset;
    let hi: [usize; 3] = std::array::from_fn(|a| place.offset[a] + bd[a] - 2);
    // Empty-space skipping as the whole render's (exact: skipped cells add nothing), with the
    // brick's own blocks and cell mask.
    let cells_total: usize = bd.iter().map(|n| n - 1).product();
    let pays = pixels.len().saturating_mul(*bd.iter().max().unwrap_or(&2)) >= 4 * cells_total;
    let masks = opts.skip_empty.then(|| tf_masks(brick, &grid, &table, pays));
    let empty = masks.as_ref().map(|(blocks, mask, _)| EmptySpace {
        bdims: brick.macro_grid().bdims,
        empty: blocks,
        cells: mask.as_deref(),
    });
    let one = |px: usize, state: &mut RayState| {
        let w = cam.width();
        let (o_w, d_w) = cam.ray(px % w, px / w);
        // The whole volume's ray, as `render` sets it up.
        let (o, d, dw) = grid_ray(place.origin, place.spacing, place.dims, o_w, d_w);
        let Some(ray) = Ray::clip(o.map(T::c), d.map(T::c), dw.map(T::c), place.dims) else { return };
        let walk = CellWalk::new(ray.o, ray.d, place.dims, ray.t_enter, ray.t_exit);
        let Some(walk) = walk.into_brick(lo, hi) else { return };
        let mut sr = SplitRay::resume(&table, &params, ray.t_exit - ray.t_enter, state);
        if sr.done {
            return;
        }
        let pieces =
            cells_along(&grid, empty, walk, ray.d, |a, b| table.empty_on(a, b)).map(|c| (c.cubic, c.len, c.lo, c.hi));
        sr.feed(&table, &params, pieces);
        *state = sr.state();
    };
    const CHUNK: usize = 256;
    let done = AtomicUsize::new(0);
    let unmasked = std::sync::atomic::AtomicU64::new(0);
    let total = pixels.len();
    let result = pixels.par_chunks(CHUNK).zip(states.par_chunks_mut(CHUNK)).try_for_each(|(px, st)| {
        if ctrl.cancel.is_some_and(|c| c.load(Ordering::Relaxed)) {
            return Err(Error::Cancelled);
        }
        let before = unmasked_empty_cells();
        for (&p, s) in px.iter().zip(st.iter_mut()) {
            one(p, s);
        }
        unmasked.fetch_add(unmasked_empty_cells() - before, Ordering::Relaxed);
        let n = done.fetch_add(px.len(), Ordering::Relaxed) + px.len();
        if let Some(p) = ctrl.progress {
            p(n, total);
        }
        Ok(())
    });
    if let Some((_, None, key)) = masks {
        brick.owe_cell_mask(key, unmasked.into_inner());
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Projection;
    use crate::render::render;

    /// Bricks of `size` cells front to back (by the number of brick slabs between each and the
    /// eye's, which grows along every ray), each continuing the states the last left.
    fn bricked(vol: &Volume, tf: &TransferFunction, cam: &Camera, size: [usize; 3], opts: &RenderOptions) -> Vec<f32> {
        let dims = vol.dims();
        let cuts: Vec<Vec<usize>> =
            (0..3).map(|a| (0..dims[a] - 1).step_by(size[a]).chain([dims[a] - 1]).collect()).collect();
        let (lo_w, _) = vol.bounds();
        let slab = |a: usize, x: f64| {
            cuts[a][1..cuts[a].len() - 1].iter().filter(|&&c| lo_w[a] + c as f64 * vol.spacing()[a] <= x).count()
                as isize
        };
        let mut bricks = vec![];
        for k in 0..cuts[2].len() - 1 {
            for j in 0..cuts[1].len() - 1 {
                for i in 0..cuts[0].len() - 1 {
                    bricks.push([i, j, k]);
                }
            }
        }
        let key = |b: &[usize; 3]| -> isize {
            match cam.projection() {
                Projection::Orthographic { .. } => (0..3)
                    .map(|a| {
                        let d = cam.target()[a] - cam.eye()[a];
                        (d.signum() as isize) * (d != 0.0) as isize * b[a] as isize
                    })
                    .sum(),
                Projection::Perspective { .. } => (0..3)
                    .map(|a| {
                        let e = cam.eye()[a];
                        let (l, h) = (lo_w[a], lo_w[a] + (dims[a] - 1) as f64 * vol.spacing()[a]);
                        let s = if e < l {
                            -1
                        } else if e > h {
                            cuts[a].len() as isize - 1
                        } else {
                            slab(a, e)
                        };
                        (b[a] as isize - s).abs()
                    })
                    .sum(),
            }
        };
        bricks.sort_by_key(key);
        let n = cam.width() * cam.height();
        let pixels: Vec<usize> = (0..n).collect();
        let mut states = vec![RayState::default(); n];
        for b in &bricks {
            let lo: [usize; 3] = std::array::from_fn(|a| cuts[a][b[a]]);
            let hi: [usize; 3] = std::array::from_fn(|a| cuts[a][b[a] + 1]);
            let part = vol.cropped(lo, hi).unwrap();
            let place = BrickPlace { offset: lo, dims, origin: vol.origin(), spacing: vol.spacing() };
            integrate_brick(&part, &place, tf, cam, &pixels, &mut states, opts, &RenderControl::default()).unwrap();
        }
        #[allow(clippy::cast_possible_truncation)]
        states.iter().flat_map(|s| s.rgba().map(|x| x as f32)).collect()
    }

    #[test]
    fn bricks_front_to_back_give_the_whole_volumes_image_bit_for_bit() {
        // Narrow peaks (so split points and early termination matter), bricks of uneven size and
        // one cell thin, cameras outside, orthographic, and inside the volume, looking along
        // an axis (rays in brick faces) and obliquely; f32 and f64, split and reference.
        let vol = crate::marschner_lobb(29, 6.0, 0.25).unwrap();
        let tf =
            TransferFunction::peaks(&[0.25, 0.55], 0.004, &[200.0, 40.0], &[[1.0, 0.5, 0.2], [0.2, 0.6, 1.0]]).unwrap();
        let b = vol.bounds();
        let c: [f64; 3] = std::array::from_fn(|a| 0.5 * (b.0[a] + b.1[a]));
        let persp = Projection::Perspective { fov_y: 40.0 };
        let cams = [
            Camera::orbit(b, 30.0, 25.0, None, 45.0, 40, 32).unwrap(),
            Camera::orbit(b, 0.0, 0.0, None, 30.0, 33, 33).unwrap(),
            Camera::new(
                [c[0] - 2.0, c[1], c[2]],
                [c[0] + 2.0, c[1], c[2]],
                [0.0, 0.0, 1.0],
                Projection::Orthographic { height: 2.2 },
                31,
                29,
            )
            .unwrap(),
            Camera::new([0.1, -0.3, 0.2], [-1.0, 0.9, -0.7], [0.0, 0.0, 1.0], persp, 36, 30).unwrap(),
        ];
        let mut options = vec![];
        for method in [Method::Split, Method::Reference] {
            for precision in [Precision::F32, Precision::F64] {
                options.push(RenderOptions { method, precision, simd: false, ..RenderOptions::default() });
            }
        }
        options.push(RenderOptions { skip_empty: false, simd: false, ..RenderOptions::default() });
        for (ci, cam) in cams.iter().enumerate() {
            for (oi, opts) in options.iter().enumerate() {
                let whole = render(&vol, &tf, cam, opts, &RenderControl::default()).unwrap();
                assert!(whole.data.iter().any(|&x| x > 0.05), "camera {ci}: empty image");
                for size in [[7, 7, 7], [5, 11, 3], [1, 28, 28], [28, 1, 9], [28, 28, 28]] {
                    let got = bricked(&vol, &tf, cam, size, opts);
                    let diff = got.iter().zip(&whole.data).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
                    assert_eq!(diff, 0, "camera {ci}, options {oi}, bricks {size:?}: {diff} values differ");
                }
            }
        }
    }

    #[test]
    fn bad_places_and_states_are_named() {
        let vol = crate::marschner_lobb(9, 6.0, 0.25).unwrap();
        let tf = TransferFunction::peaks(&[0.5], 0.05, &[10.0], &[[1.0, 1.0, 1.0]]).unwrap();
        let cam = Camera::orbit(vol.bounds(), 30.0, 25.0, None, 45.0, 4, 4).unwrap();
        let part = vol.cropped([0, 0, 0], [4, 4, 4]).unwrap();
        let ok = BrickPlace { offset: [0; 3], dims: vol.dims(), origin: vol.origin(), spacing: vol.spacing() };
        let (opts, ctrl) = (RenderOptions::default(), RenderControl::default());
        let run = |place: &BrickPlace, px: &[usize], st: &mut [RayState], opts: &RenderOptions| {
            integrate_brick(&part, place, &tf, &cam, px, st, opts, &ctrl).unwrap_err().to_string()
        };
        let mut st = vec![RayState::default(); 2];
        let far = BrickPlace { offset: [5, 0, 0], ..ok };
        assert!(run(&far, &[0, 1], &mut st, &opts).contains("offset"));
        assert!(run(&ok, &[0, 16], &mut st, &opts).contains("pixels"));
        assert!(run(&ok, &[0], &mut st, &opts).contains("states"));
        st[1].trans = f64::NAN;
        assert!(run(&ok, &[0, 1], &mut st, &opts).contains("row 1"));
        st[1].trans = 1.0;
        let stepping = RenderOptions { method: Method::Stepping, ..RenderOptions::default() };
        assert!(run(&ok, &[0, 1], &mut st, &stepping).contains("method"));
        let other = BrickPlace { spacing: [2.0, 1.0, 1.0], ..ok };
        assert!(run(&other, &[0, 1], &mut st, &opts).contains("spacing"));
    }
}
