//! The vector back end (each ray's pieces integrated in a SIMD lane; colour ramps' quadrature
//! too, by its first panel) against the scalar path: every ray's f64 RGBA bit for bit, on every
//! lane path the processor runs (AVX-512, AVX2, NEON). One test in its own binary, so that the
//! counts of what the back end did are this test's alone: on each lane path each of its paths
//! (lanes, an extremum's piece passed to the scalar path, a thick segment's exponential) must have
//! run; elsewhere both sides are the scalar path and the test says so.
#![allow(clippy::unwrap_used)]

mod common;

use common::{random_rays, Rng};
use raysplit::render::{limit_vector_path, vector_back_end_counts, vector_front_end, vector_path, VectorPath};
use raysplit::{integrate_rays, marschner_lobb, Method, RenderControl, RenderOptions, TransferFunction, Volume};

/// f32 voxels with smooth structure and a little noise (so cells hold extrema too).
fn smooth_volume(rng: &mut Rng, n: usize) -> Volume {
    smooth_box(rng, [n; 3])
}

/// [`smooth_volume`] of any shape.
fn smooth_box(rng: &mut Rng, dims: [usize; 3]) -> Volume {
    let f = [rng.uniform(0.5, 3.0), rng.uniform(0.5, 3.0), rng.uniform(0.5, 3.0)];
    let mut data = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let v = ((x as f64 * f[0] / 24.0 * 6.0).sin()
                    + (y as f64 * f[1] / 24.0 * 6.0).cos()
                    + (z as f64 * f[2] / 24.0 * 6.0).sin())
                    / 6.0
                    + 0.5
                    + rng.uniform(-0.02, 0.02);
                data.push(v as f32);
            }
        }
    }
    let spacing = [rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5)];
    Volume::new(data, dims, spacing, [0.0; 3]).unwrap()
}

/// A random TF with one colour for all its points (constant on every interval).
fn constant_colour_tf(rng: &mut Rng, k: usize, sigma_max: f64) -> TransferFunction {
    let mut d: Vec<f64> = (0..k).map(|_| rng.uniform(0.2, 0.8)).collect();
    d.sort_by(f64::total_cmp);
    d.dedup();
    let a = d.iter().map(|_| if rng.uniform(0.0, 1.0) < 0.3 { 0.0 } else { rng.uniform(0.0, sigma_max) }).collect();
    let colour = [rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0)];
    TransferFunction::new(d.clone(), a, vec![colour; d.len()]).unwrap()
}

#[test]
fn vector_back_end_gives_the_scalar_paths_rays_bit_for_bit() {
    for path in paths() {
        limit_vector_path(path);
        assert_eq!(vector_path(), path);
        eprintln!("the {path} path against the scalar one");
        rays_match();
    }
    limit_vector_path(VectorPath::Avx512);
}

/// The lane paths this processor runs, best first (the scalar path alone where it runs none):
/// the comparison runs on each (`limit_vector_path`).
fn paths() -> Vec<VectorPath> {
    let best = vector_path();
    if best == VectorPath::Scalar || best == VectorPath::Neon {
        return vec![best];
    }
    [VectorPath::Avx512, VectorPath::Avx2].into_iter().filter(|&p| p <= best).collect()
}

/// The comparison on the path [`vector_path`] names.
fn rays_match() {
    let mut rng = Rng(23);
    let ctrl = RenderControl::default();
    let colours = [[0.9, 0.3, 0.1], [0.2, 0.8, 0.3], [0.1, 0.3, 0.9]];
    let mut cases: Vec<(String, Volume, TransferFunction)> = Vec::new();
    // Marschner–Lobb with the peaks of the performance scene, narrow and wide, and thick ones
    // (their segments' opacity above ln 2 / 2, rays terminating early).
    for (width, height) in [(0.002, 2.0 / 0.002), (0.05, 2.0 / 0.05), (0.05, 400.0)] {
        let tf = TransferFunction::peaks(&[0.25, 0.5, 0.75], width, &[height], &colours).unwrap();
        cases.push((format!("ML peaks {width}/{height}"), marschner_lobb(32, 6.0, 0.25).unwrap(), tf));
    }
    // Absorbing extrapolation intervals (σ constant below the first point and above the last).
    cases.push((
        "extrapolation".into(),
        smooth_volume(&mut rng, 26),
        TransferFunction::new(vec![0.35, 0.5, 0.65], vec![1.5, 0.0, 3.0], vec![[0.4, 0.5, 0.6]; 3]).unwrap(),
    ));
    // A long box absorbing everywhere but thinly: rays along it queue more cells than a
    // round takes, so the lanes take their rays up again in later rounds.
    cases.push((
        "long rays".into(),
        smooth_box(&mut rng, [300, 10, 12]),
        TransferFunction::new(vec![0.4, 0.5, 0.6], vec![0.002, 0.01, 0.003], vec![[0.4, 0.5, 0.6]; 3]).unwrap(),
    ));
    // Random constant-colour TFs, thin to opaque.
    for (k, sigma) in [(4, 2.0), (7, 20.0), (12, 200.0)] {
        let tf = constant_colour_tf(&mut rng, k, sigma);
        cases.push((format!("random {k} points, σ ≤ {sigma}"), smooth_volume(&mut rng, 24), tf));
    }
    let before = vector_back_end_counts();
    for (what, vol, tf) in &cases {
        let (o, d) = random_rays(&mut rng, vol, 20_000);
        let opts = RenderOptions::default();
        let scalar = integrate_rays(vol, tf, &o, &d, &RenderOptions { simd: false, ..opts.clone() }, &ctrl).unwrap();
        let vector = integrate_rays(vol, tf, &o, &d, &opts, &ctrl).unwrap();
        for (i, (a, b)) in scalar.iter().zip(&vector).enumerate() {
            assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()), "{what}, ray {i}: {a:?} against {b:?}");
        }
        // And within the tolerance of the f64 reference (an independent check of what both
        // paths gave, whichever ran).
        let reference = integrate_rays(
            vol,
            tf,
            &o[..2000],
            &d[..2000],
            &RenderOptions { method: Method::Reference, ..opts },
            &ctrl,
        )
        .unwrap();
        let err = reference
            .iter()
            .zip(&vector)
            .flat_map(|(a, b)| (0..4).map(move |c| (a[c] - b[c]).abs()))
            .fold(0.0, f64::max);
        assert!(err <= 1e-3, "{what}: {err} from the reference");
    }
    let after = vector_back_end_counts();
    let did: Vec<u64> = (0..4).map(|i| after[i] - before[i]).collect();
    eprintln!("back end: {did:?}");
    if vector_front_end() {
        assert!(did[0] > 100_000, "only {} pieces in lanes", did[0]);
        assert!(did[1] > 100, "only {} pieces with an extremum passed to the scalar path", did[1]);
        assert!(did[2] > 1000, "only {} thick segments", did[2]);
        assert!(did[3] > 1000, "only {} rays taken up in a later round", did[3]);
    } else {
        assert_eq!(did, [0, 0, 0, 0]);
        eprintln!("no vector unit the lanes use here: both sides were the scalar path");
    }

    // TFs whose colour varies where they absorb: with the adaptive quadrature the lanes take
    // each segment's first panel (and the scalar quadrature the panels it halves); with
    // Simpson's rule the back end stays scalar. Rays bit for bit the scalar path's either way.
    let ramps: Vec<(&str, TransferFunction)> = vec![
        (
            "colour ramp",
            TransferFunction::new(
                vec![0.4, 0.5, 0.6],
                vec![0.0, 5.0, 0.0],
                vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
            )
            .unwrap(),
        ),
        ("steep ramps, opaque", ramp_tf(&mut rng, 9, 300.0)),
        ("thin ramps", ramp_tf(&mut rng, 6, 0.5)),
    ];
    for (what, tf) in &ramps {
        let vol = smooth_volume(&mut rng, 24);
        let (o, d) = random_rays(&mut rng, &vol, 20_000);
        for (quadrature, tolerance) in [(None, 1e-3), (None, 1e-7), (Some(raysplit::Quadrature::Simpson(10)), 1e-3)] {
            let mut opts = RenderOptions { tolerance, ..RenderOptions::default() };
            if let Some(q) = quadrature {
                opts.quadrature = q;
            }
            let scalar =
                integrate_rays(&vol, tf, &o, &d, &RenderOptions { simd: false, ..opts.clone() }, &ctrl).unwrap();
            let before = vector_back_end_counts();
            let vector = integrate_rays(&vol, tf, &o, &d, &opts, &ctrl).unwrap();
            let after = vector_back_end_counts();
            let did: Vec<u64> = (0..6).map(|i| after[i] - before[i]).collect();
            eprintln!("{what}, {quadrature:?}, ε {tolerance}: back end {did:?}");
            if quadrature.is_some() || !vector_front_end() {
                assert_eq!(did, [0; 6], "{what}: Simpson's rule went through the lanes");
            } else {
                assert!(did[4] > 100, "{what}: only {} ramp segments by the lanes' panel", did[4]);
                assert!(did[5] > 10, "{what}: only {} ramp segments refined in scalar", did[5]);
            }
            for (i, (a, b)) in scalar.iter().zip(&vector).enumerate() {
                assert!(
                    a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()),
                    "{what}, ray {i}: {a:?} against {b:?}"
                );
            }
        }
    }
}

/// A random TF with a random colour at each point (ramps wherever it absorbs).
fn ramp_tf(rng: &mut Rng, k: usize, sigma_max: f64) -> TransferFunction {
    let mut d: Vec<f64> = (0..k).map(|_| rng.uniform(0.2, 0.8)).collect();
    d.sort_by(f64::total_cmp);
    d.dedup();
    let a = d.iter().map(|_| if rng.uniform(0.0, 1.0) < 0.2 { 0.0 } else { rng.uniform(0.0, sigma_max) }).collect();
    let c = d.iter().map(|_| [rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0)]).collect();
    TransferFunction::new(d, a, c).unwrap()
}
