//! A 2-D convolution whose weight gradient is one im2col + GEMM per fixed block of output rows.
//!
//! ```text
//! ∂L/∂W[co, ci, i, j] = Σ_n Σ_(oy, ox) G[n, co, oy, ox] · X[n, ci, oy·s_y + i·d_y − p_y, ox·s_x + j·d_x − p_x]
//! ```
//!
//! (zero outside the input). Per block of output rows, `cols[(ci, i, j), pos]` holds the input
//! values and one GEMM `G_block [C_out × pos] · colsᵀ [pos × C_in·k_h·k_w]` gives the block's
//! partial gradient; the partials are summed in block order. The forward pass and the input
//! gradient are Flex's own (`conv2d`, `conv2d_x_backward`).
//!
//! burn's default weight gradient is a convolution of the input with the output gradient as
//! its kernel; at batch 1 (the temporal decoder) Flex runs that on its scalar small-channel path.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, Flex, TensorMetadata};
use burn::module::Param;
use burn::nn::conv::{Conv2d, ConvTranspose2d};
use burn::nn::PaddingConfig2d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::Tensor;
use rayon::prelude::*;

use super::{dims4, f32_data, flex_tensor};

/// Output positions per block of the weight gradient (a whole number of rows, at least one).
const BLOCK_POSITIONS: usize = 4096;

/// A convolution without bias (`groups = 1`) whose backward pass uses
/// [`Conv2dWeightGrad`].
#[backend_extension(Flex, Autodiff)]
pub trait Conv2dBackend: Backend {
    /// # Shapes
    /// - `x`: `[N, C_in, H, W]`
    /// - `weight`: `[C_out, C_in, k_h, k_w]`
    /// - returns `[N, C_out, H_out, W_out]`
    fn conv2d_no_bias(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self>;

    /// The transposed convolution of the convolution `options` (the adjoint of
    /// [`conv2d_no_bias`](Self::conv2d_no_bias) w.r.t. its input), `groups = 1`, no bias.
    ///
    /// # Shapes
    /// - `x`: `[N, C_in, H, W]`
    /// - `weight`: `[C_in, C_out, k_h, k_w]` (burn's and PyTorch's layout)
    /// - `out_shape`: `[N, C_out, H_out, W_out]`, `H_out = (H − 1)·s − 2p + d(k − 1) + p_out + 1`
    fn conv_transpose2d_no_bias(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        out_shape: [usize; 4],
        options: ConvOptions<2>,
    ) -> FloatTensor<Self>;
}

/// The gradients of a convolution on a concrete backend.
pub trait Conv2dGrad: Backend {
    /// `∂L/∂x` (`x_shape`) from the output gradient `grad` and the weight.
    fn conv2d_x_grad(
        grad: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        x_shape: [usize; 4],
        options: ConvOptions<2>,
    ) -> FloatTensor<Self>;

    /// `∂L/∂W` (`[C_out, C_in, k_h, k_w]`) from the input `x` and the output gradient `grad`.
    fn conv2d_weight_grad(
        x: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        kernel_size: [usize; 2],
        options: ConvOptions<2>,
    ) -> FloatTensor<Self>;
}

/// The sizes of one convolution.
#[derive(Clone, Copy, Debug)]
struct Geometry {
    n: usize,
    cin: usize,
    h: usize,
    w: usize,
    cout: usize,
    ho: usize,
    wo: usize,
    kh: usize,
    kw: usize,
    stride: [usize; 2],
    dilation: [usize; 2],
    pad: [usize; 2],
}

impl Geometry {
    fn new(
        x_shape: [usize; 4],
        out_shape: [usize; 4],
        [kh, kw]: [usize; 2],
        o: &ConvOptions<2>,
    ) -> Self {
        let [n, cin, h, w] = x_shape;
        let [gn, cout, ho, wo] = out_shape;
        assert_eq!(gn, n, "batch of the output (gradient)");
        Self {
            n,
            cin,
            h,
            w,
            cout,
            ho,
            wo,
            kh,
            kw,
            stride: o.stride,
            dilation: o.dilation,
            pad: o.padding_begin(),
        }
    }

    /// `C_in·k_h·k_w`, the im2col rows.
    fn kk(&self) -> usize {
        self.cin * self.kh * self.kw
    }

    /// Output rows per block.
    fn block_rows(&self) -> usize {
        (BLOCK_POSITIONS / self.wo.max(1)).max(1)
    }

    /// `(image, first output row)` of every block, in a fixed order.
    fn blocks(&self) -> Vec<(usize, usize)> {
        let rows = self.block_rows();
        (0..self.n)
            .flat_map(|img| (0..self.ho).step_by(rows).map(move |r0| (img, r0)))
            .collect()
    }

    /// The input row and column of output (oy, ox) under kernel tap (i, j), if inside.
    #[inline]
    fn input_row(&self, oy: usize, i: usize) -> Option<usize> {
        let iy = (oy * self.stride[0] + i * self.dilation[0]) as isize - self.pad[0] as isize;
        (iy >= 0 && iy < self.h as isize).then_some(iy as usize)
    }

    /// The output columns `ox` whose input column `ox·s_x + j·d_x − p_x` lies inside the
    /// input, and the input column of the first one.
    #[inline]
    fn valid_cols(&self, j: usize) -> (std::ops::Range<usize>, usize) {
        let (sx, off) = (
            self.stride[1] as isize,
            (j * self.dilation[1]) as isize - self.pad[1] as isize,
        );
        // ox·sx + off ≥ 0 and ≤ w − 1.
        let lo = if off >= 0 { 0 } else { (-off + sx - 1) / sx };
        let hi = (self.w as isize - 1 - off).div_euclid(sx) + 1;
        let (lo, hi) = (lo.max(0) as usize, (hi.max(0) as usize).min(self.wo));
        if lo >= hi {
            return (0..0, 0);
        }
        (lo..hi, (lo as isize * sx + off) as usize)
    }

    /// im2col of output rows `r0 .. r0 + r` of one image: `cols[(ci, i, j), pos]`, `[kk × r·wo]`.
    fn fill_cols(&self, x_img: &[f32], r0: usize, r: usize, out_cols: &mut [f32]) {
        let (h, w, wo, sx) = (self.h, self.w, self.wo, self.stride[1]);
        let np = r * wo;
        out_cols.fill(0.0);
        for ci in 0..self.cin {
            let plane = &x_img[ci * h * w..][..h * w];
            for i in 0..self.kh {
                for j in 0..self.kw {
                    let (cols, ix0) = self.valid_cols(j);
                    let dst = &mut out_cols[((ci * self.kh + i) * self.kw + j) * np..][..np];
                    for (rr, oy) in (r0..r0 + r).enumerate() {
                        let Some(iy) = self.input_row(oy, i) else {
                            continue;
                        };
                        let src = &plane[iy * w..][..w];
                        let out = &mut dst[rr * wo..][cols.clone()];
                        if sx == 1 {
                            out.copy_from_slice(&src[ix0..ix0 + out.len()]);
                        } else {
                            for (o, v) in out.iter_mut().zip(src[ix0..].iter().step_by(sx)) {
                                *o = *v;
                            }
                        }
                    }
                }
            }
        }
    }

    /// col2im, the adjoint of [`fill_cols`](Self::fill_cols) for a block of `cb` channels:
    /// adds `cols[(c, i, j), pos]` into `dx[c, iy, ix]`.
    fn add_cols(&self, in_cols: &[f32], cb: usize, r0: usize, r: usize, dx: &mut [f32]) {
        let (h, w, wo, sx) = (self.h, self.w, self.wo, self.stride[1]);
        let np = r * wo;
        for cl in 0..cb {
            let plane = &mut dx[cl * h * w..][..h * w];
            for i in 0..self.kh {
                for j in 0..self.kw {
                    let (cols, ix0) = self.valid_cols(j);
                    let src = &in_cols[((cl * self.kh + i) * self.kw + j) * np..][..np];
                    for (rr, oy) in (r0..r0 + r).enumerate() {
                        let Some(iy) = self.input_row(oy, i) else {
                            continue;
                        };
                        let row = &mut plane[iy * w..][ix0..];
                        let vals = &src[rr * wo..][cols.clone()];
                        if sx == 1 {
                            for (o, v) in row.iter_mut().zip(vals) {
                                *o += v;
                            }
                        } else {
                            for (o, v) in row.iter_mut().step_by(sx).zip(vals) {
                                *o += v;
                            }
                        }
                    }
                }
            }
        }
    }
}

/// `dst[m × n] = lhs[m × k] · rhs[k × n]` with explicit (row, column) strides, single-threaded
/// (the callers parallelise over fixed blocks).
///
/// # Safety
/// Every `(row, col)` the strides address must lie inside the pointed-to buffers.
#[allow(clippy::too_many_arguments)]
unsafe fn matmul(
    [m, n, k]: [usize; 3],
    dst: *mut f32,
    dst_rs: usize,
    lhs: *const f32,
    [lhs_rs, lhs_cs]: [usize; 2],
    rhs: *const f32,
    [rhs_rs, rhs_cs]: [usize; 2],
) {
    // SAFETY: forwarded to the caller's contract; dst column stride 1.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst,
            1,
            dst_rs as isize,
            false,
            lhs,
            lhs_cs as isize,
            lhs_rs as isize,
            rhs,
            rhs_cs as isize,
            rhs_rs as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// The convolution without bias on plain NCHW slices: per block of output rows,
/// `out[:, block] = W [C_out × kk] · cols [kk × block]`.
///
/// # Shapes
/// `x` `[N, C_in, H, W]`, `weight` `[C_out, C_in, k_h, k_w]`; returns `[N, C_out, H_out, W_out]`.
pub fn conv2d_forward_f32(
    x: &[f32],
    x_shape: [usize; 4],
    weight: &[f32],
    weight_shape: [usize; 4],
    options: &ConvOptions<2>,
) -> (Vec<f32>, [usize; 4]) {
    let [cout, wcin, kh, kw] = weight_shape;
    let [n, cin, h, w] = x_shape;
    assert_eq!(wcin, cin, "weight input channels");
    let out_size = |size: usize, k: usize, s: usize, d: usize, p0: usize, p1: usize| {
        (size + p0 + p1)
            .checked_sub(d * (k - 1) + 1)
            .map(|v| v / s + 1)
            .unwrap_or(0)
    };
    let ho = out_size(
        h,
        kh,
        options.stride[0],
        options.dilation[0],
        options.padding[0].0,
        options.padding[0].1,
    );
    let wo = out_size(
        w,
        kw,
        options.stride[1],
        options.dilation[1],
        options.padding[1].0,
        options.padding[1].1,
    );
    let out_shape = [n, cout, ho, wo];
    let g = Geometry::new(x_shape, out_shape, [kh, kw], options);
    let kk = g.kk();
    let blocks: Vec<Vec<f32>> = g
        .blocks()
        .into_par_iter()
        .map(|(img, r0)| {
            let r = g.block_rows().min(ho - r0);
            let np = r * wo;
            let mut cols = vec![0.0f32; kk * np];
            g.fill_cols(&x[img * cin * h * w..][..cin * h * w], r0, r, &mut cols);
            let mut out = vec![0.0f32; cout * np];
            // SAFETY: out is cout×np, weight cout×kk row-major, cols kk×np row-major.
            unsafe {
                matmul(
                    [cout, np, kk],
                    out.as_mut_ptr(),
                    np,
                    weight.as_ptr(),
                    [kk, 1],
                    cols.as_ptr(),
                    [np, 1],
                );
            }
            out
        })
        .collect();
    let mut out = vec![0.0f32; n * cout * ho * wo];
    for ((img, r0), block) in g.blocks().into_iter().zip(blocks) {
        let np = block.len() / cout.max(1);
        for co in 0..cout {
            out[(img * cout + co) * ho * wo + r0 * wo..][..np]
                .copy_from_slice(&block[co * np..][..np]);
        }
    }
    (out, out_shape)
}

/// The input gradient on plain NCHW slices: per (image, block of `cb` input channels) and
/// block of output rows, `dcols = Wᵀ[cb·k² × C_out] · G[C_out × block]`, then col2im.
///
/// # Shapes
/// `grad` `[N, C_out, H_out, W_out]`, `weight` `[C_out, C_in, k_h, k_w]`; returns `x_shape`.
pub fn conv2d_x_grad_f32(
    grad: &[f32],
    grad_shape: [usize; 4],
    weight: &[f32],
    weight_shape: [usize; 4],
    x_shape: [usize; 4],
    options: &ConvOptions<2>,
) -> Vec<f32> {
    let [_, _, kh, kw] = weight_shape;
    let g = Geometry::new(x_shape, grad_shape, [kh, kw], options);
    let (cin, h, w, cout, ho, wo) = (g.cin, g.h, g.w, g.cout, g.ho, g.wo);
    let kk = g.kk();
    let k2 = kh * kw;
    // Channel blocks that divide C_in, so each parallel task owns a contiguous slice of dX.
    let cb = (1..=8).rev().find(|c| cin % c == 0).unwrap_or(1);
    let mut dx = vec![0.0f32; g.n * cin * h * w];
    if dx.is_empty() || grad.is_empty() {
        return dx;
    }
    let rows = g.block_rows();
    dx.par_chunks_mut(cb * h * w)
        .enumerate()
        .for_each(|(task, dx_block)| {
            let (img, c0) = (task / (cin / cb), (task % (cin / cb)) * cb);
            let mut dcols = Vec::new();
            for r0 in (0..ho).step_by(rows) {
                let r = rows.min(ho - r0);
                let np = r * wo;
                dcols.resize(cb * k2 * np, 0.0);
                // SAFETY: dcols is (cb·k²)×np; the weight rows of channels c0.. are read as the
                // transposed matrix (row stride 1, column stride kk); grad rows of this image at
                // row stride ho·wo.
                unsafe {
                    matmul(
                        [cb * k2, np, cout],
                        dcols.as_mut_ptr(),
                        np,
                        weight.as_ptr().add(c0 * k2),
                        [1, kk],
                        grad.as_ptr().add(img * cout * ho * wo + r0 * wo),
                        [ho * wo, 1],
                    );
                }
                g.add_cols(&dcols, cb, r0, r, dx_block);
            }
        });
    dx
}

/// The weight gradient on plain NCHW slices (see the module documentation).
///
/// # Shapes
/// `x_shape` `[N, C_in, H, W]`, `grad_shape` `[N, C_out, H_out, W_out]`; returns
/// `[C_out, C_in·k_h·k_w]` row-major.
pub fn conv2d_weight_grad_f32(
    x: &[f32],
    x_shape: [usize; 4],
    grad: &[f32],
    grad_shape: [usize; 4],
    kernel_size: [usize; 2],
    options: &ConvOptions<2>,
) -> Vec<f32> {
    let g = Geometry::new(x_shape, grad_shape, kernel_size, options);
    let (n, cin, h, w, cout, ho, wo) = (g.n, g.cin, g.h, g.w, g.cout, g.ho, g.wo);
    assert_eq!(x.len(), n * cin * h * w, "input length");
    assert_eq!(grad.len(), n * cout * ho * wo, "output gradient length");
    let kk = g.kk();
    if n * ho * wo == 0 || kk * cout == 0 {
        return vec![0.0; cout * kk];
    }
    let partials: Vec<Vec<f32>> = g
        .blocks()
        .into_par_iter()
        .map(|(img, r0)| {
            let r = g.block_rows().min(ho - r0);
            let np = r * wo;
            let mut cols = vec![0.0f32; kk * np];
            g.fill_cols(&x[img * cin * h * w..][..cin * h * w], r0, r, &mut cols);
            let mut dst = vec![0.0f32; cout * kk];
            // SAFETY: dst is cout×kk; the output gradient rows of this block (cout rows of np
            // positions at row stride ho·wo, inside the image); cols kk×np read as np×kk.
            unsafe {
                matmul(
                    [cout, kk, np],
                    dst.as_mut_ptr(),
                    kk,
                    grad.as_ptr().add(img * cout * ho * wo + r0 * wo),
                    [ho * wo, 1],
                    cols.as_ptr(),
                    [1, np],
                );
            }
            dst
        })
        .collect();
    let mut total = vec![0.0f32; cout * kk];
    for part in partials {
        for (t, p) in total.iter_mut().zip(part) {
            *t += p;
        }
    }
    total
}

impl Conv2dBackend for Flex {
    fn conv2d_no_bias(x: FlexTensor, weight: FlexTensor, options: ConvOptions<2>) -> FlexTensor {
        let (xs, ws) = (dims4(&x, "input"), dims4(&weight, "weight"));
        assert_eq!(
            options.groups, 1,
            "grouped convolutions use burn's own path"
        );
        let (out, shape) = conv2d_forward_f32(&f32_data(&x), xs, &f32_data(&weight), ws, &options);
        flex_tensor(out, &shape)
    }

    fn conv_transpose2d_no_bias(
        x: FlexTensor,
        weight: FlexTensor,
        out_shape: [usize; 4],
        options: ConvOptions<2>,
    ) -> FlexTensor {
        // The input gradient of the convolution out_shape → x.shape.
        Self::conv2d_x_grad(x, weight, out_shape, options)
    }
}

impl Conv2dGrad for Flex {
    fn conv2d_x_grad(
        grad: FlexTensor,
        weight: FlexTensor,
        x_shape: [usize; 4],
        options: ConvOptions<2>,
    ) -> FlexTensor {
        let (gs, ws) = (dims4(&grad, "output gradient"), dims4(&weight, "weight"));
        let dx = conv2d_x_grad_f32(
            &f32_data(&grad),
            gs,
            &f32_data(&weight),
            ws,
            x_shape,
            &options,
        );
        flex_tensor(dx, &x_shape)
    }

    fn conv2d_weight_grad(
        x: FlexTensor,
        grad: FlexTensor,
        kernel_size: [usize; 2],
        options: ConvOptions<2>,
    ) -> FlexTensor {
        let (xs, gs) = (dims4(&x, "input"), dims4(&grad, "output gradient"));
        let out = conv2d_weight_grad_f32(
            &f32_data(&x),
            xs,
            &f32_data(&grad),
            gs,
            kernel_size,
            &options,
        );
        flex_tensor(out, &[gs[1], xs[1], kernel_size[0], kernel_size[1]])
    }
}

#[derive(Debug)]
struct Conv2dStep;

impl<B: Backend + Conv2dGrad> Backward<B, 2> for Conv2dStep {
    type State = (FloatTensor<B>, FloatTensor<B>, ConvOptions<2>);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_weight] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, weight, options) = ops.state;
        let ws = weight.shape().to_vec();
        if let Some(node) = node_x {
            let xs: [usize; 4] = x
                .shape()
                .to_vec()
                .try_into()
                .unwrap_or_else(|d| panic!("conv input must be 4-D, got {d:?}"));
            let dx = B::conv2d_x_grad(grad.clone(), weight, xs, options.clone());
            grads.register::<B>(node.id, dx);
        }
        if let Some(node) = node_weight {
            let dw = B::conv2d_weight_grad(x, grad, [ws[2], ws[3]], options);
            grads.register::<B>(node.id, dw);
        }
    }
}

#[derive(Debug)]
struct ConvTranspose2dStep;

impl<B: Backend + Conv2dBackend + Conv2dGrad> Backward<B, 2> for ConvTranspose2dStep {
    type State = (FloatTensor<B>, FloatTensor<B>, ConvOptions<2>);

    fn backward(self, ops: Ops<Self::State, 2>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_x, node_weight] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (x, weight, options) = ops.state;
        let ws = weight.shape().to_vec();
        if let Some(node) = node_weight {
            // The weight gradient of the convolution whose input gradient this is.
            let dw = B::conv2d_weight_grad(grad.clone(), x, [ws[2], ws[3]], options.clone());
            grads.register::<B>(node.id, dw);
        }
        if let Some(node) = node_x {
            grads.register::<B>(node.id, B::conv2d_no_bias(grad, weight, options));
        }
    }
}

impl<B, C> Conv2dBackend for Autodiff<B, C>
where
    B: Backend + Conv2dBackend + Conv2dGrad,
    C: CheckpointStrategy,
{
    fn conv2d_no_bias(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        let prep = Conv2dStep
            .prepare::<C>([x.node(), weight.node()])
            .compute_bound()
            .stateful();
        let (x, weight) = (x.into_primitive(), weight.into_primitive());
        match prep {
            OpsKind::Tracked(prep) => {
                let out = B::conv2d_no_bias(x.clone(), weight.clone(), options.clone());
                prep.finish((x, weight, options), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::conv2d_no_bias(x, weight, options)),
        }
    }

    fn conv_transpose2d_no_bias(
        x: FloatTensor<Self>,
        weight: FloatTensor<Self>,
        out_shape: [usize; 4],
        options: ConvOptions<2>,
    ) -> FloatTensor<Self> {
        let prep = ConvTranspose2dStep
            .prepare::<C>([x.node(), weight.node()])
            .compute_bound()
            .stateful();
        let (x, weight) = (x.into_primitive(), weight.into_primitive());
        match prep {
            OpsKind::Tracked(prep) => {
                let out = B::conv_transpose2d_no_bias(
                    x.clone(),
                    weight.clone(),
                    out_shape,
                    options.clone(),
                );
                prep.finish((x, weight, options), out)
            }
            OpsKind::UnTracked(prep) => {
                prep.finish(B::conv_transpose2d_no_bias(x, weight, out_shape, options))
            }
        }
    }
}

/// `conv.forward(x)`, through [`Conv2dBackend`] on Flex devices for ungrouped convolutions
/// (the bias is added as a broadcast sum) and burn's own convolution elsewhere.
///
/// # Shapes
/// `x` `[N, C_in, H, W]` → `[N, C_out, H_out, W_out]`
pub fn conv2d(conv: &Conv2d, x: Tensor<4>) -> Tensor<4> {
    // `Same` padding depends on the input size through a burn-internal rule: burn's own path.
    let padding = match conv.padding {
        PaddingConfig2d::Valid => [(0, 0), (0, 0)],
        PaddingConfig2d::Explicit(top, left, bottom, right) => [(top, bottom), (left, right)],
        PaddingConfig2d::Same => return conv.forward(x),
    };
    if conv.groups != 1 || !super::is_flex(&x.device()) {
        return conv.forward(x);
    }
    let options = ConvOptions::new_with_padding(conv.stride, padding, conv.dilation, conv.groups);
    let out = Tensor::<4>::from_dispatch(<Dispatch as Conv2dBackend>::conv2d_no_bias(
        x.into_dispatch(),
        conv.weight.val().into_dispatch(),
        options,
    ));
    add_channel_bias(out, conv.bias.as_ref())
}

/// `conv.forward(x)` for a transposed convolution, through
/// [`Conv2dBackend::conv_transpose2d_no_bias`] on Flex devices (`groups = 1`) and burn's own
/// operation elsewhere.
///
/// # Shapes
/// `x` `[N, C_in, H, W]` → `[N, C_out, (H − 1)·s − 2p + d(k − 1) + p_out + 1, …]`
pub fn conv_transpose2d(conv: &ConvTranspose2d, x: Tensor<4>) -> Tensor<4> {
    if conv.groups != 1 || !super::is_flex(&x.device()) {
        return conv.forward(x);
    }
    let [n, _, h, w] = x.dims();
    let [_, cout, kh, kw] = conv.weight.dims();
    let size = |len: usize, d: usize| {
        ((len.max(1) - 1) * conv.stride[d]
            + conv.dilation[d] * ([kh, kw][d] - 1)
            + conv.padding_out[d]
            + 1)
        .saturating_sub(2 * conv.padding[d])
    };
    let out_shape = [n, cout, size(h, 0), size(w, 1)];
    let options = ConvOptions::new(conv.stride, conv.padding, conv.dilation, 1);
    let out = Tensor::<4>::from_dispatch(<Dispatch as Conv2dBackend>::conv_transpose2d_no_bias(
        x.into_dispatch(),
        conv.weight.val().into_dispatch(),
        out_shape,
        options,
    ));
    add_channel_bias(out, conv.bias.as_ref())
}

/// `out + bias` broadcast over `[N, C, H, W]` (the bias of a convolution, per output channel).
fn add_channel_bias(out: Tensor<4>, bias: Option<&Param<Tensor<1>>>) -> Tensor<4> {
    match bias {
        Some(bias) => {
            let c = bias.dims()[0];
            out + bias.val().reshape([1, c, 1, 1])
        }
        None => out,
    }
}
