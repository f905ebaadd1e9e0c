//! Tests of the PowerBEV spatio-temporal decoder: output shapes (even and odd maps), the
//! residual block's resampling skips against PyTorch's semantics worked out by hand, the head
//! biases, BatchNorm's train/eval behaviour, gradients reaching the first layer, and the
//! parameter count against a closed form.

use bhu_perception::temporal::{
    Resample, Residual, TemporalConfig, TemporalConfigError, SEGMENTATION_BACKGROUND_BIAS,
};
use burn::module::{Module, Param};
use burn::tensor::{Device, Distribution, Tensor, TensorData};

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn nano_shapes_three_to_six_frames() {
    let device = Device::flex();
    device.seed(3);
    let model = TemporalConfig::nano().init(&device).unwrap();
    let x = Tensor::<5>::random([2, 3, 16, 64, 48], Distribution::Normal(0.0, 1.0), &device);
    let out = model.forward(x);
    assert_eq!(out.segmentation.dims(), [2, 6, 2, 64, 48]);
    assert_eq!(out.flow.dims(), [2, 6, 2, 64, 48]);
    assert!(to_vec(out.segmentation).iter().all(|v| v.is_finite()));
    assert!(to_vec(out.flow).iter().all(|v| v.is_finite()));
}

#[test]
fn odd_sizes_keep_the_input_size() {
    let device = Device::flex();
    let cfg = TemporalConfig::nano()
        .with_in_channels(5)
        .with_in_frames(2)
        .with_out_frames(3)
        .with_seg_classes(3);
    let model = cfg.init(&device).unwrap();
    // 33×27 → 17×14 → 9×7 → 5×4 inside; decoder back to 34×28, cropped to 33×27.
    let x = Tensor::<5>::random([1, 2, 5, 33, 27], Distribution::Normal(0.0, 1.0), &device);
    let out = model.forward(x);
    assert_eq!(out.segmentation.dims(), [1, 3, 3, 33, 27]);
    assert_eq!(out.flow.dims(), [1, 3, 2, 33, 27]);
    // A 1×1 map survives every level.
    let x = Tensor::<5>::random([1, 2, 5, 1, 1], Distribution::Normal(0.0, 1.0), &device);
    assert_eq!(model.forward(x).flow.dims(), [1, 3, 2, 1, 1]);
}

/// A 1→1 block whose main convolution is zeroed and whose skip projection is the identity:
/// on a plain device (BatchNorm with its fresh running statistics, mean 0, variance 1) the
/// output is the skip's resampling divided by √(1 + ε).
fn skip_only_block(resample: Resample, device: &Device) -> Residual {
    let mut block = Residual::new(1, 1, resample, device);
    let zero = |p: &Param<Tensor<4>>| Param::from_tensor(p.val().zeros_like());
    if let Some(c) = block.conv.as_mut() {
        c.weight = zero(&c.weight);
    }
    if let Some(c) = block.conv_transpose.as_mut() {
        c.weight = zero(&c.weight);
    }
    let skip = block.skip_conv.as_mut().expect("resampling blocks project");
    skip.weight = Param::from_tensor(skip.weight.val().ones_like());
    block
}

fn assert_map(got: Tensor<4>, want: &[f32], what: &str) {
    let scale = 1.0 / (1.0f32 + 1e-5).sqrt();
    let got = to_vec(got);
    assert_eq!(got.len(), want.len(), "{what}");
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g - w * scale).abs() < 1e-5,
            "{what}[{i}]: {g} vs {}",
            w * scale
        );
    }
}

#[test]
fn up_skip_is_bilinear_half_pixel() {
    let device = Device::flex();
    let block = skip_only_block(Resample::Up, &device);
    let x = Tensor::<4>::from_data(
        TensorData::new(vec![1f32, 2., 3., 4.], [1, 1, 2, 2]),
        &device,
    );
    let y = block.forward(x);
    assert_eq!(y.dims(), [1, 1, 4, 4]);
    // nn.Upsample(scale_factor=2, mode='bilinear') (align_corners=False) of [[1,2],[3,4]].
    #[rustfmt::skip]
    let want = [
        1.0, 1.25, 1.75, 2.0,
        1.5, 1.75, 2.25, 2.5,
        2.5, 2.75, 3.25, 3.5,
        3.0, 3.25, 3.75, 4.0,
    ];
    assert_map(y, &want, "up skip");
}

#[test]
fn down_skip_zero_pads_odd_maps_before_max_pool() {
    let device = Device::flex();
    let block = skip_only_block(Resample::Down, &device);
    let v: Vec<f32> = (1..=9).map(|i| -(i as f32)).collect();
    let x = Tensor::<4>::from_data(TensorData::new(v, [1, 1, 3, 3]), &device);
    let y = block.forward(x);
    assert_eq!(y.dims(), [1, 1, 2, 2]);
    // [[-1,-2,-3],[-4,-5,-6],[-7,-8,-9]] padded with a zero column and row (PowerBEV's
    // F.pad(value=0)), then 2×2 max pool: the padded windows see the zeros.
    assert_map(y, &[-1.0, 0.0, 0.0, 0.0], "down skip");
}

#[test]
fn identity_skip_when_shape_is_kept() {
    let device = Device::flex();
    let block = Residual::new(4, 4, Resample::None, &device);
    assert!(block.skip_conv.is_none() && block.skip_norm.is_none());
    let block = Residual::new(4, 6, Resample::None, &device);
    assert!(block.skip_conv.is_some() && block.skip_pool.is_none());
}

#[test]
fn head_biases_are_powerbevs() {
    let device = Device::flex();
    let model = TemporalConfig::nano()
        .with_seg_classes(3)
        .init(&device)
        .unwrap();
    let seg = model
        .segmentation_head
        .last_conv
        .bias
        .as_ref()
        .unwrap()
        .val();
    let flow = model.flow_head.last_conv.bias.as_ref().unwrap().val();
    assert_eq!(to_vec(seg), vec![SEGMENTATION_BACKGROUND_BIAS, 0.0, 0.0]);
    assert_eq!(to_vec(flow), vec![0.0, 0.0]);
}

#[test]
fn batch_norm_uses_batch_statistics_only_on_autodiff_devices() {
    let x = |d: &Device| {
        d.seed(5);
        Tensor::<4>::random([2, 3, 6, 5], Distribution::Normal(2.0, 1.0), d)
    };
    // Plain device: running statistics (unchanged), i.e. PyTorch's eval().
    let device = Device::flex();
    let block = Residual::new(3, 3, Resample::None, &device);
    let _ = block.forward(x(&device));
    assert!(to_vec(block.norm.running_mean.value_sync())
        .iter()
        .all(|v| *v == 0.0));
    // Autodiff device: batch statistics, running statistics move (momentum 0.1).
    let device = Device::flex().autodiff();
    let block = Residual::new(3, 3, Resample::None, &device);
    let xin = x(&device);
    let conv_out = block.conv.as_ref().unwrap().forward(xin.clone());
    let batch_mean = to_vec(conv_out.swap_dims(0, 1).reshape([3, 60]).mean_dim(1));
    let _ = block.forward(xin);
    let running = to_vec(block.norm.running_mean.value_sync());
    for (r, m) in running.iter().zip(&batch_mean) {
        assert!((r - 0.1 * m).abs() < 1e-5, "running {r} vs 0.1·batch {m}");
    }
    assert!(batch_mean.iter().any(|m| m.abs() > 1e-3));
    // `valid()` gives the inference behaviour back.
    let valid = block.valid();
    let before = to_vec(valid.norm.running_mean.value_sync());
    let _ = valid.forward(x(&Device::flex()));
    assert_eq!(to_vec(valid.norm.running_mean.value_sync()), before);
}

#[test]
fn gradients_reach_the_first_layers() {
    let device = Device::flex().autodiff();
    let cfg = TemporalConfig::nano()
        .with_in_channels(4)
        .with_num_features(vec![4, 6]);
    let model = cfg.init(&device).unwrap();
    let x = Tensor::<5>::random([1, 3, 4, 12, 10], Distribution::Normal(0.0, 1.0), &device)
        .require_grad();
    let out = model.forward(x.clone());
    let loss = out.segmentation.powi_scalar(2).mean() + out.flow.abs().mean();
    let grads = loss.backward();
    let first = |branch: &bhu_perception::temporal::StConv| {
        branch.encoder[0].blocks[0]
            .conv
            .as_ref()
            .unwrap()
            .weight
            .val()
    };
    for w in [first(&model.segmentation_branch), first(&model.flow_branch)] {
        let g = to_vec(w.grad(&grads).expect("gradient of the first conv"));
        assert!(g.iter().all(|v| v.is_finite()) && g.iter().any(|v| *v != 0.0));
    }
    let gx = to_vec(x.grad(&grads).unwrap());
    assert!(gx.iter().any(|v| *v != 0.0));
}

/// Trainable parameters of PowerBEV's `Residual(i, o)`: 3×3 conv `9io` (no bias), BN `2o`,
/// and, when channels or size change, the skip's 1×1 conv `io` + BN `2o`.
fn residual(i: usize, o: usize, resamples: bool) -> usize {
    9 * i * o
        + 2 * o
        + if i != o || resamples {
            i * o + 2 * o
        } else {
            0
        }
}

/// Closed form of `MultiBranchSTconv` (2 × STconv + 2 heads), following `stconv.py`.
fn closed_form(c: &TemporalConfig) -> usize {
    let (ti, to, nb) = (c.in_frames, c.out_frames, c.num_blocks);
    let f = &c.num_features;
    let mut enc_f = vec![c.in_channels];
    enc_f.extend(f);
    let mut st = 0;
    for l in 1..enc_f.len() {
        for j in 1..=nb {
            let i = if j == 1 { enc_f[l - 1] } else { enc_f[l] } * ti;
            st += residual(i, enc_f[l] * ti, j == nb);
        }
    }
    for &nf in f {
        let (a, b) = (nf * ti, nf * to);
        st += 2 * residual(a, a, false) + residual(a, b, false) + 2 * residual(b, b, false);
    }
    let mut dec_f: Vec<usize> = f.iter().rev().copied().collect();
    dec_f.push(c.latent_dim);
    for l in 1..dec_f.len() {
        st += residual(2 * dec_f[l - 1] * to, dec_f[l] * to, true);
        st += (nb - 1) * residual(dec_f[l] * to, dec_f[l] * to, false);
    }
    let (l1, l2, l4) = (c.latent_dim, c.latent_dim / 2, c.latent_dim / 4);
    let head_body = residual(l1, l2, false)
        + residual(l2, l2, false)
        + residual(l2, l4, false)
        + residual(l4, l4, false);
    let head = |out: usize| head_body + 9 * l4 * out + out;
    2 * st + head(c.seg_classes) + head(2)
}

#[test]
fn param_count_matches_closed_form() {
    let device = Device::flex();
    // Worked by hand (in 2, latent 4, features [3, 5], 2 blocks, 2 → 3 frames): encoder
    // 264 + 384 + 640 + 1040, predictor 2742 + 7510, decoder 2736 + 747 + 2208 + 1320
    // = 19591 per branch; heads 88 + 40 + 24 + 11 + 20 = 183 each; 2·19591 + 2·183.
    let small = TemporalConfig::new()
        .with_in_channels(2)
        .with_latent_dim(4)
        .with_num_features(vec![3, 5])
        .with_num_blocks(2)
        .with_in_frames(2)
        .with_out_frames(3);
    assert_eq!(closed_form(&small), 39548);
    for cfg in [small, TemporalConfig::nano(), TemporalConfig::powerbev()] {
        let model = cfg.init(&device).unwrap();
        assert_eq!(model.param_count(), closed_form(&cfg), "{cfg:?}");
        let parts: usize = model.param_breakdown().iter().map(|(_, n)| n).sum();
        assert_eq!(parts, model.param_count());
        // burn's own count adds the BatchNorm running mean and variance (buffers in PyTorch).
        assert!(model.num_params() > model.param_count());
    }
}

#[test]
fn validate_rejects_bad_configs() {
    let invalid = |c: TemporalConfig| matches!(c.validate(), Err(TemporalConfigError::Invalid(_)));
    assert!(TemporalConfig::powerbev().validate().is_ok());
    assert!(TemporalConfig::nano().validate().is_ok());
    assert!(invalid(TemporalConfig::new().with_num_features(vec![])));
    assert!(invalid(
        TemporalConfig::new().with_num_features(vec![16, 0])
    ));
    assert!(invalid(TemporalConfig::new().with_num_blocks(0)));
    assert!(invalid(TemporalConfig::new().with_latent_dim(3)));
    assert!(invalid(TemporalConfig::new().with_seg_classes(1)));
    assert!(invalid(TemporalConfig::new().with_in_frames(0)));
    assert!(invalid(TemporalConfig::new().with_in_channels(0)));
    assert!(TemporalConfig::new()
        .with_num_blocks(0)
        .init(&Device::flex())
        .is_err());
}
