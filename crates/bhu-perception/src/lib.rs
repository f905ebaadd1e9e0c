//! bhu's ground-server perception models, on burn 0.22.
//!
//! The model ([`model::BhuModel`]): the receiver's Gaussian interpolation ([`interp`]) → Swin
//! backbone ([`swin`]) → MaskDINO pixel decoder ([`pixel_decoder`], [`deform`]) → lift–splat
//! into BEV with fusion by summation ([`lift`]) → PowerBEV temporal decoder ([`temporal`]) →
//! losses ([`loss`]); configuration ([`config`]), data ([`data`]), training ([`train`]),
//! evaluation ([`eval`]), checkpoints ([`checkpoint`]) and the onboard importance network
//! ([`importance`]).
//!
//! Devices: the model code is device-agnostic; `burn::tensor::Device::flex()` is the CPU, the
//! `gpu` feature enables burn's Vulkan backend and `cuda` its CUDA backend. On the CPU the hot
//! operations run through bhu's own kernels ([`kernels`]); other devices use burn's operations.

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
