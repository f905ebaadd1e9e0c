//! The environment: one step = one frame t.
//!
//! A frame joins three things measured elsewhere:
//! - the channels H_{u,b}(t) of every UAV from `bhu-link`'s channel simulator: drop d = the
//!   sequence's scene (large-scale state and rays per scene), frame = its present sample t0 within
//!   the scene (hovering drift between frames);
//! - the utility row of the sequence whose present frame is t (IoU and PQ of every action);
//! - what each UAV has onboard for t0: its real packet bits at every κ and importance statistics.
//!
//! For every action the exact joint search over the selected UAVs' codewords (objective: min-max
//! latency with the action's real packet bits, `bhu_link::search`) gives the precoding label w₀
//! and the rates R_u; the CSI is the slot's first `csi_symbols` OFDM symbols, on which rates are
//! also evaluated, so the search's codewords are the exact optimum of what the reward sees.
//!
//! # State encoding (eq. `state`)
//! Per UAV u, in order (U × (2 + |P| + 2·rx·tx + F + N_κ) floats, 4 × 105 = 420 by default):
//! - channel (what the BS estimates from H_{u,b}): `10 log₁₀(‖H_u‖²_F/σ²)/30` averaged over
//!   resource elements; `10 log₁₀ max_c SNR_c / 30` with SNR_c = mean ‖H_u w_c‖²/σ² the
//!   single-UAV SNR of codeword c; and the beam sweep `(SNR_c dB − max dB)/10` clipped to [−3, 0]
//!   for every codeword c of the Type-I codebook (where each beam points); and the mean of H_u over
//!   resource elements, scaled to unit Frobenius norm and phase-referenced to its first entry, as
//!   2·rx·tx real numbers (a compressed H: the spatial signature at the BS that decides how the
//!   UAVs interfere, which the per-UAV SNRs cannot show);
//! - images (what the UAV computes onboard, never ground truth): the F importance statistics of
//!   the utility table, then its packet size at every κ in Mbit.

use bhu_link::channel::{ChannelSimulator, LinkConfig};
use bhu_link::codebook::Codebook;
use bhu_link::mimo::UplinkChannel;
use bhu_link::policy::{evaluate_precoders, first_symbols, LatencyScorer, PrecoderOutcome};
use bhu_link::search::{exhaustive_search_many, Objective, SearchProblem};
use bhu_link::C64;
use serde::{Deserialize, Serialize};

use crate::action::{Action, ActionSpace};
use crate::reward::{paper_bits, DataSize, RewardConfig};
use crate::utility::UtilityTable;
use crate::OptError;

/// The environment's configuration (`[env]` of the optimizer's TOML).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EnvConfig {
    /// The link layer (`bhu_link::channel::LinkConfig`). Default: [`EnvConfig::default_link`].
    pub link: LinkConfig,
    /// Seed of the channel simulator. Default 0.
    pub channel_seed: u64,
    /// OFDM symbols of the CSI the search and the rates use. Default 1 (the slot's first).
    pub csi_symbols: usize,
    /// Channel realisations per utility row: draw d sees the channel simulator seeded with
    /// `channel_seed + d`, so one sequence's images meet several channel states (frames =
    /// rows × draws). Default 1.
    pub channel_draws: usize,
    /// The reward.
    pub reward: RewardConfig,
}

impl Default for EnvConfig {
    fn default() -> Self {
        Self {
            link: Self::default_link(),
            channel_seed: 0,
            csi_symbols: 1,
            channel_draws: 1,
            reward: RewardConfig::default(),
        }
    }
}

impl EnvConfig {
    /// The optimizer's default link regime: the paper's geometry and OFDM numerology
    /// (`LinkConfig::default()`) with a UAV transmit power of −20 dBm spread over the 72
    /// subcarriers, so that a full 4-UAV uplink at κ = 0.25 takes about one frame period and λ
    /// trades utility against latency (at 23 dBm the post-MMSE SINR is 45–60 dB, every action's
    /// latency is ≈ 30 ms, and λ·L cannot compete with the utility). Set `link.uav_tx_power_dbm
    /// = 23` for the physical budget.
    pub fn default_link() -> LinkConfig {
        LinkConfig {
            uav_tx_power_dbm: -20.0,
            ..LinkConfig::default()
        }
    }

    /// Checks the link and reward parts.
    pub fn validate(&self) -> Result<(), OptError> {
        self.link.validate()?;
        self.reward.validate()?;
        if self.channel_draws == 0 || self.channel_draws > 100_000 {
            return Err(OptError::Invalid(format!(
                "env.channel_draws must be in 1..=100000, got {}",
                self.channel_draws
            )));
        }
        if self.csi_symbols == 0 || self.csi_symbols > self.link.symbols {
            return Err(OptError::Invalid(format!(
                "env.csi_symbols must be in 1..={} (link.symbols), got {}",
                self.link.symbols, self.csi_symbols
            )));
        }
        Ok(())
    }
}

/// The exact-search label of one action on one frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Label {
    /// Codeword per selected UAV.
    pub codewords: Vec<usize>,
    /// R_u per selected UAV at those codewords, bit/s/Hz.
    pub rates: Vec<f64>,
}

/// Everything the agent and the baselines need of one frame.
#[derive(Clone, Debug)]
pub struct FrameTable {
    /// Row of the utility table.
    pub sequence: usize,
    /// Channel realisation (see [`EnvConfig::channel_draws`]).
    pub draw: usize,
    /// Global frame index of the channel simulator.
    pub channel_frame: usize,
    /// The CSI, `[uav, subcarrier, csi_symbols, rx, tx]`.
    pub channel: UplinkChannel,
    /// The channel part of the state, `[U × (2 + |P| + 2·rx·tx)]`.
    pub channel_features: Vec<f32>,
    /// The image part of the state, `[U × (F + N_κ)]`.
    pub image_features: Vec<f32>,
    /// D_u at every κ level, `[U × N_κ]` bits.
    pub bits: Vec<f64>,
    /// Exact-search label of every action.
    pub labels: Vec<Label>,
    /// Each UAV's own best codeword (single-user search).
    pub single_best: Vec<usize>,
}

impl FrameTable {
    /// The full state vector (channel then image features per UAV, see the module doc).
    pub fn state(&self, uavs: usize) -> Vec<f32> {
        let c = self.channel_features.len() / uavs;
        let i = self.image_features.len() / uavs;
        let mut s = Vec::with_capacity(self.channel_features.len() + self.image_features.len());
        for u in 0..uavs {
            s.extend_from_slice(&self.channel_features[u * c..(u + 1) * c]);
            s.extend_from_slice(&self.image_features[u * i..(u + 1) * i]);
        }
        s
    }
}

/// The environment over a set of frames.
pub struct Environment {
    /// Actions.
    pub space: ActionSpace,
    /// The UAVs' Type-I codebook.
    pub codebook: Codebook,
    /// The frames.
    pub frames: Vec<FrameTable>,
    /// The utility table.
    pub utility: UtilityTable,
    /// The configuration.
    pub config: EnvConfig,
    /// σ² in the channel's units.
    pub noise_var: f64,
    /// B, Hz.
    pub bandwidth_hz: f64,
}

/// What one decision gives on a frame.
#[derive(Clone, Debug)]
pub struct StepOutcome {
    /// Eq. `reward`.
    pub reward: f64,
    /// α·U_PQ + (1 − α)·U_IoU.
    pub utility: f64,
    /// Rates, SINR and latencies of the selected UAVs.
    pub link: PrecoderOutcome,
}

/// Scene ordinal of every row (order of first appearance) and the channel frame of its t0.
pub fn channel_frames(table: &UtilityTable, frames_per_drop: usize) -> Vec<usize> {
    let mut scenes: Vec<&str> = Vec::new();
    table
        .index
        .sequences
        .iter()
        .map(|s| {
            let d = match scenes.iter().position(|n| *n == s.scene) {
                Some(d) => d,
                None => {
                    scenes.push(&s.scene);
                    scenes.len() - 1
                }
            };
            d * frames_per_drop + (s.start + 2) % frames_per_drop
        })
        .collect()
}

/// What the label cache keeps of a frame (the channels are regenerated: they are a pure function
/// of the configuration).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct CachedFrame {
    labels: Vec<Label>,
}

impl Environment {
    /// Builds the frames of the given utility rows (× `channel_draws`): channels, state features
    /// and the exact labels of every action. `progress(done, total)` after each frame.
    pub fn new(
        utility: UtilityTable,
        config: EnvConfig,
        rows: &[usize],
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Self, OptError> {
        Self::with_cache(utility, config, rows, None, progress)
    }

    /// [`new`](Self::new) with the exact labels cached in `cache_dir` (a file named by a hash of
    /// the table's index, the configuration and the rows): a second build of the same frames
    /// skips the searches. A cache that cannot be read is recomputed; one that cannot be written
    /// is skipped.
    pub fn with_cache(
        utility: UtilityTable,
        config: EnvConfig,
        rows: &[usize],
        cache_dir: Option<&std::path::Path>,
        progress: &mut dyn FnMut(usize, usize),
    ) -> Result<Self, OptError> {
        config.validate()?;
        utility.validate()?;
        let space = ActionSpace::new(utility.index.space.uavs, utility.index.space.kappas.clone())?;
        let u = space.uavs;
        if config.link.uav_positions_m.len() != u {
            return Err(OptError::Invalid(format!(
                "the utility table has {u} UAVs but the link configuration places {}",
                config.link.uav_positions_m.len()
            )));
        }
        if let Some(&r) = rows.iter().find(|&&r| r >= utility.sequences()) {
            return Err(OptError::Invalid(format!(
                "row {r} outside the utility table's {} sequences",
                utility.sequences()
            )));
        }
        let cache_file = cache_dir.map(|d| {
            use sha2::Digest;
            // Labels depend on the table, the channels and the data sizes, not on α or λ.
            let key = serde_json::to_string(&(
                &utility.index,
                &config.link,
                config.channel_seed,
                config.csi_symbols,
                config.channel_draws,
                config.reward.data_size,
                rows,
                "frames-v1",
            ))
            .unwrap_or_default();
            let hash = sha2::Sha256::digest(key.as_bytes());
            let hex: String = hash.iter().take(8).map(|b| format!("{b:02x}")).collect();
            d.join(format!("frames-{hex}.json"))
        });
        let draws = config.channel_draws;
        let cached: Option<Vec<CachedFrame>> = cache_file
            .as_ref()
            .and_then(|p| std::fs::read(p).ok())
            .and_then(|b| serde_json::from_slice(&b).ok())
            .filter(|v: &Vec<CachedFrame>| v.len() == rows.len() * draws);
        let sims: Vec<ChannelSimulator> = (0..draws)
            .map(|d| {
                ChannelSimulator::new(
                    config.link.clone(),
                    config.channel_seed.wrapping_add(d as u64),
                )
            })
            .collect::<Result<_, _>>()?;
        let codebook = Codebook::for_ports(config.link.uav_array.ports())?;
        let noise_var = sims[0].noise_var();
        let bandwidth_hz = config.link.bandwidth_hz();
        let global = channel_frames(&utility, config.link.frames_per_drop);
        let total = rows.len() * draws;
        let mut frames = Vec::with_capacity(total);
        for (i, &row) in rows.iter().enumerate() {
            for (d, sim) in sims.iter().enumerate() {
                let fr = sim.frame(global[row])?;
                let csi = first_symbols(&fr.channel, config.csi_symbols)?;
                let labels = cached.as_ref().map(|c| c[i * draws + d].labels.clone());
                let mut frame = build_frame(
                    &space,
                    &codebook,
                    &utility,
                    &config,
                    row,
                    global[row],
                    csi,
                    noise_var,
                    bandwidth_hz,
                    labels,
                )?;
                frame.draw = d;
                frames.push(frame);
                progress(frames.len(), total);
            }
        }
        if let (Some(p), None) = (&cache_file, &cached) {
            let keep: Vec<CachedFrame> = frames
                .iter()
                .map(|f| CachedFrame {
                    labels: f.labels.clone(),
                })
                .collect();
            if let Ok(bytes) = serde_json::to_vec(&keep) {
                let _ = bhu_npy::write_atomic(p, &bytes);
            }
        }
        Ok(Self {
            space,
            codebook,
            frames,
            utility,
            config,
            noise_var,
            bandwidth_hz,
        })
    }

    /// The frames of the given utility rows, in frame order.
    pub fn frames_of_rows(&self, rows: &[usize]) -> Vec<usize> {
        (0..self.frames.len())
            .filter(|&f| rows.contains(&self.frames[f].sequence))
            .collect()
    }

    /// Size of the state vector.
    pub fn state_dim(&self) -> usize {
        self.frames
            .first()
            .map_or(0, |f| f.state(self.space.uavs).len())
    }

    /// Size of the channel part of the state.
    pub fn channel_dim(&self) -> usize {
        self.frames.first().map_or(0, |f| f.channel_features.len())
    }

    /// D_u of the selected UAVs of an action on a frame.
    pub fn action_bits(&self, frame: usize, action: usize) -> Result<Vec<f64>, OptError> {
        Ok(self.action_on_frame(frame, action)?.2)
    }

    /// The action, the frame and the selected UAVs' D_u; an index out of range is an error.
    fn action_on_frame(
        &self,
        frame: usize,
        action: usize,
    ) -> Result<(Action, &FrameTable, Vec<f64>), OptError> {
        let a = self.space.action(action)?;
        let f = self
            .frames
            .get(frame)
            .ok_or_else(|| OptError::Invalid(format!("frame {frame} out of range")))?;
        let k = self.space.kappas.len();
        let bits = a
            .uavs
            .iter()
            .zip(&a.levels)
            .map(|(&u, &l)| f.bits[u * k + l])
            .collect();
        Ok((a, f, bits))
    }

    /// A max-latency scorer of codeword candidates for an action on a frame (its CSI, the
    /// action's UAVs and packet bits).
    pub fn latency_scorer(
        &self,
        frame: usize,
        action: usize,
    ) -> Result<LatencyScorer<'_>, OptError> {
        let (a, f, bits) = self.action_on_frame(frame, action)?;
        Ok(LatencyScorer::new(
            &f.channel,
            &self.codebook,
            &a.uavs,
            &bits,
            self.noise_var,
            self.bandwidth_hz,
        )?)
    }

    /// The reward of an action with the given codewords (one per selected UAV) on a frame.
    pub fn step(
        &self,
        frame: usize,
        action: usize,
        codewords: &[usize],
    ) -> Result<StepOutcome, OptError> {
        let (a, f, bits) = self.action_on_frame(frame, action)?;
        let link = evaluate_precoders(
            &f.channel,
            &self.codebook,
            &a.uavs,
            codewords,
            &bits,
            self.noise_var,
            self.bandwidth_hz,
        )?;
        let (iou, pq) = self.utility.utility(f.sequence, action);
        let r = &self.config.reward;
        Ok(StepOutcome {
            reward: r.reward(iou, pq, link.max_latency_s()),
            utility: r.utility(iou, pq),
            link,
        })
    }

    /// The reward of an action with its exact-search label, from the cached rates.
    pub fn label_reward(&self, frame: usize, action: usize) -> Result<f64, OptError> {
        let (_, f, bits) = self.action_on_frame(frame, action)?;
        let l = crate::reward::max_latency_s(&bits, &f.labels[action].rates, self.bandwidth_hz);
        let (iou, pq) = self.utility.utility(f.sequence, action);
        Ok(self.config.reward.reward(iou, pq, l))
    }
}

/// What one UAV reports onboard for a frame: its importance statistics (the utility table's
/// image features) and its real packet bits at every κ level.
#[derive(Clone, Debug, PartialEq)]
pub struct OnboardReport {
    /// The F image features.
    pub features: Vec<f32>,
    /// D_u at every κ level, bits.
    pub bits: Vec<f64>,
}

impl FrameTable {
    /// A frame from what is known at decision time: the CSI at the BS and every UAV's onboard
    /// report, with no labels (the closed loop's frames, `bhu opt decide`). `sequence` is the
    /// caller's row index (unused by decisions).
    pub fn observed(
        sequence: usize,
        channel_frame: usize,
        csi: UplinkChannel,
        codebook: &Codebook,
        noise_var: f64,
        reports: &[OnboardReport],
    ) -> FrameTable {
        let (channel_features, single_best) = channel_features(&csi, codebook, noise_var);
        let mut image_features = Vec::new();
        let mut bits = Vec::new();
        for r in reports {
            image_features.extend_from_slice(&r.features);
            image_features.extend(r.bits.iter().map(|b| (b / 1e6) as f32));
            bits.extend_from_slice(&r.bits);
        }
        FrameTable {
            sequence,
            draw: 0,
            channel_frame,
            channel: csi,
            channel_features,
            image_features,
            bits,
            labels: Vec::new(),
            single_best,
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn build_frame(
    space: &ActionSpace,
    codebook: &Codebook,
    utility: &UtilityTable,
    config: &EnvConfig,
    row: usize,
    channel_frame: usize,
    csi: UplinkChannel,
    noise_var: f64,
    bandwidth_hz: f64,
    cached_labels: Option<Vec<Label>>,
) -> Result<FrameTable, OptError> {
    let u = space.uavs;
    let k = space.kappas.len();
    let ix = &utility.index;
    let reports: Vec<OnboardReport> = (0..u)
        .map(|uav| OnboardReport {
            features: utility.features(row, uav).to_vec(),
            bits: (0..k)
                .map(|l| match config.reward.data_size {
                    DataSize::Packet => utility.bits(row, uav, l),
                    DataSize::Paper => paper_bits(
                        space.kappas[l],
                        ix.image[0],
                        ix.image[1],
                        ix.image[2],
                        ix.image[3] as u32,
                    ),
                })
                .collect(),
        })
        .collect();
    let mut frame = FrameTable::observed(row, channel_frame, csi, codebook, noise_var, &reports);
    frame.labels = match cached_labels {
        Some(l) if l.len() == space.len() => l,
        _ => exact_labels(
            space,
            codebook,
            &frame.channel,
            &frame.bits,
            noise_var,
            bandwidth_hz,
        )?,
    };
    Ok(frame)
}

/// The channel features of every UAV (module doc) and each UAV's best single-user codeword.
pub fn channel_features(
    csi: &UplinkChannel,
    codebook: &Codebook,
    noise_var: f64,
) -> (Vec<f32>, Vec<usize>) {
    let re = csi.resource_elements();
    let mut features = Vec::new();
    let mut best = Vec::new();
    for u in 0..csi.uavs {
        let gain: f64 = (0..re)
            .map(|e| csi.matrix(u, e).iter().map(|h| h.norm_sqr()).sum::<f64>())
            .sum::<f64>()
            / re as f64
            / noise_var;
        let snr: Vec<f64> = codebook
            .codewords
            .iter()
            .map(|c| {
                (0..re)
                    .map(|e| {
                        csi.apply_precoder(u, e, &c.w)
                            .iter()
                            .map(|v: &C64| v.norm_sqr())
                            .sum::<f64>()
                    })
                    .sum::<f64>()
                    / re as f64
                    / noise_var
            })
            .collect();
        let (arg, max) =
            snr.iter().enumerate().fold(
                (0, f64::NEG_INFINITY),
                |b, (i, &v)| if v > b.1 { (i, v) } else { b },
            );
        let db = |x: f64| 10.0 * x.max(1e-30).log10();
        features.push((db(gain) / 30.0) as f32);
        features.push((db(max) / 30.0) as f32);
        features.extend(
            snr.iter()
                .map(|&s| ((db(s) - db(max)) / 10.0).clamp(-3.0, 0.0) as f32),
        );
        // The direction of H_u itself (what tells the UAVs' interference apart): the mean over
        // resource elements, unit Frobenius norm, phase referenced to its first entry.
        let n = csi.rx * csi.tx;
        let mut mean = vec![C64::new(0.0, 0.0); n];
        for e in 0..re {
            for (m, h) in mean.iter_mut().zip(csi.matrix(u, e)) {
                *m += h / re as f64;
            }
        }
        let norm = mean.iter().map(|h| h.norm_sqr()).sum::<f64>().sqrt();
        let reference = mean
            .iter()
            .find(|h| h.norm() > 0.0)
            .copied()
            .unwrap_or(C64::new(1.0, 0.0));
        let rot = reference.conj() / reference.norm();
        for h in &mean {
            let v = if norm > 0.0 {
                h * rot / norm
            } else {
                C64::new(0.0, 0.0)
            };
            features.push(v.re as f32);
            features.push(v.im as f32);
        }
        best.push(arg);
    }
    (features, best)
}

/// The exact min-max-latency search of every action: one multi-objective search per UAV subset
/// (every κ-vector of that subset is one objective).
pub fn exact_labels(
    space: &ActionSpace,
    codebook: &Codebook,
    csi: &UplinkChannel,
    bits: &[f64],
    noise_var: f64,
    bandwidth_hz: f64,
) -> Result<Vec<Label>, OptError> {
    let k = space.kappas.len();
    let actions = space.actions();
    let mut labels: Vec<Option<Label>> = vec![None; actions.len()];
    let mut subsets: Vec<Vec<usize>> = actions.iter().map(|a| a.uavs.clone()).collect();
    subsets.sort();
    subsets.dedup();
    for subset in subsets {
        let members: Vec<usize> = (0..actions.len())
            .filter(|&i| actions[i].uavs == subset)
            .collect();
        let objectives: Vec<Objective> = members
            .iter()
            .map(|&i| Objective::MinMaxLatency {
                bits: actions[i]
                    .uavs
                    .iter()
                    .zip(&actions[i].levels)
                    .map(|(&u, &l)| bits[u * k + l])
                    .collect(),
                bandwidth_hz,
            })
            .collect();
        let problem = SearchProblem {
            channel: csi,
            codebook,
            uavs: subset.clone(),
            powers: vec![1.0; subset.len()],
            noise_var,
        };
        let results = exhaustive_search_many(&problem, &objectives, u64::MAX)?;
        for (&i, r) in members.iter().zip(results) {
            labels[i] = Some(Label {
                codewords: r.codewords,
                rates: r.rates,
            });
        }
    }
    Ok(labels
        .into_iter()
        .map(|l| l.expect("every action has a subset"))
        .collect())
}
