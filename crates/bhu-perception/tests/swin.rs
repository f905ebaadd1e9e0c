//! Tests of the Swin backbone: stage shapes, parameter counts against a closed form, window
//! partition, the shifted-window mask against the reference's slice-based region labelling, and
//! shifted-window attention against a direct loop-based computation with the module's weights.

use bhu_perception::swin::window::{
    relative_position_index, shifted_window_mask, window_partition, window_reverse,
};
use bhu_perception::swin::{SwinBlock, SwinConfig, SwinConfigError};
use burn::module::Module;
use burn::tensor::{Device, Distribution, Tensor, TensorData};

fn dev() -> Device {
    Device::flex()
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap()
}

#[test]
fn nano_stage_shapes_on_224x480() {
    let device = dev();
    device.seed(1);
    let model = SwinConfig::nano().init(&device);
    let x = Tensor::<4>::random([1, 3, 224, 480], Distribution::Normal(0.0, 1.0), &device);
    let outs = model.forward(x);
    let dims: Vec<[usize; 4]> = outs.iter().map(|t| t.dims()).collect();
    assert_eq!(
        dims,
        vec![
            [1, 32, 56, 120],
            [1, 64, 28, 60],
            [1, 128, 14, 30],
            [1, 256, 7, 15]
        ]
    );
    for t in outs {
        assert!(to_vec(t).iter().all(|v| v.is_finite()));
    }
}

#[test]
fn odd_input_sizes_are_padded() {
    let device = dev();
    let model = SwinConfig::nano()
        .with_depths(vec![2, 2])
        .with_num_heads(vec![1, 2])
        .init(&device);
    let x = Tensor::<4>::random([2, 3, 30, 41], Distribution::Normal(0.0, 1.0), &device);
    let dims: Vec<[usize; 4]> = model.forward(x).iter().map(|t| t.dims()).collect();
    // 30×41 → patches 8×11 (padded to 32×44) → merged 4×6 (11 padded to 12).
    assert_eq!(dims, vec![[2, 32, 8, 11], [2, 64, 4, 6]]);
}

/// Closed-form parameter count of the dense-prediction Swin backbone (no head):
/// - patch embedding: conv `in·p²·C + C`, LayerNorm `2C`;
/// - each block at width C with h heads and window M (MLP ratio 4): norm1 `2C`, qkv
///   `3C² + 3C`, proj `C² + C`, relative bias table `(2M−1)²·h`, norm2 `2C`, fc1 `4C² + 4C`,
///   fc2 `4C² + C` — in all `12C² + 13C + (2M−1)²·h`;
/// - patch merging from width C: LayerNorm(4C) `8C`, reduction `4C·2C` (no bias) = `8C²`;
/// - the output LayerNorm of each stage: `2C`.
fn closed_form(cfg: &SwinConfig) -> usize {
    let e = cfg.embed_dim;
    let m = cfg.window_size;
    let mut total = cfg.in_channels * cfg.patch_size * cfg.patch_size * e + e + 2 * e;
    for (i, (&depth, &heads)) in cfg.depths.iter().zip(&cfg.num_heads).enumerate() {
        let c = e << i;
        total += depth * (12 * c * c + 13 * c + (2 * m - 1) * (2 * m - 1) * heads);
        total += 2 * c;
        if i + 1 < cfg.depths.len() {
            total += 8 * c * c + 8 * c;
        }
    }
    total
}

#[test]
fn tiny_parameter_count_equals_the_closed_form() {
    let cfg = SwinConfig::tiny();
    let model = cfg.init(&dev());
    assert_eq!(model.num_params(), closed_form(&cfg));
    assert_eq!(model.initialised_param_count(), closed_form(&cfg));
    // Reconciliation with the reference Swin-T (28,288,354 with its 768×1000 head and final norm):
    // 28,288,354 − 769,000 (head) − 1,536 (final norm) + 2,880 (four stage norms).
    assert_eq!(model.num_params(), 27_520_698);
    let parts: usize = model.param_breakdown().iter().map(|(_, n)| n).sum();
    assert_eq!(parts, model.num_params());
}

#[test]
fn nano_parameter_count_equals_the_closed_form() {
    let cfg = SwinConfig::nano();
    assert_eq!(cfg.init(&dev()).num_params(), closed_form(&cfg));
}

#[test]
fn config_round_trips_through_json() {
    use burn::config::Config;
    for name in bhu_perception::swin::PRESETS {
        let cfg = SwinConfig::preset(name).unwrap();
        let json = burn::config::config_to_json(&cfg);
        assert_eq!(SwinConfig::load_binary(json.as_bytes()).unwrap(), cfg);
    }
}

#[test]
fn presets_and_errors() {
    assert_eq!(SwinConfig::preset("swin-l").unwrap(), SwinConfig::large());
    assert_eq!(SwinConfig::preset("Tiny").unwrap(), SwinConfig::tiny());
    assert_eq!(SwinConfig::large().window_size, 12);
    assert!(matches!(
        SwinConfig::preset("huge"),
        Err(SwinConfigError::UnknownPreset(_))
    ));
    let bad = SwinConfig::tiny().with_num_heads(vec![3, 6, 12]);
    assert!(matches!(bad.validate(), Err(SwinConfigError::Invalid(_))));
    let bad = SwinConfig::tiny().with_num_heads(vec![5, 6, 12, 24]);
    assert!(bad.validate().is_err());
}

#[test]
fn window_partition_round_trip_and_order() {
    let device = dev();
    let (b, h, w, c, m) = (2, 8, 12, 3, 4);
    let values: Vec<f32> = (0..b * h * w * c).map(|i| i as f32).collect();
    let x = Tensor::<4>::from_data(TensorData::new(values.clone(), [b, h, w, c]), &device);
    let windows = window_partition(x, m);
    assert_eq!(windows.dims(), [b * (h / m) * (w / m), m * m, c]);
    let wv = to_vec(windows.clone());
    // Window (bi, wy, wx), token t = (ty, tx) holds pixel (bi, wy·m + ty, wx·m + tx).
    let (nh, nw) = (h / m, w / m);
    for bi in 0..b {
        for wy in 0..nh {
            for wx in 0..nw {
                for t in 0..m * m {
                    for ch in 0..c {
                        let win = (bi * nh + wy) * nw + wx;
                        let got = wv[(win * m * m + t) * c + ch];
                        let (y, x) = (wy * m + t / m, wx * m + t % m);
                        assert_eq!(got, values[((bi * h + y) * w + x) * c + ch]);
                    }
                }
            }
        }
    }
    assert_eq!(to_vec(window_reverse(windows, m, h, w)), values);
}

#[test]
fn relative_position_index_matches_the_reference_formula() {
    let m = 3;
    let idx = relative_position_index(m);
    assert_eq!(idx.len(), 81);
    // Same token: offset (0, 0) → centre of the 5×5 table.
    assert_eq!(idx[0], 12);
    // Query (0,0), key (2,2): offset (−2, −2) → row 0.
    assert_eq!(idx[8], 0);
    // Query (2,2), key (0,0): offset (2, 2) → last row.
    assert_eq!(idx[8 * 9], 24);
    assert!(idx.iter().all(|&i| (0..25).contains(&i)));
}

/// The reference's region labelling, built the way the reference does it: slices
/// `[0, −M)`, `[−M, −s)`, `[−s, ∞)` on each axis of the shifted map, a counter over (row slice,
/// column slice) pairs written into an image.
fn reference_labels(hp: usize, wp: usize, m: usize, s: usize) -> Vec<Vec<i32>> {
    let slices = |len: usize| [(0, len - m), (len - m, len - s), (len - s, len)];
    let mut img = vec![vec![0i32; wp]; hp];
    let mut cnt = 0;
    for (h0, h1) in slices(hp) {
        for (w0, w1) in slices(wp) {
            for row in img.iter_mut().take(h1).skip(h0) {
                for v in row.iter_mut().take(w1).skip(w0) {
                    *v = cnt;
                }
            }
            cnt += 1;
        }
    }
    img
}

#[test]
fn shifted_window_mask_equals_the_reference_region_labelling() {
    for (hp, wp, m, s) in [(8, 8, 4, 2), (8, 12, 4, 2), (14, 7, 7, 3)] {
        let img = reference_labels(hp, wp, m, s);
        let n = m * m;
        let mask = shifted_window_mask(hp, wp, m, s);
        assert_eq!(mask.len(), (hp / m) * (wp / m) * n * n);
        let mut k = 0;
        for wy in 0..hp / m {
            for wx in 0..wp / m {
                for i in 0..n {
                    for j in 0..n {
                        let li = img[wy * m + i / m][wx * m + i % m];
                        let lj = img[wy * m + j / m][wx * m + j % m];
                        let want = if li == lj { 0.0 } else { -100.0 };
                        assert_eq!(mask[k], want, "window ({wy},{wx}) i {i} j {j}");
                        k += 1;
                    }
                }
            }
        }
    }
    // The 8×8, M 4, shift 2 case: the top-left window is unmasked, the bottom-right one has
    // four regions.
    let mask = shifted_window_mask(8, 8, 4, 2);
    assert!(mask[..256].iter().all(|&v| v == 0.0));
    assert_eq!(
        mask[3 * 256..].iter().filter(|&&v| v == 0.0).count(),
        4 * 16
    );
}

/// The attention branch of a block computed directly: LayerNorm, zero padding to the window grid,
/// cyclic shift, per-window multi-head attention with relative position bias and the reference
/// mask, unshift, crop — with plain loops over `Vec<f32>` and the block's own weights.
fn direct_attention_branch(block: &SwinBlock, x: &[f32], dims: [usize; 4]) -> Vec<f32> {
    let [b, h, w, c] = dims;
    let attn = &block.attn;
    let m = attn.window_size;
    let s = block.shift;
    let heads = attn.num_heads;
    let d = c / heads;
    let n = m * m;
    let (hp, wp) = (h.div_ceil(m) * m, w.div_ceil(m) * m);
    let gamma = to_vec(block.norm1.gamma.val());
    let beta = to_vec(block.norm1.beta.as_ref().unwrap().val());
    let wqkv = to_vec(attn.qkv.weight.val()); // [c, 3c]
    let bqkv = to_vec(attn.qkv.bias.as_ref().unwrap().val());
    let wproj = to_vec(attn.proj.weight.val()); // [c, c]
    let bproj = to_vec(attn.proj.bias.as_ref().unwrap().val());
    let table = to_vec(attn.relative_position_bias_table.val()); // [(2m−1)², heads]
    let labels = reference_labels(hp, wp, m, s.max(1));

    // LayerNorm then zero padding, in the unshifted padded frame.
    let mut y = vec![0f32; b * hp * wp * c];
    for bi in 0..b {
        for py in 0..h {
            for px in 0..w {
                let src = &x[((bi * h + py) * w + px) * c..][..c];
                let mean = src.iter().sum::<f32>() / c as f32;
                let var = src.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / c as f32;
                let dst = &mut y[((bi * hp + py) * wp + px) * c..][..c];
                for ch in 0..c {
                    dst[ch] = (src[ch] - mean) / (var + 1e-5).sqrt() * gamma[ch] + beta[ch];
                }
            }
        }
    }
    // Token at shifted position (sy, sx) comes from padded position ((sy+s)%hp, (sx+s)%wp).
    let orig = |sy: usize, sx: usize| ((sy + s) % hp, (sx + s) % wp);
    let mut out = vec![0f32; b * h * w * c];
    for bi in 0..b {
        // q, k, v of every padded position.
        let mut qkv = vec![0f32; hp * wp * 3 * c];
        for p in 0..hp * wp {
            let src = &y[(bi * hp * wp + p) * c..][..c];
            for o in 0..3 * c {
                let mut acc = bqkv[o];
                for i in 0..c {
                    acc += src[i] * wqkv[i * 3 * c + o];
                }
                qkv[p * 3 * c + o] = acc;
            }
        }
        for wy in 0..hp / m {
            for wx in 0..wp / m {
                for i in 0..n {
                    let (siy, six) = (wy * m + i / m, wx * m + i % m);
                    let (qy, qx) = orig(siy, six);
                    let mut head_out = vec![0f32; c];
                    for hd in 0..heads {
                        let mut logits = vec![0f32; n];
                        for (j, logit) in logits.iter_mut().enumerate() {
                            let (sjy, sjx) = (wy * m + j / m, wx * m + j % m);
                            let (ky, kx) = orig(sjy, sjx);
                            let mut dot = 0f32;
                            for e in 0..d {
                                dot += qkv[(qy * wp + qx) * 3 * c + hd * d + e]
                                    * qkv[(ky * wp + kx) * 3 * c + c + hd * d + e];
                            }
                            let dy = (i / m) as i64 - (j / m) as i64 + m as i64 - 1;
                            let dx = (i % m) as i64 - (j % m) as i64 + m as i64 - 1;
                            let row = (dy * (2 * m as i64 - 1) + dx) as usize;
                            let mut l = dot / (d as f32).sqrt() + table[row * heads + hd];
                            if s > 0 && labels[siy][six] != labels[sjy][sjx] {
                                l -= 100.0;
                            }
                            *logit = l;
                        }
                        let mx = logits.iter().cloned().fold(f32::MIN, f32::max);
                        let ex: Vec<f32> = logits.iter().map(|l| (l - mx).exp()).collect();
                        let z: f32 = ex.iter().sum();
                        for (j, e_j) in ex.iter().enumerate() {
                            let (ky, kx) = orig(wy * m + j / m, wx * m + j % m);
                            for e in 0..d {
                                head_out[hd * d + e] +=
                                    e_j / z * qkv[(ky * wp + kx) * 3 * c + 2 * c + hd * d + e];
                            }
                        }
                    }
                    if qy < h && qx < w {
                        let dst = &mut out[((bi * h + qy) * w + qx) * c..][..c];
                        for o in 0..c {
                            let mut acc = bproj[o];
                            for (i2, hv) in head_out.iter().enumerate() {
                                acc += hv * wproj[i2 * c + o];
                            }
                            dst[o] = acc;
                        }
                    }
                }
            }
        }
    }
    out
}

fn check_attention_branch(h: usize, w: usize, shifted: bool) {
    let device = dev();
    device.seed(7);
    // Width 8, 2 heads, window 4: one stage of two blocks (regular, shifted).
    let cfg = SwinConfig::nano()
        .with_embed_dim(8)
        .with_depths(vec![2])
        .with_num_heads(vec![2])
        .with_window_size(4)
        .with_init_std(0.3);
    let model = cfg.init(&device);
    let block = &model.stages[0].blocks[usize::from(shifted)];
    assert_eq!(block.shift, if shifted { 2 } else { 0 });
    let dims = [2, h, w, 8];
    let x = Tensor::<4>::random(dims, Distribution::Normal(0.0, 1.0), &device);
    let xv = to_vec(x.clone());
    let (hp, wp) = (h.div_ceil(4) * 4, w.div_ceil(4) * 4);
    let nw = (hp / 4) * (wp / 4);
    let mask = Tensor::<3>::from_data(
        TensorData::new(shifted_window_mask(hp, wp, 4, 2), [nw, 16, 16]),
        &device,
    );
    let got = to_vec(block.attention_branch(x, Some(mask)));
    let want = direct_attention_branch(block, &xv, dims);
    assert_eq!(got.len(), want.len());
    let worst = got
        .iter()
        .zip(&want)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(worst < 1e-4, "max |burn − direct| = {worst}");
}

#[test]
fn shifted_window_attention_equals_direct_masked_attention() {
    check_attention_branch(8, 8, true);
}

#[test]
fn shifted_window_attention_with_padding_equals_direct() {
    check_attention_branch(6, 7, true);
}

#[test]
fn regular_window_attention_equals_direct() {
    check_attention_branch(8, 12, false);
}

#[test]
fn patch_merging_equals_direct_concat_norm_reduce() {
    let device = dev();
    device.seed(3);
    let model = SwinConfig::nano()
        .with_embed_dim(4)
        .with_depths(vec![1, 1])
        .with_num_heads(vec![1, 1])
        .with_init_std(0.3)
        .init(&device);
    let merge = &model.merges[0];
    let (b, h, w, c) = (1, 4, 5, 4); // odd width: zero-padded to 6
    let x = Tensor::<4>::random([b, h, w, c], Distribution::Normal(0.0, 1.0), &device);
    let xv = to_vec(x.clone());
    let got = merge.forward(x);
    assert_eq!(got.dims(), [1, 2, 3, 8]);
    let got = to_vec(got);
    let gamma = to_vec(merge.norm.gamma.val());
    let beta = to_vec(merge.norm.beta.as_ref().unwrap().val());
    let wr = to_vec(merge.reduction.weight.val()); // [4c, 2c]
    assert!(merge.reduction.bias.is_none());
    let px = |y: usize, x: usize, ch: usize| {
        if y < h && x < w {
            xv[(y * w + x) * c + ch]
        } else {
            0.0
        }
    };
    for oy in 0..2 {
        for ox in 0..3 {
            // Reference order: x[0::2, 0::2], x[1::2, 0::2], x[0::2, 1::2], x[1::2, 1::2].
            let mut cat = Vec::new();
            for (dy, dx) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
                for ch in 0..c {
                    cat.push(px(2 * oy + dy, 2 * ox + dx, ch));
                }
            }
            let mean = cat.iter().sum::<f32>() / 16.0;
            let var = cat.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / 16.0;
            let normed: Vec<f32> = (0..16)
                .map(|i| (cat[i] - mean) / (var + 1e-5).sqrt() * gamma[i] + beta[i])
                .collect();
            for o in 0..8 {
                let want: f32 = (0..16).map(|i| normed[i] * wr[i * 8 + o]).sum();
                let g = got[(oy * 3 + ox) * 8 + o];
                assert!((g - want).abs() < 1e-4, "({oy},{ox},{o}): {g} vs {want}");
            }
        }
    }
}
