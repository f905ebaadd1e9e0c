//! End-to-end tests of `bhu metrics`: the JSON contract against the golden numbers of the
//! independent NumPy reference (`crates/bhu-eval/tests/golden/expected.json`, produced by
//! `python3 reference/eval_reference.py --selftest --golden crates/bhu-eval/tests/golden/`), the
//! human table, accepted dtypes, and clean failures on bad input.

use serde_json::Value;
use std::path::{Path, PathBuf};

mod common;
use common::{assert_close, f64_of, fails, npy_bytes, ok, ok_json, tmp, write};

fn golden_dir() -> PathBuf {
    PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../bhu-eval/tests/golden"
    ))
}

fn golden() -> Value {
    let text = std::fs::read_to_string(golden_dir().join("expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

fn i32_body(v: &[i32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

fn i64_body(v: &[i64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[test]
fn json_matches_the_golden_numbers() {
    let dir = tmp();
    let exp = golden();
    let cases = exp["panoptic"].as_array().unwrap();
    assert!(!cases.is_empty());
    for case in cases {
        let name = case["name"].as_str().unwrap();
        let pred = golden_dir().join(case["pred"].as_str().unwrap());
        let gt = golden_dir().join(case["gt"].as_str().unwrap());
        let out = ok_json(
            &["metrics", "--pred", s(&pred), "--gt", s(&gt), "--json"],
            dir.path(),
        );
        let mut keys: Vec<&str> = out
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        keys.sort_unstable();
        assert_eq!(keys, ["fn", "fp", "iou", "pq", "rq", "sq", "tp"], "{name}");
        for k in ["tp", "fp", "fn"] {
            assert_eq!(
                out[k].as_u64(),
                case[k].as_u64(),
                "{name}: {k} must be the same integer"
            );
        }
        for k in ["iou", "pq", "sq", "rq"] {
            assert_close(
                f64_of(&out[k]),
                f64_of(&case[k]),
                1e-9,
                &format!("{name}: {k}"),
            );
        }
    }
}

#[test]
fn human_table() {
    let dir = tmp();
    let pred = golden_dir().join("pq_id_swap_pred.npy");
    let gt = golden_dir().join("pq_id_swap_gt.npy");
    let text = ok(&["metrics", "--pred", s(&pred), "--gt", s(&gt)], dir.path());
    for word in ["IoU", "PQ", "SQ", "RQ", "TP 11", "FP 4", "FN 4", "0.7333"] {
        assert!(text.contains(word), "missing {word:?} in:\n{text}");
    }
}

#[test]
fn mixed_and_narrow_dtypes_are_accepted() {
    let dir = tmp();
    // One sequence, two frames of 1×4: target 1 predicted 5 then 6 (a switch).
    let gt = [1i64, 1, 0, 0, 1, 1, 0, 0];
    let pred = [5i32, 5, 0, 0, 6, 6, 0, 0];
    let shape = [1, 2, 1, 4];
    let g = write(
        dir.path(),
        "gt.npy",
        npy_bytes("<i8", &shape, &i64_body(&gt)),
    );
    let p = write(
        dir.path(),
        "pred.npy",
        npy_bytes("<i4", &shape, &i32_body(&pred)),
    );
    let out = ok_json(
        &["metrics", "--pred", s(&p), "--gt", s(&g), "--json"],
        dir.path(),
    );
    assert_eq!(
        (out["tp"].as_u64(), out["fp"].as_u64(), out["fn"].as_u64()),
        (Some(1), Some(1), Some(1))
    );
    assert_close(f64_of(&out["pq"]), 0.5, 1e-12, "pq");
    assert_close(f64_of(&out["iou"]), 1.0, 1e-12, "iou");
    let p8 = write(
        dir.path(),
        "pred_u8.npy",
        npy_bytes("|u1", &shape, &[5, 5, 0, 0, 5, 5, 0, 0]),
    );
    let out = ok_json(
        &["metrics", "--pred", s(&p8), "--gt", s(&g), "--json"],
        dir.path(),
    );
    assert_eq!(out["tp"].as_u64(), Some(2));
    assert_close(f64_of(&out["pq"]), 1.0, 1e-12, "pq");
}

#[test]
fn empty_sets_score_zero() {
    let dir = tmp();
    let shape = [2, 1, 2, 2];
    let z = write(
        dir.path(),
        "z.npy",
        npy_bytes("<i4", &shape, &i32_body(&[0; 8])),
    );
    let out = ok_json(
        &["metrics", "--pred", s(&z), "--gt", s(&z), "--json"],
        dir.path(),
    );
    for k in ["iou", "pq", "sq", "rq"] {
        assert_eq!(f64_of(&out[k]), 0.0, "{k}");
    }
}

#[test]
fn empty_arrays_are_refused() {
    // No sequence, no frame or no pixel: nothing was measured, so no score (not IoU 0).
    let dir = tmp();
    let good = write(
        dir.path(),
        "good.npy",
        npy_bytes("<i4", &[1, 1, 2, 2], &i32_body(&[0, 1, 1, 0])),
    );
    for (name, shape) in [
        ("seq0.npy", [0, 3, 4, 4]),
        ("frames0.npy", [1, 0, 4, 4]),
        ("rows0.npy", [1, 3, 0, 4]),
        ("cols0.npy", [1, 3, 4, 0]),
    ] {
        let e = write(dir.path(), name, npy_bytes("<i4", &shape, &[]));
        fails(
            &["metrics", "--pred", s(&e), "--gt", s(&e), "--json"],
            dir.path(),
            &["--pred", name, "empty", "≥ 1"],
        );
        fails(
            &["metrics", "--pred", s(&good), "--gt", s(&e)],
            dir.path(),
            &["--gt", name, "empty"],
        );
    }
}

#[test]
fn bad_input_fails_cleanly_naming_the_file() {
    let dir = tmp();
    let d = dir.path();
    let shape = [1, 1, 2, 2];
    let good = write(
        d,
        "good.npy",
        npy_bytes("<i4", &shape, &i32_body(&[0, 1, 1, 0])),
    );
    let g = s(&good);

    // Missing file.
    fails(
        &["metrics", "--pred", "nope.npy", "--gt", g, "--json"],
        d,
        &["--pred", "nope.npy"],
    );
    fails(
        &["metrics", "--pred", g, "--gt", "missing_gt.npy"],
        d,
        &["--gt", "missing_gt.npy"],
    );
    // Not an .npy file at all.
    let junk = write(d, "junk.npy", b"this is not numpy");
    fails(
        &["metrics", "--pred", s(&junk), "--gt", g],
        d,
        &["junk.npy"],
    );
    // Float ids.
    let f = write(d, "float.npy", npy_bytes("<f4", &shape, &[0u8; 16]));
    fails(
        &["metrics", "--pred", s(&f), "--gt", g],
        d,
        &["float.npy", "int32", "<f4"],
    );
    // Wrong number of dimensions.
    let three = write(
        d,
        "three.npy",
        npy_bytes("<i4", &[1, 2, 2], &i32_body(&[0; 4])),
    );
    fails(
        &["metrics", "--pred", g, "--gt", s(&three)],
        d,
        &["--gt", "three.npy", "4 dimensions"],
    );
    // Shapes differ.
    let other = write(
        d,
        "other.npy",
        npy_bytes("<i4", &[1, 2, 2, 2], &i32_body(&[0; 8])),
    );
    fails(
        &["metrics", "--pred", s(&other), "--gt", g],
        d,
        &["other.npy", "good.npy", "shape"],
    );
    // Negative ids, on either side, with their position.
    let neg = write(
        d,
        "neg.npy",
        npy_bytes("<i4", &shape, &i32_body(&[0, 0, -2, 0])),
    );
    fails(
        &["metrics", "--pred", s(&neg), "--gt", g, "--json"],
        d,
        &["--pred", "neg.npy", "negative", "-2", "row 1, column 0"],
    );
    let neg64 = write(
        d,
        "neg64.npy",
        npy_bytes("<i8", &shape, &i64_body(&[0, -7, 0, 0])),
    );
    fails(
        &["metrics", "--pred", g, "--gt", s(&neg64)],
        d,
        &["--gt", "neg64.npy", "-7"],
    );
    // Missing argument (clap).
    fails(&["metrics", "--pred", g], d, &["--gt"]);
}
