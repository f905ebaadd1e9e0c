//! Training φ_RGB: AdamW on the BCE of [`super::bce_with_logits`], seeded init and data order,
//! random horizontal flips (seeded).

use burn::module::Module;
use burn::optim::{AdamWConfig, GradientsParams};
use burn::tensor::Device;
use rand::{Rng, SeedableRng};

use super::data::{Frame, IMAGE_HEIGHT, IMAGE_WIDTH};
use super::{bce_with_logits, images_tensor, masks_tensor, ImportanceNet, ImportanceNetConfig};
use crate::checkpoint::renumber_params;
use crate::train::{clip_global_norm, epoch_order};

/// Options of [`train`].
#[derive(Debug, Clone, PartialEq)]
pub struct ImportanceTrainOptions {
    /// Passes over the frames.
    pub epochs: usize,
    /// Frames per optimiser step.
    pub batch_size: usize,
    /// AdamW learning rate.
    pub learning_rate: f64,
    /// AdamW decoupled weight decay.
    pub weight_decay: f64,
    /// Global gradient-norm clip.
    pub grad_clip_norm: f64,
    /// Seed of the init, the data order and the flips.
    pub seed: u64,
    /// Flip each frame horizontally with probability ½.
    pub flip: bool,
}

impl Default for ImportanceTrainOptions {
    fn default() -> Self {
        Self {
            epochs: 4,
            batch_size: 4,
            learning_rate: 2e-3,
            weight_decay: 1e-4,
            grad_clip_norm: 5.0,
            seed: 0,
            flip: true,
        }
    }
}

/// One optimiser step.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRow {
    /// 1-based global step.
    pub step: usize,
    /// 0-based epoch.
    pub epoch: usize,
    /// Loss of the batch (before the step).
    pub loss: f64,
    /// Gradient norm before clipping.
    pub grad_norm: f64,
    /// Steps per epoch.
    pub steps_per_epoch: usize,
}

/// Errors of [`train`].
#[derive(Debug, thiserror::Error)]
pub enum ImportanceTrainError {
    /// Bad configuration or options, or an empty frame list.
    #[error("{0}")]
    Invalid(String),
}

/// Trains a fresh network on `frames` (on `device` with autodiff enabled) and returns it;
/// `on_step` sees every step.
pub fn train(
    cfg: &ImportanceNetConfig,
    frames: &[Frame],
    opts: &ImportanceTrainOptions,
    device: &Device,
    on_step: &mut dyn FnMut(&StepRow),
) -> Result<ImportanceNet, ImportanceTrainError> {
    let invalid = |m: String| ImportanceTrainError::Invalid(m);
    cfg.validate().map_err(|e| invalid(e.to_string()))?;
    if frames.is_empty() {
        return Err(invalid("no training frames".into()));
    }
    if opts.batch_size == 0 || opts.epochs == 0 {
        return Err(invalid("epochs and batch size must be at least 1".into()));
    }
    if !(opts.learning_rate.is_finite() && opts.learning_rate > 0.0) {
        return Err(invalid(format!(
            "learning rate must be positive, got {}",
            opts.learning_rate
        )));
    }
    let (h, w) = (IMAGE_HEIGHT, IMAGE_WIDTH);
    for (i, f) in frames.iter().enumerate() {
        if f.image_chw.len() != 3 * h * w || f.mask.len() != h * w {
            return Err(invalid(format!("frame {i} is not 3 × {h} × {w}")));
        }
    }
    let device = device.clone().autodiff();
    device.seed(opts.seed);
    let mut model = renumber_params(cfg.init(&device).map_err(|e| invalid(e.to_string()))?);
    let mut optim = AdamWConfig::new()
        .with_epsilon(1e-8)
        .with_weight_decay(opts.weight_decay as f32)
        .init();
    let mut flip_rng = rand_chacha::ChaCha8Rng::seed_from_u64(opts.seed ^ 0x5eed_f11b);
    let steps_per_epoch = frames.len().div_ceil(opts.batch_size);
    let mut step = 0;
    for epoch in 0..opts.epochs {
        let order = epoch_order(frames.len(), opts.seed, epoch);
        for batch in order.chunks(opts.batch_size) {
            let mut imgs = Vec::with_capacity(batch.len());
            let mut masks = Vec::with_capacity(batch.len());
            for &i in batch {
                let f = &frames[i];
                if opts.flip && flip_rng.gen_bool(0.5) {
                    imgs.push(flip_rows(&f.image_chw, w));
                    masks.push(flip_rows(&f.mask, w));
                } else {
                    imgs.push(f.image_chw.clone());
                    masks.push(f.mask.clone());
                }
            }
            let x = images_tensor(
                &imgs.iter().map(Vec::as_slice).collect::<Vec<_>>(),
                h,
                w,
                &device,
            );
            let y = masks_tensor(
                &masks.iter().map(Vec::as_slice).collect::<Vec<_>>(),
                h,
                w,
                &device,
            );
            let loss = bce_with_logits(model.forward(x), y, cfg.pos_weight);
            let loss_value = loss.clone().into_scalar::<f32>() as f64;
            if !loss_value.is_finite() {
                return Err(invalid(format!(
                    "the loss became {loss_value} at step {}: lower the learning rate",
                    step + 1
                )));
            }
            let mut grads = GradientsParams::from_grads(loss.backward(), &model);
            let grad_norm = clip_global_norm(&model, &mut grads, opts.grad_clip_norm);
            if !grad_norm.is_finite() {
                return Err(invalid(format!(
                    "the gradient norm became {grad_norm} at step {}: lower the learning rate",
                    step + 1
                )));
            }
            model = optim.step(opts.learning_rate, model, grads);
            if let Some(path) = crate::params::first_non_finite(&model) {
                return Err(invalid(format!(
                    "after the update of step {}, {path} holds a NaN or an infinity: lower the \
                     learning rate",
                    step + 1
                )));
            }
            step += 1;
            on_step(&StepRow {
                step,
                epoch,
                loss: loss_value,
                grad_norm,
                steps_per_epoch,
            });
        }
    }
    // Merges the per-thread BatchNorm running statistics into the module (see crate::train).
    let _ = model.valid();
    Ok(model)
}

/// Mirrors every row of width `w` (planes of any count).
pub fn flip_rows(data: &[u8], w: usize) -> Vec<u8> {
    let mut out = data.to_vec();
    for row in out.chunks_mut(w) {
        row.reverse();
    }
    out
}
