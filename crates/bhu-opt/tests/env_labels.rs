//! The environment's exact labels equal `bhu_link`'s search for the same subset and data sizes,
//! one multi-objective search equals the single-objective searches, the projection returns the
//! arg-max codeword, and the reward of a step equals a hand computation.

mod common;

use bhu_link::codebook::Codebook;
use bhu_link::search::{exhaustive_search, exhaustive_search_many, Objective, SearchProblem};
use bhu_opt::agent::{precoder_vector, project};
use bhu_opt::env::{EnvConfig, Environment};
use bhu_opt::reward::max_latency_s;
use proptest::prelude::*;

fn small_env(rows: &[usize]) -> Environment {
    let table = common::synthetic_table(3, vec![0.05, 0.25], 2, 3, 5);
    let mut cfg = EnvConfig::default();
    cfg.link.uav_positions_m.truncate(3);
    cfg.link.subcarriers = 12;
    cfg.link.symbols = 2;
    Environment::new(table, cfg, rows, &mut |_, _| {}).unwrap()
}

#[test]
fn labels_equal_the_link_search_for_the_same_subset_and_bits() {
    let env = small_env(&[0, 4]);
    for (fi, f) in env.frames.iter().enumerate() {
        for action in [0usize, 3, 7, env.space.len() - 1] {
            let a = env.space.action(action).unwrap();
            let bits = env.action_bits(fi, action).unwrap();
            let problem = SearchProblem {
                channel: &f.channel,
                codebook: &env.codebook,
                uavs: a.uavs.clone(),
                powers: vec![1.0; a.uavs.len()],
                noise_var: env.noise_var,
            };
            let r = exhaustive_search(
                &problem,
                &Objective::MinMaxLatency {
                    bits: bits.clone(),
                    bandwidth_hz: env.bandwidth_hz,
                },
                u64::MAX,
            )
            .unwrap();
            assert_eq!(
                f.labels[action].codewords, r.codewords,
                "frame {fi}, action {action}"
            );
            // The cached rates give the search's objective.
            let l = max_latency_s(&bits, &f.labels[action].rates, env.bandwidth_hz);
            assert!((l - r.objective).abs() <= 1e-12 * r.objective);
            // And a step with those codewords re-evaluates to the same latency.
            let o = env.step(fi, action, &r.codewords).unwrap();
            assert!((o.link.max_latency_s() - r.objective).abs() <= 1e-9 * r.objective);
        }
    }
}

#[test]
fn many_objectives_equal_single_searches() {
    let env = small_env(&[1]);
    let f = &env.frames[0];
    let problem = SearchProblem {
        channel: &f.channel,
        codebook: &env.codebook,
        uavs: vec![0, 2],
        powers: vec![1.0, 1.0],
        noise_var: env.noise_var,
    };
    let objectives = vec![
        Objective::SumRate,
        Objective::MinRate,
        Objective::MinMaxLatency {
            bits: vec![1e5, 9e5],
            bandwidth_hz: 1e6,
        },
        Objective::MinMaxLatency {
            bits: vec![9e5, 1e5],
            bandwidth_hz: 1e6,
        },
    ];
    let many = exhaustive_search_many(&problem, &objectives, u64::MAX).unwrap();
    for (o, m) in objectives.iter().zip(&many) {
        assert_eq!(&exhaustive_search(&problem, o, u64::MAX).unwrap(), m);
    }
    assert!(exhaustive_search_many(&problem, &[], u64::MAX).is_err());
}

#[test]
fn reward_of_a_step_by_hand() {
    let env = small_env(&[2]);
    let action = env.space.len() - 1; // every UAV at the largest κ
    let cws = vec![0, 1, 2];
    let o = env.step(0, action, &cws).unwrap();
    let bits = env.action_bits(0, action).unwrap();
    let lat = bits
        .iter()
        .zip(&o.link.rates)
        .map(|(b, r)| b / (r * env.bandwidth_hz))
        .fold(0.0, f64::max);
    let (iou, pq) = env.utility.utility(env.frames[0].sequence, action);
    let cfg = &env.config.reward;
    let want = cfg.alpha * pq + (1.0 - cfg.alpha) * iou
        - cfg.lambda * (lat / cfg.latency_unit_s).min(cfg.max_latency_units);
    assert!((o.reward - want).abs() < 1e-12, "{} vs {want}", o.reward);
    // Wrong codeword counts and indices are errors, not panics.
    assert!(env.step(0, action, &[0, 1]).is_err());
    assert!(env.step(0, action, &[0, 1, 99]).is_err());
    assert!(env.step(7, action, &cws).is_err());
    assert!(env.step(0, 9999, &cws).is_err());
}

proptest! {
    #[test]
    fn projection_is_the_argmax_codeword(
        vals in proptest::collection::vec(-1.0f32..1.0, 16),
        uav in 0usize..2,
    ) {
        let cb = Codebook::for_ports(4).unwrap();
        let w: Vec<f32> = vals;
        let got = project(&cb, &w, &[uav])[0];
        // Brute force |w̄ᴴc| in f64.
        let v: Vec<num_complex::Complex<f64>> = (0..4)
            .map(|i| num_complex::Complex::new(w[uav * 8 + i] as f64, w[uav * 8 + 4 + i] as f64))
            .collect();
        let score = |c: usize| cb.codewords[c].w.iter().zip(&v).map(|(a, b)| b.conj() * a).sum::<num_complex::Complex<f64>>().norm();
        let best = (0..cb.len()).map(score).fold(f64::NEG_INFINITY, f64::max);
        prop_assert!(score(got) >= best - 1e-9);
    }
}

#[test]
fn every_codeword_projects_to_itself() {
    let cb = Codebook::for_ports(4).unwrap();
    let space = bhu_opt::action::ActionSpace::new(2, vec![0.25]).unwrap();
    for c in 0..cb.len() {
        let (w, mask) = precoder_vector(&space, &cb, &[1], &[c]);
        assert_eq!(mask.iter().filter(|&&m| m > 0.0).count(), 8);
        assert!(w[..8].iter().all(|&x| x == 0.0));
        assert_eq!(project(&cb, &w, &[1]), vec![c]);
    }
}

#[test]
fn channel_draws_and_the_label_cache() {
    let table = common::synthetic_table(2, vec![0.05, 0.25], 2, 2, 3);
    let mut cfg = EnvConfig::default();
    cfg.link.uav_positions_m.truncate(2);
    cfg.link.subcarriers = 12;
    cfg.link.symbols = 1;
    cfg.channel_draws = 3;
    let dir = tempfile::tempdir().unwrap();
    let build = |c: &EnvConfig| {
        Environment::with_cache(
            table.clone(),
            c.clone(),
            &[0, 3],
            Some(dir.path()),
            &mut |_, _| {},
        )
        .unwrap()
    };
    let a = build(&cfg);
    assert_eq!(a.frames.len(), 6);
    assert_eq!(a.frames_of_rows(&[3]), vec![3, 4, 5]);
    assert_eq!(
        a.frames
            .iter()
            .map(|f| (f.sequence, f.draw))
            .collect::<Vec<_>>(),
        vec![(0, 0), (0, 1), (0, 2), (3, 0), (3, 1), (3, 2)]
    );
    // Different draws are different channels.
    assert_ne!(a.frames[0].channel.data, a.frames[1].channel.data);
    let files: Vec<_> = std::fs::read_dir(dir.path()).unwrap().collect();
    assert_eq!(files.len(), 1, "one cache file");
    // From the cache (λ does not enter the key): the same labels and channels.
    let mut other_lambda = cfg.clone();
    other_lambda.reward.lambda = 0.9;
    let b = build(&other_lambda);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    for (x, y) in a.frames.iter().zip(&b.frames) {
        assert_eq!(x.labels, y.labels);
        assert_eq!(x.channel.data, y.channel.data);
    }
    // The cached labels are the search's: same as a build without the cache.
    let c = Environment::new(table.clone(), cfg.clone(), &[0, 3], &mut |_, _| {}).unwrap();
    for (x, y) in a.frames.iter().zip(&c.frames) {
        assert_eq!(x.labels, y.labels);
    }
    // A different link is another key.
    let mut moved = cfg.clone();
    moved.channel_seed = 5;
    build(&moved);
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
}
