//! Instance post-processing on plain arrays, after PowerBEV (`powerbev/utils/instance.py`,
//! `predict_instance_segmentation` and the functions it calls; FIERY's `fiery/utils/instance.py`
//! for the shared parts).
//!
//! **Inputs** over the output frames `t−1, t0, t+1, …` (frame index 0 is t−1):
//!
//! - `probability`: `[frames, H, W]` f32, the vehicle probability (softmax channel 1);
//! - `foreground`: `[frames, H, W]` bool, the predicted vehicle mask (PowerBEV: argmax of the
//!   two-class segmentation = [`foreground_from_probability`] with threshold 0.5);
//! - `flow`: `[frames, 2, H, W]` f32, the **backward** instance flow in pixels: at pixel (r, c)
//!   of frame t it points to where that vehicle's centre was at frame t−1. PowerBEV's channel
//!   order (`powerbev/data.py`, `generate_flow`; `powerbev/utils/geometry.py`, `flow_warp`):
//!   **channel 0 = column (x, along W) displacement, channel 1 = row (y, along H)
//!   displacement** ([`FLOW_COL`], [`FLOW_ROW`]). FIERY's offsets and future flow are row-first;
//!   PowerBEV swaps to x-first, and this crate follows PowerBEV.
//!
//! **Steps** (each a public function):
//!
//! 1. [`find_instance_centres`] on the t−1 probability `p = probability[0]`:
//!    `p̃ = p if p > τ else −1` (τ = 0.1, `F.threshold`), then a pixel is a centre iff
//!    `p̃ > 0` and `p̃ = max_{k×k window} p̃` (max-pool NMS, stride 1, padding (k−1)/2 with −∞).
//!    Equal maxima on a plateau are all centres, as in PowerBEV. Centres are listed row-major and
//!    only the first 100 are kept (`max_n_instance_centers`). PowerBEV's kernel is
//!    `k = round(350 / spatial_extent_m)` ([`nms_kernel_size_for_extent`]): 7 for ±50 m.
//! 2. [`group_pixels`] on frame t0 (index 1): every foreground pixel x = (r, c) goes to the
//!    centre nearest to where its flow points, `argmin_i ‖cᵢ − (x + f(x))‖₂` (ties: the lower
//!    centre index); background pixels get 0. Ids are then renumbered 1, 2, … in centre order
//!    over the centres that received a pixel (PowerBEV's `make_instance_seg_consecutive`).
//! 3. [`warp_nearest`] for frames t ≥ 2: `I_t(x) = I_{t−1}(round(x + f_t(x)))` where x is
//!    foreground at t, else 0; a source outside the grid gives 0 (`grid_sample`, `nearest`,
//!    `padding_mode='zeros'`, `align_corners=True`). Flow components equal to PowerBEV's ignore
//!    value 255 are replaced by 0 first.
//!
//! The output frame t−1 is all background, as in PowerBEV, which evaluates frames 1.. only.
//!
//! **Deviations from PowerBEV** (all documented where they occur):
//!
//! - NaN probabilities count as below the threshold (never centres, never suppress neighbours;
//!   in torch a NaN wins the max-pool and suppresses its whole window). Non-finite flow
//!   components are replaced by 0 (torch's behaviour there is unspecified).
//! - Consecutive renumbering keeps 0 for background even when a frame has no background pixel
//!   (PowerBEV renumbers `unique(ids)` including 0, so an all-foreground frame would turn its
//!   first instance into background).
//! - An even NMS kernel k uses the window `[i − (k−1)/2, i + k/2]` (integer division). PowerBEV
//!   fails there: `max_pool2d` with padding (k−1)/2 then returns a map one pixel smaller and the
//!   comparison raises (e.g. `round(350/25) = 14` for a ±25 m grid).
//! - Positions are exact f64 sums `r + f`; torch goes through normalised f32 coordinates, so a
//!   flow landing within ~1e-6 px of a half-pixel may round the other way. Rounding is half to
//!   even (torch's `nearbyint`). Distances are compared in f64, torch uses f32 norms.

use crate::EvalError;

/// Flow channel holding the column (x, along W) displacement in pixels.
pub const FLOW_COL: usize = 0;
/// Flow channel holding the row (y, along H) displacement in pixels.
pub const FLOW_ROW: usize = 1;

/// Parameters of [`predict_instances`], PowerBEV's defaults in [`PostprocessConfig::default`].
#[derive(Clone, Debug, PartialEq)]
pub struct PostprocessConfig {
    /// τ: a centre needs probability > τ (PowerBEV `conf_threshold = 0.1`).
    pub centre_threshold: f32,
    /// k: NMS window side in pixels (PowerBEV `round(350 / 50) = 7` for ±50 m), k ≥ 1.
    pub nms_kernel_size: usize,
    /// At most this many centres, the first in row-major order (PowerBEV 100).
    pub max_centres: usize,
    /// Flow components equal to this value are replaced by 0 before warping (PowerBEV's
    /// `ignore_index = 255.0`; it matters for ground-truth flow labels).
    pub flow_ignore_value: Option<f32>,
}

impl Default for PostprocessConfig {
    fn default() -> Self {
        Self {
            centre_threshold: 0.1,
            nms_kernel_size: 7,
            max_centres: 100,
            flow_ignore_value: Some(255.0),
        }
    }
}

impl PostprocessConfig {
    /// PowerBEV's defaults with `k = round(350 / extent_m)` for a grid spanning ±`extent_m`.
    pub fn for_spatial_extent(extent_m: f64) -> Result<Self, EvalError> {
        Ok(Self {
            nms_kernel_size: nms_kernel_size_for_extent(extent_m)?,
            ..Self::default()
        })
    }

    fn validate(&self) -> Result<(), EvalError> {
        if self.centre_threshold.is_nan() {
            return Err(EvalError::InvalidParameter {
                name: "centre_threshold",
                value: format!("{}", self.centre_threshold),
                why: "must be a number",
            });
        }
        if self.nms_kernel_size == 0 {
            return Err(EvalError::InvalidParameter {
                name: "nms_kernel_size",
                value: "0".into(),
                why: "must be at least 1",
            });
        }
        Ok(())
    }
}

/// PowerBEV's NMS kernel `k = max(1, round(350 / extent_m))` with Python's round half to even
/// (`trainer.py`: `nms_kernel_size=round(350/spatial_extent[0])`, extent = `X_BOUND[1]`).
pub fn nms_kernel_size_for_extent(extent_m: f64) -> Result<usize, EvalError> {
    if !(extent_m.is_finite() && extent_m > 0.0) {
        return Err(EvalError::InvalidParameter {
            name: "spatial_extent_m",
            value: format!("{extent_m}"),
            why: "must be finite and > 0",
        });
    }
    let k = (350.0 / extent_m).round_ties_even();
    Ok(if k < 1.0 { 1 } else { k.min(1e9) as usize })
}

/// Foreground mask `p > threshold`. With threshold 0.5 this is the argmax of a two-class
/// softmax (a tie goes to background, as `torch.argmax` returns the first maximum). NaN → false.
pub fn foreground_from_probability(probability: &[f32], threshold: f32) -> Vec<bool> {
    probability.iter().map(|&p| p > threshold).collect()
}

/// The output of [`predict_instances`].
#[derive(Clone, Debug, PartialEq)]
pub struct InstancePrediction {
    /// Instance ids `[frames, H, W]`, 0 = background; frame 0 (t−1) is all 0.
    pub ids: Vec<i32>,
    pub shape: [usize; 3],
    /// The centres (row, column) found at t−1, in row-major order, after the cap.
    pub centres: Vec<(usize, usize)>,
}

/// Centres of one `[H, W]` probability map: `p̃ = p if p > τ else −1` (NaN → −1); a centre is a
/// pixel with `p̃ > 0` equal to the maximum of `p̃` over its k×k window (clipped at the border).
/// Row-major order, uncapped.
pub fn find_instance_centres(
    probability: &[f32],
    height: usize,
    width: usize,
    threshold: f32,
    kernel: usize,
) -> Result<Vec<(usize, usize)>, EvalError> {
    crate::check_shape("probability frame", probability.len(), &[height, width])?;
    if kernel == 0 {
        return Err(EvalError::InvalidParameter {
            name: "nms_kernel_size",
            value: "0".into(),
            why: "must be at least 1",
        });
    }
    let thresholded: Vec<f32> = probability
        .iter()
        .map(|&p| if p > threshold { p } else { -1.0 })
        .collect();
    // Separable max-pool: rows, then columns. Window offsets [−before, +after].
    let before = (kernel - 1) / 2;
    let after = kernel - 1 - before;
    let mut row_max = vec![f32::NEG_INFINITY; thresholded.len()];
    for r in 0..height {
        let row = &thresholded[r * width..(r + 1) * width];
        for c in 0..width {
            let lo = c.saturating_sub(before);
            let hi = c.saturating_add(after).min(width - 1);
            row_max[r * width + c] = row[lo..=hi]
                .iter()
                .copied()
                .fold(f32::NEG_INFINITY, f32::max);
        }
    }
    let mut centres = Vec::new();
    for r in 0..height {
        let lo = r.saturating_sub(before);
        let hi = r.saturating_add(after).min(height - 1);
        for c in 0..width {
            let v = thresholded[r * width + c];
            if v <= 0.0 {
                continue;
            }
            let pooled = (lo..=hi)
                .map(|rr| row_max[rr * width + c])
                .fold(f32::NEG_INFINITY, f32::max);
            if v == pooled {
                centres.push((r, c));
            }
        }
    }
    Ok(centres)
}

/// A flow component made usable: non-finite → 0, `ignore` → 0.
#[inline]
fn clean(f: f32, ignore: Option<f32>) -> f64 {
    if !f.is_finite() || Some(f) == ignore {
        0.0
    } else {
        f as f64
    }
}

/// Groups the foreground of one frame: pixel x = (r, c) with flow f (`flow` is `[2, H, W]`,
/// channel 0 column, channel 1 row) gets `1 + argmin_i ‖cᵢ − (x + f(x))‖₂` over `centres`
/// (ties: lowest i), background gets 0; ids are then renumbered 1, 2, … over the centres that
/// received a pixel, in centre order. No centres → all 0. Non-finite flow components count as 0.
pub fn group_pixels(
    centres: &[(usize, usize)],
    flow: &[f32],
    foreground: &[bool],
    height: usize,
    width: usize,
) -> Result<Vec<i32>, EvalError> {
    let n = crate::check_shape("flow frame", flow.len(), &[2, height, width])? / 2;
    crate::check_shape("foreground frame", foreground.len(), &[height, width])?;
    let mut ids = vec![0i32; n];
    if centres.is_empty() {
        return Ok(ids);
    }
    let (flow_col, flow_row) = (
        &flow[FLOW_COL * n..FLOW_COL * n + n],
        &flow[FLOW_ROW * n..FLOW_ROW * n + n],
    );
    let mut nearest = vec![usize::MAX; n];
    let mut used = vec![false; centres.len()];
    for i in 0..n {
        if !foreground[i] {
            continue;
        }
        let y = (i / width) as f64 + clean(flow_row[i], None);
        let x = (i % width) as f64 + clean(flow_col[i], None);
        let mut best = 0usize;
        let mut best_d = f64::INFINITY;
        for (k, &(cr, cc)) in centres.iter().enumerate() {
            let (dy, dx) = (cr as f64 - y, cc as f64 - x);
            let d = dy * dy + dx * dx;
            if d < best_d {
                best_d = d;
                best = k;
            }
        }
        nearest[i] = best;
        used[best] = true;
    }
    // Consecutive ids over the centres in use, 0 kept for background.
    let mut new_id = vec![0i32; centres.len()];
    let mut next = 0i32;
    for (k, &u) in used.iter().enumerate() {
        if u {
            next += 1;
            new_id[k] = next;
        }
    }
    for (id, &k) in ids.iter_mut().zip(&nearest) {
        if k != usize::MAX {
            *id = new_id[k];
        }
    }
    Ok(ids)
}

/// Nearest-neighbour backward warp of one frame's ids: for foreground x,
/// `out(x) = prev(round(x + f(x)))` (half to even; 0 outside the grid), else 0.
/// `flow` is `[2, H, W]` (channel 0 column, channel 1 row); components equal to `ignore` or
/// non-finite count as 0.
pub fn warp_nearest(
    previous: &[i32],
    flow: &[f32],
    foreground: &[bool],
    height: usize,
    width: usize,
    ignore: Option<f32>,
) -> Result<Vec<i32>, EvalError> {
    let n = crate::check_shape("flow frame", flow.len(), &[2, height, width])? / 2;
    crate::check_shape("foreground frame", foreground.len(), &[height, width])?;
    crate::check_shape("previous ids", previous.len(), &[height, width])?;
    let (flow_col, flow_row) = (
        &flow[FLOW_COL * n..FLOW_COL * n + n],
        &flow[FLOW_ROW * n..FLOW_ROW * n + n],
    );
    let mut out = vec![0i32; n];
    for i in 0..n {
        if !foreground[i] {
            continue;
        }
        let y = ((i / width) as f64 + clean(flow_row[i], ignore)).round_ties_even();
        let x = ((i % width) as f64 + clean(flow_col[i], ignore)).round_ties_even();
        if y >= 0.0 && y < height as f64 && x >= 0.0 && x < width as f64 {
            out[i] = previous[y as usize * width + x as usize];
        }
    }
    Ok(out)
}

/// PowerBEV's `predict_instance_segmentation` for one sample: centres from `probability[0]`
/// (t−1), grouping of `foreground[1]` by `flow[1]` (t0), warping for frames 2.. . Shapes:
/// `probability`, `foreground` `[frames, H, W]`, `flow` `[frames, 2, H, W]`, frames ≥ 2.
pub fn predict_instances(
    probability: &[f32],
    foreground: &[bool],
    flow: &[f32],
    shape: [usize; 3],
    config: &PostprocessConfig,
) -> Result<InstancePrediction, EvalError> {
    config.validate()?;
    let [frames, h, w] = shape;
    crate::check_shape("probability", probability.len(), &shape)?;
    crate::check_shape("foreground", foreground.len(), &shape)?;
    crate::check_shape("flow", flow.len(), &[frames, 2, h, w])?;
    if frames < 2 {
        return Err(EvalError::TooFewFrames(frames));
    }
    let n = h * w;
    let mut ids = vec![0i32; frames * n];
    let mut centres = find_instance_centres(
        &probability[..n],
        h,
        w,
        config.centre_threshold,
        config.nms_kernel_size,
    )?;
    centres.truncate(config.max_centres);
    let grouped = group_pixels(&centres, &flow[2 * n..4 * n], &foreground[n..2 * n], h, w)?;
    ids[n..2 * n].copy_from_slice(&grouped);
    for t in 2..frames {
        let (done, rest) = ids.split_at_mut(t * n);
        let warped = warp_nearest(
            &done[(t - 1) * n..],
            &flow[2 * t * n..2 * (t + 1) * n],
            &foreground[t * n..(t + 1) * n],
            h,
            w,
            config.flow_ignore_value,
        )?;
        rest[..n].copy_from_slice(&warped);
    }
    Ok(InstancePrediction {
        ids,
        shape,
        centres,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_for_extent() {
        assert_eq!(nms_kernel_size_for_extent(50.0).unwrap(), 7);
        assert_eq!(nms_kernel_size_for_extent(15.0).unwrap(), 23);
        assert_eq!(nms_kernel_size_for_extent(25.0).unwrap(), 14);
        assert_eq!(nms_kernel_size_for_extent(140.0).unwrap(), 2); // 2.5 → 2 (half to even)
        assert_eq!(nms_kernel_size_for_extent(1e6).unwrap(), 1);
        assert!(nms_kernel_size_for_extent(0.0).is_err());
        assert!(nms_kernel_size_for_extent(f64::NAN).is_err());
    }

    #[test]
    fn plateau_gives_two_centres_and_nan_is_ignored() {
        #[rustfmt::skip]
        let p = [
            0.0, 0.0, 0.0, 0.0, 0.0,
            0.0, 0.9, 0.9, 0.0, f32::NAN,
            0.0, 0.0, 0.05, 0.0, 0.3,
        ];
        let c = find_instance_centres(&p, 3, 5, 0.1, 3).unwrap();
        assert_eq!(c, vec![(1, 1), (1, 2), (2, 4)]);
        // Kernel 5 covers everything: 0.3 at (2, 4) is suppressed by the 0.9s.
        let c = find_instance_centres(&p, 3, 5, 0.1, 5).unwrap();
        assert_eq!(c, vec![(1, 1), (1, 2)]);
    }

    #[test]
    fn even_kernel_window() {
        // k = 2: window [i, i+1], so 0.5 at column 1 only sees itself and 0.2: a centre,
        // although the symmetric k = 3 window would suppress it under 0.6.
        let p = [0.6, 0.5, 0.2];
        assert_eq!(
            find_instance_centres(&p, 1, 3, 0.1, 2).unwrap(),
            vec![(0, 0), (0, 1), (0, 2)]
        );
        assert_eq!(
            find_instance_centres(&p, 1, 3, 0.1, 3).unwrap(),
            vec![(0, 0)]
        );
    }

    #[test]
    fn grouping_and_warping() {
        // 1×6 strip, centres at columns 0 and 5. Flow (column channel first) points left for the
        // first foreground pixels and right for the last.
        let centres = [(0, 0), (0, 5)];
        let col = [0.0f32, -1.0, -2.0, 2.0, 1.0, 0.0];
        let row = [0.0f32; 6];
        let flow: Vec<f32> = col.iter().chain(row.iter()).copied().collect();
        let fg = [false, true, true, true, true, false];
        let ids = group_pixels(&centres, &flow, &fg, 1, 6).unwrap();
        assert_eq!(ids, vec![0, 1, 1, 2, 2, 0]);
        // Only the second centre used → renumbered to 1.
        let fg2 = [false, false, false, true, true, false];
        assert_eq!(
            group_pixels(&centres, &flow, &fg2, 1, 6).unwrap(),
            vec![0, 0, 0, 1, 1, 0]
        );
        // Warp: everything shifts right by one (backward flow −1 column), 255 means 0.
        let wcol = [-1.0f32, -1.0, -1.0, -1.0, 255.0, -1.0];
        let wflow: Vec<f32> = wcol.iter().chain(row.iter()).copied().collect();
        let all = [true; 6];
        let w = warp_nearest(&ids, &wflow, &all, 1, 6, Some(255.0)).unwrap();
        assert_eq!(w, vec![0, 0, 1, 1, 2, 2]);
    }

    #[test]
    fn predict_errors() {
        let cfg = PostprocessConfig::default();
        assert_eq!(
            predict_instances(&[0.0; 4], &[false; 4], &[0.0; 8], [1, 2, 2], &cfg),
            Err(EvalError::TooFewFrames(1))
        );
        assert!(predict_instances(&[0.0; 8], &[false; 8], &[0.0; 8], [2, 2, 2], &cfg).is_err());
        let bad = PostprocessConfig {
            nms_kernel_size: 0,
            ..cfg.clone()
        };
        assert!(predict_instances(&[0.0; 8], &[false; 8], &[0.0; 16], [2, 2, 2], &bad).is_err());
    }
}
