//! A procedural top-down traffic test card (roads, lane markings, grass, buildings with shadows,
//! vehicles), so the demo has realistic-looking UAV images until the scene renderer exists. Seeded;
//! vehicles advance with the frame index.

use bhu_sparse::image::Image;
use rand::{Rng, SeedableRng};

fn fill(img: &mut Image, x0: i64, y0: i64, x1: i64, y1: i64, rgb: [f32; 3]) {
    let (w, h) = (img.width as i64, img.height as i64);
    let n = img.pixels();
    for y in y0.max(0)..y1.min(h) {
        for x in x0.max(0)..x1.min(w) {
            let p = (y * w + x) as usize;
            for (c, v) in rgb.iter().enumerate() {
                img.data[c * n + p] = *v;
            }
        }
    }
}

/// The test card of UAV `uav` at `frame` (`[3][height][width]`, values in [0, 1]).
pub fn traffic_card(width: usize, height: usize, seed: u64, uav: usize, frame: usize) -> Image {
    let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(
        seed ^ (uav as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15),
    );
    let mut img = Image::zeros(3, height, width);
    let (w, h) = (width as i64, height as i64);
    let light: f32 = rng.gen_range(0.85..1.1);
    fill(
        &mut img,
        0,
        0,
        w,
        h,
        [0.30 * light, 0.42 * light, 0.22 * light],
    ); // grass
       // Two horizontal roads and one vertical road.
    let roads_y = [h / 4, (3 * h) / 4];
    let road_x = w / 2 + rng.gen_range(-w / 8..w / 8);
    let half = (h / 10).max(4);
    for &ry in &roads_y {
        fill(
            &mut img,
            0,
            ry - half - 3,
            w,
            ry + half + 3,
            [0.62, 0.61, 0.58],
        ); // sidewalk
        fill(&mut img, 0, ry - half, w, ry + half, [0.24, 0.24, 0.25]); // asphalt
    }
    fill(
        &mut img,
        road_x - half - 3,
        0,
        road_x + half + 3,
        h,
        [0.62, 0.61, 0.58],
    );
    fill(
        &mut img,
        road_x - half,
        0,
        road_x + half,
        h,
        [0.24, 0.24, 0.25],
    );
    for &ry in &roads_y {
        for x in (0..w).step_by(24) {
            fill(&mut img, x, ry - 1, x + 12, ry + 1, [0.92, 0.92, 0.88]); // dashed centre line
        }
    }
    // Buildings with shadows in the blocks.
    for _ in 0..6 {
        let (bw, bh) = (rng.gen_range(20..60), rng.gen_range(14..34));
        let (bx, by) = (rng.gen_range(0..w.max(1)), rng.gen_range(0..h.max(1)));
        let on_road = roads_y
            .iter()
            .any(|&ry| by + bh > ry - half - 6 && by < ry + half + 6)
            || (bx + bw > road_x - half - 6 && bx < road_x + half + 6);
        if on_road {
            continue;
        }
        fill(
            &mut img,
            bx + 5,
            by + 5,
            bx + bw + 5,
            by + bh + 5,
            [0.12, 0.14, 0.10],
        );
        let roof: f32 = rng.gen_range(0.4..0.8);
        fill(
            &mut img,
            bx,
            by,
            bx + bw,
            by + bh,
            [roof, roof * 0.85, roof * 0.75],
        );
    }
    // Vehicles in lanes, moving with the frame.
    let palette = [
        [0.8, 0.1, 0.1],
        [0.1, 0.2, 0.7],
        [0.9, 0.9, 0.9],
        [0.05, 0.05, 0.05],
        [0.85, 0.75, 0.1],
        [0.4, 0.4, 0.45],
    ];
    for (k, &ry) in roads_y.iter().enumerate() {
        for lane in [-1i64, 1] {
            for _ in 0..rng.gen_range(3..7) {
                let len = rng.gen_range(9..20);
                let speed = rng.gen_range(4..12) * lane;
                let x = (rng.gen_range(0..w) + speed * frame as i64 + (k as i64) * 7)
                    .rem_euclid(w + 40)
                    - 20;
                let y = ry + lane * half / 2 - 3;
                let col = palette[rng.gen_range(0..palette.len())];
                fill(&mut img, x, y, x + len, y + 7, col);
                fill(
                    &mut img,
                    x + len / 3,
                    y + 1,
                    x + len / 3 + 3,
                    y + 6,
                    [0.15, 0.2, 0.25],
                ); // windshield
            }
        }
    }
    for _ in 0..rng.gen_range(2..5) {
        let y = rng.gen_range(0..h);
        let x = road_x - 3 + rng.gen_range(-1..=1) * half / 2;
        fill(
            &mut img,
            x,
            y,
            x + 7,
            y + rng.gen_range(9..18),
            palette[rng.gen_range(0..palette.len())],
        );
    }
    // Sensor noise.
    for v in img.data.iter_mut() {
        *v = (*v + rng.gen_range(-0.02..0.02f32)).clamp(0.0, 1.0);
    }
    img
}
