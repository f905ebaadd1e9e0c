//! PowerBEV's input pipeline: image resize + crop, intrinsics update and camera → BEV extrinsics.
//!
//! PowerBEV (`powerbev/data.py`, `get_resizing_and_cropping_parameters` / `get_input_data`,
//! `powerbev/utils/geometry.py`, `resize_and_crop_image` / `update_intrinsics`) does, per camera:
//!
//! 1. resize the W×H image to (int(W·s), int(H·s)) with Pillow's `BILINEAR` filter;
//! 2. crop the box (left, top, left + 480, top + 224) with left = int(max(0, (W·s − 480) / 2)),
//!    top = `TOP_CROP`; Pillow fills the part of the box outside the image with zeros;
//! 3. K ← `update_intrinsics`: f_x·s, f_y·s, c_x·s − left, c_y·s − top (s is the configured
//!    scale, not the rounded size ratio);
//! 4. extrinsics = camera → "flat" lidar ego frame: BEV = the sample's `LIDAR_TOP` ego pose with
//!    its yaw only; camera → body → world → BEV.
//!
//! The resampler here is Pillow's (`libImaging/Resample.c`): a triangle filter whose support
//! grows with the reduction factor (antialiased), coefficients normalised per output pixel and
//! rounded to 22-bit fixed point, a horizontal pass then a vertical pass, each rounded to 8 bits.
//! It gives the same bytes as `PIL.Image.resize(size, BILINEAR)` followed by `crop` for the same
//! decoded pixels (a golden test holds Pillow 13's output; 1600×900 → 480×224 and upscaled
//! inputs were checked byte for byte against Pillow 13). `image::imageops::resize` with
//! `FilterType::Triangle` is the same kind of filter but rounds differently, so it is not used.
//!
//! The JPEG decoder is not libjpeg-turbo: on a noisy 1600×900 quality-90 JPEG, `image` 0.24
//! decoded 9 % of the values differently from Pillow 13 (at most ±3), and after this
//! preprocessing 10 % of the output values differed (at most ±2).

use crate::geometry::{quat_yaw, Intrinsics, Pose};

use super::DatasetError;

/// Resize-and-crop parameters of PowerBEV's image pipeline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Preprocess {
    /// Output width, pixels (PowerBEV `FINAL_DIM[1]`).
    pub final_width: u32,
    /// Output height, pixels (PowerBEV `FINAL_DIM[0]`).
    pub final_height: u32,
    /// Resize factor s (PowerBEV `RESIZE_SCALE`).
    pub resize_scale: f64,
    /// Rows cut at the top of the resized image (PowerBEV `TOP_CROP`).
    pub top_crop: u32,
}

impl Default for Preprocess {
    fn default() -> Preprocess {
        Preprocess::air_co_pred()
    }
}

impl Preprocess {
    /// PowerBEV's nuScenes / Air-Co-Pred setting: 1600×900 × 0.3 = 480×270, top 46 rows cut →
    /// 480×224.
    pub fn air_co_pred() -> Preprocess {
        Preprocess {
            final_width: 480,
            final_height: 224,
            resize_scale: 0.3,
            top_crop: 46,
        }
    }

    /// The setting for W×H originals with a 480×224 output: s = 480 / W, top_crop =
    /// max(0, ⌊H·s⌋ − 224), the resized height `resize_dims` gives, so the crop never runs past
    /// the image (1600×900 → 0.3, 46).
    pub fn for_original(width: u32, height: u32) -> Preprocess {
        let s = 480.0 / width.max(1) as f64;
        let top = ((height as f64 * s).floor() - 224.0).max(0.0);
        Preprocess {
            final_width: 480,
            final_height: 224,
            resize_scale: s,
            top_crop: top as u32,
        }
    }

    /// Checks the parameters (positive sizes, finite positive scale).
    pub fn validate(&self) -> Result<(), DatasetError> {
        if self.final_width == 0
            || self.final_height == 0
            || !(self.resize_scale.is_finite() && self.resize_scale > 0.0)
        {
            return Err(DatasetError::Invalid(format!(
                "preprocess: bad parameters {self:?} (sizes and scale must be positive)"
            )));
        }
        Ok(())
    }

    /// Resized size (int(W·s), int(H·s)) of a W×H image (at least 1×1).
    pub fn resize_dims(&self, width: u32, height: u32) -> (u32, u32) {
        let w = (width as f64 * self.resize_scale) as u32;
        let h = (height as f64 * self.resize_scale) as u32;
        (w.max(1), h.max(1))
    }

    /// Crop offsets (left, top) in the resized image of a W×H original:
    /// (int(max(0, (W·s − final_width) / 2)), top_crop).
    pub fn crop_offsets(&self, width: u32, height: u32) -> (u32, u32) {
        let (rw, _) = self.resize_dims(width, height);
        let left = ((rw as f64 - self.final_width as f64) / 2.0).max(0.0) as u32;
        (left, self.top_crop)
    }

    /// PowerBEV's `update_intrinsics` for a W×H original: scale by s, shift by the crop.
    pub fn intrinsics(&self, k: &Intrinsics, width: u32, height: u32) -> Intrinsics {
        let (left, top) = self.crop_offsets(width, height);
        let s = self.resize_scale;
        k.resized_cropped(s, s, left as f64, top as f64)
    }

    /// Resizes and crops an RGB image (HWC, `width`×`height`×3 bytes) to
    /// `final_height`×`final_width`×3 (HWC), zero outside the resized image.
    ///
    /// # Panics
    /// If `rgb.len() != width·height·3`.
    pub fn apply_hwc(&self, rgb: &[u8], width: u32, height: u32) -> Vec<u8> {
        assert_eq!(rgb.len(), width as usize * height as usize * 3);
        let (rw, rh) = self.resize_dims(width, height);
        let (left, top) = self.crop_offsets(width, height);
        resize_crop(
            rgb,
            (width as usize, height as usize),
            (rw as usize, rh as usize),
            (left as usize, top as usize),
            (self.final_width as usize, self.final_height as usize),
        )
    }

    /// As [`apply_hwc`](Self::apply_hwc), returned channel-first: `[3, final_height,
    /// final_width]` (CHW, R then G then B planes).
    pub fn apply_chw(&self, rgb: &[u8], width: u32, height: u32) -> Vec<u8> {
        hwc_to_chw(&self.apply_hwc(rgb, width, height))
    }

    /// As [`apply_hwc`](Self::apply_hwc) on an [`image::RgbImage`].
    pub fn apply_image(&self, img: &image::RgbImage) -> image::RgbImage {
        let out = self.apply_hwc(img.as_raw(), img.width(), img.height());
        image::RgbImage::from_raw(self.final_width, self.final_height, out)
            .expect("output size matches")
    }
}

/// Pillow's `Image.resize(out_wh, BILINEAR)` of an HWC RGB image (`in_wh` = (width, height)),
/// without cropping; returns HWC bytes.
///
/// # Panics
/// If `src.len() != width·height·3`.
pub fn resize_rgb(src: &[u8], in_wh: (u32, u32), out_wh: (u32, u32)) -> Vec<u8> {
    let (iw, ih) = (in_wh.0 as usize, in_wh.1 as usize);
    assert_eq!(src.len(), iw * ih * 3);
    let out = (out_wh.0 as usize, out_wh.1 as usize);
    resize_crop(src, (iw, ih), out, (0, 0), out)
}

/// HWC RGB bytes → CHW (3 planes).
pub fn hwc_to_chw(hwc: &[u8]) -> Vec<u8> {
    let n = hwc.len() / 3;
    let mut out = vec![0u8; n * 3];
    for (i, px) in hwc.chunks_exact(3).enumerate() {
        out[i] = px[0];
        out[n + i] = px[1];
        out[2 * n + i] = px[2];
    }
    out
}

/// ImageNet mean (RGB) of torchvision's `Normalize`, used by PowerBEV.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
/// ImageNet standard deviation (RGB).
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// CHW u8 RGB (3 planes) → f32 as torchvision `ToTensor` + `Normalize(IMAGENET_MEAN,
/// IMAGENET_STD)`: (v / 255 − mean_c) / std_c.
pub fn normalize_imagenet(chw: &[u8]) -> Vec<f32> {
    let n = (chw.len() / 3).max(1);
    let mut out = vec![0f32; chw.len()];
    for (c, (dst, src)) in out.chunks_mut(n).zip(chw.chunks(n)).enumerate() {
        normalize_plane(src, dst, c.min(2));
    }
    out
}

/// One plane of [`normalize_imagenet`]: dst = (src / 255 − mean_c) / std_c, computed in the
/// same order of f32 operations as torchvision so the values are identical.
pub fn normalize_plane(src: &[u8], dst: &mut [f32], channel: usize) {
    let (mean, std) = (IMAGENET_MEAN[channel], IMAGENET_STD[channel]);
    for (d, &v) in dst.iter_mut().zip(src) {
        *d = (v as f32 / 255.0 - mean) / std;
    }
}

/// BEV frame → world of a sample: the `LIDAR_TOP` ego pose with its yaw only (translation as
/// stored, including z), as PowerBEV's `lidar_to_world`.
pub fn bev_to_world(lidar_pose: &Pose) -> Pose {
    Pose::from_yaw(lidar_pose.translation, quat_yaw(lidar_pose.rotation))
}

/// Camera → BEV frame of the sample (PowerBEV `sensor_to_lidar`): BEV⁻¹ · body_to_world ·
/// sensor_to_body, BEV = [`bev_to_world`]`(lidar_pose)`. Computed on 4×4 matrices; see
/// [`camera_to_bev_matrix`] for the homogeneous form.
pub fn camera_to_bev(lidar_pose: &Pose, body_to_world: &Pose, sensor_to_body: &Pose) -> Pose {
    let m = camera_to_bev_matrix(lidar_pose, body_to_world, sensor_to_body);
    let r = [
        [m[0][0], m[0][1], m[0][2]],
        [m[1][0], m[1][1], m[1][2]],
        [m[2][0], m[2][1], m[2][2]],
    ];
    Pose::from_matrix(&r, [m[0][3], m[1][3], m[2][3]])
}

/// [`camera_to_bev`] as a row-major homogeneous 4×4 matrix (p_bev = M · [p_cam; 1]).
pub fn camera_to_bev_matrix(
    lidar_pose: &Pose,
    body_to_world: &Pose,
    sensor_to_body: &Pose,
) -> [[f64; 4]; 4] {
    let world_to_bev = rigid_inverse(&bev_to_world(lidar_pose).homogeneous());
    mat4_mul(
        &world_to_bev,
        &mat4_mul(&body_to_world.homogeneous(), &sensor_to_body.homogeneous()),
    )
}

fn mat4_mul(a: &[[f64; 4]; 4], b: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut c = [[0.0; 4]; 4];
    for (i, row) in c.iter_mut().enumerate() {
        for (j, x) in row.iter_mut().enumerate() {
            *x = (0..4).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    c
}

fn rigid_inverse(m: &[[f64; 4]; 4]) -> [[f64; 4]; 4] {
    let mut out = [[0.0; 4]; 4];
    for i in 0..3 {
        for j in 0..3 {
            out[i][j] = m[j][i];
        }
        out[i][3] = -(0..3).map(|k| m[k][i] * m[k][3]).sum::<f64>();
    }
    out[3][3] = 1.0;
    out
}

// ---------------------------------------------------------------------------------------------
// Pillow's BILINEAR resampler (libImaging/Resample.c), 8-bit RGB.

const PRECISION_BITS: u32 = 32 - 8 - 2;

/// Per output pixel: first input index, tap count, and fixed-point weights (`ksize` each).
struct Coeffs {
    ksize: usize,
    bounds: Vec<(usize, usize)>,
    k: Vec<i32>,
}

/// Pillow's `precompute_coeffs` + `normalize_coeffs_8bpc` for the triangle filter (support 1).
fn precompute_coeffs(in_size: usize, out_size: usize) -> Coeffs {
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = filterscale;
    let ksize = support.ceil() as usize * 2 + 1;
    let mut bounds = Vec::with_capacity(out_size);
    let mut k = vec![0i32; out_size * ksize];
    let mut w = vec![0f64; ksize];
    for xx in 0..out_size {
        let center = (xx as f64 + 0.5) * scale;
        let ss = 1.0 / filterscale;
        // C's (int) truncates toward zero; both bounds are then clipped.
        let xmin = ((center - support + 0.5) as i64).max(0) as usize;
        let xmax = ((center + support + 0.5) as i64).min(in_size as i64) as usize;
        let n = xmax.saturating_sub(xmin).min(ksize);
        let mut ww = 0.0;
        for (x, wx) in w.iter_mut().enumerate().take(n) {
            let t = ((x + xmin) as f64 - center + 0.5) * ss;
            let t = t.abs();
            *wx = if t < 1.0 { 1.0 - t } else { 0.0 };
            ww += *wx;
        }
        for x in 0..n {
            let v = if ww != 0.0 { w[x] / ww } else { w[x] };
            let f = v * (1u32 << PRECISION_BITS) as f64;
            k[xx * ksize + x] = if v < 0.0 {
                (-0.5 + f) as i32
            } else {
                (0.5 + f) as i32
            };
        }
        bounds.push((xmin, n));
    }
    Coeffs { ksize, bounds, k }
}

#[inline]
fn clip8(v: i32) -> u8 {
    (v >> PRECISION_BITS).clamp(0, 255) as u8
}

/// Resizes `src` (HWC RGB, `in_wh`) to `resized_wh` with Pillow's BILINEAR and returns the
/// `out_wh` window at `crop_lt` of the resized image (zeros outside it). Only the needed rows and
/// columns are computed; each output pixel equals Pillow's.
fn resize_crop(
    src: &[u8],
    in_wh: (usize, usize),
    resized_wh: (usize, usize),
    crop_lt: (usize, usize),
    out_wh: (usize, usize),
) -> Vec<u8> {
    let (iw, ih) = in_wh;
    let (rw, rh) = resized_wh;
    let (left, top) = crop_lt;
    let (ow, oh) = out_wh;
    let mut out = vec![0u8; ow * oh * 3];
    // Window of the resized image that lands in the output.
    let x0 = left.min(rw);
    let x1 = (left + ow).min(rw);
    let y0 = top.min(rh);
    let y1 = (top + oh).min(rh);
    if x0 >= x1 || y0 >= y1 {
        return out;
    }
    let need_h = rw != iw;
    let need_v = rh != ih;
    let ch = precompute_coeffs(iw, rw);
    let cv = precompute_coeffs(ih, rh);
    // Source rows needed by the output rows.
    let (r0, r1) = if need_v {
        let first = (y0..y1).map(|y| cv.bounds[y].0).min().unwrap_or(0);
        let last = (y0..y1)
            .map(|y| cv.bounds[y].0 + cv.bounds[y].1)
            .max()
            .unwrap_or(0);
        (first, last)
    } else {
        (y0, y1)
    };
    let cols = x1 - x0;
    // Horizontal pass over rows r0..r1, columns x0..x1 of the resized width.
    let mut tmp = vec![0u8; (r1 - r0) * cols * 3];
    for (ty, y) in (r0..r1).enumerate() {
        let row = &src[y * iw * 3..(y + 1) * iw * 3];
        let trow = &mut tmp[ty * cols * 3..(ty + 1) * cols * 3];
        if !need_h {
            trow.copy_from_slice(&row[x0 * 3..x1 * 3]);
            continue;
        }
        for (tx, xx) in (x0..x1).enumerate() {
            let (xmin, n) = ch.bounds[xx];
            let k = &ch.k[xx * ch.ksize..xx * ch.ksize + n];
            let init = 1i32 << (PRECISION_BITS - 1);
            let (mut s0, mut s1, mut s2) = (init, init, init);
            for (x, &kx) in k.iter().enumerate() {
                let p = &row[(xmin + x) * 3..(xmin + x) * 3 + 3];
                s0 += p[0] as i32 * kx;
                s1 += p[1] as i32 * kx;
                s2 += p[2] as i32 * kx;
            }
            trow[tx * 3] = clip8(s0);
            trow[tx * 3 + 1] = clip8(s1);
            trow[tx * 3 + 2] = clip8(s2);
        }
    }
    // Vertical pass for output rows y0..y1.
    let out_x = x0 - left;
    for yy in y0..y1 {
        let orow = &mut out[(yy - top) * ow * 3..(yy - top + 1) * ow * 3];
        let dst = &mut orow[out_x * 3..(out_x + cols) * 3];
        if !need_v {
            dst.copy_from_slice(&tmp[(yy - r0) * cols * 3..(yy - r0 + 1) * cols * 3]);
            continue;
        }
        let (ymin, n) = cv.bounds[yy];
        let k = &cv.k[yy * cv.ksize..yy * cv.ksize + n];
        let init = 1i32 << (PRECISION_BITS - 1);
        let mut acc = vec![init; cols * 3];
        for (y, &ky) in k.iter().enumerate() {
            let trow = &tmp[(ymin + y - r0) * cols * 3..(ymin + y - r0 + 1) * cols * 3];
            for (a, &p) in acc.iter_mut().zip(trow) {
                *a += p as i32 * ky;
            }
        }
        for (d, &a) in dst.iter_mut().zip(&acc) {
            *d = clip8(a);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn coefficients_sum_to_one() {
        for &(i, o) in &[(1600, 480), (900, 270), (160, 480), (7, 3), (5, 5)] {
            let c = precompute_coeffs(i, o);
            for x in 0..o {
                let (_, n) = c.bounds[x];
                let s: i64 = c.k[x * c.ksize..x * c.ksize + n]
                    .iter()
                    .map(|&v| v as i64)
                    .sum();
                assert!(
                    (s - (1 << PRECISION_BITS)).abs() <= n as i64,
                    "{i}->{o} at {x}: {s}"
                );
            }
        }
    }

    #[test]
    fn constant_image_stays_constant() {
        let (w, h) = (37, 23);
        let src: Vec<u8> = (0..w * h).flat_map(|_| [10u8, 128, 250]).collect();
        let p = Preprocess {
            final_width: 20,
            final_height: 9,
            resize_scale: 0.5,
            top_crop: 1,
        };
        let out = p.apply_hwc(&src, w as u32, h as u32);
        // Resized 18×11: columns 18, 19 and rows ≥ 10 are padding.
        for y in 0..9 {
            for x in 0..20 {
                let px = &out[(y * 20 + x) * 3..(y * 20 + x) * 3 + 3];
                if x < 18 && y + 1 < 11 {
                    assert_eq!(px, [10, 128, 250], "({x}, {y})");
                } else {
                    assert_eq!(px, [0, 0, 0], "({x}, {y})");
                }
            }
        }
    }
}
