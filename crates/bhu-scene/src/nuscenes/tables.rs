//! serde structs of the nuScenes v1.0 tables (`docs/schema_nuscenes.md` of nuscenes-devkit).
//!
//! Field names and JSON types are those of nuScenes v1.0. Reading tolerates extra fields (they are
//! ignored) so that the real nuScenes / Air-Co-Pred tables load; the optional fields of some
//! releases (`category.index`) are `Option`s. An empty string is nuScenes' "no token" (`prev` of a
//! first record, `visibility_token` of an unannotated box).
//!
//! Units: translations in metres, quaternions `[w, x, y, z]`, timestamps in microseconds (Unix
//! time in real nuScenes), image sizes in pixels.

use serde::{Deserialize, Serialize};
use std::path::Path;

use super::DatasetError;

/// `scene`: a sequence of key frames from one log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scene {
    /// Unique record identifier.
    pub token: String,
    /// Short identifier (`scene-0001`).
    pub name: String,
    /// Longer description.
    pub description: String,
    /// Foreign key → `log`.
    pub log_token: String,
    /// Number of samples in the scene.
    pub nbr_samples: u32,
    /// Foreign key → `sample`: the first sample.
    pub first_sample_token: String,
    /// Foreign key → `sample`: the last sample.
    pub last_sample_token: String,
}

/// `sample`: an annotated key frame (2 Hz).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// Unique record identifier.
    pub token: String,
    /// Time stamp, µs.
    pub timestamp: u64,
    /// Foreign key → `scene`.
    pub scene_token: String,
    /// Foreign key → `sample`: the next sample of the scene, `""` at its end.
    pub next: String,
    /// Foreign key → `sample`: the previous sample of the scene, `""` at its start.
    pub prev: String,
}

/// `sample_data`: one sensor record (image, point cloud) at one time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleData {
    /// Unique record identifier.
    pub token: String,
    /// Foreign key → `sample` (for sweeps: the sample that follows closest in time).
    pub sample_token: String,
    /// Foreign key → `ego_pose`.
    pub ego_pose_token: String,
    /// Foreign key → `calibrated_sensor`.
    pub calibrated_sensor_token: String,
    /// Time stamp, µs.
    pub timestamp: u64,
    /// Data file format (`jpg`, `pcd`).
    pub fileformat: String,
    /// True for key frames, false for intermediate sweeps.
    pub is_key_frame: bool,
    /// Image height in pixels (0 for non-images).
    pub height: u32,
    /// Image width in pixels (0 for non-images).
    pub width: u32,
    /// Data file path relative to the dataset root.
    pub filename: String,
    /// Foreign key → `sample_data`: previous record of the same sensor, `""` at the start.
    pub prev: String,
    /// Foreign key → `sample_data`: next record of the same sensor, `""` at the end.
    pub next: String,
}

/// `calibrated_sensor`: one sensor as mounted on one vehicle (here: one UAV of one scene).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibratedSensor {
    /// Unique record identifier.
    pub token: String,
    /// Foreign key → `sensor`.
    pub sensor_token: String,
    /// Sensor → body translation, metres.
    pub translation: [f64; 3],
    /// Sensor → body rotation, quaternion `[w, x, y, z]`.
    pub rotation: [f64; 4],
    /// Pinhole matrix K (3×3, pixels) for cameras; empty for other sensors.
    #[serde(default)]
    pub camera_intrinsic: Vec<Vec<f64>>,
}

/// `ego_pose`: the body → world pose of a vehicle (here: a UAV, or the virtual lidar) at a time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EgoPose {
    /// Unique record identifier.
    pub token: String,
    /// Time stamp, µs.
    pub timestamp: u64,
    /// Body → world rotation, quaternion `[w, x, y, z]`.
    pub rotation: [f64; 4],
    /// Body → world translation, metres.
    pub translation: [f64; 3],
}

/// `sample_annotation`: one 3D box of one instance at one sample, in world coordinates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleAnnotation {
    /// Unique record identifier.
    pub token: String,
    /// Foreign key → `sample`.
    pub sample_token: String,
    /// Foreign key → `instance`.
    pub instance_token: String,
    /// Foreign key → `visibility` (`"1"` … `"4"`), `""` if not annotated.
    pub visibility_token: String,
    /// Foreign keys → `attribute`.
    #[serde(default)]
    pub attribute_tokens: Vec<String>,
    /// Box centre, metres.
    pub translation: [f64; 3],
    /// Box size `[width, length, height]`, metres.
    pub size: [f64; 3],
    /// Box orientation, quaternion `[w, x, y, z]`.
    pub rotation: [f64; 4],
    /// Foreign key → `sample_annotation`: previous box of the instance, `""` for the first.
    pub prev: String,
    /// Foreign key → `sample_annotation`: next box of the instance, `""` for the last.
    pub next: String,
    /// Lidar points inside the box (always 0 in bhu: its lidar is virtual).
    pub num_lidar_pts: i64,
    /// Radar points inside the box (always 0 in bhu).
    pub num_radar_pts: i64,
}

/// `instance`: one object, annotated over several samples of one scene.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Instance {
    /// Unique record identifier.
    pub token: String,
    /// Foreign key → `category`.
    pub category_token: String,
    /// Number of annotations of the instance.
    pub nbr_annotations: u32,
    /// Foreign key → `sample_annotation`: the first one.
    pub first_annotation_token: String,
    /// Foreign key → `sample_annotation`: the last one.
    pub last_annotation_token: String,
}

/// `category`: an object class (`vehicle.car`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Category {
    /// Unique record identifier.
    pub token: String,
    /// Category name; subcategories after dots.
    pub name: String,
    /// Description.
    pub description: String,
    /// nuScenes-lidarseg label index (only in releases with lidarseg; bhu writes none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub index: Option<u32>,
}

/// `attribute`: a property of an instance that may change over time (`vehicle.moving`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attribute {
    /// Unique record identifier.
    pub token: String,
    /// Attribute name.
    pub name: String,
    /// Description.
    pub description: String,
}

/// `visibility`: a visible-fraction bin; tokens `"1"` … `"4"`, levels `v0-40` … `v80-100`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Visibility {
    /// Unique record identifier (`"1"` … `"4"` in nuScenes).
    pub token: String,
    /// Level name (`v0-40`, `v40-60`, `v60-80`, `v80-100`).
    pub level: String,
    /// Description.
    pub description: String,
}

/// `sensor`: a sensor type / channel.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sensor {
    /// Unique record identifier.
    pub token: String,
    /// Channel name (`UAV_1`, `LIDAR_TOP`, `CAM_FRONT`).
    pub channel: String,
    /// `camera`, `lidar` or `radar`.
    pub modality: String,
}

/// `log`: the recording a scene comes from (one per scene in bhu).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Log {
    /// Unique record identifier.
    pub token: String,
    /// Log file name.
    pub logfile: String,
    /// Vehicle name.
    pub vehicle: String,
    /// Date `YYYY-MM-DD`.
    pub date_captured: String,
    /// Area / map name.
    pub location: String,
}

/// `map`: a semantic-prior map mask (PNG) shared by some logs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Map {
    /// Unique record identifier.
    pub token: String,
    /// Foreign keys → `log`.
    pub log_tokens: Vec<String>,
    /// Map category (`semantic_prior`).
    pub category: String,
    /// PNG file path relative to the dataset root.
    pub filename: String,
}

/// All 13 tables that the devkit's `NuScenes` class loads, in the records' file order.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Tables {
    /// `category.json`.
    pub category: Vec<Category>,
    /// `attribute.json`.
    pub attribute: Vec<Attribute>,
    /// `visibility.json`.
    pub visibility: Vec<Visibility>,
    /// `instance.json`.
    pub instance: Vec<Instance>,
    /// `sensor.json`.
    pub sensor: Vec<Sensor>,
    /// `calibrated_sensor.json`.
    pub calibrated_sensor: Vec<CalibratedSensor>,
    /// `ego_pose.json`.
    pub ego_pose: Vec<EgoPose>,
    /// `log.json`.
    pub log: Vec<Log>,
    /// `scene.json`.
    pub scene: Vec<Scene>,
    /// `sample.json`.
    pub sample: Vec<Sample>,
    /// `sample_data.json`.
    pub sample_data: Vec<SampleData>,
    /// `sample_annotation.json`.
    pub sample_annotation: Vec<SampleAnnotation>,
    /// `map.json`.
    pub map: Vec<Map>,
}

impl Tables {
    /// The table names (file stems), in the devkit's loading order.
    pub const NAMES: [&'static str; 13] = [
        "category",
        "attribute",
        "visibility",
        "instance",
        "sensor",
        "calibrated_sensor",
        "ego_pose",
        "log",
        "scene",
        "sample",
        "sample_data",
        "sample_annotation",
        "map",
    ];

    /// Loads the 13 tables from `dir/<name>.json`. A missing file gives
    /// [`DatasetError::MissingFile`], malformed JSON or a schema mismatch [`DatasetError::Json`]
    /// with the file, line and column.
    pub fn load(dir: &Path) -> Result<Tables, DatasetError> {
        Ok(Tables {
            category: load_table(dir, "category")?,
            attribute: load_table(dir, "attribute")?,
            visibility: load_table(dir, "visibility")?,
            instance: load_table(dir, "instance")?,
            sensor: load_table(dir, "sensor")?,
            calibrated_sensor: load_table(dir, "calibrated_sensor")?,
            ego_pose: load_table(dir, "ego_pose")?,
            log: load_table(dir, "log")?,
            scene: load_table(dir, "scene")?,
            sample: load_table(dir, "sample")?,
            sample_data: load_table(dir, "sample_data")?,
            sample_annotation: load_table(dir, "sample_annotation")?,
            map: load_table(dir, "map")?,
        })
    }

    /// The JSON text of each table, in [`Tables::NAMES`] order (pretty-printed, 2-space indent;
    /// floats in shortest round-trip form, so reading gives back the same bits).
    pub fn to_json(&self) -> Vec<(&'static str, Vec<u8>)> {
        fn j<T: Serialize>(v: &T) -> Vec<u8> {
            let mut b = serde_json::to_vec_pretty(v).expect("tables serialise");
            b.push(b'\n');
            b
        }
        vec![
            ("category", j(&self.category)),
            ("attribute", j(&self.attribute)),
            ("visibility", j(&self.visibility)),
            ("instance", j(&self.instance)),
            ("sensor", j(&self.sensor)),
            ("calibrated_sensor", j(&self.calibrated_sensor)),
            ("ego_pose", j(&self.ego_pose)),
            ("log", j(&self.log)),
            ("scene", j(&self.scene)),
            ("sample", j(&self.sample)),
            ("sample_data", j(&self.sample_data)),
            ("sample_annotation", j(&self.sample_annotation)),
            ("map", j(&self.map)),
        ]
    }
}

/// Loads one table file `dir/<name>.json` (a JSON array of records).
pub fn load_table<T: serde::de::DeserializeOwned>(
    dir: &Path,
    name: &str,
) -> Result<Vec<T>, DatasetError> {
    let path = dir.join(format!("{name}.json"));
    let bytes = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
    serde_json::from_slice(&bytes).map_err(|e| json_error(&path, &e))
}

/// A [`DatasetError::Json`] naming the file, line and column of a serde_json error.
pub(crate) fn json_error(path: &Path, e: &serde_json::Error) -> DatasetError {
    let message = e.to_string();
    let suffix = format!(" at line {} column {}", e.line(), e.column());
    DatasetError::Json {
        path: path.display().to_string(),
        line: e.line(),
        column: e.column(),
        message: message
            .strip_suffix(&suffix)
            .unwrap_or(&message)
            .to_string(),
    }
}
