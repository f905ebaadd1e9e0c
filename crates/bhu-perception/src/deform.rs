//! Multi-scale deformable attention (Zhu et al., "Deformable DETR", ICLR 2021), as used by the
//! MaskDINO pixel decoder: every query attends to a few sampled points per head and level around
//! its reference point instead of to every token.
//!
//! The sampling is bilinear with zero padding and `align_corners = false`, the formulation of the
//! reference's PyTorch fallback `ms_deform_attn_core_pytorch`. On the CPU (Flex) it is one fused
//! kernel with its own backward pass ([`crate::kernels::deform`]); on other devices it is burn's
//! `grid_sample_2d`, differentiable w.r.t. the values and the sampling locations.

use burn::config::Config;
use burn::module::{Module, Param};
use burn::nn::{Initializer, Linear, LinearConfig};
use burn::tensor::activation::softmax;
use burn::tensor::ops::{GridSampleOptions, GridSamplePaddingMode, InterpolateMode};
use burn::tensor::{Device, Tensor, TensorData};

/// Errors of an invalid [`MsDeformAttnConfig`].
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MsDeformAttnConfigError {
    /// The configuration is inconsistent.
    #[error("invalid deformable attention configuration: {0}")]
    Invalid(String),
}

/// The core of multi-scale deformable attention: bilinear samples of `value` at the sampling
/// locations, weighted by the attention weights and summed over levels and points.
///
/// Locations are normalised to `[0, 1]` per level (`(0, 0)` is the top-left corner of the map,
/// `(1, 1)` the bottom-right one, so pixel (row r, col c) of an H×W level has its centre at
/// `((c + ½)/W, (r + ½)/H)`); samples outside the map read zeros.
///
/// # Shapes
/// - `value`: `[B, S, heads, d]`, the levels flattened row-major and concatenated in the order of
///   `spatial_shapes` (`S = Σ H_l·W_l`)
/// - `spatial_shapes`: `(H_l, W_l)` per level
/// - `sampling_locations`: `[B, Q, heads, L, P, 2]`, `(x, y)`
/// - `attention_weights`: `[B, Q, heads, L, P]`
/// - returns `[B, Q, heads·d]` (head-major channels)
///
/// On the Flex CPU backend this runs the fused kernel of [`crate::kernels::deform`]; on other
/// devices [`ms_deform_attn_core_generic`]. Both compute the same function.
///
/// # Panics
/// If the shapes disagree (as burn's tensor ops do).
pub fn ms_deform_attn_core(
    value: Tensor<4>,
    spatial_shapes: &[(usize, usize)],
    sampling_locations: Tensor<6>,
    attention_weights: Tensor<5>,
) -> Tensor<3> {
    if crate::kernels::is_flex(&value.device()) {
        crate::kernels::deform::ms_deform_attn_fused(
            value,
            spatial_shapes,
            sampling_locations,
            attention_weights,
        )
    } else {
        ms_deform_attn_core_generic(value, spatial_shapes, sampling_locations, attention_weights)
    }
}

/// [`ms_deform_attn_core`] from burn's generic operations (`grid_sample_2d` per level), the
/// path of non-CPU devices and the reference of the fused kernel's tests.
///
/// # Panics
/// If the shapes disagree (as burn's tensor ops do).
pub fn ms_deform_attn_core_generic(
    value: Tensor<4>,
    spatial_shapes: &[(usize, usize)],
    sampling_locations: Tensor<6>,
    attention_weights: Tensor<5>,
) -> Tensor<3> {
    let [b, s, m, d] = value.dims();
    let [_, q, _, l, p, _] = sampling_locations.dims();
    assert_eq!(
        spatial_shapes.len(),
        l,
        "sampling_locations has {l} levels, spatial_shapes {}",
        spatial_shapes.len()
    );
    let total: usize = spatial_shapes.iter().map(|&(h, w)| h * w).sum();
    assert_eq!(
        total, s,
        "spatial_shapes cover {total} tokens, value has {s}"
    );
    assert_eq!(attention_weights.dims(), [b, q, m, l, p]);
    assert!(l > 0, "at least one level is needed");

    let options = GridSampleOptions::new(InterpolateMode::Bilinear)
        .with_padding_mode(GridSamplePaddingMode::Zeros)
        .with_align_corners(false);
    // grid_sample's [-1, 1] convention.
    let grids = sampling_locations.mul_scalar(2.0).sub_scalar(1.0);
    // [B, Q, M, L, P] → [B·M, 1, Q, L, P]
    let weights = attention_weights
        .permute([0, 2, 1, 3, 4])
        .reshape([b * m, 1, q, l, p]);
    let mut start = 0;
    let mut out: Option<Tensor<4>> = None;
    for (lvl, &(h, w)) in spatial_shapes.iter().enumerate() {
        // [B, HW, M, D] → [B, M, D, HW] → [B·M, D, H, W]
        let value_l = value
            .clone()
            .narrow(1, start, h * w)
            .permute([0, 2, 3, 1])
            .reshape([b * m, d, h, w]);
        start += h * w;
        // [B, Q, M, 1, P, 2] → [B, M, Q, P, 2] → [B·M, Q, P, 2]
        let grid_l = grids
            .clone()
            .narrow(3, lvl, 1)
            .reshape([b, q, m, p, 2])
            .permute([0, 2, 1, 3, 4])
            .reshape([b * m, q, p, 2]);
        // [B·M, D, Q, P], weighted and summed over the points level by level (no L·P buffer).
        let sampled = value_l.grid_sample_2d(grid_l, options.clone());
        let w_l = weights.clone().narrow(3, lvl, 1).reshape([b * m, 1, q, p]);
        let level = (sampled * w_l).sum_dim(3);
        out = Some(match out {
            Some(acc) => acc + level,
            None => level,
        });
    }
    // [B·M, D, Q, 1] → [B, M·D, Q] → [B, Q, M·D]; L ≥ 1 is asserted above.
    out.expect("at least one level")
        .reshape([b, m * d, q])
        .swap_dims(1, 2)
}

/// Configuration of [`MsDeformAttn`].
#[derive(Config, Debug, PartialEq)]
pub struct MsDeformAttnConfig {
    /// Model width C (query and value channels). Default 256.
    #[config(default = 256)]
    pub d_model: usize,
    /// Number of feature levels L. Default 4.
    #[config(default = 4)]
    pub n_levels: usize,
    /// Number of attention heads; `d_model` must be divisible by it. Default 8.
    #[config(default = 8)]
    pub n_heads: usize,
    /// Sampling points P per head and level. Default 4.
    #[config(default = 4)]
    pub n_points: usize,
}

impl MsDeformAttnConfig {
    /// Checks that the configuration describes a buildable module.
    pub fn validate(&self) -> Result<(), MsDeformAttnConfigError> {
        let bad = |m: String| Err(MsDeformAttnConfigError::Invalid(m));
        if self.d_model == 0 || self.n_levels == 0 || self.n_heads == 0 || self.n_points == 0 {
            return bad(format!(
                "d_model ({}), n_levels ({}), n_heads ({}) and n_points ({}) must be positive",
                self.d_model, self.n_levels, self.n_heads, self.n_points
            ));
        }
        if !self.d_model.is_multiple_of(self.n_heads) {
            return bad(format!(
                "d_model {} is not divisible by {} heads",
                self.d_model, self.n_heads
            ));
        }
        Ok(())
    }

    /// Builds the module with the reference's initialisation (see [`MsDeformAttn`]), or the
    /// validation error.
    pub fn try_init(&self, device: &Device) -> Result<MsDeformAttn, MsDeformAttnConfigError> {
        self.validate()?;
        let c = self.d_model;
        let (m, l, p) = (self.n_heads, self.n_levels, self.n_points);
        let zeros = |d_out: usize| {
            LinearConfig::new(c, d_out)
                .with_initializer(Initializer::Zeros)
                .init(device)
        };
        let xavier = || {
            let mut lin = LinearConfig::new(c, c)
                .with_bias(false)
                .with_initializer(Initializer::XavierUniform { gain: 1.0 })
                .init(device);
            lin.bias = Some(Param::from_tensor(Tensor::zeros([c], device)));
            lin
        };
        let mut sampling_offsets = zeros(m * l * p * 2);
        sampling_offsets.bias = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(directional_grid_bias(m, l, p), [m * l * p * 2]),
            device,
        )));
        Ok(MsDeformAttn {
            sampling_offsets,
            attention_weights: zeros(m * l * p),
            value_proj: xavier(),
            output_proj: xavier(),
            n_levels: l,
            n_heads: m,
            n_points: p,
        })
    }

    /// Like [`try_init`](Self::try_init); panics on an invalid configuration.
    pub fn init(&self, device: &Device) -> MsDeformAttn {
        self.try_init(device).unwrap_or_else(|e| panic!("{e}"))
    }
}

/// The reference's initial sampling offsets (the bias of `sampling_offsets`): head h points in
/// direction θ_h = 2πh/heads, scaled so the larger of |cos θ|, |sin θ| is 1, and point p lies
/// p + 1 such steps out, on every level — a ring of directions with growing radii.
///
/// Layout `[heads, levels, points, 2]` flattened, `(x, y)` in level pixels.
pub fn directional_grid_bias(heads: usize, levels: usize, points: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(heads * levels * points * 2);
    for h in 0..heads {
        // f32 like the reference's torch.arange(dtype=float32).
        let theta = h as f32 * (2.0 * std::f32::consts::PI / heads as f32);
        let (x, y) = (theta.cos(), theta.sin());
        let norm = x.abs().max(y.abs());
        for _ in 0..levels {
            for p in 0..points {
                let r = (p + 1) as f32;
                out.push(x / norm * r);
                out.push(y / norm * r);
            }
        }
    }
    out
}

/// Multi-scale deformable attention: per query, `sampling_offsets` (a linear map of the query)
/// move P points per head and level away from the query's reference point (offsets in level
/// pixels), `attention_weights` (softmax over the L·P points of a head) weigh their bilinear
/// samples of the projected values.
///
/// Initialisation as the reference: offset weights 0 and bias [`directional_grid_bias`],
/// attention weights and bias 0 (uniform attention), Xavier-uniform value and output
/// projections with zero biases.
#[derive(Module, Debug)]
pub struct MsDeformAttn {
    /// Query → offsets, `C → heads·L·P·2` (layout `[heads, L, P, (x, y)]`).
    pub sampling_offsets: Linear,
    /// Query → attention logits, `C → heads·L·P`.
    pub attention_weights: Linear,
    /// Input → values, `C → C`.
    pub value_proj: Linear,
    /// Output projection, `C → C`.
    pub output_proj: Linear,
    /// Levels L.
    pub n_levels: usize,
    /// Heads.
    pub n_heads: usize,
    /// Points P per head and level.
    pub n_points: usize,
}

impl MsDeformAttn {
    /// Sampling locations (normalised to `[0, 1]`) and attention weights (softmax over each
    /// head's L·P points) of the queries.
    ///
    /// # Shapes
    /// - `query`: `[B, Q, C]`
    /// - `reference_points`: `[B or 1, Q, L, 2]`, `(x, y)` in `[0, 1]`
    /// - returns `([B, Q, heads, L, P, 2], [B, Q, heads, L, P])`
    pub fn sampling(
        &self,
        query: Tensor<3>,
        reference_points: Tensor<4>,
        spatial_shapes: &[(usize, usize)],
    ) -> (Tensor<6>, Tensor<5>) {
        let [b, q, _] = query.dims();
        let (m, l, p) = (self.n_heads, self.n_levels, self.n_points);
        assert_eq!(spatial_shapes.len(), l, "expected {l} levels");
        let rq = reference_points.dims()[0];
        let offsets = self
            .sampling_offsets
            .forward(query.clone())
            .reshape([b, q, m, l, p, 2]);
        let weights = softmax(
            self.attention_weights
                .forward(query)
                .reshape([b, q, m, l * p]),
            3,
        )
        .reshape([b, q, m, l, p]);
        // Offsets are in level pixels: divide by (W_l, H_l).
        let inv: Vec<f32> = spatial_shapes
            .iter()
            .flat_map(|&(h, w)| [1.0 / w as f32, 1.0 / h as f32])
            .collect();
        let inv =
            Tensor::<6>::from_data(TensorData::new(inv, [1, 1, 1, l, 1, 2]), &offsets.device());
        let locations = reference_points.reshape([rq, q, 1, l, 1, 2]) + offsets * inv;
        (locations, weights)
    }

    /// # Shapes
    /// - `query`: `[B, Q, C]` (the encoder passes tokens + positional encoding)
    /// - `reference_points`: `[B or 1, Q, L, 2]`, `(x, y)` in `[0, 1]`
    /// - `input_flatten`: `[B, S, C]`, levels flattened and concatenated as `spatial_shapes`
    /// - `spatial_shapes`: `(H_l, W_l)` per level
    /// - returns `[B, Q, C]`
    ///
    /// eq. `deformable attention 1`: Σ_l Σ_n A_{q,l,n} φ_v Z^(l)(p_q + Δp_{q,l,n}) with
    /// Σ_{l,n} A_{q,l,n} = 1 (the softmax), φ_v = `value_proj`, Δp from `sampling_offsets` and
    /// the bilinear sampling of [`ms_deform_attn_core`]. Differences, Deformable DETR's form: the
    /// sum runs per head (`n_heads` heads, each with its own A summing to 1), and the heads'
    /// outputs are concatenated and passed through `output_proj`, which the paper's formula omits.
    pub fn forward(
        &self,
        query: Tensor<3>,
        reference_points: Tensor<4>,
        input_flatten: Tensor<3>,
        spatial_shapes: &[(usize, usize)],
    ) -> Tensor<3> {
        let [b, s, c] = input_flatten.dims();
        let m = self.n_heads;
        let value = self
            .value_proj
            .forward(input_flatten)
            .reshape([b, s, m, c / m]);
        let (locations, weights) = self.sampling(query, reference_points, spatial_shapes);
        let out = ms_deform_attn_core(value, spatial_shapes, locations, weights);
        self.output_proj.forward(out)
    }
}
