//! The GPU kernels against the CPU: the f64 `reference` on a matrix of scenes with stated
//! tolerances, the same algorithm (stepping) at the f32 level, golden rays segment by segment,
//! bit-identical empty-space skipping, and the errors. Runs on any adapter; CI runs it on Mesa's
//! lavapipe. Without an adapter the tests skip, unless `RAYSPLIT_REQUIRE_GPU` is set (CI sets
//! it, so there a missing driver fails instead of passing vacuously).
#![allow(clippy::unwrap_used)]

use std::sync::Arc;

use raysplit::integrate::{cell_cubic, segment, split_cell_in, Ray, RootBudget};
use raysplit::poly::shift3;
use raysplit::traversal::CellWalk;
use raysplit::volume::{Grid, Voxel};
use raysplit::{Camera, Method, Quadrature, RenderControl, RenderOptions, TransferFunction, Volume};
use raysplit_gpu::{Gpu, GpuError};
use raysplit_testing::{max_abs_f32, Rng};

fn gpu() -> Option<Arc<Gpu>> {
    match Gpu::shared() {
        Ok(g) => Some(g),
        Err(e) if std::env::var_os("RAYSPLIT_REQUIRE_GPU").is_some() => panic!("RAYSPLIT_REQUIRE_GPU is set: {e}"),
        Err(e) => {
            eprintln!("skipping GPU test: {e}");
            None
        }
    }
}

fn peaks(width: f64) -> TransferFunction {
    TransferFunction::peaks(&[0.25, 0.5, 0.75], width, &[20.0], &[[0.9, 0.3, 0.2], [0.2, 0.9, 0.3], [0.3, 0.3, 1.0]])
        .unwrap()
}

fn random_scene(seed: u64, n: usize) -> (Volume, TransferFunction) {
    let mut rng = Rng(seed);
    let data: Vec<f64> = (0..n * n * n).map(|_| rng.uniform(0.0, 1.0)).collect();
    let spacing = [rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5)];
    let vol = Volume::new(data, [n, n, n], spacing, [rng.uniform(-1.0, 1.0), 0.0, 0.3]).unwrap();
    let mut d: Vec<f64> = (0..6).map(|_| rng.uniform(-0.1, 1.1)).collect();
    d.sort_by(f64::total_cmp);
    let a = d.iter().map(|_| rng.uniform(0.0, 1.5)).collect();
    let c = d.iter().map(|_| [rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0), rng.uniform(0.0, 1.0)]).collect();
    (vol, TransferFunction::new(d, a, c).unwrap())
}

fn ct_scene() -> (Volume, TransferFunction) {
    // RAYSPLIT_FIXTURES: where a prebuilt test binary finds the fixtures on another machine.
    let dir = std::env::var_os("RAYSPLIT_FIXTURES").map_or_else(
        || std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures"),
        std::path::PathBuf::from,
    );
    let vol = raysplit_io::scene::load_volume(&dir.join("ct-head-crop.nrrd"), None, None).unwrap();
    // Soft tissue faint, bone bright (Hounsfield units).
    let tf = TransferFunction::new(
        vec![-200.0, 0.0, 60.0, 300.0, 600.0, 1000.0],
        vec![0.0, 0.02, 0.0, 0.0, 0.4, 0.6],
        vec![[0.0; 3], [0.8, 0.5, 0.4], [0.8, 0.5, 0.4], [1.0, 1.0, 0.9], [1.0, 1.0, 0.9], [1.0, 1.0, 1.0]],
    )
    .unwrap();
    (vol, tf)
}

fn camera(vol: &Volume, size: usize, yaw: f64) -> Camera {
    Camera::orbit(vol.bounds(), yaw, 20.0, None, 35.0, size, size).unwrap()
}

fn opts(method: Method, quadrature: Quadrature, tolerance: f64) -> RenderOptions {
    RenderOptions { method, quadrature, tolerance, ..RenderOptions::default() }
}

/// GPU split against the CPU f64 reference: the error bound ε plus what f32 positions cost.
fn check_split(name: &str, vol: &Volume, tf: &TransferFunction, cam: &Camera, q: Quadrature, eps: f64, bound: f64) {
    let Some(g) = gpu() else { return };
    let ctrl = RenderControl::default();
    let reference = raysplit::render(vol, tf, cam, &opts(Method::Reference, q, 1e-3), &ctrl).unwrap();
    let got = g.render(vol, tf, cam, &opts(Method::Split, q, eps), &ctrl).unwrap();
    let err = max_abs_f32(&got.data, &reference.data);
    let peak = reference.data.iter().fold(0f32, |m, &x| m.max(x));
    eprintln!("{name}: {q:?} ε={eps}: max error {err:.2e} (bound {bound:.1e}, image max {peak:.3})");
    assert!(peak > 0.05, "{name}: the scene should not be empty");
    assert!(err <= bound, "{name}: max error {err:.3e} above {bound:.1e}");
}

#[test]
fn marschner_lobb_wide_peaks_match_the_reference() {
    let vol = raysplit::marschner_lobb(41, 6.0, 0.25).unwrap();
    let cam = camera(&vol, 48, 30.0);
    check_split("ML 41³ width 0.05", &vol, &peaks(0.05), &cam, Quadrature::Adaptive, 1e-3, 1.2e-3);
    check_split("ML 41³ width 0.05", &vol, &peaks(0.05), &cam, Quadrature::Simpson(10), 1e-3, 2e-3);
}

#[test]
fn marschner_lobb_narrow_peaks_match_the_reference() {
    let vol = raysplit::marschner_lobb(41, 6.0, 0.25).unwrap();
    let cam = camera(&vol, 48, 10.0);
    check_split("ML 41³ width 0.002", &vol, &peaks(0.002), &cam, Quadrature::Adaptive, 1e-3, 1.2e-3);
}

#[test]
fn random_grids_match_the_reference() {
    for seed in 1..4 {
        let (vol, tf) = random_scene(seed, 10);
        let cam = camera(&vol, 32, 40.0 * seed as f64);
        check_split(&format!("random 10³ seed {seed}"), &vol, &tf, &cam, Quadrature::Adaptive, 1e-3, 1.2e-3);
    }
}

#[test]
fn ct_head_matches_the_reference() {
    let (vol, tf) = ct_scene();
    let cam = camera(&vol, 48, 200.0);
    check_split("CT crop", &vol, &tf, &cam, Quadrature::Adaptive, 1e-3, 1.2e-3);
    check_split("CT crop", &vol, &tf, &cam, Quadrature::Simpson(10), 1e-3, 2e-3);
}

/// Stepping is the same algorithm on both: the GPU in f32 against the CPU in f64 differs by
/// f32 rounding only, far below the method's own error.
fn check_stepping(g: &Gpu, name: &str, vol: &Volume, tf: &TransferFunction, cam: &Camera, step: f64) {
    let ctrl = RenderControl::default();
    let o = RenderOptions { method: Method::Stepping, step, ..RenderOptions::default() };
    let cpu = raysplit::render(vol, tf, cam, &o, &ctrl).unwrap();
    let got = g.render(vol, tf, cam, &o, &ctrl).unwrap();
    let err = max_abs_f32(&got.data, &cpu.data);
    eprintln!("{name} {step}: GPU f32 vs CPU f64 max diff {err:.2e}");
    assert!(err < 2e-4, "{name}: stepping differs by {err:.3e}");
}

#[test]
fn stepping_matches_cpu_stepping() {
    let Some(g) = gpu() else { return };
    for (vol, tf) in [random_scene(7, 12), (raysplit::marschner_lobb(33, 6.0, 0.25).unwrap(), peaks(0.05))] {
        check_stepping(&g, "stepping", &vol, &tf, &camera(&vol, 40, 75.0), 0.25);
    }
}

/// Step transfer functions (two points at one position, DESIGN §3) on the GPU: split against
/// the CPU reference, stepping against CPU stepping.
#[test]
fn step_transfer_functions_match_the_cpu() {
    let Some(g) = gpu() else { return };
    let (vol, _) = random_scene(31, 12);
    let tf = TransferFunction::new(
        vec![0.2, 0.35, 0.35, 0.5, 0.5, 0.7, 0.85, 0.85],
        vec![0.0, 0.0, 1.2, 1.2, 0.0, 0.4, 2.0, 0.3],
        vec![
            [0.2, 0.4, 0.9],
            [0.2, 0.4, 0.9],
            [0.9, 0.5, 0.1],
            [0.9, 0.5, 0.1],
            [0.5; 3],
            [0.3, 0.9, 0.3],
            [1.0; 3],
            [0.6, 0.1, 0.1],
        ],
    )
    .unwrap();
    let cam = camera(&vol, 40, 140.0);
    check_split("random 12³ step TF", &vol, &tf, &cam, Quadrature::Adaptive, 1e-3, 1.2e-3);
    check_split("random 12³ step TF", &vol, &tf, &cam, Quadrature::Simpson(10), 1e-3, 2e-3);
    check_stepping(&g, "stepping, step TF", &vol, &tf, &cam, 0.25);
    // Cells whose corner range ends exactly at a step down to σ = 0, from σ = 0 at its start:
    // σ > 0 only strictly inside, where no control point lies (values 0 and 5 only).
    let mut rng = Rng(8);
    let data: Vec<u8> = (0..10 * 10 * 10).map(|_| if rng.uniform(0.0, 1.0) < 0.5 { 0 } else { 5 }).collect();
    let vol = Volume::new(data, [10; 3], [1.0; 3], [0.0; 3]).unwrap();
    let tf =
        TransferFunction::new(vec![0.0, 5.0, 5.0, 10.0], vec![0.0, 0.8, 0.0, 0.0], vec![[0.9, 0.6, 0.3]; 4]).unwrap();
    check_split("binary 10³, step down at 5", &vol, &tf, &camera(&vol, 32, 30.0), Quadrature::Adaptive, 1e-3, 1.2e-3);
}

/// Missing data (NaN voxels) is transparent on the GPU as on the CPU: split against the CPU
/// reference, stepping against CPU stepping, on a random grid with a NaN ball and scattered NaN.
#[test]
fn missing_data_matches_the_cpu() {
    let Some(g) = gpu() else { return };
    let (vol, tf) = random_scene(23, 14);
    let n = 14;
    let mut rng = Rng(3);
    let data: Vec<f64> = (0..n * n * n)
        .map(|i| {
            let p = [(i % n) as f64, (i / n % n) as f64, (i / (n * n)) as f64];
            let d2: f64 = p.iter().map(|x| (x - 6.0).powi(2)).sum();
            if d2 < 12.0 || rng.uniform(0.0, 1.0) < 0.03 {
                f64::NAN
            } else {
                vol.value(i % n, i / n % n, i / (n * n))
            }
        })
        .collect();
    let holes = Volume::new(data, vol.dims(), vol.spacing(), vol.origin()).unwrap();
    assert!(holes.nan_count() > 50);
    let cam = camera(&holes, 40, 60.0);
    check_split("random 14³ with NaN", &holes, &tf, &cam, Quadrature::Adaptive, 1e-3, 1.2e-3);
    check_stepping(&g, "stepping with NaN", &holes, &tf, &cam, 0.25);
}

/// Rays given one by one (`integrate_rays`) agree with the same rays on the CPU; rays that miss
/// the box or start inside it are handled like the CPU does.
#[test]
fn arbitrary_rays_match_the_reference() {
    let Some(g) = gpu() else { return };
    let (vol, tf) = random_scene(11, 9);
    let (lo, hi) = vol.bounds();
    let mut rng = Rng(5);
    let mut o = vec![];
    let mut d = vec![];
    for i in 0..200 {
        let inside = i % 4 == 0;
        let target: [f64; 3] = std::array::from_fn(|a| rng.uniform(lo[a], hi[a]));
        let origin: [f64; 3] = std::array::from_fn(|a| {
            if inside {
                rng.uniform(lo[a], hi[a])
            } else {
                rng.uniform(lo[a] - 20.0, hi[a] + 20.0)
            }
        });
        o.push(origin);
        // Every 7th ray points away from the box (misses unless it starts inside).
        let s = if i % 7 == 0 { -1.0 } else { 1.0 };
        d.push(std::array::from_fn(|a| s * (target[a] - origin[a])));
    }
    let ctrl = RenderControl::default();
    let reference =
        raysplit::integrate_rays(&vol, &tf, &o, &d, &opts(Method::Reference, Quadrature::Adaptive, 1e-3), &ctrl)
            .unwrap();
    let got = g.integrate_rays(&vol, &tf, &o, &d, &opts(Method::Split, Quadrature::Adaptive, 1e-3), &ctrl).unwrap();
    let err = got.iter().flatten().zip(reference.iter().flatten()).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
    eprintln!("200 arbitrary rays: max error {err:.2e}");
    assert!(err <= 1.2e-3, "max error {err:.3e}");
}

/// The box is closed on the GPU too: rays in each face (along both other axes), along each edge
/// and starting on a face agree with the CPU reference (which `box_faces.rs` checks against an
/// independent integrator), on a grid whose faces' world positions round off the face.
#[test]
fn rays_on_the_boundary_match_the_reference() {
    let Some(g) = gpu() else { return };
    let data: Vec<f64> = {
        let mut rng = Rng(17);
        (0..9 * 3 * 4).map(|_| rng.uniform(0.0, 1.0)).collect()
    };
    // Spacing and origin for which (hi − origin)/spacing rounds above n − 1 on some axes.
    let vol = Volume::new(
        data,
        [9, 3, 4],
        [0.9015689971977806, 1.2318775351570506, 1.443151626717878],
        [1.4953742872161815, 4.074217583459562, -0.32287012711253915],
    )
    .unwrap();
    let tf = TransferFunction::new(
        vec![0.0, 0.4, 1.0],
        vec![0.2, 1.5, 0.6],
        vec![[1.0, 0.2, 0.1], [0.3, 0.9, 0.2], [0.1, 0.3, 1.0]],
    )
    .unwrap();
    let (lo, hi) = vol.bounds();
    let mid: [f64; 3] = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
    let (mut o, mut d) = (vec![], vec![]);
    for a in 0..3 {
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        for face in [lo[a], hi[a]] {
            for along in [b, c] {
                let mut p = mid;
                p[a] = face;
                p[along] = lo[along] - 2.0;
                let mut dir = [0.0; 3];
                dir[along] = 1.0;
                o.push(p);
                d.push(dir);
                // Starting on the face, along it.
                let mut p = mid;
                p[a] = face;
                o.push(p);
                d.push(dir.map(|x| -x));
            }
        }
        for (eb, ec) in [(lo[b], lo[c]), (lo[b], hi[c]), (hi[b], lo[c]), (hi[b], hi[c])] {
            let mut p = [0.0; 3];
            p[a] = lo[a] - 1.0;
            p[b] = eb;
            p[c] = ec;
            let mut dir = [0.0; 3];
            dir[a] = 1.0;
            o.push(p);
            d.push(dir);
        }
    }
    let ctrl = RenderControl::default();
    let reference =
        raysplit::integrate_rays(&vol, &tf, &o, &d, &opts(Method::Reference, Quadrature::Adaptive, 1e-3), &ctrl)
            .unwrap();
    assert!(reference.iter().all(|r| r[3] > 0.3), "every boundary ray crosses the volume: {reference:?}");
    let got = g.integrate_rays(&vol, &tf, &o, &d, &opts(Method::Split, Quadrature::Adaptive, 1e-3), &ctrl).unwrap();
    for (i, (x, y)) in got.iter().zip(&reference).enumerate() {
        let err = (0..4).map(|c| (x[c] - y[c]).abs()).fold(0.0, f64::max);
        assert!(err <= 1.2e-3, "boundary ray {i} ({:?} {:?}): {x:?}, reference {y:?}", o[i], d[i]);
    }
}

/// The CPU's segments of one ray in f64, with the same bookkeeping the kernel records.
fn cpu_segments(
    vol: &Volume,
    tf: &TransferFunction,
    o_w: [f64; 3],
    d_w: [f64; 3],
) -> Vec<(f64, f64, usize, f64, [f64; 3])> {
    match vol.data() {
        raysplit::VolumeData::F64(b) => {
            cpu_segments_in(vol, Grid { data: b.voxels(), dims: vol.dims(), nan: vol.nan_count() > 0 }, tf, o_w, d_w)
        }
        raysplit::VolumeData::F32(b) => {
            cpu_segments_in(vol, Grid { data: b.voxels(), dims: vol.dims(), nan: vol.nan_count() > 0 }, tf, o_w, d_w)
        }
        _ => panic!("float test volumes only"),
    }
}

fn cpu_segments_in<S: Voxel>(
    vol: &Volume,
    grid: Grid<'_, S>,
    tf: &TransferFunction,
    o_w: [f64; 3],
    d_w: [f64; 3],
) -> Vec<(f64, f64, usize, f64, [f64; 3])> {
    let table = tf.table::<f64>();
    let (o, d, dw) = raysplit::grid_ray(vol.origin(), vol.spacing(), vol.dims(), o_w, d_w);
    let ray = Ray::clip(o, d, dw, vol.dims()).unwrap();
    let p = RenderOptions::default().params::<f64>(vol.min_spacing());
    let n = table.d.len();
    let mut out = vec![];
    for seg in CellWalk::new(ray.o, ray.d, vol.dims(), ray.t_enter, ray.t_exit) {
        let len = seg.t1 - seg.t0;
        let c = grid.corners::<f64>(seg.cell);
        let (lo, hi) = c.iter().fold((c[0], c[0]), |(l, h), &v| (l.min(v), h.max(v)));
        if len <= 0.0 || table.empty_on(lo, hi) {
            continue;
        }
        let local: [f64; 3] =
            std::array::from_fn(|a| (ray.o[a] + seg.t0 * ray.d[a] - seg.cell[a] as f64).clamp(0.0, 1.0));
        let cubic = cell_cubic(&c, local, ray.d);
        split_cell_in(&cubic, len, &table, lo, hi, &mut RootBudget::exact(), |s0, s1, k| {
            let iv = &table.intervals[k];
            if s1 - s0 > 0.0 && iv.sigma_max > 0.0 {
                let q = shift3(&cubic, s0);
                let r = segment(&q, s1 - s0, iv, k == 0 || k == n, &p, 1e-9);
                let (e, tau) = (r.e, r.tau);
                let t0 = seg.t0 - ray.t_enter;
                out.push((t0 + s0, t0 + s1, k, tau, e));
            }
            true
        });
    }
    out
}

/// Golden rays segment by segment: along rays through a smooth volume with a many-point TF,
/// the kernel's split points, intervals and optical depths are the CPU's to f32 accuracy.
#[test]
fn golden_rays_segment_by_segment() {
    let Some(g) = gpu() else { return };
    let vol = raysplit::marschner_lobb(17, 6.0, 0.25).unwrap();
    let tf = TransferFunction::new(
        vec![0.1, 0.3, 0.35, 0.5, 0.62, 0.8],
        vec![0.5, 3.0, 0.2, 4.0, 1.0, 2.0],
        vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [1.0, 0.0, 1.0]],
    )
    .unwrap()
    .with_opacity_scale(0.05)
    .unwrap();
    let rays = [
        ([-3.0, -2.2, -1.7], [1.0, 0.8, 0.55]),
        ([2.5, -0.3, 3.0], [-0.9, 0.1, -1.0]),
        ([0.1, 0.2, -4.0], [0.01, -0.02, 1.0]),
    ];
    for (o, d) in rays {
        // Segments shorter than f32 resolves (a crossing a rounding away from a cell face)
        // exist on one side only and carry no optical depth: compare the rest.
        let visible = 1e-5;
        let cpu: Vec<_> = cpu_segments(&vol, &tf, o, d).into_iter().filter(|s| s.1 - s.0 > visible).collect();
        let o_gpu = RenderOptions { tolerance: 1e-6, ..RenderOptions::default() };
        let gpu_segs: Vec<_> = g
            .trace_segments(&vol, &tf, o, d, &o_gpu, 4096)
            .unwrap()
            .into_iter()
            .filter(|s| s.t1 - s.t0 > visible)
            .collect();
        assert!(cpu.len() > 20, "the ray should cross many points, got {}", cpu.len());
        assert_eq!(gpu_segs.len(), cpu.len(), "segment count along {o:?} → {d:?}");
        eprintln!("golden ray {o:?} → {d:?}: {} segments agree", cpu.len());
        for (i, (c, s)) in cpu.iter().zip(&gpu_segs).enumerate() {
            assert_eq!(s.interval, c.2, "segment {i}: interval");
            assert!(
                (s.t0 - c.0).abs() < 2e-5 && (s.t1 - c.1).abs() < 2e-5,
                "segment {i}: [{}, {}] vs {c:?}",
                s.t0,
                s.t1
            );
            assert!((s.tau - c.3).abs() <= 1e-6 + 1e-4 * c.3, "segment {i}: τ {} vs {}", s.tau, c.3);
            for ch in 0..3 {
                let (a, b) = (s.emission[ch], c.4[ch]);
                assert!((a - b).abs() <= 1e-6 + 1e-4 * b.abs(), "segment {i}: emission {:?} vs {:?}", s.emission, c.4);
            }
        }
    }
}

/// Jumping over empty blocks leaves the walk exactly where walking through would: the images
/// with and without skipping are bit-identical on the GPU too.
#[test]
fn empty_space_skipping_is_bit_identical() {
    let Some(g) = gpu() else { return };
    // Gaussian blobs in empty space: most blocks are empty and the blobs start right at
    // block faces, so skipping one cell too many or too few shows.
    let n = 48;
    let mut rng = Rng(3);
    let blobs: Vec<[f64; 4]> = (0..12)
        .map(|_| [rng.uniform(4.0, 44.0), rng.uniform(4.0, 44.0), rng.uniform(4.0, 44.0), rng.uniform(2.0, 5.0)])
        .collect();
    let mut data = vec![0f32; n * n * n];
    for (i, v) in data.iter_mut().enumerate() {
        let p = [(i % n) as f64, ((i / n) % n) as f64, (i / (n * n)) as f64];
        let s: f64 = blobs
            .iter()
            .map(|b| (-((p[0] - b[0]).powi(2) + (p[1] - b[1]).powi(2) + (p[2] - b[2]).powi(2)) / (b[3] * b[3])).exp())
            .sum();
        *v = s as f32;
    }
    let vol = Volume::new(data, [n, n, n], [1.0; 3], [0.0; 3]).unwrap();
    let tf = TransferFunction::new(
        vec![0.05, 0.3, 1.0],
        vec![0.0, 0.3, 0.5],
        vec![[1.0, 0.5, 0.2], [0.2, 0.9, 0.4], [1.0; 3]],
    )
    .unwrap();
    let cam = camera(&vol, 64, 15.0);
    let ctrl = RenderControl::default();
    let on = g.render(&vol, &tf, &cam, &RenderOptions::default(), &ctrl).unwrap();
    let off =
        g.render(&vol, &tf, &cam, &RenderOptions { skip_empty: false, ..RenderOptions::default() }, &ctrl).unwrap();
    assert!(on.data.iter().any(|&x| x > 0.1));
    assert!(on.data == off.data, "skipping changed the image");

    // Matter right behind a block face, met along each axis in both directions: block 0 of
    // 8 cells is empty (vertices 0..=8 zero), vertex layer 9 is not.
    let n = 20;
    let mut rays = (vec![], vec![]);
    for axis in 0..3 {
        let mut data = vec![0f32; n * n * n];
        for (i, v) in data.iter_mut().enumerate() {
            let p = [i % n, (i / n) % n, i / (n * n)];
            if p[axis] == 9 || p[axis] == 10 {
                *v = 1.0;
            }
        }
        let vol = Volume::new(data, [n, n, n], [1.0; 3], [0.0; 3]).unwrap();
        let tf = TransferFunction::new(vec![0.0, 1.0], vec![0.0, 2.0], vec![[1.0, 0.5, 0.0]; 2]).unwrap();
        rays.0.clear();
        rays.1.clear();
        for (k, s) in [(0.0, 1.0), (19.0, -1.0)] {
            let mut o = [5.3, 7.7, 11.1];
            o[axis] = k - s;
            let mut d = [0.01, -0.02, 0.015];
            d[axis] = s;
            rays.0.push(o);
            rays.1.push(d);
        }
        let ctrl = RenderControl::default();
        let on = g.integrate_rays(&vol, &tf, &rays.0, &rays.1, &RenderOptions::default(), &ctrl).unwrap();
        let off_o = RenderOptions { skip_empty: false, ..RenderOptions::default() };
        let off = g.integrate_rays(&vol, &tf, &rays.0, &rays.1, &off_o, &ctrl).unwrap();
        assert!(on.iter().all(|p| p[3] > 0.5), "axis {axis}: {on:?}");
        assert_eq!(on, off, "axis {axis}: skipping changed the result");
    }
}

/// An opaque slab: early termination stops inside the budget (α within ε/2 of 1).
#[test]
fn early_termination_stays_in_budget() {
    let Some(g) = gpu() else { return };
    let vol = Volume::new(vec![1.0f32; 8 * 8 * 8], [8, 8, 8], [1.0; 3], [0.0; 3]).unwrap();
    let tf = TransferFunction::new(vec![0.0, 2.0], vec![50.0, 50.0], vec![[0.5, 0.25, 1.0]; 2]).unwrap();
    let rgba = g
        .integrate_rays(
            &vol,
            &tf,
            &[[3.5, 3.5, -5.0]],
            &[[0.0, 0.0, 1.0]],
            &RenderOptions::default(),
            &RenderControl::default(),
        )
        .unwrap()[0];
    // Constant colour: C = c·α exactly; α = 1 − e^{−350} up to the termination threshold.
    assert!((rgba[3] - 1.0).abs() <= 5e-4, "{rgba:?}");
    for (c, want) in [0.5, 0.25, 1.0].iter().enumerate() {
        assert!((rgba[c] - want * rgba[3]).abs() < 1e-6, "{rgba:?}");
    }
}

#[test]
fn progress_reaches_the_total_and_cancel_stops() {
    let Some(g) = gpu() else { return };
    let vol = raysplit::marschner_lobb(17, 6.0, 0.25).unwrap();
    let cam = camera(&vol, 300, 0.0);
    let seen = std::sync::Mutex::new(vec![]);
    let cb = |done: usize, total: usize| seen.lock().unwrap().push((done, total));
    let ctrl = RenderControl { cancel: None, progress: Some(&cb) };
    g.render(&vol, &peaks(0.05), &cam, &RenderOptions::default(), &ctrl).unwrap();
    let seen = seen.into_inner().unwrap();
    assert_eq!(seen.last(), Some(&(300 * 300, 300 * 300)), "{seen:?}");
    assert!(seen.windows(2).all(|w| w[0].0 < w[1].0));
    let stop = std::sync::atomic::AtomicBool::new(true);
    let ctrl = RenderControl { cancel: Some(&stop), progress: None };
    let e = g.render(&vol, &peaks(0.05), &cam, &RenderOptions::default(), &ctrl).unwrap_err();
    assert!(matches!(e, GpuError::Core(raysplit::Error::Cancelled)), "{e}");
}

#[test]
fn unsupported_options_and_oversized_volumes_are_refused_by_name() {
    let Some(g) = gpu() else { return };
    let vol = raysplit::marschner_lobb(9, 6.0, 0.25).unwrap();
    let cam = camera(&vol, 8, 0.0);
    let ctrl = RenderControl::default();
    for (opts, field) in [
        (RenderOptions { method: Method::Reference, ..RenderOptions::default() }, "method"),
        (RenderOptions { method: Method::Preintegrated, ..RenderOptions::default() }, "method"),
        (RenderOptions { shading: Some(raysplit::Shading::default()), ..RenderOptions::default() }, "shading"),
        (RenderOptions { emission: raysplit::Emission::Direct, ..RenderOptions::default() }, "emission"),
        (RenderOptions { tolerance: f64::NAN, ..RenderOptions::default() }, "tolerance"),
    ] {
        let e = g.render(&vol, &peaks(0.05), &cam, &opts, &ctrl).unwrap_err().to_string();
        assert!(e.contains(field), "{field}: {e}");
    }
    let fine = RenderOptions { method: Method::Stepping, step: 1e-7, ..RenderOptions::default() };
    let e = g.render(&vol, &peaks(0.05), &cam, &fine, &ctrl).unwrap_err().to_string();
    assert!(e.contains("step") && e.contains("samples per ray"), "{e}");
    // One side longer than the device's largest 3-D texture.
    let side = g.max_volume_side() + 1;
    let big = Volume::new(vec![0u8; side * 2 * 2], [side, 2, 2], [1.0; 3], [0.0; 3]).unwrap();
    let e = g.upload(&big).unwrap_err().to_string();
    assert!(e.contains("volume size along x") && e.contains(&(side - 1).to_string()), "{e}");
}

/// Rays go in passes of a bounded number of cells or samples where a driver bounds loop
/// iterations (llvmpipe); the images do not depend on the pass budget, bit for bit.
#[test]
fn passes_do_not_change_the_image() {
    if gpu().is_none() {
        return;
    }
    let short = Gpu::with_pass_budget(3, 50).unwrap();
    let whole = Gpu::with_pass_budget(u32::MAX, u32::MAX).unwrap();
    let ctrl = RenderControl::default();
    let vol = raysplit::marschner_lobb(33, 6.0, 0.25).unwrap();
    let cam = camera(&vol, 32, 50.0);
    for o in [
        RenderOptions::default(),
        RenderOptions { quadrature: Quadrature::Simpson(10), ..RenderOptions::default() },
        RenderOptions { method: Method::Stepping, step: 0.3, ..RenderOptions::default() },
    ] {
        let a = short.render(&vol, &peaks(0.05), &cam, &o, &ctrl).unwrap();
        let b = whole.render(&vol, &peaks(0.05), &cam, &o, &ctrl).unwrap();
        assert!(a.data.iter().any(|&x| x > 0.1));
        assert!(a.data == b.data, "{:?}: the pass budget changed the image", o.method);
    }
}

/// A long ray: 70 000 stepping samples through a constant slab against the closed form (llvmpipe
/// alone would stop a loop nest after 65535 iterations).
#[test]
fn long_rays_are_integrated_to_the_end() {
    let Some(g) = gpu() else { return };
    let vol = Volume::new(vec![0.5f32; 8 * 8 * 8], [8, 8, 8], [1.0; 3], [0.0; 3]).unwrap();
    let tf = TransferFunction::new(vec![0.0, 1.0], vec![0.1, 0.1], vec![[1.0; 3]; 2]).unwrap();
    let o = RenderOptions { method: Method::Stepping, step: 1e-4, ..RenderOptions::default() };
    let rgba =
        g.integrate_rays(&vol, &tf, &[[-1.0, 3.5, 3.5]], &[[1.0, 0.0, 0.0]], &o, &RenderControl::default()).unwrap();
    let exact = 1.0 - (-0.7f64).exp();
    assert!((rgba[0][3] - exact).abs() < 1e-4, "α {} vs {exact}", rgba[0][3]);
}

/// The real CT head (`RAYSPLIT_DATA`, default `../shared/data`) with the skin and bone TF of
/// bench/scenes/ct_head.json: the paper's kind of scene at a small image size.
#[test]
fn full_ct_head_matches_the_reference() {
    let Some(g) = gpu() else { return };
    let Some(path) = raysplit_testing::data_file("ct-head.nrrd") else { return };
    let vol = raysplit_io::scene::load_volume(&path, None, None).unwrap();
    // The TF of bench/scenes/ct_head.json, embedded so that a prebuilt test binary has it too.
    let scene = std::path::Path::new("bench/scenes/ct_head.json");
    let tf = raysplit_io::Scene::parse(
        include_str!("../../../bench/scenes/ct_head.json"),
        scene,
        &raysplit_testing::data_dir(),
    )
    .unwrap()
    .transfer_function()
    .unwrap();
    let cam = Camera::orbit(vol.bounds(), 120.0, 20.0, None, 35.0, 96, 54).unwrap();
    check_split("CT head", &vol, &tf, &cam, Quadrature::Simpson(10), 1e-3, 1.2e-3);
    check_split("CT head", &vol, &tf, &cam, Quadrature::Adaptive, 1e-3, 1.2e-3);
    check_stepping(&g, "CT head stepping", &vol, &tf, &cam, 0.5);
}

/// The adaptive rule does its work: where colour varies strongly along segments, two Simpson
/// panels miss ε = 1e-4 and the adaptive rule reaches it.
#[test]
fn adaptive_quadrature_reaches_a_tight_tolerance() {
    let Some(g) = gpu() else { return };
    let vol = raysplit::marschner_lobb(17, 6.0, 0.25).unwrap();
    // Few points, strong colour ramps, moderate absorption: long segments with varying colour.
    let tf = TransferFunction::new(
        vec![0.0, 0.5, 1.0],
        vec![4.0, 8.0, 4.0],
        vec![[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
    )
    .unwrap();
    let cam = camera(&vol, 24, 35.0);
    let ctrl = RenderControl::default();
    let reference =
        raysplit::render(&vol, &tf, &cam, &opts(Method::Reference, Quadrature::Adaptive, 1e-3), &ctrl).unwrap();
    let err = |q| {
        let img = g.render(&vol, &tf, &cam, &opts(Method::Split, q, 1e-4), &ctrl).unwrap();
        max_abs_f32(&img.data, &reference.data)
    };
    let (coarse, adaptive) = (err(Quadrature::Simpson(2)), err(Quadrature::Adaptive));
    eprintln!("ε = 1e-4: Simpson-2 max error {coarse:.2e}, adaptive {adaptive:.2e}");
    assert!(coarse > 1e-4, "the scene should need quadrature: Simpson-2 error {coarse:.2e}");
    assert!(adaptive <= 1.2e-4, "adaptive error {adaptive:.2e}");
}
