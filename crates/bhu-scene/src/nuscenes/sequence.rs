//! [`SequenceLoader`]: the network inputs of a sequence of samples, PowerBEV's `get_input_data`
//! for every frame: preprocessed images, updated intrinsics and camera → BEV extrinsics.
//!
//! Images are decoded and preprocessed in parallel (rayon) and the results do not depend on the
//! thread count (each image is computed on its own, results are placed by index). An LRU cache of
//! preprocessed images, keyed by file path, serves the 6 of 7 samples that consecutive
//! sequences share.

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::Arc;

use rayon::prelude::*;

use super::preprocess::{camera_to_bev_matrix, normalize_plane, Preprocess};
use super::reader::{Dataset, Sequence};
use super::DatasetError;

/// Default capacity of the image cache (preprocessed images).
pub const DEFAULT_CACHE_CAPACITY: usize = 64;

/// The inputs of one sequence: T frames × N cameras.
#[derive(Debug, Clone, PartialEq)]
pub struct SequenceInputs {
    /// Sample tokens, one per frame (T).
    pub sample_tokens: Vec<String>,
    /// Camera channels, one per camera (N).
    pub channels: Vec<String>,
    /// Image height H (`final_height`), pixels.
    pub height: usize,
    /// Image width W (`final_width`), pixels.
    pub width: usize,
    /// Preprocessed RGB images, u8, shape `[T, N, 3, H, W]` (CHW per image), row-major.
    pub images: Vec<u8>,
    /// Updated intrinsics K (3×3, pixels of the preprocessed image), `[T, N]` row-major
    /// (index t·N + n).
    pub intrinsics: Vec<[[f64; 3]; 3]>,
    /// Camera → BEV-frame extrinsics (homogeneous 4×4), `[T, N]` row-major; the BEV frame of
    /// frame t is that sample's yaw-only `LIDAR_TOP` ego pose.
    pub extrinsics: Vec<[[f64; 4]; 4]>,
}

impl SequenceInputs {
    /// Number of frames T.
    pub fn frames(&self) -> usize {
        self.sample_tokens.len()
    }

    /// Number of cameras N.
    pub fn cameras(&self) -> usize {
        self.channels.len()
    }

    /// The CHW image `[3, H, W]` of frame `t`, camera `n`.
    pub fn image(&self, t: usize, n: usize) -> &[u8] {
        let sz = 3 * self.height * self.width;
        let i = t * self.cameras() + n;
        &self.images[i * sz..(i + 1) * sz]
    }

    /// All images as f32 normalised with the ImageNet mean / std (torchvision `ToTensor` +
    /// `Normalize`), shape `[T, N, 3, H, W]`.
    pub fn normalized_images(&self) -> Vec<f32> {
        let mut out = vec![0f32; self.images.len()];
        let plane = (self.height * self.width).max(1);
        for (k, (dst, src)) in out
            .chunks_mut(plane)
            .zip(self.images.chunks(plane))
            .enumerate()
        {
            normalize_plane(src, dst, k % 3);
        }
        out
    }
}

/// Cache statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CacheStats {
    /// Images served from the cache.
    pub hits: u64,
    /// Images decoded.
    pub misses: u64,
}

/// Loads [`SequenceInputs`] from a [`Dataset`].
#[derive(Debug)]
pub struct SequenceLoader<'a> {
    dataset: &'a Dataset,
    preprocess: Preprocess,
    channels: Vec<String>,
    capacity: usize,
    cache: HashMap<PathBuf, (Arc<Vec<u8>>, u64)>,
    recency: BTreeMap<u64, PathBuf>,
    clock: u64,
    stats: CacheStats,
}

impl<'a> SequenceLoader<'a> {
    /// A loader with [`Preprocess::air_co_pred`], every camera channel of the dataset and a cache
    /// of [`DEFAULT_CACHE_CAPACITY`] images.
    pub fn new(dataset: &'a Dataset) -> SequenceLoader<'a> {
        SequenceLoader {
            dataset,
            preprocess: Preprocess::air_co_pred(),
            channels: dataset.camera_channels().to_vec(),
            capacity: DEFAULT_CACHE_CAPACITY,
            cache: HashMap::new(),
            recency: BTreeMap::new(),
            clock: 0,
            stats: CacheStats::default(),
        }
    }

    /// Uses other preprocessing parameters (clears the cache).
    pub fn with_preprocess(mut self, p: Preprocess) -> Result<SequenceLoader<'a>, DatasetError> {
        p.validate()?;
        self.preprocess = p;
        self.clear_cache();
        Ok(self)
    }

    /// Loads these channels, in this order (each must be a camera channel of the dataset).
    pub fn with_channels(mut self, channels: &[&str]) -> Result<SequenceLoader<'a>, DatasetError> {
        for c in channels {
            if !self.dataset.camera_channels().iter().any(|d| d == c) {
                return Err(DatasetError::Invalid(format!(
                    "channel {c} is not a camera channel of the dataset ({:?})",
                    self.dataset.camera_channels()
                )));
            }
        }
        self.channels = channels.iter().map(|c| c.to_string()).collect();
        Ok(self)
    }

    /// Sets the cache capacity in images (0 disables the cache).
    pub fn with_cache_capacity(mut self, capacity: usize) -> SequenceLoader<'a> {
        self.capacity = capacity;
        self.evict();
        self
    }

    /// The preprocessing parameters.
    pub fn preprocess(&self) -> &Preprocess {
        &self.preprocess
    }

    /// The loaded channels.
    pub fn channels(&self) -> &[String] {
        &self.channels
    }

    /// Hits and misses so far.
    pub fn cache_stats(&self) -> CacheStats {
        self.stats
    }

    /// Empties the cache.
    pub fn clear_cache(&mut self) {
        self.cache.clear();
        self.recency.clear();
    }

    /// Loads the inputs of a [`Sequence`].
    pub fn load_sequence(&mut self, seq: &Sequence) -> Result<SequenceInputs, DatasetError> {
        self.load(&seq.samples)
    }

    /// Loads the inputs of these samples (T = `sample_tokens.len()`), cameras in
    /// [`channels`](Self::channels) order. A missing or undecodable image, or one whose size
    /// differs from its sample_data, gives an error naming the file.
    pub fn load(&mut self, sample_tokens: &[String]) -> Result<SequenceInputs, DatasetError> {
        let p = self.preprocess;
        let n = self.channels.len();
        let mut jobs: Vec<(PathBuf, u32, u32)> = Vec::new();
        let mut intrinsics = Vec::with_capacity(sample_tokens.len() * n);
        let mut extrinsics = Vec::with_capacity(sample_tokens.len() * n);
        for tok in sample_tokens {
            let s = self.dataset.sample(tok)?;
            for ch in &self.channels {
                let cam = s.camera(ch).ok_or_else(|| DatasetError::MissingChannel {
                    sample: tok.clone(),
                    channel: ch.clone(),
                })?;
                intrinsics.push(
                    p.intrinsics(&cam.intrinsics, cam.width, cam.height)
                        .matrix(),
                );
                extrinsics.push(camera_to_bev_matrix(
                    &s.lidar_pose,
                    &cam.body_to_world,
                    &cam.sensor_to_body,
                ));
                jobs.push((self.dataset.path_of(&cam.filename), cam.width, cam.height));
            }
        }
        // Decode the distinct misses in parallel, in first-use order.
        let mut misses: Vec<&(PathBuf, u32, u32)> = Vec::new();
        let mut queued = std::collections::HashSet::new();
        for j in &jobs {
            if !self.cache.contains_key(&j.0) && queued.insert(&j.0) {
                misses.push(j);
            }
        }
        // Collect every result first so that the error reported is the first in order.
        let results: Vec<Result<Vec<u8>, DatasetError>> = misses
            .par_iter()
            .map(|(path, w, h)| load_image(path, *w, *h, &p))
            .collect();
        let decoded: Vec<Vec<u8>> = results.into_iter().collect::<Result<_, _>>()?;
        let fresh: HashMap<PathBuf, Arc<Vec<u8>>> = misses
            .iter()
            .map(|j| j.0.clone())
            .zip(decoded.into_iter().map(Arc::new))
            .collect();

        self.stats.misses += misses.len() as u64;
        self.stats.hits += (jobs.len() - misses.len()) as u64;
        // Take every image before touching the cache (touching may evict).
        let imgs: Vec<Arc<Vec<u8>>> = jobs
            .iter()
            .map(|(path, _, _)| match fresh.get(path) {
                Some(img) => img.clone(),
                None => self.cache[path].0.clone(),
            })
            .collect();
        let sz = 3 * p.final_width as usize * p.final_height as usize;
        let mut images = Vec::with_capacity(jobs.len() * sz);
        for ((path, _, _), img) in jobs.iter().zip(imgs) {
            images.extend_from_slice(&img);
            self.touch(path.clone(), img);
        }
        Ok(SequenceInputs {
            sample_tokens: sample_tokens.to_vec(),
            channels: self.channels.clone(),
            height: p.final_height as usize,
            width: p.final_width as usize,
            images,
            intrinsics,
            extrinsics,
        })
    }

    fn touch(&mut self, path: PathBuf, img: Arc<Vec<u8>>) {
        if self.capacity == 0 {
            return;
        }
        self.clock += 1;
        if let Some((_, old)) = self.cache.insert(path.clone(), (img, self.clock)) {
            self.recency.remove(&old);
        }
        self.recency.insert(self.clock, path);
        self.evict();
    }

    fn evict(&mut self) {
        while self.cache.len() > self.capacity {
            let Some((_, path)) = self.recency.pop_first() else {
                break;
            };
            self.cache.remove(&path);
        }
    }
}

/// Decodes one image file (format from its content), checks its size against its sample_data and
/// preprocesses it to CHW u8.
pub fn load_image(
    path: &std::path::Path,
    width: u32,
    height: u32,
    p: &Preprocess,
) -> Result<Vec<u8>, DatasetError> {
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    let (rgb, w, h) = decode_rgb(&bytes).map_err(|message| DatasetError::Image {
        path: path.display().to_string(),
        message: format!("cannot decode image: {message}"),
    })?;
    if w != width || h != height {
        return Err(DatasetError::Image {
            path: path.display().to_string(),
            message: format!("image is {w}×{h}, sample_data says {width}×{height}"),
        });
    }
    Ok(p.apply_chw(&rgb, width, height))
}

/// Decodes an image to interleaved RGB8 (`[height, width, 3]`): JPEG with `zune-jpeg` (SIMD
/// IDCT and colour conversion, about 1.7× the `image` crate's decoder), anything else (PNG, …)
/// with the `image` crate.
pub fn decode_rgb(bytes: &[u8]) -> Result<(Vec<u8>, u32, u32), String> {
    if bytes.starts_with(&[0xFF, 0xD8]) {
        // zune-jpeg 0.4 has debug assertions that malformed streams can trip (found by the
        // `image_decode` fuzz target; release builds saturate there instead). A panic, or any zune
        // error, falls back to the `image` crate's decoder, which reports a clean error.
        let zune = std::panic::catch_unwind(|| {
            use zune_core::colorspace::ColorSpace;
            use zune_core::options::DecoderOptions;
            let options = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB);
            let mut decoder = zune_jpeg::JpegDecoder::new_with_options(bytes, options);
            let pixels = decoder.decode().ok()?;
            let (w, h) = decoder.dimensions()?;
            (pixels.len() == w * h * 3).then_some((pixels, w as u32, h as u32))
        });
        if let Ok(Some(decoded)) = zune {
            return Ok(decoded);
        }
    }
    let img = image::load_from_memory(bytes)
        .map_err(|e| e.to_string())?
        .to_rgb8();
    let (w, h) = img.dimensions();
    Ok((img.into_raw(), w, h))
}

#[cfg(test)]
mod decode_tests {
    use super::decode_rgb;

    fn smooth(w: u32, h: u32) -> Vec<u8> {
        (0..h)
            .flat_map(|y| {
                (0..w).flat_map(move |x| {
                    [
                        (x * 255 / w) as u8,
                        (y * 255 / h) as u8,
                        ((x + y) % 256) as u8,
                    ]
                })
            })
            .collect()
    }

    #[test]
    fn jpeg_and_png_decode() {
        let (w, h) = (96, 64);
        let rgb = smooth(w, h);
        let jpeg = crate::dataset::encode_jpeg(&rgb, w, h, 95).unwrap();
        let (out, ow, oh) = decode_rgb(&jpeg).unwrap();
        assert_eq!((ow, oh), (w, h));
        let mad: f64 = out
            .iter()
            .zip(&rgb)
            .map(|(&a, &b)| (a as f64 - b as f64).abs())
            .sum::<f64>()
            / rgb.len() as f64;
        assert!(mad < 3.0, "mean abs error {mad}");
        let mut png = Vec::new();
        image::RgbImage::from_raw(w, h, rgb.clone())
            .unwrap()
            .write_to(
                &mut std::io::Cursor::new(&mut png),
                image::ImageOutputFormat::Png,
            )
            .unwrap();
        assert_eq!(decode_rgb(&png).unwrap(), (rgb, w, h));
    }

    #[test]
    fn broken_images_are_errors() {
        let rgb = smooth(32, 32);
        let jpeg = crate::dataset::encode_jpeg(&rgb, 32, 32, 90).unwrap();
        for cut in [2, 20, jpeg.len() / 2] {
            // Truncated data either decodes (padded) or is an error, never a panic.
            let _ = decode_rgb(&jpeg[..cut]);
        }
        assert!(decode_rgb(&[0xFF, 0xD8, 0x00]).is_err());
        assert!(decode_rgb(b"not an image").is_err());
    }
}
