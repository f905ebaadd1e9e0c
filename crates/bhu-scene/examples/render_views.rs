//! Renders the first sample of a scene and writes the four views as PNG, with timings.
//!
//! `cargo run --release -p bhu-scene --example render_views -- OUT_DIR [WIDTH HEIGHT SEED]`

use bhu_scene::generate::{SceneConfig, SceneGenerator};
use std::time::Instant;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(
        args.get(1)
            .map(String::as_str)
            .unwrap_or("target/render_views"),
    );
    let width: u32 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(1600);
    let height: u32 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(900);
    let seed: u64 = args.get(4).and_then(|s| s.parse().ok()).unwrap_or(1);
    std::fs::create_dir_all(&out).expect("create output dir");
    let mut cfg = SceneConfig::default();
    cfg.rig.width = width;
    cfg.rig.height = height;
    let t = Instant::now();
    let mut g = SceneGenerator::new(cfg, seed, 0);
    println!("scene setup {:.2} s", t.elapsed().as_secs_f64());
    let t = Instant::now();
    let s = g.next_sample();
    println!(
        "sample (4 views + visibility) {:.3} s, {} boxes",
        t.elapsed().as_secs_f64(),
        s.record.boxes.len()
    );
    let t = Instant::now();
    let jpeg = bhu_scene::dataset::encode_jpeg(&s.views[0].rgb, width, height, 90).expect("jpeg");
    println!(
        "JPEG q90 encode of one view {:.3} s ({} bytes)",
        t.elapsed().as_secs_f64(),
        jpeg.len()
    );
    for (u, v) in s.views.iter().enumerate() {
        let img = image::RgbImage::from_raw(v.width as u32, v.height as u32, v.rgb.clone())
            .expect("buffer size");
        img.save(out.join(format!("uav{}.png", u + 1)))
            .expect("write png");
    }
    let vis: Vec<String> = s
        .record
        .boxes
        .iter()
        .map(|b| format!("{:.2}", b.visibility))
        .collect();
    println!("visibility: {}", vis.join(" "));
}
