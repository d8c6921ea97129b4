#!/usr/bin/python3
"""Detection quality of the trained synthetic model (models/synthetic), float and int8.

On the committed validation frames (models/synthetic/val: the features of every frame and, for
a 2-frame model, of its past frame with the motion), or with --seeds from camera images (each
frame rendered by generate.py as PNGs, its past frame too; the whole detector, backbone and
neck included):
  1. the PyTorch reference (tests/reference/vedet_ref.py; from images, the backbone and neck of
     models/synthetic/train.py first) decodes every frame;
  2. the C++ float path (vedet-run --checkpoint) decodes every frame;
  3. vedet-convert calibrates on models/synthetic/calib (from images: on the rendered frames of
     --calib-seeds; frames disjoint from the validation ones) and the int8 path (vedet-run
     --model) decodes every frame;
  4. vedet-eval scores all three against val/gt.json;
  5. vedet-drift --json compares int8 with float on every frame; the per-tensor sums are pooled
     over the frames (SQNR = 10 log10(sum x^2 / sum e^2) over all of them).

Fails when the C++ float metrics differ from PyTorch's by more than --map-tolerance (mAP and
NDS), when the float mAP is below --min-float-map, when the int8 mAP is more than
--max-int8-map-drop below the float mAP, when a layer output of a frame is below --min-sqnr
dB, or when fewer than --min-matched of the float detections (score >= 0.3, pooled over the
frames) have an int8 match. Writes WORK/summary.json and WORK/summary.md (the tables of
docs/quantization.md). Run with Debian's /usr/bin/python3 (torch).
"""
import argparse
import glob
import json
import math
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
SYN = os.path.join(ROOT, "models", "synthetic")
sys.path.insert(0, os.path.join(ROOT, "tests", "reference"))
sys.path.insert(0, SYN)

import numpy as np  # noqa: E402
import torch  # noqa: E402
import vedet_ref as ref  # noqa: E402
import layout  # noqa: E402


def write_json(path, obj):
    with open(path, "w") as f:
        json.dump(obj, f, indent=1)
        f.write("\n")


def run(cmd, **kw):
    p = subprocess.run(cmd, capture_output=True, text=True, **kw)
    if p.returncode != 0:
        sys.stderr.write(p.stdout + p.stderr)
        raise SystemExit(f"failed ({p.returncode}): {' '.join(cmd)}")
    return p.stdout


class Frame:
    """One evaluated frame: its id, the vedet-run / vedet-drift arguments naming its input, and
    the PyTorch reference's decoder inputs."""

    def __init__(self, fid, args, torch_inputs):
        self.id, self.args, self.torch_inputs = fid, args, torch_inputs


def feature_frames(a, cfg, rig):
    """The committed frames: DIR/<id>.npy, for a 2-frame model with DIR/../prev_features/<id>.npy
    and DIR/../motion/<id>.json (export_val.py's layout)."""
    frames = []
    for path in sorted(glob.glob(os.path.join(a.features_dir, "*.npy"))):
        fid = os.path.splitext(os.path.basename(path))[0]
        past = layout.past_args(path)
        if cfg["frames"] == 2 and not past:
            raise SystemExit(f"{path}: a 2-frame model needs the past frame's features (prev_features/)")

        def inputs(path=path, past=past):
            if past:
                return ref.decoder_inputs(cfg, rig, np.load(path), np.load(past[1]), past[3])
            return ref.decoder_inputs(cfg, rig, np.load(path))
        frames.append(Frame(fid, ["--features", path] + past, inputs))
    return frames


def image_frames(a, cfg, rig, seeds, gt_frames):
    """Rendered frames (generate.py) as PNG directories under WORK/frames; the reference runs the
    trained backbone and neck (train.py, eval mode) on the images, then the decoder."""
    import generate as gen
    import train as T
    net = T.load_trained(a.checkpoint, cfg)
    frames = []
    for seed in seeds:
        fid = gen.frame_id(seed)
        d = os.path.join(a.work, "frames", fid)
        gt_frames.append({"id": fid, "detections": gen.write_frame_dir(seed, rig, d, cfg["frames"] == 2,
                                                                            gen.camera_response_of(cfg))})

        def inputs(seed=seed):
            _, images, _, prev, motion = gen.render_frame(seed, rig, past=cfg["frames"] == 2,
                                                          camera_response=gen.camera_response_of(cfg))
            with torch.no_grad():
                f = [net.image_features(T.prepare_images(x[None], rig)).numpy()
                     for x in ([images, prev] if prev is not None else [images])]
            return ref.decoder_inputs(cfg, rig, *f, motion) if prev is not None else ref.decoder_inputs(cfg, rig, f[0])
        frames.append(Frame(fid, layout.frame_dir_args(d), inputs))
    return frames


def torch_detections(a, frames):
    torch.set_num_threads(max(1, a.threads or 2))
    cfg = ref.load_config(a.config)
    model = ref.load_model(a.checkpoint, cfg)
    out = []
    for fr in frames:
        _, dets = ref.run_reference(model, cfg, fr.torch_inputs())
        out.append({"id": fr.id, "detections": dets})
    return out


def cpp_detections(a, frames, path_args, tag):
    out = []
    d = os.path.join(a.work, tag)
    os.makedirs(d, exist_ok=True)
    for fr in frames:
        fid = fr.id
        dets = os.path.join(d, fid + ".json")
        cmd = [os.path.join(a.bin, "vedet-run")] + path_args + fr.args + ["--out", dets]
        if a.threads:
            cmd += ["--threads", str(a.threads)]
        run(cmd)
        with open(dets) as f:
            out.append({"id": fid, "detections": json.load(f)["detections"]})
    return out


def detections_equal(a, torch_frames):
    """Every frame's C++ float detections against PyTorch's, by compare.py's rule (tests/reference:
    the same query and class for every detection above the cut, score within 1e-4, centre,
    size and velocity within 1e-3, yaw within 1e-3 rad). Returns (failures, detections compared)."""
    import contextlib
    import io
    from types import SimpleNamespace
    import compare
    opts = SimpleNamespace(score_tol=1e-4, box_tol=1e-3, yaw_tol=1e-3, margin=1e-4)
    failures, compared = [], 0
    for fr in torch_frames:
        gdir = os.path.join(a.work, "golden", fr["id"])
        os.makedirs(gdir, exist_ok=True)
        write_json(os.path.join(gdir, "dets.json"), {"detections": fr["detections"]})
        local = []
        with contextlib.redirect_stdout(io.StringIO()):
            required, _ = compare.compare_dets(gdir, os.path.join(a.work, "float", fr["id"] + ".json"), opts, local)
        compared += required
        failures += [f"{fr['id']}: C++ float vs PyTorch: {x}" for x in local]
    return failures, compared


def evaluate(a, name, frames):
    pred = os.path.join(a.work, f"dets_{name}.json")
    write_json(pred, {"precision": name, "frames": frames})
    res = os.path.join(a.work, f"eval_{name}.json")
    table = run([os.path.join(a.bin, "vedet-eval"), "--pred", pred, "--gt", a.gt, "--json", res])
    with open(os.path.join(a.work, f"eval_{name}.txt"), "w") as f:
        f.write(table)
    with open(res) as f:
        return json.load(f)


def pooled_drift(a, model, frames):
    """Per tensor: pooled SQNR over the frames and the worst frame; detections pooled."""
    sums, worst = {}, {}
    det = {"float": 0, "int8": 0, "matched": 0, "dist": 0.0, "score": 0.0, "max_dist": 0.0}
    d = os.path.join(a.work, "drift")
    os.makedirs(d, exist_ok=True)
    for fr in frames:
        js = os.path.join(d, fr.id + ".json")
        run([os.path.join(a.bin, "vedet-drift"), "--model", model, "--checkpoint", a.checkpoint,
             "--config", a.config, "--rig", a.rig, "--json", js] + fr.args)
        with open(js) as f:
            r = json.load(f)
        for group in ("outputs", "stages", "image_stages"):
            for t in r.get(group, []):
                key = (group, t["name"], t["layer"])
                s = sums.setdefault(key, [0.0, 0.0])
                s[0] += t["sum_xx"]
                s[1] += t["sum_ee"]
                db = math.inf if t["exact"] else t["sqnr_db"]
                worst[key] = min(worst.get(key, math.inf), db)
        x = r["detections"]
        det["float"] += x["float"]
        det["int8"] += x["int8"]
        det["matched"] += x["matched"]
        det["dist"] += x["mean_center_distance"] * x["matched"]
        det["score"] += x["mean_score_difference"] * x["matched"]
        det["max_dist"] = max(det["max_dist"], x["max_center_distance"])
    tensors = []
    for key, (xx, ee) in sums.items():
        pooled = math.inf if ee == 0 else 10 * math.log10(xx / ee)
        tensors.append({"group": key[0], "name": key[1], "layer": key[2],
                        "sqnr_db": None if math.isinf(pooled) else pooled,
                        "worst_frame_sqnr_db": None if math.isinf(worst[key]) else worst[key]})
    m = det["matched"]
    agreement = {"score_threshold": 0.3, "match_distance": 0.5, "float": det["float"],
                 "int8": det["int8"], "matched": m,
                 "matched_fraction": m / det["float"] if det["float"] else 1.0,
                 "mean_center_distance": det["dist"] / m if m else 0.0,
                 "max_center_distance": det["max_dist"],
                 "mean_score_difference": det["score"] / m if m else 0.0}
    return tensors, agreement


def seed_range(spec):
    """'1000:1016' -> [1000, ..., 1015]."""
    first, end = (int(x) for x in spec.split(":"))
    return list(range(first, end))


def fmt(v, nd=4):
    return "-" if v is None else f"{v:.{nd}f}"


def summary_md(s):
    lines = [f"Validation set: {s['frames']} frames, {s['gt_boxes']} ground-truth boxes; input: {s['input']}.", "",
             "| detections | mAP | NDS | mATE | mASE | mAOE | mAVE |", "|---|---|---|---|---|---|---|"]
    for name, label in (("torch", "PyTorch reference"), ("float", "C++ float path"),
                        ("int8", "int8 path")):
        e = s["eval"][name]
        lines.append(f"| {label} | {fmt(e['mAP'])} | {fmt(e['NDS'])} | {fmt(e['mATE'], 3)} | "
                     f"{fmt(e['mASE'], 3)} | {fmt(e['mAOE'], 3)} | {fmt(e['mAVE'], 3)} |")
    lines += ["", "Per class, float / int8 (ATE in m, AOE in rad, AVE in m/s; - where the class has no "
              "true positive or the error is not defined for it):", "",
              "| class | AP | ATE | AOE | AVE |", "|---|---|---|---|---|"]

    def pair(c, k, nd):
        f, q = s["eval"]["float"]["per_class"][c].get(k), s["eval"]["int8"]["per_class"][c].get(k)
        return f"{fmt(f, nd)} / {fmt(q, nd)}"
    for c in s["eval"]["float"]["per_class"]:
        lines.append(f"| {c} | {pair(c, 'AP', 4)} | {pair(c, 'ATE', 3)} | {pair(c, 'AOE', 3)} | {pair(c, 'AVE', 3)} |")
    layers = sorted({t["layer"] for t in s["tensors"] if t["layer"] >= 0})
    lines += ["", "SQNR of int8 against float (dB), pooled over the frames (worst frame in "
              "brackets):", "", "| tensor | " + " | ".join(f"layer {l}" for l in layers) + " |",
              "|---|" + "---|" * len(layers)]
    names = []
    for t in s["tensors"]:
        if (t["group"], t["name"]) not in names:
            names.append((t["group"], t["name"]))
    by = {(t["group"], t["name"], t["layer"]): t for t in s["tensors"]}
    for group, name in names:
        cells = []
        for l in ([-1] if (group, name, -1) in by else layers):
            t = by.get((group, name, l))
            cells.append("" if t is None else
                         f"{fmt(t['sqnr_db'], 1)} ({fmt(t['worst_frame_sqnr_db'], 1)})")
        kind = {"stages": " (stage)", "image_stages": " (image network)"}.get(group, "")
        lines.append(f"| {name}{kind} | " + " | ".join(cells) + " |")
    g = s["agreement"]
    lines += ["", f"Detections with score >= 0.3: float {g['float']}, int8 {g['int8']}, matched "
              f"{g['matched']} ({100 * g['matched_fraction']:.1f}% of float; same class, centre "
              f"within 0.5 m); matched pairs: mean centre difference {g['mean_center_distance']:.3f} m "
              f"(max {g['max_center_distance']:.3f} m), mean score difference "
              f"{g['mean_score_difference']:.4f}."]
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", required=True, help="directory with vedet-run, -convert, -eval, -drift")
    ap.add_argument("--work", required=True)
    ap.add_argument("--checkpoint", default=os.path.join(SYN, "checkpoint.pth"))
    ap.add_argument("--config", default=os.path.join(SYN, "vedet_synthetic.json"))
    ap.add_argument("--rig", default=os.path.join(SYN, "rig.json"))
    ap.add_argument("--features-dir", default=os.path.join(SYN, "val", "features"))
    ap.add_argument("--gt", default=os.path.join(SYN, "val", "gt.json"))
    ap.add_argument("--calib-dir", default=os.path.join(SYN, "calib"),
                    help="calibration features (export_val.py's layout), for the features mode")
    ap.add_argument("--seeds", default="", help="from camera images: the rendered seeds FIRST:END "
                    "(1000:1016 are the committed validation frames); --gt is then the rendered GT")
    ap.add_argument("--calib-seeds", default="2000:2008", help="from camera images: calibration seeds")
    ap.add_argument("--convert-args", default="", help="extra vedet-convert flags, space separated")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--map-tolerance", type=float, default=0.001)
    ap.add_argument("--min-float-map", type=float, required=True)
    ap.add_argument("--max-int8-map-drop", type=float, required=True, help="mAP, not points (0.01 = 1 point)")
    ap.add_argument("--min-sqnr", type=float, required=True)
    ap.add_argument("--min-matched", type=float, required=True)
    a = ap.parse_args()
    os.makedirs(a.work, exist_ok=True)
    t0 = time.time()
    cfg = ref.load_config(a.config)
    rig = ref.Rig(a.rig)
    import generate as gen
    if a.seeds:
        evaluated, calib_seeds = seed_range(a.seeds), seed_range(a.calib_seeds)
        if set(evaluated) & set(calib_seeds):
            raise SystemExit("synthetic_eval: the evaluated seeds overlap the calibration seeds")
        gt_frames = []
        frames = image_frames(a, cfg, rig, evaluated, gt_frames)
        a.gt = os.path.join(a.work, "gt.json")
        write_json(a.gt, {"frames": gt_frames})
        calib_dirs = [os.path.join(a.work, "calib", gen.frame_id(s)) for s in calib_seeds]
        for s, d in zip(calib_seeds, calib_dirs):
            gen.write_frame_dir(s, rig, d, cfg["frames"] == 2, gen.camera_response_of(cfg))
        calib_args = layout.calib_dir_args(calib_dirs)
    else:
        frames = feature_frames(a, cfg, rig)
        if not frames:
            raise SystemExit(f"no .npy in {a.features_dir}")
        calib_args = layout.calib_args(a.calib_dir)

    torch_frames = torch_detections(a, frames)
    float_frames = cpp_detections(a, frames, ["--checkpoint", a.checkpoint, "--config", a.config, "--rig", a.rig],
                                  "float")
    ev = {"torch": evaluate(a, "torch", torch_frames), "float": evaluate(a, "float", float_frames)}
    equal_failures, compared = detections_equal(a, torch_frames)
    model = os.path.join(a.work, "model.vdet")
    run([os.path.join(a.bin, "vedet-convert"), "--checkpoint", a.checkpoint, "--config", a.config,
         "--rig", a.rig, "--quiet"] + calib_args + ["--out", model] + a.convert_args.split())
    ev["int8"] = evaluate(a, "int8", cpp_detections(a, frames, ["--model", model], "int8"))
    tensors, agreement = pooled_drift(a, model, frames)
    with open(a.gt) as f:
        gt_boxes = sum(len(fr["detections"]) for fr in json.load(f)["frames"])
    s = {"frames": len(frames), "gt_boxes": gt_boxes, "convert_args": a.convert_args,
         "input": f"images, seeds {a.seeds}" if a.seeds else "features",
         "float_vs_torch": {"detections_compared": compared, "failures": len(equal_failures)},
         "eval": ev, "tensors": tensors, "agreement": agreement}
    write_json(os.path.join(a.work, "summary.json"), s)
    md = summary_md(s)
    with open(os.path.join(a.work, "summary.md"), "w") as f:
        f.write(md)
    print(md)

    failures = list(equal_failures)
    print(f"C++ float against PyTorch on every frame: {compared} detections compared (compare.py's rule: "
          f"same query and class, score within 1e-4, box within 1e-3)")
    for k in ("mAP", "NDS"):
        d = abs(ev["float"][k] - ev["torch"][k])
        if d > a.map_tolerance:
            failures.append(f"C++ float {k} {ev['float'][k]:.6f} differs from PyTorch's "
                            f"{ev['torch'][k]:.6f} by {d:.6f} > {a.map_tolerance}")
    if ev["float"]["mAP"] < a.min_float_map:
        failures.append(f"float mAP {ev['float']['mAP']:.4f} below {a.min_float_map}")
    drop = ev["float"]["mAP"] - ev["int8"]["mAP"]
    if drop > a.max_int8_map_drop:
        failures.append(f"int8 mAP {ev['int8']['mAP']:.4f} is {drop:.4f} below float "
                        f"{ev['float']['mAP']:.4f} (allowed {a.max_int8_map_drop})")
    for t in tensors:
        if t["group"] == "outputs" and t["layer"] >= 0 and t["worst_frame_sqnr_db"] is not None \
                and t["worst_frame_sqnr_db"] < a.min_sqnr:
            failures.append(f"{t['name']} layer {t['layer']}: {t['worst_frame_sqnr_db']:.1f} dB "
                            f"on some frame, below {a.min_sqnr}")
    # vedet-drift on bad inputs: exit status 1 and one line on stderr naming the file.
    drift = [os.path.join(a.bin, "vedet-drift"), "--model", model, "--checkpoint", a.checkpoint,
             "--config", a.config] + frames[0].args
    other_rig = os.path.join(ROOT, "models", "rigs", "nuscenes-scene0061.json")
    for args, name, needle in [
            (["--rig", a.rig, "--json", "/nonexistent/dir/d.json"], "/nonexistent/dir/d.json",
             "cannot create file"),
            (["--rig", other_rig], other_rig, "converted for another rig")][:1 if a.seeds else 2]:
        # (from images, the other rig's image size is refused first: the second check is the
        # features mode's)
        p = subprocess.run(drift + args, capture_output=True, text=True)
        lines = p.stderr.strip().splitlines()
        if p.returncode != 1 or len(lines) != 1 or name not in lines[0] or needle not in lines[0]:
            failures.append(f"vedet-drift {' '.join(args)}: exit {p.returncode}, stderr {p.stderr!r}")
    if agreement["matched_fraction"] < a.min_matched:
        failures.append(f"{100 * agreement['matched_fraction']:.1f}% of the float detections "
                        f"matched, below {100 * a.min_matched:.1f}%")
    print(f"float mAP {ev['float']['mAP']:.4f} NDS {ev['float']['NDS']:.4f}; PyTorch mAP "
          f"{ev['torch']['mAP']:.4f} NDS {ev['torch']['NDS']:.4f}; int8 mAP {ev['int8']['mAP']:.4f} "
          f"NDS {ev['int8']['NDS']:.4f} ({time.time() - t0:.0f} s)")
    if failures:
        print("\n".join("FAIL: " + f for f in failures))
        return 1
    print("ok")
    return 0


if __name__ == "__main__":
    sys.exit(main())
