//! The paper's parametric LoS + L-path Rician channel (eq. `3D channel model`, `Rician model`), for
//! tests and controlled experiments.
//!
//! H(t, f) = √(K/(K+1)) H_LoS(t, f) + √(1/(K+1)) Σ_ℓ H_ℓ(t, f),
//! H_ℓ(t, f) = ρ_ℓ e^{j2πν_ℓ t} e^{−j2πfτ_ℓ} a_r(θ_ℓ) a_t(φ_ℓ)ᴴ,
//!
//! with a_r, a_t the unit-norm UPA steering vectors a_x ⊗ a_y of eq. `x Impulse Response` /
//! `y Impulse Response` ([`UpaConfig::steering_vector`]), ρ the complex gain, ν the Doppler shift (Hz)
//! and τ the delay (s). For dual-polarised arrays each path carries a 2×2 polarisation matrix M_ℓ
//! (BS polarisation × UAV polarisation) and the port (p, r), (q, t) entry is ρ M[p][q] a_r[r] a_t[t]*;
//! the paper's single-polarisation form is M = [[1]]. f is the subcarrier offset from the carrier.

use crate::array::UpaConfig;
use crate::geometry::Direction;
use crate::{LinkError, C64};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

fn normal<R: Rng>(rng: &mut R) -> f64 {
    StandardNormal.sample(rng)
}

/// One path of the parametric model.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParametricPath {
    /// Complex gain ρ_ℓ.
    pub gain: C64,
    /// Delay τ_ℓ, s.
    pub delay_s: f64,
    /// Doppler shift ν_ℓ, Hz.
    pub doppler_hz: f64,
    /// Angle of arrival at the BS (zenith = elevation angle of the paper's a_x, a_y).
    pub aoa: Direction,
    /// Angle of departure at the UAV.
    pub aod: Direction,
    /// Polarisation coupling M (BS pol × UAV pol); only [0][0] is used for single-pol arrays.
    pub polarization: [[C64; 2]; 2],
}

/// LoS path plus L scattered paths with Rician factor K.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParametricChannel {
    /// Rician K-factor, linear (K = 0: pure NLoS).
    pub k_factor: f64,
    pub los: ParametricPath,
    pub nlos: Vec<ParametricPath>,
}

fn co_polar() -> [[C64; 2]; 2] {
    let (o, z) = (C64::new(1.0, 0.0), C64::new(0.0, 0.0));
    [[o, z], [z, o]]
}

impl ParametricChannel {
    /// Draws a channel around a LoS geometry: `num_paths` NLoS paths with CN(0, 1/L) gains,
    /// exponential delays of mean `delay_spread_s`, angles spread by `angle_spread_rad` (Gaussian)
    /// around the LoS directions, Doppler uniform in ±`max_doppler_hz`, cross-polar coupling with
    /// random phases and power 1/`xpr` relative to co-polar.
    #[allow(clippy::too_many_arguments)]
    pub fn random<R: Rng>(
        rng: &mut R,
        los_aoa: Direction,
        los_aod: Direction,
        k_factor_db: f64,
        num_paths: usize,
        delay_spread_s: f64,
        angle_spread_rad: f64,
        max_doppler_hz: f64,
        xpr: f64,
    ) -> Result<Self, LinkError> {
        for (name, v) in [
            ("k_factor_db", k_factor_db),
            ("delay_spread_s", delay_spread_s),
            ("angle_spread_rad", angle_spread_rad),
            ("max_doppler_hz", max_doppler_hz),
            ("xpr", xpr),
        ] {
            if !v.is_finite() || (name != "k_factor_db" && v < 0.0) {
                return Err(LinkError::InvalidParameter(format!(
                    "{name} must be finite{}, got {v}",
                    if name == "k_factor_db" {
                        ""
                    } else {
                        " and ≥ 0"
                    }
                )));
            }
        }
        if xpr <= 0.0 {
            return Err(LinkError::InvalidParameter("xpr must be > 0".into()));
        }
        let two_pi = 2.0 * std::f64::consts::PI;
        let mut nlos = Vec::with_capacity(num_paths);
        for _ in 0..num_paths {
            let gain = C64::new(normal(rng), normal(rng)) * (0.5 / num_paths as f64).sqrt();
            let u: f64 = rng.gen_range(1e-12..1.0);
            let jitter = |d: Direction, rng: &mut R| {
                Direction::new(
                    (d.zenith_rad + angle_spread_rad * normal(rng))
                        .clamp(0.0, std::f64::consts::PI),
                    d.azimuth_rad + angle_spread_rad * normal(rng),
                )
            };
            let (aoa, aod) = (jitter(los_aoa, rng), jitter(los_aod, rng));
            let mut polarization = [[C64::new(0.0, 0.0); 2]; 2];
            for (p, row) in polarization.iter_mut().enumerate() {
                for (q, v) in row.iter_mut().enumerate() {
                    let amp = if p == q { 1.0 } else { xpr.powf(-0.5) };
                    *v = C64::from_polar(amp, two_pi * rng.gen::<f64>());
                }
            }
            nlos.push(ParametricPath {
                gain,
                delay_s: -delay_spread_s * u.ln(),
                doppler_hz: max_doppler_hz * rng.gen_range(-1.0..=1.0),
                aoa,
                aod,
                polarization,
            });
        }
        let mut pol = co_polar();
        pol[1][1] = C64::new(-1.0, 0.0);
        Ok(Self {
            k_factor: 10f64.powf(k_factor_db / 10.0),
            los: ParametricPath {
                gain: C64::new(1.0, 0.0),
                delay_s: 0.0,
                doppler_hz: 0.0,
                aoa: los_aoa,
                aod: los_aod,
                polarization: pol,
            },
            nlos,
        })
    }

    /// Frequency response, `[K][S][rx·tx]` flattened as ((k·S + s)·rx + r)·tx + t.
    pub fn frequency_response(
        &self,
        bs_array: &UpaConfig,
        uav_array: &UpaConfig,
        subcarrier_offsets_hz: &[f64],
        symbol_times_s: &[f64],
    ) -> Vec<C64> {
        let (rx, tx) = (bs_array.ports(), uav_array.ports());
        let (k_len, s_len) = (subcarrier_offsets_hz.len(), symbol_times_s.len());
        let mut out = vec![C64::new(0.0, 0.0); k_len * s_len * rx * tx];
        let los_w = (self.k_factor / (self.k_factor + 1.0)).sqrt();
        let nlos_w = (1.0 / (self.k_factor + 1.0)).sqrt();
        let paths =
            std::iter::once((los_w, &self.los)).chain(self.nlos.iter().map(|p| (nlos_w, p)));
        let two_pi = 2.0 * std::f64::consts::PI;
        for (weight, p) in paths {
            let a_r = bs_array.steering_vector(p.aoa);
            let a_t = uav_array.steering_vector(p.aod);
            let (nr, nt) = (a_r.len(), a_t.len());
            let spatial: Vec<C64> = (0..rx)
                .flat_map(|r| {
                    let a_t = &a_t;
                    let a_r = &a_r;
                    (0..tx).map(move |t| {
                        let (pr, pt) = (r / nr, t / nt);
                        p.polarization[pr][pt] * a_r[r % nr] * a_t[t % nt].conj()
                    })
                })
                .collect();
            for (k, f) in subcarrier_offsets_hz.iter().enumerate() {
                for (s, ts) in symbol_times_s.iter().enumerate() {
                    let phase =
                        C64::from_polar(weight, two_pi * (p.doppler_hz * ts - f * p.delay_s))
                            * p.gain;
                    let block = &mut out[(k * s_len + s) * rx * tx..(k * s_len + s + 1) * rx * tx];
                    for (o, v) in block.iter_mut().zip(&spatial) {
                        *o += v * phase;
                    }
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn single(n1: usize, n2: usize) -> UpaConfig {
        UpaConfig::isotropic(n1, n2)
    }

    #[test]
    fn pure_los_is_rank_one_unit_frobenius() {
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(3);
        let mut ch = ParametricChannel::random(
            &mut rng,
            Direction::new(1.0, 0.2),
            Direction::new(2.0, -0.4),
            300.0,
            5,
            1e-7,
            0.1,
            10.0,
            10.0,
        )
        .unwrap();
        ch.nlos.clear();
        let h = ch.frequency_response(&single(2, 2), &single(2, 1), &[0.0], &[0.0]);
        let fro: f64 = h.iter().map(|c| c.norm_sqr()).sum();
        assert!((fro - 1.0).abs() < 1e-9);
        // Rank one: every 2×2 minor vanishes.
        let m = |r: usize, t: usize| h[r * 2 + t];
        assert!((m(0, 0) * m(1, 1) - m(0, 1) * m(1, 0)).norm() < 1e-12);
    }

    #[test]
    fn mean_power_is_one_for_rician_mix() {
        // E‖H‖² = K/(K+1)·1 + 1/(K+1)·Σ E|ρ|² = 1 for single-pol arrays (ρ ~ CN(0, 1/L)).
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(9);
        let trials = 4000;
        let mut total = 0.0;
        for _ in 0..trials {
            let ch = ParametricChannel::random(
                &mut rng,
                Direction::new(1.0, 0.0),
                Direction::new(2.0, 0.0),
                3.0,
                4,
                1e-7,
                0.2,
                0.0,
                100.0,
            )
            .unwrap();
            let h = ch.frequency_response(&single(2, 1), &single(1, 1), &[0.0], &[0.0]);
            total += h.iter().map(|c| c.norm_sqr()).sum::<f64>();
        }
        let mean = total / trials as f64;
        // The NLoS part has std ≈ 1/(K+1) per draw; 4 standard errors of the mean.
        assert!(
            (mean - 1.0).abs() < 4.0 * 0.5 / (trials as f64).sqrt() + 0.01,
            "{mean}"
        );
    }
}
