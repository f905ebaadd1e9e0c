#!/usr/bin/env python3
"""Check a bhu / Air-Co-Pred nuScenes-format dataset with the official nuscenes-devkit.

Usage:
    python3 reference/check_nuscenes.py DIR [--version v1.0-trainval]
    python3 reference/check_nuscenes.py --pil-golden    # Pillow BILINEAR golden rows for the Rust tests

Loads DIR with `nuscenes.nuscenes.NuScenes`, prints the table counts, and for each scene the
boxes that `get_sample_data` keeps (BoxVisibility.ANY) in each camera of the scene's first sample,
with their category and visibility token. Checks that every camera sample_data has an image file
of the size given in its record, that every sample has a LIDAR_TOP key frame, and that the
visibility tokens parse as integers (PowerBEV does `int(visibility_token)`). Exits 1 on any failure.

Needs: pip install nuscenes-devkit (brings Pillow, pyquaternion; it pins numpy<2 but also ran
with numpy 2.4 here).
"""

import argparse
import os
import sys


def pil_golden():
    """Pillow's BILINEAR resize of a 61x37 test pattern to 23x11, rows 0, 5, 10, as a Rust literal."""
    from PIL import Image

    img = Image.new("RGB", (61, 37))
    img.putdata([((7 * x + 3 * y) % 256, (x * y) % 256, (255 - 4 * x) % 256)
                 for y in range(37) for x in range(61)])
    out = img.resize((23, 11), Image.BILINEAR)
    import PIL
    rows = []
    for r in (0, 5, 10):
        vals = [v for x in range(23) for v in out.getpixel((x, r))]
        rows.append("    (%d, [%s])," % (r, ", ".join(str(v) for v in vals)))
    print("// Pillow %s: Image.resize((23, 11), BILINEAR) of the 61x37 pattern, rows 0, 5, 10." % PIL.__version__)
    print("[")
    print("\n".join(rows))
    print("]")


def detect_version(root):
    found = sorted(d for d in os.listdir(root) if os.path.isfile(os.path.join(root, d, "scene.json")))
    for pref in ("v1.0-trainval", "v1.0-mini"):
        if pref in found:
            return pref
    if not found:
        raise SystemExit("no version folder with scene.json under %s" % root)
    return found[0]


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", nargs="?")
    ap.add_argument("--version", default=None)
    ap.add_argument("--pil-golden", action="store_true")
    args = ap.parse_args()
    if args.pil_golden:
        pil_golden()
        return 0
    if not args.dir:
        ap.error("DIR is required")

    from nuscenes.nuscenes import NuScenes
    from nuscenes.utils.geometry_utils import BoxVisibility
    from PIL import Image

    root = args.dir
    version = args.version or detect_version(root)
    nusc = NuScenes(version=version, dataroot=root, verbose=False)
    failures = []

    print("version %s at %s" % (version, root))
    for table in nusc.table_names:
        print("  %-18s %6d" % (table, len(getattr(nusc, table))))
    n_key = sum(1 for sd in nusc.sample_data if sd["is_key_frame"])
    print("scenes %d, samples %d, sample_data %d (key frames %d), annotations %d"
          % (len(nusc.scene), len(nusc.sample), len(nusc.sample_data), n_key, len(nusc.sample_annotation)))

    cameras = sorted({s["channel"] for s in nusc.sensor if s["modality"] == "camera"})
    print("camera channels: %s" % ", ".join(cameras))

    for scene in sorted(nusc.scene, key=lambda s: s["name"]):
        sample = nusc.get("sample", scene["first_sample_token"])
        log = nusc.get("log", scene["log_token"])
        print("%s (%s, %d samples, map %s): first sample %s, %d annotations"
              % (scene["name"], log["location"], scene["nbr_samples"], log["map_token"][:8],
                 sample["token"][:8], len(sample["anns"])))
        for ch in cameras:
            if ch not in sample["data"]:
                failures.append("sample %s has no %s" % (sample["token"], ch))
                continue
            _, boxes, _ = nusc.get_sample_data(sample["data"][ch], box_vis_level=BoxVisibility.ANY)
            desc = ", ".join("%s/v%s" % (b.name, nusc.get("sample_annotation", b.token)["visibility_token"])
                             for b in boxes)
            print("  %-8s %d boxes: %s" % (ch, len(boxes), desc))

    for sample in nusc.sample:
        if "LIDAR_TOP" not in sample["data"]:
            failures.append("sample %s has no LIDAR_TOP key frame" % sample["token"])
        for ch in cameras:
            if ch not in sample["data"]:
                failures.append("sample %s has no %s key frame" % (sample["token"], ch))

    n_images = 0
    for sd in nusc.sample_data:
        if sd["sensor_modality"] != "camera":
            continue
        path = os.path.join(root, sd["filename"])
        if not os.path.isfile(path):
            failures.append("missing image %s" % path)
            continue
        with Image.open(path) as im:
            if im.size != (sd["width"], sd["height"]):
                failures.append("%s is %dx%d, sample_data says %dx%d"
                                % (path, im.size[0], im.size[1], sd["width"], sd["height"]))
        n_images += 1
    print("checked %d images" % n_images)

    for ann in nusc.sample_annotation:
        try:
            if not 1 <= int(ann["visibility_token"]) <= 4:
                raise ValueError
        except ValueError:
            failures.append("annotation %s: visibility_token %r is not 1..4" % (ann["token"], ann["visibility_token"]))

    for m in nusc.map:
        if not os.path.isfile(os.path.join(root, m["filename"])):
            failures.append("missing map %s" % m["filename"])

    if failures:
        print("FAILED: %d problem(s)" % len(failures))
        for f in failures[:50]:
            print("  " + f)
        return 1
    print("OK")
    return 0


if __name__ == "__main__":
    sys.exit(main())
