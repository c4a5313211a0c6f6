//! Certified quantised output: every channel of the 8- or 16-bit sRGB image (composited over
//! the background) equals the rounding of the exact emission–absorption integral's value.
//!
//! A render at ε (here at most a tenth of a code value's worth) bounds each premultiplied
//! channel within ε of the exact value, so each
//! composited channel `C + (1 − α)·bg` lies within `ε·(1 + bg)` of the exact one (plus the
//! f32 rounding of the image). Compositing, clamping, the sRGB transfer and scaling are all
//! monotone, so the interval maps onto an interval of code values; where both ends round to
//! the same code, that code is the exact one. Where they do not, the ray is integrated again at
//! a 16 times smaller ε, down to the f64 floor; what is still straddling there is reported as
//! undecided (the exact value lies within ~1e-12 of a rounding boundary).

use raysplit::{Camera, Error, Image, Method, Precision, RenderControl, RenderOptions, TransferFunction, Volume};

use rayon::prelude::*;

/// The tightest tolerance refinement goes to (the f64 reference's).
pub const FLOOR: f64 = raysplit::REFERENCE_TOLERANCE;
/// Each refinement round divides ε by this (few rounds: each is a pass over the open rays).
const SHRINK: f64 = 256.0;
/// What storing the image in f32 may add to a channel in [0, 1].
const F32_SLACK: f64 = 1.2e-7;

/// What certification did.
#[derive(Debug, Clone)]
pub struct Certified {
    /// Code values, RGB per pixel, row 0 at the top (8-bit values in a u16 when `bits` is 8).
    pub codes: Vec<u16>,
    /// Width.
    pub width: usize,
    /// Height.
    pub height: usize,
    /// Bits per channel (8 or 16).
    pub bits: u32,
    /// Rays integrated again at a tighter ε at least once.
    pub refined: usize,
    /// Rays with a channel still straddling a rounding boundary at the floor.
    pub undecided: usize,
    /// Refinement rounds run.
    pub rounds: usize,
    /// Per pixel, the tolerance its premultiplied channels were finally bounded by.
    pub bound: Vec<f64>,
    /// The float image the codes come from: the first pass, refined rays replaced by their
    /// last integration (float32 premultiplied linear RGBA, as `render` returns).
    pub image: Image,
}

/// Code values of linear values: code `k + 1` starts at `thresholds[k]`, the linear value whose
/// sRGB code value is `k + 0.5` (round half up, as the PNG writers round). A table over [0, 1]
/// narrows each lookup to a few thresholds.
struct Codes {
    thresholds: Vec<f64>,
    /// For bucket `b` of [`BUCKETS`] equal buckets: the code at the bucket's start.
    start: Vec<usize>,
}

const BUCKETS: usize = 4096;

impl Codes {
    fn new(scale: f64) -> Self {
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let n = scale as usize;
        #[allow(clippy::cast_precision_loss)]
        let thresholds: Vec<f64> =
            (0..n).map(|k| raysplit::colormap::srgb_to_linear((k as f64 + 0.5) / scale)).collect();
        #[allow(clippy::cast_precision_loss)]
        let start = (0..=BUCKETS).map(|b| thresholds.partition_point(|&x| x <= b as f64 / BUCKETS as f64)).collect();
        Codes { thresholds, start }
    }

    /// The code of linear value `v` (clamped to [0, 1]): how many thresholds lie at or below it.
    fn code(&self, v: f64) -> usize {
        let v = if v.is_nan() { 0.0 } else { v.clamp(0.0, 1.0) };
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss, clippy::cast_precision_loss)]
        let b = ((v * BUCKETS as f64) as usize).min(BUCKETS - 1);
        let (lo, hi) = (self.start[b], self.start[b + 1].min(self.thresholds.len()));
        lo + self.thresholds[lo..hi].partition_point(|&x| x <= v)
    }
}

/// Renders `vol` at `opts.tolerance` and certifies every channel of its `bits`-bit sRGB
/// image over `background` (see the module docs). Only bounded methods (`split`,
/// `reference`) can be certified.
pub fn render_certified(
    vol: &Volume,
    tf: &TransferFunction,
    cam: &Camera,
    opts: &RenderOptions,
    bits: u32,
    background: [f64; 3],
    ctrl: &RenderControl<'_>,
) -> raysplit::Result<Certified> {
    if !matches!(opts.method, Method::Split | Method::Reference) {
        return Err(Error::InvalidArgument {
            field: "certify".into(),
            reason: format!("method {} has no error bound to certify with; use split or reference", opts.method.name()),
        });
    }
    if bits != 8 && bits != 16 {
        return Err(Error::InvalidArgument { field: "bits".into(), reason: format!("{bits}: expected 8 or 16") });
    }
    if !background.iter().all(|b| b.is_finite() && (0.0..=1.0).contains(b)) {
        return Err(Error::InvalidArgument {
            field: "background".into(),
            reason: format!("{background:?}: components must lie in [0, 1]"),
        });
    }
    let scale = if bits == 8 { 255.0 } else { 65535.0 };
    let t = Codes::new(scale);
    // The first pass bounds every channel within half a code value (the sRGB curve is at most
    // 12.92 steep, the background at most doubles the bound): nearly every pixel is decided by
    // it, and ε costs little in split (the walk dominates).
    let first = opts.tolerance.min(0.5 / (scale * 12.92 * 2.0));
    let mut fopts = opts.clone();
    fopts.tolerance = first;
    let mut img: Image = raysplit::render(vol, tf, cam, &fopts, ctrl)?;
    let (w, h) = (img.width, img.height);
    let n = w * h;
    let tol = if opts.method == Method::Reference { raysplit::REFERENCE_TOLERANCE } else { first };
    let f32_slack = if opts.precision == Precision::F32 { F32_SLACK * 8.0 } else { F32_SLACK };
    // The codes of a pixel when its channels `p ± e` each round one way.
    let decide = |p: [f64; 4], e: f64| -> Option<[u16; 3]> {
        let mut out = [0u16; 3];
        for c in 0..3 {
            let v = p[c] + (1.0 - p[3]) * background[c];
            let e = e * (1.0 + background[c]);
            let lo = t.code(v - e);
            if t.code(v + e) != lo {
                return None;
            }
            #[allow(clippy::cast_possible_truncation)]
            let code = lo as u16;
            out[c] = code;
        }
        Some(out)
    };
    let mut codes_out = vec![0u16; 3 * n];
    // One pass over the image: codes where decided, the open pixels' indices otherwise.
    let mut open: Vec<usize> = codes_out
        .par_chunks_mut(3 * 4096)
        .zip(img.data.par_chunks(4 * 4096))
        .enumerate()
        .flat_map_iter(|(chunk, (out, px))| {
            let mut open = Vec::new();
            for (k, (o, p)) in out.chunks_exact_mut(3).zip(px.chunks_exact(4)).enumerate() {
                let p = std::array::from_fn(|c| f64::from(p[c]));
                match decide(p, tol + f32_slack) {
                    Some(c) => o.copy_from_slice(&c),
                    None => open.push(chunk * 4096 + k),
                }
            }
            open
        })
        .collect();
    let mut bound = vec![tol; n];
    let mut refined = 0;
    let mut rounds = 0;
    let mut eps = tol;
    // Refinement in f64 whatever the first pass used; the same method and quadrature rule.
    let mut ropts = opts.clone();
    ropts.precision = Precision::F64;
    let mut last: Vec<[f64; 4]> = Vec::new();
    if !open.is_empty() && eps > FLOOR {
        refined = open.len();
    }
    while !open.is_empty() && eps > FLOOR {
        eps = (eps / SHRINK).max(FLOOR);
        rounds += 1;
        ropts.tolerance = eps;
        let (origins, dirs): (Vec<[f64; 3]>, Vec<[f64; 3]>) = open.iter().map(|&i| cam.ray(i % w, i / w)).unzip();
        let again = raysplit::integrate_rays(vol, tf, &origins, &dirs, &ropts, ctrl)?;
        let mut still = Vec::new();
        last.clear();
        for (&i, p) in open.iter().zip(again) {
            bound[i] = eps;
            #[allow(clippy::cast_possible_truncation)]
            img.data[4 * i..4 * i + 4].copy_from_slice(&p.map(|x| x as f32));
            match decide(p, eps) {
                Some(c) => codes_out[3 * i..3 * i + 3].copy_from_slice(&c),
                None => {
                    still.push(i);
                    last.push(p);
                }
            }
        }
        open = still;
    }
    // Undecided at the floor (or a first pass already there): the codes of the best value.
    for (k, &i) in open.iter().enumerate() {
        let p = last.get(k).copied().unwrap_or_else(|| {
            let q = &img.data[4 * i..4 * i + 4];
            std::array::from_fn(|c| f64::from(q[c]))
        });
        for c in 0..3 {
            #[allow(clippy::cast_possible_truncation)]
            let code = t.code(p[c] + (1.0 - p[3]) * background[c]) as u16;
            codes_out[3 * i + c] = code;
        }
    }
    Ok(Certified {
        codes: codes_out,
        width: w,
        height: h,
        bits,
        refined,
        undecided: open.len(),
        rounds,
        bound,
        image: img,
    })
}

/// Encodes a certified image as PNG (8 or 16 bits as it was certified), with text chunks.
pub fn encode_certified_png(c: &Certified, text: &[(&str, &str)]) -> std::result::Result<Vec<u8>, String> {
    let bytes: Vec<u8> = if c.bits == 8 {
        #[allow(clippy::cast_possible_truncation)]
        c.codes.iter().map(|&v| v as u8).collect()
    } else {
        c.codes.iter().flat_map(|v| v.to_be_bytes()).collect()
    };
    crate::image::encode_samples(&bytes, c.width, c.height, png::ColorType::Rgb, c.bits == 16, text, false)
}

/// Writes a certified image as PNG, with text chunks.
pub fn save_certified_png(path: &std::path::Path, c: &Certified, text: &[(&str, &str)]) -> crate::Result<()> {
    let bytes = encode_certified_png(c, text).map_err(|e| crate::IoError::format(path, "png", e))?;
    std::fs::write(path, bytes).map_err(|e| crate::IoError::os(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_are_the_png_writers_rounding() {
        for (scale, step) in [(255.0, 2000), (65535.0, 20000)] {
            let t = Codes::new(scale);
            // Every value maps to the code the writer's own rounding gives it.
            for x in (0..=step).map(|i| f64::from(i) / f64::from(step)) {
                #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                let want = (crate::image::linear_to_srgb(x) * scale).round() as usize;
                assert_eq!(t.code(x), want, "{scale} {x}");
            }
        }
        // A value right at a boundary straddles; a little above it does not.
        let t = Codes::new(255.0);
        let v = t.thresholds[187];
        assert_eq!((t.code(v - 1e-9), t.code(v + 1e-9)), (187, 188));
        assert_eq!((t.code(v + 1e-4 - 1e-6), t.code(v + 1e-4 + 1e-6)), (188, 188));
        assert_eq!((t.code(-0.1), t.code(1.5)), (0, 255));
    }
}
