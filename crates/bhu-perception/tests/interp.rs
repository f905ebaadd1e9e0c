//! Tests of the differentiable Gaussian interpolation: it equals bhu-sparse's `Reconstructor`
//! (both forms, kept received pixels on and off, per-UAV σ, push–pull holes few and many, a fixed
//! radius), and d(out)/d(log σ) equals central differences of bhu-sparse's reconstruction.

use bhu_perception::interp::{
    GaussianInterp, GaussianInterpConfig, InterpError, InterpForm, Received,
};
use bhu_sparse::image::Image;
use bhu_sparse::recon::{ReconForm, ReconParams, Reconstructor};
use burn::module::Param;
use burn::tensor::{Device, Tensor, TensorData};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn to_vec<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .unwrap()
}

/// A sparse image: random values at received pixels (density `p`), zeros elsewhere; `hole`
/// clears a square block of the mask (rows/cols `hole.0..hole.1`).
fn sparse(
    rng: &mut ChaCha8Rng,
    c: usize,
    h: usize,
    w: usize,
    p: f64,
    hole: Option<(usize, usize)>,
) -> (Image, Vec<u8>) {
    let mut mask: Vec<u8> = (0..h * w).map(|_| rng.gen_bool(p) as u8).collect();
    if let Some((a, b)) = hole {
        for y in a..b {
            for x in a..b {
                mask[y * w + x] = 0;
            }
        }
    }
    let mut data = vec![0f32; c * h * w];
    for ch in 0..c {
        for q in 0..h * w {
            if mask[q] != 0 {
                data[ch * h * w + q] = rng.gen_range(0.0..1.0);
            }
        }
    }
    (Image::new(c, h, w, data).unwrap(), mask)
}

fn with_sigmas(module: GaussianInterp, sigmas: &[f32], device: &Device) -> GaussianInterp {
    let logs: Vec<f32> = sigmas.iter().map(|s| s.ln()).collect();
    let t = Tensor::<1>::from_data(TensorData::new(logs, [sigmas.len()]), device);
    GaussianInterp {
        log_sigma: Param::from_tensor(t),
        ..module
    }
}

fn recon_form(form: InterpForm) -> ReconForm {
    match form {
        InterpForm::Masked => ReconForm::Masked,
        InterpForm::Formula => ReconForm::Formula,
    }
}

#[test]
fn equals_bhu_sparse_on_random_masks() {
    let device = Device::flex();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (c, h, w) = (3, 37, 53);
    // Dense, sparse (many holes: the pyramid path), a cleared block (a few holes: the direct
    // block-sum path), and nothing received.
    let inputs = [
        sparse(&mut rng, c, h, w, 0.3, None),
        sparse(&mut rng, c, h, w, 0.01, None),
        sparse(&mut rng, c, h, w, 0.25, Some((10, 21))),
        sparse(&mut rng, c, h, w, 0.0, None),
    ];
    let uavs = [0usize, 1, 2, 1];
    let sigmas = [1.0f32, 0.7, 1.6];
    let mut checked_holes = 0;
    for form in [InterpForm::Masked, InterpForm::Formula] {
        for keep in [true, false] {
            for radius in [None, Some(2)] {
                let cfg = GaussianInterpConfig::new()
                    .with_form(form)
                    .with_keep_received(keep)
                    .with_radius(radius)
                    .with_uavs(3);
                let module = with_sigmas(cfg.init(&device).unwrap(), &sigmas, &device);
                let sig = module.sigmas();
                let received: Vec<Received> = inputs
                    .iter()
                    .zip(uavs)
                    .map(|((image, mask), uav)| Received { image, mask, uav })
                    .collect();
                let out = to_vec(module.forward(&received).unwrap());
                for (i, ((image, mask), &uav)) in inputs.iter().zip(&uavs).enumerate() {
                    let params = ReconParams {
                        sigma: sig[uav],
                        radius,
                        form: recon_form(form),
                        keep_received: keep,
                    };
                    let want = Reconstructor::new(params).run(image, mask).unwrap();
                    let got = &out[i * c * h * w..(i + 1) * c * h * w];
                    let mut max_err = 0f32;
                    for (a, b) in got.iter().zip(&want.data) {
                        max_err = max_err.max((a - b).abs());
                    }
                    assert!(
                        max_err < 1e-5,
                        "{form:?} keep {keep} r {radius:?} image {i}: {max_err}"
                    );
                    // Received pixels are kept exactly when asked.
                    if keep {
                        for (q, &m) in mask.iter().enumerate() {
                            if m != 0 {
                                assert_eq!(got[q], image.data[q]);
                            }
                        }
                    }
                }
                checked_holes += 1;
            }
        }
    }
    assert_eq!(checked_holes, 8);
    // The test images do exercise both fallback paths of bhu-sparse.
    let den_zero = |mask: &[u8], r: usize| {
        (0..h * w)
            .filter(|&q| {
                let (y, x) = ((q / w) as i64, (q % w) as i64);
                let r = r as i64;
                !(y - r..=y + r).any(|yy| {
                    (x - r..=x + r).any(|xx| {
                        yy >= 0
                            && xx >= 0
                            && yy < h as i64
                            && xx < w as i64
                            && mask[(yy * w as i64 + xx) as usize] != 0
                    })
                })
            })
            .count()
    };
    assert!(den_zero(&inputs[1].1, 3) > 64);
    let few = den_zero(&inputs[2].1, 3);
    assert!(few > 0 && few <= 64, "{few}");
}

#[test]
fn sigma_gradient_matches_finite_differences_of_bhu_sparse() {
    let device = Device::flex().autodiff();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let (c, h, w) = (2, 19, 23);
    let inputs = [
        sparse(&mut rng, c, h, w, 0.2, None),
        sparse(&mut rng, c, h, w, 0.35, None),
        sparse(&mut rng, c, h, w, 0.15, None),
    ];
    let uavs = [0usize, 1, 0];
    let weights: Vec<f32> = (0..inputs.len() * c * h * w)
        .map(|_| rng.gen_range(-1.0..1.0))
        .collect();
    // σ away from the radius steps (⌈3σ⌉ is constant within ±1 %).
    let sigmas = [1.1f32, 0.85];
    for form in [InterpForm::Masked, InterpForm::Formula] {
        for keep in [true, false] {
            let cfg = GaussianInterpConfig::new()
                .with_form(form)
                .with_keep_received(keep)
                .with_uavs(2);
            let module = with_sigmas(cfg.init(&device).unwrap(), &sigmas, &device);
            let received: Vec<Received> = inputs
                .iter()
                .zip(uavs)
                .map(|((image, mask), uav)| Received { image, mask, uav })
                .collect();
            let wt = Tensor::<4>::from_data(
                TensorData::new(weights.clone(), [inputs.len(), c, h, w]),
                &device,
            );
            let loss = (module.forward(&received).unwrap() * wt).sum();
            let grads = loss.backward();
            let g = to_vec(module.log_sigma.grad(&grads).unwrap());
            // Reference: central differences in log σ of the f32 bhu-sparse reconstruction.
            let loss_at = |u: usize, log_sigma: f64| -> f64 {
                let mut total = 0f64;
                for (i, ((image, mask), &uu)) in inputs.iter().zip(&uavs).enumerate() {
                    let s = if uu == u {
                        log_sigma.exp()
                    } else {
                        sigmas[uu] as f64
                    };
                    let params = ReconParams {
                        sigma: s as f32,
                        radius: None,
                        form: recon_form(form),
                        keep_received: keep,
                    };
                    let out = Reconstructor::new(params).run(image, mask).unwrap();
                    let wi = &weights[i * c * h * w..(i + 1) * c * h * w];
                    total += out
                        .data
                        .iter()
                        .zip(wi)
                        .map(|(a, b)| *a as f64 * *b as f64)
                        .sum::<f64>();
                }
                total
            };
            for u in 0..2 {
                let eps = 5e-3;
                let l0 = (sigmas[u] as f64).ln();
                let fd = (loss_at(u, l0 + eps) - loss_at(u, l0 - eps)) / (2.0 * eps);
                assert!(
                    fd.abs() > 1e-2,
                    "{form:?}: the test should have a visible gradient"
                );
                let rel = (g[u] as f64 - fd).abs() / fd.abs();
                assert!(rel < 1e-2, "{form:?} keep {keep} uav {u}: {} vs {fd}", g[u]);
            }
        }
    }
}

#[test]
fn invalid_configs_and_inputs_are_errors() {
    let device = Device::flex();
    assert!(GaussianInterpConfig::new()
        .with_sigma_init(0.0)
        .validate()
        .is_err());
    assert!(GaussianInterpConfig::new()
        .with_uavs(0)
        .init(&device)
        .is_err());
    assert!(GaussianInterpConfig::new()
        .with_radius(Some(5000))
        .validate()
        .is_err());
    let cfg = GaussianInterpConfig::new();
    assert_eq!(
        (
            cfg.sigma_init,
            cfg.radius,
            cfg.form,
            cfg.keep_received,
            cfg.uavs
        ),
        (1.0, None, InterpForm::Masked, true, 4)
    );
    let module = cfg.init(&device).unwrap();
    assert_eq!(module.sigmas(), vec![1.0; 4]);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (a, ma) = sparse(&mut rng, 3, 8, 9, 0.3, None);
    let (b, mb) = sparse(&mut rng, 3, 8, 10, 0.3, None);
    assert!(matches!(module.forward(&[]), Err(InterpError::Shape(_))));
    let r = |image, mask, uav| Received { image, mask, uav };
    assert!(module.forward(&[r(&a, &ma, 4)]).is_err());
    assert!(module.forward(&[r(&a, &ma, 0), r(&b, &mb, 1)]).is_err());
    assert!(module.forward(&[r(&a, &ma[..10], 0)]).is_err());
    assert_eq!(
        module.forward(&[r(&a, &ma, 3)]).unwrap().dims(),
        [1, 3, 8, 9]
    );
}
