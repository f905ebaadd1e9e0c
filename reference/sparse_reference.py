#!/usr/bin/env python3
"""Independent NumPy reference for bhu-sparse (Top-K visual sparsification).

Written from the definitions of the bhu-sparse issue (paper section IV.A):

  1. gradient importance: luminance, Sobel (clamp-to-edge), S = sqrt(Gx^2 + Gy^2)
  2. scores: paper (eq. importance score: neighbour mean minus centre), dhd
     (mean sigmoid of neighbour minus centre), raw (S itself)
  3. selection: n = max(1, floor(kappa * (H*W))) largest scores, ties by the
     smaller pixel index
  4. quantisation: q = floor(clip(v, 0, 1) * (2^M - 1) + 0.5), v^ = q / (2^M - 1)
  5. reconstruction (eq. Gaussian interpolation): "formula" (as written) and
     "masked", push-pull fallback where no received pixel lies in the window,
     keep_received
  6. cost: D_u = kappa * X * Y * C * M bits, latency = bits / throughput
  7. PSNR (peak 1)
  8. the packet wire format (scalar, loop-based encoder/decoder; the
     vectorised one lives in reference/sparse_bench.py)

All arithmetic is float64.  The summation orders that make the paper / raw
scores (and hence the selections) bit-identical to the Rust implementation
are followed literally; see the per-function docstrings.

CLI:
  python3 reference/sparse_reference.py golden --out crates/bhu-sparse/tests/golden/
  python3 reference/sparse_reference.py selftest
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import struct
import sys
import zlib

import numpy as np

GENERATED_BY = ("python3 reference/sparse_reference.py golden "
                "--out crates/bhu-sparse/tests/golden/")

SCORE_VARIANTS = ("paper", "dhd", "raw")
FORMS = ("formula", "masked")
CODINGS = ("bitmap", "varint", "rice")          # wire codes 0, 1, 2

# ---------------------------------------------------------------------------
# 1. gradient importance
# ---------------------------------------------------------------------------


def luminance(img: np.ndarray) -> np.ndarray:
    """L [H, W] of an image [C, H, W] (float64).

    C = 3: 0.299*R + 0.587*G + 0.114*B, evaluated left to right
           ((0.299*R + 0.587*G) + 0.114*B), no fused multiply-add.
    C = 1: I[0].
    other: mean of the channels = (sum over c in channel order) / C.
    """
    img = np.asarray(img, dtype=np.float64)
    c = img.shape[0]
    if c == 3:
        return 0.299 * img[0] + 0.587 * img[1] + 0.114 * img[2]
    if c == 1:
        return img[0].copy()
    acc = np.zeros(img.shape[1:], dtype=np.float64)
    for k in range(c):
        acc = acc + img[k]
    return acc / float(c)


SOBEL_X = ((-1, 0, 1), (-2, 0, 2), (-1, 0, 1))
SOBEL_Y = ((-1, -2, -1), (0, 0, 0), (1, 2, 1))


def _sobel(lp: np.ndarray, kernel, h: int, w: int) -> np.ndarray:
    acc = np.zeros((h, w), dtype=np.float64)
    for iy, dy in enumerate((-1, 0, 1)):          # dy outer
        for ix, dx in enumerate((-1, 0, 1)):      # dx inner
            k = kernel[iy][ix]
            if k == 0:
                continue
            acc = acc + float(k) * lp[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
    return acc


def gradient_importance(img: np.ndarray) -> np.ndarray:
    """Sobel magnitude of the luminance, replicate borders.

    Gx, Gy accumulate their non-zero terms in row-major order (dy = -1, 0, 1
    outer, dx = -1, 0, 1 inner) starting from 0.0; S = sqrt(Gx*Gx + Gy*Gy)
    (not hypot)."""
    lum = luminance(img)
    h, w = lum.shape
    lp = np.pad(lum, 1, mode="edge")
    gx = _sobel(lp, SOBEL_X, h, w)
    gy = _sobel(lp, SOBEL_Y, h, w)
    return np.sqrt(gx * gx + gy * gy)


# ---------------------------------------------------------------------------
# 2. scores
# ---------------------------------------------------------------------------

NEIGHBOURS = tuple((dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1)
                   if (dy, dx) != (0, 0))


def _neighbour_count(h: int, w: int) -> np.ndarray:
    ones = np.pad(np.ones((h, w)), 1)
    cnt = np.zeros((h, w))
    for dy, dx in NEIGHBOURS:
        cnt = cnt + ones[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
    return cnt


def score(s: np.ndarray, variant: str) -> np.ndarray:
    """Score map [H, W] of an importance map S [H, W].

    paper: (sum of the in-image 8-neighbours, row-major, centre skipped) /
           |N| - S(p).  Zero padding adds exact +0.0 terms, so the vectorised
           sum equals the skip-the-outside scalar sum bit for bit.
    dhd:   (sum over N of 1 / (1 + exp(-(S(q) - S(p))))) / |N|.
    raw:   S(p).
    |N| = 0 (a 1x1 map): paper and dhd give 0.
    """
    s = np.asarray(s, dtype=np.float64)
    if s.ndim != 2:
        raise ValueError("importance map must be [H, W]")
    h, w = s.shape
    if variant == "raw":
        return s.copy()
    cnt = _neighbour_count(h, w)
    valid = np.pad(np.ones((h, w), dtype=bool), 1)
    sp = np.pad(s, 1)
    acc = np.zeros((h, w))
    for dy, dx in NEIGHBOURS:
        sq = sp[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
        if variant == "paper":
            acc = acc + sq
        elif variant == "dhd":
            v = valid[1 + dy:1 + dy + h, 1 + dx:1 + dx + w]
            z = sq - s
            with np.errstate(over="ignore"):
                sig = 1.0 / (1.0 + np.exp(-z))
            acc = acc + np.where(v, sig, 0.0)
        else:
            raise ValueError(f"unknown score variant {variant!r}")
    out = np.zeros((h, w))
    nz = cnt > 0
    if variant == "paper":
        out[nz] = acc[nz] / cnt[nz] - s[nz]
    else:
        out[nz] = acc[nz] / cnt[nz]
    return out


# ---------------------------------------------------------------------------
# 3. selection
# ---------------------------------------------------------------------------


def select_count(kappa: float, h: int, w: int) -> int:
    """n = max(1, floor(kappa * (H*W))): H*W is an exact integer, one rounding."""
    if not (0.0 < kappa <= 1.0):
        raise ValueError("kappa must be in (0, 1]")
    return max(1, int(math.floor(float(kappa) * float(h * w))))


def select_order(sc: np.ndarray) -> np.ndarray:
    """Pixel indices sorted by (-score, p)."""
    flat = np.asarray(sc, dtype=np.float64).ravel()
    p = np.arange(flat.size)
    return np.lexsort((p, -flat))


def select(sc: np.ndarray, kappa: float) -> tuple[np.ndarray, int]:
    """uint8 mask [H, W] of the n best pixels, and n."""
    h, w = sc.shape
    n = select_count(kappa, h, w)
    order = select_order(sc)
    mask = np.zeros(h * w, dtype=np.uint8)
    mask[order[:n]] = 1
    return mask.reshape(h, w), n


# ---------------------------------------------------------------------------
# 4. quantisation
# ---------------------------------------------------------------------------


def quantise(v: np.ndarray, bits: int) -> tuple[np.ndarray, np.ndarray]:
    """(q int64, v^ float64) for M = bits in 1..=16."""
    if not (1 <= bits <= 16):
        raise ValueError("M must be in 1..=16")
    lv = float((1 << bits) - 1)
    q = np.floor(np.clip(np.asarray(v, dtype=np.float64), 0.0, 1.0) * lv + 0.5)
    return q.astype(np.int64), q / lv


def sparsify(img: np.ndarray, mask: np.ndarray, bits: int):
    """Sparse image I~ [C, H, W]: v^ at the selected pixels, 0 elsewhere;
    also the integer codes q (0 elsewhere)."""
    q, vh = quantise(img, bits)
    m = mask.astype(bool)[None]
    return np.where(m, q, 0), np.where(m, vh, 0.0)


# ---------------------------------------------------------------------------
# 5. reconstruction
# ---------------------------------------------------------------------------


def default_radius(sigma: float) -> int:
    return int(math.ceil(3.0 * sigma))


def pushpull(sparse: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Push-pull fill V_0 [C, H, W].

    Level 0: W0 = m, S0[c] = m * I~[c].  Level l+1 (ceil(h/2) x ceil(w/2)):
    S_{l+1}[y][x] = ((S_l[2y][2x] + S_l[2y][2x+1]) + S_l[2y+1][2x]) +
    S_l[2y+1][2x+1] (inside terms only), same for W.  Levels are built until
    a level is 1x1 or has W > 0 everywhere.  V_top = S/W where W > 0 else 0;
    going down, V_l = S_l/W_l where W_l > 0 else V_{l+1}[y//2][x//2]."""
    m = np.asarray(mask, dtype=np.float64)
    sp = np.asarray(sparse, dtype=np.float64)
    levels_s = [m[None] * sp]
    levels_w = [m]
    while True:
        wl = levels_w[-1]
        h, w = wl.shape
        if (h == 1 and w == 1) or bool(np.all(wl > 0)):
            break
        h2, w2 = (h + 1) // 2, (w + 1) // 2
        wp = np.zeros((2 * h2, 2 * w2))
        wp[:h, :w] = wl
        spad = np.zeros((sp.shape[0], 2 * h2, 2 * w2))
        spad[:, :h, :w] = levels_s[-1]
        levels_w.append(((wp[0::2, 0::2] + wp[0::2, 1::2]) + wp[1::2, 0::2])
                        + wp[1::2, 1::2])
        levels_s.append(((spad[:, 0::2, 0::2] + spad[:, 0::2, 1::2])
                         + spad[:, 1::2, 0::2]) + spad[:, 1::2, 1::2])
    wt, st = levels_w[-1], levels_s[-1]
    v = np.where(wt > 0, st / np.where(wt > 0, wt, 1.0), 0.0)
    for lvl in range(len(levels_w) - 2, -1, -1):
        wl, sl = levels_w[lvl], levels_s[lvl]
        h, w = wl.shape
        up = v[:, np.arange(h) // 2][:, :, np.arange(w) // 2]
        v = np.where(wl > 0, sl / np.where(wl > 0, wl, 1.0), up)
    return v


def gaussian_sums(sparse: np.ndarray, mask: np.ndarray, sigma: float,
                  radius: int):
    """Direct (non-separable) window sums over the clipped (2r+1)^2 window,
    window offsets in row-major order (dy outer, dx inner):
      num[c] = sum g * m * I~[c],  den_m = sum g * m,  den_all = sum g."""
    c, h, w = sparse.shape
    r = radius
    m = np.asarray(mask, dtype=np.float64)
    mi = m[None] * sparse
    mip = np.pad(mi, ((0, 0), (r, r), (r, r)))
    mp = np.pad(m, r)
    vp = np.pad(np.ones((h, w)), r)
    num = np.zeros((c, h, w))
    den_m = np.zeros((h, w))
    den_all = np.zeros((h, w))
    two_s2 = 2.0 * sigma * sigma
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            g = math.exp(-float(dy * dy + dx * dx) / two_s2)
            ys, xs = slice(r + dy, r + dy + h), slice(r + dx, r + dx + w)
            num = num + g * mip[:, ys, xs]
            den_m = den_m + g * mp[ys, xs]
            den_all = den_all + g * vp[ys, xs]
    return num, den_m, den_all


def reconstruct(sparse: np.ndarray, mask: np.ndarray, sigma: float,
                radius: int | None = None, form: str = "masked",
                keep_received: bool = True) -> np.ndarray:
    """Gaussian interpolation I^ [C, H, W].

    formula: sum g I~ / sum g (all window pixels inside the image);
    masked:  sum g m I~ / sum g m.
    Where sum g m == 0: push-pull.  keep_received: I^ = I~ at received pixels."""
    if not sigma > 0:
        raise ValueError("sigma must be > 0")
    r = default_radius(sigma) if radius is None else int(radius)
    if r < 0:
        raise ValueError("radius must be >= 0")
    sparse = np.asarray(sparse, dtype=np.float64)
    num, den_m, den_all = gaussian_sums(sparse, mask, sigma, r)
    if form == "formula":
        den = den_all
    elif form == "masked":
        den = den_m
    else:
        raise ValueError(f"unknown form {form!r}")
    empty = den_m == 0
    out = num / np.where(empty, 1.0, den)[None]
    if np.any(empty):
        pp = pushpull(sparse, mask)
        out = np.where(empty[None], pp, out)
    if keep_received:
        out = np.where(mask.astype(bool)[None], sparse, out)
    return out


# ---------------------------------------------------------------------------
# 6. cost, 7. PSNR
# ---------------------------------------------------------------------------


def data_bits(kappa: float, x: int, y: int, c: int, m: int) -> float:
    """D_u = kappa * (X*Y*C*M) (the integer product is exact; one rounding)."""
    return float(kappa) * float(x * y * c * m)


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    mse = float(np.mean(d * d))
    return math.inf if mse == 0.0 else -10.0 * math.log10(mse)


# ---------------------------------------------------------------------------
# 8. packet wire format (scalar reference)
# ---------------------------------------------------------------------------

MAGIC = b"BHUS"
VERSION = 1
HEADER = struct.Struct("<4sBBHIIIBBHfIB3sI")    # 40 bytes
RICE_K_MAX = 31


def gaps_of(idx) -> list[int]:
    out, prev = [], -1
    for p in idx:
        out.append(int(p) - prev - 1)
        prev = int(p)
    return out


def varint_encode(gaps) -> bytes:
    out = bytearray()
    for g in gaps:
        while True:
            b = g & 0x7F
            g >>= 7
            if g:
                out.append(b | 0x80)
            else:
                out.append(b)
                break
    return bytes(out)


class BitWriter:
    def __init__(self):
        self.bits: list[int] = []

    def put(self, value: int, nbits: int):
        for j in range(nbits - 1, -1, -1):
            self.bits.append((value >> j) & 1)

    def bytes(self) -> bytes:
        out = bytearray()
        for i in range(0, len(self.bits), 8):
            chunk = self.bits[i:i + 8] + [0] * (8 - len(self.bits[i:i + 8]))
            b = 0
            for bit in chunk:
                b = (b << 1) | bit
            out.append(b)
        return bytes(out)


def rice_bits(gaps, k: int) -> int:
    return sum((g >> k) + 1 + k for g in gaps)


def rice_best_k(gaps) -> int:
    """The k in 0..=31 with the fewest Rice bits; the smallest on ties."""
    best_k, best = 0, None
    for k in range(RICE_K_MAX + 1):
        b = rice_bits(gaps, k)
        if best is None or b < best:
            best_k, best = k, b
    return best_k


def rice_encode(gaps, k: int) -> bytes:
    bw = BitWriter()
    for g in gaps:
        for _ in range(g >> k):
            bw.bits.append(1)
        bw.bits.append(0)
        bw.put(g & ((1 << k) - 1), k)
    return bw.bytes()


def bitmap_encode(idx, npix: int) -> bytes:
    out = bytearray((npix + 7) // 8)
    for p in idx:
        out[p // 8] |= 1 << (p % 8)
    return bytes(out)


def encode_packet(mask: np.ndarray, q: np.ndarray, bits: int, kappa: float,
                  uav: int = 0, frame: int = 0, coding: str | None = None
                  ) -> bytes:
    """Packet of a mask [H, W] and codes q [C, H, W] (values at the selected
    pixels).  coding None = the smallest index section (ties bitmap < varint
    < rice); the rice-k header byte is the chosen k for rice and 0 otherwise."""
    c, h, w = q.shape
    idx = [int(p) for p in np.flatnonzero(mask.ravel())]
    gaps = gaps_of(idx)
    k = rice_best_k(gaps)
    sections = {"bitmap": bitmap_encode(idx, h * w),
                "varint": varint_encode(gaps),
                "rice": rice_encode(gaps, k)}
    if coding is None:
        coding = min(CODINGS, key=lambda name: (len(sections[name]),
                                                CODINGS.index(name)))
    index = sections[coding]
    rice_k = k if coding == "rice" else 0
    header = HEADER.pack(MAGIC, VERSION, CODINGS.index(coding), uav, frame, w, h,
                         c, bits, 0, float(np.float32(kappa)), len(idx), rice_k,
                         b"\0\0\0", len(index))
    bw = BitWriter()
    qf = q.reshape(c, -1)
    for p in idx:
        for ch in range(c):
            bw.put(int(qf[ch, p]), bits)
    body = header + index + bw.bytes()
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


class PacketError(ValueError):
    pass


def decode_packet(pkt: bytes) -> dict:
    """Scalar decoder: header fields, pixel indices, codes q [n, C]."""
    if len(pkt) < HEADER.size + 4:
        raise PacketError("packet too short")
    body, crc = pkt[:-4], struct.unpack("<I", pkt[-4:])[0]
    if zlib.crc32(body) & 0xFFFFFFFF != crc:
        raise PacketError("CRC mismatch")
    (magic, version, coding, uav, frame, w, h, c, bits, res0, kappa, n, k,
     res1, ilen) = HEADER.unpack(body[:HEADER.size])
    if magic != MAGIC or version != VERSION or res0 != 0 or res1 != b"\0\0\0":
        raise PacketError("bad header")
    if coding > 2 or not (1 <= bits <= 16) or c == 0 or w == 0 or h == 0:
        raise PacketError("bad header field")
    sec = body[HEADER.size:HEADER.size + ilen]
    if len(sec) != ilen:
        raise PacketError("index section truncated")
    npix = w * h
    if coding == 0:
        if ilen != (npix + 7) // 8:
            raise PacketError("bitmap length")
        idx = [p for p in range(npix) if (sec[p // 8] >> (p % 8)) & 1]
        if any(sec[p // 8] >> (p % 8) & 1 for p in range(npix, 8 * ilen)):
            raise PacketError("bitmap padding")
    else:
        gaps = []
        if coding == 1:
            i = 0
            while i < len(sec):
                g, sh = 0, 0
                while True:
                    if i >= len(sec):
                        raise PacketError("varint truncated")
                    b = sec[i]
                    i += 1
                    g |= (b & 0x7F) << sh
                    sh += 7
                    if not b & 0x80:
                        break
                gaps.append(g)
        else:
            bitlist = [(b >> (7 - j)) & 1 for b in sec for j in range(8)]
            i = 0
            while len(gaps) < n:
                qq = 0
                while i < len(bitlist) and bitlist[i] == 1:
                    qq += 1
                    i += 1
                if i >= len(bitlist):
                    raise PacketError("rice truncated")
                i += 1
                if i + k > len(bitlist):
                    raise PacketError("rice truncated")
                r = 0
                for _ in range(k):
                    r = (r << 1) | bitlist[i]
                    i += 1
                gaps.append((qq << k) | r)
        idx, prev = [], -1
        for g in gaps:
            prev = prev + g + 1
            idx.append(prev)
    if len(idx) != n or (idx and idx[-1] >= npix):
        raise PacketError("index count / range")
    vsec = body[HEADER.size + ilen:]
    if len(vsec) != (n * c * bits + 7) // 8:
        raise PacketError("value section length")
    bitlist = [(b >> (7 - j)) & 1 for b in vsec for j in range(8)]
    vals, i = [], 0
    for _ in range(n * c):
        v = 0
        for _ in range(bits):
            v = (v << 1) | bitlist[i]
            i += 1
        vals.append(v)
    return {"coding": CODINGS[coding], "uav": uav, "frame": frame, "width": w,
            "height": h, "channels": c, "bits": bits, "kappa_f32": kappa,
            "count": n, "rice_k": k, "index_len": ilen,
            "indices": np.array(idx, dtype=np.int64),
            "values": np.array(vals, dtype=np.int64).reshape(n, c)}


# ---------------------------------------------------------------------------
# golden generation
# ---------------------------------------------------------------------------


def ktag(kappa: float) -> str:
    return "k" + format(kappa, "g")


def stag(sigma: float) -> str:
    return "s" + format(sigma, "g")


def rgb_image_u8(rng, h, w, c):
    return rng.integers(0, 256, size=(h, w, c), dtype=np.uint8)


def u8_to_planar_f32(u8: np.ndarray) -> np.ndarray:
    """HWC uint8 -> CHW float32 v/255 (float32 division, as the Rust
    Image::from_interleaved_u8 does)."""
    return (np.transpose(u8, (2, 0, 1)).astype(np.float32) / np.float32(255.0))


class Golden:
    def __init__(self, out: str):
        self.out = out
        self.files: dict[str, np.ndarray] = {}

    def save(self, name: str, arr: np.ndarray) -> str:
        fname = name + ".npy"
        if fname in self.files:
            assert np.array_equal(self.files[fname], arr), fname
            return fname
        self.files[fname] = arr
        np.save(os.path.join(self.out, fname), arr, allow_pickle=False)
        return fname


def generate(out: str) -> dict:
    os.makedirs(out, exist_ok=True)
    for f in os.listdir(out):                      # regenerate from scratch
        if f.endswith(".npy") or f == "sparse_golden.json":
            os.remove(os.path.join(out, f))
    gd = Golden(out)
    doc: dict = {
        "generated_by": GENERATED_BY,
        "numpy_version": np.__version__,
        "python_version": platform.python_version(),
        "conventions": {
            "layout": "maps [H, W], images [C, H, W] (planar), pixel index p = y*W + x",
            "dtypes": "maps/scores/reconstructions f8; images f4 (= u8 / 255 in float32) "
                      "plus the interleaved u8 [H, W, C]; masks u1; codes q i4; packets u1",
            "image_to_f64": "the reference computes on float64(float32 image value)",
            "selection_count": "n = max(1, floor(kappa * (H*W))) in float64",
            "luminance_other_c": "C not in {1, 3}: (sum of channels in order) / C",
            "sobel_magnitude": "sqrt(gx*gx + gy*gy), not hypot",
            "rice_k": "k in 0..=31 minimising the Rice bit count, smallest k on ties; "
                      "header rice-k byte = 0 unless coding is rice",
            "packet_kappa": "header kappa = float32(requested kappa)",
            "tolerances": "paper/raw scores and all masks: exact; dhd scores: abs 1e-12; "
                          "gradient maps: exact in f64 (ops specified), else abs 1e-12; "
                          "reconstructions/pushpull: abs 1e-9 (f64) or 1e-5 (f32 pipeline); "
                          "psnr: abs 1e-6 dB (f64) or 1e-3 dB (f32)",
        },
        "images": [], "importance_cases": [], "score_cases": [],
        "selection_cases": [], "sparse_cases": [], "pushpull_cases": [],
        "reconstruction_cases": [], "cost_cases": [], "packet_cases": [],
    }

    # --- images -----------------------------------------------------------
    images = {}
    for name, (h, w, c), seed in (("rgb_23x37", (23, 37, 3), 2001),
                                  ("gray_16x16", (16, 16, 1), 2002),
                                  ("c4_8x8", (8, 8, 4), 2003)):
        rng = np.random.default_rng(seed)
        u8 = rgb_image_u8(rng, h, w, c)
        f32 = u8_to_planar_f32(u8)
        images[name] = f32.astype(np.float64)
        doc["images"].append({
            "name": name, "channels": c, "height": h, "width": w, "seed": seed,
            "generator": "default_rng(seed).integers(0, 256, (H, W, C), uint8)",
            "file_f32": gd.save(f"img_{name}", f32),
            "file_u8_hwc": gd.save(f"img_{name}_u8", u8)})

    # --- importance maps --------------------------------------------------
    maps = {}
    seed = 1001
    for h, w in ((1, 1), (1, 7), (5, 1), (6, 9), (31, 17)):
        name = f"rand_{h}x{w}"
        rng = np.random.default_rng(seed)
        maps[name] = rng.random((h, w))
        doc["importance_cases"].append({
            "name": name, "kind": "random", "shape": [h, w], "seed": seed,
            "generator": "default_rng(seed).random((H, W))", "image": None,
            "file": gd.save(f"imp_{name}", maps[name])})
        seed += 1
    rng = np.random.default_rng(1100)
    maps["ties_12x15"] = rng.choice(np.array([0.0, 0.5, 1.0]), size=(12, 15))
    doc["importance_cases"].append({
        "name": "ties_12x15", "kind": "ties", "shape": [12, 15], "seed": 1100,
        "generator": "default_rng(seed).choice([0, 0.5, 1], (H, W))",
        "image": None, "file": gd.save("imp_ties_12x15", maps["ties_12x15"])})
    for iname in images:
        name = f"grad_{iname}"
        maps[name] = gradient_importance(images[iname])
        doc["importance_cases"].append({
            "name": name, "kind": "gradient", "shape": list(maps[name].shape),
            "seed": None, "generator": "gradient_importance(image)", "image": iname, "file": gd.save(f"imp_{name}", maps[name])})

    # --- scores and selections -------------------------------------------
    kappas = (1e-6, 0.05, 0.25, 0.5, 1.0)
    scores = {}
    tie_at_threshold = []
    for mname, s in maps.items():
        h, w = s.shape
        for var in SCORE_VARIANTS:
            sc = score(s, var)
            scores[(mname, var)] = sc
            doc["score_cases"].append({
                "name": f"score_{var}_{mname}", "importance": mname,
                "variant": var, "shape": [h, w], "exact": var != "dhd",
                "file": gd.save(f"score_{var}_{mname}", sc)})
            if var == "dhd":
                continue
            for kappa in kappas:
                mask, n = select(sc, kappa)
                # assertions: count, brute-force agreement, order of the product
                assert int(mask.sum()) == n
                assert n == max(1, math.floor(kappa * h * w))
                flat = sc.ravel()
                chosen = flat[mask.ravel() == 1]
                rest = flat[mask.ravel() == 0]
                if rest.size:
                    assert chosen.min() >= rest.max()
                    thr = chosen.min()
                    if np.any(rest == thr):
                        # ties at the threshold: chosen ties precede the rest
                        ci = np.flatnonzero((mask.ravel() == 1) & (flat == thr))
                        ri = np.flatnonzero((mask.ravel() == 0) & (flat == thr))
                        assert ci.max() < ri.min()
                        tie_at_threshold.append(f"{var}_{mname}_{ktag(kappa)}")
                doc["selection_cases"].append({
                    "name": f"sel_{var}_{mname}_{ktag(kappa)}",
                    "importance": mname, "variant": var, "kappa": kappa,
                    "shape": [h, w], "n": n,
                    "score_file": f"score_{var}_{mname}.npy",
                    "file": gd.save(f"sel_{var}_{mname}_{ktag(kappa)}", mask)})
    assert any(t.startswith("raw_ties") for t in tie_at_threshold)
    assert any(t.startswith("paper_ties") for t in tie_at_threshold)
    doc["ties_at_threshold"] = sorted(tie_at_threshold)
    # 1x1 maps score 0; dhd of a constant map is exactly 0.5
    assert np.all(scores[("rand_1x1", "paper")] == 0.0)
    assert np.all(scores[("rand_1x1", "dhd")] == 0.0)
    assert np.all(score(np.full((4, 5), 0.3), "dhd") == 0.5)

    # --- sparse images, push-pull, reconstructions -----------------------
    fallback_cases = []
    recon_grid = []
    for iname in ("rgb_23x37", "gray_16x16"):
        for kappa in (0.05, 0.25):
            for bits in (8, 4):
                for sigma in (0.7, 1.5):
                    recon_grid.append((iname, kappa, bits, sigma, None))
        recon_grid.append((iname, 0.05, 8, 1.5, 1))      # r = 1, fallback-heavy
    recon_grid.append(("gray_16x16", 0.25, 8, 1.0, 0))   # r = 0 edge case
    for iname, kappa, bits, sigma, radius in recon_grid:
        img = images[iname]
        c, h, w = img.shape
        mname = f"grad_{iname}"
        mask, n = select(scores[(mname, "paper")], kappa)
        mask_file = f"sel_paper_{mname}_{ktag(kappa)}.npy"
        assert mask_file in gd.files
        q, sp = sparsify(img, mask, bits)
        sbase = f"sparse_{iname}_{ktag(kappa)}_m{bits}"
        qfile = gd.save(sbase + "_q", q.astype(np.int32))
        vfile = gd.save(sbase + "_vhat", sp)
        if not any(e["name"] == sbase for e in doc["sparse_cases"]):
            doc["sparse_cases"].append({
                "name": sbase, "image": iname, "kappa": kappa, "bits": bits,
                "n": n, "shape": [c, h, w], "mask_file": mask_file,
                "q_file": qfile, "vhat_file": vfile})
            pp = pushpull(sp, mask)
            assert np.array_equal(pp[:, mask == 1], sp[:, mask == 1])
            doc["pushpull_cases"].append({
                "name": f"pushpull_{iname}_{ktag(kappa)}_m{bits}",
                "sparse": sbase, "shape": [c, h, w], "mask_file": mask_file,
                "vhat_file": vfile,
                "file": gd.save(f"pushpull_{iname}_{ktag(kappa)}_m{bits}", pp)})
        r = default_radius(sigma) if radius is None else radius
        rbase = f"recon_{iname}_{ktag(kappa)}_m{bits}_{stag(sigma)}_r{r}"
        _, den_m, _ = gaussian_sums(sp, mask, sigma, r)
        nfb = int(np.sum(den_m == 0))
        if nfb:
            fallback_cases.append(rbase)
        entry = {"name": rbase, "image": iname, "sparse": sbase,
                 "kappa": kappa, "bits": bits, "sigma": sigma, "radius": r,
                 "radius_default": radius is None, "shape": [c, h, w],
                 "mask_file": mask_file, "vhat_file": vfile,
                 "fallback_pixels": nfb, "outputs": {}}
        for form in FORMS:
            for keep in (True, False):
                rec = reconstruct(sp, mask, sigma, r, form, keep)
                key = f"{form}_{'keep' if keep else 'nokeep'}"
                if keep:
                    assert np.array_equal(rec[:, mask == 1], sp[:, mask == 1])
                entry["outputs"][key] = {
                    "form": form, "keep_received": keep,
                    "file": gd.save(f"{rbase}_{key}", rec),
                    "psnr_db": psnr(rec, img)}
        if r == 0:   # window = the pixel: received values, push-pull elsewhere
            pp = pushpull(sp, mask)
            for key in ("formula_keep", "formula_nokeep", "masked_keep",
                        "masked_nokeep"):
                rec = np.load(os.path.join(out, entry["outputs"][key]["file"]))
                assert np.array_equal(rec, np.where(mask[None] == 1, sp, pp))
        doc["reconstruction_cases"].append(entry)
    assert fallback_cases, "no reconstruction case exercises the fallback"
    doc["fallback_cases"] = fallback_cases

    # --- costs ------------------------------------------------------------
    for kappa, x, y, c, m, thr in ((0.25, 480, 224, 3, 8, 1.0e6),
                                   (1.0, 480, 224, 3, 8, 2.5e7),
                                   (0.05, 1600, 900, 3, 8, 3.0e6),
                                   (0.1, 37, 23, 3, 4, 1.0e5),
                                   (1e-6, 16, 16, 1, 16, 1.0)):
        bits = data_bits(kappa, x, y, c, m)
        doc["cost_cases"].append({
            "name": f"cost_{ktag(kappa)}_{x}x{y}_c{c}_m{m}", "kappa": kappa,
            "X": x, "Y": y, "C": c, "M": m, "bits": bits,
            "throughput_bps": thr, "latency_s": bits / thr})
    assert doc["cost_cases"][0]["bits"] == 645120.0

    # --- packets (extra: the wire format, from the scalar encoder) --------
    pk_cases = [("rgb_23x37", 0.05, 8, None, 7, 3), ("rgb_23x37", 0.25, 4, None, 8, 1),
                ("gray_16x16", 0.25, 8, None, 0, 0)]
    for cod in CODINGS:
        pk_cases.append(("rgb_23x37", 0.25, 8, cod, 123456, 2))
        pk_cases.append(("gray_16x16", 0.05, 5, cod, 1, 65535))
    for iname, kappa, bits, cod, frame, uav in pk_cases:
        img = images[iname]
        c, h, w = img.shape
        mname = f"grad_{iname}"
        mask, n = select(scores[(mname, "paper")], kappa)
        q, _ = sparsify(img, mask, bits)
        pkt = encode_packet(mask, q, bits, kappa, uav=uav, frame=frame,
                            coding=cod)
        dec = decode_packet(pkt)
        assert np.array_equal(dec["indices"], np.flatnonzero(mask.ravel()))
        assert np.array_equal(dec["values"],
                              q.reshape(c, -1)[:, dec["indices"]].T)
        idx = np.flatnonzero(mask.ravel())
        gaps = gaps_of(idx)
        name = f"packet_{iname}_{ktag(kappa)}_m{bits}_{cod or 'auto'}"
        doc["packet_cases"].append({
            "name": name, "image": iname, "kappa": kappa, "bits": bits,
            "uav": uav, "frame": frame, "forced_coding": cod,
            "coding": dec["coding"], "rice_k": dec["rice_k"],
            "best_rice_k": rice_best_k(gaps), "count": n,
            "index_bytes": {"bitmap": (h * w + 7) // 8,
                            "varint": len(varint_encode(gaps)),
                            "rice": (rice_bits(gaps, rice_best_k(gaps)) + 7) // 8},
            "packet_bytes": len(pkt), "crc32": struct.unpack("<I", pkt[-4:])[0],
            "mask_file": f"sel_paper_{mname}_{ktag(kappa)}.npy",
            "file": gd.save(name, np.frombuffer(pkt, dtype=np.uint8))})

    doc["files"] = sorted(gd.files)
    total = sum(os.path.getsize(os.path.join(out, f)) for f in gd.files)
    doc["total_npy_bytes"] = total
    assert total < 3_000_000, total
    with open(os.path.join(out, "sparse_golden.json"), "w") as fh:
        json.dump(doc, fh, indent=1, allow_nan=False)
        fh.write("\n")
    return doc


# ---------------------------------------------------------------------------
# self test (edge cases beyond the goldens)
# ---------------------------------------------------------------------------


def selftest() -> None:
    rng = np.random.default_rng(7)
    # selection equals a plain Python sort
    for h, w in ((1, 1), (3, 4), (9, 11)):
        sc = rng.choice([0.0, 0.25, 1.0], size=(h, w))
        for kappa in (1e-6, 0.3, 1.0):
            mask, n = select(sc, kappa)
            order = sorted(range(h * w), key=lambda p: (-sc.ravel()[p], p))[:n]
            ref = np.zeros(h * w, np.uint8)
            ref[order] = 1
            assert np.array_equal(mask.ravel(), ref)
    # scalar paper score equals the vectorised one bit for bit
    s = rng.random((5, 6))
    sc = score(s, "paper")
    for y in range(5):
        for x in range(6):
            acc, cnt = 0.0, 0
            for dy in (-1, 0, 1):
                for dx in (-1, 0, 1):
                    if (dy, dx) == (0, 0):
                        continue
                    yy, xx = y + dy, x + dx
                    if 0 <= yy < 5 and 0 <= xx < 6:
                        acc += s[yy, xx]
                        cnt += 1
            assert acc / cnt - s[y, x] == sc[y, x]
    # quantisation
    q, vh = quantise(np.array([-0.5, 0.0, 0.5, 1.0, 2.0]), 1)
    assert q.tolist() == [0, 0, 1, 1, 1]
    q, vh = quantise(np.array([0.5]), 16)
    assert q.tolist() == [32768]
    # reconstruction edge cases
    img = rng.random((2, 9, 13))
    mask, _ = select(score(rng.random((9, 13)), "paper"), 0.2)
    _, sp = sparsify(img, mask, 8)
    # all received, tiny sigma: neighbour weights exp(-200) ~ 1e-87
    full = np.ones((9, 13), np.uint8)
    _, spf = sparsify(img, full, 8)
    rec = reconstruct(spf, full, 0.05, 1, "masked", False)
    assert np.allclose(rec, spf, atol=1e-80)
    # huge sigma: masked = mean of received in the window, formula = sum / window size
    r = 2
    rec_m = reconstruct(sp, mask, 1e6, r, "masked", False)
    rec_f = reconstruct(sp, mask, 1e6, r, "formula", False)
    m = mask.astype(float)
    for y in range(9):
        for x in range(13):
            ys, xs = slice(max(0, y - r), y + r + 1), slice(max(0, x - r), x + r + 1)
            cnt = m[ys, xs].sum()
            if cnt == 0:
                continue
            tot = (m[ys, xs][None] * sp[:, ys, xs]).sum(axis=(1, 2))
            assert np.allclose(rec_m[:, y, x], tot / cnt, atol=1e-9)
            assert np.allclose(rec_f[:, y, x], tot / m[ys, xs].size, atol=1e-9)
    # empty mask: push-pull is all zeros
    z = np.zeros((9, 13), np.uint8)
    assert np.all(pushpull(np.zeros((2, 9, 13)), z) == 0.0)
    assert np.all(reconstruct(np.zeros((2, 9, 13)), z, 1.0) == 0.0)
    # one received pixel: push-pull fills the whole image with it
    one = np.zeros((9, 13), np.uint8)
    one[4, 7] = 1
    spo = np.zeros((2, 9, 13))
    spo[:, 4, 7] = [0.25, 0.75]
    pp = pushpull(spo, one)
    assert np.all(pp[0] == 0.25) and np.all(pp[1] == 0.75)
    # 1x1 images
    im1 = np.array([[[0.3]]])
    # constant image: Gx cancels exactly, Gy (-a-2a-a then +a+2a+a) leaves
    # a rounding residue ~1e-16 with the specified accumulation order
    assert gradient_importance(im1)[0, 0] < 1e-15
    m1, n1 = select(score(gradient_importance(im1), "paper"), 1e-6)
    assert n1 == 1 and m1[0, 0] == 1
    # packets: every coding round-trips, 1x1 and full masks
    for h, w, c, bits in ((1, 1, 1, 16), (3, 5, 3, 3), (20, 20, 2, 1)):
        for kappa in (1e-6, 0.5, 1.0):
            mask, _ = select(score(rng.random((h, w)), "paper"), kappa)
            q = rng.integers(0, 1 << bits, size=(c, h, w))
            for cod in (None,) + CODINGS:
                pkt = encode_packet(mask, q, bits, kappa, coding=cod)
                dec = decode_packet(pkt)
                assert np.array_equal(dec["indices"], np.flatnonzero(mask.ravel()))
                assert np.array_equal(dec["values"],
                                      q.reshape(c, -1)[:, dec["indices"]].T)
                bad = bytearray(pkt)
                bad[len(bad) // 2] ^= 0x10
                try:
                    decode_packet(bytes(bad))
                    raise AssertionError("corrupt packet accepted")
                except PacketError:
                    pass
    print("selftest ok")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    g = sub.add_parser("golden", help="write the golden .npy files + sparse_golden.json")
    g.add_argument("--out", required=True)
    sub.add_parser("selftest", help="edge-case checks")
    args = ap.parse_args(argv)
    if args.cmd == "golden":
        selftest()
        doc = generate(args.out)
        print(f"wrote {len(doc['files'])} .npy files "
              f"({doc['total_npy_bytes']} bytes) + sparse_golden.json to {args.out}")
    else:
        selftest()
    return 0


if __name__ == "__main__":
    sys.exit(main())
