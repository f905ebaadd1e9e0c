//! Temporally consistent panoptic quality (FIERY's "VPQ") over instance maps.
//!
//! Semantics of FIERY's `PanopticMetric(n_classes=2, temporally_consistent=True, vehicles_id=1)`
//! (`fiery/metrics.py`, methods `update`, `panoptic_metrics`, `combine_mask`, `compute`),
//! reproduced exactly for instance maps where 0 is background and every id ≥ 1 is one vehicle:
//!
//! **Segments of one frame.** `combine_mask` makes one "stuff" segment of all background pixels
//! (class 0) and one "thing" segment per instance id ≥ 1 (class 1, vehicles). The semantic
//! vehicle class itself never appears as a segment (every vehicle pixel belongs to an instance),
//! and there are no void pixels because the semantic map is derived as `id > 0`.
//!
//! **Matching.** For target segment g and predicted segment p, with pixel sets G and P,
//!
//! ```text
//! IoU(g, p) = |G ∩ P| / |G ∪ P|,    match ⇔ IoU(g, p) > 0.5  and  class(g) = class(p).
//! ```
//!
//! FIERY computes `(inter + 1e-9) / (union + 1e-9)` in float32 and tests `> 0.5`. In float32 the
//! 1e-9 vanishes against any integer ≥ 1, so its test is exactly `2·|G ∩ P| > |G ∪ P|` for
//! frames of fewer than 2²⁴ pixels (the quotient of two exact integers is correctly rounded and
//! cannot round down onto 0.5 while `|G ∪ P| < 2²⁴`). This crate uses that integer test, so an IoU
//! of exactly 0.5 is *not* a match (it would be with the 1e-9 in float64). Matches are unique on
//! both sides, because IoU > 0.5 with two disjoint segments is impossible.
//!
//! **Counting, per frame t of a sequence**, with `M_s` the sequence's persistent map
//! `target id → pred id` (FIERY's `unique_id_mapping`, empty at the sequence start):
//!
//! - every matched pair (g, p) of the vehicle class:
//!   if `M_s[g]` exists and `M_s[g] ≠ p`: `FN += 1, FP += 1` (an identity switch);
//!   otherwise `TP += 1, Σ IoU += IoU(g, p)`; in both cases `M_s[g] ← p`;
//! - every matched background pair: background `TP += 1, Σ IoU += IoU` (no temporal check);
//! - every target instance present in frame t and matched to no prediction: `FN += 1`;
//! - every predicted instance present in frame t and matched to no target: `FP += 1`.
//!
//! Background never gets FP or FN (FIERY's unmatched loops start at the first thing id), and only
//! the target side of `M_s` is checked: one prediction id may follow different targets over time
//! without penalty.
//!
//! **Scores** (FIERY's `compute`), for the vehicle class:
//!
//! ```text
//! D = max(TP + FP/2 + FN/2, 1),   PQ = Σ IoU / D,   SQ = Σ IoU / max(TP, 1),   RQ = TP / D.
//! ```
//!
//! **Deviations, all numerically harmless.** IoU values are exact float64 quotients `inter/union`
//! and are summed in float64 in a fixed order (matches sorted by target id within a frame); FIERY
//! sums float32 values (≈1e-7 relative error). FIERY asserts that the ground truth of a batch has
//! a background pixel; this crate has no such requirement. Ids may be any non-negative integers,
//! not consecutive and as large as `i64::MAX`: the confusion counts are sparse (a hash map over
//! run-length-compressed (target, pred) pairs), so a frame costs O(pixels + distinct pairs),
//! never O(ids²).

use crate::hash::FxHashMap;
use crate::EvalError;
use std::ops::{Add, AddAssign};

/// Panoptic counts of one class: `tp`, `fp`, `fn_` segment counts and `iou_sum = Σ_TP IoU`.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PanopticCounts {
    pub tp: u64,
    pub fp: u64,
    pub fn_: u64,
    /// Sum of the IoUs of the true positives.
    pub iou_sum: f64,
}

impl Add for PanopticCounts {
    type Output = PanopticCounts;
    fn add(self, o: PanopticCounts) -> PanopticCounts {
        PanopticCounts {
            tp: self.tp + o.tp,
            fp: self.fp + o.fp,
            fn_: self.fn_ + o.fn_,
            iou_sum: self.iou_sum + o.iou_sum,
        }
    }
}

impl AddAssign for PanopticCounts {
    fn add_assign(&mut self, o: PanopticCounts) {
        *self = *self + o;
    }
}

impl PanopticCounts {
    /// `TP + FP/2 + FN/2` (FIERY's reported `denominator`; 0 means nothing was detected).
    pub fn denominator(&self) -> f64 {
        self.tp as f64 + self.fp as f64 / 2.0 + self.fn_ as f64 / 2.0
    }

    /// PQ, SQ and RQ from these counts (FIERY's `compute`).
    ///
    /// eq. `Recognition Quality`: PQ = SQ × RQ with SQ = Σ_TP IoU / |TP| and
    /// RQ = |TP| / (|TP| + ½|FP| + ½|FN|). bhu computes PQ = Σ_TP IoU / D directly, which is the
    /// same product. The max(·, 1) guards make an empty set score 0 (FIERY's choice; the paper
    /// leaves 0/0 open).
    pub fn scores(&self) -> PanopticScores {
        let raw = self.denominator();
        let d = raw.max(1.0);
        PanopticScores {
            pq: self.iou_sum / d,
            sq: self.iou_sum / (self.tp as f64).max(1.0),
            rq: self.tp as f64 / d,
            denominator: raw,
        }
    }
}

/// `PQ = ΣIoU / max(D, 1)`, `SQ = ΣIoU / max(TP, 1)`, `RQ = TP / max(D, 1)`,
/// `denominator = D = TP + FP/2 + FN/2`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PanopticScores {
    pub pq: f64,
    pub sq: f64,
    pub rq: f64,
    pub denominator: f64,
}

/// Counts of one frame (or one sequence): the vehicle class and the background "stuff" class.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FrameCounts {
    pub vehicles: PanopticCounts,
    /// Background: only `tp` and `iou_sum` ever grow (FIERY never counts stuff FP/FN).
    pub background: PanopticCounts,
}

impl AddAssign for FrameCounts {
    fn add_assign(&mut self, o: FrameCounts) {
        self.vehicles += o.vehicles;
        self.background += o.background;
    }
}

/// Pixel count of one segment and whether it matched in the current frame.
#[derive(Clone, Copy, Default)]
struct Segment {
    area: u64,
    matched: bool,
}

/// One matched (target, pred) pair: ids, intersection and union in pixels.
#[derive(Clone, Copy)]
struct Match {
    gt: i64,
    pred: i64,
    inter: u64,
    union: u64,
}

/// The per-sequence state of FIERY's temporal check — `unique_id_mapping`, target id → pred
/// id — plus reusable scratch buffers. Feed it the frames of one sequence in order with
/// [`TemporalMatcher::frame`]; call [`TemporalMatcher::reset`] (or make a new one) between
/// sequences.
#[derive(Default)]
pub struct TemporalMatcher {
    mapping: FxHashMap<i64, i64>,
    pairs: FxHashMap<(i64, i64), u64>,
    gt_segments: FxHashMap<i64, Segment>,
    pred_segments: FxHashMap<i64, Segment>,
    matches: Vec<Match>,
}

impl TemporalMatcher {
    pub fn new() -> Self {
        Self::default()
    }

    /// Forgets the identity mapping (start of a new sequence); keeps the buffers.
    pub fn reset(&mut self) {
        self.mapping.clear();
    }

    /// The current identity mapping `target id → pred id` of the sequence.
    pub fn mapping(&self) -> impl Iterator<Item = (i64, i64)> + '_ {
        self.mapping.iter().map(|(&g, &p)| (g, p))
    }

    /// Counts one frame (`pred`, `gt`: instance ids of the same H×W frame, flattened) and
    /// updates the identity mapping. Negative ids or differing lengths are errors, reported
    /// before the mapping is touched.
    pub fn frame<T: Copy + Into<i64>>(
        &mut self,
        pred: &[T],
        gt: &[T],
    ) -> Result<FrameCounts, EvalError> {
        if pred.len() != gt.len() {
            return Err(EvalError::LengthMismatch {
                what: "panoptic frame",
                pred: pred.len(),
                gt: gt.len(),
            });
        }
        self.frame_checked(pred, gt, 0)
    }

    /// [`TemporalMatcher::frame`] for inputs of equal length; the ids are checked (≥ 0) while
    /// the confusion counts are built, before the mapping is touched. `offset` is added to the
    /// flat index reported in an error.
    fn frame_checked<T: Copy + Into<i64>>(
        &mut self,
        pred: &[T],
        gt: &[T],
        offset: usize,
    ) -> Result<FrameCounts, EvalError> {
        let mut out = FrameCounts::default();
        if gt.is_empty() {
            return Ok(out);
        }

        // 1. Sparse confusion counts |G ∩ P| over run-length-compressed (target, pred) pairs:
        //    neighbouring pixels mostly share both ids, so the hash map sees one entry per run.
        self.pairs.clear();
        //    Ids are checked for sign once per run, so the check costs nothing per pixel.
        let negative = |i: usize, (g, p): (i64, i64)| {
            let (side, id) = if g < 0 {
                ("ground truth", g)
            } else {
                ("prediction", p)
            };
            EvalError::NegativeId {
                side,
                id,
                index: offset + i,
            }
        };
        let mut current = (gt[0].into(), pred[0].into());
        if current.0 < 0 || current.1 < 0 {
            return Err(negative(0, current));
        }
        let mut run = 0u64;
        for (i, (&g, &p)) in gt.iter().zip(pred).enumerate() {
            let key = (g.into(), p.into());
            if key == current {
                run += 1;
            } else {
                if key.0 < 0 || key.1 < 0 {
                    return Err(negative(i, key));
                }
                *self.pairs.entry(current).or_insert(0) += run;
                current = key;
                run = 1;
            }
        }
        *self.pairs.entry(current).or_insert(0) += run;

        // 2. Segment areas |G|, |P| (row and column sums of the confusion matrix).
        self.gt_segments.clear();
        self.pred_segments.clear();
        for (&(g, p), &n) in &self.pairs {
            self.gt_segments.entry(g).or_default().area += n;
            self.pred_segments.entry(p).or_default().area += n;
        }

        // 3. Matches: same class (both background or both instances) and 2·|G∩P| > |G∪P|.
        self.matches.clear();
        for (&(g, p), &inter) in &self.pairs {
            if (g == 0) != (p == 0) {
                continue;
            }
            let area = |m: &FxHashMap<i64, Segment>, id: i64| m.get(&id).map_or(0, |s| s.area);
            let union = area(&self.gt_segments, g) + area(&self.pred_segments, p) - inter;
            if 2 * inter > union {
                self.matches.push(Match {
                    gt: g,
                    pred: p,
                    inter,
                    union,
                });
            }
        }
        // Fixed order for a reproducible floating-point sum (targets are unique per frame).
        self.matches.sort_unstable_by_key(|m| m.gt);

        // 4. True positives and identity switches.
        for m in &self.matches {
            let iou = m.inter as f64 / m.union as f64;
            if m.gt == 0 {
                out.background.tp += 1;
                out.background.iou_sum += iou;
                continue;
            }
            if let Some(seg) = self.gt_segments.get_mut(&m.gt) {
                seg.matched = true;
            }
            if let Some(seg) = self.pred_segments.get_mut(&m.pred) {
                seg.matched = true;
            }
            match self.mapping.insert(m.gt, m.pred) {
                Some(previous) if previous != m.pred => {
                    out.vehicles.fn_ += 1;
                    out.vehicles.fp += 1;
                }
                _ => {
                    out.vehicles.tp += 1;
                    out.vehicles.iou_sum += iou;
                }
            }
        }

        // 5. Unmatched instances present in this frame.
        out.vehicles.fn_ += self
            .gt_segments
            .iter()
            .filter(|(&id, s)| id > 0 && !s.matched)
            .count() as u64;
        out.vehicles.fp += self
            .pred_segments
            .iter()
            .filter(|(&id, s)| id > 0 && !s.matched)
            .count() as u64;
        Ok(out)
    }
}

/// FIERY's `PanopticMetric` state: counts of the vehicle and background classes over every
/// sequence seen so far. [`PanopticAccumulator::scores`] gives the vehicle-class PQ/SQ/RQ.
///
/// ```
/// use bhu_eval::panoptic::PanopticAccumulator;
///
/// // A 1-frame 2×3 sequence with vehicles 1 and 2 (ids ≥ 1; 0 is background).
/// let gt = [1i64, 1, 0, 0, 2, 2];
/// let mut exact = PanopticAccumulator::new();
/// exact.update_sequence(&gt, &gt, [1, 2, 3]).unwrap();
/// let s = exact.scores();
/// assert_eq!((s.pq, s.sq, s.rq), (1.0, 1.0, 1.0));
/// // Vehicle 2 missed: one true positive (IoU 1), one false negative: RQ = 1 / (1 + ½).
/// let pred = [1i64, 1, 0, 0, 0, 0];
/// let mut half = PanopticAccumulator::new();
/// half.update_sequence(&pred, &gt, [1, 2, 3]).unwrap();
/// assert!((half.scores().pq - 2.0 / 3.0).abs() < 1e-12);
/// ```
#[derive(Default)]
pub struct PanopticAccumulator {
    pub vehicles: PanopticCounts,
    pub background: PanopticCounts,
    matcher: TemporalMatcher,
}

impl PanopticAccumulator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds one sequence: `pred`, `gt` of shape `[frames, H, W]` (flattened, C order), ids ≥ 0
    /// with 0 = background. The identity mapping starts empty and persists over the frames.
    /// Returns the sequence's own counts. On error nothing is added.
    pub fn update_sequence<T: Copy + Into<i64>>(
        &mut self,
        pred: &[T],
        gt: &[T],
        shape: [usize; 3],
    ) -> Result<FrameCounts, EvalError> {
        self.update_batch(pred, gt, [1, shape[0], shape[1], shape[2]])
    }

    /// Adds a batch of sequences: shape `[sequences, frames, H, W]`. Each sequence has its own
    /// identity mapping (FIERY resets `unique_id_mapping` per batch element). Returns the batch's
    /// counts. On error nothing is added.
    pub fn update_batch<T: Copy + Into<i64>>(
        &mut self,
        pred: &[T],
        gt: &[T],
        shape: [usize; 4],
    ) -> Result<FrameCounts, EvalError> {
        crate::check_shape("prediction", pred.len(), &shape)?;
        crate::check_shape("ground truth", gt.len(), &shape)?;
        let [sequences, frames, h, w] = shape;
        let frame_len = h * w;
        let mut total = FrameCounts::default();
        if frame_len == 0 {
            return Ok(total);
        }
        for s in 0..sequences {
            self.matcher.reset();
            for t in 0..frames {
                let start = (s * frames + t) * frame_len;
                let range = start..start + frame_len;
                total += self
                    .matcher
                    .frame_checked(&pred[range.clone()], &gt[range], start)?;
            }
        }
        self.vehicles += total.vehicles;
        self.background += total.background;
        Ok(total)
    }

    /// Adds the counts of another accumulator (a shard of the same evaluation set).
    pub fn merge(&mut self, other: &PanopticAccumulator) {
        self.vehicles += other.vehicles;
        self.background += other.background;
    }

    /// Vehicle-class PQ, SQ, RQ (FIERY's `compute()[·][vehicles_id]`).
    ///
    /// The PQ over frames of eq. `Panoptic Quality 1`, computed differently: the paper sums the
    /// per-frame ratios Σ IoU_t / (TP_t + ½FP_t + ½FN_t) over t = 1 … F−1. bhu-eval, as FIERY,
    /// pools TP, FP, FN and Σ IoU over every frame of every sequence and divides once. It is also
    /// temporally consistent (VPQ): a target matched to another prediction id than in an earlier
    /// frame of its sequence counts as FN + FP, not TP.
    pub fn scores(&self) -> PanopticScores {
        self.vehicles.scores()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(pred: &[i32], gt: &[i32], shape: [usize; 3]) -> FrameCounts {
        let mut acc = PanopticAccumulator::new();
        acc.update_sequence(pred, gt, shape).unwrap()
    }

    #[test]
    fn perfect_single_frame() {
        let gt = [0, 1, 1, 0, 2, 2];
        let c = run(&gt, &gt, [1, 2, 3]);
        assert_eq!((c.vehicles.tp, c.vehicles.fp, c.vehicles.fn_), (2, 0, 0));
        assert_eq!(c.vehicles.iou_sum, 2.0);
        assert_eq!((c.background.tp, c.background.iou_sum), (1, 1.0));
        let s = c.vehicles.scores();
        assert_eq!((s.pq, s.sq, s.rq), (1.0, 1.0, 1.0));
    }

    #[test]
    fn identity_switch_counts_fn_and_fp_once() {
        // Frame 0: target 1 ↔ pred 5; frame 1: target 1 ↔ pred 6 (switch); frame 2: pred 6 again.
        let gt = [1, 1, 0, 1, 1, 0, 1, 1, 0];
        let pred = [5, 5, 0, 6, 6, 0, 6, 6, 0];
        let c = run(&pred, &gt, [3, 1, 3]);
        assert_eq!((c.vehicles.tp, c.vehicles.fp, c.vehicles.fn_), (2, 1, 1));
    }

    #[test]
    fn half_iou_is_not_a_match() {
        // Target {0, 1}, pred {1}: IoU = 1/2 exactly → FN + FP.
        let c = run(&[0, 3, 0, 0], &[4, 4, 0, 0], [1, 1, 4]);
        assert_eq!((c.vehicles.tp, c.vehicles.fp, c.vehicles.fn_), (0, 1, 1));
    }

    #[test]
    fn huge_ids_are_fine() {
        let gt = [i64::MAX, i64::MAX, 0];
        let pred = [1_000_000_000_000i64, 1_000_000_000_000, 0];
        let mut acc = PanopticAccumulator::new();
        let c = acc.update_sequence(&pred, &gt, [1, 1, 3]).unwrap();
        assert_eq!(c.vehicles.tp, 1);
    }

    #[test]
    fn errors() {
        let mut acc = PanopticAccumulator::new();
        assert!(matches!(
            acc.update_sequence(&[0i32; 4], &[0i32; 3], [1, 2, 2]),
            Err(EvalError::ShapeMismatch {
                what: "ground truth",
                ..
            })
        ));
        assert!(matches!(
            acc.update_sequence(&[0i32, -1, 0, 0], &[0i32; 4], [1, 2, 2]),
            Err(EvalError::NegativeId {
                side: "prediction",
                id: -1,
                index: 1
            })
        ));
        assert!(matches!(
            acc.update_batch(&[0i32; 0], &[0i32; 0], [usize::MAX, 2, 2, 2]),
            Err(EvalError::ShapeOverflow { .. })
        ));
        assert_eq!(acc.vehicles, PanopticCounts::default());
        let mut m = TemporalMatcher::new();
        assert!(m.frame(&[1i32], &[1i32, 0]).is_err());
    }

    #[test]
    fn empty_shapes() {
        let mut acc = PanopticAccumulator::new();
        let c = acc
            .update_batch(&[0i32; 0], &[0i32; 0], [3, 2, 0, 5])
            .unwrap();
        assert_eq!(c, FrameCounts::default());
        let s = acc.scores();
        assert_eq!((s.pq, s.sq, s.rq, s.denominator), (0.0, 0.0, 0.0, 0.0));
    }
}
