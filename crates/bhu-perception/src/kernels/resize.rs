//! Bilinear resizing of NCHW maps in one pass, with its backward pass (burn's Flex
//! `interpolate` is a per-element loop in both directions). Per axis, output index `o` of a
//! length-`n_in` → `n_out` resize reads
//!
//! ```text
//! src = o·(n_in − 1)/(n_out − 1)            (align_corners = true; 0 when n_out = 1)
//! src = max(0, (o + ½)·n_in/n_out − ½)      (align_corners = false, PyTorch's half-pixel rule)
//! i₀ = ⌊src⌋,  i₁ = min(i₀ + 1, n_in − 1),  λ = src − i₀,  out = (1 − λ)·in[i₀] + λ·in[i₁]
//! ```
//!
//! (rows and columns separably). The backward pass adds each output gradient to the four
//! source pixels with the same weights, one (n, c) plane per parallel task.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, Flex, TensorMetadata};
use burn::tensor::{Tensor, TensorData};
use rayon::prelude::*;

use super::{dims4, f32_data, flex_tensor};

/// Bilinear resizing as a backend operation.
#[backend_extension(Flex, Autodiff)]
pub trait ResizeBackend: Backend {
    /// # Shapes
    /// `x` `[N, C, H, W]` → `[N, C, size[0], size[1]]`
    fn resize_bilinear(
        x: FloatTensor<Self>,
        size: [usize; 2],
        align_corners: bool,
    ) -> FloatTensor<Self>;
}

/// The backward pass of [`ResizeBackend::resize_bilinear`] on a concrete backend.
pub trait ResizeGrad: Backend {
    /// The input gradient (`in_shape`) from the output gradient.
    fn resize_bilinear_backward(
        grad: FloatTensor<Self>,
        in_shape: [usize; 4],
        align_corners: bool,
    ) -> FloatTensor<Self>;
}

/// `(i₀, i₁, λ)` of every output index along one axis.
fn taps(n_in: usize, n_out: usize, align_corners: bool) -> Vec<(usize, usize, f32)> {
    (0..n_out)
        .map(|o| {
            let src = if align_corners {
                if n_out > 1 {
                    o as f32 * (n_in - 1) as f32 / (n_out - 1) as f32
                } else {
                    0.0
                }
            } else {
                ((o as f32 + 0.5) * n_in as f32 / n_out as f32 - 0.5).max(0.0)
            };
            let i0 = (src.floor() as usize).min(n_in - 1);
            let i1 = (i0 + 1).min(n_in - 1);
            (i0, i1, src - i0 as f32)
        })
        .collect()
}

impl ResizeBackend for Flex {
    fn resize_bilinear(x: FlexTensor, [ho, wo]: [usize; 2], align_corners: bool) -> FlexTensor {
        let [n, c, h, w] = dims4(&x, "resize input");
        let data = f32_data(&x);
        let mut out = vec![0.0f32; n * c * ho * wo];
        if out.is_empty() || h * w == 0 {
            return flex_tensor(out, &[n, c, ho, wo]);
        }
        let (ty, tx) = (taps(h, ho, align_corners), taps(w, wo, align_corners));
        out.par_chunks_mut(ho * wo)
            .zip(data.par_chunks(h * w))
            .for_each(|(o, plane)| {
                for (oy, &(y0, y1, ly)) in ty.iter().enumerate() {
                    let (r0, r1) = (&plane[y0 * w..][..w], &plane[y1 * w..][..w]);
                    for (v, &(x0, x1, lx)) in o[oy * wo..][..wo].iter_mut().zip(&tx) {
                        let top = r0[x0] + lx * (r0[x1] - r0[x0]);
                        let bottom = r1[x0] + lx * (r1[x1] - r1[x0]);
                        *v = top + ly * (bottom - top);
                    }
                }
            });
        flex_tensor(out, &[n, c, ho, wo])
    }
}

impl ResizeGrad for Flex {
    fn resize_bilinear_backward(
        grad: FlexTensor,
        [n, c, h, w]: [usize; 4],
        align_corners: bool,
    ) -> FlexTensor {
        let [gn, gc, ho, wo] = dims4(&grad, "resize gradient");
        assert_eq!((gn, gc), (n, c), "gradient batch and channels");
        let g = f32_data(&grad);
        let mut dx = vec![0.0f32; n * c * h * w];
        if dx.is_empty() || ho * wo == 0 {
            return flex_tensor(dx, &[n, c, h, w]);
        }
        let (ty, tx) = (taps(h, ho, align_corners), taps(w, wo, align_corners));
        dx.par_chunks_mut(h * w)
            .zip(g.par_chunks(ho * wo))
            .for_each(|(d, gp)| {
                for (oy, &(y0, y1, ly)) in ty.iter().enumerate() {
                    for (ox, &(x0, x1, lx)) in tx.iter().enumerate() {
                        let v = gp[oy * wo + ox];
                        let (top, bottom) = (v * (1.0 - ly), v * ly);
                        d[y0 * w + x0] += top * (1.0 - lx);
                        d[y0 * w + x1] += top * lx;
                        d[y1 * w + x0] += bottom * (1.0 - lx);
                        d[y1 * w + x1] += bottom * lx;
                    }
                }
            });
        flex_tensor(dx, &[n, c, h, w])
    }
}

#[derive(Debug)]
struct ResizeStep;

impl<B: Backend + ResizeGrad> Backward<B, 1> for ResizeStep {
    type State = ([usize; 4], bool);

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (in_shape, align_corners) = ops.state;
        if let Some(node) = node {
            grads.register::<B>(
                node.id,
                B::resize_bilinear_backward(grad, in_shape, align_corners),
            );
        }
    }
}

impl<B, C> ResizeBackend for Autodiff<B, C>
where
    B: Backend + ResizeBackend + ResizeGrad,
    C: CheckpointStrategy,
{
    fn resize_bilinear(
        x: FloatTensor<Self>,
        size: [usize; 2],
        align_corners: bool,
    ) -> FloatTensor<Self> {
        let prep = ResizeStep
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful();
        let x = x.into_primitive();
        let in_shape: [usize; 4] = x
            .shape()
            .to_vec()
            .try_into()
            .unwrap_or_else(|d| panic!("resize expects [N, C, H, W], got {d:?}"));
        match prep {
            OpsKind::Tracked(prep) => prep.finish(
                (in_shape, align_corners),
                B::resize_bilinear(x, size, align_corners),
            ),
            OpsKind::UnTracked(prep) => prep.finish(B::resize_bilinear(x, size, align_corners)),
        }
    }
}

/// Bilinear resize of `x` (`[N, C, H, W]`) to `size`: the kernel on Flex devices,
/// [`resize_bilinear_matmul`] elsewhere.
pub fn resize_bilinear(x: Tensor<4>, size: [usize; 2], align_corners: bool) -> Tensor<4> {
    if !super::is_flex(&x.device()) {
        return resize_bilinear_matmul(x, size, align_corners);
    }
    Tensor::<4>::from_dispatch(<Dispatch as ResizeBackend>::resize_bilinear(
        x.into_dispatch(),
        size,
        align_corners,
    ))
}

/// The interpolation matrix R `[n_out, n_in]` of one axis: row o holds 1 − λ at i₀ and λ at i₁.
fn axis_matrix(n_in: usize, n_out: usize, align_corners: bool) -> Vec<f32> {
    let mut r = vec![0.0f32; n_out * n_in];
    if n_in == 0 {
        return r;
    }
    for (o, (i0, i1, l)) in taps(n_in, n_out, align_corners).into_iter().enumerate() {
        r[o * n_in + i0] += 1.0 - l;
        r[o * n_in + i1] += l;
    }
    r
}

/// The same resize as two matrix products, out = R_h · x · R_wᵀ, with burn's generic (and
/// differentiable) matmul: burn 0.22's GPU backends have no backward pass for bilinear
/// `interpolate`. Equal to the kernel up to rounding.
///
/// # Shapes
/// `x` `[N, C, H, W]` → `[N, C, size[0], size[1]]`
pub fn resize_bilinear_matmul(
    x: Tensor<4>,
    [ho, wo]: [usize; 2],
    align_corners: bool,
) -> Tensor<4> {
    let [n, c, h, w] = x.dims();
    let device = x.device();
    let rw_t = Tensor::<2>::from_data(
        TensorData::new(axis_matrix(w, wo, align_corners), [wo, w]),
        &device,
    )
    .transpose()
    .unsqueeze::<4>()
    .expand([n, c, w, wo]);
    let rh = Tensor::<2>::from_data(
        TensorData::new(axis_matrix(h, ho, align_corners), [ho, h]),
        &device,
    )
    .unsqueeze::<4>()
    .expand([n, c, ho, h]);
    rh.matmul(x.matmul(rw_t))
}
