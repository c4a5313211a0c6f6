//! The automatic transfer function of a volume: what `raysplit render VOLUME-FILE` and
//! `rs.TransferFunction.auto` show when the user gives none (DESIGN §12).

use crate::colormap::Colormap;
use crate::error::{invalid, Result};
use crate::tf::TransferFunction;
use crate::volume::Volume;

/// Bins of the histogram the rule reads.
pub const AUTO_BINS: usize = 1024;
/// Control points of the ramp.
const POINTS: usize = 9;

impl TransferFunction {
    /// A transfer function for `vol` from its histogram, by a fixed rule:
    ///
    /// 1. The histogram of the values (1024 equal bins over the value range, NaN ignored).
    /// 2. The background: the most populated bin and the bins around it holding at least 1 %
    ///    of its count, when together they hold at least 20 % of the voxels, start in the
    ///    bottom twentieth of the range and span at most an eighth of it (or are that one
    ///    bin) — air in a CT, spread by noise, the zero outside an MRI's head — is left out
    ///    of what follows.
    /// 3. The ramp spans the 1st to the 99.9th percentile `[lo, hi]` of the remaining voxels,
    ///    and starts above the background bin when that lies below them.
    /// 4. Absorption rises with value as `σ(v) = σ_max·w²`, `w = (v − lo)/(hi − lo)` (so dense
    ///    structures stand out from the bulk), 0 below `lo`, `σ_max` above `hi`, with
    ///    `σ_max = 16/L`, `L` the box's diagonal: a ray through a region of value `hi` is
    ///    opaque long before it crosses the volume. Colour follows `colormap` along `w`.
    ///
    /// 9 control points from `lo` to `hi`: each is a split point where a ray crosses it (9
    /// render the CT head a quarter faster than 17), and 9 follow w² to σ_max/256. A volume
    /// whose values are all equal gets a ramp around that value.
    pub fn auto(vol: &Volume, colormap: &str) -> Result<TransferFunction> {
        let range = vol.value_range();
        let counts = if range.1 > range.0 { vol.histogram(AUTO_BINS) } else { Vec::new() };
        TransferFunction::auto_from_histogram(&counts, range, vol.bounds(), colormap)
    }

    /// [`TransferFunction::auto`] from what it reads of a volume: the histogram `counts` of
    /// its values (equal bins over `range`, as [`Volume::histogram`] counts them;
    /// [`AUTO_BINS`] for the same TF), the value range, and the world box `bounds`. For
    /// volumes no process holds whole, whose histogram is counted part by part.
    pub fn auto_from_histogram(
        counts: &[u64],
        range: (f64, f64),
        bounds: ([f64; 3], [f64; 3]),
        colormap: &str,
    ) -> Result<TransferFunction> {
        let cmap = Colormap::get(colormap)?;
        let (vmin, vmax) = range;
        if !(vmin.is_finite() && vmax.is_finite() && vmin <= vmax) {
            return Err(invalid("range", format!("{range:?}: need finite lo ≤ hi")));
        }
        if vmax > vmin && counts.iter().all(|&c| c == 0) {
            return Err(invalid("counts", "the histogram is empty"));
        }
        let (lo, hi) = if vmax > vmin { ramp_span(counts, vmin, vmax) } else { (vmin - 0.5, vmax + 0.5) };
        let (b0, b1) = bounds;
        let diag = (0..3).map(|a| (b1[a] - b0[a]).powi(2)).sum::<f64>().sqrt();
        if !(diag.is_finite() && diag > 0.0) {
            return Err(invalid("volume", "the box has no size: no absorption scale"));
        }
        let sigma_max = 16.0 / diag;
        let mut density = Vec::with_capacity(POINTS);
        let mut absorption = Vec::with_capacity(POINTS);
        let mut color = Vec::with_capacity(POINTS);
        for i in 0..POINTS {
            let w = i as f64 / (POINTS - 1) as f64;
            density.push(lo + w * (hi - lo));
            absorption.push(sigma_max * w * w);
            color.push(cmap.linear(w));
        }
        TransferFunction::new(density, absorption, color)
    }
}

impl Volume {
    /// The value span `[lo, hi)` of the volume's background (air in a CT, the zero outside an
    /// MRI's head) by step 2 of [`TransferFunction::auto`]'s rule, or `None` when it has
    /// none: what a transfer function should leave transparent.
    pub fn background(&self) -> Option<(f64, f64)> {
        let (vmin, vmax) = self.value_range();
        if vmax.partial_cmp(&vmin) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        background_span(&self.histogram(AUTO_BINS), vmin, vmax)
    }
}

/// [`Volume::background`] from a histogram of `counts.len()` equal bins over `[vmin, vmax]`.
fn background_span(counts: &[u64], vmin: f64, vmax: f64) -> Option<(f64, f64)> {
    let width = (vmax - vmin) / counts.len() as f64;
    #[allow(clippy::cast_precision_loss)]
    background_bins(counts).map(|(b0, b1)| (vmin + width * b0 as f64, vmin + width * (b1 + 1) as f64))
}

/// The background's bins `b0..=b1` (step 2 of [`TransferFunction::auto`]).
fn background_bins(counts: &[u64]) -> Option<(usize, usize)> {
    let n = counts.len();
    let total: u64 = counts.iter().sum();
    let (mode, &top) = counts.iter().enumerate().max_by_key(|&(i, &c)| (c, std::cmp::Reverse(i)))?;
    // The background's peak: the bins around the mode holding at least 1 % of its count (a
    // CT's air is spread over some 50 HU by noise, no single bin a fifth of the voxels; its
    // tail left in, every cell of air would absorb a little). A peak wider than one bin counts
    // only at the bottom of the range, where air lies, and narrower than an eighth of it.
    let (mut b0, mut b1) = (mode, mode);
    while b0 > 0 && counts[b0 - 1] * 100 >= top {
        b0 -= 1;
    }
    while b1 + 1 < n && counts[b1 + 1] * 100 >= top {
        b1 += 1;
    }
    let peak: u64 = counts[b0..=b1].iter().sum();
    let at_bottom = b0 == b1 || (b0 * 20 < n && (b1 - b0 + 1) * 8 <= n);
    (peak * 5 >= total && peak < total && at_bottom).then_some((b0, b1))
}

/// `[lo, hi]` of the ramp from a histogram of `counts.len()` bins over `[vmin, vmax]`
/// (steps 2–3 of [`TransferFunction::auto`]).
fn ramp_span(counts: &[u64], vmin: f64, vmax: f64) -> (f64, f64) {
    let width = (vmax - vmin) / counts.len() as f64;
    let total: u64 = counts.iter().sum();
    let background = background_bins(counts);
    let peak: u64 = background.map_or(0, |(b0, b1)| counts[b0..=b1].iter().sum());
    let in_background = |i: usize| background.is_some_and(|(b0, b1)| (b0..=b1).contains(&i));
    let rest = total - peak;
    // The value below which a share `q` of the remaining voxels lies (linear within a bin).
    let quantile = |q: f64| {
        #[allow(clippy::cast_precision_loss)]
        let target = q * rest as f64;
        let mut seen = 0.0;
        for (i, &c) in counts.iter().enumerate() {
            if in_background(i) || c == 0 {
                continue;
            }
            #[allow(clippy::cast_precision_loss)]
            let c = c as f64;
            if seen + c >= target {
                return vmin + width * (i as f64 + ((target - seen) / c).clamp(0.0, 1.0));
            }
            seen += c;
        }
        vmax
    };
    let (mut lo, hi) = (quantile(0.01), quantile(0.999));
    if let Some((b0, b1)) = background {
        let above = vmin + width * (b1 + 1) as f64;
        if above <= hi && b0 as f64 * width + vmin <= lo {
            lo = lo.max(above);
        }
    }
    if hi > lo {
        (lo, hi)
    } else {
        (vmin, vmax)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_ramp_skips_the_background_and_the_tails() {
        // 70 % background at 0, the rest spread evenly over 100 … 200, a few outliers at 1000.
        let mut counts = vec![0u64; 1000];
        counts[0] = 7000;
        for c in &mut counts[100..200] {
            *c = 29;
        }
        counts[999] = 2;
        let (lo, hi) = ramp_span(&counts, 0.0, 1000.0);
        // 1 % and 99.9 % of the 2902 voxels outside the background.
        assert!((lo - 101.0).abs() < 0.1, "{lo}");
        assert!((hi - 199.9).abs() < 0.2, "{hi}");
        // A noisy background (a CT's air): a peak of bins at the bottom, none a fifth of
        // the voxels, together 60 %; the ramp starts above it.
        let mut counts = vec![0u64; 1000];
        for (i, c) in counts[0..30].iter_mut().enumerate() {
            *c = 400 - (i as u64 * 25).abs_diff(375).min(360);
        }
        for c in &mut counts[100..800] {
            *c = 4;
        }
        let background: u64 = counts[..30].iter().sum();
        assert!(background * 5 > counts.iter().sum::<u64>() && counts.iter().all(|&c| c * 5 < background));
        let (lo, hi) = ramp_span(&counts, 0.0, 1000.0);
        let peak_end = 30;
        assert!(lo >= peak_end as f64 && lo < 110.0, "{lo} (the peak ends at {peak_end})");
        assert!((hi - 799.3).abs() < 1.0, "{hi}");
        // No dominant bin: plain percentiles.
        let flat = vec![10u64; 100];
        let (lo, hi) = ramp_span(&flat, 0.0, 1.0);
        assert!((lo - 0.01).abs() < 1e-9 && (hi - 0.999).abs() < 1e-9, "{lo} {hi}");
    }

    #[test]
    fn the_background_is_the_peak_at_the_bottom() {
        // 60 % of the voxels at 0 … 2 (air with noise), the rest spread over 10 … 100.
        let data: Vec<f32> = (0..1000)
            .map(|i| if i % 5 < 3 { ((i * 7919) % 200) as f32 / 100.0 } else { 10.0 + (i % 91) as f32 })
            .collect();
        let vol = Volume::new(data, [10, 10, 10], [1.0; 3], [0.0; 3]).unwrap_or_else(|e| panic!("{e}"));
        let (lo, hi) = vol.background().unwrap_or_else(|| panic!("no background found"));
        assert!(lo == 0.0 && hi > 2.0 && hi < 10.0, "{lo} {hi}");
        // The automatic ramp starts where the background ends.
        let tf = TransferFunction::auto(&vol, "gray").unwrap_or_else(|e| panic!("{e}"));
        assert!(tf.density()[0] >= hi, "{} < {hi}", tf.density()[0]);
        // Values spread evenly have none; nor has a constant volume.
        let even = Volume::new((0..1000).map(|i| i as f32).collect::<Vec<f32>>(), [10, 10, 10], [1.0; 3], [0.0; 3]);
        assert_eq!(even.unwrap_or_else(|e| panic!("{e}")).background(), None);
        let flat = Volume::new(vec![7u8; 8], [2, 2, 2], [1.0; 3], [0.0; 3]).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(flat.background(), None);
    }

    #[test]
    fn a_histogram_without_values_or_a_range_is_named() {
        let b = ([0.0; 3], [1.0; 3]);
        let e = |r: Result<TransferFunction>| r.map(|_| ()).unwrap_err().to_string();
        assert!(e(TransferFunction::auto_from_histogram(&[0; 8], (0.0, 1.0), b, "gray")).contains("empty"));
        assert!(e(TransferFunction::auto_from_histogram(&[1; 8], (f64::NAN, 1.0), b, "gray")).contains("range"));
        assert!(e(TransferFunction::auto_from_histogram(&[1; 8], (2.0, 1.0), b, "gray")).contains("range"));
        // One value: a ramp around it, whatever the counts.
        let tf = TransferFunction::auto_from_histogram(&[], (3.0, 3.0), b, "gray").unwrap();
        assert_eq!((tf.density()[0], tf.density()[8]), (2.5, 3.5));
    }

    #[test]
    fn auto_tf_follows_its_rule() {
        // Half the voxels 0 (background), the rest a ramp 1 … 100 along x.
        let (nx, ny, nz) = (101, 4, 4);
        let data: Vec<u16> = (0..nx * ny * nz).map(|i| if (i / nx) % 2 == 0 { 0 } else { (i % nx) as u16 }).collect();
        let vol = Volume::new(data, [nx, ny, nz], [1.0, 2.0, 3.0], [0.0; 3]).unwrap_or_else(|e| panic!("{e}"));
        let tf = TransferFunction::auto(&vol, "magma").unwrap_or_else(|e| panic!("{e}"));
        let d = tf.density();
        assert_eq!(d.len(), 9);
        assert!(d[0] > 0.9 && d[0] < 3.0 && d[8] > 98.0 && d[8] <= 100.0, "{d:?}");
        let diag = (100f64.powi(2) + 6f64.powi(2) + 9f64.powi(2)).sqrt();
        assert_eq!(tf.sigma(0.0), 0.0);
        assert!((tf.sigma(1e6) - 16.0 / diag).abs() < 1e-12);
        let mid = 0.5 * (d[0] + d[8]);
        assert!((tf.sigma(mid) - 0.25 * 16.0 / diag).abs() < 1e-12);
        let magma = Colormap::get("magma").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(tf.rgb(d[8]), magma.linear(1.0));
        assert!(TransferFunction::auto(&vol, "nope").is_err());
        // Constant data still gets a TF.
        let flat = Volume::new(vec![7u8; 8], [2, 2, 2], [1.0; 3], [0.0; 3]).unwrap_or_else(|e| panic!("{e}"));
        assert!(TransferFunction::auto(&flat, "gray").is_ok());
    }
}
