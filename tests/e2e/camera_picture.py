#!/usr/bin/env python3
"""vedet-run --picture: the 3D boxes projected into the six camera images (2x3 mosaic) beside
the bird's-eye view. Checks the projection independently of the C++ code: the ground-truth
boxes of a synthetic frame are projected here from models/synthetic/rig.json (the reference's
intrinsics as used: resize, then crop), and the pixels the picture changed where only the
ground truth is drawn must lie on those projected edges and cover them. Also images at the
rig's original size (resized and cropped by vedet-run), and the bad inputs: one line on
stderr naming the file, exit status 1 (2 for bad usage). Run with /usr/bin/python3."""
import argparse
import json
import math
import os
import subprocess
import sys

import cv2
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
SYN = os.path.join(ROOT, "models", "synthetic")
sys.path.insert(0, os.path.join(ROOT, "tests", "reference"))
import vedet_ref as ref  # noqa: E402
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import tool_check  # noqa: E402
sys.path.insert(0, SYN)
import layout  # noqa: E402

RIG = os.path.join(SYN, "rig.json")
GT = os.path.join(SYN, "val", "gt.json")
FRAME = "syn0001000"
# The picture's layout (tools/camera_picture.cc): tiles 480 px wide for inputs narrower than
# that, 3 px between tiles, driver's view order, the bird's-eye view square on the right.
TILE_W, GAP = 480, 3
ORDER = ["CAM_FRONT_LEFT", "CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_LEFT", "CAM_BACK", "CAM_BACK_RIGHT"]
NEAR = 0.1
EDGES = [(0, 2), (2, 6), (6, 4), (4, 0), (0, 1), (2, 3), (4, 5), (6, 7), (1, 3), (3, 7), (7, 5), (5, 1),
         (1, 7), (3, 5)]  # 12 box edges and the front-face cross

failures = []


def fail(msg):
    print("FAIL", msg)
    failures.append(msg)


def run(exe, args, timeout=300):
    return subprocess.run([exe] + args, capture_output=True, text=True, timeout=timeout)


def check_error(name, exe, args, want_rc, needles):
    tool_check.check_error(failures, name, exe, args, want_rc, needles)


def corners(d):
    """8 corners (lidar frame), index = 4*top + 2*left + front; l along the heading."""
    w, l, h = d["size"]
    c, s = math.cos(d["yaw"]), math.sin(d["yaw"])
    x, y, z = d["center"]
    out = []
    for i in range(8):
        a = 0.5 * l if i & 1 else -0.5 * l
        b = 0.5 * w if i & 2 else -0.5 * w
        out.append([x + c * a - s * b, y + s * a + c * b, z + (h if i & 4 else 0.0)])
    return np.array(out)


def expected_segments(rig, cam, gt, tile_h, in_h, in_w):
    """Projected GT edges of camera `cam` in tile pixels: (a, b, fully_in_front) per edge."""
    K, E = rig.K[cam], rig.E[cam]
    lidar2cam = np.linalg.inv(E)
    sx, sy = TILE_W / in_w, tile_h / in_h
    segs = []
    for d in gt:
        P = corners(d) @ lidar2cam[:3, :3].T + lidar2cam[:3, 3]
        for i, j in EDGES:
            a, b = P[i].copy(), P[j].copy()
            if a[2] < NEAR and b[2] < NEAR:
                continue
            full = a[2] >= NEAR and b[2] >= NEAR
            if a[2] < NEAR:
                a = a + (b - a) * (NEAR - a[2]) / (b[2] - a[2])
            if b[2] < NEAR:
                b = b + (a - b) * (NEAR - b[2]) / (a[2] - b[2])
            pa, pb = K @ a, K @ b
            pa, pb = pa[:2] / pa[2], pb[:2] / pb[2]
            to_tile = lambda p: np.array([(p[0] + 0.5) * sx - 0.5, (p[1] + 0.5) * sy - 0.5])
            segs.append((to_tile(pa), to_tile(pb), full))
    return segs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vedet-run", required=True)
    ap.add_argument("--work", required=True)
    a = ap.parse_args()
    exe, w = a.vedet_run, a.work
    os.makedirs(w, exist_ok=True)
    rig = ref.Rig(RIG)
    in_h, in_w = rig.input_size
    orig_h, orig_w = rig.original_size
    tile_h = int(round(in_h * TILE_W / in_w))

    # The seed-1000 camera images, the ones the validation features come from.
    r = subprocess.run([sys.executable, os.path.join(SYN, "generate.py"), "--seed", "1000", "--png",
                        os.path.join(w, "cams")], capture_output=True, text=True, check=True)
    images = [line for line in r.stdout.splitlines() if line.endswith(".png")]
    if [os.path.basename(p)[:-4] for p in images] != rig.names:
        fail(f"generate.py --png printed {images}, not the rig's cameras in order")
        return 1

    base = ["--checkpoint", os.path.join(SYN, "checkpoint.pth"),
            "--config", os.path.join(SYN, "vedet_synthetic.json"), "--rig", RIG,
            "--features", os.path.join(SYN, "val", "features", FRAME + ".npy")] + \
        layout.past_args(os.path.join(SYN, "val", "features", FRAME + ".npy")) + [
            "--out", os.path.join(w, "dets.json")]
    gt_args = ["--gt", GT, "--frame", FRAME]

    def picture(name, imgs=images, extra=()):
        path = os.path.join(w, name)
        if os.path.exists(path):
            os.remove(path)
        r = run(exe, base + ["--picture", path, "--camera-images"] + list(imgs) + list(extra))
        if r.returncode != 0:
            fail(f"{name}: exit {r.returncode}: {r.stderr.strip()}")
            return None
        im = cv2.imread(path)
        if im is None:
            fail(f"{name}: no PNG written")
        return im

    full = picture("picture.png", extra=gt_args)
    gt_only = picture("gt_only.png", extra=gt_args + ["--min-score", "2"])
    nothing = picture("nothing.png", extra=["--min-score", "2"])
    if full is None or gt_only is None or nothing is None:
        return 1

    mosaic_w, mosaic_h = 3 * TILE_W + 4 * GAP, 2 * tile_h + 3 * GAP
    side = max(mosaic_h + 26 * 3, 640)
    want = (side, mosaic_w + side, 3)
    print(f"picture {full.shape[1]}x{full.shape[0]}, expected {want[1]}x{want[0]}")
    if full.shape != want or gt_only.shape != want or nothing.shape != want:
        fail(f"picture size {full.shape}, expected {want}")
        return 1
    if np.array_equal(full, gt_only):
        fail("the detections (score >= 0.3) changed nothing in the picture")

    # Where only the ground truth is drawn: the changed pixels of each tile against the
    # picture with nothing drawn must lie on the edges projected here, and cover them.
    gt = next(f for f in json.load(open(GT))["frames"] if f["id"] == FRAME)["detections"]
    diff = np.abs(gt_only.astype(np.int32) - nothing.astype(np.int32)).max(2) > 40
    checked_edges, covered_edges, stray, changed = 0, 0, 0, 0
    for t, name in enumerate(ORDER):
        cam = rig.names.index(name)
        x0, y0 = GAP + (t % 3) * (TILE_W + GAP), GAP + (t // 3) * (tile_h + GAP)
        d = diff[y0:y0 + tile_h, x0:x0 + TILE_W]
        segs = expected_segments(rig, cam, gt, tile_h, in_h, in_w)
        mask = np.zeros((tile_h, TILE_W), np.uint8)
        for pa, pb, _ in segs:
            pts = np.clip(np.stack([pa, pb]), -1e5, 1e5)
            cv2.line(mask, tuple(int(round(v * 16)) for v in pts[0]),
                     tuple(int(round(v * 16)) for v in pts[1]), 255, 7, cv2.LINE_8, 4)
        changed += int(d.sum())
        stray += int((d & (mask == 0)).sum())
        near = np.zeros_like(d)
        for dy in range(-2, 3):
            for dx in range(-2, 3):
                near |= np.roll(np.roll(d, dy, 0), dx, 1)
        for pa, pb, full_edge in segs:
            length = np.linalg.norm(pb - pa)
            if not full_edge or length < 25:
                continue
            ts = np.linspace(0.15, 0.85, 15)
            pts = pa[None] + (pb - pa)[None] * ts[:, None]
            inside = (pts[:, 0] >= 3) & (pts[:, 0] < TILE_W - 3) & (pts[:, 1] >= 3) & (pts[:, 1] < tile_h - 3)
            # the camera name's corner is drawn over the boxes
            inside &= ~((pts[:, 0] < 170) & (pts[:, 1] < 26))
            if inside.sum() < 8:
                continue
            pts = pts[inside]
            hit = near[np.round(pts[:, 1]).astype(int), np.round(pts[:, 0]).astype(int)]
            checked_edges += 1
            covered_edges += hit.mean() >= 0.5
    print(f"ground truth only: {changed} changed tile pixels, {stray} off the projected edges; "
          f"{covered_edges}/{checked_edges} projected edges covered")
    if changed < 500:
        fail(f"the ground truth changed only {changed} tile pixels")
    if stray > 0.02 * changed:
        fail(f"{stray} of {changed} changed tile pixels are not on a projected ground-truth edge")
    if checked_edges < 30 or covered_edges < 0.95 * checked_edges:
        fail(f"only {covered_edges} of {checked_edges} projected ground-truth edges are drawn")

    # Images at the rig's original size: vedet-run resizes (scale) and crops (crop_top rows at
    # the top, centred horizontally) them to the input. Built here so that the crop removes
    # exactly the red band added on top: the tiles must then show the input images again.
    s, crop_top, crop_left, _, _ = ref.resize_crop(rig.original_size, rig.input_size)
    band = int(round(crop_top / s))
    if crop_left != 0 or band * s != crop_top:
        fail(f"unexpected rig layout for this check (crop_left {crop_left}, crop_top {crop_top})")
        return 1
    originals = []
    for p in images:
        im = cv2.imread(p)
        up = cv2.resize(im, (orig_w, orig_h - band), interpolation=cv2.INTER_LINEAR)
        red = np.zeros((band, orig_w, 3), np.uint8)
        red[..., 2] = 255
        o = os.path.join(w, "original_" + os.path.basename(p))
        cv2.imwrite(o, np.concatenate([red, up], 0))
        originals.append(o)
    from_original = picture("from_original.png", imgs=originals, extra=["--min-score", "2"])
    if from_original is not None:
        worst_mean, worst_top = 0.0, 0.0
        for t in range(6):
            x0, y0 = GAP + (t % 3) * (TILE_W + GAP), GAP + (t // 3) * (tile_h + GAP)
            dd = np.abs(from_original[y0:y0 + tile_h, x0:x0 + TILE_W].astype(np.int32) -
                        nothing[y0:y0 + tile_h, x0:x0 + TILE_W].astype(np.int32))
            worst_mean = max(worst_mean, float(dd.mean()))
            worst_top = max(worst_top, float(dd[:6, 200:].mean()))
        print(f"original-size images: tiles differ from the input-size ones by {worst_mean:.2f} "
              f"on average, {worst_top:.2f} in the top rows")
        if worst_mean > 6 or worst_top > 15:
            fail("original-size images are not resized and cropped as the network's input")

    # --gt is honoured by --bev too.
    bev_gt, bev_none = os.path.join(w, "bev_gt.png"), os.path.join(w, "bev_none.png")
    r1 = run(exe, base + ["--bev", bev_gt, "--min-score", "2"] + gt_args)
    r2 = run(exe, base + ["--bev", bev_none, "--min-score", "2"])
    if r1.returncode or r2.returncode:
        fail(f"--bev with --gt: exit {r1.returncode} / {r2.returncode}: {r1.stderr.strip()}")
    else:
        b1, b2 = cv2.imread(bev_gt), cv2.imread(bev_none)
        n = int((np.abs(b1.astype(np.int32) - b2.astype(np.int32)).max(2) > 40).sum())
        print(f"--bev --gt: {n} pixels changed by the ground truth")
        if n < 500:
            fail("--bev does not draw the ground truth")

    # Bad inputs.
    pic = ["--picture", os.path.join(w, "bad.png")]
    check_error("five images for six cameras", exe, base + pic + ["--camera-images"] + images[:5], 1,
                ["--camera-images", "5", "6 cameras"])
    small = os.path.join(w, "small.png")
    cv2.imwrite(small, np.zeros((50, 100, 3), np.uint8))
    check_error("image of the wrong size", exe, base + pic + ["--camera-images"] + images[:5] + [small], 1,
                [small, "image is 100x50", f"{orig_w}x{orig_h}", f"{in_w}x{in_h}"])
    text = os.path.join(w, "not_an_image.png")
    with open(text, "w") as f:
        f.write("not a picture\n")
    check_error("unreadable image", exe, base + pic + ["--camera-images", text] + images[1:], 1, [text])
    missing = os.path.join(w, "no_such_image.png")
    check_error("missing image", exe, base + pic + ["--camera-images"] + images[:3] + [missing] + images[4:],
                1, [missing])
    cams = ["--camera-images"] + images
    check_error("unknown --frame", exe, base + pic + cams + ["--gt", GT, "--frame", "syn9999999"], 1,
                [GT, "syn9999999"])
    two = os.path.join(w, "gt_two_frames.json")
    with open(two, "w") as f:
        json.dump({"frames": json.load(open(GT))["frames"][:2]}, f)
    check_error("two gt frames without --frame", exe, base + pic + cams + ["--gt", two], 1,
                [two, "has 2 frames", "--frame"])
    check_error("--picture without --camera-images", exe, base + pic, 2, ["--camera-images"])
    check_error("--camera-images without --picture", exe, base + cams, 2, ["--picture"])
    check_error("--frame without --gt", exe, base + pic + cams + ["--frame", FRAME], 2, ["--gt"])
    check_error("--gt without a picture", exe, base + ["--gt", GT, "--frame", FRAME], 2, ["--gt"])

    if failures:
        print(f"{len(failures)} failure(s)")
        return 1
    print("camera picture: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
