//! What a precoding decision gives on one frame: the MMSE rates, mean SINR and latencies of the
//! selected UAVs for their codewords, and the frame-level policies the link simulation compares
//! (joint exhaustive search, each UAV's own best codeword, one fixed codeword).
//!
//! Only the selected UAVs transmit: H_eff has one column per selected UAV (eq. `received signal 2`
//! with a_u = 0 for the others), so an unselected UAV causes no interference.

use crate::codebook::Codebook;
use crate::mimo::{latency_s, per_re_sinr, rate_bps_hz, UplinkChannel};
use crate::search::{best_single, exhaustive_search, Objective, SearchProblem};
use crate::{LinkError, C64};

/// One decision's outcome on one frame, per selected UAV.
#[derive(Clone, Debug, PartialEq)]
pub struct PrecoderOutcome {
    /// Selected UAVs.
    pub uavs: Vec<usize>,
    /// Flat codeword index of each.
    pub codewords: Vec<usize>,
    /// R_u, bit/s/Hz (eq. `Mean_Rate_UAV`).
    pub rates: Vec<f64>,
    /// Mean over resource elements of the post-MMSE SINR in dB.
    pub sinr_db: Vec<f64>,
    /// D_u / (R_u·B), s.
    pub latencies_s: Vec<f64>,
}

impl PrecoderOutcome {
    /// min_u R_u.
    pub fn min_rate(&self) -> f64 {
        self.rates.iter().cloned().fold(f64::INFINITY, f64::min)
    }

    /// Σ_u R_u.
    pub fn total_rate(&self) -> f64 {
        self.rates.iter().sum()
    }

    /// max_u L_u.
    pub fn max_latency_s(&self) -> f64 {
        self.latencies_s.iter().cloned().fold(0.0, f64::max)
    }

    /// Mean of the UAVs' mean SINR, dB.
    pub fn mean_sinr_db(&self) -> f64 {
        self.sinr_db.iter().sum::<f64>() / self.sinr_db.len().max(1) as f64
    }
}

/// Rates, SINR and latencies of `uavs` sending `bits[j]` with codewords `codewords[j]` (unit
/// power: the channel is already power-scaled).
pub fn evaluate_precoders(
    channel: &UplinkChannel,
    codebook: &Codebook,
    uavs: &[usize],
    codewords: &[usize],
    bits: &[f64],
    noise_var: f64,
    bandwidth_hz: f64,
) -> Result<PrecoderOutcome, LinkError> {
    if codewords.len() != uavs.len() || bits.len() != uavs.len() {
        return Err(LinkError::Shape(format!(
            "{} UAVs, {} codewords and {} data sizes",
            uavs.len(),
            codewords.len(),
            bits.len()
        )));
    }
    if let Some(&c) = codewords.iter().find(|&&c| c >= codebook.len()) {
        return Err(LinkError::InvalidParameter(format!(
            "codeword {c} out of range (the codebook has {})",
            codebook.len()
        )));
    }
    let w: Vec<&[C64]> = codewords
        .iter()
        .map(|&k| codebook.codewords[k].w.as_slice())
        .collect();
    let ones = vec![1.0; uavs.len()];
    let per_re = per_re_sinr(channel, uavs, &w, &ones, noise_var)?;
    let n = per_re.len() as f64;
    let mut rates = vec![0.0; uavs.len()];
    let mut sinr_db = vec![0.0; uavs.len()];
    for sinr in &per_re {
        for j in 0..uavs.len() {
            rates[j] += rate_bps_hz(sinr[j]);
            sinr_db[j] += 10.0 * sinr[j].max(1e-30).log10();
        }
    }
    rates.iter_mut().for_each(|r| *r /= n);
    sinr_db.iter_mut().for_each(|s| *s /= n);
    let latencies_s = rates
        .iter()
        .zip(bits)
        .map(|(&r, &b)| latency_s(b, r, bandwidth_hz))
        .collect();
    Ok(PrecoderOutcome {
        uavs: uavs.to_vec(),
        codewords: codewords.to_vec(),
        rates,
        sinr_db,
        latencies_s,
    })
}

/// Complex values as separate real and imaginary parts (re, im).
type SplitComplex = (Vec<f64>, Vec<f64>);

/// The max latency max_u D_u/(R_u·B) of a few codeword combinations of one set of selected UAVs
/// (a candidate list, e.g. a generative policy's samples), equal to
/// [`evaluate_precoders`]`(..).max_latency_s()` and far cheaper per combination.
///
/// With h_{u,c}(e) = H_u(e)·w_c/σ and A(e) = I + H_effᴴH_eff/σ², R_u = (1/E) Σ_e log₂ max(1,
/// 1/[A(e)⁻¹]_uu) (the MMSE closed form of `mimo::mmse_sinr`). Each UAV's columns are computed
/// once per distinct codeword; a combination then costs one n×n Gram matrix and its LDLᴴ per
/// resource element, in buffers reused across calls. Every buffer is laid out with the resource
/// element innermost (re / im apart), so each step runs across REs in SIMD lanes while every
/// RE sees the same operations in the same order as a scalar pass (the results do not depend
/// on the lane width).
pub struct LatencyScorer<'a> {
    channel: &'a UplinkChannel,
    codebook: &'a Codebook,
    uavs: Vec<usize>,
    bits: Vec<f64>,
    inv_sigma: f64,
    bandwidth_hz: f64,
    /// `[j]` → H_{u_j}(e), `[rx·tx][E]`, built on first use.
    h: Vec<Option<SplitComplex>>,
    /// `[j][codeword]` → h_{u_j,c}(e), `[rx][E]`.
    cols: Vec<Vec<Option<SplitComplex>>>,
    /// A(e), then its LDLᴴ factor, `[n·n][E]` (lower triangle).
    a_re: Vec<f64>,
    a_im: Vec<f64>,
    /// M(e) = L(e)⁻¹, `[n·n][E]`.
    m_re: Vec<f64>,
    m_im: Vec<f64>,
    /// D(e), `[n][E]`.
    d: Vec<f64>,
    /// log₂ max(1, 1/[A⁻¹]_uu), `[n][E]`.
    logs: Vec<f64>,
}

impl<'a> LatencyScorer<'a> {
    /// A scorer for `uavs` sending `bits[j]` bits over `bandwidth_hz` (unit power: the channel is
    /// power-scaled) with noise variance `noise_var` per receive antenna.
    pub fn new(
        channel: &'a UplinkChannel,
        codebook: &'a Codebook,
        uavs: &[usize],
        bits: &[f64],
        noise_var: f64,
        bandwidth_hz: f64,
    ) -> Result<Self, LinkError> {
        if uavs.is_empty() || bits.len() != uavs.len() {
            return Err(LinkError::Shape(format!(
                "{} UAVs and {} data sizes (need ≥ 1 UAV and one size each)",
                uavs.len(),
                bits.len()
            )));
        }
        for (i, &u) in uavs.iter().enumerate() {
            if u >= channel.uavs || uavs[..i].contains(&u) {
                return Err(LinkError::InvalidParameter(format!(
                    "UAV {u} out of range or selected twice (the channel has {})",
                    channel.uavs
                )));
            }
        }
        if !(noise_var.is_finite() && noise_var > 0.0) {
            return Err(LinkError::InvalidParameter(format!(
                "noise variance must be a positive finite number, got {noise_var}"
            )));
        }
        if codebook.ports() != channel.tx {
            return Err(LinkError::Shape(format!(
                "the codebook has {} ports, the channel {} transmit antennas",
                codebook.ports(),
                channel.tx
            )));
        }
        let n = uavs.len();
        let res = channel.resource_elements();
        Ok(Self {
            channel,
            codebook,
            uavs: uavs.to_vec(),
            bits: bits.to_vec(),
            inv_sigma: 1.0 / noise_var.sqrt(),
            bandwidth_hz,
            h: vec![None; n],
            cols: vec![vec![None; codebook.len()]; n],
            a_re: vec![0.0; n * n * res],
            a_im: vec![0.0; n * n * res],
            m_re: vec![0.0; n * n * res],
            m_im: vec![0.0; n * n * res],
            d: vec![0.0; n * res],
            logs: vec![0.0; n * res],
        })
    }

    fn ensure_columns(&mut self, j: usize, c: usize) {
        if self.cols[j][c].is_some() {
            return;
        }
        let ch = self.channel;
        let (rx, tx, res) = (ch.rx, ch.tx, ch.resource_elements());
        let u = self.uavs[j];
        let (hr, hi) = self.h[j].get_or_insert_with(|| {
            let (mut hr, mut hi) = (vec![0.0; rx * tx * res], vec![0.0; rx * tx * res]);
            for e in 0..res {
                for (q, x) in ch.matrix(u, e).iter().enumerate() {
                    hr[q * res + e] = x.re;
                    hi[q * res + e] = x.im;
                }
            }
            (hr, hi)
        });
        let w = &self.codebook.codewords[c].w;
        let (mut out_re, mut out_im) = (vec![0.0; rx * res], vec![0.0; rx * res]);
        simd::columns(
            [rx, tx, res],
            hr,
            hi,
            w,
            self.inv_sigma,
            &mut out_re,
            &mut out_im,
        );
        self.cols[j][c] = Some((out_re, out_im));
    }

    /// max_u D_u/(R_u·B) in seconds for one codeword per selected UAV.
    pub fn max_latency_s(&mut self, codewords: &[usize]) -> Result<f64, LinkError> {
        let n = self.uavs.len();
        if codewords.len() != n {
            return Err(LinkError::Shape(format!(
                "{n} UAVs but {} codewords",
                codewords.len()
            )));
        }
        if let Some(&c) = codewords.iter().find(|&&c| c >= self.codebook.len()) {
            return Err(LinkError::InvalidParameter(format!(
                "codeword {c} out of range (the codebook has {})",
                self.codebook.len()
            )));
        }
        for (j, &c) in codewords.iter().enumerate() {
            self.ensure_columns(j, c);
        }
        let (rx, res) = (self.channel.rx, self.channel.resource_elements());
        let cols: Vec<(&[f64], &[f64])> = codewords
            .iter()
            .enumerate()
            .map(|(j, &c)| match &self.cols[j][c] {
                Some((re, im)) => (re.as_slice(), im.as_slice()),
                None => (&[][..], &[][..]),
            })
            .collect();
        let ok = simd::mmse_logs(
            [n, rx, res],
            &cols,
            [&mut self.a_re, &mut self.a_im],
            [&mut self.m_re, &mut self.m_im],
            &mut self.d,
            &mut self.logs,
        );
        if !ok {
            return Err(LinkError::NonFinite(
                "I + HᴴH/σ² is not positive definite".into(),
            ));
        }
        let mut worst: f64 = 0.0;
        for (u, &b) in self.bits.iter().enumerate() {
            // Summed over e in order, as a scalar pass does.
            let mut acc = 0.0;
            for &l in &self.logs[u * res..(u + 1) * res] {
                acc += l;
            }
            worst = worst.max(latency_s(b, acc / res as f64, self.bandwidth_hz));
        }
        if worst.is_nan() {
            return Err(LinkError::NonFinite("latency".into()));
        }
        Ok(worst)
    }
}

/// The scorer's per-RE arithmetic on RE-innermost buffers: each function runs with AVX2 where
/// the CPU has it (wider lanes, the same IEEE operations per RE, no FMA contraction).
mod simd {
    use crate::C64;

    /// `fn name(args) -> ret { body }`, dispatched at run time: the body compiled with AVX2
    /// where the CPU has it (wider lanes, the same IEEE operations), else as is.
    macro_rules! avx2_dispatch {
        (
            $(#[$doc:meta])*
            fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $(-> $ret:ty)? $body:block
        ) => {
            $(#[$doc])*
            #[allow(clippy::too_many_arguments)]
            pub(super) fn $name($($arg: $ty),*) $(-> $ret)? {
                #[inline(always)]
                #[allow(clippy::too_many_arguments)]
                fn body($($arg: $ty),*) $(-> $ret)? $body
                #[cfg(target_arch = "x86_64")]
                #[target_feature(enable = "avx2")]
                #[allow(clippy::too_many_arguments)]
                unsafe fn avx2($($arg: $ty),*) $(-> $ret)? {
                    body($($arg),*)
                }
                #[cfg(target_arch = "x86_64")]
                if std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: AVX2 is present.
                    return unsafe { avx2($($arg),*) };
                }
                body($($arg),*)
            }
        };
    }

    avx2_dispatch! {
    /// out[r][e] = (Σ_t H[r][t](e)·w_t)·(1/σ), the sum from zero in t order.
    fn columns(
        shape: [usize; 3],
        hr: &[f64],
        hi: &[f64],
        w: &[C64],
        inv_sigma: f64,
        out_re: &mut [f64],
        out_im: &mut [f64],
    ) {
        let [rx, tx, res] = shape;
        for r in 0..rx {
            let ore = &mut out_re[r * res..(r + 1) * res];
            let oim = &mut out_im[r * res..(r + 1) * res];
            ore.fill(0.0);
            oim.fill(0.0);
            for (t, wt) in w.iter().enumerate().take(tx) {
                let q = (r * tx + t) * res;
                let (xr, xi) = (&hr[q..q + res], &hi[q..q + res]);
                for e in 0..res {
                    // (a + bi)(c + di) as num-complex multiplies.
                    let pr = xr[e] * wt.re - xi[e] * wt.im;
                    let pi = xr[e] * wt.im + xi[e] * wt.re;
                    ore[e] += pr;
                    oim[e] += pi;
                }
            }
            for e in 0..res {
                ore[e] *= inv_sigma;
                oim[e] *= inv_sigma;
            }
        }
    }

    }

    avx2_dispatch! {
    /// Per RE: A = I + HᴴH/σ² (lower triangle), its LDLᴴ in place, M = L⁻¹, and
    /// logs[u][e] = log₂ max(1, 1/[A⁻¹]_uu), [A⁻¹]_uu = Σ_j |M_ju|²/d_j. False when some A(e)
    /// is not positive definite.
    fn mmse_logs(
        shape: [usize; 3],
        cols: &[(&[f64], &[f64])],
        a: [&mut [f64]; 2],
        m: [&mut [f64]; 2],
        d: &mut [f64],
        logs: &mut [f64],
    ) -> bool {
        let [n, rx, res] = shape;
        let [a_re, a_im] = a;
        let [m_re, m_im] = m;
        let row = |idx: usize| idx * res..(idx + 1) * res;
        // A = I + HᴴH/σ²: a[i][k] = Σ_r conj(h_i[r])·h_k[r] (from zero, r order), + 1 or + 0.
        for i in 0..n {
            for k in 0..=i {
                let (gr, gi) = (&mut a_re[row(i * n + k)], &mut a_im[row(i * n + k)]);
                gr.fill(0.0);
                gi.fill(0.0);
                for r in 0..rx {
                    let (xr, xi) = (
                        &cols[i].0[r * res..(r + 1) * res],
                        &cols[i].1[r * res..(r + 1) * res],
                    );
                    let (yr, yi) = (
                        &cols[k].0[r * res..(r + 1) * res],
                        &cols[k].1[r * res..(r + 1) * res],
                    );
                    for e in 0..res {
                        // conj(x)·y as num-complex multiplies (conj negates the imaginary part).
                        let (cr, ci) = (xr[e], -xi[e]);
                        gr[e] += cr * yr[e] - ci * yi[e];
                        gi[e] += cr * yi[e] + ci * yr[e];
                    }
                }
                let one = if i == k { 1.0 } else { 0.0 };
                gr.iter_mut().for_each(|g| *g += one);
            }
        }
        // LDLᴴ in place: a[r][i] (i < r) becomes L_ri.
        let mut ok = true;
        for i in 0..n {
            let mut di: Vec<f64> = a_re[row(i * n + i)].to_vec();
            for k in 0..i {
                let (ar, ai, dk) = (&a_re[row(i * n + k)], &a_im[row(i * n + k)], &d[row(k)]);
                for e in 0..res {
                    di[e] -= (ar[e] * ar[e] + ai[e] * ai[e]) * dk[e];
                }
            }
            ok &= di.iter().all(|&x| x.is_finite() && x > 0.0);
            d[row(i)].copy_from_slice(&di);
            for r in i + 1..n {
                let mut vr: Vec<f64> = a_re[row(r * n + i)].to_vec();
                let mut vi: Vec<f64> = a_im[row(r * n + i)].to_vec();
                for k in 0..i {
                    let (pr_, pi_) = (&a_re[row(r * n + k)], &a_im[row(r * n + k)]);
                    let (qr, qi) = (&a_re[row(i * n + k)], &a_im[row(i * n + k)]);
                    let dk = &d[row(k)];
                    for e in 0..res {
                        // (a_rk·conj(a_ik))·d_k as num-complex multiplies.
                        let (br, bi) = (qr[e], -qi[e]);
                        let tr = pr_[e] * br - pi_[e] * bi;
                        let ti = pr_[e] * bi + pi_[e] * br;
                        vr[e] -= tr * dk[e];
                        vi[e] -= ti * dk[e];
                    }
                }
                for e in 0..res {
                    vr[e] /= di[e];
                    vi[e] /= di[e];
                }
                a_re[row(r * n + i)].copy_from_slice(&vr);
                a_im[row(r * n + i)].copy_from_slice(&vi);
            }
        }
        if !ok {
            return false;
        }
        // M = L⁻¹ (unit lower triangular): m[i][k] = −Σ_{l=k}^{i−1} L_il·m[l][k], from zero.
        for i in 0..n {
            m_re[row(i * n + i)].fill(1.0);
            m_im[row(i * n + i)].fill(0.0);
            for k in 0..i {
                let (mut vr, mut vi) = (vec![0.0; res], vec![0.0; res]);
                for l in k..i {
                    let (lr, li) = (&a_re[row(i * n + l)], &a_im[row(i * n + l)]);
                    let (xr, xi) = (&m_re[row(l * n + k)], &m_im[row(l * n + k)]);
                    for e in 0..res {
                        vr[e] -= lr[e] * xr[e] - li[e] * xi[e];
                        vi[e] -= lr[e] * xi[e] + li[e] * xr[e];
                    }
                }
                m_re[row(i * n + k)].copy_from_slice(&vr);
                m_im[row(i * n + k)].copy_from_slice(&vi);
            }
        }
        // [A⁻¹]_uu = Σ_{j ≥ u} |M_ju|²/d_j (from zero, j order), then the log.
        let mut inv = vec![0.0; res];
        for u in 0..n {
            inv.fill(0.0);
            for j in u..n {
                let (xr, xi) = (&m_re[row(j * n + u)], &m_im[row(j * n + u)]);
                let dj = &d[row(j)];
                for e in 0..res {
                    inv[e] += (xr[e] * xr[e] + xi[e] * xi[e]) / dj[e];
                }
            }
            for (l, &v) in logs[row(u)].iter_mut().zip(&inv) {
                *l = (1.0 / v).max(1.0).log2();
            }
        }
        true
    }
    }
}

/// The channel seen by the precoder search: the first `symbols` OFDM symbols of every
/// subcarrier (CSI at the slot's start).
pub fn first_symbols(ch: &UplinkChannel, symbols: usize) -> Result<UplinkChannel, LinkError> {
    let s = symbols.clamp(1, ch.symbols);
    let n = ch.rx * ch.tx;
    let mut data = Vec::with_capacity(ch.uavs * ch.subcarriers * s * n);
    for u in 0..ch.uavs {
        for k in 0..ch.subcarriers {
            for sym in 0..s {
                data.extend_from_slice(ch.matrix(u, k * ch.symbols + sym));
            }
        }
    }
    UplinkChannel::new([ch.uavs, ch.subcarriers, s, ch.rx, ch.tx], data)
}

/// The frame-level precoder policies of `bhu link simulate`, all UAVs selected: the joint
/// exhaustive search for `objective` on the CSI, each UAV's own best codeword (single-user
/// search, interference ignored), and codeword 0 for everyone. Evaluated on the whole `channel`.
#[allow(clippy::too_many_arguments)]
pub fn link_policies(
    channel: &UplinkChannel,
    csi: &UplinkChannel,
    codebook: &Codebook,
    objective: &Objective,
    bits: &[f64],
    noise_var: f64,
    bandwidth_hz: f64,
    max_combinations: u64,
) -> Result<Vec<(&'static str, PrecoderOutcome)>, LinkError> {
    let n = channel.uavs;
    let uavs: Vec<usize> = (0..n).collect();
    let problem = SearchProblem {
        channel: csi,
        codebook,
        uavs: uavs.clone(),
        powers: vec![1.0; n],
        noise_var,
    };
    let joint = exhaustive_search(&problem, objective, max_combinations)?;
    let singles: Vec<usize> = (0..n)
        .map(|u| best_single(csi, codebook, u, 1.0, noise_var).map(|r| r.codewords[0]))
        .collect::<Result<_, _>>()?;
    let eval = |codewords: &[usize]| {
        evaluate_precoders(
            channel,
            codebook,
            &uavs,
            codewords,
            bits,
            noise_var,
            bandwidth_hz,
        )
    };
    Ok(vec![
        ("joint-search", eval(&joint.codewords)?),
        ("single-best", eval(&singles)?),
        ("fixed-0", eval(&vec![0; n])?),
    ])
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The scorer's former scalar pass (per RE: Gram, LDLᴴ, L⁻¹), kept as the reference the
    /// RE-innermost one must match bit for bit.
    #[allow(clippy::too_many_arguments)]
    fn scalar_max_latency(
        ch: &UplinkChannel,
        cb: &Codebook,
        uavs: &[usize],
        codewords: &[usize],
        bits: &[f64],
        noise_var: f64,
        bandwidth_hz: f64,
    ) -> f64 {
        let (n, rx, tx, res) = (uavs.len(), ch.rx, ch.tx, ch.resource_elements());
        let inv_sigma = 1.0 / noise_var.sqrt();
        let cols: Vec<Vec<C64>> = uavs
            .iter()
            .zip(codewords)
            .map(|(&u, &c)| {
                let w = &cb.codewords[c].w;
                let mut out = Vec::new();
                for e in 0..res {
                    let h = ch.matrix(u, e);
                    for r in 0..rx {
                        let v: C64 = (0..tx).map(|t| h[r * tx + t] * w[t]).sum();
                        out.push(v * inv_sigma);
                    }
                }
                out
            })
            .collect();
        let mut log_sum = vec![0.0; n];
        let (mut a, mut m, mut d) = (
            vec![C64::new(0.0, 0.0); n * n],
            vec![C64::new(0.0, 0.0); n * n],
            vec![0.0; n],
        );
        for e in 0..res {
            for i in 0..n {
                let hi = &cols[i][e * rx..(e + 1) * rx];
                for k in 0..=i {
                    let hk = &cols[k][e * rx..(e + 1) * rx];
                    let g: C64 = hi.iter().zip(hk).map(|(x, y)| x.conj() * y).sum();
                    a[i * n + k] = g + if i == k { 1.0 } else { 0.0 };
                }
            }
            for i in 0..n {
                let mut di = a[i * n + i].re;
                for k in 0..i {
                    di -= a[i * n + k].norm_sqr() * d[k];
                }
                assert!(di.is_finite() && di > 0.0);
                d[i] = di;
                for r in i + 1..n {
                    let mut v = a[r * n + i];
                    for k in 0..i {
                        v -= a[r * n + k] * a[i * n + k].conj() * d[k];
                    }
                    a[r * n + i] = v / di;
                }
            }
            for i in 0..n {
                m[i * n + i] = C64::new(1.0, 0.0);
                for k in 0..i {
                    let mut v = C64::new(0.0, 0.0);
                    for l in k..i {
                        v -= a[i * n + l] * m[l * n + k];
                    }
                    m[i * n + k] = v;
                }
            }
            for (u, acc) in log_sum.iter_mut().enumerate() {
                let inv: f64 = (u..n).map(|j| m[j * n + u].norm_sqr() / d[j]).sum();
                *acc += (1.0 / inv).max(1.0).log2();
            }
        }
        let mut worst: f64 = 0.0;
        for (acc, &b) in log_sum.iter().zip(bits) {
            worst = worst.max(latency_s(b, acc / res as f64, bandwidth_hz));
        }
        worst
    }

    #[test]
    fn scorer_equals_the_scalar_pass_bit_for_bit() {
        let cb = Codebook::for_ports(4).unwrap();
        for seed in 0..6u64 {
            let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(seed);
            // 4 UAVs, 13 REs (not a lane multiple), 8 × 4 antennas.
            let data = (0..4 * 13 * 8 * 4)
                .map(|_| C64::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5))
                .collect();
            let ch = UplinkChannel::new([4, 13, 1, 8, 4], data).unwrap();
            let n = 1 + seed as usize % 4;
            let uavs: Vec<usize> = (0..4).rev().take(n).collect();
            let bits: Vec<f64> = (0..n).map(|i| 1e5 * (1.0 + i as f64)).collect();
            let noise = rng.gen_range(0.01..2.0);
            let mut scorer = LatencyScorer::new(&ch, &cb, &uavs, &bits, noise, 1.08e6).unwrap();
            for _ in 0..20 {
                let cw: Vec<usize> = (0..n).map(|_| rng.gen_range(0..cb.len())).collect();
                let got = scorer.max_latency_s(&cw).unwrap();
                let want = scalar_max_latency(&ch, &cb, &uavs, &cw, &bits, noise, 1.08e6);
                assert_eq!(got.to_bits(), want.to_bits(), "seed {seed}, {cw:?}");
            }
        }
    }
}
