//! Consistency of the three conventions that must agree: the BEV targets of `bhu-scene`
//! (PowerBEV labels: flow channel 0 = column, 1 = row), the instance post-processing of
//! `bhu-eval` (PowerBEV's grouping by backward flow and warping) and the FIERY metrics.
//!
//! A "prediction" made from the ground truth itself — centreness as the vehicle probability, the
//! true segmentation as foreground and the true backward flow — must be recovered as the same
//! instances with the same ids over time: VPQ close to 1. A swapped flow convention, a wrong sign
//! or a BEV axis mix-up breaks the temporal propagation and drops VPQ far below.

use bhu_eval::panoptic::PanopticAccumulator;
use bhu_eval::postprocess::{predict_instances, PostprocessConfig};
use bhu_scene::dataset::{generate_dataset, DatasetConfig};
use bhu_scene::nuscenes::Dataset;
use bhu_scene::targets::{targets_for_sample, BevGrid};

#[test]
fn ground_truth_through_postprocessing_scores_near_one() {
    let dir = tempfile::tempdir().unwrap();
    let mut config = DatasetConfig {
        scenes: 1,
        seed: 3,
        ..Default::default()
    };
    config.scene.samples = 9;
    config.scene.rig.width = 64;
    config.scene.rig.height = 36;
    config.scene.arrival_rate_per_lane = Some(0.14);
    generate_dataset(dir.path(), &config, &|_| {}).unwrap();
    let ds = Dataset::open(dir.path()).unwrap();
    let samples = ds.scenes()[0].samples.clone();

    let mut acc = PanopticAccumulator::new();
    let mut swapped = PanopticAccumulator::new();
    let mut vehicles = 0;
    for present in &samples[2..samples.len() - 4] {
        let t = targets_for_sample(&ds, present, BevGrid::LONG).unwrap();
        let (frames, h, w) = (t.frames, t.grid.rows, t.grid.cols);
        let foreground: Vec<bool> = t.segmentation.iter().map(|&s| s > 0).collect();
        let config = PostprocessConfig::for_spatial_extent(50.0).unwrap();
        let pred = predict_instances(&t.centerness, &foreground, &t.flow, [frames, h, w], &config)
            .unwrap();
        // PowerBEV evaluates the frames after t−1.
        let n = h * w;
        acc.update_sequence(&pred.ids[n..], &t.instance[n..], [frames - 1, h, w])
            .unwrap();
        // The same with the two flow channels exchanged (row-first, FIERY's order).
        let mut flow_rc = t.flow.clone();
        for f in 0..frames {
            let (a, b) = flow_rc[f * 2 * n..(f + 1) * 2 * n].split_at_mut(n);
            a.swap_with_slice(b);
        }
        let wrong = predict_instances(
            &t.centerness,
            &foreground,
            &flow_rc,
            [frames, h, w],
            &config,
        )
        .unwrap();
        swapped
            .update_sequence(&wrong.ids[n..], &t.instance[n..], [frames - 1, h, w])
            .unwrap();
        vehicles += t.instance[n..2 * n].iter().filter(|&&i| i > 0).count();
    }
    assert!(vehicles > 0, "the scene must put vehicles in the BEV grid");
    let s = acc.scores();
    let bad = swapped.scores();
    eprintln!("ground truth {s:?}, swapped {bad:?}");
    assert!(
        s.pq > 0.99 && s.rq > 0.99,
        "VPQ of the ground truth through post-processing: {s:?}"
    );
    assert!(
        bad.pq < s.pq - 0.2,
        "a swapped flow convention must score clearly worse: {bad:?} vs {s:?}"
    );
}
