//! Profiling aid: reconstruct the benchmark image 200 times (`perf record` target).
#[path = "bench_image.rs"]
#[allow(dead_code)]
mod bench_image;
use bhu_sparse::importance::ImportanceMap;
use bhu_sparse::pipeline::{received_image, transmit, SparsifyParams};
use bhu_sparse::recon::{ReconParams, Reconstructor};

fn main() {
    let img = bench_image::image(480, 224);
    let imp = ImportanceMap::gradient(&img);
    let tx = transmit(&img, &imp, &SparsifyParams::default()).unwrap();
    let (sparse, mask) = received_image(&bhu_sparse::packet::decode(&tx.packet).unwrap());
    let mut rec = Reconstructor::new(ReconParams::default());
    let mut out = sparse.clone();
    let t = std::time::Instant::now();
    for _ in 0..200 {
        rec.run_into(&sparse, &mask, &mut out).unwrap();
        std::hint::black_box(&out);
    }
    println!(
        "{:.3} ms per reconstruction",
        t.elapsed().as_secs_f64() * 1e3 / 200.0
    );
}
