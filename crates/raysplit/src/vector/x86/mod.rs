//! The AVX-512 front end: rays clipped and walks started eight at a time, the walk over the
//! cell mask, and the queued cells' cubics and range tests.

use super::{Lane, Pieces, Queue, TfLanes, TileRays, VectorSplit, Voxels, QUEUE};
use crate::integrate::SplitRay;
use std::arch::x86_64::*;

/// `fmin(a, b)` of real.rs (`b < a ? b : a`) is `vminpd(b, a)`; likewise `fmax`. Macros,
/// not functions: a function without the target features would not inline the intrinsic.
macro_rules! fmin {
    ($a:expr, $b:expr) => {
        _mm512_min_pd($b, $a)
    };
}
macro_rules! fmax {
    ($a:expr, $b:expr) => {
        _mm512_max_pd($b, $a)
    };
}

/// Walks every ray of `rays` eight at a time; see the module's documentation.
///
/// # Safety
/// The processor must have AVX-512 F and DQ. Memory: every gather index is clamped into
/// its slice (mask words, voxels, rays), and queue stores stay within its `QUEUE + 16`.
#[target_feature(enable = "avx2,avx512f,avx512dq")]
pub(super) unsafe fn front_end(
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
    let round = _mm512_set1_epi64(round);
    let bits = v.mask.bits.as_ptr().cast::<i64>();
    let max_pos = _mm512_set1_epi64((v.mask.bits.len() * 64 - 1) as i64);
    let zero_i = _mm512_setzero_si512();
    let one_i = _mm512_set1_epi64(1);
    let c63 = _mm512_set1_epi64(63);
    let lane_ids = _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0);
    let zd = _mm512_setzero_pd();
    let (mut o, mut inv, mut t_next) = ([zd; 3], [zd; 3], [zd; 3]);
    // A cell index past the box on axis a is -1 or `last_cell[a] + 1`: as unsigned, both are
    // above `last_cell[a]`.
    let last_cell = v.dims.map(|n| _mm512_set1_epi64(n as i64 - 2));
    let (mut step, mut dlin, mut cell) = ([zero_i; 3], [zero_i; 3], [zero_i; 3]);
    let (mut t_cur, mut t_exit) = (zd, zd);
    let (mut lin, mut ray, mut queued) = (zero_i, zero_i, zero_i);
    // Lane `l` takes `w` (one masked broadcast per field: the other lanes stay in registers).
    macro_rules! load_lane {
        ($l:expr, $w:expr) => {{
            let (k, w): (u8, &Lane) = (1 << $l, $w);
            let pd = |v: __m512d, x: f64| _mm512_mask_mov_pd(v, k, _mm512_set1_pd(x));
            let ep = |v: __m512i, x: i64| _mm512_mask_mov_epi64(v, k, _mm512_set1_epi64(x));
            for a in 0..3 {
                o[a] = pd(o[a], w.o[a]);
                inv[a] = pd(inv[a], w.inv[a]);
                t_next[a] = pd(t_next[a], w.t_next[a]);
                step[a] = ep(step[a], w.step[a]);
                dlin[a] = ep(dlin[a], w.dlin[a]);
                cell[a] = ep(cell[a], w.cell[a]);
            }
            t_cur = pd(t_cur, w.t_cur);
            t_exit = pd(t_exit, w.t_exit);
            lin = ep(lin, w.lin);
            ray = ep(ray, w.ray);
            queued = ep(queued, 0);
        }};
    }
    // Lane `l`'s walk, out of the registers.
    macro_rules! lane_of {
        ($l:expr) => {{
            let l = $l;
            let pd = |v: __m512d| {
                let mut f = [0f64; 8];
                _mm512_storeu_pd(f.as_mut_ptr(), v);
                f[l]
            };
            let ep = |v: __m512i| {
                let mut i = [0i64; 8];
                _mm512_storeu_epi64(i.as_mut_ptr(), v);
                i[l]
            };
            Lane {
                o: o.map(pd),
                inv: inv.map(pd),
                cell: cell.map(ep),
                step: step.map(ep),
                t_next: t_next.map(pd),
                t_cur: pd(t_cur),
                t_exit: pd(t_exit),
                lin: ep(lin),
                dlin: dlin.map(ep),
                ray: ep(ray),
            }
        }};
    }
    let mut active: u8 = 0;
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
            let tn = fmin!(fmin!(t_next[0], t_next[1]), t_next[2]);
            let last = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(tn, t_exit) & active;
            let moving = active & !last;
            let mut hit = [0u8; 3];
            let mut moved = cell;
            let mut leave = 0u8;
            for a in 0..3 {
                hit[a] = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(t_next[a], tn) & moving;
                moved[a] = _mm512_mask_add_epi64(cell[a], hit[a], cell[a], step[a]);
                leave |= hit[a] & _mm512_cmpgt_epu64_mask(moved[a], last_cell[a]);
            }
            let ends = last | leave;
            // `last_segment`: the segment ends at max(t_exit, t_cur).
            let t1 = _mm512_mask_mov_pd(tn, ends, fmax!(t_exit, t_cur));
            // The mask bit of each lane's cell (set: empty).
            let pos = _mm512_min_epi64(_mm512_max_epi64(lin, zero_i), max_pos);
            let word = _mm512_mask_i64gather_epi64::<8>(zero_i, active, _mm512_srli_epi64::<6>(pos), bits);
            let empty = _mm512_test_epi64_mask(_mm512_srlv_epi64(word, _mm512_and_si512(pos, c63)), one_i);
            // `cells` drops zero-length pieces.
            let long = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(_mm512_sub_pd(t1, t_cur), _mm512_setzero_pd());
            let take = active & !empty & long;
            if take != 0 {
                let k = q.n;
                // The taken lanes' indices, compressed once; each field is then permuted by
                // them (one instruction each, where a compress is two).
                let idx = _mm512_maskz_compress_epi64(take, lane_ids);
                let pick = |x: __m512i| _mm512_permutexvar_epi64(idx, x);
                let pick_pd = |x: __m512d| _mm512_permutexvar_pd(idx, x);
                _mm512_storeu_epi64(q.ray.as_mut_ptr().add(k), pick(ray));
                for a in 0..3 {
                    _mm512_storeu_epi64(q.cell[a].as_mut_ptr().add(k), pick(cell[a]));
                }
                _mm512_storeu_pd(q.t0.as_mut_ptr().add(k), pick_pd(t_cur));
                _mm512_storeu_pd(q.t1.as_mut_ptr().add(k), pick_pd(t1));
                q.n = k + take.count_ones() as usize;
                queued = _mm512_mask_add_epi64(queued, take, queued, one_i);
            }
            // Lanes whose ray has had its round (and goes on) stop after this step.
            let full = _mm512_cmpeq_epi64_mask(queued, round) & active & !ends;
            // `CellWalk::cross`: every axis whose crossing is the next moves.
            for a in 0..3 {
                lin = _mm512_mask_add_epi64(lin, hit[a], lin, dlin[a]);
                // The next plane is `cell + 1` moving up (step 1), `cell` moving down.
                let plane = _mm512_cvtepi64_pd(_mm512_add_epi64(moved[a], _mm512_max_epi64(step[a], zero_i)));
                let t = _mm512_mul_pd(_mm512_sub_pd(plane, o[a]), inv[a]);
                t_next[a] = _mm512_mask_mov_pd(t_next[a], hit[a], t);
            }
            cell = moved;
            t_cur = _mm512_mask_mov_pd(t_cur, moving, tn);
            let stop = ends | full;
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
            test_cells(v, rays, q, pieces);
        }
    }
    if q.n > 0 {
        test_cells(v, rays, q, pieces);
    }
}

/// Each world ray of `rays` as the scalar path takes it, eight at a time: `grid_ray`, then
/// `Ray::clip` (render.rs, `trace`), the same operations in the same order (the slab
/// tests' `max`/`min` as `f64::max`/`min` take them, the clamp as `f64::clamp`), and the
/// reciprocal direction once for both box intervals and the walk. The rays that meet the
/// box are appended to `tr`, their index in `rays` to its `slot`.
///
/// # Safety
/// The processor must have AVX-512 F and DQ.
#[target_feature(enable = "avx2,avx512f,avx512dq")]
pub(super) unsafe fn walk_rays(
    origin: [f64; 3],
    spacing: [f64; 3],
    dims: [usize; 3],
    rays: &[([f64; 3], [f64; 3])],
    tr: &mut TileRays,
) {
    let zero = _mm512_setzero_pd();
    let one = _mm512_set1_pd(1.0);
    let inf = _mm512_set1_pd(f64::INFINITY);
    let hi = dims.map(|n| _mm512_set1_pd((n - 1) as f64));
    // `box_interval` per lane (its reciprocals given): the lanes that meet the box, and the
    // interval.
    let slab = |o: &[__m512d; 3], d: &[__m512d; 3], inv: &[__m512d; 3]| {
        let (mut t0, mut t1) = (zero, inf);
        let mut meet: u8 = 0xff;
        for a in 0..3 {
            let still = _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(d[a], zero);
            meet &= !(still
                & (_mm512_cmp_pd_mask::<_CMP_LT_OQ>(o[a], zero) | _mm512_cmp_pd_mask::<_CMP_GT_OQ>(o[a], hi[a])));
            let ta = _mm512_mul_pd(_mm512_sub_pd(zero, o[a]), inv[a]);
            let tb = _mm512_mul_pd(_mm512_sub_pd(hi[a], o[a]), inv[a]);
            let swap = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(ta, tb);
            let (ta, tb) = (_mm512_mask_mov_pd(ta, swap, tb), _mm512_mask_mov_pd(tb, swap, ta));
            // f64::max(t0, ta): t0 where ta is NaN (vmaxpd returns its second operand).
            t0 = _mm512_mask_max_pd(t0, !still, ta, t0);
            t1 = _mm512_mask_min_pd(t1, !still, tb, t1);
        }
        let finite = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(_mm512_abs_pd(t1), inf);
        (meet & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(t0, t1) & finite, t0, t1)
    };
    for (chunk, first) in rays.chunks(8).zip((0..).step_by(8)) {
        let valid: u8 = if chunk.len() == 8 { 0xff } else { (1u8 << chunk.len()) - 1 };
        let mut w = [[0f64; 8]; 6];
        for (l, (o, d)) in chunk.iter().enumerate() {
            for a in 0..3 {
                w[a][l] = o[a];
                w[3 + a][l] = d[a];
            }
        }
        let ld = |j: usize| _mm512_loadu_pd(w[j].as_ptr());
        // `to_grid`: (o_w − origin) / spacing put on a face within rounding (`face_snap`),
        // d_w · (1/|d_w|) / spacing.
        let mut o = [0, 1, 2].map(|a| {
            let (x, org, s) = (ld(a), _mm512_set1_pd(origin[a]), _mm512_set1_pd(spacing[a]));
            let g = _mm512_div_pd(_mm512_sub_pd(x, org), s);
            let size = _mm512_add_pd(_mm512_div_pd(_mm512_add_pd(_mm512_abs_pd(x), _mm512_abs_pd(org)), s), hi[a]);
            let tol = _mm512_mul_pd(_mm512_set1_pd(16.0 * f64::EPSILON), size);
            let on_hi = _mm512_cmp_pd_mask::<_CMP_LE_OQ>(_mm512_abs_pd(_mm512_sub_pd(g, hi[a])), tol);
            let on_lo = !on_hi & _mm512_cmp_pd_mask::<_CMP_LE_OQ>(_mm512_abs_pd(g), tol);
            _mm512_mask_mov_pd(_mm512_mask_mov_pd(g, on_hi, hi[a]), on_lo, zero)
        });
        let dw = [ld(3), ld(4), ld(5)];
        let dot = _mm512_add_pd(
            _mm512_add_pd(_mm512_mul_pd(dw[0], dw[0]), _mm512_mul_pd(dw[1], dw[1])),
            _mm512_mul_pd(dw[2], dw[2]),
        );
        let inv_len = _mm512_div_pd(one, _mm512_sqrt_pd(dot));
        let d = [0, 1, 2].map(|a| _mm512_div_pd(_mm512_mul_pd(dw[a], inv_len), _mm512_set1_pd(spacing[a])));
        // `traversal::recip`: 0 where d is ±0; the box intervals divide by the same.
        let inv = d.map(|x| _mm512_maskz_mov_pd(!_mm512_cmp_pd_mask::<_CMP_EQ_OQ>(x, zero), _mm512_div_pd(one, x)));
        let (meet, t_enter, _) = slab(&o, &d, &inv);
        let moved = meet & _mm512_cmp_pd_mask::<_CMP_GT_OQ>(t_enter, zero);
        for a in 0..3 {
            // (o + t·d).clamp(0, dims − 1)
            let x = _mm512_add_pd(o[a], _mm512_mul_pd(t_enter, d[a]));
            let x = _mm512_mask_mov_pd(x, _mm512_cmp_pd_mask::<_CMP_LT_OQ>(x, zero), zero);
            let x = _mm512_mask_mov_pd(x, _mm512_cmp_pd_mask::<_CMP_GT_OQ>(x, hi[a]), hi[a]);
            o[a] = _mm512_mask_mov_pd(o[a], moved, x);
        }
        // `Ray::clip`: −0 components as +0, then the box interval again.
        let d = d.map(|x| _mm512_maskz_mov_pd(!_mm512_cmp_pd_mask::<_CMP_EQ_OQ>(x, zero), x));
        let (meet, t0, t1) = slab(&o, &d, &inv);
        let keep = meet & valid;
        if keep == 0 {
            continue;
        }
        let mut f = [[0f64; 8]; 11];
        for a in 0..3 {
            _mm512_storeu_pd(f[a].as_mut_ptr(), o[a]);
            _mm512_storeu_pd(f[3 + a].as_mut_ptr(), d[a]);
            _mm512_storeu_pd(f[6 + a].as_mut_ptr(), inv[a]);
        }
        _mm512_storeu_pd(f[9].as_mut_ptr(), t0);
        _mm512_storeu_pd(f[10].as_mut_ptr(), t1);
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

/// `Lane::start` of every ray of `rays`, eight at a time, into `out` (cleared): the same
/// operations as `CellWalk::with_inv` and `with_strides` (the entry cell by floor or ceil,
/// clamped; each axis's first crossing). A ray whose first crossing lies at or before its
/// entry (rounding puts some there; `CellWalk::pass_entry` then steps) takes the scalar
/// `Lane::start`.
///
/// # Safety
/// The processor must have AVX-512 F and DQ. Loads are masked to the rays present.
#[target_feature(enable = "avx2,avx512f,avx512dq")]
pub(super) unsafe fn start_lanes(rays: &TileRays, dims: [usize; 3], strides: [usize; 3], out: &mut Vec<Lane>) {
    let n = rays.t0.len();
    assert!(rays.o.iter().chain(&rays.d).chain(&rays.inv).all(|v| v.len() == n) && rays.t1.len() == n);
    out.clear();
    let zero = _mm512_setzero_pd();
    let zero_i = _mm512_setzero_si512();
    let one_i = _mm512_set1_epi64(1);
    let mut k = 0;
    while k < n {
        let valid: u8 = if n - k >= 8 { 0xff } else { (1u8 << (n - k)) - 1 };
        let ld = |v: &Vec<f64>| _mm512_maskz_loadu_pd(valid, v.as_ptr().add(k));
        let (t_enter, t_exit) = (ld(&rays.t0), ld(&rays.t1));
        let (mut o, mut inv, mut t_next) = ([[0f64; 8]; 3], [[0f64; 8]; 3], [[0f64; 8]; 3]);
        let (mut cell, mut step, mut dlin) = ([[0i64; 8]; 3], [[0i64; 8]; 3], [[0i64; 8]; 3]);
        let mut tn = [zero; 3];
        let mut lin = zero_i;
        for a in 0..3 {
            let (oa, da, ia) = (ld(&rays.o[a]), ld(&rays.d[a]), ld(&rays.inv[a]));
            let p = _mm512_add_pd(oa, _mm512_mul_pd(t_enter, da));
            // For d < 0 a point on plane k belongs to cell k − 1.
            let down = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(da, zero);
            let up = _mm512_cmp_pd_mask::<_CMP_GT_OQ>(da, zero);
            let moving = _mm512_cmp_pd_mask::<_CMP_NEQ_UQ>(da, zero);
            let fl = _mm512_roundscale_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(p);
            let ce = _mm512_roundscale_pd::<{ _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC }>(p);
            let c = _mm512_mask_mov_pd(fl, down, _mm512_sub_pd(ce, _mm512_set1_pd(1.0)));
            // Out of range or NaN converts to i64::MIN, which the clamp takes to 0 (as
            // `to_isize().unwrap_or(0).clamp(0, last)`).
            let last = _mm512_set1_epi64(dims[a] as i64 - 2);
            let c = _mm512_min_epi64(_mm512_max_epi64(_mm512_cvttpd_epi64(c), zero_i), last);
            let st = _mm512_mask_mov_epi64(_mm512_maskz_mov_epi64(moving, _mm512_set1_epi64(-1)), up, one_i);
            let plane = _mm512_cvtepi64_pd(_mm512_mask_add_epi64(c, up, c, one_i));
            let t = _mm512_mul_pd(_mm512_sub_pd(plane, oa), ia);
            tn[a] = _mm512_mask_mov_pd(_mm512_set1_pd(f64::INFINITY), moving, t);
            let stride = _mm512_set1_epi64(strides[a] as i64);
            lin = _mm512_add_epi64(lin, _mm512_mullo_epi64(c, stride));
            _mm512_storeu_pd(o[a].as_mut_ptr(), oa);
            _mm512_storeu_pd(inv[a].as_mut_ptr(), _mm512_maskz_mov_pd(moving, ia));
            _mm512_storeu_pd(t_next[a].as_mut_ptr(), tn[a]);
            _mm512_storeu_epi64(cell[a].as_mut_ptr(), c);
            _mm512_storeu_epi64(step[a].as_mut_ptr(), st);
            _mm512_storeu_epi64(dlin[a].as_mut_ptr(), _mm512_mullo_epi64(st, stride));
        }
        // `pass_entry` returns at once unless the first crossing is before the exit and at
        // or before the entry.
        let first = fmin!(fmin!(tn[0], tn[1]), tn[2]);
        let done = _mm512_cmp_pd_mask::<_CMP_GE_OQ>(first, t_exit) | _mm512_cmp_pd_mask::<_CMP_GT_OQ>(first, t_enter);
        let (mut t0, mut t1, mut li) = ([0f64; 8], [0f64; 8], [0i64; 8]);
        _mm512_storeu_pd(t0.as_mut_ptr(), t_enter);
        _mm512_storeu_pd(t1.as_mut_ptr(), t_exit);
        _mm512_storeu_epi64(li.as_mut_ptr(), lin);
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
/// offsets, `c[x + 2y + 4z]`), as `Grid::corners` converts them: exactly, to f64.
#[inline]
#[target_feature(enable = "avx2,avx512f,avx512dq")]
unsafe fn corners(data: Voxels<'_>, base: __m512i, off: [i64; 8]) -> [__m512d; 8] {
    let at = |o: i64| _mm512_add_epi64(base, _mm512_set1_epi64(o));
    match data {
        Voxels::F32(d) => off.map(|o| _mm512_cvtps_pd(_mm512_i64gather_ps::<4>(at(o), d.as_ptr()))),
        Voxels::F64(d) => off.map(|o| _mm512_i64gather_pd::<8>(at(o), d.as_ptr())),
        Voxels::U8(d) => {
            // Corners 2k and 2k + 1 are neighbouring bytes: one 32-bit gather reads both
            // (the first in the low byte). Its address is moved back from the volume's last
            // four bytes (a volume has at least eight) and the word shifted to match, so
            // nothing past the last voxel is read.
            let last = _mm512_set1_epi64(d.len() as i64 - 4);
            let mut c = [_mm512_setzero_pd(); 8];
            for k in 0..4 {
                let a = at(off[2 * k]);
                let safe = _mm512_min_epi64(a, last);
                let w = _mm512_i64gather_epi32::<1>(safe, d.as_ptr().cast());
                let shift = _mm512_cvtepi64_epi32(_mm512_slli_epi64::<3>(_mm512_sub_epi64(a, safe)));
                let w = _mm256_srlv_epi32(w, shift);
                let byte = _mm256_set1_epi32(0xff);
                c[2 * k] = _mm512_cvtepi32_pd(_mm256_and_si256(w, byte));
                c[2 * k + 1] = _mm512_cvtepi32_pd(_mm256_and_si256(_mm256_srli_epi32::<8>(w), byte));
            }
            c
        }
        Voxels::I16(_) | Voxels::U16(_) => {
            // Corners 2k and 2k + 1 are neighbours along x: one 32-bit gather reads both
            // (little-endian: the first in the low half), never past the last voxel.
            let (ptr, signed) = match data {
                Voxels::I16(d) => (d.as_ptr().cast::<i32>(), true),
                Voxels::U16(d) => (d.as_ptr().cast::<i32>(), false),
                _ => unreachable!(),
            };
            let mut c = [_mm512_setzero_pd(); 8];
            for k in 0..4 {
                let w = _mm512_i64gather_epi32::<2>(at(off[2 * k]), ptr);
                let (lo, hi) = if signed {
                    (_mm256_srai_epi32::<16>(_mm256_slli_epi32::<16>(w)), _mm256_srai_epi32::<16>(w))
                } else {
                    (_mm256_and_si256(w, _mm256_set1_epi32(0xffff)), _mm256_srli_epi32::<16>(w))
                };
                c[2 * k] = _mm512_cvtepi32_pd(lo);
                c[2 * k + 1] = _mm512_cvtepi32_pd(hi);
            }
            c
        }
    }
}

/// Tests the queued cells eight at a time (`integrate::cells`: the cubic from the
/// entry point, its range on the piece, the TF's emptiness on that range) and appends those
/// that pass to `pieces`; empties the queue.
#[target_feature(enable = "avx2,avx512f,avx512dq")]
unsafe fn test_cells(v: &VectorSplit<'_>, rays: &TileRays, q: &mut Queue, pieces: &mut Pieces) {
    let [nx, ny, _] = v.dims;
    let (sy, sz) = (nx as i64, (nx * ny) as i64);
    let corner = [0, 1, sy, sy + 1, sz, sz + 1, sz + sy, sz + sy + 1];
    let max_base = _mm512_set1_epi64(v.data.len() as i64 - 1 - (sz + sy + 1));
    let max_ray = _mm512_set1_epi64(rays.t0.len() as i64 - 1);
    let zero_i = _mm512_setzero_si512();
    let (zero, one, two) = (_mm512_setzero_pd(), _mm512_set1_pd(1.0), _mm512_set1_pd(2.0));
    let third = _mm512_set1_pd(1.0 / 3.0);
    let margin16 = _mm512_set1_pd(16.0 * f64::EPSILON);
    let (nxv, nyv) = (_mm512_set1_epi64(nx as i64), _mm512_set1_epi64(ny as i64));
    let support = &v.tf.support;
    let lane_ids = _mm512_set_epi64(7, 6, 5, 4, 3, 2, 1, 0);
    // Each cell gives at most one piece; the stores below write eight from `pieces.n`.
    pieces.reserve(q.n);
    // The batch at `k`: its lanes (eight, or the queue's last few), masked loads from the
    // queue, and its rays (clamped into `rays`).
    macro_rules! batch {
        ($k:ident, $valid:ident, $ld_i:ident, $ld_f:ident, $ray:ident) => {
            let $valid: u8 = if q.n - $k >= 8 { 0xff } else { (1u8 << (q.n - $k)) - 1 };
            let $ld_i = |s: &Vec<i64>| _mm512_maskz_loadu_epi64($valid, s.as_ptr().add($k));
            let $ld_f = |s: &Vec<f64>| _mm512_maskz_loadu_pd($valid, s.as_ptr().add($k));
            let $ray = _mm512_min_epi64(_mm512_max_epi64($ld_i(&q.ray), zero_i), max_ray);
        };
    }
    let mut k = 0;
    while k < q.n {
        batch!(k, valid, ld_i, ld_f, ray);
        let cell = [ld_i(&q.cell[0]), ld_i(&q.cell[1]), ld_i(&q.cell[2])];
        let t0 = ld_f(&q.t0);
        // The cell-local entry point, clamped to [0, 1]³ (`.max(0).min(1)`).
        let mut p = [zero; 3];
        let mut d = [zero; 3];
        for a in 0..3 {
            let o = _mm512_i64gather_pd::<8>(ray, rays.o[a].as_ptr());
            d[a] = _mm512_i64gather_pd::<8>(ray, rays.d[a].as_ptr());
            let x = _mm512_sub_pd(_mm512_add_pd(o, _mm512_mul_pd(t0, d[a])), _mm512_cvtepi64_pd(cell[a]));
            p[a] = _mm512_min_pd(_mm512_max_pd(x, zero), one);
        }
        let base = _mm512_add_epi64(
            cell[0],
            _mm512_mullo_epi64(nxv, _mm512_add_epi64(cell[1], _mm512_mullo_epi64(nyv, cell[2]))),
        );
        let base = _mm512_min_epi64(_mm512_max_epi64(base, zero_i), max_base);
        let c = corners(v.data, base, corner);
        // `cell_cubic`, operation for operation.
        let lin = |a: __m512d, b: __m512d| {
            let db = _mm512_sub_pd(b, a);
            [_mm512_add_pd(a, _mm512_mul_pd(p[0], db)), _mm512_mul_pd(d[0], db)]
        };
        let quad = |e0: [__m512d; 2], e1: [__m512d; 2]| {
            let (g0, g1) = (_mm512_sub_pd(e1[0], e0[0]), _mm512_sub_pd(e1[1], e0[1]));
            [
                _mm512_add_pd(e0[0], _mm512_mul_pd(p[1], g0)),
                _mm512_add_pd(_mm512_add_pd(e0[1], _mm512_mul_pd(p[1], g1)), _mm512_mul_pd(d[1], g0)),
                _mm512_mul_pd(d[1], g1),
            ]
        };
        let f0 = quad(lin(c[0], c[1]), lin(c[2], c[3]));
        let f1 = quad(lin(c[4], c[5]), lin(c[6], c[7]));
        let h = [0, 1, 2].map(|j| _mm512_sub_pd(f1[j], f0[j]));
        let c0 = _mm512_add_pd(f0[0], _mm512_mul_pd(p[2], h[0]));
        let c1 = _mm512_add_pd(_mm512_add_pd(f0[1], _mm512_mul_pd(p[2], h[1])), _mm512_mul_pd(d[2], h[0]));
        let c2 = _mm512_add_pd(_mm512_add_pd(f0[2], _mm512_mul_pd(p[2], h[2])), _mm512_mul_pd(d[2], h[1]));
        let c3 = _mm512_mul_pd(d[2], h[2]);
        for (j, x) in [c0, c1, c2, c3].into_iter().enumerate() {
            _mm512_storeu_pd(q.cubic[j].as_mut_ptr().add(k), x);
        }
        k += 8;
    }
    // Second pass: each cell's range on its piece and the TF's emptiness there. One pass
    // doing both measured 6–9 % slower (docs/performance/history.md, eleventh round): a cell's chain of
    // gathers and arithmetic is long, and a shorter loop lets more cells be in flight.
    let mut k = 0;
    while k < q.n {
        batch!(k, valid, _ld_i, ld_f, ray);
        let len = _mm512_sub_pd(ld_f(&q.t1), ld_f(&q.t0));
        let [c0, c1, c2, c3] = [0, 1, 2, 3].map(|j| ld_f(&q.cubic[j]));
        // `cubic_range`, operation for operation.
        let a1 = _mm512_mul_pd(c1, len);
        let a2 = _mm512_mul_pd(_mm512_mul_pd(c2, len), len);
        let a3 = _mm512_mul_pd(_mm512_mul_pd(_mm512_mul_pd(c3, len), len), len);
        let b1 = _mm512_add_pd(c0, _mm512_mul_pd(a1, third));
        let b2 = _mm512_add_pd(c0, _mm512_mul_pd(_mm512_add_pd(_mm512_mul_pd(two, a1), a2), third));
        let b3 = _mm512_add_pd(_mm512_add_pd(_mm512_add_pd(c0, a1), a2), a3);
        let sum_abs = _mm512_add_pd(
            _mm512_add_pd(_mm512_add_pd(_mm512_abs_pd(c0), _mm512_abs_pd(a1)), _mm512_abs_pd(a2)),
            _mm512_abs_pd(a3),
        );
        let margin = _mm512_mul_pd(margin16, sum_abs);
        let lo = _mm512_sub_pd(fmin!(fmin!(c0, b1), fmin!(b2, b3)), margin);
        let hi = _mm512_add_pd(fmax!(fmax!(c0, b1), fmax!(b2, b3)), margin);
        // `TfTable::empty_on`: [lo, hi] meets the support iff some piece neither ends
        // before lo nor starts after hi (the pieces are sorted and disjoint).
        let mut meets = 0u8;
        for &(s_lo, lo_in, s_hi, hi_in) in support {
            let (s_lo, s_hi) = (_mm512_set1_pd(s_lo), _mm512_set1_pd(s_hi));
            let mut ends_before = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(s_hi, lo);
            if !hi_in {
                ends_before |= _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(s_hi, lo);
            }
            let mut starts_by = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(s_lo, hi);
            if lo_in {
                starts_by |= _mm512_cmp_pd_mask::<_CMP_EQ_OQ>(s_lo, hi);
            }
            meets |= !ends_before & starts_by;
        }
        // The passing lanes stored at the end of `pieces`, eight at a time (no loop over
        // how many pass); a batch that passes none skips the stores.
        let pass = meets & valid;
        if pass != 0 {
            let at = pieces.n;
            // The passing lanes' indices compressed once, each field permuted by them.
            let idx = _mm512_maskz_compress_epi64(pass, lane_ids);
            let r = _mm512_cvtepi64_epi32(_mm512_permutexvar_epi64(idx, ray));
            _mm256_storeu_si256(pieces.ray.as_mut_ptr().add(at).cast(), r);
            for (f, x) in pieces.f.iter_mut().zip([c0, c1, c2, c3, len, lo, hi]) {
                _mm512_storeu_pd(f.as_mut_ptr().add(at), _mm512_permutexvar_pd(idx, x));
            }
            pieces.n = at + pass.count_ones() as usize;
        }
        k += 8;
    }
    q.n = 0;
}

mod back_end;
pub(super) use back_end::{back_end, LANE_SETS};
