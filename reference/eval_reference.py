#!/usr/bin/env python3
"""Independent NumPy reference for bhu-eval (BEV metrics and instance post-processing).

Written from the definitions (FIERY `fiery/metrics.py`, PowerBEV
`powerbev/utils/instance.py`, as summarised in docs/ARCHITECTURE.md and the
bhu-eval crate docs), not from the Rust code.  It works the way FIERY does: a
dense confusion matrix per frame (after compacting the ids of the frame, so
ids as large as 10^12 stay cheap) and a float32 IoU tested against 0.5.

  1. semantic IoU of the vehicle class (id > 0), TP/FP/FN summed over all
     frames of all sequences, IoU = TP / (TP + FP + FN), 0 if that is 0
  2. temporally consistent panoptic quality (FIERY PanopticMetric,
     n_classes=2, temporally_consistent=True, vehicles_id=1):
       segments: background (class 0) and one segment per id > 0 (class 1)
       match: float32 (inter + 1e-9) / (union + 1e-9) > 0.5, same class
       per sequence a dict target id -> pred id; a vehicle match whose target
       was mapped to another pred id counts FN + FP (and is remapped),
       otherwise TP and iou_sum += IoU; unmatched present targets FN,
       unmatched present preds FP; background only ever gets TP / iou_sum
       D = max(TP + FP/2 + FN/2, 1), PQ = iou_sum / D, SQ = iou_sum /
       max(TP, 1), RQ = TP / D
  3. PowerBEV-style post-processing: centres on frame 0 (t-1) probability
     (p > 0.1, k x k max-pool NMS, first 100 row-major), grouping of the
     frame-1 foreground by backward flow (channel 0 = column, channel 1 =
     row), nearest warping (round half to even, 0 outside) for frames >= 2,
     flow == 255 -> 0 when warping; frame 0 of the output is all 0.

IoU values are summed in float64 (inter / union); the match test is done in
float32 as FIERY does, and checked against the integer form 2*inter > union.

CLI:
  python3 reference/eval_reference.py --golden crates/bhu-eval/tests/golden/
  python3 reference/eval_reference.py --selftest
  python3 reference/eval_reference.py --bench [--sequences 64 --frames 6 --size 200 --instances 30]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

# ----------------------------------------------------------------------------------- metrics


def semantic_counts(pred, gt):
    """TP, FP, FN pixel counts of the vehicle class (id > 0) over any shape."""
    p = np.asarray(pred) > 0
    g = np.asarray(gt) > 0
    return int(np.sum(p & g)), int(np.sum(p & ~g)), int(np.sum(~p & g))


def semantic_iou(tp, fp, fn):
    den = tp + fp + fn
    return 0.0 if den == 0 else tp / den


class Panoptic:
    """FIERY's PanopticMetric state for n_classes = 2 (0 background, 1 vehicles)."""

    def __init__(self):
        self.tp = [0, 0]
        self.fp = [0, 0]
        self.fn = [0, 0]
        self.iou = [0.0, 0.0]

    def update(self, pred, gt):
        """pred, gt: integer arrays [sequences, frames, H, W]."""
        pred = np.asarray(pred)
        gt = np.asarray(gt)
        assert pred.shape == gt.shape and pred.ndim == 4
        assert pred.min(initial=0) >= 0 and gt.min(initial=0) >= 0
        for s in range(gt.shape[0]):
            mapping = {}
            for t in range(gt.shape[1]):
                self.frame(pred[s, t], gt[s, t], mapping)

    def frame(self, pred, gt, mapping):
        # Compact the ids of this frame; index 0 is always id 0 (background).
        ids = np.union1d(np.union1d(np.unique(gt), np.unique(pred)), np.array([0]))
        n = len(ids)
        ti = np.searchsorted(ids, gt.ravel())
        pi = np.searchsorted(ids, pred.ravel())
        conf = np.bincount(ti * n + pi, minlength=n * n).reshape(n, n)  # [target, pred]
        area_t = conf.sum(axis=1)
        area_p = conf.sum(axis=0)
        union = area_t[:, None] + area_p[None, :] - conf
        with np.errstate(divide="ignore", invalid="ignore"):
            iou32 = np.where(
                union > 0,
                (conf.astype(np.float32) + np.float32(1e-9))
                / (union.astype(np.float32) + np.float32(1e-9)),
                np.float32(0.0),
            ).astype(np.float32)
        cls_of = np.where(ids == 0, 0, 1)
        cls_t = np.where(area_t > 0, cls_of, -1)
        cls_p = np.where(area_p > 0, cls_of, -1)
        match = (iou32 > np.float32(0.5)) & (cls_t[:, None] == cls_p[None, :])
        # The float32 test equals the exact one for frames below 2^24 pixels.
        exact = (2 * conf > union) & (cls_t[:, None] == cls_p[None, :]) & (cls_t[:, None] >= 0)
        assert np.array_equal(match, exact), "float32 and integer match tests disagree"

        for a, b in np.argwhere(match):
            iou = conf[a, b] / union[a, b]
            c = int(cls_p[b])
            if c == 1:
                g, p = int(ids[a]), int(ids[b])
                if g in mapping and mapping[g] != p:
                    self.fn[1] += 1
                    self.fp[1] += 1
                    mapping[g] = p
                    continue
                mapping[g] = p
            self.tp[c] += 1
            self.iou[c] += float(iou)

        matched_t = match.any(axis=1)
        matched_p = match.any(axis=0)
        self.fn[1] += int(np.sum((cls_t == 1) & ~matched_t))
        self.fp[1] += int(np.sum((cls_p == 1) & ~matched_p))

    def scores(self, c=1):
        den_raw = self.tp[c] + self.fp[c] / 2 + self.fn[c] / 2
        den = max(den_raw, 1.0)
        return {
            "pq": self.iou[c] / den,
            "sq": self.iou[c] / max(self.tp[c], 1),
            "rq": self.tp[c] / den,
            "denominator": den_raw,
        }


def evaluate(pred, gt):
    """Everything the golden files and `bhu metrics --json` report."""
    m = Panoptic()
    m.update(pred, gt)
    tp, fp, fn = semantic_counts(pred, gt)
    s = m.scores()
    return {
        "iou": semantic_iou(tp, fp, fn),
        "pq": s["pq"],
        "sq": s["sq"],
        "rq": s["rq"],
        "tp": m.tp[1],
        "fp": m.fp[1],
        "fn": m.fn[1],
        "iou_sum": m.iou[1],
        "denominator": s["denominator"],
        "background_tp": m.tp[0],
        "background_iou_sum": m.iou[0],
        "semantic_tp": tp,
        "semantic_fp": fp,
        "semantic_fn": fn,
    }


# ----------------------------------------------------------------------------- post-processing


def find_centres(prob, threshold=0.1, kernel=7):
    """prob [H, W] -> (row, col) centres, row-major."""
    p = np.where(prob > threshold, prob, np.float32(-1.0)).astype(np.float32)
    before = (kernel - 1) // 2
    after = kernel - 1 - before
    padded = np.pad(p, ((before, after), (before, after)), constant_values=-np.inf)
    windows = np.lib.stride_tricks.sliding_window_view(padded, (kernel, kernel))
    pooled = windows.max(axis=(-2, -1))
    return np.argwhere((p > 0) & (p == pooled))


def group(centres, flow, fg):
    """centres [n, 2] (row, col); flow [2, H, W] (col, row); fg [H, W] -> ids [H, W]."""
    h, w = fg.shape
    out = np.zeros((h, w), dtype=np.int32)
    if len(centres) == 0:
        return out
    f = np.where(np.isfinite(flow), flow, 0.0).astype(np.float64)
    rows, cols = np.meshgrid(np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64), indexing="ij")
    y = rows + f[1]
    x = cols + f[0]
    c = centres.astype(np.float64)
    d = (c[:, 0, None, None] - y[None]) ** 2 + (c[:, 1, None, None] - x[None]) ** 2
    nearest = np.argmin(d, axis=0) + 1
    labels = np.where(fg, nearest, 0)
    used = np.unique(labels[labels > 0])
    remap = np.zeros(len(centres) + 1, dtype=np.int32)
    remap[used] = np.arange(1, len(used) + 1)
    return remap[labels]


def warp(prev, flow, fg, ignore=255.0):
    h, w = fg.shape
    f = np.where(np.isfinite(flow) & (flow != ignore), flow, 0.0).astype(np.float64)
    rows, cols = np.meshgrid(np.arange(h, dtype=np.float64), np.arange(w, dtype=np.float64), indexing="ij")
    sy = np.rint(rows + f[1])
    sx = np.rint(cols + f[0])
    ok = fg & (sy >= 0) & (sy < h) & (sx >= 0) & (sx < w)
    out = np.zeros((h, w), dtype=np.int32)
    out[ok] = prev[sy[ok].astype(np.int64), sx[ok].astype(np.int64)]
    return out


def postprocess(prob, fg, flow, threshold=0.1, kernel=7, max_centres=100):
    """prob [F, H, W], fg [F, H, W] bool, flow [F, 2, H, W] -> ids [F, H, W] int32."""
    frames, h, w = prob.shape
    out = np.zeros((frames, h, w), dtype=np.int32)
    centres = find_centres(prob[0], threshold, kernel)[:max_centres]
    out[1] = group(centres, flow[1], fg[1])
    for t in range(2, frames):
        out[t] = warp(out[t - 1], flow[t], fg[t])
    return out, centres


# ------------------------------------------------------------------------------ case makers


def boxes_sequence(rng, frames, h, w, n_inst, size=(3, 8)):
    """Moving, occluding boxes: ids 1..n_inst, later ids drawn on top. -> int64 [F, H, W]."""
    out = np.zeros((frames, h, w), dtype=np.int64)
    state = []
    for _ in range(n_inst):
        bh, bw = rng.integers(size[0], size[1] + 1, size=2)
        r, c = rng.integers(-2, h - 1), rng.integers(-2, w - 1)
        vr, vc = rng.integers(-2, 3, size=2)
        state.append([bh, bw, r, c, vr, vc])
    for t in range(frames):
        for k, (bh, bw, r, c, vr, vc) in enumerate(state):
            rr, cc = r + vr * t, c + vc * t
            r0, r1 = max(rr, 0), min(rr + bh, h)
            c0, c1 = max(cc, 0), min(cc + bw, w)
            if r0 < r1 and c0 < c1:
                out[t, r0:r1, c0:c1] = k + 1
    return out


def perturb(rng, gt, id_pool, p_drop=0.1, p_switch=0.1, jitter=1, n_false=1):
    """A plausible prediction of one gt sequence [F, H, W]: shifted instances, drops, false
    positives, relabelled to ids from `id_pool`, occasional identity switches."""
    frames, h, w = gt.shape
    out = np.zeros_like(gt)
    ids = [int(i) for i in np.unique(gt) if i > 0]
    label = {i: int(rng.choice(id_pool)) for i in ids}
    for t in range(frames):
        for i in ids:
            if rng.random() < p_switch:
                label[i] = int(rng.choice(id_pool))
            if rng.random() < p_drop:
                continue
            mask = gt[t] == i
            dr, dc = rng.integers(-jitter, jitter + 1, size=2)
            mask = np.roll(np.roll(mask, dr, axis=0), dc, axis=1)
            out[t][mask] = label[i]
        for _ in range(n_false):
            if rng.random() < 0.5:
                r, c = rng.integers(0, h - 2), rng.integers(0, w - 2)
                out[t, r:r + 2, c:c + 3] = int(rng.choice(id_pool))
    return out


def random_case(seed, sequences, frames, h, w, n_inst, id_pool):
    rng = np.random.default_rng(seed)
    gt = np.stack([boxes_sequence(rng, frames, h, w, n_inst) for _ in range(sequences)])
    pred = np.stack([perturb(rng, gt[s], id_pool) for s in range(sequences)])
    return pred, gt


def box(h, w, r0, r1, c0, c1, v, out=None):
    out = np.zeros((h, w), dtype=np.int64) if out is None else out
    out[r0:r1, c0:c1] = v
    return out


def adversarial_cases():
    """Hand-made cases: name -> (pred, gt) of shape [S, F, H, W]."""
    H = W = 8
    cases = {}

    # Identity switches: A (gt 1) is predicted 5, 5, 6, 6, 5; B (gt 2) and C (gt 3) swap their
    # pred ids at frame 2 and keep them.
    gt = np.zeros((1, 5, H, W), dtype=np.int64)
    pred = np.zeros_like(gt)
    a_ids = [5, 5, 6, 6, 5]
    for t in range(5):
        box(H, W, 0, 2, 0, 3, 1, gt[0, t])
        box(H, W, 0, 2, 0, 3, a_ids[t], pred[0, t])
        box(H, W, 4, 6, 0, 2, 2, gt[0, t])
        box(H, W, 4, 6, 4, 6, 3, gt[0, t])
        b, c = (7, 8) if t < 2 else (8, 7)
        box(H, W, 4, 6, 0, 2, b, pred[0, t])
        box(H, W, 4, 6, 4, 6, c, pred[0, t])
    cases["id_swap"] = (pred, gt)

    # Splits and merges: gt 1 (8 px) predicted as 3 (5 px, IoU 5/8 > 0.5) + 4 (3 px);
    # gt 2 (4 px) + gt 3 (4 px) predicted as one 9 (8 px, IoU 1/2 each: no match);
    # gt 5 (6 px) split into halves 10, 11 (IoU 1/2 each: no match).
    gt = np.zeros((1, 2, H, W), dtype=np.int64)
    pred = np.zeros_like(gt)
    for t in range(2):
        box(H, W, 0, 2, 0, 4, 1, gt[0, t])
        box(H, W, 0, 2, 0, 2, 3, pred[0, t])
        pred[0, t, 0, 2] = 3
        pred[0, t, 0, 3] = 4
        pred[0, t, 1, 2:4] = 4
        box(H, W, 3, 5, 0, 2, 2, gt[0, t])
        box(H, W, 3, 5, 2, 4, 3, gt[0, t])
        box(H, W, 3, 5, 0, 4, 9, pred[0, t])
        box(H, W, 6, 8, 0, 3, 5, gt[0, t])
        box(H, W, 6, 8, 0, 3, 10, pred[0, t])
        pred[0, t, 7, 0:3] = 11
    cases["split_merge"] = (pred, gt)

    # Empty frames: nothing; only gt; only pred; both; an all-foreground frame on both sides.
    gt = np.zeros((1, 5, H, W), dtype=np.int64)
    pred = np.zeros_like(gt)
    box(H, W, 1, 3, 1, 3, 4, gt[0, 1])
    box(H, W, 5, 7, 5, 7, 2, pred[0, 2])
    box(H, W, 1, 3, 1, 3, 4, gt[0, 3])
    box(H, W, 1, 3, 1, 4, 9, pred[0, 3])
    gt[0, 4] = 4
    gt[0, 4, :, 6:] = 1
    pred[0, 4] = 9
    pred[0, 4, :, 5:] = 3
    cases["empty_frames"] = (pred, gt)

    # IoU around 0.5 on one 1x16 strip per frame: inter/union = 4/8 (no), 5/9 (yes), 4/9 (no),
    # 8/15 (yes), 7/15 (no), 1/2 with 1 px (no), 2/3 (yes).
    specs = [((0, 4), (0, 8)), ((0, 5), (0, 9)), ((0, 4), (0, 9)), ((0, 8), (0, 15)),
             ((0, 7), (0, 15)), ((0, 1), (0, 2)), ((0, 2), (0, 3))]
    gt = np.zeros((1, len(specs), 2, 16), dtype=np.int64)
    pred = np.zeros_like(gt)
    for t, ((p0, p1), (g0, g1)) in enumerate(specs):
        gt[0, t, 0, g0:g1] = 3
        pred[0, t, 0, p0:p1] = 3
    cases["iou_half"] = (pred, gt)

    # Disappear and reappear: the mapping persists over the gap, so a new pred id on return
    # is a switch; one pred id (6) follows two different targets without penalty.
    gt = np.zeros((1, 5, H, W), dtype=np.int64)
    pred = np.zeros_like(gt)
    for t, (g, p) in enumerate([(1, 6), (0, 0), (1, 7), (2, 6), (2, 6)]):
        if g:
            box(H, W, 2, 5, 2, 5, g, gt[0, t])
            box(H, W, 2, 5, 2, 5, p, pred[0, t])
    cases["reappear"] = (pred, gt)
    return cases


def large_id_case(seed):
    rng = np.random.default_rng(seed)
    pool = np.array([7, 1_000_000_000, 2_147_483_647, 123_456_789, 65_537, 2_000_000_011])
    pred, gt = random_case(seed, 2, 4, 16, 16, 5, pool)
    # gt relabelled with large, non-consecutive ids too (consistently per sequence).
    for s in range(gt.shape[0]):
        lut = {0: 0}
        for i in np.unique(gt[s]):
            if i > 0:
                lut[int(i)] = int(rng.integers(1, 2**31 - 1))
        gt[s] = np.vectorize(lut.__getitem__)(gt[s])
    return pred, gt


def postprocess_cases():
    """Hand-made 'two_blobs' and a pseudo-random 'random_field'."""
    cases = {}
    F, H, W = 4, 24, 24
    rows, cols = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    prob = np.zeros((F, H, W), dtype=np.float32)
    fg = np.zeros((F, H, W), dtype=bool)
    flow = np.zeros((F, 2, H, W), dtype=np.float32)
    rng = np.random.default_rng(7)
    # Vehicles: t-1 centre (row, col), size, velocity per frame (row, col).
    vehicles = [((6, 6), (3, 4), (1, 2)), ((16, 17), (4, 3), (-1, 1))]
    for (cr, cc), (bh, bw), (vr, vc) in vehicles:
        prob[0] = np.maximum(prob[0], 0.9 * np.exp(-((rows - cr) ** 2 + (cols - cc) ** 2) / 4.0))
        for t in range(1, F):
            r0 = cr + vr * t - bh // 2
            c0 = cc + vc * t - bw // 2
            m = (rows >= r0) & (rows < r0 + bh) & (cols >= c0) & (cols < c0 + bw)
            fg[t] |= m
            prob[t][m] = 0.8
            if t == 1:
                # Centripetal backward flow to the t-1 centre, plus noise below 0.4 px.
                flow[t, 0][m] = (cc - cols[m]) + rng.uniform(-0.4, 0.4, m.sum())
                flow[t, 1][m] = (cr - rows[m]) + rng.uniform(-0.4, 0.4, m.sum())
            else:
                flow[t, 0][m] = -vc + rng.uniform(-0.4, 0.4, m.sum())
                flow[t, 1][m] = -vr + rng.uniform(-0.4, 0.4, m.sum())
    # A new object appearing at frame 2 (its flow points at background: id 0), a pixel whose flow
    # leaves the grid (0), and an ignored flow (255 -> 0, keeps the id under the pixel).
    fg[2, 20:22, 2:4] = True
    flow[2, :, 20:22, 2:4] = 0.0
    fg[3, 0, 23] = True
    flow[3, 0, 0, 23] = 5.0
    assert fg[3, 8, 10]  # inside vehicle A at frame 3
    flow[3, :, 8, 10] = 255.0
    flow[0] = 255.0  # frame 0 flow is never used
    cases["two_blobs"] = (prob, fg, flow)

    # Random field: smooth random bumps, foreground where the frame's own probability > 0.5,
    # random flows of a few pixels, a NaN probability and a NaN flow component.
    rng = np.random.default_rng(11)
    F, H, W = 4, 32, 32
    rows, cols = np.meshgrid(np.arange(H), np.arange(W), indexing="ij")
    prob = np.zeros((F, H, W), dtype=np.float32)
    for t in range(F):
        for _ in range(8):
            cr, cc = rng.uniform(0, H), rng.uniform(0, W)
            s2 = rng.uniform(2.0, 8.0)
            a = rng.uniform(0.3, 1.0)
            prob[t] = np.maximum(prob[t], a * np.exp(-((rows - cr) ** 2 + (cols - cc) ** 2) / s2))
    prob[0, 3, 3] = np.nan
    fg = prob > 0.5
    flow = rng.normal(0.0, 2.0, size=(F, 2, H, W)).astype(np.float32)
    flow[1, 0, 5, 5] = np.nan
    cases["random_field"] = (prob.astype(np.float32), fg, flow)
    return cases


# ---------------------------------------------------------------------------------- commands


def save(path, arr):
    np.save(path, np.ascontiguousarray(arr))


def golden(out_dir):
    os.makedirs(out_dir, exist_ok=True)
    panoptic_cases = {}
    panoptic_cases["random_small"] = random_case(1, 3, 4, 20, 20, 6, np.arange(1, 12))
    panoptic_cases["random_sparse_ids"] = random_case(2, 2, 5, 16, 16, 8, np.array([3, 17, 40, 41, 999, 5000]))
    panoptic_cases["many_sequences"] = random_case(3, 6, 3, 12, 12, 4, np.arange(1, 6))
    panoptic_cases.update(adversarial_cases())
    panoptic_cases["large_ids"] = large_id_case(4)
    # int64 ids beyond int32 (the CLI accepts int64): same maps as id_swap times 10^12 + id.
    p, g = panoptic_cases["id_swap"]
    panoptic_cases["large_ids_i64"] = (np.where(p > 0, p + 10**12, 0), np.where(g > 0, g * 10**12 + 1, 0))

    manifest = {"panoptic": [], "postprocess": []}
    for name, (pred, gt) in panoptic_cases.items():
        dtype = np.int64 if name.endswith("_i64") else np.int32
        assert pred.max() <= np.iinfo(dtype).max and gt.max() <= np.iinfo(dtype).max
        pred = pred.astype(dtype)
        gt = gt.astype(dtype)
        save(os.path.join(out_dir, f"pq_{name}_pred.npy"), pred)
        save(os.path.join(out_dir, f"pq_{name}_gt.npy"), gt)
        entry = {"name": name, "pred": f"pq_{name}_pred.npy", "gt": f"pq_{name}_gt.npy",
                 "shape": list(gt.shape), "dtype": np.dtype(dtype).name}
        entry.update(evaluate(pred, gt))
        manifest["panoptic"].append(entry)

    for name, (prob, fg, flow) in postprocess_cases().items():
        ids, centres = postprocess(prob, fg, flow)
        for suffix, arr in [("prob", prob), ("fg", fg), ("flow", flow), ("ids", ids)]:
            save(os.path.join(out_dir, f"post_{name}_{suffix}.npy"), arr)
        manifest["postprocess"].append({
            "name": name, "shape": list(prob.shape),
            "prob": f"post_{name}_prob.npy", "fg": f"post_{name}_fg.npy",
            "flow": f"post_{name}_flow.npy", "ids": f"post_{name}_ids.npy",
            "centre_threshold": 0.1, "nms_kernel_size": 7, "max_centres": 100,
            "centres": centres.tolist(),
            "n_instances_t0": int(ids[1].max()),
        })
    with open(os.path.join(out_dir, "expected.json"), "w") as f:
        json.dump(manifest, f, indent=1, sort_keys=True)
        f.write("\n")
    total = sum(os.path.getsize(os.path.join(out_dir, n)) for n in os.listdir(out_dir))
    print(f"wrote {len(manifest['panoptic'])} panoptic and {len(manifest['postprocess'])} "
          f"post-processing cases to {out_dir} ({total / 1024:.1f} KiB)")
    for e in manifest["panoptic"]:
        print(f"  {e['name']:>18}: tp {e['tp']:3d} fp {e['fp']:3d} fn {e['fn']:3d} "
              f"pq {e['pq']:.4f} sq {e['sq']:.4f} rq {e['rq']:.4f} iou {e['iou']:.4f}")
    for e in manifest["postprocess"]:
        print(f"  {e['name']:>18}: {len(e['centres'])} centres, {e['n_instances_t0']} instances at t0")


def selftest():
    """Hand-reasoned tiny cases of FIERY's semantics."""
    def run(pred, gt):
        return evaluate(np.asarray(pred)[None], np.asarray(gt)[None])

    # Perfect: 2 vehicles, 2 frames.
    g = np.array([[[0, 1, 1], [2, 2, 0]]] * 2)
    r = run(g, g)
    assert (r["tp"], r["fp"], r["fn"]) == (4, 0, 0) and r["pq"] == r["sq"] == r["rq"] == 1.0
    assert r["background_tp"] == 2
    # Switch: frame 1 pred id changes -> FN+FP; frame 2 the new id -> TP.
    g = np.array([[[1, 1, 0]]] * 3)
    p = np.array([[[5, 5, 0]], [[6, 6, 0]], [[6, 6, 0]]])
    r = run(p, g)
    assert (r["tp"], r["fp"], r["fn"]) == (2, 1, 1), r
    assert abs(r["pq"] - 2 / 3) < 1e-12 and r["sq"] == 1.0
    # IoU exactly 1/2: no match -> FN + FP.
    r = run([[[3, 0, 0]]], [[[4, 4, 0]]])
    assert (r["tp"], r["fp"], r["fn"]) == (0, 1, 1), r
    # IoU 2/3: match, SQ = 2/3.
    r = run([[[3, 3, 0]]], [[[4, 4, 4]]])
    assert (r["tp"], r["fp"], r["fn"]) == (1, 0, 0) and abs(r["sq"] - 2 / 3) < 1e-12
    assert r["background_tp"] == 0  # pred background {2} vs gt background {}: IoU 0
    # Nothing at all: all scores 0, denominator 0.
    r = run(np.zeros((2, 2, 2)), np.zeros((2, 2, 2)))
    assert r["pq"] == r["sq"] == r["rq"] == r["iou"] == 0.0 and r["denominator"] == 0.0
    # Post-processing: plateau gives two centres; grouping uses column-first flow.
    c = find_centres(np.array([[0.0, 0.9, 0.9, 0.0]], dtype=np.float32), 0.1, 3)
    assert c.tolist() == [[0, 1], [0, 2]]
    fl = np.zeros((2, 1, 4))
    fl[0] = [0.0, 0.0, 2.0, 1.0]  # columns
    ids = group(np.array([[0, 0], [0, 3]]), fl, np.array([[True, True, True, True]]))
    assert ids.tolist() == [[1, 1, 2, 2]], ids
    print("selftest ok")


def bench(sequences, frames, size, instances, repeats):
    rng = np.random.default_rng(0)
    gt = np.stack([boxes_sequence(rng, frames, size, size, instances, size=(4, 12))
                   for _ in range(sequences)]).astype(np.int32)
    pred = np.stack([perturb(rng, gt[s], np.arange(1, 200), n_false=3)
                     for s in range(sequences)]).astype(np.int32)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        m = Panoptic()
        m.update(pred, gt)
        times.append(time.perf_counter() - t0)
    n_inst = np.mean([len(np.unique(gt[s, t])) - 1 for s in range(sequences) for t in range(frames)])
    s = m.scores()
    print(json.dumps({
        "shape": list(gt.shape), "mean_gt_instances_per_frame": round(float(n_inst), 1),
        "best_s": min(times), "median_s": float(np.median(times)),
        "pq": s["pq"], "tp": m.tp[1], "fp": m.fp[1], "fn": m.fn[1],
    }))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--golden", metavar="DIR", help="write golden cases to DIR")
    ap.add_argument("--selftest", action="store_true")
    ap.add_argument("--bench", action="store_true", help="time the reference PQ (numpy peer)")
    ap.add_argument("--sequences", type=int, default=64)
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--size", type=int, default=200)
    ap.add_argument("--instances", type=int, default=30)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--write-bench", metavar="DIR", help="write the --bench arrays as DIR/{pred,gt}.npy")
    ap.add_argument("--pred", help="score a prediction file (int32 [sequence, frame, H, W]) ...")
    ap.add_argument("--gt", help="... against this ground truth, as `bhu metrics --json` does")
    a = ap.parse_args()
    if a.pred or a.gt:
        if not (a.pred and a.gt):
            ap.error("--pred and --gt go together")
        t0 = time.perf_counter()
        pred, gt = np.load(a.pred), np.load(a.gt)
        out = evaluate(pred, gt)
        out["seconds"] = time.perf_counter() - t0
        print(json.dumps(out))
        return
    if a.write_bench:
        rng = np.random.default_rng(0)
        gt = np.stack([boxes_sequence(rng, a.frames, a.size, a.size, a.instances, size=(4, 12))
                       for _ in range(a.sequences)]).astype(np.int32)
        pred = np.stack([perturb(rng, gt[s], np.arange(1, 200), n_false=3)
                         for s in range(a.sequences)]).astype(np.int32)
        os.makedirs(a.write_bench, exist_ok=True)
        np.save(os.path.join(a.write_bench, "pred.npy"), pred)
        np.save(os.path.join(a.write_bench, "gt.npy"), gt)
        return
    if not (a.golden or a.selftest or a.bench):
        ap.error("one of --golden, --selftest, --bench, --write-bench, --pred/--gt")
    if a.selftest:
        selftest()
    if a.golden:
        golden(a.golden)
    if a.bench:
        bench(a.sequences, a.frames, a.size, a.instances, a.repeats)


if __name__ == "__main__":
    main()
