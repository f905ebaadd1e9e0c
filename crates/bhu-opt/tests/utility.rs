//! The utility table: the cached computation (per-UAV BEV features summed per action) equals the
//! direct forward pass of the selected cameras; shards merge exactly into the unsharded table;
//! resume and bad tables give clear errors.

mod common;

use bhu_opt::utility::compute::{
    compute, job_sequences, per_uav_bev, uncached_utility, UtilityJob,
};
use bhu_opt::utility::UtilityTable;
use bhu_perception::config::PerceptionConfig;
use bhu_perception::data::{ExampleBuilder, UplinkConfig};
use bhu_perception::Device;
use bhu_scene::nuscenes::fixture::write_tiny_dataset;
use bhu_scene::nuscenes::{Dataset, Split};
use burn::tensor::Tensor;

const TINY: &str = include_str!("../../bhu-perception/tests/data/tiny_model.toml");

fn job<'a>(
    model: &'a bhu_perception::model::BhuModel,
    cfg: &'a PerceptionConfig,
    ds: &'a Dataset,
    shard: [usize; 2],
) -> UtilityJob<'a> {
    UtilityJob {
        model,
        cfg,
        dataset: ds,
        split: Split::Train,
        cameras: vec![0, 2],
        kappas: vec![0.1, 0.25],
        uplink: UplinkConfig::default(),
        shard,
        checkpoint_sha256: "ab".repeat(32),
        device: Device::flex(),
        max_sequences: 3,
    }
}

#[test]
fn cached_fusion_equals_the_direct_forward_and_shards_merge_exactly() {
    let dir = tempfile::tempdir().unwrap();
    write_tiny_dataset(dir.path()).unwrap();
    let ds = Dataset::open(dir.path()).unwrap();
    let cfg = PerceptionConfig::from_toml(TINY).unwrap();
    let device = Device::flex();
    let model = cfg.init_seeded(11, &device).unwrap();

    // Cached vs direct, for uniform-κ actions (one camera, both cameras).
    let j = job(&model, &cfg, &ds, [0, 1]);
    let seqs = job_sequences(&j).unwrap();
    let seq = &seqs[0];
    let grid = cfg.grid().unwrap();
    let row = bhu_opt::utility::compute::CachedStages::new(&j)
        .unwrap()
        .sequence_row(seq)
        .unwrap();
    for kappa in [0.1, 0.25] {
        let uplink = UplinkConfig {
            kappa,
            ..UplinkConfig::default()
        };
        let mut b = ExampleBuilder::new(&ds, &[0, 2], grid, uplink.clone()).unwrap();
        let ex = b.build(seq).unwrap();
        let bev = per_uav_bev(&model, &cfg, &ex, &device).unwrap();
        for cams in [vec![0usize, 2], vec![2]] {
            let slots: Vec<usize> = cams.iter().map(|c| if *c == 0 { 0 } else { 1 }).collect();
            let mut fused = bev[slots[0]].clone();
            for &s in &slots[1..] {
                fused = fused + bev[s].clone();
            }
            let cached = model
                .temporal
                .forward(Tensor::stack::<5>(vec![fused], 0))
                .segmentation;
            let ((iou, pq), direct) =
                uncached_utility(&model, &cfg, &ds, seq, &cams, uplink.clone(), &device).unwrap();
            let a = cached.into_data().try_into_vec::<f32>().unwrap();
            let d = direct.into_data().try_into_vec::<f32>().unwrap();
            assert_eq!(a.len(), d.len());
            let max_diff = a
                .iter()
                .zip(&d)
                .map(|(x, y)| (x - y).abs())
                .fold(0.0f32, f32::max);
            let scale = d.iter().map(|x| x.abs()).fold(0.0f32, f32::max);
            assert!(
                max_diff <= 1e-4 * (1.0 + scale),
                "κ {kappa}, cameras {cams:?}: {max_diff}"
            );
            // The table's row holds the same metrics.
            let space = bhu_opt::action::ActionSpace::new(2, vec![0.1, 0.25]).unwrap();
            let level = if kappa == 0.1 { 0 } else { 1 };
            let action = space.uniform(&slots, level).unwrap();
            assert!(
                (row.values[2 * action] - iou).abs() < 1e-3,
                "IoU {} vs {iou}",
                row.values[2 * action]
            );
            assert!(
                (row.values[2 * action + 1] - pq).abs() < 1e-3,
                "PQ {} vs {pq}",
                row.values[2 * action + 1]
            );
        }
    }

    // Whole table, then two shards merged: identical.
    let out = tempfile::tempdir().unwrap();
    let whole = compute(&j, &out.path().join("whole"), false, &mut |_, _| {}).unwrap();
    assert_eq!(whole.sequences(), seqs.len());
    let s0 = compute(
        &job(&model, &cfg, &ds, [0, 2]),
        &out.path().join("s0"),
        false,
        &mut |_, _| {},
    )
    .unwrap();
    let s1 = compute(
        &job(&model, &cfg, &ds, [1, 2]),
        &out.path().join("s1"),
        false,
        &mut |_, _| {},
    )
    .unwrap();
    let merged = UtilityTable::merge(&[s1.clone(), s0.clone()]).unwrap();
    assert_eq!(merged, whole);
    assert_eq!(
        UtilityTable::load(&out.path().join("whole")).unwrap(),
        whole
    );
    // Packet bits are the real packets: more bits at the larger κ.
    for s in 0..whole.sequences() {
        for u in 0..2 {
            assert!(whole.bits(s, u, 1) > whole.bits(s, u, 0));
        }
    }
    // Resume of a finished table recomputes nothing; a different job refuses the folder.
    let mut calls = 0;
    let again = compute(&j, &out.path().join("whole"), true, &mut |_, _| calls += 1).unwrap();
    assert_eq!(again, whole);
    assert_eq!(calls, 1);
    let mut other = job(&model, &cfg, &ds, [0, 1]);
    other.kappas = vec![0.05, 0.25];
    assert!(compute(&other, &out.path().join("whole"), true, &mut |_, _| {}).is_err());
    assert!(compute(&j, &out.path().join("whole"), false, &mut |_, _| {}).is_err());
    // Merging needs every shard once.
    assert!(UtilityTable::merge(std::slice::from_ref(&s0)).is_err());
    assert!(UtilityTable::merge(&[s0.clone(), s0]).is_err());
}

#[test]
fn bad_tables_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let t = common::synthetic_table(2, vec![0.05, 0.25], 2, 2, 1);
    t.save(dir.path()).unwrap();
    assert_eq!(UtilityTable::load(dir.path()).unwrap(), t);
    // NaN utility.
    let mut bad = t.clone();
    bad.values[3] = f64::NAN;
    bad.save(&dir.path().join("nan")).unwrap();
    let e = UtilityTable::load(&dir.path().join("nan"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("not in [0, 1]"), "{e}");
    // Wrong shape: an array from another table.
    let other = common::synthetic_table(3, vec![0.05, 0.25], 2, 2, 1);
    other.save(&dir.path().join("other")).unwrap();
    std::fs::copy(
        dir.path().join("other/utility.npy"),
        dir.path().join("utility.npy"),
    )
    .unwrap();
    let e = UtilityTable::load(dir.path()).unwrap_err().to_string();
    assert!(e.contains("shape"), "{e}");
    // Unknown κ / mismatched actions in the index.
    let mut bad = t.clone();
    bad.index.actions[0].kappas = vec![0.5];
    assert!(bad.validate().is_err());
    // Missing folder.
    assert!(UtilityTable::load(&dir.path().join("missing")).is_err());
}
