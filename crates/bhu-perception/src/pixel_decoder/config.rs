//! Configuration of the MaskDINO pixel decoder and its presets.

use burn::config::Config;

/// Errors of an invalid [`PixelDecoderConfig`].
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PixelDecoderConfigError {
    /// The configuration is inconsistent.
    #[error("invalid pixel decoder configuration: {0}")]
    Invalid(String),
}

/// Configuration of a [`PixelDecoder`](super::PixelDecoder), MaskDINO's multi-scale encoder
/// (`MaskDINOEncoder`): input projections of res3…res5 plus extra stride-2 levels from res5, a
/// deformable-attention Transformer encoder over all levels, and the mask-feature branch at
/// stride 4 (res2 lateral + upsampled stride-8 encoder output).
///
/// The defaults are MaskDINO's Swin-L values with its "3s" level layout (res3, res4, res5 and one
/// extra stride-64 level). Use [`PixelDecoderConfig::swin_l`] or [`PixelDecoderConfig::nano`].
#[derive(Config, Debug, PartialEq)]
pub struct PixelDecoderConfig {
    /// Channels of the backbone stages res2, res3, … (strides 4, 8, …, doubling); no default,
    /// the caller fills them from the backbone (Swin: `C·2^i`). res2 feeds the mask branch only,
    /// the others the encoder.
    pub in_channels: Vec<usize>,
    /// Width of the encoder and of every projection (MaskDINO `CONVS_DIM`). Default 256.
    #[config(default = 256)]
    pub d_model: usize,
    /// Deformable Transformer encoder layers. Default 6.
    #[config(default = 6)]
    pub encoder_layers: usize,
    /// Attention heads. Default 8.
    #[config(default = 8)]
    pub heads: usize,
    /// Sampling points per head and level. Default 4.
    #[config(default = 4)]
    pub points: usize,
    /// Hidden width of the encoder FFN (MaskDINO Swin-L `SEM_SEG_HEAD.DIM_FEEDFORWARD`).
    /// Default 2048.
    #[config(default = 2048)]
    pub dim_feedforward: usize,
    /// Channels of `mask_features`. Default 256.
    #[config(default = 256)]
    pub mask_dim: usize,
    /// Groups of every GroupNorm. Default 32.
    #[config(default = 32)]
    pub group_norm_groups: usize,
    /// Encoder levels: the backbone levels after res2 plus `total_levels − (in_channels.len() − 1)`
    /// extra levels, each a 3×3 stride-2 convolution + GroupNorm of the previous one (the first
    /// from res5). Default 4 (res3, res4, res5, stride 64).
    #[config(default = 4)]
    pub total_levels: usize,
    /// Stride of `mask_features` w.r.t. the image; must be the stride of res2, 4. Default 4.
    #[config(default = 4)]
    pub common_stride: usize,
    /// Epsilon of the GroupNorms and LayerNorms. Default 1e-5 (PyTorch's).
    #[config(default = 1e-5)]
    pub norm_eps: f64,
}

impl PixelDecoderConfig {
    /// MaskDINO's Swin-L pixel decoder: d_model 256, 6 layers, 8 heads, 4 points, FFN 2048,
    /// mask_dim 256, GroupNorm 32, 4 levels (res3…res5 + stride 64). MaskDINO's released Swin-L
    /// configs ("4s") also feed res2 to the encoder (5 levels); bhu keeps res2 for the mask
    /// branch only (the "3s" layout): 4× fewer encoder tokens (2 237 instead of 8 957 at
    /// 224×480).
    pub fn swin_l(in_channels: Vec<usize>) -> Self {
        Self::new(in_channels)
    }

    /// A CPU-sized decoder: d_model 64, 2 layers, 4 heads (16 channels each), 4 points, FFN 128,
    /// mask_dim 64, GroupNorm 8 (8 channels per group), 4 levels.
    pub fn nano(in_channels: Vec<usize>) -> Self {
        Self::new(in_channels)
            .with_d_model(64)
            .with_encoder_layers(2)
            .with_heads(4)
            .with_points(4)
            .with_dim_feedforward(128)
            .with_mask_dim(64)
            .with_group_norm_groups(8)
    }

    /// Backbone levels that feed the encoder (all but res2).
    pub fn backbone_levels(&self) -> usize {
        self.in_channels.len().saturating_sub(1)
    }

    /// Extra stride-2 levels made from res5.
    pub fn extra_levels(&self) -> usize {
        self.total_levels.saturating_sub(self.backbone_levels())
    }

    /// Checks that the configuration describes a buildable decoder.
    pub fn validate(&self) -> Result<(), PixelDecoderConfigError> {
        let bad = |m: String| Err(PixelDecoderConfigError::Invalid(m));
        if self.in_channels.len() < 2 {
            return bad(format!(
                "in_channels needs res2 and at least one encoder level, got {} entries",
                self.in_channels.len()
            ));
        }
        if self.in_channels.contains(&0) {
            return bad(format!(
                "in_channels must be positive, got {:?}",
                self.in_channels
            ));
        }
        let positive = [
            ("d_model", self.d_model),
            ("heads", self.heads),
            ("points", self.points),
            ("dim_feedforward", self.dim_feedforward),
            ("mask_dim", self.mask_dim),
            ("group_norm_groups", self.group_norm_groups),
        ];
        if let Some((name, _)) = positive.iter().find(|(_, v)| *v == 0) {
            return bad(format!("{name} must be positive"));
        }
        if !self.d_model.is_multiple_of(self.heads) {
            return bad(format!(
                "d_model {} is not divisible by {} heads",
                self.d_model, self.heads
            ));
        }
        // The sine encoding has d_model/2 features per axis, in sin/cos pairs.
        if !self.d_model.is_multiple_of(4) {
            return bad(format!(
                "d_model {} must be a multiple of 4 (sine positional encoding)",
                self.d_model
            ));
        }
        if !self.d_model.is_multiple_of(self.group_norm_groups) {
            return bad(format!(
                "d_model {} is not divisible by {} GroupNorm groups",
                self.d_model, self.group_norm_groups
            ));
        }
        if self.total_levels < self.backbone_levels() {
            return bad(format!(
                "total_levels {} is below the {} backbone levels after res2",
                self.total_levels,
                self.backbone_levels()
            ));
        }
        if self.common_stride != 4 {
            return bad(format!(
                "common_stride must be 4 (the stride of res2), got {}",
                self.common_stride
            ));
        }
        if self.norm_eps.is_nan() || self.norm_eps <= 0.0 {
            return bad(format!("norm_eps must be positive, got {}", self.norm_eps));
        }
        Ok(())
    }
}
