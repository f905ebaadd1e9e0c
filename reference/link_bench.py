#!/usr/bin/env python3
"""NumPy peer benchmark for the bhu-link joint exhaustive precoder search.

  python3 reference/link_bench.py --channel FILE.npy --noise-var X \
      [--uavs 0,1,2,3] [--objective sum-rate] [--repeat 3] --json
  python3 reference/link_bench.py --sinr-evals N [--noise-var X] --json
  python3 reference/link_bench.py --synth DIR [--check H.npy] [--repeat 20] --json

Channel .npy (complex128): [frame, uav, subcarrier, symbol, rx, tx] (frame 0
is used) or [uav, subcarrier, rx, tx] (one symbol).

Search algorithm (vectorised; the only Python loops are over chunks of
combinations and over the n x n matrix entries):
  1. h[u][c][ks] = sqrt(p_u) H_u[ks] w_c                    [n, N, K*S, rx]
  2. A[i][j][ci, cj, ks] = h[i][ci][ks]^H h[j][cj][ks] / s2  (all pairs, once)
  3. per chunk of combinations: gather M = I + A[..] -> [C, K*S, n, n]
  4. --inverse inv  : np.linalg.inv(M) batched (default, as specified)
     --inverse chol : batched Cholesky + triangular inverse written as numpy
                      array ops over the batch (same maths, fewer overheads)
  5. rate_u = mean_ks log2(1 + SINR_u) = mean_ks -log2([M^-1]_uu)
     (closed form SINR_u = 1/[M^-1]_uu - 1)
  6. objective per combination, best = first among exact ties (product
     order, first selected UAV most significant digit).

Channel synthesis (--synth DIR, the peer of bhu_link::path::frequency_response;
DIR as written by `cargo run --release -p bhu-link --example export_rays -- DIR`):
  DIR/spatial.npy               complex128 [rays, rx, tx]  S_n (ray_spatial_matrix)
  DIR/delay_s.npy               [rays]                     tau_n
  DIR/ue_dir_unit.npy           [rays, 3]                  r_n (unit, at the UAV)
  DIR/displacement_m.npy        [symbols, 3]               dx_s
  DIR/subcarrier_offsets_hz.npy [K]                        f_k
  DIR/carrier_hz.npy            scalar                     f_c (lambda = c / f_c)
  H[k,s,r,t] = sum_n S_n[r,t] exp(j 2pi r_n.dx_s / lambda) exp(-j 2pi f_k tau_n)
computed with one np.einsum (optimize=True) after the two phase tables
(--synth-method matmul: the phase product [K*S, rays] @ S [rays, rx*tx]
through BLAS instead; numpy's einsum does not use BLAS for this contraction);
the time is best-of-repeat of that whole step (loading excluded). --check H.npy
compares with a Rust-produced H [K, symbols, rx, tx] (max abs difference and
that over max |H|; exit status 1 above --check-rtol).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np

PORT_TABLE = {2: (1, 1), 4: (2, 1), 8: (2, 2), 12: (3, 2), 16: (4, 2),
              24: (6, 2), 32: (8, 2)}


def type1_codebook(n1, n2, o1=None, o2=None):
    """Rank-1 Type-I single-panel codebook (TS 38.214 5.2.2.2.1, mode 1).
    Row c = (i11*(N2*O2) + i12)*4 + i2."""
    if o1 is None:
        o1 = 4
    if o2 is None:
        o2 = 4 if n2 > 1 else 1
    if n1 == 1 and n2 == 1:
        o1 = o2 = 1
    p = 2 * n1 * n2
    rows = []
    for l in range(n1 * o1):
        a = np.exp(2j * np.pi * l * np.arange(n1) / (o1 * n1))
        for m in range(n2 * o2):
            b = np.exp(2j * np.pi * m * np.arange(n2) / (o2 * n2))
            v = np.kron(a, b)
            for n in range(4):
                rows.append(np.concatenate([v, np.exp(1j * np.pi * n / 2) * v]))
    return np.array(rows, dtype=np.complex128) / np.sqrt(p)


def load_channel(path):
    H = np.load(path)
    if H.ndim == 6:
        H = H[0]                                   # [U, K, S, rx, tx]
    elif H.ndim == 4:
        H = H[:, :, None]                          # [U, K, 1, rx, tx]
    else:
        raise SystemExit(f"unsupported channel shape {H.shape}")
    return np.ascontiguousarray(H.astype(np.complex128, copy=False))


def diag_inv_chol(m, n):
    """m[i][j]: arrays [B] (complex) of a Hermitian PD n x n batch.
    Returns list of real arrays d[u] = [M^{-1}]_uu."""
    L = [[None] * n for _ in range(n)]
    Ld = [None] * n                                 # real diagonal of L
    for j in range(n):
        s = m[j][j].real.copy()
        for k in range(j):
            z = L[j][k]
            s -= z.real * z.real + z.imag * z.imag
        Ld[j] = np.sqrt(s)
        inv = 1.0 / Ld[j]
        for i in range(j + 1, n):
            t = m[i][j].copy()
            for k in range(j):
                t -= L[i][k] * np.conj(L[j][k])
            t *= inv
            L[i][j] = t
    # X = L^{-1} (lower triangular)
    Xd = [1.0 / Ld[i] for i in range(n)]
    X = [[None] * n for _ in range(n)]
    for j in range(n):
        for i in range(j + 1, n):
            t = L[i][j] * Xd[j]
            for k in range(j + 1, i):
                t += L[i][k] * X[k][j]
            t *= -Xd[i]
            X[i][j] = t
    d = []
    for u in range(n):
        s = Xd[u] * Xd[u]
        for i in range(u + 1, n):
            z = X[i][u]
            s = s + (z.real * z.real + z.imag * z.imag)
        d.append(s)
    return d


def search(H, sigma2, uavs, W, objective, powers=None, bits=None,
           bandwidth_hz=1e6, inverse="inv", chunk_elems=1 << 15):
    """Exhaustive search; returns (best digits, objective, rates, combos)."""
    U = H.shape[0]
    powers = np.ones(U) if powers is None else np.asarray(powers, float)
    n = len(uavs)
    N = W.shape[0]
    rx, tx = H.shape[-2], H.shape[-1]
    Hs = H[uavs].reshape(n, -1, rx, tx)
    KS = Hs.shape[1]
    # 1. effective columns [n, N, KS, rx]
    h = np.einsum("uqrt,ct->ucqr", Hs, W) * np.sqrt(powers[uavs])[:, None, None, None]
    # 2. pairwise inner products A[i][j] : [N, N, KS]  (scaled by 1/sigma2)
    A = [[None] * n for _ in range(n)]
    hc = np.conj(h)
    for i in range(n):
        for j in range(i, n):
            a = np.einsum("aqr,bqr->abq", hc[i], h[j], optimize=True) / sigma2
            A[i][j] = np.ascontiguousarray(a.reshape(N * N, KS))   # row ci*N + cj
    total = N ** n
    C = max(1, chunk_elems // KS)
    eye = np.eye(n)
    maximise = objective != "min-max-latency"
    best_val = -np.inf if maximise else np.inf
    best_idx = -1
    best_rates = None
    D = None if bits is None else np.asarray(bits, float)
    pw = N ** np.arange(n - 1, -1, -1, dtype=np.int64)
    for start in range(0, total, C):
        stop = min(total, start + C)
        flat = np.arange(start, stop, dtype=np.int64)
        digs = (flat[:, None] // pw[None, :]) % N               # [c, n]
        if inverse == "inv":
            M = np.empty((stop - start, KS, n, n), dtype=np.complex128)
            for i in range(n):
                for j in range(i, n):
                    g = np.take(A[i][j], digs[:, i] * N + digs[:, j], axis=0)  # [c, KS]
                    M[:, :, i, j] = g
                    if j != i:
                        M[:, :, j, i] = np.conj(g)
            M += eye
            Minv = np.linalg.inv(M)
            d = np.real(np.diagonal(Minv, axis1=-2, axis2=-1))  # [c, KS, n]
            rates = -np.log2(d).mean(axis=1)                     # [c, n]
        else:
            m = [[None] * n for _ in range(n)]
            for i in range(n):
                for j in range(i, n):
                    g = np.take(A[i][j], digs[:, i] * N + digs[:, j], axis=0).reshape(-1)
                    if i == j:
                        m[i][i] = g.real + 1.0
                    else:
                        m[j][i] = np.conj(g)                     # lower triangle
            d = diag_inv_chol(m, n)
            rates = np.stack([-np.log2(x).reshape(-1, KS).mean(axis=1) for x in d], axis=1)
        if objective == "sum-rate":
            v = rates.sum(axis=1)
        elif objective == "min-rate":
            v = rates.min(axis=1)
        elif objective == "min-max-latency":
            with np.errstate(divide="ignore"):
                lat = np.where(rates > 0, D[None, :] / (rates * bandwidth_hz), np.inf)
            v = lat.max(axis=1)
        else:
            raise ValueError(objective)
        k = int(np.argmax(v)) if maximise else int(np.argmin(v))
        if (maximise and v[k] > best_val) or (not maximise and v[k] < best_val) or best_idx < 0:
            best_val, best_idx, best_rates = float(v[k]), start + k, rates[k].copy()
    best = [int(x) for x in (best_idx // pw) % N]
    return best, best_val, best_rates.tolist(), int(total)


def sinr_evals(n_evals, sigma2, rx=8, U=4, seed=1, chunk=1 << 16):
    rng = np.random.default_rng(seed)
    Hb = (rng.standard_normal((min(n_evals, chunk), rx, U))
          + 1j * rng.standard_normal((min(n_evals, chunk), rx, U))) / np.sqrt(2)
    eye = np.eye(U)
    done = 0
    t0 = time.perf_counter()
    acc = 0.0
    while done < n_evals:
        b = min(chunk, n_evals - done)
        Hc = Hb[:b]
        G = np.conj(np.swapaxes(Hc, -1, -2)) @ Hc
        M = G / sigma2 + eye
        d = np.real(np.diagonal(np.linalg.inv(M), axis1=-2, axis2=-1))
        sinr = 1.0 / d - 1.0
        acc += float(sinr[0, 0])
        done += b
    el = time.perf_counter() - t0
    return el, acc


SPEED_OF_LIGHT_M_S = 299_792_458.0
SYNTH_FILES = ("spatial", "delay_s", "ue_dir_unit", "displacement_m",
               "subcarrier_offsets_hz", "carrier_hz")


def load_rays(directory):
    """The per-ray inputs of --synth from DIR/<name>.npy, shapes checked."""
    import os
    arrs = {}
    for name in SYNTH_FILES:
        path = os.path.join(directory, name + ".npy")
        if not os.path.exists(path):
            raise SystemExit(f"--synth: missing {path}")
        arrs[name] = np.load(path)
    S = np.ascontiguousarray(arrs["spatial"].astype(np.complex128, copy=False))
    tau = np.asarray(arrs["delay_s"], dtype=np.float64).reshape(-1)
    rhat = np.asarray(arrs["ue_dir_unit"], dtype=np.float64)
    dx = np.asarray(arrs["displacement_m"], dtype=np.float64)
    f = np.asarray(arrs["subcarrier_offsets_hz"], dtype=np.float64).reshape(-1)
    fc = float(np.asarray(arrs["carrier_hz"]).reshape(-1)[0])
    n = S.shape[0]
    if S.ndim != 3 or tau.shape != (n,) or rhat.shape != (n, 3) or dx.ndim != 2 \
            or dx.shape[1] != 3:
        raise SystemExit(f"--synth: inconsistent shapes spatial {S.shape}, delay_s "
                         f"{tau.shape}, ue_dir_unit {rhat.shape}, displacement_m {dx.shape}")
    return S, tau, rhat, dx, f, fc


def synthesise(S, tau, rhat, dx, f, fc, method="einsum"):
    """H[k,s,r,t] = sum_n S[n,r,t] exp(j2pi rhat_n.dx_s/lambda) exp(-j2pi f_k tau_n).

    method "einsum": one np.einsum over the three factors (as specified);
    "matmul": the phase product [K*S, N] times S [N, rx*tx] through BLAS."""
    lam = SPEED_OF_LIGHT_M_S / fc
    drift = np.exp(2j * np.pi * (dx @ rhat.T) / lam)          # [S, N]
    delay = np.exp(-2j * np.pi * np.outer(f, tau))            # [K, N]
    if method == "einsum":
        return np.einsum("kn,sn,nrt->ksrt", delay, drift, S, optimize=True)
    if method == "matmul":
        n, rx, tx = S.shape
        phase = (delay[:, None, :] * drift[None, :, :]).reshape(-1, n)
        return (phase @ S.reshape(n, rx * tx)).reshape(f.size, dx.shape[0], rx, tx)
    raise ValueError(method)


def synth_mode(a):
    S, tau, rhat, dx, f, fc = load_rays(a.synth)
    repeat = 20 if a.repeat is None else a.repeat
    times = []
    H = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        H = synthesise(S, tau, rhat, dx, f, fc, a.synth_method)
        times.append(time.perf_counter() - t0)
    res = {"mode": "synth", "method": a.synth_method,
           "elapsed_s": min(times), "shape": list(H.shape),
           "rays": int(S.shape[0]), "delay_taps": int(np.unique(tau).size),
           "repeat": repeat, "median_s": float(np.median(times)),
           "numpy": np.__version__}
    ok = True
    if a.check:
        ref = np.load(a.check)
        if ref.shape != H.shape:
            raise SystemExit(f"--check: shape {ref.shape} differs from {H.shape}")
        diff = float(np.max(np.abs(H - ref)))
        scale = float(np.max(np.abs(ref)))
        rel = diff / scale if scale > 0 else diff
        ok = rel <= a.check_rtol
        res["check"] = {"file": a.check, "max_abs_diff": diff, "max_abs_ref": scale,
                        "rel_diff": rel, "rtol": a.check_rtol, "ok": ok}
    if a.json:
        print(json.dumps(res))
    else:
        print(f"synthesised H {tuple(H.shape)} from {S.shape[0]} rays in "
              f"{res['elapsed_s'] * 1e3:.3f} ms (best of {repeat})")
        if "check" in res:
            c = res["check"]
            print(f"check vs {a.check}: max |diff| {c['max_abs_diff']:.3e}, "
                  f"relative {c['rel_diff']:.3e} ({'ok' if ok else 'FAIL'})")
    if not ok:
        sys.exit(1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--channel")
    ap.add_argument("--noise-var", type=float, default=1.0)
    ap.add_argument("--uavs", default=None, help="comma list, default all")
    ap.add_argument("--objective", default="sum-rate",
                    choices=["sum-rate", "min-rate", "min-max-latency"])
    ap.add_argument("--bits", default=None,
                    help="comma list of bits per selected UAV (min-max-latency), default 1e6 each")
    ap.add_argument("--bandwidth", type=float, default=1e6, help="Hz (min-max-latency)")
    ap.add_argument("--powers", default=None, help="comma list per UAV, default 1")
    ap.add_argument("--n1", type=int, default=None)
    ap.add_argument("--n2", type=int, default=None)
    ap.add_argument("--inverse", choices=["inv", "chol"], default="inv")
    ap.add_argument("--chunk-elems", type=int, default=1 << 15,
                    help="matrices per chunk (combinations x K*S)")
    ap.add_argument("--repeat", type=int, default=None,
                    help="best-of repetitions (default 3; 20 for --synth)")
    ap.add_argument("--sinr-evals", type=int, default=None)
    ap.add_argument("--synth", metavar="DIR", default=None,
                    help="time the channel synthesis from DIR/*.npy (see above)")
    ap.add_argument("--synth-method", choices=["einsum", "matmul"], default="einsum",
                    help="with --synth: one np.einsum (default) or a BLAS matmul")
    ap.add_argument("--check", metavar="H.npy", default=None,
                    help="with --synth: compare with this [K, S, rx, tx] response")
    ap.add_argument("--check-rtol", type=float, default=1e-10,
                    help="with --check: largest accepted max|diff| / max|H|")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)

    if a.check and not a.synth:
        ap.error("--check needs --synth")
    if a.synth is not None:
        synth_mode(a)
        return
    if a.repeat is None:
        a.repeat = 3

    if a.sinr_evals is not None:
        times = []
        for _ in range(a.repeat):
            el, _ = sinr_evals(a.sinr_evals, a.noise_var)
            times.append(el)
        el = min(times)
        res = {"mode": "sinr-evals", "rx": 8, "uavs": 4, "evaluations": a.sinr_evals,
               "elapsed_s": el, "evals_per_s": a.sinr_evals / el, "numpy": np.__version__}
        print(json.dumps(res) if a.json else
              f"{a.sinr_evals} MMSE SINR evals (8x4) in {el:.4f}s: {a.sinr_evals/el:.4g}/s")
        return

    if not a.channel:
        ap.error("--channel is required unless --sinr-evals is given")
    H = load_channel(a.channel)
    U, tx = H.shape[0], H.shape[-1]
    if a.n1 is not None:
        n1, n2 = a.n1, (a.n2 or 1)
    else:
        if tx not in PORT_TABLE:
            raise SystemExit(f"no default codebook for tx={tx}; pass --n1/--n2")
        n1, n2 = PORT_TABLE[tx]
    if 2 * n1 * n2 != tx:
        raise SystemExit("2*N1*N2 must equal tx")
    W = type1_codebook(n1, n2)
    uavs = list(range(U)) if a.uavs is None else [int(x) for x in a.uavs.split(",")]
    powers = None if a.powers is None else [float(x) for x in a.powers.split(",")]
    bits = ([1e6] * len(uavs) if a.bits is None else [float(x) for x in a.bits.split(",")])
    times = []
    out = None
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        out = search(H, a.noise_var, uavs, W, a.objective, powers=powers, bits=bits,
                     bandwidth_hz=a.bandwidth, inverse=a.inverse, chunk_elems=a.chunk_elems)
        times.append(time.perf_counter() - t0)
    best, val, rates, combos = out
    res = {"best": best, "objective": val, "rates": rates, "combinations": combos,
           "elapsed_s": min(times), "numpy": np.__version__,
           "objective_name": a.objective, "uavs": uavs, "codewords": int(W.shape[0]),
           "subcarriers_x_symbols": int(H.shape[1] * H.shape[2]),
           "rx": int(H.shape[-2]), "tx": int(tx), "inverse": a.inverse,
           "repeat": a.repeat, "all_elapsed_s": times}
    if a.json:
        print(json.dumps(res))
    else:
        print(res)


if __name__ == "__main__":
    main()
