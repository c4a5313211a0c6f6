//! The numpy `.npy` format (version 1.0/2.0/3.0), enough for images and volumes.

use std::io::{Read, Write};
use std::path::Path;

use raysplit::{Volume, VolumeData};

use crate::{IoError, Result};

fn header(descr: &str, shape: &[usize]) -> Vec<u8> {
    let dims: Vec<String> = shape.iter().map(ToString::to_string).collect();
    let shape = if dims.len() == 1 { format!("({},)", dims[0]) } else { format!("({})", dims.join(", ")) };
    let mut h = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    // Magic (6) + version (2) + length (2) + header + '\n' is a multiple of 64.
    let total = 10 + h.len() + 1;
    h.push_str(&" ".repeat((64 - total % 64) % 64));
    h.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    #[allow(clippy::cast_possible_truncation)]
    out.extend_from_slice(&(h.len() as u16).to_le_bytes());
    out.extend_from_slice(h.as_bytes());
    out
}

/// Writes a little-endian float32 array.
pub fn write_f32(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    write_le(path, "<f4", shape, data.iter().flat_map(|v| v.to_le_bytes()))
}

/// Writes a little-endian float64 array.
pub fn write_f64(path: &Path, shape: &[usize], data: &[f64]) -> Result<()> {
    write_le(path, "<f8", shape, data.iter().flat_map(|v| v.to_le_bytes()))
}

fn write_le(path: &Path, descr: &str, shape: &[usize], payload: impl Iterator<Item = u8>) -> Result<()> {
    let mut bytes = header(descr, shape);
    bytes.extend(payload);
    std::fs::write(path, bytes).map_err(|e| IoError::os(path, e))
}

/// Writes a volume as a `(nz, ny, nx)` array of its native dtype.
pub fn write_volume(path: &Path, vol: &Volume) -> Result<()> {
    let [nz, ny, nx] = vol.shape();
    let (descr, payload): (&str, Vec<u8>) = match vol.data() {
        VolumeData::U8(b) => ("|u1", b.voxels().to_vec()),
        VolumeData::U16(b) => ("<u2", b.voxels().iter().flat_map(|v| v.to_le_bytes()).collect()),
        VolumeData::I16(b) => ("<i2", b.voxels().iter().flat_map(|v| v.to_le_bytes()).collect()),
        VolumeData::F32(b) => ("<f4", b.voxels().iter().flat_map(|v| v.to_le_bytes()).collect()),
        VolumeData::F64(b) => ("<f8", b.voxels().iter().flat_map(|v| v.to_le_bytes()).collect()),
    };
    let mut f = std::fs::File::create(path).map_err(|e| IoError::os(path, e))?;
    f.write_all(&header(descr, &[nz, ny, nx])).and_then(|()| f.write_all(&payload)).map_err(|e| IoError::os(path, e))
}

/// A parsed `.npy` header.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyHeader {
    /// numpy dtype string, e.g. `<f4`.
    pub descr: String,
    /// Fortran (first axis fastest) order.
    pub fortran_order: bool,
    /// Array shape.
    pub shape: Vec<usize>,
    /// Byte offset of the data.
    pub data_offset: usize,
}

/// The text after `key:` in the header, a Python dict literal (numpy writes single quotes; the
/// format allows any literal, so double-quoted keys are read too).
fn dict_value<'a>(path: &Path, h: &'a str, key: &str) -> Result<&'a str> {
    let (i, k) = [format!("'{key}'"), format!("\"{key}\"")]
        .into_iter()
        .find_map(|k| h.find(&k).map(|i| (i, k)))
        .ok_or_else(|| IoError::format(path, "npy header", format!("no '{key}' key")))?;
    let rest = h[i + k.len()..].trim_start();
    let rest =
        rest.strip_prefix(':').ok_or_else(|| IoError::format(path, "npy header", format!("no ':' after {k}")))?;
    Ok(rest.trim_start())
}

/// Parses the header of a `.npy` file given its first bytes.
pub fn parse_header(path: &Path, bytes: &[u8]) -> Result<NpyHeader> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(IoError::format(path, "magic", "not a .npy file (missing \\x93NUMPY)"));
    }
    let (len, start) = match bytes[6] {
        1 => (usize::from(u16::from_le_bytes([bytes[8], bytes[9]])), 10),
        2 | 3 if bytes.len() >= 12 => (u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize, 12),
        v => return Err(IoError::format(path, "version", format!("unsupported .npy version {v}"))),
    };
    let h = bytes.get(start..start + len).ok_or_else(|| IoError::format(path, "npy header", "truncated header"))?;
    let h = std::str::from_utf8(h).map_err(|_| IoError::format(path, "npy header", "not text"))?;
    let descr = dict_value(path, h, "descr")?;
    let descr = [b'\'', b'"']
        .iter()
        .find_map(|&q| descr.strip_prefix(char::from(q)).and_then(|s| s.split(char::from(q)).next()))
        .ok_or_else(|| IoError::format(path, "descr", "not a quoted string (structured dtypes are not supported)"))?
        .to_string();
    let fortran_order = dict_value(path, h, "fortran_order")?.starts_with("True");
    let shape_s = dict_value(path, h, "shape")?;
    let shape_s = shape_s
        .strip_prefix('(')
        .and_then(|s| s.split(')').next())
        .ok_or_else(|| IoError::format(path, "shape", "not a tuple"))?;
    let shape = shape_s
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| IoError::format(path, "shape", format!("bad dimension {s:?}"))))
        .collect::<Result<Vec<_>>>()?;
    Ok(NpyHeader { descr, fortran_order, shape, data_offset: start + len })
}

fn decode<T, const N: usize>(raw: &[u8], big: bool, f: impl Fn([u8; N]) -> T, g: impl Fn([u8; N]) -> T) -> Vec<T> {
    raw.chunks_exact(N)
        .map(|c| {
            let mut b = [0u8; N];
            b.copy_from_slice(c);
            if big {
                g(b)
            } else {
                f(b)
            }
        })
        .collect()
}

/// Reorders a Fortran-ordered array (first numpy axis, z, fastest) into x-fastest order.
fn reorder<T: Copy>(v: Vec<T>, fortran: bool, shape: [usize; 3]) -> Vec<T> {
    if !fortran {
        return v;
    }
    let [nz, ny, nx] = shape;
    let mut out = Vec::with_capacity(v.len());
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                out.push(v[k + nz * (j + ny * i)]);
            }
        }
    }
    out
}

/// Reads a 3-D `.npy` array of shape `(nz, ny, nx)` into a volume (native dtype kept).
pub fn read_volume(path: &Path, spacing: [f64; 3], origin: [f64; 3]) -> Result<Volume> {
    let mut f = std::fs::File::open(path).map_err(|e| IoError::os(path, e))?;
    let mut bytes = Vec::new();
    f.read_to_end(&mut bytes).map_err(|e| IoError::os(path, e))?;
    let h = parse_header(path, &bytes)?;
    let shape: [usize; 3] = h.shape.as_slice().try_into().map_err(|_| {
        IoError::format(path, "shape", format!("{:?}: a volume needs 3 dimensions (nz, ny, nx)", h.shape))
    })?;
    let count = shape
        .iter()
        .try_fold(1usize, |a, &b| a.checked_mul(b))
        .ok_or_else(|| IoError::format(path, "shape", "overflows"))?;
    let (kind, big) = match h.descr.as_bytes().first() {
        Some(b'>') => (&h.descr[1..], true),
        Some(b'<' | b'|' | b'=') => (&h.descr[1..], false),
        _ => (h.descr.as_str(), false),
    };
    let size = match kind {
        "u1" | "b1" => 1,
        "u2" | "i2" => 2,
        "f4" => 4,
        "f8" => 8,
        other => {
            return Err(IoError::Unsupported {
                path: path.display().to_string(),
                reason: format!("dtype {other:?}: volumes are uint8, uint16, int16, float32 or float64"),
            })
        }
    };
    let need = count.checked_mul(size).ok_or_else(|| IoError::format(path, "shape", "overflows"))?;
    let raw = bytes.get(h.data_offset..h.data_offset + need).ok_or_else(|| {
        IoError::format(
            path,
            "data",
            format!("truncated: {} bytes for {need} expected", bytes.len().saturating_sub(h.data_offset)),
        )
    })?;
    let fo = h.fortran_order;
    let data: VolumeData = match kind {
        "u1" | "b1" => reorder(raw.to_vec(), fo, shape).into(),
        "u2" => reorder(decode(raw, big, u16::from_le_bytes, u16::from_be_bytes), fo, shape).into(),
        "i2" => reorder(decode(raw, big, i16::from_le_bytes, i16::from_be_bytes), fo, shape).into(),
        "f4" => reorder(decode(raw, big, f32::from_le_bytes, f32::from_be_bytes), fo, shape).into(),
        _ => reorder(decode(raw, big, f64::from_le_bytes, f64::from_be_bytes), fo, shape).into(),
    };
    let [nz, ny, nx] = shape;
    Volume::new(data, [nx, ny, nz], spacing, origin)
        .map_err(|error| IoError::Invalid { path: path.display().to_string(), error })
}
