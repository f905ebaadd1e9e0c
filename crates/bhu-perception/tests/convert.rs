//! Loading weights converted from official checkpoints.
//!
//! `tests/data/tiny_bhu.safetensors` and `tests/data/golden.json` come from
//!
//! ```text
//! python3 reference/convert_weights.py --make-test-fixture crates/bhu-perception/tests/data
//! ```
//!
//! which builds a tiny Swin (embed 8, depths [2, 1, 1, 1], heads [1, 2, 2, 4], window 7) and a tiny
//! MaskDINO pixel decoder (d_model 16, 1 layer, 2 heads, 2 points, FFN 32, mask_dim 8,
//! GroupNorm 4, 4 levels: res3-res5 + 1 extra) as ports of the official PyTorch code with the official module names
//! (MaskDINO's `backbone/swin.py` and `pixel_decoder/maskdino_encoder.py`), seeded and perturbed,
//! saves it as a MaskDINO model checkpoint (`backbone.*`, `sem_seg_head.pixel_decoder.*`, plus
//! keys the converter must skip), converts it to bhu's names and layouts, and records the
//! official forward pass on a formula image: the 4 stage outputs, the mask features and the 4
//! multi-scale maps (sum, sum of |x|, a few values). Here bhu loads the file (strictly, by parts)
//! and must reproduce them. No torch is needed.
//!
//! Also: a missing, an unexpected and a wrong-shape tensor are each an error naming it, a
//! tensor outside the loaded parts is unexpected even where the module has it, a file with
//! one part loads into that part only, and `train` with `init_weights` (`bhu train
//! --init-weights`) starts a fresh run from the file (or refuses a bad file before creating the
//! run directory).

use std::path::{Path, PathBuf};

use bhu_perception::checkpoint::{load_safetensors, load_safetensors_parts, safetensors_parts};
use bhu_perception::config::PerceptionConfig;
use bhu_perception::pixel_decoder::{PixelDecoder, PixelDecoderConfig};
use bhu_perception::swin::{SwinBackbone, SwinConfig};
use bhu_perception::train::{train, Quiet, TrainOptions};
use bhu_scene::nuscenes::fixture::write_tiny_dataset;
use burn::module::Module;
use burn::nn::{Linear, LinearConfig};
use burn::tensor::{Device, Tensor, TensorData};
use serde_json::Value;

/// The converted parts under `BhuModel`'s field names, plus one part the file does not have.
#[derive(Module, Debug)]
struct Parts {
    backbone: SwinBackbone,
    pixel_decoder: PixelDecoder,
    lift: Linear,
}

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

fn golden() -> Value {
    serde_json::from_str(&std::fs::read_to_string(data("golden.json")).unwrap()).unwrap()
}

fn swin_config() -> SwinConfig {
    SwinConfig::new()
        .with_embed_dim(8)
        .with_depths(vec![2, 1, 1, 1])
        .with_num_heads(vec![1, 2, 2, 4])
        .with_window_size(7)
}

fn decoder_config() -> PixelDecoderConfig {
    PixelDecoderConfig::new(vec![8, 16, 32, 64])
        .with_d_model(16)
        .with_encoder_layers(1)
        .with_heads(2)
        .with_points(2)
        .with_dim_feedforward(32)
        .with_mask_dim(8)
        .with_group_norm_groups(4)
        .with_total_levels(4)
}

fn fresh(device: &Device) -> Parts {
    Parts {
        backbone: swin_config().init(device),
        pixel_decoder: decoder_config().init(device),
        lift: LinearConfig::new(4, 4).init(device),
    }
}

/// `fixture_image` of convert_weights.py: x[c, r, k] = 0.8·sin(0.37·r + 0.23·k + 1.3·c) +
/// 0.2·cos(0.11·r·k / (1 + c)) in f64, rounded to f32; `[1, 3, h, w]`.
fn fixture_image(h: usize, w: usize, device: &Device) -> Tensor<4> {
    let mut v = Vec::with_capacity(3 * h * w);
    for c in 0..3 {
        for r in 0..h {
            for k in 0..w {
                let (c, r, k) = (c as f64, r as f64, k as f64);
                let x = 0.8 * (0.37 * r + 0.23 * k + 1.3 * c).sin()
                    + 0.2 * (0.11 * r * k / (1.0 + c)).cos();
                v.push(x as f32);
            }
        }
    }
    Tensor::from_data(TensorData::new(v, [1, 3, h, w]), device)
}

/// Compares a tensor with a golden summary: shape, sum and sum of |x| within 1e-4 of the sum of
/// |x|, and the values within 1e-4·max(1, |v|).
fn check(name: &str, t: Tensor<4>, g: &Value) {
    let shape: Vec<usize> = t.dims().to_vec();
    let want: Vec<usize> = g["shape"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    assert_eq!(shape, want, "{name}: shape");
    let v: Vec<f32> = t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap();
    let sum: f64 = v.iter().map(|&x| x as f64).sum();
    let abs_sum: f64 = v.iter().map(|&x| (x as f64).abs()).sum();
    let g_abs = g["abs_sum"].as_f64().unwrap();
    let tol = 1e-4 * g_abs.max(1.0);
    assert!(
        (sum - g["sum"].as_f64().unwrap()).abs() <= tol,
        "{name}: sum {sum} vs golden {}",
        g["sum"]
    );
    assert!(
        (abs_sum - g_abs).abs() <= tol,
        "{name}: sum of |x| {abs_sum} vs golden {g_abs}"
    );
    let indices = g["indices"].as_array().unwrap();
    let values = g["values"].as_array().unwrap();
    for (i, want) in indices.iter().zip(values) {
        let (i, want) = (i.as_u64().unwrap() as usize, want.as_f64().unwrap());
        let got = v[i] as f64;
        assert!(
            (got - want).abs() <= 1e-4 * want.abs().max(1.0),
            "{name}[{i}]: {got} vs golden {want}"
        );
    }
}

#[test]
fn golden_config_matches_the_test_config() {
    let g = golden();
    let ints = |v: &Value| -> Vec<u64> {
        v.as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_u64().unwrap())
            .collect()
    };
    let (s, d) = (swin_config(), decoder_config());
    assert_eq!(g["swin"]["embed_dim"].as_u64(), Some(s.embed_dim as u64));
    assert_eq!(ints(&g["swin"]["depths"]), [2, 1, 1, 1]);
    assert_eq!(ints(&g["swin"]["num_heads"]), [1, 2, 2, 4]);
    assert_eq!(
        g["swin"]["window_size"].as_u64(),
        Some(s.window_size as u64)
    );
    assert_eq!(g["decoder"]["conv_dim"].as_u64(), Some(d.d_model as u64));
    assert_eq!(g["decoder"]["mask_dim"].as_u64(), Some(d.mask_dim as u64));
    assert_eq!(g["decoder"]["nheads"].as_u64(), Some(d.heads as u64));
    assert_eq!(g["decoder"]["n_points"].as_u64(), Some(d.points as u64));
    assert_eq!(g["decoder"]["ffn"].as_u64(), Some(d.dim_feedforward as u64));
    assert_eq!(
        g["decoder"]["enc_layers"].as_u64(),
        Some(d.encoder_layers as u64)
    );
    assert_eq!(
        g["decoder"]["groups"].as_u64(),
        Some(d.group_norm_groups as u64)
    );
    assert_eq!(
        g["decoder"]["total_levels"].as_u64(),
        Some(d.total_levels as u64)
    );
}

#[test]
fn converted_official_weights_reproduce_the_official_outputs() {
    let device = Device::flex();
    let file = data("tiny_bhu.safetensors");
    assert_eq!(
        safetensors_parts(&file).unwrap(),
        ["backbone", "pixel_decoder"]
    );
    let mut m = fresh(&device);
    load_safetensors_parts(&mut m, &file, &["backbone", "pixel_decoder"]).unwrap();
    let g = golden();
    let image: Vec<usize> = g["image"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap() as usize)
        .collect();
    let x = fixture_image(image[2], image[3], &device);
    let feats = m.backbone.forward(x);
    assert_eq!(feats.len(), 4);
    for (i, f) in feats.iter().enumerate() {
        check(&format!("stage {i}"), f.clone(), &g["stages"][i]);
    }
    let out = m.pixel_decoder.forward(feats);
    check("mask_features", out.mask_features, &g["mask_features"]);
    assert_eq!(out.multi_scale_features.len(), 4);
    for (l, f) in out.multi_scale_features.into_iter().enumerate() {
        check(
            &format!("multi_scale_features[{l}]"),
            f,
            &g["multi_scale_features"][l],
        );
    }
}

/// A SafeTensors file as (name, dtype, shape, bytes), in file order.
type Entries = Vec<(String, String, Vec<usize>, Vec<u8>)>;

fn read_entries(path: &Path) -> Entries {
    let bytes = std::fs::read(path).unwrap();
    let n = u64::from_le_bytes(bytes[..8].try_into().unwrap()) as usize;
    let header: serde_json::Map<String, Value> = serde_json::from_slice(&bytes[8..8 + n]).unwrap();
    let data = &bytes[8 + n..];
    let mut out = Vec::new();
    for (name, info) in header {
        if name == "__metadata__" {
            continue;
        }
        let off = info["data_offsets"].as_array().unwrap();
        let (b, e) = (
            off[0].as_u64().unwrap() as usize,
            off[1].as_u64().unwrap() as usize,
        );
        let shape = info["shape"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap() as usize)
            .collect();
        let dtype = info["dtype"].as_str().unwrap().to_string();
        out.push((name, dtype, shape, data[b..e].to_vec()));
    }
    out
}

fn write_entries(path: &Path, entries: &Entries) {
    let mut header = serde_json::Map::new();
    let mut data = Vec::new();
    for (name, dtype, shape, bytes) in entries {
        header.insert(
            name.clone(),
            serde_json::json!({
                "dtype": dtype,
                "shape": shape,
                "data_offsets": [data.len(), data.len() + bytes.len()],
            }),
        );
        data.extend_from_slice(bytes);
    }
    let mut text = serde_json::to_vec(&Value::Object(header)).unwrap();
    while !text.len().is_multiple_of(8) {
        text.push(b' ');
    }
    let mut out = (text.len() as u64).to_le_bytes().to_vec();
    out.extend_from_slice(&text);
    out.extend_from_slice(&data);
    std::fs::write(path, out).unwrap();
}

/// Loads a rewritten copy of the fixture into the parts and returns the error message.
fn load_variant(edit: impl FnOnce(&mut Entries)) -> String {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("variant.safetensors");
    let mut entries = read_entries(&data("tiny_bhu.safetensors"));
    edit(&mut entries);
    write_entries(&path, &entries);
    let mut m = fresh(&Device::flex());
    load_safetensors_parts(&mut m, &path, &["backbone", "pixel_decoder"])
        .unwrap_err()
        .to_string()
}

fn f32_bytes(n: usize) -> Vec<u8> {
    (0..n).flat_map(|i| (i as f32).to_le_bytes()).collect()
}

#[test]
fn a_missing_tensor_is_an_error_naming_it() {
    let name = "backbone.stages.1.blocks.0.attn.qkv.weight";
    let err = load_variant(|e| e.retain(|(n, ..)| n != name));
    assert!(err.contains(&format!("missing: {name}")), "{err}");
    assert_eq!(err.lines().count(), 2, "only that tensor: {err}");
}

#[test]
fn an_unexpected_tensor_is_an_error_naming_it() {
    let name = "pixel_decoder.encoder.layers.1.norm1.gamma";
    let err = load_variant(|e| e.push((name.into(), "F32".into(), vec![16], f32_bytes(16))));
    assert!(err.contains(&format!("unexpected: {name}")), "{err}");
    assert_eq!(err.lines().count(), 2, "only that tensor: {err}");
}

#[test]
fn a_tensor_outside_the_parts_is_unexpected_even_if_the_module_has_it() {
    let err = load_variant(|e| {
        e.push((
            "lift.weight".into(),
            "F32".into(),
            vec![4, 4],
            f32_bytes(16),
        ))
    });
    assert!(err.contains("unexpected: lift.weight"), "{err}");
    assert_eq!(err.lines().count(), 2, "only that tensor: {err}");
}

#[test]
fn a_wrong_shape_is_an_error_naming_the_tensor() {
    let name = "pixel_decoder.level_embed";
    let err = load_variant(|e| {
        let entry = e.iter_mut().find(|(n, ..)| n == name).unwrap();
        assert_eq!(entry.2, [4, 16]);
        entry.2 = vec![16, 4];
    });
    assert!(err.contains(name), "{err}");
    assert!(err.to_lowercase().contains("shape"), "{err}");
    assert_eq!(err.lines().count(), 2, "only that tensor: {err}");
}

#[test]
fn a_one_part_file_loads_into_that_part_only() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("backbone.safetensors");
    let mut entries = read_entries(&data("tiny_bhu.safetensors"));
    entries.retain(|(n, ..)| n.starts_with("backbone."));
    write_entries(&path, &entries);
    assert_eq!(safetensors_parts(&path).unwrap(), ["backbone"]);

    let device = Device::flex();
    let mut m = fresh(&device);
    let decoder_before = m.pixel_decoder.level_embed.val().into_data();
    let lift_before = m.lift.weight.val().into_data();
    load_safetensors_parts(&mut m, &path, &["backbone"]).unwrap();
    assert_eq!(
        m.pixel_decoder.level_embed.val().into_data(),
        decoder_before
    );
    assert_eq!(m.lift.weight.val().into_data(), lift_before);
    let table = entries
        .iter()
        .find(|(n, ..)| n == "backbone.stages.0.blocks.1.attn.relative_position_bias_table")
        .unwrap();
    let want: Vec<f32> = table
        .3
        .chunks(4)
        .map(|b| f32::from_le_bytes(b.try_into().unwrap()))
        .collect();
    let got: Vec<f32> = m.backbone.stages[0].blocks[1]
        .attn
        .relative_position_bias_table
        .val()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert_eq!(got, want);

    // The whole-model loader is strict about the rest; asking for a part the file lacks
    // reports its tensors missing.
    let mut m = fresh(&device);
    let err = load_safetensors(&mut m, &path).unwrap_err().to_string();
    assert!(err.contains("missing: pixel_decoder.level_embed"), "{err}");
    assert!(err.contains("missing: lift.weight"), "{err}");
    let err = load_safetensors_parts(&mut m, &path, &["backbone", "pixel_decoder"])
        .unwrap_err()
        .to_string();
    assert!(err.contains("missing: pixel_decoder.level_embed"), "{err}");
    assert!(!err.contains("lift"), "{err}");
}

/// The whole model with the fixture's backbone and pixel decoder (the rest as tests/model.rs's
/// tiny model).
const FIXTURE_MODEL: &str = r#"
preset = "nano"
range = "long"
[backbone]
embed_dim = 8
depths = [2, 1, 1, 1]
num_heads = [1, 2, 2, 4]
window_size = 7
[pixel_decoder]
d_model = 16
encoder_layers = 1
heads = 2
points = 2
dim_feedforward = 32
mask_dim = 8
group_norm_groups = 4
total_levels = 4
[lift]
bev_channels = 4
bins = { kind = "ground", height_min_m = 0.0, height_max_m = 4.0, bins = 8 }
[temporal]
latent_dim = 8
num_features = [4, 8]
num_blocks = 1
[train]
epochs = 1
seed = 5
"#;

#[test]
fn train_with_init_weights_starts_from_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let data_dir = dir.path().join("data");
    write_tiny_dataset(&data_dir).unwrap();
    let cfg = PerceptionConfig::from_toml(FIXTURE_MODEL).unwrap();
    let run = |out: &Path, init: PathBuf| {
        train(
            &cfg,
            &TrainOptions {
                data: data_dir.clone(),
                out: out.to_path_buf(),
                resume: false,
                max_steps: Some(0), // checkpoint before the first step: the initial weights
                init_weights: Some(init),
                device: Device::flex(),
            },
            &mut Quiet,
        )
    };
    let out = dir.path().join("run");
    assert!(run(&out, data("tiny_bhu.safetensors")).unwrap().is_none());
    let saved = read_entries(&out.join("model.safetensors"));
    let file = read_entries(&data("tiny_bhu.safetensors"));
    for (name, _, shape, bytes) in &file {
        let s = saved
            .iter()
            .find(|(n, ..)| n == name)
            .unwrap_or_else(|| panic!("{name} not in the run's checkpoint"));
        assert_eq!((&s.2, &s.3), (shape, bytes), "{name}");
    }
    assert!(saved.iter().any(|(n, ..)| n.starts_with("temporal.")));

    // A file that does not fit is refused with the tensor's name, before the run starts.
    let bad = dir.path().join("bad.safetensors");
    let mut entries = file.clone();
    entries.retain(|(n, ..)| n != "pixel_decoder.mask_features.bias");
    write_entries(&bad, &entries);
    let out = dir.path().join("refused");
    let err = run(&out, bad).unwrap_err().to_string();
    assert!(
        err.contains("missing: pixel_decoder.mask_features.bias"),
        "{err}"
    );
    assert!(!out.exists(), "no run directory for a refused file");
}
