//! End-to-end tests of `bhu model info`: the JSON contract, the human table, and clean failures.

mod common;
use common::{fails, ok, ok_json, tmp};

/// Closed-form count of the nano backbone (embed 32, depths [2,2,2,2], heads [1,2,4,8], window 7),
/// as derived in crates/bhu-perception/tests/swin.rs.
const NANO_BACKBONE: u64 = 2_282_926;
/// The nano pixel decoder's closed form (crates/bhu-perception/tests/pixel_decoder.rs).
const NANO_PIXEL_DECODER: u64 = 295_744;
/// Whole nano model without BatchNorm running statistics, as PyTorch counts it:
/// `python3 reference/perception_torch.py --params` gives backbone 2,282,926 + pixel decoder
/// 295,744 + lift 7,540 + temporal 7,011,204 + loss weights 2 = 9,597,416; bhu adds the 4
/// learnable σ_u of the receiver's interpolation.
const NANO_TOTAL: u64 = 9_597_416 + 4;
/// Swin-L with the MaskDINO Swin-L pixel decoder (same script, `--backbone large --decoder
/// swin_l --temporal powerbev --bev-channels 64`: 242,702,206) + 4 σ_u.
const LARGE_TOTAL: u64 = 242_702_206 + 4;

#[test]
fn nano_json_contract() {
    let dir = tmp();
    let v = ok_json(&["model", "info", "--preset", "nano", "--json"], dir.path());
    let obj = v.as_object().unwrap();
    let mut keys: Vec<&str> = obj.keys().map(String::as_str).collect();
    keys.sort_unstable();
    assert_eq!(
        keys,
        [
            "backbone_params",
            "pixel_decoder_params",
            "preset",
            "total_params",
            "trainable_params"
        ]
    );
    assert_eq!(v["preset"], "nano");
    assert_eq!(v["backbone_params"].as_u64(), Some(NANO_BACKBONE));
    assert_eq!(v["pixel_decoder_params"].as_u64(), Some(NANO_PIXEL_DECODER));
    assert_eq!(v["total_params"].as_u64(), Some(NANO_TOTAL));
    assert_eq!(v["trainable_params"].as_u64(), Some(NANO_TOTAL));
}

#[test]
fn swin_l_json_counts_the_paper_model() {
    let dir = tmp();
    let v = ok_json(
        &["model", "info", "--preset", "swin-l", "--json"],
        dir.path(),
    );
    assert_eq!(v["preset"], "swin-l");
    assert_eq!(v["backbone_params"].as_u64(), Some(195_201_204));
    assert_eq!(v["pixel_decoder_params"].as_u64(), Some(12_630_016));
    assert_eq!(v["total_params"].as_u64(), Some(LARGE_TOTAL));
}

#[test]
fn config_file_overrides_the_preset() {
    let dir = tmp();
    let cfg = dir.path().join("m.toml");
    std::fs::write(&cfg, "[pixel_decoder]\nencoder_layers = 1\n").unwrap();
    let cfg_s = cfg.to_str().unwrap();
    let v = ok_json(
        &[
            "model", "info", "--preset", "nano", "--config", cfg_s, "--json",
        ],
        dir.path(),
    );
    // One of the two nano encoder layers gone: the pixel decoder shrinks, the backbone does not.
    assert!(v["pixel_decoder_params"].as_u64().unwrap() < NANO_PIXEL_DECODER);
    assert_eq!(v["backbone_params"].as_u64(), Some(NANO_BACKBONE));
    std::fs::write(&cfg, "preset = \"large\"\n").unwrap();
    fails(
        &[
            "model", "info", "--preset", "nano", "--config", cfg_s, "--json",
        ],
        dir.path(),
        &["preset"],
    );
    std::fs::write(&cfg, "[lift]\nbev_chanels = 3\n").unwrap();
    fails(
        &["model", "info", "--preset", "nano", "--config", cfg_s],
        dir.path(),
        &["lift.bev_chanels"],
    );
}

#[test]
fn tiny_json_counts_swin_t() {
    let dir = tmp();
    let v = ok_json(
        &["model", "info", "--preset", "swin-t", "--json"],
        dir.path(),
    );
    assert_eq!(v["backbone_params"].as_u64(), Some(27_520_698));
}

#[test]
fn human_table_lists_every_module() {
    let dir = tmp();
    let out = ok(&["model", "info", "--preset", "nano"], dir.path());
    for name in [
        "patch_embed",
        "stage0",
        "stage3",
        "merge0",
        "merge2",
        "norm0",
        "norm3",
        "backbone",
        "pixel_decoder",
        "pixel_decoder.encoder",
        "temporal",
        "total",
    ] {
        assert!(out.contains(name), "table lacks {name}:\n{out}");
    }
    assert!(!out.contains("merge3"));
    assert!(out.contains(&NANO_BACKBONE.to_string()));
}

#[test]
fn bad_preset_is_a_clean_error() {
    let dir = tmp();
    fails(
        &["model", "info", "--preset", "gigantic", "--json"],
        dir.path(),
        &["unknown model preset", "gigantic", "nano", "swin-l"],
    );
    fails(&["model", "info"], dir.path(), &["--preset"]);
}
