//! Tests of multi-scale deformable attention and the MaskDINO pixel decoder: the sampling core
//! against a direct f64 loop (bilinear with zero padding written out), gradients of the sampling
//! against central finite differences of that loop, the attention module in its initial state
//! (uniform weights) against the mean of the projected values at the reference points, the
//! reference initialisation, positional encoding and reference points, decoder shapes at 224×480,
//! batch independence, a closed-form parameter count, gradient flow to every parameter, and
//! configuration errors.

use bhu_perception::deform::{
    directional_grid_bias, ms_deform_attn_core, ms_deform_attn_core_generic, MsDeformAttnConfig,
    MsDeformAttnConfigError,
};
use bhu_perception::pixel_decoder::{
    reference_points, sine_position_encoding, PixelDecoder, PixelDecoderConfig,
    PixelDecoderConfigError,
};
use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::ops::{GridSampleOptions, GridSamplePaddingMode, InterpolateMode};
use burn::tensor::{Device, Distribution, Gradients, Tensor, TensorData};

fn dev() -> Device {
    Device::flex()
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

/// A small deterministic generator (splitmix64) so the f64 references see the same numbers.
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f32 {
        (lo + (hi - lo) * self.next_f64()) as f32
    }
    fn vec(&mut self, n: usize, lo: f64, hi: f64) -> Vec<f32> {
        (0..n).map(|_| self.uniform(lo, hi)).collect()
    }
}

fn tensor<const D: usize>(data: &[f32], shape: [usize; D], device: &Device) -> Tensor<D> {
    Tensor::from_data(TensorData::new(data.to_vec(), shape), device)
}

/// Bilinear sample of an h×w map (row-major, `at(row, col)`) at pixel coordinates (x, y), where
/// pixel (r, c) has its centre at (c, r); corners outside the map contribute zero.
fn bilinear(at: impl Fn(usize, usize) -> f64, h: usize, w: usize, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let mut out = 0.0;
    for (dy, wy) in [(0.0, 1.0 - fy), (1.0, fy)] {
        for (dx, wx) in [(0.0, 1.0 - fx), (1.0, fx)] {
            let (xi, yi) = (x0 + dx, y0 + dy);
            if xi >= 0.0 && yi >= 0.0 && (xi as usize) < w && (yi as usize) < h {
                out += wx * wy * at(yi as usize, xi as usize);
            }
        }
    }
    out
}

/// Problem sizes of the core tests.
#[derive(Clone, Copy)]
struct Dims {
    b: usize,
    q: usize,
    m: usize,
    d: usize,
    p: usize,
}

/// The deformable attention core written out in f64: for every (b, q, head, channel), the sum
/// over levels and points of weight × bilinear sample at `(x·W − ½, y·H − ½)`.
fn core_reference(
    value: &[f32],
    shapes: &[(usize, usize)],
    loc: &[f32],
    weights: &[f32],
    n: Dims,
) -> Vec<f64> {
    let l = shapes.len();
    let s: usize = shapes.iter().map(|&(h, w)| h * w).sum();
    let mut out = vec![0.0; n.b * n.q * n.m * n.d];
    for b in 0..n.b {
        for q in 0..n.q {
            for m in 0..n.m {
                for c in 0..n.d {
                    let mut acc = 0.0;
                    let mut start = 0;
                    for (lvl, &(h, w)) in shapes.iter().enumerate() {
                        for p in 0..n.p {
                            let i = (((b * n.q + q) * n.m + m) * l + lvl) * n.p + p;
                            let (x, y) = (loc[2 * i] as f64, loc[2 * i + 1] as f64);
                            let at = |r: usize, col: usize| {
                                value[((b * s + start + r * w + col) * n.m + m) * n.d + c] as f64
                            };
                            let v = bilinear(at, h, w, x * w as f64 - 0.5, y * h as f64 - 0.5);
                            acc += weights[i] as f64 * v;
                        }
                        start += h * w;
                    }
                    out[((b * n.q + q) * n.m + m) * n.d + c] = acc;
                }
            }
        }
    }
    out
}

/// Random inputs of the core: values, locations in [−0.15, 1.15]² (some outside the map) and
/// positive weights.
fn core_inputs(n: Dims, shapes: &[(usize, usize)], seed: u64) -> (Vec<f32>, Vec<f32>, Vec<f32>) {
    let mut rng = Rng(seed);
    let s: usize = shapes.iter().map(|&(h, w)| h * w).sum();
    let l = shapes.len();
    let value = rng.vec(n.b * s * n.m * n.d, -1.0, 1.0);
    let loc = rng.vec(n.b * n.q * n.m * l * n.p * 2, -0.15, 1.15);
    let weights = rng.vec(n.b * n.q * n.m * l * n.p, 0.0, 1.0);
    (value, loc, weights)
}

fn run_core(
    value: &[f32],
    shapes: &[(usize, usize)],
    loc: &[f32],
    weights: &[f32],
    n: Dims,
    device: &Device,
) -> Tensor<3> {
    let s: usize = shapes.iter().map(|&(h, w)| h * w).sum();
    let l = shapes.len();
    ms_deform_attn_core(
        tensor(value, [n.b, s, n.m, n.d], device),
        shapes,
        tensor(loc, [n.b, n.q, n.m, l, n.p, 2], device),
        tensor(weights, [n.b, n.q, n.m, l, n.p], device),
    )
}

#[test]
fn ms_deform_attn_core_equals_direct_loop() {
    let device = dev();
    let shapes = [(3, 5), (4, 7)];
    let n = Dims {
        b: 2,
        q: 5,
        m: 2,
        d: 3,
        p: 3,
    };
    let (value, loc, weights) = core_inputs(n, &shapes, 7);
    // The test is meant to cover samples that fall (partly) outside the map.
    let outside = loc.iter().filter(|&&v| !(0.0..=1.0).contains(&v)).count();
    assert!(outside >= 5, "only {outside} coordinates outside [0, 1]");
    let got = to_vec(run_core(&value, &shapes, &loc, &weights, n, &device));
    let want = core_reference(&value, &shapes, &loc, &weights, n);
    assert_eq!(got.len(), want.len());
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        assert!((*g as f64 - w).abs() < 1e-5, "element {i}: {g} vs {w}");
    }
}

#[test]
fn generic_core_equals_direct_loop() {
    // The grid_sample path (non-CPU devices), on the CPU against the same f64 loop.
    let device = dev();
    let shapes = [(3, 5), (4, 7)];
    let n = Dims {
        b: 2,
        q: 5,
        m: 2,
        d: 3,
        p: 3,
    };
    let (value, loc, weights) = core_inputs(n, &shapes, 8);
    let s: usize = shapes.iter().map(|&(h, w)| h * w).sum();
    let l = shapes.len();
    let got = to_vec(ms_deform_attn_core_generic(
        tensor(&value, [n.b, s, n.m, n.d], &device),
        &shapes,
        tensor(&loc, [n.b, n.q, n.m, l, n.p, 2], &device),
        tensor(&weights, [n.b, n.q, n.m, l, n.p], &device),
    ));
    let want = core_reference(&value, &shapes, &loc, &weights, n);
    for (i, (g, w)) in got.iter().zip(&want).enumerate() {
        assert!((*g as f64 - w).abs() < 1e-5, "element {i}: {g} vs {w}");
    }
}

#[test]
fn fused_core_matches_generic_values_and_gradients() {
    // Four levels, several heads and points, locations partly outside: the fused CPU kernel
    // against burn's grid_sample composition, forward and all three gradients.
    let device = dev().autodiff();
    let shapes = [(6, 9), (3, 5), (2, 3), (1, 2)];
    let n = Dims {
        b: 2,
        q: 7,
        m: 3,
        d: 4,
        p: 3,
    };
    let (value, loc, weights) = core_inputs(n, &shapes, 21);
    let coef = Rng(4).vec(n.b * n.q * n.m * n.d, -1.0, 1.0);
    let s: usize = shapes.iter().map(|&(h, w)| h * w).sum();
    let l = shapes.len();
    type Core = fn(Tensor<4>, &[(usize, usize)], Tensor<6>, Tensor<5>) -> Tensor<3>;
    let run = |core: Core| {
        let v = tensor(&value, [n.b, s, n.m, n.d], &device).require_grad();
        let lo = tensor(&loc, [n.b, n.q, n.m, l, n.p, 2], &device).require_grad();
        let wt = tensor(&weights, [n.b, n.q, n.m, l, n.p], &device).require_grad();
        let out = core(v.clone(), &shapes, lo.clone(), wt.clone());
        let loss = (out.clone() * tensor(&coef, [n.b, n.q, n.m * n.d], &device)).sum();
        let grads = loss.backward();
        [
            to_vec(out),
            to_vec(v.grad(&grads).unwrap()),
            to_vec(lo.grad(&grads).unwrap()),
            to_vec(wt.grad(&grads).unwrap()),
        ]
    };
    let fused = run(ms_deform_attn_core);
    let generic = run(ms_deform_attn_core_generic);
    for (what, (f, g)) in ["output", "d/d value", "d/d locations", "d/d weights"]
        .iter()
        .zip(fused.iter().zip(&generic))
    {
        assert_eq!(f.len(), g.len(), "{what}");
        let scale = g.iter().fold(0.0f32, |a, v| a.max(v.abs()));
        assert!(scale > 0.0, "{what} is all zero");
        for (i, (a, b)) in f.iter().zip(g).enumerate() {
            assert!(
                (a - b).abs() <= 1e-4 * scale.max(1.0),
                "{what}[{i}]: fused {a} vs generic {b}"
            );
        }
    }
}

/// `Σ coef · out` of burn's `grid_sample_2d` and its f64 reference, for gradient checks.
fn grid_sample_reference(
    input: &[f32],
    [n, c, h, w]: [usize; 4],
    grid: &[f32],
    points: usize,
    coef: &[f32],
) -> f64 {
    let mut total = 0.0;
    for b in 0..n {
        for ch in 0..c {
            for k in 0..points {
                let gx = grid[2 * (b * points + k)] as f64;
                let gy = grid[2 * (b * points + k) + 1] as f64;
                // align_corners = false: −1 ↦ −½, 1 ↦ W − ½.
                let x = (gx + 1.0) * w as f64 / 2.0 - 0.5;
                let y = (gy + 1.0) * h as f64 / 2.0 - 0.5;
                let at = |r: usize, col: usize| input[((b * c + ch) * h + r) * w + col] as f64;
                total += coef[(b * c + ch) * points + k] as f64 * bilinear(at, h, w, x, y);
            }
        }
    }
    total
}

fn assert_close(got: &[f32], want: &[f64], rel: f64, abs: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let g = *g as f64;
        assert!(
            (g - w).abs() <= abs + rel * w.abs(),
            "{what}[{i}]: analytic {g} vs finite difference {w}"
        );
    }
}

/// Central difference of `f` w.r.t. each element of `x`.
fn central_differences(x: &[f32], h: f64, f: impl Fn(&[f32]) -> f64) -> Vec<f64> {
    (0..x.len())
        .map(|i| {
            let mut plus = x.to_vec();
            let mut minus = x.to_vec();
            plus[i] = (x[i] as f64 + h) as f32;
            minus[i] = (x[i] as f64 - h) as f32;
            // The perturbation actually applied in f32.
            let step = plus[i] as f64 - minus[i] as f64;
            (f(&plus) - f(&minus)) / step
        })
        .collect()
}

#[test]
fn grid_sample_gradients_match_finite_differences() {
    let device = dev().autodiff();
    let (n, c, h, w, k) = (2, 2, 4, 5, 6);
    let mut rng = Rng(11);
    let input = rng.vec(n * c * h * w, -1.0, 1.0);
    // Pixel coordinates with fractional parts in [0.2, 0.8] (away from the bilinear kinks), from
    // −1.x (one corner column outside) to W − 0.x (one outside on the other side).
    let mut grid = Vec::new();
    for _ in 0..n * k {
        for size in [w, h] {
            let whole = (rng.next_f64() * (size + 1) as f64).floor() - 1.0;
            let pix = whole + 0.2 + 0.6 * rng.next_f64();
            grid.push(((pix + 0.5) * 2.0 / size as f64 - 1.0) as f32);
        }
    }
    let coef = rng.vec(n * c * k, -1.0, 1.0);
    let options = GridSampleOptions::new(InterpolateMode::Bilinear)
        .with_padding_mode(GridSamplePaddingMode::Zeros)
        .with_align_corners(false);

    let x = tensor(&input, [n, c, h, w], &device).require_grad();
    let g = tensor(&grid, [n, k, 1, 2], &device).require_grad();
    let out = x.clone().grid_sample_2d(g.clone(), options);
    let loss = (out * tensor(&coef, [n, c, k, 1], &device)).sum();
    let value_f64: f64 = to_vec(loss.clone())[0] as f64;
    let want_value = grid_sample_reference(&input, [n, c, h, w], &grid, k, &coef);
    assert!((value_f64 - want_value).abs() < 1e-5);
    let grads = loss.backward();
    let dx = to_vec(x.grad(&grads).expect("gradient w.r.t. the input"));
    let dg = to_vec(g.grad(&grads).expect("gradient w.r.t. the grid"));

    let fd_x = central_differences(&input, 1e-3, |v| {
        grid_sample_reference(v, [n, c, h, w], &grid, k, &coef)
    });
    let fd_g = central_differences(&grid, 1e-4, |v| {
        grid_sample_reference(&input, [n, c, h, w], v, k, &coef)
    });
    assert_close(&dx, &fd_x, 1e-2, 1e-4, "d/d input");
    assert_close(&dg, &fd_g, 1e-2, 1e-3, "d/d grid");
    // The location gradient must be informative, not zero.
    assert!(dg.iter().filter(|v| v.abs() > 1e-2).count() >= grid.len() / 2);
}

#[test]
fn ms_deform_attn_core_gradients_match_finite_differences() {
    let device = dev().autodiff();
    let shapes = [(3, 4), (2, 3)];
    let n = Dims {
        b: 1,
        q: 3,
        m: 2,
        d: 2,
        p: 2,
    };
    let (value, _, weights) = core_inputs(n, &shapes, 5);
    // Locations at fractional pixel parts in [0.2, 0.8] on every level they are used for.
    let mut rng = Rng(9);
    let mut loc = Vec::new();
    for _ in 0..n.b * n.q * n.m {
        for &(h, w) in &shapes {
            for _ in 0..n.p {
                for size in [w, h] {
                    let pix = (rng.next_f64() * size as f64).floor() + 0.2 + 0.6 * rng.next_f64();
                    loc.push(((pix + 0.5) / size as f64) as f32);
                }
            }
        }
    }
    let coef = Rng(3).vec(n.b * n.q * n.m * n.d, -1.0, 1.0);
    let reference = |v: &[f32], lo: &[f32], wt: &[f32]| -> f64 {
        core_reference(v, &shapes, lo, wt, n)
            .iter()
            .zip(&coef)
            .map(|(o, c)| o * *c as f64)
            .sum()
    };
    let l = shapes.len();
    let s: usize = shapes.iter().map(|&(h, w)| h * w).sum();
    let v = tensor(&value, [n.b, s, n.m, n.d], &device).require_grad();
    let lo = tensor(&loc, [n.b, n.q, n.m, l, n.p, 2], &device).require_grad();
    let wt = tensor(&weights, [n.b, n.q, n.m, l, n.p], &device).require_grad();
    let out = ms_deform_attn_core(v.clone(), &shapes, lo.clone(), wt.clone());
    let loss = (out * tensor(&coef, [n.b, n.q, n.m * n.d], &device)).sum();
    let grads = loss.backward();
    let dv = to_vec(v.grad(&grads).unwrap());
    let dl = to_vec(lo.grad(&grads).unwrap());
    let dw = to_vec(wt.grad(&grads).unwrap());
    let fd_v = central_differences(&value, 1e-3, |x| reference(x, &loc, &weights));
    let fd_l = central_differences(&loc, 1e-4, |x| reference(&value, x, &weights));
    let fd_w = central_differences(&weights, 1e-3, |x| reference(&value, &loc, x));
    assert_close(&dv, &fd_v, 1e-2, 1e-4, "d/d value");
    assert_close(&dl, &fd_l, 1e-2, 1e-3, "d/d locations");
    assert_close(&dw, &fd_w, 1e-2, 1e-4, "d/d weights");
}

#[test]
fn ms_deform_attn_with_zero_offsets_is_the_mean_of_projected_values_at_the_references() {
    let device = dev();
    device.seed(3);
    let (c, l, m, p) = (8, 2, 2, 3);
    let shapes = [(3, 4), (2, 5)];
    let s: usize = shapes.iter().map(|&(h, w)| h * w).sum();
    let (b, q) = (2, 4);
    let mut attn = MsDeformAttnConfig::new()
        .with_d_model(c)
        .with_n_levels(l)
        .with_n_heads(m)
        .with_n_points(p)
        .init(&device);
    // Offset weights and attention weights start at zero; zero the directional bias too, and give
    // the projections non-zero biases so they are tested.
    attn.sampling_offsets.bias = Some(Param::from_tensor(Tensor::zeros([m * l * p * 2], &device)));
    let mut rng = Rng(21);
    let bv = rng.vec(c, -0.5, 0.5);
    let bo = rng.vec(c, -0.5, 0.5);
    attn.value_proj.bias = Some(Param::from_tensor(tensor(&bv, [c], &device)));
    attn.output_proj.bias = Some(Param::from_tensor(tensor(&bo, [c], &device)));
    let query = rng.vec(b * q * c, -1.0, 1.0);
    let input = rng.vec(b * s * c, -1.0, 1.0);
    let refs = rng.vec(b * q * l * 2, 0.05, 0.95);
    let got = to_vec(attn.forward(
        tensor(&query, [b, q, c], &device),
        tensor(&refs, [b, q, l, 2], &device),
        tensor(&input, [b, s, c], &device),
        &shapes,
    ));

    let wv = to_vec(attn.value_proj.weight.val()); // [c_in, c_out], y = x·W + b
    let wo = to_vec(attn.output_proj.weight.val());
    let mut value = vec![0.0f64; b * s * c];
    for t in 0..b * s {
        for j in 0..c {
            value[t * c + j] = bv[j] as f64
                + (0..c)
                    .map(|i| input[t * c + i] as f64 * wv[i * c + j] as f64)
                    .sum::<f64>();
        }
    }
    for bi in 0..b {
        for qi in 0..q {
            let mut mean = vec![0.0f64; c];
            let mut start = 0;
            for (lvl, &(h, w)) in shapes.iter().enumerate() {
                let r = ((bi * q + qi) * l + lvl) * 2;
                let (x, y) = (refs[r] as f64, refs[r + 1] as f64);
                for (j, mj) in mean.iter_mut().enumerate() {
                    let at =
                        |row: usize, col: usize| value[(bi * s + start + row * w + col) * c + j];
                    *mj += bilinear(at, h, w, x * w as f64 - 0.5, y * h as f64 - 0.5) / l as f64;
                }
                start += h * w;
            }
            for j in 0..c {
                let want =
                    bo[j] as f64 + (0..c).map(|i| mean[i] * wo[i * c + j] as f64).sum::<f64>();
                let g = got[(bi * q + qi) * c + j] as f64;
                assert!((g - want).abs() < 1e-5, "({bi}, {qi}, {j}): {g} vs {want}");
            }
        }
    }
}

#[test]
fn ms_deform_attn_initialisation_is_the_reference_one() {
    let device = dev();
    let attn = MsDeformAttnConfig::new()
        .with_d_model(16)
        .with_n_levels(1)
        .with_n_heads(4)
        .with_n_points(2)
        .init(&device);
    // Heads at 0°, 90°, 180°, 270°: unit steps right, down (+y), left, up; point p at p + 1.
    let want = [
        1.0, 0.0, 2.0, 0.0, 0.0, 1.0, 0.0, 2.0, -1.0, 0.0, -2.0, 0.0, 0.0, -1.0, 0.0, -2.0,
    ];
    let bias = to_vec(attn.sampling_offsets.bias.as_ref().unwrap().val());
    for (g, w) in bias.iter().zip(&want) {
        assert!((g - w).abs() < 1e-6, "{bias:?}");
    }
    assert_eq!(directional_grid_bias(4, 1, 2), bias);
    // Eight heads: the diagonals are scaled to the square (max-norm 1).
    let diag = directional_grid_bias(8, 1, 1);
    assert!((diag[2] - 1.0).abs() < 1e-6 && (diag[3] - 1.0).abs() < 1e-6);
    for zero in [
        attn.sampling_offsets.weight.val(),
        attn.attention_weights.weight.val(),
    ] {
        assert!(to_vec(zero).iter().all(|&v| v == 0.0));
    }
    for bias in [
        &attn.attention_weights.bias,
        &attn.value_proj.bias,
        &attn.output_proj.bias,
    ] {
        assert!(to_vec(bias.as_ref().unwrap().val())
            .iter()
            .all(|&v| v == 0.0));
    }
    // Xavier-uniform bound √(6 / (16 + 16)).
    let bound = (6.0f32 / 32.0).sqrt();
    let wv = to_vec(attn.value_proj.weight.val());
    assert!(wv.iter().all(|v| v.abs() <= bound));
    assert!(wv.iter().any(|v| v.abs() > bound / 2.0));
}

#[test]
fn sine_encoding_and_reference_points_follow_the_reference_formulas() {
    let (h, w, f) = (3, 5, 8);
    let pe = sine_position_encoding(h, w, f);
    assert_eq!(pe.len(), h * w * 2 * f);
    let two_pi = 2.0 * std::f64::consts::PI;
    for (r, c) in [(0, 0), (1, 3), (2, 4)] {
        let y = (r + 1) as f64 / (h as f64 + 1e-6) * two_pi;
        let x = (c + 1) as f64 / (w as f64 + 1e-6) * two_pi;
        let row = &pe[(r * w + c) * 2 * f..][..2 * f];
        let t1 = 10000f64.powf(2.0 / f as f64);
        let want = [
            (0, y.sin()),
            (1, y.cos()),
            (2, (y / t1).sin()),
            (3, (y / t1).cos()),
            (f, x.sin()),
            (f + 1, x.cos()),
            (f + 2, (x / t1).sin()),
            (f + 7, (x / t1.powi(3)).cos()),
        ];
        for (ch, v) in want {
            assert!((row[ch] as f64 - v).abs() < 1e-6, "({r}, {c}) channel {ch}");
        }
    }
    let shapes = [(2, 3), (1, 2)];
    let refs = reference_points(&shapes, &dev());
    assert_eq!(refs.dims(), [1, 8, 2, 2]);
    let refs = to_vec(refs);
    // Token 4 = level 0, row 1, col 1: ((1 + ½)/3, (1 + ½)/2) for both levels.
    assert!((refs[4 * 4] - 0.5).abs() < 1e-7 && (refs[4 * 4 + 1] - 0.75).abs() < 1e-7);
    assert_eq!(refs[4 * 4..4 * 4 + 2], refs[4 * 4 + 2..4 * 4 + 4]);
    // Token 7 = level 1, col 1: (0.75, 0.5).
    assert!((refs[7 * 4] - 0.75).abs() < 1e-7 && (refs[7 * 4 + 1] - 0.5).abs() < 1e-7);
}

fn nano_swin_channels() -> Vec<usize> {
    vec![32, 64, 128, 256]
}

#[test]
fn nano_output_shapes_on_224x480() {
    let device = dev();
    device.seed(1);
    let decoder = PixelDecoderConfig::nano(nano_swin_channels()).init(&device);
    let features: Vec<Tensor<4>> = [(32, 56, 120), (64, 28, 60), (128, 14, 30), (256, 7, 15)]
        .iter()
        .map(|&(c, h, w)| Tensor::random([1, c, h, w], Distribution::Normal(0.0, 1.0), &device))
        .collect();
    let out = decoder.forward(features);
    assert_eq!(out.mask_features.dims(), [1, 64, 56, 120]);
    let dims: Vec<[usize; 4]> = out.multi_scale_features.iter().map(|t| t.dims()).collect();
    assert_eq!(
        dims,
        vec![
            [1, 64, 28, 60],
            [1, 64, 14, 30],
            [1, 64, 7, 15],
            [1, 64, 4, 8]
        ]
    );
    assert!(to_vec(out.mask_features).iter().all(|v| v.is_finite()));
    for t in out.multi_scale_features {
        assert!(to_vec(t).iter().all(|v| v.is_finite()));
    }
}

fn small_features(
    n: usize,
    channels: &[usize],
    h2: usize,
    w2: usize,
    device: &Device,
) -> Vec<Tensor<4>> {
    channels
        .iter()
        .enumerate()
        .map(|(i, &c)| {
            let (h, w) = (h2.div_ceil(1 << i), w2.div_ceil(1 << i));
            Tensor::random([n, c, h, w], Distribution::Normal(0.0, 1.0), device)
        })
        .collect()
}

#[test]
fn images_of_a_batch_are_decoded_independently() {
    let device = dev();
    device.seed(2);
    let channels = vec![8, 16, 32, 64];
    let decoder = PixelDecoderConfig::nano(channels.clone())
        .with_d_model(16)
        .with_heads(2)
        .with_group_norm_groups(4)
        .with_dim_feedforward(32)
        .with_mask_dim(8)
        .init(&device);
    let batch = small_features(2, &channels, 12, 20, &device);
    let first: Vec<Tensor<4>> = batch.iter().map(|t| t.clone().narrow(0, 0, 1)).collect();
    let both = decoder.forward(batch);
    let one = decoder.forward(first);
    let a = to_vec(both.mask_features.narrow(0, 0, 1));
    let b = to_vec(one.mask_features);
    assert_eq!(a.len(), 8 * 12 * 20);
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() < 1e-5);
    }
    let a = to_vec(both.multi_scale_features[3].clone().narrow(0, 0, 1));
    let b = to_vec(one.multi_scale_features[3].clone());
    for (x, y) in a.iter().zip(&b) {
        assert!((x - y).abs() < 1e-5);
    }
}

/// Closed-form parameter count of the pixel decoder with width d, L encoder levels, heads M,
/// points P, FFN width F, backbone channels C_0 (res2), C_1 … C_k:
/// - input projection of backbone level i ≥ 1: 1×1 conv `C_i·d + d` + GroupNorm `2d`;
/// - extra levels: the first 3×3 stride-2 conv from C_k, `9·C_k·d + d`, later ones `9d² + d`,
///   each + GroupNorm `2d`;
/// - level embedding `L·d`;
/// - per encoder layer: sampling offsets `d·2MLP + 2MLP`, attention weights `d·MLP + MLP`, value
///   and output projections `2(d² + d)`, two LayerNorms `4d`, FFN `d·F + F + F·d + d`;
/// - res2 lateral `C_0·d` (no bias) + `2d`; output conv `9d²` (no bias) + `2d`; mask features
///   `d·mask_dim + mask_dim`.
fn closed_form(cfg: &PixelDecoderConfig) -> usize {
    let d = cfg.d_model;
    let l = cfg.total_levels;
    let mlp = cfg.heads * l * cfg.points;
    let f = cfg.dim_feedforward;
    let ch = &cfg.in_channels;
    let mut total: usize = ch[1..].iter().map(|c| c * d + d + 2 * d).sum();
    let extra = l - (ch.len() - 1);
    for j in 0..extra {
        let c_in = if j == 0 { ch[ch.len() - 1] } else { d };
        total += 9 * c_in * d + d + 2 * d;
    }
    total += l * d;
    total += cfg.encoder_layers
        * (d * 2 * mlp + 2 * mlp + d * mlp + mlp + 2 * (d * d + d) + 4 * d + 2 * d * f + f + d);
    total += ch[0] * d + 2 * d + 9 * d * d + 2 * d + d * cfg.mask_dim + cfg.mask_dim;
    total
}

#[test]
fn parameter_count_equals_the_closed_form() {
    let cfg = PixelDecoderConfig::new(vec![8, 16, 24, 32])
        .with_d_model(16)
        .with_encoder_layers(2)
        .with_heads(2)
        .with_points(3)
        .with_dim_feedforward(24)
        .with_mask_dim(12)
        .with_group_norm_groups(4)
        .with_total_levels(5);
    let decoder = cfg.init(&dev());
    assert_eq!(decoder.param_count(), closed_form(&cfg));
    let breakdown = decoder.param_breakdown();
    assert_eq!(breakdown.len(), 5 + 1 + 2 + 3);
    assert_eq!(
        breakdown.iter().map(|(_, n)| n).sum::<usize>(),
        decoder.param_count()
    );
    // The MaskDINO Swin-L decoder on Swin-L's stages (192·2^i channels).
    let swin_l = PixelDecoderConfig::swin_l(vec![192, 384, 768, 1536]);
    let big = swin_l.init(&dev());
    assert_eq!(big.param_count(), closed_form(&swin_l));
}

/// Shapes of the parameters whose gradient is zero (or missing, or not finite) for a random
/// linear functional of every decoder output.
fn zero_gradient_params(
    decoder: &PixelDecoder,
    features: Vec<Tensor<4>>,
) -> (usize, Vec<Vec<usize>>) {
    let device = features[0].device();
    let out = decoder.forward(features);
    let mut loss = (out.mask_features.clone()
        * Tensor::random(
            out.mask_features.dims(),
            Distribution::Normal(0.0, 1.0),
            &device,
        ))
    .sum();
    for t in out.multi_scale_features {
        let coef = Tensor::random(t.dims(), Distribution::Normal(0.0, 1.0), &device);
        loss = loss + (t * coef).sum();
    }
    let grads = loss.backward();
    struct Check<'a> {
        grads: &'a Gradients,
        count: usize,
        zero: Vec<Vec<usize>>,
    }
    impl ModuleVisitor for Check<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let t = param.val();
            self.count += 1;
            let max = t
                .grad(self.grads)
                .map(|g| to_vec(g.abs().max())[0])
                .unwrap_or(0.0);
            if max <= 0.0 || !max.is_finite() {
                self.zero.push(t.dims().to_vec());
            }
        }
    }
    let mut check = Check {
        grads: &grads,
        count: 0,
        zero: Vec::new(),
    };
    decoder.visit(&mut check);
    (check.count, check.zero)
}

#[test]
fn gradients_reach_every_parameter() {
    let device = dev().autodiff();
    device.seed(4);
    let channels = vec![8, 16, 32, 64];
    let (d, levels) = (16, 4);
    let mut decoder = PixelDecoderConfig::nano(channels.clone())
        .with_d_model(d)
        .with_heads(2)
        .with_points(2)
        .with_group_norm_groups(4)
        .with_dim_feedforward(32)
        .with_mask_dim(8)
        .init(&device);
    // At the reference initialisation the queries only reach the output through the zero
    // offset and attention weight matrices, so the positional (level) embedding has no gradient
    // yet — and everything else has one.
    let (count, zero) =
        zero_gradient_params(&decoder, small_features(1, &channels, 12, 20, &device));
    assert!(count > 40, "{count} parameters visited");
    assert_eq!(zero, vec![vec![levels, d]]);
    // Once those matrices are non-zero (as after a training step) every parameter has one.
    for layer in &mut decoder.encoder.layers {
        for lin in [
            &mut layer.self_attn.sampling_offsets,
            &mut layer.self_attn.attention_weights,
        ] {
            let dims = lin.weight.val().dims();
            lin.weight = Param::from_tensor(Tensor::random(
                dims,
                Distribution::Normal(0.0, 0.1),
                &device,
            ));
        }
    }
    let (_, zero) = zero_gradient_params(&decoder, small_features(1, &channels, 12, 20, &device));
    assert!(zero.is_empty(), "zero gradients: {zero:?}");
}

#[test]
fn invalid_configurations_are_errors() {
    let ok = PixelDecoderConfig::nano(nano_swin_channels());
    assert_eq!(ok.validate(), Ok(()));
    assert_eq!(
        PixelDecoderConfig::swin_l(vec![192, 384, 768, 1536]).validate(),
        Ok(())
    );
    let bad = [
        PixelDecoderConfig {
            in_channels: vec![32],
            ..ok.clone()
        },
        PixelDecoderConfig {
            in_channels: vec![32, 0, 128],
            ..ok.clone()
        },
        ok.clone().with_d_model(0),
        ok.clone().with_heads(0),
        ok.clone().with_heads(3),
        ok.clone()
            .with_d_model(66)
            .with_heads(2)
            .with_group_norm_groups(2),
        ok.clone().with_group_norm_groups(7),
        ok.clone().with_points(0),
        ok.clone().with_dim_feedforward(0),
        ok.clone().with_mask_dim(0),
        ok.clone().with_total_levels(2),
        ok.clone().with_common_stride(8),
        ok.clone().with_norm_eps(0.0),
    ];
    for cfg in bad {
        assert!(
            matches!(cfg.validate(), Err(PixelDecoderConfigError::Invalid(_))),
            "{cfg:?} validated"
        );
        assert!(cfg.try_init(&dev()).is_err());
    }
    // Levels beyond res5 are allowed (extra stride-2 levels), as are zero encoder layers.
    assert_eq!(ok.clone().with_total_levels(6).validate(), Ok(()));
    assert_eq!(ok.clone().with_encoder_layers(0).validate(), Ok(()));

    let attn = MsDeformAttnConfig::new();
    assert_eq!(attn.validate(), Ok(()));
    for cfg in [
        attn.clone().with_n_heads(3),
        attn.clone().with_d_model(0),
        attn.clone().with_n_levels(0),
        attn.clone().with_n_points(0),
    ] {
        assert!(matches!(
            cfg.try_init(&dev()),
            Err(MsDeformAttnConfigError::Invalid(_))
        ));
    }
}
