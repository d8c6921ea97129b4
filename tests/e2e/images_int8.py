#!/usr/bin/python3
"""The trained synthetic model (models/synthetic) from camera images, int8 against float.

  1. the calibration frames (seeds --calib-seeds, disjoint from the evaluated ones) are rendered
     (generate.py) and vedet-convert --calib-images converts the checkpoint with its backbone
     and neck into one int8 model;
  2. every evaluated frame (--seeds, default the 16 validation seeds of models/synthetic/val;
     --extra-seeds adds more) is rendered as six PNGs with its ground truth;
  3. vedet-run decodes each frame from the PNGs on the float path (--checkpoint) and on the int8
     path (--model), vedet-eval scores both against the ground truth;
  4. vedet-drift --images --json compares int8 with float on every frame: every tensor of the
     image network, the decoder's stages (features: the decoder's entry from the int8 neck),
     and the detections (score >= 0.3, same class, centre within 0.5 m), pooled over the frames.

Fails when the int8 mAP or NDS is more than --max-drop below float's (0.005 = half a point),
when the pooled SQNR of the neck output or of the decoder's features is below --min-sqnr, or
when fewer than --min-matched of the float detections have an int8 match. Writes
WORK/summary.json and WORK/summary.md (the tables of docs/quantization.md). Run with Debian's
/usr/bin/python3 (OpenCV for the renderer)."""
import argparse
import json
import math
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
SYN = os.path.join(ROOT, "models", "synthetic")
sys.path.insert(0, SYN)
sys.path.insert(0, os.path.join(ROOT, "tests", "reference"))
import layout  # noqa: E402


def run(cmd):
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode != 0:
        sys.stderr.write(p.stdout + p.stderr)
        raise SystemExit(f"failed ({p.returncode}): {' '.join(cmd)}")
    return p.stdout


def seeds(spec):
    """'1000:1016' -> range(1000, 1016); '' -> empty."""
    if not spec:
        return []
    a, b = spec.split(":")
    return list(range(int(a), int(b)))


def evaluate(a, name, frames, gt_path):
    pred = os.path.join(a.work, f"dets_{name}.json")
    with open(pred, "w") as f:
        json.dump({"precision": name, "frames": frames}, f)
    res = os.path.join(a.work, f"eval_{name}.json")
    run([os.path.join(a.bin, "vedet-eval"), "--pred", pred, "--gt", gt_path, "--json", res])
    with open(res) as f:
        return json.load(f)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--seeds", default="1000:1016", help="evaluated seeds, FIRST:END")
    ap.add_argument("--extra-seeds", default="", help="more evaluated seeds, FIRST:END (e.g. 3000:3100)")
    ap.add_argument("--calib-seeds", default="2000:2008")
    ap.add_argument("--convert-args", default="", help="extra vedet-convert flags, space separated")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-drop", type=float, required=True, help="mAP and NDS, not points (0.005 = half a point)")
    ap.add_argument("--min-sqnr", type=float, required=True)
    ap.add_argument("--min-matched", type=float, required=True)
    a = ap.parse_args()
    import generate as gen
    import vedet_ref as ref
    os.makedirs(a.work, exist_ok=True)
    t0 = time.time()
    checkpoint = os.path.join(SYN, "checkpoint.pth")
    config = os.path.join(SYN, "vedet_synthetic.json")
    rig_path = os.path.join(SYN, "rig.json")
    rig = ref.Rig(rig_path)
    past = ref.load_config(config)["frames"] == 2      # a 2-frame model: the past frame's images too
    common = ["--checkpoint", checkpoint, "--config", config, "--rig", rig_path]

    calib = [os.path.join(a.work, "calib", gen.frame_id(s)) for s in seeds(a.calib_seeds)]
    for s, d in zip(seeds(a.calib_seeds), calib):
        gen.write_frame_dir(s, rig, d, past)
    model = os.path.join(a.work, "synthetic_images.vdet")
    run([os.path.join(a.bin, "vedet-convert"), "--quiet"] + common + layout.calib_dir_args(calib) +
        a.convert_args.split() + ["--out", model])

    evaluated = seeds(a.seeds) + seeds(a.extra_seeds)
    if set(evaluated) & set(seeds(a.calib_seeds)):
        raise SystemExit("images_int8: the evaluated seeds overlap the calibration seeds")
    gt_frames, dets = [], {"float": [], "int8": []}
    image_sums, stage_sums, det = {}, {}, {"float": 0, "int8": 0, "matched": 0, "dist": 0.0}
    threads = ["--threads", str(a.threads)]
    for s in evaluated:
        fid = gen.frame_id(s)
        d = os.path.join(a.work, "frames", fid)
        gt_frames.append({"id": fid, "detections": gen.write_frame_dir(s, rig, d, past)})
        for name, args in (("float", common), ("int8", ["--model", model])):
            out = os.path.join(a.work, name, fid + ".json")
            os.makedirs(os.path.dirname(out), exist_ok=True)
            run([os.path.join(a.bin, "vedet-run")] + args + layout.frame_dir_args(d) + ["--out", out] + threads)
            with open(out) as f:
                dets[name].append({"id": fid, "detections": json.load(f)["detections"]})
        js = os.path.join(a.work, "drift", fid + ".json")
        os.makedirs(os.path.dirname(js), exist_ok=True)
        run([os.path.join(a.bin, "vedet-drift"), "--model", model] + common +
            layout.frame_dir_args(d) + ["--json", js] + threads)
        with open(js) as f:
            r = json.load(f)
        for group, sums in (("image_stages", image_sums), ("stages", stage_sums)):
            for t in r[group]:
                x = sums.setdefault((t["name"], t["layer"]), [0.0, 0.0])
                x[0] += t["sum_xx"]
                x[1] += t["sum_ee"]
        x = r["detections"]
        for k in ("float", "int8", "matched"):
            det[k] += x[k]
        det["dist"] += x["mean_center_distance"] * x["matched"]
    gt_path = os.path.join(a.work, "gt.json")
    with open(gt_path, "w") as f:
        json.dump({"frames": gt_frames}, f)
    ev = {name: evaluate(a, name, dets[name], gt_path) for name in ("float", "int8")}

    def db(xx_ee):
        xx, ee = xx_ee
        return None if ee == 0 else 10 * math.log10(xx / ee)

    image_db = {name: db(v) for (name, _), v in image_sums.items()}
    neck = [n for n in image_db if n.startswith("img_neck.")][-1]  # the graph's output is last
    features_db = db(stage_sums[("features", -1)])
    matched = det["matched"] / det["float"] if det["float"] else 1.0
    failures = []
    for m in ("mAP", "NDS"):
        drop = ev["float"][m] - ev["int8"][m]
        if drop > a.max_drop:
            failures.append(f"int8 {m} {ev['int8'][m]:.4f} is {drop:.4f} below float's {ev['float'][m]:.4f}")
    for name, v in ((f"neck output {neck}", image_db[neck]), ("decoder features", features_db)):
        if v is not None and v < a.min_sqnr:
            failures.append(f"{name}: pooled SQNR {v:.1f} dB below {a.min_sqnr} dB")
    if matched < a.min_matched:
        failures.append(f"{100 * matched:.1f}% of the float detections matched, below {100 * a.min_matched:.1f}%")

    summary = {"frames": len(evaluated), "gt_boxes": sum(len(f["detections"]) for f in gt_frames),
               "calibration_frames": len(calib), "eval": ev, "image_sqnr_db": image_db,
               "features_sqnr_db": features_db,
               "agreement": {"float": det["float"], "int8": det["int8"], "matched": det["matched"],
                             "matched_fraction": matched,
                             "mean_center_distance": det["dist"] / det["matched"] if det["matched"] else 0.0}}
    with open(os.path.join(a.work, "summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    lines = [f"{len(evaluated)} frames ({summary['gt_boxes']} ground-truth boxes), from camera images; "
             f"calibrated on {len(calib)} other frames.", "",
             "| path | mAP | NDS | mATE | mASE | mAOE | mAVE |", "|---|---|---|---|---|---|---|"]
    for name in ("float", "int8"):
        e = ev[name]
        lines.append(f"| {name} | {e['mAP']:.4f} | {e['NDS']:.4f} | {e['mATE']:.3f} | {e['mASE']:.3f} | "
                     f"{e['mAOE']:.3f} | {e['mAVE']:.3f} |")
    lines += ["", "| class | float AP | int8 AP |", "|---|---|---|"]
    for c, v in ev["float"]["per_class"].items():
        lines.append(f"| {c} | {v['AP']:.4f} | {ev['int8']['per_class'][c]['AP']:.4f} |")
    lines += ["", "| image network tensor | SQNR (dB, pooled) |", "|---|---|"]
    for name, v in image_db.items():
        lines.append(f"| {name} | {'exact' if v is None else f'{v:.1f}'} |")
    lines += ["", f"Decoder features (the int8 neck output requantised to the decoder's entry): "
              f"{features_db:.1f} dB. Detections with score >= 0.3: float {det['float']}, int8 {det['int8']}, "
              f"matched {det['matched']} ({100 * matched:.1f}%)."]
    with open(os.path.join(a.work, "summary.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    print(f"images_int8: {len(evaluated)} frames in {time.time() - t0:.0f} s")
    for msg in failures:
        print("FAIL", msg)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
