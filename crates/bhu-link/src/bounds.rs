//! Reference bounds: how far the codebook and the linear receiver are from the limit.
//!
//! For the selected UAVs with precoders w_u and powers p_u, averaged over the K·S resource elements:
//! - MMSE-SIC sum capacity of the chosen precoders: (1/KS) Σ log₂ det(I + H_effᴴH_eff/σ²);
//! - interference-free rate of UAV u (alone on the band): (1/KS) Σ log₂(1 + p_u ‖H_u w_u‖²/σ²);
//! - eigen-beamforming rate of UAV u (alone, unconstrained unit-norm precoder per resource element):
//!   (1/KS) Σ log₂(1 + p_u λ_max(H_uᴴH_u)/σ²).
//!
//! By Hadamard's inequality Σ_u R_u^MMSE ≤ C_SIC ≤ Σ_u R_u^free, and R_u^free ≤ R_u^eigen for any
//! codeword; the property tests check exactly these orderings.

use crate::linalg::{hermitian_max_eigenvalue, CMatrix};
use crate::mimo::{sic_sum_rate, UplinkChannel};
use crate::{LinkError, C64};
use serde::Serialize;

/// All bounds for one precoder choice, bit/s/Hz.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct BoundsReport {
    /// Per-UAV MMSE rates R_u.
    pub mmse_rates: Vec<f64>,
    pub sum_rate_mmse: f64,
    /// MMSE-SIC sum capacity of the same precoders.
    pub sum_rate_sic: f64,
    pub interference_free: Vec<f64>,
    pub interference_free_sum: f64,
    pub eigen: Vec<f64>,
    pub eigen_sum: f64,
}

/// MMSE-SIC sum capacity averaged over resource elements.
pub fn sic_mean(
    channel: &UplinkChannel,
    uavs: &[usize],
    precoders: &[&[C64]],
    powers: &[f64],
    noise_var: f64,
) -> Result<f64, LinkError> {
    let users = crate::mimo::checked_users(channel, uavs, precoders, powers)?;
    let mut sum = 0.0;
    for re in 0..channel.resource_elements() {
        sum += sic_sum_rate(&channel.effective(re, &users), noise_var)?;
    }
    Ok(sum / channel.resource_elements() as f64)
}

/// Interference-free rate of each UAV with its precoder.
pub fn interference_free_rates(
    channel: &UplinkChannel,
    uavs: &[usize],
    precoders: &[&[C64]],
    powers: &[f64],
    noise_var: f64,
) -> Vec<f64> {
    uavs.iter()
        .zip(precoders)
        .zip(powers)
        .map(|((&u, w), &p)| {
            let total: f64 = (0..channel.resource_elements())
                .map(|re| {
                    let g: f64 = channel
                        .apply_precoder(u, re, w)
                        .iter()
                        .map(|c| c.norm_sqr())
                        .sum();
                    (1.0 + p * g / noise_var).log2()
                })
                .sum();
            total / channel.resource_elements() as f64
        })
        .collect()
}

/// Eigen-beamforming rate of each UAV alone.
pub fn eigen_rates(
    channel: &UplinkChannel,
    uavs: &[usize],
    powers: &[f64],
    noise_var: f64,
) -> Vec<f64> {
    uavs.iter()
        .zip(powers)
        .map(|(&u, &p)| {
            let total: f64 = (0..channel.resource_elements())
                .map(|re| {
                    let h =
                        CMatrix::from_rows(channel.rx, channel.tx, channel.matrix(u, re).to_vec());
                    let lambda = hermitian_max_eigenvalue(&h.gram()).max(0.0);
                    (1.0 + p * lambda / noise_var).log2()
                })
                .sum();
            total / channel.resource_elements() as f64
        })
        .collect()
}

/// Every bound for one precoder choice.
pub fn bounds(
    channel: &UplinkChannel,
    uavs: &[usize],
    precoders: &[&[C64]],
    powers: &[f64],
    noise_var: f64,
) -> Result<BoundsReport, LinkError> {
    let mmse_rates = crate::mimo::mean_rates(channel, uavs, precoders, powers, noise_var)?;
    let sum_rate_sic = sic_mean(channel, uavs, precoders, powers, noise_var)?;
    let interference_free = interference_free_rates(channel, uavs, precoders, powers, noise_var);
    let eigen = eigen_rates(channel, uavs, powers, noise_var);
    Ok(BoundsReport {
        sum_rate_mmse: mmse_rates.iter().sum(),
        mmse_rates,
        sum_rate_sic,
        interference_free_sum: interference_free.iter().sum(),
        interference_free,
        eigen_sum: eigen.iter().sum(),
        eigen,
    })
}
