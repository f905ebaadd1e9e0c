#!/usr/bin/env python3
"""Independent NumPy reference (float64) for bhu-opt's DDIM math; writes the golden file
crates/bhu-opt/tests/golden/ddim.json.

Conventions (arrays are indexed by tau = 0..T, so they have length T+1; index 0 is
beta_0 = 0, alpha_0 = 1, alpha_bar_0 = 1):
  linear   beta_t = beta_start + (beta_end - beta_start) (t-1)/(T-1),  t = 1..T
  cosine   f(t) = cos(((t/T) + s)/(1+s) pi/2)^2, abar_t = f(t)/f(0),
           beta_t = min(1 - abar_t/abar_{t-1}, 0.999), then abar recomputed = cumprod(1 - beta)
  alpha_t = 1 - beta_t, alpha_bar_t = prod_{s<=t} alpha_s
  forward     w_t = sqrt(abar_t) w0 + sqrt(1 - abar_t) eps
  posterior   mu = sqrt(abar_{t-1}) beta_t/(1-abar_t) w0 + sqrt(alpha_t)(1-abar_{t-1})/(1-abar_t) w_t
              sigma2 = (1-abar_{t-1})/(1-abar_t) beta_t                          (t >= 1)
  pred noise  eps_hat = (w_t - sqrt(abar_t) w0_hat)/sqrt(1 - abar_t)
  DDIM eta=0  w_prev = sqrt(abar_prev) w0_hat + sqrt(1 - abar_prev) eps_hat   (abar_0 = 1)
  sub-sequence tau_i = floor(i T / D), i = 1..D; visits tau_D, ..., tau_1, then 0.

Checks (asserted here, summarised in each case's "checks"):
  (a) Monte Carlo: 200,000 samples of the composed one-step chain
      w_t = sqrt(1-beta_t) w_{t-1} + sqrt(beta_t) z from the fixed w0 match the closed-form
      mean and variance within 4 standard errors;
  (b) the posterior, re-derived by completing the square (precision-weighted product of
      q(w_t | w_{t-1}) as a Gaussian in w_{t-1} and q(w_{t-1} | w0)), agrees to 1e-12;
  (c) DDIM from a random w_T with the exact w0_hat = w0 at every step returns w0 to 1e-12.

Random vectors come from one numpy.random.default_rng(20261217), drawn case by case in
this order: w0 ~ U[-0.5, 0.5]^8, eps ~ N(0, I), pred-noise offset ~ N(0, I), DDIM w0_hat
offset ~ N(0, I), w_T ~ N(0, I), then the Monte-Carlo noise. The Rust tests read the
vectors from the JSON, so they never need to reproduce the generator.

Regenerate (from the repository root):  python3 reference/ddim_reference.py
"""

import json
import math
import os

import numpy as np

SEED = 20261217
DIM = 8
MC_SAMPLES = 200_000
TOL = 1e-12
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
GOLDEN = os.path.join(ROOT, "crates", "bhu-opt", "tests", "golden", "ddim.json")


def linear_schedule(T, beta_start, beta_end):
    t = np.arange(1, T + 1, dtype=np.float64)
    betas = np.concatenate([[0.0], beta_start + (beta_end - beta_start) * (t - 1) / (T - 1)])
    return finish_schedule(betas)


def cosine_schedule(T, s):
    t = np.arange(0, T + 1, dtype=np.float64)
    f = np.cos(((t / T) + s) / (1 + s) * math.pi / 2) ** 2
    abar_raw = f / f[0]
    betas = np.concatenate([[0.0], np.minimum(1 - abar_raw[1:] / abar_raw[:-1], 0.999)])
    return finish_schedule(betas)


def finish_schedule(betas):
    """alphas = 1 - beta, alpha_bars = cumulative product, all with the tau = 0 entry."""
    alphas = 1.0 - betas
    alphas[0] = 1.0
    alpha_bars = np.cumprod(alphas)  # alpha_bars[0] = alphas[0] = 1
    return betas, alphas, alpha_bars


def forward(ab, t, w0, eps):
    return math.sqrt(ab[t]) * w0 + math.sqrt(1 - ab[t]) * eps


def posterior(betas, alphas, ab, t, w_t, w0):
    """Closed form (paper eqs. "mu", "sigma")."""
    mu = (math.sqrt(ab[t - 1]) * betas[t] / (1 - ab[t])) * w0 \
        + (math.sqrt(alphas[t]) * (1 - ab[t - 1]) / (1 - ab[t])) * w_t
    sigma2 = (1 - ab[t - 1]) / (1 - ab[t]) * betas[t]
    return mu, sigma2


def posterior_by_completing_square(betas, alphas, ab, t, w_t, w0):
    """Independent derivation: as a function of x = w_{t-1},
    q(w_t | x) = N(w_t; sqrt(a) x, b)  ∝ N(x; w_t / sqrt(a), b / a)   (precision a/b),
    q(x | w0)  = N(x; sqrt(abar_{t-1}) w0, 1 - abar_{t-1})             (precision 1/(1-abar_{t-1})).
    The product is Gaussian with precision = sum of precisions and mean = precision-weighted
    mean. At t = 1 the prior is a point mass at w0 (infinite precision), so mu = w0, sigma2 = 0."""
    lik_prec, lik_mean = alphas[t] / betas[t], w_t / math.sqrt(alphas[t])
    prior_var, prior_mean = 1 - ab[t - 1], math.sqrt(ab[t - 1]) * w0
    if prior_var == 0.0:
        return prior_mean.copy(), 0.0
    prec = lik_prec + 1.0 / prior_var
    return (lik_prec * lik_mean + prior_mean / prior_var) / prec, 1.0 / prec


def pred_noise(ab, t, w_t, w0_hat):
    return (w_t - math.sqrt(ab[t]) * w0_hat) / math.sqrt(1 - ab[t])


def ddim_taus(T, D):
    return [(i * T) // D for i in range(1, D + 1)]


def ddim_trajectory(ab, taus, w_T, w0_hat_fn):
    """eta = 0 sampler from tau_D down to 0; returns the states after each update."""
    visits = list(reversed(taus)) + [0]
    w, states = w_T.copy(), []
    for t, t_prev in zip(visits[:-1], visits[1:]):
        w0_hat = w0_hat_fn(w, t)
        eps_hat = pred_noise(ab, t, w, w0_hat)
        w = math.sqrt(ab[t_prev]) * w0_hat + math.sqrt(1 - ab[t_prev]) * eps_hat
        states.append(w)
    return states


def monte_carlo(rng, betas, alphas, ab, t, w0):
    """Compose the one-step forward kernel t times; check mean/var within 4 standard errors."""
    w = np.tile(w0, (MC_SAMPLES, 1))
    for s in range(1, t + 1):
        w = math.sqrt(alphas[s]) * w + math.sqrt(betas[s]) * rng.standard_normal(w.shape)
    mean, var = w.mean(axis=0), w.var(axis=0, ddof=1)
    mean_closed, var_closed = math.sqrt(ab[t]) * w0, 1 - ab[t]
    se_mean = math.sqrt(var_closed / MC_SAMPLES)
    se_var = var_closed * math.sqrt(2.0 / (MC_SAMPLES - 1))  # Gaussian sample variance
    z_mean = float(np.max(np.abs(mean - mean_closed)) / se_mean)
    z_var = float(np.max(np.abs(var - var_closed)) / se_var)
    assert z_mean < 4 and z_var < 4, (t, z_mean, z_var)
    rec = {"tau": t, "samples": MC_SAMPLES, "mean": mean.tolist(), "var": var.tolist(),
           "mean_closed": mean_closed.tolist(), "var_closed": var_closed}
    return rec, z_mean, z_var


def build_case(rng, name, T, taus_fb, tau_pred, D, mc_tau, **sched):
    if name == "linear":
        betas, alphas, ab = linear_schedule(T, sched["beta_start"], sched["beta_end"])
    else:
        betas, alphas, ab = cosine_schedule(T, sched["s"])
    assert np.all(np.diff(ab) < 0) and ab[-1] > 0 and np.all(betas[1:] > 0)
    w0 = rng.uniform(-0.5, 0.5, DIM)
    eps = rng.standard_normal(DIM)
    off_pred = rng.standard_normal(DIM)
    w0_hat_ddim = w0 + 0.1 * rng.standard_normal(DIM)
    w_T = rng.standard_normal(DIM)

    case = {"name": name, "schedule": name, "T": T, **sched,
            "betas": betas.tolist(), "alphas": alphas.tolist(), "alpha_bars": ab.tolist(),
            "dim": DIM, "w0": w0.tolist(), "eps": eps.tolist(), "forward": [], "posterior": []}
    post_err = 0.0
    for t in taus_fb:
        w_t = forward(ab, t, w0, eps)
        mu, s2 = posterior(betas, alphas, ab, t, w_t, w0)
        mu2, s2b = posterior_by_completing_square(betas, alphas, ab, t, w_t, w0)
        err = max(float(np.max(np.abs(mu - mu2))), abs(s2 - s2b))
        assert err < TOL, (name, t, err)
        post_err = max(post_err, err)
        case["forward"].append({"tau": t, "w_tau": w_t.tolist()})
        case["posterior"].append({"tau": t, "w_tau": w_t.tolist(), "mu": mu.tolist(), "sigma2": s2})

    w0_hat = w0 + 0.1 * off_pred
    case["pred_noise"] = []
    for t in tau_pred:
        w_t = forward(ab, t, w0, eps)
        case["pred_noise"].append({"tau": t, "w_tau": w_t.tolist(), "w0_hat": w0_hat.tolist(),
                                   "eps_hat": pred_noise(ab, t, w_t, w0_hat).tolist()})

    taus = ddim_taus(T, D)
    assert taus[-1] == T and len(set(taus)) == D and taus[0] >= 1
    traj = ddim_trajectory(ab, taus, w_T, lambda w, t: w0_hat_ddim)
    # With a constant w0_hat, eps_hat is invariant along the eta = 0 trajectory, so every
    # state is sqrt(abar) w0_hat + sqrt(1 - abar) eps_hat(tau_D); cross-check that.
    e_T = pred_noise(ab, T, w_T, w0_hat_ddim)
    for w, t in zip(traj, list(reversed(taus))[1:] + [0]):
        assert np.max(np.abs(w - forward(ab, t, w0_hat_ddim, e_T))) < TOL
    case["ddim"] = {"D": D, "taus": taus, "w_T": w_T.tolist(), "w0_hat": w0_hat_ddim.tolist(),
                    "trajectory": [w.tolist() for w in traj]}

    final = ddim_trajectory(ab, taus, w_T, lambda w, t: w0)[-1]
    exact_err = float(np.max(np.abs(final - w0)))
    assert exact_err < TOL, (name, exact_err)
    case["ddim_exact"] = {"D": D, "w_T": w_T.tolist(), "w0": w0.tolist(), "final": final.tolist()}

    case["monte_carlo"], z_mean, z_var = monte_carlo(rng, betas, alphas, ab, mc_tau, w0)
    case["checks"] = {"posterior_max_abs_diff": post_err, "ddim_exact_max_abs_err": exact_err,
                      "mc_max_z_mean": z_mean, "mc_max_z_var": z_var}
    return case


def main():
    rng = np.random.default_rng(SEED)
    cases = [
        build_case(rng, "linear", 100, [1, 2, 10, 50, 100], [10, 50, 100], 10, 50,
                   beta_start=1e-4, beta_end=0.02),
        build_case(rng, "cosine", 50, [1, 2, 25, 50], [2, 25, 50], 5, 50, s=0.008),
    ]
    os.makedirs(os.path.dirname(GOLDEN), exist_ok=True)
    with open(GOLDEN, "w") as fh:
        json.dump({"command": "python3 reference/ddim_reference.py", "cases": cases}, fh, indent=1)
        fh.write("\n")
    for c in cases:
        print(c["name"], c["checks"])
    print("wrote", GOLDEN)


if __name__ == "__main__":
    main()
