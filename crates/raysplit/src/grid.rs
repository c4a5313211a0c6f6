//! Voxel element types and the typed grid view the integrators read: the layer below both
//! `volume` (which owns storage) and `accel` (which summarises it), so `accel` needs nothing from
//! `volume`.

use crate::real::Real;

/// The element types a volume can be stored in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DType {
    /// Unsigned 8-bit integers.
    U8,
    /// Unsigned 16-bit integers.
    U16,
    /// Signed 16-bit integers.
    I16,
    /// 32-bit floats.
    F32,
    /// 64-bit floats.
    F64,
}

impl DType {
    /// numpy's name for the dtype.
    pub fn name(self) -> &'static str {
        match self {
            DType::U8 => "uint8",
            DType::U16 => "uint16",
            DType::I16 => "int16",
            DType::F32 => "float32",
            DType::F64 => "float64",
        }
    }
    /// Bytes per element.
    pub fn size(self) -> usize {
        match self {
            DType::U8 => 1,
            DType::U16 | DType::I16 => 2,
            DType::F32 => 4,
            DType::F64 => 8,
        }
    }
}

/// A voxel element type.
pub trait Voxel: Copy + Send + Sync + 'static {
    /// The matching [`DType`].
    const DTYPE: DType;
    /// The value in data units.
    fn to_f64(self) -> f64;
    /// The value in the working precision.
    fn to_real<T: Real>(self) -> T;
}

macro_rules! voxel {
    ($t:ty, $d:ident) => {
        impl Voxel for $t {
            const DTYPE: DType = DType::$d;
            #[inline(always)]
            fn to_f64(self) -> f64 {
                f64::from(self)
            }
            #[inline(always)]
            fn to_real<T: Real>(self) -> T {
                T::c(f64::from(self))
            }
        }
    };
}
voxel!(u8, U8);
voxel!(u16, U16);
voxel!(i16, I16);
voxel!(f32, F32);
voxel!(f64, F64);

/// A borrowed, typed view of a volume's voxels for the integrators.
#[derive(Clone, Copy)]
pub struct Grid<'a, S> {
    /// Voxels, x fastest.
    pub data: &'a [S],
    /// Vertices per axis `[nx, ny, nz]`.
    pub dims: [usize; 3],
    /// Whether some voxels are NaN: then cells with a NaN corner are skipped as empty.
    pub nan: bool,
}

impl<S: Voxel> Grid<'_, S> {
    /// The 8 corner values of cell `(i, j, k)`, ordered `c[x + 2y + 4z]`.
    #[inline(always)]
    pub fn corners<T: Real>(&self, cell: [usize; 3]) -> [T; 8] {
        let [nx, ny, _] = self.dims;
        let base = cell[0] + nx * (cell[1] + ny * cell[2]);
        let (sy, sz) = (nx, nx * ny);
        let d = self.data;
        [
            d[base].to_real(),
            d[base + 1].to_real(),
            d[base + sy].to_real(),
            d[base + sy + 1].to_real(),
            d[base + sz].to_real(),
            d[base + sz + 1].to_real(),
            d[base + sz + sy].to_real(),
            d[base + sz + sy + 1].to_real(),
        ]
    }

    /// The cell holding a grid-space point (clamped to the box) and the local coordinates.
    #[inline(always)]
    pub fn locate<T: Real>(&self, p: [T; 3]) -> ([usize; 3], [T; 3]) {
        let mut cell = [0usize; 3];
        let mut f = [T::zero(); 3];
        for a in 0..3 {
            let hi = self.dims[a] - 2;
            let x = p[a].max(T::zero());
            let i = x.floor().to_usize().unwrap_or(0).min(hi);
            cell[a] = i;
            f[a] = (x - T::c(i as f64)).max(T::zero()).min(T::one());
        }
        (cell, f)
    }

    /// Trilinear value at a grid-space point inside the box (clamped to it).
    #[inline(always)]
    pub fn sample<T: Real>(&self, p: [T; 3]) -> T {
        let (cell, f) = self.locate(p);
        trilinear(&self.corners::<T>(cell), f)
    }
}

/// Trilinear interpolation of 8 corners `c[x + 2y + 4z]` at local coordinates `f ∈ [0,1]³`.
#[inline(always)]
pub fn trilinear<T: Real>(c: &[T; 8], f: [T; 3]) -> T {
    let lerp = |a: T, b: T, t: T| a + (b - a) * t;
    let x00 = lerp(c[0], c[1], f[0]);
    let x10 = lerp(c[2], c[3], f[0]);
    let x01 = lerp(c[4], c[5], f[0]);
    let x11 = lerp(c[6], c[7], f[0]);
    lerp(lerp(x00, x10, f[1]), lerp(x01, x11, f[1]), f[2])
}
