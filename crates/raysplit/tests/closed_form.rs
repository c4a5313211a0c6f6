//! Every method against scenes with known answers (pbrt-style integrator tests).
#![allow(clippy::unwrap_used)]

mod common;

use raysplit::{integrate_rays, Method, Precision, Quadrature, RenderControl, RenderOptions, TransferFunction, Volume};

/// All method configurations under test, with the error each must reach on a closed form.
fn configs() -> Vec<(&'static str, RenderOptions, f64)> {
    let base = RenderOptions { tolerance: 1e-6, ..RenderOptions::default() };
    let f32b = RenderOptions { precision: Precision::F32, tolerance: 1e-4, ..base.clone() };
    let f64b = RenderOptions { precision: Precision::F64, ..base.clone() };
    vec![
        ("reference", RenderOptions { method: Method::Reference, ..base.clone() }, 1e-11),
        ("split adaptive f64", f64b.clone(), 1e-6),
        ("split simpson-10 f64", RenderOptions { quadrature: Quadrature::Simpson(10), ..f64b.clone() }, 1e-6),
        ("split adaptive f32", f32b.clone(), 1e-4),
        ("split direct f64", RenderOptions { emission: raysplit::Emission::Direct, ..f64b.clone() }, 1e-6),
        ("stepping 0.01 f64", RenderOptions { method: Method::Stepping, step: 0.01, ..f64b.clone() }, 1e-6),
        ("stepping 0.05 f32", RenderOptions { method: Method::Stepping, step: 0.05, ..f32b.clone() }, 2e-4),
    ]
}

fn run(vol: &Volume, tf: &TransferFunction, o: [f64; 3], d: [f64; 3], opts: &RenderOptions) -> [f64; 4] {
    integrate_rays(vol, tf, &[o], &[d], opts, &RenderControl::default()).unwrap()[0]
}

fn assert_close(name: &str, what: &str, got: [f64; 4], want: [f64; 4], tol: f64) {
    for c in 0..4 {
        assert!((got[c] - want[c]).abs() <= tol, "{name}, {what}: channel {c}: got {got:?}, want {want:?} (tol {tol})");
    }
}

#[test]
fn constant_volume_all_rays() {
    // 5 × 4 × 3 vertices, spacing (0.5, 1, 2): box [0, 2] × [0, 3] × [0, 4].
    let vol = Volume::new(vec![0.5f32; 60], [5, 4, 3], [0.5, 1.0, 2.0], [0.0; 3]).unwrap();
    let sigma = 0.7;
    let rgb = [0.2, 0.6, 1.0];
    let tf = TransferFunction::new(vec![0.0, 1.0], vec![sigma; 2], vec![rgb; 2]).unwrap();
    // (description, origin, direction, length inside the box) — lengths computed by hand.
    let rays: Vec<(&str, [f64; 3], [f64; 3], f64)> = vec![
        ("axis x", [-1.0, 1.5, 2.0], [1.0, 0.0, 0.0], 2.0),
        ("axis -z", [1.0, 1.5, 9.0], [0.0, 0.0, -3.0], 4.0),
        ("diagonal", [-1.0, -1.5, -2.0], [2.0, 3.0, 4.0], 29f64.sqrt()),
        ("along an edge", [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], 2.0),
        ("along the far edge", [0.0, 3.0, 10.0], [0.0, -0.0, -1.0], 4.0),
        ("through a corner", [-0.5, -0.5, 0.0], [1.0, 1.0, 0.0], 2.0 * 2f64.sqrt()),
        ("through inner vertices", [-0.5, -1.0, 0.0], [0.5, 1.0, 0.0], 3.0 * 1.25f64.sqrt()),
        ("grazing a face", [-3.0, 3.0, 1.0], [1.0, 0.0, 0.5], 2.0 * 1.25f64.sqrt()),
        ("starting inside", [1.0, 1.0, 1.0], [0.0, 1.0, 0.0], 2.0),
        ("starting on the exit face", [2.0, 1.0, 1.0], [1.0, 0.0, 0.0], 0.0),
        ("missing", [-1.0, 5.0, 1.0], [1.0, 0.0, 0.0], 0.0),
        ("touching an edge only", [1.0, -1.0, 2.0], [1.0, 1.0, 0.0], 0.0),
        ("touching a corner only", [1.0, -1.0, 3.0], [1.0, 1.0, 1.0], 0.0),
    ];
    for (name, opts, tol) in configs() {
        for &(what, o, d, len) in &rays {
            let alpha = -(-sigma * len).exp_m1();
            let want = [rgb[0] * alpha, rgb[1] * alpha, rgb[2] * alpha, alpha];
            assert_close(name, what, run(&vol, &tf, o, d, &opts), want, tol);
        }
    }
}

#[test]
fn constant_volume_starting_inside_counts_only_t_ge_0() {
    let vol = Volume::new(vec![3u8; 8], [2, 2, 2], [1.0; 3], [0.0; 3]).unwrap();
    let tf = TransferFunction::new(vec![0.0, 10.0], vec![2.0; 2], vec![[1.0; 3]; 2]).unwrap();
    let got = run(&vol, &tf, [0.5, 0.5, 0.75], [0.0, 0.0, -1.0], &common::opts(Method::Reference));
    let alpha = 1.0 - (-2.0f64 * 0.75).exp();
    assert_close("reference", "inside", got, [alpha; 4], 1e-12);
}

#[test]
fn linear_ramp_closed_form_optical_depth() {
    // v = x on vertices 0..=7 along x (constant in y, z). σ(v) = 0.05 + 0.1 v on [0, 7]:
    // τ over x ∈ [0, L] = 0.05 L + 0.05 L²; constant colour → C = c (1 − e^{−τ}).
    let n = 8;
    let data: Vec<f64> = (0..n * 2 * 2).map(|i| (i % n) as f64).collect();
    let vol = Volume::new(data, [n, 2, 2], [1.0; 3], [0.0; 3]).unwrap();
    let tf = TransferFunction::new(vec![0.0, 7.0], vec![0.05, 0.75], vec![[0.3, 0.4, 0.5]; 2]).unwrap();
    for (name, opts, tol) in configs() {
        let got = run(&vol, &tf, [-2.0, 0.5, 0.5], [1.0, 0.0, 0.0], &opts);
        let tau: f64 = 0.05 * 7.0 + 0.05 * 49.0;
        let a = -(-tau).exp_m1();
        assert_close(name, "ramp, constant colour", got, [0.3 * a, 0.4 * a, 0.5 * a, a], tol.max(1e-12));
        // Entering mid-ramp backwards from x = 5: τ = ∫0^5 σ(x) dx.
        let got = run(&vol, &tf, [5.0, 0.5, 0.5], [-1.0, 0.0, 0.0], &opts);
        let tau: f64 = 0.05 * 5.0 + 0.05 * 25.0;
        let a = -(-tau).exp_m1();
        assert_close(name, "ramp from inside", got, [0.3 * a, 0.4 * a, 0.5 * a, a], tol.max(1e-12));
    }
}

#[test]
fn linear_ramp_varying_colour_closed_form_emission() {
    // Constant σ, colour linear in v = x: ∫0^L σ (c0 + c1 t) e^{−σt} dt
    //   = c0 (1 − e^{−σL}) + c1 ((1 − e^{−σL})/σ − L e^{−σL}).
    let n = 6;
    let data: Vec<f32> = (0..n * 2 * 2).map(|i| (i % n) as f32).collect();
    let vol = Volume::new(data, [n, 2, 2], [1.0; 3], [0.0; 3]).unwrap();
    let s = 0.4;
    let tf = TransferFunction::new(vec![0.0, 5.0], vec![s; 2], vec![[0.0, 1.0, 0.5], [1.0, 0.0, 0.5]]).unwrap();
    let l = 5.0f64;
    let e = (-s * l).exp();
    let base = 1.0 - e;
    let ramp = (1.0 - e) / s - l * e;
    let want = [0.2 * ramp, base - 0.2 * ramp, 0.5 * base, base];
    for (name, opts, tol) in configs() {
        let got = run(&vol, &tf, [-1.0, 0.5, 0.5], [1.0, 0.0, 0.0], &opts);
        assert_close(name, "colour ramp", got, want, tol.max(1e-12));
    }
}

#[test]
fn opacity_scale_multiplies_sigma() {
    let vol = Volume::new(vec![0.5f64; 8], [2, 2, 2], [1.0; 3], [0.0; 3]).unwrap();
    let tf = TransferFunction::new(vec![0.0, 1.0], vec![1.0; 2], vec![[1.0; 3]; 2])
        .unwrap()
        .with_opacity_scale(3.0)
        .unwrap();
    let got = run(&vol, &tf, [-1.0, 0.5, 0.5], [1.0, 0.0, 0.0], &common::opts(Method::Reference));
    let a = 1.0 - (-3.0f64).exp();
    assert_close("reference", "opacity scale", got, [a; 4], 1e-12);
}

#[test]
fn early_termination_stays_within_tolerance() {
    // A thick opaque block: the exact answer has transmittance e^{−50}; ERT stops early.
    let vol = Volume::new(vec![1.0f32; 8], [2, 2, 2], [10.0; 3], [0.0; 3]).unwrap();
    let tf = TransferFunction::new(vec![0.0, 2.0], vec![5.0; 2], vec![[0.5; 3]; 2]).unwrap();
    for tol in [1e-2, 1e-3, 1e-5] {
        let o = RenderOptions { tolerance: tol, precision: Precision::F64, ..RenderOptions::default() };
        let got = run(&vol, &tf, [-1.0, 5.0, 5.0], [1.0, 0.0, 0.0], &o);
        assert_close("split", "ert", got, [0.5, 0.5, 0.5, 1.0], tol);
    }
}
