//! Writes one UAV link's rays and their Rust-synthesised frequency response for the numpy peer
//! `python3 reference/link_bench.py --synth DIR --check DIR/H.npy --json`.
//!
//! `cargo run --release -p bhu-link --example export_rays -- DIR`
//!
//! The link is UAV 0 of `LinkConfig::default()` in drop 0 under seed 1 (BS [−200, 0, 25] m, UAV
//! [−25, −25, 50] m, 3.5 GHz, TR 38.901 UMa-AV, the same stream as `ChannelSimulator`), with 72
//! subcarriers × 14 symbols and a 0.3 m/s hovering drift — the input of the
//! `channel_frame/frequency_response_*` bench. Files in DIR (C order):
//! - `spatial.npy` complex128 `[rays, rx, tx]`: S_n = `path::ray_spatial_matrix`;
//! - `delay_s.npy` `[rays]`, `ue_dir_unit.npy` `[rays, 3]` (r̂ at the UAV);
//! - `displacement_m.npy` `[symbols, 3]`, `subcarrier_offsets_hz.npy` `[K]`, `carrier_hz.npy` `[]`;
//! - `H.npy` complex128 `[K, symbols, rx, tx]` = `path::frequency_response`.
//!
//! Prints one JSON line with the Rust synthesis time (best of 5, `std::time::Instant`).

use std::path::PathBuf;
use std::time::Instant;

use bhu_link::channel::{ChannelSimulator, LinkConfig};
use bhu_link::path::{
    frequency_response, ray_spatial_matrix, subcarrier_offsets_hz, symbol_times_s,
};
use bhu_npy::{write_file, NpyArray, NpyData};

const SEED: u64 = 1;
const REPEAT: usize = 5;

fn save(dir: &std::path::Path, name: &str, shape: Vec<usize>, data: NpyData) {
    let path = dir.join(name);
    let array = NpyArray::new(shape, data).expect("shape matches data");
    write_file(&path, &array).unwrap_or_else(|e| panic!("writing {}: {e}", path.display()));
}

fn main() {
    let dir: PathBuf = match std::env::args_os().nth(1) {
        Some(d) => d.into(),
        None => {
            eprintln!("usage: export_rays DIR");
            std::process::exit(2);
        }
    };
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("creating {}: {e}", dir.display()));

    let config = LinkConfig::default();
    let sim = ChannelSimulator::new(config.clone(), SEED).expect("default config is valid");
    // UAV 0's rays in drop 0, exactly as the simulator draws them.
    let (rays, large_scale) = sim.link_rays(0, 0).expect("default geometry is valid");
    let rays = &rays;
    let ends = sim.link_ends(0);
    let offsets = subcarrier_offsets_hz(config.subcarriers, config.subcarrier_spacing_hz);
    let times = symbol_times_s(config.symbols, config.subcarrier_spacing_hz);
    let displacement: Vec<[f64; 3]> = times
        .iter()
        .map(|t| [0.2 + 0.3 * t, -0.1 + 0.1 * t, 0.05])
        .collect();
    let (rx, tx) = (config.bs_array.ports(), config.uav_array.ports());
    let (k, s, n) = (offsets.len(), times.len(), rays.len());

    let spatial: Vec<_> = rays
        .iter()
        .flat_map(|r| ray_spatial_matrix(r, &ends))
        .collect();
    save(&dir, "spatial.npy", vec![n, rx, tx], NpyData::C128(spatial));
    let delays = rays.iter().map(|r| r.delay_s).collect();
    save(&dir, "delay_s.npy", vec![n], NpyData::F64(delays));
    let dirs = rays.iter().flat_map(|r| r.ue_dir.unit_vector()).collect();
    save(&dir, "ue_dir_unit.npy", vec![n, 3], NpyData::F64(dirs));
    let disp = displacement.iter().flatten().copied().collect();
    save(&dir, "displacement_m.npy", vec![s, 3], NpyData::F64(disp));
    save(
        &dir,
        "subcarrier_offsets_hz.npy",
        vec![k],
        NpyData::F64(offsets.clone()),
    );
    save(
        &dir,
        "carrier_hz.npy",
        vec![],
        NpyData::F64(vec![config.carrier_hz]),
    );

    let mut elapsed = Vec::with_capacity(REPEAT);
    let mut h = Vec::new();
    for _ in 0..REPEAT {
        let t0 = Instant::now();
        h = frequency_response(rays, &ends, &offsets, &times, &displacement);
        elapsed.push(t0.elapsed().as_secs_f64());
        std::hint::black_box(&h);
    }
    save(&dir, "H.npy", vec![k, s, rx, tx], NpyData::C128(h));

    let mut delays: Vec<f64> = rays.iter().map(|r| r.delay_s).collect();
    delays.sort_by(f64::total_cmp);
    delays.dedup();
    let best = elapsed.iter().copied().fold(f64::INFINITY, f64::min);
    let out = serde_json::json!({
        "mode": "rust-synth",
        "elapsed_s": best,
        "all_elapsed_s": elapsed,
        "shape": [k, s, rx, tx],
        "rays": n,
        "delay_taps": delays.len(),
        "los": large_scale.los,
        "dir": dir.display().to_string(),
    });
    println!("{out}");
}
