#!/usr/bin/python3
"""Validation and calibration sets of the synthetic VEDet, as the C++ tools read them.

export (default): from the trained checkpoint (as written: backbone, neck and head), render the
frames of fixed seeds (generate.py; validation seeds 1000.., calibration 2000.., never used in
training), run the backbone + neck (eval mode) and write their output as float32 .npy
[cameras, C, H, W] (docs/formats.md "Features"), the ground truth in vedet-eval's format, and
the PyTorch reference's detections on exactly those .npy files (vedet_ref.load_model +
decoder_inputs + run_reference: the decoder and decode of the C++ float path):

  DIR/val/features/<id>.npy   validation features, one file per frame
  DIR/val/gt.json             {"frames": [{"id", "detections": [GT boxes]}]}
  DIR/val/dets_torch.json     {"frames": [{"id", "detections": [PyTorch detections]}]}
  DIR/calib/features_<i>.npy  calibration frames for vedet-convert --calib

cpp: run the C++ float path (vedet-run) on every frame of a features directory and merge the
per-frame detections into one frames JSON for vedet-eval.

usage:
  /usr/bin/python3 models/synthetic/export_val.py [--frames 16 --calib-frames 8] [--out models/synthetic]
  /usr/bin/python3 models/synthetic/export_val.py --frames 200 --seed-base eval --calib-frames 0 \
      --out /tmp/vedet-syn-eval           # a larger evaluation set (seeds 3000..), not committed
  /usr/bin/python3 models/synthetic/export_val.py cpp --vedet-run build/bin/vedet-run \
      --features-dir models/synthetic/val/features --dets /tmp/dets_cpp.json
  build/bin/vedet-eval --pred /tmp/dets_cpp.json --gt models/synthetic/val/gt.json
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import train as T  # noqa: E402  (sets up sys.path, perf_env, torch)
import layout  # noqa: E402

import argparse  # noqa: E402
import glob  # noqa: E402
import json  # noqa: E402
import subprocess  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

ref, gen = T.ref, T.gen


def default_paths():
    return {"checkpoint": os.path.join(HERE, "checkpoint.pth"),
            "config": os.path.join(HERE, "vedet_synthetic.json"), "rig": gen.DEFAULT_RIG}


@torch.no_grad()
def frame_features(model, rig, seeds, frames=1, camera_response=False):
    """(seed, features float32 [cams, C, H, W], gt, past features, motion) per seed, in eval
    mode; the last two None for a single-frame model."""
    for seed in seeds:
        _, images, gt, prev, motion = gen.render_frame(seed, rig, past=frames == 2, camera_response=camera_response)
        feats = model.image_features(T.prepare_images(images[None], rig))
        prev_feats = None
        if frames == 2:
            prev_feats = np.ascontiguousarray(model.image_features(T.prepare_images(prev[None], rig)).numpy(),
                                              dtype=np.float32)
        yield seed, np.ascontiguousarray(feats.numpy(), dtype=np.float32), gt, prev_feats, motion


def clear(directory, pattern):
    os.makedirs(directory, exist_ok=True)
    for old in glob.glob(os.path.join(directory, pattern)):
        os.remove(old)


def write_json(path, obj):
    with open(path, "w") as f:
        json.dump(obj, f, indent=1)
        f.write("\n")


def export(a):
    torch.set_num_threads(a.threads)
    cfg = ref.load_config(a.config)
    rig = ref.Rig(a.rig)
    model = T.load_trained(a.checkpoint, cfg)        # backbone + neck from the checkpoint as written
    decoder = ref.load_model(a.checkpoint, cfg)      # the decoder as the reference loads it
    base = T.SEEDS[a.seed_base] if a.seed_base in T.SEEDS else int(a.seed_base)
    t0 = time.time()
    two = cfg["frames"] == 2
    if a.frames:
        vdir = os.path.join(a.out, "val")
        fdir, pdir, mdir = (os.path.join(vdir, d) for d in ("features", "prev_features", "motion"))
        clear(fdir, "*.npy")
        if two:
            clear(pdir, "*.npy")
            clear(mdir, "*.json")
        gt_frames, det_frames = [], []
        for seed, feats, gt, prev, motion in frame_features(model, rig, range(base, base + a.frames), cfg["frames"],
                                                                   gen.camera_response_of(cfg)):
            fid = gen.frame_id(seed)
            path = os.path.join(fdir, fid + ".npy")
            np.save(path, feats)
            # The reference runs on the files as written (what vedet-run reads).
            if two:
                np.save(os.path.join(pdir, fid + ".npy"), prev)
                write_json(os.path.join(mdir, fid + ".json"), motion)
                inputs = ref.decoder_inputs(cfg, rig, np.load(path), np.load(os.path.join(pdir, fid + ".npy")),
                                            os.path.join(mdir, fid + ".json"))
            else:
                inputs = ref.decoder_inputs(cfg, rig, np.load(path))
            _, dets = ref.run_reference(decoder, cfg, inputs)
            gt_frames.append({"id": fid, "detections": gt})
            det_frames.append({"id": fid, "detections": dets})
        write_json(os.path.join(vdir, "gt.json"), {"frames": gt_frames})
        write_json(os.path.join(vdir, "dets_torch.json"), {"precision": "float", "frames": det_frames})
        n_gt = sum(len(f["detections"]) for f in gt_frames)
        print(f"{a.frames} frames (seeds {base}..{base + a.frames - 1}), {n_gt} GT boxes -> {vdir}", flush=True)
    if a.calib_frames:
        cdir = os.path.join(a.out, "calib")
        clear(cdir, "*features_*.npy")
        clear(cdir, "motion_*.json")
        cbase = T.SEEDS["calib"]
        for i, (seed, feats, _, prev, motion) in enumerate(
                frame_features(model, rig, range(cbase, cbase + a.calib_frames), cfg["frames"],
                               gen.camera_response_of(cfg))):
            np.save(os.path.join(cdir, f"features_{i}.npy"), feats)
            if two:
                np.save(os.path.join(cdir, f"prev_features_{i}.npy"), prev)
                write_json(os.path.join(cdir, f"motion_{i}.json"), motion)
        print(f"{a.calib_frames} calibration frames (seeds {cbase}..{cbase + a.calib_frames - 1}) -> {cdir}")
    print(f"{time.time() - t0:.1f} s")
    if a.vedet_eval and a.frames:
        subprocess.run([a.vedet_eval, "--pred", os.path.join(a.out, "val", "dets_torch.json"),
                        "--gt", os.path.join(a.out, "val", "gt.json")], check=True)
    return 0


def run_cpp(a):
    files = sorted(glob.glob(os.path.join(a.features_dir, "*.npy")))
    if not files:
        raise SystemExit(f"no .npy in {a.features_dir}")
    frames = []
    with tempfile.TemporaryDirectory() as tmp:
        for path in files:
            fid = os.path.splitext(os.path.basename(path))[0]
            out = os.path.join(tmp, fid + ".json")
            cmd = [a.vedet_run, "--checkpoint", a.checkpoint, "--config", a.config, "--rig", a.rig,
                   "--features", path, "--out", out] + layout.past_args(path)
            if a.threads:
                cmd += ["--threads", str(a.threads)]
            subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
            with open(out) as f:
                frames.append({"id": fid, "detections": json.load(f)["detections"]})
    write_json(a.dets, {"precision": "float", "frames": frames})
    print(f"{len(frames)} frames -> {a.dets}")
    return 0


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    mode = "export"
    if argv and argv[0] in ("export", "cpp"):
        mode, argv = argv[0], argv[1:]
    d = default_paths()
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default=d["checkpoint"])
    p.add_argument("--config", default=d["config"])
    p.add_argument("--rig", default=d["rig"])
    p.add_argument("--threads", type=int, default=2)
    if mode == "export":
        p.add_argument("--out", default=HERE)
        p.add_argument("--frames", type=int, default=16)
        p.add_argument("--calib-frames", type=int, default=8)
        p.add_argument("--seed-base", default="val", help="val, eval or a number")
        p.add_argument("--vedet-eval", help="vedet-eval binary: print the PyTorch detections' metrics")
        return export(p.parse_args(argv))
    p.add_argument("--vedet-run", required=True)
    p.add_argument("--features-dir", default=os.path.join(HERE, "val", "features"))
    p.add_argument("--dets", required=True)
    return run_cpp(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
