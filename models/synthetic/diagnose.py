#!/usr/bin/python3
"""What a trained synthetic model has learned of the heading and the speed.

dense STATE.pth: the training-only dense head of a training state (train.py's --work
  train_state*.pth, which keeps it) on the committed validation seeds: at each GT box's centre
  cell, the error of its yaw relative to the viewing ray (sin, cos) and of its log depth.
attributes GT.json DETS.json: detections (score >= 0.2) matched greedily to the GT (same class,
  centre within 2 m, highest score first): the histogram of the yaw error over +-180 degrees (12
  bins; traffic cones left out, their yaw is not scored), its median, modulo 180 degrees (the box's
  axis without its front) and relative to the ray to the centre, and the predicted against the GT
  velocity (mean speeds, correlation per axis, the error on moving objects).

cells EVAL_DIR CONFIG: a linear probe of the image features at each GT box's centre cell (the
  lidar-frame heading and the heading relative to the ray).
probe EVAL_DIR CHECKPOINT CONFIG: a linear probe of the decoder's last-layer query features.
  EVAL_DIR is an export_val.py --out directory (val/features, prev_features, motion, gt.json).
  Each GT box (no traffic cones) takes the query of highest score for its class among those
  within 2 m. Ridge regressions fitted on the first 70% of the frames and tested on the rest
  tell whether the features carry the yaw (absolute, and relative to the ray to the box's
  centre) and the velocity, whatever the head makes of them.

usage:
  /usr/bin/python3 models/synthetic/diagnose.py dense /tmp/ve2/train_state_stage1.pth
  /usr/bin/python3 models/synthetic/diagnose.py attributes /tmp/eval_ve2/val/gt.json /tmp/eval_ve2/val/dets_torch.json
  /usr/bin/python3 models/synthetic/diagnose.py probe /tmp/eval_final CHECKPOINT.pth CONFIG.json
  /usr/bin/python3 models/synthetic/diagnose.py cells /tmp/eval_final CONFIG.json
"""
import json
import math
import os
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)


def dense(state_path, first_seed=1000, frames=16):
    import torch
    import train as T
    ref, gen = T.ref, T.gen
    torch.set_num_threads(1)
    st = torch.load(state_path, map_location="cpu")
    saved = json.loads(json.dumps(st.get("args", {})))
    cfg = dict(T.CONFIG, frames=saved.get("frames", 2))
    model = T.SyntheticVEDet(cfg)
    cw = st["model"].get("pts_bbox_head.code_weights")
    if cw is not None:
        model.pts_bbox_head.code_weights = torch.zeros(cw.shape)
    model.load_state_dict(st["model"])
    offset, ego = bool(saved.get("aux_offset")), bool(saved.get("aux_ego"))
    aux = T.AuxDenseHead(cfg["embed_dims"], len(cfg["classes"]), T.aux_channels(offset, ego))
    aux.load_state_dict(st["aux"])
    model.eval()
    aux.eval()
    rig = ref.Rig(gen.DEFAULT_RIG)
    H, W = rig.feature_size(cfg)
    def angle_err(d):
        return abs((d + math.pi) % (2 * math.pi) - math.pi)

    yaw_err, ego_err, depth_err, ray_err = [], [], [], []
    ray_t = T.ray_azimuth_map(rig, (H, W), cfg["feature_stride"])
    camera_response = bool(saved.get("camera_response"))
    for seed in range(first_seed, first_seed + frames):
        _, images, gt, _, _ = gen.render_frame(seed, rig, camera_response=camera_response)
        with torch.no_grad():
            _, box = aux(model.image_features(T.prepare_images(images[None], rig)))
        _, peaks = T.dense_targets(gt, rig, (H, W), cfg["feature_stride"], offset, ego)
        if ego:
            r = box[:, -2:].numpy()
            ray_err.append(np.abs((np.arctan2(r[:, 0], r[:, 1]) - np.arctan2(ray_t[:, 0], ray_t[:, 1]) + math.pi)
                                  % (2 * math.pi) - math.pi).ravel())
        for row in peaks:
            if gen.CLASSES[int(row[3])] == "traffic_cone":
                continue
            p = box[int(row[0]), :, int(row[1]), int(row[2])].numpy()
            yaw_err.append(angle_err(math.atan2(p[4], p[5]) - math.atan2(row[8], row[9])))
            if ego:
                e0 = 6 + 2 * offset
                ego_err.append(angle_err(math.atan2(p[e0], p[e0 + 1]) - math.atan2(row[-2], row[-1])))
            depth_err.append(abs(p[0] - row[4]))
    e = np.array(yaw_err)
    print(f"{len(e)} GT centre cells ({frames} frames from seed {first_seed}): relative yaw error median "
          f"{np.median(e):.3f} rad, within 0.5 rad {100 * (e < 0.5).mean():.1f}% (uniform: 15.9%), "
          f"log-depth error median {np.median(depth_err):.3f}")
    if ego:
        g, r = np.array(ego_err), np.concatenate(ray_err)
        print(f"lidar-frame yaw error median {np.median(g):.3f} rad, within 0.5 rad {100 * (g < 0.5).mean():.1f}%; "
              f"ray azimuth error over all cells median {np.median(r):.3f} rad, within 0.5 rad "
              f"{100 * (r < 0.5).mean():.1f}% (one camera's field is about 1.1 rad wide)")


def attributes(gt_path, dets_path, min_score=0.2, max_dist=2.0):
    G = {f["id"]: f["detections"] for f in json.load(open(gt_path))["frames"]}
    D = {f["id"]: f["detections"] for f in json.load(open(dets_path))["frames"]}
    rows = []
    for fid, gt in G.items():
        used = set()
        for x in sorted((d for d in D.get(fid, []) if d["score"] >= min_score), key=lambda d: -d["score"]):
            best, bd = None, max_dist
            for i, y in enumerate(gt):
                if i in used or y["label"] != x["label"]:
                    continue
                dd = math.hypot(x["center"][0] - y["center"][0], x["center"][1] - y["center"][1])
                if dd < bd:
                    best, bd = i, dd
            if best is None:
                continue
            used.add(best)
            g = gt[best]
            dyaw = (x["yaw"] - g["yaw"] + math.pi) % (2 * math.pi) - math.pi
            # The same relative to the ray from the ego origin to each centre: what one camera
            # sees of the heading (a decoder that reads it but does not turn it by the ray's
            # azimuth is right here and wrong above).
            rel = dyaw - (math.atan2(x["center"][1], x["center"][0]) - math.atan2(g["center"][1], g["center"][0]))
            rel = (rel + math.pi) % (2 * math.pi) - math.pi
            rows.append((g["velocity"][0], g["velocity"][1], x["velocity"][0], x["velocity"][1], dyaw,
                         g["label"] != "traffic_cone", rel))
    r = np.array([row[:5] for row in rows])
    scored = np.array([row[5] for row in rows])
    yaw = r[scored, 4]
    rel = np.array([row[6] for row in rows])[scored]
    hist, _ = np.histogram(yaw, bins=12, range=(-math.pi, math.pi))
    axis = np.abs((yaw + math.pi / 2) % math.pi - math.pi / 2)  # the error modulo 180 degrees
    gs, ps = np.hypot(r[:, 0], r[:, 1]), np.hypot(r[:, 2], r[:, 3])
    moving = gs > 1.0
    print(f"{len(r)} matched detections; yaw error histogram (12 bins over +-180 deg, no cones): "
          f"{hist.tolist()}, median |error| {np.median(np.abs(yaw)):.3f} rad (uniform: 1.571); "
          f"modulo 180 deg {np.median(axis):.3f} (uniform: 0.785); relative to the ray "
          f"{np.median(np.abs(rel)):.3f}")
    print(f"speed: GT mean {gs.mean():.3f} m/s, predicted mean {ps.mean():.4f} m/s; correlation vx "
          f"{np.corrcoef(r[:, 0], r[:, 2])[0, 1]:.3f}, vy {np.corrcoef(r[:, 1], r[:, 3])[0, 1]:.3f}; "
          f"{int(moving.sum())} moving (> 1 m/s): median velocity error "
          f"{np.median(np.hypot(r[moving, 0] - r[moving, 2], r[moving, 1] - r[moving, 3])):.3f} m/s")


def ridge_fit(X, Y, frame, n_frames, lam):
    """Ridge regressions on the samples of the first 70% of the frames: (fit(cols) -> predictions
    of Y[:, cols] on the rest, the tested rows of Y)."""
    X, Y, frame = np.array(X, np.float64), np.array(Y), np.array(frame)
    tr, te = frame < 0.7 * n_frames, frame >= 0.7 * n_frames
    Xb = np.hstack([X, np.ones((len(X), 1))])

    def fit(cols):
        A = Xb[tr]
        w = np.linalg.solve(A.T @ A + lam * np.eye(A.shape[1]), A.T @ Y[tr][:, cols])
        return Xb[te] @ w
    return fit, Y[te], int(tr.sum())


def angle_error(p, s, c):
    """|angle of (sin, cos) predictions p - angle of (s, c)|, wrapped to [0, pi]."""
    e = np.arctan2(p[:, 0], p[:, 1]) - np.arctan2(s, c)
    return np.abs((e + np.pi) % (2 * np.pi) - np.pi)


def probe(eval_dir, checkpoint, config, lam=1.0):
    import torch
    import train as T
    ref, gen = T.ref, T.gen
    torch.set_num_threads(1)
    cfg = ref.load_config(config)
    rig = ref.Rig(gen.DEFAULT_RIG)
    dec = ref.load_model(checkpoint, cfg)
    v = os.path.join(eval_dir, "val")
    gt = {f["id"]: f["detections"] for f in json.load(open(os.path.join(v, "gt.json")))["frames"]}
    ids = sorted(gt)
    X, Y, F = [], [], []
    for n, fid in enumerate(ids):
        feats = np.load(os.path.join(v, "features", fid + ".npy"))
        if cfg["frames"] == 2:
            inp = ref.decoder_inputs(cfg, rig, feats, np.load(os.path.join(v, "prev_features", fid + ".npy")),
                                     os.path.join(v, "motion", fid + ".json"))
        else:
            inp = ref.decoder_inputs(cfg, rig, feats)
        with torch.no_grad():
            t, _ = ref.run_reference(dec, cfg, inp)
        o, box, cls = t["layer_out"][-1], t["head_box"][-1], 1 / (1 + np.exp(-t["head_cls"][-1]))
        for g in gt[fid]:
            if g["label"] == "traffic_cone":
                continue
            near = np.where(np.hypot(box[:, 0] - g["center"][0], box[:, 1] - g["center"][1]) < 2.0)[0]
            if len(near) == 0:
                continue
            q = near[np.argmax(cls[near, cfg["classes"].index(g["label"])])]
            rel = g["yaw"] - math.atan2(g["center"][1], g["center"][0])
            X.append(o[q])
            F.append(n)
            Y.append([math.sin(g["yaw"]), math.cos(g["yaw"]), math.sin(rel), math.cos(rel),
                      g["velocity"][0], g["velocity"][1], box[q, 6], box[q, 7]])
    fit, y, n_fit = ridge_fit(X, Y, F, len(ids), lam)
    moving = np.hypot(y[:, 4], y[:, 5]) > 1.0
    pv = fit([4, 5])
    print(f"{len(X)} matched GT boxes ({n_fit} fit, {len(y)} tested), features of {len(X[0])}; "
          f"median errors on the tested ones (uniform yaw: 1.571 rad):")
    print(f"  yaw from the head itself {np.median(angle_error(y[:, 6:8], y[:, 0], y[:, 1])):.3f} rad; "
          f"probe: yaw {np.median(angle_error(fit([0, 1]), y[:, 0], y[:, 1])):.3f} rad, relative to the ray "
          f"{np.median(angle_error(fit([2, 3]), y[:, 2], y[:, 3])):.3f} rad")
    print(f"  velocity of moving boxes (> 1 m/s): probe {np.median(np.hypot(*(pv[moving] - y[moving, 4:6]).T)):.3f} m/s, "
          f"predicting 0 {np.median(np.hypot(y[moving, 4], y[moving, 5])):.3f} m/s")


def cells(eval_dir, config, lam=1.0):
    """Linear probe of the image features themselves (export_val.py's val/features): at each GT
    box's centre cell, ridge regressions (fitted on the first 70% of the frames) of the sin and
    cos of its lidar-frame heading and of its heading relative to the ray. What the decoder can
    take from one token by its linear value projection."""
    import train as T
    ref, gen = T.ref, T.gen
    cfg = ref.load_config(config)
    rig = ref.Rig(gen.DEFAULT_RIG)
    H, W = rig.feature_size(cfg)
    v = os.path.join(eval_dir, "val")
    gt = {f["id"]: f["detections"] for f in json.load(open(os.path.join(v, "gt.json")))["frames"]}
    ids = sorted(gt)
    X, Y, F = [], [], []
    for n, fid in enumerate(ids):
        feats = np.load(os.path.join(v, "features", fid + ".npy"))
        _, peaks = T.dense_targets(gt[fid], rig, (H, W), cfg["feature_stride"], ego=True)
        for row in peaks:
            if gen.CLASSES[int(row[3])] == "traffic_cone":
                continue
            X.append(feats[int(row[0]), :, int(row[1]), int(row[2])])
            Y.append([row[10], row[11], row[8], row[9]])
            F.append(n)
    fit, y, n_fit = ridge_fit(X, Y, F, len(ids), lam)

    def probe_error(cols):
        return np.median(angle_error(fit(cols), y[:, cols[0]], y[:, cols[1]]))

    print(f"{len(X)} GT centre cells ({n_fit} fit, {len(y)} tested), image features of {len(X[0])}: "
          f"linear probe median error, lidar-frame heading {probe_error([0, 1]):.3f} rad, relative to the ray "
          f"{probe_error([2, 3]):.3f} rad (uniform: 1.571)")


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) == 2 and argv[0] == "dense":
        dense(argv[1])
    elif len(argv) == 3 and argv[0] == "cells":
        cells(argv[1], argv[2])
    elif len(argv) == 3 and argv[0] == "attributes":
        attributes(argv[1], argv[2])
    elif len(argv) == 4 and argv[0] == "probe":
        probe(argv[1], argv[2], argv[3])
    else:
        print(__doc__, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
