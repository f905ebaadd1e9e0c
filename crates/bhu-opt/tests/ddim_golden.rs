//! DDIM math against the independent NumPy reference (`reference/ddim_reference.py`, goldens in
//! `golden/ddim.json`, regenerated with `python3 reference/ddim_reference.py`): schedules,
//! forward marginals (eq. `noised precoding`), posterior mean and variance (eqs. `mu`, `sigma`),
//! predicted noise (eq. `pred noised`), the η = 0 DDIM trajectory (eq. `DDIM trajectory`), and
//! exact recovery of w₀ when ŵ₀ is exact.

use bhu_opt::ddim::{BetaSchedule, Schedule};
use serde_json::Value;

const TOL: f64 = 1e-12;

fn vecf(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

fn close(a: &[f64], b: &[f64], tol: f64, what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: lengths");
    for (i, (x, y)) in a.iter().zip(b).enumerate() {
        assert!(
            (x - y).abs() <= tol * (1.0 + y.abs()),
            "{what}[{i}]: {x} vs {y}"
        );
    }
}

fn cases() -> Vec<Value> {
    let text = include_str!("golden/ddim.json");
    let v: Value = serde_json::from_str(text).unwrap();
    v["cases"].as_array().unwrap().clone()
}

fn schedule(c: &Value) -> Schedule {
    let t = c["T"].as_u64().unwrap() as usize;
    let kind = match c["schedule"].as_str().unwrap() {
        "linear" => BetaSchedule::Linear {
            beta_start: c["beta_start"].as_f64().unwrap(),
            beta_end: c["beta_end"].as_f64().unwrap(),
        },
        _ => BetaSchedule::Cosine {
            s: c["s"].as_f64().unwrap(),
        },
    };
    Schedule::new(&kind, t).unwrap()
}

#[test]
fn schedules_match_the_reference() {
    for c in cases() {
        let s = schedule(&c);
        close(&s.betas, &vecf(&c["betas"]), TOL, "betas");
        close(&s.alphas, &vecf(&c["alphas"]), TOL, "alphas");
        close(&s.alpha_bars, &vecf(&c["alpha_bars"]), 1e-11, "alpha_bars");
    }
}

#[test]
fn forward_marginals_posteriors_and_noise_match() {
    for c in cases() {
        let s = schedule(&c);
        let (w0, eps) = (vecf(&c["w0"]), vecf(&c["eps"]));
        for f in c["forward"].as_array().unwrap() {
            let tau = f["tau"].as_u64().unwrap() as usize;
            close(
                &s.noised(&w0, &eps, tau).unwrap(),
                &vecf(&f["w_tau"]),
                TOL,
                "w_tau",
            );
        }
        for p in c["posterior"].as_array().unwrap() {
            let tau = p["tau"].as_u64().unwrap() as usize;
            let (mu, var) = s.posterior(&vecf(&p["w_tau"]), &w0, tau).unwrap();
            close(&mu, &vecf(&p["mu"]), 1e-11, "mu");
            let want = p["sigma2"].as_f64().unwrap();
            assert!(
                (var - want).abs() <= 1e-12 * (1.0 + want),
                "σ² at τ = {tau}: {var} vs {want}"
            );
        }
        for p in c["pred_noise"].as_array().unwrap() {
            let tau = p["tau"].as_u64().unwrap() as usize;
            let e = s
                .predicted_noise(&vecf(&p["w_tau"]), &vecf(&p["w0_hat"]), tau)
                .unwrap();
            close(&e, &vecf(&p["eps_hat"]), 1e-11, "eps_hat");
        }
    }
}

#[test]
fn ddim_trajectory_matches_and_exact_w0_is_recovered() {
    for c in cases() {
        let s = schedule(&c);
        let d = &c["ddim"];
        let steps = d["D"].as_u64().unwrap() as usize;
        let taus: Vec<usize> = vecf(&d["taus"]).iter().map(|&t| t as usize).collect();
        assert_eq!(s.ddim_taus(steps).unwrap(), taus);
        let hat = vecf(&d["w0_hat"]);
        let traj = s
            .ddim_sample(&vecf(&d["w_T"]), steps, |_, _| hat.clone())
            .unwrap();
        let want = d["trajectory"].as_array().unwrap();
        assert_eq!(traj.len(), want.len());
        for (i, (a, b)) in traj.iter().zip(want).enumerate() {
            close(a, &vecf(b), 1e-11, &format!("trajectory step {i}"));
        }
        // With the exact ŵ₀ = w₀ at every step the chain ends at w₀ (to rounding).
        let e = &c["ddim_exact"];
        let w0 = vecf(&e["w0"]);
        let end = s
            .ddim_sample(&vecf(&e["w_T"]), steps, |_, _| w0.clone())
            .unwrap();
        close(end.last().unwrap(), &w0, TOL, "exact recovery");
        close(&vecf(&e["final"]), &w0, TOL, "reference recovery");
    }
}

#[test]
fn posterior_mean_is_the_closed_form_combination_of_two_gaussians() {
    // Independent of the goldens: μ, σ² from the precision-weighted product of
    // q(w_τ | w_{τ−1}) (as a Gaussian in w_{τ−1}) and q(w_{τ−1} | w₀).
    let s = Schedule::new(&BetaSchedule::default(), 50).unwrap();
    let (w0, wt) = ([0.3, -0.2], [0.1, 0.7]);
    for tau in [2usize, 10, 50] {
        let (a, ab_prev, beta) = (s.alphas[tau], s.alpha_bars[tau - 1], s.betas[tau]);
        let prec = a / beta + 1.0 / (1.0 - ab_prev);
        let (mu, var) = s.posterior(&wt, &w0, tau).unwrap();
        assert!((var - 1.0 / prec).abs() < 1e-12);
        for i in 0..2 {
            let m = (a.sqrt() * wt[i] / beta + ab_prev.sqrt() * w0[i] / (1.0 - ab_prev)) / prec;
            assert!((mu[i] - m).abs() < 1e-12);
        }
    }
}

#[test]
fn bad_schedules_and_steps_are_errors() {
    assert!(Schedule::new(&BetaSchedule::default(), 1).is_err());
    assert!(Schedule::new(
        &BetaSchedule::Linear {
            beta_start: 0.0,
            beta_end: 0.02
        },
        10
    )
    .is_err());
    assert!(Schedule::new(
        &BetaSchedule::Linear {
            beta_start: 0.1,
            beta_end: 1.0
        },
        10
    )
    .is_err());
    assert!(Schedule::new(&BetaSchedule::Cosine { s: -1.0 }, 10).is_err());
    let s = Schedule::new(&BetaSchedule::default(), 10).unwrap();
    assert!(s.ddim_taus(0).is_err());
    assert!(s.ddim_taus(11).is_err());
    assert!(s.noised(&[0.0], &[0.0], 0).is_err());
    assert!(s.posterior(&[0.0], &[0.0], 11).is_err());
    assert!(s.ddim_coefficients(5, 5).is_err());
}
