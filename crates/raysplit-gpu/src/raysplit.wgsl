// raysplit GPU kernels: analytic ray splitting and constant stepping in f32, one thread per ray.
// A line-for-line port of the CPU integrators (crates/raysplit/src/{traversal,poly,integrate}.rs);
// section numbers refer to DESIGN §6. Rays arrive already clipped to the box (entry point and
// length computed on the host in f64), so t runs over [0, len] in world length.

struct Params {
    dims: vec4<u32>,     // vertices per axis (xyz); w: number of TF control points N
    bdims: vec4<u32>,    // macro blocks per axis (xyz); w: cells per block edge
    n_rays: u32,         // end of this tile (index into the ray buffer)
    ray_offset: u32,     // start of this tile
    quadrature: u32,     // as QUADRATURE, for the record (the kernels use the constant)
    simpson_n: u32,      // even
    max_depth: u32,      // adaptive: at most 2^max_depth sub-intervals
    skip_empty: u32,     // 1: jump over empty macro blocks
    debug_ray: u32,      // ray whose segments are recorded, or 0xffffffff
    max_records: u32,    // capacity of `records` in segments
    quad_tol: f32,       // quadrature share of the tolerance, per channel and ray
    ert: f32,            // early ray termination threshold on transmittance
    step: f32,           // stepping: world length per step
    pass_budget: u32,    // cells (split) or samples (stepping) one pass may go
    first_pass: u32,     // 1: start every ray afresh
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

// What a ray carries from one pass to the next.
struct RayState {
    s0: vec4<f32>,    // premultiplied rgb, alpha so far
    s1: vec4<f32>,    // transmittance, t of the walk (split), next sample (stepping, bits), done (bits)
    cell: vec4<i32>,  // the walk's cell (split); w: segment records so far
}

// TF interval k spans [d[k-1], d[k]] (k = 0 and k = N are the constant extrapolations).
struct Interval {
    a: vec4<f32>,   // (d0, sigma0, sigma_slope, sigma_max)
    c0: vec4<f32>,  // colour at d0; w: how many points d[j], j < k, have sigma > 0 (a small integer, exact)
    cs: vec4<f32>,  // colour slope per unit of value; w unused
}

@group(0) @binding(0) var<uniform> P: Params;
@group(0) @binding(1) var volume: texture_3d<f32>;
@group(0) @binding(2) var<storage, read> rays: array<vec4<f32>>;      // per ray: (entry.xyz, len), (dir.xyz, 0)
@group(0) @binding(3) var<storage, read> points: array<f32>;          // control-point positions
@group(0) @binding(4) var<storage, read> intervals: array<Interval>;  // N + 1
@group(0) @binding(5) var<storage, read> blocks: array<u32>;          // 1: macro block empty under the TF
@group(0) @binding(6) var<storage, read_write> out: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> records: array<vec4<f32>>; // [0]: count; then 2 per segment
@group(0) @binding(8) var<storage, read_write> state: array<RayState>;

// 0: composite Simpson, 1: adaptive Simpson. A pipeline constant, so each pipeline carries only
// its own quadrature.
override QUADRATURE: u32 = 1u;

const BIG: f32 = 3.0e38;
const EPS: f32 = 1.1920929e-7;

// ---- small numerics ------------------------------------------------------------------------

// e^x − 1 without cancellation for small |x| (WGSL has no expm1): α = 1 − e^{−τ} of a thin
// segment keeps its relative precision.
fn expm1(x: f32) -> f32 {
    if abs(x) < 0.03 {
        return x * (1.0 + x * (0.5 + x * (1.0 / 6.0 + x * (1.0 / 24.0 + x * (1.0 / 120.0)))));
    }
    return exp(x) - 1.0;
}

fn eval3(c: vec4<f32>, t: f32) -> f32 {
    return ((c.w * t + c.z) * t + c.y) * t + c.x;
}

fn deriv3(c: vec4<f32>, t: f32) -> f32 {
    return (3.0 * c.w * t + 2.0 * c.z) * t + c.y;
}

// q(u) = c(s0 + u)
fn shift3(c: vec4<f32>, s0: f32) -> vec4<f32> {
    return vec4<f32>(eval3(c, s0), deriv3(c, s0), 3.0 * c.w * s0 + c.z, c.w);
}

struct Pieces {
    b: vec4<f32>,
    n: u32,
}

// Breakpoints 0 = b0 < … < b_{n−1} = len at the extrema of the cubic (roots of v′ by the stable
// quadratic formula, §6.4), so every piece is monotone.
fn monotone_pieces(c: vec4<f32>, len: f32) -> Pieces {
    let qa = 3.0 * c.w;
    let qb = 2.0 * c.z;
    let qc = c.y;
    var r = vec2<f32>(0.0, 0.0);
    var nr = 0u;
    if qa == 0.0 {
        if qb != 0.0 {
            r.x = -qc / qb;
            nr = 1u;
        }
    } else {
        let disc = qb * qb - 4.0 * qa * qc;
        if disc >= 0.0 {
            let sq = sqrt(disc);
            let q = select(-(qb - sq) * 0.5, -(qb + sq) * 0.5, qb >= 0.0);
            if q == 0.0 {
                nr = 1u;
            } else {
                let x0 = q / qa;
                let x1 = qc / q;
                r = vec2<f32>(min(x0, x1), max(x0, x1));
                nr = select(2u, 1u, r.x == r.y);
            }
        }
    }
    var p: Pieces;
    p.b = vec4<f32>(0.0, len, len, len);
    var k = 1u;
    for (var i = 0u; i < nr; i++) {
        let x = r[i];
        if x > 0.0 && x < len && x > p.b[k - 1u] {
            p.b[k] = x;
            k++;
        }
    }
    p.b[k] = len;
    p.n = k + 1u;
    return p;
}

// Bounds on a cubic over [0, len]: its Bernstein coefficients' range (convex hull), widened by the
// rounding of their computation and of eval3 (as `poly::cubic_range`).
fn cubic_range(c: vec4<f32>, len: f32) -> vec2<f32> {
    let a1 = c.y * len;
    let a2 = c.z * len * len;
    let a3 = c.w * len * len * len;
    let b1 = c.x + a1 * (1.0 / 3.0);
    let b2 = c.x + (2.0 * a1 + a2) * (1.0 / 3.0);
    let b3 = c.x + a1 + a2 + a3;
    let margin = 16.0 * EPS * (abs(c.x) + abs(a1) + abs(a2) + abs(a3));
    return vec2<f32>(min(min(c.x, b1), min(b2, b3)) - margin, max(max(c.x, b1), max(b2, b3)) + margin);
}

// Root of c(t) = value on [lo, hi] where c is monotone and the root bracketed: Newton with
// bisection whenever Newton leaves the bracket or stalls (rtsafe).
fn monotone_root(c: vec4<f32>, value: f32, lo_in: f32, hi_in: f32) -> f32 {
    var lo = lo_in;
    var hi = hi_in;
    let f_lo = eval3(c, lo) - value;
    if f_lo == 0.0 {
        return lo;
    }
    let f_hi = eval3(c, hi) - value;
    if f_hi == 0.0 {
        return hi;
    }
    let rising = f_lo < 0.0;
    // Start from the secant through the bracket's ends (as on the CPU).
    var t = lo + (hi - lo) * (f_lo / (f_lo - f_hi));
    if !(t > lo && t < hi) {
        t = 0.5 * (lo + hi);
    }
    var dx_old = abs(hi - lo);
    var dx = dx_old;
    var f = eval3(c, t) - value;
    var df = deriv3(c, t);
    for (var it = 0u; it < 60u; it++) {
        var newton_ok = false;
        if df != 0.0 {
            let tn = t - f / df;
            newton_ok = (tn - lo) * (tn - hi) < 0.0 && abs(2.0 * f) <= abs(dx_old * df);
        }
        dx_old = dx;
        if newton_ok {
            dx = f / df;
            t -= dx;
        } else {
            dx = 0.5 * (hi - lo);
            t = lo + dx;
        }
        if abs(dx) <= EPS * 2.0 * max(abs(t), hi - lo) || hi - lo <= EPS * abs(t) {
            break;
        }
        f = eval3(c, t) - value;
        if f == 0.0 {
            break;
        }
        df = deriv3(c, t);
        if (f < 0.0) == rising {
            lo = t;
        } else {
            hi = t;
        }
        if hi - lo <= EPS * (abs(lo) + abs(hi)) {
            break;
        }
    }
    return min(max(t, lo), hi);
}

// ---- transfer function ---------------------------------------------------------------------

// Number of control points <= v (the interval holding v, a point belonging to the one above).
fn upper(v: f32) -> u32 {
    var lo = 0u;
    var hi = P.dims.w;
    while lo < hi {
        let mid = (lo + hi) / 2u;
        if points[mid] <= v {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    return lo;
}

// Number of control points < v.
fn lower(v: f32) -> u32 {
    var lo = 0u;
    var hi = P.dims.w;
    while lo < hi {
        let mid = (lo + hi) / 2u;
        if points[mid] < v {
            lo = mid + 1u;
        } else {
            hi = mid;
        }
    }
    return lo;
}

fn is_constant(k: u32) -> bool {
    return k == 0u || k == P.dims.w;
}

struct TfSample {
    sigma: f32,
    color: vec3<f32>,
}

fn tf_eval(v: f32) -> TfSample {
    return tf_in(upper(v), v);
}

// σ and c at v, given its interval k = upper(v).
fn tf_in(k: u32, v: f32) -> TfSample {
    let iv = intervals[k];
    let x = select(v - iv.a.x, 0.0, is_constant(k));
    return TfSample(max(iv.a.y + iv.a.z * x, 0.0), iv.c0.xyz + iv.cs.xyz * x);
}

// σ = 0 on all of [lo, hi] (§6.3): σ is piecewise linear and ≥ 0, so it vanishes on the range iff
// it vanishes at both ends and at every control point strictly inside; the points inside are
// [upper(lo), lower(hi)) and the per-interval prefix counts of points with σ > 0 say whether
// any of them has σ > 0. Exact, O(log N). `k_lo` = upper(lo), which the caller needs as well.
fn empty_on(lo: f32, hi: f32, k_lo: u32) -> bool {
    // At hi both sides count: a step down to 0 there leaves σ > 0 just below it (equal
    // otherwise).
    let i1 = lower(hi);
    if tf_in(k_lo, lo).sigma > 0.0 || tf_in(upper(hi), hi).sigma > 0.0 || tf_in(i1, hi).sigma > 0.0 {
        return false;
    }
    let i0 = k_lo;
    if i1 <= i0 {
        return true;
    }
    return intervals[i1].c0.w == intervals[i0].c0.w;
}

// ---- volume --------------------------------------------------------------------------------

// Corner values c[x + 2y + 4z] of a cell, read exactly (no hardware filtering).
fn corners(cell: vec3<i32>) -> array<f32, 8> {
    var c: array<f32, 8>;
    c[0] = textureLoad(volume, cell, 0).x;
    c[1] = textureLoad(volume, cell + vec3<i32>(1, 0, 0), 0).x;
    c[2] = textureLoad(volume, cell + vec3<i32>(0, 1, 0), 0).x;
    c[3] = textureLoad(volume, cell + vec3<i32>(1, 1, 0), 0).x;
    c[4] = textureLoad(volume, cell + vec3<i32>(0, 0, 1), 0).x;
    c[5] = textureLoad(volume, cell + vec3<i32>(1, 0, 1), 0).x;
    c[6] = textureLoad(volume, cell + vec3<i32>(0, 1, 1), 0).x;
    c[7] = textureLoad(volume, cell + vec3<i32>(1, 1, 1), 0).x;
    return c;
}

fn trilinear(c: array<f32, 8>, f: vec3<f32>) -> f32 {
    let x00 = mix(c[0], c[1], f.x);
    let x10 = mix(c[2], c[3], f.x);
    let x01 = mix(c[4], c[5], f.x);
    let x11 = mix(c[6], c[7], f.x);
    return mix(mix(x00, x10, f.y), mix(x01, x11, f.y), f.z);
}

// Missing data (NaN on the host) is uploaded as −3e38: WGSL may assume no NaN exists. A cell
// with a corner at or below this is transparent.
const MISSING_BELOW: f32 = -1e38;

struct Sampled {
    value: f32,
    missing: bool,
}

// Trilinear value at a grid-space point (clamped to the box), and whether its cell has missing
// data.
fn sample(p: vec3<f32>) -> Sampled {
    let hi = vec3<f32>(P.dims.xyz) - 2.0;
    let x = max(p, vec3<f32>(0.0));
    let cell = min(floor(x), hi);
    let f = clamp(x - cell, vec3<f32>(0.0), vec3<f32>(1.0));
    let c = corners(vec3<i32>(cell));
    var lo = c[0];
    for (var j = 1u; j < 8u; j++) {
        lo = min(lo, c[j]);
    }
    return Sampled(trilinear(c, f), lo <= MISSING_BELOW);
}

// v(s) along the ray inside a cell (Parker et al. 1998, §6.2): p the cell-local entry point,
// d the grid-space direction per world length; lowest degree first.
fn cell_cubic(c: array<f32, 8>, p: vec3<f32>, d: vec3<f32>) -> vec4<f32> {
    let e00 = vec2<f32>(c[0] + p.x * (c[1] - c[0]), d.x * (c[1] - c[0]));
    let e10 = vec2<f32>(c[2] + p.x * (c[3] - c[2]), d.x * (c[3] - c[2]));
    let e01 = vec2<f32>(c[4] + p.x * (c[5] - c[4]), d.x * (c[5] - c[4]));
    let e11 = vec2<f32>(c[6] + p.x * (c[7] - c[6]), d.x * (c[7] - c[6]));
    let g0 = e10 - e00;
    let f0 = vec3<f32>(e00.x + p.y * g0.x, e00.y + p.y * g0.y + d.y * g0.x, d.y * g0.y);
    let g1 = e11 - e01;
    let f1 = vec3<f32>(e01.x + p.y * g1.x, e01.y + p.y * g1.y + d.y * g1.x, d.y * g1.y);
    let h = f1 - f0;
    return vec4<f32>(f0.x + p.z * h.x, f0.y + p.z * h.y + d.z * h.x, f0.z + p.z * h.z + d.z * h.y, d.z * h.z);
}

// ---- cell walk (§6.1) ----------------------------------------------------------------------

struct Walk {
    o: vec3<f32>,
    inv: vec3<f32>,
    cell: vec3<i32>,
    step: vec3<i32>,
    last: vec3<i32>,
    t_next: vec3<f32>,
    t_cur: f32,
    t_exit: f32,
    done: bool,
}

struct CellSeg {
    cell: vec3<i32>,
    t0: f32,
    t1: f32,
}

// Crossing time of the far plane of cell c along axis a: computed from the plane index, never
// accumulated (Józsa et al. 2014).
fn plane_time(w: ptr<function, Walk>, a: u32, c: i32) -> f32 {
    let plane = select(c, c + 1, (*w).step[a] > 0);
    return (f32(plane) - (*w).o[a]) * (*w).inv[a];
}

fn walk_new(o: vec3<f32>, d: vec3<f32>, t_exit: f32) -> Walk {
    var w: Walk;
    w.o = o;
    w.inv = vec3<f32>(0.0);
    w.step = vec3<i32>(0);
    w.t_next = vec3<f32>(BIG);
    w.t_cur = 0.0;
    w.t_exit = t_exit;
    w.done = false;
    for (var a = 0u; a < 3u; a++) {
        let last = i32(P.dims[a]) - 2;
        w.last[a] = last;
        // For d < 0 a point on plane k belongs to cell k − 1 (the cell the ray moves into).
        let c = select(floor(o[a]), ceil(o[a]) - 1.0, d[a] < 0.0);
        let ci = clamp(i32(c), 0, last);
        w.cell[a] = ci;
        if d[a] != 0.0 {
            w.inv[a] = 1.0 / d[a];
            w.step[a] = select(-1, 1, d[a] > 0.0);
            w.t_next[a] = plane_time(&w, a, ci);
        }
    }
    return w;
}

fn walk_next(w: ptr<function, Walk>, seg: ptr<function, CellSeg>) -> bool {
    loop {
        if (*w).done {
            return false;
        }
        let cell = (*w).cell;
        let tn = min((*w).t_next.x, min((*w).t_next.y, (*w).t_next.z));
        var leaves = false;
        for (var a = 0u; a < 3u; a++) {
            let c = (*w).cell[a] + (*w).step[a];
            if (*w).t_next[a] == tn && (c < 0 || c > (*w).last[a]) {
                leaves = true;
            }
        }
        if tn >= (*w).t_exit || leaves {
            (*w).done = true;
            *seg = CellSeg(cell, (*w).t_cur, max((*w).t_exit, (*w).t_cur));
            return true;
        }
        for (var a = 0u; a < 3u; a++) {
            if (*w).t_next[a] == tn {
                (*w).cell[a] += (*w).step[a];
                (*w).t_next[a] = plane_time(w, a, (*w).cell[a]);
            }
        }
        if tn > (*w).t_cur {
            *seg = CellSeg(cell, (*w).t_cur, tn);
            (*w).t_cur = tn;
            return true;
        }
    }
    return false;
}

fn block_empty(cell: vec3<i32>) -> bool {
    let b = vec3<u32>(cell) / P.bdims.w;
    return blocks[b.x + P.bdims.x * (b.y + P.bdims.y * b.z)] != 0u;
}

// Skips the rest of the current macro block, leaving the walk exactly as walking through would
// (same crossing-time formula, same ties). False when the ray ends inside the block.
fn skip_block(w: ptr<function, Walk>) -> bool {
    let block = i32(P.bdims.w);
    var t_bx = BIG;
    for (var a = 0u; a < 3u; a++) {
        if (*w).step[a] == 0 {
            continue;
        }
        let b0 = (*w).cell[a] / block * block;
        let far = select(b0, min(b0 + block - 1, (*w).last[a]), (*w).step[a] > 0);
        t_bx = min(t_bx, plane_time(w, a, far));
    }
    if (*w).done || t_bx >= (*w).t_exit {
        (*w).done = true;
        return false;
    }
    for (var a = 0u; a < 3u; a++) {
        loop {
            if (*w).step[a] == 0 || (*w).t_next[a] > t_bx {
                break;
            }
            let c = (*w).cell[a] + (*w).step[a];
            if c < 0 || c > (*w).last[a] {
                (*w).done = true;
                return false;
            }
            (*w).cell[a] = c;
            (*w).t_next[a] = plane_time(w, a, c);
        }
    }
    (*w).t_cur = max((*w).t_cur, t_bx);
    return true;
}

// ---- one segment (§6.5) --------------------------------------------------------------------

struct Seg {
    q: vec4<f32>,   // value cubic from the segment start
    sg: vec4<f32>,  // σ(u) cubic
    tau: f32,       // optical depth of the whole segment
}

// Optical depth P(u) = ∫₀ᵘ σ, a quartic: exact.
fn depth(sg: vec4<f32>, u: f32) -> f32 {
    return (((sg.w * 0.25 * u + sg.z * (1.0 / 3.0)) * u + sg.y * 0.5) * u + sg.x) * u;
}

// By-parts integrand v′(u) (e^{−P(u)} − e^{−τ}) = v′ e^{−P} (1 − e^{P−τ}).
fn g(s: Seg, u: f32) -> f32 {
    let pu = depth(s.sg, u);
    let dv = (3.0 * s.q.w * u + 2.0 * s.q.z) * u + s.q.y;
    return dv * exp(-pu) * -expm1(pu - s.tau);
}

fn simpson(s: Seg, len: f32, n: u32) -> f32 {
    let h = len / f32(n);
    var acc = g(s, 0.0) + g(s, len);
    for (var i = 1u; i < n; i++) {
        let w = select(2.0, 4.0, i % 2u == 1u);
        acc += w * g(s, h * f32(i));
    }
    return acc * h / 3.0;
}

// Adaptive Simpson to absolute tolerance tol, stack-free for the GPU: composite Simpson with
// n = 2, 4, 8, … sub-intervals, each doubling reusing every earlier sample, until two successive
// estimates agree to 15·tol (Lyness' acceptance test, here on the whole segment, whose integrand
// is smooth: segments end at TF points); the accepted value is Richardson-corrected. At most
// 2^max_depth + 1 samples. (The CPU bisects locally with a stack; per-thread stacks would put
// every GPU thread's registers in local memory.)
fn adaptive(s: Seg, len: f32, tol: f32) -> f32 {
    let ends = g(s, 0.0) + g(s, len);
    var h = 0.5 * len;
    var odd = g(s, h);    // samples new at this level
    var even = 0.0;       // interior samples of the levels before
    var prev = h / 3.0 * (ends + 4.0 * odd);
    var n = 2u;
    for (var level = 1u; level <= P.max_depth; level++) {
        even += odd;
        h *= 0.5;
        var sum = 0.0;
        for (var i = 0u; i < n; i++) {
            sum += g(s, f32(2u * i + 1u) * h);
        }
        odd = sum;
        n *= 2u;
        let cur = h / 3.0 * (ends + 4.0 * odd + 2.0 * even);
        if abs(cur - prev) <= 15.0 * tol {
            return cur + (cur - prev) / 15.0;
        }
        prev = cur;
    }
    return prev;
}

struct Acc {
    rgb: vec3<f32>,
    a: f32,
    trans: f32,
    nrec: u32,
    rec: bool,
}

// Integrates [s0, s1] of a cell's cubic lying in TF interval k and composites it front to back
// (§6.6). False once the transmittance falls below the termination threshold.
fn emit_segment(acc: ptr<function, Acc>, cubic: vec4<f32>, s0: f32, s1: f32, k: u32, tol_per_len: f32, t_cell: f32) -> bool {
    let l = s1 - s0;
    let iv = intervals[k];
    if l <= 0.0 || iv.a.w == 0.0 {
        return true;
    }
    let q = shift3(cubic, s0);
    let x0 = select(q.x - iv.a.x, 0.0, is_constant(k));
    let ss = iv.a.z;
    let sg = vec4<f32>(iv.a.y + ss * x0, ss * q.y, ss * q.z, ss * q.w);
    let tau = max(depth(sg, l), 0.0);
    let alpha = -expm1(-tau);
    let sc = iv.cs.xyz;
    var e = (iv.c0.xyz + sc * x0) * alpha;
    let slope_max = max(abs(sc.x), max(abs(sc.y), abs(sc.z)));
    if slope_max != 0.0 {
        // E = c(0)·α + c′_v ∫ v′ (e^{−P} − e^{−τ}) (by parts, §6.5): only the colour's
        // variation goes to quadrature.
        let seg = Seg(q, sg, tau);
        var j: f32;
        if QUADRATURE == 0u {
            j = simpson(seg, l, P.simpson_n);
        } else {
            let tol = tol_per_len * l / (*acc).trans;
            j = adaptive(seg, l, tol / slope_max);
        }
        e += sc * j;
    }
    if (*acc).rec && (*acc).nrec < P.max_records {
        let r = 1u + 2u * (*acc).nrec;
        records[r] = vec4<f32>(t_cell + s0, t_cell + s1, f32(k), tau);
        records[r + 1u] = vec4<f32>(e, (*acc).trans);
        (*acc).nrec += 1u;
    }
    (*acc).rgb += (*acc).trans * e;
    let next = (*acc).trans * exp(-tau);
    (*acc).a += (*acc).trans - next;
    (*acc).trans = next;
    return (*acc).trans >= P.ert;
}

// Splits one cell at the TF control points its cubic crosses (§6.4): only points strictly inside
// the corner range can be crossed; on each monotone piece they are crossed once each, in value
// order, which is ray order.
fn split_cell(acc: ptr<function, Acc>, cubic: vec4<f32>, len: f32, k_lo: u32, hi: f32, tol_per_len: f32, t_cell: f32) -> bool {
    if k_lo == P.dims.w || points[k_lo] >= hi {
        return emit_segment(acc, cubic, 0.0, len, k_lo, tol_per_len, t_cell);
    }
    // The interval the ray starts in: on a control point, the side it moves into.
    var falling: bool;
    if cubic.y != 0.0 {
        falling = cubic.y < 0.0;
    } else if cubic.z != 0.0 {
        falling = cubic.z < 0.0;
    } else {
        falling = cubic.w < 0.0;
    }
    var k = select(upper(cubic.x), lower(cubic.x), falling);
    var s_start = 0.0;
    let pc = monotone_pieces(cubic, len);
    var b = pc.b;
    for (var p = 0u; p + 1u < pc.n; p++) {
        let sa = b[p];
        let sb = b[p + 1u];
        let va = eval3(cubic, sa);
        let vb = eval3(cubic, sb);
        var lo_s = sa;
        if vb > va {
            let i_end = lower(vb);
            let i_start = upper(va);
            for (var i = i_start; i < i_end; i++) {
                // The second point of a step is crossed where the first was (as on the CPU).
                var r = lo_s;
                if i == i_start || points[i] != points[i - 1u] {
                    r = monotone_root(cubic, points[i], lo_s, sb);
                }
                if !emit_segment(acc, cubic, s_start, r, k, tol_per_len, t_cell) {
                    return false;
                }
                s_start = r;
                k = i + 1u;
                lo_s = r;
            }
        } else if vb < va {
            let i_end = upper(vb);
            let i_start = lower(va);
            var i = i_start;
            while i > i_end {
                i -= 1u;
                var r = lo_s;
                if i + 1u == i_start || points[i] != points[i + 1u] {
                    r = monotone_root(cubic, points[i], lo_s, sb);
                }
                if !emit_segment(acc, cubic, s_start, r, k, tol_per_len, t_cell) {
                    return false;
                }
                s_start = r;
                k = i;
                lo_s = r;
            }
        }
    }
    return emit_segment(acc, cubic, s_start, len, k, tol_per_len, t_cell);
}

// ---- entry points --------------------------------------------------------------------------
//
// A ray may take several passes (dispatches): each pass goes at most `pass_budget` cells (split)
// or samples (stepping) further and leaves the ray's state in `state`. Some drivers bound the
// loop iterations of one invocation (Mesa's llvmpipe stops after 65535, counting nested loops),
// which would cut long rays short; on GPUs without such a bound the host uses one pass. The walk
// resumes bit-identically: it only needs its cell and current time, since each axis' next
// crossing is always `plane_time` of the current cell.

struct GridRay {
    o: vec3<f32>,   // box entry, grid units
    len: f32,       // length inside the box (world), −1 for a miss
    d: vec3<f32>,   // direction, grid units per world length
}

fn load_ray(i: u32) -> GridRay {
    let r0 = rays[2u * i];
    let r1 = rays[2u * i + 1u];
    return GridRay(r0.xyz, r0.w, r1.xyz);
}

fn load_state(i: u32) -> RayState {
    if P.first_pass != 0u {
        return RayState(vec4<f32>(0.0), vec4<f32>(1.0, 0.0, 0.0, 0.0), vec4<i32>(0));
    }
    return state[i];
}

fn walk_resume(o: vec3<f32>, d: vec3<f32>, len: f32, st: RayState) -> Walk {
    var w = walk_new(o, d, len);
    if P.first_pass == 0u {
        w.cell = st.cell.xyz;
        w.t_cur = st.s1.y;
        for (var a = 0u; a < 3u; a++) {
            if w.step[a] != 0 {
                w.t_next[a] = plane_time(&w, a, w.cell[a]);
            }
        }
    }
    return w;
}

@compute @workgroup_size(64)
fn split_main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = P.ray_offset + gid.x;
    if i >= P.n_rays {
        return;
    }
    var st = load_state(i);
    if bitcast<u32>(st.s1.w) != 0u {
        return; // finished in an earlier pass
    }
    let ray = load_ray(i);
    let o = ray.o;
    let len = ray.len;
    let d = ray.d;
    var acc = Acc(st.s0.xyz, st.s0.w, st.s1.x, u32(st.cell.w), i == P.debug_ray);
    var finished = true;
    if len >= 0.0 {
        var w = walk_resume(o, d, len, st);
        // Per unit length of the ray, share of the quadrature budget (§6.7).
        let tol_per_len = select(P.quad_tol, P.quad_tol / len, len > 0.0);
        var cells = 0u;
        loop {
            if w.done {
                break;
            }
            if cells >= P.pass_budget {
                finished = false;
                st.cell = vec4<i32>(w.cell, 0);
                st.s1.y = w.t_cur;
                break;
            }
            cells += 1u;
            if P.skip_empty != 0u {
                var alive = true;
                while block_empty(w.cell) {
                    if !skip_block(&w) {
                        alive = false;
                        break;
                    }
                }
                if !alive {
                    break;
                }
            }
            var seg: CellSeg;
            if !walk_next(&w, &seg) {
                break;
            }
            let l = seg.t1 - seg.t0;
            if l <= 0.0 {
                continue;
            }
            let c = corners(seg.cell);
            var lo = c[0];
            var hi = c[0];
            for (var j = 1u; j < 8u; j++) {
                lo = min(lo, c[j]);
                hi = max(hi, c[j]);
            }
            // The interpolant stays inside the corner range: σ = 0 there means no absorption
            // and no emission, so skipping is exact (§6.3). Missing data is transparent.
            if lo <= MISSING_BELOW || empty_on(lo, hi, upper(lo)) {
                continue;
            }
            let local = clamp(o + seg.t0 * d - vec3<f32>(seg.cell), vec3<f32>(0.0), vec3<f32>(1.0));
            let cubic = cell_cubic(c, local, d);
            // Then the cubic's own range along the ray, as on the CPU (`cells`).
            let r = cubic_range(cubic, l);
            if r.x > hi || r.y < lo {
                lo = r.x;
                hi = r.y;
            } else {
                lo = max(lo, r.x);
                hi = min(hi, r.y);
            }
            let k_lo = upper(lo);
            if empty_on(lo, hi, k_lo) {
                continue;
            }
            if !split_cell(&acc, cubic, l, k_lo, hi, tol_per_len, seg.t0) {
                break;
            }
        }
    }
    st.s0 = vec4<f32>(acc.rgb, acc.a);
    st.s1.x = acc.trans;
    st.cell.w = i32(acc.nrec);
    if finished {
        st.s1.w = bitcast<f32>(1u);
        out[i] = vec4<f32>(acc.rgb, acc.a);
        if acc.rec {
            records[0] = vec4<f32>(f32(acc.nrec), 0.0, 0.0, 0.0);
        }
    }
    state[i] = st;
}

// Constant stepping (DESIGN §5): each step sampled at its midpoint, a last partial step at its
// own midpoint weighted by its length; α_i = 1 − exp(−σ_i Δ_i), composited front to back.
@compute @workgroup_size(64)
fn stepping_main(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = P.ray_offset + gid.x;
    if i >= P.n_rays {
        return;
    }
    var st = load_state(i);
    if bitcast<u32>(st.s1.w) != 0u {
        return;
    }
    let ray = load_ray(i);
    let o = ray.o;
    let len = ray.len;
    let d = ray.d;
    var rgb = st.s0.xyz;
    var a = st.s0.w;
    var trans = st.s1.x;
    var k = bitcast<u32>(st.s1.z);
    var finished = true;
    if len >= 0.0 {
        let step = P.step;
        let n_full = u32(floor(len / step));
        let rest = len - f32(n_full) * step;
        let n = select(n_full, n_full + 1u, rest > 0.0);
        let k_end = min(n, k + min(P.pass_budget, n));
        var stop = false;
        for (; k < k_end; k++) {
            var t: f32;
            var dt: f32;
            if k < n_full {
                t = (f32(k) + 0.5) * step;
                dt = step;
            } else {
                t = f32(n_full) * step + 0.5 * rest;
                dt = rest;
            }
            let v = sample(o + t * d);
            if v.missing {
                continue;
            }
            let s = tf_eval(v.value);
            if s.sigma == 0.0 {
                continue;
            }
            let w = trans * -expm1(-s.sigma * dt);
            rgb += w * s.color;
            a += w;
            trans -= w;
            if trans < P.ert {
                stop = true;
                break;
            }
        }
        finished = stop || k >= n;
    }
    st.s0 = vec4<f32>(rgb, a);
    st.s1.x = trans;
    st.s1.z = bitcast<f32>(k);
    if finished {
        st.s1.w = bitcast<f32>(1u);
        out[i] = vec4<f32>(rgb, a);
    }
    state[i] = st;
}
