//! TR 38.901 §7.5 clustered channel model with the TR 36.777 Annex B aerial-UE extensions.
//!
//! [`generate_link`] draws one BS–UAV link following steps 1–11 of TR 38.901 V17.0.0 §7.5
//! ("fast fading model", drop-based, Figure 7.5-1) and returns its rays ([`crate::path::Ray`]):
//!
//! 1. LOS/NLOS from the LOS probability ([`los_probability`]; TR 36.777 Table B-1 for aerial
//!    heights, TR 38.901 Table 7.4.2-1 below them);
//! 2. pathloss ([`pathloss_db`]; TR 36.777 Table B-2 / TR 38.901 Table 7.4.1-1) and log-normal
//!    shadow fading ([`shadow_fading_std_db`]; TR 36.777 Table B-3 / TR 38.901 Table 7.4.1-1);
//! 3. large-scale parameters SF, K, DS, ASD, ASA, ZSD, ZSA, correlated through the Cholesky factor
//!    of the TR 38.901 Table 7.5-6 cross-correlation matrix, with the aerial LSPs of TR 36.777
//!    (see *Aerial model* below), ZSD and the ZOD offset of Tables 7.5-7/7.5-8/7.5-9; ASA, ASD
//!    capped at 104°, ZSA, ZSD at 52°;
//! 4. cluster delays (eq. 7.5-1…7.5-4, with the LOS scaling C_τ);
//! 5. cluster powers (eq. 7.5-5…7.5-8), clusters more than 25 dB below the strongest removed;
//! 6. AOA/AOD/ZOA/ZOD (eq. 7.5-9…7.5-20) with C_φ (Table 7.5-2), C_θ (Table 7.5-4), the 20 ray
//!    offsets of Table 7.5-3 and the cluster spreads c_ASA, c_ASD, c_ZSA, (3/8)·10^{μ_lgZSD};
//! 7. random coupling of rays (within sub-clusters for the two strongest clusters);
//! 8. per-ray XPR (eq. 7.5-21); 9. four random initial phases per ray;
//! 10. the two strongest clusters split into three sub-clusters (Table 7.5-5: rays
//!     {1–8, 19, 20}, {9–12, 17, 18}, {13–16} at delays τ_n, τ_n + 1.28 c_DS, τ_n + 2.56 c_DS);
//! 11. in LOS the specular ray of eq. 7.5-29/7.5-30: scattered rays scaled by 1/(K_R + 1), the LOS
//!     ray of power K_R/(K_R + 1) with polarisation [[1, 0], [0, −1]]·exp(−j2π d3D/λ) at delay 0.
//!
//! Each ray of cluster n carries power P_n/M (M = 20) — times 1/(K_R + 1) in LOS — and the
//! polarisation matrix [[e^{jΦθθ}, √(1/κ) e^{jΦθφ}], [√(1/κ) e^{jΦφθ}, e^{jΦφφ}]] of eq. 7.5-22.
//! With [`ClusterOptions::apply_pathloss`] every power is multiplied by 10^{−(PL+SF)/10}, so the
//! total ray power of a link is exactly 10^{−(PL+SF)/10} (1 without pathloss).
//!
//! # Orientation of the rays
//!
//! The model is written for the downlink: the BS is the transmitter (departure angles AOD, ZOD),
//! the UAV the receiver (arrival angles AOA, ZOA). The crate uses reciprocity for the uplink, so a
//! [`crate::path::Ray`] carries `bs_dir` = (ZOD, AOD) and `ue_dir` = (ZOA, AOA). The mean LOS
//! directions are BS→UAV at the BS and UAV→BS at the UAV. The LOS ray, when present, is always
//! `rays[0]`. All rays of one (sub-)cluster share bit-identical delays, so
//! [`crate::path::frequency_response`] sums them as one tap.
//!
//! # Aerial model (TR 36.777 V15.0.0 Annex B)
//!
//! Above 22.5 m (UMa-AV, UMi-AV) or 10 m (RMa-AV) TR 36.777 Table B-4 selects one of three
//! fast-fading alternatives of clause B.1. This module implements:
//!
//! - [`AerialFastFading::ModifiedLsp`] (default) — **Alternative 2** (B.1.2): the TR 38.901 §7.5
//!   procedure with DS, ASA, ASD, ZSA, ZSD and K from the height-dependent fits of Table B.1.2-1
//!   (RMa-AV) and Table B.1.2-2 (UMa-AV); all other parameters (cross-correlations, r_τ, XPR,
//!   number of clusters, cluster spreads, per-cluster shadowing) from TR 38.901 Table 7.5-6, and the
//!   ZOD offset of Tables 7.5-7/7.5-9 evaluated at the UAV height. **UMi-AV**: Alternative 2 refers
//!   to an external contribution (reference \[9\] of TR 36.777) whose parameters are not in the TR and
//!   could not be found; UMi-AV therefore uses Alternative 3 under both choices.
//! - [`AerialFastFading::ConstantK`] — **Alternative 3** (B.1.3): TR 38.901 §7.5 with its
//!   terrestrial parameters evaluated at the UAV height and K = 15 dB (no spread).
//!
//! Alternative 1 (CDL-D based, B.1.1) is not implemented.
//!
//! The fits of Table B.1.2-2 give very small arrival spreads at high altitude (e.g. UMa-AV LOS at
//! 50 m: median ASA = 10^−5.85 °) with large log-spreads; they are used as published.
//!
//! # Scope and deviations
//!
//! - **No spatial consistency**: every call draws an independent link. LSPs, LOS states and small-
//!   scale parameters are not correlated across links, UAVs or time (the autocorrelation distances
//!   of Table 7.5-6 and the procedures of §7.6.3 are not used). Links from co-sited sectors that
//!   should share their LSPs must reuse the same draw.
//! - Outdoor UAVs only (no O2I), no blockage, no oxygen absorption, no Doppler (the crate applies
//!   the UAV's displacement in [`crate::path::frequency_response`]).
//! - Cluster powers that survive the −25 dB removal are renormalised to sum to one (TR 38.901
//!   leaves the sum slightly below one), so that the link's power equals its large-scale gain.
//!   Angles use the un-renormalised powers of eq. 7.5-6/7.5-8, as the TR does.
//! - The K (dB) entering the heuristic polynomials C_τ, C_φ^LOS, C_θ^LOS (eq. 7.5-3, 7.5-10,
//!   7.5-15) is clamped to [`tables::K_POLY_RANGE_DB`]; powers use the unclamped K.
//! - UMa at 13–22.5 m uses h_E = 1 m in the breakpoint distance (no random h_E).
//!
//! See [`tables`] for every number and its source.

pub mod cluster;
pub mod lsp;
pub mod pathloss;
pub mod tables;

pub use cluster::generate_link;
pub use pathloss::{
    is_aerial, k_factor_params_db, k_factor_params_db_with, los_probability, pathloss_db,
    shadow_fading_std_db,
};

use crate::geometry::Vec3;
use crate::path::Ray;
use serde::{Deserialize, Serialize};

/// Deployment scenario of TR 36.777 Annex B (the aerial variants of TR 38.901 UMa, UMi-Street
/// Canyon and RMa). The terrestrial TR 38.901 models apply below the aerial height thresholds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Scenario {
    /// Urban macro with aerial UEs (BS nominally 25 m).
    #[default]
    UmaAv,
    /// Urban micro (street canyon) with aerial UEs (BS nominally 10 m).
    UmiAv,
    /// Rural macro with aerial UEs (BS nominally 35 m).
    RmaAv,
}

/// Which TR 36.777 clause-B.1 fast-fading alternative to use at aerial heights.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum AerialFastFading {
    /// Alternative 2: height-dependent DS/ASA/ASD/ZSA/ZSD/K (Tables B.1.2-1/-2); UMi-AV falls back
    /// to Alternative 3.
    #[default]
    ModifiedLsp,
    /// Alternative 3: TR 38.901 parameters with K = 15 dB.
    ConstantK,
}

/// Positions of the two ends and the carrier. Heights are the z coordinates (m above ground).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LinkGeometry {
    pub bs_position_m: Vec3,
    pub ue_position_m: Vec3,
    pub carrier_hz: f64,
}

/// The large-scale state of a generated link.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct LargeScale {
    pub los: bool,
    /// LOS probability of the geometry (whether or not the condition was forced).
    pub los_probability: f64,
    /// Mean pathloss, dB (without shadow fading).
    pub pathloss_db: f64,
    /// Shadow-fading realisation, dB (the link's loss is `pathloss_db + shadow_fading_db`).
    pub shadow_fading_db: f64,
    /// Ricean K-factor realisation, dB (LOS only).
    pub k_factor_db: Option<f64>,
    /// RMS delay spread (the LSP DS), s.
    pub delay_spread_s: f64,
    pub asd_deg: f64,
    pub asa_deg: f64,
    pub zsd_deg: f64,
    pub zsa_deg: f64,
    /// Clusters kept after the −25 dB removal (each contributes 20 rays).
    pub num_clusters: usize,
}

/// One generated link: its large-scale state and its rays (LOS ray first when present).
#[derive(Clone, Debug)]
pub struct ClusteredLink {
    pub large_scale: LargeScale,
    pub rays: Vec<Ray>,
}

/// Options of [`generate_link`].
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ClusterOptions {
    /// Force LOS (`Some(true)`) or NLOS (`Some(false)`) instead of drawing it.
    pub force_los: Option<bool>,
    /// Include 10^{−(PL+SF)/20} in the ray amplitudes (default `true`).
    pub apply_pathloss: bool,
    /// Fast-fading alternative at aerial heights (default Alternative 2).
    pub aerial_model: AerialFastFading,
}

impl Default for ClusterOptions {
    fn default() -> Self {
        Self {
            force_los: None,
            apply_pathloss: true,
            aerial_model: AerialFastFading::default(),
        }
    }
}
