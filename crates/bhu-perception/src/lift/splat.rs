//! The splat: categorical bins ⊗ features, sum-pooled into BEV cells, with the cameras of one
//! BEV slot (one (batch, frame)) fused by summation.
//!
//! BEV[slot, :, cell] = Σ_{(n, pixel, d) → (slot, cell)} softmax_d(logits[n, :, pixel]) · f[n, :, pixel].
//! The bins of one pixel that land in the same cell share the feature vector, so the index groups
//! the entries by unique (image pixel, BEV cell) pair: the pair weight is the sum of its bins'
//! probabilities (a scalar per pair), and only the pairs carry C-channel vectors. This is exact
//! and needs (pairs × C) instead of (entries × C) memory.

use super::geometry::LiftPlan;
use super::LiftError;
use bhu_scene::targets::BevGrid;
use burn::tensor::activation::softmax;
use burn::tensor::{Device, IndexingUpdateOp, Int, Tensor, TensorData};

/// Index tensors of one batch of cameras for [`splat`].
#[derive(Clone, Debug)]
pub struct SplatIndex {
    /// Images N.
    pub n_images: usize,
    /// Feature map (h, w).
    pub feat_hw: (usize, usize),
    /// Bins D.
    pub bins: usize,
    /// BEV slots (B·T).
    pub bev_slots: usize,
    /// The grid.
    pub grid: BevGrid,
    /// Number of (pixel, bin) entries E.
    pub entries: usize,
    /// Number of unique (image pixel, BEV cell) pairs P.
    pub pairs: usize,
    /// `[E]`: entry → index into the flattened probabilities `[N, D, h, w]`,
    /// (n·D + d)·h·w + pixel.
    pub entry_bin: Option<Tensor<1, Int>>,
    /// `[E]`: entry → its pair.
    pub entry_pair: Option<Tensor<1, Int>>,
    /// `[P]`: pair → global pixel n·h·w + pixel.
    pub pair_pixel: Option<Tensor<1, Int>>,
    /// `[P]`: pair → global cell slot·rows·cols + row·cols + col.
    pub pair_cell: Option<Tensor<1, Int>>,
}

fn int_tensor(v: Vec<i64>, device: &Device) -> Tensor<1, Int> {
    let n = v.len();
    Tensor::from_data(TensorData::new(v, [n]), device)
}

impl SplatIndex {
    /// Builds the index of a batch. `images`: (image index n, BEV slot, plan) for every image
    /// that takes part (an unselected UAV is simply left out); every plan must have the feature
    /// size `feat_hw`, `bins` bins and the grid `grid`; each n at most once.
    pub fn build(
        images: &[(usize, usize, &LiftPlan)],
        n_images: usize,
        feat_hw: (usize, usize),
        bins: usize,
        bev_slots: usize,
        grid: &BevGrid,
        device: &Device,
    ) -> Result<SplatIndex, LiftError> {
        let (h, w) = feat_hw;
        let hw = h * w;
        let cells = grid.rows * grid.cols;
        let bad = |m: String| Err(LiftError::Shape(m));
        let total_bins = n_images
            .checked_mul(bins)
            .and_then(|v| v.checked_mul(hw))
            .filter(|&v| v <= i64::MAX as usize);
        if total_bins.is_none() || bev_slots.checked_mul(cells).is_none() {
            return bad("splat index sizes overflow".into());
        }
        let mut seen = vec![false; n_images];
        let mut entry_bin = Vec::new();
        let mut entry_pair = Vec::new();
        let mut pair_pixel = Vec::new();
        let mut pair_cell = Vec::new();
        let mut group: Vec<(u32, u32)> = Vec::new();
        for &(n, slot, plan) in images {
            if n >= n_images || slot >= bev_slots {
                return bad(format!(
                    "image {n} → slot {slot} outside {n_images} images / {bev_slots} slots"
                ));
            }
            if std::mem::replace(&mut seen[n], true) {
                return bad(format!("image {n} is listed twice"));
            }
            if (plan.feat_h, plan.feat_w) != feat_hw || plan.bins != bins || plan.grid != *grid {
                return bad(format!(
                    "plan of image {n} is {}×{} with {} bins (grid {:?}), expected {h}×{w}, {bins} bins, grid {grid:?}",
                    plan.feat_h, plan.feat_w, plan.bins, plan.grid
                ));
            }
            let entries = &plan.entries;
            let mut i = 0;
            while i < entries.len() {
                let pixel = entries[i].pixel;
                group.clear();
                while i < entries.len() && entries[i].pixel == pixel {
                    let e = entries[i];
                    if e.pixel as usize >= hw || e.bin as usize >= bins || e.cell as usize >= cells
                    {
                        return bad(format!("entry {e:?} of image {n} is out of range"));
                    }
                    group.push((e.cell, e.bin));
                    i += 1;
                }
                group.sort_unstable();
                let mut last_cell = None;
                for &(cell, bin) in &group {
                    if last_cell != Some(cell) {
                        last_cell = Some(cell);
                        pair_pixel.push((n * hw + pixel as usize) as i64);
                        pair_cell.push((slot * cells + cell as usize) as i64);
                    }
                    entry_bin.push(((n * bins + bin as usize) * hw + pixel as usize) as i64);
                    entry_pair.push(pair_pixel.len() as i64 - 1);
                }
            }
        }
        let (entries, pairs) = (entry_bin.len(), pair_pixel.len());
        let some = |v: Vec<i64>| (!v.is_empty()).then(|| int_tensor(v, device));
        Ok(SplatIndex {
            n_images,
            feat_hw,
            bins,
            bev_slots,
            grid: *grid,
            entries,
            pairs,
            entry_bin: some(entry_bin),
            entry_pair: some(entry_pair),
            pair_pixel: some(pair_pixel),
            pair_cell: some(pair_cell),
        })
    }
}

/// Lifts and splats: softmax over the bins, outer product with the features, sum pooling into
/// the BEV cells of each image's slot (several images of one slot add up: the fusion
/// BEV_t = Σ_u BEV_u). Differentiable w.r.t. `features` and `bin_logits`.
///
/// # Shapes
/// - `features`: `[N, C, h, w]`
/// - `bin_logits`: `[N, D, h, w]`
/// - returns `[bev_slots, C, rows, cols]`
pub fn splat(
    features: Tensor<4>,
    bin_logits: Tensor<4>,
    index: &SplatIndex,
) -> Result<Tensor<4>, LiftError> {
    let [n, c, h, w] = features.dims();
    let [nl, d, hl, wl] = bin_logits.dims();
    let (ih, iw) = index.feat_hw;
    if [n, h, w] != [index.n_images, ih, iw] || [nl, d, hl, wl] != [n, index.bins, h, w] {
        return Err(LiftError::Shape(format!(
            "features {:?} / bin logits {:?} do not match the index ({} images, {} bins, {ih}×{iw})",
            features.dims(),
            bin_logits.dims(),
            index.n_images,
            index.bins
        )));
    }
    let device = features.device();
    let (rows, cols, slots) = (index.grid.rows, index.grid.cols, index.bev_slots);
    let bev = Tensor::<2>::zeros([slots * rows * cols, c], &device);
    let (Some(entry_bin), Some(entry_pair), Some(pair_pixel), Some(pair_cell)) = (
        index.entry_bin.clone(),
        index.entry_pair.clone(),
        index.pair_pixel.clone(),
        index.pair_cell.clone(),
    ) else {
        // No entries: nothing lands in the grid.
        return Ok(bev.reshape([slots, rows, cols, c]).permute([0, 3, 1, 2]));
    };
    let probs = softmax(bin_logits, 1).reshape([n * d * h * w]);
    let pair_weight = Tensor::<1>::zeros([index.pairs], &device).select_assign(
        0,
        entry_pair,
        probs.select(0, entry_bin),
        IndexingUpdateOp::Add,
    );
    let pixel_features = features.permute([0, 2, 3, 1]).reshape([n * h * w, c]);
    let values = pixel_features.select(0, pair_pixel) * pair_weight.unsqueeze_dim(1);
    Ok(bev
        .select_assign(0, pair_cell, values, IndexingUpdateOp::Add)
        .reshape([slots, rows, cols, c])
        .permute([0, 3, 1, 2]))
}
