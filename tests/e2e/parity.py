#!/usr/bin/env python3
"""Parity of the C++ float path with the PyTorch reference on one generated case.

Generates the case (random checkpoint, features, golden outputs) with
tests/reference/make_case.py unless it is already there for the same arguments, runs vedet-run
with --dump, and compares every dump tensor and the detections with tests/reference/compare.py.
Run with /usr/bin/python3 (Debian's, with torch).
"""
import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
REF = os.path.join(ROOT, "tests", "reference")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--vedet-run", required=True)
    ap.add_argument("--work", required=True, help="case directory (created)")
    ap.add_argument("--config", required=True)
    ap.add_argument("--rig", required=True, help="rig JSON or 'random'")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--dtype", default="fp32")
    ap.add_argument("--format", default="pth")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--extra", nargs="*", default=[], help="more make_case.py flags, without the leading dashes (name or name=value)")
    a = ap.parse_args()

    make = [sys.executable, os.path.join(REF, "make_case.py"), "--config", a.config, "--rig", a.rig,
            "--out", a.work, "--seed", str(a.seed), "--dtype", a.dtype, "--format", a.format] + \
        [f"--{e}" if not e.startswith("-") else e for e in a.extra]
    stamp = os.path.join(a.work, "made_with.json")
    if not (os.path.exists(stamp) and json.load(open(stamp)) == make[1:]):
        subprocess.run(make, check=True)
        json.dump(make[1:], open(stamp, "w"))

    rig = os.path.join(a.work, "rig.json") if a.rig == "random" else a.rig
    ckpt = os.path.join(a.work, "checkpoint." + ("safetensors" if a.format == "safetensors" else "pth"))
    cmd = [a.vedet_run, "--checkpoint", ckpt, "--config", a.config, "--rig", rig,
           "--features", os.path.join(a.work, "features.npy"),
           "--out", os.path.join(a.work, "dets.json"), "--dump", os.path.join(a.work, "dump")]
    if json.load(open(a.config)).get("frames", 1) == 2:
        cmd += ["--prev-features", os.path.join(a.work, "prev_features.npy"),
                "--motion", os.path.join(a.work, "motion.json")]
    if a.threads:
        cmd += ["--threads", str(a.threads)]
    print(" ".join(cmd), flush=True)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    r = subprocess.run([sys.executable, os.path.join(REF, "compare.py"),
                        "--golden", os.path.join(a.work, "golden"),
                        "--dump", os.path.join(a.work, "dump"),
                        "--dets", os.path.join(a.work, "dets.json")])
    return r.returncode


if __name__ == "__main__":
    sys.exit(main())
