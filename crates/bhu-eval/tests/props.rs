//! Property tests of the panoptic metric and the post-processing.

use bhu_eval::postprocess::{predict_instances, warp_nearest, PostprocessConfig};
use bhu_eval::{FrameCounts, PanopticAccumulator};
use proptest::prelude::*;

/// A batch `[S, F, H, W]` of (pred, gt) ids over a small alphabet (so segments overlap), mapped
/// to large sparse ids.
#[derive(Clone, Debug)]
struct Batch {
    shape: [usize; 4],
    pred: Vec<i64>,
    gt: Vec<i64>,
}

fn alphabet_map(k: i64) -> i64 {
    // 0 stays background; others become sparse large ids.
    if k == 0 {
        0
    } else {
        k * 1_000_000_007 + 13
    }
}

fn batch() -> impl Strategy<Value = Batch> {
    (1usize..4, 1usize..5, 1usize..7, 1usize..7).prop_flat_map(|(s, f, h, w)| {
        let n = s * f * h * w;
        (
            prop::collection::vec(0i64..5, n),
            prop::collection::vec(0i64..5, n),
        )
            .prop_map(move |(p, g)| Batch {
                shape: [s, f, h, w],
                pred: p.into_iter().map(alphabet_map).collect(),
                gt: g.into_iter().map(alphabet_map).collect(),
            })
    })
}

fn run(pred: &[i64], gt: &[i64], shape: [usize; 4]) -> FrameCounts {
    let mut acc = PanopticAccumulator::new();
    acc.update_batch(pred, gt, shape).unwrap()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs()).max(1.0)
}

fn present_per_frame(ids: &[i64], shape: [usize; 4]) -> u64 {
    let n = shape[2] * shape[3];
    ids.chunks(n.max(1))
        .map(|f| {
            let mut u: Vec<i64> = f.iter().copied().filter(|&x| x > 0).collect();
            u.sort_unstable();
            u.dedup();
            u.len() as u64
        })
        .sum()
}

/// Applies an injective relabelling (0 fixed) chosen per sequence from `perm`.
fn relabel(ids: &[i64], shape: [usize; 4], perm: &[i64], salt: i64) -> Vec<i64> {
    let seq = shape[1] * shape[2] * shape[3];
    ids.iter()
        .enumerate()
        .map(|(i, &x)| {
            if x == 0 {
                0
            } else {
                let k = ((x - 13) / 1_000_000_007) as usize; // back to the alphabet 1..=4
                perm[k - 1] * 7919 + salt * (i / seq.max(1)) as i64 + 1
            }
        })
        .collect()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn relabelling_pred_ids_changes_nothing(
        b in batch(),
        perm in Just(vec![1i64, 2, 3, 4]).prop_shuffle(),
        salt in 0i64..1000,
    ) {
        let base = run(&b.pred, &b.gt, b.shape);
        let p2 = relabel(&b.pred, b.shape, &perm, salt);
        let other = run(&p2, &b.gt, b.shape);
        prop_assert_eq!(base.vehicles, other.vehicles);
        prop_assert_eq!(base.background, other.background);
    }

    #[test]
    fn relabelling_gt_ids_changes_nothing(
        b in batch(),
        perm in Just(vec![1i64, 2, 3, 4]).prop_shuffle(),
        salt in 0i64..1000,
    ) {
        let base = run(&b.pred, &b.gt, b.shape);
        let g2 = relabel(&b.gt, b.shape, &perm, salt);
        let other = run(&b.pred, &g2, b.shape);
        let (x, y) = (base.vehicles, other.vehicles);
        prop_assert_eq!((x.tp, x.fp, x.fn_), (y.tp, y.fp, y.fn_));
        prop_assert!(close(x.iou_sum, y.iou_sum));
    }

    #[test]
    fn perfect_prediction_scores_one(
        b in batch(),
        perm in Just(vec![1i64, 2, 3, 4]).prop_shuffle(),
        salt in 0i64..1000,
    ) {
        let pred = relabel(&b.gt, b.shape, &perm, salt);
        let c = run(&pred, &b.gt, b.shape).vehicles;
        prop_assert_eq!((c.fp, c.fn_), (0, 0));
        prop_assert_eq!(c.tp, present_per_frame(&b.gt, b.shape));
        let s = c.scores();
        if c.tp > 0 {
            prop_assert_eq!((s.pq, s.sq, s.rq), (1.0, 1.0, 1.0));
        } else {
            prop_assert_eq!((s.pq, s.sq, s.rq), (0.0, 0.0, 0.0));
        }
    }

    #[test]
    fn every_segment_is_counted_once(b in batch()) {
        let c = run(&b.pred, &b.gt, b.shape).vehicles;
        prop_assert_eq!(c.tp + c.fn_, present_per_frame(&b.gt, b.shape));
        prop_assert_eq!(c.tp + c.fp, present_per_frame(&b.pred, b.shape));
        prop_assert!(c.iou_sum > 0.5 * c.tp as f64 - 1e-12 && c.iou_sum <= c.tp as f64 + 1e-12);
        let s = c.scores();
        for v in [s.pq, s.sq, s.rq] {
            prop_assert!((0.0..=1.0).contains(&v));
        }
        prop_assert!(s.pq <= s.sq + 1e-15 && s.pq <= s.rq + 1e-15);
    }

    #[test]
    fn permuting_sequences_keeps_totals(
        b in batch(),
        order in Just((0usize..3).collect::<Vec<_>>()).prop_shuffle(),
    ) {
        let seq = b.shape[1] * b.shape[2] * b.shape[3];
        let order: Vec<usize> = order.into_iter().filter(|&s| s < b.shape[0]).collect();
        let pick = |v: &[i64]| -> Vec<i64> {
            order.iter().flat_map(|&s| v[s * seq..(s + 1) * seq].iter().copied()).collect()
        };
        let base = run(&b.pred, &b.gt, b.shape);
        let other = run(&pick(&b.pred), &pick(&b.gt), b.shape);
        let (x, y) = (base.vehicles, other.vehicles);
        prop_assert_eq!((x.tp, x.fp, x.fn_), (y.tp, y.fp, y.fn_));
        prop_assert!(close(x.iou_sum, y.iou_sum));
        prop_assert_eq!(base.background.tp, other.background.tp);
    }

    /// Swapping prediction and ground truth swaps FP and FN for single frames. Over time the
    /// metric is *not* symmetric: FIERY checks only the target → pred side of the identity map
    /// (see `closed_form.rs`, `one_pred_id_may_follow_two_targets`).
    #[test]
    fn swapping_sides_swaps_fp_and_fn_per_frame(b in batch()) {
        let [s, f, h, w] = b.shape;
        let frames = [s * f, 1, h, w];
        let x = run(&b.pred, &b.gt, frames).vehicles;
        let y = run(&b.gt, &b.pred, frames).vehicles;
        prop_assert_eq!((x.tp, x.fp, x.fn_), (y.tp, y.fn_, y.fp));
        prop_assert!(close(x.iou_sum, y.iou_sum));
    }

    #[test]
    fn temporal_check_only_removes_true_positives(b in batch()) {
        // Each frame as its own sequence has no identity switches: at least as many TPs.
        let [s, f, h, w] = b.shape;
        let seq = run(&b.pred, &b.gt, b.shape).vehicles;
        let single = run(&b.pred, &b.gt, [s * f, 1, h, w]).vehicles;
        prop_assert!(single.tp >= seq.tp);
        prop_assert_eq!(single.tp - seq.tp, seq.fn_ - single.fn_);
        prop_assert_eq!(single.tp - seq.tp, seq.fp - single.fp);
    }

    #[test]
    fn postprocess_never_panics(
        (f, h, w) in (0usize..4, 0usize..6, 0usize..6),
        seed in any::<u64>(),
        kernel in 1usize..6,
        threshold in prop::sample::select(vec![-1.0f32, 0.0, 0.1, 0.5, f32::INFINITY]),
    ) {
        let n = f * h * w;
        let mut x = seed | 1;
        let mut next = || { x ^= x << 13; x ^= x >> 7; x ^= x << 17; x };
        let special = [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 255.0, 1e30, -1e30, 0.5, -0.5];
        let mut value = |scale: f32| -> f32 {
            let r = next();
            if (r % 7) < 1 { special[(r >> 8) as usize % special.len()] }
            else { ((r >> 11) as f32 / (1u64 << 53) as f32 - 0.5) * scale }
        };
        let prob: Vec<f32> = (0..n).map(|_| value(2.0)).collect();
        let flow: Vec<f32> = (0..2 * n).map(|_| value(8.0)).collect();
        let fg: Vec<bool> = prob.iter().map(|&p| p > 0.0).collect();
        let cfg = PostprocessConfig { centre_threshold: threshold, nms_kernel_size: kernel,
            max_centres: 3, ..PostprocessConfig::default() };
        match predict_instances(&prob, &fg, &flow, [f, h, w], &cfg) {
            Ok(out) => {
                prop_assert!(f >= 2);
                prop_assert!(out.centres.len() <= 3);
                prop_assert!(out.ids[..h * w].iter().all(|&i| i == 0));
                for (i, &id) in out.ids.iter().enumerate() {
                    prop_assert!(id >= 0 && id as usize <= out.centres.len());
                    if !fg[i] { prop_assert_eq!(id, 0); }
                }
            }
            Err(_) => prop_assert!(f < 2),
        }
    }

    #[test]
    fn zero_flow_warp_is_masking(
        (h, w) in (1usize..6, 1usize..6),
        seed in any::<u64>(),
    ) {
        let n = h * w;
        let prev: Vec<i32> = (0..n).map(|i| ((seed >> (i % 60)) & 3) as i32).collect();
        let fg: Vec<bool> = (0..n).map(|i| (seed >> ((i + 7) % 64)) & 1 == 1).collect();
        let out = warp_nearest(&prev, &vec![0.0; 2 * n], &fg, h, w, Some(255.0)).unwrap();
        for i in 0..n {
            prop_assert_eq!(out[i], if fg[i] { prev[i] } else { 0 });
        }
    }
}
