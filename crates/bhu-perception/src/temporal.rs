//! The spatio-temporal BEV decoder of PowerBEV (Li et al., "PowerBEV: A Powerful Yet Lightweight
//! Framework for Instance Prediction in Bird's-Eye View", IJCAI 2023; `MultiBranchSTconv` in
//! `powerbev/models/stconv.py`): two identical, separately weighted spatio-temporal U-Nets
//! (`STconv`: encoder → predictor → decoder), one feeding a segmentation head and one a backward
//! instance-flow head.
//!
//! Time is folded into channels throughout: a `[B, T, C, H, W]` sequence is a `[B, T·C, H, W]`
//! image (channel index `t·C + c`), so every convolution mixes all frames.
//!
//! Differences from PowerBEV, on purpose:
//! - **No ego-pose input channels.** PowerBEV (`MODEL.STCONV.INPUT_EGOPOSE`) appends 6 egomotion
//!   channels to each input frame. bhu's BEV frame is the scene's static, yaw-only `LIDAR_TOP`
//!   pose, so those channels would be all zeros; they are left out (`in_channels` is the BEV
//!   feature width alone).
//! - **Odd sizes.** PowerBEV pads odd maps before each stride-2 skip and lets the decoder grow
//!   back to `2·⌈H/2⌉`; it only ever sees 200×200. Here the output is cropped (bottom/right,
//!   where the padding was) to the input size, so any `H × W` maps to `H × W`.
//!
//! BatchNorm (burn's [`BatchNorm`]): on an autodiff device (`Device::flex().autodiff()`) with the
//! layer's training flag on, it normalises with the batch statistics and updates the running
//! statistics (`running ← (1 − 0.1)·running + 0.1·batch`, PyTorch's momentum convention); on a
//! plain device (`Device::flex()`, or after `model.valid()`) it uses the running statistics,
//! i.e. PyTorch's `train()` / `eval()`. One deviation: burn's running variance is the biased
//! batch variance, PyTorch's is the unbiased one (factor `n/(n−1)`, negligible at BEV sizes).

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig};
use burn::nn::pool::{MaxPool2d, MaxPool2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};

use crate::kernels::conv::{conv2d, conv_transpose2d};
use crate::kernels::norm::batch_norm;
use crate::kernels::pointwise::{activate, Activation};
use crate::kernels::resize::resize_bilinear;
use burn::tensor::ops::PadMode;
use burn::tensor::{Device, Tensor, TensorData};

/// Negative slope of every LeakyReLU (PyTorch's default, used by PowerBEV).
pub const LEAKY_RELU_SLOPE: f64 = 0.01;

/// Initial bias of the segmentation head's last convolution for class 0 (background); the
/// other classes start at 0. PowerBEV's value: a prior of ≈ 99 % background.
pub const SEGMENTATION_BACKGROUND_BIAS: f32 = 4.6;

/// Configuration of the [`TemporalDecoder`] (PowerBEV's `MultiBranchSTconv`). Defaults are
/// PowerBEV's (`config.py`, `MODEL.STCONV`), with bhu's 64 BEV channels as input.
#[derive(Config, Debug, PartialEq)]
pub struct TemporalConfig {
    /// BEV feature channels of one input frame (no ego-pose channels, see the module docs).
    /// Default 64.
    #[config(default = 64)]
    pub in_channels: usize,
    /// Per-frame channels of the decoder output fed to the heads (`LATENT_DIM`); the heads
    /// narrow it to `latent_dim/2` and `latent_dim/4`. Default 16.
    #[config(default = 16)]
    pub latent_dim: usize,
    /// Per-frame channels of each U-Net level (`NUM_FEATURES`); one stride-2 level each.
    /// Default [16, 24, 32, 48, 64].
    #[config(default = "vec![16, 24, 32, 48, 64]")]
    pub num_features: Vec<usize>,
    /// Residual blocks per encoder and decoder level (`NUM_BLOCKS`). Default 3.
    #[config(default = 3)]
    pub num_blocks: usize,
    /// Input frames T_in (`TIME_RECEPTIVE_FIELD`: t−2, t−1, t0). Default 3.
    #[config(default = 3)]
    pub in_frames: usize,
    /// Output frames T_out (`N_FUTURE_FRAMES + 2`: t−1, t0, t+1 … t+4). Default 6.
    #[config(default = 6)]
    pub out_frames: usize,
    /// Segmentation classes (background, vehicle). Default 2.
    #[config(default = 2)]
    pub seg_classes: usize,
}

/// Errors of an invalid [`TemporalConfig`].
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum TemporalConfigError {
    /// The configuration is inconsistent.
    #[error("invalid temporal decoder configuration: {0}")]
    Invalid(String),
}

impl TemporalConfig {
    /// PowerBEV's decoder (the defaults): in 64, latent 16, features [16, 24, 32, 48, 64],
    /// 3 blocks, 3 → 6 frames, 2 classes.
    pub fn powerbev() -> Self {
        Self::new()
    }

    /// A CPU-sized decoder: in 16, latent 16, features [16, 24, 32], 2 blocks (3 → 6 frames).
    pub fn nano() -> Self {
        Self::new()
            .with_in_channels(16)
            .with_num_features(vec![16, 24, 32])
            .with_num_blocks(2)
    }

    /// Checks that the configuration describes a buildable network.
    pub fn validate(&self) -> Result<(), TemporalConfigError> {
        let bad = |m: String| Err(TemporalConfigError::Invalid(m));
        if self.in_channels == 0 || self.in_frames == 0 || self.out_frames == 0 {
            return bad("in_channels, in_frames and out_frames must be positive".into());
        }
        if self.num_features.is_empty() || self.num_features.contains(&0) {
            return bad(format!(
                "num_features must name at least one level, all positive; got {:?}",
                self.num_features
            ));
        }
        if self.num_blocks == 0 {
            return bad("num_blocks must be at least 1".into());
        }
        if self.latent_dim < 4 {
            return bad(format!(
                "latent_dim must be at least 4 (the heads use latent_dim/4 channels), got {}",
                self.latent_dim
            ));
        }
        if self.seg_classes < 2 {
            return bad(format!(
                "seg_classes must be at least 2, got {}",
                self.seg_classes
            ));
        }
        Ok(())
    }

    /// Builds the decoder with PyTorch's default initialisation (burn's `KaimingUniform` with
    /// gain 1/√3 is `nn.Conv2d`'s), unit/zero BatchNorms and PowerBEV's head biases.
    pub fn init(&self, device: &Device) -> Result<TemporalDecoder, TemporalConfigError> {
        self.validate()?;
        let seg_bias: Vec<f32> = (0..self.seg_classes)
            .map(|k| {
                if k == 0 {
                    SEGMENTATION_BACKGROUND_BIAS
                } else {
                    0.0
                }
            })
            .collect();
        Ok(TemporalDecoder {
            segmentation_branch: StConv::new(self, device),
            segmentation_head: Head::new(self.latent_dim, &seg_bias, device),
            flow_branch: StConv::new(self, device),
            flow_head: Head::new(self.latent_dim, &[0.0, 0.0], device),
        })
    }
}

/// How a [`Residual`] block resamples.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Resample {
    /// Same size.
    None,
    /// Stride-2 convolution; skip: zero pad to even size, 2×2 max pool.
    Down,
    /// Transposed stride-2 convolution; skip: bilinear ×2 (half-pixel, align_corners = false).
    Up,
}

/// PowerBEV's `Residual` block: `LeakyReLU(BN(conv3×3(x))) + skip(x)`, the convolution without
/// bias; the skip is the identity when the block keeps channels and size, else
/// `BN(conv1×1(resample(x)))`.
#[derive(Module, Debug)]
pub struct Residual {
    /// The 3×3 convolution (stride 1 or 2), absent for up blocks.
    pub conv: Option<Conv2d>,
    /// The 3×3 transposed convolution (stride 2, padding 1, output padding 1), for up blocks.
    pub conv_transpose: Option<ConvTranspose2d>,
    /// BatchNorm after the convolution.
    pub norm: BatchNorm,
    /// 1×1 skip projection (no bias), when channels or size change.
    pub skip_conv: Option<Conv2d>,
    /// BatchNorm of the skip projection.
    pub skip_norm: Option<BatchNorm>,
    /// 2×2 max pool of the down skip.
    pub skip_pool: Option<MaxPool2d>,
    /// Whether the block halves the map (stride 2).
    pub downsample: bool,
    /// Whether the block doubles the map (transposed stride 2).
    pub upsample: bool,
}

fn conv(cin: usize, cout: usize, k: usize, stride: usize, bias: bool, device: &Device) -> Conv2d {
    let p = k / 2;
    Conv2dConfig::new([cin, cout], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .with_bias(bias)
        .init(device)
}

fn new_batch_norm(c: usize, device: &Device) -> BatchNorm {
    BatchNormConfig::new(c).init(device)
}

impl Residual {
    /// A block `cin → cout` resampling as `resample`.
    pub fn new(cin: usize, cout: usize, resample: Resample, device: &Device) -> Self {
        let (conv_s, conv_t) = match resample {
            Resample::None => (Some(conv(cin, cout, 3, 1, false, device)), None),
            Resample::Down => (Some(conv(cin, cout, 3, 2, false, device)), None),
            Resample::Up => (
                None,
                Some(
                    ConvTranspose2dConfig::new([cin, cout], [3, 3])
                        .with_stride([2, 2])
                        .with_padding([1, 1])
                        .with_padding_out([1, 1])
                        .with_bias(false)
                        .init(device),
                ),
            ),
        };
        let project = cin != cout || resample != Resample::None;
        Self {
            conv: conv_s,
            conv_transpose: conv_t,
            norm: new_batch_norm(cout, device),
            skip_conv: project.then(|| conv(cin, cout, 1, 1, false, device)),
            skip_norm: project.then(|| new_batch_norm(cout, device)),
            skip_pool: (resample == Resample::Down).then(|| MaxPool2dConfig::new([2, 2]).init()),
            downsample: resample == Resample::Down,
            upsample: resample == Resample::Up,
        }
    }

    /// # Shapes
    /// - `x`: `[N, cin, H, W]`
    /// - returns `[N, cout, H', W']` with `H' = H` (none), `⌈H/2⌉` (down) or `2H` (up)
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let y = match (&self.conv, &self.conv_transpose) {
            (Some(c), _) => conv2d(c, x.clone()),
            (None, Some(ct)) => conv_transpose2d(ct, x.clone()),
            (None, None) => x.clone(),
        };
        let y = activate(
            batch_norm(&self.norm, y),
            Activation::LeakyRelu(LEAKY_RELU_SLOPE as f32),
        );
        let (Some(skip_conv), Some(skip_norm)) = (&self.skip_conv, &self.skip_norm) else {
            return y + x;
        };
        let [_, _, h, w] = x.dims();
        let s = if self.downsample {
            // Odd maps: zero pad bottom/right so the pooled skip matches the stride-2 conv.
            let x = if h % 2 == 1 || w % 2 == 1 {
                x.pad([(0, h % 2), (0, w % 2)], PadMode::Constant(0.0))
            } else {
                x
            };
            match &self.skip_pool {
                Some(pool) => pool.forward(x),
                None => x,
            }
        } else if self.upsample {
            bilinear(x, [2 * h, 2 * w], false)
        } else {
            x
        };
        y + batch_norm(skip_norm, conv2d(skip_conv, s))
    }
}

fn bilinear(x: Tensor<4>, size: [usize; 2], align_corners: bool) -> Tensor<4> {
    resize_bilinear(x, size, align_corners)
}

/// A chain of [`Residual`] blocks (`nn.Sequential`).
#[derive(Module, Debug)]
pub struct Stage {
    /// The blocks, in order.
    pub blocks: Vec<Residual>,
}

impl Stage {
    /// # Shapes
    /// `[N, C, H, W]` → `[N, C', H', W']`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.blocks.iter().fold(x, |x, b| b.forward(x))
    }
}

/// One spatio-temporal U-Net (PowerBEV's `STconv`): `STEncoder` (per level `num_blocks`
/// blocks, the last stride 2), `STPredictor` (per level 5 blocks mapping `T_in` to `T_out`
/// frames) and `STDecoder` (per level an up block on `[previous, skip]`, then `num_blocks − 1`
/// blocks; the deepest level is concatenated with itself, PowerBEV's `repeat(1, 2, 1, 1)`).
#[derive(Module, Debug)]
pub struct StConv {
    /// Encoder stages, shallow to deep.
    pub encoder: Vec<Stage>,
    /// Predictor stages, one per level, shallow to deep.
    pub predictor: Vec<Stage>,
    /// Decoder stages, deep to shallow.
    pub decoder: Vec<Stage>,
    /// Input frames.
    pub in_frames: usize,
    /// Output frames.
    pub out_frames: usize,
}

impl StConv {
    fn new(cfg: &TemporalConfig, device: &Device) -> Self {
        let (ti, to, nb) = (cfg.in_frames, cfg.out_frames, cfg.num_blocks);
        let f = &cfg.num_features;
        let enc_f: Vec<usize> = std::iter::once(cfg.in_channels)
            .chain(f.iter().copied())
            .collect();
        let encoder = (1..enc_f.len())
            .map(|i| Stage {
                blocks: (1..=nb)
                    .map(|j| {
                        let cin = if j == 1 { enc_f[i - 1] } else { enc_f[i] } * ti;
                        let rs = if j == nb {
                            Resample::Down
                        } else {
                            Resample::None
                        };
                        Residual::new(cin, enc_f[i] * ti, rs, device)
                    })
                    .collect(),
            })
            .collect();
        let predictor = f
            .iter()
            .map(|&nf| {
                let (a, b) = (nf * ti, nf * to);
                let io = [(a, a), (a, a), (a, b), (b, b), (b, b)];
                Stage {
                    blocks: io
                        .iter()
                        .map(|&(i, o)| Residual::new(i, o, Resample::None, device))
                        .collect(),
                }
            })
            .collect();
        let dec_f: Vec<usize> = f
            .iter()
            .rev()
            .copied()
            .chain(std::iter::once(cfg.latent_dim))
            .collect();
        let decoder = (1..dec_f.len())
            .map(|i| Stage {
                blocks: (1..=nb)
                    .map(|j| {
                        let cin = if j == 1 { dec_f[i - 1] * 2 } else { dec_f[i] } * to;
                        let rs = if j == 1 { Resample::Up } else { Resample::None };
                        Residual::new(cin, dec_f[i] * to, rs, device)
                    })
                    .collect(),
            })
            .collect();
        Self {
            encoder,
            predictor,
            decoder,
            in_frames: ti,
            out_frames: to,
        }
    }

    /// # Shapes
    /// - `x`: `[B, T_in, C_in, H, W]`
    /// - returns `[B, T_out, latent_dim, H, W]`
    pub fn forward(&self, x: Tensor<5>) -> Tensor<5> {
        let [b, t, c, h, w] = x.dims();
        let mut y = x.reshape([b, t * c, h, w]);
        // Encoder and predictor, level by level (the predictor works on each level's output).
        let mut levels = Vec::with_capacity(self.encoder.len());
        for (enc, pred) in self.encoder.iter().zip(&self.predictor) {
            y = enc.forward(y);
            levels.push(pred.forward(y.clone()));
        }
        let mut out: Option<Tensor<4>> = None;
        for (stage, skip) in self.decoder.iter().zip(levels.into_iter().rev()) {
            let input = match out {
                None => Tensor::cat(vec![skip.clone(), skip], 1),
                Some(prev) => {
                    let [_, _, sh, sw] = skip.dims();
                    let [_, _, ph, pw] = prev.dims();
                    let prev = if (ph, pw) != (sh, sw) {
                        bilinear(prev, [sh, sw], true)
                    } else {
                        prev
                    };
                    Tensor::cat(vec![prev, skip], 1)
                }
            };
            out = Some(stage.forward(input));
        }
        // `validate` guarantees at least one level.
        let out = out.unwrap_or_else(|| unreachable!("no decoder level"));
        let [_, ct, oh, ow] = out.dims();
        let out = if (oh, ow) != (h, w) {
            out.slice([0..b, 0..ct, 0..h, 0..w])
        } else {
            out
        };
        out.reshape([b, self.out_frames, ct / self.out_frames, h, w])
    }
}

/// PowerBEV's `Head`, applied to every frame: residual blocks `L → L/2 → L/2 → L/4 → L/4`
/// (L = latent_dim), then a 3×3 convolution with bias to the output channels.
#[derive(Module, Debug)]
pub struct Head {
    /// The four residual blocks.
    pub blocks: Stage,
    /// The final 3×3 convolution, `L/4 → out`.
    pub last_conv: Conv2d,
}

impl Head {
    fn new(latent: usize, bias: &[f32], device: &Device) -> Self {
        let (l2, l4) = (latent / 2, latent / 4);
        let io = [(latent, l2), (l2, l2), (l2, l4), (l4, l4)];
        let mut last_conv = conv(l4, bias.len(), 3, 1, true, device);
        last_conv.bias = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(bias.to_vec(), [bias.len()]),
            device,
        )));
        Self {
            blocks: Stage {
                blocks: io
                    .iter()
                    .map(|&(i, o)| Residual::new(i, o, Resample::None, device))
                    .collect(),
            },
            last_conv,
        }
    }

    /// # Shapes
    /// - `x`: `[B, T, L, H, W]`
    /// - returns `[B, T, out, H, W]`
    pub fn forward(&self, x: Tensor<5>) -> Tensor<5> {
        let [b, t, c, h, w] = x.dims();
        let y = conv2d(
            &self.last_conv,
            self.blocks.forward(x.reshape([b * t, c, h, w])),
        );
        let k = y.dims()[1];
        y.reshape([b, t, k, h, w])
    }
}

/// Outputs of the [`TemporalDecoder`].
#[derive(Debug, Clone)]
pub struct TemporalOutput {
    /// Segmentation logits, `[B, T_out, seg_classes, H, W]` (class 0 background).
    pub segmentation: Tensor<5>,
    /// Backward instance flow, `[B, T_out, 2, H, W]`: channel 0 column, channel 1 row
    /// displacement, pixels.
    pub flow: Tensor<5>,
}

/// PowerBEV's `MultiBranchSTconv`: a segmentation U-Net + head and a flow U-Net + head, with
/// no shared weights.
#[derive(Module, Debug)]
pub struct TemporalDecoder {
    /// U-Net of the segmentation branch.
    pub segmentation_branch: StConv,
    /// Segmentation head.
    pub segmentation_head: Head,
    /// U-Net of the flow branch.
    pub flow_branch: StConv,
    /// Flow head.
    pub flow_head: Head,
}

impl TemporalDecoder {
    /// # Shapes
    /// - `x`: fused BEV features `[B, T_in, C_in, H, W]` (any H, W ≥ 1)
    /// - returns segmentation logits and flow, each `[B, T_out, ·, H, W]`
    pub fn forward(&self, x: Tensor<5>) -> TemporalOutput {
        let seg = self.segmentation_branch.forward(x.clone());
        let flow = self.flow_branch.forward(x);
        TemporalOutput {
            segmentation: self.segmentation_head.forward(seg),
            flow: self.flow_head.forward(flow),
        }
    }

    /// Number of trainable parameters (convolution weights and biases, BatchNorm γ and β):
    /// PyTorch's `sum(p.numel() for p in model.parameters())`. burn's `num_params()` also
    /// counts the BatchNorm running mean and variance.
    pub fn param_count(&self) -> usize {
        trainable_params(self)
    }

    /// Trainable parameter counts per part: `segmentation_branch`, `segmentation_head`,
    /// `flow_branch`, `flow_head`.
    pub fn param_breakdown(&self) -> Vec<(String, usize)> {
        vec![
            (
                "segmentation_branch".into(),
                trainable_params(&self.segmentation_branch),
            ),
            (
                "segmentation_head".into(),
                trainable_params(&self.segmentation_head),
            ),
            ("flow_branch".into(), trainable_params(&self.flow_branch)),
            ("flow_head".into(), trainable_params(&self.flow_head)),
        ]
    }
}

fn trainable_params<M: Module>(m: &M) -> usize {
    crate::params::parameter_count(m, crate::params::Count::Shapes)
}
