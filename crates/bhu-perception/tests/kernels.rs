//! The CPU convolution kernel: its weight gradient against a direct f64 sum, and the whole
//! operation (output, input, weight and bias gradients) against burn's own convolution.

use burn::module::Param;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::PaddingConfig2d;
use burn::tensor::ops::ConvOptions;
use burn::tensor::{Device, Tensor, TensorData};

use bhu_perception::kernels::conv::{conv2d, conv2d_weight_grad_f32};

#[path = "common/kernel_reference.rs"]
mod kernel_reference;
use kernel_reference::{to_vec, uniform, window_attention_burn};

/// One convolution case: `[n, cin, h, w]`, `cout`, kernel, stride, dilation and
/// (top, left, bottom, right) padding.
#[derive(Clone, Copy, Debug)]
struct Case {
    x: [usize; 4],
    cout: usize,
    k: [usize; 2],
    stride: [usize; 2],
    dilation: [usize; 2],
    pad: (usize, usize, usize, usize),
}

impl Case {
    fn out_hw(&self) -> [usize; 2] {
        let [_, _, h, w] = self.x;
        let (t, l, b, r) = self.pad;
        let o = |size: usize, k: usize, s: usize, d: usize, p: usize| {
            (size + p - d * (k - 1) - 1) / s + 1
        };
        [
            o(h, self.k[0], self.stride[0], self.dilation[0], t + b),
            o(w, self.k[1], self.stride[1], self.dilation[1], l + r),
        ]
    }
}

const CASES: [Case; 6] = [
    // 3×3, stride 1, padding 1, batch 1 (the temporal decoder's shape family).
    Case {
        x: [1, 5, 9, 11],
        cout: 4,
        k: [3, 3],
        stride: [1, 1],
        dilation: [1, 1],
        pad: (1, 1, 1, 1),
    },
    // Stride 2 down-sampling.
    Case {
        x: [2, 3, 10, 7],
        cout: 6,
        k: [3, 3],
        stride: [2, 2],
        dilation: [1, 1],
        pad: (1, 1, 1, 1),
    },
    // Patch embedding: 4×4, stride 4, no padding.
    Case {
        x: [3, 3, 8, 12],
        cout: 5,
        k: [4, 4],
        stride: [4, 4],
        dilation: [1, 1],
        pad: (0, 0, 0, 0),
    },
    // 1×1 projection.
    Case {
        x: [2, 7, 5, 6],
        cout: 3,
        k: [1, 1],
        stride: [1, 1],
        dilation: [1, 1],
        pad: (0, 0, 0, 0),
    },
    // Dilated, rectangular kernel, asymmetric padding.
    Case {
        x: [2, 2, 9, 8],
        cout: 3,
        k: [3, 2],
        stride: [1, 2],
        dilation: [2, 1],
        pad: (2, 0, 1, 1),
    },
    // Wide enough that one image spans several row blocks (4096 positions each).
    Case {
        x: [1, 2, 70, 130],
        cout: 3,
        k: [3, 3],
        stride: [1, 1],
        dilation: [1, 1],
        pad: (1, 1, 1, 1),
    },
];

fn options(c: &Case) -> ConvOptions<2> {
    let (t, l, b, r) = c.pad;
    ConvOptions::new_with_padding(c.stride, [(t, b), (l, r)], c.dilation, 1)
}

#[test]
fn weight_gradient_equals_the_direct_sum() {
    for (idx, c) in CASES.iter().enumerate() {
        let [n, cin, h, w] = c.x;
        let [ho, wo] = c.out_hw();
        let x = uniform(idx as u64, n * cin * h * w, -1.0, 1.0);
        let g = uniform(100 + idx as u64, n * c.cout * ho * wo, -1.0, 1.0);
        let got = conv2d_weight_grad_f32(&x, c.x, &g, [n, c.cout, ho, wo], c.k, &options(c));
        let (pt, pl, _, _) = c.pad;
        let [kh, kw] = c.k;
        for co in 0..c.cout {
            for ci in 0..cin {
                for i in 0..kh {
                    for j in 0..kw {
                        let mut want = 0.0f64;
                        for img in 0..n {
                            for oy in 0..ho {
                                for ox in 0..wo {
                                    let iy = (oy * c.stride[0] + i * c.dilation[0]) as isize
                                        - pt as isize;
                                    let ix = (ox * c.stride[1] + j * c.dilation[1]) as isize
                                        - pl as isize;
                                    if iy < 0 || ix < 0 || iy >= h as isize || ix >= w as isize {
                                        continue;
                                    }
                                    let xv =
                                        x[((img * cin + ci) * h + iy as usize) * w + ix as usize];
                                    let gv = g[((img * c.cout + co) * ho + oy) * wo + ox];
                                    want += xv as f64 * gv as f64;
                                }
                            }
                        }
                        let k = ((co * cin + ci) * kh + i) * kw + j;
                        assert!(
                            (got[k] as f64 - want).abs() < 1e-4 * (1.0 + want.abs()),
                            "case {idx} {c:?}: dW[{co},{ci},{i},{j}] = {} vs {want}",
                            got[k]
                        );
                    }
                }
            }
        }
    }
}

#[test]
fn kernel_convolution_matches_burns_output_and_gradients() {
    let device = Device::flex().autodiff();
    for (idx, c) in CASES.iter().enumerate() {
        let [n, cin, h, w] = c.x;
        let (t, l, b, r) = c.pad;
        let mut conv: Conv2d = Conv2dConfig::new([cin, c.cout], c.k)
            .with_stride(c.stride)
            .with_dilation(c.dilation)
            .with_padding(PaddingConfig2d::Explicit(t, l, b, r))
            .init(&device);
        let weight = uniform(7 + idx as u64, c.cout * cin * c.k[0] * c.k[1], -0.5, 0.5);
        let bias = uniform(50 + idx as u64, c.cout, -0.5, 0.5);
        conv.weight = Param::from_tensor(Tensor::from_data(
            TensorData::new(weight, [c.cout, cin, c.k[0], c.k[1]]),
            &device,
        ));
        conv.bias = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(bias, [c.cout]),
            &device,
        )));
        let x_data = uniform(idx as u64, n * cin * h * w, -1.0, 1.0);
        let [ho, wo] = c.out_hw();
        let coef = uniform(200 + idx as u64, n * c.cout * ho * wo, -1.0, 1.0);
        let run = |kernel: bool| {
            let x = Tensor::<4>::from_data(TensorData::new(x_data.clone(), c.x), &device)
                .require_grad();
            let out = if kernel {
                conv2d(&conv, x.clone())
            } else {
                conv.forward(x.clone())
            };
            assert_eq!(out.dims(), [n, c.cout, ho, wo], "case {idx}");
            let coef =
                Tensor::<4>::from_data(TensorData::new(coef.clone(), [n, c.cout, ho, wo]), &device);
            let grads = (out.clone() * coef).sum().backward();
            [
                to_vec(out),
                to_vec(x.grad(&grads).expect("input gradient")),
                to_vec(conv.weight.val().grad(&grads).expect("weight gradient")),
                to_vec(
                    conv.bias
                        .as_ref()
                        .unwrap()
                        .val()
                        .grad(&grads)
                        .expect("bias gradient"),
                ),
            ]
        };
        let ours = run(true);
        let burns = run(false);
        for (what, (a, b)) in ["output", "d/dx", "d/dW", "d/db"]
            .iter()
            .zip(ours.iter().zip(&burns))
        {
            assert_eq!(a.len(), b.len(), "case {idx} {what}");
            for (i, (u, v)) in a.iter().zip(b).enumerate() {
                assert!(
                    (u - v).abs() <= 1e-4 * (1.0 + v.abs()),
                    "case {idx} {c:?} {what}[{i}]: kernel {u} vs burn {v}"
                );
            }
        }
    }
}

#[test]
fn kernel_transposed_convolution_matches_burns_output_and_gradients() {
    use bhu_perception::kernels::conv::conv_transpose2d;
    use burn::nn::conv::{ConvTranspose2d, ConvTranspose2dConfig};
    let device = Device::flex().autodiff();
    // (x shape, C_out, kernel, stride, padding, output padding, dilation)
    type Case = ([usize; 4], usize, [usize; 2], usize, usize, usize, usize);
    let cases: [Case; 4] = [
        // The temporal decoder's up block: 3×3, stride 2, padding 1, output padding 1.
        ([1, 4, 5, 6], 3, [3, 3], 2, 1, 1, 1),
        ([2, 3, 4, 4], 5, [3, 3], 1, 1, 0, 1),
        ([2, 2, 3, 5], 3, [4, 4], 4, 0, 0, 1),
        ([1, 3, 4, 3], 2, [3, 2], 2, 0, 1, 2),
    ];
    for (idx, &(xs, cout, k, s, p, op, d)) in cases.iter().enumerate() {
        let [n, cin, h, w] = xs;
        let mut conv: ConvTranspose2d = ConvTranspose2dConfig::new([cin, cout], k)
            .with_stride([s, s])
            .with_padding([p, p])
            .with_padding_out([op, op])
            .with_dilation([d, d])
            .init(&device);
        conv.weight = Param::from_tensor(Tensor::from_data(
            TensorData::new(
                uniform(30 + idx as u64, cin * cout * k[0] * k[1], -0.5, 0.5),
                [cin, cout, k[0], k[1]],
            ),
            &device,
        ));
        conv.bias = Some(Param::from_tensor(Tensor::from_data(
            TensorData::new(uniform(60 + idx as u64, cout, -0.5, 0.5), [cout]),
            &device,
        )));
        let x_data = uniform(90 + idx as u64, n * cin * h * w, -1.0, 1.0);
        let run = |kernel: bool| {
            let x =
                Tensor::<4>::from_data(TensorData::new(x_data.clone(), xs), &device).require_grad();
            let out = if kernel {
                conv_transpose2d(&conv, x.clone())
            } else {
                conv.forward(x.clone())
            };
            let dims = out.dims();
            let coef = uniform(120 + idx as u64, dims.iter().product(), -1.0, 1.0);
            let coef = Tensor::<4>::from_data(TensorData::new(coef, dims), &device);
            let grads = (out.clone() * coef).sum().backward();
            (
                dims,
                [
                    to_vec(out),
                    to_vec(x.grad(&grads).expect("input gradient")),
                    to_vec(conv.weight.val().grad(&grads).expect("weight gradient")),
                    to_vec(
                        conv.bias
                            .as_ref()
                            .unwrap()
                            .val()
                            .grad(&grads)
                            .expect("bias gradient"),
                    ),
                ],
            )
        };
        let (dims_k, ours) = run(true);
        let (dims_b, burns) = run(false);
        assert_eq!(dims_k, dims_b, "case {idx}: output shape");
        for (what, (a, b)) in ["output", "d/dx", "d/dW", "d/db"]
            .iter()
            .zip(ours.iter().zip(&burns))
        {
            assert_eq!(a.len(), b.len(), "case {idx} {what}");
            for (i, (u, v)) in a.iter().zip(b).enumerate() {
                assert!(
                    (u - v).abs() <= 1e-4 * (1.0 + v.abs()),
                    "case {idx} {what}[{i}]: kernel {u} vs burn {v}"
                );
            }
        }
    }
}

/// Output and input gradient of `f` on `x_data`, weighted by `coef` in the loss.
fn value_and_grad<const D: usize>(
    x_data: &[f32],
    shape: [usize; D],
    f: impl Fn(Tensor<D>) -> Tensor<D>,
) -> (Vec<f32>, Vec<f32>) {
    let device = Device::flex().autodiff();
    let x = Tensor::<D>::from_data(TensorData::new(x_data.to_vec(), shape), &device).require_grad();
    let out = f(x.clone());
    let dims = out.dims();
    let coef = uniform(77, dims.iter().product(), -1.0, 1.0);
    let grads = (out.clone() * Tensor::<D>::from_data(TensorData::new(coef, dims), &device))
        .sum()
        .backward();
    (to_vec(out), to_vec(x.grad(&grads).expect("input gradient")))
}

fn assert_all_close(a: &[f32], b: &[f32], tol: f32, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (u, v)) in a.iter().zip(b).enumerate() {
        assert!(
            (u - v).abs() <= tol * (1.0 + v.abs()),
            "{what}[{i}]: kernel {u} vs burn {v}"
        );
    }
}

#[test]
fn kernel_activations_match_burns_values_and_gradients() {
    use bhu_perception::kernels::pointwise::{activate, Activation};
    // Values over [−4, 4] and two exact zeros, leaky ReLU's kink.
    let mut x = uniform(5, 3 * 4 * 50, -4.0, 4.0);
    let zeros = [3, 100];
    for &i in &zeros {
        x[i] = 0.0;
    }
    let shape = [3, 4, 50];
    let coef = uniform(77, x.len(), -1.0, 1.0);
    for (activation, tol) in [
        (Activation::LeakyRelu(0.01), 1e-6),
        (Activation::Gelu, 1e-5),
    ] {
        let (ko, mut kg) = value_and_grad(&x, shape, |t| activate(t, activation));
        let (bo, mut bg) = value_and_grad(&x, shape, |t| match activation {
            Activation::LeakyRelu(a) => burn::tensor::activation::leaky_relu(t, a as f64),
            Activation::Gelu => burn::tensor::activation::gelu(t),
        });
        assert_all_close(&ko, &bo, tol, &format!("{activation:?} output"));
        if let Activation::LeakyRelu(a) = activation {
            // At x = 0 the kernel takes PyTorch's derivative α (`x > 0 ? 1 : α`, which PowerBEV
            // trains with); burn's leaky_relu takes 1 there. Elsewhere they agree.
            for &i in &zeros {
                let want = a * coef[i];
                assert!(
                    (kg[i] - want).abs() < 1e-7,
                    "d/dx at 0: {} vs α·g {want}",
                    kg[i]
                );
                kg[i] = 0.0;
                bg[i] = 0.0;
            }
        }
        assert_all_close(&kg, &bg, tol, &format!("{activation:?} gradient"));
    }
}

#[test]
fn kernel_bilinear_resize_matches_burns_values_and_gradients() {
    use bhu_perception::kernels::resize::{resize_bilinear, resize_bilinear_matmul};
    use burn::tensor::module::interpolate;
    use burn::tensor::ops::{InterpolateMode, InterpolateOptions};
    // ×2 (the decoders' up-sampling), odd targets (the U-Net's skips), shrinking, size 1.
    let cases: [([usize; 4], [usize; 2]); 5] = [
        ([2, 3, 5, 7], [10, 14]),
        ([1, 2, 4, 4], [7, 9]),
        ([1, 2, 9, 8], [4, 3]),
        ([2, 1, 3, 5], [1, 5]),
        ([1, 1, 1, 1], [3, 2]),
    ];
    for (idx, (xs, size)) in cases.into_iter().enumerate() {
        let x = uniform(40 + idx as u64, xs.iter().product(), -1.0, 1.0);
        for align_corners in [false, true] {
            let (ko, kg) = value_and_grad(&x, xs, |t| resize_bilinear(t, size, align_corners));
            let (bo, bg) = value_and_grad(&x, xs, |t| {
                interpolate(
                    t,
                    InterpolateOptions::new(InterpolateMode::Bilinear)
                        .with_align_corners(align_corners)
                        .with_output_size(size),
                )
            });
            let what = format!("case {idx} align_corners {align_corners}");
            assert_all_close(&ko, &bo, 1e-5, &format!("{what} output"));
            assert_all_close(&kg, &bg, 1e-5, &format!("{what} gradient"));
            // The GPU path's two matrix products, run here on the CPU.
            let (mo, mg) =
                value_and_grad(&x, xs, |t| resize_bilinear_matmul(t, size, align_corners));
            assert_all_close(&mo, &bo, 1e-5, &format!("{what} matmul output"));
            assert_all_close(&mg, &bg, 1e-5, &format!("{what} matmul gradient"));
        }
    }
}

#[test]
fn kernel_batch_norm_matches_burns_training_forward_backward_and_running_statistics() {
    use bhu_perception::kernels::norm::batch_norm;
    use burn::nn::BatchNormConfig;
    let device = Device::flex().autodiff();
    for (idx, shape) in [[2usize, 3, 5, 7], [1, 4, 6, 6], [3, 2, 1, 9]]
        .into_iter()
        .enumerate()
    {
        let c = shape[1];
        // A fresh layer per run: clones share their running statistics.
        let new_bn = || {
            let mut bn = BatchNormConfig::new(c).init(&device);
            bn.gamma = Param::from_tensor(Tensor::from_data(
                TensorData::new(uniform(10 + idx as u64, c, 0.5, 1.5), [c]),
                &device,
            ));
            bn.beta = Param::from_tensor(Tensor::from_data(
                TensorData::new(uniform(20 + idx as u64, c, -0.5, 0.5), [c]),
                &device,
            ));
            bn
        };
        // Non-zero means, so centring matters.
        let x_data = uniform(30 + idx as u64, shape.iter().product(), -1.0, 3.0);
        let coef = uniform(40 + idx as u64, shape.iter().product(), -1.0, 1.0);
        let run = |kernel: bool| {
            let bn = new_bn();
            let x = Tensor::<4>::from_data(TensorData::new(x_data.clone(), shape), &device)
                .require_grad();
            // Two steps, so the second sees updated running statistics.
            let mut outs = Vec::new();
            for _ in 0..2 {
                let out = if kernel {
                    batch_norm(&bn, x.clone())
                } else {
                    bn.forward(x.clone())
                };
                outs.push(out);
            }
            let loss = outs
                .iter()
                .map(|o| {
                    (o.clone()
                        * Tensor::<4>::from_data(TensorData::new(coef.clone(), shape), &device))
                    .sum()
                })
                .reduce(|a, b| a + b)
                .unwrap();
            let grads = loss.backward();
            [
                to_vec(outs[0].clone()),
                to_vec(x.grad(&grads).expect("input gradient")),
                to_vec(bn.gamma.val().grad(&grads).expect("γ gradient")),
                to_vec(bn.beta.val().grad(&grads).expect("β gradient")),
                to_vec(bn.running_mean.value()),
                to_vec(bn.running_var.value()),
            ]
        };
        let ours = run(true);
        let burns = run(false);
        for (what, (a, b)) in [
            "output",
            "d/dx",
            "d/dγ",
            "d/dβ",
            "running mean",
            "running var",
        ]
        .iter()
        .zip(ours.iter().zip(&burns))
        {
            assert_all_close(a, b, 1e-4, &format!("case {idx} {what}"));
        }
        // The running mean moved off its initial zeros.
        assert!(
            ours[4].iter().any(|v| v.abs() > 0.05),
            "case {idx}: running mean not updated"
        );
    }
}

#[test]
fn kernels_give_identical_bits_on_one_and_three_threads() {
    use bhu_perception::deform::ms_deform_attn_core;
    use bhu_perception::kernels::norm::batch_norm;
    use bhu_perception::kernels::pointwise::{activate, Activation};
    use bhu_perception::kernels::resize::resize_bilinear;
    use burn::nn::BatchNormConfig;
    // Every kernel, forward and backward, on shapes big enough to be split into many parallel
    // pieces (several conv row blocks, many deformable-attention heads).
    let run = || {
        let device = Device::flex().autodiff();
        let t = |seed: u64, shape: [usize; 4], lo: f32, hi: f32| {
            Tensor::<4>::from_data(
                TensorData::new(uniform(seed, shape.iter().product(), lo, hi), shape),
                &device,
            )
            .require_grad()
        };
        let x = t(1, [2, 6, 80, 110], -1.0, 1.0);
        let mut conv = Conv2dConfig::new([6, 8], [3, 3])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .init(&device);
        // Fixed weights: other tests of this binary draw from burn's global generator.
        conv.weight = Param::from_tensor(Tensor::from_data(
            TensorData::new(uniform(6, 8 * 6 * 9, -0.3, 0.3), [8, 6, 3, 3]),
            &device,
        ));
        conv.bias = None;
        let bn = BatchNormConfig::new(8).init(&device);
        let y = batch_norm(&bn, conv2d(&conv, x.clone()));
        let y = activate(y, Activation::Gelu);
        let y = resize_bilinear(y, [57, 63], false);
        // Deformable attention: 2 images, 3 levels, 4 heads of 8 channels, 50 queries.
        let shapes = [(12, 16), (6, 8), (3, 4)];
        let s: usize = shapes.iter().map(|&(h, w)| h * w).sum();
        let value = t(2, [2, s, 4, 8], -1.0, 1.0);
        let loc = Tensor::<6>::from_data(
            TensorData::new(
                uniform(3, 2 * 50 * 4 * 3 * 4 * 2, -0.1, 1.1),
                [2, 50, 4, 3, 4, 2],
            ),
            &device,
        )
        .require_grad();
        let att = Tensor::<5>::from_data(
            TensorData::new(uniform(4, 2 * 50 * 4 * 3 * 4, 0.0, 1.0), [2, 50, 4, 3, 4]),
            &device,
        )
        .require_grad();
        let z = ms_deform_attn_core(value.clone(), &shapes, loc.clone(), att.clone());
        let loss = (y.clone() * y.clone()).sum() + (z.clone() * z.clone()).sum();
        let grads = loss.backward();
        vec![
            to_vec(y),
            to_vec(z),
            to_vec(x.grad(&grads).unwrap()),
            to_vec(conv.weight.val().grad(&grads).unwrap()),
            to_vec(bn.gamma.val().grad(&grads).unwrap()),
            to_vec(value.grad(&grads).unwrap()),
            to_vec(loc.grad(&grads).unwrap()),
            to_vec(att.grad(&grads).unwrap()),
        ]
    };
    let pool = |n: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    // Same seeds in both pools: the layers' random initialisation is drawn in the same order.
    let one = pool(1).install(|| {
        Device::flex().autodiff().seed(5);
        run()
    });
    let three = pool(3).install(|| {
        Device::flex().autodiff().seed(5);
        run()
    });
    for (k, (a, b)) in one.iter().zip(&three).enumerate() {
        let same = a.iter().zip(b).all(|(u, v)| u.to_bits() == v.to_bits());
        assert!(
            same && a.len() == b.len(),
            "result {k} differs between 1 and 3 threads"
        );
    }
}

/// A 0 / −100 mask `[nw, n, n]` from random region labels (3 regions per window).
fn region_mask(seed: u64, nw: usize, n: usize) -> Vec<f32> {
    let labels: Vec<u32> = uniform(seed, nw * n, 0.0, 3.0)
        .iter()
        .map(|&u| u as u32)
        .collect();
    let mut mask = Vec::with_capacity(nw * n * n);
    for w in 0..nw {
        for i in 0..n {
            for j in 0..n {
                let same = labels[w * n + i] == labels[w * n + j];
                mask.push(if same { 0.0 } else { -100.0 });
            }
        }
    }
    mask
}

/// `[output, ∂/∂qkv, ∂/∂table]` of window attention (kernel or burn) on one case.
fn window_attention_case(
    kernel: bool,
    (windows, heads, m, c, mask_windows): (usize, usize, usize, usize, usize),
    seed: u64,
) -> [Vec<f32>; 3] {
    use bhu_perception::kernels::attention::window_attention;
    let device = Device::flex().autodiff();
    let n = m * m;
    let t = (2 * m - 1) * (2 * m - 1);
    let qkv = Tensor::<3>::from_data(
        TensorData::new(
            uniform(seed, windows * n * 3 * c, -2.0, 2.0),
            [windows, n, 3 * c],
        ),
        &device,
    )
    .require_grad();
    let table = Tensor::<2>::from_data(
        TensorData::new(uniform(seed + 1, t * heads, -1.0, 1.0), [t, heads]),
        &device,
    )
    .require_grad();
    let mask = (mask_windows > 0).then(|| {
        Tensor::<3>::from_data(
            TensorData::new(region_mask(seed + 2, mask_windows, n), [mask_windows, n, n]),
            &device,
        )
    });
    let out = if kernel {
        window_attention(qkv.clone(), table.clone(), mask, heads, m)
    } else {
        window_attention_burn(qkv.clone(), table.clone(), mask, heads, m)
    };
    let coef = Tensor::<3>::from_data(
        TensorData::new(
            uniform(seed + 3, windows * n * c, -1.0, 1.0),
            [windows, n, c],
        ),
        &device,
    );
    let grads = (out.clone() * coef).sum().backward();
    [
        to_vec(out),
        to_vec(qkv.grad(&grads).expect("qkv gradient")),
        to_vec(table.grad(&grads).expect("table gradient")),
    ]
}

#[test]
fn kernel_window_attention_matches_burns_values_and_gradients() {
    // (windows, heads, M, C, mask windows; 0 = no mask): Swin nano's first stage, several heads
    // with a shifted-window mask, window counts that do not fill the last parallel block.
    let cases = [
        (10, 1, 7, 32, 0),
        (21, 2, 3, 8, 3),
        (12, 4, 7, 16, 6),
        (3, 8, 2, 24, 1),
    ];
    for (idx, case) in cases.into_iter().enumerate() {
        let ours = window_attention_case(true, case, 100 + idx as u64);
        let burns = window_attention_case(false, case, 100 + idx as u64);
        for (what, (a, b)) in ["output", "d/dqkv", "d/dtable"]
            .iter()
            .zip(ours.iter().zip(&burns))
        {
            assert_all_close(a, b, 2e-5, &format!("case {idx} {case:?} {what}"));
        }
    }
}

#[test]
fn window_attention_gives_identical_bits_on_one_and_three_threads() {
    let pool = |n: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    // 43 windows: six parallel blocks, the last partial.
    let case = (43, 2, 7, 16, 7);
    let one = pool(1).install(|| window_attention_case(true, case, 9));
    let three = pool(3).install(|| window_attention_case(true, case, 9));
    for (k, (a, b)) in one.iter().zip(&three).enumerate() {
        let same = a.iter().zip(b).all(|(u, v)| u.to_bits() == v.to_bits());
        assert!(
            same && a.len() == b.len(),
            "window attention result {k} differs between 1 and 3 threads"
        );
    }
}

/// `[output, ∂/∂x, ∂/∂γ, ∂/∂β]` of LayerNorm (kernel or burn) on `x` `shape`.
fn layer_norm_case(kernel: bool, shape: [usize; 4], epsilon: f64, seed: u64) -> [Vec<f32>; 4] {
    use bhu_perception::kernels::layer_norm::layer_norm;
    use burn::nn::LayerNormConfig;
    let device = Device::flex().autodiff();
    let c = shape[3];
    let mut ln = LayerNormConfig::new(c).with_epsilon(epsilon).init(&device);
    ln.gamma = Param::from_tensor(Tensor::from_data(
        TensorData::new(uniform(seed, c, 0.5, 1.5), [c]),
        &device,
    ));
    ln.beta = Some(Param::from_tensor(Tensor::from_data(
        TensorData::new(uniform(seed + 1, c, -0.5, 0.5), [c]),
        &device,
    )));
    let len = shape.iter().product();
    // Non-zero means and three narrow rows (σ ≈ 0.2 around 2.4), so centring matters.
    let mut data = uniform(seed + 2, len, -1.0, 3.0);
    for v in data[..3 * c].iter_mut() {
        *v = 2.0 + *v * 0.2;
    }
    let x = Tensor::<4>::from_data(TensorData::new(data, shape), &device).require_grad();
    let out = if kernel {
        layer_norm(&ln, x.clone())
    } else {
        ln.forward(x.clone())
    };
    let coef = Tensor::<4>::from_data(
        TensorData::new(uniform(seed + 3, len, -1.0, 1.0), shape),
        &device,
    );
    let grads = (out.clone() * coef).sum().backward();
    let beta = ln.beta.as_ref().unwrap().val();
    [
        to_vec(out),
        to_vec(x.grad(&grads).expect("input gradient")),
        to_vec(ln.gamma.val().grad(&grads).expect("γ gradient")),
        to_vec(beta.grad(&grads).expect("β gradient")),
    ]
}

#[test]
fn kernel_layer_norm_matches_burns_values_and_gradients() {
    use bhu_perception::kernels::layer_norm::epsilon_of;
    use burn::nn::LayerNormConfig;
    let device = Device::flex().autodiff();
    for eps in [1e-5, 1e-6, 0.1] {
        let ln = LayerNormConfig::new(4).with_epsilon(eps).init(&device);
        assert_eq!(epsilon_of(&ln), Some(eps));
    }
    // C = 32 (Swin nano's first stage), 20 (not a multiple of the 16 sum lanes), 128; 360 rows
    // (two parallel blocks, the last partial).
    let cases = [
        ([2usize, 3, 5, 32], 1e-5),
        ([1, 4, 3, 20], 1e-6),
        ([4, 9, 10, 24], 1e-5),
        ([1, 2, 3, 128], 0.1),
    ];
    for (idx, (shape, eps)) in cases.into_iter().enumerate() {
        let ours = layer_norm_case(true, shape, eps, 200 + idx as u64);
        let burns = layer_norm_case(false, shape, eps, 200 + idx as u64);
        for (what, (a, b)) in ["output", "d/dx", "d/dγ", "d/dβ"]
            .iter()
            .zip(ours.iter().zip(&burns))
        {
            assert_all_close(a, b, 1e-4, &format!("case {idx} {shape:?} {what}"));
        }
    }
}

#[test]
fn layer_norm_gives_identical_bits_on_one_and_three_threads() {
    let pool = |n: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build()
            .unwrap()
    };
    // 1,400 rows: six parallel blocks, the last partial.
    let shape = [2, 20, 35, 48];
    let one = pool(1).install(|| layer_norm_case(true, shape, 1e-5, 9));
    let three = pool(3).install(|| layer_norm_case(true, shape, 1e-5, 9));
    for (k, (a, b)) in one.iter().zip(&three).enumerate() {
        let same = a.iter().zip(b).all(|(u, v)| u.to_bits() == v.to_bits());
        assert!(
            same && a.len() == b.len(),
            "layer norm result {k} differs between 1 and 3 threads"
        );
    }
}

#[test]
fn kernel_window_shuffles_match_burns_pad_roll_partition_and_reverse() {
    use bhu_perception::kernels::windows::{window_gather, window_scatter};
    use bhu_perception::swin::window::{window_partition, window_reverse};
    use burn::tensor::ops::PadMode;
    // (batch, H, W, C, M, shift): exact tiling, padding on both axes, shifted and not.
    let cases = [
        (2, 14, 21, 3, 7, 0),
        (1, 12, 17, 4, 7, 3),
        (2, 7, 15, 2, 7, 3),
        (1, 5, 4, 5, 3, 1),
    ];
    for (idx, (b, h, w, c, m, s)) in cases.into_iter().enumerate() {
        let shape = [b, h, w, c];
        let x = uniform(300 + idx as u64, b * h * w * c, -1.0, 1.0);
        let (hp, wp) = (h.div_ceil(m) * m, w.div_ceil(m) * m);
        let burn_gather = |t: Tensor<4>| {
            let t = t.pad([(0, hp - h), (0, wp - w), (0, 0)], PadMode::Constant(0.0));
            let t = if s > 0 {
                t.roll(&[-(s as i64), -(s as i64)], &[1, 2])
            } else {
                t
            };
            window_partition(t, m)
        };
        let burn_scatter = |t: Tensor<3>| {
            let t = window_reverse(t, m, hp, wp);
            let t = if s > 0 {
                t.roll(&[s as i64, s as i64], &[1, 2])
            } else {
                t
            };
            t.slice([0..b, 0..h, 0..w, 0..c])
        };
        // Round trip through both, so each map's gradient is the other's.
        let (ko, kg) = value_and_grad(&x, shape, |t| {
            let win = window_gather(t, m, s);
            window_scatter(win.clone() * win, m, s, h, w)
        });
        let (bo, bg) = value_and_grad(&x, shape, |t| {
            let win = burn_gather(t);
            burn_scatter(win.clone() * win)
        });
        assert_all_close(&ko, &bo, 0.0, &format!("case {idx} round trip"));
        assert_all_close(&kg, &bg, 0.0, &format!("case {idx} gradient"));
        // The gather alone (padding slots zero).
        let device = Device::flex();
        let t = || Tensor::<4>::from_data(TensorData::new(x.clone(), shape), &device);
        assert_all_close(
            &to_vec(window_gather(t(), m, s)),
            &to_vec(burn_gather(t())),
            0.0,
            &format!("case {idx} gather"),
        );
    }
}
