#!/usr/bin/python3
"""Accuracy of a peer runtime's outputs on the trained synthetic model's validation frames:
the raw class logits and box codes a peer wrote (ort_decoder.py --run-frames: DIR/out_<label>/
<frame>.npz) are decoded exactly as the reference decodes its own (tests/reference/vedet_ref.py:
correct_boxes, decode), scored by vedet-eval against the ground truth, and matched against the
PyTorch fp32 detections of the same frames with vedet-drift's rule (score >= 0.3, same class,
centres within 0.5 m, greedy by float score).

usage:
  /usr/bin/python3 bench/peers/peer_accuracy.py --dir DIR --labels fp32 int8 --bin build/bin \\
      [--config C --rig R --checkpoint CKPT --gt GT]  (default: models/synthetic) --json OUT
"""

import argparse
import json
import math
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
SYN = os.path.join(ROOT, "models", "synthetic")
sys.path.insert(0, os.path.join(ROOT, "tests", "reference"))

import numpy as np  # noqa: E402
import torch  # noqa: E402

import vedet_ref as ref  # noqa: E402


def match(float_dets, dets, threshold=0.3, max_distance=0.5):
    a = sorted((d for d in float_dets if d["score"] >= threshold), key=lambda d: -d["score"])
    b = [d for d in dets if d["score"] >= threshold]
    used = [False] * len(b)
    matched = 0
    for d in a:
        best, best_dist = -1, max_distance
        for j, e in enumerate(b):
            if used[j] or e["label_index"] != d["label_index"]:
                continue
            dist = math.hypot(e["center"][0] - d["center"][0], e["center"][1] - d["center"][1])
            if dist <= best_dist:
                best, best_dist = j, dist
        if best >= 0:
            used[best] = True
            matched += 1
    return len(a), len(b), matched


def evaluate(bin_dir, gt, work, name, frames):
    pred = os.path.join(work, f"dets_{name}.json")
    with open(pred, "w") as f:
        json.dump({"precision": name, "frames": frames}, f)
    res = os.path.join(work, f"eval_{name}.json")
    subprocess.run([os.path.join(bin_dir, "vedet-eval"), "--pred", pred, "--gt", gt, "--json", res],
                   check=True, capture_output=True, text=True)
    with open(res) as f:
        return json.load(f)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--dir", required=True)
    p.add_argument("--labels", nargs="+", required=True)
    p.add_argument("--bin", required=True)
    p.add_argument("--config", default=os.path.join(SYN, "vedet_synthetic.json"))
    p.add_argument("--rig", default=os.path.join(SYN, "rig.json"))
    p.add_argument("--checkpoint", default=os.path.join(SYN, "checkpoint.pth"))
    p.add_argument("--gt", default=os.path.join(SYN, "val", "gt.json"))
    p.add_argument("--json", required=True)
    a = p.parse_args(argv)
    cfg = ref.load_config(a.config)
    model = ref.load_model(a.checkpoint, cfg)
    qp = model.pts_bbox_head.query_points.detach()
    names = sorted(f[:-4] for f in os.listdir(os.path.join(a.dir, "frames")) if f.endswith(".npz"))

    def mean_dt(n):
        x = np.load(os.path.join(a.dir, "frames", n + ".npz"))
        return float(x["mean_dt"]) if "mean_dt" in x else None

    def detections(cls, reg, mdt):
        box = ref.correct_boxes(torch.from_numpy(reg), qp, cfg["pc_range"], mdt)
        return ref.decode(cls[-1], box[-1].numpy(), cfg)

    # PyTorch fp32 on the same decoder inputs: the yardstick.
    torch_frames = []
    with torch.no_grad():
        head = model.pts_bbox_head
        for n in names:
            x = np.load(os.path.join(a.dir, "frames", n + ".npz"))
            out = head(torch.from_numpy(x["memory"]), torch.from_numpy(x["token_encoding"]),
                       torch.from_numpy(x["key_padding_mask"]))
            torch_frames.append({"id": n, "detections": detections(out["cls"].numpy(), out["reg"].numpy(),
                                                                   mean_dt(n))})
    result = {"frames": len(names), "pytorch_fp32": evaluate(a.bin, a.gt, a.dir, "pytorch_fp32", torch_frames)}
    for label in a.labels:
        frames, fc, qc, mc = [], 0, 0, 0
        for n, t in zip(names, torch_frames):
            y = np.load(os.path.join(a.dir, "out_" + label, n + ".npz"))
            dets = detections(y["cls"], y["reg"], mean_dt(n))
            frames.append({"id": n, "detections": dets})
            f, q, m = match(t["detections"], dets)
            fc, qc, mc = fc + f, qc + q, mc + m
        result[label] = evaluate(a.bin, a.gt, a.dir, label, frames)
        result[label]["agreement"] = {"float": fc, "peer": qc, "matched": mc,
                                      "matched_fraction": mc / fc if fc else 1.0}
    with open(a.json, "w") as f:
        json.dump(result, f, indent=1)
    for k in ["pytorch_fp32"] + a.labels:
        r = result[k]
        agree = r.get("agreement", {}).get("matched_fraction")
        print(f"{k:14s} mAP {r['mAP']:.4f} NDS {r['NDS']:.4f}" +
              (f" matched {100 * agree:.1f}% of PyTorch's detections" if agree is not None else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
