//! Step transfer functions (two control points at one position, right-continuous: DESIGN §3):
//! closed forms on a linear ramp, random grids against the independent world-space integrator,
//! and every path (vector or scalar, mask or not) giving the same image.
#![allow(clippy::unwrap_used)]

mod common;

use common::{independent, random_rays, random_volume, Rng};
use raysplit::{
    integrate_rays, render, Camera, Method, Quadrature, RenderControl, RenderOptions, Shading, TransferFunction, Volume,
};

/// v = x on a grid of `n` vertices along x (spacing 1): a ray along +x at height (y, z) sees
/// v(t) = t − 1 from its origin at x = −1.
fn ramp(n: usize) -> Volume {
    let data: Vec<f64> = (0..n * 3 * 3).map(|i| (i % n) as f64).collect();
    Volume::new(data, [n, 3, 3], [1.0; 3], [0.0; 3]).unwrap()
}

fn along_x() -> (Vec<[f64; 3]>, Vec<[f64; 3]>) {
    (vec![[-1.0, 1.3, 0.6], [-1.0, 0.5, 1.5]], vec![[1.0, 0.0, 0.0]; 2])
}

fn check(name: &str, got: &[[f64; 4]], want: [f64; 4], tol: f64) {
    for (i, g) in got.iter().enumerate() {
        for c in 0..4 {
            assert!((g[c] - want[c]).abs() <= tol, "{name}, ray {i}: {g:?}, want {want:?}");
        }
    }
}

#[test]
fn absorption_and_colour_steps_in_closed_form() {
    // Ramp 0 … 9; σ jumps from 0 to a at p = 3.7 (a control point between vertices, so inside
    // a cell, and one on a vertex, p = 5).
    let vol = ramp(10);
    let ctrl = RenderControl::default();
    let (o, d) = along_x();
    let (a, c) = (0.35, [0.9, 0.4, 0.1]);
    for p in [3.7, 5.0] {
        let tf = TransferFunction::new(vec![0.0, p, p, 9.0], vec![0.0, 0.0, a, a], vec![c; 4]).unwrap();
        let alpha = 1.0 - (-a * (9.0 - p)).exp();
        let want = [c[0] * alpha, c[1] * alpha, c[2] * alpha, alpha];
        for (name, opts, tol) in [
            ("reference", RenderOptions { method: Method::Reference, ..RenderOptions::default() }, 1e-12),
            ("split", RenderOptions::default(), 1e-3),
            ("split simpson", RenderOptions { quadrature: Quadrature::Simpson(10), ..RenderOptions::default() }, 1e-3),
            ("split f32", RenderOptions { precision: raysplit::Precision::F32, ..RenderOptions::default() }, 1e-5),
            // Unit spacing along the ramp: σ per unit of value is σ per unit length.
            ("scale_invariant", RenderOptions { method: Method::ScaleInvariant, ..RenderOptions::default() }, 1e-3),
        ] {
            let got = integrate_rays(&vol, &tf, &o, &d, &opts, &ctrl).unwrap();
            check(&format!("{name}, step at {p}"), &got, want, tol);
        }
        // Stepping samples σ at midpoints: the step costs at most one step's worth.
        let step = RenderOptions { method: Method::Stepping, step: 0.01, ..RenderOptions::default() };
        check(&format!("stepping, step at {p}"), &integrate_rays(&vol, &tf, &o, &d, &step, &ctrl).unwrap(), want, 0.01);
    }
    // A colour step at p with constant σ: C = c1·(1 − e^{−a·p}) + e^{−a·p}·c2·(1 − e^{−a·(9 − p)}).
    let (c1, c2, p) = ([0.2, 0.3, 0.9], [1.0, 0.8, 0.1], 4.25);
    let tf = TransferFunction::new(vec![0.0, p, p, 9.0], vec![a; 4], vec![c1, c1, c2, c2]).unwrap();
    let (a1, t1) = (1.0 - (-a * p).exp(), (-a * p).exp());
    let a2 = 1.0 - (-a * (9.0 - p)).exp();
    let want = [0, 1, 2].map(|k| c1[k] * a1 + t1 * c2[k] * a2);
    let want = [want[0], want[1], want[2], 1.0 - (-a * 9.0f64).exp()];
    for (name, opts, tol) in [
        ("reference", RenderOptions { method: Method::Reference, ..RenderOptions::default() }, 1e-12),
        ("split", RenderOptions::default(), 1e-3),
        ("split direct", RenderOptions { emission: raysplit::Emission::Direct, ..RenderOptions::default() }, 1e-3),
    ] {
        let got = integrate_rays(&vol, &tf, &o, &d, &opts, &ctrl).unwrap();
        check(&format!("{name}, colour step"), &got, want, tol);
    }
    // Shaded split on a ramp along x seen along x: the gradient is parallel to the ray, so the
    // headlight gives every colour c the shade (ambient + diffuse)·c + specular, white.
    let sh = Shading::default();
    let shade = |c: [f64; 3]| c.map(|x| (sh.ambient + sh.diffuse) * x + sh.specular);
    let (s1, s2) = (shade(c1), shade(c2));
    let want = [s1[0] * a1 + t1 * s2[0] * a2, s1[1] * a1 + t1 * s2[1] * a2, s1[2] * a1 + t1 * s2[2] * a2, want[3]];
    let shaded = RenderOptions { shading: Some(sh), ..RenderOptions::default() };
    let got = integrate_rays(&vol, &tf, &o, &d, &shaded, &ctrl).unwrap();
    check("shaded split, colour step", &got, want, 1e-3);
}

fn random_step_tf(rng: &mut Rng) -> TransferFunction {
    // Four or five distinct positions, some of them steps (σ and colour jump).
    let mut pos: Vec<f64> = (0..5).map(|_| rng.uniform(0.0, 1.0)).collect();
    pos.sort_by(f64::total_cmp);
    let mut density = Vec::new();
    for (i, &x) in pos.iter().enumerate() {
        density.push(x);
        if i % 2 == 1 || rng.uniform(0.0, 1.0) < 0.3 {
            density.push(x);
        }
    }
    let absorption =
        density.iter().map(|_| if rng.uniform(0.0, 1.0) < 0.3 { 0.0 } else { rng.uniform(0.0, 3.0) }).collect();
    let color = density.iter().map(|_| [rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0)]).collect();
    TransferFunction::new(density, absorption, color).unwrap()
}

#[test]
fn random_grids_against_the_independent_integrator() {
    let mut rng = Rng(404);
    let ctrl = RenderControl::default();
    for case in 0..6 {
        let vol = random_volume(&mut rng, 6);
        let tf = random_step_tf(&mut rng);
        let (o, d) = random_rays(&mut rng, &vol, 30);
        let h = 2e-5 * vol.min_spacing();
        let want: Vec<[f64; 4]> = o.iter().zip(&d).map(|(&o, &d)| independent(&vol, &tf, o, d, h)).collect();
        let reference = integrate_rays(
            &vol,
            &tf,
            &o,
            &d,
            &RenderOptions { method: Method::Reference, ..RenderOptions::default() },
            &ctrl,
        )
        .unwrap();
        let split = integrate_rays(&vol, &tf, &o, &d, &RenderOptions::default(), &ctrl).unwrap();
        for i in 0..o.len() {
            for c in 0..4 {
                // Midpoint steps of h: a jump of σ or c costs about σ·h per crossing.
                let (r, w, s) = (reference[i][c], want[i][c], split[i][c]);
                assert!(
                    (r - w).abs() < 3e-4,
                    "case {case} ray {i}: reference {:?}, independent {:?}",
                    reference[i],
                    want[i]
                );
                assert!(
                    (s - r).abs() <= 1e-3,
                    "case {case} ray {i}: split {:?}, reference {:?}",
                    split[i],
                    reference[i]
                );
            }
        }
    }
}

#[test]
fn step_images_are_the_same_on_every_path() {
    let mut rng = Rng(12);
    let ctrl = RenderControl::default();
    let vol = raysplit::marschner_lobb(40, 6.0, 0.25).unwrap();
    for case in 0..3 {
        let tf = random_step_tf(&mut rng);
        let cam = Camera::orbit(vol.bounds(), 20.0 + 40.0 * case as f64, 25.0, None, 40.0, 48, 48).unwrap();
        let base = render(&vol, &tf, &cam, &RenderOptions::default(), &ctrl).unwrap();
        for opts in [
            RenderOptions { simd: false, ..RenderOptions::default() },
            RenderOptions { skip_empty: false, simd: false, ..RenderOptions::default() },
        ] {
            let img = render(&vol, &tf, &cam, &opts, &ctrl).unwrap();
            assert!(img.data.iter().zip(&base.data).all(|(a, b)| a.to_bits() == b.to_bits()), "case {case}: {opts:?}");
        }
        let reference =
            render(&vol, &tf, &cam, &RenderOptions { method: Method::Reference, ..RenderOptions::default() }, &ctrl)
                .unwrap();
        let e = base.data.iter().zip(&reference.data).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(e <= 1e-3, "case {case}: split {e:e} from the reference");
        assert!(base.data.iter().any(|&x| x > 0.05), "case {case}: empty image");
    }
}

#[test]
fn cells_ending_at_a_step_down_are_not_skipped() {
    // Values 0 and 5 only, σ rising from 0 at 0 to 0.8 just below 5 and 0 from 5 on: a cell's
    // corner range [0, 5] has σ = 0 at both ends and at no control point inside, yet σ > 0
    // strictly between. The emptiness test (cell mask and per cell) must keep those cells.
    let mut rng = Rng(8);
    let data: Vec<u8> = (0..9 * 9 * 9).map(|_| if rng.uniform(0.0, 1.0) < 0.5 { 0 } else { 5 }).collect();
    let vol = Volume::new(data, [9; 3], [1.0; 3], [0.0; 3]).unwrap();
    let tf =
        TransferFunction::new(vec![0.0, 5.0, 5.0, 10.0], vec![0.0, 0.8, 0.0, 0.0], vec![[0.9, 0.6, 0.3]; 4]).unwrap();
    let ctrl = RenderControl::default();
    let (o, d) = random_rays(&mut rng, &vol, 30);
    let want: Vec<[f64; 4]> = o.iter().zip(&d).map(|(&o, &d)| independent(&vol, &tf, o, d, 2e-5)).collect();
    assert!(want.iter().filter(|w| w[3] > 0.2).count() > 10, "the scene shows too little");
    for opts in [
        RenderOptions { method: Method::Reference, ..RenderOptions::default() },
        RenderOptions { method: Method::Reference, skip_empty: false, ..RenderOptions::default() },
    ] {
        let got = integrate_rays(&vol, &tf, &o, &d, &opts, &ctrl).unwrap();
        for (i, (g, w)) in got.iter().zip(&want).enumerate() {
            assert!((0..4).all(|c| (g[c] - w[c]).abs() < 2e-4), "ray {i}: {g:?}, independent {w:?} ({opts:?})");
        }
    }
    let cam = Camera::orbit(vol.bounds(), 30.0, 20.0, None, 40.0, 40, 40).unwrap();
    let img = render(&vol, &tf, &cam, &RenderOptions::default(), &ctrl).unwrap();
    let reference = render(
        &vol,
        &tf,
        &cam,
        &RenderOptions { method: Method::Reference, skip_empty: false, ..RenderOptions::default() },
        &ctrl,
    )
    .unwrap();
    let e = img.data.iter().zip(&reference.data).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
    assert!(e <= 1e-3, "split with a cell mask {e:e} from the unskipped reference");
}
