//! LOS probability, pathloss and shadow-fading spread (steps 2–3 of TR 38.901 §7.5): TR 38.901
//! Tables 7.4.1-1 / 7.4.2-1 for terrestrial heights, TR 36.777 Tables B-1…B-3 for aerial heights.

use super::tables as t;
use super::{AerialFastFading, Scenario};
use crate::LinkError;

fn invalid(msg: String) -> LinkError {
    LinkError::InvalidParameter(msg)
}

/// Whether the UT height uses the aerial tables of TR 36.777 (Table B-4) rather than TR 38.901.
pub fn is_aerial(s: Scenario, h_ut_m: f64) -> bool {
    match s {
        Scenario::UmaAv | Scenario::UmiAv => h_ut_m > t::UMA_UMI_AERIAL_ABOVE_M,
        Scenario::RmaAv => h_ut_m > t::RMA_AERIAL_ABOVE_M,
    }
}

fn check_finite(name: &str, v: f64) -> Result<(), LinkError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(invalid(format!("{name} must be finite, got {v}")))
    }
}

pub(crate) fn check_height(s: Scenario, h_ut_m: f64) -> Result<(), LinkError> {
    check_finite("UT height", h_ut_m)?;
    if !(t::MIN_UT_HEIGHT_M..=t::MAX_UT_HEIGHT_M).contains(&h_ut_m) {
        return Err(invalid(format!(
            "{s:?}: UT height {h_ut_m} m outside {}..={} m (TR 36.777 Tables B-1..B-4)",
            t::MIN_UT_HEIGHT_M,
            t::MAX_UT_HEIGHT_M
        )));
    }
    Ok(())
}

/// Validates a link for the given scenario. `los = None` checks the bounds that hold for both
/// propagation conditions (so that a randomly drawn condition can never fail).
pub(crate) fn check_link(
    s: Scenario,
    los: Option<bool>,
    d2d_m: f64,
    d3d_m: f64,
    h_bs_m: f64,
    h_ut_m: f64,
    carrier_hz: f64,
) -> Result<(), LinkError> {
    check_finite("2D distance", d2d_m)?;
    check_finite("3D distance", d3d_m)?;
    check_finite("BS height", h_bs_m)?;
    check_finite("carrier frequency", carrier_hz)?;
    check_height(s, h_ut_m)?;
    let (bs_lo, bs_hi) = t::BS_HEIGHT_RANGE_M;
    if !(bs_lo..=bs_hi).contains(&h_bs_m) {
        return Err(invalid(format!(
            "BS height {h_bs_m} m outside {bs_lo}..={bs_hi} m (TR 38.901 Table 7.4.1-1)"
        )));
    }
    if d2d_m < 0.0 {
        return Err(invalid(format!("2D distance {d2d_m} m is negative")));
    }
    if d3d_m < t::MIN_D3D_M || d3d_m + 1e-9 < d2d_m {
        return Err(invalid(format!(
            "3D distance {d3d_m} m must be >= {} m and >= the 2D distance {d2d_m} m",
            t::MIN_D3D_M
        )));
    }
    let aerial = is_aerial(s, h_ut_m);
    let (f_lo, f_hi) = if aerial {
        t::CARRIER_RANGE_AERIAL_HZ
    } else if s == Scenario::RmaAv {
        t::CARRIER_RANGE_RMA_HZ
    } else {
        t::CARRIER_RANGE_UMA_UMI_HZ
    };
    if !(f_lo..=f_hi).contains(&carrier_hz) {
        return Err(invalid(format!(
            "{s:?} (h_UT = {h_ut_m} m): carrier {carrier_hz} Hz outside {f_lo}..={f_hi} Hz"
        )));
    }
    let d2d_max = if aerial {
        match s {
            Scenario::UmaAv | Scenario::UmiAv => t::MAX_D2D_UMA_UMI_AV_M,
            Scenario::RmaAv => t::MAX_D2D_RMA_AV_M,
        }
    } else if s == Scenario::RmaAv && los == Some(true) {
        // TR 38.901 Table 7.4.1-1: RMa LOS up to 10 km, NLOS up to 5 km.
        t::MAX_D2D_RMA_AV_M
    } else {
        t::MAX_D2D_TERRESTRIAL_M
    };
    let d2d_min = if aerial {
        0.0
    } else {
        t::MIN_D2D_TERRESTRIAL_M
    };
    if !(d2d_min..=d2d_max).contains(&d2d_m) {
        return Err(invalid(format!(
            "{s:?} (h_UT = {h_ut_m} m): 2D distance {d2d_m} m outside {d2d_min}..={d2d_max} m"
        )));
    }
    if los == Some(false) && aerial {
        let nlos_max = match s {
            Scenario::UmaAv => t::UMA_AV_NLOS_MAX_H_M,
            Scenario::RmaAv => t::RMA_AV_NLOS_MAX_H_M,
            Scenario::UmiAv => t::MAX_UT_HEIGHT_M,
        };
        if h_ut_m > nlos_max {
            return Err(invalid(format!(
                "{s:?}: NLOS is specified only up to h_UT = {nlos_max} m (TR 36.777 Tables B-2/B-3; \
                 the LOS probability is 1 above), got {h_ut_m} m"
            )));
        }
    }
    Ok(())
}

/// LOS probability for an outdoor UT (TR 38.901 V17.0.0 Table 7.4.2-1 at terrestrial heights,
/// TR 36.777 V15.0.0 Table B-1 at aerial heights).
pub fn los_probability(s: Scenario, d2d_m: f64, h_ut_m: f64) -> Result<f64, LinkError> {
    check_finite("2D distance", d2d_m)?;
    if d2d_m < 0.0 {
        return Err(invalid(format!("2D distance {d2d_m} m is negative")));
    }
    check_height(s, h_ut_m)?;
    let d = d2d_m;
    let p = if is_aerial(s, h_ut_m) {
        let fit = match s {
            Scenario::UmaAv => &t::LOS_UMA_AV,
            Scenario::UmiAv => &t::LOS_UMI_AV,
            Scenario::RmaAv => &t::LOS_RMA_AV,
        };
        aerial_los(fit, d, h_ut_m)
    } else {
        match s {
            Scenario::RmaAv => {
                if d <= t::LOS_RMA_D0_M {
                    1.0
                } else {
                    (-(d - t::LOS_RMA_D0_M) / t::LOS_RMA_SCALE_M).exp()
                }
            }
            Scenario::UmiAv => {
                if d <= t::LOS_UMI_D1_M {
                    1.0
                } else {
                    let r = t::LOS_UMI_D1_M / d;
                    r + (-d / t::LOS_UMI_D2_M).exp() * (1.0 - r)
                }
            }
            Scenario::UmaAv => {
                if d <= t::LOS_UMA_D1_M {
                    1.0
                } else {
                    let r = t::LOS_UMA_D1_M / d;
                    let base = r + (-d / t::LOS_UMA_D2_M).exp() * (1.0 - r);
                    let c = if h_ut_m <= t::LOS_UMA_C_H0_M {
                        0.0
                    } else {
                        ((h_ut_m - t::LOS_UMA_C_H0_M) / t::LOS_UMA_C_HSCALE_M)
                            .powf(t::LOS_UMA_C_EXP)
                    };
                    let g = t::LOS_UMA_G_GAIN
                        * (d / t::LOS_UMA_G_DREF_M).powi(3)
                        * (-d / t::LOS_UMA_G_DDECAY_M).exp();
                    base * (1.0 + c * g)
                }
            }
        }
    };
    Ok(p.clamp(0.0, 1.0))
}

fn aerial_los(fit: &t::AerialLosFit, d: f64, h: f64) -> f64 {
    if h > fit.always_los_above_m {
        return 1.0;
    }
    let lg = h.log10();
    let p1 = (fit.p1_log * lg + fit.p1_offset).max(fit.p1_floor);
    let d1 = (fit.d1_log * lg + fit.d1_offset).max(fit.d1_floor);
    if d <= d1 {
        1.0
    } else {
        d1 / d + (-d / p1).exp() * (1.0 - d1 / d)
    }
}

/// 20 log10(40π d fc/3), d in m, fc in GHz (free space).
fn free_space_db(d3d_m: f64, fc_ghz: f64) -> f64 {
    t::FREE_SPACE_COEFF * (t::FREE_SPACE_K * d3d_m * fc_ghz).log10()
}

fn rma_breakpoint_m(h_bs: f64, h_ut: f64, carrier_hz: f64) -> f64 {
    t::BP_FACTOR_RMA * h_bs * h_ut * carrier_hz / t::C_BREAKPOINT_M_S
}

fn rma_pl1(d: f64, fc_ghz: f64) -> f64 {
    let p = &t::PL_RMA_LOS;
    let h = t::RMA_BUILDING_HEIGHT_M;
    let hp = h.powf(p.h_exp);
    free_space_db(d, fc_ghz) + (p.a1 * hp).min(p.a1_max) * d.log10() - (p.a2 * hp).min(p.a2_max)
        + p.a3 * h.log10() * d
}

fn rma_los_db(d2d: f64, d3d: f64, h_bs: f64, h_ut: f64, carrier_hz: f64) -> f64 {
    let fc = carrier_hz / 1e9;
    let d_bp = rma_breakpoint_m(h_bs, h_ut, carrier_hz);
    if d2d <= d_bp {
        rma_pl1(d3d, fc)
    } else {
        rma_pl1(d_bp, fc) + t::PL_RMA_LOS.slope2 * (d3d / d_bp).log10()
    }
}

fn dual_slope_los_db(
    p: &t::DualSlopeLos,
    d2d: f64,
    d3d: f64,
    h_bs: f64,
    h_ut: f64,
    carrier_hz: f64,
) -> f64 {
    let fc = carrier_hz / 1e9;
    let d_bp =
        t::BP_FACTOR_UMA_UMI * (h_bs - t::ENV_HEIGHT_M) * (h_ut - t::ENV_HEIGHT_M) * carrier_hz
            / t::C_BREAKPOINT_M_S;
    if d2d <= d_bp {
        p.a + p.b1 * d3d.log10() + p.c * fc.log10()
    } else {
        p.a + p.b2 * d3d.log10() + p.c * fc.log10()
            - p.bp * (d_bp * d_bp + (h_bs - h_ut) * (h_bs - h_ut)).log10()
    }
}

fn single_slope_nlos_db(p: &t::SingleSlopeNlos, d3d: f64, h_ut: f64, fc_ghz: f64) -> f64 {
    p.a + p.b * d3d.log10() + p.c * fc_ghz.log10() - p.e * (h_ut - p.h_ref)
}

/// Mean pathloss in dB, without shadow fading (TR 38.901 V17.0.0 Table 7.4.1-1 at terrestrial
/// heights, TR 36.777 V15.0.0 Table B-2 at aerial heights). Distances in m, carrier in Hz.
///
/// For UMa at 13 m < h_UT ≤ 22.5 m the effective environment height is fixed at h_E = 1 m (see
/// [`t::ENV_HEIGHT_M`]).
pub fn pathloss_db(
    s: Scenario,
    los: bool,
    d2d_m: f64,
    d3d_m: f64,
    h_bs_m: f64,
    h_ut_m: f64,
    carrier_hz: f64,
) -> Result<f64, LinkError> {
    check_link(s, Some(los), d2d_m, d3d_m, h_bs_m, h_ut_m, carrier_hz)?;
    Ok(pathloss_unchecked(
        s, los, d2d_m, d3d_m, h_bs_m, h_ut_m, carrier_hz,
    ))
}

pub(crate) fn pathloss_unchecked(
    s: Scenario,
    los: bool,
    d2d: f64,
    d3d: f64,
    h_bs: f64,
    h_ut: f64,
    carrier_hz: f64,
) -> f64 {
    let fc = carrier_hz / 1e9;
    let lg_d = d3d.log10();
    let lg_h = h_ut.log10();
    if is_aerial(s, h_ut) {
        match s {
            Scenario::RmaAv => {
                let (a, b, floor) = t::PL_RMA_AV_LOS;
                let pl_los = (a + b * lg_h).max(floor) * lg_d + free_space_db(1.0, fc);
                if los {
                    pl_los
                } else {
                    let (a, b, c) = t::PL_RMA_AV_NLOS;
                    pl_los.max(a + (b + c * lg_h) * lg_d + free_space_db(1.0, fc))
                }
            }
            Scenario::UmaAv => {
                if los {
                    let (a, b, c) = t::PL_UMA_AV_LOS;
                    a + b * lg_d + c * fc.log10()
                } else {
                    let (a, b, c) = t::PL_UMA_AV_NLOS;
                    a + (b + c * lg_h) * lg_d + free_space_db(1.0, fc)
                }
            }
            Scenario::UmiAv => {
                let (a, b, c, f) = t::PL_UMI_AV_LOS;
                let pl_los = free_space_db(d3d, fc).max(a + (b + c * lg_h) * lg_d + f * fc.log10());
                if los {
                    pl_los
                } else {
                    let (a, b, c, f) = t::PL_UMI_AV_NLOS;
                    pl_los.max(a + (b + c * lg_h) * lg_d + f * fc.log10())
                }
            }
        }
    } else {
        match s {
            Scenario::RmaAv => {
                let pl_los = rma_los_db(d2d, d3d, h_bs, h_ut, carrier_hz);
                if los {
                    pl_los
                } else {
                    let p = &t::PL_RMA_NLOS;
                    let (w, h) = (t::RMA_STREET_WIDTH_M, t::RMA_BUILDING_HEIGHT_M);
                    let nlos = p.k0 - p.kw * w.log10() + p.kh * h.log10()
                        - (p.kbs0 - p.kbs_h * (h / h_bs).powi(2)) * h_bs.log10()
                        + (p.kd0 - p.kd_bs * h_bs.log10()) * (lg_d - p.kd_ref)
                        + p.kf * fc.log10()
                        - (p.kut * (p.kut_scale * h_ut).log10().powi(2) - p.kut0);
                    pl_los.max(nlos)
                }
            }
            Scenario::UmaAv => {
                let pl_los = dual_slope_los_db(&t::PL_UMA_LOS, d2d, d3d, h_bs, h_ut, carrier_hz);
                if los {
                    pl_los
                } else {
                    pl_los.max(single_slope_nlos_db(&t::PL_UMA_NLOS, d3d, h_ut, fc))
                }
            }
            Scenario::UmiAv => {
                let pl_los = dual_slope_los_db(&t::PL_UMI_LOS, d2d, d3d, h_bs, h_ut, carrier_hz);
                if los {
                    pl_los
                } else {
                    pl_los.max(single_slope_nlos_db(&t::PL_UMI_NLOS, d3d, h_ut, fc))
                }
            }
        }
    }
}

/// Shadow-fading standard deviation in dB (TR 38.901 V17.0.0 Table 7.4.1-1 at terrestrial
/// heights, TR 36.777 V15.0.0 Table B-3 at aerial heights). The 2D distance, BS height and carrier
/// matter only for terrestrial RMa LOS (4 dB before, 6 dB after the breakpoint).
pub fn shadow_fading_std_db(
    s: Scenario,
    los: bool,
    d2d_m: f64,
    h_bs_m: f64,
    h_ut_m: f64,
    carrier_hz: f64,
) -> Result<f64, LinkError> {
    let d3d = (d2d_m * d2d_m + (h_ut_m - h_bs_m).powi(2))
        .sqrt()
        .max(t::MIN_D3D_M);
    check_link(s, Some(los), d2d_m, d3d, h_bs_m, h_ut_m, carrier_hz)?;
    Ok(shadow_fading_unchecked(LinkInputs {
        s,
        los,
        d2d: d2d_m,
        h_bs: h_bs_m,
        h_ut: h_ut_m,
        carrier_hz,
    }))
}

/// What the large-scale tables read of one link (validated): scenario, condition, 2D distance
/// and BS / UT heights in metres, carrier in Hz.
#[derive(Clone, Copy, Debug)]
pub(crate) struct LinkInputs {
    pub s: Scenario,
    pub los: bool,
    pub d2d: f64,
    pub h_bs: f64,
    pub h_ut: f64,
    pub carrier_hz: f64,
}

pub(crate) fn shadow_fading_unchecked(link: LinkInputs) -> f64 {
    if is_aerial(link.s, link.h_ut) {
        match (link.s, link.los) {
            (Scenario::RmaAv, true) => t::SF_RMA_AV_LOS.0 * (t::SF_RMA_AV_LOS.1 * link.h_ut).exp(),
            (Scenario::RmaAv, false) => t::SF_RMA_AV_NLOS_DB,
            (Scenario::UmaAv, true) => t::SF_UMA_AV_LOS.0 * (t::SF_UMA_AV_LOS.1 * link.h_ut).exp(),
            (Scenario::UmaAv, false) => t::SF_UMA_AV_NLOS_DB,
            (Scenario::UmiAv, true) => {
                let (a, b, floor) = t::SF_UMI_AV_LOS;
                (a * (b * link.h_ut).exp()).max(floor)
            }
            (Scenario::UmiAv, false) => t::SF_UMI_AV_NLOS_DB,
        }
    } else {
        match (link.s, link.los) {
            (Scenario::RmaAv, true) => {
                if link.d2d <= rma_breakpoint_m(link.h_bs, link.h_ut, link.carrier_hz) {
                    t::SF_RMA_LOS_BEFORE_BP_DB
                } else {
                    t::SF_RMA_LOS_AFTER_BP_DB
                }
            }
            (Scenario::RmaAv, false) => t::SF_RMA_NLOS_DB,
            (Scenario::UmaAv, true) => t::SF_UMA_LOS_DB,
            (Scenario::UmaAv, false) => t::SF_UMA_NLOS_DB,
            (Scenario::UmiAv, true) => t::SF_UMI_LOS_DB,
            (Scenario::UmiAv, false) => t::SF_UMI_NLOS_DB,
        }
    }
}

/// Ricean K-factor mean and standard deviation in dB for a LOS link with the default aerial model
/// ([`AerialFastFading::ModifiedLsp`]); see [`k_factor_params_db_with`].
pub fn k_factor_params_db(s: Scenario, h_ut_m: f64) -> Result<(f64, f64), LinkError> {
    k_factor_params_db_with(s, h_ut_m, AerialFastFading::default())
}

/// Ricean K-factor mean and standard deviation in dB for a LOS link:
/// TR 38.901 V17.0.0 Table 7.5-6 at terrestrial heights; at aerial heights TR 36.777 V15.0.0
/// Table B.1.2-1/-2 (Alternative 2, UMa-AV and RMa-AV) or K = 15 dB, σ = 0 (Alternative 3, and
/// UMi-AV under either choice because the UMi-AV Alternative 2 parameters are not published in
/// TR 36.777).
pub fn k_factor_params_db_with(
    s: Scenario,
    h_ut_m: f64,
    model: AerialFastFading,
) -> Result<(f64, f64), LinkError> {
    check_height(s, h_ut_m)?;
    if is_aerial(s, h_ut_m) {
        let alt2 = match (s, model) {
            (Scenario::UmaAv, AerialFastFading::ModifiedLsp) => t::ALT2_UMA_AV_LOS.k_db,
            (Scenario::RmaAv, AerialFastFading::ModifiedLsp) => t::ALT2_RMA_AV_LOS.k_db,
            _ => None,
        };
        Ok(match alt2 {
            Some(fit) => (fit.mu(h_ut_m), fit.sigma(h_ut_m)),
            None => (t::ALT3_K_DB, 0.0),
        })
    } else {
        let table = match s {
            Scenario::UmaAv => &t::T756_UMA_LOS,
            Scenario::UmiAv => &t::T756_UMI_LOS,
            Scenario::RmaAv => &t::T756_RMA_LOS,
        };
        // Every LOS column of Table 7.5-6 carries a K-factor.
        Ok(table.k_db.unwrap_or((0.0, 0.0)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) {
        assert!((a - b).abs() <= tol, "{a} vs {b} (tol {tol})");
    }

    #[test]
    fn los_probability_closed_form() {
        // UMa-AV, h = 50 m: log10(50) = 1.698970; d1 = max(460·1.698970 − 700, 18) = 81.5262 m,
        // p1 = 4300·1.698970 − 3800 = 3505.571 m. At d2D = 500 m:
        // P = 81.5262/500 + exp(−500/3505.571)·(1 − 81.5262/500)
        //   = 0.163052 + 0.867075·0.836948 = 0.888749.
        close(
            los_probability(Scenario::UmaAv, 500.0, 50.0).unwrap(),
            0.888749,
            1e-5,
        );
        // Inside d1 the probability is 1; above 100 m always 1.
        assert_eq!(los_probability(Scenario::UmaAv, 80.0, 50.0).unwrap(), 1.0);
        assert_eq!(
            los_probability(Scenario::UmaAv, 3000.0, 120.0).unwrap(),
            1.0
        );
        // UMi-AV, h = 100 m: d1 = max(294.05·2 − 432.94, 18) = 155.16 m, p1 = 233.98·2 − 0.95 = 467.01 m.
        // At 1000 m: 0.15516 + exp(−1000/467.01)·(1 − 0.15516) = 0.15516 + 0.117504·0.84484 = 0.254432.
        close(
            los_probability(Scenario::UmiAv, 1000.0, 100.0).unwrap(),
            0.254432,
            1e-5,
        );
        // RMa-AV, h = 20 m: log10(20) = 1.301030; p1 = max(15021·1.30103 − 16053, 1000) = 3489.77 m,
        // d1 = max(1350.8·1.30103 − 1602, 18) = 155.431 m. At 2000 m:
        // 0.0777157 + exp(−2000/3489.77)·(1 − 0.0777157) = 0.0777157 + 0.563773·0.922284 = 0.597675.
        close(
            los_probability(Scenario::RmaAv, 2000.0, 20.0).unwrap(),
            0.597675,
            1e-5,
        );
        assert_eq!(los_probability(Scenario::RmaAv, 9000.0, 41.0).unwrap(), 1.0);
        // Terrestrial UMa, h = 1.5 m, d = 100 m: 0.18 + exp(−100/63)·0.82 = 0.18 + 0.204477·0.82 = 0.347671.
        close(
            los_probability(Scenario::UmaAv, 100.0, 1.5).unwrap(),
            0.347671,
            1e-5,
        );
        // Terrestrial UMa, h = 20 m, d = 100 m: C' = (0.7)^1.5 = 0.585662,
        // g = 1.25·1·exp(−2/3) = 0.641771; 0.347671·(1 + 0.585662·0.641771) = 0.478347.
        close(
            los_probability(Scenario::UmaAv, 100.0, 20.0).unwrap(),
            0.478347,
            1e-5,
        );
        // Terrestrial RMa, d = 510 m: exp(−0.5) = 0.606531.
        close(
            los_probability(Scenario::RmaAv, 510.0, 1.5).unwrap(),
            0.606531,
            1e-6,
        );
        assert!(los_probability(Scenario::UmaAv, 100.0, 301.0).is_err());
        assert!(los_probability(Scenario::UmaAv, f64::NAN, 50.0).is_err());
    }

    #[test]
    fn pathloss_closed_form() {
        // UMa-AV LOS, d3D = 1000 m, fc = 2 GHz: 28 + 22·3 + 20·0.301030 = 100.020600 dB.
        close(
            pathloss_db(Scenario::UmaAv, true, 995.0, 1000.0, 25.0, 100.0, 2e9).unwrap(),
            100.020600,
            1e-5,
        );
        // UMa-AV NLOS, h = 50 m, d3D = 1000 m, fc = 2 GHz:
        // −17.5 + (46 − 7·1.698970)·3 + 20·log10(40π·2/3) = −17.5 + 102.321630 + 38.462372 = 123.284002.
        close(
            pathloss_db(Scenario::UmaAv, false, 999.7, 1000.0, 25.0, 50.0, 2e9).unwrap(),
            123.284002,
            1e-4,
        );
        // RMa-AV LOS, h = 100 m, d3D = 2000 m, fc = 2 GHz: max(23.9 − 3.6, 20) = 20.3;
        // 20.3·3.301030 + 38.462372 = 105.473281.
        close(
            pathloss_db(Scenario::RmaAv, true, 1998.0, 2000.0, 35.0, 100.0, 2e9).unwrap(),
            105.473281,
            1e-4,
        );
        // UMi-AV LOS, h = 100 m, d3D = 500 m, fc = 3.5 GHz: 30.9 + 21.25·2.698970 + 20·0.544068
        // = 30.9 + 57.353113 + 10.881361 = 99.134473; free space 20·log10(40π·500·3.5/3) = 97.302533
        // → the max is 99.134473.
        close(
            pathloss_db(Scenario::UmiAv, true, 490.0, 500.0, 10.0, 100.0, 3.5e9).unwrap(),
            99.134473,
            1e-4,
        );
        // Terrestrial UMa LOS, h_UT = 1.5 m, h_BS = 25 m, fc = 3.5 GHz: d'_BP = 4·24·0.5·3.5e9/3e8 = 560 m.
        // d2D = 200 m → d3D = √(200² + 23.5²) = 201.375892; PL1 = 28 + 22·2.303998 + 10.881361 = 89.569525.
        let d3 = (200.0f64 * 200.0 + 23.5 * 23.5).sqrt();
        close(
            pathloss_db(Scenario::UmaAv, true, 200.0, d3, 25.0, 1.5, 3.5e9).unwrap(),
            89.569525,
            1e-4,
        );
        // Beyond the breakpoint, d2D = 1000 m, d3D = 1000.276 m:
        // PL2 = 28 + 40·3.000120 + 10.881361 − 9·log10(560² + 23.5²) = 158.886156 − 9·5.497140 = 109.411895.
        let d3 = (1000.0f64 * 1000.0 + 23.5 * 23.5).sqrt();
        close(
            pathloss_db(Scenario::UmaAv, true, 1000.0, d3, 25.0, 1.5, 3.5e9).unwrap(),
            109.411895,
            1e-4,
        );
        // Out of range: aerial carrier above 6 GHz, UMa-AV NLOS above 100 m, distance above 4 km.
        assert!(pathloss_db(Scenario::UmaAv, true, 500.0, 510.0, 25.0, 100.0, 28e9).is_err());
        assert!(pathloss_db(Scenario::UmaAv, false, 500.0, 530.0, 25.0, 150.0, 2e9).is_err());
        assert!(pathloss_db(Scenario::UmaAv, true, 4500.0, 4501.0, 25.0, 100.0, 2e9).is_err());
    }

    #[test]
    fn shadow_fading_and_k_closed_form() {
        // UMa-AV LOS at 50 m: 4.64·exp(−0.33) = 3.335806 dB.
        close(
            shadow_fading_std_db(Scenario::UmaAv, true, 300.0, 25.0, 50.0, 2e9).unwrap(),
            3.335806,
            1e-5,
        );
        // UMi-AV LOS at 200 m: max(5·exp(−2), 2) = max(0.676676, 2) = 2.
        close(
            shadow_fading_std_db(Scenario::UmiAv, true, 300.0, 10.0, 200.0, 2e9).unwrap(),
            2.0,
            1e-12,
        );
        // RMa-AV LOS at 100 m: 4.2·exp(−0.46) = 2.651391 dB.
        close(
            shadow_fading_std_db(Scenario::RmaAv, true, 300.0, 35.0, 100.0, 2e9).unwrap(),
            2.651391,
            1e-5,
        );
        // UMa-AV K at 50 m: 4.217·1.698970 + 5.787 = 12.951557 dB, σ = 8.158·exp(0.23) = 10.267659 dB.
        let (mu, sd) = k_factor_params_db(Scenario::UmaAv, 50.0).unwrap();
        close(mu, 12.951557, 1e-5);
        close(sd, 10.267659, 1e-5);
        // UMi-AV aerial: Alternative 3, 15 dB fixed; terrestrial UMi: 9 ± 5 dB.
        assert_eq!(
            k_factor_params_db(Scenario::UmiAv, 50.0).unwrap(),
            (15.0, 0.0)
        );
        assert_eq!(
            k_factor_params_db(Scenario::UmiAv, 10.0).unwrap(),
            (9.0, 5.0)
        );
    }
}
