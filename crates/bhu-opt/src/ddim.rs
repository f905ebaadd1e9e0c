//! Diffusion schedule and the DDIM sampler of the precoder generator (paper §V.B).
//!
//! - Forward process (eq. `forward process`): q(w_τ | w_{τ−1}) = N(√(1−β_τ)·w_{τ−1}, β_τ I).
//! - Marginal (eq. `noised precoding`): w_τ = √ᾱ_τ·w₀ + √(1−ᾱ_τ)·ε, α_τ = 1 − β_τ, ᾱ_τ = Π_{s≤τ} α_s.
//! - Posterior (eqs. `mu`, `sigma`): q(w_{τ−1} | w_τ, w₀) = N(μ_τ, σ²_τ I) with
//!   μ_τ = √ᾱ_{τ−1}·β_τ/(1−ᾱ_τ)·w₀ + √α_τ·(1−ᾱ_{τ−1})/(1−ᾱ_τ)·w_τ and σ²_τ = (1−ᾱ_{τ−1})/(1−ᾱ_τ)·β_τ.
//! - Predicted noise (eq. `pred noised`): ε̂ = (w_{τ_i} − √ᾱ_{τ_i}·ŵ₀)/√(1−ᾱ_{τ_i}).
//! - DDIM step, η = 0 (eq. `DDIM trajectory`): w_{τ_{i−1}} = √ᾱ_{τ_{i−1}}·ŵ₀ + √(1−ᾱ_{τ_{i−1}})·ε̂,
//!   over the sub-sequence τ_i = ⌊i·T/D⌋, i = 1..D (eq. `time series`), ending at τ₀ = 0, ᾱ₀ = 1.
//!
//! Arrays are indexed by τ = 0..=T with β₀ = 0, α₀ = ᾱ₀ = 1. Checked against the independent
//! NumPy reference `reference/ddim_reference.py` (goldens in `tests/golden/ddim.json`).

use serde::{Deserialize, Serialize};

use crate::OptError;

/// The β schedule.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum BetaSchedule {
    /// β_τ = β_start + (β_end − β_start)·(τ−1)/(T−1) (DDPM's).
    Linear {
        /// β₁. Default 1e-4.
        beta_start: f64,
        /// β_T. Default 0.02.
        beta_end: f64,
    },
    /// ᾱ_τ = f(τ)/f(0), f(τ) = cos²(((τ/T) + s)/(1 + s)·π/2), β clipped at 0.999 (Nichol & Dhariwal).
    Cosine {
        /// Offset s. Default 0.008.
        s: f64,
    },
}

impl Default for BetaSchedule {
    fn default() -> Self {
        BetaSchedule::Linear {
            beta_start: 1e-4,
            beta_end: 0.02,
        }
    }
}

/// A diffusion schedule of T steps with its cumulative products.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    /// T.
    pub steps: usize,
    /// β_τ, τ = 0..=T.
    pub betas: Vec<f64>,
    /// α_τ = 1 − β_τ.
    pub alphas: Vec<f64>,
    /// ᾱ_τ.
    pub alpha_bars: Vec<f64>,
}

impl Schedule {
    /// Builds the schedule (T ≥ 2, 0 < β < 1).
    pub fn new(kind: &BetaSchedule, steps: usize) -> Result<Self, OptError> {
        if !(2..=100_000).contains(&steps) {
            return Err(OptError::Invalid(format!(
                "diffusion steps T must be in 2..=100000, got {steps}"
            )));
        }
        let mut betas = vec![0.0; steps + 1];
        match *kind {
            BetaSchedule::Linear {
                beta_start,
                beta_end,
            } => {
                if !(beta_start > 0.0 && beta_end < 1.0 && beta_start <= beta_end) {
                    return Err(OptError::Invalid(format!(
                        "linear schedule needs 0 < beta_start ≤ beta_end < 1, got {beta_start}, {beta_end}"
                    )));
                }
                for (tau, b) in betas.iter_mut().enumerate().skip(1) {
                    *b = beta_start
                        + (beta_end - beta_start) * (tau - 1) as f64 / (steps - 1) as f64;
                }
            }
            BetaSchedule::Cosine { s } => {
                if !(s.is_finite() && s > 0.0 && s < 1.0) {
                    return Err(OptError::Invalid(format!(
                        "cosine schedule needs 0 < s < 1, got {s}"
                    )));
                }
                let f = |tau: usize| {
                    let x =
                        ((tau as f64 / steps as f64) + s) / (1.0 + s) * std::f64::consts::FRAC_PI_2;
                    x.cos().powi(2)
                };
                let raw: Vec<f64> = (0..=steps).map(|t| f(t) / f(0)).collect();
                for tau in 1..=steps {
                    betas[tau] = (1.0 - raw[tau] / raw[tau - 1]).min(0.999);
                }
            }
        }
        let alphas: Vec<f64> = betas.iter().map(|b| 1.0 - b).collect();
        let mut alpha_bars = vec![1.0; steps + 1];
        for tau in 1..=steps {
            alpha_bars[tau] = alpha_bars[tau - 1] * alphas[tau];
        }
        Ok(Self {
            steps,
            betas,
            alphas,
            alpha_bars,
        })
    }

    fn check_tau(&self, tau: usize) -> Result<(), OptError> {
        if tau == 0 || tau > self.steps {
            return Err(OptError::Invalid(format!(
                "diffusion step τ = {tau} outside 1..={}",
                self.steps
            )));
        }
        Ok(())
    }

    /// w_τ = √ᾱ_τ·w₀ + √(1−ᾱ_τ)·ε (eq. `noised precoding`).
    pub fn noised(&self, w0: &[f64], eps: &[f64], tau: usize) -> Result<Vec<f64>, OptError> {
        self.check_tau(tau)?;
        let (a, b) = (
            self.alpha_bars[tau].sqrt(),
            (1.0 - self.alpha_bars[tau]).sqrt(),
        );
        Ok(w0.iter().zip(eps).map(|(w, e)| a * w + b * e).collect())
    }

    /// (μ_τ, σ²_τ) of q(w_{τ−1} | w_τ, w₀) (eqs. `intermediate reverse transition`, `mu`, `sigma`).
    pub fn posterior(
        &self,
        w_tau: &[f64],
        w0: &[f64],
        tau: usize,
    ) -> Result<(Vec<f64>, f64), OptError> {
        self.check_tau(tau)?;
        let (ab, abp, beta) = (
            self.alpha_bars[tau],
            self.alpha_bars[tau - 1],
            self.betas[tau],
        );
        let c0 = abp.sqrt() * beta / (1.0 - ab);
        let ct = self.alphas[tau].sqrt() * (1.0 - abp) / (1.0 - ab);
        let mu = w0.iter().zip(w_tau).map(|(a, b)| c0 * a + ct * b).collect();
        Ok((mu, (1.0 - abp) / (1.0 - ab) * beta))
    }

    /// ε̂ = (w_τ − √ᾱ_τ·ŵ₀)/√(1−ᾱ_τ) (eq. `pred noised`).
    pub fn predicted_noise(
        &self,
        w_tau: &[f64],
        w0_hat: &[f64],
        tau: usize,
    ) -> Result<Vec<f64>, OptError> {
        self.check_tau(tau)?;
        let ab = self.alpha_bars[tau];
        Ok(w_tau
            .iter()
            .zip(w0_hat)
            .map(|(w, h)| (w - ab.sqrt() * h) / (1.0 - ab).sqrt())
            .collect())
    }

    /// The DDIM sub-sequence τ_i = ⌊i·T/D⌋, i = 1..D, ascending (eq. `time series`).
    pub fn ddim_taus(&self, d: usize) -> Result<Vec<usize>, OptError> {
        if d == 0 || d > self.steps {
            return Err(OptError::Invalid(format!(
                "DDIM steps D must be in 1..={} (T), got {d}",
                self.steps
            )));
        }
        Ok((1..=d).map(|i| i * self.steps / d).collect())
    }

    /// Coefficients (c₀, c_τ) of one η = 0 DDIM step, w_prev = c₀·ŵ₀ + c_τ·w_τ: the eqs.
    /// `DDIM trajectory` and `pred noised` combined, c_τ = √(1−ᾱ_prev)/√(1−ᾱ_τ),
    /// c₀ = √ᾱ_prev − c_τ·√ᾱ_τ. `tau_prev` = 0 gives ᾱ = 1 (w_prev = ŵ₀).
    pub fn ddim_coefficients(&self, tau: usize, tau_prev: usize) -> Result<(f64, f64), OptError> {
        self.check_tau(tau)?;
        if tau_prev >= tau {
            return Err(OptError::Invalid(format!(
                "a DDIM step goes down: τ_prev = {tau_prev} ≥ τ = {tau}"
            )));
        }
        let (ab, abp) = (self.alpha_bars[tau], self.alpha_bars[tau_prev]);
        let ct = (1.0 - abp).sqrt() / (1.0 - ab).sqrt();
        Ok((abp.sqrt() - ct * ab.sqrt(), ct))
    }

    /// One η = 0 DDIM step on host vectors.
    pub fn ddim_step(
        &self,
        w_tau: &[f64],
        w0_hat: &[f64],
        tau: usize,
        tau_prev: usize,
    ) -> Result<Vec<f64>, OptError> {
        let (c0, ct) = self.ddim_coefficients(tau, tau_prev)?;
        Ok(w0_hat
            .iter()
            .zip(w_tau)
            .map(|(h, w)| c0 * h + ct * w)
            .collect())
    }

    /// The whole η = 0 trajectory from w_T over D steps with a denoiser `w0_hat(w_τ, τ)`;
    /// returns the states after each step (the last is w̄₀).
    pub fn ddim_sample(
        &self,
        w_t: &[f64],
        d: usize,
        mut w0_hat: impl FnMut(&[f64], usize) -> Vec<f64>,
    ) -> Result<Vec<Vec<f64>>, OptError> {
        let taus = self.ddim_taus(d)?;
        let mut w = w_t.to_vec();
        let mut out = Vec::with_capacity(d);
        for i in (0..d).rev() {
            let tau = taus[i];
            let prev = if i == 0 { 0 } else { taus[i - 1] };
            let hat = w0_hat(&w, tau);
            w = self.ddim_step(&w, &hat, tau, prev)?;
            out.push(w.clone());
        }
        Ok(out)
    }
}
