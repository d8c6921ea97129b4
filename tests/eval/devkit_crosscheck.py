#!/usr/bin/python3
"""Cross-check of vedet-eval against a numpy re-implementation of the nuScenes devkit's
detection metric (nuscenes/eval/detection/algo.py: accumulate, calc_ap, calc_tp;
eval/common/utils.py: center_distance, scale_iou, yaw_diff via quaternion_yaw, velocity_l2,
cummean; data_classes.py: DetectionMetrics means) on random data, to 1e-6.

The devkit is not installed; the functions below follow its code line by line. Where vedet-eval
deliberately differs (docs/evaluation.md) the reference applies the same rule, marked DIFF:
range from the frame origin, top-500 cap instead of an assert, null instead of 1.0 for a class
without GT or without a match, null AVE when no match has velocities, no attributes.

usage: devkit_crosscheck.py VEDET_EVAL WORKDIR
"""
import json
import math
import os
import subprocess
import sys

import numpy as np

CLASSES = ["car", "truck", "bus", "trailer", "construction_vehicle", "pedestrian",
           "motorcycle", "bicycle", "traffic_cone", "barrier"]
RANGE = dict(zip(CLASSES, [50, 50, 50, 50, 50, 40, 40, 40, 30, 30]))
DIST_THS = [0.5, 1.0, 2.0, 4.0]
DIST_TH_TP = 2.0
MIN_RECALL = 0.1
MIN_PRECISION = 0.1
MAX_BOXES = 500
TP_METRICS = ["trans_err", "scale_err", "orient_err", "vel_err"]
NELEM = 101


# ---- devkit eval/common/utils.py ----
def center_distance(gt, pred):
    return np.linalg.norm(np.array(pred["center"][:2]) - np.array(gt["center"][:2]))


def velocity_l2(gt, pred):
    gv = gt.get("velocity") or [np.nan, np.nan]
    pv = pred.get("velocity") or [np.nan, np.nan]
    return np.linalg.norm(np.array(pv, dtype=float) - np.array(gv, dtype=float))


def quaternion_yaw_of(yaw):
    # Quaternion(axis=[0, 0, 1], angle=yaw), rotation_matrix @ [1, 0, 0], arctan2.
    w, z = math.cos(yaw / 2), math.sin(yaw / 2)
    v0 = 1 - 2 * z * z
    v1 = 2 * w * z
    return np.arctan2(v1, v0)


def angle_diff(x, y, period):
    diff = (x - y + period / 2) % period - period / 2
    if diff > np.pi:
        diff = diff - (2 * np.pi)
    return diff


def yaw_diff(gt, pred, period=2 * np.pi):
    return abs(angle_diff(quaternion_yaw_of(gt["yaw"]), quaternion_yaw_of(pred["yaw"]), period))


def scale_iou(gt, pred):
    sa, sr = np.array(gt["size"]), np.array(pred["size"])
    min_wlh = np.minimum(sa, sr)
    inter = np.prod(min_wlh)
    return inter / (np.prod(sa) + np.prod(sr) - inter)


def cummean(x):
    if sum(np.isnan(x)) == len(x):
        return np.ones(len(x))
    sum_vals = np.nancumsum(x.astype(float))
    count_vals = np.cumsum(~np.isnan(x))
    return np.divide(sum_vals, count_vals, out=np.zeros_like(sum_vals), where=count_vals != 0)


# ---- devkit eval/detection/algo.py ----
def accumulate(gt_boxes, pred_all, class_name, dist_th):
    """gt_boxes: {frame: [box]}, pred_all: [(frame, box)] in file order. None = no_predictions()."""
    npos = len([1 for f in gt_boxes for b in gt_boxes[f] if b["label"] == class_name])
    if npos == 0:
        return None
    pred_boxes_list = [(f, b) for (f, b) in pred_all if b["label"] == class_name]
    pred_confs = [b["score"] for (_, b) in pred_boxes_list]
    sortind = [i for (v, i) in sorted((v, i) for (i, v) in enumerate(pred_confs))][::-1]
    tp, fp, conf = [], [], []
    match_data = {k: [] for k in TP_METRICS + ["conf"]}
    taken = set()
    for ind in sortind:
        token, pred_box = pred_boxes_list[ind]
        min_dist, match_gt_idx = np.inf, None
        for gt_idx, gt_box in enumerate(gt_boxes.get(token, [])):
            if gt_box["label"] == class_name and not (token, gt_idx) in taken:
                d = center_distance(gt_box, pred_box)
                if d < min_dist:
                    min_dist, match_gt_idx = d, gt_idx
        if min_dist < dist_th:
            taken.add((token, match_gt_idx))
            tp.append(1)
            fp.append(0)
            conf.append(pred_box["score"])
            g = gt_boxes[token][match_gt_idx]
            match_data["trans_err"].append(center_distance(g, pred_box))
            match_data["vel_err"].append(velocity_l2(g, pred_box))
            match_data["scale_err"].append(1 - scale_iou(g, pred_box))
            period = np.pi if class_name == "barrier" else 2 * np.pi
            match_data["orient_err"].append(yaw_diff(g, pred_box, period=period))
            match_data["conf"].append(pred_box["score"])
        else:
            tp.append(0)
            fp.append(1)
            conf.append(pred_box["score"])
    if len(match_data["trans_err"]) == 0:
        return None
    tp = np.cumsum(tp).astype(float)
    fp = np.cumsum(fp).astype(float)
    conf = np.array(conf)
    prec = tp / (fp + tp)
    rec = tp / float(npos)
    rec_interp = np.linspace(0, 1, NELEM)
    prec = np.interp(rec_interp, rec, prec, right=0)
    conf = np.interp(rec_interp, rec, conf, right=0)
    md = {"precision": prec, "confidence": conf}
    # DIFF: no velocity to compare at all -> AVE null (the devkit's cummean gives ones).
    md["vel_all_nan"] = bool(np.all(np.isnan(np.array(match_data["vel_err"]))))
    for key in TP_METRICS:
        tmp = cummean(np.array(match_data[key]))
        md[key] = np.interp(conf[::-1], match_data["conf"][::-1], tmp[::-1])[::-1]
    return md


def calc_ap(md):
    prec = np.copy(md["precision"])
    prec = prec[round(100 * MIN_RECALL) + 1:]
    prec -= MIN_PRECISION
    prec[prec < 0] = 0
    return float(np.mean(prec)) / (1.0 - MIN_PRECISION)


def max_recall_ind(md):
    non_zero = np.nonzero(md["confidence"])[0]
    return 0 if len(non_zero) == 0 else non_zero[-1]


def calc_tp(md, metric_name):
    first_ind = round(100 * MIN_RECALL) + 1
    last_ind = max_recall_ind(md)
    if last_ind < first_ind:
        return 1.0
    return float(np.mean(md[metric_name][first_ind: last_ind + 1]))


def in_range(b):
    # DIFF: distance from the frame origin (the devkit: from the ego pose).
    return np.linalg.norm(np.array(b["center"][:2])) < RANGE[b["label"]]


def reference(gt_frames, pred_frames):
    gt_boxes = {f["id"]: [b for b in f["detections"] if in_range(b)] for f in gt_frames}
    pred_all = []
    for f in pred_frames:
        dets = f["detections"]
        # DIFF: the devkit asserts <= 500 per sample; here the 500 highest-scored are kept.
        keep = sorted(sorted(range(len(dets)), key=lambda i: -dets[i]["score"])[:MAX_BOXES])
        pred_all += [(f["id"], dets[i]) for i in keep if in_range(dets[i])]
    out = {"per_class": {}}
    aps = []
    for c in CLASSES:
        r = {}
        mds = {th: accumulate(gt_boxes, pred_all, c, th) for th in DIST_THS}
        for th in DIST_THS:
            r["AP@%.1f" % th] = calc_ap(mds[th]) if mds[th] is not None else 0.0
        r["AP"] = float(np.mean([r["AP@%.1f" % th] for th in DIST_THS]))
        aps.append(r["AP"])
        md = mds[DIST_TH_TP]
        for name, key in zip(["ATE", "ASE", "AOE", "AVE"], TP_METRICS):
            undefined = (c == "traffic_cone" and key in ("orient_err", "vel_err")) or \
                        (c == "barrier" and key == "vel_err")
            if md is None or undefined or (key == "vel_err" and md["vel_all_nan"]):
                r[name] = None  # DIFF: the devkit gives 1.0 for no GT / no match
            else:
                r[name] = calc_tp(md, key)
        out["per_class"][c] = r
    out["mAP"] = float(np.mean(aps))
    nds = 5 * out["mAP"]
    for name in ["ATE", "ASE", "AOE", "AVE"]:
        vals = [out["per_class"][c][name] for c in CLASSES if out["per_class"][c][name] is not None]
        out["m" + name] = float(np.mean(vals)) if vals else None
        nds += (1 - min(1.0, out["m" + name])) if vals else 0.0
    out["NDS"] = nds / 9
    return out


def random_case(rng, n_frames, tie_scores, drop_class, big_frame, match_prob=0.8, noise=1.0):
    gt, pred = [], []
    classes = [c for c in CLASSES if c != drop_class]
    for fi in range(n_frames):
        g, p = [], []
        for _ in range(rng.integers(0, 25)):
            c = classes[rng.integers(len(classes))]
            box = {"label": c,
                   "center": [float(rng.uniform(-55, 55)), float(rng.uniform(-55, 55)),
                              float(rng.uniform(-3, 1))],
                   "size": [float(x) for x in rng.uniform(0.3, 5, 3)],
                   "yaw": float(rng.uniform(-math.pi, math.pi)),
                   "velocity": [float(x) for x in rng.normal(0, 3, 2)]}
            if rng.random() < 0.1:
                box["velocity"] = None
            g.append(box)
            if rng.random() < match_prob:
                q = json.loads(json.dumps(box))
                q["center"][0] += float(rng.normal(0, noise))
                q["center"][1] += float(rng.normal(0, noise))
                q["size"] = [s * float(rng.uniform(0.6, 1.5)) for s in q["size"]]
                q["yaw"] += float(rng.normal(0, 0.8))
                if rng.random() < 0.1:
                    q["yaw"] += math.pi
                if q["velocity"] is not None:
                    q["velocity"] = [v + float(rng.normal(0, 1)) for v in q["velocity"]]
                if rng.random() < 0.05:
                    del q["velocity"]
                if rng.random() < 0.1:
                    q["label"] = CLASSES[rng.integers(len(CLASSES))]
                p.append(q)
        n_fp = rng.integers(0, 15) + (520 if big_frame and fi == 0 else 0)
        for _ in range(n_fp):
            p.append({"label": CLASSES[rng.integers(len(CLASSES))],
                      "center": [float(rng.uniform(-55, 55)), float(rng.uniform(-55, 55)), 0.0],
                      "size": [float(x) for x in rng.uniform(0.3, 5, 3)],
                      "yaw": float(rng.uniform(-4, 4)),
                      "velocity": [float(x) for x in rng.normal(0, 3, 2)]})
        for q in p:
            s = float(rng.random())
            q["score"] = round(s, 2) if tie_scores else s
        rng.shuffle(p)
        gt.append({"id": "f%03d" % fi, "detections": g})
        pred.append({"id": "f%03d" % fi, "detections": p})
    # A GT frame without predictions.
    gt.append({"id": "empty", "detections": [dict(g[0])] if g else []})
    return gt, pred


def compare(ref, got, where, errors):
    if isinstance(ref, dict):
        if set(ref) != set(got):
            errors.append(f"{where}: keys {sorted(got)} != {sorted(ref)}")
            return
        for k in ref:
            compare(ref[k], got[k], f"{where}.{k}", errors)
    elif ref is None or got is None:
        if ref is not got:
            errors.append(f"{where}: {got} != {ref}")
    elif abs(ref - got) > 1e-6:
        errors.append(f"{where}: {got!r} != {ref!r}")


def main():
    tool, work = sys.argv[1], sys.argv[2]
    os.makedirs(work, exist_ok=True)
    # seed, frames, tied scores, class without GT, a frame with > 500 predictions,
    # share of GT with a prediction, centre noise (m)
    cases = [
        (1, 30, False, None, False, 0.8, 1.0), (2, 50, False, "bus", False, 0.8, 1.0),
        (3, 40, True, None, False, 0.8, 1.0), (4, 20, False, "barrier", True, 0.8, 1.0),
        (5, 80, True, "traffic_cone", False, 0.8, 1.0), (6, 5, False, None, True, 0.8, 1.0),
        (7, 60, False, None, False, 0.95, 0.2),  # high AP
        (8, 60, False, None, False, 0.06, 0.5)]  # max recall below 0.11: TP errors 1.0
    errors = []
    for seed, n, ties, drop, big, match_prob, noise in cases:
        rng = np.random.default_rng(seed)
        gt, pred = random_case(rng, n, ties, drop, big, match_prob, noise)
        gp, pp, op = (os.path.join(work, f"{k}{seed}.json") for k in ("gt", "pred", "out"))
        with open(gp, "w") as f:
            json.dump({"frames": gt}, f)
        with open(pp, "w") as f:
            json.dump({"frames": pred}, f)
        p = subprocess.run([tool, "--pred", pp, "--gt", gp, "--json", op], capture_output=True,
                           text=True)
        if p.returncode != 0:
            errors.append(f"seed {seed}: exit {p.returncode}: {p.stderr}")
            continue
        with open(op) as f:
            got = json.load(f)
        ref = reference(gt, pred)
        before = len(errors)
        compare(ref, got, f"seed {seed}", errors)
        print(f"seed {seed}: mAP {ref['mAP']:.4f} NDS {ref['NDS']:.4f} "
              f"{'ok' if len(errors) == before else 'MISMATCH'}")
    if errors:
        print("\n".join(errors[:50]))
        sys.exit(1)


if __name__ == "__main__":
    main()
