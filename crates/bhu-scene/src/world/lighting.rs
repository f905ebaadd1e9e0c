//! The sun and the sky: Lambertian shading and shadow factors.

use crate::geometry::{dot, Vec3};

/// Sun and sky light.
#[derive(Debug, Clone, PartialEq)]
pub struct Lighting {
    /// Unit vector towards the sun.
    pub sun_dir: Vec3,
    /// Direct sun irradiance (RGB multiplier).
    pub sun: [f32; 3],
    /// Ambient (sky) irradiance.
    pub ambient: [f32; 3],
}

impl Lighting {
    /// Lambertian shading of `albedo` on a surface with unit normal `n`:
    /// c = albedo ⊙ (ambient + sun · max(0, n·l)).
    pub fn shade(&self, albedo: [f32; 3], n: Vec3) -> [f32; 3] {
        let cos = dot(n, self.sun_dir).max(0.0) as f32;
        [
            albedo[0] * (self.ambient[0] + self.sun[0] * cos),
            albedo[1] * (self.ambient[1] + self.sun[1] * cos),
            albedo[2] * (self.ambient[2] + self.sun[2] * cos),
        ]
    }

    /// Shading of a shadowed surface: albedo ⊙ ambient.
    pub fn shade_shadow(&self, albedo: [f32; 3]) -> [f32; 3] {
        [
            albedo[0] * self.ambient[0],
            albedo[1] * self.ambient[1],
            albedo[2] * self.ambient[2],
        ]
    }

    /// Shadow darkening factor of the ground (per channel): ambient / (ambient + sun·cos θ_sun).
    pub fn ground_shadow_factor(&self) -> [f32; 3] {
        let cos = self.sun_dir[2].max(0.0) as f32;
        [
            self.ambient[0] / (self.ambient[0] + self.sun[0] * cos),
            self.ambient[1] / (self.ambient[1] + self.sun[1] * cos),
            self.ambient[2] / (self.ambient[2] + self.sun[2] * cos),
        ]
    }
}
