//! bhu's whole perception model (paper Fig. 2): receiver interpolation → Swin backbone →
//! MaskDINO pixel decoder → lift–splat into the BEV with fusion by summation → PowerBEV-style
//! temporal decoder → segmentation and backward instance flow over 6 frames.

use burn::module::Module;
use burn::tensor::{Device, Int, Tensor, TensorData};

use crate::config::{ConfigError, PerceptionConfig};
use crate::data::{Example, INPUT_FRAMES, OUTPUT_FRAMES};
use bhu_sparse::image::Image;

use crate::interp::{GaussianInterp, Received};
use crate::lift::{lift_plan, splat, LiftHead, LiftPlan, SplatIndex};
use crate::loss::{BevLoss, LossTerms};
use crate::pixel_decoder::PixelDecoder;
use crate::swin::SwinBackbone;
use crate::temporal::{TemporalDecoder, TemporalOutput};

/// ImageNet mean and standard deviation (torchvision), applied after interpolation.
const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// The model.
#[derive(Module, Debug)]
pub struct BhuModel {
    /// The receiver's Gaussian interpolation (learnable σ_u per UAV).
    pub interp: GaussianInterp,
    /// The Swin backbone.
    pub backbone: SwinBackbone,
    /// The MaskDINO pixel decoder.
    pub pixel_decoder: PixelDecoder,
    /// Bin logits and BEV features from the mask features.
    pub lift: LiftHead,
    /// The spatio-temporal U-Net and its two heads.
    pub temporal: TemporalDecoder,
    /// The losses with their learnable uncertainty weights.
    pub loss: BevLoss,
}

/// What the ground server has of each image.
pub enum BatchImages {
    /// Whole images in [0, 1], `[N, 3, H, W]` (κ = 1).
    Full(Box<Tensor<4>>),
    /// Received pixels (zeros elsewhere), their masks `[H·W]` and the UAV (camera index) of each
    /// image, for its σ_u; the model interpolates them.
    Sparse(Vec<(Image, Vec<u8>, usize)>),
}

/// Errors of the forward pass (shapes or plans that do not fit).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ModelError(pub String);

fn err(e: impl std::fmt::Display) -> ModelError {
    ModelError(e.to_string())
}

/// A batch as tensors on the model's device, with the splat plan of its cameras.
pub struct ModelBatch {
    /// Sequences B.
    pub batch: usize,
    /// The images, N = B·T·U, index ((b·T + t)·U + k).
    pub images: BatchImages,
    /// Where each lifted feature goes in the BEV.
    pub splat: SplatIndex,
    /// Segmentation targets `[B, 6, H_bev, W_bev]` (0, 1; 255 ignored).
    pub segmentation: Tensor<4, Int>,
    /// Flow targets `[B, 6, 2, H_bev, W_bev]` (255 ignored).
    pub flow: Tensor<5>,
}

impl PerceptionConfig {
    /// Builds the model (validated first).
    ///
    /// Every parameter is materialised here, with positional ids
    /// ([`crate::checkpoint::renumber_params`]).
    pub fn init(&self, device: &Device) -> Result<BhuModel, ConfigError> {
        self.init_with_seed(None, device)
    }

    /// [`init`](Self::init) from `seed`: the same seed gives the same weights, whatever other
    /// threads initialise meanwhile.
    pub fn init_seeded(&self, seed: u64, device: &Device) -> Result<BhuModel, ConfigError> {
        self.init_with_seed(Some(seed), device)
    }

    fn init_with_seed(&self, seed: Option<u64>, device: &Device) -> Result<BhuModel, ConfigError> {
        self.validate()?;
        // burn's random initialisers draw from one process-wide generator, lazily (at first
        // access): seed, build and materialise under one lock, so concurrent inits (tests run in
        // parallel threads) cannot interleave their draws.
        static INIT: std::sync::Mutex<()> = std::sync::Mutex::new(());
        let _guard = INIT.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
        if let Some(seed) = seed {
            device.seed(seed);
        }
        let model = self.build(device)?;
        Ok(crate::checkpoint::renumber_params(model))
    }

    fn build(&self, device: &Device) -> Result<BhuModel, ConfigError> {
        let inv = |m: String| ConfigError::Invalid(m);
        Ok(BhuModel {
            interp: self.interp.init(device).map_err(|e| inv(e.to_string()))?,
            backbone: self.backbone.init(device),
            pixel_decoder: self
                .pixel_decoder
                .try_init(device)
                .map_err(|e| inv(e.to_string()))?,
            lift: self.lift.init(device).map_err(|e| inv(e.to_string()))?,
            temporal: self.temporal.init(device).map_err(|e| inv(e.to_string()))?,
            loss: self.loss.init(device).map_err(|e| inv(e.to_string()))?,
        })
    }
}

impl BhuModel {
    /// Segmentation logits and flow for a batch.
    ///
    /// # Shapes
    /// returns `segmentation` `[B, 6, 2, H_bev, W_bev]`, `flow` `[B, 6, 2, H_bev, W_bev]`
    pub fn forward(&self, batch: &ModelBatch) -> Result<TemporalOutput, ModelError> {
        let images = normalize_imagenet(self.receive(batch)?);
        let features = self.backbone.forward(images);
        let decoded = self.pixel_decoder.forward(features);
        let (bin_logits, bev_features) = self.lift.forward(decoded.mask_features);
        let bev = splat(bev_features, bin_logits, &batch.splat).map_err(err)?;
        let [bt, c, h, w] = bev.dims();
        let bev = bev.reshape([bt / INPUT_FRAMES, INPUT_FRAMES, c, h, w]);
        Ok(self.temporal.forward(bev))
    }

    /// What the ground server reconstructs: the whole images, or the Gaussian interpolation
    /// (learnable σ_u) of the received pixels.
    ///
    /// # Shapes
    /// returns `[N, 3, H, W]` in [0, 1]
    pub fn receive(&self, batch: &ModelBatch) -> Result<Tensor<4>, ModelError> {
        match &batch.images {
            BatchImages::Sparse(received) => {
                let inputs: Vec<Received<'_>> = received
                    .iter()
                    .map(|(image, mask, uav)| Received {
                        image,
                        mask,
                        uav: *uav,
                    })
                    .collect();
                self.interp.forward(&inputs).map_err(err)
            }
            BatchImages::Full(images) => Ok((**images).clone()),
        }
    }

    /// The training loss of a forward output against the batch's targets.
    pub fn loss(&self, out: &TemporalOutput, batch: &ModelBatch) -> LossTerms {
        self.loss.forward(
            out.segmentation.clone(),
            batch.segmentation.clone(),
            out.flow.clone(),
            batch.flow.clone(),
        )
    }

    /// Parameters per part (materialised, without BatchNorm running statistics): `interp`,
    /// `backbone`, `pixel_decoder`, `lift`, `temporal`, `loss`.
    pub fn param_breakdown(&self) -> Vec<(&'static str, usize)> {
        vec![
            ("interp", materialised_param_count(&self.interp)),
            ("backbone", materialised_param_count(&self.backbone)),
            (
                "pixel_decoder",
                materialised_param_count(&self.pixel_decoder),
            ),
            ("lift", materialised_param_count(&self.lift)),
            ("temporal", materialised_param_count(&self.temporal)),
            ("loss", materialised_param_count(&self.loss)),
        ]
    }
}

/// Number of parameters counted from the materialised tensors (every parameter initialised),
/// without BatchNorm running statistics.
pub fn materialised_param_count<M: Module>(module: &M) -> usize {
    crate::params::parameter_count(module, crate::params::Count::Materialised)
}

/// `(x − mean) / std` per channel.
///
/// # Shapes
/// `[N, 3, H, W]` → `[N, 3, H, W]`
pub fn normalize_imagenet(x: Tensor<4>) -> Tensor<4> {
    let device = x.device();
    let mean = Tensor::<1>::from_floats(IMAGENET_MEAN, &device).reshape([1, 3, 1, 1]);
    let inv_std =
        Tensor::<1>::from_floats(IMAGENET_STD.map(|s| 1.0 / s), &device).reshape([1, 3, 1, 1]);
    (x - mean) * inv_std
}

/// The lift plans of an example's images (index t·U + k), from each camera's calibration, for
/// feature maps at stride 4.
pub fn lift_plans(e: &Example, cfg: &PerceptionConfig) -> Result<Vec<LiftPlan>, ConfigError> {
    let inv = |m: String| ConfigError::Invalid(m);
    let grid = cfg.grid()?;
    let stride = 4;
    let (fh, fw) = (e.height.div_ceil(stride), e.width.div_ceil(stride));
    (0..INPUT_FRAMES * e.uav_count())
        .map(|i| {
            lift_plan(
                &e.intrinsics[i],
                &e.extrinsics[i],
                fh,
                fw,
                stride,
                &cfg.lift.bins,
                &grid,
                (cfg.lift.z_min_m, cfg.lift.z_max_m),
            )
            .map_err(|x| inv(x.to_string()))
        })
        .collect()
}

/// Stacks examples (same UAVs and image size) into a [`ModelBatch`], building the lift plans
/// from each camera's calibration.
pub fn make_batch(
    examples: &[&Example],
    cfg: &PerceptionConfig,
    device: &Device,
) -> Result<ModelBatch, ConfigError> {
    let inv = |m: String| ConfigError::Invalid(m);
    let first = examples.first().ok_or_else(|| inv("empty batch".into()))?;
    let (h, w, u) = (first.height, first.width, first.uav_count());
    if examples
        .iter()
        .any(|e| e.height != h || e.width != w || e.uavs != first.uavs)
    {
        return Err(inv(
            "examples of one batch need the same UAVs and image size".into(),
        ));
    }
    let grid = cfg.grid()?;
    let b = examples.len();
    let n = b * INPUT_FRAMES * u;
    let stride = 4;
    let (fh, fw) = (h.div_ceil(stride), w.div_ceil(stride));
    let sparse = first.masks.is_some();
    let mut full = Vec::new();
    let mut received = Vec::new();
    let mut plans: Vec<LiftPlan> = Vec::with_capacity(n);
    let plane = h * w;
    for e in examples {
        match (&e.masks, sparse) {
            (Some(masks), true) => {
                for i in 0..INPUT_FRAMES * u {
                    let image = Image::new(
                        3,
                        h,
                        w,
                        e.images[i * 3 * plane..(i + 1) * 3 * plane].to_vec(),
                    )
                    .map_err(|x| inv(x.to_string()))?;
                    received.push((
                        image,
                        masks[i * plane..(i + 1) * plane].to_vec(),
                        e.uavs[i % u],
                    ));
                }
            }
            (None, false) => full.extend_from_slice(&e.images),
            _ => return Err(inv("a batch mixes sparse and full examples".into())),
        }
        plans.extend(lift_plans(e, cfg)?);
    }
    let slots: Vec<(usize, usize, &LiftPlan)> = plans
        .iter()
        .enumerate()
        .map(|(i, p)| (i, i / u, p))
        .collect();
    let splat = SplatIndex::build(
        &slots,
        n,
        (fh, fw),
        cfg.lift.bins.bins(),
        b * INPUT_FRAMES,
        &grid,
        device,
    )
    .map_err(|x| inv(x.to_string()))?;
    let (rows, cols) = (grid.rows, grid.cols);
    let cells = rows * cols;
    let mut seg = Vec::with_capacity(b * OUTPUT_FRAMES * cells);
    let mut flow = Vec::with_capacity(b * OUTPUT_FRAMES * 2 * cells);
    for e in examples {
        seg.extend(e.targets.segmentation.iter().map(|&s| s as i64));
        flow.extend_from_slice(&e.targets.flow);
    }
    Ok(ModelBatch {
        batch: b,
        images: if sparse {
            BatchImages::Sparse(received)
        } else {
            BatchImages::Full(Box::new(Tensor::from_data(
                TensorData::new(full, [n, 3, h, w]),
                device,
            )))
        },
        splat,
        segmentation: Tensor::from_data(
            TensorData::new(seg, [b, OUTPUT_FRAMES, rows, cols]),
            device,
        ),
        flow: Tensor::from_data(
            TensorData::new(flow, [b, OUTPUT_FRAMES, 2, rows, cols]),
            device,
        ),
    })
}
