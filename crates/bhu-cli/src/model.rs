//! `bhu model`: the perception model's architecture and parameter counts.

use crate::output::print_json;
use anyhow::Result;
use bhu_perception::swin::{SwinConfig, PRESETS};
use bhu_perception::Device;
use clap::{Args, Subcommand};
use serde_json::json;

/// Subcommands of `bhu model`.
#[derive(Subcommand, Debug)]
pub enum ModelCommand {
    /// Parameter counts of a preset, counted from the initialised model (on the CPU): the Swin
    /// backbone (with its four stage-output LayerNorms, no classification head) and the pixel
    /// decoder.
    Info(InfoArgs),
}

/// Arguments of `bhu model info`.
#[derive(Args, Debug)]
pub struct InfoArgs {
    /// Model preset: nano, tiny (swin-t), small (swin-s), base (swin-b), large (swin-l).
    #[arg(long)]
    preset: String,
    /// Print one JSON object {preset, backbone_params, pixel_decoder_params, total_params,
    /// trainable_params} instead of the per-module table.
    #[arg(long)]
    json: bool,
}

/// Runs a `bhu model` subcommand.
pub fn run(cmd: ModelCommand) -> Result<()> {
    match cmd {
        ModelCommand::Info(args) => info(&args),
    }
}

fn info(args: &InfoArgs) -> Result<()> {
    let cfg = SwinConfig::preset(&args.preset)?;
    cfg.validate()?;
    let device = Device::flex();
    let backbone = cfg.init(&device);
    // Counted from the materialised parameter tensors (this initialises every parameter).
    let backbone_params = backbone.initialised_param_count();
    anyhow::ensure!(
        backbone_params == backbone.param_count(),
        "internal error: materialised parameters ({backbone_params}) differ from the module's \
         parameter shapes ({})",
        backbone.param_count()
    );
    // The pixel decoder is not built yet: it contributes no parameters so far.
    let pixel_decoder_params = 0usize;
    let total = backbone_params + pixel_decoder_params;
    // Nothing is frozen yet: every parameter is trainable.
    let trainable = total;
    if args.json {
        return print_json(&json!({
            "preset": args.preset.to_ascii_lowercase(),
            "backbone_params": backbone_params,
            "pixel_decoder_params": pixel_decoder_params,
            "total_params": total,
            "trainable_params": trainable,
        }));
    }
    println!(
        "preset {}: Swin backbone, embed {}, depths {:?}, heads {:?}, window {}, patch {}, MLP ratio {}",
        args.preset.to_ascii_lowercase(),
        cfg.embed_dim,
        cfg.depths,
        cfg.num_heads,
        cfg.window_size,
        cfg.patch_size,
        cfg.mlp_ratio
    );
    println!(
        "{:<14} {:>8} {:>7} {:>14}",
        "module", "channels", "stride", "parameters"
    );
    for (name, n) in backbone.param_breakdown() {
        let (channels, stride) = describe(&cfg, &name);
        println!("{name:<14} {channels:>8} {stride:>7} {n:>14}");
    }
    println!(
        "{:<14} {:>8} {:>7} {:>14}",
        "backbone", "", "", backbone_params
    );
    println!(
        "{:<14} {:>8} {:>7} {:>14}  (not built yet)",
        "pixel_decoder", "", "", pixel_decoder_params
    );
    println!("{:<14} {:>8} {:>7} {:>14}", "total", "", "", total);
    println!("{:<14} {:>8} {:>7} {:>14}", "trainable", "", "", trainable);
    println!("(known presets: {})", PRESETS.join(", "));
    Ok(())
}

/// Output channels and stride of a row of the breakdown (`patch_embed`, `stage{i}`, `norm{i}`,
/// `merge{i}`).
fn describe(cfg: &SwinConfig, name: &str) -> (String, String) {
    let index = |prefix: &str| {
        name.strip_prefix(prefix)
            .and_then(|s| s.parse::<usize>().ok())
    };
    if name == "patch_embed" {
        return (cfg.embed_dim.to_string(), cfg.patch_size.to_string());
    }
    if let Some(i) = index("stage").or_else(|| index("norm")) {
        return (
            cfg.stage_channels(i).to_string(),
            cfg.stage_stride(i).to_string(),
        );
    }
    if let Some(i) = index("merge") {
        return (
            cfg.stage_channels(i + 1).to_string(),
            cfg.stage_stride(i + 1).to_string(),
        );
    }
    (String::new(), String::new())
}
