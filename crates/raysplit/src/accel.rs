//! Exact empty-space skipping (DESIGN §6.3): a min/max grid of macro-cells (blocks of
//! `BLOCK³` cells) and, per render, which blocks the transfer function leaves empty. A block is
//! empty when σ = 0 on its whole value range; the trilinear interpolant stays inside that
//! range, so such a block neither absorbs nor emits and skipping it changes nothing.

use crate::grid::{Grid, Voxel};
use crate::real::{fmax, fmin, Real};
use crate::tf::TfTable;

/// Cells per block edge. 8³ cells keeps the grid small (1/512 of the cells) while blocks stay
/// fine enough to hug surfaces.
pub const BLOCK: usize = 8;
// A row's block of cells lies in one word of the cell mask.
const _: () = assert!(64 % BLOCK == 0);

/// Min/max of the vertex values of each block (vertices `b·BLOCK ..= b·BLOCK + BLOCK`).
#[derive(Debug, Clone)]
pub struct MacroGrid {
    /// Blocks per axis.
    pub bdims: [usize; 3],
    /// Per block (x fastest): (min, max).
    pub range: Vec<(f64, f64)>,
}

impl MacroGrid {
    /// Builds the grid, one slab of blocks per task: each block's vertex rows are read in
    /// order (boundary vertices once per block that shares them, ~1.4 reads per voxel).
    pub fn build<S: Voxel>(grid: &Grid<'_, S>) -> MacroGrid {
        use rayon::prelude::*;
        let [nx, ny, nz] = grid.dims;
        let bdims = [nx - 1, ny - 1, nz - 1].map(|c| c.div_ceil(BLOCK));
        // Vertices of block b along an axis with n vertices: b·BLOCK ..= min(b·BLOCK + BLOCK, n − 1).
        let span = |b: usize, n: usize| b * BLOCK..=(b * BLOCK + BLOCK).min(n - 1);
        let slab = |bk: usize| {
            let mut r = vec![(f64::INFINITY, f64::NEG_INFINITY); bdims[0] * bdims[1]];
            for k in span(bk, nz) {
                for bj in 0..bdims[1] {
                    for j in span(bj, ny) {
                        let row = &grid.data[nx * (j + ny * k)..nx * (j + ny * k) + nx];
                        for bi in 0..bdims[0] {
                            let (lo, hi) = row[span(bi, nx)].iter().fold(r[bi + bdims[0] * bj], |(l, h), v| {
                                let v = v.to_f64();
                                (fmin(l, v), fmax(h, v))
                            });
                            r[bi + bdims[0] * bj] = (lo, hi);
                        }
                    }
                }
            }
            r
        };
        let slabs: Vec<Vec<(f64, f64)>> = (0..bdims[2]).into_par_iter().map(slab).collect();
        MacroGrid { bdims, range: slabs.concat() }
    }

    /// Which blocks `tf` leaves empty.
    pub fn empty_blocks<T: Real>(&self, tf: &TfTable<T>) -> Vec<bool> {
        self.range.iter().map(|&(lo, hi)| tf.empty_on(T::c(lo), T::c(hi))).collect()
    }

    /// Which blocks contain none of the sorted `values` (for isosurfaces).
    pub fn blocks_without<T: Real>(&self, values: &[T]) -> Vec<bool> {
        self.range
            .iter()
            .map(|&(lo, hi)| {
                let first = values.partition_point(|&v| v.to_f64() < lo);
                first >= values.len() || values[first].to_f64() > hi
            })
            .collect()
    }
}

/// How far a ray leaps from a cell whose surroundings are empty (cells per axis): from a cell
/// with no non-empty cell within `LEAP` cells on any axis, the ray leaves that `(2·LEAP + 1)³`
/// cube in one jump. Measured (narrow peaks, CT head): leaping only there is as fast as leaping
/// the exact distance from every cell at least 4 away, and smaller leaps cost more than they
/// save: a leap costs a few steps' work.
pub const LEAP: usize = 7;

/// Per-cell emptiness as bit sets, one padded row of 64-bit words per (y, z) cell row: bit set
/// when σ = 0 on the cell's corner range, computed with the same arithmetic as the per-cell test
/// of the integrators, so consulting it instead skips the same cells. Beside each cell's bit
/// lies its "far" bit: set when every cell within [`LEAP`] cells on each axis is empty too
/// (cells outside the volume count as empty: a ray leaves the box before reaching them), so a
/// ray there can leap out of that cube. A walk learns both from one running bit index.
#[derive(Debug, Clone)]
pub struct CellMask {
    /// Words per row of 64 cells along x (a row holds twice as many: two bits per cell).
    pub words_per_row: usize,
    /// Cells along y.
    pub ny: usize,
    /// Per row: `2·words_per_row` words, cell `i`'s bit at `2i`, its far bit at `2i + 1`.
    pub bits: Vec<u64>,
    /// The share of the volume's cells whose far bit is set.
    far_share: f64,
}

impl CellMask {
    /// Evaluates `empty(corner_min, corner_max)` for every cell, in parallel over slabs of rows
    /// (cells of the blocks `empty_blocks` leaves empty, in [`MacroGrid::empty_blocks`] order,
    /// are empty without a test); each row first takes the range of the four vertices above
    /// each x (shared by the two cells on either side), so a cell costs two comparisons instead
    /// of fourteen. The far bits are the cell bits eroded by the cube of radius [`LEAP`]:
    /// separable, one axis after the other, each by shifted ANDs of radius 1, 2 and 4 (whose
    /// Minkowski sum is the segment of radius 7), on whole words.
    pub fn build<T: Real, S: Voxel>(
        grid: &Grid<'_, S>,
        empty_blocks: &[bool],
        empty: impl Fn(T, T) -> bool + Sync,
    ) -> CellMask {
        use rayon::prelude::*;
        let [nx, ny, nz] = grid.dims;
        let (cx, cy, cz) = (nx - 1, ny - 1, nz - 1);
        let bdims = [cx, cy, cz].map(|c| c.div_ceil(BLOCK));
        let wpr = cx.div_ceil(64);
        // Cell bits, and the far bits being eroded, each as rows of `wpr` words. One slab of
        // `cy` rows (cells k along z) per task: vertex rows k and k + 1 are paired once per j
        // (per x, the range of the two), and the row of cells j takes the pairs of j and j + 1,
        // so each vertex is read twice (once per slab it bounds) instead of four times.
        let mut cells = vec![0u64; wpr * cy * cz];
        let none = (T::zero(), T::zero());
        cells.par_chunks_mut(wpr * cy).enumerate().for_each_init(
            || (vec![none; nx], vec![none; nx], vec![none; nx]),
            |(below, above, cols), (k, slab)| {
                let pair = |j: usize, out: &mut [(T, T)]| {
                    let (r0, r1) = (nx * (j + ny * k), nx * (j + ny * (k + 1)));
                    let rows = grid.data[r0..r0 + nx].iter().zip(&grid.data[r1..r1 + nx]);
                    for (o, (&a, &b)) in out.iter_mut().zip(rows) {
                        let (a, b) = (a.to_real::<T>(), b.to_real::<T>());
                        *o = (fmin(a, b), fmax(a, b));
                    }
                };
                pair(0, below);
                for (j, words) in slab.chunks_mut(wpr).enumerate() {
                    pair(j + 1, above);
                    for (c, (b, a)) in cols.iter_mut().zip(below.iter().zip(above.iter())) {
                        *c = (fmin(b.0, a.0), fmax(b.1, a.1));
                    }
                    let block_row = bdims[0] * (j / BLOCK + bdims[1] * (k / BLOCK));
                    for bi in 0..bdims[0] {
                        let (i0, i1) = (bi * BLOCK, (bi * BLOCK + BLOCK).min(cx));
                        // A block's cells lie in one word (64 is a multiple of BLOCK).
                        let word = &mut words[i0 / 64];
                        if empty_blocks[block_row + bi] {
                            *word |= ((1u64 << (i1 - i0)) - 1) << (i0 % 64);
                            continue;
                        }
                        for i in i0..i1 {
                            let (lo, hi) = (fmin(cols[i].0, cols[i + 1].0), fmax(cols[i].1, cols[i + 1].1));
                            if empty(lo, hi) {
                                *word |= 1 << (i % 64);
                            }
                        }
                    }
                    // Past the last cell the row counts as empty (for the erosion).
                    if cx % 64 != 0 {
                        words[wpr - 1] |= !0 << (cx % 64);
                    }
                    std::mem::swap(below, above);
                }
            },
        );
        if grid.nan {
            nan_cells(grid, wpr, &mut cells);
        }
        let mut far = cells.clone();
        // Along x, within each row.
        far.par_chunks_mut(wpr).for_each_init(Vec::new, |src, row| {
            for shift in [1, 2, 4] {
                src.clear();
                src.extend_from_slice(row);
                for (w, out) in row.iter_mut().enumerate() {
                    *out &= shifted_word(src, w, shift) & shifted_word(src, w, -shift);
                }
            }
        });
        // Along y and z: AND with the rows `shift` away on either side (row r = j + cy·k is
        // `rows_per` rows from its neighbour along the axis), those outside the volume empty.
        let n_rows = cy * cz;
        let mut src = vec![0u64; far.len()];
        for (rows_per, along) in [(1, cy), (cy, cz)] {
            for shift in [1, 2, 4] {
                src.copy_from_slice(&far);
                let src = &src;
                far.par_chunks_mut(wpr).enumerate().for_each(|(row, out)| {
                    let at = row / rows_per % along;
                    for other in [at.checked_sub(shift), Some(at + shift).filter(|&o| o < along)].into_iter().flatten()
                    {
                        let from = row + other * rows_per - at * rows_per;
                        for (o, &v) in out.iter_mut().zip(&src[wpr * from..wpr * (from + 1)]) {
                            *o &= v;
                        }
                    }
                });
            }
        }
        // The far cells, the padding past each row's last cell left out.
        let last = if cx % 64 == 0 { !0 } else { !(!0u64 << (cx % 64)) };
        let n_far: u64 = far
            .par_chunks(wpr)
            .map(|row| {
                row.iter()
                    .enumerate()
                    .map(|(w, &f)| u64::from((if w + 1 == wpr { f & last } else { f }).count_ones()))
                    .sum::<u64>()
            })
            .sum();
        #[allow(clippy::cast_precision_loss)]
        let far_share = n_far as f64 / (cx * cy * cz).max(1) as f64;
        // Interleaved: cell i's bit at 2i, its far bit at 2i + 1 (one load, or one gather of a
        // lane walk, reads both).
        let mut bits = vec![0u64; 2 * wpr * n_rows];
        bits.par_chunks_mut(2 * wpr).enumerate().for_each(|(row, words)| {
            for w in 0..wpr {
                let (c, f) = (cells[wpr * row + w], far[wpr * row + w]);
                words[2 * w] = spread(c as u32) | spread(f as u32) << 1;
                words[2 * w + 1] = spread((c >> 32) as u32) | spread((f >> 32) as u32) << 1;
            }
        });
        CellMask { words_per_row: wpr, ny: cy, bits, far_share }
    }

    /// The share of the volume's cells whose far bit is set (every cell within [`LEAP`] of them
    /// empty): how much of a walk through it can leap.
    pub fn far_share(&self) -> f64 {
        self.far_share
    }

    /// Bit positions per cell step along x, y, z: bit `Σ cell[a]·strides[a]` is the cell's,
    /// the next bit its far bit.
    pub fn strides(&self) -> [usize; 3] {
        [2, 128 * self.words_per_row, 128 * self.words_per_row * self.ny]
    }
    /// Whether the cell at bit position `pos` (see [`CellMask::strides`]) is empty.
    #[inline(always)]
    pub fn bit(&self, pos: usize) -> bool {
        (self.bits[pos / 64] >> (pos % 64)) & 1 == 1
    }
    /// Whether every cell within [`LEAP`] cells of the one at bit position `pos` is empty.
    #[inline(always)]
    pub fn far_bit(&self, pos: usize) -> bool {
        (self.bits[pos / 64] >> (pos % 64 + 1)) & 1 == 1
    }
    /// Whether `cell` is empty.
    #[inline(always)]
    pub fn get(&self, cell: [usize; 3]) -> bool {
        self.bit(self.pos(cell))
    }
    /// Whether `cell`'s far bit is set.
    #[inline(always)]
    pub fn get_far(&self, cell: [usize; 3]) -> bool {
        self.far_bit(self.pos(cell))
    }
    /// The bit position of `cell` (see [`CellMask::strides`]).
    #[inline(always)]
    fn pos(&self, cell: [usize; 3]) -> usize {
        let [s0, s1, s2] = self.strides();
        cell[0] * s0 + cell[1] * s1 + cell[2] * s2
    }
}

/// `x`'s bit i at bit 2i (the others clear).
fn spread(x: u32) -> u64 {
    let mut v = u64::from(x);
    v = (v | v << 16) & 0x0000_ffff_0000_ffff;
    v = (v | v << 8) & 0x00ff_00ff_00ff_00ff;
    v = (v | v << 4) & 0x0f0f_0f0f_0f0f_0f0f;
    v = (v | v << 2) & 0x3333_3333_3333_3333;
    (v | v << 1) & 0x5555_5555_5555_5555
}

/// Sets the bit of every cell with a NaN corner (missing data: transparent) in `cells`, rows of
/// `wpr` words per (y, z) cell row as in [`CellMask::build`].
fn nan_cells<S: Voxel>(grid: &Grid<'_, S>, wpr: usize, cells: &mut [u64]) {
    use rayon::prelude::*;
    let [nx, ny, _] = grid.dims;
    let cy = ny - 1;
    let nan = |i: usize| grid.data[i].to_f64().is_nan();
    cells.par_chunks_mut(wpr * cy).enumerate().for_each_init(
        || vec![false; nx],
        |cols, (k, slab)| {
            for (j, words) in slab.chunks_mut(wpr).enumerate() {
                // Per x: a NaN among the four vertices (j, k), (j + 1, k), (j, k + 1), (j + 1, k + 1).
                for (x, col) in cols.iter_mut().enumerate() {
                    let at = |jj: usize, kk: usize| nan(x + nx * (jj + ny * kk));
                    *col = at(j, k) || at(j + 1, k) || at(j, k + 1) || at(j + 1, k + 1);
                }
                for i in 0..nx - 1 {
                    if cols[i] || cols[i + 1] {
                        words[i / 64] |= 1 << (i % 64);
                    }
                }
            }
        },
    );
}

/// Word `w` of the bit row `src` moved so that bit `i` holds the row's bit `i + shift` (bits
/// past either end read as set: outside the volume is empty).
#[inline]
fn shifted_word(src: &[u64], w: usize, shift: isize) -> u64 {
    let word = |i: isize| if i >= 0 && (i as usize) < src.len() { src[i as usize] } else { !0 };
    let (q, r) = (shift.div_euclid(64), shift.rem_euclid(64) as u32);
    let (lo, hi) = (word(w as isize + q), word(w as isize + q + 1));
    if r == 0 {
        lo
    } else {
        (lo >> r) | (hi << (64 - r))
    }
}

/// What a volume keeps of its cell masks between renders: the last mask built, and the work
/// renders without one have done (ski rental, see [`crate::Volume`]'s `cell_mask`).
#[derive(Default)]
pub(crate) struct MaskCache(std::sync::Mutex<MaskState>);

#[derive(Default)]
struct MaskState {
    /// The last mask built, with the key of the emptiness test it holds.
    kept: Option<(Vec<u64>, std::sync::Arc<CellMask>)>,
    /// For a test without a mask: how many empty cells its renders have tested by their
    /// corners so far, the work a mask would have saved.
    owed: Option<(Vec<u64>, u64)>,
}

impl MaskState {
    /// The kept mask, when it holds test `key`.
    fn kept_for(&self, key: &[u64]) -> Option<std::sync::Arc<CellMask>> {
        self.kept.as_ref().filter(|(k, _)| k == key).map(|(_, m)| std::sync::Arc::clone(m))
    }
}

impl MaskCache {
    /// The kept mask when `key` matches; else, when building pays (`pays`, or earlier renders
    /// of a volume of `cells` cells owe half as many corner tests), built by `build` and kept.
    pub(crate) fn get_or_build(
        &self,
        cells: u64,
        key: Vec<u64>,
        pays: bool,
        build: impl FnOnce() -> CellMask,
    ) -> Option<std::sync::Arc<CellMask>> {
        let mut pays = pays;
        if let Ok(cache) = self.0.lock() {
            if let Some(m) = cache.kept_for(&key) {
                return Some(m);
            }
            pays |= cache.owed.as_ref().is_some_and(|(k, n)| *k == key && n.saturating_mul(2) >= cells);
        }
        pays.then(|| self.keep(key, build()))
    }

    /// The kept mask when `key` matches, else the one `build` makes, kept.
    pub(crate) fn kept_or_build(&self, key: Vec<u64>, build: impl FnOnce() -> CellMask) -> std::sync::Arc<CellMask> {
        if let Some(m) = self.0.lock().ok().and_then(|cache| cache.kept_for(&key)) {
            return m;
        }
        self.keep(key, build())
    }

    /// Keeps `mask` as the one of test `key` (what renders without one owed is paid).
    fn keep(&self, key: Vec<u64>, mask: CellMask) -> std::sync::Arc<CellMask> {
        let m = std::sync::Arc::new(mask);
        if let Ok(mut cache) = self.0.lock() {
            cache.kept = Some((key, std::sync::Arc::clone(&m)));
            cache.owed = None;
        }
        m
    }

    /// Adds `n` empty cells tested by their corners to what renders with test `key` owe.
    pub(crate) fn owe(&self, key: Vec<u64>, n: u64) {
        if let Ok(mut cache) = self.0.lock() {
            match cache.owed.as_mut() {
                Some((k, total)) if *k == key => *total = total.saturating_add(n),
                _ => cache.owed = Some((key, n)),
            }
        }
    }

    /// Whether a mask is kept.
    #[cfg(test)]
    pub(crate) fn holds_one(&self) -> bool {
        self.0.lock().is_ok_and(|c| c.kept.is_some())
    }
}

/// Per-render empty space: blocks to jump over and cells to skip.
#[derive(Debug, Clone, Copy)]
pub struct EmptySpace<'a> {
    /// Blocks per axis.
    pub bdims: [usize; 3],
    /// Per block: nothing to integrate there.
    pub empty: &'a [bool],
    /// Per cell: nothing to integrate there (built only when enough rays share it).
    pub cells: Option<&'a CellMask>,
}

impl EmptySpace<'_> {
    /// Whether the block holding `cell` is empty.
    #[inline(always)]
    pub fn is_empty(&self, cell: [usize; 3]) -> bool {
        let b = [cell[0] / BLOCK, cell[1] / BLOCK, cell[2] / BLOCK];
        self.empty[b[0] + self.bdims[0] * (b[1] + self.bdims[1] * b[2])]
    }
}

/// A [`CellWalk`](crate::traversal::CellWalk) that jumps over empty blocks: it yields the same
/// segments as the plain walk minus those in empty blocks, bit for bit.
#[derive(Debug, Clone, Copy)]
pub struct SkippingWalk<'a, T> {
    walk: crate::traversal::CellWalk<T>,
    empty: Option<EmptySpace<'a>>,
    /// Leaps out of empty cubes so far (`render::vector_leaps` counts the vector path's).
    leaps: u32,
}

impl<'a, T: Real> SkippingWalk<'a, T> {
    /// Wraps `walk`; with `empty = None` it is the plain walk.
    #[inline]
    pub fn new(walk: crate::traversal::CellWalk<T>, empty: Option<EmptySpace<'a>>) -> Self {
        let walk = match empty.and_then(|e| e.cells) {
            Some(m) => walk.with_strides(m.strides()),
            None => walk,
        };
        SkippingWalk { walk, empty, leaps: 0 }
    }

    /// The walk's state: where the next segment starts.
    #[inline(always)]
    pub(crate) fn walk(&self) -> &crate::traversal::CellWalk<T> {
        &self.walk
    }

    /// How many times it leapt out of an empty cube.
    #[inline(always)]
    pub(crate) fn leaps(&self) -> u32 {
        self.leaps
    }
}

impl<T: Real> Iterator for SkippingWalk<'_, T> {
    type Item = crate::traversal::CellSegment<T>;

    #[inline(always)]
    fn next(&mut self) -> Option<Self::Item> {
        let Some(es) = self.empty else { return self.walk.next() };
        if let Some(m) = es.cells {
            // Most steps land in cells the mask marks empty: step over those by the walk's
            // running bit index, and leap out of the empty cube around those far from any
            // other.
            loop {
                self.walk.step_while(|pos| m.bit(pos) && !m.far_bit(pos));
                if self.walk.is_done() {
                    return None;
                }
                if !m.bit(self.walk.lin()) {
                    return self.walk.next();
                }
                self.leaps += 1;
                if !self.walk.skip_around(LEAP) {
                    return None;
                }
            }
        }
        // Without a cell mask only whole blocks are skipped.
        while es.is_empty(self.walk.cell()) {
            if !self.walk.skip_block(BLOCK) {
                return None;
            }
        }
        self.walk.next()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cell_mask_holds_each_cells_test_and_far_bits() {
        // Sides that are not multiples of the block nor of a word, one of them shorter than
        // the leap. A ramp along x with noise: some cells' ranges meet the band, some do not;
        // and rare hot vertices far from the band, each making its 8 cells non-empty, so that
        // distances to the nearest non-empty cell vary along every axis.
        for dims in [[70, 31, 27], [40, 20, 5]] {
            let mut x = 0.141_421_f64;
            let data: Vec<u16> = (0..dims[0] * dims[1] * dims[2])
                .map(|n| {
                    x = (x * 9301.0 + 0.49297).fract();
                    let ramp = ((n % dims[0]) * 13 % 600) as u16 + (x * 40.0) as u16;
                    if x > 0.9995 {
                        450
                    } else if ramp > 400 {
                        ramp + 200
                    } else {
                        ramp
                    }
                })
                .collect();
            let grid = Grid { data: &data[..], dims, nan: false };
            // Empty where the range misses [420, 480]: a cell's full corner range decides.
            let test = |lo: f32, hi: f32| hi < 420.0 || lo > 480.0;
            // Blocks 1 and 6 along x (cells 8..16 and 48..56) given as empty.
            let bx = (dims[0] - 1).div_ceil(BLOCK);
            let blocks: Vec<bool> = (0..bx * (dims[1] - 1).div_ceil(BLOCK) * (dims[2] - 1).div_ceil(BLOCK))
                .map(|b| b % bx == 1 || b % bx == 6)
                .collect();
            let m = CellMask::build::<f32, _>(&grid, &blocks, test);
            let cdims = dims.map(|n| n - 1);
            let cells: Vec<[usize; 3]> = (0..cdims[2])
                .flat_map(|k| (0..cdims[1]).flat_map(move |j| (0..cdims[0]).map(move |i| [i, j, k])))
                .collect();
            // By definition: not empty when the corner range meets the band outside an empty block.
            let full = |c: [usize; 3]| {
                let v = grid.corners::<f32>(c);
                let lo = v.iter().copied().fold(f32::INFINITY, f32::min);
                let hi = v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                !test(lo, hi)
                    && !blocks[c[0] / BLOCK + bx * (c[1] / BLOCK + (dims[1] - 1).div_ceil(BLOCK) * (c[2] / BLOCK))]
            };
            let full_cells: Vec<[usize; 3]> = cells.iter().copied().filter(|&c| full(c)).collect();
            let [sx, sy, sz] = m.strides();
            let mut seen = [[0usize; 2]; 3];
            for &c in &cells {
                // The chessboard distance to the nearest such cell.
                let dist = full_cells
                    .iter()
                    .map(|f| (0..3).map(|a| c[a].abs_diff(f[a])).max().unwrap_or(0))
                    .min()
                    .unwrap_or(usize::MAX);
                let pos = c[0] * sx + c[1] * sy + c[2] * sz;
                assert_eq!(m.get(c), dist > 0, "cell {c:?}");
                assert_eq!(m.bit(pos), dist > 0, "cell {c:?} by position");
                assert_eq!(m.get_far(c), dist > LEAP, "far bit of cell {c:?} (distance {dist})");
                assert_eq!(m.far_bit(pos), dist > LEAP, "far bit of cell {c:?} by position");
                let class = if dist == 0 {
                    0
                } else if dist <= LEAP {
                    1
                } else {
                    2
                };
                seen[class][usize::from(c[0] % 64 == 63 || c[0] % 64 == 0)] += 1;
            }
            #[allow(clippy::cast_precision_loss)]
            let far_share = seen[2].iter().sum::<usize>() as f64 / cells.len() as f64;
            assert!(
                (m.far_share() - far_share).abs() < 1e-12,
                "{dims:?}: far share {} against {far_share}",
                m.far_share()
            );
            // Each outcome occurs, and empty and far cells at the words' ends (of rows longer than one).
            let ends = dims[0] < 66 || (seen[1][1] > 0 && seen[2][1] > 0);
            assert!(seen.iter().all(|c| c[0] > 0) && ends, "{dims:?}: {seen:?}");
        }
    }

    #[test]
    fn skipping_walk_yields_the_walks_non_empty_cells_bit_for_bit() {
        // Sparse hot vertices in a dark volume (each makes its eight cells non-empty), so that
        // most rays leap, and many pass a non-empty cell just outside a leap's cube (a cube
        // one cell too large skips it). The walk over the mask must yield exactly the plain
        // walk's segments in non-empty cells, bit for bit.
        use crate::traversal::{box_interval, CellWalk};
        let dims = [61, 47, 53];
        let mut x = 0.412_731_f64;
        let mut next = move || {
            x = (x * 9301.0 + 0.49297).fract();
            x
        };
        let data: Vec<u8> = (0..dims[0] * dims[1] * dims[2]).map(|_| if next() > 0.9998 { 200 } else { 0 }).collect();
        let hot: Vec<[f64; 3]> = (0..data.len())
            .filter(|&n| data[n] > 0)
            .map(|n| [n % dims[0], n / dims[0] % dims[1], n / (dims[0] * dims[1])].map(|c| c as f64))
            .collect();
        let grid = Grid { data: &data[..], dims, nan: false };
        let blocks = vec![false; (0..3).map(|a| (dims[a] - 1).div_ceil(BLOCK)).product()];
        let m = CellMask::build::<f64, _>(&grid, &blocks, |_, hi| hi < 100.0);
        let es = EmptySpace { bdims: [0; 3], empty: &[], cells: Some(&m) };
        let (mut leaps, mut found) = (0, 0);
        for i in 0..4000 {
            // Aimed within 10 cells of a hot vertex, from any direction.
            let h = hot[i % hot.len()];
            let target = h.map(|c| c + 20.0 * next() - 10.0);
            let d = [next() - 0.5, next() - 0.5, next() - 0.5];
            let o = std::array::from_fn(|a| target[a] - 150.0 * d[a]);
            let Some((t0, t1)) = box_interval(o, d, dims) else { continue };
            let want: Vec<_> = CellWalk::new(o, d, dims, t0, t1).filter(|s| !m.get(s.cell)).collect();
            let mut walk = SkippingWalk::new(CellWalk::new(o, d, dims, t0, t1), Some(es));
            let got: Vec<_> = walk.by_ref().collect();
            assert_eq!(got, want, "ray {o:?} + t {d:?}");
            leaps += walk.leaps();
            found += want.len();
        }
        assert!(leaps > 5_000 && found > 300, "{leaps} leaps, {found} non-empty segments: too thin");
    }

    #[test]
    fn cell_mask_marks_cells_with_a_nan_corner_empty() {
        // Rows longer than a word, scattered NaN vertices (on the faces too); the test itself
        // calls nothing empty, so exactly the cells with a NaN corner are marked. The macro grid
        // ignores NaN.
        let dims = [70, 9, 6];
        let mut x = 0.271_828_f64;
        let data: Vec<f32> = (0..dims[0] * dims[1] * dims[2])
            .map(|_| {
                x = (x * 9301.0 + 0.49297).fract();
                if x < 0.01 {
                    f32::NAN
                } else {
                    x as f32
                }
            })
            .collect();
        let grid = Grid { data: &data[..], dims, nan: true };
        let blocks = vec![false; (0..3).map(|a| (dims[a] - 1).div_ceil(BLOCK)).product()];
        let m = CellMask::build::<f64, _>(&grid, &blocks, |_, _| false);
        let mut marked = 0;
        for k in 0..dims[2] - 1 {
            for j in 0..dims[1] - 1 {
                for i in 0..dims[0] - 1 {
                    let nan = grid.corners::<f64>([i, j, k]).iter().any(|c| c.is_nan());
                    assert_eq!(m.get([i, j, k]), nan, "cell {i} {j} {k}");
                    marked += usize::from(nan);
                }
            }
        }
        assert!(marked > 50, "{marked} cells with a NaN corner");
        let mg = MacroGrid::build(&grid);
        assert!(mg.range.iter().all(|r| r.0.is_finite() && r.1.is_finite()), "NaN in the macro grid");
    }

    #[test]
    fn macro_grid_holds_each_blocks_vertex_range() {
        // Sides that are not multiples of the block, one of them a single block.
        let dims = [19, 6, 27];
        let mut x = 0.577_215_f64;
        let data: Vec<f32> = (0..dims[0] * dims[1] * dims[2])
            .map(|_| {
                x = (x * 9301.0 + 0.49297).fract();
                (x * 200.0 - 100.0) as f32
            })
            .collect();
        let grid = Grid { data: &data[..], dims, nan: false };
        let mg = MacroGrid::build(&grid);
        assert_eq!(mg.bdims, [3, 1, 4]);
        for bk in 0..mg.bdims[2] {
            for bj in 0..mg.bdims[1] {
                for bi in 0..mg.bdims[0] {
                    // By definition: every vertex of every cell of the block.
                    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
                    for k in bk * BLOCK..((bk + 1) * BLOCK).min(dims[2] - 1) {
                        for j in bj * BLOCK..((bj + 1) * BLOCK).min(dims[1] - 1) {
                            for i in bi * BLOCK..((bi + 1) * BLOCK).min(dims[0] - 1) {
                                for c in grid.corners::<f64>([i, j, k]) {
                                    lo = lo.min(c);
                                    hi = hi.max(c);
                                }
                            }
                        }
                    }
                    assert_eq!(mg.range[bi + mg.bdims[0] * (bj + mg.bdims[1] * bk)], (lo, hi), "block {bi} {bj} {bk}");
                }
            }
        }
    }
}
