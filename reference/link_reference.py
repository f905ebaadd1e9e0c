#!/usr/bin/env python3
"""Independent NumPy reference for the bhu-link wireless link layer.

Implements (complex128, vectorised):
  a) Type-I single-panel codebook, TS 38.214 5.2.2.2.1, rank 1, codebookMode 1
  b) MU-MIMO linear MMSE SINR (explicit receiver and closed form), rates,
     MMSE and MMSE-SIC sum rates
  c) bounds: sic / interference_free / eigen for frequency-selective channels
  d) joint exhaustive precoder search (sum-rate, min-rate, min-max-latency)
     and best single-user codeword

CLI:
  python3 reference/link_reference.py golden --out crates/bhu-link/tests/golden/link_golden.json

Everything the golden tests need (channels, noise, powers, bits, ...) is
written into the JSON, so the Rust side needs no RNG agreement.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import sys

import numpy as np

GENERATED_BY = ("python3 reference/link_reference.py golden "
                "--out crates/bhu-link/tests/golden/link_golden.json")

OBJECTIVES = ("sum-rate", "min-rate", "min-max-latency")


# ---------------------------------------------------------------------------
# a) Type-I single-panel codebook (rank 1, codebookMode 1)
# ---------------------------------------------------------------------------

def default_oversampling(n2: int) -> tuple[int, int]:
    """Default (O1, O2): O1 = 4, O2 = 4 when N2 > 1 else 1."""
    return 4, (4 if n2 > 1 else 1)


def type1_codebook(n1: int, n2: int, o1: int | None = None,
                   o2: int | None = None):
    """Rank-1 Type-I single-panel codebook, codebookMode 1.

    P = 2*N1*N2 ports.  N1 = N2 = O1 = O2 = 1 gives the 2-port codebook
    w = [1, phi_n]^T / sqrt(2).

    Returns (W, idx): W is complex128 [N, P] (row c = codeword c),
    idx is int [N, 3] with columns (i11, i12, i2).  Order: i11 outermost,
    then i12, then i2 innermost: c = (i11*(N2*O2) + i12)*4 + i2.
    """
    d1, d2 = default_oversampling(n2)
    o1 = d1 if o1 is None else o1
    o2 = d2 if o2 is None else o2
    if n1 == 1 and n2 == 1:
        o1, o2 = 1, 1
    if n2 == 1 and o2 != 1:
        raise ValueError("O2 must be 1 when N2 == 1")
    p = 2 * n1 * n2
    l = np.arange(n1 * o1)            # i11
    m = np.arange(n2 * o2)            # i12
    n = np.arange(4)                  # i2
    L, M, Nn = np.meshgrid(l, m, n, indexing="ij")
    L, M, Nn = L.ravel(), M.ravel(), Nn.ravel()
    a1 = np.arange(n1)
    a2 = np.arange(n2)
    # v_{l,m}[n1*N2 + n2] = exp(j2pi l n1/(O1 N1)) * exp(j2pi m n2/(O2 N2))
    ph1 = np.exp(2j * np.pi * L[:, None] * a1[None, :] / (o1 * n1))  # [N, n1]
    ph2 = np.exp(2j * np.pi * M[:, None] * a2[None, :] / (o2 * n2))  # [N, n2]
    v = (ph1[:, :, None] * ph2[:, None, :]).reshape(len(L), n1 * n2)
    phi = np.exp(1j * np.pi * Nn / 2.0)
    W = np.concatenate([v, phi[:, None] * v], axis=1) / np.sqrt(p)
    idx = np.stack([L, M, Nn], axis=1).astype(np.int64)
    return W.astype(np.complex128), idx


def codebook_for_ports(ports: int):
    """(N1, N2) choice used when only the port count is known."""
    table = {2: (1, 1), 4: (2, 1), 8: (2, 2), 12: (3, 2), 16: (4, 2),
             24: (6, 2), 32: (8, 2)}
    if ports not in table:
        raise ValueError(f"no default (N1,N2) for {ports} ports")
    return table[ports]


def codebook_params(n1, n2, o1=None, o2=None):
    d1, d2 = default_oversampling(n2)
    o1 = d1 if o1 is None else o1
    o2 = d2 if o2 is None else o2
    if n1 == 1 and n2 == 1:
        o1, o2 = 1, 1
    return n1, n2, o1, o2


# ---------------------------------------------------------------------------
# b) MU-MIMO MMSE SINR
# ---------------------------------------------------------------------------

def gram(heff):
    """Heff^H Heff, batched over leading axes. heff [..., rx, U]."""
    return np.conj(np.swapaxes(heff, -1, -2)) @ heff


def mmse_sinr_closed(heff, sigma2):
    """SINR_u = 1 / [(I + Heff^H Heff / sigma2)^{-1}]_uu - 1 (batched)."""
    U = heff.shape[-1]
    M = np.eye(U) + gram(heff) / sigma2
    d = np.real(np.diagonal(np.linalg.inv(M), axis1=-2, axis2=-1))
    return 1.0 / d - 1.0


def mmse_sinr_explicit(heff, sigma2):
    """SINR from the explicit MMSE receiver G = (H^H H + s2 I)^-1 H^H.

    SINR_u = |g_u^H h_u|^2 / (sum_{u'!=u} |g_u^H h_u'|^2 + s2 ||g_u||^2)
    with g_u^H the u-th row of G.
    """
    U = heff.shape[-1]
    hh = np.conj(np.swapaxes(heff, -1, -2))
    G = np.linalg.solve(gram(heff) + sigma2 * np.eye(U), hh)   # [..., U, rx]
    GH = G @ heff                                               # [..., U, U]
    P = np.abs(GH) ** 2
    sig = np.real(np.diagonal(P, axis1=-2, axis2=-1))
    interf = P.sum(axis=-1) - sig
    noise = sigma2 * np.sum(np.abs(G) ** 2, axis=-1)
    return sig / (interf + noise)


def log2det_hpd(M):
    """log2 det of Hermitian PD matrices (batched)."""
    sign, logdet = np.linalg.slogdet(M)
    if np.any(np.abs(sign - 1.0) > 1e-9):
        raise AssertionError("matrix not PD")
    return logdet / np.log(2.0)


def sum_rate_sic_u(heff, sigma2):
    U = heff.shape[-1]
    return log2det_hpd(np.eye(U) + gram(heff) / sigma2)


def sum_rate_sic_rx(heff, sigma2):
    rx = heff.shape[-2]
    HHh = heff @ np.conj(np.swapaxes(heff, -1, -2))
    return log2det_hpd(np.eye(rx) + HHh / sigma2)


def mmse_metrics(heff, sigma2):
    """All section-b quantities for one Heff [rx, U]; asserts identities."""
    s_exp = mmse_sinr_explicit(heff, sigma2)
    s_cf = mmse_sinr_closed(heff, sigma2)
    assert np.allclose(s_exp, s_cf, rtol=1e-9, atol=1e-12), (s_exp, s_cf)
    rate = np.log2(1.0 + s_exp)
    sic_u = float(sum_rate_sic_u(heff, sigma2))
    sic_rx = float(sum_rate_sic_rx(heff, sigma2))
    assert abs(sic_u - sic_rx) <= 1e-9 * max(1.0, abs(sic_u)), (sic_u, sic_rx)
    mmse_sum = float(rate.sum())
    assert mmse_sum <= sic_u + 1e-9, (mmse_sum, sic_u)
    return {
        "sinr": s_exp.tolist(),
        "sinr_db": (10.0 * np.log10(s_exp)).tolist(),
        "rate_bps_hz": rate.tolist(),
        "sum_rate_mmse": mmse_sum,
        "sum_rate_sic": sic_u,
    }


# ---------------------------------------------------------------------------
# Effective channels
# ---------------------------------------------------------------------------

def per_codeword_columns(H, W, powers):
    """h[u][c][...] = sqrt(p_u) H_u w_c.

    H: [U, ..., rx, tx]; W: [N, tx]; powers: [U].
    Returns [U, N, ..., rx].
    """
    H = np.asarray(H)
    U = H.shape[0]
    cols = np.einsum("u...rt,ct->uc...r", H, W)
    sp = np.sqrt(np.asarray(powers, dtype=float)).reshape((U,) + (1,) * (cols.ndim - 1))
    return cols * sp


def heff_for_choice(H, W, powers, choice):
    """Heff[..., rx, U] for a choice (one codeword index per UAV)."""
    cols = per_codeword_columns(H, W, powers)          # [U, N, ..., rx]
    picked = np.stack([cols[u, c] for u, c in enumerate(choice)], axis=-1)
    return picked


# ---------------------------------------------------------------------------
# c) Bounds
# ---------------------------------------------------------------------------

def single_user_rates(H, W, power, sigma2):
    """Rate of one UAV alone for every codeword: mean over all non-(rx,tx)
    axes of log2(1 + p ||H w||^2 / s2).  H [..., rx, tx] -> [N]."""
    Hw = np.einsum("...rt,ct->c...r", H, W)
    g = power * np.sum(np.abs(Hw) ** 2, axis=-1) / sigma2
    r = np.log2(1.0 + g)
    return r.reshape(W.shape[0], -1).mean(axis=1)


def best_single(H, u, W, power, sigma2):
    """Codeword maximising UAV u's own rate with no other UAV (first on ties).
    H [U, ..., rx, tx]."""
    r = single_user_rates(H[u], W, power, sigma2)
    c = int(np.argmax(r))
    return c, float(r[c]), r


def bounds(H, powers, sigma2, W, choice):
    """H [U, K, rx, tx]; choice: codeword index per UAV."""
    U = H.shape[0]
    heff = heff_for_choice(H, W, powers, choice)                 # [K, rx, U]
    sic = float(np.mean(sum_rate_sic_u(heff, sigma2)))
    s_cf = mmse_sinr_closed(heff, sigma2)
    s_ex = mmse_sinr_explicit(heff, sigma2)
    assert np.allclose(s_cf, s_ex, rtol=1e-9, atol=1e-12)
    mmse_rates = np.log2(1.0 + s_ex).mean(axis=0)                # [U]
    mmse_sum = float(mmse_rates.sum())
    if_u, if_best_u, if_best_c, eig_u = [], [], [], []
    for u in range(U):
        r_all = single_user_rates(H[u], W, powers[u], sigma2)
        if_u.append(float(r_all[choice[u]]))
        cb = int(np.argmax(r_all))
        if_best_c.append(cb)
        if_best_u.append(float(r_all[cb]))
        lam = np.linalg.eigvalsh(np.conj(np.swapaxes(H[u], -1, -2)) @ H[u])[..., -1]
        eig_u.append(float(np.mean(np.log2(1.0 + powers[u] * lam / sigma2))))
    out = {
        "mmse_rates": mmse_rates.tolist(),
        "sum_rate_mmse": mmse_sum,
        "sic": sic,
        "interference_free": if_u,
        "interference_free_sum": float(sum(if_u)),
        "interference_free_best_index": if_best_c,
        "interference_free_best": if_best_u,
        "interference_free_best_sum": float(sum(if_best_u)),
        "eigen": eig_u,
        "eigen_sum": float(sum(eig_u)),
    }
    tol = 1e-9
    # MMSE <= SIC (Hadamard on M^{-1}).
    assert mmse_sum <= sic + tol, out
    # SIC <= interference-free with the SAME codewords (Hadamard on M).
    assert sic <= out["interference_free_sum"] + tol, out
    for u in range(U):
        assert if_u[u] <= if_best_u[u] + tol
        assert if_best_u[u] <= eig_u[u] + tol, (u, if_best_u[u], eig_u[u])
    return out


# ---------------------------------------------------------------------------
# d) Joint exhaustive precoder search
# ---------------------------------------------------------------------------

def combo_digits(flat, N, n):
    """Flat combination index -> codeword digits, itertools.product order
    (first selected UAV = most significant digit)."""
    flat = np.asarray(flat, dtype=np.int64)
    out = np.empty(flat.shape + (n,), dtype=np.int64)
    rem = flat.copy()
    for i in range(n - 1, -1, -1):
        out[..., i] = rem % N
        rem //= N
    return out


def objective_values(rates, objective, bits=None, bandwidth_hz=None):
    """rates [C, n] -> objective value per combination (float)."""
    if objective == "sum-rate":
        return rates.sum(axis=1)
    if objective == "min-rate":
        return rates.min(axis=1)
    if objective == "min-max-latency":
        D = np.asarray(bits, dtype=float)[None, :]
        with np.errstate(divide="ignore"):
            lat = np.where(rates > 0, D / (rates * bandwidth_hz), np.inf)
        return lat.max(axis=1)
    raise ValueError(objective)


def search(H, sigma2, subset, W, objective, powers=None, bits=None,
           bandwidth_hz=None, chunk=4096, verify_samples=64, rng_seed=0):
    """Exhaustive joint search.  H [U, K, S, rx, tx].

    Returns a dict with best (flat codeword index per selected UAV),
    objective, rates, combinations, second_best_objective, ...
    """
    H = np.asarray(H)
    U = H.shape[0]
    powers = np.ones(U) if powers is None else np.asarray(powers, dtype=float)
    subset = list(subset)
    n = len(subset)
    N = W.shape[0]
    rx = H.shape[-2]
    Hs = H[subset].reshape(n, -1, rx, H.shape[-1])               # [n, KS, rx, tx]
    cols = per_codeword_columns(Hs, W, powers[subset])             # [n, N, KS, rx]
    total = N ** n
    all_rates = np.empty((total, n))
    for start in range(0, total, chunk):
        stop = min(total, start + chunk)
        digs = combo_digits(np.arange(start, stop), N, n)          # [C, n]
        # Heff for all combos of the chunk: [C, KS, rx, n]
        heff = np.stack([cols[i][digs[:, i]] for i in range(n)], axis=-1)
        sinr = mmse_sinr_closed(heff, sigma2)                      # [C, KS, n]
        all_rates[start:stop] = np.log2(1.0 + sinr).mean(axis=1)
    vals = objective_values(all_rates, objective, bits, bandwidth_hz)
    if objective == "min-max-latency":
        best = int(np.argmin(vals))
        v2 = vals.copy(); v2[best] = np.inf
        second = int(np.argmin(v2)) if total > 1 else None
    else:
        best = int(np.argmax(vals))
        v2 = vals.copy(); v2[best] = -np.inf
        second = int(np.argmax(v2)) if total > 1 else None
    digs_best = combo_digits(best, N, n)

    # Verify the closed form against the explicit receiver on a sample of
    # combinations (including best and second best), and product order.
    rng = np.random.default_rng(rng_seed)
    sample = np.unique(np.concatenate([
        rng.integers(0, total, size=min(verify_samples, total)),
        [best] + ([second] if second is not None else [])]))
    digs_s = combo_digits(sample, N, n)
    heff_s = np.stack([cols[i][digs_s[:, i]] for i in range(n)], axis=-1)
    s_ex = mmse_sinr_explicit(heff_s, sigma2)
    r_ex = np.log2(1.0 + s_ex).mean(axis=1)
    assert np.allclose(r_ex, all_rates[sample], rtol=1e-10, atol=1e-12)
    if total <= 100000:
        prod = np.array(list(itertools.product(range(N), repeat=n)))
        assert np.array_equal(prod, combo_digits(np.arange(total), N, n))

    res = {
        "best": [int(c) for c in digs_best],
        "best_combination_index": best,
        "objective": float(vals[best]),
        "rates": all_rates[best].tolist(),
        "combinations": int(total),
        "second_best_objective": None if second is None else float(vals[second]),
        "second_best": None if second is None else [int(c) for c in combo_digits(second, N, n)],
        "second_best_combination_index": second,
    }
    return res, vals, all_rates


# ---------------------------------------------------------------------------
# Golden generation
# ---------------------------------------------------------------------------

def cn(rng, shape):
    """CN(0,1) samples."""
    return (rng.standard_normal(shape) + 1j * rng.standard_normal(shape)) / np.sqrt(2.0)


def cplx(a):
    """complex ndarray -> nested lists with [re, im] leaves."""
    a = np.asarray(a)
    return np.stack([a.real, a.imag], axis=-1).tolist()


def cb_entry(n1, n2, o1, o2):
    n1, n2, o1, o2 = codebook_params(n1, n2, o1, o2)
    W, idx = type1_codebook(n1, n2, o1, o2)
    ports = 2 * n1 * n2
    # sanity: unit norm, index formula
    assert np.allclose(np.linalg.norm(W, axis=1), 1.0)
    for c, (i11, i12, i2) in enumerate(idx):
        assert c == (i11 * (n2 * o2) + i12) * 4 + i2
    name = "2port" if ports == 2 else f"{ports}port_{n1}x{n2}_o{o1}x{o2}"
    entry = {
        "name": name, "ports": ports, "n1": n1, "n2": n2, "o1": o1, "o2": o2,
        "num_codewords": int(W.shape[0]),
        "codewords": [
            {"index": c, "i11": int(idx[c, 0]), "i12": int(idx[c, 1]),
             "i2": int(idx[c, 2]), "w": cplx(W[c])}
            for c in range(W.shape[0])
        ],
    }
    return entry, W, idx


def cb_ref(n1, n2, o1, o2):
    n1, n2, o1, o2 = codebook_params(n1, n2, o1, o2)
    return {"ports": 2 * n1 * n2, "n1": n1, "n2": n2, "o1": o1, "o2": o2}


def idx_triplets(idx, flat):
    return [{"i11": int(idx[c, 0]), "i12": int(idx[c, 1]), "i2": int(idx[c, 2])}
            for c in flat]


def golden():
    out = {
        "generated_by": GENERATED_BY,
        "numpy": np.__version__,
        "conventions": {
            "complex": "[re, im]",
            "codeword_order": "index = (i11*(N2*O2) + i12)*4 + i2",
            "combination_order": "itertools.product over selected UAVs; "
                                 "first selected UAV is the most significant digit",
            "rate_unit": "bit/s/Hz, log2",
            "latency_unit": "seconds",
        },
    }

    # a) codebooks
    cfgs = [(1, 1, 1, 1), (2, 1, 4, 1), (4, 1, 4, 1), (2, 2, 4, 4), (4, 2, 4, 4)]
    cbs = {}
    out["codebooks"] = []
    for cfg in cfgs:
        e, W, idx = cb_entry(*cfg)
        cbs[cfg] = (W, idx)
        out["codebooks"].append(e)
    # explicit check of the 2-port codebook against its closed definition
    W2 = cbs[(1, 1, 1, 1)][0]
    for nn in range(4):
        assert np.allclose(W2[nn], np.array([1, np.exp(1j * np.pi * nn / 2)]) / np.sqrt(2))

    # b) MMSE SINR
    rng = np.random.default_rng(20240611)
    out["mmse"] = []
    for (rx, U) in [(8, 1), (8, 2), (8, 4), (4, 4), (2, 3), (8, 6)]:
        for s2 in (0.1, 1.0, 3.0):
            heff = cn(rng, (rx, U))
            m = mmse_metrics(heff, s2)
            out["mmse"].append({"rx": rx, "uavs": U, "sigma2": s2,
                                "heff": cplx(heff), **m})

    # c) bounds
    rng = np.random.default_rng(777)
    out["bounds"] = []
    bcases = [
        # rx, tx(ports), U, K, sigma2, powers, codebook cfg
        (8, 4, 3, 8, 0.5, [1.0, 0.5, 2.0], (2, 1, 4, 1)),
        (4, 4, 3, 8, 0.1, [1.0, 1.0, 1.0], (2, 1, 4, 1)),
        (4, 2, 3, 8, 1.0, [1.0, 2.0, 0.5], (1, 1, 1, 1)),
        (8, 8, 2, 4, 1.0, [1.0, 1.0], (2, 2, 4, 4)),
    ]
    for (rx, tx, U, K, s2, pw, cfg) in bcases:
        W, idx = cbs[cfg]
        H = cn(rng, (U, K, rx, tx))
        # precoder choice: joint sum-rate optimum over all UAVs (S = 1)
        res, _, _ = search(H[:, :, None], s2, list(range(U)), W, "sum-rate", powers=pw)
        choice = res["best"]
        b = bounds(H, np.asarray(pw), s2, W, choice)
        assert abs(b["sum_rate_mmse"] - sum(res["rates"])) < 1e-10
        out["bounds"].append({
            "rx": rx, "tx": tx, "uavs": U, "subcarriers": K, "sigma2": s2,
            "powers": pw, "codebook": cb_ref(*cfg),
            "choice_rule": "joint sum-rate optimum (section d, all UAVs, S=1)",
            "choice": choice, "choice_indices": idx_triplets(idx, choice),
            "H": cplx(H), **b,
        })

    # d) joint search
    out["search"] = []
    rng = np.random.default_rng(4242)
    cfg = (2, 1, 4, 1)
    W, idx = cbs[cfg]
    U, K, S, rx, tx = 4, 6, 2, 8, 4
    scale = 0.5   # amplitude scale: per-UAV SNR ~ scale^2 * rx / sigma2 = 4 (6 dB)
    H = scale * cn(rng, (U, K, S, rx, tx))
    subset = [0, 2, 3]
    s2 = 0.5
    pw = [1.0, 1.0, 1.0, 1.0]
    bits = [2.0e5, 4.0e5, 1.0e5]
    bw = 1.0e6
    cases = [("sum-rate", subset), ("min-rate", subset), ("min-max-latency", subset)]
    rng2 = np.random.default_rng(99)
    H8 = 0.5 * cn(rng2, (2, 4, 1, 8, 8))
    cfg8 = (2, 2, 4, 4)
    for name, objective, Hc, sub, cfgc, b_c in [
        ("rx8_tx4_U3of4_" + o.replace("-", "_"), o, H, s, cfg, bits) for o, s in cases
    ] + [("rx8_tx8_U2_8port_sum_rate", "sum-rate", H8, [0, 1], cfg8, [3.0e5, 3.0e5])]:
        Wc, idxc = cbs[cfgc]
        res, vals, rates_all = search(Hc, s2, sub, Wc, objective, powers=pw[:Hc.shape[0]],
                                      bits=b_c, bandwidth_hz=bw)
        singles = []
        for u in sub:
            c, r, _ = best_single(Hc, u, Wc, pw[u], s2)
            singles.append({"uav": u, "index": c, **idx_triplets(idxc, [c])[0], "rate": r})
        margin = abs(res["objective"] - res["second_best_objective"])
        entry = {
            "name": name, "objective_name": objective,
            "uavs_total": int(Hc.shape[0]), "subcarriers": int(Hc.shape[1]),
            "symbols": int(Hc.shape[2]), "rx": int(Hc.shape[3]), "tx": int(Hc.shape[4]),
            "codebook": cb_ref(*cfgc), "subset": sub,
            "powers": pw[:Hc.shape[0]], "sigma2": s2,
            "bits": b_c, "bandwidth_hz": bw,
            "H": cplx(Hc),
            "result": {
                **res,
                "best_indices": idx_triplets(idxc, res["best"]),
                "second_best_margin": margin,
            },
            "best_single": singles,
        }
        out["search"].append(entry)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("golden", help="write the golden JSON")
    g.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    if a.cmd == "golden":
        data = golden()
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        with open(a.out, "w") as f:
            json.dump(data, f, separators=(",", ":"), allow_nan=False)
            f.write("\n")
        print(f"wrote {a.out} ({os.path.getsize(a.out)} bytes)", file=sys.stderr)
        for s in data["search"]:
            r = s["result"]
            print(f"  {s['name']}: best={r['best']} obj={r['objective']:.6g} "
                  f"second={r['second_best_objective']:.6g} "
                  f"margin={r['second_best_margin']:.3g} combos={r['combinations']}",
                  file=sys.stderr)
        for b in data["bounds"]:
            print(f"  bounds rx{b['rx']} tx{b['tx']} U{b['uavs']}: mmse={b['sum_rate_mmse']:.4f} "
                  f"sic={b['sic']:.4f} if={b['interference_free_sum']:.4f} "
                  f"if_best={b['interference_free_best_sum']:.4f} eig={b['eigen_sum']:.4f}",
                  file=sys.stderr)


if __name__ == "__main__":
    main()
