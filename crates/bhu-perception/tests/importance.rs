//! Tests of φ_RGB: the vehicle-mask target (hand-made boxes under a nadir camera, clipping, and
//! the fixture dataset against a per-pixel ray–box test), the network's parameter count (closed
//! form), shapes, the BCE loss and its gradients (closed forms), seeded training, and the
//! selection metrics.

use bhu_perception::importance::data::{frames, load_frame, IMAGE_HEIGHT, IMAGE_WIDTH};
use bhu_perception::importance::metrics::{image_from_chw, selection_stats};
use bhu_perception::importance::target::{box_corners, vehicle_mask, vehicle_mask_with};
use bhu_perception::importance::{bce_with_logits, ImportanceNetConfig};
use bhu_scene::geometry::{mat_vec, quat_to_mat, transpose, yaw_quat, Intrinsics, Pose};
use bhu_scene::nuscenes::{AnnotationView, Dataset, Split};
use bhu_sparse::importance::ImportanceMap;
use bhu_sparse::recon::ReconParams;
use bhu_sparse::score::ScoreKind;
use burn::tensor::{Device, Distribution, Tensor, TensorData};

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

fn annotation(center: [f64; 3], size: [f64; 3], yaw: f64, category: &str) -> AnnotationView {
    AnnotationView {
        token: "a".into(),
        instance_token: "i".into(),
        category_name: category.into(),
        translation: center,
        size,
        rotation: yaw_quat(yaw),
        visibility_level: 4,
        attribute_names: vec![],
    }
}

/// A camera at (0, 0, 50) looking straight down: camera x = world x, y = −world y, z = −world z.
fn nadir_camera() -> Pose {
    Pose {
        translation: [0.0, 0.0, 50.0],
        rotation: [0.0, 1.0, 0.0, 0.0],
    }
}

const K: Intrinsics = Intrinsics {
    fx: 100.0,
    fy: 100.0,
    cx: 19.5,
    cy: 14.5,
};

fn pixels(mask: &[u8], w: usize) -> Vec<(usize, usize)> {
    (0..mask.len())
        .filter(|&i| mask[i] != 0)
        .map(|i| (i / w, i % w))
        .collect()
}

fn rect(
    rows: std::ops::RangeInclusive<usize>,
    cols: std::ops::RangeInclusive<usize>,
) -> Vec<(usize, usize)> {
    rows.flat_map(|r| cols.clone().map(move |c| (r, c)))
        .collect()
}

#[test]
fn box_below_a_nadir_camera_is_its_top_face_rectangle() {
    // Top face at z = 1, depth 49: u = 19.5 ± 100·2/49 = [15.42, 23.58] → columns 16 … 23,
    // v = 14.5 ± 100·1/49 = [12.46, 16.54] → rows 13 … 16.
    let car = annotation([0.0, 0.0, 0.0], [2.0, 4.0, 2.0], 0.0, "vehicle.car");
    let m = vehicle_mask_with([&car], &nadir_camera(), &K, 40, 30);
    assert_eq!(pixels(&m, 40), rect(13..=16, 16..=23));
    // Turned by 90°: the rectangle turns too.
    let turned = annotation(
        [0.0, 0.0, 0.0],
        [2.0, 4.0, 2.0],
        std::f64::consts::FRAC_PI_2,
        "vehicle.car",
    );
    let m = vehicle_mask_with([&turned], &nadir_camera(), &K, 40, 30);
    assert_eq!(pixels(&m, 40), rect(11..=18, 18..=21));
    // 10 m to world +x and +y: u + 100·10/49 = +20.4, v − 20.4; clipped at the image border.
    let moved = annotation([10.0, 10.0, 0.0], [2.0, 4.0, 2.0], 0.0, "vehicle.car");
    let m = vehicle_mask_with([&moved], &nadir_camera(), &K, 40, 30);
    // u ∈ [35.83, 43.99] → 36 … 39 (image width 40); v ∈ [-7.95, -3.87] → none.
    assert!(pixels(&m, 40).is_empty());
    let moved = annotation([10.0, -2.0, 0.0], [2.0, 4.0, 2.0], 0.0, "vehicle.car");
    let m = vehicle_mask_with([&moved], &nadir_camera(), &K, 40, 30);
    // v = 14.5 + 100·2/49 ± 2.04 = [16.54, 20.62] → 17 … 20.
    assert_eq!(pixels(&m, 40), rect(17..=20, 36..=39));
}

#[test]
fn boxes_behind_or_through_the_camera_are_clipped() {
    // Entirely above (behind) the camera: nothing.
    let above = annotation([0.0, 0.0, 60.0], [2.0, 4.0, 2.0], 0.0, "vehicle.car");
    assert!(vehicle_mask_with([&above], &nadir_camera(), &K, 40, 30)
        .iter()
        .all(|&v| v == 0));
    // A tower from the ground to 100 m around the camera: the clipped box covers the view.
    let tower = annotation([0.0, 0.0, 50.0], [4.0, 4.0, 100.0], 0.0, "vehicle.truck");
    assert!(vehicle_mask_with([&tower], &nadir_camera(), &K, 40, 30)
        .iter()
        .all(|&v| v == 1));
    // Half in front: a box from z = 40 to 60, off to the side (x 3 … 5). In front only the part
    // z ≤ 49.9 (depth ≥ 0.1); its silhouette reaches far right, so columns 19.5 + 100·3/10 = 49.5
    // onwards lie outside a 40-wide image, but the part at depth 10 covers u ≥ 49.5 only: empty.
    let side = annotation([4.0, 0.0, 50.0], [1.0, 2.0, 20.0], 0.0, "vehicle.car");
    let m = vehicle_mask_with([&side], &nadir_camera(), &K, 40, 30);
    assert!(m.iter().all(|&v| v == 0));
    // Same box nearer the axis (x 0.5 … 2.5): u ≥ 19.5 + 100·0.5/10 = 24.5 at the far bottom,
    // and larger nearer the camera: columns 25 … 39, with v within ±100·0.5/d.
    let side = annotation([1.5, 0.0, 50.0], [1.0, 2.0, 20.0], 0.0, "vehicle.car");
    let m = vehicle_mask_with([&side], &nadir_camera(), &K, 40, 30);
    let p = pixels(&m, 40);
    assert!(!p.is_empty());
    assert!(p.iter().all(|&(_, c)| c >= 25), "{p:?}");
    assert!(p.iter().any(|&(_, c)| c == 39));
}

/// Whether the ray from the camera centre through pixel (u, v) hits the box (slab test in box
/// coordinates) at a depth ≥ 0.1 m.
fn ray_hits(a: &AnnotationView, s2w: &Pose, k: &Intrinsics, u: f64, v: f64) -> bool {
    let d_cam = [(u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0];
    let r = quat_to_mat(a.rotation);
    let rt = transpose(&r);
    let o = s2w.translation;
    let d = mat_vec(&s2w.matrix(), d_cam);
    let rel = [
        o[0] - a.translation[0],
        o[1] - a.translation[1],
        o[2] - a.translation[2],
    ];
    let (ol, dl) = (mat_vec(&rt, rel), mat_vec(&rt, d));
    let half = [a.size[1] / 2.0, a.size[0] / 2.0, a.size[2] / 2.0];
    let (mut t0, mut t1) = (0.1f64, f64::INFINITY); // t = depth, since d_cam.z = 1
    for i in 0..3 {
        if dl[i].abs() < 1e-15 {
            if ol[i].abs() > half[i] {
                return false;
            }
            continue;
        }
        let (a1, a2) = ((-half[i] - ol[i]) / dl[i], (half[i] - ol[i]) / dl[i]);
        t0 = t0.max(a1.min(a2));
        t1 = t1.min(a1.max(a2));
    }
    t0 <= t1
}

#[test]
fn fixture_masks_match_a_per_pixel_ray_test() {
    let dir = tempfile::tempdir().unwrap();
    bhu_scene::nuscenes::fixture::write_tiny_dataset(dir.path()).unwrap();
    let ds = Dataset::open(dir.path()).unwrap();
    let (h, w) = (IMAGE_HEIGHT, IMAGE_WIDTH);
    let mut total = 0;
    for f in frames(&ds, Split::All).iter().step_by(7) {
        let sample = &ds.samples()[f.sample];
        let cam = &sample.cameras[f.camera];
        let p = bhu_scene::nuscenes::Preprocess::for_original(cam.width, cam.height);
        let k = p.intrinsics(&cam.intrinsics, cam.width, cam.height);
        let mask = vehicle_mask(sample, cam, &p);
        assert_eq!(mask.len(), h * w);
        let s2w = cam.sensor_to_world();
        let mut mismatches = 0;
        for r in 0..h {
            for c in 0..w {
                let hit = sample
                    .annotations
                    .iter()
                    .filter(|a| a.category_name.starts_with("vehicle"))
                    .any(|a| ray_hits(a, &s2w, &k, c as f64, r as f64));
                mismatches += usize::from(hit != (mask[r * w + c] != 0));
            }
        }
        let on = mask.iter().filter(|&&v| v != 0).count();
        total += on;
        // Pixel centres exactly on a silhouette edge may go either way.
        assert!(
            mismatches <= 2,
            "{mismatches} mismatches of {on} vehicle pixels"
        );
        // load_frame gives the same mask with the image.
        let fr = load_frame(&ds, f).unwrap();
        assert_eq!(fr.mask, mask);
        assert_eq!(fr.image_chw.len(), 3 * h * w);
    }
    assert!(total > 0, "the fixture's cameras see its vehicles");
    // The corners are centre ± half sizes along the box axes.
    let a = annotation([1.0, 2.0, 3.0], [2.0, 4.0, 6.0], 0.0, "vehicle.car");
    let c = box_corners(&a);
    assert_eq!(c[0], [-1.0, 1.0, 0.0]);
    assert_eq!(c[7], [3.0, 3.0, 6.0]);
}

#[test]
fn non_vehicle_boxes_are_ignored() {
    let dir = tempfile::tempdir().unwrap();
    bhu_scene::nuscenes::fixture::write_tiny_dataset(dir.path()).unwrap();
    let ds = Dataset::open(dir.path()).unwrap();
    let mut sample = ds.samples()[0].clone();
    let cam = sample.cameras[0].clone();
    let p = bhu_scene::nuscenes::Preprocess::for_original(cam.width, cam.height);
    assert!(vehicle_mask(&sample, &cam, &p).contains(&1));
    for a in &mut sample.annotations {
        a.category_name = "human.pedestrian.adult".into();
    }
    assert!(!vehicle_mask(&sample, &cam, &p).contains(&1));
}

#[test]
fn parameter_count_closed_form_and_shapes() {
    let cfg = ImportanceNetConfig::new()
        .with_channels(vec![4, 6])
        .with_blocks_per_stage(2);
    // 9·3·4 + 8, 9·4·4 + 8, 9·4·6 + 12, 9·6·6 + 12, head 6 + 1.
    let closed = 116 + 152 + 228 + 336 + 7;
    assert_eq!(cfg.param_count(), closed);
    let device = Device::flex();
    device.seed(1);
    let net = cfg.init(&device).unwrap();
    assert_eq!(net.param_count(), closed);
    assert_eq!(
        ImportanceNetConfig::new().param_count(),
        ImportanceNetConfig::new()
            .init(&device)
            .unwrap()
            .param_count()
    );
    assert_eq!(cfg.stride(), 4);
    // Odd sizes come back at the input size; the map is a probability.
    let x = Tensor::<4>::random([2, 3, 29, 43], Distribution::Normal(0.0, 1.0), &device);
    let logits = net.forward(x.clone());
    assert_eq!(logits.dims(), [2, 1, 29, 43]);
    let m = to_vec(net.importance(x));
    assert!(m.iter().all(|&v| v > 0.0 && v < 1.0));
    // Invalid configurations.
    for bad in [
        ImportanceNetConfig::new().with_channels(vec![]),
        ImportanceNetConfig::new().with_channels(vec![4, 0]),
        ImportanceNetConfig::new().with_blocks_per_stage(0),
        ImportanceNetConfig::new().with_prior(1.0),
        ImportanceNetConfig::new().with_pos_weight(-1.0),
    ] {
        assert!(bad.validate().is_err(), "{bad:?}");
        assert!(bad.init(&device).is_err());
    }
}

#[test]
fn bce_value_and_gradient_closed_forms() {
    let device = Device::flex().autodiff();
    let xs = [-3.0f32, -0.5, 0.0, 0.7, 2.5, 8.0];
    let ys = [0.0f32, 1.0, 1.0, 0.0, 1.0, 0.0];
    let w = 4.0;
    let x =
        Tensor::<4>::from_data(TensorData::new(xs.to_vec(), [1, 1, 2, 3]), &device).require_grad();
    let y = Tensor::<4>::from_data(TensorData::new(ys.to_vec(), [1, 1, 2, 3]), &device);
    let loss = bce_with_logits(x.clone(), y, w);
    let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
    let n = xs.len() as f64;
    let want: f64 = xs
        .iter()
        .zip(&ys)
        .map(|(&x, &y)| {
            let (x, y) = (x as f64, y as f64);
            -(w * y * sig(x).ln() + (1.0 - y) * (1.0 - sig(x)).ln())
        })
        .sum::<f64>()
        / n;
    let got = to_vec(loss.clone())[0] as f64;
    assert!((got - want).abs() < 1e-5, "{got} vs {want}");
    let grads = loss.backward();
    let g = to_vec(x.grad(&grads).unwrap());
    for i in 0..xs.len() {
        let (xv, yv) = (xs[i] as f64, ys[i] as f64);
        let want = (sig(xv) * (w * yv + 1.0 - yv) - w * yv) / n;
        assert!((g[i] as f64 - want).abs() < 1e-6, "{i}: {} vs {want}", g[i]);
    }
}

#[test]
fn head_bias_gradient_through_the_network() {
    // Bilinear upsampling is a convex combination, so the head bias shifts every logit by the
    // same amount: dL/db = mean over pixels of σ(x)(w·y + 1 − y) − w·y.
    let device = Device::flex().autodiff();
    device.seed(5);
    let cfg = ImportanceNetConfig::new()
        .with_channels(vec![4, 6])
        .with_pos_weight(3.0);
    let net = cfg.init(&device).unwrap();
    let x = Tensor::<4>::random([2, 3, 24, 40], Distribution::Normal(0.0, 1.0), &device);
    let ys: Vec<f32> = (0..2 * 24 * 40)
        .map(|i| ((i % 7) == 0) as u8 as f32)
        .collect();
    let y = Tensor::<4>::from_data(TensorData::new(ys.clone(), [2, 1, 24, 40]), &device);
    let logits = net.forward(x);
    let lv = to_vec(logits.clone());
    let loss = bce_with_logits(logits, y, cfg.pos_weight);
    let grads = loss.backward();
    let gb = to_vec(net.head.bias.as_ref().unwrap().val().grad(&grads).unwrap())[0] as f64;
    let want = lv
        .iter()
        .zip(&ys)
        .map(|(&x, &y)| {
            let (x, y) = (x as f64, y as f64);
            let s = 1.0 / (1.0 + (-x).exp());
            s * (3.0 * y + 1.0 - y) - 3.0 * y
        })
        .sum::<f64>()
        / lv.len() as f64;
    assert!((gb - want).abs() < 1e-5, "{gb} vs {want}");
    // The first convolution gets a gradient too.
    let g0 = net.blocks[0].conv.weight.val().grad(&grads).unwrap();
    assert!(to_vec(g0).iter().any(|v| *v != 0.0));
}

#[test]
fn selection_metrics_on_known_maps() {
    let (h, w) = (8, 10);
    let chw: Vec<u8> = (0..3 * h * w).map(|i| (i * 37 % 251) as u8).collect();
    let image = image_from_chw(&chw, h, w).unwrap();
    let mut vehicle = vec![0u8; h * w];
    for r in 2..4 {
        for c in 3..7 {
            vehicle[r * w + c] = 1; // 8 vehicle pixels = 10 %
        }
    }
    let recon = ReconParams::default();
    // κ = 1 keeps everything: recall 1, exact reconstruction.
    let all = selection_stats(
        &image,
        &ImportanceMap::uniform(h, w),
        &vehicle,
        1.0,
        ScoreKind::Raw,
        &recon,
    )
    .unwrap();
    assert_eq!(
        (all.selected, all.vehicle_pixels, all.selected_vehicle),
        (80, 8, 8)
    );
    assert_eq!(all.vehicle_recall(), 1.0);
    assert!(all.psnr_vehicle_db().is_infinite() && all.psnr_all_db().is_infinite());
    // The mask itself as the map, raw score, κ = 10 %: exactly the vehicles.
    let map = ImportanceMap::new(h, w, vehicle.iter().map(|&v| v as f64).collect()).unwrap();
    let s = selection_stats(&image, &map, &vehicle, 0.1, ScoreKind::Raw, &recon).unwrap();
    assert_eq!((s.selected, s.selected_vehicle), (8, 8));
    assert_eq!(s.vehicle_precision(), 1.0);
    assert!(s.psnr_vehicle_db().is_infinite());
    assert!(s.psnr_all_db().is_finite());
    // The inverted map selects none of them.
    let inv = ImportanceMap::new(h, w, vehicle.iter().map(|&v| 1.0 - v as f64).collect()).unwrap();
    let s2 = selection_stats(&image, &inv, &vehicle, 0.1, ScoreKind::Raw, &recon).unwrap();
    assert_eq!(s2.selected_vehicle, 0);
    assert!(s2.psnr_vehicle_db().is_finite());
    let mut sum = s;
    sum.add(&s2);
    assert_eq!(
        (sum.frames, sum.vehicle_pixels, sum.selected_vehicle),
        (2, 16, 8)
    );
    assert_eq!(sum.vehicle_recall(), 0.5);
    // Shape mismatch is an error.
    assert!(selection_stats(
        &image,
        &ImportanceMap::uniform(h, w + 1),
        &vehicle,
        0.1,
        ScoreKind::Raw,
        &recon
    )
    .is_err());
}
