//! The deformable Transformer encoder of the pixel decoder (Deformable DETR's encoder as used by
//! MaskDINO's `MSDeformAttnTransformerEncoderOnly`), its positional encoding and reference
//! points.

use crate::deform::MsDeformAttn;
use crate::kernels::layer_norm::layer_norm;
use burn::module::Module;
use burn::nn::{LayerNorm, Linear};
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};

/// One post-norm encoder layer: `x = LN(x + MSDeformAttn(x + pos, ref, x))`, then
/// `x = LN(x + Linear(ReLU(Linear(x))))`. No dropout (bhu trains without it).
#[derive(Module, Debug)]
pub struct EncoderLayer {
    /// Self deformable attention over all levels.
    pub self_attn: MsDeformAttn,
    /// LayerNorm after the attention residual.
    pub norm1: LayerNorm,
    /// FFN input layer, `C → dim_feedforward`.
    pub linear1: Linear,
    /// FFN output layer, `dim_feedforward → C`.
    pub linear2: Linear,
    /// LayerNorm after the FFN residual.
    pub norm2: LayerNorm,
}

impl EncoderLayer {
    /// # Shapes
    /// - `src`, `pos`: `[B, S, C]` (`pos` broadcasts from `[1, S, C]`)
    /// - `reference_points`: `[1, S, L, 2]`
    /// - returns `[B, S, C]`
    pub fn forward(
        &self,
        src: Tensor<3>,
        pos: Tensor<3>,
        reference_points: Tensor<4>,
        spatial_shapes: &[(usize, usize)],
    ) -> Tensor<3> {
        let attn = self.self_attn.forward(
            src.clone() + pos,
            reference_points,
            src.clone(),
            spatial_shapes,
        );
        let x = layer_norm(&self.norm1, src + attn);
        let ffn = self.linear2.forward(relu(self.linear1.forward(x.clone())));
        layer_norm(&self.norm2, x + ffn)
    }
}

/// The encoder: a stack of [`EncoderLayer`]s sharing one positional encoding and one set of
/// reference points.
#[derive(Module, Debug)]
pub struct DeformEncoder {
    /// The layers.
    pub layers: Vec<EncoderLayer>,
}

impl DeformEncoder {
    /// # Shapes
    /// - `src`: `[B, S, C]`, levels flattened row-major and concatenated
    /// - `pos`: `[1, S, C]` (sine encoding + level embedding)
    /// - returns `[B, S, C]`
    pub fn forward(
        &self,
        mut src: Tensor<3>,
        pos: Tensor<3>,
        spatial_shapes: &[(usize, usize)],
    ) -> Tensor<3> {
        let device = src.device();
        let reference = reference_points(spatial_shapes, &device);
        for layer in &self.layers {
            src = layer.forward(src, pos.clone(), reference.clone(), spatial_shapes);
        }
        src
    }
}

/// Reference points of the encoder's queries: the pixel centres `((c + ½)/W, (r + ½)/H)` of every
/// level, repeated for each of the L levels it samples (valid ratios 1: bhu has no padding mask).
///
/// # Shapes
/// returns `[1, S, L, 2]`, `(x, y)`, tokens in level order, row-major
pub fn reference_points(spatial_shapes: &[(usize, usize)], device: &Device) -> Tensor<4> {
    let l = spatial_shapes.len();
    let s: usize = spatial_shapes.iter().map(|&(h, w)| h * w).sum();
    let mut data = Vec::with_capacity(s * l * 2);
    for &(h, w) in spatial_shapes {
        for r in 0..h {
            for c in 0..w {
                let x = (c as f32 + 0.5) / w as f32;
                let y = (r as f32 + 0.5) / h as f32;
                for _ in 0..l {
                    data.extend_from_slice(&[x, y]);
                }
            }
        }
    }
    Tensor::from_data(TensorData::new(data, [1, s, l, 2]), device)
}

/// DETR's 2-D sine positional encoding without a mask (MaskDINO's `PositionEmbeddingSine` with
/// `normalize = true`, temperature 10000, scale 2π) for an `h`×`w` map with `2·num_pos_feats`
/// channels: the first `num_pos_feats` encode the row, the rest the column. With
/// `y = (r + 1)/(h + 10⁻⁶)·2π`, `x = (c + 1)/(w + 10⁻⁶)·2π` and `t_k = 10000^(2k/num_pos_feats)`,
/// channels `2k, 2k + 1` are `sin(y/t_k), cos(y/t_k)` and `num_pos_feats + 2k, + 1` the same of x.
///
/// `num_pos_feats` must be even ([`super::PixelDecoderConfig::validate`] checks it through
/// `d_model`); an odd one drops the last channel.
///
/// # Shapes
/// returns `h·w·2·num_pos_feats` values, token-major (`[h·w, 2·num_pos_feats]`, row-major tokens)
pub fn sine_position_encoding(h: usize, w: usize, num_pos_feats: usize) -> Vec<f32> {
    let scale = 2.0 * std::f64::consts::PI;
    let eps = 1e-6;
    let f = num_pos_feats;
    let inv_t: Vec<f64> = (0..f / 2)
        .map(|k| 10000f64.powf(-((2 * k) as f64) / f as f64))
        .collect();
    let mut out = Vec::with_capacity(h * w * 2 * f);
    for r in 0..h {
        let y = (r + 1) as f64 / (h as f64 + eps) * scale;
        for c in 0..w {
            let x = (c + 1) as f64 / (w as f64 + eps) * scale;
            for v in [y, x] {
                for &it in &inv_t {
                    out.push((v * it).sin() as f32);
                    out.push((v * it).cos() as f32);
                }
            }
        }
    }
    out
}
