#!/usr/bin/env python3
"""Independent NumPy reference for bhu-perception's PowerBEV losses (src/loss.rs).

Written from PowerBEV's powerbev/losses.py and trainer.py::calculate_loss (torch
semantics spelled out in NumPy, float64 throughout):

  segmentation: F.cross_entropy(weight=w, ignore_index=255, reduction='none')
                -> per pixel  -w[y] * log_softmax(x)[y], 0 where y == ignore
                * gamma**s (output frame s), view (b, s, H*W), sort descending,
                keep the first k = int(r * H * W), torch.mean
  flow:         |pred - target| (L1) or smooth L1 (beta 1), summed over the 2
                channels, * gamma**s, mean over pixels with target[:, :, 0] != 255
                (0 if there are none)
  total:        lam_seg / (2 e^w_seg) L_seg + w_seg/2 + lam_flow / (2 e^w_flow) L_flow + w_flow/2

The inputs are closed-form (sines of the linear index, integer hashes for the
labels), so tests/loss.rs regenerates exactly the same tensors without files.
Inputs are rounded to float32 first, as the Rust tests feed f32 tensors.

Run:  python3 reference/loss_reference.py
and paste the printed values into crates/bhu-perception/tests/loss.rs.
"""

import numpy as np

IGNORE = 255


def seg_inputs(b, s, c, h, w):
    """logits[b,s,c,h,w] = 3 sin(0.7 p + 1.3 k + 0.1), p the linear (b,s,h,w) pixel
    index, k the class; label = ignore if (7919 p + 13) % 11 == 0 else (7919 p + 13) % 11 % c."""
    p = np.arange(b * s * h * w).reshape(b, s, 1, h, w)
    k = np.arange(c).reshape(1, 1, c, 1, 1)
    logits = (3.0 * np.sin(0.7 * p + 1.3 * k + 0.1)).astype(np.float32).astype(np.float64)
    hsh = (np.arange(b * s * h * w) * 7919 + 13) % 11
    label = np.where(hsh == 0, IGNORE, hsh % c).reshape(b, s, h, w)
    return logits, label


def flow_inputs(b, s, h, w, ignore_all=False):
    """pred[j] = 4 sin(0.31 j), target[j] = 3 cos(0.17 j + 0.5), j the linear
    (b,s,ch,h,w) index; pixel p (linear (b,s,h,w)) ignored (both channels 255) if
    (31 p + 7) % 5 == 0, or always with ignore_all."""
    j = np.arange(b * s * 2 * h * w).reshape(b, s, 2, h, w)
    pred = (4.0 * np.sin(0.31 * j)).astype(np.float32).astype(np.float64)
    target = (3.0 * np.cos(0.17 * j + 0.5)).astype(np.float32).astype(np.float64)
    p = np.arange(b * s * h * w).reshape(b, s, 1, h, w)
    ign = ((31 * p + 7) % 5 == 0) | ignore_all
    target = np.where(np.broadcast_to(ign, target.shape), float(IGNORE), target)
    return pred, target


def log_softmax(x, axis):
    m = x.max(axis=axis, keepdims=True)
    return x - m - np.log(np.exp(x - m).sum(axis=axis, keepdims=True))


def segmentation_loss(logits, label, class_weights, top_k_ratio, gamma):
    b, s, c, h, w = logits.shape
    lp = log_softmax(logits, 2)
    valid = label != IGNORE
    y = np.where(valid, label, 0)
    picked = np.take_along_axis(lp, y[:, :, None], axis=2)[:, :, 0]
    loss = np.where(valid, -np.asarray(class_weights)[y] * picked, 0.0)
    loss = loss * (gamma ** np.arange(s)).reshape(1, s, 1, 1)
    loss = loss.reshape(b, s, h * w)
    k = int(top_k_ratio * h * w)
    loss = -np.sort(-loss, axis=2)[:, :, :k]
    return loss.mean()


def flow_loss(pred, target, gamma, norm):
    mask = target[:, :, :1] != IGNORE
    if mask.sum() == 0:
        return 0.0
    d = np.abs(pred - target)
    if norm == "l1":
        loss = d
    else:
        loss = np.where(d < 1.0, 0.5 * d * d, d - 0.5)
    loss = loss.sum(axis=2, keepdims=True)
    s = loss.shape[1]
    loss = loss * (gamma ** np.arange(s)).reshape(1, s, 1, 1, 1)
    return loss[mask].mean()


def total(l_seg, l_flow, w_seg, w_flow, lam_seg=200.0, lam_flow=0.1):
    return (lam_seg / (2 * np.exp(w_seg)) * l_seg + 0.5 * w_seg
            + lam_flow / (2 * np.exp(w_flow)) * l_flow + 0.5 * w_flow)


def main():
    out = {}
    lg, lb = seg_inputs(2, 3, 2, 5, 7)
    out["SEG_DEFAULT (2x3x2x5x7, w [1,2], r 0.25, g 0.95)"] = segmentation_loss(lg, lb, [1.0, 2.0], 0.25, 0.95)
    out["SEG_ALL_PIXELS (same, r 1.0, g 0.95)"] = segmentation_loss(lg, lb, [1.0, 2.0], 1.0, 0.95)
    lg3, lb3 = seg_inputs(1, 4, 3, 6, 5)
    out["SEG_3CLASS (1x4x3x6x5, w [0.5,3,1.5], r 0.1, g 0.5)"] = segmentation_loss(lg3, lb3, [0.5, 3.0, 1.5], 0.1, 0.5)
    fp, ft = flow_inputs(2, 3, 5, 7)
    out["FLOW_L1 (2x3x2x5x7, g 0.95)"] = flow_loss(fp, ft, 0.95, "l1")
    out["FLOW_SMOOTH_L1 (same)"] = flow_loss(fp, ft, 0.95, "smooth")
    fpa, fta = flow_inputs(1, 2, 3, 4, ignore_all=True)
    out["FLOW_ALL_IGNORED"] = flow_loss(fpa, fta, 0.95, "l1")
    l_seg = out["SEG_DEFAULT (2x3x2x5x7, w [1,2], r 0.25, g 0.95)"]
    l_flow = out["FLOW_L1 (2x3x2x5x7, g 0.95)"]
    out["TOTAL (w_seg 0.3, w_flow -0.2)"] = total(l_seg, l_flow, 0.3, -0.2)
    out["DTOTAL_DWSEG (w_seg 0.3)"] = -200.0 / (2 * np.exp(0.3)) * l_seg + 0.5
    out["DTOTAL_DWFLOW (w_flow -0.2)"] = -0.1 / (2 * np.exp(-0.2)) * l_flow + 0.5
    for k, v in out.items():
        print(f"{k}: {float(v):.12e}")


if __name__ == "__main__":
    main()
