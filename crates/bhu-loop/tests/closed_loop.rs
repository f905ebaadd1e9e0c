//! The closed loop on the tiny fixture dataset with a seeded tiny model:
//! - with every packet on time and one fixed action, the loop's prediction equals the utility
//!   table's direct computation of that action (real packets decoded at the server = the
//!   training path's sparse images);
//! - the server's `forward_received` with all images equals the model's batch forward;
//! - resume after a lost scene and a shard merge equal the uninterrupted run;
//! - late packets: dropped ones never reach the model, delayed ones reach later predictions;
//! - the table policies follow the table; bad input is a one-line error.

use std::path::Path;

use bhu_loop::config::{LatePolicy, LoopConfig};
use bhu_loop::policy::{Policy, PolicySpec};
use bhu_loop::run::{merge, run, LoopJob, Perception, Summary};
use bhu_opt::env::EnvConfig;
use bhu_opt::utility::compute::{compute, uncached_utility, UtilityJob};
use bhu_perception::config::PerceptionConfig;
use bhu_perception::data::{ExampleBuilder, UplinkConfig};
use bhu_perception::model::{make_batch, BhuModel, ReceivedImage};
use bhu_perception::Device;
use bhu_scene::nuscenes::fixture::write_tiny_dataset;
use bhu_scene::nuscenes::{Dataset, Split};

const TINY: &str = include_str!("../../bhu-perception/tests/data/tiny_model.toml");

fn config() -> LoopConfig {
    let mut env = EnvConfig::default();
    env.link.uav_positions_m.truncate(2);
    LoopConfig {
        env,
        cameras: vec![0, 2],
        kappas: vec![0.1, 0.25],
        split: "all".into(),
        deadline_s: 3600.0,
        ..LoopConfig::default()
    }
}

struct Setup {
    _dir: tempfile::TempDir,
    ds: Dataset,
    cfg: PerceptionConfig,
    model: BhuModel,
}

fn setup() -> Setup {
    let dir = tempfile::tempdir().unwrap();
    write_tiny_dataset(dir.path()).unwrap();
    let ds = Dataset::open(dir.path()).unwrap();
    let cfg = PerceptionConfig::from_toml(TINY).unwrap();
    let mut model = cfg.init_seeded(11, &Device::flex()).unwrap();
    // Without PowerBEV's background prior the untrained model marks about half the cells as
    // vehicles, so that the metrics below are not trivially empty.
    model.temporal.segmentation_head.last_conv.bias = Some(burn::module::Param::from_tensor(
        burn::tensor::Tensor::<1>::zeros([2], &Device::flex()),
    ));
    Setup {
        _dir: dir,
        ds,
        cfg,
        model,
    }
}

fn job<'a>(s: &'a Setup, config: LoopConfig, policy: &str, shard: [usize; 2]) -> LoopJob<'a> {
    LoopJob {
        config,
        dataset: &s.ds,
        perception: Some(Perception {
            model: &s.model,
            cfg: &s.cfg,
            sha256: "ab".repeat(32),
        }),
        policy: policy.into(),
        policy_id: policy
            .parse::<PolicySpec>()
            .and_then(|p| p.identity())
            .unwrap_or_else(|_| policy.into()),
        shard,
        device: Device::flex(),
    }
}

fn go(j: &LoopJob, spec: &str, out: &Path, resume: bool) -> Result<Summary, bhu_loop::LoopError> {
    let spec: PolicySpec = spec.parse()?;
    let space = j.config.space()?;
    let mut policy = Policy::load(
        &spec,
        &space,
        &j.config.cameras,
        &j.config.env,
        None,
        &Device::flex(),
    )?;
    run(j, &mut policy, out, resume, &mut |_, _| {})
}

fn without_timing(mut s: Summary) -> Summary {
    s.timing = Default::default();
    s
}

#[test]
fn on_time_fixed_action_equals_the_direct_utility() {
    let s = setup();
    let out = tempfile::tempdir().unwrap();
    let j = job(&s, config(), "fixed:0,1@0.25", [0, 1]);
    let summary = go(&j, "fixed:0,1@0.25", &out.path().join("run"), false).unwrap();
    // 2 scenes × 8 samples: frames 0..3 decided, predictions at 2 and 3.
    assert_eq!(summary.scenes, 2);
    assert_eq!(summary.frames, 8);
    assert_eq!(summary.predictions, 4);
    assert_eq!(summary.on_time, 1.0);
    assert_eq!(summary.images_received, 6.0);
    let records = std::fs::read_dir(out.path().join("run/scenes"))
        .unwrap()
        .count();
    assert_eq!(records, 2);
    let scene: bhu_loop::run::SceneRecord =
        serde_json::from_slice(&std::fs::read(out.path().join("run/scenes/00000.json")).unwrap())
            .unwrap();
    let grid = s.cfg.grid().unwrap();
    let seqs = s.ds.sequences(Split::All, 7, 1).unwrap();
    let uplink = UplinkConfig {
        kappa: 0.25,
        ..UplinkConfig::default()
    };
    let _ = grid;
    let mut nontrivial = false;
    for f in scene.frames.iter().filter(|f| f.prediction.is_some()) {
        let p = f.prediction.as_ref().unwrap();
        let seq = seqs
            .iter()
            .find(|q| q.scene == scene.scene && q.start + 2 == f.sample)
            .unwrap();
        let ((iou, pq), _) = uncached_utility(
            &s.model,
            &s.cfg,
            &s.ds,
            seq,
            &[0, 2],
            uplink.clone(),
            &Device::flex(),
        )
        .unwrap();
        assert!((p.iou - iou).abs() < 1e-9, "IoU {} vs {iou}", p.iou);
        assert!((p.pq - pq).abs() < 1e-9, "PQ {} vs {pq}", p.pq);
        nontrivial |= p.counts.iou_tp + p.counts.iou_fp > 0;
        // The link: every selected UAV sent its real packet, latency = bits / (R·B).
        for u in &f.uavs {
            assert!(u.selected);
            let b = j.config.env.link.bandwidth_hz();
            let l = u.packet_bits.unwrap() / (u.rate_bps_hz.unwrap() * b);
            assert!((u.latency_s.unwrap() - l).abs() <= 1e-9 * l);
        }
    }
    assert!(nontrivial, "the seeded model predicts some vehicle cells");
    // BEV pictures of every prediction.
    assert_eq!(
        std::fs::read_dir(out.path().join("run/bev"))
            .unwrap()
            .count(),
        4
    );
    let csv = std::fs::read_to_string(out.path().join("run/frames.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 8 * 2);
}

#[test]
fn the_server_forward_with_every_image_equals_the_batch_forward() {
    let s = setup();
    let grid = s.cfg.grid().unwrap();
    let seq = s.ds.sequences(Split::All, 7, 1).unwrap()[0].clone();
    let uplink = UplinkConfig {
        kappa: 0.1,
        ..UplinkConfig::default()
    };
    let ex = ExampleBuilder::new(&s.ds, &[0, 2], grid, uplink)
        .unwrap()
        .build(&seq)
        .unwrap();
    let device = Device::flex();
    let direct = s
        .model
        .forward(&make_batch(&[&ex], &s.cfg, &device).unwrap())
        .unwrap();
    let plane = ex.height * ex.width;
    let masks = ex.masks.as_ref().unwrap();
    let received: Vec<ReceivedImage> = (0..6)
        .map(|i| ReceivedImage {
            image: bhu_sparse::image::Image::new(
                3,
                ex.height,
                ex.width,
                ex.images[i * 3 * plane..(i + 1) * 3 * plane].to_vec(),
            )
            .unwrap(),
            mask: masks[i * plane..(i + 1) * plane].to_vec(),
            uav: ex.uavs[i % 2],
            frame: i / 2,
            intrinsics: ex.intrinsics[i],
            extrinsics: ex.extrinsics[i],
        })
        .collect();
    let server = s
        .model
        .forward_received(&s.cfg, &received, ex.height, ex.width, &device)
        .unwrap();
    let a = direct
        .segmentation
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let b = server
        .segmentation
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    let diff = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0f32, f32::max);
    assert!(diff < 1e-5, "{diff}");
    // Leaving one image out changes the prediction; none at all still predicts.
    let fewer = s
        .model
        .forward_received(&s.cfg, &received[1..], ex.height, ex.width, &device)
        .unwrap();
    let c = fewer
        .segmentation
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    assert!(a.iter().zip(&c).any(|(x, y)| (x - y).abs() > 1e-6));
    let none = s
        .model
        .forward_received(&s.cfg, &[], ex.height, ex.width, &device)
        .unwrap();
    assert_eq!(none.segmentation.dims(), [1, 6, 2, grid.rows, grid.cols]);
    // A wrong image size is an error, not a panic.
    let mut bad = received[0].clone();
    bad.mask.pop();
    assert!(s
        .model
        .forward_received(&s.cfg, &[bad], ex.height, ex.width, &device)
        .is_err());
}

#[test]
fn resume_and_shards_equal_the_uninterrupted_run() {
    let s = setup();
    let out = tempfile::tempdir().unwrap();
    let policy = "random";
    let whole_dir = out.path().join("whole");
    let whole = go(
        &job(&s, config(), policy, [0, 1]),
        policy,
        &whole_dir,
        false,
    )
    .unwrap();
    let whole_frames = std::fs::read_to_string(whole_dir.join("frames.csv")).unwrap();
    // A kill after the first scene: the second scene and the outputs are lost.
    std::fs::remove_file(whole_dir.join("scenes/00001.json")).unwrap();
    std::fs::remove_file(whole_dir.join("summary.json")).unwrap();
    std::fs::remove_file(whole_dir.join("frames.csv")).unwrap();
    let again = go(&job(&s, config(), policy, [0, 1]), policy, &whole_dir, true).unwrap();
    assert_eq!(without_timing(again), without_timing(whole.clone()));
    let csv_of = |t: &str| -> Vec<String> {
        // The last column is the decision time (measured).
        t.lines()
            .map(|l| l.rsplit_once(',').unwrap().0.to_string())
            .collect()
    };
    assert_eq!(
        csv_of(&std::fs::read_to_string(whole_dir.join("frames.csv")).unwrap()),
        csv_of(&whole_frames)
    );
    // Two shards, merged.
    let s0 = out.path().join("s0");
    let s1 = out.path().join("s1");
    go(&job(&s, config(), policy, [0, 2]), policy, &s0, false).unwrap();
    go(&job(&s, config(), policy, [1, 2]), policy, &s1, false).unwrap();
    let merged = merge(&[s1.clone(), s0.clone()], &out.path().join("merged")).unwrap();
    assert_eq!(without_timing(merged), without_timing(whole));
    assert!(merge(std::slice::from_ref(&s0), &out.path().join("m2")).is_err());
    assert!(merge(&[s0.clone(), s0.clone()], &out.path().join("m3")).is_err());
    // A rerun into a used folder, or a resume with another configuration, is refused.
    assert!(go(
        &job(&s, config(), policy, [0, 1]),
        policy,
        &whole_dir,
        false
    )
    .is_err());
    let mut other = config();
    other.seed = 5;
    let e = go(&job(&s, other, policy, [0, 1]), policy, &whole_dir, true).unwrap_err();
    assert!(e.to_string().contains("another configuration"), "{e}");
}

#[test]
fn late_packets_are_dropped_or_delayed() {
    let s = setup();
    let out = tempfile::tempdir().unwrap();
    let mut c = config();
    c.deadline_s = 1e-9;
    let drop = go(
        &job(&s, c.clone(), "fixed:0,1@0.1", [0, 1]),
        "fixed:0,1@0.1",
        &out.path().join("d"),
        false,
    )
    .unwrap();
    assert_eq!(drop.on_time, 0.0);
    assert_eq!(drop.images_received, 0.0);
    c.late = LatePolicy::Delay;
    c.frame_period_s = 3600.0;
    let delay = go(
        &job(&s, c, "fixed:0,1@0.1", [0, 1]),
        "fixed:0,1@0.1",
        &out.path().join("y"),
        false,
    )
    .unwrap();
    // Every packet arrives one frame late: t0's images are missing, t−2 and t−1 are held.
    assert_eq!(delay.images_received, 4.0);
}

#[test]
fn table_policies_follow_the_table_and_bad_input_is_an_error() {
    let s = setup();
    let out = tempfile::tempdir().unwrap();
    let table_dir = out.path().join("table");
    let uj = UtilityJob {
        model: &s.model,
        cfg: &s.cfg,
        dataset: &s.ds,
        split: Split::All,
        cameras: vec![0, 2],
        kappas: vec![0.1, 0.25],
        uplink: UplinkConfig::default(),
        shard: [0, 1],
        checkpoint_sha256: "ab".repeat(32),
        device: Device::flex(),
        max_sequences: 0,
    };
    let table = compute(&uj, &table_dir, false, &mut |_, _| {}).unwrap();
    let spec = format!("table:{}", table_dir.display());
    let j = job(&s, config(), &spec, [0, 1]);
    go(&j, &spec, &out.path().join("t"), false).unwrap();
    let scene: bhu_loop::run::SceneRecord =
        serde_json::from_slice(&std::fs::read(out.path().join("t/scenes/00000.json")).unwrap())
            .unwrap();
    let r = &j.config.env.reward;
    for f in &scene.frames {
        let token = &scene.frames[f.sample.max(2)].token;
        let row = table
            .index
            .sequences
            .iter()
            .position(|q| &q.t0_token == token)
            .unwrap();
        let best = (0..table.index.space.len())
            .map(|a| {
                let (iou, pq) = table.utility(row, a);
                r.utility(iou, pq)
            })
            .fold(f64::NEG_INFINITY, f64::max);
        let (iou, pq) = table.utility(row, f.action);
        assert_eq!(r.utility(iou, pq), best);
    }
    let oracle = format!("oracle:{}", table_dir.display());
    go(
        &job(&s, config(), &oracle, [0, 1]),
        &oracle,
        &out.path().join("o"),
        false,
    )
    .unwrap();

    // Bad input.
    for (spec, want) in [
        ("fixed:5@0.25", "out of range"),
        ("fixed:0@0.3", "not one of the levels"),
        ("fixed:0,0@0.1", "twice"),
        ("fixed:0,1", "give every UAV a κ"),
        ("bandit", "unknown policy"),
        ("drl:", "run folder"),
    ] {
        let e = go(
            &job(&s, config(), spec, [0, 1]),
            spec,
            &out.path().join("bad"),
            false,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains(want), "{spec}: {e}");
    }
    let e = go(
        &job(&s, config(), "oracle:/nonexistent", [0, 1]),
        "oracle:/nonexistent",
        &out.path().join("bad"),
        false,
    )
    .unwrap_err();
    assert!(e.to_string().contains("nonexistent"), "{e}");
    let mut c = config();
    c.cameras = vec![0, 9];
    let e = go(
        &job(&s, c, "random", [0, 1]),
        "random",
        &out.path().join("bad2"),
        false,
    )
    .unwrap_err();
    assert!(e.to_string().contains("camera 9"), "{e}");
    let mut c = config();
    c.split = "train".into();
    c.max_scenes = 0;
    c.cameras = vec![0, 2, 3];
    assert!(c.validate().is_err(), "3 cameras, 2 UAV positions");
    // Nothing was written for the refused runs.
    assert!(
        !out.path().join("bad").exists()
            || std::fs::read_dir(out.path().join("bad")).unwrap().count() == 0
    );
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let out = tempfile::tempdir().unwrap();
    let run_in = |threads: usize, name: &str| {
        let dir = out.path().join(name);
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                let s = setup();
                go(&job(&s, config(), "random", [0, 1]), "random", &dir, false).unwrap()
            });
        (0..2)
            .map(|o| {
                let r: bhu_loop::run::SceneRecord = serde_json::from_slice(
                    &std::fs::read(dir.join(format!("scenes/{o:05}.json"))).unwrap(),
                )
                .unwrap();
                r.frames
            })
            .collect::<Vec<_>>()
    };
    let one = run_in(1, "one");
    let three = run_in(3, "three");
    assert!(one.iter().flatten().any(|f| f.prediction.is_some()));
    assert_eq!(one, three, "frame records differ between 1 and 3 threads");
}
