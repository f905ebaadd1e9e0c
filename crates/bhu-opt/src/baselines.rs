//! The agent against the baselines on the same held-out frames.
//!
//! - `oracle`: every action with its exact-search precoders, the best reward of the frame (the
//!   reward's upper bound over actions and codewords);
//! - `all-kappa-max`: every UAV at the largest κ (0.25 by default) with the joint exact search;
//! - `per-uav-best`: every UAV at the largest κ with its own best codeword (single-user search,
//!   interference ignored);
//! - `best-fixed`: the one action with the best mean reward on the training frames (exact
//!   precoders), used on every frame — a strong, simple policy;
//! - `random`: a seeded uniformly random action with random codewords.
//!
//! Decision times are measured on this machine: the search baselines re-run their searches on
//! up to `timing_frames` frames (the oracle's cost is all actions' searches of a frame).

use std::time::Instant;

use rand::Rng;
use serde::Serialize;

use bhu_link::rng::stream;
use bhu_link::search::{best_single, exhaustive_search, Objective, SearchProblem};

use crate::agent::Agent;
use crate::env::{exact_labels, Environment, StepOutcome};
use crate::OptError;

/// Means over the frames of one policy (`bhu opt eval --json`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct PolicyStats {
    /// Mean reward.
    pub reward: f64,
    /// Mean weighted utility α·U_PQ + (1 − α)·U_IoU.
    pub utility: f64,
    /// Mean max latency, s.
    pub max_latency_s: f64,
    /// Mean over frames of the selected UAVs' mean post-MMSE SINR, dB.
    pub sinr_db: f64,
    /// Mean minimum rate of the selected UAVs, bit/s/Hz.
    pub min_rate_bps_hz: f64,
    /// Mean total rate, bit/s/Hz.
    pub total_rate_bps_hz: f64,
    /// Mean decision time per frame, ms.
    pub decision_ms: f64,
    /// Mean number of selected UAVs.
    pub uavs: f64,
    /// Per-frame minimum rates (for CDFs; not serialised).
    #[serde(skip)]
    pub min_rates: Vec<f64>,
    /// Per-frame total rates.
    #[serde(skip)]
    pub total_rates: Vec<f64>,
    /// Per-frame actions.
    #[serde(skip)]
    pub actions: Vec<usize>,
}

impl PolicyStats {
    fn push(&mut self, o: &StepOutcome, action: usize) {
        self.reward += o.reward;
        self.utility += o.utility;
        self.max_latency_s += o.link.max_latency_s();
        self.sinr_db += o.link.mean_sinr_db();
        self.min_rates.push(o.link.min_rate());
        self.total_rates.push(o.link.total_rate());
        self.uavs += o.link.uavs.len() as f64;
        self.actions.push(action);
    }

    fn finish(&mut self, frames: usize, decision_ms: f64) {
        let n = frames.max(1) as f64;
        self.reward /= n;
        self.utility /= n;
        self.max_latency_s /= n;
        self.sinr_db /= n;
        self.uavs /= n;
        self.min_rate_bps_hz = self.min_rates.iter().sum::<f64>() / n;
        self.total_rate_bps_hz = self.total_rates.iter().sum::<f64>() / n;
        self.decision_ms = decision_ms;
    }
}

/// DDIM against the exact search on the agent's actions.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PrecoderStats {
    /// Mean min-max latency of the DDIM precoders, s.
    pub ddim_objective: f64,
    /// Mean min-max latency of the exact search, s.
    pub search_objective: f64,
    /// Mean of search/DDIM latency per frame (1 = optimal).
    pub ddim_efficiency: f64,
    /// Fraction of frames where DDIM found the exact optimum's latency.
    pub ddim_optimal_fraction: f64,
    /// DDIM samples per decision (the best one is used).
    pub ddim_candidates: usize,
    /// Mean min-max latency of a single DDIM sample (the first candidate), s.
    pub ddim_single_objective: f64,
    /// Mean of search/single-sample latency per frame.
    pub ddim_single_efficiency: f64,
    /// Mean DDIM generation + projection (+ candidate evaluation) time, ms.
    pub ddim_ms: f64,
    /// Mean exact-search time of the same actions, ms.
    pub search_ms: f64,
}

/// The evaluation of `bhu opt eval`.
#[derive(Clone, Debug, Serialize)]
pub struct EvalReport {
    /// Held-out frames.
    pub frames: usize,
    /// λ.
    pub lambda: f64,
    /// α.
    pub alpha: f64,
    /// Per policy.
    pub policies: std::collections::BTreeMap<String, PolicyStats>,
    /// DDIM vs search.
    pub precoder: PrecoderStats,
    /// The best fixed action (from the training frames).
    pub best_fixed_action: usize,
}

/// Evaluates the agent and every baseline on `frames`; `best_fixed` is chosen on `train`.
pub fn evaluate(
    env: &Environment,
    agent: &Agent,
    frames: &[usize],
    train: &[usize],
    timing_frames: usize,
    seed: u64,
) -> Result<EvalReport, OptError> {
    if frames.is_empty() {
        return Err(OptError::Invalid("no held-out frame to evaluate".into()));
    }
    agent.check_env(env)?;
    let space = &env.space;
    let all: Vec<usize> = (0..space.uavs).collect();
    let top = space.kappas.len() - 1;
    let full = space.uniform(&all, top)?;
    let mut policies = std::collections::BTreeMap::new();
    // The best fixed action on the training frames.
    let mut best_fixed = (0, f64::NEG_INFINITY);
    for a in 0..space.len() {
        let mean = train
            .iter()
            .map(|&f| env.label_reward(f, a))
            .sum::<Result<f64, _>>()?
            / train.len().max(1) as f64;
        if mean > best_fixed.1 {
            best_fixed = (a, mean);
        }
    }
    let timed: Vec<usize> = frames.iter().copied().take(timing_frames.max(1)).collect();
    // Agent.
    let mut stats = PolicyStats::default();
    let mut prec = PrecoderStats::default();
    let mut ddim_time = 0.0;
    for (i, &f) in frames.iter().enumerate() {
        let t0 = Instant::now();
        let (a, cw) = agent.decide(env, f, 1_000_000 + i as u64);
        ddim_time += t0.elapsed().as_secs_f64();
        let o = env.step(f, a, &cw)?;
        let exact = env.step(f, a, &env.frames[f].labels[a].codewords)?;
        let (ld, ls) = (o.link.max_latency_s(), exact.link.max_latency_s());
        prec.ddim_objective += ld;
        prec.search_objective += ls;
        prec.ddim_efficiency += efficiency(ls, ld);
        let single = agent.precoders_with(env, f, a, 1_000_000 + i as u64, 1);
        let l1 = env.step(f, a, &single)?.link.max_latency_s();
        prec.ddim_single_objective += l1;
        prec.ddim_single_efficiency += efficiency(ls, l1);
        if ld <= ls * (1.0 + 1e-9) {
            prec.ddim_optimal_fraction += 1.0;
        }
        stats.push(&o, a);
    }
    let n = frames.len() as f64;
    stats.finish(frames.len(), 1e3 * ddim_time / n);
    // Search time of the agent's actions on the timed frames.
    let mut search_time = 0.0;
    for (&f, &a) in timed.iter().zip(&stats.actions) {
        search_time += time_search(env, f, a)?;
    }
    prec.ddim_objective /= n;
    prec.search_objective /= n;
    prec.ddim_efficiency /= n;
    prec.ddim_single_objective /= n;
    prec.ddim_single_efficiency /= n;
    prec.ddim_candidates = agent.config.ddim_candidates;
    prec.ddim_optimal_fraction /= n;
    // DDIM alone (without the Q-network) on the timed frames.
    let mut ddim_only = 0.0;
    for (&f, &a) in timed.iter().zip(&stats.actions) {
        let t0 = Instant::now();
        let _ = agent.precoders(env, f, a, 2_000_000 + f as u64);
        ddim_only += t0.elapsed().as_secs_f64();
    }
    prec.ddim_ms = 1e3 * ddim_only / timed.len() as f64;
    prec.search_ms = 1e3 * search_time / timed.len() as f64;
    policies.insert("agent".to_string(), stats);

    // Oracle.
    let mut stats = PolicyStats::default();
    for &f in frames {
        let (mut best, mut br) = (0, f64::NEG_INFINITY);
        for a in 0..space.len() {
            let r = env.label_reward(f, a)?;
            if r > br {
                best = a;
                br = r;
            }
        }
        stats.push(
            &env.step(f, best, &env.frames[f].labels[best].codewords)?,
            best,
        );
    }
    let mut oracle_time = 0.0;
    for &f in &timed {
        let fr = &env.frames[f];
        let t0 = Instant::now();
        exact_labels(
            space,
            &env.codebook,
            &fr.channel,
            &fr.bits,
            env.noise_var,
            env.bandwidth_hz,
        )?;
        oracle_time += t0.elapsed().as_secs_f64();
    }
    stats.finish(frames.len(), 1e3 * oracle_time / timed.len() as f64);
    policies.insert("oracle".to_string(), stats);

    // Fixed actions with exact precoders, and per-UAV best codewords.
    let fixed = |name: &str, action: usize| -> Result<(String, PolicyStats), OptError> {
        let mut stats = PolicyStats::default();
        for &f in frames {
            stats.push(
                &env.step(f, action, &env.frames[f].labels[action].codewords)?,
                action,
            );
        }
        let mut t = 0.0;
        for &f in &timed {
            t += time_search(env, f, action)?;
        }
        stats.finish(frames.len(), 1e3 * t / timed.len() as f64);
        Ok((name.to_string(), stats))
    };
    let (k, v) = fixed("all-kappa-max", full)?;
    policies.insert(k, v);
    let (k, v) = fixed("best-fixed", best_fixed.0)?;
    policies.insert(k, v);
    let mut stats = PolicyStats::default();
    for &f in frames {
        let fr = &env.frames[f];
        stats.push(&env.step(f, full, &fr.single_best)?, full);
    }
    let mut t = 0.0;
    for &f in &timed {
        let fr = &env.frames[f];
        let t0 = Instant::now();
        for u in 0..space.uavs {
            best_single(&fr.channel, &env.codebook, u, 1.0, env.noise_var)?;
        }
        t += t0.elapsed().as_secs_f64();
    }
    stats.finish(frames.len(), 1e3 * t / timed.len() as f64);
    policies.insert("per-uav-best".to_string(), stats);
    // Random.
    let mut stats = PolicyStats::default();
    let t0 = Instant::now();
    for &f in frames {
        let mut rng = stream(seed, "random-policy", &[f as u64]);
        let a = rng.gen_range(0..space.len());
        let n_sel = space.action(a)?.uavs.len();
        let cw: Vec<usize> = (0..n_sel)
            .map(|_| rng.gen_range(0..env.codebook.len()))
            .collect();
        stats.push(&env.step(f, a, &cw)?, a);
    }
    let rt = t0.elapsed().as_secs_f64();
    stats.finish(frames.len(), 1e3 * rt / n);
    policies.insert("random".to_string(), stats);
    Ok(EvalReport {
        frames: frames.len(),
        lambda: env.config.reward.lambda,
        alpha: env.config.reward.alpha,
        policies,
        precoder: prec,
        best_fixed_action: best_fixed.0,
    })
}

/// search/DDIM latency of one frame, at most 1 (the search is optimal).
pub fn efficiency(search_s: f64, ddim_s: f64) -> f64 {
    if ddim_s > 0.0 {
        (search_s / ddim_s).min(1.0)
    } else {
        1.0
    }
}

/// Wall time of the exact min-max-latency search of one action on one frame, s.
fn time_search(env: &Environment, frame: usize, action: usize) -> Result<f64, OptError> {
    let a = env.space.action(action)?;
    let fr = &env.frames[frame];
    let bits = env.action_bits(frame, action)?;
    let problem = SearchProblem {
        channel: &fr.channel,
        codebook: &env.codebook,
        uavs: a.uavs.clone(),
        powers: vec![1.0; a.uavs.len()],
        noise_var: env.noise_var,
    };
    let t0 = Instant::now();
    exhaustive_search(
        &problem,
        &Objective::MinMaxLatency {
            bits,
            bandwidth_hz: env.bandwidth_hz,
        },
        u64::MAX,
    )?;
    Ok(t0.elapsed().as_secs_f64())
}
