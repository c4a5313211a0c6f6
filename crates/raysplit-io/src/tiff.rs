//! Multi-page TIFF (and BigTIFF, OME-TIFF, ImageJ hyperstacks of one channel) as volumes:
//! each page one z slice, in its native dtype. Spacing from OME-XML `PhysicalSizeX/Y/Z`, else
//! ImageJ's `spacing=` (z) with the X/YResolution tags (pixels per unit), else 1.

use std::path::Path;

use raysplit::{Volume, VolumeData};
use tiff::decoder::{Decoder, DecodingResult, Limits};
use tiff::tags::Tag;
use tiff::ColorType;

use crate::{IoError, Result};

/// Reads a TIFF stack.
pub fn read(path: &Path) -> Result<Volume> {
    let file = std::fs::File::open(path).map_err(|e| IoError::os(path, e))?;
    let bad = |what: &str, e: tiff::TiffError| IoError::format(path, what, e.to_string());
    let mut d =
        Decoder::new(std::io::BufReader::new(file)).map_err(|e| bad("tiff", e))?.with_limits(Limits::unlimited());
    let (w, h) = d.dimensions().map_err(|e| bad("tiff", e))?;
    let first_type = d.colortype().map_err(|e| bad("tiff", e))?;
    if !matches!(first_type, ColorType::Gray(_)) {
        return Err(IoError::format(
            path,
            "tiff",
            format!("pages are {first_type:?}: a volume needs one channel (greyscale pages)"),
        ));
    }
    let description = d.get_tag_ascii_string(Tag::ImageDescription).unwrap_or_default();
    let resolution = |d: &mut Decoder<_>, tag| match d.find_tag(tag) {
        Ok(Some(tiff::decoder::ifd::Value::Rational(n, q))) if n > 0 && q > 0 => Some(f64::from(q) / f64::from(n)),
        _ => None,
    };
    let (rx, ry) = (resolution(&mut d, Tag::XResolution), resolution(&mut d, Tag::YResolution));
    let mut pages: Vec<DecodingResult> = Vec::new();
    loop {
        let page = pages.len();
        let (pw, ph) = d.dimensions().map_err(|e| bad("tiff", e))?;
        let ct = d.colortype().map_err(|e| bad("tiff", e))?;
        if (pw, ph) != (w, h) || ct != first_type {
            return Err(IoError::format(
                path,
                "tiff",
                format!("page {page} is {pw}×{ph} {ct:?}, page 0 {w}×{h} {first_type:?}: a stack needs equal pages"),
            ));
        }
        pages.push(d.read_image().map_err(|e| bad(&format!("page {page}"), e))?);
        if !d.more_images() {
            break;
        }
        d.next_image().map_err(|e| bad(&format!("page {}", page + 1), e))?;
    }
    let (nx, ny, nz) = (w as usize, h as usize, pages.len());
    if nx < 2 || ny < 2 || nz < 2 {
        return Err(IoError::format(
            path,
            "tiff",
            format!("{nx}×{ny} pixels × {nz} pages: a volume needs at least 2 along each axis"),
        ));
    }
    let data = join(pages);
    let spacing = spacing(&description, rx, ry);
    Volume::new(data, [nx, ny, nz], spacing, [0.0; 3])
        .map_err(|error| IoError::Invalid { path: path.display().to_string(), error })
}

/// The pages as one array: native dtypes kept, int8 widened to int16 and wider integers to
/// float64 (as the other readers do).
fn join(pages: Vec<DecodingResult>) -> VolumeData {
    fn cat<T: Clone>(pages: Vec<Vec<T>>) -> Vec<T> {
        pages.concat()
    }
    macro_rules! all {
        ($v:ident) => {
            pages
                .into_iter()
                .filter_map(|p| if let DecodingResult::$v(x) = p { Some(x) } else { None })
                .collect::<Vec<_>>()
        };
    }
    #[allow(clippy::cast_precision_loss)]
    match &pages[0] {
        DecodingResult::U8(_) => cat(all!(U8)).into(),
        DecodingResult::U16(_) => cat(all!(U16)).into(),
        DecodingResult::I16(_) => cat(all!(I16)).into(),
        DecodingResult::F32(_) => cat(all!(F32)).into(),
        DecodingResult::F64(_) => cat(all!(F64)).into(),
        DecodingResult::I8(_) => cat(all!(I8)).into_iter().map(i16::from).collect::<Vec<_>>().into(),
        DecodingResult::U32(_) => cat(all!(U32)).into_iter().map(f64::from).collect::<Vec<_>>().into(),
        DecodingResult::I32(_) => cat(all!(I32)).into_iter().map(f64::from).collect::<Vec<_>>().into(),
        DecodingResult::U64(_) => cat(all!(U64)).into_iter().map(|x| x as f64).collect::<Vec<_>>().into(),
        DecodingResult::I64(_) => cat(all!(I64)).into_iter().map(|x| x as f64).collect::<Vec<_>>().into(),
    }
}

/// The value of `key="…"` (or `key='…'`) in XML text.
fn xml_attr(text: &str, key: &str) -> Option<f64> {
    let at = text.find(&format!("{key}="))? + key.len() + 1;
    let rest = &text[at..];
    let quote = rest.chars().next()?;
    let rest = &rest[1..];
    rest[..rest.find(quote)?].trim().parse().ok()
}

/// Spacing (x, y, z): OME-XML physical sizes, else ImageJ's `spacing=` and the resolution tags.
fn spacing(description: &str, rx: Option<f64>, ry: Option<f64>) -> [f64; 3] {
    let ok = |v: Option<f64>| v.filter(|s| s.is_finite() && *s > 0.0);
    if description.contains("<OME") {
        let get = |k| ok(xml_attr(description, k)).unwrap_or(1.0);
        return [get("PhysicalSizeX"), get("PhysicalSizeY"), get("PhysicalSizeZ")];
    }
    let imagej_z =
        description.lines().find_map(|l| l.strip_prefix("spacing=")).and_then(|v| v.trim().parse::<f64>().ok());
    if description.starts_with("ImageJ=") {
        return [ok(rx).unwrap_or(1.0), ok(ry).unwrap_or(1.0), ok(imagej_z).unwrap_or(1.0)];
    }
    [1.0; 3]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spacing_from_ome_and_imagej_metadata() {
        let ome = r#"<?xml version="1.0"?><OME><Image><Pixels PhysicalSizeX="0.25" PhysicalSizeY='0.5' PhysicalSizeZ="2.0" SizeZ="4"/></Image></OME>"#;
        assert_eq!(spacing(ome, Some(9.0), None), [0.25, 0.5, 2.0]);
        let ij = "ImageJ=1.11a\nimages=4\nslices=4\nunit=micron\nspacing=2.5\n";
        assert_eq!(spacing(ij, Some(0.5), Some(0.25)), [0.5, 0.25, 2.5]);
        assert_eq!(spacing("just a description", Some(0.5), Some(0.5)), [1.0; 3]);
        assert_eq!(spacing(r#"<OME PhysicalSizeX="-1"/>"#, None, None), [1.0; 3]);
    }
}
