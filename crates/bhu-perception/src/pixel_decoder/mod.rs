//! MaskDINO's pixel decoder (`MaskDINOEncoder`, Li et al., "Mask DINO", CVPR 2023): a
//! multi-scale deformable-attention encoder over the backbone's res3…res5 (+ extra coarser
//! levels), and a stride-4 mask-feature map from res2 and the refined stride-8 level.
//!
//! Level order inside the encoder is fine to coarse (res3, res4, res5, extra), as the reference
//! with `FEATURE_ORDER: low2high`. No padding mask and no dropout: bhu's images all have one size.

mod config;
pub mod encoder;

pub use config::{PixelDecoderConfig, PixelDecoderConfigError};
pub use encoder::{reference_points, sine_position_encoding, DeformEncoder, EncoderLayer};

use crate::deform::MsDeformAttnConfig;
use burn::module::{Module, Param};
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{
    GroupNorm, GroupNormConfig, Initializer, LayerNormConfig, Linear, LinearConfig, PaddingConfig2d,
};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};

/// A convolution followed by GroupNorm.
#[derive(Module, Debug)]
pub struct ConvNorm {
    /// The convolution.
    pub conv: Conv2d,
    /// The GroupNorm over its output channels.
    pub norm: GroupNorm,
}

impl ConvNorm {
    /// # Shapes
    /// `[N, C_in, H, W]` → `[N, C_out, H', W']`
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.norm
            .forward(crate::kernels::conv::conv2d(&self.conv, x))
    }
}

/// What the pixel decoder returns.
#[derive(Debug, Clone)]
pub struct PixelDecoderOutput {
    /// The per-pixel embedding at stride 4, `[N, mask_dim, H/4, W/4]`.
    pub mask_features: Tensor<4>,
    /// The encoder's refined levels, fine to coarse: `[N, d_model, H_l, W_l]` at strides 8, 16,
    /// 32, 64, … (`total_levels` maps).
    pub multi_scale_features: Vec<Tensor<4>>,
}

/// The MaskDINO pixel decoder; see the [module docs](self).
#[derive(Module, Debug)]
pub struct PixelDecoder {
    /// Input projections: 1×1 conv + GroupNorm per backbone level after res2, then one 3×3
    /// stride-2 conv + GroupNorm per extra level (the first from res5, the others from the
    /// previous extra level).
    pub input_proj: Vec<ConvNorm>,
    /// Learned level embedding added to the positional encoding, `[total_levels, d_model]`.
    pub level_embed: Param<Tensor<2>>,
    /// The deformable Transformer encoder.
    pub encoder: DeformEncoder,
    /// res2 lateral: 1×1 conv (no bias) + GroupNorm, `C_res2 → d_model`.
    pub lateral: ConvNorm,
    /// 3×3 conv (no bias) + GroupNorm (+ ReLU) on lateral + upsampled stride-8 level.
    pub output_conv: ConvNorm,
    /// 1×1 conv `d_model → mask_dim` (with bias).
    pub mask_features: Conv2d,
    /// Backbone levels feeding the encoder (all but res2).
    pub backbone_levels: usize,
    /// Channels of the positional encoding (= d_model).
    pub d_model: usize,
}

fn group_norm(groups: usize, channels: usize, eps: f64, device: &Device) -> GroupNorm {
    GroupNormConfig::new(groups, channels)
        .with_epsilon(eps)
        .init(device)
}

/// A convolution with `init` weights and, when `bias`, a zero bias.
fn conv(
    c_in: usize,
    c_out: usize,
    kernel: usize,
    stride: usize,
    bias: bool,
    init: Initializer,
    device: &Device,
) -> Conv2d {
    let pad = kernel / 2;
    let mut conv = Conv2dConfig::new([c_in, c_out], [kernel, kernel])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(pad, pad, pad, pad))
        .with_bias(false)
        .with_initializer(init)
        .init(device);
    if bias {
        conv.bias = Some(Param::from_tensor(Tensor::zeros([c_out], device)));
    }
    conv
}

/// detectron2's `c2_xavier_fill`: Kaiming-uniform with a = 1, i.e. U(±√(3/fan_in)).
const C2_XAVIER: Initializer = Initializer::KaimingUniform {
    gain: 1.0,
    fan_out_only: false,
};
const XAVIER: Initializer = Initializer::XavierUniform { gain: 1.0 };

impl PixelDecoderConfig {
    /// Builds the decoder with MaskDINO's initialisation (Xavier-uniform input projections and
    /// encoder FFN weights, PyTorch-default FFN biases, N(0, 1) level embedding, the deformable
    /// attention's own scheme, `c2_xavier_fill` for the mask branch, zero conv biases), or the
    /// validation error.
    pub fn try_init(&self, device: &Device) -> Result<PixelDecoder, PixelDecoderConfigError> {
        self.validate()?;
        let d = self.d_model;
        let (g, eps) = (self.group_norm_groups, self.norm_eps);
        let nb = self.backbone_levels();
        let mut input_proj: Vec<ConvNorm> = self.in_channels[1..]
            .iter()
            .map(|&c| ConvNorm {
                conv: conv(c, d, 1, 1, true, XAVIER, device),
                norm: group_norm(g, d, eps, device),
            })
            .collect();
        let mut c_in = self.in_channels[nb];
        for _ in 0..self.extra_levels() {
            input_proj.push(ConvNorm {
                conv: conv(c_in, d, 3, 2, true, XAVIER, device),
                norm: group_norm(g, d, eps, device),
            });
            c_in = d;
        }
        let ffn = |d_in: usize, d_out: usize| {
            // PyTorch-default bias U(±1/√fan_in) (burn's default), Xavier weight.
            let mut lin: Linear = LinearConfig::new(d_in, d_out).init(device);
            lin.weight = XAVIER.init_with([d_in, d_out], Some(d_in), Some(d_out), device);
            lin
        };
        let attn = MsDeformAttnConfig::new()
            .with_d_model(d)
            .with_n_levels(self.total_levels)
            .with_n_heads(self.heads)
            .with_n_points(self.points);
        let layers = (0..self.encoder_layers)
            .map(|_| EncoderLayer {
                self_attn: attn.init(device),
                norm1: LayerNormConfig::new(d).with_epsilon(eps).init(device),
                linear1: ffn(d, self.dim_feedforward),
                linear2: ffn(self.dim_feedforward, d),
                norm2: LayerNormConfig::new(d).with_epsilon(eps).init(device),
            })
            .collect();
        Ok(PixelDecoder {
            input_proj,
            level_embed: Initializer::Normal {
                mean: 0.0,
                std: 1.0,
            }
            .init([self.total_levels, d], device),
            encoder: DeformEncoder { layers },
            lateral: ConvNorm {
                conv: conv(self.in_channels[0], d, 1, 1, false, C2_XAVIER, device),
                norm: group_norm(g, d, eps, device),
            },
            output_conv: ConvNorm {
                conv: conv(d, d, 3, 1, false, C2_XAVIER, device),
                norm: group_norm(g, d, eps, device),
            },
            mask_features: conv(d, self.mask_dim, 1, 1, true, C2_XAVIER, device),
            backbone_levels: nb,
            d_model: d,
        })
    }

    /// Like [`try_init`](Self::try_init); panics on an invalid configuration (call
    /// [`validate`](Self::validate) first to get an error instead).
    pub fn init(&self, device: &Device) -> PixelDecoder {
        self.try_init(device).unwrap_or_else(|e| panic!("{e}"))
    }
}

impl PixelDecoder {
    /// Encoder levels (backbone + extra).
    pub fn total_levels(&self) -> usize {
        self.input_proj.len()
    }

    /// The encoder's input levels after the input projections, fine to coarse.
    ///
    /// # Shapes
    /// - `features`: res3, res4, … `[N, C_i, H_i, W_i]` (not res2)
    /// - returns `total_levels` maps `[N, d_model, H_l, W_l]`; an extra level of an H×W map is
    ///   `⌈H/2⌉×⌈W/2⌉` (3×3, stride 2, padding 1)
    pub fn project_inputs(&self, features: &[Tensor<4>]) -> Vec<Tensor<4>> {
        let nb = self.backbone_levels;
        let mut srcs: Vec<Tensor<4>> = features
            .iter()
            .zip(&self.input_proj)
            .map(|(x, proj)| proj.forward(x.clone()))
            .collect();
        let mut prev = features[nb - 1].clone();
        for proj in &self.input_proj[nb..] {
            let y = proj.forward(prev);
            srcs.push(y.clone());
            prev = y;
        }
        srcs
    }

    /// Positional encoding of the encoder tokens: sine encoding of each level plus its level
    /// embedding.
    ///
    /// # Shapes
    /// returns `[1, S, d_model]`
    pub fn position_encoding(&self, spatial_shapes: &[(usize, usize)]) -> Tensor<3> {
        let embed = self.level_embed.val();
        let device = embed.device();
        let d = self.d_model;
        let levels = spatial_shapes
            .iter()
            .enumerate()
            .map(|(l, &(h, w))| {
                let sine = TensorData::new(sine_position_encoding(h, w, d / 2), [1, h * w, d]);
                Tensor::<3>::from_data(sine, &device)
                    + embed.clone().narrow(0, l, 1).reshape([1, 1, d])
            })
            .collect();
        Tensor::cat(levels, 1)
    }

    /// # Shapes
    /// - `features`: res2, res3, … of the backbone, `[N, C_i, H/2^(i+2), W/2^(i+2)]`
    ///   (`in_channels.len()` maps; nano Swin at 224×480: 32×56×120, 64×28×60, 128×14×30,
    ///   256×7×15)
    /// - returns `mask_features` `[N, mask_dim, H/4, W/4]` and `total_levels` multi-scale maps
    ///   `[N, d_model, H_l, W_l]` (224×480, 4 levels: 28×60, 14×30, 7×15, 4×8)
    ///
    /// # Panics
    /// If the number of maps or their channels differ from the configuration.
    ///
    /// Ẑ_u = DeformAttn({Z^(l)}, p) of eq. `deformable attention`: the projected levels (res3 …
    /// plus the extra levels) are flattened, refined by the [`DeformEncoder`] with one reference
    /// point per token (its pixel centre) and unflattened into `multi_scale_features`;
    /// `mask_features` is the dense pixel embedding map Ẑ^e that the lift takes. Differences from
    /// the paper's single DeformAttn: as in MaskDINO it is a stack of `encoder_layers` layers
    /// (attention, FFN, LayerNorms), and res2 enters only the mask branch, not the attention.
    pub fn forward(&self, features: Vec<Tensor<4>>) -> PixelDecoderOutput {
        assert_eq!(
            features.len(),
            self.backbone_levels + 1,
            "the pixel decoder expects res2 and {} more levels",
            self.backbone_levels
        );
        let mut features = features.into_iter();
        let res2 = features.next().expect("length checked above");
        let backbone: Vec<Tensor<4>> = features.collect();
        let srcs = self.project_inputs(&backbone);
        let n = srcs[0].dims()[0];
        let d = self.d_model;
        let spatial_shapes: Vec<(usize, usize)> = srcs
            .iter()
            .map(|s| {
                let [_, _, h, w] = s.dims();
                (h, w)
            })
            .collect();
        let flat = srcs
            .into_iter()
            .map(|s| {
                let [_, _, h, w] = s.dims();
                s.reshape([n, d, h * w]).swap_dims(1, 2)
            })
            .collect();
        let pos = self.position_encoding(&spatial_shapes);
        let memory = self
            .encoder
            .forward(Tensor::cat(flat, 1), pos, &spatial_shapes);
        let mut start = 0;
        let multi_scale_features: Vec<Tensor<4>> = spatial_shapes
            .iter()
            .map(|&(h, w)| {
                let level = memory.clone().narrow(1, start, h * w);
                start += h * w;
                level.swap_dims(1, 2).reshape([n, d, h, w])
            })
            .collect();

        let lateral = self.lateral.forward(res2);
        let [_, _, h2, w2] = lateral.dims();
        let up = crate::kernels::resize::resize_bilinear(
            multi_scale_features[0].clone(),
            [h2, w2],
            false,
        );
        let y = relu(self.output_conv.forward(lateral + up));
        PixelDecoderOutput {
            mask_features: crate::kernels::conv::conv2d(&self.mask_features, y),
            multi_scale_features,
        }
    }

    /// Number of parameters (every element of every float parameter tensor).
    pub fn param_count(&self) -> usize {
        self.num_params()
    }

    /// Parameter counts per part, in forward order: `input_proj{i}`, `level_embed`,
    /// `encoder.layer{i}`, `lateral`, `output_conv`, `mask_features`.
    pub fn param_breakdown(&self) -> Vec<(String, usize)> {
        let mut rows: Vec<(String, usize)> = self
            .input_proj
            .iter()
            .enumerate()
            .map(|(i, p)| (format!("input_proj{i}"), p.num_params()))
            .collect();
        rows.push(("level_embed".into(), self.level_embed.num_params()));
        for (i, layer) in self.encoder.layers.iter().enumerate() {
            rows.push((format!("encoder.layer{i}"), layer.num_params()));
        }
        rows.push(("lateral".into(), self.lateral.num_params()));
        rows.push(("output_conv".into(), self.output_conv.num_params()));
        rows.push(("mask_features".into(), self.mask_features.num_params()));
        rows
    }
}
