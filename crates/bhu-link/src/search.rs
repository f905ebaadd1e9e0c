//! Exact precoder search: the best codeword per UAV alone and the joint exhaustive search over all
//! |P|^n codeword combinations of n selected UAVs (paper §V: the labels the diffusion model learns).
//!
//! Objectives over the per-UAV rates R_u (eq. `Mean_Rate_UAV`):
//! - sum rate: max Σ_u R_u;
//! - min rate: max min_u R_u;
//! - min max-latency: min max_u D_u / (R_u·B) (eq. `transmission data1`, the latency term of eq.
//!   `objective`) for data sizes D_u in bits and bandwidth B in Hz.
//!
//! # How it is fast and still exact
//! With A = I + H_effᴴH_eff/σ², 1 + SINR_u = 1/[A⁻¹]_uu, so R_u = −(1/KS) Σ log₂[A⁻¹]_uu. For every UAV
//! and codeword the scaled effective columns h = √p H w / σ are computed once, and for every pair of
//! UAVs the inner products h_iᴴh_j of every codeword pair at every resource element. The search is a
//! depth-first walk over the UAVs: the LDLᴴ factorisation of A and the rows of L⁻¹ are extended one UAV
//! at a time, so a prefix of codewords is factorised once for all its completions. Per resource element
//! the diagonal of A⁻¹ is Σ_j |(L⁻¹)_ju|²/d_j. Products of the diagonal are accumulated with exponent
//! renormalisation, so one logarithm per UAV and combination suffices. Loops run over resource
//! elements in structure-of-arrays form (SIMD-friendly), and rayon splits the first one or two levels.
//! Ties are broken towards the smallest combination index (first UAV's codeword most significant), so
//! the answer does not depend on the thread count.
//!
//! For 2 ≤ n ≤ 8 the last two levels run in [`fused`]: the parts of the leaf level that do not
//! depend on level n − 2 are cached per codeword, two leaves share each pass over the resource
//! elements, and a leaf's logarithms are skipped when an upper bound of its rates proves it cannot
//! become a best. Every resource element sees the same IEEE operations in the same order in every
//! build (AVX-512, AVX2, baseline), so all builds and thread counts return the same bits, and the
//! same bits as the walk before these changes (`search/bit_identity.rs`).

use crate::codebook::Codebook;
use crate::mimo::UplinkChannel;
use crate::LinkError;
use rayon::prelude::*;

#[cfg(test)]
mod bit_identity;
mod fused;

/// What the search optimises.
#[derive(Clone, Debug, PartialEq)]
pub enum Objective {
    SumRate,
    MinRate,
    /// Minimise max_u bits_u / (R_u · bandwidth_hz); `bits` has one entry per selected UAV.
    MinMaxLatency {
        bits: Vec<f64>,
        bandwidth_hz: f64,
    },
}

impl Objective {
    /// Parses `sum-rate`, `min-rate` or `min-max-latency` (the latter needs bits and bandwidth).
    pub fn name(&self) -> &'static str {
        match self {
            Objective::SumRate => "sum-rate",
            Objective::MinRate => "min-rate",
            Objective::MinMaxLatency { .. } => "min-max-latency",
        }
    }

    /// A score where larger is better (the latency objective uses min_u R_u/D_u).
    #[inline(always)]
    fn score(&self, rates: &[f64]) -> f64 {
        match self {
            Objective::SumRate => rates.iter().sum(),
            Objective::MinRate => rates.iter().cloned().fold(f64::INFINITY, f64::min),
            Objective::MinMaxLatency { bits, .. } => rates
                .iter()
                .zip(bits)
                .map(|(r, b)| if *b > 0.0 { r / b } else { f64::INFINITY })
                .fold(f64::INFINITY, f64::min),
        }
    }

    /// The reported objective value: bit/s/Hz for the rate objectives, seconds for latency.
    pub fn value(&self, rates: &[f64]) -> f64 {
        match self {
            Objective::MinMaxLatency { bits, bandwidth_hz } => rates
                .iter()
                .zip(bits)
                .map(|(r, b)| crate::mimo::latency_s(*b, *r, *bandwidth_hz))
                .fold(0.0, f64::max),
            _ => self.score(rates),
        }
    }
}

/// Inputs of a search.
#[derive(Clone, Debug)]
pub struct SearchProblem<'a> {
    pub channel: &'a UplinkChannel,
    pub codebook: &'a Codebook,
    /// Selected UAVs (a_u = 1), in the order the result reports them.
    pub uavs: Vec<usize>,
    /// Transmit power p_u of each selected UAV (linear, same units as the channel's gain).
    pub powers: Vec<f64>,
    /// Noise variance σ² per receive antenna.
    pub noise_var: f64,
}

/// The optimum.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchResult {
    /// Flat codeword index per selected UAV.
    pub codewords: Vec<usize>,
    /// Objective value (bit/s/Hz, or seconds for min-max-latency).
    pub objective: f64,
    /// Rate R_u of each selected UAV at the optimum, bit/s/Hz.
    pub rates: Vec<f64>,
    /// Number of combinations evaluated (|P|^n).
    pub combinations: u64,
}

/// Default cap on |P|^n, so an accidental 256⁴ search is an error, not an hour of CPU.
pub const DEFAULT_MAX_COMBINATIONS: u64 = 1 << 30;

/// Precomputed per-codeword columns and their inner products.
struct Tables {
    n: usize,
    codewords: usize,
    /// Resource elements padded to a multiple of [`LANES`]; the padding holds A = I, whose
    /// [A⁻¹]_uu = 1 adds log₂ 1 = 0 to every rate sum.
    res: usize,
    /// True number of resource elements E = K·S (the divisor of the rate average).
    res_true: usize,
    /// 1 + ‖h_{j,c}‖² at every resource element: `[n][N][E]`.
    diag: Vec<f64>,
    /// h_{i,ci}ᴴ h_{j,cj} for i < j: `[pair][ci][cj][E]` split into re and im.
    pair_re: Vec<f64>,
    pair_im: Vec<f64>,
}

impl Tables {
    /// The tables of `p`, the inner products computed with the build `kernel` (the same bits in
    /// every build).
    fn new(p: &SearchProblem, kernel: Kernel) -> Self {
        let (ch, cb) = (p.channel, p.codebook);
        let (n, nc, e_true, rx) = (p.uavs.len(), cb.len(), ch.resource_elements(), ch.rx);
        let e_len = e_true.div_ceil(LANES) * LANES;
        let scale: Vec<f64> = p
            .powers
            .iter()
            .map(|&pw| (pw / p.noise_var).sqrt())
            .collect();
        // cols[j][c][r][e] split into re / im (resource elements contiguous, so the inner products
        // below run over them in SIMD, each element with the same operations in the same order).
        let col_len = e_len * rx;
        let mut cols_re = vec![0.0; n * nc * col_len];
        let mut cols_im = vec![0.0; n * nc * col_len];
        cols_re
            .par_chunks_mut(col_len)
            .zip(cols_im.par_chunks_mut(col_len))
            .enumerate()
            .for_each(|(jc, (re_out, im_out))| {
                let (j, c) = (jc / nc, jc % nc);
                let w = &cb.codewords[c].w;
                for e in 0..e_true {
                    let h = ch.matrix(p.uavs[j], e);
                    for r in 0..rx {
                        let v: crate::C64 = (0..ch.tx).map(|t| h[r * ch.tx + t] * w[t]).sum();
                        re_out[r * e_len + e] = v.re * scale[j];
                        im_out[r * e_len + e] = v.im * scale[j];
                    }
                }
            });
        let col = |j: usize, c: usize| (j * nc + c) * col_len;
        let mut diag = vec![0.0; n * nc * e_len];
        for j in 0..n {
            for c in 0..nc {
                for e in 0..e_len {
                    let o = col(j, c) + e;
                    // Padding columns are zero, so their diagonal is exactly 1.
                    let s: f64 = (0..rx)
                        .map(|r| cols_re[o + r * e_len].powi(2) + cols_im[o + r * e_len].powi(2))
                        .sum();
                    diag[(j * nc + c) * e_len + e] = 1.0 + s;
                }
            }
        }
        let pairs = n * n.saturating_sub(1) / 2;
        let block = nc * nc * e_len;
        let mut pair_re = vec![0.0; pairs * block];
        let mut pair_im = vec![0.0; pairs * block];
        let pair_list: Vec<(usize, usize)> = (0..n)
            .flat_map(|i| (i + 1..n).map(move |j| (i, j)))
            .collect();
        pair_re
            .par_chunks_mut(nc * e_len)
            .zip(pair_im.par_chunks_mut(nc * e_len))
            .enumerate()
            .for_each(|(row, (re_out, im_out))| {
                let (pair, ci) = (row / nc, row % nc);
                let (i, j) = pair_list[pair];
                let a = col(i, ci);
                let a = (&cols_re[a..a + col_len], &cols_im[a..a + col_len]);
                let b = col(j, 0);
                let b = (&cols_re[b..b + nc * col_len], &cols_im[b..b + nc * col_len]);
                pair_row(kernel, a, b, e_len, (re_out, im_out));
            });
        Self {
            n,
            codewords: nc,
            res: e_len,
            res_true: e_true,
            diag,
            pair_re,
            pair_im,
        }
    }

    #[inline(always)]
    fn pair_index(&self, i: usize, j: usize) -> usize {
        // Pairs (i, j), i < j, in row order.
        i * (2 * self.n - i - 1) / 2 + (j - i - 1)
    }

    #[inline(always)]
    fn diag(&self, j: usize, c: usize) -> &[f64] {
        let o = (j * self.codewords + c) * self.res;
        &self.diag[o..o + self.res]
    }

    #[inline(always)]
    fn pair(&self, i: usize, j: usize, ci: usize, cj: usize) -> (&[f64], &[f64]) {
        let nc = self.codewords;
        let o = ((self.pair_index(i, j) * nc + ci) * nc + cj) * self.res;
        (
            &self.pair_re[o..o + self.res],
            &self.pair_im[o..o + self.res],
        )
    }
}

/// Defines `fn $any(args…) body` and `fn $name(kernel: Kernel, args…)`, which calls `$any`
/// compiled for the build `kernel`: AVX-512, AVX2 + FMA or the baseline. The source is the same in
/// every build, so the IEEE operations are too (the kernels do not use FMA intrinsics).
macro_rules! kernel_dispatch {
    (
        $(#[$doc:meta])*
        fn $name:ident => $any:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block
    ) => {
        #[inline(always)]
        #[allow(clippy::too_many_arguments)]
        fn $any($($arg: $ty),*) $(-> $ret)? $body

        $(#[$doc])*
        #[allow(clippy::too_many_arguments)]
        fn $name(kernel: Kernel, $($arg: $ty),*) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,avx512dq,avx512vl,avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            unsafe fn avx512($($arg: $ty),*) $(-> $ret)? {
                $any($($arg),*)
            }
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            #[allow(clippy::too_many_arguments)]
            unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                $any($($arg),*)
            }
            match kernel {
                // SAFETY: `Kernel::Avx512` and `Kernel::Avx2` come only from `Kernel::available`,
                // which checked that the CPU has the features these functions are compiled for.
                #[cfg(target_arch = "x86_64")]
                Kernel::Avx512 => unsafe { avx512($($arg),*) },
                #[cfg(target_arch = "x86_64")]
                Kernel::Avx2 => unsafe { avx2($($arg),*) },
                Kernel::Portable => $any($($arg),*),
            }
        }
    };
}

kernel_dispatch! {
    /// One row of the pair table: h_{i,ci}ᴴ h_{j,cj} for every cj. `a` is column (i, ci) and `b` the
    /// columns (j, 0..N), each `[r][e]` with `e_len` elements per receive antenna; `out` is
    /// `[cj][e]` (re, im), zero on entry. Per element: s = 0, then s += conj(a_r)·b_r for r ascending,
    /// in every build.
    fn pair_row => pair_row_any(
        a: (&[f64], &[f64]),
        b: (&[f64], &[f64]),
        e_len: usize,
        out: (&mut [f64], &mut [f64]),
    ) {
        let col_len = a.0.len();
        for (cj, (sr, si)) in out
            .0
            .chunks_exact_mut(e_len)
            .zip(out.1.chunks_exact_mut(e_len))
            .enumerate()
        {
            let (b_re, b_im) = (
                &b.0[cj * col_len..(cj + 1) * col_len],
                &b.1[cj * col_len..(cj + 1) * col_len],
            );
            for (((ar, ai), br), bi) in
                a.0.chunks_exact(e_len)
                    .zip(a.1.chunks_exact(e_len))
                    .zip(b_re.chunks_exact(e_len))
                    .zip(b_im.chunks_exact(e_len))
            {
                for (((sr, si), (ar, ai)), (br, bi)) in sr
                    .iter_mut()
                    .zip(si.iter_mut())
                    .zip(ar.iter().zip(ai))
                    .zip(br.iter().zip(bi))
                {
                    // conj(a)·b
                    *sr += ar * br + ai * bi;
                    *si += ar * bi - ai * br;
                }
            }
        }
    }
}

/// Incremental LDLᴴ state of A for a prefix of chosen codewords, per resource element.
struct State {
    n: usize,
    e: usize,
    d: Vec<f64>,
    dinv: Vec<f64>,
    l_re: Vec<f64>,
    l_im: Vec<f64>,
    /// q[j][t] = d_t · conj(l_{j,t}).
    q_re: Vec<f64>,
    q_im: Vec<f64>,
    /// Row j of L⁻¹.
    m_re: Vec<f64>,
    m_im: Vec<f64>,
    /// s[j][u] = Σ_{t ≤ j} |(L⁻¹)_{t,u}|² / d_t (the diagonal of A⁻¹ once j = n − 1).
    s: Vec<f64>,
    choice: Vec<usize>,
    /// Scratch row, one resource-element vector.
    v_re: Vec<f64>,
    v_im: Vec<f64>,
}

impl State {
    fn new(n: usize, e: usize) -> Self {
        let z = |k: usize| vec![0.0; k];
        Self {
            n,
            e,
            d: z(n * e),
            dinv: z(n * e),
            l_re: z(n * n * e),
            l_im: z(n * n * e),
            q_re: z(n * n * e),
            q_im: z(n * n * e),
            m_re: z(n * n * e),
            m_im: z(n * n * e),
            s: z(n * n * e),
            choice: vec![0; n],
            v_re: z(e),
            v_im: z(e),
        }
    }

    #[inline]
    fn at(&self, j: usize, i: usize) -> usize {
        (j * self.n + i) * self.e
    }

    /// Adds level j with codeword c (levels 0..j are already set). Every loop runs over the resource
    /// elements of zipped slices, so it compiles to bounds-check-free SIMD.
    #[inline(always)]
    fn push(&mut self, t: &Tables, j: usize, c: usize) {
        let e_len = self.e;
        let n = self.n;
        let row = j * n * e_len;
        self.choice[j] = c;
        let (d_prev, d_rest) = self.d.split_at_mut(j * e_len);
        let (dinv_prev, dinv_rest) = self.dinv.split_at_mut(j * e_len);
        let (d_j, dinv_j) = (&mut d_rest[..e_len], &mut dinv_rest[..e_len]);
        let (_, l_row_re) = self.l_re.split_at_mut(row);
        let (_, l_row_im) = self.l_im.split_at_mut(row);
        let (q_prev_re, q_row_re) = self.q_re.split_at_mut(row);
        let (q_prev_im, q_row_im) = self.q_im.split_at_mut(row);
        let (m_prev_re, m_row_re) = self.m_re.split_at_mut(row);
        let (m_prev_im, m_row_im) = self.m_im.split_at_mut(row);
        let (s_prev, s_row) = self.s.split_at_mut(row);
        let (v_re, v_im) = (&mut self.v_re[..], &mut self.v_im[..]);
        let seg = |i: usize| i * e_len..(i + 1) * e_len;
        let prev = |r: usize, i: usize| (r * n + i) * e_len..(r * n + i + 1) * e_len;

        // Row j of L:  l_ji = (conj(A_ij) − Σ_{t<i} l_jt q_it) / d_i,  q_ji = d_i conj(l_ji).
        for i in 0..j {
            let (a_re, a_im) = t.pair(i, j, self.choice[i], c);
            for ((v, w), (ar, ai)) in v_re
                .iter_mut()
                .zip(v_im.iter_mut())
                .zip(a_re.iter().zip(a_im))
            {
                *v = *ar;
                *w = -*ai;
            }
            for tt in 0..i {
                let (lr, li) = (&l_row_re[seg(tt)], &l_row_im[seg(tt)]);
                let (qr, qi) = (&q_prev_re[prev(i, tt)], &q_prev_im[prev(i, tt)]);
                for ((v, w), ((lr, li), (qr, qi))) in v_re
                    .iter_mut()
                    .zip(v_im.iter_mut())
                    .zip(lr.iter().zip(li).zip(qr.iter().zip(qi)))
                {
                    *v -= lr * qr - li * qi;
                    *w -= lr * qi + li * qr;
                }
            }
            let (di, dinvi) = (&d_prev[seg(i)], &dinv_prev[seg(i)]);
            let (lr_out, rest_re) = l_row_re[i * e_len..].split_at_mut(e_len);
            let (li_out, rest_im) = l_row_im[i * e_len..].split_at_mut(e_len);
            let _ = (rest_re, rest_im);
            let (qr_out, qi_out) = (&mut q_row_re[seg(i)], &mut q_row_im[seg(i)]);
            for (((lr, li), (qr, qi)), ((v, w), (d, dv))) in lr_out
                .iter_mut()
                .zip(li_out.iter_mut())
                .zip(qr_out.iter_mut().zip(qi_out.iter_mut()))
                .zip(v_re.iter().zip(v_im.iter()).zip(di.iter().zip(dinvi)))
            {
                *lr = v * dv;
                *li = w * dv;
                *qr = d * *lr;
                *qi = -d * *li;
            }
        }
        // d_j = A_jj − Σ_t Re(l_jt q_jt)  (= A_jj − Σ_t d_t |l_jt|²).
        d_j.copy_from_slice(t.diag(j, c));
        for tt in 0..j {
            let (lr, li) = (&l_row_re[seg(tt)], &l_row_im[seg(tt)]);
            let (qr, qi) = (&q_row_re[seg(tt)], &q_row_im[seg(tt)]);
            for (d, ((lr, li), (qr, qi))) in
                d_j.iter_mut().zip(lr.iter().zip(li).zip(qr.iter().zip(qi)))
            {
                *d -= lr * qr - li * qi;
            }
        }
        // A ≥ I, so every Schur complement is ≥ 1; the clamp only absorbs rounding.
        for (d, dv) in d_j.iter_mut().zip(dinv_j.iter_mut()) {
            *d = d.max(1.0);
            *dv = 1.0 / *d;
        }
        // Row j of M = L⁻¹:  m_ji = −(l_ji + Σ_{i<t<j} l_jt m_ti).
        for i in 0..j {
            let (mr_out, mi_out) = (&mut m_row_re[seg(i)], &mut m_row_im[seg(i)]);
            for ((m, w), (lr, li)) in mr_out
                .iter_mut()
                .zip(mi_out.iter_mut())
                .zip(l_row_re[seg(i)].iter().zip(&l_row_im[seg(i)]))
            {
                *m = -lr;
                *w = -li;
            }
            for tt in i + 1..j {
                let (lr, li) = (&l_row_re[seg(tt)], &l_row_im[seg(tt)]);
                let (pr, pi) = (&m_prev_re[prev(tt, i)], &m_prev_im[prev(tt, i)]);
                for ((m, w), ((lr, li), (pr, pi))) in mr_out
                    .iter_mut()
                    .zip(mi_out.iter_mut())
                    .zip(lr.iter().zip(li).zip(pr.iter().zip(pi)))
                {
                    *m -= lr * pr - li * pi;
                    *w -= lr * pi + li * pr;
                }
            }
        }
        // s_ju = s_{j−1,u} + |m_ju|²/d_j,  s_jj = 1/d_j.
        for u in 0..j {
            let sp = &s_prev[prev(j - 1, u)];
            let (mr, mi) = (&m_row_re[seg(u)], &m_row_im[seg(u)]);
            for ((s, sp), ((mr, mi), dv)) in s_row[seg(u)]
                .iter_mut()
                .zip(sp)
                .zip(mr.iter().zip(mi).zip(dinv_j.iter()))
            {
                *s = sp + (mr * mr + mi * mi) * dv;
            }
        }
        s_row[seg(j)].copy_from_slice(dinv_j);
    }

    /// R_u of every UAV once all n levels are set: −(1/E) Σ_e log₂ [A⁻¹]_uu.
    #[inline(always)]
    fn rates(&self, res_true: usize, out: &mut [f64]) {
        let last = self.n - 1;
        for (u, r) in out.iter_mut().enumerate() {
            let o = self.at(last, u);
            *r = -log2_product(&self.s[o..o + self.e]) / res_true as f64;
        }
    }
}

/// SIMD width of the fused leaf kernel (resource elements per block).
const LANES: usize = 8;

/// Moves the binary exponent of each lane into `exps`, leaving mantissas in [1, 2).
#[inline(always)]
fn renormalise(prod: &mut [f64; LANES], exps: &mut [i64; LANES]) {
    const EXP_MASK: u64 = 0x7ff << 52;
    for x in 0..LANES {
        let bits = prod[x].to_bits();
        exps[x] += ((bits & EXP_MASK) >> 52) as i64 - 1023;
        prod[x] = f64::from_bits((bits & !EXP_MASK) | (1023u64 << 52));
    }
}

/// log₂ Π x_i for x_i ∈ (0, 1], with one logarithm: products of 16 are renormalised through the
/// exponent bits. Values are clamped below at 1e−18 (SINR ≤ 180 dB) so no chunk can underflow.
#[inline(always)]
fn log2_product(values: &[f64]) -> f64 {
    const EXP_MASK: u64 = 0x7ff << 52;
    let mut mantissa = 1.0f64;
    let mut exponent: i64 = 0;
    for chunk in values.chunks(16) {
        for &v in chunk {
            mantissa *= v.max(1e-18);
        }
        let bits = mantissa.to_bits();
        exponent += ((bits & EXP_MASK) >> 52) as i64 - 1023;
        mantissa = f64::from_bits((bits & !EXP_MASK) | (1023u64 << 52));
    }
    mantissa.log2() + exponent as f64
}

#[derive(Clone, Copy, Debug)]
struct Best {
    score: f64,
    index: u64,
}

impl Best {
    const NONE: Best = Best {
        score: f64::NEG_INFINITY,
        index: u64::MAX,
    };

    fn better(self, other: Best) -> Best {
        if other.score > self.score || (other.score == self.score && other.index < self.index) {
            other
        } else {
            self
        }
    }
}

fn validate(p: &SearchProblem, objective: &Objective) -> Result<(), LinkError> {
    let ch = p.channel;
    if p.uavs.is_empty() {
        return Err(LinkError::InvalidParameter(
            "select at least one UAV".into(),
        ));
    }
    if p.codebook.is_empty() {
        return Err(LinkError::InvalidParameter("empty codebook".into()));
    }
    if p.codebook.ports() != ch.tx {
        return Err(LinkError::Shape(format!(
            "codebook has {} ports but the channel has {} transmit antennas",
            p.codebook.ports(),
            ch.tx
        )));
    }
    if !(p.noise_var.is_finite() && p.noise_var > 0.0) {
        return Err(LinkError::InvalidParameter(format!(
            "noise variance must be positive and finite, got {}",
            p.noise_var
        )));
    }
    if p.powers.len() != p.uavs.len() {
        return Err(LinkError::Shape(format!(
            "{} powers for {} UAVs",
            p.powers.len(),
            p.uavs.len()
        )));
    }
    for (i, &u) in p.uavs.iter().enumerate() {
        if u >= ch.uavs {
            return Err(LinkError::InvalidParameter(format!(
                "UAV index {u} out of range: the channel has {} UAVs (0..{})",
                ch.uavs,
                ch.uavs - 1
            )));
        }
        if p.uavs[..i].contains(&u) {
            return Err(LinkError::InvalidParameter(format!(
                "UAV {u} selected twice"
            )));
        }
        if !(p.powers[i].is_finite() && p.powers[i] > 0.0) {
            return Err(LinkError::InvalidParameter(format!(
                "power of UAV {u} must be positive and finite, got {}",
                p.powers[i]
            )));
        }
    }
    if let Objective::MinMaxLatency { bits, bandwidth_hz } = objective {
        if bits.len() != p.uavs.len() {
            return Err(LinkError::Shape(format!(
                "min-max-latency needs one data size per selected UAV: {} given for {} UAVs",
                bits.len(),
                p.uavs.len()
            )));
        }
        if bits.iter().any(|b| !(b.is_finite() && *b >= 0.0)) {
            return Err(LinkError::InvalidParameter(format!(
                "data sizes must be finite and ≥ 0 bits, got {bits:?}"
            )));
        }
        if !(bandwidth_hz.is_finite() && *bandwidth_hz > 0.0) {
            return Err(LinkError::InvalidParameter(format!(
                "bandwidth must be positive, got {bandwidth_hz} Hz"
            )));
        }
    }
    Ok(())
}

/// Number of combinations |P|^n, or `None` on overflow.
pub fn combination_count(codewords: usize, uavs: usize) -> Option<u64> {
    (0..uavs).try_fold(1u64, |acc, _| acc.checked_mul(codewords as u64))
}

/// Joint exhaustive search: the true optimum over all |P|^n combinations.
///
/// ```
/// use bhu_link::codebook::Codebook;
/// use bhu_link::mimo::UplinkChannel;
/// use bhu_link::search::{exhaustive_search, Objective, SearchProblem};
/// use bhu_link::C64;
///
/// let codebook = Codebook::for_ports(4).unwrap();
/// // One UAV, one resource element, one BS antenna: h = [1, j, 0.5, 0].
/// let h = vec![C64::new(1.0, 0.0), C64::new(0.0, 1.0), C64::new(0.5, 0.0), C64::new(0.0, 0.0)];
/// let channel = UplinkChannel::new([1, 1, 1, 1, 4], h.clone()).unwrap();
/// let problem = SearchProblem {
///     channel: &channel,
///     codebook: &codebook,
///     uavs: vec![0],
///     powers: vec![1.0],
///     noise_var: 0.1,
/// };
/// let best = exhaustive_search(&problem, &Objective::SumRate, u64::MAX).unwrap();
/// // With one receive antenna the MMSE rate is log2(1 + |h·w|² / σ²): the best of the 32.
/// let rate = |w: &[C64]| {
///     let g: C64 = h.iter().zip(w).map(|(a, b)| a * b).sum();
///     (1.0 + g.norm_sqr() / 0.1).log2()
/// };
/// let max = codebook.codewords.iter().map(|c| rate(&c.w)).fold(f64::MIN, f64::max);
/// assert!((best.objective - max).abs() < 1e-9);
/// assert_eq!(best.combinations, 32);
/// ```
pub fn exhaustive_search(
    p: &SearchProblem,
    objective: &Objective,
    max_combinations: u64,
) -> Result<SearchResult, LinkError> {
    let mut results = exhaustive_search_many(p, std::slice::from_ref(objective), max_combinations)?;
    Ok(results.remove(0))
}

/// One joint exhaustive search for several objectives at once: the rates of every combination are
/// computed once and scored under each objective, so e.g. the min-max-latency optima of every
/// data-size vector (every κ assignment of the selected UAVs) cost one walk over |P|^n. Result j is
/// exactly what [`exhaustive_search`] returns for `objectives[j]` (same tie-break).
pub fn exhaustive_search_many(
    p: &SearchProblem,
    objectives: &[Objective],
    max_combinations: u64,
) -> Result<Vec<SearchResult>, LinkError> {
    if objectives.is_empty() {
        return Err(LinkError::InvalidParameter(
            "give at least one objective".into(),
        ));
    }
    for objective in objectives {
        validate(p, objective)?;
    }
    let (n, nc) = (p.uavs.len(), p.codebook.len());
    let combinations = combination_count(nc, n)
        .filter(|&c| c <= max_combinations)
        .ok_or_else(|| {
            LinkError::InvalidParameter(format!(
                "{nc}^{n} combinations exceed the limit of {max_combinations}; select fewer UAVs or raise the limit"
            ))
        })?;
    let kernel = Kernel::detect();
    let tables = Tables::new(p, kernel);
    let best = walk(&tables, objectives, kernel);
    Ok(finish(&tables, objectives, &best, combinations))
}

/// The search over all combinations: the first best (score, index) of each objective.
fn walk(tables: &Tables, objectives: &[Objective], kernel: Kernel) -> Vec<Best> {
    let (n, nc) = (tables.n, tables.codewords);
    // Split the first `split` levels across threads.
    let split = if (2..=8).contains(&n) {
        fused::split_levels(n)
    } else if n >= 3 {
        2
    } else {
        1
    }
    .min(n);
    let tasks = nc.pow(split as u32);
    let none = vec![Best::NONE; objectives.len()];
    let shared = fused::Shared::new();
    (0..tasks)
        .into_par_iter()
        .map_init(
            || fused::Scratch::new(tables),
            |scratch, task| {
                run_task_dispatch(kernel, tables, &shared, objectives, split, task, scratch)
            },
        )
        .reduce(
            || none.clone(),
            |a, b| a.into_iter().zip(b).map(|(x, y)| x.better(y)).collect(),
        )
}

/// Decodes each optimum and re-evaluates its rates exactly from the tables.
fn finish(
    tables: &Tables,
    objectives: &[Objective],
    best: &[Best],
    combinations: u64,
) -> Vec<SearchResult> {
    let (n, nc) = (tables.n, tables.codewords);
    best.iter()
        .zip(objectives)
        .map(|(best, objective)| {
            let mut codewords = vec![0; n];
            let mut rest = best.index;
            for slot in codewords.iter_mut().rev() {
                *slot = (rest % nc as u64) as usize;
                rest /= nc as u64;
            }
            let mut state = State::new(n, tables.res);
            for (j, &c) in codewords.iter().enumerate() {
                state.push(tables, j, c);
            }
            let mut rates = vec![0.0; n];
            state.rates(tables.res_true, &mut rates);
            SearchResult {
                objective: objective.value(&rates),
                codewords,
                rates,
                combinations,
            }
        })
        .collect()
}

/// Which build of the walk runs. Every build performs the same IEEE operations in the same order
/// on every resource element (no FMA contraction), so all give the same bits; they differ only in
/// SIMD width.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Kernel {
    /// AVX-512F/DQ/VL (8 doubles per vector).
    #[cfg(target_arch = "x86_64")]
    Avx512,
    /// AVX2 + FMA (4 doubles per vector).
    #[cfg(target_arch = "x86_64")]
    Avx2,
    /// The target's baseline instruction set.
    Portable,
}

impl Kernel {
    /// Every build this CPU can run, widest first.
    fn available() -> Vec<Kernel> {
        let mut out = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f")
                && std::is_x86_feature_detected!("avx512dq")
                && std::is_x86_feature_detected!("avx512vl")
                && std::is_x86_feature_detected!("avx2")
                && std::is_x86_feature_detected!("fma")
            {
                out.push(Kernel::Avx512);
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                out.push(Kernel::Avx2);
            }
        }
        out.push(Kernel::Portable);
        out
    }

    /// The widest build this CPU can run.
    fn detect() -> Kernel {
        Kernel::available()[0]
    }
}

kernel_dispatch! {
    /// Runs one task with the build `kernel` (one of [`Kernel::available`]): the fused walk for
    /// 2 ≤ n ≤ 8, the generic level update otherwise.
    fn run_task_dispatch => run_task_any(
        t: &Tables,
        shared: &fused::Shared,
        objectives: &[Objective],
        split: usize,
        task: usize,
        scratch: &mut fused::Scratch,
    ) -> Vec<Best> {
        match t.n {
            2 => fused::run_task::<2>(t, shared, objectives, task, scratch),
            3 => fused::run_task::<3>(t, shared, objectives, task, scratch),
            4 => fused::run_task::<4>(t, shared, objectives, task, scratch),
            5 => fused::run_task::<5>(t, shared, objectives, task, scratch),
            6 => fused::run_task::<6>(t, shared, objectives, task, scratch),
            7 => fused::run_task::<7>(t, shared, objectives, task, scratch),
            8 => fused::run_task::<8>(t, shared, objectives, task, scratch),
            _ => run_task(t, objectives, t.n, split, task),
        }
    }
}

/// Scores one combination under every objective, keeping the first best of each.
#[inline(always)]
fn record(best: &mut [Best], objectives: &[Objective], rates: &[f64], index: u64) {
    for (b, objective) in best.iter_mut().zip(objectives) {
        let score = objective.score(rates);
        if score > b.score {
            *b = Best { score, index };
        }
    }
}

/// Fixes the first `split` codewords from `task` and searches all completions.
#[inline(always)]
fn run_task(
    t: &Tables,
    objectives: &[Objective],
    n: usize,
    split: usize,
    task: usize,
) -> Vec<Best> {
    let nc = t.codewords;
    let mut state = State::new(n, t.res);
    let mut rates = vec![0.0; n];
    let mut best = vec![Best::NONE; objectives.len()];
    let mut rest = task;
    let mut prefix = vec![0; split];
    for slot in prefix.iter_mut().rev() {
        *slot = rest % nc;
        rest /= nc;
    }
    for (j, &c) in prefix.iter().enumerate() {
        state.push(t, j, c);
    }
    let mut index = task as u64 * (nc as u64).pow((n - split) as u32);
    if split == n {
        state.rates(t.res_true, &mut rates);
        record(&mut best, objectives, &rates, index);
        return best;
    }
    // Odometer over the remaining levels; after an increment only the changed levels are refactorised.
    // (n = 1 and n > 8; 2 ≤ n ≤ 8 run in [`fused`].)
    let mut code = vec![0usize; n];
    for j in split..n {
        state.push(t, j, 0);
    }
    loop {
        state.rates(t.res_true, &mut rates);
        record(&mut best, objectives, &rates, index);
        index += 1;
        let mut j = n - 1;
        loop {
            code[j] += 1;
            if code[j] < nc {
                break;
            }
            if j == split {
                return best;
            }
            code[j] = 0;
            j -= 1;
        }
        for (jj, &c) in code.iter().enumerate().skip(j) {
            state.push(t, jj, c);
        }
    }
}

/// Best codeword for one UAV transmitting alone: argmax_c R_u(c) (single-user search).
pub fn best_single(
    channel: &UplinkChannel,
    codebook: &Codebook,
    uav: usize,
    power: f64,
    noise_var: f64,
) -> Result<SearchResult, LinkError> {
    let p = SearchProblem {
        channel,
        codebook,
        uavs: vec![uav],
        powers: vec![power],
        noise_var,
    };
    exhaustive_search(&p, &Objective::SumRate, u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log2_product_matches_sum_of_logs() {
        let v: Vec<f64> = (1..100).map(|i| 1.0 / (1.0 + i as f64 * 37.0)).collect();
        let direct: f64 = v.iter().map(|x| x.log2()).sum();
        assert!((log2_product(&v) - direct).abs() < 1e-9);
    }
}
