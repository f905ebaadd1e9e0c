//! # bhu-link — the wireless link layer of bhu
//!
//! The uplink of the paper's section III: UAVs with small dual-polarised arrays send over a shared
//! OFDM band to a multi-antenna base station (BS) that separates them with an MMSE receiver.
//!
//! - [`geometry`], [`array`]: coordinates, orientations, UPAs with the TR 38.901 element pattern;
//! - [`path`]: rays → OFDM frequency response H[k][s] ∈ C^{rx×tx};
//! - [`parametric`]: the paper's LoS + L-path Rician model (eq. `3D channel model`, `Rician model`);
//! - [`tr38901`]: the TR 38.901 §7.5 clustered model with the TR 36.777 aerial-UE extensions;
//! - [`channel`]: multi-frame, multi-UAV channels with hovering drift and link budget;
//! - [`codebook`]: TS 38.214 Type-I single-panel codebook (rank 1, mode 1);
//! - [`mimo`]: effective channels, MMSE equaliser, SINR, rate, throughput, latency;
//! - [`search`]: exact per-UAV and joint exhaustive precoder search;
//! - [`policy`]: what a precoding decision gives on a frame (rates, SINR, latency) and the
//!   frame-level policies of the link simulation;
//! - [`bounds`]: MMSE-SIC capacity, interference-free and eigen-beamforming bounds.

pub mod array;
pub mod bounds;
pub mod channel;
pub mod codebook;
pub mod geometry;
pub mod linalg;
pub mod mimo;
pub mod parametric;
pub mod path;
pub mod policy;
pub mod rng;
pub mod search;
pub mod tr38901;

/// Complex double used throughout the link layer.
pub type C64 = num_complex::Complex<f64>;

/// Errors of the link layer. Every one names what was wrong with the input.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    #[error("shape mismatch: {0}")]
    Shape(String),
    #[error("non-finite value in {0}")]
    NonFinite(String),
    #[error(transparent)]
    Npy(#[from] bhu_npy::NpyError),
}
