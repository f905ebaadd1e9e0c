//! Element-wise activations in one pass each way (burn composes leaky ReLU from a comparison and
//! a masked select, and GELU's backward from several element-wise tensors):
//!
//! ```text
//! leaky ReLU:  y = x (x > 0), α·x (x ≤ 0);        y' = 1 (x > 0), α (x ≤ 0)
//! GELU:        y = x·Φ(x), Φ(x) = ½(1 + erf(x/√2));  y' = Φ(x) + x·φ(x), φ(x) = e^(−x²/2)/√(2π)
//! ```
//!
//! (exact GELU, as PyTorch's default and burn's `gelu`).

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, Flex, TensorMetadata};
use burn::tensor::Tensor;
use rayon::prelude::*;

use super::{f32_data, flex_tensor};

/// Elements per parallel chunk.
const CHUNK: usize = 1 << 14;

/// An element-wise activation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Activation {
    /// Leaky ReLU with the negative slope α.
    LeakyRelu(f32),
    /// Exact GELU.
    Gelu,
}

impl Activation {
    #[inline]
    fn value(self, x: f32) -> f32 {
        match self {
            Activation::LeakyRelu(a) => {
                if x > 0.0 {
                    x
                } else {
                    a * x
                }
            }
            Activation::Gelu => x * 0.5 * (1.0 + libm::erff(x * std::f32::consts::FRAC_1_SQRT_2)),
        }
    }

    #[inline]
    fn derivative(self, x: f32) -> f32 {
        match self {
            Activation::LeakyRelu(a) => {
                if x > 0.0 {
                    1.0
                } else {
                    a
                }
            }
            Activation::Gelu => {
                let cdf = 0.5 * (1.0 + libm::erff(x * std::f32::consts::FRAC_1_SQRT_2));
                let pdf = (-0.5 * x * x).exp()
                    * (0.5 * std::f32::consts::FRAC_2_SQRT_PI * std::f32::consts::FRAC_1_SQRT_2);
                cdf + x * pdf
            }
        }
    }
}

/// Element-wise activations as a backend operation.
#[backend_extension(Flex, Autodiff)]
pub trait ActivationBackend: Backend {
    /// `f(x)` element-wise; any shape.
    fn activation(x: FloatTensor<Self>, activation: Activation) -> FloatTensor<Self>;
}

/// The backward pass of [`ActivationBackend::activation`] on a concrete backend.
pub trait ActivationGrad: Backend {
    /// `grad · f'(x)` element-wise.
    fn activation_backward(
        x: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        activation: Activation,
    ) -> FloatTensor<Self>;
}

impl ActivationBackend for Flex {
    fn activation(x: FlexTensor, activation: Activation) -> FlexTensor {
        let shape = x.shape().to_vec();
        let data = f32_data(&x);
        let mut out = vec![0.0f32; data.len()];
        out.par_chunks_mut(CHUNK)
            .zip(data.par_chunks(CHUNK))
            .for_each(|(o, x)| {
                for (o, &x) in o.iter_mut().zip(x) {
                    *o = activation.value(x);
                }
            });
        flex_tensor(out, &shape)
    }
}

impl ActivationGrad for Flex {
    fn activation_backward(x: FlexTensor, grad: FlexTensor, activation: Activation) -> FlexTensor {
        let shape = x.shape().to_vec();
        assert_eq!(grad.shape().to_vec(), shape, "gradient shape");
        let (data, g) = (f32_data(&x), f32_data(&grad));
        let mut out = vec![0.0f32; data.len()];
        out.par_chunks_mut(CHUNK)
            .zip(data.par_chunks(CHUNK).zip(g.par_chunks(CHUNK)))
            .for_each(|(o, (x, g))| {
                for ((o, &x), &g) in o.iter_mut().zip(x).zip(g) {
                    *o = g * activation.derivative(x);
                }
            });
        flex_tensor(out, &shape)
    }
}

#[derive(Debug)]
struct ActivationStep;

impl<B: Backend + ActivationGrad> Backward<B, 1> for ActivationStep {
    type State = (FloatTensor<B>, Activation);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, activation) = ops.state;
        if let Some(node) = node {
            grads.register::<B>(node.id, B::activation_backward(x, grad, activation));
        }
    }
}

impl<B, C> ActivationBackend for Autodiff<B, C>
where
    B: Backend + ActivationBackend + ActivationGrad,
    C: CheckpointStrategy,
{
    fn activation(x: FloatTensor<Self>, activation: Activation) -> FloatTensor<Self> {
        let prep = ActivationStep
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful();
        let x = x.into_primitive();
        match prep {
            OpsKind::Tracked(prep) => {
                let out = B::activation(x.clone(), activation);
                prep.finish((x, activation), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::activation(x, activation)),
        }
    }
}

/// `activation(x)`: the one-pass kernel on Flex devices, burn's `leaky_relu` / `gelu` elsewhere.
pub fn activate<const D: usize>(x: Tensor<D>, activation: Activation) -> Tensor<D> {
    if !super::is_flex(&x.device()) {
        return match activation {
            Activation::LeakyRelu(a) => burn::tensor::activation::leaky_relu(x, a as f64),
            Activation::Gelu => burn::tensor::activation::gelu(x),
        };
    }
    Tensor::<D>::from_dispatch(<Dispatch as ActivationBackend>::activation(
        x.into_dispatch(),
        activation,
    ))
}
