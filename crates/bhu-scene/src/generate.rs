//! The scene generator: world + traffic + rig → rendered samples with annotated boxes.
//!
//! Every random draw comes from a ChaCha8 stream derived from (run seed, purpose, scene index), so
//! a scene is the same whatever other scenes are generated and whatever the thread count.

use crate::geometry::{add, Pose};
use crate::mesh::Mesh;
use crate::model::{CameraFrame, ObjectBox, SampleRecord};
use crate::render::{
    box_shadow, box_visibility, render, Camera, GroundMips, Photometry, RenderOutput,
};
use crate::traffic::{Traffic, TrafficConfig};
use crate::uav::{Rig, RigConfig};
use crate::world::{Lighting, World, WorldConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The random stream for (seed, purpose, index): a SplitMix64 mix of the three seeds ChaCha8.
pub fn stream(seed: u64, purpose: &str, index: u64) -> ChaCha8Rng {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for b in purpose.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x100_0000_01b3);
    }
    let mut z = seed ^ h.rotate_left(17) ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let mut next = || {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut x = z;
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        x ^ (x >> 31)
    };
    let mut key = [0u8; 32];
    for chunk in key.chunks_mut(8) {
        chunk.copy_from_slice(&next().to_le_bytes());
    }
    ChaCha8Rng::from_seed(key)
}

/// Scene parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneConfig {
    /// Key frames per scene. Default 40 (Air-Co-Pred).
    pub samples: usize,
    /// Sample period, seconds. Default 0.5 (2 Hz).
    pub sample_period_s: f64,
    /// World layout.
    pub world: WorldConfig,
    /// Camera rig.
    pub rig: RigConfig,
    /// Arrival rate per entering lane (veh/s); `None` draws it per scene in [0.05, 0.16].
    pub arrival_rate_per_lane: Option<f64>,
    /// Sensor noise amplitude, grey levels. Default 2.
    pub noise: f32,
}

impl Default for SceneConfig {
    fn default() -> Self {
        SceneConfig {
            samples: 40,
            sample_period_s: 0.5,
            world: WorldConfig::default(),
            rig: RigConfig::default(),
            arrival_rate_per_lane: None,
            noise: 2.0,
        }
    }
}

/// One generated sample: its record (image filenames left empty) and the rendered views.
pub struct GeneratedSample {
    /// The dataset record.
    pub record: SampleRecord,
    /// One rendered view per UAV.
    pub views: Vec<RenderOutput>,
}

/// Generates the samples of one scene, one after the other.
pub struct SceneGenerator {
    config: SceneConfig,
    /// The static world.
    pub world: World,
    mips: GroundMips,
    static_mesh: Mesh,
    traffic: Traffic,
    /// The rig.
    pub rig: Rig,
    lidar_pose: Pose,
    exposure: Vec<f32>,
    seed: u64,
    scene_index: u64,
    next: usize,
    start_us: u64,
}

impl SceneGenerator {
    /// Builds scene `scene_index` of run `seed` and runs the traffic warm-up.
    pub fn new(config: SceneConfig, seed: u64, scene_index: u64) -> SceneGenerator {
        let world = World::generate(
            config.world.clone(),
            &mut stream(seed, "world", scene_index),
        );
        let mips = GroundMips::new(&world.ground);
        let static_mesh = world.static_mesh();
        let mut misc = stream(seed, "scene", scene_index);
        let rate = config
            .arrival_rate_per_lane
            .unwrap_or_else(|| misc.gen_range(0.05..0.16));
        let traffic_cfg = TrafficConfig {
            arrival_rate_per_lane: rate,
            kerb_parking_p: 0.35,
            lot_parking_p: 0.55,
            warmup_s: 50.0,
        };
        let mut traffic = Traffic::new(&world, traffic_cfg, stream(seed, "traffic", scene_index));
        traffic.warm_up(&world);
        let rig = Rig::new(config.rig.clone(), stream(seed, "rig", scene_index));
        let lidar_pose = Pose::from_yaw(
            [0.0, 0.0, 0.0],
            misc.gen_range(-std::f64::consts::PI..std::f64::consts::PI),
        );
        let exposure = (0..config.rig.uav_count)
            .map(|_| misc.gen_range(0.9f32..1.1))
            .collect();
        // Timestamps: scenes 1000 s apart from an arbitrary epoch (2026-01-01).
        let start_us = 1_767_225_600_000_000 + scene_index * 1_000_000_000;
        SceneGenerator {
            config,
            world,
            mips,
            static_mesh,
            traffic,
            rig,
            lidar_pose,
            exposure,
            seed,
            scene_index,
            next: 0,
            start_us,
        }
    }

    /// Samples produced so far.
    pub fn samples_done(&self) -> usize {
        self.next
    }

    /// Whether all samples of the scene were produced.
    pub fn finished(&self) -> bool {
        self.next >= self.config.samples
    }

    /// The cameras of the rig at the current instant (camera → world).
    pub fn cameras(&self) -> Vec<Camera> {
        self.rig
            .poses()
            .iter()
            .zip(&self.rig.cameras)
            .map(|(body, cam)| Camera {
                intrinsics: cam.intrinsics,
                width: cam.width,
                height: cam.height,
                camera_to_world: body.compose(&cam.sensor_to_body),
            })
            .collect()
    }

    /// Renders the next key frame and advances the world by one sample period.
    pub fn next_sample(&mut self) -> GeneratedSample {
        let h = self.world.config.half_extent_m;
        let mut boxes: Vec<ObjectBox> = Vec::new();
        let mut dynamic = Mesh::default();
        let mut shadows = Vec::new();
        let shaded = Lighting {
            sun: [0.0; 3],
            ..self.world.lighting.clone()
        };
        for v in self.traffic.snapshot() {
            if v.position.0.abs() > h || v.position.1.abs() > h {
                continue;
            }
            let b = ObjectBox {
                instance: v.instance,
                class: v.spec.class,
                center: [v.position.0, v.position.1, v.spec.size[2] / 2.0],
                size: v.spec.size,
                yaw: v.yaw,
                state: v.state,
                visibility: 0.0,
            };
            // A vehicle standing in a building's or tree's shadow gets sky light only.
            let light = if self.world.ground.in_shadow(v.position.0, v.position.1) {
                &shaded
            } else {
                &self.world.lighting
            };
            dynamic.push_vehicle(
                v.spec.class,
                v.position,
                v.yaw,
                v.spec.size,
                v.spec.paint,
                v.instance,
                light,
            );
            shadows.push(box_shadow(&b, &self.world.lighting));
            boxes.push(b);
        }
        let cameras = self.cameras();
        let views: Vec<RenderOutput> = cameras
            .iter()
            .enumerate()
            .map(|(u, cam)| {
                let photometry = Photometry {
                    exposure: self.exposure[u],
                    noise: self.config.noise,
                    seed: self.seed
                        ^ (self.scene_index << 32)
                        ^ ((self.next as u64) << 8)
                        ^ u as u64,
                };
                render(
                    &self.world,
                    &self.mips,
                    &self.static_mesh,
                    &dynamic,
                    &shadows,
                    cam,
                    photometry,
                )
            })
            .collect();
        for (view, cam) in views.iter().zip(&cameras) {
            let fractions = box_visibility(view, cam, &boxes);
            for (b, f) in boxes.iter_mut().zip(fractions) {
                b.visibility = b.visibility.max(f);
            }
        }
        // The record is in dataset coordinates: world + (h, h, 0), origin at the map's corner.
        let offset = self.world.dataset_offset();
        let shift = |mut p: Pose| {
            p.translation = add(p.translation, offset);
            p
        };
        for b in &mut boxes {
            b.center = add(b.center, offset);
        }
        let record = SampleRecord {
            timestamp_us: self.start_us
                + (self.next as f64 * self.config.sample_period_s * 1e6).round() as u64,
            lidar_pose: shift(self.lidar_pose),
            cameras: self
                .rig
                .poses()
                .into_iter()
                .map(|body_to_world| CameraFrame {
                    body_to_world: shift(body_to_world),
                    filename: String::new(),
                })
                .collect(),
            boxes,
        };
        self.traffic
            .advance(&self.world, self.config.sample_period_s);
        self.rig.advance(self.config.sample_period_s);
        self.next += 1;
        GeneratedSample { record, views }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn streams_differ_by_purpose_and_index() {
        let a: u64 = stream(1, "world", 0).gen();
        let b: u64 = stream(1, "world", 1).gen();
        let c: u64 = stream(1, "traffic", 0).gen();
        let a2: u64 = stream(1, "world", 0).gen();
        assert_eq!(a, a2);
        assert!(a != b && a != c && b != c);
    }

    #[test]
    fn small_scene_has_vehicles_and_consistent_instances() {
        let mut cfg = SceneConfig::default();
        cfg.rig.width = 160;
        cfg.rig.height = 90;
        cfg.samples = 3;
        cfg.arrival_rate_per_lane = Some(0.15);
        let mut g = SceneGenerator::new(cfg, 7, 0);
        let s0 = g.next_sample();
        let s1 = g.next_sample();
        assert_eq!(s0.views.len(), 4);
        assert!(s0.record.boxes.len() > 5);
        assert_eq!(s1.record.timestamp_us - s0.record.timestamp_us, 500_000);
        // A moving vehicle present in both samples moved by at most 15 m/s · 0.5 s.
        for b in &s1.record.boxes {
            if let Some(a) = s0.record.boxes.iter().find(|a| a.instance == b.instance) {
                let d = (a.center[0] - b.center[0]).hypot(a.center[1] - b.center[1]);
                assert!(d <= 7.5 + 1e-9, "instance {} moved {d}", b.instance);
                assert_eq!(a.class, b.class);
                assert_eq!(a.size, b.size);
            }
        }
        assert!(s0.record.boxes.iter().any(|b| b.visibility > 0.5));

        assert!(s0
            .record
            .boxes
            .iter()
            .all(|b| (0.0..=1.0).contains(&b.visibility)));
    }

    #[test]
    fn boxes_project_onto_their_vehicles() {
        // Records are in dataset coordinates: a fully visible box, moved back into the world,
        // projects (roof centre) onto its own vehicle in the id buffer of some view.
        let mut cfg = SceneConfig::default();
        cfg.rig.width = 640;
        cfg.rig.height = 360;
        cfg.samples = 1;
        cfg.arrival_rate_per_lane = Some(0.12);
        let mut g = SceneGenerator::new(cfg, 11, 0);
        let offset = g.world.dataset_offset();
        let cams = g.cameras();
        let s = g.next_sample();
        let mut checked = 0;
        for b in s.record.boxes.iter().filter(|b| b.visibility >= 0.99) {
            let roof = [
                b.center[0] - offset[0],
                b.center[1] - offset[1],
                b.size[2] * 0.99,
            ];
            let hit = s.views.iter().zip(&cams).any(|(view, cam)| {
                let pc = cam.camera_to_world.inverse().apply(roof);
                cam.intrinsics.project(pc).is_some_and(|(u, v)| {
                    let (c, r) = (u.round(), v.round());
                    c >= 0.0
                        && r >= 0.0
                        && (c as usize) < view.width
                        && (r as usize) < view.height
                        && view.ids[r as usize * view.width + c as usize]
                            == crate::mesh::ObjectKind::Vehicle(b.instance).id()
                })
            });
            assert!(
                hit,
                "instance {} is fully visible but not where its box is",
                b.instance
            );
            checked += 1;
        }
        assert!(checked > 3, "only {checked} fully visible boxes");
    }
}
