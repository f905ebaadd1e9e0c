#!/usr/bin/env python3
"""NumPy peer benchmark of the whole bhu-sparse path.

  python3 reference/sparse_bench.py --width 480 --height 224 --kappa 0.25 \
      --bits 8 --sigma 1.0 --repeat 20 --json
  python3 reference/sparse_bench.py --selftest      # cross-check vs sparse_reference.py

Stages (each vectorised; the only Python loops run over stencil taps, bit
positions within a code word, byte classes or pyramid levels, never over
pixels):

  importance  luminance + 3x3 Sobel (clamp-to-edge) magnitude, float64
  score       paper score: (sum of in-image 8-neighbours) / |N| - S(p)
  select      n = max(1, floor(kappa*X*Y)); np.argpartition for the n-th
              largest score t, then all scores > t plus the first (by pixel
              index) scores == t: exactly the (-score, p) order's first n
  encode      quantise the n*C selected values, build all three index
              sections' sizes, pick the smallest (bitmap < varint < rice on
              ties; rice k = fewest bits, smallest k on ties), write header,
              index section, bit-packed values, CRC-32 (zlib)
  decode      CRC + header check, index section -> pixel indices (bitmap:
              unpackbits; varint: continuation-bit groups + add.reduceat;
              rice: terminator chain by pointer doubling), values ->
              dequantised sparse image I~ and mask
  reconstruct masked Gaussian interpolation, separable: sum g m I~ =
              conv_y(conv_x(m I~)) with zero padding (= clipped windows),
              same for sum g m; push-pull where sum g m == 0; keep_received
  psnr        -10 log10(mean((I^ - I)^2)), peak 1

Timing: every stage is timed with time.perf_counter on each repetition; the
report gives the best (minimum) per stage and the best per-repetition total
(sum of its stages).  Image: seeded random RGB (default_rng(seed).integers
(0, 256, (H, W, 3), uint8) / 255 in float32), or --pattern smooth (the same
noise box-blurred, a more image-like input), or --image FILE.npy (float32/64
[C, H, W] in [0, 1] or uint8 [H, W, C]).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import struct
import sys
import time
import zlib

import numpy as np

MAGIC = b"BHUS"
VERSION = 1
HEADER = struct.Struct("<4sBBHIIIBBHfIB3sI")    # 40 bytes, little-endian
CODINGS = ("bitmap", "varint", "rice")
RICE_K_MAX = 31


# ---------------------------------------------------------------------------
# importance, score, select
# ---------------------------------------------------------------------------

def gradient_importance(img: np.ndarray) -> np.ndarray:
    img = img.astype(np.float64, copy=False)
    c = img.shape[0]
    if c == 3:
        lum = 0.299 * img[0] + 0.587 * img[1] + 0.114 * img[2]
    elif c == 1:
        lum = img[0]
    else:
        lum = img.sum(axis=0) / c
    h, w = lum.shape
    lp = np.pad(lum, 1, mode="edge")

    def t(dy, dx):
        return lp[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]

    # row-major order, zero coefficients skipped
    gx = (((((-t(-1, -1)) + t(-1, 1)) - 2.0 * t(0, -1)) + 2.0 * t(0, 1))
          - t(1, -1)) + t(1, 1)
    gy = (((((-t(-1, -1)) - 2.0 * t(-1, 0)) - t(-1, 1)) + t(1, -1))
          + 2.0 * t(1, 0)) + t(1, 1)
    return np.sqrt(gx * gx + gy * gy)


def paper_score(s: np.ndarray) -> np.ndarray:
    h, w = s.shape
    sp = np.pad(s, 1)
    acc = np.zeros((h, w))
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dy or dx:
                acc += sp[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
    # |N| = (rows in range) * (cols in range) - 1, as a separable count
    ry = np.full(h, 3.0)
    rx = np.full(w, 3.0)
    ry[0] -= 1
    ry[-1] -= 1
    rx[0] -= 1
    rx[-1] -= 1
    if h == 1:
        ry[:] = 1.0
    if w == 1:
        rx[:] = 1.0
    cnt = ry[:, None] * rx[None, :] - 1.0
    if h == 1 and w == 1:
        return np.zeros((1, 1))
    return acc / cnt - s


def select(score: np.ndarray, kappa: float):
    """(sorted pixel indices, n)."""
    flat = score.ravel()
    npix = flat.size
    n = max(1, int(math.floor(kappa * float(npix))))
    if n >= npix:
        return np.arange(npix), npix
    part = np.argpartition(flat, npix - n)        # the n largest in [npix-n:]
    thr = flat[part[npix - n]]
    above = flat > thr
    need = n - int(np.count_nonzero(above))
    ties = np.flatnonzero(flat == thr)[:need]     # smallest pixel indices
    mask = above
    mask[ties] = True
    return np.flatnonzero(mask), n


# ---------------------------------------------------------------------------
# encode
# ---------------------------------------------------------------------------

def quantise(v: np.ndarray, bits: int) -> np.ndarray:
    lv = float((1 << bits) - 1)
    return np.floor(np.clip(v, 0.0, 1.0) * lv + 0.5).astype(np.uint32)


def varint_lengths(g: np.ndarray) -> np.ndarray:
    ln = np.ones(g.size, dtype=np.int64)
    for j in (7, 14, 21, 28):
        ln += g >= (1 << j)
    return ln


def varint_encode(g: np.ndarray, ln: np.ndarray) -> np.ndarray:
    total = int(ln.sum())
    out = np.empty(total, dtype=np.uint8)
    off = np.cumsum(ln) - ln
    for j in range(5):
        sel = ln > j
        if not sel.any():
            break
        gj = g[sel]
        byte = ((gj >> (7 * j)) & 0x7F) | np.where(ln[sel] > j + 1, 0x80, 0)
        out[off[sel] + j] = byte.astype(np.uint8)
    return out


def rice_choose_k(g: np.ndarray) -> tuple[int, int]:
    """(k, bits) with the fewest bits; f(k) = sum(g >> k) + n(k + 1) is convex
    (its forward difference n - sum ceil((g >> k) / 2) is non-decreasing), so
    the first k whose successor is not smaller is the smallest argmin."""
    n = g.size
    prev = int(g.sum()) + n
    k = 0
    while k < RICE_K_MAX:
        nxt = int((g >> (k + 1)).sum()) + n * (k + 2)
        if nxt >= prev:
            break
        prev, k = nxt, k + 1
    return k, prev


def rice_encode(g: np.ndarray, k: int, nbits: int) -> np.ndarray:
    q = (g >> k).astype(np.int64)
    ln = q + 1 + k
    off = np.cumsum(ln) - ln
    # unary ones: +1 at off, -1 at off + q (both index sets are duplicate-free;
    # q = 0 cancels at the same slot), then a running sum
    d = np.zeros(nbits + 1, dtype=np.int32)
    d[off] += 1
    d[off + q] -= 1
    ones = np.cumsum(d[:nbits]) > 0
    out = ones.astype(np.uint8)
    low = g & ((1 << k) - 1)
    base = off + q + 1
    for j in range(k):
        out[base + j] = (low >> (k - 1 - j)) & 1
    return np.packbits(out, bitorder="big")


def pack_values(vals: np.ndarray, bits: int) -> np.ndarray:
    """M-bit values, MSB-first, zero padding."""
    if bits == 8:
        return vals.astype(np.uint8)
    if bits == 16:
        return vals.astype(">u2").view(np.uint8)
    if 8 % bits == 0:
        per = 8 // bits
        pad = (-vals.size) % per
        v = np.concatenate([vals, np.zeros(pad, vals.dtype)]).reshape(-1, per)
        shifts = (8 - bits * (np.arange(per) + 1)).astype(np.uint32)
        return np.bitwise_or.reduce(v << shifts, axis=1).astype(np.uint8)
    sh = np.arange(bits - 1, -1, -1, dtype=np.uint32)
    bm = ((vals[:, None] >> sh) & 1).astype(np.uint8)
    return np.packbits(bm.ravel(), bitorder="big")


def encode(img32: np.ndarray, idx: np.ndarray, bits: int, kappa: float,
           uav: int = 0, frame: int = 0, coding: str | None = None) -> bytes:
    c, h, w = img32.shape
    npix = h * w
    n = idx.size
    # quantise the selected values, pixel-major [n, C]
    v = img32.reshape(c, npix)[:, idx].T.astype(np.float64)
    vals = quantise(v, bits).ravel()
    g = (np.diff(idx, prepend=-1) - 1).astype(np.int64)
    vlen = varint_lengths(g)
    k, rbits = rice_choose_k(g)
    sizes = {"bitmap": (npix + 7) // 8, "varint": int(vlen.sum()),
             "rice": (rbits + 7) // 8}
    if coding is None:
        coding = min(CODINGS, key=lambda s: (sizes[s], CODINGS.index(s)))
    if coding == "bitmap":
        m = np.zeros(npix, dtype=np.uint8)
        m[idx] = 1
        section = np.packbits(m, bitorder="little")
    elif coding == "varint":
        section = varint_encode(g, vlen)
    else:
        section = rice_encode(g, k, rbits)
    header = HEADER.pack(MAGIC, VERSION, CODINGS.index(coding), uav, frame, w,
                         h, c, bits, 0, float(np.float32(kappa)), n,
                         k if coding == "rice" else 0, b"\0\0\0", section.size)
    body = b"".join((header, section.tobytes(), pack_values(vals, bits).tobytes()))
    return body + struct.pack("<I", zlib.crc32(body))


# ---------------------------------------------------------------------------
# decode
# ---------------------------------------------------------------------------

class PacketError(ValueError):
    pass


def varint_decode(sec: np.ndarray, n: int) -> np.ndarray:
    if sec.size == 0:
        if n:
            raise PacketError("varint section empty")
        return np.zeros(0, np.int64)
    ends = np.flatnonzero(sec < 0x80)
    if ends.size != n or ends[-1] != sec.size - 1:
        raise PacketError("varint count / truncation")
    starts = np.concatenate(([0], ends[:-1] + 1))
    ln = ends - starts + 1
    if ln.max() > 5:
        raise PacketError("varint longer than 5 bytes")
    pos = np.arange(sec.size) - np.repeat(starts, ln)
    contrib = (sec & 0x7F).astype(np.int64) << (7 * pos)
    g = np.add.reduceat(contrib, starts)
    if g.max() > 0xFFFFFFFF:
        raise PacketError("varint overflow")
    return g


def rice_decode(sec: np.ndarray, n: int, k: int) -> np.ndarray:
    if n == 0:
        return np.zeros(0, np.int64)
    bits = np.unpackbits(sec, bitorder="big")
    z = np.flatnonzero(bits == 0)                 # candidate terminators
    nz = z.size
    # terminator a -> next code word starts at z[a] + 1 + k -> its terminator
    f = np.searchsorted(z, z + 1 + k).astype(np.int64)
    f = np.append(f, nz)                          # sentinel
    chain = np.zeros(1, dtype=np.int64)           # code word 0 ends at z[0]
    jump = f
    while chain.size < n:
        chain = np.concatenate((chain, jump[chain]))
        if chain.size < n:
            jump = jump[jump]
    chain = chain[:n]
    if nz == 0 or chain[-1] >= nz:
        raise PacketError("rice stream truncated")
    term = z[chain]
    start = np.concatenate(([0], term[:-1] + 1 + k))
    if term[-1] + k >= bits.size:
        raise PacketError("rice stream truncated")
    if np.any(bits[term[-1] + 1 + k:]):
        raise PacketError("rice padding not zero")
    q = term - start
    if q.max() > (0xFFFFFFFF >> k):
        raise PacketError("rice gap overflow")
    low = np.zeros(n, dtype=np.int64)
    for j in range(k):
        low = (low << 1) | bits[term + 1 + j]
    return (q << k) | low


def unpack_values(sec: np.ndarray, count: int, bits: int) -> np.ndarray:
    if bits == 8:
        return sec[:count].astype(np.uint32)
    if bits == 16:
        return sec.view(">u2")[:count].astype(np.uint32)
    if 8 % bits == 0:
        per = 8 // bits
        shifts = (8 - bits * (np.arange(per) + 1)).astype(np.uint8)
        v = (sec[:, None] >> shifts) & ((1 << bits) - 1)
        return v.ravel()[:count].astype(np.uint32)
    b = np.unpackbits(sec, bitorder="big")[:count * bits].reshape(count, bits)
    w = (1 << np.arange(bits - 1, -1, -1)).astype(np.uint32)
    return b.astype(np.uint32) @ w


def decode(pkt: bytes):
    """-> (header dict, pixel indices, sparse image I~ [C, H, W] float64)."""
    if len(pkt) < HEADER.size + 4:
        raise PacketError("packet too short")
    body = memoryview(pkt)[:-4]
    if zlib.crc32(body) != struct.unpack_from("<I", pkt, len(pkt) - 4)[0]:
        raise PacketError("CRC mismatch")
    (magic, version, coding, uav, frame, w, h, c, bits, res0, kappa, n, k,
     res1, ilen) = HEADER.unpack_from(pkt, 0)
    if magic != MAGIC or version != VERSION or res0 or res1 != b"\0\0\0":
        raise PacketError("bad header")
    if coding > 2 or not 1 <= bits <= 16 or not c or not w or not h or k > RICE_K_MAX:
        raise PacketError("bad header field")
    npix = w * h
    end = HEADER.size + ilen
    vbytes = (n * c * bits + 7) // 8
    if n > npix or end + vbytes != len(body):
        raise PacketError("section lengths")
    sec = np.frombuffer(pkt, dtype=np.uint8, count=ilen, offset=HEADER.size)
    if coding == 0:
        if ilen != (npix + 7) // 8:
            raise PacketError("bitmap length")
        m = np.unpackbits(sec, bitorder="little")
        if m[npix:].any():
            raise PacketError("bitmap padding")
        idx = np.flatnonzero(m[:npix])
        if idx.size != n:
            raise PacketError("bitmap count")
    else:
        g = varint_decode(sec, n) if coding == 1 else rice_decode(sec, n, k)
        idx = np.cumsum(g + 1) - 1
        if n and idx[-1] >= npix:
            raise PacketError("index out of range")
    vsec = np.frombuffer(pkt, dtype=np.uint8, count=vbytes, offset=end)
    vals = unpack_values(vsec, n * c, bits)
    sparse = np.zeros((c, npix))
    sparse[:, idx] = (vals.reshape(n, c) / float((1 << bits) - 1)).T
    hdr = {"coding": CODINGS[coding], "uav": uav, "frame": frame, "width": w,
           "height": h, "channels": c, "bits": bits, "kappa": kappa,
           "count": n, "rice_k": k, "index_bytes": ilen}
    return hdr, idx, sparse.reshape(c, h, w)


# ---------------------------------------------------------------------------
# reconstruct
# ---------------------------------------------------------------------------

def conv1d_zero(a: np.ndarray, g: np.ndarray, axis: int) -> np.ndarray:
    """sum_k g[k] a[i + k - r] along axis with zero padding (= the clipped
    window).  g is symmetric: out = g[r] a + sum_t g[r+t] (a[i-t] + a[i+t]),
    computed in place into one output buffer (no padded copy)."""
    r = (g.size - 1) // 2
    n = a.shape[axis]
    out = a * g[r]
    tmp = np.empty_like(a)

    def sl(lo, hi):
        s = [slice(None)] * a.ndim
        s[axis] = slice(lo, hi)
        return tuple(s)

    for t in range(1, min(r, n - 1) + 1):
        # a[i - t] contributes to i in [t, n), a[i + t] to i in [0, n - t)
        np.multiply(a[sl(0, n - t)], g[r + t], out=tmp[sl(0, n - t)])
        out[sl(t, n)] += tmp[sl(0, n - t)]
        np.multiply(a[sl(t, n)], g[r + t], out=tmp[sl(0, n - t)])
        out[sl(0, n - t)] += tmp[sl(0, n - t)]
    return out


def pushpull(sparse: np.ndarray, m: np.ndarray) -> np.ndarray:
    ws = [m.astype(np.float64)]
    ss = [sparse * ws[0][None]]
    while not ((ws[-1].shape == (1, 1)) or ws[-1].min() > 0):
        h, w = ws[-1].shape
        h2, w2 = (h + 1) // 2, (w + 1) // 2
        wp = np.zeros((2 * h2, 2 * w2))
        wp[:h, :w] = ws[-1]
        sp = np.zeros((sparse.shape[0], 2 * h2, 2 * w2))
        sp[:, :h, :w] = ss[-1]
        ws.append(((wp[0::2, 0::2] + wp[0::2, 1::2]) + wp[1::2, 0::2]) + wp[1::2, 1::2])
        ss.append(((sp[:, 0::2, 0::2] + sp[:, 0::2, 1::2]) + sp[:, 1::2, 0::2])
                  + sp[:, 1::2, 1::2])
    pos = ws[-1] > 0
    v = np.where(pos, ss[-1] / np.where(pos, ws[-1], 1.0), 0.0)
    for lvl in range(len(ws) - 2, -1, -1):
        h, w = ws[lvl].shape
        up = v[:, :, np.arange(w) // 2][:, np.arange(h) // 2, :]
        pos = ws[lvl] > 0
        v = np.where(pos, ss[lvl] / np.where(pos, ws[lvl], 1.0), up)
    return v


def pushpull_at(num0: np.ndarray, w0: np.ndarray, ys: np.ndarray,
                xs: np.ndarray) -> np.ndarray:
    """Push-pull values [C, len(ys)] at the given pixels only.

    num0 = m * I~ [C, H, W], w0 = m [H, W].  V_0(p) is S_l / W_l at the first
    level l (going up the ancestor chain (y >> l, x >> l)) with W_l > 0, or 0
    if there is none up to the top level: the top-down definition unrolled.
    Levels are built only while some queried pixel is unresolved (and the
    level is not 1x1), so the result equals the full pyramid's."""
    c = num0.shape[0]
    val = np.zeros((c, ys.size))
    todo = np.arange(ys.size)
    s_l, w_l, lvl = num0, w0, 0
    while True:
        wy, wx = ys[todo] >> lvl, xs[todo] >> lvl
        wv = w_l[wy, wx]
        hit = wv > 0
        if hit.any():
            val[:, todo[hit]] = s_l[:, wy[hit], wx[hit]] / wv[hit]
            todo = todo[~hit]
        h, w = w_l.shape
        if todo.size == 0 or (h == 1 and w == 1) or w_l.min() > 0:
            return val
        h2, w2 = (h + 1) // 2, (w + 1) // 2
        if h % 2 or w % 2:
            wp = np.zeros((2 * h2, 2 * w2))
            wp[:h, :w] = w_l
            sp = np.zeros((c, 2 * h2, 2 * w2))
            sp[:, :h, :w] = s_l
        else:
            wp, sp = w_l, s_l
        w_l = ((wp[0::2, 0::2] + wp[0::2, 1::2]) + wp[1::2, 0::2]) + wp[1::2, 1::2]
        s_l = ((sp[:, 0::2, 0::2] + sp[:, 0::2, 1::2]) + sp[:, 1::2, 0::2]) \
            + sp[:, 1::2, 1::2]
        lvl += 1


def reconstruct(sparse: np.ndarray, idx: np.ndarray, sigma: float,
                radius: int | None = None, keep_received: bool = True,
                band: int = 64):
    """Masked Gaussian interpolation, separable, in bands of rows (a band
    plus r halo rows goes through conv_x then conv_y while it is in cache);
    -> (I^, number of fallback pixels)."""
    c, h, w = sparse.shape
    r = int(math.ceil(3.0 * sigma)) if radius is None else radius
    g = np.exp(-(np.arange(-r, r + 1, dtype=np.float64) ** 2) / (2.0 * sigma * sigma))
    m = np.zeros(h * w)
    m[idx] = 1.0
    m = m.reshape(h, w)
    out = np.empty((c, h, w))
    stack = np.empty((c + 1, min(h, band + 2 * r), w))
    empty_rows, empty_cols = [], []
    for y0 in range(0, h, band):
        y1 = min(h, y0 + band)
        ya, yb = max(0, y0 - r), min(h, y1 + r)
        st = stack[:, :yb - ya]
        np.multiply(sparse[:, ya:yb], m[None, ya:yb], out=st[:c])
        st[c] = m[ya:yb]
        acc = conv1d_zero(conv1d_zero(st, g, 2), g, 1)[:, y0 - ya:y1 - ya]
        num, den = acc[:c], acc[c]
        empty = den == 0
        if empty.any():
            ey, ex = np.nonzero(empty)
            empty_rows.append(ey + y0)
            empty_cols.append(ex)
            den = np.where(empty, 1.0, den)
        np.divide(num, den[None], out=out[:, y0:y1])
    nfb = 0
    if empty_rows:
        ys, xs = np.concatenate(empty_rows), np.concatenate(empty_cols)
        nfb = ys.size
        out[:, ys, xs] = pushpull_at(sparse * m[None], m, ys, xs)
    if keep_received:
        out.reshape(c, -1)[:, idx] = sparse.reshape(c, -1)[:, idx]
    return out, nfb


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    d = a - b
    mse = float(np.mean(d * d))
    return math.inf if mse == 0 else -10.0 * math.log10(mse)


# ---------------------------------------------------------------------------
# driver
# ---------------------------------------------------------------------------

def make_image(args) -> np.ndarray:
    if args.image:
        a = np.load(args.image)
        if a.dtype == np.uint8 and a.ndim == 3:
            return (np.transpose(a, (2, 0, 1)).astype(np.float32) / np.float32(255))
        return a.astype(np.float32)
    rng = np.random.default_rng(args.seed)
    u8 = rng.integers(0, 256, size=(args.height, args.width, 3), dtype=np.uint8)
    img = np.transpose(u8, (2, 0, 1)).astype(np.float32) / np.float32(255)
    if args.pattern == "smooth":            # 9x9 box blur of the noise
        f = np.ones(9) / 9.0
        img = conv1d_zero(conv1d_zero(img.astype(np.float64), f, 2), f, 1)
        lo, hi = img.min(), img.max()
        img = ((img - lo) / (hi - lo)).astype(np.float32)
    return img


def run_once(img32, img64, args, t):
    t0 = time.perf_counter()
    s = gradient_importance(img64)
    t1 = time.perf_counter()
    sc = paper_score(s)
    t2 = time.perf_counter()
    idx, n = select(sc, args.kappa)
    t3 = time.perf_counter()
    pkt = encode(img32, idx, args.bits, args.kappa, coding=args.coding)
    t4 = time.perf_counter()
    hdr, didx, sparse = decode(pkt)
    t5 = time.perf_counter()
    rec, nfb = reconstruct(sparse, didx, args.sigma, args.radius)
    t6 = time.perf_counter()
    p = psnr(rec, img64)
    t7 = time.perf_counter()
    for k, v in zip(("importance", "score", "select", "encode", "decode",
                     "reconstruct", "psnr"),
                    (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5, t7 - t6)):
        t[k].append(v)
    t["total"].append(t7 - t0)
    return dict(idx=idx, n=n, pkt=pkt, hdr=hdr, didx=didx, nfb=nfb, psnr=p)


def bench(args) -> dict:
    img32 = make_image(args)
    img64 = img32.astype(np.float64)
    c, h, w = img32.shape
    stages = ("importance", "score", "select", "encode", "decode",
              "reconstruct", "psnr", "total")
    t = {k: [] for k in stages}
    res = None
    for _ in range(args.repeat):
        res = run_once(img32, img64, args, t)
    assert res["didx"].size == res["n"] and np.array_equal(res["didx"], res["idx"])
    best = {k: min(v) for k, v in t.items()}
    med = {k: float(np.median(v)) for k, v in t.items()}
    hdr = res["hdr"]
    return {
        "tool": "reference/sparse_bench.py", "numpy": np.__version__,
        "python": platform.python_version(), "machine": platform.machine(),
        "cpu_count": os.cpu_count(),
        "width": w, "height": h, "channels": c, "kappa": args.kappa,
        "bits": args.bits, "sigma": args.sigma,
        "radius": int(math.ceil(3 * args.sigma)) if args.radius is None else args.radius,
        "pattern": "file" if args.image else args.pattern, "seed": args.seed,
        "repeat": args.repeat, "selected": res["n"],
        "coding": hdr["coding"], "rice_k": hdr["rice_k"],
        "index_bytes": hdr["index_bytes"], "packet_bytes": len(res["pkt"]),
        "paper_bits": args.kappa * float(w * h * c * args.bits),
        "packet_bits": 8 * len(res["pkt"]),
        "fallback_pixels": res["nfb"], "psnr_db": res["psnr"],
        "best_s": {k: best[k] for k in stages},
        "median_s": {k: med[k] for k in stages},
        "stage_sum_best_s": sum(best[k] for k in stages[:-1]),
        "total_best_s": best["total"],
        "frames_per_s": 1.0 / best["total"],
        "frames_per_s_without_importance": 1.0 / (best["total"] - best["importance"]),
    }


def selftest() -> None:
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import sparse_reference as ref
    rng = np.random.default_rng(11)
    for (h, w, c) in ((1, 1, 3), (1, 9, 3), (7, 1, 1), (13, 29, 3), (40, 33, 1), (64, 48, 4)):
        u8 = rng.integers(0, 256, size=(h, w, c), dtype=np.uint8)
        img32 = np.transpose(u8, (2, 0, 1)).astype(np.float32) / np.float32(255)
        img = img32.astype(np.float64)
        s = gradient_importance(img)
        assert np.array_equal(s, ref.gradient_importance(img)) or c not in (1, 3)
        assert np.allclose(s, ref.gradient_importance(img), atol=1e-12)
        sc = paper_score(s)
        assert np.array_equal(sc, ref.score(s, "paper"))
        tie = rng.choice([0.0, 0.5, 1.0], size=(h, w))
        for smap in (sc, tie):
            for kappa in (1e-6, 0.05, 0.25, 0.5, 1.0):
                idx, n = select(smap, kappa)
                m, n2 = ref.select(smap, kappa)
                assert n == n2 and np.array_equal(idx, np.flatnonzero(m.ravel()))
        for kappa in (1e-6, 0.1, 0.6, 1.0):
            idx, n = select(sc, kappa)
            mask = np.zeros(h * w, np.uint8)
            mask[idx] = 1
            mask = mask.reshape(h, w)
            for bits in (1, 3, 4, 8, 12, 16):
                q, vh = ref.sparsify(img, mask, bits)
                for cod in (None,) + CODINGS:
                    pkt = encode(img32, idx, bits, kappa, uav=5, frame=9, coding=cod)
                    assert pkt == ref.encode_packet(mask, q, bits, kappa, uav=5,
                                                    frame=9, coding=cod), (h, w, c, bits, cod)
                    hdr, didx, sp = decode(pkt)
                    assert np.array_equal(didx, idx)
                    assert np.array_equal(sp, vh)
                    bad = bytearray(pkt)
                    bad[-1] ^= 1
                    try:
                        decode(bytes(bad))
                        raise AssertionError("bad CRC accepted")
                    except PacketError:
                        pass
                for sigma, radius in ((0.7, None), (1.5, None), (1.0, 1), (2.0, 0)):
                    rec, _ = reconstruct(vh, idx, sigma, radius)
                    want = ref.reconstruct(vh, mask, sigma, radius, "masked", True)
                    assert np.allclose(rec, want, rtol=0, atol=1e-12), \
                        float(np.abs(rec - want).max())
                    rec, _ = reconstruct(vh, idx, sigma, radius, keep_received=False)
                    want = ref.reconstruct(vh, mask, sigma, radius, "masked", False)
                    assert np.allclose(rec, want, rtol=0, atol=1e-12)
                pp = ref.pushpull(vh, mask)
                assert np.array_equal(pushpull(vh, mask), pp)
                yy, xx = np.divmod(np.arange(h * w), w)
                at = pushpull_at(vh * mask[None], mask.astype(float), yy, xx)
                assert np.array_equal(at.reshape(c, h, w), pp)
                for band in (1, 2, 5):
                    rec, _ = reconstruct(vh, idx, 1.0, 2, band=band)
                    want = ref.reconstruct(vh, mask, 1.0, 2, "masked", True)
                    assert np.allclose(rec, want, rtol=0, atol=1e-12)
    # long gaps: rice/varint with multi-byte groups, large k
    h, w = 300, 500
    idx = np.sort(rng.choice(h * w, size=7, replace=False))
    mask = np.zeros(h * w, np.uint8)
    mask[idx] = 1
    img32 = rng.random((2, h, w)).astype(np.float32)
    for cod in (None,) + CODINGS:
        pkt = encode(img32, idx, 5, 7 / (h * w), coding=cod)
        hdr, didx, _ = decode(pkt)
        assert np.array_equal(didx, idx)
        ref_d = ref.decode_packet(pkt)
        assert np.array_equal(ref_d["indices"], idx)
    print("selftest ok")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=224)
    ap.add_argument("--kappa", type=float, default=0.25)
    ap.add_argument("--bits", type=int, default=8)
    ap.add_argument("--sigma", type=float, default=1.0)
    ap.add_argument("--radius", type=int, default=None, help="default ceil(3 sigma)")
    ap.add_argument("--repeat", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--pattern", choices=("noise", "smooth"), default="noise")
    ap.add_argument("--image", default=None, help="float [C,H,W] or uint8 [H,W,C] .npy")
    ap.add_argument("--coding", choices=CODINGS, default=None,
                    help="force an index coding (default: the smallest)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--selftest", action="store_true")
    args = ap.parse_args(argv)
    if args.selftest:
        selftest()
        return 0
    if not (0 < args.kappa <= 1) or not (1 <= args.bits <= 16) or args.sigma <= 0 \
            or args.repeat < 1 or args.width < 1 or args.height < 1:
        ap.error("invalid parameter")
    out = bench(args)
    if args.json:
        print(json.dumps(out, indent=1))
    else:
        for k, v in out["best_s"].items():
            print(f"{k:12s} {v * 1e3:9.3f} ms")
        print(f"{out['frames_per_s']:.1f} frames/s, PSNR {out['psnr_db']:.2f} dB, "
              f"{out['packet_bytes']} bytes ({out['coding']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
