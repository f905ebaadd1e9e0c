//! `bhu opt …` end to end on a constructed utility table (one known best action) and on the
//! fixture dataset with a tiny perception model: the train / eval / decide contracts, the utility
//! table command, and clean one-line failures that leave nothing half-written.

mod common;
use bhu_opt::utility::testing::synthetic_table;
use common::{fails, ok, ok_json, tmp};

/// A small, fast agent for 2 UAVs on a 12-subcarrier link.
const SMALL: &str = r#"
train_fraction = 0.5
[env.link]
uav_tx_power_dbm = -20.0
subcarriers = 12
symbols = 1
uav_positions_m = [[-25.0, -25.0, 50.0], [25.0, 25.0, 50.0]]
[agent]
steps = 80
batch_size = 16
epsilon_decay_steps = 40
diffusion_steps = 20
ddim_steps = 4
checkpoint_every = 40
log_every = 20
[agent.nets]
q_hidden = [32]
denoiser_hidden = [32, 32]
critic_hidden = [16]
"#;

#[test]
fn train_eval_decide_contracts() {
    let dir = tmp();
    let u = dir.path().join("U");
    synthetic_table(2, vec![0.05, 0.25], 4, 3, 4)
        .save(&u)
        .unwrap();
    let cfg = dir.path().join("small.toml");
    std::fs::write(&cfg, SMALL).unwrap();
    let run = dir.path().join("run");
    let (us, cs, rs) = (
        u.to_str().unwrap(),
        cfg.to_str().unwrap(),
        run.to_str().unwrap(),
    );
    ok(
        &["opt", "train", "--config", cs, "--utility", us, "--out", rs],
        dir.path(),
    );
    for f in [
        "config.toml",
        "metrics.csv",
        "state.json",
        "q.safetensors",
        "denoiser.safetensors",
        "run.json",
    ] {
        assert!(run.join(f).is_file(), "run lacks {f}");
    }
    let rows = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert_eq!(rows.lines().count(), 1 + 80 / 20);
    let e = ok_json(
        &[
            "opt",
            "eval",
            "--checkpoint",
            rs,
            "--timing-frames",
            "2",
            "--json",
        ],
        dir.path(),
    );
    assert_eq!(e["frames"], 6);
    assert_eq!(e["lambda"], 0.3);
    for name in [
        "agent",
        "oracle",
        "all-kappa-max",
        "per-uav-best",
        "best-fixed",
        "random",
    ] {
        for key in [
            "reward",
            "utility",
            "max_latency_s",
            "sinr_db",
            "min_rate_bps_hz",
            "total_rate_bps_hz",
            "decision_ms",
        ] {
            assert!(
                e["policies"][name][key].is_number(),
                "{name}.{key} missing: {e}"
            );
        }
    }
    for key in ["ddim_objective", "search_objective", "ddim_ms", "search_ms"] {
        assert!(e["precoder"][key].is_number(), "precoder.{key}");
    }
    assert_eq!(e["precoder"]["ddim_candidates"], 16);
    // Sampling overrides: K samples of D steps, reported and written beside the default eval.
    let e4 = ok_json(
        &[
            "opt",
            "eval",
            "--checkpoint",
            rs,
            "--timing-frames",
            "1",
            "--ddim-candidates",
            "4",
            "--ddim-steps",
            "3",
            "--json",
        ],
        dir.path(),
    );
    assert_eq!(e4["precoder"]["ddim_candidates"], 4);
    assert!(run.join("eval-k4-d3.json").is_file());
    // The oracle and the search do not depend on the sampling.
    for key in ["reward", "utility", "max_latency_s"] {
        assert_eq!(e4["policies"]["oracle"][key], e["policies"]["oracle"][key]);
    }
    assert_eq!(
        e4["precoder"]["search_objective"],
        e["precoder"]["search_objective"]
    );
    for (flag, bad) in [("--ddim-steps", "0"), ("--ddim-candidates", "0")] {
        fails(
            &["opt", "eval", "--checkpoint", rs, flag, bad],
            dir.path(),
            &[&flag[2..].replace('-', "_")],
        );
    }
    // The oracle bounds every policy's reward.
    let oracle = e["policies"]["oracle"]["reward"].as_f64().unwrap();
    for name in [
        "agent",
        "all-kappa-max",
        "per-uav-best",
        "best-fixed",
        "random",
    ] {
        assert!(
            e["policies"][name]["reward"].as_f64().unwrap() <= oracle + 1e-9,
            "{name}"
        );
    }
    // One decision on a channel file of the same link.
    let link = dir.path().join("link.toml");
    std::fs::write(
        &link,
        "uav_tx_power_dbm = -20.0\nsubcarriers = 12\nsymbols = 1\nuav_positions_m = [[-25.0, -25.0, 50.0], [25.0, 25.0, 50.0]]\n",
    )
    .unwrap();
    let ch = dir.path().join("ch.npy");
    let chs = ch.to_str().unwrap();
    ok(
        &[
            "link",
            "channel",
            "--config",
            link.to_str().unwrap(),
            "--frames",
            "2",
            "--out",
            chs,
        ],
        dir.path(),
    );
    let d = ok_json(
        &[
            "opt",
            "decide",
            "--checkpoint",
            rs,
            "--channel",
            chs,
            "--frame",
            "1",
            "--json",
        ],
        dir.path(),
    );
    let n = d["uavs"].as_array().unwrap().len();
    assert!((1..=2).contains(&n));
    assert_eq!(d["kappas"].as_array().unwrap().len(), n);
    assert_eq!(d["pmi"].as_array().unwrap().len(), n);
    assert!(d["pmi"][0].as_array().unwrap().len() == 3);
    // Resume of a finished run is a no-op that keeps the weights.
    let before = std::fs::read(run.join("q.safetensors")).unwrap();
    ok(
        &[
            "opt",
            "train",
            "--config",
            cs,
            "--utility",
            us,
            "--out",
            rs,
            "--resume",
        ],
        dir.path(),
    );
    assert_eq!(before, std::fs::read(run.join("q.safetensors")).unwrap());
    // Clean failures.
    fails(
        &["opt", "train", "--config", cs, "--utility", us, "--out", rs],
        dir.path(),
        &["not empty"],
    );
    fails(
        &[
            "opt",
            "decide",
            "--checkpoint",
            rs,
            "--channel",
            chs,
            "--frame",
            "9",
        ],
        dir.path(),
        &["frame"],
    );
    fails(
        &[
            "opt",
            "decide",
            "--checkpoint",
            rs,
            "--channel",
            chs,
            "--sequence",
            "99",
        ],
        dir.path(),
        &["sequence"],
    );
    fails(
        &[
            "opt",
            "eval",
            "--checkpoint",
            dir.path().join("nope").to_str().unwrap(),
        ],
        dir.path(),
        &["not an optimizer run"],
    );
}

#[test]
fn bad_tables_and_configs_fail_cleanly() {
    let dir = tmp();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let cfg = p("small.toml");
    std::fs::write(&cfg, SMALL).unwrap();
    // Missing table.
    fails(
        &[
            "opt",
            "train",
            "--config",
            &cfg,
            "--utility",
            &p("missing"),
            "--out",
            &p("r1"),
        ],
        dir.path(),
        &["index.json"],
    );
    assert!(!dir.path().join("r1").exists());
    // NaN utility.
    let mut t = synthetic_table(2, vec![0.05, 0.25], 4, 3, 4);
    t.values[5] = f64::NAN;
    t.save(&dir.path().join("nan")).unwrap();
    fails(
        &[
            "opt",
            "train",
            "--config",
            &cfg,
            "--utility",
            &p("nan"),
            "--out",
            &p("r2"),
        ],
        dir.path(),
        &["not in [0, 1]"],
    );
    assert!(!dir.path().join("r2").exists());
    // Three UAVs in the table, two in the link configuration.
    synthetic_table(3, vec![0.05, 0.25], 4, 3, 4)
        .save(&dir.path().join("u3"))
        .unwrap();
    fails(
        &[
            "opt",
            "train",
            "--config",
            &cfg,
            "--utility",
            &p("u3"),
            "--out",
            &p("r3"),
        ],
        dir.path(),
        &["3 uavs"],
    );
    // Wrong array shape.
    synthetic_table(2, vec![0.05, 0.25], 4, 3, 4)
        .save(&dir.path().join("ok"))
        .unwrap();
    std::fs::copy(
        dir.path().join("u3/utility.npy"),
        dir.path().join("ok/utility.npy"),
    )
    .unwrap();
    fails(
        &[
            "opt",
            "train",
            "--config",
            &cfg,
            "--utility",
            &p("ok"),
            "--out",
            &p("r4"),
        ],
        dir.path(),
        &["shape"],
    );
    // Bad configuration keys and values.
    std::fs::write(p("bad.toml"), "[agent]\nddim_steps = 0\n").unwrap();
    fails(
        &[
            "opt",
            "train",
            "--config",
            &p("bad.toml"),
            "--utility",
            &p("ok"),
            "--out",
            &p("r5"),
        ],
        dir.path(),
        &["ddim_steps"],
    );
    fails(
        &[
            "opt",
            "train",
            "--utility",
            &p("ok"),
            "--out",
            &p("r6"),
            "--lambda=-1",
        ],
        dir.path(),
        &["lambda"],
    );
    fails(
        &[
            "opt",
            "train",
            "--utility",
            &p("ok"),
            "--out",
            &p("r7"),
            "--labels",
            "magic",
        ],
        dir.path(),
        &["labels"],
    );
    // The utility command: unknown κ order, bad shard, missing checkpoint.
    let data = dir.path().join("data");
    bhu_scene::nuscenes::fixture::write_tiny_dataset(&data).unwrap();
    let d = data.to_str().unwrap();
    fails(
        &[
            "opt",
            "utility",
            "--checkpoint",
            &p("nope"),
            "--data",
            d,
            "--out",
            &p("U"),
        ],
        dir.path(),
        &["config"],
    );
    let run = dir.path().join("perc");
    std::fs::create_dir_all(&run).unwrap();
    std::fs::write(
        run.join("config.toml"),
        include_str!("../../bhu-perception/tests/data/tiny_model.toml"),
    )
    .unwrap();
    fails(
        &[
            "opt",
            "utility",
            "--checkpoint",
            run.to_str().unwrap(),
            "--data",
            d,
            "--out",
            &p("U"),
        ],
        dir.path(),
        &["model.safetensors"],
    );
    assert!(!dir.path().join("U").exists());
}

#[test]
fn utility_command_writes_a_table() {
    let dir = tmp();
    let data = dir.path().join("data");
    bhu_scene::nuscenes::fixture::write_tiny_dataset(&data).unwrap();
    let run = common::tiny_perception_run(&dir.path().join("perc"), 5);
    let u = dir.path().join("U");
    let args = [
        "opt",
        "utility",
        "--checkpoint",
        run.to_str().unwrap(),
        "--data",
        data.to_str().unwrap(),
        "--split",
        "train",
        "--uavs",
        "0,2",
        "--kappas",
        "0.1,0.25",
        "--max-sequences",
        "1",
        "--out",
        u.to_str().unwrap(),
    ];
    let out = ok(&args, dir.path());
    assert!(out.contains("1 sequences × 8 actions"), "{out}");
    let info = ok(&["opt", "info", u.to_str().unwrap()], dir.path());
    assert!(info.contains("1 sequences × 8 actions (2 UAVs"), "{info}");
    assert!(info.contains("best on average"), "{info}");
    let t = bhu_opt::utility::UtilityTable::load(&u).unwrap();
    assert_eq!(t.index.cameras, vec![0, 2]);
    assert_eq!(t.index.split, "train");
    assert_eq!(t.index.checkpoint_sha256.len(), 64);
    let mut bad = args.to_vec();
    bad[11] = "0.25,0.1";
    fails(&bad, dir.path(), &["ascending"]);
    let mut bad = args.to_vec();
    bad.extend(["--shard", "2/2"]);
    fails(&bad, dir.path(), &["shard"]);
}
