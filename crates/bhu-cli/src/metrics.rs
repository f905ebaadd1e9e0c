//! `bhu metrics`: FIERY's vehicle IoU and temporally consistent panoptic quality of instance maps.

use crate::output::print_json;
use anyhow::{bail, Context, Result};
use bhu_eval::{IouAccumulator, PanopticAccumulator};
use bhu_npy::NpyData;
use clap::Args;
use serde_json::json;
use std::path::{Path, PathBuf};

/// Vehicle metrics of predicted instance maps against ground truth, with FIERY's definitions
/// (as DHD and PowerBEV use them): IoU = TP/(TP+FP+FN) of the pixels with id > 0, pooled over
/// everything; panoptic quality with a match at IoU > 0.5, temporally consistent within each
/// sequence (a target matched to another prediction id than before counts FN + FP):
/// PQ = ΣIoU / max(TP + FP/2 + FN/2, 1), SQ = ΣIoU / max(TP, 1), RQ = TP / max(TP + FP/2 + FN/2, 1).
/// Scores are fractions in [0, 1] (FIERY prints ×100).
#[derive(Args, Debug)]
pub struct MetricsArgs {
    /// Predicted instance ids: .npy, int32 / int64 / uint8, shape [sequence, frame, H, W] (every
    /// axis ≥ 1), 0 = background.
    #[arg(long)]
    pred: PathBuf,
    /// Ground-truth instance ids, same dtype rules and shape as --pred.
    #[arg(long)]
    gt: PathBuf,
    /// Print one JSON object {iou, pq, sq, rq, tp, fp, fn}.
    #[arg(long)]
    json: bool,
}

/// Instance ids of one file, in the narrowest form the file allows.
enum Ids {
    I32(Vec<i32>),
    I64(Vec<i64>),
}

impl Ids {
    fn to_i64(&self) -> Vec<i64> {
        match self {
            Ids::I32(v) => v.iter().map(|&x| x as i64).collect(),
            Ids::I64(v) => v.clone(),
        }
    }

    fn first_negative(&self) -> Option<(usize, i64)> {
        match self {
            Ids::I32(v) => v.iter().position(|&x| x < 0).map(|i| (i, v[i] as i64)),
            Ids::I64(v) => v.iter().position(|&x| x < 0).map(|i| (i, v[i])),
        }
    }
}

fn load(path: &Path, flag: &str) -> Result<([usize; 4], Ids)> {
    let arr = bhu_npy::read_file(path)
        .with_context(|| format!("{flag}: cannot read {} as .npy", path.display()))?;
    let shape: [usize; 4] = arr.shape.as_slice().try_into().map_err(|_| {
        anyhow::anyhow!(
            "{flag} {}: expected 4 dimensions [sequence, frame, H, W], got shape {:?}",
            path.display(),
            arr.shape
        )
    })?;
    if shape.contains(&0) {
        bail!(
            "{flag} {}: shape {shape:?} is empty (no frames or no pixels); every axis of \
             [sequence, frame, H, W] must be ≥ 1",
            path.display()
        );
    }
    let ids = match arr.data {
        NpyData::I32(v) => Ids::I32(v),
        NpyData::I64(v) => Ids::I64(v),
        NpyData::U8(v) => Ids::I32(v.into_iter().map(i32::from).collect()),
        other => bail!(
            "{flag} {}: instance ids must be int32, int64 or uint8, got dtype '{}'",
            path.display(),
            other.descr()
        ),
    };
    if let Some((i, id)) = ids.first_negative() {
        let [_, f, h, w] = shape;
        let (s, t, r, c) = (i / (f * h * w), i / (h * w) % f, i / w % h, i % w);
        bail!(
            "{flag} {}: negative instance id {id} at [sequence {s}, frame {t}, row {r}, column {c}]; \
             ids must be >= 0 (0 = background)",
            path.display()
        );
    }
    Ok((shape, ids))
}

pub fn run(a: &MetricsArgs) -> Result<()> {
    let (shape, pred) = load(&a.pred, "--pred")?;
    let (shape_gt, gt) = load(&a.gt, "--gt")?;
    if shape != shape_gt {
        bail!(
            "--pred {} has shape {:?} but --gt {} has shape {:?} (both [sequence, frame, H, W])",
            a.pred.display(),
            shape,
            a.gt.display(),
            shape_gt
        );
    }
    let mut panoptic = PanopticAccumulator::new();
    let mut iou = IouAccumulator::new();
    match (&pred, &gt) {
        (Ids::I32(p), Ids::I32(g)) => {
            panoptic.update_batch(p, g, shape)?;
            iou.update_ids(p, g)?;
        }
        _ => {
            let (p, g) = (pred.to_i64(), gt.to_i64());
            panoptic.update_batch(&p, &g, shape)?;
            iou.update_ids(&p, &g)?;
        }
    }
    let s = panoptic.scores();
    let v = panoptic.vehicles;
    if a.json {
        return print_json(&json!({
            "iou": iou.iou(),
            "pq": s.pq,
            "sq": s.sq,
            "rq": s.rq,
            "tp": v.tp,
            "fp": v.fp,
            "fn": v.fn_,
        }));
    }
    let [n_seq, n_frames, h, w] = shape;
    println!(
        "vehicle metrics, {n_seq} sequences × {n_frames} frames × {h}×{w} (FIERY definitions, temporally consistent)"
    );
    println!(
        "  IoU  {:.4}   pixels TP {}  FP {}  FN {}",
        iou.iou(),
        iou.tp,
        iou.fp,
        iou.fn_
    );
    println!("  PQ   {:.4}", s.pq);
    println!("  SQ   {:.4}", s.sq);
    println!("  RQ   {:.4}", s.rq);
    println!(
        "  instances TP {}  FP {}  FN {}  (ΣIoU {:.4})",
        v.tp, v.fp, v.fn_, v.iou_sum
    );
    Ok(())
}
