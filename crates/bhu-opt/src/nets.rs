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
}
