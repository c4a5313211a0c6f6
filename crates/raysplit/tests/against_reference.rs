//! The reference against fine f64 stepping, and split against the reference, on random
//! volumes, transfer functions and rays.
#![allow(clippy::unwrap_used)]

mod common;

use common::{max_err, random_rays, random_tf, random_volume, Rng};
use raysplit::{integrate_rays, Method, Precision, Quadrature, RenderControl, RenderOptions, TransferFunction};

#[test]
fn reference_agrees_with_f64_stepping_at_1e4_voxel() {
    // Midpoint stepping has a global error O(Δ²) on smooth pieces plus O(Δ²) at each TF kink;
    // at Δ = 1e-4 voxel on these 5³ volumes that is far below 1e-7 (measured: ~1e-9).
    let mut rng = Rng(7);
    let ctrl = RenderControl::default();
    for case in 0..6 {
        let vol = random_volume(&mut rng, 5);
        let tf = random_tf(&mut rng, 3 + case, 2.0);
        let (o, d) = random_rays(&mut rng, &vol, 24);
        let r = integrate_rays(
            &vol,
            &tf,
            &o,
            &d,
            &RenderOptions { method: Method::Reference, ..Default::default() },
            &ctrl,
        )
        .unwrap();
        let step = RenderOptions {
            method: Method::Stepping,
            step: 1e-4,
            precision: Precision::F64,
            tolerance: 1e-12,
            ..Default::default()
        };
        let s = integrate_rays(&vol, &tf, &o, &d, &step, &ctrl).unwrap();
        let (e, i) = max_err(&r, &s);
        assert!(
            e < 1e-7,
            "case {case}: reference vs stepping 1e-4 differ by {e:e} at ray {i}: {:?} vs {:?}",
            r[i],
            s[i]
        );
    }
}

#[test]
fn split_adaptive_within_tolerance_of_reference() {
    let mut rng = Rng(11);
    let ctrl = RenderControl::default();
    for case in 0..12 {
        let vol = random_volume(&mut rng, 4 + case % 4);
        let tf = if case % 3 == 2 {
            // Narrow peaks, as in the paper (width 0.002), with colour varying across them.
            let c = [rng.uniform(0.1, 0.3), rng.uniform(0.4, 0.6), rng.uniform(0.7, 0.9)];
            let tf = TransferFunction::peaks(
                &c,
                0.002,
                &[rng.uniform(100.0, 3000.0)],
                &[[1.0, 0.5, 0.0], [0.0, 1.0, 0.2], [0.3, 0.3, 1.0]],
            )
            .unwrap();
            // Colour ramps inside the peaks exercise the quadrature: add a colour axis.
            let a: Vec<(f64, f64)> = tf.density().iter().zip(tf.absorption()).map(|(&d, &a)| (d, a)).collect();
            TransferFunction::from_axes(&a, &[(0.0, [1.0, 0.0, 0.0]), (0.5, [0.0, 1.0, 0.0]), (1.0, [0.0, 0.0, 1.0])])
                .unwrap()
        } else {
            random_tf(&mut rng, 2 + case, 8.0)
        };
        let (o, d) = random_rays(&mut rng, &vol, 40);
        let r = integrate_rays(
            &vol,
            &tf,
            &o,
            &d,
            &RenderOptions { method: Method::Reference, ..Default::default() },
            &ctrl,
        )
        .unwrap();
        for (eps, prec) in
            [(1e-2, Precision::F32), (1e-3, Precision::F32), (1e-3, Precision::F64), (1e-6, Precision::F64)]
        {
            let opts = RenderOptions {
                tolerance: eps,
                precision: prec,
                quadrature: Quadrature::Adaptive,
                ..Default::default()
            };
            let s = integrate_rays(&vol, &tf, &o, &d, &opts, &ctrl).unwrap();
            let (e, i) = max_err(&r, &s);
            assert!(e <= eps, "case {case}, ε = {eps:e} {prec:?}: error {e:e} at ray {i}: {:?} vs {:?}", s[i], r[i]);
        }
    }
}

#[test]
fn split_simpson_close_to_reference() {
    let mut rng = Rng(5);
    let vol = random_volume(&mut rng, 6);
    let tf = random_tf(&mut rng, 6, 4.0);
    let (o, d) = random_rays(&mut rng, &vol, 64);
    let ctrl = RenderControl::default();
    let r =
        integrate_rays(&vol, &tf, &o, &d, &RenderOptions { method: Method::Reference, ..Default::default() }, &ctrl)
            .unwrap();
    let opts = RenderOptions {
        quadrature: Quadrature::Simpson(10),
        precision: Precision::F64,
        tolerance: 1e-9,
        ..Default::default()
    };
    let s = integrate_rays(&vol, &tf, &o, &d, &opts, &ctrl).unwrap();
    let (e, _) = max_err(&r, &s);
    // Simpson-10 has no error control; on random data with steep colour ramps it stays near
    // 1e-4 (seen: 7e-5). A broken rule (wrong weights, wrong interval) errs by > 1e-2.
    assert!(e < 5e-4, "simpson-10 error {e:e}");
}

#[test]
fn marschner_lobb_image_within_tolerance() {
    let vol = raysplit::marschner_lobb(24, 6.0, 0.25).unwrap();
    let tf = TransferFunction::peaks(
        &[0.25, 0.5, 0.75],
        0.05,
        &[40.0],
        &[[0.9, 0.25, 0.1], [0.2, 0.8, 0.3], [0.15, 0.35, 0.95]],
    )
    .unwrap();
    let cam = raysplit::Camera::orbit(vol.bounds(), 30.0, 25.0, None, 45.0, 40, 32).unwrap();
    let ctrl = RenderControl::default();
    let r =
        raysplit::render(&vol, &tf, &cam, &RenderOptions { method: Method::Reference, ..Default::default() }, &ctrl)
            .unwrap();
    let s = raysplit::render(&vol, &tf, &cam, &RenderOptions::default(), &ctrl).unwrap();
    let e = r.data.iter().zip(&s.data).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(e <= 1e-3, "max error {e}");
    // Not an empty picture: the peaks are visible.
    assert!(r.data.chunks(4).filter(|p| p[3] > 0.1).count() > 200);
}

#[test]
fn identical_for_any_thread_count() {
    let vol = raysplit::marschner_lobb(16, 6.0, 0.25).unwrap();
    let tf = TransferFunction::peaks(&[0.3, 0.6], 0.05, &[30.0], &[[1.0, 0.5, 0.2]]).unwrap();
    let cam = raysplit::Camera::orbit(vol.bounds(), 10.0, 20.0, None, 40.0, 37, 29).unwrap();
    let ctrl = RenderControl::default();
    for method in [Method::Split, Method::Stepping] {
        let one =
            raysplit::render(&vol, &tf, &cam, &RenderOptions { method, threads: Some(1), ..Default::default() }, &ctrl)
                .unwrap();
        let three =
            raysplit::render(&vol, &tf, &cam, &RenderOptions { method, threads: Some(3), ..Default::default() }, &ctrl)
                .unwrap();
        assert!(one.data.iter().zip(&three.data).all(|(a, b)| a.to_bits() == b.to_bits()));
    }
}

#[test]
fn tiled_image_equals_the_same_rays_in_order() {
    // An image tall enough to go by bands of tiles gives, pixel for pixel, what the same rays
    // give as a list (chunks in order), in both precisions and with and without the cell mask;
    // wide enough for several runs of tiles per band, the last run and tile cut short.
    let vol = raysplit::marschner_lobb(20, 6.0, 0.25).unwrap();
    let tf = TransferFunction::peaks(&[0.3, 0.6], 0.01, &[200.0], &[[1.0, 0.5, 0.2]]).unwrap();
    let cam = raysplit::Camera::orbit(vol.bounds(), 20.0, 25.0, None, 40.0, 141, 131).unwrap();
    let (mut o, mut d) = (vec![], vec![]);
    for y in 0..131 {
        for x in 0..141 {
            let (a, b) = cam.ray(x, y);
            o.push(a);
            d.push(b);
        }
    }
    let ctrl = RenderControl::default();
    for (precision, skip_empty) in [(Precision::F64, true), (Precision::F32, true), (Precision::F64, false)] {
        let opts = RenderOptions { threads: Some(2), precision, skip_empty, ..Default::default() };
        let img = raysplit::render(&vol, &tf, &cam, &opts, &ctrl).unwrap();
        let list = integrate_rays(&vol, &tf, &o, &d, &opts, &ctrl).unwrap();
        for (i, r) in list.iter().enumerate() {
            for c in 0..4 {
                assert_eq!(img.data[4 * i + c].to_bits(), (r[c] as f32).to_bits(), "pixel {i} channel {c}");
            }
        }
        assert!(img.data.chunks(4).filter(|p| p[3] > 0.1).count() > 300, "not an empty picture");
    }
}

#[test]
fn every_dtype_renders_the_same_values() {
    let vals: Vec<u8> = (0..27u8).map(|i| (i * 7) % 50).collect();
    let ctrl = RenderControl::default();
    let tf = TransferFunction::new(vec![0.0, 50.0], vec![0.0, 0.2], vec![[0.0; 3], [1.0; 3]]).unwrap();
    let mut results = Vec::new();
    let vols = [
        raysplit::Volume::new(vals.clone(), [3, 3, 3], [1.0; 3], [0.0; 3]).unwrap(),
        raysplit::Volume::new(vals.iter().map(|&v| u16::from(v)).collect::<Vec<_>>(), [3, 3, 3], [1.0; 3], [0.0; 3])
            .unwrap(),
        raysplit::Volume::new(vals.iter().map(|&v| i16::from(v)).collect::<Vec<_>>(), [3, 3, 3], [1.0; 3], [0.0; 3])
            .unwrap(),
        raysplit::Volume::new(vals.iter().map(|&v| f32::from(v)).collect::<Vec<_>>(), [3, 3, 3], [1.0; 3], [0.0; 3])
            .unwrap(),
        raysplit::Volume::new(vals.iter().map(|&v| f64::from(v)).collect::<Vec<_>>(), [3, 3, 3], [1.0; 3], [0.0; 3])
            .unwrap(),
    ];
    for v in &vols {
        let r = integrate_rays(
            v,
            &tf,
            &[[-1.0, 0.3, 0.7]],
            &[[1.0, 0.4, 0.3]],
            &RenderOptions { method: Method::Reference, ..Default::default() },
            &ctrl,
        )
        .unwrap();
        results.push(r[0]);
    }
    assert!(results[0][3] > 0.1);
    for r in &results[1..] {
        assert_eq!(r, &results[0]);
    }
}

#[test]
fn bad_arguments_are_errors() {
    let vol = raysplit::marschner_lobb(4, 6.0, 0.25).unwrap();
    let tf = TransferFunction::new(vec![0.0, 1.0], vec![1.0; 2], vec![[1.0; 3]; 2]).unwrap();
    let ctrl = RenderControl::default();
    let e = integrate_rays(&vol, &tf, &[[0.0; 3]], &[], &RenderOptions::default(), &ctrl).unwrap_err();
    assert!(e.to_string().contains("directions"), "{e}");
    let e = integrate_rays(&vol, &tf, &[[0.0; 3]], &[[0.0; 3]], &RenderOptions::default(), &ctrl).unwrap_err();
    assert!(e.to_string().contains("directions"), "{e}");
    let e = integrate_rays(&vol, &tf, &[[f64::NAN, 0.0, 0.0]], &[[1.0, 0.0, 0.0]], &RenderOptions::default(), &ctrl)
        .unwrap_err();
    assert!(e.to_string().contains("origins"), "{e}");
    for (o, field) in [
        (RenderOptions { tolerance: 0.0, ..Default::default() }, "tolerance"),
        (RenderOptions { tolerance: f64::NAN, ..Default::default() }, "tolerance"),
        (RenderOptions { step: -1.0, ..Default::default() }, "step"),
        (RenderOptions { quadrature: Quadrature::Simpson(0), ..Default::default() }, "samples"),
        (RenderOptions { threads: Some(0), ..Default::default() }, "threads"),
    ] {
        let e = integrate_rays(&vol, &tf, &[[0.0; 3]], &[[1.0; 3]], &o, &ctrl).unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
    let cancel = std::sync::atomic::AtomicBool::new(true);
    let e = integrate_rays(
        &vol,
        &tf,
        &[[0.0; 3]],
        &[[1.0; 3]],
        &RenderOptions::default(),
        &RenderControl { cancel: Some(&cancel), progress: None },
    )
    .unwrap_err();
    assert_eq!(e, raysplit::Error::Cancelled);
}

#[test]
fn tolerances_below_rounding_end() {
    // ε = 1e-300 cannot be met; every adaptive rule stops at its rounding instead of refining
    // to its depth limit (2^40 panels a segment in f64, which never ended), and f64 lands
    // within rounding of the reference. Colour ramps and narrow peaks make the quadrature run.
    let mut rng = Rng(23);
    let ctrl = RenderControl::default();
    for case in 0..4 {
        let vol = random_volume(&mut rng, 5);
        let tf = if case % 2 == 0 {
            let peaks =
                TransferFunction::peaks(&[0.3, 0.6], 0.002, &[800.0], &[[1.0, 0.5, 0.0], [0.0, 1.0, 0.2]]).unwrap();
            let a: Vec<(f64, f64)> = peaks.density().iter().zip(peaks.absorption()).map(|(&d, &a)| (d, a)).collect();
            TransferFunction::from_axes(&a, &[(0.0, [1.0, 0.0, 0.0]), (1.0, [0.0, 0.0, 1.0])]).unwrap()
        } else {
            random_tf(&mut rng, 5, 8.0)
        };
        let (o, d) = random_rays(&mut rng, &vol, 12);
        let reference = RenderOptions { method: Method::Reference, ..Default::default() };
        let r = integrate_rays(&vol, &tf, &o, &d, &reference, &ctrl).unwrap();
        let tiny = RenderOptions { tolerance: 1e-300, quadrature: Quadrature::Adaptive, ..Default::default() };
        let f64_opts = RenderOptions { precision: Precision::F64, ..tiny.clone() };
        let s = integrate_rays(&vol, &tf, &o, &d, &f64_opts, &ctrl).unwrap();
        let (e, i) = max_err(&r, &s);
        assert!(e < 1e-9, "case {case}: f64 at ε = 1e-300 off the reference by {e:e} at ray {i}");
        let direct = RenderOptions { emission: raysplit::Emission::Direct, ..f64_opts.clone() };
        let s = integrate_rays(&vol, &tf, &o, &d, &direct, &ctrl).unwrap();
        let (e, i) = max_err(&r, &s);
        assert!(e < 1e-9, "case {case}: direct f64 at ε = 1e-300 off the reference by {e:e} at ray {i}");
        for opts in [
            RenderOptions { precision: Precision::F32, ..tiny.clone() },
            RenderOptions { shading: Some(raysplit::Shading::default()), ..f64_opts.clone() },
        ] {
            let s = integrate_rays(&vol, &tf, &o, &d, &opts, &ctrl).unwrap();
            assert!(s.iter().flatten().all(|x| x.is_finite()), "case {case}: {opts:?}");
        }
    }
}
