//! nuScenes dataset benches: opening a dataset, and loading 7-frame sequences of 1600×900 JPEGs
//! (decode + PowerBEV preprocessing to 480×224 + intrinsics / extrinsics) with and without the
//! LRU image cache.
//!
//! ```bash
//! cargo bench -p bhu-scene --bench dataset
//! ```
//!
//! Setup (not timed): the tiny fixture (2 scenes × 8 samples × 4 cameras, 160×90) and a
//! 1 scene × 10 samples × 4 cameras dataset of noise-like 1600×900 quality-90 JPEGs, both in
//! temporary folders. Sequence throughput is reported as elements/s = sequences/s; one iteration
//! loads the scene's 4 sequences in order with a fresh loader (with the cache: 40 decodes; without:
//! 4 × 28 = 112).

use std::hint::black_box;

use bhu_scene::nuscenes::fixture::{self, FixtureOptions, ImageStyle};
use bhu_scene::nuscenes::{Dataset, Preprocess, SequenceLoader, Split, DEFAULT_VERSION};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};

fn benches(c: &mut Criterion) {
    let tiny = tempfile::tempdir().expect("tempdir");
    fixture::write_tiny_dataset(tiny.path()).expect("tiny dataset");

    let big = tempfile::tempdir().expect("tempdir");
    let o = FixtureOptions {
        scenes: 1,
        samples: 10,
        cameras: 4,
        width: 1600,
        height: 900,
        style: ImageStyle::Noise,
    };
    fixture::write_dataset(
        big.path(),
        DEFAULT_VERSION,
        &fixture::tiny_scenes(&o),
        o.style,
    )
    .expect("1600×900 dataset");
    let ds = Dataset::open(big.path()).expect("open");
    let seqs = ds.sequences(Split::All, 7, 1).expect("sequences");
    assert_eq!(seqs.len(), 4);

    let mut g = c.benchmark_group("dataset");
    g.sample_size(10);
    g.bench_function("open_tiny_2x8x4", |b| {
        b.iter(|| black_box(Dataset::open(tiny.path()).expect("open")))
    });

    // Single-image parts, for the breakdown.
    let first = ds.path_of(&ds.samples()[0].cameras[0].filename);
    let jpeg = std::fs::read(&first).expect("read");
    g.throughput(Throughput::Elements(1));
    g.bench_function("decode_jpeg_1600x900", |b| {
        b.iter(|| black_box(image::load_from_memory(&jpeg).expect("decode").to_rgb8()))
    });
    let rgb = image::load_from_memory(&jpeg).expect("decode").to_rgb8();
    let p = Preprocess::air_co_pred();
    g.bench_function("preprocess_1600x900_to_480x224", |b| {
        b.iter(|| black_box(p.apply_chw(rgb.as_raw(), 1600, 900)))
    });

    g.throughput(Throughput::Elements(seqs.len() as u64));
    for (name, capacity) in [
        ("sequences_1600x900_cached", 64),
        ("sequences_1600x900_uncached", 0),
    ] {
        g.bench_function(name, |b| {
            b.iter(|| {
                let mut loader = SequenceLoader::new(&ds).with_cache_capacity(capacity);
                for s in &seqs {
                    black_box(loader.load_sequence(s).expect("load"));
                }
            })
        });
    }
    g.finish();
}

criterion_group!(dataset, benches);
criterion_main!(dataset);
