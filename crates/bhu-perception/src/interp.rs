//! The receiver's Gaussian interpolation (paper eq. `Gaussian interpolation`) as a differentiable
//! module with one learnable distance factor σ_u per UAV, stored as log σ_u.
//!
//! It computes what [`bhu_sparse::recon::Reconstructor`] computes (same forms, windows, fallback
//! and kept pixels; see that module's docs) with burn tensors, so the loss reaches log σ_u:
//! g(d) = exp(−d²/(2σ²)) on the window |d| ≤ r (r = ⌈3σ⌉ unless given), applied as two 1-D
//! convolutions with zero padding (= the window clipped to the image);
//! - `Masked`: Î = (g∗(m·Ĩ)) / (g∗m);
//! - `Formula`: Î = (g∗(m·Ĩ)) / (g∗1);
//! - pixels with no received pixel in their window (g∗m = 0) take the push–pull value of
//!   bhu-sparse (independent of σ, so a constant here); received pixels keep Ĩ if `keep_received`.
//!
//! The radius is a step function of σ when not given: it is read from the current σ at every
//! forward, and its (zero almost everywhere) derivative is not part of the gradient.

use bhu_sparse::image::Image;
use bhu_sparse::recon::push_pull;
use burn::config::Config;
use burn::module::{Module, Param};
use burn::tensor::ops::PadMode;
use burn::tensor::{Bool, Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

/// The normalisation of the interpolation (bhu-sparse's `ReconForm`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum InterpForm {
    /// As written in the paper: normalised by Σ g over the (clipped) window.
    Formula,
    /// Normalised by Σ g·m over received pixels only (default).
    #[default]
    Masked,
}

/// Errors of an invalid configuration or input.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum InterpError {
    /// A configuration value is invalid.
    #[error("invalid interpolation parameter: {0}")]
    Invalid(String),
    /// Inputs do not fit together.
    #[error("interpolation input mismatch: {0}")]
    Shape(String),
}

/// Largest window radius (bhu-sparse's limit).
pub const MAX_RADIUS: usize = 1024;

/// Configuration of [`GaussianInterp`].
#[derive(Config, Debug, PartialEq)]
pub struct GaussianInterpConfig {
    /// Initial σ_u of every UAV, pixels (> 0). Default 1.0.
    #[config(default = 1.0)]
    pub sigma_init: f64,
    /// Window radius r; default `None` = ⌈3σ_u⌉ of the current σ_u.
    #[config(default = "None")]
    pub radius: Option<usize>,
    /// Normalisation. Default `Masked`.
    #[config(default = "InterpForm::Masked")]
    pub form: InterpForm,
    /// Keep received pixels exactly. Default true.
    #[config(default = true)]
    pub keep_received: bool,
    /// Number of UAVs (one σ each). Default 4.
    #[config(default = 4)]
    pub uavs: usize,
}

impl GaussianInterpConfig {
    /// Checks σ_init, the radius and the UAV count.
    pub fn validate(&self) -> Result<(), InterpError> {
        if !(self.sigma_init.is_finite() && self.sigma_init > 0.0) {
            return Err(InterpError::Invalid(format!(
                "sigma_init must be positive, got {}",
                self.sigma_init
            )));
        }
        if self.uavs == 0 {
            return Err(InterpError::Invalid("uavs must be at least 1".into()));
        }
        if self.radius.is_some_and(|r| r > MAX_RADIUS) {
            return Err(InterpError::Invalid(format!(
                "radius must be at most {MAX_RADIUS}"
            )));
        }
        Ok(())
    }

    /// Builds the module with log σ_u = ln σ_init for every UAV.
    pub fn init(&self, device: &Device) -> Result<GaussianInterp, InterpError> {
        self.validate()?;
        let log_sigma = Tensor::<1>::full([self.uavs], self.sigma_init.ln(), device);
        Ok(GaussianInterp {
            log_sigma: Param::from_tensor(log_sigma),
            radius: self.radius,
            form: self.form,
            keep_received: self.keep_received,
        })
    }
}

/// One received image: dequantised values at received pixels (zeros elsewhere), its mask and
/// the UAV that sent it.
#[derive(Clone, Copy, Debug)]
pub struct Received<'a> {
    /// `[C][H][W]` values.
    pub image: &'a Image,
    /// `[H·W]`, nonzero = received.
    pub mask: &'a [u8],
    /// UAV index (selects σ_u).
    pub uav: usize,
}

/// Differentiable Gaussian interpolation with a learnable σ per UAV.
#[derive(Module, Debug)]
pub struct GaussianInterp {
    /// `[uavs]`: log σ_u (σ in pixels).
    pub log_sigma: Param<Tensor<1>>,
    /// Fixed window radius, or `None` for ⌈3σ_u⌉.
    #[module(skip)]
    pub radius: Option<usize>,
    /// Normalisation.
    #[module(skip)]
    pub form: InterpForm,
    /// Keep received pixels exactly.
    pub keep_received: bool,
}

/// Σ_t taps[:, t] · x shifted by t − R along `dim` (zero padding), i.e. the 1-D convolution of
/// every image with its own taps.
fn conv_1d(x: Tensor<4>, taps: &Tensor<2>, dim: usize) -> Tensor<4> {
    let [n, k] = taps.dims();
    let r = k / 2;
    let len = x.dims()[dim];
    let padded = if dim == 3 {
        x.pad([(r, r)], PadMode::Constant(0.0))
    } else {
        x.pad([(r, r), (0, 0)], PadMode::Constant(0.0))
    };
    let mut acc: Option<Tensor<4>> = None;
    for t in 0..k {
        let g = taps.clone().narrow(1, t, 1).reshape([n, 1, 1, 1]);
        let term = padded.clone().narrow(dim, t, len) * g;
        acc = Some(match acc {
            Some(a) => a + term,
            None => term,
        });
    }
    acc.unwrap_or_else(|| padded.narrow(dim, 0, len) * 0.0)
}

impl GaussianInterp {
    /// Number of UAVs.
    pub fn uavs(&self) -> usize {
        self.log_sigma.dims()[0]
    }

    /// The current σ_u, pixels.
    pub fn sigmas(&self) -> Vec<f32> {
        crate::transfers::read(self.log_sigma.val().exp())
            .convert::<f32>()
            .try_into_vec::<f32>()
            .unwrap_or_default()
    }

    /// Window radius used for σ (bhu-sparse's rule).
    pub fn radius_for(&self, sigma: f32) -> usize {
        self.radius.unwrap_or_else(|| (3.0 * sigma).ceil() as usize)
    }

    /// The window radius of every UAV, after checking that each σ_u is finite and positive and
    /// its radius at most [`MAX_RADIUS`] (a diverged training run breaks these first).
    pub fn radii(&self) -> Result<Vec<usize>, InterpError> {
        self.sigmas()
            .into_iter()
            .enumerate()
            .map(|(uav, s)| {
                if !(s.is_finite() && s > 0.0) {
                    return Err(InterpError::Invalid(format!("σ of UAV {uav} is {s}")));
                }
                let rad = self.radius_for(s);
                if rad > MAX_RADIUS {
                    return Err(InterpError::Invalid(format!(
                        "window radius {rad} of UAV {uav} is above {MAX_RADIUS}"
                    )));
                }
                Ok(rad)
            })
            .collect()
    }

    /// Reconstructs a batch of received images (all of one size).
    ///
    /// # Shapes
    /// - `inputs`: N images `[C][H][W]` with masks `[H·W]`
    /// - returns `[N, C, H, W]`
    pub fn forward(&self, inputs: &[Received<'_>]) -> Result<Tensor<4>, InterpError> {
        let bad = |m: String| Err(InterpError::Shape(m));
        let Some(first) = inputs.first() else {
            return bad("no images".into());
        };
        let (c, h, w) = (first.image.channels, first.image.height, first.image.width);
        let hw = h * w;
        let uavs = self.uavs();
        for (i, r) in inputs.iter().enumerate() {
            if (r.image.channels, r.image.height, r.image.width) != (c, h, w) {
                return bad(format!("image {i} differs in size from image 0"));
            }
            if r.mask.len() != hw || r.image.data.len() != c * hw {
                return bad(format!(
                    "image {i}: mask or data length does not match {h}×{w}"
                ));
            }
            if r.uav >= uavs {
                return bad(format!("image {i}: UAV {} of {uavs}", r.uav));
            }
        }
        let radius_of_uav = self.radii()?;
        let radii: Vec<usize> = inputs.iter().map(|r| radius_of_uav[r.uav]).collect();
        let n = inputs.len();
        let device = self.log_sigma.device();
        let big_r = radii.iter().copied().max().unwrap_or(0);
        let k = 2 * big_r + 1;

        // Taps of image i: g(t − R) inside its own window |t − R| ≤ r_i, exactly 0 outside.
        let mut window = vec![0f32; n * k];
        let mut offsets_sq = vec![0f32; k];
        for (t, o) in offsets_sq.iter_mut().enumerate() {
            let d = t as f32 - big_r as f32;
            *o = d * d;
        }
        for (i, &rad) in radii.iter().enumerate() {
            for t in big_r - rad..=big_r + rad {
                window[i * k + t] = 1.0;
            }
        }
        let uav_index = Tensor::<1, Int>::from_data(
            TensorData::new(inputs.iter().map(|r| r.uav as i64).collect(), [n]),
            &device,
        );
        let sigma = self
            .log_sigma
            .val()
            .exp()
            .select(0, uav_index)
            .reshape([n, 1]);
        let d2 = Tensor::<1>::from_data(TensorData::new(offsets_sq, [k]), &device).reshape([1, k]);
        let window = Tensor::<2>::from_data(TensorData::new(window, [n, k]), &device);
        let taps = (d2.neg() / (sigma.powi_scalar(2) * 2.0)).exp() * window;

        // Planes: m, m·Ĩ (C), and 1 for the formula's Σ g.
        let formula = self.form == InterpForm::Formula;
        let planes = c + 1 + formula as usize;
        let mut data = vec![0f32; n * planes * hw];
        for (i, r) in inputs.iter().enumerate() {
            let base = i * planes * hw;
            for (p, &mv) in r.mask.iter().enumerate() {
                let m = (mv != 0) as u8 as f32;
                data[base + p] = m;
                for ch in 0..c {
                    data[base + (1 + ch) * hw + p] = m * r.image.data[ch * hw + p];
                }
                if formula {
                    data[base + (c + 1) * hw + p] = 1.0;
                }
            }
        }
        let x = Tensor::<4>::from_data(TensorData::new(data, [n, planes, h, w]), &device);
        let conv = conv_1d(conv_1d(x, &taps, 3), &taps, 2);
        let den_masked = conv.clone().narrow(1, 0, 1);
        let num = conv.clone().narrow(1, 1, c);
        let q = match self.form {
            InterpForm::Masked => num / den_masked.clone().clamp_min(f32::MIN_POSITIVE),
            InterpForm::Formula => num / conv.narrow(1, c + 1, 1),
        };

        // Holes exactly where bhu-sparse finds them (Σ g·m ≤ 0), filled by push–pull; kept
        // received pixels. Both are constants of the graph.
        let den: Vec<f32> = crate::transfers::read(den_masked)
            .convert::<f32>()
            .try_into_vec::<f32>()
            .map_err(|e| InterpError::Shape(format!("reading Σ g·m: {e:?}")))?;
        let mut fixed = vec![0f32; n * c * hw];
        let mut fixed_mask = vec![false; n * c * hw];
        for (i, r) in inputs.iter().enumerate() {
            let holes: Vec<usize> = (0..hw).filter(|&p| den[i * hw + p] <= 0.0).collect();
            let filled = (!holes.is_empty()).then(|| push_pull(r.image, r.mask));
            for ch in 0..c {
                let base = (i * c + ch) * hw;
                if self.keep_received {
                    for (p, &mv) in r.mask.iter().enumerate() {
                        if mv != 0 {
                            fixed[base + p] = r.image.data[ch * hw + p];
                            fixed_mask[base + p] = true;
                        }
                    }
                }
                if let Some(f) = &filled {
                    for &p in &holes {
                        fixed[base + p] = f.data[ch * hw + p];
                        fixed_mask[base + p] = true;
                    }
                }
            }
        }
        let shape = [n, c, h, w];
        let fixed = Tensor::<4>::from_data(TensorData::new(fixed, shape), &device);
        let fixed_mask = Tensor::<4, Bool>::from_data(TensorData::new(fixed_mask, shape), &device);
        Ok(q.mask_where(fixed_mask, fixed))
    }
}
