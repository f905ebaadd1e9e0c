//! # bhu-eval — BEV evaluation metrics and instance post-processing, framework-free
//!
//! The metrics are FIERY's (Hu et al., ICCV 2021; `wayveai/fiery`, file `fiery/metrics.py`), which
//! PowerBEV and DHD reuse unchanged (PowerBEV's `powerbev/metrics.py` differs from FIERY's only in
//! its licence header and import order):
//!
//! - [`iou`]: the vehicle-class intersection over union, with TP/FP/FN summed over the whole
//!   evaluation set before the ratio is taken (FIERY's `IntersectionOverUnion`, class 1):
//!   `IoU = TP / (TP + FP + FN)`.
//! - [`panoptic`]: panoptic quality with FIERY's temporal consistency (`PanopticMetric` with
//!   `temporally_consistent=True`, `n_classes=2`, `vehicles_id=1`), i.e. "VPQ":
//!   `PQ = Σ_TP IoU / max(TP + FP/2 + FN/2, 1)`, `SQ = Σ_TP IoU / max(TP, 1)`,
//!   `RQ = TP / max(TP + FP/2 + FN/2, 1)`.
//! - [`postprocess`]: PowerBEV's instance post-processing (`powerbev/utils/instance.py`):
//!   centres from the t−1 vehicle probability (threshold + max-pool NMS), grouping of the t0
//!   foreground by backward flow, propagation to later frames by nearest-neighbour flow warping.
//!
//! Every array is a flat C-order slice with an explicit shape. Nothing here panics on any input:
//! bad shapes, negative instance ids and bad parameters come back as [`EvalError`].
//!
//! FIERY reports these numbers ×100 (`evaluate.py`); this crate reports fractions in [0, 1].

pub mod iou;
pub mod panoptic;
pub mod postprocess;

mod hash;

pub use iou::IouAccumulator;
pub use panoptic::{
    FrameCounts, PanopticAccumulator, PanopticCounts, PanopticScores, TemporalMatcher,
};
pub use postprocess::{predict_instances, InstancePrediction, PostprocessConfig};

/// Errors of the metrics and the post-processing. Nothing in this crate panics on bad input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// A flat array does not hold exactly the elements its shape asks for.
    #[error("{what}: {len} values do not fill shape {shape:?} ({expected} expected)")]
    ShapeMismatch {
        what: &'static str,
        len: usize,
        shape: Vec<usize>,
        expected: usize,
    },
    /// A shape's element count overflows `usize`.
    #[error("{what}: shape {shape:?} overflows")]
    ShapeOverflow {
        what: &'static str,
        shape: Vec<usize>,
    },
    /// Prediction and ground truth (or two inputs that must agree) differ in length.
    #[error("{what}: prediction has {pred} values but ground truth has {gt}")]
    LengthMismatch {
        what: &'static str,
        pred: usize,
        gt: usize,
    },
    /// An instance id below 0 (0 is background, ids ≥ 1 are vehicles).
    #[error("{side} has a negative instance id {id} at flat index {index}")]
    NegativeId {
        side: &'static str,
        id: i64,
        index: usize,
    },
    /// The post-processing needs the t−1 and t0 frames at least.
    #[error("instance post-processing needs at least 2 frames (t-1 and t0), got {0}")]
    TooFewFrames(usize),
    /// A parameter outside its domain.
    #[error("invalid parameter {name} = {value}: {why}")]
    InvalidParameter {
        name: &'static str,
        value: String,
        why: &'static str,
    },
}

/// Number of elements of `shape`, checked against `len`.
pub(crate) fn check_shape(
    what: &'static str,
    len: usize,
    shape: &[usize],
) -> Result<usize, EvalError> {
    let expected = shape
        .iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| EvalError::ShapeOverflow {
            what,
            shape: shape.to_vec(),
        })?;
    if expected != len {
        return Err(EvalError::ShapeMismatch {
            what,
            len,
            shape: shape.to_vec(),
            expected,
        });
    }
    Ok(expected)
}

/// The first negative id of `ids`, as an error naming `side`.
pub(crate) fn check_non_negative<T: Copy + Into<i64>>(
    side: &'static str,
    ids: &[T],
) -> Result<(), EvalError> {
    match ids.iter().position(|&v| v.into() < 0) {
        None => Ok(()),
        Some(index) => Err(EvalError::NegativeId {
            side,
            id: ids[index].into(),
            index,
        }),
    }
}
