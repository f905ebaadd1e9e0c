//! The closed loop's configuration (a TOML file, every field with a default).
//!
//! ```toml
//! cameras = [0, 1, 2, 3]        # dataset camera of each UAV slot
//! kappas = [0.05, 0.15, 0.25]   # the Top-K levels a policy chooses from
//! split = "val"
//! deadline_s = 0.5
//! late = "drop"                 # or "delay"
//! first_drop = 1000             # channel drop of the first scene
//! [env]                         # the optimizer's environment: link, channel seed, CSI, reward
//! channel_seed = 0
//! [env.reward]
//! lambda = 0.3
//! ```

use std::path::Path;

use bhu_opt::action::ActionSpace;
use bhu_opt::env::EnvConfig;
use bhu_perception::data::UplinkConfig;
use serde::{Deserialize, Serialize};

use crate::{inv, io_err, LoopError};

/// What happens to a packet that misses the deadline.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum LatePolicy {
    /// It never reaches the perception model.
    #[default]
    Drop,
    /// It serves the first prediction made after it arrives (the prediction of frame t + k is
    /// made k·period + deadline after frame t starts) and the later ones that still use its
    /// frame as t−1 or t−2.
    Delay,
}

/// The loop's configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LoopConfig {
    /// The environment: link layer, channel seed, CSI symbols and reward (λ, α, data size).
    /// Default: the optimizer's default (`bhu_opt::env::EnvConfig`). `channel_draws` is unused.
    pub env: EnvConfig,
    /// Dataset camera index of each UAV slot. Default `[0, 1, 2, 3]`.
    pub cameras: Vec<usize>,
    /// The κ levels of the action space, ascending, each in (0, 1). Default `[0.05, 0.15, 0.25]`.
    pub kappas: Vec<f64>,
    /// How the UAVs rank and code their pixels (importance, score, bits; `kappa` is ignored:
    /// the policy picks it). Default: gradient importance, paper score, 8 bit.
    pub uplink: UplinkConfig,
    /// Split whose scenes the loop runs (`val`, `opt`, `train` or `all`). Default `val`.
    pub split: String,
    /// At most this many scenes of the split, the first ones (0 = all). Default 0.
    pub max_scenes: usize,
    /// Time between frames, s. Default 0.5 (2 Hz key frames).
    pub frame_period_s: f64,
    /// A packet is on time when its latency is at most this, s. Default 0.5 (one frame).
    pub deadline_s: f64,
    /// What happens to a late packet. Default `drop`.
    pub late: LatePolicy,
    /// Seed of the random policy and of the agent's DDIM noise. Default 0.
    pub seed: u64,
    /// Channel drop of the split's first scene (scene k meets drop `first_drop + k`). The
    /// optimizer's environment gives its utility rows drops 0, 1, …, so the default 1000 keeps
    /// the loop on channel realisations an agent never trained on. Default 1000.
    pub first_drop: usize,
}

impl Default for LoopConfig {
    fn default() -> Self {
        Self {
            env: EnvConfig::default(),
            cameras: vec![0, 1, 2, 3],
            kappas: vec![0.05, 0.15, 0.25],
            uplink: UplinkConfig::default(),
            split: "val".into(),
            max_scenes: 0,
            frame_period_s: 0.5,
            deadline_s: 0.5,
            late: LatePolicy::Drop,
            seed: 0,
            first_drop: 1000,
        }
    }
}

impl LoopConfig {
    /// Reads and validates a TOML file.
    pub fn from_file(path: &Path) -> Result<Self, LoopError> {
        let text = std::fs::read_to_string(path).map_err(|e| io_err(path, e))?;
        let cfg: LoopConfig = toml::from_str(&text).map_err(|e| io_err(path, e))?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// The TOML text.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_default()
    }

    /// The action space of the UAV slots and κ levels.
    pub fn space(&self) -> Result<ActionSpace, LoopError> {
        Ok(ActionSpace::new(self.cameras.len(), self.kappas.clone())?)
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), LoopError> {
        self.env.validate()?;
        self.space()?;
        if self.kappas.iter().any(|&k| k >= 1.0) {
            return Err(inv("kappas must be < 1 (the UAVs send sparse images)"));
        }
        let mut seen = self.cameras.clone();
        seen.sort_unstable();
        seen.dedup();
        if seen.len() != self.cameras.len() {
            return Err(inv(format!(
                "cameras {:?} name one camera twice",
                self.cameras
            )));
        }
        if self.env.link.uav_positions_m.len() != self.cameras.len() {
            return Err(inv(format!(
                "{} cameras but the link places {} UAVs (env.link.uav_positions_m)",
                self.cameras.len(),
                self.env.link.uav_positions_m.len()
            )));
        }
        self.uplink.validate().map_err(inv)?;
        if self.first_drop > 1_000_000_000 {
            return Err(inv(format!(
                "first_drop must be at most 1e9, got {}",
                self.first_drop
            )));
        }
        bhu_opt::utility::compute::parse_split(&self.split)?;
        for (name, v) in [
            ("frame_period_s", self.frame_period_s),
            ("deadline_s", self.deadline_s),
        ] {
            if !(v.is_finite() && v > 0.0 && v <= 3600.0) {
                return Err(inv(format!("{name} must be in (0, 3600] s, got {v}")));
            }
        }
        Ok(())
    }
}
