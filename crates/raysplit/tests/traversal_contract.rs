//! Property tests of the cell walk's contract (like Open VKL's interval iterator tests):
//! first segment at box entry, exact continuity, last at box exit, every sampled value of a
//! segment within its cell's corner range — over random, axis-parallel, diagonal,
//! corner-through and grazing rays, in f32 and f64.
#![allow(clippy::unwrap_used)]

use proptest::prelude::*;
use raysplit::integrate::cell_cubic;
use raysplit::poly::eval3;
use raysplit::traversal::{box_interval, CellWalk};
use raysplit::volume::Grid;
use raysplit::Real;

fn coord() -> impl Strategy<Value = f64> {
    prop_oneof![
        -3.0..10.0f64,
        (-3i32..10).prop_map(f64::from), // on grid planes: edges and corners
    ]
}

fn dir_component() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), Just(-0.0), Just(1.0), Just(-1.0), -2.0..2.0f64, (-3i32..4).prop_map(f64::from),]
}

fn check<T: Real>(o: [f64; 3], d: [f64; 3], dims: [usize; 3], data: &[f32]) -> Result<(), TestCaseError> {
    let o = o.map(T::c);
    let d = d.map(|x| if x == 0.0 { T::zero() } else { T::c(x) });
    let Some((t0, t1)) = box_interval(o, d, dims) else {
        // A miss: check no point of the ray (sampled) lies strictly inside the box.
        for i in 0..200 {
            let t = T::c(f64::from(i) * 0.1);
            let inside = (0..3).all(|a| {
                let x = o[a] + t * d[a];
                x > T::zero() && x < T::c((dims[a] - 1) as f64)
            });
            prop_assert!(!inside, "missed ray passes the inside at t = {t:?}");
        }
        return Ok(());
    };
    let segs: Vec<_> = CellWalk::new(o, d, dims, t0, t1).collect();
    prop_assert!(!segs.is_empty());
    prop_assert_eq!(segs[0].t0, t0);
    prop_assert_eq!(segs[segs.len() - 1].t1, t1);
    let grid = Grid { data, dims, nan: false };
    let eps = T::c(if T::EPS.to_f64() > 1e-10 { 1e-4 } else { 1e-10 });
    for (i, s) in segs.iter().enumerate() {
        prop_assert!(s.t1 >= s.t0);
        // Only the last segment may be empty (a ray that merely touches the box).
        prop_assert!(s.t1 > s.t0 || i + 1 == segs.len(), "segment {i} of {} has zero length", segs.len());
        if i > 0 {
            prop_assert_eq!(s.t0, segs[i - 1].t1, "gap between segments {} and {}", i - 1, i);
        }
        for a in 0..3 {
            prop_assert!(s.cell[a] + 1 < dims[a]);
        }
        let corners: [T; 8] = grid.corners(s.cell);
        let lo = corners.iter().copied().fold(T::infinity(), T::min);
        let hi = corners.iter().copied().fold(T::neg_infinity(), T::max);
        let local: [T; 3] =
            std::array::from_fn(|a| (o[a] + s.t0 * d[a] - T::c(s.cell[a] as f64)).max(T::zero()).min(T::one()));
        let cubic = cell_cubic(&corners, local, d);
        let len = s.t1 - s.t0;
        for k in 0..=8 {
            let u = len * T::c(f64::from(k) / 8.0);
            // The sampled point lies in the cell (up to rounding) ...
            for a in 0..3 {
                let x = o[a] + (s.t0 + u) * d[a] - T::c(s.cell[a] as f64);
                prop_assert!(
                    x >= -eps * T::c(10.0) && x <= T::one() + eps * T::c(10.0),
                    "segment {i} leaves its cell on axis {a}: {x:?}"
                );
            }
            // ... and its value within the corner range.
            let v = eval3(&cubic, u);
            prop_assert!(v >= lo - eps && v <= hi + eps, "segment {i}: value {v:?} outside [{lo:?}, {hi:?}]");
        }
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]
    #[test]
    fn contract_holds(
        o in [coord(), coord(), coord()],
        d in [dir_component(), dir_component(), dir_component()],
        dims in [2usize..8, 2usize..8, 2usize..8],
        seed in 0u64..1000,
    ) {
        prop_assume!(d.iter().any(|x| *x != 0.0));
        let n = dims[0] * dims[1] * dims[2];
        let data: Vec<f32> = (0..n as u64).map(|i| (((i + seed) * 2654435761) % 1000) as f32 / 1000.0).collect();
        check::<f64>(o, d, dims, &data)?;
        check::<f32>(o, d, dims, &data)?;
    }
}

#[test]
fn corner_through_diagonal_visits_diagonal_cells_only() {
    let dims = [6, 6, 6];
    let (t0, t1) = box_interval([-2.0f64; 3], [1.0; 3], dims).unwrap();
    let cells: Vec<_> = CellWalk::new([-2.0f64; 3], [1.0; 3], dims, t0, t1).map(|s| s.cell).collect();
    assert_eq!(cells, (0..5).map(|i| [i, i, i]).collect::<Vec<_>>());
}

/// Skipping the cells within `h` of the `i`-th segment's (`skip_around`) leaves the walk
/// exactly where walking on would reach the first cell outside that cube: the same segments
/// after it, bit for bit; and stepping while a predicate of the running index holds
/// (`step_while`) yields the walk's own segments from the first cell that fails it.
fn check_skips(o: [f64; 3], d: [f64; 3], dims: [usize; 3], i: usize, h: usize) -> Result<(), TestCaseError> {
    let Some((t0, t1)) = box_interval(o, d, dims) else { return Ok(()) };
    let all: Vec<_> = CellWalk::new(o, d, dims, t0, t1).collect();
    let i = i % all.len();
    let c = all[i].cell;
    let inside = |cell: [usize; 3]| (0..3).all(|a| cell[a].abs_diff(c[a]) <= h);
    let m = (i..all.len()).find(|&k| !inside(all[k].cell));
    let mut w = CellWalk::new(o, d, dims, t0, t1);
    for _ in 0..i {
        w.next();
    }
    prop_assert_eq!(w.cell(), c);
    let went_on = w.skip_around(h);
    match m {
        Some(m) if went_on => {
            let rest: Vec<_> = w.collect();
            prop_assert_eq!(&rest[..], &all[m..], "after skipping {} cells around segment {}", h, i);
        }
        // The ray ends in the cube, but for a zero-length last segment at the exit.
        Some(m) => prop_assert!(m + 1 == all.len() && all[m].t1 == all[m].t0, "stopped with segments left"),
        None => prop_assert!(!went_on, "went on past the exit"),
    }
    // step_while over the running index (x-fastest strides of the cell grid).
    let strides = [1, dims[0] - 1, (dims[0] - 1) * (dims[1] - 1)];
    let lin = |cell: [usize; 3]| (0..3).map(|a| cell[a] * strides[a]).sum::<usize>();
    let skip = |pos: usize| !pos.is_multiple_of(h + 2);
    let first = all.iter().position(|s| !skip(lin(s.cell)));
    let mut w = CellWalk::new(o, d, dims, t0, t1).with_strides(strides);
    w.step_while(skip);
    match first {
        Some(f) => {
            prop_assert!(!w.is_done());
            prop_assert_eq!(w.lin(), lin(all[f].cell));
            let rest: Vec<_> = w.collect();
            prop_assert_eq!(&rest[..], &all[f..]);
        }
        None => prop_assert!(w.is_done()),
    }
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(3000))]
    #[test]
    fn skipping_matches_walking(
        o in [coord(), coord(), coord()],
        d in [dir_component(), dir_component(), dir_component()],
        dims in [2usize..14, 2usize..14, 2usize..14],
        i in 0usize..40,
        h in 0usize..6,
    ) {
        prop_assume!(d.iter().any(|x| *x != 0.0));
        let d = d.map(|x| if x == 0.0 { 0.0 } else { x });
        check_skips(o, d, dims, i, h)?;
    }
}
