#!/usr/bin/env python3
"""nuScenes in and out, end to end on the fixture dataroot (make_fixture.py):

  dataroot -> vedet-nuscenes -> rig, manifest, motion files      (checked by check_prepare.py)
  manifest -> vedet-run --manifest (int8 and float path)         (= one vedet-run per frame)
           -> detections {"frames"} and a submission             (= mmdet3d's export, in numpy)
  submission -> vedet-eval against the devkit's ground-truth form (= the devkit's metric, when
                the devkit is installed: scripts/setup_devkit.sh; else that part is skipped)
and the refusals: a frame whose features are missing, outputs over the manifest's inputs.

usage: run.py --bin DIR --work DIR --tiny-model tiny.vdet --tiny-case CASE_DIR [--devkit-python PY]
"""
import argparse
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import check_prepare  # noqa: E402

CLASS_RANGE = {"car": 50, "truck": 50, "bus": 50, "trailer": 50, "construction_vehicle": 50,
               "pedestrian": 40, "motorcycle": 40, "bicycle": 40, "traffic_cone": 30, "barrier": 30}
# mmdet3d's NuScenesDataset.DefaultAttribute.
DEFAULT_ATTRIBUTE = {"car": "vehicle.parked", "pedestrian": "pedestrian.moving", "trailer": "vehicle.parked",
                     "truck": "vehicle.parked", "bus": "vehicle.moving", "motorcycle": "cycle.without_rider",
                     "construction_vehicle": "vehicle.parked", "bicycle": "cycle.without_rider",
                     "barrier": "", "traffic_cone": ""}
failures = []


def check(cond, what):
    if not cond:
        failures.append(what)
        print("FAIL:", what)


def run(cmd, want_rc=0):
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != want_rc:
        failures.append(f"{' '.join(cmd)}: exit {p.returncode}, expected {want_rc}: {p.stderr.strip()}")
        print("FAIL:", failures[-1])
    return p


def qmul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2])


def mmdet3d_export(det, box_yaw, l2e, e2g):
    """One detection through mmdet3d's output_to_nusc_box and lidar_nusc_box_to_global (the
    nuScenes Box's rotate/translate), then the attribute rule of its _format_bbox."""
    x, y, zb = det["center"]
    w, l, h = det["size"]
    yaw = det["yaw"]
    if box_yaw == "mmdet3d_v0":
        yaw = -yaw - math.pi / 2
    center = np.array([x, y, zb + h / 2])  # gravity centre
    orient = np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)])
    vel = np.array([det["velocity"][0], det["velocity"][1], 0.0])
    for k, pose in enumerate((l2e, e2g)):
        r = check_prepare.qmat(pose["rotation_wxyz"])
        center = r @ center
        vel = r @ vel
        orient = qmul(np.array(pose["rotation_wxyz"]), orient)
        center = center + np.array(pose["translation"])
        if k == 0 and np.linalg.norm(center[:2]) > CLASS_RANGE[det["label"]]:
            return None
    name = det["label"]
    if math.hypot(vel[0], vel[1]) > 0.2:
        attr = ("vehicle.moving" if name in ["car", "construction_vehicle", "bus", "truck", "trailer"]
                else "cycle.with_rider" if name in ["bicycle", "motorcycle"] else DEFAULT_ATTRIBUTE[name])
    else:
        attr = ("pedestrian.standing" if name == "pedestrian" else "vehicle.stopped" if name == "bus"
                else DEFAULT_ATTRIBUTE[name])
    return dict(translation=center, size=[w, l, h], rotation=orient, velocity=vel[:2],
                detection_name=name, detection_score=det["score"], attribute_name=attr)


def check_submission(sub_path, frames_path, manifest, box_yaw, what):
    sub, frames = json.load(open(sub_path)), json.load(open(frames_path))
    poses = {f["id"]: f for f in manifest["frames"]}
    check(set(sub["meta"]) == {"use_camera", "use_lidar", "use_radar", "use_map", "use_external"},
          f"{what}: meta keys")
    check(list(sub["results"]) == [f["id"] for f in frames["frames"]], f"{what}: results keys")
    worst, boxes, dropped = 0.0, 0, 0
    for fr in frames["frames"]:
        p = poses[fr["id"]]
        want = [b for b in (mmdet3d_export(d, box_yaw, p["lidar2ego"], p["ego2global"]) for d in fr["detections"]) if b]
        dropped += len(fr["detections"]) - len(want)
        got = sub["results"][fr["id"]]
        check(len(got) == len(want), f"{what}: {fr['id']}: {len(got)} boxes, expected {len(want)}")
        for g, w in zip(got, want):
            boxes += 1
            check(g["sample_token"] == fr["id"], f"{what}: sample_token")
            for k in ["detection_name", "attribute_name"]:
                check(g[k] == w[k], f"{what}: {k} {g[k]} != {w[k]}")
            for k in ["translation", "size", "rotation", "velocity"]:
                worst = max(worst, float(np.abs(np.array(g[k]) - np.array(w[k])).max()))
            check(g["detection_score"] == w["detection_score"], f"{what}: score")
    check(worst <= 1e-6, f"{what}: submission differs from mmdet3d's export by {worst}")
    check(boxes > 50 and dropped > 0, f"{what}: the test should cover kept and range-dropped boxes ({boxes}, {dropped})")
    print(f"{what}: {boxes} boxes equal mmdet3d's export to {worst:.1e} ({dropped} beyond the class ranges left out)")


def make_features(manifest, features_dir, channels, h, w):
    names = set()
    for f in manifest["frames"]:
        names.add(f["features"])
        names.add(f["past"]["features"])
    for n in sorted(names):
        seed = int(hashlib.md5(n.encode()).hexdigest()[:8], 16)
        a = np.random.default_rng(seed).standard_normal((6, channels, h, w)).astype(np.float32)
        np.save(os.path.join(features_dir, n), a)
    return len(names)


def devkit_gt_form(sub, manifest, keep_one_empty):
    """The boxes of a submission as the devkit serialises ground truth (EvalBoxes.serialize):
    ego_translation from the sample's ego pose, num_pts; one box with num_pts 0 (dropped)."""
    poses = {f["id"]: f for f in manifest["frames"]}
    out = {}
    for tok, boxes in sub["results"].items():
        e = np.array(poses[tok]["ego2global"]["translation"])
        rows = []
        for b in boxes:
            r = dict(b)
            r["ego_translation"] = (np.array(b["translation"]) - e).tolist()
            r["num_pts"] = 7
            r["detection_score"] = -1.0
            rows.append(r)
        out[tok] = rows
    if keep_one_empty:
        first = next(iter(out))
        extra = dict(out[first][0])
        extra["num_pts"] = 0
        extra["translation"] = (np.array(extra["translation"]) + [3.0, 0, 0]).tolist()
        out[first].append(extra)
    return out


def devkit_metrics(py, gt_path, pred_path, manifest_path):
    """The devkit's own metric code on the two files (its accumulate / calc_ap / calc_tp and the
    range and num_pts filters of filter_eval_boxes; ego distances from the manifest's poses)."""
    code = r'''
import json, sys
import numpy as np
from nuscenes.eval.common.data_classes import EvalBoxes
from nuscenes.eval.detection.data_classes import DetectionBox, DetectionConfig, DetectionMetrics, DetectionMetricDataList
from nuscenes.eval.detection.algo import accumulate, calc_ap, calc_tp
from nuscenes.eval.detection.constants import TP_METRICS
from nuscenes.eval.common.config import config_factory
gt_path, pred_path, man_path = sys.argv[1:4]
cfg = config_factory("detection_cvpr_2019")
gt = EvalBoxes.deserialize(json.load(open(gt_path)), DetectionBox)
pred = EvalBoxes.deserialize(json.load(open(pred_path))["results"], DetectionBox)
poses = {f["id"]: f["ego2global"]["translation"] for f in json.load(open(man_path))["frames"]}
for boxes in (gt, pred):
    for tok in boxes.sample_tokens:
        e = poses[tok]
        for b in boxes[tok]:
            b.ego_translation = (b.translation[0] - e[0], b.translation[1] - e[1], b.translation[2] - e[2])
        rng = cfg.class_range
        boxes.boxes[tok] = [b for b in boxes[tok] if b.ego_dist < rng[b.detection_name]]
        boxes.boxes[tok] = [b for b in boxes[tok] if not b.num_pts == 0]
mdl = DetectionMetricDataList()
for c in cfg.class_names:
    for t in cfg.dist_ths:
        mdl.set(c, t, accumulate(gt, pred, c, cfg.dist_fcn_callable, t))
m = DetectionMetrics(cfg)
for c in cfg.class_names:
    for t in cfg.dist_ths:
        m.add_label_ap(c, t, calc_ap(mdl[(c, t)], cfg.min_recall, cfg.min_precision))
    for tp in TP_METRICS:
        md = mdl[(c, cfg.dist_th_tp)]
        v = np.nan if (c in ["traffic_cone"] and tp in ["attr_err", "vel_err", "orient_err"]) or (c in ["barrier"] and tp in ["attr_err", "vel_err"]) else calc_tp(md, cfg.min_recall, tp)
        m.add_label_tp(c, tp, v)
s = m.serialize()
print(json.dumps({"mAP": s["mean_ap"], "tp": s["tp_errors"], "per_class_ap": s["mean_dist_aps"],
                  "per_class_tp": s["label_tp_errors"]}))
'''
    p = subprocess.run([py, "-c", code, gt_path, pred_path, manifest_path], capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(p.stderr)
    return json.loads(p.stdout)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--tiny-model", required=True)
    ap.add_argument("--tiny-case", required=True)
    ap.add_argument("--devkit-python", default="")
    a = ap.parse_args()
    B = lambda t: os.path.join(a.bin, t)  # noqa: E731
    w = a.work
    shutil.rmtree(w, ignore_errors=True)
    os.makedirs(w)
    data = os.path.join(w, "dataroot")
    subprocess.run([sys.executable, os.path.join(HERE, "make_fixture.py"), "--rig",
                    os.path.join(ROOT, "models", "rigs", "nuscenes-scene0061.json"), "--out", data], check=True)
    ver = "v1.0-fixture"

    # nuScenes in, at the released model's input size and at the tiny test model's.
    for size, committed, tag in [("640x1600", "nuscenes-scene0061.json", "full"),
                                 ("120x300", "nuscenes-scene0061-small.json", "small")]:
        feats = os.path.join(w, "features")
        os.makedirs(feats, exist_ok=True)
        r = run([B("vedet-nuscenes"), "--dataroot", data, "--dataset-version", ver, "--scene", "scene-0061",
                 "--input-size", size,
                 "--rig-out", os.path.join(w, f"rig_{tag}.json"), "--manifest-out", os.path.join(w, f"manifest_{tag}.json"),
                 "--features-dir", feats, "--motion-dir", os.path.join(w, f"motion_{tag}")])
        sys.stdout.write(r.stderr)
        sys.argv = ["check_prepare", "--dataroot", data, "--version", ver, "--scene", "scene-0061",
                    "--rig", os.path.join(w, f"rig_{tag}.json"), "--manifest", os.path.join(w, f"manifest_{tag}.json"),
                    "--committed-rig", os.path.join(ROOT, "models", "rigs", committed),
                    "--motion-dir", os.path.join(w, f"motion_{tag}")]
        check_prepare.failures.clear()
        check_prepare.main()
        failures.extend(check_prepare.failures)
    # No output over a table.
    table = os.path.join(data, ver, "sample.json")
    before = open(table, "rb").read()
    r = run([B("vedet-nuscenes"), "--dataroot", data, "--dataset-version", ver, "--all-scenes", "--input-size", "640x1600",
             "--rig-out", table, "--manifest-out", os.path.join(w, "m.json")], want_rc=2)
    check(open(table, "rb").read() == before and "same file" in r.stderr, f"--rig-out over a table: {r.stderr.strip()}")
    # A missing scene is named.
    r = run([B("vedet-nuscenes"), "--dataroot", data, "--dataset-version", ver, "--scene", "scene-9999",
             "--input-size", "640x1600", "--rig-out", os.path.join(w, "r.json"), "--manifest-out", os.path.join(w, "m.json")],
            want_rc=1)
    check("scene-9999" in r.stderr and "scene.json" in r.stderr and r.stderr.count("\n") == 1,
          f"a missing scene is named in one line: {r.stderr.strip()}")
    # The composed rig is not the committed one (so the check above can fail).
    run([B("vedet-nuscenes"), "--dataroot", data, "--dataset-version", ver, "--scene", "scene-0061", "--input-size", "640x1600",
         "--rig-sample", json.load(open(os.path.join(w, "manifest_full.json")))["frames"][3]["id"],
         "--rig-out", os.path.join(w, "rig_composed.json"), "--manifest-out", os.path.join(w, "manifest_composed.json")])
    rc = json.load(open(os.path.join(w, "rig_composed.json")))
    rs = json.load(open(os.path.join(w, "rig_full.json")))
    d = max(abs(np.array(x["cam2lidar"]["matrix"]) - np.array(y["cam2lidar"]["matrix"])).max()
            for x, y in zip(rc["cameras"], rs["cameras"]))
    check(d > 0.01, f"--rig-sample composes with the ego poses (differs from the static rig by {d})")

    # The sequence run on the tiny model (its rig is the small one).
    man_path = os.path.join(w, "manifest_small.json")
    man = json.load(open(man_path))
    n = make_features(man, os.path.join(w, "features"), 32, 8, 20)
    print(f"features: {n} captures for {len(man['frames'])} frames")
    frames_i8, sub_i8 = os.path.join(w, "frames_int8.json"), os.path.join(w, "sub_int8.json")
    r = run([B("vedet-run"), "--model", a.tiny_model, "--manifest", man_path, "--out", frames_i8,
             "--nuscenes-out", sub_i8, "--threads", "2"])
    check("7 frames" in r.stderr and "p95" in r.stderr, f"summary line: {r.stderr.strip()}")
    seq = json.load(open(frames_i8))
    # Each frame equals a one-frame run on the same files.
    for k, f in enumerate(man["frames"]):
        one = os.path.join(w, f"one_{k}.json")
        run([B("vedet-run"), "--model", a.tiny_model, "--features", os.path.join(w, "features", f["features"]),
             "--prev-features", os.path.join(w, "features", f["past"]["features"]),
             "--motion", os.path.join(w, "motion_small", f["id"] + ".json"), "--out", one, "--threads", "1"])
        check(json.load(open(one))["detections"] == seq["frames"][k]["detections"],
              f"int8 frame {k}: the sequence run differs from the one-frame run")
    check_submission(sub_i8, frames_i8, man, "heading", "int8 submission")

    # The float path, and the other yaw convention (the released model's).
    cfg = json.load(open(os.path.join(ROOT, "models", "vedet_tiny_test.json")))
    cfg["box_yaw"] = "mmdet3d_v0"
    cfg_v0 = os.path.join(w, "tiny_v0.json")
    json.dump(cfg, open(cfg_v0, "w"))
    frames_fl, sub_fl = os.path.join(w, "frames_float.json"), os.path.join(w, "sub_float.json")
    ck = os.path.join(a.tiny_case, "checkpoint.pth")
    rig_small = os.path.join(w, "rig_small.json")
    run([B("vedet-run"), "--checkpoint", ck, "--config", cfg_v0, "--rig", rig_small, "--manifest", man_path,
         "--samples", man["frames"][5]["id"], man["frames"][0]["id"], "--out", frames_fl, "--nuscenes-out", sub_fl])
    fl = json.load(open(frames_fl))
    check([f["id"] for f in fl["frames"]] == [man["frames"][5]["id"], man["frames"][0]["id"]], "--samples order")
    one = os.path.join(w, "one_float.json")
    f5 = man["frames"][5]
    run([B("vedet-run"), "--checkpoint", ck, "--config", cfg_v0, "--rig", rig_small,
         "--features", os.path.join(w, "features", f5["features"]),
         "--prev-features", os.path.join(w, "features", f5["past"]["features"]),
         "--motion", os.path.join(w, "motion_small", f5["id"] + ".json"), "--out", one])
    check(json.load(open(one))["detections"] == fl["frames"][0]["detections"], "float: sequence != one frame")
    check_submission(sub_fl, frames_fl, man, "mmdet3d_v0", "float submission (mmdet3d_v0 yaw)")

    # A frame that fails is reported and left out; the others are written; exit 1.
    bad = json.load(open(man_path))
    bad["frames"][2]["features"] = "missing.npy"
    bad_path = os.path.join(w, "manifest_bad.json")
    json.dump(bad, open(bad_path, "w"))
    out_bad = os.path.join(w, "frames_bad.json")
    r = run([B("vedet-run"), "--model", a.tiny_model, "--manifest", bad_path, "--out", out_bad], want_rc=1)
    check(f"frame '{bad['frames'][2]['id']}'" in r.stderr and "missing.npy" in r.stderr,
          f"the failed frame is named with its file: {r.stderr.strip()}")
    got = json.load(open(out_bad))
    check(len(got["frames"]) == 6 and bad["frames"][2]["id"] not in [f["id"] for f in got["frames"]],
          "the other frames are written")
    # No output over a file the manifest names.
    victim = os.path.join(w, "features", man["frames"][1]["features"])
    before = open(victim, "rb").read()
    r = run([B("vedet-run"), "--model", a.tiny_model, "--manifest", man_path, "--out", victim], want_rc=2)
    check(open(victim, "rb").read() == before, "a features file named by the manifest was replaced")
    run([B("vedet-run"), "--model", a.tiny_model, "--manifest", man_path], want_rc=2)
    run([B("vedet-run"), "--model", a.tiny_model, "--features", "x.npy", "--out", "y.json",
         "--nuscenes-out", "z.json"], want_rc=2)

    # vedet-eval on the submission against the devkit's ground-truth form.
    sub = json.load(open(sub_i8))
    gt_same = os.path.join(w, "gt_same.json")
    json.dump(devkit_gt_form(sub, man, True), open(gt_same, "w"))
    res = os.path.join(w, "eval_same.json")
    run([B("vedet-eval"), "--gt", gt_same, "--pred", sub_i8, "--manifest", man_path, "--json", res])
    e = json.load(open(res))
    present = {b["detection_name"] for bs in sub["results"].values() for b in bs}
    check(abs(e["mAP"] - len(present) / 10) < 1e-12, f"predictions = ground truth: mAP {e['mAP']} != {len(present)}/10")
    for k in ["mATE", "mASE", "mAOE"]:
        check(e[k] is not None and abs(e[k]) < 1e-6, f"predictions = ground truth: {k} = {e[k]}")
    run([B("vedet-eval"), "--gt", gt_same, "--pred", sub_i8, "--json", res], want_rc=1)  # no ego poses
    # Pictures draw lidar-frame ground truth: the global form is refused, naming the file.
    f0 = man["frames"][0]
    r = run([B("vedet-run"), "--model", a.tiny_model, "--features", os.path.join(w, "features", f0["features"]),
             "--prev-features", os.path.join(w, "features", f0["past"]["features"]),
             "--motion", os.path.join(w, "motion_small", f0["id"] + ".json"), "--out", os.path.join(w, "p.json"),
             "--bev", os.path.join(w, "p.png"), "--gt", gt_same, "--frame", f0["id"]], want_rc=1)
    check(gt_same in r.stderr and "global frame" in r.stderr, f"--gt in the global frame: {r.stderr.strip()}")
    run([B("vedet-eval"), "--gt", gt_same, "--pred", frames_i8, "--manifest", man_path], want_rc=1)  # mixed frames
    # A perturbed ground truth: the metric against the devkit's own code.
    rng = np.random.default_rng(3)
    gt_moved = devkit_gt_form(sub, man, True)
    for boxes in gt_moved.values():
        for b in boxes:
            b["translation"] = (np.array(b["translation"]) + [rng.normal(0, 0.8), rng.normal(0, 0.8), 0]).tolist()
            yaw = rng.normal(0, 0.3)
            b["rotation"] = qmul(np.array([math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]), np.array(b["rotation"])).tolist()
            b["size"] = (np.array(b["size"]) * rng.uniform(0.8, 1.2, 3)).tolist()
            b["velocity"] = (np.array(b["velocity"]) + rng.normal(0, 0.5, 2)).tolist()
    man_by = {f["id"]: f for f in man["frames"]}
    for tok, boxes in gt_moved.items():
        e0 = np.array(man_by[tok]["ego2global"]["translation"])
        for b in boxes:
            b["ego_translation"] = (np.array(b["translation"]) - e0).tolist()
    gt_moved_path = os.path.join(w, "gt_moved.json")
    json.dump(gt_moved, open(gt_moved_path, "w"))
    res2 = os.path.join(w, "eval_moved.json")
    run([B("vedet-eval"), "--gt", gt_moved_path, "--pred", sub_i8, "--manifest", man_path, "--json", res2])
    mine = json.load(open(res2))
    if a.devkit_python and os.path.exists(a.devkit_python) and subprocess.run(
            [a.devkit_python, "-c", "import nuscenes.eval.detection.data_classes"], capture_output=True).returncode == 0:
        # The submission loads in the devkit's own reader, every box.
        p = subprocess.run([a.devkit_python, "-c",
                            "import json,sys\nfrom nuscenes.eval.common.data_classes import EvalBoxes\n"
                            "from nuscenes.eval.detection.data_classes import DetectionBox\n"
                            "d=json.load(open(sys.argv[1]))\nassert set(d)=={'meta','results'}\n"
                            "b=EvalBoxes.deserialize(d['results'],DetectionBox)\n"
                            "print(len(b.sample_tokens), len(b.all))", sub_i8], capture_output=True, text=True)
        nboxes = sum(len(v) for v in sub["results"].values())
        check(p.returncode == 0 and p.stdout.split() == [str(len(sub["results"])), str(nboxes)],
              f"devkit DetectionBox reader: {p.stdout.strip()} {p.stderr.strip()[-300:]}")
        dk = devkit_metrics(a.devkit_python, gt_moved_path, sub_i8, man_path)
        worst = abs(dk["mAP"] - mine["mAP"])
        for c, ap in dk["per_class_ap"].items():
            worst = max(worst, abs(ap - mine["per_class"][c]["AP"]))
        # Per class TP errors; where vedet-eval's is null (no match at 2 m, or not defined) the
        # devkit gives 1.0 or NaN: the deliberate difference of docs/evaluation.md.
        names = {"trans_err": "ATE", "scale_err": "ASE", "orient_err": "AOE", "vel_err": "AVE"}
        nulls = 0
        for c, tps in dk["per_class_tp"].items():
            for k, mk in names.items():
                v, m = tps[k], mine["per_class"][c][mk]
                if m is None:
                    nulls += 1
                    check(v != v or v == 1.0, f"{c} {mk}: null here, {v} in the devkit")
                else:
                    worst = max(worst, abs(v - m))
        check(nulls < 12, f"most TP errors should be defined ({nulls} null)")
        check(worst <= 1e-9, f"vedet-eval on the submission differs from the devkit's metric by {worst}")
        print(f"devkit: the submission loads ({nboxes} boxes); vedet-eval = devkit metric to {worst:.1e} "
              f"(mAP {mine['mAP']:.4f})")
    else:
        print("devkit: not installed (scripts/setup_devkit.sh installs it into build/devkit-venv); "
              "the devkit reader and metric checks are skipped")

    if failures:
        print(f"{len(failures)} failures")
        sys.exit(1)
    print("nuscenes: all checks passed")


if __name__ == "__main__":
    main()
