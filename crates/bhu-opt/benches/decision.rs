//! Criterion benchmarks of one frame's decision (`cargo bench -p bhu-opt --bench decision`), on
//! the optimizer's default link (4 UAVs, 72 subcarriers, CSI of one symbol, 32 codewords) and the
//! default networks:
//!
//! - `q_forward`: the Q-network over the 255 joint actions for one state (the decision's host
//!   copy of θ_Q; `q_forward_burn`: through burn, training's path);
//! - `ddim_precoders`: D = 10 DDIM steps of the denoiser for one action, a batch of
//!   `ddim_candidates` = 16 samples, each projected to codewords and the lowest-latency one kept
//!   (what the agent runs instead of the search); `ddim_single`: one sample, no evaluation;
//!   `ddim_k64_d4`, `ddim_k96_d3`, `ddim_k96_d1`: the frontier's settings; each `…_burn` twin
//!   runs the same decision through burn's chain instead of the host copy;
//! - `score_candidate`: the max latency of one candidate with a fresh `LatencyScorer` (its
//!   columns and one Gram/LDLᴴ pass); `score_candidate_cached_columns`: a later candidate whose
//!   codewords' columns are already computed (the Gram/LDLᴴ pass alone);
//! - `evaluate_precoders`: the same through the general MMSE evaluation (rates, SINR, latencies);
//! - `search_4_uavs`: the exact joint min-max-latency search of the same 4-UAV action
//!   (32⁴ = 1,048,576 combinations), the search-based labels' cost per decision;
//! - `labels_all_actions`: all 255 actions' exact searches of one frame (the oracle's cost).
//!
//! The timing does not depend on the weights, so the networks are freshly seeded.

use std::hint::black_box;
use std::time::Duration;

use bhu_link::search::{exhaustive_search, Objective, SearchProblem};
use bhu_opt::agent::{Agent, AgentConfig};
use bhu_opt::env::{exact_labels, EnvConfig, Environment};
use bhu_opt::utility::testing::synthetic_table;
use burn::tensor::Device;
use criterion::{criterion_group, criterion_main, Criterion};

fn decision(c: &mut Criterion) {
    let table = synthetic_table(4, vec![0.05, 0.15, 0.25], 1, 1, 0);
    let env = Environment::new(table, EnvConfig::default(), &[0], &mut |_, _| {}).expect("env");
    let agent = Agent::new(&AgentConfig::default(), &env, &Device::flex()).expect("agent");
    let full = env.space.len() - 1;
    let state = env.frames[0].state(4);
    let mut g = c.benchmark_group("decision");
    g.sample_size(20).measurement_time(Duration::from_secs(4));
    g.bench_function("q_forward", |b| b.iter(|| black_box(agent.greedy(&state))));
    g.bench_function("q_forward_burn", |b| {
        b.iter(|| black_box(agent.greedy_burn(&state)))
    });
    g.bench_function("ddim_precoders", |b| {
        b.iter(|| black_box(agent.precoders(&env, 0, full, 0)))
    });
    g.bench_function("ddim_precoders_burn", |b| {
        b.iter(|| black_box(agent.precoders_burn(&env, 0, full, 0)))
    });
    for (k, d) in [(64, 4), (96, 3), (96, 1)] {
        let mut a = Agent::new(&AgentConfig::default(), &env, &Device::flex()).expect("agent");
        a.set_sampling(Some(k), Some(d)).expect("sampling");
        g.bench_function(format!("ddim_k{k}_d{d}"), |b| {
            b.iter(|| black_box(a.precoders(&env, 0, full, 0)))
        });
        g.bench_function(format!("ddim_k{k}_d{d}_burn"), |b| {
            b.iter(|| black_box(a.precoders_burn(&env, 0, full, 0)))
        });
    }
    g.bench_function("ddim_single", |b| {
        b.iter(|| black_box(agent.precoders_with(&env, 0, full, 0, 1)))
    });
    let cw = agent.precoders_with(&env, 0, full, 0, 1);
    g.bench_function("score_candidate", |b| {
        b.iter(|| {
            // A fresh scorer: the selected UAVs' columns plus one Gram/LDLᴴ pass.
            let mut scorer = env.latency_scorer(0, full).expect("scorer");
            black_box(scorer.max_latency_s(&cw).expect("score"))
        })
    });
    let mut warm = env.latency_scorer(0, full).expect("scorer");
    warm.max_latency_s(&cw).expect("score");
    g.bench_function("score_candidate_cached_columns", |b| {
        b.iter(|| black_box(warm.max_latency_s(&cw).expect("score")))
    });
    g.bench_function("evaluate_precoders", |b| {
        b.iter(|| black_box(env.step(0, full, &cw).expect("step")))
    });
    let fr = &env.frames[0];
    let problem = SearchProblem {
        channel: &fr.channel,
        codebook: &env.codebook,
        uavs: vec![0, 1, 2, 3],
        powers: vec![1.0; 4],
        noise_var: env.noise_var,
    };
    let objective = Objective::MinMaxLatency {
        bits: env.action_bits(0, full).expect("bits"),
        bandwidth_hz: env.bandwidth_hz,
    };
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    g.bench_function("search_4_uavs", |b| {
        b.iter(|| black_box(exhaustive_search(&problem, &objective, u64::MAX).expect("search")))
    });
    g.bench_function("labels_all_actions", |b| {
        b.iter(|| {
            black_box(
                exact_labels(
                    &env.space,
                    &env.codebook,
                    &fr.channel,
                    &fr.bits,
                    env.noise_var,
                    env.bandwidth_hz,
                )
                .expect("labels"),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, decision);
criterion_main!(benches);
