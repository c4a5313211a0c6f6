//! The back end in lanes, written once over [`Lanes`]: one ray per lane, its pieces' split
//! points, segments, compositing and early termination, as `SplitRay::feed` does, operation
//! for operation. Instantiated per instruction set by the entry points in `x86/mod.rs`.

use super::lanes::{op, Lanes};
use super::{Pieces, TfLanes, VectorSplit};
use crate::integrate::{by_parts_adaptive, SegmentSigma, SplitRay};

/// Lane masks over `N` registers: bit `8·b + l` is lane `l` of register `b`.
type M = u32;

/// Register `b`'s eight bits of `m`.
#[inline(always)]
fn part(m: M, b: usize) -> u8 {
    (m >> (8 * b)) as u8
}

/// A lane mask over `N` registers as the set holds it (AVX-512: mask registers; AVX2 and
/// NEON: vectors), so compares feed blends without passing through the bits of an integer
/// (on AVX2 and NEON each pass costs a movemask one way and a broadcast and shifts back).
#[derive(Clone, Copy)]
struct K<S: Lanes, const N: usize>([S::K; N]);

impl<S: Lanes, const N: usize> K<S, N> {
    /// The lanes of the bits of `m`.
    #[inline(always)]
    unsafe fn of(m: M) -> Self {
        let mut r = [S::k_of(0); N];
        for (b, k) in r.iter_mut().enumerate() {
            *k = S::k_of(part(m, b));
        }
        K(r)
    }
    #[inline(always)]
    unsafe fn bits(self) -> M {
        let mut m = 0;
        for b in 0..N {
            m |= M::from(S::k_bits(self.0[b])) << (8 * b);
        }
        m
    }
    #[inline(always)]
    unsafe fn any(self) -> bool {
        self.bits() != 0
    }
    /// Every lane.
    #[inline(always)]
    unsafe fn all() -> Self {
        K([S::k_of(0xff); N])
    }
    #[inline(always)]
    unsafe fn not(self) -> Self {
        Self::all().andnot(self)
    }
    /// `self != o` per lane.
    #[inline(always)]
    unsafe fn xor(self, o: Self) -> Self {
        self.or(o).andnot(self.and(o))
    }
}

// The operators of masks. A `K` exists only where `S`'s features are present (every one is
// made by the set's own operations inside a kernel that `S`'s entry point runs), so its
// operations, the set's, may run.
impl<S: Lanes, const N: usize> std::ops::BitAnd for K<S, N> {
    type Output = Self;
    #[inline(always)]
    fn bitand(self, o: Self) -> Self {
        unsafe { self.and(o) }
    }
}
impl<S: Lanes, const N: usize> std::ops::BitOr for K<S, N> {
    type Output = Self;
    #[inline(always)]
    fn bitor(self, o: Self) -> Self {
        unsafe { self.or(o) }
    }
}
impl<S: Lanes, const N: usize> std::ops::BitXor for K<S, N> {
    type Output = Self;
    #[inline(always)]
    fn bitxor(self, o: Self) -> Self {
        unsafe { self.xor(o) }
    }
}
impl<S: Lanes, const N: usize> std::ops::BitAndAssign for K<S, N> {
    #[inline(always)]
    fn bitand_assign(&mut self, o: Self) {
        *self = *self & o;
    }
}
impl<S: Lanes, const N: usize> std::ops::BitOrAssign for K<S, N> {
    #[inline(always)]
    fn bitor_assign(&mut self, o: Self) {
        *self = *self | o;
    }
}
impl<S: Lanes, const N: usize> std::ops::Not for K<S, N> {
    type Output = Self;
    #[inline(always)]
    fn not(self) -> Self {
        unsafe { K::not(self) }
    }
}

/// `N` sets of eight f64 lanes worked as one vector of `8·N` lanes (the back end's sets of
/// lanes, interleaved). Each operation is the lane type's on each set, so a lane's arithmetic
/// is that of one set's.
#[derive(Clone, Copy)]
struct F<S: Lanes, const N: usize>([S::F; N]);
/// `N` sets of i64 lanes (as [`F`]).
#[derive(Clone, Copy)]
struct I<S: Lanes, const N: usize>([S::I; N]);

/// The binary operations of [`F`] and [`I`], each the lane type's on each set.
macro_rules! binary {
    ($t:ident; $($name:ident => $op:ident),*) => {
        impl<S: Lanes, const N: usize> $t<S, N> {
            $(
                #[inline(always)]
                unsafe fn $name(self, o: Self) -> Self {
                    let mut r = self;
                    for b in 0..N {
                        r.0[b] = S::$op(self.0[b], o.0[b]);
                    }
                    r
                }
            )*
        }
    };
}

binary!(F; add => add, sub => sub, mul => mul, div => div, min => min, max => max);
binary!(I; add => add_i, sub => sub_i, max => max_i);
// `andnot`: `self & !o`.
binary!(K; and => k_and, or => k_or, andnot => k_andnot);

impl<S: Lanes, const N: usize> F<S, N> {
    #[inline(always)]
    unsafe fn splat(x: f64) -> Self {
        F([S::splat(x); N])
    }
    /// `self OP o` per lane.
    #[inline(always)]
    unsafe fn cmp<const OP: i32>(self, o: Self) -> K<S, N> {
        let mut m = K::<S, N>::all();
        for b in 0..N {
            m.0[b] = S::cmp_k::<OP>(self.0[b], o.0[b]);
        }
        m
    }
    /// `a` in the lanes of `m`, `self` elsewhere.
    #[inline(always)]
    unsafe fn select(self, m: K<S, N>, a: Self) -> Self {
        let mut r = self;
        for b in 0..N {
            r.0[b] = S::select_k(self.0[b], m.0[b], a.0[b]);
        }
        r
    }
    /// `self` in the lanes of `m`, zero elsewhere.
    #[inline(always)]
    unsafe fn keep(self, m: K<S, N>) -> Self {
        Self::splat(0.0).select(m, self)
    }
    #[inline(always)]
    unsafe fn abs(self) -> Self {
        let mut r = self;
        for b in 0..N {
            r.0[b] = S::abs(self.0[b]);
        }
        r
    }
    #[inline(always)]
    unsafe fn neg(self) -> Self {
        let mut r = self;
        for b in 0..N {
            r.0[b] = S::neg(self.0[b]);
        }
        r
    }
    #[inline(always)]
    unsafe fn load(p: &[f64; MAX_LANES]) -> Self {
        let mut r = Self::splat(0.0);
        for b in 0..N {
            r.0[b] = S::load(p.as_ptr().add(8 * b));
        }
        r
    }
    #[inline(always)]
    unsafe fn store(self, p: &mut [f64; MAX_LANES]) {
        for b in 0..N {
            S::store(p.as_mut_ptr().add(8 * b), self.0[b]);
        }
    }
    #[inline(always)]
    unsafe fn store_masked(self, p: &mut [f64; MAX_LANES], m: M) {
        for b in 0..N {
            S::store_masked(p.as_mut_ptr().add(8 * b), part(m, b), self.0[b]);
        }
    }
}

impl<S: Lanes, const N: usize> I<S, N> {
    #[inline(always)]
    unsafe fn splat(x: i64) -> Self {
        I([S::splat_i(x); N])
    }
    #[inline(always)]
    unsafe fn gt(self, o: Self) -> K<S, N> {
        let mut m = K::<S, N>::all();
        for b in 0..N {
            m.0[b] = S::gt_k(self.0[b], o.0[b]);
        }
        m
    }
    #[inline(always)]
    unsafe fn eq(self, o: Self) -> K<S, N> {
        let mut m = K::<S, N>::all();
        for b in 0..N {
            m.0[b] = S::eq_k(self.0[b], o.0[b]);
        }
        m
    }
    #[inline(always)]
    unsafe fn le(self, o: Self) -> K<S, N> {
        self.gt(o).not()
    }
    #[inline(always)]
    unsafe fn lt(self, o: Self) -> K<S, N> {
        o.gt(self)
    }
    #[inline(always)]
    unsafe fn ge(self, o: Self) -> K<S, N> {
        o.gt(self).not()
    }
    #[inline(always)]
    unsafe fn select(self, m: K<S, N>, a: Self) -> Self {
        let mut r = self;
        for b in 0..N {
            r.0[b] = S::select_ik(self.0[b], m.0[b], a.0[b]);
        }
        r
    }
    #[inline(always)]
    unsafe fn keep(self, m: K<S, N>) -> Self {
        Self::splat(0).select(m, self)
    }
    #[inline(always)]
    unsafe fn load(p: &[i64; MAX_LANES]) -> Self {
        let mut r = Self::splat(0);
        for b in 0..N {
            r.0[b] = S::load_i(p.as_ptr().add(8 * b));
        }
        r
    }
    #[inline(always)]
    unsafe fn store(self, p: &mut [i64; MAX_LANES]) {
        for b in 0..N {
            S::store_i(p.as_mut_ptr().add(8 * b), self.0[b]);
        }
    }
}

/// `table[i]` per lane (`i` taken modulo 16).
#[inline(always)]
unsafe fn perm<S: Lanes, const N: usize>(table: &[f64; 16], i: I<S, N>) -> F<S, N> {
    let mut r = F::<S, N>::splat(0.0);
    for b in 0..N {
        r.0[b] = S::table16(table, i.0[b]);
    }
    r
}

/// `Σ_j [d_j ≤ v]` (`le`) or `Σ_j [d_j < v]` per lane: `count_le` / `count_lt`. The compares'
/// masks stay as the set holds them (on AVX2 and NEON a bit mask would be expanded back
/// into a vector for every point's increment).
#[inline(always)]
unsafe fn count<S: Lanes, const N: usize>(d: &[f64], v: F<S, N>, le: bool) -> I<S, N> {
    let one = S::splat_i(1);
    let mut n = I::<S, N>::splat(0);
    for &x in d {
        let x = S::splat(x);
        for b in 0..N {
            let k = if le { S::cmp_k::<{ op::LE }>(x, v.0[b]) } else { S::cmp_k::<{ op::LT }>(x, v.0[b]) };
            n.0[b] = S::select_ik(n.0[b], k, S::add_i(n.0[b], one));
        }
    }
    n
}

/// `eval3` per lane.
#[inline(always)]
unsafe fn eval3v<S: Lanes, const N: usize>(c: &[F<S, N>; 4], t: F<S, N>) -> F<S, N> {
    c[3].mul(t).add(c[2]).mul(t).add(c[1]).mul(t).add(c[0])
}

/// `deriv3` per lane: `(3·c₃·t + 2·c₂)·t + c₁`.
#[inline(always)]
unsafe fn deriv3v<S: Lanes, const N: usize>(c: &[F<S, N>; 4], t: F<S, N>) -> F<S, N> {
    let (two, three) = (F::<S, N>::splat(2.0), F::<S, N>::splat(3.0));
    three.mul(c[3]).mul(t).add(two.mul(c[2])).mul(t).add(c[1])
}

/// `RootStop::accepts` per lane.
#[inline(always)]
unsafe fn accepts<S: Lanes, const N: usize>(
    a: F<S, N>,
    rho_max: F<S, N>,
    v2: F<S, N>,
    rho: F<S, N>,
    dx: F<S, N>,
    df: F<S, N>,
) -> K<S, N> {
    let adf = df.abs();
    let c16 = F::<S, N>::splat(16.0).mul(v2);
    let c4 = F::<S, N>::splat(4.0).mul(v2);
    rho.mul(rho).cmp::<{ op::LE }>(a.mul(adf))
        & rho.cmp::<{ op::LE }>(rho_max)
        & c16.mul(rho).cmp::<{ op::LE }>(df.mul(df))
        & c4.mul(dx.abs()).cmp::<{ op::LE }>(adf)
}

/// `monotone_root_within` per lane (lanes of `act`), operation for operation; the lanes
/// of all `N` registers iterate together.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
unsafe fn root<S: Lanes, const N: usize>(
    c: &[F<S, N>; 4],
    target: F<S, N>,
    mut lo: F<S, N>,
    mut hi: F<S, N>,
    rising: K<S, N>,
    guess: F<S, N>,
    stop: (F<S, N>, F<S, N>, F<S, N>),
    act: K<S, N>,
) -> (F<S, N>, F<S, N>) {
    let (a, rho_max, v2) = stop;
    let zero = F::<S, N>::splat(0.0);
    let half = F::<S, N>::splat(0.5);
    let two = F::<S, N>::splat(2.0);
    let three = F::<S, N>::splat(3.0);
    let eps = F::<S, N>::splat(f64::EPSILON);
    let eps2 = F::<S, N>::splat(f64::EPSILON * 2.0);
    let inside = guess.cmp::<{ op::GT }>(lo) & guess.cmp::<{ op::LT }>(hi);
    let mut t = half.mul(lo.add(hi)).select(inside, guess);
    let mut dx_old = hi.sub(lo).abs();
    let mut dx = dx_old;
    let mut f = eval3v(c, t).sub(target);
    let mut df = deriv3v(c, t);
    let mut run = act & !accepts(a, rho_max, v2, f.abs(), zero, df);
    let mut iter = 0;
    while run.any() && iter < 100 {
        iter += 1;
        let q = f.div(df);
        let tn = t.sub(q);
        let newton = df.cmp::<{ op::NEQ }>(zero)
            & tn.sub(lo).mul(tn.sub(hi)).cmp::<{ op::LT }>(zero)
            & two.mul(f).abs().cmp::<{ op::LE }>(dx_old.mul(df).abs());
        dx_old = dx_old.select(run, dx);
        let nw = run & newton;
        let bi = run & !newton;
        // Newton's step, and whether the step after it would be below the resolution.
        let half_f2 = three.mul(c[3]).mul(t).add(c[2]);
        let residual = half_f2.abs().add(c[3].mul(q).abs()).mul(q).mul(q);
        dx = dx.select(nw, q);
        t = t.select(nw, tn);
        let res_scale = eps2.mul(t.abs().max(hi.sub(lo))).mul(df.abs());
        let done1 = nw & (residual.cmp::<{ op::LE }>(res_scale) | accepts(a, rho_max, v2, residual, q, df));
        // Bisection.
        let hb = half.mul(hi.sub(lo));
        dx = dx.select(bi, hb);
        t = t.select(bi, lo.add(hb));
        run &= !done1;
        let span = hi.sub(lo);
        let done2 = dx.abs().cmp::<{ op::LE }>(eps2.mul(t.abs().max(span))) | span.cmp::<{ op::LE }>(eps.mul(t.abs()));
        run &= !done2;
        f = f.select(run, eval3v(c, t).sub(target));
        run &= !f.cmp::<{ op::EQ }>(zero);
        df = df.select(run, deriv3v(c, t));
        let neg = f.cmp::<{ op::LT }>(zero);
        // (f < 0) == rising: the root is above t.
        let up = !(neg ^ rising);
        lo = lo.select(run & up, t);
        hi = hi.select(run & !up, t);
        let done4 = hi.sub(lo).cmp::<{ op::LE }>(eps.mul(lo.abs().add(hi.abs())));
        run &= !done4;
    }
    // t.max(lo).min(hi)
    (t.max(lo).min(hi), df)
}

/// Each lane's ray's composite and root budget, struct of arrays (up to 16 lanes).
#[derive(Default, Clone, Copy)]
struct LaneAcc {
    rgb: [[f64; MAX_LANES]; 3],
    a: [f64; MAX_LANES],
    trans: [f64; MAX_LANES],
    n: [f64; MAX_LANES],
    /// The ray's quadrature budget per unit length (`SplitRay::tol_per_len`).
    tol: [f64; MAX_LANES],
}

/// The most lanes the back end takes (`M` holds their bits).
const MAX_LANES: usize = 16;

/// The split's back end for `8·N` rays at a time (`N` ≤ 2 registers per value, their
/// lanes iterating together so that one set's arithmetic fills the other's waits), each
/// lane integrating its ray's pieces in ray order: `SplitRay::feed` operation for operation
/// (split points, segments and their quadrature, compositing, early termination). A piece with
/// an extremum inside (or not clearly without one) goes to the scalar `feed`, with its
/// lane's state. `groups` lists each ray (index into `integ`) with its pieces,
/// `order[start..end]` indices into `pieces`.
///
/// # Safety
/// The processor must have `S`'s features. Memory: a lane reads `order` only while live, at
/// its position (below its group's end, within `order`), and `pieces` at that entry (an index
/// into `pieces`, as `trace` builds `order`); a lane that is not live reads piece 0 (asserted
/// to be there); the TF's tables are read by index modulo 16.
#[inline(always)]
pub(super) unsafe fn back_end<S: Lanes, const N: usize>(
    v: &VectorSplit<'_>,
    tl: &TfLanes,
    pieces: &Pieces,
    order: &[u32],
    groups: &[(u32, u32, u32)],
    integ: &mut [SplitRay<'_, f64>],
) {
    let Some(first) = groups.first() else { return };
    assert!((1..=MAX_LANES / 8).contains(&N) && pieces.n > 0);
    assert!(groups.iter().all(|&(r, s, e)| s < e && e as usize <= order.len() && (r as usize) < integ.len()));
    debug_assert!(order.iter().all(|&j| (j as usize) < pieces.n));
    assert!(pieces.f.iter().all(|f| f.len() >= pieces.n) && pieces.ray.len() >= pieces.n);
    let budget = integ[first.0 as usize].budget;
    let budgeted = !budget.inv_cost.is_empty();
    let share = F::<S, N>::splat(budget.share);
    let nd = tl.nd;
    let points = &tl.d[..nd];
    let n_points = I::<S, N>::splat(nd as i64);
    let zero = F::<S, N>::splat(0.0);
    let zero_i = I::<S, N>::splat(0);
    let one_i = I::<S, N>::splat(1);
    let one = F::<S, N>::splat(1.0);
    let (two, three, six) = (F::<S, N>::splat(2.0), F::<S, N>::splat(3.0), F::<S, N>::splat(6.0));
    let ert = F::<S, N>::splat(v.params.ert);
    let mut counts = [0u64; 6];
    // Whether any interval that absorbs has a colour ramp: without, segments skip the test.
    let any_ramp = (0..=nd.min(15)).any(|j| tl.slope_max[j] != 0.0 && tl.smax[j] != 0.0);
    let max_depth = v.params.max_depth;
    let refines = max_depth.min(62) > 0;
    let (half, quarter, third) = (F::<S, N>::splat(0.5), F::<S, N>::splat(0.25), F::<S, N>::splat(1.0 / 3.0));
    let (four, sixth, twelfth, fifth) =
        (F::<S, N>::splat(4.0), F::<S, N>::splat(1.0 / 6.0), F::<S, N>::splat(1.0 / 12.0), F::<S, N>::splat(0.2));
    let mut st = LaneAcc::default();
    let mut ray = [0usize; MAX_LANES];
    let (mut pos, mut end) = ([0i64; MAX_LANES], [0i64; MAX_LANES]);
    let mut live: M = 0;
    let mut next = 0;
    macro_rules! load {
        ($l:expr) => {{
            let l = $l;
            let (r, s, e) = groups[next];
            next += 1;
            let (r, s, e) = (r as usize, s as usize, e as usize);
            ray[l] = r;
            pos[l] = s as i64;
            end[l] = e as i64;
            let acc = &integ[r].acc;
            for c in 0..3 {
                st.rgb[c][l] = acc.rgb[c];
            }
            st.a[l] = acc.a;
            st.trans[l] = acc.trans;
            st.n[l] = integ[r].budget.n;
            st.tol[l] = integ[r].tol_per_len;
            live |= 1 << l;
        }};
    }
    macro_rules! save {
        ($l:expr) => {{
            let l = $l;
            let it = &mut integ[ray[l]];
            for c in 0..3 {
                it.acc.rgb[c] = st.rgb[c][l];
            }
            it.acc.a = st.a[l];
            it.acc.trans = st.trans[l];
            it.budget.n = st.n[l];
            it.budget.trans = st.trans[l];
        }};
    }
    for l in 0..8 * N {
        if next < groups.len() {
            load!(l);
        }
    }
    while live != 0 {
        // Each live lane's next piece (`pos` is within `order` in live lanes).
        let pos_v = I::<S, N>::load(&pos);
        let mut pv = zero_i;
        for b in 0..N {
            pv.0[b] = S::gather_masked_u32(part(live, b), order.as_ptr(), pos_v.0[b]);
        }
        // Its fields, read unmasked (on AVX2 by scalar loads, faster than masked gathers
        // there): the lanes that are not live have index 0 from the masked read above.
        macro_rules! field {
            ($f:expr) => {{
                let mut r = zero;
                for b in 0..N {
                    r.0[b] = S::gather(pieces.f[$f].as_ptr(), pv.0[b]);
                }
                r
            }};
        }
        let c = [field!(0), field!(1), field!(2), field!(3)];
        let (len, plo, phi) = (field!(4), field!(5), field!(6));
        let mut m = live;
        let mk = K::<S, N>::of(m);
        // Lanes whose ray terminated in the scalar `feed`.
        let mut ended: M = 0;
        // `split_cell_in`: one segment when no point lies inside the piece's range.
        let k_single = count(points, plo, true);
        let single = count(points, phi, false).le(k_single) & mk;
        // `monotone_pieces`: a piece with an extremum inside goes to the scalar path.
        let b0 = c[1];
        let b1 = c[1].add(c[2].mul(len));
        let b2 = c[1].add(two.mul(c[2]).add(three.mul(c[3]).mul(len)).mul(len));
        let margin = F::<S, N>::splat(8.0 * f64::EPSILON)
            .mul(c[1].abs().add(two.mul(c[2].abs()).add(three.mul(c[3].abs()).mul(len)).mul(len)));
        let bmin = b2.min(b1.min(b0));
        let bmax = b2.max(b1.max(b0));
        let monotone = bmin.cmp::<{ op::GT }>(margin) | bmax.cmp::<{ op::LT }>(zero.sub(margin));
        let scalar_k = mk & !single & !monotone;
        let scalar = scalar_k.bits();
        if scalar != 0 {
            let mut f = [[0f64; MAX_LANES]; 7];
            for (j, x) in c.iter().chain([len, plo, phi].iter()).enumerate() {
                x.store(&mut f[j]);
            }
            let mut s = scalar;
            while s != 0 {
                let bit = s & s.wrapping_neg();
                let l = s.trailing_zeros() as usize;
                s &= s - 1;
                save!(l);
                let it = &mut integ[ray[l]];
                let piece = ([f[0][l], f[1][l], f[2][l], f[3][l]], f[4][l], f[5][l], f[6][l]);
                it.feed(v.tf, v.params, std::iter::once(piece));
                for ch in 0..3 {
                    st.rgb[ch][l] = it.acc.rgb[ch];
                }
                st.a[l] = it.acc.a;
                st.trans[l] = it.acc.trans;
                st.n[l] = it.budget.n;
                if it.done {
                    ended |= bit;
                }
            }
            m &= !scalar;
            counts[1] += u64::from(scalar.count_ones());
        }
        counts[0] += u64::from(m.count_ones());
        let mk = mk & !scalar_k;
        let mut rgb = [zero; 3];
        for ch in 0..3 {
            rgb[ch] = F::load(&st.rgb[ch]);
        }
        let mut acc_a = F::<S, N>::load(&st.a);
        let mut trans = F::<S, N>::load(&st.trans);
        let mut n = F::<S, N>::load(&st.n);
        let tol_per_len = F::<S, N>::load(&st.tol);
        let bt = trans;
        let mut done = K::<S, N>::of(0);
        // `split_cell`: the interval at the start, from the first non-zero derivative.
        let nz1 = c[1].cmp::<{ op::NEQ }>(zero);
        let nz2 = c[2].cmp::<{ op::NEQ }>(zero);
        let neg = [c[1].cmp::<{ op::LT }>(zero), c[2].cmp::<{ op::LT }>(zero), c[3].cmp::<{ op::LT }>(zero)];
        let falling = (nz1 & neg[0]) | (!nz1 & nz2 & neg[1]) | (!nz1 & !nz2 & neg[2]);
        let k_start = count(points, c[0], true).select(falling, count(points, c[0], false));
        let mut k = k_start.select(single, k_single);
        // `for_each_crossing` over the one monotone piece [0, len].
        let (sa, sb) = (zero, len);
        let va = eval3v(&c, sa);
        let vb = eval3v(&c, sb);
        let rising = vb.cmp::<{ op::GT }>(va);
        let fallp = vb.cmp::<{ op::LT }>(va);
        let v_lo = vb.select(rising, va);
        let v_hi = va.select(rising, vb);
        let first = count(points, v_lo, true);
        let endc = count(points, v_hi, false);
        let crossing = mk & !single & (rising | fallp);
        let nroots = endc.sub(first).max(zero_i).keep(crossing);
        let mut i = endc.sub(one_i).select(rising, first);
        let d_i = perm(&tl.d, i);
        let secant = sa.add(sb.sub(sa).mul(d_i.sub(va).div(vb.sub(va))));
        let has = nroots.gt(zero_i);
        let mut guess = sa.select(has, secant);
        // |v″| is linear in s, so its bound over the cell is at one end.
        let v2 = two.mul(c[2]).abs().max(two.mul(c[2]).add(six.mul(c[3]).mul(len)).abs());
        let mut lo_t = sa;
        let mut s_start = zero;
        // emit(s0, s1, k) of the lanes `act`: the segment's opacity and emission, composited.
        macro_rules! emit {
            ($act:expr, $s0:expr, $s1:expr) => {{
                let (act, s0, s1): (K<S, N>, F<S, N>, F<S, N>) = ($act, $s0, $s1);
                let l = s1.sub(s0);
                let smax = perm(&tl.smax, k);
                let seg = act & l.cmp::<{ op::NLE }>(zero) & smax.cmp::<{ op::NEQ }>(zero);
                if seg.any() {
                    // shift3(cubic, s0)
                    let q0 = eval3v(&c, s0);
                    let c3x3 = three.mul(c[3]);
                    let q1 = c3x3.mul(s0).add(two.mul(c[2])).mul(s0).add(c[1]);
                    let q2 = c3x3.mul(s0).add(c[2]);
                    let q3 = c[3];
                    let constant = k.eq(zero_i) | k.eq(n_points);
                    let x0 = q0.sub(perm(&tl.d0, k)).keep(!constant);
                    let ss = perm(&tl.ss, k);
                    let sg0 = perm(&tl.s0, k).add(ss.mul(x0));
                    let (sg1, sg2, sg3) = (ss.mul(q1), ss.mul(q2), ss.mul(q3));
                    // depth(l) = ((((σ₃/4)·l + σ₂/3)·l + σ₁/2)·l + σ₀)·l
                    let p = sg3.mul(F::splat(0.25)).mul(l).add(sg2.mul(F::splat(1.0 / 3.0)));
                    let p = p.mul(l).add(sg1.mul(F::splat(0.5)));
                    let p = p.mul(l).add(sg0).mul(l);
                    let tau = p.max(zero);
                    let mut alpha = zero;
                    for b in 0..N {
                        alpha.0[b] = opacity::<S>(tau.0[b], S::k_bits(seg.0[b]), &mut counts[2]);
                    }
                    // A colour ramp: `E = c(0)·α + c′_v·J` with J by parts (`integrate::segment`),
                    // its adaptive quadrature's first panel here, a panel it would halve passed
                    // to that quadrature in scalar (the same operations either way).
                    let smx = perm(&tl.slope_max, k);
                    let ramp = if any_ramp { seg & smx.cmp::<{ op::NEQ }>(zero) } else { K::of(0) };
                    let mut j = zero;
                    if ramp.any() {
                        let tol = tol_per_len.mul(l).div(trans).div(smx);
                        let start = (q1.mul(alpha), two.mul(q2).mul(alpha).sub(q1.mul(sg0)));
                        let sig_l = sg3.mul(l).add(sg2).mul(l).add(sg1).mul(l).add(sg0);
                        let dv_l = three.mul(q3).mul(l).add(two.mul(q2)).mul(l).add(q1);
                        let end1 = dv_l.neg().mul(sig_l).mul(one.sub(alpha));
                        // `hermite_refine` on [0, l]: one sample, the middle.
                        let mid = half.mul(l);
                        let pm = sg3.mul(quarter).mul(mid).add(sg2.mul(third));
                        let pm = pm.mul(mid).add(sg1.mul(half));
                        let pm = pm.mul(mid).add(sg0).mul(mid);
                        let mut am = zero;
                        for b in 0..N {
                            am.0[b] = opacity::<S>(pm.0[b], S::k_bits(ramp.0[b]), &mut counts[2]);
                        }
                        let dvm = three.mul(q3).mul(mid).add(two.mul(q2)).mul(mid).add(q1);
                        let fm = dvm.mul(alpha.sub(am));
                        let simpson = l.mul(sixth).mul(start.0.add(four.mul(fm)).add(zero));
                        let ends = l.mul(l).mul(twelfth).mul(start.1.sub(end1));
                        let corrected = l.mul(half).mul(start.0.add(zero)).add(ends);
                        let diff = corrected.sub(simpson);
                        j = simpson.add(diff.mul(fifth));
                        let halve = if refines { (ramp & !diff.abs().cmp::<{ op::LE }>(tol)).bits() } else { 0 };
                        counts[4] += u64::from((ramp.bits() & !halve).count_ones());
                        if halve != 0 {
                            counts[5] += u64::from(halve.count_ones());
                            let mut f = [[0f64; MAX_LANES]; 14];
                            for (x, out) in [q0, q1, q2, q3, sg0, sg1, sg2, sg3, alpha, tau, l, start.0, start.1, end1]
                                .iter()
                                .zip(f.iter_mut())
                            {
                                x.store(out);
                            }
                            let mut tv = [0f64; MAX_LANES];
                            tol.store(&mut tv);
                            let mut jv = [0f64; MAX_LANES];
                            j.store(&mut jv);
                            let mut h = halve;
                            while h != 0 {
                                let ln = h.trailing_zeros() as usize;
                                h &= h - 1;
                                let q = [f[0][ln], f[1][ln], f[2][ln], f[3][ln]];
                                let sigma = SegmentSigma { sg: [f[4][ln], f[5][ln], f[6][ln], f[7][ln]] };
                                jv[ln] = by_parts_adaptive(
                                    &q,
                                    &sigma,
                                    f[8][ln],
                                    f[9][ln],
                                    f[10][ln],
                                    (f[11][ln], f[12][ln]),
                                    (0.0, f[13][ln]),
                                    tv[ln],
                                    max_depth,
                                );
                            }
                            j = F::load(&jv);
                        }
                    }
                    let w = trans.mul(alpha);
                    for ch in 0..3 {
                        let sc = perm(&tl.slope[ch], k);
                        let c0 = perm(&tl.col[ch], k).add(sc.mul(x0));
                        let e = c0.mul(alpha);
                        let e = e.select(ramp, e.add(sc.mul(j)));
                        rgb[ch] = rgb[ch].select(seg, rgb[ch].add(trans.mul(e)));
                    }
                    acc_a = acc_a.select(seg, acc_a.add(w));
                    trans = trans.select(seg, trans.sub(w));
                    done |= seg & !trans.cmp::<{ op::GE }>(ert);
                }
            }};
        }
        let mut j = zero_i;
        loop {
            let act = mk & !done & nroots.gt(j);
            if !act.any() {
                break;
            }
            let stop = if budgeted {
                n = n.select(act, n.add(one));
                let a = share.mul(perm(&tl.inv_cost, i)).div(bt.mul(n).mul(n));
                (a, perm(&tl.rho_max, i), v2)
            } else {
                (zero, zero, zero)
            };
            let target = perm(&tl.d, i);
            let (r, dv) = root(&c, target, lo_t, sb, rising, guess, stop, act);
            emit!(act, s_start, r);
            s_start = s_start.select(act, r);
            let up = i.select(rising, i.add(one_i));
            k = k.select(act, up);
            lo_t = lo_t.select(act, r);
            let nxt = i.sub(one_i).select(rising, i.add(one_i));
            let in_range = nxt.ge(zero_i) & nxt.lt(n_points);
            let d_next = perm(&tl.d, nxt);
            let g = r.add(d_next.sub(target).div(dv));
            guess = guess.select(act, sb.select(in_range, g));
            i = i.select(act, nxt);
            j = j.add(one_i);
        }
        emit!(mk & !done, s_start, len);
        for ch in 0..3 {
            rgb[ch].store_masked(&mut st.rgb[ch], m);
        }
        acc_a.store_masked(&mut st.a, m);
        trans.store_masked(&mut st.trans, m);
        n.store_masked(&mut st.n, m);
        // Lanes whose ray ended (terminated, or out of pieces this round) take the next.
        let pos_v = pos_v.add(one_i);
        pos_v.store(&mut pos);
        let done = done.bits();
        let mut retire = live & (done | ended | pos_v.eq(I::load(&end)).bits());
        while retire != 0 {
            let l = retire.trailing_zeros() as usize;
            retire &= retire - 1;
            save!(l);
            if (done >> l) & 1 == 1 {
                integ[ray[l]].done = true;
            }
            live &= !(1 << l);
            if next < groups.len() {
                load!(l);
            }
        }
    }
    for (total, n) in crate::vector::BACK_END.iter().zip(counts) {
        total.fetch_add(n, std::sync::atomic::Ordering::Relaxed);
    }
}

/// The opacity series at `t` (as `Real::opacity` evaluates it).
#[inline(always)]
unsafe fn series<S: Lanes>(t: S::F) -> S::F {
    use crate::real::SERIES64;
    macro_rules! cv {
        ($j:expr) => {
            S::splat(SERIES64[$j])
        };
    }
    macro_rules! lin {
        ($a:expr) => {
            S::add(cv!($a), S::mul(cv!($a + 1), t))
        };
    }
    let t2 = S::mul(t, t);
    let t4 = S::mul(t2, t2);
    let t8 = S::mul(t4, t4);
    let p03 = S::add(lin!(0), S::mul(lin!(2), t2));
    let p47 = S::add(lin!(4), S::mul(lin!(6), t2));
    let p8c = S::add(S::add(lin!(8), S::mul(lin!(10), t2)), S::mul(cv!(12), t4));
    S::add(S::add(p03, S::mul(p47, t4)), S::mul(p8c, t8))
}

/// `Real::opacity` per lane (lanes of `m`), operation for operation: the series up to
/// ln 2/2, `real::thick_opacity` above; the scalar function for negative or NaN depths
/// (which segments do not have).
#[inline(always)]
unsafe fn opacity<S: Lanes>(t: S::F, m: u8, thick: &mut u64) -> S::F {
    use crate::real::{LN2_HI, LN2_LO, THICK};
    let one = S::splat(1.0);
    let zero = S::splat(0.0);
    let poly = S::cmp::<{ op::GE }>(t, zero) & S::cmp::<{ op::LE }>(t, S::splat(std::f64::consts::LN_2 / 2.0));
    let thin = S::mul(t, S::sub(one, S::mul(t, series::<S>(t))));
    let over = m & !poly & S::cmp::<{ op::GT }>(t, zero);
    let mut alpha = thin;
    if over != 0 {
        *thick += u64::from(over.count_ones());
        // thick_opacity: e^{−τ} = 2^k·e^r, e^r − 1 = r·(1 + r·P(−r)), α = (1 − 2^k) − 2^k·(e^r − 1).
        let x = S::neg(t);
        let k = S::round(S::mul(x, S::splat(std::f64::consts::LOG2_E)));
        let r = S::sub(S::sub(x, S::mul(k, S::splat(LN2_HI))), S::mul(k, S::splat(LN2_LO)));
        let neg_r = S::neg(r);
        let q = S::mul(r, S::add(one, S::mul(r, series::<S>(neg_r))));
        let exponent = S::to_i(S::min(S::max(k, S::splat(-1022.0)), zero));
        let s = S::bits_f(S::shl_i(S::add_i(exponent, S::splat_i(1023)), 52));
        let a = S::sub(S::sub(one, s), S::mul(s, q));
        let a = S::select(a, S::cmp::<{ op::NLT }>(t, S::splat(THICK)), one);
        alpha = S::select(alpha, over, a);
    }
    let rest = m & !poly & !over;
    if rest == 0 {
        return alpha;
    }
    let mut a = [0f64; 8];
    let mut tv = [0f64; 8];
    S::store(a.as_mut_ptr(), alpha);
    S::store(tv.as_mut_ptr(), t);
    let mut r = rest;
    while r != 0 {
        let l = r.trailing_zeros() as usize;
        r &= r - 1;
        a[l] = crate::real::Real::opacity(tv[l]);
    }
    S::load(a.as_ptr())
}
