//! Loads the network inputs of the first N 7-frame sequences of a dataset, as a training loop
//! does per step (PowerBEV's `get_input_data` for every frame), and prints the rate as JSON.
//!
//! ```text
//! cargo run --release -p bhu-scene --example load_sequences -- DIR \
//!     [--sequences N] [--cache 0|K] [--threads T] [--dump FILE_PREFIX] [--stages]
//! ```
//!
//! - `--sequences N`: the first N sequences of `Split::All`, length 7, stride 1 (default: all);
//! - `--cache K`: image cache capacity of the [`SequenceLoader`] (0: off; default
//!   `sequence::DEFAULT_CACHE_CAPACITY`);
//! - `--threads T`: decode on a rayon pool of T threads (default: the global pool, which honours
//!   `RAYON_NUM_THREADS`);
//! - `--dump PREFIX`: writes the first sequence's tensors as `.npy` for
//!   `reference/loader_bench.py --check`: `PREFIX_images.npy` (f32 `[T, N, 3, H, W]`, normalised),
//!   `PREFIX_images_u8.npy` (u8, before normalisation), `PREFIX_intrinsics.npy` (f64
//!   `[T, N, 3, 3]`), `PREFIX_extrinsics.npy` (f64 `[T, N, 4, 4]`), `PREFIX_decoded0.npy` (u8
//!   `[H0, W0, 3]`, the `image` crate's decode of frame 0 / camera 0, to separate decoder
//!   differences from resampling differences) and `PREFIX_meta.json` (tokens, channels, files);
//! - `--stages`: also times, on the calling thread, each stage of every image of the first
//!   sequence (read file, JPEG decode, resize + crop, normalise) and adds the medians (ms per
//!   image) to the JSON as `stages_ms`.
//!
//! Per sequence, the timed part is `SequenceLoader::load_sequence` (decode + resize + crop,
//! intrinsics, extrinsics) followed by `SequenceInputs::normalized_images` (f32 tensor); the
//! dataset open (JSON tables, validation) is timed separately, and `normalized_images_s` is the
//! part of `load_s` spent in `normalized_images`.

use std::path::{Path, PathBuf};
use std::time::Instant;

use bhu_npy::{NpyArray, NpyData};
use bhu_scene::nuscenes::{Dataset, SequenceInputs, SequenceLoader, Split};

const LENGTH: usize = 7;

struct Args {
    dir: PathBuf,
    sequences: Option<usize>,
    cache: Option<usize>,
    threads: Option<usize>,
    dump: Option<String>,
    stages: bool,
}

fn usage() -> ! {
    eprintln!(
        "usage: load_sequences DIR [--sequences N] [--cache 0|K] [--threads T] [--dump FILE_PREFIX] \
         [--stages]"
    );
    std::process::exit(2)
}

fn parse_args() -> Args {
    let mut it = std::env::args().skip(1);
    let mut dir = None;
    let mut a = Args {
        dir: PathBuf::new(),
        sequences: None,
        cache: None,
        threads: None,
        dump: None,
        stages: false,
    };
    let num = |v: Option<String>, name: &str| -> usize {
        v.and_then(|s| s.parse().ok()).unwrap_or_else(|| {
            eprintln!("{name} needs a non-negative integer");
            usage()
        })
    };
    while let Some(arg) = it.next() {
        match arg.as_str() {
            "--sequences" => a.sequences = Some(num(it.next(), "--sequences")),
            "--cache" => a.cache = Some(num(it.next(), "--cache")),
            "--threads" => a.threads = Some(num(it.next(), "--threads")),
            "--dump" => a.dump = Some(it.next().unwrap_or_else(|| usage())),
            "--stages" => a.stages = true,
            "-h" | "--help" => usage(),
            s if s.starts_with("--") => {
                eprintln!("unknown option {s}");
                usage()
            }
            s => {
                if dir.replace(PathBuf::from(s)).is_some() {
                    usage()
                }
            }
        }
    }
    a.dir = dir.unwrap_or_else(|| usage());
    if a.threads == Some(0) {
        eprintln!("--threads must be positive");
        usage()
    }
    a
}

fn main() {
    let args = parse_args();
    let pool = args.threads.map(|t| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .build()
            .expect("rayon pool")
    });
    let threads = pool
        .as_ref()
        .map(|p| p.current_num_threads())
        .unwrap_or_else(rayon::current_num_threads);
    let run = || run(&args, threads);
    let result = match &pool {
        Some(p) => p.install(run),
        None => run(),
    };
    if let Err(e) = result {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn run(args: &Args, threads: usize) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let t0 = Instant::now();
    let ds = Dataset::open(&args.dir)?;
    let open_s = t0.elapsed().as_secs_f64();

    let all = ds.sequences(Split::All, LENGTH, 1)?;
    let n = args.sequences.unwrap_or(all.len());
    if n > all.len() {
        eprintln!(
            "note: {n} sequences asked, the dataset has {}; loading {}",
            all.len(),
            all.len()
        );
    }
    let seqs = &all[..n.min(all.len())];
    let mut loader = SequenceLoader::new(&ds);
    if let Some(k) = args.cache {
        loader = loader.with_cache_capacity(k);
    }
    let cameras = loader.channels().len();

    let t1 = Instant::now();
    let mut checksum = 0f64;
    let mut normalise_s = 0f64;
    let mut first: Option<(SequenceInputs, Vec<f32>)> = None;
    for seq in seqs {
        let inputs = loader.load_sequence(seq)?;
        let tn = Instant::now();
        let images = inputs.normalized_images();
        normalise_s += tn.elapsed().as_secs_f64();
        // Keep the tensors observable (and not optimised away): one value per image.
        let sz = 3 * inputs.height * inputs.width;
        checksum += images
            .iter()
            .step_by(sz.max(1))
            .map(|&v| v as f64)
            .sum::<f64>()
            + inputs.intrinsics[0][0][0]
            + inputs.extrinsics[0][0][3];
        if first.is_none() && args.dump.is_some() {
            first = Some((inputs, images));
        }
    }
    let load_s = t1.elapsed().as_secs_f64();

    if let (Some(prefix), Some((inputs, images))) = (&args.dump, &first) {
        dump(prefix, &ds, inputs, images)?;
    }

    let stats = loader.cache_stats();
    let count = seqs.len();
    let stages = match (args.stages, seqs.first()) {
        (true, Some(seq)) => Some(stage_times(&ds, &loader, seq)?),
        _ => None,
    };
    let mut out = serde_json::json!({
        "impl": "bhu",
        "dataset": args.dir.display().to_string(),
        "sequences": count,
        "frames": LENGTH,
        "cameras": cameras,
        "image_hw": [loader.preprocess().final_height, loader.preprocess().final_width],
        "threads": threads,
        "cache_capacity": args.cache.unwrap_or(bhu_scene::nuscenes::sequence::DEFAULT_CACHE_CAPACITY),
        "images_decoded": stats.misses,
        "cache_hits": stats.hits,
        "open_s": open_s,
        "load_s": load_s,
        "normalized_images_s": normalise_s,
        "sequences_per_s": if load_s > 0.0 { count as f64 / load_s } else { 0.0 },
        "ms_per_sequence": if count > 0 { 1e3 * load_s / count as f64 } else { 0.0 },
        "checksum": checksum,
    });
    if let Some(st) = stages {
        out["stages_ms"] = st;
    }
    println!("{out}");
    Ok(())
}

/// Median per-image times (ms) of each stage over the images of `seq`, on this thread.
fn stage_times(
    ds: &Dataset,
    loader: &SequenceLoader,
    seq: &bhu_scene::nuscenes::Sequence,
) -> Result<serde_json::Value, Box<dyn std::error::Error + Send + Sync>> {
    let p = *loader.preprocess();
    let mut t = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
    for tok in &seq.samples {
        let s = ds.sample(tok)?;
        for ch in loader.channels() {
            let cam = s.camera(ch).ok_or("missing camera")?;
            let c0 = Instant::now();
            let bytes = std::fs::read(ds.path_of(&cam.filename))?;
            let c1 = Instant::now();
            let img = image::load_from_memory(&bytes)?.to_rgb8();
            let c2 = Instant::now();
            let chw = p.apply_chw(img.as_raw(), img.width(), img.height());
            let c3 = Instant::now();
            let f = bhu_scene::nuscenes::preprocess::normalize_imagenet(&chw);
            let c4 = Instant::now();
            std::hint::black_box(&f);
            for (v, (a, b)) in t.iter_mut().zip([(c0, c1), (c1, c2), (c2, c3), (c3, c4)]) {
                v.push((b - a).as_secs_f64() * 1e3);
            }
        }
    }
    let med = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let [mut r, mut d, mut z, mut n] = t;
    Ok(serde_json::json!({
        "images": r.len(),
        "read": med(&mut r),
        "decode": med(&mut d),
        "resize_crop": med(&mut z),
        "normalise": med(&mut n),
    }))
}

fn write(
    path: &str,
    shape: Vec<usize>,
    data: NpyData,
) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    bhu_npy::write_file(path, &NpyArray::new(shape, data)?)?;
    Ok(())
}

fn dump(
    prefix: &str,
    ds: &Dataset,
    inputs: &SequenceInputs,
    images: &[f32],
) -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    if let Some(parent) = Path::new(prefix).parent() {
        if !parent.as_os_str().is_empty() {
            std::fs::create_dir_all(parent)?;
        }
    }
    let (t, n, h, w) = (
        inputs.frames(),
        inputs.cameras(),
        inputs.height,
        inputs.width,
    );
    write(
        &format!("{prefix}_images.npy"),
        vec![t, n, 3, h, w],
        NpyData::F32(images.to_vec()),
    )?;
    write(
        &format!("{prefix}_images_u8.npy"),
        vec![t, n, 3, h, w],
        NpyData::U8(inputs.images.clone()),
    )?;
    let k: Vec<f64> = inputs
        .intrinsics
        .iter()
        .flatten()
        .flatten()
        .copied()
        .collect();
    write(
        &format!("{prefix}_intrinsics.npy"),
        vec![t, n, 3, 3],
        NpyData::F64(k),
    )?;
    let e: Vec<f64> = inputs
        .extrinsics
        .iter()
        .flatten()
        .flatten()
        .copied()
        .collect();
    write(
        &format!("{prefix}_extrinsics.npy"),
        vec![t, n, 4, 4],
        NpyData::F64(e),
    )?;

    let mut files = Vec::new();
    for tok in &inputs.sample_tokens {
        let s = ds.sample(tok)?;
        for ch in &inputs.channels {
            let cam = s.camera(ch).ok_or("missing camera")?;
            files.push(cam.filename.clone());
        }
    }
    let img0 = image::open(ds.path_of(&files[0]))?.to_rgb8();
    write(
        &format!("{prefix}_decoded0.npy"),
        vec![img0.height() as usize, img0.width() as usize, 3],
        NpyData::U8(img0.into_raw()),
    )?;
    let meta = serde_json::json!({
        "sample_tokens": inputs.sample_tokens,
        "channels": inputs.channels,
        "files": files,
    });
    std::fs::write(
        format!("{prefix}_meta.json"),
        serde_json::to_vec_pretty(&meta)?,
    )?;
    Ok(())
}
