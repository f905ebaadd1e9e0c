//! A synthetic task with a known best action: the constructed utility table gives one action
//! utility 0.9 and every other 0.25, λ = 0, so the agent must find that action on held-out
//! scenes; training resumes bit for bit.

mod common;

use bhu_opt::agent::{train, Agent, OptConfig, Quiet};
use bhu_opt::baselines::evaluate;
use bhu_opt::env::Environment;
use burn::tensor::Device;

fn setup(best: usize, steps: usize) -> (OptConfig, Environment, Vec<usize>, Vec<usize>) {
    let table = common::synthetic_table(2, vec![0.05, 0.25], 4, 4, best);
    let mut cfg = OptConfig {
        train_fraction: 0.5,
        ..OptConfig::default()
    };
    cfg.env.link.uav_positions_m.truncate(2);
    cfg.env.link.subcarriers = 12;
    cfg.env.link.symbols = 1;
    cfg.env.reward.lambda = 0.0;
    cfg.agent.steps = steps;
    cfg.agent.epsilon_decay_steps = steps / 2;
    cfg.agent.batch_size = 32;
    cfg.agent.nets.q_hidden = vec![64];
    cfg.agent.nets.denoiser_hidden = vec![64, 64];
    cfg.agent.nets.critic_hidden = vec![32];
    cfg.agent.diffusion_steps = 20;
    cfg.agent.ddim_steps = 4;
    cfg.agent.checkpoint_every = 50;
    cfg.agent.log_every = 25;
    let (train_rows, test_rows) = cfg.split_rows(&table).unwrap();
    let rows: Vec<usize> = (0..table.sequences()).collect();
    let env = Environment::new(table, cfg.env.clone(), &rows, &mut |_, _| {}).unwrap();
    (cfg, env, train_rows, test_rows)
}

#[test]
fn the_agent_finds_the_known_best_action() {
    let best = 5; // of 8 actions: UAVs {0, 1} with κ levels (0, 1)... whatever index 5 is
    let (cfg, env, tr, te) = setup(best, 400);
    let dir = tempfile::tempdir().unwrap();
    let agent = train(
        &cfg,
        &env,
        &tr,
        &dir.path().join("run"),
        false,
        &Device::flex(),
        &mut Quiet,
    )
    .unwrap();
    for &f in &te {
        let (a, cws) = agent.decide(&env, f, f as u64);
        assert_eq!(a, best, "frame {f}");
        assert_eq!(cws.len(), env.space.action(best).unwrap().uavs.len());
    }
    // Best of K: the kept candidate is the lowest-latency one of the batch, and K = 1 is the
    // batch's first sample.
    let latency =
        |cw: &[usize], f: usize, a: usize| env.step(f, a, cw).unwrap().link.max_latency_s();
    let full = env.space.len() - 1;
    for &f in te.iter().chain(&tr) {
        let all = agent.candidates(&env, f, full, 7, 16);
        assert_eq!(all.len(), 16);
        assert_eq!(all[0], agent.precoders_with(&env, f, full, 7, 1));
        let best = agent.precoders_with(&env, f, full, 7, 16);
        let min = all
            .iter()
            .map(|cw| latency(cw, f, full))
            .fold(f64::INFINITY, f64::min);
        assert!(
            (latency(&best, f, full) - min).abs() <= 1e-9 * min,
            "frame {f}"
        );
    }
    let report = evaluate(&env, &agent, &te, &tr, 2, 0).unwrap();
    let agent_r = report.policies["agent"].reward;
    let oracle_r = report.policies["oracle"].reward;
    assert!(
        (agent_r - oracle_r).abs() < 1e-9,
        "agent {agent_r} vs oracle {oracle_r}"
    );
    assert_eq!(report.best_fixed_action, best);
    assert!(report.policies["random"].reward < agent_r);
}

#[test]
fn resume_is_bit_exact() {
    resume_case(0);
}

#[test]
fn resume_is_bit_exact_after_a_denoiser_warmup() {
    resume_case(40);
}

fn resume_case(warmup: usize) {
    let (mut cfg, env, tr, _) = setup(3, 100);
    cfg.agent.denoiser_warmup_steps = warmup;
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    let a = train(&cfg, &env, &tr, &whole, false, &Device::flex(), &mut Quiet).unwrap();
    // The same run stopped at step 50 (a checkpoint) and resumed.
    let parts = dir.path().join("parts");
    cfg.agent.steps = 50;
    train(&cfg, &env, &tr, &parts, false, &Device::flex(), &mut Quiet).unwrap();
    // Resuming needs the same configuration: rewrite the stored one with the full length.
    cfg.agent.steps = 100;
    std::fs::write(parts.join("config.toml"), cfg.to_toml()).unwrap();
    let b = train(&cfg, &env, &tr, &parts, true, &Device::flex(), &mut Quiet).unwrap();
    let w = |agent: &Agent| {
        let mut v = Vec::new();
        for l in &agent.q.mlp.layers {
            v.extend(l.weight.val().into_data().try_into_vec::<f32>().unwrap());
        }
        for l in &agent.denoiser.mlp.layers {
            v.extend(l.weight.val().into_data().try_into_vec::<f32>().unwrap());
        }
        v
    };
    assert_eq!(w(&a), w(&b));
    let m1 = std::fs::read_to_string(whole.join("metrics.csv")).unwrap();
    let m2 = std::fs::read_to_string(parts.join("metrics.csv")).unwrap();
    assert_eq!(m1, m2);
    // Rows (every 25 steps) start after the warm-up, which takes no decision.
    let first: usize = m1
        .lines()
        .nth(1)
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(first, if warmup == 0 { 25 } else { 50 });
    // An edited state.json is checked, not trusted (no panic on a foreign frame index).
    let state_path = parts.join("state.json");
    let good = std::fs::read_to_string(&state_path).unwrap();
    let v: serde_json::Value = serde_json::from_str(&good).unwrap();
    let mut far = v.clone();
    far["step"] = serde_json::json!(1000);
    let mut foreign = v.clone();
    foreign["replay"][0]["frame"] = serde_json::json!(1_000_000);
    for (edited, needle) in [(far, "beyond"), (foreign, "replay entry 0")] {
        std::fs::write(&state_path, edited.to_string()).unwrap();
        let e = train(&cfg, &env, &tr, &parts, true, &Device::flex(), &mut Quiet)
            .err()
            .expect("an edited state must be refused")
            .to_string();
        assert!(e.contains(needle) && e.contains("state.json"), "{e}");
    }
    std::fs::write(&state_path, good).unwrap();
    // A second fresh run into a non-empty folder is refused; a mismatched resume too.
    assert!(train(&cfg, &env, &tr, &whole, false, &Device::flex(), &mut Quiet).is_err());
    // What a start that failed before its first checkpoint leaves (config and metrics header)
    // does not block a fresh run, which then equals the uninterrupted one.
    let failed = dir.path().join("failed");
    std::fs::create_dir_all(&failed).unwrap();
    std::fs::write(failed.join("config.toml"), "stale").unwrap();
    std::fs::write(failed.join("metrics.csv"), m1.lines().next().unwrap()).unwrap();
    let c = train(&cfg, &env, &tr, &failed, false, &Device::flex(), &mut Quiet).unwrap();
    assert_eq!(w(&a), w(&c));
    assert_eq!(
        std::fs::read_to_string(failed.join("metrics.csv")).unwrap(),
        m1
    );
    cfg.agent.seed = 9;
    assert!(train(&cfg, &env, &tr, &whole, true, &Device::flex(), &mut Quiet).is_err());
}

#[test]
fn the_label_free_variant_trains_and_decides() {
    let (mut cfg, env, tr, te) = setup(2, 60);
    cfg.agent.precoder_labels = bhu_opt::agent::PrecoderLabels::Critic;
    let dir = tempfile::tempdir().unwrap();
    let agent = train(
        &cfg,
        &env,
        &tr,
        &dir.path().join("run"),
        false,
        &Device::flex(),
        &mut Quiet,
    )
    .unwrap();
    let (a, cws) = agent.decide(&env, te[0], 0);
    assert_eq!(cws.len(), env.space.action(a).unwrap().uavs.len());
    assert!(cws.iter().all(|&c| c < env.codebook.len()));
}

#[test]
fn the_shipped_config_is_the_default() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs/opt.toml");
    let cfg = OptConfig::from_file(std::path::Path::new(path)).unwrap();
    assert_eq!(cfg, OptConfig::default());
    // Unknown keys and out-of-range values are named errors.
    let dir = tempfile::tempdir().unwrap();
    for (text, needle) in [
        ("[agent]\nstepz = 3\n", "stepz"),
        ("[agent]\nddim_steps = 500\n", "ddim_steps"),
        (
            "[agent]\ndenoiser_warmup_steps = 20000\n",
            "denoiser_warmup_steps",
        ),
        (
            "[agent]\ndenoiser_warmup_steps = 10\nprecoder_labels = \"critic\"\n",
            "denoiser_warmup_steps",
        ),
        ("[agent]\nddim_candidates = 0\n", "ddim_candidates"),
        ("[env.reward]\nalpha = 2.0\n", "alpha"),
        ("train_fraction = 1.0\n", "train_fraction"),
        ("[env]\ncsi_symbols = 0\n", "csi_symbols"),
    ] {
        let p = dir.path().join("c.toml");
        std::fs::write(&p, text).unwrap();
        let e = OptConfig::from_file(&p).unwrap_err().to_string();
        assert!(e.contains(needle), "{text:?}: {e}");
    }
}
