//! The camera frames φ_RGB trains and is evaluated on, and their loading (framework-free).

use bhu_scene::nuscenes::sequence::load_image;
use bhu_scene::nuscenes::{Dataset, DatasetError, Preprocess, Split};

use super::target::vehicle_mask;

/// Side of the preprocessed images (PowerBEV's 224 × 480).
pub const IMAGE_HEIGHT: usize = 224;
/// Width of the preprocessed images.
pub const IMAGE_WIDTH: usize = 480;

/// One camera key frame of a sample.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FrameRef {
    /// Index of the sample in [`Dataset::samples`].
    pub sample: usize,
    /// Index of the camera in the sample's `cameras`.
    pub camera: usize,
    /// Its `sample_data` token (names exported maps).
    pub sample_data_token: String,
}

/// A loaded frame: the preprocessed image and its vehicle mask.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// `[3, 224, 480]` RGB planes, u8.
    pub image_chw: Vec<u8>,
    /// `[224, 480]`, 1 = vehicle.
    pub mask: Vec<u8>,
}

/// Every camera frame of the split's samples, in sample then camera order.
pub fn frames(dataset: &Dataset, split: Split) -> Vec<FrameRef> {
    let mut out = Vec::new();
    for (i, s) in dataset.samples().iter().enumerate() {
        if !dataset.splits().contains(split, &s.scene_name) {
            continue;
        }
        for (c, cam) in s.cameras.iter().enumerate() {
            out.push(FrameRef {
                sample: i,
                camera: c,
                sample_data_token: cam.sample_data_token.clone(),
            });
        }
    }
    out
}

/// At most `max` of `items` (0 = all), spread evenly over the list (first one kept).
pub fn spread<T: Clone>(items: &[T], max: usize) -> Vec<T> {
    if max == 0 || items.len() <= max {
        return items.to_vec();
    }
    (0..max)
        .map(|i| items[i * items.len() / max].clone())
        .collect()
}

/// The 224 × 480 image of a frame (`Preprocess::for_original` of its size) and its vehicle mask.
pub fn load_frame(dataset: &Dataset, f: &FrameRef) -> Result<Frame, DatasetError> {
    let sample = dataset
        .samples()
        .get(f.sample)
        .ok_or_else(|| DatasetError::Invalid(format!("sample index {} out of range", f.sample)))?;
    let cam = sample.cameras.get(f.camera).ok_or_else(|| {
        DatasetError::Invalid(format!(
            "camera index {} out of range in sample {}",
            f.camera, sample.token
        ))
    })?;
    let p = preprocess_for(cam.width, cam.height);
    let image_chw = load_image(&dataset.path_of(&cam.filename), cam.width, cam.height, &p)?;
    Ok(Frame {
        image_chw,
        mask: vehicle_mask(sample, cam, &p),
    })
}

/// The preprocessing of a `width × height` original to 224 × 480.
pub fn preprocess_for(width: u32, height: u32) -> Preprocess {
    let p = Preprocess::for_original(width, height);
    debug_assert_eq!(
        (p.final_height as usize, p.final_width as usize),
        (IMAGE_HEIGHT, IMAGE_WIDTH)
    );
    p
}
