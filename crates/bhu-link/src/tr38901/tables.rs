//! Every number of the model, each table with its source.
//!
//! Sources and how they were checked (see the module docs of [`super`] for the full list):
//!
//! - **TR 38.901 V17.0.0** (§7.4, §7.5). Tables 7.5-6, 7.5-7, 7.5-8 and 7.5-9 for UMa, UMi-Street
//!   Canyon and RMa are the same in V14.3.0 … V18 (V19 changed UMa/UMi LOS for 7–24 GHz; those newer
//!   numbers are *not* used). Cross-checked against two independent public transcriptions: the
//!   Sionna parameter files (`NVlabs/sionna`, `models/v16_1/*.json` and the older `models/*.json`)
//!   and the QuaDRiGa configuration files (`fraunhoferhhi/QuaDRiGa`, `3GPP_38.901_*.conf`), plus
//!   the structured copy in `MehdiZD97/3gpp-tr-library` (V19.4.0, for the unchanged tables).
//! - **TR 36.777 V15.0.0** Annex B (Tables B-1, B-2, B-3, B-4, B.1.2-1, B.1.2-2, clause B.1.3).
//!   Read from the structured copy in `MehdiZD97/3gpp-tr-library` (transcribed from the PDF).
//!   Tables B-1…B-3 and B.1.2-2 (UMa-AV) were cross-checked against independent public
//!   implementations (a NIST MATLAB/Python aerial-channel code, an open MATLAB system-level
//!   simulator implementing "AV alternative 2" for UMa); Table B.1.2-1 (RMa-AV) has a single source.
//!
//! Units: distances and heights in metres, carrier frequency `fc` in GHz inside every formula (as in
//! the TRs), angles in degrees, delays in ns where a table says ns, log-domain LSPs in log10 units.

/// `offset + slope · x`, where `x` is the table's frequency (or height) variable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lin {
    pub offset: f64,
    pub slope: f64,
}

impl Lin {
    pub const fn new(offset: f64, slope: f64) -> Self {
        Self { offset, slope }
    }
    /// A constant (slope 0).
    pub const fn c(offset: f64) -> Self {
        Self { offset, slope: 0.0 }
    }
    pub fn at(&self, x: f64) -> f64 {
        self.offset + self.slope * x
    }
}

/// Mean and standard deviation of a log-normal LSP, each linear in the table variable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MuSigma {
    pub mu: Lin,
    pub sigma: Lin,
}

const fn ms(mu: Lin, sigma: Lin) -> MuSigma {
    MuSigma { mu, sigma }
}

// ------------------------------------------------------------------------------------------------
// Validity ranges
// ------------------------------------------------------------------------------------------------

/// Lowest UT height of all three scenarios, m (TR 36.777 V15.0.0 Tables B-1…B-4: "1.5m <= hUT").
pub const MIN_UT_HEIGHT_M: f64 = 1.5;
/// Highest aerial UT height, m (TR 36.777 V15.0.0 Tables B-1…B-4: "hUT <= 300m").
pub const MAX_UT_HEIGHT_M: f64 = 300.0;
/// UMa-AV / UMi-AV: heights above this use the aerial models, at or below it TR 38.901
/// (TR 36.777 V15.0.0 Tables B-1…B-4: "1.5m <= hUT <= 22.5m" → TR 38.901).
pub const UMA_UMI_AERIAL_ABOVE_M: f64 = 22.5;
/// RMa-AV: heights above this use the aerial models (TR 36.777 V15.0.0 Tables B-1…B-4:
/// "1.5m <= hUT <= 10m" → TR 38.901).
pub const RMA_AERIAL_ABOVE_M: f64 = 10.0;
/// UMa-AV NLOS pathloss and shadow fading hold only up to this height, m (TR 36.777 V15.0.0
/// Table B-2 "10m < hUT <= 100m", Table B-3 "22.5m < hUT <= 100m"); above it the LOS probability
/// of Table B-1 is 1.
pub const UMA_AV_NLOS_MAX_H_M: f64 = 100.0;
/// RMa-AV NLOS shadow fading holds only up to this height, m (TR 36.777 V15.0.0 Table B-3
/// "10m < hUT <= 40m"); above it the LOS probability of Table B-1 is 1.
pub const RMA_AV_NLOS_MAX_H_M: f64 = 40.0;

/// BS heights accepted, m. TR 38.901 V17.0.0 Table 7.4.1-1 gives 10 m ≤ h_BS ≤ 150 m as the RMa
/// range (UMa and UMi are specified for 25 m and 10 m); the aerial fits of TR 36.777 were derived
/// with 35 / 25 / 10 m (Table B-1 Note 1). Other BS heights are rejected.
pub const BS_HEIGHT_RANGE_M: (f64, f64) = (10.0, 150.0);

/// Carrier range of TR 38.901 V17.0.0 UMa / UMi (§7.4, "0.5-100 GHz"), Hz.
pub const CARRIER_RANGE_UMA_UMI_HZ: (f64, f64) = (0.5e9, 100e9);
/// Carrier range of TR 38.901 V17.0.0 RMa (Table 7.2-3 and §7.5 step 1: RMa up to 7 GHz), Hz.
pub const CARRIER_RANGE_RMA_HZ: (f64, f64) = (0.5e9, 7e9);
/// Carrier range accepted for aerial heights, Hz. **Implementation choice:** TR 36.777 Annex B
/// states no frequency range; the study is an LTE study evaluated at sub-6 GHz carriers, so the
/// aerial formulas are accepted for 0.5–6 GHz only.
pub const CARRIER_RANGE_AERIAL_HZ: (f64, f64) = (0.5e9, 6e9);

/// Lowest 2D distance of the TR 38.901 terrestrial pathloss formulas, m (Table 7.4.1-1,
/// "10m <= d2D"). TR 36.777 gives no lower bound for aerial UEs.
pub const MIN_D2D_TERRESTRIAL_M: f64 = 10.0;
/// Highest 2D distance of TR 38.901 UMa / UMi / RMa-NLOS pathloss, m (Table 7.4.1-1, "5km").
pub const MAX_D2D_TERRESTRIAL_M: f64 = 5_000.0;
/// Highest 2D distance of UMa-AV / UMi-AV pathloss, m (TR 36.777 V15.0.0 Table B-2, "d2D <= 4km").
pub const MAX_D2D_UMA_UMI_AV_M: f64 = 4_000.0;
/// Highest 2D distance of RMa-AV pathloss, m (TR 36.777 V15.0.0 Table B-2, "d2D <= 10km").
pub const MAX_D2D_RMA_AV_M: f64 = 10_000.0;
/// Smallest 3D distance accepted, m (keeps log10(d3D) of the pathloss formulas finite and ≥ 0).
pub const MIN_D3D_M: f64 = 1.0;

// ------------------------------------------------------------------------------------------------
// LOS probability
// ------------------------------------------------------------------------------------------------

/// TR 38.901 V17.0.0 Table 7.4.2-1, RMa: Pr = 1 for d2D ≤ 10 m, exp(−(d2D − 10)/1000) beyond.
pub const LOS_RMA_D0_M: f64 = 10.0;
/// See [`LOS_RMA_D0_M`].
pub const LOS_RMA_SCALE_M: f64 = 1000.0;
/// TR 38.901 V17.0.0 Table 7.4.2-1, UMi-Street Canyon: Pr = 1 for d2D ≤ 18 m,
/// 18/d2D + exp(−d2D/36)(1 − 18/d2D) beyond.
pub const LOS_UMI_D1_M: f64 = 18.0;
/// See [`LOS_UMI_D1_M`].
pub const LOS_UMI_D2_M: f64 = 36.0;
/// TR 38.901 V17.0.0 Table 7.4.2-1, UMa: Pr = 1 for d2D ≤ 18 m,
/// [18/d2D + exp(−d2D/63)(1 − 18/d2D)]·(1 + C'(h_UT)·(5/4)(d2D/100)³ exp(−d2D/150)) beyond,
/// C'(h_UT) = 0 for h_UT ≤ 13 m, ((h_UT − 13)/10)^1.5 for 13 m < h_UT ≤ 23 m.
pub const LOS_UMA_D1_M: f64 = 18.0;
/// See [`LOS_UMA_D1_M`].
pub const LOS_UMA_D2_M: f64 = 63.0;
/// See [`LOS_UMA_D1_M`]: C'(h) threshold 13 m, divisor 10 m, exponent 1.5.
pub const LOS_UMA_C_H0_M: f64 = 13.0;
/// See [`LOS_UMA_D1_M`].
pub const LOS_UMA_C_HSCALE_M: f64 = 10.0;
/// See [`LOS_UMA_D1_M`].
pub const LOS_UMA_C_EXP: f64 = 1.5;
/// See [`LOS_UMA_D1_M`]: the (5/4)(d2D/100)³ exp(−d2D/150) term.
pub const LOS_UMA_G_GAIN: f64 = 5.0 / 4.0;
/// See [`LOS_UMA_D1_M`].
pub const LOS_UMA_G_DREF_M: f64 = 100.0;
/// See [`LOS_UMA_D1_M`].
pub const LOS_UMA_G_DDECAY_M: f64 = 150.0;

/// The aerial LOS-probability form of TR 36.777 V15.0.0 Table B-1:
/// Pr = 1 for d2D ≤ d1, d1/d2D + exp(−d2D/p1)(1 − d1/d2D) beyond, with
/// p1 = max(p1_log·log10(h_UT) + p1_offset, p1_floor) and d1 = max(d1_log·log10(h_UT) + d1_offset, d1_floor).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AerialLosFit {
    pub p1_log: f64,
    pub p1_offset: f64,
    /// `f64::NEG_INFINITY` where the table has no floor.
    pub p1_floor: f64,
    pub d1_log: f64,
    pub d1_offset: f64,
    pub d1_floor: f64,
    /// Above this height the table gives Pr = 1 (100 %), m; `f64::INFINITY` if never.
    pub always_los_above_m: f64,
}

/// TR 36.777 V15.0.0 Table B-1, RMa-AV, 10 m < h_UT ≤ 40 m (Pr = 1 for 40 m < h_UT ≤ 300 m):
/// p1 = max(15021 log10(h_UT) − 16053, 1000), d1 = max(1350.8 log10(h_UT) − 1602, 18).
pub const LOS_RMA_AV: AerialLosFit = AerialLosFit {
    p1_log: 15021.0,
    p1_offset: -16053.0,
    p1_floor: 1000.0,
    d1_log: 1350.8,
    d1_offset: -1602.0,
    d1_floor: 18.0,
    always_los_above_m: 40.0,
};

/// TR 36.777 V15.0.0 Table B-1, UMa-AV, 22.5 m < h_UT ≤ 100 m (Pr = 1 for 100 m < h_UT ≤ 300 m):
/// p1 = 4300 log10(h_UT) − 3800, d1 = max(460 log10(h_UT) − 700, 18).
pub const LOS_UMA_AV: AerialLosFit = AerialLosFit {
    p1_log: 4300.0,
    p1_offset: -3800.0,
    p1_floor: f64::NEG_INFINITY,
    d1_log: 460.0,
    d1_offset: -700.0,
    d1_floor: 18.0,
    always_los_above_m: 100.0,
};

/// TR 36.777 V15.0.0 Table B-1, UMi-AV, 22.5 m < h_UT ≤ 300 m:
/// p1 = 233.98 log10(h_UT) − 0.95, d1 = max(294.05 log10(h_UT) − 432.94, 18).
pub const LOS_UMI_AV: AerialLosFit = AerialLosFit {
    p1_log: 233.98,
    p1_offset: -0.95,
    p1_floor: f64::NEG_INFINITY,
    d1_log: 294.05,
    d1_offset: -432.94,
    d1_floor: 18.0,
    always_los_above_m: f64::INFINITY,
};

// ------------------------------------------------------------------------------------------------
// Pathloss and shadow fading, terrestrial (TR 38.901 V17.0.0 Table 7.4.1-1)
// ------------------------------------------------------------------------------------------------

/// TR 38.901 V17.0.0 Table 7.4.1-1 note 1: effective environment height h_E = 1 m for UMi, and for
/// UMa with probability 1/(1 + C(d2D, h_UT)) (C = 0 for h_UT < 13 m). **Implementation choice:**
/// the mean pathloss of this crate always uses h_E = 1 m (exact for h_UT < 13 m; for 13–22.5 m UMa
/// the random larger h_E of the note is not drawn).
pub const ENV_HEIGHT_M: f64 = 1.0;
/// Speed of light used by the TR 38.901 V17.0.0 breakpoint distances, m/s (Table 7.4.1-1 note 1:
/// "c = 3.0×10^8 m/s").
pub const C_BREAKPOINT_M_S: f64 = 3.0e8;
/// Breakpoint factor 4 of d'_BP = 4 h'_BS h'_UT f_c / c (TR 38.901 V17.0.0 Table 7.4.1-1 note 1).
pub const BP_FACTOR_UMA_UMI: f64 = 4.0;
/// Breakpoint factor 2π of d_BP = 2π h_BS h_UT f_c / c (TR 38.901 V17.0.0 Table 7.4.1-1 note 5).
pub const BP_FACTOR_RMA: f64 = 2.0 * std::f64::consts::PI;

/// Dual-slope LOS pathloss of TR 38.901 V17.0.0 Table 7.4.1-1 (UMa, UMi):
/// PL1 = a + b1 log10(d3D) + c log10(fc); PL2 = a + b2 log10(d3D) + c log10(fc) − bp·log10(d'_BP² + (h_BS − h_UT)²).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DualSlopeLos {
    pub a: f64,
    pub b1: f64,
    pub b2: f64,
    pub c: f64,
    pub bp: f64,
}

/// TR 38.901 V17.0.0 Table 7.4.1-1, UMa LOS: 28.0 + 22 log10(d3D) + 20 log10(fc);
/// 28.0 + 40 log10(d3D) + 20 log10(fc) − 9 log10(d'_BP² + (h_BS − h_UT)²). σ_SF = 4 dB.
pub const PL_UMA_LOS: DualSlopeLos = DualSlopeLos {
    a: 28.0,
    b1: 22.0,
    b2: 40.0,
    c: 20.0,
    bp: 9.0,
};
/// TR 38.901 V17.0.0 Table 7.4.1-1, UMi-Street Canyon LOS: 32.4 + 21 log10(d3D) + 20 log10(fc);
/// 32.4 + 40 log10(d3D) + 20 log10(fc) − 9.5 log10(d'_BP² + (h_BS − h_UT)²). σ_SF = 4 dB.
pub const PL_UMI_LOS: DualSlopeLos = DualSlopeLos {
    a: 32.4,
    b1: 21.0,
    b2: 40.0,
    c: 20.0,
    bp: 9.5,
};

/// NLOS pathloss PL' = a + b log10(d3D) + c log10(fc) − e (h_UT − 1.5) of TR 38.901 V17.0.0
/// Table 7.4.1-1 (UMa, UMi); PL = max(PL_LOS, PL').
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SingleSlopeNlos {
    pub a: f64,
    pub b: f64,
    pub c: f64,
    pub e: f64,
    pub h_ref: f64,
}

/// TR 38.901 V17.0.0 Table 7.4.1-1, UMa NLOS: 13.54 + 39.08 log10(d3D) + 20 log10(fc) − 0.6 (h_UT − 1.5). σ_SF = 6 dB.
pub const PL_UMA_NLOS: SingleSlopeNlos = SingleSlopeNlos {
    a: 13.54,
    b: 39.08,
    c: 20.0,
    e: 0.6,
    h_ref: 1.5,
};
/// TR 38.901 V17.0.0 Table 7.4.1-1, UMi-Street Canyon NLOS: 22.4 + 35.3 log10(d3D) + 21.3 log10(fc) − 0.3 (h_UT − 1.5). σ_SF = 7.82 dB.
pub const PL_UMI_NLOS: SingleSlopeNlos = SingleSlopeNlos {
    a: 22.4,
    b: 35.3,
    c: 21.3,
    e: 0.3,
    h_ref: 1.5,
};

/// TR 38.901 V17.0.0 Table 7.4.1-1, RMa: average building height h and street width W, m
/// (default values of the table: h = 5 m, W = 20 m).
pub const RMA_BUILDING_HEIGHT_M: f64 = 5.0;
/// See [`RMA_BUILDING_HEIGHT_M`].
pub const RMA_STREET_WIDTH_M: f64 = 20.0;

/// TR 38.901 V17.0.0 Table 7.4.1-1, RMa LOS:
/// PL1 = 20 log10(40π d3D fc/3) + min(0.03 h^1.72, 10) log10(d3D) − min(0.044 h^1.72, 14.77) + 0.002 log10(h) d3D,
/// PL2 = PL1(d_BP) + 40 log10(d3D/d_BP); σ_SF = 4 dB before, 6 dB after the breakpoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RmaLos {
    pub h_exp: f64,
    pub a1: f64,
    pub a1_max: f64,
    pub a2: f64,
    pub a2_max: f64,
    pub a3: f64,
    pub slope2: f64,
}
/// See [`RmaLos`].
pub const PL_RMA_LOS: RmaLos = RmaLos {
    h_exp: 1.72,
    a1: 0.03,
    a1_max: 10.0,
    a2: 0.044,
    a2_max: 14.77,
    a3: 0.002,
    slope2: 40.0,
};

/// TR 38.901 V17.0.0 Table 7.4.1-1, RMa NLOS:
/// PL' = 161.04 − 7.1 log10(W) + 7.5 log10(h) − (24.37 − 3.7 (h/h_BS)²) log10(h_BS)
///       + (43.42 − 3.1 log10(h_BS))(log10(d3D) − 3) + 20 log10(fc) − (3.2 (log10(11.75 h_UT))² − 4.97);
/// PL = max(PL_LOS, PL'); σ_SF = 8 dB.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RmaNlos {
    pub k0: f64,
    pub kw: f64,
    pub kh: f64,
    pub kbs0: f64,
    pub kbs_h: f64,
    pub kd0: f64,
    pub kd_bs: f64,
    pub kd_ref: f64,
    pub kf: f64,
    pub kut: f64,
    pub kut_scale: f64,
    pub kut0: f64,
}
/// See [`RmaNlos`].
pub const PL_RMA_NLOS: RmaNlos = RmaNlos {
    k0: 161.04,
    kw: 7.1,
    kh: 7.5,
    kbs0: 24.37,
    kbs_h: 3.7,
    kd0: 43.42,
    kd_bs: 3.1,
    kd_ref: 3.0,
    kf: 20.0,
    kut: 3.2,
    kut_scale: 11.75,
    kut0: 4.97,
};

/// Shadow-fading standard deviations of TR 38.901 V17.0.0 Table 7.4.1-1, dB.
pub const SF_UMA_LOS_DB: f64 = 4.0;
/// See [`SF_UMA_LOS_DB`].
pub const SF_UMA_NLOS_DB: f64 = 6.0;
/// See [`SF_UMA_LOS_DB`].
pub const SF_UMI_LOS_DB: f64 = 4.0;
/// See [`SF_UMA_LOS_DB`].
pub const SF_UMI_NLOS_DB: f64 = 7.82;
/// See [`SF_UMA_LOS_DB`] (RMa LOS before the breakpoint).
pub const SF_RMA_LOS_BEFORE_BP_DB: f64 = 4.0;
/// See [`SF_UMA_LOS_DB`] (RMa LOS after the breakpoint).
pub const SF_RMA_LOS_AFTER_BP_DB: f64 = 6.0;
/// See [`SF_UMA_LOS_DB`].
pub const SF_RMA_NLOS_DB: f64 = 8.0;

// ------------------------------------------------------------------------------------------------
// Pathloss and shadow fading, aerial (TR 36.777 V15.0.0 Tables B-2, B-3)
// ------------------------------------------------------------------------------------------------

/// TR 36.777 V15.0.0 Table B-2, RMa-AV LOS (10 m < h_UT ≤ 300 m, d2D ≤ 10 km):
/// PL = max(23.9 − 1.8 log10(h_UT), 20) log10(d3D) + 20 log10(40π fc/3).
pub const PL_RMA_AV_LOS: (f64, f64, f64) = (23.9, -1.8, 20.0);
/// TR 36.777 V15.0.0 Table B-2, RMa-AV NLOS (10 m < h_UT ≤ 300 m, d2D ≤ 10 km):
/// PL = max(PL_RMa-AV-LOS, −12 + (35 − 5.3 log10(h_UT)) log10(d3D) + 20 log10(40π fc/3)).
pub const PL_RMA_AV_NLOS: (f64, f64, f64) = (-12.0, 35.0, -5.3);
/// TR 36.777 V15.0.0 Table B-2, UMa-AV LOS (22.5 m < h_UT ≤ 300 m, d2D ≤ 4 km):
/// PL = 28.0 + 22 log10(d3D) + 20 log10(fc).
pub const PL_UMA_AV_LOS: (f64, f64, f64) = (28.0, 22.0, 20.0);
/// TR 36.777 V15.0.0 Table B-2, UMa-AV NLOS (h_UT ≤ 100 m, d2D ≤ 4 km):
/// PL = −17.5 + (46 − 7 log10(h_UT)) log10(d3D) + 20 log10(40π fc/3).
/// (Not max'ed with the LOS formula: the table writes it without max.)
pub const PL_UMA_AV_NLOS: (f64, f64, f64) = (-17.5, 46.0, -7.0);
/// TR 36.777 V15.0.0 Table B-2, UMi-AV LOS (22.5 m < h_UT ≤ 300 m, d2D ≤ 4 km):
/// PL = max(PL_free-space, 30.9 + (22.25 − 0.5 log10(h_UT)) log10(d3D) + 20 log10(fc)).
pub const PL_UMI_AV_LOS: (f64, f64, f64, f64) = (30.9, 22.25, -0.5, 20.0);
/// TR 36.777 V15.0.0 Table B-2, UMi-AV NLOS (22.5 m < h_UT ≤ 300 m, d2D ≤ 4 km):
/// PL = max(PL_UMi-AV-LOS, 32.4 + (43.2 − 7.6 log10(h_UT)) log10(d3D) + 20 log10(fc)).
pub const PL_UMI_AV_NLOS: (f64, f64, f64, f64) = (32.4, 43.2, -7.6, 20.0);
/// Free-space loss 20 log10(40π d3D fc/3) (d in m, fc in GHz), used by TR 38.901 RMa and
/// TR 36.777 Table B-2 (UMi-AV note 3, RMa-AV): the coefficient 20 and the 40π/3 constant.
pub const FREE_SPACE_COEFF: f64 = 20.0;
/// See [`FREE_SPACE_COEFF`].
pub const FREE_SPACE_K: f64 = 40.0 * std::f64::consts::PI / 3.0;

/// TR 36.777 V15.0.0 Table B-3, RMa-AV LOS (10 m < h_UT ≤ 300 m): σ_SF = 4.2 exp(−0.0046 h_UT) dB.
pub const SF_RMA_AV_LOS: (f64, f64) = (4.2, -0.0046);
/// TR 36.777 V15.0.0 Table B-3, RMa-AV NLOS (10 m < h_UT ≤ 40 m): σ_SF = 6 dB.
pub const SF_RMA_AV_NLOS_DB: f64 = 6.0;
/// TR 36.777 V15.0.0 Table B-3, UMa-AV LOS (22.5 m < h_UT ≤ 300 m): σ_SF = 4.64 exp(−0.0066 h_UT) dB.
pub const SF_UMA_AV_LOS: (f64, f64) = (4.64, -0.0066);
/// TR 36.777 V15.0.0 Table B-3, UMa-AV NLOS (22.5 m < h_UT ≤ 100 m): σ_SF = 6 dB.
pub const SF_UMA_AV_NLOS_DB: f64 = 6.0;
/// TR 36.777 V15.0.0 Table B-3, UMi-AV LOS (22.5 m < h_UT ≤ 300 m): σ_SF = max(5 exp(−0.01 h_UT), 2) dB.
pub const SF_UMI_AV_LOS: (f64, f64, f64) = (5.0, -0.01, 2.0);
/// TR 36.777 V15.0.0 Table B-3, UMi-AV NLOS (22.5 m < h_UT ≤ 300 m): σ_SF = 8 dB.
pub const SF_UMI_AV_NLOS_DB: f64 = 8.0;

// ------------------------------------------------------------------------------------------------
// Large-scale parameters, terrestrial (TR 38.901 V17.0.0 Table 7.5-6 Part-1)
// ------------------------------------------------------------------------------------------------

/// Cross-correlations of TR 38.901 V17.0.0 Table 7.5-6 Part-1 (rows "Cross-Correlations"); `k_*`
/// entries are N/A (0 here) for NLOS.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CrossCorr {
    pub asd_ds: f64,
    pub asa_ds: f64,
    pub asa_sf: f64,
    pub asd_sf: f64,
    pub ds_sf: f64,
    pub asd_asa: f64,
    pub asd_k: f64,
    pub asa_k: f64,
    pub ds_k: f64,
    pub sf_k: f64,
    pub zsd_sf: f64,
    pub zsa_sf: f64,
    pub zsd_k: f64,
    pub zsa_k: f64,
    pub zsd_ds: f64,
    pub zsa_ds: f64,
    pub zsd_asd: f64,
    pub zsa_asd: f64,
    pub zsd_asa: f64,
    pub zsa_asa: f64,
    pub zsd_zsa: f64,
}

impl CrossCorr {
    /// The 7×7 correlation matrix in the LSP order of TR 38.901 §7.5 step 4:
    /// [SF, K, DS, ASD, ASA, ZSD, ZSA].
    pub fn matrix(&self) -> [[f64; 7]; 7] {
        const SF: usize = 0;
        const K: usize = 1;
        const DS: usize = 2;
        const ASD: usize = 3;
        const ASA: usize = 4;
        const ZSD: usize = 5;
        const ZSA: usize = 6;
        let mut m = [[0.0; 7]; 7];
        for (i, row) in m.iter_mut().enumerate() {
            row[i] = 1.0;
        }
        let pairs = [
            (ASD, DS, self.asd_ds),
            (ASA, DS, self.asa_ds),
            (ASA, SF, self.asa_sf),
            (ASD, SF, self.asd_sf),
            (DS, SF, self.ds_sf),
            (ASD, ASA, self.asd_asa),
            (ASD, K, self.asd_k),
            (ASA, K, self.asa_k),
            (DS, K, self.ds_k),
            (SF, K, self.sf_k),
            (ZSD, SF, self.zsd_sf),
            (ZSA, SF, self.zsa_sf),
            (ZSD, K, self.zsd_k),
            (ZSA, K, self.zsa_k),
            (ZSD, DS, self.zsd_ds),
            (ZSA, DS, self.zsa_ds),
            (ZSD, ASD, self.zsd_asd),
            (ZSA, ASD, self.zsa_asd),
            (ZSD, ASA, self.zsd_asa),
            (ZSA, ASA, self.zsa_asa),
            (ZSD, ZSA, self.zsd_zsa),
        ];
        for (i, j, v) in pairs {
            m[i][j] = v;
            m[j][i] = v;
        }
        m
    }
}

/// Cluster delay spread c_DS in ns: max(floor, lin(x)) with x the table's frequency variable.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClusterDelaySpread {
    pub ns: Lin,
    pub floor_ns: f64,
}

/// c_DS used where TR 38.901 Table 7.5-6 gives "N/A" (RMa): 3.91 ns (TR 38.901 V17.0.0 §7.5
/// step 11, text below eq. 7.5-26).
pub const C_DS_UNSPECIFIED_NS: f64 = 3.91;

/// One column of TR 38.901 V17.0.0 Table 7.5-6 Part-1 (one scenario and propagation condition).
///
/// `lg_*` parameters are in log10 units (DS in log10(s), angles in log10(deg)) and linear in the
/// frequency variable x of the scenario (UMa: log10(fc), UMi: log10(1 + fc), RMa: none).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Table756 {
    pub lg_ds: MuSigma,
    pub lg_asd: MuSigma,
    pub lg_asa: MuSigma,
    pub lg_zsa: MuSigma,
    /// K-factor mean and std, dB (LOS only).
    pub k_db: Option<(f64, f64)>,
    pub corr: CrossCorr,
    pub r_tau: f64,
    pub xpr_mu_db: f64,
    pub xpr_sigma_db: f64,
    pub num_clusters: usize,
    pub rays_per_cluster: usize,
    /// `None` = "N/A" (use [`C_DS_UNSPECIFIED_NS`]).
    pub c_ds: Option<ClusterDelaySpread>,
    pub c_asd_deg: f64,
    pub c_asa_deg: f64,
    pub c_zsa_deg: f64,
    pub zeta_db: f64,
}

/// TR 38.901 V17.0.0 Table 7.5-6 note 6/7: frequencies below which the UMa (6 GHz) and UMi (2 GHz)
/// frequency-dependent LSPs are evaluated at that frequency instead (GHz).
pub const UMA_LSP_MIN_FC_GHZ: f64 = 6.0;
/// See [`UMA_LSP_MIN_FC_GHZ`].
pub const UMI_LSP_MIN_FC_GHZ: f64 = 2.0;

/// TR 38.901 V17.0.0 Table 7.5-6 Part-1, UMa LOS (x = log10(fc), fc ≥ 6 GHz per note 6).
/// Cross-checked: Sionna `v16_1/UMa_LoS.json`.
pub const T756_UMA_LOS: Table756 = Table756 {
    lg_ds: ms(Lin::new(-6.955, -0.0963), Lin::c(0.66)),
    lg_asd: ms(Lin::new(1.06, 0.1114), Lin::c(0.28)),
    lg_asa: ms(Lin::c(1.81), Lin::c(0.20)),
    lg_zsa: ms(Lin::c(0.95), Lin::c(0.16)),
    k_db: Some((9.0, 3.5)),
    corr: CrossCorr {
        asd_ds: 0.4,
        asa_ds: 0.8,
        asa_sf: -0.5,
        asd_sf: -0.5,
        ds_sf: -0.4,
        asd_asa: 0.0,
        asd_k: 0.0,
        asa_k: -0.2,
        ds_k: -0.4,
        sf_k: 0.0,
        zsd_sf: 0.0,
        zsa_sf: -0.8,
        zsd_k: 0.0,
        zsa_k: 0.0,
        zsd_ds: -0.2,
        zsa_ds: 0.0,
        zsd_asd: 0.5,
        zsa_asd: 0.0,
        zsd_asa: -0.3,
        zsa_asa: 0.4,
        zsd_zsa: 0.0,
    },
    r_tau: 2.5,
    xpr_mu_db: 8.0,
    xpr_sigma_db: 4.0,
    num_clusters: 12,
    rays_per_cluster: 20,
    c_ds: Some(ClusterDelaySpread {
        ns: Lin::new(6.5622, -3.4084),
        floor_ns: 0.25,
    }),
    c_asd_deg: 5.0,
    c_asa_deg: 11.0,
    c_zsa_deg: 7.0,
    zeta_db: 3.0,
};

/// TR 38.901 V17.0.0 Table 7.5-6 Part-1, UMa NLOS (x = log10(fc), fc ≥ 6 GHz per note 6).
/// Cross-checked: Sionna `UMa_NLoS.json`, QuaDRiGa `3GPP_38.901_UMa_NLOS.conf`.
// −6.28 is the table's μ_lgDS offset, not an approximation of 2π.
#[allow(clippy::approx_constant)]
pub const T756_UMA_NLOS: Table756 = Table756 {
    lg_ds: ms(Lin::new(-6.28, -0.204), Lin::c(0.39)),
    lg_asd: ms(Lin::new(1.5, -0.1144), Lin::c(0.28)),
    lg_asa: ms(Lin::new(2.08, -0.27), Lin::c(0.11)),
    lg_zsa: ms(Lin::new(1.512, -0.3236), Lin::c(0.16)),
    k_db: None,
    corr: CrossCorr {
        asd_ds: 0.4,
        asa_ds: 0.6,
        asa_sf: 0.0,
        asd_sf: -0.6,
        ds_sf: -0.4,
        asd_asa: 0.4,
        asd_k: 0.0,
        asa_k: 0.0,
        ds_k: 0.0,
        sf_k: 0.0,
        zsd_sf: 0.0,
        zsa_sf: -0.4,
        zsd_k: 0.0,
        zsa_k: 0.0,
        zsd_ds: -0.5,
        zsa_ds: 0.0,
        zsd_asd: 0.5,
        zsa_asd: -0.1,
        zsd_asa: 0.0,
        zsa_asa: 0.0,
        zsd_zsa: 0.0,
    },
    r_tau: 2.3,
    xpr_mu_db: 7.0,
    xpr_sigma_db: 3.0,
    num_clusters: 20,
    rays_per_cluster: 20,
    c_ds: Some(ClusterDelaySpread {
        ns: Lin::new(6.5622, -3.4084),
        floor_ns: 0.25,
    }),
    c_asd_deg: 2.0,
    c_asa_deg: 15.0,
    c_zsa_deg: 7.0,
    zeta_db: 3.0,
};

/// TR 38.901 V17.0.0 Table 7.5-6 Part-1, UMi-Street Canyon LOS (x = log10(1 + fc), fc ≥ 2 GHz per
/// note 7). Cross-checked: Sionna `UMi_LoS.json`.
pub const T756_UMI_LOS: Table756 = Table756 {
    lg_ds: ms(Lin::new(-7.14, -0.24), Lin::c(0.38)),
    lg_asd: ms(Lin::new(1.21, -0.05), Lin::c(0.41)),
    lg_asa: ms(Lin::new(1.73, -0.08), Lin::new(0.28, 0.014)),
    lg_zsa: ms(Lin::new(0.73, -0.1), Lin::new(0.34, -0.04)),
    k_db: Some((9.0, 5.0)),
    corr: CrossCorr {
        asd_ds: 0.5,
        asa_ds: 0.8,
        asa_sf: -0.4,
        asd_sf: -0.5,
        ds_sf: -0.4,
        asd_asa: 0.4,
        asd_k: -0.2,
        asa_k: -0.3,
        ds_k: -0.7,
        sf_k: 0.5,
        zsd_sf: 0.0,
        zsa_sf: 0.0,
        zsd_k: 0.0,
        zsa_k: 0.0,
        zsd_ds: 0.0,
        zsa_ds: 0.2,
        zsd_asd: 0.5,
        zsa_asd: 0.3,
        zsd_asa: 0.0,
        zsa_asa: 0.0,
        zsd_zsa: 0.0,
    },
    r_tau: 3.0,
    xpr_mu_db: 9.0,
    xpr_sigma_db: 3.0,
    num_clusters: 12,
    rays_per_cluster: 20,
    c_ds: Some(ClusterDelaySpread {
        ns: Lin::c(5.0),
        floor_ns: 0.0,
    }),
    c_asd_deg: 3.0,
    c_asa_deg: 17.0,
    c_zsa_deg: 7.0,
    zeta_db: 3.0,
};

/// TR 38.901 V17.0.0 Table 7.5-6 Part-1, UMi-Street Canyon NLOS (x = log10(1 + fc), fc ≥ 2 GHz).
/// Cross-checked: Sionna `v16_1/UMi_NLoS.json`.
pub const T756_UMI_NLOS: Table756 = Table756 {
    lg_ds: ms(Lin::new(-6.83, -0.24), Lin::new(0.28, 0.16)),
    lg_asd: ms(Lin::new(1.53, -0.23), Lin::new(0.33, 0.11)),
    lg_asa: ms(Lin::new(1.81, -0.08), Lin::new(0.3, 0.05)),
    lg_zsa: ms(Lin::new(0.92, -0.04), Lin::new(0.41, -0.07)),
    k_db: None,
    corr: CrossCorr {
        asd_ds: 0.0,
        asa_ds: 0.4,
        asa_sf: -0.4,
        asd_sf: 0.0,
        ds_sf: -0.7,
        asd_asa: 0.0,
        asd_k: 0.0,
        asa_k: 0.0,
        ds_k: 0.0,
        sf_k: 0.0,
        zsd_sf: 0.0,
        zsa_sf: 0.0,
        zsd_k: 0.0,
        zsa_k: 0.0,
        zsd_ds: -0.5,
        zsa_ds: 0.0,
        zsd_asd: 0.5,
        zsa_asd: 0.5,
        zsd_asa: 0.0,
        zsa_asa: 0.2,
        zsd_zsa: 0.0,
    },
    r_tau: 2.1,
    xpr_mu_db: 8.0,
    xpr_sigma_db: 3.0,
    num_clusters: 19,
    rays_per_cluster: 20,
    c_ds: Some(ClusterDelaySpread {
        ns: Lin::c(11.0),
        floor_ns: 0.0,
    }),
    c_asd_deg: 10.0,
    c_asa_deg: 22.0,
    c_zsa_deg: 7.0,
    zeta_db: 3.0,
};

/// TR 38.901 V17.0.0 Table 7.5-6 Part-1, RMa LOS (no frequency dependence).
/// Cross-checked: Sionna `RMa_LoS.json`, `3gpp-tr-library` V19.4.0 (unchanged).
pub const T756_RMA_LOS: Table756 = Table756 {
    lg_ds: ms(Lin::c(-7.49), Lin::c(0.55)),
    lg_asd: ms(Lin::c(0.90), Lin::c(0.38)),
    lg_asa: ms(Lin::c(1.52), Lin::c(0.24)),
    lg_zsa: ms(Lin::c(0.47), Lin::c(0.40)),
    k_db: Some((7.0, 4.0)),
    corr: CrossCorr {
        asd_ds: 0.0,
        asa_ds: 0.0,
        asa_sf: 0.0,
        asd_sf: 0.0,
        ds_sf: -0.5,
        asd_asa: 0.0,
        asd_k: 0.0,
        asa_k: 0.0,
        ds_k: 0.0,
        sf_k: 0.0,
        zsd_sf: 0.01,
        zsa_sf: -0.17,
        zsd_k: 0.0,
        zsa_k: -0.02,
        zsd_ds: -0.05,
        zsa_ds: 0.27,
        zsd_asd: 0.73,
        zsa_asd: -0.14,
        zsd_asa: -0.20,
        zsa_asa: 0.24,
        zsd_zsa: -0.07,
    },
    r_tau: 3.8,
    xpr_mu_db: 12.0,
    xpr_sigma_db: 4.0,
    num_clusters: 11,
    rays_per_cluster: 20,
    c_ds: None,
    c_asd_deg: 2.0,
    c_asa_deg: 3.0,
    c_zsa_deg: 3.0,
    zeta_db: 3.0,
};

/// TR 38.901 V17.0.0 Table 7.5-6 Part-1, RMa NLOS (no frequency dependence).
/// Cross-checked: Sionna `RMa_NLoS.json`, `3gpp-tr-library` V19.4.0 (unchanged).
pub const T756_RMA_NLOS: Table756 = Table756 {
    lg_ds: ms(Lin::c(-7.43), Lin::c(0.48)),
    lg_asd: ms(Lin::c(0.95), Lin::c(0.45)),
    lg_asa: ms(Lin::c(1.52), Lin::c(0.13)),
    lg_zsa: ms(Lin::c(0.58), Lin::c(0.37)),
    k_db: None,
    corr: CrossCorr {
        asd_ds: -0.4,
        asa_ds: 0.0,
        asa_sf: 0.0,
        asd_sf: 0.6,
        ds_sf: -0.5,
        asd_asa: 0.0,
        asd_k: 0.0,
        asa_k: 0.0,
        ds_k: 0.0,
        sf_k: 0.0,
        zsd_sf: -0.04,
        zsa_sf: -0.25,
        zsd_k: 0.0,
        zsa_k: 0.0,
        zsd_ds: -0.10,
        zsa_ds: -0.40,
        zsd_asd: 0.42,
        zsa_asd: -0.27,
        zsd_asa: -0.18,
        zsa_asa: 0.26,
        zsd_zsa: -0.27,
    },
    r_tau: 1.7,
    xpr_mu_db: 7.0,
    xpr_sigma_db: 3.0,
    num_clusters: 10,
    rays_per_cluster: 20,
    c_ds: None,
    c_asd_deg: 2.0,
    c_asa_deg: 3.0,
    c_zsa_deg: 3.0,
    zeta_db: 3.0,
};

// ------------------------------------------------------------------------------------------------
// ZSD and ZOD offset (TR 38.901 V17.0.0 Tables 7.5-7, 7.5-8, 7.5-9)
// ------------------------------------------------------------------------------------------------

/// Reference UT height 1.5 m of the "(h_UT − 1.5)" terms of TR 38.901 V17.0.0 Tables 7.4.1-1,
/// 7.5-7 and 7.5-9.
pub const H_UT_REF_M: f64 = 1.5;

/// The height variable of a ZSD row.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ZsdHeightTerm {
    /// h_UT − 1.5 (UMa, RMa).
    UtMinus1_5,
    /// |h_UT − h_BS| (UMi LOS).
    AbsUtMinusBs,
    /// max(h_UT − h_BS, 0) (UMi NLOS).
    PositiveUtMinusBs,
}

/// μ_lgZSD = max(floor, per_km·d2D/1000 + height_coeff·term + offset), σ_lgZSD = sigma.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ZsdRow {
    pub floor: f64,
    pub per_km: f64,
    pub height_coeff: f64,
    pub height_term: ZsdHeightTerm,
    pub offset: f64,
    pub sigma: f64,
}

/// TR 38.901 V17.0.0 Table 7.5-7, UMa LOS: μ = max[−0.5, −2.1 d2D/1000 − 0.01 (h_UT − 1.5) + 0.75], σ = 0.40.
pub const ZSD_UMA_LOS: ZsdRow = ZsdRow {
    floor: -0.5,
    per_km: -2.1,
    height_coeff: -0.01,
    height_term: ZsdHeightTerm::UtMinus1_5,
    offset: 0.75,
    sigma: 0.40,
};
/// TR 38.901 V17.0.0 Table 7.5-7, UMa NLOS: μ = max[−0.5, −2.1 d2D/1000 − 0.01 (h_UT − 1.5) + 0.9], σ = 0.49.
pub const ZSD_UMA_NLOS: ZsdRow = ZsdRow {
    floor: -0.5,
    per_km: -2.1,
    height_coeff: -0.01,
    height_term: ZsdHeightTerm::UtMinus1_5,
    offset: 0.9,
    sigma: 0.49,
};
/// TR 38.901 V17.0.0 Table 7.5-8, UMi LOS: μ = max[−0.21, −14.8 d2D/1000 + 0.01 |h_UT − h_BS| + 0.83], σ = 0.35.
pub const ZSD_UMI_LOS: ZsdRow = ZsdRow {
    floor: -0.21,
    per_km: -14.8,
    height_coeff: 0.01,
    height_term: ZsdHeightTerm::AbsUtMinusBs,
    offset: 0.83,
    sigma: 0.35,
};
/// TR 38.901 V17.0.0 Table 7.5-8, UMi NLOS: μ = max[−0.5, −3.1 d2D/1000 + 0.01 max(h_UT − h_BS, 0) + 0.2], σ = 0.35.
pub const ZSD_UMI_NLOS: ZsdRow = ZsdRow {
    floor: -0.5,
    per_km: -3.1,
    height_coeff: 0.01,
    height_term: ZsdHeightTerm::PositiveUtMinusBs,
    offset: 0.2,
    sigma: 0.35,
};
/// TR 38.901 V17.0.0 Table 7.5-9, RMa LOS: μ = max[−1, −0.17 d2D/1000 − 0.01 (h_UT − 1.5) + 0.22], σ = 0.34.
pub const ZSD_RMA_LOS: ZsdRow = ZsdRow {
    floor: -1.0,
    per_km: -0.17,
    height_coeff: -0.01,
    height_term: ZsdHeightTerm::UtMinus1_5,
    offset: 0.22,
    sigma: 0.34,
};
/// TR 38.901 V17.0.0 Table 7.5-9, RMa NLOS: μ = max[−1, −0.19 d2D/1000 − 0.01 (h_UT − 1.5) + 0.28], σ = 0.30.
pub const ZSD_RMA_NLOS: ZsdRow = ZsdRow {
    floor: -1.0,
    per_km: -0.19,
    height_coeff: -0.01,
    height_term: ZsdHeightTerm::UtMinus1_5,
    offset: 0.28,
    sigma: 0.30,
};

/// TR 38.901 V17.0.0 Table 7.5-7, UMa NLOS ZOD offset (degrees):
/// μ_offset,ZOD = e(fc) − 10^{a(fc) log10(max(b(fc), d2D)) + c(fc) − 0.07 (h_UT − 1.5)},
/// a = 0.208 log10(fc) − 0.782, b = 25, c = −0.13 log10(fc) + 2.03, e = 7.66 log10(fc) − 5.96
/// (fc ≥ 6 GHz per Table 7.5-6 note 6). LOS: 0.
pub const ZOD_UMA_A: Lin = Lin::new(-0.782, 0.208);
/// See [`ZOD_UMA_A`].
pub const ZOD_UMA_B_M: f64 = 25.0;
/// See [`ZOD_UMA_A`].
pub const ZOD_UMA_C: Lin = Lin::new(2.03, -0.13);
/// See [`ZOD_UMA_A`].
pub const ZOD_UMA_E: Lin = Lin::new(-5.96, 7.66);
/// See [`ZOD_UMA_A`] (the −0.07 (h_UT − 1.5) term).
pub const ZOD_UMA_H_COEFF: f64 = -0.07;
/// TR 38.901 V17.0.0 Table 7.5-8, UMi NLOS ZOD offset (degrees):
/// μ_offset,ZOD = −10^{−1.5 log10(max(10, d2D)) + 3.3}. LOS: 0.
pub const ZOD_UMI: (f64, f64, f64) = (-1.5, 10.0, 3.3);
/// TR 38.901 V17.0.0 Table 7.5-9, RMa NLOS ZOD offset:
/// μ_offset,ZOD = arctan((35 − 3.5)/d2D) − arctan((35 − 1.5)/d2D) (evaluated in degrees here).
/// LOS: 0.
pub const ZOD_RMA: (f64, f64) = (35.0 - 3.5, 35.0 - 1.5);

// ------------------------------------------------------------------------------------------------
// Aerial large-scale parameters (TR 36.777 V15.0.0 Tables B.1.2-1, B.1.2-2, clause B.1.3)
// ------------------------------------------------------------------------------------------------

/// One row of TR 36.777 Tables B.1.2-1/-2: μ = mu_log·log10(h_UT) + mu_offset,
/// σ = sigma_scale·exp(sigma_per_m·h_UT). DS in log10(s), angles in log10(deg), K in dB.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AerialFit {
    pub mu_log: f64,
    pub mu_offset: f64,
    pub sigma_scale: f64,
    pub sigma_per_m: f64,
}

impl AerialFit {
    pub fn mu(&self, h_ut_m: f64) -> f64 {
        self.mu_log * h_ut_m.log10() + self.mu_offset
    }
    pub fn sigma(&self, h_ut_m: f64) -> f64 {
        self.sigma_scale * (self.sigma_per_m * h_ut_m).exp()
    }
}

const fn af(mu_log: f64, mu_offset: f64, sigma_scale: f64, sigma_per_m: f64) -> AerialFit {
    AerialFit {
        mu_log,
        mu_offset,
        sigma_scale,
        sigma_per_m,
    }
}

/// The modified LSPs of one column of TR 36.777 Alternative 2.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AerialLspTable {
    pub lg_ds: AerialFit,
    pub lg_asa: AerialFit,
    pub lg_asd: AerialFit,
    pub lg_zsa: AerialFit,
    pub lg_zsd: AerialFit,
    /// K-factor (LOS only), dB.
    pub k_db: Option<AerialFit>,
}

/// TR 36.777 V15.0.0 Table B.1.2-1, RMa-AV LOS (10 m < h_UT ≤ 300 m). **Single source** (the
/// `3gpp-tr-library` PDF transcription); no independent copy was found.
pub const ALT2_RMA_AV_LOS: AerialLspTable = AerialLspTable {
    lg_ds: af(0.0549, -8.0945, 1.1879, -0.0086),
    lg_asa: af(-2.214, -1.1645, 2.5622, -0.00251),
    lg_asd: af(-1.431, -0.89, 2.2056, 0.0008),
    lg_zsa: af(-0.2409, -0.1569, 0.7579, -0.0069),
    lg_zsd: af(0.8105, -0.9774, 0.7106, -0.0068),
    k_db: Some(af(22.55, -4.72, 6.988, 0.01659)),
};
/// TR 36.777 V15.0.0 Table B.1.2-1, RMa-AV NLOS (10 m < h_UT ≤ 300 m). **Single source**.
pub const ALT2_RMA_AV_NLOS: AerialLspTable = AerialLspTable {
    lg_ds: af(-1.3465, -7.0805, 1.5546, 0.0043),
    lg_asa: af(-1.602, 1.439, 1.5316, -0.0056),
    lg_asd: af(-1.4633, 0.5212, 1.357, 0.0018),
    lg_zsa: af(-1.097, 0.3287, 1.631, -0.0087),
    lg_zsd: af(-0.869, -1.2355, 1.5851, -0.0079),
    k_db: None,
};
/// TR 36.777 V15.0.0 Table B.1.2-2, UMa-AV LOS (22.5 m < h_UT ≤ 300 m). Two sources agree
/// (`3gpp-tr-library` transcription; an open MATLAB simulator's "AV alternative 2").
pub const ALT2_UMA_AV_LOS: AerialLspTable = AerialLspTable {
    lg_ds: af(-0.31, -6.845, 0.7294, 0.0014),
    lg_asa: af(-2.4985, -1.602, 1.0389, 0.0085),
    lg_asd: af(-0.0135, 1.345, 1.0188, -0.0001),
    lg_zsa: af(-0.2895, 0.225, 0.9576, -0.0018),
    lg_zsd: af(-0.2975, -0.5798, 1.0757, 0.0059),
    k_db: Some(af(4.217, 5.787, 8.158, 0.0046)),
};
/// TR 36.777 V15.0.0 Table B.1.2-2, UMa-AV NLOS (22.5 m < h_UT ≤ 300 m). Two sources agree.
pub const ALT2_UMA_AV_NLOS: AerialLspTable = AerialLspTable {
    lg_ds: af(0.0965, -7.503, 0.9745, -0.0045),
    lg_asa: af(-2.266, -2.666, 1.022, 0.009944),
    lg_asd: af(1.17, -0.665, 1.2387, -0.0046),
    lg_zsa: af(-0.0005, -0.4695, 1.6237, -0.0076),
    lg_zsd: af(0.925, -2.725, 1.6421, -0.0092),
    k_db: None,
};

/// TR 36.777 V15.0.0 clause B.1.3 (Alternative 3): K = 15 dB for aerial UEs of all three scenarios,
/// every other parameter from TR 38.901 §7.5. The clause gives no spread: σ_K = 0.
pub const ALT3_K_DB: f64 = 15.0;

// ------------------------------------------------------------------------------------------------
// Small-scale parameters (TR 38.901 V17.0.0 §7.5 steps 5–11)
// ------------------------------------------------------------------------------------------------

/// Caps on the random RMS spreads, degrees (TR 38.901 V17.0.0 §7.5 step 4: ASA, ASD ≤ 104°,
/// ZSA, ZSD ≤ 52°).
pub const MAX_AZIMUTH_SPREAD_DEG: f64 = 104.0;
/// See [`MAX_AZIMUTH_SPREAD_DEG`].
pub const MAX_ZENITH_SPREAD_DEG: f64 = 52.0;

/// TR 38.901 V17.0.0 eq. 7.5-3: C_τ = 0.7705 − 0.0433 K + 0.0002 K² + 0.000017 K³ (K in dB).
pub const C_TAU_POLY: [f64; 4] = [0.7705, -0.0433, 0.0002, 0.000017];
/// TR 38.901 V17.0.0 eq. 7.5-10: C_φ^LOS = C_φ^NLOS (1.1035 − 0.028 K − 0.002 K² + 0.0001 K³).
pub const C_PHI_LOS_POLY: [f64; 4] = [1.1035, -0.028, -0.002, 0.0001];
/// TR 38.901 V17.0.0 eq. 7.5-15: C_θ^LOS = C_θ^NLOS (1.3086 + 0.0339 K − 0.0077 K² + 0.0002 K³).
pub const C_THETA_LOS_POLY: [f64; 4] = [1.3086, 0.0339, -0.0077, 0.0002];
/// **Implementation choice:** the K (dB) fed to the three heuristic polynomials above is clamped
/// to this range. TR 38.901 states no range; outside it the cubics turn back up (C_τ, C_φ beyond
/// ≈ 25 dB) or cross zero (C_θ at ≈ −10 dB, C_φ at ≈ −21 dB), and the aerial K-factor of
/// TR 36.777 has standard deviations of 8–1000 dB. The K used for powers (eq. 7.5-7/8/30) is never
/// clamped.
pub const K_POLY_RANGE_DB: (f64, f64) = (0.0, 25.0);

/// Clusters weaker than the strongest by more than this are removed, dB (TR 38.901 V17.0.0 §7.5
/// step 6).
pub const CLUSTER_DROP_DB: f64 = 25.0;

/// TR 38.901 V17.0.0 eq. 7.5-9 / 7.5-11: φ' = 2 (AS/1.4) √(−ln(P_n/max P))/C_φ and
/// Y_n ~ N(0, (AS/7)²): the 1.4 and 7.
pub const AZIMUTH_AS_DIVISOR: f64 = 1.4;
/// See [`AZIMUTH_AS_DIVISOR`] (also the 7 of Y_n ~ N(0, (ZS/7)²) in eq. 7.5-16/7.5-19).
pub const ANGLE_JITTER_DIVISOR: f64 = 7.0;
/// TR 38.901 V17.0.0 eq. 7.5-20: intra-cluster ZOD spread (3/8)·10^{μ_lgZSD}.
pub const ZOD_RAY_SPREAD_FACTOR: f64 = 3.0 / 8.0;

/// TR 38.901 V17.0.0 Table 7.5-2: C_φ^NLOS by number of clusters N (before cluster removal).
pub const C_PHI_NLOS: [(usize, f64); 14] = [
    (4, 0.779),
    (5, 0.860),
    (6, 0.921),
    (7, 0.973),
    (8, 1.018),
    (10, 1.090),
    (11, 1.123),
    (12, 1.146),
    (14, 1.190),
    (15, 1.211),
    (16, 1.226),
    (19, 1.273),
    (20, 1.289),
    (25, 1.358),
];

/// TR 38.901 V17.0.0 Table 7.5-4: C_θ^NLOS by number of clusters N (before cluster removal).
pub const C_THETA_NLOS: [(usize, f64); 12] = [
    (6, 0.788),
    (7, 0.847),
    (8, 0.889),
    (10, 0.957),
    (11, 1.031),
    (12, 1.104),
    (14, 1.1072),
    (15, 1.1088),
    (16, 1.1276),
    (19, 1.184),
    (20, 1.178),
    (25, 1.282),
];

/// TR 38.901 V17.0.0 Table 7.5-3: ray offset angles α_m within a cluster for rays m = 1…20
/// (given for 1 rms angle spread): ±0.0447, ±0.1413, ±0.2492, ±0.3715, ±0.5129, ±0.6797,
/// ±0.8844, ±1.1481, ±1.5195, ±2.1551 for rays (1,2), (3,4), … (19,20).
pub const RAY_OFFSETS: [f64; 20] = [
    0.0447, -0.0447, 0.1413, -0.1413, 0.2492, -0.2492, 0.3715, -0.3715, 0.5129, -0.5129, 0.6797,
    -0.6797, 0.8844, -0.8844, 1.1481, -1.1481, 1.5195, -1.5195, 2.1551, -2.1551,
];

/// TR 38.901 V17.0.0 Table 7.5-5: sub-cluster i of the two strongest clusters, its rays (1-based
/// ray numbers m), and its delay offset in units of c_DS. The power fraction is |R_i|/M
/// (10/20, 6/20, 4/20), which follows from every ray carrying P_n/M.
pub const SUB_CLUSTERS: [(&[usize], f64); 3] = [
    (&[1, 2, 3, 4, 5, 6, 7, 8, 19, 20], 0.0),
    (&[9, 10, 11, 12, 17, 18], 1.28),
    (&[13, 14, 15, 16], 2.56),
];

/// Look up a cluster-count keyed table (7.5-2 or 7.5-4).
pub fn lookup_by_clusters(table: &[(usize, f64)], n: usize) -> Option<f64> {
    table.iter().find(|(k, _)| *k == n).map(|(_, v)| *v)
}
