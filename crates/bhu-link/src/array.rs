//! Uniform planar antenna arrays (UPA) with the TR 38.901 element pattern and polarisation.
//!
//! Element (n1, n2) of polarisation p sits in the panel's local y–z plane at
//! d' = [0, n1·d_h, n2·d_v] (in wavelengths), n1 = 0..N1−1 horizontal, n2 = 0..N2−1 vertical, and
//! port index = p·N1·N2 + n1·N2 + n2 (TS 38.214 §5.2.2.2.1 order: polarisation 1 first, then the
//! first dimension N1, the second N2 fastest). This matches the codebook in [`crate::codebook`].
//!
//! Element field pattern (TR 38.901 §7.3, Table 7.3-1, polarisation model 2 of §7.3.2):
//! A'_dB(θ', φ') = G_max − min{ −(A_V + A_H), A_max },  A_V = −min{12((θ'−90°)/θ_3dB)², SLA_V},
//! A_H = −min{12(φ'/φ_3dB)², A_max},  θ_3dB = φ_3dB = 65°, SLA_V = A_max = 30 dB, G_max = 8 dBi;
//! F'_θ' = √A' cos ζ, F'_φ' = √A' sin ζ with slant ζ = +45° / −45° (dual) or 0° (single, vertical).

use crate::geometry::{dot, Direction, Orientation, Vec3};
use crate::C64;
use serde::{Deserialize, Serialize};

/// Radiation pattern of one element.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum ElementPattern {
    /// 0 dBi in every direction.
    Isotropic,
    /// TR 38.901 Table 7.3-1 (8 dBi, 65° beamwidth, 30 dB front-to-back).
    #[default]
    Tr38901,
}

/// Polarisation of the array.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Polarization {
    /// One vertically polarised element per position.
    Single,
    /// Two co-located elements slanted +45° and −45° (polarisation 1 = +45°).
    #[default]
    DualSlant45,
}

impl Polarization {
    pub fn count(&self) -> usize {
        match self {
            Polarization::Single => 1,
            Polarization::DualSlant45 => 2,
        }
    }

    /// Slant angle ζ of polarisation `p`, radians.
    pub(crate) fn slant_rad(&self, p: usize) -> f64 {
        match self {
            Polarization::Single => 0.0,
            Polarization::DualSlant45 => {
                if p == 0 {
                    std::f64::consts::FRAC_PI_4
                } else {
                    -std::f64::consts::FRAC_PI_4
                }
            }
        }
    }
}

/// A uniform planar array N1 × N2 (× polarisations).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UpaConfig {
    /// N1: elements along the horizontal (local y) axis. Default 2.
    pub n_horizontal: usize,
    /// N2: elements along the vertical (local z) axis. Default 1.
    pub n_vertical: usize,
    /// Horizontal element spacing d_h in wavelengths. Default 0.5.
    #[serde(default = "half")]
    pub spacing_horizontal_wl: f64,
    /// Vertical element spacing d_v in wavelengths. Default 0.5.
    #[serde(default = "half")]
    pub spacing_vertical_wl: f64,
    /// Default dual ±45° slant.
    #[serde(default)]
    pub polarization: Polarization,
    /// Default TR 38.901 Table 7.3-1.
    #[serde(default)]
    pub element: ElementPattern,
}

fn half() -> f64 {
    0.5
}

impl UpaConfig {
    /// The paper's UAV array: 2×1 dual-polarised, 4 ports.
    pub fn uav_default() -> Self {
        Self {
            n_horizontal: 2,
            n_vertical: 1,
            spacing_horizontal_wl: 0.5,
            spacing_vertical_wl: 0.5,
            polarization: Polarization::DualSlant45,
            element: ElementPattern::Tr38901,
        }
    }

    /// The paper's BS array: 2×2 dual-polarised, 8 elements.
    pub fn bs_default() -> Self {
        Self {
            n_horizontal: 2,
            n_vertical: 2,
            ..Self::uav_default()
        }
    }

    /// N1 × N2 single-polarised isotropic elements at half-wavelength spacing (tests, textbook
    /// experiments).
    pub fn isotropic(n_horizontal: usize, n_vertical: usize) -> Self {
        Self {
            n_horizontal,
            n_vertical,
            spacing_horizontal_wl: 0.5,
            spacing_vertical_wl: 0.5,
            polarization: Polarization::Single,
            element: ElementPattern::Isotropic,
        }
    }

    /// Number of ports (elements), P = pol · N1 · N2.
    pub fn ports(&self) -> usize {
        self.polarization.count() * self.n_horizontal * self.n_vertical
    }

    pub fn validate(&self) -> Result<(), crate::LinkError> {
        if self.n_horizontal == 0
            || self.n_vertical == 0
            || self.n_horizontal > 64
            || self.n_vertical > 64
            || self.ports() > 64
        {
            return Err(crate::LinkError::InvalidParameter(format!(
                "array {}x{} must have 1..=64 ports",
                self.n_horizontal, self.n_vertical
            )));
        }
        for (name, d) in [
            ("spacing_horizontal_wl", self.spacing_horizontal_wl),
            ("spacing_vertical_wl", self.spacing_vertical_wl),
        ] {
            if !(d.is_finite() && d > 0.0) {
                return Err(crate::LinkError::InvalidParameter(format!(
                    "{name} must be positive, got {d}"
                )));
            }
        }
        Ok(())
    }

    /// Local element position of port `port`, in wavelengths.
    pub fn port_position_wl(&self, port: usize) -> Vec3 {
        let per_pol = self.n_horizontal * self.n_vertical;
        let e = port % per_pol;
        let (n1, n2) = (e / self.n_vertical, e % self.n_vertical);
        [
            0.0,
            n1 as f64 * self.spacing_horizontal_wl,
            n2 as f64 * self.spacing_vertical_wl,
        ]
    }

    /// Polarisation index (0 or 1) of port `port`.
    pub fn port_polarization(&self, port: usize) -> usize {
        port / (self.n_horizontal * self.n_vertical)
    }

    /// Element power pattern A'(θ', φ') (linear) at local angles in radians.
    pub fn element_gain_linear(&self, local: Direction) -> f64 {
        element_gain_linear(self.element, local)
    }

    /// Response of every port to a plane wave from / towards the GCS direction `dir`, for a panel with
    /// orientation `orient`: the GCS field components (F_θ, F_φ) and the array phase
    /// exp(j 2π r̂ · d_p) of each port (TR 38.901 eq. 7.5-22 factors).
    pub fn port_responses(&self, orient: &Orientation, dir: Direction) -> Vec<PortResponse> {
        let r_global = dir.unit_vector();
        let r_local = orient.to_local(r_global);
        let local = Direction::from_vector(r_local);
        let amplitude = self.element_gain_linear(local).sqrt();
        let (theta_hat_l, phi_hat_l) = (local.theta_hat(), local.phi_hat());
        let (theta_hat_g, phi_hat_g) = (dir.theta_hat(), dir.phi_hat());
        (0..self.ports())
            .map(|p| {
                let zeta = self.polarization.slant_rad(self.port_polarization(p));
                // Field vector in the LCS, rotated into the GCS and projected (exact form of eq. 7.1-11).
                let (s, c) = zeta.sin_cos();
                let f_local = [
                    amplitude * (c * theta_hat_l[0] + s * phi_hat_l[0]),
                    amplitude * (c * theta_hat_l[1] + s * phi_hat_l[1]),
                    amplitude * (c * theta_hat_l[2] + s * phi_hat_l[2]),
                ];
                let f_global = orient.to_global(f_local);
                let d = orient.to_global(self.port_position_wl(p));
                let phase = 2.0 * std::f64::consts::PI * dot(r_global, d);
                PortResponse {
                    f_theta: dot(f_global, theta_hat_g),
                    f_phi: dot(f_global, phi_hat_g),
                    array_phase: C64::from_polar(1.0, phase),
                }
            })
            .collect()
    }

    /// The paper's unit-norm steering vector a_x ⊗ a_y (eq. `x Impulse Response`, `y Impulse Response`)
    /// for an array lying in the x–y plane: a_x[n] = e^{j2π d n sinθ cosφ}/√N1,
    /// a_y[m] = e^{j2π d m sinθ sinφ}/√N2, θ the elevation (zenith) angle, φ the azimuth. One entry per
    /// element position, N2 fastest (no polarisation).
    ///
    /// The Kronecker product is the BS response a_r of eq. `BS Impulse Response`; the UAV's a_t is
    /// the same function of its own array.
    pub fn steering_vector(&self, dir: Direction) -> Vec<C64> {
        let (st, _) = dir.zenith_rad.sin_cos();
        let (sp, cp) = dir.azimuth_rad.sin_cos();
        let norm = 1.0 / ((self.n_horizontal * self.n_vertical) as f64).sqrt();
        let two_pi = 2.0 * std::f64::consts::PI;
        let mut out = Vec::with_capacity(self.n_horizontal * self.n_vertical);
        for n in 0..self.n_horizontal {
            for m in 0..self.n_vertical {
                let phase = two_pi
                    * (self.spacing_horizontal_wl * n as f64 * st * cp
                        + self.spacing_vertical_wl * m as f64 * st * sp);
                out.push(C64::from_polar(norm, phase));
            }
        }
        out
    }
}

/// One port's response to a plane wave (see [`UpaConfig::port_responses`]).
#[derive(Clone, Copy, Debug)]
pub struct PortResponse {
    /// Field component along θ̂ in the GCS (√linear gain).
    pub f_theta: f64,
    /// Field component along φ̂ in the GCS.
    pub f_phi: f64,
    /// exp(j 2π r̂ · d_p) with d_p the port position in wavelengths.
    pub array_phase: C64,
}

/// Element power pattern A'(θ', φ') of TR 38.901 Table 7.3-1 (linear), local angles in radians.
pub fn element_gain_linear(pattern: ElementPattern, local: Direction) -> f64 {
    match pattern {
        ElementPattern::Isotropic => 1.0,
        ElementPattern::Tr38901 => {
            const THETA_3DB: f64 = 65.0;
            const PHI_3DB: f64 = 65.0;
            const SLA_V: f64 = 30.0;
            const A_MAX: f64 = 30.0;
            const G_MAX_DBI: f64 = 8.0;
            let theta_deg = local.zenith_rad.to_degrees();
            let phi_deg = local.azimuth_rad.to_degrees();
            let a_v = -(12.0 * ((theta_deg - 90.0) / THETA_3DB).powi(2)).min(SLA_V);
            let a_h = -(12.0 * (phi_deg / PHI_3DB).powi(2)).min(A_MAX);
            let a_db = -(-(a_v + a_h)).min(A_MAX);
            10f64.powf((G_MAX_DBI + a_db) / 10.0)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn element_pattern_matches_table_7_3_1() {
        // Boresight: 8 dBi. 65°/2 off boresight in azimuth: −3 dB. Behind: −30 dB floor → −22 dBi.
        let g = |t: f64, p: f64| {
            10.0 * element_gain_linear(ElementPattern::Tr38901, Direction::new(t, p)).log10()
        };
        assert!((g(PI / 2.0, 0.0) - 8.0).abs() < 1e-12);
        assert!((g(PI / 2.0, 32.5f64.to_radians()) - 5.0).abs() < 1e-12);
        assert!((g(PI / 2.0, PI) - (8.0 - 30.0)).abs() < 1e-12);
        assert!((g((90.0f64 + 32.5).to_radians(), 0.0) - 5.0).abs() < 1e-12);
    }

    #[test]
    fn port_order_follows_ts_38_214() {
        let a = UpaConfig::bs_default();
        assert_eq!(a.ports(), 8);
        // Port 1 is (n1 = 0, n2 = 1): the vertical index runs fastest.
        assert_eq!(a.port_position_wl(1), [0.0, 0.0, 0.5]);
        assert_eq!(a.port_position_wl(2), [0.0, 0.5, 0.0]);
        assert_eq!(a.port_polarization(3), 0);
        assert_eq!(a.port_polarization(4), 1);
        assert_eq!(a.port_position_wl(5), a.port_position_wl(1));
    }

    #[test]
    fn slant_polarisations_are_orthogonal_and_carry_the_gain() {
        let a = UpaConfig::uav_default();
        let o = Orientation::new(0.3, 0.2, 0.0);
        let d = Direction::new(1.4, 0.5);
        let r = a.port_responses(&o, d);
        let local = Direction::from_vector(o.to_local(d.unit_vector()));
        let gain = a.element_gain_linear(local);
        let (p0, p1) = (r[0], r[2]);
        assert!((p0.f_theta * p1.f_theta + p0.f_phi * p1.f_phi).abs() < 1e-9);
        assert!((p0.f_theta.powi(2) + p0.f_phi.powi(2) - gain).abs() < 1e-9);
    }

    #[test]
    fn steering_vector_is_unit_norm() {
        let a = UpaConfig::bs_default();
        let v = a.steering_vector(Direction::new(0.7, 1.9));
        let n: f64 = v.iter().map(|c| c.norm_sqr()).sum();
        assert!((n - 1.0).abs() < 1e-12);
    }
}
