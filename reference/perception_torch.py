#!/usr/bin/env python3
"""PyTorch (CPU) reference of bhu's perception model, for a side-by-side training-step benchmark
and parameter-count comparison with the Rust/burn crate `bhu-perception`.

Same architecture as the Rust side (crates/bhu-perception; DESIGN §6 and the paper §IV.B–D):

  images [N, 3, 224, 480], n = (b·T + t)·U + u
  → Swin backbone (dense-prediction form: patch embed + LN, stages, patch merging, one LN per stage
    output; bottom/right zero padding to the patch and window grids, as the Rust code)
  → MaskDINO pixel decoder (MSDeformAttn encoder over res3, res4, res5 + one extra stride-64 level;
    the pure-PyTorch `ms_deform_attn_core_pytorch` formulation with F.grid_sample; mask branch
    from res2) → mask_features [N, mask_dim, 56, 120]
  → lift head (1×1 conv → D bin logits + C_bev features) → splat with precomputed (pixel, cell)
    pair indices: scatter-add of softmax bin probabilities into pairs, then index_add of
    features·weights into the BEV cells; all UAVs of one (b, t) add into the same BEV slot (fusion
    by summation)
  → PowerBEV MultiBranchSTconv (segmentation and flow branches + heads; no ego-motion channels)
  → PowerBEV losses (top-k weighted CE + discounted L1 flow + uncertainty weights).

Usage:
  python3 reference/perception_torch.py --bench --threads 2 --repeats 5   # or bench_train_step.sh
  python3 reference/perception_torch.py --params [--backbone large --decoder swin_l \
      --temporal powerbev --bev-channels 64]
  python3 reference/perception_torch.py --check   # splat, deformable-attention core, geometry, shapes

--bench prints per-stage forward times (backbone, pixel_decoder, lift_splat = lift head + splat,
temporal, loss), backward, optimizer (grad-norm clip 5 + AdamW lr 3e-4), the whole step and its
process CPU time (step_cpu), median and minimum over the repeats after one warm-up, then one JSON
line. Inputs: random images, random 0/1 segmentation targets, random flow with 255 (ignore) on
background pixels; torch.manual_seed(0). BatchNorm in training mode (batch statistics).

Only torch and numpy are needed. Everything runs on the CPU.
"""

import argparse
import json
import os
import math
import statistics
import sys
import time

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

# --------------------------------------------------------------------------------------------
# Swin backbone (follows crates/bhu-perception/src/swin/)
# --------------------------------------------------------------------------------------------

SWIN_PRESETS = {
    "nano": dict(embed_dim=32, depths=[2, 2, 2, 2], num_heads=[1, 2, 4, 8], window_size=7),
    "tiny": dict(embed_dim=96, depths=[2, 2, 6, 2], num_heads=[3, 6, 12, 24], window_size=7),
    "small": dict(embed_dim=96, depths=[2, 2, 18, 2], num_heads=[3, 6, 12, 24], window_size=7),
    "base": dict(embed_dim=128, depths=[2, 2, 18, 2], num_heads=[4, 8, 16, 32], window_size=12),
    "large": dict(embed_dim=192, depths=[2, 2, 18, 2], num_heads=[6, 12, 24, 48], window_size=12),
}


def _linear(d_in, d_out, bias=True, std=0.02):
    """Linear with N(0, std²) weights and zero bias (the Rust `linear` helper)."""
    lin = nn.Linear(d_in, d_out, bias=bias)
    nn.init.normal_(lin.weight, std=std)
    if bias:
        nn.init.zeros_(lin.bias)
    return lin


def relative_position_index(m):
    """Entry [i·m² + j]: (dy + m − 1)·(2m − 1) + (dx + m − 1), (dy, dx) = pos(i) − pos(j)."""
    ys, xs = np.divmod(np.arange(m * m), m)
    dy = ys[:, None] - ys[None, :] + m - 1
    dx = xs[:, None] - xs[None, :] + m - 1
    return (dy * (2 * m - 1) + dx).reshape(-1)


def shifted_window_mask(hp, wp, m, shift):
    """[nW, m², m²] additive mask (0 / −100) of shifted-window attention on an hp×wp map."""

    def ranges(length):
        r = np.zeros(length, dtype=np.int64)
        r[length - m:length - shift] = 1
        r[length - shift:] = 2
        return r

    labels = 3 * ranges(hp)[:, None] + ranges(wp)[None, :]
    win = labels.reshape(hp // m, m, wp // m, m).transpose(0, 2, 1, 3).reshape(-1, m * m)
    mask = np.where(win[:, :, None] == win[:, None, :], 0.0, -100.0).astype(np.float32)
    return torch.from_numpy(mask)


def window_partition(x, m):
    """[B, H, W, C] → [B·nW, m², C]."""
    b, h, w, c = x.shape
    return (x.view(b, h // m, m, w // m, m, c).permute(0, 1, 3, 2, 4, 5)
            .reshape(b * (h // m) * (w // m), m * m, c))


def window_reverse(windows, m, h, w):
    """[B·nW, m², C] → [B, H, W, C]."""
    c = windows.shape[-1]
    b = windows.shape[0] // ((h // m) * (w // m))
    return windows.view(b, h // m, w // m, m, m, c).permute(0, 1, 3, 2, 4, 5).reshape(b, h, w, c)


class WindowAttention(nn.Module):
    def __init__(self, dim, heads, m, qkv_bias, std):
        super().__init__()
        self.heads, self.m = heads, m
        self.qkv = _linear(dim, 3 * dim, qkv_bias, std)
        self.proj = _linear(dim, dim, True, std)
        self.relative_position_bias_table = nn.Parameter(torch.randn((2 * m - 1) ** 2, heads) * std)
        self.register_buffer("relative_index",
                             torch.as_tensor(relative_position_index(m), dtype=torch.long),
                             persistent=False)

    def forward(self, x, mask=None):
        bn, n, c = x.shape
        h = self.heads
        d = c // h
        qkv = self.qkv(x).view(bn, n, 3, h, d).permute(2, 0, 3, 1, 4)
        q, k, v = qkv[0], qkv[1], qkv[2]
        attn = (q * d ** -0.5) @ k.transpose(-2, -1)
        bias = self.relative_position_bias_table[self.relative_index].view(n, n, h).permute(2, 0, 1)
        attn = attn + bias.unsqueeze(0)
        if mask is not None:
            nw = mask.shape[0]
            attn = (attn.view(bn // nw, nw, h, n, n) + mask.unsqueeze(1).unsqueeze(0)).view(bn, h, n, n)
        attn = attn.softmax(-1)
        return self.proj((attn @ v).transpose(1, 2).reshape(bn, n, c))


class SwinBlock(nn.Module):
    def __init__(self, dim, heads, m, shift, mlp_hidden, qkv_bias, eps, std):
        super().__init__()
        self.m, self.shift = m, shift
        self.norm1 = nn.LayerNorm(dim, eps=eps)
        self.attn = WindowAttention(dim, heads, m, qkv_bias, std)
        self.norm2 = nn.LayerNorm(dim, eps=eps)
        self.mlp = nn.Sequential(_linear(dim, mlp_hidden, True, std), nn.GELU(),
                                 _linear(mlp_hidden, dim, True, std))

    def forward(self, x, mask):
        b, h, w, c = x.shape
        m, s = self.m, self.shift
        pb, pr = (m - h % m) % m, (m - w % m) % m
        y = self.norm1(x)
        if pb or pr:
            y = F.pad(y, (0, 0, 0, pr, 0, pb))
        if s:
            y = torch.roll(y, shifts=(-s, -s), dims=(1, 2))
        y = window_reverse(self.attn(window_partition(y, m), mask if s else None), m, h + pb, w + pr)
        if s:
            y = torch.roll(y, shifts=(s, s), dims=(1, 2))
        if pb or pr:
            y = y[:, :h, :w, :]
        x = x + y
        return x + self.mlp(self.norm2(x))


class SwinStage(nn.Module):
    def __init__(self, blocks, m):
        super().__init__()
        self.blocks = nn.ModuleList(blocks)
        self.m = m
        self._masks = {}

    def forward(self, x):
        _, h, w, _ = x.shape
        m = self.m
        hp, wp = -(-h // m) * m, -(-w // m) * m
        key = (hp, wp)
        if key not in self._masks:
            self._masks[key] = shifted_window_mask(hp, wp, m, m // 2)
        mask = self._masks[key]
        for blk in self.blocks:
            x = blk(x, mask)
        return x


class PatchMerging(nn.Module):
    def __init__(self, c, eps, std):
        super().__init__()
        self.norm = nn.LayerNorm(4 * c, eps=eps)
        self.reduction = _linear(4 * c, 2 * c, False, std)

    def forward(self, x):
        _, h, w, _ = x.shape
        if h % 2 or w % 2:
            x = F.pad(x, (0, 0, 0, w % 2, 0, h % 2))
        # (row, col) offsets (0,0), (1,0), (0,1), (1,1), as the reference and the Rust code.
        x = torch.cat([x[:, 0::2, 0::2], x[:, 1::2, 0::2], x[:, 0::2, 1::2], x[:, 1::2, 1::2]], -1)
        return self.reduction(self.norm(x))


class SwinBackbone(nn.Module):
    def __init__(self, embed_dim, depths, num_heads, window_size, in_channels=3, patch_size=4,
                 mlp_ratio=4.0, qkv_bias=True, eps=1e-5, std=0.02):
        super().__init__()
        self.patch_size = patch_size
        self.patch_proj = nn.Conv2d(in_channels, embed_dim, patch_size, stride=patch_size)
        self.patch_norm = nn.LayerNorm(embed_dim, eps=eps)
        self.stages, self.merges, self.out_norms = nn.ModuleList(), nn.ModuleList(), nn.ModuleList()
        self.channels = []
        for i, (depth, heads) in enumerate(zip(depths, num_heads)):
            c = embed_dim << i
            self.channels.append(c)
            hidden = int(c * mlp_ratio)
            blocks = [SwinBlock(c, heads, window_size, window_size // 2 if j % 2 else 0, hidden,
                                qkv_bias, eps, std) for j in range(depth)]
            self.stages.append(SwinStage(blocks, window_size))
            if i + 1 < len(depths):
                self.merges.append(PatchMerging(c, eps, std))
            self.out_norms.append(nn.LayerNorm(c, eps=eps))

    def forward(self, x):
        _, _, h, w = x.shape
        p = self.patch_size
        if h % p or w % p:
            x = F.pad(x, (0, (p - w % p) % p, 0, (p - h % p) % p))
        x = self.patch_norm(self.patch_proj(x).permute(0, 2, 3, 1))
        outs = []
        for i, stage in enumerate(self.stages):
            x = stage(x)
            outs.append(self.out_norms[i](x).permute(0, 3, 1, 2))
            if i < len(self.merges):
                x = self.merges[i](x)
        return outs

    def param_breakdown(self):
        rows = [("patch_embed", count(self.patch_proj) + count(self.patch_norm))]
        for i, st in enumerate(self.stages):
            rows.append((f"stage{i}", count(st)))
            rows.append((f"norm{i}", count(self.out_norms[i])))
            if i < len(self.merges):
                rows.append((f"merge{i}", count(self.merges[i])))
        return rows


# --------------------------------------------------------------------------------------------
# MaskDINO pixel decoder (maskdino/modeling/pixel_decoder/maskdino_encoder.py, 3 backbone levels
# res3..res5 in the transformer + extra stride-64 level, feature_order low2high)
# --------------------------------------------------------------------------------------------

DECODER_PRESETS = {
    # MaskDINO Swin-L values (CONVS_DIM 256, MASK_DIM 256, DIM_FEEDFORWARD 2048, 6 enc layers,
    # 8 heads, 4 points, GN 32).
    "swin_l": dict(d_model=256, layers=6, heads=8, points=4, ffn=2048, mask_dim=256, groups=32),
    "nano": dict(d_model=64, layers=2, heads=4, points=4, ffn=128, mask_dim=64, groups=8),
}


def ms_deform_attn_core_pytorch(value, spatial_shapes, sampling_locations, attention_weights):
    """MaskDINO's pure-PyTorch multi-scale deformable attention core.

    value [B, S, M, D], sampling_locations [B, Q, M, L, P, 2] (x, y in [0, 1]),
    attention_weights [B, Q, M, L, P] → [B, Q, M·D]."""
    b, _, heads, d = value.shape
    _, q, _, levels, points, _ = sampling_locations.shape
    value_list = value.split([h * w for h, w in spatial_shapes], dim=1)
    grids = 2 * sampling_locations - 1
    sampled = []
    for lid, (h, w) in enumerate(spatial_shapes):
        v = value_list[lid].flatten(2).transpose(1, 2).reshape(b * heads, d, h, w)
        g = grids[:, :, :, lid].transpose(1, 2).flatten(0, 1)
        sampled.append(F.grid_sample(v, g, mode="bilinear", padding_mode="zeros", align_corners=False))
    aw = attention_weights.transpose(1, 2).reshape(b * heads, 1, q, levels * points)
    out = (torch.stack(sampled, dim=-2).flatten(-2) * aw).sum(-1).view(b, heads * d, q)
    return out.transpose(1, 2).contiguous()


class MSDeformAttn(nn.Module):
    def __init__(self, d_model=256, n_levels=4, n_heads=8, n_points=4):
        super().__init__()
        self.d_model, self.n_levels, self.n_heads, self.n_points = d_model, n_levels, n_heads, n_points
        self.sampling_offsets = nn.Linear(d_model, n_heads * n_levels * n_points * 2)
        self.attention_weights = nn.Linear(d_model, n_heads * n_levels * n_points)
        self.value_proj = nn.Linear(d_model, d_model)
        self.output_proj = nn.Linear(d_model, d_model)
        self.reset_parameters()

    def reset_parameters(self):
        nn.init.zeros_(self.sampling_offsets.weight)
        thetas = torch.arange(self.n_heads, dtype=torch.float32) * (2.0 * math.pi / self.n_heads)
        grid = torch.stack([thetas.cos(), thetas.sin()], -1)
        grid = (grid / grid.abs().max(-1, keepdim=True)[0]).view(self.n_heads, 1, 1, 2)
        grid = grid.repeat(1, self.n_levels, self.n_points, 1)
        for i in range(self.n_points):
            grid[:, :, i, :] *= i + 1
        with torch.no_grad():
            self.sampling_offsets.bias.copy_(grid.view(-1))
        nn.init.zeros_(self.attention_weights.weight)
        nn.init.zeros_(self.attention_weights.bias)
        nn.init.xavier_uniform_(self.value_proj.weight)
        nn.init.zeros_(self.value_proj.bias)
        nn.init.xavier_uniform_(self.output_proj.weight)
        nn.init.zeros_(self.output_proj.bias)

    def forward(self, query, reference_points, input_flatten, spatial_shapes, offset_normalizer):
        b, q, _ = query.shape
        s = input_flatten.shape[1]
        m, lv, p = self.n_heads, self.n_levels, self.n_points
        value = self.value_proj(input_flatten).view(b, s, m, self.d_model // m)
        offsets = self.sampling_offsets(query).view(b, q, m, lv, p, 2)
        aw = F.softmax(self.attention_weights(query).view(b, q, m, lv * p), -1).view(b, q, m, lv, p)
        loc = reference_points[:, :, None, :, None, :] + offsets / offset_normalizer[None, None, None, :, None, :]
        return self.output_proj(ms_deform_attn_core_pytorch(value, spatial_shapes, loc, aw))


class DeformEncoderLayer(nn.Module):
    def __init__(self, d_model, ffn, levels, heads, points):
        super().__init__()
        self.self_attn = MSDeformAttn(d_model, levels, heads, points)
        self.norm1 = nn.LayerNorm(d_model)
        self.linear1 = nn.Linear(d_model, ffn)
        self.linear2 = nn.Linear(ffn, d_model)
        self.norm2 = nn.LayerNorm(d_model)

    def forward(self, src, pos, ref, shapes, normalizer):
        src = self.norm1(src + self.self_attn(src + pos, ref, src, shapes, normalizer))
        return self.norm2(src + self.linear2(F.relu(self.linear1(src))))


def sine_position_embedding(h, w, num_pos_feats, temperature=10000.0, scale=2 * math.pi):
    """PositionEmbeddingSine(normalize=True) without padding mask → [1, 2·num_pos_feats, h, w]."""
    eps = 1e-6
    y = torch.arange(1, h + 1, dtype=torch.float32)[:, None].expand(h, w)
    x = torch.arange(1, w + 1, dtype=torch.float32)[None, :].expand(h, w)
    y = y / (h + eps) * scale
    x = x / (w + eps) * scale
    dim_t = torch.arange(num_pos_feats, dtype=torch.float32)
    dim_t = temperature ** (2 * torch.div(dim_t, 2, rounding_mode="floor") / num_pos_feats)
    px, py = x[:, :, None] / dim_t, y[:, :, None] / dim_t
    px = torch.stack((px[:, :, 0::2].sin(), px[:, :, 1::2].cos()), dim=3).flatten(2)
    py = torch.stack((py[:, :, 0::2].sin(), py[:, :, 1::2].cos()), dim=3).flatten(2)
    return torch.cat((py, px), dim=2).permute(2, 0, 1).unsqueeze(0)


class PixelDecoder(nn.Module):
    """in_channels = backbone stage channels [res2, res3, res4, res5]."""

    def __init__(self, in_channels, d_model, layers, heads, points, ffn, mask_dim, groups,
                 total_levels=4):
        super().__init__()
        trans_in = list(in_channels[1:])  # res3, res4, res5
        self.total_levels = total_levels
        self.d_model = d_model
        self.input_proj = nn.ModuleList()
        for c in trans_in:
            self.input_proj.append(nn.Sequential(nn.Conv2d(c, d_model, 1), nn.GroupNorm(groups, d_model)))
        c = max(trans_in)
        for _ in range(total_levels - len(trans_in)):
            self.input_proj.append(nn.Sequential(nn.Conv2d(c, d_model, 3, stride=2, padding=1),
                                                 nn.GroupNorm(groups, d_model)))
            c = d_model
        for proj in self.input_proj:
            nn.init.xavier_uniform_(proj[0].weight, gain=1)
            nn.init.zeros_(proj[0].bias)
        self.level_embed = nn.Parameter(torch.randn(total_levels, d_model))
        self.layers = nn.ModuleList(
            [DeformEncoderLayer(d_model, ffn, total_levels, heads, points) for _ in range(layers)])
        for lyr in self.layers:  # MSDeformAttnTransformerEncoderOnly._reset_parameters
            for p_ in lyr.parameters():
                if p_.dim() > 1:
                    nn.init.xavier_uniform_(p_)
            lyr.self_attn.reset_parameters()
        # Mask branch (num_fpn_levels = log2(8) − log2(4) = 1: res2 only); detectron2 Conv2d with
        # norm "GN" has no bias.
        self.lateral_conv = nn.Conv2d(in_channels[0], d_model, 1, bias=False)
        self.lateral_norm = nn.GroupNorm(groups, d_model)
        self.output_conv = nn.Conv2d(d_model, d_model, 3, padding=1, bias=False)
        self.output_norm = nn.GroupNorm(groups, d_model)
        self.mask_features = nn.Conv2d(d_model, mask_dim, 1)
        for conv in (self.lateral_conv, self.output_conv, self.mask_features):  # c2_xavier_fill
            nn.init.kaiming_uniform_(conv.weight, a=1)
            if conv.bias is not None:
                nn.init.zeros_(conv.bias)
        self._const = {}

    def _constants(self, shapes):
        key = tuple(shapes)
        if key not in self._const:
            pos = torch.cat([sine_position_embedding(h, w, self.d_model // 2).flatten(2).transpose(1, 2)
                             for h, w in shapes], 1)
            refs = []
            for h, w in shapes:
                ry, rx = torch.meshgrid(torch.linspace(0.5, h - 0.5, h), torch.linspace(0.5, w - 0.5, w),
                                        indexing="ij")
                refs.append(torch.stack((rx.reshape(-1) / w, ry.reshape(-1) / h), -1))
            ref = torch.cat(refs, 0)[None, :, None, :].expand(1, -1, len(shapes), 2).contiguous()
            normalizer = torch.tensor([[w, h] for h, w in shapes], dtype=torch.float32)
            self._const[key] = (pos, ref, normalizer)
        return self._const[key]

    def forward(self, feats):
        res2, trans = feats[0], feats[1:]
        srcs = [proj(x) for proj, x in zip(self.input_proj, trans)]
        extra_in = trans[-1]
        for lvl in range(len(trans), self.total_levels):
            extra_in = self.input_proj[lvl](extra_in)
            srcs.append(extra_in)
        shapes = [tuple(s.shape[-2:]) for s in srcs]
        pos, ref, normalizer = self._constants(shapes)
        b = srcs[0].shape[0]
        lvl_pos = torch.cat([pos[:, sum(h * w for h, w in shapes[:i]):sum(h * w for h, w in shapes[:i + 1])]
                             + self.level_embed[i].view(1, 1, -1) for i in range(len(shapes))], 1)
        src = torch.cat([s.flatten(2).transpose(1, 2) for s in srcs], 1)
        ref = ref.expand(b, -1, -1, -1)
        for lyr in self.layers:
            src = lyr(src, lvl_pos, ref, shapes, normalizer)
        outs = [z.transpose(1, 2).reshape(b, self.d_model, h, w)
                for z, (h, w) in zip(src.split([h * w for h, w in shapes], 1), shapes)]
        y = self.lateral_norm(self.lateral_conv(res2))
        y = y + F.interpolate(outs[0], size=y.shape[-2:], mode="bilinear", align_corners=False)
        y = F.relu(self.output_norm(self.output_conv(y)))
        return self.mask_features(y), outs

    def param_breakdown(self):
        return [("input_proj", count(self.input_proj)),
                ("level_embed", self.level_embed.numel()),
                ("encoder", count(self.layers)),
                ("lateral", count(self.lateral_conv) + count(self.lateral_norm)),
                ("output", count(self.output_conv) + count(self.output_norm)),
                ("mask_features", count(self.mask_features))]


# --------------------------------------------------------------------------------------------
# Lift: geometry (numpy, ground-prior bins), splat index, lift head, splat
# --------------------------------------------------------------------------------------------

class BevGrid:
    def __init__(self, x_min=-50.0, y_min=-50.0, res=0.5, rows=200, cols=200):
        self.x_min, self.y_min, self.res, self.rows, self.cols = x_min, y_min, res, rows, cols


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def camera_to_body(pitch):
    """bhu_scene::uav::camera_to_body: columns = camera x, y, z axes in the body frame."""
    s, c = math.sin(pitch), math.cos(pitch)
    return np.array([[0.0, -s, c], [-1.0, 0.0, 0.0], [0.0, -c, -s]])


def synthetic_rig(uavs=4, altitude_m=50.0, radius_m=40.0, pitch_deg=50.0, hfov_deg=90.0,
                  orig_wh=(1600, 900), resize_scale=0.3, top_crop=46):
    """bhu's default rig without jitter or drift: UAV u at azimuth 45° + 360°/U·u, radius 40 m,
    altitude 50 m, yaw facing the centre, camera pitched 50° down 0.15 m below the body; the
    1600×900 pinhole (hfov 90°) goes through bhu's air_co_pred preprocessing (×0.3, top 46 rows
    cut → 480×224). Returns [(K 3×3, camera→BEV 4×4)] with the BEV frame = scene centre, z = 0
    on the ground."""
    w, h = orig_wh
    f = 0.5 * w / math.tan(0.5 * math.radians(hfov_deg))
    k = np.array([[f * resize_scale, 0.0, 0.5 * (w - 1) * resize_scale],
                  [0.0, f * resize_scale, 0.5 * (h - 1) * resize_scale - top_crop],
                  [0.0, 0.0, 1.0]])
    r_cb = camera_to_body(math.radians(pitch_deg))
    cams = []
    for u in range(uavs):
        az = math.radians(45.0 + 360.0 / uavs * u)
        yaw = az + math.pi
        r_wb = _rot_z(yaw)
        pos = np.array([radius_m * math.cos(az), radius_m * math.sin(az), altitude_m])
        e = np.eye(4)
        e[:3, :3] = r_wb @ r_cb
        e[:3, 3] = r_wb @ np.array([0.0, 0.0, -0.15]) + pos
        cams.append((k, e))
    return cams


def rig_for(camera, uavs):
    """`bhu`: the 1600×900 rig through bhu's air_co_pred preprocessing (fx = fy = 240,
    cx = 239.85, cy = 88.85); `centred`: a camera rendered at 480×224 directly (fx = fy = 240,
    cx = 239.5, cy = 111.5)."""
    if camera == "bhu":
        return synthetic_rig(uavs=uavs)
    return synthetic_rig(uavs=uavs, orig_wh=(480, 224), resize_scale=1.0, top_crop=0)


def lift_plan(k, cam_to_bev, feat_h, feat_w, stride, grid, h_min=0.0, h_max=5.0, bins=100,
              z_bounds=(-10.0, 10.0)):
    """Ground-prior bins: bin d at height h_d = h_min + (d + ½)Δh; the point is the pixel ray's
    intersection with z = h_d (s > 0). Returns (pixel, bin, cell) of the in-grid entries,
    pixel = r·feat_w + c, cell = row·cols + col."""
    r, c = np.meshgrid(np.arange(feat_h), np.arange(feat_w), indexing="ij")
    u = stride * c + (stride - 1) / 2.0
    v = stride * r + (stride - 1) / 2.0
    rays_cam = np.linalg.inv(k) @ np.stack([u.ravel(), v.ravel(), np.ones(u.size)])  # [3, P]
    rays = cam_to_bev[:3, :3] @ rays_cam
    origin = cam_to_bev[:3, 3]
    dh = (h_max - h_min) / bins
    heights = h_min + (np.arange(bins) + 0.5) * dh
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (heights[None, :] - origin[2]) / rays[2][:, None]  # [P, D]
    x = origin[0] + s * rays[0][:, None]
    y = origin[1] + s * rays[1][:, None]
    z = origin[2] + s * rays[2][:, None]
    row = np.floor((x - grid.x_min) / grid.res)
    col = np.floor((y - grid.y_min) / grid.res)
    ok = (np.isfinite(s) & (s > 0) & (row >= 0) & (row < grid.rows) & (col >= 0) & (col < grid.cols)
          & (z >= z_bounds[0]) & (z <= z_bounds[1]))
    pix, d = np.nonzero(ok)
    cell = row[pix, d].astype(np.int64) * grid.cols + col[pix, d].astype(np.int64)
    return pix.astype(np.int64), d.astype(np.int64), cell


class SplatIndex:
    """Entries (image pixel, bin) grouped by unique (global pixel, global cell) pair.

    entry_src: index into bin probabilities flattened as [N, D, h·w]; entry_pair: pair of each
    entry; pair_pixel: global pixel n·h·w + p (features flattened [N·h·w, C]); pair_cell:
    slot·rows·cols + cell."""

    def __init__(self, images, n_images, feat_hw, bins, bev_slots, grid):
        h, w = feat_hw
        hw = h * w
        cells = grid.rows * grid.cols
        srcs, pixels, gcells = [], [], []
        for n, slot, (pix, d, cell) in images:
            srcs.append((n * bins + d) * hw + pix)
            pixels.append(n * hw + pix)
            gcells.append(slot * cells + cell)
        src = np.concatenate(srcs)
        pixel = np.concatenate(pixels)
        gcell = np.concatenate(gcells)
        key = pixel * (bev_slots * cells) + gcell
        uniq, inverse = np.unique(key, return_inverse=True)
        self.entry_src = torch.from_numpy(src)
        self.entry_pair = torch.from_numpy(inverse.astype(np.int64))
        self.pair_pixel = torch.from_numpy(uniq // (bev_slots * cells))
        self.pair_cell = torch.from_numpy(uniq % (bev_slots * cells))
        self.n_images, self.bins, self.feat_hw = n_images, bins, feat_hw
        self.bev_slots, self.rows, self.cols = bev_slots, grid.rows, grid.cols

    @property
    def entries(self):
        return self.entry_src.numel()

    @property
    def pairs(self):
        return self.pair_pixel.numel()


def splat(features, bin_logits, index):
    """features [N, C, h, w], bin_logits [N, D, h, w] → BEV [slots, C, rows, cols]."""
    n, c, h, w = features.shape
    prob = F.softmax(bin_logits, dim=1).reshape(-1)
    pair_w = torch.zeros(index.pairs, dtype=features.dtype).index_add(
        0, index.entry_pair, prob[index.entry_src])
    feat = features.permute(0, 2, 3, 1).reshape(n * h * w, c)
    contrib = feat[index.pair_pixel] * pair_w[:, None]
    bev = torch.zeros(index.bev_slots * index.rows * index.cols, c, dtype=features.dtype).index_add(
        0, index.pair_cell, contrib)
    return bev.view(index.bev_slots, index.rows, index.cols, c).permute(0, 3, 1, 2)


class LiftHead(nn.Module):
    """1×1 conv mask_dim → D + C_bev; channels [0, D) are the bin logits, [D, D + C) features."""

    def __init__(self, in_channels, bins, bev_channels):
        super().__init__()
        self.bins = bins
        self.conv = nn.Conv2d(in_channels, bins + bev_channels, 1)

    def forward(self, x):
        y = self.conv(x)
        return y[:, :self.bins], y[:, self.bins:]


# --------------------------------------------------------------------------------------------
# PowerBEV temporal U-Net (powerbev/models/stconv.py, layers/spatial_temporal.py)
# --------------------------------------------------------------------------------------------

TEMPORAL_PRESETS = {
    "powerbev": dict(in_channels=64, latent_dim=16, num_features=[16, 24, 32, 48, 64], num_blocks=3),
    "nano": dict(in_channels=16, latent_dim=16, num_features=[16, 24, 32], num_blocks=2),
}


class Residual(nn.Module):
    def __init__(self, cin, cout=None, upsample=False, downsample=False):
        super().__init__()
        cout = cout or cin
        self.downsample = downsample
        if upsample:
            conv = nn.ConvTranspose2d(cin, cout, 3, stride=2, padding=1, output_padding=1, bias=False)
        elif downsample:
            conv = nn.Conv2d(cin, cout, 3, stride=2, padding=1, bias=False)
        else:
            conv = nn.Conv2d(cin, cout, 3, padding=1, bias=False)
        self.layers = nn.Sequential(conv, nn.BatchNorm2d(cout), nn.LeakyReLU(inplace=True))
        if cout == cin and not upsample and not downsample:
            self.projection = None
        else:
            mods = []
            if upsample:
                mods.append(nn.Upsample(scale_factor=2, mode="bilinear"))
            elif downsample:
                mods.append(nn.MaxPool2d(2, 2))
            mods += [nn.Conv2d(cin, cout, 1, bias=False), nn.BatchNorm2d(cout)]
            self.projection = nn.Sequential(*mods)

    def forward(self, x):
        res = self.layers(x)
        if self.projection is None:
            return res + x
        if self.downsample:
            x = F.pad(x, (0, x.shape[-1] % 2, 0, x.shape[-2] % 2))
        return res + self.projection(x)


class STEncoder(nn.Module):
    def __init__(self, feats, t, blocks):
        super().__init__()
        self.conv = nn.ModuleList()
        for i in range(1, len(feats)):
            self.conv.append(nn.Sequential(*[
                Residual(feats[i - 1] * t if j == 1 else feats[i] * t, feats[i] * t,
                         downsample=(j == blocks)) for j in range(1, blocks + 1)]))

    def forward(self, x):
        b, t = x.shape[:2]
        x = x.reshape(b, -1, *x.shape[3:])
        pyr = []
        for stage in self.conv:
            x = stage(x)
            pyr.append(x.reshape(b, t, -1, *x.shape[2:]))
        return pyr


class STPredictor(nn.Module):
    def __init__(self, feats, t_in, t_out):
        super().__init__()
        self.predictor = nn.ModuleList([nn.Sequential(
            Residual(nf * t_in, nf * t_in), Residual(nf * t_in, nf * t_in),
            Residual(nf * t_in, nf * t_out), Residual(nf * t_out, nf * t_out),
            Residual(nf * t_out, nf * t_out)) for nf in feats])

    def forward(self, xs):
        ys = []
        for x, pred in zip(xs, self.predictor):
            b, _, c = x.shape[:3]
            xt = x.reshape(b, -1, *x.shape[3:])
            ys.append(pred(xt).reshape(b, -1, c, *xt.shape[2:]))
        return ys


class STDecoder(nn.Module):
    def __init__(self, feats, t, blocks):
        super().__init__()
        self.conv = nn.ModuleList()
        for i in range(1, len(feats)):
            self.conv.append(nn.Sequential(*[
                Residual(feats[i - 1] * 2 * t if j == 1 else feats[i] * t, feats[i] * t,
                         upsample=(j == 1)) for j in range(1, blocks + 1)]))

    def forward(self, xs):
        for i, stage in enumerate(self.conv):
            b, t = xs[-1 - i].shape[:2]
            xt = xs[-1 - i].reshape(b, -1, *xs[-1 - i].shape[3:])
            if i == 0:
                y = xt.repeat(1, 2, 1, 1)
            else:
                if y.shape != xt.shape:
                    y = F.interpolate(y, size=xt.shape[2:], mode="bilinear", align_corners=True)
                y = torch.cat((y, xt), 1)
            y = stage(y)
        return y.reshape(b, t, -1, *y.shape[2:])


class STconv(nn.Module):
    def __init__(self, cin, cout, feats, blocks, t_in, t_out):
        super().__init__()
        self.encoder = STEncoder([cin] + feats, t_in, blocks)
        self.predictor = STPredictor(feats, t_in, t_out)
        self.decoder = STDecoder(feats[::-1] + [cout], t_out, blocks)

    def forward(self, x):
        return self.decoder(self.predictor(self.encoder(x)))


class Head(nn.Module):
    def __init__(self, cin, cout, bias_init):
        super().__init__()
        self.head = nn.Sequential(Residual(cin, cin // 2), Residual(cin // 2, cin // 2),
                                  Residual(cin // 2, cin // 4), Residual(cin // 4, cin // 4))
        self.last_conv = nn.Conv2d(cin // 4, cout, 3, padding=1, bias=True)
        with torch.no_grad():
            self.last_conv.bias.copy_(torch.tensor(bias_init))

    def forward(self, x):
        b, t = x.shape[:2]
        y = self.last_conv(self.head(x.reshape(-1, *x.shape[2:])))
        return y.reshape(b, t, *y.shape[1:])


class TemporalDecoder(nn.Module):
    """MultiBranchSTconv without ego-motion input channels. out_frames = N_FUTURE + 2 = 6."""

    def __init__(self, in_channels, latent_dim, num_features, num_blocks, in_frames=3, out_frames=6,
                 seg_classes=2):
        super().__init__()
        args = (in_channels, latent_dim, list(num_features), num_blocks, in_frames, out_frames)
        self.segmentation_branch = STconv(*args)
        self.segmentation_head = Head(latent_dim, seg_classes, [4.6] + [0.0] * (seg_classes - 1))
        self.flow_branch = STconv(*args)
        self.flow_head = Head(latent_dim, 2, [0.0, 0.0])

    def forward(self, x):
        return (self.segmentation_head(self.segmentation_branch(x)),
                self.flow_head(self.flow_branch(x)))

    def param_breakdown(self):
        return [("segmentation_branch", count(self.segmentation_branch)),
                ("segmentation_head", count(self.segmentation_head)),
                ("flow_branch", count(self.flow_branch)),
                ("flow_head", count(self.flow_head))]


# --------------------------------------------------------------------------------------------
# Losses (powerbev/losses.py + trainer.py uncertainty weighting)
# --------------------------------------------------------------------------------------------

class PowerBevLoss(nn.Module):
    def __init__(self, class_weights=(1.0, 2.0), top_k_ratio=0.25, future_discount=0.95,
                 ignore_index=255):
        super().__init__()
        self.register_buffer("class_weights", torch.tensor(class_weights), persistent=False)
        self.top_k_ratio, self.future_discount, self.ignore_index = top_k_ratio, future_discount, ignore_index
        self.segmentation_weight = nn.Parameter(torch.tensor(0.0))
        self.flow_weight = nn.Parameter(torch.tensor(0.0))

    def segmentation(self, pred, target):
        b, s, c, h, w = pred.shape
        loss = F.cross_entropy(pred.reshape(b * s, c, h, w), target.reshape(b * s, h, w),
                               ignore_index=self.ignore_index, reduction="none",
                               weight=self.class_weights).view(b, s, h, w)
        disc = self.future_discount ** torch.arange(s, dtype=loss.dtype)
        loss = (loss * disc.view(1, s, 1, 1)).view(b, s, -1)
        k = int(self.top_k_ratio * loss.shape[2])
        loss, _ = torch.sort(loss, dim=2, descending=True)
        return loss[:, :, :k].mean()

    def flow(self, pred, target):
        mask = target[:, :, :1] != self.ignore_index
        if mask.sum() == 0:
            return pred.new_zeros(())
        loss = F.l1_loss(pred, target, reduction="none").sum(dim=-3, keepdim=True)
        s = loss.shape[1]
        loss = loss * (self.future_discount ** torch.arange(s, dtype=loss.dtype)).view(1, s, 1, 1, 1)
        return loss[mask].mean()

    def forward(self, seg, flow, seg_target, flow_target):
        terms = {
            "segmentation": 100 / torch.exp(self.segmentation_weight) * self.segmentation(seg, seg_target),
            "segmentation_uncertainty": 0.5 * self.segmentation_weight,
            "instance_flow": 0.1 / (2 * torch.exp(self.flow_weight)) * self.flow(flow, flow_target),
            "flow_uncertainty": 0.5 * self.flow_weight,
        }
        return sum(terms.values()), terms


# --------------------------------------------------------------------------------------------
# The whole model
# --------------------------------------------------------------------------------------------

def count(module):
    return sum(p.numel() for p in module.parameters())


class PerceptionModel(nn.Module):
    def __init__(self, backbone="nano", decoder="nano", temporal="nano", bins=100, bev_channels=16,
                 in_frames=3, out_frames=6):
        super().__init__()
        self.backbone = SwinBackbone(**SWIN_PRESETS[backbone])
        dec = DECODER_PRESETS[decoder]
        self.pixel_decoder = PixelDecoder(self.backbone.channels, **dec)
        self.lift_head = LiftHead(dec["mask_dim"], bins, bev_channels)
        tcfg = dict(TEMPORAL_PRESETS[temporal])
        tcfg["in_channels"] = bev_channels
        self.temporal = TemporalDecoder(**tcfg, in_frames=in_frames, out_frames=out_frames)
        self.loss = PowerBevLoss()

    def param_counts(self):
        parts = {
            "backbone": count(self.backbone),
            "pixel_decoder": count(self.pixel_decoder),
            "lift_head": count(self.lift_head),
            "temporal": count(self.temporal),
            "loss_weights": count(self.loss),
        }
        parts["total"] = sum(parts.values())
        return {
            "parts": parts,
            "backbone_breakdown": dict(self.backbone.param_breakdown()),
            "pixel_decoder_breakdown": dict(self.pixel_decoder.param_breakdown()),
            "temporal_breakdown": dict(self.temporal.param_breakdown()),
        }


def build_splat_index(b, t, cams, feat_hw, stride, bins, grid):
    plans = [lift_plan(k, e, feat_hw[0], feat_hw[1], stride, grid, bins=bins) for k, e in cams]
    u_count = len(cams)
    images = []
    for bi in range(b):
        for ti in range(t):
            for u in range(u_count):
                n = (bi * t + ti) * u_count + u
                images.append((n, bi * t + ti, plans[u]))
    return SplatIndex(images, b * t * u_count, feat_hw, bins, b * t, grid)


def bench(args):
    torch.manual_seed(0)
    np.random.seed(0)
    torch.set_num_threads(args.threads)
    b, t, u = 1, args.frames, args.uavs
    hgt, wid = 224, 480
    model = PerceptionModel(args.backbone, args.decoder, args.temporal, args.bins, args.bev_channels,
                            in_frames=t, out_frames=6)
    model.train()
    grid = BevGrid()
    t0 = time.perf_counter()
    index = build_splat_index(b, t, rig_for(args.camera, u), (hgt // 4, wid // 4), 4, args.bins, grid)
    index_s = time.perf_counter() - t0
    opt = torch.optim.AdamW(model.parameters(), lr=3e-4, weight_decay=args.weight_decay)

    images = torch.randn(b * t * u, 3, hgt, wid)
    seg_t = torch.randint(0, 2, (b, 6, 1, grid.rows, grid.cols))
    flow_t = torch.randn(b, 6, 2, grid.rows, grid.cols) * 3.0
    flow_t = torch.where(seg_t.expand_as(flow_t) == 1, flow_t, torch.full_like(flow_t, 255.0))

    def step():
        times = {}
        cpu_a = time.process_time()
        t_a = time.perf_counter()
        feats = model.backbone(images)
        t_b = time.perf_counter()
        mask_feats, _ = model.pixel_decoder(feats)
        t_c = time.perf_counter()
        logits, bev_feats = model.lift_head(mask_feats)
        bev = splat(bev_feats, logits, index)
        bev = bev.reshape(b, t, *bev.shape[1:])
        t_d = time.perf_counter()
        seg, flow = model.temporal(bev)
        t_e = time.perf_counter()
        loss, terms = model.loss(seg, flow, seg_t, flow_t)
        t_f = time.perf_counter()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        t_g = time.perf_counter()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
        opt.step()
        t_h = time.perf_counter()
        times.update(backbone=t_b - t_a, pixel_decoder=t_c - t_b, lift_splat=t_d - t_c,
                     temporal=t_e - t_d, loss=t_f - t_e, forward=t_f - t_a, backward=t_g - t_f,
                     optimizer=t_h - t_g, step=t_h - t_a)
        # Process CPU seconds of the step: ≈ threads × step on an idle machine.
        times["step_cpu"] = time.process_time() - cpu_a
        return times, loss.item()

    runs = []
    losses = []
    for i in range(args.repeats + 1):
        tm, lv = step()
        losses.append(lv)
        if i > 0:
            runs.append(tm)
        print(f"# run {i}{' (warm-up)' if i == 0 else ''}: " +
              " ".join(f"{k}={v:.3f}s" for k, v in tm.items()) + f" loss={lv:.4f}", file=sys.stderr)
    med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
    result = {
        "framework": f"pytorch {torch.__version__}",
        "threads": args.threads,
        "repeats": args.repeats,
        "config": dict(camera=args.camera, backbone=args.backbone, decoder=args.decoder, temporal=args.temporal,
                       bins=args.bins, bev_channels=args.bev_channels, batch=b, frames=t, uavs=u,
                       image=[hgt, wid], bev=[grid.rows, grid.cols], res_m=grid.res),
        "splat_index": dict(entries=index.entries, pairs=index.pairs, build_s=round(index_s, 3)),
        "median_s": {k: round(v, 4) for k, v in med.items()},
        # The fastest repeat per stage: closer to an idle machine's time when others share the CPU.
        "min_s": {k: round(min(r[k] for r in runs), 4) for k in runs[0]},
        "load_avg_1m": round(os.getloadavg()[0], 2),
        "losses": [round(x, 4) for x in losses],
        "params_total": model.param_counts()["parts"]["total"],
    }
    print("| stage | median s | min s |\n|---|---|---|")
    for k, v in med.items():
        print(f"| {k} | {v:.3f} | {result['min_s'][k]:.3f} |")
    print(json.dumps(result))


def params(args):
    # The meta device allocates nothing, so Swin-L counts cost no memory.
    with torch.device("meta"):
        model = PerceptionModel(args.backbone, args.decoder, args.temporal, args.bins, args.bev_channels,
                                in_frames=args.frames, out_frames=6)
    out = model.param_counts()
    out["config"] = dict(backbone=args.backbone, decoder=args.decoder, temporal=args.temporal,
                         bins=args.bins, bev_channels=args.bev_channels)
    out["swin_presets"] = {}
    for name, cfg in SWIN_PRESETS.items():
        with torch.device("meta"):
            out["swin_presets"][name] = count(SwinBackbone(**cfg))
    print(json.dumps(out))


def self_check():
    """Quick numerical checks of the parts whose algorithm must match the Rust side."""
    torch.manual_seed(1)
    rng = np.random.default_rng(1)
    ok = True

    def report(name, err, tol):
        nonlocal ok
        good = err <= tol
        ok &= good
        print(f"{'ok ' if good else 'BAD'} {name}: max error {err:.3g} (tol {tol:g})")

    # 1. splat == literal outer product + sum pooling (several bins per cell, 2 images per slot).
    grid = BevGrid(x_min=0.0, y_min=0.0, res=1.0, rows=5, cols=6)
    n_img, d_bins, h, w, c = 4, 7, 3, 4, 5
    images = []
    for n in range(n_img):
        keep = rng.random((h * w, d_bins)) < 0.7
        pix, d = np.nonzero(keep)
        cell = rng.integers(0, grid.rows * grid.cols, pix.size)
        images.append((n, n // 2, (pix.astype(np.int64), d.astype(np.int64), cell.astype(np.int64))))
    idx = SplatIndex(images, n_img, (h, w), d_bins, 2, grid)
    f = torch.randn(n_img, c, h, w, dtype=torch.float64)
    lg = torch.randn(n_img, d_bins, h, w, dtype=torch.float64)
    out = splat(f, lg, idx)
    prob = F.softmax(lg, 1)
    ref = torch.zeros(2, c, grid.rows * grid.cols, dtype=torch.float64)
    for n, slot, (pix, d, cell) in images:
        for p_, d_, c_ in zip(pix, d, cell):
            ref[slot, :, c_] += prob[n, d_, p_ // w, p_ % w] * f[n, :, p_ // w, p_ % w]
    report("splat vs outer product", (out.reshape(2, c, -1) - ref).abs().max().item(), 1e-12)

    # 2. ms_deform_attn_core_pytorch == direct bilinear sampling with zero padding.
    shapes = [(5, 7), (3, 2)]
    b, q, m, dd, p = 2, 6, 2, 3, 3
    s = sum(hh * ww for hh, ww in shapes)
    value = torch.randn(b, s, m, dd, dtype=torch.float64)
    loc = torch.rand(b, q, m, len(shapes), p, 2, dtype=torch.float64) * 1.4 - 0.2
    aw = torch.rand(b, q, m, len(shapes), p, dtype=torch.float64)
    got = ms_deform_attn_core_pytorch(value, shapes, loc, aw)
    exp = torch.zeros(b, q, m * dd, dtype=torch.float64)
    start = [0, shapes[0][0] * shapes[0][1]]
    for bi in range(b):
        for qi in range(q):
            for mi in range(m):
                acc = torch.zeros(dd, dtype=torch.float64)
                for li, (hh, ww) in enumerate(shapes):
                    for pi in range(p):
                        x = loc[bi, qi, mi, li, pi, 0].item() * ww - 0.5
                        y = loc[bi, qi, mi, li, pi, 1].item() * hh - 0.5
                        x0, y0 = math.floor(x), math.floor(y)
                        for yy, xx, wt in ((y0, x0, (1 - (x - x0)) * (1 - (y - y0))),
                                           (y0, x0 + 1, (x - x0) * (1 - (y - y0))),
                                           (y0 + 1, x0, (1 - (x - x0)) * (y - y0)),
                                           (y0 + 1, x0 + 1, (x - x0) * (y - y0))):
                            if 0 <= xx < ww and 0 <= yy < hh:
                                acc += aw[bi, qi, mi, li, pi] * wt * value[bi, start[li] + yy * ww + xx, mi]
                exp[bi, qi, mi * dd:(mi + 1) * dd] = acc
    report("ms_deform_attn_core vs loop", (got - exp).abs().max().item(), 1e-12)

    # 3. Geometry round trip: the centre of the cell of every (pixel, bin) entry, at the bin's
    #    height, projects back (E⁻¹, K) to within the cell's half-diagonal (projected) of the pixel centre.
    grid = BevGrid()
    dh = 5.0 / 100
    for ui, (k, e) in enumerate(synthetic_rig()):
        pix, d, cell = lift_plan(k, e, 56, 120, 4, grid)
        row, col = np.divmod(cell, grid.cols)
        pts = np.stack([grid.x_min + (row + 0.5) * grid.res, grid.y_min + (col + 0.5) * grid.res,
                        (d + 0.5) * dh, np.ones(row.size)])
        cam = (np.linalg.inv(e) @ pts)[:3]
        uv = k @ cam
        u_, v_ = uv[0] / uv[2], uv[1] / uv[2]
        pu, pv = 4 * (pix % 120) + 1.5, 4 * (pix // 120) + 1.5
        err = np.hypot(u_ - pu, v_ - pv)
        # |d(u, v)| ≤ f/Z·|δ|·√(1 + x̂² + ŷ²) for a displacement δ (x̂ = X/Z, ŷ = Y/Z); 2 % slack
        # for the linearisation.
        xh, yh = cam[0] / cam[2], cam[1] / cam[2]
        tol = 1.02 * k[0, 0] * (grid.res * math.sqrt(0.5)) / cam[2] * np.sqrt(1 + xh ** 2 + yh ** 2)
        # Where the scene centre lands in the image (for the report).
        c0 = np.linalg.inv(e) @ np.array([0.0, 0.0, 0.0, 1.0])
        c0 = k @ c0[:3]
        good = bool((err <= tol).all()) and (cam[2] > 0).all() and pix.size > 0
        ok &= good
        print(f"{'ok ' if good else 'BAD'} UAV {ui}: {pix.size} in-grid entries, "
              f"{np.unique(pix).size}/{56 * 120} pixels; round-trip error ≤ {err.max():.2f} px "
              f"(tol ≥ {tol.min():.2f} px); scene centre at image ({c0[0] / c0[2]:.1f}, {c0[1] / c0[2]:.1f})")
    # 4. Losses against the NumPy golden reference of the Rust loss tests
    #    (reference/loss_reference.py, when it sits beside this file).
    try:
        import importlib.util
        import os.path
        path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "loss_reference.py")
        spec = importlib.util.spec_from_file_location("loss_reference", path)
        ref_mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(ref_mod)
    except (FileNotFoundError, OSError):
        print("skip loss vs loss_reference.py (not beside this file)")
    else:
        loss_fn = PowerBevLoss().double()
        lg, lb = ref_mod.seg_inputs(2, 3, 2, 5, 7)
        fp, ft = ref_mod.flow_inputs(2, 3, 5, 7)
        with torch.no_grad():
            loss_fn.segmentation_weight.fill_(0.3)
            loss_fn.flow_weight.fill_(-0.2)
            tot, _ = loss_fn(torch.tensor(lg), torch.tensor(fp), torch.tensor(lb)[:, :, None], torch.tensor(ft))
        want = ref_mod.total(ref_mod.segmentation_loss(lg, lb, [1.0, 2.0], 0.25, 0.95),
                             ref_mod.flow_loss(fp, ft, 0.95, "l1"), 0.3, -0.2)
        report("loss vs loss_reference.py", abs(tot.item() - want) / abs(want), 1e-12)
    # 5. Shapes of the nano model on one image.
    model = PerceptionModel()
    feats = model.backbone(torch.randn(1, 3, 224, 480))
    shapes = [tuple(x.shape) for x in feats]
    mf, ms = model.pixel_decoder(feats)
    exp_shapes = [(1, 32, 56, 120), (1, 64, 28, 60), (1, 128, 14, 30), (1, 256, 7, 15)]
    good = shapes == exp_shapes and tuple(mf.shape) == (1, 64, 56, 120) and \
        [tuple(x.shape[-2:]) for x in ms] == [(28, 60), (14, 30), (7, 15), (4, 8)]
    ok &= good
    print(f"{'ok ' if good else 'BAD'} shapes: backbone {shapes}, mask {tuple(mf.shape)}, "
          f"levels {[tuple(x.shape[-2:]) for x in ms]}")
    seg, flow = model.temporal(torch.randn(2, 3, 16, 64, 48))
    good = tuple(seg.shape) == (2, 6, 2, 64, 48) and tuple(flow.shape) == (2, 6, 2, 64, 48)
    ok &= good
    print(f"{'ok ' if good else 'BAD'} temporal shapes {tuple(seg.shape)}, {tuple(flow.shape)}")
    print("all checks passed" if ok else "SOME CHECKS FAILED")
    return ok


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bench", action="store_true", help="time one training step")
    ap.add_argument("--params", action="store_true", help="print parameter counts as JSON")
    ap.add_argument("--check", action="store_true", help="quick numerical self-checks")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--backbone", default="nano", choices=list(SWIN_PRESETS))
    ap.add_argument("--decoder", default="nano", choices=list(DECODER_PRESETS))
    ap.add_argument("--temporal", default="nano", choices=list(TEMPORAL_PRESETS))
    ap.add_argument("--bins", type=int, default=100)
    ap.add_argument("--bev-channels", type=int, default=16)
    ap.add_argument("--frames", type=int, default=3)
    ap.add_argument("--uavs", type=int, default=4)
    ap.add_argument("--camera", default="bhu", choices=["bhu", "centred"],
                    help="synthetic camera: bhu's 1600×900 rig + preprocessing, or a centred 480×224 one")
    ap.add_argument("--weight-decay", type=float, default=1e-7,
                    help="AdamW weight decay (PowerBEV's OPTIMIZER.WEIGHT_DECAY 1e-7)")
    args = ap.parse_args()
    if not (args.bench or args.params or args.check):
        ap.error("give --bench, --params and/or --check")
    if args.check and not self_check():
        sys.exit(1)
    if args.params:
        params(args)
    if args.bench:
        bench(args)


if __name__ == "__main__":
    main()
