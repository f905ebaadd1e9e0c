//! The reward of one frame (eq. `reward`, the per-frame term of problem `objective1`):
//!
//! R = α·U_PQ + (1 − α)·U_IoU − λ·L / L_unit,   L = max_u a_u·D_u / (R_u·B)
//!
//! - U_PQ, U_IoU ∈ [0, 1]: the trained perception model's PQ and IoU of the sequence whose present
//!   frame is t, with the action's UAVs and κ (measured, [`crate::utility`]);
//! - D_u: bits UAV u sends at κ_u — the real packet of `bhu-sparse` (default) or the paper's
//!   D_u = κ_u·X·Y·C·M (eq. `transmission data`);
//! - R_u: the MMSE rate (bit/s/Hz, eq. `Mean_Rate_UAV`) of UAV u when only the selected UAVs
//!   transmit; B the bandwidth in Hz, so D_u/(R_u·B) is the latency in s (eq. `transmission data1`);
//! - L_unit: the latency unit in s (default the 0.5 s frame period), so λ weighs a latency of one
//!   frame period against the whole utility range. A UAV with zero rate has infinite latency; the
//!   penalty is capped at `max_latency_units` units so rewards stay finite.

use serde::{Deserialize, Serialize};

use crate::OptError;

/// Which data size D_u enters the latency.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DataSize {
    /// The real packet bits of `bhu-sparse` (header, index set, values, CRC). Default.
    #[default]
    Packet,
    /// The paper's D_u = κ_u·X·Y·C·M (values only).
    Paper,
}

/// Weights of the reward.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// α: weight of U_PQ against U_IoU. Default 0.5.
    pub alpha: f64,
    /// λ: weight of the latency penalty. Default 0.3.
    pub lambda: f64,
    /// L_unit: latency unit, s. Default 0.5 (the 2 Hz frame period).
    pub latency_unit_s: f64,
    /// Cap of L/L_unit (a zero rate would otherwise give −∞). Default 10.
    pub max_latency_units: f64,
    /// Which D_u: `packet` (default) or `paper`.
    pub data_size: DataSize,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            alpha: 0.5,
            lambda: 0.3,
            latency_unit_s: 0.5,
            max_latency_units: 10.0,
            data_size: DataSize::Packet,
        }
    }
}

impl RewardConfig {
    /// Checks α ∈ [0, 1], λ ≥ 0 and positive finite units.
    pub fn validate(&self) -> Result<(), OptError> {
        let bad = |m: String| Err(OptError::Invalid(m));
        if !(0.0..=1.0).contains(&self.alpha) {
            return bad(format!(
                "reward.alpha must be in [0, 1], got {}",
                self.alpha
            ));
        }
        if !(self.lambda.is_finite() && self.lambda >= 0.0) {
            return bad(format!(
                "reward.lambda must be finite and ≥ 0, got {}",
                self.lambda
            ));
        }
        if !(self.latency_unit_s.is_finite() && self.latency_unit_s > 0.0) {
            return bad(format!(
                "reward.latency_unit_s must be positive, got {}",
                self.latency_unit_s
            ));
        }
        if !(self.max_latency_units.is_finite() && self.max_latency_units > 0.0) {
            return bad(format!(
                "reward.max_latency_units must be positive, got {}",
                self.max_latency_units
            ));
        }
        Ok(())
    }

    /// Weighted utility α·U_PQ + (1 − α)·U_IoU.
    pub fn utility(&self, iou: f64, pq: f64) -> f64 {
        self.alpha * pq + (1.0 - self.alpha) * iou
    }

    /// L/L_unit, capped.
    pub fn latency_units(&self, max_latency_s: f64) -> f64 {
        (max_latency_s / self.latency_unit_s).min(self.max_latency_units)
    }

    /// The reward of eq. `reward`.
    pub fn reward(&self, iou: f64, pq: f64, max_latency_s: f64) -> f64 {
        self.utility(iou, pq) - self.lambda * self.latency_units(max_latency_s)
    }
}

/// max_u D_u / (R_u·B) over the selected UAVs, s (∞ if a rate is 0).
pub fn max_latency_s(bits: &[f64], rates_bps_hz: &[f64], bandwidth_hz: f64) -> f64 {
    bits.iter()
        .zip(rates_bps_hz)
        .map(|(&d, &r)| bhu_link::mimo::latency_s(d, r, bandwidth_hz))
        .fold(0.0, f64::max)
}

/// The paper's D_u = κ·X·Y·C·M in bits.
pub fn paper_bits(kappa: f64, width: usize, height: usize, channels: usize, bits: u32) -> f64 {
    kappa * (width * height * channels) as f64 * bits as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reward_by_hand() {
        // α = 0.5, λ = 0.3, L_unit = 0.5 s; IoU 0.52, PQ 0.40 → utility 0.46.
        // Two UAVs: 700 kbit at 2.0 bit/s/Hz and 300 kbit at 0.5 bit/s/Hz over 1.08 MHz:
        // latencies 0.324074 s and 0.555556 s → L = 0.555556 s = 1.111111 units → penalty 0.333333.
        let cfg = RewardConfig::default();
        let l = max_latency_s(&[700e3, 300e3], &[2.0, 0.5], 1.08e6);
        assert!((l - 300e3 / (0.5 * 1.08e6)).abs() < 1e-12);
        let r = cfg.reward(0.52, 0.40, l);
        assert!((r - (0.46 - 0.3 * (300e3 / 0.54e6) / 0.5)).abs() < 1e-12);
        assert!((r - 0.126_666_666_666_666_7).abs() < 1e-12, "{r}");
        // A zero rate is capped, not −∞.
        let capped = cfg.reward(0.5, 0.5, max_latency_s(&[1.0], &[0.0], 1.0));
        assert!((capped - (0.5 - 0.3 * 10.0)).abs() < 1e-12);
        assert_eq!(paper_bits(0.25, 480, 224, 3, 8), 645_120.0);
    }

    #[test]
    fn bad_configs_are_errors() {
        for cfg in [
            RewardConfig {
                alpha: 1.5,
                ..Default::default()
            },
            RewardConfig {
                lambda: -0.1,
                ..Default::default()
            },
            RewardConfig {
                lambda: f64::NAN,
                ..Default::default()
            },
            RewardConfig {
                latency_unit_s: 0.0,
                ..Default::default()
            },
        ] {
            assert!(cfg.validate().is_err());
        }
        assert!(RewardConfig::default().validate().is_ok());
    }
}
