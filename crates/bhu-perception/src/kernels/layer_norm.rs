//! LayerNorm over the last dimension in one pass each way (burn 0.22's autodiff composes it
//! from nine element-wise and reduction tensors forward, and as many backward). Per row of
//! length C:
//!
//! ```text
//! μ = Σ x / C,   σ² = Σ (x − μ)² / C,   r = 1/√(σ² + ε),   x̂ = (x − μ)·r,   y = γ ⊙ x̂ + β
//! ∂L/∂x = r · (ĝ − mean(ĝ) − x̂ · mean(ĝ ⊙ x̂)),  ĝ = γ ⊙ g
//! ∂L/∂γ = Σ_rows g ⊙ x̂,   ∂L/∂β = Σ_rows g
//! ```
//!
//! Row sums run over 16 fixed lanes added in a fixed order; the parameter gradients are summed
//! per fixed block of rows and the blocks added in order, so results do not depend on the thread
//! count.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, Flex, TensorMetadata};
use burn::nn::LayerNorm;
use burn::tensor::Tensor;
use rayon::prelude::*;

use super::{f32_data, flex_tensor};

/// Rows per parallel piece (and per parameter-gradient partial sum).
const ROWS_PER_BLOCK: usize = 256;

/// Lanes of the row sums.
const LANES: usize = 16;

/// LayerNorm as a backend operation.
#[backend_extension(Flex, Autodiff)]
pub trait LayerNormBackend: Backend {
    /// `γ ⊙ (x − μ)/√(σ² + ε) + β` over the last dimension of `x` (any rank); `γ`, `β` `[C]`.
    fn layer_norm_rows(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self>;
}

/// The forward pass keeping `x̂`'s statistics, and the backward pass, on a concrete backend.
pub trait LayerNormGrad: Backend {
    /// `(y, [rows, 2] = (μ, r) per row)`.
    fn layer_norm_saving(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);

    /// `[∂L/∂x, ∂L/∂γ, ∂L/∂β]`.
    fn layer_norm_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        stats: FloatTensor<Self>,
        grad: FloatTensor<Self>,
    ) -> [FloatTensor<Self>; 3];
}

/// `Σ a[i]·b[i]` over 16 lanes, added in a fixed order.
#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let (ac, ar) = a.split_at(a.len() / LANES * LANES);
    let (bc, br) = b.split_at(ac.len());
    for (ca, cb) in ac.chunks_exact(LANES).zip(bc.chunks_exact(LANES)) {
        for ((o, &x), &y) in acc.iter_mut().zip(ca).zip(cb) {
            *o += x * y;
        }
    }
    let mut s = 0.0f32;
    for (&x, &y) in ar.iter().zip(br) {
        s += x * y;
    }
    acc.iter().sum::<f32>() + s
}

/// `Σ a[i]` over 16 lanes, added in a fixed order.
#[inline(always)]
fn sum(a: &[f32]) -> f32 {
    let mut acc = [0.0f32; LANES];
    let (ac, ar) = a.split_at(a.len() / LANES * LANES);
    for ca in ac.chunks_exact(LANES) {
        for (o, &x) in acc.iter_mut().zip(ca) {
            *o += x;
        }
    }
    acc.iter().sum::<f32>() + ar.iter().sum::<f32>()
}

/// `(rows, C)` of a tensor normalised over its last dimension.
fn rows_c(t: &FlexTensor) -> (usize, usize) {
    let s = t.shape().to_vec();
    let c = *s.last().expect("layer norm of a scalar");
    (s.iter().product::<usize>() / c.max(1), c)
}

/// Forward on slices: `(y, (μ, r) per row)`.
fn forward_f32(x: &[f32], c: usize, gamma: &[f32], beta: &[f32], eps: f32) -> (Vec<f32>, Vec<f32>) {
    assert!(
        gamma.len() == c && beta.len() == c,
        "layer norm: γ and β must be [C]"
    );
    let rows = x.len() / c.max(1);
    let mut y = vec![0.0f32; x.len()];
    let mut stats = vec![0.0f32; 2 * rows];
    if c == 0 {
        return (y, stats);
    }
    let inv_c = 1.0 / c as f32;
    y.par_chunks_mut(ROWS_PER_BLOCK * c)
        .zip(stats.par_chunks_mut(ROWS_PER_BLOCK * 2))
        .zip(x.par_chunks(ROWS_PER_BLOCK * c))
        .for_each(|((y, st), x)| {
            let mut centred = vec![0.0f32; c];
            for ((y, st), x) in y.chunks_mut(c).zip(st.chunks_mut(2)).zip(x.chunks(c)) {
                let mean = sum(x) * inv_c;
                for (o, &v) in centred.iter_mut().zip(x) {
                    *o = v - mean;
                }
                let var = dot(&centred, &centred) * inv_c;
                let r = 1.0 / (var + eps).sqrt();
                for (((o, &v), &g), &b) in y.iter_mut().zip(&centred).zip(gamma).zip(beta) {
                    *o = v * r * g + b;
                }
                st[0] = mean;
                st[1] = r;
            }
        });
    (y, stats)
}

/// Backward on slices: `(∂L/∂x, ∂L/∂γ, ∂L/∂β)`.
fn backward_f32(
    x: &[f32],
    c: usize,
    gamma: &[f32],
    stats: &[f32],
    grad: &[f32],
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    assert_eq!(grad.len(), x.len(), "layer norm: gradient size");
    let mut dx = vec![0.0f32; x.len()];
    if c == 0 {
        return (dx, vec![0.0; c], vec![0.0; c]);
    }
    let inv_c = 1.0 / c as f32;
    let partials: Vec<Vec<f32>> = dx
        .par_chunks_mut(ROWS_PER_BLOCK * c)
        .zip(x.par_chunks(ROWS_PER_BLOCK * c))
        .zip(grad.par_chunks(ROWS_PER_BLOCK * c))
        .zip(stats.par_chunks(ROWS_PER_BLOCK * 2))
        .map(|(((dx, x), g), st)| {
            // [∂γ; ∂β] of this block.
            let mut part = vec![0.0f32; 2 * c];
            let (mut xhat, mut ghat) = (vec![0.0f32; c], vec![0.0f32; c]);
            for (((dx, x), g), st) in dx
                .chunks_mut(c)
                .zip(x.chunks(c))
                .zip(g.chunks(c))
                .zip(st.chunks(2))
            {
                let (mean, r) = (st[0], st[1]);
                for ((((xh, gh), &v), &gv), &ga) in xhat
                    .iter_mut()
                    .zip(ghat.iter_mut())
                    .zip(x)
                    .zip(g)
                    .zip(gamma)
                {
                    *xh = (v - mean) * r;
                    *gh = gv * ga;
                }
                let mg = sum(&ghat) * inv_c;
                let mgx = dot(&ghat, &xhat) * inv_c;
                for ((o, &gh), &xh) in dx.iter_mut().zip(&ghat).zip(&xhat) {
                    *o = r * (gh - mg - xh * mgx);
                }
                let (dgamma, dbeta) = part.split_at_mut(c);
                for (((dgm, dbt), &gv), &xh) in
                    dgamma.iter_mut().zip(dbeta.iter_mut()).zip(g).zip(&xhat)
                {
                    *dgm += gv * xh;
                    *dbt += gv;
                }
            }
            part
        })
        .collect();
    let mut total = vec![0.0f32; 2 * c];
    for part in &partials {
        for (o, &v) in total.iter_mut().zip(part) {
            *o += v;
        }
    }
    let dbeta = total.split_off(c);
    (dx, total, dbeta)
}

impl LayerNormGrad for Flex {
    fn layer_norm_saving(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        epsilon: f64,
    ) -> (FlexTensor, FlexTensor) {
        let shape = x.shape().to_vec();
        let (rows, c) = rows_c(&x);
        let (y, stats) = forward_f32(
            &f32_data(&x),
            c,
            &f32_data(&gamma),
            &f32_data(&beta),
            epsilon as f32,
        );
        (flex_tensor(y, &shape), flex_tensor(stats, &[rows, 2]))
    }

    fn layer_norm_backward(
        x: FlexTensor,
        gamma: FlexTensor,
        stats: FlexTensor,
        grad: FlexTensor,
    ) -> [FlexTensor; 3] {
        let shape = x.shape().to_vec();
        let (_, c) = rows_c(&x);
        let (dx, dgamma, dbeta) = backward_f32(
            &f32_data(&x),
            c,
            &f32_data(&gamma),
            &f32_data(&stats),
            &f32_data(&grad),
        );
        [
            flex_tensor(dx, &shape),
            flex_tensor(dgamma, &[c]),
            flex_tensor(dbeta, &[c]),
        ]
    }
}

impl LayerNormBackend for Flex {
    fn layer_norm_rows(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        epsilon: f64,
    ) -> FlexTensor {
        Self::layer_norm_saving(x, gamma, beta, epsilon).0
    }
}

#[derive(Debug)]
struct LayerNormStep;

impl<B: Backend + LayerNormGrad> Backward<B, 3> for LayerNormStep {
    type State = (FloatTensor<B>, FloatTensor<B>, FloatTensor<B>);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_gamma, node_beta] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, gamma, stats) = ops.state;
        let [dx, dgamma, dbeta] = B::layer_norm_backward(x, gamma, stats, grad);
        for (node, g) in [(node_x, dx), (node_gamma, dgamma), (node_beta, dbeta)] {
            if let Some(node) = node {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

impl<B, C> LayerNormBackend for Autodiff<B, C>
where
    B: Backend + LayerNormBackend + LayerNormGrad,
    C: CheckpointStrategy,
{
    fn layer_norm_rows(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self> {
        let prep = LayerNormStep
            .prepare::<C>([x.node(), gamma.node(), beta.node()])
            .compute_bound()
            .stateful();
        let (x, gamma, beta) = (
            x.into_primitive(),
            gamma.into_primitive(),
            beta.into_primitive(),
        );
        match prep {
            OpsKind::Tracked(prep) => {
                let (y, stats) = B::layer_norm_saving(x.clone(), gamma.clone(), beta, epsilon);
                prep.finish((x, gamma, stats), y)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::layer_norm_rows(x, gamma, beta, epsilon)),
        }
    }
}

/// `ln.forward(x)`: through the kernel on Flex devices (f32), burn's own LayerNorm elsewhere.
///
/// # Shapes
/// `x` `[..., C]` → the same shape.
pub fn layer_norm<const D: usize>(ln: &LayerNorm, x: Tensor<D>) -> Tensor<D> {
    let device = x.device();
    let epsilon = match epsilon_of(ln) {
        Some(e) if super::is_flex(&device) && x.dtype() == burn::tensor::DType::F32 => e,
        _ => return ln.forward(x),
    };
    let gamma = ln.gamma.val();
    let beta = match &ln.beta {
        Some(b) => b.val(),
        None => gamma.zeros_like(),
    };
    Tensor::<D>::from_dispatch(<Dispatch as LayerNormBackend>::layer_norm_rows(
        x.into_dispatch(),
        gamma.into_dispatch(),
        beta.into_dispatch(),
        epsilon,
    ))
}

/// The ε of a burn `LayerNorm` (a private field in burn 0.22), read from its display
/// (`LayerNorm {d_model: 6, epsilon: 0.00001, …}`; Rust's float display round-trips).
pub fn epsilon_of(ln: &LayerNorm) -> Option<f64> {
    let text = ln.to_string();
    let rest = &text[text.find("epsilon: ")? + "epsilon: ".len()..];
    let end = rest.find([',', '}']).unwrap_or(rest.len());
    rest[..end].trim().parse().ok()
}
