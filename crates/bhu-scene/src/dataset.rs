//! Generating a whole synthetic dataset in the Air-Co-Pred layout: scenes are generated, rendered,
//! JPEG-encoded and written with [`NuScenesWriter`].

use crate::generate::{SceneConfig, SceneGenerator};
use crate::model::SceneRecord;
use crate::nuscenes::{DatasetError, NuScenesWriter};
use rayon::prelude::*;
use std::path::{Path, PathBuf};

/// Dataset parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct DatasetConfig {
    /// Number of scenes. Default 200 (Air-Co-Pred).
    pub scenes: usize,
    /// Per-scene parameters (samples per scene, rig, resolution).
    pub scene: SceneConfig,
    /// Run seed.
    pub seed: u64,
    /// JPEG quality 1–100. Default 90.
    pub jpeg_quality: u8,
    /// nuScenes version folder. Default `v1.0-trainval`.
    pub version: String,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        DatasetConfig {
            scenes: 200,
            scene: SceneConfig::default(),
            seed: 0,
            jpeg_quality: 90,
            version: "v1.0-trainval".into(),
        }
    }
}

/// What was written.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DatasetStats {
    /// Dataset root.
    pub root: PathBuf,
    /// Scenes written.
    pub scenes: usize,
    /// Samples written.
    pub samples: usize,
    /// Camera images written.
    pub images: usize,
    /// Annotations written.
    pub boxes: usize,
}

/// Encodes an RGB buffer (`[height, width, 3]`) as baseline JPEG with 4:2:0 chroma subsampling
/// (the `jpeg-encoder` crate, AVX2 when the CPU has it).
pub fn encode_jpeg(
    rgb: &[u8],
    width: u32,
    height: u32,
    quality: u8,
) -> Result<Vec<u8>, DatasetError> {
    let too_big = || {
        DatasetError::Invalid(format!(
            "JPEG: {width}×{height} exceeds 65535 pixels per side"
        ))
    };
    let (w, h) = (
        u16::try_from(width).map_err(|_| too_big())?,
        u16::try_from(height).map_err(|_| too_big())?,
    );
    let mut out = Vec::new();
    let mut encoder = jpeg_encoder::Encoder::new(&mut out, quality.clamp(1, 100));
    encoder.set_sampling_factor(jpeg_encoder::SamplingFactor::R_4_2_0);
    encoder
        .encode(rgb, w, h, jpeg_encoder::ColorType::Rgb)
        .map_err(|e| DatasetError::Invalid(format!("JPEG encoding failed: {e}")))?;
    Ok(out)
}

/// Generates `config.scenes` scenes into `root`. `progress(samples_done)` is called after every
/// sample. Scene names are `scene-0001`, …; the last ⌈15 %⌉ are the val split.
pub fn generate_dataset(
    root: &Path,
    config: &DatasetConfig,
    progress: &dyn Fn(usize),
) -> Result<DatasetStats, DatasetError> {
    if config.scenes == 0 || config.scene.samples == 0 {
        return Err(DatasetError::Invalid(
            "need at least one scene and one sample per scene".into(),
        ));
    }
    if config.scene.rig.uav_count == 0
        || config.scene.rig.width < 16
        || config.scene.rig.height < 16
    {
        return Err(DatasetError::Invalid(
            "need at least one UAV and images of at least 16×16 pixels".into(),
        ));
    }
    let mut writer = NuScenesWriter::create(root, &config.version)?;
    let mut stats = DatasetStats {
        root: root.to_path_buf(),
        scenes: 0,
        samples: 0,
        images: 0,
        boxes: 0,
    };
    for scene_index in 0..config.scenes {
        let name = format!("scene-{:04}", scene_index + 1);
        let mut generator =
            SceneGenerator::new(config.scene.clone(), config.seed, scene_index as u64);
        let rigs = generator.rig.cameras.clone();
        for rig in &rigs {
            writer.channel_dir(&rig.channel)?;
        }
        let mut samples = Vec::with_capacity(config.scene.samples.min(1024));
        while !generator.finished() {
            let mut sample = generator.next_sample();
            let files: Vec<String> = rigs
                .iter()
                .map(|r| writer.image_filename(&name, &r.channel, sample.record.timestamp_us))
                .collect();
            sample
                .views
                .par_iter()
                .zip(&files)
                .map(|(view, file)| {
                    let path = root.join(file);
                    let jpeg = encode_jpeg(
                        &view.rgb,
                        view.width as u32,
                        view.height as u32,
                        config.jpeg_quality,
                    )
                    .map_err(|e| {
                        DatasetError::Invalid(format!(
                            "{}: JPEG encoding failed: {e}",
                            path.display()
                        ))
                    })?;
                    std::fs::write(&path, jpeg).map_err(|source| DatasetError::Io {
                        path: path.display().to_string(),
                        source,
                    })
                })
                .collect::<Result<Vec<()>, DatasetError>>()?;
            for (cam, file) in sample.record.cameras.iter_mut().zip(files) {
                cam.filename = file;
            }
            stats.samples += 1;
            stats.images += rigs.len();
            stats.boxes += sample.record.boxes.len();
            samples.push(sample.record);
            progress(stats.samples);
        }
        let record = SceneRecord {
            name,
            description: format!(
                "bhu synthetic traffic: seed {}, {} roads, {} buildings, {} trees, sun elevation {:.0} deg",
                config.seed,
                generator.world.roads.len(),
                generator.world.buildings.len(),
                generator.world.trees.len(),
                generator.world.lighting.sun_dir[2].asin().to_degrees()
            ),
            location: format!("bhu-town-{:04}", scene_index + 1),
            rigs,
            samples,
        };
        writer.add_scene(&record, &generator.world.map_png())?;
        stats.scenes += 1;
    }
    writer.finish()?;
    Ok(stats)
}
