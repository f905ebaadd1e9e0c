//! Step 4 of TR 38.901 §7.5: the parameter set of a link and its correlated large-scale parameters.

use super::pathloss::{is_aerial, k_factor_params_db_with, shadow_fading_unchecked, LinkInputs};
use super::tables as t;
use super::{AerialFastFading, Scenario};
use crate::LinkError;
use nalgebra::SMatrix;
use rand::Rng;
use rand_distr::StandardNormal;

type M7 = SMatrix<f64, 7, 7>;

/// Everything the cluster generator needs for one link (one scenario, condition and geometry).
#[derive(Clone, Debug)]
pub(crate) struct LinkParams {
    /// (μ, σ) of log10(DS/1 s).
    pub lg_ds: (f64, f64),
    /// (μ, σ) of log10(ASD/1°), log10(ASA/1°), log10(ZSA/1°), log10(ZSD/1°).
    pub lg_asd: (f64, f64),
    pub lg_asa: (f64, f64),
    pub lg_zsa: (f64, f64),
    pub lg_zsd: (f64, f64),
    /// K-factor (μ, σ) in dB; `Some` exactly for LOS links.
    pub k_db: Option<(f64, f64)>,
    pub sigma_sf_db: f64,
    /// Correlation matrix in the order [SF, K, DS, ASD, ASA, ZSD, ZSA].
    pub corr: [[f64; 7]; 7],
    pub zod_offset_deg: f64,
    pub r_tau: f64,
    pub xpr_mu_db: f64,
    pub xpr_sigma_db: f64,
    pub num_clusters: usize,
    pub rays_per_cluster: usize,
    pub c_ds_s: f64,
    pub c_asd_deg: f64,
    pub c_asa_deg: f64,
    pub c_zsa_deg: f64,
    pub zeta_db: f64,
    pub c_phi_nlos: f64,
    pub c_theta_nlos: f64,
}

/// One draw of the large-scale parameters.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Lsps {
    pub sf_db: f64,
    pub k_db: Option<f64>,
    pub ds_s: f64,
    pub asd_deg: f64,
    pub asa_deg: f64,
    pub zsd_deg: f64,
    pub zsa_deg: f64,
}

/// The Table 7.5-6 Part-1 entry and the ZSD row (Tables 7.5-7 to 7.5-9) of a link.
fn link_tables(s: Scenario, los: bool) -> (&'static t::Table756, &'static t::ZsdRow) {
    match (s, los) {
        (Scenario::UmaAv, true) => (&t::T756_UMA_LOS, &t::ZSD_UMA_LOS),
        (Scenario::UmaAv, false) => (&t::T756_UMA_NLOS, &t::ZSD_UMA_NLOS),
        (Scenario::UmiAv, true) => (&t::T756_UMI_LOS, &t::ZSD_UMI_LOS),
        (Scenario::UmiAv, false) => (&t::T756_UMI_NLOS, &t::ZSD_UMI_NLOS),
        (Scenario::RmaAv, true) => (&t::T756_RMA_LOS, &t::ZSD_RMA_LOS),
        (Scenario::RmaAv, false) => (&t::T756_RMA_NLOS, &t::ZSD_RMA_NLOS),
    }
}

/// The TR 36.777 Alternative-2 table of a link, if that alternative applies.
fn alt2_table(
    s: Scenario,
    los: bool,
    h_ut: f64,
    model: AerialFastFading,
) -> Option<&'static t::AerialLspTable> {
    if model != AerialFastFading::ModifiedLsp || !is_aerial(s, h_ut) {
        return None;
    }
    match (s, los) {
        (Scenario::UmaAv, true) => Some(&t::ALT2_UMA_AV_LOS),
        (Scenario::UmaAv, false) => Some(&t::ALT2_UMA_AV_NLOS),
        (Scenario::RmaAv, true) => Some(&t::ALT2_RMA_AV_LOS),
        (Scenario::RmaAv, false) => Some(&t::ALT2_RMA_AV_NLOS),
        // TR 36.777 B.1.2 refers UMi-AV to an external contribution ([9]) that is not reproduced in
        // the TR; UMi-AV therefore always uses Alternative 3 (see the module docs).
        (Scenario::UmiAv, _) => None,
    }
}

/// The frequency variable x of Table 7.5-6 (GHz inside).
fn freq_variable(s: Scenario, fc_ghz: f64) -> f64 {
    match s {
        Scenario::UmaAv => fc_ghz.max(t::UMA_LSP_MIN_FC_GHZ).log10(),
        Scenario::UmiAv => (1.0 + fc_ghz.max(t::UMI_LSP_MIN_FC_GHZ)).log10(),
        // RMa has no frequency-dependent LSPs; the value is never used with a non-zero slope.
        Scenario::RmaAv => fc_ghz.log10(),
    }
}

fn zod_offset_deg(s: Scenario, los: bool, d2d: f64, h_ut: f64, fc_ghz: f64) -> f64 {
    if los {
        return 0.0;
    }
    match s {
        Scenario::UmaAv => {
            let lf = fc_ghz.max(t::UMA_LSP_MIN_FC_GHZ).log10();
            t::ZOD_UMA_E.at(lf)
                - 10f64.powf(
                    t::ZOD_UMA_A.at(lf) * d2d.max(t::ZOD_UMA_B_M).log10()
                        + t::ZOD_UMA_C.at(lf)
                        + t::ZOD_UMA_H_COEFF * (h_ut - t::H_UT_REF_M),
                )
        }
        Scenario::UmiAv => {
            let (slope, d_min, offset) = t::ZOD_UMI;
            -10f64.powf(slope * d2d.max(d_min).log10() + offset)
        }
        Scenario::RmaAv => {
            let (a, b) = t::ZOD_RMA;
            // atan(x/0) = π/2 for both terms, so d2D = 0 gives 0.
            ((a / d2d).atan() - (b / d2d).atan()).to_degrees()
        }
    }
}

/// Assembles the parameters of a link. Inputs must already be validated.
pub(crate) fn link_params(
    link: LinkInputs,
    model: AerialFastFading,
) -> Result<LinkParams, LinkError> {
    let LinkInputs {
        s,
        los,
        d2d,
        h_bs,
        h_ut,
        carrier_hz,
    } = link;
    let fc_ghz = carrier_hz / 1e9;
    let (base, zrow) = link_tables(s, los);
    let x = freq_variable(s, fc_ghz);
    let ev = |m: &t::MuSigma| (m.mu.at(x), m.sigma.at(x));

    let term = match zrow.height_term {
        t::ZsdHeightTerm::UtMinus1_5 => h_ut - t::H_UT_REF_M,
        t::ZsdHeightTerm::AbsUtMinusBs => (h_ut - h_bs).abs(),
        t::ZsdHeightTerm::PositiveUtMinusBs => (h_ut - h_bs).max(0.0),
    };
    let zsd_mu =
        (zrow.per_km * d2d / 1000.0 + zrow.height_coeff * term + zrow.offset).max(zrow.floor);

    let (mut lg_ds, mut lg_asd, mut lg_asa, mut lg_zsa, mut lg_zsd) = (
        ev(&base.lg_ds),
        ev(&base.lg_asd),
        ev(&base.lg_asa),
        ev(&base.lg_zsa),
        (zsd_mu, zrow.sigma),
    );
    if let Some(a) = alt2_table(s, los, h_ut, model) {
        let f = |fit: &t::AerialFit| (fit.mu(h_ut), fit.sigma(h_ut));
        lg_ds = f(&a.lg_ds);
        lg_asd = f(&a.lg_asd);
        lg_asa = f(&a.lg_asa);
        lg_zsa = f(&a.lg_zsa);
        lg_zsd = f(&a.lg_zsd);
    }
    let k_db = if los {
        Some(k_factor_params_db_with(s, h_ut, model)?)
    } else {
        None
    };

    let c_ds_ns = base
        .c_ds
        .map(|c| c.ns.at(x).max(c.floor_ns))
        .unwrap_or(t::C_DS_UNSPECIFIED_NS);
    let n = base.num_clusters;
    let c_phi_nlos = t::lookup_by_clusters(&t::C_PHI_NLOS, n).ok_or_else(|| {
        LinkError::InvalidParameter(format!("no C_phi for {n} clusters (Table 7.5-2)"))
    })?;
    let c_theta_nlos = t::lookup_by_clusters(&t::C_THETA_NLOS, n).ok_or_else(|| {
        LinkError::InvalidParameter(format!("no C_theta for {n} clusters (Table 7.5-4)"))
    })?;

    Ok(LinkParams {
        lg_ds,
        lg_asd,
        lg_asa,
        lg_zsa,
        lg_zsd,
        k_db,
        sigma_sf_db: shadow_fading_unchecked(link),
        corr: base.corr.matrix(),
        zod_offset_deg: zod_offset_deg(s, los, d2d, h_ut, fc_ghz),
        r_tau: base.r_tau,
        xpr_mu_db: base.xpr_mu_db,
        xpr_sigma_db: base.xpr_sigma_db,
        num_clusters: n,
        rays_per_cluster: base.rays_per_cluster,
        c_ds_s: c_ds_ns * 1e-9,
        c_asd_deg: base.c_asd_deg,
        c_asa_deg: base.c_asa_deg,
        c_zsa_deg: base.c_zsa_deg,
        zeta_db: base.zeta_db,
        c_phi_nlos,
        c_theta_nlos,
    })
}

/// Lower-triangular square root L (L Lᵀ = C) of a correlation matrix.
///
/// Cholesky of the table matrix when it is positive definite. Otherwise (TR 38.901 Table 7.5-6
/// does not guarantee positive definiteness) the matrix is first replaced by a nearby valid
/// correlation matrix: eigenvalues below 1e-6 are raised to 1e-6 and the result is rescaled to a
/// unit diagonal.
pub(crate) fn correlation_sqrt(c: &[[f64; 7]; 7]) -> Result<M7, LinkError> {
    let m = M7::from_fn(|i, j| c[i][j]);
    if let Some(ch) = m.cholesky() {
        return Ok(ch.l());
    }
    let eig = m.symmetric_eigen();
    let lam = eig.eigenvalues.map(|v| v.max(1e-6));
    let v = eig.eigenvectors;
    let mut r = v * M7::from_diagonal(&lam) * v.transpose();
    let d: Vec<f64> = (0..7).map(|i| r[(i, i)].sqrt()).collect();
    for i in 0..7 {
        for j in 0..7 {
            r[(i, j)] /= d[i] * d[j];
        }
    }
    r.cholesky().map(|ch| ch.l()).ok_or_else(|| {
        LinkError::InvalidParameter("LSP correlation matrix could not be repaired".into())
    })
}

/// Whether the table correlation matrix is positive definite as given.
#[cfg(test)]
pub(crate) fn is_positive_definite(c: &[[f64; 7]; 7]) -> bool {
    M7::from_fn(|i, j| c[i][j]).cholesky().is_some()
}

/// Draws the correlated LSPs of step 4 (log-normal DS and angle spreads, normal SF and K in dB),
/// with the angle-spread caps of TR 38.901 §7.5 step 4.
pub(crate) fn draw_lsps<R: Rng + ?Sized>(p: &LinkParams, rng: &mut R) -> Result<Lsps, LinkError> {
    let l = correlation_sqrt(&p.corr)?;
    let w = nalgebra::SVector::<f64, 7>::from_fn(|_, _| rng.sample(StandardNormal));
    let z = l * w;
    let lg = |ms: (f64, f64), zi: f64| 10f64.powf(ms.0 + ms.1 * zi);
    Ok(Lsps {
        sf_db: p.sigma_sf_db * z[0],
        k_db: p.k_db.map(|(mu, sd)| mu + sd * z[1]),
        ds_s: lg(p.lg_ds, z[2]),
        asd_deg: lg(p.lg_asd, z[3]).min(t::MAX_AZIMUTH_SPREAD_DEG),
        asa_deg: lg(p.lg_asa, z[4]).min(t::MAX_AZIMUTH_SPREAD_DEG),
        zsd_deg: lg(p.lg_zsd, z[5]).min(t::MAX_ZENITH_SPREAD_DEG),
        zsa_deg: lg(p.lg_zsa, z[6]).min(t::MAX_ZENITH_SPREAD_DEG),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const ALL: [&t::Table756; 6] = [
        &t::T756_UMA_LOS,
        &t::T756_UMA_NLOS,
        &t::T756_UMI_LOS,
        &t::T756_UMI_NLOS,
        &t::T756_RMA_LOS,
        &t::T756_RMA_NLOS,
    ];

    #[test]
    fn correlation_roots_reproduce_the_tables() {
        for (i, tab) in ALL.iter().enumerate() {
            let c = tab.corr.matrix();
            let l = correlation_sqrt(&c).unwrap();
            let r = l * l.transpose();
            let tol = if is_positive_definite(&c) { 1e-12 } else { 0.1 };
            for a in 0..7 {
                assert!((r[(a, a)] - 1.0).abs() < 1e-9, "table {i}: unit diagonal");
                for b in 0..7 {
                    assert!((r[(a, b)] - c[a][b]).abs() < tol, "table {i} ({a},{b})");
                }
            }
        }
    }

    #[test]
    fn all_table_correlation_matrices_are_positive_definite() {
        // Documents the state of TR 38.901 V17.0.0 Table 7.5-6 for UMa/UMi/RMa: every matrix used
        // here admits a plain Cholesky factorisation (the repair path is a safeguard only).
        for tab in ALL {
            assert!(is_positive_definite(&tab.corr.matrix()));
        }
    }

    #[test]
    fn aerial_alt2_parameters_at_50_m() {
        // UMa-AV LOS, h = 50 m (log10 = 1.698970): μ_lgDS = −0.31·1.698970 − 6.845 = −7.371681,
        // σ = 0.7294·exp(0.07) = 0.782287; μ_lgASA = −2.4985·1.698970 − 1.602 = −5.846877.
        let uma_los = LinkInputs {
            s: Scenario::UmaAv,
            los: true,
            d2d: 300.0,
            h_bs: 25.0,
            h_ut: 50.0,
            carrier_hz: 2e9,
        };
        let p = link_params(uma_los, AerialFastFading::ModifiedLsp).unwrap();
        assert!((p.lg_ds.0 + 7.371681).abs() < 1e-6);
        assert!((p.lg_ds.1 - 0.782287).abs() < 1e-6);
        assert!((p.lg_asa.0 + 5.846877).abs() < 1e-6);
        assert_eq!(p.num_clusters, 12);
        // c_DS = max(0.25, 6.5622 − 3.4084·log10(6)) ns = 3.910 ns (fc clamped to 6 GHz).
        assert!((p.c_ds_s - 3.9100e-9).abs() < 1e-12);
        // Alternative 3 keeps the TR 38.901 UMa LOS DS and sets K = 15 dB.
        let q = link_params(uma_los, AerialFastFading::ConstantK).unwrap();
        assert!((q.lg_ds.0 - (-6.955 - 0.0963 * 6f64.log10())).abs() < 1e-12);
        assert_eq!(q.k_db, Some((15.0, 0.0)));
    }
}
