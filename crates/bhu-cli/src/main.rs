//! `bhu` — communication-efficient multi-UAV cooperative perception, one binary.

mod closed_loop;
mod demo;
mod importance;
mod link;
mod metrics;
mod model;
mod opt;
mod output;
mod plot;
mod scene;
mod sparsify;
mod train;

use clap::{Parser, Subcommand};

// Keeps freed frame buffers for reuse instead of returning them to the OS (no per-frame page faults).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;
use std::process::ExitCode;

/// bhu: several UAVs watch ground traffic from 50 m, send their most informative pixels over a
/// multi-user MIMO uplink, and a ground server fuses the views into a bird's-eye view.
///
/// Units: frequencies in Hz, powers in dBm (configs) or W (channel files), noise variance σ² in the
/// channel file's units, rates in bit/s/Hz, throughput in bit/s, latency in s, data sizes in bits.
#[derive(Parser, Debug)]
#[command(name = "bhu", version, propagate_version = true)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the end-to-end demonstration on built-in defaults: the link layer (4 UAVs at 50 m, one BS,
    /// a few frames of TR 38.901 UMa-AV channels, exact precoder search, rates, latencies, bounds),
    /// then Top-K sparsification of every UAV image sent at that link's throughput, then the
    /// closed loop with the shipped perception model and DRL agent, and its HTML report. Writes
    /// its tables, images, plots and report to --out.
    Demo(demo::DemoArgs),
    /// The wireless link layer: 3GPP aerial channels, Type-I codebook, MU-MIMO MMSE, exact search.
    #[command(subcommand)]
    Link(link::LinkCommand),
    /// Top-K visual sparsification: importance scores, exact selection, packets, reconstruction.
    Sparsify(sparsify::SparsifyArgs),
    /// Vehicle IoU and temporally consistent panoptic quality (PQ, SQ, RQ; FIERY's definitions) of
    /// predicted instance maps against ground truth.
    Metrics(metrics::MetricsArgs),
    /// Synthetic multi-UAV traffic scenes and Air-Co-Pred (nuScenes-format) datasets: generate,
    /// inspect, draw, and export BEV ground truth.
    #[command(subcommand)]
    Scene(scene::SceneCommand),
    /// The perception model: architecture presets (Swin nano … swin-l) and parameter counts.
    #[command(subcommand)]
    Model(model::ModelCommand),
    /// Train the perception model (AdamW, seeded, exact --resume) on a nuScenes-format dataset.
    Train(train::TrainArgs),
    /// Evaluate a trained model on the val split: IoU, VPQ, PQ, SQ, RQ and uplink bits, at any
    /// κ and UAV subset.
    Eval(train::EvalArgs),
    /// The onboard importance network φ_RGB: train it on vehicle masks, export its maps as .npy
    /// for `bhu sparsify`, compare them with the gradient baseline.
    #[command(subcommand)]
    Importance(importance::ImportanceCommand),
    /// The DDIM-based DRL optimizer: measured utility tables, training (Q-network + conditional
    /// DDIM precoders), evaluation against the oracle and baselines, single decisions.
    #[command(subcommand)]
    Opt(opt::OptCommand),
    /// The closed loop, frame by frame: channels, the policy's decision, real Top-K packets over
    /// the MU-MIMO uplink with a deadline, the server's reconstruction and BEV prediction,
    /// IoU / VPQ and the reward. `bhu run merge` joins its shards.
    Run(closed_loop::RunArgs),
    /// One self-contained HTML report of a `bhu run` folder: a frame slider over the decisions,
    /// UAV views, reconstructions and BEV predictions, time series and summary tables.
    Report(closed_loop::ReportArgs),
}

fn main() -> ExitCode {
    // Like other Unix tools, end quietly when stdout is closed early (`bhu … | head`) instead of
    // panicking in `println!` on EPIPE.
    #[cfg(unix)]
    // SAFETY: restoring the default disposition of one signal before any thread is started.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => demo::run(&args),
        Command::Link(cmd) => link::run(cmd),
        Command::Sparsify(args) => sparsify::run(&args),
        Command::Metrics(args) => metrics::run(&args),
        Command::Scene(cmd) => scene::run(cmd),
        Command::Model(cmd) => model::run(cmd),
        Command::Train(args) => train::run_train(&args),
        Command::Eval(args) => train::run_eval(&args),
        Command::Importance(cmd) => importance::run(cmd),
        Command::Opt(cmd) => opt::run(cmd),
        Command::Run(args) => closed_loop::run_cmd(&args),
        Command::Report(args) => closed_loop::report_cmd(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
