//! NIfTI-1 and NIfTI-2 (`.nii`, `.nii.gz`, and `.hdr` + `.img` pairs), read with our own
//! parser of the 348/540-byte header (nifti.nimh.nih.gov/nifti-1).
//!
//! - Data axis i → x, j → y, k → z: an array of shape (I, J, K) becomes a volume of numpy shape
//!   (K, J, I). Only 3-D scalar data (`dim[0] = 3`, or higher with sizes 1) is accepted.
//! - `scl_slope`/`scl_inter` are applied only when the slope is set (≠ 0) and the pair is not
//!   the identity (1, 0); scaled data is stored as float32 (float64 for float64 sources).
//! - Orientation: the index → RAS map is the sform (when `sform_code` > 0), else the qform
//!   (`qform_code` > 0; quaternion, `qoffset`, pixdim and qfac), the order nibabel's
//!   `get_best_affine` uses. Its permutation and flips are applied ([`crate::orient`]);
//!   oblique maps are an error. With both codes 0 the file has no anatomical frame: spacing
//!   |pixdim[1..3]|, origin 0.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use raysplit::Volume;

use crate::orient::{oriented, Affine, Orientation, Space};
use crate::samples::{checked_count, read_samples, rescale, Scalar};
use crate::{IoError, Result};

/// The header fields raysplit uses.
#[derive(Debug, Clone)]
pub struct Header {
    /// 1 or 2.
    pub version: u8,
    /// Big-endian file.
    pub big_endian: bool,
    /// I, J, K.
    pub dims: [usize; 3],
    /// Element type.
    pub ty: Scalar,
    /// Byte offset of the data (in the .nii, or 0 in a separate .img).
    pub vox_offset: u64,
    /// Scale slope.
    pub slope: f64,
    /// Scale intercept.
    pub inter: f64,
    /// Index → world map from the sform, the qform or pixdim.
    pub affine: Affine,
    /// Single file (n+1 / n+2) or a .hdr/.img pair (ni1 / ni2).
    pub single_file: bool,
}

fn datatype(path: &Path, code: i32) -> Result<Scalar> {
    Ok(match code {
        2 => Scalar::U8,
        4 => Scalar::I16,
        8 => Scalar::I32,
        16 => Scalar::F32,
        64 => Scalar::F64,
        256 => Scalar::I8,
        512 => Scalar::U16,
        768 => Scalar::U32,
        1024 => Scalar::I64,
        1280 => Scalar::U64,
        other => {
            return Err(IoError::format(
                path,
                "datatype",
                format!("NIfTI datatype {other} is not a supported scalar type (complex, RGB and float128 are not)"),
            ))
        }
    })
}

struct Bytes<'a> {
    b: &'a [u8],
    big: bool,
}
impl Bytes<'_> {
    fn arr<const N: usize>(&self, off: usize) -> [u8; N] {
        let mut a = [0u8; N];
        a.copy_from_slice(&self.b[off..off + N]);
        if self.big {
            a.reverse();
        }
        a
    }
    fn i16(&self, off: usize) -> i16 {
        i16::from_le_bytes(self.arr(off))
    }
    fn i32(&self, off: usize) -> i32 {
        i32::from_le_bytes(self.arr(off))
    }
    fn i64(&self, off: usize) -> i64 {
        i64::from_le_bytes(self.arr(off))
    }
    fn f32(&self, off: usize) -> f64 {
        f64::from(f32::from_le_bytes(self.arr(off)))
    }
    fn f64(&self, off: usize) -> f64 {
        f64::from_le_bytes(self.arr(off))
    }
}

/// Parses a NIfTI-1 or -2 header from its first 540 bytes (348 suffice for NIfTI-1).
pub fn parse_header(path: &Path, b: &[u8]) -> Result<Header> {
    if b.len() < 348 {
        return Err(IoError::format(path, "header", format!("{} bytes; a NIfTI header has at least 348", b.len())));
    }
    let le = i32::from_le_bytes([b[0], b[1], b[2], b[3]]);
    let be = i32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    let (version, big) = match (le, be) {
        (348, _) => (1, false),
        (_, 348) => (1, true),
        (540, _) => (2, false),
        (_, 540) => (2, true),
        _ => {
            return Err(IoError::format(
                path,
                "sizeof_hdr",
                format!("{le}: not a NIfTI-1 (348) or NIfTI-2 (540) header"),
            ))
        }
    };
    if version == 2 && b.len() < 540 {
        return Err(IoError::format(path, "header", "truncated NIfTI-2 header"));
    }
    let r = Bytes { b, big };
    let (magic, dim, ty, pixdim, vox_offset, slope, inter, qcode, scode, quat, qoff, srow) = if version == 1 {
        let dim: Vec<i64> = (0..8).map(|i| i64::from(r.i16(40 + 2 * i))).collect();
        let pixdim: Vec<f64> = (0..8).map(|i| r.f32(76 + 4 * i)).collect();
        (
            &b[344..348],
            dim,
            i32::from(r.i16(70)),
            pixdim,
            r.f32(108),
            r.f32(112),
            r.f32(116),
            i32::from(r.i16(252)),
            i32::from(r.i16(254)),
            [r.f32(256), r.f32(260), r.f32(264)],
            [r.f32(268), r.f32(272), r.f32(276)],
            [0, 1, 2].map(|row| [0, 1, 2, 3].map(|c| r.f32(280 + 16 * row + 4 * c))),
        )
    } else {
        let dim: Vec<i64> = (0..8).map(|i| r.i64(16 + 8 * i)).collect();
        let pixdim: Vec<f64> = (0..8).map(|i| r.f64(104 + 8 * i)).collect();
        #[allow(clippy::cast_precision_loss)]
        let off = r.i64(168) as f64;
        (
            &b[4..8],
            dim,
            i32::from(r.i16(12)),
            pixdim,
            off,
            r.f64(176),
            r.f64(184),
            r.i32(344),
            r.i32(348),
            [r.f64(352), r.f64(360), r.f64(368)],
            [r.f64(376), r.f64(384), r.f64(392)],
            [0, 1, 2].map(|row| [0, 1, 2, 3].map(|c| r.f64(400 + 32 * row + 8 * c))),
        )
    };
    let single_file = match (version, magic) {
        (1, b"n+1\0") | (2, b"n+2\0") => true,
        (1, b"ni1\0") | (2, b"ni2\0") => false,
        _ => return Err(IoError::format(path, "magic", format!("{magic:?} is not a NIfTI magic"))),
    };
    let nd = dim[0];
    if !(3..=7).contains(&nd) || dim[4..=(nd as usize)].iter().any(|&d| d != 1) {
        return Err(IoError::format(path, "dim", format!("{:?}: only 3-D scalar volumes are supported", &dim[..8])));
    }
    let mut dims = [0usize; 3];
    for a in 0..3 {
        let d = dim[a + 1];
        if d < 1 {
            return Err(IoError::format(path, "dim", format!("dim[{}] = {d} must be positive", a + 1)));
        }
        dims[a] = usize::try_from(d).map_err(|_| IoError::format(path, "dim", "too large"))?;
    }
    let ty = datatype(path, ty)?;
    let spacing = [pixdim[1].abs(), pixdim[2].abs(), pixdim[3].abs()];
    if spacing.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(IoError::format(path, "pixdim", format!("{:?}: spacings must be finite and > 0", &pixdim[1..4])));
    }
    if !(vox_offset.is_finite() && vox_offset >= 0.0) {
        return Err(IoError::format(path, "vox_offset", format!("{vox_offset} is not a valid offset")));
    }
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let vox_offset = vox_offset as u64;
    if single_file && vox_offset < if version == 1 { 348 } else { 540 } {
        return Err(IoError::format(path, "vox_offset", format!("{vox_offset} lies inside the header")));
    }
    let affine = if scode > 0 {
        let axes = [0, 1, 2].map(|a| [srow[0][a], srow[1][a], srow[2][a]]);
        Affine { axes, origin: [srow[0][3], srow[1][3], srow[2][3]], space: Space::Ras }
    } else if qcode > 0 {
        Affine { axes: qform_axes(quat, &pixdim), origin: qoff, space: Space::Ras }
    } else {
        Affine::aligned(spacing, [0.0; 3], Space::Plain)
    };
    if affine.axes.iter().flatten().chain(&affine.origin).any(|x| !x.is_finite()) {
        return Err(IoError::format(path, if scode > 0 { "sform" } else { "qform" }, "not finite"));
    }
    Ok(Header { version, big_endian: big, dims, ty, vox_offset, slope, inter, affine, single_file })
}

/// The qform's index axes: the rotation of quaternion (b, c, d) (a = √(1 − b² − c² − d²)) times
/// pixdim[1..3], the third negated when qfac = pixdim[0] is −1 (NIfTI-1 header, method 2).
fn qform_axes([b, c, d]: [f64; 3], pixdim: &[f64]) -> [[f64; 3]; 3] {
    let a = (1.0 - (b * b + c * c + d * d)).max(0.0).sqrt();
    let r = [
        [a * a + b * b - c * c - d * d, 2.0 * (b * c - a * d), 2.0 * (b * d + a * c)],
        [2.0 * (b * c + a * d), a * a + c * c - b * b - d * d, 2.0 * (c * d - a * b)],
        [2.0 * (b * d - a * c), 2.0 * (c * d + a * b), a * a + d * d - c * c - b * b],
    ];
    let qfac = if pixdim[0] < 0.0 { -1.0 } else { 1.0 };
    let scale = [pixdim[1].abs(), pixdim[2].abs(), pixdim[3].abs() * qfac];
    [0, 1, 2].map(|col| [r[0][col] * scale[col], r[1][col] * scale[col], r[2][col] * scale[col]])
}

fn open(path: &Path) -> Result<Box<dyn Read>> {
    let f = File::open(path).map_err(|e| IoError::os(path, e))?;
    let gz = path.to_string_lossy().to_ascii_lowercase().ends_with(".gz");
    Ok(if gz { Box::new(flate2::read::MultiGzDecoder::new(BufReader::new(f))) } else { Box::new(BufReader::new(f)) })
}

fn read_exactly(path: &Path, r: &mut impl Read, buf: &mut [u8], what: &str) -> Result<()> {
    r.read_exact(buf).map_err(|e| {
        if e.kind() == std::io::ErrorKind::UnexpectedEof {
            IoError::format(path, what, "file is truncated")
        } else {
            IoError::format(path, what, format!("cannot read: {e}"))
        }
    })
}

/// Reads a NIfTI-1/2 volume (`.nii`, `.nii.gz`, `.hdr` with its `.img`).
pub fn read(path: &Path) -> Result<Volume> {
    read_oriented(path).map(|(v, _)| v)
}

/// Reads a NIfTI-1/2 volume and says how its orientation was applied.
pub fn read_oriented(path: &Path) -> Result<(Volume, Orientation)> {
    let mut r = open(path)?;
    let mut head = vec![0u8; 348];
    read_exactly(path, &mut r, &mut head, "header")?;
    if i32::from_le_bytes([head[0], head[1], head[2], head[3]]) == 540
        || i32::from_be_bytes([head[0], head[1], head[2], head[3]]) == 540
    {
        head.resize(540, 0);
        read_exactly(path, &mut r, &mut head[348..], "header")?;
    }
    let h = parse_header(path, &head)?;
    let n = checked_count(path, "dim", h.dims, h.ty.size())?;
    let data = if h.single_file {
        let skip = h.vox_offset - head.len() as u64;
        std::io::copy(&mut (&mut r).take(skip), &mut std::io::sink()).map_err(|e| IoError::os(path, e))?;
        read_samples(path, &mut r, h.ty, n, h.big_endian)?
    } else {
        let img = image_path(path)?;
        let read_img = || -> Result<_> {
            let mut ri = open(&img)?;
            std::io::copy(&mut (&mut ri).take(h.vox_offset), &mut std::io::sink()).map_err(|e| IoError::os(&img, e))?;
            read_samples(&img, &mut ri, h.ty, n, h.big_endian)
        };
        read_img().map_err(|e| e.via(path))?
    };
    let data = if h.slope != 0.0 && h.slope.is_finite() && h.inter.is_finite() && !(h.slope == 1.0 && h.inter == 0.0) {
        rescale(data, h.slope, h.inter)
    } else {
        data
    };
    oriented(path, "sform/qform", data, h.dims, &h.affine)
}

/// The `.img` beside a `.hdr` (or `.hdr.gz` → `.img.gz`, falling back to uncompressed).
fn image_path(hdr: &Path) -> Result<PathBuf> {
    let s = hdr.to_string_lossy();
    let candidates: Vec<String> = if let Some(base) = s.strip_suffix(".hdr.gz") {
        vec![format!("{base}.img.gz"), format!("{base}.img")]
    } else if let Some(base) = s.strip_suffix(".hdr") {
        vec![format!("{base}.img"), format!("{base}.img.gz")]
    } else {
        return Err(IoError::format(hdr, "magic", "a two-file NIfTI header (ni1/ni2) must be named .hdr"));
    };
    candidates
        .iter()
        .map(PathBuf::from)
        .find(|p| p.exists())
        .ok_or_else(|| IoError::format(hdr, "data file", format!("the image file {} is missing", candidates[0])))
}
