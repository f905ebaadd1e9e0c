//! # bhu-loop — the closed loop
//!
//! Every stage of bhu running together, frame by frame (2 Hz), on one dataset:
//! the channels H_{u,b}(t) from `bhu-link` → the policy's action (which UAVs send, κ_u, Type-I
//! precoders) → each selected UAV's real Top-K packet from `bhu-sparse` → its latency at the
//! achieved MMSE rate and a deadline (late packets are dropped or arrive later) → the ground
//! server's reconstruction from the packets it received → the BEV prediction of the perception
//! model → FIERY's IoU / PQ → the reward of eq. `reward`.
//!
//! - [`config`]: the loop's configuration (link, reward, UAVs, κ levels, deadline, late policy);
//! - [`policy`]: who decides: the trained agent, the table oracle, the utility-greedy table
//!   policy, a fixed action or a seeded random one;
//! - [`run`]: the loop itself, its per-scene records (resume and shards), `frames.csv`,
//!   `summary.json` and the pictures;
//! - [`report`]: one self-contained HTML page of a run, with a frame slider.

pub mod config;
pub mod policy;
pub mod report;
pub mod run;

/// Errors of the loop. Every one names what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    /// A parameter, file content or argument is out of range or inconsistent.
    #[error("{0}")]
    Invalid(String),
    /// A file could not be read or written.
    #[error(transparent)]
    Io(#[from] bhu_npy::FileError),
    /// The optimizer refused.
    #[error(transparent)]
    Opt(#[from] bhu_opt::OptError),
    /// The link layer refused.
    #[error(transparent)]
    Link(#[from] bhu_link::LinkError),
}

pub(crate) fn io_err(path: &std::path::Path, e: impl std::fmt::Display) -> LoopError {
    bhu_npy::FileError::new(path, e).into()
}

pub(crate) fn inv(e: impl std::fmt::Display) -> LoopError {
    LoopError::Invalid(e.to_string())
}

/// The error of a file a folder must hold that cannot be read: `folder` is not `what`.
pub(crate) fn not_a<'a>(
    folder: &'a std::path::Path,
    what: &'a str,
) -> impl FnOnce(std::io::Error) -> LoopError + 'a {
    move |e| inv(format!("{}: not {what} ({e})", folder.display()))
}
