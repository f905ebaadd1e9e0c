//! Generating a whole synthetic dataset in the Air-Co-Pred layout: scenes are generated, rendered,
//! JPEG-encoded and written with [`NuScenesWriter`].

use crate::generate::{SceneConfig, SceneGenerator};
use crate::model::SceneRecord;
use crate::nuscenes::manifest::FileEntry;
use crate::nuscenes::{DatasetError, NuScenesWriter, Splits};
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
    /// Fraction of the scenes, in [0, 1), that form the `opt` split: the last ⌈F · scenes⌉
    /// (see [`generated_splits`]). Default 0 (no opt scene, train / val as before).
    pub opt_fraction: f64,
}

impl Default for DatasetConfig {
    fn default() -> Self {
        DatasetConfig {
            scenes: 200,
            scene: SceneConfig::default(),
            seed: 0,
            jpeg_quality: 90,
            version: "v1.0-trainval".into(),
            opt_fraction: 0.0,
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

/// Name of the generated scene of 0-based index `index`: `scene-0001`, `scene-0002`, ….
pub fn scene_name(index: usize) -> String {
    format!("scene-{:04}", index + 1)
}

/// The splits of a generated dataset of `scenes` scenes ([`scene_name`]s): the last
/// ⌈`opt_fraction` · scenes⌉ ([`Splits::opt_count`]) are opt, and of the others the last ⌈15 %⌉
/// are val and the rest train ([`Splits::with_opt`]). With `opt_fraction` 0 this is
/// [`Splits::default_for`]. Fails if `opt_fraction` is not in [0, 1), or if it is positive and
/// leaves no train scene.
pub fn generated_splits(scenes: usize, opt_fraction: f64) -> Result<Splits, DatasetError> {
    if !(0.0..1.0).contains(&opt_fraction) {
        return Err(DatasetError::Invalid(format!(
            "opt fraction {opt_fraction} must be in [0, 1)"
        )));
    }
    let names: Vec<String> = (0..scenes).map(scene_name).collect();
    let n_opt = Splits::opt_count(scenes, opt_fraction);
    let splits = Splits::with_opt(&names, n_opt);
    if n_opt > 0 && splits.train.is_empty() {
        return Err(DatasetError::Invalid(format!(
            "opt fraction {opt_fraction} leaves no train scene: of {scenes} scenes, {} are opt and {} val",
            splits.opt.len(),
            splits.val.len()
        )));
    }
    Ok(splits)
}

/// Generates `config.scenes` scenes into `root`. `progress(samples_done)` is called after every
/// sample. Scene names are `scene-0001`, …; the splits are [`generated_splits`] (by default the
/// last ⌈15 %⌉ are val, the rest train, no opt scene). Bad parameters (including the opt
/// fraction) fail before anything is written.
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
    let splits = generated_splits(config.scenes, config.opt_fraction)?;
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
        let name = scene_name(scene_index);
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
            let written: Vec<FileEntry> = sample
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
                    std::fs::write(&path, &jpeg).map_err(|source| DatasetError::Io {
                        path: path.display().to_string(),
                        source,
                    })?;
                    Ok(FileEntry::of(&jpeg))
                })
                .collect::<Result<_, DatasetError>>()?;
            for (file, entry) in files.iter().zip(written) {
                writer.record_file(file, entry);
            }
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
    writer.set_splits(splits.train, splits.val);
    writer.set_opt_scenes(splits.opt);
    writer.finish()?;
    Ok(stats)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nuscenes::{Dataset, Split};

    fn small(opt_fraction: f64) -> DatasetConfig {
        let mut config = DatasetConfig {
            scenes: 3,
            opt_fraction,
            ..Default::default()
        };
        config.scene.samples = 2;
        config.scene.rig.uav_count = 1;
        config.scene.rig.width = 32;
        config.scene.rig.height = 18;
        config
    }

    #[test]
    fn opt_fraction_makes_the_last_scenes_opt() {
        let dir = tempfile::tempdir().unwrap();
        generate_dataset(dir.path(), &small(0.33), &|_| {}).unwrap();
        let ds = Dataset::open(dir.path()).unwrap();
        let s = ds.splits();
        assert_eq!(s.train, ["scene-0001"]);
        assert_eq!(s.val, ["scene-0002"]);
        assert_eq!(s.opt, ["scene-0003"]);
        let seqs = ds.sequences(Split::Opt, 2, 1).unwrap();
        assert_eq!(seqs.len(), 1);
        assert_eq!(seqs[0].scene, "scene-0003");
    }

    #[test]
    fn bad_opt_fraction_writes_nothing() {
        let dir = tempfile::tempdir().unwrap();
        for f in [1.0, -0.5, 0.34] {
            let root = dir.path().join("ds");
            assert!(generate_dataset(&root, &small(f), &|_| {}).is_err(), "{f}");
            assert!(!root.exists(), "{f}");
        }
    }
}
