//! The other modes against closed forms and the reference: pre-integration, scale-invariant
//! DVR, isosurfaces, shading.
#![allow(clippy::unwrap_used)]

mod common;

use common::{random_rays, random_volume, Rng};
use raysplit::integrate::{cell_cubic, for_each_crossing, RootBudget};
use raysplit::{integrate_rays, Method, Precision, RenderControl, RenderOptions, Shading, TransferFunction, Volume};

fn run(vol: &Volume, tf: &TransferFunction, o: [f64; 3], d: [f64; 3], opts: &RenderOptions) -> [f64; 4] {
    integrate_rays(vol, tf, &[o], &[d], opts, &RenderControl::default()).unwrap()[0]
}

/// The largest per-channel difference (NaN counts as the worst).
fn max_err(a: &[[f64; 4]], b: &[[f64; 4]]) -> f64 {
    common::max_err(a, b).0
}

fn opts(method: Method) -> RenderOptions {
    RenderOptions { method, tolerance: 1e-6, ..RenderOptions::default() }
}

#[test]
fn preintegrated_constant_volume_is_exact() {
    // v_front == v_back everywhere: the 1-D form would divide by zero; the 2-D table is exact.
    let vol = Volume::new(vec![0.5f32; 27], [3, 3, 3], [1.0; 3], [0.0; 3]).unwrap();
    let tf = TransferFunction::new(vec![0.0, 1.0], vec![0.7, 0.7], vec![[0.2, 0.5, 0.9]; 2]).unwrap();
    for step in [0.3, 0.5, 1.0] {
        let got =
            run(&vol, &tf, [-1.0, 1.0, 1.0], [1.0, 0.0, 0.0], &RenderOptions { step, ..opts(Method::Preintegrated) });
        let a = 1.0 - (-0.7f64 * 2.0).exp();
        for (c, w) in [0.2 * a, 0.5 * a, 0.9 * a, a].iter().enumerate() {
            assert!((got[c] - w).abs() < 1e-6, "step {step}: {got:?}");
        }
    }
}

#[test]
fn preintegrated_converges_to_reference() {
    let mut rng = Rng(3);
    let vol = random_volume(&mut rng, 6);
    let tf = TransferFunction::new(
        vec![0.0, 0.3, 0.5, 0.8, 1.0],
        vec![0.0, 2.0, 0.5, 3.0, 0.0],
        vec![[1.0, 0.2, 0.1], [0.9, 0.9, 0.2], [0.1, 1.0, 0.3], [0.2, 0.3, 1.0], [1.0, 1.0, 1.0]],
    )
    .unwrap();
    let (o, d) = random_rays(&mut rng, &vol, 64);
    let ctrl = RenderControl::default();
    let r = integrate_rays(&vol, &tf, &o, &d, &opts(Method::Reference), &ctrl).unwrap();
    let mut errs = Vec::new();
    for (step, n) in [(0.5, 32), (0.1, 128), (0.02, 512)] {
        let p = RenderOptions { step, table_size: n, ..opts(Method::Preintegrated) };
        errs.push(max_err(&integrate_rays(&vol, &tf, &o, &d, &p, &ctrl).unwrap(), &r));
    }
    assert!(errs[0] > errs[1] && errs[1] > errs[2], "not converging: {errs:?}");
    assert!(errs[2] < 2e-3, "{errs:?}");
    // Pre-integration's case: a narrow peak on smooth data, where midpoint stepping at the same
    // step misses the peak and the table catches it.
    let vol = raysplit::marschner_lobb(16, 6.0, 0.25).unwrap();
    let tf = TransferFunction::peaks(&[0.5], 0.01, &[400.0], &[[1.0, 0.6, 0.2]]).unwrap();
    let (o, d) = random_rays(&mut rng, &vol, 64);
    let r = integrate_rays(&vol, &tf, &o, &d, &opts(Method::Reference), &ctrl).unwrap();
    let s = integrate_rays(&vol, &tf, &o, &d, &RenderOptions { step: 0.5, ..opts(Method::Stepping) }, &ctrl).unwrap();
    let p = integrate_rays(
        &vol,
        &tf,
        &o,
        &d,
        &RenderOptions { step: 0.5, table_size: 1024, ..opts(Method::Preintegrated) },
        &ctrl,
    )
    .unwrap();
    assert!(max_err(&p, &r) < 0.5 * max_err(&s, &r), "preint {} vs stepping {}", max_err(&p, &r), max_err(&s, &r));
}

fn ramp(n: usize, spacing: f64) -> Volume {
    // v = x / (n − 1) ∈ [0, 1] along x.
    let data: Vec<f64> = (0..n * 2 * 2).map(|i| (i % n) as f64 / (n - 1) as f64).collect();
    Volume::new(data, [n, 2, 2], [spacing, 1.0, 1.0], [0.0; 3]).unwrap()
}

#[test]
fn scale_invariant_does_not_depend_on_ramp_length() {
    // σ per unit value, piecewise linear: τ = ∫0^1 σ(v) dv = 0.5·(0 + 4)·0.5 + 0.5·(4 + 2)·0.5 = 2.5.
    let tf = TransferFunction::new(vec![0.0, 0.5, 1.0], vec![0.0, 4.0, 2.0], vec![[0.3, 0.6, 0.9]; 3]).unwrap();
    let want_a = 1.0 - (-2.5f64).exp();
    for (n, spacing) in [(5, 1.0), (5, 7.0), (11, 0.25), (3, 100.0)] {
        let vol = ramp(n, spacing);
        let len = (n - 1) as f64 * spacing;
        for si_stepping in [false, true] {
            let o = RenderOptions { si_stepping, step: 0.01, ..opts(Method::ScaleInvariant) };
            let got = run(&vol, &tf, [-1.0, 0.5, 0.5], [1.0, 0.0, 0.0], &o);
            let tol = if si_stepping { 1e-4 } else { 1e-9 };
            assert!((got[3] - want_a).abs() < tol, "n {n}, length {len}, stepping {si_stepping}: {got:?}");
            assert!((got[1] - 0.6 * want_a).abs() < tol);
        }
    }
}

#[test]
fn scale_invariant_stepping_converges_to_analytic() {
    let mut rng = Rng(9);
    let vol = random_volume(&mut rng, 5);
    let tf = TransferFunction::new(
        vec![0.1, 0.4, 0.6, 0.9],
        vec![0.0, 3.0, 1.0, 0.0],
        vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]],
    )
    .unwrap();
    let (o, d) = random_rays(&mut rng, &vol, 32);
    let ctrl = RenderControl::default();
    let a = integrate_rays(&vol, &tf, &o, &d, &opts(Method::ScaleInvariant), &ctrl).unwrap();
    let mut last = f64::INFINITY;
    for step in [0.2, 0.02, 0.002] {
        let s = integrate_rays(
            &vol,
            &tf,
            &o,
            &d,
            &RenderOptions { si_stepping: true, step, ..opts(Method::ScaleInvariant) },
            &ctrl,
        )
        .unwrap();
        let e = max_err(&a, &s);
        assert!(e < last, "step {step}: {e}");
        last = e;
    }
    assert!(last < 1e-3, "{last}");
}

/// A 2×2×2 cell with v = 2t(1 − t) along the diagonal x = y = t (corners 0, 1, 1, 0 in
/// z = 0 and z = 1): the value rises to 0.5 and falls back inside the one cell.
fn bump() -> Volume {
    Volume::new(vec![0.0f64, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0], [2, 2, 2], [1.0; 3], [0.0; 3]).unwrap()
}

#[test]
fn isosurface_hits_match_independent_roots() {
    let iso = 0.499;
    // 2t(1 − t) = iso ⇔ t = (1 ± √(1 − 2·iso)) / 2, in grid units along x (and y).
    let r = (1.0f64 - 2.0 * iso).sqrt();
    let want = [(1.0 - r) / 2.0, (1.0 + r) / 2.0];
    let vol = bump();
    let corners: [f64; 8] = [0.0, 1.0, 1.0, 0.0, 0.0, 1.0, 1.0, 0.0];
    let inv = 1.0 / 2f64.sqrt();
    let cubic = cell_cubic(&corners, [0.0, 0.0, 0.5], [inv, inv, 0.0]);
    let mut hits = vec![];
    for_each_crossing(&cubic, 2f64.sqrt(), &[iso], &mut RootBudget::exact(), |s, _, _| {
        hits.push(s * inv);
        true
    });
    assert_eq!(hits.len(), 2, "{hits:?}");
    for (h, w) in hits.iter().zip(want) {
        assert!((h - w).abs() < 1e-12, "hit {h} vs root {w}");
    }
    // Both crossings blend: α = 1 − (1 − a)², colour front to back.
    let o = RenderOptions { isovalues: vec![iso], iso_colors: vec![[1.0, 0.5, 0.0, 0.5]], ..opts(Method::Isosurfaces) };
    let got = run(
        &vol,
        &TransferFunction::new(vec![0.0, 1.0], vec![0.0; 2], vec![[0.0; 3]; 2]).unwrap(),
        [-1.0, -1.0, 0.5],
        [1.0, 1.0, 0.0],
        &o,
    );
    assert!(
        (got[3] - 0.75).abs() < 1e-12 && (got[0] - 0.75).abs() < 1e-12 && (got[1] - 0.375).abs() < 1e-12,
        "{got:?}"
    );
    // Constant stepping at 0.1 voxel through a thin peak at the same value misses the bump.
    let tf = TransferFunction::peaks(&[iso], 0.001, &[5000.0], &[[1.0, 0.5, 0.0]]).unwrap();
    let s = run(&vol, &tf, [-1.0, -1.0, 0.5], [1.0, 1.0, 0.0], &RenderOptions { step: 0.1, ..opts(Method::Stepping) });
    let r = run(&vol, &tf, [-1.0, -1.0, 0.5], [1.0, 1.0, 0.0], &opts(Method::Reference));
    assert!(s[3] < 0.05 && r[3] > 0.5, "stepping {s:?}, reference {r:?}");
}

#[test]
fn isosurfaces_blend_front_to_back() {
    let vol = ramp(5, 1.0);
    let tf = TransferFunction::new(vec![0.0, 1.0], vec![0.0; 2], vec![[0.0; 3]; 2]).unwrap();
    let o = RenderOptions {
        isovalues: vec![0.6, 0.3],
        iso_colors: vec![[0.0, 0.0, 1.0, 0.5], [1.0, 0.0, 0.0, 0.25]],
        ..opts(Method::Isosurfaces)
    };
    // Forward: 0.3 (red, 0.25) first, then 0.6 (blue, 0.5).
    let f = run(&vol, &tf, [-1.0, 0.5, 0.5], [1.0, 0.0, 0.0], &o);
    let want_f = [0.25, 0.0, 0.75 * 0.5, 0.25 + 0.75 * 0.5];
    let b = run(&vol, &tf, [10.0, 0.5, 0.5], [-1.0, 0.0, 0.0], &o);
    let want_b = [0.5 * 0.25, 0.0, 0.5, 0.5 + 0.5 * 0.25];
    for c in 0..4 {
        assert!((f[c] - want_f[c]).abs() < 1e-12 && (b[c] - want_b[c]).abs() < 1e-12, "{f:?} {b:?}");
    }
}

#[test]
fn shading_closed_form_on_a_ramp() {
    // Gradient along +x, ray along x: |n·l| = 1, so every sample is c·(ka + kd) + ks.
    let vol = ramp(5, 1.0);
    let tf = TransferFunction::new(vec![0.0, 1.0], vec![0.5, 0.5], vec![[0.2, 0.4, 0.8]; 2]).unwrap();
    let sh = Shading { ambient: 0.2, diffuse: 0.5, specular: 0.3, shininess: 8.0 };
    let a = 1.0 - (-0.5f64 * 4.0).exp();
    let want: Vec<f64> = [0.2, 0.4, 0.8].iter().map(|c| (c * 0.7 + 0.3) * a).collect();
    for m in [Method::Split, Method::Stepping] {
        let o = RenderOptions { shading: Some(sh), step: 0.01, ..opts(m) };
        let got = run(&vol, &tf, [-1.0, 0.5, 0.5], [1.0, 0.0, 0.0], &o);
        for c in 0..3 {
            assert!((got[c] - want[c]).abs() < 1e-6, "{m:?}: {got:?} vs {want:?}");
        }
        // Looking across the gradient (along y): |n·l| = 0 → ambient only, no specular.
        let got = run(&vol, &tf, [2.0, -1.0, 0.5], [0.0, 1.0, 0.0], &o);
        let a1 = 1.0 - (-0.5f64).exp();
        assert!((got[2] - 0.8 * 0.2 * a1).abs() < 1e-6, "{m:?}: {got:?}");
    }
    // Where σ = 0 shading adds nothing (the specular term is emission, weighted by σ).
    let empty = TransferFunction::new(vec![0.0, 1.0], vec![0.0, 0.0], vec![[1.0; 3]; 2]).unwrap();
    let o = RenderOptions { shading: Some(sh), ..opts(Method::Split) };
    assert_eq!(run(&vol, &empty, [-1.0, 0.5, 0.5], [1.0, 0.0, 0.0], &o), [0.0; 4]);
}

#[test]
fn shaded_split_and_stepping_agree() {
    let vol = raysplit::marschner_lobb(12, 6.0, 0.25).unwrap();
    let tf = TransferFunction::peaks(&[0.3, 0.6], 0.1, &[20.0], &[[0.9, 0.5, 0.2], [0.2, 0.6, 0.9]]).unwrap();
    let mut rng = Rng(4);
    let (o, d) = random_rays(&mut rng, &vol, 40);
    let ctrl = RenderControl::default();
    let sh = Some(Shading::default());
    let a = integrate_rays(
        &vol,
        &tf,
        &o,
        &d,
        &RenderOptions { shading: sh, precision: Precision::F64, ..opts(Method::Split) },
        &ctrl,
    )
    .unwrap();
    let b =
        integrate_rays(&vol, &tf, &o, &d, &RenderOptions { shading: sh, step: 0.002, ..opts(Method::Stepping) }, &ctrl)
            .unwrap();
    assert!(max_err(&a, &b) < 1e-3, "{}", max_err(&a, &b));
    let unshaded = integrate_rays(&vol, &tf, &o, &d, &opts(Method::Split), &ctrl).unwrap();
    assert!(max_err(&a, &unshaded) > 1e-2, "shading changed nothing");
}

#[test]
fn mode_options_are_validated() {
    let vol = bump();
    let tf = TransferFunction::new(vec![0.0, 1.0], vec![1.0; 2], vec![[1.0; 3]; 2]).unwrap();
    let ctrl = RenderControl::default();
    for (o, field) in [
        (opts(Method::Isosurfaces), "isovalues"),
        (
            RenderOptions { isovalues: vec![0.5, 0.5], iso_colors: vec![[1.0; 4]], ..opts(Method::Isosurfaces) },
            "distinct",
        ),
        (
            RenderOptions { isovalues: vec![0.5, f64::NAN], iso_colors: vec![[1.0; 4]], ..opts(Method::Isosurfaces) },
            "isovalues",
        ),
        (
            RenderOptions { isovalues: vec![0.2, 0.5], iso_colors: vec![[1.0; 4]; 3], ..opts(Method::Isosurfaces) },
            "iso_colors",
        ),
        (
            RenderOptions { isovalues: vec![0.5], iso_colors: vec![[1.0, 1.0, 2.0, 1.0]], ..opts(Method::Isosurfaces) },
            "iso_colors",
        ),
        (RenderOptions { table_size: 1, ..opts(Method::Preintegrated) }, "table_size"),
        (
            RenderOptions { shading: Some(Shading { ambient: -1.0, ..Shading::default() }), ..opts(Method::Split) },
            "shading",
        ),
        (RenderOptions { shading: Some(Shading::default()), ..opts(Method::Reference) }, "shading"),
    ] {
        let e = integrate_rays(&vol, &tf, &[[0.0; 3]], &[[1.0; 3]], &o, &ctrl).unwrap_err();
        assert!(e.to_string().contains(field), "{e}");
    }
}

#[test]
fn kept_cell_mask_serves_only_its_own_test() {
    // A volume keeps its last cell mask between renders: each render after another transfer
    // function, precision or mode must equal the same render on a fresh volume, bit for bit.
    let n = 12;
    let make = || raysplit::marschner_lobb(n, 6.0, 0.25).unwrap();
    let peaks =
        |c: f64| TransferFunction::peaks(&[c, c + 0.3], 0.01, &[300.0], &[[1.0, 0.3, 0.1], [0.2, 0.9, 0.3]]).unwrap();
    let (tf_a, tf_b) = (peaks(0.2), peaks(0.35));
    // A large image over a small volume: the mask is built.
    let cam = raysplit::Camera::orbit(make().bounds(), 30.0, 25.0, None, 45.0, 64, 48).unwrap();
    let ctrl = RenderControl::default();
    let split = opts(Method::Split);
    let f32 = RenderOptions { precision: Precision::F32, tolerance: 1e-3, ..opts(Method::Split) };
    let iso = |v: f64| RenderOptions {
        isovalues: vec![v],
        iso_colors: vec![[1.0, 0.5, 0.2, 0.5]],
        ..opts(Method::Isosurfaces)
    };
    let kept = make();
    let sequence = [
        (&tf_a, split.clone()),
        (&tf_b, split.clone()),
        (&tf_b, f32.clone()),
        (&tf_a, iso(0.3)),
        (&tf_a, iso(0.6)),
        (&tf_a, split.clone()),
        (&tf_a, split),
    ];
    for (i, (tf, o)) in sequence.iter().enumerate() {
        let got = raysplit::render(&kept, tf, &cam, o, &ctrl).unwrap();
        let fresh = raysplit::render(&make(), tf, &cam, o, &ctrl).unwrap();
        assert!(got.data.iter().any(|&x| x > 0.02), "render {i}: empty image");
        assert!(got.data.iter().zip(&fresh.data).all(|(a, b)| a.to_bits() == b.to_bits()), "render {i} differs");
    }
    // Too few rays to build a mask, but the kept one (tf_a, split) serves them.
    let small = raysplit::Camera::orbit(make().bounds(), 30.0, 25.0, None, 45.0, 4, 3).unwrap();
    let got = raysplit::render(&kept, &tf_a, &small, &opts(Method::Split), &ctrl).unwrap();
    let fresh = raysplit::render(&make(), &tf_a, &small, &opts(Method::Split), &ctrl).unwrap();
    assert!(got.data.iter().zip(&fresh.data).all(|(a, b)| a.to_bits() == b.to_bits()), "small render differs");
}

#[test]
fn empty_space_skipping_is_bit_identical() {
    // Narrow peaks leave most blocks and cells empty; skipping them must change no bit. The
    // two small volumes under a large image also build the per-render cell mask; one peak near
    // the top of the value range leaves wide empty regions, which rays leap across.
    for (n, w, h, centres, width) in [
        (40, 48, 40, &[0.25, 0.5, 0.75][..], 0.002),
        (12, 64, 48, &[0.25, 0.5, 0.75], 0.002),
        (20, 128, 96, &[0.9], 0.05),
    ] {
        let vol = raysplit::marschner_lobb(n, 6.0, 0.25).unwrap();
        let tf = TransferFunction::peaks(
            centres,
            width,
            &[1000.0],
            &[[1.0, 0.3, 0.1], [0.2, 0.9, 0.3], [0.1, 0.3, 1.0]][..centres.len()],
        )
        .unwrap();
        let cam = raysplit::Camera::orbit(vol.bounds(), 30.0, 25.0, None, 45.0, w, h).unwrap();
        let ctrl = RenderControl::default();
        let iso = RenderOptions {
            isovalues: vec![0.3, 0.6],
            iso_colors: vec![[1.0, 0.5, 0.2, 0.5]],
            ..opts(Method::Isosurfaces)
        };
        for base in [
            opts(Method::Split),
            RenderOptions { precision: Precision::F32, tolerance: 1e-3, ..opts(Method::Split) },
            opts(Method::Reference),
            opts(Method::ScaleInvariant),
            RenderOptions { shading: Some(Shading::default()), tolerance: 1e-3, ..opts(Method::Split) },
            iso,
        ] {
            let on = raysplit::render(&vol, &tf, &cam, &base, &ctrl).unwrap();
            let off =
                raysplit::render(&vol, &tf, &cam, &RenderOptions { skip_empty: false, ..base.clone() }, &ctrl).unwrap();
            assert!(on.data.iter().any(|&x| x > 0.05), "{:?}: empty image", base.method);
            assert!(
                on.data.iter().zip(&off.data).all(|(a, b)| a.to_bits() == b.to_bits()),
                "{:?} differs",
                base.method
            );
        }
    }
}
