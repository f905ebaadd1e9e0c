#!/usr/bin/env python3
"""Python peer of bhu's sequence loader: PowerBEV's per-step input loading.

  python3 reference/loader_bench.py DIR --sequences N [--tables json|devkit]
  python3 reference/loader_bench.py DIR --check FILE_PREFIX [--tables json|devkit]
  python3 reference/loader_bench.py DIR --sequences N --stages   # + per-image stage medians

What one sequence costs (PowerBEV `powerbev/data.py`, `FuturePredictionDataset.__getitem__`
calling `get_input_data` for each of its T = 7 samples; no cache between sequences, as there):
for each sample, for each camera channel:

  image       PIL.Image.open, resize((480, 270), BILINEAR), crop((0, 46, 480, 270)) (PowerBEV's
              `resize_and_crop_image` with RESIZE_SCALE 0.3, TOP_CROP 46, FINAL_DIM (224, 480) on
              1600x900 originals), then torchvision's ToTensor + Normalize(ImageNet mean, std) done
              in NumPy with the same float32 operations: HWC uint8 -> CHW float32 / 255, then
              (x - mean_c) / std_c;
  intrinsics  `update_intrinsics`: fx, cx scaled by 0.3 and cx -= left crop; fy, cy scaled by 0.3
              and cy -= top crop;
  extrinsics  camera -> flat lidar ego frame as PowerBEV builds it with pyquaternion and NumPy:
              lidar_to_world (lidar ego pose with its yaw only), world_to_car_egopose (camera's
              ego pose inverted), car_egopose_to_sensor = inv(calibrated sensor), sensor_to_lidar =
              inv(car_egopose_to_sensor @ world_to_car_egopose @ lidar_to_world);

then the per-sample tensors are stacked to [T, N, 3, H, W] (PowerBEV's torch.cat).  PowerBEV keeps
intrinsics / extrinsics as float32 torch tensors; here they are computed in float64 and the float32
copies PowerBEV would hold are made too (the check compares the float64 values).

Tables: `--tables json` (default) reads the nuScenes JSON tables with `json` and indexes them by
token (what the devkit's `NuScenes.get` does); `--tables devkit` uses nuscenes-devkit's `NuScenes`
and its `get`.  Either way the open time (and, for the devkit, its import time) is reported apart
and is not part of the per-sequence rate.

Sequences: scenes in name order, samples in `first_sample_token` / `next` order, every run of 7
consecutive samples of one scene (stride 1), cameras = the `camera` sensors in natural order, i.e.
the same sequences, files and order as bhu's `Dataset::sequences(Split::All, 7, 1)` (PowerBEV sorts
scenes by scene token; with one scene, or per scene, the order is the same).

Output: one JSON line with sequences/s, like `cargo run --example load_sequences`.

`--check PREFIX` loads the first sequence and compares it with the `.npy` dump written by
`load_sequences DIR --dump PREFIX`: intrinsics and extrinsics (float64, tolerance 1e-6), the
normalised images (max / mean abs diff, reported: the JPEG decoders differ) and, to separate the
decoder from the resampler, Pillow's resize + crop applied to bhu's own decode of frame 0 /
camera 0 (expected: identical bytes).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time

import numpy as np
from PIL import Image
from pyquaternion import Quaternion

LENGTH = 7
# PowerBEV / Air-Co-Pred image setting (cfg.IMAGE): 1600x900 originals.
ORIGINAL_WH = (1600, 900)
RESIZE_SCALE = 0.3
TOP_CROP = 46
FINAL_HW = (224, 480)
MEAN = np.array([0.485, 0.456, 0.406], dtype=np.float32).reshape(3, 1, 1)
STD = np.array([0.229, 0.224, 0.225], dtype=np.float32).reshape(3, 1, 1)


def resizing_and_cropping_parameters():
    """PowerBEV's `get_resizing_and_cropping_parameters`."""
    ow, oh = ORIGINAL_WH
    fh, fw = FINAL_HW
    resize_dims = (int(ow * RESIZE_SCALE), int(oh * RESIZE_SCALE))
    crop_w = int(max(0, (resize_dims[0] - fw) / 2))
    return {
        "scale_width": RESIZE_SCALE,
        "scale_height": RESIZE_SCALE,
        "resize_dims": resize_dims,
        "crop": (crop_w, TOP_CROP, crop_w + fw, TOP_CROP + fh),
    }


AUG = resizing_and_cropping_parameters()


def natural_key(s):
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", s)]


# ---------------------------------------------------------------------------------------------
# Tables


class JsonTables:
    """The nuScenes tables read with `json`, indexed by token; `get` as the devkit's, and
    `sample['data'][channel]` = the key-frame sample_data token, as the devkit fills it."""

    NAMES = ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor")

    def __init__(self, root):
        self.dataroot = root
        version = find_version(root)
        d = os.path.join(root, version)
        self.version = version
        self.tables = {}
        self.index = {}
        for name in self.NAMES:
            with open(os.path.join(d, name + ".json")) as f:
                rows = json.load(f)
            self.tables[name] = rows
            self.index[name] = {r["token"]: r for r in rows}
        self.sample = self.tables["sample"]
        self.scene = self.tables["scene"]
        self.sensor = self.tables["sensor"]
        for s in self.sample:
            s["data"] = {}
        for sd in self.tables["sample_data"]:
            if not sd["is_key_frame"]:
                continue
            cs = self.index["calibrated_sensor"][sd["calibrated_sensor_token"]]
            ch = self.index["sensor"][cs["sensor_token"]]["channel"]
            self.index["sample"][sd["sample_token"]]["data"][ch] = sd["token"]

    def get(self, table, token):
        return self.index[table][token]


def find_version(root):
    subs = sorted(
        (e for e in os.listdir(root) if os.path.isfile(os.path.join(root, e, "scene.json"))),
        key=natural_key,
    )
    for pref in ("v1.0-trainval", "v1.0-mini"):
        if pref in subs:
            return pref
    if not subs:
        sys.exit(f"{root}: no version folder with scene.json")
    return subs[0]


def open_tables(root, kind):
    """Returns (tables, import_s, open_s)."""
    if kind == "json":
        t = time.perf_counter()
        nusc = JsonTables(root)
        return nusc, 0.0, time.perf_counter() - t
    t = time.perf_counter()
    from nuscenes.nuscenes import NuScenes

    t1 = time.perf_counter()
    nusc = NuScenes(version=find_version(root), dataroot=root, verbose=False)
    return nusc, t1 - t, time.perf_counter() - t1


def camera_channels(nusc):
    return sorted((s["channel"] for s in nusc.sensor if s["modality"] == "camera"), key=natural_key)


def sequences(nusc, length=LENGTH, stride=1):
    """Every run of `length` consecutive samples within one scene, scenes in name order."""
    out = []
    for scene in sorted(nusc.scene, key=lambda s: s["name"]):
        toks = []
        tok = scene["first_sample_token"]
        while tok:
            toks.append(tok)
            tok = nusc.get("sample", tok)["next"]
        for start in range(0, len(toks) - length + 1, stride):
            out.append(toks[start : start + length])
    return out


# ---------------------------------------------------------------------------------------------
# PowerBEV's get_input_data, NumPy in place of torch


def resize_and_crop_image(img, resize_dims, crop):
    img = img.resize(resize_dims, resample=Image.BILINEAR)
    return img.crop(crop)


def normalise_image(img):
    """torchvision ToTensor + Normalize(mean, std), float32 throughout."""
    a = np.asarray(img)  # H, W, 3 uint8
    x = np.ascontiguousarray(a.transpose(2, 0, 1)).astype(np.float32) / np.float32(255.0)
    return (x - MEAN) / STD


def update_intrinsics(k, top_crop, left_crop, scale_width, scale_height):
    k = k.copy()
    k[0, 0] *= scale_width
    k[0, 2] *= scale_width
    k[1, 1] *= scale_height
    k[1, 2] *= scale_height
    k[0, 2] -= left_crop
    k[1, 2] -= top_crop
    return k


def get_input_data(nusc, rec, cameras, keep_u8=None):
    images, intrinsics, extrinsics = [], [], []
    lidar_sample = nusc.get("sample_data", rec["data"]["LIDAR_TOP"])
    lidar_pose = nusc.get("ego_pose", lidar_sample["ego_pose_token"])
    yaw = Quaternion(lidar_pose["rotation"]).yaw_pitch_roll[0]
    lidar_rotation = Quaternion(scalar=np.cos(yaw / 2), vector=[0, 0, np.sin(yaw / 2)])
    lidar_translation = np.array(lidar_pose["translation"])[:, None]
    lidar_to_world = np.vstack(
        [np.hstack((lidar_rotation.rotation_matrix, lidar_translation)), np.array([0, 0, 0, 1])]
    )
    for cam in cameras:
        camera_sample = nusc.get("sample_data", rec["data"][cam])
        car_egopose = nusc.get("ego_pose", camera_sample["ego_pose_token"])
        egopose_rotation = Quaternion(car_egopose["rotation"]).inverse
        egopose_translation = -np.array(car_egopose["translation"])[:, None]
        world_to_car_egopose = np.vstack(
            [
                np.hstack(
                    (
                        egopose_rotation.rotation_matrix,
                        egopose_rotation.rotation_matrix @ egopose_translation,
                    )
                ),
                np.array([0, 0, 0, 1]),
            ]
        )
        sensor_sample = nusc.get("calibrated_sensor", camera_sample["calibrated_sensor_token"])
        intrinsic = np.array(sensor_sample["camera_intrinsic"], dtype=np.float64)
        sensor_rotation = Quaternion(sensor_sample["rotation"])
        sensor_translation = np.array(sensor_sample["translation"])[:, None]
        car_egopose_to_sensor = np.vstack(
            [np.hstack((sensor_rotation.rotation_matrix, sensor_translation)), np.array([0, 0, 0, 1])]
        )
        car_egopose_to_sensor = np.linalg.inv(car_egopose_to_sensor)
        lidar_to_sensor = car_egopose_to_sensor @ world_to_car_egopose @ lidar_to_world
        sensor_to_lidar = np.linalg.inv(lidar_to_sensor)

        img = Image.open(os.path.join(nusc.dataroot, camera_sample["filename"]))
        img = resize_and_crop_image(img, resize_dims=AUG["resize_dims"], crop=AUG["crop"])
        if keep_u8 is not None:
            keep_u8.append(np.asarray(img).transpose(2, 0, 1).copy())
        normalised_img = normalise_image(img)
        intrinsic = update_intrinsics(
            intrinsic,
            AUG["crop"][1],
            AUG["crop"][0],
            scale_width=AUG["scale_width"],
            scale_height=AUG["scale_height"],
        )
        images.append(normalised_img)
        intrinsics.append(intrinsic)
        extrinsics.append(sensor_to_lidar)
    return np.stack(images), np.stack(intrinsics), np.stack(extrinsics)


def load_sequence(nusc, tokens, cameras, keep_u8=None):
    """[T, N, 3, H, W] float32 images, [T, N, 3, 3] / [T, N, 4, 4] float64 matrices, and the
    float32 copies of the matrices that PowerBEV's tensors hold."""
    ims, ks, es = [], [], []
    for tok in tokens:
        i, k, e = get_input_data(nusc, nusc.get("sample", tok), cameras, keep_u8)
        ims.append(i)
        ks.append(k)
        es.append(e)
    images, k, e = np.stack(ims), np.stack(ks), np.stack(es)
    return images, k, e, k.astype(np.float32), e.astype(np.float32)


# ---------------------------------------------------------------------------------------------


def bench(args):
    nusc, import_s, open_s = open_tables(args.dir, args.tables)
    cams = camera_channels(nusc)
    seqs = sequences(nusc)
    n = len(seqs) if args.sequences is None else args.sequences
    if n > len(seqs):
        print(f"note: {n} sequences asked, the dataset has {len(seqs)}; loading {len(seqs)}",
              file=sys.stderr)
    seqs = seqs[:n]
    t = time.perf_counter()
    checksum = 0.0
    sz = 3 * FINAL_HW[0] * FINAL_HW[1]
    for toks in seqs:
        images, k, e, _, _ = load_sequence(nusc, toks, cams)
        checksum += float(images.reshape(-1)[::sz].astype(np.float64).sum()) + k[0, 0, 0, 0] + e[0, 0, 0, 3]
    load_s = time.perf_counter() - t
    count = len(seqs)
    out = {
        "impl": "python-powerbev",
        "tables": args.tables,
        "dataset": args.dir,
        "sequences": count,
        "frames": LENGTH,
        "cameras": len(cams),
        "image_hw": list(FINAL_HW),
        "threads": 1,
        "cache_capacity": 0,
        "images_decoded": count * LENGTH * len(cams),
        "import_s": import_s,
        "open_s": open_s,
        "load_s": load_s,
        "sequences_per_s": count / load_s if load_s > 0 else 0.0,
        "ms_per_sequence": 1e3 * load_s / count if count else 0.0,
        "checksum": checksum,
        "pillow": Image.__version__,
    }
    if args.stages and seqs:
        out["stages_ms"] = stage_times(nusc, seqs[0], cams)
    print(json.dumps(out, sort_keys=True))


def stage_times(nusc, toks, cams):
    """Median per-image ms of each stage over the images of one sequence: Image.open (header),
    decode (img.load(), which resize would trigger), resize, crop, normalise."""
    t = {k: [] for k in ("open", "decode", "resize", "crop", "normalise")}
    for tok in toks:
        rec = nusc.get("sample", tok)
        for cam in cams:
            sd = nusc.get("sample_data", rec["data"][cam])
            c0 = time.perf_counter()
            img = Image.open(os.path.join(nusc.dataroot, sd["filename"]))
            c1 = time.perf_counter()
            img.load()
            c2 = time.perf_counter()
            img = img.resize(AUG["resize_dims"], resample=Image.BILINEAR)
            c3 = time.perf_counter()
            img = img.crop(AUG["crop"])
            c4 = time.perf_counter()
            normalise_image(img)
            c5 = time.perf_counter()
            for k, a, b in zip(t, (c0, c1, c2, c3, c4), (c1, c2, c3, c4, c5)):
                t[k].append((b - a) * 1e3)
    out = {k: float(np.median(v)) for k, v in t.items()}
    out["images"] = len(t["open"])
    return out


def check(args):
    prefix = args.check
    nusc, _, _ = open_tables(args.dir, args.tables)
    cams = camera_channels(nusc)
    toks = sequences(nusc)[0]
    with open(prefix + "_meta.json") as f:
        meta = json.load(f)
    rep = {"sample_tokens_equal": meta["sample_tokens"] == toks, "channels_equal": meta["channels"] == cams}
    u8 = []
    images, k, e, k32, e32 = load_sequence(nusc, toks, cams, keep_u8=u8)
    u8 = np.stack(u8).reshape(images.shape)
    r_img = np.load(prefix + "_images.npy")
    r_u8 = np.load(prefix + "_images_u8.npy")
    r_k = np.load(prefix + "_intrinsics.npy")
    r_e = np.load(prefix + "_extrinsics.npy")
    ok = rep["sample_tokens_equal"] and rep["channels_equal"]
    for name, a, b, a32 in (("intrinsics", k, r_k, k32), ("extrinsics", e, r_e, e32)):
        if a.shape != b.shape:
            rep[name] = {"shape": [list(a.shape), list(b.shape)], "ok": False}
            ok = False
            continue
        d = float(np.abs(a - b).max())
        d32 = float(np.abs(a32.astype(np.float64) - b).max())
        rep[name] = {"shape": list(a.shape), "max_abs_diff_f64": d, "ok_1e-6": d <= 1e-6,
                     "max_abs_diff_powerbev_f32_vs_bhu_f64": d32}
        ok = ok and d <= 1e-6
    if images.shape != r_img.shape:
        rep["images"] = {"shape": [list(images.shape), list(r_img.shape)]}
        ok = False
    else:
        d = np.abs(images.astype(np.float64) - r_img.astype(np.float64))
        du = np.abs(u8.astype(np.int16) - r_u8.astype(np.int16))
        # The same uint8 bytes normalised by each side: the normalisation itself.
        same = np.abs(normalise_image_chw(r_u8) - r_img)
        rep["images"] = {
            "shape": list(images.shape),
            "normalised_max_abs_diff": float(d.max()),
            "normalised_mean_abs_diff": float(d.mean()),
            "u8_max_abs_diff": int(du.max()),
            "u8_mean_abs_diff": float(du.mean()),
            "u8_fraction_differing": float((du > 0).mean()),
            "u8_diff_histogram": {str(v): int((du == v).sum()) for v in range(int(du.max()) + 1)},
            "normalisation_of_bhu_u8_max_abs_diff": float(same.max()),
        }
    # Decoder vs resampler: Pillow resize + crop of bhu's own decode of frame 0, camera 0.
    dec = np.load(prefix + "_decoded0.npy")
    pil_dec = np.asarray(Image.open(os.path.join(nusc.dataroot, meta["files"][0])).convert("RGB"))
    pil_on_bhu = np.asarray(resize_and_crop_image(Image.fromarray(dec), AUG["resize_dims"], AUG["crop"]))
    dd = np.abs(pil_dec.astype(np.int16) - dec.astype(np.int16))
    rr = np.abs(pil_on_bhu.transpose(2, 0, 1).astype(np.int16) - r_u8[0, 0].astype(np.int16))
    rep["frame0_camera0"] = {
        "file": meta["files"][0],
        "decode_libjpeg_vs_image_crate_max_abs_diff": int(dd.max()),
        "decode_mean_abs_diff": float(dd.mean()),
        "decode_fraction_differing": float((dd > 0).mean()),
        "pillow_resize_crop_of_bhu_decode_vs_bhu_max_abs_diff": int(rr.max()),
    }
    ok = ok and int(rr.max()) == 0
    rep["ok"] = bool(ok)
    print(json.dumps(rep, indent=1))
    return 0 if ok else 1


def normalise_image_chw(u8):
    x = u8.astype(np.float32) / np.float32(255.0)
    return (x - MEAN) / STD


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dir")
    ap.add_argument("--sequences", type=int, default=None)
    ap.add_argument("--tables", choices=("json", "devkit"), default="json")
    ap.add_argument("--check", metavar="FILE_PREFIX", default=None)
    ap.add_argument("--stages", action="store_true", help="add per-image stage medians (ms)")
    args = ap.parse_args()
    if args.check:
        return check(args)
    bench(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
