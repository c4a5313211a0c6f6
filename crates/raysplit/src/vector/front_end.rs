//! The front end in lanes, written once over [`Lanes`]: rays clipped and walks started eight
//! at a time, the walk over the cell mask, and the queued cells' cubics and range tests.
//! Each function is `#[inline(always)]`; the entry points in `x86/mod.rs` instantiate it
//! for an instruction set inside a function that enables the set's features.

use super::lanes::{op, Lanes};
use super::{Lane, Pieces, Queue, TileRays, VectorSplit, Voxels, QUEUE};
use crate::accel::{EmptySpace, SkippingWalk};

/// `fmin(a, b)` of real.rs (`b < a ? b : a`) is `vminpd(b, a)`.
#[inline(always)]
unsafe fn fmin<S: Lanes>(a: S::F, b: S::F) -> S::F {
    S::min(b, a)
}

/// `fmax(a, b)` of real.rs is `vmaxpd(b, a)`.
#[inline(always)]
unsafe fn fmax<S: Lanes>(a: S::F, b: S::F) -> S::F {
    S::max(b, a)
}

/// Walks every ray of `rays` eight at a time; see the module's documentation.
///
/// # Safety
/// The processor must have `S`'s features. Memory: every gather index is clamped into its
/// slice (mask words, voxels, rays), and queue stores stay within its `QUEUE + 16`.
#[inline(always)]
pub(super) unsafe fn front_end<S: Lanes>(
    v: &VectorSplit<'_>,
    rays: &TileRays,
    jobs: &[u32],
    saved: &mut [Lane],
    q: &mut Queue,
    pieces: &mut Pieces,
    resumed: &mut Vec<u32>,
    round: i64,
) {
    let n = jobs.len();
    let round = S::splat_i(round);
    let bits = v.mask.bits.as_ptr().cast::<i64>();
    let max_pos = S::splat_i((v.mask.bits.len() * 64 - 1) as i64);
    let zero_i = S::splat_i(0);
    let one_i = S::splat_i(1);
    let two_i = S::splat_i(2);
    let leap_i = S::splat_i(crate::accel::LEAP as i64);
    let c63 = S::splat_i(63);
    let zd = S::splat(0.0);
    let (mut o, mut inv, mut t_next) = ([zd; 3], [zd; 3], [zd; 3]);
    // A cell index past the box on axis a is -1 or `last_cell[a] + 1`: as unsigned, both are
    // above `last_cell[a]`.
    let last_cell = [0, 1, 2].map(|a| v.dims[a] as i64 - 2);
    let last_cell = [S::splat_i(last_cell[0]), S::splat_i(last_cell[1]), S::splat_i(last_cell[2])];
    let (mut step, mut dlin, mut cell) = ([zero_i; 3], [zero_i; 3], [zero_i; 3]);
    let (mut t_cur, mut t_exit) = (zd, zd);
    let (mut lin, mut ray, mut queued) = (zero_i, zero_i, zero_i);
    // Lane `l` takes `w` (one masked broadcast per field: the other lanes stay in registers).
    macro_rules! load_lane {
        ($l:expr, $w:expr) => {{
            let (k, w): (u8, &Lane) = (1 << $l, $w);
            for a in 0..3 {
                o[a] = S::select(o[a], k, S::splat(w.o[a]));
                inv[a] = S::select(inv[a], k, S::splat(w.inv[a]));
                t_next[a] = S::select(t_next[a], k, S::splat(w.t_next[a]));
                step[a] = S::select_i(step[a], k, S::splat_i(w.step[a]));
                dlin[a] = S::select_i(dlin[a], k, S::splat_i(w.dlin[a]));
                cell[a] = S::select_i(cell[a], k, S::splat_i(w.cell[a]));
            }
            t_cur = S::select(t_cur, k, S::splat(w.t_cur));
            t_exit = S::select(t_exit, k, S::splat(w.t_exit));
            lin = S::select_i(lin, k, S::splat_i(w.lin));
            ray = S::select_i(ray, k, S::splat_i(w.ray));
            queued = S::select_i(queued, k, zero_i);
        }};
    }
    // Lane `l`'s walk, out of the registers.
    macro_rules! lane_of {
        ($l:expr) => {{
            let l = $l;
            let mut f = [[0f64; 8]; 11];
            let mut i = [[0i64; 8]; 11];
            for a in 0..3 {
                S::store(f[a].as_mut_ptr(), o[a]);
                S::store(f[3 + a].as_mut_ptr(), inv[a]);
                S::store(f[6 + a].as_mut_ptr(), t_next[a]);
                S::store_i(i[a].as_mut_ptr(), cell[a]);
                S::store_i(i[3 + a].as_mut_ptr(), step[a]);
                S::store_i(i[6 + a].as_mut_ptr(), dlin[a]);
            }
            S::store(f[9].as_mut_ptr(), t_cur);
            S::store(f[10].as_mut_ptr(), t_exit);
            S::store_i(i[9].as_mut_ptr(), lin);
            S::store_i(i[10].as_mut_ptr(), ray);
            let three = |x: &[[f64; 8]; 11], j: usize| [x[j][l], x[j + 1][l], x[j + 2][l]];
            let three_i = |x: &[[i64; 8]; 11], j: usize| [x[j][l], x[j + 1][l], x[j + 2][l]];
            Lane {
                o: three(&f, 0),
                inv: three(&f, 3),
                cell: three_i(&i, 0),
                step: three_i(&i, 3),
                t_next: three(&f, 6),
                t_cur: f[9][l],
                t_exit: f[10][l],
                lin: i[9][l],
                dlin: three_i(&i, 6),
                ray: i[10][l],
            }
        }};
    }
    let mut active: u8 = 0;
    let mut leaps = 0u64;
    let mut next = 0usize;
    q.n = 0;
    while active != 0xff && next < n {
        let l = (!active).trailing_zeros() as usize;
        load_lane!(l, &saved[jobs[next] as usize]);
        active |= 1 << l;
        next += 1;
    }
    while active != 0 {
        // The walk's loop holds no call, so its state stays in registers (with `test_cells`
        // called inside it, the walk stored a third of its registers to the stack every
        // step); a full queue is tested between stretches of steps.
        while active != 0 && q.n < QUEUE {
            // As `CellWalk::next`: the next crossing; at or past the exit the last segment.
            // (The step's masks stay as the set holds them: `K`.)
            let active_k = S::k_of(active);
            let tn = fmin::<S>(fmin::<S>(t_next[0], t_next[1]), t_next[2]);
            let last = S::k_and(S::cmp_k::<{ op::GE }>(tn, t_exit), active_k);
            let moving = S::k_andnot(active_k, last);
            let mut hit = [moving; 3];
            let mut moved = cell;
            let mut leave = S::k_of(0);
            for a in 0..3 {
                hit[a] = S::k_and(S::cmp_k::<{ op::EQ }>(t_next[a], tn), moving);
                moved[a] = S::select_ik(cell[a], hit[a], S::add_i(cell[a], step[a]));
                leave = S::k_or(leave, S::k_and(hit[a], S::gt_uk(moved[a], last_cell[a])));
            }
            let ends = S::k_or(last, leave);
            // `last_segment`: the segment ends at max(t_exit, t_cur).
            let t1 = S::select_k(tn, ends, fmax::<S>(t_exit, t_cur));
            // The mask bits of each lane's cell (clear: not empty; the next bit, set: far from
            // any non-empty cell).
            let pos = S::min_i(S::max_i(lin, zero_i), max_pos);
            let word = S::gather_masked_ik(active_k, bits, S::shr_i(pos, 6));
            let cell_bits = S::shrv_i(word, S::and_i(pos, c63));
            let filled = S::testn_k(cell_bits, one_i);
            // Lanes far from any non-empty cell leap (below) instead of stepping.
            let leap = S::k_bits(S::k_andnot(moving, S::k_or(S::testn_k(cell_bits, two_i), ends)));
            // `cells` drops zero-length pieces.
            let long = S::cmp_k::<{ op::GT }>(S::sub(t1, t_cur), zd);
            let take_k = S::k_and(S::k_and(active_k, filled), long);
            let take = S::k_bits(take_k);
            if take != 0 {
                let k = q.n;
                // The taken lanes' indices, compressed once; each field is then permuted by
                // them (one instruction each, where a compress is two).
                let idx = S::compress(take);
                S::store_picked_i(q.ray.as_mut_ptr().add(k), idx, ray);
                for a in 0..3 {
                    S::store_picked_i(q.cell[a].as_mut_ptr().add(k), idx, cell[a]);
                }
                S::store_picked(q.t0.as_mut_ptr().add(k), idx, t_cur);
                S::store_picked(q.t1.as_mut_ptr().add(k), idx, t1);
                q.n = k + take.count_ones() as usize;
                queued = S::select_ik(queued, take_k, S::add_i(queued, one_i));
            }
            // Lanes whose ray has had its round (and goes on) stop after this step.
            let full_k = S::k_andnot(S::k_and(S::eq_k(queued, round), active_k), ends);
            // `CellWalk::cross`: every axis whose crossing is the next moves.
            let stepping = S::k_andnot(S::k_of(0xff), S::k_of(leap));
            for a in 0..3 {
                let hit = S::k_and(hit[a], stepping);
                lin = S::select_ik(lin, hit, S::add_i(lin, dlin[a]));
                // The next plane is `cell + 1` moving up (step 1), `cell` moving down.
                let plane = S::to_f(S::add_i(moved[a], S::max_i(step[a], zero_i)));
                let t = S::mul(S::sub(plane, o[a]), inv[a]);
                t_next[a] = S::select_k(t_next[a], hit, t);
                cell[a] = S::select_ik(cell[a], hit, moved[a]);
            }
            t_cur = S::select_k(t_cur, S::k_and(moving, stepping), tn);
            let mut left: u8 = 0;
            if leap != 0 {
                leaps += u64::from(leap.count_ones());
                // `CellWalk::skip_around(LEAP)`: out of the cube of cells within LEAP of this
                // one at the nearest of its far faces, each axis advanced past the crossings
                // up to there (the state walking through leaves: the same crossing times).
                let mut t_bx = S::splat(f64::INFINITY);
                for a in 0..3 {
                    let up = S::gt_i(step[a], zero_i);
                    let down = S::gt_i(zero_i, step[a]);
                    let far = S::select_i(
                        S::select_i(cell[a], up, S::add_i(cell[a], leap_i)),
                        down,
                        S::sub_i(cell[a], leap_i),
                    );
                    let far = S::min_i(S::max_i(far, zero_i), last_cell[a]);
                    let plane = S::to_f(S::add_i(far, S::max_i(step[a], zero_i)));
                    let t = S::mul(S::sub(plane, o[a]), inv[a]);
                    t_bx = S::select(t_bx, up | down, S::min(t_bx, t));
                }
                let mut go = leap & !S::cmp::<{ op::GE }>(t_bx, t_exit);
                left = leap & !go;
                for a in 0..3 {
                    // The crossings the scalar walk passes one by one (each at or before
                    // t_bx), counted by a binary search: the crossing times t_j of cells
                    // cell + j·step rise strictly with j, and t_bx lies at or before the
                    // cube's far face on this axis, so there are at most LEAP + 1 of them.
                    let moving = S::k_andnot(S::k_of(go), S::eq_k(step[a], zero_i));
                    let up = S::gt_k(step[a], zero_i);
                    let off = S::max_i(step[a], zero_i);
                    // t_j: `t_next` for j = 0, else the plane leaving cell + j·step.
                    macro_rules! passed {
                        ($j:expr) => {{
                            let j = $j;
                            let js = S::select_ik(S::sub_i(zero_i, j), up, j);
                            let plane = S::to_f(S::add_i(S::add_i(cell[a], js), off));
                            let t = S::mul(S::sub(plane, o[a]), inv[a]);
                            let t = S::select_k(t, S::eq_k(j, zero_i), t_next[a]);
                            S::k_and(moving, S::cmp_k::<{ op::LE }>(t, t_bx))
                        }};
                    }
                    const _: () = assert!(crate::accel::LEAP < 8); // LEAP + 1 ≤ 8 crossings
                    let mut k = zero_i;
                    for half in [4, 2, 1] {
                        let h = S::splat_i(half);
                        k = S::select_ik(k, passed!(S::add_i(k, S::sub_i(h, one_i))), S::add_i(k, h));
                    }
                    k = S::select_ik(k, passed!(k), S::add_i(k, one_i));
                    let ks = S::select_ik(S::sub_i(zero_i, k), up, k);
                    let c = S::add_i(cell[a], ks);
                    // The walk stops where a crossing would leave the box (the cells it
                    // passes are monotone: the last is outside if any is).
                    let out = go & S::k_bits(S::gt_uk(c, last_cell[a]));
                    go &= !out;
                    left |= out;
                    let ok = S::k_andnot(S::k_of(go), S::eq_k(k, zero_i));
                    cell[a] = S::select_ik(cell[a], ok, c);
                    lin = S::select_ik(lin, ok, S::add_i(lin, S::mul_i(k, dlin[a])));
                    let plane = S::to_f(S::add_i(c, off));
                    t_next[a] = S::select_k(t_next[a], ok, S::mul(S::sub(plane, o[a]), inv[a]));
                }
                t_cur = S::select(t_cur, go, S::max(t_cur, t_bx));
            }
            let full = S::k_bits(full_k);
            let stop = S::k_bits(S::k_or(ends, full_k)) | left;
            if stop != 0 {
                active &= !stop;
                // Stopped rays keep their walk for the next round.
                let mut f = full;
                while f != 0 {
                    let l = f.trailing_zeros() as usize;
                    f &= f - 1;
                    let w = lane_of!(l);
                    saved[w.ray as usize] = w;
                    resumed.push(w.ray as u32);
                }
                // Freed lanes take the next rays.
                let mut free = stop;
                while free != 0 && next < n {
                    let l = free.trailing_zeros() as usize;
                    free &= free - 1;
                    load_lane!(l, &saved[jobs[next] as usize]);
                    active |= 1 << l;
                    next += 1;
                }
            }
        }
        if q.n >= QUEUE {
            test_cells::<S>(v, rays, q, pieces);
        }
    }
    super::LEAPS.fetch_add(leaps, std::sync::atomic::Ordering::Relaxed);
    if q.n > 0 {
        test_cells::<S>(v, rays, q, pieces);
    }
}

/// [`front_end`] with each ray walked on its own by the scalar path's walk (`SkippingWalk`
/// over the cell mask): the same cells queued for each ray, in its order, and
/// the same rounds; the queued cells are tested in lanes. Taken on AVX2 (a lane walk's values
/// are register pairs there) and on AVX-512 where much of the volume leaps or the mask is
/// large (`vector::walk_in_lanes`).
///
/// # Safety
/// The processor must have `S`'s features.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(super) unsafe fn front_end_rays<S: Lanes>(
    v: &VectorSplit<'_>,
    rays: &TileRays,
    jobs: &[u32],
    saved: &mut [Lane],
    q: &mut Queue,
    pieces: &mut Pieces,
    resumed: &mut Vec<u32>,
    round: i64,
) {
    // The cell mask alone: with it `SkippingWalk` never looks at the blocks.
    let es = EmptySpace { bdims: [0; 3], empty: &[], cells: Some(v.mask) };
    let mut leaps = 0u64;
    q.n = 0;
    for &job in jobs {
        let l = &saved[job as usize];
        let ray = l.ray;
        let mut cells = SkippingWalk::new(l.walk(v.dims), Some(es));
        let mut queued = 0;
        while let Some(seg) = cells.next() {
            // `cells` drops zero-length pieces.
            if seg.t1 - seg.t0 > 0.0 {
                let k = q.n;
                q.ray[k] = ray;
                for a in 0..3 {
                    q.cell[a][k] = seg.cell[a] as i64;
                }
                q.t0[k] = seg.t0;
                q.t1[k] = seg.t1;
                q.n = k + 1;
                queued += 1;
                if q.n >= QUEUE {
                    test_cells::<S>(v, rays, q, pieces);
                }
            }
            if queued == round && !cells.walk().is_done() {
                // Its round is over: the walk waits for the next.
                saved[job as usize] = Lane::of(cells.walk(), ray);
                resumed.push(ray as u32);
                break;
            }
        }
        leaps += u64::from(cells.leaps());
    }
    super::LEAPS.fetch_add(leaps, std::sync::atomic::Ordering::Relaxed);
    if q.n > 0 {
        test_cells::<S>(v, rays, q, pieces);
    }
}

/// Each world ray of `rays` as the scalar path takes it, eight at a time: `grid_ray`, then
/// `Ray::clip` (render.rs, `trace`), the same operations in the same order (the slab
/// tests' `max`/`min` as `f64::max`/`min` take them, the clamp as `f64::clamp`), and the
/// reciprocal direction once for both box intervals and the walk. The rays that meet the
/// box are appended to `tr`, their index in `rays` to its `slot`.
///
/// # Safety
/// The processor must have `S`'s features.
#[inline(always)]
pub(super) unsafe fn walk_rays<S: Lanes>(
    origin: [f64; 3],
    spacing: [f64; 3],
    dims: [usize; 3],
    rays: &[([f64; 3], [f64; 3])],
    tr: &mut TileRays,
) {
    let zero = S::splat(0.0);
    let one = S::splat(1.0);
    let hi = [S::splat((dims[0] - 1) as f64), S::splat((dims[1] - 1) as f64), S::splat((dims[2] - 1) as f64)];
    for (chunk, first) in rays.chunks(8).zip((0..).step_by(8)) {
        let valid: u8 = if chunk.len() == 8 { 0xff } else { (1u8 << chunk.len()) - 1 };
        let mut w = [[0f64; 8]; 6];
        for (l, (o, d)) in chunk.iter().enumerate() {
            for a in 0..3 {
                w[a][l] = o[a];
                w[3 + a][l] = d[a];
            }
        }
        // `to_grid`: (o_w − origin) / spacing put on a face within rounding (`face_snap`),
        // d_w · (1/|d_w|) / spacing.
        let mut o = [zero; 3];
        for a in 0..3 {
            let (x, org, s) = (S::load(w[a].as_ptr()), S::splat(origin[a]), S::splat(spacing[a]));
            let g = S::div(S::sub(x, org), s);
            let size = S::add(S::div(S::add(S::abs(x), S::abs(org)), s), hi[a]);
            let tol = S::mul(S::splat(16.0 * f64::EPSILON), size);
            let on_hi = S::cmp::<{ op::LE }>(S::abs(S::sub(g, hi[a])), tol);
            let on_lo = !on_hi & S::cmp::<{ op::LE }>(S::abs(g), tol);
            o[a] = S::select(S::select(g, on_hi, hi[a]), on_lo, zero);
        }
        let dw = [S::load(w[3].as_ptr()), S::load(w[4].as_ptr()), S::load(w[5].as_ptr())];
        let dot = S::add(S::add(S::mul(dw[0], dw[0]), S::mul(dw[1], dw[1])), S::mul(dw[2], dw[2]));
        let inv_len = S::div(one, S::sqrt(dot));
        let mut d = [zero; 3];
        let mut inv = [zero; 3];
        for a in 0..3 {
            d[a] = S::div(S::mul(dw[a], inv_len), S::splat(spacing[a]));
            // `traversal::recip`: 0 where d is ±0; the box intervals divide by the same.
            inv[a] = S::keep(!S::cmp::<{ op::EQ }>(d[a], zero), S::div(one, d[a]));
        }
        let (meet, t_enter, _) = slab::<S>(&o, &d, &inv, &hi);
        let moved = meet & S::cmp::<{ op::GT }>(t_enter, zero);
        for a in 0..3 {
            // (o + t·d).clamp(0, dims − 1)
            let x = S::add(o[a], S::mul(t_enter, d[a]));
            let x = S::select(x, S::cmp::<{ op::LT }>(x, zero), zero);
            let x = S::select(x, S::cmp::<{ op::GT }>(x, hi[a]), hi[a]);
            o[a] = S::select(o[a], moved, x);
        }
        // `Ray::clip`: −0 components as +0, then the box interval again.
        for a in 0..3 {
            d[a] = S::keep(!S::cmp::<{ op::EQ }>(d[a], zero), d[a]);
        }
        let (meet, t0, t1) = slab::<S>(&o, &d, &inv, &hi);
        let keep = meet & valid;
        if keep == 0 {
            continue;
        }
        let mut f = [[0f64; 8]; 11];
        for a in 0..3 {
            S::store(f[a].as_mut_ptr(), o[a]);
            S::store(f[3 + a].as_mut_ptr(), d[a]);
            S::store(f[6 + a].as_mut_ptr(), inv[a]);
        }
        S::store(f[9].as_mut_ptr(), t0);
        S::store(f[10].as_mut_ptr(), t1);
        let mut m = keep;
        while m != 0 {
            let l = m.trailing_zeros() as usize;
            m &= m - 1;
            let v = |j: usize| [f[j][l], f[j + 1][l], f[j + 2][l]];
            tr.push((v(0), v(3), v(6), f[9][l], f[10][l]));
            tr.slot.push(first + l);
        }
    }
}

/// `box_interval` per lane (its reciprocals given): the lanes that meet the box, and the
/// interval.
#[inline(always)]
unsafe fn slab<S: Lanes>(o: &[S::F; 3], d: &[S::F; 3], inv: &[S::F; 3], hi: &[S::F; 3]) -> (u8, S::F, S::F) {
    let zero = S::splat(0.0);
    let inf = S::splat(f64::INFINITY);
    let (mut t0, mut t1) = (zero, inf);
    let mut meet: u8 = 0xff;
    for a in 0..3 {
        let still = S::cmp::<{ op::EQ }>(d[a], zero);
        meet &= !(still & (S::cmp::<{ op::LT }>(o[a], zero) | S::cmp::<{ op::GT }>(o[a], hi[a])));
        let ta = S::mul(S::sub(zero, o[a]), inv[a]);
        let tb = S::mul(S::sub(hi[a], o[a]), inv[a]);
        let swap = S::cmp::<{ op::GT }>(ta, tb);
        let (ta, tb) = (S::select(ta, swap, tb), S::select(tb, swap, ta));
        // f64::max(t0, ta): t0 where ta is NaN (vmaxpd returns its second operand).
        t0 = S::select(t0, !still, S::max(ta, t0));
        t1 = S::select(t1, !still, S::min(tb, t1));
    }
    let finite = S::cmp::<{ op::LT }>(S::abs(t1), inf);
    (meet & S::cmp::<{ op::LE }>(t0, t1) & finite, t0, t1)
}

/// `Lane::start` of every ray of `rays`, eight at a time, into `out` (cleared): the same
/// operations as `CellWalk::with_inv` and `with_strides` (the entry cell by floor or ceil,
/// clamped; each axis's first crossing). A ray whose first crossing lies at or before its
/// entry (rounding puts some there; `CellWalk::pass_entry` then steps) takes the scalar
/// `Lane::start`.
///
/// # Safety
/// The processor must have `S`'s features. Loads are masked to the rays present.
#[inline(always)]
pub(super) unsafe fn start_lanes<S: Lanes>(
    rays: &TileRays,
    dims: [usize; 3],
    strides: [usize; 3],
    out: &mut Vec<Lane>,
) {
    let n = rays.t0.len();
    assert!(rays.o.iter().chain(&rays.d).chain(&rays.inv).all(|v| v.len() == n) && rays.t1.len() == n);
    out.clear();
    let zero = S::splat(0.0);
    let zero_i = S::splat_i(0);
    let one_i = S::splat_i(1);
    let mut k = 0;
    while k < n {
        let valid: u8 = if n - k >= 8 { 0xff } else { (1u8 << (n - k)) - 1 };
        // (A macro, not a closure: a closure has no target features, so the intrinsics in
        // it would not inline.)
        macro_rules! ld {
            ($v:expr) => {
                S::load_masked(valid, $v.as_ptr().add(k))
            };
        }
        let (t_enter, t_exit) = (ld!(rays.t0), ld!(rays.t1));
        let (mut o, mut inv, mut t_next) = ([[0f64; 8]; 3], [[0f64; 8]; 3], [[0f64; 8]; 3]);
        let (mut cell, mut step, mut dlin) = ([[0i64; 8]; 3], [[0i64; 8]; 3], [[0i64; 8]; 3]);
        let mut tn = [zero; 3];
        let mut lin = zero_i;
        for a in 0..3 {
            let (oa, da, ia) = (ld!(rays.o[a]), ld!(rays.d[a]), ld!(rays.inv[a]));
            let p = S::add(oa, S::mul(t_enter, da));
            // For d < 0 a point on plane k belongs to cell k − 1.
            let down = S::cmp::<{ op::LT }>(da, zero);
            let up = S::cmp::<{ op::GT }>(da, zero);
            let moving = S::cmp::<{ op::NEQ }>(da, zero);
            let c = S::select(S::floor(p), down, S::sub(S::ceil(p), S::splat(1.0)));
            // As `to_isize().unwrap_or(0).clamp(0, last)`.
            let c = S::to_index(c, S::splat_i(dims[a] as i64 - 2));
            let st = S::select_i(S::keep_i(moving, S::splat_i(-1)), up, one_i);
            let plane = S::to_f(S::select_i(c, up, S::add_i(c, one_i)));
            let t = S::mul(S::sub(plane, oa), ia);
            tn[a] = S::select(S::splat(f64::INFINITY), moving, t);
            let stride = S::splat_i(strides[a] as i64);
            lin = S::add_i(lin, S::mul_i(c, stride));
            S::store(o[a].as_mut_ptr(), oa);
            S::store(inv[a].as_mut_ptr(), S::keep(moving, ia));
            S::store(t_next[a].as_mut_ptr(), tn[a]);
            S::store_i(cell[a].as_mut_ptr(), c);
            S::store_i(step[a].as_mut_ptr(), st);
            S::store_i(dlin[a].as_mut_ptr(), S::mul_i(st, stride));
        }
        // `pass_entry` returns at once unless the first crossing is before the exit and at
        // or before the entry.
        let first = fmin::<S>(fmin::<S>(tn[0], tn[1]), tn[2]);
        let done = S::cmp::<{ op::GE }>(first, t_exit) | S::cmp::<{ op::GT }>(first, t_enter);
        let (mut t0, mut t1, mut li) = ([0f64; 8], [0f64; 8], [0i64; 8]);
        S::store(t0.as_mut_ptr(), t_enter);
        S::store(t1.as_mut_ptr(), t_exit);
        S::store_i(li.as_mut_ptr(), lin);
        for l in 0..(n - k).min(8) {
            let i = k + l;
            if (done >> l) & 1 == 0 {
                out.push(Lane::start(rays, i, dims, strides));
                continue;
            }
            out.push(Lane {
                o: [o[0][l], o[1][l], o[2][l]],
                inv: [inv[0][l], inv[1][l], inv[2][l]],
                cell: [cell[0][l], cell[1][l], cell[2][l]],
                step: [step[0][l], step[1][l], step[2][l]],
                t_next: [t_next[0][l], t_next[1][l], t_next[2][l]],
                t_cur: t0[l],
                t_exit: t1[l],
                lin: li[l],
                dlin: [dlin[0][l], dlin[1][l], dlin[2][l]],
                ray: i as i64,
            });
        }
        k += 8;
    }
}

/// The eight corner values of each lane's cell (`base` its first vertex, `off` the corners'
/// offsets, `c[x + 2y + 4z]`), as `Grid::corners` converts them: exactly, to f64. Corners
/// 2k and 2k + 1 are neighbours along x: for 8- and 16-bit voxels one 32-bit gather reads
/// both, never past the last voxel.
#[inline(always)]
unsafe fn corners<S: Lanes>(data: Voxels<'_>, base: S::I, off: [i64; 8]) -> [S::F; 8] {
    macro_rules! at {
        ($o:expr) => {
            S::add_i(base, S::splat_i($o))
        };
    }
    let mut c = [S::splat(0.0); 8];
    match data {
        Voxels::F32(d) => {
            for j in 0..8 {
                c[j] = S::gather_f32(d.as_ptr(), at!(off[j]));
            }
        }
        Voxels::F64(d) => {
            for j in 0..8 {
                c[j] = S::gather(d.as_ptr(), at!(off[j]));
            }
        }
        Voxels::U8(d) => {
            // A volume has at least eight voxels.
            for k in 0..4 {
                (c[2 * k], c[2 * k + 1]) = S::gather_u8_pair(d.as_ptr(), d.len(), at!(off[2 * k]));
            }
        }
        Voxels::I16(d) => {
            for k in 0..4 {
                (c[2 * k], c[2 * k + 1]) = S::gather_16_pair(d.as_ptr().cast(), at!(off[2 * k]), true);
            }
        }
        Voxels::U16(d) => {
            for k in 0..4 {
                (c[2 * k], c[2 * k + 1]) = S::gather_16_pair(d.as_ptr(), at!(off[2 * k]), false);
            }
        }
    }
    c
}

/// `cell_cubic`'s edge from `a` to `b` along x at `p`, direction `d`: value and slope.
#[inline(always)]
unsafe fn lin<S: Lanes>(p: S::F, d: S::F, a: S::F, b: S::F) -> [S::F; 2] {
    let db = S::sub(b, a);
    [S::add(a, S::mul(p, db)), S::mul(d, db)]
}

/// `cell_cubic`'s face from edges `e0` to `e1` along y at `p`, direction `d`: a quadratic.
#[inline(always)]
unsafe fn quad<S: Lanes>(p: S::F, d: S::F, e0: [S::F; 2], e1: [S::F; 2]) -> [S::F; 3] {
    let (g0, g1) = (S::sub(e1[0], e0[0]), S::sub(e1[1], e0[1]));
    [S::add(e0[0], S::mul(p, g0)), S::add(S::add(e0[1], S::mul(p, g1)), S::mul(d, g0)), S::mul(d, g1)]
}

/// Tests the queued cells eight at a time (`integrate::cells`: the cubic from the
/// entry point, its range on the piece, the TF's emptiness on that range) and appends those
/// that pass to `pieces`; empties the queue.
#[inline(always)]
unsafe fn test_cells<S: Lanes>(v: &VectorSplit<'_>, rays: &TileRays, q: &mut Queue, pieces: &mut Pieces) {
    let [nx, ny, _] = v.dims;
    let (sy, sz) = (nx as i64, (nx * ny) as i64);
    let corner = [0, 1, sy, sy + 1, sz, sz + 1, sz + sy, sz + sy + 1];
    let max_base = S::splat_i(v.data.len() as i64 - 1 - (sz + sy + 1));
    let max_ray = S::splat_i(rays.t0.len() as i64 - 1);
    let zero_i = S::splat_i(0);
    let (zero, one, two) = (S::splat(0.0), S::splat(1.0), S::splat(2.0));
    let third = S::splat(1.0 / 3.0);
    let margin16 = S::splat(16.0 * f64::EPSILON);
    let (nxv, nyv) = (S::splat_i(nx as i64), S::splat_i(ny as i64));
    let support = &v.tf.support;
    // Each cell gives at most one piece; the stores below write eight from `pieces.n`.
    pieces.reserve(q.n);
    // The batch at `k`: its lanes (eight, or the queue's last few), masked loads from the
    // queue, and its rays (clamped into `rays`).
    macro_rules! batch {
        ($k:ident, $valid:ident, $ld_i:ident, $ld_f:ident, $ray:ident) => {
            let $valid: u8 = if q.n - $k >= 8 { 0xff } else { (1u8 << (q.n - $k)) - 1 };
            macro_rules! $ld_i {
                ($s:expr) => {
                    S::load_masked_i($valid, $s.as_ptr().add($k))
                };
            }
            macro_rules! $ld_f {
                ($s:expr) => {
                    S::load_masked($valid, $s.as_ptr().add($k))
                };
            }
            let $ray = S::min_i(S::max_i($ld_i!(q.ray), zero_i), max_ray);
        };
    }
    let mut k = 0;
    while k < q.n {
        batch!(k, valid, ld_i, ld_f, ray);
        let cell = [ld_i!(q.cell[0]), ld_i!(q.cell[1]), ld_i!(q.cell[2])];
        let t0 = ld_f!(q.t0);
        // The cell-local entry point, clamped to [0, 1]³ (`.max(0).min(1)`).
        let mut p = [zero; 3];
        let mut d = [zero; 3];
        for a in 0..3 {
            let o = S::gather(rays.o[a].as_ptr(), ray);
            d[a] = S::gather(rays.d[a].as_ptr(), ray);
            let x = S::sub(S::add(o, S::mul(t0, d[a])), S::to_f(cell[a]));
            p[a] = S::min(S::max(x, zero), one);
        }
        let base = S::add_i(cell[0], S::mul_i(nxv, S::add_i(cell[1], S::mul_i(nyv, cell[2]))));
        let base = S::min_i(S::max_i(base, zero_i), max_base);
        let c = corners::<S>(v.data, base, corner);
        // `cell_cubic`, operation for operation.
        let f0 = quad::<S>(p[1], d[1], lin::<S>(p[0], d[0], c[0], c[1]), lin::<S>(p[0], d[0], c[2], c[3]));
        let f1 = quad::<S>(p[1], d[1], lin::<S>(p[0], d[0], c[4], c[5]), lin::<S>(p[0], d[0], c[6], c[7]));
        let h = [S::sub(f1[0], f0[0]), S::sub(f1[1], f0[1]), S::sub(f1[2], f0[2])];
        let c0 = S::add(f0[0], S::mul(p[2], h[0]));
        let c1 = S::add(S::add(f0[1], S::mul(p[2], h[1])), S::mul(d[2], h[0]));
        let c2 = S::add(S::add(f0[2], S::mul(p[2], h[2])), S::mul(d[2], h[1]));
        let c3 = S::mul(d[2], h[2]);
        for (j, x) in [c0, c1, c2, c3].into_iter().enumerate() {
            S::store(q.cubic[j].as_mut_ptr().add(k), x);
        }
        k += 8;
    }
    // Second pass: each cell's range on its piece and the TF's emptiness there. One pass
    // doing both measured 6–9 % slower (docs/performance/history.md, eleventh round): a
    // cell's chain of gathers and arithmetic is long, and a shorter loop lets more cells be in
    // flight.
    let mut k = 0;
    while k < q.n {
        batch!(k, valid, ld_i, ld_f, ray);
        let len = S::sub(ld_f!(q.t1), ld_f!(q.t0));
        let [c0, c1, c2, c3] = [ld_f!(q.cubic[0]), ld_f!(q.cubic[1]), ld_f!(q.cubic[2]), ld_f!(q.cubic[3])];
        // `cubic_range`, operation for operation.
        let a1 = S::mul(c1, len);
        let a2 = S::mul(S::mul(c2, len), len);
        let a3 = S::mul(S::mul(S::mul(c3, len), len), len);
        let b1 = S::add(c0, S::mul(a1, third));
        let b2 = S::add(c0, S::mul(S::add(S::mul(two, a1), a2), third));
        let b3 = S::add(S::add(S::add(c0, a1), a2), a3);
        let sum_abs = S::add(S::add(S::add(S::abs(c0), S::abs(a1)), S::abs(a2)), S::abs(a3));
        let margin = S::mul(margin16, sum_abs);
        let lo = S::sub(fmin::<S>(fmin::<S>(c0, b1), fmin::<S>(b2, b3)), margin);
        let hi = S::add(fmax::<S>(fmax::<S>(c0, b1), fmax::<S>(b2, b3)), margin);
        // `TfTable::empty_on`: [lo, hi] meets the support iff some piece neither ends
        // before lo nor starts after hi (the pieces are sorted and disjoint).
        let mut meets = 0u8;
        for &(s_lo, lo_in, s_hi, hi_in) in support {
            let (s_lo, s_hi) = (S::splat(s_lo), S::splat(s_hi));
            let mut ends_before = S::cmp::<{ op::LT }>(s_hi, lo);
            if !hi_in {
                ends_before |= S::cmp::<{ op::EQ }>(s_hi, lo);
            }
            let mut starts_by = S::cmp::<{ op::LT }>(s_lo, hi);
            if lo_in {
                starts_by |= S::cmp::<{ op::EQ }>(s_lo, hi);
            }
            meets |= !ends_before & starts_by;
        }
        // The passing lanes stored at the end of `pieces`, eight at a time (no loop over
        // how many pass); a batch that passes none skips the stores.
        let pass = meets & valid;
        if pass != 0 {
            let at = pieces.n;
            // The passing lanes' indices compressed once, each field permuted by them.
            let idx = S::compress(pass);
            S::store_picked_u32(pieces.ray.as_mut_ptr().add(at), idx, ray);
            for (f, x) in pieces.f.iter_mut().zip([c0, c1, c2, c3, len, lo, hi]) {
                S::store_picked(f.as_mut_ptr().add(at), idx, x);
            }
            pieces.n = at + pass.count_ones() as usize;
        }
        k += 8;
    }
    q.n = 0;
}
