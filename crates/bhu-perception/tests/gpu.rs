//! The GPU backend against the Flex CPU backend, on the tiny model (every stage present: the
//! receiver's interpolation, Swin, the pixel decoder's deformable attention, lift–splat, the
//! temporal decoder, the losses) and on φ_RGB: forward outputs, the loss, every parameter's
//! gradient, two training steps, and checkpoints written on one device and read on the other.
//!
//! Built only with a GPU feature: `cargo test -p bhu-perception --features wgpu --test gpu`.
//! CI runs it on Mesa's lavapipe (a Vulkan driver on the CPU: the same shaders and host–device
//! traffic as a GPU). On the CPU, bhu's own kernels replace burn's operations; on the GPU burn's
//! run, so the two agree to rounding, not bit for bit: the tolerances below are relative L2 norms
//! per tensor.
#![cfg(any(feature = "wgpu", feature = "gpu", feature = "cuda"))]

use bhu_perception::checkpoint::{load_safetensors, save_safetensors};
use bhu_perception::config::PerceptionConfig;
use bhu_perception::data::{Example, ExampleBuilder, UplinkConfig};
use bhu_perception::importance::{bce_with_logits, ImportanceNetConfig};
use bhu_perception::model::{make_batch, BhuModel};
use bhu_perception::train::{train, Quiet, TrainOptions};
use bhu_perception::{gpu_device, Device};
use bhu_scene::nuscenes::fixture::write_tiny_dataset;
use bhu_scene::nuscenes::{Dataset, Split};
use burn::module::{Module, ModuleVisitor, Param};
use burn::tensor::{Gradients, Tensor, TensorData};

/// Forward outputs and losses: ‖cpu − gpu‖₂ ≤ FORWARD_TOL·‖cpu‖₂.
const FORWARD_TOL: f64 = 1e-4;
/// Gradients (one backward pass through ~100 layers in f32, with ReLU/LeakyReLU kinks that a
/// rounding difference can move): ‖cpu − gpu‖₂ ≤ GRAD_TOL·‖cpu‖₂ per parameter.
const GRAD_TOL: f64 = 1e-3;

const TINY: &str = concat!(
    include_str!("data/tiny_model.toml"),
    "[train]\nepochs = 1\nseed = 3\n"
);

fn tiny() -> PerceptionConfig {
    PerceptionConfig::from_toml(TINY).expect("tiny config")
}

fn gpu() -> Device {
    gpu_device().expect("a GPU feature is built")
}

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
}

/// ‖a − b‖₂ / ‖a‖₂ (0 when both are zero).
fn rel_l2(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let (mut d, mut n) = (0f64, 0f64);
    for (&x, &y) in a.iter().zip(b) {
        d += (x as f64 - y as f64).powi(2);
        n += (x as f64).powi(2);
    }
    if n == 0.0 {
        d.sqrt()
    } else {
        (d / n).sqrt()
    }
}

fn assert_close(what: &str, cpu: &[f32], gpu: &[f32], tol: f64) {
    assert!(
        cpu.iter().all(|v| v.is_finite()),
        "{what}: CPU values finite"
    );
    let e = rel_l2(cpu, gpu);
    assert!(
        e <= tol,
        "{what}: relative L2 difference {e:.3e} > {tol:.0e}"
    );
}

/// Every parameter's gradient close on both devices; parameters without one (BatchNorm's
/// running statistics) must lack it on both. Returns how many were compared.
fn assert_grads_close(what: &str, cpu: &[Option<Vec<f32>>], gpu: &[Option<Vec<f32>>]) -> usize {
    assert_eq!(cpu.len(), gpu.len());
    let mut compared = 0;
    for (k, (c, g)) in cpu.iter().zip(gpu).enumerate() {
        match (c, g) {
            (Some(c), Some(g)) => {
                assert_close(&format!("{what} {k}"), c, g, GRAD_TOL);
                compared += 1;
            }
            (None, None) => {}
            _ => panic!("{what} {k}: a gradient on one device only"),
        }
    }
    compared
}

/// One training example of the fixture dataset at κ = 0.25 (the Top-K masks and the
/// interpolation are exercised).
fn example(data: &std::path::Path) -> (PerceptionConfig, Example) {
    write_tiny_dataset(data).unwrap();
    let ds = Dataset::open(data).unwrap();
    let cfg = tiny();
    let uplink = UplinkConfig {
        kappa: 0.25,
        ..UplinkConfig::default()
    };
    let mut builder = ExampleBuilder::new(&ds, &[0, 2], cfg.grid().unwrap(), uplink).unwrap();
    let seqs = builder.sequences(Split::Train).unwrap();
    let ex = builder.build(&seqs[0]).unwrap();
    (cfg, ex)
}

/// The CPU-seeded weights, saved and loaded onto `device` (the checkpoint path across devices).
fn model_on(cfg: &PerceptionConfig, weights: &std::path::Path, device: &Device) -> BhuModel {
    let mut m = cfg.init(device).unwrap();
    load_safetensors(&mut m, weights).unwrap();
    m
}

/// Every float parameter's values (visit order).
fn params<M: Module>(m: &M) -> Vec<Vec<f32>> {
    struct Collect(Vec<Vec<f32>>);
    impl ModuleVisitor for Collect {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            self.0.push(to_vec(p.val()));
        }
    }
    let mut c = Collect(Vec::new());
    m.visit(&mut c);
    c.0
}

/// Every float parameter's gradient (visit order; None where a parameter got none).
fn grads<M: Module>(m: &M, g: &Gradients) -> Vec<Option<Vec<f32>>> {
    struct Collect<'a>(&'a Gradients, Vec<Option<Vec<f32>>>);
    impl ModuleVisitor for Collect<'_> {
        fn visit_float<const D: usize>(&mut self, p: &Param<Tensor<D>>) {
            self.1.push(p.val().grad(self.0).map(to_vec));
        }
    }
    let mut c = Collect(g, Vec::new());
    m.visit(&mut c);
    c.1
}

/// Forward outputs, the loss terms and every gradient of the whole model agree; a checkpoint
/// written from the GPU model reads back on the CPU with the same values.
#[test]
fn model_forward_and_backward_equal_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let (cfg, ex) = example(&dir.path().join("data"));
    let weights = dir.path().join("init.safetensors");
    save_safetensors(&cfg.init_seeded(11, &Device::flex()).unwrap(), &weights).unwrap();

    let run = |device: Device| {
        let model = model_on(&cfg, &weights, &device);
        let batch = make_batch(&[&ex], &cfg, &device).unwrap();
        let out = model.forward(&batch).unwrap();
        let terms = model.loss(&out, &batch);
        let seg = to_vec(out.segmentation);
        let flow = to_vec(out.flow);
        let loss = to_vec(terms.total.clone());
        let g = grads(&model, &terms.total.backward());
        (seg, flow, loss, g, model)
    };
    let (seg_c, flow_c, loss_c, grads_c, _) = run(Device::flex().autodiff());
    let (seg_g, flow_g, loss_g, grads_g, model_g) = run(gpu().autodiff());
    assert_close("segmentation logits", &seg_c, &seg_g, FORWARD_TOL);
    assert_close("flow", &flow_c, &flow_g, FORWARD_TOL);
    assert_close("loss", &loss_c, &loss_g, FORWARD_TOL);
    let compared = assert_grads_close("gradient of parameter", &grads_c, &grads_g);
    assert!(compared > 50, "{compared} gradients compared");

    // GPU → file → CPU: the same parameter values, bit for bit.
    let back = dir.path().join("from_gpu.safetensors");
    save_safetensors(&model_g, &back).unwrap();
    let on_cpu = model_on(&cfg, &back, &Device::flex());
    assert_eq!(params(&on_cpu), params(&model_g));
}

/// Two steps of `bhu train`'s loop (AdamW, clipping, BatchNorm statistics) from the same
/// weights: the same per-step losses and nearly the same weights; the GPU run's checkpoint loads
/// on the CPU.
#[test]
fn training_steps_equal_the_cpu() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let (cfg, _) = example(&data);
    let weights = dir.path().join("init.safetensors");
    save_safetensors(&cfg.init_seeded(5, &Device::flex()).unwrap(), &weights).unwrap();
    let run = |name: &str, device: Device| {
        let out = dir.path().join(name);
        train(
            &cfg,
            &TrainOptions {
                data: data.clone(),
                out: out.clone(),
                resume: false,
                max_steps: Some(2),
                init_weights: Some(weights.clone()),
                device,
            },
            &mut Quiet,
        )
        .unwrap();
        out
    };
    let cpu = run("cpu", Device::flex());
    let gpu_run = run("gpu", gpu());
    // steps.csv: step, epoch, loss, seg, flow, grad norm (then wall time).
    let rows = |p: &std::path::Path| -> Vec<Vec<f32>> {
        std::fs::read_to_string(p.join("steps.csv"))
            .unwrap()
            .lines()
            .skip(1)
            .map(|l| l.split(',').take(6).map(|v| v.parse().unwrap()).collect())
            .collect()
    };
    let (rc, rg) = (rows(&cpu), rows(&gpu_run));
    assert_eq!(rc.len(), 2);
    assert_eq!(rc.len(), rg.len());
    for (a, b) in rc.iter().zip(&rg) {
        assert_eq!(a[..2], b[..2]);
        assert_close("loss, seg, flow", &a[2..5], &b[2..5], FORWARD_TOL);
        assert_close("gradient norm", &a[5..6], &b[5..6], GRAD_TOL);
    }
    // An AdamW step moves a weight by at most ≈ lr, whatever the gradient's size, so a gradient
    // sign that differs by rounding can move one weight by 2·lr: compare the weights' change.
    let init = params(&model_on(&cfg, &weights, &Device::flex()));
    let wc = params(&model_on(
        &cfg,
        &cpu.join("model.safetensors"),
        &Device::flex(),
    ));
    let wg = params(&model_on(
        &cfg,
        &gpu_run.join("model.safetensors"),
        &Device::flex(),
    ));
    let lr = cfg.train.learning_rate as f32;
    let (mut moved, mut off) = (0usize, 0usize);
    for ((i, c), g) in init.iter().zip(&wc).zip(&wg) {
        for ((&i, &c), &g) in i.iter().zip(c).zip(g) {
            moved += (c != i) as usize;
            assert!((c - g).abs() <= 4.0 * lr + 1e-6, "weight {c} vs {g}");
            off += ((c - g).abs() > 0.1 * lr) as usize;
        }
    }
    assert!(moved > 1000, "{moved} weights moved");
    // All but a few weights take the same steps.
    assert!(
        off * 100 <= moved,
        "{off} of {moved} moved weights differ by > 0.1·lr"
    );
}

/// φ_RGB (the onboard importance network): forward, the BCE loss and every gradient.
#[test]
fn importance_net_equals_the_cpu() {
    let cfg = ImportanceNetConfig::new().with_channels(vec![4, 6]);
    let dir = tempfile::tempdir().unwrap();
    let weights = dir.path().join("phi.safetensors");
    let cpu_net = {
        let d = Device::flex();
        d.seed(9);
        cfg.init(&d).unwrap()
    };
    save_safetensors(&cpu_net, &weights).unwrap();
    let (h, w) = (24, 40);
    let x: Vec<f32> = (0..2 * 3 * h * w)
        .map(|i| ((i * 7919 % 1013) as f32 / 1013.0) - 0.5)
        .collect();
    let y: Vec<f32> = (0..2 * h * w)
        .map(|i| ((i % 7) == 0) as u8 as f32)
        .collect();
    let run = |device: Device| {
        let mut net = cfg.init(&device).unwrap();
        load_safetensors(&mut net, &weights).unwrap();
        let xt = Tensor::<4>::from_data(TensorData::new(x.clone(), [2, 3, h, w]), &device);
        let yt = Tensor::<4>::from_data(TensorData::new(y.clone(), [2, 1, h, w]), &device);
        let logits = net.forward(xt);
        let lv = to_vec(logits.clone());
        let loss = bce_with_logits(logits, yt, cfg.pos_weight);
        let l = to_vec(loss.clone());
        let g = grads(&net, &loss.backward());
        (lv, l, g)
    };
    let (lc, sc, gc) = run(Device::flex().autodiff());
    let (lg, sg, gg) = run(gpu().autodiff());
    assert_close("φ_RGB logits", &lc, &lg, FORWARD_TOL);
    assert_close("BCE loss", &sc, &sg, FORWARD_TOL);
    let compared = assert_grads_close("φ_RGB gradient", &gc, &gg);
    assert!(compared >= 4, "{compared} gradients compared");
}
