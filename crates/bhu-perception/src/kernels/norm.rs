//! Training-mode batch normalisation in two passes forward and two backward (burn's default
//! composes it from about ten element-wise tensors each way). Per channel c over the
//! `M = N·L` values (L = the spatial size):
//!
//! ```text
//! μ_c = Σ x / M,   σ²_c = Σ (x − μ_c)² / M,   x̂ = (x − μ_c)/√(σ²_c + ε),   y = γ_c·x̂ + β_c
//! ∂L/∂β_c = Σ g,   ∂L/∂γ_c = Σ g·x̂,   ∂L/∂x = γ_c/√(σ²_c + ε) · (g − Σg/M − x̂·Σ(g·x̂)/M)
//! ```
//!
//! Channel sums accumulate in f64, one channel per parallel task, so results do not depend on
//! the thread count. The running statistics are updated as burn's `BatchNorm` does.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, Flex, TensorMetadata};
use burn::nn::BatchNorm;
use burn::tensor::Tensor;
use rayon::prelude::*;

use super::{f32_data, flex_tensor};

/// Batch normalisation as backend operations.
#[backend_extension(Flex, Autodiff)]
pub trait BatchNormBackend: Backend {
    /// Per-channel batch mean and biased variance, `[2, C]`, of `x` `[N, C, …]` (no gradient).
    fn batch_norm_stats(x: FloatTensor<Self>) -> FloatTensor<Self>;

    /// `γ·(x − μ)/√(σ² + ε) + β` with `stats = [μ; σ²]` the batch statistics of `x` (from
    /// [`batch_norm_stats`](Self::batch_norm_stats)); the gradient treats them as functions of
    /// `x` (training mode).
    fn batch_norm_apply(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        stats: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self>;
}

/// The backward pass of [`BatchNormBackend::batch_norm_apply`] on a concrete backend.
pub trait BatchNormGrad: Backend {
    /// `[∂L/∂x, ∂L/∂γ, ∂L/∂β]`.
    fn batch_norm_apply_backward(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        stats: FloatTensor<Self>,
        epsilon: f64,
        grad: FloatTensor<Self>,
    ) -> [FloatTensor<Self>; 3];
}

/// `(N, C, L)` of an `[N, C, …]` tensor.
fn ncl(t: &FlexTensor) -> (usize, usize, usize) {
    let s = t.shape().to_vec();
    assert!(s.len() >= 2, "batch norm expects [N, C, ...], got {s:?}");
    (s[0], s[1], s[2..].iter().product())
}

/// Applies `f(channel, &mut [values of one (n, c) plane])` for every plane, in parallel.
fn per_plane(out: &mut [f32], c: usize, l: usize, f: impl Fn(usize, usize, &mut [f32]) + Sync) {
    if l == 0 {
        return;
    }
    out.par_chunks_mut(l)
        .enumerate()
        .for_each(|(plane, o)| f(plane, plane % c, o));
}

/// Per channel, f64 sums of `f(plane index, value index)` over its planes.
fn channel_sums(n: usize, c: usize, l: usize, f: impl Fn(usize, usize) -> f64 + Sync) -> Vec<f64> {
    (0..c)
        .into_par_iter()
        .map(|ch| {
            let mut acc = 0.0f64;
            for img in 0..n {
                let plane = img * c + ch;
                for i in 0..l {
                    acc += f(plane, i);
                }
            }
            acc
        })
        .collect()
}

impl BatchNormBackend for Flex {
    fn batch_norm_stats(x: FlexTensor) -> FlexTensor {
        let (n, c, l) = ncl(&x);
        let data = f32_data(&x);
        let m = (n * l).max(1) as f64;
        let mean = channel_sums(n, c, l, |p, i| data[p * l + i] as f64);
        let mean: Vec<f64> = mean.iter().map(|s| s / m).collect();
        let var = channel_sums(n, c, l, |p, i| {
            let d = data[p * l + i] as f64 - mean[p % c];
            d * d
        });
        let mut out: Vec<f32> = mean.iter().map(|&v| v as f32).collect();
        out.extend(var.iter().map(|s| (s / m) as f32));
        flex_tensor(out, &[2, c])
    }

    fn batch_norm_apply(
        x: FlexTensor,
        gamma: FlexTensor,
        beta: FlexTensor,
        stats: FlexTensor,
        epsilon: f64,
    ) -> FlexTensor {
        let (_, c, l) = ncl(&x);
        let shape = x.shape().to_vec();
        let (data, g, b, s) = (
            f32_data(&x),
            f32_data(&gamma),
            f32_data(&beta),
            f32_data(&stats),
        );
        assert_eq!(
            (g.len(), b.len(), s.len()),
            (c, c, 2 * c),
            "γ, β and statistics sizes"
        );
        let inv: Vec<f32> = (0..c)
            .map(|ch| (1.0 / (s[c + ch] as f64 + epsilon).sqrt()) as f32)
            .collect();
        let mut out = vec![0.0f32; data.len()];
        per_plane(&mut out, c, l, |plane, ch, o| {
            let (mu, scale, shift) = (s[ch], inv[ch] * g[ch], b[ch]);
            for (o, &v) in o.iter_mut().zip(&data[plane * l..][..l]) {
                *o = (v - mu) * scale + shift;
            }
        });
        flex_tensor(out, &shape)
    }
}

impl BatchNormGrad for Flex {
    fn batch_norm_apply_backward(
        x: FlexTensor,
        gamma: FlexTensor,
        stats: FlexTensor,
        epsilon: f64,
        grad: FlexTensor,
    ) -> [FlexTensor; 3] {
        let (n, c, l) = ncl(&x);
        let shape = x.shape().to_vec();
        let (data, g, s, dy) = (
            f32_data(&x),
            f32_data(&gamma),
            f32_data(&stats),
            f32_data(&grad),
        );
        let inv: Vec<f64> = (0..c)
            .map(|ch| 1.0 / (s[c + ch] as f64 + epsilon).sqrt())
            .collect();
        let xhat = |p: usize, i: usize| (data[p * l + i] as f64 - s[p % c] as f64) * inv[p % c];
        let sum_g = channel_sums(n, c, l, |p, i| dy[p * l + i] as f64);
        let sum_gx = channel_sums(n, c, l, |p, i| dy[p * l + i] as f64 * xhat(p, i));
        let m = (n * l).max(1) as f64;
        let mut dx = vec![0.0f32; data.len()];
        per_plane(&mut dx, c, l, |plane, ch, o| {
            let (mg, mgx, k) = (sum_g[ch] / m, sum_gx[ch] / m, g[ch] as f64 * inv[ch]);
            for (i, o) in o.iter_mut().enumerate() {
                *o = (k * (dy[plane * l + i] as f64 - mg - xhat(plane, i) * mgx)) as f32;
            }
        });
        let dgamma: Vec<f32> = sum_gx.iter().map(|&v| v as f32).collect();
        let dbeta: Vec<f32> = sum_g.iter().map(|&v| v as f32).collect();
        [
            flex_tensor(dx, &shape),
            flex_tensor(dgamma, &[c]),
            flex_tensor(dbeta, &[c]),
        ]
    }
}

#[derive(Debug)]
struct StatsStep;

impl<B: Backend> Backward<B, 1> for StatsStep {
    type State = ();

    // The statistics are constants of the graph (burn detaches them too): no gradient reaches
    // them and none leaves; the normalisation's own backward accounts for their dependence on x.
    fn backward(self, _: Ops<Self::State, 1>, _: &mut Gradients, _: &mut Checkpointer) {}
}

#[derive(Debug)]
struct ApplyStep;

impl<B: Backend + BatchNormGrad> Backward<B, 4> for ApplyStep {
    type State = (FloatTensor<B>, FloatTensor<B>, FloatTensor<B>, f64);

    fn backward(self, ops: Ops<Self::State, 4>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_gamma, node_beta, _] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, gamma, stats, epsilon) = ops.state;
        let [dx, dgamma, dbeta] = B::batch_norm_apply_backward(x, gamma, stats, epsilon, grad);
        for (node, g) in [(node_x, dx), (node_gamma, dgamma), (node_beta, dbeta)] {
            if let Some(node) = node {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

impl<B, C> BatchNormBackend for Autodiff<B, C>
where
    B: Backend + BatchNormBackend + BatchNormGrad,
    C: CheckpointStrategy,
{
    fn batch_norm_stats(x: FloatTensor<Self>) -> FloatTensor<Self> {
        let prep = StatsStep
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful();
        let out = B::batch_norm_stats(x.into_primitive());
        match prep {
            OpsKind::Tracked(prep) => prep.finish((), out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }

    fn batch_norm_apply(
        x: FloatTensor<Self>,
        gamma: FloatTensor<Self>,
        beta: FloatTensor<Self>,
        stats: FloatTensor<Self>,
        epsilon: f64,
    ) -> FloatTensor<Self> {
        let prep = ApplyStep
            .prepare::<C>([x.node(), gamma.node(), beta.node(), stats.node()])
            .compute_bound()
            .stateful();
        let (x, gamma, beta, stats) = (
            x.into_primitive(),
            gamma.into_primitive(),
            beta.into_primitive(),
            stats.into_primitive(),
        );
        match prep {
            OpsKind::Tracked(prep) => {
                let out =
                    B::batch_norm_apply(x.clone(), gamma.clone(), beta, stats.clone(), epsilon);
                prep.finish((x, gamma, stats, epsilon), out)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::batch_norm_apply(x, gamma, beta, stats, epsilon))
            }
        }
    }
}

/// `bn.forward(x)`: in training mode on a Flex autodiff device through the kernels (with the
/// running statistics updated as burn's `BatchNorm` does: `r ← (1 − m)·r + m·batch`, biased
/// variance); otherwise burn's own forward.
///
/// # Shapes
/// `x` `[N, C, …]` → the same shape.
pub fn batch_norm<const D: usize>(bn: &BatchNorm, x: Tensor<D>) -> Tensor<D> {
    let device = x.device();
    if !(device.is_autodiff() && bn.training.is_enabled() && super::is_flex(&device)) {
        return bn.forward(x);
    }
    let stats = Tensor::<2>::from_dispatch(<Dispatch as BatchNormBackend>::batch_norm_stats(
        x.clone().detach().into_dispatch(),
    ));
    let out = Tensor::<D>::from_dispatch(<Dispatch as BatchNormBackend>::batch_norm_apply(
        x.into_dispatch(),
        bn.gamma.val().into_dispatch(),
        bn.beta.val().into_dispatch(),
        stats.clone().into_dispatch(),
        bn.epsilon,
    ));
    let c = stats.dims()[1];
    let mean = stats.clone().narrow(0, 0, 1).reshape([c]);
    let var = stats.narrow(0, 1, 1).reshape([c]);
    let m = bn.momentum;
    let running_mean = bn.running_mean.value_sync().to_device(&device);
    let running_var = bn.running_var.value_sync().to_device(&device);
    bn.running_mean.update(
        running_mean
            .mul_scalar(1.0 - m)
            .add(mean.mul_scalar(m))
            .detach(),
    );
    bn.running_var.update(
        running_var
            .mul_scalar(1.0 - m)
            .add(var.mul_scalar(m))
            .detach(),
    );
    out
}
