#!/usr/bin/env python3
"""Converts official PyTorch Swin / MaskDINO checkpoints to a SafeTensors file with bhu's
parameter names and layouts, for `bhu train --init-weights FILE`
(`bhu_perception::checkpoint::load_safetensors_parts`).

Inputs (`.pth` / `.pt`: a state_dict, or a dict holding it under "model" or "state_dict"):
  (a) a Swin backbone with Microsoft / detectron2 key names (`patch_embed.proj.*`,
      `patch_embed.norm.*`, `layers.{i}.blocks.{j}.{norm1,attn.qkv,attn.proj,
      attn.relative_position_bias_table,norm2,mlp.fc1,mlp.fc2}.*`, `layers.{i}.downsample.
      {norm,reduction}.*`, `norm{i}.*`), bare or under `backbone.` (a MaskDINO / Mask2Former
      model); the buffers `relative_position_index` / `attn_mask` are skipped, and so are the
      classification `head.*` and final `norm.*` (unless --fill-out-norms, below);
  (b) MaskDINO's pixel decoder (`MaskDINOEncoder`, `sem_seg_head.pixel_decoder.*` of a MaskDINO
      model, or bare): `input_proj.{i}.{0,1}`, `transformer.level_embed`,
      `transformer.encoder.layers.{k}.{self_attn.{sampling_offsets,attention_weights,value_proj,
      output_proj},norm1,linear1,linear2,norm2}`, `adapter_1` (res2 lateral conv + `.norm`),
      `layer_1` (output conv + `.norm`), `mask_features`.
Everything else of a MaskDINO model (`sem_seg_head.predictor.*`, `criterion.*`, `pixel_mean`,
...) and the part not asked for is skipped and listed; a key inside a converted part that is
not understood is an error naming it.

Output: `backbone.*` (bhu `SwinBackbone`: patch_embed, stages.{i}.blocks.{j}, merges.{i},
out_norms.{i}) and/or `pixel_decoder.*` (bhu `PixelDecoder`: input_proj.{l}.{conv,norm},
level_embed, encoder.layers.{k}, lateral, output_conv, mask_features), the module paths of
`BhuModel`. Layouts: burn's `Linear.weight` is [d_in, d_out] (PyTorch's transposed); LayerNorm
and GroupNorm weight/bias are `gamma`/`beta`; convolutions as PyTorch. All tensors are written
as float32.

Encoder levels. bhu orders the encoder levels fine to coarse: res3, res4, res5 (the backbone
levels after res2), then the extra stride-2 levels in the order they are made. MaskDINO with
FEATURE_ORDER low2high has the backbone levels fine to coarse but the extra levels reversed
(coarsest first); high2low reverses everything. The converter reorders `level_embed` and the
level axis of `sampling_offsets` / `attention_weights` (which needs --decoder-heads when there is
more than one level to reorder; MaskDINO's NHEADS, default 8), and maps `input_proj` (detected
from the kernel sizes and input channels). MaskDINO's released Swin-L models ("4s") also feed
res2 to the encoder, which bhu does not (res2 feeds the mask branch only): --drop-res2-level
removes that level (its input projection, level embedding and sampling offsets / attention
weights; the remaining weights are renormalised by the softmax, so the result is an
initialisation, not an exact copy of MaskDINO's encoder). With more than one extra level
MaskDINO's forward pairs the reversed extra levels with unreversed positional encodings, which
bhu cannot reproduce: such encoders need --allow-inexact. The released MaskDINO models have one
extra level (3s: res3-res5 + 1; 4s: res2-res5 + 1).

Usage:
  python3 reference/convert_weights.py CKPT --part backbone|pixel_decoder|both --out FILE \
      [--prefix module.] [--decoder-heads 8] [--drop-res2-level] [--fill-out-norms]
  python3 reference/convert_weights.py --make-test-fixture DIR
  python3 reference/convert_weights.py --self-check

--make-test-fixture builds a tiny Swin (embed 8, depths [2,1,1,1], heads [1,2,2,4], window 7)
and a tiny MaskDINO pixel decoder (d_model 16, 1 encoder layer, 2 heads, 2 points, FFN 32,
mask_dim 8, GroupNorm 4, 4 levels: res3, res4, res5 + 1 extra; FEATURE_ORDER low2high) written as ports of the official
code (MaskDINO `maskdino/modeling/backbone/swin.py` and `pixel_decoder/maskdino_encoder.py`, with
the official module names), seeded and perturbed so that no weight keeps its structured
initialisation; saves `tiny_official.pth` as a MaskDINO model checkpoint ({"model": ...}, with
a predictor and criterion tensor to be skipped), converts it to `tiny_bhu.safetensors`, and writes
`golden.json`: for the input image of `fixture_image` (a formula, no RNG), the four Swin stage
outputs, the pixel decoder's mask features and its four multi-scale maps (shape, sum, sum of
|x|, and values at a few flat indices). `crates/bhu-perception/tests/convert.rs` checks bhu
against them.

Only torch and numpy are needed (the SafeTensors writer is below).
"""

import argparse
import json
import math
import os
import re
import struct
import sys
from collections import OrderedDict

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

# --------------------------------------------------------------------------------------------
# SafeTensors: 8-byte little-endian header length, JSON header, raw little-endian data.
# --------------------------------------------------------------------------------------------


def write_safetensors(path, tensors, metadata=None):
    """tensors: {name: np.ndarray (float32)}; names sorted, data 8-byte aligned header."""
    header = {}
    blobs = []
    offset = 0
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name], dtype="<f4")
        raw = a.tobytes()
        header[name] = {"dtype": "F32", "shape": list(a.shape), "data_offsets": [offset, offset + len(raw)]}
        blobs.append(raw)
        offset += len(raw)
    if metadata:
        header["__metadata__"] = {str(k): str(v) for k, v in metadata.items()}
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * ((8 - len(text) % 8) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for raw in blobs:
            f.write(raw)


def read_safetensors(path):
    """{name: np.ndarray} of an F32 SafeTensors file (the converter's own output)."""
    with open(path, "rb") as f:
        n = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(n))
        data = f.read()
    out = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        if info["dtype"] != "F32":
            raise ValueError(f"{path}: {name} has dtype {info['dtype']}, expected F32")
        b, e = info["data_offsets"]
        out[name] = np.frombuffer(data[b:e], dtype="<f4").reshape(info["shape"])
    return out


# --------------------------------------------------------------------------------------------
# Checkpoint reading
# --------------------------------------------------------------------------------------------


class ConvertError(Exception):
    pass


def load_state_dict(path, trust_pickle=False):
    try:
        obj = torch.load(path, map_location="cpu", weights_only=not trust_pickle)
    except Exception as e:  # noqa: BLE001 - report any unpickling failure with the hint
        raise ConvertError(
            f"{path}: cannot be read with torch.load(weights_only={not trust_pickle}): {e}\n"
            "(a checkpoint pickling more than tensors needs --trust-pickle, which runs its "
            "pickled code: only for files you trust)") from e
    if isinstance(obj, dict):
        for k in ("model", "state_dict"):
            if k in obj and isinstance(obj[k], dict):
                obj = obj[k]
                break
    if not isinstance(obj, dict):
        raise ConvertError(f"{path}: expected a state_dict, got {type(obj).__name__}")
    out = OrderedDict()
    for k, v in obj.items():
        if isinstance(v, np.ndarray):
            v = torch.from_numpy(v)
        if not torch.is_tensor(v):
            raise ConvertError(f"{path}: entry {k!r} is a {type(v).__name__}, not a tensor")
        out[k] = v
    return out


SWIN_ROOTS = {"patch_embed", "layers", "norm", "head", "absolute_pos_embed"}
DECODER_ROOTS = {"input_proj", "transformer", "adapter_1", "layer_1", "mask_features", "pe_layer"}
MASKDINO_OTHER = ("sem_seg_head.", "criterion.", "pixel_mean", "pixel_std")


def split_parts(sd, prefix):
    """Sorts the keys into backbone / pixel_decoder (prefix-stripped) / other (skipped);
    a key of none of them is an error."""
    parts = {"backbone": OrderedDict(), "pixel_decoder": OrderedDict(), "other": OrderedDict()}
    unknown = []
    for key, v in sd.items():
        k = key
        if prefix:
            if not k.startswith(prefix):
                unknown.append(f"{key} (does not start with --prefix {prefix!r})")
                continue
            k = k[len(prefix):]
        root = k.split(".")[0]
        if k.startswith("backbone."):
            parts["backbone"][k[len("backbone."):]] = v
        elif k.startswith("sem_seg_head.pixel_decoder."):
            parts["pixel_decoder"][k[len("sem_seg_head.pixel_decoder."):]] = v
        elif k.startswith(MASKDINO_OTHER):
            parts["other"][k] = v
        elif root in SWIN_ROOTS or re.fullmatch(r"norm\d+", root):
            parts["backbone"][k] = v
        elif root in DECODER_ROOTS:
            parts["pixel_decoder"][k] = v
        else:
            unknown.append(key)
    if unknown:
        firsts = {k.split(".")[0] for k in sd}
        hint = (f"\n(every key starts with '{firsts.pop()}.': strip it with --prefix)"
                if len(firsts) == 1 and not prefix else "")
        more = f"\n  … and {len(unknown) - 20} more" if len(unknown) > 20 else ""
        raise ConvertError(f"{len(unknown)} keys of neither a Swin backbone nor a MaskDINO pixel "
                           "decoder:\n  " + "\n  ".join(unknown[:20]) + more + hint)
    return parts


def np32(t):
    return t.detach().to(torch.float32).cpu().numpy()


# --------------------------------------------------------------------------------------------
# Swin backbone
# --------------------------------------------------------------------------------------------


def convert_backbone(sd, fill_out_norms=False):
    """sd: Swin keys without prefix → ({bhu name: array}, skipped keys, info)."""
    out, skipped, errors = OrderedDict(), [], []
    used = set()

    def take(src, dst, kind="copy"):
        if src not in sd:
            errors.append(f"missing: {src}")
            return
        used.add(src)
        a = np32(sd[src])
        if kind == "linear":
            a = a.T
        out["backbone." + dst] = a

    def norm(src, dst):
        take(src + ".weight", dst + ".gamma")
        take(src + ".bias", dst + ".beta")

    if "absolute_pos_embed" in sd:
        raise ConvertError("absolute_pos_embed: Swin with absolute position embedding (APE) is "
                           "not supported by bhu")
    blocks = {}
    for k in sd:
        m = re.match(r"layers\.(\d+)\.blocks\.(\d+)\.", k)
        if m:
            blocks.setdefault(int(m.group(1)), set()).add(int(m.group(2)))
    if not blocks:
        raise ConvertError("no layers.{i}.blocks.{j}.* keys: not a Swin backbone")
    stages = max(blocks) + 1
    depths = [len(blocks.get(i, ())) for i in range(stages)]
    for i in range(stages):
        if sorted(blocks.get(i, ())) != list(range(depths[i])):
            raise ConvertError(f"layers.{i}: blocks {sorted(blocks.get(i, ()))} are not 0..n-1")

    take("patch_embed.proj.weight", "patch_embed.proj.weight")
    take("patch_embed.proj.bias", "patch_embed.proj.bias")
    norm("patch_embed.norm", "patch_embed.norm")
    heads, window = [], None
    for i in range(stages):
        for j in range(depths[i]):
            s, d = f"layers.{i}.blocks.{j}.", f"stages.{i}.blocks.{j}."
            norm(s + "norm1", d + "norm1")
            for lin in ("attn.qkv", "attn.proj", "mlp.fc1", "mlp.fc2"):
                take(s + lin + ".weight", d + lin + ".weight", "linear")
                if s + lin + ".bias" in sd:
                    take(s + lin + ".bias", d + lin + ".bias")
                elif lin != "attn.qkv":
                    errors.append(f"missing: {s + lin}.bias")
            take(s + "attn.relative_position_bias_table", d + "attn.relative_position_bias_table")
            norm(s + "norm2", d + "norm2")
            for buf in ("attn.relative_position_index", "attn_mask"):
                if s + buf in sd:
                    used.add(s + buf)
                    skipped.append(s + buf)
            t = sd.get(s + "attn.relative_position_bias_table")
            if t is not None:
                if j == 0:
                    heads.append(int(t.shape[1]))
                m = (int(round(math.sqrt(t.shape[0]))) + 1) // 2
                window = window or m
        if i + 1 < stages:
            norm(f"layers.{i}.downsample.norm", f"merges.{i}.norm")
            take(f"layers.{i}.downsample.reduction.weight", f"merges.{i}.reduction.weight", "linear")
    have_out_norms = any(re.fullmatch(r"norm\d+\.(weight|bias)", k) for k in sd)
    embed = int(sd["patch_embed.proj.weight"].shape[0]) if "patch_embed.proj.weight" in sd else 0
    if have_out_norms or not fill_out_norms:
        for i in range(stages):
            norm(f"norm{i}", f"out_norms.{i}")
    else:
        # Classification checkpoint: no per-stage output norms. The final `norm` is the LayerNorm
        # of the last stage's output; the others start as identity LayerNorms (bhu's init).
        for i in range(stages - 1):
            c = embed << i
            out[f"backbone.out_norms.{i}.gamma"] = np.ones(c, np.float32)
            out[f"backbone.out_norms.{i}.beta"] = np.zeros(c, np.float32)
        norm("norm", f"out_norms.{stages - 1}")
    for k in sd:
        if k in used:
            continue
        if k.startswith("head.") or (k.startswith("norm.") and have_out_norms) or (
                k.startswith("norm.") and not fill_out_norms):
            skipped.append(k)
        else:
            errors.append(f"unknown: {k}")
    if errors:
        hint = ""
        if not have_out_norms and not fill_out_norms and "norm.weight" in sd:
            hint = ("\n(a classification checkpoint: no per-stage norm{i}; --fill-out-norms uses "
                    "its final norm for the last stage and identity LayerNorms for the others)")
        raise ConvertError("Swin backbone:\n  " + "\n  ".join(errors) + hint)
    qkv_bias = "layers.0.blocks.0.attn.qkv.bias" in sd
    hidden = int(sd["layers.0.blocks.0.mlp.fc1.weight"].shape[0])
    info = {"embed_dim": embed, "depths": depths, "num_heads": heads, "window_size": window,
            "mlp_ratio": hidden / embed, "qkv_bias": qkv_bias,
            "patch_size": int(sd["patch_embed.proj.weight"].shape[-1]),
            "in_channels": int(sd["patch_embed.proj.weight"].shape[1])}
    return out, skipped, info


# --------------------------------------------------------------------------------------------
# MaskDINO pixel decoder
# --------------------------------------------------------------------------------------------


def select_levels(a, heads, levels, order, per_level_tail):
    """Reorders / selects the level axis of a tensor laid out [heads, levels, *tail, rest...]
    along dim 0 (PyTorch Linear weight [out, in] or bias [out])."""
    rest = a.shape[1:]
    a = a.reshape((heads, levels) + per_level_tail + rest)
    a = a[:, order]
    return a.reshape((-1,) + rest)


def convert_pixel_decoder(sd, heads=None, drop_res2=False, allow_inexact=False):
    """sd: MaskDINOEncoder keys without prefix → ({bhu name: array}, skipped keys, info)."""
    out, skipped, errors = OrderedDict(), [], []
    used = set()

    def get(k):
        if k not in sd:
            errors.append(f"missing: {k}")
            return None
        used.add(k)
        return np32(sd[k])

    def put(dst, a, kind="copy"):
        if a is None:
            return
        out["pixel_decoder." + dst] = a.T if kind == "linear" else a

    # Input projections: 1×1 (backbone levels) or 3×3 stride 2 (extra levels).
    n_proj = 0
    while f"input_proj.{n_proj}.0.weight" in sd:
        n_proj += 1
    if n_proj == 0:
        raise ConvertError("no input_proj.{i}.0.weight: not a MaskDINO pixel decoder")
    kernels = [int(sd[f"input_proj.{i}.0.weight"].shape[-1]) for i in range(n_proj)]
    bb = [i for i in range(n_proj) if kernels[i] == 1]
    extra = [i for i in range(n_proj) if kernels[i] == 3]
    if len(bb) + len(extra) != n_proj or bb != list(range(len(bb))):
        raise ConvertError(f"input_proj kernels {kernels}: expected 1×1 ones, then 3×3 ones")
    in_ch = [int(sd[f"input_proj.{i}.0.weight"].shape[1]) for i in bb]
    high2low = len(bb) > 1 and in_ch[0] > in_ch[-1]
    # MaskDINO's encoder level order, as input_proj indices.
    if high2low:
        md_levels = extra[::-1] + bb  # bb: coarse → fine
        bb_fine = bb[::-1]
    else:
        md_levels = bb + extra[::-1]  # bb: fine → coarse
        bb_fine = bb
    if "adapter_2.weight" in sd or "layer_2.weight" in sd:
        raise ConvertError("adapter_2 / layer_2: more than one FPN level in the mask branch (the "
                           "encoder's finest level is not res3) is not supported by bhu")
    res2_ch = int(sd["adapter_1.weight"].shape[1]) if "adapter_1.weight" in sd else None
    dropped = []
    if res2_ch is not None and len(bb_fine) > 1 and in_ch[bb.index(bb_fine[0])] == res2_ch:
        if not drop_res2:
            raise ConvertError(
                f"input_proj.{bb_fine[0]} projects res2 ({res2_ch} channels, the input of "
                "adapter_1) into the encoder (MaskDINO '4s'); bhu's encoder starts at res3: "
                "pass --drop-res2-level to drop that level (an initialisation, not exact)")
        dropped = [bb_fine[0]]
        bb_fine = bb_fine[1:]
    if len(extra) > 1 and not allow_inexact:
        raise ConvertError(
            f"{len(extra)} extra encoder levels: MaskDINO reverses the extra levels but not their "
            "positional encodings (forward_features: `srcsl = srcsl[::-1]`, posl kept), so its "
            "encoder pairs them with the wrong positions; bhu cannot reproduce that. Pass "
            "--allow-inexact to convert anyway (an initialisation, not an exact copy)")
    bhu_levels = bb_fine + extra  # input_proj indices in bhu's order
    order = [md_levels.index(p) for p in bhu_levels]
    n_levels = len(md_levels)

    for li, p in enumerate(bhu_levels):
        put(f"input_proj.{li}.conv.weight", get(f"input_proj.{p}.0.weight"))
        put(f"input_proj.{li}.conv.bias", get(f"input_proj.{p}.0.bias"))
        put(f"input_proj.{li}.norm.gamma", get(f"input_proj.{p}.1.weight"))
        put(f"input_proj.{li}.norm.beta", get(f"input_proj.{p}.1.bias"))
    for p in dropped:
        for k in (f"input_proj.{p}.0.weight", f"input_proj.{p}.0.bias",
                  f"input_proj.{p}.1.weight", f"input_proj.{p}.1.bias"):
            used.add(k)
            skipped.append(k + " (--drop-res2-level)")
    emb = get("transformer.level_embed")
    if emb is not None:
        if emb.shape[0] != n_levels:
            raise ConvertError(f"transformer.level_embed has {emb.shape[0]} levels, input_proj "
                               f"{n_levels}")
        put("level_embed", emb[order])
    reorder = order != list(range(n_levels))
    if reorder and heads is None:
        raise ConvertError(f"the encoder levels need reordering ({md_levels} → {bhu_levels}): "
                           "pass --decoder-heads (MaskDINO's NHEADS, usually 8)")
    n_layers = 0
    while f"transformer.encoder.layers.{n_layers}.norm1.weight" in sd:
        n_layers += 1
    points = None
    for k in range(n_layers):
        s, d = f"transformer.encoder.layers.{k}.", f"encoder.layers.{k}."
        for name, tail in (("sampling_offsets", (None, 2)), ("attention_weights", (None,))):
            w, b = get(s + f"self_attn.{name}.weight"), get(s + f"self_attn.{name}.bias")
            if w is None or b is None:
                continue
            if reorder:
                per = w.shape[0] // (heads * n_levels * (2 if len(tail) == 2 else 1))
                if per * heads * n_levels * (2 if len(tail) == 2 else 1) != w.shape[0]:
                    raise ConvertError(f"{s}self_attn.{name}.weight: {w.shape[0]} outputs do not "
                                       f"split into {heads} heads × {n_levels} levels")
                t = (per,) + tail[1:]
                points = per
                w = select_levels(w, heads, n_levels, order, t)
                b = select_levels(b, heads, n_levels, order, t)
            put(d + f"self_attn.{name}.weight", w, "linear")
            put(d + f"self_attn.{name}.bias", b)
        for lin in ("self_attn.value_proj", "self_attn.output_proj", "linear1", "linear2"):
            put(d + lin + ".weight", get(s + lin + ".weight"), "linear")
            put(d + lin + ".bias", get(s + lin + ".bias"))
        for nm in ("norm1", "norm2"):
            put(d + nm + ".gamma", get(s + nm + ".weight"))
            put(d + nm + ".beta", get(s + nm + ".bias"))
    for src, dst in (("adapter_1", "lateral"), ("layer_1", "output_conv")):
        put(f"{dst}.conv.weight", get(f"{src}.weight"))
        if f"{src}.bias" in sd:
            errors.append(f"{src}.bias: bhu's {dst} convolution has no bias (MaskDINO with "
                          "SEM_SEG_HEAD.NORM '' is not supported)")
            used.add(f"{src}.bias")
        put(f"{dst}.norm.gamma", get(f"{src}.norm.weight"))
        put(f"{dst}.norm.beta", get(f"{src}.norm.bias"))
    put("mask_features.weight", get("mask_features.weight"))
    put("mask_features.bias", get("mask_features.bias"))
    for k in sd:
        if k not in used:
            errors.append(f"unknown: {k}")
    if errors:
        raise ConvertError("MaskDINO pixel decoder:\n  " + "\n  ".join(errors))
    d_model = int(sd["mask_features.weight"].shape[1])
    info = {"in_channels": [res2_ch] + [in_ch[bb.index(p)] for p in bb_fine],
            "d_model": d_model, "encoder_layers": n_layers,
            "dim_feedforward": int(sd["transformer.encoder.layers.0.linear1.weight"].shape[0])
            if n_layers else None,
            "mask_dim": int(sd["mask_features.weight"].shape[0]),
            "total_levels": len(bhu_levels),
            "feature_order": "high2low" if high2low else "low2high",
            "heads_x_points": int(sd["transformer.encoder.layers.0.self_attn.attention_weights"
                                     ".weight"].shape[0]) // n_levels if n_layers else None}
    info["level_order"] = order  # bhu level l is MaskDINO encoder level order[l]
    if points is not None:
        info["heads"], info["points"] = heads, points
    if dropped:
        info["dropped_levels"] = [f"input_proj.{p} (res2)" for p in dropped]
    return out, skipped, info


def convert(sd, part, prefix="", heads=None, drop_res2=False, fill_out_norms=False,
            allow_inexact=False):
    parts = split_parts(sd, prefix)
    out, skipped, info = OrderedDict(), [], {}
    want = ["backbone", "pixel_decoder"] if part == "both" else [part]
    for p in ("backbone", "pixel_decoder"):
        if p not in want:
            skipped += [(f"{p} part: {k}", f"not asked for (--part {part})") for k in parts[p]]
            continue
        if not parts[p]:
            raise ConvertError(f"the checkpoint has no {p} keys")
        if p == "backbone":
            o, s, i = convert_backbone(parts[p], fill_out_norms)
        else:
            o, s, i = convert_pixel_decoder(parts[p], heads, drop_res2, allow_inexact)
        out.update(o)
        skipped += [(k, "buffer / unused") for k in s]
        info[p] = i
    skipped += [(k, "not part of bhu (MaskDINO transformer decoder / criterion / buffers)")
                for k in parts["other"]]
    return out, skipped, info


def summarise_skipped(skipped):
    """One line per (key pattern with indices as *, reason)."""
    groups = OrderedDict()
    for k, why in skipped:
        if why.startswith("not asked"):  # the other part: one line
            g = k.split(":")[0]
        elif why.startswith("not"):  # MaskDINO's other modules: one line per top-level module
            parts = k.split(".")
            g = ".".join(parts[:2 if parts[0] == "sem_seg_head" else 1]) + ".*"
        else:
            g = re.sub(r"\.\d+(?=\.|$)", ".*", k)
        groups.setdefault((g, why), []).append(k)
    return [f"  {g}  ×{len(ks)}  ({why})" for (g, why), ks in groups.items()]


# --------------------------------------------------------------------------------------------
# Test fixture: ports of the official modules (same module names and forward passes).
# --------------------------------------------------------------------------------------------

# ---- Swin (MaskDINO maskdino/modeling/backbone/swin.py, itself from Microsoft's
# Swin-Transformer-Semantic-Segmentation; MIT licence) without dropout / drop-path.


class OMlp(nn.Module):
    def __init__(self, c, hidden):
        super().__init__()
        self.fc1 = nn.Linear(c, hidden)
        self.act = nn.GELU()
        self.fc2 = nn.Linear(hidden, c)

    def forward(self, x):
        return self.fc2(self.act(self.fc1(x)))


def o_window_partition(x, ws):
    B, H, W, C = x.shape
    x = x.view(B, H // ws, ws, W // ws, ws, C)
    return x.permute(0, 1, 3, 2, 4, 5).contiguous().view(-1, ws, ws, C)


def o_window_reverse(windows, ws, H, W):
    B = int(windows.shape[0] / (H * W / ws / ws))
    x = windows.view(B, H // ws, W // ws, ws, ws, -1)
    return x.permute(0, 1, 3, 2, 4, 5).contiguous().view(B, H, W, -1)


class OWindowAttention(nn.Module):
    def __init__(self, dim, ws, num_heads, qkv_bias=True):
        super().__init__()
        self.window_size = (ws, ws)
        self.num_heads = num_heads
        self.scale = (dim // num_heads) ** -0.5
        self.relative_position_bias_table = nn.Parameter(
            torch.zeros((2 * ws - 1) * (2 * ws - 1), num_heads))
        coords = torch.stack(torch.meshgrid([torch.arange(ws), torch.arange(ws)], indexing="ij"))
        cf = torch.flatten(coords, 1)
        rel = (cf[:, :, None] - cf[:, None, :]).permute(1, 2, 0).contiguous()
        rel[:, :, 0] += ws - 1
        rel[:, :, 1] += ws - 1
        rel[:, :, 0] *= 2 * ws - 1
        self.register_buffer("relative_position_index", rel.sum(-1))
        self.qkv = nn.Linear(dim, dim * 3, bias=qkv_bias)
        self.proj = nn.Linear(dim, dim)
        nn.init.trunc_normal_(self.relative_position_bias_table, std=0.02)

    def forward(self, x, mask=None):
        B_, N, C = x.shape
        qkv = self.qkv(x).reshape(B_, N, 3, self.num_heads, C // self.num_heads).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]
        attn = (q * self.scale) @ k.transpose(-2, -1)
        n = self.window_size[0] * self.window_size[1]
        bias = self.relative_position_bias_table[self.relative_position_index.view(-1)].view(n, n, -1)
        attn = attn + bias.permute(2, 0, 1).contiguous().unsqueeze(0)
        if mask is not None:
            nW = mask.shape[0]
            attn = attn.view(B_ // nW, nW, self.num_heads, N, N) + mask.unsqueeze(1).unsqueeze(0)
            attn = attn.view(-1, self.num_heads, N, N)
        attn = attn.softmax(-1)
        return self.proj((attn @ v).transpose(1, 2).reshape(B_, N, C))


class OSwinBlock(nn.Module):
    def __init__(self, dim, num_heads, ws, shift, mlp_ratio):
        super().__init__()
        self.window_size, self.shift_size = ws, shift
        self.norm1 = nn.LayerNorm(dim)
        self.attn = OWindowAttention(dim, ws, num_heads)
        self.norm2 = nn.LayerNorm(dim)
        self.mlp = OMlp(dim, int(dim * mlp_ratio))
        self.H = self.W = None

    def forward(self, x, mask_matrix):
        B, L, C = x.shape
        H, W, ws = self.H, self.W, self.window_size
        shortcut = x
        x = self.norm1(x).view(B, H, W, C)
        pad_r = (ws - W % ws) % ws
        pad_b = (ws - H % ws) % ws
        x = F.pad(x, (0, 0, 0, pad_r, 0, pad_b))
        _, Hp, Wp, _ = x.shape
        if self.shift_size > 0:
            x = torch.roll(x, shifts=(-self.shift_size, -self.shift_size), dims=(1, 2))
            attn_mask = mask_matrix
        else:
            attn_mask = None
        xw = o_window_partition(x, ws).view(-1, ws * ws, C)
        aw = self.attn(xw, mask=attn_mask).view(-1, ws, ws, C)
        x = o_window_reverse(aw, ws, Hp, Wp)
        if self.shift_size > 0:
            x = torch.roll(x, shifts=(self.shift_size, self.shift_size), dims=(1, 2))
        if pad_r > 0 or pad_b > 0:
            x = x[:, :H, :W, :].contiguous()
        x = shortcut + x.view(B, H * W, C)
        return x + self.mlp(self.norm2(x))


class OPatchMerging(nn.Module):
    def __init__(self, dim):
        super().__init__()
        self.reduction = nn.Linear(4 * dim, 2 * dim, bias=False)
        self.norm = nn.LayerNorm(4 * dim)

    def forward(self, x, H, W):
        B, L, C = x.shape
        x = x.view(B, H, W, C)
        if H % 2 == 1 or W % 2 == 1:
            x = F.pad(x, (0, 0, 0, W % 2, 0, H % 2))
        x = torch.cat([x[:, 0::2, 0::2], x[:, 1::2, 0::2], x[:, 0::2, 1::2], x[:, 1::2, 1::2]], -1)
        return self.reduction(self.norm(x.view(B, -1, 4 * C)))


class OBasicLayer(nn.Module):
    def __init__(self, dim, depth, num_heads, ws, mlp_ratio, downsample):
        super().__init__()
        self.window_size, self.shift_size = ws, ws // 2
        self.blocks = nn.ModuleList([OSwinBlock(dim, num_heads, ws, 0 if i % 2 == 0 else ws // 2,
                                                mlp_ratio) for i in range(depth)])
        self.downsample = OPatchMerging(dim) if downsample else None

    def forward(self, x, H, W):
        ws, s = self.window_size, self.shift_size
        Hp, Wp = int(np.ceil(H / ws)) * ws, int(np.ceil(W / ws)) * ws
        img_mask = torch.zeros((1, Hp, Wp, 1))
        cnt = 0
        for h in (slice(0, -ws), slice(-ws, -s), slice(-s, None)):
            for w in (slice(0, -ws), slice(-ws, -s), slice(-s, None)):
                img_mask[:, h, w, :] = cnt
                cnt += 1
        mw = o_window_partition(img_mask, ws).view(-1, ws * ws)
        attn_mask = mw.unsqueeze(1) - mw.unsqueeze(2)
        attn_mask = attn_mask.masked_fill(attn_mask != 0, -100.0).masked_fill(attn_mask == 0, 0.0)
        for blk in self.blocks:
            blk.H, blk.W = H, W
            x = blk(x, attn_mask)
        if self.downsample is not None:
            return x, H, W, self.downsample(x, H, W), (H + 1) // 2, (W + 1) // 2
        return x, H, W, x, H, W


class OPatchEmbed(nn.Module):
    def __init__(self, patch_size, in_chans, embed_dim):
        super().__init__()
        self.patch_size = (patch_size, patch_size)
        self.embed_dim = embed_dim
        self.proj = nn.Conv2d(in_chans, embed_dim, kernel_size=patch_size, stride=patch_size)
        self.norm = nn.LayerNorm(embed_dim)

    def forward(self, x):
        _, _, H, W = x.size()
        if W % self.patch_size[1] != 0:
            x = F.pad(x, (0, self.patch_size[1] - W % self.patch_size[1]))
        if H % self.patch_size[0] != 0:
            x = F.pad(x, (0, 0, 0, self.patch_size[0] - H % self.patch_size[0]))
        x = self.proj(x)
        Wh, Ww = x.size(2), x.size(3)
        x = self.norm(x.flatten(2).transpose(1, 2))
        return x.transpose(1, 2).view(-1, self.embed_dim, Wh, Ww)


class OSwin(nn.Module):
    """D2SwinTransformer's module tree: patch_embed, layers.{i}, norm{i}."""

    def __init__(self, embed_dim, depths, num_heads, window_size, mlp_ratio=4.0, patch_size=4):
        super().__init__()
        self.num_layers = len(depths)
        self.patch_embed = OPatchEmbed(patch_size, 3, embed_dim)
        self.layers = nn.ModuleList([
            OBasicLayer(embed_dim * 2 ** i, depths[i], num_heads[i], window_size, mlp_ratio,
                        i < self.num_layers - 1) for i in range(self.num_layers)])
        self.num_features = [embed_dim * 2 ** i for i in range(self.num_layers)]
        for i in range(self.num_layers):
            self.add_module(f"norm{i}", nn.LayerNorm(self.num_features[i]))

    def forward(self, x):
        x = self.patch_embed(x)
        Wh, Ww = x.size(2), x.size(3)
        x = x.flatten(2).transpose(1, 2)
        outs = {}
        for i in range(self.num_layers):
            x_out, H, W, x, Wh, Ww = self.layers[i](x, Wh, Ww)
            x_out = getattr(self, f"norm{i}")(x_out)
            outs[f"res{i + 2}"] = x_out.view(-1, H, W, self.num_features[i]).permute(0, 3, 1, 2).contiguous()
        return outs


# ---- MaskDINO pixel decoder (maskdino/modeling/pixel_decoder/maskdino_encoder.py,
# position_encoding.py, ops/modules/ms_deform_attn.py; Apache-2.0) without dropout and padding
# masks. The official code hard-codes GroupNorm(32, ·); `groups` makes the tiny fixture possible.


def o_ms_deform_attn_core(value, shapes, sampling_locations, attention_weights):
    N_, S_, M_, D_ = value.shape
    _, Lq_, M_, L_, P_, _ = sampling_locations.shape
    value_list = value.split([H_ * W_ for H_, W_ in shapes], dim=1)
    grids = 2 * sampling_locations - 1
    vals = []
    for lid_, (H_, W_) in enumerate(shapes):
        v = value_list[lid_].flatten(2).transpose(1, 2).reshape(N_ * M_, D_, H_, W_)
        g = grids[:, :, :, lid_].transpose(1, 2).flatten(0, 1)
        vals.append(F.grid_sample(v, g, mode="bilinear", padding_mode="zeros", align_corners=False))
    aw = attention_weights.transpose(1, 2).reshape(N_ * M_, 1, Lq_, L_ * P_)
    out = (torch.stack(vals, dim=-2).flatten(-2) * aw).sum(-1).view(N_, M_ * D_, Lq_)
    return out.transpose(1, 2).contiguous()


class OMSDeformAttn(nn.Module):
    def __init__(self, d_model, n_levels, n_heads, n_points):
        super().__init__()
        self.d_model, self.n_levels, self.n_heads, self.n_points = d_model, n_levels, n_heads, n_points
        self.sampling_offsets = nn.Linear(d_model, n_heads * n_levels * n_points * 2)
        self.attention_weights = nn.Linear(d_model, n_heads * n_levels * n_points)
        self.value_proj = nn.Linear(d_model, d_model)
        self.output_proj = nn.Linear(d_model, d_model)

    def forward(self, query, reference_points, input_flatten, shapes):
        N, Len_q, _ = query.shape
        _, Len_in, _ = input_flatten.shape
        value = self.value_proj(input_flatten).view(N, Len_in, self.n_heads, self.d_model // self.n_heads)
        off = self.sampling_offsets(query).view(N, Len_q, self.n_heads, self.n_levels, self.n_points, 2)
        aw = self.attention_weights(query).view(N, Len_q, self.n_heads, self.n_levels * self.n_points)
        aw = F.softmax(aw, -1).view(N, Len_q, self.n_heads, self.n_levels, self.n_points)
        st = torch.as_tensor(shapes, dtype=torch.float32)
        normalizer = torch.stack([st[..., 1], st[..., 0]], -1)
        loc = reference_points[:, :, None, :, None, :] + off / normalizer[None, None, None, :, None, :]
        return self.output_proj(o_ms_deform_attn_core(value, shapes, loc, aw))


class OEncoderLayer(nn.Module):
    def __init__(self, d_model, d_ffn, n_levels, n_heads, n_points):
        super().__init__()
        self.self_attn = OMSDeformAttn(d_model, n_levels, n_heads, n_points)
        self.norm1 = nn.LayerNorm(d_model)
        self.linear1 = nn.Linear(d_model, d_ffn)
        self.linear2 = nn.Linear(d_ffn, d_model)
        self.norm2 = nn.LayerNorm(d_model)

    def forward(self, src, pos, ref, shapes):
        src = self.norm1(src + self.self_attn(src + pos, ref, src, shapes))
        return self.norm2(src + self.linear2(F.relu(self.linear1(src))))


class OEncoder(nn.Module):
    def __init__(self, layer_args, num_layers):
        super().__init__()
        self.layers = nn.ModuleList([OEncoderLayer(*layer_args) for _ in range(num_layers)])

    @staticmethod
    def get_reference_points(shapes):
        refs = []
        for H_, W_ in shapes:
            ry, rx = torch.meshgrid(torch.linspace(0.5, H_ - 0.5, H_, dtype=torch.float32),
                                    torch.linspace(0.5, W_ - 0.5, W_, dtype=torch.float32), indexing="ij")
            refs.append(torch.stack((rx.reshape(-1)[None] / W_, ry.reshape(-1)[None] / H_), -1))
        ref = torch.cat(refs, 1)
        return ref[:, :, None].expand(-1, -1, len(shapes), -1)  # valid ratios 1

    def forward(self, src, shapes, pos):
        ref = self.get_reference_points(shapes)
        for layer in self.layers:
            src = layer(src, pos, ref, shapes)
        return src


class OEncoderOnly(nn.Module):
    def __init__(self, d_model, nhead, num_encoder_layers, dim_feedforward, num_feature_levels, enc_n_points):
        super().__init__()
        self.encoder = OEncoder((d_model, dim_feedforward, num_feature_levels, nhead, enc_n_points),
                                num_encoder_layers)
        self.level_embed = nn.Parameter(torch.Tensor(num_feature_levels, d_model))

    def forward(self, srcs, pos_embeds):
        src_flatten, lvl_pos, shapes = [], [], []
        for lvl, (src, pe) in enumerate(zip(srcs, pos_embeds)):
            _, _, h, w = src.shape
            shapes.append((h, w))
            src_flatten.append(src.flatten(2).transpose(1, 2))
            lvl_pos.append(pe.flatten(2).transpose(1, 2) + self.level_embed[lvl].view(1, 1, -1))
        memory = self.encoder(torch.cat(src_flatten, 1), shapes, torch.cat(lvl_pos, 1))
        return memory, shapes


def o_position_embedding_sine(x, num_pos_feats, temperature=10000, scale=2 * math.pi):
    not_mask = torch.ones((x.size(0), x.size(2), x.size(3)), dtype=torch.bool)
    y_embed = not_mask.cumsum(1, dtype=torch.float32)
    x_embed = not_mask.cumsum(2, dtype=torch.float32)
    eps = 1e-6
    y_embed = y_embed / (y_embed[:, -1:, :] + eps) * scale
    x_embed = x_embed / (x_embed[:, :, -1:] + eps) * scale
    dim_t = torch.arange(num_pos_feats, dtype=torch.float32)
    dim_t = temperature ** (2 * (dim_t // 2) / num_pos_feats)
    pos_x = x_embed[:, :, :, None] / dim_t
    pos_y = y_embed[:, :, :, None] / dim_t
    pos_x = torch.stack((pos_x[:, :, :, 0::2].sin(), pos_x[:, :, :, 1::2].cos()), dim=4).flatten(3)
    pos_y = torch.stack((pos_y[:, :, :, 0::2].sin(), pos_y[:, :, :, 1::2].cos()), dim=4).flatten(3)
    return torch.cat((pos_y, pos_x), dim=3).permute(0, 3, 1, 2)


class OD2Conv2d(nn.Conv2d):
    """detectron2.layers.Conv2d: a Conv2d with `norm` and `activation` submodules/callables."""

    def __init__(self, *args, norm=None, activation=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.norm = norm
        self.activation = activation

    def forward(self, x):
        x = super().forward(x)
        if self.norm is not None:
            x = self.norm(x)
        if self.activation is not None:
            x = self.activation(x)
        return x


class OMaskDINOEncoder(nn.Module):
    """MaskDINOEncoder with transformer_in_features res3..res5 (or as given), common stride 4."""

    def __init__(self, feature_channels, transformer_levels, conv_dim, mask_dim, nheads, ffn,
                 enc_layers, total_levels, n_points, groups, feature_order="low2high"):
        super().__init__()
        strides = [4 * 2 ** i for i in range(len(feature_channels))]
        self.feature_channels = feature_channels
        self.in_features = [f"res{i + 2}" for i in range(len(feature_channels))]
        trans = [(f"res{i + 2}", feature_channels[i], strides[i]) for i in transformer_levels]
        self.feature_order = feature_order
        trans = sorted(trans, key=lambda t: -t[2]) if feature_order == "low2high" else sorted(trans, key=lambda t: t[2])
        self.transformer_in_features = [t[0] for t in trans]
        tin = [t[1] for t in trans]
        self.total_num_feature_levels = total_levels
        self.transformer_num_feature_levels = len(trans)
        self.low_resolution_index = tin.index(max(tin))
        self.high_resolution_index = 0 if feature_order == "low2high" else -1
        projs = [nn.Sequential(nn.Conv2d(c, conv_dim, 1), nn.GroupNorm(groups, conv_dim)) for c in tin[::-1]]
        c = max(tin)
        for _ in range(total_levels - len(trans)):
            projs.append(nn.Sequential(nn.Conv2d(c, conv_dim, 3, stride=2, padding=1), nn.GroupNorm(groups, conv_dim)))
            c = conv_dim
        self.input_proj = nn.ModuleList(projs)
        self.transformer = OEncoderOnly(conv_dim, nheads, enc_layers, ffn, total_levels, n_points)
        self.n_steps = conv_dim // 2
        self.mask_features = OD2Conv2d(conv_dim, mask_dim, kernel_size=1, stride=1, padding=0)
        stride = min(t[2] for t in trans)
        self.num_fpn_levels = max(int(np.log2(stride) - np.log2(4)), 1)
        lat, outc = [], []
        for idx, cin in enumerate(feature_channels[:self.num_fpn_levels]):
            lateral = OD2Conv2d(cin, conv_dim, kernel_size=1, bias=False, norm=nn.GroupNorm(groups, conv_dim))
            output = OD2Conv2d(conv_dim, conv_dim, kernel_size=3, stride=1, padding=1, bias=False,
                               norm=nn.GroupNorm(groups, conv_dim), activation=F.relu)
            self.add_module(f"adapter_{idx + 1}", lateral)
            self.add_module(f"layer_{idx + 1}", output)
            lat.append(lateral)
            outc.append(output)
        self.lateral_convs = lat[::-1]
        self.output_convs = outc[::-1]

    def pe_layer(self, x):
        return o_position_embedding_sine(x, self.n_steps)

    def forward_features(self, features):
        srcs, pos, srcsl, posl = [], [], [], []
        if self.total_num_feature_levels > self.transformer_num_feature_levels:
            smallest_feat = features[self.transformer_in_features[self.low_resolution_index]]
            n = self.transformer_num_feature_levels
            for lvl in range(n, self.total_num_feature_levels):
                src = self.input_proj[lvl](smallest_feat if lvl == n else srcsl[-1])
                srcsl.append(src)
                posl.append(self.pe_layer(src))
        srcsl = srcsl[::-1]
        for idx, f in enumerate(self.transformer_in_features[::-1]):
            x = features[f]
            srcs.append(self.input_proj[idx](x))
            pos.append(self.pe_layer(x))
        if self.feature_order == "low2high":
            srcs.extend(srcsl)
            pos.extend(posl)
        else:
            srcsl.extend(srcs)
            posl.extend(pos)
            srcs, pos = srcsl, posl
        y, shapes = self.transformer(srcs, pos)
        bs = y.shape[0]
        y = torch.split(y, [h * w for h, w in shapes], dim=1)
        out = [z.transpose(1, 2).view(bs, -1, h, w) for z, (h, w) in zip(y, shapes)]
        for idx, f in enumerate(self.in_features[:self.num_fpn_levels][::-1]):
            cur_fpn = self.lateral_convs[idx](features[f])
            yy = cur_fpn + F.interpolate(out[self.high_resolution_index], size=cur_fpn.shape[-2:],
                                         mode="bilinear", align_corners=False)
            out.append(self.output_convs[idx](yy))
        multi_scale_features = out[:self.total_num_feature_levels]
        return self.mask_features(out[-1]), out[0], multi_scale_features


FIXTURE = dict(
    swin=dict(embed_dim=8, depths=[2, 1, 1, 1], num_heads=[1, 2, 2, 4], window_size=7),
    decoder=dict(conv_dim=16, mask_dim=8, nheads=2, ffn=32, enc_layers=1, total_levels=4,
                 n_points=2, groups=4),
    image=(62, 90),
)


def fixture_image(h, w):
    """The test input [1, 3, h, w]: x[c, r, k] = 0.8·sin(0.37·r + 0.23·k + 1.3·c) +
    0.2·cos(0.11·r·k / (1 + c)), computed in float64 and rounded to float32 (the Rust test does
    the same)."""
    c = np.arange(3, dtype=np.float64)[:, None, None]
    r = np.arange(h, dtype=np.float64)[None, :, None]
    k = np.arange(w, dtype=np.float64)[None, None, :]
    x = 0.8 * np.sin(0.37 * r + 0.23 * k + 1.3 * c) + 0.2 * np.cos(0.11 * r * k / (1.0 + c))
    return torch.from_numpy(x.astype(np.float32))[None]


def summary(t):
    a = t.detach().to(torch.float64).reshape(-1).numpy()
    n = a.size
    idx = sorted({0, n // 7, n // 3, n // 2, (2 * n) // 3, n - 1})
    return {"shape": list(t.shape), "sum": float(a.sum()), "abs_sum": float(np.abs(a).sum()),
            "indices": idx, "values": [float(a[i]) for i in idx]}


def perturb(module, gen):
    """Moves every parameter off its structured initialisation (LayerNorm/GroupNorm 1/0,
    zero biases and offsets) so a misplaced tensor changes the outputs."""
    with torch.no_grad():
        for name, p in module.named_parameters():
            scale = 0.3 if ("norm" in name or name.endswith("bias") or "level_embed" in name) else 0.1
            p.add_(torch.randn(p.shape, generator=gen) * scale)


def make_fixture(out_dir):
    os.makedirs(out_dir, exist_ok=True)
    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(1234)
    sw = FIXTURE["swin"]
    backbone = OSwin(sw["embed_dim"], sw["depths"], sw["num_heads"], sw["window_size"])
    chans = backbone.num_features
    dec = FIXTURE["decoder"]
    decoder = OMaskDINOEncoder(chans, [1, 2, 3], **dec)
    nn.init.normal_(decoder.transformer.level_embed)
    perturb(backbone, gen)
    perturb(decoder, gen)
    backbone.eval()
    decoder.eval()
    model_sd = OrderedDict()
    for k, v in backbone.state_dict().items():
        model_sd["backbone." + k] = v
    for k, v in decoder.state_dict().items():
        model_sd["sem_seg_head.pixel_decoder." + k] = v
    # Parts of a MaskDINO model that bhu does not have: skipped by the converter.
    model_sd["sem_seg_head.predictor.query_embed.weight"] = torch.randn(4, dec["conv_dim"], generator=gen)
    model_sd["criterion.empty_weight"] = torch.ones(3)
    pth = os.path.join(out_dir, "tiny_official.pth")
    torch.save({"model": model_sd, "iteration": 0}, pth)

    h, w = FIXTURE["image"]
    x = fixture_image(h, w)
    with torch.no_grad():
        feats = backbone(x)
        mask, _, ms = decoder.forward_features(feats)
    golden = {
        "command": "python3 reference/convert_weights.py --make-test-fixture crates/bhu-perception/tests/data",
        "torch": torch.__version__,
        "image": [1, 3, h, w],
        "swin": sw,
        "decoder": dec,
        "stages": [summary(feats[f"res{i + 2}"]) for i in range(4)],
        "mask_features": summary(mask),
    }
    converted, skipped, info = convert(load_state_dict(pth), "both", heads=dec["nheads"])
    # In bhu's level order (fine to coarse; MaskDINO has the extra levels reversed).
    golden["multi_scale_features"] = [summary(ms[o]) for o in info["pixel_decoder"]["level_order"]]
    st = os.path.join(out_dir, "tiny_bhu.safetensors")
    write_safetensors(st, converted, {"source": "tiny_official.pth (convert_weights.py fixture)"})
    golden["converted_info"] = info
    golden["converted_tensors"] = len(converted)
    with open(os.path.join(out_dir, "golden.json"), "w") as f:
        json.dump(golden, f, indent=1)
        f.write("\n")
    os.remove(pth)  # only the converted file and the goldens are kept (the .pth is regenerable)
    print(f"wrote {st} ({len(converted)} tensors, {os.path.getsize(st)} bytes) and "
          f"{os.path.join(out_dir, 'golden.json')}; skipped: {len(skipped)}")
    for line in summarise_skipped(skipped):
        print(line)


def to_perception_torch(converted):
    """bhu names → reference/perception_torch.py names (its SwinBackbone and PixelDecoder
    follow bhu's Rust modules), as (backbone_sd, decoder_sd) of torch tensors."""
    bb, dec = OrderedDict(), OrderedDict()
    for name, a in converted.items():
        t = torch.from_numpy(np.array(a))
        if t.dim() == 2 and not name.endswith(("level_embed", "relative_position_bias_table")):
            t = t.T.contiguous()  # burn Linear [d_in, d_out] → PyTorch [d_out, d_in]
        n = re.sub(r"\.gamma$", ".weight", re.sub(r"\.beta$", ".bias", name))
        if n.startswith("backbone."):
            n = n[len("backbone."):].replace("patch_embed.proj.", "patch_proj.")
            n = n.replace("patch_embed.norm.", "patch_norm.")
            n = n.replace("mlp.fc1.", "mlp.0.").replace("mlp.fc2.", "mlp.2.")
            bb[n] = t
        else:
            n = n[len("pixel_decoder."):]
            n = re.sub(r"^input_proj\.(\d+)\.conv\.", r"input_proj.\1.0.", n)
            n = re.sub(r"^input_proj\.(\d+)\.norm\.", r"input_proj.\1.1.", n)
            n = n.replace("encoder.layers.", "layers.")
            for a_, b_ in (("lateral.conv.", "lateral_conv."), ("lateral.norm.", "lateral_norm."),
                           ("output_conv.conv.", "output_conv."),
                           ("output_conv.norm.", "output_norm.")):
                if n.startswith(a_):
                    n = b_ + n[len(a_):]
            dec[n] = t
    return bb, dec


def self_check():
    """Converts official-layout models in the cases the Rust goldens do not cover (high2low
    feature order, a classification Swin with --fill-out-norms, a '4s' encoder with
    --drop-res2-level) and runs them in reference/perception_torch.py's bhu-equivalent modules
    (loaded strictly): exact cases must match the official forward."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    import perception_torch as pt  # noqa: E402

    torch.manual_seed(0)
    gen = torch.Generator().manual_seed(7)
    sw, dec = FIXTURE["swin"], dict(FIXTURE["decoder"])
    h, w = FIXTURE["image"]
    x = fixture_image(h, w)
    ok = True

    def report(name, err, tol=1e-4):
        nonlocal ok
        good = err <= tol
        ok &= good
        print(f"  {'ok ' if good else 'BAD'} {name}: max |Δ| {err:.2e}")

    def bhu_models(converted, total_levels):
        bbm = pt.SwinBackbone(sw["embed_dim"], sw["depths"], sw["num_heads"], sw["window_size"])
        decm = pt.PixelDecoder([8, 16, 32, 64], dec["conv_dim"], dec["enc_layers"], dec["nheads"],
                               dec["n_points"], dec["ffn"], dec["mask_dim"], dec["groups"],
                               total_levels)
        bsd, dsd = to_perception_torch(converted)
        if bsd:
            bbm.load_state_dict(bsd, strict=True)
        if dsd:
            decm.load_state_dict(dsd, strict=True)
        return bbm.eval(), decm.eval()

    backbone = OSwin(sw["embed_dim"], sw["depths"], sw["num_heads"], sw["window_size"])
    perturb(backbone, gen)
    with torch.no_grad():
        feats = backbone(x)
    for order in ("low2high", "high2low"):
        decoder = OMaskDINOEncoder([8, 16, 32, 64], [1, 2, 3], feature_order=order, **dec)
        nn.init.normal_(decoder.transformer.level_embed)
        perturb(decoder, gen)
        sd = OrderedDict([("backbone." + k, v) for k, v in backbone.state_dict().items()]
                         + [("sem_seg_head.pixel_decoder." + k, v)
                            for k, v in decoder.state_dict().items()])
        converted, _, info = convert(sd, "both", heads=dec["nheads"])
        bbm, decm = bhu_models(converted, dec["total_levels"])
        with torch.no_grad():
            mask, _, ms = decoder.forward_features(feats)
            outs = bbm(x)
            mask2, ms2 = decm(outs)
        print(f"{order} (level order {info['pixel_decoder']['level_order']}):")
        for i in range(4):
            report(f"stage {i}", (outs[i] - feats[f"res{i + 2}"]).abs().max().item())
        report("mask_features", (mask2 - mask).abs().max().item())
        for l, o in enumerate(info["pixel_decoder"]["level_order"]):
            report(f"multi_scale_features[{l}]", (ms2[l] - ms[o]).abs().max().item())

    # Two extra levels: MaskDINO's own level/position pairing is not reproducible → refused.
    decoder = OMaskDINOEncoder([8, 16, 32, 64], [1, 2, 3], **dict(dec, total_levels=5))
    sd = OrderedDict(("sem_seg_head.pixel_decoder." + k, v) for k, v in decoder.state_dict().items())
    try:
        convert(sd, "pixel_decoder", heads=dec["nheads"])
        print("BAD an encoder with 2 extra levels was accepted without --allow-inexact")
        ok = False
    except ConvertError as e:
        print(f"2 extra levels without --allow-inexact refused: {str(e)[:80]}...")
    convert(sd, "pixel_decoder", heads=dec["nheads"], allow_inexact=True)

    # Classification Swin: no norm{i}, a final norm, a head and attn_mask buffers.
    cls = OrderedDict((k, v) for k, v in backbone.state_dict().items() if not re.match(r"norm\d", k))
    cls["norm.weight"] = backbone.norm3.weight.detach().clone()
    cls["norm.bias"] = backbone.norm3.bias.detach().clone()
    cls["head.weight"] = torch.randn(10, 64, generator=gen)
    cls["head.bias"] = torch.zeros(10)
    cls["layers.0.blocks.1.attn_mask"] = torch.zeros(12, 49, 49)
    try:
        convert(cls, "backbone")
        print("BAD classification checkpoint without --fill-out-norms was accepted")
        ok = False
    except ConvertError as e:
        print(f"classification checkpoint without --fill-out-norms refused: {str(e).splitlines()[1]}")
    converted, skipped, _ = convert(cls, "backbone", fill_out_norms=True)
    bbm, _ = bhu_models(converted, dec["total_levels"])
    with torch.no_grad():
        outs = bbm(x)
    print(f"classification checkpoint with --fill-out-norms (skipped {[k for k, _ in skipped]}):")
    report("stage 3 (final norm)", (outs[3] - feats["res5"]).abs().max().item())

    # '4s' encoder (res2 in the encoder, 5 levels): refused, or dropped to bhu's 4 levels.
    decoder = OMaskDINOEncoder([8, 16, 32, 64], [0, 1, 2, 3], feature_order="low2high",
                               **dict(dec, total_levels=5))
    sd = OrderedDict(("sem_seg_head.pixel_decoder." + k, v) for k, v in decoder.state_dict().items())
    try:
        convert(sd, "pixel_decoder", heads=dec["nheads"])
        print("BAD a '4s' encoder was accepted without --drop-res2-level")
        ok = False
    except ConvertError as e:
        print(f"'4s' encoder without --drop-res2-level refused: {str(e)[:90]}...")
    converted, _, info = convert(sd, "pixel_decoder", heads=dec["nheads"], drop_res2=True)
    _, decm = bhu_models(converted, 4)
    with torch.no_grad():
        mask2, _ = decm([feats[f"res{i + 2}"] for i in range(4)])
    print(f"'4s' encoder with --drop-res2-level loads into a {info['pixel_decoder']['total_levels']}"
          f"-level bhu decoder (strict), mask features {list(mask2.shape)}")
    emb = decoder.transformer.level_embed.detach().numpy()
    report("level_embed rows 1.. kept", float(np.abs(converted["pixel_decoder.level_embed"] - emb[1:]).max()), 0)
    print("self-check", "passed" if ok else "FAILED")
    return 0 if ok else 1


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint", nargs="?", help="PyTorch checkpoint (.pth / .pt)")
    ap.add_argument("--part", choices=["backbone", "pixel_decoder", "both"], default="both")
    ap.add_argument("--out", help="output .safetensors")
    ap.add_argument("--prefix", default="", help="strip this prefix from every key first (e.g. 'module.')")
    ap.add_argument("--decoder-heads", type=int, default=None,
                    help="encoder attention heads (MaskDINO NHEADS, 8); needed to reorder levels")
    ap.add_argument("--drop-res2-level", action="store_true",
                    help="drop res2 from a '4s' MaskDINO encoder (bhu's starts at res3)")
    ap.add_argument("--fill-out-norms", action="store_true",
                    help="classification Swin: final norm → last out norm, identity for the others")
    ap.add_argument("--allow-inexact", action="store_true",
                    help="convert an encoder with more than one extra level (inexact: see the module docs)")
    ap.add_argument("--trust-pickle", action="store_true",
                    help="torch.load(weights_only=False): runs pickled code, trusted files only")
    ap.add_argument("--self-check", action="store_true",
                    help="check the conversion cases the Rust goldens do not cover (torch only)")
    ap.add_argument("--make-test-fixture", metavar="DIR",
                    help="build the tiny official-layout checkpoint, convert it, write goldens")
    a = ap.parse_args()
    try:
        if a.make_test_fixture:
            make_fixture(a.make_test_fixture)
            return 0
        if a.self_check:
            return self_check()
        if not a.checkpoint or not a.out:
            ap.error("a checkpoint and --out are needed (or --make-test-fixture DIR)")
        sd = load_state_dict(a.checkpoint, a.trust_pickle)
        converted, skipped, info = convert(sd, a.part, a.prefix, a.decoder_heads,
                                           a.drop_res2_level, a.fill_out_norms, a.allow_inexact)
        write_safetensors(a.out, converted, {"source": os.path.basename(a.checkpoint),
                                             "converted_by": "reference/convert_weights.py"})
    except ConvertError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    n = sum(v.size for v in converted.values())
    print(f"converted {len(converted)} tensors ({n} values) → {a.out}")
    for part, i in info.items():
        print(f"  {part}: {json.dumps(i)}")
    print(f"skipped {len(skipped)} keys:")
    for line in summarise_skipped(skipped):
        print(line)
    print("bhu loads it with `bhu train --init-weights FILE` (the configuration must match the "
          "shapes above; GroupNorm groups and, without reordering, heads/points are not stored "
          "in the weights)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
