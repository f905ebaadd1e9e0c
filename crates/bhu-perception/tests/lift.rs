//! Tests of the lift geometry and the splat: the plan of a nadir camera equals the analytic
//! ray–plane intersection; lifted points re-project onto their pixel centres; the splat equals
//! a literal outer-product loop with sum pooling, conserves mass, has the finite-difference
//! gradients, and fuses UAVs by summation.

use bhu_perception::lift::geometry::{bev_cell, feature_pixel_uv, invert3, lift_point};
use bhu_perception::lift::{
    lift_plan, splat, LiftBins, LiftConfig, LiftError, LiftPlan, SplatIndex,
};
use bhu_scene::targets::BevGrid;
use burn::tensor::{Device, Distribution, Tensor, TensorData};

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

/// K of an image with focal `f` and the principal point at the image centre.
fn intrinsics(f: f64, width: usize, height: usize) -> [[f64; 3]; 3] {
    [
        [f, 0.0, (width as f64 - 1.0) / 2.0],
        [0.0, f, (height as f64 - 1.0) / 2.0],
        [0.0, 0.0, 1.0],
    ]
}

/// Camera → BEV of a camera at `pos` with yaw ψ (about BEV z) and a downward pitch θ (0 =
/// looking horizontally along the yawed x axis, π/2 = nadir). Camera axes: x right, y down,
/// z forward.
fn extrinsics(pos: [f64; 3], yaw: f64, pitch: f64) -> [[f64; 4]; 4] {
    let (cy, sy, cp, sp) = (yaw.cos(), yaw.sin(), pitch.cos(), pitch.sin());
    let fwd = [cp * cy, cp * sy, -sp];
    let right = [sy, -cy, 0.0];
    // down = fwd × right (so that right × down = fwd).
    let down = [
        fwd[1] * right[2] - fwd[2] * right[1],
        fwd[2] * right[0] - fwd[0] * right[2],
        fwd[0] * right[1] - fwd[1] * right[0],
    ];
    let mut e = [[0.0; 4]; 4];
    for i in 0..3 {
        e[i][0] = right[i];
        e[i][1] = down[i];
        e[i][2] = fwd[i];
        e[i][3] = pos[i];
    }
    e[3][3] = 1.0;
    e
}

/// Projects a BEV point with K and the inverse extrinsic: (u, v, depth).
fn project(k: &[[f64; 3]; 3], e: &[[f64; 4]; 4], p: [f64; 3]) -> (f64, f64, f64) {
    let d = [p[0] - e[0][3], p[1] - e[1][3], p[2] - e[2][3]];
    let cam: [f64; 3] = std::array::from_fn(|j| (0..3).map(|i| e[i][j] * d[i]).sum());
    let u = (k[0][0] * cam[0] + k[0][1] * cam[1] + k[0][2] * cam[2]) / cam[2];
    let v = (k[1][1] * cam[1] + k[1][2] * cam[2]) / cam[2];
    (u, v, cam[2])
}

const SMALL_GRID: BevGrid = BevGrid {
    x_min: -6.0,
    y_min: -5.0,
    resolution_m: 1.0,
    rows: 12,
    cols: 10,
};

fn small_bins() -> LiftBins {
    LiftBins::Ground {
        height_min_m: 0.0,
        height_max_m: 3.0,
        bins: 7,
    }
}

/// Three 24×32 cameras (feature maps 6×8 at stride 4) looking obliquely at the small grid.
fn small_plans() -> Vec<LiftPlan> {
    let k = intrinsics(20.0, 32, 24);
    [
        ([-9.0, 0.0, 8.0], 0.0, 0.7),
        ([0.0, -8.0, 6.0], 1.4, 0.6),
        ([7.0, 6.0, 10.0], -2.3, 0.9),
    ]
    .iter()
    .map(|&(pos, yaw, pitch)| {
        let e = extrinsics(pos, yaw, pitch);
        lift_plan(&k, &e, 6, 8, 4, &small_bins(), &SMALL_GRID, (-10.0, 10.0)).unwrap()
    })
    .collect()
}

/// BEV by the literal outer product softmax(logits) ⊗ features, sum-pooled entry by entry.
fn naive_splat(
    features: &[f32],
    logits: &[f32],
    dims: [usize; 4],
    bins: usize,
    images: &[(usize, usize, &LiftPlan)],
    slots: usize,
    grid: &BevGrid,
) -> Vec<f64> {
    let [_, c, h, w] = dims;
    let hw = h * w;
    let cells = grid.rows * grid.cols;
    let mut bev = vec![0f64; slots * c * cells];
    for &(n, slot, plan) in images {
        for e in &plan.entries {
            let pix = e.pixel as usize;
            let l: Vec<f64> = (0..bins)
                .map(|d| logits[(n * bins + d) * hw + pix] as f64)
                .collect();
            let max = l.iter().cloned().fold(f64::MIN, f64::max);
            let z: f64 = l.iter().map(|v| (v - max).exp()).sum();
            let p = (l[e.bin as usize] - max).exp() / z;
            for ch in 0..c {
                bev[(slot * c + ch) * cells + e.cell as usize] +=
                    p * features[(n * c + ch) * hw + pix] as f64;
            }
        }
    }
    bev
}

#[test]
fn nadir_plan_equals_the_analytic_ray_plane_intersection() {
    // Camera 20 m above (1.3, −0.7), nadir, image "up" = BEV +x: a pixel (u, v) at height h
    // lies at x = 1.3 − (v − c_v)/f·(20 − h), y = −0.7 − (u − c_u)/f·(20 − h).
    let (f, width, height) = (30.0, 48, 40);
    let k = intrinsics(f, width, height);
    let e = extrinsics([1.3, -0.7, 20.0], 0.0, std::f64::consts::FRAC_PI_2);
    let bins = LiftBins::Ground {
        height_min_m: 0.0,
        height_max_m: 4.0,
        bins: 8,
    };
    let (fh, fw, s) = (10, 12, 4);
    let plan = lift_plan(&k, &e, fh, fw, s, &bins, &SMALL_GRID, (-10.0, 10.0)).unwrap();
    let mut expected = Vec::new();
    for r in 0..fh {
        for c in 0..fw {
            let u = (s * c) as f64 + 1.5;
            let v = (s * r) as f64 + 1.5;
            for d in 0..8 {
                let hgt = 0.25 + 0.5 * d as f64;
                let x = 1.3 - (v - k[1][2]) / f * (20.0 - hgt);
                let y = -0.7 - (u - k[0][2]) / f * (20.0 - hgt);
                let (row, col) = ((x + 6.0).floor(), (y + 5.0).floor());
                if (0.0..12.0).contains(&row) && (0.0..10.0).contains(&col) {
                    expected.push((r * fw + c, d, row as usize * 10 + col as usize));
                }
            }
        }
    }
    let got: Vec<(usize, usize, usize)> = plan
        .entries
        .iter()
        .map(|e| (e.pixel as usize, e.bin as usize, e.cell as usize))
        .collect();
    assert!(expected.len() > 100 && expected.len() < fh * fw * 8);
    assert_eq!(got, expected);
}

#[test]
fn lifted_ground_points_reproject_to_their_pixel_and_land_in_their_cell() {
    // A 224×480 camera at 40 m, yawed and pitched 50° down, over the long-range grid.
    let grid = BevGrid::LONG;
    let k = intrinsics(240.0, 480, 224);
    let e = extrinsics([-12.0, 7.0, 40.0], 0.4, 50f64.to_radians());
    let bins = LiftBins::default();
    let k_inv = invert3(&k).unwrap();
    let (fh, fw, s) = (56, 120, 4);
    let plan = lift_plan(&k, &e, fh, fw, s, &bins, &grid, (-10.0, 10.0)).unwrap();
    assert!(!plan.entries.is_empty());
    let mut checked = 0;
    for entry in plan.entries.iter().step_by(97) {
        let (r, c) = (entry.pixel as usize / fw, entry.pixel as usize % fw);
        let d = entry.bin as usize;
        let p = lift_point(&k_inv, &e, r, c, s, &bins, d).unwrap();
        let h_d = 0.025 + 0.05 * d as f64;
        assert!((p[2] - h_d).abs() < 1e-12);
        let (u, v, depth) = project(&k, &e, p);
        let (u0, v0) = feature_pixel_uv(r, c, s);
        assert!(depth > 0.0);
        assert!(
            (u - u0).abs() < 1e-6 && (v - v0).abs() < 1e-6,
            "({u}, {v}) vs ({u0}, {v0})"
        );
        let row = ((p[0] + 50.0) / 0.5).floor() as usize;
        let col = ((p[1] + 50.0) / 0.5).floor() as usize;
        assert_eq!(entry.cell as usize, row * 200 + col);
        checked += 1;
    }
    assert!(checked > 50);
    // A ground point on the ray of a feature-pixel centre (intersected here) lands in its cell.
    let (r, c) = (40, 70);
    let (u0, v0) = feature_pixel_uv(r, c, s);
    let ray: [f64; 3] = std::array::from_fn(|i| k_inv[i][0] * u0 + k_inv[i][1] * v0 + k_inv[i][2]);
    let dir: [f64; 3] = std::array::from_fn(|i| (0..3).map(|j| e[i][j] * ray[j]).sum());
    let t = (0.025 - 40.0) / dir[2];
    let world = [-12.0 + t * dir[0], 7.0 + t * dir[1], 0.025];
    let (u, v, _) = project(&k, &e, world);
    assert!((u - u0).abs() < 1e-6 && (v - v0).abs() < 1e-6);
    let cell = bev_cell(&grid, world[0], world[1]).unwrap();
    let entry = plan
        .entries
        .iter()
        .find(|en| en.pixel as usize == r * fw + c && en.bin == 0)
        .expect("the pixel's ground bin is in the grid");
    assert_eq!(entry.cell as usize, cell);
    // Behind the camera: a camera looking up never reaches the ground bins.
    let up = extrinsics([0.0, 0.0, 40.0], 0.0, -0.5);
    let none = lift_plan(&k, &up, fh, fw, s, &bins, &grid, (-10.0, 10.0)).unwrap();
    assert!(none.entries.is_empty());
}

#[test]
fn depth_bins_follow_the_optical_axis() {
    let k = intrinsics(20.0, 32, 24);
    let e = extrinsics([0.0, 0.0, 3.0], 0.0, 0.0); // looking along +x
    let bins = LiftBins::Depth {
        depth_min_m: 1.0,
        depth_max_m: 5.0,
        bins: 4,
    };
    let plan = lift_plan(&k, &e, 6, 8, 4, &bins, &SMALL_GRID, (-10.0, 10.0)).unwrap();
    // Depth z_d = 1.5, 2.5, 3.5, 4.5 along +x: row ⌊z_d + 6⌋ = 7, 8, 9, 10.
    for en in &plan.entries {
        assert_eq!(en.cell as usize / 10, 7 + en.bin as usize);
    }
    assert_eq!(plan.entries.len(), 6 * 8 * 4);
    // z bounds cut: only points with z ≤ 3 (the lower image rows).
    let cut = lift_plan(&k, &e, 6, 8, 4, &bins, &SMALL_GRID, (-10.0, 3.0)).unwrap();
    assert!(!cut.entries.is_empty() && cut.entries.len() < plan.entries.len());
    let k_inv = invert3(&k).unwrap();
    for en in &cut.entries {
        let (r, c) = (en.pixel as usize / 8, en.pixel as usize % 8);
        let p = lift_point(&k_inv, &e, r, c, 4, &bins, en.bin as usize).unwrap();
        assert!(p[2] <= 3.0);
    }
}

fn random_inputs(n: usize, c: usize, d: usize, device: &Device) -> (Tensor<4>, Tensor<4>) {
    device.seed(7);
    let f = Tensor::<4>::random([n, c, 6, 8], Distribution::Normal(0.0, 1.0), device);
    let l = Tensor::<4>::random([n, d, 6, 8], Distribution::Normal(0.0, 2.0), device);
    (f, l)
}

#[test]
fn splat_equals_the_literal_outer_product_with_sum_pooling() {
    let device = Device::flex();
    let plans = small_plans();
    let images = [(0, 0, &plans[0]), (1, 1, &plans[1]), (2, 0, &plans[2])];
    let index = SplatIndex::build(&images, 3, (6, 8), 7, 2, &SMALL_GRID, &device).unwrap();
    let total: usize = plans.iter().map(|p| p.entries.len()).sum();
    assert_eq!(index.entries, total);
    assert!(
        index.pairs < index.entries,
        "bins sharing a cell are grouped"
    );
    let (f, l) = random_inputs(3, 5, 7, &device);
    let bev = splat(f.clone(), l.clone(), &index).unwrap();
    assert_eq!(bev.dims(), [2, 5, 12, 10]);
    let naive = naive_splat(
        &to_vec(f),
        &to_vec(l),
        [3, 5, 6, 8],
        7,
        &images,
        2,
        &SMALL_GRID,
    );
    let got = to_vec(bev);
    assert!(naive.iter().any(|v| v.abs() > 0.1));
    for (a, b) in got.iter().zip(&naive) {
        assert!((*a as f64 - b).abs() < 1e-5 * (1.0 + b.abs()), "{a} vs {b}");
    }
}

#[test]
fn splat_conserves_mass() {
    let device = Device::flex();
    let plans = small_plans();
    let images = [(0, 0, &plans[0]), (1, 0, &plans[1]), (2, 0, &plans[2])];
    let index = SplatIndex::build(&images, 3, (6, 8), 7, 1, &SMALL_GRID, &device).unwrap();
    let (f, l) = random_inputs(3, 4, 7, &device);
    let (fv, lv) = (to_vec(f.clone()), to_vec(l.clone()));
    let bev_sum: f64 = to_vec(splat(f.clone(), l.clone(), &index).unwrap())
        .iter()
        .map(|&v| v as f64)
        .sum();
    // Σ BEV = Σ over the in-grid entries of p·Σ_c f.
    let expected: f64 = naive_splat(&fv, &lv, [3, 4, 6, 8], 7, &images, 1, &SMALL_GRID)
        .iter()
        .sum();
    assert!((bev_sum - expected).abs() < 1e-4 * (1.0 + expected.abs()));
    // Every bin in the grid (depth bins in front of a camera in a huge grid): Σ BEV = Σ f.
    let huge = BevGrid {
        x_min: -100.0,
        y_min: -100.0,
        resolution_m: 2.0,
        rows: 100,
        cols: 100,
    };
    let bins = LiftBins::Depth {
        depth_min_m: 1.0,
        depth_max_m: 30.0,
        bins: 7,
    };
    let k = intrinsics(20.0, 32, 24);
    let plans: Vec<LiftPlan> = (0..3)
        .map(|i| {
            let e = extrinsics([i as f64, 2.0, 10.0], 0.3 * i as f64, 0.4);
            lift_plan(&k, &e, 6, 8, 4, &bins, &huge, (-50.0, 50.0)).unwrap()
        })
        .collect();
    assert!(plans.iter().all(|p| p.entries.len() == 6 * 8 * 7));
    let images = [(0, 0, &plans[0]), (1, 1, &plans[1]), (2, 1, &plans[2])];
    let index = SplatIndex::build(&images, 3, (6, 8), 7, 2, &huge, &device).unwrap();
    let bev_sum: f64 = to_vec(splat(f, l, &index).unwrap())
        .iter()
        .map(|&v| v as f64)
        .sum();
    let f_sum: f64 = fv.iter().map(|&v| v as f64).sum();
    assert!(
        (bev_sum - f_sum).abs() < 1e-4 * (1.0 + f_sum.abs()),
        "{bev_sum} vs {f_sum}"
    );
}

#[test]
fn splat_gradients_match_finite_differences() {
    let device = Device::flex().autodiff();
    let plans = small_plans();
    let images = [(0, 0, &plans[0]), (1, 0, &plans[1]), (2, 1, &plans[2])];
    let index = SplatIndex::build(&images, 3, (6, 8), 7, 2, &SMALL_GRID, &device).unwrap();
    let (f0, l0) = random_inputs(3, 3, 7, &Device::flex());
    let (fv, lv) = (to_vec(f0), to_vec(l0));
    device.seed(3);
    let weight = Tensor::<4>::random([2, 3, 12, 10], Distribution::Normal(0.0, 1.0), &device);
    let wv: Vec<f64> = to_vec(weight.clone()).iter().map(|&v| v as f64).collect();
    let f =
        Tensor::<4>::from_data(TensorData::new(fv.clone(), [3, 3, 6, 8]), &device).require_grad();
    let l =
        Tensor::<4>::from_data(TensorData::new(lv.clone(), [3, 7, 6, 8]), &device).require_grad();
    let loss = (splat(f.clone(), l.clone(), &index).unwrap() * weight).sum();
    let grads = loss.backward();
    let gf = to_vec(f.grad(&grads).unwrap());
    let gl = to_vec(l.grad(&grads).unwrap());
    // f64 loss of the literal loop, for central differences.
    let loss_of = |fv: &[f32], lv: &[f32]| -> f64 {
        naive_splat(fv, lv, [3, 3, 6, 8], 7, &images, 2, &SMALL_GRID)
            .iter()
            .zip(&wv)
            .map(|(a, b)| a * b)
            .sum()
    };
    let eps = 1e-2f32;
    let mut nonzero = 0;
    for i in (0..fv.len()).step_by(5) {
        let (mut a, mut b) = (fv.clone(), fv.clone());
        a[i] += eps;
        b[i] -= eps;
        let fd = (loss_of(&a, &lv) - loss_of(&b, &lv)) / (2.0 * eps as f64);
        assert!(
            (gf[i] as f64 - fd).abs() < 1e-3 * (1.0 + fd.abs()),
            "df[{i}]: {} vs {fd}",
            gf[i]
        );
        nonzero += (fd.abs() > 1e-3) as usize;
    }
    for i in (0..lv.len()).step_by(7) {
        let (mut a, mut b) = (lv.clone(), lv.clone());
        a[i] += eps;
        b[i] -= eps;
        let fd = (loss_of(&fv, &a) - loss_of(&fv, &b)) / (2.0 * eps as f64);
        assert!(
            (gl[i] as f64 - fd).abs() < 1e-2 * (1.0 + fd.abs()),
            "dl[{i}]: {} vs {fd}",
            gl[i]
        );
        nonzero += (fd.abs() > 1e-3) as usize;
    }
    assert!(nonzero > 30);
}

#[test]
fn fusion_sums_uavs_and_ignores_unselected_ones() {
    let device = Device::flex();
    let plans = small_plans();
    let (f, l) = random_inputs(3, 4, 7, &device);
    let run = |images: &[(usize, usize, &LiftPlan)]| {
        let index = SplatIndex::build(images, 3, (6, 8), 7, 1, &SMALL_GRID, &device).unwrap();
        to_vec(splat(f.clone(), l.clone(), &index).unwrap())
    };
    let fused = run(&[(0, 0, &plans[0]), (1, 0, &plans[1])]);
    let a = run(&[(0, 0, &plans[0])]);
    let b = run(&[(1, 0, &plans[1])]);
    for i in 0..fused.len() {
        assert!((fused[i] - (a[i] + b[i])).abs() < 1e-5);
    }
    assert!(a.iter().zip(&fused).any(|(x, y)| (x - y).abs() > 1e-3));
    // Image 2 is not selected: changing its features and logits changes nothing.
    let index = SplatIndex::build(
        &[(0, 0, &plans[0]), (1, 0, &plans[1])],
        3,
        (6, 8),
        7,
        1,
        &SMALL_GRID,
        &device,
    )
    .unwrap();
    let mask = Tensor::<4>::from_data(
        TensorData::new(
            (0..3 * 4 * 48)
                .map(|i| (i >= 2 * 4 * 48) as u8 as f32)
                .collect::<Vec<_>>(),
            [3, 4, 6, 8],
        ),
        &device,
    );
    let f2 = f.clone() + mask.clone() * 100.0;
    let l2 = l.clone() - mask.narrow(1, 0, 4).repeat_dim(1, 2).narrow(1, 0, 7) * 50.0;
    let changed = to_vec(splat(f2, l2, &index).unwrap());
    assert_eq!(changed, fused);
    // No image at all: an all-zero BEV.
    let empty = SplatIndex::build(&[], 3, (6, 8), 7, 2, &SMALL_GRID, &device).unwrap();
    let z = splat(f, l, &empty).unwrap();
    assert_eq!(z.dims(), [2, 4, 12, 10]);
    assert!(to_vec(z).iter().all(|&v| v == 0.0));
}

#[test]
fn invalid_inputs_are_errors() {
    let device = Device::flex();
    let plans = small_plans();
    let e = extrinsics([0.0, 0.0, 5.0], 0.0, 0.5);
    let singular = [[1.0, 2.0, 0.0], [2.0, 4.0, 0.0], [0.0, 0.0, 1.0]];
    let bins = small_bins();
    assert!(matches!(
        lift_plan(&singular, &e, 6, 8, 4, &bins, &SMALL_GRID, (-1.0, 1.0)),
        Err(LiftError::Invalid(_))
    ));
    let k = intrinsics(20.0, 32, 24);
    let bad_bins = LiftBins::Ground {
        height_min_m: 2.0,
        height_max_m: 1.0,
        bins: 3,
    };
    assert!(lift_plan(&k, &e, 6, 8, 4, &bad_bins, &SMALL_GRID, (-1.0, 1.0)).is_err());
    assert!(lift_plan(&k, &e, 6, 8, 4, &bins, &SMALL_GRID, (1.0, -1.0)).is_err());
    assert!(lift_plan(&k, &e, 0, 8, 4, &bins, &SMALL_GRID, (-1.0, 1.0)).is_err());
    let depth0 = LiftBins::Depth {
        depth_min_m: 0.0,
        depth_max_m: 1.0,
        bins: 3,
    };
    assert!(depth0.validate().is_err());
    // Index: wrong feature size, duplicate image, image or slot out of range.
    let build = |imgs: &[(usize, usize, &LiftPlan)], hw: (usize, usize)| {
        SplatIndex::build(imgs, 2, hw, 7, 1, &SMALL_GRID, &device)
    };
    assert!(build(&[(0, 0, &plans[0])], (6, 9)).is_err());
    assert!(build(&[(0, 0, &plans[0]), (0, 0, &plans[1])], (6, 8)).is_err());
    assert!(build(&[(2, 0, &plans[0])], (6, 8)).is_err());
    assert!(build(&[(0, 1, &plans[0])], (6, 8)).is_err());
    let index = build(&[(0, 0, &plans[0])], (6, 8)).unwrap();
    let (f, l) = random_inputs(2, 3, 6, &device);
    assert!(matches!(splat(f, l, &index), Err(LiftError::Shape(_))));
    // Config.
    assert!(LiftConfig::new(0).validate().is_err());
    assert!(LiftConfig::new(8)
        .with_z_min_m(1.0)
        .with_z_max_m(0.0)
        .validate()
        .is_err());
    assert!(LiftConfig::new(8)
        .with_bev_channels(0)
        .init(&device)
        .is_err());
}

#[test]
fn lift_head_splits_bins_and_features() {
    let device = Device::flex();
    let cfg = LiftConfig::new(16)
        .with_bins(small_bins())
        .with_bev_channels(5);
    let head = cfg.init(&device).unwrap();
    let x = Tensor::<4>::random([2, 16, 6, 8], Distribution::Normal(0.0, 1.0), &device);
    let (logits, features) = head.forward(x.clone());
    assert_eq!(logits.dims(), [2, 7, 6, 8]);
    assert_eq!(features.dims(), [2, 5, 6, 8]);
    let all = to_vec(head.conv.forward(x));
    let (lv, fv) = (to_vec(logits), to_vec(features));
    // Channel 7 of the convolution is feature channel 0.
    assert_eq!(all[7 * 48..8 * 48], fv[..48]);
    assert_eq!(all[..48], lv[..48]);
    // Defaults and serde round trip of the bins.
    let d = LiftConfig::new(256);
    assert_eq!(d.bins, LiftBins::default());
    assert_eq!(d.bins.bins(), 100);
    assert_eq!((d.bev_channels, d.z_min_m, d.z_max_m), (64, -10.0, 10.0));
    let json = serde_json::to_string(&cfg).unwrap();
    let back: LiftConfig = serde_json::from_str(&json).unwrap();
    assert_eq!(back, cfg);
    assert!(json.contains(r#""kind":"ground""#), "{json}");
    // The plan helper uses the configured bins and z bounds.
    let k = intrinsics(20.0, 32, 24);
    let e = extrinsics([-9.0, 0.0, 8.0], 0.0, 0.7);
    assert_eq!(
        cfg.plan(&k, &e, (6, 8), 4, &SMALL_GRID).unwrap(),
        small_plans()[0]
    );
}

/// The four default cameras of a generated scene (bhu-scene's rig: 50 m altitude, 40 m from the
/// centre at azimuths 45° + 90°·u facing it, pitched 50° down, 90° HFOV, 1600×900 resized ×0.3
/// and cropped 46 rows from the top to 224×480), BEV frame at the scene centre.
type Camera = ([[f64; 3]; 3], [[f64; 4]; 4]);

fn scene_cameras() -> Vec<Camera> {
    let k = [
        [240.0, 0.0, 0.3 * 799.5],
        [0.0, 240.0, 0.3 * 449.5 - 46.0],
        [0.0, 0.0, 1.0],
    ];
    (0..4)
        .map(|u| {
            let az = (45.0 + 90.0 * u as f64).to_radians();
            let pos = [40.0 * az.cos(), 40.0 * az.sin(), 50.0 - 0.15];
            (
                k,
                extrinsics(pos, az + std::f64::consts::PI, 50f64.to_radians()),
            )
        })
        .collect()
}

/// The real rig (4 UAVs at 50 m, 40 m out, pitched 50°, 224×480 after preprocessing): every
/// camera lifts into both grids, and grouping by (pixel, cell) is far smaller than the
/// (pixel, bin) entries (8.2× on the long grid when measured).
#[test]
fn real_rig_pairs_are_far_fewer_than_entries() {
    let cfg = LiftConfig::new(64);
    for grid in [BevGrid::LONG, BevGrid::SHORT] {
        let plans: Vec<LiftPlan> = scene_cameras()
            .iter()
            .map(|(k, e)| cfg.plan(k, e, (56, 120), 4, &grid).unwrap())
            .collect();
        assert!(plans.iter().all(|p| !p.entries.is_empty()));
        assert!(plans.iter().all(|p| p.entries.len() <= 56 * 120 * 100));
        let images: Vec<(usize, usize, &LiftPlan)> =
            plans.iter().enumerate().map(|(u, p)| (u, 0, p)).collect();
        let index =
            SplatIndex::build(&images, 4, (56, 120), 100, 1, &grid, &Device::flex()).unwrap();
        assert!(
            index.pairs * 4 < index.entries,
            "{} pairs, {} entries",
            index.pairs,
            index.entries
        );
    }
}
