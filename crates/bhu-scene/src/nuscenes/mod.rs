//! nuScenes-format datasets in the Air-Co-Pred layout: writer, reader, PowerBEV preprocessing and
//! sequence loading, in pure Rust.
//!
//! # Layout on disk
//!
//! ```text
//! ROOT/
//!   v1.0-trainval/          the 13 nuScenes v1.0 tables, one JSON array per file:
//!     scene.json sample.json sample_data.json calibrated_sensor.json ego_pose.json
//!     sample_annotation.json instance.json category.json attribute.json visibility.json
//!     sensor.json log.json map.json
//!   samples/UAV_k/<scene>__UAV_k__<timestamp_us>.jpg           camera key frames
//!   samples/LIDAR_TOP/<scene>__LIDAR_TOP__<timestamp_us>.pcd.bin   empty (see below)
//!   maps/<scene>.png        one semantic-prior map mask per scene (one `log` per scene)
//!   splits.json             {"train": [...], "val": [...], "opt": [...]} scene names (bhu
//!                           extension; "opt" may be absent: no opt scene)
//!   v1.0-trainval/manifest.json   size and SHA-256 of every other file (bhu extension,
//!                           written last; see [`manifest`])
//! ```
//!
//! # Conventions
//!
//! - Every pose is a nuScenes child → parent transform ([`crate::geometry::Pose`]):
//!   `calibrated_sensor` is sensor → body, `ego_pose` is body → world; quaternions `[w, x, y, z]`;
//!   metres; timestamps in microseconds.
//! - One camera channel per UAV (`UAV_1` … `UAV_n`, modality `camera`), each camera sample_data
//!   has its own `ego_pose`: the pose of that UAV's body at the sample.
//! - bhu's `LIDAR_TOP` is **virtual**: it has no points (its `.pcd.bin` files are empty and every
//!   `num_lidar_pts` is 0). Its sample_data exists only because PowerBEV (and Air-Co-Pred) take the
//!   BEV frame of a sample from the `LIDAR_TOP` ego pose, keeping only its yaw.
//! - Visibility tokens are the strings `"1"` … `"4"` as in nuScenes: PowerBEV parses them with
//!   `int(visibility_token)` to drop fully-occluded vehicles.
//! - Tokens are deterministic: [`token`] hashes a readable key such as `sample/<scene>/<index>`
//!   (FNV-1a 128 plus an avalanche step), so writing the same scenes twice gives byte-identical
//!   tables.
//!
//! # Checking a dataset with the official devkit
//!
//! ```bash
//! cargo run --release -p bhu-scene --example write_tiny_dataset -- /tmp/bhu-tiny
//! pip install nuscenes-devkit
//! python3 reference/check_nuscenes.py /tmp/bhu-tiny
//! ```
//!
//! `reference/check_nuscenes.py` loads the dataset with `nuscenes.nuscenes.NuScenes`, prints table
//! counts and the boxes that `get_sample_data` finds in each camera of each scene's first sample,
//! and checks that every image exists with the size given in `sample_data` (non-zero exit on any
//! failure).
//!
//! # Modules
//!
//! - [`tables`]: serde structs of the nuScenes v1.0 tables.
//! - [`writer`]: [`NuScenesWriter`], from [`crate::model::SceneRecord`]s to tables and files.
//! - [`reader`]: [`Dataset`], loading, validation, indexes, splits and sequences.
//! - [`preprocess`]: PowerBEV's resize / crop (bit-exact with Pillow's `BILINEAR` on the same
//!   decoded pixels), intrinsics update and camera → BEV extrinsics.
//! - [`sequence`]: [`SequenceLoader`], the inputs of one 7-frame sequence with an LRU image cache.
//! - [`manifest`]: the size and hash of every file, and the check that the files belong to the
//!   tables.
//! - [`fixture`]: a tiny hand-made dataset for tests, examples and benches.

/// `root()` and `version()` of the reader and the writer, which both keep the folder they were
/// opened on as `root: PathBuf` and `version: String`.
macro_rules! root_and_version {
    () => {
        /// The dataset root.
        pub fn root(&self) -> &Path {
            &self.root
        }

        /// The version folder name.
        pub fn version(&self) -> &str {
            &self.version
        }
    };
}

pub mod fixture;
pub mod manifest;
pub mod preprocess;
pub mod reader;
pub mod sequence;
pub mod tables;
pub mod writer;

pub use preprocess::{camera_to_bev, Preprocess};
pub use reader::{
    AnnotationView, CameraView, Dataset, DatasetSummary, SampleView, SceneView, Sequence, Split,
    Splits,
};
pub use sequence::{SequenceInputs, SequenceLoader};
pub use tables::Tables;
pub use writer::NuScenesWriter;

/// The default nuScenes version folder written by bhu (Air-Co-Pred uses the same name).
pub const DEFAULT_VERSION: &str = "v1.0-trainval";

/// Channel of the virtual lidar whose ego pose defines each sample's BEV frame.
pub const LIDAR_CHANNEL: &str = "LIDAR_TOP";

/// Name of the split file at the dataset root.
pub const SPLITS_FILE: &str = "splits.json";

/// Largest image width or height, pixels, that the reader accepts in `sample_data` (and the
/// writer writes): 8192, the DCI 8K width, above every camera in nuScenes (1600×900),
/// Air-Co-Pred (1600×900) and bhu's own renders (at most 8192 per side). A larger declared size
/// is a corrupt record, refused before any image-sized allocation.
pub const MAX_IMAGE_SIDE: u32 = 8192;

/// Errors of the nuScenes writer, reader and loaders. Every message names the file, table, token,
/// sample or channel at fault.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// An I/O error on a file or folder.
    #[error("cannot access {path}")]
    Io {
        /// The path.
        path: String,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// A file that must exist does not (a table, an image).
    #[error("{path} does not exist")]
    MissingFile {
        /// The path.
        path: String,
    },
    /// A table file that is not valid JSON or does not match the nuScenes schema.
    #[error("{path}: invalid JSON at line {line}, column {column}: {message}")]
    Json {
        /// The file.
        path: String,
        /// 1-based line of the error.
        line: usize,
        /// 1-based column of the error.
        column: usize,
        /// serde_json's message.
        message: String,
    },
    /// No version folder (a folder holding `scene.json`) under the dataset root.
    #[error("no nuScenes version folder (ROOT/<version>/scene.json) under {root}")]
    NoVersion {
        /// The dataset root.
        root: String,
    },
    /// Two records of one table share a token.
    #[error("{table}: duplicate token {token}")]
    DuplicateToken {
        /// Table name.
        table: String,
        /// The token.
        token: String,
    },
    /// A foreign key that resolves to no record.
    #[error("{table} {token}: {field} refers to a missing {target} token {missing}")]
    DanglingToken {
        /// Table of the referencing record.
        table: String,
        /// Token of the referencing record.
        token: String,
        /// The foreign-key field.
        field: String,
        /// The table the key points into.
        target: String,
        /// The key that resolves to nothing.
        missing: String,
    },
    /// A sample without a key-frame sample_data for one of the dataset's channels.
    #[error("sample {sample}: no key-frame sample_data for channel {channel}")]
    MissingChannel {
        /// Sample token.
        sample: String,
        /// Channel name.
        channel: String,
    },
    /// A sample with two key-frame sample_data of one channel.
    #[error("sample {sample}: two key-frame sample_data for channel {channel}: {first}, {second}")]
    DuplicateChannel {
        /// Sample token.
        sample: String,
        /// Channel name.
        channel: String,
        /// First sample_data token.
        first: String,
        /// Second sample_data token.
        second: String,
    },
    /// A scene whose first_sample_token / next chain is broken.
    #[error("scene {scene}: broken sample chain: {reason}")]
    BrokenChain {
        /// Scene name.
        scene: String,
        /// What is wrong.
        reason: String,
    },
    /// A record with an unusable value (e.g. a camera_intrinsic that is not a pinhole matrix).
    #[error("{table} {token}: {reason}")]
    InvalidRecord {
        /// Table name.
        table: String,
        /// Record token.
        token: String,
        /// What is wrong.
        reason: String,
    },
    /// Writer input that cannot be stored.
    #[error("scene {scene}: {reason}")]
    InvalidScene {
        /// Scene name.
        scene: String,
        /// What is wrong.
        reason: String,
    },
    /// Files that do not match the dataset's manifest (see [`manifest`]).
    #[error("{path}: {reason}")]
    Manifest {
        /// The manifest file.
        path: String,
        /// The first mismatch, naming the file.
        reason: String,
    },
    /// An image file that cannot be decoded, or whose size differs from its sample_data.
    #[error("{path}: {message}")]
    Image {
        /// The image file.
        path: String,
        /// What is wrong.
        message: String,
    },
    /// A sample token that is not in the dataset.
    #[error("unknown sample token {token}")]
    UnknownSample {
        /// The token.
        token: String,
    },
    /// A bad argument (split file content, sequence length, preprocessing parameters, …).
    #[error("{0}")]
    Invalid(String),
}

impl DatasetError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> DatasetError {
        if source.kind() == std::io::ErrorKind::NotFound {
            DatasetError::MissingFile {
                path: path.display().to_string(),
            }
        } else {
            DatasetError::Io {
                path: path.display().to_string(),
                source,
            }
        }
    }
}

/// A deterministic nuScenes token: 32 lowercase hex digits of a 128-bit hash of `key`
/// (e.g. `token("sample/scene-0001/3")`): FNV-1a 128, then a bijective avalanche step (murmur3's
/// `fmix64` on both 64-bit halves, cross-xored) so that keys differing in their last characters
/// do not share token prefixes. Distinct keys collide exactly when their FNV-1a 128 hashes do.
pub fn token(key: &str) -> String {
    let h = fnv1a_128(key.as_bytes());
    let (mut hi, mut lo) = ((h >> 64) as u64, h as u64);
    lo ^= hi;
    lo = fmix64(lo);
    hi ^= lo;
    hi = fmix64(hi);
    lo ^= hi;
    format!("{hi:016x}{lo:016x}")
}

/// FNV-1a, 128-bit.
fn fnv1a_128(bytes: &[u8]) -> u128 {
    const OFFSET: u128 = 0x6c62_272e_07bb_0142_62b8_2175_6295_c58d;
    const PRIME: u128 = 0x0000_0000_0100_0000_0000_0000_0000_013b;
    let mut h = OFFSET;
    for &b in bytes {
        h ^= b as u128;
        h = h.wrapping_mul(PRIME);
    }
    h
}

/// murmur3's 64-bit finaliser (a bijection).
fn fmix64(mut k: u64) -> u64 {
    k ^= k >> 33;
    k = k.wrapping_mul(0xff51_afd7_ed55_8ccd);
    k ^= k >> 33;
    k = k.wrapping_mul(0xc4ce_b9fe_1a85_ec53);
    k ^ (k >> 33)
}

/// Orders channel names naturally: by their non-digit prefix, then by the value of their trailing
/// digits (`UAV_2` < `UAV_10`), then by the whole name.
pub fn natural_cmp(a: &str, b: &str) -> std::cmp::Ordering {
    fn split(s: &str) -> (&str, Option<u64>) {
        let digits = s.bytes().rev().take_while(u8::is_ascii_digit).count();
        let (p, d) = s.split_at(s.len() - digits);
        (p, d.parse().ok())
    }
    let (pa, na) = split(a);
    let (pb, nb) = split(b);
    pa.cmp(pb).then(na.cmp(&nb)).then(a.cmp(b))
}

/// Writes `bytes` to `path` through a temporary file in the same folder, `sync_all` and a rename
/// (`bhu_npy::write_atomic`), so that a reader never sees a half-written file.
pub(crate) fn write_atomic(path: &std::path::Path, bytes: &[u8]) -> Result<(), DatasetError> {
    bhu_npy::write_atomic(path, bytes).map_err(|e| match e {
        bhu_npy::NpyError::Io { path, source } => DatasetError::Io { path, source },
        other => DatasetError::Invalid(other.to_string()),
    })
}

/// Creates a folder and its parents.
pub(crate) fn create_dir_all(path: &std::path::Path) -> Result<(), DatasetError> {
    std::fs::create_dir_all(path).map_err(|source| DatasetError::Io {
        path: path.display().to_string(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_128_known_values() {
        // FNV-1a 128 of "" is the offset basis; of "a" the published test vector.
        assert_eq!(fnv1a_128(b""), 0x6c62272e07bb014262b821756295c58d);
        assert_eq!(fnv1a_128(b"a"), 0xd228cb696f1a8caf78912b704e4a8964);
    }

    #[test]
    fn tokens_are_hex_and_spread() {
        let a = token("sample/scene-0001/1");
        let b = token("sample/scene-0001/2");
        assert_eq!(a.len(), 32);
        assert!(a
            .bytes()
            .all(|c| c.is_ascii_digit() || (b'a'..=b'f').contains(&c)));
        assert_eq!(a, token("sample/scene-0001/1"));
        // The last character changes the leading digits too.
        assert_ne!(a[..8], b[..8]);
        assert_ne!(a[24..], b[24..]);
    }

    #[test]
    fn natural_order() {
        let mut v = vec!["UAV_10", "UAV_2", "LIDAR_TOP", "UAV_1", "CAM_FRONT"];
        v.sort_by(|a, b| natural_cmp(a, b));
        assert_eq!(v, ["CAM_FRONT", "LIDAR_TOP", "UAV_1", "UAV_2", "UAV_10"]);
    }
}
