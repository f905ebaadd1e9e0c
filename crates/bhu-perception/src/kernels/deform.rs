//! The multi-scale deformable-attention core as one fused CPU kernel with its backward pass
//! (the operation of MaskDINO's `MSDeformAttnFunction`, which the reference runs as a CUDA
//! kernel).
//!
//! For query q, head m, level l (an `H_l×W_l` map starting at token `s_l`) and point p, with
//! attention weight `a` and normalised location `(u, v)`:
//!
//! ```text
//! x = u·W_l − ½,  y = v·H_l − ½,  x₀ = ⌊x⌋,  y₀ = ⌊y⌋,  fx = x − x₀,  fy = y − y₀
//! out[q, m] += a · Σ_corners w_c · value[s_l + y_c·W_l + x_c, m]
//! w = (1−fy)(1−fx), (1−fy)·fx, fy·(1−fx), fy·fx   for (y₀,x₀), (y₀,x₀+1), (y₀+1,x₀), (y₀+1,x₀+1)
//! ```
//!
//! Corners outside the map read zero (`grid_sample`'s zero padding, `align_corners = false`).
//! Gradients: `∂/∂a = ⟨g, sample⟩`; `∂/∂value` scatters `a·w_c·g` to the corners;
//! `∂/∂u = a·W_l·⟨g, ∂sample/∂fx⟩`, `∂/∂v = a·H_l·⟨g, ∂sample/∂fy⟩`.

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::TensorMetadata;
use burn::backend::{backend_extension, Autodiff, Backend, Dispatch, Flex};
use burn::tensor::Tensor;
use rayon::prelude::*;

use super::{f32_data, flex_tensor};

/// The fused deformable-attention core as a backend operation.
#[backend_extension(Flex, Autodiff)]
pub trait MsDeformAttnBackend: Backend {
    /// # Shapes
    /// - `value`: `[B, S, heads, d]`, levels flattened row-major and concatenated
    /// - `locations`: `[B, Q, heads, L, P, 2]`, `(x, y)` normalised to `[0, 1]`
    /// - `weights`: `[B, Q, heads, L, P]`
    /// - returns `[B, Q, heads, d]`
    fn ms_deform_attn(
        value: FloatTensor<Self>,
        locations: FloatTensor<Self>,
        weights: FloatTensor<Self>,
        spatial_shapes: Vec<(usize, usize)>,
    ) -> FloatTensor<Self>;
}

/// The backward pass of [`MsDeformAttnBackend::ms_deform_attn`] on a concrete backend.
pub trait MsDeformAttnGrad: Backend {
    /// Returns the gradients of `(value, locations, weights)` given the output gradient
    /// `grad` (`[B, Q, heads, d]`).
    fn ms_deform_attn_backward(
        value: FloatTensor<Self>,
        locations: FloatTensor<Self>,
        weights: FloatTensor<Self>,
        grad: FloatTensor<Self>,
        spatial_shapes: Vec<(usize, usize)>,
    ) -> [FloatTensor<Self>; 3];
}

/// Sizes of one call, checked against each other.
#[derive(Clone, Copy, Debug)]
struct Dims {
    b: usize,
    s: usize,
    m: usize,
    d: usize,
    q: usize,
    l: usize,
    p: usize,
}

fn dims(
    value: &[usize],
    locations: &[usize],
    weights: &[usize],
    shapes: &[(usize, usize)],
) -> Dims {
    let [b, s, m, d] = value[..] else {
        panic!("value must be [B, S, heads, d], got {value:?}")
    };
    let [lb, q, lm, l, p, two] = locations[..] else {
        panic!("locations must be [B, Q, heads, L, P, 2], got {locations:?}")
    };
    assert!(
        lb == b && lm == m && two == 2 && l == shapes.len(),
        "locations {locations:?} do not match value {value:?} and {} levels",
        shapes.len()
    );
    assert_eq!(weights, &[b, q, m, l, p], "weights shape");
    let total: usize = shapes.iter().map(|&(h, w)| h * w).sum();
    assert_eq!(
        total, s,
        "spatial_shapes cover {total} tokens, value has {s}"
    );
    Dims {
        b,
        s,
        m,
        d,
        q,
        l,
        p,
    }
}

/// Bilinear corners of one sample: `(token offset within the level, weight)` for the in-map
/// corners, and the fractional parts.
#[inline]
fn corners(u: f32, v: f32, h: usize, w: usize) -> ([(usize, f32, bool); 4], f32, f32) {
    let x = u * w as f32 - 0.5;
    let y = v * h as f32 - 0.5;
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (x0, y0) = (x0 as i64, y0 as i64);
    let at = |yy: i64, xx: i64, wt: f32| {
        if yy >= 0 && xx >= 0 && (yy as usize) < h && (xx as usize) < w {
            (yy as usize * w + xx as usize, wt, true)
        } else {
            (0, 0.0, false)
        }
    };
    (
        [
            at(y0, x0, (1.0 - fy) * (1.0 - fx)),
            at(y0, x0 + 1, (1.0 - fy) * fx),
            at(y0 + 1, x0, fy * (1.0 - fx)),
            at(y0 + 1, x0 + 1, fy * fx),
        ],
        fx,
        fy,
    )
}

fn level_starts(shapes: &[(usize, usize)]) -> Vec<usize> {
    shapes
        .iter()
        .scan(0, |acc, &(h, w)| {
            let s = *acc;
            *acc += h * w;
            Some(s)
        })
        .collect()
}

/// Forward on plain slices; `out` is `[B, Q, heads, d]`, one (b, q) row per parallel task.
fn forward_f32(
    value: &[f32],
    loc: &[f32],
    att: &[f32],
    shapes: &[(usize, usize)],
    n: Dims,
) -> Vec<f32> {
    let Dims {
        s, m, d, q, l, p, ..
    } = n;
    let starts = level_starts(shapes);
    let mut out = vec![0.0f32; n.b * q * m * d];
    out.par_chunks_mut(m * d).enumerate().for_each(|(bq, row)| {
        let b = bq / q;
        for head in 0..m {
            let acc = &mut row[head * d..(head + 1) * d];
            for lvl in 0..l {
                let (h, w) = shapes[lvl];
                for pt in 0..p {
                    let k = ((bq * m + head) * l + lvl) * p + pt;
                    let a = att[k];
                    let (cs, _, _) = corners(loc[2 * k], loc[2 * k + 1], h, w);
                    for (tok, wt, ok) in cs {
                        if !ok {
                            continue;
                        }
                        let base = ((b * s + starts[lvl] + tok) * m + head) * d;
                        let aw = a * wt;
                        for (o, v) in acc.iter_mut().zip(&value[base..base + d]) {
                            *o += aw * v;
                        }
                    }
                }
            }
        }
    });
    out
}

/// Backward on plain slices: one task per (batch, head), whose value gradient, location and
/// weight gradients touch only that (batch, head); partial results are assembled in order.
fn backward_f32(
    value: &[f32],
    loc: &[f32],
    att: &[f32],
    grad: &[f32],
    shapes: &[(usize, usize)],
    n: Dims,
) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let Dims {
        b,
        s,
        m,
        d,
        q,
        l,
        p,
    } = n;
    let starts = level_starts(shapes);
    let lp = l * p;
    let parts: Vec<(Vec<f32>, Vec<f32>, Vec<f32>)> = (0..b * m)
        .into_par_iter()
        .map(|bm| {
            let (bi, head) = (bm / m, bm % m);
            let mut gv = vec![0.0f32; s * d];
            let mut gl = vec![0.0f32; q * lp * 2];
            let mut ga = vec![0.0f32; q * lp];
            for qi in 0..q {
                let g = &grad[((bi * q + qi) * m + head) * d..][..d];
                for lvl in 0..l {
                    let (h, w) = shapes[lvl];
                    for pt in 0..p {
                        let k = (((bi * q + qi) * m + head) * l + lvl) * p + pt;
                        let a = att[k];
                        let (cs, fx, fy) = corners(loc[2 * k], loc[2 * k + 1], h, w);
                        // ∂w_c/∂fx and ∂w_c/∂fy per corner.
                        let dwx = [-(1.0 - fy), 1.0 - fy, -fy, fy];
                        let dwy = [-(1.0 - fx), -fx, 1.0 - fx, fx];
                        let mut g_a = 0.0f32;
                        let (mut g_x, mut g_y) = (0.0f32, 0.0f32);
                        for (c, &(tok, wt, ok)) in cs.iter().enumerate() {
                            if !ok {
                                continue;
                            }
                            let v = &value[((bi * s + starts[lvl] + tok) * m + head) * d..][..d];
                            let mut dot = 0.0f32;
                            for (gd, vd) in g.iter().zip(v) {
                                dot += gd * vd;
                            }
                            g_a += wt * dot;
                            g_x += dwx[c] * dot;
                            g_y += dwy[c] * dot;
                            let aw = a * wt;
                            let dst = &mut gv[(starts[lvl] + tok) * d..][..d];
                            for (o, gd) in dst.iter_mut().zip(g) {
                                *o += aw * gd;
                            }
                        }
                        let j = qi * lp + lvl * p + pt;
                        ga[j] = g_a;
                        gl[2 * j] = a * w as f32 * g_x;
                        gl[2 * j + 1] = a * h as f32 * g_y;
                    }
                }
            }
            (gv, gl, ga)
        })
        .collect();
    let mut gv = vec![0.0f32; b * s * m * d];
    let mut gl = vec![0.0f32; b * q * m * lp * 2];
    let mut ga = vec![0.0f32; b * q * m * lp];
    for (bm, (pv, pl, pa)) in parts.into_iter().enumerate() {
        let (bi, head) = (bm / m, bm % m);
        for si in 0..s {
            gv[((bi * s + si) * m + head) * d..][..d].copy_from_slice(&pv[si * d..][..d]);
        }
        for qi in 0..q {
            let row = ((bi * q + qi) * m + head) * lp;
            ga[row..row + lp].copy_from_slice(&pa[qi * lp..][..lp]);
            gl[2 * row..2 * (row + lp)].copy_from_slice(&pl[2 * qi * lp..][..2 * lp]);
        }
    }
    (gv, gl, ga)
}

fn shape_of(t: &FlexTensor) -> Vec<usize> {
    t.shape().to_vec()
}

impl MsDeformAttnBackend for Flex {
    fn ms_deform_attn(
        value: FlexTensor,
        locations: FlexTensor,
        weights: FlexTensor,
        spatial_shapes: Vec<(usize, usize)>,
    ) -> FlexTensor {
        let n = dims(
            &shape_of(&value),
            &shape_of(&locations),
            &shape_of(&weights),
            &spatial_shapes,
        );
        let out = forward_f32(
            &f32_data(&value),
            &f32_data(&locations),
            &f32_data(&weights),
            &spatial_shapes,
            n,
        );
        flex_tensor(out, &[n.b, n.q, n.m, n.d])
    }
}

impl MsDeformAttnGrad for Flex {
    fn ms_deform_attn_backward(
        value: FlexTensor,
        locations: FlexTensor,
        weights: FlexTensor,
        grad: FlexTensor,
        spatial_shapes: Vec<(usize, usize)>,
    ) -> [FlexTensor; 3] {
        let (vs, ls, ws) = (shape_of(&value), shape_of(&locations), shape_of(&weights));
        let n = dims(&vs, &ls, &ws, &spatial_shapes);
        assert_eq!(
            shape_of(&grad),
            [n.b, n.q, n.m, n.d],
            "output gradient shape"
        );
        let (gv, gl, ga) = backward_f32(
            &f32_data(&value),
            &f32_data(&locations),
            &f32_data(&weights),
            &f32_data(&grad),
            &spatial_shapes,
            n,
        );
        [
            flex_tensor(gv, &vs),
            flex_tensor(gl, &ls),
            flex_tensor(ga, &ws),
        ]
    }
}

#[derive(Debug)]
struct MsDeformAttnStep;

impl<B: Backend + MsDeformAttnGrad> Backward<B, 3> for MsDeformAttnStep {
    type State = (
        FloatTensor<B>,
        FloatTensor<B>,
        FloatTensor<B>,
        Vec<(usize, usize)>,
    );

    fn backward(self, ops: Ops<Self::State, 3>, grads: &mut Gradients, _: &mut Checkpointer) {
        let [node_value, node_loc, node_weights] = ops.parents;
        let grad = grads.consume::<B>(&ops.node);
        let (value, locations, weights, shapes) = ops.state;
        let [gv, gl, gw] = B::ms_deform_attn_backward(value, locations, weights, grad, shapes);
        if let Some(node) = node_value {
            grads.register::<B>(node.id, gv);
        }
        if let Some(node) = node_loc {
            grads.register::<B>(node.id, gl);
        }
        if let Some(node) = node_weights {
            grads.register::<B>(node.id, gw);
        }
    }
}

impl<B, C> MsDeformAttnBackend for Autodiff<B, C>
where
    B: Backend + MsDeformAttnBackend + MsDeformAttnGrad,
    C: CheckpointStrategy,
{
    fn ms_deform_attn(
        value: FloatTensor<Self>,
        locations: FloatTensor<Self>,
        weights: FloatTensor<Self>,
        spatial_shapes: Vec<(usize, usize)>,
    ) -> FloatTensor<Self> {
        let prep = MsDeformAttnStep
            .prepare::<C>([value.node(), locations.node(), weights.node()])
            .compute_bound()
            .stateful();
        let (v, l, w) = (
            value.into_primitive(),
            locations.into_primitive(),
            weights.into_primitive(),
        );
        match prep {
            OpsKind::Tracked(prep) => {
                let out =
                    B::ms_deform_attn(v.clone(), l.clone(), w.clone(), spatial_shapes.clone());
                prep.finish((v, l, w, spatial_shapes), out)
            }
            OpsKind::UnTracked(prep) => prep.finish(B::ms_deform_attn(v, l, w, spatial_shapes)),
        }
    }
}

/// [`crate::deform::ms_deform_attn_core`] through the fused kernel (Flex devices only).
///
/// # Shapes
/// As `ms_deform_attn_core`; returns `[B, Q, heads·d]`.
pub fn ms_deform_attn_fused(
    value: Tensor<4>,
    spatial_shapes: &[(usize, usize)],
    sampling_locations: Tensor<6>,
    attention_weights: Tensor<5>,
) -> Tensor<3> {
    let [b, _, m, d] = value.dims();
    let q = sampling_locations.dims()[1];
    let out = <Dispatch as MsDeformAttnBackend>::ms_deform_attn(
        value.into_dispatch(),
        sampling_locations.into_dispatch(),
        attention_weights.into_dispatch(),
        spatial_shapes.to_vec(),
    );
    Tensor::<4>::from_dispatch(out).reshape([b, q, m * d])
}
