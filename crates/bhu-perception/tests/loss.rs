//! Tests of the PowerBEV losses against golden values of an independent NumPy reference:
//!
//! `python3 reference/loss_reference.py`
//!
//! (float64; inputs are closed-form, regenerated here; see the script's docstring), and of the
//! uncertainty weighting's gradient against its closed form.

use bhu_perception::loss::{FlowNorm, LossConfig, LossConfigError};
use burn::tensor::{Device, Int, Tensor, TensorData};

const IGNORE: i64 = 255;

fn scalar(t: Tensor<1>) -> f64 {
    t.into_data().try_to_vec::<f32>().unwrap()[0] as f64
}

fn assert_close(got: f64, want: f64, rel: f64, what: &str) {
    let tol = rel * want.abs().max(1e-3);
    assert!(
        (got - want).abs() <= tol,
        "{what}: got {got:.9e}, want {want:.9e} (tol {tol:.1e})"
    );
}

/// `reference/loss_reference.py::seg_inputs`.
fn seg_inputs(dims: [usize; 5], device: &Device) -> (Tensor<5>, Tensor<4, Int>) {
    let [b, s, c, h, w] = dims;
    let pixels = b * s * h * w;
    let mut logits = vec![0f32; pixels * c];
    let mut label = vec![0i64; pixels];
    for (p, lab) in label.iter_mut().enumerate() {
        let (bs, hw) = (p / (h * w), p % (h * w));
        for k in 0..c {
            logits[(bs * c + k) * h * w + hw] =
                (3.0 * (0.7 * p as f64 + 1.3 * k as f64 + 0.1).sin()) as f32;
        }
        let hsh = ((p * 7919 + 13) % 11) as i64;
        *lab = if hsh == 0 { IGNORE } else { hsh % c as i64 };
    }
    (
        Tensor::from_data(TensorData::new(logits, dims), device),
        Tensor::from_data(TensorData::new(label, [b, s, h, w]), device),
    )
}

/// `reference/loss_reference.py::flow_inputs`.
fn flow_inputs(dims: [usize; 4], ignore_all: bool, device: &Device) -> (Tensor<5>, Tensor<5>) {
    let [b, s, h, w] = dims;
    let n = b * s * 2 * h * w;
    let mut pred = vec![0f32; n];
    let mut target = vec![0f32; n];
    for (j, (pj, tj)) in pred.iter_mut().zip(target.iter_mut()).enumerate() {
        *pj = (4.0 * (0.31 * j as f64).sin()) as f32;
        // Pixel index p over (b, s, h, w): drop the channel of j.
        let p = j / (2 * h * w) * h * w + j % (h * w);
        let ignored = ignore_all || (31 * p + 7) % 5 == 0;
        *tj = if ignored {
            IGNORE as f32
        } else {
            (3.0 * (0.17 * j as f64 + 0.5).cos()) as f32
        };
    }
    let shape = [b, s, 2, h, w];
    (
        Tensor::from_data(TensorData::new(pred, shape), device),
        Tensor::from_data(TensorData::new(target, shape), device),
    )
}

// Golden values printed by `python3 reference/loss_reference.py`.
const SEG_DEFAULT: f64 = 4.913503962000e+00;
const SEG_ALL_PIXELS: f64 = 1.689850207928e+00;
const SEG_3CLASS: f64 = 5.025736636081e+00;
const FLOW_L1: f64 = 5.484951169470e+00;
const FLOW_SMOOTH_L1: f64 = 4.595032555223e+00;
const TOTAL: f64 = 3.643862929685e+02;
const DTOTAL_DWSEG: f64 = -3.635013262441e+02;
const DTOTAL_DWFLOW: f64 = 1.650332756618e-01;

#[test]
fn segmentation_loss_matches_reference_with_top_k_discount_and_ignore() {
    let device = Device::flex();
    let (logits, label) = seg_inputs([2, 3, 2, 5, 7], &device);
    let cfg = LossConfig::new();
    assert_eq!(cfg.top_k(35), 8);
    let got = scalar(cfg.segmentation_loss(logits.clone(), label.clone()));
    assert_close(got, SEG_DEFAULT, 1e-5, "default (top 25 %)");
    // All pixels kept: the mean also counts ignored pixels as zeros (reduction='none').
    let got = scalar(
        cfg.clone()
            .with_top_k_ratio(1.0)
            .segmentation_loss(logits, label),
    );
    assert_close(got, SEG_ALL_PIXELS, 1e-5, "all pixels");

    let (logits, label) = seg_inputs([1, 4, 3, 6, 5], &device);
    let cfg = LossConfig::new()
        .with_class_weights(vec![0.5, 3.0, 1.5])
        .with_top_k_ratio(0.1)
        .with_future_discount(0.5);
    let got = scalar(cfg.segmentation_loss(logits, label));
    assert_close(got, SEG_3CLASS, 1e-5, "3 classes, top 10 %, γ 0.5");
}

#[test]
fn flow_loss_matches_reference_l1_and_smooth_l1() {
    let device = Device::flex();
    let (pred, target) = flow_inputs([2, 3, 5, 7], false, &device);
    let cfg = LossConfig::new();
    let got = scalar(cfg.flow_loss(pred.clone(), target.clone()));
    assert_close(got, FLOW_L1, 1e-5, "L1");
    let got = scalar(
        cfg.with_flow_norm(FlowNorm::SmoothL1)
            .flow_loss(pred, target),
    );
    assert_close(got, FLOW_SMOOTH_L1, 1e-5, "smooth L1");
}

#[test]
fn flow_loss_is_zero_when_everything_is_ignored() {
    let device = Device::flex().autodiff();
    let (pred, target) = flow_inputs([1, 2, 3, 4], true, &device);
    let pred = pred.require_grad();
    let loss = LossConfig::new().flow_loss(pred.clone(), target);
    assert_eq!(scalar(loss.clone()), 0.0);
    let grads = loss.backward();
    let g = pred
        .grad(&grads)
        .unwrap()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert!(g.iter().all(|v| *v == 0.0));
}

#[test]
fn ignored_pixels_get_no_gradient() {
    let device = Device::flex().autodiff();
    let (logits, label) = seg_inputs([1, 2, 2, 4, 6], &device);
    let logits = logits.require_grad();
    let loss = LossConfig::new()
        .with_top_k_ratio(1.0)
        .segmentation_loss(logits.clone(), label.clone());
    let g = logits.grad(&loss.backward()).unwrap();
    let g = g.into_data().try_to_vec::<f32>().unwrap();
    let lab: Vec<i64> = label.into_data().iter::<i64>().collect();
    let hw = 24;
    let mut ignored = 0;
    for (p, &l) in lab.iter().enumerate() {
        let (bs, q) = (p / hw, p % hw);
        let gsum: f32 = (0..2).map(|k| g[(bs * 2 + k) * hw + q].abs()).sum();
        if l == IGNORE {
            ignored += 1;
            assert_eq!(gsum, 0.0, "pixel {p} is ignored");
        } else {
            assert!(gsum > 0.0, "pixel {p} is not ignored");
        }
    }
    assert!(ignored > 0);
}

#[test]
fn total_and_uncertainty_gradients_match_closed_form() {
    let device = Device::flex().autodiff();
    let mut loss = LossConfig::new().init(&device).unwrap();
    loss.uncertainty.segmentation = burn::module::Param::from_tensor(
        Tensor::from_data(TensorData::new(vec![0.3f32], [1]), &device).require_grad(),
    );
    loss.uncertainty.flow = burn::module::Param::from_tensor(
        Tensor::from_data(TensorData::new(vec![-0.2f32], [1]), &device).require_grad(),
    );
    let (logits, label) = seg_inputs([2, 3, 2, 5, 7], &device);
    let (pred, target) = flow_inputs([2, 3, 5, 7], false, &device);
    let terms = loss.forward(logits, label, pred, target);
    assert_close(
        scalar(terms.segmentation_raw.clone()),
        SEG_DEFAULT,
        1e-5,
        "L_seg",
    );
    assert_close(scalar(terms.flow_raw.clone()), FLOW_L1, 1e-5, "L_flow");
    assert_close(scalar(terms.total.clone()), TOTAL, 1e-5, "total");
    let parts = scalar(terms.segmentation.clone())
        + scalar(terms.segmentation_uncertainty.clone())
        + scalar(terms.flow.clone())
        + scalar(terms.flow_uncertainty.clone());
    assert_close(parts, TOTAL, 1e-5, "sum of the terms");
    assert_close(
        scalar(terms.segmentation_uncertainty),
        0.15,
        1e-6,
        "½ w_seg",
    );
    let grads = terms.total.backward();
    let gs = scalar(loss.uncertainty.segmentation.val().grad(&grads).unwrap());
    let gf = scalar(loss.uncertainty.flow.val().grad(&grads).unwrap());
    assert_close(gs, DTOTAL_DWSEG, 1e-5, "d total / d w_seg");
    assert_close(gf, DTOTAL_DWFLOW, 1e-4, "d total / d w_flow");
    // The same closed form, from the module's own L_seg: −λ/(2e^w)·L_seg + ½.
    let l_seg = SEG_DEFAULT;
    assert_close(
        gs,
        -100.0 * (-0.3f64).exp() * l_seg + 0.5,
        1e-5,
        "closed form",
    );
}

#[test]
fn defaults_are_powerbevs() {
    let cfg = LossConfig::new();
    assert_eq!(cfg.class_weights, vec![1.0, 2.0]);
    assert_eq!(cfg.top_k_ratio, 0.25);
    assert_eq!(cfg.future_discount, 0.95);
    // λ_seg/2 = 100 and λ_flow/2 = 0.05: PowerBEV's 100/e^w and 0.1/(2e^w).
    assert_eq!(cfg.seg_lambda / 2.0, 100.0);
    assert_eq!(cfg.flow_lambda / 2.0, 0.05);
    assert_eq!(cfg.ignore_index, 255);
    assert_eq!(cfg.flow_norm, FlowNorm::L1);
}

#[test]
fn validate_rejects_bad_configs() {
    let invalid = |c: LossConfig| matches!(c.validate(), Err(LossConfigError::Invalid(_)));
    assert!(LossConfig::new().validate().is_ok());
    assert!(invalid(LossConfig::new().with_class_weights(vec![1.0])));
    assert!(invalid(
        LossConfig::new().with_class_weights(vec![1.0, -2.0])
    ));
    assert!(invalid(LossConfig::new().with_top_k_ratio(0.0)));
    assert!(invalid(LossConfig::new().with_top_k_ratio(1.5)));
    assert!(invalid(LossConfig::new().with_top_k_ratio(f64::NAN)));
    assert!(invalid(LossConfig::new().with_future_discount(0.0)));
    assert!(invalid(LossConfig::new().with_seg_lambda(f64::INFINITY)));
    assert!(invalid(LossConfig::new().with_ignore_index(1)));
    assert!(LossConfig::new()
        .with_top_k_ratio(0.0)
        .init(&Device::flex())
        .is_err());
}
