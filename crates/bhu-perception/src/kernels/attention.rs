//! Swin window attention in one pass each way (burn composes it from a permute of the joint
//! projection, two batched matmuls, a gathered bias, a broadcast mask, a softmax and another
//! permute, each a full tensor, and as many again backward). Per window w and head h, with
//! `q, k, v` the head's `n × d` slices of the joint projection (n = M² tokens) and
//! `s = d^(−1/2)`:
//!
//! ```text
//! A = (s·q)·kᵀ + B_h + mask_(w mod nW),   P = softmax_rows(A),   O = P·v
//! dv = Pᵀ·dO,   dP = dO·vᵀ,   dA = P ⊙ (dP − rowsum(P ⊙ dP))
//! dq = s·dA·k,  dk = dAᵀ·(s·q),  dB_h[i, j] = Σ_w dA[i, j]  (scattered to the bias table rows)
//! ```
//!
//! Every small product is a row × matrix loop over register tiles of columns, each element
//! summed in a fixed order; the windows are cut into fixed blocks whose bias-gradient partial
//! sums are added in block order, so results do not depend on the thread count. The inner loops are compiled twice, for the
//! baseline and for AVX-512 (chosen at run time); neither contracts to FMA, so both give the
//! same bits.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, Flex, TensorMetadata};
use burn::tensor::{Tensor, TensorData};
use rayon::prelude::*;

use super::{f32_data, flex_tensor};
use crate::swin::window::relative_position_index;

/// Windows per parallel piece (and per bias-gradient partial sum).
const WINDOWS_PER_BLOCK: usize = 8;

/// The shape parameters of a window-attention call.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WindowAttentionShape {
    /// Number of heads.
    pub heads: usize,
    /// Window side M (n = M² tokens per window).
    pub window: usize,
}

/// Window attention as a backend operation.
#[backend_extension(Flex, Autodiff)]
pub trait WindowAttentionBackend: Backend {
    /// `softmax((s·q)·kᵀ + bias + mask)·v` per window and head, heads concatenated.
    ///
    /// # Shapes
    /// - `qkv`: `[windows, n, 3C]`, the joint projection (q, k, v; heads inside each)
    /// - `table`: `[(2M−1)², heads]`, the relative position bias table
    /// - `mask`: `[nW, n, n]`, added to the logits of window `w` as `mask[w mod nW]` (a
    ///   constant: no gradient)
    /// - returns `[windows, n, C]`
    fn window_attention(
        qkv: FloatTensor<Self>,
        table: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        shape: WindowAttentionShape,
    ) -> FloatTensor<Self>;
}

/// The forward pass keeping the probabilities, and the backward pass, on a concrete backend.
pub trait WindowAttentionGrad: Backend {
    /// `(output, probabilities [windows, heads, n, n])`.
    fn window_attention_saving(
        qkv: FloatTensor<Self>,
        table: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        shape: WindowAttentionShape,
    ) -> (FloatTensor<Self>, FloatTensor<Self>);

    /// `[∂L/∂qkv, ∂L/∂table]` from the saved input and probabilities.
    fn window_attention_backward(
        qkv: FloatTensor<Self>,
        probs: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        shape: WindowAttentionShape,
    ) -> [FloatTensor<Self>; 2];
}

/// Sizes of one call, checked against the tensors.
#[derive(Clone, Copy, Debug)]
struct Dims {
    windows: usize,
    n: usize,
    c: usize,
    d: usize,
    heads: usize,
}

impl Dims {
    fn of(qkv: &FlexTensor, shape: WindowAttentionShape) -> Self {
        let s = qkv.shape().to_vec();
        assert_eq!(
            s.len(),
            3,
            "window attention: qkv must be [windows, n, 3C], got {s:?}"
        );
        let (windows, n, c3) = (s[0], s[1], s[2]);
        assert_eq!(
            n,
            shape.window * shape.window,
            "window attention: {n} tokens per window, not M² for M = {}",
            shape.window
        );
        assert!(
            c3 % 3 == 0 && (c3 / 3) % shape.heads == 0,
            "window attention: 3C = {c3} does not split into 3 × {} heads",
            shape.heads
        );
        let c = c3 / 3;
        Self {
            windows,
            n,
            c,
            d: c / shape.heads,
            heads: shape.heads,
        }
    }
}

/// `out[j0 + l] = Σ_e a[e] · b[e·stride + j0 + l]` for l < W, accumulated in registers over e
/// in order.
#[inline(always)]
fn tile<const W: usize>(out: &mut [f32], a: &[f32], b: &[f32], stride: usize, j0: usize) {
    let mut acc = [0.0f32; W];
    for (e, &ae) in a.iter().enumerate() {
        let row: &[f32; W] = b[e * stride + j0..][..W]
            .try_into()
            .expect("tile of W columns");
        for (o, &r) in acc.iter_mut().zip(row) {
            *o += ae * r;
        }
    }
    out[j0..j0 + W].copy_from_slice(&acc);
}

/// `out = a · B` with `B` the `a.len() × out.len()` matrix of row stride `stride` in `b`: column
/// tiles of 32, 16, 8 and 1; every element sums over the rows in order (no FMA contraction, so
/// the same bits on every instruction set and tile width).
#[inline(always)]
fn vec_mat(out: &mut [f32], a: &[f32], b: &[f32], stride: usize) {
    let len = out.len();
    let mut j = 0;
    while j + 32 <= len {
        tile::<32>(out, a, b, stride, j);
        j += 32;
    }
    if j + 16 <= len {
        tile::<16>(out, a, b, stride, j);
        j += 16;
    }
    if j + 8 <= len {
        tile::<8>(out, a, b, stride, j);
        j += 8;
    }
    while j < len {
        tile::<1>(out, a, b, stride, j);
        j += 1;
    }
}

/// `dst[j · n + i] = src[i · n + j]` for an `n × n` matrix.
#[inline(always)]
fn transpose(dst: &mut [f32], src: &[f32], n: usize) {
    for i in 0..n {
        for j in 0..n {
            dst[j * n + i] = src[i * n + j];
        }
    }
}

/// Defines `$name(args)`: `$body` compiled for AVX-512 when the CPU has it (chosen at run time),
/// for the baseline otherwise.
macro_rules! multiversion {
    ($(#[$attr:meta])* fn $name:ident($($arg:ident: $ty:ty),* $(,)?) $body:block) => {
        $(#[$attr])*
        fn $name($($arg: $ty),*) {
            #[inline(always)]
            fn body($($arg: $ty),*) $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,avx")]
                unsafe fn v4($($arg: $ty),*) {
                    body($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the features were detected on this CPU.
                    return unsafe { v4($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
    ($(#[$attr:meta])* fn $name:ident($($arg:ident: $ty:ty),* $(,)?) -> $ret:ty $body:block) => {
        $(#[$attr])*
        fn $name($($arg: $ty),*) -> $ret {
            #[inline(always)]
            fn body($($arg: $ty),*) -> $ret $body
            #[cfg(target_arch = "x86_64")]
            {
                #[target_feature(enable = "avx512f,avx2,avx")]
                unsafe fn v4($($arg: $ty),*) -> $ret {
                    body($($arg),*)
                }
                if std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the features were detected on this CPU.
                    return unsafe { v4($($arg),*) };
                }
            }
            body($($arg),*)
        }
    };
}

/// Per-thread scratch of one window and head.
struct Scratch {
    q: Vec<f32>,
    kt: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    vt: Vec<f32>,
    g: Vec<f32>,
    o: Vec<f32>,
    dq: Vec<f32>,
    dk: Vec<f32>,
    dv: Vec<f32>,
    dp: Vec<f32>,
    pt: Vec<f32>,
    dat: Vec<f32>,
}

impl Scratch {
    fn new(n: usize, d: usize) -> Self {
        let z = |len: usize| vec![0.0f32; len];
        Self {
            q: z(n * d),
            kt: z(n * d),
            k: z(n * d),
            v: z(n * d),
            vt: z(n * d),
            g: z(n * d),
            o: z(n * d),
            dq: z(n * d),
            dk: z(n * d),
            dv: z(n * d),
            dp: z(n * n),
            pt: z(n * n),
            dat: z(n * n),
        }
    }
}

/// The bias of every (query, key) pair per head, `[heads, n·n]`.
fn gathered_bias(table: &[f32], m: usize, heads: usize) -> Vec<f32> {
    let index = relative_position_index(m);
    let nn = index.len();
    assert_eq!(
        table.len(),
        (2 * m - 1) * (2 * m - 1) * heads,
        "window attention: bias table size"
    );
    let mut bias = vec![0.0f32; heads * nn];
    for (ij, &row) in index.iter().enumerate() {
        for h in 0..heads {
            bias[h * nn + ij] = table[row as usize * heads + h];
        }
    }
    bias
}

/// The read-only inputs of one forward call.
struct Forward<'a> {
    qkv: &'a [f32],
    dims: Dims,
    bias: &'a [f32],
    mask: &'a [f32],
    mask_windows: usize,
    scale: f32,
}

multiversion! {
    /// Forward of the windows of block `block` into its `out` and `probs` pieces.
    fn forward_block(f: &Forward<'_>, block: usize, out: &mut [f32], probs: &mut [f32]) {
        let Dims { n, c, d, heads, .. } = f.dims;
        let nn = n * n;
        let mut sc = Scratch::new(n, d);
        for (wl, (out, probs)) in out
            .chunks_mut(n * c)
            .zip(probs.chunks_mut(heads * nn))
            .enumerate()
        {
            let w = block * WINDOWS_PER_BLOCK + wl;
            let x = &f.qkv[w * n * 3 * c..][..n * 3 * c];
            let mask = &f.mask[(w % f.mask_windows) * nn..][..nn];
            for h in 0..heads {
                for t in 0..n {
                    let row = &x[t * 3 * c + h * d..];
                    for (q, &v) in sc.q[t * d..][..d].iter_mut().zip(&row[..d]) {
                        *q = v * f.scale;
                    }
                    for (e, &v) in row[c..][..d].iter().enumerate() {
                        sc.kt[e * n + t] = v;
                    }
                    sc.v[t * d..][..d].copy_from_slice(&row[2 * c..][..d]);
                }
                let p = &mut probs[h * nn..][..nn];
                let bias = &f.bias[h * nn..][..nn];
                for i in 0..n {
                    let row = &mut p[i * n..][..n];
                    vec_mat(row, &sc.q[i * d..][..d], &sc.kt, n);
                    let mut max = f32::NEG_INFINITY;
                    for ((a, &b), &mk) in row
                        .iter_mut()
                        .zip(&bias[i * n..][..n])
                        .zip(&mask[i * n..][..n])
                    {
                        *a = *a + b + mk;
                        max = max.max(*a);
                    }
                    let mut sum = 0.0f32;
                    for a in row.iter_mut() {
                        *a = (*a - max).exp();
                        sum += *a;
                    }
                    let inv = 1.0 / sum;
                    for a in row.iter_mut() {
                        *a *= inv;
                    }
                    vec_mat(&mut sc.o[i * d..][..d], row, &sc.v, d);
                }
                for t in 0..n {
                    out[t * c + h * d..][..d].copy_from_slice(&sc.o[t * d..][..d]);
                }
            }
        }
    }
}

/// Forward on slices: `(output [windows, n, C], probabilities [windows, heads, n, n])`.
fn forward_f32(
    qkv: &[f32],
    dims: Dims,
    bias: &[f32],
    mask: &[f32],
    mask_windows: usize,
) -> (Vec<f32>, Vec<f32>) {
    let Dims {
        windows,
        n,
        c,
        d,
        heads,
    } = dims;
    let nn = n * n;
    assert_eq!(qkv.len(), windows * n * 3 * c, "window attention: qkv size");
    assert!(
        mask_windows > 0 && mask.len() == mask_windows * nn,
        "window attention: mask must be [nW, n, n]"
    );
    let f = Forward {
        qkv,
        dims,
        bias,
        mask,
        mask_windows,
        scale: (d as f64).powf(-0.5) as f32,
    };
    let mut out = vec![0.0f32; windows * n * c];
    let mut probs = vec![0.0f32; windows * heads * nn];
    let wb = WINDOWS_PER_BLOCK;
    out.par_chunks_mut(wb * n * c)
        .zip(probs.par_chunks_mut(wb * heads * nn))
        .enumerate()
        .for_each(|(block, (out, probs))| forward_block(&f, block, out, probs));
    (out, probs)
}

/// The read-only inputs of one backward call.
struct BackwardInputs<'a> {
    qkv: &'a [f32],
    probs: &'a [f32],
    grad: &'a [f32],
    dims: Dims,
    scale: f32,
}

multiversion! {
    /// Backward of the windows of block `block` into its `dqkv` piece; returns the block's
    /// partial bias gradient `[heads, n·n]`.
    fn backward_block(f: &BackwardInputs<'_>, block: usize, dqkv: &mut [f32]) -> Vec<f32> {
        let Dims { n, c, d, heads, .. } = f.dims;
        let nn = n * n;
        let mut dbias = vec![0.0f32; heads * nn];
        let mut sc = Scratch::new(n, d);
        for (wl, dx) in dqkv.chunks_mut(n * 3 * c).enumerate() {
            let w = block * WINDOWS_PER_BLOCK + wl;
            let x = &f.qkv[w * n * 3 * c..][..n * 3 * c];
            let gw = &f.grad[w * n * c..][..n * c];
            for h in 0..heads {
                for t in 0..n {
                    let row = &x[t * 3 * c + h * d..];
                    for (q, &v) in sc.q[t * d..][..d].iter_mut().zip(&row[..d]) {
                        *q = v * f.scale;
                    }
                    for (e, &v) in row[2 * c..][..d].iter().enumerate() {
                        sc.vt[e * n + t] = v;
                    }
                    sc.k[t * d..][..d].copy_from_slice(&row[c..][..d]);
                    sc.g[t * d..][..d].copy_from_slice(&gw[t * c + h * d..][..d]);
                }
                let p = &f.probs[(w * heads + h) * nn..][..nn];
                let db = &mut dbias[h * nn..][..nn];
                for i in 0..n {
                    let prow = &p[i * n..][..n];
                    // dP[i] = dO[i]·vᵀ
                    let dp = &mut sc.dp[i * n..][..n];
                    vec_mat(dp, &sc.g[i * d..][..d], &sc.vt, n);
                    let mut dot = 0.0f32;
                    for (&a, &b) in prow.iter().zip(dp.iter()) {
                        dot += a * b;
                    }
                    // dA[i] = P[i] ⊙ (dP[i] − dot)
                    for (a, &pij) in dp.iter_mut().zip(prow) {
                        *a = pij * (*a - dot);
                    }
                    for (b, &a) in db[i * n..][..n].iter_mut().zip(dp.iter()) {
                        *b += a;
                    }
                    // dq[i] = dA[i]·k (scaled below)
                    vec_mat(&mut sc.dq[i * d..][..d], dp, &sc.k, d);
                }
                // dv = Pᵀ·dO, dk = dAᵀ·(s·q)
                transpose(&mut sc.pt, p, n);
                transpose(&mut sc.dat, &sc.dp, n);
                for j in 0..n {
                    vec_mat(&mut sc.dv[j * d..][..d], &sc.pt[j * n..][..n], &sc.g, d);
                    vec_mat(&mut sc.dk[j * d..][..d], &sc.dat[j * n..][..n], &sc.q, d);
                }
                for t in 0..n {
                    let row = &mut dx[t * 3 * c + h * d..];
                    for (o, &v) in row[..d].iter_mut().zip(&sc.dq[t * d..][..d]) {
                        *o = v * f.scale;
                    }
                    row[c..][..d].copy_from_slice(&sc.dk[t * d..][..d]);
                    row[2 * c..][..d].copy_from_slice(&sc.dv[t * d..][..d]);
                }
            }
        }
        dbias
    }
}

/// Backward on slices: `(∂L/∂qkv [windows, n, 3C], ∂L/∂bias [heads, n·n])`.
fn backward_f32(qkv: &[f32], probs: &[f32], grad: &[f32], dims: Dims) -> (Vec<f32>, Vec<f32>) {
    let Dims {
        windows,
        n,
        c,
        d,
        heads,
    } = dims;
    let nn = n * n;
    assert_eq!(
        probs.len(),
        windows * heads * nn,
        "window attention: probabilities"
    );
    assert_eq!(
        grad.len(),
        windows * n * c,
        "window attention: gradient size"
    );
    let f = BackwardInputs {
        qkv,
        probs,
        grad,
        dims,
        scale: (d as f64).powf(-0.5) as f32,
    };
    let mut dqkv = vec![0.0f32; windows * n * 3 * c];
    let partials: Vec<Vec<f32>> = dqkv
        .par_chunks_mut(WINDOWS_PER_BLOCK * n * 3 * c)
        .enumerate()
        .map(|(block, dqkv)| backward_block(&f, block, dqkv))
        .collect();
    let mut dbias = vec![0.0f32; heads * nn];
    for part in &partials {
        for (o, &v) in dbias.iter_mut().zip(part) {
            *o += v;
        }
    }
    (dqkv, dbias)
}

/// Scatters `[heads, n·n]` pair gradients into the `[(2M−1)², heads]` table, in pair order.
fn scatter_bias(dbias: &[f32], m: usize, heads: usize) -> Vec<f32> {
    let index = relative_position_index(m);
    let nn = index.len();
    let mut table = vec![0.0f32; (2 * m - 1) * (2 * m - 1) * heads];
    for h in 0..heads {
        for (ij, &row) in index.iter().enumerate() {
            table[row as usize * heads + h] += dbias[h * nn + ij];
        }
    }
    table
}

impl WindowAttentionGrad for Flex {
    fn window_attention_saving(
        qkv: FlexTensor,
        table: FlexTensor,
        mask: FlexTensor,
        shape: WindowAttentionShape,
    ) -> (FlexTensor, FlexTensor) {
        let dims = Dims::of(&qkv, shape);
        let bias = gathered_bias(&f32_data(&table), shape.window, shape.heads);
        let mask_shape = mask.shape().to_vec();
        assert!(
            mask_shape.len() == 3 && mask_shape[1] == dims.n && mask_shape[2] == dims.n,
            "window attention: mask must be [nW, n, n], got {mask_shape:?}"
        );
        let (out, probs) = forward_f32(
            &f32_data(&qkv),
            dims,
            &bias,
            &f32_data(&mask),
            mask_shape[0],
        );
        (
            flex_tensor(out, &[dims.windows, dims.n, dims.c]),
            flex_tensor(probs, &[dims.windows, dims.heads, dims.n, dims.n]),
        )
    }

    fn window_attention_backward(
        qkv: FlexTensor,
        probs: FlexTensor,
        grad: FlexTensor,
        shape: WindowAttentionShape,
    ) -> [FlexTensor; 2] {
        let dims = Dims::of(&qkv, shape);
        let (dqkv, dbias) =
            backward_f32(&f32_data(&qkv), &f32_data(&probs), &f32_data(&grad), dims);
        let m = shape.window;
        [
            flex_tensor(dqkv, &[dims.windows, dims.n, 3 * dims.c]),
            flex_tensor(
                scatter_bias(&dbias, m, shape.heads),
                &[(2 * m - 1) * (2 * m - 1), shape.heads],
            ),
        ]
    }
}

impl WindowAttentionBackend for Flex {
    fn window_attention(
        qkv: FlexTensor,
        table: FlexTensor,
        mask: FlexTensor,
        shape: WindowAttentionShape,
    ) -> FlexTensor {
        Self::window_attention_saving(qkv, table, mask, shape).0
    }
}

#[derive(Debug)]
struct AttentionStep;

impl<B: Backend + WindowAttentionGrad> Backward<B, 3> for AttentionStep {
    type State = (FloatTensor<B>, FloatTensor<B>, WindowAttentionShape);

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_qkv, node_table, _] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (qkv, probs, shape) = ops.state;
        let [dqkv, dtable] = B::window_attention_backward(qkv, probs, grad, shape);
        for (node, g) in [(node_qkv, dqkv), (node_table, dtable)] {
            if let Some(node) = node {
                grads.register::<B>(node.id, g);
            }
        }
    }
}

impl<B, C> WindowAttentionBackend for Autodiff<B, C>
where
    B: Backend + WindowAttentionBackend + WindowAttentionGrad,
    C: CheckpointStrategy,
{
    fn window_attention(
        qkv: FloatTensor<Self>,
        table: FloatTensor<Self>,
        mask: FloatTensor<Self>,
        shape: WindowAttentionShape,
    ) -> FloatTensor<Self> {
        let prep = AttentionStep
            .prepare::<C>([qkv.node(), table.node(), mask.node()])
            .compute_bound()
            .stateful();
        let (qkv, table, mask) = (
            qkv.into_primitive(),
            table.into_primitive(),
            mask.into_primitive(),
        );
        match prep {
            OpsKind::Tracked(prep) => {
                let (out, probs) = B::window_attention_saving(qkv.clone(), table, mask, shape);
                prep.finish((qkv, probs, shape), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::window_attention(qkv, table, mask, shape)),
        }
    }
}

/// Window attention through the kernel on a Flex device (`mask` `None`: no mask). Callers on
/// other devices use burn's generic operations instead ([`crate::swin::WindowAttention`]).
///
/// # Shapes
/// - `qkv`: `[windows, M², 3C]`; `table`: `[(2M−1)², heads]`; `mask`: `[nW, M², M²]`
/// - returns `[windows, M², C]`
pub fn window_attention(
    qkv: Tensor<3>,
    table: Tensor<2>,
    mask: Option<Tensor<3>>,
    heads: usize,
    window: usize,
) -> Tensor<3> {
    let n = window * window;
    let mask = mask.unwrap_or_else(|| {
        Tensor::<3>::from_data(
            TensorData::new(vec![0.0f32; n * n], [1, n, n]),
            &qkv.device(),
        )
    });
    Tensor::<3>::from_dispatch(<Dispatch as WindowAttentionBackend>::window_attention(
        qkv.into_dispatch(),
        table.into_dispatch(),
        mask.into_dispatch(),
        WindowAttentionShape { heads, window },
    ))
}
