//! Scalar volumes on a vertex-centred grid (DESIGN §2), stored in their native dtype.

use rayon::prelude::*;
use std::sync::Arc;

use crate::accel::{MacroGrid, MaskCache};
use crate::error::{invalid, Result};
pub use crate::grid::{trilinear, DType, Grid, Voxel};

/// A contiguous buffer of voxels, x fastest. Implemented for `Vec<T>`; other owners
/// (a numpy array, a memory map) implement it to lend their memory without a copy.
pub trait VoxelBuffer<T>: Send + Sync {
    /// The voxels, x fastest then y then z.
    fn voxels(&self) -> &[T];
    /// Moves the owned vector out of the buffer (leaving it empty), if the buffer is one:
    /// lets the sole owner hand the memory over (e.g. to numpy) instead of copying it.
    fn take_vec(&mut self) -> Option<Vec<T>> {
        None
    }
}

impl<T: Send + Sync> VoxelBuffer<T> for Vec<T> {
    fn voxels(&self) -> &[T] {
        self
    }
    fn take_vec(&mut self) -> Option<Vec<T>> {
        Some(std::mem::take(self))
    }
}

/// Voxel storage in one of the native dtypes, shared cheaply.
#[derive(Clone)]
pub enum VolumeData {
    /// `u8` voxels.
    U8(Arc<dyn VoxelBuffer<u8>>),
    /// `u16` voxels.
    U16(Arc<dyn VoxelBuffer<u16>>),
    /// `i16` voxels.
    I16(Arc<dyn VoxelBuffer<i16>>),
    /// `f32` voxels.
    F32(Arc<dyn VoxelBuffer<f32>>),
    /// `f64` voxels.
    F64(Arc<dyn VoxelBuffer<f64>>),
}

macro_rules! from_vec {
    ($t:ty, $v:ident) => {
        impl From<Vec<$t>> for VolumeData {
            fn from(v: Vec<$t>) -> Self {
                VolumeData::$v(Arc::new(v))
            }
        }
    };
}
from_vec!(u8, U8);
from_vec!(u16, U16);
from_vec!(i16, I16);
from_vec!(f32, F32);
from_vec!(f64, F64);

impl VolumeData {
    /// The element type.
    pub fn dtype(&self) -> DType {
        match self {
            VolumeData::U8(_) => DType::U8,
            VolumeData::U16(_) => DType::U16,
            VolumeData::I16(_) => DType::I16,
            VolumeData::F32(_) => DType::F32,
            VolumeData::F64(_) => DType::F64,
        }
    }
    /// Number of voxels.
    pub fn len(&self) -> usize {
        match self {
            VolumeData::U8(b) => b.voxels().len(),
            VolumeData::U16(b) => b.voxels().len(),
            VolumeData::I16(b) => b.voxels().len(),
            VolumeData::F32(b) => b.voxels().len(),
            VolumeData::F64(b) => b.voxels().len(),
        }
    }
    /// True when there are no voxels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// A scalar volume: values at grid vertices, placed in the world by spacing and origin.
#[derive(Clone)]
pub struct Volume {
    data: VolumeData,
    dims: [usize; 3],
    spacing: [f64; 3],
    origin: [f64; 3],
    range: (f64, f64),
    /// Voxels that are NaN (missing data: the cells they touch are transparent).
    nan_count: usize,
    macro_grid: Arc<std::sync::OnceLock<MacroGrid>>,
    /// The last cell mask built, and the work renders without one have done.
    cell_mask: Arc<MaskCache>,
    /// The last cell mask the gradients' backward walk built (its own test: `adjoint::Leap`).
    backward_mask: Arc<MaskCache>,
}

impl std::fmt::Debug for Volume {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Volume")
            .field("dtype", &self.data.dtype())
            .field("dims", &self.dims)
            .field("spacing", &self.spacing)
            .field("origin", &self.origin)
            .field("range", &self.range)
            .field("nan_count", &self.nan_count)
            .finish()
    }
}

/// The value range over the voxels that are not NaN, and how many are NaN (missing data,
/// DESIGN §12). ±∞ is an error.
fn scan<S: Voxel>(v: &[S]) -> Result<(f64, f64, usize)> {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    let mut nan = 0usize;
    for (i, x) in v.iter().enumerate() {
        let x = x.to_f64();
        if x.is_nan() {
            nan += 1;
            continue;
        }
        if !x.is_finite() {
            return Err(invalid(
                "volume.data",
                format!("value {x:?} at flat index {i} is not finite (NaN marks missing data; ±inf is refused)"),
            ));
        }
        lo = lo.min(x);
        hi = hi.max(x);
    }
    if nan == v.len() {
        return Err(invalid("volume.data", format!("all {nan} values are NaN: there is no data to render")));
    }
    Ok((lo, hi, nan))
}

/// A copy of `v` with NaN replaced by `value`.
fn replace_nan<S: Voxel>(v: &[S], value: S) -> Vec<S> {
    v.iter().map(|&x| if x.to_f64().is_nan() { value } else { x }).collect()
}

impl Volume {
    /// A volume of `dims = [nx, ny, nz]` vertices (x fastest in `data`).
    ///
    /// Every axis needs at least 2 vertices (a box of non-zero size); values must be finite or
    /// NaN (missing data: every cell with a NaN corner is transparent, DESIGN §12), not all
    /// NaN; spacing positive and finite; origin finite.
    pub fn new(data: impl Into<VolumeData>, dims: [usize; 3], spacing: [f64; 3], origin: [f64; 3]) -> Result<Self> {
        let data = data.into();
        for (a, &n) in dims.iter().enumerate() {
            if n < 2 {
                return Err(invalid(
                    "volume.shape",
                    format!("axis {} has {n} vertices; at least 2 are needed per axis (shape is (nz, ny, nx) = ({}, {}, {}))", ["x", "y", "z"][a], dims[2], dims[1], dims[0]),
                ));
            }
        }
        let count = dims[0]
            .checked_mul(dims[1])
            .and_then(|v| v.checked_mul(dims[2]))
            .ok_or_else(|| invalid("volume.shape", format!("{dims:?} overflows")))?;
        if count != data.len() {
            return Err(invalid(
                "volume.data",
                format!(
                    "{} values for a grid of {} × {} × {} = {count} vertices",
                    data.len(),
                    dims[0],
                    dims[1],
                    dims[2]
                ),
            ));
        }
        if spacing.iter().any(|s| !s.is_finite() || *s <= 0.0) {
            return Err(invalid("volume.spacing", format!("{spacing:?}: each must be finite and > 0")));
        }
        if origin.iter().any(|s| !s.is_finite()) {
            return Err(invalid("volume.origin", format!("{origin:?}: each must be finite")));
        }
        let (lo, hi, nan_count) = match &data {
            VolumeData::U8(b) => scan(b.voxels())?,
            VolumeData::U16(b) => scan(b.voxels())?,
            VolumeData::I16(b) => scan(b.voxels())?,
            VolumeData::F32(b) => scan(b.voxels())?,
            VolumeData::F64(b) => scan(b.voxels())?,
        };
        Ok(Volume {
            data,
            dims,
            spacing,
            origin,
            range: (lo, hi),
            nan_count,
            macro_grid: Arc::default(),
            cell_mask: Arc::default(),
            backward_mask: Arc::default(),
        })
    }

    /// The volume with its NaN voxels replaced by `value` (finite, and representable in the
    /// storage dtype): a copy of the data when there are any, else the volume itself.
    pub fn with_nan_value(self, value: f64) -> Result<Self> {
        if !value.is_finite() {
            return Err(invalid("volume.nan_value", format!("{value:?}: must be finite")));
        }
        if self.nan_count == 0 {
            return Ok(self);
        }
        let data: VolumeData = match &self.data {
            VolumeData::F32(b) => {
                #[allow(clippy::cast_possible_truncation)]
                let v = value as f32;
                if !v.is_finite() {
                    return Err(invalid("volume.nan_value", format!("{value}: out of float32 range")));
                }
                replace_nan(b.voxels(), v).into()
            }
            VolumeData::F64(b) => replace_nan(b.voxels(), value).into(),
            // Integer storage holds no NaN.
            _ => return Ok(self),
        };
        Volume::new(data, self.dims, self.spacing, self.origin)
    }

    /// The storage.
    pub fn data(&self) -> &VolumeData {
        &self.data
    }
    /// The min/max grid of macro-cells, built on first use and kept with the volume.
    pub fn macro_grid(&self) -> &MacroGrid {
        self.macro_grid.get_or_init(|| {
            let (dims, nan) = (self.dims, self.nan_count > 0);
            match &self.data {
                VolumeData::U8(b) => MacroGrid::build(&Grid { data: b.voxels(), dims, nan }),
                VolumeData::U16(b) => MacroGrid::build(&Grid { data: b.voxels(), dims, nan }),
                VolumeData::I16(b) => MacroGrid::build(&Grid { data: b.voxels(), dims, nan }),
                VolumeData::F32(b) => MacroGrid::build(&Grid { data: b.voxels(), dims, nan }),
                VolumeData::F64(b) => MacroGrid::build(&Grid { data: b.voxels(), dims, nan }),
            }
        })
    }

    /// The cell mask for the emptiness test identified by `key`: the one kept from the last
    /// render when the key matches (a new camera over the same volume and transfer function),
    /// else, when building one pays, built by `build` and kept in its place. It pays when this
    /// render's rays will visit many cells (`pays`), or once earlier renders with the same test
    /// have tested half as many empty cells by their corners as the volume has cells
    /// ([`Volume::owe_cell_mask`]): such a test costs about twice what building the mask costs
    /// per cell (13 against 6.6 ns of CPU time, Marschner–Lobb 512³), so by then going without
    /// has cost what the mask does, and however many renders follow, the total stays within
    /// about twice that of the better choice in hindsight (the rule of ski rental).
    pub(crate) fn cell_mask(
        &self,
        key: Vec<u64>,
        pays: bool,
        build: impl FnOnce() -> crate::accel::CellMask,
    ) -> Option<Arc<crate::accel::CellMask>> {
        let cells: u64 = self.dims.iter().map(|&n| n as u64 - 1).product();
        self.cell_mask.get_or_build(cells, key, pays, build)
    }

    /// The cell mask of the backward walk's emptiness test `key`: the one kept when the key
    /// matches (a fit's calls with one TF), else built by `build` and kept (a backward pass
    /// walks every ray through most of the volume: building pays at once).
    pub(crate) fn backward_mask(
        &self,
        key: Vec<u64>,
        build: impl FnOnce() -> crate::accel::CellMask,
    ) -> Arc<crate::accel::CellMask> {
        self.backward_mask.kept_or_build(key, build)
    }

    /// Records that a render with the emptiness test `key` and no cell mask tested `n` empty
    /// cells by their corners (see [`Volume::cell_mask`]).
    pub(crate) fn owe_cell_mask(&self, key: Vec<u64>, n: u64) {
        self.cell_mask.owe(key, n);
    }

    /// Whether the volume keeps a cell mask (for tests of when one is built).
    #[cfg(test)]
    pub(crate) fn has_cell_mask(&self) -> bool {
        self.cell_mask.holds_one()
    }

    /// Takes the storage out (e.g. to hand its memory to another owner).
    pub fn into_data(self) -> VolumeData {
        self.data
    }
    /// Element type.
    pub fn dtype(&self) -> DType {
        self.data.dtype()
    }
    /// Vertices per axis `[nx, ny, nz]`.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
    /// The numpy shape `(nz, ny, nx)`.
    pub fn shape(&self) -> [usize; 3] {
        [self.dims[2], self.dims[1], self.dims[0]]
    }
    /// World distance between neighbouring vertices `(sx, sy, sz)`.
    pub fn spacing(&self) -> [f64; 3] {
        self.spacing
    }
    /// World position of vertex (0, 0, 0).
    pub fn origin(&self) -> [f64; 3] {
        self.origin
    }
    /// (min, max) of the values that are not NaN.
    pub fn value_range(&self) -> (f64, f64) {
        self.range
    }
    /// How many voxels are NaN (missing data).
    pub fn nan_count(&self) -> usize {
        self.nan_count
    }

    /// Voxel counts in `bins` equal bins over [`Volume::value_range`] (the maximum in the last
    /// bin; NaN voxels not counted). A constant volume puts every voxel in bin 0.
    pub fn histogram(&self, bins: usize) -> Vec<u64> {
        fn count<S: Voxel>(v: &[S], lo: f64, scale: f64, bins: usize) -> Vec<u64> {
            v.par_chunks(1 << 16)
                .fold(
                    || vec![0u64; bins],
                    |mut h, chunk| {
                        for x in chunk {
                            let x = x.to_f64();
                            if !x.is_nan() {
                                #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                                let b = ((x - lo) * scale) as usize;
                                h[b.min(bins - 1)] += 1;
                            }
                        }
                        h
                    },
                )
                .reduce(
                    || vec![0u64; bins],
                    |mut a, b| {
                        a.iter_mut().zip(b).for_each(|(x, y)| *x += y);
                        a
                    },
                )
        }
        let bins = bins.max(1);
        let (lo, hi) = self.range;
        let scale = if hi > lo { bins as f64 / (hi - lo) } else { 0.0 };
        match &self.data {
            VolumeData::U8(b) => count(b.voxels(), lo, scale, bins),
            VolumeData::U16(b) => count(b.voxels(), lo, scale, bins),
            VolumeData::I16(b) => count(b.voxels(), lo, scale, bins),
            VolumeData::F32(b) => count(b.voxels(), lo, scale, bins),
            VolumeData::F64(b) => count(b.voxels(), lo, scale, bins),
        }
    }
    /// The sub-volume of vertices `lo[a] ..= hi[a]` on each axis (x, y, z), placed where it
    /// lies in this volume's world (origin moved by `lo·spacing`): rendering it is rendering
    /// this volume's cells inside that box, exactly. Each axis keeps at least 2 vertices.
    pub fn cropped(&self, lo: [usize; 3], hi: [usize; 3]) -> Result<Volume> {
        for a in 0..3 {
            if !(lo[a] < hi[a] && hi[a] < self.dims[a]) {
                return Err(invalid(
                    "crop",
                    format!(
                        "{:?} – {:?} (x, y, z vertex indices) must satisfy lo < hi ≤ n − 1 on every axis; the volume has {:?} vertices",
                        lo, hi, self.dims
                    ),
                ));
            }
        }
        let [nx, ny, _] = self.dims;
        let dims: [usize; 3] = std::array::from_fn(|a| hi[a] - lo[a] + 1);
        fn copy<T: Copy>(v: &[T], lo: [usize; 3], hi: [usize; 3], nx: usize, ny: usize) -> Vec<T> {
            let mut out = Vec::with_capacity((hi[0] - lo[0] + 1) * (hi[1] - lo[1] + 1) * (hi[2] - lo[2] + 1));
            for k in lo[2]..=hi[2] {
                for j in lo[1]..=hi[1] {
                    let row = (k * ny + j) * nx;
                    out.extend_from_slice(&v[row + lo[0]..=row + hi[0]]);
                }
            }
            out
        }
        let data: VolumeData = match &self.data {
            VolumeData::U8(b) => copy(b.voxels(), lo, hi, nx, ny).into(),
            VolumeData::U16(b) => copy(b.voxels(), lo, hi, nx, ny).into(),
            VolumeData::I16(b) => copy(b.voxels(), lo, hi, nx, ny).into(),
            VolumeData::F32(b) => copy(b.voxels(), lo, hi, nx, ny).into(),
            VolumeData::F64(b) => copy(b.voxels(), lo, hi, nx, ny).into(),
        };
        #[allow(clippy::cast_precision_loss)]
        let origin = std::array::from_fn(|a| self.origin[a] + lo[a] as f64 * self.spacing[a]);
        Volume::new(data, dims, self.spacing, origin)
    }

    /// The world box `(lower, upper)` from vertex 0 to vertex n−1.
    pub fn bounds(&self) -> ([f64; 3], [f64; 3]) {
        let mut hi = self.origin;
        for a in 0..3 {
            hi[a] += (self.dims[a] - 1) as f64 * self.spacing[a];
        }
        (self.origin, hi)
    }
    /// The smallest spacing: the world length of one "voxel" of step.
    pub fn min_spacing(&self) -> f64 {
        self.spacing.iter().copied().fold(f64::INFINITY, f64::min)
    }
    /// Value at vertex (i, j, k) = (x, y, z index), in data units.
    pub fn value(&self, i: usize, j: usize, k: usize) -> f64 {
        let idx = i + self.dims[0] * (j + self.dims[1] * k);
        match &self.data {
            VolumeData::U8(b) => f64::from(b.voxels()[idx]),
            VolumeData::U16(b) => f64::from(b.voxels()[idx]),
            VolumeData::I16(b) => f64::from(b.voxels()[idx]),
            VolumeData::F32(b) => f64::from(b.voxels()[idx]),
            VolumeData::F64(b) => b.voxels()[idx],
        }
    }
}

/// The Marschner–Lobb function (DESIGN §8) at a point of `[−1, 1]³`.
pub fn marschner_lobb_value(x: f64, y: f64, z: f64, fm: f64, alpha: f64) -> f64 {
    use std::f64::consts::PI;
    let r = (x * x + y * y).sqrt();
    let rho_r = (2.0 * PI * fm * (PI * r / 2.0).cos()).cos();
    (1.0 - (PI * z / 2.0).sin() + alpha * (1.0 + rho_r)) / (2.0 * (1.0 + alpha))
}

/// The Marschner–Lobb test volume: `n³` vertices on `[−1, 1]³` (origin −1, spacing
/// 2/(n−1), so world coordinates are the function's coordinates), stored as `f32`.
pub fn marschner_lobb(n: usize, fm: f64, alpha: f64) -> Result<Volume> {
    if !(2..=2048).contains(&n) {
        return Err(invalid("n", format!("{n}: must be in 2..=2048")));
    }
    if !fm.is_finite() || !alpha.is_finite() || alpha <= -1.0 {
        return Err(invalid("fm/alpha", format!("fm = {fm:?}, alpha = {alpha:?}: must be finite, alpha > −1")));
    }
    let h = 2.0 / (n - 1) as f64;
    let mut data = vec![0f32; n * n * n];
    // One z slice per task: two cosines per vertex, 4 s of one thread at 512³.
    data.par_chunks_mut(n * n).enumerate().for_each(|(k, slice)| {
        let z = -1.0 + k as f64 * h;
        for (j, row) in slice.chunks_exact_mut(n).enumerate() {
            let y = -1.0 + j as f64 * h;
            for (i, v) in row.iter_mut().enumerate() {
                let x = -1.0 + i as f64 * h;
                #[allow(clippy::cast_possible_truncation)]
                let value = marschner_lobb_value(x, y, z, fm, alpha) as f32;
                *v = value;
            }
        }
    });
    Volume::new(data, [n, n, n], [h; 3], [-1.0; 3])
}

#[cfg(test)]
mod tests {
    #[test]
    fn crops_keep_values_and_place() {
        let dims = [5, 4, 3];
        let data: Vec<u16> = (0..60).collect();
        let vol = Volume::new(data, dims, [0.5, 2.0, 1.0], [10.0, 20.0, 30.0]).unwrap_or_else(|e| panic!("{e}"));
        let c = vol.cropped([1, 0, 1], [3, 2, 2]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(c.dims(), [3, 3, 2]);
        assert_eq!(c.origin(), [10.5, 20.0, 31.0]);
        for (i, j, k) in [(0, 0, 0), (2, 2, 1), (1, 2, 0)] {
            assert_eq!(c.value(i, j, k), vol.value(i + 1, j, k + 1));
        }
        assert_eq!(c.value_range(), (21.0, 53.0));
        for (lo, hi) in [([1, 0, 1], [1, 2, 2]), ([0, 0, 0], [5, 3, 2]), ([2, 0, 0], [1, 3, 2])] {
            assert!(vol.cropped(lo, hi).unwrap_err().to_string().contains("crop"));
        }
    }

    use super::*;

    #[test]
    fn marschner_lobb_check_values() {
        let f = |x, y, z| marschner_lobb_value(x, y, z, 6.0, 0.25);
        assert!((f(0.0, 0.0, 0.0) - 0.6).abs() < 1e-12);
        assert!((f(-1.0, -1.0, -1.0) - 0.83349223).abs() < 1e-8);
        assert!((f(1.0, 1.0, 1.0) - 0.03349223).abs() < 1e-8);
        assert!((f(0.5, 0.0, 0.0) - 0.50462235).abs() < 1e-8);
    }

    #[test]
    fn marschner_lobb_grid_placement() {
        let v = marschner_lobb(5, 6.0, 0.25).unwrap();
        assert_eq!(v.bounds(), ([-1.0; 3], [1.0; 3]));
        // Vertex (2, 2, 2) is the origin of the function's coordinates.
        assert!((v.value(2, 2, 2) - 0.6).abs() < 1e-7);
        assert!((v.value(0, 0, 0) - 0.83349223).abs() < 1e-7);
        // Every vertex, x fastest (the slices are generated in parallel).
        let n = 7;
        let v = marschner_lobb(n, 6.0, 0.25).unwrap();
        let at = |i: usize| -1.0 + i as f64 * 2.0 / (n - 1) as f64;
        for (k, j, i) in (0..n).flat_map(|k| (0..n).flat_map(move |j| (0..n).map(move |i| (k, j, i)))) {
            #[allow(clippy::cast_possible_truncation)]
            let want = f64::from(marschner_lobb_value(at(i), at(j), at(k), 6.0, 0.25) as f32);
            assert_eq!(v.value(i, j, k), want, "vertex ({i}, {j}, {k})");
        }
    }

    #[test]
    fn rejects_bad_volumes() {
        let e = Volume::new(vec![0u8; 7], [2, 2, 2], [1.0; 3], [0.0; 3]).unwrap_err();
        assert!(e.to_string().contains("volume.data"), "{e}");
        let e = Volume::new(vec![0u8; 4], [2, 2, 1], [1.0; 3], [0.0; 3]).unwrap_err();
        assert!(e.to_string().contains("volume.shape"), "{e}");
        let mut d = vec![0f32; 8];
        d[3] = f32::NEG_INFINITY;
        let e = Volume::new(d, [2, 2, 2], [1.0; 3], [0.0; 3]).unwrap_err();
        assert!(e.to_string().contains("flat index 3"), "{e}");
        let e = Volume::new(vec![0u8; 8], [2, 2, 2], [1.0, 0.0, 1.0], [0.0; 3]).unwrap_err();
        assert!(e.to_string().contains("volume.spacing"), "{e}");
    }

    #[test]
    fn corners_and_sample() {
        let data: Vec<u16> = (0..27).collect();
        let v = Volume::new(data.clone(), [3, 3, 3], [1.0; 3], [0.0; 3]).unwrap();
        let g = Grid { data: &data[..], dims: v.dims(), nan: false };
        let c: [f64; 8] = g.corners([1, 1, 1]);
        assert_eq!(c, [13.0, 14.0, 16.0, 17.0, 22.0, 23.0, 25.0, 26.0]);
        // Linear data: trilinear is exact everywhere.
        let s: f64 = g.sample([0.5, 1.25, 1.75]);
        assert!((s - (0.5 + 3.0 * 1.25 + 9.0 * 1.75)).abs() < 1e-12);
    }
}
