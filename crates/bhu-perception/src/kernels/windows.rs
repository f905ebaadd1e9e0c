//! Swin's window shuffles as single copies: zero padding to the window grid, the cyclic shift
//! and the window partition in one gather, and the window reverse, the reverse shift and the
//! crop in one scatter (burn composes each from a pad, a roll and a permute, three full copies
//! each way). The two maps are adjoint: each is the other's backward.
//!
//! Window slot `(b, wy, wx, ty, tx)` holds, with `(py, px) = (wy·M + ty, wx·M + tx)` on the
//! padded `Hp × Wp` grid, the map's pixel `((py + s) mod Hp, (px + s) mod Wp)` when it lies
//! inside `H × W`, else zero (s = the shift, 0 for regular windows).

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

/// The geometry of a window shuffle.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WindowGrid {
    /// Batch.
    pub batch: usize,
    /// Map height H and width W (before padding).
    pub h: usize,
    /// See `h`.
    pub w: usize,
    /// Channels.
    pub c: usize,
    /// Window side M.
    pub m: usize,
    /// Cyclic shift s (0 ≤ s < M).
    pub shift: usize,
}

impl WindowGrid {
    fn padded(&self) -> (usize, usize) {
        (
            self.h.div_ceil(self.m) * self.m,
            self.w.div_ceil(self.m) * self.m,
        )
    }

    fn windows(&self) -> usize {
        let (hp, wp) = self.padded();
        self.batch * (hp / self.m) * (wp / self.m)
    }

    /// The map pixel `(y, x)` of padded-grid position `(py, px)`, if inside the map.
    #[inline]
    fn source(&self, py: usize, px: usize) -> Option<(usize, usize)> {
        let (hp, wp) = self.padded();
        let (y, x) = ((py + self.shift) % hp, (px + self.shift) % wp);
        (y < self.h && x < self.w).then_some((y, x))
    }

    /// The window slot (window index within the image, token) of map pixel `(y, x)`.
    #[inline]
    fn slot(&self, y: usize, x: usize) -> (usize, usize) {
        let (hp, wp) = self.padded();
        let (py, px) = ((y + hp - self.shift) % hp, (x + wp - self.shift) % wp);
        let m = self.m;
        ((py / m) * (wp / m) + px / m, (py % m) * m + px % m)
    }
}

/// Window gather / scatter as backend operations.
#[backend_extension(Flex, Autodiff)]
pub trait WindowShuffleBackend: Backend {
    /// `[B, H, W, C]` → `[B·nW, M², C]`: pad, shift by −s, partition.
    fn window_gather(x: FloatTensor<Self>, grid: WindowGrid) -> FloatTensor<Self>;

    /// `[B·nW, M², C]` → `[B, H, W, C]`: reverse, shift by +s, crop.
    fn window_scatter(windows: FloatTensor<Self>, grid: WindowGrid) -> FloatTensor<Self>;
}

fn gather_f32(x: &[f32], g: WindowGrid) -> Vec<f32> {
    let (m, c) = (g.m, g.c);
    assert_eq!(
        x.len(),
        g.batch * g.h * g.w * c,
        "window gather: input size"
    );
    let (hp, wp) = g.padded();
    let per_image = (hp / m) * (wp / m);
    let mut out = vec![0.0f32; g.windows() * m * m * c];
    if c == 0 {
        return out;
    }
    out.par_chunks_mut(m * m * c)
        .enumerate()
        .for_each(|(win, o)| {
            let (b, wi) = (win / per_image, win % per_image);
            let (wy, wx) = (wi / (wp / m), wi % (wp / m));
            for (t, o) in o.chunks_mut(c).enumerate() {
                if let Some((y, xx)) = g.source(wy * m + t / m, wx * m + t % m) {
                    o.copy_from_slice(&x[((b * g.h + y) * g.w + xx) * c..][..c]);
                }
            }
        });
    out
}

fn scatter_f32(windows: &[f32], g: WindowGrid) -> Vec<f32> {
    let (m, c) = (g.m, g.c);
    assert_eq!(
        windows.len(),
        g.windows() * m * m * c,
        "window scatter: input size"
    );
    let (hp, wp) = g.padded();
    let per_image = (hp / m) * (wp / m);
    let mut out = vec![0.0f32; g.batch * g.h * g.w * c];
    if c == 0 || g.w == 0 {
        return out;
    }
    out.par_chunks_mut(g.w * c)
        .enumerate()
        .for_each(|(row, o)| {
            let (b, y) = (row / g.h, row % g.h);
            for (xx, o) in o.chunks_mut(c).enumerate() {
                let (wi, t) = g.slot(y, xx);
                o.copy_from_slice(&windows[((b * per_image + wi) * m * m + t) * c..][..c]);
            }
        });
    out
}

impl WindowShuffleBackend for Flex {
    fn window_gather(x: FlexTensor, grid: WindowGrid) -> FlexTensor {
        assert_eq!(
            x.shape().to_vec(),
            vec![grid.batch, grid.h, grid.w, grid.c],
            "window gather: input shape"
        );
        let out = gather_f32(&f32_data(&x), grid);
        flex_tensor(out, &[grid.windows(), grid.m * grid.m, grid.c])
    }

    fn window_scatter(windows: FlexTensor, grid: WindowGrid) -> FlexTensor {
        assert_eq!(
            windows.shape().to_vec(),
            vec![grid.windows(), grid.m * grid.m, grid.c],
            "window scatter: input shape"
        );
        let out = scatter_f32(&f32_data(&windows), grid);
        flex_tensor(out, &[grid.batch, grid.h, grid.w, grid.c])
    }
}

#[derive(Debug)]
struct GatherStep;

#[derive(Debug)]
struct ScatterStep;

impl<B: Backend + WindowShuffleBackend> Backward<B, 1> for GatherStep {
    type State = WindowGrid;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        if let Some(node) = node {
            grads.register::<B>(node.id, B::window_scatter(grad, ops.state));
        }
    }
}

impl<B: Backend + WindowShuffleBackend> Backward<B, 1> for ScatterStep {
    type State = WindowGrid;

    fn backward(self, ops: Ops<Self::State, 1>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        if let Some(node) = node {
            grads.register::<B>(node.id, B::window_gather(grad, ops.state));
        }
    }
}

impl<B, C> WindowShuffleBackend for Autodiff<B, C>
where
    B: Backend + WindowShuffleBackend,
    C: CheckpointStrategy,
{
    fn window_gather(x: FloatTensor<Self>, grid: WindowGrid) -> FloatTensor<Self> {
        let prep = GatherStep
            .prepare::<C>([x.node()])
            .compute_bound()
            .stateful();
        let x = x.into_primitive();
        match prep {
            OpsKind::Tracked(prep) => prep.finish(grid, B::window_gather(x, grid)),
            OpsKind::UnTracked(prep) => prep.finish(B::window_gather(x, grid)),
        }
    }

    fn window_scatter(windows: FloatTensor<Self>, grid: WindowGrid) -> FloatTensor<Self> {
        let prep = ScatterStep
            .prepare::<C>([windows.node()])
            .compute_bound()
            .stateful();
        let windows = windows.into_primitive();
        match prep {
            OpsKind::Tracked(prep) => prep.finish(grid, B::window_scatter(windows, grid)),
            OpsKind::UnTracked(prep) => prep.finish(B::window_scatter(windows, grid)),
        }
    }
}

/// Pad to the window grid, shift by −`shift`, partition into `m`×`m` windows: one copy on Flex
/// devices.
///
/// # Shapes
/// `x` `[B, H, W, C]` → `[B·nW, M², C]` (nW windows of the padded map per image, row-major)
pub fn window_gather(x: Tensor<4>, m: usize, shift: usize) -> Tensor<3> {
    let [batch, h, w, c] = x.dims();
    let grid = WindowGrid {
        batch,
        h,
        w,
        c,
        m,
        shift,
    };
    Tensor::<3>::from_dispatch(<Dispatch as WindowShuffleBackend>::window_gather(
        x.into_dispatch(),
        grid,
    ))
}

/// The adjoint of [`window_gather`]: reverse the partition, shift by +`shift`, crop to
/// `h` × `w`.
///
/// # Shapes
/// `windows` `[B·nW, M², C]` → `[B, H, W, C]`
pub fn window_scatter(windows: Tensor<3>, m: usize, shift: usize, h: usize, w: usize) -> Tensor<4> {
    let [bn, n, c] = windows.dims();
    assert_eq!(
        n,
        m * m,
        "window scatter: {n} tokens per window, not {m}×{m}"
    );
    let per_image = h.div_ceil(m) * w.div_ceil(m);
    assert!(
        per_image > 0 && bn.is_multiple_of(per_image),
        "window scatter: {bn} windows do not tile {h}×{w}"
    );
    let grid = WindowGrid {
        batch: bn / per_image,
        h,
        w,
        c,
        m,
        shift,
    };
    Tensor::<4>::from_dispatch(<Dispatch as WindowShuffleBackend>::window_scatter(
        windows.into_dispatch(),
        grid,
    ))
}
