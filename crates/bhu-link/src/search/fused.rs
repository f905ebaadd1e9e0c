//! The search walk for 2 ≤ n ≤ 8 UAVs: the last two levels of the depth-first walk in fused,
//! const-generic kernels, with the parts of the last level that do not depend on level n − 2
//! hoisted into a per-codeword cache, two leaves per pass over the resource elements, and the
//! logarithms of a leaf skipped when a bound proves it cannot become the optimum.
//!
//! # What is hoisted, and why the results are bit-identical
//! Write J = n − 1 (the leaf level, UAV J's codeword c varies fastest) and K = n − 2. Level J's row
//! of the LDLᴴ factor, its pivot and its row of L⁻¹ are, per resource element (as in the former
//! fused kernel, kept in `bit_identity.rs`):
//!
//! ```text
//! l_Ji = (conj(A_iJ) − Σ_{t<i} l_Jt q_it) · (1/d_i)        i < J
//! d_J  = A_JJ − Σ_{t<J} d_t |l_Jt|²                        (t ascending)
//! m_Ji = −l_Ji − Σ_{i<t<J} l_Jt m_ti                         (t ascending)
//! [A⁻¹]_ii = s_{K,i} + |m_Ji|² / d_J,   [A⁻¹]_JJ = 1/d_J
//! ```
//!
//! For i ≤ K − 1 = n − 3, l_Ji reads only A_iJ (codewords c_i and c) and levels ≤ i of the prefix,
//! so it depends on (c_0, …, c_{n−3}, c) and not on c_K. The same holds for the partial sums of d_J
//! and of m_Ji (i ≤ K − 1) over t ≤ K − 1. These partial values are computed once per codeword c
//! whenever one of the levels 0..K changes (once per 32 × 32 leaves for n = 4) and stored in a cache;
//! the leaf kernel finishes each sum with its last term (t = K), in the same order as before. Also
//! m_JK = −l_JK, so |m_JK|² is the |l_JK|² already formed for d_J (the same two products and sum).
//! Every resource element goes through the same IEEE operations in the same order (Rust never
//! contracts a·b + c into an FMA), so the rates, and with them the optimum and the tie-break, are
//! bit-identical to the former walk whatever SIMD width the kernel compiles to (`bit_identity.rs`
//! checks this for every build the CPU can run). The logarithm filter ([`may_improve`]) only skips
//! leaves that provably cannot replace a best, so it changes nothing either.
//!
//! # FLOPs per combination
//! Per resource element of a leaf, counting a real add, subtract, multiply or divide as one FLOP
//! (negations and the `max` clamps not counted):
//! - l_JK: K complex multiply-subtracts (4 mul + 4 add/sub each), times 1/d_K (2 mul): 8K + 2;
//! - |l_JK|² (2 mul + 1 add), d_J = cached partial − d_K·|l_JK|² (1 mul + 1 sub), 1/d_J (1 div): 6;
//! - for i < K: m_Ji = cached partial − l_JK·m_Ki (4 mul + 4 add/sub), [A⁻¹]_ii = s + |m|²/d_J
//!   (3 mul + 2 add), the running product (1 mul): 14K;
//! - [A⁻¹]_KK = s + |l_JK|²/d_J (2), running products of [A⁻¹]_KK and [A⁻¹]_JJ (2): 4.
//!
//! That is 22K + 12 FLOPs per element: 56 for n = 4 (32 multiplies, 23 adds, 1 divide), so
//! 56 · 72 = 4,032 FLOPs per combination at 72 resource elements. Level K (43 FLOPs per element,
//! once per 32 leaves) and the cache (30 per element and codeword, 32 codewords once per 1,024
//! leaves) add 43 · 72/32 + 30 · 72/32 ≈ 165 per combination: ≈ 4,200 FLOPs per combination, or
//! 4.4 GFLOP for the 1,048,576 combinations of 4 UAVs × 32 codewords. The former kernel recomputed
//! the hoisted parts at every leaf: 89 FLOPs per element, ≈ 6,500 per combination with its upper
//! levels (6.8 GFLOP).
//!
//! The 32 multiplies per element bound the kernel from below at 4 cycles per element (one 8-wide
//! multiply per cycle: two 256-bit multiply pipes on Zen 4), 288 cycles per combination, i.e. 14
//! of the machine's 16 FLOPs per cycle (two FMA pipes, or two multiply and two add pipes). In
//! practice the vector loads (about 20 per block of 8 elements and leaf, with two leaves sharing
//! level K's; one 512-bit load per cycle) and the dependency chains through the division keep it
//! at about a third of that: 34 GFLOP/s on the 2-core development machine, 30 % of its measured
//! 113 GFLOP/s (`examples/flops_peak.rs`).

use std::cmp::Ordering;

use super::{record, renormalise, Best, Objective, State, Tables, LANES};

type V = [f64; LANES];

/// Reads LANES values at `p + o`.
///
/// # Safety
/// `p .. p + o + LANES` must lie in one live allocation of f64.
#[inline(always)]
unsafe fn ld(p: *const f64, o: usize) -> V {
    // SAFETY: guaranteed by the caller.
    unsafe { (p.add(o) as *const V).read_unaligned() }
}

/// Writes LANES values at `p + o`.
///
/// # Safety
/// `p .. p + o + LANES` must lie in one live, exclusively borrowed allocation of f64.
#[inline(always)]
unsafe fn st(p: *mut f64, o: usize, v: V) {
    // SAFETY: guaranteed by the caller.
    unsafe { (p.add(o) as *mut V).write_unaligned(v) }
}

/// Field offsets (in units of LANES values) of one block of level K as the leaf kernel reads it:
/// q_Kt (t < K), 1/d_K, d_K, m_Ki (i < K), s_Ki (i ≤ K).
#[derive(Clone, Copy)]
struct Pk {
    k: usize,
}

impl Pk {
    const fn q_re(self, t: usize) -> usize {
        t
    }
    const fn q_im(self, t: usize) -> usize {
        self.k + t
    }
    const fn dinv(self) -> usize {
        2 * self.k
    }
    const fn d(self) -> usize {
        2 * self.k + 1
    }
    const fn m_re(self, i: usize) -> usize {
        2 * self.k + 2 + i
    }
    const fn m_im(self, i: usize) -> usize {
        3 * self.k + 2 + i
    }
    const fn s(self, i: usize) -> usize {
        4 * self.k + 2 + i
    }
    /// Fields per block.
    const fn fields(self) -> usize {
        5 * self.k + 3
    }
}

/// Row offsets (in units of LANES values) of one block of the cache of one leaf codeword c:
/// l_Jt (t < K), the partial m_Ji (i < K − 1; m_J,K−1 starts at −l_J,K−1) and the partial d_J.
#[derive(Clone, Copy)]
struct Rc {
    k: usize,
}

impl Rc {
    const fn km1(self) -> usize {
        self.k.saturating_sub(1)
    }
    const fn lc_re(self, t: usize) -> usize {
        t
    }
    const fn lc_im(self, t: usize) -> usize {
        self.k + t
    }
    const fn mc_re(self, i: usize) -> usize {
        2 * self.k + i
    }
    const fn mc_im(self, i: usize) -> usize {
        2 * self.k + self.km1() + i
    }
    const fn dc(self) -> usize {
        2 * self.k + 2 * self.km1()
    }
    /// Rows per block.
    const fn rows(self) -> usize {
        self.dc() + 1
    }
}

/// Read-only data shared by every task: the chords of the logarithm filter.
pub(super) struct Shared {
    chords: Log2Chords,
}

impl Shared {
    pub(super) fn new() -> Self {
        Shared {
            chords: Log2Chords::new(),
        }
    }
}

/// Per-thread buffers of the fused walk, reused across tasks.
pub(super) struct Scratch {
    state: State,
    /// Level K packed per block (see [`Pk`]).
    pk: Vec<f64>,
    /// The cache of every leaf codeword, `[c][block][row][LANES]` (see [`Rc`]).
    cache: Vec<f64>,
}

impl Scratch {
    pub(super) fn new(t: &Tables) -> Self {
        let (n, e_len) = (t.n, t.res);
        let k = n.saturating_sub(2);
        Scratch {
            state: State::new(n, e_len),
            pk: vec![0.0; Pk { k }.fields() * e_len],
            cache: vec![0.0; t.codewords * Rc { k }.rows() * e_len],
        }
    }
}

/// Copies level K of `state` into `pk` (see [`Pk`]).
#[inline(always)]
fn pack_level_k<const N: usize>(state: &State, pk: &mut [f64]) {
    let k = N - 2;
    let f = Pk { k };
    let e_len = state.e;
    let v = |a: &'_ [f64], o: usize| -> *const f64 { a[o..o + e_len].as_ptr() };
    // (field, source) of every field; each source holds e_len values.
    let mut src = [(0usize, std::ptr::null::<f64>()); 5 * 8 + 3];
    let mut fields = 0;
    let mut add = |field: usize, p: *const f64| {
        src[fields] = (field, p);
        fields += 1;
    };
    for t in 0..k {
        add(f.q_re(t), v(&state.q_re, state.at(k, t)));
        add(f.q_im(t), v(&state.q_im, state.at(k, t)));
        add(f.m_re(t), v(&state.m_re, state.at(k, t)));
        add(f.m_im(t), v(&state.m_im, state.at(k, t)));
    }
    add(f.dinv(), v(&state.dinv, k * e_len));
    add(f.d(), v(&state.d, k * e_len));
    for i in 0..=k {
        add(f.s(i), v(&state.s, state.at(k, i)));
    }
    assert!(fields == f.fields() && pk.len() == f.fields() * e_len && e_len.is_multiple_of(LANES));
    let out = pk.as_mut_ptr();
    for e0 in (0..e_len).step_by(LANES) {
        for &(field, p) in &src[..fields] {
            // SAFETY: p holds e_len values and e0 + LANES ≤ e_len; the destination is field
            // `field` < f.fields() of block e0 / LANES of pk (length asserted above).
            unsafe { st(out, e0 * f.fields() + field * LANES, ld(p, e0)) };
        }
    }
}

/// Fills the cache of every leaf codeword from levels 0..K of `state` (set, with their choices).
/// Same operations, in the same order, as [`State::push`] for level J up to t = K − 1.
#[inline(always)]
fn build_cache<const N: usize>(state: &State, t: &Tables, cache: &mut [f64]) {
    let (j, k) = (N - 1, N - 2);
    let r = Rc { k };
    let e_len = state.e;
    assert!(e_len.is_multiple_of(LANES) && cache.len() == t.codewords * r.rows() * e_len);
    let v = |a: &'_ [f64], o: usize| -> *const f64 { a[o..o + e_len].as_ptr() };
    let null = std::ptr::null::<f64>();
    // Rows of the prefix the cache reads, each e_len values: q_it, m_ti (t < i < K), d_t, 1/d_t.
    let (mut q_re, mut q_im) = ([[null; N]; N], [[null; N]; N]);
    let (mut m_re, mut m_im) = ([[null; N]; N], [[null; N]; N]);
    let (mut d, mut dinv) = ([null; N], [null; N]);
    for i in 0..k {
        for tt in 0..i {
            q_re[i][tt] = v(&state.q_re, state.at(i, tt));
            q_im[i][tt] = v(&state.q_im, state.at(i, tt));
            m_re[i][tt] = v(&state.m_re, state.at(i, tt));
            m_im[i][tt] = v(&state.m_im, state.at(i, tt));
        }
        d[i] = v(&state.d, i * e_len);
        dinv[i] = v(&state.dinv, i * e_len);
    }
    let per_c = r.rows() * e_len;
    for (c, cache_c) in cache.chunks_exact_mut(per_c).enumerate() {
        let a_jj = t.diag(j, c).as_ptr();
        let (mut a_re, mut a_im) = ([null; N], [null; N]);
        for i in 0..k {
            let (re, im) = t.pair(i, j, state.choice[i], c);
            (a_re[i], a_im[i]) = (v(re, 0), v(im, 0));
        }
        let out = cache_c.as_mut_ptr();
        for e0 in (0..e_len).step_by(LANES) {
            // SAFETY: every pointer above holds e_len values (sliced with bounds checks) and
            // e0 + LANES ≤ e_len; the stores go to rows < r.rows() of block e0 / LANES of cache_c.
            unsafe {
                let blk = out.add(e0 * r.rows());
                let mut lc_re = [[0.0; LANES]; N];
                let mut lc_im = [[0.0; LANES]; N];
                for i in 0..k {
                    let mut v_re = ld(a_re[i], e0);
                    let mut v_im = ld(a_im[i], e0).map(|x| -x);
                    for tt in 0..i {
                        let (qr, qi) = (ld(q_re[i][tt], e0), ld(q_im[i][tt], e0));
                        for x in 0..LANES {
                            v_re[x] -= lc_re[tt][x] * qr[x] - lc_im[tt][x] * qi[x];
                            v_im[x] -= lc_re[tt][x] * qi[x] + lc_im[tt][x] * qr[x];
                        }
                    }
                    let dv = ld(dinv[i], e0);
                    for x in 0..LANES {
                        lc_re[i][x] = v_re[x] * dv[x];
                        lc_im[i][x] = v_im[x] * dv[x];
                    }
                    st(blk, r.lc_re(i) * LANES, lc_re[i]);
                    st(blk, r.lc_im(i) * LANES, lc_im[i]);
                }
                let mut dc = ld(a_jj, e0);
                for tt in 0..k {
                    let d_t = ld(d[tt], e0);
                    for x in 0..LANES {
                        dc[x] -=
                            d_t[x] * (lc_re[tt][x] * lc_re[tt][x] + lc_im[tt][x] * lc_im[tt][x]);
                    }
                }
                st(blk, r.dc() * LANES, dc);
                for i in 0..r.km1() {
                    let (mut mr, mut mi) = (lc_re[i].map(|v| -v), lc_im[i].map(|v| -v));
                    for tt in i + 1..k {
                        let (pr, pi) = (ld(m_re[tt][i], e0), ld(m_im[tt][i], e0));
                        for x in 0..LANES {
                            mr[x] -= lc_re[tt][x] * pr[x] - lc_im[tt][x] * pi[x];
                            mi[x] -= lc_re[tt][x] * pi[x] + lc_im[tt][x] * pr[x];
                        }
                    }
                    st(blk, r.mc_re(i) * LANES, mr);
                    st(blk, r.mc_im(i) * LANES, mi);
                }
            }
        }
    }
}

/// Fields per block of the first half of a leaf: l_JK re, im, 1/d_J, |l_JK|².
const BUF: usize = 4;

/// First half of a leaf, one block at `e0`: l_JK, 1/d_J and |l_JK|² into `o` (`[l_re, l_im, dinv,
/// |l|²]`, [`BUF`] fields).
///
/// # Safety
/// `p` and `cb` point at block e0 / LANES of level K packed and of the leaf codeword's cache, `o`
/// at [`BUF`] · LANES writable values, and `a` at element e0 of the re and im streams of A_KJ, each
/// at least LANES long.
#[inline(always)]
unsafe fn first_half<const N: usize>(
    p: *const f64,
    a: (*const f64, *const f64),
    cb: *const f64,
    o: *mut f64,
) {
    let k = N - 2;
    let (f, r) = (Pk { k }, Rc { k });
    // SAFETY: every offset below is one of the fields of one block (guaranteed by the caller).
    unsafe {
        let mut v_re = ld(a.0, 0);
        let mut v_im = ld(a.1, 0).map(|x| -x);
        for tt in 0..k {
            let (lc_re, lc_im) = (ld(cb, r.lc_re(tt) * LANES), ld(cb, r.lc_im(tt) * LANES));
            let (q_re, q_im) = (ld(p, f.q_re(tt) * LANES), ld(p, f.q_im(tt) * LANES));
            for x in 0..LANES {
                v_re[x] -= lc_re[x] * q_re[x] - lc_im[x] * q_im[x];
                v_im[x] -= lc_re[x] * q_im[x] + lc_im[x] * q_re[x];
            }
        }
        let dinv_k = ld(p, f.dinv() * LANES);
        let (mut l_re, mut l_im) = ([0.0; LANES], [0.0; LANES]);
        for x in 0..LANES {
            l_re[x] = v_re[x] * dinv_k[x];
            l_im[x] = v_im[x] * dinv_k[x];
        }
        let d_k = ld(p, f.d() * LANES);
        let mut d = ld(cb, r.dc() * LANES);
        let mut l_sq = [0.0; LANES];
        for x in 0..LANES {
            l_sq[x] = l_re[x] * l_re[x] + l_im[x] * l_im[x];
            d[x] -= d_k[x] * l_sq[x];
        }
        let mut dinv = [0.0; LANES];
        for x in 0..LANES {
            dinv[x] = 1.0 / d[x].max(1.0);
        }
        st(o, 0, l_re);
        st(o, LANES, l_im);
        st(o, 2 * LANES, dinv);
        st(o, 3 * LANES, l_sq);
    }
}

/// Second half of a leaf, one block: the rows of L⁻¹ from the first half's `o` and the products of
/// the diagonal of A⁻¹ into `prod`.
///
/// # Safety
/// As for [`first_half`].
#[inline(always)]
unsafe fn second_half<const N: usize>(
    p: *const f64,
    cb: *const f64,
    o: *const f64,
    prod: &mut [[f64; LANES]; N],
) {
    let k = N - 2;
    let (f, r) = (Pk { k }, Rc { k });
    // SAFETY: every offset below is one of the fields of one block (guaranteed by the caller).
    unsafe {
        let (l_re, l_im, dinv) = (ld(o, 0), ld(o, LANES), ld(o, 2 * LANES));
        let l_sq = ld(o, 3 * LANES);
        for (i, prod_i) in prod.iter_mut().enumerate().take(k) {
            let (mut m_re, mut m_im) = if i + 1 == k {
                (
                    ld(cb, r.lc_re(i) * LANES).map(|v| -v),
                    ld(cb, r.lc_im(i) * LANES).map(|v| -v),
                )
            } else {
                (ld(cb, r.mc_re(i) * LANES), ld(cb, r.mc_im(i) * LANES))
            };
            let (p_re, p_im) = (ld(p, f.m_re(i) * LANES), ld(p, f.m_im(i) * LANES));
            let s_prev = ld(p, f.s(i) * LANES);
            for x in 0..LANES {
                m_re[x] -= l_re[x] * p_re[x] - l_im[x] * p_im[x];
                m_im[x] -= l_re[x] * p_im[x] + l_im[x] * p_re[x];
                let diag = s_prev[x] + (m_re[x] * m_re[x] + m_im[x] * m_im[x]) * dinv[x];
                prod_i[x] *= diag.max(1e-18);
            }
        }
        // m_JK = −l_JK, so |m_JK|² is the |l_JK|² of the first half (the same two products and
        // sum, bit for bit).
        let s_prev = ld(p, f.s(k) * LANES);
        for x in 0..LANES {
            let diag = s_prev[x] + l_sq[x] * dinv[x];
            prod[k][x] *= diag.max(1e-18);
        }
        for x in 0..LANES {
            prod[N - 1][x] *= dinv[x].max(1e-18);
        }
    }
}

/// Π_e [A⁻¹]_uu of every UAV u of one leaf, as LANES renormalised lane products in [1, 2) and a
/// binary exponent: the former kernel's rate is R_u = −(log₂ m_u + exponent_u)/E with
/// m_u = 1 · lane_0 · lane_1 ⋯ lane_7 multiplied in that order.
pub(super) struct Products<const N: usize> {
    lanes: [[f64; LANES]; N],
    exponent: [i64; N],
}

/// Chords of log₂ on [1, 2] at the points 1 + i/[`CHORDS`]: `(log₂ a_i, slope_i)`.
pub(super) struct Log2Chords([(f64, f64); CHORDS]);

/// Number of chords of [`Log2Chords`].
const CHORDS: usize = 64;

impl Log2Chords {
    pub(super) fn new() -> Self {
        let mut chords = [(0.0, 0.0); CHORDS];
        for (i, c) in chords.iter_mut().enumerate() {
            let (a, b) = (
                1.0 + i as f64 / CHORDS as f64,
                1.0 + (i + 1) as f64 / CHORDS as f64,
            );
            *c = (a.log2(), (b.log2() - a.log2()) * CHORDS as f64);
        }
        Log2Chords(chords)
    }

    /// A lower bound of log₂ m for a positive normal m, short of it by < 5·10⁻⁵ (see
    /// [`Products::rate_upper_bounds`]).
    #[inline(always)]
    fn lower(&self, m: f64) -> f64 {
        const EXP_MASK: u64 = 0x7ff << 52;
        let bits = m.to_bits();
        let k = ((bits & EXP_MASK) >> 52) as i64 - 1023;
        let f = f64::from_bits((bits & !EXP_MASK) | (1023u64 << 52));
        let i = ((bits >> (52 - CHORDS.trailing_zeros())) as usize) & (CHORDS - 1);
        let (log2_a, slope) = self.0[i];
        let a = 1.0 + i as f64 / CHORDS as f64;
        k as f64 + (log2_a + (f - a) * slope - 1e-9)
    }
}

impl<const N: usize> Products<N> {
    /// The rates, bit for bit as the former kernel computed them.
    #[inline(always)]
    fn rates(&self, res_true: usize, out: &mut [f64; N]) {
        for ((out, lanes), &exponent) in out.iter_mut().zip(&self.lanes).zip(&self.exponent) {
            let mantissa: f64 = lanes.iter().product();
            *out = -(mantissa.log2() + exponent as f64) / res_true as f64;
        }
    }

    /// Coarse upper bounds of the rates, from the chord log₂ f ≥ f − 1 over all of [1, 2] on each
    /// lane (short of log₂ f by < 0.087 per lane); proof as for [`Products::rate_upper_bounds`]
    /// with Σ (l_x − 1), summed in a tree, in place of the chord bound of log₂ m̃.
    #[inline(always)]
    fn coarse_rate_upper_bounds(&self, res_true: usize) -> [f64; N] {
        let mut out = [0.0; N];
        for (o, l) in out.iter_mut().zip(&self.lanes) {
            let d = l.map(|v| v - 1.0);
            *o = ((d[0] + d[4]) + (d[2] + d[6])) + ((d[1] + d[5]) + (d[3] + d[7]));
        }
        let res = res_true as f64;
        for (o, &e) in out.iter_mut().zip(&self.exponent) {
            *o = -((*o - 1e-9) + e as f64) / res;
        }
        out
    }

    /// Upper bounds r̂_u ≥ R_u of the rates [`Products::rates`] returns, without a logarithm, or
    /// `None` where a lane product is not a positive normal number (it always is: the lanes are
    /// renormalised into [1, 2)).
    ///
    /// Proof that r̂_u ≥ R_u. (0) Every lane l_x lies in [1, 2): it is the mantissa left by
    /// [`renormalise`] of a product of positive factors. (1) m̃ = ((l₀l₁)(l₂l₃))((l₄l₅)(l₆l₇)),
    /// the lanes multiplied in a tree, and the sequential m_u are each the exact product times
    /// (1 + δ), |δ| ≤ 8·2⁻⁵³, so
    /// |log₂ m̃ − log₂ m_u| < 3·10⁻¹⁵. (2) Write m̃ = 2^k·f, f ∈ [1, 2), both exact from the bits,
    /// and a = 1 + i/64 ≤ f < b = a + 1/64 with i the top 6 bits of f's fraction. log₂ is concave,
    /// so on [a, b] it lies above its chord: log₂ f ≥ log₂ a + (f − a)·(log₂ b − log₂ a)/(b − a),
    /// short of it by at most (b − a)²/(8 a² ln 2) < 5·10⁻⁵. (3) Evaluated in floating point
    /// (f − a is exact by Sterbenz' lemma; libm's log₂ of the table points within an ulp; a few
    /// roundings of values < 2; adding the integer k rounds by half an ulp of ≤ 2¹⁰), the chord
    /// value errs by < 10⁻¹²; libm's log₂ m_u errs by at most an ulp (< 2.3·10⁻¹³). The bound
    /// subtracts 10⁻⁹, far above (1) + (3), so L ≤ fl(log₂ m_u). IEEE rounding is monotone, so
    /// fl(−fl(L + exponent)/E) ≥ fl(−fl(fl(log₂ m_u) + exponent)/E) = R_u.
    #[inline(always)]
    fn rate_upper_bounds(&self, chords: &Log2Chords, res_true: usize) -> Option<[f64; N]> {
        // In separate loops over the UAVs, so that each compiles to SIMD across them.
        let mut m = [0.0; N];
        for (m, l) in m.iter_mut().zip(&self.lanes) {
            *m = ((l[0] * l[1]) * (l[2] * l[3])) * ((l[4] * l[5]) * (l[6] * l[7]));
        }
        if !m.iter().all(|&m| m.is_finite() & (m >= f64::MIN_POSITIVE)) {
            return None;
        }
        let mut out = [0.0; N];
        for (o, &m) in out.iter_mut().zip(&m) {
            *o = chords.lower(m);
        }
        let res = res_true as f64;
        for (o, &e) in out.iter_mut().zip(&self.exponent) {
            *o = -(*o + e as f64) / res;
        }
        Some(out)
    }
}

#[cfg(test)]
impl<const N: usize> Products<N> {
    pub(super) fn for_test(lanes: [[f64; LANES]; N], exponent: [i64; N]) -> Self {
        Products { lanes, exponent }
    }

    pub(super) fn rates_for_test(&self, res_true: usize, out: &mut [f64; N]) {
        self.rates(res_true, out)
    }

    pub(super) fn upper_for_test(&self, chords: &Log2Chords, res_true: usize) -> Option<[f64; N]> {
        self.rate_upper_bounds(chords, res_true)
    }

    pub(super) fn coarse_for_test(&self, res_true: usize) -> [f64; N] {
        self.coarse_rate_upper_bounds(res_true)
    }
}

/// Whether a leaf can replace the current best of any objective. `false` only where, for every
/// objective, the score of upper bounds of the rates is ≤ the best score: every score is
/// non-decreasing in each rate (sum, min, min of r/b with b > 0, each rounded monotonically), so
/// the exact score is then ≤ the best too and [`record`] would keep the best (it replaces only on a
/// strictly greater score). Skipping the logarithms of such a leaf changes nothing.
///
/// Two bounds, both proved in [`Products::rate_upper_bounds`]: the coarse one first (a few vector
/// operations; it lets about 2 % of the leaves of the 4-UAV benchmark through), then the chord one
/// (about 1 % through, mostly the first leaves of each task, before its best is high).
#[inline(always)]
fn may_improve<const N: usize>(
    best: &[Best],
    objectives: &[Objective],
    products: &Products<N>,
    chords: &Log2Chords,
    res_true: usize,
) -> bool {
    if !exceeds_some_best(
        best,
        objectives,
        &products.coarse_rate_upper_bounds(res_true),
    ) {
        return false;
    }
    let Some(upper) = products.rate_upper_bounds(chords, res_true) else {
        return true;
    };
    exceeds_some_best(best, objectives, &upper)
}

/// Whether the scores of `rates` exceed the best of any objective (anything but "≤", including an
/// unordered NaN, counts as exceeding).
#[inline(always)]
fn exceeds_some_best<const N: usize>(
    best: &[Best],
    objectives: &[Objective],
    rates: &[f64; N],
) -> bool {
    best.iter().zip(objectives).any(|(b, objective)| {
        !matches!(
            objective.score(rates).partial_cmp(&b.score),
            Some(Ordering::Less | Ordering::Equal)
        )
    })
}

/// The streams of one leaf: A_KJ of its codeword pair (re, im, e_len each) and its codeword's cache.
#[derive(Clone, Copy)]
struct LeafIn<'a> {
    a_re: &'a [f64],
    a_im: &'a [f64],
    cache: &'a [f64],
}

/// One or two leaves over one level-K prefix (`pk`, level K packed), in one loop over the blocks:
/// with two, the loads of level K serve both, and the two leaves' chains (each through a
/// division) are independent, so one overlaps the other. Writes the products of the diagonal of
/// A⁻¹ of leaf `x` to `out_x` and of `y` (when `TWO`) to `out_y`. Per resource element the
/// arithmetic is that of the former fused kernel (see the module docs).
#[inline(always)]
fn leaves<const N: usize, const TWO: bool>(
    pk: &[f64],
    x: LeafIn,
    y: LeafIn,
    out_x: &mut Products<N>,
    out_y: &mut Products<N>,
) {
    let k = N - 2;
    let (f, r) = (Pk { k }, Rc { k });
    let e_len = x.a_re.len();
    for leaf in [x, y] {
        assert!(leaf.a_re.len() == e_len && leaf.a_im.len() == e_len);
        assert!(leaf.cache.len() == r.rows() * e_len);
    }
    assert!(e_len.is_multiple_of(LANES) && pk.len() == f.fields() * e_len);
    let (fs, rs) = (f.fields() * LANES, r.rows() * LANES);
    let pk = pk.as_ptr();
    let (xa, xc) = ((x.a_re.as_ptr(), x.a_im.as_ptr()), x.cache.as_ptr());
    let (ya, yc) = ((y.a_re.as_ptr(), y.a_im.as_ptr()), y.cache.as_ptr());
    let mut prod_x = [[1.0f64; LANES]; N];
    let mut exps_x = [[0i64; LANES]; N];
    let mut prod_y = [[1.0f64; LANES]; N];
    let mut exps_y = [[0i64; LANES]; N];
    // `step_by` keeps LLVM from vectorising across blocks (with gathers): each block is one SIMD
    // vector per value.
    for e0 in (0..e_len).step_by(LANES) {
        let b = e0 / LANES;
        // SAFETY: block b < e_len / LANES of each stream lies inside it (lengths checked above);
        // the first halves go to local buffers of one block.
        unsafe {
            let p = pk.add(b * fs);
            let mut tx = [0.0; BUF * LANES];
            let mut ty = [0.0; BUF * LANES];
            first_half::<N>(
                p,
                (xa.0.add(e0), xa.1.add(e0)),
                xc.add(b * rs),
                tx.as_mut_ptr(),
            );
            if TWO {
                first_half::<N>(
                    p,
                    (ya.0.add(e0), ya.1.add(e0)),
                    yc.add(b * rs),
                    ty.as_mut_ptr(),
                );
            }
            second_half::<N>(p, xc.add(b * rs), tx.as_ptr(), &mut prod_x);
            if TWO {
                second_half::<N>(p, yc.add(b * rs), ty.as_ptr(), &mut prod_y);
            }
        }
        // Renormalise every 16 blocks: 16 factors ≥ 1e−18 cannot underflow.
        if b % 16 == 15 {
            for u in 0..N {
                renormalise(&mut prod_x[u], &mut exps_x[u]);
                if TWO {
                    renormalise(&mut prod_y[u], &mut exps_y[u]);
                }
            }
        }
    }
    for u in 0..N {
        renormalise(&mut prod_x[u], &mut exps_x[u]);
        out_x.exponent[u] = exps_x[u].iter().sum();
        if TWO {
            renormalise(&mut prod_y[u], &mut exps_y[u]);
            out_y.exponent[u] = exps_y[u].iter().sum();
        }
    }
    out_x.lanes = prod_x;
    if TWO {
        out_y.lanes = prod_y;
    }
}

/// How the fused walk splits into tasks: the task fixes the first `split_levels(n)` codewords.
pub(super) const fn split_levels(n: usize) -> usize {
    if n <= 3 {
        1
    } else {
        2
    }
}

/// Searches all completions of the prefix `task` (the first [`split_levels`] codewords, first
/// most significant) and returns the first best combination of each objective.
#[inline(always)]
pub(super) fn run_task<const N: usize>(
    t: &Tables,
    shared: &Shared,
    objectives: &[Objective],
    task: usize,
    scratch: &mut Scratch,
) -> Vec<Best> {
    let nc = t.codewords;
    let k = N - 2;
    let split = split_levels(N);
    let e_len = t.res;
    let Scratch { state, pk, cache } = scratch;
    let per_c = Rc { k }.rows() * e_len;
    assert!(state.n == N && state.e == e_len && cache.len() == nc * per_c);
    let mut best = vec![Best::NONE; objectives.len()];
    let mut code = [0usize; N];
    let mut rest = task;
    for slot in code[..split].iter_mut().rev() {
        *slot = rest % nc;
        rest /= nc;
    }
    for (jj, &c) in code[..split.min(k)].iter().enumerate() {
        state.push(t, jj, c);
    }
    let mut index = task as u64 * (nc as u64).pow((N - split) as u32);
    // Levels split..K are the outer odometer (empty for n ≤ 4); level K and the leaf level J are
    // the two inner loops. When the task fixes level K too (n = 2), its loop has one value.
    let outer = split.min(k)..k;
    for jj in outer.clone() {
        state.push(t, jj, 0);
    }
    let k_range = if split > k {
        code[k]..code[k] + 1
    } else {
        0..nc
    };
    let mut rates = [0.0; N];
    let mut products = [0, 1].map(|_| Products {
        lanes: [[1.0; LANES]; N],
        exponent: [0; N],
    });
    loop {
        build_cache::<N>(state, t, cache);
        for ck in k_range.clone() {
            state.push(t, k, ck);
            pack_level_k::<N>(state, pk);
            let leaf_in = |c: usize| -> LeafIn {
                let (a_re, a_im) = t.pair(k, N - 1, ck, c);
                LeafIn {
                    a_re,
                    a_im,
                    cache: &cache[c * per_c..(c + 1) * per_c],
                }
            };
            let mut c = 0;
            while c < nc {
                let two = c + 1 < nc;
                let (x, y) = (leaf_in(c), leaf_in(if two { c + 1 } else { c }));
                let [px, py] = &mut products;
                if two {
                    leaves::<N, true>(pk, x, y, px, py);
                } else {
                    leaves::<N, false>(pk, x, y, px, py);
                }
                for p in &products[..1 + usize::from(two)] {
                    if may_improve(&best, objectives, p, &shared.chords, t.res_true) {
                        p.rates(t.res_true, &mut rates);
                        record(&mut best, objectives, &rates, index);
                    }
                    index += 1;
                }
                c += 2;
            }
        }
        // Advance the outer odometer; done when it wraps.
        let mut jj = k;
        loop {
            if jj == outer.start {
                return best;
            }
            jj -= 1;
            code[jj] += 1;
            if code[jj] < nc {
                break;
            }
            code[jj] = 0;
        }
        for (lvl, &c) in code.iter().enumerate().take(k).skip(jj) {
            state.push(t, lvl, c);
        }
    }
}
