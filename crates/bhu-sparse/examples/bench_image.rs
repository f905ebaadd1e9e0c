//! The benchmark image: a seeded, smooth-plus-noise RGB image (bars, blobs and texture), the same
//! for the Rust benches and the NumPy peer.
//!
//! `cargo run --release -p bhu-sparse --example bench_image -- WIDTH HEIGHT OUT.npy` writes it as
//! float32 `[3, H, W]`.

use bhu_sparse::image::Image;

/// Deterministic test image `[3][h][w]` with values in [0, 1].
pub fn image(w: usize, h: usize) -> Image {
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f32 / (1u64 << 53) as f32
    };
    let n = w * h;
    let mut data = vec![0.0f32; 3 * n];
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = (x as f32 / w as f32, y as f32 / h as f32);
            let bars = if (x / 37 + y / 23) % 3 == 0 {
                0.35
            } else {
                0.0
            };
            let blob = (-((fx - 0.6).powi(2) + (fy - 0.4).powi(2)) * 30.0).exp() * 0.5;
            for c in 0..3 {
                let base = 0.2 + 0.1 * c as f32 + bars + blob * (1.0 - 0.3 * c as f32);
                let v =
                    base + 0.08 * (fx * 40.0 + c as f32).sin() * (fy * 25.0).cos() + 0.03 * next();
                data[c * n + y * w + x] = (v.clamp(0.0, 1.0) * 255.0).round() / 255.0;
            }
        }
    }
    Image::new(3, h, w, data).expect("valid image")
}

#[allow(dead_code)]
fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.len() != 4 {
        eprintln!("usage: bench_image WIDTH HEIGHT OUT.npy");
        std::process::exit(2);
    }
    let (w, h): (usize, usize) = (
        args[1].parse().expect("width"),
        args[2].parse().expect("height"),
    );
    let img = image(w, h);
    let arr =
        bhu_npy::NpyArray::new(vec![3, h, w], bhu_npy::NpyData::F32(img.data)).expect("shape");
    bhu_npy::write_file(&args[3], &arr).expect("write");
}
