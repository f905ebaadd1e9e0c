//! Importance maps S_u ∈ R^{H×W} (one value per pixel; larger = more informative).

use crate::image::Image;
use crate::SparseError;
use rand::{Rng, SeedableRng};

/// A per-pixel importance map, row-major `[H][W]`, f64.
#[derive(Clone, Debug, PartialEq)]
pub struct ImportanceMap {
    pub height: usize,
    pub width: usize,
    pub data: Vec<f64>,
}

impl ImportanceMap {
    pub fn new(height: usize, width: usize, data: Vec<f64>) -> Result<Self, SparseError> {
        if height == 0 || width == 0 || data.len() != height * width {
            return Err(SparseError::Shape(format!(
                "importance map {height}×{width} with {} values",
                data.len()
            )));
        }
        if let Some(p) = data.iter().position(|v| !v.is_finite()) {
            return Err(SparseError::InvalidParameter(format!(
                "importance map has a non-finite value at pixel {p}"
            )));
        }
        Ok(Self {
            height,
            width,
            data,
        })
    }

    /// Every pixel equally important (ties are then broken by pixel index).
    pub fn uniform(height: usize, width: usize) -> Self {
        Self {
            height,
            width,
            data: vec![1.0; height * width],
        }
    }

    /// Independent uniform [0, 1) values from a ChaCha20 stream seeded with `seed`.
    pub fn random(height: usize, width: usize, seed: u64) -> Self {
        let mut rng = rand_chacha::ChaCha20Rng::seed_from_u64(seed);
        Self {
            height,
            width,
            data: (0..height * width).map(|_| rng.gen::<f64>()).collect(),
        }
    }

    /// Sobel gradient magnitude of the luminance, replicate borders:
    /// L = 0.299 R + 0.587 G + 0.114 B (BT.601; one channel: L = I; otherwise the channel mean),
    /// G_x = [[−1,0,1],[−2,0,2],[−1,0,1]] ⋆ L, G_y = [[−1,−2,−1],[0,0,0],[1,2,1]] ⋆ L, S = √(G_x² + G_y²).
    pub fn gradient(image: &Image) -> Self {
        let (h, w) = (image.height, image.width);
        let n = h * w;
        let lum: Vec<f64> = match image.channels {
            3 => (0..n)
                .map(|p| {
                    0.299 * image.data[p] as f64
                        + 0.587 * image.data[n + p] as f64
                        + 0.114 * image.data[2 * n + p] as f64
                })
                .collect(),
            1 => image.data.iter().map(|&v| v as f64).collect(),
            c => (0..n)
                .map(|p| (0..c).map(|k| image.data[k * n + p] as f64).sum::<f64>() / c as f64)
                .collect(),
        };
        let mut data = vec![0.0; n];
        for y in 0..h {
            let ys = [y.saturating_sub(1), y, (y + 1).min(h - 1)];
            for x in 0..w {
                let xs = [x.saturating_sub(1), x, (x + 1).min(w - 1)];
                let at = |i: usize, j: usize| lum[ys[i] * w + xs[j]];
                // Row-major accumulation, zero coefficients skipped (the reference does the same).
                let gx =
                    -at(0, 0) + at(0, 2) - 2.0 * at(1, 0) + 2.0 * at(1, 2) - at(2, 0) + at(2, 2);
                let gy =
                    -at(0, 0) - 2.0 * at(0, 1) - at(0, 2) + at(2, 0) + 2.0 * at(2, 1) + at(2, 2);
                data[y * w + x] = (gx * gx + gy * gy).sqrt();
            }
        }
        Self {
            height: h,
            width: w,
            data,
        }
    }

    /// From a `.npy` array `[H, W]` of any real dtype.
    pub fn from_npy(array: &bhu_npy::NpyArray) -> Result<Self, SparseError> {
        let [h, w] = array.shape[..] else {
            return Err(SparseError::Shape(format!(
                "importance map must be a 2-D array [H, W], got shape {:?}",
                array.shape
            )));
        };
        let data = array.data.to_f64().ok_or_else(|| {
            SparseError::Shape(format!(
                "importance map must be real-valued, got dtype {}",
                array.data.descr()
            ))
        })?;
        Self::new(h, w, data)
    }
}
