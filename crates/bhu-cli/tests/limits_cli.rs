//! Sizes that come from options or input are checked, with their estimated memory, before
//! anything is allocated: each case below used to abort (or swap) on a multi-GB allocation and
//! must now fail at once with a one-line error naming the option and the limit.

mod common;
use common::{fails, text, tmp};
use std::path::Path;

fn s(p: &Path) -> &str {
    p.to_str().expect("UTF-8 path")
}

#[test]
fn link_simulate_refuses_a_frame_count_beyond_memory() {
    let dir = tmp();
    let out = dir.path().join("sim");
    let err = fails(
        &[
            "link",
            "simulate",
            "--frames",
            "100000000",
            "--out",
            s(&out),
        ],
        dir.path(),
        &["--frames 100000000", "GB of memory", "BHU_MEMORY_LIMIT_GB"],
    );
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(!out.exists());
}

/// `link channel` streams its frames to the file, so its bound is the disk (and the sidecar's
/// per-frame geometry in memory), not one array of every frame.
#[test]
fn link_channel_refuses_a_file_beyond_the_disk() {
    let dir = tmp();
    let out = dir.path().join("h.npy");
    fails(
        &["link", "channel", "--frames", "100000000", "--out", s(&out)],
        dir.path(),
        &["--frames 100000000"],
    );
    assert!(!out.exists());
}

#[test]
fn link_config_refuses_a_frame_channel_beyond_a_gigabyte() {
    let dir = tmp();
    let cfg = dir.path().join("big.toml");
    // 4 UAVs × 4096 subcarriers × 1024 symbols × 32 × 4 ports ≈ 34 GB per frame.
    std::fs::write(
        &cfg,
        "subcarriers = 4096\nsymbols = 1024\n[bs_array]\nn_horizontal = 4\nn_vertical = 4\n",
    )
    .unwrap();
    let out = dir.path().join("h.npy");
    fails(
        &[
            "link",
            "channel",
            "--config",
            s(&cfg),
            "--frames",
            "1",
            "--out",
            s(&out),
        ],
        dir.path(),
        &["one frame's channel", "GB"],
    );
    assert!(!out.exists());
}

#[test]
fn importance_train_refuses_channels_beyond_memory() {
    let dir = tmp();
    let out = dir.path().join("run");
    // The estimate is checked before the dataset is even opened.
    fails(
        &[
            "importance",
            "train",
            "--data",
            "no-such-dataset",
            "--out",
            s(&out),
            "--channels",
            "100000",
        ],
        dir.path(),
        &["--channels 100000", "GB of memory"],
    );
    assert!(!out.exists());
}

/// A batch size whose activations overflow any integer is refused by the estimate, not by a
/// panic or a wrapped product.
#[test]
fn importance_train_refuses_an_absurd_batch_size() {
    let dir = tmp();
    let out = dir.path().join("run");
    fails(
        &[
            "importance",
            "train",
            "--data",
            "no-such-dataset",
            "--out",
            s(&out),
            "--batch-size",
            "18446744073709551615",
        ],
        dir.path(),
        &["--batch-size 18446744073709551615", "GB of memory"],
    );
    assert!(!out.exists());
}

#[test]
fn scene_generate_refuses_a_dataset_whose_tables_exceed_memory() {
    let dir = tmp();
    let out = dir.path().join("ds");
    fails(
        &[
            "scene",
            "generate",
            "--scenes",
            "100000",
            "--samples-per-scene",
            "100000",
            "--out",
            s(&out),
        ],
        dir.path(),
        &["--scenes 100000", "GB of memory"],
    );
    assert!(!out.exists());
}

/// A 10000×10000 PNG: refused on its header (the default limit is the receiver's, just above
/// 1920×1080), and, with a larger pixel limit, by the memory estimate.
#[test]
fn sparsify_refuses_an_image_beyond_the_limits_before_decoding_it() {
    let dir = tmp();
    let png = dir.path().join("huge.png");
    let mut bytes = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut bytes),
        &vec![0u8; 10_000 * 10_000],
        10_000,
        10_000,
        image::ColorType::L8,
    )
    .unwrap();
    std::fs::write(&png, bytes).unwrap();
    let out = dir.path().join("out");
    let args = [
        "sparsify",
        "--image",
        s(&png),
        "--kappa",
        "0.1",
        "--out",
        s(&out),
    ];
    fails(
        &args,
        dir.path(),
        &[
            "10000×10000 = 100000000 pixels",
            "--max-image-pixels 2097152",
        ],
    );
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_bhu"))
        .args(args)
        .args(["--max-image-pixels", "268435456"])
        .env("BHU_MEMORY_LIMIT_GB", "2")
        .current_dir(dir.path())
        .output()
        .unwrap();
    let stderr = text(&run.stderr);
    assert_eq!(run.status.code(), Some(1), "{stderr}");
    assert!(
        stderr.contains("6.4 GB of memory, above the limit of 2.0 GB"),
        "{stderr}"
    );
    assert!(!out.exists());
}

/// The limit is on the image that is sent: a 4000×3000 photo above it passes with a --resize
/// below it (the source only has to fit in memory), and is refused without.
#[test]
fn sparsify_limits_the_resized_image_not_the_source() {
    let dir = tmp();
    let png = dir.path().join("photo.png");
    let mut bytes = Vec::new();
    image::ImageEncoder::write_image(
        image::codecs::png::PngEncoder::new(&mut bytes),
        &vec![128u8; 4000 * 3000],
        4000,
        3000,
        image::ColorType::L8,
    )
    .unwrap();
    std::fs::write(&png, bytes).unwrap();
    let out = dir.path().join("out");
    let args = [
        "sparsify",
        "--image",
        s(&png),
        "--kappa",
        "0.1",
        "--out",
        s(&out),
    ];
    fails(&args, dir.path(), &["4000×3000 = 12000000 pixels"]);
    assert!(!out.exists());
    let mut resized = args.to_vec();
    resized.extend(["--resize", "480x224"]);
    common::ok(&resized, dir.path());
    assert!(out.join("packet.bin").is_file());
}
