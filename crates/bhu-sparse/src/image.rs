//! Planar images with values in [0, 1].

use crate::SparseError;

/// A planar image `[C][H][W]` (row-major planes), values nominally in [0, 1].
///
/// Pixel index p = y·W + x (raster order); it is the index the selection and the packet use.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    pub channels: usize,
    pub height: usize,
    pub width: usize,
    /// `channels · height · width` values, plane after plane.
    pub data: Vec<f32>,
}

impl Image {
    pub fn new(
        channels: usize,
        height: usize,
        width: usize,
        data: Vec<f32>,
    ) -> Result<Self, SparseError> {
        if channels == 0 || height == 0 || width == 0 {
            return Err(SparseError::Shape(format!(
                "image {channels}×{height}×{width} has an empty axis"
            )));
        }
        let n = channels
            .checked_mul(height)
            .and_then(|v| v.checked_mul(width))
            .ok_or_else(|| SparseError::Shape("image size overflows".into()))?;
        if data.len() != n {
            return Err(SparseError::Shape(format!(
                "image {channels}×{height}×{width} needs {n} values, got {}",
                data.len()
            )));
        }
        if data.iter().any(|v| !v.is_finite()) {
            return Err(SparseError::InvalidParameter(
                "image has non-finite values".into(),
            ));
        }
        Ok(Self {
            channels,
            height,
            width,
            data,
        })
    }

    pub fn zeros(channels: usize, height: usize, width: usize) -> Self {
        Self {
            channels,
            height,
            width,
            data: vec![0.0; channels * height * width],
        }
    }

    /// Number of pixels X·Y.
    pub fn pixels(&self) -> usize {
        self.height * self.width
    }

    /// Plane of channel c.
    pub fn plane(&self, c: usize) -> &[f32] {
        let n = self.pixels();
        &self.data[c * n..(c + 1) * n]
    }

    pub fn plane_mut(&mut self, c: usize) -> &mut [f32] {
        let n = self.pixels();
        &mut self.data[c * n..(c + 1) * n]
    }

    /// From interleaved 8-bit samples (e.g. RGB8 rows), scaled by 1/255.
    pub fn from_interleaved_u8(
        channels: usize,
        height: usize,
        width: usize,
        bytes: &[u8],
    ) -> Result<Self, SparseError> {
        let n = height * width;
        if bytes.len() != n * channels {
            return Err(SparseError::Shape(format!(
                "{} bytes for a {width}×{height}×{channels} image",
                bytes.len()
            )));
        }
        let mut data = vec![0.0f32; n * channels];
        for (p, px) in bytes.chunks_exact(channels).enumerate() {
            for (c, &v) in px.iter().enumerate() {
                data[c * n + p] = v as f32 / 255.0;
            }
        }
        Image::new(channels, height, width, data)
    }

    /// To interleaved 8-bit samples (values clamped to [0, 1], rounded).
    pub fn to_interleaved_u8(&self) -> Vec<u8> {
        let n = self.pixels();
        let mut out = vec![0u8; n * self.channels];
        for c in 0..self.channels {
            for (p, &v) in self.plane(c).iter().enumerate() {
                out[p * self.channels + c] = (v.clamp(0.0, 1.0) * 255.0).round() as u8;
            }
        }
        out
    }

    /// Peak signal-to-noise ratio against `reference` in dB (peak 1.0); ∞ if identical.
    pub fn psnr_db(&self, reference: &Image) -> Result<f64, SparseError> {
        if self.data.len() != reference.data.len() || self.width != reference.width {
            return Err(SparseError::Shape(
                "PSNR of images of different shapes".into(),
            ));
        }
        let mse: f64 = self
            .data
            .iter()
            .zip(&reference.data)
            .map(|(a, b)| ((a - b) as f64).powi(2))
            .sum::<f64>()
            / self.data.len() as f64;
        Ok(if mse == 0.0 {
            f64::INFINITY
        } else {
            -10.0 * mse.log10()
        })
    }
}
