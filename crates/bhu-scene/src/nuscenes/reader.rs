//! [`Dataset`]: loads and validates a nuScenes-format dataset (bhu's own or the real
//! Air-Co-Pred / nuScenes tables) and gives scenes, samples, cameras, annotations, splits and
//! PowerBEV-style sequences.
//!
//! Loading reads the 13 tables that the devkit's `NuScenes` class reads (extra fields and extra
//! tables are ignored), then checks:
//! - every token is unique within its table ([`DatasetError::DuplicateToken`]);
//! - every foreign key resolves ([`DatasetError::DanglingToken`] names the table, the referencing
//!   record's token, the field and the missing token; empty strings are nuScenes' "none" where the
//!   schema allows them: `prev`, `next`, `visibility_token`);
//! - every scene's `first_sample_token` / `next` chain covers exactly that scene's samples and ends
//!   at `last_sample_token` ([`DatasetError::BrokenChain`]);
//! - every sample has exactly one key-frame sample_data of each camera channel of the dataset and
//!   of `LIDAR_TOP` ([`DatasetError::MissingChannel`]); sweeps (`is_key_frame` false) are skipped;
//! - every camera's `camera_intrinsic` is a pinhole matrix, and every log is listed by a map
//!   (the devkit's `log_to_map`) ([`DatasetError::InvalidRecord`]);
//! - every value is usable ([`DatasetError::InvalidRecord`] names the table, the token and the
//!   field): the `rotation` of `calibrated_sensor`, `ego_pose` and `sample_annotation` is a
//!   finite, non-zero quaternion, their `translation` is finite, a box `size` is finite and
//!   positive on every axis, a `sample_data` `width` / `height` is at most
//!   [`MAX_IMAGE_SIDE`](super::MAX_IMAGE_SIDE), and a camera key frame's is at least 1.
//!
//! Scenes are kept in name order (byte order of the names, `scene-0001` < `scene-0002`), samples in
//! chain (time) order.

use std::collections::{BTreeMap, HashMap, HashSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::tables::{json_error, *};
use super::{natural_cmp, DatasetError, LIDAR_CHANNEL, MAX_IMAGE_SIDE, SPLITS_FILE};
use crate::geometry::{quat_yaw, Intrinsics, Mat3, Pose};

/// One scene, samples in time order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SceneView {
    /// `scene.token`.
    pub token: String,
    /// `scene.name`.
    pub name: String,
    /// `scene.description`.
    pub description: String,
    /// `log.location` of the scene's log.
    pub location: String,
    /// Sample tokens, in `first_sample_token` / `next` order.
    pub samples: Vec<String>,
}

/// One camera key frame of a sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraView {
    /// Channel (`UAV_1`, `CAM_FRONT`).
    pub channel: String,
    /// `sample_data.token`.
    pub sample_data_token: String,
    /// Image path relative to the dataset root.
    pub filename: String,
    /// Image width, pixels (`sample_data.width`).
    pub width: u32,
    /// Image height, pixels (`sample_data.height`).
    pub height: u32,
    /// `sample_data.timestamp`, µs.
    pub timestamp_us: u64,
    /// Pinhole intrinsics from `calibrated_sensor.camera_intrinsic`, pixels of the original image.
    pub intrinsics: Intrinsics,
    /// Camera → body (`calibrated_sensor` translation / rotation).
    pub sensor_to_body: Pose,
    /// Body → world (this sample_data's `ego_pose`).
    pub body_to_world: Pose,
}

impl CameraView {
    /// Camera → world = body_to_world ∘ sensor_to_body.
    pub fn sensor_to_world(&self) -> Pose {
        self.body_to_world.compose(&self.sensor_to_body)
    }
}

/// One annotated 3D box, in world coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AnnotationView {
    /// `sample_annotation.token`.
    pub token: String,
    /// `instance_token`.
    pub instance_token: String,
    /// Category name of the instance (`vehicle.car`).
    pub category_name: String,
    /// Box centre, metres (world).
    pub translation: [f64; 3],
    /// Box size `[width, length, height]`, metres.
    pub size: [f64; 3],
    /// Box rotation, quaternion `[w, x, y, z]` (world).
    pub rotation: [f64; 4],
    /// nuScenes visibility level 1 … 4 (0–40 %, 40–60 %, 60–80 %, 80–100 % visible); 0 when the
    /// box has no visibility annotation.
    pub visibility_level: u8,
    /// Attribute names (`vehicle.moving`).
    pub attribute_names: Vec<String>,
}

impl AnnotationView {
    /// Heading (rad, about +z) of the box.
    pub fn yaw(&self) -> f64 {
        quat_yaw(self.rotation)
    }
}

/// One key frame with its camera frames and boxes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleView {
    /// `sample.token`.
    pub token: String,
    /// Name of the scene.
    pub scene_name: String,
    /// Position of the sample in its scene (0-based).
    pub index: usize,
    /// `sample.timestamp`, µs.
    pub timestamp_us: u64,
    /// Ego pose of the sample's `LIDAR_TOP` key frame (lidar body → world, full rotation as
    /// stored). The BEV frame keeps only its yaw: see [`SampleView::bev_to_world`].
    pub lidar_pose: Pose,
    /// One entry per camera channel of the dataset, in [`Dataset::camera_channels`] order.
    pub cameras: Vec<CameraView>,
    /// The sample's boxes, in `sample_annotation` table order.
    pub annotations: Vec<AnnotationView>,
}

impl SampleView {
    /// The camera of a channel.
    pub fn camera(&self, channel: &str) -> Option<&CameraView> {
        self.cameras.iter().find(|c| c.channel == channel)
    }

    /// BEV frame → world: the lidar ego pose with only its yaw kept (PowerBEV's "flat ego pose":
    /// translation as stored, rotation `yaw_quat(quat_yaw(lidar rotation))`).
    pub fn bev_to_world(&self) -> Pose {
        super::preprocess::bev_to_world(&self.lidar_pose)
    }
}

/// Which scenes a query covers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Split {
    /// The training scenes.
    Train,
    /// The validation scenes.
    Val,
    /// The optimisation scenes: disjoint from train and val, held out for tuning on scenes the
    /// perception model never trained on (empty in datasets without an `opt` list).
    Opt,
    /// Every scene.
    All,
}

impl Split {
    /// The split's name as parsed and printed: `train`, `val`, `opt` or `all`.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Val => "val",
            Split::Opt => "opt",
            Split::All => "all",
        }
    }
}

impl std::fmt::Display for Split {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Split {
    type Err = DatasetError;
    fn from_str(s: &str) -> Result<Split, DatasetError> {
        match s {
            "train" => Ok(Split::Train),
            "val" => Ok(Split::Val),
            "opt" => Ok(Split::Opt),
            "all" => Ok(Split::All),
            _ => Err(DatasetError::Invalid(format!(
                "unknown split {s:?} (train, val, opt or all)"
            ))),
        }
    }
}

/// Train / val / opt scene names (`splits.json` at the dataset root). The `opt` key may be
/// absent (datasets written before it existed): the opt split is then empty. Other keys are
/// ignored.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Splits {
    /// Training scene names.
    pub train: Vec<String>,
    /// Validation scene names.
    pub val: Vec<String>,
    /// Optimisation scene names (disjoint from train and val; empty by default).
    #[serde(default)]
    pub opt: Vec<String>,
}

impl Splits {
    /// The default rule: scene names sorted, the last ⌈15 %⌉ are val, the rest train
    /// (Air-Co-Pred's 170 / 30 of 200 scenes); no opt scene.
    pub fn default_for(names: &[String]) -> Splits {
        let mut names = names.to_vec();
        names.sort();
        let n_val = (names.len() * 15).div_ceil(100);
        let val = names.split_off(names.len() - n_val);
        Splits {
            train: names,
            val,
            opt: Vec::new(),
        }
    }

    /// Scene names sorted, the last `n_opt` (at most all of them) are opt, and the others are
    /// split into train / val by [`default_for`](Self::default_for)'s rule. `n_opt` 0 gives
    /// `default_for(names)`.
    pub fn with_opt(names: &[String], n_opt: usize) -> Splits {
        let mut names = names.to_vec();
        names.sort();
        let opt = names.split_off(names.len() - n_opt.min(names.len()));
        Splits {
            opt,
            ..Splits::default_for(&names)
        }
    }

    /// Number of opt scenes for a fraction of `scenes` scenes: ⌈fraction · scenes⌉ (computed
    /// with a 1e-9 tolerance, so 0.1 of 30 scenes is 3, not 4), at most `scenes`; 0 when
    /// `fraction` is not positive or not finite.
    pub fn opt_count(scenes: usize, fraction: f64) -> usize {
        if !(fraction.is_finite() && fraction > 0.0) {
            return 0;
        }
        let n = (fraction * scenes as f64 - 1e-9).ceil().max(0.0);
        (n as usize).min(scenes)
    }

    /// Checks that every name is one of `scenes` and that no name is listed twice (within a
    /// split or across train, val and opt).
    pub fn check(&self, scenes: &[String]) -> Result<(), DatasetError> {
        let known: HashSet<&str> = scenes.iter().map(String::as_str).collect();
        let mut seen: HashMap<&str, &str> = HashMap::new();
        for (split, names) in [
            ("train", &self.train),
            ("val", &self.val),
            ("opt", &self.opt),
        ] {
            for n in names {
                if !known.contains(n.as_str()) {
                    return Err(DatasetError::Invalid(format!(
                        "splits: {split} lists unknown scene {n}"
                    )));
                }
                if let Some(first) = seen.insert(n.as_str(), split) {
                    let place = if first == split {
                        format!("in {split}")
                    } else {
                        format!("in {first} and {split}")
                    };
                    return Err(DatasetError::Invalid(format!(
                        "splits: scene {n} is listed twice ({place})"
                    )));
                }
            }
        }
        Ok(())
    }

    /// The scene names of a split (`None` for [`Split::All`], which is every scene).
    pub fn names(&self, split: Split) -> Option<&[String]> {
        match split {
            Split::Train => Some(&self.train),
            Split::Val => Some(&self.val),
            Split::Opt => Some(&self.opt),
            Split::All => None,
        }
    }

    /// Whether a scene belongs to a split.
    pub fn contains(&self, split: Split, scene: &str) -> bool {
        match self.names(split) {
            Some(names) => names.iter().any(|n| n == scene),
            None => true,
        }
    }
}

/// `length` consecutive samples of one scene.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Sequence {
    /// Scene name.
    pub scene: String,
    /// Index of the first sample in the scene.
    pub start: usize,
    /// Sample tokens, in time order.
    pub samples: Vec<String>,
}

/// Counts for `bhu scene info`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetSummary {
    /// Dataset root.
    pub root: String,
    /// Version folder.
    pub version: String,
    /// Number of scenes.
    pub scenes: usize,
    /// Number of samples (key frames).
    pub samples: usize,
    /// Camera channels, in natural order.
    pub cameras: Vec<String>,
    /// Key-frame camera images (samples × cameras).
    pub camera_images: usize,
    /// Number of `sample_data` records (key frames and sweeps, all sensors).
    pub sample_data: usize,
    /// Number of annotated boxes.
    pub boxes: usize,
    /// Number of instances.
    pub instances: usize,
    /// Boxes per category name.
    pub boxes_per_category: BTreeMap<String, usize>,
    /// Boxes per visibility level (`"1"` … `"4"`; `"none"` for unannotated).
    pub boxes_per_visibility: BTreeMap<String, usize>,
    /// Training scenes.
    pub train_scenes: usize,
    /// Validation scenes.
    pub val_scenes: usize,
    /// Optimisation scenes (0 when `splits.json` has no `opt` list).
    #[serde(default)]
    pub opt_scenes: usize,
    /// Whether the splits come from `splits.json` (else: the default rule).
    pub splits_from_file: bool,
}

/// A loaded, validated nuScenes-format dataset.
#[derive(Debug, Clone)]
pub struct Dataset {
    root: PathBuf,
    version: String,
    tables: Tables,
    camera_channels: Vec<String>,
    scenes: Vec<SceneView>,
    samples: Vec<SampleView>,
    sample_index: HashMap<String, usize>,
    splits: Splits,
    splits_from_file: bool,
}

impl Dataset {
    /// Opens `root`, finding the version folder: the subfolder holding `scene.json`
    /// (`v1.0-trainval` preferred, then `v1.0-mini`, then the first in natural order).
    pub fn open(root: &Path) -> Result<Dataset, DatasetError> {
        let version = detect_version(root)?;
        Dataset::open_version(root, &version)
    }

    /// Opens `root/<version>`.
    pub fn open_version(root: &Path, version: &str) -> Result<Dataset, DatasetError> {
        let dir = root.join(version);
        if !dir.is_dir() {
            return Err(DatasetError::MissingFile {
                path: dir.display().to_string(),
            });
        }
        let tables = Tables::load(&dir)?;
        let built = build(&tables)?;
        let names: Vec<String> = built.scenes.iter().map(|s| s.name.clone()).collect();
        let split_path = root.join(SPLITS_FILE);
        let (splits, splits_from_file) = if split_path.is_file() {
            let bytes = std::fs::read(&split_path).map_err(|e| DatasetError::io(&split_path, e))?;
            let s: Splits =
                serde_json::from_slice(&bytes).map_err(|e| json_error(&split_path, &e))?;
            s.check(&names)
                .map_err(|e| DatasetError::Invalid(format!("{}: {e}", split_path.display())))?;
            (s, true)
        } else {
            (Splits::default_for(&names), false)
        };
        let sample_index = built
            .samples
            .iter()
            .enumerate()
            .map(|(i, s)| (s.token.clone(), i))
            .collect();
        Ok(Dataset {
            root: root.to_path_buf(),
            version: version.to_string(),
            tables,
            camera_channels: built.camera_channels,
            scenes: built.scenes,
            samples: built.samples,
            sample_index,
            splits,
            splits_from_file,
        })
    }

    /// Checks the files against the dataset's manifest ([`super::manifest::verify`]): every file
    /// written with the tables is there, unchanged, and every camera image of `sample_data` is
    /// one of them. Without a manifest (a dataset from another tool), only the camera images'
    /// existence is checked. `progress(done, total)` is called as files are hashed.
    pub fn verify_files(
        &self,
        progress: &(dyn Fn(usize, usize) + Sync),
    ) -> Result<super::manifest::ManifestCheck, DatasetError> {
        let required: Vec<&str> = self
            .tables
            .sample_data
            .iter()
            .filter(|sd| sd.fileformat == "jpg")
            .map(|sd| sd.filename.as_str())
            .collect();
        super::manifest::verify(&self.root, &self.version, &required, progress)
    }

    root_and_version!();

    /// The raw tables, as loaded.
    pub fn tables(&self) -> &Tables {
        &self.tables
    }

    /// Camera channels (sensors of modality `camera`), in natural order (`UAV_1`, `UAV_2`, …).
    pub fn camera_channels(&self) -> &[String] {
        &self.camera_channels
    }

    /// Scenes in name order.
    pub fn scenes(&self) -> &[SceneView] {
        &self.scenes
    }

    /// The scene of a name.
    pub fn scene(&self, name: &str) -> Option<&SceneView> {
        self.scenes.iter().find(|s| s.name == name)
    }

    /// All samples, in (scene name, time) order.
    pub fn samples(&self) -> &[SampleView] {
        &self.samples
    }

    /// The sample of a token ([`DatasetError::UnknownSample`] if none).
    pub fn sample(&self, token: &str) -> Result<&SampleView, DatasetError> {
        self.sample_index
            .get(token)
            .map(|&i| &self.samples[i])
            .ok_or_else(|| DatasetError::UnknownSample {
                token: token.to_string(),
            })
    }

    /// Absolute path of a file named relative to the root (`sample_data.filename`).
    pub fn path_of(&self, filename: &str) -> PathBuf {
        self.root.join(filename)
    }

    /// The train / val / opt splits: `splits.json` if present (an absent `opt` key is an empty
    /// opt split), else [`Splits::default_for`] (no opt scene).
    pub fn splits(&self) -> &Splits {
        &self.splits
    }

    /// Whether [`splits`](Self::splits) came from `splits.json`.
    pub fn splits_from_file(&self) -> bool {
        self.splits_from_file
    }

    /// Every run of `length` consecutive samples within one scene of `split`, scenes in name
    /// order, starts every `stride` samples (stride 1 = every start offset, as PowerBEV's
    /// `get_indices`): a scene of n samples gives ⌊(n − length) / stride⌋ + 1 sequences when
    /// n ≥ length, none otherwise. Air-Co-Pred: 40 samples, length 7 → 34 per scene.
    /// [`Split::All`] covers every scene (train, val, opt and unlisted ones).
    pub fn sequences(
        &self,
        split: Split,
        length: usize,
        stride: usize,
    ) -> Result<Vec<Sequence>, DatasetError> {
        if length == 0 || stride == 0 {
            return Err(DatasetError::Invalid(format!(
                "sequences: length ({length}) and stride ({stride}) must be positive"
            )));
        }
        let mut out = Vec::new();
        for scene in &self.scenes {
            if !self.splits.contains(split, &scene.name) || scene.samples.len() < length {
                continue;
            }
            for start in (0..=scene.samples.len() - length).step_by(stride) {
                out.push(Sequence {
                    scene: scene.name.clone(),
                    start,
                    samples: scene.samples[start..start + length].to_vec(),
                });
            }
        }
        Ok(out)
    }

    /// Counts of scenes, samples, images, boxes per category and per visibility level.
    pub fn summary(&self) -> DatasetSummary {
        let mut per_cat = BTreeMap::new();
        let mut per_vis = BTreeMap::new();
        let mut boxes = 0;
        for s in &self.samples {
            for a in &s.annotations {
                boxes += 1;
                *per_cat.entry(a.category_name.clone()).or_insert(0) += 1;
                let k = match a.visibility_level {
                    0 => "none".to_string(),
                    l => l.to_string(),
                };
                *per_vis.entry(k).or_insert(0) += 1;
            }
        }
        DatasetSummary {
            root: self.root.display().to_string(),
            version: self.version.clone(),
            scenes: self.scenes.len(),
            samples: self.samples.len(),
            cameras: self.camera_channels.clone(),
            camera_images: self.samples.len() * self.camera_channels.len(),
            sample_data: self.tables.sample_data.len(),
            boxes,
            instances: self.tables.instance.len(),
            boxes_per_category: per_cat,
            boxes_per_visibility: per_vis,
            train_scenes: self.splits.train.len(),
            val_scenes: self.splits.val.len(),
            opt_scenes: self.splits.opt.len(),
            splits_from_file: self.splits_from_file,
        }
    }
}

fn detect_version(root: &Path) -> Result<String, DatasetError> {
    let rd = std::fs::read_dir(root).map_err(|e| DatasetError::io(root, e))?;
    let mut found: Vec<String> = Vec::new();
    for entry in rd.flatten() {
        let p = entry.path();
        if p.join("scene.json").is_file() {
            if let Some(n) = p.file_name().and_then(|n| n.to_str()) {
                found.push(n.to_string());
            }
        }
    }
    for pref in ["v1.0-trainval", "v1.0-mini"] {
        if found.iter().any(|f| f == pref) {
            return Ok(pref.to_string());
        }
    }
    found.sort_by(|a, b| natural_cmp(a, b));
    found
        .into_iter()
        .next()
        .ok_or_else(|| DatasetError::NoVersion {
            root: root.display().to_string(),
        })
}

struct Built {
    camera_channels: Vec<String>,
    scenes: Vec<SceneView>,
    samples: Vec<SampleView>,
}

/// The row of each token of one table; its name is the target a dangling key names.
struct Index<'a> {
    table: &'static str,
    rows: HashMap<&'a str, usize>,
}

impl std::ops::Index<&str> for Index<'_> {
    type Output = usize;

    fn index(&self, token: &str) -> &usize {
        &self.rows[token]
    }
}

fn index<'a, T>(
    table: &'static str,
    rows: &'a [T],
    tok: impl Fn(&'a T) -> &'a str,
) -> Result<Index<'a>, DatasetError> {
    let mut m = HashMap::with_capacity(rows.len());
    for (i, r) in rows.iter().enumerate() {
        let t = tok(r);
        if m.insert(t, i).is_some() {
            return Err(DatasetError::DuplicateToken {
                table: table.into(),
                token: t.into(),
            });
        }
    }
    Ok(Index { table, rows: m })
}

/// The foreign keys of one row (`token` of `table`), checked one by one.
struct Row<'r> {
    table: &'static str,
    token: &'r str,
}

impl<'r> Row<'r> {
    fn new(table: &'static str, token: &'r str) -> Self {
        Row { table, token }
    }

    /// `field` must hold a token of `target`.
    fn must(&self, field: &str, target: &Index<'_>, value: &str) -> Result<(), DatasetError> {
        self.check(field, target, value, false)
    }

    /// `field` must be empty or hold a token of `target`.
    fn may(&self, field: &str, target: &Index<'_>, value: &str) -> Result<(), DatasetError> {
        self.check(field, target, value, true)
    }

    fn check(
        &self,
        field: &str,
        target: &Index<'_>,
        value: &str,
        optional: bool,
    ) -> Result<(), DatasetError> {
        if (optional && value.is_empty()) || target.rows.contains_key(value) {
            Ok(())
        } else {
            Err(DatasetError::DanglingToken {
                table: self.table.into(),
                token: self.token.into(),
                field: field.into(),
                target: target.table.into(),
                missing: value.into(),
            })
        }
    }
}

/// Validates the tables and builds the views. The checks run in this order and the first failure
/// is the error: unique tokens, values, foreign keys, logs listed by a map, one key frame per
/// sample and channel, then scene by scene (in name order) its chain, and sample by sample its
/// `LIDAR_TOP` and camera key frames, image sizes and intrinsics.
fn build(t: &Tables) -> Result<Built, DatasetError> {
    let ix = Indexes::new(t)?;
    check_values(t)?;
    check_foreign_keys(t, &ix)?;
    check_logs_mapped(t)?;
    let camera_channels = camera_channels(t);
    let links = SampleLinks::new(t, &ix)?;
    let (scenes, samples) = scene_views(t, &ix, &camera_channels, &links)?;
    Ok(Built {
        camera_channels,
        scenes,
        samples,
    })
}

/// Token → row index of the tables that foreign keys point into.
struct Indexes<'a> {
    cat: Index<'a>,
    attr: Index<'a>,
    vis: Index<'a>,
    inst: Index<'a>,
    sensor: Index<'a>,
    cs: Index<'a>,
    ego: Index<'a>,
    log: Index<'a>,
    scene: Index<'a>,
    sample: Index<'a>,
    sd: Index<'a>,
    ann: Index<'a>,
}

impl<'a> Indexes<'a> {
    /// Indexes every table, checking that its tokens are unique (`map` is checked, not kept).
    fn new(t: &'a Tables) -> Result<Indexes<'a>, DatasetError> {
        let ix = Indexes {
            cat: index("category", &t.category, |r| &r.token)?,
            attr: index("attribute", &t.attribute, |r| &r.token)?,
            vis: index("visibility", &t.visibility, |r| &r.token)?,
            inst: index("instance", &t.instance, |r| &r.token)?,
            sensor: index("sensor", &t.sensor, |r| &r.token)?,
            cs: index("calibrated_sensor", &t.calibrated_sensor, |r| &r.token)?,
            ego: index("ego_pose", &t.ego_pose, |r| &r.token)?,
            log: index("log", &t.log, |r| &r.token)?,
            scene: index("scene", &t.scene, |r| &r.token)?,
            sample: index("sample", &t.sample, |r| &r.token)?,
            sd: index("sample_data", &t.sample_data, |r| &r.token)?,
            ann: index("sample_annotation", &t.sample_annotation, |r| &r.token)?,
        };
        index("map", &t.map, |r| &r.token)?;
        Ok(ix)
    }
}

/// Checks that every foreign key of every table resolves, table by table.
fn check_foreign_keys(t: &Tables, ix: &Indexes<'_>) -> Result<(), DatasetError> {
    for r in &t.scene {
        let row = Row::new("scene", &r.token);
        row.must("log_token", &ix.log, &r.log_token)?;
        row.must("first_sample_token", &ix.sample, &r.first_sample_token)?;
        row.must("last_sample_token", &ix.sample, &r.last_sample_token)?;
    }
    for r in &t.sample {
        let row = Row::new("sample", &r.token);
        row.must("scene_token", &ix.scene, &r.scene_token)?;
        row.may("prev", &ix.sample, &r.prev)?;
        row.may("next", &ix.sample, &r.next)?;
    }
    for r in &t.sample_data {
        let row = Row::new("sample_data", &r.token);
        row.must("sample_token", &ix.sample, &r.sample_token)?;
        row.must("ego_pose_token", &ix.ego, &r.ego_pose_token)?;
        row.must(
            "calibrated_sensor_token",
            &ix.cs,
            &r.calibrated_sensor_token,
        )?;
        row.may("prev", &ix.sd, &r.prev)?;
        row.may("next", &ix.sd, &r.next)?;
    }
    for r in &t.calibrated_sensor {
        let row = Row::new("calibrated_sensor", &r.token);
        row.must("sensor_token", &ix.sensor, &r.sensor_token)?;
    }
    for r in &t.sample_annotation {
        let row = Row::new("sample_annotation", &r.token);
        row.must("sample_token", &ix.sample, &r.sample_token)?;
        row.must("instance_token", &ix.inst, &r.instance_token)?;
        row.may("visibility_token", &ix.vis, &r.visibility_token)?;
        for a in &r.attribute_tokens {
            row.must("attribute_tokens", &ix.attr, a)?;
        }
        row.may("prev", &ix.ann, &r.prev)?;
        row.may("next", &ix.ann, &r.next)?;
    }
    for r in &t.instance {
        let row = Row::new("instance", &r.token);
        row.must("category_token", &ix.cat, &r.category_token)?;
        row.must("first_annotation_token", &ix.ann, &r.first_annotation_token)?;
        row.must("last_annotation_token", &ix.ann, &r.last_annotation_token)?;
    }
    for r in &t.map {
        let row = Row::new("map", &r.token);
        for l in &r.log_tokens {
            row.must("log_tokens", &ix.log, l)?;
        }
    }
    Ok(())
}

/// Checks that some map lists every log, as the devkit needs (`log_to_map[log_token]`).
fn check_logs_mapped(t: &Tables) -> Result<(), DatasetError> {
    let mapped: HashSet<&str> = t
        .map
        .iter()
        .flat_map(|m| m.log_tokens.iter().map(String::as_str))
        .collect();
    if let Some(l) = t.log.iter().find(|l| !mapped.contains(l.token.as_str())) {
        return Err(DatasetError::InvalidRecord {
            table: "log".into(),
            token: l.token.clone(),
            reason: "no map lists this log in its log_tokens (the devkit needs one)".into(),
        });
    }
    Ok(())
}

/// The camera channels of the `sensor` table, in natural order, without repeats.
fn camera_channels(t: &Tables) -> Vec<String> {
    let mut camera_channels: Vec<String> = t
        .sensor
        .iter()
        .filter(|s| s.modality == "camera")
        .map(|s| s.channel.clone())
        .collect();
    camera_channels.sort_by(|a, b| natural_cmp(a, b));
    camera_channels.dedup();
    camera_channels
}

/// What links to each sample: its key frames by channel, its annotations, and the sample count
/// of each scene.
struct SampleLinks<'a> {
    /// Per sample: channel → row of its key-frame sample_data.
    keyframes: Vec<HashMap<&'a str, usize>>,
    /// Per sample: rows of its annotations, in table order.
    anns: Vec<Vec<usize>>,
    /// Per scene (table order): how many samples name it.
    samples_per_scene: Vec<usize>,
}

impl<'a> SampleLinks<'a> {
    /// Groups key frames and annotations by sample, checking that no sample has two key frames
    /// of one channel.
    fn new(t: &'a Tables, ix: &Indexes<'a>) -> Result<SampleLinks<'a>, DatasetError> {
        let channel_of_cs = |cs: usize| -> &str {
            let s = ix.sensor[t.calibrated_sensor[cs].sensor_token.as_str()];
            &t.sensor[s].channel
        };
        let mut keyframes: Vec<HashMap<&str, usize>> = vec![HashMap::new(); t.sample.len()];
        for (i, sd) in t.sample_data.iter().enumerate() {
            if !sd.is_key_frame {
                continue;
            }
            let s = ix.sample[sd.sample_token.as_str()];
            let ch = channel_of_cs(ix.cs[sd.calibrated_sensor_token.as_str()]);
            if let Some(prev) = keyframes[s].insert(ch, i) {
                return Err(DatasetError::DuplicateChannel {
                    sample: t.sample[s].token.clone(),
                    channel: ch.into(),
                    first: t.sample_data[prev].token.clone(),
                    second: sd.token.clone(),
                });
            }
        }
        let mut anns: Vec<Vec<usize>> = vec![Vec::new(); t.sample.len()];
        for (i, a) in t.sample_annotation.iter().enumerate() {
            anns[ix.sample[a.sample_token.as_str()]].push(i);
        }
        let mut samples_per_scene: Vec<usize> = vec![0; t.scene.len()];
        for s in &t.sample {
            samples_per_scene[ix.scene[s.scene_token.as_str()]] += 1;
        }
        Ok(SampleLinks {
            keyframes,
            anns,
            samples_per_scene,
        })
    }
}

/// Builds the scene views in name order and their sample views in chain order, scene by scene
/// (each scene's chain is checked before its samples are built).
fn scene_views(
    t: &Tables,
    ix: &Indexes<'_>,
    camera_channels: &[String],
    links: &SampleLinks<'_>,
) -> Result<(Vec<SceneView>, Vec<SampleView>), DatasetError> {
    let mut scene_order: Vec<usize> = (0..t.scene.len()).collect();
    scene_order.sort_by(|&a, &b| t.scene[a].name.cmp(&t.scene[b].name));
    let mut scenes = Vec::with_capacity(t.scene.len());
    let mut samples = Vec::with_capacity(t.sample.len());
    for sc in scene_order {
        let scene = &t.scene[sc];
        let chain = scene_chain(t, ix, scene, links.samples_per_scene[sc])?;
        let location = t.log[ix.log[scene.log_token.as_str()]].location.clone();

        let mut tokens = Vec::with_capacity(chain.len());
        for (index, &s) in chain.iter().enumerate() {
            let sample = sample_view(t, ix, camera_channels, links, scene, index, s)?;
            tokens.push(sample.token.clone());
            samples.push(sample);
        }
        scenes.push(SceneView {
            token: scene.token.clone(),
            name: scene.name.clone(),
            description: scene.description.clone(),
            location,
            samples: tokens,
        });
    }
    Ok((scenes, samples))
}

/// Follows `scene`'s `first_sample_token` / `next` chain, checking that it covers exactly the
/// scene's `n_samples` samples in time order and ends at `last_sample_token`; the sample rows.
fn scene_chain(
    t: &Tables,
    ix: &Indexes<'_>,
    scene: &Scene,
    n_samples: usize,
) -> Result<Vec<usize>, DatasetError> {
    let broken = |reason: String| DatasetError::BrokenChain {
        scene: scene.name.clone(),
        reason,
    };
    let mut chain: Vec<usize> = Vec::new();
    let mut cur = scene.first_sample_token.as_str();
    let mut prev = "";
    while !cur.is_empty() {
        let s = *ix
            .sample
            .rows
            .get(cur)
            .ok_or_else(|| broken(format!("next points to missing sample {cur}")))?;
        let rec = &t.sample[s];
        if rec.scene_token != scene.token {
            return Err(broken(format!(
                "sample {cur} belongs to scene token {}",
                rec.scene_token
            )));
        }
        if rec.prev != prev {
            return Err(broken(format!(
                "sample {cur}: prev is {:?}, expected {prev:?}",
                rec.prev
            )));
        }
        if chain.len() >= n_samples {
            return Err(broken(format!(
                "the chain loops or is longer than the scene's {n_samples} samples"
            )));
        }
        if let Some(&last) = chain.last() {
            if rec.timestamp < t.sample[last].timestamp {
                return Err(broken(format!(
                    "sample {cur} is earlier than the sample before it"
                )));
            }
        }
        chain.push(s);
        prev = cur;
        cur = &rec.next;
    }
    if chain.len() != n_samples {
        return Err(broken(format!(
            "the chain from first_sample_token has {} samples, the scene has {}",
            chain.len(),
            n_samples
        )));
    }
    if prev != scene.last_sample_token {
        return Err(broken(format!(
            "the chain ends at {prev}, last_sample_token is {}",
            scene.last_sample_token
        )));
    }
    Ok(chain)
}

/// Builds the view of sample row `s`, the `index`-th of `scene`, checking that it has a key
/// frame of `LIDAR_TOP` and then of each camera channel.
fn sample_view(
    t: &Tables,
    ix: &Indexes<'_>,
    camera_channels: &[String],
    links: &SampleLinks<'_>,
    scene: &Scene,
    index: usize,
    s: usize,
) -> Result<SampleView, DatasetError> {
    let rec = &t.sample[s];
    let kf = &links.keyframes[s];
    let need = |ch: &str| -> Result<&SampleData, DatasetError> {
        kf.get(ch)
            .map(|&i| &t.sample_data[i])
            .ok_or_else(|| DatasetError::MissingChannel {
                sample: rec.token.clone(),
                channel: ch.into(),
            })
    };
    let lidar_pose = ego_pose_of(t, ix, need(LIDAR_CHANNEL)?);
    let mut cameras = Vec::with_capacity(camera_channels.len());
    for ch in camera_channels {
        cameras.push(camera_view(t, ix, ch, need(ch)?)?);
    }
    let annotations = links.anns[s]
        .iter()
        .map(|&a| annotation_view(t, ix, &t.sample_annotation[a]))
        .collect();
    Ok(SampleView {
        token: rec.token.clone(),
        scene_name: scene.name.clone(),
        index,
        timestamp_us: rec.timestamp,
        lidar_pose,
        cameras,
        annotations,
    })
}

/// The body → world pose of a sample_data's `ego_pose`.
fn ego_pose_of(t: &Tables, ix: &Indexes<'_>, sd: &SampleData) -> Pose {
    let e = &t.ego_pose[ix.ego[sd.ego_pose_token.as_str()]];
    Pose {
        translation: e.translation,
        rotation: e.rotation,
    }
}

/// Builds the view of camera key frame `sd` of channel `ch`, checking its image size and
/// intrinsics.
fn camera_view(
    t: &Tables,
    ix: &Indexes<'_>,
    ch: &str,
    sd: &SampleData,
) -> Result<CameraView, DatasetError> {
    if sd.width == 0 || sd.height == 0 {
        return Err(DatasetError::InvalidRecord {
            table: "sample_data".into(),
            token: sd.token.clone(),
            reason: format!(
                "camera {ch} key frame: width × height {} × {} must be at least 1 × 1 \
                 pixels",
                sd.width, sd.height
            ),
        });
    }
    let cs = &t.calibrated_sensor[ix.cs[sd.calibrated_sensor_token.as_str()]];
    let intrinsics = intrinsics_of(cs)?;
    Ok(CameraView {
        channel: ch.to_string(),
        sample_data_token: sd.token.clone(),
        filename: sd.filename.clone(),
        width: sd.width,
        height: sd.height,
        timestamp_us: sd.timestamp,
        intrinsics,
        sensor_to_body: Pose {
            translation: cs.translation,
            rotation: cs.rotation,
        },
        body_to_world: ego_pose_of(t, ix, sd),
    })
}

/// Builds the view of annotation `a`: category, visibility level and attribute names resolved.
fn annotation_view(t: &Tables, ix: &Indexes<'_>, a: &SampleAnnotation) -> AnnotationView {
    let inst = &t.instance[ix.inst[a.instance_token.as_str()]];
    let category_name = t.category[ix.cat[inst.category_token.as_str()]]
        .name
        .clone();
    let visibility_level = if a.visibility_token.is_empty() {
        0
    } else {
        level_of(&t.visibility[ix.vis[a.visibility_token.as_str()]])
    };
    AnnotationView {
        token: a.token.clone(),
        instance_token: a.instance_token.clone(),
        category_name,
        translation: a.translation,
        size: a.size,
        rotation: a.rotation,
        visibility_level,
        attribute_names: a
            .attribute_tokens
            .iter()
            .map(|x| t.attribute[ix.attr[x.as_str()]].name.clone())
            .collect(),
    }
}

/// Checks the numeric fields of every record (see the module documentation): quaternions, box
/// sizes, translations and image sizes.
fn check_values(t: &Tables) -> Result<(), DatasetError> {
    let bad = |table: &str, token: &str, reason: String| DatasetError::InvalidRecord {
        table: table.into(),
        token: token.into(),
        reason,
    };
    let quat = |table: &str, token: &str, q: &[f64; 4]| {
        let n2: f64 = q.iter().map(|x| x * x).sum();
        if q.iter().all(|x| x.is_finite()) && n2 > 1e-18 {
            Ok(())
        } else {
            Err(bad(
                table,
                token,
                format!("rotation {q:?} must be a finite, non-zero quaternion [w, x, y, z]"),
            ))
        }
    };
    let finite = |table: &str, token: &str, field: &str, v: &[f64]| {
        if v.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(bad(table, token, format!("{field} {v:?} must be finite")))
        }
    };
    for r in &t.calibrated_sensor {
        quat("calibrated_sensor", &r.token, &r.rotation)?;
        finite("calibrated_sensor", &r.token, "translation", &r.translation)?;
    }
    for r in &t.ego_pose {
        quat("ego_pose", &r.token, &r.rotation)?;
        finite("ego_pose", &r.token, "translation", &r.translation)?;
    }
    for r in &t.sample_annotation {
        quat("sample_annotation", &r.token, &r.rotation)?;
        finite("sample_annotation", &r.token, "translation", &r.translation)?;
        if !r.size.iter().all(|x| x.is_finite() && *x > 0.0) {
            return Err(bad(
                "sample_annotation",
                &r.token,
                format!(
                    "size {:?} must be finite and > 0 m on every axis ([width, length, height])",
                    r.size
                ),
            ));
        }
    }
    for r in &t.sample_data {
        for (field, v) in [("width", r.width), ("height", r.height)] {
            if v > MAX_IMAGE_SIDE {
                return Err(bad(
                    "sample_data",
                    &r.token,
                    format!(
                        "{field} {v} pixels exceeds the largest accepted image side, \
                         {MAX_IMAGE_SIDE} (MAX_IMAGE_SIDE)"
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Visibility level 1 … 4 of a visibility record: from its level name (`v0-40` … `v80-100`),
/// else from its token parsed as an integer (nuScenes tokens are `"1"` … `"4"`), else 0.
fn level_of(v: &Visibility) -> u8 {
    match v.level.as_str() {
        "v0-40" => 1,
        "v40-60" => 2,
        "v60-80" => 3,
        "v80-100" => 4,
        _ => v
            .token
            .parse()
            .ok()
            .filter(|l| (1..=4).contains(l))
            .unwrap_or(0),
    }
}

fn intrinsics_of(cs: &CalibratedSensor) -> Result<Intrinsics, DatasetError> {
    let bad = |reason: &str| DatasetError::InvalidRecord {
        table: "calibrated_sensor".into(),
        token: cs.token.clone(),
        reason: reason.into(),
    };
    let k = &cs.camera_intrinsic;
    if k.len() != 3 || k.iter().any(|r| r.len() != 3) {
        return Err(bad("camera_intrinsic must be a 3×3 matrix"));
    }
    let m: Mat3 = [
        [k[0][0], k[0][1], k[0][2]],
        [k[1][0], k[1][1], k[1][2]],
        [k[2][0], k[2][1], k[2][2]],
    ];
    Intrinsics::from_matrix(&m).ok_or_else(|| {
        bad("camera_intrinsic must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0")
    })
}
