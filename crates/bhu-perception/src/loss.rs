//! PowerBEV's training losses (`powerbev/losses.py`, `trainer.py::calculate_loss`) with its
//! learned uncertainty weighting (Kendall et al. 2018).
//!
//! - Segmentation: per-pixel weighted cross-entropy (PyTorch `reduction='none'`: an ignored
//!   pixel contributes 0 and still counts), × γ^s for output frame s, the `k = ⌊r·H·W⌋` largest
//!   values per (b, s) kept, mean over `B·S·k`.
//! - Flow: L1 (or PowerBEV's smooth L1) summed over the 2 channels, × γ^s, mean over the pixels
//!   whose target is not ignored (channel 0 ≠ ignore index); 0 when every pixel is ignored.
//! - Total: `λ_seg/(2·e^{w_seg})·L_seg + ½·w_seg + λ_flow/(2·e^{w_flow})·L_flow + ½·w_flow`.
//!
//! Mapping to the paper (eqs. `cross-entropy`, `L_1`, `Loss BEV`): `w = log σ²` is the learnable
//! log variance, so `1/(2σ²)·L + ½·log σ²` is each task's term, and λ multiplies the
//! `1/(2σ²)` part only (as in PowerBEV's trainer: `100/e^{w_seg}` = λ_seg 200, `0.1/(2·e^{w_flow})`
//! = λ_flow 0.1; the ½·w terms are not scaled). The paper's `(1/F)·Σ_t γ^t(…)` is the per-frame
//! discount inside each task's mean.

use burn::config::Config;
use burn::module::{Module, Param};
use burn::tensor::activation::log_softmax;
use burn::tensor::{Device, Int, Tensor, TensorData};

/// Regression norm of the flow loss.
#[derive(Config, Debug, PartialEq, Eq)]
pub enum FlowNorm {
    /// `|x − y|`: the paper's L1 (eq. `L_1`).
    L1,
    /// Smooth L1 with β = 1 (`0.5·d²` for `|d| < 1`, else `|d| − 0.5`): PowerBEV's trainer
    /// (`SpatialRegressionLoss(norm=1.5)`).
    SmoothL1,
}

/// Configuration of the [`BevLoss`]. Defaults are PowerBEV's (`config.py`, `trainer.py`).
#[derive(Config, Debug, PartialEq)]
pub struct LossConfig {
    /// Cross-entropy weight per segmentation class (background, vehicle). Default [1, 2].
    #[config(default = "vec![1.0, 2.0]")]
    pub class_weights: Vec<f64>,
    /// Fraction r of the hardest pixels per (sample, frame) kept by the segmentation loss
    /// (`TOP_K_RATIO`); 1 keeps all. k = ⌊r·H·W⌋, at least 1. Default 0.25.
    #[config(default = 0.25)]
    pub top_k_ratio: f64,
    /// Per-frame discount γ: output frame s is weighted γ^s (`FUTURE_DISCOUNT`). Default 0.95.
    #[config(default = 0.95)]
    pub future_discount: f64,
    /// λ_seg: the segmentation term is `λ_seg/(2·e^{w_seg})·L_seg` (PowerBEV's 100/e^w).
    /// Default 200.
    #[config(default = 200.0)]
    pub seg_lambda: f64,
    /// λ_flow: the flow term is `λ_flow/(2·e^{w_flow})·L_flow` (PowerBEV's 0.1/(2e^w)).
    /// Default 0.1.
    #[config(default = 0.1)]
    pub flow_lambda: f64,
    /// Target value of ignored pixels, in segmentation and flow targets. Default 255.
    #[config(default = 255)]
    pub ignore_index: i64,
    /// Flow regression norm. Default [`FlowNorm::L1`] (the paper's; PowerBEV trains with
    /// [`FlowNorm::SmoothL1`]).
    #[config(default = "FlowNorm::L1")]
    pub flow_norm: FlowNorm,
}

/// Errors of an invalid [`LossConfig`].
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LossConfigError {
    /// The configuration is inconsistent.
    #[error("invalid loss configuration: {0}")]
    Invalid(String),
}

impl LossConfig {
    /// Checks the configuration.
    pub fn validate(&self) -> Result<(), LossConfigError> {
        let bad = |m: String| Err(LossConfigError::Invalid(m));
        if self.class_weights.len() < 2 {
            return bad(format!(
                "class_weights must name at least 2 classes, got {}",
                self.class_weights.len()
            ));
        }
        if self
            .class_weights
            .iter()
            .any(|w| !w.is_finite() || *w < 0.0)
        {
            return bad(format!(
                "class_weights must be finite and non-negative, got {:?}",
                self.class_weights
            ));
        }
        if !(self.top_k_ratio > 0.0 && self.top_k_ratio <= 1.0) {
            return bad(format!(
                "top_k_ratio must be in (0, 1], got {}",
                self.top_k_ratio
            ));
        }
        if !(self.future_discount.is_finite() && self.future_discount > 0.0) {
            return bad(format!(
                "future_discount must be positive, got {}",
                self.future_discount
            ));
        }
        for (name, l) in [
            ("seg_lambda", self.seg_lambda),
            ("flow_lambda", self.flow_lambda),
        ] {
            if !(l.is_finite() && l >= 0.0) {
                return bad(format!("{name} must be finite and non-negative, got {l}"));
            }
        }
        if (0..self.class_weights.len() as i64).contains(&self.ignore_index) {
            return bad(format!(
                "ignore_index {} is a class index",
                self.ignore_index
            ));
        }
        Ok(())
    }

    /// The loss with both uncertainty weights at 0 (σ² = 1), as PowerBEV.
    pub fn init(&self, device: &Device) -> Result<BevLoss, LossConfigError> {
        self.validate()?;
        Ok(BevLoss {
            uncertainty: UncertaintyWeights::new(device),
            config: self.clone(),
        })
    }

    /// Number k of pixels kept per (sample, frame) from `pixels` = H·W: `⌊r·H·W⌋`, at least 1
    /// (PowerBEV's `int(r·H·W)`, which would give an empty mean below 1).
    pub fn top_k(&self, pixels: usize) -> usize {
        ((self.top_k_ratio * pixels as f64).floor() as usize).clamp(1, pixels.max(1))
    }

    /// γ^s for s = 0 … frames−1.
    fn discounts(&self, frames: usize) -> Vec<f32> {
        (0..frames)
            .map(|s| self.future_discount.powi(s as i32) as f32)
            .collect()
    }

    /// The segmentation loss `L_seg` (no uncertainty weighting).
    ///
    /// # Shapes
    /// - `logits`: `[B, S, C, H, W]`
    /// - `target`: `[B, S, H, W]`, class indices or `ignore_index`
    /// - returns `[1]`
    pub fn segmentation_loss(&self, logits: Tensor<5>, target: Tensor<4, Int>) -> Tensor<1> {
        let [b, s, c, h, w] = logits.dims();
        let device = logits.device();
        let ignored = target.clone().equal_elem(self.ignore_index);
        let cls = target
            .mask_fill(ignored.clone(), 0)
            .reshape([b, s, 1, h, w]);
        let logp = log_softmax(logits, 2)
            .gather(2, cls.clone())
            .reshape([b, s, h, w]);
        let weights: Vec<f32> = self.class_weights.iter().map(|&v| v as f32).collect();
        let weights = Tensor::<1>::from_data(TensorData::new(weights, [c]), &device);
        let wy = weights
            .select(0, cls.reshape([b * s * h * w]))
            .reshape([b, s, h, w]);
        let disc = Tensor::<1>::from_data(TensorData::new(self.discounts(s), [s]), &device)
            .reshape([1, s, 1, 1]);
        let loss = (logp.neg() * wy).mask_fill(ignored, 0.0) * disc;
        let k = self.top_k(h * w);
        let loss = loss.reshape([b, s, h * w]);
        let kept = if k < h * w { loss.topk(k, 2) } else { loss };
        kept.mean()
    }

    /// The flow loss `L_flow` (no uncertainty weighting): 0 when every pixel is ignored.
    ///
    /// # Shapes
    /// - `pred`, `target`: `[B, S, 2, H, W]`; a pixel is ignored where `target[:, :, 0]` equals
    ///   `ignore_index`
    /// - returns `[1]`
    pub fn flow_loss(&self, pred: Tensor<5>, target: Tensor<5>) -> Tensor<1> {
        let s = pred.dims()[1];
        let device = pred.device();
        let ignored = target
            .clone()
            .narrow(2, 0, 1)
            .equal_elem(self.ignore_index as f32);
        let d = (pred - target).abs();
        let d = match self.flow_norm {
            FlowNorm::L1 => d,
            FlowNorm::SmoothL1 => {
                let small = d.clone().lower_elem(1.0);
                let quad = d.clone().powi_scalar(2).mul_scalar(0.5);
                d.sub_scalar(0.5).mask_where(small, quad)
            }
        };
        let disc = Tensor::<1>::from_data(TensorData::new(self.discounts(s), [s]), &device)
            .reshape([1, s, 1, 1, 1]);
        let loss = d.sum_dim(2).mask_fill(ignored.clone(), 0.0) * disc;
        let valid = ignored.bool_not().float().sum();
        // Sum over valid pixels / max(count, 1): the sum is 0 when nothing is valid.
        loss.sum() / valid.clamp_min(1.0)
    }
}

/// The learnable log variances `w = log σ²` of the two tasks (PowerBEV's
/// `segmentation_weight`, `flow_weight`), both initialised to 0.
#[derive(Module, Debug)]
pub struct UncertaintyWeights {
    /// `w_seg = log σ²_seg`, shape `[1]`.
    pub segmentation: Param<Tensor<1>>,
    /// `w_flow = log σ²_flow`, shape `[1]`.
    pub flow: Param<Tensor<1>>,
}

impl UncertaintyWeights {
    /// Both weights 0.
    pub fn new(device: &Device) -> Self {
        Self {
            segmentation: Param::from_tensor(Tensor::zeros([1], device)),
            flow: Param::from_tensor(Tensor::zeros([1], device)),
        }
    }
}

/// The loss terms of one batch; `total` is what to back-propagate, the rest is for logging.
#[derive(Debug, Clone)]
pub struct LossTerms {
    /// Sum of the four weighted terms, `[1]`.
    pub total: Tensor<1>,
    /// `λ_seg/(2·e^{w_seg})·L_seg`, `[1]`.
    pub segmentation: Tensor<1>,
    /// `½·w_seg`, `[1]`.
    pub segmentation_uncertainty: Tensor<1>,
    /// `λ_flow/(2·e^{w_flow})·L_flow`, `[1]`.
    pub flow: Tensor<1>,
    /// `½·w_flow`, `[1]`.
    pub flow_uncertainty: Tensor<1>,
    /// Unweighted `L_seg`, `[1]`.
    pub segmentation_raw: Tensor<1>,
    /// Unweighted `L_flow`, `[1]`.
    pub flow_raw: Tensor<1>,
}

/// PowerBEV's loss with its learnable [`UncertaintyWeights`] (a module, so an optimiser trains
/// them with the model).
#[derive(Module, Debug)]
pub struct BevLoss {
    /// The learnable log variances.
    pub uncertainty: UncertaintyWeights,
    /// The (constant) configuration.
    #[module(skip)]
    pub config: LossConfig,
}

impl BevLoss {
    /// All loss terms.
    ///
    /// # Shapes
    /// - `seg_logits`: `[B, S, C, H, W]`; `seg_target`: `[B, S, H, W]`
    /// - `flow`, `flow_target`: `[B, S, 2, H, W]`
    pub fn forward(
        &self,
        seg_logits: Tensor<5>,
        seg_target: Tensor<4, Int>,
        flow: Tensor<5>,
        flow_target: Tensor<5>,
    ) -> LossTerms {
        let cfg = &self.config;
        let seg_raw = cfg.segmentation_loss(seg_logits, seg_target);
        let flow_raw = cfg.flow_loss(flow, flow_target);
        let ws = self.uncertainty.segmentation.val();
        let wf = self.uncertainty.flow.val();
        let segmentation =
            seg_raw.clone() * ws.clone().neg().exp().mul_scalar(cfg.seg_lambda / 2.0);
        let flow = flow_raw.clone() * wf.clone().neg().exp().mul_scalar(cfg.flow_lambda / 2.0);
        let segmentation_uncertainty = ws.mul_scalar(0.5);
        let flow_uncertainty = wf.mul_scalar(0.5);
        LossTerms {
            total: segmentation.clone()
                + segmentation_uncertainty.clone()
                + flow.clone()
                + flow_uncertainty.clone(),
            segmentation,
            segmentation_uncertainty,
            flow,
            flow_uncertainty,
            segmentation_raw: seg_raw,
            flow_raw,
        }
    }
}
