//! NRRD (`.nrrd`, detached `.nhdr`): reader and writer, following the NRRD format spec
//! (teem.sourceforge.net/nrrd/format.html). Supported: dimension 3; encodings raw, gzip,
//! bzip2 and ascii; every scalar type name and alias; endianness; `space`, `space directions`
//! and `space origin` (or `spacings` alone); detached data (`data file`), `line skip` and
//! `byte skip`. Comments (`#`) and `key:=value` pairs are skipped, unknown fields ignored.
//! Orientation ([`crate::orient`]): the directions' permutation and signs are applied, and
//! anatomical spaces (`left-posterior-superior`, `left-anterior-superior`) become RAS; oblique
//! directions are an error.

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::{Path, PathBuf};

use raysplit::{Volume, VolumeData};

use crate::orient::{oriented, Affine, Orientation, Space};
use crate::samples::{checked_count, expect_end, read_samples, Scalar};
use crate::{IoError, Result};

fn scalar(path: &Path, name: &str) -> Result<Scalar> {
    Ok(match name.trim() {
        "signed char" | "int8" | "int8_t" => Scalar::I8,
        "uchar" | "unsigned char" | "uint8" | "uint8_t" => Scalar::U8,
        "short" | "short int" | "signed short" | "signed short int" | "int16" | "int16_t" => Scalar::I16,
        "ushort" | "unsigned short" | "unsigned short int" | "uint16" | "uint16_t" => Scalar::U16,
        "int" | "signed int" | "int32" | "int32_t" => Scalar::I32,
        "uint" | "unsigned int" | "uint32" | "uint32_t" => Scalar::U32,
        "longlong"
        | "long long"
        | "long long int"
        | "signed long long"
        | "signed long long int"
        | "int64"
        | "int64_t" => Scalar::I64,
        "ulonglong" | "unsigned long long" | "unsigned long long int" | "uint64" | "uint64_t" => Scalar::U64,
        "float" => Scalar::F32,
        "double" => Scalar::F64,
        other => return Err(IoError::format(path, "type", format!("unknown or unsupported NRRD type {other:?}"))),
    })
}

fn vector(path: &Path, field: &str, s: &str) -> Result<[f64; 3]> {
    let inner = s
        .trim()
        .strip_prefix('(')
        .and_then(|x| x.strip_suffix(')'))
        .ok_or_else(|| IoError::format(path, field, format!("{s:?} is not a vector like (1,0,0)")))?;
    let v: Vec<f64> = inner
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| IoError::format(path, field, format!("{s:?}: components must be numbers")))?;
    v.try_into().map_err(|_| IoError::format(path, field, format!("{s:?}: expected 3 components")))
}

/// Splits `space directions` into vectors; `none` entries (non-spatial axes) are errors here.
fn directions(path: &Path, s: &str) -> Result<Vec<[f64; 3]>> {
    let mut out = Vec::new();
    let mut rest = s.trim();
    while !rest.is_empty() {
        if rest.starts_with("none") {
            return Err(IoError::format(path, "space directions", "a non-spatial axis ('none') in a 3-D volume"));
        }
        let end = rest
            .find(')')
            .ok_or_else(|| IoError::format(path, "space directions", format!("{s:?}: unbalanced parentheses")))?;
        out.push(vector(path, "space directions", &rest[..=end])?);
        rest = rest[end + 1..].trim_start();
    }
    Ok(out)
}

/// A parsed NRRD header.
#[derive(Debug, Clone)]
pub struct Header {
    /// Element type.
    pub ty: Scalar,
    /// Sizes, x fastest.
    pub sizes: [usize; 3],
    /// Encoding name (raw, gzip, bzip2, ascii).
    pub encoding: String,
    /// Big-endian data.
    pub big_endian: bool,
    /// Index → world map (`space directions`, `space origin`, `space`).
    pub affine: Affine,
    /// Detached data file, if any.
    pub data_file: Option<PathBuf>,
    /// Lines to skip in the data file.
    pub line_skip: usize,
    /// Bytes to skip (−1: data at the end of the file, raw only).
    pub byte_skip: i64,
}

/// Parses the header from `r`, leaving it positioned at the data.
pub fn parse_header(path: &Path, r: &mut impl BufRead) -> Result<Header> {
    let mut line = String::new();
    let mut read_line = |line: &mut String| -> Result<usize> {
        line.clear();
        let mut buf = Vec::new();
        let n = r
            .take(1 << 20)
            .read_until(b'\n', &mut buf)
            .map_err(|e| IoError::format(path, "header", format!("cannot read: {e}")))?;
        *line = String::from_utf8_lossy(&buf).trim_end_matches(['\n', '\r']).to_string();
        Ok(n)
    };
    read_line(&mut line)?;
    if !line.starts_with("NRRD000") {
        return Err(IoError::format(path, "magic", "not a NRRD file (first line must be NRRD000x)"));
    }
    let mut fields: Vec<(String, String)> = Vec::new();
    loop {
        let n = read_line(&mut line)?;
        if n == 0 || line.is_empty() {
            break;
        }
        if line.starts_with('#') {
            continue;
        }
        if let Some((k, v)) = line.split_once(": ") {
            fields.push((k.trim().to_ascii_lowercase(), v.trim().to_string()));
        } else if line.contains(":=") {
            continue; // key/value pairs carry no geometry
        } else {
            return Err(IoError::format(path, "header", format!("line {line:?} is not a 'field: value' line")));
        }
        if fields.len() > 10_000 {
            return Err(IoError::format(path, "header", "too many header lines"));
        }
    }
    let get = |k: &str| fields.iter().find(|(f, _)| f == k).map(|(_, v)| v.as_str());
    let need = |k: &str| get(k).ok_or_else(|| IoError::format(path, k, "missing required field"));
    let ty = scalar(path, need("type")?)?;
    let dim: usize =
        need("dimension")?.parse().map_err(|_| IoError::format(path, "dimension", "not a whole number"))?;
    if dim != 3 {
        return Err(IoError::format(path, "dimension", format!("{dim}: only 3-D scalar volumes are supported")));
    }
    let sizes: Vec<usize> = need("sizes")?
        .split_whitespace()
        .map(str::parse)
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| IoError::format(path, "sizes", "sizes must be whole numbers"))?;
    let sizes: [usize; 3] =
        sizes.try_into().map_err(|_| IoError::format(path, "sizes", "expected 3 sizes for dimension 3"))?;
    let encoding = need("encoding")?.to_ascii_lowercase();
    let encoding = match encoding.as_str() {
        "raw" => "raw",
        "gzip" | "gz" => "gzip",
        "ascii" | "text" | "txt" => "ascii",
        "bzip2" | "bz2" => "bzip2",
        other => return Err(IoError::format(path, "encoding", format!("unknown encoding {other:?}"))),
    }
    .to_string();
    let big_endian = match get("endian") {
        Some("big") => true,
        Some("little") | None => false,
        Some(other) => return Err(IoError::format(path, "endian", format!("{other:?}: expected little or big"))),
    };
    let space = match get("space").map(str::to_ascii_lowercase).as_deref() {
        Some("right-anterior-superior" | "ras") => Space::Ras,
        Some("left-anterior-superior" | "las") => Space::Las,
        Some("left-posterior-superior" | "lps") => Space::Lps,
        Some("scanner-xyz" | "3d-right-handed" | "3d-left-handed") | None => Space::Plain,
        Some(other) => {
            return Err(IoError::format(
                path,
                "space",
                format!(
                    "{other:?}: a 3-D volume needs right-anterior-superior, left-anterior-superior, \
                     left-posterior-superior, scanner-xyz, 3D-right-handed or 3D-left-handed"
                ),
            ))
        }
    };
    let origin = match get("space origin") {
        Some(o) => vector(path, "space origin", o)?,
        None => [0.0; 3],
    };
    let affine = if let Some(d) = get("space directions") {
        let dirs = directions(path, d)?;
        let axes: [[f64; 3]; 3] = dirs.try_into().map_err(|d: Vec<_>| {
            IoError::format(path, "space directions", format!("{} vectors for 3 axes", d.len()))
        })?;
        Affine { axes, origin, space }
    } else if let Some(s) = get("spacings") {
        let v: Vec<f64> = s
            .split_whitespace()
            .map(|x| if x.eq_ignore_ascii_case("nan") { Ok(1.0) } else { x.parse() })
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| IoError::format(path, "spacings", "spacings must be numbers"))?;
        let v: [f64; 3] = v.try_into().map_err(|_| IoError::format(path, "spacings", "expected 3 spacings"))?;
        // A negative spacing is a reversed axis (NRRD format spec, "spacings").
        let axes = [[v[0], 0.0, 0.0], [0.0, v[1], 0.0], [0.0, 0.0, v[2]]];
        Affine { axes, origin, space }
    } else {
        Affine::aligned([1.0; 3], origin, space)
    };
    let data_file = get("data file").or_else(|| get("datafile")).map(|f| {
        let p = PathBuf::from(f);
        if p.is_absolute() {
            p
        } else {
            path.parent().unwrap_or(Path::new(".")).join(p)
        }
    });
    if data_file.as_ref().is_some_and(|f| f.to_string_lossy().starts_with("LIST") || f.to_string_lossy().contains('%'))
    {
        return Err(IoError::format(path, "data file", "multi-file data (LIST or format patterns) is not supported"));
    }
    let line_skip = get("line skip")
        .or_else(|| get("lineskip"))
        .map_or(Ok(0), |v| v.parse().map_err(|_| IoError::format(path, "line skip", "not a whole number")))?;
    let byte_skip = get("byte skip")
        .or_else(|| get("byteskip"))
        .map_or(Ok(0), |v| v.parse().map_err(|_| IoError::format(path, "byte skip", "not a whole number")))?;
    if byte_skip < -1 {
        return Err(IoError::format(path, "byte skip", "must be ≥ −1"));
    }
    Ok(Header { ty, sizes, encoding, big_endian, affine, data_file, line_skip, byte_skip })
}

fn read_ascii(path: &Path, r: &mut impl Read, ty: Scalar, n: usize) -> Result<VolumeData> {
    let mut text = String::new();
    r.read_to_string(&mut text).map_err(|e| IoError::format(path, "data", format!("ascii data: {e}")))?;
    let mut vals = Vec::with_capacity(n);
    for tok in text.split(|c: char| c.is_whitespace() || c == ',').filter(|t| !t.is_empty()) {
        vals.push(tok.parse::<f64>().map_err(|_| IoError::format(path, "data", format!("{tok:?} is not a number")))?);
    }
    if vals.len() != n {
        return Err(IoError::format(path, "data", format!("{} ascii values for {n} voxels", vals.len())));
    }
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    Ok(match ty {
        Scalar::U8 => vals.iter().map(|&v| v as u8).collect::<Vec<_>>().into(),
        Scalar::U16 => vals.iter().map(|&v| v as u16).collect::<Vec<_>>().into(),
        Scalar::I8 | Scalar::I16 => vals.iter().map(|&v| v as i16).collect::<Vec<_>>().into(),
        Scalar::F32 => vals.iter().map(|&v| v as f32).collect::<Vec<_>>().into(),
        _ => vals.into(),
    })
}

/// Reads voxel data described by `h` from `r` (positioned after the header or at the start
/// of a detached file).
fn read_data(path: &Path, h: &Header, mut r: Box<dyn BufRead + '_>) -> Result<VolumeData> {
    let n = checked_count(path, "sizes", h.sizes, h.ty.size())?;
    for _ in 0..h.line_skip {
        let mut l = Vec::new();
        r.read_until(b'\n', &mut l).map_err(|e| IoError::os(path, e))?;
    }
    if h.byte_skip == -1 {
        return Err(IoError::format(path, "byte skip", "byte skip -1 is only supported for detached raw data"));
    }
    std::io::copy(&mut (&mut r).take(h.byte_skip as u64), &mut std::io::sink()).map_err(|e| IoError::os(path, e))?;
    match h.encoding.as_str() {
        "raw" => {
            let data = read_samples(path, &mut r, h.ty, n, h.big_endian)?;
            expect_end(path, &mut r)?;
            Ok(data)
        }
        "gzip" => {
            let mut z = flate2::bufread::MultiGzDecoder::new(r);
            let data = read_samples(path, &mut z, h.ty, n, h.big_endian)?;
            expect_end(path, &mut z)?;
            Ok(data)
        }
        "bzip2" => {
            let mut z = bzip2::bufread::MultiBzDecoder::new(r);
            let data = read_samples(path, &mut z, h.ty, n, h.big_endian)?;
            expect_end(path, &mut z)?;
            Ok(data)
        }
        _ => read_ascii(path, &mut r, h.ty, n),
    }
}

/// Reads a `.nrrd` or `.nhdr` file.
pub fn read(path: &Path) -> Result<Volume> {
    read_oriented(path).map(|(v, _)| v)
}

/// Reads a `.nrrd` or `.nhdr` file and says how its orientation was applied.
pub fn read_oriented(path: &Path) -> Result<(Volume, Orientation)> {
    let f = File::open(path).map_err(|e| IoError::os(path, e))?;
    let mut r = BufReader::new(f);
    let h = parse_header(path, &mut r)?;
    let data = match &h.data_file {
        None => read_data(path, &h, Box::new(r))?,
        Some(df) => {
            let f = File::open(df).map_err(|e| IoError::Format {
                path: path.display().to_string(),
                field: "data file".into(),
                reason: format!("cannot open {}: {e}", df.display()),
            })?;
            let len = f.metadata().map(|m| m.len()).ok();
            let mut br = BufReader::new(f);
            if h.byte_skip == -1 && h.encoding == "raw" {
                let n = checked_count(path, "sizes", h.sizes, h.ty.size())? as u64 * h.ty.size() as u64;
                let len = len.unwrap_or(0);
                if len < n {
                    return Err(IoError::format(
                        path,
                        "data file",
                        format!("{} has {len} bytes, {n} needed", df.display()),
                    ));
                }
                std::io::copy(&mut (&mut br).take(len - n), &mut std::io::sink()).map_err(|e| IoError::os(df, e))?;
                let h0 = Header { byte_skip: 0, ..h.clone() };
                read_data(df, &h0, Box::new(br)).map_err(|e| e.via(path))?
            } else {
                read_data(df, &h, Box::new(br)).map_err(|e| e.via(path))?
            }
        }
    };
    oriented(path, "space directions", data, h.sizes, &h.affine)
}

/// Writes a volume as an attached NRRD, gzip-compressed when `gzip`.
pub fn write(path: &Path, vol: &Volume, gzip: bool, anatomical: bool) -> Result<()> {
    let ty = match vol.dtype() {
        raysplit::DType::U8 => "uint8",
        raysplit::DType::U16 => "uint16",
        raysplit::DType::I16 => "int16",
        raysplit::DType::F32 => "float",
        raysplit::DType::F64 => "double",
    };
    let [nx, ny, nz] = vol.dims();
    let s = vol.spacing();
    let o = vol.origin();
    let space = if anatomical { "space: right-anterior-superior" } else { "space dimension: 3" };
    let header = format!(
        "NRRD0004\n# written by raysplit\ntype: {ty}\ndimension: 3\n{space}\nsizes: {nx} {ny} {nz}\n\
         space directions: ({},0,0) (0,{},0) (0,0,{})\nspace origin: ({},{},{})\nkinds: domain domain domain\n\
         endian: little\nencoding: {}\n\n",
        s[0],
        s[1],
        s[2],
        o[0],
        o[1],
        o[2],
        if gzip { "gzip" } else { "raw" }
    );
    let payload: Vec<u8> = match vol.data() {
        VolumeData::U8(b) => b.voxels().to_vec(),
        VolumeData::U16(b) => b.voxels().iter().flat_map(|v| v.to_le_bytes()).collect(),
        VolumeData::I16(b) => b.voxels().iter().flat_map(|v| v.to_le_bytes()).collect(),
        VolumeData::F32(b) => b.voxels().iter().flat_map(|v| v.to_le_bytes()).collect(),
        VolumeData::F64(b) => b.voxels().iter().flat_map(|v| v.to_le_bytes()).collect(),
    };
    let mut f = std::io::BufWriter::new(File::create(path).map_err(|e| IoError::os(path, e))?);
    f.write_all(header.as_bytes()).map_err(|e| IoError::os(path, e))?;
    if gzip {
        let mut z = flate2::write::GzEncoder::new(f, flate2::Compression::default());
        z.write_all(&payload).and_then(|()| z.finish().map(|_| ())).map_err(|e| IoError::os(path, e))
    } else {
        f.write_all(&payload).and_then(|()| f.flush()).map_err(|e| IoError::os(path, e))
    }
}
