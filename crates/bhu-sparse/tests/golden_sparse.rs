//! Golden tests against the independent NumPy reference.
//!
//! Golden data: `tests/golden/` (npy files + `sparse_golden.json`), produced by
//! `python3 reference/sparse_reference.py golden --out crates/bhu-sparse/tests/golden/`
//! (NumPy 2.4.6; the script runs its self-test first).

use bhu_npy::read_file;
use bhu_sparse::image::Image;
use bhu_sparse::importance::ImportanceMap;
use bhu_sparse::packet;
use bhu_sparse::recon::{push_pull, reconstruct, ReconForm, ReconParams};
use bhu_sparse::score::{scores, ScoreKind};
use bhu_sparse::select::{mask_of, select_top_k};
use serde_json::Value;
use std::collections::HashMap;
use std::path::PathBuf;

fn dir() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/golden"))
}

fn golden() -> Value {
    serde_json::from_str(&std::fs::read_to_string(dir().join("sparse_golden.json")).unwrap())
        .unwrap()
}

fn npy(name: &str) -> bhu_npy::NpyArray {
    read_file(dir().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn f64s(name: &str) -> Vec<f64> {
    npy(name).data.to_f64().unwrap()
}

fn str_of<'a>(v: &'a Value, k: &str) -> &'a str {
    v[k].as_str().unwrap()
}

fn images(g: &Value) -> HashMap<String, Image> {
    g["images"]
        .as_array()
        .unwrap()
        .iter()
        .map(|im| {
            let a = npy(str_of(im, "file_f32"));
            let data = match a.data {
                bhu_npy::NpyData::F32(v) => v,
                _ => panic!("f32 image"),
            };
            let (c, h, w) = (a.shape[0], a.shape[1], a.shape[2]);
            (
                str_of(im, "name").to_string(),
                Image::new(c, h, w, data).unwrap(),
            )
        })
        .collect()
}

fn maps(g: &Value) -> HashMap<String, ImportanceMap> {
    g["importance_cases"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            let a = npy(str_of(c, "file"));
            let m = ImportanceMap::from_npy(&a).unwrap();
            (str_of(c, "name").to_string(), m)
        })
        .collect()
}

#[test]
fn gradient_importance_is_bit_identical() {
    let g = golden();
    let imgs = images(&g);
    for c in g["importance_cases"].as_array().unwrap() {
        if str_of(c, "kind") != "gradient" {
            continue;
        }
        let ours = ImportanceMap::gradient(&imgs[str_of(c, "image")]);
        assert_eq!(ours.data, f64s(str_of(c, "file")), "{}", c["name"]);
    }
}

#[test]
fn scores_match_reference() {
    let g = golden();
    let m = maps(&g);
    for c in g["score_cases"].as_array().unwrap() {
        let kind: ScoreKind = str_of(c, "variant").parse().unwrap();
        let ours = scores(&m[str_of(c, "importance")], kind);
        let want = f64s(str_of(c, "file"));
        if c["exact"].as_bool().unwrap() {
            assert_eq!(ours, want, "{}", c["name"]);
        } else {
            for (a, b) in ours.iter().zip(&want) {
                assert!((a - b).abs() < 1e-12, "{}: {a} vs {b}", c["name"]);
            }
        }
    }
}

#[test]
fn selections_match_reference_exactly() {
    let g = golden();
    for c in g["selection_cases"].as_array().unwrap() {
        let s = f64s(str_of(c, "score_file"));
        let idx = select_top_k(&s, c["kappa"].as_f64().unwrap()).unwrap();
        assert_eq!(idx.len() as u64, c["n"].as_u64().unwrap(), "{}", c["name"]);
        let want = match npy(str_of(c, "file")).data {
            bhu_npy::NpyData::U8(v) => v,
            _ => panic!("u8 mask"),
        };
        assert_eq!(mask_of(&idx, s.len()), want, "{}", c["name"]);
    }
}

fn sparse_image(shape: &[usize], vhat_file: &str) -> Image {
    let v: Vec<f32> = f64s(vhat_file).iter().map(|&x| x as f32).collect();
    Image::new(shape[0], shape[1], shape[2], v).unwrap()
}

fn mask(file: &str) -> Vec<u8> {
    match npy(file).data {
        bhu_npy::NpyData::U8(v) => v,
        _ => panic!("u8 mask"),
    }
}

fn shape(v: &Value) -> Vec<usize> {
    v["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_u64().unwrap() as usize)
        .collect()
}

#[test]
fn push_pull_matches_reference() {
    let g = golden();
    for c in g["pushpull_cases"].as_array().unwrap() {
        let sparse = sparse_image(&shape(c), str_of(c, "vhat_file"));
        let ours = push_pull(&sparse, &mask(str_of(c, "mask_file")));
        for (a, b) in ours.data.iter().zip(f64s(str_of(c, "file"))) {
            assert!((*a as f64 - b).abs() < 1e-5, "{}: {a} vs {b}", c["name"]);
        }
    }
}

#[test]
fn reconstructions_match_reference() {
    let g = golden();
    for c in g["reconstruction_cases"].as_array().unwrap() {
        let sparse = sparse_image(&shape(c), str_of(c, "vhat_file"));
        let m = mask(str_of(c, "mask_file"));
        for (key, out) in c["outputs"].as_object().unwrap() {
            let params = ReconParams {
                sigma: c["sigma"].as_f64().unwrap() as f32,
                radius: Some(c["radius"].as_u64().unwrap() as usize),
                form: if str_of(out, "form") == "formula" {
                    ReconForm::Formula
                } else {
                    ReconForm::Masked
                },
                keep_received: out["keep_received"].as_bool().unwrap(),
            };
            let ours = reconstruct(&sparse, &m, &params).unwrap();
            for (a, b) in ours.data.iter().zip(f64s(str_of(out, "file"))) {
                assert!(
                    (*a as f64 - b).abs() < 1e-5,
                    "{} {key}: {a} vs {b}",
                    c["name"]
                );
            }
        }
    }
}

#[test]
fn quantised_values_match_reference() {
    let g = golden();
    let imgs = images(&g);
    for c in g["sparse_cases"].as_array().unwrap() {
        let img = &imgs[str_of(c, "image")];
        let bits = c["bits"].as_u64().unwrap() as u8;
        let m = mask(str_of(c, "mask_file"));
        let q = npy(str_of(c, "q_file")).data.to_f64().unwrap();
        let n = img.pixels();
        for ch in 0..img.channels {
            for p in 0..n {
                let want = if m[p] == 1 { q[ch * n + p] as u16 } else { 0 };
                let got = if m[p] == 1 {
                    packet::quantize(img.data[ch * n + p], bits)
                } else {
                    0
                };
                assert_eq!(got, want, "{} c{ch} p{p}", c["name"]);
            }
        }
    }
}

#[test]
fn packets_are_byte_identical_to_reference() {
    let g = golden();
    let imgs = images(&g);
    for c in g["packet_cases"].as_array().unwrap() {
        let img = &imgs[str_of(c, "image")];
        let m = mask(str_of(c, "mask_file"));
        let idx: Vec<u32> = (0..m.len() as u32)
            .filter(|&p| m[p as usize] == 1)
            .collect();
        let kappa = c["kappa"].as_f64().unwrap() as f32;
        let bits = c["bits"].as_u64().unwrap() as u8;
        let (uav, frame) = (
            c["uav"].as_u64().unwrap() as u16,
            c["frame"].as_u64().unwrap() as u32,
        );
        let want = match npy(str_of(c, "file")).data {
            bhu_npy::NpyData::U8(v) => v,
            _ => panic!("u8 packet"),
        };
        let forced = match c["forced_coding"].as_str() {
            None => None,
            Some("bitmap") => Some(packet::IndexCodingKind::Bitmap),
            Some("varint") => Some(packet::IndexCodingKind::DeltaVarint),
            Some(_) => Some(packet::IndexCodingKind::DeltaRice),
        };
        let ours = packet::encode_with(uav, frame, img, &idx, kappa, bits, forced).unwrap();
        assert_eq!(ours, want, "{}", c["name"]);
        let back = packet::decode(&want).unwrap();
        assert_eq!(back.indices, idx);
    }
}
