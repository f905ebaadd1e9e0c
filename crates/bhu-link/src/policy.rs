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

/// The max latency max_u D_u/(R_u·B) of a few codeword combinations of one set of selected UAVs
/// (a candidate list, e.g. a generative policy's samples), equal to
/// [`evaluate_precoders`]`(..).max_latency_s()` and far cheaper per combination.
///
/// With h_{u,c}(e) = H_u(e)·w_c/σ and A(e) = I + H_effᴴH_eff/σ², R_u = (1/E) Σ_e log₂ max(1,
/// 1/[A(e)⁻¹]_uu) (the MMSE closed form of `mimo::mmse_sinr`). Each UAV's columns are computed
/// once per distinct codeword; a combination then costs one n×n Gram matrix and its LDLᴴ per
/// resource element, in buffers reused across calls.
pub struct LatencyScorer<'a> {
    channel: &'a UplinkChannel,
    codebook: &'a Codebook,
    uavs: Vec<usize>,
    bits: Vec<f64>,
    inv_sigma: f64,
    bandwidth_hz: f64,
    /// `[j][codeword]` → h_{u_j,c}(e) for every resource element, `[E][rx]`.
    cols: Vec<Vec<Option<Vec<C64>>>>,
    gram: Vec<C64>,
    inv_l: Vec<C64>,
    d: Vec<f64>,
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
        Ok(Self {
            channel,
            codebook,
            uavs: uavs.to_vec(),
            bits: bits.to_vec(),
            inv_sigma: 1.0 / noise_var.sqrt(),
            bandwidth_hz,
            cols: vec![vec![None; codebook.len()]; n],
            gram: vec![C64::new(0.0, 0.0); n * n],
            inv_l: vec![C64::new(0.0, 0.0); n * n],
            d: vec![0.0; n],
        })
    }

    fn ensure_columns(&mut self, j: usize, c: usize) {
        if self.cols[j][c].is_some() {
            return;
        }
        let ch = self.channel;
        let (rx, tx) = (ch.rx, ch.tx);
        let w = &self.codebook.codewords[c].w;
        let mut out = Vec::with_capacity(ch.resource_elements() * rx);
        for e in 0..ch.resource_elements() {
            let h = ch.matrix(self.uavs[j], e);
            for r in 0..rx {
                let v: C64 = (0..tx).map(|t| h[r * tx + t] * w[t]).sum();
                out.push(v * self.inv_sigma);
            }
        }
        self.cols[j][c] = Some(out);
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
        let rx = self.channel.rx;
        let res = self.channel.resource_elements();
        let cols: Vec<&[C64]> = codewords
            .iter()
            .enumerate()
            .map(|(j, &c)| self.cols[j][c].as_deref().unwrap_or(&[]))
            .collect();
        let mut log_sum = vec![0.0; n];
        let (a, m, d) = (&mut self.gram, &mut self.inv_l, &mut self.d);
        for e in 0..res {
            // A = I + HᴴH/σ² (lower triangle).
            for i in 0..n {
                let hi = &cols[i][e * rx..(e + 1) * rx];
                for k in 0..=i {
                    let hk = &cols[k][e * rx..(e + 1) * rx];
                    let g: C64 = hi.iter().zip(hk).map(|(x, y)| x.conj() * y).sum();
                    a[i * n + k] = g + if i == k { 1.0 } else { 0.0 };
                }
            }
            // LDLᴴ in place: a[i][k] (k < i) becomes L_ik.
            for i in 0..n {
                let mut di = a[i * n + i].re;
                for k in 0..i {
                    di -= a[i * n + k].norm_sqr() * d[k];
                }
                if !(di.is_finite() && di > 0.0) {
                    return Err(LinkError::NonFinite(
                        "I + HᴴH/σ² is not positive definite".into(),
                    ));
                }
                d[i] = di;
                for r in i + 1..n {
                    let mut v = a[r * n + i];
                    for k in 0..i {
                        v -= a[r * n + k] * a[i * n + k].conj() * d[k];
                    }
                    a[r * n + i] = v / di;
                }
            }
            // M = L⁻¹ (unit lower triangular), then [A⁻¹]_uu = Σ_j |M_ju|²/d_j.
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
        for (acc, &b) in log_sum.iter().zip(&self.bits) {
            worst = worst.max(latency_s(b, acc / res as f64, self.bandwidth_hz));
        }
        if worst.is_nan() {
            return Err(LinkError::NonFinite("latency".into()));
        }
        Ok(worst)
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
