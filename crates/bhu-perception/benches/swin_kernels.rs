//! Forward + backward times of the Swin kernels (`kernels::attention`, `layer_norm`, `windows`)
//! against burn's own compositions, interleaved in one process:
//! `cargo bench -p bhu-perception --bench swin_kernels`.

use burn::tensor::{Device, Tensor, TensorData};

#[path = "../tests/common/kernel_reference.rs"]
#[allow(dead_code)]
mod kernel_reference;
use kernel_reference::{uniform, window_attention_burn};

fn main() {
    swin_kernel_timings();
    swin_block_timings();
}

/// Forward + backward times of the Swin kernels against burn's compositions on the nano
/// backbone's first-stage shapes (12 images of 56×120 tokens, C = 32, 7×7 windows), best of 5,
/// the two interleaved.
fn swin_kernel_timings() {
    use bhu_perception::kernels::layer_norm::layer_norm;
    use bhu_perception::kernels::windows::{window_gather, window_scatter};
    use bhu_perception::swin::window::{window_partition, window_reverse};
    use burn::nn::LayerNormConfig;
    use burn::tensor::ops::PadMode;
    use std::time::Instant;
    let device = Device::flex().autodiff();
    let (b, h, w, c, m, s) = (12usize, 56usize, 120usize, 32usize, 7usize, 3usize);
    let (hp, wp) = (h.div_ceil(m) * m, w.div_ceil(m) * m);
    let nw = (hp / m) * (wp / m);
    let windows = b * nw;
    let n = m * m;
    let time = |f: &dyn Fn()| {
        (0..5)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64()
            })
            .fold(f64::INFINITY, f64::min)
    };
    let fwd_bwd = |f: &dyn Fn(Tensor<4>) -> Tensor<4>, shape: [usize; 4]| {
        let len: usize = shape.iter().product();
        let x = Tensor::<4>::from_data(TensorData::new(uniform(1, len, -1.0, 1.0), shape), &device)
            .require_grad();
        let out = f(x.clone());
        let grads = (out.clone() * out).sum().backward();
        let _ = x.grad(&grads).unwrap().into_data();
    };
    // Attention, shifted windows (with the mask).
    let t = (2 * m - 1) * (2 * m - 1);
    let table = Tensor::<2>::from_data(TensorData::new(uniform(2, t, -1.0, 1.0), [t, 1]), &device)
        .require_grad();
    let mask = Tensor::<3>::from_data(
        TensorData::new(
            bhu_perception::swin::window::shifted_window_mask(hp, wp, m, s),
            [nw, n, n],
        ),
        &device,
    );
    let qkv_shape = [1, windows, n, 3 * c];
    let attn = |kernel: bool| {
        let (table, mask) = (table.clone(), mask.clone());
        move |x: Tensor<4>| {
            let x = x.reshape([windows, n, 3 * c]);
            let out = if kernel {
                bhu_perception::kernels::attention::window_attention(
                    x,
                    table.clone(),
                    Some(mask.clone()),
                    1,
                    m,
                )
            } else {
                window_attention_burn(x, table.clone(), Some(mask.clone()), 1, m)
            };
            out.reshape([1, windows, n, c])
        }
    };
    let (ka, kb) = (attn(true), attn(false));
    let ln = LayerNormConfig::new(c).init(&device);
    let lnk = |x: Tensor<4>| layer_norm(&ln, x);
    let lnb = |x: Tensor<4>| ln.forward(x);
    let shk = |x: Tensor<4>| window_scatter(window_gather(x, m, s) * 2.0, m, s, h, w);
    let shb = |x: Tensor<4>| {
        let t = x.pad([(0, hp - h), (0, wp - w), (0, 0)], PadMode::Constant(0.0));
        let t = window_partition(t.roll(&[-(s as i64), -(s as i64)], &[1, 2]), m) * 2.0;
        window_reverse(t, m, hp, wp)
            .roll(&[s as i64, s as i64], &[1, 2])
            .slice([0..b, 0..h, 0..w, 0..c])
    };
    let x_shape = [b, h, w, c];
    for (name, k, bu, shape) in [
        (
            "window attention",
            &ka as &dyn Fn(Tensor<4>) -> Tensor<4>,
            &kb as &dyn Fn(Tensor<4>) -> Tensor<4>,
            qkv_shape,
        ),
        ("layer norm", &lnk, &lnb, x_shape),
        ("window shuffles (gather + scatter)", &shk, &shb, x_shape),
    ] {
        let (mut tk, mut tb) = (f64::INFINITY, f64::INFINITY);
        for _ in 0..2 {
            tk = tk.min(time(&|| fwd_bwd(k, shape)));
            tb = tb.min(time(&|| fwd_bwd(bu, shape)));
        }
        println!(
            "{name}: kernel {:.1} ms, burn {:.1} ms (forward + backward, {shape:?})",
            tk * 1e3,
            tb * 1e3
        );
    }
}

/// Swin blocks forward + backward (both nano first-stage blocks, regular and shifted, on 12
/// images of 56×120 tokens, C = 32), through the kernels (`SwinBlock::forward` on Flex) and
/// through burn's operations (the block as composed before the attention, LayerNorm and window
/// kernels: window attention, LayerNorm and the shuffles from burn's tensors), interleaved, best
/// of 3.
fn swin_block_timings() {
    use bhu_perception::swin::window::{shifted_window_mask, window_partition, window_reverse};
    use bhu_perception::swin::SwinBlock;
    use bhu_perception::SwinConfig;
    use burn::tensor::ops::PadMode;
    use std::time::Instant;
    let device = Device::flex().autodiff();
    device.seed(3);
    let backbone = SwinConfig::nano().init(&device);
    let (b, h, w, c, m) = (12usize, 56usize, 120usize, 32usize, 7usize);
    let (hp, wp) = (h.div_ceil(m) * m, w.div_ceil(m) * m);
    let n = m * m;
    let nw = (hp / m) * (wp / m);
    let mask = Tensor::<3>::from_data(
        TensorData::new(shifted_window_mask(hp, wp, m, m / 2), [nw, n, n]),
        &device,
    );
    let generic = |blk: &SwinBlock, x: Tensor<4>| {
        let s = blk.shift;
        let mut y = blk.norm1.forward(x.clone());
        y = y.pad([(0, hp - h), (0, wp - w), (0, 0)], PadMode::Constant(0.0));
        if s > 0 {
            y = y.roll(&[-(s as i64), -(s as i64)], &[1, 2]);
        }
        let win = window_partition(y, m);
        let qkv = blk.attn.qkv.forward(win);
        let att = window_attention_burn(
            qkv,
            blk.attn.relative_position_bias_table.val(),
            (s > 0).then(|| mask.clone()),
            blk.attn.num_heads,
            m,
        );
        let mut y = window_reverse(blk.attn.proj.forward(att), m, hp, wp);
        if s > 0 {
            y = y.roll(&[s as i64, s as i64], &[1, 2]);
        }
        let x = x + y.slice([0..b, 0..h, 0..w, 0..c]);
        // The MLP as before this change (its GELU already went through the kernel).
        let z = blk.mlp.forward(blk.norm2.forward(x.clone()));
        x + z
    };
    let data = uniform(1, b * h * w * c, -1.0, 1.0);
    let step = |kernel: bool| {
        let x = Tensor::<4>::from_data(TensorData::new(data.clone(), [b, h, w, c]), &device)
            .require_grad();
        let t = Instant::now();
        let mut y = x.clone();
        for blk in &backbone.stages[0].blocks {
            y = if kernel {
                blk.forward(y, Some(mask.clone()))
            } else {
                generic(blk, y)
            };
        }
        let _ = y.clone().sum().into_scalar::<f32>();
        let fwd = t.elapsed().as_secs_f64();
        let grads = (y.clone() * y).sum().backward();
        let _ = x.grad(&grads).unwrap().into_data();
        (fwd, t.elapsed().as_secs_f64() - fwd)
    };
    let (mut best_k, mut best_b) = ((f64::INFINITY, 0.0), (f64::INFINITY, 0.0));
    for _ in 0..3 {
        let k = step(true);
        let g = step(false);
        if k.0 + k.1 < best_k.0 + best_k.1 {
            best_k = k;
        }
        if g.0 + g.1 < best_b.0 + best_b.1 {
            best_b = g;
        }
    }
    println!(
        "stage-0 blocks: kernels forward {:.0} ms + backward {:.0} ms; burn forward {:.0} ms + backward {:.0} ms",
        best_k.0 * 1e3,
        best_k.1 * 1e3,
        best_b.0 * 1e3,
        best_b.1 * 1e3
    );
}
