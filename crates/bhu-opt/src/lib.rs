//! # bhu-opt — the decision layer (paper §V)
//!
//! Each frame a learned optimizer decides which UAVs send (a_u), how much (κ_u) and with which
//! Type-I precoder (W_u), to maximise the reward of eq. `reward`: weighted perception utility
//! minus λ times the maximum latency.
//!
//! - [`action`]: the joint (UAV subset, κ-vector) action space of the Q-network (255 actions for
//!   4 UAVs and 3 κ levels), a bijection with its indices;
//! - [`reward`]: eq. `reward` with its units;
//! - [`utility`]: the measured utility table U_IoU, U_PQ per (sequence, action) from the trained
//!   perception model (cached per-UAV BEV features, sharded, resumable);
//! - [`env`]: one step = one frame: channels from `bhu-link`, the utility row, real packet
//!   bits, the state encoding (eq. `state`), exact-search labels;
//! - [`ddim`]: the β schedule, forward marginals, posterior, the η = 0 DDIM sampler;
//! - [`nets`]: the Q-network θ_Q, the conditional denoiser θ_d and the precoder critic;
//! - [`agent`]: Algorithm 1 (training, checkpoints, exact resume) and decisions;
//! - [`baselines`]: oracle, fixed, per-UAV-best, best-fixed and random policies.

pub mod action;
pub mod agent;
pub mod baselines;
pub mod ddim;
pub mod env;
pub mod nets;
pub mod reward;
pub mod utility;

/// Errors of the optimizer. Every one names what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum OptError {
    /// A parameter, file content or argument is out of range or inconsistent.
    #[error("{0}")]
    Invalid(String),
    /// A file could not be read or written.
    #[error(transparent)]
    Io(#[from] bhu_npy::FileError),
    /// The link layer refused.
    #[error(transparent)]
    Link(#[from] bhu_link::LinkError),
    /// An array file.
    #[error(transparent)]
    Npy(#[from] bhu_npy::NpyError),
}

pub(crate) fn io_err(path: &std::path::Path, e: impl std::fmt::Display) -> OptError {
    bhu_npy::FileError::new(path, e).into()
}
