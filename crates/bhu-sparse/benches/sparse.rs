//! Whole Top-K path (score → select → encode → decode → reconstruct) and its stages, single thread.
//!
//! `cargo bench -p bhu-sparse --bench sparse`; the NumPy peer is `reference/sparse_bench.py`
//! (both read the same image written by `cargo run --release -p bhu-sparse --example bench_image`).

use bhu_sparse::image::Image;
use bhu_sparse::importance::ImportanceMap;
use bhu_sparse::packet;
use bhu_sparse::pipeline::{received_image, Receiver, SparsifyParams, Transmitter};
use bhu_sparse::recon::{ReconParams, Reconstructor};
use bhu_sparse::score::{scores, ScoreKind};
use bhu_sparse::select::select_top_k;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use std::hint::black_box;
use std::time::Duration;

// The bhu binary's allocator: it keeps freed frame buffers instead of returning them to the OS,
// so a per-frame allocation costs no page faults.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[path = "../examples/bench_image.rs"]
#[allow(dead_code)]
mod bench_image;

fn bench(c: &mut Criterion) {
    for (w, h) in [(480usize, 224usize), (1600, 900)] {
        let img: Image = bench_image::image(w, h);
        let importance = ImportanceMap::gradient(&img);
        let params = SparsifyParams {
            kappa: 0.25,
            ..Default::default()
        };
        let recon = ReconParams::default();
        let mut g = c.benchmark_group(format!("sparse_{w}x{h}"));
        g.sample_size(if w > 1000 { 10 } else { 30 })
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(3))
            .throughput(Throughput::Elements(1));
        let mut receiver = Receiver::new(recon);
        let mut transmitter = Transmitter::new(params);
        g.bench_function("whole_path_kappa0.25", |b| {
            b.iter(|| {
                let packet = transmitter.transmit(black_box(&img), &importance).unwrap();
                black_box(receiver.receive(&packet).unwrap().0.data[0])
            })
        });
        let s = scores(&importance, ScoreKind::Paper);
        let idx = select_top_k(&s, 0.25).unwrap();
        let bytes = packet::encode(0, 0, &img, &idx, 0.25, 8).unwrap();
        let pk = packet::decode(&bytes).unwrap();
        let (sparse, mask) = received_image(&pk);
        g.bench_function("score", |b| {
            b.iter(|| scores(black_box(&importance), ScoreKind::Paper))
        });
        g.bench_function("select", |b| {
            b.iter(|| select_top_k(black_box(&s), 0.25).unwrap())
        });
        g.bench_function("encode", |b| {
            b.iter(|| packet::encode(0, 0, black_box(&img), &idx, 0.25, 8).unwrap())
        });
        g.bench_function("decode", |b| {
            b.iter(|| packet::decode(black_box(&bytes)).unwrap())
        });
        let mut rec = Reconstructor::new(recon);
        g.bench_function("reconstruct", |b| {
            b.iter(|| rec.run(black_box(&sparse), &mask).unwrap())
        });
        g.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
