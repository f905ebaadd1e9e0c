//! Writes the seeded random channel of the `joint_search` bench for the numpy peer and prints the
//! Rust optimum, so `python3 reference/link_bench.py --channel FILE --noise-var 0.1` can be checked
//! against it (same best codewords, same sum rate).
//!
//! `cargo run --release -p bhu-link --example export_search_channel -- FILE.npy`
//!
//! FILE is complex128 `[uav, subcarrier, rx, tx]` = `[4, 72, 8, 4]`, entries CN(0, 1) from
//! `ChaCha20Rng::seed_from_u64(1)` (the generator of `benches/link.rs`; keep the two in step).

use std::time::Instant;

use bhu_link::codebook::Codebook;
use bhu_link::mimo::UplinkChannel;
use bhu_link::search::{exhaustive_search, Objective, SearchProblem};
use bhu_link::C64;
use bhu_npy::{write_file, NpyArray, NpyData};
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};

const SEED: u64 = 1;
const NOISE_VAR: f64 = 0.1;

fn main() {
    let Some(path) = std::env::args_os().nth(1) else {
        eprintln!("usage: export_search_channel FILE.npy");
        std::process::exit(2);
    };
    let (u, k, rx, tx) = (4, 72, 8, 4);
    let mut rng = ChaCha20Rng::seed_from_u64(SEED);
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let data: Vec<C64> = (0..u * k * rx * tx)
        .map(|_| {
            let re: f64 = StandardNormal.sample(&mut rng);
            let im: f64 = StandardNormal.sample(&mut rng);
            C64::new(re * s, im * s)
        })
        .collect();
    let array = NpyArray::new(vec![u, k, rx, tx], NpyData::C128(data.clone())).unwrap();
    write_file(&path, &array).unwrap_or_else(|e| panic!("writing {path:?}: {e}"));

    let channel = UplinkChannel::new([u, k, 1, rx, tx], data).unwrap();
    let codebook = Codebook::for_ports(tx).unwrap();
    for uavs in [vec![0, 1, 2, 3], vec![0, 1, 2]] {
        let p = SearchProblem {
            channel: &channel,
            codebook: &codebook,
            powers: vec![1.0; uavs.len()],
            uavs: uavs.clone(),
            noise_var: NOISE_VAR,
        };
        let t0 = Instant::now();
        let r = exhaustive_search(&p, &Objective::SumRate, u64::MAX).unwrap();
        let out = serde_json::json!({
            "mode": "rust-search",
            "uavs": uavs,
            "best": r.codewords,
            "objective": r.objective,
            "rates": r.rates,
            "combinations": r.combinations,
            "elapsed_s": t0.elapsed().as_secs_f64(),
            "noise_var": NOISE_VAR,
        });
        println!("{out}");
    }
}
