//! Gradients (DESIGN §13): `integrate_rays_vjp` and `render_vjp` against central finite
//! differences of the `reference` forward, a closed form, the camera's rays, thread counts.
#![allow(clippy::unwrap_used)]

mod common;

use std::sync::atomic::AtomicBool;

use common::{random_rays, random_tf, Rng};
use raysplit::{
    integrate_rays, integrate_rays_vjp, integrate_rays_vjp_wrt, render, render_vjp, render_vjp_wrt, Camera, Error,
    Gradients, Method, RenderControl, RenderOptions, Shading, TransferFunction, Volume, Wrt,
};

fn opts(method: Method) -> RenderOptions {
    RenderOptions { method, ..RenderOptions::default() }
}

/// A random volume of `dims` vertices with values in [0, 1] and a non-unit spacing.
fn small_volume(rng: &mut Rng, dims: [usize; 3]) -> Volume {
    let n = dims.iter().product();
    let data: Vec<f64> = (0..n).map(|_| rng.uniform(0.0, 1.0)).collect();
    Volume::new(data, dims, [1.0, 0.8, 1.2], [0.3, -0.2, 0.1]).unwrap()
}

struct Scene {
    data: Vec<f64>,
    dims: [usize; 3],
    spacing: [f64; 3],
    origin: [f64; 3],
    d: Vec<f64>,
    a: Vec<f64>,
    c: Vec<[f64; 3]>,
    s: f64,
    origins: Vec<[f64; 3]>,
    directions: Vec<[f64; 3]>,
    w: Vec<[f64; 4]>,
}

impl Scene {
    fn volume(&self) -> Volume {
        Volume::new(self.data.clone(), self.dims, self.spacing, self.origin).unwrap()
    }
    fn tf(&self) -> TransferFunction {
        TransferFunction::new(self.d.clone(), self.a.clone(), self.c.clone())
            .unwrap()
            .with_opacity_scale(self.s)
            .unwrap()
    }
    /// L = Σ w · out by the reference forward.
    fn loss(&self) -> f64 {
        let out = integrate_rays(
            &self.volume(),
            &self.tf(),
            &self.origins,
            &self.directions,
            &opts(Method::Reference),
            &RenderControl::default(),
        )
        .unwrap();
        out.iter().zip(&self.w).map(|(o, w)| (0..4).map(|c| o[c] * w[c]).sum::<f64>()).sum()
    }
    fn vjp(&self, method: Method) -> Gradients {
        integrate_rays_vjp(
            &self.volume(),
            &self.tf(),
            &self.origins,
            &self.directions,
            &self.w,
            &opts(method),
            &RenderControl::default(),
        )
        .unwrap()
    }
}

fn random_scene(seed: u64) -> Scene {
    let mut rng = Rng(seed);
    let dims = [4, 5, 6];
    let vol = small_volume(&mut rng, dims);
    let k = 3 + rng.index(4);
    let tf = random_tf(&mut rng, k, 0.6);
    let (origins, directions) = random_rays(&mut rng, &vol, 6);
    let w = (0..origins.len()).map(|_| std::array::from_fn(|_| rng.uniform(-1.0, 1.0))).collect();
    let data = match vol.data() {
        raysplit::VolumeData::F64(b) => b.voxels().to_vec(),
        _ => unreachable!(),
    };
    Scene {
        data,
        dims,
        spacing: vol.spacing(),
        origin: vol.origin(),
        d: tf.density().to_vec(),
        a: tf.absorption().to_vec(),
        c: tf.color().to_vec(),
        s: rng.uniform(0.5, 1.5),
        origins,
        directions,
        w,
    }
}

/// Central differences with Richardson extrapolation, `D(h)` and `D(h/2)` combined, of `L` as
/// a function of one parameter set by `set`; `None` at a kink (the two steps disagree).
fn fd(scene: &mut Scene, h: f64, set: &dyn Fn(&mut Scene, f64)) -> Option<f64> {
    let mut at = |x: f64| {
        set(scene, x);
        let l = scene.loss();
        set(scene, 0.0);
        l
    };
    let d1 = (at(h) - at(-h)) / (2.0 * h);
    let d2 = (at(h / 2.0) - at(-h / 2.0)) / h;
    let r = (4.0 * d2 - d1) / 3.0;
    // A kink inside ±h: the one-step estimates differ by O(the jump in slope).
    ((d1 - d2).abs() <= 1e-4 * (1.0 + r.abs())).then_some(r)
}

/// Compares analytic against finite differences per parameter; returns (worst relative error,
/// parameters compared, parameters skipped at a kink).
fn compare(name: &str, got: &[f64], fds: &[Option<f64>], scale: f64) -> (f64, usize, usize) {
    let mut worst = 0.0f64;
    let (mut n, mut skipped) = (0, 0);
    for (i, (g, f)) in got.iter().zip(fds).enumerate() {
        let Some(f) = f else {
            skipped += 1;
            continue;
        };
        let rel = (g - f).abs() / (f.abs() + 1e-3 * scale).max(1e-12);
        assert!(rel < 1e-6, "{name}[{i}]: analytic {g:.12e} vs finite differences {f:.12e} (relative {rel:.1e})");
        worst = worst.max(rel);
        n += 1;
    }
    println!("{name}: {n} compared, {skipped} at a kink, worst relative error {worst:.1e}");
    (worst, n, skipped)
}

#[test]
fn reference_gradients_match_finite_differences() {
    let h = 1e-4;
    let (mut total, mut total_skipped) = (0, 0);
    for seed in [11u64, 12, 13] {
        let mut scene = random_scene(seed);
        let g = scene.vjp(Method::Reference);
        let value = integrate_rays(
            &scene.volume(),
            &scene.tf(),
            &scene.origins,
            &scene.directions,
            &opts(Method::Reference),
            &RenderControl::default(),
        )
        .unwrap();
        assert_eq!(g.value, value, "value differs from integrate_rays");
        let base = scene.data.clone();
        let vox: Vec<Option<f64>> =
            (0..base.len()).map(|i| fd(&mut scene, h, &|s: &mut Scene, x| s.data[i] = base[i] + x)).collect();
        let scale = vox.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
        let mut results = vec![compare("volume", &g.volume, &vox, scale)];
        let d0 = scene.d.clone();
        let dens: Vec<Option<f64>> =
            (0..d0.len()).map(|i| fd(&mut scene, h, &|s: &mut Scene, x| s.d[i] = d0[i] + x)).collect();
        let scale = dens.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
        results.push(compare("density", &g.density, &dens, scale));
        let a0 = scene.a.clone();
        let abs: Vec<Option<f64>> =
            (0..a0.len()).map(|i| fd(&mut scene, h, &|s: &mut Scene, x| s.a[i] = a0[i] + x)).collect();
        let scale = abs.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
        results.push(compare("absorption", &g.absorption, &abs, scale));
        let c0 = scene.c.clone();
        let mut col = vec![];
        let mut got = vec![];
        for i in 0..c0.len() {
            for ch in 0..3 {
                // Colours stay in [0, 1].
                let hc = h.min(0.5 * c0[i][ch]).min(0.5 * (1.0 - c0[i][ch]));
                col.push(fd(&mut scene, hc, &|s: &mut Scene, x| s.c[i][ch] = c0[i][ch] + x));
                got.push(g.color[i][ch]);
            }
        }
        let scale = col.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
        results.push(compare("color", &got, &col, scale));
        let s0 = scene.s;
        let os = fd(&mut scene, h, &|s: &mut Scene, x| s.s = s0 + x);
        results.push(compare("opacity_scale", &[g.opacity_scale], &[os], os.unwrap_or(1.0).abs()));
        for (_, n, skipped) in results {
            total += n;
            total_skipped += skipped;
        }
        assert!(g.volume.iter().any(|&x| x != 0.0) && g.density.iter().any(|&x| x != 0.0), "seed {seed}: no gradient");
    }
    println!("{total} parameters compared, {total_skipped} skipped at a kink");
    assert!(total_skipped * 10 < total, "{total_skipped} of {total} at a kink");
}

#[test]
fn ray_gradients_match_finite_differences() {
    // Origins (outside the box and inside) and directions (not of unit length), through the
    // values along the ray and the box's entry and exit.
    let h = 1e-5;
    let (mut total, mut skipped) = (0, 0);
    for seed in [51u64, 52] {
        let mut scene = random_scene(seed);
        for d in &mut scene.directions {
            *d = d.map(|x| 0.7 * x);
        }
        let g = scene.vjp(Method::Reference);
        let (o0, d0) = (scene.origins.clone(), scene.directions.clone());
        let (mut fo, mut fdir, mut go, mut gd) = (vec![], vec![], vec![], vec![]);
        for i in 0..o0.len() {
            for a in 0..3 {
                fo.push(fd(&mut scene, h, &|s: &mut Scene, x| s.origins[i][a] = o0[i][a] + x));
                fdir.push(fd(&mut scene, h, &|s: &mut Scene, x| s.directions[i][a] = d0[i][a] + x));
                go.push(g.origins[i][a]);
                gd.push(g.directions[i][a]);
            }
        }
        for (name, got, fds) in [("origins", &go, &fo), ("directions", &gd, &fdir)] {
            let scale = fds.iter().flatten().fold(0.0f64, |m, x| m.max(x.abs()));
            let (_, n, k) = compare(name, got, fds, scale);
            total += n;
            skipped += k;
        }
    }
    assert!(skipped * 5 < total, "{skipped} of {total} at a kink");
}

#[test]
fn split_gradients_are_close_to_the_reference() {
    let scene = random_scene(21);
    let r = scene.vjp(Method::Reference);
    let s = scene.vjp(Method::Split);
    let scale = r.volume.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let err = r.volume.iter().zip(&s.volume).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
    println!("split (ε = 1e-3) against reference: volume gradient within {:.1e} of its largest", err / scale);
    assert!(err < 1e-2 * scale.max(1e-3), "volume: {err} of {scale}");
    for (a, b) in r.absorption.iter().zip(&s.absorption) {
        assert!((a - b).abs() < 1e-2 * (a.abs() + 1e-2), "absorption {a} vs {b}");
    }
}

#[test]
fn constant_slab_has_closed_form_gradients() {
    // A constant volume (v = 0.5) and a constant TF (σ = a·s): along x through n − 1 = 5 voxels
    // of spacing 1.5, α = 1 − e^{−σℓ} with ℓ = 7.5, so dα/da = s·ℓ·e^{−σℓ} (split half and
    // half between the two points, v sits midway), dα/ds = a·ℓ·e^{−σℓ}, dC/dc = α, and the
    // voxels get nothing (σ does not depend on v).
    let dims = [6, 3, 3];
    let vol = Volume::new(vec![0.5f64; 54], dims, [1.5, 1.0, 1.0], [0.0; 3]).unwrap();
    let (a, s) = (0.2, 1.3);
    let tf = TransferFunction::new(vec![0.0, 1.0], vec![a, a], vec![[0.4, 0.6, 0.8]; 2])
        .unwrap()
        .with_opacity_scale(s)
        .unwrap();
    let len = 7.5;
    let sigma = a * s;
    let alpha = 1.0 - (-sigma * len).exp();
    for method in [Method::Reference, Method::Split] {
        let o = opts(method);
        let ctrl = RenderControl::default();
        let g =
            integrate_rays_vjp(&vol, &tf, &[[-1.0, 1.0, 1.0]], &[[1.0, 0.0, 0.0]], &[[0.0, 0.0, 0.0, 1.0]], &o, &ctrl)
                .unwrap();
        let tol = if method == Method::Reference { 1e-12 } else { 1e-6 };
        assert!((g.value[0][3] - alpha).abs() < tol, "{method:?}: α {} vs {alpha}", g.value[0][3]);
        let da = s * len * (-sigma * len).exp();
        assert!((g.absorption[0] - da / 2.0).abs() < tol, "{method:?}: {:?} vs {}", g.absorption, da / 2.0);
        assert!((g.absorption[1] - da / 2.0).abs() < tol, "{method:?}: {:?} vs {}", g.absorption, da / 2.0);
        let ds = a * len * (-sigma * len).exp();
        assert!((g.opacity_scale - ds).abs() < tol, "{method:?}: {} vs {ds}", g.opacity_scale);
        assert!(g.volume.iter().all(|x| x.abs() < tol), "{method:?}: voxel gradient {:?}", g.volume);
        assert!(g.color.iter().flatten().all(|x| x.abs() < tol), "{method:?}: colour gradient through α");
        // Colour: dC_g/dc_g = α, half to each point.
        let g =
            integrate_rays_vjp(&vol, &tf, &[[-1.0, 1.0, 1.0]], &[[1.0, 0.0, 0.0]], &[[0.0, 1.0, 0.0, 0.0]], &o, &ctrl)
                .unwrap();
        for i in 0..2 {
            assert!((g.color[i][1] - alpha / 2.0).abs() < tol, "{method:?}: {:?}", g.color);
            assert!(g.color[i][0].abs() < tol && g.color[i][2].abs() < tol);
        }
    }
}

fn camera_scene() -> (Volume, TransferFunction, Camera, Vec<[f64; 4]>) {
    let vol = raysplit::marschner_lobb(12, 6.0, 0.25).unwrap();
    let tf = TransferFunction::new(
        vec![0.1, 0.3, 0.5, 0.8],
        vec![0.0, 8.0, 2.0, 12.0],
        vec![[0.9, 0.2, 0.1], [0.2, 0.8, 0.3], [0.1, 0.3, 0.9], [1.0, 1.0, 0.5]],
    )
    .unwrap();
    let cam = Camera::orbit(vol.bounds(), 30.0, 25.0, None, 45.0, 13, 11).unwrap();
    let mut rng = Rng(5);
    let w = (0..13 * 11).map(|_| std::array::from_fn(|_| rng.uniform(-1.0, 1.0))).collect();
    (vol, tf, cam, w)
}

#[test]
fn render_vjp_is_integrate_rays_vjp_over_the_pixel_rays() {
    let (vol, tf, cam, w) = camera_scene();
    let o = opts(Method::Split);
    let ctrl = RenderControl::default();
    let g = render_vjp(&vol, &tf, &cam, &w, &o, &ctrl).unwrap();
    let (origins, directions): (Vec<_>, Vec<_>) =
        (0..13 * 11).map(|i| cam.ray(i % cam.width(), i / cam.width())).unzip();
    let r = integrate_rays_vjp(&vol, &tf, &origins, &directions, &w, &o, &ctrl).unwrap();
    // The same bits, and the rays' gradients only from integrate_rays_vjp.
    assert!(g.origins.is_empty() && g.directions.is_empty());
    assert_eq!(r.origins.len(), origins.len());
    assert_eq!(g, Gradients { origins: vec![], directions: vec![], ..r });
    // The value is the render's, before its f32 rounding.
    let img = render(&vol, &tf, &cam, &o, &ctrl).unwrap();
    #[allow(clippy::cast_possible_truncation)]
    let value: Vec<f32> = g.value.iter().flatten().map(|&x| x as f32).collect();
    assert_eq!(value, img.data);
    assert!(g.volume.iter().any(|&x| x != 0.0));
}

#[test]
fn gradients_do_not_depend_on_the_thread_count() {
    let (vol, tf, cam, w) = camera_scene();
    let ctrl = RenderControl::default();
    let run = |threads: usize| {
        let o = RenderOptions { threads: Some(threads), ..opts(Method::Split) };
        render_vjp(&vol, &tf, &cam, &w, &o, &ctrl).unwrap()
    };
    let (one, four) = (run(1), run(4));
    let bits = |g: &Gradients| -> Vec<u64> {
        let mut v: Vec<u64> = g.volume.iter().map(|x| x.to_bits()).collect();
        v.extend(g.density.iter().chain(&g.absorption).chain(g.color.iter().flatten()).map(|x| x.to_bits()));
        v.push(g.opacity_scale.to_bits());
        v
    };
    assert_eq!(bits(&one), bits(&four));
    assert_eq!(one.value, four.value);
    // Enough rays for several groups of rays (each with its own accumulator, summed apart).
    let mut rng = Rng(5);
    let (origins, directions) = random_rays(&mut rng, &vol, 30_000);
    let w: Vec<[f64; 4]> = (0..origins.len()).map(|_| std::array::from_fn(|_| rng.uniform(-1.0, 1.0))).collect();
    let run = |threads: usize| {
        let o = RenderOptions { threads: Some(threads), ..opts(Method::Split) };
        integrate_rays_vjp(&vol, &tf, &origins, &directions, &w, &o, &ctrl).unwrap()
    };
    let (one, three) = (run(1), run(3));
    assert_eq!(bits(&one), bits(&three));
    assert_eq!(one.origins, three.origins);
}

#[test]
fn merged_voxel_terms_do_not_depend_on_the_thread_count() {
    // Camera rays through a small volume: neighbouring rays of a chunk make many terms for the
    // same voxels, which the sorted path merges. 48 chunks, more than one window of them for
    // one thread and fewer for three, so each chunk's buffer sees other chunks before it; the
    // bits must not depend on that. Against many single-ray calls (nothing to merge across
    // rays) to rounding.
    let (_, tf, _, _) = camera_scene();
    let vol = raysplit::marschner_lobb(24, 6.0, 0.25).unwrap();
    let cam = Camera::orbit(vol.bounds(), 30.0, 25.0, None, 45.0, 64, 48).unwrap();
    let mut rng = Rng(17);
    let w: Vec<[f64; 4]> = (0..64 * 48).map(|_| std::array::from_fn(|_| rng.uniform(-1.0, 1.0))).collect();
    let ctrl = RenderControl::default();
    let run = |threads: usize| {
        let o = RenderOptions { threads: Some(threads), ..opts(Method::Split) };
        render_vjp(&vol, &tf, &cam, &w, &o, &ctrl).unwrap()
    };
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let one = run(1);
    for threads in [2, 3] {
        assert_eq!(bits(&one.volume), bits(&run(threads).volume), "{threads} threads");
    }
    // Every 7th pixel's cotangent (the others 0): merged in one call against summed calls of
    // one ray each.
    let o = RenderOptions { threads: Some(1), ..opts(Method::Split) };
    let (mut single, mut sparse) = (vec![0.0; one.volume.len()], vec![[0.0; 4]; 64 * 48]);
    for i in (0..64 * 48).step_by(7) {
        sparse[i] = w[i];
        let (origin, direction) = cam.ray(i % 64, i / 64);
        let g = integrate_rays_vjp(&vol, &tf, &[origin], &[direction], &[w[i]], &o, &ctrl).unwrap();
        for (s, v) in single.iter_mut().zip(&g.volume) {
            *s += v;
        }
    }
    let merged = render_vjp(&vol, &tf, &cam, &sparse, &o, &ctrl).unwrap();
    let scale = single.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(scale > 0.0);
    for (i, (a, b)) in merged.volume.iter().zip(&single).enumerate() {
        assert!((a - b).abs() <= 1e-12 * scale, "voxel {i}: {a} merged against {b} ray by ray");
    }
}

#[test]
fn the_voxels_sums_agree_however_they_are_taken() {
    // Many rays through a small volume take the dense sums (one per group of rays); a call
    // with fewer rays takes the sorted terms added into one sum. The same rays in batches
    // give the same gradients to rounding, and each way its bits for any thread count. 40³
    // voxels: more than one range of them for the sorted terms.
    let (_, tf, _, _) = camera_scene();
    let vol = raysplit::marschner_lobb(40, 6.0, 0.25).unwrap();
    let ctrl = RenderControl::default();
    let mut rng = Rng(11);
    let (origins, directions) = random_rays(&mut rng, &vol, 72_000);
    let w: Vec<[f64; 4]> = (0..origins.len()).map(|_| std::array::from_fn(|_| rng.uniform(-1.0, 1.0))).collect();
    let run = |threads: usize, range: std::ops::Range<usize>| {
        let o = RenderOptions { threads: Some(threads), ..opts(Method::Split) };
        let (o_, d_, w_) = (&origins[range.clone()], &directions[range.clone()], &w[range]);
        integrate_rays_vjp(&vol, &tf, o_, d_, w_, &o, &ctrl).unwrap()
    };
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let (all, all3) = (run(1, 0..origins.len()), run(3, 0..origins.len()));
    assert_eq!(bits(&all.volume), bits(&all3.volume));
    let mut batched = vec![0.0; all.volume.len()];
    for b in 0..9 {
        let part = run(2, b * 8000..(b + 1) * 8000);
        if b == 0 {
            assert_eq!(bits(&part.volume), bits(&run(1, 0..8000).volume));
        }
        for (s, x) in batched.iter_mut().zip(&part.volume) {
            *s += x;
        }
    }
    let scale = all.volume.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    assert!(scale > 0.0);
    for (i, (a, b)) in all.volume.iter().zip(&batched).enumerate() {
        assert!((a - b).abs() <= 1e-12 * scale, "voxel {i}: {a} against {b} in batches");
    }
}

#[test]
fn each_group_alone_has_the_bits_of_all_of_them() {
    // A subset of `wrt` skips work (the voxels' sums, the segments only the TF sees),
    // never changes what it computes: the same bits, whatever the thread count, and the
    // groups left out empty.
    let (vol, tf, cam, w) = camera_scene();
    let ctrl = RenderControl::default();
    let all = render_vjp(&vol, &tf, &cam, &w, &opts(Method::Split), &ctrl).unwrap();
    let tf_bits = |g: &Gradients| -> Vec<u64> {
        let mut v: Vec<u64> =
            g.density.iter().chain(&g.absorption).chain(g.color.iter().flatten()).map(|x| x.to_bits()).collect();
        v.push(g.opacity_scale.to_bits());
        v
    };
    for threads in [1, 3] {
        let o = RenderOptions { threads: Some(threads), ..opts(Method::Split) };
        let tf_only = Wrt { volume: false, tf: true, rays: false };
        let g = render_vjp_wrt(&vol, &tf, &cam, &w, &o, tf_only, &ctrl).unwrap();
        assert_eq!(g.value, all.value);
        assert!(g.volume.is_empty());
        assert_eq!(tf_bits(&g), tf_bits(&all), "TF only, {threads} threads");
        let vol_only = Wrt { volume: true, tf: false, rays: false };
        let g = render_vjp_wrt(&vol, &tf, &cam, &w, &o, vol_only, &ctrl).unwrap();
        assert!(g.density.is_empty() && g.absorption.is_empty() && g.color.is_empty() && g.opacity_scale == 0.0);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&g.volume), bits(&all.volume), "voxels only, {threads} threads");
    }
    // The rays' gradients alone, through rays that start inside the volume too.
    let mut rng = Rng(9);
    let (origins, directions) = random_rays(&mut rng, &vol, 500);
    let w: Vec<[f64; 4]> = (0..origins.len()).map(|_| std::array::from_fn(|_| rng.uniform(-1.0, 1.0))).collect();
    let o = opts(Method::Split);
    let all = integrate_rays_vjp(&vol, &tf, &origins, &directions, &w, &o, &ctrl).unwrap();
    let rays_only = Wrt { volume: false, tf: false, rays: true };
    let g = integrate_rays_vjp_wrt(&vol, &tf, &origins, &directions, &w, &o, rays_only, &ctrl).unwrap();
    assert!(g.volume.is_empty() && g.density.is_empty());
    assert_eq!((g.origins, g.directions), (all.origins, all.directions));
    assert!(all.volume.iter().any(|&x| x != 0.0) && all.absorption.iter().any(|&x| x != 0.0));
    // Nothing: the forward alone.
    let none = Wrt { volume: false, tf: false, rays: false };
    let g = integrate_rays_vjp_wrt(&vol, &tf, &origins, &directions, &w, &o, none, &ctrl).unwrap();
    assert_eq!(g.value, all.value);
    assert!(g.volume.is_empty() && g.absorption.is_empty() && g.origins.is_empty());
}

#[test]
fn only_unshaded_split_and_reference_have_gradients() {
    let (vol, tf, cam, w) = camera_scene();
    let ctrl = RenderControl::default();
    let field = |o: RenderOptions, w: &[[f64; 4]]| match render_vjp(&vol, &tf, &cam, w, &o, &ctrl) {
        Err(Error::InvalidArgument { field, .. }) => field,
        other => panic!("expected an error, got {other:?}"),
    };
    for m in [Method::Stepping, Method::Preintegrated, Method::ScaleInvariant] {
        assert_eq!(field(opts(m), &w), "method");
    }
    let shaded = RenderOptions { shading: Some(Shading::default()), ..opts(Method::Split) };
    assert_eq!(field(shaded, &w), "shading");
    assert_eq!(field(opts(Method::Split), &w[1..]), "cotangent");
    let mut bad = w.clone();
    bad[3][2] = f64::NAN;
    assert_eq!(field(opts(Method::Split), &bad), "cotangent");
}

#[test]
fn cancel_and_progress() {
    let (vol, tf, cam, w) = camera_scene();
    let stop = AtomicBool::new(true);
    let ctrl = RenderControl { cancel: Some(&stop), progress: None };
    assert_eq!(render_vjp(&vol, &tf, &cam, &w, &opts(Method::Split), &ctrl), Err(Error::Cancelled));
    let last = std::sync::Mutex::new((0, 0));
    let report = |done: usize, total: usize| {
        let mut l = last.lock().unwrap();
        *l = (l.0.max(done), total);
    };
    let ctrl = RenderControl { cancel: None, progress: Some(&report) };
    // In f64 one walk per ray gives the image and the gradients; an f32 forward runs first.
    render_vjp(&vol, &tf, &cam, &w, &opts(Method::Split), &ctrl).unwrap();
    assert_eq!(*last.lock().unwrap(), (13 * 11, 13 * 11));
    *last.lock().unwrap() = (0, 0);
    let f32 = RenderOptions { precision: raysplit::Precision::F32, ..opts(Method::Split) };
    render_vjp(&vol, &tf, &cam, &w, &f32, &ctrl).unwrap();
    assert_eq!(*last.lock().unwrap(), (2 * 13 * 11, 2 * 13 * 11));
}

/// Forward + backward against the forward alone (`cargo test -p raysplit --locked --test
/// gradients -- --ignored --nocapture timing`; the test profile is optimised).
#[test]
#[ignore = "timing"]
fn timing() {
    let vol = raysplit::marschner_lobb(64, 6.0, 0.25).unwrap();
    let tf =
        TransferFunction::peaks(&[0.25, 0.5, 0.75], 0.1, &[20.0], &[[0.9, 0.3, 0.2], [0.2, 0.8, 0.3], [0.2, 0.3, 0.9]])
            .unwrap();
    let cam = Camera::orbit(vol.bounds(), 30.0, 25.0, None, 45.0, 256, 256).unwrap();
    let o = RenderOptions { tolerance: 1e-3, ..opts(Method::Split) };
    let ctrl = RenderControl::default();
    let w = vec![[0.25; 4]; 256 * 256];
    render(&vol, &tf, &cam, &o, &ctrl).unwrap();
    let time = |f: &dyn Fn()| {
        let t = std::time::Instant::now();
        f();
        t.elapsed().as_secs_f64()
    };
    // Interleaved, the best of five each (the machine may be busy).
    let (mut fwd, mut both, mut tf_only) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    let tf_wrt = Wrt { volume: false, tf: true, rays: false };
    for _ in 0..5 {
        fwd = fwd.min(time(&|| {
            render(&vol, &tf, &cam, &o, &ctrl).unwrap();
        }));
        both = both.min(time(&|| {
            render_vjp(&vol, &tf, &cam, &w, &o, &ctrl).unwrap();
        }));
        tf_only = tf_only.min(time(&|| {
            render_vjp_wrt(&vol, &tf, &cam, &w, &o, tf_wrt, &ctrl).unwrap();
        }));
    }
    println!(
        "Marschner–Lobb 64³, 256×256, split ε = 1e-3, {} threads: forward {:.1} ms, forward + backward {:.1} ms \
         ({:.1}×), the TF's gradients alone {:.1} ms ({:.1}×)",
        rayon::current_num_threads(),
        fwd * 1e3,
        both * 1e3,
        both / fwd,
        tf_only * 1e3,
        tf_only / fwd
    );
}

#[test]
fn zero_absorption_points_have_the_right_derivative() {
    // Points with absorption 0 (peaks' feet, an empty interval): the forward skips what they
    // leave empty, the backward does not. Against one-sided differences (absorption ≥ 0),
    // Richardson-extrapolated: 2·D(h/2) − D(h).
    let mut scene = random_scene(31);
    scene.d = vec![0.05, 0.3, 0.45, 0.6, 0.9];
    scene.a = vec![0.0, 0.0, 0.7, 0.0, 0.4];
    scene.c = vec![[0.2, 0.4, 0.9], [0.8, 0.1, 0.3], [0.5, 0.5, 0.5], [0.1, 0.9, 0.2], [0.7, 0.6, 0.1]];
    let g = scene.vjp(Method::Reference);
    let l0 = scene.loss();
    let h = 1e-4;
    for i in [0, 1, 3] {
        let mut at = |x: f64| {
            scene.a[i] = x;
            let l = scene.loss();
            scene.a[i] = 0.0;
            l
        };
        let (d1, d2) = ((at(h) - l0) / h, (at(h / 2.0) - l0) / (h / 2.0));
        let fd = 2.0 * d2 - d1;
        let rel = (g.absorption[i] - fd).abs() / fd.abs().max(1e-6);
        println!("absorption[{i}] = 0: analytic {:.10e}, one-sided differences {fd:.10e} ({rel:.1e})", g.absorption[i]);
        assert!(fd.abs() > 1e-6, "absorption[{i}]: no effect to check");
        assert!(rel < 1e-5, "absorption[{i}]: analytic {} vs {fd}", g.absorption[i]);
    }
    // An opacity scale of 0 leaves the image empty but not its derivative.
    let s = scene.s;
    scene.s = 0.0;
    let g0 = scene.vjp(Method::Reference);
    assert!(g0.value.iter().flatten().all(|&x| x == 0.0));
    scene.s = 1e-5;
    let fd = scene.loss() / 1e-5;
    scene.s = s;
    assert!((g0.opacity_scale - fd).abs() < 1e-3 * fd.abs(), "opacity_scale at 0: {} vs {fd}", g0.opacity_scale);
}

#[test]
fn without_the_tf_quiet_cells_are_leapt_and_nothing_changes() {
    // Without the TF's gradients the backward leaps over the cells where σ ≡ 0 and no value
    // touches a sloped interval. Byte data in 40³: a flat tissue region at 70 (inside the
    // zero interval (40, 100): quiet), a core exactly at 100 (the foot of the sloped interval
    // [100, 160]: its cells touch it, so their voxels have the right derivative σ′(100+) and
    // must be walked), a shell rising into the absorbing range, air at 0. The voxels' and the
    // rays' gradients alone must have the bits of all groups together (which leap over air
    // only) and of walking every cell, and a core voxel's gradient must agree with one-sided
    // differences.
    let dims = [40usize, 40, 40];
    let mut data = Vec::with_capacity(40 * 40 * 40);
    for z in 0..40 {
        for y in 0..40 {
            for x in 0..40 {
                let r = [x, y, z].iter().map(|&c| (f64::from(c) - 19.5).powi(2)).sum::<f64>().sqrt();
                let v: u8 = if r < 5.0 {
                    100
                } else if r < 12.0 {
                    70
                } else if r < 16.0 {
                    (70.0 + (r - 12.0) * 30.0) as u8
                } else {
                    0
                };
                data.push(v);
            }
        }
    }
    let vol = Volume::new(data.clone(), dims, [1.0, 0.9, 1.1], [0.0; 3]).unwrap();
    let tf = TransferFunction::new(
        vec![10.0, 40.0, 100.0, 160.0, 200.0],
        vec![0.0, 0.0, 0.0, 0.8, 0.0],
        vec![[0.9, 0.2, 0.1], [0.2, 0.8, 0.3], [0.1, 0.3, 0.9], [1.0, 1.0, 0.5], [0.5, 0.5, 0.5]],
    )
    .unwrap()
    .with_opacity_scale(0.05)
    .unwrap();
    let mut rng = Rng(91);
    // Rays through the centre from every side, and random ones.
    let (mut origins, mut directions) = random_rays(&mut rng, &vol, 200);
    for _ in 0..200 {
        let u: [f64; 3] = std::array::from_fn(|_| rng.uniform(-1.0, 1.0));
        let n = u.iter().map(|x| x * x).sum::<f64>().sqrt();
        let c = [19.5 + rng.uniform(-2.0, 2.0), 17.5 + rng.uniform(-2.0, 2.0), 21.5 + rng.uniform(-2.0, 2.0)];
        origins.push(std::array::from_fn(|a| c[a] - 40.0 * u[a] / n));
        directions.push(u);
    }
    let w: Vec<[f64; 4]> = (0..origins.len()).map(|_| std::array::from_fn(|_| rng.uniform(-1.0, 1.0))).collect();
    let ctrl = RenderControl::default();
    let run = |v: &Volume, wrt: Wrt, skip_empty: bool| {
        let o = RenderOptions { skip_empty, ..opts(Method::Split) };
        integrate_rays_vjp_wrt(v, &tf, &origins, &directions, &w, &o, wrt, &ctrl).unwrap()
    };
    let all = run(&vol, Wrt::ALL, true);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for skip_empty in [true, false] {
        let g = run(&vol, Wrt { volume: true, tf: false, rays: true }, skip_empty);
        assert_eq!(g.value, all.value);
        assert_eq!(bits(&g.volume), bits(&all.volume), "voxels, skip_empty {skip_empty}");
        assert_eq!(bits(&g.origins.concat()), bits(&all.origins.concat()), "origins, skip_empty {skip_empty}");
        assert_eq!(bits(&g.directions.concat()), bits(&all.directions.concat()), "directions, skip_empty {skip_empty}");
    }
    // A voxel of the core at 100: raising it makes its cells absorb (one-sided, Richardson).
    let centre = 20 + 40 * (20 + 40 * 20);
    let got = all.volume[centre];
    assert!(got.abs() > 1e-6, "the core voxel's gradient {got:e}: nothing to check");
    let loss = |v: f64| {
        let mut d: Vec<f64> = data.iter().map(|&b| f64::from(b)).collect();
        d[centre] = v;
        let vol = Volume::new(d, dims, [1.0, 0.9, 1.1], [0.0; 3]).unwrap();
        let out = integrate_rays(&vol, &tf, &origins, &directions, &opts(Method::Reference), &ctrl).unwrap();
        out.iter().zip(&w).map(|(o, w)| (0..4).map(|c| o[c] * w[c]).sum::<f64>()).sum::<f64>()
    };
    let (l0, h) = (loss(100.0), 1e-3);
    let (d1, d2) = ((loss(100.0 + h) - l0) / h, (loss(100.0 + h / 2.0) - l0) / (h / 2.0));
    let fd = 2.0 * d2 - d1;
    println!("core voxel: analytic {got:.10e}, one-sided differences {fd:.10e}");
    assert!((got - fd).abs() < 1e-3 * fd.abs(), "core voxel: analytic {got} vs {fd}");
}

#[test]
fn value_is_the_forward_bit_for_bit() {
    // One walk per ray gives the image and the gradients: its image must be the forward
    // integrator's, bit for bit, on every path, for every subset of the gradients (each leaps
    // over other cells), for rays with a zero cotangent (no gradient, the image still), rays
    // that start inside or miss, and missing data.
    let mut rng = Rng(57);
    let dims = [24, 20, 22];
    let mut data: Vec<f64> = Vec::new();
    for z in 0..22 {
        for y in 0..20 {
            for x in 0..24 {
                let r = [(x, 11.5), (y, 9.5), (z, 10.5)].iter().map(|&(c, m)| (f64::from(c) - m).powi(2)).sum::<f64>();
                data.push((1.2 * (-r / 40.0).exp() + 0.05 * rng.uniform(0.0, 1.0)).min(1.0));
            }
        }
    }
    data[5 + 24 * (9 + 20 * 10)] = f64::NAN;
    let vol = Volume::new(data, dims, [1.0, 0.9, 1.1], [0.5, -0.3, 0.0]).unwrap();
    let tfs = [
        // Air below the first point, a zero interval inside, colour ramps.
        TransferFunction::new(
            vec![0.1, 0.3, 0.5, 0.7, 0.9],
            vec![0.0, 0.0, 2.0, 0.0, 4.0],
            vec![[0.9, 0.2, 0.1], [0.2, 0.8, 0.3], [0.1, 0.3, 0.9], [1.0, 1.0, 0.5], [0.5, 0.5, 0.5]],
        )
        .unwrap(),
        TransferFunction::peaks(&[0.3, 0.6], 0.05, &[30.0], &[[1.0, 0.5, 0.2], [0.2, 0.6, 1.0]]).unwrap(),
    ];
    let (mut origins, mut directions) = random_rays(&mut rng, &vol, 300);
    origins.push([-50.0, -50.0, -50.0]);
    directions.push([-1.0, 0.0, 0.0]);
    let mut w: Vec<[f64; 4]> = (0..origins.len()).map(|_| std::array::from_fn(|_| rng.uniform(-1.0, 1.0))).collect();
    for i in (0..w.len()).step_by(7) {
        w[i] = [0.0; 4];
    }
    let ctrl = RenderControl::default();
    let groups = [
        Wrt::ALL,
        Wrt { volume: false, tf: true, rays: false },
        Wrt { volume: true, tf: false, rays: false },
        Wrt { volume: false, tf: false, rays: true },
    ];
    for tf in &tfs {
        for (method, simd) in [(Method::Split, true), (Method::Split, false), (Method::Reference, true)] {
            let o = RenderOptions { simd, ..opts(method) };
            let value = integrate_rays(&vol, tf, &origins, &directions, &o, &ctrl).unwrap();
            assert!(value.iter().any(|v| v[3] > 0.1), "nothing to compare");
            for wrt in groups {
                let g = integrate_rays_vjp_wrt(&vol, tf, &origins, &directions, &w, &o, wrt, &ctrl).unwrap();
                assert!(g.value == value, "{method:?}, simd {simd}, {wrt:?}: the value is not the forward's");
            }
        }
    }
}

#[test]
fn storage_types_precision_and_missing_data() {
    // Integer storage gives the f64 volume's gradients; f32 working precision takes its own
    // f64 walk for the loss and lands within the tolerance; a NaN voxel gets no gradient.
    let mut rng = Rng(41);
    let dims = [5, 4, 6];
    let bytes: Vec<u8> = (0..120).map(|_| rng.index(256) as u8).collect();
    let wide: Vec<f64> = bytes.iter().map(|&b| f64::from(b)).collect();
    let tf = TransferFunction::new(
        vec![20.0, 90.0, 160.0, 230.0],
        vec![0.1, 0.6, 0.2, 0.5],
        vec![[0.9, 0.2, 0.1], [0.2, 0.8, 0.3], [0.1, 0.3, 0.9], [1.0, 1.0, 0.5]],
    )
    .unwrap();
    let v8 = Volume::new(bytes, dims, [1.0; 3], [0.0; 3]).unwrap();
    let v64 = Volume::new(wide.clone(), dims, [1.0; 3], [0.0; 3]).unwrap();
    let (origins, directions) = random_rays(&mut rng, &v64, 20);
    let w: Vec<[f64; 4]> = (0..20).map(|_| std::array::from_fn(|_| rng.uniform(-1.0, 1.0))).collect();
    let ctrl = RenderControl::default();
    let run = |v: &Volume, o: &RenderOptions| integrate_rays_vjp(v, &tf, &origins, &directions, &w, o, &ctrl).unwrap();
    let split = opts(Method::Split);
    let (a, b) = (run(&v8, &split), run(&v64, &split));
    assert_eq!(a, b);
    let f32 = RenderOptions { precision: raysplit::Precision::F32, ..split.clone() };
    let c = run(&v64, &f32);
    let scale = b.volume.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let err = b.volume.iter().zip(&c.volume).fold(0.0f64, |m, (x, y)| m.max((x - y).abs()));
    assert!(err <= 1e-3 * scale, "f32 forward: {err} of {scale}");
    let mut holes = wide;
    let hole = 2 + 5 * (1 + 4 * 3);
    holes[hole] = f64::NAN;
    let vn = Volume::new(holes, dims, [1.0; 3], [0.0; 3]).unwrap();
    let g = run(&vn, &opts(Method::Reference));
    assert!(g.volume.iter().chain(&g.density).chain(&g.absorption).all(|x| x.is_finite()));
    assert_eq!(g.volume[hole], 0.0);
    assert!(g.volume.iter().any(|&x| x != 0.0));
}

#[test]
fn leaping_over_air_changes_no_gradient() {
    // A blob in 40³ (so whole blocks lie outside it), the air in the first TF interval with
    // absorption 0, then (values flipped) in the last: the backward leaps over it, and gets
    // what walking every cell gets (`skip_empty = false`), and ∂L/∂a at the air's end point
    // agrees with one-sided differences.
    let dims = [40, 40, 40];
    let blob = |flip: bool| -> Vec<f64> {
        let mut v = Vec::with_capacity(40 * 40 * 40);
        for z in 0..40 {
            for y in 0..40 {
                for x in 0..40 {
                    let r2 = [x, y, z].iter().map(|&c| (f64::from(c) - 21.3).powi(2)).sum::<f64>();
                    let b = (-r2 / 60.0).exp();
                    v.push(if flip { 1.0 - b } else { b });
                }
            }
        }
        v
    };
    let mut rng = Rng(77);
    for (flip, a, end) in [(false, vec![0.0, 0.6, 0.0, 2.0], 0), (true, vec![1.5, 0.0, 0.8, 0.0], 3)] {
        let data = blob(flip);
        let mut scene = Scene {
            data,
            dims,
            spacing: [1.0, 0.9, 1.1],
            origin: [0.0; 3],
            d: vec![0.1, 0.3, 0.5, 0.9],
            a,
            c: vec![[0.9, 0.2, 0.1], [0.2, 0.8, 0.3], [0.1, 0.3, 0.9], [1.0, 1.0, 0.5]],
            s: 0.7,
            origins: vec![],
            directions: vec![],
            w: vec![],
        };
        let (o, d) = random_rays(&mut rng, &scene.volume(), 40);
        scene.w = (0..o.len()).map(|_| std::array::from_fn(|_| rng.uniform(-1.0, 1.0))).collect();
        (scene.origins, scene.directions) = (o, d);
        let run = |scene: &Scene, skip_empty: bool| {
            let o = RenderOptions { skip_empty, ..opts(Method::Reference) };
            integrate_rays_vjp(
                &scene.volume(),
                &scene.tf(),
                &scene.origins,
                &scene.directions,
                &scene.w,
                &o,
                &RenderControl::default(),
            )
            .unwrap()
        };
        let (leap, every) = (run(&scene, true), run(&scene, false));
        assert_eq!(leap.value, every.value);
        let close = |name: &str, a: &[f64], b: &[f64]| {
            let scale = b.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                assert!((x - y).abs() <= 1e-11 * scale, "{name}[{i}]: leaping {x:e}, every cell {y:e}");
            }
        };
        close("volume", &leap.volume, &every.volume);
        close("density", &leap.density, &every.density);
        close("absorption", &leap.absorption, &every.absorption);
        close("color", &leap.color.concat(), &every.color.concat());
        close("opacity_scale", &[leap.opacity_scale], &[every.opacity_scale]);
        close("origins", &leap.origins.concat(), &every.origins.concat());
        close("directions", &leap.directions.concat(), &every.directions.concat());
        // The air's end point: one-sided (absorption ≥ 0), Richardson-extrapolated.
        let l0 = scene.loss();
        let h = 1e-5;
        let mut at = |x: f64| {
            scene.a[end] = x;
            let l = scene.loss();
            scene.a[end] = 0.0;
            l
        };
        let (d1, d2) = ((at(h) - l0) / h, (at(h / 2.0) - l0) / (h / 2.0));
        let fd = 2.0 * d2 - d1;
        let got = leap.absorption[end];
        println!(
            "air in interval {}: ∂L/∂a[{end}] {got:.10e}, one-sided differences {fd:.10e}",
            if flip { 4 } else { 0 }
        );
        assert!(fd.abs() > 1e-3, "absorption[{end}]: no effect to check");
        assert!((got - fd).abs() < 1e-6 * fd.abs(), "absorption[{end}]: analytic {got} vs {fd}");
    }
}
