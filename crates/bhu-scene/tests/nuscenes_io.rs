//! nuScenes writer / reader round trip, determinism, sequences, preprocessing, extrinsics and
//! error messages on bad input.

use std::path::Path;

use bhu_scene::geometry::{mat_mul, quat_to_mat, Intrinsics, Pose};
use bhu_scene::model::{visibility_level, SceneRecord};
use bhu_scene::nuscenes::fixture::{self, FixtureOptions, ImageStyle};
use bhu_scene::nuscenes::preprocess::{camera_to_bev_matrix, normalize_imagenet};
use bhu_scene::nuscenes::tables::{SampleAnnotation, SampleData};
use bhu_scene::nuscenes::{
    camera_to_bev, Dataset, DatasetError, NuScenesWriter, Preprocess, SequenceLoader, Split,
    Splits, DEFAULT_VERSION,
};

fn tiny(dir: &Path) -> Vec<SceneRecord> {
    fixture::write_tiny_dataset(dir).expect("write tiny dataset")
}

fn close(a: &[f64], b: &[f64], tol: f64) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

fn same_rotation(a: [f64; 4], b: [f64; 4]) -> bool {
    let (ma, mb) = (quat_to_mat(a), quat_to_mat(b));
    (0..3).all(|i| close(&ma[i], &mb[i], 1e-12))
}

fn table_path(root: &Path, name: &str) -> std::path::PathBuf {
    root.join(DEFAULT_VERSION).join(format!("{name}.json"))
}

fn read_json(root: &Path, name: &str) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(table_path(root, name)).unwrap()).unwrap()
}

fn write_json(root: &Path, name: &str, v: &serde_json::Value) {
    std::fs::write(table_path(root, name), serde_json::to_vec(v).unwrap()).unwrap();
}

fn open_err(root: &Path) -> String {
    match Dataset::open(root) {
        Ok(_) => panic!("opening {} should fail", root.display()),
        Err(e) => e.to_string(),
    }
}

#[test]
fn round_trip_poses_intrinsics_boxes() {
    let dir = tempfile::tempdir().unwrap();
    let scenes = tiny(dir.path());
    let ds = Dataset::open(dir.path()).unwrap();
    assert_eq!(ds.version(), DEFAULT_VERSION);
    assert_eq!(ds.camera_channels(), ["UAV_1", "UAV_2", "UAV_3", "UAV_4"]);
    assert_eq!(ds.scenes().len(), 2);
    assert_eq!(ds.samples().len(), 16);
    for (scene, view) in scenes.iter().zip(ds.scenes()) {
        assert_eq!(view.name, scene.name);
        assert_eq!(view.location, "bhu-town");
        assert_eq!(view.description, scene.description);
        assert_eq!(view.samples.len(), scene.samples.len());
        for (j, (rec, tok)) in scene.samples.iter().zip(&view.samples).enumerate() {
            let s = ds.sample(tok).unwrap();
            assert_eq!(s.index, j);
            assert_eq!(s.scene_name, scene.name);
            assert_eq!(s.timestamp_us, rec.timestamp_us);
            // Written poses are read back bit for bit (unit quaternions are kept as given).
            assert_eq!(s.lidar_pose, rec.lidar_pose);
            for (c, (rig, frame)) in scene.rigs.iter().zip(&rec.cameras).enumerate() {
                let cam = &s.cameras[c];
                assert_eq!(cam.channel, rig.channel);
                assert_eq!((cam.width, cam.height), (160, 90));
                assert_eq!(cam.intrinsics, rig.intrinsics);
                assert_eq!(cam.sensor_to_body, rig.sensor_to_body);
                assert_eq!(cam.body_to_world, frame.body_to_world);
                assert_eq!(cam.filename, frame.filename);
                assert!(ds.path_of(&cam.filename).is_file());
            }
            assert_eq!(s.annotations.len(), rec.boxes.len());
            for (a, b) in s.annotations.iter().zip(&rec.boxes) {
                assert_eq!(a.translation, b.center);
                assert_eq!(a.size, b.size);
                assert!((a.yaw() - b.yaw).abs() < 1e-12);
                assert_eq!(a.category_name, b.class.category_name());
                assert_eq!(a.attribute_names, [b.state.attribute_name()]);
                assert_eq!(a.visibility_level, visibility_level(b.visibility));
            }
        }
    }
    // The fixture covers all four visibility levels.
    let levels: Vec<u8> = ds.samples()[0]
        .annotations
        .iter()
        .map(|a| a.visibility_level)
        .collect();
    assert_eq!(levels, [4, 3, 1]);
    let summary = ds.summary();
    // Per scene: car 8, truck 8, van 4, motorcycle 5; scene-0002 adds a bus 8.
    assert_eq!(summary.boxes, 2 * 25 + 8);
    assert_eq!(summary.instances, 9);
    assert_eq!(summary.boxes_per_category["vehicle.car"], 16);
    assert_eq!(summary.boxes_per_category["vehicle.bus.rigid"], 8);
    assert_eq!(summary.boxes_per_visibility["1"], 10);
    assert_eq!(summary.boxes_per_visibility["2"], 8);
    assert_eq!(summary.boxes_per_visibility["3"], 16);
    assert_eq!(summary.boxes_per_visibility["4"], 24);
    assert_eq!(summary.camera_images, 64);
    assert_eq!(summary.sample_data, 16 * 5);
}

#[test]
fn chains_instances_and_tables() {
    let dir = tempfile::tempdir().unwrap();
    tiny(dir.path());
    let ds = Dataset::open(dir.path()).unwrap();
    let t = ds.tables();
    assert_eq!(t.scene.len(), 2);
    assert_eq!(t.log.len(), 2);
    assert_eq!(t.map.len(), 2);
    assert_eq!(t.sensor.len(), 5);
    assert_eq!(t.sensor[4].channel, "LIDAR_TOP");
    assert_eq!(t.sensor[4].modality, "lidar");
    assert_eq!(t.calibrated_sensor.len(), 2 * 5);
    assert_eq!(t.ego_pose.len(), 16 * 5);
    assert_eq!(t.category.len(), 5);
    assert_eq!(t.attribute.len(), 3);
    let vis: Vec<(&str, &str)> = t
        .visibility
        .iter()
        .map(|v| (v.token.as_str(), v.level.as_str()))
        .collect();
    assert_eq!(
        vis,
        [
            ("1", "v0-40"),
            ("2", "v40-60"),
            ("3", "v60-80"),
            ("4", "v80-100")
        ]
    );
    for m in &t.map {
        assert!(dir.path().join(&m.filename).is_file());
        assert_eq!(m.category, "semantic_prior");
    }
    for sd in t.sample_data.iter().filter(|s| s.fileformat == "pcd") {
        assert_eq!(
            std::fs::metadata(dir.path().join(&sd.filename))
                .unwrap()
                .len(),
            0
        );
    }
    // Samples chained within each scene.
    for sc in &t.scene {
        let mut cur = sc.first_sample_token.clone();
        let mut n = 0;
        let mut prev = String::new();
        while !cur.is_empty() {
            let s = t.sample.iter().find(|s| s.token == cur).unwrap();
            assert_eq!(s.prev, prev);
            prev = cur;
            cur = s.next.clone();
            n += 1;
        }
        assert_eq!(prev, sc.last_sample_token);
        assert_eq!(n, sc.nbr_samples);
    }
    // sample_data chained per channel within a scene.
    let by_token =
        |tok: &str| -> &SampleData { t.sample_data.iter().find(|s| s.token == tok).unwrap() };
    let scene0 = &ds.scenes()[0];
    for c in 0..4 {
        let first = &ds.sample(&scene0.samples[0]).unwrap().cameras[c];
        let mut sd = by_token(&first.sample_data_token);
        assert_eq!(sd.prev, "");
        let mut n = 1;
        while !sd.next.is_empty() {
            let next = by_token(&sd.next);
            assert_eq!(next.prev, sd.token);
            assert_eq!(next.calibrated_sensor_token, sd.calibrated_sensor_token);
            sd = next;
            n += 1;
        }
        assert_eq!(n, 8);
    }
    // Instance chains: the motorcycle (absent in samples 2..4) has 5 linked annotations.
    let ann = |tok: &str| -> &SampleAnnotation {
        t.sample_annotation.iter().find(|a| a.token == tok).unwrap()
    };
    assert_eq!(t.instance.len(), 4 + 5);
    for inst in &t.instance {
        let mut a = ann(&inst.first_annotation_token);
        assert_eq!(a.prev, "");
        let mut n = 1;
        while !a.next.is_empty() {
            let b = ann(&a.next);
            assert_eq!(b.prev, a.token);
            assert_eq!(b.instance_token, inst.token);
            a = b;
            n += 1;
        }
        assert_eq!(a.token, inst.last_annotation_token);
        assert_eq!(n, inst.nbr_annotations);
    }
    let counts: Vec<u32> = t.instance.iter().map(|i| i.nbr_annotations).collect();
    assert_eq!(counts, [8, 8, 5, 4, 8, 8, 5, 8, 4]);
    for a in &t.sample_annotation {
        assert_eq!((a.num_lidar_pts, a.num_radar_pts), (0, 0));
        assert_eq!(a.attribute_tokens.len(), 1);
        assert_eq!(a.token.len(), 32);
        assert!(a
            .token
            .bytes()
            .all(|b| b.is_ascii_hexdigit() && !b.is_ascii_uppercase()));
    }
}

#[test]
fn writing_twice_gives_identical_bytes() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    tiny(a.path());
    tiny(b.path());
    let mut names = vec!["splits.json".to_string()];
    for t in bhu_scene::nuscenes::Tables::NAMES {
        names.push(format!("{DEFAULT_VERSION}/{t}.json"));
    }
    for n in names {
        let x = std::fs::read(a.path().join(&n)).unwrap();
        let y = std::fs::read(b.path().join(&n)).unwrap();
        assert!(x == y, "{n} differs between two writes");
    }
}

#[test]
fn splits_and_sequences() {
    let dir = tempfile::tempdir().unwrap();
    tiny(dir.path());
    let ds = Dataset::open(dir.path()).unwrap();
    // Default rule: ⌈15 % of 2⌉ = 1 val scene, the last in name order.
    assert_eq!(
        ds.splits(),
        &Splits {
            train: vec!["scene-0001".into()],
            val: vec!["scene-0002".into()],
            opt: vec![],
        }
    );
    assert!(ds.splits_from_file());
    let all = ds.sequences(Split::All, 7, 1).unwrap();
    assert_eq!(all.len(), 4);
    assert_eq!(
        all.iter()
            .map(|s| (s.scene.as_str(), s.start))
            .collect::<Vec<_>>(),
        [
            ("scene-0001", 0),
            ("scene-0001", 1),
            ("scene-0002", 0),
            ("scene-0002", 1)
        ]
    );
    assert_eq!(all[1].samples, ds.scenes()[0].samples[1..8]);
    assert_eq!(ds.sequences(Split::Train, 7, 1).unwrap().len(), 2);
    assert_eq!(
        ds.sequences(Split::Val, 7, 1).unwrap()[0].scene,
        "scene-0002"
    );
    assert_eq!(ds.sequences(Split::All, 3, 2).unwrap().len(), 2 * 3);
    assert_eq!(ds.sequences(Split::All, 9, 1).unwrap().len(), 0);
    assert!(ds.sequences(Split::All, 0, 1).is_err());

    // Without splits.json the default rule applies; with a custom one, it is used.
    std::fs::remove_file(dir.path().join("splits.json")).unwrap();
    let ds2 = Dataset::open(dir.path()).unwrap();
    assert!(!ds2.splits_from_file());
    assert_eq!(ds2.splits(), ds.splits());
    std::fs::write(
        dir.path().join("splits.json"),
        r#"{"train": ["scene-0002"], "val": ["scene-0001"], "test": []}"#,
    )
    .unwrap();
    let ds3 = Dataset::open(dir.path()).unwrap();
    assert_eq!(ds3.splits().val, ["scene-0001"]);
    std::fs::write(
        dir.path().join("splits.json"),
        r#"{"train": ["scene-0009"], "val": []}"#,
    )
    .unwrap();
    assert!(open_err(dir.path()).contains("scene-0009"));

    // Air-Co-Pred's rule on 200 names: 170 / 30.
    let names: Vec<String> = (1..=200).map(|i| format!("scene-{i:04}")).collect();
    let s = Splits::default_for(&names);
    assert_eq!((s.train.len(), s.val.len()), (170, 30));
    assert_eq!(s.val[0], "scene-0171");
}

#[test]
fn set_splits_is_written_and_checked() {
    let dir = tempfile::tempdir().unwrap();
    let o = FixtureOptions {
        scenes: 3,
        samples: 2,
        cameras: 1,
        ..FixtureOptions::default()
    };
    let scenes = fixture::tiny_scenes(&o);
    let mut w = NuScenesWriter::create(dir.path(), DEFAULT_VERSION).unwrap();
    w.set_check_images(false);
    for s in &scenes {
        w.add_scene(s, &fixture::map_png()).unwrap();
    }
    w.set_splits(
        vec!["scene-0003".into()],
        vec!["scene-0001".into(), "scene-0002".into()],
    );
    w.finish().unwrap();
    let v: Splits =
        serde_json::from_slice(&std::fs::read(dir.path().join("splits.json")).unwrap()).unwrap();
    assert_eq!(v.train, ["scene-0003"]);

    let dir2 = tempfile::tempdir().unwrap();
    let mut w = NuScenesWriter::create(dir2.path(), DEFAULT_VERSION).unwrap();
    w.set_check_images(false);
    w.add_scene(&scenes[0], &fixture::map_png()).unwrap();
    w.set_splits(vec!["scene-0001".into()], vec!["scene-0001".into()]);
    let e = w.finish().unwrap_err().to_string();
    assert!(e.contains("scene-0001") && e.contains("twice"), "{e}");
}

/// Writes `n` fixture scenes of 8 samples (one camera, no images) with the given opt names and,
/// optionally, explicit train / val names.
fn write_with_opt(
    root: &Path,
    n: usize,
    opt: &[&str],
    train_val: Option<(&[&str], &[&str])>,
) -> Result<(), DatasetError> {
    let o = FixtureOptions {
        scenes: n,
        samples: 8,
        cameras: 1,
        ..FixtureOptions::default()
    };
    let owned = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    let mut w = NuScenesWriter::create(root, DEFAULT_VERSION).unwrap();
    w.set_check_images(false);
    for s in &fixture::tiny_scenes(&o) {
        w.add_scene(s, &fixture::map_png()).unwrap();
    }
    if let Some((train, val)) = train_val {
        w.set_splits(owned(train), owned(val));
    }
    w.set_opt_scenes(owned(opt));
    w.finish().map(|_| ())
}

#[test]
fn opt_split_round_trip_is_disjoint() {
    let dir = tempfile::tempdir().unwrap();
    // 5 scenes, the last is opt; of the other 4 the default rule puts ⌈15 % of 4⌉ = 1 in val.
    write_with_opt(dir.path(), 5, &["scene-0005"], None).unwrap();
    let raw: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("splits.json")).unwrap()).unwrap();
    assert_eq!(raw["opt"], serde_json::json!(["scene-0005"]));
    let ds = Dataset::open(dir.path()).unwrap();
    assert!(ds.splits_from_file());
    let sp = ds.splits();
    assert_eq!(
        sp,
        &Splits {
            train: vec![
                "scene-0001".into(),
                "scene-0002".into(),
                "scene-0003".into()
            ],
            val: vec!["scene-0004".into()],
            opt: vec!["scene-0005".into()],
        }
    );
    // The three splits are disjoint and cover every scene.
    let mut all: Vec<&String> = sp.train.iter().chain(&sp.val).chain(&sp.opt).collect();
    all.sort();
    let n = all.len();
    all.dedup();
    assert_eq!(all.len(), n, "a scene is in two splits: {sp:?}");
    assert_eq!(n, ds.scenes().len());
    for split in [Split::Train, Split::Val, Split::Opt] {
        for other in [Split::Train, Split::Val, Split::Opt] {
            if split != other {
                for name in sp.names(split).unwrap() {
                    assert!(!sp.contains(other, name), "{name} in {split} and {other}");
                }
            }
        }
    }

    // Opt sequences come from opt scenes only; All still covers every scene.
    let opt = ds.sequences(Split::Opt, 7, 1).unwrap();
    assert_eq!(opt.len(), 2);
    assert!(opt.iter().all(|q| q.scene == "scene-0005"), "{opt:?}");
    for split in [Split::Train, Split::Val] {
        let seqs = ds.sequences(split, 7, 1).unwrap();
        assert!(seqs.iter().all(|q| q.scene != "scene-0005"), "{split}");
    }
    assert_eq!(ds.sequences(Split::Train, 7, 1).unwrap().len(), 3 * 2);
    assert_eq!(ds.sequences(Split::All, 7, 1).unwrap().len(), 5 * 2);
    let summary = ds.summary();
    assert_eq!(
        (summary.train_scenes, summary.val_scenes, summary.opt_scenes),
        (3, 1, 1)
    );

    // Names: parsed and printed.
    assert_eq!("opt".parse::<Split>().unwrap(), Split::Opt);
    assert_eq!(Split::Opt.to_string(), "opt");
    assert_eq!(serde_json::to_string(&Split::Opt).unwrap(), "\"opt\"");
    let e = "test".parse::<Split>().unwrap_err().to_string();
    assert!(e.contains("opt"), "{e}");

    // Explicit train / val with opt.
    let dir2 = tempfile::tempdir().unwrap();
    write_with_opt(
        dir2.path(),
        3,
        &["scene-0001"],
        Some((&["scene-0002"], &["scene-0003"])),
    )
    .unwrap();
    let ds2 = Dataset::open(dir2.path()).unwrap();
    assert_eq!(ds2.splits().opt, ["scene-0001"]);
    assert_eq!(ds2.splits().train, ["scene-0002"]);
}

#[test]
fn opt_split_errors_name_the_scene() {
    // The writer refuses an opt scene that is also train / val, or unknown.
    let dir = tempfile::tempdir().unwrap();
    let e = write_with_opt(
        dir.path(),
        3,
        &["scene-0003"],
        Some((&["scene-0001"], &["scene-0002", "scene-0003"])),
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("scene-0003") && e.contains("twice") && e.contains("val and opt"),
        "{e}"
    );
    let dir = tempfile::tempdir().unwrap();
    let e = write_with_opt(dir.path(), 2, &["scene-0007"], None)
        .unwrap_err()
        .to_string();
    assert!(e.contains("opt") && e.contains("scene-0007"), "{e}");

    // The reader too, naming splits.json.
    let dir = tempfile::tempdir().unwrap();
    write_with_opt(dir.path(), 2, &[], None).unwrap();
    let path = dir.path().join("splits.json");
    std::fs::write(
        &path,
        r#"{"train": ["scene-0001"], "val": ["scene-0002"], "opt": ["scene-0001"]}"#,
    )
    .unwrap();
    let e = open_err(dir.path());
    assert!(
        e.contains("splits.json") && e.contains("scene-0001") && e.contains("train and opt"),
        "{e}"
    );
    std::fs::write(
        &path,
        r#"{"train": ["scene-0001"], "val": ["scene-0002"], "opt": ["scene-0003"]}"#,
    )
    .unwrap();
    let e = open_err(dir.path());
    assert!(e.contains("opt lists unknown scene scene-0003"), "{e}");
}

#[test]
fn old_splits_json_without_opt_still_loads() {
    let dir = tempfile::tempdir().unwrap();
    write_with_opt(dir.path(), 3, &[], None).unwrap();
    // What the writer writes now: "opt" present and empty.
    let raw: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("splits.json")).unwrap()).unwrap();
    assert_eq!(raw["opt"], serde_json::json!([]));
    // A splits.json from before the opt split.
    std::fs::write(
        dir.path().join("splits.json"),
        "{\n  \"train\": [\n    \"scene-0001\",\n    \"scene-0002\"\n  ],\n  \"val\": [\n    \"scene-0003\"\n  ]\n}\n",
    )
    .unwrap();
    let ds = Dataset::open(dir.path()).unwrap();
    assert!(ds.splits_from_file());
    assert_eq!(ds.splits().train, ["scene-0001", "scene-0002"]);
    assert_eq!(ds.splits().val, ["scene-0003"]);
    assert!(ds.splits().opt.is_empty());
    assert!(ds.sequences(Split::Opt, 7, 1).unwrap().is_empty());
    assert_eq!(ds.sequences(Split::All, 7, 1).unwrap().len(), 3 * 2);
    assert_eq!(ds.summary().opt_scenes, 0);
}

#[test]
fn opt_counts_and_generated_splits() {
    use bhu_scene::dataset::generated_splits;
    assert_eq!(Splits::opt_count(10, 0.0), 0);
    assert_eq!(Splits::opt_count(3, 0.33), 1);
    assert_eq!(Splits::opt_count(3, 0.34), 2);
    assert_eq!(Splits::opt_count(30, 0.1), 3);
    assert_eq!(Splits::opt_count(200, 0.15), 30);
    assert_eq!(Splits::opt_count(5, 0.01), 1);
    assert_eq!(Splits::opt_count(5, f64::NAN), 0);
    // Fraction 0: exactly the old default rule.
    let names: Vec<String> = (1..=200).map(|i| format!("scene-{i:04}")).collect();
    assert_eq!(
        generated_splits(200, 0.0).unwrap(),
        Splits::default_for(&names)
    );
    assert_eq!(Splits::with_opt(&names, 0), Splits::default_for(&names));
    // 200 scenes, 0.2 opt: 40 opt, then 160 → 136 train / 24 val.
    let s = generated_splits(200, 0.2).unwrap();
    assert_eq!((s.train.len(), s.val.len(), s.opt.len()), (136, 24, 40));
    assert_eq!(s.opt[0], "scene-0161");
    assert_eq!(s.val[0], "scene-0137");
    s.check(&names).unwrap();
    // One scene without opt: the old behaviour (all val), still allowed.
    let one = generated_splits(1, 0.0).unwrap();
    assert_eq!((one.train.len(), one.val.len()), (0, 1));
    for (n, f) in [(3, 0.34), (2, 0.5), (1, 0.5)] {
        let e = generated_splits(n, f).unwrap_err().to_string();
        assert!(e.contains("no train scene"), "{n} scenes, {f}: {e}");
    }
    for f in [1.0, 1.5, -0.1, f64::NAN] {
        let e = generated_splits(3, f).unwrap_err().to_string();
        assert!(e.contains("[0, 1)"), "{f}: {e}");
    }
}

#[test]
fn writer_rejects_bad_scenes() {
    let dir = tempfile::tempdir().unwrap();
    let base = fixture::tiny_scenes(&FixtureOptions::default()).remove(0);
    let map = fixture::map_png();
    let mut w = NuScenesWriter::create(dir.path(), DEFAULT_VERSION).unwrap();
    let check = |w: &mut NuScenesWriter, s: &SceneRecord, needle: &str| {
        let e = w.add_scene(s, &map).unwrap_err();
        assert!(matches!(e, DatasetError::InvalidScene { .. }), "{e}");
        let m = e.to_string();
        assert!(
            m.contains(needle) && m.contains(&s.name),
            "{m} should name {needle:?}"
        );
    };
    let mut s = base.clone();
    s.samples[3].cameras.pop();
    check(&mut w, &s, "sample 3 has 3 camera frames but the rig has 4");
    let mut s = base.clone();
    s.samples[2].boxes[0].center[1] = f64::NAN;
    check(&mut w, &s, "sample 2, instance 0");
    let mut s = base.clone();
    s.samples[5].timestamp_us = s.samples[4].timestamp_us - 1;
    check(&mut w, &s, "sample 5: timestamp");
    let mut s = base.clone();
    s.samples[1].cameras[2].body_to_world.translation[0] = f64::INFINITY;
    check(&mut w, &s, "sample 1, camera UAV_3");
    let mut s = base.clone();
    s.rigs[0].intrinsics.fx = -1.0;
    check(&mut w, &s, "camera UAV_1: intrinsics");
    let mut s = base.clone();
    s.samples[0].boxes[1].instance = 0;
    check(&mut w, &s, "instance 0 has two boxes");
    let mut s = base.clone();
    s.samples[0].cameras[0].filename = "../escape.jpg".into();
    check(&mut w, &s, "must be a relative path");
    let e = w.add_scene(&base, b"not a png").unwrap_err().to_string();
    assert!(e.contains("map_png"), "{e}");
    // Nothing was added; finish without scenes fails.
    assert!(w.tables().scene.is_empty());
    assert!(w.finish().is_err());
    // Missing images are reported at finish, by path.
    let mut w = NuScenesWriter::create(dir.path(), DEFAULT_VERSION).unwrap();
    w.add_scene(&base, &map).unwrap();
    let e = w.finish().unwrap_err().to_string();
    assert!(
        e.contains("does not exist") && e.contains(&base.samples[0].cameras[0].filename),
        "{e}"
    );
}

#[test]
fn preprocess_1600x900_pattern() {
    let p = Preprocess::for_original(1600, 900);
    assert_eq!(p, Preprocess::air_co_pred());
    assert_eq!(p.resize_dims(1600, 900), (480, 270));
    assert_eq!(p.crop_offsets(1600, 900), (0, 46));
    // 100×100 blocks of known colours: after ×0.3 each is 30×30; pixels ≥ 2 away from a block
    // edge keep the block colour exactly.
    let colour = |bx: u32, by: u32| [(bx * 15) as u8, (by * 25) as u8, ((bx + by) * 7) as u8];
    let img = image::RgbImage::from_fn(1600, 900, |x, y| image::Rgb(colour(x / 100, y / 100)));
    let out = p.apply_image(&img);
    assert_eq!(out.dimensions(), (480, 224));
    let mut checked = 0;
    for r in 0..224u32 {
        for c in 0..480u32 {
            let (sx, sy) = ((c as f64 + 0.5) / 0.3, ((r + 46) as f64 + 0.5) / 0.3);
            let (fx, fy) = (sx % 100.0, sy % 100.0);
            if fx > 7.0 && fx < 93.0 && fy > 7.0 && fy < 93.0 {
                assert_eq!(
                    out.get_pixel(c, r).0,
                    colour(sx as u32 / 100, sy as u32 / 100)
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 60_000, "{checked}");
    // CHW layout.
    let chw = p.apply_chw(img.as_raw(), 1600, 900);
    assert_eq!(chw.len(), 3 * 224 * 480);
    let px = out.get_pixel(100, 50).0;
    assert_eq!(
        [
            chw[50 * 480 + 100],
            chw[224 * 480 + 50 * 480 + 100],
            chw[2 * 224 * 480 + 50 * 480 + 100]
        ],
        px
    );
    // Intrinsics: f·0.3, c·0.3 − crop (PowerBEV update_intrinsics).
    let k = Intrinsics {
        fx: 1266.417203046554,
        fy: 1266.417203046554,
        cx: 816.2670197447984,
        cy: 491.50706579294757,
    };
    let k2 = p.intrinsics(&k, 1600, 900);
    assert_eq!(k2.fx, 1266.417203046554 * 0.3);
    assert_eq!(k2.fy, 1266.417203046554 * 0.3);
    assert_eq!(k2.cx, 816.2670197447984 * 0.3);
    assert_eq!(k2.cy, 491.50706579294757 * 0.3 - 46.0);
    let k3 =
        Preprocess::air_co_pred().intrinsics(&Intrinsics::from_hfov(1600, 900, 90.0), 1600, 900);
    assert!((k3.fx - 240.0).abs() < 1e-12 && (k3.cx - 239.85).abs() < 1e-12);
    assert!((k3.cy - (449.5 * 0.3 - 46.0)).abs() < 1e-12);
}

#[test]
fn preprocess_pads_with_zeros_and_centres_wide_images() {
    // 1600×900 at ×0.2 → 320×180: columns 320.. and rows (180 − 10).. of the 480×224 output are 0.
    let p = Preprocess {
        final_width: 480,
        final_height: 224,
        resize_scale: 0.2,
        top_crop: 10,
    };
    let img = image::RgbImage::from_pixel(1600, 900, image::Rgb([9, 99, 199]));
    let out = p.apply_image(&img);
    assert_eq!(out.get_pixel(319, 169).0, [9, 99, 199]);
    assert_eq!(out.get_pixel(320, 0).0, [0, 0, 0]);
    assert_eq!(out.get_pixel(0, 170).0, [0, 0, 0]);
    // A wider original is cropped symmetrically: 2000×900 × 0.3 = 600×270 → left = 60.
    let p = Preprocess::air_co_pred();
    assert_eq!(p.crop_offsets(2000, 900), (60, 46));
    let k = p.intrinsics(
        &Intrinsics {
            fx: 1000.0,
            fy: 1000.0,
            cx: 1000.0,
            cy: 450.0,
        },
        2000,
        900,
    );
    assert!((k.cx - 240.0).abs() < 1e-12 && (k.cy - 89.0).abs() < 1e-12);
    // 160×90 fixture images: ×3 upscaling, 480×270, top 46.
    assert_eq!(
        Preprocess::for_original(160, 90),
        Preprocess {
            resize_scale: 3.0,
            ..p
        }
    );
}

/// Pillow 13 output of `Image.resize((23, 11), Image.BILINEAR)` on the 61×37 RGB image with
/// pixel (x, y) = ((7x + 3y) % 256, (x·y) % 256, (255 − 4x) % 256), rows 0, 5 and 10 (made with
/// `python3 reference/check_nuscenes.py --pil-golden`).
const PIL_GOLDEN: [(u32, [u8; 69]); 3] = include!("golden/nuscenes_pil_bilinear.txt");

#[test]
fn resampler_matches_pillow_bilinear() {
    let img = image::RgbImage::from_fn(61, 37, |x, y| {
        image::Rgb([
            ((7 * x + 3 * y) % 256) as u8,
            ((x * y) % 256) as u8,
            ((255 + 1024 - 4 * x) % 256) as u8,
        ])
    });
    let out = bhu_scene::nuscenes::preprocess::resize_rgb(img.as_raw(), (61, 37), (23, 11));
    for (row, expected) in PIL_GOLDEN {
        let got = &out[(row as usize * 23 * 3)..((row as usize + 1) * 23 * 3)];
        assert_eq!(got, expected, "row {row}");
    }
}

#[test]
fn extrinsics_by_hand() {
    // Lidar at (10, 20, 0), yaw 90° plus a roll of 0.1 rad that the BEV frame drops.
    let rz = quat_to_mat([
        std::f64::consts::FRAC_PI_4.cos(),
        0.0,
        0.0,
        std::f64::consts::FRAC_PI_4.sin(),
    ]);
    let rx = quat_to_mat([0.05f64.cos(), 0.05f64.sin(), 0.0, 0.0]);
    let lidar = Pose::from_matrix(&mat_mul(&rz, &rx), [10.0, 20.0, 0.0]);
    // UAV at (10, 30, 50), yaw 0; camera looking down (x = body x, y = −body y, z = −body z).
    let body = Pose {
        translation: [10.0, 30.0, 50.0],
        rotation: [1.0, 0.0, 0.0, 0.0],
    };
    let mount = Pose {
        translation: [0.0, 0.0, 0.0],
        rotation: [0.0, 1.0, 0.0, 0.0],
    };
    let m = camera_to_bev_matrix(&lidar, &body, &mount);
    let expected = [
        [0.0, -1.0, 0.0, 10.0],
        [-1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, -1.0, 50.0],
        [0.0, 0.0, 0.0, 1.0],
    ];
    for i in 0..4 {
        assert!(close(&m[i], &expected[i], 1e-12), "row {i}: {:?}", m[i]);
    }
    let pose = camera_to_bev(&lidar, &body, &mount);
    assert!(close(
        &pose.homogeneous().concat(),
        &expected.concat(),
        1e-12
    ));
    // The camera's optical axis points down in the BEV frame; a point 50 m ahead of the camera
    // is the ground point under the UAV: BEV (10, 0, 0).
    let p = pose.apply([0.0, 0.0, 50.0]);
    assert!(close(&p, &[10.0, 0.0, 0.0], 1e-12));
    assert!(same_rotation(
        pose.rotation,
        Pose::from_matrix(
            &[[0.0, -1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -1.0]],
            [0.0; 3]
        )
        .rotation
    ));
}

#[test]
fn sequence_loader_outputs_and_cache() {
    let dir = tempfile::tempdir().unwrap();
    let scenes = tiny(dir.path());
    let ds = Dataset::open(dir.path()).unwrap();
    let seqs = ds.sequences(Split::All, 7, 1).unwrap();
    let p = Preprocess::for_original(160, 90);
    let mut loader = SequenceLoader::new(&ds).with_preprocess(p).unwrap();
    let a = loader.load_sequence(&seqs[0]).unwrap();
    assert_eq!(
        (a.frames(), a.cameras(), a.height, a.width),
        (7, 4, 224, 480)
    );
    assert_eq!(a.images.len(), 7 * 4 * 3 * 224 * 480);
    assert_eq!(a.intrinsics.len(), 28);
    assert_eq!(a.extrinsics.len(), 28);
    assert_eq!(loader.cache_stats().misses, 28);
    let b = loader.load_sequence(&seqs[1]).unwrap();
    let st = loader.cache_stats();
    assert_eq!((st.hits, st.misses), (24, 32));
    // Frame t + 1 of sequence 0 is frame t of sequence 1.
    assert_eq!(a.image(1, 2), b.image(0, 2));
    assert_eq!(a.extrinsics[4 + 3], b.extrinsics[3]);
    // Intrinsics: ×3 scale, −46 rows.
    let k0 = scenes[0].rigs[0].intrinsics;
    assert_eq!(
        a.intrinsics[0],
        k0.resized_cropped(3.0, 3.0, 0.0, 46.0).matrix()
    );
    // Extrinsics agree with camera_to_bev on the stored poses.
    let s0 = ds.sample(&seqs[0].samples[0]).unwrap();
    let cam = &s0.cameras[1];
    assert_eq!(
        a.extrinsics[1],
        camera_to_bev_matrix(&s0.lidar_pose, &cam.body_to_world, &cam.sensor_to_body)
    );
    // Same images with no cache, and with one thread.
    let mut cold = SequenceLoader::new(&ds)
        .with_preprocess(p)
        .unwrap()
        .with_cache_capacity(0);
    let b2 = cold.load_sequence(&seqs[1]).unwrap();
    assert_eq!(b2, b);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let b3 = pool.install(|| {
        SequenceLoader::new(&ds)
            .with_preprocess(p)
            .unwrap()
            .load_sequence(&seqs[1])
            .unwrap()
    });
    assert_eq!(b3, b);
    // The decoded image matches the direct preprocessing of the JPEG.
    let bytes = std::fs::read(ds.path_of(&cam.filename)).unwrap();
    let (rgb, w, h) = bhu_scene::nuscenes::sequence::decode_rgb(&bytes).unwrap();
    assert_eq!((w, h), (160, 90));
    assert_eq!(a.image(0, 1), p.apply_chw(&rgb, 160, 90).as_slice());
    // ImageNet normalisation.
    let f = a.normalized_images();
    assert_eq!(f.len(), a.images.len());
    let v = a.images[0] as f32;
    assert!((f[0] - (v / 255.0 - 0.485) / 0.229).abs() < 1e-6);
    let plane = 224 * 480;
    let g = normalize_imagenet(a.image(0, 0));
    assert!((g[plane] - (a.image(0, 0)[plane] as f32 / 255.0 - 0.456) / 0.224).abs() < 1e-6);
    // A small cache still gives the same result.
    let mut small = SequenceLoader::new(&ds)
        .with_preprocess(p)
        .unwrap()
        .with_cache_capacity(3);
    assert_eq!(small.load_sequence(&seqs[1]).unwrap(), b);
    // A channel subset, in the given order.
    let mut two = SequenceLoader::new(&ds)
        .with_preprocess(p)
        .unwrap()
        .with_channels(&["UAV_3", "UAV_1"])
        .unwrap();
    let c = two.load_sequence(&seqs[0]).unwrap();
    assert_eq!(c.channels, ["UAV_3", "UAV_1"]);
    assert_eq!(c.image(2, 0), a.image(2, 2));
    assert!(SequenceLoader::new(&ds)
        .with_channels(&["CAM_FRONT"])
        .is_err());
}

#[test]
fn error_missing_table_file() {
    let dir = tempfile::tempdir().unwrap();
    tiny(dir.path());
    let p = table_path(dir.path(), "ego_pose");
    std::fs::remove_file(&p).unwrap();
    let e = open_err(dir.path());
    assert!(
        e.contains("does not exist") && e.contains(&p.display().to_string()),
        "{e}"
    );
    // No version folder at all.
    let empty = tempfile::tempdir().unwrap();
    let e = open_err(empty.path());
    assert!(
        e.contains("no nuScenes version folder") && e.contains(&empty.path().display().to_string()),
        "{e}"
    );
    let e = Dataset::open(&dir.path().join("nope"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("nope"), "{e}");
}

#[test]
fn error_broken_json_names_file_line_column() {
    let dir = tempfile::tempdir().unwrap();
    tiny(dir.path());
    let p = table_path(dir.path(), "sample");
    std::fs::write(&p, "[\n  {\"token\": \"a\",\n   \"timestamp\": oops}\n]").unwrap();
    let e = Dataset::open(dir.path()).unwrap_err();
    match &e {
        DatasetError::Json {
            path, line, column, ..
        } => {
            assert_eq!(path, &p.display().to_string());
            assert_eq!((*line, *column), (3, 17));
        }
        other => panic!("unexpected {other}"),
    }
    let m = e.to_string();
    assert!(
        m.contains("sample.json") && m.contains("line 3, column 17"),
        "{m}"
    );
    // A record missing a field is a schema error, also located.
    let p = table_path(dir.path(), "sensor");
    std::fs::write(&p, r#"[{"token": "x", "channel": "UAV_1"}]"#).unwrap();
    let m = open_err(dir.path());
    assert!(m.contains("sensor.json") && m.contains("modality"), "{m}");
}

#[test]
fn error_dangling_token_names_table_and_tokens() {
    let dir = tempfile::tempdir().unwrap();
    tiny(dir.path());
    let mut v = read_json(dir.path(), "sample_data");
    let sd_token = v[5]["token"].as_str().unwrap().to_string();
    v[5]["ego_pose_token"] = "deadbeefdeadbeefdeadbeefdeadbeef".into();
    write_json(dir.path(), "sample_data", &v);
    let e = open_err(dir.path());
    assert!(
        e.contains("sample_data")
            && e.contains(&sd_token)
            && e.contains("ego_pose_token")
            && e.contains("deadbeefdeadbeefdeadbeefdeadbeef"),
        "{e}"
    );
    // A dangling instance prev / next link too.
    let dir = tempfile::tempdir().unwrap();
    tiny(dir.path());
    let mut v = read_json(dir.path(), "sample_annotation");
    v[0]["next"] = "0123".into();
    write_json(dir.path(), "sample_annotation", &v);
    let e = open_err(dir.path());
    assert!(
        e.contains("sample_annotation") && e.contains("next") && e.contains("0123"),
        "{e}"
    );
}

#[test]
fn error_sample_without_camera() {
    let dir = tempfile::tempdir().unwrap();
    tiny(dir.path());
    let ds = Dataset::open(dir.path()).unwrap();
    let s = &ds.samples()[3];
    let victim = s.cameras[2].sample_data_token.clone();
    let sample_token = s.token.clone();
    drop(ds);
    // Turn that key frame into a sweep: the sample now lacks UAV_3.
    let mut v = read_json(dir.path(), "sample_data");
    for r in v.as_array_mut().unwrap() {
        if r["token"] == victim.as_str() {
            r["is_key_frame"] = false.into();
        }
    }
    write_json(dir.path(), "sample_data", &v);
    let e = open_err(dir.path());
    assert!(e.contains(&sample_token) && e.contains("UAV_3"), "{e}");
}

#[test]
fn sweeps_and_extra_fields_are_tolerated() {
    let dir = tempfile::tempdir().unwrap();
    tiny(dir.path());
    // Add a non-key-frame sweep of UAV_1 and unknown fields, as in real nuScenes.
    let mut v = read_json(dir.path(), "sample_data");
    let mut sweep = v[0].clone();
    sweep["token"] = "sweep0".into();
    sweep["is_key_frame"] = false.into();
    sweep["prev"] = "".into();
    sweep["next"] = "".into();
    sweep["filename"] = "sweeps/UAV_1/none.jpg".into();
    sweep["extra_field"] = 42.into();
    v.as_array_mut().unwrap().push(sweep);
    write_json(dir.path(), "sample_data", &v);
    let mut c = read_json(dir.path(), "category");
    c[0]["index"] = 17.into();
    write_json(dir.path(), "category", &c);
    let ds = Dataset::open(dir.path()).unwrap();
    assert_eq!(ds.tables().sample_data.len(), 81);
    assert_eq!(ds.tables().category[0].index, Some(17));
    assert_eq!(
        ds.samples()[0].cameras[0].filename,
        ds.tables().sample_data[0].filename
    );
}

#[test]
fn error_broken_chain() {
    let dir = tempfile::tempdir().unwrap();
    tiny(dir.path());
    let mut v = read_json(dir.path(), "sample");
    v[3]["next"] = "".into();
    write_json(dir.path(), "sample", &v);
    let e = open_err(dir.path());
    assert!(
        e.contains("scene-0001") && e.contains("broken sample chain"),
        "{e}"
    );
}

#[test]
fn error_missing_and_bad_image() {
    let dir = tempfile::tempdir().unwrap();
    tiny(dir.path());
    let ds = Dataset::open(dir.path()).unwrap();
    let seq = ds.sequences(Split::All, 7, 1).unwrap().remove(0);
    let s = ds.sample(&seq.samples[4]).unwrap();
    let missing = ds.path_of(&s.cameras[1].filename);
    std::fs::remove_file(&missing).unwrap();
    let mut loader = SequenceLoader::new(&ds);
    let e = loader.load_sequence(&seq).unwrap_err().to_string();
    assert!(e.contains(&missing.display().to_string()), "{e}");
    // Not an image.
    std::fs::write(&missing, b"garbage").unwrap();
    let e = loader.load_sequence(&seq).unwrap_err().to_string();
    assert!(
        e.contains(&missing.display().to_string()) && e.contains("decode"),
        "{e}"
    );
    // Wrong size.
    fixture::fixture_image(0, 0, 0, 80, 45, ImageStyle::Pattern)
        .save_with_format(&missing, image::ImageFormat::Jpeg)
        .unwrap();
    let e = loader.load_sequence(&seq).unwrap_err().to_string();
    assert!(
        e.contains(&missing.display().to_string()) && e.contains("80×45"),
        "{e}"
    );
    // Unknown sample.
    let e = loader.load(&["nope".to_string()]).unwrap_err().to_string();
    assert!(e.contains("unknown sample token nope"), "{e}");
}

#[test]
fn error_log_without_map() {
    let dir = tempfile::tempdir().unwrap();
    tiny(dir.path());
    let mut v = read_json(dir.path(), "map");
    let log = v[1]["log_tokens"][0].as_str().unwrap().to_string();
    v[1]["log_tokens"] = serde_json::json!([]);
    write_json(dir.path(), "map", &v);
    let e = open_err(dir.path());
    assert!(
        e.contains("log") && e.contains(&log) && e.contains("map"),
        "{e}"
    );
}
