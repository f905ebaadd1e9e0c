//! End-to-end tests of `bhu model info`: the JSON contract, the human table, and clean failures.

mod common;
use common::{fails, ok, ok_json, tmp};

/// Closed-form count of the nano backbone (embed 32, depths [2,2,2,2], heads [1,2,4,8], window 7),
/// as derived in crates/bhu-perception/tests/swin.rs.
const NANO_BACKBONE: u64 = 2_282_926;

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
    assert_eq!(v["pixel_decoder_params"].as_u64(), Some(0));
    assert_eq!(v["total_params"].as_u64(), Some(NANO_BACKBONE));
    assert_eq!(v["trainable_params"].as_u64(), Some(NANO_BACKBONE));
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
        "not built yet",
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
        &["unknown swin preset", "gigantic", "nano", "swin-l"],
    );
    fails(&["model", "info"], dir.path(), &["--preset"]);
}
