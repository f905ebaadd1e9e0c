//! A tiny hand-made dataset with known poses and boxes, for tests, examples and benches.
//!
//! [`tiny_scenes`] builds, without any randomness:
//! - scenes `scene-0001`, `scene-0002`, … at location `bhu-town`;
//! - cameras `UAV_1` … `UAV_n` (90° horizontal field of view, principal point at the image
//!   centre), each looking straight down (sensor → body rotation 180° about x: camera x = body x,
//!   camera y = −body y, camera z = −body z) 0.1 m below its body;
//! - UAV c at (±15 m, ±15 m, 50 m) (c = 0: (+15, +15), 1: (−15, +15), 2: (−15, −15), 3:
//!   (+15, −15), then repeating 3 m higher), drifting +0.1 m in x per sample, yaw c·90° + 0.1·s rad
//!   (s = scene index);
//! - the virtual lidar at (5·s, −3·s, 0) with yaw 0.3 + 0.2·s rad;
//! - samples every 0.5 s from 1.7·10¹⁵ µs + s·10⁸ µs;
//! - boxes: instance 0 a moving car (−10 + 2.5·j, 2, 0.75), yaw 0, visibility 0.95 (level 4), in
//!   every sample; instance 1 a parked truck (8, −6, 1.6), yaw π/2, visibility 0.7 (level 3), in
//!   every sample; instance 2 a stopped van (−4, −10, 1), yaw 0.5, visibility 0.5 (level 2), in
//!   samples 2 … 5; instance 3 a moving motorcycle (j, 12, 0.6), yaw 0, visibility 0.2 (level 1),
//!   in every sample except 2 … 4 (a gap); in odd scenes also instance 4, a moving bus
//!   (15, 5 − j, 1.5), yaw −π/2, visibility 0.85 (level 4), in every sample.

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use super::writer::{image_filename, NuScenesWriter};
use super::DatasetError;
use crate::geometry::{Intrinsics, Pose};
use crate::model::{
    CameraFrame, CameraRig, ObjectBox, SampleRecord, SceneRecord, VehicleClass, VehicleState,
};

/// Content of the fixture's camera images.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageStyle {
    /// Smooth per-camera colour gradients with one bright square that moves with the sample.
    Pattern,
    /// Gradients plus strong pseudo-random noise (a hard case for JPEG, for benches).
    Noise,
}

/// Size of the fixture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FixtureOptions {
    /// Number of scenes.
    pub scenes: usize,
    /// Samples per scene.
    pub samples: usize,
    /// Cameras (UAVs).
    pub cameras: usize,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Image content.
    pub style: ImageStyle,
}

impl Default for FixtureOptions {
    /// 2 scenes × 8 samples × 4 cameras of 160×90 pattern images.
    fn default() -> FixtureOptions {
        FixtureOptions {
            scenes: 2,
            samples: 8,
            cameras: 4,
            width: 160,
            height: 90,
            style: ImageStyle::Pattern,
        }
    }
}

/// First timestamp of scene 0, µs.
pub const T0_US: u64 = 1_700_000_000_000_000;

/// The nadir camera mount: sensor → body, 180° about x, 0.1 m below the body.
pub fn nadir_mount() -> Pose {
    Pose {
        translation: [0.0, 0.0, -0.1],
        rotation: [0.0, 1.0, 0.0, 0.0],
    }
}

/// Body → world of UAV `c` at sample `j` of scene `s` (see the module docs).
pub fn uav_pose(s: usize, c: usize, j: usize) -> Pose {
    let corners = [(15.0, 15.0), (-15.0, 15.0), (-15.0, -15.0), (15.0, -15.0)];
    let (x, y) = corners[c % 4];
    let z = 50.0 + 3.0 * (c / 4) as f64;
    let yaw = c as f64 * std::f64::consts::FRAC_PI_2 + 0.1 * s as f64;
    Pose::from_yaw([x + 0.1 * j as f64, y, z], yaw)
}

/// Virtual lidar pose of scene `s` (constant over the scene).
pub fn lidar_pose(s: usize) -> Pose {
    Pose::from_yaw([5.0 * s as f64, -3.0 * s as f64, 0.0], 0.3 + 0.2 * s as f64)
}

/// The boxes of sample `j` of scene `s` (see the module docs).
pub fn boxes(s: usize, j: usize) -> Vec<ObjectBox> {
    let jf = j as f64;
    let mut v = vec![
        ObjectBox {
            instance: 0,
            class: VehicleClass::Car,
            center: [-10.0 + 2.5 * jf, 2.0, 0.75],
            size: [1.8, 4.5, 1.5],
            yaw: 0.0,
            state: VehicleState::Moving,
            visibility: 0.95,
        },
        ObjectBox {
            instance: 1,
            class: VehicleClass::Truck,
            center: [8.0, -6.0, 1.6],
            size: [2.5, 8.0, 3.2],
            yaw: std::f64::consts::FRAC_PI_2,
            state: VehicleState::Parked,
            visibility: 0.7,
        },
    ];
    if (2..=5).contains(&j) {
        v.push(ObjectBox {
            instance: 2,
            class: VehicleClass::Van,
            center: [-4.0, -10.0, 1.0],
            size: [2.0, 5.0, 2.0],
            yaw: 0.5,
            state: VehicleState::Stopped,
            visibility: 0.5,
        });
    }
    if !(2..=4).contains(&j) {
        v.push(ObjectBox {
            instance: 3,
            class: VehicleClass::Motorcycle,
            center: [jf, 12.0, 0.6],
            size: [0.8, 2.2, 1.2],
            yaw: 0.0,
            state: VehicleState::Moving,
            visibility: 0.2,
        });
    }
    if s % 2 == 1 {
        v.push(ObjectBox {
            instance: 4,
            class: VehicleClass::Bus,
            center: [15.0, 5.0 - jf, 1.5],
            size: [2.6, 12.0, 3.0],
            yaw: -std::f64::consts::FRAC_PI_2,
            state: VehicleState::Moving,
            visibility: 0.85,
        });
    }
    v
}

/// The fixture's scenes (image filenames as [`image_filename`] gives them).
pub fn tiny_scenes(o: &FixtureOptions) -> Vec<SceneRecord> {
    (0..o.scenes)
        .map(|s| {
            let name = format!("scene-{:04}", s + 1);
            let rigs: Vec<CameraRig> = (0..o.cameras)
                .map(|c| CameraRig {
                    channel: format!("UAV_{}", c + 1),
                    width: o.width,
                    height: o.height,
                    intrinsics: Intrinsics::from_hfov(o.width, o.height, 90.0),
                    sensor_to_body: nadir_mount(),
                })
                .collect();
            let samples = (0..o.samples)
                .map(|j| {
                    let ts = T0_US + s as u64 * 100_000_000 + j as u64 * 500_000;
                    SampleRecord {
                        timestamp_us: ts,
                        lidar_pose: lidar_pose(s),
                        cameras: rigs
                            .iter()
                            .enumerate()
                            .map(|(c, r)| CameraFrame {
                                body_to_world: uav_pose(s, c, j),
                                filename: image_filename(&name, &r.channel, ts),
                            })
                            .collect(),
                        boxes: boxes(s, j),
                    }
                })
                .collect();
            SceneRecord {
                name,
                description: format!("bhu nuScenes fixture, scene {s}"),
                location: "bhu-town".into(),
                rigs,
                samples,
            }
        })
        .collect()
}

/// The fixture image of scene `s`, camera `c`, sample `j`.
pub fn fixture_image(
    s: usize,
    c: usize,
    j: usize,
    width: u32,
    height: u32,
    style: ImageStyle,
) -> image::RgbImage {
    let base = [
        [200u8, 40, 40],
        [40, 200, 40],
        [40, 40, 200],
        [200, 200, 40],
    ][c % 4];
    let (sq_x, sq_y) = (
        (j as u32 * width / 10) % width.max(1),
        height / 3 + (s as u32 * 7) % (height / 3).max(1),
    );
    let side = (width / 10).max(1);
    let mut seed = 0x9e37_79b9_7f4a_7c15u64 ^ ((s as u64) << 40) ^ ((c as u64) << 20) ^ j as u64;
    image::RgbImage::from_fn(width, height, |x, y| {
        if x >= sq_x && x < sq_x + side && y >= sq_y && y < sq_y + side {
            return image::Rgb([255, 255, 255]);
        }
        let gx = (x * 55 / width.max(1)) as u8;
        let gy = (y * 55 / height.max(1)) as u8;
        let mut px = [
            base[0].saturating_add(gx),
            base[1].saturating_add(gy),
            base[2].saturating_add(gx / 2 + gy / 2),
        ];
        if style == ImageStyle::Noise {
            for v in &mut px {
                // xorshift64*
                seed ^= seed >> 12;
                seed ^= seed << 25;
                seed ^= seed >> 27;
                let r = (seed.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 56) as u8;
                *v = v.wrapping_add(r / 2).wrapping_sub(64);
            }
        }
        image::Rgb(px)
    })
}

/// JPEG bytes (quality 90) of an RGB image.
pub fn encode_jpeg(img: &image::RgbImage) -> Vec<u8> {
    let mut out = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90)
        .encode(
            img.as_raw(),
            img.width(),
            img.height(),
            image::ColorType::Rgb8,
        )
        .expect("JPEG encoding to memory");
    out
}

/// A 100×100 grey PNG map mask: a cross of "drivable" (255) roads on 0.
pub fn map_png() -> Vec<u8> {
    let img = image::GrayImage::from_fn(100, 100, |x, y| {
        image::Luma([if (40..60).contains(&x) || (40..60).contains(&y) {
            255
        } else {
            0
        }])
    });
    let mut out = Vec::new();
    image::DynamicImage::ImageLuma8(img)
        .write_to(
            &mut std::io::Cursor::new(&mut out),
            image::ImageOutputFormat::Png,
        )
        .expect("PNG encoding to memory");
    out
}

/// Writes `scenes` as a dataset at `root/<version>`: every camera image (JPEG, fixture content),
/// the map masks, the tables and `splits.json`. Returns the table folder.
pub fn write_dataset(
    root: &Path,
    version: &str,
    scenes: &[SceneRecord],
    style: ImageStyle,
) -> Result<PathBuf, DatasetError> {
    let mut w = NuScenesWriter::create(root, version)?;
    let map = map_png();
    for (s, scene) in scenes.iter().enumerate() {
        for rig in &scene.rigs {
            w.channel_dir(&rig.channel)?;
        }
        let jobs: Vec<(usize, usize, &str, u32, u32)> = scene
            .samples
            .iter()
            .enumerate()
            .flat_map(|(j, smp)| {
                smp.cameras.iter().enumerate().map(move |(c, cam)| {
                    let r = &scene.rigs[c];
                    (j, c, cam.filename.as_str(), r.width, r.height)
                })
            })
            .collect();
        jobs.par_iter().try_for_each(|&(j, c, f, wd, ht)| {
            let bytes = encode_jpeg(&fixture_image(s, c, j, wd, ht, style));
            super::write_atomic(&root.join(f), &bytes)
        })?;
        w.add_scene(scene, &map)?;
    }
    w.finish()
}

/// Writes the default fixture ([`FixtureOptions::default`]) to `root/v1.0-trainval` and returns
/// its scenes.
pub fn write_tiny_dataset(root: &Path) -> Result<Vec<SceneRecord>, DatasetError> {
    let o = FixtureOptions::default();
    let scenes = tiny_scenes(&o);
    write_dataset(root, super::DEFAULT_VERSION, &scenes, o.style)?;
    Ok(scenes)
}
