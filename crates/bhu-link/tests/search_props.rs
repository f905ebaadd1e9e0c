//! Properties of the exact search and of the bounds on random channels.

use bhu_link::bounds;
use bhu_link::codebook::Codebook;
use bhu_link::mimo::{mean_rates, UplinkChannel};
use bhu_link::search::{exhaustive_search, Objective, SearchProblem};
use bhu_link::C64;
use proptest::prelude::*;
use rand::{Rng, SeedableRng};

fn random_channel(seed: u64, uavs: usize, res: usize, rx: usize, tx: usize) -> UplinkChannel {
    let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(seed);
    let data = (0..uavs * res * rx * tx)
        .map(|_| C64::new(rng.gen::<f64>() - 0.5, rng.gen::<f64>() - 0.5))
        .collect();
    UplinkChannel::new([uavs, res, 1, rx, tx], data).unwrap()
}

fn objective_of(kind: u8, n: usize) -> Objective {
    match kind % 3 {
        0 => Objective::SumRate,
        1 => Objective::MinRate,
        _ => Objective::MinMaxLatency {
            bits: (0..n).map(|i| 1e5 * (1.0 + i as f64)).collect(),
            bandwidth_hz: 1.08e6,
        },
    }
}

/// Score where larger is better, computed from rates by the definition (independent of the search).
fn score(obj: &Objective, rates: &[f64]) -> f64 {
    match obj {
        Objective::SumRate => rates.iter().sum(),
        Objective::MinRate => rates.iter().cloned().fold(f64::INFINITY, f64::min),
        Objective::MinMaxLatency { bits, bandwidth_hz } => -rates
            .iter()
            .zip(bits)
            .map(|(r, b)| b / (r * bandwidth_hz))
            .fold(0.0, f64::max),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn optimum_beats_every_random_combination(
        seed in any::<u64>(), n in 1usize..4, res in 1usize..12, kind in any::<u8>(),
        noise in 0.01f64..2.0, picks in proptest::collection::vec(any::<u32>(), 40),
    ) {
        let ch = random_channel(seed, 4, res, 8, 4);
        let cb = Codebook::for_ports(4).unwrap();
        let uavs: Vec<usize> = (0..n).map(|i| (seed as usize + i) % 4).collect();
        let obj = objective_of(kind, n);
        let p = SearchProblem { channel: &ch, codebook: &cb, uavs: uavs.clone(), powers: vec![1.0; n], noise_var: noise };
        let best = exhaustive_search(&p, &obj, u64::MAX).unwrap();
        // The reported rates are the true MMSE rates of the reported codewords.
        let w: Vec<&[C64]> = best.codewords.iter().map(|&k| cb.codewords[k].w.as_slice()).collect();
        let direct = mean_rates(&ch, &uavs, &w, &vec![1.0; n], noise).unwrap();
        for (a, b) in best.rates.iter().zip(&direct) {
            prop_assert!((a - b).abs() < 1e-9 * (1.0 + b.abs()));
        }
        let best_score = score(&obj, &direct);
        for chunk in picks.chunks_exact(n) {
            let combo: Vec<usize> = chunk.iter().map(|&x| x as usize % cb.len()).collect();
            let w: Vec<&[C64]> = combo.iter().map(|&k| cb.codewords[k].w.as_slice()).collect();
            let r = mean_rates(&ch, &uavs, &w, &vec![1.0; n], noise).unwrap();
            prop_assert!(score(&obj, &r) <= best_score + 1e-9 * (1.0 + best_score.abs()));
        }
    }

    #[test]
    fn bounds_are_ordered(seed in any::<u64>(), n in 1usize..5, noise in 0.01f64..3.0, picks in proptest::collection::vec(0usize..32, 4)) {
        let ch = random_channel(seed, 4, 3, 8, 4);
        let cb = Codebook::for_ports(4).unwrap();
        let uavs: Vec<usize> = (0..n).collect();
        let w: Vec<&[C64]> = picks[..n].iter().map(|&k| cb.codewords[k].w.as_slice()).collect();
        let powers = vec![1.0; n];
        let b = bounds::bounds(&ch, &uavs, &w, &powers, noise).unwrap();
        let tol = 1e-9;
        prop_assert!(b.sum_rate_mmse <= b.sum_rate_sic + tol);
        prop_assert!(b.sum_rate_sic <= b.interference_free_sum + tol);
        for (f, e) in b.interference_free.iter().zip(&b.eigen) {
            prop_assert!(f <= &(e + tol));
        }
        for (m, f) in b.mmse_rates.iter().zip(&b.interference_free) {
            prop_assert!(m <= &(f + tol));
        }
    }
}

#[test]
fn result_does_not_depend_on_thread_count() {
    let ch = random_channel(11, 4, 6, 8, 4);
    let cb = Codebook::for_ports(4).unwrap();
    let p = SearchProblem {
        channel: &ch,
        codebook: &cb,
        uavs: vec![0, 1, 2],
        powers: vec![1.0; 3],
        noise_var: 0.3,
    };
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| exhaustive_search(&p, &Objective::MinRate, u64::MAX).unwrap())
    };
    assert_eq!(run(1), run(3));
}

#[test]
fn general_path_above_eight_uavs_matches_fused_kernel_results() {
    // Nine 2-port UAVs (4^9 combinations) go through the generic level update; the optimum must
    // still beat every combination that differs from it in one UAV's codeword.
    let ch = random_channel(5, 9, 2, 16, 2);
    let cb = Codebook::for_ports(2).unwrap();
    let uavs: Vec<usize> = (0..9).collect();
    let p = SearchProblem {
        channel: &ch,
        codebook: &cb,
        uavs: uavs.clone(),
        powers: vec![1.0; 9],
        noise_var: 0.2,
    };
    let best = exhaustive_search(&p, &Objective::SumRate, u64::MAX).unwrap();
    assert_eq!(best.combinations, 4u64.pow(9));
    let eval = |combo: &[usize]| -> f64 {
        let w: Vec<&[C64]> = combo
            .iter()
            .map(|&k| cb.codewords[k].w.as_slice())
            .collect();
        mean_rates(&ch, &uavs, &w, &[1.0; 9], 0.2)
            .unwrap()
            .iter()
            .sum()
    };
    let opt = eval(&best.codewords);
    assert!((opt - best.objective).abs() < 1e-9 * opt);
    for u in 0..9 {
        for c in 0..4 {
            let mut combo = best.codewords.clone();
            combo[u] = c;
            assert!(eval(&combo) <= opt + 1e-9);
        }
    }
}

#[test]
fn bad_inputs_are_errors() {
    let ch = random_channel(1, 2, 2, 8, 4);
    let cb = Codebook::for_ports(4).unwrap();
    let base = SearchProblem {
        channel: &ch,
        codebook: &cb,
        uavs: vec![0, 1],
        powers: vec![1.0; 2],
        noise_var: 1.0,
    };
    let bad = |p: SearchProblem, o: Objective| exhaustive_search(&p, &o, u64::MAX).is_err();
    assert!(bad(
        SearchProblem {
            uavs: vec![0, 2],
            ..base.clone()
        },
        Objective::SumRate
    ));
    assert!(bad(
        SearchProblem {
            uavs: vec![1, 1],
            ..base.clone()
        },
        Objective::SumRate
    ));
    assert!(bad(
        SearchProblem {
            noise_var: -1.0,
            ..base.clone()
        },
        Objective::SumRate
    ));
    assert!(bad(
        SearchProblem {
            noise_var: f64::NAN,
            ..base.clone()
        },
        Objective::SumRate
    ));
    assert!(bad(
        base.clone(),
        Objective::MinMaxLatency {
            bits: vec![1.0],
            bandwidth_hz: 1e6
        }
    ));
    assert!(bad(
        base.clone(),
        Objective::MinMaxLatency {
            bits: vec![1.0, -1.0],
            bandwidth_hz: 1e6
        }
    ));
    let cb8 = Codebook::for_ports(8).unwrap();
    assert!(bad(
        SearchProblem {
            codebook: &cb8,
            ..base.clone()
        },
        Objective::SumRate
    ));
    assert!(exhaustive_search(&base, &Objective::SumRate, 100).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// The candidate scorer is the same max latency as the general MMSE evaluation, whatever the
    /// order in which combinations (and so its column cache) are visited.
    #[test]
    fn latency_scorer_equals_evaluate_precoders(
        seed in any::<u64>(), n in 1usize..5, res in 1usize..12, noise in 0.01f64..2.0,
        picks in proptest::collection::vec(0usize..32, 4 * 6),
    ) {
        use bhu_link::policy::{evaluate_precoders, LatencyScorer};
        let ch = random_channel(seed, 4, res, 8, 4);
        let cb = Codebook::for_ports(4).unwrap();
        let uavs: Vec<usize> = (0..n).map(|i| (seed as usize + i) % 4).collect();
        let bits: Vec<f64> = (0..n).map(|i| 2e5 * (1.0 + i as f64)).collect();
        let mut scorer = LatencyScorer::new(&ch, &cb, &uavs, &bits, noise, 1.08e6).unwrap();
        for combo in picks.chunks(4) {
            let cw = &combo[..n];
            let fast = scorer.max_latency_s(cw).unwrap();
            let slow = evaluate_precoders(&ch, &cb, &uavs, cw, &bits, noise, 1.08e6)
                .unwrap()
                .max_latency_s();
            prop_assert!((fast - slow).abs() <= 1e-9 * slow.abs().max(1e-12), "{fast} vs {slow}");
        }
    }
}

#[test]
fn latency_scorer_rejects_bad_input() {
    use bhu_link::policy::LatencyScorer;
    let ch = random_channel(1, 4, 3, 8, 4);
    let cb = Codebook::for_ports(4).unwrap();
    assert!(LatencyScorer::new(&ch, &cb, &[], &[], 1.0, 1e6).is_err());
    assert!(LatencyScorer::new(&ch, &cb, &[0, 0], &[1.0, 1.0], 1.0, 1e6).is_err());
    assert!(LatencyScorer::new(&ch, &cb, &[4], &[1.0], 1.0, 1e6).is_err());
    assert!(LatencyScorer::new(&ch, &cb, &[0], &[1.0], f64::NAN, 1e6).is_err());
    let mut s = LatencyScorer::new(&ch, &cb, &[0, 1], &[1.0, 1.0], 1.0, 1e6).unwrap();
    assert!(s.max_latency_s(&[0]).is_err());
    assert!(s.max_latency_s(&[0, 32]).is_err());
}
