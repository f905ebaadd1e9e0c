//! Algorithm 1: the DDIM-based DRL optimizer.
//!
//! Each training step t on a frame with state S_t:
//! 1. the Q-network θ_Q scores every joint (UAV subset, κ-vector) action; ε-greedy picks A_U, A_κ;
//! 2. precoders: the exact joint search for that action (cached per frame, [`crate::env`]) is the
//!    label w₀; θ_d takes one step on eq. `Difussion loss`, ‖ŵ₀(w_τ, τ, c) − w₀‖², over a replay
//!    mini-batch with τ ~ U{1..T} and w_τ from eq. `noised precoding`;
//! 3. DDIM (η = 0, D steps, eq. `DDIM trajectory`) generates w̄₀ for (S_t, A), which is unflattened
//!    and projected per selected UAV to the Type-I codeword maximising |w̄ᴴc|. `ddim_candidates`
//!    samples are drawn in one batch and the one with the lowest max latency on the frame's CSI
//!    is kept (best-of-K, as GDMOPT-style generative optimisers sample several solutions and
//!    keep the best: the BS has the CSI, and scoring K candidates costs µs, not the |P|ⁿ search);
//! 4. the reward of eq. `reward` with those codewords; θ_Q takes one step on
//!    eq. `loss_fucntion_DRL`, ½(Q(S, A) − R)², over a replay mini-batch (γ = 0: the paper's
//!    one-step target; γ > 0 adds γ·max Q_target(S') of the next frame).
//!
//! Precoder vectors: w₀ = √P·[Re W_u; Im W_u] for every UAV u in order (zeros and a zero loss mask
//! for unselected UAVs), P ports, so entries are O(1).
//! Condition c: [a_u]_u ⊕ one-hot(κ_u)_u, plus the channel part of the state by default (the
//! paper's c has no channel; `condition = "action"` reproduces it).
//!
//! Without search labels (`precoder_labels = "critic"`, GDMOPT's way): no exact search is used; a
//! critic C(c, w) learns the latency term −L/L_unit of the precoders actually sent, and θ_d is
//! trained to maximise C(c, w̄₀) through the whole D-step DDIM chain (backpropagated), plus a small
//! penalty keeping each UAV's ‖w̄_u‖ near 1.
//!
//! Randomness: every draw is a pure function of (seed, purpose, step), so `--resume` replays
//! exactly the steps an uninterrupted run would take (the replay buffer and the optimiser states
//! are checkpointed with the weights).

use std::path::{Path, PathBuf};

use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams, ModuleOptimizer, OptimizerRecord};
use burn::tensor::{Device, Int, Tensor, TensorData};
use rand::seq::SliceRandom;
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use bhu_link::codebook::Codebook;
use bhu_link::rng::stream;
use bhu_link::C64;
use bhu_perception::checkpoint::{load_safetensors, renumber_params, save_safetensors};

use crate::action::ActionSpace;
use crate::ddim::{BetaSchedule, Schedule};
use crate::env::{EnvConfig, Environment};
use crate::nets::{time_embedding, Critic, Denoiser, HostDenoiser, HostMlp, NetsConfig, QNet};
use crate::{io_err, OptError};

/// What conditions the denoiser.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Condition {
    /// The action and the channel features (default).
    #[default]
    Channel,
    /// The action only (the paper's c = (A_U, A_κ)).
    Action,
}

/// Where the denoiser's training signal comes from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum PrecoderLabels {
    /// The exact joint search's codewords (Algorithm 1). Default.
    #[default]
    Search,
    /// No labels: a critic of the generated precoders (GDMOPT).
    Critic,
}

/// The agent's hyper-parameters (`[agent]`); every field has a default.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AgentConfig {
    /// Training steps (frames). Default 20000.
    pub steps: usize,
    /// Replay mini-batch size. Default 64.
    pub batch_size: usize,
    /// Replay capacity (oldest entries dropped). Default 20000.
    pub replay_capacity: usize,
    /// AdamW learning rate of θ_Q. Default 1e-3.
    pub q_learning_rate: f64,
    /// AdamW learning rate of θ_d (and the critic). Default 1e-3.
    pub denoiser_learning_rate: f64,
    /// Denoiser (or critic) updates per environment step, each on its own replay mini-batch.
    /// Default 1 (Algorithm 1).
    pub denoiser_updates: usize,
    /// The first steps of `steps` train θ_d alone on the exact-search labels of random
    /// (training frame, action) pairs, before Algorithm 1 starts (ε decays from there). Early
    /// rewards then come from trained precoders rather than from noise, and the replay holds no
    /// stale latencies of the untrained generator. Needs `precoder_labels = "search"`. Default 0.
    pub denoiser_warmup_steps: usize,
    /// ε at step 0. Default 1.
    pub epsilon_start: f64,
    /// ε after `epsilon_decay_steps` (linear decay). Default 0.05.
    pub epsilon_end: f64,
    /// Steps of the ε decay. Default 10000.
    pub epsilon_decay_steps: usize,
    /// Discount γ (0 = the paper's one-step target). Default 0.
    pub gamma: f64,
    /// Target-network refresh period in steps when γ > 0 (0 = use θ_Q itself). Default 200.
    pub target_update_every: usize,
    /// Diffusion steps T. Default 100.
    pub diffusion_steps: usize,
    /// DDIM steps D ≪ T. Default 10.
    pub ddim_steps: usize,
    /// DDIM samples drawn per decision (one batch, seeded noise rows). Each is projected to
    /// codewords, and the one with the lowest max latency on the frame's CSI is used, as the BS
    /// can evaluate eq. `transmission data1` for a handful of candidates at µs cost (the search
    /// evaluates all |P|ⁿ). 1 = a single sample. Default 16.
    pub ddim_candidates: usize,
    /// β schedule. Default linear 1e-4 … 0.02.
    pub schedule: BetaSchedule,
    /// Denoiser condition. Default `channel`.
    pub condition: Condition,
    /// Denoiser training signal. Default `search`.
    pub precoder_labels: PrecoderLabels,
    /// Network sizes.
    pub nets: NetsConfig,
    /// Checkpoint period, steps. Default 500.
    pub checkpoint_every: usize,
    /// Row period of metrics.csv, steps. Default 50.
    pub log_every: usize,
    /// Seed. Default 0.
    pub seed: u64,
}

impl Default for AgentConfig {
    fn default() -> Self {
        Self {
            steps: 20000,
            batch_size: 64,
            replay_capacity: 20000,
            q_learning_rate: 1e-3,
            denoiser_learning_rate: 1e-3,
            denoiser_updates: 1,
            denoiser_warmup_steps: 0,
            epsilon_start: 1.0,
            epsilon_end: 0.05,
            epsilon_decay_steps: 10000,
            gamma: 0.0,
            target_update_every: 200,
            diffusion_steps: 100,
            ddim_steps: 10,
            ddim_candidates: 16,
            schedule: BetaSchedule::default(),
            condition: Condition::Channel,
            precoder_labels: PrecoderLabels::Search,
            nets: NetsConfig::default(),
            checkpoint_every: 500,
            log_every: 50,
            seed: 0,
        }
    }
}

impl AgentConfig {
    /// Ranges of every field.
    pub fn validate(&self) -> Result<(), OptError> {
        let bad = |m: String| Err(OptError::Invalid(format!("agent.{m}")));
        if self.steps == 0 || self.steps > 100_000_000 {
            return bad(format!("steps must be in 1..=1e8, got {}", self.steps));
        }
        if self.batch_size == 0 || self.batch_size > 65536 {
            return bad(format!(
                "batch_size must be in 1..=65536, got {}",
                self.batch_size
            ));
        }
        if self.replay_capacity < self.batch_size || self.replay_capacity > 10_000_000 {
            return bad(format!(
                "replay_capacity must be in batch_size..=1e7, got {}",
                self.replay_capacity
            ));
        }
        for (n, v) in [
            ("q_learning_rate", self.q_learning_rate),
            ("denoiser_learning_rate", self.denoiser_learning_rate),
        ] {
            if !(v.is_finite() && v > 0.0 && v < 1.0) {
                return bad(format!("{n} must be in (0, 1), got {v}"));
            }
        }
        if !((0.0..=1.0).contains(&self.epsilon_start) && (0.0..=1.0).contains(&self.epsilon_end)) {
            return bad("epsilon_start and epsilon_end must be in [0, 1]".into());
        }
        if !(0.0..1.0).contains(&self.gamma) {
            return bad(format!("gamma must be in [0, 1), got {}", self.gamma));
        }
        if self.ddim_steps == 0 || self.ddim_steps > self.diffusion_steps {
            return bad(format!(
                "ddim_steps must be in 1..=diffusion_steps ({}), got {}",
                self.diffusion_steps, self.ddim_steps
            ));
        }
        if self.ddim_candidates == 0 || self.ddim_candidates > 1024 {
            return bad(format!(
                "ddim_candidates must be in 1..=1024, got {}",
                self.ddim_candidates
            ));
        }
        if self.denoiser_updates == 0 || self.denoiser_updates > 1000 {
            return bad(format!(
                "denoiser_updates must be in 1..=1000, got {}",
                self.denoiser_updates
            ));
        }
        if self.denoiser_warmup_steps >= self.steps {
            return bad(format!(
                "denoiser_warmup_steps ({}) must be below steps ({})",
                self.denoiser_warmup_steps, self.steps
            ));
        }
        if self.denoiser_warmup_steps > 0 && self.precoder_labels != PrecoderLabels::Search {
            return bad(
                "denoiser_warmup_steps trains on search labels: it needs precoder_labels = \"search\""
                    .into(),
            );
        }
        if self.checkpoint_every == 0 || self.log_every == 0 {
            return bad("checkpoint_every and log_every must be ≥ 1".into());
        }
        self.nets.validate()?;
        Schedule::new(&self.schedule, self.diffusion_steps)?;
        Ok(())
    }

    /// ε at a step.
    pub fn epsilon(&self, step: usize) -> f64 {
        if self.epsilon_decay_steps == 0 {
            return self.epsilon_end;
        }
        let f = (step as f64 / self.epsilon_decay_steps as f64).min(1.0);
        self.epsilon_start + (self.epsilon_end - self.epsilon_start) * f
    }
}

/// The whole optimizer configuration file: `[env]` and `[agent]`, and the held-out split.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OptConfig {
    /// Fraction of the utility table's scenes the agent trains on (the rest is held out for
    /// `bhu opt eval`). Default 0.7.
    pub train_fraction: f64,
    /// The environment.
    pub env: EnvConfig,
    /// The agent.
    pub agent: AgentConfig,
}

impl Default for OptConfig {
    fn default() -> Self {
        Self {
            train_fraction: 0.7,
            env: EnvConfig::default(),
            agent: AgentConfig::default(),
        }
    }
}

impl OptConfig {
    /// Reads a TOML file (unknown keys are errors).
    pub fn from_file(path: &Path) -> Result<Self, OptError> {
        let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
        let cfg: OptConfig = toml::from_str(&text).map_err(|e| io_err(path, e))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Every part's ranges.
    pub fn validate(&self) -> Result<(), OptError> {
        if !(self.train_fraction > 0.0 && self.train_fraction < 1.0) {
            return Err(OptError::Invalid(format!(
                "train_fraction must be in (0, 1), got {}",
                self.train_fraction
            )));
        }
        self.env.validate()?;
        self.agent.validate()
    }

    /// TOML text.
    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).unwrap_or_default()
    }

    /// Train and held-out rows of a table: whole scenes, the first ⌈f·scenes⌉ for training.
    pub fn split_rows(
        &self,
        table: &crate::utility::UtilityTable,
    ) -> Result<(Vec<usize>, Vec<usize>), OptError> {
        let mut scenes: Vec<&str> = Vec::new();
        for s in &table.index.sequences {
            if !scenes.contains(&s.scene.as_str()) {
                scenes.push(&s.scene);
            }
        }
        if scenes.len() < 2 {
            return Err(OptError::Invalid(format!(
                "the utility table has {} scene(s); training and held-out evaluation need at least 2",
                scenes.len()
            )));
        }
        let n_train = ((self.train_fraction * scenes.len() as f64).ceil() as usize)
            .clamp(1, scenes.len() - 1);
        let train_scenes = &scenes[..n_train];
        let (mut train, mut test) = (Vec::new(), Vec::new());
        for (i, s) in table.index.sequences.iter().enumerate() {
            if train_scenes.contains(&s.scene.as_str()) {
                train.push(i);
            } else {
                test.push(i);
            }
        }
        Ok((train, test))
    }
}

/// One replay entry.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Transition {
    /// Frame of the environment.
    pub frame: usize,
    /// Action index.
    pub action: usize,
    /// Reward.
    pub reward: f64,
    /// The codewords sent (per selected UAV).
    pub codewords: Vec<usize>,
    /// L/L_unit of those codewords.
    pub latency_units: f64,
}

/// What a checkpoint records besides weights and optimiser states.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentState {
    /// Steps done.
    pub step: usize,
    /// The replay buffer (oldest first).
    pub replay: Vec<Transition>,
    /// Sizes that must match when the checkpoint is loaded.
    pub dims: AgentDims,
}

/// Network input / output sizes, stored with the weights.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AgentDims {
    /// State vector size.
    pub state: usize,
    /// Condition size.
    pub condition: usize,
    /// Precoder vector size U·2P.
    pub precoder: usize,
    /// Actions.
    pub actions: usize,
    /// The utility table's perception checkpoint hash.
    pub utility_checkpoint_sha256: String,
}

/// The trained networks and what they need to decide.
pub struct Agent {
    /// θ_Q.
    pub q: QNet,
    /// θ_d.
    pub denoiser: Denoiser,
    /// The critic (label-free variant).
    pub critic: Critic,
    /// The schedule.
    pub schedule: Schedule,
    /// Configuration.
    pub config: AgentConfig,
    /// Sizes.
    pub dims: AgentDims,
    /// Device.
    pub device: Device,
    /// Host copies of θ_Q and θ_d for decisions, built on first use; training drops them
    /// whenever it changes the weights ([`Agent::weights_changed`]).
    host: std::sync::OnceLock<HostNets>,
}

/// Host (non-burn) copies of θ_Q and θ_d: a decision's batches are small, so burn's per-op
/// overhead would dominate; these run the same layers as plain single-threaded GEMMs.
#[derive(Clone, Debug, PartialEq)]
pub struct HostNets {
    /// θ_Q.
    pub q: HostMlp,
    /// θ_d.
    pub denoiser: HostDenoiser,
}

/// One row of metrics.csv.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrainRow {
    /// Step.
    pub step: usize,
    /// ε.
    pub epsilon: f64,
    /// Mean reward of the window.
    pub reward: f64,
    /// Mean max latency of the window, s.
    pub max_latency_s: f64,
    /// Mean weighted utility of the window.
    pub utility: f64,
    /// Mean Q loss.
    pub q_loss: f64,
    /// Mean denoiser (or critic-actor) loss.
    pub denoiser_loss: f64,
}

/// Run folder layout.
pub struct RunPaths {
    /// The folder.
    pub dir: PathBuf,
}

impl RunPaths {
    /// `config.toml`.
    pub fn config(&self) -> PathBuf {
        self.dir.join("config.toml")
    }
    /// `state.json`.
    pub fn state(&self) -> PathBuf {
        self.dir.join("state.json")
    }
    /// `metrics.csv`.
    pub fn metrics(&self) -> PathBuf {
        self.dir.join("metrics.csv")
    }
    fn weights(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.safetensors"))
    }
    fn optim(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.optim.bpk"))
    }
}

/// Condition vector of an action on a frame.
pub fn condition(env: &Environment, frame: usize, action: usize, cond: Condition) -> Vec<f32> {
    let space = &env.space;
    let a = space.action(action).expect("valid action");
    let (u, k) = (space.uavs, space.kappas.len());
    let mut c = vec![0f32; u + u * k];
    for (&uav, &l) in a.uavs.iter().zip(&a.levels) {
        c[uav] = 1.0;
        c[u + uav * k + l] = 1.0;
    }
    if cond == Condition::Channel {
        c.extend_from_slice(&env.frames[frame].channel_features);
    }
    c
}

/// Condition size of an environment.
pub fn condition_dim(env: &Environment, cond: Condition) -> usize {
    let (u, k) = (env.space.uavs, env.space.kappas.len());
    u + u * k
        + if cond == Condition::Channel {
            env.channel_dim()
        } else {
            0
        }
}

/// w₀ of codewords (module doc) and its mask.
pub fn precoder_vector(
    space: &ActionSpace,
    codebook: &Codebook,
    uavs: &[usize],
    codewords: &[usize],
) -> (Vec<f32>, Vec<f32>) {
    let p = codebook.ports();
    let scale = (p as f64).sqrt();
    let mut w = vec![0f32; space.uavs * 2 * p];
    let mut mask = vec![0f32; space.uavs * 2 * p];
    for (&u, &c) in uavs.iter().zip(codewords) {
        for (i, x) in codebook.codewords[c].w.iter().enumerate() {
            w[u * 2 * p + i] = (x.re * scale) as f32;
            w[u * 2 * p + p + i] = (x.im * scale) as f32;
        }
        mask[u * 2 * p..(u + 1) * 2 * p]
            .iter_mut()
            .for_each(|m| *m = 1.0);
    }
    (w, mask)
}

/// Unflattens w̄₀ and projects every selected UAV's part to the codeword maximising |w̄ᴴc|.
pub fn project(codebook: &Codebook, w: &[f32], uavs: &[usize]) -> Vec<usize> {
    let p = codebook.ports();
    uavs.iter()
        .map(|&u| {
            let v: Vec<C64> = (0..p)
                .map(|i| C64::new(w[u * 2 * p + i] as f64, w[u * 2 * p + p + i] as f64))
                .collect();
            // |w̄ᴴc|² first (no hypot per codeword); |·| (what decides, first on ties) only for
            // the codewords within rounding of the largest, so the choice is the same.
            let ips: Vec<C64> = codebook
                .codewords
                .iter()
                .map(|c| v.iter().zip(&c.w).map(|(a, b)| a.conj() * b).sum())
                .collect();
            let top = ips
                .iter()
                .map(|ip| ip.norm_sqr())
                .fold(f64::NEG_INFINITY, |m, x| if x > m { x } else { m });
            let near = top * (1.0 - 1e-9);
            let mut best = (0usize, f64::NEG_INFINITY);
            for (ci, ip) in ips.iter().enumerate() {
                if ip.norm_sqr() >= near && ip.norm() > best.1 {
                    best = (ci, ip.norm());
                }
            }
            best.0
        })
        .collect()
}

/// Each `[dim]` row of `w` (DDIM samples) projected to the action's codewords.
fn project_samples(env: &Environment, action: usize, w: &[f32], dim: usize) -> Vec<Vec<usize>> {
    let a = env.space.action(action).expect("valid action");
    w.chunks(dim)
        .map(|sample| project(&env.codebook, sample, &a.uavs))
        .collect()
}

fn tensor2(v: Vec<f32>, rows: usize, cols: usize, device: &Device) -> Tensor<2> {
    Tensor::from_data(TensorData::new(v, [rows, cols]), device)
}

fn to_vec(t: Tensor<2>) -> Vec<f32> {
    t.into_data().try_into_vec::<f32>().unwrap_or_default()
}

fn adamw() -> ModuleOptimizer {
    AdamWConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(0.0)
        .init()
}

/// One optimiser step of `module` down the gradient of the scalar `loss`; returns the loss value.
fn descend<M: Module>(
    opt: &mut ModuleOptimizer,
    learning_rate: f64,
    module: &mut M,
    loss: Tensor<1>,
) -> f64 {
    let value = loss.clone().into_scalar::<f32>() as f64;
    let grads = GradientsParams::from_grads(loss.backward(), &*module);
    *module = opt.step(learning_rate, module.clone(), grads);
    value
}

impl Agent {
    /// Fresh seeded networks for an environment.
    pub fn new(config: &AgentConfig, env: &Environment, device: &Device) -> Result<Self, OptError> {
        config.validate()?;
        let dims = AgentDims {
            state: env.state_dim(),
            condition: condition_dim(env, config.condition),
            precoder: env.space.uavs * 2 * env.codebook.ports(),
            actions: env.space.len(),
            utility_checkpoint_sha256: env.utility.index.checkpoint_sha256.clone(),
        };
        Self::with_dims(config, dims, device)
    }

    fn with_dims(config: &AgentConfig, dims: AgentDims, device: &Device) -> Result<Self, OptError> {
        let mut rng = stream(config.seed, "agent-init", &[]);
        let nets = &config.nets;
        Ok(Agent {
            q: renumber_params(QNet::new(dims.state, dims.actions, nets, &mut rng, device)),
            denoiser: renumber_params(Denoiser::new(
                dims.precoder,
                dims.condition,
                nets,
                &mut rng,
                device,
            )),
            critic: renumber_params(Critic::new(
                dims.precoder,
                dims.condition,
                nets,
                &mut rng,
                device,
            )),
            schedule: Schedule::new(&config.schedule, config.diffusion_steps)?,
            config: config.clone(),
            dims,
            device: device.clone(),
            host: std::sync::OnceLock::new(),
        })
    }

    /// The host copies of the networks (built from the current weights on first use).
    pub fn host(&self) -> &HostNets {
        self.host.get_or_init(|| HostNets {
            q: HostMlp::from_mlp(&self.q.mlp),
            denoiser: HostDenoiser::from_denoiser(
                &self.denoiser,
                self.dims.precoder,
                self.config.nets.time_embedding,
            ),
        })
    }

    /// Drops the host copies: call after changing `q` or `denoiser` in place.
    pub fn weights_changed(&mut self) {
        self.host = std::sync::OnceLock::new();
    }

    /// Q-values of a batch of states `[B, actions]` (the host copy of θ_Q).
    pub fn q_values(&self, states: &[Vec<f32>]) -> Vec<Vec<f32>> {
        let b = states.len();
        let flat: Vec<f32> = states.iter().flatten().copied().collect();
        let q = self.host().q.forward(&flat, b);
        q.chunks(self.dims.actions).map(|c| c.to_vec()).collect()
    }

    /// [`Agent::q_values`] through burn (training's path).
    pub fn q_values_burn(&self, states: &[Vec<f32>]) -> Vec<Vec<f32>> {
        let b = states.len();
        let flat: Vec<f32> = states.iter().flatten().copied().collect();
        let q = to_vec(
            self.q
                .forward(tensor2(flat, b, self.dims.state, &self.device)),
        );
        q.chunks(self.dims.actions).map(|c| c.to_vec()).collect()
    }

    /// The greedy action of a state.
    pub fn greedy(&self, state: &[f32]) -> usize {
        argmax(&self.q_values(&[state.to_vec()])[0])
    }

    /// [`Agent::greedy`] through burn (training's path).
    pub fn greedy_burn(&self, state: &[f32]) -> usize {
        argmax(&self.q_values_burn(&[state.to_vec()])[0])
    }

    /// DDIM generation (η = 0) of w̄₀ for a batch of conditions from noise `w_t` `[B, dim]`.
    pub fn generate(&self, conds: &[Vec<f32>], w_t: Vec<f32>) -> Vec<f32> {
        let b = conds.len();
        let flat: Vec<f32> = conds.iter().flatten().copied().collect();
        let c = tensor2(flat, b, self.dims.condition, &self.device);
        let w = tensor2(w_t, b, self.dims.precoder, &self.device);
        to_vec(self.sample_chain(w, c))
    }

    /// The D-step chain on tensors (differentiable when the modules are on an autodiff device).
    fn sample_chain(&self, mut w: Tensor<2>, c: Tensor<2>) -> Tensor<2> {
        let taus = self
            .schedule
            .ddim_taus(self.config.ddim_steps)
            .expect("validated D");
        let b = w.dims()[0];
        let te = self.config.nets.time_embedding;
        // One condition row for the whole batch (the candidates of one decision): its term is
        // computed once and broadcast.
        let cterm = if c.dims()[0] == 1 && b > 1 {
            let t = self.denoiser.condition_term(c);
            let h = t.dims()[1];
            t.expand([b, h])
        } else {
            self.denoiser.condition_term(c)
        };
        for i in (0..taus.len()).rev() {
            let (tau, prev) = (taus[i], if i == 0 { 0 } else { taus[i - 1] });
            let emb = tensor2(
                time_embedding(&vec![tau; b], self.schedule.steps, te),
                b,
                te,
                &self.device,
            );
            let hat = self
                .denoiser
                .forward_conditioned(w.clone(), emb, cterm.clone());
            let (c0, ct) = self
                .schedule
                .ddim_coefficients(tau, prev)
                .expect("valid step");
            w = hat * c0 + w * ct;
        }
        w
    }

    /// The D-step chain (eq. `DDIM trajectory`, η = 0) of `rows` samples w_t `[rows, dim]`
    /// sharing one condition row, on the host copy of θ_d: equal to [`Agent::generate`] up to
    /// float rounding. c·W_c + b is computed once per chain, emb(τ)·W_emb once per step.
    pub fn generate_host(&self, cond: &[f32], mut w: Vec<f32>, rows: usize) -> Vec<f32> {
        let host = &self.host().denoiser;
        let taus = self
            .schedule
            .ddim_taus(self.config.ddim_steps)
            .expect("validated D");
        let cterm = host.condition_term(cond);
        for i in (0..taus.len()).rev() {
            let (tau, prev) = (taus[i], if i == 0 { 0 } else { taus[i - 1] });
            let emb = time_embedding(&[tau], self.schedule.steps, self.config.nets.time_embedding);
            let hat = host.forward_stepped(&w, rows, &host.step_term(&cterm, &emb));
            let (c0, ct) = self
                .schedule
                .ddim_coefficients(tau, prev)
                .expect("valid step");
            // The f32 scalars burn's `hat * c0 + w * ct` uses.
            let (c0, ct) = (c0 as f32, ct as f32);
            for (x, h) in w.iter_mut().zip(&hat) {
                *x = h * c0 + *x * ct;
            }
        }
        w
    }

    /// Seeded starting noise for generation.
    pub fn noise(&self, purpose: &str, index: u64, rows: usize) -> Vec<f32> {
        let mut rng = stream(self.config.seed, purpose, &[index]);
        (0..rows * self.dims.precoder)
            .map(|_| {
                let x: f64 = StandardNormal.sample(&mut rng);
                x as f32
            })
            .collect()
    }

    /// Overrides the sampling of [`AgentConfig::ddim_candidates`] (K) and
    /// [`AgentConfig::ddim_steps`] (D), evaluation settings: the networks do not depend on K,
    /// and θ_d is trained for every τ of the T-step schedule, so any D ≤ T samples with it.
    pub fn set_sampling(
        &mut self,
        candidates: Option<usize>,
        steps: Option<usize>,
    ) -> Result<(), OptError> {
        let mut c = self.config.clone();
        c.ddim_candidates = candidates.unwrap_or(c.ddim_candidates);
        c.ddim_steps = steps.unwrap_or(c.ddim_steps);
        c.validate()?;
        self.config = c;
        Ok(())
    }

    /// The agent's decision on a frame: (action, codewords per selected UAV).
    pub fn decide(&self, env: &Environment, frame: usize, noise_index: u64) -> (usize, Vec<usize>) {
        let state = env.frames[frame].state(env.space.uavs);
        let action = self.greedy(&state);
        let codewords = self.precoders(env, frame, action, noise_index);
        (action, codewords)
    }

    /// DDIM precoders of an action on a frame, projected to codewords: the best of
    /// `ddim_candidates` samples (see [`AgentConfig::ddim_candidates`]).
    pub fn precoders(
        &self,
        env: &Environment,
        frame: usize,
        action: usize,
        noise_index: u64,
    ) -> Vec<usize> {
        self.precoders_with(env, frame, action, noise_index, self.config.ddim_candidates)
    }

    /// The projected codewords of `candidates` DDIM samples (≥ 1) of an action on a frame, one
    /// batch. Sample i starts from row i of the seeded noise (row 0 is the single-sample draw's).
    /// Runs on the host copy of θ_d ([`Agent::generate_host`]).
    pub fn candidates(
        &self,
        env: &Environment,
        frame: usize,
        action: usize,
        noise_index: u64,
        candidates: usize,
    ) -> Vec<Vec<usize>> {
        let k = candidates.max(1);
        let c = condition(env, frame, action, self.config.condition);
        let w = self.generate_host(&c, self.noise("ddim-decide", noise_index, k), k);
        project_samples(env, action, &w, self.dims.precoder)
    }

    /// [`Agent::candidates`] through burn's [`Agent::generate`] chain (training's path).
    pub fn candidates_burn(
        &self,
        env: &Environment,
        frame: usize,
        action: usize,
        noise_index: u64,
        candidates: usize,
    ) -> Vec<Vec<usize>> {
        let k = candidates.max(1);
        let c = tensor2(
            condition(env, frame, action, self.config.condition),
            1,
            self.dims.condition,
            &self.device,
        );
        let w_t = tensor2(
            self.noise("ddim-decide", noise_index, k),
            k,
            self.dims.precoder,
            &self.device,
        );
        let w = to_vec(self.sample_chain(w_t, c));
        project_samples(env, action, &w, self.dims.precoder)
    }

    /// [`Agent::precoders`] with `candidates` samples: the candidate with the lowest max latency
    /// on the frame's CSI (the first one on ties; candidates = 1 skips the scoring).
    pub fn precoders_with(
        &self,
        env: &Environment,
        frame: usize,
        action: usize,
        noise_index: u64,
        candidates: usize,
    ) -> Vec<usize> {
        let all = self.candidates(env, frame, action, noise_index, candidates);
        best_candidate(env, frame, action, all)
    }

    /// [`Agent::precoders`] through burn (training's path: its rounding, hence its replay, is
    /// the one the shipped runs were trained with).
    pub fn precoders_burn(
        &self,
        env: &Environment,
        frame: usize,
        action: usize,
        noise_index: u64,
    ) -> Vec<usize> {
        let k = self.config.ddim_candidates;
        let all = self.candidates_burn(env, frame, action, noise_index, k);
        best_candidate(env, frame, action, all)
    }

    /// Saves the networks and `state.json` into a run folder (optimiser states beside).
    fn save(
        &self,
        paths: &RunPaths,
        optims: &[&ModuleOptimizer; 3],
        state: &AgentState,
    ) -> Result<(), OptError> {
        let ck = |e: bhu_perception::checkpoint::CheckpointError| OptError::Invalid(e.to_string());
        for (name, optim) in ["q", "denoiser", "critic"].iter().zip(optims) {
            let tmp = paths.dir.join(format!("{name}.safetensors.partial"));
            match *name {
                "q" => save_safetensors(&self.q, &tmp).map_err(ck)?,
                "denoiser" => save_safetensors(&self.denoiser, &tmp).map_err(ck)?,
                _ => save_safetensors(&self.critic, &tmp).map_err(ck)?,
            }
            std::fs::rename(&tmp, paths.weights(name))
                .map_err(|e| io_err(&paths.weights(name), e))?;
            let tmp = paths.dir.join(format!("{name}.optim.bpk.partial"));
            optim
                .to_record()
                .save(&tmp)
                .map_err(|e| io_err(&tmp, format!("{e:?}")))?;
            std::fs::rename(&tmp, paths.optim(name)).map_err(|e| io_err(&paths.optim(name), e))?;
        }
        let json = serde_json::to_vec(state).map_err(|e| io_err(&paths.state(), e))?;
        bhu_npy::write_atomic(paths.state(), &json)?;
        Ok(())
    }

    /// Loads a run folder (configuration, weights, state) onto `device`.
    pub fn load(dir: &Path, device: &Device) -> Result<(Self, OptConfig, AgentState), OptError> {
        let paths = RunPaths {
            dir: dir.to_path_buf(),
        };
        for p in [
            paths.config(),
            paths.state(),
            paths.weights("q"),
            paths.weights("denoiser"),
        ] {
            if !p.exists() {
                return Err(OptError::Invalid(format!(
                    "{}: not an optimizer run ({} is missing)",
                    dir.display(),
                    p.file_name().and_then(|n| n.to_str()).unwrap_or("?")
                )));
            }
        }
        let cfg = OptConfig::from_file(&paths.config())?;
        let text = std::fs::read(paths.state()).map_err(|e| io_err(&paths.state(), e))?;
        let state: AgentState =
            serde_json::from_slice(&text).map_err(|e| io_err(&paths.state(), e))?;
        let mut agent = Self::with_dims(&cfg.agent, state.dims.clone(), device)?;
        let ck = |e: bhu_perception::checkpoint::CheckpointError| OptError::Invalid(e.to_string());
        load_safetensors(&mut agent.q, &paths.weights("q")).map_err(ck)?;
        load_safetensors(&mut agent.denoiser, &paths.weights("denoiser")).map_err(ck)?;
        load_safetensors(&mut agent.critic, &paths.weights("critic")).map_err(ck)?;
        Ok((agent, cfg, state))
    }

    /// Checks that an environment fits the agent's networks.
    pub fn check_env(&self, env: &Environment) -> Result<(), OptError> {
        let want = AgentDims {
            state: env.state_dim(),
            condition: condition_dim(env, self.config.condition),
            precoder: env.space.uavs * 2 * env.codebook.ports(),
            actions: env.space.len(),
            utility_checkpoint_sha256: env.utility.index.checkpoint_sha256.clone(),
        };
        if want.state != self.dims.state
            || want.condition != self.dims.condition
            || want.precoder != self.dims.precoder
            || want.actions != self.dims.actions
        {
            return Err(OptError::Invalid(format!(
                "the checkpoint's networks were trained for state {} / condition {} / precoder {} / {} actions, this environment has {} / {} / {} / {}",
                self.dims.state, self.dims.condition, self.dims.precoder, self.dims.actions,
                want.state, want.condition, want.precoder, want.actions
            )));
        }
        if want.utility_checkpoint_sha256 != self.dims.utility_checkpoint_sha256 {
            return Err(OptError::Invalid(
                "the utility table was measured with another perception checkpoint than the one the agent was trained on".into(),
            ));
        }
        Ok(())
    }
}

/// The candidate with the lowest max latency on the frame's CSI (the first one on ties; a single
/// candidate skips the scoring).
pub fn best_candidate(
    env: &Environment,
    frame: usize,
    action: usize,
    mut all: Vec<Vec<usize>>,
) -> Vec<usize> {
    if all.len() == 1 {
        return all.swap_remove(0);
    }
    let Ok(mut scorer) = env.latency_scorer(frame, action) else {
        return all.swap_remove(0);
    };
    let mut best = (0, f64::INFINITY);
    for (i, cw) in all.iter().enumerate() {
        if all[..i].contains(cw) {
            continue;
        }
        let latency = scorer.max_latency_s(cw).unwrap_or(f64::INFINITY);
        if latency < best.1 {
            best = (i, latency);
        }
    }
    all.swap_remove(best.0)
}

/// Index of the largest value (first on ties; NaN never wins).
pub fn argmax(v: &[f32]) -> usize {
    let mut best = (0usize, f32::NEG_INFINITY);
    for (i, &x) in v.iter().enumerate() {
        if x > best.1 {
            best = (i, x);
        }
    }
    best.0
}

/// Observer of training progress.
pub trait TrainObserver {
    /// After every step.
    fn on_step(&mut self, _step: usize, _total: usize) {}
    /// After every metrics row.
    fn on_row(&mut self, _row: &TrainRow) {}
}

/// (reward, max latency, utility, Q loss, denoiser loss) of one step.
type WindowEntry = (f64, f64, f64, f64, f64);

/// No output.
pub struct Quiet;
impl TrainObserver for Quiet {}

/// Trains (or resumes) an agent on the environment's `train` frames into `out`.
pub fn train(
    cfg: &OptConfig,
    env: &Environment,
    train_frames: &[usize],
    out: &Path,
    resume: bool,
    device: &Device,
    observer: &mut dyn TrainObserver,
) -> Result<Agent, OptError> {
    cfg.validate()?;
    if train_frames.is_empty() {
        return Err(OptError::Invalid("no training frame".into()));
    }
    let ac = &cfg.agent;
    let paths = RunPaths {
        dir: out.to_path_buf(),
    };
    let ad = device.clone().autodiff();
    let mut agent;
    let mut state;
    let (mut q_opt, mut d_opt, mut c_opt) = (adamw(), adamw(), adamw());
    if resume {
        let (a, saved_cfg, st) = Agent::load(out, &ad)?;
        if saved_cfg != *cfg {
            return Err(OptError::Invalid(format!(
                "{}: the run was started with another configuration; resume with the same --config",
                out.display()
            )));
        }
        a.check_env(env)?;
        check_state(&st, ac, env, &paths.state())?;
        agent = a;
        state = st;
        let load = |name: &str| -> Result<OptimizerRecord, OptError> {
            OptimizerRecord::load(paths.optim(name))
                .map_err(|e| io_err(&paths.optim(name), format!("{e:?}")))
        };
        q_opt = q_opt.load_record(load("q")?);
        d_opt = d_opt.load_record(load("denoiser")?);
        c_opt = c_opt.load_record(load("critic")?);
        truncate_metrics(&paths.metrics(), state.step)?;
    } else {
        let foreign = !bhu_perception::checkpoint::holds_only(out, &["config.toml", "metrics.csv"])
            .map_err(|e| io_err(out, e))?;
        if foreign {
            return Err(OptError::Invalid(format!(
                "{} is not empty: use --resume to continue that run, or another --out",
                out.display()
            )));
        }
        std::fs::create_dir_all(out).map_err(|e| io_err(out, e))?;
        agent = Agent::new(ac, env, &ad)?;
        state = AgentState {
            step: 0,
            replay: Vec::new(),
            dims: agent.dims.clone(),
        };
        bhu_npy::write_atomic(paths.config(), cfg.to_toml().as_bytes())?;
        bhu_npy::write_atomic(
            paths.metrics(),
            b"step,epsilon,reward,max_latency_s,utility,q_loss,denoiser_loss\n",
        )?;
    }
    let mut target: Option<QNet> = None;
    let n = train_frames.len();
    let mut window: Vec<WindowEntry> = Vec::new();
    let mut order: (Option<usize>, Vec<usize>) = (None, Vec::new());
    while state.step < ac.steps {
        let t = state.step;
        // One shuffle per episode (a pure function of the seed and the episode).
        let episode = t / n;
        if order.0 != Some(episode) {
            order.1 = train_frames.to_vec();
            order
                .1
                .shuffle(&mut stream(ac.seed, "episode-order", &[episode as u64]));
            order.0 = Some(episode);
        }
        let frame = order.1[t % n];
        let mut rng = stream(ac.seed, "step", &[t as u64]);
        if t < ac.denoiser_warmup_steps {
            // Warm-up: θ_d alone, on the labels of random (training frame, action) pairs, so
            // that the Q-network's first rewards come from trained precoders.
            let pairs: Vec<Transition> = (0..ac.batch_size)
                .map(|_| Transition {
                    frame: train_frames[rng.gen_range(0..n)],
                    action: rng.gen_range(0..env.space.len()),
                    reward: 0.0,
                    codewords: Vec::new(),
                    latency_units: 0.0,
                })
                .collect();
            let all: Vec<usize> = (0..pairs.len()).collect();
            denoiser_step(&mut agent, &mut d_opt, env, &pairs, &all, &mut rng, ac);
            state.step += 1;
            if state.step % ac.checkpoint_every == 0 || state.step == ac.steps {
                agent.save(&paths, &[&q_opt, &d_opt, &c_opt], &state)?;
            }
            observer.on_step(state.step, ac.steps);
            continue;
        }
        let t_rl = t - ac.denoiser_warmup_steps;
        // 1. ε-greedy over the joint actions.
        let s = env.frames[frame].state(env.space.uavs);
        let action = if rng.gen::<f64>() < ac.epsilon(t_rl) {
            rng.gen_range(0..env.space.len())
        } else {
            agent.greedy_burn(&s)
        };
        // 3. DDIM precoders for this action, projected, and the reward.
        let codewords = agent.precoders_burn(env, frame, action, t as u64);
        let outcome = env.step(frame, action, &codewords)?;
        let lat_units = env
            .config
            .reward
            .latency_units(outcome.link.max_latency_s());
        state.replay.push(Transition {
            frame,
            action,
            reward: outcome.reward,
            codewords,
            latency_units: lat_units,
        });
        if state.replay.len() > ac.replay_capacity {
            let excess = state.replay.len() - ac.replay_capacity;
            state.replay.drain(..excess);
        }
        let batch: Vec<usize> = (0..ac.batch_size.min(state.replay.len()))
            .map(|_| rng.gen_range(0..state.replay.len()))
            .collect();
        // 2. The denoiser (search labels, or the critic).
        let mut d_loss = 0.0;
        for k in 0..ac.denoiser_updates {
            let extra: Vec<usize>;
            let b = if k == 0 {
                &batch
            } else {
                extra = (0..ac.batch_size.min(state.replay.len()))
                    .map(|_| rng.gen_range(0..state.replay.len()))
                    .collect();
                &extra
            };
            d_loss += match ac.precoder_labels {
                PrecoderLabels::Search => {
                    denoiser_step(&mut agent, &mut d_opt, env, &state.replay, b, &mut rng, ac)
                }
                PrecoderLabels::Critic => critic_step(
                    &mut agent,
                    &mut c_opt,
                    &mut d_opt,
                    env,
                    &state.replay,
                    b,
                    &mut rng,
                    ac,
                ),
            } / ac.denoiser_updates as f64;
        }
        // 4. θ_Q on ½(Q(S, A) − y)².
        if ac.gamma > 0.0
            && (target.is_none() || (ac.target_update_every > 0 && t % ac.target_update_every == 0))
        {
            target = Some(agent.q.clone().valid());
        }
        let q_loss = q_step(
            &mut agent,
            &mut q_opt,
            env,
            &state.replay,
            &batch,
            train_frames,
            target.as_ref(),
            ac,
        );
        state.step += 1;
        window.push((
            outcome.reward,
            outcome.link.max_latency_s(),
            outcome.utility,
            q_loss,
            d_loss,
        ));
        if state.step % ac.log_every == 0 || state.step == ac.steps {
            let m = |f: &dyn Fn(&WindowEntry) -> f64| {
                window.iter().map(f).sum::<f64>() / window.len() as f64
            };
            let row = TrainRow {
                step: state.step,
                epsilon: ac.epsilon(t_rl),
                reward: m(&|w| w.0),
                max_latency_s: m(&|w| w.1),
                utility: m(&|w| w.2),
                q_loss: m(&|w| w.3),
                denoiser_loss: m(&|w| w.4),
            };
            append(
                &paths.metrics(),
                &format!(
                    "{},{},{},{},{},{},{}\n",
                    row.step,
                    row.epsilon,
                    row.reward,
                    row.max_latency_s,
                    row.utility,
                    row.q_loss,
                    row.denoiser_loss
                ),
            )?;
            observer.on_row(&row);
            window.clear();
        }
        if state.step % ac.checkpoint_every == 0 || state.step == ac.steps {
            agent.save(&paths, &[&q_opt, &d_opt, &c_opt], &state)?;
        }
        observer.on_step(state.step, ac.steps);
    }
    Ok(agent)
}

/// `state.json` is checked against the run, not trusted: a step within the run, a replay within
/// its capacity, and transitions that name frames, actions and codewords of this environment.
fn check_state(
    st: &AgentState,
    ac: &AgentConfig,
    env: &Environment,
    path: &Path,
) -> Result<(), OptError> {
    let bad = |m: String| Err(OptError::Invalid(format!("{}: {m}", path.display())));
    if st.step > ac.steps {
        return bad(format!(
            "step {} beyond the run's {} steps",
            st.step, ac.steps
        ));
    }
    if st.replay.len() > ac.replay_capacity || st.replay.len() > st.step {
        return bad(format!(
            "{} replay entries after {} steps (capacity {})",
            st.replay.len(),
            st.step,
            ac.replay_capacity
        ));
    }
    for (i, tr) in st.replay.iter().enumerate() {
        let ok = tr.frame < env.frames.len()
            && env.space.action(tr.action).is_ok_and(|a| {
                a.uavs.len() == tr.codewords.len()
                    && tr.codewords.iter().all(|&c| c < env.codebook.len())
            })
            && tr.reward.is_finite()
            && tr.latency_units.is_finite();
        if !ok {
            return bad(format!(
                "replay entry {i} (frame {}, action {}) is not a transition of this environment",
                tr.frame, tr.action
            ));
        }
    }
    Ok(())
}

fn append(path: &Path, line: &str) -> Result<(), OptError> {
    use std::io::Write;
    let mut f = std::fs::OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(|e| io_err(path, e))?;
    f.write_all(line.as_bytes()).map_err(|e| io_err(path, e))
}

/// Drops metrics rows after the checkpoint's step (a run killed between checkpoints).
fn truncate_metrics(path: &Path, step: usize) -> Result<(), OptError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
    let mut out = String::new();
    for (i, line) in text.lines().enumerate() {
        let keep = i == 0
            || line
                .split(',')
                .next()
                .and_then(|v| v.parse::<usize>().ok())
                .is_some_and(|s| s <= step);
        if keep {
            out.push_str(line);
            out.push('\n');
        }
    }
    bhu_npy::write_atomic(path, out.as_bytes())?;
    Ok(())
}

fn denoiser_step(
    agent: &mut Agent,
    opt: &mut ModuleOptimizer,
    env: &Environment,
    replay: &[Transition],
    batch: &[usize],
    rng: &mut impl Rng,
    ac: &AgentConfig,
) -> f64 {
    let (b, dim) = (batch.len(), agent.dims.precoder);
    let (mut w_tau, mut w0s, mut masks, mut conds, mut taus) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for &i in batch {
        let tr = &replay[i];
        let a = env.space.action(tr.action).expect("valid action");
        let label = &env.frames[tr.frame].labels[tr.action];
        let (w0, mask) = precoder_vector(&env.space, &env.codebook, &a.uavs, &label.codewords);
        let tau = rng.gen_range(1..=agent.schedule.steps);
        let eps: Vec<f64> = (0..dim).map(|_| StandardNormal.sample(rng)).collect();
        let w0d: Vec<f64> = w0.iter().map(|&x| x as f64).collect();
        let wt = agent.schedule.noised(&w0d, &eps, tau).expect("valid τ");
        w_tau.extend(wt.iter().map(|&x| x as f32));
        w0s.extend(w0);
        masks.extend(mask);
        conds.extend(condition(env, tr.frame, tr.action, ac.condition));
        taus.push(tau);
    }
    let dev = &agent.device;
    let te = ac.nets.time_embedding;
    let emb = tensor2(time_embedding(&taus, agent.schedule.steps, te), b, te, dev);
    let hat = agent.denoiser.forward(
        tensor2(w_tau, b, dim, dev),
        emb,
        tensor2(conds, b, agent.dims.condition, dev),
    );
    let mask = tensor2(masks.clone(), b, dim, dev);
    let diff = (hat - tensor2(w0s, b, dim, dev)) * mask;
    let denom = masks.iter().sum::<f32>().max(1.0);
    let loss = diff.clone().mul(diff).sum().div_scalar(denom);
    let value = descend(opt, ac.denoiser_learning_rate, &mut agent.denoiser, loss);
    agent.weights_changed();
    value
}

#[allow(clippy::too_many_arguments)]
fn critic_step(
    agent: &mut Agent,
    c_opt: &mut ModuleOptimizer,
    d_opt: &mut ModuleOptimizer,
    env: &Environment,
    replay: &[Transition],
    batch: &[usize],
    rng: &mut impl Rng,
    ac: &AgentConfig,
) -> f64 {
    let (b, dim, cd) = (batch.len(), agent.dims.precoder, agent.dims.condition);
    let dev = agent.device.clone();
    let (mut conds, mut ws, mut ys) = (Vec::new(), Vec::new(), Vec::new());
    for &i in batch {
        let tr = &replay[i];
        let a = env.space.action(tr.action).expect("valid action");
        let (w, _) = precoder_vector(&env.space, &env.codebook, &a.uavs, &tr.codewords);
        conds.extend(condition(env, tr.frame, tr.action, ac.condition));
        ws.extend(w);
        ys.push(-tr.latency_units as f32);
    }
    // Critic: C(c, w_sent) ≈ −L/L_unit.
    let c = tensor2(conds.clone(), b, cd, &dev);
    let pred = agent.critic.forward(c.clone(), tensor2(ws, b, dim, &dev));
    let err = pred - tensor2(ys, b, 1, &dev);
    let c_loss = err.clone().mul(err).mean();
    descend(c_opt, ac.denoiser_learning_rate, &mut agent.critic, c_loss);
    // Actor: maximise C(c, w̄₀) through the DDIM chain, ‖w̄_u‖ kept near √P·1 per selected UAV.
    let noise: Vec<f32> = (0..b * dim)
        .map(|_| {
            let x: f64 = StandardNormal.sample(rng);
            x as f32
        })
        .collect();
    let w_bar = agent.sample_chain(tensor2(noise, b, dim, &dev), c.clone());
    let value = agent.critic.forward(c, w_bar.clone()).mean();
    let p = env.codebook.ports();
    let u = env.space.uavs;
    let norms = w_bar
        .clone()
        .mul(w_bar)
        .reshape([b * u, 2 * p])
        .sum_dim(1)
        .div_scalar(p as f32);
    let dev1 = norms - 1.0;
    let penalty = dev1.clone().mul(dev1).mean().mul_scalar(0.1);
    let loss = penalty - value;
    let value = descend(d_opt, ac.denoiser_learning_rate, &mut agent.denoiser, loss);
    agent.weights_changed();
    value
}

#[allow(clippy::too_many_arguments)]
fn q_step(
    agent: &mut Agent,
    opt: &mut ModuleOptimizer,
    env: &Environment,
    replay: &[Transition],
    batch: &[usize],
    train_frames: &[usize],
    target: Option<&QNet>,
    ac: &AgentConfig,
) -> f64 {
    let b = batch.len();
    let dev = agent.device.clone();
    let mut states = Vec::new();
    let mut actions = Vec::new();
    let mut ys: Vec<f32> = Vec::new();
    let mut next_states = Vec::new();
    for &i in batch {
        let tr = &replay[i];
        states.extend(env.frames[tr.frame].state(env.space.uavs));
        actions.push(tr.action as i64);
        ys.push(tr.reward as f32);
        if ac.gamma > 0.0 {
            // S' = the next frame of the same scene when the training set has it.
            let pos = train_frames
                .iter()
                .position(|&f| f == tr.frame)
                .unwrap_or(0);
            let next = train_frames.get(pos + 1).copied().filter(|&f| {
                env.utility.index.sequences[env.frames[f].sequence].scene
                    == env.utility.index.sequences[env.frames[tr.frame].sequence].scene
            });
            next_states.push(next.map(|f| env.frames[f].state(env.space.uavs)));
        }
    }
    if ac.gamma > 0.0 {
        let net = target.unwrap_or(&agent.q);
        for (y, ns) in ys.iter_mut().zip(&next_states) {
            if let Some(ns) = ns {
                let q = to_vec(net.forward(tensor2(
                    ns.clone(),
                    1,
                    agent.dims.state,
                    &net.mlp.layers[0].weight.val().device(),
                )));
                *y += (ac.gamma * q[argmax(&q)] as f64) as f32;
            }
        }
    }
    let q = agent.q.forward(tensor2(states, b, agent.dims.state, &dev));
    let idx: Tensor<2, Int> = Tensor::from_data(TensorData::new(actions, [b, 1]), &dev);
    let chosen = q.gather(1, idx);
    let err = chosen - tensor2(ys, b, 1, &dev);
    let loss = err.clone().mul(err).mean().mul_scalar(0.5);
    let value = descend(opt, ac.q_learning_rate, &mut agent.q, loss);
    agent.weights_changed();
    value
}
