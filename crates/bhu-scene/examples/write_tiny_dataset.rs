//! Writes the tiny nuScenes-format fixture (2 scenes × 8 samples × 4 UAV cameras, 160×90 JPEGs,
//! known poses and boxes; see `bhu_scene::nuscenes::fixture`) to OUT_DIR, then reopens it with
//! the Rust reader and prints its summary.
//!
//! ```bash
//! cargo run --release -p bhu-scene --example write_tiny_dataset -- /tmp/bhu-tiny
//! python3 reference/check_nuscenes.py /tmp/bhu-tiny     # the official nuscenes-devkit's view
//! ```

use bhu_scene::nuscenes::{fixture, Dataset};

fn main() {
    let Some(out) = std::env::args_os().nth(1) else {
        eprintln!("usage: write_tiny_dataset OUT_DIR");
        std::process::exit(2);
    };
    let out = std::path::PathBuf::from(out);
    if let Err(e) = fixture::write_tiny_dataset(&out) {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
    match Dataset::open(&out) {
        Ok(ds) => {
            let summary = serde_json::to_string_pretty(&ds.summary()).expect("summary serialises");
            println!("{summary}");
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
