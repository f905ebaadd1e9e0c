//! Monte-Carlo checks of the TR 38.901 / TR 36.777 clustered model against its own tables.
//!
//! Every tolerance is 4 standard errors of the statistic for the sample size used (stated next to
//! each check), so a correct implementation fails with probability well below 1e-4 per check; the
//! seeds are fixed, so the outcome is deterministic.

mod tr38901_mc {
    use bhu_link::tr38901::{
        generate_link, k_factor_params_db, los_probability, shadow_fading_std_db, ClusterOptions,
        ClusteredLink, LinkGeometry, Scenario,
    };
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha20Rng;

    const FC: f64 = 2e9;

    /// A UAV at `h_ut` with a uniformly random 2D distance in [d_min, d_max] and azimuth.
    fn random_geometry(rng: &mut ChaCha20Rng, h_bs: f64, h_ut: f64, d: (f64, f64)) -> LinkGeometry {
        let r = rng.gen_range(d.0..d.1);
        let a = rng.gen_range(-std::f64::consts::PI..std::f64::consts::PI);
        LinkGeometry {
            bs_position_m: [0.0, 0.0, h_bs],
            ue_position_m: [r * a.cos(), r * a.sin(), h_ut],
            carrier_hz: FC,
        }
    }

    fn d2d(g: &LinkGeometry) -> f64 {
        (g.ue_position_m[0] - g.bs_position_m[0]).hypot(g.ue_position_m[1] - g.bs_position_m[1])
    }

    fn power(link: &ClusteredLink) -> f64 {
        link.rays.iter().map(|r| r.amplitude * r.amplitude).sum()
    }

    fn mean_std(v: &[f64]) -> (f64, f64) {
        let n = v.len() as f64;
        let m = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0);
        (m, var.sqrt())
    }

    fn median(v: &mut [f64]) -> f64 {
        v.sort_by(f64::total_cmp);
        let n = v.len();
        if n % 2 == 1 {
            v[n / 2]
        } else {
            0.5 * (v[n / 2 - 1] + v[n / 2])
        }
    }

    struct Case {
        s: Scenario,
        h_bs: f64,
        h_ut: f64,
        d: (f64, f64),
        seed: u64,
    }

    const CASES: [Case; 3] = [
        Case {
            s: Scenario::UmaAv,
            h_bs: 25.0,
            h_ut: 50.0,
            d: (10.0, 2000.0),
            seed: 101,
        },
        Case {
            s: Scenario::UmiAv,
            h_bs: 10.0,
            h_ut: 50.0,
            d: (10.0, 1000.0),
            seed: 102,
        },
        Case {
            s: Scenario::RmaAv,
            h_bs: 35.0,
            h_ut: 20.0,
            d: (10.0, 5000.0),
            seed: 103,
        },
    ];

    /// LOS fraction, shadow fading and the applied large-scale loss.
    #[test]
    fn tr38901_los_fraction_and_shadow_fading() {
        const N: usize = 3000;
        for c in &CASES {
            let mut rng = ChaCha20Rng::seed_from_u64(c.seed);
            let opts = ClusterOptions::default();
            let (mut n_los, mut p_sum, mut var_sum) = (0usize, 0.0, 0.0);
            let mut z = Vec::with_capacity(N);
            let mut loss_minus_pl = Vec::with_capacity(N);
            let mut sigma_sq = 0.0;
            for _ in 0..N {
                let g = random_geometry(&mut rng, c.h_bs, c.h_ut, c.d);
                let p = los_probability(c.s, d2d(&g), c.h_ut).unwrap();
                let link = generate_link(c.s, &g, &opts, &mut rng).unwrap();
                let ls = link.large_scale;
                assert!((ls.los_probability - p).abs() < 1e-15);
                p_sum += p;
                var_sum += p * (1.0 - p);
                n_los += usize::from(ls.los);
                let sd = shadow_fading_std_db(c.s, ls.los, d2d(&g), c.h_bs, c.h_ut, FC).unwrap();
                z.push(ls.shadow_fading_db / sd);
                sigma_sq += sd * sd;
                // (PL + SF) − PL measured on the rays: −10 log10(total power) − PL.
                loss_minus_pl.push(-10.0 * power(&link).log10() - ls.pathloss_db);
            }
            let n = N as f64;
            // LOS count: a sum of independent Bernoulli(p_i); its std is √Σ p_i(1 − p_i).
            let tol = 4.0 * var_sum.sqrt();
            assert!(
                (n_los as f64 - p_sum).abs() <= tol,
                "{:?}: {n_los} LOS drops, expected {p_sum:.1} ± {tol:.1}",
                c.s
            );
            // SF/σ_SF ~ N(0, 1): mean within 4/√N, std within 4/√(2N).
            let (m, s) = mean_std(&z);
            assert!(m.abs() <= 4.0 / n.sqrt(), "{:?}: mean SF/σ = {m}", c.s);
            assert!(
                (s - 1.0).abs() <= 4.0 / (2.0 * n).sqrt(),
                "{:?}: std SF/σ = {s}",
                c.s
            );
            // Applied loss − PL = SF: mean 0 within 4·σ_rms/√N (σ_rms² = mean σ_SF²).
            let (m, _) = mean_std(&loss_minus_pl);
            let sigma_rms = (sigma_sq / n).sqrt();
            assert!(
                m.abs() <= 4.0 * sigma_rms / n.sqrt(),
                "{:?}: mean (PL+SF)−PL = {m} dB",
                c.s
            );
            eprintln!(
                "{:?} h={}: LOS {n_los}/{N} (expected {p_sum:.1}), SF/σ mean {:.4} std {:.4}",
                c.s,
                c.h_ut,
                mean_std(&z).0,
                mean_std(&z).1
            );
        }
    }

    /// K-factor measured on the rays (LOS ray power over the sum of the others), UMa-AV at 50 m.
    #[test]
    fn tr38901_k_factor_matches_table() {
        const N: usize = 3000;
        let mut rng = ChaCha20Rng::seed_from_u64(201);
        let opts = ClusterOptions {
            force_los: Some(true),
            apply_pathloss: false,
            ..ClusterOptions::default()
        };
        let (mu, sd) = k_factor_params_db(Scenario::UmaAv, 50.0).unwrap();
        let mut k = Vec::with_capacity(N);
        for _ in 0..N {
            let g = random_geometry(&mut rng, 25.0, 50.0, (10.0, 2000.0));
            let link = generate_link(Scenario::UmaAv, &g, &opts, &mut rng).unwrap();
            let los_p = link.rays[0].amplitude.powi(2);
            let rest: f64 = link.rays[1..]
                .iter()
                .map(|r| r.amplitude * r.amplitude)
                .sum();
            let kdb = 10.0 * (los_p / rest).log10();
            assert!((kdb - link.large_scale.k_factor_db.unwrap()).abs() < 1e-6);
            k.push(kdb);
        }
        let n = N as f64;
        let (m, s) = mean_std(&k);
        eprintln!("UMa-AV 50 m K: mean {m:.3} dB (table {mu:.3}), std {s:.3} dB (table {sd:.3})");
        // Mean within 4σ_K/√N, std within 4σ_K/√(2N).
        assert!((m - mu).abs() <= 4.0 * sd / n.sqrt(), "mean K {m} vs {mu}");
        assert!(
            (s - sd).abs() <= 4.0 * sd / (2.0 * n).sqrt(),
            "std K {s} vs {sd}"
        );
    }

    /// Delay-spread LSP: median 10^{μ_lgDS}, log-std σ_lgDS, for LOS and NLOS (UMa-AV, 50 m,
    /// TR 36.777 Table B.1.2-2).
    #[test]
    fn tr38901_delay_spread_median_matches_table() {
        const N: usize = 3000;
        let lg = 50f64.log10();
        // LOS: μ = −0.31 lg h − 6.845, σ = 0.7294 e^{0.0014 h}; NLOS: μ = 0.0965 lg h − 7.503,
        // σ = 0.9745 e^{−0.0045 h}.
        let expected = [
            (true, -0.31 * lg - 6.845, 0.7294 * (0.0014f64 * 50.0).exp()),
            (
                false,
                0.0965 * lg - 7.503,
                0.9745 * (-0.0045f64 * 50.0).exp(),
            ),
        ];
        for (i, (los, mu, sigma)) in expected.into_iter().enumerate() {
            let mut rng = ChaCha20Rng::seed_from_u64(300 + i as u64);
            let opts = ClusterOptions {
                force_los: Some(los),
                apply_pathloss: false,
                ..ClusterOptions::default()
            };
            let mut lg_ds = Vec::with_capacity(N);
            let mut ratio = Vec::with_capacity(N);
            for _ in 0..N {
                let g = random_geometry(&mut rng, 25.0, 50.0, (10.0, 2000.0));
                let link = generate_link(Scenario::UmaAv, &g, &opts, &mut rng).unwrap();
                let ds = link.large_scale.delay_spread_s;
                lg_ds.push(ds.log10());
                // RMS delay spread of the generated rays, for information.
                let p = power(&link);
                let mean_t: f64 = link
                    .rays
                    .iter()
                    .map(|r| r.amplitude.powi(2) * r.delay_s)
                    .sum::<f64>()
                    / p;
                let var_t: f64 = link
                    .rays
                    .iter()
                    .map(|r| r.amplitude.powi(2) * (r.delay_s - mean_t).powi(2))
                    .sum::<f64>()
                    / p;
                ratio.push(var_t.sqrt() / ds);
            }
            let n = N as f64;
            let (_, s) = mean_std(&lg_ds);
            let med = median(&mut lg_ds);
            // Median of a normal sample: standard error 1.2533 σ/√N.
            let tol = 4.0 * 1.2533 * sigma / n.sqrt();
            eprintln!(
                "UMa-AV 50 m los={los}: median lgDS {med:.4} (table {mu:.4} ± {tol:.4}), std {s:.4} \
                 (table {sigma:.4}); median ray-RMS-DS / DS = {:.3}",
                median(&mut ratio)
            );
            assert!((med - mu).abs() <= tol, "median lgDS {med} vs {mu}");
            // Sanity check of eq. 7.5-1…7.5-4 and the sub-cluster delays (not a table property, so
            // no standard-error tolerance): the rays' RMS delay spread tracks the LSP DS.
            let r = median(&mut ratio);
            assert!((0.8..1.25).contains(&r), "median ray-RMS-DS / DS = {r}");
            assert!(
                (s - sigma).abs() <= 4.0 * sigma / (2.0 * n).sqrt(),
                "std lgDS {s} vs {sigma}"
            );
        }
    }

    /// Total ray power is exactly 1 without pathloss; structure of every drop.
    #[test]
    fn tr38901_unit_power_and_structure() {
        const N: usize = 2000;
        for c in &CASES {
            let mut rng = ChaCha20Rng::seed_from_u64(c.seed + 1000);
            let opts = ClusterOptions {
                apply_pathloss: false,
                ..ClusterOptions::default()
            };
            for _ in 0..N {
                let g = random_geometry(&mut rng, c.h_bs, c.h_ut, c.d);
                let link = generate_link(c.s, &g, &opts, &mut rng).unwrap();
                let ls = link.large_scale;
                assert!((power(&link) - 1.0).abs() < 1e-9);
                assert_eq!(link.rays.len(), 20 * ls.num_clusters + usize::from(ls.los));
                assert!(link
                    .rays
                    .iter()
                    .all(|r| r.amplitude.is_finite() && r.amplitude >= 0.0 && r.delay_s >= 0.0));
            }
        }
    }
}
