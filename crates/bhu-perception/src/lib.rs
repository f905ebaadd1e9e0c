//! bhu's ground-server perception models, on burn 0.22 (see `FRAMEWORK.md`).
//!
//! This first increment holds the Swin Transformer backbone ([`swin`]). The MaskDINO pixel
//! decoder, lift-splat, fusion, temporal decoder and losses follow.
//!
//! Devices: the model code is device-agnostic; `burn::tensor::Device::flex()` is the CPU, the
//! `gpu` feature enables burn's Vulkan backend and `cuda` its CUDA backend.

pub mod checkpoint;
pub mod config;
pub mod data;
pub mod deform;
pub mod eval;
pub mod importance;
pub mod interp;
pub mod kernels;
pub mod lift;
pub mod loss;
pub mod model;
pub mod params;
pub mod pixel_decoder;
pub mod swin;
pub mod temporal;
pub mod train;

pub use swin::{SwinBackbone, SwinConfig, SwinConfigError};

/// The device type of the models (burn's): `Device::flex()` is the CPU.
pub use burn::tensor::Device;
