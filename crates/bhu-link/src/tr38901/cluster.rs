//! Steps 1–11 of TR 38.901 §7.5 for one link: [`generate_link`].

use super::lsp::{draw_lsps, link_params, LinkParams, Lsps};
use super::pathloss::{check_link, los_probability, pathloss_unchecked, LinkInputs};
use super::tables as t;
use super::{ClusterOptions, ClusteredLink, LargeScale, LinkGeometry, Scenario};
use crate::geometry::{norm, sub, Direction, SPEED_OF_LIGHT_M_S};
use crate::path::Ray;
use crate::{LinkError, C64};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_chacha::ChaCha20Rng;
use rand_distr::StandardNormal;
use std::f64::consts::PI;

/// Draws one BS–UAV link of scenario `s` (TR 38.901 §7.5 steps 1–11 with TR 36.777 Annex B).
///
/// The link is independent of every other call (no spatial consistency). Errors with
/// [`LinkError::InvalidParameter`] when a position or the carrier is not finite, or the geometry,
/// carrier or UAV height lies outside the validity of the tables (see [`super::tables`]).
pub fn generate_link(
    s: Scenario,
    g: &LinkGeometry,
    opts: &ClusterOptions,
    rng: &mut ChaCha20Rng,
) -> Result<ClusteredLink, LinkError> {
    for (name, p) in [
        ("BS position", g.bs_position_m),
        ("UE position", g.ue_position_m),
    ] {
        if p.iter().any(|v| !v.is_finite()) {
            return Err(LinkError::InvalidParameter(format!(
                "{name} must be finite, got {p:?}"
            )));
        }
    }
    let (h_bs, h_ut, fc) = (g.bs_position_m[2], g.ue_position_m[2], g.carrier_hz);
    let bs_to_ue = sub(g.ue_position_m, g.bs_position_m);
    let d3d = norm(bs_to_ue);
    let d2d = bs_to_ue[0].hypot(bs_to_ue[1]);

    // Step 1 (geometry) and validation: with a drawn condition both LOS and NLOS must be valid.
    check_link(s, opts.force_los, d2d, d3d, h_bs, h_ut, fc)?;

    // Step 2: propagation condition.
    let p_los = los_probability(s, d2d, h_ut)?;
    let los = match opts.force_los {
        Some(v) => v,
        None => rng.gen::<f64>() < p_los,
    };
    if opts.force_los.is_none() {
        // The drawn condition is valid by construction (NLOS only where Pr < 1); re-check cheaply.
        check_link(s, Some(los), d2d, d3d, h_bs, h_ut, fc)?;
    }

    // Step 3: pathloss.
    let pl = pathloss_unchecked(s, los, d2d, d3d, h_bs, h_ut, fc);

    // Step 4: large-scale parameters.
    let link = LinkInputs {
        s,
        los,
        d2d,
        h_bs,
        h_ut,
        carrier_hz: fc,
    };
    let params = link_params(link, opts.aerial_model)?;
    let lsp = draw_lsps(&params, rng)?;

    let gain = if opts.apply_pathloss {
        10f64.powf(-(pl + lsp.sf_db) / 10.0)
    } else {
        1.0
    };
    let los_dirs = LosDirections {
        bs: Direction::from_vector(bs_to_ue),
        ue: Direction::from_vector(sub(g.bs_position_m, g.ue_position_m)),
    };
    let wavelength = SPEED_OF_LIGHT_M_S / fc;
    let (rays, kept) = small_scale(&params, &lsp, los, &los_dirs, d3d / wavelength, gain, rng)?;

    Ok(ClusteredLink {
        large_scale: LargeScale {
            los,
            los_probability: p_los,
            pathloss_db: pl,
            shadow_fading_db: lsp.sf_db,
            k_factor_db: lsp.k_db,
            delay_spread_s: lsp.ds_s,
            asd_deg: lsp.asd_deg,
            asa_deg: lsp.asa_deg,
            zsd_deg: lsp.zsd_deg,
            zsa_deg: lsp.zsa_deg,
            num_clusters: kept,
        },
        rays,
    })
}

struct LosDirections {
    /// BS → UAV (LOS ZOD, AOD).
    bs: Direction,
    /// UAV → BS (LOS ZOA, AOA).
    ue: Direction,
}

fn poly3(c: &[f64; 4], x: f64) -> f64 {
    c[0] + x * (c[1] + x * (c[2] + x * c[3]))
}

fn random_sign<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    if rng.gen::<bool>() {
        1.0
    } else {
        -1.0
    }
}

fn normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    rng.sample::<f64, _>(StandardNormal)
}

/// Azimuth in degrees → (−180°, 180°].
fn wrap_azimuth_deg(x: f64) -> f64 {
    let w = (x + 180.0).rem_euclid(360.0) - 180.0;
    if w <= -180.0 {
        w + 360.0
    } else {
        w
    }
}

/// Zenith in degrees → [0°, 180°] (TR 38.901 below eq. 7.5-18: wrap to [0°, 360°], then
/// θ ∈ [180°, 360°] is replaced by 360° − θ).
fn wrap_zenith_deg(x: f64) -> f64 {
    let w = x.rem_euclid(360.0);
    if w > 180.0 {
        360.0 - w
    } else {
        w
    }
}

/// Cluster angles in degrees: per cluster ±`base(ratio)` plus N(0, (spread/7)²) jitter (azimuths
/// eq. 7.5-9…7.5-12, zeniths eq. 7.5-14…7.5-17, 7.5-19). In LOS the first cluster is moved to
/// `los_deg` (eq. 7.5-12, 7.5-17; no ZOD offset), in NLOS all are moved by `los_deg` and the
/// zenith offset (`None` for azimuths).
fn cluster_angles<R: Rng + ?Sized>(
    spread_deg: f64,
    los_deg: f64,
    nlos_offset_deg: Option<f64>,
    ratios: &[f64],
    los: bool,
    rng: &mut R,
    base: impl Fn(f64) -> f64,
) -> Vec<f64> {
    let raw: Vec<f64> = ratios
        .iter()
        .map(|&r| random_sign(rng) * base(r) + normal(rng) * spread_deg / t::ANGLE_JITTER_DIVISOR)
        .collect();
    raw.iter()
        .map(|v| match nlos_offset_deg {
            _ if los => v - raw[0] + los_deg,
            Some(offset) => v + los_deg + offset,
            None => v + los_deg,
        })
        .collect()
}

/// Steps 5–11. Returns the rays and the number of clusters kept.
fn small_scale<R: Rng + ?Sized>(
    p: &LinkParams,
    lsp: &Lsps,
    los: bool,
    dirs: &LosDirections,
    d3d_wavelengths: f64,
    gain: f64,
    rng: &mut R,
) -> Result<(Vec<Ray>, usize), LinkError> {
    let n = p.num_clusters;
    let m = p.rays_per_cluster;
    if m != t::RAY_OFFSETS.len() || n == 0 {
        return Err(LinkError::InvalidParameter(format!(
            "{n} clusters of {m} rays: Table 7.5-3 offsets need 20 rays"
        )));
    }
    let ds = lsp.ds_s;

    // Step 5: delays (eq. 7.5-1, 7.5-2). X ∈ (0, 1] so that ln X is finite.
    let mut tau: Vec<f64> = (0..n)
        .map(|_| -p.r_tau * ds * (1.0 - rng.gen::<f64>()).ln())
        .collect();
    let tau_min = tau.iter().copied().fold(f64::INFINITY, f64::min);
    tau.iter_mut().for_each(|v| *v -= tau_min);
    tau.sort_by(f64::total_cmp);

    // Step 6: powers (eq. 7.5-5, 7.5-6).
    let mut pw: Vec<f64> = tau
        .iter()
        .map(|tn| {
            let z = normal(rng) * p.zeta_db;
            (-tn * (p.r_tau - 1.0) / (p.r_tau * ds)).exp() * 10f64.powf(-z / 10.0)
        })
        .collect();
    let total: f64 = pw.iter().sum();
    pw.iter_mut().for_each(|v| *v /= total);

    // LOS split of eq. 7.5-7/7.5-8/7.5-30, written so that no K overflows to inf/NaN.
    let (los_frac, scat_frac) = match (los, lsp.k_db) {
        (true, Some(k)) => (
            1.0 / (1.0 + 10f64.powf(-k / 10.0)),
            1.0 / (1.0 + 10f64.powf(k / 10.0)),
        ),
        _ => (0.0, 1.0),
    };
    let k_poly = lsp
        .k_db
        .unwrap_or(0.0)
        .clamp(t::K_POLY_RANGE_DB.0, t::K_POLY_RANGE_DB.1);

    // Powers seen by the angle generation (eq. 7.5-8 in LOS), before cluster removal.
    let pa: Vec<f64> = pw
        .iter()
        .enumerate()
        .map(|(i, v)| v * scat_frac + if i == 0 { los_frac } else { 0.0 })
        .collect();
    let pa_max = pa.iter().copied().fold(0.0, f64::max);
    // Numerical guard: a ratio of exactly 0 (K of hundreds of dB) would give infinite angles.
    let ratios: Vec<f64> = pa
        .iter()
        .map(|v| (v / pa_max).max(f64::MIN_POSITIVE))
        .collect();

    // Cluster removal (−25 dB below the strongest, by eq. 7.5-6) and renormalisation.
    let p_max = pw.iter().copied().fold(0.0, f64::max);
    let threshold = p_max * 10f64.powf(-t::CLUSTER_DROP_DB / 10.0);
    let keep: Vec<bool> = pw.iter().map(|v| *v >= threshold).collect();
    let kept_total: f64 = pw
        .iter()
        .zip(&keep)
        .filter(|(_, k)| **k)
        .map(|(v, _)| v)
        .sum();

    // LOS delay scaling (eq. 7.5-3, 7.5-4); not used for the powers above.
    if los {
        let c_tau = poly3(&t::C_TAU_POLY, k_poly);
        tau.iter_mut().for_each(|v| *v /= c_tau);
    }

    // Step 7: cluster angles.
    let (c_phi, c_theta) = if los {
        (
            p.c_phi_nlos * poly3(&t::C_PHI_LOS_POLY, k_poly),
            p.c_theta_nlos * poly3(&t::C_THETA_LOS_POLY, k_poly),
        )
    } else {
        (p.c_phi_nlos, p.c_theta_nlos)
    };
    // Arrival (UE side) first, then departure (BS side): the order of the draws.
    let [aoa, aod] = [
        (lsp.asa_deg, dirs.ue.azimuth_rad),
        (lsp.asd_deg, dirs.bs.azimuth_rad),
    ]
    .map(|(spread, az)| {
        let base = |r: f64| 2.0 * (spread / t::AZIMUTH_AS_DIVISOR) * (-r.ln()).sqrt() / c_phi;
        cluster_angles(spread, az.to_degrees(), None, &ratios, los, &mut *rng, base)
    });
    let [zoa, zod] = [
        (lsp.zsa_deg, dirs.ue.zenith_rad, 0.0),
        (lsp.zsd_deg, dirs.bs.zenith_rad, p.zod_offset_deg),
    ]
    .map(|(spread, zen, offset)| {
        let base = |r: f64| -spread * r.ln() / c_theta;
        cluster_angles(
            spread,
            zen.to_degrees(),
            Some(offset),
            &ratios,
            los,
            &mut *rng,
            base,
        )
    });
    let c_zod = t::ZOD_RAY_SPREAD_FACTOR * 10f64.powf(p.lg_zsd.0);

    // The two strongest kept clusters are split into sub-clusters (Table 7.5-5).
    let mut order: Vec<usize> = (0..n).filter(|&i| keep[i]).collect();
    order.sort_by(|&a, &b| pw[b].total_cmp(&pw[a]));
    let strongest: Vec<usize> = order.iter().take(2).copied().collect();
    let kept = order.len();

    let mut rays = Vec::with_capacity(kept * m + usize::from(los));
    if los {
        // eq. 7.5-29: [[1, 0], [0, −1]]·exp(−j2π d3D/λ), at the delay of the first cluster (0).
        let e = C64::from_polar(1.0, -2.0 * PI * d3d_wavelengths.fract());
        rays.push(Ray {
            amplitude: (los_frac * gain).sqrt(),
            delay_s: tau[0],
            bs_dir: dirs.bs,
            ue_dir: dirs.ue,
            polarization: [[e, C64::new(0.0, 0.0)], [C64::new(0.0, 0.0), -e]],
        });
    }

    let full_group: Vec<usize> = (0..m).collect();
    let sub_groups: Vec<Vec<usize>> = t::SUB_CLUSTERS
        .iter()
        .map(|(r, _)| r.iter().map(|k| k - 1).collect())
        .collect();
    for ci in 0..n {
        if !keep[ci] {
            continue;
        }
        let split = strongest.contains(&ci);
        // Per-ray delays (sub-cluster offsets for the two strongest clusters).
        let mut delay = vec![tau[ci]; m];
        if split {
            for ((_, off), group) in t::SUB_CLUSTERS.iter().zip(&sub_groups) {
                let d = tau[ci] + off * p.c_ds_s;
                for &r in group {
                    delay[r] = d;
                }
            }
        }
        // Step 8: random coupling of AOD, ZOA, ZOD offsets to the AOA offsets, within each
        // (sub-)cluster.
        let groups: Vec<&Vec<usize>> = if split {
            sub_groups.iter().collect()
        } else {
            vec![&full_group]
        };
        let mut couple = || {
            let mut perm = vec![0usize; m];
            for g in &groups {
                let mut shuffled = (*g).clone();
                shuffled.shuffle(rng);
                for (&dst, &src) in g.iter().zip(&shuffled) {
                    perm[dst] = src;
                }
            }
            perm
        };
        let (perm_aod, perm_zoa, perm_zod) = (couple(), couple(), couple());
        let power = pw[ci] / kept_total / m as f64 * scat_frac * gain;
        let amplitude = power.sqrt();
        for r in 0..m {
            let a = t::RAY_OFFSETS;
            let phi_a = wrap_azimuth_deg(aoa[ci] + p.c_asa_deg * a[r]);
            let phi_d = wrap_azimuth_deg(aod[ci] + p.c_asd_deg * a[perm_aod[r]]);
            let th_a = wrap_zenith_deg(zoa[ci] + p.c_zsa_deg * a[perm_zoa[r]]);
            let th_d = wrap_zenith_deg(zod[ci] + c_zod * a[perm_zod[r]]);
            // Step 9: XPR; step 10: initial phases.
            let xpr_db = p.xpr_mu_db + p.xpr_sigma_db * normal(rng);
            let cross = 10f64.powf(-xpr_db / 20.0);
            let mut ph = || C64::from_polar(1.0, rng.gen_range(-PI..PI));
            let (tt, tp, pt, pp) = (ph(), ph(), ph(), ph());
            rays.push(Ray {
                amplitude,
                delay_s: delay[r],
                bs_dir: Direction::new(th_d.to_radians(), phi_d.to_radians()),
                ue_dir: Direction::new(th_a.to_radians(), phi_a.to_radians()),
                polarization: [[tt, tp * cross], [pt * cross, pp]],
            });
        }
    }
    Ok((rays, kept))
}

#[cfg(test)]
mod tests {
    use super::super::AerialFastFading;
    use super::*;
    use rand::SeedableRng;
    use std::collections::HashMap;

    fn geom(h_ut: f64, d2d: f64, fc: f64) -> LinkGeometry {
        LinkGeometry {
            bs_position_m: [0.0, 0.0, 25.0],
            ue_position_m: [d2d * 0.6, d2d * 0.8, h_ut],
            carrier_hz: fc,
        }
    }

    fn all_finite(link: &ClusteredLink) -> bool {
        let ls = &link.large_scale;
        let scalars = [
            ls.los_probability,
            ls.pathloss_db,
            ls.shadow_fading_db,
            ls.k_factor_db.unwrap_or(0.0),
            ls.delay_spread_s,
            ls.asd_deg,
            ls.asa_deg,
            ls.zsd_deg,
            ls.zsa_deg,
        ];
        scalars.iter().all(|v| v.is_finite())
            && link.rays.iter().all(|r| {
                r.amplitude.is_finite()
                    && r.amplitude >= 0.0
                    && r.delay_s.is_finite()
                    && r.delay_s >= 0.0
                    && (0.0..=PI).contains(&r.bs_dir.zenith_rad)
                    && (0.0..=PI).contains(&r.ue_dir.zenith_rad)
                    && r.bs_dir.azimuth_rad.abs() <= PI
                    && r.ue_dir.azimuth_rad.abs() <= PI
                    && r.polarization
                        .iter()
                        .flatten()
                        .all(|c| c.re.is_finite() && c.im.is_finite())
            })
    }

    #[test]
    fn structure_of_generated_links() {
        let mut rng = ChaCha20Rng::seed_from_u64(7);
        let cases = [
            (Scenario::UmaAv, 50.0, 12, 20),
            (Scenario::UmaAv, 10.0, 12, 20),
            (Scenario::UmiAv, 120.0, 12, 19),
            (Scenario::RmaAv, 30.0, 11, 10),
            (Scenario::RmaAv, 5.0, 11, 10),
        ];
        for (s, h, n_los, n_nlos) in cases {
            for force in [Some(true), Some(false)] {
                for model in [AerialFastFading::ModifiedLsp, AerialFastFading::ConstantK] {
                    let opts = ClusterOptions {
                        force_los: force,
                        apply_pathloss: false,
                        aerial_model: model,
                    };
                    for _ in 0..20 {
                        let link = generate_link(s, &geom(h, 400.0, 2e9), &opts, &mut rng).unwrap();
                        let ls = link.large_scale;
                        let n_table = if ls.los { n_los } else { n_nlos };
                        assert!(ls.num_clusters >= 1 && ls.num_clusters <= n_table);
                        assert_eq!(link.rays.len(), 20 * ls.num_clusters + usize::from(ls.los));
                        assert_eq!(ls.k_factor_db.is_some(), ls.los);
                        assert!(all_finite(&link), "{s:?} {h} {force:?}");
                        let total: f64 = link.rays.iter().map(|r| r.amplitude * r.amplitude).sum();
                        assert!((total - 1.0).abs() < 1e-9, "total power {total}");
                        assert!(ls.asa_deg <= 104.0 && ls.asd_deg <= 104.0);
                        assert!(ls.zsa_deg <= 52.0 && ls.zsd_deg <= 52.0);
                        // Taps: 20 rays each for ordinary clusters, sub-clusters of 10/6/4 rays
                        // for the two strongest (the LOS ray joins the first cluster's tap at 0).
                        let mut taps: HashMap<u64, usize> = HashMap::new();
                        for r in &link.rays[usize::from(ls.los)..] {
                            *taps.entry(r.delay_s.to_bits()).or_default() += 1;
                        }
                        let splits = ls.num_clusters.min(2);
                        assert_eq!(taps.len(), ls.num_clusters + 2 * splits);
                        let mut sizes: Vec<usize> = taps.values().copied().collect();
                        sizes.sort_unstable();
                        let mut expected = vec![20; ls.num_clusters - splits];
                        for _ in 0..splits {
                            expected.extend([4, 6, 10]);
                        }
                        expected.sort_unstable();
                        assert_eq!(sizes, expected);
                        if ls.los {
                            let l = &link.rays[0];
                            assert_eq!(l.delay_s, 0.0);
                            assert!((l.polarization[0][0] + l.polarization[1][1]).norm() < 1e-12);
                            assert_eq!(l.polarization[0][1], C64::new(0.0, 0.0));
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn los_ray_points_along_the_geometry_and_carries_k() {
        let mut rng = ChaCha20Rng::seed_from_u64(3);
        let g = geom(100.0, 300.0, 3.5e9);
        let opts = ClusterOptions {
            force_los: Some(true),
            ..ClusterOptions::default()
        };
        let link = generate_link(Scenario::UmaAv, &g, &opts, &mut rng).unwrap();
        let ls = link.large_scale;
        let l = &link.rays[0];
        let to_ue = Direction::from_vector(sub(g.ue_position_m, g.bs_position_m));
        assert!((l.bs_dir.zenith_rad - to_ue.zenith_rad).abs() < 1e-12);
        assert!((l.bs_dir.azimuth_rad - to_ue.azimuth_rad).abs() < 1e-12);
        assert!((l.ue_dir.zenith_rad - (PI - to_ue.zenith_rad)).abs() < 1e-12);
        let los_p = l.amplitude * l.amplitude;
        let rest: f64 = link.rays[1..]
            .iter()
            .map(|r| r.amplitude * r.amplitude)
            .sum();
        let k = ls.k_factor_db.unwrap();
        assert!((10.0 * (los_p / rest).log10() - k).abs() < 1e-6);
        // Pathloss applied: total = 10^(−(PL+SF)/10).
        let want = 10f64.powf(-(ls.pathloss_db + ls.shadow_fading_db) / 10.0);
        assert!(((los_p + rest) / want - 1.0).abs() < 1e-9);
    }

    #[test]
    fn extreme_aerial_parameters_stay_finite() {
        // RMa-AV LOS at 300 m has σ_K ≈ 1000 dB and σ_lgASA ≈ 1.2; UMa-AV LOS at 300 m σ_lgASA ≈ 13.
        let mut rng = ChaCha20Rng::seed_from_u64(11);
        for s in [Scenario::RmaAv, Scenario::UmaAv, Scenario::UmiAv] {
            for _ in 0..200 {
                let link = generate_link(
                    s,
                    &geom(300.0, 2000.0, 0.7e9),
                    &ClusterOptions::default(),
                    &mut rng,
                )
                .unwrap();
                assert!(all_finite(&link));
                let total: f64 = link.rays.iter().map(|r| r.amplitude * r.amplitude).sum();
                assert!(total.is_finite() && total > 0.0);
            }
        }
    }

    #[test]
    fn invalid_inputs_are_rejected() {
        let mut rng = ChaCha20Rng::seed_from_u64(1);
        let o = ClusterOptions::default();
        let bad = [
            (Scenario::UmaAv, geom(350.0, 400.0, 2e9)),
            (Scenario::UmaAv, geom(50.0, 400.0, 28e9)),
            (Scenario::UmaAv, geom(50.0, 4500.0, 2e9)),
            (Scenario::UmaAv, geom(10.0, 5.0, 2e9)),
            (Scenario::UmaAv, geom(f64::NAN, 400.0, 2e9)),
            (Scenario::UmaAv, geom(50.0, 400.0, f64::INFINITY)),
            (Scenario::RmaAv, geom(5.0, 400.0, 10e9)),
        ];
        for (s, g) in bad {
            assert!(generate_link(s, &g, &o, &mut rng).is_err(), "{s:?} {g:?}");
        }
        let mut g = geom(50.0, 400.0, 2e9);
        g.bs_position_m[2] = 200.0;
        assert!(generate_link(Scenario::UmaAv, &g, &o, &mut rng).is_err());
        // Forced NLOS where TR 36.777 has no NLOS model (UMa-AV above 100 m).
        let forced = ClusterOptions {
            force_los: Some(false),
            ..o
        };
        assert!(
            generate_link(Scenario::UmaAv, &geom(150.0, 400.0, 2e9), &forced, &mut rng).is_err()
        );
        // Drawn condition above 100 m is always LOS and valid.
        for _ in 0..50 {
            let l = generate_link(Scenario::UmaAv, &geom(150.0, 400.0, 2e9), &o, &mut rng).unwrap();
            assert!(l.large_scale.los);
        }
    }

    #[test]
    fn same_seed_same_link() {
        let g = geom(60.0, 700.0, 2e9);
        let a = generate_link(
            Scenario::UmaAv,
            &g,
            &ClusterOptions::default(),
            &mut ChaCha20Rng::seed_from_u64(5),
        )
        .unwrap();
        let b = generate_link(
            Scenario::UmaAv,
            &g,
            &ClusterOptions::default(),
            &mut ChaCha20Rng::seed_from_u64(5),
        )
        .unwrap();
        assert_eq!(a.rays, b.rays);
        assert_eq!(a.large_scale, b.large_scale);
    }
}
