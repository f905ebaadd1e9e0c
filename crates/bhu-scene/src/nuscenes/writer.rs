//! [`NuScenesWriter`]: stores [`SceneRecord`]s as nuScenes v1.0 tables in the Air-Co-Pred layout.
//!
//! What each record becomes (see the [module docs](super) for the folder layout):
//!
//! | bhu | nuScenes |
//! |---|---|
//! | [`SceneRecord`] | one `scene`, one `log` (location = scene location), one `map` (`maps/<scene>.png`, category `semantic_prior`) |
//! | [`CameraRig`](crate::model::CameraRig) | a `sensor` per channel (modality `camera`, shared by all scenes) and a `calibrated_sensor` per (scene, channel): K as a 3×3 list, translation / rotation = sensor → body |
//! | virtual lidar | a `sensor` `LIDAR_TOP` (modality `lidar`) and an identity `calibrated_sensor` per scene |
//! | [`SampleRecord`](crate::model::SampleRecord) | a `sample`; per camera a key-frame `sample_data` (`jpg`, rig width / height) with its own `ego_pose` = body → world; one `LIDAR_TOP` `sample_data` with `ego_pose` = the lidar pose and an empty `.pcd.bin` file |
//! | [`ObjectBox`](crate::model::ObjectBox) | a `sample_annotation` (translation = centre, size = [w, l, h], rotation = yaw quaternion, visibility token `"1"`…`"4"`, one attribute = the state, 0 lidar / radar points) |
//! | box instance | an `instance` per (scene, instance index) with its category, count, first / last annotation |
//!
//! `prev` / `next` chain samples within a scene, sample_data per channel within a scene, and the
//! annotations of one instance over all the samples where it appears (in time order, also across
//! samples where it is absent, as the devkit expects from `first_annotation_token` / `next`).
//!
//! Tokens come from [`token`] over keys such as `sample/<scene>/<index>`,
//! `sample_data/<scene>/<channel>/<index>`, `sample_annotation/<scene>/<instance>/<index>`, so the
//! same input gives byte-identical tables. Visibility tokens are `"1"` … `"4"` as in nuScenes.

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet};
use std::path::{Path, PathBuf};

use super::manifest::{FileEntry, Manifest, MANIFEST_FILE, MANIFEST_FORMAT};
use super::reader::Splits;
use super::tables::*;
use super::{create_dir_all, natural_cmp, token, write_atomic, DatasetError, LIDAR_CHANNEL};
use crate::geometry::{yaw_quat, Intrinsics, Pose};
use crate::model::{visibility_level, SceneRecord, VehicleClass, VehicleState};

/// Names and descriptions of the visibility table, token `"1"` … `"4"`.
pub const VISIBILITY_LEVELS: [(&str, &str, &str); 4] = [
    (
        "1",
        "v0-40",
        "visibility of whole object is between 0 and 40%",
    ),
    (
        "2",
        "v40-60",
        "visibility of whole object is between 40 and 60%",
    ),
    (
        "3",
        "v60-80",
        "visibility of whole object is between 60 and 80%",
    ),
    (
        "4",
        "v80-100",
        "visibility of whole object is between 80 and 100%",
    ),
];

/// Writes a nuScenes-format dataset: create, [`add_scene`](Self::add_scene) for each scene (and
/// write its images), then [`finish`](Self::finish) to write the tables.
#[derive(Debug)]
pub struct NuScenesWriter {
    root: PathBuf,
    version: String,
    tables: Tables,
    scene_names: Vec<String>,
    channels: BTreeSet<String>,
    splits: Option<(Vec<String>, Vec<String>)>,
    opt_scenes: Vec<String>,
    check_images: bool,
    files: BTreeMap<String, FileEntry>,
}

impl NuScenesWriter {
    /// Starts a dataset at `root` (created if needed, with `samples/`, `maps/` and the version
    /// folder, e.g. `"v1.0-trainval"`). Nothing in `root/<version>` is replaced before
    /// [`finish`](Self::finish).
    pub fn create(root: &Path, version: &str) -> Result<NuScenesWriter, DatasetError> {
        if !is_safe_name(version) {
            return Err(DatasetError::Invalid(format!(
                "version {version:?}: use letters, digits, '.', '-' and '_' only"
            )));
        }
        for dir in [
            root.to_path_buf(),
            root.join(version),
            root.join("samples").join(LIDAR_CHANNEL),
            root.join("maps"),
        ] {
            create_dir_all(&dir)?;
        }
        Ok(NuScenesWriter {
            root: root.to_path_buf(),
            version: version.to_string(),
            tables: Tables::default(),
            scene_names: Vec::new(),
            channels: BTreeSet::new(),
            splits: None,
            opt_scenes: Vec::new(),
            check_images: true,
            files: BTreeMap::new(),
        })
    }

    root_and_version!();

    /// The tables built so far (written by [`finish`](Self::finish)).
    pub fn tables(&self) -> &Tables {
        &self.tables
    }

    /// The relative path of a camera image, Air-Co-Pred / nuScenes style:
    /// `samples/<channel>/<scene>__<channel>__<timestamp_us>.jpg`. The caller writes the image at
    /// `root/<that path>` (see [`channel_dir`](Self::channel_dir)).
    pub fn image_filename(&self, scene_name: &str, channel: &str, timestamp_us: u64) -> String {
        image_filename(scene_name, channel, timestamp_us)
    }

    /// Creates `root/samples/<channel>/` and returns it.
    pub fn channel_dir(&self, channel: &str) -> Result<PathBuf, DatasetError> {
        if !is_safe_name(channel) {
            return Err(DatasetError::Invalid(format!(
                "bad channel name {channel:?}"
            )));
        }
        let dir = self.root.join("samples").join(channel);
        create_dir_all(&dir)?;
        Ok(dir)
    }

    /// Records the bytes written to `filename` (relative to the root) for the manifest. A camera
    /// image the caller wrote should be recorded from the bytes it produced, so that a file a
    /// second writer replaced later no longer matches; an image left unrecorded is hashed from
    /// disk by [`finish`](Self::finish).
    pub fn record_file(&mut self, filename: &str, entry: FileEntry) {
        self.files.insert(filename.to_string(), entry);
    }

    /// Whether [`finish`](Self::finish) checks that every camera image exists and writes the
    /// manifest (default true).
    pub fn set_check_images(&mut self, check: bool) {
        self.check_images = check;
    }

    /// Sets the train / val scene names written to `splits.json` (default:
    /// [`Splits::default_for`] over the scenes that are not opt scenes, i.e. the last ⌈15 %⌉ in
    /// name order are val, the others train). Checked at [`finish`](Self::finish): every name
    /// must be a scene, and no scene may be in two splits.
    pub fn set_splits(&mut self, train: Vec<String>, val: Vec<String>) {
        self.splits = Some((train, val));
    }

    /// Sets the opt scene names written to `splits.json` (default: none; `"opt"` is written
    /// either way). Unless [`set_splits`](Self::set_splits) names train and val, they are the
    /// default rule over the scenes that are not opt. Checked at [`finish`](Self::finish) as for
    /// train / val.
    pub fn set_opt_scenes(&mut self, opt: Vec<String>) {
        self.opt_scenes = opt;
    }

    /// Adds one scene: its tables, its map mask `maps/<scene>.png` (the PNG bytes `map_png`) and
    /// the empty `LIDAR_TOP` files. The scene is validated first (unique safe name, one camera
    /// frame per rig in every sample, safe relative unique image paths, finite poses with
    /// non-zero quaternions, valid intrinsics, positive box sizes, visibilities in [0, 1], one box
    /// per instance per sample, one class per instance, non-decreasing timestamps); a bad scene
    /// gives [`DatasetError::InvalidScene`] and changes nothing.
    pub fn add_scene(&mut self, scene: &SceneRecord, map_png: &[u8]) -> Result<(), DatasetError> {
        self.validate(scene)?;
        let invalid = |reason: String| DatasetError::InvalidScene {
            scene: scene.name.clone(),
            reason,
        };
        image::load_from_memory_with_format(map_png, image::ImageFormat::Png)
            .map_err(|e| invalid(format!("map_png is not a PNG image: {e}")))?;

        let name = &scene.name;
        let n = scene.samples.len();
        let scene_token = token(&format!("scene/{name}"));
        let log_token = token(&format!("log/{name}"));
        let sample_tokens: Vec<String> = (0..n)
            .map(|j| token(&format!("sample/{name}/{j}")))
            .collect();
        let link = |tokens: &[String], j: usize, forward: bool| -> String {
            match forward {
                true if j + 1 < tokens.len() => tokens[j + 1].clone(),
                false if j > 0 => tokens[j - 1].clone(),
                _ => String::new(),
            }
        };

        let mut t = Tables::default();
        t.log.push(Log {
            token: log_token.clone(),
            logfile: format!("bhu-{name}"),
            vehicle: "bhu-uav-swarm".into(),
            date_captured: date_from_unix_us(scene.samples[0].timestamp_us),
            location: scene.location.clone(),
        });
        let map_filename = format!("maps/{name}.png");
        t.map.push(Map {
            token: token(&format!("map/{name}")),
            log_tokens: vec![log_token.clone()],
            category: "semantic_prior".into(),
            filename: map_filename.clone(),
        });
        t.scene.push(Scene {
            token: scene_token.clone(),
            name: name.clone(),
            description: scene.description.clone(),
            log_token,
            nbr_samples: n as u32,
            first_sample_token: sample_tokens[0].clone(),
            last_sample_token: sample_tokens[n - 1].clone(),
        });
        for (j, s) in scene.samples.iter().enumerate() {
            t.sample.push(Sample {
                token: sample_tokens[j].clone(),
                timestamp: s.timestamp_us,
                scene_token: scene_token.clone(),
                next: link(&sample_tokens, j, true),
                prev: link(&sample_tokens, j, false),
            });
        }

        // Calibrated sensors: one per camera, one identity lidar.
        for rig in &scene.rigs {
            let k = rig.intrinsics.matrix();
            t.calibrated_sensor.push(CalibratedSensor {
                token: token(&format!("calibrated_sensor/{name}/{}", rig.channel)),
                sensor_token: token(&format!("sensor/{}", rig.channel)),
                translation: rig.sensor_to_body.translation,
                rotation: unit_quat(rig.sensor_to_body.rotation),
                camera_intrinsic: k.iter().map(|r| r.to_vec()).collect(),
            });
        }
        t.calibrated_sensor.push(CalibratedSensor {
            token: token(&format!("calibrated_sensor/{name}/{LIDAR_CHANNEL}")),
            sensor_token: token(&format!("sensor/{LIDAR_CHANNEL}")),
            translation: [0.0; 3],
            rotation: [1.0, 0.0, 0.0, 0.0],
            camera_intrinsic: Vec::new(),
        });

        // sample_data + ego_pose, channel by channel (prev / next chained per channel).
        let mut lidar_files = Vec::with_capacity(n);
        let channels: Vec<&str> = scene
            .rigs
            .iter()
            .map(|r| r.channel.as_str())
            .chain([LIDAR_CHANNEL])
            .collect();
        for (c, &channel) in channels.iter().enumerate() {
            let sd_tokens: Vec<String> = (0..n)
                .map(|j| token(&format!("sample_data/{name}/{channel}/{j}")))
                .collect();
            let cs_token = token(&format!("calibrated_sensor/{name}/{channel}"));
            for (j, s) in scene.samples.iter().enumerate() {
                let ego_token = token(&format!("ego_pose/{name}/{channel}/{j}"));
                let (pose, filename, fileformat, width, height) = if c < scene.rigs.len() {
                    let rig = &scene.rigs[c];
                    let cam = &s.cameras[c];
                    (
                        cam.body_to_world,
                        cam.filename.clone(),
                        "jpg",
                        rig.width,
                        rig.height,
                    )
                } else {
                    let f = format!(
                        "samples/{LIDAR_CHANNEL}/{name}__{LIDAR_CHANNEL}__{}.pcd.bin",
                        s.timestamp_us
                    );
                    lidar_files.push(f.clone());
                    (s.lidar_pose, f, "pcd", 0, 0)
                };
                t.ego_pose.push(EgoPose {
                    token: ego_token.clone(),
                    timestamp: s.timestamp_us,
                    rotation: unit_quat(pose.rotation),
                    translation: pose.translation,
                });
                t.sample_data.push(SampleData {
                    token: sd_tokens[j].clone(),
                    sample_token: sample_tokens[j].clone(),
                    ego_pose_token: ego_token,
                    calibrated_sensor_token: cs_token.clone(),
                    timestamp: s.timestamp_us,
                    fileformat: fileformat.into(),
                    is_key_frame: true,
                    height,
                    width,
                    filename,
                    prev: link(&sd_tokens, j, false),
                    next: link(&sd_tokens, j, true),
                });
            }
        }

        // Annotations and instances.
        let mut order: Vec<u32> = Vec::new();
        let mut appearances: HashMap<u32, Vec<usize>> = HashMap::new();
        for (j, s) in scene.samples.iter().enumerate() {
            for b in &s.boxes {
                appearances
                    .entry(b.instance)
                    .or_insert_with(|| {
                        order.push(b.instance);
                        Vec::new()
                    })
                    .push(j);
            }
        }
        let ann_token =
            |inst: u32, j: usize| token(&format!("sample_annotation/{name}/{inst}/{j}"));
        let inst_token = |inst: u32| token(&format!("instance/{name}/{inst}"));
        for (j, s) in scene.samples.iter().enumerate() {
            for b in &s.boxes {
                let seen = &appearances[&b.instance];
                let pos = seen.binary_search(&j).expect("appearance recorded");
                t.sample_annotation.push(SampleAnnotation {
                    token: ann_token(b.instance, j),
                    sample_token: sample_tokens[j].clone(),
                    instance_token: inst_token(b.instance),
                    visibility_token: visibility_level(b.visibility).to_string(),
                    attribute_tokens: vec![attribute_token(b.state)],
                    translation: b.center,
                    size: b.size,
                    rotation: yaw_quat(b.yaw),
                    prev: if pos > 0 {
                        ann_token(b.instance, seen[pos - 1])
                    } else {
                        String::new()
                    },
                    next: seen
                        .get(pos + 1)
                        .map(|&k| ann_token(b.instance, k))
                        .unwrap_or_default(),
                    num_lidar_pts: 0,
                    num_radar_pts: 0,
                });
            }
        }
        let mut class_of: HashMap<u32, VehicleClass> = HashMap::new();
        for s in &scene.samples {
            for b in &s.boxes {
                class_of.entry(b.instance).or_insert(b.class);
            }
        }
        for inst in order {
            let seen = &appearances[&inst];
            t.instance.push(Instance {
                token: inst_token(inst),
                category_token: category_token(class_of[&inst]),
                nbr_annotations: seen.len() as u32,
                first_annotation_token: ann_token(inst, seen[0]),
                last_annotation_token: ann_token(inst, seen[seen.len() - 1]),
            });
        }

        // Files: map mask and the empty virtual-lidar files.
        write_atomic(&self.root.join(&map_filename), map_png)?;
        self.files
            .insert(map_filename.clone(), FileEntry::of(map_png));
        for f in &lidar_files {
            write_atomic(&self.root.join(f), &[])?;
            self.files.insert(f.clone(), FileEntry::of(&[]));
        }

        // Commit.
        let tt = &mut self.tables;
        tt.log.append(&mut t.log);
        tt.map.append(&mut t.map);
        tt.scene.append(&mut t.scene);
        tt.sample.append(&mut t.sample);
        tt.calibrated_sensor.append(&mut t.calibrated_sensor);
        tt.ego_pose.append(&mut t.ego_pose);
        tt.sample_data.append(&mut t.sample_data);
        tt.sample_annotation.append(&mut t.sample_annotation);
        tt.instance.append(&mut t.instance);
        self.scene_names.push(name.clone());
        self.channels
            .extend(scene.rigs.iter().map(|r| r.channel.clone()));
        Ok(())
    }

    /// Writes the 13 tables to `root/<version>/<table>.json`, `root/splits.json` (keys
    /// `train`, `val`, `opt`) and, last, `root/<version>/manifest.json` (the size and SHA-256 of
    /// every file, see [`super::manifest`]), each atomically (temporary file + rename), and
    /// returns the table folder. Fails if no scene was added (the devkit needs a non-empty `map` table), if the
    /// splits name unknown scenes or overlap, or (unless disabled with
    /// [`set_check_images`](Self::set_check_images)) if a camera image is missing
    /// ([`DatasetError::MissingFile`] naming it).
    pub fn finish(mut self) -> Result<PathBuf, DatasetError> {
        if self.scene_names.is_empty() {
            return Err(DatasetError::Invalid(
                "no scene added: a nuScenes dataset needs at least one scene".into(),
            ));
        }
        if self.check_images {
            for sd in &self.tables.sample_data {
                if sd.fileformat == "jpg" {
                    let p = self.root.join(&sd.filename);
                    if !p.is_file() {
                        return Err(DatasetError::MissingFile {
                            path: p.display().to_string(),
                        });
                    }
                    if !self.files.contains_key(&sd.filename) {
                        let bytes = std::fs::read(&p).map_err(|e| DatasetError::io(&p, e))?;
                        self.files
                            .insert(sd.filename.clone(), FileEntry::of(&bytes));
                    }
                }
            }
        }
        let opt = std::mem::take(&mut self.opt_scenes);
        let splits = match self.splits.take() {
            Some((train, val)) => Splits { train, val, opt },
            None => {
                let rest: Vec<String> = self
                    .scene_names
                    .iter()
                    .filter(|n| !opt.contains(n))
                    .cloned()
                    .collect();
                Splits {
                    opt,
                    ..Splits::default_for(&rest)
                }
            }
        };
        splits.check(&self.scene_names)?;

        let mut channels: Vec<String> = self.channels.iter().cloned().collect();
        channels.sort_by(|a, b| natural_cmp(a, b));
        self.tables.sensor = channels
            .iter()
            .map(|c| (c.as_str(), "camera"))
            .chain([(LIDAR_CHANNEL, "lidar")])
            .map(|(c, m)| Sensor {
                token: token(&format!("sensor/{c}")),
                channel: c.into(),
                modality: m.into(),
            })
            .collect();
        self.tables.category = VehicleClass::ALL
            .iter()
            .map(|&c| Category {
                token: category_token(c),
                name: c.category_name().into(),
                description: format!("bhu vehicle class '{}'", c.short_name()),
                index: None,
            })
            .collect();
        self.tables.attribute = VehicleState::ALL
            .iter()
            .map(|&s| Attribute {
                token: attribute_token(s),
                name: s.attribute_name().into(),
                description: match s {
                    VehicleState::Moving => "Vehicle is moving.",
                    VehicleState::Stopped => "Vehicle, with a driver, is not moving.",
                    VehicleState::Parked => "Vehicle is stationary and has no driver.",
                }
                .into(),
            })
            .collect();
        self.tables.visibility = VISIBILITY_LEVELS
            .iter()
            .map(|&(t, l, d)| Visibility {
                token: t.into(),
                level: l.into(),
                description: d.into(),
            })
            .collect();

        let dir = self.root.join(&self.version);
        create_dir_all(&dir)?;
        for (name, bytes) in self.tables.to_json() {
            write_atomic(&dir.join(format!("{name}.json")), &bytes)?;
            self.files.insert(
                format!("{}/{name}.json", self.version),
                FileEntry::of(&bytes),
            );
        }
        let mut s = serde_json::to_vec_pretty(&splits).expect("splits serialise");
        s.push(b'\n');
        write_atomic(&self.root.join(super::SPLITS_FILE), &s)?;
        self.files
            .insert(super::SPLITS_FILE.to_string(), FileEntry::of(&s));
        if !self.check_images {
            // Unchecked files get no manifest, and an earlier one would now be wrong.
            let stale = dir.join(MANIFEST_FILE);
            if stale.is_file() {
                std::fs::remove_file(&stale).map_err(|e| DatasetError::io(&stale, e))?;
            }
        } else {
            // Last: a dataset whose manifest exists was written to the end.
            let manifest = Manifest {
                format: MANIFEST_FORMAT.to_string(),
                files: std::mem::take(&mut self.files),
            };
            let mut m = serde_json::to_vec_pretty(&manifest).expect("manifest serialises");
            m.push(b'\n');
            write_atomic(&dir.join(MANIFEST_FILE), &m)?;
        }
        Ok(dir)
    }

    fn validate(&self, scene: &SceneRecord) -> Result<(), DatasetError> {
        let bad = |reason: String| {
            Err(DatasetError::InvalidScene {
                scene: scene.name.clone(),
                reason,
            })
        };
        if !is_safe_name(&scene.name) {
            return bad("scene name must be non-empty letters, digits, '.', '-', '_'".into());
        }
        if self.scene_names.contains(&scene.name) {
            return bad("a scene of this name was already added".into());
        }
        if scene.location.is_empty() {
            return bad("empty location".into());
        }
        if scene.rigs.is_empty() {
            return bad("no camera in the rig".into());
        }
        if scene.samples.is_empty() {
            return bad("no sample".into());
        }
        if scene.samples.len() > u32::MAX as usize {
            return bad("too many samples".into());
        }
        let mut channels = HashSet::new();
        for rig in &scene.rigs {
            if !is_safe_name(&rig.channel) || rig.channel == LIDAR_CHANNEL {
                return bad(format!(
                    "bad camera channel name {:?} (letters, digits, '.', '-', '_'; not {LIDAR_CHANNEL})",
                    rig.channel
                ));
            }
            if !channels.insert(rig.channel.as_str()) {
                return bad(format!("camera channel {} appears twice", rig.channel));
            }
            if rig.width == 0 || rig.height == 0 {
                return bad(format!("camera {}: zero image size", rig.channel));
            }
            if rig.width > super::MAX_IMAGE_SIDE || rig.height > super::MAX_IMAGE_SIDE {
                return bad(format!(
                    "camera {}: image size {}×{} exceeds {} pixels per side (MAX_IMAGE_SIDE)",
                    rig.channel,
                    rig.width,
                    rig.height,
                    super::MAX_IMAGE_SIDE
                ));
            }
            let k = rig.intrinsics.matrix();
            if Intrinsics::from_matrix(&k).is_none() {
                return bad(format!(
                    "camera {}: intrinsics must be finite with positive focal lengths",
                    rig.channel
                ));
            }
            if !pose_ok(&rig.sensor_to_body) {
                return bad(format!(
                    "camera {}: sensor_to_body must be finite with a non-zero quaternion",
                    rig.channel
                ));
            }
        }
        let mut files = HashSet::new();
        let mut last_ts = 0u64;
        for (j, s) in scene.samples.iter().enumerate() {
            if j > 0 && s.timestamp_us < last_ts {
                return bad(format!(
                    "sample {j}: timestamp {} µs is before the previous sample's {last_ts} µs",
                    s.timestamp_us
                ));
            }
            last_ts = s.timestamp_us;
            if s.cameras.len() != scene.rigs.len() {
                return bad(format!(
                    "sample {j} has {} camera frames but the rig has {} cameras",
                    s.cameras.len(),
                    scene.rigs.len()
                ));
            }
            if !pose_ok(&s.lidar_pose) {
                return bad(format!(
                    "sample {j}: lidar_pose must be finite with a non-zero quaternion"
                ));
            }
            for (c, cam) in s.cameras.iter().enumerate() {
                let ch = &scene.rigs[c].channel;
                if !pose_ok(&cam.body_to_world) {
                    return bad(format!(
                        "sample {j}, camera {ch}: body_to_world must be finite with a non-zero quaternion"
                    ));
                }
                if !is_safe_relative_path(&cam.filename) {
                    return bad(format!(
                        "sample {j}, camera {ch}: image filename {:?} must be a relative path without '..'",
                        cam.filename
                    ));
                }
                if !files.insert(cam.filename.as_str()) {
                    return bad(format!(
                        "sample {j}, camera {ch}: image filename {} is used twice",
                        cam.filename
                    ));
                }
            }
            let mut seen = HashSet::new();
            for b in &s.boxes {
                if !seen.insert(b.instance) {
                    return bad(format!("sample {j}: instance {} has two boxes", b.instance));
                }
                let finite = b.center.iter().chain(&b.size).all(|x| x.is_finite())
                    && b.yaw.is_finite()
                    && b.visibility.is_finite();
                if !finite
                    || b.size.iter().any(|&x| x <= 0.0)
                    || !(0.0..=1.0).contains(&b.visibility)
                {
                    return bad(format!(
                        "sample {j}, instance {}: box needs finite centre / yaw, positive size, visibility in [0, 1]",
                        b.instance
                    ));
                }
            }
        }
        let mut class_of: HashMap<u32, VehicleClass> = HashMap::new();
        for (j, s) in scene.samples.iter().enumerate() {
            for b in &s.boxes {
                let c = *class_of.entry(b.instance).or_insert(b.class);
                if c != b.class {
                    return bad(format!(
                        "sample {j}: instance {} changes class from {} to {}",
                        b.instance,
                        c.category_name(),
                        b.class.category_name()
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The relative path of a camera image: `samples/<channel>/<scene>__<channel>__<timestamp_us>.jpg`
/// (same as [`NuScenesWriter::image_filename`]).
pub fn image_filename(scene_name: &str, channel: &str, timestamp_us: u64) -> String {
    format!("samples/{channel}/{scene_name}__{channel}__{timestamp_us}.jpg")
}

/// Token of a category record (`category/<name>`).
pub fn category_token(class: VehicleClass) -> String {
    token(&format!("category/{}", class.category_name()))
}

/// Token of an attribute record (`attribute/<name>`).
pub fn attribute_token(state: VehicleState) -> String {
    token(&format!("attribute/{}", state.attribute_name()))
}

fn pose_ok(p: &Pose) -> bool {
    let n: f64 = p.rotation.iter().map(|x| x * x).sum();
    p.translation
        .iter()
        .chain(&p.rotation)
        .all(|x| x.is_finite())
        && n > 1e-18
}

/// The quaternion scaled to unit norm (kept bit for bit when already unit to 1e-12).
fn unit_quat(q: [f64; 4]) -> [f64; 4] {
    let n = q.iter().map(|x| x * x).sum::<f64>().sqrt();
    if (n - 1.0).abs() <= 1e-12 {
        q
    } else {
        [q[0] / n, q[1] / n, q[2] / n, q[3] / n]
    }
}

fn is_safe_name(s: &str) -> bool {
    !s.is_empty()
        && !s.starts_with('.')
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
}

/// A relative path inside the dataset: no leading `/`, no `\`, no empty, `.` or `..` part.
pub(crate) fn is_safe_relative_path(s: &str) -> bool {
    !s.is_empty()
        && !s.starts_with('/')
        && !s.contains('\\')
        && s.split('/').all(|c| !c.is_empty() && c != "." && c != "..")
}

/// `YYYY-MM-DD` (UTC) of a Unix time in microseconds.
fn date_from_unix_us(ts: u64) -> String {
    // Howard Hinnant's civil_from_days.
    let z = (ts / 86_400_000_000) as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!("{y:04}-{m:02}-{d:02}")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates() {
        assert_eq!(date_from_unix_us(0), "1970-01-01");
        // 2018-07-18 03:12:10 UTC (a nuScenes timestamp).
        assert_eq!(date_from_unix_us(1_531_883_530_449_377), "2018-07-18");
        assert_eq!(date_from_unix_us(951_782_400_000_000), "2000-02-29");
    }

    #[test]
    fn names_and_paths() {
        assert!(is_safe_name("scene-0001") && !is_safe_name("a/b") && !is_safe_name(""));
        assert!(is_safe_relative_path("samples/UAV_1/x.jpg"));
        assert!(!is_safe_relative_path("/abs") && !is_safe_relative_path("a/../b"));
    }
}
