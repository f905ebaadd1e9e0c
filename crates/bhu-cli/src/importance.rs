//! `bhu importance train | export | eval`: the onboard importance network φ_RGB.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Subcommand};
use serde_json::json;

use bhu_perception::importance::data::{
    frames, load_frame, spread, Frame, FrameRef, IMAGE_HEIGHT, IMAGE_WIDTH,
};
use bhu_perception::importance::metrics::{image_from_chw, selection_stats, SelectionStats};
use bhu_perception::importance::train::{train, ImportanceTrainOptions};
use bhu_perception::importance::{images_tensor, ImportanceNet, ImportanceNetConfig};
use bhu_perception::{checkpoint, Device};
use bhu_scene::nuscenes::{Dataset, Split};
use bhu_sparse::importance::ImportanceMap;
use bhu_sparse::recon::ReconParams;
use bhu_sparse::score::ScoreKind;

use crate::output::{
    check_memory, ensure_dir, parse_list, print_json, progress, write_atomic, write_json,
};

/// File of the network configuration in a run directory.
const CONFIG_FILE: &str = "importance.json";
/// File of the weights in a run directory.
const WEIGHTS_FILE: &str = "model.safetensors";
/// Every file `bhu importance train` writes into its run directory.
const RUN_FILES: [&str; 4] = [CONFIG_FILE, "steps.csv", WEIGHTS_FILE, "train.json"];

#[derive(Subcommand, Debug)]
pub enum ImportanceCommand {
    /// Train φ_RGB on the train split: per-pixel vehicle masks projected from the 3-D boxes,
    /// BCE with a vehicle weight, AdamW, seeded. Writes importance.json, train.json, steps.csv
    /// and model.safetensors to --out.
    Train(TrainArgs),
    /// Write φ_RGB's importance map of every image of a split as <sample_data token>.npy
    /// (float64 [224, 480], values in [0, 1]) with the 224×480 image it belongs to
    /// (<token>.png), ready for `bhu sparsify --image X.png --importance X.npy`.
    Export(ExportArgs),
    /// Compare φ_RGB's maps with the gradient baseline on the val split at each κ, under the
    /// paper's score and the raw score: vehicle-pixel recall of the Top-K selection and the PSNR
    /// of the Gaussian reconstruction inside the vehicle masks (and over the whole image).
    Eval(EvalArgs),
}

/// Arguments of `bhu importance train`.
#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Dataset root (nuScenes format).
    #[arg(long)]
    data: PathBuf,
    /// Run directory: new or empty (an existing run is never overwritten).
    #[arg(long)]
    out: PathBuf,
    /// Passes over the training images.
    #[arg(long, default_value_t = 4)]
    epochs: usize,
    /// Train on at most this many images, spread over the train split (0 = all).
    #[arg(long, default_value_t = 0)]
    max_images: usize,
    /// Seed of the init, the image order and the flips.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// AdamW learning rate.
    #[arg(long, default_value_t = 2e-3, allow_negative_numbers = true)]
    lr: f64,
    /// Images per optimiser step.
    #[arg(long, default_value_t = 4)]
    batch_size: usize,
    /// Channels of the stages (each halves the resolution).
    #[arg(long, default_value = "16,32,48")]
    channels: String,
    /// Weight of the vehicle class in the BCE.
    #[arg(long, default_value_t = 10.0)]
    pos_weight: f64,
}

/// Arguments of `bhu importance export`.
#[derive(Args, Debug)]
pub struct ExportArgs {
    /// A run directory of `bhu importance train` (or its model.safetensors).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Dataset root.
    #[arg(long)]
    data: PathBuf,
    /// Output directory.
    #[arg(long)]
    out: PathBuf,
    /// train, val or all.
    #[arg(long, default_value = "val")]
    split: String,
    /// At most this many images, spread over the split (0 = all).
    #[arg(long, default_value_t = 0)]
    max_images: usize,
}

/// Arguments of `bhu importance eval`.
#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A run directory of `bhu importance train` (or its model.safetensors).
    #[arg(long)]
    checkpoint: PathBuf,
    /// Dataset root; the val split is evaluated.
    #[arg(long)]
    data: PathBuf,
    /// Top-K ratios κ, comma-separated.
    #[arg(long, default_value = "0.05,0.15,0.25")]
    kappas: String,
    /// At most this many val images, spread over the split (0 = all).
    #[arg(long, default_value_t = 0)]
    max_images: usize,
    /// Print the table as one JSON object.
    #[arg(long)]
    json: bool,
}

pub fn run(cmd: ImportanceCommand) -> Result<()> {
    match cmd {
        ImportanceCommand::Train(a) => run_train(&a),
        ImportanceCommand::Export(a) => run_export(&a),
        ImportanceCommand::Eval(a) => run_eval(&a),
    }
}

fn open(data: &Path) -> Result<Dataset> {
    Dataset::open(data).with_context(|| format!("opening the dataset {}", data.display()))
}

/// Refuses to hold more images (RGB and vehicle mask at the network's input size) than the
/// memory limit allows.
fn check_images_fit(images: usize) -> Result<()> {
    check_memory(
        &format!("holding {images} images"),
        images as u128 * (4 * IMAGE_HEIGHT * IMAGE_WIDTH) as u128,
        "lower --max-images",
    )
}

fn load_all(ds: &Dataset, refs: &[FrameRef], what: &str) -> Result<Vec<Frame>> {
    check_images_fit(refs.len())?;
    let bar = progress(refs.len() as u64, what);
    let mut out = Vec::with_capacity(refs.len());
    for f in refs {
        out.push(load_frame(ds, f)?);
        bar.inc(1);
    }
    bar.finish_and_clear();
    Ok(out)
}

/// Refuses an --out that already holds something (as `bhu train` does): a run is never
/// overwritten.
fn refuse_non_empty(out: &Path) -> Result<()> {
    match std::fs::read_dir(out) {
        Ok(mut entries) => {
            if entries.next().is_some() {
                bail!(
                    "--out {} is not empty: bhu importance train does not overwrite a run; pick \
                     another --out",
                    out.display()
                );
            }
            Ok(())
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e).with_context(|| format!("--out {}", out.display())),
    }
}

fn run_train(a: &TrainArgs) -> Result<()> {
    let channels: Vec<usize> = parse_list(&a.channels, "--channels")?;
    let cfg = ImportanceNetConfig::new()
        .with_channels(channels)
        .with_pos_weight(a.pos_weight);
    cfg.validate()?;
    let opts = ImportanceTrainOptions {
        epochs: a.epochs,
        batch_size: a.batch_size,
        learning_rate: a.lr,
        seed: a.seed,
        ..Default::default()
    };
    if opts.epochs == 0 || opts.batch_size == 0 {
        bail!("--epochs and --batch-size must be at least 1");
    }
    if !(a.lr.is_finite() && a.lr > 0.0) {
        bail!("--lr must be positive, got {}", a.lr);
    }
    check_memory(
        &format!(
            "training with --channels {} and --batch-size {}",
            a.channels, a.batch_size
        ),
        cfg.training_memory_bytes(opts.batch_size, IMAGE_HEIGHT, IMAGE_WIDTH),
        "use fewer or narrower --channels, or a smaller --batch-size",
    )?;
    refuse_non_empty(&a.out)?;
    let ds = open(&a.data)?;
    let refs = spread(&frames(&ds, Split::Train), a.max_images);
    if refs.is_empty() {
        bail!("{}: the train split has no camera images", a.data.display());
    }
    let loaded = load_all(&ds, &refs, "load")?;
    let vehicle_frac = loaded
        .iter()
        .map(|f| f.mask.iter().filter(|&&v| v != 0).count())
        .sum::<usize>() as f64
        / (loaded.len() * IMAGE_HEIGHT * IMAGE_WIDTH) as f64;
    eprintln!(
        "training φ_RGB ({} parameters) on {} images ({:.2} % vehicle pixels), {} epochs",
        cfg.param_count(),
        loaded.len(),
        100.0 * vehicle_frac,
        opts.epochs
    );
    let created = !a.out.exists();
    ensure_dir(&a.out)?;
    let result = train_into(a, &cfg, &opts, &loaded, vehicle_frac);
    if result.is_err() {
        // Nothing half-written: --out was empty, so any run file in it is this run's.
        for f in RUN_FILES {
            let _ = std::fs::remove_file(a.out.join(f));
        }
        if created {
            let _ = std::fs::remove_dir(&a.out);
        }
    }
    result
}

/// Trains and writes the run's files into the (empty) --out.
fn train_into(
    a: &TrainArgs,
    cfg: &ImportanceNetConfig,
    opts: &ImportanceTrainOptions,
    loaded: &[Frame],
    vehicle_frac: f64,
) -> Result<()> {
    let refs_len = loaded.len();
    let mut csv = String::from("step,epoch,loss,grad_norm\n");
    let bar = progress(
        (opts.epochs * refs_len.div_ceil(opts.batch_size)) as u64,
        "train",
    );
    let t0 = std::time::Instant::now();
    let net = train(cfg, loaded, opts, &Device::flex(), &mut |s| {
        let _ = writeln!(csv, "{},{},{},{}", s.step, s.epoch, s.loss, s.grad_norm);
        bar.set_message(format!("epoch {} loss {:.4}", s.epoch + 1, s.loss));
        bar.inc(1);
        if bar.is_hidden() && (s.step % 10 == 0 || s.step == 1) {
            eprintln!(
                "step {:>5}  epoch {}  loss {:.4}  |g| {:.3}",
                s.step,
                s.epoch + 1,
                s.loss,
                s.grad_norm
            );
        }
    })?;
    bar.finish_and_clear();
    let seconds = t0.elapsed().as_secs_f64();
    write_json(&a.out.join(CONFIG_FILE), &serde_json::to_value(cfg)?)?;
    write_atomic(&a.out.join("steps.csv"), csv.as_bytes())?;
    let weights = a.out.join(WEIGHTS_FILE);
    checkpoint::save_safetensors(&net, &weights)?;
    write_json(
        &a.out.join("train.json"),
        &json!({
            "data": a.data.display().to_string(),
            "images": loaded.len(),
            "vehicle_pixel_fraction": vehicle_frac,
            "epochs": opts.epochs,
            "batch_size": opts.batch_size,
            "learning_rate": opts.learning_rate,
            "weight_decay": opts.weight_decay,
            "seed": opts.seed,
            "train_seconds": seconds,
        }),
    )?;
    eprintln!("wrote {} ({seconds:.1} s of training)", weights.display());
    Ok(())
}

/// The network of a run directory (or of a .safetensors file in one), on the CPU.
fn load_net(checkpoint_path: &Path) -> Result<ImportanceNet> {
    bhu_perception::importance::load_run(checkpoint_path, &Device::flex()).map_err(|e| anyhow!(e))
}

/// φ_RGB's maps of `frames` (f64, row-major 224 × 480 each), in batches.
fn network_maps(net: &ImportanceNet, frames: &[Frame]) -> Result<Vec<Vec<f64>>> {
    let device = Device::flex();
    let (h, w) = (IMAGE_HEIGHT, IMAGE_WIDTH);
    let mut out = Vec::with_capacity(frames.len());
    for chunk in frames.chunks(8) {
        let imgs: Vec<&[u8]> = chunk.iter().map(|f| f.image_chw.as_slice()).collect();
        let probs = net
            .importance(images_tensor(&imgs, h, w, &device))
            .into_data()
            .try_into_vec::<f32>()
            .map_err(|e| anyhow!("reading the maps: {e:?}"))?;
        out.extend(
            probs
                .chunks(h * w)
                .map(|m| m.iter().map(|&v| v as f64).collect::<Vec<_>>()),
        );
    }
    Ok(out)
}

/// Loads `refs` a batch at a time and calls `each` with every reference, its frame and φ_RGB's
/// map of it, in order.
fn for_each_map(
    ds: &Dataset,
    net: &ImportanceNet,
    refs: &[FrameRef],
    mut each: impl FnMut(&FrameRef, &Frame, Vec<f64>) -> Result<()>,
) -> Result<()> {
    for chunk in refs.chunks(8) {
        let loaded = chunk
            .iter()
            .map(|f| load_frame(ds, f))
            .collect::<Result<Vec<_>, _>>()?;
        let maps = network_maps(net, &loaded)?;
        for ((f, fr), map) in chunk.iter().zip(&loaded).zip(maps) {
            each(f, fr, map)?;
        }
    }
    Ok(())
}

fn run_export(a: &ExportArgs) -> Result<()> {
    let split: Split = a.split.parse()?;
    let net = load_net(&a.checkpoint)?;
    let ds = open(&a.data)?;
    let refs = spread(&frames(&ds, split), a.max_images);
    if refs.is_empty() {
        bail!(
            "{}: the {} split has no camera images",
            a.data.display(),
            a.split
        );
    }
    ensure_dir(&a.out)?;
    let (h, w) = (IMAGE_HEIGHT, IMAGE_WIDTH);
    let bar = progress(refs.len() as u64, "export");
    for_each_map(&ds, &net, &refs, |f, fr, map| {
        let arr = bhu_npy::NpyArray::new(vec![h, w], bhu_npy::NpyData::F64(map))?;
        bhu_npy::write_file(a.out.join(format!("{}.npy", f.sample_data_token)), &arr)?;
        let mut hwc = vec![0u8; 3 * h * w];
        for c in 0..3 {
            for p in 0..h * w {
                hwc[3 * p + c] = fr.image_chw[c * h * w + p];
            }
        }
        let img = image::RgbImage::from_raw(w as u32, h as u32, hwc)
            .ok_or_else(|| anyhow!("image buffer size"))?;
        let png = a.out.join(format!("{}.png", f.sample_data_token));
        img.save(&png)
            .with_context(|| format!("writing {}", png.display()))?;
        bar.inc(1);
        Ok(())
    })?;
    bar.finish_and_clear();
    eprintln!(
        "wrote {} maps (+ their 224×480 images) to {}",
        refs.len(),
        a.out.display()
    );
    Ok(())
}

fn run_eval(a: &EvalArgs) -> Result<()> {
    let kappas: Vec<f64> = parse_list(&a.kappas, "--kappas")?;
    if kappas.is_empty() || kappas.iter().any(|k| !(*k > 0.0 && *k <= 1.0)) {
        bail!("--kappas must be ratios in (0, 1], got {:?}", a.kappas);
    }
    let net = load_net(&a.checkpoint)?;
    let ds = open(&a.data)?;
    let refs = spread(&frames(&ds, Split::Val), a.max_images);
    if refs.is_empty() {
        bail!("{}: the val split has no camera images", a.data.display());
    }
    let (h, w) = (IMAGE_HEIGHT, IMAGE_WIDTH);
    let scores = [("paper", ScoreKind::Paper), ("raw", ScoreKind::Raw)];
    let sources = ["phi_rgb", "gradient"];
    // stats[source][score][kappa]
    let mut stats = vec![vec![vec![SelectionStats::default(); kappas.len()]; scores.len()]; 2];
    let recon = ReconParams::default();
    let bar = progress(refs.len() as u64, "eval");
    for_each_map(&ds, &net, &refs, |_, fr, map| {
        let image = image_from_chw(&fr.image_chw, h, w)?;
        let pair = [
            ImportanceMap::new(h, w, map)?,
            ImportanceMap::gradient(&image),
        ];
        for (si, m) in pair.iter().enumerate() {
            for (ki, (_, score)) in scores.iter().enumerate() {
                for (ci, &kappa) in kappas.iter().enumerate() {
                    let s = selection_stats(&image, m, &fr.mask, kappa, *score, &recon)?;
                    stats[si][ki][ci].add(&s);
                }
            }
        }
        bar.inc(1);
        Ok(())
    })?;
    bar.finish_and_clear();
    let finite = |v: f64| if v.is_finite() { json!(v) } else { json!(null) };
    let mut rows = Vec::new();
    let mut table = format!(
        "{} val images, {:.2} % vehicle pixels\n{:<9} {:<6} {:>5} {:>15} {:>17} {:>14}\n",
        refs.len(),
        100.0 * stats[0][0][0].vehicle_pixels as f64 / stats[0][0][0].pixels as f64,
        "map",
        "score",
        "kappa",
        "vehicle recall",
        "vehicle PSNR dB",
        "image PSNR dB"
    );
    for (ci, &kappa) in kappas.iter().enumerate() {
        for (ki, (score_name, _)) in scores.iter().enumerate() {
            for (si, source) in sources.iter().enumerate() {
                let s = &stats[si][ki][ci];
                let _ = writeln!(
                    table,
                    "{:<9} {:<6} {:>5.2} {:>15.4} {:>17.2} {:>14.2}",
                    source,
                    score_name,
                    kappa,
                    s.vehicle_recall(),
                    s.psnr_vehicle_db(),
                    s.psnr_all_db()
                );
                rows.push(json!({
                    "map": source,
                    "score": score_name,
                    "kappa": kappa,
                    "images": s.frames,
                    "selected": s.selected,
                    "vehicle_pixels": s.vehicle_pixels,
                    "selected_vehicle_pixels": s.selected_vehicle,
                    "vehicle_recall": finite(s.vehicle_recall()),
                    "vehicle_precision": finite(s.vehicle_precision()),
                    "vehicle_psnr_db": finite(s.psnr_vehicle_db()),
                    "image_psnr_db": finite(s.psnr_all_db()),
                }));
            }
        }
    }
    if a.json {
        print_json(&json!({
            "images": refs.len(),
            "kappas": kappas,
            "rows": rows,
        }))
    } else {
        print!("{table}");
        Ok(())
    }
}
