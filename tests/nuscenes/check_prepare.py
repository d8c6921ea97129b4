#!/usr/bin/env python3
"""Checks what vedet-nuscenes wrote against an independent computation, in numpy, of what the
official tools compute:

- the current cameras' extrinsics as mmdet3d's info files compose them (obtain_sensor2top),
- the camera sweep lists of the released model's info files (PETR's generate_sweep_pkl.py:
  five earlier key frames, five steps back along each camera between them, then the key frame),
- the past frame the released model's test pipeline picks from them
  (LoadMultiViewImageFromMultiSweepsFiles with sweeps_num 1, sweep_range [3, 27]),
  its extrinsics (the same composition against the current lidar) and dt,
- the rig, which must equal the committed rig the fixture was built from.

usage: check_prepare.py --dataroot D --version V --scene NAME --rig RIG.json --manifest M.json
                        --committed-rig COMMITTED.json [--motion-dir DIR]
"""
import argparse
import json
import math
import os
import sys

import numpy as np

CAMERAS = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_FRONT_LEFT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_BACK_RIGHT"]
PETR_ORDER = ["CAM_FRONT", "CAM_FRONT_RIGHT", "CAM_BACK_RIGHT", "CAM_BACK", "CAM_BACK_LEFT", "CAM_FRONT_LEFT"]
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)


def qmat(q):
    """pyquaternion's Quaternion(q).rotation_matrix (normalised first)."""
    w, x, y, z = np.array(q, dtype=float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class Db:
    def __init__(self, root, version):
        self.t = {}
        for n in ["sample", "sample_data", "calibrated_sensor", "ego_pose", "sensor", "scene"]:
            self.t[n] = {r["token"]: r for r in json.load(open(os.path.join(root, version, n + ".json")))}
        self.scenes = json.load(open(os.path.join(root, version, "scene.json")))
        for sd in self.t["sample_data"].values():
            cs = self.t["calibrated_sensor"][sd["calibrated_sensor_token"]]
            sd["channel"] = self.t["sensor"][cs["sensor_token"]]["channel"]
        for s in self.t["sample"].values():
            s["data"] = {}
        for sd in self.t["sample_data"].values():
            if sd["is_key_frame"]:
                self.t["sample"][sd["sample_token"]]["data"][sd["channel"]] = sd["token"]

    def get(self, table, tok):
        return self.t[table][tok]


def sensor2lidar(db, sd, l2e_t, l2e_r_mat, e2g_t, e2g_r_mat):
    """mmdet3d's obtain_sensor2top, row-vector form as written there: points @ R.T + T."""
    cs = db.get("calibrated_sensor", sd["calibrated_sensor_token"])
    pose = db.get("ego_pose", sd["ego_pose_token"])
    l2e_r_s_mat, e2g_r_s_mat = qmat(cs["rotation"]), qmat(pose["rotation"])
    l2e_t_s, e2g_t_s = np.array(cs["translation"]), np.array(pose["translation"])
    R = (l2e_r_s_mat.T @ e2g_r_s_mat.T) @ (np.linalg.inv(e2g_r_mat).T @ np.linalg.inv(l2e_r_mat).T)
    T = (l2e_t_s @ e2g_r_s_mat.T + e2g_t_s) @ (np.linalg.inv(e2g_r_mat).T @ np.linalg.inv(l2e_r_mat).T)
    T -= e2g_t @ (np.linalg.inv(e2g_r_mat).T @ np.linalg.inv(l2e_r_mat).T) + l2e_t @ np.linalg.inv(l2e_r_mat).T
    m = np.eye(4)
    m[:3, :3] = R.T
    m[:3, 3] = T
    return m


def sweep_lists(db, sample):
    cur = {c: db.get("sample_data", sample["data"][c]) for c in PETR_ORDER}
    sweeps = []
    s = sample
    for _ in range(5):
        if s["prev"] == "":
            break
        for _ in range(5):
            sw = {}
            for cam in PETR_ORDER:
                if cur[cam]["prev"] == "":
                    sw = sweeps[-1]
                    break
                sd = db.get("sample_data", cur[cam]["prev"])
                cur[cam] = sd
                sw[cam] = sd
            sweeps.append(sw)
        s = db.get("sample", s["prev"])
        sw = {}
        for cam in PETR_ORDER:
            sd = db.get("sample_data", s["data"][cam])
            cur[cam] = sd
            sw[cam] = sd
        sweeps.append(sw)
    return sweeps


def test_time_choice(n):
    """LoadMultiViewImageFromMultiSweepsFiles.__call__ with test_mode, sweeps_num=1, sweep_range=[3, 27]."""
    sweeps_num, sweep_range = 1, [3, 27]
    if n == 0:
        return None
    if n <= sweeps_num:
        choices = list(range(n))
    else:
        max_range = min(sweep_range[1], n)
        if max_range - sweep_range[0] < sweeps_num:
            choices = list(range(sweep_range[0], max_range))
            choices = (choices * math.ceil(sweeps_num / len(choices)))[:sweeps_num]
        else:
            interval = int((max_range - sweep_range[0]) / (sweeps_num + 1))
            choices = [sweep_range[0] + interval * (i + 1) for i in range(sweeps_num)]
    return min(sorted(choices)[0], n - 1)


def mat_of(e):
    if "matrix" in e:
        return np.array(e["matrix"], dtype=float)
    m = np.eye(4)
    m[:3, :3] = qmat(e["rotation_wxyz"])
    m[:3, 3] = e["translation"]
    return m


def main():
    ap = argparse.ArgumentParser()
    for k in ["dataroot", "version", "scene", "rig", "manifest", "committed-rig"]:
        ap.add_argument("--" + k, required=True)
    ap.add_argument("--motion-dir")
    a = ap.parse_args()
    db = Db(a.dataroot, a.version)
    rig, man, committed = json.load(open(a.rig)), json.load(open(a.manifest)), json.load(open(a.committed_rig))

    # The rig equals the committed one.
    check(rig["original_size"] == committed["original_size"], "original_size differs from the committed rig")
    check(rig["input_size"] == committed["input_size"], "input_size differs from the committed rig")
    check([c["name"] for c in rig["cameras"]] == [c["name"] for c in committed["cameras"]], "camera order differs")
    worst = 0.0
    for c, k in zip(rig["cameras"], committed["cameras"]):
        d = np.abs(np.array(c["intrinsic"]) - np.array(k["intrinsic"])).max()
        check(d <= 1e-9, f"{c['name']}: intrinsic differs by {d}")
        worst = max(worst, np.abs(mat_of(c["cam2lidar"]) - mat_of(k["cam2lidar"])).max())
    check(worst <= 1e-12, f"cam2lidar differs from the committed rig by {worst}")
    print(f"rig: equals the committed rig (cam2lidar to {worst:.1e})")

    scene = next(s for s in db.scenes if s["name"] == a.scene)
    tok, samples = scene["first_sample_token"], []
    while tok:
        samples.append(db.get("sample", tok))
        tok = samples[-1]["next"]
    check([f["id"] for f in man["frames"]] == [s["token"] for s in samples], "frames are not the scene's samples in order")
    root = man["dataroot"]
    check(os.path.realpath(root) == os.path.realpath(a.dataroot), "dataroot is not the fixture's")
    seen_choices = set()
    worst_past, worst_dt, worst_dev = 0.0, 0.0, 0.0
    for f, s in zip(man["frames"], samples):
        lidar = db.get("sample_data", s["data"]["LIDAR_TOP"])
        cs = db.get("calibrated_sensor", lidar["calibrated_sensor_token"])
        pose = db.get("ego_pose", lidar["ego_pose_token"])
        check(np.allclose(f["lidar2ego"]["rotation_wxyz"], cs["rotation"], atol=0, rtol=0) and
              np.allclose(f["lidar2ego"]["translation"], cs["translation"], atol=0, rtol=0), f"{s['token']}: lidar2ego")
        check(f["ego2global"]["rotation_wxyz"] == pose["rotation"] and f["ego2global"]["translation"] == pose["translation"],
              f"{s['token']}: ego2global")
        check(f["timestamp"] == s["timestamp"], f"{s['token']}: timestamp")
        l2e_t, l2e_r = np.array(cs["translation"]), qmat(cs["rotation"])
        e2g_t, e2g_r = np.array(pose["translation"]), qmat(pose["rotation"])
        cur = [db.get("sample_data", s["data"][c]) for c in CAMERAS]
        check(f["images"] == [sd["filename"] for sd in cur], f"{s['token']}: current images")
        for sd, cam in zip(cur, rig["cameras"]):
            worst_dev = max(worst_dev, np.abs(sensor2lidar(db, sd, l2e_t, l2e_r, e2g_t, e2g_r)[:3, 3] - mat_of(cam["cam2lidar"])[:3, 3]).max())
        sweeps = sweep_lists(db, s)
        idx = test_time_choice(len(sweeps))
        seen_choices.add((len(sweeps), idx))
        p = f["past"]
        if idx is None:
            check(p["repeats_current"] and p["sweep"] == -1, f"{s['token']}: should repeat the current frame")
            check(p["images"] == f["images"], f"{s['token']}: repeated images")
            want = [mat_of(c["cam2lidar"]) for c in rig["cameras"]]
            want_dt = [(3 + 27) / 2.0 * 0.083] * 6
        else:
            sw = sweeps[idx]
            check(p["sweep"] == idx and not p["repeats_current"], f"{s['token']}: sweep {p['sweep']} != {idx}")
            check(p["images"] == [sw[c]["filename"] for c in CAMERAS], f"{s['token']}: past images")
            want = [sensor2lidar(db, sw[c], l2e_t, l2e_r, e2g_t, e2g_r) for c in CAMERAS]
            # The loader's timestamps: (lidar - image) / time_range; the head's dt is their difference.
            want_dt = [(c["timestamp"] - sw[n]["timestamp"]) / 1e6 for c, n in zip(cur, CAMERAS)]
        got = [mat_of(e) for e in p["motion"]["past_cam2lidar"]]
        worst_past = max(worst_past, max(np.abs(g - w).max() for g, w in zip(got, want)))
        worst_dt = max(worst_dt, max(abs(g - w) for g, w in zip(p["motion"]["dt"], want_dt)))
        if a.motion_dir:
            mf = json.load(open(os.path.join(a.motion_dir, s["token"] + ".json")))
            check(mf["dt"] == p["motion"]["dt"], f"{s['token']}: motion file dt differs from the manifest")
            check(all(np.array_equal(mat_of(x), mat_of(y)) for x, y in zip(mf["past_cam2lidar"], p["motion"]["past_cam2lidar"])),
                  f"{s['token']}: motion file extrinsics differ from the manifest")
    check(worst_past <= 1e-9, f"past extrinsics differ by {worst_past}")
    check(worst_dt <= 1e-12, f"dt differs by {worst_dt}")
    print(f"manifest: {len(samples)} frames; (sweeps, chosen index): {sorted(seen_choices)}; "
          f"past extrinsics to {worst_past:.1e}, dt to {worst_dt:.1e}; "
          f"own compositions differ from the rig by up to {worst_dev:.3f} m")
    check(len(seen_choices) >= 5, "the fixture should exercise the past-frame choice on several sweep counts")
    for f in failures:
        print("FAIL:", f)


if __name__ == "__main__":
    main()
    sys.exit(1 if failures else 0)
