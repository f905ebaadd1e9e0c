//! `bhu opt …`: the DDIM-based DRL optimizer — measured utility tables, training, evaluation
//! against the baselines, and single decisions.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Subcommand};
use serde_json::json;

use bhu_link::mimo::UplinkChannel;
use bhu_opt::action::ActionSpace;
use bhu_opt::agent::{self, Agent, OptConfig, TrainObserver, TrainRow};
use bhu_opt::baselines::evaluate;
use bhu_opt::env::{Environment, FrameTable, OnboardReport};
use bhu_opt::utility::compute::{compute, parse_split, sha256_file, UtilityJob};
use bhu_opt::utility::{parse_shard, UtilityTable};
use bhu_perception::data::{parse_uavs, UplinkConfig};
use bhu_perception::Device;
use bhu_scene::nuscenes::Dataset;

use crate::output::{ensure_dir, print_json, progress, write_json};

#[derive(Subcommand, Debug)]
pub enum OptCommand {
    /// Measure the utility table: the trained perception model's IoU and PQ of every (sequence,
    /// action) on a split it never trained on (cached per-UAV BEV features; sharded; resumable).
    Utility(UtilityArgs),
    /// Merge the shards of one utility table (`--shard i/n` runs) into one.
    Merge(MergeArgs),
    /// Summarise a utility table: rows, actions, mean IoU / PQ per UAV count and κ.
    Info(InfoArgs),
    /// Train the agent (Q-network + conditional DDIM precoders, Algorithm 1) on a utility table.
    Train(OptTrainArgs),
    /// Evaluate a trained agent and every baseline on the held-out scenes.
    Eval(OptEvalArgs),
    /// One frame's decision: UAVs, κ and PMIs.
    Decide(DecideArgs),
    /// Train and evaluate the paper's figure set on one utility table: reward and latency vs
    /// training step with and without search labels (Figs. 5–6), utility and SINR vs λ
    /// (Fig. 7), CDFs of the minimum and total rate per λ (Fig. 9). Resumable.
    Figures(FiguresArgs),
}

pub fn run(cmd: OptCommand) -> Result<()> {
    match cmd {
        OptCommand::Utility(a) => utility(&a),
        OptCommand::Merge(a) => merge(&a),
        OptCommand::Info(a) => {
            let t = UtilityTable::load(&a.utility)?;
            println!(
                "{}: {} sequences × {} actions ({} UAVs, κ {:?}), split {}, shard {}/{}, checkpoint {}",
                a.utility.display(),
                t.sequences(),
                t.index.space.len(),
                t.index.space.uavs,
                t.index.space.kappas,
                t.index.split,
                t.index.shard[0],
                t.index.shard[1],
                &t.index.checkpoint_sha256[..12.min(t.index.checkpoint_sha256.len())]
            );
            print_utility_summary(&t)
        }
        OptCommand::Train(a) => train(&a),
        OptCommand::Eval(a) => eval(&a),
        OptCommand::Decide(a) => decide(&a),
        OptCommand::Figures(a) => figures(&a),
    }
}

// ----------------------------------------------------------------------------------------- utility

#[derive(Args, Debug)]
pub struct UtilityArgs {
    /// Perception weights: a `bhu train` run directory or a .safetensors file.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Model configuration (default: config.toml next to the checkpoint).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Dataset root.
    #[arg(long)]
    data: PathBuf,
    /// Split whose sequences are the rows (opt, val, train or all).
    #[arg(long, default_value = "opt")]
    split: String,
    /// The κ set, ascending.
    #[arg(long, default_value = "0.05,0.15,0.25")]
    kappas: String,
    /// Dataset camera index of each UAV slot.
    #[arg(long, default_value = "0,1,2,3")]
    uavs: String,
    /// Shard i/n: rows i, i+n, … of the split.
    #[arg(long, default_value = "0/1")]
    shard: String,
    /// At most this many sequences, spread over the split (0 = all), before sharding.
    #[arg(long, default_value_t = 0)]
    max_sequences: usize,
    /// Continue a table in --out.
    #[arg(long)]
    resume: bool,
    /// Output folder (utility.npy, packet_bits.npy, image_features.npy, index.json).
    #[arg(long)]
    out: PathBuf,
    /// cpu or gpu.
    #[arg(long, default_value = "cpu")]
    device: String,
}

fn utility(a: &UtilityArgs) -> Result<()> {
    let device = crate::train::device_of(&a.device)?;
    let (cfg, model, weights) =
        crate::train::load_perception(&a.checkpoint, a.config.as_deref(), None, &device)?;
    let dataset =
        Dataset::open(&a.data).with_context(|| format!("opening {}", a.data.display()))?;
    let kappas = ActionSpace::parse_kappas(&a.kappas).map_err(|e| anyhow!("--kappas: {e}"))?;
    let cameras = parse_uavs(&a.uavs).map_err(|e| anyhow!("--uavs: {e}"))?;
    ActionSpace::new(cameras.len(), kappas.clone())
        .map_err(|e| anyhow!("--kappas / --uavs: {e}"))?;
    let uplink: UplinkConfig = cfg.train.uplink.clone();
    let job = UtilityJob {
        model: &model,
        cfg: &cfg,
        dataset: &dataset,
        split: parse_split(&a.split).map_err(|e| anyhow!("--split: {e}"))?,
        cameras,
        kappas,
        uplink,
        shard: parse_shard(&a.shard)?,
        checkpoint_sha256: sha256_file(&weights)?,
        device,
        max_sequences: a.max_sequences,
    };
    let bar = progress(0, "utility");
    let t0 = std::time::Instant::now();
    let table = compute(&job, &a.out, a.resume, &mut |d, t| {
        bar.set_length(t as u64);
        bar.set_position(d as u64);
    })?;
    bar.finish_and_clear();
    let secs = t0.elapsed().as_secs_f64();
    println!(
        "{}: {} sequences × {} actions in {:.1} s ({:.1} s per sequence computed in this run)",
        a.out.display(),
        table.sequences(),
        table.index.space.len(),
        secs,
        secs / table.sequences() as f64
    );
    print_utility_summary(&table)
}

/// Mean IoU / PQ over the sequences for every UAV count at every κ (uniform-κ actions), and the
/// best action on average.
fn print_utility_summary(table: &UtilityTable) -> Result<()> {
    let space = ActionSpace::new(table.index.space.uavs, table.index.space.kappas.clone())?;
    let s = table.sequences() as f64;
    let mean = |a: usize| -> (f64, f64) {
        let (mut i, mut p) = (0.0, 0.0);
        for r in 0..table.sequences() {
            let (x, y) = table.utility(r, a);
            i += x;
            p += y;
        }
        (i / s, p / s)
    };
    println!("mean over sequences, uniform κ (IoU / PQ, averaged over the subsets of each size):");
    for (l, k) in space.kappas.iter().enumerate() {
        let mut line = format!("  κ = {k:<5}");
        for n in 1..=space.uavs {
            let acts: Vec<usize> = (0..space.len())
                .filter(|&a| {
                    let x = space.action(a).expect("in range");
                    x.uavs.len() == n && x.levels.iter().all(|&v| v == l)
                })
                .collect();
            let m: Vec<(f64, f64)> = acts.iter().map(|&a| mean(a)).collect();
            let c = m.len().max(1) as f64;
            let (i, p) = m
                .iter()
                .fold((0.0, 0.0), |acc, v| (acc.0 + v.0, acc.1 + v.1));
            line += &format!(
                "  {n} UAV{}: {:.3} / {:.3}",
                if n > 1 { "s" } else { " " },
                i / c,
                p / c
            );
        }
        println!("{line}");
    }
    let best = (0..space.len())
        .max_by(|&a, &b| {
            let (x, y) = (mean(a), mean(b));
            (x.0 + x.1).total_cmp(&(y.0 + y.1))
        })
        .unwrap_or(0);
    let act = space.action(best)?;
    let (i, p) = mean(best);
    println!(
        "  best on average: UAVs {:?} at κ {:?}: IoU {i:.3}, PQ {p:.3}",
        act.uavs,
        space.kappas_of(&act)
    );
    Ok(())
}

#[derive(Args, Debug)]
pub struct InfoArgs {
    /// Utility table folder.
    utility: PathBuf,
}

#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The shard folders.
    #[arg(required = true)]
    shards: Vec<PathBuf>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

fn merge(a: &MergeArgs) -> Result<()> {
    let tables: Vec<UtilityTable> = a
        .shards
        .iter()
        .map(|p| UtilityTable::load(p))
        .collect::<Result<_, _>>()?;
    let merged = UtilityTable::merge(&tables)?;
    merged.save(&a.out)?;
    println!("{}: {} sequences", a.out.display(), merged.sequences());
    print_utility_summary(&merged)
}

// ------------------------------------------------------------------------------------------- train

#[derive(Args, Debug)]
pub struct OptTrainArgs {
    /// Optimizer configuration (TOML: train_fraction, [env] with [env.link] and [env.reward],
    /// [agent]); defaults if absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Utility table folder (`bhu opt utility`).
    #[arg(long)]
    utility: PathBuf,
    /// Run folder.
    #[arg(long)]
    out: PathBuf,
    /// Continue the run in --out from its last checkpoint (same result as an uninterrupted run).
    #[arg(long)]
    resume: bool,
    /// Override reward.lambda.
    #[arg(long)]
    lambda: Option<f64>,
    /// Override agent.precoder_labels (search or critic).
    #[arg(long)]
    labels: Option<String>,
    /// Override agent.steps.
    #[arg(long)]
    steps: Option<usize>,
}

/// The configuration of a run from its file and the overrides.
fn opt_config(
    path: Option<&Path>,
    lambda: Option<f64>,
    labels: Option<&str>,
    steps: Option<usize>,
) -> Result<OptConfig> {
    let mut cfg = match path {
        Some(p) => OptConfig::from_file(p)?,
        None => OptConfig::default(),
    };
    if let Some(l) = lambda {
        cfg.env.reward.lambda = l;
    }
    if let Some(l) = labels {
        cfg.agent.precoder_labels = match l {
            "search" => agent::PrecoderLabels::Search,
            "critic" => agent::PrecoderLabels::Critic,
            other => bail!("--labels must be search or critic, got {other:?}"),
        };
    }
    if let Some(s) = steps {
        cfg.agent.steps = s;
    }
    cfg.validate()?;
    Ok(cfg)
}

/// The environment of a table under a configuration: every row (× channel draws), and the train
/// / held-out frames. Exact labels are cached in the table's folder.
pub fn build_env(
    table: UtilityTable,
    cfg: &OptConfig,
    cache: &Path,
) -> Result<(Environment, Vec<usize>, Vec<usize>)> {
    let (train, test) = cfg.split_rows(&table)?;
    let rows: Vec<usize> = (0..table.sequences()).collect();
    let bar = progress((rows.len() * cfg.env.channel_draws) as u64, "frames");
    let env = Environment::with_cache(table, cfg.env.clone(), &rows, Some(cache), &mut |d, _| {
        bar.set_position(d as u64)
    })?;
    bar.finish_and_clear();
    let (train, test) = (env.frames_of_rows(&train), env.frames_of_rows(&test));
    Ok((env, train, test))
}

struct TrainProgress {
    bar: indicatif::ProgressBar,
}

impl TrainObserver for TrainProgress {
    fn on_step(&mut self, step: usize, total: usize) {
        self.bar.set_length(total as u64);
        self.bar.set_position(step as u64);
    }
    fn on_row(&mut self, row: &TrainRow) {
        self.bar.set_message(format!("r {:.3}", row.reward));
    }
}

/// Trains (or resumes) one run with a progress bar and writes its `run.json` (the utility
/// table and the train / held-out frames, for `bhu opt eval` and `decide`).
#[allow(clippy::too_many_arguments)]
fn train_run(
    cfg: &OptConfig,
    env: &Environment,
    train_frames: &[usize],
    heldout_frames: &[usize],
    dir: &Path,
    resume: bool,
    utility_dir: &Path,
    label: &str,
) -> Result<Agent> {
    let mut obs = TrainProgress {
        bar: progress(cfg.agent.steps as u64, label),
    };
    let agent = agent::train(
        cfg,
        env,
        train_frames,
        dir,
        resume,
        &Device::flex(),
        &mut obs,
    )?;
    obs.bar.finish_and_clear();
    write_json(
        &dir.join("run.json"),
        &json!({
            "utility": utility_dir,
            "train_frames": train_frames,
            "heldout_frames": heldout_frames,
        }),
    )?;
    Ok(agent)
}

fn train(a: &OptTrainArgs) -> Result<()> {
    let cfg = opt_config(a.config.as_deref(), a.lambda, a.labels.as_deref(), a.steps)?;
    let table = UtilityTable::load(&a.utility)?;
    let (env, train_rows, test_rows) = build_env(table, &cfg, &a.utility)?;
    let utility_dir = std::fs::canonicalize(&a.utility)
        .with_context(|| format!("resolving {}", a.utility.display()))?;
    let t0 = std::time::Instant::now();
    train_run(
        &cfg,
        &env,
        &train_rows,
        &test_rows,
        &a.out,
        a.resume,
        &utility_dir,
        "train",
    )?;
    println!(
        "{}: {} steps on {} training frames ({} held out) in {:.1} s",
        a.out.display(),
        cfg.agent.steps,
        train_rows.len(),
        test_rows.len(),
        t0.elapsed().as_secs_f64()
    );
    Ok(())
}

// -------------------------------------------------------------------------------------------- eval

#[derive(Args, Debug)]
pub struct OptEvalArgs {
    /// Run folder of `bhu opt train`.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Utility table (default: the one the run trained on).
    #[arg(long)]
    utility: Option<PathBuf>,
    /// Frames on which the search baselines' decision times are measured.
    #[arg(long, default_value_t = 20)]
    timing_frames: usize,
    /// Evaluate on the training frames instead of the held-out ones (to tell under-fitting from
    /// poor generalisation).
    #[arg(long)]
    on_train: bool,
    /// DDIM samples per decision (default: the run's `agent.ddim_candidates`).
    #[arg(long)]
    ddim_candidates: Option<usize>,
    /// DDIM steps D per sample (default: the run's `agent.ddim_steps`).
    #[arg(long)]
    ddim_steps: Option<usize>,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
}

fn run_utility(run: &Path, utility: Option<&Path>) -> Result<PathBuf> {
    if let Some(u) = utility {
        return Ok(u.to_path_buf());
    }
    let path = run.join("run.json");
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "{}: not a finished `bhu opt train` run (give --utility)",
            path.display()
        )
    })?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    v["utility"]
        .as_str()
        .map(PathBuf::from)
        .ok_or_else(|| anyhow!("{}: no utility path", path.display()))
}

fn eval(a: &OptEvalArgs) -> Result<()> {
    let (mut agent, cfg, _) = Agent::load(&a.checkpoint, &Device::flex())?;
    agent.set_sampling(a.ddim_candidates, a.ddim_steps)?;
    let udir = run_utility(&a.checkpoint, a.utility.as_deref())?;
    let table = UtilityTable::load(&udir)?;
    let (env, train_rows, test_rows) = build_env(table, &cfg, &udir)?;
    let frames = if a.on_train { &train_rows } else { &test_rows };
    let report = evaluate(
        &env,
        &agent,
        frames,
        &train_rows,
        a.timing_frames,
        cfg.agent.seed,
    )?;
    let value = serde_json::to_value(&report)?;
    let mut name = String::from(if a.on_train { "eval-train" } else { "eval" });
    if let Some(k) = a.ddim_candidates {
        name += &format!("-k{k}");
    }
    if let Some(d) = a.ddim_steps {
        name += &format!("-d{d}");
    }
    name += ".json";
    write_json(&a.checkpoint.join(&name), &value)?;
    if a.json {
        return print_json(&value);
    }
    println!(
        "{} frames: {}, λ = {}, α = {}",
        if a.on_train { "training" } else { "held-out" },
        report.frames,
        report.lambda,
        report.alpha
    );
    println!(
        "{:>14} {:>8} {:>8} {:>10} {:>8} {:>9} {:>9} {:>11}",
        "policy",
        "reward",
        "utility",
        "max lat s",
        "SINR dB",
        "min rate",
        "sum rate",
        "decision ms"
    );
    for (name, p) in &report.policies {
        println!(
            "{name:>14} {:>8.4} {:>8.4} {:>10.4} {:>8.2} {:>9.3} {:>9.3} {:>11.3}",
            p.reward,
            p.utility,
            p.max_latency_s,
            p.sinr_db,
            p.min_rate_bps_hz,
            p.total_rate_bps_hz,
            p.decision_ms
        );
    }
    let pr = &report.precoder;
    println!(
        "precoders on the agent's actions: DDIM (best of {}) {:.4} s vs search {:.4} s (efficiency {:.3}, optimal on {:.1} % of frames; one sample: {:.4} s, efficiency {:.3}); {:.3} ms vs {:.1} ms per decision",
        pr.ddim_candidates,
        pr.ddim_objective,
        pr.search_objective,
        pr.ddim_efficiency,
        100.0 * pr.ddim_optimal_fraction,
        pr.ddim_single_objective,
        pr.ddim_single_efficiency,
        pr.ddim_ms,
        pr.search_ms
    );
    Ok(())
}

// ------------------------------------------------------------------------------------------ decide

#[derive(Args, Debug)]
pub struct DecideArgs {
    /// Run folder of `bhu opt train`.
    #[arg(long)]
    checkpoint: PathBuf,
    /// Channel file of `bhu link channel` (complex `[frame, uav, subcarrier, symbol, rx, tx]`).
    #[arg(long)]
    channel: PathBuf,
    /// Frame of the channel file.
    #[arg(long, default_value_t = 0)]
    frame: usize,
    /// Row of the run's utility table whose onboard image features (packet sizes, importance)
    /// the UAVs report.
    #[arg(long, default_value_t = 0)]
    sequence: usize,
    /// Utility table (default: the one the run trained on).
    #[arg(long)]
    utility: Option<PathBuf>,
    /// DDIM samples per decision (default: the run's `agent.ddim_candidates`).
    #[arg(long)]
    ddim_candidates: Option<usize>,
    /// DDIM steps D per sample (default: the run's `agent.ddim_steps`).
    #[arg(long)]
    ddim_steps: Option<usize>,
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

fn decide(a: &DecideArgs) -> Result<()> {
    let (mut agent, cfg, _) = Agent::load(&a.checkpoint, &Device::flex())?;
    agent.set_sampling(a.ddim_candidates, a.ddim_steps)?;
    let table = UtilityTable::load(&run_utility(&a.checkpoint, a.utility.as_deref())?)?;
    if a.sequence >= table.sequences() {
        bail!(
            "--sequence {} out of range: the utility table has {} rows",
            a.sequence,
            table.sequences()
        );
    }
    let (full, _) = crate::link::load_channel(&a.channel, a.frame)?;
    if full.uavs != table.index.space.uavs {
        bail!(
            "{}: the channel has {} UAVs, the agent decides for {}",
            a.channel.display(),
            full.uavs,
            table.index.space.uavs
        );
    }
    let noise_var = crate::link::sidecar_noise_var(&a.channel)?;
    let csi: UplinkChannel = bhu_link::policy::first_symbols(&full, cfg.env.csi_symbols)?;
    // One-frame environment: the file's channel and the row's onboard features; labels unused.
    let codebook = bhu_link::codebook::Codebook::for_ports(csi.tx)?;
    let u = table.index.space.uavs;
    let k = table.index.space.kappas.len();
    let reports: Vec<OnboardReport> = (0..u)
        .map(|uav| OnboardReport {
            features: table.features(a.sequence, uav).to_vec(),
            bits: (0..k).map(|l| table.bits(a.sequence, uav, l)).collect(),
        })
        .collect();
    let frame = FrameTable::observed(a.sequence, a.frame, csi, &codebook, noise_var, &reports);
    let space = ActionSpace::new(u, table.index.space.kappas.clone())?;
    let env = Environment {
        space: space.clone(),
        codebook: codebook.clone(),
        frames: vec![frame],
        utility: table,
        config: cfg.env.clone(),
        noise_var,
        bandwidth_hz: cfg.env.link.bandwidth_hz(),
    };
    agent.check_env(&env)?;
    let (action, cws) = agent.decide(&env, 0, a.frame as u64);
    let act = space.action(action)?;
    let pmi: Vec<[usize; 3]> = cws
        .iter()
        .map(|&c| {
            let w = &codebook.codewords[c];
            [w.i11, w.i12, w.i2]
        })
        .collect();
    let value =
        json!({"uavs": act.uavs, "kappas": space.kappas_of(&act), "pmi": pmi, "action": action});
    if a.json {
        return print_json(&value);
    }
    println!(
        "UAVs {:?}, κ {:?}, PMI (i11, i12, i2) {:?}",
        act.uavs,
        space.kappas_of(&act),
        pmi
    );
    Ok(())
}

// ----------------------------------------------------------------------------------------- figures

#[derive(Args, Debug)]
pub struct FiguresArgs {
    /// Optimizer configuration (as `bhu opt train`); defaults if absent.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Utility table folder.
    #[arg(long)]
    utility: PathBuf,
    /// Output folder: runs/, fig5_reward.png, fig6_latency.png, fig7_lambda.png,
    /// fig9_rate_cdf.png, figures.json.
    #[arg(long)]
    out: PathBuf,
    /// λ values of the sweep (Figs. 7 and 9), search labels.
    #[arg(long, default_value = "0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9")]
    lambdas: String,
    /// λ values of the training curves with and without search labels (Figs. 5–6).
    #[arg(long, default_value = "0.1,0.3")]
    curve_lambdas: String,
    /// Override agent.steps of every run.
    #[arg(long)]
    steps: Option<usize>,
    /// Frames on which decision times are measured.
    #[arg(long, default_value_t = 10)]
    timing_frames: usize,
}

fn read_metrics(path: &Path) -> Result<Vec<Vec<f64>>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Ok(text
        .lines()
        .skip(1)
        .map(|l| l.split(',').filter_map(|v| v.parse::<f64>().ok()).collect())
        .collect())
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n;
    (m, var.sqrt())
}

fn figures(a: &FiguresArgs) -> Result<()> {
    use crate::plot::{cdf_panels, line_panels, CdfSeries, LineSeries2, PALETTE};
    let base = opt_config(a.config.as_deref(), None, None, a.steps)?;
    let lambdas: Vec<f64> = crate::output::parse_list(&a.lambdas, "--lambdas")?;
    let curve: Vec<f64> = crate::output::parse_list(&a.curve_lambdas, "--curve-lambdas")?;
    if lambdas.is_empty()
        || lambdas
            .iter()
            .chain(&curve)
            .any(|l| !(l.is_finite() && *l >= 0.0))
    {
        bail!("--lambdas / --curve-lambdas must list finite values ≥ 0");
    }
    let table = UtilityTable::load(&a.utility)?;
    let utility_dir = std::fs::canonicalize(&a.utility)?;
    let (mut env, train_rows, test_rows) = build_env(table, &base, &a.utility)?;
    ensure_dir(&a.out.join("runs"))?;
    // (name, λ, labels)
    let mut runs: Vec<(String, f64, agent::PrecoderLabels)> = lambdas
        .iter()
        .map(|&l| (format!("search-l{l}"), l, agent::PrecoderLabels::Search))
        .collect();
    for &l in &curve {
        if !lambdas.contains(&l) {
            runs.push((format!("search-l{l}"), l, agent::PrecoderLabels::Search));
        }
        runs.push((format!("critic-l{l}"), l, agent::PrecoderLabels::Critic));
    }
    let mut reports = serde_json::Map::new();
    let mut evals = std::collections::BTreeMap::new();
    for (name, lambda, labels) in &runs {
        let mut cfg = base.clone();
        cfg.env.reward.lambda = *lambda;
        cfg.agent.precoder_labels = *labels;
        if *labels == agent::PrecoderLabels::Critic {
            // The warm-up trains on search labels, which the label-free variant must not see.
            cfg.agent.denoiser_warmup_steps = 0;
        }
        env.config.reward.lambda = *lambda;
        let dir = a.out.join("runs").join(name);
        let done = Agent::load(&dir, &Device::flex())
            .ok()
            .filter(|(_, c, st)| *c == cfg && st.step >= cfg.agent.steps);
        let agent = match done {
            Some((agent, _, _)) => agent,
            None => {
                let resume = dir.join("state.json").exists();
                let t = train_run(
                    &cfg,
                    &env,
                    &train_rows,
                    &test_rows,
                    &dir,
                    resume,
                    &utility_dir,
                    name,
                )?;
                // Decisions use a plain device.
                Agent::load(&dir, &Device::flex()).map(|x| x.0).unwrap_or(t)
            }
        };
        let report = evaluate(
            &env,
            &agent,
            &test_rows,
            &train_rows,
            a.timing_frames,
            cfg.agent.seed,
        )?;
        let value = serde_json::to_value(&report)?;
        write_json(&dir.join("eval.json"), &value)?;
        println!(
            "{name:>16}: agent reward {:.4} (oracle {:.4}, best-fixed {:.4}), utility {:.4}, SINR {:.2} dB, max latency {:.4} s",
            report.policies["agent"].reward,
            report.policies["oracle"].reward,
            report.policies["best-fixed"].reward,
            report.policies["agent"].utility,
            report.policies["agent"].sinr_db,
            report.policies["agent"].max_latency_s
        );
        reports.insert(name.clone(), value);
        evals.insert(name.clone(), report);
    }
    // Figs. 5–6: training curves.
    let mut reward_series = Vec::new();
    let mut latency_series = Vec::new();
    for (i, &l) in curve.iter().enumerate() {
        for (j, kind) in ["search", "critic"].iter().enumerate() {
            let rows = read_metrics(
                &a.out
                    .join("runs")
                    .join(format!("{kind}-l{l}"))
                    .join("metrics.csv"),
            )?;
            let label = format!(
                "λ = {l}, {}",
                if *kind == "search" {
                    "search labels"
                } else {
                    "no labels (critic)"
                }
            );
            let color = PALETTE[(2 * i + j) % PALETTE.len()];
            reward_series.push(LineSeries2 {
                label: label.clone(),
                points: rows
                    .iter()
                    .filter(|r| r.len() >= 7)
                    .map(|r| (r[0], r[2]))
                    .collect(),
                color,
            });
            latency_series.push(LineSeries2 {
                label,
                points: rows
                    .iter()
                    .filter(|r| r.len() >= 7)
                    .map(|r| (r[0], r[3]))
                    .collect(),
                color,
            });
        }
    }
    line_panels(
        &a.out.join("fig5_reward.png"),
        "training step",
        &[(
            "Training reward (Fig. 5)".into(),
            "reward".into(),
            reward_series,
        )],
    )?;
    line_panels(
        &a.out.join("fig6_latency.png"),
        "training step",
        &[(
            "Training latency (Fig. 6)".into(),
            "max latency (s)".into(),
            latency_series,
        )],
    )?;
    // Fig. 7: utility and SINR vs λ.
    let sweep: Vec<(f64, &bhu_opt::baselines::EvalReport)> = lambdas
        .iter()
        .map(|&l| (l, &evals[&format!("search-l{l}")]))
        .collect();
    let pts = |f: &dyn Fn(&bhu_opt::baselines::PolicyStats) -> f64, p: &str| -> Vec<(f64, f64)> {
        sweep.iter().map(|(l, r)| (*l, f(&r.policies[p]))).collect()
    };
    line_panels(
        &a.out.join("fig7_lambda.png"),
        "latency weight λ",
        &[
            (
                "Weighted utility (Fig. 7)".into(),
                "α·PQ + (1−α)·IoU".into(),
                vec![
                    LineSeries2 {
                        label: "agent".into(),
                        points: pts(&|p| p.utility, "agent"),
                        color: PALETTE[0],
                    },
                    LineSeries2 {
                        label: "oracle".into(),
                        points: pts(&|p| p.utility, "oracle"),
                        color: PALETTE[1],
                    },
                ],
            ),
            (
                "Average SINR (Fig. 7)".into(),
                "mean post-MMSE SINR (dB)".into(),
                vec![
                    LineSeries2 {
                        label: "agent".into(),
                        points: pts(&|p| p.sinr_db, "agent"),
                        color: PALETTE[0],
                    },
                    LineSeries2 {
                        label: "oracle".into(),
                        points: pts(&|p| p.sinr_db, "oracle"),
                        color: PALETTE[1],
                    },
                ],
            ),
        ],
    )?;
    // Fig. 9: rate CDFs per λ.
    let cdf = |f: &dyn Fn(&bhu_opt::baselines::PolicyStats) -> &Vec<f64>| -> Vec<CdfSeries> {
        sweep
            .iter()
            .enumerate()
            .map(|(i, (l, r))| {
                let v = f(&r.policies["agent"]).clone();
                let (m, sd) = mean_std(&v);
                CdfSeries {
                    label: format!("λ = {l} ({m:.2} ± {sd:.2})"),
                    values: v,
                    color: PALETTE[i % PALETTE.len()],
                }
            })
            .collect()
    };
    cdf_panels(
        &a.out.join("fig9_rate_cdf.png"),
        "rate (bit/s/Hz)",
        &[
            ("Minimum UAV rate (Fig. 9)".into(), cdf(&|p| &p.min_rates)),
            ("Total rate (Fig. 9)".into(), cdf(&|p| &p.total_rates)),
        ],
    )?;
    write_json(
        &a.out.join("figures.json"),
        &json!({"runs": reports, "train_frames": train_rows.len(), "heldout_frames": test_rows.len()}),
    )?;
    println!(
        "{}: fig5_reward.png fig6_latency.png fig7_lambda.png fig9_rate_cdf.png figures.json",
        a.out.display()
    );
    Ok(())
}
