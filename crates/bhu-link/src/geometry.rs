//! Global coordinate system (GCS) of TR 38.901 §7.1: x east, y north, z up, metres.
//!
//! Directions use the zenith angle θ ∈ [0, π] (0 = +z, straight up) and the azimuth φ ∈ (−π, π]
//! (0 = +x, counter-clockwise towards +y), so the unit vector is
//! r̂(θ, φ) = [sin θ cos φ, sin θ sin φ, cos θ] (TR 38.901 eq. 7.5-23).

use serde::{Deserialize, Serialize};

/// A point or displacement in metres.
pub type Vec3 = [f64; 3];

/// Speed of light in vacuum, m/s.
pub const SPEED_OF_LIGHT_M_S: f64 = 299_792_458.0;

/// A direction in the GCS.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Direction {
    /// Zenith angle θ in radians (0 = up, π/2 = horizon, π = down).
    pub zenith_rad: f64,
    /// Azimuth φ in radians, from +x towards +y.
    pub azimuth_rad: f64,
}

impl Direction {
    pub fn new(zenith_rad: f64, azimuth_rad: f64) -> Self {
        Self {
            zenith_rad,
            azimuth_rad,
        }
    }

    /// The direction of a vector (need not be normalised; a zero vector gives θ = 0).
    pub fn from_vector(v: Vec3) -> Self {
        let horizontal = (v[0] * v[0] + v[1] * v[1]).sqrt();
        Self {
            zenith_rad: horizontal.atan2(v[2]),
            azimuth_rad: v[1].atan2(v[0]),
        }
    }

    /// Unit vector r̂(θ, φ).
    pub fn unit_vector(&self) -> Vec3 {
        let (st, ct) = self.zenith_rad.sin_cos();
        let (sp, cp) = self.azimuth_rad.sin_cos();
        [st * cp, st * sp, ct]
    }

    /// Unit vector θ̂ (direction of increasing zenith angle), TR 38.901 eq. 7.1-13.
    pub fn theta_hat(&self) -> Vec3 {
        let (st, ct) = self.zenith_rad.sin_cos();
        let (sp, cp) = self.azimuth_rad.sin_cos();
        [ct * cp, ct * sp, -st]
    }

    /// Unit vector φ̂ (direction of increasing azimuth), TR 38.901 eq. 7.1-14.
    pub fn phi_hat(&self) -> Vec3 {
        let (sp, cp) = self.azimuth_rad.sin_cos();
        [-sp, cp, 0.0]
    }
}

pub fn dot(a: Vec3, b: Vec3) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

pub fn sub(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

pub fn add(a: Vec3, b: Vec3) -> Vec3 {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

pub fn norm(a: Vec3) -> f64 {
    dot(a, a).sqrt()
}

/// Orientation of an antenna panel: bearing α, downtilt β, slant γ (TR 38.901 §7.1.1, eq. 7.1-4).
///
/// The rotation R = R_z(α) R_y(β) R_x(γ) maps the local coordinate system (LCS) into the GCS. A panel
/// with all three zero lies in the GCS y–z plane and looks along +x. A downtilt β = +90° turns its
/// boresight straight down (−z), which is how a UAV's belly-mounted array looks at the ground.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Orientation {
    /// Bearing α in radians (rotation about z).
    pub bearing_rad: f64,
    /// Downtilt β in radians (rotation about the rotated y axis; positive tilts boresight down).
    pub downtilt_rad: f64,
    /// Slant γ in radians (rotation about the rotated x axis).
    pub slant_rad: f64,
}

impl Default for Orientation {
    fn default() -> Self {
        Self {
            bearing_rad: 0.0,
            downtilt_rad: 0.0,
            slant_rad: 0.0,
        }
    }
}

impl Orientation {
    pub fn new(bearing_rad: f64, downtilt_rad: f64, slant_rad: f64) -> Self {
        Self {
            bearing_rad,
            downtilt_rad,
            slant_rad,
        }
    }

    /// Panel boresight towards `target` from `from` (bearing and downtilt, slant 0).
    pub fn facing(from: Vec3, target: Vec3) -> Self {
        let d = Direction::from_vector(sub(target, from));
        Self::new(
            d.azimuth_rad,
            d.zenith_rad - std::f64::consts::FRAC_PI_2,
            0.0,
        )
    }

    /// Rotation matrix R (row-major), TR 38.901 eq. 7.1-4.
    pub fn matrix(&self) -> [[f64; 3]; 3] {
        let (sa, ca) = self.bearing_rad.sin_cos();
        let (sb, cb) = self.downtilt_rad.sin_cos();
        let (sg, cg) = self.slant_rad.sin_cos();
        [
            [ca * cb, ca * sb * sg - sa * cg, ca * sb * cg + sa * sg],
            [sa * cb, sa * sb * sg + ca * cg, sa * sb * cg - ca * sg],
            [-sb, cb * sg, cb * cg],
        ]
    }

    /// Maps an LCS vector into the GCS (R v).
    pub fn to_global(&self, v: Vec3) -> Vec3 {
        let m = self.matrix();
        [dot(m[0], v), dot(m[1], v), dot(m[2], v)]
    }

    /// Maps a GCS vector into the LCS (Rᵀ v).
    pub fn to_local(&self, v: Vec3) -> Vec3 {
        let m = self.matrix();
        [
            m[0][0] * v[0] + m[1][0] * v[1] + m[2][0] * v[2],
            m[0][1] * v[0] + m[1][1] * v[1] + m[2][1] * v[2],
            m[0][2] * v[0] + m[1][2] * v[1] + m[2][2] * v[2],
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn unit_vectors_are_orthonormal() {
        let d = Direction::new(1.1, -2.3);
        let (r, t, p) = (d.unit_vector(), d.theta_hat(), d.phi_hat());
        for (a, b) in [(r, t), (r, p), (t, p)] {
            assert!(dot(a, b).abs() < 1e-12);
        }
        for a in [r, t, p] {
            assert!((norm(a) - 1.0).abs() < 1e-12);
        }
        let back = Direction::from_vector(r);
        assert!((back.zenith_rad - 1.1).abs() < 1e-12 && (back.azimuth_rad + 2.3).abs() < 1e-12);
    }

    #[test]
    fn rotation_is_orthogonal_and_downtilt_90_looks_down() {
        let o = Orientation::new(0.7, -0.2, 0.4);
        let v = [0.3, -1.2, 2.0];
        let w = o.to_local(o.to_global(v));
        for i in 0..3 {
            assert!((v[i] - w[i]).abs() < 1e-12);
        }
        let down = Orientation::new(0.0, PI / 2.0, 0.0).to_global([1.0, 0.0, 0.0]);
        assert!((down[2] + 1.0).abs() < 1e-12);
        let f = Orientation::facing([0.0, 0.0, 25.0], [30.0, 40.0, 25.0]);
        let b = f.to_global([1.0, 0.0, 0.0]);
        assert!((b[0] - 0.6).abs() < 1e-12 && (b[1] - 0.8).abs() < 1e-12);
    }
}
