#!/usr/bin/env python3
"""Every bad input to vedet-run gives one line on stderr naming the file and the problem, and
exit status 1 (2 for bad usage); nothing crashes. Run with /usr/bin/python3."""
import argparse
import json
import os
import shutil
import subprocess
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from tool_check import check_error  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
CONFIG = os.path.join(ROOT, "models", "vedet_tiny_test.json")
RIG = os.path.join(ROOT, "models", "rigs", "nuscenes-scene0061-small.json")

failures = []


def check(name, args, want_rc, needles, work, exe):
    check_error(failures, name, exe, args, want_rc, needles)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vedet-run", required=True)
    ap.add_argument("--work", required=True)
    a = ap.parse_args()
    w = a.work
    case = os.path.join(w, "case")
    if not os.path.exists(os.path.join(case, "checkpoint.pth")):
        subprocess.run([sys.executable, os.path.join(ROOT, "tests", "reference", "make_case.py"),
                        "--config", CONFIG, "--rig", RIG, "--out", case, "--seed", "7",
                        "--no-golden"], check=True)
    ck = os.path.join(case, "checkpoint.pth")
    feats = os.path.join(case, "features.npy")
    prev = os.path.join(case, "prev_features.npy")
    motion = os.path.join(case, "motion.json")
    out = os.path.join(w, "dets.json")

    def args(checkpoint=ck, config=CONFIG, rig=RIG, features=feats, prev_features=prev,
             motion_file=motion):
        return ["--checkpoint", checkpoint, "--config", config, "--rig", rig, "--features",
                features, "--prev-features", prev_features, "--motion", motion_file, "--out", out]

    exe = a.vedet_run
    check("valid inputs", args(), 0, [], w, exe)
    png = os.path.join(w, "bev.png")
    check("bird's-eye picture", args() + ["--bev", png, "--min-score", "0.1"], 0, [], w, exe)
    if not open(png, "rb").read(8) == b"\x89PNG\r\n\x1a\n":
        failures.append("bird's-eye picture is not a PNG")
    bad_png = os.path.join(w, "no_such_dir", "bev.png")
    check("picture in a missing folder", args() + ["--bev", bad_png], 1, [bad_png], w, exe)
    check("bad --min-score", args() + ["--bev", png, "--min-score", "high"], 2, ["--min-score"], w, exe)

    data = open(ck, "rb").read()
    for frac in (0.1, 0.5, 0.97):
        p = os.path.join(w, f"truncated_{int(frac * 100)}.pth")
        open(p, "wb").write(data[: int(len(data) * frac)])
        check(f"truncated checkpoint at {frac:.0%}", args(checkpoint=p), 1, [p], w, exe)
    p = os.path.join(w, "not_a_checkpoint.pth")
    open(p, "w").write("this is a text file\n")
    check("text file as checkpoint", args(checkpoint=p), 1, [p], w, exe)
    check("missing checkpoint", args(checkpoint=os.path.join(w, "nope.pth")), 1, ["nope.pth"], w, exe)

    sd = torch.load(ck, map_location="cpu")
    key = "pts_bbox_head.det_transformer.det_decoders.layers.1.ffns.0.layers.0.0.weight"
    missing = dict(sd)
    missing["state_dict"] = type(sd["state_dict"])(sd["state_dict"])
    del missing["state_dict"][key]
    p = os.path.join(w, "missing_key.pth")
    torch.save(missing, p)
    check("missing key", args(checkpoint=p), 1, [p, key], w, exe)
    shaped = dict(sd)
    shaped["state_dict"] = type(sd["state_dict"])(sd["state_dict"])
    shaped["state_dict"][key] = torch.zeros(63, 32)
    p = os.path.join(w, "wrong_shape.pth")
    torch.save(shaped, p)
    check("wrong shape", args(checkpoint=p), 1, [p, key, "[63, 32]", "[64, 32]"], w, exe)

    text = open(CONFIG).read()
    p = os.path.join(w, "bad_config.json")
    open(p, "w").write(text[: len(text) // 2])
    check("malformed config JSON", args(config=p), 1, [p, "JSON"], w, exe)
    cfg = json.loads(text)
    del cfg["num_query"]
    p = os.path.join(w, "config_missing.json")
    json.dump(cfg, open(p, "w"))
    check("config missing a key", args(config=p), 1, [p, "num_query"], w, exe)
    p = os.path.join(w, "bad_rig.json")
    open(p, "w").write(open(RIG).read().replace('"cameras"', '"kameras"'))
    check("rig without cameras", args(rig=p), 1, [p, "cameras"], w, exe)
    p = os.path.join(w, "bad_motion.json")
    open(p, "w").write('{"dt": 0.5}')
    check("motion without a pose", args(motion_file=p), 1, [p], w, exe)

    f = np.load(feats)
    p = os.path.join(w, "wrong_shape.npy")
    np.save(p, f[:, :, :, :-1].copy())
    check("features of the wrong shape", args(features=p), 1, [p, "shape"], w, exe)
    p = os.path.join(w, "five_cams.npy")
    np.save(p, f[:5].copy())
    check("features with a camera missing", args(prev_features=p), 1, [p, "shape"], w, exe)
    g = f.copy()
    g[2, 3, 4, 5] = np.nan
    p = os.path.join(w, "nan.npy")
    np.save(p, g)
    check("NaN in features", args(features=p), 1, [p, "non-finite"], w, exe)
    p = os.path.join(w, "float64.npy")
    np.save(p, f.astype(np.float64))
    check("float64 features", args(features=p), 1, [p, "float32"], w, exe)

    check("unknown flag", args() + ["--frobnicate"], 2, ["--frobnicate"], w, exe)
    check("missing --out", args()[:-2], 2, ["--out"], w, exe)
    a2 = args()
    i = a2.index("--prev-features")
    check("2-frame model without the past frame", a2[:i] + a2[i + 4:], 1, [CONFIG, "--prev-features"], w, exe)

    if failures:
        print(f"{len(failures)} bad-input checks failed: {', '.join(failures)}")
        return 1
    print("all bad-input checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
