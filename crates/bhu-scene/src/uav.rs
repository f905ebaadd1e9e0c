//! The UAV camera rig: hovering UAVs around the scene centre with small drift, one downward-pitched
//! pinhole camera each.
//!
//! Body frame: x forward, y left, z up. The camera is pitched down by `pitch_deg` from the horizon;
//! its axes in the body frame are x_c = (0, −1, 0), y_c = (−sin θ, 0, −cos θ), z_c = (cos θ, 0, −sin θ).
//! Hovering drift is an Ornstein–Uhlenbeck process per axis, sampled exactly at the sample period
//! Δ: x_{k+1} = x_k·e^{−Δ/τ} + σ·√(1 − e^{−2Δ/τ})·n_k, n_k ~ N(0, 1).

use crate::geometry::{mat_mul, Intrinsics, Mat3, Pose};
use crate::model::CameraRig;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// Rig parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct RigConfig {
    /// Number of UAVs. Default 4.
    pub uav_count: usize,
    /// Hovering altitude above the ground, metres. Default 50.
    pub altitude_m: f64,
    /// Horizontal distance of each UAV from the scene centre, metres. Default 40.
    pub radius_m: f64,
    /// Image width, pixels. Default 1600.
    pub width: u32,
    /// Image height, pixels. Default 900.
    pub height: u32,
    /// Horizontal field of view, degrees. Default 90.
    pub hfov_deg: f64,
    /// Camera pitch below the horizon, degrees. Default 50.
    pub pitch_deg: f64,
    /// Position drift standard deviation, metres. Default 0.4.
    pub drift_sigma_m: f64,
    /// Yaw drift standard deviation, degrees. Default 0.8.
    pub yaw_sigma_deg: f64,
    /// Roll/pitch wobble standard deviation, degrees. Default 0.4.
    pub tilt_sigma_deg: f64,
    /// Drift correlation time, seconds. Default 4.
    pub drift_tau_s: f64,
}

impl Default for RigConfig {
    fn default() -> Self {
        RigConfig {
            uav_count: 4,
            altitude_m: 50.0,
            radius_m: 40.0,
            width: 1600,
            height: 900,
            hfov_deg: 90.0,
            pitch_deg: 50.0,
            drift_sigma_m: 0.4,
            yaw_sigma_deg: 0.8,
            tilt_sigma_deg: 0.4,
            drift_tau_s: 4.0,
        }
    }
}

/// Camera → body rotation for a camera pitched down by `pitch` (rad).
pub fn camera_to_body(pitch: f64) -> Mat3 {
    let (s, c) = pitch.sin_cos();
    // Columns: camera x, y, z axes in the body frame.
    [[0.0, -s, c], [-1.0, 0.0, 0.0], [0.0, -c, -s]]
}

fn rot_z(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}

fn rot_y(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}

fn rot_x(a: f64) -> Mat3 {
    let (s, c) = a.sin_cos();
    [[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]]
}

/// The rig of a scene and its hovering UAVs.
pub struct Rig {
    config: RigConfig,
    /// Cameras (fixed over the scene).
    pub cameras: Vec<CameraRig>,
    base: Vec<([f64; 3], f64)>,
    // Drift state per UAV: dx, dy, dz, dyaw, droll, dpitch.
    drift: Vec<[f64; 6]>,
    rng: ChaCha8Rng,
}

impl Rig {
    /// Places the UAVs around the scene centre (azimuths 45° + 360°/n·u with ±8° jitter — 45° +
    /// 90°·u for the default four — each facing the centre within ±6°).
    pub fn new(config: RigConfig, mut rng: ChaCha8Rng) -> Rig {
        let intrinsics = Intrinsics::from_hfov(config.width, config.height, config.hfov_deg);
        let sensor_to_body = Pose::from_matrix(
            &camera_to_body(config.pitch_deg.to_radians()),
            [0.0, 0.0, -0.15],
        );
        let n = config.uav_count;
        let mut cameras = Vec::with_capacity(n);
        let mut base = Vec::with_capacity(n);
        for u in 0..n {
            cameras.push(CameraRig {
                channel: format!("UAV_{}", u + 1),
                width: config.width,
                height: config.height,
                intrinsics,
                sensor_to_body,
            });
            let az = (45.0 + 360.0 / n as f64 * u as f64 + rng.gen_range(-8.0..8.0)).to_radians();
            let rho = config.radius_m + rng.gen_range(-4.0..4.0);
            let yaw = az + std::f64::consts::PI + rng.gen_range(-6.0f64..6.0).to_radians();
            base.push(([rho * az.cos(), rho * az.sin(), config.altitude_m], yaw));
        }
        let drift = (0..n)
            .map(|_| {
                let mut d = [0.0; 6];
                for (k, x) in d.iter_mut().enumerate() {
                    let n: f64 = StandardNormal.sample(&mut rng);
                    *x = n * Self::sigma(&config, k);
                }
                d
            })
            .collect();
        Rig {
            config,
            cameras,
            base,
            drift,
            rng,
        }
    }

    fn sigma(c: &RigConfig, k: usize) -> f64 {
        match k {
            0 | 1 => c.drift_sigma_m,
            2 => 0.5 * c.drift_sigma_m,
            3 => c.yaw_sigma_deg.to_radians(),
            _ => c.tilt_sigma_deg.to_radians(),
        }
    }

    /// Body → world poses of all UAVs now.
    pub fn poses(&self) -> Vec<Pose> {
        self.base
            .iter()
            .zip(&self.drift)
            .map(|((p, yaw), d)| {
                let r = mat_mul(&rot_z(yaw + d[3]), &mat_mul(&rot_y(d[5]), &rot_x(d[4])));
                Pose::from_matrix(&r, [p[0] + d[0], p[1] + d[1], p[2] + d[2]])
            })
            .collect()
    }

    /// Advances the drift by `dt_s` (exact OU step).
    pub fn advance(&mut self, dt_s: f64) {
        let a = (-dt_s / self.config.drift_tau_s).exp();
        let b = (1.0 - a * a).sqrt();
        for u in 0..self.drift.len() {
            for k in 0..6 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                self.drift[u][k] = self.drift[u][k] * a + Self::sigma(&self.config, k) * b * n;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::mat_vec;
    use rand::SeedableRng;

    #[test]
    fn camera_axes() {
        let r = camera_to_body(0.0);
        // Looking forward: camera z = body x, camera y = down.
        assert_eq!(mat_vec(&r, [0.0, 0.0, 1.0]), [1.0, 0.0, 0.0]);
        assert_eq!(mat_vec(&r, [0.0, 1.0, 0.0]), [0.0, 0.0, -1.0]);
        assert_eq!(mat_vec(&r, [1.0, 0.0, 0.0]), [0.0, -1.0, 0.0]);
    }

    #[test]
    fn uavs_look_at_the_centre_from_50m() {
        let rig = Rig::new(RigConfig::default(), ChaCha8Rng::seed_from_u64(4));
        for (pose, cam) in rig.poses().iter().zip(&rig.cameras) {
            assert!((pose.translation[2] - 50.0).abs() < 2.0);
            let world_from_cam = pose.compose(&cam.sensor_to_body);
            let axis = mat_vec(&world_from_cam.matrix(), [0.0, 0.0, 1.0]);
            // The optical axis hits the ground within 20 m of the centre.
            let t = -world_from_cam.translation[2] / axis[2];
            let hit = [
                world_from_cam.translation[0] + t * axis[0],
                world_from_cam.translation[1] + t * axis[1],
            ];
            assert!(hit[0].hypot(hit[1]) < 20.0, "{hit:?}");
        }
    }
}
