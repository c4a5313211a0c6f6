//! The volume's box is closed (DESIGN §2): rays lying in a face, running along an edge,
//! passing through a corner, entering or starting on the boundary see the values there. Every
//! method and both image paths are checked against an independent integrator written here:
//! midpoint stepping in world coordinates, inside-ness decided in the world, trilinear values
//! from the vertices directly.
#![allow(clippy::unwrap_used)]

mod common;

use common::{independent, Rng};
use raysplit::{integrate_rays, Camera, Method, Projection, RenderControl, RenderOptions, TransferFunction, Volume};

/// A volume whose spacing and origin are arbitrary (so that a face's world position, divided
/// back, lands off the face by rounding in some axes), random values in [0, 1].
fn volume(rng: &mut Rng) -> Volume {
    let dims = [3 + rng.index(9), 3 + rng.index(9), 3 + rng.index(9)];
    let data: Vec<f64> = (0..dims.iter().product()).map(|_| rng.uniform(0.0, 1.0)).collect();
    let spacing = [rng.uniform(0.1, 2.0), rng.uniform(0.1, 2.0), rng.uniform(0.1, 2.0)];
    let origin = [rng.uniform(-5.0, 5.0), rng.uniform(-5.0, 5.0), rng.uniform(-5.0, 5.0)];
    Volume::new(data, dims, spacing, origin).unwrap()
}

fn tf() -> TransferFunction {
    TransferFunction::new(
        vec![0.0, 0.4, 1.0],
        vec![0.2, 1.5, 0.6],
        vec![[1.0, 0.2, 0.1], [0.3, 0.9, 0.2], [0.1, 0.3, 1.0]],
    )
    .unwrap()
}

/// Rays on the boundary of `vol`'s box, each named: in each face (along both other axes and a
/// diagonal of the face), along each edge, through each corner (into the box along its
/// diagonal, and merely touching it), entering through a face at an angle, and starting on a
/// face (inward, along it, outward).
fn boundary_rays(vol: &Volume) -> Vec<(String, [f64; 3], [f64; 3])> {
    let (lo, hi) = vol.bounds();
    let mid: [f64; 3] = std::array::from_fn(|a| 0.5 * (lo[a] + hi[a]));
    let size: [f64; 3] = std::array::from_fn(|a| hi[a] - lo[a]);
    let side = |a: usize, upper: bool| if upper { hi[a] } else { lo[a] };
    let mut rays = Vec::new();
    for a in 0..3 {
        for upper in [false, true] {
            let (b, c) = ((a + 1) % 3, (a + 2) % 3);
            for (along, name) in [(b, "b"), (c, "c")] {
                // From outside, through the face's middle along axis `along`.
                let mut o = mid;
                o[a] = side(a, upper);
                o[along] = lo[along] - 0.7 * size[along];
                let mut d = [0.0; 3];
                d[along] = 1.0;
                rays.push((format!("face {a}{} along {name}", if upper { '+' } else { '-' }), o, d));
            }
            // Diagonally across the face.
            let mut o = mid;
            o[a] = side(a, upper);
            o[b] = lo[b] - 0.5 * size[b];
            o[c] = lo[c] - 0.5 * size[c];
            let mut d = [0.0; 3];
            d[b] = size[b];
            d[c] = size[c];
            rays.push((format!("face {a}{} diagonal", if upper { '+' } else { '-' }), o, d));
            // Starting on the face: inward (not along the normal only), along it, outward.
            let mut o = mid;
            o[a] = side(a, upper);
            let inward = if upper { -1.0 } else { 1.0 };
            let mut d = [0.0; 3];
            d[a] = inward;
            d[b] = 0.3;
            rays.push((format!("start on face {a}{} inward", if upper { '+' } else { '-' }), o, d));
            let mut d = [0.0; 3];
            d[c] = -1.0;
            rays.push((format!("start on face {a}{} along", if upper { '+' } else { '-' }), o, d));
            let mut d = [0.0; 3];
            d[a] = -inward;
            rays.push((format!("start on face {a}{} outward", if upper { '+' } else { '-' }), o, d));
            // Entering through this face at an angle, from outside.
            let mut o = mid;
            o[a] = side(a, upper) - inward * 0.5 * size[a];
            let mut d = [0.0; 3];
            d[a] = inward;
            d[b] = 0.2;
            d[c] = -0.1;
            rays.push((format!("enter face {a}{}", if upper { '+' } else { '-' }), o, d));
        }
        // Along the four edges parallel to axis a.
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        for (ub, uc) in [(false, false), (false, true), (true, false), (true, true)] {
            let mut o = [0.0; 3];
            o[a] = lo[a] - 0.4 * size[a];
            o[b] = side(b, ub);
            o[c] = side(c, uc);
            let mut d = [0.0; 3];
            d[a] = 1.0;
            rays.push((format!("edge along {a} at ({ub}, {uc})"), o, d));
        }
    }
    for corner in 0..8usize {
        let p: [f64; 3] = std::array::from_fn(|a| side(a, (corner >> a) & 1 == 1));
        // Into the box along its diagonal from outside, through this corner.
        let d: [f64; 3] = std::array::from_fn(|a| if (corner >> a) & 1 == 1 { -size[a] } else { size[a] });
        let o: [f64; 3] = std::array::from_fn(|a| p[a] - 0.25 * d[a]);
        rays.push((format!("corner {corner} diagonal"), o, d));
        // Touching only the corner: along a face diagonal outside, through the corner point.
        let mut d2 = d;
        d2[0] = -d2[0];
        let o2: [f64; 3] = std::array::from_fn(|a| p[a] - 0.5 * d2[a]);
        rays.push((format!("corner {corner} touching"), o2, d2));
    }
    rays
}

fn check(name: &str, got: [f64; 4], want: [f64; 4], tol: f64) {
    for c in 0..4 {
        assert!((got[c] - want[c]).abs() <= tol, "{name}: channel {c}: {got:?}, independent {want:?}");
    }
}

#[test]
fn rays_on_the_boundary_see_the_values_there() {
    let mut rng = Rng(2026);
    let tf = tf();
    let ctrl = RenderControl::default();
    let mut opaque = 0;
    for case in 0..12 {
        let vol = volume(&mut rng);
        let rays = boundary_rays(&vol);
        let o: Vec<[f64; 3]> = rays.iter().map(|r| r.1).collect();
        let d: Vec<[f64; 3]> = rays.iter().map(|r| r.2).collect();
        let h = 2e-4 * vol.min_spacing();
        let want: Vec<[f64; 4]> = rays.iter().map(|r| independent(&vol, &tf, r.1, r.2, h)).collect();
        for (method, tol) in
            [(Method::Reference, 1e-6), (Method::Split, 1e-3), (Method::Stepping, 2e-3), (Method::Preintegrated, 2e-3)]
        {
            let opts = RenderOptions { method, step: 0.05, ..RenderOptions::default() };
            let got = integrate_rays(&vol, &tf, &o, &d, &opts, &ctrl).unwrap();
            for ((r, g), w) in rays.iter().zip(&got).zip(&want) {
                check(&format!("case {case} {:?} {}: {:?}", method, r.0, vol), *g, *w, tol);
            }
        }
        opaque += want.iter().filter(|w| w[3] > 0.5).count();
        // Rays that only touch the box at one point (or leave it at once) add nothing (up to the
        // rounding of the independent clipping).
        for (r, w) in rays.iter().zip(&want) {
            if r.0.contains("touching") || r.0.contains("outward") {
                assert!(w.iter().all(|&x| x < 1e-12), "{}: {w:?}", r.0);
            }
        }
    }
    assert!(opaque > 500, "{opaque} rays with opacity > 0.5: the scenes test too little");
}

#[test]
fn orthographic_views_with_pixel_centres_on_the_faces() {
    // An axis-aligned orthographic view framed so that the first and last rows and columns of
    // pixel centres lie exactly in the box's faces: those rays run in the faces (or along the
    // edges, at the image's corners). Both image paths (the vector path where the processor has
    // it, and the scalar path) must see them.
    let mut rng = Rng(77);
    let tf = tf();
    let ctrl = RenderControl::default();
    for case in 0..8 {
        let vol = volume(&mut rng);
        let (lo, hi) = vol.bounds();
        let (w, h) = (9 + rng.index(8), 9 + rng.index(8));
        let (a, b, c) = [(0, 1, 2), (1, 2, 0), (2, 0, 1)][case % 3];
        // Looking along −a, image x along b, image y along c.
        let mut target: [f64; 3] = std::array::from_fn(|k| 0.5 * (lo[k] + hi[k]));
        let mut eye = target;
        eye[a] = hi[a] + 3.0;
        target[a] = lo[a];
        let mut up = [0.0; 3];
        up[c] = 1.0;
        // Pixel centres span (n − 1)/n of the view: put the outer ones on the faces.
        let view_h = (hi[c] - lo[c]) * h as f64 / (h - 1) as f64;
        let aspect_w = (hi[b] - lo[b]) * w as f64 / (w - 1) as f64;
        // Image width follows from the aspect ratio; choose the pixel counts to match it.
        let w = ((aspect_w / view_h) * h as f64).round().max(3.0) as usize;
        let cam = Camera::new(eye, target, up, Projection::Orthographic { height: view_h }, w, h).unwrap();
        for simd in [true, false] {
            let opts = RenderOptions { simd, ..RenderOptions::default() };
            let img = raysplit::render(&vol, &tf, &cam, &opts, &ctrl).unwrap();
            for y in [0, h - 1] {
                for x in 0..w {
                    let (o, d) = cam.ray(x, y);
                    let want = independent(&vol, &tf, o, d, 2e-4 * vol.min_spacing());
                    let got = img.pixel(x, y).map(f64::from);
                    // Columns on the faces only where the aspect ratio put them there.
                    if want[3] > 0.0 {
                        check(&format!("case {case} simd {simd} pixel ({x}, {y})"), got, want, 1.5e-3);
                    }
                }
            }
            // The top and bottom rows lie in faces: they see the volume (σ > 0 everywhere).
            for y in [0, h - 1] {
                assert!(img.pixel(w / 2, y)[3] > 0.05, "case {case} simd {simd}: row {y} is transparent");
            }
        }
    }
}
