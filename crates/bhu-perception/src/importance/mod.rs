//! The onboard importance network φ_RGB: a small CNN that maps a UAV image to a per-pixel
//! importance map S_u (paper §IV.A), trained to find vehicles.
//!
//! - [`target`]: the training target, the image-space vehicle mask projected from the 3-D boxes.
//! - [`ImportanceNet`]: `stages × blocks` 3×3 conv + BatchNorm + ReLU blocks (the first block of
//!   every stage has stride 2), a 1×1 head to one logit at stride 2^stages, and bilinear
//!   upsampling back to the input size. `importance()` is the sigmoid of the logits: the importance map
//!   the UAV ranks its pixels with (`bhu sparsify --importance FILE.npy`).
//! - [`bce_with_logits`]: binary cross-entropy with a positive-class weight (vehicles cover a
//!   few % of the pixels). The weight only rescales the optimum σ = w·p / (w·p + 1 − p) of a
//!   pixel whose vehicle probability is p, a monotone map, so the ranking it learns is the same.
//! - [`data`], [`train`], [`metrics`]: image lists and loading, the training loop, and the
//!   comparison with the gradient baseline (vehicle recall of the Top-K selection, PSNR of the
//!   reconstruction inside the vehicles).
//!
//! BatchNorm behaves as in [`crate::temporal`]: batch statistics on an autodiff device, running
//! statistics on a plain device or after `valid()`.

pub mod data;
pub mod metrics;
pub mod target;
pub mod train;

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};

use crate::kernels::conv::conv2d;
use burn::tensor::activation::{log_sigmoid, relu, sigmoid};
use burn::tensor::{Device, Tensor, TensorData};

/// Configuration of [`ImportanceNet`] and its loss.
#[derive(Config, Debug, PartialEq)]
pub struct ImportanceNetConfig {
    /// Output channels of each stage; every stage halves the resolution, so the head works at
    /// stride 2^len. Default [16, 32, 48] (stride 8: a car seen from 50 m is still a few cells).
    #[config(default = "vec![16, 32, 48]")]
    pub channels: Vec<usize>,
    /// 3×3 conv + BatchNorm + ReLU blocks per stage (the first has stride 2). Default 2.
    #[config(default = 2)]
    pub blocks_per_stage: usize,
    /// Vehicle prior of the initial head bias, logit(prior). Default 0.05.
    #[config(default = 0.05)]
    pub prior: f64,
    /// Weight of the vehicle class in the BCE loss. Default 10.
    #[config(default = 10.0)]
    pub pos_weight: f64,
}

/// An invalid [`ImportanceNetConfig`].
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("invalid importance network configuration: {0}")]
pub struct ImportanceConfigError(pub String);

impl ImportanceNetConfig {
    /// Checks the configuration (non-empty positive channels, at least one block, prior in
    /// (0, 1), finite positive weight).
    pub fn validate(&self) -> Result<(), ImportanceConfigError> {
        let bad = |m: String| Err(ImportanceConfigError(m));
        if self.channels.is_empty() || self.channels.contains(&0) {
            return bad(format!(
                "channels must be non-empty and positive, got {:?}",
                self.channels
            ));
        }
        // Far above any useful width; keeps the parameter count and the memory estimate exact.
        if self.channels.len() > 64 || self.channels.iter().any(|&c| c > 1 << 20) {
            return bad(format!(
                "at most 64 stages of at most 1048576 channels, got {:?}",
                self.channels
            ));
        }
        if self.blocks_per_stage > 64 {
            return bad(format!(
                "blocks_per_stage must be at most 64, got {}",
                self.blocks_per_stage
            ));
        }
        if self.blocks_per_stage == 0 {
            return bad("blocks_per_stage must be at least 1".into());
        }
        if !(self.prior > 0.0 && self.prior < 1.0) {
            return bad(format!("prior must be in (0, 1), got {}", self.prior));
        }
        if !(self.pos_weight.is_finite() && self.pos_weight > 0.0) {
            return bad(format!(
                "pos_weight must be finite and positive, got {}",
                self.pos_weight
            ));
        }
        Ok(())
    }

    /// Output stride of the head (the map is upsampled back to the input size).
    pub fn stride(&self) -> usize {
        1 << self.channels.len()
    }

    /// Trainable parameters in closed form: per block 9·c_in·c_out (conv, no bias) + 2·c_out
    /// (BatchNorm γ, β), plus the head's c_last + 1.
    pub fn param_count(&self) -> usize {
        let mut cin = 3;
        let mut n = 0;
        for &c in &self.channels {
            for b in 0..self.blocks_per_stage {
                let i = if b == 0 { cin } else { c };
                n += 9 * i * c + 2 * c;
            }
            cin = c;
        }
        n + cin + 1
    }

    /// Estimated memory of one training step at `batch` images of `height × width`, bytes (u128,
    /// so absurd configurations do not overflow): the weights with their gradients and AdamW's
    /// two moments (4 × 4 bytes per parameter), and per 3×3 block the f32 activations kept for
    /// the backward pass (convolution, BatchNorm and ReLU outputs) and their gradients.
    pub fn training_memory_bytes(&self, batch: usize, height: usize, width: usize) -> u128 {
        let product = |factors: &[u128]| factors.iter().fold(1u128, |a, &f| a.saturating_mul(f));
        let batch = batch as u128;
        let mut cin = 3u128;
        let mut params = 0u128;
        let mut activations = product(&[3, batch, height as u128, width as u128]);
        let (mut h, mut w) = (height as u128, width as u128);
        for &c in &self.channels {
            let c = c as u128;
            (h, w) = (h.div_ceil(2), w.div_ceil(2));
            for b in 0..self.blocks_per_stage {
                let i = if b == 0 { cin } else { c };
                params = params
                    .saturating_add(product(&[9, i, c]))
                    .saturating_add(product(&[2, c]));
                activations = activations.saturating_add(product(&[6, batch, c, h, w]));
            }
            cin = c;
        }
        params
            .saturating_add(cin + 1)
            .saturating_mul(16)
            .saturating_add(activations.saturating_mul(4))
    }

    /// Builds the network (seed the device first for a reproducible init).
    pub fn init(&self, device: &Device) -> Result<ImportanceNet, ImportanceConfigError> {
        self.validate()?;
        let mut blocks = Vec::new();
        let mut cin = 3;
        for &c in &self.channels {
            for b in 0..self.blocks_per_stage {
                let (i, stride) = if b == 0 { (cin, 2) } else { (c, 1) };
                blocks.push(ConvBlock {
                    conv: Conv2dConfig::new([i, c], [3, 3])
                        .with_stride([stride, stride])
                        .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
                        .with_bias(false)
                        .init(device),
                    norm: BatchNormConfig::new(c).init(device),
                });
            }
            cin = c;
        }
        let mut head = Conv2dConfig::new([cin, 1], [1, 1]).init(device);
        let logit = (self.prior / (1.0 - self.prior)).ln() as f32;
        head.bias = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(vec![logit], [1]),
            device,
        )));
        Ok(ImportanceNet { blocks, head })
    }
}

/// 3×3 convolution + BatchNorm + ReLU.
#[derive(Module, Debug)]
pub struct ConvBlock {
    /// The convolution (no bias: the BatchNorm has one).
    pub conv: Conv2d,
    /// Its BatchNorm.
    pub norm: BatchNorm,
}

/// φ_RGB (see the module docs).
#[derive(Module, Debug)]
pub struct ImportanceNet {
    /// The conv blocks, stage after stage.
    pub blocks: Vec<ConvBlock>,
    /// 1×1 convolution to one logit.
    pub head: Conv2d,
}

impl ImportanceNet {
    /// Vehicle logits at full resolution.
    ///
    /// # Shapes
    /// `images`: `[N, 3, H, W]`, ImageNet-normalised (`normalize_imagenet`) → `[N, 1, H, W]`.
    pub fn forward(&self, images: Tensor<4>) -> Tensor<4> {
        let [_, _, h, w] = images.dims();
        let mut x = images;
        for b in &self.blocks {
            x = relu(crate::kernels::norm::batch_norm(
                &b.norm,
                conv2d(&b.conv, x),
            ));
        }
        crate::kernels::resize::resize_bilinear(conv2d(&self.head, x), [h, w], false)
    }

    /// The importance map σ(logits) ∈ (0, 1) (not `map`: that is `Module::map`).
    ///
    /// # Shapes
    /// `[N, 3, H, W]` → `[N, 1, H, W]`.
    pub fn importance(&self, images: Tensor<4>) -> Tensor<4> {
        sigmoid(self.forward(images))
    }

    /// Number of trainable parameters (PyTorch's count: burn's `num_params()` also counts the
    /// BatchNorm running mean and variance).
    pub fn param_count(&self) -> usize {
        crate::params::parameter_count(self, crate::params::Count::Shapes)
    }
}

/// Mean binary cross-entropy with logits and a positive-class weight w:
/// −[w·y·log σ(x) + (1 − y)·log σ(−x)], averaged over every element (PyTorch's
/// `BCEWithLogitsLoss(pos_weight=w)`).
///
/// # Shapes
/// `logits`, `target` (0 / 1): same shape `[N, 1, H, W]` → `[1]`.
pub fn bce_with_logits(logits: Tensor<4>, target: Tensor<4>, pos_weight: f64) -> Tensor<1> {
    let pos = log_sigmoid(logits.clone())
        .mul(target.clone())
        .mul_scalar(pos_weight);
    let neg = log_sigmoid(logits.neg()).mul(target.neg().add_scalar(1.0));
    pos.add(neg).neg().mean()
}

/// A batch of CHW u8 images (3 planes each, `h × w`) as an ImageNet-normalised `[N, 3, h, w]`
/// tensor.
pub fn images_tensor(images: &[&[u8]], h: usize, w: usize, device: &Device) -> Tensor<4> {
    let mut data = Vec::with_capacity(images.len() * 3 * h * w);
    for img in images {
        debug_assert_eq!(img.len(), 3 * h * w);
        data.extend(bhu_scene::nuscenes::preprocess::normalize_imagenet(img));
    }
    Tensor::from_data(TensorData::new(data, [images.len(), 3, h, w]), device)
}

/// A batch of 0/1 masks (`h × w` each) as a `[N, 1, h, w]` float tensor.
pub fn masks_tensor(masks: &[&[u8]], h: usize, w: usize, device: &Device) -> Tensor<4> {
    let data: Vec<f32> = masks
        .iter()
        .flat_map(|m| m.iter().map(|&v| if v != 0 { 1.0 } else { 0.0 }))
        .collect();
    Tensor::from_data(TensorData::new(data, [masks.len(), 1, h, w]), device)
}

/// File names of a `bhu importance train` run directory.
pub const RUN_CONFIG_FILE: &str = "importance.json";
/// Weights of a run directory.
pub const RUN_WEIGHTS_FILE: &str = "model.safetensors";

/// The network of a run directory (or of a `.safetensors` file in one, next to its
/// `importance.json`), on `device`.
pub fn load_run(path: &std::path::Path, device: &Device) -> Result<ImportanceNet, String> {
    if !path.exists() {
        return Err(format!(
            "{}: no such run directory of `bhu importance train` (importance.json + model.safetensors)",
            path.display()
        ));
    }
    let (dir, weights) = if path.is_dir() {
        (path.to_path_buf(), path.join(RUN_WEIGHTS_FILE))
    } else {
        let dir = path
            .parent()
            .map(std::path::Path::to_path_buf)
            .ok_or_else(|| format!("{}: no parent directory", path.display()))?;
        (dir, path.to_path_buf())
    };
    let cfg_path = dir.join(RUN_CONFIG_FILE);
    let text = std::fs::read_to_string(&cfg_path).map_err(|e| {
        format!(
            "{}: {e} (expected a run directory of `bhu importance train`)",
            cfg_path.display()
        )
    })?;
    let cfg: ImportanceNetConfig = serde_json::from_str(&text).map_err(|e| {
        format!(
            "{}: not an importance network configuration: {e}",
            cfg_path.display()
        )
    })?;
    let mut net = cfg.init(device).map_err(|e| e.to_string())?;
    crate::checkpoint::load_safetensors(&mut net, &weights).map_err(|e| e.to_string())?;
    Ok(net)
}
