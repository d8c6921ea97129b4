#!/usr/bin/env python3
"""Writes the committed seed corpora of the fuzz targets (tests/fuzz/corpus/<target>/): small
valid inputs of each reader, written by numpy, torch and OpenCV (never by the readers under
test). Run with /usr/bin/python3 from anywhere; the output is deterministic except for torch's
zip timestamps.
    make_seeds.py
"""
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import zipfile

import cv2
import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
CORPUS = os.path.join(HERE, "corpus")


def target(name):
    d = os.path.join(CORPUS, name)
    shutil.rmtree(d, ignore_errors=True)
    os.makedirs(d)
    return d


def nuscenes_seeds():
    """Seeds of the manifest, nuScenes tables and devkit-form readers, from the nuScenes
    fixture of tests/nuscenes (one scene of three samples) and vedet-nuscenes' manifest format
    written out here."""
    rig = os.path.join(ROOT, "models/rigs/nuscenes-scene0061-small.json")
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([sys.executable, os.path.join(ROOT, "tests/nuscenes/make_fixture.py"), "--rig", rig,
                        "--out", tmp, "--version", "v", "--samples", "3"], check=True)
        parts = []
        for t in ["scene", "sample", "sample_data", "calibrated_sensor", "ego_pose", "sensor"]:
            rows = json.load(open(os.path.join(tmp, "v", t + ".json")))
            parts.append(json.dumps(rows, separators=(",", ":")).encode())
    d = target("nuscenes_tables")
    open(os.path.join(d, "three_samples"), "wb").write(b"\xff".join(parts))

    d = target("manifest")
    eye = np.eye(4).tolist()
    frame = {"id": "s1", "scene": "scene-0061", "timestamp": 5, "features": "f1.npy",
             "lidar2ego": {"rotation_wxyz": [0.7071067811865476, 0, 0, -0.7071067811865476], "translation": [0.9, 0, 1.8]},
             "ego2global": {"rotation_wxyz": [1, 0, 0, 0], "translation": [600, 1600, 0]},
             "images": ["a.jpg", "b.jpg"],
             "past": {"images": ["c.jpg", "d.jpg"], "features": "p1.npy", "sweep": 4, "repeats_current": False,
                      "motion": {"past_cam2lidar": [{"matrix": eye}, {"rotation_wxyz": [1, 0, 0, 0], "translation": [0, 0, 1]}],
                                 "dt": [0.5, 0.45]}}}
    man = {"format": "vedet-manifest", "version": 1, "cameras": ["A", "B"], "dataroot": "data",
           "features_dir": "/abs", "frames": [frame, dict(frame, id="s2")]}
    json.dump(man, open(os.path.join(d, "two_frames.json"), "w"))
    json.dump({"format": "vedet-manifest", "version": 1, "cameras": ["A"], "frames": [{"id": "x"}]},
              open(os.path.join(d, "minimal.json"), "w"))

    # vedet-eval in the devkit's forms: a submission and serialised EvalBoxes (ground truth).
    d = os.path.join(CORPUS, "eval_json")
    box = {"sample_token": "t0", "translation": [601.0, 1602.0, 0.8], "size": [1.9, 4.5, 1.6],
           "rotation": [0.98, 0, 0, 0.199], "velocity": [0.5, 0.0], "ego_translation": [1.0, 2.0, 0.8],
           "detection_name": "car", "detection_score": 0.9, "attribute_name": "vehicle.moving"}
    gt = {"t0": [dict(box, detection_score=-1.0, num_pts=4), dict(box, num_pts=0)], "t1": []}
    sub = {"meta": {"use_camera": True}, "results": {"t0": [box, dict(box, detection_name="pedestrian",
                                                                      attribute_name="pedestrian.moving")]}}
    open(os.path.join(d, "devkit_gt_and_submission"), "wb").write(
        b"\x00" + json.dumps(gt).encode() + b"\xff" + json.dumps(sub).encode())


def main():
    if sys.argv[1:] == ["--nuscenes"]:
        nuscenes_seeds()
        print(f"nuScenes seeds written under {CORPUS}")
        return
    nuscenes_seeds()
    rng = np.random.default_rng(1)
    d = target("npy")
    np.save(os.path.join(d, "features_4d.npy"), rng.standard_normal((2, 3, 2, 4)).astype("<f4"))
    np.save(os.path.join(d, "vector.npy"), np.arange(5, dtype="<f4"))
    np.save(os.path.join(d, "empty.npy"), np.zeros((0, 3), dtype="<f4"))
    np.save(os.path.join(d, "float64_refused.npy"), np.ones((2,), dtype="<f8"))

    d = target("config")
    for src in ("models/vedet_tiny_test.json", "tests/e2e/configs/tiny_deep_mlp_1frame.json"):
        shutil.copyfile(os.path.join(ROOT, src), os.path.join(d, os.path.basename(src)))

    d = target("rig")
    rig = json.load(open(os.path.join(ROOT, "models/rigs/nuscenes-scene0061-small.json")))
    json.dump(rig, open(os.path.join(d, "nuscenes_small.json"), "w"))
    two = dict(rig)
    two["cameras"] = rig["cameras"][:2]
    json.dump(two, open(os.path.join(d, "two_cameras.json"), "w"))

    d = target("motion")
    eye = np.eye(4)
    eye[0, 3] = -2.5
    json.dump({"cur_from_past": eye.tolist(), "dt": 0.5}, open(os.path.join(d, "cur_from_past.json"), "w"))
    cams = [c["cam2lidar"] for c in rig["cameras"]]
    json.dump({"past_cam2lidar": cams, "dt": [0.5] * len(cams)},
              open(os.path.join(d, "past_cam2lidar.json"), "w"))

    d = os.path.join(CORPUS, "eval_json")
    box = {"label": "car", "score": 0.9, "center": [1.0, 2.0, -1.0], "size": [1.9, 4.5, 1.6],
           "yaw": 0.3, "velocity": [0.5, 0.0]}
    frames = {"frames": [{"id": "f0", "detections": [box, dict(box, label="pedestrian", score=0.4)]},
                         {"id": "f1", "detections": []}]}
    # The first byte picks all frames (even) or --frame f0 (odd); then the ground truth and,
    # after a 0xff byte, the predictions (without one, the same file is both).
    gt = {"frames": [{"id": "f0", "detections": [dict(box, score=1.0)]}, {"id": "f1", "detections": []}]}
    open(os.path.join(d, "frames_same_file"), "wb").write(b"\x00" + json.dumps(frames).encode())
    open(os.path.join(d, "gt_and_pred"), "wb").write(
        b"\x00" + json.dumps(gt).encode() + b"\xff" + json.dumps(frames).encode())
    one = {"detections": [box]}
    open(os.path.join(d, "one_frame_pred"), "wb").write(
        b"\x01" + json.dumps(gt).encode() + b"\xff" + json.dumps(one).encode())

    d = target("safetensors")
    def safetensors(path, tensors, metadata=None):
        header, blob = {}, b""
        for name, arr, dtype in tensors:
            raw = arr.tobytes()
            header[name] = {"dtype": dtype, "shape": list(arr.shape),
                            "data_offsets": [len(blob), len(blob) + len(raw)]}
            blob += raw
        if metadata:
            header["__metadata__"] = metadata
        h = json.dumps(header).encode()
        h += b" " * ((8 - len(h) % 8) % 8)
        open(path, "wb").write(struct.pack("<Q", len(h)) + h + blob)
    safetensors(os.path.join(d, "f32_f16.safetensors"),
                [("a.weight", rng.standard_normal((3, 2)).astype("<f4"), "F32"),
                 ("b.bias", rng.standard_normal((4,)).astype("<f2"), "F16")], {"format": "pt"})
    safetensors(os.path.join(d, "bf16_scalar.safetensors"),
                [("c", np.array(1.5, dtype="<f4"), "F32"),
                 ("d", (rng.integers(0, 65535, (2, 2)).astype("<u2")), "BF16")])

    d = target("torch_zip")
    torch.manual_seed(1)
    torch.save({"state_dict": {"w": torch.randn(3, 2), "b": torch.randn(4).half()},
                "meta": {"epoch": 3, "name": "x"}}, os.path.join(d, "mmcv_dict.pth"))
    base = torch.arange(12, dtype=torch.float32)
    torch.save({"view": base.view(3, 4)[:, 1:], "bf16": torch.randn(2, 2).bfloat16()},
               os.path.join(d, "views_bf16.pth"))
    # The pickle machine's own seeds: each archive's data.pkl (fuzz_torch_pickle.cc supplies
    # the storage records).
    zd = d
    d = target("torch_pickle")
    for name in ("mmcv_dict", "views_bf16"):
        with zipfile.ZipFile(os.path.join(zd, name + ".pth")) as z:
            open(os.path.join(d, name + ".pkl"), "wb").write(z.read(name + "/data.pkl"))

    d = target("camera_image")
    img = (rng.integers(0, 255, (18, 32, 3))).astype(np.uint8)
    cv2.imwrite(os.path.join(d, "small.png"), img)
    cv2.imwrite(os.path.join(d, "small.jpg"), img)
    cv2.imwrite(os.path.join(d, "grey.png"), img[:, :, 0])
    # At the fuzz rig's input and original sizes (flat colours: a few hundred bytes), so that
    # inputs reach the size checks' accepting side, the resize and the crop.
    (oh, ow), (ih, iw) = rig["original_size"], rig["input_size"]
    for name, (h, w) in (("input_size", (ih, iw)), ("original_size", (oh, ow))):
        flat = np.zeros((h, w, 3), np.uint8)
        flat[:, :, 1] = 90
        flat[h // 3:, :, 2] = 200
        cv2.imwrite(os.path.join(d, f"{name}.png"), flat)
    print(f"seeds written under {CORPUS}")


if __name__ == "__main__":
    main()
