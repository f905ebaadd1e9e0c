//! Multipath rays and their OFDM frequency response (TR 38.901 eq. 7.5-22, 7.5-28, 7.5-29).
//!
//! The uplink channel from UAV port t to BS port r at subcarrier offset f_k (Hz, relative to the
//! carrier) and time t_s (s) is
//!
//! H[r,t](f_k, t_s) = Σ_n a_n · [F_r,θ F_r,φ] · M_n · [F_t,θ F_t,φ]ᵀ · e^{j2π r̂_bs,n·d_r} · e^{j2π r̂_ue,n·d_t}
//!                       · e^{j2π r̂_ue,n·Δx(t_s)/λ} · e^{−j2π f_k τ_n},
//!
//! with a_n the ray amplitude (√power), M_n its 2×2 polarisation matrix (phases and XPR), r̂ the ray
//! direction at each end, d the port positions in wavelengths, Δx the UAV's displacement since the ray
//! set was drawn (hovering drift; its time derivative is the Doppler of eq. 7.5-25), and τ_n the delay.

use crate::array::UpaConfig;
use crate::geometry::{dot, Direction, Orientation, Vec3};
use crate::C64;
use serde::{Deserialize, Serialize};

/// One propagation ray between the BS and a UAV.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Ray {
    /// Amplitude a_n = √(power), linear (includes path loss when the generator applies it).
    pub amplitude: f64,
    /// Delay τ_n in seconds.
    pub delay_s: f64,
    /// Direction of the ray at the BS (pointing from the BS towards where the ray comes from).
    pub bs_dir: Direction,
    /// Direction of the ray at the UAV (pointing from the UAV towards where the ray goes).
    pub ue_dir: Direction,
    /// Polarisation matrix M_n = [[θθ, θφ], [φθ, φφ]] (BS side rows, UAV side columns).
    pub polarization: [[C64; 2]; 2],
}

/// Rays grouped by delay tap: rays of one (sub-)cluster share a delay, so the per-subcarrier phase is
/// computed once per tap instead of once per ray.
#[derive(Clone, Debug)]
struct Tap {
    delay_s: f64,
    rays: Vec<usize>,
}

fn group_taps(rays: &[Ray]) -> Vec<Tap> {
    let mut taps: Vec<Tap> = Vec::new();
    for (i, r) in rays.iter().enumerate() {
        match taps.iter_mut().find(|t| t.delay_s == r.delay_s) {
            Some(t) => t.rays.push(i),
            None => taps.push(Tap {
                delay_s: r.delay_s,
                rays: vec![i],
            }),
        }
    }
    taps
}

/// Both ends of a link: arrays, orientations and the carrier.
#[derive(Clone, Copy, Debug)]
pub struct LinkEnds<'a> {
    pub bs_array: &'a UpaConfig,
    pub bs_orientation: Orientation,
    pub ue_array: &'a UpaConfig,
    pub ue_orientation: Orientation,
    pub carrier_hz: f64,
}

/// The spatial matrix of one ray, S_n[r][t] (row-major, rx × tx), without delay or drift terms.
pub fn ray_spatial_matrix(ray: &Ray, ends: &LinkEnds) -> Vec<C64> {
    let bs = ends
        .bs_array
        .port_responses(&ends.bs_orientation, ray.bs_dir);
    let ue = ends
        .ue_array
        .port_responses(&ends.ue_orientation, ray.ue_dir);
    let m = &ray.polarization;
    let mut out = Vec::with_capacity(bs.len() * ue.len());
    for b in &bs {
        // Row vector [F_θ F_φ] · M.
        let left = [
            m[0][0] * b.f_theta + m[1][0] * b.f_phi,
            m[0][1] * b.f_theta + m[1][1] * b.f_phi,
        ];
        for u in &ue {
            let pol = left[0] * u.f_theta + left[1] * u.f_phi;
            out.push(pol * b.array_phase * u.array_phase * ray.amplitude);
        }
    }
    out
}

/// Frequency response of a ray set.
///
/// # Shapes
/// - `subcarrier_offsets_hz`: `[K]`, `symbol_times_s`: `[S]`, `displacement_m`: the UAV's displacement
///   at each symbol time `[S]` (use zeros for a static UAV).
/// - output: `[K][S][rx·tx]` flattened as `((k·S + s)·rx + r)·tx + t`.
///
/// # Panics
/// If `displacement_m` does not hold one displacement per symbol time.
pub fn frequency_response(
    rays: &[Ray],
    ends: &LinkEnds,
    subcarrier_offsets_hz: &[f64],
    symbol_times_s: &[f64],
    displacement_m: &[Vec3],
) -> Vec<C64> {
    let (rx, tx) = (ends.bs_array.ports(), ends.ue_array.ports());
    let n = rx * tx;
    let (k_len, s_len) = (subcarrier_offsets_hz.len(), symbol_times_s.len());
    assert_eq!(displacement_m.len(), s_len, "one displacement per symbol");
    let wavelength = crate::geometry::SPEED_OF_LIGHT_M_S / ends.carrier_hz;
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut out = vec![C64::new(0.0, 0.0); k_len * s_len * n];
    let mut tap_sum = vec![C64::new(0.0, 0.0); s_len * n];
    for tap in group_taps(rays) {
        tap_sum.iter_mut().for_each(|v| *v = C64::new(0.0, 0.0));
        for &i in &tap.rays {
            let ray = &rays[i];
            let spatial = ray_spatial_matrix(ray, ends);
            let r_ue = ray.ue_dir.unit_vector();
            for (s, dx) in displacement_m.iter().enumerate() {
                let drift = C64::from_polar(1.0, two_pi * dot(r_ue, *dx) / wavelength);
                for (acc, v) in tap_sum[s * n..(s + 1) * n].iter_mut().zip(&spatial) {
                    *acc += v * drift;
                }
            }
        }
        for (k, f) in subcarrier_offsets_hz.iter().enumerate() {
            let phase = C64::from_polar(1.0, -two_pi * f * tap.delay_s);
            let block = &mut out[k * s_len * n..(k + 1) * s_len * n];
            for (o, v) in block.iter_mut().zip(&tap_sum) {
                *o += v * phase;
            }
        }
    }
    out
}

/// Subcarrier offsets f_k = (k − (K−1)/2)·Δf in Hz, centred on the carrier.
pub fn subcarrier_offsets_hz(num_subcarriers: usize, spacing_hz: f64) -> Vec<f64> {
    let centre = (num_subcarriers as f64 - 1.0) / 2.0;
    (0..num_subcarriers)
        .map(|k| (k as f64 - centre) * spacing_hz)
        .collect()
}

/// The normal cyclic prefix as a fraction of the useful symbol (TS 38.211 §5.3.1: 144·κ·2^−μ of
/// 2048·κ·2^−μ samples, the symbols that do not start a half-subframe).
pub const NORMAL_CP_FRACTION: f64 = 144.0 / 2048.0;

/// OFDM symbol start times t_s = s·T_sym with T_sym = (1 + CP fraction)/Δf (normal CP ≈ 7 %).
pub fn symbol_times_s(num_symbols: usize, spacing_hz: f64) -> Vec<f64> {
    let t_sym = (1.0 + NORMAL_CP_FRACTION) / spacing_hz;
    (0..num_symbols).map(|s| s as f64 * t_sym).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn iso(n1: usize, n2: usize) -> UpaConfig {
        UpaConfig::isotropic(n1, n2)
    }

    #[test]
    fn single_ray_is_rank_one_with_expected_power_and_delay_phase() {
        let (bs, ue) = (iso(2, 2), iso(2, 1));
        let ends = LinkEnds {
            bs_array: &bs,
            bs_orientation: Orientation::default(),
            ue_array: &ue,
            ue_orientation: Orientation::default(),
            carrier_hz: 3.5e9,
        };
        let one = C64::new(1.0, 0.0);
        let z = C64::new(0.0, 0.0);
        let ray = Ray {
            amplitude: 0.5,
            delay_s: 1e-6,
            bs_dir: Direction::new(1.2, 0.3),
            ue_dir: Direction::new(2.0, -1.0),
            polarization: [[one, z], [z, z]],
        };
        // Isotropic vertical elements with zero slant have F_θ = ±1 in the GCS.
        let f = [0.0, 15e3];
        let h = frequency_response(&[ray], &ends, &f, &[0.0], &[[0.0; 3]]);
        let power: f64 = h[..8].iter().map(|c| c.norm_sqr()).sum();
        assert!((power - 0.25 * 8.0).abs() < 1e-9);
        let expected = C64::from_polar(1.0, -2.0 * std::f64::consts::PI * 15e3 * 1e-6);
        assert!((h[8] / h[0] - expected).norm() < 1e-12);
    }

    #[test]
    fn subcarriers_are_centred() {
        let f = subcarrier_offsets_hz(4, 15e3);
        assert_eq!(f, vec![-22.5e3, -7.5e3, 7.5e3, 22.5e3]);
    }
}
