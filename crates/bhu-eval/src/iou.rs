//! Vehicle-class intersection over union, accumulated over the whole evaluation set.
//!
//! FIERY's `IntersectionOverUnion` (`fiery/metrics.py`) sums, per class c, over every pixel of
//! every frame of every sample
//!
//! ```text
//! TP_c = #{pred = c ∧ gt = c},   FP_c = #{pred = c ∧ gt ≠ c},   FN_c = #{pred ≠ c ∧ gt = c}
//! ```
//!
//! and only then takes `IoU_c = TP_c / (TP_c + FP_c + FN_c)`. It is not a mean of per-frame IoUs.
//! A class absent from both prediction and target over the whole set (`support + TP + FP = 0`,
//! i.e. `TP + FP + FN = 0`) scores FIERY's `absent_score`, 0.0 by default; [`IouAccumulator::iou`]
//! returns 0.0 there too. The reported number is the vehicle class (`iou_scores[1]` in FIERY's
//! `evaluate.py`), which is what this accumulator holds: a pixel is "vehicle" when its mask is
//! `true` (or its instance id is > 0).

use crate::EvalError;

/// TP/FP/FN pixel counts of the vehicle class over an evaluation set.
///
/// `IoU = tp / (tp + fp + fn_)`, 0 when the denominator is 0.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IouAccumulator {
    /// Pixels predicted vehicle and labelled vehicle.
    pub tp: u64,
    /// Pixels predicted vehicle but labelled background.
    pub fp: u64,
    /// Pixels predicted background but labelled vehicle.
    pub fn_: u64,
}

impl IouAccumulator {
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds the pixels of boolean vehicle masks of any (equal) shape, flattened.
    pub fn update(&mut self, pred_mask: &[bool], gt_mask: &[bool]) -> Result<(), EvalError> {
        if pred_mask.len() != gt_mask.len() {
            return Err(EvalError::LengthMismatch {
                what: "IoU masks",
                pred: pred_mask.len(),
                gt: gt_mask.len(),
            });
        }
        self.add_pairs(pred_mask.iter().copied().zip(gt_mask.iter().copied()));
        Ok(())
    }

    /// Adds instance (or semantic) maps: a pixel is vehicle iff its id is > 0. Negative ids are
    /// rejected before anything is counted.
    pub fn update_ids<T: Copy + Into<i64>>(
        &mut self,
        pred: &[T],
        gt: &[T],
    ) -> Result<(), EvalError> {
        if pred.len() != gt.len() {
            return Err(EvalError::LengthMismatch {
                what: "IoU id maps",
                pred: pred.len(),
                gt: gt.len(),
            });
        }
        // One pass: counts and a sign check together; the counts are kept only if no id is
        // negative (the position is looked up again on the error path). Counting both-positive,
        // pred-positive and gt-positive pixels (FP = #pred − TP, FN = #gt − TP) in blocks keeps
        // the loop branch-free and vectorisable.
        let (mut tp, mut n_pred, mut n_gt) = (0u64, 0u64, 0u64);
        let mut any_negative = false;
        for (pb, gb) in pred.chunks(4096).zip(gt.chunks(4096)) {
            let (mut t, mut np, mut ng, mut neg) = (0u32, 0u32, 0u32, 0i64);
            for (&p, &g) in pb.iter().zip(gb) {
                let (p, g): (i64, i64) = (p.into(), g.into());
                neg |= p | g;
                let (p, g) = ((p > 0) as u32, (g > 0) as u32);
                t += p & g;
                np += p;
                ng += g;
            }
            tp += t as u64;
            n_pred += np as u64;
            n_gt += ng as u64;
            any_negative |= neg < 0;
        }
        let (fp, fn_) = (n_pred - tp, n_gt - tp);
        if any_negative {
            crate::check_non_negative("prediction", pred)?;
            crate::check_non_negative("ground truth", gt)?;
        }
        self.tp += tp;
        self.fp += fp;
        self.fn_ += fn_;
        Ok(())
    }

    fn add_pairs(&mut self, pairs: impl Iterator<Item = (bool, bool)>) {
        let (mut tp, mut fp, mut fn_) = (0u64, 0u64, 0u64);
        for (p, g) in pairs {
            tp += (p & g) as u64;
            fp += (p & !g) as u64;
            fn_ += (!p & g) as u64;
        }
        self.tp += tp;
        self.fp += fp;
        self.fn_ += fn_;
    }

    /// Adds another accumulator's counts (e.g. from a parallel shard).
    pub fn merge(&mut self, other: &IouAccumulator) {
        self.tp += other.tp;
        self.fp += other.fp;
        self.fn_ += other.fn_;
    }

    /// `IoU = TP / (TP + FP + FN)`; 0.0 when `TP + FP + FN = 0` (FIERY's `absent_score`).
    ///
    /// The vehicle IoU of eq. `IoU`, computed differently: the paper averages the per-frame ratios
    /// Σ ℓ̂·ℓ / Σ (ℓ̂ + ℓ − ℓ̂·ℓ) over the frames. bhu-eval, as FIERY, pools TP, FP and FN over
    /// every pixel of every frame of the whole set and takes one ratio, so each frame weighs by its
    /// TP + FP + FN pixels, not equally.
    pub fn iou(&self) -> f64 {
        let den = self.tp + self.fp + self.fn_;
        if den == 0 {
            0.0
        } else {
            self.tp as f64 / den as f64
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_and_ratio() {
        let mut acc = IouAccumulator::new();
        acc.update(&[true, true, false, false], &[true, false, true, false])
            .unwrap();
        assert_eq!((acc.tp, acc.fp, acc.fn_), (1, 1, 1));
        acc.update_ids(&[3i32, 0, 7], &[1i32, 0, 0]).unwrap();
        assert_eq!((acc.tp, acc.fp, acc.fn_), (2, 2, 1));
        assert!((acc.iou() - 0.4).abs() < 1e-15);
    }

    #[test]
    fn empty_is_zero() {
        let mut acc = IouAccumulator::new();
        assert_eq!(acc.iou(), 0.0);
        acc.update(&[false; 5], &[false; 5]).unwrap();
        assert_eq!(acc.iou(), 0.0);
    }

    #[test]
    fn errors_leave_counts_alone() {
        let mut acc = IouAccumulator::new();
        assert!(matches!(
            acc.update(&[true], &[true, false]),
            Err(EvalError::LengthMismatch { .. })
        ));
        assert!(matches!(
            acc.update_ids(&[1i64, 2], &[0i64, -4]),
            Err(EvalError::NegativeId {
                id: -4,
                index: 1,
                ..
            })
        ));
        assert_eq!(acc, IouAccumulator::default());
    }
}
