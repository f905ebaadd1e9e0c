//! Best-of-N timings of the Top-K path, the statistic the NumPy peer reports (best of its
//! repeats): on a shared machine the best of many runs is the one least disturbed by other work.
//!
//! `cargo run --release -p bhu-sparse --example bench_path -- WIDTH HEIGHT REPEATS` prints one JSON
//! line: the best and the median of the whole path (transmit + receive, buffers reused as in the
//! criterion bench) and of each stage, in ms. `reference/bench_sparse.sh` runs it pinned to one core
//! next to the peer.

#[path = "bench_image.rs"]
#[allow(dead_code)]
mod bench_image;

use bhu_sparse::importance::ImportanceMap;
use bhu_sparse::packet;
use bhu_sparse::pipeline::{received_image, Receiver, SparsifyParams, Transmitter};
use bhu_sparse::recon::{ReconParams, Reconstructor};
use bhu_sparse::score::{scores, ScoreKind};
use bhu_sparse::select::select_top_k;
use std::hint::black_box;
use std::time::Instant;

// The bhu binary's allocator, as in the criterion bench.
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// (best, median) of `repeats` runs of `f`, in ms.
fn time(repeats: usize, mut f: impl FnMut()) -> (f64, f64) {
    f(); // warm-up
    let mut t: Vec<f64> = (0..repeats)
        .map(|_| {
            let start = Instant::now();
            f();
            start.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    t.sort_by(f64::total_cmp);
    (t[0], t[t.len() / 2])
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 4 {
        eprintln!("usage: bench_path WIDTH HEIGHT REPEATS");
        std::process::exit(2);
    }
    let (w, h, repeats): (usize, usize, usize) = (
        args[1].parse().expect("width"),
        args[2].parse().expect("height"),
        args[3].parse().expect("repeats"),
    );
    let img = bench_image::image(w, h);
    let importance = ImportanceMap::gradient(&img);
    let params = SparsifyParams {
        kappa: 0.25,
        ..Default::default()
    };
    let recon = ReconParams::default();
    let (mut tx, mut rx) = (Transmitter::new(params), Receiver::new(recon));
    let whole = time(repeats, || {
        let packet = tx.transmit(black_box(&img), &importance).unwrap();
        black_box(rx.receive(&packet).unwrap().0.data[0]);
    });
    let s = scores(&importance, ScoreKind::Paper);
    let idx = select_top_k(&s, 0.25).unwrap();
    let bytes = packet::encode(0, 0, &img, &idx, 0.25, 8).unwrap();
    let pk = packet::decode(&bytes).unwrap();
    let (sparse, mask) = received_image(&pk);
    let mut rec = Reconstructor::new(recon);
    let mut out = sparse.clone();
    let stages = [
        (
            "score",
            time(repeats, || {
                black_box(scores(black_box(&importance), ScoreKind::Paper));
            }),
        ),
        (
            "select",
            time(repeats, || {
                black_box(select_top_k(black_box(&s), 0.25).unwrap());
            }),
        ),
        (
            "encode",
            time(repeats, || {
                black_box(packet::encode(0, 0, black_box(&img), &idx, 0.25, 8).unwrap());
            }),
        ),
        (
            "decode",
            time(repeats, || {
                black_box(packet::decode(black_box(&bytes)).unwrap());
            }),
        ),
        (
            "reconstruct",
            time(repeats, || {
                rec.run_into(black_box(&sparse), &mask, &mut out).unwrap();
                black_box(&out);
            }),
        ),
    ];
    let fmt =
        |(best, median): (f64, f64)| format!("{{\"best\": {best:.3}, \"median\": {median:.3}}}");
    let stages: Vec<String> = stages
        .iter()
        .map(|(name, t)| format!("\"{name}\": {}", fmt(*t)))
        .collect();
    println!(
        "{{\"size\": [{w}, {h}], \"repeats\": {repeats}, \"whole_path_ms\": {}, \"frames_per_s_best\": {:.1}, \"stages_ms\": {{{}}}, \"packet_bytes\": {}}}",
        fmt(whole),
        1e3 / whole.0,
        stages.join(", "),
        bytes.len()
    );
}
