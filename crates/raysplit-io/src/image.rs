//! Image writers: premultiplied linear RGBA composited over a background and sRGB-encoded for
//! PNG (8 or 16 bit), or kept as float32 `.npy` (H, W, 4).

use std::path::Path;

use raysplit::Image;

use crate::{IoError, Result};

/// The output formats, chosen by file extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageFormat {
    /// 8-bit sRGB PNG (`.png`).
    Png8,
    /// 16-bit sRGB PNG (`.png16`, or `.png` with an explicit request).
    Png16,
    /// float32 `.npy`, premultiplied linear RGBA.
    Npy,
}

impl ImageFormat {
    /// The format for a path's extension: `.png` → 8-bit, `.npy` → float.
    pub fn from_path(path: &Path) -> Result<Self> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("png") => Ok(ImageFormat::Png8),
            Some("npy") => Ok(ImageFormat::Npy),
            other => Err(IoError::Unsupported {
                path: path.display().to_string(),
                reason: match other {
                    Some(e) => format!("unknown image extension \".{e}\"; use .png or .npy"),
                    None => "no image extension; use .png or .npy".to_string(),
                },
            }),
        }
    }
}

/// Linear → sRGB transfer (IEC 61966-2-1).
pub fn linear_to_srgb(x: f64) -> f64 {
    let x = x.clamp(0.0, 1.0);
    if x <= 0.003_130_8 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    }
}

/// Composites premultiplied RGBA over a linear background colour: `C + (1 − α)·bg`.
pub fn composite(img: &Image, background: [f64; 3]) -> Vec<[f64; 3]> {
    img.data
        .chunks_exact(4)
        .map(|p| std::array::from_fn(|c| f64::from(p[c]) + (1.0 - f64::from(p[3])) * background[c]))
        .collect()
}

/// 8-bit sRGB RGB (H × W × 3), composited over `background` (linear RGB).
pub fn to_srgb8(img: &Image, background: [f64; 3]) -> Vec<u8> {
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    composite(img, background).iter().flat_map(|p| p.map(|x| (linear_to_srgb(x) * 255.0).round() as u8)).collect()
}

/// 16-bit sRGB RGB (H × W × 3), composited over `background`.
pub fn to_srgb16(img: &Image, background: [f64; 3]) -> Vec<u16> {
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    composite(img, background).iter().flat_map(|p| p.map(|x| (linear_to_srgb(x) * 65535.0).round() as u16)).collect()
}

/// The PNG text chunk keyword that carries a scene (`raysplit render SHOT.png` reads it back).
pub const SCENE_KEYWORD: &str = "raysplit-scene";

/// Straight (not premultiplied) sRGB colour and linear alpha per pixel, each in [0, 1]: what
/// a PNG with alpha holds. A fully transparent pixel is black.
pub fn straight_srgba(img: &Image) -> Vec<[f64; 4]> {
    img.data
        .chunks_exact(4)
        .map(|p| {
            let a = f64::from(p[3]).clamp(0.0, 1.0);
            let c = |x: f32| if a > 0.0 { linear_to_srgb(f64::from(x) / a) } else { 0.0 };
            [c(p[0]), c(p[1]), c(p[2]), a]
        })
        .collect()
}

/// Encodes `img` as an 8- or 16-bit sRGB PNG composited over `background`, or with an alpha
/// channel when `background` is `None` (transparent), with text chunks `(keyword, text)`
/// before the image data (tEXt where the text is ASCII, else iTXt). `fast` trades size for
/// encoding time (the viewer's frames).
pub fn encode_png(
    img: &Image,
    sixteen: bool,
    background: Option<[f64; 3]>,
    text: &[(&str, &str)],
    fast: bool,
) -> std::result::Result<Vec<u8>, String> {
    #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
    let bytes: Vec<u8> = match (background, sixteen) {
        (Some(bg), true) => to_srgb16(img, bg).iter().flat_map(|v| v.to_be_bytes()).collect(),
        (Some(bg), false) => to_srgb8(img, bg),
        (None, true) => {
            straight_srgba(img).iter().flatten().flat_map(|x| ((x * 65535.0).round() as u16).to_be_bytes()).collect()
        }
        (None, false) => straight_srgba(img).iter().flatten().map(|x| (x * 255.0).round() as u8).collect(),
    };
    let color = if background.is_some() { png::ColorType::Rgb } else { png::ColorType::Rgba };
    encode_samples(&bytes, img.width, img.height, color, sixteen, text, fast)
}

/// Encodes sRGB samples (8-bit, or 16-bit big-endian when `sixteen`) of `color` as a PNG with
/// text chunks `(keyword, text)` before the image data (tEXt where ASCII, else iTXt).
pub fn encode_samples(
    bytes: &[u8],
    width: usize,
    height: usize,
    color: png::ColorType,
    sixteen: bool,
    text: &[(&str, &str)],
    fast: bool,
) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(bytes.len() / 2 + 1024);
    #[allow(clippy::cast_possible_truncation)]
    let mut enc = png::Encoder::new(&mut out, width as u32, height as u32);
    enc.set_color(color);
    enc.set_depth(if sixteen { png::BitDepth::Sixteen } else { png::BitDepth::Eight });
    enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
    if fast {
        enc.set_compression(png::Compression::Fast);
    }
    for (k, t) in text {
        let r = if t.is_ascii() {
            enc.add_text_chunk((*k).to_string(), (*t).to_string())
        } else {
            enc.add_itxt_chunk((*k).to_string(), (*t).to_string())
        };
        r.map_err(|e| e.to_string())?;
    }
    let mut writer = enc.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(bytes).map_err(|e| e.to_string())?;
    writer.finish().map_err(|e| e.to_string())?;
    Ok(out)
}

fn write_png(
    path: &Path,
    img: &Image,
    sixteen: bool,
    background: Option<[f64; 3]>,
    text: &[(&str, &str)],
) -> Result<()> {
    let bytes = encode_png(img, sixteen, background, text, false).map_err(|e| IoError::format(path, "png", e))?;
    std::fs::write(path, bytes).map_err(|e| IoError::os(path, e))
}

/// The text of the chunk `keyword` in the PNG file `path` (tEXt, zTXt or iTXt); `None` when
/// the file has none.
pub fn read_png_text(path: &Path, keyword: &str) -> Result<Option<String>> {
    let file = std::fs::File::open(path).map_err(|e| IoError::os(path, e))?;
    let to_err = |e: png::DecodingError| IoError::format(path, "png", e.to_string());
    let mut reader = png::Decoder::new(std::io::BufReader::new(file)).read_info().map_err(to_err)?;
    let mut buf = vec![0; reader.output_buffer_size()];
    // Chunks after the image data are only seen once it is read.
    reader.next_frame(&mut buf).map_err(to_err)?;
    reader.finish().map_err(to_err)?;
    let info = reader.info();
    if let Some(c) = info.uncompressed_latin1_text.iter().find(|c| c.keyword == keyword) {
        return Ok(Some(c.text.clone()));
    }
    if let Some(c) = info.compressed_latin1_text.iter().find(|c| c.keyword == keyword) {
        return c.get_text().map(Some).map_err(to_err);
    }
    match info.utf8_text.iter().find(|c| c.keyword == keyword) {
        Some(c) => c.get_text().map(Some).map_err(to_err),
        None => Ok(None),
    }
}

/// Checks that sRGB can hold `img` over `background`: it has no value for NaN or infinity, and
/// converting one would write a silently wrong pixel. The error names the pixel and channel,
/// and the image as `field` (the caller's name for it).
pub fn check_finite(img: &Image, background: [f64; 3], field: &str) -> std::result::Result<(), raysplit::Error> {
    let invalid = |field: &str, reason: String| raysplit::Error::InvalidArgument { field: field.into(), reason };
    if let Some(i) = img.data.iter().position(|x| !x.is_finite()) {
        let (px, c) = (i / 4, i % 4);
        let at = format!("pixel ({}, {}) channel {c}", px % img.width, px / img.width);
        return Err(invalid(field, format!("value {:?} at {at} is not finite", img.data[i])));
    }
    match background.iter().find(|b| !b.is_finite()) {
        Some(b) => Err(invalid("background", format!("{b:?} is not finite"))),
        None => Ok(()),
    }
}

/// Saves an image in `format`. `background` (linear RGB) is used by the PNG formats only.
pub fn save_image_as(path: &Path, img: &Image, format: ImageFormat, background: [f64; 3]) -> Result<()> {
    save_image_named(path, img, format, background, "image")
}

/// [`save_image_as`], naming the image `field` in its errors (the caller's word for it: the
/// Python function's argument is `img`).
pub fn save_image_named(
    path: &Path,
    img: &Image,
    format: ImageFormat,
    background: [f64; 3],
    field: &str,
) -> Result<()> {
    save_image_with_text(path, img, format, Some(background), field, &[])
}

/// [`save_image_named`] with PNG text chunks `(keyword, text)` (ignored for `.npy`); a PNG
/// `background` of `None` writes alpha instead of compositing.
pub fn save_image_with_text(
    path: &Path,
    img: &Image,
    format: ImageFormat,
    background: Option<[f64; 3]>,
    field: &str,
    text: &[(&str, &str)],
) -> Result<()> {
    if format != ImageFormat::Npy {
        check_finite(img, background.unwrap_or([0.0; 3]), field)
            .map_err(|error| IoError::Invalid { path: path.display().to_string(), error })?;
    }
    match format {
        ImageFormat::Png8 => write_png(path, img, false, background, text),
        ImageFormat::Png16 => write_png(path, img, true, background, text),
        ImageFormat::Npy => crate::npy::write_f32(path, &[img.height, img.width, 4], &img.data),
    }
}

/// Saves an image with the format chosen by extension (`.png` 8-bit, `.npy` float32).
pub fn save_image(path: &Path, img: &Image, background: [f64; 3]) -> Result<()> {
    save_image_as(path, img, ImageFormat::from_path(path)?, background)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_known_values() {
        assert_eq!(linear_to_srgb(0.0), 0.0);
        assert!((linear_to_srgb(1.0) - 1.0).abs() < 1e-12);
        // 18 % grey is sRGB ≈ 0.4614.
        assert!((linear_to_srgb(0.18) - 0.4614).abs() < 1e-3);
    }

    #[test]
    fn png_refuses_values_it_cannot_hold() {
        let dir = std::env::temp_dir();
        let img = Image { width: 2, height: 1, data: vec![0.0, 0.0, 0.0, 0.0, 0.5, f32::NAN, 0.0, 1.0] };
        let err = save_image(&dir.join("raysplit-nan.png"), &img, [0.0; 3]).unwrap_err().to_string();
        assert!(err.contains("NaN at pixel (1, 0) channel 1"), "{err}");
        let ok = Image { width: 1, height: 1, data: vec![0.0; 4] };
        let err = save_image(&dir.join("raysplit-bg.png"), &ok, [0.0, f64::INFINITY, 0.0]).unwrap_err().to_string();
        assert!(err.contains("background"), "{err}");
        // The float format keeps whatever it is given.
        save_image(&dir.join("raysplit-nan.npy"), &img, [0.0; 3]).unwrap();
        let err = save_image(&dir.join("raysplit.bmp"), &ok, [0.0; 3]).unwrap_err().to_string();
        assert!(err.contains("\".bmp\""), "{err}");
    }

    #[test]
    fn compositing_over_background() {
        let img = Image { width: 1, height: 1, data: vec![0.25, 0.0, 0.0, 0.5] };
        let c = composite(&img, [1.0, 1.0, 1.0]);
        assert_eq!(c[0], [0.75, 0.5, 0.5]);
    }
}
