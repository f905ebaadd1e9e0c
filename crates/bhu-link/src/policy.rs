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
