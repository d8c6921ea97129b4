#!/usr/bin/env python3
"""Writes a small nuScenes-format dataroot (the devkit's table format, v1.0 schema) for the
tests of vedet-nuscenes and the sequence mode.

Cameras: the intrinsics and camera-to-lidar extrinsics of the committed scene-0061 rig
(models/rigs/nuscenes-scene0061.json: nuScenes v1.0-mini, CC BY-NC-SA 4.0), stored the way
nuScenes stores them: cam2ego = lidar2ego * cam2lidar, with a lidar mounting chosen for the
fixture. Everything else is synthetic: a vehicle driving a gentle curve with small pitch and
roll, key frames at 2 Hz, camera frames at 12 Hz (five between key frames, four or six in two
places, as happens in the real data), a few camera frames before the first key frame.

usage: make_fixture.py --rig RIG.json --out DATAROOT [--version v1.0-fixture]
"""
import argparse
import hashlib
import json
import math
import os

import numpy as np

CAMERAS = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"]
# Exposure offsets from the lidar key frame (microseconds), as the cameras fire while the lidar sweeps.
CAM_OFFSET_US = {"CAM_FRONT": 12500, "CAM_FRONT_RIGHT": 20300, "CAM_FRONT_LEFT": 4700,
                 "CAM_BACK": 45100, "CAM_BACK_LEFT": 37300, "CAM_BACK_RIGHT": 53000}
T0 = 1532402927647951
SCENES = [("scene-0061", 7), ("scene-0062", 2)]  # name, samples
LOG = "n015-2018-07-24-11-22-45+0800"


def token(*parts):
    return hashlib.md5("/".join(str(p) for p in parts).encode()).hexdigest()


def quat_of_matrix(r):
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method, w >= 0)."""
    t = np.trace(r)
    if t > 0:
        s = 2.0 * math.sqrt(1.0 + t)
        q = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q = np.array(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def rot_zyx(yaw, pitch, roll):
    cz, sz, cy, sy, cx, sx = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rz @ ry @ rx


def ego_pose(t_us, scene_index):
    """A vehicle at about 6 m/s on a gentle left curve, with small pitch and roll."""
    t = (t_us - T0) / 1e6 + 40.0 * scene_index
    yaw = 0.4 + 0.06 * t
    x = 600.0 + 100.0 * (math.sin(yaw) - math.sin(0.4))
    y = 1600.0 - 100.0 * (math.cos(yaw) - math.cos(0.4))
    r = rot_zyx(yaw, 0.012 * math.sin(1.3 * t), 0.006 * math.cos(0.7 * t))
    return quat_of_matrix(r), [x, y, 0.05 * math.sin(0.2 * t)]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rig", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--version", default="v1.0-fixture")
    ap.add_argument("--samples", type=int, default=0, help="one scene of this many samples (fuzz seeds)")
    a = ap.parse_args()
    scene_list = [("scene-0061", a.samples)] if a.samples else SCENES
    rig = json.load(open(a.rig))
    h, w = rig["original_size"]
    # The lidar mounting of the fixture: about -90 degrees about z (nuScenes' LIDAR_TOP points
    # its x axis to the right), slightly tilted, 1.84 m up.
    l2e_r = rot_zyx(-math.pi / 2 + 0.003, 0.002, -0.001)
    l2e_t = np.array([0.94, 0.0, 1.84])

    sensors, calibrated, ego_poses, samples, sample_data, scenes = [], [], [], [], [], []
    cs_token = {}
    for ch in ["LIDAR_TOP"] + CAMERAS:
        st = token("sensor", ch)
        sensors.append({"token": st, "channel": ch, "modality": "lidar" if ch == "LIDAR_TOP" else "camera"})
        ct = token("calibrated_sensor", LOG, ch)
        cs_token[ch] = ct
        if ch == "LIDAR_TOP":
            calibrated.append({"token": ct, "sensor_token": st, "translation": l2e_t.tolist(),
                               "rotation": quat_of_matrix(l2e_r).tolist(), "camera_intrinsic": []})
        else:
            cam = next(c for c in rig["cameras"] if c["name"] == ch)
            c2l = np.array(cam["cam2lidar"]["matrix"])
            r = l2e_r @ c2l[:3, :3]
            t = l2e_r @ c2l[:3, 3] + l2e_t
            calibrated.append({"token": ct, "sensor_token": st, "translation": t.tolist(),
                               "rotation": quat_of_matrix(r).tolist(), "camera_intrinsic": cam["intrinsic"]})

    def add_sd(ch, ts, sample_tok, key, scene_index, folder):
        et = token("ego_pose", ch, ts)
        q, tr = ego_pose(ts, scene_index)
        ego_poses.append({"token": et, "timestamp": ts, "rotation": q.tolist(), "translation": tr})
        tok = token("sample_data", ch, ts)
        ext = "pcd.bin" if ch == "LIDAR_TOP" else "jpg"
        sample_data.append({"token": tok, "sample_token": sample_tok, "ego_pose_token": et,
                            "calibrated_sensor_token": cs_token[ch], "timestamp": ts,
                            "fileformat": ext.split(".")[-1], "is_key_frame": key,
                            "height": 0 if ch == "LIDAR_TOP" else h, "width": 0 if ch == "LIDAR_TOP" else w,
                            "filename": f"{folder}/{ch}/{LOG}__{ch}__{ts}.{ext}", "prev": "", "next": ""})
        return sample_data[-1]

    for si, (name, count) in enumerate(scene_list):
        base = T0 + si * 40_000_000
        stoks = [token("sample", name, i) for i in range(count)]
        key_ts = [base + i * 500_000 + (i * 7919) % 3000 for i in range(count)]
        for i in range(count):
            samples.append({"token": stoks[i], "timestamp": key_ts[i], "scene_token": token("scene", name),
                            "prev": stoks[i - 1] if i else "", "next": stoks[i + 1] if i + 1 < count else ""})
        chains = {}
        lid = [add_sd("LIDAR_TOP", key_ts[i], stoks[i], True, si, "samples") for i in range(count)]
        chains["LIDAR_TOP"] = lid
        for ch in CAMERAS:
            chain = []
            # Three camera frames before the first key frame.
            for k in (3, 2, 1):
                ts = key_ts[0] + CAM_OFFSET_US[ch] - k * 83_333
                chain.append(add_sd(ch, ts, stoks[0], False, si, "sweeps"))
            for i in range(count):
                chain.append(add_sd(ch, key_ts[i] + CAM_OFFSET_US[ch], stoks[i], True, si, "samples"))
                if i + 1 == count:
                    break
                between = 5
                if name == "scene-0061" and ch == "CAM_BACK" and i == 2:
                    between = 4
                if name == "scene-0061" and ch == "CAM_FRONT_LEFT" and i == 4:
                    between = 6
                span = key_ts[i + 1] - key_ts[i]
                for k in range(1, between + 1):
                    ts = key_ts[i] + CAM_OFFSET_US[ch] + k * span // (between + 1)
                    # Non-key frames belong to the next sample, as in nuScenes.
                    chain.append(add_sd(ch, ts, stoks[i + 1], False, si, "sweeps"))
            chains[ch] = chain
        for chain in chains.values():
            for p, n in zip(chain, chain[1:]):
                p["next"], n["prev"] = n["token"], p["token"]
        scenes.append({"token": token("scene", name), "name": name, "log_token": token("log", LOG),
                       "nbr_samples": count, "first_sample_token": stoks[0], "last_sample_token": stoks[-1],
                       "description": "vedet-rt test fixture"})

    d = os.path.join(a.out, a.version)
    os.makedirs(d, exist_ok=True)
    for n, rows in [("sensor", sensors), ("calibrated_sensor", calibrated), ("ego_pose", ego_poses),
                    ("sample", samples), ("sample_data", sample_data), ("scene", scenes)]:
        with open(os.path.join(d, n + ".json"), "w") as f:
            json.dump(rows, f, indent=0)


if __name__ == "__main__":
    main()
