//! DICOM (PS3.3, PS3.5): a folder holding one file per slice, or one multi-frame file, read with
//! the dicom-rs crates.
//!
//! - Slices are grouped by SeriesInstanceUID; a folder with several series is an error listing
//!   them unless one is chosen (by UID or SeriesNumber). Files that are not DICOM Part 10
//!   (no `DICM` at byte 128) and `DICOMDIR` are ignored; subfolders are searched.
//! - Slices are ordered by their position along the slice normal (ImageOrientationPatient's
//!   row × column direction), not by file name or InstanceNumber. The slice step is the
//!   distance of neighbouring ImagePositionPatient; steps that differ by more than 1 % of the
//!   mean (a missing slice, a mixed series) are an error, as are two slices at one position.
//!   raysplit does not resample.
//! - RescaleSlope / RescaleIntercept are applied (Hounsfield units for CT). Integer results
//!   that fit stay integers (int16 for CT); other slopes give float32.
//! - Enhanced multi-frame files: positions, orientation, spacing and rescale from the per-frame
//!   and shared functional groups; other multi-frame files use GridFrameOffsetVector (RT Dose) or SpacingBetweenSlices.
//! - The patient frame is LPS; [`crate::orient`] makes it RAS+ and applies the axis order.
//! - Transfer syntaxes: implicit and explicit VR little endian, explicit big endian, deflate,
//!   RLE lossless, JPEG baseline/extended/lossless and JPEG 2000; others (JPEG-LS, JPEG XL,
//!   video) are an error naming the transfer syntax.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use dicom_dictionary_std::tags;
use dicom_object::{InMemDicomObject, OpenFileOptions};
use dicom_pixeldata::PixelDecoder;
use dicom_transfer_syntax_registry::TransferSyntaxIndex;
use rayon::prelude::*;
use raysplit::{Volume, VolumeData};

use crate::orient::{oriented, Affine, Orientation, Space};
use crate::{IoError, Result};

/// True when `path` is a DICOM Part 10 file (`DICM` after the 128-byte preamble).
pub fn is_dicom_file(path: &Path) -> bool {
    let mut head = [0u8; 132];
    std::fs::File::open(path).and_then(|mut f| f.read_exact(&mut head)).is_ok() && &head[128..] == b"DICM"
}

/// One image plane: a file, or a frame of a multi-frame file.
#[derive(Debug, Clone)]
struct Plane {
    file: usize,
    frame: u32,
    position: [f64; 3],
    orientation: [f64; 6],
    /// Row spacing (between rows), column spacing (between columns), PS3.3 C.7.6.2.1.1.
    pixel_spacing: [f64; 2],
    slope: f64,
    intercept: f64,
}

/// What one file says about itself (read up to the pixel data).
#[derive(Debug, Clone)]
struct Header {
    path: PathBuf,
    series_uid: String,
    series_number: Option<i64>,
    description: String,
    modality: String,
    rows: u32,
    cols: u32,
    samples: u16,
    bits_allocated: u16,
    bits_stored: u16,
    signed: bool,
    transfer_syntax: String,
    planes: Vec<Plane>,
}

fn format_err(path: &Path, field: &str, reason: impl Into<String>) -> IoError {
    IoError::format(path, field, reason)
}

fn text(obj: &InMemDicomObject, tag: dicom_object::Tag) -> Option<String> {
    obj.element_opt(tag).ok().flatten().and_then(|e| e.to_str().ok()).map(|s| s.trim().to_string())
}

fn floats(obj: &InMemDicomObject, tag: dicom_object::Tag) -> Option<Vec<f64>> {
    obj.element_opt(tag).ok().flatten().and_then(|e| e.to_multi_float64().ok())
}

fn int(obj: &InMemDicomObject, tag: dicom_object::Tag) -> Option<i64> {
    obj.element_opt(tag).ok().flatten().and_then(|e| e.to_int::<i64>().ok())
}

/// The first item of sequence `seq` in `obj`.
fn item(obj: &InMemDicomObject, seq: dicom_object::Tag) -> Option<&InMemDicomObject> {
    obj.element_opt(seq).ok().flatten().and_then(|e| e.items()).and_then(|items| items.first())
}

fn fixed<const N: usize>(path: &Path, name: &str, v: Option<Vec<f64>>) -> Result<[f64; N]> {
    let v = v.ok_or_else(|| format_err(path, name, "missing (needed to place the slices)"))?;
    let a: [f64; N] =
        v.clone().try_into().map_err(|_| format_err(path, name, format!("{v:?}: {N} numbers expected")))?;
    if a.iter().any(|x| !x.is_finite()) {
        return Err(format_err(path, name, format!("{v:?} is not finite")));
    }
    Ok(a)
}

fn read_header(path: &Path, file: usize) -> Result<Header> {
    let obj = OpenFileOptions::new()
        .read_until(tags::PIXEL_DATA)
        .open_file(path)
        .map_err(|e| format_err(path, "DICOM", format!("cannot read: {e}")))?;
    let transfer_syntax = obj.meta().transfer_syntax().trim_end_matches('\0').to_string();
    let need_int = |tag, name: &str| int(&obj, tag).ok_or_else(|| format_err(path, name, "missing"));
    let rows = u32::try_from(need_int(tags::ROWS, "Rows")?).map_err(|_| format_err(path, "Rows", "out of range"))?;
    let cols =
        u32::try_from(need_int(tags::COLUMNS, "Columns")?).map_err(|_| format_err(path, "Columns", "out of range"))?;
    let samples = u16::try_from(int(&obj, tags::SAMPLES_PER_PIXEL).unwrap_or(1)).unwrap_or(0);
    let bits_allocated = u16::try_from(need_int(tags::BITS_ALLOCATED, "BitsAllocated")?).unwrap_or(0);
    let bits_stored = u16::try_from(int(&obj, tags::BITS_STORED).unwrap_or(i64::from(bits_allocated))).unwrap_or(0);
    let signed = int(&obj, tags::PIXEL_REPRESENTATION).unwrap_or(0) == 1;
    let frames = u32::try_from(int(&obj, tags::NUMBER_OF_FRAMES).unwrap_or(1).max(1)).unwrap_or(1);

    // Functional groups (enhanced multi-frame): a frame's own item, then the shared one, then
    // the top level.
    let shared = item(&obj, tags::SHARED_FUNCTIONAL_GROUPS_SEQUENCE);
    let per_frame: Vec<&InMemDicomObject> = obj
        .element_opt(tags::PER_FRAME_FUNCTIONAL_GROUPS_SEQUENCE)
        .ok()
        .flatten()
        .and_then(|e| e.items())
        .map(|items| items.iter().collect())
        .unwrap_or_default();
    let lookup = |frame: usize, seq, tag| {
        per_frame
            .get(frame)
            .and_then(|f| item(f, seq))
            .and_then(|i| floats(i, tag))
            .or_else(|| shared.and_then(|s| item(s, seq)).and_then(|i| floats(i, tag)))
            .or_else(|| floats(&obj, tag))
    };
    let mut planes = Vec::new();
    let top_position = floats(&obj, tags::IMAGE_POSITION_PATIENT);
    for f in 0..frames as usize {
        let orientation: [f64; 6] = fixed(
            path,
            "ImageOrientationPatient",
            lookup(f, tags::PLANE_ORIENTATION_SEQUENCE, tags::IMAGE_ORIENTATION_PATIENT),
        )?;
        let pixel_spacing: [f64; 2] =
            fixed(path, "PixelSpacing", lookup(f, tags::PIXEL_MEASURES_SEQUENCE, tags::PIXEL_SPACING))?;
        // RT Dose stores its scale as DoseGridScaling (PS3.3 C.8.8.3).
        let slope = lookup(f, tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE, tags::RESCALE_SLOPE)
            .or_else(|| floats(&obj, tags::DOSE_GRID_SCALING))
            .and_then(|v| v.first().copied())
            .unwrap_or(1.0);
        let intercept = lookup(f, tags::PIXEL_VALUE_TRANSFORMATION_SEQUENCE, tags::RESCALE_INTERCEPT)
            .and_then(|v| v.first().copied())
            .unwrap_or(0.0);
        if !(slope.is_finite() && intercept.is_finite() && slope != 0.0) {
            return Err(format_err(path, "RescaleSlope/RescaleIntercept", format!("{slope}, {intercept}")));
        }
        let own = per_frame.get(f).and_then(|i| item(i, tags::PLANE_POSITION_SEQUENCE));
        let position = match own.and_then(|i| floats(i, tags::IMAGE_POSITION_PATIENT)) {
            Some(p) => fixed(path, "ImagePositionPatient", Some(p))?,
            None if frames == 1 => fixed(path, "ImagePositionPatient", top_position.clone())?,
            None => {
                // A multi-frame file without per-frame positions: frames lie along the normal at
                // GridFrameOffsetVector's offsets (RT Dose, PS3.3 C.8.8.3.2) or SpacingBetweenSlices apart.
                let p0: [f64; 3] = fixed(path, "ImagePositionPatient", top_position.clone())?;
                #[allow(clippy::cast_precision_loss)]
                let d = match floats(&obj, tags::GRID_FRAME_OFFSET_VECTOR) {
                    Some(offsets) if offsets.len() == frames as usize => offsets[f],
                    Some(offsets) => {
                        return Err(format_err(
                            path,
                            "GridFrameOffsetVector",
                            format!("{} offsets for {frames} frames", offsets.len()),
                        ))
                    }
                    None => {
                        let step = floats(&obj, tags::SPACING_BETWEEN_SLICES)
                            .and_then(|v| v.first().copied())
                            .filter(|s| s.is_finite() && *s != 0.0)
                            .ok_or_else(|| {
                                format_err(
                                    path,
                                    "SpacingBetweenSlices",
                                    "a multi-frame file without per-frame positions needs the slice spacing",
                                )
                            })?;
                        step * f as f64
                    }
                };
                let n = normal(&orientation);
                [p0[0] + d * n[0], p0[1] + d * n[1], p0[2] + d * n[2]]
            }
        };
        #[allow(clippy::cast_possible_truncation)]
        planes.push(Plane { file, frame: f as u32, position, orientation, pixel_spacing, slope, intercept });
    }
    Ok(Header {
        path: path.to_path_buf(),
        series_uid: text(&obj, tags::SERIES_INSTANCE_UID).unwrap_or_default(),
        series_number: int(&obj, tags::SERIES_NUMBER),
        description: text(&obj, tags::SERIES_DESCRIPTION).unwrap_or_default(),
        modality: text(&obj, tags::MODALITY).unwrap_or_default(),
        rows,
        cols,
        samples,
        bits_allocated,
        bits_stored,
        signed,
        transfer_syntax,
        planes,
    })
}

/// An error with its causes ("a: b: c"), since the decoders' top-level messages are generic.
fn chain(e: &dyn std::error::Error) -> String {
    let mut out = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        let s = c.to_string();
        if !out.contains(&s) {
            out = format!("{out}: {s}");
        }
        cause = c.source();
    }
    out
}

fn normal(o: &[f64; 6]) -> [f64; 3] {
    let (r, c) = ([o[0], o[1], o[2]], [o[3], o[4], o[5]]);
    [r[1] * c[2] - r[2] * c[1], r[2] * c[0] - r[0] * c[2], r[0] * c[1] - r[1] * c[0]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// The DICOM files under `dir` (subfolders too, at most 8 deep), sorted by path.
fn dicom_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut out = Vec::new();
    let mut stack = vec![(dir.to_path_buf(), 0)];
    while let Some((d, depth)) = stack.pop() {
        let entries = std::fs::read_dir(&d).map_err(|e| IoError::os(&d, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| IoError::os(&d, e))?;
            let p = entry.path();
            let name = entry.file_name().to_string_lossy().to_string();
            if name.starts_with('.') || name.eq_ignore_ascii_case("DICOMDIR") {
                continue;
            }
            if p.is_dir() {
                if depth < 8 {
                    stack.push((p, depth + 1));
                }
            } else if is_dicom_file(&p) {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Reads a DICOM series: `path` is a folder (one series, or the one `series` names by
/// SeriesInstanceUID or SeriesNumber) or a multi-frame file.
pub fn read_oriented(path: &Path, series: Option<&str>) -> Result<(Volume, Orientation)> {
    let files = if path.is_dir() {
        let files = dicom_files(path)?;
        if files.is_empty() {
            return Err(IoError::Unsupported {
                path: path.display().to_string(),
                reason: "no DICOM files in this folder (a DICOM Part 10 file has 'DICM' at byte 128); \
                         a folder is read as a DICOM series"
                    .into(),
            });
        }
        files
    } else {
        vec![path.to_path_buf()]
    };
    let headers: Vec<Header> = files.par_iter().enumerate().map(|(i, p)| read_header(p, i)).collect::<Result<_>>()?;
    let mut by_series: BTreeMap<&str, Vec<&Header>> = BTreeMap::new();
    for h in &headers {
        by_series.entry(h.series_uid.as_str()).or_default().push(h);
    }
    let chosen: Vec<&Header> = match series {
        Some(want) => {
            let hits: Vec<&str> = by_series
                .iter()
                .filter(|(uid, hs)| **uid == want || hs[0].series_number.is_some_and(|n| n.to_string() == want))
                .map(|(uid, _)| *uid)
                .collect();
            match hits.as_slice() {
                [uid] => by_series[uid].clone(),
                [] => {
                    return Err(format_err(
                        path,
                        "series",
                        format!("no series {want:?} here; {}", series_list(&by_series)),
                    ))
                }
                _ => {
                    return Err(format_err(
                        path,
                        "series",
                        format!(
                            "{want:?} matches several series; give the SeriesInstanceUID. {}",
                            series_list(&by_series)
                        ),
                    ))
                }
            }
        }
        None if by_series.len() == 1 => headers.iter().collect(),
        None => {
            return Err(format_err(
                path,
                "series",
                format!(
                    "this folder holds {} series; choose one by SeriesInstanceUID or SeriesNumber \
                     (--series on the command line, series= in Python, \"series\" in a scene's volume). {}",
                    by_series.len(),
                    series_list(&by_series)
                ),
            ))
        }
    };
    assemble(path, &chosen)
}

fn series_list(by_series: &BTreeMap<&str, Vec<&Header>>) -> String {
    let rows: Vec<String> = by_series
        .iter()
        .map(|(uid, hs)| {
            let h = hs[0];
            let planes: usize = hs.iter().map(|h| h.planes.len()).sum();
            let number = h.series_number.map_or_else(|| "-".to_string(), |n| n.to_string());
            format!("SeriesNumber {number}, {} {:?}, {planes} slices, UID {uid}", h.modality, h.description)
        })
        .collect();
    format!("Series: {}", rows.join("; "))
}

fn assemble(path: &Path, headers: &[&Header]) -> Result<(Volume, Orientation)> {
    let first = headers[0];
    for h in headers {
        let same = (h.rows, h.cols, h.samples, h.bits_allocated, h.bits_stored, h.signed)
            == (first.rows, first.cols, first.samples, first.bits_allocated, first.bits_stored, first.signed);
        if !same {
            return Err(format_err(
                &h.path,
                "Rows/Columns/BitsAllocated",
                format!(
                    "{}×{} pixels of {} bits, but {} has {}×{} of {} bits: the slices of one volume must match",
                    h.cols,
                    h.rows,
                    h.bits_allocated,
                    first.path.display(),
                    first.cols,
                    first.rows,
                    first.bits_allocated
                ),
            ));
        }
    }
    if first.samples != 1 {
        return Err(format_err(
            &first.path,
            "SamplesPerPixel",
            format!("{} samples per pixel (colour images): only greyscale volumes are supported", first.samples),
        ));
    }
    if !matches!(first.bits_allocated, 8 | 16 | 32) {
        return Err(format_err(
            &first.path,
            "BitsAllocated",
            format!("{}: 8, 16 or 32 supported", first.bits_allocated),
        ));
    }
    let mut planes: Vec<&Plane> = headers.iter().flat_map(|h| &h.planes).collect();
    if planes.len() < 2 {
        return Err(format_err(
            path,
            "slices",
            "one image plane: a volume needs at least 2 slices (point at the folder that holds the series)",
        ));
    }
    let o = planes[0].orientation;
    let ps = planes[0].pixel_spacing;
    for p in &planes {
        let off = (0..6).map(|i| (p.orientation[i] - o[i]).abs()).fold(0.0, f64::max);
        if off > 1e-4 || (0..2).any(|i| (p.pixel_spacing[i] - ps[i]).abs() > 1e-4 * ps[i].abs()) {
            return Err(format_err(
                &headers.iter().find(|h| !h.planes.is_empty() && h.planes[0].file == p.file).unwrap_or(&first).path,
                "ImageOrientationPatient/PixelSpacing",
                format!(
                    "{:?} / {:?} differs from {:?} / {:?} of {}: the series mixes orientations (a localizer?)",
                    p.orientation,
                    p.pixel_spacing,
                    o,
                    ps,
                    first.path.display()
                ),
            ));
        }
    }
    let n = normal(&o);
    planes.sort_by(|a, b| dot(a.position, n).total_cmp(&dot(b.position, n)));
    let name = |p: &Plane| {
        let f = &headers.iter().find(|h| h.planes[0].file == p.file).unwrap_or(&first).path;
        if p.frame > 0 || headers.len() == 1 {
            format!("{} frame {}", f.display(), p.frame + 1)
        } else {
            f.display().to_string()
        }
    };
    let steps: Vec<f64> = planes.windows(2).map(|w| dot(w[1].position, n) - dot(w[0].position, n)).collect();
    #[allow(clippy::cast_precision_loss)]
    let mean = steps.iter().sum::<f64>() / steps.len() as f64;
    if let Some(i) = steps.iter().position(|&s| s.abs() < 1e-6 * mean.abs().max(1e-9)) {
        return Err(format_err(
            path,
            "ImagePositionPatient",
            format!(
                "{} and {} lie at the same position: the series holds several volumes (echoes, phases, \
                 time points); split it into one folder per volume",
                name(planes[i]),
                name(planes[i + 1])
            ),
        ));
    }
    let (lo, hi) = steps.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(l, h), &s| (l.min(s), h.max(s)));
    if hi - lo > 0.01 * mean {
        let worst =
            steps.iter().position(|&s| (s - mean).abs() >= ((lo - mean).abs()).max((hi - mean).abs())).unwrap_or(0);
        return Err(format_err(
            path,
            "ImagePositionPatient",
            format!(
                "uneven slice spacing: steps from {lo:.4} to {hi:.4} mm (mean {mean:.4}), e.g. {:.4} mm between {} \
                 and {}; a missing slice? raysplit does not resample",
                steps[worst],
                name(planes[worst]),
                name(planes[worst + 1])
            ),
        ));
    }
    let (p0, pl) = (planes[0].position, planes[planes.len() - 1].position);
    #[allow(clippy::cast_precision_loss)]
    let k = (planes.len() - 1) as f64;
    let axes = [
        [o[0] * ps[1], o[1] * ps[1], o[2] * ps[1]],
        [o[3] * ps[0], o[4] * ps[0], o[5] * ps[0]],
        [(pl[0] - p0[0]) / k, (pl[1] - p0[1]) / k, (pl[2] - p0[2]) / k],
    ];
    let affine = Affine { axes, origin: p0, space: Space::Lps };
    let data = pixels(headers, &planes)?;
    let dims = [first.cols as usize, first.rows as usize, planes.len()];
    oriented(path, "ImageOrientationPatient/ImagePositionPatient", data, dims, &affine)
}

/// The volume's dtype: stored values that need no rescale keep theirs; an integral rescale
/// (CT's slope 1, intercept −1024) gives int16 or uint16 when the values fit — tried on the
/// decoded values, since a signed 16-bit range shifted by −1024 need not fit while the scan
/// does; anything else float32 (float64 when integers beyond 2^24 would round).
fn pixels(headers: &[&Header], planes: &[&Plane]) -> Result<VolumeData> {
    let h = headers[0];
    let per = h.rows as usize * h.cols as usize;
    let n =
        crate::samples::checked_count(&h.path, "Rows/Columns", [h.cols as usize, h.rows as usize, planes.len()], 8)?;
    let slots: BTreeMap<(usize, u32), usize> = planes.iter().enumerate().map(|(i, p)| ((p.file, p.frame), i)).collect();
    let bits = h.bits_stored.clamp(1, 32);
    let identity = planes.iter().all(|p| p.slope == 1.0 && p.intercept == 0.0);
    let integral = planes.iter().all(|p| p.slope.fract() == 0.0 && p.intercept.fract() == 0.0);
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    {
        if identity && !h.signed && bits <= 8 {
            return Ok(whole(h, fill(headers, &slots, per, n, |v| Some(v as u8))?)?.into());
        }
        if identity && !h.signed && bits <= 16 {
            return Ok(whole(h, fill(headers, &slots, per, n, |v| Some(v as u16))?)?.into());
        }
        if integral {
            let i16_range = f64::from(i16::MIN)..=f64::from(i16::MAX);
            if let Some(v) = fill(headers, &slots, per, n, |v| i16_range.contains(&v).then_some(v as i16))? {
                return Ok(v.into());
            }
            let u16_range = 0.0..=f64::from(u16::MAX);
            if let Some(v) = fill(headers, &slots, per, n, |v| u16_range.contains(&v).then_some(v as u16))? {
                return Ok(v.into());
            }
            let reach = planes.iter().map(|p| p.slope.abs() * 2f64.powi(i32::from(bits)) + p.intercept.abs());
            if reach.fold(0.0, f64::max) > f64::from(1u32 << 24) {
                return Ok(whole(h, fill(headers, &slots, per, n, Some)?)?.into());
            }
        }
        Ok(whole(h, fill(headers, &slots, per, n, |v| Some(v as f32))?)?.into())
    }
}

/// The result of a [`fill`] whose conversion accepts every value.
fn whole<T>(h: &Header, v: Option<Vec<T>>) -> Result<Vec<T>> {
    v.ok_or_else(|| format_err(&h.path, "PixelData", "a decoded value could not be converted"))
}

/// One output slice waiting for its frame: (frame, slope, intercept, slice).
type Slot<'a, T> = (u32, f64, f64, &'a mut [T]);

/// Decodes the files in parallel straight into their slices of the output (no second copy of
/// the volume), rescaled and converted by `conv`; `None` when `conv` refuses a value (it does
/// not fit the dtype tried).
fn fill<T: Copy + Default + Send>(
    headers: &[&Header],
    slots: &BTreeMap<(usize, u32), usize>,
    per: usize,
    n: usize,
    conv: impl Fn(f64) -> Option<T> + Sync,
) -> Result<Option<Vec<T>>> {
    use std::sync::atomic::{AtomicBool, Ordering};
    let mut out = vec![T::default(); n];
    let mut bufs: Vec<Option<&mut [T]>> = out.chunks_mut(per).map(Some).collect();
    let jobs: Vec<(&Header, Vec<Slot<'_, T>>)> = headers
        .iter()
        .map(|hd| {
            let frames = hd
                .planes
                .iter()
                .filter_map(|p| {
                    let slot = *slots.get(&(p.file, p.frame))?;
                    Some((p.frame, p.slope, p.intercept, bufs[slot].take()?))
                })
                .collect();
            (*hd, frames)
        })
        .collect();
    let refused = AtomicBool::new(false);
    jobs.into_par_iter().try_for_each(|(hd, mut frames)| {
        if refused.load(Ordering::Relaxed) {
            return Ok(());
        }
        decode_file(hd, |frame, raw| {
            if let Some((_, slope, inter, buf)) = frames.iter_mut().find(|f| f.0 == frame) {
                for (o, &v) in buf.iter_mut().zip(raw) {
                    match conv(v * *slope + *inter) {
                        Some(x) => *o = x,
                        None => refused.store(true, Ordering::Relaxed),
                    }
                }
            }
        })
    })?;
    Ok((!refused.into_inner()).then_some(out))
}

/// Decodes `hd`'s pixel data and hands each frame's stored values (sign-extended from
/// BitsStored) to `sink`.
fn decode_file(hd: &Header, mut sink: impl FnMut(u32, &[f64])) -> Result<()> {
    let obj =
        dicom_object::open_file(&hd.path).map_err(|e| format_err(&hd.path, "DICOM", format!("cannot read: {e}")))?;
    let decoded = obj.decode_pixel_data().map_err(|e| {
        let ts = dicom_transfer_syntax_registry::TransferSyntaxRegistry
            .get(&hd.transfer_syntax)
            .map_or_else(|| "an unknown transfer syntax".to_string(), |t| t.name().to_string());
        format_err(
            &hd.path,
            "PixelData",
            format!("cannot decode pixel data in {ts} ({}): {}", hd.transfer_syntax, chain(&e)),
        )
    })?;
    let per = hd.rows as usize * hd.cols as usize;
    let bytes = usize::from(hd.bits_allocated / 8);
    let bits = u32::from(hd.bits_stored.clamp(1, hd.bits_allocated));
    let mask: u64 = if bits >= 64 { u64::MAX } else { (1u64 << bits) - 1 };
    let sign_bit = 1u64 << (bits - 1);
    let mut raw = vec![0f64; per];
    for f in 0..hd.planes.len() {
        #[allow(clippy::cast_possible_truncation)]
        let data = decoded
            .frame_data(f as u32)
            .map_err(|e| format_err(&hd.path, "PixelData", format!("frame {} of {}: {e}", f + 1, hd.planes.len())))?;
        if data.len() < per * bytes {
            return Err(format_err(
                &hd.path,
                "PixelData",
                format!("{} bytes for a {}×{} frame of {} bytes per pixel", data.len(), hd.cols, hd.rows, bytes),
            ));
        }
        for (o, c) in raw.iter_mut().zip(data.chunks_exact(bytes)) {
            let mut v = 0u64;
            for (i, b) in c.iter().enumerate() {
                v |= u64::from(*b) << (8 * i);
            }
            v &= mask;
            #[allow(clippy::cast_precision_loss, clippy::cast_possible_wrap)]
            {
                *o = if hd.signed && v & sign_bit != 0 { (v as i64 - (1i64 << bits)) as f64 } else { v as f64 };
            }
        }
        #[allow(clippy::cast_possible_truncation)]
        sink(f as u32, &raw);
    }
    Ok(())
}
