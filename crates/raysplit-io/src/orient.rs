//! Anatomical orientation: from a header's index → world map to a volume whose array axes run
//! along +x, +y, +z with positive spacings (nibabel's `as_closest_canonical`).
//!
//! A header gives `world = origin + i·a₀ + j·a₁ + k·a₂` in its frame. Anatomical frames are
//! converted to RAS+ (DICOM and NRRD `left-posterior-superior` are LPS: x and y negated). Each
//! index axis must then run along one world axis (a permutation with flips); the array is
//! reordered so that it does, and the origin moves to the voxel that becomes index 0, so every
//! voxel keeps the world position its header gives it. Oblique axes are an error: raysplit
//! renders axis-aligned grids and does not resample.

use std::path::Path;

use raysplit::{Volume, VolumeData};

use crate::{IoError, Result};

/// The frame a header's world coordinates are written in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Space {
    /// Right, anterior, superior (NIfTI, nibabel, 3D Slicer).
    Ras,
    /// Left, anterior, superior (NRRD `left-anterior-superior`).
    Las,
    /// Left, posterior, superior (DICOM, NRRD `left-posterior-superior`, ITK).
    Lps,
    /// No anatomical meaning (NRRD `scanner-xyz`, `3D-right-handed`, NIfTI without s/qform):
    /// flips and permutations are applied, no frame conversion.
    Plain,
}

impl Space {
    /// Its name as printed by `info`.
    pub fn name(self) -> &'static str {
        match self {
            Space::Ras => "RAS",
            Space::Las => "LAS",
            Space::Lps => "LPS",
            Space::Plain => "no anatomical frame",
        }
    }
    /// The signs that take this frame's coordinates to RAS+.
    fn to_ras(self) -> [f64; 3] {
        match self {
            Space::Ras | Space::Plain => [1.0, 1.0, 1.0],
            Space::Las => [-1.0, 1.0, 1.0],
            Space::Lps => [-1.0, -1.0, 1.0],
        }
    }
}

/// A header's index → world map: `world = origin + Σ index[a] · axes[a]` in `space`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Affine {
    /// World step of index axes i (fastest in the file), j and k; their lengths are the spacings.
    pub axes: [[f64; 3]; 3],
    /// World position of index (0, 0, 0).
    pub origin: [f64; 3],
    /// Frame of `axes` and `origin`.
    pub space: Space,
}

impl Affine {
    /// Axis-aligned, positive steps: a file with spacing and origin only.
    pub fn aligned(spacing: [f64; 3], origin: [f64; 3], space: Space) -> Self {
        let axes = [[spacing[0], 0.0, 0.0], [0.0, spacing[1], 0.0], [0.0, 0.0, spacing[2]]];
        Affine { axes, origin, space }
    }
}

/// What a reader found in the header and what it did about it (printed by `info`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Orientation {
    /// Axis codes of the file's index axes i, j, k as nibabel's `aff2axcodes` gives them
    /// (`LPS`: i runs to the left, j to posterior, k to superior); for a frame without
    /// anatomical meaning signed axis names (`-x+y+z`).
    pub code: String,
    /// The header's frame.
    pub space: Space,
    /// The reordering applied to reach +x, +y, +z (`none` when the file already was).
    pub applied: String,
}

impl std::fmt::Display for Orientation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let target = if self.space == Space::Plain { "+x+y+z" } else { "RAS" };
        match self.space {
            Space::Plain => write!(f, "{} ({}) → {target}", self.code, self.space.name())?,
            s => write!(f, "{} (header frame {}) → {target}", self.code, s.name())?,
        }
        write!(f, "; {}", self.applied)
    }
}

/// Largest sine of the angle between an index axis and its world axis still taken as aligned:
/// headers print directions with 6–7 digits (float32 sforms, DICOM decimal strings).
const ALIGNED_SINE: f64 = 1e-4;

/// Index axis → (world axis, negative?) for every index axis; an error for oblique or
/// degenerate axes.
fn axis_map(path: &Path, field: &str, axes: &[[f64; 3]; 3]) -> Result<[(usize, bool, f64); 3]> {
    let mut out = [(0, false, 0.0); 3];
    let mut taken = [false; 3];
    for (a, v) in axes.iter().enumerate() {
        let len = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        if !(len.is_finite() && len > 0.0) {
            return Err(IoError::format(
                path,
                field,
                format!("index axis {} has zero or invalid length {v:?}", ["i", "j", "k"][a]),
            ));
        }
        let w = (0..3).max_by(|&p, &q| v[p].abs().total_cmp(&v[q].abs())).unwrap_or(0);
        let sine = (len * len - v[w] * v[w]).max(0.0).sqrt() / len;
        if sine > ALIGNED_SINE {
            let degrees = sine.asin().to_degrees();
            return Err(IoError::format(
                path,
                field,
                format!(
                    "index axis {} runs along {v:?}, {degrees:.3}° off the world axes; raysplit renders \
                     axis-aligned grids and does not resample oblique volumes (resample the file to \
                     axis-aligned first, e.g. with nibabel.processing.resample_to_output or 3D Slicer)",
                    ["i", "j", "k"][a]
                ),
            ));
        }
        if taken[w] {
            return Err(IoError::format(
                path,
                field,
                format!("two index axes run along world {}: the directions are degenerate", ["x", "y", "z"][w]),
            ));
        }
        taken[w] = true;
        out[a] = (w, v[w] < 0.0, len);
    }
    Ok(out)
}

/// The orientation code of `axes` (in RAS for anatomical frames), nibabel's `aff2axcodes`.
fn code(map: &[(usize, bool, f64); 3], space: Space) -> String {
    map.iter()
        .map(|&(w, neg, _)| {
            if space == Space::Plain {
                format!("{}{}", if neg { '-' } else { '+' }, ["x", "y", "z"][w])
            } else {
                let letters = [['R', 'L'], ['A', 'P'], ['S', 'I']];
                letters[w][usize::from(neg)].to_string()
            }
        })
        .collect()
}

/// Builds the volume of `data` (file index order, i fastest, `dims` = [ni, nj, nk]) placed by
/// `affine`, reordered to +x, +y, +z in RAS (or the file's own frame for [`Space::Plain`]).
/// `field` names the header field blamed for an oblique or degenerate map.
pub fn oriented(
    path: &Path,
    field: &str,
    data: VolumeData,
    dims: [usize; 3],
    affine: &Affine,
) -> Result<(Volume, Orientation)> {
    let sign = affine.space.to_ras();
    let conv = |v: [f64; 3]| [v[0] * sign[0], v[1] * sign[1], v[2] * sign[2]];
    let axes = [conv(affine.axes[0]), conv(affine.axes[1]), conv(affine.axes[2])];
    let origin = conv(affine.origin);
    if origin.iter().any(|x| !x.is_finite()) {
        return Err(IoError::format(path, field, format!("origin {:?} is not finite", affine.origin)));
    }
    let map = axis_map(path, field, &axes)?;
    let code = code(&map, affine.space);

    // New axis w comes from index axis a = from[w]; its first voxel is the file's last along a
    // when that axis runs backwards.
    let mut from = [0usize; 3];
    for (a, &(w, _, _)) in map.iter().enumerate() {
        from[w] = a;
    }
    let mut first = origin;
    for (a, &(_, neg, _)) in map.iter().enumerate() {
        if neg {
            #[allow(clippy::cast_precision_loss)]
            let steps = dims[a].saturating_sub(1) as f64;
            for c in 0..3 {
                first[c] += steps * axes[a][c];
            }
        }
    }
    let new_dims = [dims[from[0]], dims[from[1]], dims[from[2]]];
    let spacing = [map[from[0]].2, map[from[1]].2, map[from[2]].2];

    let mut done = Vec::new();
    let flipped: Vec<&str> = (0..3).filter(|&w| map[from[w]].1).map(|w| ["x", "y", "z"][w]).collect();
    if from != [0, 1, 2] {
        let names: Vec<&str> = from.iter().map(|&a| ["i", "j", "k"][a]).collect();
        done.push(format!("axes ({}) became (x, y, z)", names.join(", ")));
    }
    if !flipped.is_empty() {
        done.push(format!("reversed along {}", flipped.join(", ")));
    }
    let applied = if done.is_empty() { "array unchanged".to_string() } else { done.join("; ") };

    if data.len() != dims.iter().product::<usize>() {
        return Err(IoError::format(path, field, format!("{} voxels for dimensions {dims:?}", data.len())));
    }
    let data = if done.is_empty() { data } else { reorder(data, dims, &map, from) };
    let vol = Volume::new(data, new_dims, spacing, first)
        .map_err(|error| IoError::Invalid { path: path.display().to_string(), error })?;
    Ok((vol, Orientation { code, space: affine.space, applied }))
}

fn reorder(data: VolumeData, dims: [usize; 3], map: &[(usize, bool, f64); 3], from: [usize; 3]) -> VolumeData {
    match &data {
        VolumeData::U8(b) => permute(b.voxels(), dims, map, from).into(),
        VolumeData::U16(b) => permute(b.voxels(), dims, map, from).into(),
        VolumeData::I16(b) => permute(b.voxels(), dims, map, from).into(),
        VolumeData::F32(b) => permute(b.voxels(), dims, map, from).into(),
        VolumeData::F64(b) => permute(b.voxels(), dims, map, from).into(),
    }
}

/// The voxels of `src` (index axes `dims`, i fastest) in the order x, y, z of the new axes.
#[allow(clippy::cast_possible_wrap)]
fn permute<T: Copy + Send + Sync>(
    src: &[T],
    dims: [usize; 3],
    map: &[(usize, bool, f64); 3],
    from: [usize; 3],
) -> Vec<T> {
    use rayon::prelude::*;
    let stride = [1isize, dims[0] as isize, (dims[0] * dims[1]) as isize];
    // Per new axis: the signed stride in `src` and the offset of its first voxel.
    let mut step = [0isize; 3];
    let mut base = 0isize;
    for w in 0..3 {
        let a = from[w];
        if map[a].1 {
            step[w] = -stride[a];
            base += (dims[a] as isize - 1) * stride[a];
        } else {
            step[w] = stride[a];
        }
    }
    let n = [dims[from[0]], dims[from[1]], dims[from[2]]];
    let mut out = Vec::with_capacity(src.len());
    // Slices in parallel (a CT of 500 slices reorders in a few tens of ms).
    out.par_extend((0..n[2]).into_par_iter().flat_map_iter(|z| {
        (0..n[1]).flat_map(move |y| {
            let row = base + z as isize * step[2] + y as isize * step[1];
            #[allow(clippy::cast_sign_loss)]
            (0..n[0]).map(move |x| src[(row + x as isize * step[0]) as usize])
        })
    }));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vol_of(values: Vec<f32>, dims: [usize; 3], affine: Affine) -> (Volume, Orientation) {
        oriented(Path::new("t"), "test", values.into(), dims, &affine).unwrap()
    }

    /// Every voxel keeps its header position: compare value at each file index with the value
    /// the oriented volume holds at that world position.
    fn check_positions(dims: [usize; 3], affine: Affine) -> Orientation {
        let n = dims.iter().product::<usize>();
        #[allow(clippy::cast_precision_loss)]
        let values: Vec<f32> = (0..n).map(|v| v as f32).collect();
        let (vol, o) = vol_of(values.clone(), dims, affine);
        let s = vol.spacing();
        let org = vol.origin();
        let sign = affine.space.to_ras();
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    #[allow(clippy::cast_precision_loss)]
                    let idx = [i as f64, j as f64, k as f64];
                    let mut p = [0.0; 3];
                    for c in 0..3 {
                        let w = affine.origin[c] + (0..3).map(|a| idx[a] * affine.axes[a][c]).sum::<f64>();
                        p[c] = w * sign[c];
                    }
                    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                    let g: Vec<usize> = (0..3).map(|c| ((p[c] - org[c]) / s[c]).round() as usize).collect();
                    let expect = values[i + dims[0] * (j + dims[1] * k)];
                    assert_eq!(vol.value(g[0], g[1], g[2]), f64::from(expect), "file index {i} {j} {k}");
                }
            }
        }
        o
    }

    #[test]
    fn identity_is_unchanged() {
        let o = check_positions([3, 4, 5], Affine::aligned([1.0, 2.0, 3.0], [5.0, 6.0, 7.0], Space::Ras));
        assert_eq!(o.code, "RAS");
        assert_eq!(o.applied, "array unchanged");
    }

    #[test]
    fn lps_flips_x_and_y() {
        let a = Affine::aligned([0.5, 0.5, 2.0], [10.0, 20.0, -3.0], Space::Lps);
        let o = check_positions([3, 4, 5], a);
        assert_eq!(o.code, "LPS");
        assert_eq!(o.applied, "reversed along x, y");
        let (v, _) = vol_of(vec![0.0; 60], [3, 4, 5], a);
        // x: LPS 10, 10.5, 11 → RAS −10, −10.5, −11: the box starts at −11.
        assert_eq!(v.origin(), [-11.0, -21.5, -3.0]);
        assert_eq!(v.spacing(), [0.5, 0.5, 2.0]);
    }

    #[test]
    fn permutations_and_flips() {
        // i → −z, j → +x, k → −y (RAS): code "IRP".
        let a = Affine {
            axes: [[0.0, 0.0, -2.0], [1.0, 0.0, 0.0], [0.0, -3.0, 0.0]],
            origin: [1.0, 2.0, 3.0],
            space: Space::Ras,
        };
        let o = check_positions([2, 3, 4], a);
        assert_eq!(o.code, "IRP");
        let (v, _) = vol_of(vec![0.0; 24], [2, 3, 4], a);
        assert_eq!(v.dims(), [3, 4, 2]);
        assert_eq!(v.spacing(), [1.0, 3.0, 2.0]);
        let plain = Affine { space: Space::Plain, ..a };
        assert_eq!(check_positions([2, 3, 4], plain).code, "-z+x-y");
    }

    #[test]
    fn oblique_and_degenerate_are_errors() {
        let c = 10f64.to_radians().cos();
        let s = 10f64.to_radians().sin();
        let a = Affine { axes: [[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]], origin: [0.0; 3], space: Space::Ras };
        let e = oriented(Path::new("t"), "sform", vec![0f32; 8].into(), [2, 2, 2], &a).unwrap_err().to_string();
        assert!(e.contains("10.000° off the world axes"), "{e}");
        let d = Affine { axes: [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 1.0]], ..a };
        let e = oriented(Path::new("t"), "sform", vec![0f32; 8].into(), [2, 2, 2], &d).unwrap_err().to_string();
        assert!(e.contains("degenerate"), "{e}");
        // Rounding of printed directions is not obliquity.
        let r = Affine { axes: [[1.0, 1e-7, 0.0], [0.0, 1.0, -2e-6], [0.0, 0.0, 1.0]], ..a };
        assert!(oriented(Path::new("t"), "sform", vec![0f32; 8].into(), [2, 2, 2], &r).is_ok());
    }
}
