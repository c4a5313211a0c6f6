//! Exact front-to-back cell traversal in grid space (DESIGN §6.1).
//!
//! The ray is `p(t) = o + t·d` in grid coordinates (vertex i at coordinate i) with `t` in world
//! length, so `d = d̂_world / spacing`. Each next-crossing time is computed directly from the
//! integer plane index, `t = (plane − o) / d` (the stable form of Józsa et al. 2014: nothing is
//! accumulated), and every axis whose crossing time equals the minimum advances together, so
//! rays through edges and corners produce no zero-length segments. Like pbrt-v4's
//! `DDAMajorantIterator`, the walk is a small `Copy` state that yields one segment per `next()`.

use crate::real::{fmax, fmin, Real};

/// One piece of a ray inside one cell: `cell` spans vertices `cell..=cell+1` on each axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellSegment<T> {
    /// Cell index (x, y, z).
    pub cell: [usize; 3],
    /// Start (world length along the ray).
    pub t0: T,
    /// End.
    pub t1: T,
}

/// The parameter interval `[t_enter, t_exit]` (with `t ≥ 0`) of a ray inside the closed box
/// `[0, dims−1]³`, or `None` when it misses. `d` components may be ±0.
#[inline]
pub fn box_interval<T: Real>(o: [T; 3], d: [T; 3], dims: [usize; 3]) -> Option<(T, T)> {
    let zero = T::zero();
    let mut t0 = zero;
    let mut t1 = T::infinity();
    for a in 0..3 {
        let hi = T::c((dims[a] - 1) as f64);
        if d[a] == zero {
            // Parallel to this slab: inside (the box is closed) or missed entirely.
            if o[a] < zero || o[a] > hi {
                return None;
            }
        } else {
            let inv = T::one() / d[a];
            let (mut ta, mut tb) = ((zero - o[a]) * inv, (hi - o[a]) * inv);
            if ta > tb {
                std::mem::swap(&mut ta, &mut tb);
            }
            t0 = t0.max(ta);
            t1 = t1.min(tb);
        }
    }
    if t0 <= t1 && t1.is_finite() {
        Some((t0, t1))
    } else {
        None
    }
}

/// Iterator over the cells a ray visits, front to back.
///
/// Contract (tested): the first segment starts at `t_enter`, each starts exactly where the
/// previous ended, the last ends at `t_exit`; all segments have `t1 ≥ t0`, only the last may
/// have zero length.
#[derive(Debug, Clone, Copy)]
pub struct CellWalk<T> {
    pub(crate) o: [T; 3],
    pub(crate) inv: [T; 3],
    pub(crate) cell: [isize; 3],
    pub(crate) step: [isize; 3],
    last: [isize; 3],
    /// The index one step past the box in the walk direction (`last + 1` or `−1`): cells
    /// move by one, so reaching it is the only way out.
    pub(crate) out: [isize; 3],
    pub(crate) t_next: [T; 3],
    pub(crate) t_cur: T,
    pub(crate) t_exit: T,
    done: bool,
    /// `Σ cell[a]·stride[a]` for strides given by [`CellWalk::with_strides`] (else 0), kept
    /// up to date by every step so a per-cell table is read without an index computation.
    pub(crate) lin: isize,
    /// Change of `lin` per step on each axis (`step · stride`).
    pub(crate) dlin: [isize; 3],
    /// The whole volume's index of cell 0 (a brick's offset, [`CellWalk::into_brick`]; else
    /// 0): plane and cell positions are `index + base`, so a brick's walk computes every
    /// crossing time and cell-local point with the whole volume's numbers.
    pub(crate) base: [isize; 3],
}

/// [`CellWalk::out`] of an axis whose last cell is `last` and whose step is `step`: one past
/// the box in the walk direction, never reached where the ray does not move.
#[inline(always)]
fn out_of(last: isize, step: isize) -> isize {
    match step {
        1 => last + 1,
        -1 => -1,
        _ => isize::MIN,
    }
}

/// `1 / d` per component, 0 where `d` is ±0 (the components a walk does not divide by).
#[inline]
pub fn recip<T: Real>(d: [T; 3]) -> [T; 3] {
    d.map(|x| if x == T::zero() { T::zero() } else { T::one() / x })
}

impl<T: Real> CellWalk<T> {
    /// Starts a walk over `[t_enter, t_exit]` (from [`box_interval`]).
    #[inline]
    pub fn new(o: [T; 3], d: [T; 3], dims: [usize; 3], t_enter: T, t_exit: T) -> Self {
        Self::with_inv(o, d, recip(d), dims, t_enter, t_exit)
    }

    /// [`CellWalk::new`] given `inv = recip(d)` (a caller that has it divides once).
    #[inline]
    pub fn with_inv(o: [T; 3], d: [T; 3], inv: [T; 3], dims: [usize; 3], t_enter: T, t_exit: T) -> Self {
        let zero = T::zero();
        let mut w = CellWalk {
            o,
            inv: [zero; 3],
            cell: [0; 3],
            step: [0; 3],
            last: [0; 3],
            out: [isize::MIN; 3],
            t_next: [T::infinity(); 3],
            t_cur: t_enter,
            t_exit,
            done: false,
            lin: 0,
            dlin: [0; 3],
            base: [0; 3],
        };
        for a in 0..3 {
            let last = dims[a] as isize - 2;
            w.last[a] = last;
            let p = o[a] + t_enter * d[a];
            // Pick the cell the ray moves into from the entry point: for d < 0 a point on
            // plane k belongs to cell k − 1.
            let c = if d[a] < zero { p.ceil() - T::one() } else { p.floor() };
            let c = c.to_isize().unwrap_or(0).clamp(0, last);
            w.cell[a] = c;
            if d[a] != zero {
                w.inv[a] = inv[a];
                w.step[a] = if d[a] > zero { 1 } else { -1 };
                w.out[a] = if d[a] > zero { last + 1 } else { -1 };
                w.t_next[a] = w.plane_time(a, c);
            }
        }
        w.pass_entry();
        w
    }

    /// Passes the crossings at or before the entry point (rounding puts some there), so that
    /// every later crossing lies strictly after the current point and each step yields a
    /// segment of non-zero length. A crossing out of the box here leaves only the current
    /// cell, up to the exit.
    fn pass_entry(&mut self) {
        loop {
            let tn = fmin(fmin(self.t_next[0], self.t_next[1]), self.t_next[2]);
            if tn >= self.t_exit || tn > self.t_cur {
                return;
            }
            let mut cell = self.cell;
            for a in 0..3 {
                if self.t_next[a] == tn {
                    cell[a] += self.step[a];
                    if cell[a] == self.out[a] {
                        // The next step ends the walk in the current cell.
                        self.t_next = [T::infinity(); 3];
                        return;
                    }
                }
            }
            for a in 0..3 {
                if cell[a] != self.cell[a] {
                    self.cell[a] = cell[a];
                    self.t_next[a] = self.plane_time(a, cell[a]);
                }
            }
        }
    }

    /// A walk over a volume of `dims` vertices resumed from its state (as a walk started by
    /// [`CellWalk::with_inv`] and [`CellWalk::with_strides`] and stepped left it, not done).
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    pub(crate) fn resume(
        o: [T; 3],
        inv: [T; 3],
        cell: [isize; 3],
        step: [isize; 3],
        t_next: [T; 3],
        t_cur: T,
        t_exit: T,
        lin: isize,
        dlin: [isize; 3],
        dims: [usize; 3],
    ) -> Self {
        let last = dims.map(|n| n as isize - 2);
        let out = std::array::from_fn(|a| out_of(last[a], step[a]));
        CellWalk { o, inv, cell, step, last, out, t_next, t_cur, t_exit, done: false, lin, dlin, base: [0; 3] }
    }

    /// Keeps [`CellWalk::lin`] as `Σ cell[a]·strides[a]` from here on.
    #[inline]
    pub fn with_strides(mut self, strides: [usize; 3]) -> Self {
        for a in 0..3 {
            self.dlin[a] = self.step[a] * strides[a] as isize;
        }
        self.lin = (0..3).map(|a| self.cell[a] * strides[a] as isize).sum();
        self
    }

    /// The current cell's `Σ cell[a]·stride[a]` (see [`CellWalk::with_strides`]).
    #[inline(always)]
    pub fn lin(&self) -> usize {
        self.lin as usize
    }

    /// Whether the walk has ended.
    #[inline(always)]
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// The cell the walk is in (the next segment's cell).
    #[inline(always)]
    pub fn cell(&self) -> [usize; 3] {
        [self.cell[0] as usize, self.cell[1] as usize, self.cell[2] as usize]
    }

    /// Skips the rest of the current macro-cell block of `block` cells per edge without
    /// yielding its segments (see `CellWalk::skip_to`). Returns false when the ray ends in
    /// the block.
    #[inline]
    pub fn skip_block(&mut self, block: usize) -> bool {
        let far = std::array::from_fn(|a| {
            let b0 = (self.cell[a] as usize / block * block) as isize;
            if self.step[a] > 0 {
                (b0 + block as isize - 1).min(self.last[a])
            } else {
                b0
            }
        });
        self.skip_to(far)
    }

    /// Skips the cells within `h` cells of the current one on each axis without yielding their
    /// segments (see `CellWalk::skip_to`). Returns false when the ray ends among them.
    #[inline]
    pub fn skip_around(&mut self, h: usize) -> bool {
        let h = h as isize;
        let far = std::array::from_fn(|a| (self.cell[a] + self.step[a] * h).clamp(0, self.last[a]));
        self.skip_to(far)
    }

    /// Skips ahead to where the ray leaves the box of cells from the current one to `far` (per
    /// axis, the last cell in the walk direction). The walk's state afterwards is exactly the
    /// one that walking through would have left (the same crossing-time formula, the same tie
    /// rule), so the segments that follow are bit-identical. Returns false when the ray ends
    /// in the box.
    #[inline]
    fn skip_to(&mut self, far: [isize; 3]) -> bool {
        // The exit time: the nearest far face over the moving axes.
        let mut t_bx = T::infinity();
        for a in 0..3 {
            if self.step[a] != 0 {
                t_bx = t_bx.min(self.plane_time(a, far[a]));
            }
        }
        if self.done || t_bx >= self.t_exit {
            self.done = true;
            return false;
        }
        // Advance every axis whose crossing comes at or before the exit, as `next` would.
        for a in 0..3 {
            while self.step[a] != 0 && self.t_next[a] <= t_bx {
                let c = self.cell[a] + self.step[a];
                if c == self.out[a] {
                    self.done = true;
                    return false;
                }
                self.cell[a] = c;
                self.lin += self.dlin[a];
                self.t_next[a] = self.plane_time(a, c);
            }
        }
        self.t_cur = self.t_cur.max(t_bx);
        true
    }

    /// Steps over cells while `skip(lin)` holds for the current one (see
    /// [`CellWalk::with_strides`]), without yielding their segments: the state afterwards is the
    /// one `next` would have left. The loop runs on a copy of the state, kept in registers.
    #[inline(always)]
    pub fn step_while(&mut self, skip: impl Fn(usize) -> bool) {
        let mut w = *self;
        while !w.done && skip(w.lin as usize) {
            w.step();
        }
        *self = w;
    }

    /// One step of `next` without its segment.
    #[inline(always)]
    fn step(&mut self) {
        let tn = fmin(fmin(self.t_next[0], self.t_next[1]), self.t_next[2]);
        // Past the exit the walk ends (it would yield the last segment); moving the cell
        // anyway is harmless.
        self.done = self.cross(tn) | (tn >= self.t_exit);
        self.t_cur = tn;
    }

    /// Moves every axis whose crossing time is `tn` to the next cell; true when that leaves
    /// the box. Written as selects; x86-64 builds still branch per axis, which measured about
    /// 3× faster than a branchless blend, one long dependency chain (docs/performance/history.md, fifth round).
    #[inline(always)]
    fn cross(&mut self, tn: T) -> bool {
        let mut leave = false;
        for a in 0..3 {
            let hit = self.t_next[a] == tn;
            let c = self.cell[a] + if hit { self.step[a] } else { 0 };
            leave |= hit & (c == self.out[a]);
            let t = self.plane_time(a, c);
            self.cell[a] = c;
            self.lin += if hit { self.dlin[a] } else { 0 };
            self.t_next[a] = if hit { t } else { self.t_next[a] };
        }
        leave
    }

    /// Crossing time of the far plane of cell `c` along axis `a` (in the walk direction).
    #[inline(always)]
    fn plane_time(&self, a: usize, c: isize) -> T {
        let plane = if self.step[a] > 0 { c + 1 } else { c } + self.base[a];
        (T::c(plane as f64) - self.o[a]) * self.inv[a]
    }
}

impl<T: Real> Iterator for CellWalk<T> {
    type Item = CellSegment<T>;

    #[inline(always)]
    fn next(&mut self) -> Option<CellSegment<T>> {
        if self.done {
            return None;
        }
        let cell = self.cell();
        // The next crossing (every axis whose crossing time equals it advances together). It
        // lies after the current point: the entry's early crossings are passed in `new`, and
        // each later crossing time is that of a farther plane.
        let tn = fmin(fmin(self.t_next[0], self.t_next[1]), self.t_next[2]);
        if tn >= self.t_exit {
            // Last segment: ends exactly at the box exit.
            return Some(self.last_segment(cell));
        }
        if self.cross(tn) {
            // Leaving the box through a face (rounding put it before t_exit).
            return Some(self.last_segment(cell));
        }
        let seg = CellSegment { cell, t0: self.t_cur, t1: tn };
        self.t_cur = tn;
        Some(seg)
    }
}

impl<T: Real> CellWalk<T> {
    /// Ends the walk with the segment of `cell` up to the box exit.
    #[inline(always)]
    fn last_segment(&mut self, cell: [usize; 3]) -> CellSegment<T> {
        self.done = true;
        CellSegment { cell, t0: self.t_cur, t1: fmax(self.t_exit, self.t_cur) }
    }

    /// The part of this walk (over the whole volume's cells, not yet started) inside the
    /// brick of cells `lo..=hi`: the walk moved to where it enters the brick, with the state
    /// walking there would have left (each axis passes the crossings at or before the entry,
    /// the same formula, the same tie rule), then counting cells from `lo` and ending at the
    /// brick's far faces, at the times the whole walk crosses them. So the brick's segments are
    /// the whole walk's segments in the brick, bit for bit. `None` when the ray does not pass
    /// through a cell of the brick (a ray in a face shared with the next brick passes through
    /// that brick's cells: the whole walk's `floor`).
    pub fn into_brick(mut self, lo: [usize; 3], hi: [usize; 3]) -> Option<Self> {
        if self.done {
            return None;
        }
        let (lo, hi) = (lo.map(|x| x as isize), hi.map(|x| x as isize));
        let ends_here = self.t_next.iter().all(|t| t.is_infinite());
        if ends_here && (0..3).any(|a| self.cell[a] < lo[a] || self.cell[a] > hi[a]) {
            return None;
        }
        // The entry: the latest of the crossings into the brick's range, axis by axis.
        let mut t_in = self.t_cur;
        for a in 0..3 {
            let (c, s) = (self.cell[a], self.step[a]);
            if c < lo[a] && s <= 0 || c > hi[a] && s >= 0 {
                return None;
            }
            let entry = if c < lo[a] {
                self.plane_time(a, lo[a] - 1)
            } else if c > hi[a] {
                self.plane_time(a, hi[a] + 1)
            } else {
                continue;
            };
            if entry >= self.t_exit {
                return None;
            }
            t_in = t_in.max(entry);
        }
        // Each axis's cell there: the walk has passed every crossing at or before the entry,
        // so it is the first cell from the current one whose far plane comes after it (far-plane
        // times only grow along the walk): found from the entry point's position and corrected
        // by those times, rather than stepped to, which would cost a ray in the n-th brick
        // along it n bricks' worth of steps.
        for a in 0..3 {
            let s = self.step[a];
            if s == 0 || ends_here {
                // Not moving on this axis, or the walk ends in its current cell (a crossing
                // out of the box at its entry): the cell stays.
                continue;
            }
            let c0 = self.cell[a];
            let p = self.o[a] + t_in * T::c(1.0) / self.inv[a];
            let est = if s > 0 { p.floor() } else { p.ceil() - T::one() }.to_isize().unwrap_or(c0);
            let mut c = if s > 0 { est.clamp(c0, self.last[a]) } else { est.clamp(0, c0) };
            while c != c0 && self.plane_time(a, c - s) > t_in {
                c -= s;
            }
            while self.plane_time(a, c) <= t_in {
                c += s;
                if c == self.out[a] {
                    return None;
                }
            }
            if c < lo[a] || c > hi[a] {
                return None;
            }
            self.cell[a] = c;
            self.t_next[a] = self.plane_time(a, c);
        }
        if t_in >= self.t_exit && t_in > self.t_cur {
            return None;
        }
        if !ends_here {
            for a in 0..3 {
                if self.step[a] != 0 {
                    let far = if self.step[a] > 0 { hi[a] } else { lo[a] };
                    self.t_exit = self.t_exit.min(self.plane_time(a, far));
                }
            }
        }
        self.t_cur = t_in;
        for a in 0..3 {
            self.base[a] += lo[a];
            self.cell[a] -= lo[a];
            self.last[a] = hi[a] - lo[a];
            self.out[a] = out_of(self.last[a], self.step[a]);
        }
        self.lin = 0;
        self.dlin = [0; 3];
        Some(self)
    }

    /// The whole volume's index of this walk's cell 0 ([`CellWalk::into_brick`]).
    #[inline(always)]
    pub fn base(&self) -> [isize; 3] {
        self.base
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn walk(o: [f64; 3], d: [f64; 3], dims: [usize; 3]) -> Vec<CellSegment<f64>> {
        match box_interval(o, d, dims) {
            Some((a, b)) => CellWalk::new(o, d, dims, a, b).collect(),
            None => vec![],
        }
    }

    #[test]
    fn axis_aligned() {
        let s = walk([-1.0, 0.5, 0.5], [1.0, 0.0, 0.0], [4, 2, 2]);
        assert_eq!(s.len(), 3);
        assert_eq!((s[0].t0, s[0].t1, s[0].cell), (1.0, 2.0, [0, 0, 0]));
        assert_eq!((s[2].t0, s[2].t1, s[2].cell), (3.0, 4.0, [2, 0, 0]));
    }

    #[test]
    fn negative_zero_and_reverse() {
        let s = walk([3.5, 0.5, 1.0], [-1.0, -0.0, 0.0], [4, 2, 3]);
        assert_eq!(s.iter().map(|x| x.cell[0]).collect::<Vec<_>>(), vec![2, 1, 0]);
        assert_eq!(s[0].t0, 0.5);
        assert_eq!(s[2].t1, 3.5);
        // y lies on the closed upper face z = 2: still inside, in the last cell.
        let s = walk([-1.0, 0.5, 2.0], [1.0, 0.0, 0.0], [4, 2, 3]);
        assert_eq!(s.len(), 3);
        assert_eq!(s[0].cell[2], 1);
    }

    #[test]
    fn diagonal_through_corners_has_no_zero_segments() {
        let s = walk([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0], [5, 5, 5]);
        assert_eq!(s.len(), 4);
        for (i, seg) in s.iter().enumerate() {
            assert_eq!(seg.cell, [i, i, i]);
            assert_eq!(seg.t1 - seg.t0, 1.0);
        }
    }

    #[test]
    fn misses_and_grazes() {
        assert!(walk([-1.0, 5.0, 0.5], [1.0, 0.0, 0.0], [4, 4, 4]).is_empty());
        // Pointing away.
        assert!(walk([-1.0, 0.5, 0.5], [-1.0, 0.0, 0.0], [4, 4, 4]).is_empty());
        // Touching only the corner (3, 3, 3): a single zero-length segment.
        let s = walk([4.0, 2.0, 3.0], [-1.0, 1.0, 0.0], [4, 4, 4]);
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].t0, s[0].t1);
    }

    #[test]
    fn a_walk_moved_into_a_brick_yields_the_whole_walks_segments_there() {
        // Rays from outside and inside, oblique and along axes, some lying in cell planes (in a
        // face two bricks share), against bricks of one cell to the whole box: the brick's walk
        // gives exactly the whole walk's segments in the brick's cells (zero-length ones aside,
        // which no integrator sees).
        let mut seed = 7u64;
        let mut rnd = move || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let dims = [13, 9, 11];
        let bricks = [([0, 0, 0], [11, 7, 9]), ([3, 2, 4], [6, 5, 4]), ([5, 0, 0], [5, 7, 9]), ([0, 4, 2], [11, 4, 7])];
        let mut checked = 0;
        for i in 0..3000 {
            let mut o: [f64; 3] = std::array::from_fn(|a| -3.0 + rnd() * (dims[a] as f64 + 5.0));
            let mut d: [f64; 3] = std::array::from_fn(|_| rnd() - 0.5);
            if i % 3 == 0 {
                let a = i / 3 % 3;
                d[a] = 0.0;
                o[a] = (rnd() * (dims[a] - 1) as f64).round();
            }
            if i % 7 == 0 {
                d[(i / 7) % 3] = 0.0;
            }
            let Some((t0, t1)) = box_interval(o, d, dims) else { continue };
            let nonzero = |s: &CellSegment<f64>| s.t1 > s.t0;
            let whole: Vec<_> = CellWalk::new(o, d, dims, t0, t1).filter(nonzero).collect();
            for &(lo, hi) in &bricks {
                let inside = |s: &&CellSegment<f64>| (0..3).all(|a| s.cell[a] >= lo[a] && s.cell[a] <= hi[a]);
                let want: Vec<_> = whole.iter().filter(inside).copied().collect();
                let got: Vec<_> = match CellWalk::new(o, d, dims, t0, t1).into_brick(lo, hi) {
                    Some(w) => {
                        let b = w.base();
                        w.filter(nonzero)
                            .map(|s| CellSegment {
                                cell: std::array::from_fn(|a| (s.cell[a] as isize + b[a]) as usize),
                                ..s
                            })
                            .collect()
                    }
                    None => vec![],
                };
                assert_eq!(got, want, "ray {i}: o {o:?}, d {d:?}, brick {lo:?}–{hi:?}");
                checked += usize::from(!want.is_empty());
            }
        }
        assert!(checked > 2000, "{checked}");
    }

    #[test]
    fn starts_inside() {
        let s = walk([1.5, 1.5, 1.5], [0.0, 0.0, 1.0], [4, 4, 4]);
        assert_eq!(s[0].t0, 0.0);
        assert_eq!(s[0].cell, [1, 1, 1]);
        assert_eq!(s.last().map(|x| x.t1), Some(1.5));
    }
}
