//! Benchmarks: the panoptic update on a batch the size of an evaluation shard (64 sequences × 6
//! frames × 200×200, ~30 moving vehicles per frame, predictions with jitter, drops, false
//! positives and identity switches), the pooled IoU on the same data, and the post-processing
//! of one 6-frame 200×200 sample.
//!
//! `cargo bench -p bhu-eval --bench metrics`; the NumPy peer is
//! `python3 reference/eval_reference.py --bench`.

use bhu_eval::postprocess::{predict_instances, PostprocessConfig};
use bhu_eval::{IouAccumulator, PanopticAccumulator};
use criterion::{black_box, criterion_group, criterion_main, Criterion, Throughput};

const S: usize = 64;
const F: usize = 6;
const H: usize = 200;
const W: usize = 200;
const N_INST: usize = 30;

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn range(&mut self, lo: i64, hi: i64) -> i64 {
        lo + (self.next() % (hi - lo) as u64) as i64
    }
}

fn fill(frame: &mut [i32], r: i64, c: i64, bh: i64, bw: i64, id: i32) {
    for rr in r.max(0)..(r + bh).min(H as i64) {
        for cc in c.max(0)..(c + bw).min(W as i64) {
            frame[rr as usize * W + cc as usize] = id;
        }
    }
}

/// (pred, gt) of shape [S, F, H, W].
fn data() -> (Vec<i32>, Vec<i32>) {
    let mut rng = Rng(0x9E37_79B9_7F4A_7C15);
    let n = H * W;
    let mut gt = vec![0i32; S * F * n];
    let mut pred = vec![0i32; S * F * n];
    for s in 0..S {
        let boxes: Vec<[i64; 6]> = (0..N_INST)
            .map(|_| {
                [
                    rng.range(4, 13),
                    rng.range(4, 13),
                    rng.range(-2, H as i64),
                    rng.range(-2, W as i64),
                    rng.range(-2, 3),
                    rng.range(-2, 3),
                ]
            })
            .collect();
        let mut label: Vec<i32> = (0..N_INST).map(|_| rng.range(1, 200) as i32).collect();
        for t in 0..F {
            let off = (s * F + t) * n;
            for (k, &[bh, bw, r, c, vr, vc]) in boxes.iter().enumerate() {
                let (r, c) = (r + vr * t as i64, c + vc * t as i64);
                fill(&mut gt[off..off + n], r, c, bh, bw, k as i32 + 1);
                if rng.range(0, 10) == 0 {
                    label[k] = rng.range(1, 200) as i32; // identity switch
                }
                if rng.range(0, 10) != 0 {
                    let (dr, dc) = (rng.range(-1, 2), rng.range(-1, 2));
                    fill(&mut pred[off..off + n], r + dr, c + dc, bh, bw, label[k]);
                }
            }
            for _ in 0..3 {
                let (r, c) = (rng.range(0, H as i64), rng.range(0, W as i64));
                fill(
                    &mut pred[off..off + n],
                    r,
                    c,
                    2,
                    3,
                    rng.range(1, 200) as i32,
                );
            }
        }
    }
    (pred, gt)
}

fn panoptic(c: &mut Criterion) {
    let (pred, gt) = data();
    let mut group = c.benchmark_group("metrics");
    group.throughput(Throughput::Elements((S * F * H * W) as u64));
    group.sample_size(20);
    group.bench_function("panoptic_64x6x200x200", |b| {
        b.iter(|| {
            let mut acc = PanopticAccumulator::new();
            acc.update_batch(black_box(&pred), black_box(&gt), [S, F, H, W])
                .unwrap();
            acc.scores()
        })
    });
    group.bench_function("iou_64x6x200x200", |b| {
        b.iter(|| {
            let mut acc = IouAccumulator::new();
            acc.update_ids(black_box(&pred), black_box(&gt)).unwrap();
            acc.iou()
        })
    });
    group.finish();

    // Post-processing of one sample: Gaussian bumps at t−1, boxes with backward flow later.
    let n = H * W;
    let mut prob = vec![0.0f32; F * n];
    let mut fg = vec![false; F * n];
    let mut flow = vec![0.0f32; F * 2 * n];
    let mut rng = Rng(7);
    for _ in 0..N_INST {
        let (cr, cc) = (rng.range(5, H as i64 - 5), rng.range(5, W as i64 - 5));
        for r in (cr - 4)..=(cr + 4) {
            for col in (cc - 4)..=(cc + 4) {
                let d2 = ((r - cr).pow(2) + (col - cc).pow(2)) as f32;
                let i = r as usize * W + col as usize;
                prob[i] = prob[i].max(0.9 * (-d2 / 4.0).exp());
            }
        }
        for t in 1..F {
            for r in (cr - 2)..=(cr + 2) {
                for col in (cc - 3)..=(cc + 3) {
                    let i = r as usize * W + col as usize;
                    fg[t * n + i] = true;
                    flow[t * 2 * n + i] = (cc - col) as f32 * (t == 1) as i32 as f32;
                    flow[t * 2 * n + n + i] = (cr - r) as f32 * (t == 1) as i32 as f32;
                }
            }
        }
    }
    let cfg = PostprocessConfig::default();
    c.bench_function("postprocess_6x200x200_30_vehicles", |b| {
        b.iter(|| predict_instances(black_box(&prob), &fg, &flow, [F, H, W], &cfg).unwrap())
    });
}

criterion_group!(benches, panoptic);
criterion_main!(benches);
