//! Criterion benchmarks of the closed loop's stages for one frame (`cargo bench -p bhu-loop
//! --bench loop_stages`), at the paper's image size (1600×900 originals → 480×224) with the
//! CPU perception model of `configs/nano.toml` (seeded weights: the timing does not depend on
//! them) and 4 UAVs:
//!
//! - `onboard_uav`: one UAV's onboard work on its image: gradient importance, the packets at the
//!   3 κ levels (0.05, 0.15, 0.25) and its report;
//! - `server_decode_uav`: the server decodes one κ = 0.05 packet into the sparse image and mask,
//!   and reconstructs it (the report's picture);
//! - `lift_4_images`: the per-image stages (interpolation, backbone, pixel decoder, lift head) of
//!   the 4 images a frame brings; each is reused by three predictions;
//! - `predict_12_lifted`: splat, fusion and temporal decoder over the 12 held images of t−2 … t0;
//! - `metrics`: PowerBEV post-processing and FIERY's IoU / VPQ of one prediction.
//!
//! `bhu run` also reports the per-stage time of every run (`summary.json`, `timing`).

use std::hint::black_box;
use std::time::Duration;

use bhu_opt::utility::compute::{logits_accumulators, onboard_image};
use bhu_perception::config::PerceptionConfig;
use bhu_perception::data::{ExampleBuilder, UplinkConfig};
use bhu_perception::model::ReceivedImage;
use bhu_scene::nuscenes::fixture::{tiny_scenes, write_dataset, FixtureOptions};
use bhu_scene::nuscenes::{Dataset, Split, DEFAULT_VERSION};
use bhu_sparse::image::Image;
use bhu_sparse::importance::ImportanceMap;
use bhu_sparse::packet::DecodeLimits;
use bhu_sparse::pipeline::{receive_with, received_image};
use bhu_sparse::recon::ReconParams;
use bhu_sparse::score::ScoreKind;
use burn::tensor::Device;
use criterion::{criterion_group, criterion_main, Criterion};

const NANO: &str = include_str!("../../../configs/nano.toml");

fn stages(c: &mut Criterion) {
    let dir = tempfile::tempdir().expect("tempdir");
    let o = FixtureOptions {
        scenes: 1,
        samples: 7,
        width: 1600,
        height: 900,
        ..FixtureOptions::default()
    };
    write_dataset(dir.path(), DEFAULT_VERSION, &tiny_scenes(&o), o.style).expect("dataset");
    let ds = Dataset::open(dir.path()).expect("open");
    let cfg = PerceptionConfig::from_toml(NANO).expect("nano config");
    let device = Device::flex();
    let model = cfg.init_seeded(0, &device).expect("model");
    let seq = ds.sequences(Split::All, 7, 1).expect("sequences")[0].clone();
    let full = UplinkConfig {
        kappa: 1.0,
        ..UplinkConfig::default()
    };
    let ex = ExampleBuilder::new(&ds, &[0, 1, 2, 3], cfg.grid().expect("grid"), full)
        .expect("builder")
        .build(&seq)
        .expect("example");
    let (h, w) = (ex.height, ex.width);
    let plane = h * w;
    let image_of = |i: usize| {
        Image::new(
            3,
            h,
            w,
            ex.images[i * 3 * plane..(i + 1) * 3 * plane].to_vec(),
        )
        .expect("image")
    };
    let kappas = [0.05, 0.15, 0.25];
    // The 12 images as the server holds them at κ = 0.05.
    let mut received = Vec::new();
    let mut packet = Vec::new();
    for i in 0..12 {
        let image = image_of(i);
        let importance = ImportanceMap::gradient(&image);
        let sent = onboard_image(
            &image,
            &importance,
            &kappas,
            ScoreKind::Paper,
            8,
            (i % 4) as u16,
            0,
        )
        .expect("onboard");
        let (_, p) = receive_with(
            &sent.packets[0],
            &ReconParams::default(),
            &DecodeLimits::default(),
        )
        .expect("decode");
        let (img, mask) = received_image(&p);
        received.push(ReceivedImage {
            image: img,
            mask,
            uav: i % 4,
            frame: i / 4,
            intrinsics: ex.intrinsics[i],
            extrinsics: ex.extrinsics[i],
        });
        packet = sent.packets[0].clone();
    }
    let lifted = model.lift_received(&received, h, w).expect("lift");
    let out = model
        .predict_lifted(&cfg, &lifted, h, w, &device)
        .expect("predict");

    let mut g = c.benchmark_group("loop");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    let image = image_of(8);
    g.bench_function("onboard_uav", |b| {
        b.iter(|| {
            let importance = ImportanceMap::gradient(&image);
            black_box(
                onboard_image(&image, &importance, &kappas, ScoreKind::Paper, 8, 0, 0)
                    .expect("onboard"),
            )
        })
    });
    g.bench_function("server_decode_uav", |b| {
        b.iter(|| {
            let (recon, p) =
                receive_with(&packet, &ReconParams::default(), &DecodeLimits::default())
                    .expect("decode");
            black_box((recon, received_image(&p)))
        })
    });
    g.bench_function("lift_4_images", |b| {
        b.iter(|| black_box(model.lift_received(&received[8..], h, w).expect("lift")))
    });
    g.bench_function("predict_12_lifted", |b| {
        b.iter(|| {
            black_box(
                model
                    .predict_lifted(&cfg, &lifted, h, w, &device)
                    .expect("predict"),
            )
        })
    });
    g.bench_function("metrics", |b| {
        b.iter(|| {
            black_box(
                logits_accumulators(&cfg, out.segmentation.clone(), out.flow.clone(), &ex)
                    .expect("metrics"),
            )
        })
    });
    g.finish();
}

criterion_group!(benches, stages);
criterion_main!(benches);
