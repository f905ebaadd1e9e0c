//! Golden tests against the independent NumPy reference.
//!
//! Golden data: `tests/golden/` (`pq_*`, `post_*` npy files + `expected.json`), produced by
//! `python3 reference/eval_reference.py --selftest --golden crates/bhu-eval/tests/golden/`
//! (NumPy 2.4.6), run from the workspace root.
//!
//! Panoptic counts (TP, FP, FN, background TP, semantic TP/FP/FN) must be exact; Σ IoU and the
//! scores agree to 1e-9 relative (both sides sum float64 quotients, in different orders).
//! Post-processed instance maps must be identical.

use bhu_eval::postprocess::{find_instance_centres, predict_instances, PostprocessConfig};
use bhu_eval::{IouAccumulator, PanopticAccumulator, TemporalMatcher};
use bhu_npy::{read_file, NpyArray, NpyData};
use serde_json::Value;
use std::path::PathBuf;

fn dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden"))
}

fn expected() -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir().join("expected.json")).unwrap()).unwrap()
}

fn npy(name: &str) -> NpyArray {
    read_file(dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn ids(a: &NpyArray) -> Vec<i64> {
    match &a.data {
        NpyData::I32(v) => v.iter().map(|&x| x as i64).collect(),
        NpyData::I64(v) => v.clone(),
        other => panic!("instance maps must be int32/int64, got {}", other.descr()),
    }
}

fn shape4(a: &NpyArray) -> [usize; 4] {
    a.shape.as_slice().try_into().expect("4-D")
}

fn u(v: &Value, k: &str) -> u64 {
    v[k].as_u64()
        .unwrap_or_else(|| panic!("{k} missing in {v}"))
}

fn f(v: &Value, k: &str) -> f64 {
    v[k].as_f64()
        .unwrap_or_else(|| panic!("{k} missing in {v}"))
}

fn close(a: f64, b: f64, what: &str) {
    assert!(
        (a - b).abs() <= 1e-9 * a.abs().max(b.abs()).max(1e-300),
        "{what}: {a} vs {b}"
    );
}

#[test]
fn panoptic_and_iou_match_reference() {
    let exp = expected();
    let cases = exp["panoptic"].as_array().unwrap();
    assert!(cases.len() >= 10);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let pred_a = npy(case["pred"].as_str().unwrap());
        let gt_a = npy(case["gt"].as_str().unwrap());
        assert_eq!(pred_a.shape, gt_a.shape, "{name}");
        let shape = shape4(&gt_a);
        let mut acc = PanopticAccumulator::new();
        let mut iou = IouAccumulator::new();
        // Through the dtype of the file (i32 or i64) and through i64.
        match (&pred_a.data, &gt_a.data) {
            (NpyData::I32(p), NpyData::I32(g)) => {
                acc.update_batch(p, g, shape).unwrap();
                iou.update_ids(p, g).unwrap();
            }
            (NpyData::I64(p), NpyData::I64(g)) => {
                acc.update_batch(p, g, shape).unwrap();
                iou.update_ids(p, g).unwrap();
            }
            _ => panic!("{name}: mixed dtypes"),
        }
        let v = acc.vehicles;
        assert_eq!(
            (v.tp, v.fp, v.fn_),
            (u(case, "tp"), u(case, "fp"), u(case, "fn")),
            "{name}: vehicle TP/FP/FN"
        );
        close(v.iou_sum, f(case, "iou_sum"), &format!("{name}: iou_sum"));
        assert_eq!(acc.background.tp, u(case, "background_tp"), "{name}");
        assert_eq!((acc.background.fp, acc.background.fn_), (0, 0), "{name}");
        close(
            acc.background.iou_sum,
            f(case, "background_iou_sum"),
            &format!("{name}: background iou_sum"),
        );
        let s = acc.scores();
        close(s.pq, f(case, "pq"), &format!("{name}: pq"));
        close(s.sq, f(case, "sq"), &format!("{name}: sq"));
        close(s.rq, f(case, "rq"), &format!("{name}: rq"));
        close(s.denominator, f(case, "denominator"), &format!("{name}: D"));
        assert_eq!(
            (iou.tp, iou.fp, iou.fn_),
            (
                u(case, "semantic_tp"),
                u(case, "semantic_fp"),
                u(case, "semantic_fn")
            ),
            "{name}: semantic counts"
        );
        close(iou.iou(), f(case, "iou"), &format!("{name}: iou"));

        // Frame-by-frame through the public TemporalMatcher gives the same totals.
        let (p, g) = (ids(&pred_a), ids(&gt_a));
        let [s_n, f_n, h, w] = shape;
        let mut m = TemporalMatcher::new();
        let mut total = bhu_eval::FrameCounts::default();
        for s_i in 0..s_n {
            m.reset();
            for t in 0..f_n {
                let r = (s_i * f_n + t) * h * w..(s_i * f_n + t + 1) * h * w;
                total += m.frame(&p[r.clone()], &g[r]).unwrap();
            }
        }
        assert_eq!(
            (total.vehicles.tp, total.vehicles.fp, total.vehicles.fn_),
            (v.tp, v.fp, v.fn_),
            "{name}: frame API"
        );
        close(
            total.vehicles.iou_sum,
            v.iou_sum,
            &format!("{name}: frame API"),
        );
    }
}

fn f32s(a: &NpyArray) -> Vec<f32> {
    match &a.data {
        NpyData::F32(v) => v.clone(),
        other => panic!("expected float32, got {}", other.descr()),
    }
}

fn bools(a: &NpyArray) -> Vec<bool> {
    match &a.data {
        NpyData::Bool(v) => v.clone(),
        other => panic!("expected bool, got {}", other.descr()),
    }
}

#[test]
fn postprocess_matches_reference() {
    let exp = expected();
    let cases = exp["postprocess"].as_array().unwrap();
    assert!(cases.len() >= 2);
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let prob_a = npy(case["prob"].as_str().unwrap());
        let fg = bools(&npy(case["fg"].as_str().unwrap()));
        let flow = f32s(&npy(case["flow"].as_str().unwrap()));
        let want = npy(case["ids"].as_str().unwrap());
        let shape: [usize; 3] = prob_a.shape.as_slice().try_into().unwrap();
        let prob = f32s(&prob_a);
        let config = PostprocessConfig {
            centre_threshold: f(case, "centre_threshold") as f32,
            nms_kernel_size: u(case, "nms_kernel_size") as usize,
            max_centres: u(case, "max_centres") as usize,
            flow_ignore_value: Some(255.0),
        };
        let got = predict_instances(&prob, &fg, &flow, shape, &config).unwrap();
        let want_centres: Vec<(usize, usize)> = case["centres"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| {
                (
                    c[0].as_u64().unwrap() as usize,
                    c[1].as_u64().unwrap() as usize,
                )
            })
            .collect();
        assert_eq!(got.centres, want_centres, "{name}: centres");
        let [_, h, w] = shape;
        assert_eq!(
            find_instance_centres(&prob[..h * w], h, w, 0.1, 7).unwrap(),
            want_centres,
            "{name}"
        );
        let want_ids: Vec<i32> = ids(&want).into_iter().map(|x| x as i32).collect();
        assert_eq!(want.shape, shape.to_vec(), "{name}");
        if got.ids != want_ids {
            let n = h * w;
            for t in 0..shape[0] {
                let diff = (0..n)
                    .filter(|&i| got.ids[t * n + i] != want_ids[t * n + i])
                    .count();
                eprintln!("{name}: frame {t}: {diff} pixels differ");
            }
            panic!("{name}: instance ids differ from the reference");
        }
        let t0_max = got.ids[h * w..2 * h * w].iter().copied().max().unwrap_or(0);
        assert_eq!(t0_max as u64, u(case, "n_instances_t0"), "{name}");
        assert!(
            got.ids[..h * w].iter().all(|&x| x == 0),
            "{name}: t-1 frame"
        );
    }
}

#[test]
fn two_blobs_ids_propagate() {
    // Beyond equality with the reference: both vehicles keep one id over t0..t+2, the object
    // appearing at frame 2 with no source stays background.
    let prob = f32s(&npy("post_two_blobs_prob.npy"));
    let fg = bools(&npy("post_two_blobs_fg.npy"));
    let flow = f32s(&npy("post_two_blobs_flow.npy"));
    let shape = [4, 24, 24];
    let out = predict_instances(&prob, &fg, &flow, shape, &PostprocessConfig::default()).unwrap();
    let n = 24 * 24;
    for t in 1..4 {
        let frame = &out.ids[t * n..(t + 1) * n];
        let mut present: Vec<i32> = frame.iter().copied().filter(|&x| x > 0).collect();
        present.sort_unstable();
        present.dedup();
        assert_eq!(present, vec![1, 2], "frame {t}");
    }
    // The newcomer at rows 20..22, columns 2..4 of frame 2.
    for r in 20..22 {
        for c in 2..4 {
            assert_eq!(out.ids[2 * n + r * 24 + c], 0);
        }
    }
}
