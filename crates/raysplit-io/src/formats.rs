//! The small formats: raw + JSON sidecar, the paper's `.cvol`, and `.dat` + raw.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};

use serde::Deserialize;

use raysplit::Volume;

use crate::samples::{checked_count, expect_end, read_samples, Scalar};
use crate::{IoError, Result};

fn invalid(path: &Path) -> impl Fn(raysplit::Error) -> IoError + '_ {
    move |error| IoError::Invalid { path: path.display().to_string(), error }
}

fn check_len(path: &Path, file_len: u64, offset: u64, need: u64) -> Result<()> {
    let have = file_len.saturating_sub(offset);
    if have < need {
        return Err(IoError::format(path, "data", format!("truncated: {have} bytes of voxel data, {need} expected")));
    }
    if have > need {
        return Err(IoError::format(
            path,
            "data",
            format!("size mismatch: {have} bytes of voxel data, but the header describes {need}"),
        ));
    }
    Ok(())
}

fn read_raw(path: &Path, offset: u64, ty: Scalar, dims: [usize; 3], big: bool) -> Result<raysplit::VolumeData> {
    let n = checked_count(path, "shape", dims, ty.size())?;
    let f = File::open(path).map_err(|e| IoError::os(path, e))?;
    let len = f.metadata().map_err(|e| IoError::os(path, e))?.len();
    check_len(path, len, offset, (n * ty.size()) as u64)?;
    let mut r = BufReader::new(f);
    r.seek(SeekFrom::Start(offset)).map_err(|e| IoError::os(path, e))?;
    let data = read_samples(path, &mut r, ty, n, big)?;
    expect_end(path, &mut r)?;
    Ok(data)
}

/// The JSON sidecar of a raw file.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Sidecar {
    /// Raw data file, relative to the sidecar (default: the sidecar's name with `.raw`).
    file: Option<PathBuf>,
    /// numpy shape (nz, ny, nx).
    shape: [usize; 3],
    /// uint8, int8, uint16, int16, uint32, int32, float32, float64, …
    dtype: String,
    #[serde(default = "one3")]
    spacing: [f64; 3],
    #[serde(default)]
    origin: [f64; 3],
    /// "little" (default) or "big".
    #[serde(default)]
    endianness: Option<String>,
    /// Bytes to skip at the start of the raw file.
    #[serde(default)]
    header_offset: u64,
}

fn one3() -> [f64; 3] {
    [1.0; 3]
}

fn dtype_scalar(path: &Path, s: &str) -> Result<Scalar> {
    Ok(match s {
        "uint8" | "u1" => Scalar::U8,
        "int8" | "i1" => Scalar::I8,
        "uint16" | "u2" => Scalar::U16,
        "int16" | "i2" => Scalar::I16,
        "uint32" | "u4" => Scalar::U32,
        "int32" | "i4" => Scalar::I32,
        "uint64" | "u8" => Scalar::U64,
        "int64" | "i8" => Scalar::I64,
        "float32" | "f4" => Scalar::F32,
        "float64" | "f8" => Scalar::F64,
        other => return Err(IoError::format(path, "dtype", format!("unknown dtype {other:?}"))),
    })
}

/// Reads raw data described by a JSON sidecar: `{"shape": [nz, ny, nx], "dtype": "uint16",
/// "spacing": [sx, sy, sz], "origin": [...], "endianness": "little", "header_offset": 0,
/// "file": "data.raw"}`. `path` may name the sidecar (`.json`) or the raw file (whose
/// sidecar is the same name with `.json`).
pub fn read_raw_json(path: &Path) -> Result<Volume> {
    let sidecar = if path.extension().is_some_and(|e| e.eq_ignore_ascii_case("json")) {
        path.to_path_buf()
    } else {
        path.with_extension("json")
    };
    let text = std::fs::read_to_string(&sidecar).map_err(|e| IoError::os(&sidecar, e))?;
    let s: Sidecar =
        serde_json::from_str(&text).map_err(|e| IoError::format(&sidecar, "sidecar", crate::json_error(&e)))?;
    let raw = match &s.file {
        Some(f) => sidecar.parent().unwrap_or(Path::new(".")).join(f),
        None if sidecar == path => sidecar.with_extension("raw"),
        None => path.to_path_buf(),
    };
    let ty = dtype_scalar(&sidecar, &s.dtype)?;
    let big = match s.endianness.as_deref() {
        None | Some("little") => false,
        Some("big") => true,
        Some(o) => return Err(IoError::format(&sidecar, "endianness", format!("{o:?}: expected little or big"))),
    };
    let [nz, ny, nx] = s.shape;
    let dims = [nx, ny, nz];
    let data = read_raw(&raw, s.header_offset, ty, dims, big).map_err(|e| e.via(path))?;
    Volume::new(data, dims, s.spacing, s.origin).map_err(invalid(path))
}

/// Reads the paper's `.cvol`: a 64-byte little-endian header — magic `cvol`, 3 × u64 size,
/// 3 × f64 voxel size, i32 type (0 = u8, 1 = u16, 2 = f32), 8 bytes padding — then x-fastest data.
pub fn read_cvol(path: &Path) -> Result<Volume> {
    let f = File::open(path).map_err(|e| IoError::os(path, e))?;
    let len = f.metadata().map_err(|e| IoError::os(path, e))?.len();
    let mut r = BufReader::new(f);
    let mut h = [0u8; 64];
    r.read_exact(&mut h).map_err(|_| IoError::format(path, "header", "shorter than the 64-byte cvol header"))?;
    if &h[..4] != b"cvol" {
        return Err(IoError::format(path, "magic", "not a cvol file (missing 'cvol')"));
    }
    let u64_at = |o: usize| u64::from_le_bytes(h[o..o + 8].try_into().unwrap_or([0; 8]));
    let f64_at = |o: usize| f64::from_le_bytes(h[o..o + 8].try_into().unwrap_or([0; 8]));
    let mut dims = [0usize; 3];
    for a in 0..3 {
        dims[a] = usize::try_from(u64_at(4 + 8 * a)).map_err(|_| IoError::format(path, "size", "too large"))?;
    }
    let spacing = [f64_at(28), f64_at(36), f64_at(44)];
    let ty = match i32::from_le_bytes([h[52], h[53], h[54], h[55]]) {
        0 => Scalar::U8,
        1 => Scalar::U16,
        2 => Scalar::F32,
        t => return Err(IoError::format(path, "type", format!("{t}: expected 0 (u8), 1 (u16) or 2 (f32)"))),
    };
    let n = checked_count(path, "size", dims, ty.size())?;
    check_len(path, len, 64, (n * ty.size()) as u64)?;
    let data = read_samples(path, &mut r, ty, n, false)?;
    Volume::new(data, dims, spacing, [0.0; 3]).map_err(invalid(path))
}

/// Reads a `.dat` description (`ObjectFileName:`, `Resolution:`, `SliceThickness:`,
/// `Format: UCHAR|USHORT`) and its raw file (little-endian, x fastest).
pub fn read_dat(path: &Path) -> Result<Volume> {
    let text = std::fs::read_to_string(path).map_err(|e| IoError::os(path, e))?;
    let mut file = None;
    let mut res = None;
    let mut thick = [1.0; 3];
    let mut ty = None;
    for line in text.lines() {
        let Some((k, v)) = line.split_once(':') else { continue };
        let v = v.trim();
        match k.trim().to_ascii_lowercase().as_str() {
            "objectfilename" => file = Some(v.to_string()),
            "resolution" => {
                let r: Vec<usize> = v
                    .split_whitespace()
                    .map(str::parse)
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|_| IoError::format(path, "Resolution", format!("{v:?}: expected 3 whole numbers")))?;
                res = Some(
                    <[usize; 3]>::try_from(r).map_err(|_| IoError::format(path, "Resolution", "expected 3 values"))?,
                );
            }
            "slicethickness" => {
                let t: Vec<f64> = v
                    .split_whitespace()
                    .map(str::parse)
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|_| IoError::format(path, "SliceThickness", format!("{v:?}: expected 3 numbers")))?;
                thick = t.try_into().map_err(|_| IoError::format(path, "SliceThickness", "expected 3 values"))?;
            }
            "format" => {
                ty = Some(match v.to_ascii_uppercase().as_str() {
                    "UCHAR" => Scalar::U8,
                    "USHORT" => Scalar::U16,
                    "FLOAT" => Scalar::F32,
                    o => {
                        return Err(IoError::format(path, "Format", format!("{o:?}: expected UCHAR, USHORT or FLOAT")))
                    }
                });
            }
            _ => {}
        }
    }
    let file = file.ok_or_else(|| IoError::format(path, "ObjectFileName", "missing"))?;
    let dims = res.ok_or_else(|| IoError::format(path, "Resolution", "missing"))?;
    let ty = ty.ok_or_else(|| IoError::format(path, "Format", "missing"))?;
    let raw = path.parent().unwrap_or(Path::new(".")).join(file);
    if !raw.exists() {
        return Err(IoError::format(path, "ObjectFileName", format!("the data file {} is missing", raw.display())));
    }
    let data = read_raw(&raw, 0, ty, dims, false).map_err(|e| e.via(path))?;
    Volume::new(data, dims, thick, [0.0; 3]).map_err(invalid(path))
}
