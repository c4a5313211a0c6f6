use super::*;
use crate::accel::{CellMask, EmptySpace, MacroGrid};
use crate::grid::Grid;
use crate::integrate::{cells, Ray};
use crate::TransferFunction;

/// A fixed pseudo-random sequence in [0, 1) from `seed` (the same recurrence as the other
/// modules' tests: reproducible, no dependency).
fn sequence(seed: f64) -> impl FnMut() -> f64 {
    let mut x = seed;
    move || {
        x = (x * 9301.0 + 0.49297).fract();
        x
    }
}

/// Each ray's pieces, cubic, length and range included, are those of the scalar `cells`
/// bit for bit and in the same order (the image test sees only what reaches a pixel; a
/// range off by its rounding margin would not show there).
#[test]
fn pieces_are_the_scalar_cells_bit_for_bit() {
    if paths().is_empty() {
        eprintln!("no vector unit the lanes use here: nothing to compare");
        return;
    }
    let dims = [23, 17, 19];
    let value = |i: usize| {
        let (x, y, z) = (i % dims[0], i / dims[0] % dims[1], i / (dims[0] * dims[1]));
        0.5 + 0.2 * (x as f64 * 0.7).sin() + 0.2 * (y as f64 * 0.45 + z as f64 * 0.3).cos()
    };
    let n = dims[0] * dims[1] * dims[2];
    let f32s: Vec<f32> = (0..n).map(|i| value(i) as f32).collect();
    let f64s: Vec<f64> = (0..n).map(value).collect();
    // Integers over their whole range, signs included (the pair gather's sign extension).
    let i16s: Vec<i16> = (0..n).map(|i| ((value(i) - 0.5) * 65000.0) as i16).collect();
    let u16s: Vec<u16> = (0..n).map(|i| (value(i) * 65535.0) as u16).collect();
    let u8s: Vec<u8> = (0..n).map(|i| (value(i) * 255.0) as u8).collect();
    let points = [0.3, 0.35, 0.5, 0.6, 0.62];
    let tf = |scale: f64, shift: f64| {
        let d = points.iter().map(|p| (p - shift) * scale).collect();
        TransferFunction::new(d, vec![0.0, 4.0, 4.0, 0.0, 3.0], vec![[0.5; 3]; 5]).unwrap()
    };
    // Sparse hot vertices in a dark volume: most walks leap, and pass non-empty cells just
    // outside the leaps' cubes (a cube one cell too large skips them).
    let sparse_dims = [61, 47, 53];
    let mut next = sequence(0.412_731);
    let seeds: Vec<[usize; 3]> = (0..sparse_dims.iter().product::<usize>())
        .filter(|_| next() > 0.9998)
        .map(|n| [n % sparse_dims[0], n / sparse_dims[0] % sparse_dims[1], n / (sparse_dims[0] * sparse_dims[1])])
        .collect();
    // Each seed a blob of 3³ hot vertices (its cells absorb wherever a ray crosses them).
    let mut sparse = vec![0u8; sparse_dims.iter().product()];
    for s in &seeds {
        for k in 0..3 {
            for j in 0..3 {
                for i in 0..3 {
                    let c = [s[0] + i, s[1] + j, s[2] + k];
                    if (0..3).all(|a| c[a] < sparse_dims[a]) {
                        sparse[c[0] + sparse_dims[0] * (c[1] + sparse_dims[1] * c[2])] = 200;
                    }
                }
            }
        }
    }
    let hot: Vec<[f64; 3]> = seeds.iter().map(|s| s.map(|c| c as f64 + 1.0)).collect();
    // Each path with its walk in lanes and ray by ray.
    for (path, lanes) in paths().into_iter().flat_map(|p| [(p, true), (p, false)]) {
        let leaps = LEAPS.load(Ordering::Relaxed);
        let sparse_pieces = compare_near(
            path,
            lanes,
            &Grid { data: &sparse[..], dims: sparse_dims, nan: false },
            &tf(255.0, 0.0),
            &hot,
        );
        let leaps = LEAPS.load(Ordering::Relaxed) - leaps;
        assert!(
            sparse_pieces > 1000 && leaps > 1500,
            "{path} (walk in lanes: {lanes}): {sparse_pieces} pieces, {leaps} leaps: too thin"
        );
        let total = compare(path, lanes, &Grid { data: &f32s[..], dims, nan: false }, &tf(1.0, 0.0))
            + compare(path, lanes, &Grid { data: &f64s[..], dims, nan: false }, &tf(1.0, 0.0))
            + compare(path, lanes, &Grid { data: &i16s[..], dims, nan: false }, &tf(65000.0, 0.5))
            + compare(path, lanes, &Grid { data: &u16s[..], dims, nan: false }, &tf(65535.0, 0.0))
            + compare(path, lanes, &Grid { data: &u8s[..], dims, nan: false }, &tf(255.0, 0.0));
        assert!(total > 20_000, "{path} (walk in lanes: {lanes}): only {total} pieces: the comparison is too thin");
    }
}

/// Pieces compared for one volume and TF on `path`, its walk in lanes or ray by ray; returns
/// how many.
fn compare<S: Voxel>(path: Path, in_lanes: bool, grid: &Grid<'_, S>, tf: &TransferFunction) -> usize {
    compare_near(path, in_lanes, grid, tf, &[])
}

/// [`compare`] with rays starting anywhere in the volume, or (where `near` lists points)
/// within 4 cells of those points.
fn compare_near<S: Voxel>(
    path: Path,
    in_lanes: bool,
    grid: &Grid<'_, S>,
    tf: &TransferFunction,
    near: &[[f64; 3]],
) -> usize {
    let dims = grid.dims;
    let table = tf.table::<f64>();
    let blocks = MacroGrid::build(grid).empty_blocks(&table);
    let mask = CellMask::build::<f64, S>(grid, &blocks, |lo, hi| table.empty_on(lo, hi));
    let es = EmptySpace { bdims: MacroGrid::build(grid).bdims, empty: &blocks, cells: Some(&mask) };
    let params = crate::RenderOptions::default().params::<f64>(1.0);
    let mut v = VectorSplit::new(&mask, voxels(grid.data).unwrap(), dims, [0.0; 3], [1.0; 3], &table, &params);
    v.path = path;
    v.walk_in_lanes = in_lanes;
    let mut rays = TileRays::default();
    let mut next = sequence(0.271_831_f64);
    for i in 0..3000 {
        let o: [f64; 3] = match near {
            [] => std::array::from_fn(|a| next() * (dims[a] - 1) as f64),
            _ => near[i % near.len()].map(|c| c + 8.0 * next() - 4.0),
        };
        let mut d: [f64; 3] = std::array::from_fn(|_| next() - 0.5);
        if i % 7 == 0 {
            d[i % 3] = 0.0; // in a plane of the grid
        }
        let Some(ray) = Ray::clip(o, d, [0.0; 3], dims) else { continue };
        rays.push((ray.o, ray.d, crate::traversal::recip(ray.d), ray.t_enter, ray.t_exit));
    }
    // Round after round until every walk has reached its exit.
    let strides = mask.strides();
    let mut lanes: Vec<Lane> = (0..rays.t0.len()).map(|i| Lane::start(&rays, i, dims, strides)).collect();
    let mut jobs: Vec<u32> = (0..rays.t0.len() as u32).collect();
    let (mut pieces, mut queue, mut rounds) = (Pieces::default(), Queue::new(), 0);
    while !jobs.is_empty() {
        let mut resumed = Vec::new();
        // Short rounds (these volumes' rays queue fewer cells than `ROUND`; those near sparse
        // points very few).
        let round = if near.is_empty() { 8 } else { 2 };
        v.front_end(&rays, &jobs, &mut lanes, &mut queue, &mut pieces, &mut resumed, round);
        jobs = resumed;
        rounds += 1;
    }
    assert!(rounds > 1, "one round only: resuming a walk went untested");
    let mut total = 0;
    for r in 0..rays.t0.len() {
        let ray = Ray {
            o: [rays.o[0][r], rays.o[1][r], rays.o[2][r]],
            d: [rays.d[0][r], rays.d[1][r], rays.d[2][r]],
            d_world: [0.0; 3],
            t_enter: rays.t0[r],
            t_exit: rays.t1[r],
        };
        let want: Vec<_> = cells(grid, Some(es), &ray, |lo, hi| table.empty_on(lo, hi))
            .map(|c| (c.cubic, c.len, c.lo, c.hi).map_bits())
            .collect();
        let got: Vec<_> = (0..pieces.n)
            .map(|j| pieces.get(j))
            .filter(|p| p.0 as usize == r)
            .map(|(_, cubic, len, lo, hi)| (cubic, len, lo, hi).map_bits())
            .collect();
        assert_eq!(got, want, "{path} (walk in lanes: {in_lanes}): {:?} voxels, ray {r}", S::DTYPE);
        total += want.len();
    }
    total
}

/// `walk_rays` clips each world ray as `grid_ray` and `Ray::clip` do, bit for bit (and
/// drops the same rays): rays from one eye and from many origins, inside and outside the
/// box, along axes and in planes (zero components of either sign), in the box's faces,
/// grazing and missing.
#[test]
fn world_rays_clip_as_the_scalar_path() {
    if paths().is_empty() {
        eprintln!("no vector unit the lanes use here: nothing to compare");
        return;
    }
    for path in paths() {
        world_rays_clip_on(path);
    }
}

fn world_rays_clip_on(path: Path) {
    let mut next = sequence(0.377_014_f64);
    let (mut hit, mut missed) = (0, 0);
    for (dims, origin, spacing) in
        [([23, 17, 19], [0.0; 3], [1.0; 3]), ([9, 40, 5], [-3.0, 0.5, 2.0], [0.7, 0.013, 1.9])]
    {
        let size: [f64; 3] = std::array::from_fn(|a| (dims[a] - 1) as f64 * spacing[a]);
        let eye: [f64; 3] = std::array::from_fn(|a| origin[a] - 0.8 * size[a]);
        let mut rays = Vec::new();
        for i in 0..3000 {
            let inside: [f64; 3] = std::array::from_fn(|a| origin[a] + next() * size[a]);
            let target: [f64; 3] = std::array::from_fn(|a| origin[a] + (1.4 * next() - 0.2) * size[a]);
            let o = match i % 4 {
                0 | 1 => eye,
                2 => inside,
                _ => std::array::from_fn(|a| origin[a] + (3.0 * next() - 1.0) * size[a]),
            };
            let mut d: [f64; 3] = std::array::from_fn(|a| target[a] - o[a]);
            if i % 7 == 0 {
                d[i % 3] = if i % 2 == 0 { 0.0 } else { -0.0 };
            }
            if i % 29 == 0 {
                d = [0.0; 3];
                d[i % 3] = if i % 2 == 0 { 2.5 } else { -0.3 };
            }
            let mut o = o;
            if i % 11 == 0 {
                // In a face plane, its world position computed as `Volume::bounds` does
                // (the grid coordinate then lies within rounding of the face: snapped).
                let a = (i / 11) % 3;
                o[a] = if i % 2 == 0 { origin[a] + (dims[a] - 1) as f64 * spacing[a] } else { origin[a] };
                d[a] = 0.0;
            }
            if d == [0.0; 3] {
                continue;
            }
            rays.push((o, d));
        }
        let mut tr = TileRays::default();
        for group in rays.chunks(GROUP) {
            tr.clear();
            // SAFETY: the processor runs `path` (`paths`).
            unsafe { arch::walk_rays(path, origin, spacing, dims, group, &mut tr) };
            let mut k = 0;
            for (i, &(o_w, d_w)) in group.iter().enumerate() {
                let (o, d, dw) = crate::render::grid_ray(origin, spacing, dims, o_w, d_w);
                let Some(ray) = Ray::clip(o, d, dw, dims) else {
                    missed += 1;
                    assert!(k == tr.slot.len() || tr.slot[k] != i, "ray {i} misses, yet was kept");
                    continue;
                };
                assert_eq!(tr.slot.get(k), Some(&i), "ray {i} meets the box, yet was dropped");
                let want = (ray.o, ray.d, crate::traversal::recip(ray.d), ray.t_enter, ray.t_exit);
                let v = |f: &[Vec<f64>; 3]| [f[0][k], f[1][k], f[2][k]];
                let got = (v(&tr.o), v(&tr.d), v(&tr.inv), tr.t0[k], tr.t1[k]);
                let bits = |r: WalkRay| {
                    (r.0.map(f64::to_bits), r.1.map(f64::to_bits), r.2.map(f64::to_bits), r.3.to_bits(), r.4.to_bits())
                };
                assert_eq!(bits(got), bits(want), "{path}: ray {i}: {o_w:?} {d_w:?}");
                k += 1;
                hit += 1;
            }
            assert_eq!(k, tr.slot.len());
        }
    }
    assert!(hit > 3000 && missed > 300, "{hit} rays kept, {missed} missed: too few of either");
}

/// `start_lanes` gives each ray the walk `Lane::start` gives it, bit for bit: random rays,
/// rays in grid planes and along axes (zero components of either sign), rays from outside
/// whose entry point lies on a plane, and rays whose first crossing rounding put at or
/// before their entry (`CellWalk::pass_entry` steps there; rare, so searched for).
#[test]
fn lanes_start_as_the_scalar_walk() {
    if paths().is_empty() {
        eprintln!("no vector unit the lanes use here: nothing to compare");
        return;
    }
    for path in paths() {
        lanes_start_on(path);
    }
}

fn lanes_start_on(path: Path) {
    let mut next = sequence(0.618_034_f64);
    // Whether `pass_entry` steps for this ray: the entry cell's first crossing lies before
    // the exit and at or before the entry.
    let steps_at_entry = |o: [f64; 3], d: [f64; 3], inv: [f64; 3], t0: f64, t1: f64, dims: [usize; 3]| {
        let first = (0..3)
            .filter(|&a| d[a] != 0.0)
            .map(|a| {
                let p = o[a] + t0 * d[a];
                let c = if d[a] < 0.0 { p.ceil() - 1.0 } else { p.floor() };
                let c = (c as i64).clamp(0, dims[a] as i64 - 2);
                ((c + i64::from(d[a] > 0.0)) as f64 - o[a]) * inv[a]
            })
            .fold(f64::INFINITY, f64::min);
        first < t1 && first <= t0
    };
    let (mut stepped, mut total) = (0, 0);
    for dims in [[23, 17, 19], [2, 9, 5], [40, 2, 2]] {
        let strides = [1, 7 * 128, 7 * 128 * 31];
        let mut rays = TileRays::default();
        let (mut found, mut tries) = (0, 0);
        for i in 0.. {
            let mut o: [f64; 3] = std::array::from_fn(|a| next() * (dims[a] - 1) as f64);
            let mut d: [f64; 3] = std::array::from_fn(|_| next() - 0.5);
            let search = i >= 2000;
            if search {
                // From outside through the face x = 0 near where y crosses a plane.
                let t = 0.5 + next();
                let j = 1 + (next() * (dims[1] - 2) as f64) as usize;
                d[0] = 0.3 + next();
                o = [-t * d[0], j as f64 - t * d[1], o[2]];
                tries += 1;
            } else {
                if i % 5 == 0 {
                    o[i % 3] = ((next() * (dims[i % 3] - 1) as f64) as usize) as f64;
                    // on a plane
                }
                if i % 11 == 0 {
                    o = o.map(f64::floor); // on a vertex
                }
                if i % 7 == 0 {
                    d[i % 3] = if i % 2 == 0 { 0.0 } else { -0.0 };
                }
                if i % 13 == 0 {
                    d = [0.0; 3];
                    d[i % 3] = if i % 2 == 0 { 1.0 } else { -1.0 };
                }
            }
            let Some(ray) = Ray::clip(o, d, [0.0; 3], dims) else { continue };
            let inv = crate::traversal::recip(ray.d);
            let at_entry = steps_at_entry(ray.o, ray.d, inv, ray.t_enter, ray.t_exit, dims);
            if search && !at_entry {
                if found >= 30 || tries > 400_000 {
                    break;
                }
                continue;
            }
            found += usize::from(search);
            stepped += usize::from(at_entry);
            rays.push((ray.o, ray.d, inv, ray.t_enter, ray.t_exit));
        }
        let mut got = Vec::new();
        // SAFETY: the processor runs `path` (`paths`).
        unsafe { arch::start_lanes(path, &rays, dims, strides, &mut got) };
        assert_eq!(got.len(), rays.t0.len());
        for (i, g) in got.iter().enumerate() {
            let want = Lane::start(&rays, i, dims, strides);
            let bits = |l: &Lane| {
                let f = |v: [f64; 3]| v.map(f64::to_bits);
                (
                    f(l.o),
                    f(l.inv),
                    l.cell,
                    l.step,
                    f(l.t_next),
                    l.t_cur.to_bits(),
                    l.t_exit.to_bits(),
                    l.lin,
                    l.dlin,
                    l.ray,
                )
            };
            assert_eq!(bits(g), bits(&want), "{path}: dims {dims:?}, ray {i}");
            total += 1;
        }
    }
    assert!(total > 5000 && stepped > 20, "{total} rays, {stepped} stepping at their entry: too few");
}

trait Bits {
    fn map_bits(self) -> ([u64; 4], u64, u64, u64);
}
impl Bits for ([f64; 4], f64, f64, f64) {
    fn map_bits(self) -> ([u64; 4], u64, u64, u64) {
        (self.0.map(f64::to_bits), self.1.to_bits(), self.2.to_bits(), self.3.to_bits())
    }
}
