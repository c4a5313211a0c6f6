//! The vector front end (`RenderOptions::simd`) against the scalar path, on every lane path the
//! processor runs (AVX-512, AVX2, NEON): images and ray lists bit for bit identical. One test in
//! its own binary, so that the count of rays the vector path traced is this test's alone: on each
//! lane path it must have run (a comparison of the scalar path with itself would prove nothing);
//! elsewhere both sides are the scalar path and the test says so.
#![allow(clippy::unwrap_used)]

mod common;

use common::{random_rays, Rng};
use raysplit::render::{
    force_lane_walk, limit_vector_path, vector_front_end, vector_leaps, vector_path, vector_rays_traced, VectorPath,
};
use raysplit::{
    integrate_rays, marschner_lobb, Camera, Precision, Projection, RenderControl, RenderOptions, TransferFunction,
    Volume, VolumeData,
};

/// Renders with the vector front end and without, and checks every value bit for bit; returns
/// how many rays the vector path traced.
fn same_image(what: &str, vol: &Volume, tf: &TransferFunction, cam: &Camera, opts: &RenderOptions) -> u64 {
    let ctrl = RenderControl::default();
    let scalar = raysplit::render(vol, tf, cam, &RenderOptions { simd: false, ..opts.clone() }, &ctrl).unwrap();
    let before = vector_rays_traced();
    let vector = raysplit::render(vol, tf, cam, opts, &ctrl).unwrap();
    let traced = vector_rays_traced() - before;
    let differ = scalar.data.iter().zip(&vector.data).filter(|(a, b)| a.to_bits() != b.to_bits()).count();
    assert_eq!(differ, 0, "{what}: {differ} of {} values differ", scalar.data.len());
    traced
}

/// f32 voxels: random values with smooth structure (so the TF's support is thin sheets).
fn smooth_volume(rng: &mut Rng, dims: [usize; 3], spacing: [f64; 3]) -> Volume {
    let f = [rng.uniform(0.5, 3.0), rng.uniform(0.5, 3.0), rng.uniform(0.5, 3.0)];
    let mut data = Vec::with_capacity(dims[0] * dims[1] * dims[2]);
    for z in 0..dims[2] {
        for y in 0..dims[1] {
            for x in 0..dims[0] {
                let v = ((x as f64 * f[0] / dims[0] as f64 * 6.0).sin()
                    + (y as f64 * f[1] / dims[1] as f64 * 6.0).cos()
                    + (z as f64 * f[2] / dims[2] as f64 * 6.0).sin())
                    / 6.0
                    + 0.5
                    + rng.uniform(-0.01, 0.01);
                data.push(v as f32);
            }
        }
    }
    Volume::new(data, dims, spacing, [rng.uniform(-1.0, 1.0), 0.0, rng.uniform(-1.0, 1.0)]).unwrap()
}

#[test]
fn vector_front_end_gives_the_scalar_paths_images_bit_for_bit() {
    // Each path with its walk in lanes and ray by ray (each path's own choice is one of them).
    for path in paths() {
        limit_vector_path(path);
        assert_eq!(vector_path(), path);
        for lanes in [true, false] {
            force_lane_walk(Some(lanes));
            eprintln!("the {path} path (walk in lanes: {lanes}) against the scalar one");
            images_match();
        }
    }
    force_lane_walk(None);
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
fn images_match() {
    let mut traced = 0;
    let mut rng = Rng(11);
    let opts = RenderOptions::default();

    // Marschner–Lobb, narrow and wide peaks, views along the axes (rays with zero direction
    // components, ties between axes) and oblique ones, one thread and all.
    let ml = marschner_lobb(40, 6.0, 0.25).unwrap();
    for (width, yaw, pitch) in
        [(0.002, 30.0, 25.0), (0.05, 0.0, 0.0), (0.02, 45.0, 35.264_389_682_754_654), (0.01, 90.0, -89.0)]
    {
        let c = [0.25, 0.5, 0.75];
        let tf =
            TransferFunction::peaks(&c, width, &[2.0 / width], &[[0.9, 0.3, 0.1], [0.2, 0.8, 0.3], [0.1, 0.3, 0.9]])
                .unwrap();
        let cam = Camera::orbit(ml.bounds(), yaw, pitch, None, 45.0, 160, 160).unwrap();
        for threads in [Some(1), None] {
            let o = RenderOptions { threads, ..opts.clone() };
            traced += same_image(&format!("ML width {width} yaw {yaw} pitch {pitch}"), &ml, &tf, &cam, &o);
        }
        // And within the tolerance of the f64 reference (an independent check of the image
        // both paths gave, whichever ran).
        let ctrl = RenderControl::default();
        let reference = RenderOptions { method: raysplit::Method::Reference, ..opts.clone() };
        let want = raysplit::render(&ml, &tf, &cam, &reference, &ctrl).unwrap();
        let got = raysplit::render(&ml, &tf, &cam, &opts, &ctrl).unwrap();
        let err = want.data.iter().zip(&got.data).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(f64::from(err) <= opts.tolerance + 1e-6, "ML width {width}: {err} from the reference");
    }

    // Small blobs in a large empty box: the lanes leap over the empty space around them (the
    // cell mask's far bits), from outside the box, from inside it, along an axis and along a
    // diagonal; leaps that end at the box's exit and leaps that end beside a blob.
    let leaps_before = vector_leaps();
    let n = 72;
    let blobs = [[20.0, 30.0, 40.0], [50.0, 50.0, 25.0], [36.5, 36.5, 36.5]];
    let data: Vec<f32> = (0..n * n * n)
        .map(|i| {
            let p = [(i % n) as f64, (i / n % n) as f64, (i / (n * n)) as f64];
            blobs
                .iter()
                .map(|b| {
                    let r2: f64 = (0..3).map(|a| (p[a] - b[a]).powi(2)).sum();
                    (-r2 / 18.0).exp()
                })
                .sum::<f64>() as f32
        })
        .collect();
    let sparse = Volume::new(data, [n, n, n], [1.0, 0.8, 1.2], [0.0; 3]).unwrap();
    let tf = TransferFunction::new(vec![0.2, 0.5, 0.9], vec![0.0, 3.0, 1.0], vec![[0.9, 0.5, 0.2]; 3]).unwrap();
    let (lo, hi) = sparse.bounds();
    let mid: [f64; 3] = std::array::from_fn(|a| (lo[a] + hi[a]) / 2.0);
    let corner: [f64; 3] = std::array::from_fn(|a| lo[a] + 0.1 * (hi[a] - lo[a]));
    let cams = [
        Camera::orbit(sparse.bounds(), 33.0, 21.0, None, 45.0, 140, 140).unwrap(),
        Camera::orbit(sparse.bounds(), 0.0, 0.0, None, 30.0, 140, 140).unwrap(),
        Camera::new(corner, mid, [0.0, 0.0, 1.0], Projection::Perspective { fov_y: 90.0 }, 140, 140).unwrap(),
        Camera::new(
            [mid[0], mid[1], lo[2] - 5.0],
            mid,
            [0.0, 1.0, 0.0],
            Projection::Orthographic { height: 1.1 * (hi[1] - lo[1]) },
            140,
            140,
        )
        .unwrap(),
    ];
    for (k, cam) in cams.iter().enumerate() {
        traced += same_image(&format!("blobs in an empty box, camera {k}"), &sparse, &tf, cam, &opts);
    }
    if vector_front_end() {
        let leaps = vector_leaps() - leaps_before;
        assert!(leaps > 10_000, "the walk leapt only {leaps} times: the leaps' comparison is vacuous");
    }

    // Smooth random volumes with uneven spacing; TFs whose support has closed and open ends
    // and a plateau; the camera inside the volume; an orthographic view along an axis; a
    // volume one cell thick.
    let tfs = [
        TransferFunction::new(vec![0.3, 0.35, 0.5, 0.6, 0.62], vec![0.0, 4.0, 4.0, 0.0, 3.0], vec![[0.5, 0.6, 0.7]; 5])
            .unwrap(),
        TransferFunction::new(
            vec![0.0, 0.45, 0.46, 0.55, 1.0],
            vec![0.0, 0.0, 9.0, 0.0, 0.0],
            vec![[1.0, 0.2, 0.4]; 5],
        )
        .unwrap(),
    ];
    for (case, dims) in [[33, 21, 27], [26, 30, 2], [2, 19, 23]].into_iter().enumerate() {
        let spacing = [rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5), rng.uniform(0.5, 1.5)];
        let vol = smooth_volume(&mut rng, dims, spacing);
        let (lo, hi) = vol.bounds();
        let mid: [f64; 3] = std::array::from_fn(|a| (lo[a] + hi[a]) / 2.0);
        let inside: [f64; 3] = std::array::from_fn(|a| lo[a] + 0.3 * (hi[a] - lo[a]));
        let cams = [
            Camera::orbit(vol.bounds(), 20.0 + 30.0 * case as f64, 15.0, None, 50.0, 150, 140).unwrap(),
            Camera::new(inside, mid, [0.0, 0.0, 1.0], Projection::Perspective { fov_y: 80.0 }, 150, 150).unwrap(),
            Camera::new(
                [mid[0], lo[1] - 10.0, mid[2]],
                mid,
                [0.0, 0.0, 1.0],
                Projection::Orthographic { height: 1.2 * (hi[2] - lo[2]).max(hi[0] - lo[0]) },
                150,
                150,
            )
            .unwrap(),
        ];
        for (t, tf) in tfs.iter().enumerate() {
            for (k, cam) in cams.iter().enumerate() {
                traced += same_image(&format!("volume {dims:?}, tf {t}, camera {k}"), &vol, tf, cam, &opts);
            }
        }
    }

    // The other voxel types (i16 with negative values; u8, whose corner pairs are read as
    // 32-bit words, moved back from the volume's end).
    let base = smooth_volume(&mut rng, [31, 25, 28], [0.9, 1.1, 1.0]);
    let VolumeData::F32(b) = base.data() else { unreachable!() };
    let vals: Vec<f64> = b.voxels().iter().map(|&v| f64::from(v)).collect();
    let points = [0.3, 0.35, 0.5, 0.6, 0.62];
    let scaled_tf = |scale: f64, shift: f64| {
        let d = points.iter().map(|p| (p - shift) * scale).collect();
        TransferFunction::new(d, vec![0.0, 4.0, 4.0, 0.0, 3.0], vec![[0.5, 0.6, 0.7]; 5]).unwrap()
    };
    let (dims, sp, org) = (base.dims(), base.spacing(), base.origin());
    let typed: [(Volume, TransferFunction); 5] = [
        (
            Volume::new(vals.iter().map(|v| ((v - 0.5) * 60000.0) as i16).collect::<Vec<_>>(), dims, sp, org).unwrap(),
            scaled_tf(60000.0, 0.5),
        ),
        (
            Volume::new(vals.iter().map(|v| (v * 60000.0) as u16).collect::<Vec<_>>(), dims, sp, org).unwrap(),
            scaled_tf(60000.0, 0.0),
        ),
        (Volume::new(vals.clone(), dims, sp, org).unwrap(), scaled_tf(1.0, 0.0)),
        (
            Volume::new(vals.iter().map(|v| (v * 250.0) as u8).collect::<Vec<_>>(), dims, sp, org).unwrap(),
            scaled_tf(250.0, 0.0),
        ),
        // Two cells per axis: the far cells' corner pairs lie in the volume's last four bytes.
        (
            Volume::new(
                vec![
                    0u8, 200, 50, 255, 120, 10, 240, 90, 30, 180, 70, 140, 5, 250, 60, 220, 100, 15, 230, 40, 160, 80,
                    210, 130, 45, 190, 110,
                ],
                [3, 3, 3],
                [1.0; 3],
                [0.0; 3],
            )
            .unwrap(),
            scaled_tf(250.0, 0.0),
        ),
    ];
    for (vol, tf) in &typed {
        let cam = Camera::orbit(vol.bounds(), 25.0, 20.0, None, 45.0, 180, 180).unwrap();
        let n = same_image(&format!("{:?} voxels", vol.dtype()), vol, tf, &cam, &opts);
        assert_eq!(n > 0, vector_front_end(), "{:?} voxels: {n} rays through the vector path", vol.dtype());
        traced += n;
    }

    // Ray lists (chunks instead of tiles): rays from outside and from inside the box.
    let vol = smooth_volume(&mut rng, [24, 20, 22], [1.0, 0.7, 1.3]);
    let (o, d) = random_rays(&mut rng, &vol, 30_000);
    let ctrl = RenderControl::default();
    let scalar = integrate_rays(&vol, &tfs[0], &o, &d, &RenderOptions { simd: false, ..opts.clone() }, &ctrl).unwrap();
    let before = vector_rays_traced();
    let vector = integrate_rays(&vol, &tfs[0], &o, &d, &opts, &ctrl).unwrap();
    traced += vector_rays_traced() - before;
    for (i, (a, b)) in scalar.iter().zip(&vector).enumerate() {
        assert!(a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits()), "ray {i}: {a:?} against {b:?}");
    }

    // f32 working precision never takes the vector path (it integrates in f64).
    let before = vector_rays_traced();
    let cam = Camera::orbit(vol.bounds(), 10.0, 10.0, None, 45.0, 200, 200).unwrap();
    raysplit::render(&vol, &tfs[0], &cam, &RenderOptions { precision: Precision::F32, ..opts.clone() }, &ctrl).unwrap();
    assert_eq!(vector_rays_traced(), before, "an f32 render went through the f64 vector path");

    if vector_front_end() {
        assert!(traced > 100_000, "the vector path traced only {traced} rays: the comparison is vacuous");
    } else {
        eprintln!("no vector unit the lanes use here: both sides were the scalar path");
    }
}
