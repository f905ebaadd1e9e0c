//! The optimizer's networks (burn): the Q-network θ_Q over the joint (subset, κ) actions, the
//! conditional DDIM denoiser θ_d that predicts ŵ₀(w_τ, τ, c), and the precoder critic of the
//! label-free variant.
//!
//! All are MLPs with ReLU between layers, initialised from a seeded ChaCha stream (uniform
//! ±1/√fan_in, PyTorch's `nn.Linear` rule), so the same seed gives the same weights whatever
//! else runs in the process.

use burn::module::{Module, Param};
use burn::nn::Linear;
use burn::tensor::activation::relu;
use burn::tensor::{Device, Tensor, TensorData};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A multi-layer perceptron.
#[derive(Module, Debug)]
pub struct Mlp {
    /// The layers; ReLU after every one but the last.
    pub layers: Vec<Linear>,
}

impl Mlp {
    /// An MLP `sizes[0] → sizes[1] → … → sizes[last]` seeded from `rng`.
    pub fn new(sizes: &[usize], rng: &mut impl Rng, device: &Device) -> Mlp {
        let layers = sizes
            .windows(2)
            .map(|w| {
                let (din, dout) = (w[0], w[1]);
                let k = 1.0 / (din as f32).sqrt();
                let weight: Vec<f32> = (0..din * dout).map(|_| rng.gen_range(-k..k)).collect();
                let bias: Vec<f32> = (0..dout).map(|_| rng.gen_range(-k..k)).collect();
                Linear {
                    weight: Param::from_data(TensorData::new(weight, [din, dout]), device),
                    bias: Some(Param::from_data(TensorData::new(bias, [dout]), device)),
                }
            })
            .collect();
        Mlp { layers }
    }

    /// # Shapes
    /// `[batch, sizes[0]]` → `[batch, sizes[last]]`
    pub fn forward(&self, mut x: Tensor<2>) -> Tensor<2> {
        let n = self.layers.len();
        for (i, layer) in self.layers.iter().enumerate() {
            x = layer.forward(x);
            if i + 1 < n {
                x = relu(x);
            }
        }
        x
    }
}

/// A host copy of one [`Linear`]: plain `f32` weights, for decisions (burn's per-op overhead
/// dominates on a decision's small batches).
#[derive(Clone, Debug, PartialEq)]
pub struct HostLinear {
    /// Input width.
    pub din: usize,
    /// Output width.
    pub dout: usize,
    /// Row-major `[din, dout]` (burn's layout).
    pub weight: Vec<f32>,
    /// `[dout]` (zeros for a layer without bias).
    pub bias: Vec<f32>,
}

impl HostLinear {
    /// Copies a burn layer's weights.
    pub fn from_linear(layer: &Linear) -> Self {
        let w = layer.weight.val();
        let [din, dout] = w.dims();
        let weight = w.into_data().try_into_vec::<f32>().unwrap_or_default();
        let bias = match &layer.bias {
            Some(b) => b
                .val()
                .into_data()
                .try_into_vec::<f32>()
                .unwrap_or_default(),
            None => vec![0.0; dout],
        };
        HostLinear {
            din,
            dout,
            weight,
            bias,
        }
    }
}

/// `dst[m × n] += lhs[m × k] · rhs[k × n]`, all row-major with the given row strides;
/// single-threaded, so the result does not depend on the thread count.
#[allow(clippy::too_many_arguments)]
pub fn matmul_acc(
    [m, n, k]: [usize; 3],
    dst: &mut [f32],
    dst_rs: usize,
    lhs: &[f32],
    lhs_rs: usize,
    rhs: &[f32],
    rhs_rs: usize,
) {
    if m == 0 || n == 0 || k == 0 {
        return;
    }
    assert!(dst.len() >= (m - 1) * dst_rs + n, "dst too short");
    assert!(lhs.len() >= (m - 1) * lhs_rs + k, "lhs too short");
    assert!(rhs.len() >= (k - 1) * rhs_rs + n, "rhs too short");
    // SAFETY: the asserts keep every (row, col) the strides address inside the slices.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            dst_rs as isize,
            true,
            lhs.as_ptr(),
            1,
            lhs_rs as isize,
            rhs.as_ptr(),
            1,
            rhs_rs as isize,
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// `out[rows × l.dout] = x[rows × l.din]·W + b` (rows of `x` `x_rs` apart), then ReLU if `relu`.
fn host_layer(l: &HostLinear, x: &[f32], x_rs: usize, rows: usize, relu: bool) -> Vec<f32> {
    let mut out: Vec<f32> = Vec::with_capacity(rows * l.dout);
    for _ in 0..rows {
        out.extend_from_slice(&l.bias);
    }
    matmul_acc(
        [rows, l.dout, l.din],
        &mut out,
        l.dout,
        x,
        x_rs,
        &l.weight,
        l.dout,
    );
    if relu {
        out.iter_mut().for_each(|v| *v = v.max(0.0));
    }
    out
}

/// A host copy of an [`Mlp`] (same layers, ReLU after every one but the last).
#[derive(Clone, Debug, PartialEq)]
pub struct HostMlp {
    /// The layers.
    pub layers: Vec<HostLinear>,
}

impl HostMlp {
    /// Copies a burn MLP's weights.
    pub fn from_mlp(mlp: &Mlp) -> Self {
        HostMlp {
            layers: mlp.layers.iter().map(HostLinear::from_linear).collect(),
        }
    }

    /// [`Mlp::forward`] on host rows: `x` `[rows, sizes[0]]` → `[rows, sizes[last]]`.
    pub fn forward(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let n = self.layers.len();
        let mut h = host_layer(&self.layers[0], x, self.layers[0].din, rows, n > 1);
        for (i, l) in self.layers.iter().enumerate().skip(1) {
            h = host_layer(l, &h, l.din, rows, i + 1 < n);
        }
        h
    }
}

/// A host copy of a [`Denoiser`] for DDIM decisions.
#[derive(Clone, Debug, PartialEq)]
pub struct HostDenoiser {
    /// The MLP over [w_τ, emb(τ), c].
    pub mlp: HostMlp,
    /// Precoder vector size.
    pub dim: usize,
    /// τ embedding width.
    pub time_embedding: usize,
}

impl HostDenoiser {
    /// Copies a burn denoiser's weights (`dim`, `time_embedding`: its input split).
    pub fn from_denoiser(d: &Denoiser, dim: usize, time_embedding: usize) -> Self {
        HostDenoiser {
            mlp: HostMlp::from_mlp(&d.mlp),
            dim,
            time_embedding,
        }
    }

    /// [`Denoiser::condition_term`] of one condition row: c·W_c + b, `[hidden₀]`.
    pub fn condition_term(&self, cond: &[f32]) -> Vec<f32> {
        let first = &self.mlp.layers[0];
        let c = cond.len();
        let mut out = first.bias.clone();
        let wc = &first.weight[(first.din - c) * first.dout..];
        matmul_acc(
            [1, first.dout, c],
            &mut out,
            first.dout,
            cond,
            c,
            wc,
            first.dout,
        );
        out
    }

    /// The first layer's bias row of one DDIM step: c·W_c + b (`cterm`) + emb(τ)·W_emb, shared
    /// by every row of the batch (one τ per step).
    pub fn step_term(&self, cterm: &[f32], emb: &[f32]) -> Vec<f32> {
        let first = &self.mlp.layers[0];
        let mut out = cterm.to_vec();
        let we = &first.weight[self.dim * first.dout..];
        matmul_acc(
            [1, first.dout, self.time_embedding],
            &mut out,
            first.dout,
            emb,
            self.time_embedding,
            we,
            first.dout,
        );
        out
    }

    /// [`Denoiser::forward_conditioned`] of `rows` rows w_τ `[rows, dim]` sharing one
    /// [`HostDenoiser::step_term`] → ŵ₀ `[rows, dim]`.
    pub fn forward_stepped(&self, w_tau: &[f32], rows: usize, step_term: &[f32]) -> Vec<f32> {
        let layers = &self.mlp.layers;
        let first = &layers[0];
        let mut h: Vec<f32> = Vec::with_capacity(rows * first.dout);
        for _ in 0..rows {
            h.extend_from_slice(step_term);
        }
        matmul_acc(
            [rows, first.dout, self.dim],
            &mut h,
            first.dout,
            w_tau,
            self.dim,
            &first.weight,
            first.dout,
        );
        let n = layers.len();
        if n > 1 {
            h.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        for (i, l) in layers.iter().enumerate().skip(1) {
            h = host_layer(l, &h, l.din, rows, i + 1 < n);
        }
        h
    }
}

/// Sizes of the networks (`[agent.nets]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NetsConfig {
    /// Hidden widths of the Q-network. Default [256, 256].
    pub q_hidden: Vec<usize>,
    /// Hidden widths of the denoiser. Default [256, 256, 256].
    pub denoiser_hidden: Vec<usize>,
    /// Width of the sinusoidal τ embedding. Default 16.
    pub time_embedding: usize,
    /// Hidden widths of the critic (label-free variant). Default [256, 256].
    pub critic_hidden: Vec<usize>,
}

impl Default for NetsConfig {
    fn default() -> Self {
        Self {
            q_hidden: vec![256, 256],
            denoiser_hidden: vec![256, 256, 256],
            time_embedding: 16,
            critic_hidden: vec![256, 256],
        }
    }
}

impl NetsConfig {
    /// Non-empty hidden lists of positive widths and an even embedding.
    pub fn validate(&self) -> Result<(), crate::OptError> {
        for (name, h) in [
            ("q_hidden", &self.q_hidden),
            ("denoiser_hidden", &self.denoiser_hidden),
            ("critic_hidden", &self.critic_hidden),
        ] {
            if h.is_empty() || h.iter().any(|&w| w == 0 || w > 16384) {
                return Err(crate::OptError::Invalid(format!(
                    "agent.nets.{name} must list widths in 1..=16384, got {h:?}"
                )));
            }
        }
        if self.time_embedding == 0 || self.time_embedding % 2 == 1 || self.time_embedding > 1024 {
            return Err(crate::OptError::Invalid(format!(
                "agent.nets.time_embedding must be even and in 2..=1024, got {}",
                self.time_embedding
            )));
        }
        Ok(())
    }
}

fn sizes(input: usize, hidden: &[usize], output: usize) -> Vec<usize> {
    std::iter::once(input)
        .chain(hidden.iter().copied())
        .chain(std::iter::once(output))
        .collect()
}

/// The Q-network θ_Q: state → one value per joint action.
#[derive(Module, Debug)]
pub struct QNet {
    /// The MLP.
    pub mlp: Mlp,
}

impl QNet {
    /// A seeded Q-network.
    pub fn new(
        state_dim: usize,
        actions: usize,
        cfg: &NetsConfig,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        QNet {
            mlp: Mlp::new(&sizes(state_dim, &cfg.q_hidden, actions), rng, device),
        }
    }

    /// # Shapes
    /// `[batch, state]` → `[batch, actions]`
    pub fn forward(&self, state: Tensor<2>) -> Tensor<2> {
        self.mlp.forward(state)
    }
}

/// The conditional denoiser θ_d: ŵ₀ = f(w_τ, emb(τ), c).
#[derive(Module, Debug)]
pub struct Denoiser {
    /// The MLP over [w_τ, emb(τ), c].
    pub mlp: Mlp,
}

/// Sinusoidal embedding of τ/T: [sin(τ/T·ω_i), cos(τ/T·ω_i)], ω_i = 1000^(i/(n/2))·π/2 … (n/2 frequencies).
pub fn time_embedding(tau: &[usize], steps: usize, width: usize) -> Vec<f32> {
    let half = width / 2;
    let mut out = Vec::with_capacity(tau.len() * width);
    for &t in tau {
        let x = t as f64 / steps as f64;
        for i in 0..half {
            let w = std::f64::consts::FRAC_PI_2 * 1000f64.powf(i as f64 / half as f64);
            out.push((x * w).sin() as f32);
        }
        for i in 0..half {
            let w = std::f64::consts::FRAC_PI_2 * 1000f64.powf(i as f64 / half as f64);
            out.push((x * w).cos() as f32);
        }
    }
    out
}

impl Denoiser {
    /// A seeded denoiser for precoder vectors of `dim` and conditions of `cond`.
    pub fn new(
        dim: usize,
        cond: usize,
        cfg: &NetsConfig,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        Denoiser {
            mlp: Mlp::new(
                &sizes(dim + cfg.time_embedding + cond, &cfg.denoiser_hidden, dim),
                rng,
                device,
            ),
        }
    }

    /// # Shapes
    /// `w_tau` `[batch, dim]`, `emb` `[batch, time_embedding]`, `cond` `[batch, cond]` → ŵ₀ `[batch, dim]`
    pub fn forward(&self, w_tau: Tensor<2>, emb: Tensor<2>, cond: Tensor<2>) -> Tensor<2> {
        self.mlp.forward(Tensor::cat(vec![w_tau, emb, cond], 1))
    }

    /// The condition's share of the first layer, c·W_c + b: constant along a DDIM chain, so a
    /// chain computes it once instead of at every step (the condition is most of the input).
    ///
    /// # Shapes
    /// `cond` `[batch, cond]` → `[batch, hidden₀]`
    pub fn condition_term(&self, cond: Tensor<2>) -> Tensor<2> {
        let first = &self.mlp.layers[0];
        let weight = first.weight.val();
        let [din, dout] = weight.dims();
        let c = cond.dims()[1];
        let wc = weight.slice([din - c..din, 0..dout]);
        let out = cond.matmul(wc);
        match &first.bias {
            Some(b) => out + b.val().unsqueeze_dim(0),
            None => out,
        }
    }

    /// [`Denoiser::forward`] from a precomputed [`Denoiser::condition_term`] (equal up to float
    /// rounding).
    ///
    /// # Shapes
    /// `w_tau` `[batch, dim]`, `emb` `[batch, time_embedding]`, `cterm` `[batch, hidden₀]` →
    /// ŵ₀ `[batch, dim]`
    pub fn forward_conditioned(
        &self,
        w_tau: Tensor<2>,
        emb: Tensor<2>,
        cterm: Tensor<2>,
    ) -> Tensor<2> {
        let layers = &self.mlp.layers;
        let weight = layers[0].weight.val();
        let dout = weight.dims()[1];
        let x = Tensor::cat(vec![w_tau, emb], 1);
        let k = x.dims()[1];
        let mut h = relu(x.matmul(weight.slice([0..k, 0..dout])) + cterm);
        let n = layers.len();
        for (i, layer) in layers.iter().enumerate().skip(1) {
            h = layer.forward(h);
            if i + 1 < n {
                h = relu(h);
            }
        }
        h
    }
}

/// The precoder critic of the label-free variant: predicts the latency term −L/L_unit of an
/// action's (continuous) precoders from the channel features and the action.
#[derive(Module, Debug)]
pub struct Critic {
    /// The MLP over [c, w].
    pub mlp: Mlp,
}

impl Critic {
    /// A seeded critic.
    pub fn new(
        dim: usize,
        cond: usize,
        cfg: &NetsConfig,
        rng: &mut impl Rng,
        device: &Device,
    ) -> Self {
        Critic {
            mlp: Mlp::new(&sizes(dim + cond, &cfg.critic_hidden, 1), rng, device),
        }
    }

    /// # Shapes
    /// `cond` `[batch, cond]`, `w` `[batch, dim]` → `[batch, 1]`
    pub fn forward(&self, cond: Tensor<2>, w: Tensor<2>) -> Tensor<2> {
        self.mlp.forward(Tensor::cat(vec![cond, w], 1))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn conditioned_forward_equals_the_concatenated_input() {
        let dev = Device::flex();
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(3);
        let cfg = NetsConfig::default();
        let d = Denoiser::new(8, 20, &cfg, &mut rng, &dev);
        let t = |rows: usize, cols: usize, rng: &mut rand_chacha::ChaCha20Rng| {
            let v: Vec<f32> = (0..rows * cols).map(|_| rng.gen_range(-1.0..1.0)).collect();
            Tensor::<2>::from_data(TensorData::new(v, [rows, cols]), &dev)
        };
        let (w, emb, c) = (t(5, 8, &mut rng), t(5, 16, &mut rng), t(5, 20, &mut rng));
        let full: Vec<f32> = d
            .forward(w.clone(), emb.clone(), c.clone())
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        let split: Vec<f32> = d
            .forward_conditioned(w, emb, d.condition_term(c))
            .into_data()
            .try_to_vec::<f32>()
            .unwrap();
        assert_eq!(full.len(), 40);
        for (a, b) in full.iter().zip(&split) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }

    /// |a − b| ≤ 1e-5·max(1, |b|): f32 GEMMs summing in another order.
    fn close(got: &[f32], want: &[f32]) {
        assert_eq!(got.len(), want.len());
        for (a, b) in got.iter().zip(want) {
            assert!((a - b).abs() <= 1e-5 * b.abs().max(1.0), "{a} vs {b}");
        }
    }

    #[test]
    fn host_copies_equal_burns_forward() {
        let dev = Device::flex();
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(11);
        let cfg = NetsConfig::default();
        let (dim, cond, rows) = (32, 408, 7);
        let d = Denoiser::new(dim, cond, &cfg, &mut rng, &dev);
        let q = QNet::new(420, 255, &cfg, &mut rng, &dev);
        let mut v = |n: usize| -> Vec<f32> { (0..n).map(|_| rng.gen_range(-2.0..2.0)).collect() };
        let t = |v: Vec<f32>, r: usize, c: usize| {
            Tensor::<2>::from_data(TensorData::new(v, [r, c]), &dev)
        };
        let flat = |x: Tensor<2>| x.into_data().try_to_vec::<f32>().unwrap();
        // θ_Q.
        let states = v(3 * 420);
        let hq = HostMlp::from_mlp(&q.mlp);
        close(
            &hq.forward(&states, 3),
            &flat(q.forward(t(states.clone(), 3, 420))),
        );
        // θ_d: rows sharing one τ and one condition, as in a decision.
        let (w, c) = (v(rows * dim), v(cond));
        let emb = time_embedding(&[37], 100, cfg.time_embedding);
        let hd = HostDenoiser::from_denoiser(&d, dim, cfg.time_embedding);
        let got = hd.forward_stepped(&w, rows, &hd.step_term(&hd.condition_term(&c), &emb));
        let rep = |x: &[f32]| -> Vec<f32> { (0..rows).flat_map(|_| x.iter().copied()).collect() };
        let want = flat(d.forward(
            t(w, rows, dim),
            t(rep(&emb), rows, cfg.time_embedding),
            t(rep(&c), rows, cond),
        ));
        close(&got, &want);
    }
}
