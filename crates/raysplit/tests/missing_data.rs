//! NaN voxels are missing data (DESIGN §12): every cell with a NaN corner is transparent,
//! exactly, in every method and on every path (cell mask or not, vector path or not); the value
//! range ignores them; `with_nan_value` replaces them. Checked against the independent
//! world-space integrator of `common.rs`, which skips samples in such cells.
#![allow(clippy::unwrap_used)]

mod common;

use common::{independent, max_err, random_rays, Rng};
use raysplit::{
    integrate_rays, render, Camera, Method, Quadrature, RenderControl, RenderOptions, TransferFunction, Volume,
};

/// A random `n³` f32 or f64 volume with values in [0, 1], a NaN ball (no data outside a
/// scanner's field of view) and scattered NaN voxels.
fn volume_with_holes(rng: &mut Rng, n: usize, f32s: bool) -> Volume {
    let c: [f64; 3] = std::array::from_fn(|_| rng.uniform(0.2, 0.8) * n as f64);
    let r = 0.3 * n as f64;
    let values: Vec<f64> = (0..n * n * n)
        .map(|i| {
            let p = [(i % n) as f64, (i / n % n) as f64, (i / (n * n)) as f64];
            let d2: f64 = (0..3).map(|a| (p[a] - c[a]).powi(2)).sum();
            let v = rng.uniform(0.0, 1.0);
            if d2 < r * r || rng.uniform(0.0, 1.0) < 0.03 {
                f64::NAN
            } else {
                v
            }
        })
        .collect();
    let spacing = [rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5)];
    let dims = [n; 3];
    #[allow(clippy::cast_possible_truncation)]
    let vol = if f32s {
        Volume::new(values.iter().map(|&v| v as f32).collect::<Vec<f32>>(), dims, spacing, [0.3, -1.0, 2.0])
    } else {
        Volume::new(values, dims, spacing, [0.3, -1.0, 2.0])
    };
    vol.unwrap()
}

fn tf() -> TransferFunction {
    TransferFunction::new(
        vec![0.0, 0.3, 0.6, 1.0],
        vec![0.4, 2.0, 0.2, 1.2],
        vec![[1.0, 0.3, 0.1], [0.2, 0.9, 0.3], [0.9, 0.9, 0.2], [0.1, 0.3, 1.0]],
    )
    .unwrap()
}

#[test]
fn the_value_range_ignores_nan_and_infinity_is_refused() {
    let mut d = vec![1.0f32, f32::NAN, -2.0, 5.0, f32::NAN, 0.0, 0.0, 0.0];
    let v = Volume::new(d.clone(), [2, 2, 2], [1.0; 3], [0.0; 3]).unwrap();
    assert_eq!(v.value_range(), (-2.0, 5.0));
    assert_eq!(v.nan_count(), 2);
    let filled = v.with_nan_value(7.5).unwrap();
    assert_eq!((filled.nan_count(), filled.value_range()), (0, (-2.0, 7.5)));
    assert_eq!(filled.value(1, 0, 0), 7.5);
    assert!(Volume::new(d.clone(), [2, 2, 2], [1.0; 3], [0.0; 3]).unwrap().with_nan_value(f64::NAN).is_err());
    d[3] = f32::INFINITY;
    let e = Volume::new(d, [2, 2, 2], [1.0; 3], [0.0; 3]).unwrap_err().to_string();
    assert!(e.contains("volume.data") && e.contains("flat index 3"), "{e}");
    let e = Volume::new(vec![f64::NAN; 8], [2, 2, 2], [1.0; 3], [0.0; 3]).unwrap_err().to_string();
    assert!(e.contains("all 8 values are NaN"), "{e}");
}

#[test]
fn cells_with_a_nan_corner_are_transparent_in_every_method() {
    let mut rng = Rng(31);
    let tf = tf();
    let ctrl = RenderControl::default();
    let mut seen = 0;
    for case in 0..6 {
        let vol = volume_with_holes(&mut rng, 7, case % 2 == 0);
        assert!(vol.nan_count() > 20, "case {case}: {} NaN voxels", vol.nan_count());
        let (o, d) = random_rays(&mut rng, &vol, 40);
        let h = 2e-5 * vol.min_spacing();
        let want: Vec<[f64; 4]> = o.iter().zip(&d).map(|(&o, &d)| independent(&vol, &tf, o, d, h)).collect();
        let reference = RenderOptions { method: Method::Reference, ..RenderOptions::default() };
        let r = integrate_rays(&vol, &tf, &o, &d, &reference, &ctrl).unwrap();
        // Midpoint steps of 2e-5 voxel: their error at the jumps of σ to 0 at a missing cell's
        // faces is about σ·h per jump.
        let (e, i) = max_err(&r, &want);
        assert!(e < 2e-4, "case {case}: reference vs independent {e:e} at ray {i}: {:?} vs {:?}", r[i], want[i]);
        seen += want.iter().filter(|w| w[3] > 0.1).count();
        for (name, opts, tol) in [
            ("split", RenderOptions::default(), 1e-3),
            ("split simpson", RenderOptions { quadrature: Quadrature::Simpson(10), ..RenderOptions::default() }, 2e-3),
            ("split f32", RenderOptions { precision: raysplit::Precision::F32, ..RenderOptions::default() }, 2e-3),
            ("stepping", RenderOptions { method: Method::Stepping, step: 0.01, ..RenderOptions::default() }, 2e-2),
            (
                "preintegrated",
                RenderOptions { method: Method::Preintegrated, step: 0.01, ..RenderOptions::default() },
                2e-2,
            ),
        ] {
            let got = integrate_rays(&vol, &tf, &o, &d, &opts, &ctrl).unwrap();
            let (e, i) = max_err(&got, &r);
            assert!(e <= tol, "case {case} {name}: {e:e} from the reference at ray {i}: {:?} vs {:?}", got[i], r[i]);
        }
    }
    assert!(seen > 60, "only {seen} rays see the volume");
}

#[test]
fn images_are_the_same_on_every_path() {
    // Cell mask or per-cell test, vector path or scalar: the same pixels, bit for bit, and
    // within ε of the reference. An image builds the cell mask (many rays); `skip_empty: false`
    // tests each cell's corners.
    let mut rng = Rng(5);
    let tf = tf();
    let ctrl = RenderControl::default();
    for case in 0..3 {
        let vol = volume_with_holes(&mut rng, 24, case == 1);
        let cam = Camera::orbit(vol.bounds(), 30.0 + 50.0 * case as f64, 20.0, None, 40.0, 64, 64).unwrap();
        let base = render(&vol, &tf, &cam, &RenderOptions::default(), &ctrl).unwrap();
        assert!(base.data.iter().all(|x| x.is_finite()), "case {case}: non-finite pixels");
        for opts in [
            RenderOptions { simd: false, ..RenderOptions::default() },
            RenderOptions { skip_empty: false, ..RenderOptions::default() },
            RenderOptions { skip_empty: false, simd: false, ..RenderOptions::default() },
        ] {
            let img = render(&vol, &tf, &cam, &opts, &ctrl).unwrap();
            let same = img.data.iter().zip(&base.data).all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(same, "case {case}: {opts:?} differs");
        }
        let reference =
            render(&vol, &tf, &cam, &RenderOptions { method: Method::Reference, ..RenderOptions::default() }, &ctrl)
                .unwrap();
        let e = base.data.iter().zip(&reference.data).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(e <= 1e-3, "case {case}: split {e:e} from the reference");
        let opaque = base.data.chunks(4).filter(|p| p[3] > 0.2).count();
        assert!(opaque > 200, "case {case}: {opaque} opaque pixels");
    }
}

#[test]
fn scale_invariant_and_isosurfaces_skip_missing_cells() {
    // A ramp v = x / (n − 1) with the upper third of x missing: the cells touching it are
    // transparent, so an isosurface whose value lies only in them is not seen, while one in the
    // data is as on the volume without the hole.
    let n = 12;
    let ramp = |i: usize| (i % n) as f64 / (n - 1) as f64;
    let hole: Vec<f64> = (0..n * n * n).map(|i| if i % n >= 8 { f64::NAN } else { ramp(i) }).collect();
    let full: Vec<f64> = (0..n * n * n).map(ramp).collect();
    let vol = Volume::new(hole, [n; 3], [1.0; 3], [0.0; 3]).unwrap();
    let clean = Volume::new(full, [n; 3], [1.0; 3], [0.0; 3]).unwrap();
    let ctrl = RenderControl::default();
    let cam = Camera::orbit(vol.bounds(), -60.0, 15.0, None, 40.0, 48, 48).unwrap();
    let iso = |v: f64| RenderOptions {
        method: Method::Isosurfaces,
        isovalues: vec![v],
        iso_colors: vec![[1.0, 0.8, 0.2, 0.6]],
        ..RenderOptions::default()
    };
    // x = 7.5 lies in the cells from x = 7 to 8, which touch the missing vertices at x = 8.
    let hidden = render(
        &vol,
        &TransferFunction::peaks(&[0.5], 0.1, &[1.0], &[[1.0; 3]]).unwrap(),
        &cam,
        &iso(7.5 / 11.0),
        &ctrl,
    )
    .unwrap();
    assert!(hidden.data.iter().all(|&x| x == 0.0), "an isosurface in missing cells is seen");
    let seen = render(&vol, &tf(), &cam, &iso(3.5 / 11.0), &ctrl).unwrap();
    let want = render(&clean, &tf(), &cam, &iso(3.5 / 11.0), &ctrl).unwrap();
    assert!(seen.data.iter().any(|&x| x > 0.1), "the isosurface in the data is not seen");
    assert_eq!(seen.data, want.data, "the isosurface in the data differs from the volume without the hole");
    // Scale-invariant: analytic and stepping agree on the volume with the hole, and both are
    // transparent for rays through missing cells only.
    let si = RenderOptions { method: Method::ScaleInvariant, ..RenderOptions::default() };
    let si_step = RenderOptions { si_stepping: true, step: 0.002, ..si.clone() };
    // In the data (x from 0.5 to about 4), in the hole (x from 8.2 to 9.4: the value changes
    // there, so without the hole the ray would see something), across both.
    let o = vec![[0.5, 3.0, -1.0], [8.2, 3.0, -1.0], [-1.0, 5.0, 5.0]];
    let d = vec![[0.3, 0.0, 1.0], [0.1, 0.0, 1.0], [1.0, 0.1, 0.05]];
    let tf = tf();
    let a = integrate_rays(&vol, &tf, &o, &d, &si, &ctrl).unwrap();
    let b = integrate_rays(&vol, &tf, &o, &d, &si_step, &ctrl).unwrap();
    let (e, i) = max_err(&a, &b);
    assert!(e < 5e-3, "scale-invariant analytic vs stepping: {e:e} at ray {i}: {a:?} {b:?}");
    assert_eq!(a[1], [0.0; 4], "a ray through missing cells only");
    let c = integrate_rays(&clean, &tf, &o, &d, &si, &ctrl).unwrap();
    assert!(c[1][3] > 0.05, "without the hole the second ray sees the data: {c:?}");
    assert!(a[0][3] > 0.05 && a[2][3] > 0.05, "{a:?}");
}
