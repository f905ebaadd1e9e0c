//! End-to-end tests of `bhu train` and `bhu eval` on the hand-made fixture dataset with a tiny
//! model: the run directory, the eval JSON contract, the uplink cost, pictures, clean failures.

mod common;
use common::{fails, ok, ok_json, tmp};

/// Every part of the model present, every size tiny (a debug build trains it in seconds).
const TINY: &str = concat!(
    include_str!("../../bhu-perception/tests/data/tiny_model.toml"),
    "[train]\nepochs = 1\n[train.uplink]\nkappa = 0.25\n"
);

#[test]
fn train_then_eval_contract() {
    let dir = tmp();
    let data = dir.path().join("data");
    bhu_scene::nuscenes::fixture::write_tiny_dataset(&data).unwrap();
    let cfg = dir.path().join("tiny.toml");
    std::fs::write(&cfg, TINY).unwrap();
    let run = dir.path().join("run");
    let (c, d, r) = (
        cfg.to_str().unwrap(),
        data.to_str().unwrap(),
        run.to_str().unwrap(),
    );
    ok(
        &["train", "--config", c, "--data", d, "--out", r],
        dir.path(),
    );
    for f in [
        "config.toml",
        "metrics.csv",
        "steps.csv",
        "loss.png",
        "model.safetensors",
        "optimizer.bpk",
        "state.json",
    ] {
        assert!(run.join(f).is_file(), "run lacks {f}");
    }
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert!(metrics.starts_with("epoch,global_step,train_loss"));
    assert_eq!(metrics.lines().count(), 2, "{metrics}");

    let v = ok_json(
        &["eval", "--checkpoint", r, "--data", d, "--json"],
        dir.path(),
    );
    for key in ["iou", "vpq", "pq", "sq", "rq"] {
        let x = v[key].as_f64().unwrap_or_else(|| panic!("{key}: {v}"));
        assert!((0.0..=1.0).contains(&x), "{key} = {x}");
    }
    assert_eq!(v["range"], "long");
    assert_eq!(v["kappa"].as_f64(), Some(0.25));
    assert_eq!(v["uavs"], serde_json::json!([0, 1, 2, 3]));
    // The fixture's val scene: 8 samples → 2 sequences of 7.
    assert_eq!(v["sequences"].as_u64(), Some(2));
    let sparse_bits = v["uplink_bits_per_frame"].as_f64().unwrap();

    // One UAV sending whole images: C·M·X·Y = 3 · 8 · 224 · 480 bits per frame.
    let full = ok_json(
        &[
            "eval",
            "--checkpoint",
            r,
            "--data",
            d,
            "--kappa",
            "1",
            "--uavs",
            "0",
            "--json",
        ],
        dir.path(),
    );
    assert_eq!(full["uplink_bits_per_frame"].as_f64(), Some(2_580_480.0));
    assert_eq!(full["uavs"], serde_json::json!([0]));
    // Four UAVs at κ = 0.25 send real packets: more than a quarter of four raw images' bits
    // (indices cost too), less than all of them.
    assert!(sparse_bits > 4.0 * 0.25 * 2_580_480.0, "{sparse_bits}");
    assert!(sparse_bits < 4.0 * 2_580_480.0, "{sparse_bits}");

    let show = dir.path().join("show");
    ok(
        &[
            "eval",
            "--checkpoint",
            &run.join("model.safetensors").to_string_lossy(),
            "--data",
            d,
            "--show",
            "1",
            "--out",
            show.to_str().unwrap(),
        ],
        dir.path(),
    );
    let pngs: Vec<_> = std::fs::read_dir(&show)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "png"))
        .collect();
    assert_eq!(pngs.len(), 1);
    assert!(show.join("report.json").is_file());

    // The UAVs rank their pixels with φ_RGB (a tiny run of `bhu importance train`).
    let imp = dir.path().join("imp");
    let imp_s = imp.to_str().unwrap();
    ok(
        &[
            "importance",
            "train",
            "--data",
            d,
            "--out",
            imp_s,
            "--epochs",
            "1",
            "--max-images",
            "4",
            "--channels",
            "4,4",
        ],
        dir.path(),
    );
    let net = ok_json(
        &[
            "eval",
            "--checkpoint",
            r,
            "--data",
            d,
            "--importance",
            &format!("network:{imp_s}"),
            "--score",
            "raw",
            "--json",
        ],
        dir.path(),
    );
    assert_eq!(net["sequences"].as_u64(), Some(2));
    assert!(net["uplink_bits_per_frame"].as_f64().unwrap() > 4.0 * 0.25 * 2_580_480.0);
    fails(
        &[
            "eval",
            "--checkpoint",
            r,
            "--data",
            d,
            "--importance",
            "network:/nowhere",
        ],
        dir.path(),
        &["/nowhere", "importance.json"],
    );
    fails(
        &[
            "eval",
            "--checkpoint",
            r,
            "--data",
            d,
            "--importance",
            "sobel",
        ],
        dir.path(),
        &["--importance", "network:RUN_DIR"],
    );

    // Clean failures.
    fails(
        &["eval", "--checkpoint", r, "--data", d, "--kappa", "0"],
        dir.path(),
        &["kappa"],
    );
    fails(
        &["eval", "--checkpoint", r, "--data", d, "--uavs", "0,9"],
        dir.path(),
        &["UAV index 9"],
    );
    fails(
        &["eval", "--checkpoint", r, "--data", d, "--uavs", "zero"],
        dir.path(),
        &["--uavs"],
    );
    fails(
        &["eval", "--checkpoint", r, "--data", d, "--range", "medium"],
        dir.path(),
        &["range"],
    );
    fails(
        &[
            "eval",
            "--checkpoint",
            &dir.path().join("nothing").to_string_lossy(),
            "--data",
            d,
        ],
        dir.path(),
        &["config.toml"],
    );
    fails(
        &["train", "--config", c, "--data", d, "--out", r],
        dir.path(),
        &["not empty", "--resume"],
    );
    fails(
        &[
            "train",
            "--config",
            c,
            "--data",
            d,
            "--out",
            &dir.path().join("gpu").to_string_lossy(),
            "--device",
            "gpu",
        ],
        dir.path(),
        &["--features wgpu"],
    );
}

/// A start that failed before its first checkpoint leaves the config and the CSV headers; the
/// rerun without --resume reuses the folder, while a folder holding anything else (a checkpoint)
/// is still refused.
#[test]
fn a_failed_start_does_not_block_the_rerun() {
    let dir = tmp();
    let data = dir.path().join("data");
    bhu_scene::nuscenes::fixture::write_tiny_dataset(&data).unwrap();
    let cfg = dir.path().join("tiny.toml");
    std::fs::write(&cfg, TINY).unwrap();
    let run = dir.path().join("run");
    std::fs::create_dir_all(&run).unwrap();
    for f in ["config.toml", "metrics.csv", "steps.csv"] {
        std::fs::write(run.join(f), "left by a failed start\n").unwrap();
    }
    let (c, d, r) = (
        cfg.to_str().unwrap(),
        data.to_str().unwrap(),
        run.to_str().unwrap(),
    );
    ok(
        &["train", "--config", c, "--data", d, "--out", r],
        dir.path(),
    );
    assert!(run.join("state.json").is_file());
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert!(
        metrics.starts_with("epoch,global_step,train_loss"),
        "{metrics}"
    );
    // Now a real run: a fresh start into it is refused.
    fails(
        &["train", "--config", c, "--data", d, "--out", r],
        dir.path(),
        &["--resume"],
    );
    // An edited state.json is checked against the run, not trusted.
    let state_path = run.join("state.json");
    let good = std::fs::read_to_string(&state_path).unwrap();
    let v: serde_json::Value = serde_json::from_str(&good).unwrap();
    for (key, value) in [
        ("step_in_epoch", 999_999),
        ("epoch", 99),
        ("global_step", 12_345),
    ] {
        let mut edited = v.clone();
        edited[key] = serde_json::json!(value);
        std::fs::write(&state_path, edited.to_string()).unwrap();
        fails(
            &["train", "--config", c, "--data", d, "--out", r, "--resume"],
            dir.path(),
            &["state.json", "not a point of this run"],
        );
    }
    std::fs::write(&state_path, good).unwrap();
}

#[test]
fn bad_configs_are_clean_errors() {
    let dir = tmp();
    let cfg = dir.path().join("bad.toml");
    std::fs::write(&cfg, "[train]\nepoch = 3\n").unwrap();
    let c = cfg.to_str().unwrap();
    let out = dir.path().join("run");
    let o = out.to_str().unwrap();
    fails(
        &["train", "--config", c, "--data", ".", "--out", o],
        dir.path(),
        &["train.epoch"],
    );
    fails(
        &[
            "train",
            "--config",
            &dir.path().join("missing.toml").to_string_lossy(),
            "--data",
            ".",
            "--out",
            o,
        ],
        dir.path(),
        &["missing.toml"],
    );
    std::fs::write(&cfg, TINY).unwrap();
    fails(
        &["train", "--config", c, "--data", "no-such-dir", "--out", o],
        dir.path(),
        &["no-such-dir"],
    );
}

#[test]
fn eval_names_a_missing_checkpoint() {
    let dir = tmp();
    let data = dir.path().join("data");
    bhu_scene::nuscenes::fixture::write_tiny_dataset(&data).unwrap();
    let d = data.to_str().unwrap();
    // A relative path that is neither a run directory nor a weights file.
    fails(
        &["eval", "--checkpoint", "nope", "--data", d],
        dir.path(),
        &["--checkpoint nope", "no such file or directory"],
    );
    let missing = dir.path().join("runs").join("gone.safetensors");
    fails(
        &[
            "eval",
            "--checkpoint",
            missing.to_str().unwrap(),
            "--data",
            d,
        ],
        dir.path(),
        &["gone.safetensors"],
    );
    // A directory without config.toml: the message names the checkpoint given.
    let empty_run = dir.path().join("empty-run");
    std::fs::create_dir(&empty_run).unwrap();
    fails(
        &[
            "eval",
            "--checkpoint",
            empty_run.to_str().unwrap(),
            "--data",
            d,
        ],
        dir.path(),
        &["--checkpoint", "empty-run", "config.toml"],
    );
}

/// TINY with a learning rate and a checkpoint after every step.
fn tiny_with_learning_rate(learning_rate: &str) -> String {
    format!(
        "{}[train]\nepochs = 1\nlearning_rate = {learning_rate}\ncheckpoint_every_steps = 1\n\
         [train.uplink]\nkappa = 0.25\n",
        include_str!("../../bhu-perception/tests/data/tiny_model.toml")
    )
}

/// A learning rate that blows the weights up stops at the step that did it, names the step and
/// the learning rate, and never replaces the last good checkpoint with the broken weights.
#[test]
fn divergence_stops_at_its_step_and_keeps_the_last_good_checkpoint() {
    let dir = tmp();
    let data = dir.path().join("data");
    bhu_scene::nuscenes::fixture::write_tiny_dataset(&data).unwrap();
    let good = dir.path().join("good.toml");
    let wild = dir.path().join("wild.toml");
    std::fs::write(&good, tiny_with_learning_rate("1e-3")).unwrap();
    std::fs::write(&wild, tiny_with_learning_rate("1e9")).unwrap();
    let d = data.to_str().unwrap();

    // From the first step: nothing is saved, and the folder can be reused.
    let run = dir.path().join("wild-run");
    let r = run.to_str().unwrap();
    let w = wild.to_str().unwrap();
    fails(
        &["train", "--config", w, "--data", d, "--out", r],
        dir.path(),
        &[
            "training diverged at step 1",
            "learning_rate (now 1e9; try 1e8)",
            "no checkpoint was written",
        ],
    );
    assert!(!run.join("model.safetensors").exists());
    assert!(!run.join("state.json").exists());

    // After a good step: the diverged step 2 leaves the step-1 checkpoint as it was.
    let run = dir.path().join("run");
    let r = run.to_str().unwrap();
    let g = good.to_str().unwrap();
    ok(
        &[
            "train",
            "--config",
            g,
            "--data",
            d,
            "--out",
            r,
            "--max-steps",
            "1",
        ],
        dir.path(),
    );
    let weights = std::fs::read(run.join("model.safetensors")).unwrap();
    let state = std::fs::read_to_string(run.join("state.json")).unwrap();
    std::fs::copy(&wild, run.join("config.toml")).unwrap();
    fails(
        &["train", "--config", w, "--data", d, "--out", r, "--resume"],
        dir.path(),
        &[
            "training diverged at step 2",
            "the last good checkpoint (step 1)",
        ],
    );
    assert_eq!(
        std::fs::read(run.join("model.safetensors")).unwrap(),
        weights
    );
    assert_eq!(
        std::fs::read_to_string(run.join("state.json")).unwrap(),
        state
    );
    // The run goes on from it with the learning rate it started with.
    std::fs::copy(&good, run.join("config.toml")).unwrap();
    ok(
        &["train", "--config", g, "--data", d, "--out", r, "--resume"],
        dir.path(),
    );
}
