//! # bhu-sparse — Top-K visual sparsification (paper §IV.A)
//!
//! A UAV keeps only the κ·X·Y most informative pixels of its image and sends them in a packet; the
//! ground server refills the rest by Gaussian interpolation.
//!
//! - [`image`]: the planar image type (values in [0, 1], `[C][H][W]`);
//! - [`importance`]: importance maps S_u — from `.npy`, or built-in uniform, seeded random,
//!   luminance gradient (Sobel);
//! - [`score`]: the paper's score (eq. `importance score`), DHD's sigmoid variant, the raw map;
//! - [`select`]: exactly ⌊κ·X·Y⌋ (≥ 1) pixels with the largest scores, ties by pixel index, linear
//!   expected time (eq. `top_k score`, constraint `o1a`);
//! - [`packet`]: the versioned wire format (header, bitmap / delta-varint / Golomb–Rice index set,
//!   M-bit values, CRC-32);
//! - [`recon`]: Gaussian interpolation (eq. `Gaussian interpolation`) as written and masked, with a
//!   push–pull fallback;
//! - [`cost`]: the paper's D_u = κ·X·Y·C·M and the real packet size, and latency.

pub mod cost;
pub mod image;
pub mod importance;
pub mod packet;
pub mod pipeline;
pub mod recon;
pub mod score;
pub mod select;

/// Errors of the sparsification layer; each names what was wrong.
#[derive(Debug, thiserror::Error)]
pub enum SparseError {
    #[error("invalid parameter: {0}")]
    InvalidParameter(String),
    #[error("shape mismatch: {0}")]
    Shape(String),
    #[error("malformed packet: {0}")]
    Packet(String),
    #[error(transparent)]
    Npy(#[from] bhu_npy::NpyError),
}
