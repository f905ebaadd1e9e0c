//! End-to-end tests of `bhu importance train | export | eval` on the hand-made fixture dataset:
//! the run directory, the exported maps (shape, range, names, accepted by `bhu sparsify`), the
//! eval JSON contract, and clean failures.

mod common;
use common::{fails, ok, ok_json, tmp};

#[test]
fn train_export_eval_contract() {
    let dir = tmp();
    let data = dir.path().join("data");
    bhu_scene::nuscenes::fixture::write_tiny_dataset(&data).unwrap();
    let run = dir.path().join("run");
    let (d, r) = (data.to_str().unwrap(), run.to_str().unwrap());
    ok(
        &[
            "importance",
            "train",
            "--data",
            d,
            "--out",
            r,
            "--epochs",
            "2",
            "--max-images",
            "6",
            "--batch-size",
            "3",
            "--channels",
            "4,8",
            "--seed",
            "3",
        ],
        dir.path(),
    );
    for f in [
        "importance.json",
        "train.json",
        "steps.csv",
        "model.safetensors",
    ] {
        assert!(run.join(f).is_file(), "{f} missing");
    }
    let steps = std::fs::read_to_string(run.join("steps.csv")).unwrap();
    let lines: Vec<&str> = steps.lines().collect();
    assert_eq!(lines[0], "step,epoch,loss,grad_norm");
    assert_eq!(lines.len(), 1 + 4, "2 epochs × 2 steps:\n{steps}");
    for l in &lines[1..] {
        let loss: f64 = l.split(',').nth(2).unwrap().parse().unwrap();
        assert!(loss.is_finite() && loss > 0.0);
    }
    let tj: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("train.json")).unwrap()).unwrap();
    assert_eq!(tj["images"], 6);

    // Export: one map and one image per val frame (scene-0002: 8 samples × 4 UAVs).
    let maps = dir.path().join("maps");
    let m = maps.to_str().unwrap();
    ok(
        &[
            "importance",
            "export",
            "--checkpoint",
            r,
            "--data",
            d,
            "--out",
            m,
            "--max-images",
            "5",
        ],
        dir.path(),
    );
    let ds = bhu_scene::nuscenes::Dataset::open(&data).unwrap();
    let mut npys: Vec<_> = std::fs::read_dir(&maps)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "npy"))
        .collect();
    npys.sort();
    assert_eq!(npys.len(), 5);
    let val_tokens: Vec<String> = ds
        .samples()
        .iter()
        .filter(|s| s.scene_name == "scene-0002")
        .flat_map(|s| s.cameras.iter().map(|c| c.sample_data_token.clone()))
        .collect();
    for p in &npys {
        let stem = p.file_stem().unwrap().to_str().unwrap();
        assert!(
            val_tokens.iter().any(|t| t == stem),
            "{stem} is not a val sample_data token"
        );
        let arr = bhu_npy::read_file(p).unwrap();
        assert_eq!(arr.shape, vec![224, 480]);
        let v = arr.data.to_f64().unwrap();
        assert!(matches!(arr.data, bhu_npy::NpyData::F64(_)));
        assert!(v.iter().all(|x| (0.0..=1.0).contains(x)));
        assert!(p.with_extension("png").is_file());
    }
    // bhu sparsify takes the map with its image.
    let first = &npys[0];
    let sp = dir.path().join("sp");
    let j = ok_json(
        &[
            "sparsify",
            "--image",
            first.with_extension("png").to_str().unwrap(),
            "--importance",
            first.to_str().unwrap(),
            "--kappa",
            "0.1",
            "--out",
            sp.to_str().unwrap(),
            "--json",
        ],
        dir.path(),
    );
    assert_eq!(j["selected"], (0.1f64 * 224.0 * 480.0).floor() as u64);

    // Eval: rows for φ_RGB and the gradient at each κ and score.
    let e = ok_json(
        &[
            "importance",
            "eval",
            "--checkpoint",
            r,
            "--data",
            d,
            "--kappas",
            "0.1,0.5",
            "--max-images",
            "6",
            "--json",
        ],
        dir.path(),
    );
    assert_eq!(e["images"], 6);
    let rows = e["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2 * 2 * 2);
    for row in rows {
        let kappa = row["kappa"].as_f64().unwrap();
        assert_eq!(row["images"], 6);
        assert_eq!(row["selected"], 6 * (kappa * 224.0 * 480.0).floor() as u64);
        let recall = row["vehicle_recall"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&recall));
        let sel_v = row["selected_vehicle_pixels"].as_f64().unwrap();
        let veh = row["vehicle_pixels"].as_f64().unwrap();
        assert!(veh > 0.0);
        assert!((recall - sel_v / veh).abs() < 1e-12);
        assert!(row["vehicle_psnr_db"].as_f64().unwrap() > 0.0);
        assert!(["phi_rgb", "gradient"].contains(&row["map"].as_str().unwrap()));
        assert!(["paper", "raw"].contains(&row["score"].as_str().unwrap()));
    }
    // More pixels sent → at least as many vehicle pixels kept, per map and score.
    for map in ["phi_rgb", "gradient"] {
        for score in ["paper", "raw"] {
            let at = |k: f64| {
                rows.iter()
                    .find(|r| {
                        r["map"] == map && r["score"] == score && r["kappa"].as_f64() == Some(k)
                    })
                    .unwrap()["selected_vehicle_pixels"]
                    .as_u64()
                    .unwrap()
            };
            assert!(at(0.5) >= at(0.1), "{map} {score}");
        }
    }
    // The table form.
    let table = ok(
        &[
            "importance",
            "eval",
            "--checkpoint",
            r,
            "--data",
            d,
            "--kappas",
            "0.2",
            "--max-images",
            "2",
        ],
        dir.path(),
    );
    assert!(
        table.contains("phi_rgb") && table.contains("gradient") && table.contains("vehicle recall")
    );
}

#[test]
fn clean_failures() {
    let dir = tmp();
    let data = dir.path().join("data");
    bhu_scene::nuscenes::fixture::write_tiny_dataset(&data).unwrap();
    let d = data.to_str().unwrap();
    let out = dir.path().join("o");
    let o = out.to_str().unwrap();
    fails(
        &[
            "importance",
            "train",
            "--data",
            "/nonexistent/x",
            "--out",
            o,
        ],
        dir.path(),
        &["dataset"],
    );
    fails(
        &[
            "importance",
            "train",
            "--data",
            d,
            "--out",
            o,
            "--channels",
            "4,0",
        ],
        dir.path(),
        &["channels"],
    );
    fails(
        &[
            "importance",
            "train",
            "--data",
            d,
            "--out",
            o,
            "--epochs",
            "0",
        ],
        dir.path(),
        &["epochs"],
    );
    fails(
        &["importance", "train", "--data", d, "--out", o, "--lr", "-1"],
        dir.path(),
        &["lr"],
    );
    fails(
        &[
            "importance",
            "eval",
            "--checkpoint",
            dir.path().to_str().unwrap(),
            "--data",
            d,
        ],
        dir.path(),
        &["importance.json"],
    );
    // A run directory without weights.
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(
        out.join("importance.json"),
        r#"{"channels": [4], "blocks_per_stage": 1, "prior": 0.05, "pos_weight": 10.0}"#,
    )
    .unwrap();
    fails(
        &[
            "importance",
            "export",
            "--checkpoint",
            o,
            "--data",
            d,
            "--out",
            o,
        ],
        dir.path(),
        &["model.safetensors"],
    );
    fails(
        &[
            "importance",
            "eval",
            "--checkpoint",
            o,
            "--data",
            d,
            "--kappas",
            "0,0.5",
        ],
        dir.path(),
        &["kappas"],
    );
    fails(
        &[
            "importance",
            "export",
            "--checkpoint",
            o,
            "--data",
            d,
            "--out",
            o,
            "--split",
            "test",
        ],
        dir.path(),
        &["split"],
    );
}

#[test]
fn train_refuses_a_non_empty_out() {
    let dir = tmp();
    let data = dir.path().join("data");
    bhu_scene::nuscenes::fixture::write_tiny_dataset(&data).unwrap();
    let run = dir.path().join("run");
    std::fs::create_dir(&run).unwrap();
    std::fs::write(run.join("notes.txt"), "an earlier run's files").unwrap();
    let (d, r) = (data.to_str().unwrap(), run.to_str().unwrap());
    fails(
        &[
            "importance",
            "train",
            "--data",
            d,
            "--out",
            r,
            "--epochs",
            "1",
            "--max-images",
            "2",
            "--batch-size",
            "2",
            "--channels",
            "4",
        ],
        dir.path(),
        &["--out", "run", "not empty", "another --out"],
    );
    let mut left: Vec<_> = std::fs::read_dir(&run)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    left.sort();
    assert_eq!(left, vec!["notes.txt"], "the existing --out was modified");
    assert_eq!(
        std::fs::read_to_string(run.join("notes.txt")).unwrap(),
        "an earlier run's files"
    );
}
