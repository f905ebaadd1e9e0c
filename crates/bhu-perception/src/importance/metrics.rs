//! How well an importance map serves the vehicles (framework-free): the Top-K selection at κ
//! under a score, its vehicle-pixel recall, and the error of the receiver's Gaussian
//! reconstruction inside the vehicle mask and over the whole image.

use bhu_sparse::image::Image;
use bhu_sparse::importance::ImportanceMap;
use bhu_sparse::recon::{reconstruct, ReconParams};
use bhu_sparse::score::{scores, ScoreKind};
use bhu_sparse::select::select_top_k;
use bhu_sparse::SparseError;
use serde::Serialize;

/// Sums over frames (add them with [`SelectionStats::add`]); ratios are pooled over pixels.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct SelectionStats {
    /// Frames summed.
    pub frames: u64,
    /// Pixels of the frames.
    pub pixels: u64,
    /// Selected pixels.
    pub selected: u64,
    /// Vehicle pixels (mask ≠ 0).
    pub vehicle_pixels: u64,
    /// Selected vehicle pixels.
    pub selected_vehicle: u64,
    /// Σ squared error of the reconstruction over the vehicle pixels (all channels).
    pub sq_err_vehicle: f64,
    /// Σ squared error over every pixel (all channels).
    pub sq_err_all: f64,
    /// Channels of the images.
    pub channels: u64,
}

impl SelectionStats {
    /// Accumulates another frame's (or set's) sums.
    pub fn add(&mut self, o: &SelectionStats) {
        self.frames += o.frames;
        self.pixels += o.pixels;
        self.selected += o.selected;
        self.vehicle_pixels += o.vehicle_pixels;
        self.selected_vehicle += o.selected_vehicle;
        self.sq_err_vehicle += o.sq_err_vehicle;
        self.sq_err_all += o.sq_err_all;
        self.channels = self.channels.max(o.channels);
    }

    /// Selected vehicle pixels / vehicle pixels (NaN without vehicles).
    pub fn vehicle_recall(&self) -> f64 {
        self.selected_vehicle as f64 / self.vehicle_pixels as f64
    }

    /// Vehicle pixels among the selected ones.
    pub fn vehicle_precision(&self) -> f64 {
        self.selected_vehicle as f64 / self.selected as f64
    }

    /// PSNR (peak 1) of the reconstruction over the vehicle pixels, pooled MSE (∞ if exact,
    /// NaN without vehicles).
    pub fn psnr_vehicle_db(&self) -> f64 {
        psnr(
            self.sq_err_vehicle,
            (self.vehicle_pixels * self.channels) as f64,
        )
    }

    /// PSNR (peak 1) of the reconstruction over every pixel, pooled MSE.
    pub fn psnr_all_db(&self) -> f64 {
        psnr(self.sq_err_all, (self.pixels * self.channels) as f64)
    }
}

fn psnr(sq_err: f64, n: f64) -> f64 {
    if n == 0.0 {
        return f64::NAN;
    }
    let mse = sq_err / n;
    if mse == 0.0 {
        f64::INFINITY
    } else {
        -10.0 * mse.log10()
    }
}

/// One frame: select ⌊κ·H·W⌋ pixels by `score` of `map`, reconstruct the image from them with
/// `recon` (bhu-sparse's receiver), and compare with `image` (values in [0, 1]) and `vehicle`
/// (`[H·W]`, nonzero = vehicle).
pub fn selection_stats(
    image: &Image,
    map: &ImportanceMap,
    vehicle: &[u8],
    kappa: f64,
    score: ScoreKind,
    recon: &ReconParams,
) -> Result<SelectionStats, SparseError> {
    let n = image.pixels();
    if map.height != image.height || map.width != image.width || vehicle.len() != n {
        return Err(SparseError::Shape(format!(
            "image {}×{}, map {}×{}, mask of {} pixels",
            image.height,
            image.width,
            map.height,
            map.width,
            vehicle.len()
        )));
    }
    let idx = select_top_k(&scores(map, score), kappa)?;
    let mut mask = vec![0u8; n];
    for &p in &idx {
        mask[p as usize] = 1;
    }
    let mut sparse = image.clone();
    for c in 0..image.channels {
        for (v, &m) in sparse.plane_mut(c).iter_mut().zip(&mask) {
            if m == 0 {
                *v = 0.0;
            }
        }
    }
    let rec = reconstruct(&sparse, &mask, recon)?;
    let (mut sq_v, mut sq_all) = (0.0, 0.0);
    for c in 0..image.channels {
        for ((a, b), &veh) in rec.plane(c).iter().zip(image.plane(c)).zip(vehicle) {
            let e = ((a - b) as f64).powi(2);
            sq_all += e;
            if veh != 0 {
                sq_v += e;
            }
        }
    }
    Ok(SelectionStats {
        frames: 1,
        pixels: n as u64,
        selected: idx.len() as u64,
        vehicle_pixels: vehicle.iter().filter(|&&v| v != 0).count() as u64,
        selected_vehicle: idx.iter().filter(|&&p| vehicle[p as usize] != 0).count() as u64,
        sq_err_vehicle: sq_v,
        sq_err_all: sq_all,
        channels: image.channels as u64,
    })
}

/// A CHW u8 image as a [0, 1] [`Image`] (v / 255, the uplink's convention).
pub fn image_from_chw(chw: &[u8], h: usize, w: usize) -> Result<Image, SparseError> {
    Image::new(3, h, w, chw.iter().map(|&v| v as f32 / 255.0).collect())
}
