//! CPU kernels for the operations that burn's generic compositions make slow on the Flex
//! backend, as burn backend extensions with their own backward passes:
//!
//! - [`deform`]: the multi-scale deformable-attention core (bilinear sampling, weighting and the
//!   sum over levels and points in one pass; burn's generic `grid_sample_2d` gathers every
//!   corner through int64 index tensors and scatters them back in the backward pass);
//! - [`conv`]: the weight gradient of a 2-D convolution (burn's default computes it as a
//!   convolution with the output gradient as kernel, which on Flex runs the im2col of a
//!   `Ho×Wo` kernel on one thread);
//! - [`attention`], [`layer_norm`], [`windows`]: Swin's window attention, LayerNorm and window
//!   shuffles (pad + shift + partition and back), each one pass instead of a chain of tensors.
//!
//! All are deterministic: work is split into fixed pieces whose partial results are summed in
//! a fixed order, so results do not depend on the thread count. On other devices (a GPU) the
//! model uses burn's generic operations, so the same model code runs everywhere.

pub mod attention;
pub mod conv;
pub mod deform;
pub mod layer_norm;
pub mod norm;
pub mod pointwise;
pub mod resize;
pub mod windows;

use burn::backend::DispatchDevice;
use burn::tensor::Device;

/// Whether `device` is the Flex CPU backend, with or without autodiff: the devices these
/// kernels serve.
pub fn is_flex(device: &Device) -> bool {
    matches!(
        device.as_dispatch().clone().inner(),
        DispatchDevice::Flex(_)
    )
}

/// A contiguous f32 copy (or view, when already contiguous) of a Flex tensor's elements.
fn f32_data(tensor: &burn::backend::flex::FlexTensor) -> std::borrow::Cow<'_, [f32]> {
    match tensor.as_slice::<f32>() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => {
            let c = tensor.to_contiguous();
            let s = c
                .as_slice::<f32>()
                .unwrap_or_else(|| panic!("bhu kernels expect f32 tensors, got {:?}", c.dtype()));
            std::borrow::Cow::Owned(s.to_vec())
        }
    }
}

/// A Flex tensor of `shape` holding `values`.
fn flex_tensor(values: Vec<f32>, shape: &[usize]) -> burn::backend::flex::FlexTensor {
    burn::backend::flex::FlexTensor::from_data(burn::tensor::TensorData::new(
        values,
        shape.to_vec(),
    ))
}

/// The `[N, C, H, W]` shape of a 4-D Flex tensor (`what` names it in the panic otherwise).
fn dims4(t: &burn::backend::flex::FlexTensor, what: &str) -> [usize; 4] {
    use burn::backend::TensorMetadata;
    t.shape()
        .to_vec()
        .try_into()
        .unwrap_or_else(|d| panic!("{what} must be [N, C, H, W], got {d:?}"))
}
