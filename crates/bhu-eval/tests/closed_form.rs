//! Closed-form cases of FIERY's panoptic and IoU semantics, worked out by hand.
//!
//! Maps are written as strings, one character per pixel ('.' = background, a digit or letter =
//! an instance id), frames separated by '|', rows by '/'.

use bhu_eval::{EvalError, IouAccumulator, PanopticAccumulator, PanopticCounts};

/// Parses "ab./a../...|..." into ([frames, H, W], ids).
fn map(text: &str) -> ([usize; 3], Vec<i64>) {
    let frames: Vec<&str> = text.split('|').collect();
    let rows: Vec<&str> = frames[0].split('/').collect();
    let (h, w) = (rows.len(), rows[0].len());
    let mut ids = Vec::new();
    for f in &frames {
        let rows: Vec<&str> = f.split('/').collect();
        assert_eq!(rows.len(), h);
        for r in rows {
            assert_eq!(r.len(), w, "{text}");
            ids.extend(r.chars().map(|c| match c {
                '.' => 0,
                d => d.to_digit(36).unwrap() as i64,
            }));
        }
    }
    ([frames.len(), h, w], ids)
}

fn pq(pred: &str, gt: &str) -> (PanopticCounts, PanopticCounts) {
    let (shape, p) = map(pred);
    let (shape_g, g) = map(gt);
    assert_eq!(shape, shape_g);
    let mut acc = PanopticAccumulator::new();
    let c = acc.update_sequence(&p, &g, shape).unwrap();
    assert_eq!(c.vehicles, acc.vehicles);
    (c.vehicles, c.background)
}

fn counts(c: &PanopticCounts) -> (u64, u64, u64) {
    (c.tp, c.fp, c.fn_)
}

fn near(a: f64, b: f64) {
    assert!((a - b).abs() < 1e-12, "{a} vs {b}");
}

#[test]
fn perfect_prediction_with_other_ids() {
    let (v, bg) = pq("77./..9|77./.99", "11./..2|11./.22");
    assert_eq!(counts(&v), (4, 0, 0));
    near(v.iou_sum, 4.0);
    assert_eq!(bg.tp, 2);
    let s = v.scores();
    assert_eq!((s.pq, s.sq, s.rq), (1.0, 1.0, 1.0));
}

#[test]
fn identity_switch_and_switch_back() {
    // Pred ids 5, 6, 6, 5 for one target: frame 1 and frame 3 are switches.
    let (v, _) = pq("55.|66.|66.|55.", "11.|11.|11.|11.");
    assert_eq!(counts(&v), (2, 2, 2));
    // D = 2 + 1 + 1 = 4.
    let s = v.scores();
    near(s.pq, 0.5);
    near(s.sq, 1.0);
    near(s.rq, 0.5);
    near(s.denominator, 4.0);
}

#[test]
fn one_pred_id_may_follow_two_targets() {
    // Target 1 then target 2, both predicted as 5: only the target side is checked.
    let (v, _) = pq("55..|..55", "11..|..22");
    assert_eq!(counts(&v), (2, 0, 0));
    // The mirror image is a switch: target 5 is matched to 1, then to 2.
    let (v, _) = pq("11..|..22", "55..|..55");
    assert_eq!(counts(&v), (1, 1, 1));
}

#[test]
fn mapping_persists_over_gaps_and_resets_between_sequences() {
    // Target 1 vanishes in frame 1 and returns predicted as 7: a switch.
    let (v, _) = pq("55.|...|77.", "11.|...|11.");
    assert_eq!(counts(&v), (1, 1, 1));
    // The same two frames as two sequences: no switch.
    let (_, p) = map("55.|77.");
    let (_, g) = map("11.|11.");
    let mut acc = PanopticAccumulator::new();
    acc.update_batch(&p, &g, [2, 1, 1, 3]).unwrap();
    assert_eq!(counts(&acc.vehicles), (2, 0, 0));
    // As one sequence of two frames: a switch.
    let mut acc = PanopticAccumulator::new();
    acc.update_batch(&p, &g, [1, 2, 1, 3]).unwrap();
    assert_eq!(counts(&acc.vehicles), (1, 1, 1));
}

#[test]
fn iou_exactly_half_is_no_match() {
    // |G| = 4, |P| = 2 inside: IoU = 2/4.
    let (v, _) = pq("33..", "1111");
    assert_eq!(counts(&v), (0, 1, 1));
    // 5/9 > 1/2: a match with IoU 5/9.
    let (v, _) = pq("33333....", "111111111");
    assert_eq!(counts(&v), (1, 0, 0));
    near(v.iou_sum, 5.0 / 9.0);
    // 4/9 < 1/2.
    let (v, _) = pq("3333.....", "111111111");
    assert_eq!(counts(&v), (0, 1, 1));
    // Shifted: G = {0..3}, P = {1..4}: inter 3, union 5, IoU 0.6.
    let (v, _) = pq(".3333", "1111.");
    assert_eq!(counts(&v), (1, 0, 0));
    near(v.iou_sum, 0.6);
}

#[test]
fn splits_and_merges() {
    // One target, two halves predicted: IoU 1/2 each → FN 1, FP 2.
    let (v, _) = pq("3344", "1111");
    assert_eq!(counts(&v), (0, 2, 1));
    // Two targets merged into one prediction: FN 2, FP 1.
    let (v, _) = pq("3333", "1122");
    assert_eq!(counts(&v), (0, 1, 2));
    // Uneven split: the larger part (3/4) matches, the smaller is a false positive.
    let (v, _) = pq("3334", "1111");
    assert_eq!(counts(&v), (1, 1, 0));
    near(v.iou_sum, 0.75);
}

#[test]
fn empty_frames() {
    // Nothing anywhere: only the background matches.
    let (v, bg) = pq("....", "....");
    assert_eq!(counts(&v), (0, 0, 0));
    assert_eq!((bg.tp, bg.fp, bg.fn_), (1, 0, 0));
    near(bg.iou_sum, 1.0);
    let s = v.scores();
    assert_eq!((s.pq, s.sq, s.rq, s.denominator), (0.0, 0.0, 0.0, 0.0));
    // Only ground truth, only prediction.
    let (v, _) = pq("....", ".11.");
    assert_eq!(counts(&v), (0, 0, 1));
    let (v, _) = pq(".22.", "....");
    assert_eq!(counts(&v), (0, 1, 0));
    // All foreground on both sides: no background segment, hence no background TP.
    let (v, bg) = pq("1122", "3344");
    assert_eq!(counts(&v), (2, 0, 0));
    assert_eq!(bg.tp, 0);
    // Background IoU 1/3 (gt background 3 px, pred background 1 px): no background TP.
    let (_, bg) = pq("111.", "1...");
    assert_eq!(bg.tp, 0);
}

#[test]
fn switch_with_the_old_pred_still_present() {
    // Frame 1: target 1 matches pred 6 (switch: FN + FP), the old pred 5 sits elsewhere
    // unmatched (FP).
    let (v, _) = pq("55..|66.5", "11..|11..");
    assert_eq!(counts(&v), (1, 2, 1));
}

#[test]
fn counts_identity() {
    // Every present target is TP or FN once per frame; every present pred is TP or FP.
    let pred = "55..7/..9..|66..7/.99..|6...7/.....";
    let gt = "11.../..2..|11..3/.22..|1...3/..22.";
    let (v, _) = pq(pred, gt);
    let (_, p) = map(pred);
    let (shape, g) = map(gt);
    let present = |ids: &[i64]| -> u64 {
        (0..shape[0])
            .map(|t| {
                let f = &ids[t * shape[1] * shape[2]..(t + 1) * shape[1] * shape[2]];
                let mut u: Vec<i64> = f.iter().copied().filter(|&x| x > 0).collect();
                u.sort_unstable();
                u.dedup();
                u.len() as u64
            })
            .sum()
    };
    assert_eq!(v.tp + v.fn_, present(&g));
    assert_eq!(v.tp + v.fp, present(&p));
}

#[test]
fn semantic_iou_is_pooled_not_averaged() {
    // Frame 0: IoU 1/1; frame 1: IoU 1/3. Pooled: 2 / (2 + 1 + 1) = 0.5, the mean would be 2/3.
    let mut acc = IouAccumulator::new();
    acc.update_ids(&[1i32, 0, 0], &[2i32, 0, 0]).unwrap();
    acc.update_ids(&[1i32, 1, 0], &[0i32, 1, 1]).unwrap();
    assert_eq!((acc.tp, acc.fp, acc.fn_), (2, 1, 1));
    near(acc.iou(), 0.5);
}

#[test]
fn large_and_sparse_ids() {
    let big = [i64::MAX, i64::MAX, 0, 1 << 40, 0, 3];
    let pred = [1_000_000_000, 1_000_000_000, 0, 17, 0, 2_147_483_647];
    let mut acc = PanopticAccumulator::new();
    acc.update_sequence(&pred, &big, [1, 2, 3]).unwrap();
    assert_eq!(counts(&acc.vehicles), (3, 0, 0));
    let p32: Vec<i32> = pred.iter().map(|&x| x as i32).collect();
    let g32 = [2_000_000_000i32, 2_000_000_000, 0, 5, 0, 9];
    let mut acc = PanopticAccumulator::new();
    acc.update_sequence(&p32, &g32, [1, 2, 3]).unwrap();
    assert_eq!(counts(&acc.vehicles), (3, 0, 0));
}

#[test]
fn bad_input_is_an_error_and_adds_nothing() {
    let mut acc = PanopticAccumulator::new();
    acc.update_sequence(&[1i32, 0], &[1i32, 0], [1, 1, 2])
        .unwrap();
    let before = acc.vehicles;
    let e = acc
        .update_sequence(&[1i32, 0, 0, 0], &[1i32, 0, -3, 0], [2, 1, 2])
        .unwrap_err();
    assert_eq!(
        e,
        EvalError::NegativeId {
            side: "ground truth",
            id: -3,
            index: 2
        }
    );
    assert!(e.to_string().contains("ground truth"));
    let e = acc
        .update_batch(&[0i32; 8], &[0i32; 8], [1, 2, 2, 3])
        .unwrap_err();
    assert!(matches!(
        e,
        EvalError::ShapeMismatch {
            expected: 12,
            len: 8,
            ..
        }
    ));
    assert_eq!(acc.vehicles, before);
}
