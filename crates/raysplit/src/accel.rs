//! Exact empty-space skipping (DESIGN §6.3): a min/max grid of macro-cells (blocks of
//! `BLOCK³` cells) and, per render, which blocks the transfer function leaves empty. A block is
//! empty when σ = 0 on its whole value range; the trilinear interpolant stays inside that
//! range, so such a block neither absorbs nor emits and skipping it changes nothing.

use crate::real::{fmax, fmin, Real};
use crate::tf::TfTable;
use crate::volume::{Grid, Voxel};

/// Cells per block edge. 8³ cells keeps the grid small (1/512 of the cells) while blocks stay
/// fine enough to hug surfaces.
pub const BLOCK: usize = 8;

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

/// Per-cell emptiness as bit sets, one padded row of 64-bit words per (y, z) cell row: bit set
/// when σ = 0 on the cell's corner range, computed with the same arithmetic as the per-cell test
/// of the integrators, so consulting it instead skips the same cells. Beside each row lie the
/// same cells' bits of "the block is empty" (set cells only), so a walk learns both from one
/// running bit index.
#[derive(Debug, Clone)]
pub struct CellMask {
    /// Words per row of cells along x (of each of the two bit sets).
    pub words_per_row: usize,
    /// Cells along y.
    pub ny: usize,
    /// Per row: `words_per_row` words of cell bits, then as many of block bits.
    pub bits: Vec<u64>,
}

impl CellMask {
    /// Evaluates `empty(corner_min, corner_max)` for every cell, in parallel over rows, and
    /// marks the cells of the blocks `empty_blocks` leaves empty ([`MacroGrid::empty_blocks`]
    /// order); those cells are empty too. Each row first takes the range of the four vertices
    /// above each x (shared by the two cells on either side), so a cell costs two comparisons
    /// instead of fourteen.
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
        let mut bits = vec![0u64; 2 * wpr * cy * cz];
        bits.par_chunks_mut(2 * wpr).enumerate().for_each_init(
            || vec![(T::zero(), T::zero()); nx],
            |cols, (row, words)| {
                let (j, k) = (row % cy, row / cy);
                let (cells, blocks) = words.split_at_mut(wpr);
                let rows = [(j, k), (j + 1, k), (j, k + 1), (j + 1, k + 1)].map(|(j, k)| nx * (j + ny * k));
                for (i, col) in cols.iter_mut().enumerate() {
                    let v = rows.map(|r| grid.data[r + i].to_real::<T>());
                    *col = (fmin(fmin(v[0], v[1]), fmin(v[2], v[3])), fmax(fmax(v[0], v[1]), fmax(v[2], v[3])));
                }
                let block_row = bdims[0] * (j / BLOCK + bdims[1] * (k / BLOCK));
                for i in 0..cx {
                    let bit = 1 << (i % 64);
                    if empty_blocks[block_row + i / BLOCK] {
                        blocks[i / 64] |= bit;
                        cells[i / 64] |= bit;
                        continue;
                    }
                    let (lo, hi) = (fmin(cols[i].0, cols[i + 1].0), fmax(cols[i].1, cols[i + 1].1));
                    if empty(lo, hi) {
                        cells[i / 64] |= bit;
                    }
                }
            },
        );
        CellMask { words_per_row: wpr, ny: cy, bits }
    }

    /// Bit positions per cell step along x, y, z: bit `Σ cell[a]·strides[a]` is the cell's.
    pub fn strides(&self) -> [usize; 3] {
        [1, 128 * self.words_per_row, 128 * self.words_per_row * self.ny]
    }
    /// Whether the cell at bit position `pos` (see [`CellMask::strides`]) is empty.
    #[inline(always)]
    pub fn bit(&self, pos: usize) -> bool {
        (self.bits[pos / 64] >> (pos % 64)) & 1 == 1
    }
    /// Whether the block of the cell at bit position `pos` is empty.
    #[inline(always)]
    pub fn block_bit(&self, pos: usize) -> bool {
        (self.bits[pos / 64 + self.words_per_row] >> (pos % 64)) & 1 == 1
    }
    /// Whether `cell` is empty.
    #[inline(always)]
    pub fn get(&self, cell: [usize; 3]) -> bool {
        let [s0, s1, s2] = self.strides();
        self.bit(cell[0] * s0 + cell[1] * s1 + cell[2] * s2)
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
}

impl<'a, T: Real> SkippingWalk<'a, T> {
    /// Wraps `walk`; with `empty = None` it is the plain walk.
    #[inline]
    pub fn new(walk: crate::traversal::CellWalk<T>, empty: Option<EmptySpace<'a>>) -> Self {
        let walk = match empty.and_then(|e| e.cells) {
            Some(m) => walk.with_strides(m.strides()),
            None => walk,
        };
        SkippingWalk { walk, empty }
    }
}

impl<T: Real> Iterator for SkippingWalk<'_, T> {
    type Item = crate::traversal::CellSegment<T>;

    #[inline(always)]
    fn next(&mut self) -> Option<Self::Item> {
        let Some(es) = self.empty else { return self.walk.next() };
        if let Some(m) = es.cells {
            // Most steps land in cells the mask marks empty (a cell in an empty block is
            // masked too): test the mask first, by the walk's running bit index, and the
            // block, to jump over it, only then.
            loop {
                if self.walk.is_done() {
                    return None;
                }
                let pos = self.walk.lin();
                if !m.bit(pos) {
                    return self.walk.next();
                }
                if m.block_bit(pos) {
                    if !self.walk.skip_block(BLOCK) {
                        return None;
                    }
                } else {
                    self.walk.next()?;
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
    fn cell_mask_holds_each_cells_test() {
        let dims = [70, 5, 4];
        let mut x = 0.141_421_f64;
        // A ramp along x with noise: some cells' ranges meet the band, some do not.
        let data: Vec<u16> = (0..dims[0] * dims[1] * dims[2])
            .map(|n| {
                x = (x * 9301.0 + 0.49297).fract();
                ((n % dims[0]) * 13) as u16 + (x * 40.0) as u16
            })
            .collect();
        let grid = Grid { data: &data[..], dims };
        // Empty where the range misses [420, 480]: a cell's full corner range decides.
        let test = |lo: f32, hi: f32| hi < 420.0 || lo > 480.0;
        // 9 × 1 × 1 blocks; blocks 1 and 6 (cells 8..16 and 48..56 along x) given as empty.
        let blocks: Vec<bool> = (0..9).map(|b| b == 1 || b == 6).collect();
        let m = CellMask::build::<f32, _>(&grid, &blocks, test);
        let [sx, sy, sz] = m.strides();
        let mut n_empty = 0;
        for k in 0..dims[2] - 1 {
            for j in 0..dims[1] - 1 {
                for i in 0..dims[0] - 1 {
                    let c = grid.corners::<f32>([i, j, k]);
                    let lo = c.iter().copied().fold(f32::INFINITY, f32::min);
                    let hi = c.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let in_empty_block = blocks[i / BLOCK];
                    let pos = i * sx + j * sy + k * sz;
                    assert_eq!(m.get([i, j, k]), test(lo, hi) || in_empty_block, "cell {i} {j} {k}");
                    assert_eq!(m.bit(pos), m.get([i, j, k]), "cell {i} {j} {k} by position");
                    assert_eq!(m.block_bit(pos), in_empty_block, "block of cell {i} {j} {k}");
                    n_empty += usize::from(test(lo, hi) && !in_empty_block);
                }
            }
        }
        assert!(n_empty > 10 && n_empty < 69 * 4 * 3 - 10, "{n_empty} empty: a test of both outcomes");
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
        let grid = Grid { data: &data[..], dims };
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
