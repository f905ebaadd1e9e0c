#!/usr/bin/env python3
"""Independent NumPy reference of bhu's BEV ground truth (crates/bhu-scene/src/targets.rs) and
generator of the golden cases of crates/bhu-scene/tests/targets_golden.rs.

Usage:
    python3 reference/targets_reference.py --write crates/bhu-scene/tests/golden/targets
    python3 reference/targets_reference.py --selftest

The algorithm follows the structure of PowerBEV (powerbev/data.py: record_instance,
refine_instance_poly, get_label / _get_poly_region_in_image, generate_flow; utils/instance.py:
convert_instance_mask_to_center_and_offset_label), written from scratch in NumPy, with the two
documented bhu deviations:

- rasterisation: pixel (r, c) belongs to a box when its centre (x_min + (r+1/2) res,
  y_min + (c+1/2) res) lies in the (closed) parallelogram of the box's bottom corners, projected
  on the BEV plane (PowerBEV rounds the corners to integer vertices and calls cv2.fillPoly);
- (same as PowerBEV) the present frame is the LIDAR_TOP ego pose of sample receptive_field - 1 with
  only its yaw kept; q = R_yaw^T (p - t).

Float conventions as in PowerBEV / torch: instance centres are the float32 mean pixel rounded half
to even (torch.round); the centreness Gaussian is evaluated in float32.

Yaw: PowerBEV takes pyquaternion's `yaw_pitch_roll[0]`, i.e. atan2(2(wz - xy), 1 - 2(y^2 + z^2)) on
the normalised quaternion, which differs from the intrinsic z-y'-x'' yaw atan2(2(wz + xy), ...)
when the pose has roll or pitch. The generated cases keep the present lidar rotation yaw-only (the
other samples' lidar poses are arbitrary; they are not used), so the golden data do not depend on
that choice.

Golden layout (one folder per case): input.json (grid name, receptive field, output_from, frames
with lidar poses and annotations in table order, and a few expected scalars) and sparse expected
arrays over the output frames, flattened C-order over [T_out, H, W]:
    fg_runs.npy      int32 [K, 2]   (start, length) runs of the pixels with instance > 0
    fg_instance.npy  uint8 [N]      instance ids of those pixels (run order)
    fg_offset.npy    uint8 [N, 2]   offset channels (row, column) there, stored as value + 128
    fg_flow.npy      uint8 [N, 2]   flow channels (column, row) there, value + 128, or 255 where
                                    the flow is undefined (IGNORE)
    ctr_runs.npy     int32 [M, 2]   runs of the pixels with centreness > CTR_THRESHOLD
    ctr_values.npy   float32 [P]    centreness there
Offsets and flows are integers in [-100, 100] on the fg pixels (checked), hence the u8 encoding.
Everywhere else: segmentation 0, instance 0, offset 255, flow 255, centreness <= CTR_THRESHOLD.
Segmentation is 1 exactly on the fg pixels.
"""

import argparse
import json
import math
import os
import sys

import numpy as np

IGNORE = 255.0
SIGMA = 3
FREEZE_M = 1.0
CTR_THRESHOLD = 1e-6
# Tolerance (metres) of the closed centre-in-box test.
RASTER_EPS = 1e-10

GRIDS = {
    "long": {"x_min": -50.0, "y_min": -50.0, "res": 0.5, "rows": 200, "cols": 200},
    "short": {"x_min": -25.0, "y_min": -25.0, "res": 0.25, "rows": 200, "cols": 200},
}


# --------------------------------------------------------------------------------------------
# Geometry (nuScenes / pyquaternion conventions, quaternions [w, x, y, z])
# --------------------------------------------------------------------------------------------

def quat_normalised(q):
    q = np.asarray(q, dtype=np.float64)
    return q / np.sqrt(np.dot(q, q))


def quat_to_matrix(q):
    w, x, y, z = quat_normalised(q)
    return np.array([
        [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
    ])


def pyquaternion_yaw(q):
    """pyquaternion Quaternion(q).yaw_pitch_roll[0] (normalises first)."""
    w, x, y, z = quat_normalised(q)
    return math.atan2(2 * (w * z - x * y), 1 - 2 * (y * y + z * z))


def yaw_matrix(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def top_lidar_pose(frame):
    """PowerBEV _get_top_lidar_pose: (-translation, inverse of the yaw-only rotation)."""
    pose = frame["lidar_pose"]
    trans = -np.asarray(pose["translation"], dtype=np.float64)
    rot_inv = yaw_matrix(pyquaternion_yaw(pose["rotation"])).T
    return trans, rot_inv


def bottom_corners(translation, size, rotation, present):
    """nuScenes Box(translation, size, rotation) translated and rotated into the present frame;
    Box.bottom_corners() (corners 2, 3, 7, 6) as a 4x3 array."""
    trans, rot_inv = present
    center = rot_inv @ (np.asarray(translation, dtype=np.float64) + trans)
    orientation = rot_inv @ quat_to_matrix(rotation)
    w, l, h = size
    x = l / 2 * np.array([1, 1, 1, 1, -1, -1, -1, -1])
    y = w / 2 * np.array([1, -1, -1, 1, 1, -1, -1, 1])
    z = h / 2 * np.array([1, 1, -1, -1, 1, 1, -1, -1])
    corners = orientation @ np.vstack((x, y, z)) + center[:, None]
    return corners[:, [2, 3, 7, 6]].T


def inside_grid(pts, g):
    """PowerBEV's bound check on the bottom corners (closed, no tolerance)."""
    x_max = g["x_min"] + g["rows"] * g["res"]
    y_max = g["y_min"] + g["cols"] * g["res"]
    return (g["x_min"] <= pts[:, 0].min() and pts[:, 0].max() <= x_max
            and g["y_min"] <= pts[:, 1].min() and pts[:, 1].max() <= y_max)


def raster_mask(pts, g, eps=RASTER_EPS):
    """bhu rule: pixel centres inside the closed parallelogram pts[0], pts[1], pts[2], pts[3]."""
    xs = g["x_min"] + (np.arange(g["rows"]) + 0.5) * g["res"]
    ys = g["y_min"] + (np.arange(g["cols"]) + 0.5) * g["res"]
    px, py = np.meshgrid(xs, ys, indexing="ij")
    p0 = pts[0, :2]
    e1 = pts[1, :2] - p0
    e2 = pts[3, :2] - p0
    det = e1[0] * e2[1] - e1[1] * e2[0]
    if abs(det) < 1e-12:
        return np.zeros((g["rows"], g["cols"]), dtype=bool)
    dx, dy = px - p0[0], py - p0[1]
    a = (dx * e2[1] - dy * e2[0]) / det
    b = (e1[0] * dy - e1[1] * dx) / det
    ta = eps / np.linalg.norm(e1)
    tb = eps / np.linalg.norm(e2)
    return (a >= -ta) & (a <= 1 + ta) & (b >= -tb) & (b <= 1 + tb)


# --------------------------------------------------------------------------------------------
# PowerBEV's label pipeline
# --------------------------------------------------------------------------------------------

def record_instances(frames, receptive_field):
    """record_instance over the sequence: instance_map (token -> id) and instance_dict."""
    instance_map = {}
    instance_dict = {}
    visible = set()
    for counter, frame in enumerate(frames):
        for ann in frame["boxes"]:
            token = ann["instance"]
            if "vehicle" not in ann["category"]:
                continue
            if int(ann["visibility_level"]) == 1 and token not in visible:
                continue
            if counter >= receptive_field and token not in visible:
                continue
            visible.add(token)
            if token not in instance_map:
                instance_map[token] = len(instance_map) + 1
            if token not in instance_dict:
                instance_dict[token] = {
                    "timestep": [counter],
                    "translation": [list(ann["translation"])],
                    "rotation": [list(ann["rotation"])],
                    "size": list(ann["size"]),
                    "instance_id": instance_map[token],
                }
            else:
                inst = instance_dict[token]
                inst["timestep"].append(counter)
                inst["translation"].append(list(ann["translation"]))
                inst["rotation"].append(list(ann["rotation"]))
    return instance_map, instance_dict


def consistent(translation, prev_translation, threshold=FREEZE_M):
    x, y = translation[:2]
    px, py = prev_translation[:2]
    return not (abs(x - px) > threshold or abs(y - py) > threshold)


def refine_instance(inst, sequence_length, stats=None):
    """refine_instance_poly: fill missing frames with the previous pose, freeze small motions."""
    pointer = 1
    for i in range(inst["timestep"][0] + 1, sequence_length):
        if i not in inst["timestep"]:
            inst["timestep"].insert(pointer, i)
            inst["translation"].insert(pointer, inst["translation"][pointer - 1])
            inst["rotation"].insert(pointer, inst["rotation"][pointer - 1])
            pointer += 1
            if stats is not None:
                stats["filled"] += 1
            continue
        if consistent(inst["translation"][pointer], inst["translation"][pointer - 1]):
            if stats is not None and inst["translation"][pointer] != inst["translation"][pointer - 1]:
                stats["frozen"] += 1
            inst["translation"][pointer] = inst["translation"][pointer - 1]
            inst["rotation"][pointer] = inst["rotation"][pointer - 1]
        elif stats is not None:
            stats["moved"] += 1
        pointer += 1
    return inst


def get_labels(frames, instance_dict, receptive_field, g, stats=None, check=None):
    """get_label for every sample: instance id maps [T, H, W] (later ids paint over earlier)."""
    seq_len = len(frames)
    present = top_lidar_pose(frames[receptive_field - 1])
    visible = set()
    instance = np.zeros((seq_len, g["rows"], g["cols"]), dtype=np.int64)
    for counter in range(seq_len):
        for token, inst in instance_dict.items():
            if counter not in inst["timestep"]:
                continue
            k = inst["timestep"].index(counter)
            pts = bottom_corners(inst["translation"][k], inst["size"], inst["rotation"][k], present)
            if check is not None:
                check(pts)
            if not inside_grid(pts, g):
                if stats is not None:
                    stats["outside"] += 1
                continue
            if counter >= receptive_field and token not in visible:
                if stats is not None:
                    stats["future_undrawn"] += 1
                continue
            visible.add(token)
            mask = raster_mask(pts, g)
            if stats is not None:
                stats["overlap"] += int(np.count_nonzero(mask & (instance[counter] > 0)))
            if check is not None:
                check(pts, mask)
            instance[counter][mask] = inst["instance_id"]
    return instance


def rounded_mean(values):
    """torch: grid[mask].mean().round() on float32 (round half to even)."""
    return np.round(values.astype(np.float32).mean(dtype=np.float32))


def flow_labels(instance_img, instance_map, instance_dict):
    """get_flow_label / generate_flow: centripetal backward flow, (column, row) channels."""
    seq_len, h, w = instance_img.shape
    flow = np.full((seq_len, 2, h, w), IGNORE, dtype=np.float32)
    rows, cols = np.meshgrid(np.arange(h, dtype=np.float32), np.arange(w, dtype=np.float32),
                             indexing="ij")
    for token, inst in instance_dict.items():
        iid = instance_map[token]
        mask = instance_img[0] == iid
        if mask.any():
            flow[0, 1][mask] = rounded_mean(rows[mask]) - rows[mask]
            flow[0, 0][mask] = rounded_mean(cols[mask]) - cols[mask]
        for i, t in enumerate(inst["timestep"]):
            if i == 0:
                continue
            mask = instance_img[t] == iid
            prev = instance_img[t - 1] == iid
            if not mask.any() or not prev.any():
                continue
            flow[t, 1][mask] = rounded_mean(rows[prev]) - rows[mask]
            flow[t, 0][mask] = rounded_mean(cols[prev]) - cols[mask]
    return flow


def center_offset_labels(instance_img, num_instances, sigma=SIGMA):
    """convert_instance_mask_to_center_and_offset_label, float32 like torch."""
    seq_len, h, w = instance_img.shape
    center = np.zeros((seq_len, 1, h, w), dtype=np.float32)
    offset = np.full((seq_len, 2, h, w), IGNORE, dtype=np.float32)
    x, y = np.meshgrid(np.arange(h, dtype=np.float32), np.arange(w, dtype=np.float32),
                       indexing="ij")
    s2 = np.float32(sigma ** 2)
    for iid in range(1, num_instances + 1):
        for t in range(seq_len):
            mask = instance_img[t] == iid
            if not mask.any():
                # torch: NaN centre, exp(-huge) = 0, nothing assigned.
                continue
            xc = rounded_mean(x[mask])
            yc = rounded_mean(y[mask])
            off_x = (xc - x).astype(np.float32)
            off_y = (yc - y).astype(np.float32)
            g = np.exp(-(off_x ** 2 + off_y ** 2) / s2).astype(np.float32)
            center[t, 0] = np.maximum(center[t, 0], g)
            offset[t, 0][mask] = off_x[mask]
            offset[t, 1][mask] = off_y[mask]
    return center, offset


def bev_targets(case, stats=None, check=None):
    """All labels of a case dict; returns a dict of arrays over the output frames."""
    frames = case["frames"]
    rf = case["receptive_field"]
    g = GRIDS[case["grid"]]
    instance_map, instance_dict = record_instances(frames, rf)
    for token in instance_dict:
        instance_dict[token] = refine_instance(instance_dict[token], len(frames), stats)
    instance = get_labels(frames, instance_dict, rf, g, stats, check)
    flow = flow_labels(instance, instance_map, instance_dict)
    center, offset = center_offset_labels(instance, len(instance_map))
    o = case["output_from"]
    return {
        "segmentation": (instance[o:] > 0).astype(np.uint8),
        "instance": instance[o:].astype(np.int32),
        "centerness": center[o:],
        "offset": offset[o:],
        "flow": flow[o:],
        "num_instances": len(instance_map),
    }


# --------------------------------------------------------------------------------------------
# Sparse golden encoding
# --------------------------------------------------------------------------------------------

def runs_of(flat_mask):
    idx = np.flatnonzero(flat_mask)
    if idx.size == 0:
        return np.zeros((0, 2), dtype=np.int32), idx
    breaks = np.flatnonzero(np.diff(idx) != 1) + 1
    starts = np.concatenate(([0], breaks))
    ends = np.concatenate((breaks, [idx.size]))
    runs = np.stack((idx[starts], ends - starts), axis=1).astype(np.int32)
    return runs, idx


def to_u8(values, allow_ignore):
    """Integer offsets / flows in [-100, 100] as value + 128; IGNORE as 255."""
    ign = values == IGNORE
    assert allow_ignore or not ign.any()
    v = values[~ign]
    assert np.all(v == np.round(v)) and np.all(np.abs(v) <= 100)
    out = np.where(ign, 255, values + 128)
    return out.astype(np.uint8)


def encode(out):
    inst = out["instance"]
    t, h, w = inst.shape
    fg_runs, fg_idx = runs_of(inst.reshape(-1) > 0)
    # Channels last: [T, H, W, 2] flattened over (T, H, W).
    off = out["offset"].transpose(0, 2, 3, 1).reshape(-1, 2)
    flo = out["flow"].transpose(0, 2, 3, 1).reshape(-1, 2)
    ctr = out["centerness"].reshape(-1)
    # Consistency of the sparse encoding with the dense arrays.
    bg = np.ones(t * h * w, dtype=bool)
    bg[fg_idx] = False
    assert np.all(off[bg] == IGNORE) and np.all(flo[bg] == IGNORE)
    assert np.array_equal(out["segmentation"].reshape(-1), (inst.reshape(-1) > 0).astype(np.uint8))
    ctr_runs, ctr_idx = runs_of(ctr > CTR_THRESHOLD)
    ids = inst.reshape(-1)[fg_idx]
    assert ids.max(initial=0) < 256
    return {
        "fg_runs": fg_runs,
        "fg_instance": ids.astype(np.uint8),
        "fg_offset": to_u8(off[fg_idx], allow_ignore=False),
        "fg_flow": to_u8(flo[fg_idx], allow_ignore=True),
        "ctr_runs": ctr_runs,
        "ctr_values": ctr[ctr_idx].astype(np.float32),
    }


# --------------------------------------------------------------------------------------------
# Random cases
# --------------------------------------------------------------------------------------------

CATEGORIES = [
    ("vehicle.car", 0.34, (1.9, 4.5, 1.6)),
    ("vehicle.truck", 0.08, (2.5, 8.0, 3.2)),
    ("vehicle.bus.rigid", 0.04, (2.9, 10.5, 3.4)),
    ("vehicle.motorcycle", 0.06, (0.8, 2.1, 1.4)),
    ("vehicle.bicycle", 0.06, (0.6, 1.7, 1.2)),
    ("vehicle.construction", 0.04, (2.6, 6.0, 3.0)),
    ("human.pedestrian.adult", 0.18, (0.7, 0.7, 1.8)),
    ("movable_object.barrier", 0.12, (2.0, 0.5, 1.0)),
    ("animal", 0.08, (0.5, 1.0, 0.6)),
]


def r6(x):
    """Six decimals: short decimal strings that any JSON parser reads exactly."""
    return float(round(float(x), 6))


def yaw_quat(yaw):
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def quat_mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return [aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw]


def random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    return [float(v) for v in q]


def tilted(yaw, roll, pitch):
    """yaw about z, then pitch about y', then roll about x''."""
    qy = yaw_quat(yaw)
    qp = [math.cos(pitch / 2), 0.0, math.sin(pitch / 2), 0.0]
    qr = [math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0]
    return quat_mul(quat_mul(qy, qp), qr)


def make_token(rng):
    return "".join("0123456789abcdef"[i] for i in rng.integers(0, 16, size=32))


def random_case(name, seed, grid, n_tokens, quantised=False):
    rng = np.random.default_rng(seed)
    g = GRIDS[grid]
    res = g["res"]
    half = g["rows"] * res / 2
    seq_len, rf = 7, 3
    # Present lidar pose: yaw-only; the other samples get arbitrary (tilted) poses.
    if quantised:
        p_yaw = math.pi
        p_rot = [0.0, 0.0, 0.0, 1.0]
        p_trans = [r6(res * rng.integers(-400, 400)), r6(res * rng.integers(-400, 400)), 1.75]
    else:
        p_yaw = float(rng.uniform(-math.pi, math.pi))
        p_rot = yaw_quat(p_yaw)
        p_trans = [r6(rng.uniform(-400, 400)), r6(rng.uniform(-400, 400)), r6(rng.uniform(0, 3))]
    poses = []
    for t in range(seq_len):
        if t == rf - 1:
            poses.append({"translation": p_trans, "rotation": p_rot})
        else:
            poses.append({"translation": [r6(v) for v in rng.uniform(-500, 500, size=3)],
                          "rotation": random_rotation(rng)})
    rp = yaw_matrix(p_yaw)

    def to_world(q_xy, z):
        p = rp @ np.array([q_xy[0], q_xy[1], 0.0])
        return [r6(p_trans[0] + p[0]), r6(p_trans[1] + p[1]), r6(z)]

    names = [c[0] for c in CATEGORIES]
    weights = np.array([c[1] for c in CATEGORIES])
    weights /= weights.sum()
    annotations = [[] for _ in range(seq_len)]
    for _ in range(n_tokens):
        ci = rng.choice(len(names), p=weights)
        cat, _, base = CATEGORIES[ci]
        token = make_token(rng)
        if quantised:
            # Extents multiple of res, centres at multiples of res / 2: edges on pixel centres.
            w = res * int(rng.integers(2, 8))
            l = res * int(rng.integers(4, 20))
            size = [r6(w), r6(l), r6(base[2])]
            pos = np.array([res / 2 * rng.integers(-150, 150), res / 2 * rng.integers(-150, 150)])
            yaw = float(rng.choice([0.0, math.pi / 2, math.pi, -math.pi / 2]))
            step = np.array([rng.choice([0.0, 0.5, 1.0, 1.5, 2.0, -0.5, -1.0, -2.5]),
                             rng.choice([0.0, 0.0, 0.5, 1.0, -1.0, 1.5])]) * (res / 0.5)
            jitter = 0.0
            yaw_rate = 0.0
            roll = pitch = 0.0
        else:
            size = [r6(base[0] * rng.uniform(0.8, 1.25)), r6(base[1] * rng.uniform(0.8, 1.25)),
                    r6(base[2] * rng.uniform(0.9, 1.1))]
            pos = rng.uniform(-0.97 * half, 0.97 * half, size=2)
            yaw = float(rng.uniform(-math.pi, math.pi))
            kind = rng.choice(["static", "jitter", "slow", "medium", "fast"],
                              p=[0.15, 0.15, 0.25, 0.3, 0.15])
            speed = {"static": 0.0, "jitter": 0.0, "slow": rng.uniform(0.3, 0.95),
                     "medium": rng.uniform(1.1, 3.0), "fast": rng.uniform(3.0, 7.0)}[kind]
            heading = yaw if rng.uniform() < 0.7 else float(rng.uniform(-math.pi, math.pi))
            step = speed * np.array([math.cos(heading), math.sin(heading)])
            jitter = 0.15 if kind != "static" else 0.0
            yaw_rate = float(rng.normal(0, 0.05))
            tilt = rng.uniform() < 0.3
            roll = float(rng.normal(0, 0.05)) if tilt else 0.0
            pitch = float(rng.normal(0, 0.05)) if tilt else 0.0
        first = int(rng.choice([0, 0, 0, 0, 1, 2, 3, 4]))
        last = int(rng.choice([6, 6, 6, 6, 5, 4]))
        occluded_start = rng.uniform() < 0.25
        z = float(rng.uniform(-1, 2))
        for t in range(first, max(first, last) + 1):
            if first < t < last and rng.uniform() < 0.15:
                continue  # missing annotation
            q_xy = pos + step * t + rng.normal(0, jitter, size=2)
            if quantised:
                vis = int(rng.choice([1, 2, 3, 4])) if t > 1 else int(rng.choice([1, 3, 4]))
            elif occluded_start and t < 2:
                vis = 1
            else:
                vis = int(rng.choice([1, 2, 3, 4], p=[0.2, 0.2, 0.2, 0.4]))
            box_yaw = p_yaw + yaw + yaw_rate * t
            rot = tilted(box_yaw, roll, pitch) if (roll or pitch) else yaw_quat(box_yaw)
            annotations[t].append({
                "instance": token,
                "category": cat,
                "translation": to_world(q_xy, z),
                "size": size,
                "rotation": [float(v) for v in rot],
                "visibility_level": vis,
            })
    frames = []
    for t in range(seq_len):
        order = rng.permutation(len(annotations[t]))
        frames.append({"lidar_pose": poses[t], "boxes": [annotations[t][i] for i in order]})
    return {"name": name, "grid": grid, "receptive_field": rf, "output_from": 1,
            "frames": frames, "quantised": quantised}


def robustness_check(case):
    """Rejects cases whose labels would hinge on float round-off: corners within 1e-7 m of a grid
    bound, or (except the quantised case's exact hits) pixel centres within 1e-7 m of a box edge,
    or world displacements within 1e-9 m of the freeze threshold (other than exact ones)."""
    g = GRIDS[case["grid"]]
    x_max = g["x_min"] + g["rows"] * g["res"]
    y_max = g["y_min"] + g["cols"] * g["res"]

    def check(pts, mask=None):
        if mask is None:
            for v, b in ((pts[:, 0], g["x_min"]), (pts[:, 0], x_max), (pts[:, 1], g["y_min"]),
                         (pts[:, 1], y_max)):
                if np.any(np.abs(v - b) < 1e-7):
                    raise ValueError("corner on a grid bound")
            return
        wide = raster_mask(pts, g, eps=1e-7)
        if not np.array_equal(wide, mask):
            raise ValueError("pixel centre just outside a box edge")
        if not case["quantised"]:
            narrow = raster_mask(pts, g, eps=-1e-7)
            if not np.array_equal(narrow, mask):
                raise ValueError("pixel centre just inside a box edge")

    by_token = {}
    for t, f in enumerate(case["frames"]):
        for b in f["boxes"]:
            by_token.setdefault(b["instance"], []).append(b["translation"])
    for tr in by_token.values():
        for a in tr:
            for b in tr:
                for k in range(2):
                    d = abs(a[k] - b[k])
                    if abs(d - FREEZE_M) < 1e-9 and not case["quantised"]:
                        raise ValueError("displacement at the freeze threshold")
    return check


def case_stats(case):
    stats = {"filled": 0, "frozen": 0, "moved": 0, "outside": 0, "future_undrawn": 0,
             "overlap": 0}
    check = robustness_check(case)
    out = bev_targets(case, stats, check)
    seen = set()
    dropped = {"non_vehicle": 0, "vis1": 0, "future_first": 0, "vis1_kept": 0}
    for t, f in enumerate(case["frames"]):
        for b in f["boxes"]:
            tok = b["instance"]
            if "vehicle" not in b["category"]:
                dropped["non_vehicle"] += 1
            elif b["visibility_level"] == 1 and tok not in seen:
                dropped["vis1"] += 1
            elif t >= case["receptive_field"] and tok not in seen:
                dropped["future_first"] += 1
            else:
                if b["visibility_level"] == 1:
                    dropped["vis1_kept"] += 1
                seen.add(tok)
    stats.update(dropped)
    return out, stats


def dump_case(case):
    """Compact JSON, one annotation a line."""
    c = lambda v: json.dumps(v, separators=(",", ":"))
    lines = ["{"]
    for k, v in case.items():
        if k != "frames":
            lines.append(f"{c(k)}:{c(v)},")
    lines.append('"frames":[')
    for i, f in enumerate(case["frames"]):
        lines.append('{"lidar_pose":' + c(f["lidar_pose"]) + ',"boxes":[')
        lines.append(",\n".join(c(b) for b in f["boxes"]))
        lines.append("]}" + ("," if i + 1 < len(case["frames"]) else ""))
    lines.append("]}")
    return "\n".join(lines) + "\n"


def generate(outdir):
    specs = [
        ("case0_long", 11, "long", 16, False),
        ("case1_short", 12, "short", 10, False),
        ("case2_long_quantised", 13, "long", 14, True),
        ("case3_short", 14, "short", 10, False),
    ]
    total = {}
    for name, seed, grid, n, quantised in specs:
        attempt = 0
        while True:
            case = random_case(name, seed * 1000 + attempt, grid, n, quantised)
            try:
                out, stats = case_stats(case)
                break
            except ValueError as e:
                print(f"{name}: attempt {attempt} rejected ({e})", file=sys.stderr)
                attempt += 1
        enc = encode(out)
        d = os.path.join(outdir, name)
        os.makedirs(d, exist_ok=True)
        case_out = dict(case)
        case_out["seed"] = seed * 1000 + attempt
        case_out["expected"] = {
            "frames": int(out["instance"].shape[0]),
            "rows": GRIDS[grid]["rows"],
            "cols": GRIDS[grid]["cols"],
            "num_instances": out["num_instances"],
            "foreground_pixels": int(enc["fg_instance"].size),
            "centerness_threshold": CTR_THRESHOLD,
            "instances_per_frame": [sorted(int(v) for v in np.unique(f) if v > 0)
                                    for f in out["instance"]],
        }
        with open(os.path.join(d, "input.json"), "w") as fh:
            fh.write(dump_case(case_out))
        for k, v in enc.items():
            np.save(os.path.join(d, k + ".npy"), v)
        size = sum(os.path.getsize(os.path.join(d, f)) for f in os.listdir(d))
        print(f"{name}: {size / 1024:.1f} KiB, {out['num_instances']} ids, "
              f"{enc['fg_instance'].size} fg px, ids/frame {case_out['expected']['instances_per_frame']}, "
              f"{stats}")
        for k, v in stats.items():
            total[k] = total.get(k, 0) + v
    print("total:", total)
    need = ["filled", "frozen", "moved", "outside", "future_undrawn", "overlap", "non_vehicle",
            "vis1", "future_first", "vis1_kept"]
    missing = [k for k in need if total.get(k, 0) == 0]
    if missing:
        raise SystemExit(f"golden cases do not exercise: {missing}")


def selftest():
    """Closed-form checks of the reference itself (mirrors a few hand tests of the Rust file)."""
    def box(tok, x, y, w, l, yaw=0.0, vis=4, cat="vehicle.car"):
        return {"instance": tok, "category": cat, "translation": [x, y, 0.0], "size": [w, l, 1.5],
                "rotation": yaw_quat(yaw), "visibility_level": vis}

    ident = {"translation": [0.0, 0.0, 0.0], "rotation": [1.0, 0.0, 0.0, 0.0]}
    case = {"grid": "long", "receptive_field": 3, "output_from": 1,
            "frames": [{"lidar_pose": ident, "boxes": [box("a", 9.5, 5.0, 2.0, 4.0)]}] * 7}
    out = bev_targets(case)
    m = out["instance"][0] == 1
    rr, cc = np.nonzero(m)
    assert (rr.min(), rr.max(), cc.min(), cc.max(), m.sum()) == (115, 122, 108, 111, 32)
    assert out["centerness"][0, 0, 118, 110] == 1.0
    case["frames"] = [{"lidar_pose": ident, "boxes": [box("a", -0.25, -0.25, 3.0, 6.0, math.pi / 4)]}] * 7
    out = bev_targets(case)
    m = out["instance"][0] == 1
    assert m.sum() == 77 and np.array_equal(m, m.T) and np.array_equal(m[:199, :199], m[198::-1, 198::-1])
    print("selftest ok")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--write", metavar="DIR", help="write the golden cases to DIR")
    ap.add_argument("--selftest", action="store_true")
    args = ap.parse_args()
    if args.selftest or not args.write:
        selftest()
    if args.write:
        generate(args.write)


if __name__ == "__main__":
    main()
