//! Framework-free lift geometry (plain f64): where every (feature pixel, bin) of a camera lands
//! in the BEV grid (paper eqs. `3D ray`, `extrinsic`, `BEV project`).
//!
//! A feature pixel (row r, col c) of a map at stride s stands for the centre of its s×s block of
//! the image: u = s·c + (s−1)/2, v = s·r + (s−1)/2 (OpenCV convention: image pixel (c, r) has its
//! centre at (u, v) = (c, r)). Its ray in camera coordinates is K⁻¹[u, v, 1]ᵀ.

use super::LiftError;
use bhu_scene::targets::BevGrid;
use serde::{Deserialize, Serialize};

/// The discrete bins along each pixel's ray.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum LiftBins {
    /// DHD's ground prior: bin d is the height h_d = h_min + (d + ½)·Δh, Δh = (h_max − h_min)/D,
    /// above the BEV ground plane; the point is where the pixel's ray crosses z = h_d in the BEV
    /// frame (valid only in front of the camera). Default: 0…5 m, 100 bins.
    Ground {
        /// Lowest height, metres. Default 0.
        height_min_m: f64,
        /// Highest height, metres. Default 5.
        height_max_m: f64,
        /// Number of bins D. Default 100.
        bins: usize,
    },
    /// Lift-Splat-Shoot: bin d is the depth z_d = z_min + (d + ½)·Δz along the optical axis; the
    /// point is E·(K⁻¹[u, v, 1]ᵀ·z_d).
    Depth {
        /// Smallest depth, metres.
        depth_min_m: f64,
        /// Largest depth, metres.
        depth_max_m: f64,
        /// Number of bins D.
        bins: usize,
    },
}

impl Default for LiftBins {
    fn default() -> Self {
        LiftBins::Ground {
            height_min_m: 0.0,
            height_max_m: 5.0,
            bins: 100,
        }
    }
}

impl LiftBins {
    /// Number of bins D.
    pub fn bins(&self) -> usize {
        match *self {
            LiftBins::Ground { bins, .. } | LiftBins::Depth { bins, .. } => bins,
        }
    }

    /// `(min, max)` of the binned quantity, metres.
    fn range_m(&self) -> (f64, f64) {
        match *self {
            LiftBins::Ground {
                height_min_m,
                height_max_m,
                ..
            } => (height_min_m, height_max_m),
            LiftBins::Depth {
                depth_min_m,
                depth_max_m,
                ..
            } => (depth_min_m, depth_max_m),
        }
    }

    /// Centre of bin `d` (height or depth), metres.
    pub fn center_m(&self, d: usize) -> f64 {
        let (lo, hi) = self.range_m();
        lo + (d as f64 + 0.5) * (hi - lo) / self.bins() as f64
    }

    /// Checks that the bins are non-empty, finite and increasing (depths positive).
    pub fn validate(&self) -> Result<(), LiftError> {
        let (lo, hi) = self.range_m();
        if self.bins() == 0 {
            return Err(LiftError::Invalid("lift bins must be at least 1".into()));
        }
        if !(lo.is_finite() && hi.is_finite() && lo < hi) {
            return Err(LiftError::Invalid(format!(
                "lift bin range must be finite and increasing, got [{lo}, {hi}]"
            )));
        }
        if matches!(self, LiftBins::Depth { .. }) && lo <= 0.0 {
            return Err(LiftError::Invalid(format!(
                "depth bins must start in front of the camera (> 0 m), got {lo}"
            )));
        }
        Ok(())
    }
}

/// One (feature pixel, bin) that lands inside the grid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LiftEntry {
    /// Feature pixel r·w + c.
    pub pixel: u32,
    /// Bin d.
    pub bin: u32,
    /// BEV cell row·cols + col.
    pub cell: u32,
}

/// The in-grid (pixel, bin) entries of one camera, in pixel-major, bin-minor order.
#[derive(Clone, Debug, PartialEq)]
pub struct LiftPlan {
    /// Feature map height h.
    pub feat_h: usize,
    /// Feature map width w.
    pub feat_w: usize,
    /// Stride of the feature map in image pixels.
    pub stride: usize,
    /// Bins D.
    pub bins: usize,
    /// The BEV grid the cells index.
    pub grid: BevGrid,
    /// Entries inside the grid and the z bounds.
    pub entries: Vec<LiftEntry>,
}

/// Image coordinates (u, v) of feature pixel (row, col) at `stride`: the centre of its block.
pub fn feature_pixel_uv(row: usize, col: usize, stride: usize) -> (f64, f64) {
    let half = (stride as f64 - 1.0) / 2.0;
    ((stride * col) as f64 + half, (stride * row) as f64 + half)
}

/// Inverse of a 3×3 matrix (adjugate / determinant); `None` if singular or not finite.
pub fn invert3(m: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let c =
        |r0: usize, c0: usize, r1: usize, c1: usize| m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0];
    let cof = [
        [c(1, 1, 2, 2), -c(1, 0, 2, 2), c(1, 0, 2, 1)],
        [-c(0, 1, 2, 2), c(0, 0, 2, 2), -c(0, 0, 2, 1)],
        [c(0, 1, 1, 2), -c(0, 0, 1, 2), c(0, 0, 1, 1)],
    ];
    let det = m[0][0] * cof[0][0] + m[0][1] * cof[0][1] + m[0][2] * cof[0][2];
    let scale = m.iter().flatten().fold(0.0f64, |a, v| a.max(v.abs()));
    if !det.is_finite() || det.abs() <= 1e-12 * scale.powi(3) {
        return None;
    }
    let mut inv = [[0.0; 3]; 3];
    for (i, row) in inv.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = cof[j][i] / det; // adjugate = cofactor transpose
        }
    }
    Some(inv)
}

/// The BEV cell `row·cols + col` of a point (x, y), or `None` outside the grid (eq. `BEV
/// project`: row = ⌊(x − x_min)/res⌋, col = ⌊(y − y_min)/res⌋).
pub fn bev_cell(grid: &BevGrid, x: f64, y: f64) -> Option<usize> {
    let fr = ((x - grid.x_min) / grid.resolution_m).floor();
    let fc = ((y - grid.y_min) / grid.resolution_m).floor();
    if !(fr >= 0.0 && fc >= 0.0 && fr < grid.rows as f64 && fc < grid.cols as f64) {
        return None; // also rejects NaN
    }
    Some(fr as usize * grid.cols + fc as usize)
}

/// The 3-D BEV-frame point of feature pixel (row, col) in bin `d`, or `None` where the bin has no
/// point (a ground bin behind the camera or on a ray parallel to the plane).
#[allow(clippy::too_many_arguments)]
pub fn lift_point(
    k_inv: &[[f64; 3]; 3],
    cam_to_bev: &[[f64; 4]; 4],
    row: usize,
    col: usize,
    stride: usize,
    bins: &LiftBins,
    d: usize,
) -> Option<[f64; 3]> {
    let (u, v) = feature_pixel_uv(row, col, stride);
    let ray_cam: [f64; 3] =
        std::array::from_fn(|i| k_inv[i][0] * u + k_inv[i][1] * v + k_inv[i][2]);
    let e = cam_to_bev;
    let origin = [e[0][3], e[1][3], e[2][3]];
    let dir: [f64; 3] =
        std::array::from_fn(|i| e[i][0] * ray_cam[0] + e[i][1] * ray_cam[1] + e[i][2] * ray_cam[2]);
    let s = match bins {
        LiftBins::Ground { .. } => {
            let h = bins.center_m(d);
            let s = (h - origin[2]) / dir[2];
            if !(s.is_finite() && s > 0.0) {
                return None;
            }
            s
        }
        LiftBins::Depth { .. } => bins.center_m(d),
    };
    let mut p: [f64; 3] = std::array::from_fn(|i| origin[i] + s * dir[i]);
    if let LiftBins::Ground { .. } = bins {
        p[2] = bins.center_m(d); // exactly on its plane (no rounding drift)
    }
    Some(p)
}

/// Every (feature pixel, bin) of one camera whose point falls inside `grid` and inside
/// `z_bounds_m` = [z_min, z_max] (BEV frame), with its cell (eq. `BEV project`).
///
/// `k`: intrinsics of the full-resolution image (pixels); `cam_to_bev`: camera (x right, y down,
/// z forward) → BEV frame; the feature map is `feat_h × feat_w` at `stride` image pixels.
///
/// `k` is the matrix 𝕂 = [[f_x, 0, i_c], [0, f_y, j_c], [0, 0, 1]] of eq. `intrinsic`, inverted
/// here by [`invert3`] (any invertible 3×3, equal to the closed-form 𝕂⁻¹ of eq. `3D ray` for
/// that shape). Difference: the paper's 𝕂 is that of the feature map; bhu keeps the image's 𝕂
/// and maps each feature pixel to the centre of its stride × stride block ([`feature_pixel_uv`]).
#[allow(clippy::too_many_arguments)]
pub fn lift_plan(
    k: &[[f64; 3]; 3],
    cam_to_bev: &[[f64; 4]; 4],
    feat_h: usize,
    feat_w: usize,
    stride: usize,
    bins: &LiftBins,
    grid: &BevGrid,
    z_bounds_m: (f64, f64),
) -> Result<LiftPlan, LiftError> {
    bins.validate()?;
    if feat_h == 0 || feat_w == 0 || stride == 0 {
        return Err(LiftError::Invalid(format!(
            "feature map {feat_h}×{feat_w} at stride {stride} is empty"
        )));
    }
    feat_h
        .checked_mul(feat_w)
        .filter(|&p| p <= u32::MAX as usize)
        .ok_or_else(|| LiftError::Invalid("feature map too large".into()))?;
    let cells = grid.rows.saturating_mul(grid.cols);
    if grid.rows == 0 || grid.cols == 0 || cells > u32::MAX as usize {
        return Err(LiftError::Invalid(format!(
            "BEV grid {}×{} is empty or too large",
            grid.rows, grid.cols
        )));
    }
    if !(grid.resolution_m.is_finite() && grid.resolution_m > 0.0) {
        return Err(LiftError::Invalid(format!(
            "BEV resolution must be positive, got {}",
            grid.resolution_m
        )));
    }
    let (z_lo, z_hi) = z_bounds_m;
    if z_lo.is_nan() || z_hi.is_nan() || z_lo > z_hi {
        return Err(LiftError::Invalid(format!(
            "z bounds [{z_lo}, {z_hi}] are not increasing"
        )));
    }
    if !cam_to_bev.iter().flatten().all(|v| v.is_finite()) {
        return Err(LiftError::Invalid("extrinsics are not finite".into()));
    }
    let k_inv = invert3(k).ok_or_else(|| LiftError::Invalid("intrinsics are singular".into()))?;
    let d_len = bins.bins();
    let mut entries = Vec::new();
    for row in 0..feat_h {
        for col in 0..feat_w {
            for d in 0..d_len {
                let Some(p) = lift_point(&k_inv, cam_to_bev, row, col, stride, bins, d) else {
                    continue;
                };
                if !(p[2] >= z_lo && p[2] <= z_hi) {
                    continue;
                }
                if let Some(cell) = bev_cell(grid, p[0], p[1]) {
                    entries.push(LiftEntry {
                        pixel: (row * feat_w + col) as u32,
                        bin: d as u32,
                        cell: cell as u32,
                    });
                }
            }
        }
    }
    Ok(LiftPlan {
        feat_h,
        feat_w,
        stride,
        bins: d_len,
        grid: *grid,
        entries,
    })
}
