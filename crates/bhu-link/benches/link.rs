//! Criterion benchmarks of the link layer's hot paths (`cargo bench -p bhu-link`).
//!
//! - `mmse_sinr`: closed-form MMSE SINR of one 8×4 H_eff, and a batch of 1000;
//! - `channel_frame`: one TR 38.901 UMa-AV frame of the default [`LinkConfig`] (4 UAVs × 72
//!   subcarriers × 14 symbols, 8×4), its two steps apart: the draw of the 4 UAVs' rays
//!   ([`ChannelSimulator::link_rays`], one thread) and the synthesis [`path::frequency_response`]
//!   for one UAV's rays;
//! - `joint_search`: exact joint search, 32 codewords (4-port Type-I) × 72 subcarriers × 1 symbol,
//!   rx 8, sum rate, for 4 and 3 UAVs.
//!
//! Every input is seeded. The random search channel is the one `examples/export_search_channel.rs`
//! writes for the numpy peer (`reference/link_bench.py`); both print the optimum so the inputs can be
//! checked to match. Sample sizes and times are small so the whole run takes a few minutes on 2 cores.

use std::hint::black_box;
use std::time::Duration;

use bhu_link::channel::{ChannelSimulator, LinkConfig};
use bhu_link::codebook::Codebook;
use bhu_link::linalg::CMatrix;
use bhu_link::mimo::{mmse_sinr, UplinkChannel};
use bhu_link::path::{frequency_response, subcarrier_offsets_hz, symbol_times_s};
use bhu_link::search::{exhaustive_search, Objective, SearchProblem};
use bhu_link::C64;
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};

/// Seed of every random input.
const SEED: u64 = 1;
/// Noise variance of the random search channel (entries are CN(0, 1)).
const SEARCH_NOISE_VAR: f64 = 0.1;
/// Noise variance of the SINR evaluations (the numpy peer's `--sinr-evals` default).
const SINR_NOISE_VAR: f64 = 1.0;

/// `n` i.i.d. CN(0, 1) values from a ChaCha20 stream.
fn complex_gaussian(rng: &mut ChaCha20Rng, n: usize) -> Vec<C64> {
    let s = std::f64::consts::FRAC_1_SQRT_2;
    (0..n)
        .map(|_| {
            let re: f64 = StandardNormal.sample(rng);
            let im: f64 = StandardNormal.sample(rng);
            C64::new(re * s, im * s)
        })
        .collect()
}

/// The random search channel `[4, 72, 1, 8, 4]` (same as `examples/export_search_channel.rs`).
fn search_channel() -> UplinkChannel {
    let (u, k, rx, tx) = (4, 72, 8, 4);
    let mut rng = ChaCha20Rng::seed_from_u64(SEED);
    UplinkChannel::new(
        [u, k, 1, rx, tx],
        complex_gaussian(&mut rng, u * k * rx * tx),
    )
    .expect("valid random channel")
}

fn bench_mmse_sinr(c: &mut Criterion) {
    let mut rng = ChaCha20Rng::seed_from_u64(SEED);
    let (rx, n) = (8, 4);
    let one = CMatrix::from_rows(rx, n, complex_gaussian(&mut rng, rx * n));
    let batch: Vec<CMatrix> = (0..1000)
        .map(|_| CMatrix::from_rows(rx, n, complex_gaussian(&mut rng, rx * n)))
        .collect();

    let mut g = c.benchmark_group("mmse_sinr");
    g.sample_size(50)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(2));
    g.throughput(Throughput::Elements(1));
    g.bench_function("8x4", |b| {
        b.iter(|| mmse_sinr(black_box(&one), black_box(SINR_NOISE_VAR)).unwrap())
    });
    g.throughput(Throughput::Elements(batch.len() as u64));
    g.bench_function("8x4_batch1000", |b| {
        b.iter(|| {
            let mut acc = 0.0;
            for h in black_box(&batch) {
                acc += mmse_sinr(h, SINR_NOISE_VAR).unwrap()[0];
            }
            acc
        })
    });
    g.finish();
}

fn bench_channel_frame(c: &mut Criterion) {
    let config = LinkConfig::default();
    let sim = ChannelSimulator::new(config.clone(), SEED).expect("default config is valid");

    // UAV 0's rays in drop 0, exactly as the simulator draws them.
    let (rays, _) = sim.link_rays(0, 0).expect("default geometry is valid");
    let ends = sim.link_ends(0);
    let offsets = subcarrier_offsets_hz(config.subcarriers, config.subcarrier_spacing_hz);
    let times = symbol_times_s(config.symbols, config.subcarrier_spacing_hz);
    // A hovering drift of 0.3 m/s along a fixed direction within the frame.
    let displacement: Vec<[f64; 3]> = times
        .iter()
        .map(|t| [0.2 + 0.3 * t, -0.1 + 0.1 * t, 0.05])
        .collect();

    let mut g = c.benchmark_group("channel_frame");
    g.sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    g.throughput(Throughput::Elements(1));
    g.bench_function("frame_4uav_72x14_8x4", |b| {
        b.iter(|| sim.frame(black_box(0)).unwrap())
    });
    g.bench_function("draw_4uav", |b| {
        b.iter(|| {
            for u in 0..config.uav_positions_m.len() {
                black_box(sim.link_rays(black_box(0), u).unwrap());
            }
        })
    });
    g.bench_function(
        format!("frequency_response_{}rays_72x14_8x4", rays.len()),
        |b| b.iter(|| frequency_response(black_box(&rays), &ends, &offsets, &times, &displacement)),
    );
    g.finish();
}

fn bench_joint_search(c: &mut Criterion) {
    let channel = search_channel();
    let codebook = Codebook::for_ports(4).expect("4-port codebook");
    let problem = |uavs: Vec<usize>| SearchProblem {
        channel: &channel,
        codebook: &codebook,
        powers: vec![1.0; uavs.len()],
        uavs,
        noise_var: SEARCH_NOISE_VAR,
    };
    let four = problem(vec![0, 1, 2, 3]);
    let three = problem(vec![0, 1, 2]);
    for p in [&four, &three] {
        let r = exhaustive_search(p, &Objective::SumRate, u64::MAX).unwrap();
        eprintln!(
            "joint_search {} UAVs: best {:?}, sum rate {:.12} bit/s/Hz, {} combinations",
            p.uavs.len(),
            r.codewords,
            r.objective,
            r.combinations
        );
    }

    let mut g = c.benchmark_group("joint_search");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(5));
    for (name, p) in [
        ("4uav_32cw_72x1_rx8_sum_rate", &four),
        ("3uav_32cw_72x1_rx8_sum_rate", &three),
    ] {
        // One element = one evaluated codeword combination.
        g.throughput(Throughput::Elements(32u64.pow(p.uavs.len() as u32)));
        g.bench_function(name, |b| {
            b.iter(|| exhaustive_search(black_box(p), &Objective::SumRate, u64::MAX).unwrap())
        });
    }
    g.finish();
}

criterion_group!(
    benches,
    bench_mmse_sinr,
    bench_channel_frame,
    bench_joint_search
);
criterion_main!(benches);
