#!/usr/bin/python3
"""A 2-frame model from camera images as a stream (vedet-run --manifest --stream), against the
same frames run one by one with the past frame named explicitly.

The released 2-frame configuration with a small VoVNet (V-19-slim-eSE) and random weights in
the released key layout (tests/e2e/images.py make_random_case) on a random rig, converted with
--calib-images. Two scenes of camera frames at 12 Hz (random smooth images per frame), each
frame with its timestamp and poses, in one manifest; vedet-run --stream runs them in one
process (the session keeps the frames' feature tokens in its ring). For every frame the past
frame is computed here from the released pipeline's rule, written independently of the runtime
(LoadMultiViewImageFromMultiSweepsFiles, test mode, sweep_range [3, 27]: sweep
3 + int((min(27, n) - 3) / 2) of the n earlier frames, at most n - 1, i.e. that many plus one
frames back; the scene's first frame pairs with itself, 1.245 s earlier), and vedet-run
--images-dir --prev-images-dir --motion runs the pair. The poses of the first scene are pure
translations by multiples of 1/8 m, so the explicit motion is computed exactly and the
detections must be equal byte for byte; the second scene turns (yaw), where the motion computed
here differs from the runtime's in the last bits, so its detections must match within 1e-3 m
and 1e-3 in score. A scene with more frames than the ring holds (sweep 15: 17 slots) checks
the ring's wrap-around.

    stream.py --bin BUILD/bin --work DIR
Run with Debian's /usr/bin/python3 (torch, OpenCV)."""
import argparse
import json
import math
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(ROOT, "tests", "reference"))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

import images as img  # noqa: E402
import vedet_ref as ref  # noqa: E402


def run(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        sys.stderr.write(p.stdout + p.stderr)
        raise SystemExit(f"stream: failed ({p.returncode}): {' '.join(cmd)}")
    return p.stdout


def past_sweep(n, lo=3, hi=27):
    """The released pipeline's sweep index among n earlier frames; None when there is none."""
    if n == 0:
        return None
    return max(0, min(n - 1, lo + int((min(hi, n) - lo) / 2)))


def quat_yaw(yaw):
    return [math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]


def pose_matrix(q, t):
    w, x, y, z = q
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    m = np.eye(4)
    m[:3, :3] = r
    m[:3, 3] = t
    return m


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--scene-frames", type=int, nargs=2, default=[30, 6])
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    config, rig_path, checkpoint, _, _ = img.make_random_case(
        a.work, a.seed, (96, 288), "V-19-slim-eSE", "fp32", a.threads)
    rig = ref.Rig(rig_path)
    cam2lidar = [np.array(e, dtype=np.float64) for e in rig.E]
    H, W = rig.input_size
    rng = np.random.default_rng(a.seed)

    def frame_dir(name):
        d = os.path.join(a.work, "frames", name)
        os.makedirs(d, exist_ok=True)
        for cam in rig.names:
            im = rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8)
            cv2.imwrite(os.path.join(d, cam + ".png"), cv2.GaussianBlur(im, (0, 0), 2.0))
        return d

    # Calibration: two pairs of frames of their own, with the case's motion.
    motion = os.path.join(a.work, "case", "motion.json")
    calib = [frame_dir(f"calib{i}") for i in range(2)]
    calib_prev = [frame_dir(f"calib_prev{i}") for i in range(2)]
    model = os.path.join(a.work, "stream.vdet")
    run([os.path.join(a.bin, "vedet-convert"), "--quiet", "--checkpoint", checkpoint, "--config", config,
         "--rig", rig_path, "--calib-images"] + calib + ["--calib-prev-images"] + calib_prev +
        ["--calib-motion", motion, motion, "--out", model])

    # Two scenes at 12 Hz: the first translating by 1/8 m per frame (exact arithmetic), the second
    # turning. Timestamps in microseconds, as a manifest holds them.
    frames, scene_of = [], []
    t_us = 1_533_151_603_000_000
    for scene, count in enumerate(a.scene_frames):
        for j in range(count):
            t_us += 83_333
            if scene == 0:
                q, t = [1.0, 0.0, 0.0, 0.0], [0.125 * j, -0.25 * j, 0.0]
            else:
                q, t = quat_yaw(0.02 * j), [0.4 * j, 0.1 * j, 0.0]
            fid = f"s{scene}f{j:02d}"
            d = frame_dir(fid)
            frames.append({"id": fid, "scene": f"scene-{scene}", "timestamp": t_us,
                           "lidar2ego": {"rotation_wxyz": [1.0, 0.0, 0.0, 0.0], "translation": [0.0, 0.0, 0.0]},
                           "ego2global": {"rotation_wxyz": q, "translation": t},
                           "images": [os.path.join(d, c + ".png") for c in rig.names]})
            scene_of.append((scene, j))
    manifest = os.path.join(a.work, "stream_manifest.json")
    with open(manifest, "w") as f:
        json.dump({"format": "vedet-manifest", "version": 1, "cameras": rig.names, "frames": frames}, f)
    out = os.path.join(a.work, "stream_dets.json")
    run([os.path.join(a.bin, "vedet-run"), "--model", model, "--manifest", manifest, "--stream",
         "--out", out, "--threads", str(a.threads)])
    with open(out) as f:
        streamed = {fr["id"]: fr["detections"] for fr in json.load(f)["frames"]}

    failures, exact, close = [], 0, 0
    for i, (fr, (scene, j)) in enumerate(zip(frames, scene_of)):
        k = past_sweep(j)
        p = i if k is None else i - (k + 1)
        past = frames[p]
        l_cur = pose_matrix(fr["ego2global"]["rotation_wxyz"], fr["ego2global"]["translation"])
        l_past = pose_matrix(past["ego2global"]["rotation_wxyz"], past["ego2global"]["translation"])
        cur_from_past = np.linalg.inv(l_cur) @ l_past
        dt = (3 + 27) / 2 * 0.083 if k is None else fr["timestamp"] * 1e-6 - past["timestamp"] * 1e-6
        mo = os.path.join(a.work, "motion", fr["id"] + ".json")
        os.makedirs(os.path.dirname(mo), exist_ok=True)
        with open(mo, "w") as f:
            json.dump({"past_cam2lidar": [{"matrix": (cur_from_past @ e).tolist()} for e in cam2lidar],
                       "dt": dt}, f)
        dets = os.path.join(a.work, "explicit", fr["id"] + ".json")
        os.makedirs(os.path.dirname(dets), exist_ok=True)
        run([os.path.join(a.bin, "vedet-run"), "--model", model,
             "--images-dir", os.path.dirname(fr["images"][0]),
             "--prev-images-dir", os.path.dirname(past["images"][0]), "--motion", mo,
             "--out", dets, "--threads", str(a.threads)])
        with open(dets) as f:
            want = json.load(f)["detections"]
        got = streamed[fr["id"]]
        if scene == 0:
            if got != want:
                failures.append(f"{fr['id']} (past {past['id']}): the stream's detections differ from "
                                "the explicit pair's")
            exact += 1
        else:
            ok = len(got) == len(want) and all(
                g["label"] == w["label"] and abs(g["score"] - w["score"]) < 1e-3 and
                max(abs(x - y) for x, y in zip(g["center"], w["center"])) < 1e-3 for g, w in zip(got, want))
            if not ok:
                failures.append(f"{fr['id']} (past {past['id']}): the stream's detections do not match "
                                "the explicit pair's within 1e-3")
            close += 1
    print(f"stream: {len(frames)} frames in {len(a.scene_frames)} scenes through the ring; {exact} equal "
          f"byte for byte to the explicit pair, {close} (turning) within 1e-3; past frames from the "
          f"released rule (the last of scene 0: sweep {past_sweep(a.scene_frames[0] - 1)})")
    for m in failures:
        print("FAIL", m)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
