//! The utility table: U_IoU and U_PQ of every (sequence, action), measured with the trained
//! perception model on scenes it never trained on (the dataset's `opt` split), plus what each UAV
//! has onboard at every κ: its real packet bits and importance statistics.
//!
//! On disk (a folder):
//! - `utility.npy`: float64 `[sequence, action, 2]` — (IoU, PQ) over the frames t0 … t+4;
//! - `packet_bits.npy`: float64 `[sequence, uav, κ]` — the bits of UAV u's t0 packet at κ;
//! - `image_features.npy`: float32 `[sequence, uav, feature]` — see [`IMAGE_FEATURES`];
//! - `index.json`: the κ set, the actions (UAVs and κ of each index), the sequences (scene, first
//!   sample, t0 sample token), the perception checkpoint's SHA-256, the shard and the image size.
//!
//! Computation ([`compute`]): fusion is a sum of per-UAV BEV features, so for every sequence each
//! UAV's lifted BEV features are computed once per κ (U·N_κ passes of the image stages) and only
//! fusion + the temporal decoder + post-processing run per action.

pub mod compute;
#[doc(hidden)]
pub mod testing;

use std::path::Path;

use bhu_npy::{NpyArray, NpyData};
use serde::{Deserialize, Serialize};

use crate::action::ActionSpace;
use crate::{io_err, OptError};

/// Names of the image features, per UAV and sequence (what the UAV computes onboard from its own
/// t0 image; never ground truth): the mean of its importance map normalised by the map's
/// maximum, then for every κ the fraction of the importance mass its Top-K selection keeps.
pub const IMAGE_FEATURES: &str = "mean_importance, then kept_importance_fraction per κ";

/// One sequence of the table.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SequenceInfo {
    /// Scene name.
    pub scene: String,
    /// Index of its first sample in the scene (t0 is `start + 2`).
    pub start: usize,
    /// Token of the present sample t0.
    pub t0_token: String,
}

/// What `index.json` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct UtilityIndex {
    /// File format version (1).
    pub version: u32,
    /// U and the κ set.
    pub space: ActionSpace,
    /// The UAVs and κ of every action index, for readers of the table.
    pub actions: Vec<ActionEntry>,
    /// The rows.
    pub sequences: Vec<SequenceInfo>,
    /// Dataset camera index of each UAV slot.
    pub cameras: Vec<usize>,
    /// SHA-256 of the perception weights (hex).
    pub checkpoint_sha256: String,
    /// Image width X, height Y, channels C, bits M of the UAV images.
    pub image: [usize; 4],
    /// Number of image features per UAV.
    pub image_features: usize,
    /// Shard `[i, n]` of the split's sequences this table holds (`[0, 1]` = all).
    pub shard: [usize; 2],
    /// Split the sequences come from.
    pub split: String,
    /// BEV range of the perception model.
    pub range: String,
}

/// One action of the index.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActionEntry {
    /// Selected UAVs.
    pub uavs: Vec<usize>,
    /// κ of each.
    pub kappas: Vec<f64>,
}

impl ActionEntry {
    /// The index entries of every action of `space`, in action order.
    pub fn all(space: &ActionSpace) -> Vec<ActionEntry> {
        space
            .actions()
            .iter()
            .map(|a| ActionEntry {
                uavs: a.uavs.clone(),
                kappas: space.kappas_of(a),
            })
            .collect()
    }
}

/// A utility table in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct UtilityTable {
    /// Everything but the arrays.
    pub index: UtilityIndex,
    /// `[sequence, action, 2]` (IoU, PQ).
    pub values: Vec<f64>,
    /// `[sequence, uav, κ]` bits.
    pub packet_bits: Vec<f64>,
    /// `[sequence, uav, feature]`.
    pub image_features: Vec<f32>,
}

impl UtilityTable {
    /// An empty table for `sequences` rows (values NaN until measured).
    pub fn empty(index: UtilityIndex) -> Self {
        let (s, a, u, k) = (
            index.sequences.len(),
            index.space.len(),
            index.space.uavs,
            index.space.kappas.len(),
        );
        let f = index.image_features;
        Self {
            values: vec![f64::NAN; s * a * 2],
            packet_bits: vec![f64::NAN; s * u * k],
            image_features: vec![f32::NAN; s * u * f],
            index,
        }
    }

    /// Number of sequences.
    pub fn sequences(&self) -> usize {
        self.index.sequences.len()
    }

    /// (IoU, PQ) of a sequence and action.
    pub fn utility(&self, sequence: usize, action: usize) -> (f64, f64) {
        let i = (sequence * self.index.space.len() + action) * 2;
        (self.values[i], self.values[i + 1])
    }

    /// Bits of UAV u's packet at κ level k in a sequence.
    pub fn bits(&self, sequence: usize, uav: usize, level: usize) -> f64 {
        let (u, k) = (self.index.space.uavs, self.index.space.kappas.len());
        self.packet_bits[(sequence * u + uav) * k + level]
    }

    /// The image features of UAV u in a sequence.
    pub fn features(&self, sequence: usize, uav: usize) -> &[f32] {
        let (u, f) = (self.index.space.uavs, self.index.image_features);
        let o = (sequence * u + uav) * f;
        &self.image_features[o..o + f]
    }

    /// Whether every value of a row is measured (finite).
    pub fn row_done(&self, sequence: usize) -> bool {
        let a = self.index.space.len();
        self.values[sequence * a * 2..(sequence + 1) * a * 2]
            .iter()
            .all(|v| v.is_finite())
    }

    /// Checks shapes, ranges and finiteness: utilities in [0, 1], bits > 0, features finite.
    pub fn validate(&self) -> Result<(), OptError> {
        let ix = &self.index;
        let bad = |m: String| Err(OptError::Invalid(format!("utility table: {m}")));
        let space = ActionSpace::new(ix.space.uavs, ix.space.kappas.clone())?;
        if ix.version != 1 {
            return bad(format!("version {} is not supported (1)", ix.version));
        }
        if ix.actions.len() != space.len() {
            return bad(format!(
                "index lists {} actions, {} UAVs × {} κ levels have {}",
                ix.actions.len(),
                space.uavs,
                space.kappas.len(),
                space.len()
            ));
        }
        for (i, e) in ix.actions.iter().enumerate() {
            let a = space.action(i)?;
            if a.uavs != e.uavs || space.kappas_of(&a) != e.kappas {
                return bad(format!("action {i} is {e:?}, expected {a:?}"));
            }
        }
        if ix.cameras.len() != space.uavs {
            return bad(format!(
                "{} cameras for {} UAVs",
                ix.cameras.len(),
                space.uavs
            ));
        }
        let (s, a, u, k, f) = (
            ix.sequences.len(),
            space.len(),
            space.uavs,
            space.kappas.len(),
            ix.image_features,
        );
        if s == 0 {
            return bad("no sequence".into());
        }
        if self.values.len() != s * a * 2
            || self.packet_bits.len() != s * u * k
            || self.image_features.len() != s * u * f
        {
            return bad(format!(
                "arrays do not match {s} sequences × {a} actions × {u} UAVs × {k} κ × {f} features"
            ));
        }
        if let Some(i) = self
            .values
            .iter()
            .position(|v| !(v.is_finite() && (0.0..=1.0).contains(v)))
        {
            return bad(format!(
                "utility {} of sequence {}, action {} is not in [0, 1] (an unfinished shard?)",
                self.values[i],
                i / (2 * a),
                (i / 2) % a
            ));
        }
        if let Some(i) = self
            .packet_bits
            .iter()
            .position(|v| !(v.is_finite() && *v > 0.0))
        {
            return bad(format!("packet bits entry {i} is {}", self.packet_bits[i]));
        }
        if let Some(i) = self.image_features.iter().position(|v| !v.is_finite()) {
            return bad(format!("image feature entry {i} is not finite"));
        }
        Ok(())
    }

    /// Writes the folder (each file atomically).
    pub fn save(&self, dir: &Path) -> Result<(), OptError> {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        let ix = &self.index;
        let (s, a, u, k, f) = (
            ix.sequences.len(),
            ix.space.len(),
            ix.space.uavs,
            ix.space.kappas.len(),
            ix.image_features,
        );
        let write = |name: &str, shape: Vec<usize>, data: NpyData| -> Result<(), OptError> {
            let arr = NpyArray::new(shape, data)?;
            bhu_npy::write_file(dir.join(name), &arr)?;
            Ok(())
        };
        write(
            "utility.npy",
            vec![s, a, 2],
            NpyData::F64(self.values.clone()),
        )?;
        write(
            "packet_bits.npy",
            vec![s, u, k],
            NpyData::F64(self.packet_bits.clone()),
        )?;
        write(
            "image_features.npy",
            vec![s, u, f],
            NpyData::F32(self.image_features.clone()),
        )?;
        let mut text = serde_json::to_string_pretty(ix).map_err(|e| io_err(dir, e))?;
        text.push('\n');
        bhu_npy::write_atomic(dir.join("index.json"), text.as_bytes())?;
        Ok(())
    }

    /// Reads a folder without checking that every row is measured (for resuming).
    pub fn load_partial(dir: &Path) -> Result<Self, OptError> {
        let path = dir.join("index.json");
        let text = std::fs::read_to_string(&path).map_err(|e| io_err(&path, e))?;
        let index: UtilityIndex = serde_json::from_str(&text).map_err(|e| io_err(&path, e))?;
        let space = ActionSpace::new(index.space.uavs, index.space.kappas.clone())?;
        let (s, a, u, k, f) = (
            index.sequences.len(),
            space.len(),
            space.uavs,
            space.kappas.len(),
            index.image_features,
        );
        let read = |name: &str, shape: Vec<usize>| -> Result<NpyData, OptError> {
            let p = dir.join(name);
            let arr = bhu_npy::read_file(&p)?;
            if arr.shape != shape {
                return Err(OptError::Invalid(format!(
                    "{}: shape {:?}, the index needs {shape:?}",
                    p.display(),
                    arr.shape
                )));
            }
            Ok(arr.data)
        };
        let values = match read("utility.npy", vec![s, a, 2])? {
            NpyData::F64(v) => v,
            other => other
                .to_f64()
                .ok_or_else(|| OptError::Invalid("utility.npy must hold real numbers".into()))?,
        };
        let packet_bits = read("packet_bits.npy", vec![s, u, k])?
            .to_f64()
            .ok_or_else(|| OptError::Invalid("packet_bits.npy must hold real numbers".into()))?;
        let image_features = read("image_features.npy", vec![s, u, f])?
            .to_f64()
            .ok_or_else(|| OptError::Invalid("image_features.npy must hold real numbers".into()))?
            .into_iter()
            .map(|v| v as f32)
            .collect();
        Ok(Self {
            index,
            values,
            packet_bits,
            image_features,
        })
    }

    /// Reads and validates a complete table.
    pub fn load(dir: &Path) -> Result<Self, OptError> {
        let t = Self::load_partial(dir)?;
        t.validate().map_err(|e| match e {
            OptError::Invalid(m) => OptError::Invalid(format!("{}: {m}", dir.display())),
            other => other,
        })?;
        Ok(t)
    }

    /// Merges the shards of one split into one table, rows in the split's order: shard i of n
    /// holds sequences i, i+n, i+2n, … of the split. Every shard must come from the same
    /// checkpoint, action space and split, and every shard 0..n must be present once.
    pub fn merge(shards: &[UtilityTable]) -> Result<UtilityTable, OptError> {
        let first = shards
            .first()
            .ok_or_else(|| OptError::Invalid("no shard to merge".into()))?;
        let n = first.index.shard[1];
        if shards.len() != n {
            return Err(OptError::Invalid(format!(
                "{} shards given, the tables say there are {n}",
                shards.len()
            )));
        }
        let mut by_shard: Vec<Option<&UtilityTable>> = vec![None; n];
        for t in shards {
            t.validate()?;
            let ix = &t.index;
            let same = ix.space == first.index.space
                && ix.checkpoint_sha256 == first.index.checkpoint_sha256
                && ix.split == first.index.split
                && ix.cameras == first.index.cameras
                && ix.image == first.index.image
                && ix.image_features == first.index.image_features
                && ix.range == first.index.range
                && ix.shard[1] == n;
            if !same {
                return Err(OptError::Invalid(format!(
                    "shard {}/{} does not match shard {}/{} (checkpoint, actions, split, cameras or image)",
                    ix.shard[0], ix.shard[1], first.index.shard[0], n
                )));
            }
            let slot = by_shard
                .get_mut(ix.shard[0])
                .ok_or_else(|| OptError::Invalid(format!("shard index {} ≥ {n}", ix.shard[0])))?;
            if slot.replace(t).is_some() {
                return Err(OptError::Invalid(format!(
                    "shard {} given twice",
                    ix.shard[0]
                )));
            }
        }
        let parts: Vec<&UtilityTable> = by_shard
            .into_iter()
            .map(|s| s.expect("all present"))
            .collect();
        let total: usize = parts.iter().map(|t| t.sequences()).sum();
        let mut index = first.index.clone();
        index.shard = [0, 1];
        index.sequences.clear();
        let (a, u, k, f) = (
            index.space.len(),
            index.space.uavs,
            index.space.kappas.len(),
            index.image_features,
        );
        let mut out = UtilityTable {
            values: Vec::with_capacity(total * a * 2),
            packet_bits: Vec::with_capacity(total * u * k),
            image_features: Vec::with_capacity(total * u * f),
            index,
        };
        for row in 0..total {
            let (shard, local) = (row % n, row / n);
            let t = parts[shard];
            if local >= t.sequences() {
                return Err(OptError::Invalid(format!(
                    "shard {shard} has {} rows, the split needs row {local} of it",
                    t.sequences()
                )));
            }
            out.index.sequences.push(t.index.sequences[local].clone());
            out.values
                .extend_from_slice(&t.values[local * a * 2..(local + 1) * a * 2]);
            out.packet_bits
                .extend_from_slice(&t.packet_bits[local * u * k..(local + 1) * u * k]);
            out.image_features
                .extend_from_slice(&t.image_features[local * u * f..(local + 1) * u * f]);
        }
        Ok(out)
    }
}

/// Sequences `i, i+n, …` of a list (shard i of n).
pub fn shard_of<T: Clone>(items: &[T], shard: [usize; 2]) -> Vec<T> {
    items
        .iter()
        .skip(shard[0])
        .step_by(shard[1].max(1))
        .cloned()
        .collect()
}

/// Parses `i/n` with 0 ≤ i < n.
pub fn parse_shard(text: &str) -> Result<[usize; 2], OptError> {
    let bad = || OptError::Invalid(format!("--shard must be i/n with 0 ≤ i < n, got {text:?}"));
    let (i, n) = text.split_once('/').ok_or_else(bad)?;
    let (i, n): (usize, usize) = (
        i.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if n == 0 || i >= n {
        return Err(bad());
    }
    Ok([i, n])
}
